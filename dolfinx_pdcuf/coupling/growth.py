"""Quasi-static crack growth in the PD zones of a coupled model: bond failure under incremental loading.

Linear elastic, brittle bonds (:mod:`dolfinx_pdcuf.peridynamics.fracture`): between bond
failures the coupled model is linear, so one solve under the model's load F (the reference
load, load factor 1) gives the solution of every load factor, ``U(lambda) = lambda U_1``, and
every stretch, ``s(lambda) = lambda s_1``. The driver :func:`grow` uses that:

1. **Jump to the first failure.** The load factor at which the first bond reaches s0 is
   ``lambda_1 = min_b s0_b / max s_1`` exactly (no stepping through the elastic range); the
   targets below it are elastic points and cost nothing.
2. **Steps.** The loading is a sequence of targets of a control quantity ``q(U)``, linear in U
   (displacement control: e.g. the opening at the load line, ``lambda = q_target / q(U_1)``),
   or of load factors (force control, ``control=None``). At each step every bond with
   ``lambda s_1 > s0`` breaks (or the ``max_bonds`` most stretched), the blocks re-assemble
   K^PD from the new neighbour tables, the model is solved again (``U_1`` of the cut lattice;
   under displacement control lambda follows the new compliance), until no bond breaks;
   then the next target. A broken bond stays broken (it is gone from the table). A
   state-based (LPS) zone keeps the weights and weighted volumes of its families as they
   were when growth started: the broken bonds only drop out of its sums
   (:func:`~dolfinx_pdcuf.peridynamics.fracture.break_bonds`).
3. **The tied layer.** Growth damage (bonds broken by the driver) within ``interface_margin``
   (default one horizon) of a tied particle stops the run with ``GrowthResult.stopped =
   "interface"`` and a message: the crack would reach the beam, whose kinematics know no crack.

Re-solves: the condensed system keeps its size and dof layout (only K^PD changes), so the
preconditioner of the first solve can serve the modified operators (``reuse="pc"``: CG on the
new matrix, the previous solution as initial guess, and the MUMPS Cholesky factor of the first
condensed matrix (route ``"condensed"``) or its geometric multigrid (``"condensed-gmg"``) kept,
set up anew after a solve of more than ``rebuild_after`` iterations) instead of a fresh solve
(``reuse="none"``: every re-solve is a new :func:`~dolfinx_pdcuf.coupling.routes.solve`).
``reuse="auto"`` keeps the Cholesky factor and rebuilds the multigrid, what the double
cantilever beam measured cheaper (docs/results.md: the kept factor 0.53 against 1.68 s per
re-solve at 14,589 condensed dofs; the kept multigrid 0.178 against 0.112 - 0.135 s rebuilt on
the quick specimen, 21.1 against 24.2 iterations: its fewer iterations cost more each).
``compare`` does both and records iterations and times of each (:attr:`GrowthResult.solves`).

On any number of ranks (the model's communicator): the solves are the routes' distributed
ones (the kept preconditioner too), and every rank, which holds the PD blocks whole, breaks
the bonds from the same gathered displacement, so the ranks' tables stay the same (checked
after every pass: a difference is an error on every rank, not a hang). Models with PD symmetry
planes are refused (the bonds across the plane live in the mirrored block).
"""

from __future__ import annotations

import copy
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from dolfinx_pdcuf.coupling import routes
from dolfinx_pdcuf.coupling.hybrid import HybridModel, HybridSolution
from dolfinx_pdcuf.coupling.multigrid import GMG_OPTIONS
from dolfinx_pdcuf.coupling.system import petsc_symmetric_from_rows
from dolfinx_pdcuf.errors import ConvergenceError, InputError
from dolfinx_pdcuf.linalg import same_on_all_ranks
from dolfinx_pdcuf.peridynamics.bonds import Neighbours
from dolfinx_pdcuf.peridynamics.cracks import damage
from dolfinx_pdcuf.peridynamics.fracture import bond_stretch, break_bonds
from dolfinx_pdcuf.progress import Progress
from dolfinx_pdcuf.progress import logger as _log
from dolfinx_pdcuf.solvers import SolveInfo

