"""Verification of the 3D solid reference (dolfinx_pdcuf.solid).

Sources of the reference values:
* uniaxial tension and a bar under axial body force: the exact linear / quadratic 3D
  elasticity solutions (homogeneous stress; sigma_yy = b (L - y)), which P2 tetrahedra
  and Q2 hexahedra contain, so they are reproduced to round-off;
* the slender cantilever: Timoshenko beam theory with Cowper's shear coefficient
  k = 10 (1 + nu) / (12 + 11 nu) for a square (Cowper, J. Appl. Mech. 33, 1966);
* anisotropic tension: the compliance S = C^-1 (eps = S sigma, engineering shears).
All tests also run under ``mpiexec -n 2``.
"""

from __future__ import annotations

import numpy as np
import pytest

import dolfinx_pdcuf  # noqa: F401  (initialises MPI before dolfinx)
from dolfinx_pdcuf.cuf.extrusion import Hole
from dolfinx_pdcuf.cuf.loads import BodyForce, Clamp, SurfaceTraction, Symmetry
from dolfinx_pdcuf.cuf.section import CrossSection
from dolfinx_pdcuf.cuf.shapes import Rect
from dolfinx_pdcuf.errors import InputError, OutsideDomainError, SingularSystemError
from dolfinx_pdcuf.materials import AnisotropicMaterial, IsotropicMaterial, orthotropic
from dolfinx_pdcuf.solid import NodeSupport, SolidModel, default_petsc_options

E, NU = 1.0e4, 0.25
MAT = IsotropicMaterial(E, NU)
# Round-off level of the exact-solution tests: the systems have condition numbers of
# ~1e6, so 1e-9 relative leaves three orders of margin over double precision.
EXACT_RTOL = 1e-9


def _prism(element: str, material=MAT, n=(2, 2), length=100.0, n_layers=4) -> SolidModel:
    sec = CrossSection.rectangle(10.0, 10.0, material, element=element, n=n)
    return SolidModel(sec, y=(0.0, length), n_layers=n_layers)


def _sample_points(length: float = 100.0) -> np.ndarray:
    rng = np.random.default_rng(1)
    p = rng.uniform(-5.0, 5.0, size=(20, 3))
    p[:, 1] = rng.uniform(0.0, length, size=20)
    corners = np.array([[5.0, length, 5.0], [-5.0, 0.0, -5.0], [5.0, 0.0, -5.0]])
    return np.vstack([p, corners])


# ------------------------------------------------------------------ exact solutions
@pytest.mark.parametrize("element", ["L4", "L3"])  # Q2 hexahedra, P2 tetrahedra
def test_uniaxial_tension_exact(element):
    """u_y = sigma y / E, u_x = -nu sigma (x + 5) / E: exact 3D solution, reproduced to round-off.

    Symmetry planes x = -5, z = -5, y = 0 make the support statically determinate and
    leave the lateral contraction free.
    """
    model = _prism(element)
    sigma = 1.0
    sol = model.solve(
        [Symmetry("x", -5.0), Symmetry("z", -5.0), Symmetry("y", 0.0)],
        [SurfaceTraction(total_force=(0.0, sigma * 100.0, 0.0))],
    )
    p = _sample_points()
    eps = sigma / E
    exact = np.column_stack([-NU * eps * (p[:, 0] + 5.0), eps * p[:, 1], -NU * eps * (p[:, 2] + 5.0)])
    u = sol.displacement(p)
    assert np.abs(u - exact).max() <= EXACT_RTOL * np.abs(exact).max()
    s = sol.stress(p)
    assert np.abs(s - [0.0, sigma, 0.0, 0.0, 0.0, 0.0]).max() <= EXACT_RTOL * sigma * 10
    assert sol.loaded_areas == pytest.approx((100.0,), rel=1e-12)
    assert sol.solver_info["pc_type"] == "cholesky"


