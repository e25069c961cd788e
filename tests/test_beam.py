"""Verification of the refined CUF beam elements.

Sources: uniaxial tension and Euler-Bernoulli/Timoshenko cantilevers (Timoshenko & Goodier,
Theory of Elasticity, 1970); the Poisson-locking factor of TE1 with the full 3D law and its
correction (Carrera, Giunta & Petrolo, Beam Structures, Wiley 2011, sec. 3.3); Saint-Venant
torsion of a square, J = 0.1406 a^4 (Timoshenko & Goodier, table in sec. 109).
"""

from __future__ import annotations

import numpy as np
import pytest
from mpi4py import MPI

import dolfinx_pdcuf as pc
from dolfinx_pdcuf.cuf.quadrature import patch_quadrature

pytestmark = pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="serial section/beam objects")

E, NU = 1.0e4, 0.25
MAT = pc.IsotropicMaterial(E, NU)


def _section(kin: str, a: float = 10.0, n: int = 2) -> pc.CrossSection:
    el = kin if kin.startswith("L") else "L3"
    return pc.CrossSection.rectangle(a, a, MAT, element=el, n=(n, n))


def _fit_field(beam: pc.Beam, field) -> np.ndarray:
    """Generalised dofs of a displacement field that lies in the beam's span (least squares)."""
    pts, _ = patch_quadrature(beam.section, None, degree=6)
    U = np.zeros(beam.used.size).reshape(beam.axial.num_nodes, beam.M, 3)
    F = beam.expansion.evaluate(pts)[0].toarray()
    for i, y in enumerate(beam.axial.nodes):
        P = np.column_stack([pts[:, 0], np.full(len(pts), y), pts[:, 1]])
        U[i] = np.linalg.lstsq(F, field(P), rcond=None)[0]
    return U.ravel()[beam.used]


def _cantilever_tip(kin: str, L: float, a: float = 10.0, poisson_correction: bool = False, n_el: int = 10) -> float:
    s = _section(kin, a)
    b = pc.Beam(s, kin, pc.AxialMesh.uniform(0.0, L, n_el, "B4"), poisson_correction=poisson_correction)
    m = pc.BeamModel([b], [pc.Clamp(0.0)], [pc.SurfaceTraction(L, None, total_force=(0.0, 0.0, -1.0))])
    return float(-m.solve().displacement([[0.0, L, 0.0]])[0, 2])


@pytest.mark.parametrize("kin", ["TE1", "TE3", "L4", "L9"])
def test_stiffness_symmetric_with_six_rigid_modes(kin):
    """K = K^T and the 6 rigid-body motions of a free beam have zero energy."""
    b = pc.Beam(_section(kin), kin, pc.AxialMesh.uniform(0.0, 50.0, 3, "B3"))
    K = b.stiffness()
    scale = abs(K).max()
    assert abs(K - K.T).max() <= 1e-12 * scale
    modes = [lambda P, c=c: np.tile(np.eye(3)[c], (len(P), 1)) for c in range(3)]
    for w in np.eye(3):
        modes.append(lambda P, w=w: np.cross(w, P))
    R = np.column_stack([_fit_field(b, f) for f in modes])
    assert np.linalg.matrix_rank(R) == 6
    energy = np.abs(R.T @ (K @ R)).max() / (scale * np.abs(R).max() ** 2)
    assert energy < 1e-12


@pytest.mark.parametrize("kin", ["TE1", "TE2", "TE4", "L3", "L6", "L4", "L9", "L16"])
def test_uniaxial_tension_exact(kin):
    """Uniform stress sigma_yy = 1: u_y = y/E and u_x = -nu x/E, u_z = -nu z/E exactly
    (every kinematics contains the linear in-plane field, so every one is exact).
    """
    a, L = 10.0, 100.0
    b = pc.Beam(_section(kin, a, n=2), kin, pc.AxialMesh.uniform(0.0, L, 2, "B2"))
    supports = [pc.FixDofs(0.0, components=(1,)), pc.Symmetry("x"), pc.Symmetry("z")]
    sol = pc.BeamModel([b], supports, [pc.SurfaceTraction(L, None, traction=(0, 1.0, 0))]).solve()
    P = np.array([[5.0, L, 5.0], [-3.0, 40.0, 2.0], [1.0, 77.0, -4.0]])
    exact = np.column_stack([-NU * P[:, 0] / E, P[:, 1] / E, -NU * P[:, 2] / E])
    assert np.abs(sol.displacement(P) - exact).max() < 1e-10 * L / E
    sig = sol.stress(P)
    assert np.abs(sig - np.array([0, 1.0, 0, 0, 0, 0])).max() < 1e-9
    np.testing.assert_allclose(sol.reaction(0.0), [0.0, -a * a, 0.0], atol=1e-8 * a * a)


