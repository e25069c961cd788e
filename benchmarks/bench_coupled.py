"""Coupled PD-CUF solves: direct KKT vs condensed CG + GAMG, and where they cross.

Bars of scene S1 type (TE1 beams, PD zone over the whole section, m = 3, dx = 1,
layer tie) with growing PD zones; for each size the three routes of
:meth:`dolfinx_pdcuf.scene.builder.SceneModel.solve` are timed in the same run and checked to agree.
The crossover sets :data:`dolfinx_pdcuf.scene.builder.DIRECT_MAX_PD_DOFS`.

Run: .venv/bin/python benchmarks/bench_coupled.py [--max-direct 200000]
"""

from __future__ import annotations

import argparse
import resource
import time

import numpy as np

import dolfinx_pdcuf as pc
from dolfinx_pdcuf.scene.builder import build
from dolfinx_pdcuf.scene.types import BeamPart, PDPart, Scene


def scene(a: float, lz: float) -> Scene:
    mat = pc.IsotropicMaterial(1e4, 0.25)
    h = a / 2
    sec = pc.CrossSection.rectangle(a, a, mat, element="L4", n=(1, 1), footprints={"pd": pc.Rect(-h, h, -h, h)})
    y0, y1 = 40.0, 40.0 + lz
    L = y1 + 40.0
    return Scene((BeamPart("bar", sec, "TE1", (0.0, y0, y1, L), "B2"),),
                 (PDPart("pd", (-h, y0, -h), (h, y1, h), 1.0, 1e4, m=3),),
                 (pc.Clamp(0.0),), (pc.SurfaceTraction(L, None, total_force=(0, 100.0, 0)),))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--max-direct", type=int, default=200_000, help="skip direct routes above this many PD dofs")
    args = ap.parse_args()
    cases = [(10.0, 20.0), (10.0, 60.0), (20.0, 40.0), (20.0, 100.0), (30.0, 100.0)]
    print(f"{'section':>8} {'zone L':>6} {'PD dofs':>8} {'kkt s':>7} {'chol s':>7} {'gamg s':>7} {'its':>4} "
          f"{'gamg/kkt':>8} {'max rel diff':>12}")
    for a, lz in cases:
        model = build(scene(a, lz))
        res = {}
        for route in ("kkt", "condensed", "condensed-gamg"):
            if route != "condensed-gamg" and model.pd_dofs > args.max_direct:
                continue
            t = time.perf_counter()
            sol = model.solve(route=route)
            res[route] = (time.perf_counter() - t, sol)
        ref = res.get("kkt", res["condensed-gamg"])[1].fe.U
        diff = max(float(np.abs(s.fe.U - ref).max() / np.abs(ref).max()) for _, s in res.values())
        g = res["condensed-gamg"]
        its = g[1].hybrid.info.solve.iterations if g[1].hybrid.info.solve else -1
        kkt = res.get("kkt", (float("nan"),))[0]
        cho = res.get("condensed", (float("nan"),))[0]
        print(f"{a:8.0f} {lz:6.0f} {model.pd_dofs:8d} {kkt:7.2f} {cho:7.2f} {g[0]:7.2f} {its:4d} "
              f"{g[0] / kkt:8.2f} {diff:12.2e}", flush=True)
    print(f"peak RSS {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6:.1f} GB")


if __name__ == "__main__":
    main()
