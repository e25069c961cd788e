"""PD zones take their material from the beam they sit in, and refuse a Poisson ratio they cannot model.

Sources: the rule of :func:`dolfinx_pdcuf.scene.builder.resolve_zone_materials` (a zone's E and
nu are those of the section material it replaces; bond-based PD has nu = 1/4, Silling & Askari
2005, so in a beam of another nu it is refused unless ``poisson_mismatch="allow"``, which is
recorded in the results); the same model with explicit parameters (inheritance changes nothing
else: equal to 1e-12); and, for the particle output, the closed forms of the linearised
state-based (LPS) model under a uniform strain (Silling et al., J. Elasticity 88 (2007)
151-184, eq. 4.5 and 4.9): the dilatation ``theta = 3 s`` and the energy density
``W = k theta^2 / 2 = 9 K s^2 / 2`` for the isotropic expansion ``u = s x`` (no deviatoric
extension), at every particle, surface ones included (the weighted volume m_i is that
particle's own); ``theta = s`` for the uniaxial strain eps_yy = s at the particles whose family
is complete (cubic symmetry of the lattice).
"""

from __future__ import annotations

import json
from functools import cache

import h5py
import numpy as np
import pytest

import dolfinx_pdcuf as pc
from dolfinx_pdcuf.errors import InputError
from dolfinx_pdcuf.io import xdmf
from dolfinx_pdcuf.peridynamics import Box, PDBlock, PDZone
from dolfinx_pdcuf.peridynamics.fields import pd_particle_fields
from dolfinx_pdcuf.scene.builtin import E_PAPER, bar_scene, ibeam_scene, panel_scene, solid_section
from dolfinx_pdcuf.studies.rows import run_row
from dolfinx_pdcuf.studies.sweep import sweep

E = 2.0e4
TIP = [[0.0, 100.0, 0.0]]
ENDS = (0.0, 40.0, 60.0, 100.0)


@cache
def _section(nu: float = 0.25, E_top: float | None = None) -> pc.CrossSection:
    """10 x 10 bar section, one L9 element per half; the top half of modulus ``E_top`` if given."""
    top = pc.IsotropicMaterial(E if E_top is None else E_top, nu)
    return pc.CrossSection.from_shapes({"bottom": pc.Rect(-5, 5, -5, 0), "top": pc.Rect(-5, 5, 0, 5)},
                                       {"bottom": pc.IsotropicMaterial(E, nu), "top": top}, element="L9",
                                       mesh_size=10.0, footprints={"z": pc.Rect(-5, 5, -5, 5)})


def _bar(nu: float = 0.25, E_top: float | None = None, **zone_kw) -> pc.Scene:
    """S1-type bar (TE1 beams, one B2 per piece) with a PD zone over 40 <= y <= 60 (dx = 2, m = 3)."""
    zone = pc.PDPart("z", (-5, 40, -5), (5, 60, 5), **{"dx": 2.0, "m": 3.0, **zone_kw})
    return pc.Scene((pc.BeamPart("bar", _section(nu, E_top), "TE1", ENDS, "B2"),), (zone,), (pc.Clamp(0.0),),
                    (pc.SurfaceTraction(100.0, None, total_force=(0.0, 100.0, 0.0)),))


def _tip(scene: pc.Scene) -> float:
    return float(pc.build(scene).solve("kkt").fe.displacement(TIP)[0, 1])


# ---------------------------------------------------------------------------- E and nu from the beam
def test_zone_takes_the_beams_E():
    """PDPart(E=None) builds the zone with the beam's E: the tip equals the explicit E's to 1e-12."""
    part = _bar().zones[0]
    assert part.E is None and part.from_beam == ("E",)
    model = pc.build(_bar())
    assert model.scene.zones[0].E == E and model.scene.zones[0].from_beam == ()
    assert model.blocks[0].zone.E == E
    assert _tip(_bar()) == pytest.approx(_tip(_bar(E=E)), rel=1e-12)


def test_zone_over_materials_of_different_E_must_name_E():
    """A zone over two materials (E = 2e4 and 3e4) cannot take one E: the build names both and the fix."""
    with pytest.raises(InputError, match=r"PD zone 'z': it takes its Young's modulus E .* covers materials of "
                                         r"2 different values 20000, 30000; give it explicitly, "
                                         r"PDPart\(\.\.\., E=\.\.\.\)"):
        pc.build(_bar(E_top=3e4))
    model = pc.build(_bar(E_top=3e4, E=2.5e4))  # named: builds (the stiffness rule only warns on ratio >= 2)
    assert model.blocks[0].zone.E == 2.5e4


