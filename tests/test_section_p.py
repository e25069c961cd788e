"""Section p-refinement: Lagrange of any degree (LP<p>) and hierarchical Legendre (HL<p>).

Sources: polynomial reproduction (a degree-p space on straight-sided cells holds x^a z^b,
a + b <= p, exactly; Q_p also every a, b <= p; the trunk space of HL also x^p z and x z^p
but not x^2 z^2 at p = 3: Szabo & Babuska, Finite Element Analysis, Wiley 1991, ch. 6);
section integrals against the closed forms of a rectangle and an I-section; the slender
cantilever against Euler-Bernoulli (Timoshenko & Goodier, Theory of Elasticity, 1970);
symmetry and joints against the whole / single-kinematics model of the same span.
"""

from __future__ import annotations

import h5py
import numpy as np
import pytest
from mpi4py import MPI

import dolfinx_pdcuf as pc
from dolfinx_pdcuf.cuf.expansions import HierarchicalLegendreExpansion, LagrangePExpansion
from dolfinx_pdcuf.errors import InputError
from dolfinx_pdcuf.io import xdmf as output
from dolfinx_pdcuf.scene.builtin import bar_scene

pytestmark = pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="serial section/beam objects")

E, NU = 1.0e4, 0.25
MAT = pc.IsotropicMaterial(E, NU)
#: Round-off bound of reproduced fields (values O(1) on the section).
EXACT = 1e-11


def _interpolant(ex, f):
    from dolfinx import fem  # after dolfinx_pdcuf (it loads MPI first)

    u = fem.Function(ex.V)
    u.interpolate(f)
    return np.asarray(u.x.array[: ex.M])


def _points(section: pc.CrossSection, n: int = 200, seed: int = 0) -> np.ndarray:
    lo, hi = section.bounding_box()
    p = np.random.default_rng(seed).uniform(lo, hi, size=(n, 2))
    return p[section.locate(p) >= 0]


def _max_error(ex, a: int, b: int, pts: np.ndarray) -> tuple[float, float]:
    """Largest error of the interpolant of (x/10)^a (z/5)^b and of its x-derivative at pts."""
    f = lambda x: (x[0] / 10.0) ** a * (x[1] / 5.0) ** b  # noqa: E731
    c = _interpolant(ex, f)
    F, Fx, _ = ex.evaluate(pts, derivatives=True)
    x, z = pts[:, 0] / 10.0, pts[:, 1] / 5.0
    dfx = a / 10.0 * x ** max(a - 1, 0) * z ** b
    return float(np.abs(F @ c - f(pts.T)).max()), float(np.abs(Fx @ c - dfx).max())


# --------------------------------------------------------------------------- reproduction
#: Few distinct (space, cell, geometry) triples: each compiles its section forms once (seconds).
CASES = [("LP", 4, "L4"), ("LP", 4, "L3"), ("LP", 3, "L9"), ("HL", 3, "L4")]


@pytest.mark.parametrize("family,p,element", CASES)
def test_polynomials_of_degree_p_exact_and_p_plus_1_not(family, p, element):
    """x^a z^b, a + b <= p, and its derivative exact at random points (2 x 2 cells of 10 x 5,
    curved-capable L9 geometry included); x^(p+1) not (error > 1e-4 of its O(1) values).
    Q_p (LP on quadrilaterals) also holds x^p z^p, HL the superlinear x^p z and x z^p.
    """
    s = pc.CrossSection.rectangle(20.0, 10.0, MAT, element=element, n=(2, 2), center=(3.0, -1.0))
    ex = pc.make_expansion(s, f"{family}{p}")
    assert ex.name == f"{family}{p}" and ex.degree == p
    pts = _points(s)
    exact = [(p - b, b) for b in range(p + 1)] + [(0, 0), (1, 0)]
    if family == "LP" and s.cell_type == "quadrilateral":
        exact.append((p, p))
    if family == "HL":
        exact += [(p, 1), (1, p)]
    for a, b in exact:
        e0, e1 = _max_error(ex, a, b, pts)
        assert e0 < EXACT and e1 < EXACT, (a, b, e0, e1)
    assert _max_error(ex, p + 1, 0, pts)[0] > 1e-4
    if family == "HL" and p >= 2:
        assert _max_error(ex, 2, p, pts)[0] > 1e-4  # degree p + 2, not superlinear: not in the trunk space