def test_tension_with_lateral_restraint_matches_3d_law():
    """With u_x = u_z = 0 imposed everywhere (all in-plane terms fixed), the section cannot
    contract: the axial stiffness is the constrained modulus lambda + 2 mu, not E, which is
    exactly where a rigid-section theory differs from the 3D law.
    """
    a, L = 10.0, 100.0
    b = pc.Beam(_section("TE1", a, n=1), "TE1", pc.AxialMesh.uniform(0.0, L, 1, "B2"))
    sup = [pc.FixDofs(0.0, components=(1,))] + [pc.FixDofs(y, terms=(1, 2), components=(0, 2)) for y in (0.0, L)]
    sup += [pc.Symmetry("x"), pc.Symmetry("z")]
    sol = pc.BeamModel([b], sup, [pc.SurfaceTraction(L, None, traction=(0, 1.0, 0))]).solve()
    uy = sol.displacement([[0.0, L, 0.0]])[0, 1]
    assert uy == pytest.approx(L / (MAT.lmbda + 2 * MAT.G), rel=1e-10)


def test_poisson_locking_and_correction():
    """Slender cantilever (L/h = 100), end load: with the full 3D law TE1 is too stiff by
    exactly (1 - nu - 2 nu^2)/(1 - nu) (= 0.8333 for nu = 0.25); the reduced law
    (sigma_xx = sigma_zz = 0) brings TE1 and TE2 to Timoshenko within 1e-4.
    """
    a, L = 10.0, 1000.0
    Iz = a**4 / 12
    w_tim = L**3 / (3 * E * Iz) + L / (5.0 / 6.0 * MAT.G * a * a)
    w_full = _cantilever_tip("TE1", L)
    assert w_full / w_tim == pytest.approx((1 - NU - 2 * NU**2) / (1 - NU), rel=2e-4)
    for kin in ("TE1", "TE2"):
        assert _cantilever_tip(kin, L, poisson_correction=True) / w_tim == pytest.approx(1.0, abs=1e-4)
    with pytest.raises(pc.InputError, match="TE1/TE2 only"):
        pc.Beam(_section("L9"), "L9", pc.AxialMesh.uniform(0, L, 2), poisson_correction=True)


@pytest.mark.parametrize("kin", ["TE2", "TE3", "L9"])
def test_euler_bernoulli_limit_full_law(kin):
    """Section-deformable kinematics with the full 3D law: the slender cantilever deflects
    as Euler-Bernoulli within 0.5 % (what remains is the 3D anticlastic effect near the
    clamp and the shear term), and the refined models agree with each other to 0.05 %.
    """
    a, L = 10.0, 1000.0
    w_eb = L**3 / (3 * E * a**4 / 12)
    w = _cantilever_tip(kin, L)
    assert w / w_eb == pytest.approx(1.0, abs=5e-3)
    assert w == pytest.approx(_cantilever_tip("TE3", L), rel=5e-4)


def test_taylor_hierarchy():
    """TE-N contains TE-(N-1): the lower terms are exactly representable, and the cantilever
    grows (weakly) more flexible with N.
    """
    s = _section("TE1")
    pts, _ = patch_quadrature(s, None, degree=10)
    tips = []
    for N in range(1, 6):
        hi = pc.TaylorExpansion(s, N + 1).evaluate(pts)[0].toarray()
        lo = pc.TaylorExpansion(s, N).evaluate(pts)[0].toarray()
        coef, *_ = np.linalg.lstsq(hi, lo, rcond=None)
        assert np.abs(hi @ coef - lo).max() < 1e-12
        tips.append(_cantilever_tip(f"TE{N}", 200.0))
    assert all(t1 >= t0 * (1 - 1e-12) for t0, t1 in zip(tips, tips[1:]))


