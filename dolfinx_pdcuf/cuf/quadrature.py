"""Quadrature on a meshed cross-section: over cells, over a patch of cells, along a segment.

* :func:`cell_quadrature`: basix Gauss points on every section cell (exact for polynomials of
  the given degree on straight-sided cells); the Taylor expansion's section integrals and the
  joints' mortar integrals use it.
* :func:`patch_quadrature`: points and weights over the part of the section inside a
  rectangle (cells clipped by Sutherland-Hodgman, then triangle Gauss rules): consistent
  loads on end-face patches.
* :func:`line_quadrature`: Gauss points along a segment of the section, cell by cell:
  lateral line loads.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from dolfinx_pdcuf.errors import InputError

if TYPE_CHECKING:  # pragma: no cover
    from dolfinx_pdcuf.cuf.section import CrossSection
    from dolfinx_pdcuf.cuf.shapes import Rect


# --------------------------------------------------------------------------- quadrature on parts
def _clip_polygon(poly: npt.NDArray[np.float64], r: Rect) -> npt.NDArray[np.float64]:
    """Sutherland-Hodgman clip of a convex polygon (k, 2) by an axis-aligned rectangle."""
    out = poly
    for axis, bound, keep_below in ((0, r.x0, False), (0, r.x1, True), (1, r.z0, False), (1, r.z1, True)):
        if out.shape[0] == 0:
            break
        inside = out[:, axis] <= bound if keep_below else out[:, axis] >= bound
        res = []
        k = out.shape[0]
        for i in range(k):
            a, b = out[i], out[(i + 1) % k]
            ia, ib = inside[i], inside[(i + 1) % k]
            if ia:
                res.append(a)
            if ia != ib:
                t = (bound - a[axis]) / (b[axis] - a[axis])
                res.append(a + t * (b - a))
        out = np.array(res).reshape(-1, 2)
    return out


def patch_quadrature(
    section: CrossSection, patch: Rect | None, cells: npt.NDArray[np.int32] | None = None, degree: int = 8,
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Quadrature points and weights on (patch intersected with the section cells).

    Each cell is clipped by the patch and the clipped convex polygon is integrated with a
    triangle rule of the given degree, so integrals of functions that are polynomial on
    each cell are exact whether or not the mesh conforms to the patch. The loop runs over
    the cells the patch overlaps (a load set-up, not a hot path).

    Returns:
        points (n, 2) and weights (n,).
    """
    import basix

    verts = section.cell_vertices()
    ids = np.arange(section.num_cells) if cells is None else np.asarray(cells)
    if patch is not None:
        lo, hi = verts[ids].min(axis=1), verts[ids].max(axis=1)
        ov = (lo[:, 0] < patch.x1) & (hi[:, 0] > patch.x0) & (lo[:, 1] < patch.z1) & (hi[:, 1] > patch.z0)
        ids = ids[ov]
    qp, qw = basix.make_quadrature(basix.CellType.triangle, degree)
    pts, wts = [], []
    for c in ids:
        poly = verts[c] if patch is None else _clip_polygon(verts[c], patch)
        if poly.shape[0] < 3:
            continue
        a = poly[0]
        for j in range(1, poly.shape[0] - 1):
            b, d = poly[j], poly[j + 1]
            J = np.column_stack([b - a, d - a])
            det = abs(np.linalg.det(J))
            if det <= 0:
                continue
            pts.append(a + qp @ J.T)
            wts.append(qw * det)
    if not pts:
        return np.zeros((0, 2)), np.zeros(0)
    return np.vstack(pts), np.concatenate(wts)


