"""Command line: run a built-in scene (S1-S3, docs/scenes.md) and report or write its results.

``python -m dolfinx_pdcuf SCENE [options]`` (or the ``dolfinx-pdcuf`` console script)
builds one of the scenes of :mod:`dolfinx_pdcuf.scene.builtin` with the main parameters as
options, solves it (:meth:`~dolfinx_pdcuf.scene.builder.SceneModel.solve`), prints a summary
table (:class:`~dolfinx_pdcuf.progress.SolveSummary`) and, with ``--output``, writes the
solved scene for ParaView (:func:`~dolfinx_pdcuf.io.xdmf.write_scene`) and ``results.json``.

Examples::

    python -m dolfinx_pdcuf bar --kinematics TE1 --horizon 2 --output out/bar
    python -m dolfinx_pdcuf ibeam --kinematics TE4 --dx 2 --no-pd
    python -m dolfinx_pdcuf panel --solver condensed-gamg --petsc-option ksp_rtol=1e-10 -v
    python -m dolfinx_pdcuf ibeam --solver condensed-gmg --multigrid smoothing=1,3
    python -m dolfinx_pdcuf ibeam --no-pd --tolerance 0.01      # adaptive kinematics along the beam

Quantities of interest (the names the table prints and ``results.json`` holds): at the
scene's points ``u_y(<point>)`` for the bar in tension (S1), ``-u_z(<point>)`` for the
bent I-beam and panel (S2, S3); ``sigma_yy(<point>)`` at its stress points; for coupled
scenes ``F_<c>(interface <k>)``, the resultant of the multipliers of tie k (the force the
PD zone exerts on the beam there; in S1 +100 N at y = 40 and -100 N at y = 60).

``python -m dolfinx_pdcuf tradeoff SCENE --grid KNOB=V1,V2 ...`` sweeps a scene over its
knobs instead (:func:`tradeoff_main`: trade-off table, ``results.json``,
``pareto.png``; ``--tolerance TOL`` adds the adaptive model as a row).

``SCENE --tolerance TOL [--ladder TE2,TE4,L9]`` runs the adaptive-kinematics loop
(:func:`run_adaptive`, :func:`~dolfinx_pdcuf.studies.adapt.adapt_kinematics`) instead of one
solve and prints its history; ``--output`` then writes ``adapt.json``.

Exit status: 0 on success, 2 for invalid options (the message says which and what is
expected; an ``--output`` that is a file or cannot be created is one, checked before the
solve), 1 when the solve fails (:class:`~dolfinx_pdcuf.errors.SingularSystemError` and its
subclasses :class:`~dolfinx_pdcuf.errors.ResourceError`,
:class:`~dolfinx_pdcuf.errors.ConvergenceError`) or writing the results fails (the results
table is printed first).

Under ``mpiexec -n N`` the coupled system is distributed over the N ranks (``MPI.COMM_WORLD``).
"""

from __future__ import annotations

import argparse
import inspect
import json
import logging
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

#: The LPS surface treatments (``peridynamics.lps.LPS_SURFACES``, spelled here to keep the parser light).
_LPS_SURFACES: tuple[str, ...] = ("position-aware", "ghost", "weighted-volume")

__all__ = ["SCENE_NAMES", "build_parser", "check_output_folder", "main", "run", "run_adaptive", "tradeoff_main",
           "tradeoff_parser"]

#: The scenes the command line runs (keys of :data:`dolfinx_pdcuf.scene.builtin.SCENES`).
SCENE_NAMES: tuple[str, ...] = ("bar", "ibeam", "panel")
INTERFACES: tuple[str, ...] = ("face", "layer", "overlap")

log = logging.getLogger("dolfinx_pdcuf.cli")


def _solver_choices() -> tuple[str, ...]:
    """``auto`` and the registered solver routes (:mod:`dolfinx_pdcuf.coupling.routes`)."""
    from dolfinx_pdcuf.coupling.routes import route_names

    return ("auto", *route_names())


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (v > 0 and v < float("inf")):
        raise argparse.ArgumentTypeError(f"{text!r} must be a positive finite number")
    return v