@pytest.mark.parametrize("element", ["L4", "L3"])
def test_body_force_bar_exact(element):
    """Axial body force b on a free bar balanced by the end traction -b L at y = 0.

    Exact: sigma_yy = b (L - y), other stresses zero (quadratic displacement, in P2/Q2).
    A 3-2-1 node support removes the rigid-body modes without reactions.
    """
    length, b = 100.0, 0.01
    model = _prism(element, length=length)
    supports = [
        NodeSupport((-5.0, 0.0, -5.0), "xyz"),
        NodeSupport((5.0, 0.0, -5.0), "yz"),
        NodeSupport((-5.0, 0.0, 5.0), "y"),
    ]
    sol = model.solve(supports, [BodyForce(b=(0.0, b, 0.0)), SurfaceTraction(y=0.0, traction=(0.0, -b * length, 0.0))])
    p = _sample_points(length)
    expected = np.zeros((p.shape[0], 6))
    expected[:, 1] = b * (length - p[:, 1])
    assert np.abs(sol.stress(p) - expected).max() <= EXACT_RTOL * b * length * 10


def test_orthotropic_tension_strains():
    """Orthotropic prism in tension along y: strains are the compliance column S[:, yy]."""
    mat = orthotropic(E1=2.0e4, E2=1.0e4, E3=5.0e3, nu12=0.3, nu13=0.2, nu23=0.35,
                      G12=4.0e3, G13=3.0e3, G23=2.0e3)
    model = _prism("L4", material=mat)
    sigma = 2.0
    sol = model.solve([Symmetry("x", -5.0), Symmetry("z", -5.0), Symmetry("y", 0.0)],
                      [SurfaceTraction(traction=(0.0, sigma, 0.0))])
    S = np.linalg.inv(mat.C)
    eps = S[:, 1] * sigma
    # Compliance from the engineering constants: eps_xx = -nu12 sigma/E1 (nu21/E2 = nu12/E1).
    assert eps[0] == pytest.approx(-0.3 * sigma / 2.0e4, rel=1e-12)
    u = sol.displacement([[5.0, 100.0, 5.0]])[0]
    assert u == pytest.approx([10.0 * eps[0], 100.0 * eps[1], 10.0 * eps[2]], rel=EXACT_RTOL)


def test_anisotropic_engineering_shear():
    """Fully coupled 6x6 law: uniaxial stress gives shear strains gamma = S[3:, yy] sigma.

    This checks the engineering-shear convention of the Voigt law (gamma = 2 eps): the
    strain field is recovered from displacement differences of the exact linear solution.
    """
    C0 = IsotropicMaterial(E, NU).C
    rng = np.random.default_rng(3)
    R = rng.standard_normal((6, 6))
    mat = AnisotropicMaterial(C0 + 0.2 * E * (R @ R.T) / 6.0)
    model = _prism("L4", material=mat)
    sigma = 1.0
    supports = [NodeSupport((-5.0, 0.0, -5.0), "xyz"), NodeSupport((5.0, 0.0, -5.0), "yz"),
                NodeSupport((-5.0, 0.0, 5.0), "y")]
    sol = model.solve(supports, [SurfaceTraction(traction=(0.0, sigma, 0.0)),
                                 SurfaceTraction(y=0.0, traction=(0.0, -sigma, 0.0))])
    x0 = np.array([0.0, 50.0, 0.0])
    h = 2.0
    pts = np.vstack([x0 + h * d for d in np.eye(3)] + [x0])
    u = sol.displacement(pts)
    H = ((u[:3] - u[3]) / h).T  # H[i, j] = du_i / dx_j
    eps_voigt = np.array([H[0, 0], H[1, 1], H[2, 2], H[1, 2] + H[2, 1], H[0, 2] + H[2, 0], H[0, 1] + H[1, 0]])
    expected = np.linalg.solve(mat.C, [0.0, sigma, 0.0, 0.0, 0.0, 0.0])
    assert np.abs(eps_voigt - expected).max() <= 1e-8 * np.abs(expected).max()
    assert np.abs(expected[3:]).min() > 1e-3 * np.abs(expected).max()  # the test has shear coupling
    assert np.abs(sol.stress(x0) - [0.0, sigma, 0.0, 0.0, 0.0, 0.0]).max() <= 1e-8


