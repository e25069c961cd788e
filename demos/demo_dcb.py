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

# # Double cantilever beam: quasi-static crack growth in a PD zone between CUF arms
#
# A double cantilever beam (DCB) in mode I: width $b = 3$, arms $h = 3$ thick (total
# height $2h$), length 70 (mm), clamped at $y = 70$ and opened at the load line $y = 0$ by
# two opposite forces $\pm P$ on the arms' axes. The pre-crack runs along the mid-plane
# $z = 0$ from the load line to $a_0 = 22$. The arms over $0 \le y \le 18$ and the
# uncracked body beyond $y = 45$ are CUF beams (L9 sections, B4 elements); the part
# around the crack path, $18 \le y \le 45$ over the whole section, is bond-based
# peridynamics ($\delta = m\,dx$: $m = 3$, $dx = 0.5$ by default, $dx = 0.75$ in the quick
# variant; volume surface correction), tied to the two arms and to the body by Lagrange
# multipliers. The pre-crack is the set of bonds crossing the plane
# $z = 0$ at $y < a_0$, cut also in the tied layer of the arms (the two arms are separate
# beams there).
#
# **Crack growth** (`dolfinx_pdcuf.coupling.growth.grow`): bonds fail at the critical
# stretch $s_0$, the continuum $\sqrt{5 G_c / (9 K \delta)}$ (Silling & Askari 2005,
# $K = 2E/3$) scaled so that breaking every bond across this lattice's mid-plane costs $G_c$
# (`calibrated_critical_stretch`). Only the bonds crossing the mid-plane may fail. The
# loading is displacement-controlled by the opening $\Delta$ at the load line. Between
# failures the model is linear, so the first failure is found exactly (the load factor at
# which the most stretched bond reaches $s_0$); at each opening step every bond over $s_0$
# breaks and the model is solved again until none does. The crack must not come within a
# horizon of the body's tied layer: the driver stops there with a message.
#
# **Reference**: corrected beam theory (Williams 1989) for the critical load at crack
# length $a$,
#
# $$ P_c = \frac{b}{a + \chi h}\sqrt{\frac{G_c E h^3}{12}}, \qquad
#    \chi = \sqrt{\frac{E_{11}}{11 G_{13}}\left(3 - 2\left(\frac{\Gamma}{1+\Gamma}\right)^2\right)},
#    \quad \Gamma = 1.18\frac{\sqrt{E_{11}E_{22}}}{G_{13}}, $$
#
# and its compliance $C = 8 (a + \chi h)^3 / (E b h^3)$; isotropic with $\nu = 1/4$:
# $\chi = 0.654$. The crack length of the PD model is where half the bonds crossing the
# crack plane are broken.
#
# **The horizon in grid spacings.** The crack advances a particle row at a time, each row's
# bonds breaking in a cascade at a fixed opening, and such a jump releases more energy than
# the broken bonds held. Measured from the model's own curve ($G = P^2/(2b)\,dC/da$, printed
# as "the model's own G / G_c"), the growth costs 1.27 $G_c$ at $m = 3$ ($dx = 0.5$), which
# puts the load about 10 % above beam theory while the compliance is right to 1 %; at
# $m = 4$, $dx = 0.375$ (`--m 4 --dx 0.375`, the same horizon, 17 times the run time) it
# costs 1.14 $G_c$ but the arms come out 6 - 12 % too compliant, and the load is within 2.3 %
# of beam theory, the two errors partly cancelling. docs/results.md has the measurements.
#
# **A state-based zone** (`--material lps`, any Poisson ratio with `--nu`): the linearised
# state-based solid with its position-aware surface. Its critical stretch is Madenci &
# Oterkus' state-based one, calibrated the same way on the lattice's mid-plane (the pair
# part's springs, the dilatation part in the continuum proportion). A broken bond drops out
# of its particles' sums while their weights and weighted volumes stay those of the
# pre-cracked families (the usual damage model of state-based PD), and beam theory's $\chi$
# follows $\nu$.
#
# Outputs: the load-opening curve (PNG and JSON), the particle fields (displacement and
# damage) of every load step as an XDMF time series for ParaView, progress lines per step.
# `--all-pd` also runs the same specimen with PD over nearly its whole length (the beams
# only as 3 mm grips at the load line and at the clamp) and compares the costs.
#
# Run: `python demos/demo_dcb.py [output folder] [--quick] [--dx DX] [--m M] [--all-pd]
# [--material {bond-based,lps}] [--nu NU]`, on N ranks `mpiexec -n N python demos/demo_dcb.py ...`
# (every solve distributed, the same bonds broken on every rank; rank 0 prints and writes)
# (the default: about 7 minutes on two cores, with `--all-pd` 45; `--m 4 --dx 0.375`: 2 hours;
# `--material lps`: 4.5 minutes, with `--all-pd` 38, with `--nu 0.3` 16).

