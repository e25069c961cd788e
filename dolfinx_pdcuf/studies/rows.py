"""Measuring models side by side: one row per solved scene, tables, errors against a reference.

The thin-walled benchmark demos (BENCHMARKS.md S2, S3) compare, for every kinematics, the
pure-FE model, the coupled FE-PD model and the 3D solid; these helpers make the rows
(dofs per block, quantities of interest, wall time, peak memory) and print them.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from dolfinx_pdcuf.progress import peak_memory_mb
from dolfinx_pdcuf.scene.builder import build
from dolfinx_pdcuf.scene.types import Scene

__all__ = ["add_errors", "format_table", "peak_rss_gb", "relative_change", "scene_row"]


def peak_rss_gb() -> float:
    """Peak resident memory of this process so far, in GB."""
    return peak_memory_mb() / 1024.0


def scene_row(
    label: str,
    scene: Scene,
    displacement_points: npt.ArrayLike,
    stress_points: npt.ArrayLike | None = None,
    route: str = "auto",
    keep: bool = False,
) -> dict[str, Any]:
    """Build and solve a scene; return its row: dofs, -u_z at the points, sigma_yy, time, memory.

    Args:
        label: the row's model name.
        scene: the scene.
        displacement_points: (n, 3) points where -u_z is reported (keys "-uz(0)", ...).
        stress_points: (m, 3) points where sigma_yy is reported ("syy(0)", ...).
        route: solver route of :meth:`~dolfinx_pdcuf.scene.builder.SceneModel.solve`.
        keep: keep the solution object under "_solution" (for plots; not serialisable).
    """
    t0 = time.perf_counter()
    model = build(scene)
    t1 = time.perf_counter()
    sol = model.solve(route=route)
    t2 = time.perf_counter()
    P = np.atleast_2d(np.asarray(displacement_points, dtype=float))
    u = sol.fe.displacement(P)
    row: dict[str, Any] = {"model": label, "fe_dofs": model.fe_dofs, "pd_dofs": model.pd_dofs}
    for k in range(P.shape[0]):
        row[f"-uz({k})"] = float(-u[k, 2])
    if stress_points is not None:
        S = np.atleast_2d(np.asarray(stress_points, dtype=float))
        sig = sol.fe.stress(S)
        for k in range(S.shape[0]):
            row[f"syy({k})"] = float(sig[k, 1])
    row.update(time_build_s=t1 - t0, time_solve_s=t2 - t1, time_s=t2 - t0, peak_rss_gb=peak_rss_gb())
    if sol.hybrid is not None:
        row["route"] = sol.hybrid.info.method
        row["iterations"] = sol.hybrid.info.solve.iterations if sol.hybrid.info.solve else 0
    if keep:
        row["_solution"] = sol
    return row


def add_errors(rows: Sequence[dict[str, Any]], reference: dict[str, Any], keys: Sequence[str]) -> None:
    """Add ``err%(<key>)`` = 100 (row - reference) / reference to every row, in place."""
    for r in rows:
        for k in keys:
            r[f"err%({k})"] = 100.0 * (r[k] - reference[k]) / reference[k]


def format_table(rows: Sequence[dict[str, Any]], columns: Sequence[tuple[str, str, str]]) -> str:
    """Aligned text table.

    Args:
        rows: the records.
        columns: (key, header, format) per column, e.g. ("fe_dofs", "FE dofs", "d").
    """
    cells = [[h for _, h, _ in columns]]
    for r in rows:
        line = []
        for key, _, fmt in columns:
            v = r.get(key)
            line.append("-" if v is None else format(v, fmt))
        cells.append(line)
    widths = [max(len(c[i]) for c in cells) for i in range(len(columns))]
    return "\n".join(" ".join(c.rjust(w) for c, w in zip(line, widths)) for line in cells)


def relative_change(a: float, b: float) -> float:
    """100 (a - b) / b."""
    return 100.0 * (a - b) / b

