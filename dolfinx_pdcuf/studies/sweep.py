r"""Speed/accuracy trade-off studies: sweep a scene over its knobs, tabulate, find the Pareto front.

A sweep builds and solves one scene per combination of knob values (kinematics, dx, m,
interface, axial element count, solver route, ...) and records per row
(:func:`~dolfinx_pdcuf.studies.rows.run_row`, the :class:`~dolfinx_pdcuf.studies.rows.Row`
schema): the dofs of each block, the wall time of each phase, the peak memory, the
quantities of interest (QoI) and their error against a reference. The reference is the
finest model of the sweep (most dofs), a dict of values, or any solution with
``displacement(points)`` / ``stress(points)`` such as a 3D
:class:`~dolfinx_pdcuf.solid.SolidSolution` of the same scene (:func:`solid_reference`).

The error of a row is the largest relative deviation over its QoI,

$$ e = \max_k \frac{|q_k - q_k^{ref}|}{|q_k^{ref}|} , $$

and the Pareto-optimal rows are those no other row beats in both error and total wall time
(scene set-up with its section meshes, build, solve)
(:func:`~dolfinx_pdcuf.io.plots.pareto_front`).

Peak memory is ``getrusage(RUSAGE_SELF).ru_maxrss``: the peak of the *process so far*, so
in one process it never decreases along a sweep and a row only shows its own peak when it
sets a new one. ``sweep(..., isolate=True)`` runs every row in a fresh subprocess (spawn
start method; the factory must then be picklable, i.e. a module-level function or a
``functools.partial`` of one, and a calling script needs the ``if __name__ == "__main__"``
guard) so that each row's peak is its own.

Failures (an invalid knob value, a singular system, a solver error) are recorded in the row
(``failure``: the exception's type and message, ``phase``: where it happened) and the sweep
goes on. Serial: every model is built on ``MPI.COMM_SELF``.

Example::

    from dolfinx_pdcuf.scene.builtin import ibeam_scene
    res = sweep(ibeam_scene, {"kinematics": ["TE1", "TE4", "L9"], "with_pd": [False]})
    print(res.table())
    res.plot("output/tradeoff/pareto.png")
    res.to_json("output/tradeoff/results.json")

    # against the 3D solid of the same beam, on a finer section mesh than TE models carry
    from dolfinx_pdcuf.scene.builtin import solid_section
    ref_sec = solid_section("ibeam", mesh_size=5.0)
    res = sweep(ibeam_scene, grid, reference=lambda case: solid_reference(case, ref_sec, axial_size=10.0))
"""

from __future__ import annotations

import functools
import itertools
import json
import math
import os
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dolfinx_pdcuf.errors import InputError
from dolfinx_pdcuf.progress import format_table
from dolfinx_pdcuf.studies.rows import Quantities, Row, add_errors, default_quantities, run_row

__all__ = ["TradeoffResult", "default_quantities", "solid_reference", "sweep"]


#: Record keys that can serve as the cost of the Pareto front, with their axis labels.
COSTS = {"time_total": "wall time, scene + build + solve [s]", "time_solve": "wall time, solve [s]",
         "dofs": "dofs (FE + PD)", "peak_rss_mb": "peak memory [MB]"}


#: Knobs of the grid that go to :meth:`~dolfinx_pdcuf.scene.builder.SceneModel.solve`, not to the factory.
SOLVE_KNOBS = ("route",)


