"""Full-size thin-walled coupled models by every solver, beside the 3D solid.

Builds S2 (docs/scenes.md, :func:`dolfinx_pdcuf.scene.builtin.ibeam_scene`: PD cap and arm in the
10 mm walls, m = 3) or S3 (``--scene panel``, 4 mm skin) and solves it end to end by each
route: ``kkt`` (the saddle-point system, MUMPS LU), ``gamg`` (condensed ``Z^T K Z v = Z^T F``,
CG + GAMG) and ``gmg`` (condensed, CG + the geometric multigrid of
:mod:`dolfinx_pdcuf.coupling.multigrid`); ``solid`` adds the 3D solid (Q2 hexahedra, no PD zones: the
continuum they approximate) on two meshes, one about as accurate at A and B as the L9 models
and one converged. Each route runs in its own child process (same scene, built from scratch),
so the peak memory reported is that route's own (:func:`dolfinx_pdcuf.progress.peak_memory_mb`,
build included). Prints the time of every phase, the CG iterations, the peak memory, the
ratios to the first route, the displacements at A and B with their error against the
converged solid, and checks that all coupled routes agree at A and B (relative 1e-6).

Run: .venv/bin/python benchmarks/bench_gmg.py [--kinematics L9] [--dx 1] [--scene ibeam|panel]
[--routes kkt,gmg,solid] [--quick] (``--quick``: dx = 2). GAMG is slow on thin walls (S2 L9 at
dx = 1: 921 iterations, 11 min): it runs only when named in ``--routes``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time

import numpy as np

from dolfinx_pdcuf.coupling.routes import solve_condensed_gmg
from dolfinx_pdcuf.progress import peak_memory_mb
from dolfinx_pdcuf.scene.builder import build
from dolfinx_pdcuf.scene.builtin import ibeam_scene, panel_scene, solid_section

#: The GAMG options of SceneModel.solve(route="condensed-gamg").
GAMG = {"ksp_type": "cg", "pc_type": "gamg", "pc_gamg_threshold": 0.01, "ksp_rtol": 1e-12}
#: Phases printed, in order: (label, keys of the solve's times summed).
PHASES = [
    ("build (section, FE, PD, ties)", ("build",)),
    ("assemble K", ("assemble",)),
    ("system: KKT matrix or Z^T K Z", ("system",)),
    ("PC set-up", ("near_nullspace", "mg_hierarchy", "mg_galerkin", "petsc_setup", "factor_setup")),
    ("  of which hierarchy + Galerkin", ("mg_hierarchy", "mg_galerkin")),
    ("CG iterations", ("solve",)),
    ("recover U, lambda", ("recover",)),
    ("total", ("build", "assemble", "system", "near_nullspace", "mg_hierarchy", "mg_galerkin", "petsc_setup",
               "factor_setup", "solve", "recover")),
]


#: 3D solid meshes (section mesh size, axial layer size) per scene: one about as accurate
#: at A and B as the L9 beam, one converged (dolfinx_pdcuf/solid.py, recommended meshes).
SOLID_MESHES = {"ibeam": {"solid (coarse)": (10.0, 20.0), "solid (converged)": (5.0, 10.0)},
                "panel": {"solid (coarse)": (4.0, 10.0), "solid (converged)": (2.0, 10.0)}}


def run_solid(scene: str, kinematics: str, dx: float) -> dict:
    """The 3D solid of the scene on each of SOLID_MESHES: dofs, times, memory, A/B displacements."""
    from dolfinx_pdcuf.studies.sweep import solid_reference

    factory = ibeam_scene if scene == "ibeam" else panel_scene
    case = factory(kinematics, dx=dx, with_pd=False)
    out = {}
    for name, (h, a) in SOLID_MESHES[scene].items():
        t0 = time.perf_counter()
        sol = solid_reference(case, solid_section(scene, h), axial_size=a)
        t1 = time.perf_counter()
        out[name] = {"route": name, "times": {"solid": t1 - t0}, "iterations": 0, "peak_mb": peak_memory_mb(),
                     "dofs": {"solid": int(sol.model.num_dofs)},
                     "u_AB": np.asarray(sol.displacement([case.points["A"], case.points["B"]])).tolist(),
                     "residual": float("nan")}
    return out


def run_route(route: str, scene: str, kinematics: str, dx: float) -> dict:
    """Build the scene and solve it by one route; times per phase, iterations, memory, A/B displacements."""
    if route == "solid":
        return run_solid(scene, kinematics, dx)
    factory = ibeam_scene if scene == "ibeam" else panel_scene
    t0 = time.perf_counter()
    case = factory(kinematics, dx=dx)
    model = build(case.scene)
    h = model.hybrid
    t1 = time.perf_counter()
    h.stiffness()
    t2 = time.perf_counter()
    if route == "kkt":
        sol = h.solve_kkt()
    elif route == "gamg":
        sol = h.solve_condensed(petsc_options=GAMG)
    else:
        sol = solve_condensed_gmg(h)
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
    ap.add_argument("--kinematics", default="L9")
    ap.add_argument("--dx", type=float, default=1.0)
    ap.add_argument("--quick", action="store_true", help="dx = 2")
    ap.add_argument("--routes", default="kkt,gmg,solid", help="comma-separated subset of kkt,gamg,gmg,solid")
    ap.add_argument("--route", help=argparse.SUPPRESS)  # child process: run one route, print JSON
    args = ap.parse_args()
    dx = 2.0 if args.quick else args.dx
    if args.route:
        print("RESULT " + json.dumps(run_route(args.route, args.scene, args.kinematics, dx)), flush=True)
        return
    res: dict[str, dict] = {}
    for route in args.routes.split(","):
        if route not in ("kkt", "gamg", "gmg", "solid"):
            raise SystemExit(f"unknown route {route!r}; expected kkt, gamg, gmg or solid")
        cmd = [sys.executable, __file__, "--route", route, "--scene", args.scene, "--kinematics", args.kinematics,
               "--dx", str(dx)]
        out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
        r = json.loads(next(ln for ln in out.splitlines() if ln.startswith("RESULT "))[7:])
        res.update(r if route == "solid" else {route: r})
        print(f"{route}: done", flush=True)
    coupled = {k: v for k, v in res.items() if not k.startswith("solid")}
    if coupled:
        d = next(iter(coupled.values()))["dofs"]
        print(f"\n{args.scene} {args.kinematics} dx = {dx:g}: PD dofs "
              f"{sum(v for k, v in d.items() if k.startswith('pd:'))}, FE dofs {d['fe']}, multipliers "
              f"{d.get('multipliers', 0)}")
        for k, v in coupled.items():
            levels = [str(n) for key, n in v["dofs"].items() if key.startswith("mg_level")]
            print(f"  {k}: system {v['dofs']['system']} dofs"
                  + (f" (GMG levels {' > '.join(levels)})" if levels else ""))
    names = list(res)
    w = max(12, max(len(n) for n in names) + 1)
    print(f"\n{'phase (s)':32s}" + "".join(f"{n:>{w}s}" for n in names))
    for label, keys in PHASES + [("3D solid (mesh, set-up, solve)", ("solid",))]:
        vals = [sum(r["times"].get(k, 0.0) for k in keys) for r in res.values()]
        if label == "total":
            vals = [v + r["times"].get("solid", 0.0) for v, r in zip(vals, res.values())]
        print(f"{label:32s}" + "".join(f"{v:{w}.2f}" for v in vals))
    print(f"{'CG iterations':32s}" + "".join(f"{r['iterations']:{w}d}" for r in res.values()))
    print(f"{'peak memory (GB)':32s}" + "".join(f"{r['peak_mb'] / 1024:{w}.1f}" for r in res.values()))
    print(f"{'residual |KU + B^T l - F|/|F|':32s}" + "".join(f"{r['residual']:{w}.1e}" for r in res.values()))
    ref = res.get("solid (converged)")
    print()
    for name, r in res.items():
        uA, uB = -r["u_AB"][0][2], -r["u_AB"][1][2]
        err = ""
        if ref is not None:
            rA, rB = -ref["u_AB"][0][2], -ref["u_AB"][1][2]
            err = f"   vs converged solid {100 * (uA / rA - 1):+.2f} % / {100 * (uB / rB - 1):+.2f} %"
        size = r["dofs"].get("system", r["dofs"].get("solid"))
        print(f"{name:>18s}: -u_z(A) = {uA:.5f}, -u_z(B) = {uB:.5f}  ({size} dofs){err}")
    if len(coupled) > 1:
        first = np.asarray(next(iter(coupled.values()))["u_AB"])
        diff = max(float(np.abs(np.asarray(r["u_AB"]) - first).max() / np.abs(first).max()) for r in coupled.values())
        print(f"coupled routes agree at A and B to {diff:.1e}")
        if diff > 1e-6:
            raise SystemExit(f"the coupled routes disagree at A/B by {diff:.2e} > 1e-6")


if __name__ == "__main__":
    main()
