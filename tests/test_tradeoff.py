"""Trade-off sweeps (dolfinx_pdcuf.studies.sweep): rows, errors against the reference, Pareto front, failures, I/O.

Scenes of docs/scenes.md: S1 (bar in tension, coupled, ``bar_scene``) and S2 (I-beam,
pure FE, ``ibeam_scene(with_pd=False)``). About 30 s in all.
"""

from __future__ import annotations

import json

import pytest
from mpi4py import MPI

import dolfinx_pdcuf as pc
from dolfinx_pdcuf.scene.builtin import E_PAPER, bar_scene, ibeam_scene
from dolfinx_pdcuf.studies.sweep import (
    TradeoffResult,
    default_quantities,
    solid_reference,
    sweep,
)

pytestmark = pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="sweeps build serial models")

S2_KIN = ["TE1", "TE4", "TE8", "L9"]


def _dominates(a: dict, b: dict, rtol: float = 1e-9) -> bool:
    """Whether a is at least as fast and as accurate as b, and strictly better in one (Pareto dominance).

    Errors within ``rtol`` of each other count as equal (TradeoffResult.pareto's default).
    """
    ta, ea, tb, eb = a["time_total"], a["error"], b["time_total"], b["error"]
    tol = rtol * max(ea, eb)
    return ta <= tb and ea <= eb + tol and (ta < tb or ea < eb - tol)


def _check_pareto(res: TradeoffResult) -> None:
    front = res.pareto()
    ok = res.ok()
    assert front and set(front) <= set(ok)
    R = res.records
    for i in front:  # non-dominated
        assert not any(_dominates(R[j], R[i]) for j in ok if j != i), (i, res.table())
    for i in set(ok) - set(front):  # and every other row is dominated
        assert any(_dominates(R[j], R[i]) for j in ok if j != i), (i, res.table())
    assert [R[i]["time_total"] for i in front] == sorted(R[i]["time_total"] for i in front)
    # the most accurate row (the reference, error 0) is always on the front
    assert min(ok, key=lambda i: (R[i]["error"], R[i]["time_total"])) in front


@pytest.fixture(scope="module")
def s2() -> TradeoffResult:
    # "XX" is an invalid kinematics: its row must record the failure, not abort the sweep
    return sweep(ibeam_scene, {"kinematics": [*S2_KIN, "XX"], "with_pd": [False]})


@pytest.fixture(scope="module")
def s1() -> TradeoffResult:
    return sweep(bar_scene, {"kinematics": ["TE1", "L4", "L9"], "m": [2, 3], "interface": ["face", "layer"],
                             "layout": ["node"]})


def test_s2_rows_and_reference(s2):
    res = s2
    print("\n" + res.table())
    assert len(res.records) == 5
    assert [r["knobs"]["kinematics"] for r in res.records] == [*S2_KIN, "XX"]
    ok = [r for r in res.records if r["status"] == "ok"]
    assert len(ok) == 4
    # the finest (most dofs) is L9; it is the reference with error exactly 0
    ref = [r for r in res.records if r.get("reference")]
    assert len(ref) == 1 and ref[0]["knobs"]["kinematics"] == "L9"
    assert ref[0]["error"] == 0.0 and ref[0]["dofs"] == max(r["dofs"] for r in ok)
    assert res.reference == ref[0]["quantities"]
    assert set(res.reference) == {"-u_z(A)", "-u_z(B)"}
    for r in ok:
        assert r["pd_dofs"] == 0 and r["route"] == "fe"
        assert r["time_total"] == pytest.approx(r["time_scene"] + r["time_build"] + r["time_solve"])
        assert r["peak_rss_mb"] > 0
        for k, v in r["quantities"].items():
            assert r["errors"][k] == pytest.approx((v - res.reference[k]) / abs(res.reference[k]), rel=1e-12)
        assert r["error"] == max(abs(e) for e in r["errors"].values())
    # hierarchical Taylor expansions: the error at B (torsion) falls with the order
    errs = [r["error"] for r in ok]
    assert errs[0] > errs[1] > errs[2] > errs[3] == 0.0
    # TE1 at B against L9: README table (0.7738 vs 1.3466 against the solid), i.e. 42.5 % to 3 digits
    assert res.records[0]["errors"]["-u_z(B)"] == pytest.approx(0.7738 / 1.3466 - 1.0, abs=2e-3)


