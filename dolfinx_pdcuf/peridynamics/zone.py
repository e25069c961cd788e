"""Peridynamic zones: the region, the grid and the particles on it.

A zone is a region of space (a box, a union of boxes, a predicate, a gmsh volume, or any
class implementing :class:`Region`, registered by name with :func:`register_region`) filled
with particles on a uniform cubic grid of spacing ``dx`` (docs/method/peridynamics.md). Particles are
stored with their integer grid indices ``ijk`` so that neighbour search and assembly can work
on the regular-grid stencil (every particle of the grid sees the same neighbour offsets;
missing particles are masked) instead of a geometric search.

Two layouts:

- ``"cell"`` (default): particles at the centres of the grid cells inside the region; for a
  box or a union of boxes commensurate with ``dx`` the particle volumes ``dx**3`` sum exactly
  to the zone volume.
- ``"node"``: particles on the grid nodes, faces included (the layout of Pagani & Carrera
  2020, section 5.1: their 10 x 10 x 20 mm zone with dx = 1 mm has 11 x 11 x 21 particles).
  Every particle gets the volume ``dx**3`` as in the paper, so the volumes sum to slightly
  more than the zone volume.

Serial: particles are generated on one process.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt

from dolfinx_pdcuf.errors import InputError
from dolfinx_pdcuf.peridynamics.cracks import Crack, as_cracks
from dolfinx_pdcuf.peridynamics.material import DEFAULT_PD_MATERIAL, PDMaterial, make_pd_material
from dolfinx_pdcuf.registry import Registry

Layout = Literal["cell", "node"]
PartialVolumeRule = Literal["none", "linear"]
SurfaceCorrection = Literal["none", "volume", "energy"]

LAYOUTS: tuple[str, ...] = ("cell", "node")
PARTIAL_VOLUME_RULES: tuple[str, ...] = ("none", "linear")
SURFACE_CORRECTIONS: tuple[str, ...] = ("none", "volume", "energy")

#: Relative tolerance (in units of dx) used for geometric tests on the grid: whether a grid
#: point lies on a box face and whether a box is commensurate with the grid.
GRID_RTOL: float = 1e-9


def _as_point(value: Sequence[float], what: str) -> tuple[float, float, float]:
    arr = np.asarray(value, dtype=np.float64).reshape(-1)
    if arr.shape != (3,):
        raise InputError(f"{what} = {value!r} must have 3 coordinates (x, y, z).")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{what} = {tuple(arr.tolist())} contains NaN or infinite coordinates; give finite numbers.")
    return (float(arr[0]), float(arr[1]), float(arr[2]))


@runtime_checkable
class Region(Protocol):
    """What a PD zone (particle generation, loads) needs to know about its region of space.

    Any class with these three methods is a region; :meth:`as_boxes` has a default here
    (None: not a union of boxes), which a class subclassing ``Region`` explicitly inherits.
    Register a region class by name with :func:`register_region` to build it from a
    description (``PDZone(region={"shape": "sphere", ...})``, :func:`make_region`).
    """

    def bounds(self) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """Lower and upper corner of an axis-aligned bounding box, each shape (3,)."""
        ...

    def contains(self, points: npt.NDArray[np.float64], tol: float) -> npt.NDArray[np.bool_]:
        """Boolean mask of the points (n, 3) inside the region (faces within ``tol`` count)."""
        ...

    def as_boxes(self) -> tuple[Box, ...] | None:
        """The region as axis-aligned boxes when it is exactly their union, else None.

        With boxes, the grid is checked to be commensurate with every box corner, so that the
        cell-layout volumes tile the region exactly, and a region that is one box gives its
        exact face areas to tractions. Default None (a general shape).
        """
        return None


def region_missing_members(obj: object) -> list[str]:
    """The :class:`Region` methods that ``obj`` lacks (empty for a region)."""
    return [n for n in ("bounds", "contains", "as_boxes") if not callable(getattr(obj, n, None))]


@dataclass(frozen=True)
class Box:
    """Axis-aligned box ``lo <= x <= hi``.

    Args:
        lo: Lower corner (x, y, z).
        hi: Upper corner (x, y, z), strictly greater than ``lo`` in every coordinate.
    """

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]

    def __post_init__(self) -> None:
        lo = _as_point(self.lo, "Box: lo")
        hi = _as_point(self.hi, "Box: hi")
        if not all(h > low for low, h in zip(lo, hi)):
            raise InputError(
                f"Box: hi = {hi} must exceed lo = {lo} in every coordinate; swap or fix the corners."
            )
        object.__setattr__(self, "lo", lo)
        object.__setattr__(self, "hi", hi)

    def bounds(self) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """Lower and upper corner of the box, each shape (3,)."""
        return np.array(self.lo), np.array(self.hi)

    def contains(self, points: npt.NDArray[np.float64], tol: float) -> npt.NDArray[np.bool_]:
        """Boolean mask of the points (n, 3) in the closed box grown by ``tol``."""
        lo, hi = self.bounds()
        return np.all((points >= lo - tol) & (points <= hi + tol), axis=1)

    def as_boxes(self) -> tuple[Box, ...]:
        """The box itself."""
        return (self,)

    @property
    def volume(self) -> float:
        """Volume of the box."""
        return float(np.prod(np.subtract(self.hi, self.lo)))


@dataclass(frozen=True)
class BoxUnion:
    """Union of axis-aligned boxes (they may touch or overlap).

    Args:
        boxes: The boxes, at least one.
    """

    boxes: tuple[Box, ...]

    def __post_init__(self) -> None:
        boxes = tuple(self.boxes)
        if len(boxes) == 0:
            raise InputError("BoxUnion: no boxes given; pass at least one Box.")
        for b in boxes:
            if not isinstance(b, Box):
                raise InputError(f"BoxUnion: got {type(b).__name__}, expected Box instances.")
        object.__setattr__(self, "boxes", boxes)

    def bounds(self) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """Lower and upper corner of the boxes' common bounding box, each shape (3,)."""
        lo = np.min([b.lo for b in self.boxes], axis=0)
        hi = np.max([b.hi for b in self.boxes], axis=0)
        return lo, hi

    def contains(self, points: npt.NDArray[np.float64], tol: float) -> npt.NDArray[np.bool_]:
        """Boolean mask of the points (n, 3) in any of the boxes (each grown by ``tol``)."""
        inside = np.zeros(points.shape[0], dtype=bool)
        for b in self.boxes:  # a loop over a handful of boxes, not over particles
            inside |= b.contains(points, tol)
        return inside

    def as_boxes(self) -> tuple[Box, ...]:
        """The boxes of the union."""
        return self.boxes


