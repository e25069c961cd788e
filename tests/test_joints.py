"""Variable kinematics along a beam: pieces of different CUF kinematics joined by a mortar
projection (dolfinx_pdcuf.cuf.joints: model only what a scene requires).

Sources: uniaxial tension (Timoshenko & Goodier) as the patch test of the joint (every
kinematics represents it, so the joined beam must reproduce it to round-off); rigid-body
motions as the null space of the joined structure; equilibrium of the reactions; the KKT and
condensed routes of the coupled model agreeing (docs/method/coupling.md).
"""

from __future__ import annotations

import numpy as np
import pytest
from mpi4py import MPI

import dolfinx_pdcuf as pc
from dolfinx_pdcuf.errors import InputError, SingularSystemError
from dolfinx_pdcuf.scene.builder import build
from dolfinx_pdcuf.scene.types import BeamPart, PDPart, Scene

pytestmark = pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="serial section/beam objects")

E, NU = 1.0e4, 0.25
MAT = pc.IsotropicMaterial(E, NU)
A, L = 10.0, 100.0


def _section(element: str = "L9") -> pc.CrossSection:
    return pc.CrossSection.rectangle(A, A, MAT, element=element, n=(2, 2))


def _pieces(sec, parts, element="B2"):
    beams, joints = [], []
    for k, (y0, y1, kin, n) in enumerate(parts):
        beams.append(pc.Beam(sec, kin, pc.AxialMesh.uniform(y0, y1, n, element), name=f"p{k}"))
        if k:
            joints.append(pc.BeamJoint(f"p{k - 1}", f"p{k}"))
    return beams, joints


