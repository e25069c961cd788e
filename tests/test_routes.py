"""Solver routes: the registry, the "auto" rule, and a route registered from outside the package.

Every route solves the same coupled equations, so on the S1 bar (docs/scenes.md) each must
reproduce the KKT solution (U and the multipliers) to the solvers' tolerance; a new route is
one class and one ``register_route`` call, after which scenes, the CLI and sweeps take it by name.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
import scipy.sparse as sp

import dolfinx_pdcuf as pc
from dolfinx_pdcuf import cli
from dolfinx_pdcuf.coupling import routes
from dolfinx_pdcuf.coupling.hybrid import HybridModel, HybridSolution
from dolfinx_pdcuf.scene.builtin import bar_scene


@pytest.fixture(scope="module")
def bar():
    case = bar_scene("TE1", m=2, dx=1.0)
    model = pc.build(case.scene)
    return model, model.solve(route="kkt")


@dataclass(frozen=True)
class JacobiCG:
    """A toy route from outside the package: the condensed system by CG + Jacobi."""

    name: str = "condensed-jacobi"
    description: str = "condensed Z^T K Z, CG + Jacobi (a test route)"

    def solve(self, model: HybridModel, petsc_options=None) -> HybridSolution:
        """The condensed solve with CG + Jacobi options."""
        opts = {"ksp_type": "cg", "pc_type": "jacobi", "ksp_rtol": 1e-13, "ksp_max_it": 20000,
                **(petsc_options or {})}
        return model.solve_condensed(petsc_options=opts)


@pytest.fixture
def toy_route():
    routes.register_route(JacobiCG())
    yield "condensed-jacobi"
    routes.unregister_route("condensed-jacobi")


def test_builtin_routes_registered():
    assert routes.route_names()[:4] == ("kkt", "condensed", "condensed-gamg", "condensed-gmg")
    for name in routes.route_names():
        assert isinstance(routes.get_route(name), routes.SolverRoute)


@pytest.mark.parametrize("route", ["condensed", "condensed-gamg", "condensed-gmg"])
def test_every_route_gives_the_kkt_solution(bar, route):
    model, ref = bar
    sol = model.solve(route=route)
    U0, U = ref.hybrid.U, sol.hybrid.U
    assert np.linalg.norm(U - U0) <= 1e-8 * np.linalg.norm(U0)
    lam0, lam = ref.hybrid.lam, sol.hybrid.lam
    assert np.linalg.norm(lam - lam0) <= 1e-6 * np.linalg.norm(lam0)


def test_routes_and_output_read_the_neighbour_tables_by_rows(tmp_path):
    """No route, and not the XDMF output, forms a PD zone's whole neighbour table (kept as the grid's
    index map, its rows formed where they are read).
    """
    from dolfinx_pdcuf.io.xdmf import write_scene

    model = pc.build(bar_scene("L9", m=3, dx=1.0).scene)
    for name in routes.route_names():
        sol = model.solve(route=name)
        assert not any(b.neighbours.stored for b in model.hybrid.blocks), name
    write_scene(sol, tmp_path)
    assert not any(b.neighbours.stored for b in model.hybrid.blocks)


def test_gmg_storage_sbaij_and_aij(bar):
    """The multigrid's levels as SBAIJ (default) or AIJ: the same solution; options SBAIJ cannot serve name the cure."""
    from dolfinx_pdcuf.coupling.multigrid import GMG_OPTIONS

    model, ref = bar
    sb = routes.solve(model.hybrid, "condensed-gmg")
    aij = routes.solve(model.hybrid, "condensed-gmg", storage="aij")
    assert sb.info.solve.iterations == aij.info.solve.iterations
    assert np.linalg.norm(sb.U - aij.U) <= 1e-10 * np.linalg.norm(aij.U)
    assert np.linalg.norm(sb.U - ref.hybrid.U) <= 1e-8 * np.linalg.norm(ref.hybrid.U)
    # PETSc's ILU exists for AIJ only
    ilu = {"mg_levels_pc_type": "ilu"}
    assert GMG_OPTIONS["mg_levels_pc_type"] == "jacobi"
    with pytest.raises(pc.InputError, match="storage='aij'"):
        routes.solve(model.hybrid, "condensed-gmg", ilu)
    sol = routes.solve(model.hybrid, "condensed-gmg", ilu, storage="aij")
    assert np.linalg.norm(sol.U - aij.U) <= 1e-8 * np.linalg.norm(aij.U)
    with pytest.raises(pc.InputError, match="storage='dense'"):
        routes.solve(model.hybrid, "condensed-gmg", storage="dense")


