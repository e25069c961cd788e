"""Classical section properties and Saint-Venant shear stresses against closed forms.

Sources: the Saint-Venant torsion series of the rectangle and Love's flexure of the circle
(Timoshenko & Goodier, Theory of Elasticity, 3rd ed., sections 109 and 124-125, with their
table of the flexure of rectangles at nu = 1/4), Vlasov's thin-walled formulas for the shear
centre and warping constant of I and channel sections, El Darwish & Johnston (1965) for the
torsion constant of an I-section, the energy shear correction factor (Mason & Herrmann; 5/6
for a rectangle and 6/7 for a circle at nu = 0).
"""

from __future__ import annotations

import numpy as np
import pytest
from mpi4py import MPI

import dolfinx_pdcuf as pc
from dolfinx_pdcuf.cuf.properties import saint_venant_stresses

pytestmark = pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="sections are serial objects")

NU0 = pc.IsotropicMaterial(1.0, 0.0)
STEEL = pc.IsotropicMaterial(210000.0, 0.3)


def _odd(n: int = 101) -> np.ndarray:
    return np.arange(1, 2 * n, 2, dtype=float)


def torsion_beta(long: float, short: float) -> float:
    """J / (long short^3) of a rectangle, Saint-Venant series (Timoshenko & Goodier eq. 164)."""
    n = _odd()
    return (1.0 - 192.0 / np.pi**5 * (short / long) * np.sum(np.tanh(n * np.pi * long / (2 * short)) / n**5)) / 3.0


def torsion_tau_max(long: float, short: float) -> float:
    """Largest torsion shear stress of a rectangle per unit torque (mid long side), same series."""
    n = _odd()
    k = 1.0 - 8.0 / np.pi**2 * np.sum(1.0 / (n**2 * np.cosh(n * np.pi * long / (2 * short))))
    return k * short / (torsion_beta(long, short) * long * short**3)


def gauss_grid(x0: float, x1: float, z0: float, z1: float, nx: int, nz: int, order: int = 3):
    """Composite tensor Gauss-Legendre rule on an nx x nz grid of a rectangle (points, weights).

    On the cells of a structured section mesh it integrates piecewise polynomials of degree
    2 order - 1 per cell exactly.
    """
    g, w = np.polynomial.legendre.leggauss(order)

    def rule(a, b, n):
        e = np.linspace(a, b, n + 1)
        h = np.diff(e)[:, None]
        return (0.5 * h * g + 0.5 * (e[:-1, None] + e[1:, None])).ravel(), (0.5 * h * w).ravel()

    (xs, wx), (zs, wz) = rule(x0, x1, nx), rule(z0, z1, nz)
    X, Z = np.meshgrid(xs, zs, indexing="ij")
    return np.column_stack([X.ravel(), Z.ravel()]), np.outer(wx, wz).ravel()


def test_rectangle_closed_forms():
    """A b x h rectangle off the origin: A, centroid, I = b h^3 / 12 exact (polynomial integrands on
    straight cells, rounding only); J of the square = 0.140577 a^4 and of a 2:1 rectangle by the
    series within 1e-4 (degree-2 warping on 12 x 12 L9 cells: measured 2e-5 / 6e-6); shear
    centre at the centroid (symmetry, 1e-9); k = 5/6 at nu = 0 within 1e-4 (energy factor,
    measured 8e-6).
    """
    for b, h in ((1.0, 1.0), (2.0, 1.0)):
        sec = pc.CrossSection.rectangle(b, h, NU0, element="L9", n=(int(12 * b), 12), center=(3.0, -1.0))
        p = sec.properties()
        assert p.area == pytest.approx(b * h, rel=1e-12)
        np.testing.assert_allclose(p.centroid, (3.0, -1.0), atol=1e-12)
        assert p.I_xx == pytest.approx(b * h**3 / 12, rel=1e-12)
        assert p.I_zz == pytest.approx(h * b**3 / 12, rel=1e-12)
        assert abs(p.I_xz) < 1e-12
        assert p.J == pytest.approx(torsion_beta(b, h) * b * h**3, rel=1e-4)
        np.testing.assert_allclose(p.shear_centre, (3.0, -1.0), atol=1e-9)
        assert p.k_x == pytest.approx(5 / 6, rel=1e-4)
        assert p.k_z == pytest.approx(5 / 6, rel=1e-4)
        assert p.homogeneous and p.J_G == pytest.approx(p.J, rel=1e-12)
    assert torsion_beta(1.0, 1.0) == pytest.approx(0.140577, abs=1e-6)
    # a wide rectangle's strong axis is z (angle pi/2), I_1 = h b^3 / 12
    assert p.principal_angle == pytest.approx(np.pi / 2, abs=1e-9)
    assert p.I_1 == pytest.approx(h * b**3 / 12, rel=1e-12) and p.I_2 == pytest.approx(b * h**3 / 12, rel=1e-12)


