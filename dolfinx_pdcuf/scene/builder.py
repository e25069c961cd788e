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
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import numpy.typing as npt
from mpi4py import MPI

from dolfinx_pdcuf.coupling import routes
from dolfinx_pdcuf.coupling.hybrid import HybridModel, HybridSolution
from dolfinx_pdcuf.coupling.routes import DIRECT_MAX_PD_DOFS  # noqa: F401  (re-exported: the 'auto' threshold)
from dolfinx_pdcuf.coupling.ties import Tie, material_particles
from dolfinx_pdcuf.cuf.axial import AxialMesh
from dolfinx_pdcuf.cuf.beam import Beam, BeamSegment
from dolfinx_pdcuf.cuf.beam_model import BeamModel, BeamSolution
from dolfinx_pdcuf.cuf.expansions import Expansion, make_expansion
from dolfinx_pdcuf.cuf.joints import BeamJoint
from dolfinx_pdcuf.errors import InputError, SingularSystemError
from dolfinx_pdcuf.peridynamics import PDBlock, PDZone, PredicateRegion
from dolfinx_pdcuf.scene.types import BeamPart, PDPart, Scene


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
        """Dof counts, the coupled solve's method and residuals (with zones) and the phase times."""
        out: dict[str, Any] = {"fe_dofs": self.model.fe_dofs, "pd_dofs": self.model.pd_dofs}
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
        self.scene = scene
        self.comm = comm
        _check_zones(scene)
        self.beams: list[Beam] = []
        self.joints: list[BeamJoint] = []
        for part in scene.beams:
            beams, joints = _beams_of(_with_tie_ends(part, scene.zones), scene.zones)
            self.beams += beams
            self.joints += joints
        self.beam_model = BeamModel(self.beams, scene.supports, scene.loads, comm=comm, joints=self.joints)
        t1 = time.perf_counter()
        self.blocks: list[PDBlock] = []
        self.ties: list[Tie] = []
        for zi, z in enumerate(scene.zones):
            block = PDBlock(_pd_zone(z, self.beams))
            for b in self.beams:
                p = material_particles(block, b, z.lo, z.hi)
                if p.size:
                    self.ties.append(Tie(block=zi, beam=b.name, thickness=z.tie_depth, particles=p))
            self.blocks.append(block)
        t2 = time.perf_counter()
        self.hybrid = (HybridModel(self.beam_model, self.blocks, self.ties, comm=comm)
                       if self.blocks else None)
        self.times = {"build_fe": t1 - t0, "build_pd": t2 - t1, "coupling": time.perf_counter() - t2}

    @property
    def fe_dofs(self) -> int:
        """Number of FE (beam) dofs of the model."""
        return self.beam_model.num_dofs

    @property
    def pd_dofs(self) -> int:
        """Number of PD dofs of the model (3 per particle, all zones)."""
        return int(sum(b.n_dofs for b in self.blocks))

    def zone_index(self, zone: int | str) -> int:
        """Index of a PD zone given by its index or its name (InputError for an unknown name)."""
        if isinstance(zone, str):
            names = [z.name for z in self.scene.zones]
            if zone not in names:
                raise InputError(f"no PD zone {zone!r}; the scene has {names}.")
            return names.index(zone)
        return int(zone)

    def solve(self, route: str = "auto", petsc_options: Mapping[str, Any] | None = None) -> SceneSolution:
        """Solve the scene.

        Args:
            route: "auto" (pure FE: direct; coupled: the rule of
                :func:`~dolfinx_pdcuf.coupling.routes.choose_route`) or a route registered in
                :mod:`dolfinx_pdcuf.coupling.routes` ("kkt", "condensed", "condensed-gamg",
                "condensed-gmg", or one of your own).
            petsc_options: PETSc options overriding the route's defaults.
        """
        try:
            return self._solve(route, petsc_options)
        except SingularSystemError as exc:
            hint = "" if "out of memory" in str(exc) else dependent_terms_hint(self.beams)
            if hint:
                raise SingularSystemError(f"{exc} {hint}") from exc
            raise

    def _solve(self, route: str, petsc_options: Mapping[str, Any] | None) -> SceneSolution:
        t0 = time.perf_counter()
        if self.hybrid is None:
            sol = self.beam_model.solve(petsc_options=petsc_options)
            return SceneSolution(self, sol, None, dict(self.times, solve=time.perf_counter() - t0))
        hs = routes.solve(self.hybrid, route, petsc_options)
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
        centre = 0.5 * (np.asarray(a.lo) + np.asarray(a.hi))
        inside = False
        for part in scene.beams:
            if part.ends[0] <= centre[1] <= part.ends[-1]:
                lo, hi = part.section.bounding_box()
                if np.all(np.asarray(a.lo)[[0, 2]] >= lo - 1e-9) and np.all(np.asarray(a.hi)[[0, 2]] <= hi + 1e-9):
                    inside = True
        if not inside:
            raise InputError(
                f"Scene {scene.name!r}: PD zone {a.name!r} (lo={a.lo}, hi={a.hi}) lies in no beam: its y-range "
                "must fall in a beam's range and its (x, z) extent within that beam's section.")


def _with_tie_ends(part: BeamPart, zones: Sequence[PDPart]) -> BeamPart:
    """The part with element ends added at the depth of the zones' tied layers (if it asks for them)."""
    if not part.tie_element_ends:
        return part
    ends = np.asarray(part.ends)
    y0, y1 = ends[0], ends[-1]
    tol = 1e-9 * (y1 - y0)
    new = [v for z in zones for v in (z.lo[1] - z.tie_depth, z.hi[1] + z.tie_depth)
           if y0 + tol < v < y1 - tol and np.min(np.abs(ends - v)) > tol]
    if not new:
        return part
    return replace(part, ends=tuple(np.unique(np.concatenate([ends, new]))))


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
        shapes = part.section.footprint_shapes.get(z.name, [])
        want = (z.lo[0], z.hi[0], z.lo[2], z.hi[2])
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
            beams.append(Beam(part.section, ex_, AxialMesh(tuple(e), part.element),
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
