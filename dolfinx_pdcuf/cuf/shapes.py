"""Plane shapes of the section plane (x, z): rectangles and polygons.

They describe section components, footprints (where PD zones sit or loads act) and load
patches. Both are frozen dataclasses with ``vertices()``, ``area`` and checks on their own
input; :data:`Shape` is either of them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from dolfinx_pdcuf.errors import InputError


@dataclass(frozen=True)
class Rect:
    """Axis-aligned rectangle [x0, x1] x [z0, z1] of the section plane."""

    x0: float
    x1: float
    z0: float
    z1: float

    def __post_init__(self) -> None:
        vals = (self.x0, self.x1, self.z0, self.z1)
        if not all(np.isfinite(v) for v in vals):
            raise InputError(f"Rect{vals}: coordinates must be finite numbers.")
        if not (self.x1 > self.x0 and self.z1 > self.z0):
            raise InputError(
                f"Rect(x0={self.x0}, x1={self.x1}, z0={self.z0}, z1={self.z1}) has zero or negative "
                "width/height: expected x1 > x0 and z1 > z0."
            )

    @property
    def area(self) -> float:
        """Area of the rectangle."""
        return (self.x1 - self.x0) * (self.z1 - self.z0)

    def vertices(self) -> npt.NDArray[np.float64]:
        """(4, 2) corners (x, z), counter-clockwise from (x0, z0)."""
        return np.array([[self.x0, self.z0], [self.x1, self.z0], [self.x1, self.z1], [self.x0, self.z1]])

    def contains(self, xz: npt.ArrayLike, tol: float = 0.0) -> npt.NDArray[np.bool_]:
        """Which points (n, 2) lie in the closed rectangle grown by ``tol``."""
        p = np.atleast_2d(np.asarray(xz, dtype=float))
        return (
            (p[:, 0] >= self.x0 - tol) & (p[:, 0] <= self.x1 + tol)
            & (p[:, 1] >= self.z0 - tol) & (p[:, 1] <= self.z1 + tol)
        )


@dataclass(frozen=True)
class Polygon:
    """Simple polygon of the section plane given by its vertices (counter-clockwise or not)."""

    vertices_xz: tuple[tuple[float, float], ...]

    def __post_init__(self) -> None:
        v = np.asarray(self.vertices_xz, dtype=float)
        if v.ndim != 2 or v.shape[1] != 2 or v.shape[0] < 3:
            raise InputError(f"Polygon needs at least 3 (x, z) vertices, got array of shape {v.shape}.")
        if not np.all(np.isfinite(v)):
            raise InputError("Polygon vertices must be finite numbers.")
        if abs(_shoelace(v)) <= 1e-14 * max(np.ptp(v[:, 0]), np.ptp(v[:, 1])) ** 2:
            raise InputError("Polygon has zero area (collinear vertices).")

    def vertices(self) -> npt.NDArray[np.float64]:
        """(n, 2) vertices (x, z) as given."""
        return np.asarray(self.vertices_xz, dtype=float)

    @property
    def area(self) -> float:
        """Area of the polygon (shoelace formula, whatever the orientation)."""
        return abs(_shoelace(self.vertices()))


Shape = Rect | Polygon


def _shoelace(v: npt.NDArray[np.float64]) -> float:
    x, z = v[:, 0], v[:, 1]
    return 0.5 * float(np.dot(x, np.roll(z, -1)) - np.dot(np.roll(x, -1), z))


def _as_shapes(value: Shape | Sequence[Shape], what: str) -> list[Shape]:
    shapes = [value] if isinstance(value, (Rect, Polygon)) else list(value)
    if not shapes or not all(isinstance(s, (Rect, Polygon)) for s in shapes):
        raise InputError(f"{what}: expected a Rect, a Polygon or a non-empty list of them, got {value!r}.")
    return shapes