def test_mesh_and_degree_convergence():
    """Square J and k_z (nu = 0): the errors against the series and 5/6 fall with the mesh size
    (2, 4, 8 cells a side, degree 1: about 4x per halving, O(h^2)) and with the degree
    (1, 2, 3 on 4 x 4 cells); degree 3 holds the cubic flexure warping exactly (k to 1e-10).
    """
    beta = torsion_beta(1.0, 1.0)

    def errors(n, degree):
        p = pc.section_properties(pc.CrossSection.rectangle(1.0, 1.0, NU0, element="L4", n=(n, n)), degree=degree)
        return abs(p.J / beta - 1), abs(p.k_z * 6 / 5 - 1)

    by_mesh = np.array([errors(n, 1) for n in (2, 4, 8)])
    assert np.all(by_mesh[1:] < by_mesh[:-1] / 3.0)
    assert by_mesh[-1, 0] < 0.02
    by_degree = np.array([errors(4, k) for k in (1, 2, 3)])
    assert np.all(by_degree[1:] < by_degree[:-1] / 20.0)
    assert by_degree[-1, 1] < 1e-10


def test_i_section_thin_walled():
    """Doubly symmetric I (scene S2 size 100 x 80 x 10 x 10 and a thinner 4 mm one).

    Shear centre at the centroid (1e-8 mm). J against El Darwish & Johnston's I-section formula
    J = 2 b t_f^3 / 3 + (h - 2 t_f) t_w^3 / 3 + 2 alpha D^4 - 0.42 t_f^4 (no fillet: alpha =
    -0.042 + 0.2204 t_w/t_f - 0.0725 (t_w/t_f)^2, D = (t_f^2 + t_w^2 / 4) / t_f): measured
    +1.0 % (t/b = 1/8) and +0.4 % (t/b = 1/20), asserted 1.5 % / 0.6 %. I_w against the thin-walled
    t_f b^3 h_f^2 / 24 (h_f between flange centrelines), which leaves out the warping through the
    thickness (relative size ~ t^2 / h_f^2 and the flange-web overlap): measured -1.5 % / -0.2 %,
    asserted 2 % / 0.4 %. Mesh convergence of J: the FE values decrease towards the limit.
    """
    cases = (((100.0, 80.0, 10.0, 2.5), 0.015, 0.02), ((100.0, 80.0, 4.0, 1.0), 0.006, 0.004))
    for (H, B, t, ms), tol_j, tol_w in cases:
        sec = pc.CrossSection.i_section(H, B, t, t, STEEL, element="L9", mesh_size=ms)
        p = pc.section_properties(sec)
        assert p.area == pytest.approx(2 * B * t + (H - 2 * t) * t, rel=1e-12)
        np.testing.assert_allclose(p.shear_centre, (0.0, 0.0), atol=1e-8)
        alpha, D = -0.042 + 0.2204 - 0.0725, (t**2 + t**2 / 4) / t
        J_edj = 2 * B * t**3 / 3 + (H - 2 * t) * t**3 / 3 + 2 * alpha * D**4 - 0.42 * t**4
        assert abs(p.J / J_edj - 1) < tol_j
        assert abs(p.I_w / (t * B**3 * (H - t) ** 2 / 24) - 1) < tol_w
        assert p.principal_angle == pytest.approx(0.0, abs=1e-9)  # strong axis x
    J = [pc.section_properties(pc.CrossSection.i_section(100.0, 80.0, 10.0, 10.0, STEEL, element="L4",
                                                         mesh_size=ms)).J for ms in (5.0, 2.5, 1.25)]
    assert J[0] > J[1] > J[2] and abs(J[2] - J[1]) < 0.5 * abs(J[1] - J[0])


