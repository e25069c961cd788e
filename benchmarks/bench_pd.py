"""Benchmark: neighbour search + K^PD assembly, SpMV and the matrix-free apply.

For a box of N particles at m = 3 (default N = 75,000 and 300,000) it measures, in one run:

- stencil path: neighbour table from the grid + block-CSR assembly (this package);
- baseline: scipy cKDTree pair search + COO -> CSR assembly (scalar entries);
- one SpMV with the assembled matrix (scipy BSR and PETSc BAIJ/AIJ MatMult);
- the matrix-free PETSc shell apply (FFT path).

It prints times as ratios to one SpMV (PETSc AIJ MatMult of the same matrix), bonds/s and
peak memory (tracemalloc of numpy allocations per phase; ru_maxrss of the process).

    python benchmarks/bench_pd.py [--sizes 75000 300000] [--baseline-max 100000]

Serial.
"""

from __future__ import annotations

import argparse
import resource
import time
import tracemalloc

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

import dolfinx_pdcuf  # noqa: F401  (MPI before PETSc)
from dolfinx_pdcuf.peridynamics import Box, PDBlock, PDZone, partial_volume_factor


def box_for(n: int) -> Box:
    """A 1 x 1 x 3 aspect box with about n cells of size 1."""
    a = round((n / 3) ** (1 / 3))
    return Box((0.0, 0.0, 0.0), (float(a), float(3 * a), float(a)))


def measure(fn, repeat: int = 1):
    tracemalloc.start()
    tracemalloc.reset_peak()
    t = time.perf_counter()
    for _ in range(repeat):
        out = fn()
    dt = (time.perf_counter() - t) / repeat
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return out, dt, peak


def kdtree_coo(block: PDBlock) -> sp.csr_matrix:
    """Baseline: k-d tree pairs, per-bond 3x3 blocks, COO with 4 x 9 scalars per bond -> CSR."""
    z = block.zone
    x = block.x
    pairs = cKDTree(x).query_pairs(z.delta * (1 + z.bond_rtol), output_type="ndarray")
    xi = x[pairs[:, 1]] - x[pairs[:, 0]]
    r = np.linalg.norm(xi, axis=1)
    k = z.micromodulus * partial_volume_factor(r / z.dx, z.m, z.partial_volume) * z.dx**6 / r**3
    blocks = (k[:, None, None] * xi[:, :, None] * xi[:, None, :]).reshape(-1, 9)
    ii, jj = pairs[:, 0], pairs[:, 1]
    a, b = np.divmod(np.arange(9), 3)
    rows = np.concatenate([(3 * ii[:, None] + a), (3 * jj[:, None] + a),
                           (3 * ii[:, None] + a), (3 * jj[:, None] + a)]).ravel()
    cols = np.concatenate([(3 * jj[:, None] + b), (3 * ii[:, None] + b),
                           (3 * ii[:, None] + b), (3 * jj[:, None] + b)]).ravel()
    vals = np.concatenate([-blocks, -blocks, blocks, blocks]).ravel()
    n = 3 * x.shape[0]
    return sp.coo_matrix((vals, (rows, cols)), shape=(n, n)).tocsr()


def run(n_target: int, baseline_max: int, m: float) -> None:
    zone = PDZone(box_for(n_target), dx=1.0, E=1.0, m=m, partial_volume="linear")
    t0 = time.perf_counter()

    def build():
        block = PDBlock(zone)
        return block, block.stiffness_scipy()

    (block, K), t_asm, mem_asm = measure(build)
    N, nb = block.n_particles, block.n_bonds
    mat_bytes = K.data.nbytes + K.indices.nbytes + K.indptr.nbytes
    u = np.random.default_rng(0).standard_normal(block.n_dofs)

    _, t_spmv_scipy, _ = measure(lambda: K @ u, repeat=5)
    A = block.stiffness_petsc(kind="aij")
    x, y = A.createVecs()
    x.array[:] = u
    _, t_spmv, _ = measure(lambda: A.mult(x, y), repeat=5)
    A.destroy()
    B = block.stiffness_petsc(kind="baij")
    _, t_spmv_baij, _ = measure(lambda: B.mult(x, y), repeat=5)
    ref = y.array.copy()
    B.destroy()
    S = block.shell_operator()
    S.mult(x, y)  # warm-up (FFT plans)
    _, t_shell, _ = measure(lambda: S.mult(x, y), repeat=5)
    err_shell = np.abs(y.array - ref).max() / np.abs(ref).max()
    S.destroy()
    print(f"\n== N = {N} particles, m = {m}, {nb} bonds, {K.nnz // 9} blocks, matrix {mat_bytes / 2**20:.0f} MiB "
          f"({mat_bytes / nb:.0f} B/bond; 2 x 9 doubles = 144 B/bond)")
    print(f"SpMV: PETSc AIJ {t_spmv * 1e3:.1f} ms (the unit), PETSc BAIJ {t_spmv_baij / t_spmv:.2f}, "
          f"scipy BSR {t_spmv_scipy / t_spmv:.2f}")
    print(f"stencil neighbours + BSR assembly: {t_asm / t_spmv:.1f} SpMV-equivalents "
          f"({t_asm / t_spmv_scipy:.1f} scipy-BSR SpMVs), {nb / t_asm:.3g} bonds/s, "
          f"peak numpy memory {mem_asm / 2**20:.0f} MiB = {mem_asm / mat_bytes:.2f} x matrix")
    print(f"matrix-free shell apply (FFT): {t_shell / t_spmv:.2f} SpMV-equivalents "
          f"({t_shell / t_spmv_scipy:.2f} scipy-BSR) (max rel. diff {err_shell:.1e})")
    if N <= baseline_max:
        C, t_kd, mem_kd = measure(lambda: kdtree_coo(block))
        diff = abs(C - K.tocsr()).max() / np.abs(K.data).max()
        print(f"baseline cKDTree + COO -> CSR: {t_kd / t_spmv:.1f} SpMV-equivalents "
              f"({t_kd / t_spmv_scipy:.1f} scipy-BSR SpMVs), {nb / t_kd:.3g} bonds/s, "
              f"peak numpy memory {mem_kd / 2**20:.0f} MiB = {mem_kd / mat_bytes:.2f} x matrix; "
              f"stencil / baseline time {t_asm / t_kd:.3f}; max rel. diff {diff:.1e}")
        del C
    else:
        print(f"baseline skipped (N > --baseline-max {baseline_max})")
    print(f"process peak RSS so far {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20:.2f} GiB; "
          f"wall {time.perf_counter() - t0:.0f} s")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--sizes", type=int, nargs="+", default=[75_000, 300_000])
    p.add_argument("--baseline-max", type=int, default=100_000,
                   help="run the k-d tree + COO baseline only up to this many particles (memory)")
    p.add_argument("--m", type=float, default=3.0)
    a = p.parse_args()
    for n in a.sizes:
        run(n, a.baseline_max, a.m)


if __name__ == "__main__":
    main()
