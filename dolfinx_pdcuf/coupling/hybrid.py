"""The coupled PD / CUF model: K = diag(K^PD, K^FE), the coupling B, the KKT and condensed solves.

docs/method/coupling.md (Pagani & Carrera, IJNME 2020, section 4). Global dof layout
``[PD block 0 | PD block 1 | ... | FE (BeamModel layout)]``, interleaved with block size 3
everywhere. The coupled equations are

    [ K  B^T ] [ U      ]   [ F ]
    [ B  0   ] [ lambda ] = [ 0 ],      K U + B^T lambda = F,   B U = 0,

with the beam supports eliminated (the supported FE dofs are removed from the system).
Sign convention: with ``+I`` on the PD dofs in B, the PD equation of a tied particle reads
``(K^PD u)_k = f_k - lambda_k`` and the beam's ``K^FE U = F^FE + sum_k E(x_k)^T lambda_k``:
``lambda_k`` is the force that particle k exerts on the beam (minus the force of the beam on
the particle). In the bar of scene S1 the multipliers of the interface at y = 40 sum
to +P e_y, those at y = 60 to -P e_y.

Beam joints (pieces of different kinematics, :mod:`dolfinx_pdcuf.cuf.joints`) add rows
``u_s - G u = 0`` after the tie rows, one per coarse-side joint dof s; the tie rows are written
on the joints' master dofs, so every row has its own slave dof (``tied_dofs``) and both routes
below treat ties and joints alike.

Two routes to the same U and lambda:

- :meth:`HybridModel.solve_kkt`: the saddle-point matrix as one PETSc AIJ matrix, sparse
  direct LU (MUMPS; symmetric indefinite). B is scaled by a typical diagonal entry s of K
  (``[[K, s B^T], [s B, 0]]``, lambda = s mu) so that both blocks have similar magnitude.
- :meth:`HybridModel.solve_condensed`: the tied PD dofs are eliminated, ``u_k = E(x_k) U^FE``
  (u = Z v), leaving the SPD system ``Z^T K Z v = Z^T F`` (MUMPS Cholesky by default, or CG +
  GAMG through ``petsc_options``; CG + the geometric multigrid of
  :mod:`dolfinx_pdcuf.coupling.multigrid`, the choice for large zones, thin walls included, is
  the route ``"condensed-gmg"`` of :mod:`dolfinx_pdcuf.coupling.routes`); lambda is recovered
  as the reaction at the tied particles, ``lambda_k = f_k - (K U)_k``.

Distributed: the model (geometry, beams, B) is built on every rank of ``comm``; the solves
assemble and solve the system distributed by rows (:meth:`HybridModel.system`,
:mod:`dolfinx_pdcuf.coupling.system`), and the solution is gathered on every rank. On one
rank it is the serial computation.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt
import scipy.sparse as sp
from mpi4py import MPI

from dolfinx_pdcuf.coupling.system import CoupledSystem, petsc_symmetric_from_rows
from dolfinx_pdcuf.coupling.ties import (
    Interface,
    Tie,
    coupling_matrix,
    find_interface,
    tied_particles,
)
from dolfinx_pdcuf.cuf.beam import beam_rigid_modes
from dolfinx_pdcuf.cuf.beam_model import BeamModel, BeamSolution, connected_parts
from dolfinx_pdcuf.errors import InputError
from dolfinx_pdcuf.linalg import block_diag_csr, index32, matvec_extended, rigid_body_motions, same_on_all_ranks
from dolfinx_pdcuf.linalg import near_nullspace as linalg_near_nullspace
from dolfinx_pdcuf.peridynamics import PDBlock
from dolfinx_pdcuf.peridynamics.stiffness import StencilRows, remove_bonds_among
from dolfinx_pdcuf.solvers import SolveInfo, solve_petsc

__all__ = ["HybridModel", "HybridSolution", "HybridSolveInfo", "KKT_OPTIONS", "CONDENSED_OPTIONS", "PDSymmetry",
           "mirror_pd_block"]

#: KKT default: MUMPS LU of the symmetric indefinite saddle-point matrix, null-pivot detection.
#: The zero multiplier block needs off-diagonal pivots. With MUMPS's default pivot threshold
#: CNTL(1) = 0.01 the S1 bar (delta = 2, L4) came out with a backward error of 3e-12 and
#: |U_kkt - U_condensed| / |U| = 2e-9; CNTL(1) = 0.1 gives 1e-13 at the same cost. The delayed
#: pivots overflow MUMPS's workspace estimate (INFOG(1) = -9, PETSc reason -11) for thick tied
#: layers: ICNTL(14) = 100 (100 % extra workspace) was enough in all S1 variants measured.
KKT_OPTIONS: dict[str, Any] = {
    "ksp_type": "preonly",
    "pc_type": "lu",
    "pc_factor_mat_solver_type": "mumps",
    "mat_mumps_icntl_24": 1,
    "mat_mumps_icntl_14": 100,
    "mat_mumps_cntl_1": 0.1,
}

#: Condensed default: MUMPS Cholesky of the SPD condensed matrix, null-pivot detection.
#: For large PD zones use ``{"ksp_type": "cg", "pc_type": "gamg", "ksp_rtol": 1e-12}``.
CONDENSED_OPTIONS: dict[str, Any] = {
    "ksp_type": "preonly",
    "pc_type": "cholesky",
    "pc_factor_mat_solver_type": "mumps",
    "mat_mumps_icntl_24": 1,
}


@dataclass
class HybridSolveInfo:
    """What a coupled solve reports.

    Attributes:
        method: ``"kkt"`` or ``"condensed"``.
        dofs: Sizes: ``"pd:<zone>"`` per PD block, ``"fe"`` (all FE dofs), ``"fe_free"``
            (without the supported ones), ``"multipliers"`` (3 per tied particle) and
            ``"system"`` (size of the matrix handed to PETSc).
        residual_equilibrium: ``|K U + B^T lambda - F| / |F|`` (2-norms, over the unsupported dofs).
        residual_constraint: ``|B U|`` (2-norm, length unit).
        constraint_relative: ``|B U| / |U|_max`` (dimensionless).
        times: Wall time per phase (s): ``coupling`` (tied layers and B, at model set-up),
            ``assemble_pd`` / ``assemble_fe`` (K^PD, K^FE, once per model), ``assemble`` (this
            solve's share: 0 once K is cached), ``system`` (KKT matrix or condensation), the
            PETSc phases of :class:`~dolfinx_pdcuf.solvers.SolveInfo` (``petsc_setup``,
            ``factor_setup``, ``solve``) and ``recover`` (U, lambda, residuals).
        solve: The inner solve's :class:`~dolfinx_pdcuf.solvers.SolveInfo`.
        scale: The scale s of B in the KKT matrix (1 for the condensed route).
        route: The registered solver route that produced it (set by
            :func:`dolfinx_pdcuf.coupling.routes.solve`; None for a direct method call).
    """

    method: str
    dofs: dict[str, int]
    residual_equilibrium: float
    residual_constraint: float
    constraint_relative: float
    times: dict[str, float] = field(default_factory=dict)
    solve: SolveInfo | None = None
    scale: float = 1.0
    route: str | None = None


@dataclass(frozen=True)
class PDSymmetry:
    """A PD block that is the half of a mirror-symmetric zone (a symmetry plane on one of its faces).

    The mirrored-ghost treatment: the whole zone (the block and its mirror image, ``full``) is
    assembled, and the block's displacements are extended to it by symmetry, ``u_full = T u``
    (a particle's mirror image moves as ``R u``, R the reflection, ``R = diag(-1, 1, 1)`` for
    the plane x = value). The block's stiffness is half the whole zone's energy on symmetric
    fields, ``K = T^T K_full T / 2`` (the half beam carries half the load), so every particle
    near the plane keeps the bonds it has across it in the whole zone. Particles on the plane
    (the node layout) get their normal component fixed, as symmetry demands.

    Attributes:
        axis: Normal of the plane (0: x, 2: z).
        value: The plane's position.
        full: The whole (mirrored) zone's block.
        T: Extension map (3 N_full, 3 N_half), CSR.
        full_of: Full-block index of every half particle (N_half,).
        mirror_of: Full-block index of every half particle's mirror image (N_half,; the same
            particle for those on the plane).
        fixed: Local dofs fixed by the symmetry (the normal component on the plane).
    """

    axis: int
    value: float
    full: PDBlock
    T: sp.csr_array
    full_of: npt.NDArray[np.int64]
    mirror_of: npt.NDArray[np.int64]
    fixed: npt.NDArray[np.int64]


def mirror_pd_block(half: PDBlock, full: PDBlock, axis: int, value: float) -> PDSymmetry:
    """The symmetry map between a half block and the block of the whole mirrored zone.

    Args:
        half: The block on one side of the plane (its particles on the plane included).
        full: The block of the half zone and its mirror image, on a grid symmetric about the plane.
        axis: The plane's normal (0, 1 or 2).
        value: The plane's position.

    Raises:
        InputError: If the two particle sets are not mirror images of each other on one grid
            (the half is not one side of the whole, or the grids are offset).
    """
    dx = half.dx
    tol = 1e-6 * dx
    base = full.x.min(axis=0)

    def keys(x: npt.NDArray[np.float64]) -> npt.NDArray[np.int64]:
        k = np.round((x - base) / (0.5 * dx)).astype(np.int64)
        return (k[:, 0] * (1 << 21) + k[:, 1]) * (1 << 21) + k[:, 2]

    kf = keys(full.x)
    order = np.argsort(kf)

    def find(x: npt.NDArray[np.float64]) -> npt.NDArray[np.int64]:
        k = keys(x)
        pos = np.clip(np.searchsorted(kf[order], k), 0, kf.size - 1)
        idx = order[pos]
        if np.any(kf[idx] != k) or np.any(np.abs(full.x[idx] - x) > tol):
            raise InputError(
                f"PD zone {half.zone.name!r}: the particles of the half zone and their mirror images about "
                f"{'xyz'[axis]} = {value:g} are not particles of the whole zone; the symmetry plane must lie on a "
                "grid plane of the zone (a face of its core box).")
        return idx

    xm = half.x.copy()
    xm[:, axis] = 2.0 * value - xm[:, axis]
    full_of, mirror_of = find(half.x), find(xm)
    n_h, n_f = half.n_particles, full.n_particles
    if np.unique(np.concatenate([full_of, mirror_of])).size != n_f:
        raise InputError(f"PD zone {half.zone.name!r}: the whole zone about {'xyz'[axis]} = {value:g} has particles "
                         "that mirror no particle of the half zone; the zone must be symmetric about the plane.")
    sign = np.ones(3)
    sign[axis] = -1.0
    c = np.arange(3)
    on_plane = np.abs(half.x[:, axis] - value) <= tol
    rows = [(3 * full_of[:, None] + c).ravel(), (3 * mirror_of[~on_plane][:, None] + c).ravel()]
    cols = [(3 * np.arange(n_h)[:, None] + c).ravel(), (3 * np.flatnonzero(~on_plane)[:, None] + c).ravel()]
    vals = [np.ones(3 * n_h), np.tile(sign, int((~on_plane).sum()))]
    T = sp.csr_array(sp.coo_array((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                                  shape=(3 * n_f, 3 * n_h)))
    fixed = (3 * np.flatnonzero(on_plane) + axis).astype(np.int64)
    return PDSymmetry(axis, float(value), full, T, full_of.astype(np.int64), mirror_of.astype(np.int64), fixed)


@dataclass(frozen=True)
class _ResolvedTie:
    tie: Tie
    block: int
    beam: int
    particles: npt.NDArray[np.int64]
    interface: Interface


class HybridModel:
    """PD blocks glued to CUF beams by Lagrange multipliers (docs/method/coupling.md).

    Args:
        beam_model: The beams with their supports and FE loads.
        pd_blocks: The PD blocks (one per zone).
        ties: One :class:`~dolfinx_pdcuf.coupling.ties.Tie` per (zone, beam) interface.
        pd_loads: Optional force vector (3 N_b,) per PD block (None: unloaded).
        comm: Communicator of the solve: the system is distributed over its ranks (every rank
            builds the same model).
        pd_symmetry: Optional :class:`PDSymmetry` per PD block (None: none): the block is the
            half of a zone cut by a symmetry plane of the (half) beams.

    Raises:
        InputError: Before any assembly or factorisation, if a PD zone is tied to no beam (it
            would float), a part of the structure (beams and zones joined by ties) has no
            support, a tie names an unknown block or beam, a particle is tied twice, the beam
            model has no supports, or a tied particle lies outside the beam (see
            :mod:`dolfinx_pdcuf.coupling.ties`).
    """

    def __init__(
        self,
        beam_model: BeamModel,
        pd_blocks: Sequence[PDBlock],
        ties: Sequence[Tie],
        pd_loads: Sequence[npt.ArrayLike | None] | None = None,
        comm: MPI.Comm = MPI.COMM_SELF,
        pd_symmetry: Sequence[PDSymmetry | None] | None = None,
    ) -> None:
        if not isinstance(beam_model, BeamModel):
            raise InputError(f"HybridModel: beam_model is a {type(beam_model).__name__}, expected a BeamModel.")
        self.beam_model = beam_model
        self.blocks = list(pd_blocks)
        if not self.blocks:
            raise InputError("HybridModel: no PD blocks given; for a pure-FE model use BeamModel.solve().")
        for b in self.blocks:
            if not isinstance(b, PDBlock):
                raise InputError(f"HybridModel: pd_blocks holds a {type(b).__name__}, expected PDBlock instances.")
        self.comm = comm
        if not beam_model.supports:
            raise InputError(
                "HybridModel: the beam model has no supports, so the coupled structure is free to move rigidly "
                "and K is singular; add e.g. Clamp(y=0.0) to the BeamModel.")
        self.ties = [self._resolve(t) for t in ties]
        tied_blocks = {r.block for r in self.ties}
        for bi, b in enumerate(self.blocks):
            if bi not in tied_blocks:
                raise InputError(
                    f"HybridModel: PD zone {b.zone.name!r} (block {bi}) is tied to no beam, so it floats (K^PD has "
                    "6 rigid-body modes and the coupled system is singular). Add a Tie(block=..., beam=...) "
                    "for each beam end on its faces, or remove the zone.")
        for bi in tied_blocks:
            ps = np.concatenate([r.particles for r in self.ties if r.block == bi])
            uniq, counts = np.unique(ps, return_counts=True)
            if np.any(counts > 1):
                k = int(uniq[counts > 1][0])
                raise InputError(
                    f"HybridModel: particle {k} at {tuple(self.blocks[bi].x[k])} of PD zone "
                    f"{self.blocks[bi].zone.name!r} is tied by more than one Tie (B would lose full row rank); "
                    "make the tied layers disjoint (reduce the thickness).")
        self._check_supported()
        if pd_loads is None:
            pd_loads = [None] * len(self.blocks)
        if len(pd_loads) != len(self.blocks):
            raise InputError(f"HybridModel: {len(pd_loads)} PD load vectors for {len(self.blocks)} blocks.")
        self.pd_loads: list[npt.NDArray[np.float64]] = []
        for b, f in zip(self.blocks, pd_loads):
            v = np.zeros(b.n_dofs) if f is None else np.asarray(f, dtype=np.float64).reshape(-1)
            if v.shape != (b.n_dofs,) or not np.all(np.isfinite(v)):
                raise InputError(
                    f"HybridModel: the load of PD zone {b.zone.name!r} has shape {v.shape} (or non-finite values); "
                    f"expected ({b.n_dofs},) finite values, interleaved 3 i + c.")
            self.pd_loads.append(v)
        self.pd_symmetry = list(pd_symmetry) if pd_symmetry is not None else [None] * len(self.blocks)
        if len(self.pd_symmetry) != len(self.blocks) or not all(
                s is None or (isinstance(s, PDSymmetry) and s.T.shape[1] == b.n_dofs)
                for s, b in zip(self.pd_symmetry, self.blocks)):
            raise InputError(f"HybridModel: pd_symmetry must hold one PDSymmetry (of the block's size) or None per PD "
                             f"block ({len(self.blocks)}), got {pd_symmetry!r}.")
        self.pd_offsets = np.concatenate([[0], np.cumsum([b.n_dofs for b in self.blocks])]).astype(np.int64)
        # normal dofs on symmetry planes, but those of tied particles (the tie makes them follow the
        # beam, which has the same symmetry: fixing them too would leave an empty row in B)
        self._pd_fixed = np.zeros(0, dtype=np.int64)
        for bi, sym in enumerate(self.pd_symmetry):
            if sym is not None:
                tied = [3 * r.particles[:, None] + np.arange(3) for r in self.ties if r.block == bi]
                keep = np.setdiff1d(sym.fixed, np.concatenate([t.ravel() for t in tied]) if tied else [])
                self._pd_fixed = np.concatenate([self._pd_fixed, self.pd_offsets[bi] + keep]).astype(np.int64)
        self.fe_offset = int(self.pd_offsets[-1])
        self.num_dofs = self.fe_offset + beam_model.num_dofs
        self.times: dict[str, float] = {}
        t0 = time.perf_counter()
        B, self.tie_rows = coupling_matrix(
            self.blocks, beam_model.beams, self.pd_offsets, self.fe_offset + beam_model.offsets,
            [(r.block, r.beam, r.particles) for r in self.ties])
        self._slaves = self._tied_pd_dofs(B)
        slaves, G = beam_model.joint_constraints()
        if slaves.size:
            # Joints between beams (BeamModel.joint_constraints): rows u_s - G u = 0 after the
            # tie rows, with the tie rows' FE part rewritten on the joints' masters (B Z), so that
            # every slave dof (tied PD dof or joint slave) appears in its own row only.
            nfe = beam_model.num_dofs
            Zj = sp.block_diag([sp.eye_array(self.fe_offset), beam_model.joint_map()], format="csr")
            S = sp.csr_array(sp.coo_array((np.ones(slaves.size), (np.arange(slaves.size), slaves)),
                                          shape=(slaves.size, nfe)))
            J = sp.hstack([sp.csr_array((slaves.size, self.fe_offset)), S - G], format="csr")
            B = sp.csr_array(sp.vstack([B @ Zj, J], format="csr"))
            self._slaves = np.concatenate([self._slaves, self.fe_offset + slaves])
        self.B = index32(B)
        self.times["coupling"] = time.perf_counter() - t0
        self._K: sp.csr_array | None = None
        self._F: npt.NDArray[np.float64] | None = None
        self._system: CoupledSystem | None = None

    def system(self, stiffness: bool = True) -> CoupledSystem:
        """The assembled problem distributed over ``comm`` (cached).

        See :class:`~dolfinx_pdcuf.coupling.system.CoupledSystem`.

        Args:
            stiffness: When the system is made here, assemble its rows of K now (False: when
                first asked, or in pieces by a condensation that releases them).
        """
        if self._system is None:
            self._system = CoupledSystem(self, stiffness=stiffness)
        return self._system

    def _check_supported(self) -> None:
        """Every connected part (beams and PD zones joined by ties) must hold a supported beam.

        Raises:
            InputError: Naming the beams and zones of an unsupported part (it would move rigidly
                and the factorisation would meet null pivots).
        """
        nb = len(self.beam_model.beams)
        # beams first, then PD blocks; joined by ties and by beam joints
        edges = [(nb + r.block, r.beam) for r in self.ties]
        edges += [(g[0], i) for g in self.beam_model.joint_groups() for i in g[1:]]
        part = connected_parts(nb + len(self.blocks), edges)
        fixed = self.beam_model.constrained_dofs()
        off = self.beam_model.offsets
        supported = {part[i] for i in range(nb) if np.any((fixed >= off[i]) & (fixed < off[i + 1]))}
        free_parts: dict[int, list[str]] = {}
        for i in range(nb + len(self.blocks)):
            if part[i] not in supported:
                name = (f"beam {self.beam_model.beams[i].name!r}" if i < nb
                        else f"PD zone {self.blocks[i - nb].zone.name!r}")
                free_parts.setdefault(int(part[i]), []).append(name)
        if free_parts:
            names = next(iter(free_parts.values()))
            raise InputError(
                f"HybridModel: {', '.join(names)} form a part with no support and no tie to a supported beam, "
                "so it can move rigidly and the coupled system is singular. Add a support or a Tie.")

    def _resolve(self, tie: Tie) -> _ResolvedTie:
        if not isinstance(tie, Tie):
            raise InputError(f"HybridModel: ties holds a {type(tie).__name__}, expected Tie instances.")
        if isinstance(tie.block, str):
            hits = [i for i, b in enumerate(self.blocks) if b.zone.name == tie.block]
            if len(hits) != 1:
                raise InputError(
                    f"{tie}: {len(hits)} PD blocks are named {tie.block!r} (zones: "
                    f"{[b.zone.name for b in self.blocks]}); name zones uniquely or tie by index.")
            bi = hits[0]
        else:
            bi = int(tie.block)
            if not 0 <= bi < len(self.blocks):
                raise InputError(f"{tie}: block index {bi} out of range; the model has {len(self.blocks)} PD blocks.")
        beam = self.beam_model.beam(tie.beam)
        mi = self.beam_model.beam_index(beam)
        block = self.blocks[bi]
        if tie.particles is not None:
            if tie.particles.max() >= block.n_particles:
                raise InputError(f"{tie}: particle index {tie.particles.max()} out of range for PD zone "
                                 f"{block.zone.name!r} ({block.n_particles} particles).")
            return _ResolvedTie(tie, bi, mi, tie.particles,
                                Interface(y=float("nan"), side=0, overlap=float(tie.thickness)))
        return _ResolvedTie(tie, bi, mi, tied_particles(block, beam, tie.thickness),
                            find_interface(block, beam))

    # ------------------------------------------------------------------ layout
    def block_dofs(self, b: int) -> slice:
        """Global dofs of PD block b."""
        return slice(int(self.pd_offsets[b]), int(self.pd_offsets[b + 1]))

    @property
    def fe_dofs(self) -> slice:
        """Global dofs of the FE part."""
        return slice(self.fe_offset, self.num_dofs)

    @property
    def num_multipliers(self) -> int:
        """3 per tied particle, plus 3 per coarse-side term of every beam joint."""
        return int(self.B.shape[0])

    def dof_counts(self) -> dict[str, int]:
        """Dofs per block (PD zones by name, FE, multipliers)."""
        out = {f"pd:{b.zone.name}": b.n_dofs for b in self.blocks}
        out["fe"] = self.beam_model.num_dofs
        out["fe_free"] = self.beam_model.num_dofs - int(self.beam_model.constrained_dofs().size)
        out["multipliers"] = self.num_multipliers
        return out

    def constrained_dofs(self) -> npt.NDArray[np.int64]:
        """Global dofs fixed by the beam supports and by the symmetry planes of PD blocks."""
        return np.concatenate([self._pd_fixed, self.fe_offset + self.beam_model.constrained_dofs()]).astype(np.int64)

    def tied_dofs(self) -> npt.NDArray[np.int64]:
        """The slave dof of every row of B (its ``+1`` entry, in no other row), in row order:
        the tied PD dofs, then the coarse-side FE dofs of the beam joints.
        """
        return self._slaves

    def _tied_pd_dofs(self, B: sp.csr_array) -> npt.NDArray[np.int64]:
        pd_part = B[:, : self.fe_offset].tocoo()
        d = np.empty(B.shape[0], dtype=np.int64)
        d[pd_part.row] = pd_part.col
        return d

    def rigid_body_modes(self) -> npt.NDArray[np.float64] | None:
        """The 6 rigid-body motions of the whole coupled structure, (6, num_dofs), or None.

        PD particles: ``t`` and ``e_a x (x - c)``; beams: the matching generalised coefficients
        (:func:`beam_rigid_modes`); c is the mean particle position. They satisfy ``B R^T = 0``
        and serve as the GAMG near null space of the condensed system. None if some beam's
        expansion cannot represent a rigid rotation.
        """
        c = np.mean(np.concatenate([b.x for b in self.blocks]), axis=0)
        R = np.zeros((6, self.num_dofs))
        for bi, b in enumerate(self.blocks):
            R[:, self.block_dofs(bi)] = rigid_body_motions(b.x, c).reshape(6, -1)
        off = self.fe_offset + self.beam_model.offsets
        for i, beam in enumerate(self.beam_model.beams):
            Rf = beam_rigid_modes(beam, c)
            if Rf is None:
                return None
            R[:, off[i]:off[i + 1]] = Rf
        return R

    # ------------------------------------------------------------------ operators
    def pd_stiffness(self, b: int) -> sp.csr_array:
        """K^PD of block b, without the bonds among tied particles where a tie asks for it.

        A pair-stencil K loses the blocks of the bonds with both ends tied
        (:func:`~dolfinx_pdcuf.peridynamics.stiffness.remove_bonds_among`); a material with its
        own assembly that defines ``stiffness_without`` (LPS: the energy of the tied particles'
        families, :meth:`~dolfinx_pdcuf.peridynamics.lps.LPSAssembly.stiffness_without`) gives
        the reduced K itself.
        """
        sym = self.pd_symmetry[b]
        drop = self._drop_sets(b)
        if sym is not None:  # the bonds are dropped in the whole zone (mirror images of tied particles are tied)
            drop = [np.unique(np.concatenate([sym.full_of[p], sym.mirror_of[p]])) for p in drop]
        blk = self.blocks[b] if sym is None else sym.full
        without = getattr(blk.assembly, "stiffness_without", None)  # a material's own rule (LPS), else pair blocks
        if drop and blk.assembly is not None and without is None:
            # remove_bonds_among is right for a sum of bond blocks only (on an LPS K it made the
            # coupled system indefinite): a material with its own assembly must say how.
            raise InputError(
                f"PD zone {blk.zone.name!r}: its material {blk.material.name!r} assembles K^PD itself, and its "
                "assembly has no stiffness_without(tied) to drop the energy of the tied particles that the beam "
                "already carries. Implement it (see peridynamics.material.PDAssembly), or keep the tied bonds "
                "with Tie(..., tied_bonds='keep') (the overlap's stiffness is then counted twice).")
        if self._from_stencil(b, drop):
            # the pair stencil straight into scalar CSR, the tied bonds never stored
            return self.pd_stiffness_rows(b, np.arange(blk.n_dofs))
        if drop and without is not None:
            K = without(np.unique(np.concatenate(drop)))
        else:
            K = blk.stiffness_scipy()  # BSR 3x3; one conversion at the end
            for p in drop:
                K = remove_bonds_among(K, p)
        if sym is None:
            return sp.csr_array(K)
        return sp.csr_array(0.5 * (sym.T.T @ (sp.csr_array(K) @ sym.T)))

    def _from_stencil(self, b: int, drop: list[npt.NDArray[np.int64]]) -> bool:
        """Whether K^PD of block b comes straight from the pair stencil (:meth:`pd_stiffness_rows`): a
        bond-based zone without a symmetry plane whose tied sets ``drop`` are disjoint.
        """
        return self.pd_symmetry[b] is None and self.blocks[b].assembly is None and _disjoint(drop)

    def _drop_sets(self, b: int) -> list[npt.NDArray[np.int64]]:
        """The tied particles of block b whose mutual bonds :meth:`pd_stiffness` drops, one set per tie."""
        return [r.particles for r in self.ties if r.block == b and r.tie.drops_tied_bonds(r.interface)]

    def pd_stiffness_rows(self, b: int, dofs: npt.NDArray[np.int64]) -> sp.csr_array:
        """The rows ``dofs`` (block-local, ascending) of :meth:`pd_stiffness`, CSR (len(dofs), block dofs).

        What one rank of a distributed model assembles of block b: for a pair-stencil zone
        (bond-based, no symmetry plane, ties dropping bonds among disjoint particle sets) the rows of the
        rank's particles straight from the stencil
        (:func:`~dolfinx_pdcuf.peridynamics.stiffness.assemble_csr_rows`, 4.5 SpMV-equivalents
        for the whole S2 zones against 35 for the BSR path); otherwise the rows of the whole
        block's matrix.

        Raises:
            InputError: If ``dofs`` does not hold whole particles (3 i, 3 i + 1, 3 i + 2).
        """
        part = self.pd_rows_part(b, dofs)
        return part.matrix() if isinstance(part, StencilRows) else part

    def pd_rows_part(self, b: int, dofs: npt.NDArray[np.int64]) -> StencilRows | sp.csr_array:
        """:meth:`pd_stiffness_rows` as a part of :func:`~dolfinx_pdcuf.linalg.stack_rows`: for a pair-stencil
        zone the planned assembly (:class:`~dolfinx_pdcuf.peridynamics.stiffness.StencilRows`, written straight
        into the stacked matrix), otherwise the rows.
        """
        dofs = np.asarray(dofs, dtype=np.int64)
        blk = self.blocks[b]
        drop = self._drop_sets(b)
        if self._from_stencil(b, drop):
            parts = dofs[::3] // 3
            if dofs.size % 3 or not np.array_equal(dofs, (3 * parts[:, None] + np.arange(3)).ravel()):
                raise InputError(f"pd_stiffness_rows: the rows of PD zone {blk.zone.name!r} must be whole particles "
                                 "(3 i, 3 i + 1, 3 i + 2 for each particle i, ascending).")
            return StencilRows(blk.neighbours, blk.blocks, parts, blk.zone.surface_correction, blk.surface,
                               dropped=drop or None)
        K = sp.csr_array(self.pd_stiffness(b))
        return K if np.array_equal(dofs, np.arange(K.shape[0])) else sp.csr_array(K[dofs])

    def stiffness(self) -> sp.csr_array:
        """K = diag(K^PD_0, ..., K^PD_n, K^FE) in the global layout, whole on this rank (cached).

        The solves use :meth:`system` (each rank its rows); this is the whole matrix for
        inspection (on N ranks every rank assembles all of it).
        """
        if self._K is None:
            t0 = time.perf_counter()
            # a pair-stencil block is planned here and written straight into K (no copy of K^PD)
            parts = [self.pd_rows_part(b, np.arange(blk.n_dofs)) for b, blk in enumerate(self.blocks)]
            t1 = time.perf_counter()
            # K^FE's rows straight from the beams (nothing cached there: K holds them once)
            parts.append(self.beam_model.stiffness_rows(0, self.beam_model.num_dofs))
            t2 = time.perf_counter()
            self._K = block_diag_csr(parts)
            self.times["assemble_pd"] = t1 - t0 + time.perf_counter() - t2  # the writing of K is the PD rows'
            self.times["assemble_fe"] = t2 - t1
        return self._K

    def free_stiffness(self) -> None:
        """Drop the cached whole K (:meth:`stiffness` assembles it again when asked)."""
        self._K = None

    def load_vector(self) -> npt.NDArray[np.float64]:
        """F = [F^PD_0, ..., F^FE] (cached)."""
        if self._F is None:
            self._F = np.concatenate([*self.pd_loads, self.beam_model.load_vector()])
        return self._F

    def _free(self, also: npt.NDArray[np.int64] | None = None) -> npt.NDArray[np.int64]:
        """The dofs not fixed by a support (nor in ``also``), ascending (a mask: setdiff1d's sort cost 0.4 s on S2)."""
        keep = np.ones(self.num_dofs, dtype=bool)
        keep[self.constrained_dofs()] = False
        if also is not None:
            keep[also] = False
        return np.flatnonzero(keep).astype(np.int64)

    # ------------------------------------------------------------------ solves
    def kkt_system(self, scale: float | None = None
                   ) -> tuple[sp.csr_array, npt.NDArray[np.float64], npt.NDArray[np.int64], float]:
        """The scaled saddle-point matrix ``[[K_ff, s B_f^T], [s B_f, 0]]`` and its right-hand side.

        ``_f``: the unsupported dofs. The multiplier block is stored as an explicit zero
        diagonal, so the sparsity pattern has a full diagonal (PETSc's own factorisations and
        ILU need it; MUMPS does not).

        Args:
            scale: The scale s of B; default the median of the diagonal of K_ff, so that the
                two blocks have similar magnitude.

        Returns:
            The matrix (CSR), the right-hand side ``[F_f, 0]``, the unsupported dofs, s.

        Raises:
            InputError: If ``scale`` is not a finite positive number.
        """
        K, F = self.stiffness(), self.load_vector()
        free = self._free()
        Kff = sp.csr_array(K[free][:, free])
        Bf = sp.csr_array(self.B[:, free])
        s = float(np.median(np.abs(Kff.diagonal()))) if scale is None else float(scale)
        if not (np.isfinite(s) and s > 0):
            raise InputError(f"solve_kkt: scale = {scale!r} must be a finite positive number.")
        nm = Bf.shape[0]
        zero = sp.csr_array(sp.coo_array((np.zeros(nm), (np.arange(nm), np.arange(nm))), shape=(nm, nm)))
        A = sp.csr_array(sp.bmat([[Kff, s * Bf.T], [s * Bf, zero]], format="csr"))
        return A, np.concatenate([F[free], np.zeros(nm)]), free, s

    def solve_kkt(
        self,
        petsc_options: Mapping[str, Any] | None = None,
        petsc_options_prefix: str = "pdcuf_kkt_",
        scale: float | None = None,
        refine: bool | None = None,
    ) -> HybridSolution:
        """Solve the saddle-point system ``[[K, s B^T], [s B, 0]] [U, mu] = [F, 0]``, lambda = s mu.

        docs/method/coupling.md. One PETSc AIJ matrix (see :meth:`kkt_system`), factorised by
        MUMPS LU (:data:`KKT_OPTIONS`); residual check and refinement as in
        :func:`~dolfinx_pdcuf.solvers.solve_linear`.

        Args:
            petsc_options: Overrides of :data:`KKT_OPTIONS` (option names without the prefix).
            petsc_options_prefix: Options prefix of the KSP.
            scale: The scale s of B; default the median of the diagonal of K (free dofs).
            refine: Refine with the residual of the coupled equations in extended precision
                (docs/method/coupling.md, "Refinement in extended precision"; default: when the
                solve is direct, as by default).

        Returns:
            The solution.

        Raises:
            SingularSystemError: If the factorisation finds null pivots or fails.
        """
        same_on_all_ranks(self.comm, _options_key(petsc_options, scale, refine), "the options of solve_kkt")
        options = {**KKT_OPTIONS, **(petsc_options or {})}
        refine = _refine(refine, options)
        t0 = time.perf_counter()
        system = self.system()
        t1 = time.perf_counter()
        A, rhs, lay, free, s = system.kkt(scale)
        t2 = time.perf_counter()
        residual = system.kkt_residual(free, s, lay) if refine else None
        try:
            xv, info = solve_petsc(A, rhs, options, petsc_options_prefix, what="coupled KKT system",
                                   residual=residual)
        finally:
            A.destroy()
            rhs.destroy()
        x = lay.gather(xv)
        xv.destroy()
        t3 = time.perf_counter()
        U = np.zeros(self.num_dofs)
        U[free] = x[: free.size]
        lam = s * x[free.size:]
        times = {**self.times, **system.times, "assemble": t1 - t0, "system": t2 - t1, **info.times, "recover": 0.0}
        return self._solution("kkt", U, lam, info, times, lay.n, s, t3)

    def condensation(self) -> tuple[sp.csr_array, npt.NDArray[np.int64]]:
        """The map u = Z v from the independent dofs v to all dofs (supported ones included, as 0).

        Independent dofs: the unsupported dofs minus the tied PD dofs. A tied dof d (row r of
        B, ``B_rd = 1``) is ``u_d = -sum_{c != d} B_rc u_c = E(x_k) U^FE``.

        Returns:
            Z (num_dofs, n_indep) as CSR and the global indices of the independent dofs.
        """
        tied = self.tied_dofs()
        indep = self._free(also=tied)
        n = self.num_dofs
        S = sp.csr_array(sp.coo_array((np.ones(indep.size), (indep, np.arange(indep.size))),
                                      shape=(n, indep.size)))
        P = sp.csr_array(sp.coo_array((np.ones(tied.size), (tied, np.arange(tied.size))),
                                      shape=(n, tied.size)))
        Z = index32(S - P @ (self.B @ S))
        return Z, indep

    def solve_condensed(
        self,
        petsc_options: Mapping[str, Any] | None = None,
        petsc_options_prefix: str = "pdcuf_cond_",
        near_nullspace: bool | None = None,
        refine: bool | None = None,
    ) -> HybridSolution:
        """Eliminate the tied PD dofs and solve the SPD system ``Z^T K Z v = Z^T F``.

        The multipliers are the reactions at the tied particles, ``lambda = F_T - (K U)_T``,
        which is the PD row of ``K U + B^T lambda = F`` (same sign as :meth:`solve_kkt`).
        The routes of :mod:`dolfinx_pdcuf.coupling.routes` call it with their options
        (``"condensed"``: MUMPS Cholesky, ``"condensed-gamg"``: CG + GAMG); the geometric
        multigrid is the route ``"condensed-gmg"``.

        Args:
            petsc_options: Overrides of :data:`CONDENSED_OPTIONS`, e.g.
                ``{"ksp_type": "cg", "pc_type": "gamg", "pc_gamg_threshold": 0.01, "ksp_rtol": 1e-12}``.
            petsc_options_prefix: Options prefix of the KSP.
            near_nullspace: Attach the rigid-body motions of the structure restricted to the
                independent dofs (:meth:`rigid_body_modes`) as the near null space (what an
                algebraic multigrid needs); default: when ``pc_type`` is ``"gamg"``.
            refine: As in :meth:`solve_condensed_system`.

        Returns:
            The solution.

        Raises:
            InputError: For ``pc_type = "mg"``: the geometric multigrid needs its hierarchy,
                which the route ``"condensed-gmg"`` builds.
        """
        options = {**CONDENSED_OPTIONS, **(petsc_options or {})}
        if options.get("pc_type") == "mg":
            raise InputError("solve_condensed: pc_type='mg' needs the multigrid hierarchy; use the route "
                             "'condensed-gmg' (dolfinx_pdcuf.coupling.routes.solve(model, 'condensed-gmg') or "
                             "SceneModel.solve(route='condensed-gmg')).")
        return self.solve_condensed_system(options, petsc_options_prefix, near_nullspace=near_nullspace,
                                           refine=refine)

    def solve_condensed_system(
        self,
        options: Mapping[str, Any],
        petsc_options_prefix: str = "pdcuf_cond_",
        near_nullspace: bool | None = None,
        ksp_setup: Any = None,
        method: str = "condensed",
        refine: bool | None = None,
        symmetric_storage: bool = False,
    ) -> HybridSolution:
        """The condensed solve on :meth:`system` (every route that condenses comes here).

        Args:
            options: The PETSc options (complete: no defaults are added).
            petsc_options_prefix: Options prefix of the KSP.
            near_nullspace: As in :meth:`solve_condensed`.
            ksp_setup: None, or ``ksp_setup(system, Kc_rows, indep, layout)`` returning
                ``(callback, times, extra_dofs)``: the callback is called on the KSP before
                ``setFromOptions`` (the multigrid hierarchy), ``times`` are added to the
                solution's, ``extra_dofs`` to its ``info.dofs``.
            method: The ``info.method`` of the solution.
            refine: Refine with the residual ``Z^T (F - K Z v)`` in extended precision, and
                recover lambda in it (docs/method/coupling.md, "Refinement in extended
                precision"; default: when the solve is direct).
            symmetric_storage: Hand Kc to PETSc as SBAIJ, its upper triangle only
                (:func:`~dolfinx_pdcuf.coupling.system.petsc_symmetric_from_rows`: half the
                memory, products 1.7 times faster; on N ranks an operator on the condensation's
                rows, :class:`~dolfinx_pdcuf.coupling.system.SBAIJOperator`: for solvers that
                need only products and the diagonal, as CG with the geometric multigrid; GAMG
                needs AIJ).

        Returns:
            The solution.
        """
        # before the first collective operation: options that differ between the ranks would
        # send them down different paths (e.g. a near null space built on some only)
        same_on_all_ranks(self.comm, _options_key(options, near_nullspace, method, refine, symmetric_storage),
                          "the options of the condensed solve")
        refine = _refine(refine, options)
        t0 = time.perf_counter()
        # without refinement K is not read again before the recovery, which needs only the rows
        # release_stiffness keeps: a new system then forms K's rows in pieces inside the condensation
        system = self.system(stiffness=refine)
        t1 = time.perf_counter()
        in_pieces = not (refine or system.holds_stiffness)
        # as PETSc holds them: on N ranks split by column owner, for SBAIJ their upper triangle
        Z, indep, lay, Kc_rows, Fc = system.condensed(split=True, triangles=symmetric_storage, release=not refine)
        t2 = time.perf_counter()
        # K's rows formed in pieces by the condensation count as the assembly's
        inside = sum(system.times[k] for k in ("assemble_pd", "assemble_fe")) if in_pieces else 0.0
        times = {**self.times, **system.times, "assemble": t1 - t0 + inside, "system": t2 - t1 - inside}
        callback, extra = None, {}
        if ksp_setup is not None:  # first: its products' temporaries and PETSc's copy of Kc are not held at once
            callback, t_mg, extra = ksp_setup(system, Kc_rows, indep, lay)
            times.update(t_mg)
        t3 = time.perf_counter()
        Kc = petsc_symmetric_from_rows(Kc_rows, lay, sbaij=symmetric_storage, in_place=True)
        del Kc_rows
        t4 = time.perf_counter()
        times["system"] += t4 - t3  # the hand-over to PETSc is part of the condensation
        nns = None
        if near_nullspace or (near_nullspace is None and options.get("pc_type") == "gamg"):
            R = self.rigid_body_modes()
            nns = None if R is None else linalg_near_nullspace(R[:, indep][:, lay.owned], self.comm, template=Kc)
        times["near_nullspace"] = time.perf_counter() - t4
        b = lay.vec(Fc)
        Kcv = None
        try:
            vv, info = solve_petsc(Kc, b, options, petsc_options_prefix, near_nullspace=nns,
                                   what="condensed coupled system" + (" (GMG)" if ksp_setup is not None else ""),
                                   ksp_setup=callback, residual=system.condensed_residual(Z, lay) if refine else None)
            if not refine:  # Kc v for the recovery of K U (K is released)
                y = Kc.createVecLeft()
                Kc.mult(vv, y)
                Kcv = lay.gather(y)
                y.destroy()
        finally:
            Kc.destroy()
            b.destroy()
            if nns is not None:
                nns.destroy()
        v = lay.gather(vv)
        vv.destroy()
        sol = self.condensed_solution(Z, v, info, times, extended=refine, Kcv=Kcv)
        sol.info.method = method
        sol.info.dofs.update(extra)
        return sol

    def condensed_system(self) -> tuple[sp.csr_array, npt.NDArray[np.int64], sp.csr_array,
                                         npt.NDArray[np.float64], dict[str, float]]:
        """The condensed SPD system ``Z^T K Z v = Z^T F`` (:meth:`condensation`).

        The whole matrix on this rank (serial use: crack growth, inspection); the
        distributed solves take each rank's rows from :meth:`system`.

        Returns:
            Z, the independent dofs, ``Kc = Z^T K Z`` (CSR), ``Fc = Z^T F`` and the times of
            the phases so far (the model's own, ``assemble`` and ``system``).

        Raises:
            InputError: On a communicator of more than one rank.
        """
        if self.comm.size > 1:
            raise InputError(f"condensed_system: the whole condensed matrix on one rank of {self.comm.size}; use "
                             "system().condensed() for each rank's rows (or a route, which does).")
        t0 = time.perf_counter()
        system = self.system()
        t1 = time.perf_counter()
        Z, indep, _, Kc, Fc = system.condensed()
        return Z, indep, Kc, Fc, {**self.times, **system.times, "assemble": t1 - t0,
                                  "system": time.perf_counter() - t1}

    def condensed_solution(self, Z: sp.csr_array, v: npt.NDArray[np.float64], info: SolveInfo,
                           times: dict[str, float], extended: bool = False,
                           Kcv: npt.NDArray[np.float64] | None = None) -> HybridSolution:
        """The solution from the condensed unknowns v: ``U = Z v`` and the multipliers as the
        reactions at the slave dofs, ``lambda = F_s - (K U)_s`` (with ``extended``, U and that
        difference formed in extended precision before they are rounded).

        With ``Kcv = Kc v`` (replicated), K U is not formed from K (which the solve may have
        released, :meth:`~dolfinx_pdcuf.coupling.system.CoupledSystem.release_stiffness`): at
        the tied dofs from their rows of K, at the other free dofs as
        ``(K U)_I = Kc v - Z_T^T (K U)_T`` (since ``Kc v = Z^T K U``), which is all that the
        residual of the coupled equations reads.
        """
        t3 = time.perf_counter()
        tied = self.tied_dofs()
        system = self.system()
        KU = None
        if extended:
            Ue = matvec_extended(Z, v)
            U = Ue.astype(np.float64)
            lam = system.residual_extended(Ue)[tied].astype(np.float64)
        else:
            F = self.load_vector()
            U = Z @ v
            if Kcv is None:
                KU = system.K_times(U)
                KU_t = KU[tied]
            else:  # K U whole: the kept rows at the tied and supported dofs, Kc v at the others
                KU_k = system.kept_times(U)
                KU_t = KU_k[: tied.size]
                KU = np.zeros(self.num_dofs)
                KU[tied] = KU_t
                KU[self.constrained_dofs()] = KU_k[tied.size:]
                KU[self._free(also=tied)] = Kcv - sp.csr_array(Z[tied]).T @ KU_t
            lam = F[tied] - KU_t
        times = {**times, **info.times, "recover": 0.0}
        return self._solution("condensed", U, lam, info, times, Z.shape[1], 1.0, t3, KU=KU)

    def _solution(self, method: str, U: npt.NDArray[np.float64], lam: npt.NDArray[np.float64],
                  info: SolveInfo, times: dict[str, float], n_system: int, scale: float,
                  t_recover: float, KU: npt.NDArray[np.float64] | None = None) -> HybridSolution:
        F = self.load_vector()
        free = self._free()
        KU = self.system().K_times(U) if KU is None else KU
        r = (KU + self.B.T @ lam - F)[free]
        nF = float(np.linalg.norm(F[free]))
        BU = float(np.linalg.norm(self.B @ U))
        umax = float(np.abs(U).max(initial=0.0))
        dofs = self.dof_counts()
        dofs["system"] = int(n_system)
        times["recover"] = time.perf_counter() - t_recover
        hinfo = HybridSolveInfo(
            method=method, dofs=dofs,
            residual_equilibrium=float(np.linalg.norm(r)) / (nF if nF > 0 else 1.0),
            residual_constraint=BU, constraint_relative=BU / (umax if umax > 0 else 1.0),
            times=times, solve=info, scale=scale)
        return HybridSolution(self, U, lam, hinfo, KU=KU)


def _disjoint(sets: list[npt.NDArray[np.int64]]) -> bool:
    """Whether no particle is in two of the tied sets (then one stencil pass drops all their bonds)."""
    if len(sets) <= 1:
        return True
    allp = np.concatenate(sets)
    return bool(np.unique(allp).size == allp.size)


def _refine(refine: bool | None, options: Mapping[str, Any]) -> bool:
    """Whether a solve refines with the residual in extended precision.

    A direct solve leaves an error of about cond(K) times the round-off of its factorisation
    (a few 1e-10 relative on the thin-walled S2 and S3), which also differs with the number of
    ranks (the pivot order does); CG stops at its tolerance. Refined with the residual of the
    coupled equations in extended precision (:func:`~dolfinx_pdcuf.solvers.solve_petsc`'s
    ``residual``), every route converges to the same solution to about 1e-13, on any number of
    ranks. Default (None): on for a direct solve (``ksp_type`` ``"preonly"``), where a step is
    one more forward and back substitution and the extended residual, off for an iterative one,
    where a step is another (looser) CG solve.

    Raises:
        InputError: If ``refine`` is not None, True or False.
    """
    if refine is None:
        return str(options.get("ksp_type", "")).lower() == "preonly"
    if not isinstance(refine, (bool, np.bool_)):
        raise InputError(f"refine = {refine!r}; expected True, False or None (the default: on for direct solves).")
    return bool(refine)


def _options_key(options: Mapping[str, Any] | None, *extra: Any) -> str:
    """A rank-independent text of a solve's options, for :func:`~dolfinx_pdcuf.coupling.layout.same_on_all_ranks`."""
    return repr((sorted((str(k), repr(v)) for k, v in dict(options or {}).items()), *map(repr, extra)))


class HybridSolution:
    """Solved coupled model: displacements of PD and FE, interface multipliers.

    Attributes:
        model: The :class:`HybridModel`.
        U: All dofs in the global layout (supported dofs are 0).
        lam: Multipliers, 3 per tied particle in the row order of B (force on the beam).
        info: The :class:`HybridSolveInfo`.

    ``KU`` (optional): K U over all dofs as the solve formed it; :meth:`beam_solution` takes
    K^FE U from it instead of assembling K^FE.
    """

    def __init__(self, model: HybridModel, U: npt.NDArray[np.float64], lam: npt.NDArray[np.float64],
                 info: HybridSolveInfo, KU: npt.NDArray[np.float64] | None = None) -> None:
        self.model = model
        self.U = U
        self.lam = lam
        self.info = info
        # K U over all dofs, as the solve formed it (the reactions read its FE part; None: from K^FE)
        self._KU = KU

    def pd_displacement(self, block: int = 0) -> npt.NDArray[np.float64]:
        """Particle displacements (N, 3) of a PD block."""
        return self.U[self.model.block_dofs(block)].reshape(-1, 3)

    @property
    def fe_dofs(self) -> npt.NDArray[np.float64]:
        """Generalised FE displacements (BeamModel layout)."""
        return self.U[self.model.fe_dofs]

    def beam_solution(self) -> BeamSolution:
        """The FE part as a :class:`~dolfinx_pdcuf.cuf.beam_model.BeamSolution` (evaluation, strains, reactions).

        Its residual forces ``K^FE U - F^FE - (B^T lambda)_FE`` are the support reactions.
        """
        m = self.model
        bm = m.beam_model
        Ufe = self.fe_dofs
        # K^FE U from the solve's K U (K is block diagonal): no K^FE assembled or held for it
        KU_fe = bm.stiffness() @ Ufe if self._KU is None else self._KU[m.fe_dofs]
        res = KU_fe - bm.load_vector() + (m.B.T @ self.lam)[m.fe_dofs]
        info = self.info.solve if self.info.solve is not None else SolveInfo(bm.num_dofs, 0.0, 0, 0)
        return BeamSolution(bm, Ufe, res, bm.constrained_dofs(), info)

    def multipliers(self, tie: int) -> npt.NDArray[np.float64]:
        """Multipliers (n_tied, 3) of tie ``tie``: the force each tied particle exerts on the beam."""
        return self.lam[self.model.tie_rows[tie]].reshape(-1, 3)

    def interface_force(self, tie: int) -> npt.NDArray[np.float64]:
        """Resultant (3,) of the multipliers of a tie: the force the PD zone exerts on the beam there."""
        return self.multipliers(tie).sum(axis=0)

    def tied_particles(self, tie: int) -> npt.NDArray[np.int64]:
        """Particle indices of a tie, in the order of :meth:`multipliers`."""
        return self.model.ties[tie].particles