@dataclass(frozen=True)
class PredicateRegion:
    """Region given by a vectorised predicate inside a bounding box.

    Args:
        predicate: Function mapping points (n, 3) to a boolean array (n,), True inside.
        lo: Lower corner of a bounding box of the region (the grid is laid over it).
        hi: Upper corner of that bounding box.
    """

    predicate: Callable[[npt.NDArray[np.float64]], npt.NDArray[np.bool_]] = field(repr=False)
    lo: tuple[float, float, float]
    hi: tuple[float, float, float]

    def __post_init__(self) -> None:
        if not callable(self.predicate):
            raise InputError(f"PredicateRegion: predicate {self.predicate!r} is not callable.")
        box = Box(self.lo, self.hi)  # validates the corners
        object.__setattr__(self, "lo", box.lo)
        object.__setattr__(self, "hi", box.hi)

    def bounds(self) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """Lower and upper corner of the given bounding box, each shape (3,)."""
        return np.array(self.lo), np.array(self.hi)

    def contains(self, points: npt.NDArray[np.float64], tol: float) -> npt.NDArray[np.bool_]:
        """Boolean mask of the points (n, 3) where the predicate holds, within the bounding box grown by ``tol``."""
        mask = np.asarray(self.predicate(points))
        if mask.shape != (points.shape[0],):
            raise InputError(
                f"PredicateRegion: predicate returned shape {mask.shape} for {points.shape[0]} points; "
                "it must return one boolean per point (a vectorised function of an (n, 3) array)."
            )
        return mask.astype(bool) & Box(self.lo, self.hi).contains(points, tol)

    def as_boxes(self) -> None:
        """None: a general shape."""
        return None


