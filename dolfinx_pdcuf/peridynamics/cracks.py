"""Pre-existing cracks in a PD zone: crack surfaces, the bonds they cut, and damage.

A crack is a surface of zero thickness given as triangles: a planar convex polygon
(:class:`PlanarCrack`, fanned into triangles) or a triangulated surface
(:class:`TriangulatedCrack`, from a triangle list or from the mesh of gmsh surface entities).
A bond (the segment between two particles) that crosses the crack is removed
(:meth:`.bonds.Neighbours.without_bonds`); everything built from the neighbour table (K^PD,
the operators) then sees the cracked lattice (Silling & Askari, Comput. Struct. 83 (2005)
1526-1535: a crack is the set of broken bonds).

The crossing test, per triangle (a, b, c) with unit normal n = (b - a) x (c - a) / |...|,
for the bond from particle p to particle q, all lengths in grid units (lengths / dx):

1. sides: ``d = n . (x - a)``; a particle with ``|d| <= tol`` lies *on* the crack plane
   and counts on the + side (the side n points to). The bond crosses the plane when its ends
   lie on different sides. So a bond between a particle on the plane and one on the + side,
   or lying in the plane, stays; a bond from a particle on the plane to the - side is cut.
2. where: the crossing point ``X = p + t (q - p)``, ``t = d_p / (d_p - d_q)``, must lie in the
   closed triangle grown by ``tol`` (each barycentric coordinate times the distance of its
   vertex from the opposite edge >= -tol). A bond that passes exactly through the crack front
   (an edge of the surface) is cut; a bond passing beyond the front stays. Shared edges of
   a triangulated surface are closed on both sides, so no bond slips between two triangles.

``tol`` is ``rtol`` grid units (default 1e-6), so the decision does not depend on the length
unit or on the round-off of coordinates. The work is vectorised over the bonds of the particles
near each triangle (a bounding-box filter), in chunks of particles.

Damage per particle (Silling & Askari 2005, eq. 22, with bond counts):
``phi_i = 1 - (bonds of i in the cracked lattice) / (bonds of i in the uncut lattice)``.

Serial.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt

from dolfinx_pdcuf.errors import InputError
from dolfinx_pdcuf.peridynamics.bonds import Neighbours, bond_entries

#: Default tolerance of the crossing test, in grid units (module docstring).
CRACK_RTOL: float = 1e-6

_CHUNK = 1 << 13  # particles per chunk: bounds the (chunk, n_off, 3) float temporaries to a few MB


@runtime_checkable
class Crack(Protocol):
    """What a crack needs: a name and its surface as triangles (T, 3, 3) (vertex, coordinate)."""

    name: str

    def triangles(self) -> npt.NDArray[np.float64]:
        """The crack surface as triangles (T, 3, 3)."""
        ...


def _check_triangles(tri: npt.NDArray[np.float64], what: str) -> npt.NDArray[np.float64]:
    """Check an array of triangles (T, 3, 3): finite, non-degenerate."""
    if tri.ndim != 3 or tri.shape[1:] != (3, 3) or tri.shape[0] == 0:
        raise InputError(f"{what}: triangles of shape {tri.shape}; expected (T, 3, 3) with T >= 1 "
                         "(three vertices of three coordinates each).")
    if not np.all(np.isfinite(tri)):
        raise InputError(f"{what}: the triangles hold NaN or infinite coordinates; give finite numbers.")
    area2 = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    size = np.ptp(tri.reshape(-1, 3), axis=0).max()
    bad = np.flatnonzero(area2 <= 1e-12 * size**2)
    if bad.size:
        raise InputError(f"{what}: {bad.size} of {tri.shape[0]} triangles are degenerate (zero area; first: "
                         f"{tri[bad[0]].tolist()}); remove them or fix their vertices.")
    return tri


@dataclass(frozen=True)
class PlanarCrack:
    """A planar convex polygon crack in 3D (a through crack is a rectangle).

    Args:
        vertices: The polygon's corners (n >= 3) in order around it, (x, y, z) each.
        name: Label used in messages and output.

    Raises:
        InputError: If the vertices are not finite 3D points, fewer than three, not in one
            plane (to 1e-9 of the polygon's size), degenerate (zero area, repeated corners)
            or the polygon is not convex.
    """

    vertices: tuple[tuple[float, float, float], ...]
    name: str = "crack"

    def __post_init__(self) -> None:
        c = f"PlanarCrack {self.name!r}"
        try:
            v = np.asarray(self.vertices, dtype=np.float64)
        except (TypeError, ValueError):
            raise InputError(f"{c}: vertices = {self.vertices!r}; expected a sequence of (x, y, z) points.") from None
        if v.ndim != 2 or v.shape[1] != 3 or v.shape[0] < 3:
            raise InputError(f"{c}: vertices of shape {v.shape}; expected at least three (x, y, z) points.")
        if not np.all(np.isfinite(v)):
            raise InputError(f"{c}: vertices {v.tolist()} contain NaN or infinite coordinates.")
        size = float(np.ptp(v, axis=0).max())
        edges = np.roll(v, -1, axis=0) - v
        if size <= 0.0 or np.any(np.linalg.norm(edges, axis=1) <= 1e-12 * size):
            raise InputError(f"{c}: vertices {v.tolist()} repeat a corner (or all coincide); give distinct "
                             "corners in order around the polygon.")
        normal = np.cross(v - v[0], np.roll(v, -1, axis=0) - v[0]).sum(axis=0)  # twice the vector area
        area2 = float(np.linalg.norm(normal))
        if area2 <= 1e-12 * size**2:
            raise InputError(f"{c}: vertices {v.tolist()} span no area (collinear); a crack needs a surface.")
        n = normal / area2
        off = np.abs((v - v[0]) @ n)
        if off.max() > 1e-9 * size:
            raise InputError(f"{c}: vertices {v.tolist()} are not in one plane (a corner lies {off.max():.3g} off "
                             "the polygon's mean plane); split the crack into planar pieces or use "
                             "TriangulatedCrack.")
        turn = np.cross(edges, np.roll(edges, -1, axis=0)) @ n
        if np.any(turn <= 1e-12 * size**2):
            raise InputError(f"{c}: the polygon {v.tolist()} is not convex (or has collinear corners); split it "
                             "into convex pieces (several cracks) or give it as a TriangulatedCrack.")
        object.__setattr__(self, "vertices", tuple(tuple(float(x) for x in p) for p in v))

    @property
    def normal(self) -> npt.NDArray[np.float64]:
        """Unit normal (right-hand rule on the vertex order): its side is the + side of the tie-break."""
        v = np.asarray(self.vertices)
        nrm = np.cross(v - v[0], np.roll(v, -1, axis=0) - v[0]).sum(axis=0)
        return nrm / np.linalg.norm(nrm)

    def triangles(self) -> npt.NDArray[np.float64]:
        """The polygon fanned from its first corner: n - 2 triangles (n - 2, 3, 3), oriented like it."""
        v = np.asarray(self.vertices)
        k = np.arange(1, v.shape[0] - 1)
        return np.stack([np.broadcast_to(v[0], (k.size, 3)), v[k], v[k + 1]], axis=1)


@dataclass(frozen=True)
class TriangulatedCrack:
    """A crack surface given by triangles (need not be planar): a point list and a triangle list.

    Args:
        points: Vertex coordinates (P, 3).
        cells: Triangles as vertex indices (T, 3).
        name: Label used in messages and output.

    Raises:
        InputError: If the arrays have the wrong shapes, indices are out of range, or a
            triangle is degenerate.
    """

    points: npt.NDArray[np.float64] = field(repr=False)
    cells: npt.NDArray[np.int64] = field(repr=False)
    name: str = "crack"

    def __post_init__(self) -> None:
        c = f"TriangulatedCrack {self.name!r}"
        try:
            p = np.asarray(self.points, dtype=np.float64)
            t = np.asarray(self.cells)
        except (TypeError, ValueError):
            raise InputError(f"{c}: points and cells must be arrays (P, 3) of coordinates and (T, 3) of indices."
                             ) from None
        if p.ndim != 2 or p.shape[1] != 3:
            raise InputError(f"{c}: points of shape {p.shape}; expected (P, 3).")
        if t.ndim != 2 or t.shape[1] != 3 or not np.issubdtype(t.dtype, np.integer):
            raise InputError(f"{c}: cells of shape {t.shape} and type {t.dtype}; expected integer (T, 3).")
        if t.size and (t.min() < 0 or t.max() >= p.shape[0]):
            raise InputError(f"{c}: cell indices {t.min()}..{t.max()} out of range for {p.shape[0]} points.")
        t = t.astype(np.int64)
        _check_triangles(p[t], c)
        p.setflags(write=False)
        t.setflags(write=False)
        object.__setattr__(self, "points", p)
        object.__setattr__(self, "cells", t)

    def __hash__(self) -> int:  # arrays are not hashable: hash the bytes
        return hash((self.name, self.points.tobytes(), self.cells.tobytes()))

    def __eq__(self, other: object) -> bool:
        return (isinstance(other, TriangulatedCrack) and self.name == other.name
                and np.array_equal(self.points, other.points) and np.array_equal(self.cells, other.cells))

    def triangles(self) -> npt.NDArray[np.float64]:
        """The triangles (T, 3, 3)."""
        return self.points[self.cells]

    @classmethod
    def from_triangles(cls, triangles: npt.ArrayLike, name: str = "crack") -> TriangulatedCrack:
        """From triangles given by their vertex coordinates (T, 3, 3)."""
        tri = np.asarray(triangles, dtype=np.float64)
        if tri.ndim != 3 or tri.shape[1:] != (3, 3):
            raise InputError(f"TriangulatedCrack {name!r}: triangles of shape {tri.shape}; expected (T, 3, 3).")
        return cls(tri.reshape(-1, 3), np.arange(tri.shape[0] * 3).reshape(-1, 3), name)

    @classmethod
    def from_gmsh(cls, tags: int | Sequence[int], name: str = "crack") -> TriangulatedCrack:
        """From the (meshed) surface entities ``tags`` (dim = 2) of the current gmsh model.

        The surfaces must be meshed with triangles (``gmsh.model.mesh.generate(2)``); the crack
        is cut by each triangle, so the mesh size sets how well a curved crack is followed.

        Raises:
            InputError: If gmsh is not initialised, a tag is not a surface of the model or a
                surface has no triangles.
        """
        import gmsh

        tags = [int(t) for t in np.atleast_1d(tags)]
        if not gmsh.isInitialized():
            raise InputError(f"TriangulatedCrack {name!r}: gmsh is not initialised; build and mesh the model first.")
        known = {t for _, t in gmsh.model.getEntities(2)}
        missing = [t for t in tags if t not in known]
        if missing or not tags:
            raise InputError(f"TriangulatedCrack {name!r}: surface tags {missing or tags} are not in the gmsh model "
                             f"(it has {sorted(known)}).")
        tris = []
        for t in tags:  # a handful of entities
            types, _, nodes = gmsh.model.mesh.getElements(2, t)
            conn = [np.asarray(n, dtype=np.int64).reshape(-1, 3) for ty, n in zip(types, nodes) if ty == 2]
            if not conn:
                raise InputError(f"TriangulatedCrack {name!r}: surface {t} has no triangles; call "
                                 "gmsh.model.mesh.generate(2) (triangles, not quadrangles).")
            ntags, coords, _ = gmsh.model.mesh.getNodes(2, t, includeBoundary=True)
            pos = {int(k): i for i, k in enumerate(ntags)}
            xyz = np.asarray(coords).reshape(-1, 3)
            idx = np.vectorize(pos.__getitem__)(np.concatenate(conn))
            tris.append(xyz[idx])
        return cls.from_triangles(np.concatenate(tris), name)


def as_cracks(value: object, what: str = "cracks") -> tuple[Crack, ...]:
    """Normalise ``cracks=`` input: a crack, a sequence of cracks, or polygons given as vertex lists.

    Raises:
        InputError: For anything else.
    """
    if value is None:
        return ()
    if isinstance(value, Crack) and not isinstance(value, type):
        return (value,)
    if isinstance(value, (str, bytes)) or not isinstance(value, Iterable):
        raise InputError(f"{what} = {value!r}; expected a crack (PlanarCrack, TriangulatedCrack) or a sequence "
                         "of them.")
    out: list[Crack] = []
    for i, c in enumerate(value):
        if isinstance(c, Crack) and not isinstance(c, type):
            out.append(c)
        else:
            try:
                out.append(PlanarCrack(tuple(map(tuple, c)), name=f"crack{i}"))
            except (TypeError, ValueError):
                raise InputError(f"{what}[{i}] = {c!r}; expected a PlanarCrack, a TriangulatedCrack or a polygon's "
                                 "vertex list.") from None
    names = [c.name for c in out]
    if len(set(names)) != len(names):
        raise InputError(f"{what}: crack names {names} repeat; give every crack its own name (output files use it).")
    return tuple(out)


def crack_triangles(cracks: Sequence[Crack]) -> npt.NDArray[np.float64]:
    """All triangles of several cracks (T, 3, 3)."""
    if not cracks:
        return np.zeros((0, 3, 3))
    return np.concatenate([np.asarray(c.triangles(), dtype=np.float64).reshape(-1, 3, 3) for c in cracks])


def _triangle_frames(tri: npt.NDArray[np.float64]) -> tuple[npt.NDArray[np.float64], ...]:
    """Unit normals (T, 3) and inward edge normals scaled by 1 / height (T, 3, 3) of triangles.

    For a point X in the triangle's plane, ``lam_k = 1 + m_k . (X - v_k)`` is its barycentric
    coordinate of vertex k, and ``h_k lam_k`` its distance from the opposite edge.
    """
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    nrm = np.cross(b - a, c - a)
    n = nrm / np.linalg.norm(nrm, axis=1)[:, None]
    m = np.empty_like(tri)
    h = np.empty(tri.shape[:2])
    for k in range(3):  # the three vertices
        v, p, q = tri[:, k], tri[:, (k + 1) % 3], tri[:, (k + 2) % 3]
        e = q - p
        perp = np.cross(n, e)  # in-plane, perpendicular to the opposite edge
        perp /= np.linalg.norm(perp, axis=1)[:, None]
        hk = np.einsum("ij,ij->i", v - p, perp)  # signed height of vertex k over its opposite edge
        m[:, k] = perp / hk[:, None]
        h[:, k] = np.abs(hk)
    return n, m, h


def cut_bonds(
    x: npt.NDArray[np.float64],
    nbrs: Neighbours,
    dx: float,
    cracks: Sequence[Crack],
    rtol: float = CRACK_RTOL,
) -> npt.NDArray[np.bool_]:
    """The bonds crossing any of the cracks (module docstring: the rule and the tie-break).

    Args:
        x: Particle coordinates (N, 3).
        nbrs: Neighbour table (the uncut lattice, or one already cut).
        dx: Grid spacing (the unit of the tolerance).
        cracks: The cracks.
        rtol: Tolerance in grid units.

    Returns:
        (N, n_off) bool, True for a bond that crosses a crack (both of its table entries);
        pass it to :meth:`.bonds.Neighbours.without_bonds`.
    """
    tri = crack_triangles(cracks) / dx
    xg = np.asarray(x, dtype=np.float64) / dx
    cut = np.zeros(nbrs.shape, dtype=bool)
    if tri.shape[0] == 0:
        return cut
    n, m, h = _triangle_frames(tri)
    reach = float(np.abs(nbrs.offsets).max()) + 1.0  # bond length bound in grid units (+ margin)
    lo = tri.min(axis=1) - reach
    hi = tri.max(axis=1) + reach
    for t in range(tri.shape[0]):  # a loop over triangles; the bonds near each are vectorised
        near = np.flatnonzero(np.all((xg >= lo[t]) & (xg <= hi[t]), axis=1))
        a = tri[t, 0]
        for s in range(0, near.size, _CHUNK):  # chunks of particles
            i = near[s: s + _CHUNK]
            j = nbrs.rows(i)
            valid = bond_entries(j, nbrs.zero)
            jj = np.where(valid, j, 0)
            p, q = xg[i], xg[jj]  # (c, 3), (c, n_off, 3)
            dp = (p - a) @ n[t]
            dq = (q - a) @ n[t]
            side_p = dp >= -rtol
            side_q = dq >= -rtol
            cross = valid & (side_p[:, None] != side_q)
            if not cross.any():
                continue
            r, k = np.nonzero(cross)
            d0, d1 = dp[r], dq[r, k]
            tt = np.clip(d0 / (d0 - d1), 0.0, 1.0)
            X = p[r] + tt[:, None] * (q[r, k] - p[r])
            lam = 1.0 + np.einsum("kd,nkd->nk", m[t], X[:, None, :] - tri[t][None, :, :])
            inside = np.all(lam * h[t] >= -rtol, axis=1)
            cut[i[r[inside]], k[inside]] = True
    # both table entries of every cut bond (a bond is found from each of its ends, but the
    # tie-break could differ by round-off: make it symmetric)
    r, k = np.nonzero(cut)
    cut[nbrs.rows(r)[np.arange(r.size), k], nbrs.reverse[k]] = True
    return cut


def damage(cracked: Neighbours, intact: Neighbours) -> npt.NDArray[np.float64]:
    """Damage per particle, ``phi_i = 1 - bonds_i(cracked) / bonds_i(intact)`` (in [0, 1]).

    Args:
        cracked: The neighbour table with the cut bonds removed.
        intact: The uncut table of the same particles.

    Returns:
        phi (N,).
    """
    if cracked.shape != intact.shape:
        raise InputError(f"damage: tables of shapes {cracked.shape} and {intact.shape}; give the cut "
                         "and the uncut table of the same particles.")
    n0 = intact.n_bonds_per_particle().astype(np.float64)
    n1 = cracked.n_bonds_per_particle().astype(np.float64)
    return np.where(n0 > 0, 1.0 - n1 / np.maximum(n0, 1.0), 0.0)


def sample_surface(cracks: Sequence[Crack], spacing: float) -> npt.NDArray[np.float64]:
    """Points on the crack surfaces at most about ``spacing`` apart (vertices and edges included).

    Used to check where a crack runs (e.g. whether it leaves a PD zone into beam material).

    Returns:
        Points (P, 3).
    """
    tri = crack_triangles(cracks)
    out = []
    for t in tri:  # few triangles; the points of each are vectorised
        n = max(1, int(np.ceil(max(np.linalg.norm(t[1] - t[0]), np.linalg.norm(t[2] - t[0]),
                                   np.linalg.norm(t[2] - t[1])) / spacing)))
        i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
        keep = i + j <= n
        u, v = i[keep] / n, j[keep] / n
        out.append(t[0] + u[:, None] * (t[1] - t[0]) + v[:, None] * (t[2] - t[0]))
    return np.concatenate(out) if out else np.zeros((0, 3))
