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

# # I-section cantilever with PD zones in its walls (scene S2, paper Table 2)
#
# A cantilever of length 1000 with the I-section of scene S2 (height 100, flanges
# 80 x 10, web 10), clamped at $y = 0$ and loaded by 100 N in $-z$ on the flange-tip patch
# $x \in [30, 40]$, $z \in [40, 50]$ of the free end: bending plus torsion. Two PD zones sit
# in the walls over $400 \le y \le 600$: the "cap" (part of the loaded top flange,
# $x \in [15, 40]$, $z \in [40, 50]$) and the "arm" (a band of the web through its
# thickness, $x \in [-5, 5]$, $z \in [0, 12]$). Over that range the FE section is the
# I-section minus both footprints: a disconnected domain.
#
# For every kinematics (TE1, TE4, TE8, TE14, L9; 10 B4 elements) the demo solves the
# pure-FE model and the coupled FE-PD model and compares both with a 3D dolfinx solid (Q2
# hexahedra) on the same geometry: -u_z at A = (0, 1000, 0) and at B = (40, 1000, 45).
#
# What the table shows (the paper's pattern): the coupled model of a kinematics is within a
# fraction of a percent of its pure-FE model, because the PD zones are small and tied to
# the beam through a layer one horizon thick; the kinematics decide the accuracy: TE1
# catches the bending at A but not the torsion at B, which needs high TE orders or the
# section-deformable L9 model.
#
# Run: `python demos/demo_ibeam.py [output folder] [--quick]` (`--quick`: dx = 2, a
# coarser reference and fewer kinematics; the tests run it).

# +
from __future__ import annotations

import json

import numpy as np

import dolfinx_pdcuf as pc
from dolfinx_pdcuf.io.xdmf import write_scene
from dolfinx_pdcuf.progress import format_table
from dolfinx_pdcuf.scene.builtin import SceneCase, ibeam_scene, solid_section
from dolfinx_pdcuf.studies.demo import demo_options, show_figures
from dolfinx_pdcuf.studies.rows import (
    add_errors,
    reference_row,
    relative_change,
    run_row,
)

args = demo_options("demo_ibeam", "S2: I-beam with PD zones",
                    "dx = 2, coarse reference, TE1/TE4/L9 (tests)")
out = args.out

L = 1000.0
dx = 2.0 if args.quick else 1.0
patch = pc.Rect(30.0, 40.0, 40.0, 50.0)
A, B = (0.0, L, 0.0), (40.0, L, 45.0)
kinematics = ["TE1", "TE4", "L9"] if args.quick else ["TE1", "TE4", "TE8", "TE14", "L9"]
# -

# ## The scene
#
# `dolfinx_pdcuf.scene.builtin.ibeam_scene` builds it through the public API: the I-section from
# `CrossSection.i_section` with the two PD footprints and the load patch as footprints (so
# the mesh conforms to them), one beam of 10 B4 elements, the two PD zones (m = 3, the
# default tie one horizon thick), the clamp and the end traction. Taylor models integrate on
# a coarse quadrilateral mesh of the section (their integrals are exact on it); the L9
# model's mesh (5 mm: two elements through every wall) is its kinematics.

# +
def scene(kin: str, with_pd: bool) -> SceneCase:
    return ibeam_scene(kin, dx=dx, with_pd=with_pd)  # the scene and its points A, B
# -

# ## Pure FE and coupled models, kinematics by kinematics

# +
rows = []
for kin in kinematics:
    case = scene(kin, False)
    pure = run_row(case, kin, keep=kin == "L9")
    coupled = run_row(scene(kin, True), f"{kin}-PD", keep=kin == "L9")
    for p in ("A", "B"):
        coupled[f"vs_pure%({p})"] = relative_change(coupled["quantities"][f"-u_z({p})"],
                                                    pure["quantities"][f"-u_z({p})"])
    rows += [pure, coupled]
    print(f"{kin}: pure {pure['time_total']:.1f} s, coupled {coupled['time_total']:.1f} s "
          f"({coupled['pd_dofs']} PD dofs, {coupled.get('route')})", flush=True)
# -

# ## The 3D solid reference
#
# Q2 hexahedra on the extruded L4 section mesh (section size 5 with the load patch as a
# footprint, axial layers of 10: within 0.01 % at A and 0.1 % at B of the converged value,
# see `dolfinx_pdcuf/solid.py`).

