"""Loads the way structural engineers state them: resultant end loads, varying tractions, rigid ends.

Sources: the work of a load on the six rigid motions is F . t + M . theta (principle of
virtual work; the defining property of an RBE3 distributing coupling); the rigid rule's
traction for a pure moment is the linear normal stress sigma = M x / I of beam theory and the
rotational shear tau = T r / I_p (closed forms over a rectangle: I = h b^3 / 12); the
resultant of a polynomial traction over a rectangle (closed-form integrals); the 3D dolfinx
solid (:mod:`dolfinx_pdcuf.solid`) on the same geometry for tip torque and tip shear about an
outside point; warping restraint stiffens a twisted I-beam (Vlasov's non-uniform torsion).
"""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest
from mpi4py import MPI

import dolfinx_pdcuf as pc
from dolfinx_pdcuf.cuf.beam import beam_rigid_modes
from dolfinx_pdcuf.cuf.quadrature import patch_quadrature
from dolfinx_pdcuf.scene.builder import build
from dolfinx_pdcuf.scene.types import BeamPart, PDPart, Scene

pytestmark = pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="serial section/beam objects")

MAT = pc.IsotropicMaterial(1.0e4, 0.25)
BX, HZ, L = 10.0, 6.0, 40.0  # rectangle width (x), height (z), beam length


@cache
def _rect(n: int = 2) -> pc.CrossSection:
    return pc.CrossSection.rectangle(BX, HZ, MAT, element="L9", n=(n, n))


def _resultant(model: pc.BeamModel, beam: pc.Beam, y: float, point) -> np.ndarray:
    """(F, M about point) of the model's consistent load vector: its work on the 6 rigid motions."""
    i = model.beam_index(beam)
    f = model.load_vector()[model.offsets[i]:model.offsets[i + 1]]
    return beam_rigid_modes(beam, (point[0], y, point[1])) @ f


@pytest.mark.parametrize("kin", ["L9", "TE3"])
@pytest.mark.parametrize("patch, rule", [(None, "rigid"), (pc.Rect(-2.0, 3.0, -1.0, 2.5), "rigid"),
                                         (None, "saint-venant")])
def test_resultant_load_is_exact_on_rigid_modes(kin, patch, rule):
    """Work of the consistent load on the rigid motions about the (outside) point = (F, M), to round-off."""
    b = pc.Beam(_rect(), kin, pc.AxialMesh.uniform(0.0, L, 4, "B3"))
    F, M, p = (1.0, -2.0, 3.0), (40.0, -5.0, 60.0), (20.0, -7.0)
    m = pc.BeamModel([b], [pc.Clamp(0.0)], [pc.ResultantLoad(L, F, M, point=p, patch=patch, rule=rule)])
    np.testing.assert_allclose(_resultant(m, b, L, p), [*F, *M], rtol=0, atol=1e-12 * 60.0)
    # the same resultant about another point (M' = M + (p - q) x F) gives the same load vector
    q = (0.0, 0.0)
    r = np.array([p[0] - q[0], 0.0, p[1] - q[1]])
    M2 = np.asarray(M) + np.cross(r, F)
    m2 = pc.BeamModel([b], [pc.Clamp(0.0)], [pc.ResultantLoad(L, F, M2, point=q, patch=patch, rule=rule)])
    np.testing.assert_allclose(m2.load_vector(), m.load_vector(), atol=1e-12 * np.abs(m.load_vector()).max())


def test_rigid_rule_is_beam_theory_stress():
    """Pure moments give sigma_yy = Mz x / Iz - Mx z / Ix and the torque the rotational shear T r / I_p."""
    pts, w = patch_quadrature(_rect(), None, degree=4)
    Iz, Ix = HZ * BX**3 / 12, BX * HZ**3 / 12
    Mx, T, Mz, Fy = 7.0, 11.0, 13.0, 120.0
    t = pc.ResultantLoad(L, force=(0.0, Fy, 0.0), moment=(Mx, T, Mz)).traction_at(pts, w)
    x, z = pts[:, 0], pts[:, 1]
    np.testing.assert_allclose(t[:, 1], Fy / (BX * HZ) + Mz * x / Iz - Mx * z / Ix, atol=1e-12 * np.abs(t).max())
    np.testing.assert_allclose(t[:, 0], T * z / (Ix + Iz), atol=1e-12 * np.abs(t).max())
    np.testing.assert_allclose(t[:, 2], -T * x / (Ix + Iz), atol=1e-12 * np.abs(t).max())


