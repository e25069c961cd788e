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

# # Refined CUF cantilevers against 3D elasticity
#
# The default demo of dolfinx_pdcuf: two cantilevers modelled with refined 1D elements of
# the Carrera Unified Formulation (CUF) and compared, on identical geometry, with a 3D
# dolfinx solid of quadratic elements.
#
# * a square section 10 x 10, length 100 (L/h = 10), end load 1 N in -z;
# * the I-section of scene S2 (height 100, flanges 80 x 10, web 10), length 1000,
#   loaded by 100 N in -z on the flange-tip patch x in [30, 40], z in [40, 50] of the free
#   end: bending plus torsion. Points A = (0, 1000, 0) and B = (40, 1000, 45).
#
# The CUF displacement field is
#
# $$ \mathbf u(x, y, z) = F_\tau(x, z)\, N_i(y)\, \mathbf u_{\tau i}, $$
#
# with Taylor terms $F_\tau = x^a z^b$, $a + b \le N$ (TE-N) or the Lagrange shape
# functions of a section mesh (L9), and B4 elements along $y$. The table shows how the
# refinement of the section kinematics moves the beam towards 3D elasticity: TE1
# (Timoshenko-like, rigid-ish section) catches the bending at A, but the torsion at B,
# governed by warping and by the distortion of the thin walls, needs high orders or the
# section-deformable L9 model.
#
# Run: `python demos/demo_cantilever.py [output folder] [--quick]`.

# +
from __future__ import annotations

import json
import time

import numpy as np

import dolfinx_pdcuf as pc
from dolfinx_pdcuf import solid
from dolfinx_pdcuf.studies.demo import demo_options, show_figures

args = demo_options("demo_cantilever", "Refined CUF cantilevers against 3D elasticity",
                    "coarser reference and fewer models (tests)")
out = args.out
mat = pc.IsotropicMaterial(1.0e4, 0.25)
# -

# ## The models
#
# One helper builds and solves a CUF model of a section for a list of kinematics. Taylor
# expansions use a coarse triangle mesh of the section only as an integration device
# (their integrals are exact on it); the L9 model's mesh is its kinematics.

# +
def cuf_rows(scene, sections, kinematics, supports, loads, points, n_elements):
    rows = []
    for kin in kinematics:
        t0 = time.perf_counter()
        section = sections["LE"] if kin.startswith("L") else sections["TE"]
        beam = pc.Beam(section, kin, pc.AxialMesh.uniform(0.0, scene["L"], n_elements, "B4"))
        sol = pc.BeamModel([beam], supports, loads).solve()
        u = sol.displacement(points)
        rows.append({"model": kin, "fe_dofs": beam.num_dofs, "uz": (-u[:, 2]).tolist(),
                     "time_s": time.perf_counter() - t0, "solution": sol})
    return rows


def reference(section, L, patch, force, points, axial_size):
    t0 = time.perf_counter()
    model = solid.SolidModel(section, y=(0.0, L), axial_size=axial_size)
    sol = model.solve([pc.Clamp(0.0)], [pc.SurfaceTraction(L, patch, total_force=force)])
    u = sol.displacement(points)
    return {"model": "3D solid (Q2)", "fe_dofs": model.num_dofs, "uz": (-u[:, 2]).tolist(),
            "time_s": time.perf_counter() - t0, "solution": sol}


def print_table(title, rows, ref, labels):
    print(f"\n{title}")
    head = f"{'model':>14} {'dofs':>8} " + " ".join(f"{'-uz(' + lab + ')':>11} {'err %':>7}" for lab in labels)
    print(head + f" {'time s':>7}")
    for r in rows + [ref]:
        cells = []
        r["err_pct"] = []
        for k in range(len(labels)):
            e = 100.0 * (r["uz"][k] - ref["uz"][k]) / ref["uz"][k]
            r["err_pct"].append(e)
            cells.append(f"{r['uz'][k]:11.5g} {e:7.2f}")
        print(f"{r['model']:>14} {r['fe_dofs']:8d} " + " ".join(cells) + f" {r['time_s']:7.2f}")
# -

# ## Square cantilever, L/h = 10
#
# A slender-ish solid beam: every kinematics is close; the remaining TE1 error is Poisson
# locking of the linear in-plane field with the full 3D law (the beam is a few percent
# too stiff), which TE2 and up remove.

