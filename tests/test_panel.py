"""S3 (stiffened panel) at reduced cost: what the coupled Taylor models measure, and the
grid of one zone on its own.
"""

from __future__ import annotations

import dataclasses

import pytest
from mpi4py import MPI

import dolfinx_pdcuf as pc
from dolfinx_pdcuf.scene.builtin import panel_scene
from dolfinx_pdcuf.studies.rows import relative_change, run_row

pytestmark = pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="serial scene objects")

def _stringer_zone_only(kin: str, surface_correction: str):
    """S3 with the stringer zone alone, at dx = 1 (the skin is FE); the case with its points A, B, C."""
    case = panel_scene(kin, dx=2.0, stringer_dx=1.0, surface_correction=surface_correction)
    zones = tuple(z for z in case.scene.zones if z.name == "stringer_pd")
    return dataclasses.replace(case, scene=dataclasses.replace(case.scene, zones=zones))


def test_stringer_dx_sets_that_zone_only():
    zones = {z.name: z for z in panel_scene("TE1", dx=2.0, stringer_dx=1.0).scene.zones}
    assert zones["skin_pd"].dx == 2.0 and zones["stringer_pd"].dx == 1.0
    with pytest.raises(pc.InputError, match="stringer_pd.*not whole multiples of dx=0.7"):
        panel_scene("TE1", stringer_dx=0.7)


def test_te1_stringer_zone_needs_the_surface_correction():
    """TE1 bends the panel like a rigid section, so TE1-PD measures the PD stringer's axial
    stiffness: the 4 mm blade four particles thick (dx = 1, horizon 3) is 10 % soft with
    plain PD, and the volume surface correction brings it back to the FE stringer (measured:
    +9.63 / +9.62 % at A / B plain, +0.24 / +0.13 % with the correction).
    """
    pure = run_row(panel_scene("TE1", with_pd=False), "TE1")["quantities"]
    dev = {}
    for corr in ("none", "volume"):
        row = run_row(_stringer_zone_only("TE1", corr), corr)["quantities"]
        dev[corr] = [relative_change(row[k], pure[k]) for k in ("-u_z(A)", "-u_z(B)")]
    assert min(dev["none"]) > 5.0
    assert max(abs(v) for v in dev["volume"]) < 0.5


@pytest.mark.parametrize("kin, corrections", [("TE3", ("none", "volume"))])
def test_coupled_taylor_models_lie_between_pure_and_section_deformable(kin, corrections):
    """On S3 the coupled TE-N models differ from the pure ones by 3 - 40 %. That is the Taylor
    kinematics: the PD stringer frees the skin's polynomial field of the 30 mm blade. The
    coupled model moves from pure TE-N towards the pure-FE model that is section-deformable
    (L9) over the zones' span 100 <= y <= 400, at A, B and C alike, and stays short of it.
    Measured with the stringer zone at dx = 1 (fraction of the way at A / B / C): TE3 plain
    0.38 / 0.06 / 0.42, TE3 volume-corrected 0.10 / 0.38 / 0.25 (TE5 volume-corrected
    0.61 / 0.82 / 0.65, not run here for time).
    """
    keys = ("-u_z(A)", "-u_z(B)", "sigma_yy(C)")
    pure = run_row(panel_scene(kin, with_pd=False), kin)["quantities"]
    case = panel_scene("L9", with_pd=False)
    beam = dataclasses.replace(case.scene.beams[0],
                               kinematics=((0.0, 100.0, kin), (100.0, 400.0, "L9"), (400.0, 600.0, kin)))
    relaxed = run_row(dataclasses.replace(case, scene=dataclasses.replace(case.scene, beams=(beam,))),
                      "relaxed")["quantities"]
    for corr in corrections:
        row = run_row(_stringer_zone_only(kin, corr), corr)["quantities"]
        for k in keys:
            fraction = (row[k] - pure[k]) / (relaxed[k] - pure[k])
            assert 0.03 < fraction < 0.95, (corr, k, fraction)


def test_dependent_taylor_terms_are_named_when_the_solve_fails(monkeypatch):
    """TE12 on the skin and one stringer (the stringer zone's span) has terms that float64
    cannot tell apart: the coupled solve fails (measured: CG + GMG stops on negative
    curvature, MUMPS finds 53 null pivots in the KKT system), and the error names the beam,
    the span and the cure instead of only suspecting the supports. The failing solve takes
    20 - 50 s, so here the solve is replaced by its failure.
    """
    from dolfinx_pdcuf.scene.builder import build

    model = build(panel_scene("TE12", dx=2.0).scene)
    conds = {(y0, y1): c for y0, y1, c in model.beams[0].term_conditioning()}
    assert conds[(0.0, 100.0)] < 1e15 < conds[(100.0, 200.0)]

    def fail(*args, **kwargs):
        raise pc.SingularSystemError("the condensed coupled system could not be solved.")

    monkeypatch.setattr(model, "_solve", fail)
    with pytest.raises(pc.SingularSystemError, match=r"TE12 terms of beam 'panel' are numerically dependent .* "
                                                     r"at 100 <= y <= 200.*Lagrange expansion"):
        model.solve()
    te5 = build(panel_scene("TE5", with_pd=False).scene)
    assert max(c for *_, c in te5.beams[0].term_conditioning()) < 1e7  # measured 3.9e5, whole section
    monkeypatch.setattr(te5, "_solve", fail)
    with pytest.raises(pc.SingularSystemError) as err:
        te5.solve()
    assert "numerically dependent" not in str(err.value)
