"""Bad and extreme inputs to scenes, PD zones, supports and loads of coupled models.

Each case asserts the exact outcome: the right value (against an independent expectation:
equilibrium, a finer beam mesh, the same model with explicit options) or the error type and
the key words of its message, or the warning. Coarse models (the S1 bar of
dolfinx_pdcuf.scene.builtin with dx = 2, L9 with one section element, B2 beams).
"""

from __future__ import annotations

import warnings
from dataclasses import replace
from functools import cache

import numpy as np
import pytest

import dolfinx_pdcuf as pc
from dolfinx_pdcuf.errors import InputError
from dolfinx_pdcuf.scene.builtin import bar_scene, ibeam_scene, panel_scene

E, NU = 1.0e4, 0.25
MAT = pc.IsotropicMaterial(E, NU)
P = 100.0
TIP = [[0.0, 100.0, 0.0]]
COARSE = (0.0, 40.0, 60.0, 100.0)


@cache
def _bar_section(nu: float = NU) -> pc.CrossSection:
    return pc.CrossSection.rectangle(10.0, 10.0, pc.IsotropicMaterial(E, nu), element="L9", n=(1, 1),
                                     footprints={"z": pc.Rect(-5, 5, -5, 5)})


@cache
def _tee_section() -> pc.CrossSection:
    """A T: web 10 x 40 (x in [-5, 5], z in [-20, 20]) under a flange 40 x 10; footprints in the
    web ("web_pd") and one reaching from the web into the void beside it ("void_pd").
    """
    return pc.CrossSection.from_shapes(
        {"web": pc.Rect(-5, 5, -20, 20), "flange": pc.Rect(-20, 20, 20, 30)}, {"web": MAT, "flange": MAT},
        element="L9", footprints={"web_pd": pc.Rect(-5, 5, -10, 0), "void_pd": pc.Rect(-5, 15, -10, 0)})


def _zone(name: str = "z", lo=(-5.0, 40.0, -5.0), hi=(5.0, 60.0, 5.0), **kw) -> pc.PDPart:
    kw = {"dx": 2.0, "E": E, "m": 3.0, "layout": "node", **kw}
    return pc.PDPart(name, lo, hi, **kw)


def _bar(zones=None, ends=COARSE, supports=(pc.Clamp(0.0),), loads=None, nu: float = NU, **beam_kw) -> pc.Scene:
    """S1-like bar 10 x 10 x 100, clamped at y = 0, 100 N axial on y = 100, PD zone 40 <= y <= 60."""
    zones = (_zone(),) if zones is None else zones
    loads = (pc.SurfaceTraction(100.0, None, total_force=(0.0, P, 0.0)),) if loads is None else loads
    return pc.Scene((pc.BeamPart("bar", _bar_section(nu), "L9", ends, "B2", **beam_kw),), zones, supports, loads)


def _tip(scene: pc.Scene, route: str = "kkt") -> float:
    return float(pc.build(scene).solve(route).fe.displacement(TIP)[0, 1])