# ---------------------------------------------------------------------------- the Poisson ratio
def test_bond_based_zone_in_a_beam_of_other_nu_is_refused():
    """Bond-based PD (nu = 1/4) in a beam of nu = 0.33: InputError naming both values and both cures."""
    with pytest.raises(InputError) as exc:
        pc.build(_bar(nu=0.33))
    msg = str(exc.value)
    for key in ("PD zone 'z'", "'bond-based' has Poisson ratio 0.25", "beam 'bar' it replaces nu = 0.33",
                "material='lps'", "poisson_mismatch='allow'"):
        assert key in msg
    with pytest.raises(InputError, match="poisson_mismatch='maybe'; expected 'error'"):
        pc.PDPart("z", (-5, 40, -5), (5, 60, 5), 2.0, poisson_mismatch="maybe")


def test_allowed_mismatch_is_recorded(tmp_path):
    """poisson_mismatch="allow" builds and records the mismatch: the model, the solution's summary, a
    study row, the sweep's table and its JSON. The tip is not the nu = 1/4 one: the beam is softer
    laterally (measured -2.3 %; a bar's axial stiffness barely depends on nu, the zone's lateral
    strain mismatch does: at least 0.5 % off).
    """
    model = pc.build(_bar(nu=0.33, poisson_mismatch="allow"))
    assert model.poisson_mismatches == [{"zone": "z", "beam": "bar", "nu_pd": 0.25, "nu_beam": [0.33]}]
    sol = model.solve("kkt")
    text = "z: PD nu 0.25, beam 'bar' nu 0.33"
    assert sol.summary()["poisson_mismatch"] == text
    assert "poisson_mismatch" not in pc.build(_bar()).solve("kkt").summary()
    row = run_row(lambda: bar_scene("TE1", dx=2.0, nu=0.33, poisson_mismatch="allow"), label="bb")
    assert row["poisson_mismatch"] == "bar_pd: PD nu 0.25, beam 'bar' nu 0.33"
    res = sweep(bar_scene, {"kinematics": ["TE1"], "dx": [2.0], "nu": [0.33], "poisson_mismatch": ["allow"]})
    assert "Poisson mismatch" in res.table() and "bar_pd: PD nu 0.25" in res.table()
    doc = json.loads(res.to_json(tmp_path / "r.json").read_text())
    assert doc["records"][0]["poisson_mismatch"] == "bar_pd: PD nu 0.25, beam 'bar' nu 0.33"


def test_lps_zone_takes_the_beams_nu():
    """material="lps" without nu takes the beam's (0.33): no mismatch; an LPS of another nu is refused."""
    part = _bar(nu=0.33, material="lps").zones[0]
    assert part.from_beam == ("E", "nu")
    model = pc.build(_bar(nu=0.33, material="lps"))
    assert model.blocks[0].zone.material.poisson_ratio == 0.33 and model.poisson_mismatches == []
    assert model.blocks[0].zone.E == E
    with pytest.raises(InputError, match="'lps' has Poisson ratio 0.3, the material of beam 'bar' it replaces "
                                         "nu = 0.33"):
        pc.build(_bar(nu=0.33, material={"model": "lps", "nu": 0.3}))
    model = pc.build(bar_scene("TE1", dx=2.0, nu=0.33, pd_material="lps").scene)
    assert model.blocks[0].zone.material.poisson_ratio == 0.33


# ---------------------------------------------------------------------------- the built-in scenes' knobs
def test_builtin_scene_material_knobs():
    """nu, pd_material and poisson_mismatch reach the beams, the zones and the solid's section;
    the defaults are those of the paper (E = 1e4, nu = 1/4, bond-based).
    """
    for factory in (bar_scene, ibeam_scene, panel_scene):
        sc = factory("TE1", with_pd=False, nu=0.33).scene
        assert {m.nu for m in sc.beams[0].section.materials.values()} == {0.33}
        zones = factory("TE1").scene.zones
        assert all(z.E is None and z.material.name == "bond-based" and z.poisson_mismatch == "error" for z in zones)
    for name in ("ibeam", "panel"):
        assert {m.nu for m in solid_section(name, 20.0, nu=0.33).materials.values()} == {0.33}
    with pytest.raises(InputError, match="Poisson ratio 0.25, the material of beam 'ibeam' it replaces nu = 0.33"):
        pc.build(ibeam_scene("TE1", dx=2.0, nu=0.33).scene)
    model = pc.build(bar_scene("TE1", dx=2.0).scene)
    assert model.blocks[0].zone.E == E_PAPER and model.poisson_mismatches == []


