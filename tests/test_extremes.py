"""Numerical soundness at the extreme ends of every knob (issue 7, "Numerical stability at
the extremes"): TE order up to 20, slenderness 1 to 1000, nearly incompressible material,
PD horizons 1.5 to 6 and very fine grids, PD/FE modulus ratios 1e-3 to 1e3, a PD zone one
horizon thick, iterative solves, singular systems.

Sources: uniaxial tension (Timoshenko & Goodier, Theory of Elasticity, 1970, sec. 1-5: the
linear field u = (-nu x, y, -nu z) sigma / E is exact for every kinematics that contains the
linear in-plane terms); Euler-Bernoulli and Timoshenko cantilevers with k = 5/6 (Timoshenko
& Gere, Mechanics of Materials); exact Legendre integrals on a rectangle,
int_{-1}^{1} P_a P_b = 2 delta_ab / (2 a + 1) (Abramowitz & Stegun 22.2.10); the
rigid-body null space of bond-based PD (Silling 2000) and the multipliers as reactions
(METHOD.md section 3: they balance the applied load).
"""

from __future__ import annotations

import copy
from functools import cache

import numpy as np
import pytest
from mpi4py import MPI
from numpy.polynomial import legendre

import dolfinx_pdcuf as pc
from dolfinx_pdcuf.expansions import SectionIntegrals

pytestmark = pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="serial section/beam/PD objects")

E, NU = 1.0e4, 0.25
MAT = pc.IsotropicMaterial(E, NU)

# ---------------------------------------------------------------------------- helpers
THIN, THICK = (100.0, 2.0, (2, 1)), (10.0, 10.0, (2, 2))  # width, height, L3 mesh divisions


def _rect(w: float, h: float, n: tuple[int, int], mat: pc.Material = MAT, element: str = "L3") -> pc.CrossSection:
    return pc.CrossSection.rectangle(w, h, mat, element=element, n=n)


def _tension_error(sec: pc.CrossSection, kin, w: float, h: float, L: float = 100.0,
                   mat: pc.IsotropicMaterial = MAT) -> float:
    """max |u - u_exact| / max |u_exact| of the bar in uniaxial tension sigma_yy = 1
    (symmetry supports, traction on the end y = L), at three points spread over the bar."""
    b = pc.Beam(sec, kin, pc.AxialMesh.uniform(0.0, L, 2, "B2"))
    sup = [pc.FixDofs(0.0, components=(1,)), pc.Symmetry("x"), pc.Symmetry("z")]
    sol = pc.BeamModel([b], sup, [pc.SurfaceTraction(L, None, traction=(0, 1.0, 0))]).solve()
    P = np.array([[w / 2, L, h / 2], [-0.3 * w, 40.0, 0.2 * h], [0.1 * w, 77.0, -0.4 * h]])
    exact = np.column_stack([-mat.nu * P[:, 0], P[:, 1], -mat.nu * P[:, 2]]) / mat.E
    return float(np.abs(sol.displacement(P) - exact).max() / np.abs(exact).max())


def _exact_legendre_integrals(ex: pc.TaylorExpansion, w: float, h: float) -> list[list[np.ndarray]]:
    """S[p][q] of the Legendre TE-N terms on a w x h rectangle centred at 0 by Gauss-Legendre
    quadrature (N + 2 points per direction: exact for the degree 2N products)."""
    N = ex.N
    g, wq = legendre.leggauss(N + 2)
    V = legendre.legvander(g, N)
    D = np.zeros((N + 1, N + 1))
    for k in range(N + 1):
        dc = legendre.legder(np.eye(N + 1)[k])
        D[: dc.size, k] = dc
    dV = V @ D
    M, Dd, DD = V.T @ (wq[:, None] * V), dV.T @ (wq[:, None] * V), dV.T @ (wq[:, None] * dV)

    def one_d(p: int, q: int, half: float) -> np.ndarray:  # int f^(p) g^(q) over [-half, half]
        return {(0, 0): M * half, (1, 0): Dd, (0, 1): Dd.T, (1, 1): DD / half}[p, q]

    a, b = ex.exponents[:, 0], ex.exponents[:, 1]
    S = [[None] * 3 for _ in range(3)]
    for p in range(3):
        for q in range(3):
            X = one_d(int(p == 1), int(q == 1), w / 2)
            Z = one_d(int(p == 2), int(q == 2), h / 2)
            S[p][q] = X[np.ix_(a, a)] * Z[np.ix_(b, b)]
    return S