# --------------------------------------------------------------------------- reference
def solid_reference(case: Any, section: Any = None, axial_size: float | None = None, **solid_kwargs: Any):
    """3D solid (:class:`~dolfinx_pdcuf.solid.SolidModel`) of a scene case, solved: a sweep reference.

    The solid is the case's (first) beam extruded over its whole length (its element ends
    are mesh layers), with the scene's
    supports and loads; PD zones are not modelled (the solid is the continuum they
    approximate).

    Args:
        case: the scene case (e.g. the factory's output for the finest knobs).
        section: the cross-section to extrude (default: the beam's own; a TE beam's section
            is only its integration mesh, so pass a Lagrange-meshed one for accuracy).
        axial_size: layer thickness of the solid mesh (default: the section cell size).
        solid_kwargs: further :class:`~dolfinx_pdcuf.solid.SolidModel` arguments.

    Returns:
        The :class:`~dolfinx_pdcuf.solid.SolidSolution`; pass it as ``sweep(reference=...)``.
    """
    from mpi4py import MPI

    from dolfinx_pdcuf.solid import SolidModel

    part = case.scene.beams[0]
    sec = section if section is not None else part.section
    y = tuple(float(v) for v in part.ends)  # element ends as mesh layers: supports and loads sit there
    solid_kwargs.setdefault("comm", MPI.COMM_SELF)
    model = SolidModel(sec, y=y, axial_size=axial_size, **solid_kwargs)
    return model.solve(list(case.scene.supports), list(case.scene.loads))


# --------------------------------------------------------------------------- one row
def _label(knobs: Mapping[str, Any]) -> str:
    return ", ".join(str(v) if isinstance(v, str) else f"{k}={v}" for k, v in knobs.items())


def _run(factory: Callable[..., Any], knobs: dict[str, Any], label: str, route: str,
         qoi: Quantities, petsc_options: Mapping[str, Any] | None) -> Row:
    """The row of one knob combination (:func:`~dolfinx_pdcuf.studies.rows.run_row`); never raises."""
    scene_knobs = {k: v for k, v in knobs.items() if k not in SOLVE_KNOBS}
    return run_row(functools.partial(factory, **scene_knobs), label=label, knobs=knobs, qoi=qoi,
                   route=knobs.get("route", route), petsc_options=petsc_options, capture=True)


def _run_isolated(factory, knobs, label, route, qoi, petsc_options) -> Row:
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    ctx = multiprocessing.get_context("spawn")
    try:
        with ProcessPoolExecutor(max_workers=1, mp_context=ctx) as ex:
            return ex.submit(_run, factory, knobs, label, route, qoi, petsc_options).result()
    except Exception as e:  # noqa: BLE001 - a dead worker (e.g. out of memory) or an unpicklable factory
        return {"label": label, "knobs": dict(knobs), "status": "failed",
                "failure": f"{type(e).__name__}: {e}", "phase": "subprocess"}


