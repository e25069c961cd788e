"""Scaling of the distributed coupled model: 1 against 2 MPI ranks, growth with the PD zone, a projection.

Three parts, each run in child processes so that every run's peak memory
(:func:`dolfinx_pdcuf.progress.peak_memory_mb`, build included) is its own:

1. S2 L9-PD (:func:`dolfinx_pdcuf.scene.builtin.ibeam_scene`, dx = 1; ``--quick``: dx = 2) end to
   end, from the build to -u_z at A and B, by the route ``"condensed-gmg"`` on 1 and on 2 ranks
   (``mpiexec -n N``, ``build(scene, MPI.COMM_WORLD)``: the system distributed by rows, the
   solution gathered). Prints every phase (the slowest rank's time) on 1 and 2 ranks, the
   speed-up, and each phase in SpMV-equivalents on 1 rank: in products with the assembled K^PD
   (the PD blocks' rows and columns of K), the unit the targets are stated in. The SpMV is
   measured in the same child after the solve and after the peak memory is read: the median of
   20 MatMult of K^PD and of K (``system().K_local`` rows, assembled whole again for this, as
   the CG route never holds K whole; as PETSc AIJ matrices,
   :func:`~dolfinx_pdcuf.coupling.system.petsc_from_rows`). Also: CG
   iterations, time of a CG iteration in SpMV-equivalents, peak memory per rank, the ghost
   particles per rank (the columns of a rank's rows of K^PD it does not own), the relative
   difference at A/B between 1 and 2 ranks, and the load average of the machine before and
   after.
2. Growth: the quick S2 (dx = 2) and the same scene with both PD zones 2x and 4x longer along
   y (the zones centred on y = 500; the beam's element ends, every 100 mm, sit on the zone
   ends), 1 rank: time and peak memory of each phase group per PD dof, relative to the base
   (1.00 everywhere for O(N) growth); each case runs :data:`GROWTH_REPEATS` times, the fastest
   time of each phase printed.
3. A projection on paper (no run): from the per-particle costs measured on 1 rank (the
   marginal costs of part 2, which leave the fixed FE share out, when part 2 ran; else the
   averages of part 1) and the ghost layer of a slab partition (one horizon, delta = 3 dx, deep on each cut face), the
   time of a 10-million-particle cube-like zone (m = 3) on 16, 64 and 256 ranks, the ghost/owned
   ratio per rank, and the rank count above which a slab has more than half as many ghosts as
   owned particles. It uses parts 1 (the iteration count) and 2 when they ran in the same
   invocation; alone it needs ``--costs FILE`` (the JSON a previous run saved with
   ``--save FILE``).

Part 1 runs :data:`PART1_REPEATS` rounds (``--repeats``; the rank counts interleaved, the order
reversed every other round), prints each phase's median and the speed-ups of each round's runs,
and that twice by default (``--memory both``): with glibc's default allocator and with freed
memory kept by the process (``GLIBC_TUNABLES``, :data:`KEEP_MEMORY`), the two side by side. After
it, :func:`first_touch` measures how fast the machine gives memory new to a process, to one
process and to two at once. glibc gives every freed block above its mmap threshold (at most 32 MB) back to the system,
so each large temporary of the assembly and the condensation is page-faulted in afresh; on this
virtual machine first-touched memory costs 1.2 - 4 s per GB (the probe's readings on different days).

``--smoothing 1,3``: every run with the multigrid option ``smoothing=(1, 3)`` (one Chebyshev sweep on
the finest level, three on the coarser ones) instead of the route's default (2, 2).

Run: .venv/bin/python benchmarks/bench_scale.py [--quick] [--parts 1,2,3] [--ranks 1,2]
[--repeats 5] [--memory default|kept|both] [--smoothing F,C] [--save results.json] (measured: the full S2 peaks at
1.1 GB on 1 rank and 0.75 GB per rank on 2, about 5 minutes for the three parts; run nothing else
heavy beside it). mpiexec is taken from the folder of ``sys.executable``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

#: Runs of each growth case in part 2 (interleaved, the order reversed every other round; the
#: fastest per phase is printed): on a virtual machine the time of first-touched memory varies
#: by 2x from run to run, and a process that starts right after another has exited often finds
#: its memory quicker, more so after a larger one.
GROWTH_REPEATS = 3
#: Rounds of part 1 (``--repeats``): each rank count runs once a round, the counts interleaved and the
#: order reversed every other round; the table shows each phase's median, and the speed-ups of the
#: runs of the same round are printed too (single rounds varied from 1.32 to 2.19 in solve-phase
#: speed-up on this machine, so five rounds, not three).
PART1_REPEATS = 5

#: Phases printed in part 1, in order: (label, keys summed; keys of model.times or info.times).
#: "assemble" (the system(): layout + K rows) is shown through its parts.
PHASES = [
    ("build: section, FE model", ("build_fe",)),
    ("build: PD blocks, ties", ("build_pd",)),
    ("build: coupling (B, Z)", ("coupling",)),
    ("layout (owners)", ("layout",)),
    ("assemble K^PD rows", ("assemble_pd",)),
    ("assemble K^FE rows", ("assemble_fe",)),
    ("condensation Z^T K Z", ("system",)),
    ("near nullspace", ("near_nullspace",)),
    ("MG prolongations", ("mg_hierarchy",)),
    ("MG Galerkin P^T A P", ("mg_galerkin",)),
    ("PETSc set-up", ("petsc_setup",)),
    ("PCMG set-up (coarse LU, Cheb.)", ("factor_setup",)),
    ("CG iterations", ("solve",)),
    ("recover U, lambda", ("recover",)),
    ("evaluate u at A, B", ("evaluate",)),
]
#: The solve phases of part 1 (the condensation, the multigrid and PC set-up, CG): what the two-rank
#: speed-up target is about (the build is replicated on every rank).
SOLVE_PHASES = ("system", "near_nullspace", "mg_hierarchy", "mg_galerkin", "petsc_setup", "factor_setup", "solve")
#: Phase groups of part 2: (label, keys summed).
GROUPS = [
    ("build (FE, PD, coupling)", ("build_fe", "build_pd", "coupling")),
    ("assemble K (layout, rows)", ("assemble",)),
    ("condensation Z^T K Z", ("system",)),
    ("MG + PC set-up", ("near_nullspace", "mg_hierarchy", "mg_galerkin", "petsc_setup", "factor_setup")),
    ("CG iterations", ("solve",)),
    ("recover U, lambda", ("recover",)),
    ("total (wall, build to A/B)", ("wall",)),
]
#: glibc tunables that keep freed memory in the process (no mmap for large blocks, no trimming), so
#: that a large temporary reuses pages already faulted in (``--memory``).
KEEP_MEMORY = "glibc.malloc.mmap_max=0:glibc.malloc.trim_threshold=68719476736"
#: Particles of the projected zone (part 3), its horizon in grid spacings and the rank counts.
PROJ_PARTICLES = 10_000_000
PROJ_M = 3
PROJ_RANKS = (16, 64, 256)


# ---------------------------------------------------------------------------------------- children
def _scene(dx: float, stretch: float = 1.0):
    """S2 L9-PD at ``dx``; ``stretch`` > 1: both PD zones that many times longer along y, centred on
    the same y (the beam's element ends, every 100 mm, must fall on the new zone ends).
    """
    from dolfinx_pdcuf.scene.builtin import ibeam_scene
    from dolfinx_pdcuf.scene.types import PDPart

    case = ibeam_scene("L9", dx=dx)
    if stretch == 1.0:
        return case
    zones = []
    for z in case.scene.zones:
        yc, half = 0.5 * (z.lo[1] + z.hi[1]), 0.5 * stretch * (z.hi[1] - z.lo[1])
        lo, hi = (z.lo[0], yc - half, z.lo[2]), (z.hi[0], yc + half, z.hi[2])
        ends = case.scene.beams[0].ends
        if min(abs(e - lo[1]) for e in ends) > 1e-9 or min(abs(e - hi[1]) for e in ends) > 1e-9 or lo[1] <= 0:
            raise SystemExit(f"stretch {stretch:g}: zone {z.name!r} y = {lo[1]:g} .. {hi[1]:g} does not end on "
                             "element ends inside the beam; use 2 or 4.")
        # the same parameters as ibeam_scene's zones, on the longer core box
        zones.append(PDPart(z.name, lo, hi, z.dx, m=z.m, interface=z.interface,
                            surface_correction=z.surface_correction, material=z.material,
                            poisson_mismatch=z.poisson_mismatch))
    return dataclasses.replace(case, scene=dataclasses.replace(case.scene, zones=tuple(zones)))


def _spmv_median(system, n: int = 20, n_pd: int | None = None) -> tuple[float, int]:
    """Median time of ``n`` MatMult of K (distributed rows) and its nonzeros; with ``n_pd``, of K^PD
    (the rows and columns of the natural dofs below it: the PD blocks).
    """
    from dolfinx_pdcuf.coupling.system import petsc_from_rows

    if n_pd is None:
        K = petsc_from_rows(system.K_local, system.layout, system.layout)
    else:
        lay = system.layout.subset(np.arange(n_pd))  # the PD dofs keep their numbers and owners
        rows = system.K_local[system.layout.owned < n_pd]
        K = petsc_from_rows(rows[:, :n_pd], lay, lay)
        del rows
    nnz = int(K.getInfo()["nz_used"])
    t = median_mult(K, system.comm, n)
    K.destroy()
    return t, nnz


def median_mult(K, comm, n: int = 20) -> float:
    """Median time of ``n`` MatMult of the PETSc matrix K (after one to warm up), the slowest rank's."""
    x, y = K.createVecs()
    x.setRandom()
    K.mult(x, y)  # warm-up
    ts = []
    for _ in range(n):
        comm.Barrier()
        t0 = time.perf_counter()
        K.mult(x, y)
        ts.append(time.perf_counter() - t0)
    for o in (x, y):
        o.destroy()
    # the collective's time is that of its slowest rank
    return comm.allreduce(float(np.median(ts)), op=_max())


def _max():
    from mpi4py import MPI

    return MPI.MAX


def run_child(dx: float, stretch: float, spmv: bool, smoothing: tuple[int, int] | None = None) -> dict | None:
    """Build and solve S2 on MPI.COMM_WORLD (``smoothing``: the multigrid option, None for the route's
    default); the result (rank 0) or None (other ranks).
    """
    from mpi4py import MPI

    from dolfinx_pdcuf.progress import peak_memory_mb
    from dolfinx_pdcuf.scene.builder import build

    comm = MPI.COMM_WORLD
    comm.Barrier()
    t0 = time.perf_counter()
    case = _scene(dx, stretch)
    model = build(case.scene, comm)
    sol = model.solve(route="condensed-gmg", **({} if smoothing is None else {"multigrid": {"smoothing": smoothing}}))
    t1 = time.perf_counter()
    uAB = sol.fe.displacement(np.array([case.points["A"], case.points["B"]]))
    t2 = time.perf_counter()
    info = sol.hybrid.info
    times = {**{k: float(v) for k, v in info.times.items()}, **{k: float(v) for k, v in model.times.items()},
             "evaluate": t2 - t1, "wall": t2 - t0}
    peak = peak_memory_mb()
    system = model.hybrid.system()
    # ghost dofs of this rank: columns of its rows of K^PD (PD dofs only) it does not own
    n_pd = model.hybrid.fe_offset
    seen = np.zeros(system.layout.n, dtype=bool)
    seen[system.K_local.indices] = True
    seen[system.layout.owned] = False
    ghosts = int(seen[:n_pd].sum()) // 3
    owned_pd = int((system.layout.owned < n_pd).sum()) // 3
    del seen
    t_spmv, nnz = _spmv_median(system) if spmv else (float("nan"), 0)
    t_pd, nnz_pd = _spmv_median(system, n_pd=n_pd) if spmv else (float("nan"), 0)
    per_rank = comm.gather({"times": times, "peak_mb": peak, "ghost_particles": ghosts,
                            "owned_particles": owned_pd}, root=0)
    if comm.rank != 0:
        return None
    return {"ranks": comm.size, "dx": dx, "stretch": stretch, "per_rank": per_rank,
            "times": {k: max(r["times"].get(k, 0.0) for r in per_rank) for k in times},
            "iterations": int(info.solve.iterations), "dofs": {k: int(v) for k, v in info.dofs.items()},
            "pd_dofs": int(model.pd_dofs), "fe_dofs": int(model.fe_dofs),
            "particles": int(sum(b.n_particles for b in model.blocks)),
            "u_AB": np.asarray(uAB).tolist(), "spmv": t_spmv, "spmv_nnz": nnz, "spmv_pd": t_pd,
            "spmv_pd_nnz": nnz_pd,
            "residual": float(info.residual_equilibrium)}


def launch(ranks: int, dx: float, stretch: float = 1.0, spmv: bool = True, keep_memory: bool = False,
           smoothing: tuple[int, int] | None = None) -> dict:
    """One child run (``mpiexec -n ranks``); its JSON result. ``keep_memory``: with :data:`KEEP_MEMORY`;
    ``smoothing``: the multigrid option (None: the route's default).
    """
    mpiexec = Path(sys.executable).parent / "mpiexec"
    cmd = [str(mpiexec), "-n", str(ranks), sys.executable, __file__, "--child", "--dx", str(dx),
           "--stretch", str(stretch)] + ([] if spmv else ["--no-spmv"])
    if smoothing is not None:
        cmd += ["--smoothing", ",".join(map(str, smoothing))]
    env = dict(os.environ)
    if keep_memory:
        env["GLIBC_TUNABLES"] = KEEP_MEMORY
    else:
        env.pop("GLIBC_TUNABLES", None)
    p = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if p.returncode != 0:
        sys.stderr.write(p.stdout[-4000:] + p.stderr[-8000:])
        raise SystemExit(f"child {' '.join(cmd[1:])} failed (exit {p.returncode})")
    return json.loads(next(ln for ln in p.stdout.splitlines() if ln.startswith("RESULT "))[7:])


# ---------------------------------------------------------------------------------------- parts
def _median_run(runs: list[dict]) -> dict:
    """The runs of one rank count as one record: every phase time, the SpMV time and every rank's peak
    memory the median over the runs; the rest (dofs, iterations, u at A/B, ghosts) from the first run.
    """
    out = dict(runs[0])
    keys = sorted(set().union(*(r["times"] for r in runs)))
    out["times"] = {k: float(np.median([r["times"].get(k, 0.0) for r in runs])) for k in keys}
    out["spmv"] = float(np.median([r["spmv"] for r in runs]))
    out["spmv_pd"] = float(np.median([r["spmv_pd"] for r in runs]))
    out["per_rank"] = [dict(q, peak_mb=float(np.median([r["per_rank"][i]["peak_mb"] for r in runs])))
                       for i, q in enumerate(runs[0]["per_rank"])]
    out["runs"] = runs
    return out


def part1(dx: float, ranks: list[int], keep_memory: bool = False, repeats: int = 1,
          smoothing: tuple[int, int] | None = None) -> dict[int, dict]:
    """S2 end to end on each rank count, ``repeats`` rounds; prints the phase table (medians)."""
    load0 = os.getloadavg()
    runs: dict[int, list[dict]] = {n: [] for n in ranks}
    for rep in range(repeats):  # interleaved, every other round reversed: a slow spell hits every count
        for n in (ranks if rep % 2 == 0 else ranks[::-1]):
            runs[n].append(launch(n, dx, keep_memory=keep_memory, smoothing=smoothing))
            print(f"part 1, round {rep + 1}: {n} rank(s) done ({runs[n][-1]['times']['wall']:.1f} s)", flush=True)
    load1 = os.getloadavg()
    res = {n: _median_run(runs[n]) for n in ranks}
    r1 = res[ranks[0]]
    print(f"\n## Part 1: S2 L9-PD, dx = {dx:g}, route condensed-gmg, end to end"
          + (f" (GLIBC_TUNABLES={KEEP_MEMORY})" if keep_memory else "")
          + (f"; the median of {repeats} rounds" if repeats > 1 else ""))
    lv = " > ".join(str(v) for k, v in r1["dofs"].items() if k.startswith("mg_level"))
    print(f"PD dofs {r1['pd_dofs']} ({r1['particles']} particles), FE dofs {r1['fe_dofs']}, condensed "
          f"{r1['dofs']['system']} (GMG levels {lv}); nonzeros of K {r1['spmv_nnz']}, of K^PD {r1['spmv_pd_nnz']}")
    cols = [f"{n} rank{'s' if n > 1 else ''} s" for n in ranks]
    head = f"| phase | {' | '.join(cols)} |" + (" speed-up |" if len(ranks) > 1 else "") + " SpMV-eq (1st) |"
    print("\n" + head)
    print("|" + "---|" * (head.count("|") - 1))
    spmv = r1["spmv_pd"]  # the unit of the SpMV-equivalents: one product with K^PD on the first rank count
    every = tuple(k for _, keys in PHASES for k in keys)
    summary = [("other (wall - the phases)", ()), ("total (wall, build to A/B)", ("wall",)),
               ("solve phases (condensation to CG)", SOLVE_PHASES)]
    for label, keys in PHASES + summary:
        v = [sum(res[n]["times"].get(k, 0.0) for k in keys) for n in ranks]
        if not keys:
            v = [res[n]["times"]["wall"] - sum(res[n]["times"].get(k, 0.0) for k in every) for n in ranks]
        row = f"| {label} | " + " | ".join(f"{x:.2f}" for x in v) + " |"
        if len(ranks) > 1:
            row += f" {v[0] / v[-1]:.2f} |" if v[-1] > 0 else " - |"
        row += f" {v[0] / spmv:.0f} |"
        print(row)
    extra = [
        ("CG iterations", [str(res[n]["iterations"]) for n in ranks]),
        ("CG iteration, s", [f"{res[n]['times']['solve'] / res[n]['iterations']:.3f}" for n in ranks]),
        ("CG iteration, SpMV-eq (own SpMV of K^PD)",
         [f"{res[n]['times']['solve'] / res[n]['iterations'] / res[n]['spmv_pd']:.1f}" for n in ranks]),
        ("SpMV of K^PD (median of 20), ms", [f"{1e3 * res[n]['spmv_pd']:.1f}" for n in ranks]),
        ("SpMV of K (median of 20), ms", [f"{1e3 * res[n]['spmv']:.1f}" for n in ranks]),
        ("peak memory per rank, GB",
         [" / ".join(f"{r['peak_mb'] / 1024:.2f}" for r in res[n]["per_rank"]) for n in ranks]),
        ("peak memory, sum of ranks, GB", [f"{sum(r['peak_mb'] for r in res[n]['per_rank']) / 1024:.2f}"
                                           for n in ranks]),
        ("owned / ghost particles per rank",
         [", ".join(f"{r['owned_particles']} / {r['ghost_particles']}" for r in res[n]["per_rank"]) for n in ranks]),
    ]
    pad = " |" * (head.count("|") - 2 - len(ranks))
    for label, cells in extra:
        print(f"| {label} | " + " | ".join(cells) + " |" + pad)
    print()
    for n in ranks:
        uA, uB = -res[n]["u_AB"][0][2], -res[n]["u_AB"][1][2]
        print(f"{n} rank(s): -u_z(A) = {uA:.6f}, -u_z(B) = {uB:.6f}, residual {res[n]['residual']:.1e}")
    if len(ranks) > 1:
        a = np.asarray(r1["u_AB"])
        agree = max(float(np.abs(np.asarray(r["u_AB"]) - a).max() / np.abs(a).max())
                    for n in ranks for r in runs[n])
        print(f"A/B agreement {ranks[0]} vs {ranks[-1]} ranks: max |du| / max |u| = {agree:.1e}"
              + (f" (every run against the first on {ranks[0]} rank(s))" if repeats > 1 else ""))
    if repeats > 1 and len(ranks) > 1:
        per = [_cost(runs[ranks[0]][k], SOLVE_PHASES, False) / _cost(runs[ranks[-1]][k], SOLVE_PHASES, False)
               for k in range(repeats)]
        walls = [runs[ranks[0]][k]["times"]["wall"] / runs[ranks[-1]][k]["times"]["wall"] for k in range(repeats)]
        print(f"Per round ({ranks[0]} against {ranks[-1]} ranks, the runs of the same round): solve-phase speed-up "
              + ", ".join(f"{x:.2f}" for x in per) + "; total " + ", ".join(f"{x:.2f}" for x in walls)
              + f". {ranks[0]} rank(s), total: " + ", ".join(f"{r['times']['wall']:.2f}" for r in runs[ranks[0]])
              + f" s; {ranks[-1]} ranks: " + ", ".join(f"{r['times']['wall']:.2f}" for r in runs[ranks[-1]]) + " s.")
    if len(ranks) > 1 and all(np.isfinite(r["spmv"]) for n in ranks for r in runs[n]):
        # a product with K streams all of its entries: how much faster N ranks do it is what the machine's
        # memory bandwidth allows a memory-bound phase (CG, the Galerkin products) on N of its cores
        sp_per = [runs[ranks[0]][k]["spmv"] / runs[ranks[-1]][k]["spmv"] for k in range(repeats)]
        print(f"SpMV of K, {ranks[0]} against {ranks[-1]} ranks (the machine's speed-up of a memory-bound "
              f"product, measured in the same runs): {r1['spmv'] / res[ranks[-1]]['spmv']:.2f} in the medians"
              + (", per round " + ", ".join(f"{x:.2f}" for x in sp_per) if repeats > 1 else "") + ".")
    print(f"Times: the slowest rank's per phase; 'total' is the wall time of the child from the build to A/B, "
          "'other' what the phases do not cover (load vector, gathers, checks). "
          f"SpMV-eq = phase time / the median time of one MatMult "
          f"of K^PD on {ranks[0]} rank(s) ({1e3 * spmv:.1f} ms). Load average (1, 5, 15 min) before "
          f"{load0[0]:.2f} / {load0[1]:.2f} / {load0[2]:.2f}, after {load1[0]:.2f} / {load1[1]:.2f} / "
          f"{load1[2]:.2f} on {os.cpu_count()} cores: other jobs shared the machine when these exceed the ranks run.")
    return res


def compare_memory(plain: dict[int, dict], kept: dict[int, dict], ranks: list[int]) -> None:
    """The phases of part 1 with the default allocator and with freed memory kept, side by side."""
    print(f"\n## Part 1 with freed memory kept by the process (GLIBC_TUNABLES={KEEP_MEMORY}) against the default")
    head = "| phase | " + " | ".join(f"{n} rank{'s' if n > 1 else ''}: default s | kept s | ratio"
                                    for n in ranks) + " |"
    print(head)
    print("|" + "---|" * (head.count("|") - 1))
    groups = [("assemble K (PD, FE rows)", ("assemble_pd", "assemble_fe")), ("condensation Z^T K Z", ("system",)),
              ("multigrid: prolongations, Galerkin, PCMG set-up", ("mg_hierarchy", "mg_galerkin", "factor_setup")),
              ("CG iterations", ("solve",)), ("total (wall, build to A/B)", ("wall",))]
    for label, keys in groups:
        cells = []
        for n in ranks:
            a, b = (sum(r[n]["times"].get(k, 0.0) for k in keys) for r in (plain, kept))
            cells.append(f"{a:.2f} | {b:.2f} | {b / a:.2f}" if a > 0 else f"{a:.2f} | {b:.2f} | -")
        print(f"| {label} | " + " | ".join(cells) + " |")
    cells = []
    for n in ranks:
        a, b = (max(q["peak_mb"] for q in r[n]["per_rank"]) / 1024 for r in (plain, kept))
        cells.append(f"{a:.2f} | {b:.2f} | {b / a:.2f}")
    print("| peak memory of the largest rank, GB | " + " | ".join(cells) + " |")
    diff = max(float(np.abs(np.asarray(plain[n]["u_AB"]) - np.asarray(kept[n]["u_AB"])).max()
                     / np.abs(np.asarray(plain[n]["u_AB"])).max()) for n in ranks)
    print(f"The results at A/B differ by {diff:.1e} (max |du| / max |u|) between the two (round-off: the "
          "allocator changes the alignment of the arrays, hence the order of vectorised sums). glibc returns "
          "every allocation above its mmap threshold (at most 32 MB) to the system when it is freed, so each "
          "large temporary is page-faulted in afresh; with these tunables the process keeps and reuses it.")


_TOUCH = ("import sys, time, numpy as np; n = int(float(sys.argv[1]) * 2**30 / 8); t = time.perf_counter(); "
          "a = np.empty(n); a[::512] = 1.0; print(time.perf_counter() - t)")


def first_touch(gb: float = 1.0, pause: float = 15.0) -> dict:
    """How fast this machine gives memory new to a process, and whether two processes get it at once.

    Each probe runs after ``pause`` seconds idle (a virtual machine may hand freed memory back to
    its host within seconds, and the next process then waits for it again): one child process
    writes to ``2 gb`` GB of fresh memory (one value per 4 kB page); two children ``gb`` GB each
    at the same time; the one child again. Returns the times and the ratio of the two-process
    time to the mean of the one-process times (0.5 when two processes are served in parallel,
    1 when one after the other).
    """
    def run(n: int) -> float:
        time.sleep(pause)
        procs = [subprocess.Popen([sys.executable, "-c", _TOUCH, str(2 * gb / n)], stdout=subprocess.PIPE, text=True)
                 for _ in range(n)]
        return max(float(q.communicate()[0]) for q in procs)
    one_a, two, one_b = run(1), run(2), run(1)
    one = 0.5 * (one_a + one_b)
    return {"gb": 2 * gb, "pause": pause, "one_s": [one_a, one_b], "two_s": two, "ratio": two / one}


def print_first_touch(ft: dict) -> None:
    """The line of :func:`first_touch`."""
    a, b = ft["one_s"]
    print(f"\nMemory new to a process on this machine (each probe after {ft['pause']:g} s idle): {ft['gb']:g} GB in "
          f"one process {a:.2f} s and {b:.2f} s ({a / ft['gb']:.2f} and {b / ft['gb']:.2f} s per GB); half of it in "
          f"each of two processes at once {ft['two_s']:.2f} s, {ft['ratio']:.2f} of the one process's time (0.5 if "
          "the two are served in parallel, 1.0 if one after the other). Every rank's first touch of the memory it "
          "uses is inside the phase times above.")


def part2(smoothing: tuple[int, int] | None = None) -> list[dict]:
    """The quick S2 with the PD zones 1x, 2x and 4x as long, 1 rank; per-PD-dof cost relative to the base."""
    load0 = os.getloadavg()
    runs: dict[float, list[dict]] = {s: [] for s in (1.0, 2.0, 4.0)}
    for rep in range(GROWTH_REPEATS):  # interleaved, so that a slow spell of the machine hits every case
        # every other round reversed: every case also runs right after one at least as large
        for s in (list(runs) if rep % 2 == 0 else list(runs)[::-1]):
            runs[s].append(launch(1, 2.0, s, spmv=False, smoothing=smoothing))
            print(f"part 2: zones x{s:g} done ({runs[s][-1]['times']['wall']:.1f} s)", flush=True)
    load1 = os.getloadavg()
    res = []
    for rs in runs.values():  # each phase's fastest run; the largest peak
        best = dict(rs[0])
        best["times"] = {k: min(r["times"][k] for r in rs) for k in rs[0]["times"]}
        best["per_rank"] = [max((r["per_rank"][0] for r in rs), key=lambda q: q["peak_mb"])]
        res.append(best)
    base = res[0]
    print("\n## Part 2: growth with the PD zone (quick S2, dx = 2, zones 1x, 2x, 4x as long along y, 1 rank)")
    print("| | " + " | ".join(f"x{r['stretch']:g}" for r in res) + " |")
    print("|---|" + "---|" * len(res))
    print("| PD dofs | " + " | ".join(str(r["pd_dofs"]) for r in res) + " |")
    print("| FE dofs | " + " | ".join(str(r["fe_dofs"]) for r in res) + " |")
    print("| condensed dofs | " + " | ".join(str(r["dofs"]["system"]) for r in res) + " |")
    print("| CG iterations | " + " | ".join(str(r["iterations"]) for r in res) + " |")
    for label, keys in GROUPS:
        v = [sum(r["times"].get(k, 0.0) for k in keys) for r in res]
        per = [x / r["pd_dofs"] / (v[0] / base["pd_dofs"]) for x, r in zip(v, res)]
        print(f"| {label}: s (per PD dof vs x1) | " + " | ".join(f"{x:.2f} ({p:.2f})" for x, p in zip(v, per)) + " |")
    pk = [r["per_rank"][0]["peak_mb"] for r in res]
    print("| peak memory: GB (per PD dof vs x1) | " + " | ".join(
        f"{m / 1024:.2f} ({m / r['pd_dofs'] / (pk[0] / base['pd_dofs']):.2f})" for m, r in zip(pk, res)) + " |")
    print(f"Each case ran {GROWTH_REPEATS} times, interleaved (x1, x2, x4, then x4, x2, x1, ...); every time "
          "is the phase's fastest of them, the "
          "memory the largest peak. "
          "Per PD dof vs x1: (time / PD dofs) / (the same of x1); 1.00 is linear growth. The FE model is the same "
          "in all three but for the sections the longer zones replace (the FE dofs above), so phases with an FE "
          f"part (assembly of K^FE, the coarse level) grow less than linearly in PD dofs. "
          f"Load average before {load0[0]:.2f}, after {load1[0]:.2f} (1 min).")
    return res


def part3(costs: dict) -> None:
    """The projection of a 10-million-particle zone on 16, 64, 256 ranks (printed; no run)."""
    N, m = PROJ_PARTICLES, PROJ_M
    n = N ** (1.0 / 3.0)
    pre = "m_" if "m_assemble" in costs else "c_"
    c_asm, c_it, c_cond, c_mg = (costs[pre + k] for k in ("assemble", "cg_iteration", "condense", "mg_setup"))
    its = costs["iterations"]
    print(f"\n## Part 3: projection (not a measurement) of a {N:,} particle cube-like zone, m = {m}")
    print("| cost per particle, 1 rank, us | assembly of K^PD | condensation | MG + PC set-up | one CG iteration |")
    print("|---|---|---|---|---|")
    print(f"| part 1, S2 dx = {costs['dx']:g} ({costs['particles']} particles): phase / all particles | "
          + " | ".join(f"{1e6 * costs['c_' + k]:.3f}" for k in ("assemble", "condense", "mg_setup", "cg_iteration"))
          + " |")
    if pre == "m_":
        print("| part 2, marginal: growth 1x to 4x / particles added | "
              + " | ".join(f"{1e6 * costs['m_' + k]:.3f}" for k in ("assemble", "condense", "mg_setup",
                                                                    "cg_iteration")) + " |")
    print(f"Used: {costs['source']}. GMG iterations {its} ({costs['iterations_note']}).")
    print(f"Formula: cube of n = N^(1/3) = {n:.0f} grid planes; P slabs of n/P planes across one axis; an inner "
          f"slab reads a ghost layer of m = {m} planes on each of its two cut faces, g = 2 m n^2 particles; "
          "owned o = N/P. Per rank: T_asm = c_asm (o + g), T_cond = c_cond (o + g), T_mg = c_mg (o + g), "
          "T_CG = its c_it (o + g) (ghost rows priced like owned ones: the work near a cut is done twice or "
          "waits on messages; latency and the replicated parts are not in it). Ghost fraction g/o = 2 m P / n.")
    alt = "c_" if pre == "m_" else None
    print("| ranks P | planes per slab | owned o | ghost g | g/o | T_asm s | T_cond s | T_mg s | T_CG s | "
          "total s |" + (" total s, part-1 averages |" if alt else "") + " 3D blocks: g/o |")
    print("|---|---|---|---|---|---|---|---|---|---|" + ("---|" if alt else "") + "---|")
    for P in PROJ_RANKS:
        o, planes = N / P, n / P
        g = 2 * m * n * n
        tot = o + g
        s = n / P ** (1.0 / 3.0)
        blocks = ((s + 2 * m) ** 3 - s ** 3) / s ** 3
        t = [c_asm * tot, c_cond * tot, c_mg * tot, its * c_it * tot]
        note = "" if planes >= m else " (< m planes: ghosts reach past the next slab)"
        other = ""
        if alt:
            other = (f" {(costs['c_assemble'] + costs['c_condense'] + costs['c_mg_setup']
                         + its * costs['c_cg_iteration']) * tot:.1f} |")
        print(f"| {P} | {planes:.1f}{note} | {o:,.0f} | {g:,.0f} | {g / o:.2f} | " + " | ".join(f"{x:.1f}" for x in t)
              + f" | {sum(t):.1f} |{other} {blocks:.2f} |")
    p_half = 0.5 * n / (2 * m)
    p_blocks = (n / (2 * m / (1.5 ** (1.0 / 3.0) - 1.0))) ** 3  # s + 2m = 1.5^(1/3) s
    print(f"The slab partition stops scaling where g/o > 0.5: P > n / (4 m) = {p_half:.0f} ranks; at P > n / m = "
          f"{n / m:.0f} a slab is thinner than the horizon. Beyond, a 3D block partition (cubes of side "
          "s = n / P^(1/3), g/o = ((s + 2m)^3 - s^3) / s^3, last column) reaches g/o = 0.5 only at "
          f"P = {p_blocks:.0f}. On 1 rank the same formula gives "
          f"{(c_asm + c_cond + c_mg + its * c_it) * N:.0f} s. What the projection leaves out: the present code "
          "builds the scene (the particles' positions, grid indices, volumes and surface factors and each zone's "
          "grid index map, 70 - 95 bytes per particle: 0.7 - 0.95 GB at 10 M; the neighbour tables are formed "
          "by rows where they are read, not stored), B, Z and the multigrid levels' nodes and dofs whole on "
          "every rank (O(N) time and memory per rank; of the prolongations a rank forms only its own and its "
          "ghost columns' rows), and the coarse-level factorisation, whose size the hierarchy sets.")


