"""Pre-existing cracks in PD zones against a 3D dolfinx solid with the same crack (a zero-width slit).

Two tables (docs/results.md, "Pre-existing cracks"):

``plate``: a stand-alone PD plate 40 x 40 x 4 mm (x, y, z), E = 1000 MPa, with a central
through crack 2a = 12 mm along x on the plane y = 20, under a uniform traction s = 1 MPa on
the faces y = 0 and y = 40 (a free body: the rigid modes are projected out). Measured: the
elongation between the loaded particle rows (mean u_y of the layer next to y = 40 minus that
next to y = 0); the crack's own compliance (that elongation minus the uncracked plate's, PD
against the solid's minus the exact s (40 - dx) / E); the crack opening at the crack centre
(mean u_y of the particles next to the crack plane, 20 - dx < x < 20 + dx, all z, above minus
below). The solid is evaluated at the same points. It is the quarter (x > 20, z > 2: symmetry
planes) with the crack as a slit (:class:`dolfinx_pdcuf.solid.Slit`: the crack-face nodes
duplicated), Q2 or Q3 hexahedra, graded along y towards the crack plane; it is refined until it
stops moving. PD: dx = 2, 1, 0.5 at delta = 3 dx, the energy surface correction.

``ibeam``: scene S2 (:func:`dolfinx_pdcuf.scene.builtin.ibeam_scene`, L9, cap zone on the loaded
side of the top flange, 400 <= y <= 600) with a through crack across the flange at y = 500 from
the flange tip x = 40 to x = 30 (10 mm long, the flange's 10 mm thickness), opened by the
bending tension of the top flange; PD dx = 1, the cap zone (which holds the crack) at dx = 0.5
(``--quick``: dx = 2 for both). Measured: -u_z at A and B and the crack opening at
(35, 500, 45) (mean u_y of the particles next to the crack plane with |x - 35| < dx, all z of
the flange, above minus below); the solid (Q2, the S2 reference mesh refined around the crack)
at the same points, with the uncracked rows beside.

Run: ``.venv/bin/python benchmarks/bench_cracks.py plate|ibeam [--quick]``.
"""

from __future__ import annotations

import sys
import time

import numpy as np
from mpi4py import MPI

import dolfinx_pdcuf  # noqa: F401  (mpi4py before petsc4py)
from dolfinx_pdcuf import Clamp, CrossSection, IsotropicMaterial, Rect, SolidModel, SurfaceTraction, Symmetry
from dolfinx_pdcuf.peridynamics import Box, PDBlock, PDZone, PlanarCrack, solve_static
from dolfinx_pdcuf.solid import NodeSupport, Slit

W, L, T, A_HALF = 40.0, 40.0, 4.0, 6.0
E, NU, S0 = 1000.0, 0.25, 1.0


def plate_crack() -> PlanarCrack:
    """The through crack 14 <= x <= 26 on y = 20, through the thickness (extended past the faces)."""
    x0, x1 = W / 2 - A_HALF, W / 2 + A_HALF
    return PlanarCrack([(x0, L / 2, -1.0), (x1, L / 2, -1.0), (x1, L / 2, T + 1.0), (x0, L / 2, T + 1.0)],
                       name="centre")


def plate_points(block: PDBlock) -> dict[str, np.ndarray]:
    """Particle sets of the measurements: loaded rows (y-, y+) and the rows next to the crack centre."""
    x, dx = block.x, block.dx
    tol = 1e-6 * dx
    near = np.abs(x[:, 0] - W / 2) < dx - tol
    return {"y-": block.surface_layer("y-"), "y+": block.surface_layer("y+"),
            "below": np.flatnonzero(near & (np.abs(x[:, 1] - (L / 2 - dx / 2)) < tol)),
            "above": np.flatnonzero(near & (np.abs(x[:, 1] - (L / 2 + dx / 2)) < tol))}


def measures(uy_of, sets: dict[str, np.ndarray]) -> tuple[float, float]:
    """(elongation, COD) from a function giving u_y at a particle set."""
    return (float(uy_of(sets["y+"]).mean() - uy_of(sets["y-"]).mean()),
            float(uy_of(sets["above"]).mean() - uy_of(sets["below"]).mean()))


def plate_pd(dx: float, m: float = 3.0, surface_correction: str = "energy", cracked: bool = True) -> dict:
    """The PD plate: elongation and COD, dofs, time."""
    t0 = time.perf_counter()
    zone = PDZone(Box((0.0, 0.0, 0.0), (W, L, T)), dx, E, m=m, surface_correction=surface_correction,
                  cracks=[plate_crack()] if cracked else ())
    block = PDBlock(zone)
    F = block.traction("y+", (0.0, S0, 0.0)) + block.traction("y-", (0.0, -S0, 0.0))
    u = solve_static(block, F, petsc_options={"ksp_rtol": 1e-10}).reshape(-1, 3)
    sets = plate_points(block)
    el, cod = measures(lambda p: u[p, 1], sets)
    return {"dx": dx, "dofs": block.n_dofs, "elong": el, "cod": cod, "time": time.perf_counter() - t0,
            "points": {k: block.x[v] for k, v in sets.items()}, "damage_max": float(block.damage.max())}