def test_gmg_aij_levels_with_petscs_own_coarse_factorisation():
    """AIJ levels flagged symmetric but not structurally symmetric: PETSc's own coarse LU / Cholesky solve.

    A Galerkin product drops an entry that sums to exactly zero on one side and keeps its
    round-off on the other; PETSc took the symmetric flag for structural symmetry too, and its
    nested-dissection ordering then looped forever on the S1 bar's coarse operator (node layout,
    dx = 2). In a child process, so that a relapse fails by its timeout instead of hanging the run.
    """
    import subprocess
    import sys

    code = """
import numpy as np
from mpi4py import MPI
import dolfinx_pdcuf
from dolfinx_pdcuf.coupling import routes
from dolfinx_pdcuf.scene.builder import build
from dolfinx_pdcuf.scene.builtin import bar_scene
hy = build(bar_scene("L4", m=3.0, dx=2.0, layout="node").scene, MPI.COMM_SELF).hybrid
ref = routes.solve(hy, "condensed-gmg")
for kind in ("lu", "cholesky"):
    opts = {"mg_coarse_pc_type": kind, "mg_coarse_pc_factor_mat_solver_type": "petsc"}
    sol = routes.solve(hy, "condensed-gmg", opts, storage="aij")
    print(kind, sol.info.solve.iterations, np.linalg.norm(sol.U - ref.U) / np.linalg.norm(ref.U))
"""
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    rows = [line.split() for line in run.stdout.splitlines()]
    assert [r[0] for r in rows] == ["lu", "cholesky"]
    assert all(int(r[1]) < 30 and float(r[2]) < 1e-9 for r in rows), rows


def test_auto_rule(bar):
    model, _ = bar
    assert model.pd_dofs <= routes.DIRECT_MAX_PD_DOFS
    assert routes.choose_route(model.hybrid) == "kkt"
    assert model.solve(route="auto").hybrid.info.method == "kkt"


def test_route_registered_from_outside(bar, toy_route):
    model, ref = bar
    sol = model.solve(route=toy_route)
    assert np.linalg.norm(sol.hybrid.U - ref.hybrid.U) <= 1e-8 * np.linalg.norm(ref.hybrid.U)
    assert sol.hybrid.info.solve.options["pc_type"] == "jacobi"
    # the command line offers it too
    assert toy_route in cli._solver_choices()


def test_unknown_route_names_the_registered_ones(bar):
    model, _ = bar
    with pytest.raises(pc.InputError, match="condensed-gmg"):
        model.solve(route="lu")


@pytest.mark.parametrize("bad, match", [
    (object(), "not a solver route"),
    (JacobiCG(name="auto"), "reserved"),
    (JacobiCG(name="kkt"), "exists already"),
])
def test_register_route_rejects(bad, match):
    with pytest.raises(pc.InputError, match=match):
        routes.register_route(bad)


def test_mg_options_point_to_the_route(bar):
    model, _ = bar
    with pytest.raises(pc.InputError, match="condensed-gmg"):
        model.hybrid.solve_condensed(petsc_options={"pc_type": "mg"})


# -- refinement with the residual in extended precision -------------------------------------------
def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


