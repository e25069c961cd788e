"""Benchmark: K^PD assembly into scalar CSR, old path vs :func:`assemble_csr_rows`, in SpMV-equivalents.

Cases: the S2 model's (I-beam, ``ibeam_scene("L9", dx=1.0)``) "cap" and "arm" PD blocks, with the
bonds among their tied particles dropped, and a compact bar (a box at m = 3, no dropped bonds).

- old: ``sp.csr_array(remove_bonds_among(assemble_bsr(...), dropped))`` (BSR, removal, conversion);
- new: ``assemble_csr_rows(..., dropped=dropped)`` on all rows, and on each half of the particle
  rows (what one of two MPI ranks assembles);
- SpMV: one MatMult of the result as a PETSc AIJ matrix (``MPI.COMM_SELF``).

- fill: allocating and filling three arrays of the output's size, the memory-write floor of any
  assembly into fresh memory.

Everything is timed in ``--repeat`` interleaved rounds (the machine may be shared) and the best
of each kept; the assemblies are also given as a ratio to one SpMV. Peak memory is the
tracemalloc peak of the numpy/scipy allocations of one run (a separate run, so that tracing does
not slow the timed ones); the CSR output itself is given for comparison. Every new matrix is
checked against the old one (same pattern, values to 1e-14 relative).

    python benchmarks/bench_assembly.py [--repeat 5] [--bar 30 30 60] [--spmv-repeat 10]

Serial.
"""

from __future__ import annotations

import argparse
import time
import tracemalloc
from collections.abc import Callable
from typing import Any

import numpy as np
import scipy.sparse as sp
from mpi4py import MPI
from petsc4py import PETSc  # after mpi4py

from dolfinx_pdcuf.peridynamics import Box, PDBlock, PDZone
from dolfinx_pdcuf.peridynamics.stiffness import assemble_bsr, assemble_csr_rows, remove_bonds_among
from dolfinx_pdcuf.scene.builder import build
from dolfinx_pdcuf.scene.builtin import ibeam_scene


def timed(fn: Callable[[], Any]) -> float:
    """Wall time of one call (the result is dropped)."""
    t = time.perf_counter()
    out = fn()
    dt = time.perf_counter() - t
    del out
    return dt