def _petsc_option(text: str) -> tuple[str, str]:
    key, sep, value = text.partition("=")
    key = key.strip().lstrip("-")
    if not sep or not key:
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected KEY=VALUE with a PETSc option name without prefix, e.g. ksp_rtol=1e-10")
    return key, value.strip()


def _multigrid_option(text: str) -> tuple[str, Any]:
    """``KEY=VALUE`` of ``--multigrid``: ``none`` is None, comma-separated integers a tuple, an integer an int,
    anything else text (the route checks names and values: :func:`~dolfinx_pdcuf.coupling.multigrid.multigrid_options`).
    """
    key, sep, value = text.partition("=")
    key, value = key.strip(), value.strip()
    if not sep or not key or not value:
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected KEY=VALUE with a multigrid option, e.g. smoothing=1,3 or coarse_pd_dofs=6000")
    if value.lower() == "none":
        return key, None
    parts = value.split(",")
    if all(p.strip().lstrip("+-").isdigit() for p in parts):
        ints = tuple(int(p) for p in parts)
        return key, ints if len(ints) > 1 else ints[0]
    return key, value


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``python -m dolfinx_pdcuf``."""
    p = argparse.ArgumentParser(
        prog="dolfinx-pdcuf",
        description="Solve a built-in scene of dolfinx_pdcuf (CUF beams + peridynamic zones, scenes "
                    "S1-S3) and report the quantities of interest.",
        epilog="Defaults of --kinematics, --dx and --horizon are the scene's own (L9, dx = 1, m = 3). "
               "Trade-off sweeps: dolfinx-pdcuf tradeoff SCENE --grid KNOB=V1,V2 ... (see tradeoff -h).")
    p.add_argument("scene", choices=SCENE_NAMES, help="bar (S1, tension), ibeam (S2), panel (S3)")
    p.add_argument("--kinematics", metavar="KIN",
                   help="cross-section kinematics: TE<N> (e.g. TE1, TE4), L4, L9, L16, LP<p> (Lagrange of degree p), "
                   "HL<p> (hierarchical Legendre), or a name added with "
                   "dolfinx_pdcuf.cuf.expansions.register_expansion")
    p.add_argument("--dx", type=_positive_float, help="PD grid spacing (mm)")
    p.add_argument("--horizon", type=_positive_float, metavar="M",
                   help="PD horizon as a multiple of dx (delta = M dx)")
    p.add_argument("--interface", choices=INTERFACES, help="PD/FE interface variant (default: layer)")
    p.add_argument("--no-pd", action="store_true", help="pure FE model (no PD zones)")
    p.add_argument("--nu", type=float, metavar="NU", help="Poisson ratio of the beam material (default 0.25)")
    p.add_argument("--pd-material", metavar="MODEL",
                   help="PD material of the zones: bond-based (default; nu = 0.25 only) or lps (state-based, "
                   "any nu: it takes the beam's), or a name added with register_pd_material")
    p.add_argument("--pd-surface", choices=_LPS_SURFACES, metavar="SURFACE",
                   help="surface treatment of LPS zones (implies --pd-material lps): position-aware (default), "
                   "ghost (families completed by ghost bonds: thin walls; use --horizon 2 there) or "
                   "weighted-volume")
    p.add_argument("--allow-poisson-mismatch", action="store_true",
                   help="build PD zones whose material has another Poisson ratio than the beam's (e.g. bond-based "
                   "with --nu 0.33) instead of refusing them; the mismatch is recorded in the results")
    p.add_argument("--solver", choices=_solver_choices(), default="auto",
                   help="coupled solve route (default auto: KKT + MUMPS up to 20,000 PD dofs, "
                   "CG + geometric multigrid above)")
    p.add_argument("--output", metavar="FOLDER", type=Path,
                   help="write XDMF files of the solved scene and results.json into FOLDER")
    p.add_argument("--petsc-option", metavar="KEY=VALUE", type=_petsc_option, action="append", default=[],
                   help="PETSc option overriding the solver's defaults (repeatable), e.g. ksp_rtol=1e-10")
    p.add_argument("--multigrid", metavar="KEY=VALUE", type=_multigrid_option, action="append", default=[],
                   help="option of the geometric multigrid (--solver condensed-gmg; repeatable): smoothing=F,C "
                   "(Chebyshev sweeps on the finest and the coarser levels, default 2,2), coarse_pd_dofs=N, "
                   "max_levels=N, min_nodes=N, fe_coarse=LP1|TE1|TE2|none, fe_coarse_step=N|none")
    p.add_argument("--tolerance", type=_fraction, metavar="TOL",
                   help="adaptive kinematics: pick the kinematics of every axial element from --ladder until the "
                   "estimated relative error of the quantities is within TOL (e.g. 0.01); prints the history "
                   "(dolfinx_pdcuf.studies.adapt)")
    p.add_argument("--ladder", type=_names, metavar="K1,K2,...",
                   help="the kinematics of --tolerance, cheapest first (default: bar TE1,TE2,L9; ibeam "
                   "TE2,TE4,TE8,TE14,L9; panel TE2,TE4,L9)")
    p.add_argument("-v", "--verbose", action="count", default=0,
                   help="log progress (INFO); -vv also debug lines")
    return p


#: Default ladders of ``--tolerance`` per scene (S3's open section: TE above 5 is numerically
#: dependent, docs/results.md; S1: the kinematics hardly matter).
ADAPT_LADDERS: dict[str, tuple[str, ...]] = {"bar": ("TE1", "TE2", "L9"), "ibeam": ("TE2", "TE4", "TE8", "TE14", "L9"),
                                             "panel": ("TE2", "TE4", "L9")}


def _fraction(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not 0.0 < v < 1.0:
        raise argparse.ArgumentTypeError(f"{text!r}: a relative tolerance must lie in (0, 1), e.g. 0.01 for 1 %")
    return v


def _names(text: str) -> tuple[str, ...]:
    names = tuple(v.strip() for v in text.split(",") if v.strip())
    if not names:
        raise argparse.ArgumentTypeError(f"{text!r}: expected kinematics names separated by commas, e.g. TE2,TE4,L9")
    return names


def run_adaptive(args: argparse.Namespace) -> dict[str, Any]:
    """``SCENE --tolerance TOL``: the adaptive-kinematics loop on the scene; returns its record.

    The record holds the history (:meth:`~dolfinx_pdcuf.studies.adapt.AdaptResult.as_dict`) and,
    under ``"_table"``, the printed table; with ``args.output`` it is written as ``adapt.json``.

    Raises:
        InputError: ``--kinematics`` given too (the loop picks them), a ladder the scene cannot
            carry, a bad ``--output``.
    """
    import functools

    from dolfinx_pdcuf.errors import InputError
    from dolfinx_pdcuf.scene.builtin import SCENES
    from dolfinx_pdcuf.studies.adapt import adapt_kinematics

    if args.kinematics is not None:
        raise InputError(f"--kinematics {args.kinematics} with --tolerance: the adaptive loop picks the kinematics; "
                         "give the candidates with --ladder instead.")
    if args.output is not None:
        check_output_folder(args.output)
    factory = functools.partial(SCENES[args.scene], **_scene_kwargs(args))
    ladder = args.ladder or ADAPT_LADDERS[args.scene]

    def progress(step) -> None:
        est = "-" if step.estimate is None else f"{100 * step.estimate:.3g} %"
        log.info("%s: iteration %d, %s, %d FE dofs, estimate %s", args.scene, step.iteration, step.kinematics,
                 step.fe_dofs, est)

    res = adapt_kinematics(factory, args.tolerance, ladder=ladder, route=args.solver,
                           progress=progress)
    record = {"scene": args.scene, "adapt": res.as_dict(), "_table": res.table()}
    if args.output is not None:
        res.to_json(Path(args.output) / "adapt.json")
        record["files"] = {"adapt": [str(Path(args.output) / "adapt.json")]}
    return record


def _scene_kwargs(args: argparse.Namespace) -> dict[str, Any]:
    kw: dict[str, Any] = {"with_pd": not args.no_pd}
    if args.kinematics is not None:
        kw["kinematics"] = args.kinematics
    if args.dx is not None:
        kw["dx"] = args.dx
    if args.horizon is not None:
        kw["m"] = args.horizon
    if args.interface is not None:
        kw["interface"] = args.interface
    if getattr(args, "nu", None) is not None:
        kw["nu"] = args.nu
    if getattr(args, "pd_material", None) is not None:
        kw["pd_material"] = args.pd_material
    if getattr(args, "pd_surface", None) is not None:
        model = kw.get("pd_material", "lps")
        if str(model).strip().lower() not in ("lps", "state-based"):
            from dolfinx_pdcuf.errors import InputError

            raise InputError(f"--pd-surface {args.pd_surface} is a surface treatment of the LPS (state-based) "
                             f"material; --pd-material is {model!r}. Drop --pd-surface or use --pd-material lps.")
        kw["pd_material"] = {"model": model, "surface": args.pd_surface}
    if getattr(args, "allow_poisson_mismatch", False):
        kw["poisson_mismatch"] = "allow"
    return kw


def _used_parameters(factory, args: argparse.Namespace) -> dict[str, Any]:
    """Kinematics, dx, horizon (m), interface and materials of the run: the options given, else the scene's defaults."""
    defaults = {k: v.default for k, v in inspect.signature(factory).parameters.items()}
    given = _scene_kwargs(args)
    return {"kinematics": given.get("kinematics", defaults.get("kinematics")),
            "dx": given.get("dx", defaults.get("dx")), "horizon": given.get("m", defaults.get("m")),
            "interface": given.get("interface", defaults.get("interface")),
            "nu": given.get("nu", defaults.get("nu")),
            "pd_material": given.get("pd_material", defaults.get("pd_material")),
            "poisson_mismatch": given.get("poisson_mismatch", defaults.get("poisson_mismatch"))}


