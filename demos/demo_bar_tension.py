# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: light
#       format_version: '1.5'
#       jupytext_version: 1.19.8
#   kernelspec:
#     display_name: Python 3 (ipykernel)
#     language: python
#     name: python3
# ---

# # Bar in tension: peridynamics glued to CUF beams (scene S1, paper Table 1)
#
# A square bar 10 x 10 x 100 (mm), clamped at $y = 0$ and pulled by 100 N (1 MPa) at
# $y = 100$. The middle, $40 \le y \le 60$, is 3D bond-based peridynamics (PD) on a grid of
# spacing $dx = 1$; the rest are two CUF beams of ONE B2 element each. The two are glued by
# Lagrange multipliers $\boldsymbol\lambda_k$ at the tied particles $k$:
#
# $$ \begin{bmatrix} K & B^T \\ B & 0 \end{bmatrix}
#    \begin{bmatrix} U \\ \boldsymbol\lambda \end{bmatrix} =
#    \begin{bmatrix} F \\ 0 \end{bmatrix}, \qquad
#    B_k\,U = \mathbf u_k^{PD} - F_\tau(x_k, z_k)\,N_i(y_k)\,\mathbf u_{\tau i}. $$
#
# The quantity of the paper's Table 1 is the Poisson ratio measured in the PD zone,
# $\nu = -\varepsilon_{xx}/\varepsilon_{yy}$ (the scenes page of the docs gives the stencil).
#
# **What to expect.** Bond-based PD is bound to $\nu = 1/4$ in the *continuum*; the
# discrete simple-cubic lattice is cubic, not isotropic, and its own uniaxial Poisson ratio
# along a grid axis (`nu_bulk` below, from a periodic bulk cell) is 0.222 at $\delta = 2$
# and 0.278 at $\delta = 3$ without partial volumes. The measured $\nu$ follows that lattice
# value (plus a small surface effect), not the beam kinematics: with the full 3D law, CUF
# TE1 contains the uniform in-plane stretch $u_x = x\,u_{x2}$, so its section is *not*
# rigid, and in this symmetric scene TE1 and one L4 element give the same solution to
# round-off; L9 differs by less than 0.002. The paper's explanation of its TE1 column
# (a rigid section) is tested by the rigid-section rows (the in-plane linear terms of TE1
# fixed: Euler-Bernoulli/Timoshenko kinematics, torsion-free here). Measured here, the rigid
# section *raises* $\nu$ by about 0.005 at both horizons (it restrains the contraction of
# the end layers), while the paper's TE1 is below L4 at $\delta = 2$ and above it at
# $\delta = 3$: a rigid section does not explain the paper's column either. The isotropic
# calibration of the PD lattice (per-shell micro-modulus weights with $C_{11} = 3C_{12}$
# and the continuum $E$) brings the bulk to $\nu = 0.25$ for every horizon; what remains in
# the bar (+0.005 at $\delta = 2$, +0.018 at $\delta = 3$) is the surface effect of a
# zone only 10 particles wide, most of whose particles lie within a horizon of a free face.
#
# The tip displacement is compared with the series spring of the three parts,
# $u = \sigma\,(80/E + 20\,A/(A_{PD} E_{PD}))$, with $E_{PD}$ the lattice's axial modulus
# and $A_{PD}$ = (particles per layer) $dx^2$ (121 mm$^2$ in the node layout: its particles
# carry $dx^3$ each, so the node layout is 21 % too stiff in this bar, the paper's layout).
#
# Run: `python demos/demo_bar_tension.py [output folder] [--quick]`.

# +
from __future__ import annotations

import json
import time

import numpy as np
from mpi4py import MPI

from dolfinx_pdcuf.io.xdmf import write_scene
from dolfinx_pdcuf.scene.builder import build
from dolfinx_pdcuf.scene.builtin import bar_scene
from dolfinx_pdcuf.studies.demo import demo_options, show_figures
from dolfinx_pdcuf.studies.measures import (
    kink,
    layer_profile,
    measured_nu,
    uniform_deviation,
)

args = demo_options("demo_bar_tension", "S1: a PD bar between two CUF beams",
                    "fewer rows (used by the tests)")
