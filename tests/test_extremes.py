"""Numerical soundness at the extreme ends of every knob
(docs/results.md, "Numerical soundness at the extremes"): TE order up to 20, slenderness 1 to
1000, nearly incompressible material, PD horizons 1.5 to 6 and very fine grids, PD/FE modulus
ratios 1e-3 to 1e3, a PD zone one horizon thick, iterative solves, singular systems.

Sources: uniaxial tension (Timoshenko & Goodier, Theory of Elasticity, 1970, sec. 1-5: the
linear field u = (-nu x, y, -nu z) sigma / E is exact for every kinematics that contains the
linear in-plane terms); Euler-Bernoulli and Timoshenko cantilevers with k = 5/6 (Timoshenko
& Gere, Mechanics of Materials); exact Legendre integrals on a rectangle,
int_{-1}^{1} P_a P_b = 2 delta_ab / (2 a + 1) (Abramowitz & Stegun 22.2.10); the
rigid-body null space of bond-based PD (Silling 2000) and the multipliers as reactions
(docs/method/coupling.md: they balance the applied load).
"""

from __future__ import annotations

import copy
import re
from dataclasses import replace
from functools import cache

import numpy as np
import pytest
from mpi4py import MPI
from numpy.polynomial import legendre

import dolfinx_pdcuf as pc
from dolfinx_pdcuf.cuf.expansions import SectionIntegrals
from dolfinx_pdcuf.peridynamics import Box, PDBlock, PDZone, lattice_constants
from dolfinx_pdcuf.peridynamics.bonds import stencil_offsets

pytestmark = pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="serial section/beam/PD objects")

E, NU = 1.0e4, 0.25
MAT = pc.IsotropicMaterial(E, NU)

# ---------------------------------------------------------------------------- helpers
THIN, THICK = (100.0, 2.0, (2, 1)), (10.0, 10.0, (2, 2))  # width, height, L3 mesh divisions


def _rect(w: float, h: float, n: tuple[int, int], mat: pc.Material = MAT, element: str = "L3") -> pc.CrossSection:
    return pc.CrossSection.rectangle(w, h, mat, element=element, n=n)


def _tension_error(sec: pc.CrossSection, kin, w: float, h: float, L: float = 100.0,
                   mat: pc.IsotropicMaterial = MAT) -> float:
    """The error max |u - u_exact| / max |u_exact| of the bar in uniaxial tension sigma_yy = 1
    (symmetry supports, traction on the end y = L), at three points spread over the bar.
    """
    b = pc.Beam(sec, kin, pc.AxialMesh.uniform(0.0, L, 2, "B2"))
    sup = [pc.FixDofs(0.0, components=(1,)), pc.Symmetry("x"), pc.Symmetry("z")]
    sol = pc.BeamModel([b], sup, [pc.SurfaceTraction(L, None, traction=(0, 1.0, 0))]).solve()
    P = np.array([[w / 2, L, h / 2], [-0.3 * w, 40.0, 0.2 * h], [0.1 * w, 77.0, -0.4 * h]])
    exact = np.column_stack([-mat.nu * P[:, 0], P[:, 1], -mat.nu * P[:, 2]]) / mat.E
    return float(np.abs(sol.displacement(P) - exact).max() / np.abs(exact).max())


def _exact_legendre_integrals(ex: pc.TaylorExpansion, w: float, h: float) -> list[list[np.ndarray]]:
    """S[p][q] of the Legendre TE-N terms on a w x h rectangle centred at 0 by Gauss-Legendre
    quadrature (N + 2 points per direction: exact for the degree 2N products).
    """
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
    """One TE-N expansion per section (cached: a few per session)."""
    w, h, n = shape
    return pc.TaylorExpansion(_rect(w, h, n), N)


@cache
def _te_tension_error(shape: tuple, N: int) -> float:
    w, h, _ = shape
    ex = _taylor(shape, N)
    return _tension_error(ex.section, ex, w, h)


# ---------------------------------------------------------------------------- TE order up to 20
#: Round-off target of a problem the kinematics represents exactly: the bound eps * cond(K)
#: with cond(K) <= 6e6 (TE20 on 100 x 2, two B2 elements; 1.4e5 on 10 x 10); exact section
#: integrals give 4e-15, far inside it.
ROUND_OFF = 1e-9