def _torsion_constant(kin: str, a: float = 10.0, n: int = 2) -> float:
    """GJ / (G a^4) of a square from the twist rate of a long beam under an end torque."""
    L = 10 * a
    s = pc.CrossSection.rectangle(a, a, MAT, element=kin if kin.startswith("L") else "L3", n=(n, n))
    b = pc.Beam(s, kin, pc.AxialMesh.uniform(0.0, L, 10, "B4"))
    t = 1.0
    h = a / 2
    loads = [
        pc.SurfaceTraction(L, pc.Rect(0, h, -h, h), traction=(0, 0, t)),
        pc.SurfaceTraction(L, pc.Rect(-h, 0, -h, h), traction=(0, 0, -t)),
        pc.SurfaceTraction(L, pc.Rect(-h, h, 0, h), traction=(-t, 0, 0)),
        pc.SurfaceTraction(L, pc.Rect(-h, h, -h, 0), traction=(t, 0, 0)),
    ]
    T = 4 * t * (a * h) * (h / 2)
    sol = pc.BeamModel([b], [pc.Clamp(0.0)], loads).solve()
    d = 0.4 * a
    y1, y2 = 0.4 * L, 0.6 * L
    u = sol.displacement([[d, y1, 0.0], [d, y2, 0.0], [-d, y1, 0.0], [-d, y2, 0.0]])
    rate = ((u[1, 2] - u[0, 2]) - (u[3, 2] - u[2, 2])) / (2 * d * (y2 - y1))
    return T / rate / (MAT.G * a**4)


def test_saint_venant_torsion_square():
    """J/a^4 converges to 0.1406 (Saint-Venant) from above as the TE order or the LE mesh
    grows; TE1 gives the polar moment a^4/6 (no warping).
    """
    J = {k: _torsion_constant(k) for k in ("TE1", "TE3", "TE5", "TE8")}
    assert J["TE1"] == pytest.approx(1.0 / 6.0, rel=1e-3)
    vals = [J[k] for k in ("TE1", "TE3", "TE5", "TE8")]
    assert all(v1 <= v0 * (1 + 1e-6) for v0, v1 in zip(vals, vals[1:]))
    assert J["TE8"] == pytest.approx(0.1406, rel=5e-3)
    le = [_torsion_constant("L9", n=n) for n in (1, 2, 4)]
    assert all(v1 <= v0 * (1 + 1e-9) for v0, v1 in zip(le, le[1:]))
    assert le[-1] == pytest.approx(0.1406, rel=5e-3)


def test_loads_balance_reactions():
    """Point force, lateral traction and body force: the clamp reaction is minus the total load."""
    a, L = 10.0, 100.0
    s = pc.CrossSection.rectangle(a, a, MAT, element="L9", n=(2, 2))
    b = pc.Beam(s, "L9", pc.AxialMesh.uniform(0.0, L, 4, "B3"))
    loads = [
        pc.PointForce((1.0, 60.0, 2.0), (0.5, -1.0, 2.0)),
        pc.LateralTraction((5.0, -5.0), (5.0, 5.0), 20.0, 70.0, (0.0, 0.0, 0.01)),  # face x = 5
        pc.BodyForce((0.0, 0.0, -1e-3)),
    ]
    sol = pc.BeamModel([b], [pc.Clamp(0.0)], loads).solve()
    total = np.array([0.5, -1.0, 2.0]) + np.array([0, 0, 0.01 * a * 50.0]) + np.array([0, 0, -1e-3 * a * a * L])
    np.testing.assert_allclose(sol.reaction(0.0), -total, rtol=1e-9, atol=1e-9)


def test_orthotropic_tension():
    """Orthotropic law: uniaxial sigma_yy gives eps_yy = sigma/E2, eps_xx = -nu21 sigma/E2."""
    m = pc.orthotropic(2e4, 1e4, 5e3, 0.3, 0.2, 0.25, 4e3, 3e3, 2e3)
    s = pc.CrossSection.rectangle(4.0, 4.0, m, element="L4", n=(2, 2))
    b = pc.Beam(s, "L4", pc.AxialMesh.uniform(0.0, 10.0, 1, "B2"))
    sup = [pc.FixDofs(0.0, components=(1,)), pc.Symmetry("x"), pc.Symmetry("z")]
    sol = pc.BeamModel([b], sup, [pc.SurfaceTraction(10.0, None, traction=(0, 1.0, 0))]).solve()
    eps = sol.strain([[1.0, 5.0, 1.0]])[0]
    Sm = np.linalg.inv(m.C)
    np.testing.assert_allclose(eps, Sm[:, 1], rtol=1e-9, atol=1e-14)


