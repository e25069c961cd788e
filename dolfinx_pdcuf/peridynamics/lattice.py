"""Effective elastic constants of the periodic simple-cubic bond-based lattice.

Under a homogeneous strain ``eps`` every particle of the infinite (periodic) lattice is in
equilibrium (the bonds come in +-xi pairs), so the Cauchy-Born energy density is exact:

    W = 1/(4 V) sum_j c w_j (xi_j . eps . xi_j)**2 / |xi_j|**3 V**2
      = 1/2 C_abcd eps_ab eps_cd,
    C_abcd = (c V / 2) sum_j w_j xi_a xi_b xi_c xi_d / |xi|**3,

with w_j the lattice-level bond factor (partial volume beta, shell weights, bulk factor).
This tensor has full index symmetry (Cauchy relations, C12 = C44) and, on the simple-cubic
grid, cubic symmetry; in grid units (xi = o dx, V = dx**3, c = 12 E / (pi m**4 dx**4)):

    C11 = 6 E / (pi m**4) sum w o_x**4 / |o|**3,   C12 = C44 = 6 E / (pi m**4) sum w o_x**2 o_y**2 / |o|**3.

It is isotropic only if C11 = 3 C12 (then lambda = mu, nu = 1/4). The continuum PMB values
(integrals over the horizon sphere) are C11 = 1.2 E, C12 = C44 = 0.4 E, K = 2 E / 3.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from dolfinx_pdcuf.errors import InputError
from dolfinx_pdcuf.peridynamics.bonds import stencil_offsets


@dataclass(frozen=True)
class LatticeConstants:
    """Cubic elastic constants of a bulk lattice (stress unit of E).

    Attributes:
        C11: Stiffness C_xxxx.
        C12: Stiffness C_xxyy.
        C44: Shear stiffness C_xyxy (equals C12 for bond-based PD).
        E_ref: The continuum Young's modulus of the zone, for relative errors.
    """

    C11: float
    C12: float
    C44: float
    E_ref: float = 1.0

    @property
    def E(self) -> float:
        """Young's modulus along a lattice axis, (C11 - C12)(C11 + 2 C12)/(C11 + C12)."""
        return (self.C11 - self.C12) * (self.C11 + 2.0 * self.C12) / (self.C11 + self.C12)

    @property
    def nu(self) -> float:
        """Poisson ratio for uniaxial stress along a lattice axis, C12 / (C11 + C12)."""
        return self.C12 / (self.C11 + self.C12)

    @property
    def K(self) -> float:
        """Bulk modulus (C11 + 2 C12) / 3."""
        return (self.C11 + 2.0 * self.C12) / 3.0

    @property
    def anisotropy(self) -> float:
        """Zener ratio 2 C44 / (C11 - C12); 1 for an isotropic lattice."""
        return 2.0 * self.C44 / (self.C11 - self.C12)

    @property
    def bulk_modulus_error(self) -> float:
        """Relative error of K against the continuum 2 E_ref / 3."""
        return self.K / (2.0 * self.E_ref / 3.0) - 1.0

    def youngs_modulus(self, direction: npt.ArrayLike) -> float:
        """Young's modulus for uniaxial stress along ``direction`` (cubic compliance formula).

        ``1/E(n) = S11 - 2 (S11 - S12 - S44/2)(n1^2 n2^2 + n2^2 n3^2 + n3^2 n1^2)``
        (Nye, Physical Properties of Crystals, 1957, ch. VIII).
        """
        n = np.asarray(direction, dtype=np.float64)
        n = n / np.linalg.norm(n)
        S11 = (self.C11 + self.C12) / ((self.C11 - self.C12) * (self.C11 + 2 * self.C12))
        S12 = -self.C12 / ((self.C11 - self.C12) * (self.C11 + 2 * self.C12))
        S44 = 1.0 / self.C44
        q = n[0] ** 2 * n[1] ** 2 + n[1] ** 2 * n[2] ** 2 + n[2] ** 2 * n[0] ** 2
        return float(1.0 / (S11 - 2.0 * (S11 - S12 - 0.5 * S44) * q))

    def voigt(self) -> npt.NDArray[np.float64]:
        """6x6 Voigt stiffness in the package's order [xx, yy, zz, yz, xz, xy]."""
        C = np.zeros((6, 6))
        C[:3, :3] = self.C12
        C[np.arange(3), np.arange(3)] = self.C11
        C[np.arange(3, 6), np.arange(3, 6)] = self.C44
        return C