# --------------------------------------------------------------------------- result
@dataclass
class TradeoffResult:
    """The rows of a sweep.

    Attributes:
        records: one :class:`~dolfinx_pdcuf.studies.rows.Row` per knob combination, in grid
            order: ``label``, ``knobs``, ``status`` ("ok" / "failed"), ``failure``, ``phase``,
            the dofs per block, the times per phase (``time_scene`` is the factory: section
            meshing; ``time_total`` the sum of scene, build and solve), ``peak_rss_mb``,
            ``route``, ``quantities``, ``errors`` (signed, relative), ``error`` (the largest
            magnitude), ``reference`` (True for the row used as reference) and ``index``.
        knob_names: the grid's knobs, in order.
        reference: the reference values (QoI name -> value).
        reference_label: where the reference came from.
        memory: "process" (peak of the sweep's process so far, monotone) or "row" (isolated rows).
    """

    records: list[Row]
    knob_names: list[str]
    reference: dict[str, float] = field(default_factory=dict)
    reference_label: str = ""
    memory: str = "process"

    @property
    def quantity_names(self) -> list[str]:
        """The quantities of interest of the solved rows, in first-seen order."""
        names: dict[str, None] = {}
        for r in self.records:
            names.update(dict.fromkeys(r.get("quantities") or {}))
        return list(names)

    def ok(self) -> list[int]:
        """Indices of the rows that solved and have an error against the reference."""
        return [i for i, r in enumerate(self.records)
                if r["status"] == "ok" and r.get("error") is not None and math.isfinite(r["error"])]

    def pareto(self, rtol: float = 1e-9, cost: str = "time_total") -> list[int]:
        """Indices (into :attr:`records`) of the Pareto-optimal rows, error against cost.

        A row is on the front when no other row is at least as cheap and at least as accurate
        and strictly better in one (:func:`~dolfinx_pdcuf.io.plots.pareto_front`); sorted by cost.
        Errors that agree to ``rtol`` count as equal, so a slower model with the same answer
        to round-off (e.g. TE1 and L4 in S1) is not on the front. Failed rows take no part.

        Args:
            rtol: relative tolerance below which two errors are equal.
            cost: the record key of the cost: "time_total" (scene + build + solve, s; wall times
                are noisy at the millisecond level), "time_solve", "dofs" or "peak_rss_mb".
        """
        from dolfinx_pdcuf.io.plots import pareto_front

        idx = self.ok()
        if not idx:
            return []
        t = [self._cost(i, cost) for i in idx]
        e = _snap([self.records[i]["error"] for i in idx], rtol)
        return [idx[j] for j in pareto_front(t, e)]

    def _cost(self, i: int, cost: str) -> float:
        if cost not in COSTS:
            raise InputError(f"TradeoffResult: cost = {cost!r}; expected one of {list(COSTS)}.")
        return float(self.records[i][cost])

    def table(self) -> str:
        """Aligned text table (:func:`~dolfinx_pdcuf.progress.format_table`) of the rows.

        Columns: knobs, dofs, times, memory, QoI, signed error % of each QoI (when there are
        several), the row's error %, the Pareto mark (``*``, by total time; ``(ref)`` marks the
        reference row); below the table the reference and the failures.
        """
        front = set(self.pareto())
        qn = self.quantity_names
        en = [k for k in qn if any(k in (r.get("errors") or {}) for r in self.records)] if len(qn) > 1 else []
        view: list[dict[str, Any]] = []
        notes = []
        for i, r in enumerate(self.records):
            if r["status"] != "ok":
                view.append({"knobs": r["knobs"], "pareto": "failed"})
                notes.append(f"  row {i} ({r['label']}) failed in {r['phase']}: {r['failure']}")
            else:
                mark = " ".join(m for m, on in (("*", i in front), ("(ref)", r.get("reference"))) if on)
                view.append({**r, "pareto": mark})

        def percent(v: float) -> str:
            return f"{100 * v:.3g}"

        def signed_percent(v: float) -> str:
            return f"{100 * v:+.3g}"

        columns = [*[(f"knobs.{k}", k) for k in self.knob_names], ("fe_dofs", "FE dofs", "d"),
                   ("pd_dofs", "PD dofs", "d"), ("time_scene", "scene s", ".3g"), ("time_build", "build s", ".3g"),
                   ("time_solve", "solve s", ".3g"), ("peak_rss_mb", "peak MB", ".0f"),
                   *[(f"quantities.{k}", k, ".6g") for k in qn],
                   *[(f"errors.{k}", f"err {k} %", signed_percent) for k in en],
                   ("error", "error %", percent), ("pareto", "pareto")]
        if any(r.get("poisson_mismatch") for r in self.records):  # PDPart(poisson_mismatch="allow") rows
            columns.insert(-2, ("poisson_mismatch", "Poisson mismatch"))
        text = format_table(view, columns)
        mem = ("peak MB: peak RSS of the sweep's process so far (monotone along the sweep)"
               if self.memory == "process" else "peak MB: peak RSS of the row's own process")
        text += f"\nreference: {self.reference_label}; error: max relative deviation over the QoI; {mem}"
        if notes:
            text += "\n" + "\n".join(notes)
        return text

    def to_json(self, path: str | os.PathLike) -> Path:
        """Write the sweep (records without tracebacks, reference, Pareto indices) as JSON."""
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        doc = {"knob_names": self.knob_names, "reference": self.reference,
               "reference_label": self.reference_label, "memory": self.memory, "pareto": self.pareto(),
               "records": [{k: v for k, v in r.items() if k != "traceback"} for r in self.records]}
        p.write_text(json.dumps(doc, indent=1, default=_json_default))
        return p

    @classmethod
    def from_json(cls, path: str | os.PathLike) -> TradeoffResult:
        """Read a sweep written by :meth:`to_json`."""
        doc = json.loads(Path(path).read_text())
        return cls(doc["records"], doc["knob_names"], doc.get("reference", {}),
                   doc.get("reference_label", ""), doc.get("memory", "process"))

    def plot(self, path: str | os.PathLike, title: str | None = None, group_by: str | None = "auto",
             cost: str = "time_total") -> Path:
        """Pareto plot (PNG): error against total wall time (or another cost), log axes, rows labelled.

        The reference row (error 0) is drawn at a floor of a tenth of the smallest non-zero
        error (log axes) and labelled "(ref)".

        Args:
            path: the PNG.
            title: the figure title (default: names the reference).
            group_by: a knob whose values get one colour each ("auto": the first knob
                that takes more than one value; None: one colour).
            cost: the x axis, as in :meth:`pareto`.
        """
        from dolfinx_pdcuf.io.plots import plot_pareto

        idx = self.ok()
        if not idx:
            raise InputError("TradeoffResult.plot: no row solved with an error against the reference; nothing to plot.")
        t = np.array([self._cost(i, cost) for i in idx], dtype=float)
        e = _snap([self.records[i]["error"] for i in idx], 1e-9)  # the front of pareto()
        pos = e[e > 0]
        floor = (pos.min() / 10.0) if pos.size else 1e-16
        if group_by == "auto":
            vals = {k: {str(self.records[i]["knobs"].get(k)) for i in idx} for k in self.knob_names}
            group_by = next((k for k in self.knob_names if len(vals[k]) > 1), None)
        if group_by is not None and group_by not in self.knob_names:
            raise InputError(f"TradeoffResult.plot: group_by = {group_by!r}; the knobs are {self.knob_names}.")
        groups = None if group_by is None else [f"{group_by}={self.records[i]['knobs'].get(group_by)}" for i in idx]
        labels = [self.records[i]["label"] + (" (ref)" if self.records[i].get("reference") else "") for i in idx]
        return plot_pareto(path, np.maximum(t, 1e-6), np.maximum(e, floor), labels=labels, groups=groups,
                           ylabel="max relative error of the QoI", xlabel=COSTS[cost],
                           title=title or f"trade-off against {self.reference_label}")