def test_s2_failure_recorded(s2):
    bad = s2.records[4]
    assert bad["status"] == "failed" and bad["phase"] == "factory"
    assert "XX" in bad["failure"] and "InputError" in bad["failure"]
    assert bad.get("error") is None and 4 not in s2.pareto()
    assert "failed" in s2.table() and "kinematics 'XX'" in s2.table()


def test_s2_pareto(s2):
    _check_pareto(s2)


def test_s2_json_round_trip_and_plot(s2, tmp_path):
    p = s2.to_json(tmp_path / "tradeoff.json")
    doc = json.loads(p.read_text())
    assert len(doc["records"]) == 5 and doc["pareto"] == s2.pareto()
    back = TradeoffResult.from_json(p)
    assert back.knob_names == s2.knob_names == ["kinematics", "with_pd"]
    assert back.reference == s2.reference and back.pareto() == s2.pareto()
    assert back.table() == s2.table()
    for a, b in zip(back.records, s2.records):
        assert a == {k: v for k, v in b.items() if k != "traceback"}
    png = s2.plot(tmp_path / "pareto.png")
    assert png.exists() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000


def test_s1_coupled_sweep(s1):
    res = s1
    print("\n" + res.table())
    R = res.records
    assert len(R) == 3 * 2 * 2 and all(r["status"] == "ok" for r in R)
    assert res.knob_names == ["kinematics", "m", "interface", "layout"]
    assert R[0]["label"] == "TE1, m=2, face"  # constant knobs (layout) are left out of the labels
    ref = [r for r in R if r.get("reference")]
    assert len(ref) == 1 and ref[0]["knobs"] == {"kinematics": "L9", "m": 3, "interface": "layer", "layout": "node"}
    assert ref[0]["error"] == 0.0 and set(res.reference) == {"u_y(tip)"}
    for r in R:
        assert r["pd_dofs"] > 0 and r["route"] == "kkt" and r["multipliers"] > 0
        assert r["dofs"] == r["fe_dofs"] + r["pd_dofs"]
        assert {"time_build_fe", "time_build_pd", "time_coupling", "time_solve"} <= set(r)
        q = r["quantities"]["u_y(tip)"]
        assert r["error"] == pytest.approx(abs(q - res.reference["u_y(tip)"]) / res.reference["u_y(tip)"], rel=1e-12)
    # README (S1): TE1 and L4 agree to round-off, the PD lattice sets the answer
    by = {(r["knobs"]["kinematics"], r["knobs"]["m"], r["knobs"]["interface"]): r for r in R}
    for m in (2, 3):
        for itf in ("face", "layer"):
            a, b = by["TE1", m, itf]["quantities"]["u_y(tip)"], by["L4", m, itf]["quantities"]["u_y(tip)"]
            assert a == pytest.approx(b, rel=1e-9)
    _check_pareto(res)
    # equal answers to round-off: of TE1 and L4 at most one (the faster) is on the front
    front = res.pareto()
    for m in (2, 3):
        for itf in ("face", "layer"):
            assert not {R.index(by["TE1", m, itf]), R.index(by["L4", m, itf])} <= set(front)


def test_route_knob_and_solve_failure():
    res = sweep(bar_scene, {"kinematics": ["TE1"], "m": [2], "route": ["kkt", "condensed", "bogus"]})
    ok, cond, bad = res.records
    assert ok["route"] == "kkt" and cond["route"] == "condensed"
    # both routes solve the same system: relative difference at round-off (direct solvers)
    assert cond["error"] < 1e-8
    assert bad["status"] == "failed" and bad["phase"] == "solve" and "bogus" in bad["failure"]
    assert "fe_dofs" in bad  # the build went through; its dofs are kept