out = args.out
# Under mpiexec every rank builds the scenes and the coupled systems are distributed over them;
# the results are the same on every rank, and rank 0 prints and writes them.
comm = MPI.COMM_WORLD
say = print if comm.rank == 0 else (lambda *a, **k: None)

E = 1.0e4  # the paper's material for FE and PD (dolfinx_pdcuf.scene.builtin.E_PAPER)
PAPER = {("TE1", 2): 0.223, ("TE1", 3): 0.261, ("L4", 2): 0.243, ("L4", 3): 0.250,
         ("L9", 2): 0.244, ("L9", 3): 0.251}
# -

# ## The scene
#
# `dolfinx_pdcuf.scene.builtin.bar_scene` builds it through the public API: one beam part over
# $[0, 100]$ with element ends at 0, 40, 60, 100; the PD zone takes
# the whole section over $[40, 60]$, so the scene builder splits the beam into two beams
# of one B2 element each. The section carries the zone as a footprint. The interface is
# the paper's (`"face"`: the particles on the faces $y = 40$ and $y = 60$ are tied) or
# our default (`"layer"`: the PD zone reaches one horizon into each beam and that layer is
# tied, bonds among tied particles dropped).

# +
def run(label: str, kin: str, m: float, interface: str, **kw) -> dict:
    t0 = time.perf_counter()
    model = build(bar_scene(kin, m, interface=interface, **kw).scene, comm)
    sol = model.solve()
    block = model.blocks[0]
    x, u = block.x, sol.pd_displacement(0)
    tied_last = 40.0
    forces = [float(sol.hybrid.interface_force(i)[1]) for i in range(len(model.ties))]
    u_tip = float(sol.fe.displacement([[0.0, 100.0, 0.0]])[0, 1])
    a_pd = block.volume[np.abs(x[:, 1] - 50.0) < 1e-9].sum() / 1.0  # layer volume / dx = area
    if a_pd == 0.0:  # cell layout: the layer nearest the middle
        mid = x[np.argmin(np.abs(x[:, 1] - 50.0)), 1]
        a_pd = block.volume[np.abs(x[:, 1] - mid) < 1e-9].sum() / 1.0
    rec = {"model": label, "kinematics": kin, "delta": m, "interface": interface,
           "layout": kw.get("layout", "node"), "rule": kw.get("partial_volume", "none"),
           "fe_dofs": model.fe_dofs, "pd_dofs": model.pd_dofs,
           "nu": measured_nu(x, u), "nu_bulk": block.nu_bulk,
           "kink": kink(x, u, tied_last, 50.0, side=+1),
           "uy_dev": uniform_deviation(x, u, 40.0, 60.0),
           "interface_forces": forces, "u_tip": u_tip,
           "u_tip_analytic": 80.0 / E + 20.0 * 100.0 / (a_pd * block.E_bulk),  # 1 MPa, series springs
           "time_s": time.perf_counter() - t0, "_x": x, "_u": u, "_sol": sol}
    rec["err_pct"] = 100.0 * (rec["nu"] - 0.25) / 0.25
    rec["paper_nu"] = PAPER.get((kin, int(m))) if interface == "face" and not kw.get("rigid_section") else None
    return rec
# -

# ## Table 1, the paper's layout (grid nodes, face tie, no partial volumes)

# +
rows = []
kins = ["TE1", "L4", "L9"]
for m in (2.0, 3.0):
    for kin in kins:
        rows.append(run(f"{kin}-PD", kin, m, "face"))
    rows.append(run("TE1-PD rigid section", "TE1", m, "face", rigid_section=True))


def show(title: str, rs: list[dict]) -> None:
    say(f"\n{title}")
    say(f"{'model':>22} {'delta':>5} {'itf':>5} {'layout':>6} {'rule':>6} {'FE dofs':>7} {'PD dofs':>7} "
          f"{'nu':>7} {'err %':>6} {'paper':>6} {'nu_bulk':>7} {'kink':>5} {'uy dev':>6} {'tip/an':>6} {'s':>5}")
    for r in rs:
        paper = f"{r['paper_nu']:.3f}" if r["paper_nu"] is not None else "-"
        say(f"{r['model']:>22} {r['delta']:5.0f} {r['interface']:>5} {r['layout']:>6} {r['rule']:>6} "
              f"{r['fe_dofs']:7d} {r['pd_dofs']:7d} {r['nu']:7.4f} {r['err_pct']:6.1f} {paper:>6} "
              f"{r['nu_bulk']:7.4f} {r['kink']:5.2f} {r['uy_dev']:6.4f} {r['u_tip'] / r['u_tip_analytic']:6.3f} "
              f"{r['time_s']:5.2f}")