@pytest.mark.parametrize("t, ms, tol", [(4.0, 1.0, 0.01), (2.0, 0.5, 0.003)])
def test_channel_shear_centre(t, ms, tol):
    """Channel, web centreline x = 0, flange centrelines z = +-h/2, flange tips at x = b: Vlasov's
    thin-walled shear centre e = 3 b^2 t_f / (h t_w + 6 b t_f) behind the web (x = -e) and warping
    constant I_w = t b^3 h^2 (3 b t + 2 h t) / (12 (6 b t + h t)). The thin-wall error is
    O(t / b): measured -0.65 % / +0.76 % (t = 4, t/b = 0.08) and -0.16 % / +0.19 % (t = 2);
    asserted 1 % and 0.3 %. The flexure centre of the nu = 0 shear fields is Trefftz's shear
    centre (reciprocity, which holds discretely in the same FE space; 1e-6 relative).
    """
    h, b = 100.0, 50.0
    comps = {"web": pc.Rect(-t / 2, t / 2, -h / 2 + t / 2, h / 2 - t / 2),
             "top": pc.Rect(-t / 2, b, h / 2 - t / 2, h / 2 + t / 2),
             "bottom": pc.Rect(-t / 2, b, -h / 2 - t / 2, -h / 2 + t / 2)}
    sec = pc.CrossSection.from_shapes(comps, {k: STEEL for k in comps}, element="L9", mesh_size=ms)
    p = pc.section_properties(sec)
    e = 3 * b**2 * t / (h * t + 6 * b * t)
    assert p.shear_centre[0] == pytest.approx(-e, rel=tol)
    assert p.shear_centre[1] == pytest.approx(0.0, abs=1e-8)
    assert p.I_w == pytest.approx(t * b**3 * h**2 * (3 * b * t + 2 * h * t) / (12 * (6 * b * t + h * t)), rel=tol)
    fc = saint_venant_stresses(sec, degree=2, poisson=False).flexure_centre  # the same FE space
    np.testing.assert_allclose(fc, p.shear_centre, rtol=1e-6, atol=1e-6)


def test_tube_and_circle():
    """Circular tube R = 1, r = 0.8 as 64 trapezoids: J = I_p = pi (R^4 - r^4) / 2 for the circle;
    the inscribed 64-gon has I_p smaller by 0.32 % (exact polygon value used, J within 1e-3 of
    it, measured 6e-5), shear centre at the centre and I_w = 0 (1e-6). Solid 64-gon disk:
    k = 6/7 at nu = 0, and at nu = 0.3 the energy factor of Love's exact flexure stresses,
    1 / (A int tau^2 dA / V^2) = 0.850671 (Gauss quadrature of the closed form); within 1e-4
    (measured 2e-6: the polygon hardly changes k).
    """
    n = 64

    def ring(R, r):
        a = np.linspace(0, 2 * np.pi, n + 1)
        c, s = np.cos(a), np.sin(a)
        return [pc.Polygon(((r * c[i], r * s[i]), (R * c[i], R * s[i]), (R * c[i + 1], R * s[i + 1]),
                            (r * c[i + 1], r * s[i + 1]))) for i in range(n)]

    def ngon_Ip(R):
        th = 2 * np.pi / n
        return n * R**4 / 12 * np.sin(th) * (2 + np.cos(th))

    sec = pc.CrossSection.from_shapes({"tube": ring(1.0, 0.8)}, {"tube": STEEL}, element="L6", mesh_size=0.05)
    p = pc.section_properties(sec)
    Ip_poly = ngon_Ip(1.0) - ngon_Ip(0.8)
    assert Ip_poly / (np.pi * (1 - 0.8**4) / 2) == pytest.approx(1 - 0.0032, abs=2e-4)
    assert p.I_p == pytest.approx(Ip_poly, rel=1e-10)
    assert p.J == pytest.approx(Ip_poly, rel=1e-3)
    np.testing.assert_allclose(p.shear_centre, (0.0, 0.0), atol=1e-6)
    assert abs(p.I_w) < 1e-6

    a = np.linspace(0, 2 * np.pi, n + 1)[:-1]
    disk = pc.Polygon(tuple(zip(np.cos(a), np.sin(a))))
    for nu in (0.0, 0.3):
        sec = pc.CrossSection.from_shapes({"c": disk}, {"c": pc.IsotropicMaterial(1.0, nu)}, element="L6",
                                          mesh_size=0.1)
        p = pc.section_properties(sec)
        # Love's flexure stresses of a circle for V_z = 1 (Timoshenko & Goodier eq. 190), I = pi / 4
        g, w = np.polynomial.legendre.leggauss(40)
        r, th = 0.5 * (g + 1), np.pi * (g + 1)
        Rr, Th = np.meshgrid(r, th, indexing="ij")
        W = np.outer(w, w) * 0.5 * np.pi * Rr
        x, z, inertia = Rr * np.cos(Th), Rr * np.sin(Th), np.pi / 4
        tz = (3 + 2 * nu) / (8 * (1 + nu) * inertia) * (1 - z**2 - (1 - 2 * nu) / (3 + 2 * nu) * x**2)
        tx = -(1 + 2 * nu) / (4 * (1 + nu) * inertia) * x * z
        k_love = 1.0 / (np.pi * np.sum(W * (tz**2 + tx**2)))
        assert k_love == pytest.approx(6 / 7 if nu == 0 else 0.850671, abs=1e-6)
        assert p.k_x == pytest.approx(k_love, rel=1e-4)
        assert p.k_z == pytest.approx(k_love, rel=1e-4)