def test_given_reference_values_and_subset():
    # 3D Q2 solid of the default demo (README), -u_z at A and B
    solid = {"-u_z(A)": 0.9318, "-u_z(B)": 1.3521}
    res = sweep(ibeam_scene, {"kinematics": ["TE1", "TE4"], "with_pd": [False]}, reference=solid)
    assert res.reference_label == "given values" and not any(r.get("reference") for r in res.records)
    for r in res.records:
        for k, v in solid.items():
            assert r["errors"][k] == pytest.approx((r["quantities"][k] - v) / v, rel=1e-12)
    assert res.records[0]["errors"]["-u_z(B)"] == pytest.approx(-0.428, abs=2e-3)  # README: TE1 -42.8 %
    sub = sweep(ibeam_scene, {"kinematics": ["TE1"], "with_pd": [False]}, reference=solid, qoi=["-u_z(A)"])
    assert set(sub.records[0]["errors"]) == {"-u_z(A)"}
    assert sub.records[0]["error"] == pytest.approx(abs(sub.records[0]["errors"]["-u_z(A)"]))


def test_solid_reference_s1():
    """Pure-FE bars against the 3D Q2 solid of the same bar (4 x 4 section cells, 2.5 mm layers)."""
    sec = pc.CrossSection.rectangle(10.0, 10.0, pc.IsotropicMaterial(E_PAPER, 0.25), element="L4", n=(4, 4))
    case = bar_scene("L9", with_pd=False)
    ref = solid_reference(case, section=sec, axial_size=2.5)
    # uniaxial tension: u_y = F L / (E A) = 0.01; the clamp's Poisson restraint stiffens by < 0.5 %
    assert default_quantities(case, ref)["u_y(tip)"] == pytest.approx(0.01, rel=5e-3)
    res = sweep(bar_scene, {"kinematics": ["TE1", "L9"], "with_pd": [False]}, reference=ref)
    assert res.reference_label.startswith("SolidSolution")
    assert res.reference["u_y(tip)"] == pytest.approx(default_quantities(case, ref)["u_y(tip)"])
    # one B2 element over 0 <= y <= 40 spreads the clamp's restraint of the lateral
    # contraction over the whole element: measured 1.85 % too stiff; bound 3 %
    for r in res.records:
        assert r["errors"]["u_y(tip)"] < 0 and r["error"] < 0.03
    # the same as a callable of the sweep's first case
    res2 = sweep(bar_scene, {"kinematics": ["TE1"], "with_pd": [False]},
                 reference=lambda c: solid_reference(c, section=sec, axial_size=2.5))
    assert res2.records[0]["error"] == pytest.approx(res.records[0]["error"], rel=1e-9)


def test_isolated_rows():
    res = sweep(ibeam_scene, {"kinematics": ["TE1", "XX"], "with_pd": [False]}, isolate=True)
    assert res.memory == "row" and "row's own process" in res.table()
    good, bad = res.records
    assert good["status"] == "ok" and good["fe_dofs"] == 279 and good["peak_rss_mb"] > 0
    assert bad["status"] == "failed" and bad["phase"] == "factory" and "XX" in bad["failure"]


@pytest.mark.parametrize("grid, reference", [({}, None), ({"kinematics": []}, None), ({"kinematics": "TE1"}, None),
                                             ({"kinematics": ["TE1"]}, "coarsest")])
def test_bad_input(grid, reference):
    with pytest.raises(pc.InputError):
        sweep(ibeam_scene, grid, reference=reference)


def test_plot_needs_a_solved_row(tmp_path):
    res = sweep(ibeam_scene, {"kinematics": ["XX"]})
    assert res.pareto() == [] and "none solved" in res.reference_label
    with pytest.raises(pc.InputError, match="nothing to plot"):
        res.plot(tmp_path / "p.png")


