"""PD zones for any Poisson ratio: LPS zones in beams of nu != 1/4 (S1, S2, S3) and near incompressibility.

Parts (all measured in one run; docs/results.md, "PD zones for any Poisson ratio"):

* ``s1``: S1 (L9, dx = 1, delta = 3 dx) with nu = 0.25, 0.3, 0.33, 0.45 and 0.49 in beam and
  LPS zone (node and cell layout, the default position-aware and the ghost surface; the
  weighted-volume surface at 0.33 beside): the
  Poisson ratio measured in the zone's middle (-eps_xx / eps_yy of the particles' nonlocal
  strains, :func:`~dolfinx_pdcuf.peridynamics.fields.pd_strain`, over 48 <= y <= 52) in the
  interior (a horizon from the lateral faces), over the whole section and in the face layer;
  the axial strain against sigma / E; the tip against pure L9; and S1's own measure
  (:func:`~dolfinx_pdcuf.studies.measures.measured_nu`: u_x of the outermost particles, face to
  face, over eps_yy between the layers at y = 45 and 55); the interface kink
  (:func:`~dolfinx_pdcuf.studies.measures.kink`: axial strain between the last tied and the
  first free layer over the mid-zone strain). Beside it the bond-based zone at nu = 1/4 and
  at nu = 0.33 (``poisson_mismatch="allow"``).
* ``s2``, ``s3``: S2 and S3 with nu = 0.33 (E unchanged): pure L9, L9 with LPS zones, L9 with
  bond-based zones (the mismatch allowed) and the 3D dolfinx solid of nu = 0.33
  (:func:`~dolfinx_pdcuf.studies.sweep.solid_reference`) at A, B (and C). ``--rows`` picks the
  PD rows (``lps-ghost``: the ghost surface), ``--m`` the horizon, ``--elements`` and
  ``--le-mesh`` the beam's B4 elements and L9 section mesh (the solid is the same).
* ``nearly``: S1 with LPS (both surfaces) at nu = 0.25 ... 0.49: iterations of the condensed multigrid route
  ("condensed-gmg") against the direct KKT solve, and the spectrum of K^PD of a free LPS cube
  (8 x 8 x 8 particles, dx = 1, m = 3, dense): lambda_max / lambda_7 (the first six are the
  rigid-body modes).

* ``s3zones`` (not in the default run): S3 with one PD zone at a time (skin only, stringer
  only, both) against pure L9: which zone carries the error at B.
* ``plate`` (not in the default run): a free PD plate of the S3 skin's thickness (4 mm, dx =
  2, 1, 2/3, 1/2: 2, 4, 6, 8 particle layers; m = 3 and 2): the energy of the exact stretch,
  pure-bending and twist fields over the continuum's, away from the plate's edges.

Run: .venv/bin/python benchmarks/bench_poisson.py [--parts s1,s2,s3,s3zones,plate,nearly] [--dx 2]
[--m 3] [--rows lps,lps-ghost,lps-wv,bond-based] [--elements N] [--le-mesh H] [--solid quick|full]
"""

from __future__ import annotations

import argparse
import itertools
import resource
import time
from dataclasses import replace
from functools import partial

import numpy as np

import dolfinx_pdcuf as pc
from dolfinx_pdcuf.coupling.routes import solve_condensed_gmg
from dolfinx_pdcuf.peridynamics import Box, PDBlock, PDZone
from dolfinx_pdcuf.peridynamics.fields import pd_strain
from dolfinx_pdcuf.scene.builder import build
from dolfinx_pdcuf.scene.builtin import E_PAPER, bar_scene, ibeam_scene, panel_scene, solid_section
from dolfinx_pdcuf.studies.measures import kink, measured_nu
from dolfinx_pdcuf.studies.rows import add_errors, reference_row, relative_change, run_row
from dolfinx_pdcuf.studies.sweep import solid_reference

#: Solid meshes (section cell size, axial layer thickness): the demos' full and quick sizes.
SOLID = {"ibeam": {"full": (5.0, 10.0), "quick": (10.0, 20.0)},
         "panel": {"full": (2.0, 10.0), "quick": (4.0, 10.0)}}


def _peak_gb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6


# --------------------------------------------------------------------------- S1
#: The PD materials of the tables: LPS with its default surface treatment (position-aware weights),
#: with the ghost completion of the families (surface "ghost") and with the weighted volume m_i
#: alone; bond-based (its nu = 1/4 allowed in a beam of another nu).
MATERIALS = {"lps": "lps", "lps-ghost": {"model": "lps", "surface": "ghost"},
             "lps-wv": {"model": "lps", "surface": "weighted-volume"}, "bond-based": "bond-based"}


