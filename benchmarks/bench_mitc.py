"""The standard cantilever with and without MITC tying of the shear strains (one run, seconds).

1 m long, 0.1 x 0.1 m, E = 70 GPa, nu = 0.3, 1000 N at the tip centre (a point force),
clamped at y = 0; TE1, TE2, TE4 (section mesh L4, 2 x 2) and L9 (2 x 2 elements); 5 B4, 5 B2
and 20 B2 axial elements, each untied and tied (``AxialMesh(..., mitc=True)``). Prints
-u_z at the tip and its ratio to Euler-Bernoulli (P L^3 / (3 E I)).

Then the slenderness sweep L/h = 1 .. 1000 of a square cantilever for 2 and 10 B2, 2 B3 and 2 B4,
untied and tied, against Timoshenko.

Run: .venv/bin/python benchmarks/bench_mitc.py
"""

from __future__ import annotations

import time
import warnings

import dolfinx_pdcuf as pc

warnings.simplefilter("ignore")  # the B2 locking and TE1 Poisson-locking warnings: measured here
mat = pc.IsotropicMaterial(E=70e9, nu=0.3)
L, a, P = 1.0, 0.1, 1000.0
eb = P * L**3 / (3 * mat.E * a**4 / 12)
timo = eb + P * L / ((10 * (1 + mat.nu) / (12 + 11 * mat.nu)) * mat.G * a * a)
print(f"Euler-Bernoulli {eb:.6e} m, Timoshenko (Cowper's k) {timo:.6e} m ({timo / eb:.5f} EB)")
print(f"{'kin':4s} {'elem':4s} {'n':>3s} {'mitc':5s} {'-u_z(tip)':>12s} {'/ EB':>8s} {'time s':>7s}")
for kin, elem in (("TE1", "L4"), ("TE2", "L4"), ("TE4", "L4"), ("L9", "L9")):
    sec = pc.CrossSection.rectangle(a, a, mat, element=elem, n=(2, 2))
    for el, n in (("B4", 5), ("B2", 5), ("B2", 20)):
        for mitc in (False, True):
            b = pc.Beam(sec, kin, pc.AxialMesh.uniform(0.0, L, n, el, mitc=mitc))
            t0 = time.perf_counter()
            sol = pc.BeamModel([b], [pc.Clamp(0.0)], [pc.PointForce((0.0, L, 0.0), (0.0, 0.0, -P))]).solve()
            w = -sol.displacement([[0.0, L, 0.0]])[0, 2]
            print(f"{kin:4s} {el:4s} {n:3d} {str(mitc):5s} {w:12.6e} {w / eb:8.5f} {time.perf_counter() - t0:7.2f}")

# The slenderness sweep: square cantilever 10 x 10 (section L4, 2 x 2; E and nu as above),
# L/h = 1 .. 1000, unit end load as a surface traction, TE2 with the Poisson correction (the
# Timoshenko-consistent CUF beam), against Timoshenko with k = 5/6 (the reference of
# tests/test_extremes.py): w / w_Timoshenko, untied / tied.
print("\nslenderness sweep: w / w_Timoshenko (k = 5/6), TE2 + Poisson correction, untied / tied")
h = 10.0
sq = pc.CrossSection.rectangle(h, h, mat, element="L4", n=(2, 2))
meshes = (("B2", 2), ("B2", 10), ("B3", 2), ("B4", 2))
print(f"{'L/h':>5s} " + " ".join(f"{f'{n} {el}':>21s}" for el, n in meshes))
for r in (1, 3, 10, 30, 100, 300, 1000):
    length = r * h
    w_t = length**3 / (3 * mat.E * h**4 / 12) + length / (5.0 / 6.0 * mat.G * h * h)
    cells = []
    for el, n in meshes:
        pair = []
        for mitc in (False, True):
            b = pc.Beam(sq, "TE2", pc.AxialMesh.uniform(0.0, length, n, el, mitc=mitc), poisson_correction=True)
            sol = pc.BeamModel([b], [pc.Clamp(0.0)],
                               [pc.SurfaceTraction(length, None, total_force=(0.0, 0.0, -1.0))]).solve()
            pair.append(-sol.displacement([[0.0, length, 0.0]])[0, 2] / w_t)
        cells.append(f"{pair[0]:9.4g} / {pair[1]:9.6f}")
    print(f"{r:5d} " + " ".join(f"{c:>21s}" for c in cells))