def test_holed_segment_removes_unused_dofs():
    """A segment that leaves out a footprint: the LE nodes inside the hole are used only by
    the full segments; a beam whose single segment has a hole drops those dofs.
    """
    s = pc.CrossSection.rectangle(10.0, 10.0, MAT, element="L4", mesh_size=1.0,
                                  footprints={"hole": pc.Rect(-2, 2, -2, 2)})
    full = pc.Beam(s, "L4", pc.AxialMesh.uniform(0, 10, 2, "B2"))
    holed = pc.Beam(s, "L4", pc.AxialMesh.uniform(0, 10, 2, "B2"),
                    segments=[pc.BeamSegment(0, 10, exclude_footprints=("hole",))])
    interior_nodes = 3 * 3  # nodes strictly inside the 4x4 hole on the unit grid
    assert full.num_dofs - holed.num_dofs == 3 * 3 * interior_nodes
    assert s.area(s.cells(exclude_footprints=True)) == pytest.approx(100.0 - 16.0)
    mixed = pc.Beam(s, "L4", pc.AxialMesh((0.0, 5.0, 10.0), "B2"),
                    segments=[pc.BeamSegment(0, 5), pc.BeamSegment(5, 10, exclude_footprints=True)])
    assert mixed.num_dofs == full.num_dofs - 3 * interior_nodes  # only the far-end node loses them
    with pytest.raises(pc.OutsideDomainError):
        mixed.point_operator([[0.0, 7.0, 0.0]])  # in the hole
    mixed.point_operator([[0.0, 2.0, 0.0]])  # the full segment has material there
    # no points (a rank of a distributed output mesh without this beam): empty operators of the dofs' width
    assert mixed.point_operator(np.empty((0, 3))).shape == (0, mixed.num_dofs)
    assert mixed.point_operator(np.empty((0, 3)), derivative="x").shape == (0, mixed.num_dofs)
    assert mixed.strain_operator(np.empty((0, 3))).shape == (0, mixed.num_dofs)


def test_point_evaluation_matches_dolfinx():
    """LE point evaluation (values, gradients) against dolfinx Function.eval and finite differences."""
    from dolfinx import fem

    rng = np.random.default_rng(1)
    for el in ("L3", "L6", "L4", "L9", "L16"):
        s = pc.CrossSection.from_shapes({"a": pc.Polygon(((0, 0), (10, 0), (12, 8), (-1, 6)))}, {"a": MAT},
                                        element=el, mesh_size=3.0)
        e = pc.LagrangeExpansion(s)
        f = fem.Function(e.V)
        f.x.array[:] = rng.random(e.M)
        pts = np.array([[3.0, 2.0], [5.5, 4.1], [9.0, 1.0]])
        vals = e.evaluate(pts, derivatives=True)
        ref = f.eval(np.column_stack([pts, np.zeros(3)]), s.locate(pts)).ravel()
        np.testing.assert_allclose(vals[0] @ f.x.array, ref, atol=1e-13)
        h = 1e-6
        for k, dvec in ((1, [h, 0]), (2, [0, h])):
            fd = (e.evaluate(pts + dvec)[0] @ f.x.array - e.evaluate(pts - dvec)[0] @ f.x.array) / (2 * h)
            np.testing.assert_allclose(vals[k] @ f.x.array, fd, atol=1e-7)


def test_taylor_conditioning_high_order():
    """TE14 and TE20 mass matrices stay well conditioned with the scaled Legendre basis."""
    s = _section("TE1")
    for N in (14, 20):
        S = pc.TaylorExpansion(s, N).integrals(s.cells()).S[0][0]
        assert np.linalg.cond(S) < 1e4


def test_kronecker_assembly_matches_nucleus_loop():
    """The Kronecker-product stiffness equals a direct quadrature of eps^T C eps (one B2
    element, TE2), evaluated by brute force at Gauss points.
    """
    a, L = 2.0, 3.0
    s = _section("TE2", a, n=1)
    b = pc.Beam(s, "TE2", pc.AxialMesh.uniform(0.0, L, 1, "B2"))
    K = b.stiffness().toarray()
    pts, w = patch_quadrature(s, None, degree=6)
    yg, wy = np.polynomial.legendre.leggauss(3)
    yg, wy = 0.5 * L * (yg + 1), 0.5 * L * wy
    P = np.column_stack([np.repeat(pts[:, 0], 3), np.tile(yg, len(w)), np.repeat(pts[:, 1], 3)])
    W = np.repeat(w, 3) * np.tile(wy, len(w))
    B = b.strain_operator(P).toarray().reshape(len(W), 6, -1)
    Kq = np.einsum("p,pim,ij,pjn->mn", W, B, MAT.C, B)
    assert np.abs(K - Kq).max() < 1e-10 * np.abs(K).max()