#: The per-particle costs of part 3: (name, keys of the solve's times summed, per CG iteration).
COSTS = [("assemble", ("assemble_pd",), False), ("condense", ("system",), False),
         ("mg_setup", ("mg_hierarchy", "mg_galerkin", "petsc_setup", "factor_setup"), False),
         ("cg_iteration", ("solve",), True)]


def _cost(r: dict, keys: tuple[str, ...], per_iteration: bool) -> float:
    t = sum(r["times"].get(k, 0.0) for k in keys)
    return t / r["iterations"] if per_iteration else t


def costs_from(res1: dict[int, dict], res2: list[dict] | None) -> dict:
    """The per-particle costs of part 3.

    From the 1-rank run of part 1: each phase over all particles (the FE part and the coarse
    level included, so an upper bound). From part 2 when it ran: the marginal cost, the phase's
    growth from 1x to 4x the zones over the particles added (the FE model is the same in all,
    so its share drops out); the projection uses these.
    """
    r = res1[min(res1)]
    N = r["particles"]
    out = {"dx": r["dx"], "particles": N, "iterations": r["iterations"],
           "iterations_note": "assumed constant in N, as measured on S2", "source": "part 1, averages"}
    for name, keys, per_it in COSTS:
        out[f"c_{name}"] = _cost(r, keys, per_it) / N
    if res2:
        a, b = res2[0], res2[-1]
        dN = b["particles"] - a["particles"]
        for name, keys, per_it in COSTS:
            out[f"m_{name}"] = (_cost(b, keys, per_it) - _cost(a, keys, per_it)) / dN
        its = [x["iterations"] for x in res2]
        out["iterations_note"] = f"assumed constant in N: {' / '.join(map(str, its))} at 1x / 2x / 4x the zones"
        out["source"] = (f"part 2, marginal: (phase at 4x - at 1x) / ({b['particles']} - {a['particles']}) "
                         "particles, dx = 2")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="part 1 at dx = 2 instead of dx = 1")
    ap.add_argument("--parts", default="1,2,3", help="comma-separated subset of 1,2,3")
    ap.add_argument("--ranks", default="1,2", help="rank counts of part 1 (the first is the reference)")
    ap.add_argument("--save", help="write the measured results to this JSON file")
    ap.add_argument("--memory", choices=("default", "kept", "both"), default="both",
                    help="part 1 with glibc's default allocator, with freed memory kept (GLIBC_TUNABLES), or both "
                         "side by side (default)")
    ap.add_argument("--repeats", type=int, default=PART1_REPEATS,
                    help=f"rounds of part 1 (interleaved; medians printed; default {PART1_REPEATS})")
    ap.add_argument("--costs", help="part 3 alone: the JSON file a previous run wrote with --save")
    ap.add_argument("--smoothing", help="the multigrid's Chebyshev sweeps on the finest and the coarser levels, "
                    "e.g. 1,3 (default: the route's, 2,2)")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--dx", type=float, default=1.0, help=argparse.SUPPRESS)
    ap.add_argument("--stretch", type=float, default=1.0, help=argparse.SUPPRESS)
    ap.add_argument("--no-spmv", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    smoothing = None
    if args.smoothing:
        try:
            smoothing = tuple(int(k) for k in args.smoothing.split(","))
        except ValueError:
            raise SystemExit(f"--smoothing {args.smoothing!r}: two integers, e.g. 1,3") from None
    if args.child:
        out = run_child(args.dx, args.stretch, not args.no_spmv, smoothing)
        if out is not None:
            print("RESULT " + json.dumps(out), flush=True)
        return
    parts = set(args.parts.split(","))
    if parts - {"1", "2", "3"}:
        raise SystemExit(f"--parts {args.parts!r}: expected a comma-separated subset of 1,2,3")
    ranks = [int(v) for v in args.ranks.split(",")]
    dx = 2.0 if args.quick else 1.0
    if args.repeats < 1:
        raise SystemExit(f"--repeats {args.repeats}: at least 1")
    if smoothing is not None:
        print(f"multigrid smoothing {smoothing} (finest, coarser) in every run of this invocation", flush=True)
    res1 = (part1(dx, ranks, keep_memory=args.memory == "kept", repeats=args.repeats, smoothing=smoothing)
            if "1" in parts else None)
    if "1" in parts and args.memory == "both":
        kept = part1(dx, ranks, keep_memory=True, repeats=args.repeats, smoothing=smoothing)
        compare_memory(res1, kept, ranks)
    touch = None
    if "1" in parts:
        touch = first_touch()
        print_first_touch(touch)
    res2 = part2(smoothing) if "2" in parts else None
    saved = {"part1": {str(k): v for k, v in res1.items()} if res1 else None, "part2": res2, "first_touch": touch}
    if "3" in parts:
        if res1 is not None:
            costs = costs_from(res1, res2)
        elif args.costs:
            d = json.loads(Path(args.costs).read_text())
            if not d.get("part1"):
                raise SystemExit(f"--costs {args.costs}: no part-1 results in it; run part 1 with --save first")
            costs = costs_from({int(k): v for k, v in d["part1"].items()}, res2 or d.get("part2"))
        else:
            raise SystemExit("part 3 needs part 1 in the same run or --costs FILE (from --save)")
        saved["costs"] = costs
        part3(costs)
    if args.save:
        Path(args.save).write_text(json.dumps(saved, indent=1))


if __name__ == "__main__":
    main()
