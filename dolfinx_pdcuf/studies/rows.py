"""Rows of model comparisons: one solved scene per row, one record schema, errors against a reference.

A study (a demo's comparison table, a trade-off sweep of :mod:`.sweep`) measures models side
by side, one *row* per model. Every row has the schema :class:`Row`, a dict with fixed keys
for the dofs per block, the wall time per phase, the peak memory, the solver route, the
quantities of interest and their errors against a reference; a study may add columns of its
own (a demo's deviation from the pure-FE model, say). The same dict is what ``results.json``
holds and what :func:`~dolfinx_pdcuf.progress.format_table` prints (nested keys as
``"quantities.-u_z(A)"``).

* :func:`run_row` builds and solves a scene case and makes its row (the one engine: the
  demos call it directly, :func:`~dolfinx_pdcuf.studies.sweep.sweep` once per knob
  combination, with failures captured in the row);
* :func:`reference_row` makes the row of a solution that is not a scene's, such as a 3D
  :class:`~dolfinx_pdcuf.solid.SolidSolution`;
* :func:`add_errors` adds the signed relative errors against reference values.

The quantities of interest are named as on the command line (:func:`default_quantities`):
``-u_z(A)`` at the case's point A, ``u_y(tip)`` for the bar in tension, ``sigma_yy(C)`` at its
stress point C.
"""

from __future__ import annotations

import time
import traceback
from collections.abc import Callable, Mapping, Sequence
from typing import Any, TypedDict

import numpy as np

from dolfinx_pdcuf.errors import InputError
from dolfinx_pdcuf.progress import peak_memory_mb
from dolfinx_pdcuf.scene.builder import build
from dolfinx_pdcuf.scene.builtin import SceneCase

__all__ = ["Quantities", "Row", "add_errors", "default_quantities", "reference_row", "relative_change", "run_row"]


#: ``qoi(case, solution) -> {name: value}``: a scene case and its solved
#: :class:`~dolfinx_pdcuf.scene.builder.SceneSolution` (or a reference solution).
Quantities = Callable[[Any, Any], dict[str, float]]


class Row(TypedDict, total=False):
    """The record of one model in a study (a plain dict; JSON as it is, without ``traceback``).

    Keys (absent when they do not apply, e.g. the dofs of a row that failed in its factory):

    Attributes:
        label: the row's name ("TE4-PD", "kinematics=TE4, m=3").
        knobs: the parameters that made the model (a sweep's grid values; ``{}`` otherwise).
        status: "ok" or "failed".
        failure: ``"<exception type>: <message>"`` of a failed row, else None.
        phase: where it failed: "factory" (the scene case), "build", "solve", "quantities",
            "subprocess" (an isolated row's worker died); None when it solved.
        traceback: the failure's traceback (in memory only; not written to JSON).
        fe_dofs: dofs of the beams (all, supported ones included).
        pd_dofs: dofs of the PD zones (3 per particle).
        multipliers: Lagrange multipliers of the ties (coupled models).
        system_dofs: size of the linear system handed to the solver.
        dofs: ``fe_dofs + pd_dofs`` (a cost of the trade-off).
        time_scene: the scene case's set-up (section meshes), s; only when :func:`run_row`
            made the case itself.
        time_build_fe, time_build_pd, time_coupling: the build's phases (beams, PD blocks,
            ties), s.
        time_build: the whole build, s.
        time_solve: the solve, s.
        time_total: ``time_scene + time_build + time_solve`` (those present), s.
        peak_rss_mb: peak resident memory of the process so far, MB
            (:func:`~dolfinx_pdcuf.progress.peak_memory_mb`).
        route: the solve route: "fe" (pure FE), "kkt", "condensed", ...
        iterations: iterations of the (inner) linear solve (0 for a direct one).
        quantities: the quantities of interest, name -> value.
        errors: signed relative error of each quantity against the reference,
            ``(q - q_ref) / |q_ref|`` (:func:`add_errors`).
        error: the largest ``|errors|``, None without a common quantity.
        reference: True for the row a sweep took as its reference.
        index: the row's position in a sweep.
        poisson_mismatch: the PD zones built with another Poisson ratio than the beam's
            (``PDPart(poisson_mismatch="allow")``), e.g. ``"bar_pd: PD nu 0.25, beam 'bar' nu 0.33"``;
            absent without one (:attr:`~dolfinx_pdcuf.scene.builder.SceneModel.poisson_mismatches`).

    A row made with ``keep=True`` also holds the solution under ``"_solution"`` (for plots;
    keys starting with ``_`` are not serialisable and stay out of ``results.json``).
    """

    label: str
    knobs: dict[str, Any]
    status: str
    failure: str | None
    phase: str | None
    traceback: str
    fe_dofs: int
    pd_dofs: int
    multipliers: int
    system_dofs: int
    dofs: int
    time_scene: float
    time_build_fe: float
    time_build_pd: float
    time_coupling: float
    time_build: float
    time_solve: float
    time_total: float
    peak_rss_mb: float
    route: str
    iterations: int
    quantities: dict[str, float]
    errors: dict[str, float]
    error: float | None
    reference: bool
    index: int
    poisson_mismatch: str


