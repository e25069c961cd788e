"""Declarative scenes: automatic holes, interface detection on end and lateral faces,
solver routes, bad input.
"""

from __future__ import annotations

from dataclasses import replace
from functools import cache

import numpy as np
import pytest
from mpi4py import MPI

import dolfinx_pdcuf as pc
from dolfinx_pdcuf.errors import InputError
from dolfinx_pdcuf.scene.builder import build
from dolfinx_pdcuf.scene.types import BeamPart, PDPart, Scene

pytestmark = pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="serial scene objects")

MAT = pc.IsotropicMaterial(1.0e4, 0.25)
PATCH = pc.Rect(30, 40, 40, 50)
A, B = (0.0, 400.0, 0.0), (40.0, 400.0, 45.0)


def _ibeam_scene(kin: str, zones: bool, dx: float = 2.0) -> Scene:
    """A short S2-like cantilever (L = 400) with two PD zones embedded in the walls over
    y in [150, 250] (a cap in the loaded flange, a band of the web), at a coarse dx = 2.
    """
    fps = {"cap": pc.Rect(16, 40, 40, 50), "arm": pc.Rect(-5, 5, 0, 12), "load": PATCH}
    el = "L9" if kin == "L9" else "L4"
    sec = pc.CrossSection.i_section(100, 80, 10, 10, MAT, element=el, mesh_size=5.0 if el == "L9" else 10.0,
                                    footprints=fps)
    ends = (0.0, 50.0, 100.0, 150.0, 250.0, 300.0, 350.0, 400.0)
    pds = (PDPart("cap", (16, 150, 40), (40, 250, 50), dx, 1e4, m=3),
           PDPart("arm", (-5, 150, 0), (5, 250, 12), dx, 1e4, m=3)) if zones else ()
    return Scene((BeamPart("ibeam", sec, kin, ends, "B4"),), pds, (pc.Clamp(0.0),),
                 (pc.SurfaceTraction(400.0, PATCH, total_force=(0, 0, -100.0)),), name="ibeam")


@cache
def _solved(kin: str, zones: bool, route: str = "auto"):
    model = build(_ibeam_scene(kin, zones))
    return model, model.solve(route=route)


def test_pure_fe_scene_builds_no_pd():
    """A scene without zones is a BeamModel only: nothing is built that it does not use."""
    model, sol = _solved("TE4", False)
    assert model.blocks == [] and model.hybrid is None and sol.hybrid is None
    assert len(model.beams) == 1 and len(model.beams[0].segments) == 1


@pytest.mark.parametrize("kin", ["TE4", "L9"])
def test_embedded_zones_lateral_interfaces(kin):
    """PD zones inside the walls: the beam section is holed over [150, 250], the particles
    tied are those in beam material (end faces and lateral faces, never free faces), the
    unloaded zones are in equilibrium (their multipliers sum to zero), and the coupled
    deflections at A and B stay within 2 % of the pure-FE model of the same kinematics.
    The paper reports 0.2 - 0.6 % at dx = 1; this coarse variant has dx = 2, so a 10 mm wall
    is 5 particles thick with a horizon of 6 mm and nearly every particle feels the free
    surface (the PD skin effect softens the zones by about 1 %).
    """
    model, sol = _solved(kin, True)
    _, pure = _solved(kin, False)
    beam = model.beams[0]
    assert [s.exclude_footprints for s in beam.segments] == [(), ("cap", "arm"), ()]
    for zi, name in enumerate(("cap", "arm")):
        block = model.blocks[zi]
        z = model.scene.zones[zi]
        tie = next(i for i, t in enumerate(model.ties) if t.block == zi)
        x = block.x[model.ties[tie].particles]
        inside_y = (x[:, 1] > 150 + 6) & (x[:, 1] < 250 - 6)
        if name == "cap":  # lateral face x = 16 touches the flange; x = 40, z = 40, z = 50 are free
            assert np.all(x[inside_y, 0] <= 16 + 1e-9) and np.any(x[:, 0] < 16)
        else:  # the web band: faces z = 0 and z = 12 touch the web, x = -5, 5 are free
            assert np.all((x[inside_y, 2] <= 0 + 1e-9) | (x[inside_y, 2] >= 12 - 1e-9))
        lam = sol.hybrid.multipliers(tie)
        assert np.abs(lam.sum(axis=0)).max() < 1e-8 * 100.0
        assert z.tie_depth == 6.0
    info = sol.hybrid.info
    assert info.constraint_relative < 1e-10 and info.residual_equilibrium < 1e-8
    u, u0 = -sol.fe.displacement([A, B])[:, 2], -pure.fe.displacement([A, B])[:, 2]
    np.testing.assert_allclose(u, u0, rtol=2e-2)


