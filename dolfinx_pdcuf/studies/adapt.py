r"""Adaptive kinematics along the beam: a model that picks its own section kinematics.

Given a tolerance on the quantities a user cares about (the scene's points, e.g. -u_z at A
and B of S2, sigma_yy at C of S3, or the strain energy), :func:`adapt_kinematics` chooses the
section kinematics of every axial element from a *ladder* of expansions, cheapest first
(default TE2 -> TE4 -> TE8 -> TE14 -> L9):

1. start with ``ladder[0]`` everywhere; the elements over the PD zones and one element beyond
   each zone face (the tied elements) take ``zone_kinematics`` (default: the ladder's last
   Lagrange kinematics when the scene has PD zones) and keep it;
2. solve the current model and the *enriched* one, every adaptable element one step up the
   ladder;
3. the global estimate is the largest relative change of the chosen quantities,

   $$ \eta = \max_k \frac{|q_k^{enr} - q_k|}{|q_k^{enr}|} ; $$

   stop when :math:`\eta \le` tolerance (the current model is the answer), or when no
   element can be enriched any more (the ladder ends; the result says so);
4. otherwise enrich the elements with the largest indicators :math:`\eta_e` (a Doerfler rule:
   the fewest elements whose indicators hold the fraction ``theta`` of their sum) and repeat.

The element indicator is the strain energy of the difference of the two fields over the
element,

$$ \eta_e = \tfrac12 \int_{\Omega_e} (\varepsilon^{enr} - \varepsilon)^T C
   (\varepsilon^{enr} - \varepsilon) \, d\Omega
   = \tfrac12 (u^{enr}_e - P u_e)^T K_e^{enr} (u^{enr}_e - P u_e) , $$

where the two spaces are nested: the Legendre-based TE orders are (TE_N's terms
:math:`P_a(\xi) P_b(\zeta)`, a + b <= N, on the same bounding box, are the first M_N terms
of TE_N' for N < N'), so the embedding P pads the coefficients with zeros; the same kinematics
on both sides is the identity. Where they are not nested (TE14 -> L9: a degree-14 polynomial is
not in the biquadratic section space), :math:`\eta_e = |W_e^{enr} - W_e|`, the change of the
element's strain energy :math:`W_e = \tfrac12 u_e^T K_e u_e`: it needs no common space, and
for nested spaces its sum equals that of the energy of the difference (Galerkin
orthogonality, :math:`a(u^{enr} - u, u^{enr} - u) = a(u^{enr}, u^{enr}) - a(u, u)`), though not
element by element. The energies use the beams' own section kernels and axial matrices, so
:math:`\sum_e W_e = \frac12 U^T K U` exactly (tests/test_adapt.py). Elements at the top of the
ladder or fixed over the zones are not candidates of the marking (their indicator is recorded).

Kinematics ranges change only at element ends, as :class:`~dolfinx_pdcuf.scene.types.BeamPart`
requires; the pieces are joined by :class:`~dolfinx_pdcuf.cuf.joints.BeamJoint`.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from dolfinx_pdcuf.cuf.beam import Beam
from dolfinx_pdcuf.cuf.expansions import TaylorExpansion, expansion_kind
from dolfinx_pdcuf.errors import InputError
from dolfinx_pdcuf.progress import format_table, peak_memory_mb
from dolfinx_pdcuf.scene.builder import SceneModel, SceneSolution, build
from dolfinx_pdcuf.scene.builtin import SceneCase
from dolfinx_pdcuf.studies.rows import Row, default_quantities

__all__ = ["DEFAULT_LADDER", "ENERGY", "AdaptResult", "AdaptStep", "adapt_kinematics", "adapt_row",
           "compact_layout", "element_energies"]

#: The default ladder: Taylor orders (nested) and the section-deformable L9 at the top.
DEFAULT_LADDER: tuple[str, ...] = ("TE2", "TE4", "TE8", "TE14", "L9")

#: Name of the strain-energy quantity, W = 1/2 F . U (Clapeyron; the loads act on the beams).
ENERGY = "energy"


# --------------------------------------------------------------------------- results
@dataclass(frozen=True)
class AdaptStep:
    r"""One iteration of :func:`adapt_kinematics`.

    Attributes:
        iteration: 0, 1, ...
        layout: the kinematics along the axis, per beam part: ``((y0, y1, kin), ...)``.
        fe_dofs: FE dofs of the current model.
        pd_dofs: PD dofs (0 without zones).
        quantities: the chosen quantities of the current model.
        enriched_quantities: the same of the enriched model (empty when nothing can be enriched).
        enriched_fe_dofs: FE dofs of the enriched model (None: not solved).
        estimate: :math:`\max_k |q_k^{enr} - q_k| / |q_k^{enr}|` (None: nothing to enrich).
        true_error: :math:`\max_k |q_k - q_k^{ref}| / |q_k^{ref}|` against the reference (None without one).
        true_errors: the signed errors per quantity against the reference.
        indicators: per element of each part (in the order of the parts' element ends), the
            indicator :math:`\eta_e` (energy units, N mm).
        indicator_kind: per element, "difference" (energy of the difference, nested spaces),
            "change" (strain-energy change, not nested) or "fixed" (not a candidate).
        marked: the elements enriched after this step, as (part, element) pairs.
        time_model: build + solve of the current model, s.
        time: the whole iteration (both solves and the indicators), s.
    """

    iteration: int
    layout: tuple[tuple[tuple[float, float, str], ...], ...]
    fe_dofs: int
    pd_dofs: int
    quantities: dict[str, float]
    enriched_quantities: dict[str, float]
    enriched_fe_dofs: int | None
    estimate: float | None
    true_error: float | None
    true_errors: dict[str, float]
    indicators: tuple[tuple[float, ...], ...]
    indicator_kind: tuple[tuple[str, ...], ...]
    marked: tuple[tuple[int, int], ...]
    time_model: float
    time: float

    @property
    def kinematics(self) -> str:
        """The compact layout, e.g. ``"TE2[0-300] L9[300-700] TE4[700-1000]"`` (parts joined by " | ")."""
        return compact_layout(self.layout)

    def as_dict(self) -> dict[str, Any]:
        """Plain-JSON view."""
        return {"iteration": self.iteration, "kinematics": self.kinematics,
                "layout": [[list(r) for r in p] for p in self.layout], "fe_dofs": self.fe_dofs,
                "pd_dofs": self.pd_dofs, "quantities": dict(self.quantities),
                "enriched_quantities": dict(self.enriched_quantities), "enriched_fe_dofs": self.enriched_fe_dofs,
                "estimate": self.estimate, "true_error": self.true_error, "true_errors": dict(self.true_errors),
                "indicators": [list(v) for v in self.indicators],
                "indicator_kind": [list(v) for v in self.indicator_kind],
                "marked": [list(m) for m in self.marked], "time_model": self.time_model, "time": self.time}


@dataclass(frozen=True)
class AdaptResult:
    """The history of :func:`adapt_kinematics` and its verdict.

    Attributes:
        steps: the iterations; the last one holds the chosen model.
        tolerance: the tolerance asked for.
        quantity_names: the quantities the estimate covers.
        ladder: the ladder of kinematics.
        converged: whether the estimate of the chosen model is within the tolerance.
        reason: why the loop stopped, in words (never silent when the tolerance is not met).
        reference: the reference values of the true errors (empty without a reference).
        case: the scene case of the chosen model (its ``BeamPart.kinematics`` are the ranges).
        time_total: wall time of the whole loop, s.
        peak_rss_mb: peak resident memory of the process at the end, MB.
    """

    steps: tuple[AdaptStep, ...]
    tolerance: float
    quantity_names: tuple[str, ...]
    ladder: tuple[str, ...]
    converged: bool
    reason: str
    reference: dict[str, float] = field(default_factory=dict)
    case: SceneCase | None = None
    time_total: float = 0.0
    peak_rss_mb: float = 0.0

    @property
    def final(self) -> AdaptStep:
        """The step of the chosen model."""
        return self.steps[-1]

    @property
    def kinematics(self) -> str:
        """The chosen kinematics along the axis, compact."""
        return self.final.kinematics

    def table(self) -> str:
        """The history as an aligned table (:func:`~dolfinx_pdcuf.progress.format_table`), the verdict below."""
        rows = []
        for s in self.steps:
            r: dict[str, Any] = {"it": s.iteration, "kinematics": s.kinematics, "fe_dofs": s.fe_dofs,
                                 "estimate": None if s.estimate is None else 100.0 * s.estimate,
                                 "true": None if s.true_error is None else 100.0 * s.true_error,
                                 "time_model": s.time_model, "time": s.time,
                                 "marked": len(s.marked) if s.marked else None}
            r.update({f"q.{k}": v for k, v in s.quantities.items()})
            rows.append(r)
        cols: list[Any] = [("it", "it", "d"), ("kinematics", "kinematics"), ("fe_dofs", "FE dofs", "d"),
                           *[(f"q.{k}", k, ".6g") for k in self.quantity_names],
                           ("estimate", "estimate %", ".3g")]
        if self.reference:
            cols.append(("true", "true error %", ".3g"))
        cols += [("marked", "enriched", "d"), ("time_model", "model s", ".3g"), ("time", "iteration s", ".3g")]
        text = format_table(rows, cols)
        text += (f"\ntolerance {100 * self.tolerance:g} % on {', '.join(self.quantity_names)}; "
                 f"ladder {' -> '.join(self.ladder)}; {self.reason}; loop {self.time_total:.3g} s")
        return text

    def as_dict(self) -> dict[str, Any]:
        """Plain-JSON view (the case is left out)."""
        return {"tolerance": self.tolerance, "quantities": list(self.quantity_names), "ladder": list(self.ladder),
                "converged": self.converged, "reason": self.reason, "kinematics": self.kinematics,
                "reference": dict(self.reference), "time_total": self.time_total, "peak_rss_mb": self.peak_rss_mb,
                "steps": [s.as_dict() for s in self.steps]}

    def to_json(self, path: str | os.PathLike) -> Path:
        """Write :meth:`as_dict` as JSON (folders created)."""
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(json.dumps(self.as_dict(), indent=1))
        return p


def compact_layout(layout: Sequence[Sequence[tuple[float, float, str]]]) -> str:
    """``"TE2[0-300] L9[300-700] TE4[700-1000]"``: kinematics and range of each piece; parts joined by " | "."""
    return " | ".join(" ".join(f"{k}[{a:g}-{b:g}]" for a, b, k in part) for part in layout)


# --------------------------------------------------------------------------- element energies
def _kernels(beam: Beam, cache: dict) -> list:
    key = id(beam)
    if key not in cache:
        # the beam's own section kernels G^{pq} per segment (those its stiffness is assembled from)
        cache[key] = (beam, [beam._section_kernels(beam.segment_cells(k)) for k in range(len(beam.segments))])
    return cache[key][1]


def _element_energy(beam: Beam, seg: int, element: int, D: npt.NDArray[np.float64], cache: dict) -> float:
    r"""1/2 D^T K_e D for the (npe, M, 3) nodal field D of one element of ``beam``.

    K_e = sum_{pq} A^{pq}_e (x) G^{pq}: 1/2 sum_pq sum_ji A^{pq}_{e,ji} D_j^T G^{pq} D_i.
    """
    G = _kernels(beam, cache)[seg]
    A = beam.axial.matrices(np.array([element], dtype=np.int64))
    conn = beam.axial.connectivity[element]
    Dm = D.reshape(D.shape[0], -1)
    tot = 0.0
    for p in range(3):
        for q in range(3):
            g = G[p][q]
            if g is None:
                continue
            Ae = A[p][q][conn][:, conn].toarray()
            P = Dm @ np.asarray(g @ Dm.T)  # P[j, i] = D_j^T G D_i
            tot += float(np.sum(Ae * P))
    return 0.5 * tot


def _nodal_field(beam: Beam, u: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """(nn, M, 3) coefficients of a beam's reduced dofs ``u`` (zeros where unused)."""
    full = np.zeros(beam.used.size)
    full[beam.used] = u
    return full.reshape(beam.axial.num_nodes, beam.M, 3)


def element_energies(beam: Beam, u: npt.ArrayLike) -> npt.NDArray[np.float64]:
    r"""Strain energy of each axial element of ``beam`` for its generalised dofs ``u``.

    :math:`W_e = \frac12 u_e^T K_e u_e` with :math:`K_e = \sum_{pq} A^{pq}_e \otimes G^{pq}`
    (the axial matrices of element e and the section kernels of its segment, as
    :meth:`~dolfinx_pdcuf.cuf.beam.Beam.stiffness` assembles them): :math:`\sum_e W_e = \frac12 u^T K u`.

    Args:
        beam: the beam.
        u: its dofs (reduced layout, ``BeamSolution.beam_dofs(beam)``).

    Returns:
        (n_elements,) energies.
    """
    u = np.asarray(u, dtype=float)
    if u.shape != (beam.num_dofs,):
        raise InputError(f"element_energies: u has shape {u.shape}; beam {beam.name!r} has {beam.num_dofs} dofs.")
    V = _nodal_field(beam, u)
    cache: dict = {}
    out = np.zeros(beam.axial.num_elements)
    for k in range(len(beam.segments)):
        for e in beam.segment_elements(k):
            out[e] = _element_energy(beam, k, int(e), V[beam.axial.connectivity[e]], cache)
    return out


@dataclass
class _Elements:
    """A solved model seen element by element: (part, element) -> [(beam, segment, local element, (npe, M, 3))]."""

    fields: dict[tuple[int, int], list[tuple[Beam, int, int, npt.NDArray[np.float64]]]]


def _part_of(name: str, parts: Sequence[str]) -> int:
    hits = [i for i, p in enumerate(parts) if name == p or name.startswith(p + "[") or name.startswith(p + ".")]
    if not hits:
        raise InputError(f"adapt_kinematics: beam {name!r} belongs to none of the parts {list(parts)}.")
    return max(hits, key=lambda i: len(parts[i]))


def _elements(model: SceneModel, sol: SceneSolution, ends: Sequence[npt.NDArray[np.float64]]) -> _Elements:
    names = [p.name for p in model.scene.beams]
    out: dict[tuple[int, int], list] = {}
    for b in model.beams:
        pi = _part_of(b.name, names)
        V = _nodal_field(b, sol.fe.beam_dofs(b))
        e_ends = np.asarray(b.axial.ends)
        for k in range(len(b.segments)):
            for e in b.segment_elements(k):
                mid = 0.5 * (e_ends[e] + e_ends[e + 1])
                g = int(np.clip(np.searchsorted(ends[pi], mid) - 1, 0, len(ends[pi]) - 2))
                out.setdefault((pi, g), []).append((b, k, int(e), V[b.axial.connectivity[e]]))
    return _Elements(out)


def _nested(a: Beam, b: Beam) -> bool:
    """Whether the section space of ``a`` lies in that of ``b`` with ``a``'s terms first (zero padding embeds)."""
    ea, eb = a.expansion, b.expansion
    if ea.name.upper() == eb.name.upper() and a.section is b.section:
        return True
    return (isinstance(ea, TaylorExpansion) and isinstance(eb, TaylorExpansion) and a.section is b.section
            and ea.basis == eb.basis and ea.N <= eb.N)


def _indicators(cur: _Elements, enr: _Elements, cache: dict) -> dict[tuple[int, int], tuple[float, str]]:
    out: dict[tuple[int, int], tuple[float, str]] = {}
    for key, fine in enr.fields.items():
        coarse = cur.fields.get(key, [])
        if len(coarse) != len(fine):
            raise InputError(f"adapt_kinematics: element {key} is split differently in the two models.")
        diff = 0.0
        change = 0.0
        nested = True
        for (bf, kf, ef, Vf), (bc, kc, ec, Vc) in zip(fine, coarse):
            if _nested(bc, bf):
                D = Vf.copy()
                D[:, :bc.M, :] -= Vc
                diff += _element_energy(bf, kf, ef, D, cache)
            else:
                nested = False
            change += _element_energy(bf, kf, ef, Vf, cache) - _element_energy(bc, kc, ec, Vc, cache)
        out[key] = (diff, "difference") if nested else (abs(change), "change")
    return out


# --------------------------------------------------------------------------- quantities
def _quantity_names(case: SceneCase) -> list[str]:
    """The names :func:`~dolfinx_pdcuf.studies.rows.default_quantities` gives this case, and "energy"."""
    tension = getattr(case.scene, "name", "") == "S1"
    names = [f"u_y({n})" if tension else f"-u_z({n})" for n in case.points]
    names += [f"sigma_yy({n})" for n in case.stress_points]
    return names + [ENERGY]


def _quantities(case: SceneCase, model: SceneModel, sol: SceneSolution, names: Sequence[str]) -> dict[str, float]:
    q = default_quantities(case, sol) if any(n != ENERGY for n in names) else {}
    if ENERGY in names:
        q[ENERGY] = 0.5 * float(model.beam_model.load_vector() @ sol.fe.U)
    return {n: float(q[n]) for n in names}


def _relative(a: Mapping[str, float], b: Mapping[str, float]) -> dict[str, float]:
    """(a_k - b_k) / |b_k| (a zero b_k, to 1e-14 of the largest, measured against the largest)."""
    scale = max((abs(v) for v in b.values()), default=0.0)
    out = {}
    for k, v in b.items():
        if k in a:
            d = abs(v) if abs(v) > 1e-14 * scale else scale
            out[k] = (a[k] - v) / d if d > 0 else 0.0
    return out


# --------------------------------------------------------------------------- the loop
def _check_inputs(tolerance: Any, ladder: Any, theta: Any, max_iterations: Any) -> tuple[str, ...]:
    if isinstance(tolerance, bool) or not isinstance(tolerance, (int, float, np.floating, np.integer)) \
            or not math.isfinite(float(tolerance)) or not 0.0 < float(tolerance) < 1.0:
        raise InputError(f"adapt_kinematics: tolerance={tolerance!r}; expected a relative tolerance 0 < tol < 1 "
                         "(e.g. 0.01 for 1 %).")
    if isinstance(ladder, str) or not isinstance(ladder, Sequence) or len(ladder) == 0:
        raise InputError(f"adapt_kinematics: ladder={ladder!r}; expected a non-empty list of kinematics names, "
                         f"cheapest first, e.g. {list(DEFAULT_LADDER)}.")
    for k in ladder:
        expansion_kind(k)  # InputError naming the registered kinematics
    names = tuple(str(k).strip().upper() for k in ladder)
    if len(set(names)) != len(names):
        raise InputError(f"adapt_kinematics: ladder={list(ladder)} names a kinematics twice; each step must be new.")
    if isinstance(theta, bool) or not isinstance(theta, (int, float, np.floating)) or not 0.0 < float(theta) <= 1.0:
        raise InputError(f"adapt_kinematics: theta={theta!r}; expected the Doerfler fraction 0 < theta <= 1.")
    if isinstance(max_iterations, bool) or not isinstance(max_iterations, (int, np.integer)) or max_iterations < 1:
        raise InputError(f"adapt_kinematics: max_iterations={max_iterations!r}; expected an integer >= 1.")
    return names


def _doerfler(values: npt.NDArray[np.float64], theta: float) -> npt.NDArray[np.int64]:
    """The fewest indices whose values hold ``theta`` of the sum (largest first; ties kept together)."""
    if values.size == 0:
        return np.zeros(0, dtype=np.int64)
    order = np.argsort(-values, kind="stable")
    total = float(values.sum())
    if total <= 0.0:
        return order  # no information: enrich them all
    csum = np.cumsum(values[order])
    n = int(np.searchsorted(csum, theta * total * (1.0 - 1e-12))) + 1
    cut = values[order[min(n, order.size) - 1]]
    return order[values[order] >= cut * (1.0 - 1e-9)]


def adapt_kinematics(
    case: SceneCase | Callable[..., SceneCase],
    tolerance: float,
    quantities: Sequence[str] | None = None,
    ladder: Sequence[str] = DEFAULT_LADDER,
    theta: float = 0.5,
    zone_kinematics: str | None = "auto",
    reference: Mapping[str, float] | Any | None = None,
    route: str = "auto",
    max_iterations: int = 20,
    progress: Callable[[AdaptStep], None] | None = None,
) -> AdaptResult:
    """Choose the section kinematics of every axial element so that the quantities meet a tolerance.

    See the module notes for the loop, the estimate and the indicators.

    Args:
        case: a :class:`~dolfinx_pdcuf.scene.builtin.SceneCase`, or a factory called as
            ``case(kinematics=<the ladder's last Lagrange kinematics, else its last>)`` (e.g.
            ``functools.partial(ibeam_scene, with_pd=False)``: the section is then meshed for
            every kinematics of the ladder). Its beams' sections must admit every kinematics of
            the ladder (a Lagrange one needs a section meshed with that element).
        tolerance: relative tolerance on the quantities, 0 < tolerance < 1.
        quantities: names of the case's quantities (those of
            :func:`~dolfinx_pdcuf.studies.rows.default_quantities`, e.g. ``"-u_z(B)"``) and/or
            ``"energy"`` (W = 1/2 F . U); default: all the case's point quantities (the energy
            if it has none).
        ladder: registered kinematics, cheapest first; ``ladder[0]`` is the start.
        theta: Doerfler fraction of the indicator sum that the enriched elements hold.
        zone_kinematics: kinematics of the elements over the PD zones and one element beyond
            each zone face (kept through the loop); "auto": the ladder's last Lagrange
            kinematics if the scene has PD zones (ties to Taylor beams are dense), else none;
            None: those elements adapt like the others.
        reference: reference values (quantity -> value) or a solution with ``displacement`` /
            ``stress`` (e.g. a 3D :class:`~dolfinx_pdcuf.solid.SolidSolution`) for the true errors.
        route: solve route of the coupled models.
        max_iterations: most iterations.
        progress: called with each :class:`AdaptStep` as it is made.

    Returns:
        The :class:`AdaptResult` (history, verdict, the chosen model's case).

    Raises:
        InputError: tolerance not in (0, 1), an unknown quantity, a ladder name that is not a
            registered kinematics or that the section cannot carry, theta not in (0, 1].
    """
    t_start = time.perf_counter()
    lad = _check_inputs(tolerance, ladder, theta, max_iterations)
    tol = float(tolerance)
    kinds = [expansion_kind(k)[0] for k in lad]
    nodal = [k for k, kind in zip(lad, kinds) if kind.nodal]
    if not isinstance(case, SceneCase):
        if not callable(case):
            raise InputError(f"adapt_kinematics: case is a {type(case).__name__}; expected a SceneCase or a factory "
                             "called with kinematics=... (e.g. functools.partial(ibeam_scene, with_pd=False)).")
        case = case(kinematics=nodal[-1] if nodal else lad[-1])
        if not isinstance(case, SceneCase):
            raise InputError(f"adapt_kinematics: the factory returned a {type(case).__name__}, expected a SceneCase.")
    scene = case.scene
    for part in scene.beams:
        for k, kind in zip(lad, kinds):
            if kind.section_element is not None and kind.section_element != part.section.element:
                raise InputError(
                    f"adapt_kinematics: ladder step {k!r} needs a section meshed with {kind.section_element}, but "
                    f"beam {part.name!r} has a {part.section.element} section; build the scene with kinematics="
                    f"{k!r} (a factory is called so) or leave {k!r} out of the ladder.")
    available = _quantity_names(case)
    if quantities is None:
        qnames = tuple(n for n in available if n != ENERGY) or (ENERGY,)
    else:
        if isinstance(quantities, str):
            quantities = [quantities]
        qnames = tuple(quantities)
        unknown = [n for n in qnames if n not in available]
        if unknown or not qnames:
            raise InputError(f"adapt_kinematics: quantities {unknown or list(qnames)} are not quantities of scene "
                             f"{scene.name!r}; it has {available}.")
    if zone_kinematics == "auto":
        zkin = (nodal[-1] if nodal else None) if scene.zones else None
    elif zone_kinematics is None:
        zkin = None
    else:
        el = expansion_kind(zone_kinematics)[0].section_element
        bad = [p.name for p in scene.beams if el is not None and p.section.element != el]
        if bad:
            raise InputError(f"adapt_kinematics: zone_kinematics={zone_kinematics!r} needs sections meshed with {el}; "
                             f"beams {bad} are not. Build the scene with kinematics={zone_kinematics!r}.")
        zkin = str(zone_kinematics)

    ref: dict[str, float] = {}
    if reference is not None:
        if isinstance(reference, Mapping):
            ref = {k: float(v) for k, v in reference.items() if k in qnames}
        elif hasattr(reference, "displacement"):
            rq = default_quantities(case, reference)
            ref = {k: float(rq[k]) for k in qnames if k in rq}
        else:
            raise InputError(f"adapt_kinematics: reference of type {type(reference).__name__}; expected a dict of "
                             "values or a solution with displacement(points).")

    # element levels per part; fixed (-1 level) elements carry zkin
    ends = [np.asarray(p.ends, dtype=float) for p in scene.beams]
    levels = [np.zeros(e.size - 1, dtype=np.int64) for e in ends]
    fixed = [np.zeros(e.size - 1, dtype=bool) for e in ends]
    if zkin is not None:
        for pi, (part, e) in enumerate(zip(scene.beams, ends)):
            lo, hi = e[:-1], e[1:]
            tl = 1e-9 * (e[-1] - e[0])
            for z in scene.zones:
                if z.name not in part.section.footprints:
                    continue
                inside = np.flatnonzero((hi > z.lo[1] + tl) & (lo < z.hi[1] - tl))
                if inside.size:
                    a, b = max(inside.min() - 1, 0), min(inside.max() + 1, lo.size - 1)
                    fixed[pi][a:b + 1] = True
    top = len(lad) - 1

    def layout_of(lv: Sequence[npt.NDArray[np.int64]]) -> tuple[tuple[tuple[float, float, str], ...], ...]:
        out = []
        for pi, e in enumerate(ends):
            names = [zkin if fixed[pi][j] else lad[int(lv[pi][j])] for j in range(e.size - 1)]
            rng: list[tuple[float, float, str]] = []
            for j, k in enumerate(names):
                if rng and rng[-1][2] == k:
                    rng[-1] = (rng[-1][0], float(e[j + 1]), k)
                else:
                    rng.append((float(e[j]), float(e[j + 1]), k))
            out.append(tuple(rng))
        return tuple(out)

    def case_of(lay) -> SceneCase:
        beams = tuple(replace(p, kinematics=r[0][2] if len(r) == 1 else r, near_zones=None)
                      for p, r in zip(scene.beams, lay))
        return replace(case, scene=replace(scene, beams=beams))

    solved: dict[Any, tuple[SceneCase, SceneModel, SceneSolution, float]] = {}

    def solve(lay):
        if lay not in solved:
            t0 = time.perf_counter()
            c = case_of(lay)
            m = build(c.scene)
            s = m.solve(route=route)
            while len(solved) > 1:  # keep the two latest models (the enriched one often comes back)
                solved.pop(next(iter(solved)))
            solved[lay] = (c, m, s, time.perf_counter() - t0)
        return solved[lay]

    steps: list[AdaptStep] = []
    converged, reason = False, ""
    cache: dict = {}
    for it in range(max_iterations):
        t0 = time.perf_counter()
        lay = layout_of(levels)
        c_case, c_model, c_sol, t_model = solve(lay)
        q_c = _quantities(c_case, c_model, c_sol, qnames)
        true = _relative(q_c, ref) if ref else {}
        cand = [~f & (lv < top) for f, lv in zip(fixed, levels)]
        base = dict(iteration=it, layout=lay, fe_dofs=int(c_model.fe_dofs), pd_dofs=int(c_model.pd_dofs),
                    quantities=q_c, true_error=max((abs(v) for v in true.values()), default=None) if ref else None,
                    true_errors=true, time_model=t_model)
        if not any(c.any() for c in cand):
            steps.append(AdaptStep(**base, enriched_quantities={}, enriched_fe_dofs=None, estimate=None,
                                   indicators=tuple(tuple(0.0 for _ in lv) for lv in levels),
                                   indicator_kind=tuple(tuple("fixed" for _ in lv) for lv in levels), marked=(),
                                   time=time.perf_counter() - t0))
            last = steps[-2].estimate if len(steps) > 1 else None
            reason = (f"the ladder ends: every adaptable element has {lad[-1]}, so no estimate can be made; the "
                      f"tolerance {100 * tol:g} % is not confirmed"
                      + ("" if last is None else f" (the previous model's estimate: {100 * last:.3g} %)"))
            break
        c_elems = _elements(c_model, c_sol, ends)
        enr_levels = [lv + c for lv, c in zip(levels, cand)]
        e_lay = layout_of(enr_levels)
        e_case, e_model, e_sol, _ = solve(e_lay)
        q_f = _quantities(e_case, e_model, e_sol, qnames)
        est_k = _relative(q_c, q_f)
        est = max(abs(v) for v in est_k.values())
        ind = _indicators(c_elems, _elements(e_model, e_sol, ends), cache)
        cache.clear()
        eta = [np.array([ind.get((pi, j), (0.0, ""))[0] for j in range(lv.size)]) for pi, lv in enumerate(levels)]
        kind = tuple(tuple("fixed" if not cand[pi][j] else ind.get((pi, j), (0.0, "change"))[1]
                           for j in range(lv.size)) for pi, lv in enumerate(levels))
        marked: tuple[tuple[int, int], ...] = ()
        if est > tol:
            flat = [(pi, j) for pi, c in enumerate(cand) for j in np.flatnonzero(c)]
            vals = np.array([eta[pi][j] for pi, j in flat])
            pick = _doerfler(vals, float(theta))
            marked = tuple(sorted((int(flat[i][0]), int(flat[i][1])) for i in pick))
        steps.append(AdaptStep(**base, enriched_quantities=q_f, enriched_fe_dofs=int(e_model.fe_dofs), estimate=est,
                               indicators=tuple(tuple(float(v) for v in e) for e in eta), indicator_kind=kind,
                               marked=marked, time=time.perf_counter() - t0))
        if progress is not None:
            progress(steps[-1])
        if est <= tol:
            converged = True
            reason = f"converged: estimate {100 * est:.3g} % <= tolerance {100 * tol:g} %"
            break
        for pi, j in marked:
            levels[pi][j] += 1
    else:
        reason = (f"stopped after max_iterations = {max_iterations} with estimate {100 * steps[-1].estimate:.3g} % > "
                  f"tolerance {100 * tol:g} %: not converged")
    if steps and progress is not None and steps[-1].estimate is None:
        progress(steps[-1])
    final_case = case_of(steps[-1].layout)
    return AdaptResult(tuple(steps), tol, qnames, lad, converged, reason, ref, final_case,
                       time.perf_counter() - t_start, peak_memory_mb())


def adapt_row(result: AdaptResult, knobs: Mapping[str, Any] | None = None, label: str | None = None) -> Row:
    """The :class:`~dolfinx_pdcuf.studies.rows.Row` of an adaptive model, for sweeps and tables.

    The dofs and quantities are the chosen model's; ``time_total`` is the whole loop's (every
    model it solved), ``time_solve`` the chosen model's build and solve; ``knobs["kinematics"]``
    is the compact layout. A loop that did not meet its tolerance still gives its row (its
    ``failure`` field names the reason, ``status`` stays "ok": the model solved).
    """
    s = result.final
    row: Row = {"label": label or f"adaptive {100 * result.tolerance:g} %",
                "knobs": {**dict(knobs or {}), "kinematics": s.kinematics},
                "status": "ok", "failure": None if result.converged else result.reason, "phase": None,
                "fe_dofs": s.fe_dofs, "pd_dofs": s.pd_dofs, "dofs": s.fe_dofs + s.pd_dofs,
                "time_solve": s.time_model, "time_total": result.time_total, "route": "adaptive",
                "iterations": len(result.steps), "quantities": dict(s.quantities),
                "peak_rss_mb": result.peak_rss_mb}
    return row