@pytest.mark.parametrize("shape", [THIN, THICK], ids=["thin100x2", "thick10x10"])
def test_te20_section_mass_matrix_exact_and_well_conditioned(shape):
    """The Legendre TE terms are orthogonal on the bounding box: on a rectangle the section
    mass matrix is diagonal, w h / ((2a + 1)(2b + 1)), and its condition number for TE20 is
    exactly (2*10 + 1)^2 = 441 (a = b = 10 against a = b = 0), independent of the aspect
    ratio. Measured: entries exact to 5e-14 relative, cond 441 to 1e-10.
    """
    w, h, _ = shape
    ex = _taylor(shape, 20)
    M0 = ex.integrals(_all_cells(ex.section)).S[0][0]
    a, b = ex.exponents[:, 0], ex.exponents[:, 1]
    exact = np.diag(w * h / ((2 * a + 1) * (2 * b + 1)))
    assert ex.M == 231
    assert np.abs(M0 - exact).max() < 1e-12 * exact.max()
    assert np.linalg.cond(M0) == pytest.approx(441.0, rel=1e-10)


@pytest.mark.parametrize("shape", [THIN, THICK], ids=["thin100x2", "thick10x10"])
@pytest.mark.parametrize("N", [1, 10, 20])
def test_high_te_order_keeps_uniaxial_tension_exact(shape, N):
    """Uniaxial tension lies in TE1, so TE1, TE10 and TE20 must reproduce it to round-off:
    relative error below ROUND_OFF = 1e-9, the bound eps * cond(K) (measured: 1.2e-15 / 1.4e-15 /
    6.1e-15 on the thin section, 5e-16 / 5e-16 / 1.2e-15 on the thick one).
    """
    assert _te_tension_error(shape, N) < ROUND_OFF


@pytest.mark.parametrize("shape", [THIN, THICK], ids=["thin100x2", "thick10x10"])
def test_te20_section_integrals_match_exact_gauss_legendre(shape):
    """The package's TE20 section matrices (Gauss points on each mesh cell) against the exact
    tensor Gauss-Legendre integrals on the rectangle: every S[p][q] to 1e-12 of its largest
    entry (measured 2.2e-13 thin, 1.7e-13 thick). The earlier nodal interpolation into DG-20
    left 3.5e-11 here and a tension error of 2e-7.
    """
    w, h, _ = shape
    ex = _taylor(shape, 20)
    S = _exact_legendre_integrals(ex, w, h)
    G = ex.integrals(_all_cells(ex.section)).S
    for p in range(3):
        for q in range(3):
            assert np.abs(np.asarray(G[p][q]) - S[p][q]).max() < 1e-12 * np.abs(S[p][q]).max()


@pytest.mark.parametrize("shape", [THIN, THICK], ids=["thin100x2", "thick10x10"])
def test_te20_tension_given_exact_section_integrals(shape):
    """The beam assembly and the solve do not lose accuracy at TE20 (231 terms): with the
    section integrals computed exactly (Gauss-Legendre on the rectangle) the TE20 tension
    solution is exact to 1e-12 relative (measured 4e-15), although cond(K) is 6e6 (thin).
    """
    w, h, _ = shape
    ex = copy.copy(_taylor(shape, 20))  # shares the point evaluation, overrides the integrals
    S = _exact_legendre_integrals(ex, w, h)
    ex.integrals = lambda cells: SectionIntegrals(tuple(tuple(r) for r in S))  # one segment: all cells
    assert _tension_error(ex.section, ex, w, h) < 1e-12


# ---------------------------------------------------------------------------- slenderness 1 .. 1000
SLENDERNESS = (1, 3, 10, 30, 100, 300, 1000)


def _timoshenko_tip(L: float, a: float, mat: pc.IsotropicMaterial = MAT) -> float:
    """Tip deflection of a square cantilever under a unit end load: L^3/(3EI) + L/(k G A), k = 5/6."""
    return L**3 / (3 * mat.E * a**4 / 12) + L / (5.0 / 6.0 * mat.G * a * a)


def _tip(sec: pc.CrossSection, kin: str, L: float, n_el: int, element: str,
         poisson_correction: bool = False, mitc: bool | None = None) -> float:
    b = pc.Beam(sec, kin, pc.AxialMesh.uniform(0.0, L, n_el, element, mitc=mitc),
                poisson_correction=poisson_correction)
    m = pc.BeamModel([b], [pc.Clamp(0.0)], [pc.SurfaceTraction(L, None, total_force=(0.0, 0.0, -1.0))])
    return float(-m.solve().displacement([[0.0, L, 0.0]])[0, 2])


@cache
def _slenderness_table() -> dict[str, dict[int, float]]:
    """The ratio w / w_Timoshenko of TE2 (Poisson-corrected, the Timoshenko-consistent CUF beam)
    with 2 axial elements of each type, square 10 x 10, unit end load.
    """
    a = 10.0
    sec = _rect(a, a, (2, 2))
    return {el: {r: _tip(sec, "TE2", r * a, 2, el, poisson_correction=True, mitc=False) / _timoshenko_tip(r * a, a)
                 for r in SLENDERNESS} for el in ("B2", "B3", "B4")}