def plate_solid(h: float, degree: int = 2, cracked: bool = True):
    """The quarter plate x > 20, z > 2 as a 3D solid (mesh size h, graded along y); returns the solution."""
    mat = IsotropicMaterial(E, NU)
    crack = Rect(W / 2, W / 2 + A_HALF, T / 2, T)
    sec = CrossSection.rectangle(W / 2, T / 2, mat, element="L4", mesh_size=h, center=(3 * W / 4, 3 * T / 4),
                                 footprints={"crack": crack})
    br = (0.0, 12.0, 17.0, 20.0, 23.0, 28.0, 40.0)
    sizes = (4 * h, 2 * h, h, h, 2 * h, 4 * h)
    n = [max(1, int(np.ceil((b - a) / s - 1e-9))) for a, b, s in zip(br[:-1], br[1:], sizes)]
    model = SolidModel(sec, y=br, n_layers=n, degree=degree, slits=[Slit(L / 2, crack)] if cracked else (),
                       comm=MPI.COMM_SELF)
    full = Rect(W / 2, W, T / 2, T)
    loads = [SurfaceTraction(L, full, traction=(0, S0, 0)), SurfaceTraction(0.0, full, traction=(0, -S0, 0))]
    sup = [Symmetry("x", W / 2), Symmetry("z", T / 2), NodeSupport((W / 2, 0.0, T / 2), "y")]
    return model.solve(sup, loads)


def solid_uy(sol, pts: np.ndarray) -> np.ndarray:
    """u_y of the quarter solid at points of the whole plate (mirrored into x > 20, z > 2)."""
    q = np.array(pts, dtype=float)
    q[:, 0] = np.where(q[:, 0] < W / 2, W - q[:, 0], q[:, 0])
    q[:, 2] = np.where(q[:, 2] < T / 2, T - q[:, 2], q[:, 2])
    return sol.displacement(q)[:, 1]


def solid_face_cod(sol, x: float = W / 2, z: float = T / 2, y: float = L / 2, e: float = 1e-4) -> float:
    """Opening of the slit's faces at (x, z)."""
    u = sol.displacement([[x, y + e, z], [x, y - e, z]])
    return float(u[0, 1] - u[1, 1])