@pytest.mark.parametrize("kins", [("TE1", "L9"), ("L9", "TE2"), ("TE2", "TE4"), ("TE1", "L9", "TE3")])
def test_joint_passes_the_tension_patch_test(kins):
    """sigma_yy = 1 through joints: u = (-nu x, y, -nu z)/E to 1e-10 of L/E on both sides of
    every joint (measured 5e-14 for TE1|L9, 1.5e-14 for L9|TE2).
    """
    sec = _section()
    n = len(kins)
    parts = [(L * k / n, L * (k + 1) / n, kin, 2) for k, kin in enumerate(kins)]
    beams, joints = _pieces(sec, parts)
    sup = [pc.FixDofs(0.0, components=(1,)), pc.Symmetry("x"), pc.Symmetry("z")]
    sol = pc.BeamModel(beams, sup, [pc.SurfaceTraction(L, None, traction=(0, 1.0, 0))], joints=joints).solve()
    ys = np.concatenate([[p[0], p[1], 0.5 * (p[0] + p[1])] for p in parts])
    P = np.column_stack([np.tile([3.0, -4.0, 1.5], ys.size // 3 + 1)[: ys.size], ys,
                         np.tile([-2.0, 4.5, 0.5], ys.size // 3 + 1)[: ys.size]])
    exact = np.column_stack([-NU * P[:, 0] / E, P[:, 1] / E, -NU * P[:, 2] / E])
    assert np.abs(sol.displacement(P) - exact).max() < 1e-10 * L / E
    np.testing.assert_allclose(sol.reaction(0.0), [0.0, -A * A, 0.0], atol=1e-8 * A * A)


def test_joint_of_equal_kinematics_is_the_single_beam():
    """A joint between two TE3 pieces is the identity projection: the same cantilever tip as
    one TE3 beam with the same elements, to 1e-10 relative.
    """
    sec = _section("L4")
    load = [pc.SurfaceTraction(L, None, total_force=(0.0, 0.0, -1.0))]
    one = pc.BeamModel([pc.Beam(sec, "TE3", pc.AxialMesh.uniform(0.0, L, 4, "B4"))], [pc.Clamp(0.0)], load)
    beams, joints = _pieces(sec, [(0.0, 50.0, "TE3", 2), (50.0, L, "TE3", 2)], "B4")
    two = pc.BeamModel(beams, [pc.Clamp(0.0)], load, joints=joints)
    P = [[0.0, L, 0.0], [5.0, 50.0, 5.0], [-5.0, 25.0, 2.0]]
    u1, u2 = one.solve().displacement(P), two.solve().displacement(P)
    assert np.abs(u1 - u2).max() < 1e-10 * np.abs(u1).max()


def test_joined_structure_has_exactly_six_rigid_modes():
    """Z^T K Z of a free TE2 | L9 | TE1 beam (joints eliminated) has a 6-dimensional null space:
    the joints neither lose rigid motions nor add spurious ones (eigenvalue gap > 1e8).
    """
    sec = _section()
    beams, joints = _pieces(sec, [(0.0, 30.0, "TE2", 1), (30.0, 60.0, "L9", 1), (60.0, 90.0, "TE1", 1)])
    m = pc.BeamModel(beams, joints=joints)
    slaves, _ = m.joint_constraints()
    free = np.setdiff1d(np.arange(m.num_dofs), slaves)
    Z = m.joint_map()[:, free]
    Kr = (Z.T @ m.stiffness() @ Z).toarray()
    ev = np.sort(np.abs(np.linalg.eigvalsh(0.5 * (Kr + Kr.T))))
    assert ev[5] < 1e-10 * ev[-1]
    assert ev[6] > 1e8 * ev[5]


def test_mixed_cantilever_between_its_pure_models():
    """Bending through a TE2 | L9 joint: tip deflection within 0.3 % of both the pure TE2 and
    the pure L9 cantilevers (measured: L9 0.040048, TE2 0.039988, L9(0-20) | TE2 0.040018), and
    the clamp reaction balances the load to 1e-9.
    """
    sec = _section()
    load = [pc.SurfaceTraction(L, None, total_force=(0.0, 0.0, -1.0))]

    def tip(parts):
        beams, joints = _pieces(sec, parts, "B4")
        sol = pc.BeamModel(beams, [pc.Clamp(0.0)], load, joints=joints).solve()
        return -sol.displacement([[0.0, L, 0.0]])[0, 2], sol

    w_l9, _ = tip([(0.0, L, "L9", 10)])
    w_te, _ = tip([(0.0, L, "TE2", 10)])
    w_mix, sol = tip([(0.0, 20.0, "L9", 2), (20.0, L, "TE2", 8)])
    assert abs(w_mix / w_l9 - 1) < 3e-3 and abs(w_mix / w_te - 1) < 3e-3
    np.testing.assert_allclose(sol.reaction(0.0), [0.0, 0.0, 1.0], atol=1e-9)


def test_supports_are_checked_over_the_joined_structure():
    """A clamp on the first piece holds the joined beam; without the joint the second piece
    floats and the solve stops before factorising, naming it.
    """
    sec = _section()
    beams, joints = _pieces(sec, [(0.0, 50.0, "TE2", 2), (50.0, L, "L9", 2)])
    load = [pc.SurfaceTraction(L, None, total_force=(0.0, 0.0, -1.0))]
    pc.BeamModel(beams, [pc.Clamp(0.0)], load, joints=joints).check_supports()
    with pytest.raises(SingularSystemError, match="'p1'"):
        pc.BeamModel(beams, [pc.Clamp(0.0)], load).solve()


def test_joint_bad_input():
    sec = _section()
    a = pc.Beam(sec, "TE2", pc.AxialMesh.uniform(0.0, 50.0, 2, "B2"), name="a")
    b = pc.Beam(sec, "L9", pc.AxialMesh.uniform(60.0, 100.0, 2, "B2"), name="b")
    with pytest.raises(InputError, match="share no end"):
        pc.BeamModel([a, b], [pc.Clamp(0.0)], joints=[pc.BeamJoint("a", "b")]).joint_constraints()
    with pytest.raises(InputError, match="no beam named 'c'"):
        pc.BeamModel([a, b], joints=[pc.BeamJoint("a", "c")])
    with pytest.raises(InputError, match="itself"):
        pc.BeamJoint("a", "a")
    holed = pc.CrossSection.rectangle(A, A, MAT, element="L9", mesh_size=5.0, footprints={"h": pc.Rect(0, 5, 0, 5)})
    c = pc.Beam(holed, "L9", pc.AxialMesh.uniform(50.0, 100.0, 1, "B2"),
                segments=[pc.BeamSegment(50.0, 100.0, exclude_footprints=("h",))], name="c")
    d = pc.Beam(holed, "TE2", pc.AxialMesh.uniform(0.0, 50.0, 1, "B2"), name="d")
    with pytest.raises(InputError, match="differ"):
        pc.BeamModel([d, c], [pc.Clamp(0.0)], joints=[pc.BeamJoint("d", "c")]).joint_constraints()


# ------------------------------------------------------------------------------ scenes
def _bar_scene(kinematics, near_zones=None, near_margin=0.0, m=2.0):
    sec = pc.CrossSection.rectangle(A, A, MAT, element="L9", n=(1, 1), footprints={"pd": pc.Rect(-5, 5, -5, 5)})
    part = BeamPart("bar", sec, kinematics, (0.0, 20.0, 40.0, 60.0, 80.0, 100.0), "B2",
                    near_zones=near_zones, near_margin=near_margin)
    zone = PDPart("pd", (-5.0, 40.0, -5.0), (5.0, 60.0, 5.0), dx=1.0, E=E, m=m)
    return Scene((part,), (zone,), (pc.Clamp(0.0),), (pc.SurfaceTraction(L, None, total_force=(0.0, 100.0, 0.0)),))


def test_scene_near_zones_builds_pieces_and_joints():
    """near_zones="L9" with a margin of 15 reaches the next element ends (20 and 80): the bar
    split by its full-section zone becomes TE1 [0, 20] | L9 [20, 40] and L9 [60, 80] | TE1 [80, 100].
    A margin of 0 gives the same: a joint never sits on a zone's face.
    """
    for margin in (0.0, 15.0):
        model = build(_bar_scene("TE1", near_zones="L9", near_margin=margin))
        assert [b.axial.y1 for b in model.beams] == [20.0, 40.0, 80.0, 100.0]
    model = build(_bar_scene("TE1", near_zones="L9", near_margin=15.0))
    got = [(b.name, b.kinematics, b.axial.y0, b.axial.y1) for b in model.beams]
    assert got == [("bar[0].0", "TE1", 0.0, 20.0), ("bar[0].1", "L9", 20.0, 40.0),
                   ("bar[1].0", "L9", 60.0, 80.0), ("bar[1].1", "TE1", 80.0, 100.0)]
    assert [(j.a, j.b, j.y) for j in model.joints] == [("bar[0].0", "bar[0].1", 20.0), ("bar[1].0", "bar[1].1", 80.0)]


def test_condensed_upper_triangle_with_joints_is_that_of_the_whole_rows():
    """With beam joints the product term T1 of the condensation has FE rows too (the dofs next to a
    joint's slave), which keep all of their entries in T1^T while the PD rows' lower ones are left
    out (225 of 36,087 entries read, the rest not formed: the mixed case of the selection on one
    rank): the upper triangle written for SBAIJ is still exactly that of the whole condensed rows,
    and each row's absolute sum (what PETSc's infinity norm is given) that of the whole row.
    """
    import scipy.sparse as sp

    model = build(_bar_scene("TE1", near_zones="L9", near_margin=15.0)).hybrid
    assert model.tied_dofs().size > sum(3 * t.particles.size for t in model.ties)  # joint slaves too
    system = model.system()
    _, _, _, Kc, _ = system.condensed()
    *_, Kt, _ = system.condensed(split=True, triangles=True)
    assert abs(Kt.upper - sp.triu(Kc)).max() == 0.0 and Kt.nnz == sp.triu(Kc).nnz
    np.testing.assert_allclose(Kt.abs_row_sums, abs(Kc).sum(axis=1), rtol=1e-14)


def test_coupled_scene_with_variable_kinematics_kkt_equals_condensed():
    """PD bar tied to L9 pieces that are joined to TE1 pieces: the KKT and condensed routes give
    the same U to 1e-9 relative, B U = 0 to round-off, and the tie multipliers carry the
    +-100 N of the bar to 1e-8 (the joint rows sit after the tie rows). The tip agrees with
    all-L9 to 2e-3 (measured 1.19e-3 with the default tied B2; the L9 pieces' shear tying is
    what differs, TE1 is the same tied or not).
    """
    model = build(_bar_scene("TE1", near_zones="L9", near_margin=15.0))
    kkt, cond = model.solve(route="kkt"), model.solve(route="condensed")
    Uk, Uc = kkt.hybrid.U, cond.hybrid.U
    assert np.abs(Uk - Uc).max() < 1e-9 * np.abs(Uk).max()
    for s in (kkt, cond):
        assert s.hybrid.info.constraint_relative < 1e-12
        assert s.hybrid.info.residual_equilibrium < 1e-9
        forces = sorted(float(s.hybrid.interface_force(t)[1]) for t in range(len(model.ties)))
        np.testing.assert_allclose(forces, [-100.0, 100.0], rtol=1e-8)
    tip_mixed = kkt.fe.displacement([[0.0, L, 0.0]])[0, 1]
    tip_l9 = build(_bar_scene("L9")).solve(route="kkt").fe.displacement([[0.0, L, 0.0]])[0, 1]
    assert abs(tip_mixed / tip_l9 - 1) < 2e-3


@pytest.mark.parametrize("kin, match", [
    (((0.0, 20.0, "TE1"), (40.0, 100.0, "L9")), "without gaps"),
    (((0.0, 50.0, "TE1"), (50.0, 100.0, "L9")), "not an element end"),
    (((0.0, 40.0, "TE1"), (40.0, 80.0, "L9")), "end at 80"),
])
def test_scene_kinematics_ranges_bad_input(kin, match):
    with pytest.raises(InputError, match=match):
        build(_bar_scene(kin))


def test_scene_ranges_and_near_zones_exclusive():
    with pytest.raises(InputError, match="not both"):
        _bar_scene(((0.0, 100.0, "TE1"),), near_zones="L9")