def test_term_counts():
    """M of one cell: (p + 1)^2 for Q_p, 4 + 4(p - 1) + (p - 2)(p - 3)/2 for the trunk space (p >= 2)."""
    s = pc.CrossSection.rectangle(10.0, 10.0, MAT, element="L4", n=(1, 1))
    assert pc.make_expansion(s, "LP4").M == 25 and pc.make_expansion(s, "HL3").M == 12
    for p in (2, 3, 4, 7):  # the spaces alone (no forms to compile)
        assert _space_dim("Lagrange", p) == (p + 1) ** 2
        assert _space_dim("S", p) == 4 + 4 * (p - 1) + max(0, (p - 2) * (p - 3) // 2)


def _space_dim(family: str, p: int) -> int:
    import basix

    fam = basix.ElementFamily.P if family == "Lagrange" else basix.ElementFamily.serendipity
    kw = {"lagrange_variant": basix.LagrangeVariant.gll_warped} if family == "Lagrange" else {
        "lagrange_variant": basix.LagrangeVariant.legendre, "dpc_variant": basix.DPCVariant.legendre}
    return basix.create_element(fam, basix.CellType.quadrilateral, p, **kw).dim


# --------------------------------------------------------------------------- integrals
@pytest.mark.parametrize("kin,element", [("LP4", "L4"), ("HL3", "L4"), ("LP4", "L3")])
def test_section_integrals_closed_form(kin, element):
    """Rectangle b x h centred at (xc, zc): area b h, first moments A xc, A zc, second moments
    b h^3/12 + A zc^2, h b^3/12 + A xc^2, product A xc zc, int (d/dx x)^2 = A, and the degree-2p
    products int x^2p dA, int (x^p z)^2 dA (HL's superlinear term) and int (d/dx x^p)^2 dA, all
    to 1e-12: the quadrature is exact for 2p.
    """
    b, h, xc, zc = 12.0, 8.0, 2.0, -3.0
    x0, x1, z0, z1 = xc - b / 2, xc + b / 2, zc - h / 2, zc + h / 2
    s = pc.CrossSection.rectangle(b, h, MAT, element=element, n=(3, 2), center=(xc, zc))
    ex = pc.make_expansion(s, kin)
    p = ex.degree
    cells = np.arange(s.num_cells, dtype=np.int32)
    S = ex.integrals(cells).S
    one = ex.constant_coefficients()
    cx = _interpolant(ex, lambda x: x[0])
    cz = _interpolant(ex, lambda x: x[1])
    cp = _interpolant(ex, lambda x: (x[0] / 6.0) ** p)
    cpz = _interpolant(ex, lambda x: (x[0] / 6.0) ** p * x[1] / 4.0)
    A = b * h

    def mono(k, ell):  # int x^k z^ell dA
        return (x1 ** (k + 1) - x0 ** (k + 1)) / (k + 1) * (z1 ** (ell + 1) - z0 ** (ell + 1)) / (ell + 1)

    got = [one @ S[0][0] @ one, ex.term_integrals(cells) @ cx, ex.term_integrals(cells) @ cz,
           cz @ S[0][0] @ cz, cx @ S[0][0] @ cx, cx @ S[0][0] @ cz, cx @ S[1][1] @ cx, cz @ S[2][2] @ cz,
           cx @ S[1][2] @ cz, cp @ S[0][0] @ cp, cp @ S[1][1] @ cp]
    want = [A, A * xc, A * zc, b * h**3 / 12 + A * zc**2, h * b**3 / 12 + A * xc**2, A * xc * zc, A, A, A,
            mono(2 * p, 0) / 6.0 ** (2 * p), p**2 * mono(2 * p - 2, 0) / 6.0 ** (2 * p)]
    if kin.startswith("HL") or element == "L4":
        got.append(cpz @ S[0][0] @ cpz)
        want.append(mono(2 * p, 2) / 6.0 ** (2 * p) / 16.0)
    np.testing.assert_allclose(got, want, rtol=1e-12)


def test_i_section_inertia_on_one_cell_per_wall():
    """I-section 100 x 80, walls 10 (S2), one cell through each wall: I_xx = (80 * 100^3 - 70 * 80^3)/12."""
    s = pc.CrossSection.i_section(100.0, 80.0, 10.0, 10.0, MAT, element="L4", mesh_size=10.0)
    want = (80.0 * 100.0**3 - 70.0 * 80.0**3) / 12.0
    for kin in ("LP4", "HL3"):
        ex = pc.make_expansion(s, kin)
        cz = _interpolant(ex, lambda x: x[1])
        got = cz @ ex.integrals(np.arange(s.num_cells, dtype=np.int32)).S[0][0] @ cz
        assert got == pytest.approx(want, rel=1e-12)


def test_mass_matrix_conditioning_gll_vs_equispaced():
    """Degree p = 8 on one square cell (10 x 10): cond of int F_s F_tau is 2.8e2 with GLL-warped nodes,
    4.8e4 with equispaced ones (measured with LagrangePExpansion(section, 8, variant); p = 12: 5.3e2
    against 2.3e8; HL8 9.0e3; on one triangle p = 8: 1.9e2 against 1.6e3). LP8 must stay below 1e3
    and 100 times below the equispaced mass matrix of the same cell (basix, Gauss degree 16).
    """
    import basix

    s = pc.CrossSection.rectangle(10.0, 10.0, MAT, element="L4", n=(1, 1))
    ex = LagrangePExpansion(s, 8)
    gll = np.linalg.cond(ex.integrals(np.arange(s.num_cells, dtype=np.int32)).S[0][0].toarray())
    X, w = basix.make_quadrature(basix.CellType.quadrilateral, 16)
    el = basix.create_element(basix.ElementFamily.P, basix.CellType.quadrilateral, 8,
                              basix.LagrangeVariant.equispaced)
    phi = el.tabulate(0, X)[0, :, :, 0]
    equi = np.linalg.cond(phi.T @ (w[:, None] * phi))
    assert gll == pytest.approx(2.8e2, rel=0.05) and equi == pytest.approx(4.8e4, rel=0.05)
    assert gll < 1e3 and equi > 100 * gll


# --------------------------------------------------------------------------- beams
def _tip(section: pc.CrossSection, kin, L: float, n_el: int = 10, supports=None, scale: float = 1.0) -> float:
    b = pc.Beam(section, kin, pc.AxialMesh.uniform(0.0, L, n_el, "B4"))
    m = pc.BeamModel([b], supports or [pc.Clamp(0.0)],
                     [pc.SurfaceTraction(L, None, total_force=(0.0, 0.0, -scale))])
    return float(-m.solve().displacement([[0.0, L, 0.0]])[0, 2])


@pytest.mark.parametrize("kin", ["LP4", "HL3"])
def test_cantilever_euler_bernoulli(kin):
    """Square 10 x 10 cantilever, L = 1000, one section cell: Euler-Bernoulli P L^3 / (3 E I)
    within 0.5 % (as L9, tests/test_beam.py), and within 5e-4 of L9 on 2 x 2 cells.
    """
    a, L = 10.0, 1000.0
    w_eb = L**3 / (3 * E * a**4 / 12)
    w = _tip(pc.CrossSection.rectangle(a, a, MAT, element="L4", n=(1, 1)), kin, L)
    assert w / w_eb == pytest.approx(1.0, abs=5e-3)
    assert w == pytest.approx(_tip(pc.CrossSection.rectangle(a, a, MAT, element="L9", n=(2, 2)), "L9", L), rel=5e-4)


def test_lp_symmetry_half_model_equals_whole():
    """LP4 nodal symmetry: the half section 0 <= x <= 5 with Symmetry('x', 0) and half the load
    deflects as the whole section (2 x 1 cells) with the whole load.
    """
    L = 100.0
    whole = _tip(pc.CrossSection.rectangle(10.0, 10.0, MAT, element="L4", n=(2, 1)), "LP4", L, n_el=4)
    half_s = pc.CrossSection.rectangle(5.0, 10.0, MAT, element="L4", n=(1, 1), center=(2.5, 0.0))
    half = _tip(half_s, "LP4", L, n_el=4, supports=[pc.Clamp(0.0), pc.Symmetry("x", 0.0)], scale=0.5)
    assert half == pytest.approx(whole, rel=1e-9)


def test_hl_symmetry_and_triangles_refused_clearly():
    """HL is not nodal: a symmetry plane x or z raises naming the cure; triangles raise naming LP."""
    s = pc.CrossSection.rectangle(10.0, 10.0, MAT, element="L4", n=(2, 1))
    b = pc.Beam(s, "HL3", pc.AxialMesh.uniform(0.0, 50.0, 2, "B4"))
    m = pc.BeamModel([b], [pc.Clamp(0.0), pc.Symmetry("x", 0.0)],
                     [pc.SurfaceTraction(50.0, None, total_force=(0.0, 0.0, -1.0))])
    with pytest.raises(InputError, match="HL3 expansion's terms are hierarchical Legendre.*LP3"):
        m.solve()
    with pytest.raises(InputError, match="needs a section meshed with quadrilaterals.*use LP3"):
        pc.make_expansion(pc.CrossSection.rectangle(10.0, 10.0, MAT, element="L3", n=(1, 1)), "HL3")


@pytest.mark.parametrize("name,match", [("LP0", "must be >= 1"), ("HL-2", "must be >= 1"),
                                        ("LPX", "expected LP followed by the order"), ("HL", "expected HL")])
def test_registry_names(name, match):
    """LP<p>, HL<p> are ordered families beside the exact L9/L16; bad orders name the rule."""
    from dolfinx_pdcuf.cuf.expansions import expansion_kind

    s = pc.CrossSection.rectangle(10.0, 10.0, MAT, element="L4", n=(1, 1))
    assert expansion_kind("L9") == (expansion_kind("L9")[0], None) and expansion_kind("L9")[0].name == "L9"
    assert expansion_kind("lp12")[0].name == "LP" and expansion_kind("lp12")[1] == 12
    assert expansion_kind("HL3")[0].nodal is False and expansion_kind("LP3")[0].nodal is True
    assert isinstance(pc.make_expansion(s, "lp4"), LagrangePExpansion)
    assert isinstance(pc.make_expansion(s, "hl3"), HierarchicalLegendreExpansion)
    assert "LP<N>" in pc.expansion_names() and "HL<N>" in pc.expansion_names()
    with pytest.raises(InputError, match=match):
        pc.make_expansion(s, name)


def test_joint_reactions_and_output(tmp_path):
    """HL3 (clamped half) joined to LP4 (tip half): the cantilever equals one-piece LP4 within
    1e-3 (the joint's L2 projection onto the coarse HL3 trace), the clamp's reaction balances the
    load (constant_coefficients: the interpolant of 1), and the XDMF output of both pieces holds
    the tip deflection.
    """
    L, P = 200.0, 2.0
    s = pc.CrossSection.rectangle(10.0, 10.0, MAT, element="L4", n=(1, 1))
    one = _tip(s, "LP4", L, n_el=4, scale=P)
    scene = pc.Scene((pc.BeamPart("b", s, ((0.0, 100.0, "HL3"), (100.0, L, "LP4")), tuple(np.linspace(0, L, 5)),
                                  "B4"),), (), (pc.Clamp(0.0),),
                     (pc.SurfaceTraction(L, None, total_force=(0.0, 0.0, -P)),))
    sol = pc.build(scene).solve().fe
    w = -sol.displacement([[0.0, L, 0.0]])[0, 2]
    assert w == pytest.approx(one, rel=1e-3)
    np.testing.assert_allclose(sol.reaction(0.0), [0.0, 0.0, P], atol=1e-9 * P)
    written = output.write_beam_xdmf(sol, tmp_path)
    assert len(written) == 2
    with h5py.File(written[sol.model.beams[-1].name][1], "r") as f:
        uz = f["Function/u/0"][:][:, 2]
    assert -uz.min() == pytest.approx(w, rel=1e-3)


def test_coupled_bar_with_lp_sections():
    """S1 bar with a PD zone (dx = 2, m = 2): ties and the hybrid solve run with LP sections. LP2
    on the L4 cell is L9's space (Q2 on the same square): the same tip displacement to 1e-9. LP4
    (Q4, a richer section at the tied faces) measured 0.86 % below L9 (TE1 and L4: 0.71 %);
    asserted within 2 %.
    """
    tip = {}
    for kin in ("LP2", "LP4", "L9"):
        case = bar_scene(kinematics=kin, dx=2.0, m=2.0, layout="cell")
        tip[kin] = pc.build(case.scene).solve(route="kkt").fe.displacement([case.points["tip"]])[0][1]
    assert tip["L9"] > 0
    assert tip["LP2"] == pytest.approx(tip["L9"], rel=1e-9)
    assert tip["LP4"] == pytest.approx(tip["L9"], rel=2e-2)