def s1_poisson(nu: float, material: str = "lps", layout: str = "node", dx: float = 1.0) -> dict[str, float]:
    """S1 with beam and zone of Poisson ratio nu: the measured ratios in the zone's middle."""
    mismatch = "allow" if material == "bond-based" and nu != 0.25 else "error"
    case = bar_scene("L9", dx=dx, m=3.0, layout=layout, nu=nu, pd_material=MATERIALS[material],
                     poisson_mismatch=mismatch)
    model = build(case.scene)
    sol = model.solve()
    fe = build(bar_scene("L9", nu=nu, with_pd=False).scene).solve().fe
    block = model.blocks[0]
    x = block.x
    eps = pd_strain(block, sol.pd_displacement(0))
    delta = 3.0 * dx
    mid = np.abs(x[:, 1] - 50.0) <= 2.0 + 1e-9
    lat = np.max(np.abs(x[:, [0, 2]]), axis=1)
    sets = {"interior": mid & (lat <= 5.0 - delta + 1e-9), "section": mid, "faces": mid & (lat >= 5.0 - dx + 1e-9)}
    out: dict[str, float] = {"pd_dofs": model.pd_dofs,
                             "nu_S1": measured_nu(x, sol.pd_displacement(0))}  # docs/scenes.md: face to face
    for k, sel in sets.items():
        e = eps[sel]
        out[f"nu_{k}"] = float(-0.5 * (e[:, 0].mean() + e[:, 2].mean()) / e[:, 1].mean())
    out["eps_yy/(sigma/E)"] = float(eps[sets["interior"], 1].mean() / (100.0 / 100.0 / E_PAPER))
    tip = [[0.0, 100.0, 0.0]]
    out["tip vs L9 %"] = relative_change(float(sol.fe.displacement(tip)[0, 1]), float(fe.displacement(tip)[0, 1]))
    out["L9 tip / (sigma L / E)"] = float(fe.displacement(tip)[0, 1]) / (100.0 / E_PAPER)
    y_tied = float(x[x[:, 1] <= 40.0 + 1e-9, 1].max())  # the last tied layer (the beam ends at y = 40)
    out["kink"] = kink(x, sol.pd_displacement(0), y_tied, 50.0, side=+1)
    return out


def part_s1() -> None:
    print("\nS1 (L9, dx = 1, m = 3; lps: LPS with its default position-aware surface weights, lps-ghost: the "
          "families completed by ghost bonds, lps-wv: the weighted volume alone): Poisson ratio in the PD zone's "
          "middle (48 <= y <= 52), -eps_xx / eps_yy")
    print(f"{'nu':>5} {'material':>10} {'layout':>6} {'PD dofs':>8} {'S1 nu':>7} {'interior':>9} {'section':>8} "
          f"{'faces':>7} {'eps/(s/E)':>9} {'kink':>6} {'tip vs L9 %':>11} {'L9/(sL/E)':>9}")
    rows = [(nu, mat, layout) for mat in ("lps", "lps-ghost") for layout in ("node", "cell")
            for nu in (0.25, 0.3, 0.33, 0.45, 0.49)]
    rows += [(0.33, "lps-wv", "node"), (0.33, "lps-wv", "cell"), (0.25, "bond-based", "node"),
             (0.25, "bond-based", "cell"), (0.33, "bond-based", "node"), (0.33, "bond-based", "cell")]
    for nu, mat, layout in rows:
        t = time.perf_counter()
        r = s1_poisson(nu, mat, layout)
        print(f"{nu:5.2f} {mat:>10} {layout:>6} {r['pd_dofs']:8d} {r['nu_S1']:7.4f} {r['nu_interior']:9.4f} "
              f"{r['nu_section']:8.4f} {r['nu_faces']:7.4f} {r['eps_yy/(sigma/E)']:9.4f} {r['kink']:6.3f} "
              f"{r['tip vs L9 %']:11.3f} {r['L9 tip / (sigma L / E)']:9.4f}   ({time.perf_counter() - t:.0f} s)",
              flush=True)


# --------------------------------------------------------------------------- S2, S3
#: The PD rows of S2 and S3 (``--rows``) and their labels.
ROW_LABELS = {"lps": "L9-PD LPS", "lps-ghost": "L9-PD LPS-ghost", "lps-wv": "L9-PD LPS-wv",
              "bond-based": "L9-PD bond-based"}


