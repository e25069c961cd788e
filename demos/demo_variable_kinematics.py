# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: light
#       format_version: '1.5'
#       jupytext_version: 1.19.8
#   kernelspec:
#     display_name: Python 3 (ipykernel)
#     language: python
#     name: python3
# ---

# # Variable kinematics: pay for section deformation only next to the PD zones
#
# The coupled I-beam of scene S2 (PD "cap" and "arm" in the walls over
# $400 \le y \le 600$, 10 B4 elements) with *variable kinematics along the axis*: the
# section-deformable L9 model over the PD zones and one element beyond each zone face
# ($300 \le y \le 700$), a Taylor model TE-N elsewhere. The pieces meet at beam joints
# (`dolfinx_pdcuf.cuf.joints`): over the joint section $\Omega$ the coarser section field is the
# $L^2$ projection of the finer one,
#
# $$ \int_\Omega F^{c}_s \,(u^{c} - u^{f})\, d\Omega = 0 \quad \text{for every term } s
#    \text{ of the coarse expansion}, $$
#
# a mortar condition whose multipliers live in the coarse space; the coarse joint dofs are
# eliminated as slaves of the fine ones.
#
# Each model is compared with the all-L9 coupled model of the same scene (same PD grid, same
# ties): $-u_z$ at A = (0, 1000, 0) and B = (40, 1000, 45), and the largest deviation of the
# PD particles' displacements (both zones), which is what a user of the PD zone cares about.
# Two load cases: the paper's flange-tip load (bending + torsion) and the same force centred
# above the web (bending only).
#
# Run: `python demos/demo_variable_kinematics.py [output folder] [--quick]` (`--quick`: fewer
# rows; the tests run it). Both variants use dx = 2 (the PD grid is not the knob studied here).

# +
from __future__ import annotations

import json

import numpy as np

from dolfinx_pdcuf.progress import format_table
from dolfinx_pdcuf.scene.builtin import ibeam_scene
from dolfinx_pdcuf.studies.demo import demo_options
from dolfinx_pdcuf.studies.rows import relative_change, run_row

args = demo_options("demo_variable_kinematics", "S2 with variable kinematics along the beam",
                    "fewer rows (tests)")
out = args.out
dx = 2.0
A, B = (0.0, 1000.0, 0.0), (40.0, 1000.0, 45.0)
# (label, near kinematics, far kinematics or None for one kinematics everywhere)
if args.quick:
    models = {"centre": [("L9", "L9", None), ("TE4", "TE4", None), ("TE4|L9", "L9", "TE4")],
              "corner": [("L9", "L9", None), ("TE4|L9", "L9", "TE4"), ("TE8|L9", "L9", "TE8")]}
else:
    models = {"centre": [("L9", "L9", None), ("TE2", "TE2", None), ("TE4", "TE4", None),
                         ("TE2|L9", "L9", "TE2"), ("TE4|L9", "L9", "TE4")],
              "corner": [("L9", "L9", None), ("TE4", "TE4", None), ("TE14", "TE14", None),
                         ("TE4|L9", "L9", "TE4"), ("TE8|L9", "L9", "TE8"), ("TE14|L9", "L9", "TE14")]}
# -

# ## The models, load case by load case
#
# `ibeam_scene(kinematics, far_kinematics=...)` gives the beam part
# `BeamPart(..., kinematics=far, near_zones=kinematics)`; the scene builder cuts it into
# pieces `ibeam.0` (TE-N, $0 \le y \le 300$), `ibeam.1` (L9), `ibeam.2` (TE-N) and joins them.

# +
def pd_field(sol) -> np.ndarray:
    return np.concatenate([sol.pd_displacement(z).ravel() for z in (0, 1)])


rows = []
for load, specs in models.items():
    ref_field = None
    for label, near, far in specs:
        case = ibeam_scene(near, dx=dx, far_kinematics=far, load=load)  # -u_z at its points A, B
        r = run_row(case, label, keep=True)
        sol = r.pop("_solution")
        field = pd_field(sol)
        if ref_field is None:  # the first row of each load case is the all-L9 model
            ref_field, ref = field, r
        r["load"] = load
        r["pieces"] = " | ".join(b.kinematics for b in sol.model.beams)
        for p in ("A", "B"):
            r[f"vs_L9%({p})"] = relative_change(r["quantities"][f"-u_z({p})"], ref["quantities"][f"-u_z({p})"])
        r["pd_dev%"] = 100.0 * float(np.abs(field - ref_field).max() / np.abs(ref_field).max())
        r["fe_share%"] = 100.0 * r["fe_dofs"] / ref["fe_dofs"]
        r["time_share%"] = 100.0 * r["time_total"] / ref["time_total"]
        rows.append(r)
        print(f"{load:6s} {label:8s} {r['fe_dofs']:6d} FE dofs, {r['time_total']:.1f} s", flush=True)