def _snap(errors: Sequence[float], rtol: float) -> np.ndarray:
    """Errors with values that agree to ``rtol`` (chained, in increasing order) replaced by the smallest."""
    e = np.asarray(errors, dtype=float)
    out = e.copy()
    order = np.argsort(e, kind="stable")
    base = None
    for i in order:
        if base is None or e[i] > base * (1.0 + rtol) + 1e-300:
            base = e[i]
        out[i] = base
    return out


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


# --------------------------------------------------------------------------- sweep
def sweep(
    factory: Callable[..., Any],
    grid: Mapping[str, Sequence[Any]],
    reference: None | str | Mapping[str, float] | Any | Callable[[Any], Any] = None,
    qoi: Quantities | Sequence[str] | None = None,
    route: str = "auto",
    petsc_options: Mapping[str, Any] | None = None,
    isolate: bool = False,
    progress: Callable[[int, int, dict[str, Any]], None] | None = None,
    tolerances: Sequence[float] = (),
    ladder: Sequence[str] | None = None,
) -> TradeoffResult:
    """Build and solve ``factory(**knobs)`` for every combination of the grid; tabulate the trade-off.

    Args:
        factory: returns a :class:`~dolfinx_pdcuf.scene.builtin.SceneCase` for keyword knobs, e.g.
            :func:`~dolfinx_pdcuf.scene.builtin.bar_scene`, :func:`~dolfinx_pdcuf.scene.builtin.ibeam_scene`.
        grid: knob name -> values; the rows are the Cartesian product in the given order
            (last knob fastest). The knob ``route`` goes to the solve instead of the factory.
        reference: None or "finest": the successful row with the most dofs (FE + PD; the last
            of equals); a dict QoI name -> value; a solution with ``displacement`` /
            ``stress`` (e.g. :func:`solid_reference`), evaluated with ``qoi`` on the first
            successful row's case; or a callable ``reference(case) -> dict | solution``.
        qoi: ``qoi(case, solution) -> dict[name, value]`` with the row's
            :class:`~dolfinx_pdcuf.scene.builder.SceneSolution` (PD fields included; a solution
            ``reference`` is passed the same way), default :func:`~dolfinx_pdcuf.studies.rows.default_quantities`; or a
            list of names to keep from the default ones.
        route: solver route of every row (see :meth:`~dolfinx_pdcuf.scene.builder.SceneModel.solve`).
        petsc_options: PETSc options of every solve.
        isolate: run each row in a fresh subprocess (its own peak memory; see the module notes).
        progress: called as ``progress(i, n, record)`` after each row.
        tolerances: for each tolerance, and each combination of the grid's knobs other than the
            kinematics ones (``kinematics``, ``far_kinematics``, ``near_margin``), one more row:
            the model that :func:`~dolfinx_pdcuf.studies.adapt.adapt_kinematics` picks
            (:func:`~dolfinx_pdcuf.studies.adapt.adapt_row`: its ``kinematics`` knob is the chosen
            layout, ``time_total`` the whole loop's; in this process even with ``isolate``).
        ladder: the adaptive rows' ladder (default
            :data:`~dolfinx_pdcuf.studies.adapt.DEFAULT_LADDER`).

    Returns:
        The :class:`TradeoffResult`.

    Raises:
        InputError: an empty grid or a knob without values, an invalid ``reference``, a
            tolerance outside (0, 1).
    """
    if not isinstance(grid, Mapping) or not grid:
        raise InputError(f"sweep: grid must be a non-empty dict knob -> list of values, got {grid!r}.")
    for k, vals in grid.items():
        if isinstance(vals, (str, bytes)) or not isinstance(vals, Sequence) or len(vals) == 0:
            raise InputError(f"sweep: grid[{k!r}] = {vals!r}; expected a non-empty list of values.")
    if isinstance(reference, str) and reference != "finest":
        raise InputError(f"sweep: reference = {reference!r}; expected None, 'finest', a dict of values, "
                         "a solution with displacement/stress or a callable.")
    bad = [t for t in tolerances if isinstance(t, bool) or not isinstance(t, (int, float)) or not 0 < t < 1]
    if bad:
        raise InputError(f"sweep: tolerances {bad}; each must be a relative tolerance 0 < tol < 1 (e.g. 0.01).")
    if qoi is None:
        qfun: Quantities = default_quantities
    elif callable(qoi):
        qfun = qoi
    else:
        names = list(qoi)
        qfun = _Subset(names)

    names = list(grid)
    combos = [dict(zip(names, vals)) for vals in itertools.product(*(grid[k] for k in names))]
    varying = [k for k in names if len(grid[k]) > 1]  # labels name only what changes
    records: list[dict[str, Any]] = []
    for i, knobs in enumerate(combos):
        run = _run_isolated if isolate else _run
        rec = run(factory, knobs, _label({k: v for k, v in knobs.items() if k in varying} or knobs), route, qfun,
                  petsc_options)
        rec["index"] = i
        records.append(rec)
        if progress is not None:
            progress(i, len(combos), rec)
    if tolerances:
        records += _adaptive_rows(factory, combos, tolerances, ladder, route, qoi, len(records), progress)

    ok = [r for r in records if r["status"] == "ok"]
    ref_values: dict[str, float] = {}
    label = ""
    if reference is None or reference == "finest":
        if ok:
            best = max(range(len(ok)), key=lambda j: (ok[j]["dofs"], j))
            ok[best]["reference"] = True
            ref_values = dict(ok[best]["quantities"])
            label = f"finest model of the sweep ({ok[best]['label']}, {ok[best]['dofs']} dofs)"
        else:
            label = "finest model of the sweep (none solved)"
    elif isinstance(reference, Mapping):
        ref_values = {k: float(v) for k, v in reference.items()}
        label = "given values"
    else:
        src = reference
        case = factory(**{k: v for k, v in ok[0]["knobs"].items() if k not in SOLVE_KNOBS}) if ok else None
        if callable(src) and not hasattr(src, "displacement"):
            if case is None:
                raise InputError("sweep: no row solved, so the reference callable has no case to work on.")
            src = src(case)
        if isinstance(src, Mapping):
            ref_values = {k: float(v) for k, v in src.items()}
            label = "given values"
        elif hasattr(src, "displacement"):
            if case is not None:
                ref_values = qfun(case, src)
            n = getattr(src, "num_dofs", None)
            label = f"{type(src).__name__}" + (f" ({n} dofs)" if n is not None else "")
        else:
            raise InputError(f"sweep: reference of type {type(src).__name__}; expected None, 'finest', a dict, "
                             "a solution with displacement(points) or a callable returning one.")
    add_errors(records, ref_values)
    solved = [r for r in records if r["status"] == "ok"]
    if solved and not any(r.get("errors") for r in solved):
        warnings.warn(f"sweep: the reference names {sorted(ref_values)} share no quantity of interest with the "
                      f"rows ({sorted(solved[0]['quantities'])}); no row has an error.", stacklevel=2)
    return TradeoffResult(records, names, ref_values, label, "row" if isolate else "process")