def test_slenderness_table_and_shear_locking():
    """Square cantilever, L/h = 1 .. 1000, TE2 with the Poisson correction, 2 untied elements.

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
    deflection; at L/h <= 3 the Timoshenko formula itself is not the 3D answer). B2 locks in
    shear: its ratio falls as 10 / (L/h)^2 (9.990, 9.999, 10.000 times (L/h)^-2 measured at
    L/h = 100, 300, 1000), 1e-5 at L/h = 1000. B3 (2 elements) settles at 0.9375 (= 15/16 to 4e-5 at L/h = 300) without
    falling further as L/h grows (no shear locking; two quadratic elements under-represent the
    cubic deflection). Tolerances: 1 % (B4, the issue's), the measured band for B3.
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


def test_slender_l9_cantilever_is_not_reported_singular():
    """A clamped L9 cantilever at L/h = 300 solves; it is within 2 % of Timoshenko (the
    scipy solution of the same system: 0.9815, the 3D anticlastic effect of the full law).
    """
    a, L = 10.0, 3000.0
    sec = _rect(a, a, (2, 2), element="L9")
    assert _tip(sec, "L9", L, 2, "B4") / _timoshenko_tip(L, a) == pytest.approx(1.0, abs=0.02)


# ---------------------------------------------------------------------------- nearly incompressible
def test_nearly_incompressible_tension_exact():
    """Poisson ratio nu = 0.499 (lambda / mu = 499): uniaxial tension stays exact for L9 to 1e-12 relative
    (measured 5e-14): the linear field has no volumetric constraint to lock.
    """
    mat = pc.IsotropicMaterial(E, 0.499)
    assert _tension_error(_rect(10.0, 10.0, (2, 2), mat, "L9"), "L9", 10.0, 10.0, mat=mat) < 1e-12


@cache
def _incompressible_tip_ratio(nu: float, n_section: int, n_el: int) -> float:
    """The ratio w / w_Euler-Bernoulli of an L9 cantilever, L/h = 20, n_el B4 elements."""
    a, L = 10.0, 200.0
    mat = pc.IsotropicMaterial(E, nu)
    sec = _rect(a, a, (n_section, n_section), mat, "L9")
    return _tip(sec, "L9", L, n_el, "B4") / (L**3 / (3 * E * a**4 / 12))


def test_nearly_incompressible_cantilever_locks_at_the_clamp():
    """Poisson ratio nu = 0.499, L9 cantilever L/h = 20 against Euler-Bernoulli (Saint-Venant:
    w does not depend on nu).

    Measured w / w_EB:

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
    """Poisson ratio nu = 0.5 has no displacement-based stiffness (lambda infinite): a clear InputError."""
    with pytest.raises(pc.InputError, match=r"nu = 0\.5.*open interval \(-1, 0\.5\)"):
        pc.IsotropicMaterial(E, 0.5)


# ---------------------------------------------------------------------------- PD horizon m = 1.5 .. 6
HORIZONS = (1.5, 2.0, 2.5, 3.0, 4.0, 5.0, 6.0)


@pytest.mark.parametrize("rule", ["none", "linear"])
@pytest.mark.parametrize("m", HORIZONS)
def test_lattice_constants_exist_and_are_stable(m, rule):
    """The periodic-bulk constants exist for every horizon from 1.5 to 6 and describe a stable
    cubic crystal: C11 - C12 > 0, C11 + 2 C12 > 0, C44 > 0 (Born criteria), with the bond-based
    Cauchy relation C12 = C44 to round-off, and E > 0, 0 < nu < 0.5 along an axis. Measured
    (units of E): C11 from 0.956 (m = 2, linear) to 1.822 (m = 1.5, none), nu 0.185 - 0.278.
    """
    L = lattice_constants(m, rule)
    vals = np.array([L.C11, L.C12, L.C44, L.E, L.K])
    assert np.all(np.isfinite(vals)) and np.all(vals > 0)
    assert L.C11 - L.C12 > 0.5 and L.C11 + 2 * L.C12 > 0 and L.C44 > 0.2
    assert L.C12 == pytest.approx(L.C44, rel=1e-12)
    assert 0.18 < L.nu < 0.28


@pytest.mark.parametrize("rule", ["none", "linear"])
def test_large_horizon_approaches_the_continuum(rule):
    """At m = 6 the lattice sums approach the continuum PMB values C11 = 1.2 E, C12 = 0.4 E
    (Silling & Askari 2005, nu = 1/4): within 8 % (measured: none +0.8 % / +6.2 %, linear
    -7.4 % / -4.7 %), against +52 % / +33 % (none) at m = 1.5.
    """
    L6, L15 = lattice_constants(6.0, rule), lattice_constants(1.5, rule)
    assert abs(L6.C11 / 1.2 - 1) < 0.08 and abs(L6.C12 / 0.4 - 1) < 0.08
    assert abs(L6.C11 / 1.2 - 1) < abs(L15.C11 / 1.2 - 1)