def fresh_fill(nnz: int, n_rows: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Allocate and fill arrays the size of a CSR output: the memory-write floor of any assembly."""
    data, indices, indptr = np.empty(nnz), np.empty(nnz, dtype=np.int32), np.empty(n_rows + 1, dtype=np.int32)
    data.fill(1.0)
    indices.fill(1)
    indptr.fill(1)
    return data, indices, indptr


def peak_bytes(fn: Callable[[], Any]) -> int:
    """The tracemalloc peak of one call, the result included."""
    tracemalloc.start()
    tracemalloc.reset_peak()
    out = fn()
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    del out
    return peak


class SpMV:
    """One PETSc AIJ MatMult of K (serial), timed on demand."""

    def __init__(self, K: sp.csr_array) -> None:
        it = PETSc.IntType
        self.A = PETSc.Mat().createAIJ(size=K.shape, csr=(K.indptr.astype(it, copy=False),
                                                          K.indices.astype(it, copy=False), K.data),
                                       comm=MPI.COMM_SELF)
        self.A.assemble()
        self.x, self.y = self.A.createVecs()
        self.x.array[:] = np.random.default_rng(0).standard_normal(K.shape[1])
        self.A.mult(self.x, self.y)  # warm-up

    def time(self, repeat: int) -> float:
        """Best time of ``repeat`` MatMults."""
        best = np.inf
        for _ in range(repeat):
            t = time.perf_counter()
            self.A.mult(self.x, self.y)
            best = min(best, time.perf_counter() - t)
        return best

    def destroy(self) -> None:
        """Free the PETSc objects."""
        for o in (self.A, self.x, self.y):
            o.destroy()


def same(K: sp.csr_array, ref: sp.csr_array) -> float:
    """Relative value difference of two CSR matrices of the same pattern (raises if the patterns differ)."""
    if not (K.shape == ref.shape and np.array_equal(K.indptr, ref.indptr) and np.array_equal(K.indices, ref.indices)):
        raise AssertionError("assemble_csr_rows: the sparsity pattern differs from the old path")
    err = float(np.abs(K.data - ref.data).max() / np.abs(ref.data).max()) if ref.nnz else 0.0
    if err > 1e-14:
        raise AssertionError(f"assemble_csr_rows: values differ by {err:.2e} relative from the old path")
    return err


def cases(bar: tuple[int, int, int]) -> list[tuple[str, PDBlock, np.ndarray | None]]:
    """(name, block, dropped particles) of the S2 cap and arm and of the compact bar."""
    model = build(ibeam_scene("L9", dx=1.0).scene)
    out = []
    for bi, block in enumerate(model.blocks):
        tied = [r.particles for r in model.hybrid.ties if r.block == bi and r.tie.drops_tied_bonds(r.interface)]
        out.append((f"S2 {block.zone.name}", block, np.unique(np.concatenate(tied)) if tied else None))
    zone = PDZone(Box((0.0, 0.0, 0.0), tuple(float(a) for a in bar)), dx=1.0, E=1.0, m=3.0, name="bar")
    out.append(("bar " + "x".join(map(str, bar)), PDBlock(zone), None))
    return out


def run(name: str, block: PDBlock, dropped: np.ndarray | None, repeat: int, spmv_repeat: int) -> dict[str, Any]:
    nbrs, blocks, sm, sf = block.neighbours, block.blocks, block.zone.surface_correction, block.surface
    n = block.n_particles

    def old() -> sp.csr_array:
        K = assemble_bsr(nbrs, blocks, sm, sf)
        return sp.csr_array(K if dropped is None else remove_bonds_among(K, dropped))

    def new(rows: np.ndarray | None = None) -> sp.csr_array:
        return assemble_csr_rows(nbrs, blocks, rows, sm, sf, dropped)

    halves = (np.arange(n // 2), np.arange(n // 2, n))
    ref = old()
    K = new()
    r: dict[str, Any] = {"case": name, "N": n, "nnz": K.nnz, "dropped": 0 if dropped is None else dropped.size,
                         "err": same(K, ref), "out_MB": (K.data.nbytes + K.indices.nbytes + K.indptr.nbytes) / 1e6}
    for rows in halves:
        r["err"] = max(r["err"], same(new(rows), ref[dof_rows(rows)]))
    del ref
    spmv = SpMV(K)
    nnz, n_rows = K.nnz, K.shape[0]
    del K
    runs: dict[str, list[float]] = {k: [] for k in ("spmv", "t_old", "t_new", "t_h1", "t_h2", "t_floor")}
    for _ in range(repeat):  # interleaved, so that every quantity sees the same machine load
        runs["spmv"].append(spmv.time(spmv_repeat))
        runs["t_old"].append(timed(old))
        runs["t_new"].append(timed(new))
        runs["t_h1"].append(timed(lambda: new(halves[0])))
        runs["t_h2"].append(timed(lambda: new(halves[1])))
        runs["t_floor"].append(timed(lambda: fresh_fill(nnz, n_rows)))
    spmv.destroy()
    r.update({k: min(v) for k, v in runs.items()})
    r["m_old"] = peak_bytes(old) / 1e6
    r["m_new"] = peak_bytes(new) / 1e6
    r["m_h1"] = peak_bytes(lambda: new(halves[0])) / 1e6
    return r


def dof_rows(rows: np.ndarray) -> np.ndarray:
    """The dofs 3 i + c of the particles i."""
    return (3 * rows[:, None] + np.arange(3)).reshape(-1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5, help="interleaved timed runs of everything (best taken)")
    ap.add_argument("--spmv-repeat", type=int, default=10, help="MatMults per run (best taken)")
    ap.add_argument("--bar", type=int, nargs=3, default=(30, 30, 60), help="bar size in grid spacings")
    args = ap.parse_args()
    rows = [run(*c, args.repeat, args.spmv_repeat) for c in cases(tuple(args.bar))]
    s2 = [r for r in rows if r["case"].startswith("S2")]
    if len(s2) > 1:  # the whole S2 model: its PD blocks one after the other
        tot = {k: sum(r[k] for r in s2) for k in ("N", "nnz", "dropped", "spmv", "t_old", "t_new", "t_h1", "t_h2",
                                                  "t_floor", "out_MB")}
        tot.update(case="S2 total", err=max(r["err"] for r in s2), m_old=max(r["m_old"] for r in s2),
                   m_new=max(r["m_new"] for r in s2), m_h1=max(r["m_h1"] for r in s2))
        rows.append(tot)
    print(f"{'case':13s} {'N':>6s} {'nnz':>9s} {'drop':>6s} {'SpMV s':>7s} {'old s':>6s} {'new s':>6s} "
          f"{'half1 s':>7s} {'half2 s':>7s} {'fill s':>6s} | {'old':>5s} {'new':>5s} {'half':>5s} {'fill':>5s} | "
          f"{'out MB':>6s} {'old MB':>6s} {'new MB':>6s} {'half MB':>7s} {'rel err':>7s}")
    for r in rows:
        sp_ = r["spmv"]
        print(f"{r['case']:13s} {r['N']:6d} {r['nnz']:9d} {r['dropped']:6d} {sp_:7.4f} {r['t_old']:6.3f} "
              f"{r['t_new']:6.3f} {r['t_h1']:7.3f} {r['t_h2']:7.3f} {r['t_floor']:6.3f} | {r['t_old'] / sp_:5.1f} "
              f"{r['t_new'] / sp_:5.1f} {max(r['t_h1'], r['t_h2']) / sp_:5.1f} {r['t_floor'] / sp_:5.1f} | "
              f"{r['out_MB']:6.0f} {r['m_old']:6.0f} {r['m_new']:6.0f} {r['m_h1']:7.0f} {r['err']:7.1e}")
    print(f"times: best of {args.repeat} interleaved runs; columns old/new/half/fill: the time over one SpMV of the "
          "whole matrix (half: the slower half of the rows; fill: allocating and filling arrays of the output's "
          "size); MB: tracemalloc peak of one run, the output included")


if __name__ == "__main__":
    main()