def test_equal_angle_principal_axes():
    """Equal-leg angle (legs 40, thickness 4, in the first quadrant): centroid, I_xx = I_zz and
    I_xz by the parallel-axis theorem (exact), principal angle +pi/4 (strong axis along x = z),
    I_1,2 = I_xx -+ I_xz; shear centre near the legs' centreline intersection (2, 2) (thin-walled
    theory; measured 0.17 mm off, asserted 0.25 mm = t / 16).
    """
    b, t = 40.0, 4.0
    comps = {"vertical": pc.Rect(0.0, t, 0.0, b), "horizontal": pc.Rect(t, b, 0.0, t)}
    sec = pc.CrossSection.from_shapes(comps, {k: STEEL for k in comps}, element="L9", mesh_size=1.0)
    p = pc.section_properties(sec)
    rects = [(0.0, t, 0.0, b), (t, b, 0.0, t)]
    A = sum((x1 - x0) * (z1 - z0) for x0, x1, z0, z1 in rects)
    xc = sum((x1 - x0) * (z1 - z0) * (x0 + x1) / 2 for x0, x1, z0, z1 in rects) / A
    Ixx = sum((x1 - x0) * (z1 - z0) ** 3 / 12 + (x1 - x0) * (z1 - z0) * ((z0 + z1) / 2 - xc) ** 2
              for x0, x1, z0, z1 in rects)
    Ixz = sum((x1 - x0) * (z1 - z0) * ((x0 + x1) / 2 - xc) * ((z0 + z1) / 2 - xc) for x0, x1, z0, z1 in rects)
    np.testing.assert_allclose(p.centroid, (xc, xc), rtol=1e-12)
    assert p.I_xx == pytest.approx(Ixx, rel=1e-12) and p.I_zz == pytest.approx(Ixx, rel=1e-12)
    assert p.I_xz == pytest.approx(Ixz, rel=1e-12) and Ixz < 0
    assert p.principal_angle == pytest.approx(np.pi / 4, abs=1e-9)
    assert p.I_1 == pytest.approx(Ixx - Ixz, rel=1e-12) and p.I_2 == pytest.approx(Ixx + Ixz, rel=1e-12)
    assert np.hypot(p.shear_centre[0] - t / 2, p.shear_centre[1] - t / 2) < t / 16


