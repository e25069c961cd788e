"""What a scene is made of: beams (:class:`BeamPart`), PD zones (:class:`PDPart`), the :class:`Scene`.

Frozen descriptions with their own input checks; :mod:`dolfinx_pdcuf.scene.builder` turns
them into models.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, fields, is_dataclass
from functools import partial
from typing import Any, Literal, get_args

import numpy as np

from dolfinx_pdcuf.cuf.beam_model import Load, Support
from dolfinx_pdcuf.cuf.section import CrossSection
from dolfinx_pdcuf.errors import InputError
from dolfinx_pdcuf.peridynamics.zone import Box, PDZone

InterfaceVariant = Literal["face", "layer", "overlap"]
PoissonMismatch = Literal["error", "allow"]

#: What ``PDPart(poisson_mismatch=...)`` takes: "error" (default: the build refuses a PD material
#: whose Poisson ratio is not that of the beam material it replaces) or "allow" (build anyway and
#: record the mismatch in the results: ``SceneSolution.summary()["poisson_mismatch"]``, the
#: ``poisson_mismatch`` of a study's row).
POISSON_MISMATCH_CHOICES: tuple[str, ...] = ("error", "allow")

#: Placeholder modulus of a zone whose E the builder takes from the beam (``PDPart(E=None)``);
#: never used for a stiffness: :func:`~dolfinx_pdcuf.scene.builder.build` replaces it first.
_E_FROM_BEAM: float = 1.0

#: PD/beam modulus ratio from which ``BeamPart(tie_element_ends=None)`` adds the tied layers'
#: element ends (S1, one B2 per beam: ratio 10 moves the tip by -11 % without them).
STIFF_ZONE_RATIO: float = 2.0


@dataclass(frozen=True)
class BeamPart:
    """A CUF beam of the scene, with one kinematics or several along its axis.

    Args:
        name: label (beams split by a full-section PD zone get ``name[0]``, ``name[1]``;
            pieces of different kinematics get ``name.0``, ``name.1``, ... in y order).
        section: the cross-section; it must carry a footprint named like every PD zone that
            sits in the beam (``CrossSection.*(..., footprints={zone: Rect(...)})``). With
            Lagrange kinematics anywhere, mesh it with that element: the Taylor pieces
            integrate on the same mesh (exact on straight-sided cells).
        kinematics: "TE<N>" or the section's Lagrange element ("L4", "L9", ...) for the whole
            beam; or ``((y0, y1, kin), ...)`` ranges covering the beam, bounds on element ends.
        ends: element ends along y (the PD zones' y-bounds must be among them).
        element: axial element B2, B3 or B4.
        poisson_correction: the TE1/TE2 Poisson-locking correction (applied to pieces of
            order <= 2 only).
        near_zones: variable kinematics by rule: this kinematics (e.g. "L9") over every PD
            zone's y-range widened by ``near_margin`` on both sides and extended outwards to the
            next element ends (at least one element beyond each zone face, so that no joint
            sits on a face); ``kinematics`` (a single name) elsewhere.
        near_margin: the widening (length, >= 0).
        tie_element_ends: add element ends at the depth of every zone's tied layer (its y-faces
            +- ``PDPart.tie_depth``), so the tied layer has elements of its own. Needed when the
            PD zone is much stiffer than the beam and the beam elements are long: a stiff tied
            layer inside a long element holds that element's strain (tests/test_extremes.py:
            S1 at modulus ratio 1e3, tip 6.7e-4 with one B2 per beam, 6.3e-3 with these ends).
            None (default): on for the zones at least :data:`STIFF_ZONE_RATIO` times stiffer
            than the section material they replace, off otherwise. Measured on S1 (dx = 2,
            one B2 per 40 mm beam), tip against 2 mm elements: ratio 10 -11 % without these
            ends, -4.8 % with them; 100: -51 % / -8.4 %; 1e8: -1 + 1e-6 / -15 %
            (tests/test_bad_input_scenes.py). The rest is the tied layer's own element: the
            builder warns while an element in the tied layer of such a zone is longer than dx.
        mitc: tie the transverse shear strains of the axial elements
            (:class:`~dolfinx_pdcuf.cuf.axial.AxialMesh`); None (default): B2 and B3 tied, B4
            not (:data:`~dolfinx_pdcuf.cuf.axial.MITC_DEFAULT`).

    The pieces are joined by :class:`~dolfinx_pdcuf.cuf.joints.BeamJoint` (mortar projection of
    the finer section field onto the coarser one; :mod:`dolfinx_pdcuf.cuf.joints`).
    """

    name: str
    section: CrossSection
    kinematics: str | tuple[tuple[float, float, str], ...]
    ends: tuple[float, ...]
    element: str = "B4"
    poisson_correction: bool = False
    near_zones: str | None = None
    near_margin: float = 0.0
    tie_element_ends: bool | None = None
    mitc: bool | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "ends", tuple(float(v) for v in self.ends))
        if self.mitc is not None and not isinstance(self.mitc, (bool, np.bool_)):
            raise InputError(f"BeamPart {self.name!r}: mitc={self.mitc!r}; expected True, False or None (the "
                             "axial element's default: B2 and B3 tied, B4 untied).")
        if self.tie_element_ends is not None and not isinstance(self.tie_element_ends, (bool, np.bool_)):
            raise InputError(f"BeamPart {self.name!r}: tie_element_ends={self.tie_element_ends!r}; expected True, "
                             "False or None (automatic: on for PD zones much stiffer than the beam).")
        if isinstance(self.kinematics, str):
            pass
        else:
            try:
                ranges = tuple((float(a), float(b), str(k)) for a, b, k in self.kinematics)
            except (TypeError, ValueError):
                raise InputError(
                    f"BeamPart {self.name!r}: kinematics={self.kinematics!r}; expected a name such as 'TE2' or "
                    "'L9', or ((y0, y1, name), ...) ranges.") from None
            if not ranges:
                raise InputError(f"BeamPart {self.name!r}: empty kinematics ranges.")
            object.__setattr__(self, "kinematics", ranges)
            if self.near_zones is not None:
                raise InputError(f"BeamPart {self.name!r}: give either kinematics ranges or near_zones, not both.")
        if not np.isfinite(self.near_margin) or self.near_margin < 0:
            raise InputError(f"BeamPart {self.name!r}: near_margin={self.near_margin!r} must be a length >= 0.")


#: Fields of :class:`PDZone` that a :class:`PDPart` takes as keyword arguments: everything but
#: the region and its placement, which the scene builder derives from the core box and the ties.
ZONE_OPTIONS: tuple[str, ...] = tuple(f.name for f in fields(PDZone) if f.name not in ("region", "origin", "name"))


@dataclass(frozen=True, init=False)
class PDPart:
    """A PD zone of the scene: the core box modelled by peridynamics and how it is tied.

    The zone's own parameters (grid, horizon, material, corrections) are those of a
    :class:`~dolfinx_pdcuf.peridynamics.PDZone`, held in :attr:`zone` (on the core box) and
    checked by it; they read as attributes of the part (``part.dx``, ``part.m``, ...). The
    builder places that zone on the core plus the tied layer.

    Args:
        name: label; also the name of the section footprint it occupies.
        lo, hi: corners of the core box (x, y, z); whole multiples of dx from each other.
        dx: grid spacing.
        E: Young's modulus of the PD material; None (default): that of the beam material the
            zone replaces (the build refuses a zone over section materials of different E:
            name E then).
        m: horizon delta = m dx.
        interface: "face" (a), "layer" (b, default) or "overlap" (c); see
            :mod:`dolfinx_pdcuf.scene.builder`.
        overlap: overlap length for "overlap" (default 2 horizons).
        poisson_mismatch: "error" (default) or "allow". The PD material's Poisson ratio
            (``material.poisson_ratio``: 1/4 for the bond-based default) must be that of the
            beam material it replaces, or the zone is a different material from its
            surroundings; the build raises an InputError otherwise. The cures: a state-based
            material of any nu, ``material="lps"`` (it takes the beam's nu when given none),
            or "allow", which builds anyway and records the mismatch in the results
            (``SceneSolution.summary()["poisson_mismatch"]``, a study row's
            ``poisson_mismatch``).
        from_beam: the zone parameters the builder takes from the beam material ("E", "nu");
            set by the constructor (E=None; a PD material of adjustable ``nu`` named without
            it), passed back by ``dataclasses.replace``.
        **zone_options: any other :class:`~dolfinx_pdcuf.peridynamics.PDZone` parameter
            (:data:`ZONE_OPTIONS`: ``layout`` "cell" (default: particles at cell centres,
            volumes summing exactly to the zone) or "node" (on grid nodes, faces included: the
            paper's layout, needed by the face interface; each particle carries dx^3, so a zone
            n cells thick weighs (n + 1)/n too much), ``partial_volume``,
            ``surface_correction``, ``bulk_correction``, ``isotropic_calibration``, ``cracks`` (pre-existing
            cracks, :mod:`dolfinx_pdcuf.peridynamics.cracks`; they must stay inside the core box where
            beam material surrounds it), ...).
    """

    name: str
    lo: tuple[float, float, float]
    hi: tuple[float, float, float]
    zone: PDZone
    interface: InterfaceVariant = "layer"
    overlap: float | None = None
    poisson_mismatch: PoissonMismatch = "error"
    from_beam: tuple[str, ...] = ()

    def __init__(self, name: str, lo: Sequence[float], hi: Sequence[float], dx: float | None = None,
                 E: float | None = None, m: float | None = None, *, interface: InterfaceVariant = "layer",
                 overlap: float | None = None, zone: PDZone | None = None,
                 poisson_mismatch: PoissonMismatch = "error", from_beam: Sequence[str] | None = None,
                 **zone_options: Any) -> None:
        set_ = partial(object.__setattr__, self)
        if not isinstance(name, str) or not name:
            raise InputError(f"PDPart: name={name!r} must be a non-empty string (it also names the section "
                             "footprint the zone occupies).")
        set_("name", name)
        try:
            lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
        except (TypeError, ValueError):
            raise InputError(f"PDPart {name!r}: lo={lo!r}, hi={hi!r}; lo and hi must be finite (x, y, z) corners "
                             "(three numbers each).") from None
        if lo.shape != (3,) or hi.shape != (3,) or not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise InputError(f"PDPart {name!r}: lo and hi must be finite (x, y, z) corners.")
        if np.any(hi <= lo):
            raise InputError(f"PDPart {name!r}: need hi > lo in every coordinate, got lo={tuple(lo)}, hi={tuple(hi)}.")
        unknown = sorted(set(zone_options) - set(ZONE_OPTIONS))
        if unknown:
            raise InputError(f"PDPart {name!r}: unknown option(s) {unknown}; a PD part takes interface, overlap "
                             f"and the PDZone parameters {list(ZONE_OPTIONS)}.")
        if zone is not None:  # dataclasses.replace(part, ...) passes the zone back in
            if dx is not None or E is not None or m is not None or zone_options:
                raise InputError(f"PDPart {name!r}: give either zone= or the zone's parameters, not both.")
            dx = zone.dx
        if isinstance(dx, bool) or not (isinstance(dx, (int, float, np.floating, np.integer))
                                        and np.isfinite(dx) and dx > 0):
            raise InputError(f"PDPart {name!r}: dx={dx!r} must be a finite positive grid spacing.")
        cells = (hi - lo) / dx
        if np.any(np.abs(cells - np.round(cells)) > 1e-6 * np.maximum(1.0, cells)):
            fmt = lambda v: "(" + ", ".join(f"{float(c):g}" for c in v) + ")"  # noqa: E731
            raise InputError(
                f"PDPart {name!r}: the core box {fmt(lo)} - {fmt(hi)} has sides {fmt(hi - lo)}, not whole "
                f"multiples of dx={float(dx):g} ({fmt(np.round(cells, 3))} cells); choose a dx that divides "
                "every side, or move the box onto the grid.")
        if poisson_mismatch not in POISSON_MISMATCH_CHOICES:
            raise InputError(f"PDPart {name!r}: poisson_mismatch={poisson_mismatch!r}; expected 'error' (refuse a PD "
                             "material of another Poisson ratio than the beam's) or 'allow' (build anyway, the "
                             "mismatch recorded in the results).")
        inherit: list[str] = []
        if zone is None:
            kw = dict(zone_options)
            if m is not None:
                kw["m"] = m
            if E is None:
                inherit.append("E")
            zone, nu_from_beam = _zone_of(name, Box(tuple(lo), tuple(hi)), float(dx),
                                          _E_FROM_BEAM if E is None else E, kw)
            if nu_from_beam:
                inherit.append("nu")
        if from_beam is not None:
            inherit = [str(k) for k in from_beam]
        if not set(inherit) <= {"E", "nu"}:
            raise InputError(f"PDPart {name!r}: from_beam={tuple(inherit)!r}; expected names among ('E', 'nu').")
        if interface not in ("face", "layer", "overlap"):
            raise InputError(f"PDPart {name!r}: interface={interface!r}; expected 'face', 'layer' or 'overlap'.")
        if interface == "face" and zone.layout != "node":
            raise InputError(
                f"PDPart {name!r}: the face interface ties the particles on the core's faces, which exist "
                "only in the grid-node layout; use layout='node' or interface='layer'.")
        if overlap is not None and (isinstance(overlap, bool) or not isinstance(overlap, (int, float, np.number))
                                    or not np.isfinite(overlap) or overlap <= 0):
            raise InputError(f"PDPart {name!r}: overlap={overlap!r} must be a positive length.")
        if overlap is not None and interface != "overlap":
            raise InputError(f"PDPart {name!r}: overlap={overlap!r} is used by interface='overlap' only, but "
                             f"interface={interface!r}; give interface='overlap' or drop overlap.")
        set_("lo", tuple(float(v) for v in lo))
        set_("hi", tuple(float(v) for v in hi))
        set_("zone", zone)
        set_("interface", interface)
        set_("overlap", overlap)
        set_("poisson_mismatch", poisson_mismatch)
        set_("from_beam", tuple(inherit))

    def __getattr__(self, key: str) -> Any:
        # Only called when normal lookup fails: the zone's parameters read as the part's own
        # (E is None while the builder is to take it from the beam).
        if key == "E" and "E" in self.__dict__.get("from_beam", ()):
            return None
        if key in ZONE_OPTIONS and "zone" in self.__dict__:
            return getattr(self.__dict__["zone"], key)
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {key!r}")

    @property
    def delta(self) -> float:
        """PD horizon delta = m dx."""
        return self.m * self.dx

    @property
    def tie_depth(self) -> float:
        """Depth of the tied layer outside the core, in whole grid spacings (0 for "face")."""
        if self.interface == "face":
            return 0.0
        t = self.delta if self.interface == "layer" else (self.overlap or 2 * self.delta)
        return float(np.ceil(t / self.dx - 1e-9) * self.dx)


def _has_nu_field(material: Any) -> bool:
    """Whether a PD material's Poisson ratio is a parameter ``nu`` (a dataclass field) the builder can set."""
    return is_dataclass(material) and any(f.name == "nu" for f in fields(material))


def _zone_of(name: str, box: Box, dx: float, E: float, kw: dict[str, Any]) -> tuple[PDZone, bool]:
    """The part's zone on its core box, and whether its material's nu is to come from the beam.

    A PD material named without ``nu`` (``"lps"``, ``{"model": "lps"}``) whose Poisson ratio is
    a parameter ``nu`` takes the beam's: the zone gets the factory's default (or 1/4 where the
    factory has none) until :func:`~dolfinx_pdcuf.scene.builder.build` sets it.
    """
    spec = kw.get("material")
    named = isinstance(spec, str) or (isinstance(spec, Mapping) and "nu" not in spec)
    try:
        zone = PDZone(box, dx, E, name=name, **kw)
    except InputError as first:
        if not named:
            raise
        spec_nu = {"model": spec, "nu": 0.25} if isinstance(spec, str) else {**spec, "nu": 0.25}
        try:  # a factory that needs nu: the placeholder, replaced by the beam's
            zone = PDZone(box, dx, E, name=name, **{**kw, "material": spec_nu})
        except InputError:
            raise first from None
    return zone, named and _has_nu_field(zone.material)


@dataclass(frozen=True)
class Scene:
    """Beams, PD zones, supports and loads (loads act on the beams)."""

    beams: tuple[BeamPart, ...]
    zones: tuple[PDPart, ...] = ()
    supports: tuple = ()
    loads: tuple = ()
    name: str = "scene"

    def __post_init__(self) -> None:
        if not isinstance(self.name, str):
            raise InputError(f"Scene: name={self.name!r} must be a string.")
        kinds = {"beams": (BeamPart,), "zones": (PDPart,), "supports": get_args(Support), "loads": get_args(Load)}
        for k, types in kinds.items():
            items = getattr(self, k)
            if isinstance(items, types):  # one item given bare
                items = (items,)
            if isinstance(items, str) or not isinstance(items, Iterable):
                raise InputError(f"Scene {self.name!r}: {k}={items!r}; expected a sequence of "
                                 f"{' or '.join(t.__name__ for t in types)}.")
            object.__setattr__(self, k, tuple(items))
            for item in getattr(self, k):
                if not isinstance(item, types):
                    raise InputError(
                        f"Scene {self.name!r}: {k} holds a {type(item).__name__}, expected "
                        f"{' or '.join(t.__name__ for t in types)} ({item!r}); put supports in supports=, loads "
                        "in loads=.")
        if not self.beams:
            raise InputError(f"Scene {self.name!r}: no beams.")