@pytest.mark.parametrize("kin", ["L4", "L9", "TE2"])
def test_stiffness_rows_are_those_of_the_whole_stiffness(kin):
    """Rows of K^FE assembled alone (a rank's rows): the same to the bit as the whole matrix's, over
    segments with and without a footprint and a node between them; a sectioned kernel (LE) caches
    nothing for them; a Taylor one is sliced from the (cached) whole. Bad ranges are refused.
    """
    s = pc.CrossSection.rectangle(10.0, 10.0, MAT, element=kin if kin.startswith("L") else "L4", mesh_size=2.0,
                                  footprints={"hole": pc.Rect(-2, 2, -2, 2)})
    segs = [pc.BeamSegment(0, 5), pc.BeamSegment(5, 10, exclude_footprints=("hole",))]
    b = pc.Beam(s, kin, pc.AxialMesh((0.0, 2.5, 5.0, 7.5, 10.0), "B3"), segments=segs)
    whole = pc.Beam(s, kin, pc.AxialMesh((0.0, 2.5, 5.0, 7.5, 10.0), "B3"), segments=segs).stiffness()
    n = b.num_dofs
    for lo, hi in [(0, n), (0, 1), (n // 3, n // 2), (n // 2, n // 2), (n - 4, n), (7, 3 * b.M * 3 + 5)]:
        R = b.stiffness_rows(lo, hi)
        ref = whole[lo:hi]
        assert R.shape == ref.shape == (hi - lo, n)
        assert np.array_equal(R.indptr, ref.indptr) and np.array_equal(R.indices, ref.indices)
        assert np.array_equal(R.data, ref.data)
        assert (b._K is None) == kin.startswith("L")
    tail = pc.Beam(s, kin, pc.AxialMesh.uniform(10.0, 20.0, 2, "B2"), name="tail")
    model = pc.BeamModel([b, tail], [pc.Clamp(0.0)])
    K = model.stiffness()
    N = model.num_dofs
    for lo, hi in [(0, N), (n - 3, n + 4), (n, N), (5, 5)]:
        R = model.stiffness_rows(lo, hi)
        assert R.shape == (hi - lo, N) and (R != K[lo:hi]).nnz == 0
    for bad in [(-1, 3), (3, 2), (0, n + 1), (0.5, 2)]:
        with pytest.raises(pc.InputError, match="stiffness_rows"):
            b.stiffness_rows(*bad)
    with pytest.raises(pc.InputError, match="stiffness_rows"):
        model.stiffness_rows(0, N + 1)


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: pc.IsotropicMaterial(-1.0, 0.3), "E = -1.0"),
        (lambda: pc.IsotropicMaterial(1.0, 0.5), "nu = 0.5"),
        (lambda: pc.AxialMesh((0.0, 1.0, 1.0)), "zero or negative length"),
        (lambda: pc.AxialMesh.uniform(0.0, 1.0, 2, "B7"), "unknown axial element"),
        (lambda: pc.TaylorExpansion(_section("TE1"), 0), "must be >= 1"),
        (lambda: pc.make_expansion(_section("TE1"), "XY3"), "unknown kinematics"),
        (lambda: pc.make_expansion(_section("TE1"), "L9"), "element='L9'"),
        (lambda: pc.CrossSection.rectangle(-1.0, 1.0, MAT), "must be positive"),
        (lambda: pc.CrossSection.rectangle(1.0, 1.0, MAT, element="Q8"), "unknown section element"),
        (lambda: pc.TaylorExpansion(_section("TE1"), 2).evaluate([[50.0, 0.0]]), "outside the section"),
    ],
)
def test_bad_input(make, match):
    with pytest.raises(pc.InputError, match=match):
        make()


def test_unsupported_and_underconstrained_beams():
    s = _section("TE1")
    b = pc.Beam(s, "TE1", pc.AxialMesh.uniform(0.0, 100.0, 2, "B2"))
    load = [pc.SurfaceTraction(100.0, None, total_force=(0, 0, 1.0))]
    with pytest.raises(pc.InputError, match="no supports"):
        pc.BeamModel([b], [], load).solve()
    with pytest.raises(pc.SingularSystemError):
        # axial dofs fixed only: the beam can still translate in x and z
        pc.BeamModel([b], [pc.FixDofs(0.0, components=(1,))], load).solve()


def test_direct_solver_out_of_memory_is_reported():
    """A MUMPS factorisation that runs out of its memory (here capped at 5 MB with ICNTL(23))
    is reported as such, with the iterative way out, not as a singular system.
    """
    s = pc.CrossSection.rectangle(10.0, 10.0, MAT, element="L9", n=(4, 4))
    b = pc.Beam(s, "L9", pc.AxialMesh.uniform(0.0, 100.0, 10, "B4"))
    m = pc.BeamModel([b], [pc.Clamp(0.0)], [pc.SurfaceTraction(100.0, None, total_force=(0, 0, -1.0))])
    with pytest.raises(pc.SingularSystemError, match="ran out of memory"):
        m.solve(petsc_options={"mat_mumps_icntl_23": 1})
