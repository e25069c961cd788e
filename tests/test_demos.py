"""Every demo runs (small variants) and writes its result table (docs that run: every demo is tested)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mpi4py import MPI

pytestmark = pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="demos run as serial subprocesses")

DEMOS = Path(__file__).resolve().parents[1] / "demos"


def err_pct(row: dict, quantity: str) -> float:
    """A row's signed error against the reference (dolfinx_pdcuf.studies.rows.Row), in percent."""
    return 100.0 * row["errors"][quantity]


def test_demo_cantilever_quick(tmp_path):
    """The CUF hierarchy moves towards the 3D solid: at B (torsion) TE1 -> TE4 -> TE8 -> L9
    errors shrink, and L9 is within 2 % of the solid at A and B (the S2 pattern, docs/scenes.md).
    """
    subprocess.run([sys.executable, str(DEMOS / "demo_cantilever.py"), str(tmp_path), "--quick"],
                   check=True, timeout=600)
    rows = json.loads((tmp_path / "results.json").read_text())
    ib = {r["model"]: r for r in rows if r["scene"] == "ibeam"}
    errs_b = [abs(ib[k]["err_pct(B)"]) for k in ("TE1", "TE4", "TE8", "L9")]
    assert errs_b == sorted(errs_b, reverse=True)
    assert abs(ib["L9"]["err_pct(A)"]) < 2.0 and abs(ib["L9"]["err_pct(B)"]) < 2.0
    sq = {r["model"]: r for r in rows if r["scene"] == "square"}
    assert abs(sq["L9"]["err_pct(tip)"]) < 0.5
    assert (tmp_path / "ibeam_deflection_B.png").stat().st_size > 0


def test_demo_bar_tension_quick(tmp_path):
    """S1 (docs/scenes.md): TE1-PD and L4-PD give the same nu to round-off, L9-PD within 3e-3
    (measured 0.0021 with the default shear-tied B2, 0.0007 untied); nu is within 0.03 of
    the lattice's own nu_bulk for every row; the multipliers carry the 100 N load through each
    interface; the default (layer) tie keeps the kink below 1.25; the tip displacement matches
    the series-spring estimate (FE parts + PD lattice modulus over the particles' area) within
    3 % (the rest is the PD surface effect) except for the rigid-section rows, which are stiffer
    by the constrained modulus.
    """
    subprocess.run([sys.executable, str(DEMOS / "demo_bar_tension.py"), str(tmp_path), "--quick"],
                   check=True, timeout=600)
    rows = json.loads((tmp_path / "results.json").read_text())
    face = {(r["model"], r["delta"]): r for r in rows if r["interface"] == "face"}
    for m in (2.0, 3.0):
        assert abs(face["TE1-PD", m]["nu"] - face["L4-PD", m]["nu"]) < 1e-10
        assert abs(face["L9-PD", m]["nu"] - face["L4-PD", m]["nu"]) < 3e-3
    for r in rows:
        assert abs(r["nu"] - r["nu_bulk"]) < 0.03, r["model"]
        np.testing.assert_allclose(r["interface_forces"], [100.0, -100.0], rtol=1e-9)
        if "rigid" not in r["model"]:
            assert abs(r["u_tip"] / r["u_tip_analytic"] - 1.0) < 0.03, r["model"]
        if r["interface"] == "layer":
            assert r["kink"] < 1.25
    assert (tmp_path / "bar_uy.png").stat().st_size > 0