def run_plate(quick: bool = False) -> None:
    dxs = (2.0, 1.0) if quick else (2.0, 1.0, 0.5)
    solids = [(1.0, 2), (0.5, 2)] if quick else [(1.0, 2), (1.0, 3), (0.5, 2)]
    sols = []
    for h, deg in solids:
        t0 = time.perf_counter()
        s = plate_solid(h, deg)
        sols.append((h, deg, s, time.perf_counter() - t0))
        print(f"solid h={h} Q{deg}: {s.num_dofs} dofs, {sols[-1][3]:.1f} s, face COD(centre) = "
              f"{solid_face_cod(s):.6f}", flush=True)
    print("| dx | delta | PD dofs | elongation PD | solid | err % | COD PD | solid | err % | uncracked err % "
          "| crack compliance err % | time s |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for dx in dxs:
        r = plate_pd(dx)
        r0 = plate_pd(dx, cracked=False)
        e0 = S0 * (L - dx) / E  # the uncracked plate between the loaded rows
        pts = r["points"]
        ref = [measures(lambda p, s=s: solid_uy(s, pts[p]), {k: k for k in pts}) for _, _, s, _ in sols]
        for (h, deg, _, _), (e_s, c_s) in zip(sols, ref):
            print(f"   (solid h={h} Q{deg}: elongation {e_s:.6f}, COD {c_s:.6f})")
        e_s, c_s = ref[-1]
        print(f"| {dx:g} | {3 * dx:g} | {r['dofs']:,} | {r['elong']:.5f} | {e_s:.5f} | "
              f"{100 * (r['elong'] / e_s - 1):+.2f} | {r['cod']:.5f} | {c_s:.5f} | {100 * (r['cod'] / c_s - 1):+.2f} | "
              f"{100 * (r0['elong'] / e0 - 1):+.2f} | {100 * ((r['elong'] - r0['elong']) / (e_s - e0) - 1):+.2f} | "
              f"{r['time']:.0f} |", flush=True)


# --------------------------------------------------------------------------- S2 I-beam
Y_CRACK = 500.0
#: The flange crack: from the flange tip x = 40 to x = 30, through the top flange (40 <= z <= 50),
#: on y = 500; its polygon reaches past the free surfaces (x = 40, z = 40, z = 50) into the void.
IBEAM_CRACK_RECT = Rect(30.0, 40.0, 40.0, 50.0)


def ibeam_crack() -> PlanarCrack:
    """The flange crack as a PD crack polygon."""
    return PlanarCrack([(30.0, Y_CRACK, 39.0), (41.0, Y_CRACK, 39.0), (41.0, Y_CRACK, 51.0), (30.0, Y_CRACK, 51.0)],
                       name="flange")


def ibeam_case(dx: float, cracked: bool, cap_dx: float | None = None):
    """S2 (L9, the cap zone holding the crack, on its own grid ``cap_dx``); returns the scene case."""
    from dataclasses import replace

    from dolfinx_pdcuf.scene.builtin import ibeam_scene

    case = ibeam_scene("L9", dx=dx)
    cap = {"dx": cap_dx} if cap_dx is not None else {}
    if cracked:
        cap["cracks"] = (ibeam_crack(),)
    if not cap:
        return case
    zones = tuple(replace(z, zone=replace(z.zone, **cap)) if z.name == "cap" else z for z in case.scene.zones)
    return replace(case, scene=replace(case.scene, zones=zones))


def ibeam_cod_particles(x: np.ndarray, dx: float) -> dict[str, np.ndarray]:
    """Particles next to the crack plane around the crack centre x = 35, all z of the flange."""
    tol = 1e-6 * dx
    near = (np.abs(x[:, 0] - 35.0) < dx - tol) & (x[:, 2] > 40.0) & (x[:, 2] < 50.0)
    return {"below": np.flatnonzero(near & (np.abs(x[:, 1] - (Y_CRACK - dx / 2)) < tol)),
            "above": np.flatnonzero(near & (np.abs(x[:, 1] - (Y_CRACK + dx / 2)) < tol))}


def ibeam_coupled(dx: float, cracked: bool = True, cap_dx: float | None = None) -> dict:
    """Coupled L9-PD S2, cracked or not: -u_z(A), -u_z(B), COD, dofs, time."""
    from dolfinx_pdcuf.progress import peak_memory_mb
    from dolfinx_pdcuf.scene.builder import build

    t0 = time.perf_counter()
    case = ibeam_case(dx, cracked, cap_dx)
    cap_dx = dx if cap_dx is None else cap_dx
    model = build(case.scene)
    sol = model.solve()
    u_ab = sol.fe.displacement(np.array([case.points["A"], case.points["B"]]))
    bi = model.zone_index("cap")
    x = model.blocks[bi].x
    sets = ibeam_cod_particles(x, cap_dx)
    u = sol.pd_displacement("cap")
    return {"dx": dx, "cap_dx": cap_dx, "peak_mb": peak_memory_mb(), "fe_dofs": model.fe_dofs,
            "pd_dofs": model.pd_dofs, "A": -float(u_ab[0, 2]),
            "B": -float(u_ab[1, 2]), "cod": float(u[sets["above"], 1].mean() - u[sets["below"], 1].mean()),
            "points": {k: x[v] for k, v in sets.items()}, "time": time.perf_counter() - t0,
            "damage_max": float(model.blocks[bi].damage.max())}


def ibeam_solid(level: int = 1, cracked: bool = True):
    """The S2 solid (Q2 on an L4 section, size 5) refined around the crack; ``level`` 2 halves the sizes there.

    Extra grid lines (one footprint of several rectangles) grade the structured section mesh towards the
    crack front x = 30 and through the flange; the axial layers are graded towards y = 500.
    """
    from dolfinx_pdcuf.scene.builtin import E_PAPER, IBEAM_CORNER_PATCH, IBEAM_DIMENSIONS

    f = 0.5 ** (level - 1)
    xs = 30.0 + np.concatenate([-np.array([10.0, 5.0, 2.0, 1.0, 0.5]) * f, np.array([0.5, 1.0, 2.0, 3.5]) * f,
                                [5.0, 7.5]])
    rows = 4 if level == 1 else 6  # element rows through the top flange
    zs = 40.0 + np.arange(rows + 1) * 10.0 / rows
    lines = [Rect(float(a), float(b), 40.0, 50.0) for a, b in zip(xs[:-1], xs[1:])]
    lines += [Rect(-40.0, 40.0, float(a), float(b)) for a, b in zip(zs[:-1], zs[1:])]
    mat = IsotropicMaterial(E_PAPER, 0.25)
    sec = CrossSection.i_section(*IBEAM_DIMENSIONS, mat, element="L4", mesh_size=5.0,
                                 footprints={"load": IBEAM_CORNER_PATCH, "crack": IBEAM_CRACK_RECT, "grid": lines})
    br = np.array([0.0, 400.0, 460.0, 485.0, 495.0, 500.0, 505.0, 515.0, 540.0, 600.0, 1000.0])
    sizes = np.array([20.0, 10.0, 5.0 * f, 2.5 * f, 1.0 * f, 1.0 * f, 2.5 * f, 5.0 * f, 10.0, 20.0])
    n = [max(1, int(np.ceil((b - a) / s - 1e-9))) for a, b, s in zip(br[:-1], br[1:], sizes)]
    model = SolidModel(sec, y=tuple(br), n_layers=n, degree=2,
                       slits=[Slit(Y_CRACK, IBEAM_CRACK_RECT)] if cracked else (), comm=MPI.COMM_SELF)
    # CG + GAMG (max_direct_dofs=0): MUMPS would need more than 3 GB at these sizes
    return model.solve([Clamp(0.0)], [SurfaceTraction(1000.0, IBEAM_CORNER_PATCH, total_force=(0.0, 0.0, -100.0))],
                       max_direct_dofs=0)


def _solid_cod(s, pts: dict[str, np.ndarray]) -> float:
    return float(s.displacement(pts["above"])[:, 1].mean() - s.displacement(pts["below"])[:, 1].mean())


def run_ibeam(quick: bool = False) -> None:
    dx = 2.0 if quick else 1.0
    cap_dx = None if quick else 0.5  # the cap zone, which holds the crack, on a finer grid than the arm zone
    levels = (1,) if quick else (1, 2)
    rows = {}
    for cracked in (True, False):  # the coupled models first; every result printed as it comes
        r = rows[cracked] = ibeam_coupled(dx, cracked, cap_dx)
        print(f"L9-PD dx={dx:g} (cap {r['cap_dx']:g}) cracked={cracked}: FE {r['fe_dofs']:,} + PD {r['pd_dofs']:,} "
              f"dofs, {r['time']:.0f} s (peak {r['peak_mb']:.0f} MB so far), -u_z(A) {r['A']:.5f}, "
              f"-u_z(B) {r['B']:.5f}, COD {r['cod']:.6f}, max damage {r['damage_max']:.3f}", flush=True)
    sols = {}
    for cracked, lv in [(True, lv) for lv in levels] + [(False, 1)]:
        t0 = time.perf_counter()
        s = sols[cracked] = ibeam_solid(lv, cracked)
        u = s.displacement([[0.0, 1000.0, 0.0], [40.0, 1000.0, 45.0]])
        print(f"solid level {lv} cracked={cracked}: {s.num_dofs:,} dofs, {time.perf_counter() - t0:.0f} s, "
              f"-u_z(A) {-u[0, 2]:.5f}, -u_z(B) {-u[1, 2]:.5f}, "
              f"COD at the PD points {_solid_cod(s, rows[cracked]['points']):.6f}"
              + (f", face COD(35, 45) {solid_face_cod(s, 35.0, 45.0, Y_CRACK):.6f}" if cracked else ""), flush=True)
    print("| S2 L9-PD | dx | FE dofs | PD dofs | -u_z(A) | solid | err % | -u_z(B) | solid | err % | COD | solid "
          "| err % | time s |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for cracked in (False, True):
        r, s = rows[cracked], sols[cracked]
        u = s.displacement([[0.0, 1000.0, 0.0], [40.0, 1000.0, 45.0]])
        a_s, b_s = -u[0, 2], -u[1, 2]
        c_s = _solid_cod(s, r["points"])
        cod = (f"{r['cod']:.5f} | {c_s:.5f} | {100 * (r['cod'] / c_s - 1):+.2f}" if cracked
               else f"({r['cod']:.1e}) | ({c_s:.1e}) | ")
        grid = f"{dx:g}" if r["cap_dx"] == dx else f"{dx:g} (cap {r['cap_dx']:g})"
        print(f"| {'cracked' if cracked else 'uncracked'} | {grid} | {r['fe_dofs']:,} | {r['pd_dofs']:,} | "
              f"{r['A']:.5f} | {a_s:.5f} | {100 * (r['A'] / a_s - 1):+.2f} | {r['B']:.5f} | {b_s:.5f} | "
              f"{100 * (r['B'] / b_s - 1):+.2f} | {cod} | {r['time']:.0f} |", flush=True)


if __name__ == "__main__":
    what = sys.argv[1] if len(sys.argv) > 1 else "plate"
    quick = "--quick" in sys.argv
    if what == "plate":
        run_plate(quick)
    elif what == "ibeam":
        run_ibeam(quick)
    else:
        raise SystemExit(f"bench_cracks.py: unknown table {what!r}; expected 'plate' or 'ibeam'.")