def _quantities(case, solution) -> tuple[dict[str, float], dict[str, Any], list[dict[str, Any]]]:
    """Scalar quantities of interest, the displacement at every point, the interface forces."""
    import numpy as np

    from dolfinx_pdcuf.studies.rows import default_quantities

    fe = solution.fe
    q = default_quantities(case, solution)  # the one naming of the quantities of interest
    points: dict[str, Any] = {}
    if case.points:
        names = list(case.points)
        U = fe.displacement(np.array([case.points[n] for n in names], dtype=float))
        for n, u in zip(names, U):
            points[n] = {"x": [float(v) for v in case.points[n]], "u": [float(v) for v in u]}
    interfaces: list[dict[str, Any]] = []
    if solution.hybrid is not None:
        model = solution.model
        for k, tie in enumerate(model.ties):
            f = solution.hybrid.interface_force(k)
            interfaces.append({"tie": k, "zone": model.scene.zones[tie.block].name, "beam": tie.beam,
                               "particles": int(tie.particles.size), "force": [float(v) for v in f]})
            for c, name in enumerate("xyz"):
                q[f"F_{name}(interface {k})"] = float(f[c])
    return q, points, interfaces


def check_output_folder(folder: Path) -> Path:
    """Make sure ``folder`` can take the output before anything is solved.

    A missing folder (and its missing parents) is created; a path that is a file, lies under a
    file or cannot be written is refused.

    Raises:
        InputError: naming the path and the problem.
    """
    from dolfinx_pdcuf.errors import InputError

    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise InputError(f"--output {str(folder)!r} is a file, expected a folder; give a folder name "
                         "(it is created if missing).")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise InputError(f"--output {str(folder)!r}: cannot create the folder ({e.strerror or e}); give a folder "
                         "under a writable, existing location.") from None
    try:
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as e:
        raise InputError(f"--output {str(folder)!r} is not writable ({e.strerror or e}); give a folder you can "
                         "write to.") from None
    return folder


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Build, solve and (with ``args.output``) write the scene; returns the results record.

    The output folder is checked before the solve (:func:`check_output_folder`); a failure
    while writing is kept in ``record["_write_error"]`` (the solved results stay available).

    Raises:
        InputError: a parameter the scene rejects (e.g. unknown kinematics), a bad ``--output``.
        SingularSystemError: the solve failed.
    """
    from dolfinx_pdcuf.progress import SolveSummary
    from dolfinx_pdcuf.scene.builder import build
    from dolfinx_pdcuf.scene.builtin import SCENES

    if args.output is not None:
        check_output_folder(args.output)
    t0 = time.perf_counter()
    case = SCENES[args.scene](**_scene_kwargs(args))
    t_scene = time.perf_counter() - t0
    log.info("%s (%s): building the model", args.scene, case.scene.name)
    from mpi4py import MPI

    comm = MPI.COMM_WORLD  # under mpiexec the coupled system is distributed over the ranks
    model = build(case.scene, comm)
    log.info("%s: %d FE dofs, %d PD dofs; solving (%s)", args.scene, model.fe_dofs, model.pd_dofs, args.solver)
    petsc_options = dict(args.petsc_option) or None
    route_options = {"multigrid": dict(args.multigrid)} if args.multigrid else {}
    solution = model.solve(route=args.solver, petsc_options=petsc_options, **route_options)
    times = {"scene": t_scene, **solution.times}
    q, points, interfaces = _quantities(case, solution)

    dofs = {"fe": model.fe_dofs, "pd": model.pd_dofs}
    residuals: dict[str, float] = {}
    extra: dict[str, Any] = {}
    if solution.hybrid is not None:
        info = solution.hybrid.info
        dofs["multipliers"] = int(info.dofs.get("multipliers", 0))
        dofs["system"] = int(info.dofs.get("system", 0))
        residuals = {"residual_equilibrium": info.residual_equilibrium,
                     "residual_constraint": info.residual_constraint}
        inner = info.solve
        extra["method"] = info.method
    else:
        inner = solution.fe.info
        residuals = {"residual": inner.residual}
        extra["method"] = "fe"
    if inner is not None:
        extra["ksp/pc"] = f"{inner.options.get('ksp_type', '?')}/{inner.options.get('pc_type', '?')}"
        extra["iterations"] = int(inner.iterations)
    if model.poisson_mismatches:
        extra["poisson_mismatch"] = model.poisson_mismatch_text()
    extra.update(q)

    files: dict[str, list[str]] = {}
    write_error: str | None = None
    if args.output is not None:
        from dolfinx_pdcuf.errors import PDCUFError
        from dolfinx_pdcuf.io import xdmf

        t1 = time.perf_counter()
        log.info("%s: writing %s", args.scene, args.output)
        try:
            written = xdmf.write_scene(solution, args.output, comm=comm)
            files = {k: [str(p) for p in v] for k, v in written.items()}
        except (OSError, PDCUFError) as e:
            write_error = f"could not write the XDMF files to {str(args.output)!r}: {e}"
        times["write"] = time.perf_counter() - t1
    used = _used_parameters(SCENES[args.scene], args)
    title = f"{case.scene.name} {args.scene}, {used['kinematics']}, {'FE' if solution.hybrid is None else 'FE + PD'}"
    summary = SolveSummary(title, dofs, times, residuals, extra)
    record = {"scene": args.scene, "name": case.scene.name,
              "options": {**used, "pd": not args.no_pd, "solver": args.solver,
                          "petsc_options": dict(args.petsc_option), "multigrid": dict(args.multigrid)},
              "quantities": q, "points": points, "interfaces": interfaces,
              "summary": summary.as_dict(), "files": files}
    record["_table"] = summary.table()
    if args.output is not None:
        out = Path(args.output)
        try:
            out.mkdir(parents=True, exist_ok=True)
            record["files"]["results"] = [str(out / "results.json")]
            rec = {k: v for k, v in record.items() if not k.startswith("_")}
            if comm.rank == 0:
                (out / "results.json").write_text(json.dumps(rec, indent=1))
        except OSError as e:
            record["files"].pop("results", None)
            write_error = "; ".join(filter(None, [write_error, f"could not write {str(out / 'results.json')!r}: {e}"]))
    record["_write_error"] = write_error
    return record


# --------------------------------------------------------------------------- tradeoff
# --------------------------------------------------------------------------- command line
def _value(text: str) -> Any:
    """A grid value from the command line: true/false, none (e.g. ``far_kinematics=none,TE4``),
    numbers, fractions (``stringer_dx=2/3``: a grid spacing that divides 4 and 30 exactly), text.
    """
    low = text.strip().lower()
    if low in ("true", "false"):
        return low == "true"
    if low == "none":
        return None
    for conv in (int, float):
        try:
            return conv(text)
        except ValueError:
            pass
    num, slash, den = low.partition("/")
    if slash:
        try:
            return float(num) / float(den)
        except (ValueError, ZeroDivisionError):
            pass
    return text.strip()


def _grid_option(text: str) -> tuple[str, list[Any]]:
    key, sep, values = text.partition("=")
    vals = [v for v in values.split(",") if v.strip()]
    if not sep or not key.strip() or not vals:
        raise argparse.ArgumentTypeError(f"{text!r}: expected KNOB=V1,V2,... e.g. kinematics=TE1,TE4,L9")
    return key.strip(), [_value(v) for v in vals]


def _reference_value(text: str) -> tuple[str, float]:
    key, sep, value = text.rpartition("=")  # names such as "-u_z(A)" hold no "="
    try:
        return key.strip(), float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected NAME=VALUE, e.g. '-u_z(A)=0.9318'") from None


def tradeoff_parser() -> argparse.ArgumentParser:
    """The argument parser of ``python -m dolfinx_pdcuf tradeoff``."""
    p = argparse.ArgumentParser(
        prog="dolfinx-pdcuf tradeoff",
        description="Sweep a built-in scene over its knobs; print the trade-off table (dofs, times, memory, "
                    "errors against the finest model or given values) and, with --output, write results.json "
                    "and pareto.png.",
        epilog="Knobs are the scene factory's arguments (dolfinx_pdcuf.scene.builtin), e.g. kinematics, dx, m, "
               "interface, n_elements, with_pd, plus route (the solver). Example: tradeoff ibeam "
               "--grid kinematics=TE1,TE4,L9 "
               "--grid with_pd=false")
    p.add_argument("scene", choices=SCENE_NAMES, help="bar (S1), ibeam (S2), panel (S3)")
    p.add_argument("--grid", metavar="KNOB=V1,V2", type=_grid_option, action="append", default=[],
                   help="values of one knob (repeatable; the rows are all combinations)")
    p.add_argument("--reference-value", metavar="NAME=VALUE", type=_reference_value, action="append", default=[],
                   help="reference value of a quantity of interest, written with '=' as the names start with '-': "
                        "--reference-value=-u_z(A)=0.9318 (repeatable; default: the finest model)")
    p.add_argument("--solver", default="auto", choices=_solver_choices(),
                   help="solve route of every row (or sweep it with --grid route=kkt,condensed)")
    p.add_argument("--isolate", action="store_true", help="run each row in its own process (its own peak memory)")
    p.add_argument("--tolerance", type=_fraction, metavar="TOL", action="append", default=[],
                   help="add the adaptive-kinematics model of this tolerance as a row (repeatable; one row per "
                   "combination of the other knobs; its kinematics column is the chosen layout)")
    p.add_argument("--ladder", type=_names, metavar="K1,K2,...",
                   help="the ladder of the --tolerance rows (default: the scene's, as for SCENE --tolerance)")
    p.add_argument("--output", metavar="FOLDER", type=Path, help="write results.json and pareto.png into FOLDER")
    return p


def tradeoff_main(argv: Sequence[str] | None = None) -> int:
    """``python -m dolfinx_pdcuf tradeoff SCENE --grid KNOB=V1,V2 ...``; returns the exit status.

    Exit status 0 when at least one row solved, 1 when none did, 2 for invalid options.
    """
    from dolfinx_pdcuf.scene.builtin import SCENES
    from dolfinx_pdcuf.studies.sweep import SOLVE_KNOBS, sweep

    parser = tradeoff_parser()
    args = parser.parse_args(argv)
    factory = SCENES[args.scene]
    allowed = set(inspect.signature(factory).parameters) | set(SOLVE_KNOBS)
    grid: dict[str, list[Any]] = {}
    for k, vals in args.grid:
        if k not in allowed:
            parser.error(f"--grid {k}=...: {args.scene} has no knob {k!r}; knobs: {', '.join(sorted(allowed))}")
        grid[k] = vals
    if not grid and not args.tolerance:
        parser.error("give at least one --grid KNOB=V1,V2,... (or --tolerance)")
    if not grid:
        grid = {"kinematics": [(args.ladder or ADAPT_LADDERS[args.scene])[-1]]}  # the richest uniform model beside
    reference = dict(args.reference_value) or None

    def progress(i: int, n: int, rec: dict[str, Any]) -> None:
        tail = f"{rec['time_total']:.2f} s" if rec["status"] == "ok" else f"failed: {rec['failure']}"
        print(f"[{i + 1}/{n}] {rec['label']}: {tail}", file=sys.stderr, flush=True)

    res = sweep(factory, grid, reference=reference, route=args.solver, isolate=args.isolate, progress=progress,
                tolerances=args.tolerance, ladder=args.ladder or ADAPT_LADDERS[args.scene])
    print(res.table())
    if args.output is not None:
        out = Path(args.output)
        res.to_json(out / "results.json")
        written = [out / "results.json"]
        if res.ok():
            written.append(res.plot(out / "pareto.png", title=f"{args.scene}: error against time"))
        print(f"wrote {', '.join(str(w) for w in written)}")
    return 0 if any(r["status"] == "ok" for r in res.records) else 1


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m dolfinx_pdcuf`` and ``dolfinx-pdcuf``; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["tradeoff"]:  # the sweep sub-command has its own parser
        import dolfinx_pdcuf  # noqa: F401  (mpi4py before petsc4py)

        return tradeoff_main(argv[1:])
    parser = build_parser()
    args = parser.parse_args(argv)
    # mpi4py before petsc4py (the package's __init__ takes care of the order)
    import dolfinx_pdcuf  # noqa: F401
    from dolfinx_pdcuf.errors import InputError, SingularSystemError
    from dolfinx_pdcuf.progress import enable_logging

    if args.verbose:
        enable_logging(logging.DEBUG if args.verbose > 1 else logging.INFO)
    try:
        record = run_adaptive(args) if args.tolerance is not None else run(args)
    except InputError as e:
        parser.error(str(e))  # exits with status 2
    except SingularSystemError as e:
        print(f"{parser.prog}: solve failed: {e}", file=sys.stderr)
        return 1
    from mpi4py import MPI

    if MPI.COMM_WORLD.rank != 0:  # under mpiexec: rank 0 reports
        return 1 if record.get("_write_error") else 0
    print(record["_table"])
    if args.tolerance is not None:
        if args.output is not None:
            print(f"wrote {record['files']['adapt'][0]}")
        return 0
    if record.get("_write_error"):
        print(f"{parser.prog}: {record['_write_error']}", file=sys.stderr)
        return 1
    if args.output is not None:
        n = sum(len(v) for v in record["files"].values())
        print(f"wrote {n} files to {args.output} (XDMF + HDF5 per beam, PD zone and interface; results.json)")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