# +
ref_sec = solid_section("ibeam", mesh_size=10.0 if args.quick else 5.0)  # the whole section, load patch
solid = pc.SolidModel(ref_sec, y=(0.0, L), axial_size=20.0 if args.quick else 10.0)
ref_sol = solid.solve([pc.Clamp(0.0)], [pc.SurfaceTraction(L, patch, total_force=(0.0, 0.0, -100.0))])
ref = reference_row("3D solid (Q2)", case, ref_sol)  # -u_z at the case's A and B
add_errors(rows + [ref], ref["quantities"])
cols = [("label", "model"), ("fe_dofs", "FE dofs", "d"), ("pd_dofs", "PD dofs", "d"),
        ("quantities.-u_z(A)", "-u_z(A)", ".5f"), ("errors.-u_z(A)", "err A", "+.2%"),
        ("quantities.-u_z(B)", "-u_z(B)", ".5f"), ("errors.-u_z(B)", "err B", "+.2%"),
        ("vs_pure%(A)", "vs FE A %", ".2f"), ("vs_pure%(B)", "vs FE B %", ".2f"),
        ("time_total", "time s", ".1f"), ("peak_rss_mb", "peak MB", ".0f")]
print("\nS2 I-beam: -u_z at A (section centre) and B (flange tip), errors against the 3D solid")
print(format_table(rows + [ref], cols))
# -

# ## Stresses near the interface planes (paper Fig. 10)
#
# sigma_yy and sigma_yz in the FE zone at growing distances from the PD zones (y = 390,
# 350, 300, 200 before them and 610, 650, 700, 800 after), along the web (x = 0) and the
# top flange (z = 45): the coupled L9 model against the pure L9 model. The PD zones change
# the stiffness of the walls over [400, 600] (a lattice is not the continuum; a horizon is a
# large part of a 10 mm wall) and the multipliers act over the tied layer, so the FE
# stresses carry an imprint next to the interface; the table shows how fast it decays. The
# B4 elements are 100 long: the imprint spreads over the element next to the interface.

# +
pure9 = next(r for r in rows if r["label"] == "L9")["_solution"]
coup9 = next(r for r in rows if r["label"] == "L9-PD")["_solution"]
stress_report = {}
zline = np.linspace(-49.0, 49.0, 99)
xline = np.linspace(-39.0, 39.0, 79)
for y in (390.0, 350.0, 300.0, 200.0, 610.0, 650.0, 700.0, 800.0):
    web = np.column_stack([np.zeros_like(zline), np.full_like(zline, y), zline])
    flange = np.column_stack([xline, np.full_like(xline, y), np.full_like(xline, 45.0)])
    for name, P in (("web", web), ("top flange", flange)):
        s0, s1 = pure9.fe.stress(P), coup9.fe.stress(P)
        for comp, c in (("syy", 1), ("syz", 3)):
            scale = np.abs(s0[:, c]).max()
            stress_report[f"{comp} {name} y={y:g}"] = float(np.abs(s1[:, c] - s0[:, c]).max() / scale)
print("\nmax |sigma(coupled) - sigma(pure)| / max |sigma(pure)| on lines outside the PD zones (L9):")
for k, v in stress_report.items():
    print(f"  {k:>24}: {100 * v:6.3f} %")
try:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axs = plt.subplots(1, 2, figsize=(10, 4))
    zline = np.linspace(-49.0, 49.0, 99)
    P = np.column_stack([np.zeros_like(zline), np.full_like(zline, 390.0), zline])
    for ax, (c, lab) in zip(axs, ((1, "sigma_yy"), (3, "sigma_yz"))):
        ax.plot(zline, pure9.fe.stress(P)[:, c], "k-", label="L9")
        ax.plot(zline, coup9.fe.stress(P)[:, c], "r--", label="L9-PD")
        ax.set_xlabel("z [mm] (x = 0, y = 390)")
        ax.set_ylabel(f"{lab} [MPa]")
        ax.legend()
    fig.tight_layout()
    fig.savefig(out / "ibeam_interface_stress.png", dpi=120)
except ImportError:
    print("matplotlib not installed: no PNG written")
# The coupled L9 model and the solid to XDMF (ParaView: open with the Xdmf3 reader).
write_scene(coup9, out / "L9-PD")
ref_sol.write_xdmf(str(out / "solid.xdmf"))
records = [{k: v for k, v in r.items() if not k.startswith("_")} for r in rows + [ref]]
(out / "results.json").write_text(json.dumps({"rows": records, "interface_stress": stress_report}, indent=1))
print(f"\nwrote {out / 'results.json'}, {out / 'ibeam_interface_stress.png'}, {out / 'L9-PD'}/*.xdmf, "
      f"{out / 'solid.xdmf'}")
show_figures(out / "ibeam_interface_stress.png")  # in a notebook only (the docs)
# -