def _all_cells(sec: pc.CrossSection) -> np.ndarray:
    return np.arange(sec.mesh.topology.index_map(2).size_local, dtype=np.int32)


@cache
def _taylor(shape: tuple, N: int) -> pc.TaylorExpansion:
    """One TE-N expansion per section (its DG-N section forms cost ~3 s at N = 20)."""
    w, h, n = shape
    return pc.TaylorExpansion(_rect(w, h, n), N)


@cache
def _te_tension_error(shape: tuple, N: int) -> float:
    w, h, _ = shape
    ex = _taylor(shape, N)
    return _tension_error(ex.section, ex, w, h)


# ---------------------------------------------------------------------------- TE order up to 20
#: Round-off target of a problem the kinematics represents exactly: eps * cond(K) with
#: cond(K) <= 6e6 (TE20 on 100 x 2, two B2 elements) is ~1e-9.
ROUND_OFF = 1e-9

@pytest.mark.parametrize("shape", [THIN, THICK], ids=["thin100x2", "thick10x10"])
def test_te20_section_mass_matrix_exact_and_well_conditioned(shape):
    """The Legendre TE terms are orthogonal on the bounding box: on a rectangle the section
    mass matrix is diagonal, w h / ((2a + 1)(2b + 1)), and its condition number for TE20 is
    exactly (2*10 + 1)^2 = 441 (a = b = 10 against a = b = 0), independent of the aspect
    ratio. Measured: entries exact to 5e-14 relative, cond 441 to 1e-10."""
    w, h, _ = shape
    ex = _taylor(shape, 20)
    M0 = ex.integrals(_all_cells(ex.section)).S[0][0]
    a, b = ex.exponents[:, 0], ex.exponents[:, 1]
    exact = np.diag(w * h / ((2 * a + 1) * (2 * b + 1)))
    assert ex.M == 231
    assert np.abs(M0 - exact).max() < 1e-12 * exact.max()
    assert np.linalg.cond(M0) == pytest.approx(441.0, rel=1e-10)


@pytest.mark.parametrize("shape", [THIN, THICK], ids=["thin100x2", "thick10x10"])
@pytest.mark.parametrize("N", [1, 10])
def test_high_te_order_keeps_uniaxial_tension_exact(shape, N):
    """Uniaxial tension lies in TE1, so TE1 and TE10 must reproduce it to round-off: relative
    error below ROUND_OFF = 1e-9 (measured 1e-15 for TE1, 3e-11 (thin) / 3e-12 (thick) for TE10;
    with exact section integrals 4e-15 even at TE20, cond(K) = 6e6 allowing ~1e-9)."""
    assert _te_tension_error(shape, N) < ROUND_OFF


@pytest.mark.parametrize("shape", [THIN, THICK], ids=["thin100x2", "thick10x10"])
def test_te20_tension_given_exact_section_integrals(shape):
    """The beam assembly and the solve do not lose accuracy at TE20 (231 terms): with the
    section integrals computed exactly (Gauss-Legendre on the rectangle) the TE20 tension
    solution is exact to 1e-12 relative (measured 4e-15), although cond(K) is 6e6 (thin)."""
    w, h, _ = shape
    ex = copy.copy(_taylor(shape, 20))  # shares the point evaluation, overrides the integrals
    S = _exact_legendre_integrals(ex, w, h)
    ex.integrals = lambda cells: SectionIntegrals(tuple(tuple(r) for r in S))  # one segment: all cells
    assert _tension_error(ex.section, ex, w, h) < 1e-12


@pytest.mark.parametrize("shape", [THIN, THICK], ids=["thin100x2", "thick10x10"])
def test_te20_tension_current_accuracy(shape):
    """What the package's own TE20 section integrals give today: relative error below 1e-6
    (measured 2.0e-7 thin, 2.7e-8 thick); a regression guard next to the xfail below."""
    assert _te_tension_error(shape, 20) < 1e-6


@pytest.mark.xfail(strict=True, reason=(
    "TaylorExpansion integrates its terms by nodal interpolation into DG-N on the section mesh "
    "(_CellwiseForms): at N = 20 the section matrices carry relative errors up to 3.5e-11 "
    "(1e-15 at N = 10) against exact Gauss-Legendre integrals, which cond(K) ~ 1e5-6e6 turns "
    "into a uniaxial-tension error of 2e-7 (100 x 2) / 2.7e-8 (10 x 10, 2 x 2 L3 mesh). With exact integrals "
    "the same solve is exact to 4e-15 (test_te20_tension_given_exact_section_integrals). "
    "Fix: tabulate the terms at Gauss points instead of interpolating into DG-N."))