def cell_quadrature(
    section: CrossSection, degree: int, cells: npt.NDArray[np.int32] | None = None,
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Gauss points and weights on every cell, vectorised: exact for polynomials of ``degree``
    in the physical coordinates on straight-sided cells (affine triangles, parallelograms).

    The reference rule (basix: Gauss-Jacobi on triangles, tensor Gauss-Legendre on
    quadrilaterals) is mapped by the mesh's own coordinate element, x(X) = sum_k phi_k(X) x_k,
    with weights w |det dx/dX|.

    Args:
        section: the meshed section.
        degree: polynomial degree integrated exactly.
        cells: the cells (default all).

    Returns:
        points (nc, nq, 2) and weights (nc, nq).
    """
    import basix

    if degree < 0:
        raise InputError(f"cell_quadrature: degree={degree} must be >= 0.")
    g = section.mesh.geometry
    cmap = g.cmaps[0]
    ctype = basix.CellType.triangle if section.cell_type == "triangle" else basix.CellType.quadrilateral
    celt = basix.create_element(basix.ElementFamily.P, ctype, cmap.degree, basix.LagrangeVariant(cmap.variant))
    X, w = basix.make_quadrature(ctype, max(int(degree), 1))
    ids = np.arange(section.num_cells) if cells is None else np.asarray(cells)
    xg = g.x[:, :2][g.dofmaps[0][ids]]  # (nc, nk, 2)
    tab = celt.tabulate(1, X)[:, :, :, 0]  # (3, nq, nk)
    pts = np.einsum("qk,ckj->cqj", tab[0], xg)
    J = np.einsum("dqk,ckj->cqjd", tab[1:], xg)  # J[c, q, j, d] = dx_j / dX_d
    detJ = np.abs(J[..., 0, 0] * J[..., 1, 1] - J[..., 0, 1] * J[..., 1, 0])
    return pts, w[None, :] * detJ


def line_quadrature(
    section: CrossSection, p0: npt.ArrayLike, p1: npt.ArrayLike, degree: int = 8,
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Gauss points and weights on the straight segment p0-p1, split where it crosses cell edges.

    Exact for functions polynomial on each cell (up to ``degree``) along the segment.
    """
    a, b = np.asarray(p0, dtype=float), np.asarray(p1, dtype=float)
    d = b - a
    L = float(np.linalg.norm(d))
    if L <= 0:
        raise InputError(f"line_quadrature: the segment from {tuple(a)} to {tuple(b)} has zero length.")
    v = section.cell_vertices()
    e0 = v.reshape(-1, 2)
    e1 = np.roll(v, -1, axis=1).reshape(-1, 2)
    # intersection parameters t on the segment with every cell edge
    r = e1 - e0
    den = d[0] * r[:, 1] - d[1] * r[:, 0]
    w = e0 - a
    ok = np.abs(den) > 1e-14 * L * np.linalg.norm(r, axis=1)
    t = np.where(ok, (w[:, 0] * r[:, 1] - w[:, 1] * r[:, 0]) / np.where(ok, den, 1.0), -1.0)
    s = np.where(ok, (w[:, 0] * d[1] - w[:, 1] * d[0]) / np.where(ok, den, 1.0), -1.0)
    hit = ok & (s >= -1e-12) & (s <= 1 + 1e-12) & (t > 0) & (t < 1)
    # vertices lying on the segment (edges collinear with it)
    tv = ((e0 - a) @ d) / L**2
    dist = np.abs((e0[:, 0] - a[0]) * d[1] - (e0[:, 1] - a[1]) * d[0]) / L
    onv = (dist < 1e-10 * section.size) & (tv > 0) & (tv < 1)
    ts = np.unique(np.round(np.concatenate([[0.0, 1.0], t[hit], tv[onv]]), 12))
    xg, wg = np.polynomial.legendre.leggauss(max(1, (degree + 2) // 2))
    lo, hi = ts[:-1], ts[1:]
    tq = (0.5 * (lo[:, None] + hi[:, None]) + 0.5 * (hi - lo)[:, None] * xg[None, :]).ravel()
    wq = (0.5 * (hi - lo)[:, None] * wg[None, :]).ravel() * L
    return a[None, :] + tq[:, None] * d[None, :], wq