@dataclass(frozen=True)
class GmshVolume:
    """Region given by volume entities of the current gmsh model.

    The bounding box is read from gmsh when the object is made, the inside test uses
    ``gmsh.model.isInside``. gmsh must be initialised and the model synchronised.

    Args:
        tags: Tags of the 3D entities (dim = 3) forming the region.
    """

    tags: tuple[int, ...]
    lo: tuple[float, float, float] = field(init=False)
    hi: tuple[float, float, float] = field(init=False)

    def __post_init__(self) -> None:
        import gmsh

        tags = tuple(int(t) for t in np.atleast_1d(self.tags))
        if len(tags) == 0:
            raise InputError("GmshVolume: no volume tags given.")
        if not gmsh.isInitialized():
            raise InputError("GmshVolume: gmsh is not initialised; call gmsh.initialize() and build the model first.")
        known = {t for d, t in gmsh.model.getEntities(3)}
        missing = [t for t in tags if t not in known]
        if missing:
            raise InputError(
                f"GmshVolume: volume tags {missing} are not in the current gmsh model (it has {sorted(known)}); "
                "call gmsh.model.occ.synchronize() after creating them."
            )
        bb = np.array([gmsh.model.getBoundingBox(3, t) for t in tags])
        lo = _as_point(bb[:, :3].min(axis=0), "GmshVolume: bounding box lo")
        hi = _as_point(bb[:, 3:].max(axis=0), "GmshVolume: bounding box hi")
        object.__setattr__(self, "tags", tags)
        object.__setattr__(self, "lo", lo)
        object.__setattr__(self, "hi", hi)

    def bounds(self) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """Lower and upper corner of the volumes' bounding box (read from gmsh), each shape (3,)."""
        return np.array(self.lo), np.array(self.hi)

    def contains(self, points: npt.NDArray[np.float64], tol: float) -> npt.NDArray[np.bool_]:
        """Boolean mask of the points (n, 3) inside one of the volumes (``gmsh.model.isInside``)."""
        import gmsh

        inside = np.zeros(points.shape[0], dtype=bool)
        flat = np.ascontiguousarray(points, dtype=np.float64).reshape(-1)
        for t in self.tags:
            # gmsh.model.isInside returns only a count for a list of points, so it is called per
            # candidate point: a setup-time loop (particle generation), not a hot path.
            b = np.array(gmsh.model.getBoundingBox(3, t))
            cand = np.flatnonzero(
                np.all((points >= b[:3] - tol) & (points <= b[3:] + tol), axis=1) & ~inside
            )
            if cand.size == 0:
                continue
            res = np.array(
                [gmsh.model.isInside(3, t, flat[3 * i: 3 * i + 3].tolist()) for i in cand]
            )
            inside[cand[res > 0]] = True
        return inside

    def as_boxes(self) -> None:
        """None: a general shape."""
        return None


# --------------------------------------------------------------------------- registry
#: Region factories by shape name: ``factory(**params) -> Region``.
_REGIONS: Registry[Callable[..., Region]] = Registry(
    "region shape", "dolfinx_pdcuf.peridynamics.zone.register_region", normalise=lambda k: k.strip().lower())


def register_region(name: str, factory: Callable[..., Region], replace: bool = False) -> Callable[..., Region]:
    """Make a region shape available by name (case-insensitive) to :func:`make_region` and to
    ``PDZone(region={"shape": name, **params})``.

    Args:
        name: the shape name, e.g. ``"sphere"``.
        factory: ``factory(**params)`` returning a :class:`Region` (a region class itself will do).
        replace: allow replacing a registered shape (built-ins included).

    Returns:
        The factory (so the function can decorate a class).

    Raises:
        InputError: If the factory is not callable, or the name is malformed or taken.
    """
    if not callable(factory):
        raise InputError(f"register_region: factory {factory!r} for {name!r} is not callable; give a region "
                         "class or a function of keyword parameters returning a Region.")
    return _REGIONS.register(name, factory, replace=replace)


def unregister_region(name: str) -> None:
    """Remove a registered shape (built-ins included; no-op if absent)."""
    _REGIONS.unregister(name)


def region_names() -> tuple[str, ...]:
    """The registered shape names, in registration order (the built-ins first)."""
    return _REGIONS.names()


