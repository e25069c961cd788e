"""Effective elastic constants of the periodic simple-cubic PD lattice.

The constants are the zone material's (:meth:`.material.PDMaterial.lattice_moduli`); for the
bond-based PMB (the default) they are the following.

Under a homogeneous strain ``eps`` every particle of the infinite (periodic) lattice is in
equilibrium (the bonds come in +-xi pairs), so the Cauchy-Born energy density is exact::

    W = 1/(4 V) sum_j c w_j (xi_j . eps . xi_j)**2 / |xi_j|**3 V**2
      = 1/2 C_abcd eps_ab eps_cd,
    C_abcd = (c V / 2) sum_j w_j xi_a xi_b xi_c xi_d / |xi|**3,

with w_j the lattice-level bond factor (partial volume beta, shell weights, bulk factor).
This tensor has full index symmetry (Cauchy relations, C12 = C44) and, on the simple-cubic
grid, cubic symmetry; in grid units (xi = o dx, V = dx**3, c = 12 E / (pi m**4 dx**4))::

    C11 = 6 E / (pi m**4) sum w o_x**4 / |o|**3,   C12 = C44 = 6 E / (pi m**4) sum w o_x**2 o_y**2 / |o|**3.

It is isotropic only if C11 = 3 C12 (then lambda = mu, nu = 1/4). The continuum PMB values
(integrals over the horizon sphere) are C11 = 1.2 E, C12 = C44 = 0.4 E, K = 2 E / 3
(:func:`.material.continuum_moduli` with nu = 1/4).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from dolfinx_pdcuf.peridynamics.bonds import stencil_offsets
from dolfinx_pdcuf.peridynamics.corrections import offset_weights
from dolfinx_pdcuf.peridynamics.material import DEFAULT_PD_MATERIAL, PDMaterial, make_pd_material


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


def constants_from_weights(
    offsets: npt.NDArray[np.int64],
    weights: npt.NDArray[np.float64],
    m: float,
    E: float = 1.0,
    material: PDMaterial | str = DEFAULT_PD_MATERIAL,
) -> LatticeConstants:
    """Lattice constants for per-offset bond factors ``weights`` (bond-based: module docstring formula).

    Args:
        offsets: Stencil offsets (n, 3) (the zero offset is ignored).
        weights: Lattice-level bond factor of each offset (beta times any calibration).
        m: Horizon in grid spacings.
        E: Continuum Young's modulus (scales all constants).
        material: The PD material (instance or registered name).

    Returns:
        The cubic constants.
    """
    C11, C12, C44 = make_pd_material(material).lattice_moduli(offsets, weights, E, m)
    return LatticeConstants(C11=C11, C12=C12, C44=C44, E_ref=E)


def lattice_constants(
    m: float,
    partial_volume: str = "none",
    *,
    bulk_correction: bool | str = "none",
    isotropic_calibration: bool = False,
    E: float = 1.0,
    rtol: float = 1e-9,
    material: PDMaterial | str = DEFAULT_PD_MATERIAL,
) -> LatticeConstants:
    """Effective cubic constants of the periodic bulk lattice for a horizon and rule.

    Args:
        m: Horizon in grid spacings.
        partial_volume: ``"none"`` or ``"linear"``.
        bulk_correction: ``"none"``, ``"bulk_modulus"`` or ``"uniaxial_strain"`` (see
            :func:`dolfinx_pdcuf.peridynamics.corrections.offset_weights`).
        isotropic_calibration: Apply :func:`.corrections.isotropic_shell_weights`.
        E: Continuum Young's modulus.
        rtol: Bond tolerance at |xi| = delta.
        material: The PD material (instance or registered name); default the bond-based PMB.

    Returns:
        The constants (C11, C12, C44 and derived E, nu, K along the lattice axes).
    """
    mat = make_pd_material(material)
    offsets = stencil_offsets(m, rtol)
    w = offset_weights(
        offsets, m, partial_volume, bulk_correction=bulk_correction,
        isotropic_calibration=isotropic_calibration, rtol=rtol, material=mat,
    )
    return constants_from_weights(offsets, w, m, E, mat)
