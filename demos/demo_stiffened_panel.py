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

# # Reinforced panel with PD zones in the skin and a stringer (scene S3, paper Table 3)
#
# A skin 300 x 4 (x in [-150, 150], z in [0, 4]) with two blade stringers 4 x 30 on top
# (x in [-77, -73] and [73, 77]), length 600, clamped at $y = 0$ and loaded by 100 N in $-z$
# on the free corner of the skin, $x \in [140, 150]$, $z \in [0, 4]$ at $y = 600$: bending
# plus torsion of an open thin-walled section. Skin and stringers are separate components
# of the section that share nodes where they touch (a component-wise model). Two PD zones:
# "skin" ($x \in [90, 140]$, $z \in [0, 4]$, $200 \le y \le 400$) and "stringer" (the whole
# $-x$ stringer for $100 \le y \le 400$).
#
# Reported as in the paper's Table 3: FE dofs, PD dofs, $-u_z$ at A = (150, 600, 2) and
# B = (-150, 600, 2), $\sigma_{yy}$ at C = (75, 100, 34) on top of the $+x$ stringer, for the
# pure-FE and coupled models of TE1, TE3, TE5 and L9 (6 B4 elements), and the 3D solid.
#
# **What to expect.** On this open, thin-walled section Taylor models are far off (tens of
# percent): a polynomial field over the whole section cannot let the skin twist and the
# stringers bend separately. Only the section-deformable L9 model captures the torsion; the
# paper's Table 3 shows the same (its TE5 and L9 differ by a factor of two at A).
#
# The coupled models, row by row (full size, measured):
#
# - Plain PD softens the 4 mm walls: at dx = 1 they are four particles thick with a 3 mm
#   horizon, and a particle near a free face misses part of its horizon. L9-PD is 1.2 / 2.7 %
#   off pure L9 at A / B. TE1-PD is 10 % off TE1: TE1 bends the panel like a rigid section,
#   whose second moment of area is 86 % the stringers', so TE1-PD measures the PD blade's
#   axial stiffness, and plain PD is 10 % soft in it.
# - The volume surface correction of `PDZone` (Le & Bobaru 2018; rows "vol.") removes that
#   softening: TE1-PD agrees with TE1 to 0.3 / 0.02 % at A / B, L9-PD with L9 to 0.2 / 1.0 %.
# - What is left at B comes from the stringer blade being only four particles thick. With
#   a finer grid in the stringer zone alone (dx = 2/3, six particles; row "L9-PD vol. fine")
#   L9-PD agrees with L9 to 0.3 / 0.1 / 0.2 % at A / B / C.
# - The coupled TE3 and TE5 models stay 2 - 42 % away from the pure ones, with plain PD and
#   with the correction, and this is the Taylor kinematics, not the coupling. In a pure TE-N
#   model the -x stringer is part of one degree-N polynomial field over the whole section,
#   and being 30 mm tall it stiffens that field for the skin too. Where the stringer is PD,
#   tied to the skin along its base, the skin's polynomial is free of it. What the
#   measurements show: the coupled models move towards L9 at A, B and C alike, and they
#   stay between pure TE-N and the pure-FE model that is section-deformable (L9) over the
#   zones' span 100 <= y <= 400 (rows "TE<N>|L9|TE<N>"). The paper's Table 3 shows the same
#   direction, smaller: its Taylor models are closer to its L9.
#
# $\sigma_{yy}$ at C, 100 mm from the clamp, converges slowly with the axial mesh: its
# convergence with the number of B4 elements is printed too.
#
# Run: `python demos/demo_stiffened_panel.py [output folder] [--quick]` (`--quick`: dx = 2,
# coarse reference, TE1/TE3/L9; the tests run it).

# +
from __future__ import annotations

import dataclasses
import json

import dolfinx_pdcuf as pc
from dolfinx_pdcuf.io.plots import (
    plot_deformed,
    plot_displacement_along_line,
    plot_section_stress,
)
from dolfinx_pdcuf.io.xdmf import write_scene
from dolfinx_pdcuf.progress import format_table
from dolfinx_pdcuf.scene.builtin import SceneCase, panel_scene, solid_section
from dolfinx_pdcuf.studies.demo import demo_options, show_figures
from dolfinx_pdcuf.studies.rows import (
    Row,
    add_errors,
    reference_row,
    relative_change,
    run_row,
)