def make_region(shape: str, **params: Any) -> Region:
    """The region of a registered shape: ``make_region("box", lo=(0, 0, 0), hi=(1, 1, 1))``.

    Raises:
        InputError: If the shape is unknown (the message lists the registered ones), the
            parameters do not fit the factory, or it returns something that is not a Region.
    """
    factory = _REGIONS.get(shape)
    try:
        region = factory(**params)
    except TypeError as exc:
        raise InputError(f"region shape {shape!r}: parameters {sorted(params)} do not fit its factory "
                         f"{getattr(factory, '__name__', factory)!r} ({exc}).") from None
    missing = region_missing_members(region)
    if missing:
        raise InputError(
            f"region shape {shape!r}: its factory returned a {type(region).__name__} without {', '.join(missing)}; "
            "a region needs bounds(), contains(points, tol) and as_boxes() (subclass "
            "dolfinx_pdcuf.peridynamics.zone.Region to inherit as_boxes() -> None).")
    return region


def _box_union(boxes: Sequence[Box | Mapping[str, Any] | Sequence[Sequence[float]]]) -> BoxUnion:
    """BoxUnion from Box objects, ``{"lo": ..., "hi": ...}`` mappings or ``(lo, hi)`` pairs."""
    out = []
    for b in boxes:
        if isinstance(b, Mapping):
            b = Box(**b)
        elif not isinstance(b, Box):
            b = Box(*b)
        out.append(b)
    return BoxUnion(tuple(out))


register_region("box", Box)
register_region("box_union", _box_union)
register_region("predicate", PredicateRegion)
register_region("gmsh", GmshVolume)