@pytest.mark.parametrize("shape", [THIN, THICK], ids=["thin100x2", "thick10x10"])
def test_te20_tension_exact_to_round_off(shape):
    """TE20 reproduces uniaxial tension to ROUND_OFF = 1e-9 relative, like TE1 and TE10."""
    assert _te_tension_error(shape, 20) < ROUND_OFF


# ---------------------------------------------------------------------------- slenderness 1 .. 1000
SLENDERNESS = (1, 3, 10, 30, 100, 300, 1000)


def _timoshenko_tip(L: float, a: float, mat: pc.IsotropicMaterial = MAT) -> float:
    """Tip deflection of a square cantilever under a unit end load: L^3/(3EI) + L/(k G A), k = 5/6."""
    return L**3 / (3 * mat.E * a**4 / 12) + L / (5.0 / 6.0 * mat.G * a * a)


def _tip(sec: pc.CrossSection, kin: str, L: float, n_el: int, element: str,
         poisson_correction: bool = False) -> float:
    b = pc.Beam(sec, kin, pc.AxialMesh.uniform(0.0, L, n_el, element), poisson_correction=poisson_correction)
    m = pc.BeamModel([b], [pc.Clamp(0.0)], [pc.SurfaceTraction(L, None, total_force=(0.0, 0.0, -1.0))])
    return float(-m.solve().displacement([[0.0, L, 0.0]])[0, 2])


@cache
def _slenderness_table() -> dict[str, dict[int, float]]:
    """w / w_Timoshenko of TE2 (Poisson-corrected, the Timoshenko-consistent CUF beam)
    with 2 axial elements of each type, square 10 x 10, unit end load."""
    a = 10.0
    sec = _rect(a, a, (2, 2))
    return {el: {r: _tip(sec, "TE2", r * a, 2, el, poisson_correction=True) / _timoshenko_tip(r * a, a)
                 for r in SLENDERNESS} for el in ("B2", "B3", "B4")}


def test_slenderness_table_and_shear_locking():
    """Square cantilever, L/h = 1 .. 1000, TE2 with the Poisson correction, 2 elements.

    Measured (w / w_Timoshenko):

    ====  ========  ======  ========
    L/h   B2        B3      B4
    ====  ========  ======  ========
    1     0.8442    0.9279  0.9286
    3     0.5196    0.9784  0.9872
    10    0.0908    0.9574  0.9988
    30    0.0110    0.9407  0.99986
    100   9.99e-4   0.9378  0.99999
    300   1.11e-4   0.9375  1.000003
    1000  1.00e-5   0.9380  1.0005
    ====  ========  ======  ========

    B4 is within 1 % of Timoshenko for L/h >= 10 (the cubic element holds the exact cubic
    deflection; at L/h = 1 the Timoshenko formula itself is not the 3D answer). B2 locks in
    shear: its ratio falls as 10 / (L/h)^2 (9.990, 9.999, 10.000 times (L/h)^-2 measured at
    L/h = 100, 300, 1000), 1e-5 at
    L/h = 1000. B3 (2 elements) settles at 15/16 = 0.9375 (a quadratic cannot follow the cubic
    deflection and two elements do not lock).
    """
    t = _slenderness_table()
    print("\nL/h      B2           B3        B4   (w / w_Timoshenko, TE2 + Poisson correction, 2 elements)")
    for r in SLENDERNESS:
        print(f"{r:5d}  {t['B2'][r]:.4e}  {t['B3'][r]:.5f}  {t['B4'][r]:.6f}")
    for r in SLENDERNESS:
        if r >= 10:
            assert abs(t["B4"][r] - 1.0) < 0.01
            assert 0.93 < t["B3"][r] < 0.96
        if r >= 100:  # locking law of the 2-element B2 mesh: ratio (L/h)^2 -> 10, to 2e-3
            assert t["B2"][r] * r**2 == pytest.approx(10.0, rel=2e-3)
    assert t["B2"][1000] < 1e-4  # shear locking: far below 1
    assert t["B3"][300] == pytest.approx(15.0 / 16.0, abs=1e-3)


