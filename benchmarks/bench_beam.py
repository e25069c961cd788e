"""Beam assembly vs solve cost: S2 I-section, TE14 and a fine L9 mesh.

Prints, per model: dofs, time of the section integrals (dolfinx forms), of the Kronecker
assembly, of loads/supports, of the PETSc solve, the ratio assembly/solve and dofs/s.
Ratios measured side by side in one run; absolute times depend on the machine.

Run: .venv/bin/python benchmarks/bench_beam.py
"""

from __future__ import annotations

import resource
import time

import dolfinx_pdcuf as pc


def run(kin: str, section: pc.CrossSection) -> dict:
    t0 = time.perf_counter()
    beam = pc.Beam(section, kin, pc.AxialMesh.uniform(0.0, 1000.0, 10, "B4"))
    t1 = time.perf_counter()
    for k in range(len(beam.segments)):
        cells = beam.segment_cells(k)
        for ci in range(len(section.components)):
            beam.expansion.integrals(cells[section.cell_component[cells] == ci])
    t2 = time.perf_counter()
    K = beam.stiffness()
    t3 = time.perf_counter()
    model = pc.BeamModel([beam], [pc.Clamp(0.0)],
                         [pc.SurfaceTraction(1000.0, pc.Rect(30, 40, 40, 50), total_force=(0, 0, -100.0))])
    sol = model.solve()
    t4 = time.perf_counter()
    solve = sol.info.times["factor_setup"] + sol.info.times["solve"]
    return {"model": kin, "section cells": section.num_cells, "dofs": beam.num_dofs, "nnz": K.nnz,
            "expansion": t1 - t0, "section integrals": t2 - t1, "kron assembly": t3 - t2,
            "solve": solve, "total": t4 - t0, "uz_B": -sol.displacement([[40, 1000, 45]])[0, 2]}


def main() -> None:
    mat = pc.IsotropicMaterial(1e4, 0.25)
    te_sec = pc.CrossSection.i_section(100, 80, 10, 10, mat, element="L3", mesh_size=10.0)
    rows = [run("TE8", te_sec), run("TE14", te_sec)]
    for h in (5.0, 2.5):
        rows.append(run("L9", pc.CrossSection.i_section(100, 80, 10, 10, mat, element="L9", mesh_size=h)))
    rows[-1]["model"] += " fine"
    print(f"{'model':>8} {'cells':>6} {'dofs':>7} {'nnz':>10} {'F,forms s':>8} {'S s':>7} {'kron s':>7} "
          f"{'solve s':>8} {'total s':>8} {'kron/solve':>10} {'dofs/s':>9} {'-uz(B)':>8}")
    for r in rows:
        print(f"{r['model']:>8} {r['section cells']:6d} {r['dofs']:7d} {r['nnz']:10d} {r['expansion']:8.3f} "
              f"{r['section integrals']:7.3f} {r['kron assembly']:7.3f} {r['solve']:8.3f} {r['total']:8.3f} "
              f"{r['kron assembly'] / r['solve']:10.2f} {r['dofs'] / r['total']:9.0f} {r['uz_B']:8.4f}")
    print(f"peak RSS {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB")


if __name__ == "__main__":
    main()