# ------------------------------------------------------------------ beam theory
H_SQ, L_SQ, P_TIP = 10.0, 200.0, 1.0  # L/h = 20


def _timoshenko_tip() -> float:
    I, A, G = H_SQ**4 / 12.0, H_SQ**2, E / (2.0 * (1.0 + NU))  # noqa: E741 (I: second moment of area)
    k = 10.0 * (1.0 + NU) / (12.0 + 11.0 * NU)
    return P_TIP * L_SQ**3 / (3.0 * E * I) + P_TIP * L_SQ / (k * G * A)


@pytest.fixture(scope="module")
def cantilever_tips() -> dict[str, float]:
    """-u_z at the tip centre of the clamped square cantilever, tip load over the end face."""
    tips = {}
    # 4 x 4 section cells; 20 Q2 hex layers (10 000 dofs), 40 P2 tet layers (20 000 dofs).
    for element, n_layers in (("L4", 20), ("L3", 40)):
        model = SolidModel(CrossSection.rectangle(H_SQ, H_SQ, MAT, element=element, n=(4, 4)),
                           y=(0.0, L_SQ), n_layers=n_layers)
        sol = model.solve([Clamp(0.0)], [SurfaceTraction(total_force=(0.0, 0.0, -P_TIP))])
        tips[element] = -float(sol.displacement([[0.0, L_SQ, 0.0]])[0, 2])
    return tips


@pytest.mark.parametrize("element", ["L4", "L3"])
def test_cantilever_timoshenko(cantilever_tips, element):
    """Tip deflection within 1 % of Timoshenko theory (0.3206 mm).

    The 3D clamp also stops the Poisson contraction at y = 0, which the beam theory does
    not: the converged 3D value is about 0.25 % below Timoshenko at L/h = 20 (meshes up
    to 110 000 dofs: -0.26 %); these meshes are 0.4 % below. 1 % covers both.
    """
    w = cantilever_tips[element]
    assert w == pytest.approx(_timoshenko_tip(), rel=0.01)
    assert w < _timoshenko_tip()  # the clamp stiffens


def test_hex_and_tet_agree(cantilever_tips):
    """Q2 hexahedra and P2 tetrahedra on the same geometry agree within 0.5 % (measured 0.06 %)."""
    assert cantilever_tips["L3"] == pytest.approx(cantilever_tips["L4"], rel=0.005)


# ------------------------------------------------------------------ geometry
def test_mesh_volume_layers_and_hole():
    """Extruded volume = section area x length; a hole removes its cells over its range."""
    sec = CrossSection.i_section(100.0, 80.0, 10.0, 10.0, MAT, element="L3", mesh_size=10.0)
    area = sec.area()
    assert area == pytest.approx(2 * 800.0 + 800.0, rel=1e-12)
    model = SolidModel(sec, y=(0.0, 50.0, 100.0), n_layers=(2, 3))
    assert model.y_layers.tolist() == pytest.approx([0.0, 25.0, 50.0, 50.0 + 50 / 3, 50.0 + 100 / 3, 100.0])
    assert model.volume() == pytest.approx(area * 100.0, rel=1e-12)
    assert model.num_cells == 3 * sec.num_cells * 5
    web = sec.cells(components=["web"])
    holed = SolidModel(sec, y=(0.0, 100.0), axial_size=20.0, holes=[Hole(tuple(web), 30.0, 70.0)])
    assert 30.0 in holed.y_layers and 70.0 in holed.y_layers
    assert holed.volume() == pytest.approx(area * 100.0 - sec.area(web) * 40.0, rel=1e-12)


def test_default_solver_choice():
    """MUMPS Cholesky below the threshold, CG + GAMG above it."""
    assert default_petsc_options(1000)["pc_factor_mat_solver_type"] == "mumps"
    it = default_petsc_options(10**7)
    assert (it["ksp_type"], it["pc_type"]) == ("cg", "gamg")
    assert default_petsc_options(1000, max_direct_dofs=10)["pc_type"] == "gamg"