def test_saint_venant_rule_is_the_torsion_stress():
    """Rule "saint-venant", pure torque: the traction is the Saint-Venant torsion stress field
    (the remainder the rigid rule adds is the discretisation error of its resultant: < 1e-3).
    """
    from dolfinx_pdcuf.cuf.properties import saint_venant_stresses

    sec = _rect(4)
    pts, w = patch_quadrature(sec, None, degree=6)
    t = pc.ResultantLoad(L, moment=(0.0, 100.0, 0.0), rule="saint-venant").traction_at(pts, w, sec)
    tau = 100.0 * saint_venant_stresses(sec).torque(pts)
    assert np.abs(t[:, [0, 2]] - tau).max() <= 1e-3 * np.abs(tau).max()
    assert np.abs(t[:, 1]).max() <= 1e-12 * np.abs(tau).max()


def test_varying_traction_resultant_exact():
    """A linear and a quadratic traction over the rectangle: resultant and moment match the closed forms."""
    b = pc.Beam(_rect(), "L9", pc.AxialMesh.uniform(0.0, L, 4, "B3"))
    A, Ixx, Izz = BX * HZ, HZ * BX**3 / 12, BX * HZ**3 / 12  # int 1, int x^2, int z^2

    def lin(x, z):
        return np.column_stack([0.1 + 0.02 * z, 0.3 * x + 0.2 * z, -0.05 + 0.01 * x])

    m = pc.BeamModel([b], [pc.Clamp(0.0)], [pc.VaryingTraction(lin, y=L, degree=1)])
    # F = (0.1 A, 0, -0.05 A); M = int r x t: Mx = -int z ty, My = int (z tx - x tz), Mz = int x ty
    want = [0.1 * A, 0.0, -0.05 * A, -0.2 * Izz, 0.02 * Izz - 0.01 * Ixx, 0.3 * Ixx]
    np.testing.assert_allclose(_resultant(m, b, L, (0.0, 0.0)), want, rtol=0, atol=1e-12 * 100)

    def quad(x, z):
        return np.column_stack([0 * x, x * x, z * z])

    m = pc.BeamModel([b], [pc.Clamp(0.0)], [pc.VaryingTraction(quad, y=L, degree=2)])
    np.testing.assert_allclose(_resultant(m, b, L, (0.0, 0.0))[:3], [0.0, Ixx, Izz], rtol=1e-13)


@cache
def _solid() -> pc.SolidModel:
    return pc.SolidModel(_rect(4), y=(0.0, L), axial_size=2.5, comm=MPI.COMM_SELF)


@pytest.mark.parametrize("load", [
    pc.ResultantLoad(L, moment=(0.0, 100.0, 0.0)),                      # tip torque
    pc.ResultantLoad(L, force=(0.0, 0.0, -1.0), point=(20.0, 0.0)),     # shear about an outside point
    pc.VaryingTraction(lambda x, z: np.column_stack([0 * x, 0.01 * x, 0 * x]), y=L, degree=1),  # bending
    pc.ResultantLoad(L, moment=(0.0, 100.0, 0.0), rule="saint-venant"),
    pc.ResultantLoad(L, force=(1.0, 0.0, -1.0), point=(20.0, 1.0), rule="saint-venant"),
], ids=["torque", "offset-shear", "linear-traction", "sv-torque", "sv-offset-shear"])
def test_beam_and_solid_agree(load):
    """L9 (8 B4 elements, 4 x 4 L9 section) and the Q2 solid (8,019 dofs) under the same face load: 0.05 %."""
    b = pc.Beam(_rect(4), "L9", pc.AxialMesh.uniform(0.0, L, 8, "B4"))
    pts = [[4.0, L, 2.0], [5.0, L, 3.0], [-5.0, L, -3.0]]
    ub = pc.BeamModel([b], [pc.Clamp(0.0)], [load]).solve().displacement(pts)
    us = _solid().solve([pc.Clamp(0.0)], [load]).displacement(pts)
    assert np.abs(ub - us).max() <= 5e-4 * np.abs(us).max()  # measured 1.4e-4, 8.8e-5, 4.2e-5, 1.9e-4, 7.5e-5