@pytest.mark.parametrize("rule", ["none", "linear"])
@pytest.mark.parametrize("m", [1.5, 6.0])
def test_pd_rigid_modes_in_null_space_at_extreme_horizons(m, rule):
    """A 5 x 6 x 7 block (210 particles; at m = 6 the horizon spans the whole block): K is
    symmetric, K R = 0 for the 6 rigid-body modes (1e-14 of |K| |R|, measured 8e-16) and
    there are exactly 6 zero eigenvalues: |lambda_1..6| < 1e-12 lambda_max (measured 2e-15),
    lambda_7 > 1e-3 lambda_max (measured 9e-3 at m = 1.5, 8e-2 at m = 6).
    """
    block = PDBlock(PDZone(Box((0.3, -1.0, 2.0), (5.3, 5.0, 9.0)), dx=1.0, E=E, m=m, partial_volume=rule))
    K = block.stiffness_scipy()
    scale = np.abs(K.data).max()
    assert abs(K - K.T).max() <= 1e-14 * scale
    R = block.rigid_body_modes()
    assert R.shape == (6, block.n_dofs)
    assert np.abs(K @ R.T).max() <= 1e-14 * scale * max(1.0, np.abs(R).max())
    ev = np.linalg.eigvalsh(K.toarray())
    assert np.abs(ev[:6]).max() < 1e-12 * ev[-1] and ev[6] > 1e-3 * ev[-1]


@pytest.mark.slow
def test_very_fine_grid_assembles():
    """336,000 particles (60 x 70 x 80 cells, dx = 0.5, m = 2): K^PD assembles from the grid
    stencil in about 1 s (1.8 GB peak here), with exactly the bond count of the stencil on a
    box, sum over offsets o of prod_i (n_i - |o_i|) / 2 = 5,216,656, and translations in its
    null space to 1e-14 (measured 1.4e-16).
    """
    n = np.array([60, 70, 80])
    block = PDBlock(PDZone(Box((0.0, 0.0, 0.0), tuple(0.5 * n)), dx=0.5, E=E, m=2.0))
    assert block.n_particles == 336_000
    o = stencil_offsets(2.0)
    o = o[np.any(o != 0, axis=1)]
    assert block.n_bonds == np.prod(n[None, :] - np.abs(o), axis=1).sum() // 2 == 5_216_656
    K = block.stiffness_scipy()
    scale = np.abs(K.data).max()
    for c in range(3):
        t = np.zeros((block.n_particles, 3))
        t[:, c] = 1.0
        assert np.abs(K @ t.ravel()).max() < 1e-14 * scale


# ---------------------------------------------------------------------------- PD/FE modulus ratio, S1 bar
P_BAR = 100.0
RATIOS = (1e-3, 1e-2, 1e-1, 1.0, 1e1, 1e2, 1e3)


def _bar_scene(E_pd: float, dx: float = 2.0, y1: float = 60.0, ends: tuple[float, ...] | None = None,
               layout: str = "node", interface: str = "layer", m: float = 3.0) -> pc.Scene:
    """S1 (dolfinx_pdcuf.scene.builtin.bar_scene) with the PD modulus as a free knob: bar 10 x 10 x 100,
    L9 (one element covering the section), B2 beams, PD core over 40 <= y <= y1, clamp at
    y = 0, 100 N axial on y = 100.
    """
    sec = pc.CrossSection.rectangle(10.0, 10.0, MAT, element="L9", n=(1, 1),
                                    footprints={"bar_pd": pc.Rect(-5, 5, -5, 5)})
    zone = pc.PDPart("bar_pd", (-5.0, 40.0, -5.0), (5.0, y1, 5.0), dx=dx, E=E_pd, m=m, layout=layout,
                     interface=interface)
    # tie_element_ends=False: the beam mesh as given (the default adds the tied layers' ends for stiff zones)
    return pc.Scene((pc.BeamPart("bar", sec, "L9", ends or (0.0, 40.0, y1, 100.0), "B2", tie_element_ends=False),),
                    (zone,),
                    (pc.Clamp(0.0),), (pc.SurfaceTraction(100.0, None, total_force=(0.0, P_BAR, 0.0)),),
                    name="S1")


@cache
def _bar_solutions(ratio: float):
    model = pc.build(_bar_scene(ratio * E))
    return model, model.solve("kkt"), model.solve("condensed")


