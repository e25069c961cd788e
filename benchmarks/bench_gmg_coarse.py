"""FE coarse spaces of the geometric multigrid, side by side on one coupled model.

Builds S2 (:func:`dolfinx_pdcuf.scene.builtin.ibeam_scene`) or S3 (``--scene panel``) once and
solves it by the route ``"condensed-gmg"`` with each FE coarse space of
:func:`dolfinx_pdcuf.coupling.multigrid.hybrid_prolongations` (``fe_coarse``, ``fe_coarse_step``):
``none`` (every FE dof on every level), ``TE1`` / ``TE2`` (Taylor terms at the section nodes),
``LP1`` (the linear Lagrange space of the section mesh), each at the first coarsening step, or
with ``@last`` at the last step of the PD hierarchy, or with ``@below`` on one more level below
it (the route's default is ``LP1@last``). Prints per variant the levels, the coarsest level's
dofs, the CG iterations, the PC set-up time (hierarchy, Galerkin products, PETSc set-up with
the coarse factorisation), the CG time, the peak memory of the solve (the kernel's high-water
mark, reset before each solve where Linux allows it; the model itself included) and u_z at A
and B against the first variant.

Run: .venv/bin/python benchmarks/bench_gmg_coarse.py [--scene ibeam|panel] [--dx 1] [--quick]
[--variants none,TE2,LP1,LP1@last,LP1@below] [--max-it 500] (``--quick``: dx = 2). A variant
whose CG does not converge within ``--max-it`` iterations is shown as ``> max-it``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from dolfinx_pdcuf.coupling.routes import solve_condensed_gmg
from dolfinx_pdcuf.errors import SingularSystemError
from dolfinx_pdcuf.progress import peak_memory_mb
from dolfinx_pdcuf.scene.builder import build
from dolfinx_pdcuf.scene.builtin import ibeam_scene, panel_scene

#: The PC set-up phases of the solve's times.
SETUP = ("mg_hierarchy", "mg_galerkin", "petsc_setup", "factor_setup")


def multigrid_options(variant: str) -> dict:
    """``multigrid`` options of a variant name: none, TE1, TE2, LP1, with @last or @below."""
    space, _, where = variant.partition("@")
    if space.lower() == "none":
        return {"fe_coarse": None}
    if where not in ("", "first", "last", "below"):
        raise SystemExit(f"variant {variant!r}: expected SPACE, SPACE@last or SPACE@below")
    return {"fe_coarse": space, "fe_coarse_step": {"": 0, "first": 0, "last": -1, "below": None}[where]}


def reset_peak() -> bool:
    """Reset the kernel's resident high-water mark of this process (Linux); False if not possible."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        return True
    except OSError:
        return False


def peak_gb() -> float:
    """The resident high-water mark (GB): VmHWM where readable, else the process's peak."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0 ** 2
    except OSError:
        pass
    return peak_memory_mb() / 1024.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", choices=("ibeam", "panel"), default="ibeam")
    ap.add_argument("--kinematics", default="L9")
    ap.add_argument("--dx", type=float, default=1.0)
    ap.add_argument("--quick", action="store_true", help="dx = 2")
    ap.add_argument("--variants", default="none,TE1,TE2,LP1,LP1@last,LP1@below")
    ap.add_argument("--max-it", type=int, default=500, help="CG iteration limit per variant")
    args = ap.parse_args()
    dx = 2.0 if args.quick else args.dx
    variants = args.variants.split(",")
    opts = {v: multigrid_options(v) for v in variants}
    factory = ibeam_scene if args.scene == "ibeam" else panel_scene
    t0 = time.perf_counter()
    case = factory(args.kinematics, dx=dx)
    model = build(case.scene)
    h = model.hybrid
    h.stiffness()
    print(f"{args.scene} {args.kinematics} dx = {dx:g}: built and assembled in {time.perf_counter() - t0:.1f} s, "
          f"{peak_gb():.1f} GB", flush=True)
    pts = [case.points["A"], case.points["B"]]
    rows, ref, dofs = [], None, h.dof_counts()
    for v in variants:
        resettable = reset_peak()
        try:
            sol = solve_condensed_gmg(h, petsc_options={"ksp_max_it": args.max_it}, multigrid=opts[v])
        except SingularSystemError as e:  # CG stopped at the iteration limit
            print(f"{v}: {str(e).splitlines()[0][:160]}", flush=True)
            rows.append({"variant": v, "failed": True, "peak": peak_gb() if resettable else float("nan")})
            continue
        t = sol.info.times
        levels = [n for k, n in sol.info.dofs.items() if k.startswith("mg_level")]
        u = np.asarray(sol.beam_solution().displacement(pts))[:, 2]
        ref = u if ref is None else ref
        dofs = sol.info.dofs
        rows.append({"variant": v, "failed": False, "levels": len(levels), "coarse": levels[-1],
                     "its": sol.info.solve.iterations, "setup": sum(t.get(k, 0.0) for k in SETUP),
                     "cg": t.get("solve", 0.0), "peak": peak_gb() if resettable else float("nan"),
                     "uA": u[0], "uB": u[1], "dev": float(np.abs(u / ref - 1.0).max()),
                     "sizes": " > ".join(str(n) for n in levels)})
        print(f"{v}: done ({rows[-1]['its']} iterations)", flush=True)
    print(f"\n{args.scene} {args.kinematics} dx = {dx:g}: condensed system {dofs.get('system', '?')} dofs, "
          f"FE dofs {dofs['fe']} ({dofs['fe_free']} unsupported)")
    head = (f"{'FE coarse space':16s}{'levels':>7s}{'coarse dofs':>12s}{'CG its':>8s}{'set-up s':>10s}"
            f"{'CG s':>8s}{'peak GB':>9s}{'-u_z(A)':>10s}{'-u_z(B)':>10s}{'rel. dev.':>10s}")
    print(head)
    for r in rows:
        if r["failed"]:
            print(f"{r['variant']:16s}{'':>7s}{'':>12s}{'> ' + str(args.max_it):>8s}")
            continue
        print(f"{r['variant']:16s}{r['levels']:7d}{r['coarse']:12d}{r['its']:8d}{r['setup']:10.2f}{r['cg']:8.2f}"
              f"{r['peak']:9.2f}{-r['uA']:10.5f}{-r['uB']:10.5f}{r['dev']:10.1e}")
    print("\nlevel sizes (PD + FE dofs):")
    for r in rows:
        if not r["failed"]:
            print(f"  {r['variant']:14s} {r['sizes']}")
    print(f"\npeak memory of the process: {peak_memory_mb() / 1024:.1f} GB")


if __name__ == "__main__":
    main()