def part_beam(name: str, nu: float, dx: float, solid: str,
              pd_rows: tuple[str, ...] = ("lps", "lps-wv", "bond-based"), m: float = 3.0,
              n_elements: int | None = None, le_mesh_size: float | None = None) -> None:
    """Pure L9, L9 + LPS zones, L9 + bond-based zones (mismatch allowed), the 3D solid; one table."""
    factory = {"ibeam": ibeam_scene, "panel": panel_scene}[name]
    beam = {k: v for k, v in (("n_elements", n_elements), ("le_mesh_size", le_mesh_size)) if v is not None}
    factory = partial(factory, **beam)
    rows = [run_row(partial(factory, "L9", nu=nu, with_pd=False), label="L9")]
    for key in pd_rows:  # one PD model at a time: at dx = 1 the LPS K of S3 alone is 2.6 GB (BSR)
        kw = {"poisson_mismatch": "allow"} if key == "bond-based" else {"pd_material": MATERIALS[key]}
        rows.append(run_row(partial(factory, "L9", dx=dx, m=m, nu=nu, **kw), label=ROW_LABELS[key]))
        print(f"  {ROW_LABELS[key]}: peak RSS so far {_peak_gb():.2f} GB", flush=True)
    case = factory("L9", nu=nu, with_pd=False)
    h, ax = SOLID[name][solid]
    t = time.perf_counter()
    ref_sol = solid_reference(case, solid_section(name, h, nu=nu), axial_size=ax)
    ref = reference_row("3D solid (Q2)", case, ref_sol)
    ref["time_total"] = time.perf_counter() - t
    add_errors(rows + [ref], ref["quantities"])
    pure = rows[0]["quantities"]
    qn = list(ref["quantities"])
    print(f"\n{'S2' if name == 'ibeam' else 'S3'} with nu = {nu} (E = {E_PAPER:g}), PD dx = {dx}, m = {m:g}, "
          f"beam {beam or 'as the scene'}; solid {solid} (section cells {h:g}, layers {ax:g})")
    head = " ".join(f"{q:>12} {'err %':>7} {'vs L9 %':>7}" for q in qn)
    print(f"{'model':>17} {'FE dofs':>8} {'PD dofs':>8} {head} {'time s':>7}  mismatch")
    for r in rows + [ref]:
        if r["status"] != "ok":
            print(f"{r['label']:>17} failed in {r['phase']}: {r['failure']}")
            continue
        cells = " ".join(f"{r['quantities'][q]:12.6g} {100 * r['errors'][q]:+7.2f} "
                         f"{relative_change(r['quantities'][q], pure[q]):+7.2f}" for q in qn)
        print(f"{r['label']:>17} {r.get('fe_dofs', 0):8d} {r.get('pd_dofs', 0):8d} {cells} "
              f"{r.get('time_total', float('nan')):7.1f}  {r.get('poisson_mismatch', '')}", flush=True)


def part_s3_zones(nu: float, dx: float, pd_rows: tuple[str, ...]) -> None:
    """S3 with one PD zone at a time (skin only, stringer only, both): each zone's share of the error."""
    print(f"\nS3 with nu = {nu}, PD dx = {dx}, m = 3: one zone at a time, against pure L9 (the other zone's "
          "footprint stays beam)")
    pure = run_row(partial(panel_scene, "L9", nu=nu, with_pd=False), label="L9")["quantities"]
    qn = list(pure)
    print(f"{'zones':>21} {'material':>10} {'PD dofs':>8} " + " ".join(f"{q + ' vs L9 %':>20}" for q in qn)
          + f" {'time s':>7}")
    for key in pd_rows:
        kw = {"poisson_mismatch": "allow"} if key == "bond-based" else {"pd_material": MATERIALS[key]}
        for keep in (("skin_pd",), ("stringer_pd",), ("skin_pd", "stringer_pd")):
            case = panel_scene("L9", dx=dx, nu=nu, **kw)
            scene = replace(case.scene, zones=tuple(z for z in case.scene.zones if z.name in keep))
            r = run_row(replace(case, scene=scene), label=key)
            q = r["quantities"]
            print(f"{' + '.join(keep):>21} {key:>10} {r['pd_dofs']:8d} "
                  + " ".join(f"{relative_change(q[n], pure[n]):+20.2f}" for n in qn)
                  + f" {r['time_total']:7.1f}", flush=True)