#: Knobs the adaptive rows choose themselves.
_KINEMATICS_KNOBS = ("kinematics", "far_kinematics", "near_margin")


def _adaptive_rows(factory: Callable[..., Any], combos: Sequence[dict[str, Any]], tolerances: Sequence[float],
                   ladder: Sequence[str] | None, route: str, qoi: Any, start: int,
                   progress: Callable[[int, int, dict[str, Any]], None] | None) -> list[Row]:
    """One adaptive row per tolerance and combination of the non-kinematics knobs (failures captured)."""
    from dolfinx_pdcuf.studies.adapt import DEFAULT_LADDER, adapt_kinematics, adapt_row

    others: list[dict[str, Any]] = []
    for knobs in combos:
        k = {n: v for n, v in knobs.items() if n not in _KINEMATICS_KNOBS}
        if k not in others:
            others.append(k)
    names = list(qoi) if qoi is not None and not callable(qoi) else None
    jobs = [(k, t) for k in others for t in tolerances]
    rows: list[Row] = []
    for j, (knobs, tol) in enumerate(jobs):
        label = f"adaptive {100 * float(tol):g} %" + (f", {_label(knobs)}" if knobs else "")
        scene_knobs = {n: v for n, v in knobs.items() if n not in SOLVE_KNOBS}
        try:
            res = adapt_kinematics(functools.partial(factory, **scene_knobs), tol, quantities=names,
                                   ladder=ladder or DEFAULT_LADDER, route=knobs.get("route", route))
            rec = adapt_row(res, knobs, label)
        except Exception as e:  # noqa: BLE001 - a failed row is the row's result, as for the grid's rows
            rec = {"label": label, "knobs": {**knobs, "kinematics": f"adaptive {tol:g}"}, "status": "failed",
                   "failure": f"{type(e).__name__}: {e}", "phase": "adapt"}
        rec["index"] = start + j
        rows.append(rec)
        if progress is not None:
            progress(start + j, start + len(jobs), rec)
    return rows


@dataclass(frozen=True)
class _Subset:
    """The default QoI restricted to some names (picklable, for isolated rows)."""

    names: list[str]

    def __call__(self, case: Any, solution: Any) -> dict[str, float]:
        q = default_quantities(case, solution)
        missing = [n for n in self.names if n not in q]
        if missing:
            raise InputError(f"qoi: {missing} are not quantities of this scene; it has {list(q)}.")
        return {n: q[n] for n in self.names}
