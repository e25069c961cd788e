"""Corrections of the micro-modulus: bulk modulus, isotropy and free surfaces.

Two levels:

- Lattice level, the same for every bond of a given offset o (they act on the stencil):
  the partial-volume factor beta (:mod:`.bonds`), the isotropic shell weights
  (:func:`isotropic_shell_weights`) and a scalar modulus correction, either of the
  bulk modulus (:func:`bulk_modulus_factor`) or of the uniaxial-strain modulus C11
  (:func:`uniaxial_strain_factor`). On the cubic lattice of small m the two cannot both be
  exact unless the shell weights make it isotropic. Their product is :func:`offset_weights`.
  The lattice moduli they calibrate and the continuum ones they aim at are the material's
  (:meth:`.material.PDMaterial.lattice_moduli`, :func:`.material.continuum_moduli` of its
  Poisson ratio); the default is the bond-based PMB.
- Particle level, near free surfaces (the "skin" effect: a particle there misses part of
  its horizon and is too soft). Le & Bobaru, "Surface corrections for peridynamic models in
  elasticity and fracture", Comput. Mech. 61 (2018) 499-518, review them; two are provided:

  * ``"volume"`` (volume method): lambda_i = V_bulk / V_i, the ratio of the discrete
    horizon volume of a bulk particle, sum_o beta_o dx^3, to the volume of the neighbours
    particle i actually has; bond factor G_ij = (lambda_i + lambda_j) / 2.
  * ``"energy"`` (energy method, Madenci & Oterkus, Peridynamic Theory and Its
    Applications, Springer 2014, sec. 4.2): for each axis d the strain energy density of
    particle i under a uniaxial strain along d, compared with the bulk value, gives
    S_i^d = W_bulk^d / W_i^d (W_i^d is the sum over the bonds of i of the material's
    :meth:`~.material.PDMaterial.uniaxial_energy_weights`, for bond-based PD proportional to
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
from dolfinx_pdcuf.peridynamics.material import (
    DEFAULT_PD_MATERIAL,
    PDMaterial,
    continuum_moduli,
    make_pd_material,
)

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


def _require_linear(mat: PDMaterial, offsets: npt.NDArray[np.int64], weights: npt.NDArray[np.float64], m: float,
                    what: str) -> None:
    """Refuse a material whose lattice moduli are not proportional to the bond factors (the calibrations scale them)."""
    w = np.asarray(weights, dtype=np.float64)
    one = np.array(mat.lattice_moduli(offsets, w, 1.0, m))
    two = np.array(mat.lattice_moduli(offsets, 2.0 * w, 1.0, m))
    if not np.allclose(two, 2.0 * one, rtol=1e-9, atol=1e-12 * np.abs(one).max()):
        raise InputError(
            f"{what}: the lattice moduli of the PD material {mat.name!r} are not proportional to the bond factors "
            "(a state-based model normalised by its weighted volume is invariant to their scale), so this "
            "calibration cannot act on it. Use bulk_correction='none' and isotropic_calibration=False; the "
            "material calibrates itself (e.g. LinearLPS(calibration='isotropic')).")


def uniaxial_strain_factor(
    offsets: npt.NDArray[np.int64],
    weights: npt.NDArray[np.float64],
    m: float,
    material: PDMaterial | str = DEFAULT_PD_MATERIAL,
) -> float:
    """Factor on c that makes the discrete C11 equal the continuum lambda + 2 mu (1.2 E for nu = 1/4).

    For bond-based PD, C11 = 6 E / (pi m^4) sum_o w_o o_x^4 / |o|^3 (:mod:`.lattice`); the
    uniaxial-strain energy density becomes exactly 0.6 E eps^2 and the quadratic patch test
    u_x = a x^2 gives exactly f_x = 2 a (lambda + 2 mu) in the bulk. This is the bulk part of the
    energy method of Madenci & Oterkus (2014), whose reference energy is the continuum one.

    Args:
        offsets: Stencil offsets (n, 3).
        weights: Lattice-level bond factors without the bulk factor.
        m: Horizon in grid spacings.
        material: The PD material (instance or registered name).

    Returns:
        kappa = C11 (continuum) / C11 (lattice); bond-based: 0.2 pi m^4 / sum_o w_o o_x^4 / |o|^3.
    """
    mat = make_pd_material(material)
    _require_linear(mat, offsets, weights, m, "bulk_correction 'uniaxial_strain'")
    return continuum_moduli(1.0, mat.poisson_ratio)[0] / mat.lattice_moduli(offsets, weights, 1.0, m)[0]


def bulk_modulus_factor(
    offsets: npt.NDArray[np.int64],
    weights: npt.NDArray[np.float64],
    m: float,
    material: PDMaterial | str = DEFAULT_PD_MATERIAL,
) -> float:
    """Factor on c that makes the discrete bulk modulus equal the continuum one (2E/3 for nu = 1/4).

    For bond-based PD the bulk modulus of the lattice, (C11 + 2 C12) / 3, is proportional to
    ``sum_o w_o |o|`` (isotropic stretch: W = c s^2 / 4 sum_j w_j |xi_j| V_j), the continuum to
    ``int_H |xi| dV / dx^4 = pi m^4`` (Silling & Askari 2005, the derivation of
    c = 12 E / (pi delta^4)).

    Args:
        offsets: Stencil offsets (n, 3).
        weights: Lattice-level bond factors without the bulk factor (the same for all offsets
            of one length: the lattice is cubic).
        m: Horizon in grid spacings.
        material: The PD material (instance or registered name).

    Returns:
        kappa = K (continuum) / K (lattice); bond-based: pi m^4 / sum_o w_o |o|.
    """
    mat = make_pd_material(material)
    _require_linear(mat, offsets, weights, m, "bulk_correction 'bulk_modulus'")
    C11, C12, _ = continuum_moduli(1.0, mat.poisson_ratio)
    L11, L12, _ = mat.lattice_moduli(offsets, weights, 1.0, m)
    return (C11 + 2.0 * C12) / (L11 + 2.0 * L12)


def isotropic_shell_weights(
    offsets: npt.NDArray[np.int64],
    beta: npt.NDArray[np.float64],
    m: float,
    material: PDMaterial | str = DEFAULT_PD_MATERIAL,
) -> npt.NDArray[np.float64]:
    """Per-shell micro-modulus weights making the bulk lattice isotropic with the continuum E.

    Shells are the sets of offsets with the same |o|**2. The weights w_s are the ones closest
    to 1 (least squares, weighted by the shell populations) that satisfy the two linear
    conditions ``C11 - C12 = 2 C44`` (isotropy; for bond-based PD, with the Cauchy relation
    C12 = C44, ``C11 = 3 C12``: lambda = mu, nu = 1/4) and ``C11 = lambda + 2 mu`` of the
    continuum (1.2 E), so that K = 2E/3, E and nu = 1/4 hold exactly in the bulk. The lattice
    moduli are the material's, linear in the weights; the two conditions suffice for a model
    with the Cauchy relation. This calibration is this package's own (not from the
    literature); it needs at least two shells of opposite cubic anisotropy (m >= sqrt 2).

    Args:
        offsets: Stencil offsets (n, 3).
        beta: Partial-volume factor of each offset (0 for the zero offset).
        m: Horizon in grid spacings.
        material: The PD material (instance or registered name).

    Returns:
        Weight of each offset (n,), 0 for the zero offset.

    Raises:
        InputError: If the horizon is too small for the calibration, a weight is not positive,
            or the material's lattice breaks the Cauchy relation C12 = C44 or is not proportional
            to the weights (a state-based model such as LPS).
    """
    mat = make_pd_material(material)
    _require_linear(mat, offsets, beta, m, "isotropic_calibration")
    n2 = np.einsum("ij,ij->i", offsets, offsets)
    nz = n2 > 0
    b = np.asarray(beta, dtype=np.float64)
    shells, inv = np.unique(n2[nz], return_inverse=True)
    shell_of = np.full(offsets.shape[0], -1)
    shell_of[nz] = inv
    moduli = np.array([mat.lattice_moduli(offsets, np.where(shell_of == s, b, 0.0), 1.0, m)
                       for s in range(shells.size)])  # (shells, 3): the lattice is linear in the weights
    C11, C12, C44 = moduli.T
    if not np.allclose(C12, C44, rtol=1e-12, atol=1e-14 * np.abs(moduli).max()):
        raise InputError(
            f"isotropic calibration: the lattice of the PD material {mat.name!r} has C12 != C44 (no Cauchy "
            "relation); the two conditions of this calibration do not make it isotropic. Calibrate that "
            "material itself, or use bulk_correction instead."
        )
    cnt = np.bincount(inv, minlength=shells.size).astype(np.float64)
    M = np.stack([C11 - C12 - 2.0 * C44, C11])
    rhs = np.array([0.0, continuum_moduli(1.0, mat.poisson_ratio)[0]])
    G = (M / cnt) @ M.T
    if shells.size < 2 or abs(np.linalg.det(G)) < 1e-12 * np.abs(G).max() ** 2:
        raise InputError(
            f"isotropic calibration: horizon m = {m} has shells {shells.tolist()} only; at least two shells "
            "of opposite cubic anisotropy are needed (m >= sqrt(2))."
        )
    lam = np.linalg.solve(G, rhs - M @ np.ones(shells.size))
    w_shell = 1.0 + (M.T @ lam) / cnt
    if np.any(w_shell <= 0.0):
        raise InputError(
            f"isotropic calibration: horizon m = {m} gives non-positive shell weights {w_shell.round(3).tolist()}; "
            "use a larger m."
        )
    w = np.zeros(offsets.shape[0])
    w[nz] = w_shell[inv]
    return w


def offset_weights(
    offsets: npt.NDArray[np.int64],
    m: float,
    partial_volume: str = "none",
    *,
    bulk_correction: bool | str = "none",
    isotropic_calibration: bool = False,
    rtol: float = 1e-9,
    material: PDMaterial | str = DEFAULT_PD_MATERIAL,
) -> npt.NDArray[np.float64]:
    """Lattice-level bond factor of each offset: beta x shell weight x bulk factor.

    Args:
        offsets: Stencil offsets (n, 3), zero included.
        m: Horizon in grid spacings.
        partial_volume: ``"none"`` or ``"linear"``.
        bulk_correction: ``"none"``, ``"bulk_modulus"`` (:func:`bulk_modulus_factor`) or
            ``"uniaxial_strain"`` (:func:`uniaxial_strain_factor`); True means "bulk_modulus".
        isotropic_calibration: Multiply by :func:`isotropic_shell_weights`.
        rtol: Bond tolerance at |xi| = delta.
        material: The PD material whose lattice the calibrations use (instance or registered name).

    Returns:
        Factors (n,), 0 for the zero offset.
    """
    norm = np.linalg.norm(offsets.astype(np.float64), axis=1)
    nz = norm > 0
    w = np.zeros(offsets.shape[0])
    w[nz] = partial_volume_factor(norm[nz], m, partial_volume, rtol)
    mat = make_pd_material(material)
    if isotropic_calibration:
        w = w * isotropic_shell_weights(offsets, w, m, mat)
    mode = normalise_bulk_correction(bulk_correction)
    if mode == "bulk_modulus":
        w = w * bulk_modulus_factor(offsets, w, m, mat)
    elif mode == "uniaxial_strain":
        w = w * uniaxial_strain_factor(offsets, w, m, mat)
    return w


def _row_sums(nbrs: Neighbours, vec: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """The product ``bond_mask @ vec`` (``vec`` zero at the zero offset), in chunks of the table's rows."""
    n = nbrs.n_particles
    out = np.empty(n if vec.ndim == 1 else (n, vec.shape[1]))
    for s in range(0, n, _CHUNK):  # chunks of rows, vectorised inside
        out[s: s + _CHUNK] = (nbrs.rows(slice(s, s + _CHUNK)) >= 0).astype(np.float64) @ vec
    return out


