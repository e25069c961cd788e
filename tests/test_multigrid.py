"""Geometric multigrid for the condensed coupled system (dolfinx_pdcuf.coupling.multigrid).

The GMG-preconditioned CG solve must give the KKT direct solution (MUMPS LU of the
saddle-point system, an independent route) on a thin-wall scene, in few iterations; the
prolongations are checked as interpolation operators (rows sum to one, linear fields, and
so the rigid-body motions, are reproduced).
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from mpi4py import MPI

from dolfinx_pdcuf.coupling.multigrid import (
    galerkin_operators,
    grid_prolongation,
    hybrid_prolongations,
)
from dolfinx_pdcuf.coupling.routes import DIRECT_MAX_PD_DOFS, solve_condensed_gmg
from dolfinx_pdcuf.errors import InputError
from dolfinx_pdcuf.scene.builder import build
from dolfinx_pdcuf.scene.builtin import bar_scene, ibeam_scene

pytestmark = pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="the coupled model is serial")


@pytest.fixture(scope="module")
def thin_model():
    """S2 shortened to L = 500 (PD zones 100 long), dx = 2: walls 5 particles thick, 21k PD dofs."""
    case = ibeam_scene("TE1", dx=2.0, length=500.0, n_elements=10)
    return case, build(case.scene)


@pytest.mark.parametrize("min_nodes", [3, 5])
@pytest.mark.parametrize("shape", [(7, 4, 9), (2, 11, 5)])
def test_grid_prolongation_interpolates(shape, min_nodes):
    """Rows sum to one and linear fields are exact (trilinear interpolation), per direction coarsened or not."""
    ijk = np.stack(np.meshgrid(*[np.arange(n) for n in shape], indexing="ij"), axis=-1).reshape(-1, 3)
    P, cijk, coarsened = grid_prolongation(ijk, min_nodes)
    assert P.shape == (ijk.shape[0], cijk.shape[0])
    assert coarsened == tuple(n >= min_nodes for n in shape)
    np.testing.assert_allclose(P.sum(axis=1), 1.0, atol=1e-14)
    # coarse node c sits at fine index 2 c along a coarsened direction, c otherwise
    xc = cijk * np.where(coarsened, 2, 1)
    for d in range(3):
        np.testing.assert_allclose(P @ xc[:, d], ijk[:, d], atol=1e-12)
    n_coarse = np.prod([(n + 2) // 2 if c else n for n, c in zip(shape, coarsened)])
    assert cijk.shape[0] == n_coarse


def test_grid_prolongation_rejects_bad_input():
    with pytest.raises(InputError, match="integer"):
        grid_prolongation(np.zeros((4, 3)))
    with pytest.raises(InputError, match="min_nodes"):
        grid_prolongation(np.zeros((4, 3), dtype=int), min_nodes=2)


def test_hybrid_prolongations_rows_and_levels(thin_model):
    """On the condensed dofs: right shapes, rows sum to one (also next to the tied layer), FE identity."""
    _, model = thin_model
    h = model.hybrid
    Z, indep = h.condensation()
    Ps, levels = hybrid_prolongations(h, coarse_pd_dofs=1000)
    assert len(levels) == len(Ps) + 1 >= 3
    assert levels[0].size == indep.size
    n_fe = int(np.count_nonzero(indep >= h.fe_offset))
    for P, fine, coarse in zip(Ps, levels[:-1], levels[1:]):
        assert P.shape == (fine.size, coarse.size)
        assert coarse.n_pd < fine.n_pd and coarse.n_fe == fine.n_fe == n_fe
        np.testing.assert_allclose(P.sum(axis=1), 1.0, atol=1e-13)
        assert (P[:, : coarse.n_pd].tocsc().indptr[-1] == P[: fine.n_pd].nnz)  # no PD-FE mixing
        fe = P[fine.n_pd:, coarse.n_pd:]
        assert (fe != sp.identity(n_fe)).nnz == 0
    # the walls are 5 particles thick: coarsened once across (5 -> 3 lines), then no more
    assert levels[1].coarsened[0] == (True, True, True)
    assert not all(levels[2].coarsened[0])
    A = sp.csr_array(Z.T @ h.stiffness() @ Z)
    for Ac in galerkin_operators(A, Ps):
        assert abs(Ac - Ac.T).max() <= 1e-12 * abs(Ac).max()


def test_gmg_matches_kkt_direct(thin_model):
    """CG + GMG on the condensed system agrees with the KKT direct solve to 1e-8 (FE dofs, PD field, multipliers)."""
    case, model = thin_model
    h = model.hybrid
    ref = h.solve_kkt()
    sol = solve_condensed_gmg(h)
    its = sol.info.solve.iterations
    print(f"GMG: {its} CG iterations, levels {[v for k, v in sol.info.dofs.items() if k.startswith('mg_level')]}")
    assert 0 < its <= 20  # measured 8; CG + GAMG takes 48 here, so a regression shows
    for a, b in ((sol.U, ref.U), (sol.lam, ref.lam)):
        assert np.linalg.norm(a - b) <= 1e-8 * np.linalg.norm(b)
    pts = [case.points["A"], case.points["B"]]
    np.testing.assert_allclose(sol.beam_solution().displacement(pts), ref.beam_solution().displacement(pts),
                               rtol=1e-8)
    assert sol.info.residual_equilibrium < 1e-9
    assert {"mg_hierarchy", "mg_galerkin", "factor_setup", "solve"} <= set(sol.info.times)


def test_gmg_rejects_unknown_option(thin_model):
    _, model = thin_model
    with pytest.raises(InputError, match="unknown"):
        solve_condensed_gmg(model.hybrid, multigrid={"levels": 3})


def test_scene_route_condensed_gmg(thin_model):
    """SceneModel.solve(route="condensed-gmg") and route "auto" (above DIRECT_MAX_PD_DOFS) are this solve."""
    _, model = thin_model
    assert model.pd_dofs > DIRECT_MAX_PD_DOFS
    ref = solve_condensed_gmg(model.hybrid)
    for route in ("condensed-gmg", "auto"):
        sol = model.solve(route=route)
        assert sol.hybrid.info.solve.options.get("pc_type") == "mg"
        np.testing.assert_allclose(sol.hybrid.U, ref.U, rtol=0, atol=1e-12 * np.abs(ref.U).max())


@pytest.mark.parametrize(("kinematics", "m", "interface", "partial_volume"), [
    ("TE1", 2.0, "face", "none"), ("L4", 3.0, "layer", "none"), ("L9", 3.0, "overlap", "linear")])
def test_gmg_bar_variants(kinematics, m, interface, partial_volume):
    """S1 bar (node layout, PD over the whole section): GMG = KKT for every interface variant.

    Measured: 7 - 9 CG iterations, U and lambda within 3e-12 of the KKT solve.
    """
    model = build(bar_scene(kinematics, m=m, interface=interface, partial_volume=partial_volume).scene)
    ref = model.hybrid.solve_kkt()
    sol = solve_condensed_gmg(model.hybrid)
    assert sol.info.solve.iterations <= 15
    assert np.linalg.norm(sol.U - ref.U) <= 1e-8 * np.linalg.norm(ref.U)
    assert np.linalg.norm(sol.lam - ref.lam) <= 1e-8 * np.linalg.norm(ref.lam)