# ---------------------------------------------------------------------------- particle output
@pytest.mark.parametrize("nu", [0.25, 0.33])
def test_particle_fields_of_lps_zone_uniform_strain(nu, tmp_path):
    """LPS block 6 x 6 x 6 (dx = 1, m = 3) under the isotropic expansion u = s x: dilatation 3 s and
    energy density 9 K s^2 / 2 at every particle (1e-12; module docstring); under eps_yy = s the
    dilatation is s at the particles whose family is complete (1e-12). The particle XDMF carries
    both fields; a bond-based block has no dilatation.
    """
    s = 1e-3
    block = PDBlock(PDZone(Box((0, 0, 0), (12, 12, 12)), dx=1.0, E=E, m=3.0, material={"model": "lps", "nu": nu}))
    x = block.x
    f = pd_particle_fields(block, (s * x).ravel())
    K = E / (3.0 * (1.0 - 2.0 * nu))
    np.testing.assert_allclose(f["dilatation"], 3.0 * s, rtol=1e-12)
    np.testing.assert_allclose(f["energy_density"], 4.5 * K * s * s, rtol=1e-12)
    uy = np.zeros_like(x)
    uy[:, 1] = s * x[:, 1]
    bulk = np.all((x > 3.0) & (x < 9.0), axis=1)  # a horizon from every face
    assert bulk.sum() == 216
    np.testing.assert_allclose(pd_particle_fields(block, uy.ravel())["dilatation"][bulk], s, rtol=1e-12)
    path = xdmf.write_particles_xdmf(tmp_path / "pd.xdmf", x, f, name="pd")
    with h5py.File(path.with_suffix(".h5"), "r") as h5:
        names = set()
        h5.visit(names.add)
        key = next(n for n in names if n.endswith("dilatation"))
        np.testing.assert_allclose(np.asarray(h5[key]).reshape(-1), f["dilatation"], rtol=1e-15)
        assert any(n.endswith("energy_density") for n in names)
    bb = PDBlock(PDZone(Box((0, 0, 0), (6, 6, 6)), dx=1.0, E=E, m=3.0))
    assert "dilatation" not in pd_particle_fields(bb, (s * bb.x).ravel())


def test_cli_material_options(capsys):
    """The command line takes --nu, --pd-material and --allow-poisson-mismatch: a bond-based zone at
    nu = 0.33 is refused (exit 2, the cures named), allowed (exit 0, the mismatch in the summary), and
    an LPS zone takes nu = 0.33.
    """
    from dolfinx_pdcuf.cli import main

    base = ["bar", "--kinematics", "TE1", "--dx", "2", "--nu", "0.33"]
    with pytest.raises(SystemExit) as exc:
        main(base)
    assert exc.value.code == 2 and "poisson_mismatch='allow'" in capsys.readouterr().err
    assert main([*base, "--allow-poisson-mismatch"]) == 0
    assert "bar_pd: PD nu 0.25, beam 'bar' nu 0.33" in capsys.readouterr().out
    assert main([*base, "--pd-material", "lps"]) == 0
    assert "poisson_mismatch" not in capsys.readouterr().out
    assert main([*base, "--pd-surface", "ghost"]) == 0  # --pd-surface implies the LPS material
    assert "poisson_mismatch" not in capsys.readouterr().out
    with pytest.raises(SystemExit) as exc:
        main([*base, "--pd-material", "bond-based", "--pd-surface", "ghost"])
    assert exc.value.code == 2 and "surface treatment of the LPS" in capsys.readouterr().err
    from dolfinx_pdcuf.cli import _LPS_SURFACES
    from dolfinx_pdcuf.peridynamics import LPS_SURFACES

    assert sorted(_LPS_SURFACES) == sorted(LPS_SURFACES)