# -

# ## The table
#
# `vs L9 %`: change against the all-L9 coupled model of the same load case; `PD dev %`: the
# largest difference of the particle displacements over the largest particle displacement;
# `FE %`, `time %`: FE dofs and wall time (build + solve) as a share of the all-L9 model.

# +
cols = [("load", "load"), ("label", "model"), ("fe_dofs", "FE dofs", "d"), ("pd_dofs", "PD dofs", "d"),
        ("quantities.-u_z(A)", "-u_z(A)", ".5f"), ("vs_L9%(A)", "vs L9 A %", ".2f"),
        ("quantities.-u_z(B)", "-u_z(B)", ".5f"), ("vs_L9%(B)", "vs L9 B %", ".2f"), ("pd_dev%", "PD dev %", ".2f"),
        ("fe_share%", "FE %", ".0f"), ("time_total", "time s", ".1f"), ("time_share%", "time %", ".0f"),
        ("peak_rss_mb", "peak MB", ".0f")]
print(f"\nS2 with variable kinematics (dx = {dx:g}, L9 over 300 <= y <= 700 in the 'TE-N|L9' rows)")
print(format_table(rows, cols))
(out / "results.json").write_text(json.dumps({"dx": dx, "rows": rows}, indent=1))
print(f"\nwrote {out / 'results.json'}")
# -

# ## What it teaches
#
# Measured on the 2-core machine (full variant, dx = 2, 42,930 PD dofs, route "auto" = CG +
# geometric multigrid; against the all-L9 coupled model: A / B / PD field, %; FE dofs and
# wall time (build + solve) as a share of it):
#
# | load | model | vs L9 A / B % | PD dev % | FE dofs % | time % |
# |---|---|---|---|---|---|
# | centre | TE4 everywhere | -0.54 / -0.51 | 0.75 | 3 | 35 |
# | centre | TE2 \| L9 | -1.15 / -1.25 | 1.44 | 41 | 106 |
# | centre | TE4 \| L9 | -0.33 / -0.36 | 0.42 | 42 | 102 |
# | corner | TE4 everywhere | -0.48 / -21.7 | 22.2 | 3 | 32 |
# | corner | TE4 \| L9 | -0.33 / -16.8 | 12.7 | 42 | 57 |
# | corner | TE8 \| L9 | -0.11 / -7.7 | 5.3 | 46 | 71 |
# | corner | TE14 \| L9 | -0.06 / -2.3 | 1.2 | 56 | 172 |
# | corner | TE14 everywhere | -0.10 / -3.3 | 3.0 | 24 | 360 |
#
# * Bending (load centred above the web): the far field is beam-like. TE4 far and L9 over
#   the zones reproduces the all-L9 model to 0.4 % (A, B and the PD field) with 42 % of its FE
#   dofs, and halves the PD-field deviation of TE4 everywhere (0.42 vs 0.75 %).
# * Bending + torsion (the paper's load): the tip twist is a global warping response of the
#   open section, so the far kinematics decide it, and the PD field inherits their error:
#   TE4 | L9 misses B by 17 %, TE8 | L9 by 8 %, TE14 | L9 by 2.3 %. Pick the far kinematics for
#   the global load path and L9 near the zones for the local field.
# * Wall time: with a PD block as large as the L9 beam the solve is PD-dominated, and the
#   multigrid's coarsest level carries every FE dof (dense Taylor blocks and the joint rows
#   factorise no faster than the sparse L9 ones), so TE4 | L9 costs what all-L9 costs;
#   TE4 everywhere is then the cheaper choice where its 0.75 % serves. Where the zones would
#   otherwise be tied to a high Taylor order, variable kinematics pays in time too: a tied
#   particle's row holds all 3 x 4 x M terms of its element (M = 120 for TE14), and TE14
#   everywhere takes 3.6 times the all-L9 time, TE14 | L9 (ties to L9) half of that, and is
#   more accurate. The FE share of the cost, and with it the saving, grows with long beams,
#   small zones and fine LE sections.