# ---------------------------------------------------------------------------- PDPart input
PDPART_ERRORS = {
    "lo 2 coords": (dict(lo=(0.0, 40.0)), "finite \\(x, y, z\\) corners"),
    "lo nan": (dict(lo=(np.nan, 40.0, -5.0)), "finite \\(x, y, z\\) corners"),
    "lo text": (dict(lo=("a", 40.0, -5.0)), "finite \\(x, y, z\\) corners \\(three numbers"),
    "hi below lo": (dict(hi=(5.0, 30.0, 5.0)), "need hi > lo"),
    "dx zero": (dict(dx=0.0), "dx=0.0 must be a finite positive"),
    "dx negative": (dict(dx=-2.0), "dx=-2.0 must be a finite positive"),
    "dx bool": (dict(dx=True), "dx=True must be a finite positive"),
    "dx string": (dict(dx="2"), "dx='2' must be a finite positive"),
    "dx not dividing": (dict(dx=3.0), "not whole multiples of dx=3"),
    "E negative": (dict(E=-1.0), "E = -1.0 must be a finite positive"),
    "E string": (dict(E="1e4"), "E = '1e4' must be a real number"),
    "m below 1": (dict(m=0.5), "Use m >= 1"),
    "interface unknown": (dict(interface="lateral"), "interface='lateral'; expected 'face', 'layer' or 'overlap'"),
    "face needs node layout": (dict(interface="face", layout="cell"), "grid-node layout"),
    "overlap negative": (dict(interface="overlap", overlap=-1.0), "overlap=-1.0 must be a positive length"),
    "overlap nan": (dict(interface="overlap", overlap=np.nan), "overlap=nan must be a positive length"),
    "overlap bool": (dict(interface="overlap", overlap=True), "overlap=True must be a positive length"),
    "overlap without overlap interface": (dict(interface="layer", overlap=4.0),
                                          "overlap=4.0 is used by interface='overlap' only"),
    "unknown option": (dict(horizon=6.0), "unknown option\\(s\\) \\['horizon'\\]"),
    "layout unknown": (dict(layout="nodes"), "layout = 'nodes'; expected one of"),
    "surface correction unknown": (dict(surface_correction="yes"), "surface_correction = 'yes'"),
}


@pytest.mark.parametrize("case", PDPART_ERRORS)
def test_pdpart_bad_input(case):
    kw, match = PDPART_ERRORS[case]
    with pytest.raises(InputError, match=match):
        _zone(**kw)


def test_pdpart_zone_and_parameters():
    with pytest.raises(InputError, match="either zone= or the zone's parameters"):
        pc.PDPart("z", (-5, 40, -5), (5, 60, 5), dx=2.0, zone=_zone().zone)


@pytest.mark.parametrize("name", [3, "", None])
def test_pdpart_name_must_be_a_nonempty_string(name):
    with pytest.raises(InputError, match="name=.* must be a non-empty string"):
        _zone(name=name)


# ---------------------------------------------------------------------------- BeamPart / Scene input
def test_beampart_kinematics_ranges_malformed():
    with pytest.raises(InputError, match="expected a name such as 'TE2'"):
        pc.BeamPart("bar", _bar_section(), ((0.0, 50.0),), COARSE)


def test_beampart_near_margin_negative():
    with pytest.raises(InputError, match="near_margin=-1.0 must be a length >= 0"):
        pc.BeamPart("bar", _bar_section(), "L9", COARSE, near_zones="L9", near_margin=-1.0)


@pytest.mark.parametrize("value", ["yes", 1])
def test_beampart_tie_element_ends_type(value):
    with pytest.raises(InputError, match="tie_element_ends=.* expected True, False or None"):
        pc.BeamPart("bar", _bar_section(), "L9", COARSE, tie_element_ends=value)


def test_scene_name_must_be_a_string():
    with pytest.raises(InputError, match="name=3 must be a string"):
        pc.Scene((pc.BeamPart("bar", _bar_section(), "L9", COARSE, "B2"),), name=3)


def test_scene_without_beams():
    with pytest.raises(InputError, match="no beams"):
        pc.Scene(())


@pytest.mark.parametrize("field, value, match", [
    ("beams", ("bar",), "beams holds a str, expected BeamPart"),
    ("zones", ("z",), "zones holds a str, expected PDPart"),
    ("supports", (pc.SurfaceTraction(100.0, None, total_force=(0, 1, 0)),),
     "supports holds a SurfaceTraction, expected"),
    ("loads", (pc.Clamp(0.0),), "loads holds a Clamp, expected"),
])
def test_scene_wrong_item_types(field, value, match):
    kw = dict(beams=(pc.BeamPart("bar", _bar_section(), "L9", COARSE, "B2"),), zones=(_zone(),),
              supports=(pc.Clamp(0.0),), loads=())
    kw[field] = value
    with pytest.raises(InputError, match=match):
        pc.Scene(**kw)


