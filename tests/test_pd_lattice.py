"""Effective constants of the simple-cubic bond-based lattice (periodic bulk).

Sources: the Cauchy-Born energy of a Bravais lattice (exact for homogeneous strain, every
particle is in equilibrium); the continuum PMB values C11 = 1.2 E, C12 = C44 = 0.4 E,
K = 2E/3 of Silling & Askari (2005) for nu = 1/4; the uniaxial Poisson ratios 0.22 / 0.28
(no partial volumes) and 0.245 / 0.269 (linear partial volumes) at m = 2 / 3 measured by an
independent implementation.
"""

from __future__ import annotations

import numpy as np
import pytest

import dolfinx_pdcuf  # noqa: F401  (MPI before PETSc)
from dolfinx_pdcuf.peridynamics import Box, PDBlock, PDZone, lattice_constants

# Measured by an independent implementation, quoted to 2-3 digits: the tolerance
# is half a unit of the last quoted digit plus 1e-3.
INDEPENDENT_NU = {(2, "none"): (0.22, 0.006), (3, "none"): (0.28, 0.006),
                  (2, "linear"): (0.245, 0.0015), (3, "linear"): (0.269, 0.0015)}

# Bare discrete bulk modulus K / (2E/3) - 1 with c = 12 E / (pi delta^4) and the bond
# tolerance |xi| <= delta (1 + 1e-9): the lattice sums of this package, pinned to 1e-4 so that
# a change of cut-off or rule is caught ("several percent off").
BARE_BULK_ERROR = {(2, "none"): -0.0286, (3, "none"): 0.1208, (4, "none"): -0.0568,
                   (2, "linear"): -0.2120, (3, "linear"): -0.0998, (4, "linear"): -0.1371}


def print_table() -> str:
    rows = ["m  rule    corr             C11/E   C12/E   C44/E   E/E     nu      K err"]
    for m in (2, 3, 4):
        for rule in ("none", "linear"):
            for corr in ("none", "bulk_modulus", "uniaxial_strain", "isotropic"):
                L = lattice_constants(m, rule, bulk_correction="none" if corr == "isotropic" else corr,
                                      isotropic_calibration=corr == "isotropic")
                rows.append(f"{m}  {rule:7s} {corr:16s} {L.C11:.4f}  {L.C12:.4f}  {L.C44:.4f}  "
                            f"{L.E:.4f}  {L.nu:.4f}  {L.bulk_modulus_error:+.4f}")
    return "\n".join(rows)


@pytest.mark.parametrize("m", [2, 3])
@pytest.mark.parametrize("rule", ["none", "linear"])
def test_uniaxial_poisson_ratio_matches_independent_measurement(m: int, rule: str) -> None:
    nu_ref, tol = INDEPENDENT_NU[(m, rule)]
    assert abs(lattice_constants(m, rule).nu - nu_ref) < tol


@pytest.mark.parametrize("m", [2, 3, 4])
@pytest.mark.parametrize("rule", ["none", "linear"])
def test_bare_bulk_modulus_error(m: int, rule: str) -> None:
    L = lattice_constants(m, rule)
    assert L.bulk_modulus_error == pytest.approx(BARE_BULK_ERROR[(m, rule)], abs=1e-4)
    assert abs(L.bulk_modulus_error) > 0.02  # several percent off: the reason for the correction
    assert L.C12 == L.C44  # Cauchy relation of bond-based PD
    assert abs(L.anisotropy - 1.0) > 0.02  # cubic, not isotropic


@pytest.mark.parametrize("m", [2, 2.5, 3, 3.015, 4])
@pytest.mark.parametrize("rule", ["none", "linear"])
def test_bulk_corrections_are_exact(m: float, rule: str) -> None:
    # bulk_modulus: K = 2E/3; uniaxial_strain: C11 = 1.2 E; both to round-off (1e-12).
    assert lattice_constants(m, rule, bulk_correction="bulk_modulus").K == pytest.approx(2 / 3, rel=1e-12)
    assert lattice_constants(m, rule, bulk_correction="uniaxial_strain").C11 == pytest.approx(1.2, rel=1e-12)


@pytest.mark.parametrize("m", [2, 3, 4])
@pytest.mark.parametrize("rule", ["none", "linear"])
def test_isotropic_calibration(m: int, rule: str) -> None:
    # The requirement: nu along a lattice axis 0.25 +- 0.005 and E within 1 %; the calibration solves
    # the two conditions exactly, so they hold to round-off, and the lattice is isotropic.
    L = lattice_constants(m, rule, isotropic_calibration=True, E=7.0)
    assert abs(L.nu - 0.25) < 0.005 and abs(L.nu - 0.25) < 1e-12
    assert abs(L.E / 7.0 - 1.0) < 0.01 and abs(L.E / 7.0 - 1.0) < 1e-12
    assert L.anisotropy == pytest.approx(1.0, rel=1e-12)
    for d in ([1, 1, 0], [1, 1, 1], [1, 2, 3]):
        assert L.youngs_modulus(d) == pytest.approx(7.0, rel=1e-12)


@pytest.mark.parametrize("m", [2, 3])
@pytest.mark.parametrize("rule", ["none", "linear"])
@pytest.mark.parametrize("corr", ["none", "isotropic"])
def test_lattice_constants_from_assembled_block(m: int, rule: str, corr: str) -> None:
    """The assembled K^PD of a finite block reproduces the lattice C at an interior particle.

    Energy density of the central particle under a homogeneous strain eps (all its
    neighbours present) must equal eps:C:eps / 2 with C from the lattice sums: an independent
    route (matrix assembly) to the same constants, to round-off (1e-12 relative).
    """
    n = 2 * m + 3
    zone = PDZone(Box((0, 0, 0), (n, n, n)), dx=1.0, E=3.0, m=m, partial_volume=rule,
                  isotropic_calibration=corr == "isotropic")
    block = PDBlock(zone)
    centre = int(np.argmin(np.linalg.norm(block.x - n / 2, axis=1)))
    rng = np.random.default_rng(1)
    eps = rng.standard_normal((3, 3))
    eps = 0.5 * (eps + eps.T)
    u = (block.x @ eps.T).reshape(-1)
    W = block.energy_density(u)[centre]
    C = block.lattice.voigt()
    ev = np.array([eps[0, 0], eps[1, 1], eps[2, 2], 2 * eps[1, 2], 2 * eps[0, 2], 2 * eps[0, 1]])
    assert W == pytest.approx(0.5 * ev @ C @ ev, rel=1e-12)


def test_lattice_table_prints() -> None:
    table = print_table()
    print("\n" + table)
    assert len(table.splitlines()) == 1 + 3 * 2 * 4
