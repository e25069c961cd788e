"""Solver routes: the registry, the "auto" rule, and a route registered from outside the package.

Every route solves the same coupled equations, so on the S1 bar (docs/scenes.md) each must
reproduce the KKT solution (U and the multipliers) to the solvers' tolerance; a new route is
one class and one ``register_route`` call, after which scenes, the CLI and sweeps take it by name.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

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
