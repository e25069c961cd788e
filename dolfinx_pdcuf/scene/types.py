"""What a scene is made of: beams (:class:`BeamPart`), PD zones (:class:`PDPart`), the :class:`Scene`.

Frozen descriptions with their own input checks; :mod:`dolfinx_pdcuf.scene.builder` turns
them into models.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from dolfinx_pdcuf.cuf.section import CrossSection
from dolfinx_pdcuf.errors import InputError

InterfaceVariant = Literal["face", "layer", "overlap"]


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
    tie_element_ends: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "ends", tuple(float(v) for v in self.ends))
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


@dataclass(frozen=True)
class PDPart:
    """A PD zone of the scene: the core box modelled by peridynamics and how it is tied.

    Args:
        name: label; also the name of the section footprint it occupies.
        lo, hi: corners of the core box (x, y, z); whole multiples of dx from each other.
        dx: grid spacing.
        E: Young's modulus of the PD material (bond-based: nu = 1/4).
        m: horizon delta = m dx.
        layout: "cell" (default: particles at cell centres, volumes summing exactly to the
            zone) or "node" (on grid nodes, faces included: the paper's layout, needed by the
            face interface; each particle carries dx^3, so a zone n cells thick weighs
            (n + 1)/n too much: 10 % in a 10 mm wall at dx = 1, 50 % in a 4 mm skin at dx = 2).
        partial_volume, surface_correction, bulk_correction, isotropic_calibration: see
            :class:`~dolfinx_pdcuf.peridynamics.PDZone`.
        interface: "face" (a), "layer" (b, default) or "overlap" (c); see the module notes.
        overlap: overlap length for "overlap" (default 2 horizons).
    """

    name: str
    lo: tuple[float, float, float]
    hi: tuple[float, float, float]
    dx: float
    E: float
    m: float = 3.0
    layout: str = "cell"
    partial_volume: str = "none"
    surface_correction: str = "none"
    bulk_correction: bool | str = "none"
    isotropic_calibration: bool = False
    interface: InterfaceVariant = "layer"
    overlap: float | None = None

    def __post_init__(self) -> None:
        lo, hi = np.asarray(self.lo, dtype=float), np.asarray(self.hi, dtype=float)
        if lo.shape != (3,) or hi.shape != (3,) or not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise InputError(f"PDPart {self.name!r}: lo and hi must be finite (x, y, z) corners.")
        if np.any(hi <= lo):
            raise InputError(f"PDPart {self.name!r}: need hi > lo in every coordinate, got lo={tuple(lo)}, hi={tuple(hi)}.")
        if isinstance(self.dx, bool) or not (isinstance(self.dx, (int, float, np.floating, np.integer))
                                             and np.isfinite(self.dx) and self.dx > 0):
            raise InputError(f"PDPart {self.name!r}: dx={self.dx!r} must be a finite positive grid spacing.")
        cells = (hi - lo) / self.dx
        if np.any(np.abs(cells - np.round(cells)) > 1e-6 * np.maximum(1.0, cells)):
            fmt = lambda v: "(" + ", ".join(f"{float(c):g}" for c in v) + ")"  # noqa: E731
            raise InputError(
                f"PDPart {self.name!r}: the core box {fmt(lo)} - {fmt(hi)} has sides {fmt(hi - lo)}, not whole "
                f"multiples of dx={float(self.dx):g} ({fmt(np.round(cells, 3))} cells); choose a dx that divides "
                "every side, or move the box onto the grid.")
        if self.interface not in ("face", "layer", "overlap"):
            raise InputError(f"PDPart {self.name!r}: interface={self.interface!r}; expected 'face', 'layer' or 'overlap'.")
        if self.interface == "face" and self.layout != "node":
            raise InputError(
                f"PDPart {self.name!r}: the face interface ties the particles on the core's faces, which exist "
                "only in the grid-node layout; use layout='node' or interface='layer'.")
        if self.overlap is not None and (not np.isfinite(self.overlap) or self.overlap <= 0):
            raise InputError(f"PDPart {self.name!r}: overlap={self.overlap!r} must be a positive length.")
        object.__setattr__(self, "lo", tuple(float(v) for v in lo))
        object.__setattr__(self, "hi", tuple(float(v) for v in hi))

    @property
    def delta(self) -> float:
        return self.m * self.dx

    @property
    def tie_depth(self) -> float:
        """Depth of the tied layer outside the core, in whole grid spacings (0 for "face")."""
        if self.interface == "face":
            return 0.0
        t = self.delta if self.interface == "layer" else (self.overlap or 2 * self.delta)
        return float(np.ceil(t / self.dx - 1e-9) * self.dx)


@dataclass(frozen=True)
class Scene:
    """Beams, PD zones, supports and loads (loads act on the beams)."""

    beams: tuple[BeamPart, ...]
    zones: tuple[PDPart, ...] = ()
    supports: tuple = ()
    loads: tuple = ()
    name: str = "scene"

    def __post_init__(self) -> None:
        for k in ("beams", "zones", "supports", "loads"):
            object.__setattr__(self, k, tuple(getattr(self, k)))
        if not self.beams:
            raise InputError(f"Scene {self.name!r}: no beams.")