def test_build_needs_a_scene():
    with pytest.raises(InputError, match="expected a Scene, got SceneCase"):
        pc.build(bar_scene())


# ---------------------------------------------------------------------------- zone placement
@pytest.mark.parametrize("zones, match", [
    ((_zone("z"), _zone("z", lo=(-5, 60, -5), hi=(5, 70, 5))), "PD zone names must be distinct"),
    ((_zone("z"), _zone("w", lo=(-5, 50, -5), hi=(5, 70, 5))), "'z' and 'w' overlap"),
    ((_zone(lo=(-5, 110, -5), hi=(5, 120, 5)),), "lies in no beam"),
    ((_zone(lo=(-5, 90, -5), hi=(5, 110, 5)),), "lies in no beam"),
    ((_zone(lo=(-10, 40, -5), hi=(10, 60, 5)),), "lies in no beam"),
    ((_zone(lo=(-5, 40, -5), hi=(5, 50, 5)),), "y = 50, which is not an element end"),
    ((_zone("other"),), "no footprint named 'other'"),
    ((_zone(lo=(-5, 40, -5), hi=(5, 60, 3)),), "footprint 'z' is Rect.* but the PD zone's"),
])
def test_zone_placement_errors(zones, match):
    with pytest.raises(InputError, match=match):
        pc.build(_bar(zones=zones))


def _tee(zone: pc.PDPart, supports=(pc.Clamp(0.0),), loads=None) -> pc.Scene:
    loads = (pc.SurfaceTraction(100.0, None, total_force=(0.0, P, 0.0)),) if loads is None else loads
    return pc.Scene((pc.BeamPart("tee", _tee_section(), "L9", COARSE, "B2"),), (zone,), supports, loads)


def test_zone_reaching_into_the_void_is_refused():
    """The box x in [-5, 15] beside a web x in [-5, 5]: half of it is void; PD particles there
    would be material that does not exist (the baseline filled and solved it).
    """
    zone = pc.PDPart("void_pd", (-5.0, 40.0, -10.0), (15.0, 60.0, 0.0), dx=2.5, E=E, m=2.0, layout="node")
    with pytest.raises(InputError, match="reaches beyond the section's material"):
        pc.build(_tee(zone))


def test_zone_in_the_web_is_accepted():
    """The same zone within the web: both interfaces carry the axial force P (equilibrium)."""
    zone = pc.PDPart("web_pd", (-5.0, 40.0, -10.0), (5.0, 60.0, 0.0), dx=2.5, E=E, m=2.0, layout="node")
    model = pc.build(_tee(zone))
    sol = model.solve("kkt")
    fy = sorted(sol.hybrid.interface_force(t)[1] for t in range(len(model.ties)))
    assert model.pd_dofs > 0
    assert sum(fy) == pytest.approx(0.0, abs=1e-8 * P)
    assert sol.hybrid.info.residual_equilibrium < 1e-10


# ---------------------------------------------------------------------------- supports and symmetry through zones
@pytest.mark.parametrize("support, match", [
    (pc.Symmetry("x", 0.0), "Symmetry\\(plane='x', value=0.*PD zone 'z'"),
    (pc.Symmetry("z", 0.0), "Symmetry\\(plane='z', value=0.*PD zone 'z'"),
    (pc.Symmetry("y", 50.0), "Symmetry\\(plane='y', value=50.*PD zone 'z'"),
    (pc.Symmetry("z", 2.0), "Symmetry\\(plane='z', value=2.*PD zone 'z'"),
    (pc.Symmetry("x", -6.0), "Symmetry\\(plane='x', value=-6.*PD zone 'z'"),
    (pc.Clamp(50.0), "Clamp\\(y=50.*PD zone 'z'"),
    (pc.FixDofs(50.0, components=(0,)), "FixDofs\\(y=50.*PD zone 'z'"),
])
def test_support_through_a_pd_zone_is_refused(support, match):
    with pytest.raises(InputError, match=match):
        pc.build(_bar(supports=(pc.Clamp(0.0), support)))