def _check_coupled(model, sol, eq_tol: float) -> None:
    """Residuals at round-off and each interface passing the 100 N (atol 1e-8 P)."""
    info = sol.hybrid.info
    assert info.residual_equilibrium < eq_tol
    assert info.constraint_relative < 1e-12
    assert len(model.ties) == 2
    forces = sorted((sol.hybrid.interface_force(t) for t in range(2)), key=lambda f: f[1])
    np.testing.assert_allclose(forces, [[0, -P_BAR, 0], [0, P_BAR, 0]], rtol=0, atol=1e-8 * P_BAR)


def test_modulus_ratio_table():
    """PD/FE modulus ratio 1e-3 .. 1e3 (S1, dx = 2, m = 3, node layout, layer interface),
    printed with pytest -s.

    Measured (KKT vs condensed; residuals of sol.hybrid.info):

    ======  ========  ==========  =======  ========  ========  =========  =======  ========
    ratio   |dU|/|U|  |dlam|/lam  eq KKT   eq cond.  BU/U KKT  BU/U cond  scale s  u_y tip
    ======  ========  ==========  =======  ========  ========  =========  =======  ========
    1e-3    7.3e-11   1.2e-11     6.9e-12  6.6e-12   2.4e-14   1.5e-15    8.21e0   1.8353
    1e-2    5.9e-12   1.1e-12     5.1e-13  4.2e-13   2.7e-14   1.8e-15    8.21e1   0.19048
    1e-1    7.3e-13   1.6e-13     5.4e-14  9.9e-14   8.5e-15   1.5e-15    8.21e2   0.025989
    1       3.3e-14   6.8e-14     2.4e-14  4.3e-14   1.6e-14   1.3e-15    8.21e3   0.0094092
    1e1     1.8e-13   1.0e-13     9.1e-14  1.5e-13   8.1e-15   1.1e-15    8.21e4   0.0068595
    1e2     2.9e-13   2.6e-13     4.3e-13  5.5e-13   7.3e-15   1.1e-15    6.26e5   0.0035436
    1e3     5.8e-12   6.3e-13     8.3e-13  9.5e-13   6.7e-15   1.1e-15    6.26e6   0.00067345
    ======  ========  ==========  =======  ========  ========  =========  =======  ========

    The soft end (1e-3) loses most digits, still 1e8 below the 1e-8 asserted next; the KKT
    scale s (median diagonal of K) follows the PD modulus. Asserted here: the tip
    displacement falls monotonically with the PD modulus.
    """
    print("\nratio   |dU|/|U|  |dlam|/|lam|  eq_kkt    eq_cond   BU/U_kkt  BU/U_cond  scale     u_y(tip)")
    for r in RATIOS:
        model, k, c = _bar_solutions(r)
        dU = np.abs(k.hybrid.U - c.hybrid.U).max() / np.abs(k.hybrid.U).max()
        dl = np.abs(k.hybrid.lam - c.hybrid.lam).max() / np.abs(k.hybrid.lam).max()
        ik, ic = k.hybrid.info, c.hybrid.info
        print(f"{r:6.0e}  {dU:.1e}   {dl:.1e}       {ik.residual_equilibrium:.1e}   {ic.residual_equilibrium:.1e}   "
              f"{ik.constraint_relative:.1e}   {ic.constraint_relative:.1e}    {ik.scale:.2e}  "
              f"{k.fe.displacement([[0.0, 100.0, 0.0]])[0, 1]:.5g}")
    tips = [_bar_solutions(r)[1].fe.displacement([[0.0, 100.0, 0.0]])[0, 1] for r in RATIOS]
    assert all(t1 < t0 for t0, t1 in zip(tips, tips[1:]))


@pytest.mark.parametrize("ratio", RATIOS)
def test_modulus_ratio_kkt_and_condensed_agree(ratio):
    """Both routes solve the same well-posed system, each with backward error ~1e-16: U and
    lambda agree to 1e-8 relative (measured <= 7.3e-11, table above); the scaled KKT keeps the
    equilibrium residual below 1e-10 and |B U| / |U|_max below 1e-12 (measured <= 6.9e-12 and
    2.7e-14) over six decades of contrast; both interfaces carry the 100 N (atol 1e-6 N).
    """
    model, k, c = _bar_solutions(ratio)
    np.testing.assert_allclose(c.hybrid.U, k.hybrid.U, rtol=0, atol=1e-8 * np.abs(k.hybrid.U).max())
    np.testing.assert_allclose(c.hybrid.lam, k.hybrid.lam, rtol=0, atol=1e-8 * np.abs(k.hybrid.lam).max())
    for sol in (k, c):
        _check_coupled(model, sol, 1e-10)


