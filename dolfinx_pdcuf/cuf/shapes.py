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
from dolfinx_pdcuf.materials import real_number


@dataclass(frozen=True)
class Rect:
    """Axis-aligned rectangle [x0, x1] x [z0, z1] of the section plane."""

    x0: float
    x1: float
    z0: float
    z1: float

    def __post_init__(self) -> None:
        for key in ("x0", "x1", "z0", "z1"):
            object.__setattr__(self, key, real_number(getattr(self, key), f"Rect: {key}"))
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
        try:
            v = np.asarray(self.vertices_xz, dtype=float)
        except (TypeError, ValueError):
            raise InputError(f"Polygon: vertices {self.vertices_xz!r} are not (x, z) pairs of real numbers; give "
                             "a sequence of (x, z) float pairs.") from None
        if v.ndim != 2 or v.shape[1] != 2 or v.shape[0] < 3:
            raise InputError(f"Polygon needs at least 3 (x, z) vertices, got array of shape {v.shape}.")
        if not np.all(np.isfinite(v)):
            raise InputError("Polygon vertices must be finite numbers.")
        size = max(np.ptp(v[:, 0]), np.ptp(v[:, 1]))
        # A repeated vertex (e.g. the first one again at the end to close the ring) is the same
        # polygon: drop it, so that gmsh is not handed a zero-length edge.
        keep = np.linalg.norm(v - np.roll(v, -1, axis=0), axis=1) > 1e-12 * size
        v = v[keep]
        if v.shape[0] < 3:
            raise InputError(f"Polygon: only {v.shape[0]} distinct vertices in {self.vertices_xz!r}; need at least 3.")
        object.__setattr__(self, "vertices_xz", tuple((float(x), float(z)) for x, z in v))
        crossing = _first_crossing(v)
        if crossing is not None:
            i, j = crossing
            n = v.shape[0]

            def pt(k: int) -> str:
                return f"({v[k % n, 0]:g}, {v[k % n, 1]:g})"

            raise InputError(
                f"Polygon is self-intersecting: edge {i} {pt(i)}-{pt(i + 1)} crosses edge {j} "
                f"{pt(j)}-{pt(j + 1)}; give the vertices in boundary order (a simple polygon), "
                "or split the shape into several polygons of one component.")
        if abs(_shoelace(v)) <= 1e-14 * size ** 2:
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


def _first_crossing(v: npt.NDArray[np.float64]) -> tuple[int, int] | None:
    """First pair of non-adjacent edges of the closed polygon ``v`` (n, 2) that intersect, or None.

    Orientation test on all edge pairs: edges p-q and r-s cross or touch when
    orient(p, q, r) orient(p, q, s) <= 0 and orient(r, s, p) orient(r, s, q) <= 0 (with
    collinear overlaps caught by a bounding-box overlap); tolerance relative to the polygon's
    size squared. Vectorised in blocks of rows: O(n^2) work, O(n * block) memory.
    """
    n = v.shape[0]
    if n < 4:
        return None
    p, q = v, np.roll(v, -1, axis=0)
    size = max(np.ptp(v[:, 0]), np.ptp(v[:, 1]))
    tol = 1e-12 * size ** 2

    def orient(a, b, c):
        return (b[..., 0] - a[..., 0]) * (c[..., 1] - a[..., 1]) - (b[..., 1] - a[..., 1]) * (c[..., 0] - a[..., 0])

    idx = np.arange(n)
    block = max(1, 2_000_000 // n)
    for i0 in range(0, n, block):
        i = idx[i0:i0 + block, None]
        a, b = p[i0:i0 + block, None, :], q[i0:i0 + block, None, :]
        c, d = p[None, :, :], q[None, :, :]
        o1, o2 = orient(a, b, c), orient(a, b, d)
        o3, o4 = orient(c, d, a), orient(c, d, b)
        proper = (o1 * o2 < -tol ** 2) & (o3 * o4 < -tol ** 2)
        # collinear overlap: all four orientations ~0 and the boxes overlap
        coll = (np.abs(o1) <= tol) & (np.abs(o2) <= tol)
        lo_ab, hi_ab = np.minimum(a, b), np.maximum(a, b)
        lo_cd, hi_cd = np.minimum(c, d), np.maximum(c, d)
        overlap = np.all((np.minimum(hi_ab, hi_cd) - np.maximum(lo_ab, lo_cd)) > 1e-12 * size, axis=-1)
        # a vertex of one edge touching the inside of another (T-junction)
        touch = ((np.abs(o1) <= tol) | (np.abs(o2) <= tol) | (np.abs(o3) <= tol) | (np.abs(o4) <= tol)) \
            & (o1 * o2 <= tol ** 2) & (o3 * o4 <= tol ** 2)
        adjacent = (idx[None, :] == i) | (idx[None, :] == (i + 1) % n) | ((idx[None, :] + 1) % n == i)
        hit = (proper | (coll & overlap) | touch) & ~adjacent & (idx[None, :] > i)
        if hit.any():
            r, c_ = np.argwhere(hit)[0]
            return int(i0 + r), int(c_)
    return None


def _as_shapes(value: Shape | Sequence[Shape], what: str) -> list[Shape]:
    shapes = [value] if isinstance(value, (Rect, Polygon)) else list(value)
    if not shapes or not all(isinstance(s, (Rect, Polygon)) for s in shapes):
        raise InputError(f"{what}: expected a Rect, a Polygon or a non-empty list of them, got {value!r}.")
    return shapes
