"""Plain descriptions of supports and loads of a scene (frozen dataclasses).

They say *what* is applied; the model turns them into constrained dofs and consistent
nodal load vectors (docs/method/cuf.md: F_{tau i} = F_tau(x, z) N_i(y) P for a point load,
int F_tau t dOmega for a traction, int int F_tau N_i b for a body force).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dolfinx_pdcuf.cuf.shapes import Rect
from dolfinx_pdcuf.errors import InputError

__all__ = [
    "BodyForce",
    "Clamp",
    "FixDofs",
    "LateralTraction",
    "PointForce",
    "SurfaceTraction",
    "Symmetry",
]


def _vec3(v, what: str) -> tuple[float, float, float]:
    a = np.asarray(v, dtype=float).ravel()
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise InputError(f"{what}: expected three finite components (x, y, z), got {v!r}.")
    return (float(a[0]), float(a[1]), float(a[2]))


@dataclass(frozen=True)
class Clamp:
    """All displacements of the section at axial position ``y`` are zero (a fully clamped section)."""

    y: float
    beam: str | None = None

    def __post_init__(self) -> None:
        if not np.isfinite(self.y):
            raise InputError(f"Clamp: y = {self.y!r} must be a finite number.")


@dataclass(frozen=True)
class FixDofs:
    """Chosen generalised dofs u_{tau i c} = 0 at the axial node at ``y``.

    Args:
        y: axial node position.
        terms: expansion term indices (None: all).
        components: displacement components 0, 1, 2 = x, y, z (None: all).
        beam: beam name (None: the beam whose range holds y).
    """

    y: float
    terms: tuple[int, ...] | None = None
    components: tuple[int, ...] | None = None
    beam: str | None = None

    def __post_init__(self) -> None:
        if self.components is not None and not set(self.components) <= {0, 1, 2}:
            raise InputError(f"FixDofs: components {self.components} must be among 0, 1, 2 (x, y, z).")


@dataclass(frozen=True)
class Symmetry:
    """Symmetry plane ``plane = value`` for plane in "x", "z" (planes of every section) or "y"
    (a cross-section plane).

    The normal displacement is odd about the plane, the in-plane ones even (a frictionless
    roller). Beams: for "y" the axial component of the whole section at the node at
    ``value`` is fixed; for "x"/"z" with Lagrange expansions the normal component of the
    section nodes on the plane, with Taylor expansions the terms of the wrong parity, which
    needs the plane through the centre of the Taylor terms (the section's bounding-box
    centre). 3D solids: the normal component of the mesh nodes on the plane.
    """

    plane: str
    value: float = 0.0
    beam: str | None = None

    def __post_init__(self) -> None:
        if self.plane not in ("x", "y", "z"):
            raise InputError(f"Symmetry: plane={self.plane!r}; expected 'x', 'y' or 'z' (the plane's normal).")
        if not np.isfinite(self.value):
            raise InputError(f"Symmetry: value = {self.value!r} must be a finite number.")


@dataclass(frozen=True)
class PointForce:
    """Force ``force`` at the point ``point`` = (x, y, z)."""

    point: tuple[float, float, float]
    force: tuple[float, float, float]

    def __post_init__(self) -> None:
        object.__setattr__(self, "point", _vec3(self.point, "PointForce.point"))
        object.__setattr__(self, "force", _vec3(self.force, "PointForce.force"))


@dataclass(frozen=True)
class SurfaceTraction:
    """Uniform traction on a patch of the section plane at ``y`` (an end face of a beam).

    Give either ``traction`` (force per area) or ``total_force`` (spread uniformly over the
    patch area that lies in the section). For the 3D solid the patch should conform to the
    section mesh (make it a footprint): the solid loads the end-face facets inside it.

    Args:
        y: the axial position of the face (None: the free end, the largest y of the body).
        patch: the patch (None: the whole section).
    """

    y: float | None = None
    patch: Rect | None = None
    traction: tuple[float, float, float] | None = None
    total_force: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        if (self.traction is None) == (self.total_force is None):
            raise InputError("SurfaceTraction: give exactly one of traction=(tx, ty, tz) or total_force=(Fx, Fy, Fz).")
        if self.patch is not None and not isinstance(self.patch, Rect):
            raise InputError(f"SurfaceTraction: patch must be a Rect (x0, x1, z0, z1) or None, got {self.patch!r}.")
        if self.traction is not None:
            object.__setattr__(self, "traction", _vec3(self.traction, "SurfaceTraction.traction"))
        if self.total_force is not None:
            object.__setattr__(self, "total_force", _vec3(self.total_force, "SurfaceTraction.total_force"))


@dataclass(frozen=True)
class LateralTraction:
    """Uniform traction on a lateral face: the section boundary segment p0-p1 times [y0, y1]."""

    p0: tuple[float, float]
    p1: tuple[float, float]
    y0: float
    y1: float
    traction: tuple[float, float, float]

    def __post_init__(self) -> None:
        object.__setattr__(self, "traction", _vec3(self.traction, "LateralTraction.traction"))
        if not self.y1 > self.y0:
            raise InputError(f"LateralTraction: need y1 > y0, got [{self.y0}, {self.y1}].")


@dataclass(frozen=True)
class BodyForce:
    """Uniform body force ``b`` (force per volume) over the beams (or over one named beam),
    on all section components or on the named ones.
    """

    b: tuple[float, float, float]
    beam: str | None = None
    components: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "b", _vec3(self.b, "BodyForce.b"))
        if self.components is not None:
            object.__setattr__(self, "components", tuple(self.components))