def test_demo_ibeam_quick(tmp_path):
    """S2 pattern (docs/scenes.md, paper Table 2) on the coarse variant (dx = 2): L9 pure and
    coupled within 2 % of the 3D solid at A and B; coupled vs pure FE of the same kinematics
    within 1 %; TE1 -> TE4 -> L9 moves towards the reference at B (torsion); the imprint of the
    PD zones on the FE stresses decays away from the interfaces: below 5 % of the peak one
    element (100 mm) away, below 1.5 % two elements away (measured 3.4 % and 0.9 % at dx = 2).
    """
    subprocess.run([sys.executable, str(DEMOS / "demo_ibeam.py"), str(tmp_path), "--quick"], check=True, timeout=900)
    res = json.loads((tmp_path / "results.json").read_text())
    rows = {r["label"]: r for r in res["rows"]}
    for name in ("L9", "L9-PD"):
        assert abs(err_pct(rows[name], "-u_z(A)")) < 2.0 and abs(err_pct(rows[name], "-u_z(B)")) < 2.0
    for kin in ("TE1", "TE4", "L9"):
        assert abs(rows[f"{kin}-PD"]["vs_pure%(A)"]) < 1.0 and abs(rows[f"{kin}-PD"]["vs_pure%(B)"]) < 1.0
    errs_b = [abs(err_pct(rows[k], "-u_z(B)")) for k in ("TE1", "TE4", "L9")]
    assert errs_b == sorted(errs_b, reverse=True)
    st = res["interface_stress"]
    assert max(v for k, v in st.items() if k.endswith(("y=300", "y=700"))) < 0.05
    assert max(v for k, v in st.items() if k.endswith(("y=200", "y=800"))) < 0.015
    assert (tmp_path / "L9-PD" / "pd_cap.xdmf").exists()


def test_demo_stiffened_panel_quick(tmp_path):
    """S3 pattern on the coarse variant (dx = 2, a 4 mm skin two particles thick): Taylor models
    miss the torsion of the open section by tens of percent at A while pure L9 is within 1 %
    of the 3D solid at A and B; sigma_yy at C converges with the axial mesh (12 B4 elements
    within 1 % of the solid). At dx = 2 the PD zones are too coarse for the 1 % agreement of
    coupled and pure L9 that the full model shows; here they agree within 10 %.
    """
    subprocess.run([sys.executable, str(DEMOS / "demo_stiffened_panel.py"), str(tmp_path), "--quick"],
                   check=True, timeout=900)
    res = json.loads((tmp_path / "results.json").read_text())
    rows = {r["label"]: r for r in res["rows"]}
    for kin in ("TE1", "TE3"):
        assert err_pct(rows[kin], "-u_z(A)") < -20.0
    assert abs(err_pct(rows["L9"], "-u_z(A)")) < 1.0 and abs(err_pct(rows["L9"], "-u_z(B)")) < 1.0
    assert abs(rows["L9-PD"]["vs_pure%(A)"]) < 10.0
    # the volume surface correction removes most of the skin's softening at A and C (measured at
    # dx = 2: +2.50 -> +0.18 % at A, +2.04 -> +0.38 % at C)
    for key in ("vs_pure%(A)", "vs_pure%(C)"):
        assert abs(rows["L9-PD vol."][key]) < 0.5 * abs(rows["L9-PD"][key])
    # at B what is left is the blade's grid: the stringer zone alone at dx = 1 (measured
    # +5.11 -> +2.82 %; at full size, dx = 2/3 in that zone, +1.00 -> -0.13 %)
    assert rows["L9-PD vol. fine"]["stringer_dx"] == 1.0
    assert abs(rows["L9-PD vol. fine"]["vs_pure%(B)"]) < 0.7 * abs(rows["L9-PD vol."]["vs_pure%(B)"])
    assert "TE3|L9|TE3" in rows and "TE1|L9|TE1" not in rows
    conv = res["syy_convergence"]
    assert abs(err_pct(conv[-1], "sigma_yy(C)")) < 1.0 < abs(err_pct(conv[0], "sigma_yy(C)"))
    assert (tmp_path / "panel_deflection_B.png").stat().st_size > 0


def test_demo_variable_kinematics_quick(tmp_path):
    """Variable kinematics on S2 (dx = 2) against the all-L9 coupled model. Bending only: TE4 far
    and L9 over the zones within 0.5 % at A and B and 0.6 % in the PD field, with under half
    of the FE dofs (measured 0.33 / 0.36 / 0.42 %, 42 %). Bending + torsion: the far kinematics
    set the twist, TE4 | L9 misses B by more than 10 % and TE8 | L9 by less (measured 16.8 and
    7.7 %).
    """
    subprocess.run([sys.executable, str(DEMOS / "demo_variable_kinematics.py"), str(tmp_path), "--quick"],
                   check=True, timeout=900)
    rows = {(r["load"], r["label"]): r for r in json.loads((tmp_path / "results.json").read_text())["rows"]}
    c = rows["centre", "TE4|L9"]
    assert abs(c["vs_L9%(A)"]) < 0.5 and abs(c["vs_L9%(B)"]) < 0.5 and c["pd_dev%"] < 0.6
    assert c["fe_share%"] < 50.0
    assert c["pieces"] == "TE4 | L9 | TE4"
    assert abs(rows["corner", "TE4|L9"]["vs_L9%(B)"]) > 10.0
    assert abs(rows["corner", "TE8|L9"]["vs_L9%(B)"]) < abs(rows["corner", "TE4|L9"]["vs_L9%(B)"])


