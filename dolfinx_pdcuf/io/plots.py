"""Figures (matplotlib, Agg backend, PNG): lines, section contours, deformed shapes, trade-offs.

Every function draws one figure, saves it as a PNG and returns the path. Figures are
made as :class:`matplotlib.figure.Figure` objects rendered by the Agg canvas, without
pyplot: no window opens, no global backend is switched and nothing stays in memory. Solutions are
used through their evaluation methods only (``displacement(points)``, ``stress(points)``
of :class:`~dolfinx_pdcuf.cuf.beam_model.BeamSolution` or
:class:`~dolfinx_pdcuf.solid.SolidSolution`), PD data as plain arrays, so pure FE,
coupled and reference solutions go into the same plot.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from matplotlib.figure import Figure

from dolfinx_pdcuf.errors import InputError

__all__ = [
    "STRESS_COMPONENTS",
    "pareto_front",
    "plot_deformed",
    "plot_displacement_along_line",
    "plot_pareto",
    "plot_section_stress",
]

#: Voigt index of each stress component name (the package order [xx, yy, zz, yz, xz, xy]).
STRESS_COMPONENTS = {"xx": 0, "yy": 1, "zz": 2, "yz": 3, "xz": 4, "xy": 5, "zy": 3, "zx": 4, "yx": 5}
_AXES = {"x": 0, "y": 1, "z": 2}

Field = Callable[[npt.NDArray[np.float64]], npt.NDArray[np.float64]]


def _save(fig, path: str | os.PathLike, dpi: int) -> Path:
    p = Path(path)
    if p.suffix.lower() != ".png":
        raise InputError(f"plots: path {str(p)!r} must end in .png.")
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(p, dpi=dpi, bbox_inches="tight")  # a bare Figure renders with Agg
    return p


def _displacement_fn(src: Any) -> Field:
    if hasattr(src, "displacement"):
        return src.displacement
    if callable(src):
        return src
    raise InputError(f"expected a solution with displacement(points) or a callable, got {type(src).__name__}.")


# --------------------------------------------------------------------- lines
def plot_displacement_along_line(
    path: str | os.PathLike,
    curves: Mapping[str, Any],
    p0: npt.ArrayLike,
    p1: npt.ArrayLike,
    component: str = "z",
    n: int = 201,
    abscissa: str | None = None,
    markers: Mapping[str, tuple[npt.ArrayLike, npt.ArrayLike]] | None = None,
    title: str | None = None,
    ylabel: str | None = None,
    dpi: int = 150,
) -> Path:
    """Displacement component along the segment p0-p1, one curve per solution.

    Args:
        path: the PNG.
        curves: label -> a solution with ``displacement(points)`` or a callable
            ``(n, 3) -> (n, 3)``; sampled at ``n`` points of the segment (e.g. pure FE vs
            coupled vs 3D solid).
        p0: first end of the line (x, y, z).
        p1: second end of the line (x, y, z).
        component: "x", "y" or "z".
        n: samples per curve.
        abscissa: "x", "y" or "z" to plot against that coordinate (default: the one that
            varies most along the line).
        markers: label -> (points (m, 3), displacements (m, 3)) drawn as markers, e.g. PD
            particles near the line; plotted against the same abscissa.
        title: plot title (default none).
        ylabel: y-axis label (default ``u_<component>``).
        dpi: resolution of the PNG.

    Returns:
        The path.
    """
    a, b = np.asarray(p0, dtype=float), np.asarray(p1, dtype=float)
    if a.shape != (3,) or b.shape != (3,):
        raise InputError(f"plot_displacement_along_line: p0, p1 must be 3 coordinates, got {a}, {b}.")
    if component not in _AXES:
        raise InputError(f"plot_displacement_along_line: component = {component!r}, expected 'x', 'y' or 'z'.")
    c = _AXES[component]
    ax_i = _AXES[abscissa] if abscissa is not None else int(np.argmax(np.abs(b - a)))
    t = np.linspace(0.0, 1.0, int(n))[:, None]
    P = a + t * (b - a)
    fig = Figure(figsize=(7, 4))
    ax = fig.subplots()
    for label, src in curves.items():
        u = np.asarray(_displacement_fn(src)(P))
        ax.plot(P[:, ax_i], u[:, c], label=label)
    for label, (X, U) in (markers or {}).items():
        X, U = np.asarray(X, dtype=float), np.asarray(U, dtype=float)
        order = np.argsort(X[:, ax_i])
        ax.plot(X[order, ax_i], U[order, c], "o", ms=3, label=label)
    ax.set_xlabel("xyz"[ax_i])
    ax.set_ylabel(ylabel or f"u_{component}")
    ax.grid(True, alpha=0.3)
    if curves or markers:
        ax.legend()
    if title:
        ax.set_title(title)
    return _save(fig, path, dpi)


# --------------------------------------------------------------------- section contours
def _cell_samples(section, cells: npt.NDArray[np.int32], k: int, shrink: float
                  ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64]]:
    """Sample points (m, 2) inside the given cells and their triangles (per-cell patches).

    Points sit a relative ``shrink`` inside each cell, so every cell is evaluated with its
    own field (stresses jump between cells and materials) and no sample is ambiguous.
    """
    V = section.cell_vertices()[cells]  # (nc, nv, 2), counter-clockwise
    nc, nv = V.shape[0], V.shape[1]
    s = shrink + (1.0 - 2.0 * shrink) * np.linspace(0.0, 1.0, k + 1)
    if nv == 4:
        r, q = np.meshgrid(s, s, indexing="ij")  # bilinear map of the counter-clockwise quad
        r, q = r.ravel(), q.ravel()
        w = np.stack([(1 - r) * (1 - q), r * (1 - q), r * q, (1 - r) * q], axis=1)  # (np, 4)
        idx = np.arange((k + 1) ** 2).reshape(k + 1, k + 1)
        a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
        tri = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    else:
        ii, jj = np.meshgrid(np.arange(k + 1), np.arange(k + 1), indexing="ij")
        keep = ii + jj <= k
        ii, jj = ii[keep], jj[keep]
        lam1, lam2 = ii / k, jj / k
        lam0 = 1.0 - lam1 - lam2
        cen = 1.0 / 3.0
        w = np.stack([lam0, lam1, lam2], axis=1)
        w = (1.0 - 3.0 * shrink) * w + 3.0 * shrink * cen  # pull towards the centroid
        lut = -np.ones((k + 1, k + 1), dtype=np.int64)
        lut[ii, jj] = np.arange(ii.size)
        tris = []
        for i in range(k):
            for j in range(k - i):
                tris.append([lut[i, j], lut[i + 1, j], lut[i, j + 1]])
                if i + j + 1 < k:
                    tris.append([lut[i + 1, j], lut[i + 1, j + 1], lut[i, j + 1]])
        tri = np.asarray(tris, dtype=np.int64)
    npc = w.shape[0]
    pts = np.einsum("pv,cvd->cpd", w, V).reshape(-1, 2)
    tri_all = (tri[None, :, :] + (np.arange(nc) * npc)[:, None, None]).reshape(-1, 3)
    return pts, tri_all


def plot_section_stress(
    path: str | os.PathLike,
    solution: Any,
    y: float,
    component: str = "yy",
    beam: Any = None,
    section: Any = None,
    samples_per_cell: int = 6,
    levels: int = 21,
    cmap: str = "RdBu_r",
    title: str | None = None,
    dpi: int = 150,
) -> Path:
    """Filled contours of one stress component over the cross-section at axial position y.

    The section cells in use at y (holes of that segment left out) are sampled on a small
    grid each and the stress is evaluated with ``solution.stress`` (cell by cell, so
    jumps between cells and materials show).

    Args:
        path: the PNG.
        solution: a :class:`BeamSolution` (or anything with ``stress(points)`` and, unless
            ``beam`` is given, ``model.beams_at(y)``).
        y: axial position.
        component: "xx", "yy", "zz", "yz", "xz", "xy", or "von_mises".
        beam: the :class:`Beam` whose section is drawn (default the first beam at y).
        section: draw this :class:`CrossSection` (all its cells) instead, e.g. for a
            :class:`~dolfinx_pdcuf.solid.SolidSolution` (whose ``model.section`` is the default
            when the solution has no beams).
        samples_per_cell: sample intervals per cell side.
        levels: number of contour levels.
        cmap: matplotlib colour map.
        title: plot title (default names the component and y).
        dpi: resolution of the PNG.

    Returns:
        The path.
    """
    import matplotlib.tri as mtri

    from dolfinx_pdcuf.materials import von_mises

    if component != "von_mises" and component not in STRESS_COMPONENTS:
        raise InputError(f"plot_section_stress: component = {component!r}, expected one of "
                         f"{sorted(set(STRESS_COMPONENTS) - {'zy', 'zx', 'yx'})} or 'von_mises'.")
    if section is None and beam is None and not hasattr(solution.model, "beams_at"):
        section = solution.model.section
    if section is not None:
        sec, cells = section, np.arange(section.num_cells, dtype=np.int32)
    else:
        b = beam if beam is not None else solution.model.beams_at(y)[0]
        sec, cells = b.section, b.segment_cells(b.segment_at(y))
    xz, tri = _cell_samples(sec, np.asarray(cells), int(samples_per_cell), 1e-6)
    P = np.column_stack([xz[:, 0], np.full(xz.shape[0], float(y)), xz[:, 1]])
    sig = np.asarray(solution.stress(P))
    val = von_mises(sig) if component == "von_mises" else sig[:, STRESS_COMPONENTS[component]]
    fig = Figure(figsize=(6, 5))
    ax = fig.subplots()
    T = mtri.Triangulation(xz[:, 0], xz[:, 1], tri)
    lo, hi = float(val.min()), float(val.max())
    if hi - lo <= 1e-14 * max(abs(lo), abs(hi), 1e-300):
        hi = lo + max(abs(lo), 1.0) * 1e-6
    cs = ax.tricontourf(T, val, levels=np.linspace(lo, hi, int(levels)), cmap=cmap)
    fig.colorbar(cs, ax=ax, label=f"sigma_{component}" if component != "von_mises" else "von Mises")
    ax.set_aspect("equal")
    ax.set_xlabel("x")
    ax.set_ylabel("z")
    ax.set_title(title or f"sigma_{component} at y = {y:g}")
    return _save(fig, path, dpi)


# --------------------------------------------------------------------- deformed shape
def _boundary_edges(section, cells: npt.NDArray[np.int32]) -> npt.NDArray[np.float64]:
    """(ne, 2, 2) outer edges (x, z) of the union of the given cells."""
    V = section.cell_vertices()[cells]  # (nc, nv, 2)
    nv = V.shape[1]
    g = section.mesh.geometry
    dm = np.asarray(g.dofmaps[0])[:, :nv]
    if section.cell_type == "quadrilateral":
        dm = dm[:, [0, 1, 3, 2]]
    dm = dm[cells]
    e = np.stack([dm, np.roll(dm, -1, axis=1)], axis=2).reshape(-1, 2)
    key = np.sort(e, axis=1)
    _, inv, cnt = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    outer = cnt[inv.ravel()] == 1
    return np.stack([V.reshape(-1, 2), np.roll(V, -1, axis=1).reshape(-1, 2)], axis=1)[outer]


def plot_deformed(
    path: str | os.PathLike,
    beam_solution: Any = None,
    particles: tuple[npt.ArrayLike, npt.ArrayLike] | None = None,
    scale: float | None = None,
    n_axial: int = 40,
    undeformed: bool = True,
    title: str | None = None,
    elev: float = 20.0,
    azim: float = -60.0,
    particle_size: float = 2.0,
    dpi: int = 150,
) -> Path:
    """3D view of the deformed structure: the beams' surfaces as wireframes and the PD particles.

    Each beam segment is drawn by its section outline (outer edges of the cells in use) at
    the segment ends and the element ends, and by axial lines through the outline
    vertices sampled at ``n_axial`` points, all displaced by ``scale * u``.

    Args:
        path: the PNG.
        beam_solution: a :class:`BeamSolution` (or None for particles only).
        particles: (x (N, 3), u (N, 3)) of the PD particles.
        scale: displacement magnification (default: the largest displacement drawn as 10 %
            of the structure's size).
        n_axial: samples along each axial line.
        undeformed: also draw the undeformed outlines (grey).
        title: text (default says the scale).
        elev: elevation angle of the view (degrees).
        azim: azimuth angle of the view (degrees).
        particle_size: marker size of the PD particles.
        dpi: resolution of the PNG.

    Returns:
        The path.
    """
    lines: list[npt.NDArray[np.float64]] = []  # (m, 3) undeformed points of each polyline
    disp: list[npt.NDArray[np.float64]] = []
    if beam_solution is not None:
        for b in beam_solution.model.beams:
            ends = np.asarray(b.axial.ends)
            length = float(ends[-1] - ends[0])
            blines = []
            for k, seg in enumerate(b.segments):
                E = _boundary_edges(b.section, b.segment_cells(k))
                tol = 1e-12 * length
                ys = ends[(ends >= seg.y0 - tol) & (ends <= seg.y1 + tol)]
                for yv in ys:  # outlines: each edge a 2-point polyline
                    blines += [(np.column_stack([e[:, 0], [yv, yv], e[:, 1]]), k) for e in E]
                verts = np.unique(E.reshape(-1, 2), axis=0)
                yy = np.linspace(seg.y0, seg.y1, int(n_axial))
                blines += [(np.column_stack([np.full(yy.size, v[0]), yy, np.full(yy.size, v[1])]), k)
                           for v in verts]
            if not blines:
                continue
            # A point on a segment's upper end is evaluated by the beam in the next segment,
            # which may lack that cell (a hole): evaluate it 1e-9 L inside its own segment.
            P = np.concatenate([L for L, _ in blines])
            top = np.concatenate([np.full(len(L), b.segments[k].y1) for L, k in blines])
            inner = (P[:, 1] >= top - 1e-12 * length) & (top < ends[-1] - 1e-12 * length)
            Q = P.copy()
            Q[inner, 1] -= 1e-9 * length
            U = (b.point_operator(Q) @ beam_solution.beam_dofs(b)).reshape(-1, 3)
            offs = np.cumsum([0] + [len(L) for L, _ in blines])
            lines += [L for L, _ in blines]
            disp += [U[offs[i]:offs[i + 1]] for i in range(len(blines))]
    X = U_p = None
    if particles is not None:
        X, U_p = np.asarray(particles[0], dtype=float), np.asarray(particles[1], dtype=float)
        if X.shape != U_p.shape or X.ndim != 2 or X.shape[1] != 3:
            raise InputError(
                f"plot_deformed: particles must be (x, u) of equal shape (N, 3), got {X.shape}, {U_p.shape}.")
    pts = [L for L in lines] + ([X] if X is not None else [])
    if not pts:
        raise InputError("plot_deformed: nothing to draw; give beam_solution and/or particles.")
    allx = np.concatenate(pts)
    size = float(np.max(allx.max(axis=0) - allx.min(axis=0)))
    umax = max([float(np.abs(d).max()) for d in disp] + ([float(np.abs(U_p).max())] if U_p is not None else [0.0]))
    if scale is None:
        scale = 0.1 * size / umax if umax > 0 else 1.0
    from mpl_toolkits.mplot3d.art3d import (
        Line3DCollection,  # also registers the 3d projection
    )

    fig = Figure(figsize=(8, 6))
    ax = fig.add_subplot(projection="3d")
    if lines:  # one collection per style: thousands of outline edges stay cheap
        if undeformed:
            ax.add_collection3d(Line3DCollection(lines, colors="0.75", linewidths=0.5))
        ax.add_collection3d(Line3DCollection([L + scale * D for L, D in zip(lines, disp)],
                                             colors="C0", linewidths=0.8))
    if X is not None:
        Q = X + scale * U_p
        ax.scatter(Q[:, 0], Q[:, 1], Q[:, 2], s=particle_size, color="C3", depthshade=False, label="PD particles")
        ax.legend(loc="upper left")
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_zlabel("z")
    drawn = [allx] + [L + scale * D for L, D in zip(lines, disp)]
    if X is not None:
        drawn.append(X + scale * U_p)
    allq = np.concatenate(drawn)
    lo, hi = allq.min(axis=0), allq.max(axis=0)
    pad = 0.02 * size
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_zlim(lo[2] - pad, hi[2] + pad)
    ax.set_box_aspect(np.maximum(hi - lo, 0.05 * size))
    ax.view_init(elev=elev, azim=azim)
    ax.set_title(title or f"deformed shape (displacements x {scale:.3g})")
    return _save(fig, path, dpi)


# --------------------------------------------------------------------- trade-offs
def pareto_front(cost: npt.ArrayLike, error: npt.ArrayLike) -> npt.NDArray[np.int64]:
    """Indices of the non-dominated points (no other point is both cheaper and more accurate),
    sorted by cost.
    """
    c, e = np.asarray(cost, dtype=float), np.asarray(error, dtype=float)
    order = np.lexsort((e, c))
    best = np.inf
    front = []
    for i in order:
        if e[i] < best:
            front.append(i)
            best = e[i]
    return np.asarray(front, dtype=np.int64)


def plot_pareto(
    path: str | os.PathLike,
    cost: npt.ArrayLike,
    error: npt.ArrayLike,
    labels: Sequence[str] | None = None,
    groups: Sequence[str] | None = None,
    front: bool = True,
    xlabel: str = "wall time [s]",
    ylabel: str = "relative error",
    title: str | None = None,
    dpi: int = 150,
) -> Path:
    """Accuracy vs cost: error against time (or dofs, memory) on log axes, points labelled.

    Args:
        path: the PNG.
        cost: (n,) positive costs (x axis).
        error: (n,) positive errors (y axis).
        labels: (n,) text next to each point (e.g. "TE8 / dx=2").
        groups: (n,) series names; each series gets its colour and legend entry.
        front: draw the Pareto front (non-dominated points) as a line.
        xlabel: x-axis label.
        ylabel: y-axis label.
        title: plot title (default none).
        dpi: resolution of the PNG.

    Returns:
        The path.
    """
    c, e = np.asarray(cost, dtype=float).ravel(), np.asarray(error, dtype=float).ravel()
    if c.shape != e.shape or c.size == 0:
        raise InputError(f"plot_pareto: cost and error must be non-empty and of equal length, got {c.size}, {e.size}.")
    if np.any(c <= 0) or np.any(e <= 0) or not (np.all(np.isfinite(c)) and np.all(np.isfinite(e))):
        raise InputError("plot_pareto: costs and errors must be positive and finite (log axes).")
    for what, seq in (("labels", labels), ("groups", groups)):
        if seq is not None and len(seq) != c.size:
            raise InputError(f"plot_pareto: {what} has {len(seq)} entries, expected {c.size}.")
    fig = Figure(figsize=(7, 5))
    ax = fig.subplots()
    g = np.asarray(groups if groups is not None else [""] * c.size, dtype=object)
    for i, name in enumerate(dict.fromkeys(g)):
        sel = g == name
        ax.scatter(c[sel], e[sel], color=f"C{i % 10}", label=name or None, zorder=3)
    if labels is not None:
        for ci, ei, t in zip(c, e, labels):
            ax.annotate(str(t), (ci, ei), textcoords="offset points", xytext=(4, 4), fontsize=8)
    if front and c.size > 1:
        f = pareto_front(c, e)
        ax.plot(c[f], e[f], "k--", lw=1, label="Pareto front", zorder=2)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(True, which="both", alpha=0.3)
    if groups is not None or (front and c.size > 1):
        ax.legend()
    if title:
        ax.set_title(title)
    return _save(fig, path, dpi)