def test_support_through_a_holed_zone_is_refused():
    zone = pc.PDPart("web_pd", (-5.0, 40.0, -10.0), (5.0, 60.0, 0.0), dx=2.5, E=E, m=2.0, layout="node")
    with pytest.raises(InputError, match="Clamp\\(y=50.*PD zone 'web_pd'"):
        pc.build(_tee(zone, supports=(pc.Clamp(0.0), pc.Clamp(50.0))))


@cache
def _half_full(layout: str, interface: str = "layer"):
    """The S1 bar with its PD zone (dx = 2.5, m = 2), whole and as the half x >= 0 with Symmetry("x", 0)."""
    kw = dict(dx=2.5, E=E, m=2.0, layout=layout, interface=interface)
    full_sec = pc.CrossSection.rectangle(10.0, 10.0, MAT, element="L9", n=(2, 1),
                                         footprints={"z": pc.Rect(-5, 5, -5, 5)})
    half_sec = pc.CrossSection.from_shapes({"bar": pc.Rect(0, 5, -5, 5)}, {"bar": MAT}, element="L9",
                                           footprints={"z": pc.Rect(0, 5, -5, 5)})
    full = pc.Scene((pc.BeamPart("bar", full_sec, "L9", COARSE, "B2"),),
                    (pc.PDPart("z", (-5, 40, -5), (5, 60, 5), **kw),), (pc.Clamp(0.0),),
                    (pc.SurfaceTraction(100.0, None, total_force=(0.0, P, 0.0)),))
    half = pc.Scene((pc.BeamPart("bar", half_sec, "L9", COARSE, "B2"),),
                    (pc.PDPart("z", (0, 40, -5), (5, 60, 5), **kw),), (pc.Clamp(0.0), pc.Symmetry("x", 0.0)),
                    (pc.SurfaceTraction(100.0, None, total_force=(0.0, P / 2, 0.0)),))
    return pc.build(full), pc.build(half)


@pytest.mark.parametrize("layout, interface, route", [("node", "layer", "kkt"), ("node", "layer", "condensed"),
                                                      ("node", "layer", "condensed-gmg"), ("cell", "layer", "kkt"),
                                                      ("node", "face", "kkt")])
def test_symmetry_through_a_pd_zone_half_equals_full(layout, interface, route):
    """Symmetry plane x = 0 on the half zone's face (mirrored-ghost PD, normal component fixed on
    the plane): the half model under P/2 gives the whole model's beam and particle displacements
    to 1e-9 of the largest (the baseline applied the symmetry to the beam only).
    """
    full, half = _half_full(layout, interface)
    sf, sh = full.solve(route), half.solve(route)
    pts = [[2.5, 100.0, 0.0], [5.0, 100.0, 5.0], [2.5, 20.0, -2.5], [0.0, 70.0, 0.0]]
    uf, uh = sf.fe.displacement(pts), sh.fe.displacement(pts)
    np.testing.assert_allclose(uh, uf, rtol=0, atol=1e-9 * np.abs(uf).max())
    xf, xh = full.blocks[0].x, half.blocks[0].x
    key = lambda x: np.round(x / 1.25).astype(int).tolist()  # noqa: E731
    idx = {tuple(k): i for i, k in enumerate(key(xf))}
    sel = [idx[tuple(k)] for k in key(xh)]
    pf, ph = sf.pd_displacement(0)[sel], sh.pd_displacement(0)
    np.testing.assert_allclose(ph, pf, rtol=0, atol=1e-9 * np.abs(pf).max())
    # the normal component on the plane: fixed (free particles) or the beam's, zero but for round-off (tied ones)
    assert np.abs(ph[np.abs(xh[:, 0]) < 1e-9, 0]).max(initial=0.0) <= 1e-14 * np.abs(ph).max()