def test_solid_fixed_rigid_end_is_a_clamp_and_free_one_on_a_clamp_refused():
    load = [pc.ResultantLoad(L, moment=(0.0, 100.0, 0.0))]
    p = [[4.0, L, 2.0]]
    u1 = _solid().solve([pc.RigidEnd(0.0, fixed=True)], load).displacement(p)
    u2 = _solid().solve([pc.Clamp(0.0)], load).displacement(p)
    np.testing.assert_allclose(u1, u2, rtol=1e-12, atol=0)
    with pytest.raises(pc.InputError, match="fixed=True"):
        _solid().solve([pc.Clamp(0.0), pc.Clamp(L), pc.RigidEnd(L)], load)
    with pytest.raises(pc.InputError, match="not an axial mesh layer"):
        _solid().solve([pc.Clamp(0.0), pc.RigidEnd(L - 1.0)], load)
    with pytest.raises(pc.InputError, match="shares its face"):
        _solid().solve([pc.Clamp(0.0), pc.RigidEnd(L), pc.RigidEnd(L, point=(1.0, 1.0))], load)


@pytest.mark.parametrize("load, match", [
    (pc.ResultantLoad(20.0, force=(0.0, 1.0, 0.0)), r"ResultantLoad: y = 20.0 is not an end face"),
    (pc.VaryingTraction(lambda x, z: np.column_stack([x, x, x]), y=L, patch=pc.Rect(4.8, 4.9, 0.0, 0.1)),
     r"VaryingTraction: the patch .* covers no whole facet"),
    (pc.ResultantLoad(L, force=(0.0, 1.0, 0.0), patch=pc.Rect(-5, 0, -3, 3)), r"two face loads' patches overlap"),
])
def test_solid_face_load_errors_name_the_load(load, match):
    loads = [load, pc.SurfaceTraction(L, pc.Rect(-5, 5, -3, 3), total_force=(0, 1, 0))] if "overlap" in match \
        else [load]
    with pytest.raises(pc.InputError, match=match):
        _solid().solve([pc.Clamp(0.0)], loads)


def _rigid_fit(face: np.ndarray, u: np.ndarray, y: float) -> tuple[np.ndarray, float]:
    """Least-squares rigid motion u = t + theta x (x - (0, y, 0)) of face points: (t, theta) and the max residual."""
    X = face - [0.0, y, 0.0]
    rows = np.zeros((3 * len(X), 6))
    for k in range(3):
        e = np.eye(3)[k]
        rows[:, k] = np.tile(e, len(X))
        rows[:, 3 + k] = np.cross(e, X).ravel()
    coef = np.linalg.lstsq(rows, u.ravel(), rcond=None)[0]
    return coef, float(np.abs(rows @ coef - u.ravel()).max())


