"""A cross-section extruded along the beam axis y: the 3D mesh of the solid reference and of the beam output.

Each section cell is extruded through the axial layers: quadrilaterals give hexahedra,
triangles give prisms that are cut into three tetrahedra by the rule of the smallest global
vertex index (Dompierre et al., "How to subdivide pyramids, prisms and hexahedra into
tetrahedra", 1999): each rectangular prism face is split along the diagonal through its
smallest-index vertex, which depends only on that face's vertices, so neighbouring prisms
agree and the tetrahedral mesh is conforming. Cells are right-handed (positive volumes in
ParaView). A :class:`Hole` leaves some section cells out over a y-range (the footprint of a
PD zone, where the beam material is replaced by particles).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from dolfinx_pdcuf.cuf.section import CrossSection
from dolfinx_pdcuf.errors import InputError


@dataclass(frozen=True)
class Hole:
    """Section cells left out of the solid over an axial range (e.g. where a PD zone sits).

    Args:
        cells: section cell indices to remove (e.g. ``section.cells(...)`` of a footprint).
        y0, y1: the axial range; both become axial break points of the mesh.
    """

    cells: tuple[int, ...] = field(repr=False)
    y0: float = 0.0
    y1: float = 0.0

    def __post_init__(self) -> None:
        c = np.asarray(self.cells, dtype=np.int64).ravel()
        if c.size == 0:
            raise InputError("Hole: cells is empty; pass the section cells to remove.")
        if not (np.isfinite(self.y0) and np.isfinite(self.y1) and self.y1 > self.y0):
            raise InputError(f"Hole: y0 = {self.y0}, y1 = {self.y1}: expected finite y1 > y0.")
        object.__setattr__(self, "cells", tuple(int(i) for i in c))


def axial_layers(section: CrossSection, y, n_layers, axial_size, holes: Sequence[Hole]) -> npt.NDArray[np.float64]:
    """Axial positions of the mesh layers from break points and a count or a size."""
    try:
        br = np.asarray(y, dtype=float).ravel()
    except (TypeError, ValueError):
        raise InputError(f"SolidModel: y = {y!r} must be a sequence of axial break points.") from None
    if br.size < 2 or not np.all(np.isfinite(br)):
        raise InputError(f"SolidModel: y = {y!r} must hold at least two finite break points (y0, y1).")
    if np.any(np.diff(br) <= 0.0):
        raise InputError(
            f"SolidModel: axial break points y = {br.tolist()} must be strictly increasing: every "
            "interval needs a positive length (zero or negative beam length given).")
    if n_layers is not None and axial_size is not None:
        raise InputError("SolidModel: give n_layers or axial_size, not both.")
    scale = br[-1] - br[0]
    for h in holes:
        if h.y0 < br[0] - 1e-12 * scale or h.y1 > br[-1] + 1e-12 * scale:
            raise InputError(f"Hole: y range [{h.y0}, {h.y1}] lies outside the model [{br[0]}, {br[-1]}].")
    if holes:
        if n_layers is not None and np.ndim(n_layers) > 0:
            raise InputError("SolidModel: with holes give n_layers as one int or use axial_size, "
                             "since hole ends add break points.")
        br = np.unique(np.concatenate([br, [h.y0 for h in holes], [h.y1 for h in holes]]))
        br = br[np.concatenate([[True], np.diff(br) > 1e-12 * scale])]
    lengths = np.diff(br)
    if n_layers is None:
        if axial_size is None:
            axial_size = float(np.sqrt(section.cell_areas().mean()))
        if not (np.isfinite(axial_size) and axial_size > 0):
            raise InputError(f"SolidModel: axial_size = {axial_size!r} must be a positive number.")
        counts = np.maximum(1, np.ceil(lengths / axial_size - 1e-9)).astype(int)
    else:
        counts = np.broadcast_to(np.asarray(n_layers), lengths.shape) if np.ndim(n_layers) == 0 \
            else np.asarray(n_layers)
        if counts.shape != lengths.shape or np.any(counts < 1) or np.any(counts != np.round(counts)):
            raise InputError(
                f"SolidModel: n_layers = {n_layers!r} must be a positive int or one positive int per "
                f"axial interval ({lengths.size} intervals).")
        counts = counts.astype(int)
    parts = [np.linspace(a, b, k + 1)[:-1] for a, b, k in zip(br[:-1], br[1:], counts)]
    return np.concatenate(parts + [br[-1:]])


def extrude(section: CrossSection, ys: npt.NDArray[np.float64], holes: Sequence[Hole]):
    """Extruded cells (dolfinx vertex order), node coordinates, and each cell's section cell.

    Node (layer k, section node i) has index k * nn + i and coordinates (x_i, y_k, z_i), so
    every bottom vertex of a layer has a smaller index than every top vertex.
    """
    g = section.mesh.geometry
    xz = g.x[:, :2]
    nn = xz.shape[0]
    nv = 4 if section.cell_type == "quadrilateral" else 3
    dm = np.asarray(g.dofmaps[0], dtype=np.int64)[:, :nv]
    nc, nl = dm.shape[0], ys.size - 1
    keep = np.ones((nl, nc), dtype=bool)
    ymid = 0.5 * (ys[:-1] + ys[1:])
    for h in holes:
        rows = (ymid > h.y0) & (ymid < h.y1)
        keep[np.ix_(rows, np.asarray(h.cells))] = False
    off = (np.arange(nl, dtype=np.int64) * nn)[:, None, None]
    # The section cells are counter-clockwise in (x, z) and e_x x e_z = -e_y: extruded along +y
    # they would be left-handed (negative volumes in ParaView). Each cell's in-plane order is
    # mirrored (quadrilateral: tensor axes swapped; tetrahedron: two vertices swapped).
    if nv == 4:
        # dolfinx hexahedron = quadrilateral (tensor order) at the bottom, then at the top.
        q = dm[:, [0, 2, 1, 3]]
        cells = np.concatenate([q[None] + off, q[None] + off + nn], axis=2)  # (nl, nc, 8)
    else:
        a, b, c = np.sort(dm, axis=1).T
        a, b, c = (t[None, :] + off[:, :, 0] for t in (a, b, c))
        A, B, Cc = a + nn, b + nn, c + nn
        # Sorted a < b < c and bottom < top: the three prism faces are cut along a-B, a-C, b-C.
        cells = np.stack([np.stack([a, b, c, Cc], -1), np.stack([a, b, B, Cc], -1),
                          np.stack([a, A, B, Cc], -1)], axis=2)  # (nl, nc, 3, 4)
        # Sorting lost the orientation: swap two vertices where the tetrahedron is left-handed.
        Xs = np.column_stack([xz[:, 0], xz[:, 1]])
        def signed(t):  # 6 x signed volume in (x, y, z), nodes k * nn + i
            P = np.stack([np.column_stack([Xs[v % nn, 0], ys[v // nn], Xs[v % nn, 1]]) for v in
                          (t[..., 0].ravel(), t[..., 1].ravel(), t[..., 2].ravel(), t[..., 3].ravel())])
            return np.einsum("ij,ij->i", np.cross(P[1] - P[0], P[2] - P[0]), P[3] - P[0]).reshape(t.shape[:-1])
        flip = signed(cells) < 0
        cells[flip] = cells[flip][:, [0, 1, 3, 2]]
    sec_cell = np.broadcast_to(np.arange(nc), (nl, nc))[keep]
    cells = cells[keep]
    if nv == 3:
        cells = cells.reshape(-1, 4)
        sec_cell = np.repeat(sec_cell, 3)
    X = np.empty((nl + 1, nn, 3))
    X[..., 0] = xz[:, 0]
    X[..., 1] = ys[:, None]
    X[..., 2] = xz[:, 1]
    X = X.reshape(-1, 3)
    shape = cells.shape
    used, inv = np.unique(cells.ravel(), return_inverse=True)
    cells = inv.reshape(shape).astype(np.int64)
    return cells, X[used], sec_cell