def test_iterative_solver_matches_direct():
    """CG + GAMG (rigid-body near null space) reproduces the direct solution to 1e-7."""
    model = _prism("L4", n=(2, 2), n_layers=10)
    sup, load = [Clamp(0.0)], [SurfaceTraction(total_force=(0.0, 0.0, -1.0))]
    d = model.solve(sup, load)
    i = model.solve(sup, load, max_direct_dofs=0)
    assert i.solver_info["pc_type"] == "gamg" and i.solver_info["iterations"] > 0
    p = [[0.0, 100.0, 0.0], [5.0, 50.0, 5.0]]
    assert np.abs(i.displacement(p) - d.displacement(p)).max() <= 1e-7 * np.abs(d.displacement(p)).max()


# ------------------------------------------------------------------ bad input
@pytest.mark.parametrize("y", [(0.0, 0.0), (10.0, 0.0), (0.0,), (0.0, 50.0, 40.0)])
def test_bad_length(y):
    sec = CrossSection.rectangle(10.0, 10.0, MAT, element="L4", n=(1, 1))
    with pytest.raises(InputError, match="break points"):
        SolidModel(sec, y=y)


def test_bad_model_parameters():
    sec = CrossSection.rectangle(10.0, 10.0, MAT, element="L4", n=(1, 1))
    with pytest.raises(InputError, match="n_layers"):
        SolidModel(sec, y=(0.0, 10.0), n_layers=0)
    with pytest.raises(InputError, match="axial_size"):
        SolidModel(sec, y=(0.0, 10.0), axial_size=-1.0)
    with pytest.raises(InputError, match="degree"):
        SolidModel(sec, y=(0.0, 10.0), degree=0)
    with pytest.raises(InputError, match="CrossSection"):
        SolidModel("not a section", y=(0.0, 10.0))


def test_bad_supports_and_loads():
    model = _prism("L4", n=(1, 1), n_layers=2)
    tip = [SurfaceTraction(total_force=(0.0, 0.0, -1.0))]
    with pytest.raises(InputError, match="no supports"):
        model.solve([], tip)
    with pytest.raises(InputError, match="axial mesh layer"):
        model.solve([Clamp(10.0)], tip)
    with pytest.raises(InputError, match="no mesh node"):
        model.solve([Clamp(0.0), Symmetry("x", 1.0)], tip)
    with pytest.raises(InputError, match="not an end face"):
        model.solve([Clamp(0.0)], [SurfaceTraction(total_force=(0.0, 0.0, 1.0), y=50.0)])
    with pytest.raises(InputError, match="covers no whole facet"):
        model.solve([Clamp(0.0)], [SurfaceTraction(patch=Rect(1.0, 2.0, 1.0, 2.0), total_force=(0.0, 0.0, 1.0))])
    with pytest.raises(InputError, match="exactly one"):
        SurfaceTraction(total_force=(0.0, 0.0, 1.0), traction=(0.0, 0.0, 1.0))
    with pytest.raises(InputError, match="plane="):
        Symmetry("w", 0.0)


def test_unsupported_body_is_reported():
    """Only u_y = 0 on the clamp plane: three rigid-body modes remain -> SingularSystemError."""
    model = _prism("L4", n=(1, 1), n_layers=2)
    with pytest.raises(SingularSystemError):
        model.solve([Symmetry("y", 0.0)], [SurfaceTraction(total_force=(0.0, 0.0, -1.0))])


def test_point_outside_body():
    model = _prism("L4", n=(1, 1), n_layers=2)
    sol = model.solve([Clamp(0.0)], [SurfaceTraction(total_force=(0.0, 0.0, -1.0))])
    with pytest.raises(OutsideDomainError, match="outside the body"):
        sol.displacement([[0.0, 50.0, 0.0], [0.0, 101.0, 0.0]])
    with pytest.raises(OutsideDomainError):
        sol.stress([[6.0, 50.0, 0.0]])
    with pytest.raises(InputError, match=r"shape \(n, 3\)"):
        sol.displacement([[0.0, 50.0]])