# --------------------------------------------------------------------------- quantities
def default_quantities(case: Any, solution: Any) -> dict[str, float]:
    """The QoI of a scene case, evaluated on any solution with ``displacement`` / ``stress``.

    The names are those of the command line: ``u_y(<point>)`` for the bar in tension
    (scene "S1"), ``-u_z(<point>)`` otherwise, and ``sigma_yy(<point>)`` at the stress points.

    Args:
        case: a :class:`~dolfinx_pdcuf.scene.builtin.SceneCase` (``scene``, ``points``, ``stress_points``).
        solution: a :class:`~dolfinx_pdcuf.scene.builder.SceneSolution` (its beams are evaluated), a
            :class:`~dolfinx_pdcuf.cuf.beam_model.BeamSolution`, a
            :class:`~dolfinx_pdcuf.solid.SolidSolution` or anything with
            ``displacement(points (n, 3)) -> (n, 3)`` and ``stress(points) -> (n, 6)``.
    """
    fe = getattr(solution, "fe", solution)
    q: dict[str, float] = {}
    tension = getattr(case.scene, "name", "") == "S1"
    if case.points:
        names = list(case.points)
        U = np.asarray(fe.displacement(np.array([case.points[n] for n in names], dtype=float)))
        for n, u in zip(names, U):
            if tension:
                q[f"u_y({n})"] = float(u[1])
            else:
                q[f"-u_z({n})"] = float(-u[2])
    if case.stress_points:
        names = list(case.stress_points)
        S = np.asarray(fe.stress(np.array([case.stress_points[n] for n in names], dtype=float)))
        for n, s in zip(names, S):
            q[f"sigma_yy({n})"] = float(s[1])
    return q


# --------------------------------------------------------------------------- rows
def run_row(
    case: SceneCase | Callable[[], SceneCase],
    label: str = "",
    knobs: Mapping[str, Any] | None = None,
    qoi: Quantities | None = None,
    route: str = "auto",
    petsc_options: Mapping[str, Any] | None = None,
    keep: bool = False,
    capture: bool = False,
) -> Row:
    """Build and solve a scene case; return its :class:`Row`.

    Args:
        case: the scene case (scene and named points), or a callable without arguments that
            makes it (e.g. ``functools.partial(ibeam_scene, "TE4", dx=2.0)``); the call is then
            timed as ``time_scene`` and its failures are the phase "factory".
        label: the row's name.
        knobs: the parameters the row stands for (recorded as they are).
        qoi: the quantities of interest, ``qoi(case, solution) -> {name: value}``; default
            :func:`default_quantities`.
        route: solver route of :meth:`~dolfinx_pdcuf.scene.builder.SceneModel.solve`.
        petsc_options: PETSc options of the solve.
        keep: keep the solution under ``"_solution"`` (for plots; not serialisable).
        capture: record a failure in the row (``status`` "failed", ``failure``, ``phase``,
            ``traceback``) instead of raising it (the sweep's rows).

    Returns:
        The row; its ``peak_rss_mb`` is measured at its end.

    Raises:
        InputError: ``case`` is neither a SceneCase nor a callable returning one (unless
            ``capture``); any error of the build or the solve likewise.
    """
    qfun = default_quantities if qoi is None else qoi
    row: Row = {"label": label, "knobs": dict(knobs or {}), "status": "ok", "failure": None, "phase": None}
    phase = "factory"
    t0 = time.perf_counter()
    try:
        if callable(case):
            case = case()
            row["time_scene"] = time.perf_counter() - t0  # the section meshes (gmsh) and the scene description
        if not isinstance(case, SceneCase):
            raise InputError(f"run_row: case is a {type(case).__name__}; expected a SceneCase (the scene and its "
                             "named points) or a callable returning one; wrap a bare Scene as "
                             "SceneCase(scene, points, stress_points).")
        phase = "build"
        t1 = time.perf_counter()
        model = build(case.scene)
        t2 = time.perf_counter()
        row.update(fe_dofs=int(model.fe_dofs), pd_dofs=int(model.pd_dofs), dofs=int(model.fe_dofs) + int(model.pd_dofs))
        row.update({f"time_{k}": float(v) for k, v in model.times.items()})  # type: ignore[typeddict-item]
        row["time_build"] = t2 - t1
        if model.poisson_mismatches:
            row["poisson_mismatch"] = model.poisson_mismatch_text()
        phase = "solve"
        # A sweep's route applies to its coupled rows; a pure-FE row has one solve (no warning).
        sol = model.solve(route=route if model.hybrid is not None else "auto", petsc_options=petsc_options)
        t3 = time.perf_counter()
        row["time_solve"] = float(sol.times.get("solve", t3 - t2))
        row["time_total"] = row.get("time_scene", 0.0) + row["time_build"] + row["time_solve"]
        if sol.hybrid is not None:
            info = sol.hybrid.info
            row["route"] = info.route or info.method
            row["multipliers"] = int(model.hybrid.num_multipliers)
            if "system" in info.dofs:
                row["system_dofs"] = int(info.dofs["system"])
            inner = info.solve
        else:
            row["route"] = "fe"
            inner = sol.fe.info
            row["system_dofs"] = int(inner.num_dofs)
        row["iterations"] = int(inner.iterations) if inner is not None else 0
        phase = "quantities"
        row["quantities"] = {k: float(v) for k, v in qfun(case, sol).items()}
        if keep:
            row["_solution"] = sol  # type: ignore[typeddict-unknown-key]
    except Exception as e:  # noqa: BLE001 - with capture, every failure is the row's result
        if not capture:
            raise
        row.update(status="failed", failure=f"{type(e).__name__}: {e}", phase=phase,
                   traceback=traceback.format_exc(limit=8))
    row["peak_rss_mb"] = peak_memory_mb()
    return row