args = demo_options("demo_stiffened_panel", "S3: stiffened panel with PD zones",
                    "dx = 2, coarse reference, fewer kinematics (tests)")
out = args.out

L = 600.0
dx = 2.0 if args.quick else 1.0
patch = pc.Rect(140.0, 150.0, 0.0, 4.0)
A, B, C = (150.0, L, 2.0), (-150.0, L, 2.0), (75.0, 100.0, 34.0)
kinematics = ["TE1", "TE3", "L9"] if args.quick else ["TE1", "TE3", "TE5", "L9"]
# -

# ## The scene
#
# `dolfinx_pdcuf.scene.builtin.panel_scene` builds it through the public API: the section from
# `CrossSection.from_shapes` (components "skin" and "stringers", the PD footprints and the
# load patch as footprints), one beam of 6 B4 elements, the two PD zones and the loads.

# +
def scene(kin: str, with_pd: bool, n_elements: int = 6, surface_correction: str = "none",
          stringer_dx: float | None = None) -> SceneCase:
    return panel_scene(kin, dx=dx, with_pd=with_pd, n_elements=n_elements,
                       surface_correction=surface_correction, stringer_dx=stringer_dx)  # with A, B, C


def relaxed(kin: str) -> SceneCase:
    """Pure FE: ``kin`` with L9 over 100 <= y <= 400, the zones' span (section-deformable there)."""
    case = panel_scene("L9", with_pd=False)
    beam = dataclasses.replace(case.scene.beams[0],
                               kinematics=((0.0, 100.0, kin), (100.0, 400.0, "L9"), (400.0, L, kin)))
    return dataclasses.replace(case, scene=dataclasses.replace(case.scene, beams=(beam,)))


def versus(row: Row, pure: Row) -> Row:
    for p, q in (("A", "-u_z(A)"), ("B", "-u_z(B)"), ("C", "sigma_yy(C)")):
        row[f"vs_pure%({p})"] = relative_change(row["quantities"][q], pure["quantities"][q])
    return row
# -

# ## Pure FE and coupled models
#
# Per kinematics: pure FE, coupled with plain PD (the paper's), coupled with the volume
# surface correction ("vol."). For TE3 and TE5 also the pure-FE model that is
# section-deformable (L9) over the zones' span 100 <= y <= 400 ("TE<N>|L9|TE<N>"). For TE1
# that model would say nothing: L9 over half the span releases the global torsion that TE1
# locks. For L9 also the coupled model with a finer grid in the stringer zone ("fine":
# dx = 2/3 at full size, the blade six particles thick; dx = 1 in the quick variant).

# +
fine_dx = 1.0 if args.quick else 2.0 / 3.0
rows = []
for kin in kinematics:
    case = scene(kin, False)
    pure = run_row(case, kin, keep=kin == "L9")
    coupled = versus(run_row(scene(kin, True), f"{kin}-PD", keep=kin == "L9"), pure)
    vol = versus(run_row(scene(kin, True, surface_correction="volume"), f"{kin}-PD vol."), pure)
    rows += [pure, coupled, vol]
    if kin.startswith("TE") and kin != "TE1":  # TE1|L9|TE1 would release TE1's global torsion
        rows.append(versus(run_row(relaxed(kin), f"{kin}|L9|{kin}"), pure))
    elif kin == "L9":
        fine = run_row(scene(kin, True, surface_correction="volume", stringer_dx=fine_dx), "L9-PD vol. fine")
        fine["stringer_dx"] = fine_dx
        rows.append(versus(fine, pure))
    print(f"{kin}: pure {pure['time_total']:.1f} s, coupled {coupled['time_total']:.1f} s "
          f"({coupled['pd_dofs']} PD dofs, {coupled.get('route')})", flush=True)
# -

# ## The 3D solid reference (Q2 hexahedra; y = 100 is a mesh layer for C)