def test_two_symmetry_planes_on_one_zone_are_refused():
    full, half = _half_full("node")
    scene = replace(half.scene, supports=(*half.scene.supports, pc.Symmetry("z", -5.0)))
    with pytest.raises(InputError, match="lies on 2 symmetry planes"):
        pc.build(scene)


def test_symmetry_without_pd_half_equals_full():
    """Pure FE: the half bar (x >= 0, Symmetry x = 0) under half the load moves as the full bar (1e-6)."""
    half_sec = pc.CrossSection.from_shapes({"bar": pc.Rect(0, 5, -5, 5)}, {"bar": MAT}, element="L9")
    full_sec = pc.CrossSection.rectangle(10.0, 10.0, MAT, element="L9", n=(2, 1))  # the half's mesh, mirrored
    full = pc.Scene((pc.BeamPart("bar", full_sec, "L9", COARSE, "B2"),), (), (pc.Clamp(0.0),),
                    (pc.SurfaceTraction(100.0, None, total_force=(0.0, P, 0.0)),))
    half = pc.Scene((pc.BeamPart("bar", half_sec, "L9", COARSE, "B2"),), (), (pc.Clamp(0.0), pc.Symmetry("x")),
                    (pc.SurfaceTraction(100.0, None, total_force=(0.0, P / 2, 0.0)),))
    uf = pc.build(full).solve().fe.displacement([[2.5, 100.0, 0.0]])[0]
    uh = pc.build(half).solve().fe.displacement([[2.5, 100.0, 0.0]])[0]
    np.testing.assert_allclose(uh, uf, rtol=0, atol=1e-6 * np.abs(uf).max())


def test_support_beside_a_zone_is_accepted():
    """A clamp at the free end y = 100 (away from the zone): a statically indeterminate bar
    clamped at both ends under no load stays at rest (tip 0) and solves.
    """
    sol = pc.build(_bar(supports=(pc.Clamp(0.0), pc.Clamp(100.0)), loads=())).solve("kkt")
    assert np.abs(sol.hybrid.U).max() == 0.0


# ---------------------------------------------------------------------------- loads on zones
def test_point_force_inside_the_core_is_refused():
    with pytest.raises(InputError, match="PointForce at .* lies in PD zone 'z'"):
        pc.build(_bar(loads=(pc.PointForce((0.0, 50.0, 0.0), (0.0, P, 0.0)),)))


def test_surface_traction_inside_the_core_is_refused():
    with pytest.raises(InputError, match="SurfaceTraction at y = 50 .* PD zone 'z'"):
        pc.build(_bar(loads=(pc.SurfaceTraction(50.0, None, total_force=(0.0, P, 0.0)),)))


@pytest.mark.parametrize("layout", ["node", "cell"])
def test_body_force_reaches_the_pd_zone(layout):
    """Axial body force b over the whole bar, PD zone included: the clamp reaction balances
    b times the bar's volume 10 x 10 x 100 (equilibrium, 1e-9 relative); the baseline left the
    PD zone unloaded (reaction 80 % of it).
    """
    b = 0.01
    zone = _zone(layout=layout)
    sol = pc.build(_bar(zones=(zone,), loads=(pc.BodyForce((0.0, b, 0.0)),))).solve("kkt")
    R = sol.fe.reaction(0.0)
    assert R[1] == pytest.approx(-b * 10 * 10 * 100, rel=1e-9)


def _lateral(y0: float, y1: float) -> pc.LateralTraction:
    """Axial traction 0.01 on the top face z = 5 of the bar (width 10) over y0 <= y <= y1."""
    return pc.LateralTraction((-5.0, 5.0), (5.0, 5.0), y0, y1, (0.0, 0.01, 0.0))


@pytest.mark.parametrize("y0, y1", [(30.0, 70.0), (40.0, 60.0), (45.0, 50.0)])
def test_lateral_traction_over_a_zone_is_refused(y0, y1):
    """The baseline lost the zone's share silently (30 - 70: reaction 2 N of 4 N) or blamed the beam."""
    with pytest.raises(InputError, match="LateralTraction .* meets PD zone 'z'"):
        pc.build(_bar(loads=(_lateral(y0, y1),)))