@pytest.mark.xfail(strict=True, raises=pc.SingularSystemError, reason=(
    "solvers.solve_linear rejects a well-posed, clamped slender cantilever as singular: L9 "
    "(2 x 2 L9 section, 2 B4 elements) at L/h = 300 has cond(K) = 2.5e12; MUMPS solves it with "
    "backward error 1.2e-16, but the extra check |b - A x| / |b| <= 1e-6 fails (7e-5), "
    "which eps * cond(K) makes unreachable for any solver. The scipy solution of the same "
    "system gives w / w_Timoshenko = 0.9815 (20 elements: 0.9982). Same false error for "
    "TE1/TE2/TE4 with 20 B4 elements at L/h = 1000 and for L9 at nu = 0.4999, L/h = 20. "
    "Fix: judge the solve by the backward error only (or scale the relative-residual limit "
    "by the condition estimate)."))
def test_slender_l9_cantilever_is_not_reported_singular():
    """A clamped L9 cantilever at L/h = 300 solves; it is within 2 % of Timoshenko (the
    scipy solution of the same system: 0.9815, the 3D anticlastic effect of the full law)."""
    a, L = 10.0, 3000.0
    sec = _rect(a, a, (2, 2), element="L9")
    assert _tip(sec, "L9", L, 2, "B4") / _timoshenko_tip(L, a) == pytest.approx(1.0, abs=0.02)


# ---------------------------------------------------------------------------- nearly incompressible
def test_nearly_incompressible_tension_exact():
    """nu = 0.499 (lambda / mu = 499): uniaxial tension stays exact for L9 to 1e-12 relative
    (measured 5e-14): the linear field has no volumetric constraint to lock."""
    mat = pc.IsotropicMaterial(E, 0.499)
    assert _tension_error(_rect(10.0, 10.0, (2, 2), mat, "L9"), "L9", 10.0, 10.0, mat=mat) < 1e-12


@cache
def _incompressible_tip_ratio(nu: float, n_section: int, n_el: int) -> float:
    """w / w_Euler-Bernoulli of an L9 cantilever, L/h = 20, n_el B4 elements."""
    a, L = 10.0, 200.0
    mat = pc.IsotropicMaterial(E, nu)
    sec = _rect(a, a, (n_section, n_section), mat, "L9")
    return _tip(sec, "L9", L, n_el, "B4") / (L**3 / (3 * E * a**4 / 12))


def test_nearly_incompressible_cantilever_locks_at_the_clamp():
    """nu = 0.499, L9 cantilever L/h = 20 against Euler-Bernoulli (Saint-Venant: w does not
    depend on nu). Measured w / w_EB:

    ============  ======  ======  ======  ======
    B4 elements   5       10      20      40
    ============  ======  ======  ======  ======
    nu = 0.25     0.9944  0.9975  0.9988  0.9991
    nu = 0.499    0.9203  0.9635  0.9805  0.9873
    ============  ======  ======  ======  ======

    The stiffening (3.6 % with 10 elements) is volumetric locking of the axial discretisation
    in the clamp's boundary layer (the clamp forbids the lateral contraction that an
    isochoric bending field needs): it shrinks with axial refinement, while refining the
    L9 section mesh 1 x 1 -> 2 x 2 changes it by 0.03 % only (0.9632 -> 0.9635), so the
    section mesh does not lock. Tolerances: 2e-3 on the measured values, monotone in n_el.
    """
    r = {n: _incompressible_tip_ratio(0.499, 2, n) for n in (5, 10, 20, 40)}
    print("\nnu = 0.499, L/h = 20, L9: w / w_EB per B4 count", {n: round(v, 4) for n, v in r.items()})
    assert r[10] == pytest.approx(0.9635, abs=2e-3)
    assert r[40] == pytest.approx(0.9873, abs=2e-3)
    assert r[5] < r[10] < r[20] < r[40] < 1.0
    assert _incompressible_tip_ratio(0.25, 2, 10) == pytest.approx(0.9975, abs=2e-3)
    assert abs(_incompressible_tip_ratio(0.499, 1, 10) - r[10]) < 1e-3  # not the section mesh


def test_incompressible_material_is_refused():
    """nu = 0.5 has no displacement-based stiffness (lambda infinite): a clear InputError."""
    with pytest.raises(pc.InputError, match=r"nu = 0\.5.*open interval \(-1, 0\.5\)"):
        pc.IsotropicMaterial(E, 0.5)