def test_two_materials_weighted():
    """Rectangle 2 x 2 of two halves (z < 0: E = 1, nu = 0; z > 0: E = 1.2, nu = 0.2, the same
    G = 0.5): the E-weighted centroid and moments follow from the parallel-axis theorem (exact),
    GJ = G J because the torsion problem does not see E (1e-10), and reference_modulus scales the
    weighted values; the geometric values do not depend on the materials.
    """
    m1, m2 = pc.IsotropicMaterial(1.0, 0.0), pc.IsotropicMaterial(1.2, 0.2)
    comps = {"low": pc.Rect(-1, 1, -1, 0), "high": pc.Rect(-1, 1, 0, 1)}
    sec = pc.CrossSection.from_shapes(comps, {"low": m1, "high": m2}, element="L9", mesh_size=0.125)
    p = pc.section_properties(sec)
    assert not p.homogeneous and p.reference_modulus == 1.0
    zE = (1.0 * 2 * -0.5 + 1.2 * 2 * 0.5) / 4.4
    EIxx = sum(E * (2 / 12 + 2 * (zm - zE) ** 2) for E, zm in ((1.0, -0.5), (1.2, 0.5)))
    assert p.EA == pytest.approx(4.4, rel=1e-12) and p.area_E == pytest.approx(4.4, rel=1e-12)
    np.testing.assert_allclose(p.centroid_E, (0.0, zE), atol=1e-12)
    assert p.EI_xx == pytest.approx(EIxx, rel=1e-12)
    assert p.EI_zz == pytest.approx(2.2 * 8 / 12, rel=1e-12)
    assert p.GJ == pytest.approx(0.5 * p.J, rel=1e-10) and p.J_G == pytest.approx(p.J, rel=1e-10)
    assert p.J == pytest.approx(torsion_beta(2.0, 2.0) * 16, rel=1e-4)
    q = pc.section_properties(sec, reference_modulus=2.0)
    assert q.area_E == pytest.approx(2.2, rel=1e-12) and q.I_xx_E == pytest.approx(EIxx / 2, rel=1e-12)
    assert q.area == p.area and q.J == pytest.approx(p.J, rel=1e-12)
    web = pc.section_properties(sec, component="high")
    assert web.area == pytest.approx(2.0, rel=1e-12) and web.homogeneous
    assert web.J == pytest.approx(torsion_beta(2.0, 1.0) * 2.0, rel=1e-4)


def test_orthotropic_torsion_and_shear():
    """Orthotropic rectangle 1 x 2 (G_xy = 4000, G_zy = 1000, axis modulus 130000): Lekhnitskii's
    affine map x = alpha xi, alpha = sqrt(G_xy / G_zy), turns the stress-function equation
    phi_xx / G_zy + phi_zz / G_xy = -2 theta into an isotropic one on a (b / alpha) x h
    rectangle, GJ = alpha G_xy J_iso(b / alpha, h) (series; 1e-4, measured 6e-6). At nu = 0 the
    flexure warping depends on one coordinate: k_x = k_z = 5/6 against the directional shear
    moduli (1e-4). The reference modulus defaults to the axis modulus E_y.
    """
    Gxy, Gzy = 4000.0, 1000.0
    m = pc.orthotropic(10000.0, 130000.0, 10000.0, 0.02, 0.3, 0.3, Gxy, 3000.0, Gzy)
    b, h = 1.0, 2.0
    p = pc.section_properties(pc.CrossSection.rectangle(b, h, m, element="L9", n=(16, 32)), poisson=False)
    alpha = np.sqrt(Gxy / Gzy)
    assert p.GJ == pytest.approx(alpha * Gxy * torsion_beta(h, b / alpha) * h * (b / alpha) ** 3, rel=1e-4)
    assert p.J == pytest.approx(torsion_beta(h, b) * h * b**3, rel=1e-4)
    assert p.reference_modulus == pytest.approx(130000.0, rel=1e-12) and p.reference_shear_modulus == Gxy
    assert p.k_x == pytest.approx(5 / 6, rel=1e-4) and p.k_z == pytest.approx(5 / 6, rel=1e-4)
    assert p.GA_sz == pytest.approx(Gzy * b * h * 5 / 6, rel=1e-4)