# +
from __future__ import annotations

import json
import time
from dataclasses import dataclass

import numpy as np
from mpi4py import MPI

from dolfinx_pdcuf.coupling import routes
from dolfinx_pdcuf.coupling.growth import grow, with_blocks
from dolfinx_pdcuf.cuf.loads import Clamp, PointForce
from dolfinx_pdcuf.cuf.section import CrossSection
from dolfinx_pdcuf.cuf.shapes import Rect
from dolfinx_pdcuf.io.xdmf import write_particles_series
from dolfinx_pdcuf.materials import IsotropicMaterial
from dolfinx_pdcuf.peridynamics.cracks import PlanarCrack, cut_bonds, damage
from dolfinx_pdcuf.peridynamics.fracture import calibrated_critical_stretch, critical_stretch, with_neighbours
from dolfinx_pdcuf.progress import enable_logging, peak_memory_mb
from dolfinx_pdcuf.scene.builder import build
from dolfinx_pdcuf.scene.types import BeamPart, PDPart, Scene
from dolfinx_pdcuf.studies.demo import demo_options, show_figures


def _options(parser) -> None:
    parser.add_argument("--dx", type=float, default=None,
                        help="PD grid spacing in mm (default 0.5; quick: 0.75)")
    parser.add_argument("--m", type=float, default=None,
                        help="horizon in grid spacings, delta = m dx (default 3)")
    parser.add_argument("--all-pd", action="store_true",
                        help="also run the all-PD specimen (PD from y = 3 to 66) at the same dx and m")
    parser.add_argument("--material", choices=MATERIALS, default="bond-based",
                        help="PD material of the zone: bond-based (default, volume surface correction) or the "
                             "state-based LPS (its position-aware surface)")
    parser.add_argument("--nu", type=float, default=None,
                        help="Poisson ratio of the specimen (default 0.25; another value needs --material lps)")


#: The zone's PD materials the demo offers (the zone option each stands for is in ``Specimen.scene``).
MATERIALS = ("bond-based", "lps")


args = demo_options("demo_dcb", "DCB: crack growth in a PD zone between CUF arms, against corrected beam theory",
                    "coarser grid (dx = 0.75) and fewer, larger opening steps (tests, docs)", extra=_options)
out = args.out
# Under mpiexec every rank builds the scene and holds the PD zone whole; the solves are
# distributed over the ranks, every rank breaks the same bonds, and rank 0 prints and writes.
comm = MPI.COMM_WORLD
say = print if comm.rank == 0 else (lambda *a, **k: None)
if comm.rank == 0:
    enable_logging()

E, G_C = 1.0e4, 0.1  # MPa, N/mm
NU = args.nu if args.nu is not None else 0.25
STATE_BASED = args.material == "lps"
if not (np.isfinite(NU) and -1.0 < NU < 0.5):
    raise SystemExit(f"demo_dcb.py: --nu {NU!r}; expected a Poisson ratio in (-1, 0.5).")
if abs(NU - 0.25) > 1e-12 and not STATE_BASED:
    raise SystemExit(f"demo_dcb.py: --nu {NU:g} with the bond-based material, whose Poisson ratio is 1/4; add "
                     "--material lps (state-based, any nu) or drop --nu.")