def test_lateral_traction_beside_a_zone_is_right():
    """Over 70 - 90 (beam only): the clamp takes the whole 0.01 x 10 x 20 = 2 N (equilibrium, 1e-9)."""
    R = pc.build(_bar(loads=(_lateral(70.0, 90.0),))).solve("kkt").fe.reaction(0.0)
    assert R[1] == pytest.approx(-2.0, rel=1e-9)


def test_body_force_on_a_named_beam_with_a_zone_is_refused():
    with pytest.raises(InputError, match="BodyForce with beam='bar'.*PD zone 'z'"):
        pc.build(_bar(loads=(pc.BodyForce((0.0, 0.01, 0.0), beam="bar"),)))


# ---------------------------------------------------------------------------- solve routes, zone lookup
def test_route_on_a_pure_fe_scene_warns():
    scene = _bar(zones=())
    model = pc.build(scene)
    with pytest.warns(UserWarning, match="route='kkt' is ignored: scene .* has no PD zone"):
        u = model.solve(route="kkt").fe.displacement(TIP)[0, 1]
    assert u == pytest.approx(model.solve().fe.displacement(TIP)[0, 1], rel=1e-14)


def test_refine_on_a_pure_fe_scene_warns():
    model = pc.build(_bar(zones=()))
    with pytest.warns(UserWarning, match="refine=True is ignored: scene .* has no PD zone"):
        u = model.solve(refine=True).fe.displacement(TIP)[0, 1]
    assert u == pytest.approx(model.solve().fe.displacement(TIP)[0, 1], rel=1e-14)


def test_unknown_route_on_a_pure_fe_scene_is_refused():
    with pytest.raises(InputError, match="route='nonsense'.*expected 'auto' or one of"):
        pc.build(_bar(zones=())).solve(route="nonsense")


def test_unknown_route_on_a_coupled_scene_is_refused():
    with pytest.raises(InputError, match="nonsense"):
        pc.build(_bar()).solve(route="nonsense")


@pytest.mark.parametrize("zone", [1, -1, 5, 1.5, True])
def test_pd_displacement_zone_out_of_range(zone):
    sol = _bar_solution()
    with pytest.raises(InputError, match="PD zone .* the scene has 1"):
        sol.pd_displacement(zone)


@cache
def _bar_solution():
    return pc.build(_bar()).solve("kkt")


def test_pd_displacement_by_name_and_index_agree():
    sol = _bar_solution()
    np.testing.assert_array_equal(sol.pd_displacement("z"), sol.pd_displacement(0))
    with pytest.raises(InputError, match="no PD zone 'w'"):
        sol.pd_displacement("w")


def test_pd_displacement_of_a_pure_fe_scene():
    with pytest.raises(InputError, match="this scene has no PD zone"):
        pc.build(_bar(zones=())).solve().pd_displacement(0)


# ---------------------------------------------------------------------------- stiff and mismatched zones
#: S1 with dx = 2: tip u_y with the default ends (0, 40, 60, 100), with the tied layers' ends
#: (34, 66) and with 2 mm elements (the converged reference), measured (both routes alike; B2
#: with its default shear tying):
#:
#: ======  ==========  ===========  ==========
#: ratio   default     tie ends     2 mm
#: ======  ==========  ===========  ==========
#: 1       0.00933622  0.00944037   0.00964115
#: 10      0.00686635  0.00735163   0.00772375
#: 100     0.00354497  0.00667905   0.00729617
#: 1e3     0.00067809  0.00631604   0.00716639
#: 1e8     8.91e-09    0.00605417   0.00714447
#: ======  ==========  ===========  ==========
FINE = tuple(np.concatenate([np.linspace(0, 40, 21), np.linspace(60, 100, 21)]))
TIP_FINE = {10.0: 0.00772375, 100.0: 0.00729617, 1e8: 0.00714447}