def _moments(offsets: npt.NDArray[np.int64], weights: npt.NDArray[np.float64]) -> tuple[float, float]:
    """sum w o_x^4/|o|^3 and sum w o_x^2 o_y^2/|o|^3 over the non-zero offsets."""
    o = offsets.astype(np.float64)
    n = np.linalg.norm(o, axis=1)
    nz = n > 0
    o, n, w = o[nz], n[nz], np.asarray(weights, dtype=np.float64)[nz]
    return float(np.sum(w * o[:, 0] ** 4 / n**3)), float(np.sum(w * o[:, 0] ** 2 * o[:, 1] ** 2 / n**3))


def constants_from_weights(
    offsets: npt.NDArray[np.int64], weights: npt.NDArray[np.float64], m: float, E: float = 1.0
) -> LatticeConstants:
    """Lattice constants for per-offset bond factors ``weights`` (module docstring formula).

    Args:
        offsets: Stencil offsets (n, 3) (the zero offset is ignored).
        weights: Lattice-level bond factor of each offset (beta times any calibration).
        m: Horizon in grid spacings.
        E: Continuum Young's modulus (scales all constants).

    Returns:
        The cubic constants.
    """
    A, B = _moments(offsets, weights)
    scale = 6.0 * E / (np.pi * m**4)
    return LatticeConstants(C11=scale * A, C12=scale * B, C44=scale * B, E_ref=E)


def isotropic_shell_weights(
    offsets: npt.NDArray[np.int64], beta: npt.NDArray[np.float64], m: float
) -> npt.NDArray[np.float64]:
    """Per-shell micro-modulus weights making the bulk lattice isotropic with the continuum E.

    Shells are the sets of offsets with the same |o|**2. The weights w_s are the ones closest
    to 1 (least squares, weighted by the shell populations) that satisfy the two linear
    conditions ``C11 = 3 C12`` (isotropy; with the Cauchy relation C12 = C44 this gives
    lambda = mu, nu = 1/4) and ``C11 = 1.2 E`` (the continuum lambda + 2 mu), so that
    K = 2E/3, E and nu = 1/4 hold exactly in the bulk. This calibration is this package's own
    (not from the literature); it needs at least two shells of opposite cubic anisotropy
    (m >= sqrt 2).

    Args:
        offsets: Stencil offsets (n, 3).
        beta: Partial-volume factor of each offset (0 for the zero offset).
        m: Horizon in grid spacings.

    Returns:
        Weight of each offset (n,), 0 for the zero offset.

    Raises:
        InputError: If the horizon is too small for the calibration or a weight is not positive.
    """
    o = offsets.astype(np.float64)
    n2 = np.einsum("ij,ij->i", offsets, offsets)
    nz = n2 > 0
    n = np.sqrt(n2[nz])
    b = np.asarray(beta, dtype=np.float64)[nz]
    a = b * o[nz, 0] ** 4 / n**3
    bb = b * o[nz, 0] ** 2 * o[nz, 1] ** 2 / n**3
    shells, inv = np.unique(n2[nz], return_inverse=True)
    A = np.bincount(inv, a, minlength=shells.size)
    B = np.bincount(inv, bb, minlength=shells.size)
    cnt = np.bincount(inv, minlength=shells.size).astype(np.float64)
    M = np.stack([A - 3.0 * B, A])
    rhs = np.array([0.0, 0.2 * np.pi * m**4])  # C11 = 6E/(pi m^4) A = 1.2 E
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


def lattice_constants(
    m: float,
    partial_volume: str = "none",
    *,
    bulk_correction: bool | str = "none",
    isotropic_calibration: bool = False,
    E: float = 1.0,
    rtol: float = 1e-9,
) -> LatticeConstants:
    """Effective cubic constants of the periodic bulk lattice for a horizon and rule.

    Args:
        m: Horizon in grid spacings.
        partial_volume: ``"none"`` or ``"linear"``.
        bulk_correction: ``"none"``, ``"bulk_modulus"`` or ``"uniaxial_strain"`` (see
            :func:`dolfinx_pdcuf.peridynamics.corrections.offset_weights`).
        isotropic_calibration: Apply :func:`isotropic_shell_weights`.
        E: Continuum Young's modulus.
        rtol: Bond tolerance at |xi| = delta.

    Returns:
        The constants (C11, C12, C44 and derived E, nu, K along the lattice axes).
    """
    from dolfinx_pdcuf.peridynamics.corrections import offset_weights

    offsets = stencil_offsets(m, rtol)
    w = offset_weights(
        offsets, m, partial_volume, bulk_correction=bulk_correction,
        isotropic_calibration=isotropic_calibration, rtol=rtol,
    )
    return constants_from_weights(offsets, w, m, E)
