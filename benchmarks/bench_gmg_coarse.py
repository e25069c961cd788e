"""Variants of the geometric multigrid (FE coarse space, smoothing), side by side on one coupled model.

Builds S2 (:func:`dolfinx_pdcuf.scene.builtin.ibeam_scene`) or S3 (``--scene panel``) once and
solves it by the route ``"condensed-gmg"`` with each variant. A variant names an FE coarse space
of :func:`dolfinx_pdcuf.coupling.multigrid.hybrid_prolongations` (``fe_coarse``, ``fe_coarse_step``):
``none`` (every FE dof on every level), ``TE1`` / ``TE2`` (Taylor terms at the section nodes),
``LP1`` (the linear Lagrange space of the section mesh), each at the first coarsening step, or
with ``@last`` at the last step of the PD hierarchy, or with ``@below`` on one more level below
it (the route's default is ``LP1@last``); and optionally, after ``/``, the smoother's sweeps on
the finest level and on the coarser ones (the multigrid option ``smoothing``; default ``2,2``):
``LP1@last/1,3``. Prints per variant the levels, the coarsest level's
dofs, the CG iterations, the PC set-up time (hierarchy, Galerkin products, PETSc set-up with
the coarse factorisation), the CG time, the time of one CG iteration in SpMV-equivalents (the
median of 20 products with the assembled K^PD, measured in the same process before the
solves), the peak memory of the solve (the kernel's high-water mark, reset before each solve
where Linux allows it; the model itself included) and u_z at A and B against the first variant.
``--rounds N`` solves every variant N times (in turn, the order reversed every other round) and
prints the fastest time of each.

Run: .venv/bin/python benchmarks/bench_gmg_coarse.py [--scene ibeam|panel] [--dx 1] [--quick]
[--variants none,TE2,LP1,LP1@last,LP1@below] [--max-it 500] [--rounds 1] (``--quick``: dx = 2).
A variant whose CG does not converge within ``--max-it`` iterations is shown as ``> max-it``.
For the smoothing: ``--variants LP1@last,LP1@last/1,3,LP1@last/2,3 --rounds 2`` (the commas
inside a variant's sweeps are read as such).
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
    """``multigrid`` options of a variant name: none, TE1, TE2, LP1, with @last or @below, then /FINEST,COARSER."""
    name, _, sweeps = variant.partition("/")
    space, _, where = name.partition("@")
    if sweeps:
        try:
            smoothing = {"smoothing": tuple(int(k) for k in sweeps.split(","))}
        except ValueError:
            raise SystemExit(f"variant {variant!r}: the sweeps after '/' are two integers, e.g. LP1@last/1,3") from None
    else:
        smoothing = {}
    if space.lower() == "none":
        return {"fe_coarse": None, **smoothing}
    if where not in ("", "first", "last", "below"):
        raise SystemExit(f"variant {variant!r}: expected SPACE, SPACE@last or SPACE@below")
    return {"fe_coarse": space, "fe_coarse_step": {"": 0, "first": 0, "last": -1, "below": None}[where], **smoothing}


def split_variants(text: str) -> list[str]:
    """The variants of ``--variants``: split at the commas, the one inside a variant's sweeps kept."""
    out: list[str] = []
    for item in text.split(","):
        if out and "/" in out[-1] and out[-1].count(",") == 0 and item.isdigit():
            out[-1] += "," + item
        else:
            out.append(item)
    return out


def spmv_pd(h) -> float:
    """Median time (s) of 20 MatMult of the assembled K^PD (the PD blocks' rows and columns of K)."""
    from bench_scale import median_mult  # the same measurement as the scaling benchmark's

    from dolfinx_pdcuf.solvers import petsc_matrix

    n_pd = h.fe_offset
    K = petsc_matrix(h.stiffness()[:n_pd, :n_pd])
    t = median_mult(K, h.comm)
    K.destroy()
    return t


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
    ap.add_argument("--rounds", type=int, default=1, help="solves of every variant (the fastest times printed)")
    args = ap.parse_args()
    dx = 2.0 if args.quick else args.dx
    variants = split_variants(args.variants)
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
    t_spmv = spmv_pd(h)
    print(f"SpMV of K^PD (median of 20): {1e3 * t_spmv:.1f} ms", flush=True)
    results: dict[str, dict] = {}
    dofs = h.dof_counts()
    for k in range(args.rounds):
        for v in (variants if k % 2 == 0 else variants[::-1]):
            if results.get(v, {}).get("failed"):
                continue
            resettable = reset_peak()
            try:
                sol = solve_condensed_gmg(h, petsc_options={"ksp_max_it": args.max_it}, multigrid=opts[v])
            except SingularSystemError as e:  # CG stopped at the iteration limit
                print(f"{v}: {str(e).splitlines()[0][:160]}", flush=True)
                results[v] = {"variant": v, "failed": True, "peak": peak_gb() if resettable else float("nan")}
                continue
            t = sol.info.times
            levels = [n for key, n in sol.info.dofs.items() if key.startswith("mg_level")]
            u = np.asarray(sol.beam_solution().displacement(pts))[:, 2]
            dofs = sol.info.dofs
            setup, cg = sum(t.get(key, 0.0) for key in SETUP), t.get("solve", 0.0)
            r = results.setdefault(v, {"variant": v, "failed": False, "levels": len(levels), "coarse": levels[-1],
                                       "its": sol.info.solve.iterations, "setup": setup, "cg": cg, "peak": 0.0,
                                       "u": u, "sizes": " > ".join(str(n) for n in levels)})
            r["setup"], r["cg"] = min(r["setup"], setup), min(r["cg"], cg)
            r["peak"] = max(r["peak"], peak_gb()) if resettable else float("nan")
            print(f"{v}: round {k + 1} done ({sol.info.solve.iterations} iterations, CG {cg:.2f} s)", flush=True)
    rows = [results[v] for v in variants]
    ref = next((r["u"] for r in rows if not r["failed"]), None)
    print(f"\n{args.scene} {args.kinematics} dx = {dx:g}: condensed system {dofs.get('system', '?')} dofs, "
          f"FE dofs {dofs['fe']} ({dofs['fe_free']} unsupported)"
          + (f"; the fastest of {args.rounds} solves" if args.rounds > 1 else ""))
    head = (f"{'variant':16s}{'levels':>7s}{'coarse dofs':>12s}{'CG its':>8s}{'set-up s':>10s}"
            f"{'CG s':>8s}{'it, SpMV':>9s}{'peak GB':>9s}{'-u_z(A)':>10s}{'-u_z(B)':>10s}{'rel. dev.':>10s}")
    print(head)
    for r in rows:
        if r["failed"]:
            print(f"{r['variant']:16s}{'':>7s}{'':>12s}{'> ' + str(args.max_it):>8s}")
            continue
        dev = float(np.abs(r["u"] / ref - 1.0).max())
        print(f"{r['variant']:16s}{r['levels']:7d}{r['coarse']:12d}{r['its']:8d}{r['setup']:10.2f}{r['cg']:8.2f}"
              f"{r['cg'] / r['its'] / t_spmv:9.1f}{r['peak']:9.2f}{-r['u'][0]:10.5f}{-r['u'][1]:10.5f}{dev:10.1e}")
    print("\nlevel sizes (PD + FE dofs):")
    for r in rows:
        if not r["failed"]:
            print(f"  {r['variant']:14s} {r['sizes']}")
    print(f"\npeak memory of the process: {peak_memory_mb() / 1024:.1f} GB")


if __name__ == "__main__":
    main()