B, H, L, A0 = 3.0, 3.0, 70.0, 22.0  # width, arm thickness, length, pre-crack (mm)
M = args.m if args.m is not None else 3.0  # horizon in grid spacings
DX = args.dx if args.dx is not None else (0.75 if args.quick else 0.5)
for _name, _v in (("--dx", DX), ("--m", M)):
    if not (np.isfinite(_v) and _v > 0):
        raise SystemExit(f"demo_dcb.py: {_name} {_v!r}; expected a positive number.")
if abs(H / DX - round(H / DX)) > 1e-9:
    raise SystemExit(f"demo_dcb.py: --dx {DX!r} does not divide the arm thickness h = {H:g} mm; the crack plane "
                     "z = 0 must lie between two particle layers (e.g. 0.75, 0.5, 0.375, 0.3).")
STEP = 0.15 if args.quick else 0.05
A_MAX_Q = 24.0  # relative opening increment per step
A_MAX = 32.0 if args.quick else 40.0  # the openings go up to the beam theory's at this crack length
mat = IsotropicMaterial(E, NU)
G13 = E / (2 * (1 + NU))
GAMMA = 1.18 * E / G13
CHI = float(np.sqrt(E / (11 * G13) * (3 - 2 * (GAMMA / (1 + GAMMA)) ** 2)))


def p_cbt(a):
    """Critical load of corrected beam theory (Williams 1989)."""
    return B * np.sqrt(G_C * E * H**3 / 12.0) / (np.asarray(a) + CHI * H)


def compliance_cbt(a):
    """Load-line compliance of corrected beam theory, opening / P."""
    return 8.0 * (np.asarray(a) + CHI * H) ** 3 / (E * B * H**3)


say(f"chi = {CHI:.4f}, continuum s0 = {critical_stretch(G_C, E, M * DX, NU, state_based=STATE_BASED):.4e} "
    f"(dx = {DX}, delta = {M * DX}, {args.material}, nu = {NU:g})")
# -

# ## The scene
#
# Three beams and one zone: the arms are rectangles $[0, b] \times [0, h]$ and
# $[0, b] \times [-h, 0]$ ending at the zone's face $y_1$; the body is the full rectangle,
# holding the zone as a footprint, from $y_1$ to the clamp (the builder splits it where the
# zone takes the whole section, so the body beam starts at $y_2$).

# +


@dataclass(frozen=True)
class Specimen:
    """A DCB model: the scene (zone from y1 to y2) and the pre-crack."""

    label: str
    y1: float
    y2: float
    calibrated: bool = True

    def scene(self) -> Scene:
        """The scene: two arms up to y1, the zone from y1 to y2, the body from y2 to the clamp."""
        el = "L9"
        up = CrossSection.rectangle(B, H, mat, element=el, n=(1, 2), center=(B / 2, H / 2), name="arm")
        lo = CrossSection.rectangle(B, H, mat, element=el, n=(1, 2), center=(B / 2, -H / 2), name="arm")
        body = CrossSection.rectangle(B, 2 * H, mat, element=el, n=(1, 4), center=(B / 2, 0.0),
                                      footprints={"dcb": Rect(0, B, -H, H)}, name="body")
        n_arm = max(1, int(round(self.y1 / 3.0)))
        arm_ends = tuple(np.linspace(0.0, self.y1, n_arm + 1))
        body_ends = (self.y1,) + tuple(np.linspace(self.y2, L, max(1, int(round((L - self.y2) / 5.0))) + 1))
        pd = ({"material": {"model": "lps", "nu": NU}} if STATE_BASED
              else {"surface_correction": "volume"})
        zone = PDPart("dcb", (0.0, self.y1, -H), (B, self.y2, H), dx=DX, E=E, m=M, layout="cell", **pd)
        return Scene(
            beams=(BeamPart("arm_up", up, "L9", arm_ends), BeamPart("arm_lo", lo, "L9", arm_ends),
                   BeamPart("body", body, "L9", body_ends)),
            zones=(zone,), supports=(Clamp(L, beam="body"),),
            loads=(PointForce((B / 2, 0.0, H / 2), (0.0, 0.0, 1.0)),
                   PointForce((B / 2, 0.0, -H / 2), (0.0, 0.0, -1.0))),
            name=f"dcb_{self.label}")

    @staticmethod
    def precrack() -> PlanarCrack:
        """The pre-crack: the plane z = 0 from beyond the load line to a0, wider than the section."""
        return PlanarCrack(((-1.0, -1.0, 0.0), (B + 1.0, -1.0, 0.0), (B + 1.0, A0, 0.0), (-1.0, A0, 0.0)),
                           name="precrack")


