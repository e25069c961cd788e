"""Section h- versus p-refinement on the S2 I-beam without PD (one run, a few minutes).

The cantilever of scene S2 (I-section 100 x 80, walls 10 thick, 1000 long, 100 N down on the
flange tip patch 30 <= x <= 40 at y = 1000, clamped at y = 0; 10 B4 elements), -u_z at A
(0, 1000, 0) and B (40, 1000, 45) against the 3D Q2 solid of the same geometry
(:func:`dolfinx_pdcuf.scene.builtin.solid_section` of size 5, layers of 10: the
292,455-dof solid of the default demo), for three section families:

* ``L9`` h-refined: the section meshed with L9 quadrilaterals of size 10, 5, 10/3 (one, two
  and three elements through each wall);
* ``LP<p>``, p = 2..8: Lagrange of degree p with GLL-warped nodes on the coarse L4 mesh of
  size 10 (one element through each wall, 26 cells);
* ``HL<p>``, p = 2..8: the hierarchical Legendre (trunk/serendipity) space on the same mesh.

A row is solved (MUMPS LU) only if its stiffness has at most ``--max-nnz`` nonzeros (the
direct solver's memory grows with them, about 100 bytes each: the p^4 growth of a
high-degree cell's coupling is the cost the dofs do not show); the others are listed with
their dofs and nonzeros. Writes the table (stdout and ``<out>/bench_section_p.txt``) and
the error-versus-dofs plot ``<out>/section_p_pareto.png`` (``section_p_panel`` for S3).

``--scene panel``: the same on S3 (skin 300 x 4 with two 4 x 30 blade stringers, 600 long,
100 N down on the skin corner patch 140 <= x <= 150 at the tip; 6 B4), -u_z at A (150, 600, 2),
B (-150, 600, 2) and sigma_yy at C (75, 100, 34) against the 658,845-dof solid's values of
docs/results.md (31.393, -5.315, 37.20; ``--reference-value`` to give others); L9 of size 4 and
2 (one and two cells through each wall), LP and HL on the mesh of size 4. The 0.5 % criterion
is on A and B (sigma_yy at C is set by the axial mesh: -3.1 % with 6 B4 elements).

Run: .venv/bin/python benchmarks/bench_section_p.py [--scene ibeam|panel] [--out DIR] [--reference-value A B [C]]
"""

from __future__ import annotations

import argparse
import gc
import time
from pathlib import Path

import numpy as np

import dolfinx_pdcuf as pc
from dolfinx_pdcuf.progress import format_table
from dolfinx_pdcuf.scene.builtin import (
    IBEAM_CORNER_PATCH,
    IBEAM_DIMENSIONS,
    PANEL_COMPONENTS,
    PANEL_PATCH,
    solid_section,
)

TARGET = 0.5  # % at A and B

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--scene", choices=("ibeam", "panel"), default="ibeam", help="S2 (default) or S3")
parser.add_argument("--out", default="output/bench_section_p", help="folder of the table and the PNG")
parser.add_argument("--reference-value", nargs="+", type=float, metavar="Q",
                    help="the solid's -u_z at A and B (and sigma_yy at C for the panel); skips the 3D solve of S2 "
                    "(the 292,455-dof solid: 0.93179 1.35206)")
parser.add_argument("--max-nnz", type=float, default=50e6, help="largest stiffness (nonzeros) solved")
parser.add_argument("--orders", default="2,3,4,5,6,7,8", help="degrees p of LP and HL")
parser.add_argument("--sizes", default=None, help="L9 section mesh sizes (default ibeam 10,5,3.333; panel 4,2)")
args = parser.parse_args()
out = Path(args.out)
out.mkdir(parents=True, exist_ok=True)
panel = args.scene == "panel"

mat = pc.IsotropicMaterial(1.0e4, 0.25)
supports = [pc.Clamp(0.0)]
if panel:
    L, N_ELEMENTS, COARSE = 600.0, 6, 4.0
    POINTS = np.array([[150.0, L, 2.0], [-150.0, L, 2.0]])  # A (loaded corner), B (far edge)
    C = np.array([[75.0, 100.0, 34.0]])  # top of the +x stringer
    patch = PANEL_PATCH
    sizes = args.sizes or "4,2"
else:
    L, N_ELEMENTS, COARSE = 1000.0, 10, 10.0
    POINTS = np.array([[0.0, L, 0.0], [40.0, L, 45.0]])  # A (centre), B (flange tip)
    C = None
    patch = IBEAM_CORNER_PATCH
    sizes = args.sizes or "10,5,3.3333333333"
loads = [pc.SurfaceTraction(L, patch, total_force=(0.0, 0.0, -100.0))]
nq = 3 if panel else 2

if args.reference_value or panel:
    ref = np.asarray(args.reference_value or (31.393, -5.315, 37.20))
    if ref.size != nq:
        parser.error(f"--reference-value: {nq} values for {args.scene}, got {ref.size}")
    ref_row = {"model": "3D solid (given)", "-u_z(A)": ref[0], "-u_z(B)": ref[1]}
    if panel:
        ref_row["s_yy(C)"] = ref[2]
else:
    t0 = time.perf_counter()
    model = pc.SolidModel(solid_section("ibeam", 5.0), y=(0.0, L), axial_size=10.0)
    sol = model.solve(supports, loads)
    ref = -sol.displacement(POINTS)[:, 2]
    ref_row = {"model": "3D solid (Q2)", "FE dofs": model.num_dofs, "-u_z(A)": ref[0], "-u_z(B)": ref[1],
               "solve s": time.perf_counter() - t0}
    del model, sol
    gc.collect()