show("Table 1 (paper layout): nu in the PD zone", rows)
# -

# ## Our default interface, both grid layouts, partial volumes, the isotropic calibration
#
# The tied layer one horizon thick removes the interface kink (strain next to the
# interface over mid-zone strain) that the face tie leaves; $\nu$ barely moves. `uy dev` is
# the largest deviation of the layer-averaged $u_y$ from the zone's own uniform field
# (fitted over the middle half of the zone), over the zone's elongation. Variant (c), an
# overlap of two horizons, all tied, is no better than one horizon: one horizon is what the
# PD boundary condition needs, so "layer" is the default. Cell-centred
# particles (volumes summing exactly to the zone) need the layer: no particle sits on the
# faces.

# +
more = []
variants = [("none", False), ("linear", False), ("none", True)]
layouts = ["node"] if args.quick else ["node", "cell"]
for m in (2.0, 3.0):
    for layout in layouts:
        for rule, iso in variants:
            for kin in (["TE1"] if args.quick else ["TE1", "L9"]):
                tag = f"{kin}-PD {'iso' if iso else rule}"
                more.append(run(tag, kin, m, "layer", layout=layout, partial_volume=rule,
                                isotropic_calibration=iso))
for m in (2.0, 3.0):  # variant (c): an overlap of two horizons, all of it tied
    more.append(run("TE1-PD overlap 2 delta", "TE1", m, "overlap"))
show("Default interface (layer one horizon thick) and the overlap variant (c)", more)
# -

# ## Axial displacement along the bar axis (paper Fig. 6)
#
# FE along the axis of both beams, PD as the section-averaged $u_y$ of every particle
# layer: the face tie shows the interface distortion, the layer tie does not.

# +
records = [{k: v for k, v in r.items() if not k.startswith("_")} for r in rows + more]
try:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(11, 4))
    for r in (rows[0], next(q for q in more if q["kinematics"] == "TE1" and q["delta"] == 2.0)):
        sol = r["_sol"]
        for y0, y1 in ((0.0, 40.0), (60.0, 100.0)):
            P, U = sol.fe.along_line([0.0, y0, 0.0], [0.0, y1, 0.0], 21)
            ax.plot(P[:, 1], U[:, 1], "k-", lw=1)
        ys, uy = layer_profile(r["_x"], r["_u"])
        lab = f"{r['interface']} tie, delta = {r['delta']:.0f}"
        ax.plot(ys, uy, "o", ms=3, label=f"PD layers, {lab}")
        e = np.diff(uy) / np.diff(ys)
        ym = 0.5 * (ys[1:] + ys[:-1])
        ax2.plot(ym, e / e[np.argmin(np.abs(ym - 50.0))], "o-", ms=3, label=lab)
    ax.set_xlabel("y [mm]")
    ax.set_ylabel("u_y [mm]")
    ax.set_title("S1: FE (lines) and PD (markers)")
    ax.legend()
    ax2.set_xlabel("y [mm]")
    ax2.set_ylabel("layer strain / mid-zone strain")
    ax2.set_title("interface distortion in the PD zone")
    ax2.legend()
    fig.tight_layout()
    if comm.rank == 0:
        fig.savefig(out / "bar_uy.png", dpi=120)
except ImportError:
    say("matplotlib not installed: no PNG written")
write_scene(next(q for q in more if q["kinematics"] == "TE1" and q["delta"] == 2.0)["_sol"], out / "TE1-PD_layer",
            comm=comm)
if comm.rank == 0:
    (out / "results.json").write_text(json.dumps(records, indent=1))
say(f"\nwrote {out / 'results.json'}, {out / 'bar_uy.png'} and {out / 'TE1-PD_layer'}/*.xdmf")
show_figures(out / "bar_uy.png")  # in a notebook only (the docs)
# -
