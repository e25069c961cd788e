"""Linear elastic materials as 6x6 stiffness matrices in Voigt notation.

Voigt order used throughout the package (beam axis y, section plane (x, z)):
``[xx, yy, zz, yz, xz, xy]`` with engineering shear strains (gamma = 2 eps).
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt

from dolfinx_pdcuf.errors import InputError

VOIGT = ("xx", "yy", "zz", "yz", "xz", "xy")


def real_number(value: object, what: str) -> float:
    """``value`` as a finite Python float, or an :class:`InputError` naming ``what``.

    Accepts Python and numpy real scalars (and 0-d arrays); refuses strings, None, booleans,
    complex numbers, arrays of several values, NaN and infinities with a message that says
    what was given and what is expected.
    """
    bad = isinstance(value, (str, bytes, bool, np.bool_)) or value is None
    if not bad and not isinstance(value, numbers.Real):  # Real: int, float, Fraction, numpy scalars
        arr = np.asarray(value)
        bad = arr.ndim != 0 or arr.dtype.kind not in "iuf"
    if bad:
        raise InputError(f"{what} = {value!r} ({type(value).__name__}): expected a real number "
                         "(int or float); convert strings with float(...).")
    v = float(value) if isinstance(value, numbers.Real) else float(np.asarray(value))
    if not np.isfinite(v):
        raise InputError(f"{what} = {v!r}: expected a finite real number.")
    return v


@runtime_checkable
class Material(Protocol):
    """Anything with a 6x6 Voigt stiffness matrix ``C`` (MPa when lengths are mm)."""

    @property
    def C(self) -> npt.NDArray[np.float64]:
        """6x6 stiffness matrix in the package's Voigt order (engineering shear strains)."""
        ...


@dataclass(frozen=True)
class IsotropicMaterial:
    """Isotropic linear elastic material.

    Args:
        E: Young's modulus (> 0).
        nu: Poisson ratio, in (-1, 0.5).
        name: Optional label used in messages and output.
    """

    E: float
    nu: float
    name: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "E", real_number(self.E, "IsotropicMaterial: E"))
        object.__setattr__(self, "nu", real_number(self.nu, "IsotropicMaterial: nu"))
        if not isinstance(self.name, str):
            raise InputError(f"IsotropicMaterial: name = {self.name!r} must be a string.")
        if not np.isfinite(self.E) or self.E <= 0.0:
            raise InputError(f"IsotropicMaterial: E = {self.E!r} must be a finite positive number.")
        if not np.isfinite(self.nu) or not (-1.0 < self.nu < 0.5):
            raise InputError(
                f"IsotropicMaterial: nu = {self.nu!r} must lie in the open interval (-1, 0.5); "
                "nu = 0.5 (incompressible) has no displacement-based stiffness, use e.g. 0.499."
            )

    @property
    def G(self) -> float:
        """Shear modulus E / (2 (1 + nu))."""
        return self.E / (2.0 * (1.0 + self.nu))

    @property
    def lmbda(self) -> float:
        """First Lame parameter."""
        return self.E * self.nu / ((1.0 + self.nu) * (1.0 - 2.0 * self.nu))

    @property
    def C(self) -> npt.NDArray[np.float64]:
        """6x6 isotropic stiffness matrix (Voigt order, engineering shear strains) from lambda and G."""
        lam, mu = self.lmbda, self.G
        C = np.zeros((6, 6))
        C[:3, :3] = lam
        C[np.arange(3), np.arange(3)] = lam + 2.0 * mu
        C[np.arange(3, 6), np.arange(3, 6)] = mu
        return C


@dataclass(frozen=True)
class AnisotropicMaterial:
    """General anisotropic material given by its symmetric positive definite 6x6 matrix.

    Args:
        C: 6x6 stiffness in the package's Voigt order ``[xx, yy, zz, yz, xz, xy]``
            (engineering shear strains).
        name: Optional label.
    """

    C: npt.NDArray[np.float64] = field(repr=False)
    name: str = ""

    def __post_init__(self) -> None:
        try:
            C = np.array(self.C, dtype=np.float64)
        except (TypeError, ValueError):
            raise InputError(f"AnisotropicMaterial: C = {self.C!r} is not a 6x6 array of real numbers; give the "
                             "stiffness as a 6x6 float array in Voigt order [xx, yy, zz, yz, xz, xy].") from None
        if C.shape != (6, 6):
            raise InputError(f"AnisotropicMaterial: C has shape {C.shape}, expected (6, 6).")
        if not np.all(np.isfinite(C)):
            raise InputError("AnisotropicMaterial: C contains NaN or infinite entries.")
        scale = max(np.abs(C).max(), 1e-300)
        if np.abs(C - C.T).max() > 1e-10 * scale:
            raise InputError("AnisotropicMaterial: C must be symmetric (C_ij = C_ji).")
        eig = np.linalg.eigvalsh(C)
        if eig.min() <= 1e-12 * eig.max():
            raise InputError(
                f"AnisotropicMaterial: C must be positive definite (smallest eigenvalue {eig.min():.3g}); "
                "check the engineering constants."
            )
        C.setflags(write=False)
        object.__setattr__(self, "C", C)