def model_energy_release(rows: list[dict]) -> list[float]:
    """G / G_c from the model's own curve, ``G = P^2 / (2 b) dC/da``, at each row.

    dC/da from a least-squares fit of C^(1/3) linear in a (beam theory's form of C(a)) over
    the rows; this separates the fracture energy the growth dissipates from the compliance
    error of the arms.
    """
    a = np.array([r["a"] for r in rows])
    C = np.array([r["compliance"] for r in rows])
    P = np.array([r["P"] for r in rows])
    if a.size < 2 or np.ptp(a) <= 0:
        return [float("nan")] * a.size
    k, c0 = np.polyfit(a, np.cbrt(C), 1)
    return list(P**2 / (2 * B) * 3 * k * (k * a + c0) ** 2 / G_C)


def opening(sol) -> float:
    """Load-line opening u_z(arm_up) - u_z(arm_lo) at y = 0 (on the arms' axes)."""
    fe = sol.beam_solution()
    u = []
    for name, z in (("arm_up", H / 2), ("arm_lo", -H / 2)):
        beam = fe.model.beam(name)
        u.append((beam.point_operator(np.array([[B / 2, 0.0, z]])) @ fe.beam_dofs(beam)).reshape(3)[2])
    return float(u[0] - u[1])


def crossing_plane(block, nbrs):
    """(N, n_off) mask of the bonds crossing the mid-plane z = 0 (the crack path)."""
    z = block.x[:, 2]
    return nbrs.bond_mask & ((z[:, None] > 0) != (z[np.maximum(nbrs.table, 0)] > 0))


def crack_length(block, intact) -> float:
    """Where half of the bonds crossing z = 0 are broken (bins of dx along y, from the load line side)."""
    x, t = block.x, intact.table
    valid = intact.bond_mask
    zi, zj = x[:, 2][:, None], x[np.maximum(t, 0), 2]
    cross = valid & (zi > 0) & (zj < 0)
    i, k = np.nonzero(cross)
    j = t[i, k]
    s = x[i, 2] / (x[i, 2] - x[j, 2])
    yc = x[i, 1] + s * (x[j, 1] - x[i, 1])
    alive = block.neighbours.table[i, k] >= 0
    y0 = float(x[:, 1].min())
    bins = np.floor((yc - y0) / DX).astype(int)
    n_all = np.bincount(bins)
    n_alive = np.bincount(bins, weights=alive.astype(float), minlength=n_all.size)
    broken = (n_all > 0) & (n_alive <= 0.5 * n_all)
    run = int(np.argmin(broken)) if not broken.all() else broken.size
    return y0 + run * DX
# -

# ## Growth
#
# The targets are openings from the first failure up to beam theory's opening at crack
# length `A_MAX`, each `STEP` (relative) larger than the one before. The route is the
# condensed system with CG + geometric multigrid; its multigrid is built once and then
# kept as the preconditioner of the cut operators, and for the record every re-solve is
# also done with a rebuilt multigrid (`compare=True`).

# +