# +
ref_sec = solid_section("panel", mesh_size=8.0 if args.quick else 2.0)  # the whole section, load patch
solid = pc.SolidModel(ref_sec, y=(0.0, 100.0, L), axial_size=20.0 if args.quick else 10.0)
ref_sol = solid.solve([pc.Clamp(0.0)], [pc.SurfaceTraction(L, patch, total_force=(0.0, 0.0, -100.0))])
ref = reference_row("3D solid (Q2)", case, ref_sol)  # -u_z at the case's A, B and sigma_yy at C
add_errors(rows + [ref], ref["quantities"])
cols = [("label", "model"), ("fe_dofs", "FE dofs", "d"), ("pd_dofs", "PD dofs", "d"),
        ("quantities.-u_z(A)", "-u_z(A)", ".4f"), ("errors.-u_z(A)", "err A", "+.1%"),
        ("quantities.-u_z(B)", "-u_z(B)", ".4f"), ("errors.-u_z(B)", "err B", "+.1%"),
        ("quantities.sigma_yy(C)", "s_yy(C)", ".3f"), ("errors.sigma_yy(C)", "err C", "+.1%"),
        ("vs_pure%(A)", "vs FE A %", ".2f"), ("vs_pure%(B)", "vs FE B %", ".2f"), ("vs_pure%(C)", "vs FE C %", ".2f"),
        ("time_total", "time s", ".1f"), ("peak_rss_mb", "peak MB", ".0f")]
print("\nS3 panel: -u_z at A (loaded corner) and B (opposite edge), sigma_yy at C, against the 3D solid")
print(format_table(rows + [ref], cols))
# -

# ## sigma_yy at C against the axial mesh (pure L9)

# +
conv = []
for n in ((6, 12) if args.quick else (6, 12, 24)):
    r = run_row(scene("L9", False, n), f"L9 x {n} B4")
    r["n_elements"] = n
    conv.append(r)
add_errors(conv, ref["quantities"], ["sigma_yy(C)"])
print("\nsigma_yy at C (75, 100, 34) with the number of B4 elements (L9):")
print(format_table(conv, [("n_elements", "B4 elements", "d"), ("fe_dofs", "FE dofs", "d"),
                          ("quantities.sigma_yy(C)", "s_yy(C)", ".4f"), ("errors.sigma_yy(C)", "err", "+.2%")]))
# -

# ## Span-wise deflection along the line through B (paper Fig. 13), stresses, deformed shape
#
# With `dolfinx_pdcuf.io.plots`: the deflection along x = -150, z = 2 for pure L9, L9-PD and the
# solid; sigma_yy over the section at y = 100 (the section of C); the deformed panel with the
# PD particles.

# +
pure9 = next(r for r in rows if r["label"] == "L9")["_solution"]
coup9 = next(r for r in rows if r["label"] == "L9-PD")["_solution"]
plot_displacement_along_line(out / "panel_deflection_B.png", {"L9": pure9.fe, "L9-PD": coup9.fe, "3D solid": ref_sol},
                             (-150.0, 0.0, 2.0), (-150.0, L, 2.0), component="z",
                             title="S3: u_z along x = -150, z = 2")
plot_section_stress(out / "panel_syy_y100.png", coup9.fe, 100.0, component="yy",
                    title="S3, L9-PD: sigma_yy at y = 100")
zone = coup9.model.zone_index("stringer_pd")
plot_deformed(out / "panel_deformed.png", coup9.fe,
              particles=(coup9.model.blocks[zone].x, coup9.pd_displacement(zone)),
              title="S3, L9-PD: deformed shape with the stringer's PD particles")
write_scene(next(r for r in rows if r["label"] == "L9-PD")["_solution"], out / "L9-PD")
ref_sol.write_xdmf(str(out / "solid.xdmf"))
records = [{k: v for k, v in r.items() if not k.startswith("_")} for r in rows + [ref]]
(out / "results.json").write_text(json.dumps({"rows": records, "syy_convergence": conv}, indent=1))
print(f"\nwrote {out / 'results.json'}, panel_*.png, {out / 'L9-PD'}/*.xdmf and {out / 'solid.xdmf'} in {out}")
# in a notebook only (the docs)
show_figures(out / "panel_deflection_B.png", out / "panel_syy_y100.png", out / "panel_deformed.png")
# -