def orthotropic(
    E1: float, E2: float, E3: float,
    nu12: float, nu13: float, nu23: float,
    G12: float, G13: float, G23: float,
    name: str = "",
) -> AnisotropicMaterial:
    """Orthotropic material with material axes 1, 2, 3 along the global x, y, z.

    Args:
        E1: Young's modulus along x.
        E2: Young's modulus along y.
        E3: Young's modulus along z.
        nu12: Poisson ratio nu_12 = -eps_2 / eps_1 under stress along 1 (x).
        nu13: Poisson ratio nu_13 = -eps_3 / eps_1 under stress along 1 (x).
        nu23: Poisson ratio nu_23 = -eps_3 / eps_2 under stress along 2 (y).
        G12: shear modulus in the xy plane.
        G13: shear modulus in the xz plane.
        G23: shear modulus in the yz plane.
        name: Optional label.

    Returns:
        The material, whose compliance is the standard orthotropic one.
    """
    E1, E2, E3, G12, G13, G23 = (real_number(v, f"orthotropic: {k}") for k, v in
                                  dict(E1=E1, E2=E2, E3=E3, G12=G12, G13=G13, G23=G23).items())
    nu12, nu13, nu23 = (real_number(v, f"orthotropic: {k}") for k, v in dict(nu12=nu12, nu13=nu13, nu23=nu23).items())
    for key, val in dict(E1=E1, E2=E2, E3=E3, G12=G12, G13=G13, G23=G23).items():
        if val <= 0.0:
            raise InputError(f"orthotropic: {key} = {val!r} must be a finite positive number.")
    S = np.zeros((6, 6))
    S[0, 0], S[1, 1], S[2, 2] = 1 / E1, 1 / E2, 1 / E3
    S[0, 1] = S[1, 0] = -nu12 / E1
    S[0, 2] = S[2, 0] = -nu13 / E1
    S[1, 2] = S[2, 1] = -nu23 / E2
    # Voigt order [xx, yy, zz, yz, xz, xy]: yz is the 2-3 plane, xz the 1-3, xy the 1-2.
    S[3, 3], S[4, 4], S[5, 5] = 1 / G23, 1 / G13, 1 / G12
    eig = np.linalg.eigvalsh(S)
    if eig.min() <= 0.0:
        raise InputError(
            "orthotropic: these constants give a compliance that is not positive definite "
            f"(nu12={nu12}, nu13={nu13}, nu23={nu23}); check the Poisson ratios."
        )
    return AnisotropicMaterial(np.linalg.inv(S), name=name)


# --------------------------------------------------------------------- tensors
def voigt_to_tensor(v: npt.ArrayLike, engineering_shear: bool = False) -> npt.NDArray[np.float64]:
    """(n, 6) Voigt [xx, yy, zz, yz, xz, xy] -> (n, 3, 3) symmetric tensors.

    Args:
        v: Voigt vectors.
        engineering_shear: the shear entries are gamma = 2 eps (strains); halve them.
    """
    v = np.atleast_2d(np.asarray(v, dtype=float))
    if v.shape[-1] != 6:
        raise InputError(f"voigt_to_tensor: expected (n, 6) Voigt vectors, got shape {v.shape}.")
    f = 0.5 if engineering_shear else 1.0
    T = np.empty((v.shape[0], 3, 3))
    T[:, 0, 0], T[:, 1, 1], T[:, 2, 2] = v[:, 0], v[:, 1], v[:, 2]
    T[:, 1, 2] = T[:, 2, 1] = f * v[:, 3]
    T[:, 0, 2] = T[:, 2, 0] = f * v[:, 4]
    T[:, 0, 1] = T[:, 1, 0] = f * v[:, 5]
    return T


def von_mises(stress: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Von Mises stress of (n, 6) Voigt stresses [xx, yy, zz, yz, xz, xy].

    sigma_vm = sqrt(((s_xx - s_yy)^2 + (s_yy - s_zz)^2 + (s_zz - s_xx)^2) / 2
    + 3 (s_yz^2 + s_xz^2 + s_xy^2)).
    """
    s = np.atleast_2d(np.asarray(stress, dtype=float))
    if s.shape[-1] != 6:
        raise InputError(f"von_mises: expected (n, 6) Voigt stresses, got shape {s.shape}.")
    d = (s[:, 0] - s[:, 1]) ** 2 + (s[:, 1] - s[:, 2]) ** 2 + (s[:, 2] - s[:, 0]) ** 2
    return np.sqrt(0.5 * d + 3.0 * np.sum(s[:, 3:] ** 2, axis=1))