def test_extended_refinement_removes_the_floor_of_a_direct_solve() -> None:
    """A 1D Laplacian of 100,000 unknowns (cond ~ 4e9) with an integer solution, so that b and the
    residual in extended precision are exact: LU alone leaves a forward error of 5e-10 (measured),
    refined with the accurate residual 7e-15.
    """
    from dolfinx_pdcuf.linalg import EXTENDED, matvec_extended
    from dolfinx_pdcuf.solvers import petsc_matrix, solve_petsc

    n = 100_000
    A = sp.csr_array(sp.diags([-np.ones(n - 1), 2 * np.ones(n), -np.ones(n - 1)], [-1, 0, 1], format="csr"))
    x_true = np.random.default_rng(0).integers(-1000, 1000, n).astype(float)
    b = A @ x_true  # integers: exact
    M = petsc_matrix(A)
    bv = M.createVecLeft()
    bv.array[:] = b

    def residual(x, r) -> None:  # noqa: ANN001
        r.array[:] = b.astype(EXTENDED) - matvec_extended(A, x.array)

    plain, p_info = solve_petsc(M, bv)
    refined, r_info = solve_petsc(M, bv, residual=residual)
    e_plain, e_refined = _rel(plain.array, x_true), _rel(refined.array, x_true)
    assert p_info.extended_refinements == 0 and r_info.extended_refinements >= 1
    assert e_refined <= 1e-13 and e_refined < 1e-3 * e_plain
    for v in (plain, refined, bv):
        v.destroy()
    M.destroy()


def test_refined_direct_routes_agree_on_thin_walls() -> None:
    """The thin-walled quick S3: unrefined, the KKT and the condensed routes differ by 5e-10 (cond(K) times the
    round-off of two different factorisations, measured); refined with the residual of the coupled equations
    in extended precision (their default) by 1.6e-13 in U and 2.7e-13 in lambda.
    """
    from dolfinx_pdcuf.scene.builtin import panel_scene

    h = pc.build(panel_scene("L9", dx=2.0).scene).hybrid
    kkt, cond = h.solve_kkt(), h.solve_condensed()
    assert kkt.info.solve.extended_refinements >= 1 and cond.info.solve.extended_refinements >= 1
    assert _rel(kkt.U, cond.U) <= 2e-12 and _rel(kkt.lam, cond.lam) <= 2e-12


def test_refine_is_on_for_direct_routes_and_asked_for_iterative_ones(bar) -> None:
    model, _ = bar
    h = model.hybrid
    kkt = routes.solve(h, "kkt")
    assert kkt.info.solve.extended_refinements >= 1
    assert routes.solve(h, "kkt", refine=False).info.solve.extended_refinements == 0
    gmg = routes.solve(h, "condensed-gmg")
    assert gmg.info.solve.extended_refinements == 0
    refined = model.solve(route="condensed-gmg", refine=True).hybrid
    assert refined.info.solve.extended_refinements >= 1
    assert _rel(refined.U, kkt.U) <= 1e-12 and _rel(refined.lam, kkt.lam) <= 1e-11
    with pytest.raises(pc.InputError, match="refine = 'yes'"):
        routes.solve(h, "condensed", refine="yes")


def test_route_options_reach_the_route_and_are_checked(bar, toy_route) -> None:
    """The scene's solve passes route options on (the same solve as the route's own); an option the
    route does not take is refused before the solve, naming what it takes; without a PD zone they
    are ignored with a warning.
    """
    model, _ = bar
    h = model.hybrid
    sweeps = {"smoothing": (3, 1)}
    direct = routes.solve(h, "condensed-gmg", multigrid=sweeps)
    via_scene = model.solve(route="condensed-gmg", multigrid=sweeps).hybrid
    assert np.array_equal(via_scene.U, direct.U) and np.array_equal(via_scene.lam, direct.lam)
    assert via_scene.info.solve.iterations != routes.solve(h, "condensed-gmg").info.solve.iterations
    with pytest.raises(pc.InputError, match=r"route 'kkt' does not take the option\(s\) \['multigrid'\]; "
                                            r"it takes \['refine', 'scale'\]"):
        routes.solve(h, "kkt", multigrid=sweeps)
    assert routes.choose_route(h) == "kkt"
    with pytest.raises(pc.InputError, match=r"'auto' chose 'kkt'.*route='condensed-gmg'"):
        model.solve(multigrid=sweeps)
    with pytest.raises(pc.InputError, match=r"'condensed-jacobi' does not take .*\['refine'\]; it takes none"):
        model.solve(route=toy_route, refine=True)
    fe_only = pc.build(bar_scene("TE1", with_pd=False).scene)
    with pytest.warns(UserWarning, match=r"route options \['multigrid'\] are ignored"):
        fe_only.solve(multigrid=sweeps)