def test_stiff_pd_zone_holds_the_coarse_beam_element():
    """Stiff limit (ratio 1e3): the tied layer (one horizon, 6 mm, into each beam) lies in the
    beam's single B2 element, whose strain is constant, so the stiff PD bonds from the core to
    the tied particles hold the whole 40 mm element: the tip moves 6.7e-4 (measured), far below
    the 8.0e-3 the two free 40 mm beams alone stretch (P L / (E A)). Giving the tied layers
    their own elements (ends at 34 and 66) leaves 68 mm of free beam: P 68 / (E A) = 6.8e-3,
    measured 6.3e-3 (within 10 %). A discretisation effect to know, not a solver error.
    """
    _, coarse, _ = _bar_solutions(1e3)
    fine = pc.build(_bar_scene(1e3 * E, ends=(0.0, 34.0, 40.0, 60.0, 66.0, 100.0))).solve("kkt")
    u_coarse = coarse.fe.displacement([[0.0, 100.0, 0.0]])[0, 1]
    u_fine = fine.fe.displacement([[0.0, 100.0, 0.0]])[0, 1]
    assert u_coarse < 0.1 * P_BAR * 80.0 / (E * 100.0)
    assert u_fine == pytest.approx(P_BAR * 68.0 / (E * 100.0), rel=0.1)
    # BeamPart(tie_element_ends=True) adds exactly those ends (zone faces -+ the 6 mm tie depth).
    scene = _bar_scene(1e3 * E)
    auto = replace(scene, beams=(replace(scene.beams[0], tie_element_ends=True),))
    model = pc.build(auto)
    assert [b.axial.ends for b in model.beams] == [(0.0, 34.0, 40.0), (60.0, 66.0, 100.0)]
    u_auto = model.solve("kkt").fe.displacement([[0.0, 100.0, 0.0]])[0, 1]
    assert u_auto == pytest.approx(u_fine, rel=1e-10)


# ---------------------------------------------------------------------------- one-horizon zone, iterations
@cache
def _thin_zone(layout: str, interface: str):
    model = pc.build(_bar_scene(E, dx=1.0, y1=43.0, layout=layout, interface=interface))
    return model, {r: model.solve(r) for r in ("kkt", "condensed", "condensed-gamg")}


@pytest.mark.parametrize("layout, interface", [("node", "layer"), ("cell", "layer"), ("node", "face")])
def test_pd_zone_one_horizon_thick(layout, interface):
    """A PD zone only one horizon long (3 dx at m = 3, 40 <= y <= 43): every particle feels
    both interfaces. The three routes agree (direct: 1e-8, CG + GAMG at ksp_rtol 1e-12: 1e-8
    on U), the residuals stay at round-off (equilibrium < 1e-10, measured <= 2.6e-11 for GAMG,
    8e-14 direct; |BU|/|U| < 1e-12, measured <= 1.1e-14) and both interfaces carry the 100 N.
    """
    model, sols = _thin_zone(layout, interface)
    k = sols["kkt"]
    for sol in sols.values():
        np.testing.assert_allclose(sol.hybrid.U, k.hybrid.U, rtol=0, atol=1e-8 * np.abs(k.hybrid.U).max())
        _check_coupled(model, sol, 1e-10)


def test_iterative_route_reports_iterations():
    """Route "condensed-gamg" (CG + GAMG with the rigid-body near null space) reports its
    iteration count: measured 26 on the one-horizon zone; asserted 1 < its < 200, while the
    direct routes do one application of the factorisation.
    """
    _, sols = _thin_zone("node", "layer")
    its = sols["condensed-gamg"].hybrid.info.solve.iterations
    print(f"\nCG + GAMG iterations: {its}")
    assert 1 < its < 200
    assert sols["condensed-gamg"].hybrid.info.solve.options.get("ksp_type") == "cg"
    assert sols["kkt"].hybrid.info.solve.iterations <= 1


# ---------------------------------------------------------------------------- singular systems
def _free_beam(kin: str = "L4", supports=(), load=(0.0, 100.0, 0.0), n_el: int = 2) -> pc.BeamModel:
    sec = pc.CrossSection.rectangle(10.0, 10.0, MAT, element="L9" if kin == "L9" else "L4", n=(1, 1))
    b = pc.Beam(sec, kin, pc.AxialMesh.uniform(0.0, 100.0, n_el, "B2"))
    return pc.BeamModel([b], list(supports), [pc.SurfaceTraction(100.0, None, total_force=load)])


@pytest.mark.parametrize("kin", ["TE1", "TE3", "L4"])
def test_unsupported_beam_is_refused(kin):
    with pytest.raises(pc.InputError, match="no supports.*add e.g. Clamp"):
        _free_beam(kin).solve()