__all__ = ["REUSED_CHOLESKY_OPTIONS", "GrowthResult", "GrowthStep", "grow", "with_blocks"]

#: The kept direct preconditioner of the route ``"condensed"`` under ``reuse="pc"``: CG
#: preconditioned by the MUMPS Cholesky factor of the first condensed matrix.
REUSED_CHOLESKY_OPTIONS: dict[str, Any] = {
    "ksp_type": "cg",
    "ksp_rtol": 1e-12,
    "pc_type": "cholesky",
    "pc_factor_mat_solver_type": "mumps",
}


@dataclass(frozen=True)
class GrowthStep:
    """One converged load step (no bond over s0 left).

    Attributes:
        index: Step number (0: the first failure, found exactly).
        load_factor: lambda, the multiple of the model's load F.
        control: The control quantity q(U) at this step (lambda if force-controlled).
        broken: Bonds broken in this step.
        broken_total: Bonds broken by the driver so far.
        resolves: Solves of the cut model in this step.
        max_damage: Largest particle damage (against the reference tables).
        crack_tip: Per block, the largest coordinate (x, y, z) of the particles with growth damage
            (NaN if none), a crude crack-front position.
    """

    index: int
    load_factor: float
    control: float
    broken: int
    broken_total: int
    resolves: int
    max_damage: float
    crack_tip: tuple[tuple[float, float, float], ...]


@dataclass
class GrowthResult:
    """What :func:`grow` returns.

    Attributes:
        steps: The converged steps, in order (elastic points included).
        model: The final (cut) model.
        solution: Its solution under the reference load (lambda = 1).
        stopped: ``"done"`` (all targets reached), ``"interface"`` (growth damage within the
            margin of a tied layer), ``"resolves"`` (``max_resolves`` reached in a step: unstable
            growth under force control) or ``"no_bonds"`` (nothing is stretched).
        message: Why it stopped, in words.
        solves: One record per solve: step, pass, route, iterations and seconds (with
            ``compare``: also ``rebuild_iterations``, ``rebuild_seconds``).
        reference: The neighbour tables damage is measured against (one per block).
        times: Totals (s): ``solve``, ``break`` (stretches, tables, re-assembly), ``total``.
    """

    steps: list[GrowthStep]
    model: HybridModel
    solution: HybridSolution
    stopped: str
    message: str
    solves: list[dict[str, Any]] = field(default_factory=list)
    reference: list[Neighbours] = field(default_factory=list)
    times: dict[str, float] = field(default_factory=dict)

    def damage(self, block: int = 0) -> npt.NDArray[np.float64]:
        """Particle damage of a block of the final model (against :attr:`reference`)."""
        return damage(self.model.blocks[block].neighbours, self.reference[block])

    def curve(self) -> dict[str, list[float]]:
        """The load-control curve: ``load_factor`` and ``control`` per step."""
        return {"load_factor": [s.load_factor for s in self.steps], "control": [s.control for s in self.steps]}


def with_blocks(model: HybridModel, blocks: Sequence[Any]) -> HybridModel:
    """The coupled model with its PD blocks replaced by blocks of the same particles (e.g. cut ones).

    The ties, B, the FE part and the load stay; K is re-assembled on first use.

    Raises:
        InputError: If a block does not have the particles of the one it replaces.
    """
    if len(blocks) != len(model.blocks):
        raise InputError(f"with_blocks: {len(blocks)} blocks for a model with {len(model.blocks)}.")
    for old, new in zip(model.blocks, blocks):
        if new.n_particles != old.n_particles or not np.array_equal(new.x, old.x):
            raise InputError(f"with_blocks: the block for PD zone {old.zone.name!r} has other particles; only the "
                             "bonds may change.")
    m = copy.copy(model)
    m.blocks = list(blocks)
    m._K = None
    m._system = None  # the assembled system is the old bonds'
    m.times = dict(model.times)
    return m


