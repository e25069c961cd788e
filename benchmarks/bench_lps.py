"""Benchmark: the linearised state-based PD material (LPS) against the bond-based PMB.

Three parts, each printed as a markdown table (docs/results.md, "The state-based material"):

- ``constants``: periodic-bulk elastic constants of LPS (Cauchy-Born, exact on the periodic
  lattice; the bulk patch tests of tests/test_pd_lps.py check that the assembled operator
  reproduces them): E and nu along a grid axis and the Zener ratio 2 C44 / (C11 - C12), for
  m = 2, 3, 4, nu = 0.1 ... 0.45 and the three calibrations.
- ``bar``: the tension bar 1 x 0.1 x 0.1 m, dx = 0.01 m, delta = 3.015 dx, clamped through a
  fictitious layer of 3 particle layers at x < 0, traction sigma on the x = 1 end: tip
  displacement over sigma L / E, the axial strain and the Poisson ratio measured in the middle
  (0.3 <= x <= 0.7, least-squares slopes of u_x(x), u_y(y), u_z(z)), for LPS nu = 0.25 and
  0.33 with each surface treatment (the ghost one too), and bond-based.
- ``cost``: a cube of about 50,000 particles at m = 3 and a plate four particles thick of as
  many at m = 3 and 2: nonzero 3x3 blocks per particle row, bytes per bond of K, the block
  build (neighbours; for LPS the sparse rows g and the position-aware weights or the ghost
  fits), the K assembly and their ratios to one SpMV of the assembled K (scipy BSR), the
  matrix-free apply, for LPS (position-aware and ghost surfaces) and the PMB.

    python benchmarks/bench_lps.py [constants] [bar] [cost] [--n 50000]

Serial. Times are wall-clock of one process.
"""

from __future__ import annotations

import argparse
import resource
import time

import numpy as np

import dolfinx_pdcuf  # noqa: F401  (MPI before PETSc)
from dolfinx_pdcuf.peridynamics import Box, PDBlock, PDZone, lattice_constants, solve_static

E_BAR, SIGMA = 200e9, 200e6


