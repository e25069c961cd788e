"""Solver routes of the coupled system, registered by name.

A route turns an assembled :class:`~dolfinx_pdcuf.coupling.hybrid.HybridModel` into a
:class:`~dolfinx_pdcuf.coupling.hybrid.HybridSolution`. Every route solves the same
equations (``K U + B^T lambda = F``, ``B U = 0``) and returns the same U and lambda; they
differ in cost and memory:

========================  ===========================================================
``"kkt"``                 the saddle-point matrix ``[[K, s B^T], [s B, 0]]``, MUMPS LU
``"condensed"``           ``Z^T K Z v = Z^T F`` (tied PD dofs eliminated), MUMPS Cholesky
``"condensed-gamg"``      the same SPD system by CG + smoothed-aggregation AMG (GAMG) with
                          the rigid-body near null space
``"condensed-gmg"``       the same by CG + the geometric multigrid on the particle grids
                          (:mod:`dolfinx_pdcuf.coupling.multigrid`)
========================  ===========================================================

``"auto"`` is not a route but a rule (:func:`choose_route`): the direct KKT solve up to
:data:`DIRECT_MAX_PD_DOFS` PD dofs, CG + geometric multigrid above.

A new route is one class with a ``name``, a one-line ``description`` and
``solve(model, petsc_options, **options)``, registered with :func:`register_route`; the
scene's ``solve(route=...)``, the command line's ``--solver`` and the trade-off sweep's
``route`` knob take every registered name.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

from dolfinx_pdcuf.coupling.hybrid import HybridModel, HybridSolution
from dolfinx_pdcuf.coupling.multigrid import GMG_OPTIONS, multigrid_options
from dolfinx_pdcuf.errors import ConvergenceError, InputError
from dolfinx_pdcuf.linalg import same_on_all_ranks

__all__ = [
    "DIRECT_MAX_PD_DOFS",
    "GAMG_OPTIONS",
    "SolverRoute",
    "choose_route",
    "get_route",
    "register_route",
    "route_names",
    "solve",
    "solve_condensed_gmg",
    "unregister_route",
]

#: ``"auto"`` takes the KKT direct solve (MUMPS LU) up to this many PD dofs and the
#: condensed CG + geometric multigrid above. Measured on the 2-core, 24 GB machine
#: (benchmarks/bench_coupled.py, benchmarks/bench_gmg.py and the S2/S3 demos):
#:
#: * KKT direct against CG + GAMG, compact bars (S1 type, 10 x 10 or 20 x 20 particles
#:   across): 7,800 PD dofs 1.5 s vs 0.37 s; 19,800: 4.9 s vs 1.6 s; 55,200: 40 s vs 10 s
#:   (GAMG 18 - 28 iterations); thin walls: S3 at dx = 2 (a skin two particles thick, 41,244
#:   PD dofs) 4.7 s vs 211 s; S2 at dx = 1 (284,280 PD dofs) 135 s at 18.9 GB peak vs about
#:   130 s at 5 GB (GAMG 129 - 219 iterations).
#: * CG + the geometric multigrid converges in 7 - 12 iterations on all of them, thin walls
#:   included: S2 at dx = 1 (TE4) 13 s for PC set-up and 8 iterations against 179 s for GAMG
#:   (143 iterations); S3 at dx = 2 1.0 s (10 iterations) against 35 s for GAMG (1,407
#:   iterations); bars of 7,800 / 19,800 / 55,200 / 127,200 PD dofs 0.19 / 0.80 / 4.4 / 11.6 s.
#:
#: So: direct for small systems (both are quick, direct is robust), CG + GMG above.
DIRECT_MAX_PD_DOFS: int = 20_000

#: Options of the condensed CG + GAMG route (names without the KSP prefix).
GAMG_OPTIONS: dict[str, Any] = {"ksp_type": "cg", "pc_type": "gamg", "pc_gamg_threshold": 0.01, "ksp_rtol": 1e-12}


@runtime_checkable
class SolverRoute(Protocol):
    """A way to solve a coupled model; see the module notes."""

    name: str
    description: str

    def solve(self, model: HybridModel, petsc_options: Mapping[str, Any] | None = None,
              **options: Any) -> HybridSolution:
        """Solve ``model``; ``petsc_options`` override the route's defaults."""
        ...