class _ReusedPC:
    """CG on the condensed system with the preconditioner of the first operator kept.

    The first call sets the preconditioner up on the condensed matrix of that model (the
    geometric multigrid of :meth:`~dolfinx_pdcuf.coupling.system.CoupledSystem.multigrid`, or
    the MUMPS Cholesky factor of the matrix); later calls hand CG the new matrix and keep the
    old one as the preconditioning matrix (PETSc does not set the PC up again), with the
    previous solution as the initial guess. A factor of the old matrix is then a preconditioner
    whose error is the (low-rank, local) change of the broken bonds.

    On the model's communicator: each rank's rows of the condensed matrix
    (:meth:`~dolfinx_pdcuf.coupling.system.CoupledSystem.condensed`) as a distributed AIJ
    matrix, the multigrid's levels distributed as the route ``"condensed-gmg"`` builds them
    (here as AIJ), MUMPS's factor parallel.
    """

    def __init__(self, route: str, petsc_options: Mapping[str, Any] | None, multigrid: Mapping[str, Any] | None,
                 rebuild_after: int | None = None, prefix: str = "pdcuf_growth_") -> None:
        self.rebuild_after = rebuild_after
        base = GMG_OPTIONS if route == "condensed-gmg" else REUSED_CHOLESKY_OPTIONS
        self.route = route
        self.options = {**base, **(petsc_options or {})}
        self.multigrid = multigrid
        self.prefix = prefix
        self.ksp = None
        self.P = None
        #: The rows the kept matrix P was made from (on one rank PETSc works on their arrays).
        self._P_rows: Any = None
        self.v: npt.NDArray[np.float64] | None = None

    def solve(self, model: HybridModel) -> HybridSolution:
        from petsc4py import PETSc

        comm = model.comm
        t0 = time.perf_counter()
        system = model.system()  # K's rows held: the recovery of lambda reads them
        t1 = time.perf_counter()
        Z, indep, lay, Kc_rows, Fc = system.condensed(split=True)
        t2 = time.perf_counter()
        times = {**model.times, **system.times, "assemble": t1 - t0, "system": t2 - t1}
        # AIJ (block size 3 where every rank's local size allows it), on the rows' arrays on one rank
        A = petsc_symmetric_from_rows(Kc_rows, lay, sbaij=False)
        if self.ksp is None:
            setup = None
            if self.route == "condensed-gmg":
                setup, t_mg, _ = system.multigrid(Kc_rows, indep, lay, self.multigrid, symmetric=False)
                times.update(t_mg)
            ksp = PETSc.KSP().create(comm)
            ksp.setOperators(A, A)
            ksp.setOptionsPrefix(self.prefix)
            opts = PETSc.Options()
            for k, v in self.options.items():
                opts.setValue(self.prefix + k, v)
            try:
                if setup is not None:
                    setup(ksp)
                ksp.setFromOptions()
                ksp.setInitialGuessNonzero(True)
                ksp.getPC().setReusePreconditioner(True)
                # with the options still set: PCMG reads its levels' and its coarse solve's in its set-up
                ksp.setUp()
            finally:
                for k in self.options:
                    opts.delValue(self.prefix + k)
            self.ksp, self.P, self._P_rows = ksp, A, Kc_rows
        else:
            self.ksp.setOperators(A, self.P)
        t3 = time.perf_counter()
        scale = float(np.abs(Fc).max(initial=0.0)) or 1.0
        b = lay.vec(Fc / scale)
        x = lay.vec(None if self.v is None or self.v.size != Fc.size else self.v / scale)
        self.ksp.solve(b, x)
        reason, its = self.ksp.getConvergedReason(), self.ksp.getIterationNumber()
        r = A.createVecLeft()
        A.mult(x, r)
        r.aypx(-1.0, b)  # b - A x, of the scaled system: its relative norm is the condensed residual's
        nb = b.norm()
        res = float(r.norm()) / (float(nb) or 1.0)
        v = lay.gather(x) * scale
        t4 = time.perf_counter()
        for o in (b, x, r):
            o.destroy()
        if A is not self.P:
            self.ksp.setOperators(self.P, self.P)  # the KSP lets go of A (on one rank on Kc_rows' arrays)
            A.destroy()
        del Kc_rows
        if reason < 0:
            raise ConvergenceError(f"crack growth: CG with the kept preconditioner ({self.route}) stopped with reason "
                                   f"{reason} after {its} iterations on {Fc.size} dofs; use reuse='none' (rebuild it "
                                   "for every re-solve).")
        self.v = v
        if self.rebuild_after is not None and its > self.rebuild_after:  # the next solve sets the PC up anew
            self.close()
        info = SolveInfo(Fc.size, res, its, reason, {"petsc_setup": 0.0, "factor_setup": t3 - t2, "solve": t4 - t3},
                         dict(self.options))
        return model.condensed_solution(Z, v, info, times)

    def close(self) -> None:
        """Free the KSP and the kept matrix."""
        if self.ksp is not None:
            self.ksp.destroy()
            self.P.destroy()
            self.ksp = self.P = self._P_rows = None