def section(element: str, size: float) -> pc.CrossSection:
    if panel:
        return pc.CrossSection.from_shapes(PANEL_COMPONENTS, {"skin": mat, "stringers": mat}, element=element,
                                           mesh_size=size, footprints={"load": patch})
    return pc.CrossSection.i_section(*IBEAM_DIMENSIONS, mat, element=element, mesh_size=size,
                                     footprints={"load": patch})


def row(family: str, kin: str, sec: pc.CrossSection, label: str) -> dict:
    t0 = time.perf_counter()
    beam = pc.Beam(sec, kin, pc.AxialMesh.uniform(0.0, L, N_ELEMENTS, "B4"))
    # nonzeros of K without assembling it: B4 node pairs x 9 components x nnz of the section mass matrix
    S = beam.expansion.integrals(np.arange(sec.num_cells, dtype=np.int32)).S[0][0]
    pairs = N_ELEMENTS * 16 - (N_ELEMENTS - 1)
    nnz = int(pairs * 9 * S.nnz)
    r = {"family": family, "model": label, "cells": sec.num_cells, "M": beam.M, "FE dofs": beam.num_dofs,
         "nnz(K)": nnz}
    if nnz > args.max_nnz:
        r["note"] = "not solved (nnz)"
        return r
    K = beam.stiffness()
    t1 = time.perf_counter()
    sol = pc.BeamModel([beam], supports, loads).solve()
    t2 = time.perf_counter()
    u = -sol.displacement(POINTS)[:, 2]
    if panel:
        u = np.append(u, sol.stress(C)[0, 1])
    err = 100.0 * (u - ref) / np.abs(ref)
    r.update({"nnz(K)": int(K.nnz), "-u_z(A)": u[0], "err A %": err[0], "-u_z(B)": u[1], "err B %": err[1],
              "build s": t1 - t0, "solve s": t2 - t1,
              "<= 0.5 %": "yes" if np.all(np.abs(err[:2]) <= TARGET) else "no"})
    if panel:
        r.update({"s_yy(C)": u[2], "err C %": err[2]})
    print(f"  {label:10s} {beam.num_dofs:8d} dofs  err " + " ".join(f"{e:+.3f} %" for e in err) + f"  {t2 - t0:.1f} s",
          flush=True)
    return r


rows = []
for size in (float(v) for v in sizes.split(",")):
    rows.append(row("L9 (h)", "L9", section("L9", size), f"L9 h={size:.3g}"))
    gc.collect()
coarse = section("L4", COARSE)
for fam in ("LP", "HL"):
    for p in (int(v) for v in args.orders.split(",")):
        rows.append(row(f"{fam} (p)", f"{fam}{p}", coarse, f"{fam}{p}"))
        gc.collect()

cols = [("model", "model"), ("M", "M"), ("FE dofs", "FE dofs"), ("nnz(K)", "nnz(K)"),
        ("-u_z(A)", "-u_z(A)", ".5f"), ("err A %", "err A %", "+.3f"), ("-u_z(B)", "-u_z(B)", ".5f"),
        ("err B %", "err B %", "+.3f")]
if panel:
    cols += [("s_yy(C)", "s_yy(C)", ".3f"), ("err C %", "err C %", "+.3f")]
cols += [("build s", "build s", ".2f"), ("solve s", "solve s", ".2f"), ("<= 0.5 %", "<= 0.5 %"), ("note", "note")]
title = (f"{'S3' if panel else 'S2'} without PD, {N_ELEMENTS} B4: -u_z at A and B"
         f"{' and sigma_yy at C' if panel else ''} against the 3D solid")
table = format_table(rows + [ref_row], cols, title=title)
ok = [r for r in rows if r.get("<= 0.5 %") == "yes"]
best = min(ok, key=lambda r: r["FE dofs"]) if ok else None
answer = (f"fewest dofs within {TARGET} % at A and B: {best['model']} ({best['FE dofs']} dofs)" if best
          else f"no solved row is within {TARGET} % at A and B")
print(table)
print(answer)
stem = "section_p_panel" if panel else "section_p"
(out / f"bench_{stem}.txt").write_text(table + "\n" + answer + "\n")

try:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for i, fam in enumerate(dict.fromkeys(r["family"] for r in rows)):
        rs = [r for r in rows if r["family"] == fam and "err A %" in r]
        d = [r["FE dofs"] for r in rs]
        e = [max(abs(r["err A %"]), abs(r["err B %"])) for r in rs]
        ax.loglog(d, e, "o-", color=f"C{i}", label=fam)
        for r, di, ei in zip(rs, d, e):
            ax.annotate(r["model"].split()[-1] if fam.startswith("L9") else r["model"], (di, ei),
                        textcoords="offset points", xytext=(3, 3), fontsize=7)
    ax.axhline(TARGET, color="k", ls=":", lw=1, label=f"{TARGET} %")
    ax.set_xlabel("FE dofs")
    ax.set_ylabel("max(|err A|, |err B|) vs 3D solid [%]")
    ax.set_title(f"{'S3 panel' if panel else 'S2 I-beam'}: section h- vs p-refinement ({N_ELEMENTS} B4)",
                 fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / f"{stem}_pareto.png", dpi=90)
    print(f"wrote {out / f'bench_{stem}.txt'}, {out / f'{stem}_pareto.png'}")
except ImportError:
    print("matplotlib not installed: no PNG written")