def reference_row(label: str, case: SceneCase, solution: Any, qoi: Quantities | None = None) -> Row:
    """The :class:`Row` of a solution that is not a scene's, e.g. a 3D :class:`~dolfinx_pdcuf.solid.SolidSolution`.

    Args:
        label: the row's name ("3D solid (Q2)").
        case: the scene case whose points the quantities are read at.
        solution: anything ``qoi`` evaluates (``displacement`` / ``stress`` for the default);
            its dofs are ``solution.num_dofs`` or ``solution.model.num_dofs`` (as ``fe_dofs``)
            and its times per phase ``solution.timings`` or ``solution.times`` where present.
        qoi: the quantities of interest (default :func:`default_quantities`).
    """
    qfun = default_quantities if qoi is None else qoi
    n = getattr(solution, "num_dofs", None)
    if n is None:
        n = getattr(getattr(solution, "model", None), "num_dofs", None)
    times = dict(getattr(solution, "timings", None) or getattr(solution, "times", None) or {})
    row: Row = {"label": label, "knobs": {}, "status": "ok", "failure": None, "phase": None}
    if n is not None:
        row.update(fe_dofs=int(n), pd_dofs=0, dofs=int(n))
    row.update({f"time_{k}": float(v) for k, v in times.items()})  # type: ignore[typeddict-item]
    if times:
        row["time_total"] = float(sum(times.values()))
    row["quantities"] = {k: float(v) for k, v in qfun(case, solution).items()}
    row["peak_rss_mb"] = peak_memory_mb()
    return row


def add_errors(rows: Sequence[Row], reference: Mapping[str, float], names: Sequence[str] | None = None) -> None:
    """Add ``errors`` and ``error`` to every solved row, in place.

    ``errors[k] = (q_k - q_k^ref) / |q_k^ref|`` for the quantities the row and the reference
    share (a reference value that is zero, to 1e-14 of the largest one, is measured against
    the largest one instead); ``error`` is the largest ``|errors[k]|`` (None if none is shared).
    Rows whose ``status`` is not "ok" are left alone.

    Args:
        rows: the rows.
        reference: the reference values, quantity name -> value (e.g. ``ref_row["quantities"]``).
        names: only these quantities (default: all of the reference).

    Raises:
        InputError: a name in ``names`` that the reference does not hold.
    """
    if names is not None:
        missing = [k for k in names if k not in reference]
        if missing:
            raise InputError(f"add_errors: names {missing} are not in the reference, which holds {sorted(reference)}; "
                             "pass names the reference has, or None for all of them.")
        ref = {k: float(reference[k]) for k in names}
    else:
        ref = {k: float(v) for k, v in reference.items()}
    scale = max((abs(v) for v in ref.values()), default=0.0)
    for r in rows:
        if r.get("status", "ok") != "ok":
            continue
        q = r.get("quantities", {})
        errs: dict[str, float] = {}
        for k, v in ref.items():
            if k in q:
                d = abs(v) if abs(v) > 1e-14 * scale else scale  # a zero reference: relative to the largest QoI
                errs[k] = (q[k] - v) / d if d > 0 else float("nan")
        r["errors"] = errs
        r["error"] = max(abs(x) for x in errs.values()) if errs else None


def relative_change(a: float, b: float) -> float:
    """100 (a - b) / b: the change of ``a`` against ``b`` in percent."""
    return 100.0 * (a - b) / b
