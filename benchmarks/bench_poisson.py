"""PD zones for any Poisson ratio: LPS zones in beams of nu != 1/4 (S1, S2, S3) and near incompressibility.

Parts (all measured in one run; docs/results.md, "PD zones for any Poisson ratio"):

* ``s1``: S1 (L9, dx = 1, delta = 3 dx) with nu = 0.25, 0.3, 0.33, 0.45 and 0.49 in beam and
  LPS zone (node and cell layout; the weighted-volume surface at 0.33 beside): the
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
  (:func:`~dolfinx_pdcuf.studies.sweep.solid_reference`) at A, B (and C).
* ``nearly``: S1 with LPS at nu = 0.25 ... 0.49: iterations of the condensed multigrid route
  ("condensed-gmg") against the direct KKT solve, and the spectrum of K^PD of a free LPS cube
  (8 x 8 x 8 particles, dx = 1, m = 3, dense): lambda_max / lambda_7 (the first six are the
  rigid-body modes).

Run: .venv/bin/python benchmarks/bench_poisson.py [--parts s1,s2,s3,nearly] [--dx 2] [--solid quick|full]
"""

from __future__ import annotations

import argparse
import resource
import time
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
#: The PD materials of the tables: LPS with its default surface treatment (position-aware weights)
#: and with the weighted volume m_i alone; bond-based (its nu = 1/4 allowed in a beam of another nu).
MATERIALS = {"lps": "lps", "lps-wv": {"model": "lps", "surface": "weighted-volume"}, "bond-based": "bond-based"}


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
    print("\nS1 (L9, dx = 1, m = 3; lps: LPS with its default position-aware surface weights, lps-wv: the "
          "weighted volume alone): Poisson ratio in the PD zone's middle (48 <= y <= 52), -eps_xx / eps_yy")
    print(f"{'nu':>5} {'material':>10} {'layout':>6} {'PD dofs':>8} {'S1 nu':>7} {'interior':>9} {'section':>8} "
          f"{'faces':>7} {'eps/(s/E)':>9} {'kink':>6} {'tip vs L9 %':>11} {'L9/(sL/E)':>9}")
    rows = [(nu, "lps", layout) for layout in ("node", "cell") for nu in (0.25, 0.3, 0.33, 0.45, 0.49)]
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
def part_beam(name: str, nu: float, dx: float, solid: str) -> None:
    """Pure L9, L9 + LPS zones, L9 + bond-based zones (mismatch allowed), the 3D solid; one table."""
    factory = {"ibeam": ibeam_scene, "panel": panel_scene}[name]
    rows = [run_row(partial(factory, "L9", nu=nu, with_pd=False), label="L9"),
            run_row(partial(factory, "L9", dx=dx, nu=nu, pd_material="lps"), label="L9-PD LPS"),
            run_row(partial(factory, "L9", dx=dx, nu=nu, pd_material=MATERIALS["lps-wv"]), label="L9-PD LPS-wv"),
            run_row(partial(factory, "L9", dx=dx, nu=nu, poisson_mismatch="allow"), label="L9-PD bond-based")]
    case = factory("L9", nu=nu, with_pd=False)
    h, ax = SOLID[name][solid]
    t = time.perf_counter()
    ref_sol = solid_reference(case, solid_section(name, h, nu=nu), axial_size=ax)
    ref = reference_row("3D solid (Q2)", case, ref_sol)
    ref["time_total"] = time.perf_counter() - t
    add_errors(rows + [ref], ref["quantities"])
    pure = rows[0]["quantities"]
    qn = list(ref["quantities"])
    print(f"\n{'S2' if name == 'ibeam' else 'S3'} with nu = {nu} (E = {E_PAPER:g}), PD dx = {dx}, m = 3; solid {solid} "
          f"(section cells {h:g}, layers {ax:g})")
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


# --------------------------------------------------------------------------- near incompressibility
def cube_spectrum(nu: float) -> tuple[float, float]:
    """lambda_max / lambda_7 of K^PD of a free LPS cube 8 x 8 x 8 (dense), and lambda_6 / lambda_max."""
    block = PDBlock(PDZone(Box((0, 0, 0), (8, 8, 8)), dx=1.0, E=E_PAPER, m=3.0, material={"model": "lps", "nu": nu}))
    ev = np.linalg.eigvalsh(block.stiffness_scipy().toarray())
    return float(ev[-1] / ev[6]), float(abs(ev[5]) / ev[-1])


def part_nearly() -> None:
    print("\nNear incompressibility: S1 (L9, dx = 1, m = 3, LPS zone, beam of the same nu); iterations of CG "
          "with GMG (the default hierarchy: 2 levels here; and a deeper one, coarse PD level <= 1,000 dofs) and "
          "with GAMG; tip against KKT + MUMPS")
    print(f"{'nu':>5} {'lmax/l7 cube':>12} {'gmg its':>7} {'gmg3 its':>8} {'levels':>6} {'gamg its':>8} "
          f"{'max |du|/u':>10} {'kkt s':>6} {'gmg3 s':>6} {'tip vs L9 %':>11}")
    tip = [[0.0, 100.0, 0.0]]
    for nu in (0.25, 0.33, 0.45, 0.49):
        cond, _ = cube_spectrum(nu)
        model = build(bar_scene("L9", dx=1.0, m=3.0, nu=nu, pd_material="lps").scene)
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
        print(f"{nu:5.2f} {cond:12.4g} {its['gmg']:7d} {its['gmg3']:8d} {nlev:6d} {its['gamg']:8d} "
              f"{max(diffs, default=float('nan')):10.2e} {tk:6.1f} {tg3:6.1f} {relative_change(uk, ufe):11.3f}",
              flush=True)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--parts", default="s1,s2,s3,nearly", help="comma-separated: s1, s2, s3, nearly")
    ap.add_argument("--dx", type=float, default=2.0, help="PD grid spacing of S2 and S3 (the trade-off's 2)")
    ap.add_argument("--nu", type=float, default=0.33, help="Poisson ratio of S2 and S3")
    ap.add_argument("--solid", choices=("quick", "full"), default="quick", help="3D solid mesh of S2 and S3")
    args = ap.parse_args()
    t0 = time.perf_counter()
    parts = [p.strip() for p in args.parts.split(",") if p.strip()]
    for p in parts:
        if p == "s1":
            part_s1()
        elif p in ("s2", "s3"):
            part_beam("ibeam" if p == "s2" else "panel", args.nu, args.dx, args.solid)
        elif p == "nearly":
            part_nearly()
        else:
            raise SystemExit(f"unknown part {p!r}; expected s1, s2, s3, nearly")
    print(f"\ntotal {time.perf_counter() - t0:.0f} s, peak RSS {_peak_gb():.2f} GB")


if __name__ == "__main__":
    main()