def test_routes_agree():
    """KKT (MUMPS LU), condensed (MUMPS Cholesky) and condensed CG + GAMG give the same
    deflections and multipliers (to the iterative tolerance for CG).
    """
    _, kkt = _solved("TE4", True, "kkt")
    _, cho = _solved("TE4", True, "condensed")
    _, amg = _solved("TE4", True, "condensed-gamg")
    u = [s.fe.displacement([A, B]) for s in (kkt, cho, amg)]
    np.testing.assert_allclose(u[1], u[0], rtol=1e-9)
    np.testing.assert_allclose(u[2], u[0], rtol=1e-6)
    np.testing.assert_allclose(cho.hybrid.lam, kkt.hybrid.lam, atol=1e-8 * np.abs(kkt.hybrid.lam).max())


def test_full_section_zone_splits_the_beam():
    sec = pc.CrossSection.rectangle(10, 10, MAT, element="L4", n=(1, 1), footprints={"z": pc.Rect(-5, 5, -5, 5)})
    sc = Scene((BeamPart("bar", sec, "TE1", (0, 40, 60, 100), "B2"),),
               (PDPart("z", (-5, 40, -5), (5, 60, 5), 1.0, 1e4, m=2, layout="node", interface="face"),),
               (pc.Clamp(0.0),), (pc.SurfaceTraction(100.0, None, total_force=(0, 100, 0)),))
    model = build(sc)
    assert [b.name for b in model.beams] == ["bar[0]", "bar[1]"]
    assert [b.axial.ends for b in model.beams] == [(0.0, 40.0), (60.0, 100.0)]
    assert model.pd_dofs == 3 * 11 * 11 * 21


def _bar(zones, footprints={"z": pc.Rect(-5, 5, -5, 5)}, ends=(0, 40, 60, 100)):
    sec = pc.CrossSection.rectangle(10, 10, MAT, element="L4", n=(1, 1), footprints=footprints)
    return Scene((BeamPart("bar", sec, "TE1", ends, "B2"),), zones, (pc.Clamp(0.0),))


@pytest.mark.parametrize(
    "scene, match",
    [
        (lambda: _bar((PDPart("z", (-5, 40, -5), (5, 60, 5), 1.0, 1e4),
                       PDPart("w", (-5, 50, -5), (5, 70, 5), 1.0, 1e4))),
         "overlap"),
        (lambda: _bar((PDPart("z", (-5, 140, -5), (5, 160, 5), 1.0, 1e4),)), "lies in no beam"),
        (lambda: _bar((PDPart("q", (-5, 40, -5), (5, 60, 5), 1.0, 1e4),)), "no footprint named 'q'"),
        (lambda: _bar((PDPart("z", (-5, 45, -5), (5, 60, 5), 1.0, 1e4),)), "not an element end"),
        (lambda: _bar((PDPart("z", (-4, 40, -5), (5, 60, 5), 1.0, 1e4),)), "must coincide"),
        (lambda: PDPart("z", (-5, 40, -5), (5, 60, 5), 1.0, 1e4, layout="cell", interface="face"), "node layout"),
        (lambda: PDPart("z", (-5, 40, -5), (5, 30, 5), 1.0, 1e4), "hi > lo"),
        (lambda: PDPart("z", (-5, 40, -5), (5, 60, 5), 3.0, 1e4), "not whole multiples of dx=3"),
        (lambda: PDPart("z", (-5, 40, -5), (5, 60, 5), 0.0, 1e4), "finite positive grid spacing"),
        (lambda: _bar((PDPart("z", (-5, 40, -5), (5, 60, 5), 1.5, 1e4),)), r"sides \(10, 20, 10\)"),
    ],
)
def test_bad_scenes(scene, match):
    with pytest.raises(pc.InputError, match=match):
        build(scene())


def test_beam_part_mitc_reaches_the_axial_mesh():
    """``BeamPart(mitc=...)`` is the axial mesh's: None gives the element's default (B2 tied)."""
    from dolfinx_pdcuf.scene.builtin import bar_scene

    scene = bar_scene("TE1", dx=2.0).scene
    for mitc, want in ((None, True), (False, False)):
        part = replace(scene.beams[0], mitc=mitc)
        model = build(replace(scene, beams=(part,)))
        assert {b.axial.mitc for b in model.beams} == {want}
    with pytest.raises(InputError, match="mitc='yes'"):
        replace(scene.beams[0], mitc="yes")
