"""Quantities of interest of the benchmark scenes, measured on PD particle fields.

Scene S1 (docs/scenes.md): the Poisson ratio in the PD zone of the bar and the interface
distortion ("kink").
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from dolfinx_pdcuf.errors import InputError

__all__ = ["layer_nearest", "layer_profile", "measured_nu", "kink", "uniform_deviation"]


def layer_nearest(x: npt.NDArray[np.float64], y: float, tol: float = 1e-9) -> npt.NDArray[np.int64]:
    """Indices of the particle layer (constant y) nearest to ``y``."""
    ys = x[:, 1]
    y_near = ys[np.argmin(np.abs(ys - y))]
    return np.flatnonzero(np.abs(ys - y_near) <= tol * max(1.0, abs(y_near)))


def layer_profile(x: npt.NDArray[np.float64], u: npt.NDArray[np.float64]
                  ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Layer positions y_l and the section-averaged u_y of each particle layer."""
    ys = np.unique(np.round(x[:, 1], 9))
    inv = np.searchsorted(ys, np.round(x[:, 1], 9))
    uy = np.bincount(inv, weights=u[:, 1]) / np.bincount(inv)
    return ys, uy


def measured_nu(x: npt.NDArray[np.float64], u: npt.NDArray[np.float64],
                y_a: float = 45.0, y_b: float = 55.0, y_mid: float = 50.0) -> float:
    """The Poisson ratio nu = -eps_xx / eps_yy as scene S1 (docs/scenes.md) defines it.

    eps_yy from the section-averaged u_y of the layers nearest y_a and y_b; eps_xx from the
    u_x of the outermost particles (x min, x max) of the layer nearest y_mid, averaged over z.
    """
    la, lb, lm = layer_nearest(x, y_a), layer_nearest(x, y_b), layer_nearest(x, y_mid)
    eyy = (u[lb, 1].mean() - u[la, 1].mean()) / (x[lb[0], 1] - x[la[0], 1])
    if eyy == 0:
        raise InputError("measured_nu: no axial strain between the layers (an unloaded zone?).")
    xs = x[lm, 0]
    lo, hi = lm[np.abs(xs - xs.min()) < 1e-9], lm[np.abs(xs - xs.max()) < 1e-9]
    exx = (u[hi, 0].mean() - u[lo, 0].mean()) / (x[hi[0], 0] - x[lo[0], 0])
    return float(-exx / eyy)


def kink(x: npt.NDArray[np.float64], u: npt.NDArray[np.float64], y_last_tied: float,
         y_mid: float, side: int = +1) -> float:
    """Axial strain between the last tied and the first free particle layer over the mid-zone strain.

    Args:
        x: particle positions (N, 3).
        u: particle displacements (N, 3).
        y_last_tied: y of the last tied layer.
        y_mid: y of the zone's middle (the reference strain).
        side: +1 if the free layers lie at larger y than the tied ones, -1 otherwise.
    """
    ys, uy = layer_profile(x, u)
    e = np.diff(uy) / np.diff(ys)
    ym = 0.5 * (ys[1:] + ys[:-1])
    i = np.argmin(np.abs(ys - y_last_tied))
    j = i if side > 0 else i - 1
    return float(e[j] / e[np.argmin(np.abs(ym - y_mid))])


def uniform_deviation(x: npt.NDArray[np.float64], u: npt.NDArray[np.float64], y_lo: float, y_hi: float,
                      core: float = 0.5) -> float:
    """Largest deviation of the layer-averaged u_y from the zone's own uniform field.

    The uniform field u_y = a + b y is fitted (least squares) to the layers in the middle
    ``core`` fraction of [y_lo, y_hi], away from both interfaces; the deviation of every
    layer in [y_lo, y_hi] from it is divided by b (y_hi - y_lo), the zone's elongation.
    0 for a zone that stretches uniformly up to its interfaces.
    """
    ys, uy = layer_profile(x, u)
    span = y_hi - y_lo
    mid = 0.5 * (y_lo + y_hi)
    sel = np.abs(ys - mid) <= 0.5 * core * span + 1e-9
    if sel.sum() < 2:
        raise InputError("uniform_deviation: fewer than two particle layers in the middle of the zone.")
    b, a = np.polyfit(ys[sel], uy[sel], 1)
    zone = (ys >= y_lo - 1e-9) & (ys <= y_hi + 1e-9)
    return float(np.abs(uy[zone] - (a + b * ys[zone])).max() / abs(b * span))