def test_demo_dcb_quick(tmp_path):
    """DCB (demos/demo_dcb.py, quick: dx = 0.75, arms 4 particles thick, delta = 0.75 h) against
    corrected beam theory (Williams 1989): the coupled model's elastic compliance within 3 % of
    8 (a0 + chi h)^3 / (E b h^3) (measured +1.9 %); the crack grows along the mid-plane from a0 = 22
    to beyond 28 and the load over the grown length is within 12 % of P_c = b sqrt(G_c E h^3 / 12) /
    (a + chi h) (measured up to +10.6 % on this coarse grid; docs/results.md has the finer grids); CG with
    the kept Cholesky factor gives the fresh direct solve's displacements to 1e-6; the particle time
    series and the curve are written.
    """
    subprocess.run([sys.executable, str(DEMOS / "demo_dcb.py"), str(tmp_path), "--quick"], check=True, timeout=900)
    res = json.loads((tmp_path / "results.json").read_text())
    assert abs(res["chi"] - 0.6544) < 1e-3
    r = res["results"][0]
    assert r["label"] == "coupled" and r["stopped"] in ("done", "interface")
    assert abs(r["initial_compliance"] / r["compliance_cbt_a0"] - 1.0) < 0.03
    grown = [q for q in r["rows"] if q["a"] > 22.0 + 2 * 2.25]
    assert grown and grown[-1]["a"] >= 28.0
    assert max(abs(q["err_pct"]) for q in grown) < 12.0
    # the fracture energy the growth dissipates, from the model's own curve (P^2 / 2b dC/da): at
    # least the calibrated G_c, above it by the bond-by-bond release of the m = 3 lattice (1.33 here)
    assert 1.0 < r["G_model_over_Gc_mean"] < 1.6
    assert abs(r["compliance_over_cbt_grown"] - 1.0) < 0.1
    broken = [q["broken"] for q in r["rows"]]
    assert sum(broken) == r["bonds_broken"] > 0
    assert r["reuse_max_difference"] < 1e-6
    assert (tmp_path / "coupled_particles.xdmf").stat().st_size > 0
    assert (tmp_path / "dcb_curve.png").stat().st_size > 0


def test_demo_dcb_quick_state_based(tmp_path):
    """The DCB with a state-based (LPS) zone at nu = 0.3 (demos/demo_dcb.py --quick --material lps
    --nu 0.3): beam theory's chi follows nu (0.6544 at 1/4), the critical stretch is the state-based one
    calibrated on the lattice's mid-plane, broken bonds keep their families' weights. The elastic
    compliance within 3 % of corrected beam theory (measured -0.6 %); the crack grows beyond 28 and the
    load there is within 12 % of P_c (measured +7.8 %).
    """
    subprocess.run([sys.executable, str(DEMOS / "demo_dcb.py"), str(tmp_path), "--quick", "--material", "lps",
                    "--nu", "0.3"], check=True, timeout=900)
    res = json.loads((tmp_path / "results.json").read_text())
    assert res["material"] == "lps" and res["nu"] == 0.3
    assert abs(res["chi"] - 0.6544) > 1e-3
    r = res["results"][0]
    assert r["stopped"] in ("done", "interface")
    assert abs(r["initial_compliance"] / r["compliance_cbt_a0"] - 1.0) < 0.03
    grown = [q for q in r["rows"] if q["a"] > 22.0 + 2 * 2.25]
    assert grown and grown[-1]["a"] >= 28.0
    assert max(abs(q["err_pct"]) for q in grown) < 12.0
    assert sum(q["broken"] for q in r["rows"]) == r["bonds_broken"] > 0
    bad = subprocess.run([sys.executable, str(DEMOS / "demo_dcb.py"), str(tmp_path), "--quick", "--nu", "0.3"],
                         capture_output=True, text=True, timeout=300)
    assert bad.returncode != 0 and "--material lps" in bad.stderr