@dataclass(frozen=True)
class PDZone:
    """A peridynamic zone: region, grid, horizon, material and the corrections to apply.

    The constitutive model is ``material``; the default, bond-based PD (linearised PMB,
    docs/method/peridynamics.md), has the micro-modulus ``c = 12 E / (pi delta**4)``, horizon
    ``delta = m dx``, Poisson ratio fixed at 1/4.

    Args:
        region: Box, BoxUnion, PredicateRegion, GmshVolume or any ``Region``; or a
            description ``{"shape": name, **params}`` of a registered shape
            (:func:`make_region`), e.g. ``{"shape": "box", "lo": (0, 0, 0), "hi": (1, 1, 1)}``.
        dx: Grid spacing (> 0), in the user's length unit.
        E: Young's modulus (> 0), in the user's stress unit.
        m: Horizon in grid spacings, ``delta = m dx``; m >= 1, need not be an integer.
        layout: ``"cell"`` (particles at cell centres) or ``"node"`` (on grid nodes).
        partial_volume: ``"none"`` or ``"linear"`` (LAMMPS/Peridigm factor, see
            :func:`dolfinx_pdcuf.peridynamics.bonds.partial_volume_factor`).
        surface_correction: ``"none"``, ``"volume"`` or ``"energy"`` (Le & Bobaru 2018;
            see :mod:`dolfinx_pdcuf.peridynamics.corrections`).
        bulk_correction: Scalar correction of c for the discrete bulk: ``"none"``,
            ``"bulk_modulus"`` (K = 2E/3 exact: isotropic-stretch energy ``3 E s**2``) or
            ``"uniaxial_strain"`` (C11 = lambda + 2 mu = 1.2 E exact: uniaxial-strain energy
            ``0.6 E eps**2``, quadratic patch test). ``True`` means ``"bulk_modulus"``.
        isotropic_calibration: Per-shell micro-modulus weights such that the bulk lattice is
            isotropic (C11 = 3 C12) with the continuum E (hence nu = 1/4 exactly); implies
            an exact bulk modulus, so ``bulk_correction`` is then a no-op.
        origin: Grid origin (a grid node); default: the lower corner of the region's
            bounding box. Use it to align several zones or a beam on one grid.
        name: Label used in error messages.
        bond_rtol: Relative tolerance for a bond of length exactly delta (in grid units,
            hence independent of the length unit): ``|xi| <= delta (1 + bond_rtol)``.
        material: The PD constitutive model: a registered name (``"bond-based"``, the
            default, alias ``"pmb"``; see
            :func:`~dolfinx_pdcuf.peridynamics.material.register_pd_material`), a description
            ``{"model": name, **params}`` or a
            :class:`~dolfinx_pdcuf.peridynamics.material.PDMaterial` instance; stored as the
            instance.
        cracks: Pre-existing cracks (:mod:`dolfinx_pdcuf.peridynamics.cracks`): a
            :class:`~dolfinx_pdcuf.peridynamics.cracks.PlanarCrack`, a
            :class:`~dolfinx_pdcuf.peridynamics.cracks.TriangulatedCrack` or a sequence of
            them (a polygon may be given as its vertex list); the bonds crossing them are
            removed. Stored as a tuple.
    """

    region: Region
    dx: float
    E: float
    m: float = 3.0
    layout: Layout = "cell"
    partial_volume: PartialVolumeRule = "none"
    surface_correction: SurfaceCorrection = "none"
    bulk_correction: bool | str = "none"
    isotropic_calibration: bool = False
    origin: tuple[float, float, float] | None = None
    name: str = "pd"
    bond_rtol: float = 1e-9
    material: PDMaterial | str | Mapping[str, Any] = DEFAULT_PD_MATERIAL
    cracks: tuple[Crack, ...] = ()

    def __post_init__(self) -> None:
        z = f"PDZone {self.name!r}"
        if isinstance(self.region, Mapping):
            spec = dict(self.region)
            if "shape" not in spec:
                raise InputError(f"{z}: region description {self.region!r} has no 'shape'; give "
                                 f"{{'shape': name, ...}} with name among {region_names()}.")
            object.__setattr__(self, "region", make_region(spec.pop("shape"), **spec))
        missing = region_missing_members(self.region)
        if missing:
            raise InputError(
                f"{z}: region is a {type(self.region).__name__} without {', '.join(missing)}; expected Box, BoxUnion, "
                "PredicateRegion, GmshVolume, a description {'shape': name, ...} of a registered shape, or an "
                "object with bounds(), contains(points, tol) and as_boxes() (subclass "
                "dolfinx_pdcuf.peridynamics.zone.Region to inherit as_boxes() -> None)."
            )
        for key in ("dx", "E", "m", "bond_rtol"):
            val = getattr(self, key)
            if isinstance(val, bool) or not isinstance(val, (int, float, np.floating, np.integer)):
                raise InputError(f"{z}: {key} = {val!r} must be a real number.")
        if not np.isfinite(self.dx) or self.dx <= 0.0:
            raise InputError(f"{z}: dx = {self.dx!r} must be a finite positive grid spacing.")
        if not np.isfinite(self.E) or self.E <= 0.0:
            raise InputError(f"{z}: E = {self.E!r} must be a finite positive Young's modulus.")
        if not np.isfinite(self.m) or self.m < 1.0:
            raise InputError(
                f"{z}: horizon delta = m dx = {self.m!r} * {self.dx!r} is smaller than dx; a particle "
                "would have no neighbour. Use m >= 1 (typically 2 to 4)."
            )
        if not (0.0 <= self.bond_rtol < 1e-3):
            raise InputError(f"{z}: bond_rtol = {self.bond_rtol!r} must lie in [0, 1e-3).")
        if self.layout not in LAYOUTS:
            raise InputError(f"{z}: layout = {self.layout!r}; expected one of {LAYOUTS}.")
        if self.partial_volume not in PARTIAL_VOLUME_RULES:
            raise InputError(f"{z}: partial_volume = {self.partial_volume!r}; expected one of {PARTIAL_VOLUME_RULES}.")
        if self.surface_correction not in SURFACE_CORRECTIONS:
            raise InputError(
                f"{z}: surface_correction = {self.surface_correction!r}; expected one of {SURFACE_CORRECTIONS}."
            )
        from dolfinx_pdcuf.peridynamics.corrections import BULK_CORRECTIONS

        if self.bulk_correction is True:
            object.__setattr__(self, "bulk_correction", "bulk_modulus")
        elif self.bulk_correction is False:
            object.__setattr__(self, "bulk_correction", "none")
        elif self.bulk_correction not in BULK_CORRECTIONS:
            raise InputError(
                f"{z}: bulk_correction = {self.bulk_correction!r}; expected a bool or one of {BULK_CORRECTIONS}."
            )
        lo, hi = self.region.bounds()
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise InputError(f"{z}: region bounds {lo} - {hi} contain NaN or infinite coordinates.")
        if self.origin is not None:
            object.__setattr__(self, "origin", _as_point(self.origin, f"{z}: origin"))
        try:
            object.__setattr__(self, "material", make_pd_material(self.material))
        except InputError as exc:
            raise InputError(f"{z}: material = {self.material!r}: {exc}") from None
        object.__setattr__(self, "cracks", as_cracks(self.cracks, f"{z}: cracks"))

    @property
    def delta(self) -> float:
        """Horizon ``m dx``."""
        return float(self.m * self.dx)

    @property
    def micromodulus(self) -> float:
        """Bare micro-modulus of the material; PMB ``c = 12 E / (pi delta**4)`` (Silling & Askari 2005)."""
        return self.material.micromodulus(self.E, self.delta)