# ------------------------------------------------------------------ benchmark references
@pytest.mark.slow
def test_s2_reference_mesh():
    """Scene S2 on the 146,955-dof mesh (section size 5, layers 20; ~20 s).

    Reference: the finest meshes of the convergence study in the solid module docstring
    (583,455 and 526,311 dofs, extrapolated): -u_z(A) = 0.9319, -u_z(B) = 1.3529 mm.
    This mesh is within 0.05 % / 0.2 % of them; 0.5 % is the accuracy asked of the reference.
    """
    patch = Rect(30.0, 40.0, 40.0, 50.0)
    sec = CrossSection.i_section(100.0, 80.0, 10.0, 10.0, MAT, element="L4", mesh_size=5.0,
                                 footprints={"load": patch})
    model = SolidModel(sec, y=(0.0, 1000.0), axial_size=20.0)
    sol = model.solve([Clamp(0.0)], [SurfaceTraction(patch=patch, total_force=(0.0, 0.0, -100.0))])
    u = sol.displacement([[0.0, 1000.0, 0.0], [40.0, 1000.0, 45.0]])
    assert -u[0, 2] == pytest.approx(0.9319, rel=0.005)
    assert -u[1, 2] == pytest.approx(1.3529, rel=0.005)


@pytest.mark.slow
def test_s3_reference_mesh():
    """Scene S3 on the 203,643-dof mesh (section size 4, layers 10; ~15 s).

    Reference: the 658,845-dof mesh of the convergence study (section size 2): -u_z(A) =
    31.393, -u_z(B) = -5.315 mm, sigma_yy(C) = 37.20 MPa. This mesh is 0.2 % / 0.5 % /
    0.1 % below; asserted within 1 %.
    """
    patch = Rect(140.0, 150.0, 0.0, 4.0)
    comps = {"skin": Rect(-150.0, 150.0, 0.0, 4.0), "stringer_left": Rect(-77.0, -73.0, 4.0, 34.0),
             "stringer_right": Rect(73.0, 77.0, 4.0, 34.0)}
    sec = CrossSection.from_shapes(comps, {k: MAT for k in comps}, element="L4", mesh_size=4.0,
                                   footprints={"load": patch})
    model = SolidModel(sec, y=(0.0, 100.0, 600.0), axial_size=10.0)
    sol = model.solve([Clamp(0.0)], [SurfaceTraction(patch=patch, total_force=(0.0, 0.0, -100.0))])
    u = sol.displacement([[150.0, 600.0, 2.0], [-150.0, 600.0, 2.0]])
    assert -u[0, 2] == pytest.approx(31.393, rel=0.01)
    assert -u[1, 2] == pytest.approx(-5.315, rel=0.01)
    assert sol.stress([[75.0, 100.0, 34.0]])[0, 1] == pytest.approx(37.20, rel=0.01)


@pytest.mark.parametrize("element", ["L4", "L3"])
def test_extruded_cells_are_right_handed(element):
    """Every extruded hexahedron / tetrahedron has a positive Jacobian in (x, y, z) (ParaView
    shows left-handed cells with negative volumes); the section is counter-clockwise in (x, z).
    """
    from dolfinx_pdcuf.cuf.extrusion import extrude

    sec = CrossSection.i_section(100, 80, 10, 10, IsotropicMaterial(1e4, 0.25), element=element, mesh_size=10.0)
    cells, X, _ = extrude(sec, np.linspace(0.0, 100.0, 4), [])
    P = X[cells]
    third = 4 if cells.shape[1] == 8 else 3
    J = np.stack([P[:, 1] - P[:, 0], P[:, 2] - P[:, 0], P[:, third] - P[:, 0]], axis=-1)
    assert np.all(np.linalg.det(J) > 0)