_ROUTES: dict[str, SolverRoute] = {}


def register_route(route: SolverRoute, replace: bool = False) -> SolverRoute:
    """Make ``route`` available under ``route.name`` (to scenes, the CLI and sweeps).

    Args:
        route: An object with ``name``, ``description`` and ``solve(model, petsc_options, **options)``.
        replace: Allow replacing a route of the same name.

    Returns:
        The route (so the function can decorate an instance factory).

    Raises:
        InputError: If the object is not a route, its name is "auto" or empty, or the name is
            taken and ``replace`` is false.
    """
    if not isinstance(route, SolverRoute) or not isinstance(getattr(route, "name", None), str):
        raise InputError(f"register_route: {route!r} is not a solver route; it needs a str 'name', a "
                         "'description' and a method solve(model, petsc_options, **options).")
    if not route.name or route.name == "auto":
        raise InputError(f"register_route: name {route.name!r} is reserved or empty; choose another name.")
    if route.name in _ROUTES and not replace:
        raise InputError(f"register_route: a route {route.name!r} exists already; pass replace=True to replace it.")
    _ROUTES[route.name] = route
    return route


def unregister_route(name: str) -> None:
    """Remove a registered route (the built-in ones included)."""
    _ROUTES.pop(name, None)


def route_names() -> tuple[str, ...]:
    """The registered route names, in registration order (the built-ins first)."""
    return tuple(_ROUTES)


def get_route(name: str) -> SolverRoute:
    """The route registered as ``name``.

    Raises:
        InputError: If no route has that name (the message lists the registered ones).
    """
    try:
        return _ROUTES[name]
    except (KeyError, TypeError):
        raise InputError(f"route={name!r}; expected 'auto' or one of {list(_ROUTES)} "
                         "(register a new one with dolfinx_pdcuf.coupling.routes.register_route).") from None


def choose_route(model: HybridModel) -> str:
    """The rule behind ``route="auto"``: KKT direct up to :data:`DIRECT_MAX_PD_DOFS` PD dofs, CG + GMG above."""
    pd_dofs = sum(b.n_dofs for b in model.blocks)
    return "kkt" if pd_dofs <= DIRECT_MAX_PD_DOFS else "condensed-gmg"


def solve(model: HybridModel, route: str = "auto", petsc_options: Mapping[str, Any] | None = None,
          **options: Any) -> HybridSolution:
    """Solve a coupled model by the named route (or the ``"auto"`` rule, :func:`choose_route`).

    Args:
        model: The coupled model.
        route: A registered route name or ``"auto"``.
        petsc_options: PETSc options overriding the route's defaults (names without prefix).
        **options: Route-specific options (e.g. ``multigrid={...}`` for ``"condensed-gmg"``; every
            built-in route takes ``refine``: the refinement with the residual in extended
            precision, by default on for the direct routes and off for the iterative ones).

    Returns:
        The solution.

    Raises:
        InputError: If the route is unknown or does not take one of ``options`` (checked before
            the solve, against the signature of its ``solve``).
    """
    name = choose_route(model) if route == "auto" else route
    chosen = get_route(name)
    _check_route_options(chosen, options, route == "auto")
    sol = chosen.solve(model, petsc_options, **options)
    sol.info.route = name
    return sol


def _check_route_options(route: SolverRoute, options: Mapping[str, Any], auto: bool) -> None:
    """InputError for an option the route's ``solve`` has no parameter for (none if it takes ``**options``)."""
    import inspect

    if not options:
        return
    try:
        params = inspect.signature(route.solve).parameters.values()
    except (TypeError, ValueError):  # no signature to read (a compiled callable): let the route decide
        return
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params):
        return
    taken = sorted(p.name for p in params if p.name not in ("model", "petsc_options")
                   and p.kind in (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY))
    unknown = sorted(set(options) - set(taken))
    if unknown:
        why = (f" ('auto' chose {route.name!r} for this model; name the route whose options these are, e.g. "
               "route='condensed-gmg' for multigrid)") if auto else ""
        raise InputError(f"route {route.name!r} does not take the option(s) {unknown}; it takes "
                         f"{taken if taken else 'none'}{why}.")