def run(spec: Specimen) -> dict:
    t0 = time.perf_counter()
    sm = build(spec.scene(), comm)
    blk = sm.hybrid.blocks[0]
    intact = blk.neighbours
    cut = cut_bonds(blk.x, intact, blk.dx, (spec.precrack(),))
    model = with_blocks(sm.hybrid, [with_neighbours(blk, intact.without_bonds(cut))])
    t_build = time.perf_counter() - t0
    route = "condensed" if sm.pd_dofs <= 20_000 else "condensed-gmg"
    s0 = (calibrated_critical_stretch(blk, G_C, 2, 0.0) if spec.calibrated
          else critical_stretch(G_C, E, blk.delta, NU, state_based=STATE_BASED))
    d_max = float(compliance_cbt(A_MAX) * p_cbt(A_MAX))
    d_first = float(compliance_cbt(A0) * p_cbt(A0))
    targets = d_first * 0.95 * (1 + STEP) ** np.arange(0, int(np.log(d_max / (0.95 * d_first)) / np.log1p(STEP)) + 1)
    frames, times, rows = [], [], []

    def on_step(step, sol, res):
        b = sol.model.blocks[0]
        a = crack_length(b, intact)
        P = step.load_factor
        rows.append({"step": step.index, "opening": step.control, "P": P, "a": a, "P_cbt": float(p_cbt(a)),
                     "err_pct": 100.0 * (P / float(p_cbt(a)) - 1.0), "broken": step.broken,
                     "resolves": step.resolves, "compliance": step.control / P})
        if comm.rank == 0:
            frames.append({"u": step.load_factor * sol.pd_displacement(0), "damage": damage(b.neighbours, intact)})
        times.append(float(step.index))

    elastic = opening(routes.solve(model, route))  # the compliance before any failure (P = 1)
    res = grow(model, s0, targets, control=opening, route=route, reuse="pc", compare=True if args.quick else 12,
               on_step=on_step, breakable=[crossing_plane(blk, intact)])
    t_total = time.perf_counter() - t0
    stem = spec.label.replace(", ", "_").replace(" ", "_")
    if comm.rank == 0:
        write_particles_series(out / f"{stem}_particles.xdmf", blk.x, frames, times, name=f"pd_{stem}")
    grown = [r for r in rows if r["a"] > A0 + 2 * blk.delta]
    solves = res.solves[1:]

    def mean(key: str) -> float:  # over the re-solves that recorded it (compare: the first ones)
        v = [s[key] for s in solves if key in s and "rebuild_iterations" in s]
        return float(np.mean(v)) if v else float("nan")

    return {
        "label": spec.label, "pd_dofs": sm.pd_dofs, "fe_dofs": sm.fe_dofs, "particles": blk.n_particles,
        "bonds_cut_precrack": int(cut.sum() // 2), "s0": s0, "stopped": res.stopped, "message": res.message,
        "rows": rows, "first_failure_P": res.steps[0].control / elastic if res.steps else float("nan"),
        "initial_compliance": elastic,
        "compliance_cbt_a0": float(compliance_cbt(A0)),
        "grown_from": grown[0]["a"] if grown else float("nan"), "grown_to": grown[-1]["a"] if grown else float("nan"),
        "max_abs_err_pct": max((abs(r["err_pct"]) for r in grown), default=float("nan")),
        "mean_err_pct": float(np.mean([r["err_pct"] for r in grown])) if grown else float("nan"),
        "G_model_over_Gc_mean": float(np.mean(model_energy_release(grown))) if grown else float("nan"),
        "compliance_over_cbt_grown": float(np.mean([r["compliance"] / float(compliance_cbt(r["a"]))
                                                    for r in grown])) if grown else float("nan"),
        "solves": len(res.solves), "bonds_broken": res.steps[-1].broken_total if res.steps else 0,
        "time_build": t_build, "time_total": t_total, "time_solve": res.times["solve"],
        "time_break": res.times["break"], "peak_memory_mb": comm.allreduce(peak_memory_mb(), op=MPI.MAX),
        "ranks": comm.size,
        "reuse_iterations_mean": mean("iterations"), "rebuild_iterations_mean": mean("rebuild_iterations"),
        "reuse_seconds_mean": mean("seconds"), "rebuild_seconds_mean": mean("rebuild_seconds"),
        "reuse_max_difference": float(max((s.get("difference", 0.0) for s in solves), default=0.0)),
        "compared_solves": sum("rebuild_iterations" in s for s in solves),
        "kept_pc_iterations_all": float(np.mean([s["iterations"] for s in solves])) if solves else float("nan"),
    }


specs = [Specimen("coupled", 18.0, 45.0)]
if args.all_pd:
    specs.append(Specimen("all-PD", 3.0, 66.0))
results = [run(s) for s in specs]
# -

# ## Results
#
# Per variant: the cost, the crack growth against corrected beam theory, and the re-solves
# with the multigrid kept against rebuilt.

# +
for r in results:
    say(f"\n{r['label']}: {r['pd_dofs']} PD dofs, {r['fe_dofs']} FE dofs; {r['stopped']}: {r['message']}")
    say(f"  elastic compliance {r['initial_compliance']:.5g} (CBT at a0 {r['compliance_cbt_a0']:.5g}); "
        f"first failure at P = {r['first_failure_P']:.4g} (CBT {float(p_cbt(A0)):.4g})")
    say(f"  {'step':>4} {'opening':>9} {'P':>8} {'a':>6} {'P_cbt':>8} {'err%':>7} {'broken':>6} {'solves':>6}")
    for row in r["rows"]:
        say(f"  {row['step']:4d} {row['opening']:9.4g} {row['P']:8.4g} {row['a']:6.2f} {row['P_cbt']:8.4g} "
            f"{row['err_pct']:7.2f} {row['broken']:6d} {row['resolves']:6d}")
    say(f"  grown {r['grown_from']:.2f} -> {r['grown_to']:.2f}: max |err| {r['max_abs_err_pct']:.2f} %, "
        f"mean {r['mean_err_pct']:+.2f} %; the model's own G / G_c {r['G_model_over_Gc_mean']:.3f}, its "
        f"compliance / CBT's {r['compliance_over_cbt_grown']:.3f} (mean over the grown rows)")
    say(f"  {r['solves']} solves, {r['time_total']:.1f} s in all ({r['time_solve']:.1f} s solving), peak "
        f"{r['peak_memory_mb']:.0f} MB; re-solves: preconditioner kept {r['reuse_iterations_mean']:.1f} its "
        f"{r['reuse_seconds_mean']:.3f} s, solved afresh {r['rebuild_iterations_mean']:.1f} its "
        f"{r['rebuild_seconds_mean']:.3f} s (times include the condensation)")

try:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(11, 4))
    a = np.linspace(A0, A_MAX + 5, 100)
    ax.plot(compliance_cbt(a) * p_cbt(a), p_cbt(a), "k-", lw=1, label="corrected beam theory")
    d = np.linspace(0, compliance_cbt(A0) * p_cbt(A0), 10)
    ax.plot(d, d / compliance_cbt(A0), "k--", lw=0.8)
    for r, mk in zip(results, "os"):
        ax.plot([0] + [q["opening"] for q in r["rows"]], [0] + [q["P"] for q in r["rows"]], mk + "-", ms=3,
                label=f"PD {r['label']}")
        ax2.plot([q["a"] for q in r["rows"]], [q["P"] for q in r["rows"]], mk, ms=3, label=f"PD {r['label']}")
    ax2.plot(a, p_cbt(a), "k-", lw=1, label="corrected beam theory")
    ax.set_xlabel("opening (mm)")
    ax.set_ylabel("P (N)")
    ax2.set_xlabel("crack length a (mm)")
    ax2.set_ylabel("P (N)")
    for x_ in (ax, ax2):
        x_.legend()
        x_.grid(alpha=0.3)
    fig.tight_layout()
    if comm.rank == 0:
        fig.savefig(out / "dcb_curve.png", dpi=120)
except ImportError:
    say("matplotlib not installed: no PNG written")
if comm.rank == 0:
    (out / "results.json").write_text(json.dumps({"chi": CHI, "dx": DX, "m": M, "material": args.material, "nu": NU,
                                                 "G_c": G_C, "results": results}, indent=1))
say(f"\nwrote {out / 'results.json'}, {out / 'dcb_curve.png'} and {out}/*_particles.xdmf (time series)")
show_figures(out / "dcb_curve.png")  # in a notebook only (the docs)
# -