@dataclass(frozen=True)
class ParticleGrid:
    """Particles of a zone on its grid (plain data, no behaviour).

    Attributes:
        x: Coordinates (N, 3).
        ijk: Integer grid indices (N, 3), ``x = origin + (ijk + s) dx`` with s = 1/2 for the
            cell layout and 0 for the node layout; particles are sorted lexicographically by
            ``ijk`` (the stencil assembly relies on it).
        volume: Particle volumes (N,).
        origin: Grid origin (3,).
        dx: Grid spacing.
        shape: Number of grid positions along x, y, z covering the bounding box.
    """

    x: npt.NDArray[np.float64] = field(repr=False)
    ijk: npt.NDArray[np.int64] = field(repr=False)
    volume: npt.NDArray[np.float64] = field(repr=False)
    origin: npt.NDArray[np.float64]
    dx: float
    shape: tuple[int, int, int]


def _commensurability(zone: PDZone, origin: npt.NDArray[np.float64]) -> None:
    """Boxes must sit on grid lines, otherwise the cell volumes do not tile them."""
    for b in zone.region.as_boxes() or ():
        for corner in (b.lo, b.hi):
            k = (np.asarray(corner) - origin) / zone.dx
            if np.any(np.abs(k - np.round(k)) > 1e-6):
                raise InputError(
                    f"PDZone {zone.name!r}: box corner {corner} is not on the grid of spacing dx = {zone.dx} "
                    f"from origin {tuple(origin)} (offset {tuple(k)} grid units); choose dx so that every box "
                    "side is an integer multiple of dx (e.g. dx = L / n)."
                )


def generate_particles(zone: PDZone) -> ParticleGrid:
    """Place the particles of a zone on its uniform grid.

    Args:
        zone: The zone.

    Returns:
        The particle grid; particles sorted lexicographically by their grid indices.

    Raises:
        InputError: If the zone holds no particle or the grid is absurdly large.
    """
    lo, hi = zone.region.bounds()
    origin = np.array(zone.origin) if zone.origin is not None else lo.copy()
    dx = float(zone.dx)
    _commensurability(zone, origin)
    shift = 0.5 if zone.layout == "cell" else 0.0
    tol = GRID_RTOL * dx
    # Grid indices that can lie within the bounding box (both layouts).
    kmin = np.floor((lo - origin) / dx - shift - 1e-6).astype(np.int64)
    kmax = np.ceil((hi - origin) / dx - shift + 1e-6).astype(np.int64)
    counts = kmax - kmin + 1
    if np.prod(counts.astype(float)) > 5e8:
        raise InputError(
            f"PDZone {zone.name!r}: the grid over the bounding box {tuple(lo)} - {tuple(hi)} with dx = {dx} "
            f"has {tuple(counts)} points; that is too many, increase dx."
        )
    axes = [np.arange(kmin[d], kmax[d] + 1) for d in range(3)]
    ijk = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    x = origin + (ijk + shift) * dx
    inside = np.all((x >= lo - tol) & (x <= hi + tol), axis=1)
    ijk, x = ijk[inside], x[inside]
    if x.shape[0] > 0:
        inside = zone.region.contains(x, tol)
        ijk, x = ijk[inside], x[inside]
    if x.shape[0] == 0:
        raise InputError(
            f"PDZone {zone.name!r}: no particle of the {zone.layout!r} layout with dx = {dx} lies inside the "
            f"region (bounding box {tuple(lo)} - {tuple(hi)}); the zone is empty. Decrease dx or check the region."
        )
    ijk = ijk - ijk.min(axis=0)
    origin_eff = x[0] - (ijk[0] + shift) * dx
    shape = tuple(int(s) for s in ijk.max(axis=0) + 1)
    volume = np.full(x.shape[0], dx**3)
    # lexicographic order of ijk is already that of meshgrid(indexing="ij") + boolean filtering
    return ParticleGrid(x=x, ijk=ijk.astype(np.int64), volume=volume, origin=origin_eff, dx=dx, shape=shape)  # type: ignore[arg-type]