@pytest.mark.parametrize("load", [
    pc.ResultantLoad(L, moment=(0.0, 100.0, 0.0)),                      # tip torque
    pc.ResultantLoad(L, force=(0.0, 0.0, -1.0), point=(20.0, 0.0)),     # tip shear about an outside point
], ids=["torque", "offset-shear"])
def test_solid_free_rigid_end_matches_beam(load):
    """Cantilever with a free rigid tip (RBE2 about the centroid): the solid's face stays rigid, its master
    load is the resultant about the reference point (work F . t + M . theta), and the L9 beam (8 B4, 4 x 4 L9)
    agrees with the Q2 solid on the tip motion (source: the 3D solid; same tolerance as the free-tip test).
    """
    face = np.array([[x, L, z] for x in (-5.0, -2.5, 0.0, 2.5, 5.0) for z in (-3.0, 0.0, 3.0)])
    sups = [pc.Clamp(0.0), pc.RigidEnd(L)]
    sol = _solid().solve(sups, [load])
    us = sol.displacement(face)
    cs, res = _rigid_fit(face, us, L)
    assert res <= 1e-8 * np.abs(us).max()  # measured 1e-15
    end = sol.solver_info["rigid_ends"][0]
    M = np.asarray(load.moment) + np.cross([load.point[0], 0.0, load.point[1]] if load.point else [0.0] * 3,
                                           load.force)
    np.testing.assert_allclose(end["load"], [*load.force, *M], rtol=0, atol=1e-12 * 100.0)
    np.testing.assert_allclose(np.concatenate([end["t"], end["theta"]]), cs, rtol=0, atol=1e-10 * np.abs(cs).max())
    b = pc.Beam(_rect(4), "L9", pc.AxialMesh.uniform(0.0, L, 8, "B4"))
    ub = pc.BeamModel([b], sups, [load]).solve().displacement(face)
    cb, _ = _rigid_fit(face, ub, L)
    assert np.abs(cb - cs).max() <= 5e-4 * np.abs(cs).max()  # measured 2.1e-5 (torque), 7.3e-5 (shear)
    assert np.abs(ub - us).max() <= 5e-4 * np.abs(us).max()  # measured 2.1e-5, 6.5e-5


