"""Corrections of the bond-based micro-modulus: bulk modulus, isotropy and free surfaces.

Two levels:

- Lattice level, the same for every bond of a given offset o (they act on the stencil):
  the partial-volume factor beta (:mod:`.bonds`), the isotropic shell weights
  (:func:`.lattice.isotropic_shell_weights`) and a scalar modulus correction, either of the
  bulk modulus (:func:`bulk_modulus_factor`) or of the uniaxial-strain modulus C11
  (:func:`uniaxial_strain_factor`). On the cubic lattice of small m the two cannot both be
  exact unless the shell weights make it isotropic. Their product is :func:`offset_weights`.
- Particle level, near free surfaces (the "skin" effect: a particle there misses part of
  its horizon and is too soft). Le & Bobaru, "Surface corrections for peridynamic models in
  elasticity and fracture", Comput. Mech. 61 (2018) 499-518, review them; two are provided:

  * ``"volume"`` (volume method): lambda_i = V_bulk / V_i, the ratio of the discrete
    horizon volume of a bulk particle, sum_o beta_o dx^3, to the volume of the neighbours
    particle i actually has; bond factor G_ij = (lambda_i + lambda_j) / 2.
  * ``"energy"`` (energy method, Madenci & Oterkus, Peridynamic Theory and Its
    Applications, Springer 2014, sec. 4.2): for each axis d the strain energy density of
    particle i under a uniaxial strain along d, compared with the bulk value, gives
    S_i^d = W_bulk^d / W_i^d (in the linear model W_i^d is proportional to
    sum_j w_j o_d^4 / |o|^3); with g_d = (S_i^d + S_j^d) / 2 and n = xi / |xi| the bond factor
    is G_ij = (sum_d (n_d / g_d)^2)^(-1/2) (the ellipsoid interpolation).

  Both give G = 1 for bonds between bulk particles.

Serial.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from dolfinx_pdcuf.errors import InputError
from dolfinx_pdcuf.peridynamics.bonds import Neighbours, partial_volume_factor
from dolfinx_pdcuf.peridynamics.lattice import isotropic_shell_weights

_CHUNK = 1 << 15  # rows per chunk: bounds (chunk, n_off, 3) temporaries to a few tens of MB


BULK_CORRECTIONS: tuple[str, ...] = ("none", "bulk_modulus", "uniaxial_strain")


def normalise_bulk_correction(value: bool | str) -> str:
    """Map ``False``/``True`` to ``"none"``/``"bulk_modulus"`` and check the name."""
    if value is False or value is None:
        return "none"
    if value is True:
        return "bulk_modulus"
    if value not in BULK_CORRECTIONS:
        raise InputError(f"bulk_correction = {value!r}; expected a bool or one of {BULK_CORRECTIONS}.")
    return str(value)


def uniaxial_strain_factor(offsets: npt.NDArray[np.int64], weights: npt.NDArray[np.float64], m: float) -> float:
    """Factor on c that makes the discrete C11 equal the continuum lambda + 2 mu = 1.2 E.

    C11 = 6 E / (pi m^4) sum_o w_o o_x^4 / |o|^3 (:mod:`.lattice`); the uniaxial-strain energy
    density becomes exactly 0.6 E eps^2 and the quadratic patch test u_x = a x^2 gives exactly
    f_x = 2 a (lambda + 2 mu) in the bulk. This is the bulk part of the energy method of Madenci
    & Oterkus (2014), whose reference energy is the continuum one.

    Args:
        offsets: Stencil offsets (n, 3).
        weights: Lattice-level bond factors without the bulk factor.
        m: Horizon in grid spacings.

    Returns:
        kappa = 0.2 pi m^4 / sum_o w_o o_x^4 / |o|^3.
    """
    o = offsets.astype(np.float64)
    n = np.linalg.norm(o, axis=1)
    nz = n > 0
    return 0.2 * np.pi * m**4 / float(np.sum(np.asarray(weights)[nz] * o[nz, 0] ** 4 / n[nz] ** 3))


def bulk_modulus_factor(offsets: npt.NDArray[np.int64], weights: npt.NDArray[np.float64], m: float) -> float:
    """Factor on c that makes the discrete bulk modulus equal the continuum 2E/3.

    The bulk modulus of the lattice is proportional to ``sum_o w_o |o|`` (isotropic stretch:
    W = c s^2 / 4 sum_j w_j |xi_j| V_j), the continuum to ``int_H |xi| dV / dx^4 = pi m^4``
    (Silling & Askari 2005, the derivation of c = 12 E / (pi delta^4)).

    Args:
        offsets: Stencil offsets (n, 3).
        weights: Lattice-level bond factors without the bulk factor.
        m: Horizon in grid spacings.

    Returns:
        kappa = pi m^4 / sum_o w_o |o|.
    """
    s = float(np.sum(np.asarray(weights) * np.linalg.norm(offsets.astype(np.float64), axis=1)))
    return np.pi * m**4 / s


def offset_weights(
    offsets: npt.NDArray[np.int64],
    m: float,
    partial_volume: str = "none",
    *,
    bulk_correction: bool | str = "none",
    isotropic_calibration: bool = False,
    rtol: float = 1e-9,
) -> npt.NDArray[np.float64]:
    """Lattice-level bond factor of each offset: beta x shell weight x bulk factor.

    Args:
        offsets: Stencil offsets (n, 3), zero included.
        m: Horizon in grid spacings.
        partial_volume: ``"none"`` or ``"linear"``.
        bulk_correction: ``"none"``, ``"bulk_modulus"`` (:func:`bulk_modulus_factor`) or
            ``"uniaxial_strain"`` (:func:`uniaxial_strain_factor`); True means "bulk_modulus".
        isotropic_calibration: Multiply by :func:`.lattice.isotropic_shell_weights`.
        rtol: Bond tolerance at |xi| = delta.

    Returns:
        Factors (n,), 0 for the zero offset.
    """
    norm = np.linalg.norm(offsets.astype(np.float64), axis=1)
    nz = norm > 0
    w = np.zeros(offsets.shape[0])
    w[nz] = partial_volume_factor(norm[nz], m, partial_volume, rtol)
    if isotropic_calibration:
        w = w * isotropic_shell_weights(offsets, w, m)
    mode = normalise_bulk_correction(bulk_correction)
    if mode == "bulk_modulus":
        w = w * bulk_modulus_factor(offsets, w, m)
    elif mode == "uniaxial_strain":
        w = w * uniaxial_strain_factor(offsets, w, m)
    return w


def _row_sums(mask: npt.NDArray[np.bool_], vec: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """mask @ vec for a (N, n_off) boolean mask, in chunks to bound the float temporary."""
    out = np.empty(mask.shape[0] if vec.ndim == 1 else (mask.shape[0], vec.shape[1]))
    for s in range(0, mask.shape[0], _CHUNK):  # chunks of rows, vectorised inside
        out[s: s + _CHUNK] = mask[s: s + _CHUNK].astype(np.float64) @ vec
    return out


def surface_factors(
    method: str,
    nbrs: Neighbours,
    beta: npt.NDArray[np.float64],
    weights: npt.NDArray[np.float64],
) -> npt.NDArray[np.float64] | None:
    """Per-particle surface-correction factors.

    Args:
        method: ``"none"``, ``"volume"`` or ``"energy"`` (module docstring).
        nbrs: Neighbour table.
        beta: Partial-volume factor per offset (volume method).
        weights: Lattice-level bond factors per offset (energy method).

    Returns:
        None for ``"none"``; lambda (N,) for ``"volume"``; S (N, 3) for ``"energy"``.
    """
    if method == "none":
        return None
    mask = nbrs.bond_mask
    if method == "volume":
        b = np.where(np.arange(nbrs.n_offsets) == nbrs.zero, 0.0, beta)
        return float(b.sum()) / _row_sums(mask, b)
    if method == "energy":
        o = nbrs.offsets.astype(np.float64)
        n = np.linalg.norm(o, axis=1)
        n[nbrs.zero] = 1.0
        q = np.asarray(weights)[:, None] * o**4 / n[:, None] ** 3  # (n_off, 3)
        q[nbrs.zero] = 0.0
        return q.sum(axis=0)[None, :] / _row_sums(mask, q)
    raise InputError(f"surface_factors: method = {method!r}; expected 'none', 'volume' or 'energy'.")


def bond_factors(
    method: str,
    factors: npt.NDArray[np.float64] | None,
    nbrs: Neighbours,
    rows: slice,
) -> npt.NDArray[np.float64] | None:
    """Surface-correction factor G of every stencil entry of a range of rows.

    Args:
        method: ``"none"``, ``"volume"`` or ``"energy"``.
        factors: Output of :func:`surface_factors`.
        nbrs: Neighbour table.
        rows: The particle rows (a slice) to evaluate.

    Returns:
        None for ``"none"``, else G (rows, n_off); entries of missing neighbours are garbage
        and must be masked by the caller.
    """
    if method == "none" or factors is None:
        return None
    tbl = nbrs.table[rows]
    if method == "volume":
        lam = factors
        return 0.5 * (lam[rows][:, None] + lam[tbl])
    o = nbrs.offsets.astype(np.float64)
    n = np.linalg.norm(o, axis=1)
    n[nbrs.zero] = 1.0
    unit = o / n[:, None]
    unit[nbrs.zero] = (1.0, 0.0, 0.0)  # the self entry is masked later; keep it finite
    g = 0.5 * (factors[rows][:, None, :] + factors[tbl])  # (rows, n_off, 3)
    return 1.0 / np.sqrt(np.einsum("kd,ikd->ik", unit**2, 1.0 / g**2))