def constants_table() -> None:
    """Markdown table of the periodic-bulk constants (units of E)."""
    print("| m | nu | none: E / E0 | none: nu | moments: E / E0 | moments: nu | isotropic: E / E0 | isotropic: nu "
          "| 2 C44 / (C11 - C12), none and moments | isotropic |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for m in (2, 3, 4):
        for nu in (0.1, 0.2, 0.25, 0.3, 0.33, 0.4, 0.45):
            L = {cal: lattice_constants(m, material={"model": "lps", "nu": nu, "calibration": cal})
                 for cal in ("none", "moments", "isotropic")}
            assert abs(L["none"].anisotropy - L["moments"].anisotropy) < 1e-12
            print(f"| {m} | {nu} | {L['none'].E:.4f} | {L['none'].nu:.4f} | {L['moments'].E:.4f} | "
                  f"{L['moments'].nu:.4f} | {L['isotropic'].E:.4f} | {L['isotropic'].nu:.4f} | "
                  f"{L['none'].anisotropy:.4f} | {L['isotropic'].anisotropy:.4f} |")


def tension_bar(material: object, surface: str = "none", bulk: str = "none", layers: int = 3,
                rtol: float = 1e-10) -> dict[str, float]:
    """The clamped bar in tension (module docstring); ratios against the closed form of (E, nu).

    Args:
        material: The zone's material.
        surface: The zone's surface correction.
        bulk: The zone's bulk correction (bond-based only).
        layers: Particle layers of the clamped fictitious region at x < 0.
        rtol: Relative tolerance of the CG solve.

    Returns:
        ``tip``: mean u_x of the loaded layer over sigma x / E; ``strain``: the middle axial strain
        over sigma / E; ``nu``: the middle Poisson ratio -(eps_yy + eps_zz) / (2 eps_xx);
        ``contraction``: the middle lateral strain over -nu sigma / E; ``nu0``: the model's nu.
    """
    dx = 0.01
    zone = PDZone(Box((-layers * dx, 0, 0), (1.0, 0.1, 0.1)), dx=dx, E=E_BAR, m=3.015, surface_correction=surface,
                  bulk_correction=bulk, material=material, name="bar")
    block = PDBlock(zone)
    x = block.x
    F = block.traction("x+", (SIGMA, 0, 0))
    fixed = np.flatnonzero(x[:, 0] < 0.0)
    u = solve_static(block, F, prescribed=block.prescribe(fixed, (0.0, 0.0, 0.0)),
                     petsc_options={"ksp_rtol": rtol}, petsc_options_prefix="lps_bar_").reshape(-1, 3)
    nu0 = block.material.poisson_ratio
    tip = block.surface_layer("x+")
    mid = np.flatnonzero((x[:, 0] >= 0.3 - 1e-9) & (x[:, 0] <= 0.7 + 1e-9))

    def slope(a: np.ndarray, b: np.ndarray) -> float:
        return float(np.polyfit(a, b, 1)[0])

    exx = slope(x[mid, 0], u[mid, 0])
    eyy = slope(x[mid, 1], u[mid, 1])
    ezz = slope(x[mid, 2], u[mid, 2])
    s = SIGMA / E_BAR
    return {"tip": float(u[tip, 0].mean() / (s * x[tip, 0].mean())), "strain": exx / s,
            "nu": -(eyy + ezz) / (2 * exx), "contraction": -(eyy + ezz) / 2 / (nu0 * s), "nu0": nu0}


def bar_table() -> None:
    """Markdown table of the clamped tension bar."""
    print("| material | LPS surface | zone surface_correction | tip u / (sigma L / E) | "
          "eps_xx (middle) / (sigma / E) | nu measured (middle) | lateral strain / (-nu sigma / E) | solve (s) |")
    print("|---|---|---|---|---|---|---|---|")
    cases = [({"model": "lps", "nu": nu, "surface": ls}, zs, "none") for nu in (0.25, 0.33)
             for ls, zs in (("position-aware", "none"), ("ghost", "none"), ("weighted-volume", "none"),
                            ("weighted-volume", "volume"), ("weighted-volume", "energy"))]
    cases += [("bond-based", "none", "none"), ("bond-based", "energy", "uniaxial_strain")]
    for mat, surf, bulk in cases:
        t = time.perf_counter()
        r = tension_bar(mat, surf, bulk)
        if isinstance(mat, dict):
            label, ls = f"LPS nu = {mat['nu']}", mat["surface"]
        else:
            label, ls = f"bond-based (bulk_correction {bulk})", "-"
        print(f"| {label} | {ls} | {surf} | {r['tip']:.4f} | {r['strain']:.4f} | {r['nu']:.4f} | "
              f"{r['contraction']:.4f} | {time.perf_counter() - t:.0f} |", flush=True)


def cost_table(n: int) -> None:
    """Assembly cost of LPS (position-aware and ghost surfaces) and the PMB, about n particles each.

    Two shapes: a cube at m = 3, and a plate four particles thick (the S3 skin at dx = 1, where
    every particle is near a face) at m = 3 and 2. The SpMV is scipy's BSR product of the
    assembled K (a PETSc copy of the LPS matrix would double the memory of the run); the
    matrix-free apply is the block's operator.
    """
    a = round(n ** (1 / 3))
    b = round((n / 4) ** 0.5)
    shapes = [("cube", Box((0.0, 0.0, 0.0), (float(a), float(a), float(a))), 3.0),
              ("plate, 4 thick", Box((0.0, 0.0, 0.0), (float(b), float(b), 4.0)), 3.0),
              ("plate, 4 thick", Box((0.0, 0.0, 0.0), (float(b), float(b), 4.0)), 2.0)]
    print("| shape | m | material | particles | bonds | nonzero 3x3 blocks per row | bytes per bond | "
          "block build (s) | K assembly (s) | SpMV (s) | K assembly / SpMV | (build + K) / SpMV | "
          "matrix-free apply / SpMV |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    rng = np.random.default_rng(0)
    materials = ("bond-based", {"model": "lps", "nu": 0.3}, {"model": "lps", "nu": 0.3, "surface": "ghost"})
    for (shape, box, m), mat in ((sh, mt) for sh in shapes for mt in materials):
        t = time.perf_counter()
        block = PDBlock(PDZone(box, dx=1.0, E=1.0, m=m, material=mat))
        t_build = time.perf_counter() - t
        t = time.perf_counter()
        K = block.stiffness_scipy()
        t_asm = time.perf_counter() - t
        u = rng.random(block.n_dofs)
        reps = 5
        K @ u
        t = time.perf_counter()
        for _ in range(reps):
            K @ u
        t_mv = (time.perf_counter() - t) / reps
        op = block.operator()
        op.apply(u)
        t = time.perf_counter()
        for _ in range(reps):
            op.apply(u)
        t_mf = (time.perf_counter() - t) / reps
        nbytes = K.data.nbytes + K.indices.nbytes + K.indptr.nbytes
        label = "PMB (bond-based)" if isinstance(mat, str) else f"LPS nu = 0.3, {mat.get('surface', 'position-aware')}"
        print(f"| {shape} | {m:g} | {label} | {block.n_particles} | {block.n_bonds} | "
              f"{K.indices.size / block.n_particles:.1f} | {nbytes / block.n_bonds:.0f} | {t_build:.2f} | "
              f"{t_asm:.2f} | {t_mv:.4f} | {t_asm / t_mv:.1f} | {(t_build + t_asm) / t_mv:.1f} | "
              f"{t_mf / t_mv:.2f} |", flush=True)
        del K, block, op
    print(f"peak resident memory {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6:.2f} GB")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("parts", nargs="*", default=["constants", "bar", "cost"], choices=["constants", "bar", "cost"])
    ap.add_argument("--n", type=int, default=50000, help="particles of the cost box")
    args = ap.parse_args()
    if "constants" in args.parts:
        constants_table()
    if "bar" in args.parts:
        bar_table()
    if "cost" in args.parts:
        cost_table(args.n)


if __name__ == "__main__":
    main()
