"""Block in uniaxial tension: the classic 1 x 0.1 x 0.1 m bar (dx = 0.01 m, delta = 3.015 dx).

Source: Madenci & Oterkus, Peridynamic Theory and Its Applications (Springer 2014), the 3D
bar benchmark; exact solution of linear elasticity u_x = sigma x / E = 1e-3 x for
E = 200 GPa, sigma = 200 MPa. Here the bar is loaded symmetrically (traction -sigma / +sigma as
a body force on the one-particle layers at x = 0 and x = 1, docs/method/peridynamics.md) and left
free (the solution orthogonal to the rigid-body modes), so no support disturbs it. Quantity:
the elongation between the two end layers over the exact one, 1e-3 (x_R - x_L).

Measured ratios, all combinations (``python tests/test_pd_tension.py`` prints them):

    rule    surface  modulus correction   ratio
    none    none     none                 1.2100
    none    none     bulk_modulus         1.3294
    none    none     uniaxial_strain      1.2530
    none    none     isotropic            1.1585
    none    volume   none                 0.9052
    none    volume   bulk_modulus         0.9946
    none    volume   uniaxial_strain      0.9374
    none    volume   isotropic            0.8630
    none    energy   none                 0.9654
    none    energy   bulk_modulus         1.0607
    none    energy   uniaxial_strain      0.9997
    none    energy   isotropic            0.9482
    linear  none     none                 1.4271
    linear  none     bulk_modulus         1.2695
    linear  none     uniaxial_strain      1.2188
    linear  none     isotropic            1.1587
    linear  volume   none                 1.0879
    linear  volume   bulk_modulus         0.9677
    linear  volume   uniaxial_strain      0.9290
    linear  volume   isotropic            0.8802
    linear  energy   none                 1.1550
    linear  energy   bulk_modulus         1.0274
    linear  energy   uniaxial_strain      0.9864
    linear  energy   isotropic            0.9520

Reading: the section is 10 x 10 particles with delta = 3 dx, so 84 % of the particles are in
the skin; uncorrected, the bar is 16 % too soft even with an exact (isotropic) bulk. The
energy method with the continuum reference of Madenci & Oterkus (= energy method + the
uniaxial-strain modulus correction here) is within 1 % (none: 0.9997) / 1.4 % (linear).
Part of that is a cancellation: with an exact isotropic bulk the energy method leaves the
skin about 5 % too stiff (0.948), the cubic lattice's axial E with C11 = 1.2 E is 5.6 % / 3.7 %
too soft (lattice tables). The volume method over-corrects (0.86 - 0.94).
"""

from __future__ import annotations

import itertools

import pytest

import dolfinx_pdcuf  # noqa: F401  (MPI before PETSc)
from dolfinx_pdcuf.peridynamics import Box, PDBlock, PDZone, solve_static

E, SIGMA = 200e9, 200e6
MODULUS = ("none", "bulk_modulus", "uniaxial_strain", "isotropic")


def elongation_ratio(rule: str, surface: str, modulus: str, unit: float = 1.0) -> float:
    """End elongation / exact for the bar, lengths scaled by ``unit`` (1 = m, 1000 = mm)."""
    zone = PDZone(Box((0, 0, 0), (1.0 * unit, 0.1 * unit, 0.1 * unit)), dx=0.01 * unit, E=E / unit**2,
                  m=3.015, partial_volume=rule, surface_correction=surface,
                  bulk_correction=modulus if modulus != "isotropic" else "none",
                  isotropic_calibration=modulus == "isotropic", name="bar")
    block = PDBlock(zone)
    s = SIGMA / unit**2
    F = block.traction("x+", (s, 0, 0)) + block.traction("x-", (-s, 0, 0))
    u = solve_static(block, F, petsc_options={"ksp_rtol": 1e-9}).reshape(-1, 3)
    left, right = block.surface_layer("x-"), block.surface_layer("x+")
    exact = SIGMA / E * (block.x[right, 0].mean() - block.x[left, 0].mean())
    return float((u[right, 0].mean() - u[left, 0].mean()) / exact)


def test_energy_method_within_one_percent() -> None:
    """With the surface correction on, within 1 % (the Madenci-Oterkus combination)."""
    r = elongation_ratio("none", "energy", "uniaxial_strain")
    assert abs(r - 0.9997) < 2e-3  # pinned measured value, solver tolerance 1e-9 leaves < 1e-4
    assert abs(r - 1.0) < 0.01


def test_skin_effect_without_surface_correction() -> None:
    """Exact isotropic bulk, no surface correction: the skin makes the bar >= 10 % too soft."""
    r = elongation_ratio("linear", "none", "isotropic")
    assert r == pytest.approx(1.1587, abs=2e-3)
    assert r > 1.10


@pytest.mark.slow
@pytest.mark.parametrize("rule,surface,modulus", list(itertools.product(("none", "linear"),
                                                                          ("none", "volume", "energy"), MODULUS)))
def test_tension_table(rule: str, surface: str, modulus: str) -> None:
    """Every combination reproduces the table of the module docstring to 2e-3."""
    table = {}
    for line in __doc__.split("Reading:")[0].splitlines():
        parts = line.split()
        if len(parts) == 4 and parts[0] in ("none", "linear"):
            table[tuple(parts[:3])] = float(parts[3])
    assert elongation_ratio(rule, surface, modulus) == pytest.approx(table[(rule, surface, modulus)], abs=2e-3)


if __name__ == "__main__":
    print("rule    surface  modulus correction   ratio")
    for rule, surface, modulus in itertools.product(("none", "linear"), ("none", "volume", "energy"), MODULUS):
        print(f"{rule:7s} {surface:8s} {modulus:20s} {elongation_ratio(rule, surface, modulus):.4f}")