# ----------------------------------------------------------------------------- built-ins
@dataclass(frozen=True)
class KKTDirect:
    """The saddle-point system by MUMPS LU (:meth:`HybridModel.solve_kkt`)."""

    name: str = "kkt"
    description: str = "KKT matrix [[K, s B^T], [s B, 0]], MUMPS LU"

    def solve(self, model: HybridModel, petsc_options: Mapping[str, Any] | None = None,
              scale: float | None = None, refine: bool | None = None) -> HybridSolution:
        return model.solve_kkt(petsc_options=petsc_options, scale=scale, refine=refine)


@dataclass(frozen=True)
class CondensedDirect:
    """The condensed SPD system by MUMPS Cholesky (:meth:`HybridModel.solve_condensed`)."""

    name: str = "condensed"
    description: str = "condensed Z^T K Z, MUMPS Cholesky"

    def solve(self, model: HybridModel, petsc_options: Mapping[str, Any] | None = None,
              refine: bool | None = None) -> HybridSolution:
        return model.solve_condensed(petsc_options=petsc_options, refine=refine)


@dataclass(frozen=True)
class CondensedGAMG:
    """The condensed SPD system by CG + GAMG with the rigid-body near null space."""

    name: str = "condensed-gamg"
    description: str = "condensed Z^T K Z, CG + GAMG (rigid-body near null space)"

    def solve(self, model: HybridModel, petsc_options: Mapping[str, Any] | None = None,
              refine: bool | None = None) -> HybridSolution:
        return model.solve_condensed(petsc_options={**GAMG_OPTIONS, **(petsc_options or {})},
                                     near_nullspace=True, refine=refine)


@dataclass(frozen=True)
class CondensedGMG:
    """The condensed SPD system by CG + the geometric multigrid on the particle grids."""

    name: str = "condensed-gmg"
    description: str = "condensed Z^T K Z, CG + geometric multigrid on the particle grids"

    def solve(self, model: HybridModel, petsc_options: Mapping[str, Any] | None = None,
              multigrid: Mapping[str, Any] | None = None, refine: bool | None = None,
              storage: str = "sbaij") -> HybridSolution:
        return solve_condensed_gmg(model, petsc_options, multigrid=multigrid, refine=refine, storage=storage)