def test_cli_tradeoff(tmp_path, capsys):
    from dolfinx_pdcuf.cli import main

    out = tmp_path / "cli"
    rc = main(["tradeoff", "ibeam", "--grid", "kinematics=TE1,TE4,XX", "--grid", "with_pd=false",
               "--reference-value=-u_z(A)=0.9318", "--reference-value=-u_z(B)=1.3521", "--output", str(out)])
    assert rc == 0
    text = capsys.readouterr().out
    assert "given values" in text and "failed" in text and "42.8" in text  # README: TE1 -42.8 % at B
    back = TradeoffResult.from_json(out / "results.json")
    assert [r["status"] for r in back.records] == ["ok", "ok", "failed"]
    assert back.records[0]["knobs"] == {"kinematics": "TE1", "with_pd": False}
    assert (out / "pareto.png").exists()


@pytest.mark.parametrize("argv", [["tradeoff", "bar", "--grid", "foo=1"], ["tradeoff", "bar"],
                                  ["tradeoff", "bar", "--grid", "m"]])
def test_cli_tradeoff_bad_options(argv, capsys):
    from dolfinx_pdcuf.cli import main

    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2
    assert "tradeoff" in capsys.readouterr().err


def test_cli_tradeoff_nothing_solved(capsys):
    from dolfinx_pdcuf.cli import main

    assert main(["tradeoff", "ibeam", "--grid", "kinematics=XX"]) == 1


def test_reference_without_common_names_warns():
    with pytest.warns(UserWarning, match="share no quantity"):
        res = sweep(ibeam_scene, {"kinematics": ["TE1"], "with_pd": [False]}, reference={"u_y(tip)": 0.01})
    assert res.records[0]["error"] is None and res.pareto() == []


def test_custom_qoi_s1_poisson_ratio():
    """A QoI from the PD field: nu in the S1 zone (measure.measured_nu), README S1 table (TE1-PD, face tie)."""
    from dolfinx_pdcuf.studies.measures import measured_nu

    def nu(case, sol):
        return {"nu": measured_nu(sol.model.blocks[0].x, sol.pd_displacement(0))}

    res = sweep(bar_scene, {"kinematics": ["TE1"], "m": [2, 3], "interface": ["face"], "layout": ["node"]}, qoi=nu,
                reference={"nu": 0.25})  # the material's nu: what the lattice misses
    got = [r["quantities"]["nu"] for r in res.records]
    assert got == pytest.approx([0.2269, 0.2996], abs=1e-4)  # README, 4 digits
    assert [r["errors"]["nu"] for r in res.records] == pytest.approx([(g - 0.25) / 0.25 for g in got], rel=1e-12)


def test_cli_tradeoff_variable_kinematics_knob(tmp_path, capsys):
    """``--grid far_kinematics=none,TE1`` sweeps one kinematics against TE1 far from the zone
    and L9 over it (S1 with two B2 per beam piece): both rows solve, 'none' reaches the factory
    as None (one kinematics), TE1 | L9 has fewer FE dofs (144 against 162), and in tension the
    joined model gives the same tip displacement to 5e-3 (measured 2.9e-3 with the default tied
    B2, 3.8e-5 untied: the shear tying changes the L9 pieces next to the zone, not TE1).
    """
    from dolfinx_pdcuf.cli import main

    rc = main(["tradeoff", "bar", "--grid", "far_kinematics=none,TE1", "--grid", "kinematics=L9",
               "--grid", "n_elements=2", "--grid", "dx=2", "--output", str(tmp_path)])
    assert rc == 0
    recs = TradeoffResult.from_json(tmp_path / "results.json").records
    assert [r["status"] for r in recs] == ["ok", "ok"]
    assert recs[0]["knobs"]["far_kinematics"] is None and recs[1]["knobs"]["far_kinematics"] == "TE1"
    assert recs[1]["fe_dofs"] < recs[0]["fe_dofs"]
    assert recs[1]["error"] < 5e-3


def test_grid_values_from_the_command_line():
    from dolfinx_pdcuf.cli import _value

    assert _value("2/3") == 2.0 / 3.0 and _value(" 1 / 2 ") == 0.5
    assert _value("3") == 3 and isinstance(_value("3"), int) and _value("0.5") == 0.5
    assert _value("None") is None and _value("true") is True
    assert _value("TE4") == "TE4" and _value("1/0") == "1/0" and _value("a/b") == "a/b"