def plate_fields(x: np.ndarray, nu: float, t: float) -> dict[str, tuple[np.ndarray, float]]:
    """Exact homogeneous-material fields of a plate 0 <= z <= t (zeta = z - t / 2), unit amplitude.

    Each is (u (N, 3), mean energy density over the thickness / E): stretch (uniaxial stress
    along y) eps_yy = 1 (W = E / 2); pure bending (uniaxial stress E zeta) eps_yy = zeta, u = (-nu x zeta, y zeta,
    -(y^2 + nu zeta^2 - nu x^2) / 2) (W = E zeta^2 / 2, mean E t^2 / 24); the plate's twist
    eps_xy = -zeta, u = (-y zeta, -x zeta, x y) (W = 2 G zeta^2, mean G t^2 / 6, G = E / (2 (1 + nu))).
    """
    X, Y, z = x[:, 0], x[:, 1], x[:, 2] - 0.5 * t
    stretch = np.stack([-nu * X, Y, -nu * z], axis=1)
    bend = np.stack([-nu * X * z, Y * z, -0.5 * (Y**2 + nu * z**2 - nu * X**2)], axis=1)
    twist = np.stack([-Y * z, -X * z, X * Y], axis=1)
    return {"stretch": (stretch, 0.5), "bending": (bend, t**2 / 24.0), "twist": (twist, t**2 / (12.0 * (1.0 + nu)))}


def part_plate(nu: float) -> None:
    """A free PD plate of the skin's thickness (4 mm): energy of exact stretch / bending / twist fields."""
    t = 4.0
    print(f"\nFree PD plate 0 <= z <= {t:g} (the S3 skin's thickness), cell layout, m = 3 and 2: energy of the "
          "particles more than a horizon from the plate's edges over the continuum's, for the exact fields")
    print(f"{'m':>3} {'dx':>5} {'layers':>6} {'material':>10} {'nu':>5} {'stretch':>8} {'bending':>8} {'twist':>8}")
    for m, dx in itertools.product((3.0, 2.0), (2.0, 1.0, 2.0 / 3.0, 0.5)):
        delta = m * dx
        L = max(24.0, 8.0 * delta)
        for key in ("lps", "lps-ghost", "lps-wv", "bond-based"):
            mnu = 0.25 if key == "bond-based" else nu
            mat = key if key == "bond-based" else {"model": "lps", **(MATERIALS[key] if key != "lps" else {}),
                                                   "nu": nu}
            blk = PDBlock(PDZone(Box((0.0, 0.0, 0.0), (L, L, t)), dx=dx, E=E_PAPER, m=m, material=mat))
            x = blk.x
            mid = np.all(np.abs(x[:, :2] - 0.5 * L) <= 0.5 * L - delta - 1e-9, axis=1)
            V = blk.volume[mid]
            ratios = []
            for u, w_mean in plate_fields(x - [0.5 * L, 0.5 * L, 0.0], mnu, t).values():
                W = blk.energy_density(u.reshape(-1))[mid]
                ratios.append(float((W * V).sum() / (V.sum() * E_PAPER * w_mean)))
            print(f"{m:3g} {dx:5.2f} {round(t / dx):6d} {key:>10} {mnu:5.2f} " + " ".join(f"{r:8.4f}" for r in ratios),
                  flush=True)


# --------------------------------------------------------------------------- near incompressibility
def cube_spectrum(nu: float, surface: str = "position-aware") -> tuple[float, float]:
    """lambda_max / lambda_7 of K^PD of a free LPS cube 8 x 8 x 8 (dense), and lambda_6 / lambda_max."""
    block = PDBlock(PDZone(Box((0, 0, 0), (8, 8, 8)), dx=1.0, E=E_PAPER, m=3.0,
                           material={"model": "lps", "nu": nu, "surface": surface}))
    ev = np.linalg.eigvalsh(block.stiffness_scipy().toarray())
    return float(ev[-1] / ev[6]), float(abs(ev[5]) / ev[-1])


