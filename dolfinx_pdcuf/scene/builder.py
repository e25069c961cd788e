"""Declarative scenes: beams, PD zones, supports, loads -> the model that the scene needs.

A :class:`Scene` says *what* the structure is; :func:`build` makes only what it asks for:

* no PD zone: a pure-FE :class:`~dolfinx_pdcuf.cuf.beam_model.BeamModel`;
* PD zones: for every beam whose axial range meets a zone, the section over the zone's
  y-range leaves out the zone's *footprint* (a footprint of the section named like the
  zone), so FE and PD never stiffen each other; where a zone takes the whole section the
  beam is split in two. The PD particles fill the zone's *core* box and, for the volume
  interface variants, an overlap into the surrounding beam material; the particles that lie
  in beam material are tied to that beam by Lagrange multipliers
  (:func:`~dolfinx_pdcuf.coupling.ties.material_particles`), on end faces and lateral faces alike.

Supports and loads act on the beams; where that would miss PD particles the builder does it for
them or refuses (tests/test_bad_input_scenes.py):

* a ``Symmetry("x"/"z")`` plane on a face of a zone's core box mirrors the zone (the half model
  of a symmetric zone: :class:`~dolfinx_pdcuf.coupling.hybrid.PDSymmetry`, mirrored ghosts,
  the normal component fixed on the plane); S1 cut at x = 0 matches the whole bar to 1e-13
  (the beam-only symmetry was 2.3 % off, node layout, and 1.6 %, cell layout); planes through
  a zone elsewhere, and supports inside a zone's y-range, are refused;
* a ``BodyForce`` over all beams loads the zones' core particles too (``b w_i dx^3``, the
  weights summing to the core volume); point, section-plane and lateral loads on a zone are refused;
* a zone much stiffer than the beam gets the tied layers' element ends by default
  (``BeamPart.tie_element_ends``), and a warning while the tied layers' elements are longer than dx.

The zones take their material from the beams (:func:`resolve_zone_materials`): ``PDPart(E=None)``
the Young's modulus of the section material it replaces, a PD material of adjustable Poisson
ratio named without it (``material="lps"``) that material's nu; a PD material of another Poisson
ratio than the beam's (bond-based PD: 1/4) is refused unless ``PDPart(poisson_mismatch="allow")``,
which builds it and records the mismatch (:attr:`SceneModel.poisson_mismatches`,
``SceneSolution.summary()["poisson_mismatch"]``).

Interface variants (docs/method/coupling.md):

* ``"face"`` (a), the paper's: particles on the core faces that touch beam material (grid
  nodes, so it needs ``layout="node"``) are tied; the zone does not overlap the beam.
* ``"layer"`` (b), the default: the zone reaches one horizon (rounded up to whole grid
  spacings) into the beam material and that layer is tied: the PD zone gets the volume
  boundary condition PD needs. The bonds among tied particles are dropped (they would
  count the overlap's stiffness twice).
* ``"overlap"`` (c): as (b) with a user-given overlap length.

Why (b) is the default, measured on S1 (tests/test_coupling.py, demos/demo_bar_tension.py):
tying the face layer only leaves an interface kink (strain next to the interface over the
mid-zone strain) of 1.40 (delta = 2) and 2.37 (delta = 3); a layer one horizon thick brings
it to 1.06 for both, at the cost of one horizon of extra particles per interface.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import numpy.typing as npt
from mpi4py import MPI

from dolfinx_pdcuf.coupling import routes
from dolfinx_pdcuf.coupling.hybrid import HybridModel, HybridSolution, PDSymmetry, mirror_pd_block
from dolfinx_pdcuf.coupling.routes import DIRECT_MAX_PD_DOFS  # noqa: F401  (re-exported: the 'auto' threshold)
from dolfinx_pdcuf.coupling.ties import Tie, material_particles
from dolfinx_pdcuf.cuf.axial import AxialMesh
from dolfinx_pdcuf.cuf.beam import Beam, BeamSegment
from dolfinx_pdcuf.cuf.beam_model import BeamModel, BeamSolution
from dolfinx_pdcuf.cuf.expansions import Expansion, make_expansion
from dolfinx_pdcuf.cuf.joints import BeamJoint
from dolfinx_pdcuf.cuf.loads import BodyForce, LateralTraction, PointForce, Symmetry
from dolfinx_pdcuf.cuf.section import CrossSection
from dolfinx_pdcuf.errors import ConvergenceError, InputError, ResourceError, SingularSystemError
from dolfinx_pdcuf.peridynamics import PDBlock, PDZone, PredicateRegion
from dolfinx_pdcuf.peridynamics.cracks import sample_surface
from dolfinx_pdcuf.scene.types import STIFF_ZONE_RATIO, BeamPart, PDPart, Scene, _has_nu_field


@dataclass
class SceneSolution:
    """A solved scene: the FE solution, and the PD fields when there are zones."""

    model: SceneModel
    fe: BeamSolution
    hybrid: HybridSolution | None
    times: dict[str, float] = field(default_factory=dict)

    def pd_displacement(self, zone: int | str = 0) -> npt.NDArray[np.float64]:
        """(N, 3) displacement of the particles of a zone."""
        if self.hybrid is None:
            raise InputError("this scene has no PD zone.")
        return self.hybrid.pd_displacement(self.model.zone_index(zone)).reshape(-1, 3)

    def summary(self) -> dict[str, Any]:
        """Dof counts, the coupled solve's method and residuals (with zones) and the phase times;
        ``poisson_mismatch`` where zones were built with another Poisson ratio than their beam's.
        """
        out: dict[str, Any] = {"fe_dofs": self.model.fe_dofs, "pd_dofs": self.model.pd_dofs}
        if self.model.poisson_mismatches:
            out["poisson_mismatch"] = self.model.poisson_mismatch_text()
        if self.hybrid is not None:
            info = self.hybrid.info
            out.update(method=info.method, residual_equilibrium=info.residual_equilibrium,
                       residual_constraint=info.residual_constraint,
                       multipliers=self.model.hybrid.num_multipliers)
        out.update({f"time_{k}": v for k, v in self.times.items()})
        return out


class SceneModel:
    """What :func:`build` makes of a scene (see the module notes)."""

    def __init__(self, scene: Scene, comm: MPI.Comm = MPI.COMM_SELF) -> None:
        t0 = time.perf_counter()
        self.comm = comm
        _check_zones(scene)
        scene, self.poisson_mismatches = resolve_zone_materials(scene)
        #: The scene as built: its zones with the E and nu they took from the beams.
        self.scene = scene
        _check_supports_and_loads(scene)
        self.beams: list[Beam] = []
        self.joints: list[BeamJoint] = []
        for part in scene.beams:
            part = _with_tie_ends(part, scene.zones)
            _warn_material_mismatch(part, scene.zones)
            beams, joints = _beams_of(part, scene.zones)
            self.beams += beams
            self.joints += joints
        self.beam_model = BeamModel(self.beams, scene.supports, scene.loads, comm=comm, joints=self.joints)
        t1 = time.perf_counter()
        self.blocks: list[PDBlock] = []
        self.ties: list[Tie] = []
        self.pd_symmetry: list[PDSymmetry | None] = []
        for zi, z in enumerate(scene.zones):
            _check_cracks(scene, z, self.beams)
            zone = _pd_zone(z, self.beams)
            block = PDBlock(zone)
            plane = _symmetry_plane(scene, z)
            if plane is not None and z.zone.cracks:
                raise InputError(
                    f"Scene {scene.name!r}: PD zone {z.name!r} has cracks and lies on the symmetry plane "
                    f"{'xyz'[plane[0]]} = {plane[1]:g}; a mirrored zone does not mirror its cracks yet. Model the "
                    "whole zone (drop the Symmetry support).")
            self.pd_symmetry.append(None if plane is None else
                                    mirror_pd_block(block, PDBlock(_mirrored(zone, *plane)), *plane))
            # The energy of the tied layer is dropped from K^PD (HybridModel.pd_stiffness: the bonds
            # among tied particles for a pair stencil, the tied particles' families for LPS).
            for b in self.beams:
                p = material_particles(block, b, z.lo, z.hi)
                if p.size:
                    self.ties.append(Tie(block=zi, beam=b.name, thickness=z.tie_depth, particles=p))
            self.blocks.append(block)
        t2 = time.perf_counter()
        body = [ld for ld in scene.loads if isinstance(ld, BodyForce)]
        pd_loads = [_pd_body_load(b, z, body) for b, z in zip(self.blocks, scene.zones)]
        self.hybrid = (HybridModel(self.beam_model, self.blocks, self.ties, pd_loads=pd_loads, comm=comm,
                                   pd_symmetry=self.pd_symmetry)
                       if self.blocks else None)
        self.times = {"build_fe": t1 - t0, "build_pd": t2 - t1, "coupling": time.perf_counter() - t2}

    #: Zones built with a PD material of another Poisson ratio than the beam material they
    #: replace (``PDPart(poisson_mismatch="allow")``): ``{"zone", "beam", "nu_pd", "nu_beam"}`` each.
    poisson_mismatches: list[dict[str, Any]]

    def poisson_mismatch_text(self) -> str:
        """The mismatches in one line, e.g. ``"bar_pd: PD nu 0.25, beam 'bar' nu 0.33"`` ("" for none)."""
        return "; ".join(f"{d['zone']}: PD nu {d['nu_pd']:g}, beam {d['beam']!r} nu "
                         f"{', '.join(f'{v:g}' for v in d['nu_beam'])}" for d in self.poisson_mismatches)

    @property
    def fe_dofs(self) -> int:
        """Number of FE (beam) dofs of the model."""
        return self.beam_model.num_dofs

    @property
    def pd_dofs(self) -> int:
        """Number of PD dofs of the model (3 per particle, all zones)."""
        return int(sum(b.n_dofs for b in self.blocks))

    def zone_index(self, zone: int | str) -> int:
        """Index of a PD zone given by its index or its name (InputError for an unknown name or index)."""
        names = [z.name for z in self.scene.zones]
        if isinstance(zone, str):
            if zone not in names:
                raise InputError(f"no PD zone {zone!r}; the scene has {names}.")
            return names.index(zone)
        if isinstance(zone, (bool, np.bool_)) or not isinstance(zone, (int, np.integer)) \
                or not 0 <= zone < len(names):
            raise InputError(f"PD zone {zone!r}: expected a zone name or an index 0 <= i < {len(names)}; the scene "
                             f"has {len(names)} zone(s) {names}.")
        return int(zone)

    def solve(self, route: str = "auto", petsc_options: Mapping[str, Any] | None = None,
              refine: bool | None = None, **options: Any) -> SceneSolution:
        """Solve the scene.

        Args:
            route: "auto" (pure FE: direct; coupled: the rule of
                :func:`~dolfinx_pdcuf.coupling.routes.choose_route`) or a route registered in
                :mod:`dolfinx_pdcuf.coupling.routes` ("kkt", "condensed", "condensed-gamg",
                "condensed-gmg", or one of your own).
            petsc_options: PETSc options overriding the route's defaults.
            refine: Refine the coupled solve with the residual in extended precision (default:
                on for the direct routes, off for the iterative ones; a route registered without
                a ``refine`` option is called without it when it is None). Without a PD zone it is
                ignored, with a warning.
            **options: Options of the route (:func:`~dolfinx_pdcuf.coupling.routes.solve`), e.g.
                ``multigrid={"smoothing": (1, 3)}`` for ``"condensed-gmg"``
                (:func:`~dolfinx_pdcuf.coupling.routes.solve_condensed_gmg`); an option the route does
                not take is an InputError. Without a PD zone they are ignored, with a warning.
        """
        try:
            return self._solve(route, petsc_options, refine, options)
        except SingularSystemError as exc:
            hint = "" if isinstance(exc, (ResourceError, ConvergenceError)) else dependent_terms_hint(self.beams)
            if hint:
                raise SingularSystemError(f"{exc} {hint}") from exc
            raise

    def _solve(self, route: str, petsc_options: Mapping[str, Any] | None, refine: bool | None = None,
               options: Mapping[str, Any] | None = None) -> SceneSolution:
        options = dict(options or {})
        t0 = time.perf_counter()
        if self.hybrid is None:
            if route != "auto":
                names = routes.route_names()
                if route not in names:
                    raise InputError(f"route={route!r}; expected 'auto' or one of {list(names)}.")
                warnings.warn(f"route={route!r} is ignored: scene {self.scene.name!r} has no PD zone, so it is solved "
                              "as a pure-FE beam model (direct solve); leave route='auto'.", UserWarning, stacklevel=3)
            if refine is not None:
                warnings.warn(f"refine={refine!r} is ignored: scene {self.scene.name!r} has no PD zone, and the "
                              "pure-FE beam model's direct solve does not take it; leave refine unset.", UserWarning,
                              stacklevel=3)
            if options:
                warnings.warn(f"route options {sorted(options)} are ignored: scene {self.scene.name!r} has no PD zone, "
                              "so it is solved as a pure-FE beam model (direct solve).", UserWarning, stacklevel=3)
            sol = self.beam_model.solve(petsc_options=petsc_options)
            return SceneSolution(self, sol, None, dict(self.times, solve=time.perf_counter() - t0))
        if refine is not None:
            options["refine"] = refine
        hs = routes.solve(self.hybrid, route, petsc_options, **options)
        return SceneSolution(self, hs.beam_solution(), hs, dict(self.times, solve=time.perf_counter() - t0))


#: Gram-matrix condition of a beam's Taylor terms above which a failed solve names them.
DEPENDENT_TERMS_COND: float = 1e14


def dependent_terms_hint(beams: Sequence[Beam]) -> str:
    """Why a supported structure can still be singular: Taylor terms that are numerically
    dependent on the section material of some segment (:meth:`Beam.term_conditioning`).
    Returns "" when no segment's condition exceeds :data:`DEPENDENT_TERMS_COND`.
    """
    worst = None
    for b in beams:
        for y0, y1, cond in b.term_conditioning():
            if cond > DEPENDENT_TERMS_COND and (worst is None or cond > worst[3]):
                worst = (b, y0, y1, cond)
    if worst is None:
        return ""
    b, y0, y1, cond = worst
    return (f"The supports hold every rigid-body motion (checked before the solve); the likely cause is the "
            f"kinematics: the {b.kinematics} terms of beam {b.name!r} are numerically dependent on its section "
            f"material at {y0:g} <= y <= {y1:g} (Gram matrix condition {cond:.2g}, against 1 / eps = 4.5e15 "
            f"in float64). "
            f"A Taylor order that high cannot be told apart on walls that fill so little of the section's "
            f"bounding box: use a lower Taylor order or a Lagrange expansion (e.g. L9) there.")


def build(scene: Scene, comm: MPI.Comm = MPI.COMM_SELF) -> SceneModel:
    """Build the model a scene needs (pure FE, or FE + PD + ties)."""
    if not isinstance(scene, Scene):
        raise InputError(f"build: expected a Scene, got {type(scene).__name__}.")
    return SceneModel(scene, comm)


# --------------------------------------------------------------------------- internals
def _check_zones(scene: Scene) -> None:
    names = [z.name for z in scene.zones]
    if len(set(names)) != len(names):
        raise InputError(f"Scene {scene.name!r}: PD zone names must be distinct, got {names}.")
    for i, a in enumerate(scene.zones):
        for b in scene.zones[i + 1:]:
            gap = np.minimum(a.hi, b.hi) - np.maximum(a.lo, b.lo)
            if np.all(gap > 0):
                raise InputError(
                    f"Scene {scene.name!r}: PD zones {a.name!r} and {b.name!r} overlap; PD zones must be disjoint "
                    "(merge them into one zone or move them apart).")
        inside = False
        for part in scene.beams:
            tol = 1e-9 * (part.ends[-1] - part.ends[0])
            if part.ends[0] - tol <= a.lo[1] and a.hi[1] <= part.ends[-1] + tol:
                lo, hi = part.section.bounding_box()
                xtol = 1e-9 * part.section.size
                if np.all(np.asarray(a.lo)[[0, 2]] >= lo - xtol) and np.all(np.asarray(a.hi)[[0, 2]] <= hi + xtol):
                    inside = True
        if not inside:
            raise InputError(
                f"Scene {scene.name!r}: PD zone {a.name!r} (lo={a.lo}, hi={a.hi}) lies in no beam: its y-range "
                "must fall in a beam's range and its (x, z) extent within that beam's section.")


def _check_cracks(scene: Scene, z: PDPart, beams: Sequence[Beam]) -> None:
    """Refuse a crack of a zone that runs out of the core box into beam material.

    There (and in the zone's tied layer, which lies in beam material) the beam's kinematics
    hold the material together, so the crack would not open. Points on the crack surface
    (spacing dx / 4) outside the core are located in the beams; the message gives, per axis
    and side, how far the core must grow (whole grid spacings) to hold the crack.
    """
    if not z.zone.cracks:
        return
    pts = sample_surface(z.zone.cracks, 0.25 * z.dx)
    lo, hi = np.asarray(z.lo), np.asarray(z.hi)
    tol = 1e-6 * z.dx
    out = np.flatnonzero(np.any((pts < lo - tol) | (pts > hi + tol), axis=1))
    hit = np.zeros(out.size, dtype=bool)
    for b in beams:  # a few beams
        if out.size:
            hit |= b.contains(pts[out])
    if not hit.any():
        return
    bad = pts[out[hit]]
    grow = []
    for d in range(3):
        for side, amount in (("-", lo[d] - bad[:, d].min()), ("+", bad[:, d].max() - hi[d])):
            if amount > tol:
                n = np.ceil(amount / z.dx - 1e-9) * z.dx
                grow.append(f"{'xyz'[d]}{side} by {n:g} (to {'xyz'[d]} = {lo[d] - n if side == '-' else hi[d] + n:g})")
    first = tuple(float(v) for v in np.round(bad[0], 6))
    raise InputError(
        f"Scene {scene.name!r}: a crack of PD zone {z.name!r} leaves the core box lo={z.lo}, hi={z.hi} into beam "
        f"material (first at {first}), where the beam's kinematics hold it closed. Grow the "
        f"core along {', '.join(grow)}, or shorten the crack (the tied layer, {z.tie_depth:g} deep, lies outside "
        "the grown core).")


def _footprint_cells(section: CrossSection, name: str) -> npt.NDArray[np.int32]:
    """Section cells inside the footprint ``name`` (the material a PD zone there replaces)."""
    return np.flatnonzero(section.cell_footprint & (1 << section.footprint_id(name))).astype(np.int32)


def _replaced_materials(part: BeamPart, z: PDPart) -> list[Any]:
    """Materials of the section cells that the zone's footprint covers (empty: the zone is not in this part)."""
    sec = part.section
    if z.name not in sec.footprints:
        return []
    comps = np.unique(sec.cell_component[_footprint_cells(sec, z.name)])
    return [sec.materials[sec.components[int(c)]] for c in comps]


def _stiffness_ratio(part: BeamPart, z: PDPart) -> float:
    """E of the PD zone over the largest Young's modulus of the section material it replaces (0 if unknown)."""
    Es = [float(m.E) for m in _replaced_materials(part, z) if isinstance(getattr(m, "E", None), (int, float))]
    return float(z.E) / max(Es) if Es else 0.0


def _zones_in(part: BeamPart, zones: Sequence[PDPart]) -> list[PDPart]:
    y0, y1 = part.ends[0], part.ends[-1]
    return [z for z in zones if min(z.hi[1], y1) - max(z.lo[1], y0) > 0 and z.name in part.section.footprints]


def _with_tie_ends(part: BeamPart, zones: Sequence[PDPart]) -> BeamPart:
    """The part with element ends added at the depth of the zones' tied layers: for every zone
    when it asks for them (``tie_element_ends=True``), for the zones at least
    :data:`~dolfinx_pdcuf.scene.types.STIFF_ZONE_RATIO` times stiffer than the material they
    replace by default (None).
    """
    if part.tie_element_ends is False:
        return part
    if part.tie_element_ends is None:
        zones = [z for z in _zones_in(part, zones) if _stiffness_ratio(part, z) >= STIFF_ZONE_RATIO]
    ends = np.asarray(part.ends)
    y0, y1 = ends[0], ends[-1]
    tol = 1e-9 * (y1 - y0)
    new = [v for z in zones for v in (z.lo[1] - z.tie_depth, z.hi[1] + z.tie_depth)
           if y0 + tol < v < y1 - tol and np.min(np.abs(ends - v)) > tol]
    if not new:
        return part
    return replace(part, ends=tuple(np.unique(np.concatenate([ends, new]))))


#: |nu_PD - nu_beam| above which a zone's Poisson ratio is not the beam's.
POISSON_RTOL: float = 1e-6


def resolve_zone_materials(scene: Scene) -> tuple[Scene, list[dict[str, Any]]]:
    """The scene with every zone's material taken from, and checked against, the beams it sits in.

    For every zone, the section materials its footprint covers (in every beam it sits in):

    * ``PDPart(E=None)`` (``"E"`` in ``from_beam``) takes their Young's modulus, which must be one;
    * a PD material of adjustable Poisson ratio named without one (``"nu"`` in ``from_beam``,
      e.g. ``material="lps"``) takes their Poisson ratio, which must be one;
    * then the PD material's ``poisson_ratio`` must equal every covered material's nu (to
      :data:`POISSON_RTOL`), or the zone is a different material from its surroundings: the
      lateral strains jump at the interfaces and the beam around a bond-based zone (nu = 1/4)
      of nu = 0.33 is measurably off (docs/results.md, "PD zones for any Poisson ratio").

    Materials without E or nu (an anisotropic section) are not compared; a zone that must
    take E or nu from them is refused.

    Returns:
        The scene with the resolved zones (``from_beam`` emptied) and the list of the allowed
        mismatches (``PDPart(poisson_mismatch="allow")``): ``{"zone", "beam", "nu_pd", "nu_beam"}``.

    Raises:
        InputError: A zone to take E or nu from materials of several values (or none), or a
            mismatch of Poisson ratios without ``poisson_mismatch="allow"``; the message names
            the zone, the beam, both values and the cures.
    """
    zones: list[PDPart] = []
    mismatches: list[dict[str, Any]] = []
    for z in scene.zones:
        covered = [(part.name, m) for part in scene.beams if _zones_in(part, (z,))
                   for m in _replaced_materials(part, z)]
        beams = sorted({b for b, _ in covered})
        if not beams:  # in no beam's footprint: _beams_of names the missing footprint
            zones.append(z)
            continue
        zone = z.zone
        for key in z.from_beam:
            vals = sorted({float(getattr(m, key)) for _, m in covered
                           if isinstance(getattr(m, key, None), (int, float, np.floating))})
            what = "Young's modulus" if key == "E" else "Poisson ratio"
            if len(vals) != 1:
                found = (f"materials of {len(vals)} different values {', '.join(f'{v:g}' for v in vals)}" if vals
                         else "no material with that constant")
                raise InputError(
                    f"PD zone {z.name!r}: it takes its {what} {key} from the section material it replaces (beam(s) "
                    f"{beams}), but covers {found}; give it explicitly, PDPart(..., {key}=...)"
                    + (", material={'model': ..., 'nu': ...}" if key == "nu" else "") + ".")
            if key == "E":
                zone = replace(zone, E=vals[0])
            elif not _has_nu_field(zone.material):
                raise InputError(f"PD zone {z.name!r}: from_beam names 'nu', but its PD material "
                                 f"{zone.material.name!r} has no parameter nu (its Poisson ratio is "
                                 f"{zone.material.poisson_ratio:g}); drop 'nu' from from_beam.")
            else:
                zone = replace(zone, material=replace(zone.material, nu=vals[0]))
        nu_pd = float(zone.material.poisson_ratio)
        for b in beams:
            nus = sorted({float(m.nu) for name, m in covered if name == b
                          and isinstance(getattr(m, "nu", None), (int, float, np.floating))})
            if not any(abs(nu - nu_pd) > POISSON_RTOL for nu in nus):
                continue
            if z.poisson_mismatch != "allow":
                raise InputError(
                    f"PD zone {z.name!r}: its PD material {zone.material.name!r} has Poisson ratio {nu_pd:g}, the "
                    f"material of beam {b!r} it replaces nu = {', '.join(f'{v:g}' for v in nus)}: the zone would be "
                    "a different material from its surroundings (lateral strains jump at the interfaces). Use a "
                    "state-based PD material of any Poisson ratio, PDPart(..., material='lps') (it takes the beam's "
                    "nu), or build the mismatch anyway with PDPart(..., poisson_mismatch='allow') (recorded in the "
                    "results as poisson_mismatch).")
            mismatches.append({"zone": z.name, "beam": b, "nu_pd": nu_pd, "nu_beam": nus})
        zones.append(replace(z, zone=zone, from_beam=()) if zone is not z.zone or z.from_beam else z)
    return replace(scene, zones=tuple(zones)), mismatches


def _warn_material_mismatch(part: BeamPart, zones: Sequence[PDPart]) -> None:
    """Warn where a PD zone is much stiffer than the material it replaces in a way that the model gets wrong.

    A zone at least :data:`~dolfinx_pdcuf.scene.types.STIFF_ZONE_RATIO` times stiffer than the
    beam while an element of the (final) beam mesh in its tied layer is longer than dx: the
    stiff bonds into the tied layer hold that element's strain (S1, one B2 per beam, tip
    against 2 mm elements: -4.8 % at ratio 10, -8.4 % at 100, -15 % at 1e8 with the tied
    layers' ends; -11 %, -51 % and -100 % without). (A mismatch of Poisson ratios is an error
    or recorded: :func:`resolve_zone_materials`.)
    """
    ends = np.asarray(part.ends)
    for z in _zones_in(part, zones):
        ratio = _stiffness_ratio(part, z)
        if ratio < STIFF_ZONE_RATIO:
            continue
        t = z.tie_depth
        h = 0.0
        for a, b in ((z.lo[1] - t, z.lo[1]), (z.hi[1], z.hi[1] + t)):
            el = [(e0, e1) for e0, e1 in zip(ends[:-1], ends[1:]) if min(e1, b) - max(e0, a) > 1e-9 * z.dx]
            h = max([h] + [e1 - e0 for e0, e1 in el])
        if h > z.dx * (1 + 1e-9):
            warnings.warn(
                f"PD zone {z.name!r} is {ratio:.3g} times stiffer than beam {part.name!r}, and the beam's elements "
                f"in its tied layers (y in [{z.lo[1] - t:g}, {z.lo[1]:g}] and [{z.hi[1]:g}, {z.hi[1] + t:g}]) are up "
                f"to {h:g} long against dx = {z.dx:g}: the stiff bonds into the tied layer hold those elements' "
                "strain and the beam comes out too stiff (S1 bar, one B2 per beam: the tip 4.8 % low at ratio 10, "
                "8.4 % at 100, 15 % at 1e8 with the tied layers' element ends, tie_element_ends=True, the default "
                "for stiff zones; 11 %, 51 %, 100 % low without). Add element ends every dx through the tied "
                "layers.", UserWarning, stacklevel=4)


def _check_supports_and_loads(scene: Scene) -> None:
    """Supports and loads act on the beams only: refuse those that would miss a PD zone's particles.

    Raises:
        InputError: A Clamp / FixDofs / Symmetry("y") / RigidEnd section strictly inside a zone's
            y-range, a Symmetry plane cutting or touching a zone (with its tied layer) elsewhere than
            on an x or z face of its core box (the half model: :func:`_symmetry_plane`), a PointForce
            in a zone's core, a section-plane load (SurfaceTraction, ...) through a zone, or a
            BodyForce restricted to a beam or to components in a scene with zones.
    """
    for z in scene.zones:
        lo, hi, t = np.asarray(z.lo), np.asarray(z.hi), z.tie_depth
        tol = 1e-6 * z.dx
        span = {a: f"{c} in [{lo[i]:g}, {hi[i]:g}]" for i, (a, c) in enumerate(zip("xyz", "xyz"))}
        for s in scene.supports:
            if isinstance(s, Symmetry):
                i = "xyz".index(s.plane)
                on_face = s.plane != "y" and min(abs(s.value - lo[i]), abs(s.value - hi[i])) <= tol
                if not on_face and lo[i] - t - tol <= s.value <= hi[i] + t + tol:
                    raise InputError(
                        f"Scene {scene.name!r}: {s!r} cuts or touches PD zone {z.name!r} ({span[s.plane]}, tied layer "
                        f"{t:g} deep): the PD zone can be mirrored about a plane x or z on a face of its core box "
                        "only (the half model of a symmetric zone). Put the plane on the zone's face (cut the "
                        "zone at the plane), model the whole structure, or move the plane away from the zone.")
                continue
            y = getattr(s, "y", None)
            if y is not None and lo[1] + tol < y < hi[1] - tol:
                raise InputError(
                    f"Scene {scene.name!r}: {s!r} lies inside PD zone {z.name!r} ({span['y']}): supports act on the "
                    "beam's sections, and the PD particles at that y would stay free. Put the support outside the "
                    "zone's y-range (e.g. on the beam's end) or move the zone.")
        for ld in scene.loads:
            if isinstance(ld, PointForce):
                p = np.asarray(ld.point)
                if np.all(p[[0, 2]] >= lo[[0, 2]] - tol) and np.all(p[[0, 2]] <= hi[[0, 2]] + tol) \
                        and lo[1] + tol < p[1] < hi[1] - tol:
                    raise InputError(
                        f"Scene {scene.name!r}: the PointForce at {ld.point} lies in PD zone {z.name!r} (core "
                        f"{tuple(lo)} - {tuple(hi)}): loads act on the beams, and the beam has no material there. "
                        "Apply it to beam material outside the zone.")
            elif hasattr(ld, "patch") and getattr(ld, "y", None) is not None \
                    and lo[1] + tol < ld.y < hi[1] - tol:  # SurfaceTraction, ResultantLoad, VaryingTraction
                q = ld.patch
                if q is None or (min(q.x1, hi[0]) > max(q.x0, lo[0]) and min(q.z1, hi[2]) > max(q.z0, lo[2])):
                    raise InputError(
                        f"Scene {scene.name!r}: the {type(ld).__name__} at y = {ld.y:g} (patch {q}) acts on a section "
                        f"plane through PD zone {z.name!r} ({span['y']}): it would miss the PD particles. Load the "
                        "beam's end faces, or a patch beside the zone's footprint.")
            elif isinstance(ld, LateralTraction) and min(ld.y1, hi[1]) - max(ld.y0, lo[1]) > tol:
                p0, p1 = np.asarray(ld.p0, dtype=float), np.asarray(ld.p1, dtype=float)
                if min(p0[0], p1[0]) <= hi[0] + tol and max(p0[0], p1[0]) >= lo[0] - tol \
                        and min(p0[1], p1[1]) <= hi[2] + tol and max(p0[1], p1[1]) >= lo[2] - tol:
                    raise InputError(
                        f"Scene {scene.name!r}: the LateralTraction on {tuple(ld.p0)} - {tuple(ld.p1)} over y in "
                        f"[{ld.y0:g}, {ld.y1:g}] meets PD zone {z.name!r} ({span['y']}, x in [{lo[0]:g}, {hi[0]:g}], "
                        f"z in [{lo[2]:g}, {hi[2]:g}]): lateral loads act on the beams, which leave the zone out, so "
                        f"its share would be lost. Leave the zone's y-range out of the traction (split it at "
                        f"y = {lo[1]:g} and {hi[1]:g}), or load a face away from the zone.")
            elif isinstance(ld, BodyForce) and (ld.beam is not None or ld.components is not None):
                raise InputError(
                    f"Scene {scene.name!r}: BodyForce with beam={ld.beam!r}, components={ld.components!r} in a scene "
                    f"with PD zone {z.name!r}: a body force restricted to beams or components does not reach the PD "
                    "particles. Give BodyForce(b) without beam/components (the PD zones then carry it too).")


def _symmetry_plane(scene: Scene, z: PDPart) -> tuple[int, float] | None:
    """The symmetry plane (axis, value) on a face of the zone's core box, if any (at most one)."""
    tol = 1e-6 * z.dx
    planes = [("xyz".index(s.plane), float(s.value)) for s in scene.supports
              if isinstance(s, Symmetry) and s.plane in ("x", "z")
              and min(abs(s.value - z.lo["xyz".index(s.plane)]), abs(s.value - z.hi["xyz".index(s.plane)])) <= tol]
    if len(planes) > 1:
        raise InputError(f"Scene {scene.name!r}: PD zone {z.name!r} lies on {len(planes)} symmetry planes "
                         f"{planes}; a zone is mirrored about one plane so far. Model the half structure instead "
                         "of the quarter.")
    return planes[0] if planes else None


def _mirrored(zone: PDZone, axis: int, value: float) -> PDZone:
    """The zone and its mirror image about the plane ``x_axis = value``, on the same grid."""
    lo, hi = zone.region.bounds()
    mlo, mhi = lo.copy(), hi.copy()
    mlo[axis], mhi[axis] = 2.0 * value - hi[axis], 2.0 * value - lo[axis]
    flo, fhi = np.minimum(lo, mlo), np.maximum(hi, mhi)
    tol = 1e-9 * zone.dx
    region = zone.region

    def inside(points: npt.NDArray[np.float64]) -> npt.NDArray[np.bool_]:
        m = points.copy()
        m[:, axis] = 2.0 * value - m[:, axis]
        return region.contains(points, tol) | region.contains(m, tol)

    return replace(zone, region=PredicateRegion(inside, tuple(flo), tuple(fhi)), origin=tuple(flo))


def _pd_body_load(block: PDBlock, z: PDPart, loads: Sequence[BodyForce]) -> npt.NDArray[np.float64] | None:
    """PD force vector of uniform body forces b over a zone's core: f_i = b w_i dx^3.

    The weight w_i is the particle's share of the core box, the product over x, y, z of 1
    (strictly inside), 1/2 (on a core face: the node layout) or 0 (in the tied overlap, whose
    material the beam loads), so that sum_i w_i dx^3 is the core volume in both layouts. The
    beams leave the zone's footprint out over its y-range: the total is b times the body's volume.
    """
    if not loads:
        return None
    lo, hi = np.asarray(z.lo), np.asarray(z.hi)
    tol = 1e-6 * z.dx
    x = block.x
    on = (np.abs(x - lo) <= tol) | (np.abs(x - hi) <= tol)
    inside = (x > lo + tol) & (x < hi - tol)
    w = np.prod(np.where(inside, 1.0, np.where(on, 0.5, 0.0)), axis=1) * z.dx ** 3
    b = np.sum([ld.b for ld in loads], axis=0)
    return (w[:, None] * b[None, :]).ravel()


def _kinematic_ranges(part: BeamPart, zones: Sequence[PDPart]) -> list[tuple[float, float, str]]:
    """(y0, y1, kinematics) pieces of a part covering its ends, neighbours distinct, bounds on element ends."""
    ends = np.asarray(part.ends)
    y0, y1 = float(ends[0]), float(ends[-1])
    tol = 1e-9 * (y1 - y0)
    if isinstance(part.kinematics, str):
        if part.near_zones is None:
            return [(y0, y1, part.kinematics)]
        near = []
        for z in zones:
            a, b = z.lo[1] - part.near_margin, z.hi[1] + part.near_margin
            if b <= y0 or a >= y1:
                continue
            # Outwards to element ends, strictly beyond the zone's faces (a joint on a face would
            # meet the holed section on one side and the whole one on the other).
            a = float(ends[(ends <= a + tol) & (ends < z.lo[1] - tol)].max(initial=y0))
            b = float(ends[(ends >= b - tol) & (ends > z.hi[1] + tol)].min(initial=y1))
            near.append([a, b])
        near.sort()
        merged: list[list[float]] = []
        for a, b in near:
            if merged and a <= merged[-1][1] + tol:
                merged[-1][1] = max(merged[-1][1], b)
            else:
                merged.append([a, b])
        ranges, y = [], y0
        for a, b in merged:
            if a > y + tol:
                ranges.append((y, a, part.kinematics))
            ranges.append((a, b, part.near_zones))
            y = b
        if y < y1 - tol:
            ranges.append((y, y1, part.kinematics))
    else:
        ranges = list(part.kinematics)
        y = y0
        for a, b, k in ranges:
            if abs(a - y) > tol or b <= a:
                raise InputError(
                    f"BeamPart {part.name!r}: kinematics ranges {part.kinematics} must cover [{y0:g}, {y1:g}] "
                    f"in order without gaps or overlaps (the range starting at {a:g} should start at {y:g}).")
            for v in (a, b):
                if np.min(np.abs(ends - v)) > tol:
                    raise InputError(
                        f"BeamPart {part.name!r}: the kinematics range bound y = {v:g} is not an element end "
                        f"({list(part.ends)}); add it to the element ends.")
            y = b
        if abs(y - y1) > tol:
            raise InputError(f"BeamPart {part.name!r}: kinematics ranges end at {y:g}, the beam at {y1:g}.")
    out: list[tuple[float, float, str]] = []
    for a, b, k in ranges:  # merge neighbours of the same kinematics
        if out and out[-1][2].upper() == k.upper():
            out[-1] = (out[-1][0], b, out[-1][2])
        else:
            out.append((a, b, k))
    return out


def _beams_of(part: BeamPart, zones: Sequence[PDPart]) -> tuple[list[Beam], list[BeamJoint]]:
    """The beam(s) of a part and their joints: holed over the zones it holds, split where a zone
    takes the whole section, and cut where the kinematics changes (joined there).
    """
    ends = np.asarray(part.ends)
    y0, y1 = ends[0], ends[-1]
    here = [z for z in zones if min(z.hi[1], y1) - max(z.lo[1], y0) > 0]
    tol = 1e-9 * (y1 - y0)
    for z in here:
        if z.name not in part.section.footprints:
            raise InputError(
                f"beam {part.name!r}: PD zone {z.name!r} sits in it but its section has no footprint named "
                f"{z.name!r} (it has {list(part.section.footprints)}); build the section with "
                f"footprints={{{z.name!r}: Rect({z.lo[0]}, {z.hi[0]}, {z.lo[2]}, {z.hi[2]})}} so that the mesh "
                "conforms to the zone and the beam can leave it out.")
        sec = part.section
        shapes = sec.footprint_shapes.get(z.name, [])
        want = (z.lo[0], z.hi[0], z.lo[2], z.hi[2])
        box_area = (z.hi[0] - z.lo[0]) * (z.hi[2] - z.lo[2])
        material = sec.area(_footprint_cells(sec, z.name))
        if material < (1.0 - 1e-6) * box_area:
            raise InputError(
                f"beam {part.name!r}: PD zone {z.name!r} spans Rect{want} in (x, z), area {box_area:g}, but only "
                f"{material:g} of it is section material: the box reaches beyond the section's material (into the "
                "void), where PD particles would add material that does not exist. Shrink the box to the material "
                "(e.g. to the web or flange it sits in), or split it into zones that each lie in material.")
        if len(shapes) == 1 and hasattr(shapes[0], "x0"):
            got = (shapes[0].x0, shapes[0].x1, shapes[0].z0, shapes[0].z1)
            if not np.allclose(got, want, rtol=0, atol=1e-9 * part.section.size):
                raise InputError(
                    f"beam {part.name!r}: footprint {z.name!r} is Rect{got} but the PD zone's (x, z) extent is "
                    f"Rect{want}; they must coincide, or FE and PD would overlap or leave a gap.")
        for v in (z.lo[1], z.hi[1]):
            if y0 < v < y1 and np.min(np.abs(ends - v)) > tol:
                raise InputError(
                    f"beam {part.name!r}: PD zone {z.name!r} starts or ends at y = {v:g}, which is not an element "
                    f"end of the beam ({list(part.ends)}); add it to the beam's element ends.")
    cuts = np.unique(np.concatenate([[y0, y1], [v for z in here for v in (z.lo[1], z.hi[1]) if y0 < v < y1]]))
    pieces: list[list[tuple[float, float, tuple[str, ...]]]] = [[]]
    for a, b in zip(cuts[:-1], cuts[1:]):
        mid = 0.5 * (a + b)
        excl = tuple(z.name for z in here if z.lo[1] < mid < z.hi[1])
        if part.section.cells(exclude_footprints=excl).size == 0:
            if pieces[-1]:
                pieces.append([])
            continue
        pieces[-1].append((float(a), float(b), excl))
    pieces = [p for p in pieces if p]
    kin_ranges = _kinematic_ranges(part, zones)
    expansions: dict[str, Expansion] = {}
    beams: list[Beam] = []
    joints: list[BeamJoint] = []
    for k, segs in enumerate(pieces):
        a, b = segs[0][0], segs[-1][1]
        base = part.name if len(pieces) == 1 else f"{part.name}[{k}]"
        here_k = [(max(a, k0), min(b, k1), kin) for k0, k1, kin in kin_ranges if min(b, k1) - max(a, k0) > tol]
        for j, (ka, kb, kin) in enumerate(here_k):
            e = ends[(ends >= ka - tol) & (ends <= kb + tol)]
            sub = [(max(s0, ka), min(s1, kb), ex) for s0, s1, ex in segs if min(s1, kb) - max(s0, ka) > tol]
            name = base if len(here_k) == 1 else f"{base}.{j}"
            if kin.upper() not in expansions:  # one expansion (and its section integrals) per kinematics
                expansions[kin.upper()] = make_expansion(part.section, kin)
            ex_ = expansions[kin.upper()]
            pc_ = part.poisson_correction and (len(kin_ranges) == 1 or ex_.admits_poisson_correction)
            beams.append(Beam(part.section, ex_, AxialMesh(tuple(e), part.element, part.mitc),
                              segments=[BeamSegment(s0, s1, exclude_footprints=ex) for s0, s1, ex in sub],
                              poisson_correction=pc_, name=name))
            if j:
                joints.append(BeamJoint(beams[-2].name, name, ka))
    return beams, joints


def _pd_zone(z: PDPart, beams: Sequence[Beam]) -> PDZone:
    """PD zone of a part: the core plus the tied overlap that lies in beam material."""
    t = z.tie_depth
    lo = np.asarray(z.lo) - t
    hi = np.asarray(z.hi) + t
    clo, chi = np.asarray(z.lo), np.asarray(z.hi)
    tol = 1e-6 * z.dx

    def inside(points: npt.NDArray[np.float64]) -> npt.NDArray[np.bool_]:
        keep = np.all((points >= clo - tol) & (points <= chi + tol), axis=1)
        if t > 0:
            rest = np.flatnonzero(~keep)
            for b in beams:
                if rest.size == 0:
                    break
                hit = b.contains(points[rest])
                keep[rest[hit]] = True
                rest = rest[~hit]
        return keep

    region = PredicateRegion(inside, tuple(lo), tuple(hi))
    return replace(z.zone, region=region, origin=tuple(lo))