def test_saint_venant_stress_fields():
    """Rectangle b x 1 at nu = 1/4 against Timoshenko & Goodier's exact flexure and torsion.

    shear_z: tau_zy / (3 V / 2 A) = 0.856 / 1.396 at the centre / the side for b = 2, 0.940 /
    1.126 for b = 1, 0.983 / 1.033 for b = 0.5 (their table); degree 3 on 16 cells across is
    converged to 1e-6, the table's 3 digits set the 1e-3 tolerance (measured within 4e-4;
    degree 2 on 24 cells would be 1e-3 off). torque: the largest stress against the series
    (1e-3, measured 7e-6). Resultants by a Gauss rule on the mesh cells (exact for the
    piecewise polynomial fields, 1e-10): the torque field gives torque 1 and no force, the
    shear fields unit forces and, by symmetry, no torque about the centre.
    """
    m = pc.IsotropicMaterial(1.0, 0.25)
    table = {2.0: (0.856, 1.396), 1.0: (0.940, 1.126), 0.5: (0.983, 1.033)}
    for b, (centre, side) in table.items():
        sec = pc.CrossSection.rectangle(b, 1.0, m, element="L9", n=(int(16 * b), 16))
        sv = saint_venant_stresses(sec)  # degree 3
        tau = sv.shear_z([[0.0, 0.0], [b / 2, 0.0]]) / (1.5 / b)
        np.testing.assert_allclose(tau[:, 1], (centre, side), atol=1e-3)
        assert np.max(np.abs(tau[:, 0])) < 1e-8
    pts, w = gauss_grid(-b / 2, b / 2, -0.5, 0.5, int(16 * b), 16)  # the mesh's cells: exact rule
    tq = sv.torque(pts)
    assert np.sum(w * (pts[:, 1] * tq[:, 0] - pts[:, 0] * tq[:, 1])) == pytest.approx(1.0, rel=1e-10)
    assert np.abs(w @ tq).max() < 1e-10
    tmax = np.abs(sv.torque([[b / 2, 0.0]])[0, 1])  # middle of a long side (b = 0.5: the side x = b / 2)
    assert tmax == pytest.approx(torsion_tau_max(1.0, b), rel=1e-3)
    sz = sv.shear_z(pts)
    np.testing.assert_allclose(w @ sz, (0.0, 1.0), atol=1e-10)
    assert abs(np.sum(w * (pts[:, 1] * sz[:, 0] - pts[:, 0] * sz[:, 1]))) < 1e-10
    sx = sv.shear_x(pts)
    np.testing.assert_allclose(w @ sx, (1.0, 0.0), atol=1e-10)
    assert sv.GJ == pytest.approx(torsion_beta(1.0, b) * b**3 * m.G, rel=1e-4)


def test_bad_input():
    """Errors where the input enters: degree, reference modulus, component names, disconnected
    components (a single flange is fine), points outside the section or of the wrong shape.
    """
    sec = pc.CrossSection.rectangle(1.0, 1.0, NU0, element="L4", n=(2, 2))
    with pytest.raises(pc.InputError, match="degree"):
        pc.section_properties(sec, degree=0)
    with pytest.raises(pc.InputError, match="reference_modulus"):
        pc.section_properties(sec, reference_modulus=-1.0)
    with pytest.raises(pc.InputError, match="no component 'web'"):
        pc.section_properties(sec, component="web")
    isec = pc.CrossSection.i_section(100.0, 80.0, 10.0, 10.0, STEEL, element="L4", mesh_size=10.0)
    with pytest.raises(pc.InputError, match="2 disconnected pieces"):
        pc.section_properties(isec, component=["top_flange", "bottom_flange"])
    flange = pc.section_properties(isec, component="top_flange")
    assert flange.area == pytest.approx(800.0, rel=1e-12) and flange.centroid[1] == pytest.approx(45.0, rel=1e-12)
    sv = saint_venant_stresses(sec, degree=1)
    with pytest.raises(pc.OutsideDomainError, match="outside the section"):
        sv.torque([[0.0, 0.0], [2.0, 0.0]])
    with pytest.raises(pc.InputError, match=r"shape \(n, 2\)"):
        sv.shear_x([[0.0, 0.0, 0.0]])
