"""Condensed coupled solve: CG + GAMG against CG + geometric multigrid (issue 5).

Builds S2 (BENCHMARKS.md, :func:`dolfinx_pdcuf.scenes.ibeam_scene`: PD cap and arm in the
10 mm walls, m = 3) or S3 (``--scene panel``, 4 mm skin) and solves the condensed system
``Z^T K Z v = Z^T F`` with both preconditioners. Each route runs in its own child process
(same scene, built from scratch), so the peak memory reported is that route's own
(:func:`dolfinx_pdcuf.progress.peak_memory_mb`, build included). Prints the time of every
phase, the CG iterations, the peak memory and the GAMG / GMG ratios, and checks that both
give the same displacement at the scene's points A and B (relative 1e-6).

Run: .venv/bin/python benchmarks/bench_gmg.py [--kinematics TE4] [--dx 1] [--scene ibeam|panel] [--quick]
(``--quick``: dx = 2).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time

import numpy as np

from dolfinx_pdcuf.multigrid import solve_condensed_gmg
from dolfinx_pdcuf.progress import peak_memory_mb
from dolfinx_pdcuf.scene import build
from dolfinx_pdcuf.scenes import ibeam_scene, panel_scene

#: The GAMG options of SceneModel.solve(route="condensed-gamg").
GAMG = {"ksp_type": "cg", "pc_type": "gamg", "pc_gamg_threshold": 0.01, "ksp_rtol": 1e-12}
#: Phases printed, in order: (label, keys of the solve's times summed).
PHASES = [
    ("build (section, FE, PD, ties)", ("build",)),
    ("assemble K", ("assemble",)),
    ("condensation Z^T K Z", ("system",)),
    ("PC set-up", ("near_nullspace", "mg_hierarchy", "mg_galerkin", "petsc_setup", "factor_setup")),
    ("  of which hierarchy + Galerkin", ("mg_hierarchy", "mg_galerkin")),
    ("CG iterations", ("solve",)),
    ("recover U, lambda", ("recover",)),
    ("total", ("build", "assemble", "system", "near_nullspace", "mg_hierarchy", "mg_galerkin", "petsc_setup",
               "factor_setup", "solve", "recover")),
]


def run_route(route: str, scene: str, kinematics: str, dx: float) -> dict:
    """Build the scene and solve it by one route; times per phase, iterations, memory, A/B displacements."""
    factory = ibeam_scene if scene == "ibeam" else panel_scene
    t0 = time.perf_counter()
    case = factory(kinematics, dx=dx)
    model = build(case.scene)
    h = model.hybrid
    t1 = time.perf_counter()
    h.stiffness()
    t2 = time.perf_counter()
    sol = h.solve_condensed(petsc_options=GAMG) if route == "gamg" else solve_condensed_gmg(h)
    times = {k: float(v) for k, v in sol.info.times.items()}
    times.update(build=t1 - t0, assemble=t2 - t1)
    pts = [case.points["A"], case.points["B"]]
    return {"route": route, "times": times, "iterations": sol.info.solve.iterations,
            "peak_mb": peak_memory_mb(), "dofs": {k: int(v) for k, v in sol.info.dofs.items()},
            "u_AB": np.asarray(sol.beam_solution().displacement(pts)).tolist(),
            "residual": sol.info.residual_equilibrium}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", choices=("ibeam", "panel"), default="ibeam")
    ap.add_argument("--kinematics", default="TE4")
    ap.add_argument("--dx", type=float, default=1.0)
    ap.add_argument("--quick", action="store_true", help="dx = 2")
    ap.add_argument("--routes", default="gamg,gmg", help="comma-separated subset of gamg,gmg")
    ap.add_argument("--route", help=argparse.SUPPRESS)  # child process: run one route, print JSON
    args = ap.parse_args()
    dx = 2.0 if args.quick else args.dx
    if args.route:
        print("RESULT " + json.dumps(run_route(args.route, args.scene, args.kinematics, dx)), flush=True)
        return
    res = {}
    for route in args.routes.split(","):
        cmd = [sys.executable, __file__, "--route", route, "--scene", args.scene, "--kinematics", args.kinematics,
               "--dx", str(dx)]
        out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
        res[route] = json.loads(next(ln for ln in out.splitlines() if ln.startswith("RESULT "))[7:])
    first = next(iter(res.values()))
    d = first["dofs"]
    print(f"{args.scene} {args.kinematics} dx = {dx:g}: PD dofs {sum(v for k, v in d.items() if k.startswith('pd:'))}, "
          f"FE dofs {d['fe']}, condensed system {d['system']}")
    levels = [v for k, v in res.get("gmg", first)["dofs"].items() if k.startswith("mg_level")]
    if levels:
        print(f"GMG levels (dofs): {' > '.join(map(str, levels))}")
    names = list(res)
    print(f"{'phase (s)':32s}" + "".join(f"{n:>10s}" for n in names) + ("   gamg/gmg" if len(names) == 2 else ""))
    for label, keys in PHASES:
        vals = [sum(r["times"].get(k, 0.0) for k in keys) for r in res.values()]
        ratio = f"{vals[0] / vals[1]:11.1f}" if len(vals) == 2 and vals[1] > 0 else ""
        print(f"{label:32s}" + "".join(f"{v:10.2f}" for v in vals) + ratio)
    print(f"{'CG iterations':32s}" + "".join(f"{r['iterations']:10d}" for r in res.values()))
    print(f"{'peak memory (MB)':32s}" + "".join(f"{r['peak_mb']:10.0f}" for r in res.values()))
    print(f"{'residual |KU + B^T l - F|/|F|':32s}" + "".join(f"{r['residual']:10.1e}" for r in res.values()))
    for r in res.values():
        print(f"{r['route']}: u(A) = {r['u_AB'][0]}, u(B) = {r['u_AB'][1]}")
    if len(res) == 2:
        a, b = (np.asarray(r["u_AB"]) for r in res.values())
        diff = float(np.abs(a - b).max() / np.abs(b).max())
        print(f"max |u_gamg - u_gmg| / |u|_max at A, B: {diff:.2e}")
        if diff > 1e-6:
            raise SystemExit(f"GAMG and GMG disagree at A/B by {diff:.2e} > 1e-6")


if __name__ == "__main__":
    main()