@pytest.mark.parametrize("nu,tip", [(0.33, -5.32), (0.45, -4.84)])
def test_lps_zone_drops_the_tied_layer(nu: float, tip: float):
    """The layer tie drops the tied layer's PD energy from an LPS zone with the material's own rule
    (LPSAssembly.stiffness_without: the tied-tied pair rows and the tied dilatations), not by taking
    pair blocks out of the assembled K, which made the coupled matrix indefinite for nu > 1/4 (S1 at
    nu = 0.45: CG + GMG stopped with an indefinite preconditioner; docs/results.md). CG + GMG
    converges and equals KKT + MUMPS (1e-9); the tip against pure L9 (the same bar without the zone),
    S1 with L9, cell layout, dx = 2: pinned to 0.3 % (measured -5.32 / -4.84 %; keeping the tied
    bonds, the double counting, gave -11.8 / -11.3 %; the zone alone is stiff at five particles
    across, docs/results.md "PD zones for any Poisson ratio").
    """
    model = pc.build(bar_scene("L9", dx=2.0, nu=nu, layout="cell", pd_material="lps").scene)
    hm = model.hybrid
    assert all(r.tie.drops_tied_bonds(r.interface) for r in hm.ties) and len(hm.ties) == 2
    uk = model.solve("kkt").fe.displacement(TIP)[0, 1]
    ug = model.solve("condensed-gmg").fe.displacement(TIP)[0, 1]
    assert uk > 0 and ug == pytest.approx(uk, rel=1e-9)
    ref = pc.build(bar_scene("L9", nu=nu, with_pd=False).scene).solve().fe.displacement(TIP)[0, 1]
    assert 100.0 * (uk / ref - 1.0) == pytest.approx(tip, abs=0.3)


@pytest.mark.parametrize("nu", [0.3, 0.33])
def test_s1_poisson_ratio_of_a_ghost_completed_lps_zone(nu: float):
    """S1 (L9, dx = 1, delta = 3 dx, cell layout) with beam and LPS zone of nu, the ghost surface: the
    Poisson ratio measured in the zone's interior (a horizon from the lateral faces, 48 <= y <= 52,
    -eps_xx / eps_yy of the particles' nonlocal strains) within 0.01 of nu, and over the whole section
    within 0.005 (measured 0.3068 / 0.3037 at 0.3 and 0.3363 / 0.3335 at 0.33; the position-aware
    default reads 0.2843 / 0.3156 in the interior, docs/results.md). The remainder is the ties' near
    field: the zone is 20 mm long, its middle two horizons from each tied layer.
    """
    from dolfinx_pdcuf.peridynamics.fields import pd_strain

    model = pc.build(bar_scene("L9", dx=1.0, m=3.0, layout="cell", nu=nu,
                               pd_material={"model": "lps", "surface": "ghost"}).scene)
    sol = model.solve()
    block = model.blocks[0]
    assert block.assembly.ghost_completed.any() and block.material.surface == "ghost"
    x = block.x
    eps = pd_strain(block, sol.pd_displacement(0))
    mid = np.abs(x[:, 1] - 50.0) <= 2.0 + 1e-9
    interior = mid & (np.max(np.abs(x[:, [0, 2]]), axis=1) <= 5.0 - 3.0 + 1e-9)

    def ratio(sel):
        e = eps[sel]
        return -0.5 * (e[:, 0].mean() + e[:, 2].mean()) / e[:, 1].mean()

    assert ratio(interior) == pytest.approx(nu, abs=0.01)
    assert ratio(mid) == pytest.approx(nu, abs=0.005)


def test_ghost_surface_on_every_route_and_in_a_sweep(tmp_path):
    """A ghost-completed LPS zone (S1, L9, cell layout, dx = 2, nu = 0.33) goes through every route:
    KKT + MUMPS, condensed direct, CG + GAMG and CG + geometric multigrid agree to 1e-9 (the
    multigrid's coarse PD level included); the trade-off sweep takes the material as a
    description and gives the same tip; the particle fields carry the zone's dilatation, which
    is the ghost block's own.
    """
    mat = {"model": "lps", "surface": "ghost"}
    model = pc.build(bar_scene("L9", dx=2.0, nu=0.33, layout="cell", pd_material=mat).scene)
    block = model.blocks[0]
    assert block.material.surface == "ghost" and block.assembly.ghost_completed.any()
    tips = {r: model.solve(r).fe.displacement(TIP)[0, 1] for r in ("kkt", "condensed", "condensed-gamg",
                                                                    "condensed-gmg")}
    assert tips["kkt"] > 0
    for r, v in tips.items():
        assert v == pytest.approx(tips["kkt"], rel=1e-9), r
    res = sweep(bar_scene, {"kinematics": ["L9"], "dx": [2.0], "nu": [0.33], "layout": ["cell"], "pd_material": [mat]})
    doc = json.loads(res.to_json(tmp_path / "r.json").read_text())
    q = doc["records"][0]["quantities"]
    tip_q = [v for k, v in q.items() if "tip" in k]
    assert tip_q and tip_q[0] == pytest.approx(abs(tips["kkt"]), rel=1e-8)
    u = model.solve("kkt").pd_displacement(0)
    f = pd_particle_fields(block, u)
    np.testing.assert_allclose(f["dilatation"], block.assembly.dilatation(u), rtol=1e-14)