def solve_condensed_gmg(
    model: HybridModel,
    petsc_options: Mapping[str, Any] | None = None,
    petsc_options_prefix: str = "pdcuf_gmg_",
    multigrid: Mapping[str, Any] | None = None,
    refine: bool | None = None,
    storage: str = "sbaij",
) -> HybridSolution:
    """The condensed solve preconditioned by the geometric multigrid (route ``"condensed-gmg"``).

    Same system ``Z^T K Z v = Z^T F`` and the same recovery of U and lambda as
    :meth:`HybridModel.solve_condensed`; CG with the geometric multigrid of
    :mod:`dolfinx_pdcuf.coupling.multigrid` (:data:`~dolfinx_pdcuf.coupling.multigrid.GMG_OPTIONS`).
    Measured on S2 at dx = 1 (TE4, 223,350 condensed dofs, benchmarks/bench_gmg.py): 8 CG
    iterations and 13 s for set-up and iterations, where CG + GAMG took 143 iterations and 179 s.

    Args:
        model: The coupled model.
        petsc_options: Overrides of ``GMG_OPTIONS`` (names without the prefix).
        petsc_options_prefix: Options prefix of the KSP.
        multigrid: The hierarchy's parameters (``max_levels``, ``coarse_pd_dofs``,
            ``min_nodes``, ``fe_coarse``, ``fe_coarse_step``;
            :func:`~dolfinx_pdcuf.coupling.multigrid.hybrid_prolongations`) and the smoother's
            sweeps ``smoothing=(finest, coarser)`` (default (2, 2); (1, 3) is faster on some
            models, slower on others: :mod:`dolfinx_pdcuf.coupling.multigrid`).
        refine: Refine with the residual in extended precision (off by default for this
            iterative route: each step is another CG solve to 1e-6;
            :meth:`HybridModel.solve_condensed_system`).
        storage: How PETSc holds every level: ``"sbaij"`` (the upper triangles,
            :func:`~dolfinx_pdcuf.coupling.system.petsc_symmetric_from_rows`: half the memory,
            products 1.7 times faster on the full S2; on N ranks the smoothed levels are
            operators of products and the diagonal on the rows as they were written,
            :class:`~dolfinx_pdcuf.coupling.system.SBAIJOperator`, for Krylov smoothers with
            Jacobi) or ``"aij"`` (both triangles: for options SBAIJ does not support, e.g. ILU,
            SOR or block Jacobi smoothers on N ranks).

    Returns:
        The solution; ``info.times`` has the phases (``assemble``, ``system`` (condensation),
        ``mg_hierarchy``, ``mg_galerkin``, ``petsc_setup``, ``factor_setup`` (PCMG set-up:
        smoother eigenvalue estimates, coarse factorisation), ``solve`` (CG iterations),
        ``recover``) and ``info.dofs`` the size of every level (``mg_level<l>``).

    Raises:
        SingularSystemError: If CG does not converge to the backward-error limit of
            :func:`~dolfinx_pdcuf.solvers.solve_linear`.
        InputError: If ``storage`` is neither ``"sbaij"`` nor ``"aij"``, or ``multigrid`` holds an
            unknown key or a bad smoothing.
    """
    if storage not in ("sbaij", "aij"):
        raise InputError(f"condensed-gmg: storage={storage!r}; expected 'sbaij' (upper triangles, the default) "
                         "or 'aij'.")
    symmetric = storage == "sbaij"
    options = {**GMG_OPTIONS, **(petsc_options or {})}
    same_on_all_ranks(model.comm, repr(sorted((str(k), repr(v)) for k, v in dict(multigrid or {}).items())),
                      "the multigrid options")
    multigrid_options(multigrid)  # checked before any assembly

    def hierarchy(system, Kc_rows, indep, layout):
        return system.multigrid(Kc_rows, indep, layout, multigrid, symmetric=symmetric)

    # by default every level as SBAIJ (upper triangles): CG, the Chebyshev-Jacobi smoothers
    # and the coarse Cholesky need only products, diagonals and the upper triangle
    try:
        return model.solve_condensed_system(options, petsc_options_prefix, near_nullspace=False,
                                            ksp_setup=hierarchy, refine=refine, symmetric_storage=symmetric)
    except (ConvergenceError, InputError) as exc:
        # an operation or a factorisation that PETSc has for AIJ but not for SBAIJ (ILU smoothers;
        # its own Cholesky of SBAIJ takes the natural ordering only); on N ranks the smoothed levels
        # have products and the diagonal only (SBAIJOperator)
        codes = ("PETSC_ERR_SUP", "PETSC_ERR_MISSING_FACTOR", "PETSC_ERR_USER", "PETSC_ERR_PYTHON")
        if symmetric and any(code in str(exc) for code in codes):
            held = ("SBAIJ (upper triangles only)" if model.comm.size == 1 else
                    "operators of products and the diagonal on their upper triangles (SBAIJOperator: Krylov "
                    "smoothers with pc_type jacobi or none), the coarsest SBAIJ")
            raise type(exc)(f"{exc} The multigrid levels are {held}; for smoothers or options that need more "
                            "(SOR, block Jacobi, ILU) pass storage='aij' to the condensed-gmg route.") from exc
        raise


for _route in (KKTDirect(), CondensedDirect(), CondensedGAMG(), CondensedGMG()):
    register_route(_route)
del _route