@pytest.mark.parametrize("kin", ["TE1", "TE2", "L4", "L9"])
def test_axially_supported_beam_is_singular(kin):
    """Only u_y fixed at y = 0: translations in x and z and the twist are free. The supports are
    checked against the beam's rigid-body modes before any factorisation, and the error names
    the free motions.
    """
    with pytest.raises(pc.SingularSystemError, match=r"leave 3 rigid-body motion\(s\) free \(translation along x, "
                       r"translation along z, rotation about y\)"):
        _free_beam(kin, [pc.FixDofs(0.0, components=(1,))]).solve()


@pytest.mark.parametrize("kin", ["TE3", "TE4"])
def test_axially_supported_beam_lateral_load_is_singular(kin):
    """A load with a component along a free rigid motion makes the singular system
    inconsistent: the residual check reports it (SingularSystemError).
    """
    with pytest.raises(pc.SingularSystemError, match="singular"):
        _free_beam(kin, [pc.FixDofs(0.0, components=(1,))], load=(0.0, 0.0, 1.0)).solve()


@pytest.mark.parametrize("kin", ["TE3", "TE4"])
def test_axially_supported_taylor_beam_is_singular(kin):
    model = _free_beam(kin, [pc.FixDofs(0.0, components=(1,))])
    try:
        sol = model.solve()
    except pc.SingularSystemError:
        return
    u = sol.displacement([[0.0, 100.0, 0.0]])[0]
    raise AssertionError(f"{kin}: singular system solved without error, tip displacement {u}")


def test_floating_pd_zone_is_refused():
    """A PD zone tied to nothing floats (6 rigid modes of K^PD): HybridModel refuses it before
    any assembly, naming the zone and the fix.
    """
    sec = pc.CrossSection.rectangle(10.0, 10.0, MAT, element="L4", n=(1, 1))
    bm = pc.BeamModel([pc.Beam(sec, "TE1", pc.AxialMesh((0.0, 40.0), "B2"))], [pc.Clamp(0.0)], [])
    block = PDBlock(PDZone(Box((-5, 40, -5), (5, 50, 5)), dx=1.0, E=E, m=3, name="z"))
    with pytest.raises(pc.InputError, match=r"PD zone 'z' \(block 0\) is tied to no beam, so it floats"):
        pc.HybridModel(bm, [block], [])
    unsupported = pc.BeamModel([pc.Beam(sec, "TE1", pc.AxialMesh((0.0, 40.0), "B2"))], [], [])
    with pytest.raises(pc.InputError, match="no supports"):
        pc.HybridModel(unsupported, [block], [pc.Tie(block=0, beam=unsupported.beams[0].name, thickness=3.0)])


@pytest.mark.parametrize("r", [3, 10, 100])
def test_b2_locking_warning_estimates_the_measured_ratio(r):
    """A transversely loaded untied B2 mesh warns, and its estimate 1 / (1 + 0.4 (Le/h)^2) is the measured ratio.

    Source: the slenderness table above (TE2 + Poisson correction, two elements, square 10 x 10)
    against Timoshenko, with B4 at the same L/h dividing out the 3D effect; tolerance 3 %.
    """
    a = 10.0
    sec = _rect(a, a, (2, 2))
    with pytest.warns(UserWarning, match=r"B2 elements .* lock in shear.*B3 or B4") as rec:
        w2 = _tip(sec, "TE2", r * a, 2, "B2", poisson_correction=True, mitc=False)
    estimate = float(re.search(r"about ([0-9.e-]+) of the converged", str(rec[0].message)).group(1))
    w4 = _tip(sec, "TE2", r * a, 2, "B4", poisson_correction=True)
    assert estimate == pytest.approx(w2 / w4, rel=0.03)


def test_b2_in_tension_and_b4_do_not_warn():
    """Axial load (the S1 bar's case) does not lock B2; B4 never warns."""
    import warnings

    a = 10.0
    sec = _rect(a, a, (2, 2))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        b = pc.Beam(sec, "TE1", pc.AxialMesh.uniform(0.0, 1000.0, 2, "B2"))
        pc.BeamModel([b], [pc.Clamp(0.0)], [pc.SurfaceTraction(1000.0, None, total_force=(0.0, 1.0, 0.0))])
        _tip(sec, "TE2", 1000.0, 2, "B4", poisson_correction=True)


@cache
def _mitc_ratio(r: int, n: int, element: str, mitc: bool) -> float:
    a = 10.0
    sec = _rect(a, a, (2, 2))
    b = pc.Beam(sec, "TE2", pc.AxialMesh.uniform(0.0, r * a, n, element, mitc=mitc), poisson_correction=True)
    m = pc.BeamModel([b], [pc.Clamp(0.0)], [pc.SurfaceTraction(r * a, None, total_force=(0.0, 0.0, -1.0))])
    return float(-m.solve().displacement([[0.0, r * a, 0.0]])[0, 2]) / _timoshenko_tip(r * a, a)


