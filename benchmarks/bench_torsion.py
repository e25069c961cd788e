"""Torsion of refined beams against thin-walled theory, with resultant end loads.

1. Scene S2's I-section (docs/scenes.md; L9 section mesh of size 10, 10 B4 elements, clamped
   at y = 0) under a tip torque T (a :class:`~dolfinx_pdcuf.cuf.loads.ResultantLoad`, rules
   "saint-venant" and "rigid"), against Vlasov's non-uniform torsion with the warping
   restrained at the clamp and free at the tip:

       theta(y) = T / (G J) [y - sinh(k y) / k + tanh(k L) (cosh(k y) - 1) / k],  k = sqrt(G J / (E I_w)),
       theta(L) = T / (G J) (L - tanh(k L) / k),

   with J and I_w from :func:`~dolfinx_pdcuf.cuf.properties.section_properties`. The twist of
   the beam is the relative shift of the flange centres, (u_x(0, y, 45) - u_x(0, y, -45)) / 90.
2. A channel (web x in [0, 5], z in [-50, 50]; flanges x in [5, 50], 5 thick; L9 section mesh
   of size 5, 10 B4 elements, clamped): a tip shear force F_z applied (rule "rigid") through
   three load points (x_p, 0); the twist is linear in x_p, and the load point of zero twist
   (a line through the three points) is the shear centre found by loading, compared with
   Trefftz's shear centre of :func:`section_properties`. The twist is the rate between
   y = L/4 and 3L/4 (away from the clamp and the loaded end), measured on the web,
   (u_x(2.5, y, 40) - u_x(2.5, y, -40)) / 80, for two lengths.

Run: .venv/bin/python benchmarks/bench_torsion.py   (about two minutes on 2 shared cores; most of it is
the rigid-mode fit of BeamModel.check_supports, about 10 s per solve of the channel)
"""

from __future__ import annotations

import time

import numpy as np

import dolfinx_pdcuf as pc
from dolfinx_pdcuf.cuf.properties import saint_venant_stresses, section_properties

E, NU = 1.0e4, 0.25
MAT = pc.IsotropicMaterial(E, NU)


def vlasov_twist(y: float, T: float, GJ: float, EIw: float, L: float) -> float:
    """Twist of a cantilever under a tip torque, warping restrained at y = 0, free at y = L."""
    k = np.sqrt(GJ / EIw)
    return T / GJ * (y - np.sinh(k * y) / k + np.tanh(k * L) * (np.cosh(k * y) - 1.0) / k)


def ibeam_torque() -> list[dict]:
    sec = pc.CrossSection.i_section(100, 80, 10, 10, MAT, element="L9", mesh_size=10.0)
    p = section_properties(sec)
    L, T = 1000.0, 1.0e5
    EIw = E * p.I_w
    rows = []
    beam = pc.Beam(sec, "L9", pc.AxialMesh.uniform(0.0, L, 10, "B4"))
    for rule in ("saint-venant", "rigid"):
        t0 = time.perf_counter()
        sol = pc.BeamModel([beam], [pc.Clamp(0.0)], [pc.ResultantLoad(L, moment=(0.0, T, 0.0), rule=rule)]).solve()
        for y in (L / 2, L):
            u = sol.displacement([[0.0, y, 45.0], [0.0, y, -45.0]])
            twist = (u[0, 0] - u[1, 0]) / 90.0
            ref = vlasov_twist(y, T, p.GJ, EIw, L)
            rows.append({"rule": rule, "y": y, "beam": twist, "vlasov": ref, "uniform": T * y / p.GJ,
                         "err": twist / ref - 1.0, "time": time.perf_counter() - t0})
    print(f"S2 I-section, L9 (mesh 10, {beam.num_dofs} dofs), tip torque T = {T:g} N mm: "
          f"J = {p.J:.6g} mm^4, I_w = {p.I_w:.6g} mm^6, k L = {np.sqrt(p.GJ / EIw) * L:.3f}")
    print(f"{'rule':>13} {'y':>6} {'theta beam':>11} {'Vlasov':>11} {'beam/Vlasov-1':>14} {'uniform T y/GJ':>15}")
    for r in rows:
        print(f"{r['rule']:>13} {r['y']:6.0f} {r['beam']:11.6f} {r['vlasov']:11.6f} {r['err']:14.2%} "
              f"{r['uniform']:15.6f}")
    return rows


def channel_shear_centre() -> list[dict]:
    sec = pc.CrossSection.from_shapes(
        {"web": pc.Rect(0.0, 5.0, -50.0, 50.0), "flanges": [pc.Rect(5.0, 50.0, 45.0, 50.0),
                                                             pc.Rect(5.0, 50.0, -50.0, -45.0)]},
        {"web": MAT, "flanges": MAT}, element="L9", mesh_size=5.0)
    p = section_properties(sec)
    xf = saint_venant_stresses(sec).flexure_centre[0]
    xs = np.array([-30.0, -15.0, 0.0])
    rows = []
    for L in (1000.0, 2000.0):
        beam = pc.Beam(sec, "L9", pc.AxialMesh.uniform(0.0, L, 10, "B4"))
        rate, tip = [], []
        for xp in xs:
            load = pc.ResultantLoad(L, force=(0.0, 0.0, -100.0), point=(xp, 0.0))
            sol = pc.BeamModel([beam], [pc.Clamp(0.0)], [load]).solve()
            th = [(u[0, 0] - u[1, 0]) / 80.0 for u in
                  (sol.displacement([[2.5, y, 40.0], [2.5, y, -40.0]]) for y in (L / 4, 3 * L / 4, L))]
            rate.append((th[1] - th[0]) / (L / 2))
            tip.append(th[2])
        for name, vals in (("rate L/4..3L/4", rate), ("tip twist", tip)):
            c = np.polyfit(xs, vals, 1)
            lin = float(np.abs(np.polyval(c, xs) - vals).max() / np.abs(vals).max())
            rows.append({"L": L, "measure": name, "x0": -c[1] / c[0], "trefftz": p.shear_centre[0],
                         "flexure": xf, "linearity": lin})
    print(f"\nChannel 100 x 50 x 5, L9 (mesh 5, {beam.num_dofs} dofs at 10 B4): centroid x = {p.centroid[0]:.4f}, "
          f"Trefftz shear centre x = {p.shear_centre[0]:.4f}, flexure centre (nu = {NU}) x = {xf:.4f}")
    print(f"{'L':>6} {'twist measure':>16} {'x of zero twist':>16} {'vs Trefftz':>11} {'line fit resid':>15}")
    for r in rows:
        print(f"{r['L']:6.0f} {r['measure']:>16} {r['x0']:16.4f} {r['x0'] / r['trefftz'] - 1:11.2%} "
              f"{r['linearity']:15.1e}")
    return rows


def main() -> None:
    t0 = time.perf_counter()
    ibeam_torque()
    channel_shear_centre()
    print(f"\ntotal {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()