def _tied_masks(model: HybridModel) -> list[npt.NDArray[np.bool_]]:
    out = []
    for b, block in enumerate(model.blocks):
        t = np.zeros(block.n_particles, dtype=bool)
        for r in model.ties:
            if r.block == b:
                t[r.particles] = True
        out.append(t)
    return out


def _near(x: npt.NDArray[np.float64], tied_x: npt.NDArray[np.float64], r: float) -> npt.NDArray[np.bool_]:
    """Which points of x lie within r of some point of tied_x."""
    from scipy.spatial import cKDTree

    if tied_x.shape[0] == 0 or x.shape[0] == 0:
        return np.zeros(x.shape[0], dtype=bool)
    d, _ = cKDTree(tied_x).query(x, k=1, distance_upper_bound=r * (1 + 1e-9))
    return np.isfinite(d)


def grow(
    model: HybridModel,
    s0: float | Sequence[float],
    targets: Sequence[float],
    control: Callable[[HybridSolution], float] | None = None,
    *,
    route: str = "auto",
    reuse: str = "auto",
    compare: bool | int = False,
    rebuild_after: int | None = 20,
    max_bonds: int | None = None,
    max_resolves: int = 500,
    interface_margin: float | Sequence[float] | None = None,
    breakable: Sequence[npt.ArrayLike | None] | None = None,
    petsc_options: Mapping[str, Any] | None = None,
    multigrid: Mapping[str, Any] | None = None,
    on_step: Callable[[GrowthStep, HybridSolution, GrowthResult], None] | None = None,
) -> GrowthResult:
    """Grow cracks in the PD zones of a coupled model under incremental loading (module notes).

    Args:
        model: The coupled model; its load F is the reference load (lambda = 1).
        s0: Critical stretch, one for all blocks or one per block
            (:func:`~dolfinx_pdcuf.peridynamics.fracture.zone_critical_stretch`).
        targets: Increasing targets of ``control`` (displacement control), or load factors
            (``control=None``). Those below the first failure are elastic points.
        control: ``q(solution)``, linear in U and positive under F (e.g. the opening at the
            load line); None: force control.
        route: Solver route (:mod:`dolfinx_pdcuf.coupling.routes`); ``"auto"``: ``"condensed"`` up to
            :data:`~dolfinx_pdcuf.coupling.routes.DIRECT_MAX_PD_DOFS` PD dofs, ``"condensed-gmg"``
            above (the condensed forms of the routes' rule, whose preconditioners can be kept).
        reuse: With ``"condensed"`` or ``"condensed-gmg"``: ``"pc"`` keeps the preconditioner
            of the first solve (the Cholesky factor, or the multigrid) for CG on the cut
            operators, ``"none"`` solves every re-solve afresh by the route; ignored by the others.
            ``"auto"``: ``"pc"`` for ``"condensed"``, ``"none"`` for ``"condensed-gmg"`` (which was
            measured cheaper each way: docs/results.md).
        compare: With ``reuse="pc"``: also solve the re-solves afresh by the route and record
            both (True: every re-solve; an integer n: the first n solves).
        rebuild_after: With ``reuse="pc"``: set the preconditioner up anew (on the current
            operator) after a solve that took more CG iterations than this (None: never).
        max_bonds: Break at most this many bonds per pass (None: every bond over s0).
        max_resolves: Most solves within one step (then ``stopped = "resolves"``).
        interface_margin: Distance to the tied particles within which growth damage stops the run
            (default one horizon of the block).
        breakable: Optional (N, n_off) bool mask per block (None: every bond) of the bonds that
            may break, e.g. those crossing a known crack plane (a prescribed path). Bonds among
            tied particles never break (they are not in K^PD).
        petsc_options: PETSc options of the route.
        multigrid: Multigrid parameters (``"condensed-gmg"``).
        on_step: ``on_step(step, solution, result)`` after every converged step and after the
            step a run stops in (output).

    Returns:
        The :class:`GrowthResult`.

    Raises:
        InputError: Bad s0, targets or options, a model with PD symmetry planes, or (on N ranks)
            arguments, or bonds broken in a pass, that differ between the ranks (on every rank).
    """
    t_start = time.perf_counter()
    # before anything can raise on some ranks only: input that differs between them would hang the others
    masks = None if breakable is None else [None if m is None else np.shape(m) for m in breakable]
    same_on_all_ranks(model.comm, repr((np.asarray(s0).tolist(), np.asarray(targets).tolist(), control is None, route,
                                        reuse, compare, rebuild_after, max_bonds, max_resolves,
                                        np.asarray(interface_margin).tolist(), masks)), "the input of grow")
    nb = len(model.blocks)
    s0s = [float(s0)] * nb if np.isscalar(s0) else [float(v) for v in s0]  # type: ignore[arg-type]
    if len(s0s) != nb or not all(np.isfinite(v) and v > 0 for v in s0s):
        raise InputError(f"grow: s0 = {s0!r}; expected a positive critical stretch or one per PD block ({nb}).")
    tg = np.asarray(targets, dtype=np.float64).reshape(-1)
    if tg.size == 0 or not np.all(np.isfinite(tg)) or np.any(tg <= 0) or np.any(np.diff(tg) <= 0):
        raise InputError(f"grow: targets = {targets!r}; expected increasing positive values.")
    if reuse not in ("auto", "pc", "none"):
        raise InputError(f"grow: reuse = {reuse!r}; expected 'auto', 'pc' (keep the preconditioner) or 'none' "
                         "(solve afresh).")
    if any(s is not None for s in model.pd_symmetry):
        raise InputError("grow: the model has PD symmetry planes (mirrored ghosts); crack growth needs the whole "
                         "zone. Model the whole structure.")
    margins = ([b.delta for b in model.blocks] if interface_margin is None else
               [float(interface_margin)] * nb if np.isscalar(interface_margin)
               else [float(v) for v in interface_margin])  # type: ignore[union-attr]
    if route == "auto":  # the condensed forms of the "auto" rule: their operators can be kept
        name = "condensed" if routes.choose_route(model) == "kkt" else "condensed-gmg"
    else:
        name = route
    routes.get_route(name)
    if reuse == "auto":
        reuse = "pc" if name == "condensed" else "none"
    keep_pc = name in ("condensed", "condensed-gmg") and reuse == "pc"
    mg = _ReusedPC(name, petsc_options, multigrid, rebuild_after) if keep_pc else None
    tied = _tied_masks(model)
    allowed: list[npt.NDArray[np.bool_] | None] = [None] * nb
    if breakable is not None:
        if len(breakable) != nb:
            raise InputError(f"grow: breakable holds {len(breakable)} masks for {nb} PD blocks; give one (or None) "
                             "per block.")
        for i, (mask, b) in enumerate(zip(breakable, model.blocks)):
            if mask is not None:
                mk = np.asarray(mask, dtype=bool)
                if mk.shape != b.neighbours.shape:
                    raise InputError(f"grow: breakable[{i}] has shape {mk.shape}, expected the neighbour table's "
                                     f"{b.neighbours.shape} (particles x offsets) of PD zone {b.zone.name!r}.")
                allowed[i] = mk
    # the ranks' checks below read whole masks: only where there are ranks to compare
    distributed = model.comm.size > 1
    if distributed:
        same_on_all_ranks(model.comm, [None if a is None else int(np.flatnonzero(a).sum()) for a in allowed],
                          "the breakable masks of grow (index sum per block)")
    tied_x = [b.x[t] for b, t in zip(model.blocks, tied)]
    result = GrowthResult([], model, None, "done", "", reference=[b.neighbours for b in model.blocks])  # type: ignore
    times = {"solve": 0.0, "break": 0.0}

    def may_break(i: int, blk: Any) -> npt.NDArray[np.bool_]:
        """The bonds of block i that may break: not among tied particles, and ``breakable``."""
        t = tied[i]
        ok = ~(t[:, None] & t[np.maximum(blk.neighbours.rows(slice(None)), 0)])
        return ok if allowed[i] is None else ok & allowed[i]

    def solve(m: HybridModel, step: int, k: int) -> HybridSolution:
        t0 = time.perf_counter()
        if mg is not None:
            sol = mg.solve(m)
            rec = {"step": step, "pass": k, "route": f"{name} (kept PC)" if k or step else name,
                   "iterations": sol.info.solve.iterations, "seconds": time.perf_counter() - t0}
        else:
            sol = routes.solve(m, name, petsc_options, **({"multigrid": multigrid} if multigrid else {}))
            rec = {"step": step, "pass": k, "route": name, "iterations": sol.info.solve.iterations,
                   "seconds": time.perf_counter() - t0}
        times["solve"] += time.perf_counter() - t0
        if mg is not None and (step or k) and (compare is True or len(result.solves) <= int(compare)):
            t1 = time.perf_counter()
            ref = routes.solve(m, name, petsc_options, **({"multigrid": multigrid} if multigrid and
                                                          name == "condensed-gmg" else {}))
            rec["rebuild_seconds"] = time.perf_counter() - t1
            rec["rebuild_iterations"] = ref.info.solve.iterations
            rec["difference"] = float(np.linalg.norm(ref.U - sol.U) / (np.linalg.norm(ref.U) or 1.0))
        result.solves.append(rec)
        return sol

    def factor_of(sol: HybridSolution) -> tuple[float, list[npt.NDArray[np.float64]]]:
        """Lambda of the first failure and the stretches under F."""
        s1 = [np.where(may_break(i, b), bond_stretch(b, sol.pd_displacement(i)), 0.0)
              for i, b in enumerate(sol.model.blocks)]
        lam = min((s0s[i] / float(s.max(initial=0.0)) if s.max(initial=0.0) > 0 else np.inf) for i, s in enumerate(s1))
        return lam, s1

    def record(index: int, lam: float, q1: float, broken: int, resolves: int, sol: HybridSolution) -> GrowthStep:
        dmg = [damage(b.neighbours, r) for b, r in zip(sol.model.blocks, result.reference)]
        tips = []
        for b, r in zip(sol.model.blocks, result.reference):
            grown = (r.bond_mask & ~b.neighbours.bond_mask).any(axis=1)
            tips.append(tuple(float(v) for v in b.x[grown].max(axis=0)) if grown.any() else (np.nan,) * 3)
        st = GrowthStep(index, float(lam), float(lam * q1), int(broken), int(total[0]), int(resolves),
                        float(max(d.max(initial=0.0) for d in dmg)), tuple(tips))
        result.steps.append(st)
        return st

    total = [0]
    progress = Progress("crack growth", total=int(tg.size) + 1, unit="steps", delay=0.0, interval=1e-9)
    sol = solve(model, 0, 0)
    lam1, s1 = factor_of(sol)
    q1 = float(control(sol)) if control is not None else 1.0
    if not np.isfinite(lam1):
        result.solution, result.stopped = sol, "no_bonds"
        result.message = "no bond is stretched under the reference load; nothing can break."
        return result
    if control is not None and not (np.isfinite(q1) and q1 > 0):
        raise InputError(f"grow: the control quantity under the reference load is {q1!r}; it must be positive "
                         "(flip the sign of the load or of the control).")
    plan = [lam1 * q1] + [v for v in tg if v > lam1 * q1 * (1 + 1e-12)]
    for v in tg[tg <= lam1 * q1 * (1 + 1e-12)]:  # elastic points: no solve
        record(len(result.steps), v / q1, q1, 0, 0, sol)
    for target in plan:
        index = len(result.steps)
        broken_step = 0
        resolves = 0
        while True:
            lam = target / q1
            t0 = time.perf_counter()
            new_blocks, n_new, cut_sum = [], 0, 0
            for i, b in enumerate(sol.model.blocks):
                br = break_bonds(b, lam * sol.pd_displacement(i), s0s[i], max_bonds=max_bonds,
                                 keep=lambda c, i=i, b=b: c & may_break(i, b))
                new_blocks.append(br.block)
                n_new += br.n_broken
                cut_sum += int(np.flatnonzero(br.cut).sum()) if distributed and br.n_broken else 0
            # the same bonds on every rank (the same U, the same arithmetic): else the ranks' models would differ
            same_on_all_ranks(model.comm, (n_new, cut_sum), "the bonds broken in a pass of crack growth (count, "
                              "index sum)")
            times["break"] += time.perf_counter() - t0
            if n_new == 0:
                break
            broken_step += n_new
            total[0] += n_new
            cut_model = with_blocks(sol.model, new_blocks)
            stop = None
            for i, b in enumerate(new_blocks):
                r = result.reference[i]
                grown = (r.bond_mask & ~b.neighbours.bond_mask).any(axis=1)
                hit = _near(b.x[grown], tied_x[i], margins[i])
                if hit.any():
                    where = ", ".join(f"{v:g}" for v in b.x[grown][hit][0])
                    stop = ("interface",
                            f"PD zone {b.zone.name!r}: the crack reached ({where}), within {margins[i]:g} (one "
                            f"horizon) of the zone's tied layer, at load factor {lam:.6g}; the beam beyond cannot "
                            "carry a crack. Enlarge the zone in the growth direction.")
                lonely = np.flatnonzero(b.neighbours.n_bonds_per_particle() == 0)
                if lonely.size:
                    stop = ("detached", f"PD zone {b.zone.name!r}: {lonely.size} particle(s) lost all their bonds "
                                        f"(first at {tuple(float(v) for v in b.x[lonely[0]])}), a piece came off at "
                                        f"load factor {lam:.6g}; the cut model would be singular (not solved).")
            resolves += 1
            if stop is None or stop[0] != "detached":
                sol = solve(cut_model, index, resolves)
            if control is not None:
                q1 = float(control(sol))
            if stop is not None or resolves >= max_resolves:
                kind, msg = stop if stop is not None else (
                    "resolves", f"{resolves} solves in step {index} without equilibrium: the growth is unstable "
                                "under this control (use displacement control or smaller steps).")
                st = record(index, target / q1 if control is not None else target, q1, broken_step, resolves, sol)
                result.solution, result.model, result.stopped, result.message = sol, sol.model, kind, msg
                _log.warning("crack growth stopped: %s", msg)
                if on_step is not None:
                    on_step(st, sol, result)
                if mg is not None:
                    mg.close()
                result.times = {**times, "total": time.perf_counter() - t_start}
                return result
        st = record(index, target / q1 if control is not None else target, q1, broken_step, resolves, sol)
        progress.set(index + 1, extra=f"step {index}: load factor {st.load_factor:.5g}, control {st.control:.5g}, "
                                       f"{st.broken} bonds broken ({st.broken_total} in all), {resolves} re-solves")
        if on_step is not None:
            result.solution, result.model = sol, sol.model
            on_step(st, sol, result)
    progress.close()
    if mg is not None:
        mg.close()
    result.solution, result.model = sol, sol.model
    result.message = f"all {len(plan)} load steps done, {total[0]} bonds broken."
    result.times = {**times, "total": time.perf_counter() - t_start}
    return result