def surface_factors(
    method: str,
    nbrs: Neighbours,
    beta: npt.NDArray[np.float64],
    weights: npt.NDArray[np.float64],
    material: PDMaterial | str = DEFAULT_PD_MATERIAL,
) -> npt.NDArray[np.float64] | None:
    """Per-particle surface-correction factors.

    Args:
        method: ``"none"``, ``"volume"`` or ``"energy"`` (module docstring).
        nbrs: Neighbour table.
        beta: Partial-volume factor per offset (volume method).
        weights: Lattice-level bond factors per offset (energy method).
        material: The PD material whose uniaxial-strain energies the energy method compares
            (instance or registered name).

    Returns:
        None for ``"none"``; lambda (N,) for ``"volume"``; S (N, 3) for ``"energy"``.
    """
    if method == "none":
        return None
    if method == "volume":
        b = np.where(np.arange(nbrs.n_offsets) == nbrs.zero, 0.0, beta)
        return float(b.sum()) / _row_sums(nbrs, b)
    if method == "energy":
        q = np.array(make_pd_material(material).uniaxial_energy_weights(nbrs.offsets, weights), dtype=np.float64)
        q[nbrs.zero] = 0.0  # (n_off, 3)
        return q.sum(axis=0)[None, :] / _row_sums(nbrs, q)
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
    tbl = nbrs.rows(rows)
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