@pytest.mark.parametrize("ratio, rel", [(10.0, 0.05), (100.0, 0.09), (1e8, 0.16)])
def test_stiff_zone_default_adds_tie_element_ends(ratio, rel):
    """A PD zone stiffer than the beam gets the tied layers' element ends by default
    (tie_element_ends=None: on from a modulus ratio of 2), and the coarse beam warns: the tip is
    within ``rel`` of the 2 mm reference (the baseline was 11 %, 51 % and 1 - 1e-6 off).
    """
    scene = _bar(zones=(_zone(E=ratio * E),))
    with pytest.warns(UserWarning, match="PD zone 'z' is .* stiffer than beam 'bar'"):
        model = pc.build(scene)
    assert [b.axial.ends for b in model.beams] == [(0.0, 34.0, 40.0), (60.0, 66.0, 100.0)]
    u = model.solve("kkt").fe.displacement(TIP)[0, 1]
    assert u == pytest.approx(TIP_FINE[ratio], rel=rel)


def test_stiff_zone_fine_beam_is_right_and_silent():
    """With 2 mm elements through the tied layers no warning, and the tip is the reference."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        u = _tip(_bar(zones=(_zone(E=100 * E),), ends=FINE), route="condensed")
    assert u == pytest.approx(TIP_FINE[100.0], rel=1e-6)


def test_equal_moduli_keep_the_given_ends():
    """Modulus ratio 1 (S1): the default adds no ends (the existing results stay): tip 0.00933622."""
    model = pc.build(_bar())
    assert [b.axial.ends for b in model.beams] == [(0.0, 40.0), (60.0, 100.0)]
    assert model.solve("kkt").fe.displacement(TIP)[0, 1] == pytest.approx(0.00933622, rel=1e-6)


def test_explicit_false_keeps_coarse_ends_and_warns():
    scene = _bar(zones=(_zone(E=100 * E),), tie_element_ends=False)
    with pytest.warns(UserWarning, match="tie_element_ends"):
        model = pc.build(scene)
    assert [b.axial.ends for b in model.beams] == [(0.0, 40.0), (60.0, 100.0)]


def test_poisson_mismatch_is_refused():
    """Bond-based PD has nu = 1/4; a beam of nu = 0.3 around it is a different material: the build
    refuses it and names both cures (tests/test_scene_materials.py: the cures).
    """
    with pytest.raises(InputError, match=r"Poisson ratio 0.25, the material of beam 'bar' it replaces nu = 0.3"
                       r".*material='lps'.*poisson_mismatch='allow'"):
        pc.build(_bar(nu=0.3))


# ---------------------------------------------------------------------------- built-in scenes
@pytest.mark.parametrize("factory, kw, match", [
    (bar_scene, dict(n_elements=0), "n_elements=0 must be an integer >= 1"),
    (bar_scene, dict(interface="lateral"), "interface='lateral'"),
    (bar_scene, dict(dx=3.0), "not whole multiples of dx=3"),
    (bar_scene, dict(m=0.5), "Use m >= 1"),
    (bar_scene, dict(kinematics="XX3"), "kinematics 'XX3'"),
    (ibeam_scene, dict(n_elements=7), "n_elements=7 must put element ends"),
    (ibeam_scene, dict(load="side"), "load='side'"),
    (panel_scene, dict(n_elements=5), "n_elements=5 must put element ends"),
])
def test_builtin_scene_bad_arguments(factory, kw, match):
    with pytest.raises(InputError, match=match):
        factory(**kw)


def test_builtin_bar_scene_pure_fe_and_coupled_routes_agree():
    """S1 at dx = 2 (ratio 1): KKT and condensed give the same tip (1e-10)."""
    scene = replace(bar_scene("L9", dx=2.0).scene)
    model = pc.build(scene)
    uk = model.solve("kkt").fe.displacement(TIP)[0, 1]
    uc = model.solve("condensed").fe.displacement(TIP)[0, 1]
    assert uc == pytest.approx(uk, rel=1e-10)
