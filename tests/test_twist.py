"""BeamSolution.twist: the section's rigid in-plane motion, about the shear centre by default.

Sources: Vlasov's non-uniform torsion of a cantilever with the warping restrained at the clamp
(theta(L) = T / (G J) (L - tanh(k L) / k), k = sqrt(G J / (E I_w)), J and I_w from
section_properties); a load through the shear centre leaves the section untwisted (the
definition of the shear centre), and a rigid motion of the section is recovered exactly.
"""

from __future__ import annotations

import numpy as np
import pytest

import dolfinx_pdcuf as pc

E, NU = 1.0e4, 0.25
MAT = pc.IsotropicMaterial(E, NU)


@pytest.fixture(scope="module")
def ibeam():
    sec = pc.CrossSection.i_section(100, 80, 10, 10, MAT, element="L9", mesh_size=10.0)
    beam = pc.Beam(sec, "L9", pc.AxialMesh.uniform(0.0, 1000.0, 10, "B4"))
    return sec, beam


def test_ibeam_torque_twist_against_vlasov(ibeam):
    """Tip torque by the St-Venant rule: twist(L) about the shear centre within 1 % of Vlasov
    (benchmarks/bench_torsion.py measures +0.31 % on the flange centres).
    """
    sec, beam = ibeam
    p = sec.properties()
    L, T = 1000.0, 1.0e5
    torque = pc.ResultantLoad(L, moment=(0.0, T, 0.0), rule="saint-venant")
    sol = pc.BeamModel([beam], [pc.Clamp(0.0)], [torque]).solve()
    k = np.sqrt(p.GJ / (E * p.I_w))
    vlasov = T / p.GJ * (L - np.tanh(k * L) / k)
    tw = sol.twist(L)
    assert tw["twist"] == pytest.approx(vlasov, rel=0.01)
    # a doubly symmetric section under pure torque: the shear centre does not move
    assert abs(tw["u_x"]) < 1e-8 * abs(tw["twist"]) * 100 and abs(tw["u_z"]) < 1e-8 * abs(tw["twist"]) * 100
    # the rotation does not depend on the centre; the centre's translation does
    other = sol.twist(L, centre=(20.0, 10.0))
    assert other["twist"] == pytest.approx(tw["twist"], rel=1e-12)
    assert other["u_x"] == pytest.approx(tw["u_x"] + tw["twist"] * 10.0, rel=1e-12)


def test_load_through_the_shear_centre_does_not_twist():
    """Channel (web 100 x 5, flanges 50 x 5), L9 beam: a tip shear through the computed shear
    centre twists the mid-span section 50 times less than the same force through the centroid.

    (benchmarks/bench_torsion.py finds the zero-twist load point 0.6 % from the computed shear
    centre at this length; a Taylor model of the open section would not: TE4 gives a ratio of 13.)
    """
    web = pc.Rect(0.0, 5.0, -50.0, 50.0)
    top, bot = pc.Rect(5.0, 50.0, 45.0, 50.0), pc.Rect(5.0, 50.0, -50.0, -45.0)
    sec = pc.CrossSection.from_shapes({"c": [web, top, bot]}, {"c": MAT}, element="L9", mesh_size=5.0)
    p = sec.properties()
    L = 2000.0
    beam = pc.Beam(sec, "L9", pc.AxialMesh.uniform(0.0, L, 10, "B4"))

    def twist_with_force_at(x: float) -> float:
        load = pc.ResultantLoad(L, force=(0.0, 0.0, -100.0), point=(x, 0.0))
        return pc.BeamModel([beam], [pc.Clamp(0.0)], [load]).solve().twist(L / 2)["twist"]

    at_sc = twist_with_force_at(p.shear_centre[0])
    at_centroid = twist_with_force_at(p.centroid[0])
    assert abs(at_sc) < abs(at_centroid) / 50


def test_rigid_motion_is_recovered(ibeam):
    """A section moving rigidly (TE1 under a tip torque, no warping kinematics beyond TE1) gives
    the fitted twist equal to the point-wise rotation (u_x(top) - u_x(bottom)) / height.
    """
    sec, _ = ibeam
    beam = pc.Beam(sec, "TE1", pc.AxialMesh.uniform(0.0, 1000.0, 4, "B4"))
    sol = pc.BeamModel([beam], [pc.Clamp(0.0)], [pc.ResultantLoad(1000.0, moment=(0.0, 1e5, 0.0))]).solve()
    u = sol.displacement([[0.0, 1000.0, 45.0], [0.0, 1000.0, -45.0]])
    assert sol.twist(1000.0)["twist"] == pytest.approx((u[0, 0] - u[1, 0]) / 90.0, rel=1e-6)


def test_twist_bad_input(ibeam):
    sec, beam = ibeam
    sol = pc.BeamModel([beam], [pc.Clamp(0.0)], [pc.ResultantLoad(1000.0, moment=(0.0, 1.0, 0.0))]).solve()
    with pytest.raises(pc.InputError, match="centre"):
        sol.twist(500.0, centre="middle")
    with pytest.raises(pc.InputError, match="centre"):
        sol.twist(500.0, centre=(1.0, np.nan))
    with pytest.raises(pc.OutsideDomainError, match="no beam"):
        sol.twist(2000.0)