@pytest.mark.parametrize("r", [10, 100, 1000])
@pytest.mark.parametrize("n", [2, 4, 10])
def test_mitc_b2_does_not_lock(r, n):
    """Tied shear strains (MITC): B2 gives the linear Timoshenko element's 1 - 1/(4 n^2) of the
    exact tip deflection at every slenderness (measured 0.93750 / 0.98437 / 0.99750 at L/h = 1000
    for n = 2 / 4 / 10; untied: 1e-5 / 4e-5 / 2.5e-4). Tolerance: 1e-3 for L/h >= 100, 5e-3 at
    L/h = 10 (the 3D effect B4 shows there, 0.9988); within 1 % from L/h = 10 with 10 elements.
    """
    ratio = _mitc_ratio(r, n, "B2", True)
    assert ratio == pytest.approx(1.0 - 1.0 / (4 * n * n), abs=1e-3 if r >= 100 else 5e-3)
    if n == 10:
        assert ratio > 0.99
    if r >= 100:  # the same mesh untied is locked: below 3 % of the deflection
        assert _mitc_ratio(r, n, "B2", False) < 0.03


@pytest.mark.parametrize("r", [10, 100])
def test_mitc_b3_reaches_b4_and_b4_is_unchanged(r):
    """B3 with tying matches B4 to 1e-5 with two elements (untied it settles at 15/16); tying
    leaves B4, which does not lock, unchanged to 1e-6.
    """
    b4 = _mitc_ratio(r, 2, "B4", False)
    assert _mitc_ratio(r, 2, "B3", True) == pytest.approx(b4, abs=1e-5)
    assert _mitc_ratio(r, 2, "B4", True) == pytest.approx(b4, abs=1e-6)


@pytest.mark.parametrize("element", ["B2", "B3", "B4"])
def test_mitc_patch_tension_and_rigid_modes(element):
    """Tying keeps the patch tests: uniaxial tension exact (1e-10) and the six rigid-body modes in
    the null space of K (|K R| <= 1e-10 |K| |R|).
    """
    sec = _rect(10.0, 10.0, (2, 2))
    for kin in ("TE2", "L3"):
        b = pc.Beam(sec, kin, pc.AxialMesh.uniform(0.0, 100.0, 3, element, mitc=True))
        R = pc.cuf.beam.beam_rigid_modes(b, (0.0, 0.0, 0.0))
        K = b.stiffness()
        assert np.abs(K @ R.T).max() <= 1e-10 * abs(K).max() * np.abs(R).max()
        sup = [pc.FixDofs(0.0, components=(1,)), pc.Symmetry("x"), pc.Symmetry("z")]
        sol = pc.BeamModel([b], sup, [pc.SurfaceTraction(100.0, None, traction=(0, 1.0, 0))]).solve()
        u = sol.displacement([[3.0, 100.0, 2.0], [-4.0, 40.0, -1.0]])
        exact = np.array([[-MAT.nu * 3.0, 100.0, -MAT.nu * 2.0], [MAT.nu * 4.0, 40.0, MAT.nu * 1.0]]) / MAT.E
        assert np.abs(u - exact).max() <= 1e-10 * np.abs(exact).max()


def test_mitc_default_ties_b2_and_b3_only():
    """``mitc=None`` (the default) ties B2 and B3 (they lock or lag untied) and leaves B4 untied."""
    assert [pc.AxialMesh((0.0, 1.0), el).mitc for el in ("B2", "B3", "B4")] == [True, True, False]
    assert pc.AxialMesh.uniform(0.0, 1.0, 2, "B2", mitc=False).mitc is False
    assert pc.AxialMesh((0.0, 1.0), "B4", mitc=True).mitc is True


def test_default_b2_does_not_lock():
    """The default B2 mesh is tied: 10 elements at L/h = 100 within 1 % of Timoshenko, no warning."""
    import warnings

    a = 10.0
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        w = _tip(_rect(a, a, (2, 2)), "TE2", 100 * a, 10, "B2", poisson_correction=True)
    assert w / _timoshenko_tip(100 * a, a) == pytest.approx(1.0, abs=0.01)


def test_mitc_mesh_does_not_warn():
    import warnings

    sec = _rect(10.0, 10.0, (2, 2))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        b = pc.Beam(sec, "TE2", pc.AxialMesh.uniform(0.0, 1000.0, 2, "B2", mitc=True), poisson_correction=True)
        pc.BeamModel([b], [pc.Clamp(0.0)], [pc.SurfaceTraction(1000.0, None, total_force=(0.0, 0.0, -1.0))])
    with pytest.raises(pc.InputError, match="mitc"):
        pc.AxialMesh((0.0, 1.0), "B2", mitc="yes")