def part_nearly() -> None:
    print("\nNear incompressibility: S1 (L9, dx = 1, m = 3, LPS zone, beam of the same nu); iterations of CG "
          "with GMG (the default hierarchy: 2 levels here; and a deeper one, coarse PD level <= 1,000 dofs) and "
          "with GAMG; tip against KKT + MUMPS")
    print(f"{'nu':>5} {'surface':>14} {'lmax/l7 cube':>12} {'gmg its':>7} {'gmg3 its':>8} {'levels':>6} "
          f"{'gamg its':>8} {'max |du|/u':>10} {'kkt s':>6} {'gmg3 s':>6} {'tip vs L9 %':>11}")
    tip = [[0.0, 100.0, 0.0]]
    for surface, nu in itertools.product(("position-aware", "ghost"), (0.25, 0.33, 0.45, 0.49)):
        cond, _ = cube_spectrum(nu, surface)
        model = build(bar_scene("L9", dx=1.0, m=3.0, nu=nu, pd_material={"model": "lps", "surface": surface}).scene)
        t = time.perf_counter()
        uk = float(model.solve("kkt").fe.displacement(tip)[0, 1])
        tk = time.perf_counter() - t
        its, diffs, tg3, nlev = {}, [], float("nan"), 0
        for key, run in (("gmg", lambda: model.solve("condensed-gmg").hybrid),
                         ("gmg3", lambda: solve_condensed_gmg(model.hybrid, multigrid={"coarse_pd_dofs": 1000})),
                         ("gamg", lambda: model.solve("condensed-gamg").hybrid)):
            t = time.perf_counter()
            try:
                hs = run()
            except pc.PDCUFError as e:  # a failed solve is a result here
                print(f"  nu = {nu}: {key} failed: {e}")
                its[key] = -1
                continue
            if key == "gmg3":
                tg3 = time.perf_counter() - t
                nlev = sum(1 for k in hs.info.dofs if k.startswith("mg_level"))
            its[key] = int(hs.info.solve.iterations)
            diffs.append(abs(float(hs.beam_solution().displacement(tip)[0, 1]) - uk) / abs(uk))
        ufe = float(build(bar_scene("L9", nu=nu, with_pd=False).scene).solve().fe.displacement(tip)[0, 1])
        print(f"{nu:5.2f} {surface:>14} {cond:12.4g} {its['gmg']:7d} {its['gmg3']:8d} {nlev:6d} {its['gamg']:8d} "
              f"{max(diffs, default=float('nan')):10.2e} {tk:6.1f} {tg3:6.1f} {relative_change(uk, ufe):11.3f}",
              flush=True)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--parts", default="s1,s2,s3,nearly", help="comma-separated: s1, s2, s3, s3zones, plate, nearly")
    ap.add_argument("--dx", type=float, default=2.0, help="PD grid spacing of S2 and S3 (the trade-off's 2)")
    ap.add_argument("--nu", type=float, default=0.33, help="Poisson ratio of S2 and S3")
    ap.add_argument("--solid", choices=("quick", "full"), default="quick", help="3D solid mesh of S2 and S3")
    ap.add_argument("--rows", default="lps,lps-wv,bond-based",
                    help="comma-separated PD rows of S2, S3 and s3zones: lps, lps-ghost, lps-wv, bond-based")
    ap.add_argument("--m", type=float, default=3.0, help="horizon of S2 and S3 in grid spacings")
    ap.add_argument("--elements", type=int, default=None,
                    help="B4 elements along S2 / S3 (default: the scene's, 10 / 6)")
    ap.add_argument("--le-mesh", type=float, default=None,
                    help="L9 section mesh size of S2 / S3 (default: the scene's, 5 / 4)")
    args = ap.parse_args()
    rows = tuple(r.strip() for r in args.rows.split(",") if r.strip())
    if not rows or set(rows) - set(ROW_LABELS):
        raise SystemExit(f"--rows {args.rows!r}: expected a comma-separated subset of {list(ROW_LABELS)}")
    t0 = time.perf_counter()
    parts = [p.strip() for p in args.parts.split(",") if p.strip()]
    for p in parts:
        if p == "s1":
            part_s1()
        elif p in ("s2", "s3"):
            part_beam("ibeam" if p == "s2" else "panel", args.nu, args.dx, args.solid, rows, args.m, args.elements,
                      args.le_mesh)
        elif p == "plate":
            part_plate(args.nu)
        elif p == "s3zones":
            part_s3_zones(args.nu, args.dx, rows)
        elif p == "nearly":
            part_nearly()
        else:
            raise SystemExit(f"unknown part {p!r}; expected s1, s2, s3, s3zones, plate, nearly")
    print(f"\ntotal {time.perf_counter() - t0:.0f} s, peak RSS {_peak_gb():.2f} GB")


if __name__ == "__main__":
    main()