def test_solid_free_rigid_end_loads_and_solvers():
    """A uniform SurfaceTraction and the equal ResultantLoad on the rigid face give the same masters' load and
    solution (only the resultant acts on a rigid face); GAMG with the reduced rigid-mode near null space
    converges to the MUMPS solution.
    """
    F = (0.5, 2.0, -1.0)
    sups = [pc.Clamp(0.0), pc.RigidEnd(L, point=(1.0, -3.0))]
    s1 = _solid().solve(sups, [pc.SurfaceTraction(L, None, total_force=F)])
    s2 = _solid().solve(sups, [pc.ResultantLoad(L, force=F, point=(0.0, 0.0))])
    e1, e2 = s1.solver_info["rigid_ends"][0], s2.solver_info["rigid_ends"][0]
    # resultant at the centroid, moved to p = (1, -3): M_p = (c - p) x F = (-1, 0, 3) x (0.5, 2, -1)
    np.testing.assert_allclose(e1["load"], [*F, -6.0, 0.5, -2.0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(e1["load"], e2["load"], atol=1e-12)
    np.testing.assert_allclose(s1.u.x.array, s2.u.x.array, rtol=0, atol=1e-10 * np.abs(s1.u.x.array).max())
    gamg = {"ksp_type": "cg", "pc_type": "gamg", "ksp_rtol": 1e-12, "ksp_atol": 0.0}
    s3 = _solid().solve(sups, [pc.SurfaceTraction(L, None, total_force=F)], petsc_options=gamg)
    assert s3.solver_info["pc_type"] == "gamg" and s3.solver_info["iterations"] < 200  # measured 52
    np.testing.assert_allclose(s3.u.x.array, s1.u.x.array, rtol=0, atol=1e-8 * np.abs(s1.u.x.array).max())


@cache
def _ibeam() -> pc.CrossSection:
    return pc.CrossSection.i_section(100, 80, 10, 10, MAT, element="L9", mesh_size=10.0)


_LB = 400.0  # I-beam cantilever length
_IFACE = np.array([[x, _LB, z] for x in (-40.0, -20.0, 0.0, 20.0, 40.0) for z in (45.0, -45.0)]
                  + [[0.0, _LB, z] for z in (-30.0, 0.0, 30.0)])  # flange tips and centres, web points


@cache
def _ibeam_torsion(kin: str) -> tuple[np.ndarray, np.ndarray]:
    """Tip-face displacements (free tip, rigid tip about (25, 0)) of the I-beam cantilever under a tip torque.

    ``kin`` is a beam expansion (8 B4 elements) or "solid" (the Q2 solid, 10 mm layers, 38,637 dofs).
    """
    load = [pc.ResultantLoad(_LB, moment=(0.0, 1.0e4, 0.0))]
    sups = [pc.Clamp(0.0), pc.RigidEnd(_LB, point=(25.0, 0.0))]
    if kin == "solid":
        m = pc.SolidModel(_ibeam(), y=(0.0, _LB), axial_size=10.0, comm=MPI.COMM_SELF)
        return tuple(m.solve(s, load).displacement(_IFACE) for s in (sups[:1], sups))
    b = pc.Beam(_ibeam(), kin, pc.AxialMesh.uniform(0.0, _LB, 8, "B4"))
    return tuple(pc.BeamModel([b], s, load).solve().displacement(_IFACE) for s in (sups[:1], sups))


@pytest.mark.parametrize("kin", ["L9", "TE4"])
def test_rigid_end_restrains_warping(kin):
    """I-beam cantilever, tip torque: a rigid tip keeps its face plane and twists less than a free tip."""
    Lb, face = _LB, _IFACE
    b = pc.Beam(_ibeam(), kin, pc.AxialMesh.uniform(0.0, Lb, 8, "B4"))
    load = [pc.ResultantLoad(Lb, moment=(0.0, 1.0e4, 0.0))]
    free, u = _ibeam_torsion(kin)
    coef, res = _rigid_fit(face, u, Lb)  # rigid motion of the face: u = a + theta x (r - r0), least squares
    assert res <= 1e-8 * np.abs(u).max()
    theta_free = np.mean((free[:10:2, 0] - free[1:10:2, 0]) / 90.0)  # flange shift / flange distance
    assert coef[4] > 0 and coef[4] < 0.95 * theta_free  # measured ratio: L9 0.43, TE4 0.66
    # a fixed rigid end is a clamp
    c1 = pc.BeamModel([b], [pc.RigidEnd(0.0, fixed=True)], load).solve().U
    c2 = pc.BeamModel([b], [pc.Clamp(0.0)], load).solve().U
    np.testing.assert_allclose(c1, c2, rtol=0, atol=1e-12 * np.abs(c2).max())


def test_solid_rigid_end_restrains_warping_like_the_beam():
    """The same I-beam in the Q2 solid (source: 3D elasticity): the free rigid tip stays plane, twists less
    than the warping-free tip, and the rigid/free twist ratio agrees with the L9 beam's to 2 %.
    """
    ratios = {}
    for kin in ("solid", "L9"):
        free, u = _ibeam_torsion(kin)
        coef, res = _rigid_fit(_IFACE, u, _LB)
        assert res <= 1e-8 * np.abs(u).max()  # measured 5e-16 (solid)
        ratios[kin] = coef[4] / np.mean((free[:10:2, 0] - free[1:10:2, 0]) / 90.0)
    assert 0.0 < ratios["solid"] < 0.95  # measured 0.4351
    assert abs(ratios["L9"] / ratios["solid"] - 1.0) <= 0.02  # measured L9 0.4349: -0.05 %


def test_resultant_load_in_a_scene_with_a_pd_zone():
    """Scene S1-like bar with a full-section PD zone: the resultant load acts on the tip beam piece."""
    sec = pc.CrossSection.rectangle(10, 10, MAT, element="L4", n=(1, 1), footprints={"z": pc.Rect(-5, 5, -5, 5)})

    def scene(load):
        return Scene((BeamPart("bar", sec, "TE1", (0, 40, 60, 100), "B2"),),
                     (PDPart("z", (-5, 40, -5), (5, 60, 5), 1.0, 1e4, m=2, layout="node", interface="face"),),
                     (pc.Clamp(0.0),), (load,))

    p = (30.0, -2.0)
    model = build(scene(pc.ResultantLoad(100.0, force=(0.0, 100.0, -1.0), moment=(0.0, 0.0, 1000.0), point=p)))
    tip = model.beam_model.beams[1]
    np.testing.assert_allclose(_resultant(model.beam_model, tip, 100.0, p), [0, 100, -1, 0, 0, 1000],
                               rtol=0, atol=1e-11)
    # an axial resultant through the centroid is the uniform traction: the same coupled solution
    pts = [[0, 100, 0], [5, 100, 5], [0, 20, 0]]
    u1 = build(scene(pc.ResultantLoad(100.0, force=(0, 100, 0)))).solve().fe.displacement(pts)
    u2 = build(scene(pc.SurfaceTraction(100.0, None, total_force=(0, 100, 0)))).solve().fe.displacement(pts)
    np.testing.assert_allclose(u1, u2, rtol=1e-10, atol=1e-14)
    assert abs(u1[0, 1] - 100 * 100 / (1e4 * 100)) < 0.1 * 0.01  # PL/EA = 0.01 (measured 9.43e-3)


@pytest.mark.parametrize("support, load, match", [
    (None, pc.ResultantLoad(50.0, force=(0.0, 1.0, 0.0)), "ResultantLoad at y = 50 .*PD zone 'z'"),
    (None, pc.ResultantLoad(np.int64(45), moment=(0.0, 1.0, 0.0), patch=pc.Rect(-1, 1, -1, 1)),
     "ResultantLoad at y = 45 .*PD zone 'z'"),
    (None, pc.VaryingTraction(lambda x, z: np.column_stack([0 * x, 1 + 0 * x, 0 * x]), y=55.0),
     "VaryingTraction at y = 55 .*PD zone 'z'"),
    (pc.RigidEnd(50.0), None, r"RigidEnd\(y=50.0.*lies inside PD zone 'z'"),
])
def test_scene_refuses_section_loads_through_a_pd_zone(support, load, match):
    """Loads and supports act on beam sections: one on a plane through a PD zone (y in (40, 60)) is refused."""
    sec = pc.CrossSection.rectangle(10, 10, MAT, element="L4", n=(1, 1), footprints={"z": pc.Rect(-5, 5, -5, 5)})
    sups = (pc.Clamp(0.0),) + ((support,) if support else ())
    loads = (load,) if load else (pc.ResultantLoad(100.0, force=(0.0, 1.0, 0.0)),)
    scene = Scene((BeamPart("bar", sec, "TE1", (0, 40, 60, 100), "B2"),),
                  (PDPart("z", (-5, 40, -5), (5, 60, 5), 1.0, 1e4, m=2, layout="node", interface="face"),),
                  sups, loads)
    with pytest.raises(pc.InputError, match=match):
        build(scene)


@pytest.mark.parametrize("make, match", [
    (lambda: pc.ResultantLoad(1.0, rule="plastic"), "rule='plastic'"),
    (lambda: pc.ResultantLoad(1.0, point=(1.0, 2.0, 3.0)), r"\(x, z\)"),
    (lambda: pc.ResultantLoad(1.0, force=(1.0, 2.0)), "three finite"),
    (lambda: pc.ResultantLoad(1.0, patch=(0, 1, 0, 1)), "must be a Rect"),
    (lambda: pc.ResultantLoad(1.0, patch=pc.Rect(0, 1, 0, 1), rule="saint-venant"), "whole face"),
    (lambda: pc.VaryingTraction((1.0, 2.0, 3.0)), "must be a callable"),
    (lambda: pc.VaryingTraction(lambda x, z: x, degree=-1), "degree"),
    (lambda: pc.RigidEnd(float("nan")), "finite"),
])
def test_bad_descriptions(make, match):
    with pytest.raises(pc.InputError, match=match):
        make()


def test_bad_traction_callable_and_degenerate_patch():
    b = pc.Beam(_rect(), "L9", pc.AxialMesh.uniform(0.0, L, 2, "B3"))
    with pytest.raises(pc.InputError, match=r"expected \(\d+, 3\)"):
        pc.BeamModel([b], [pc.Clamp(0.0)], [pc.VaryingTraction(lambda x, z: x, y=L)]).load_vector()
    with pytest.raises(pc.InputError, match="does not overlap"):
        pc.BeamModel([b], [pc.Clamp(0.0)], [pc.ResultantLoad(L, patch=pc.Rect(50, 60, 0, 1))]).load_vector()