# +
L_sq = 100.0
sq = {"TE": pc.CrossSection.rectangle(10.0, 10.0, mat, element="L3", n=(2, 2)),
      "LE": pc.CrossSection.rectangle(10.0, 10.0, mat, element="L9", n=(2, 2))}
sq_pts = np.array([[0.0, L_sq, 0.0]])
sq_loads = [pc.SurfaceTraction(L_sq, None, total_force=(0.0, 0.0, -1.0))]
sq_kin = ["TE1", "TE2", "TE4", "L9"] if args.quick else ["TE1", "TE2", "TE4", "TE8", "L9"]
sq_rows = cuf_rows({"L": L_sq}, sq, sq_kin, [pc.Clamp(0.0)], sq_loads, sq_pts, 10)
sq_ref_section = pc.CrossSection.rectangle(10.0, 10.0, mat, element="L4", n=(4, 4) if args.quick else (8, 8))
sq_ref = reference(sq_ref_section, L_sq, None, (0.0, 0.0, -1.0), sq_pts, 5.0 if args.quick else 2.5)
print_table("Square cantilever 10 x 10 x 100, 1 N end load: tip deflection", sq_rows, sq_ref, ["tip"])
# -

# ## I-section cantilever (scene S2 geometry, no PD)
#
# The load patch is made a footprint of the L9 section so that the mesh conforms to it.

# +
L = 1000.0
patch = pc.Rect(30.0, 40.0, 40.0, 50.0)
ibeam = {
    "TE": pc.CrossSection.i_section(100.0, 80.0, 10.0, 10.0, mat, element="L3", mesh_size=10.0),
    "LE": pc.CrossSection.i_section(100.0, 80.0, 10.0, 10.0, mat, element="L9", mesh_size=5.0),
}
pts = np.array([[0.0, L, 0.0], [40.0, L, 45.0]])
loads = [pc.SurfaceTraction(L, patch, total_force=(0.0, 0.0, -100.0))]
kin = ["TE1", "TE4", "TE8", "L9"] if args.quick else ["TE1", "TE4", "TE8", "TE14", "L9"]
rows = cuf_rows({"L": L}, ibeam, kin, [pc.Clamp(0.0)], loads, pts, 10)
# Q2 solid: section size 5 (two elements through each wall), layers of 20 (quick) or 10:
# within 0.01 % (A) and 0.1 % (B) of the converged values (dolfinx_pdcuf/solid.py).
ref_section = pc.CrossSection.i_section(100.0, 80.0, 10.0, 10.0, mat, element="L4", mesh_size=5.0)
ref = reference(ref_section, L, patch, (0.0, 0.0, -100.0), pts, 20.0 if args.quick else 10.0)
print_table("I-section cantilever, 100 N on the flange tip: -u_z at A (centre) and B (flange tip)",
            rows, ref, ["A", "B"])
# -

# ## Deflection along the flange tip line, and the result files
#
# The deflection along the line through B shows where the models part: all agree near the
# clamp, the twist accumulates towards the tip.

# +
try:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    y = np.linspace(0.0, L, 101)
    line = np.column_stack([np.full_like(y, 40.0), y, np.full_like(y, 45.0)])
    fig, ax = plt.subplots(figsize=(6, 4))
    for r in rows:
        ax.plot(y, -r["solution"].displacement(line)[:, 2], label=r["model"])
    ax.plot(y, -ref["solution"].displacement(line)[:, 2], "k--", label="3D solid")
    ax.set_xlabel("y [mm]")
    ax.set_ylabel("-u_z along x = 40, z = 45 [mm]")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "ibeam_deflection_B.png", dpi=120)
except ImportError:
    print("matplotlib not installed: no PNG written")

ref["solution"].write_xdmf(str(out / "ibeam_solid.xdmf"))
records = []
for scene, rs, labels in (("square", sq_rows + [sq_ref], ["tip"]), ("ibeam", rows + [ref], ["A", "B"])):
    for r in rs:
        rec = {"scene": scene, "model": r["model"], "fe_dofs": r["fe_dofs"], "time_s": r["time_s"]}
        for k, lab in enumerate(labels):
            rec[f"-uz({lab})"] = r["uz"][k]
            rec[f"err_pct({lab})"] = r["err_pct"][k]
        records.append(rec)
(out / "results.json").write_text(json.dumps(records, indent=1))
print(f"\nwrote {out / 'results.json'}, {out / 'ibeam_deflection_B.png'}, {out / 'ibeam_solid.xdmf'}")
show_figures(out / "ibeam_deflection_B.png")  # in a notebook only (the docs)
# -
