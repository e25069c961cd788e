"""Adaptive kinematics along the beam (dolfinx_pdcuf.studies.adapt) on S2 and S3 against the 3D solid.

For each scene the adaptive loop runs once at the smallest tolerance; the loop stops at the
first model whose estimate is within the tolerance, so the runs for the larger tolerances
are prefixes of that history (their model, dofs and loop time are read off it). Beside it,
uniform models of the same scene, measured in the same run, and the cheapest one that meets
each tolerance against the solid. Reference values: the 3D solids of docs/results.md (S2:
292,455-dof Q2 solid, -u_z(A) = 0.93179, -u_z(B) = 1.35206; S3: 658,845-dof Q2 solid,
-u_z(A) = 31.393, -u_z(B) = -5.315, sigma_yy(C) = 37.20). PD-free variants (with_pd=False):
the solids have no PD zone either.

Run: OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_adapt.py [--scene ibeam|panel|all] [--le-mesh-size H]
(one BLAS thread: on a shared machine OpenBLAS threads make the many small dense least-squares fits
of the support check 70 times slower).
"""

from __future__ import annotations

import argparse
import functools
import time

import dolfinx_pdcuf  # noqa: F401  (mpi4py before petsc4py)
from dolfinx_pdcuf.progress import format_table, peak_memory_mb
from dolfinx_pdcuf.scene.builtin import ibeam_scene, panel_scene
from dolfinx_pdcuf.studies.adapt import adapt_kinematics
from dolfinx_pdcuf.studies.rows import add_errors, run_row

TOLERANCES = (0.02, 0.01, 0.005)
SOLID = {"ibeam": {"-u_z(A)": 0.93179, "-u_z(B)": 1.35206},
         "panel": {"-u_z(A)": 31.393, "-u_z(B)": -5.315, "sigma_yy(C)": 37.20}}
#: S3: TE orders above 5 are numerically dependent on the open section (docs/results.md), so its
#: ladders stop at TE4 below L9 (the command line's default) or go from TE2 to L9 at once; 12 B4
#: elements (sigma_yy at C converges with the axial mesh: 6 elements are -3.1 % off the solid).
SETUPS = {"ibeam": dict(factory=functools.partial(ibeam_scene, with_pd=False),
                        ladders=(("TE2", "TE4", "TE8", "TE14", "L9"),), uniform=("TE4", "TE8", "TE14", "L9")),
          "panel": dict(factory=functools.partial(panel_scene, with_pd=False, n_elements=12),
                        ladders=(("TE2", "TE4", "L9"), ("TE2", "L9")), uniform=("TE2", "TE4", "L9"))}


def run(scene: str, le_mesh_size: float | None) -> None:
    s = SETUPS[scene]
    factory = s["factory"] if le_mesh_size is None else functools.partial(s["factory"], le_mesh_size=le_mesh_size)
    ref = SOLID[scene]
    rows = [run_row(functools.partial(factory, kinematics=k), label=k) for k in s["uniform"]]
    add_errors(rows, ref)
    print(format_table(rows, [("label", "uniform"), ("fe_dofs", "FE dofs", "d"),
                              *[(f"errors.{k}", f"err {k} %", lambda v: f"{100 * v:+.3g}") for k in ref],
                              ("time_total", "time s", ".3g")], title=f"{scene}: uniform models against the solid"))
    for ladder in s["ladders"]:
        adaptive(scene, factory, ladder, ref, rows)
    print(f"peak RSS so far {peak_memory_mb():.0f} MB")


def adaptive(scene: str, factory, ladder: tuple[str, ...], ref: dict[str, float], rows: list) -> None:
    t0 = time.perf_counter()
    res = adapt_kinematics(factory, min(TOLERANCES), ladder=ladder, reference=ref, max_iterations=40,
                           progress=lambda st: print(f"  it {st.iteration}: {st.kinematics}, {st.fe_dofs} dofs, "
                                                     f"estimate {st.estimate}, true {st.true_error}", flush=True))
    print(f"{scene}, ladder {' -> '.join(ladder)}: loop {time.perf_counter() - t0:.1f} s")
    print(res.table())
    out = []
    for tol in TOLERANCES:
        k = next((i for i, st in enumerate(res.steps) if st.estimate is not None and st.estimate <= tol), None)
        cheapest = min((r for r in rows if r["error"] <= tol), key=lambda r: r["fe_dofs"], default=None)
        rec = {"tol": 100 * tol, "cheapest": cheapest["label"] if cheapest else "none",
               "c_dofs": cheapest["fe_dofs"] if cheapest else None,
               "c_time": cheapest["time_total"] if cheapest else None}
        if k is None:  # the loop ended without an estimate within tol: its last model, marked so
            st = res.final
            rec.update(model=f"{st.kinematics} (not confirmed: {'ladder ended' if st.estimate is None else 'stopped'})",
                       dofs=st.fe_dofs, it=len(res.steps), loop=res.time_total, model_s=st.time_model,
                       **{f"e.{q}": 100 * v for q, v in st.true_errors.items()})
        else:
            st = res.steps[k]
            rec.update(model=st.kinematics, dofs=st.fe_dofs, est=100 * st.estimate, it=k + 1,
                       loop=sum(x.time for x in res.steps[:k + 1]), model_s=st.time_model,
                       **{f"e.{q}": 100 * v for q, v in st.true_errors.items()})
        out.append(rec)
    print(format_table(out, [("tol", "tol %", "g"), ("model", "adaptive model"), ("dofs", "FE dofs", "d"),
                             ("est", "estimate %", ".3g"), *[(f"e.{q}", f"err {q} %", "+.3g") for q in ref],
                             ("it", "iterations", "d"), ("loop", "loop s", ".3g"), ("model_s", "model s", ".3g"),
                             ("cheapest", "cheapest uniform"), ("c_dofs", "its dofs", "d"),
                             ("c_time", "its time s", ".3g")],
                       title=f"{scene}, ladder {' -> '.join(ladder)}: adaptive against uniform"))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scene", choices=("ibeam", "panel", "all"), default="all")
    p.add_argument("--le-mesh-size", type=float, default=None, help="section mesh size (default: the scene's)")
    a = p.parse_args()
    for scene in (("ibeam", "panel") if a.scene == "all" else (a.scene,)):
        run(scene, a.le_mesh_size)


if __name__ == "__main__":
    main()
