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
    FE_COARSE_SPACES,
    SMOOTHING,
    galerkin_operators,
    galerkin_product,
    grid_prolongation,
    hybrid_prolongations,
    mg_setup,
    multigrid_options,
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


@pytest.mark.parametrize("sparse_box", [False, True])
def test_pd_coarsening_is_the_dof_level_grid_prolongation(sparse_box):
    """A level's PD block is kron(grid_prolongation, I_3) on the level's dofs without its empty columns.

    The level's nodes are an irregular subset of a box (a zone's shape), its dofs a random
    subset of theirs (tied and fixed dofs left out); with ``sparse_box`` two clusters far apart
    make the coarse grid's box much larger than the entries (the sorted-keys path).
    """
    from dolfinx_pdcuf.coupling.multigrid import GridLevel, _coarsen_pd

    rng = np.random.default_rng(7)
    box = np.stack(np.meshgrid(np.arange(9), np.arange(14), np.arange(6), indexing="ij"), axis=-1).reshape(-1, 3)
    ijk = box[rng.random(box.shape[0]) < 0.7]
    if sparse_box:
        ijk = np.concatenate([ijk, ijk + np.array([400, 0, 300])])
    dofs = np.sort(rng.choice(3 * ijk.shape[0], size=2 * ijk.shape[0], replace=False))
    level = GridLevel((ijk,), (dofs,), 0, ((False, False, False),))
    blocks, coarse = _coarsen_pd(level, 5)
    P, cijk, flags = grid_prolongation(ijk, 5)
    ref = sp.csr_array(sp.kron(P, sp.identity(3, format="csr"), format="csr")[dofs])
    used = np.flatnonzero(np.diff(ref.tocsc().indptr) > 0)
    ref = sp.csr_array(ref[:, used])
    got = blocks[0]
    assert got.shape == ref.shape
    np.testing.assert_array_equal(got.indptr, ref.indptr)
    np.testing.assert_array_equal(got.indices, ref.indices)
    np.testing.assert_array_equal(got.data, ref.data)
    kept_nodes = np.unique(used // 3)
    np.testing.assert_array_equal(coarse.pd_nodes[0], cijk[kept_nodes])
    np.testing.assert_array_equal(coarse.pd_dofs[0], 3 * np.searchsorted(kept_nodes, used // 3) + used % 3)
    assert coarse.coarsened == (flags,)
    # the numbering alone (each node's parents once, marked per component) and the rows formed on demand:
    # the same coarse level and the same block, to the bit
    from dolfinx_pdcuf.coupling.multigrid import _coarsen_pd_rows

    rules, coarse2 = _coarsen_pd_rows(level, 5)
    for a, b in ((coarse2.pd_nodes[0], coarse.pd_nodes[0]), (coarse2.pd_dofs[0], coarse.pd_dofs[0])):
        np.testing.assert_array_equal(a, b)
    again = rules[0].rows()
    for name in ("indptr", "indices", "data"):
        np.testing.assert_array_equal(getattr(again, name), getattr(got, name))


def test_grid_prolongation_rejects_bad_input():
    with pytest.raises(InputError, match="integer"):
        grid_prolongation(np.zeros((4, 3)))
    with pytest.raises(InputError, match="min_nodes"):
        grid_prolongation(np.zeros((4, 3), dtype=int), min_nodes=2)


def test_prolongation_rows_formed_on_demand_equal_the_whole(thin_model):
    """A LevelProlongation's rows of any dofs, in any order, are those rows of the whole matrix to the bit
    (the PD blocks formed from the grid rule, the FE block held); rows outside it are refused.
    """
    from dolfinx_pdcuf.coupling.multigrid import LevelProlongation, hybrid_prolongation_rows

    _, model = thin_model
    Ls, _ = hybrid_prolongation_rows(model.hybrid, coarse_pd_dofs=1000)
    Ps, _ = hybrid_prolongations(model.hybrid, coarse_pd_dofs=1000)
    rng = np.random.default_rng(3)
    for L, P in zip(Ls, Ps):
        assert isinstance(L, LevelProlongation) and L.shape == P.shape
        whole = L.rows()
        for name in ("indptr", "indices", "data"):
            np.testing.assert_array_equal(getattr(whole, name), getattr(P, name))
        sel = rng.choice(P.shape[0], size=P.shape[0] // 3, replace=False)  # PD and FE rows, unsorted
        got, ref = L.rows(sel), sp.csr_array(P[sel])
        assert got.shape == ref.shape
        for name in ("indptr", "indices", "data"):
            np.testing.assert_array_equal(getattr(got, name), getattr(ref, name))
        assert L.rows(np.empty(0, dtype=np.int64)).shape == (0, P.shape[1])
        with pytest.raises(ValueError, match="outside"):
            L.rows([P.shape[0]])


def test_hybrid_prolongations_rows_and_levels(thin_model):
    """On the condensed dofs: right shapes, rows sum to one (also next to the tied layer), FE identity."""
    _, model = thin_model
    h = model.hybrid
    Z, indep = h.condensation()
    Ps, levels = hybrid_prolongations(h, coarse_pd_dofs=1000)  # a Taylor beam keeps its FE dofs (fe_coarse)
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
    # the product of some rows (one rank's share) and of the rest sum to the whole; = P^T (A P)
    P = Ps[0]
    rows = np.arange(A.shape[0]) % 3 == 0
    whole = galerkin_product(A, P)
    ref = sp.csr_array(P.T @ (A @ P))
    assert abs(whole - ref).max() <= 1e-13 * abs(ref).max()
    parts = galerkin_product(A[rows], P, P[rows]) + galerkin_product(A[~rows], P, P[~rows])
    assert abs(parts - ref).max() <= 1e-13 * abs(ref).max()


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


@pytest.mark.parametrize("smoothing", [(0, 2), (2,), (2, 2, 2), "22", 2, (1.5, 2), (True, 2), (2, None)])
def test_gmg_rejects_bad_smoothing(thin_model, smoothing):
    with pytest.raises(InputError, match=r"multigrid smoothing = .*two whole numbers >= 1"):
        multigrid_options({"smoothing": smoothing})
    if smoothing == (0, 2):  # refused where it enters the route, before any assembly
        _, model = thin_model
        with pytest.raises(InputError, match="smoothing"):
            solve_condensed_gmg(model.hybrid, multigrid={"smoothing": smoothing})


def test_mg_setup_sweeps_per_level_and_options_override():
    """``smoothing`` sets the Chebyshev sweeps of the finest level and of the coarser smoothed ones;
    PETSc's options for every level or for one level still win over it.
    """
    from petsc4py import PETSc

    n = [33, 17, 9, 5]  # 1D grids, each coarse node on every other fine one
    A = sp.diags([-np.ones(n[0] - 1), 2 * np.ones(n[0]), -np.ones(n[0] - 1)], [-1, 0, 1], format="csr")
    Ps = []
    for nf, nc in zip(n[:-1], n[1:]):
        i = np.arange(nf)
        odd = i[i % 2 == 1]  # between two coarse nodes: half of each
        rows = np.concatenate([i[i % 2 == 0], odd, odd])
        cols = np.concatenate([i[i % 2 == 0] // 2, odd // 2, odd // 2 + 1])
        vals = np.concatenate([np.ones(nc), np.full(2 * odd.size, 0.5)])
        Ps.append(sp.csr_array((vals, (rows, cols)), shape=(nf, nc)))
    As = galerkin_operators(A, Ps)
    assert multigrid_options(None) == ({}, SMOOTHING)

    def sweeps(smoothing, options):
        prefix = "test_sweeps_"
        opts = PETSc.Options()
        for k, v in options.items():
            opts[prefix + k] = v
        ksp = PETSc.KSP().create(PETSc.COMM_SELF)
        M = PETSc.Mat().createAIJ(A.shape, csr=(A.indptr, A.indices, A.data), comm=PETSc.COMM_SELF)
        ksp.setOperators(M)
        ksp.setOptionsPrefix(prefix)
        try:
            mg_setup(Ps, As, smoothing)(ksp)
            ksp.setFromOptions()
            ksp.setUp()  # PCMG reads its smoothers' options here
            pc = ksp.getPC()
            return [pc.getMGSmoother(level).getTolerances()[3] for level in range(1, pc.getMGLevels())]
        finally:
            for k in options:
                opts.delValue(prefix + k)
            ksp.destroy()
            M.destroy()

    # levels coarse (0) to fine (3): the smoothed ones are 1, 2 and 3 (the finest)
    assert sweeps((1, 3), {}) == [3, 3, 1]
    assert sweeps(SMOOTHING, {}) == [SMOOTHING[1]] * 2 + [SMOOTHING[0]]
    assert sweeps((1, 3), {"mg_levels_ksp_max_it": 4}) == [4, 4, 4]
    assert sweeps((1, 3), {"mg_levels_2_ksp_max_it": 5}) == [3, 5, 1]


def test_gmg_smoothing_matches_kkt(thin_model):
    """Other sweeps per level give the same solution (the KKT direct one, to 1e-8), and reach the solve:
    three sweeps on the finest level (the only smoothed one of this two-level hierarchy) take fewer CG
    iterations than two (measured 6 against 8; one sweep: 8).
    """
    _, model = thin_model
    h = model.hybrid
    ref = h.solve_kkt()
    assert multigrid_options({"smoothing": (1, 3), "coarse_pd_dofs": 2000}) == ({"coarse_pd_dofs": 2000}, (1, 3))
    its = {}
    for smoothing in (SMOOTHING, (1, 3), (3, 1)):
        sol = solve_condensed_gmg(h, multigrid={"smoothing": smoothing})
        its[smoothing] = sol.info.solve.iterations
        assert 0 < its[smoothing] <= 40
        for a, b in ((sol.U, ref.U), (sol.lam, ref.lam)):
            assert np.linalg.norm(a - b) <= 1e-8 * np.linalg.norm(b)
    assert SMOOTHING == (2, 2) and its[(3, 1)] < its[SMOOTHING]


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


@pytest.fixture(scope="module")
def bar_l9():
    """S1 bar with L9 near the PD zone and TE1 beyond (joints: FE slave dofs), 3 B2 elements per piece."""
    case = bar_scene("L9", m=3.0, interface="layer", far_kinematics="TE1", n_elements=3, near_margin=10.0)
    return case, build(case.scene)


def _fe_rows(h, fine):
    """Per fine FE row of level 0: (beam, axial node, section node, component) from the beams' dof layout."""
    _, indep = h.condensation()
    fe = indep[indep >= h.fe_offset] - h.fe_offset
    bm = h.beam_model
    beam_of = np.searchsorted(bm.offsets, fe, side="right") - 1
    out = np.empty((fe.size, 4), dtype=np.int64)
    for b, beam in enumerate(bm.beams):
        sel = beam_of == b
        full = np.flatnonzero(beam.used)[fe[sel] - bm.offsets[b]]  # full index (node * M + term) * 3 + comp
        out[sel] = np.column_stack([np.full(full.size, b), full // (3 * beam.M), (full // 3) % beam.M, full % 3])
    assert out.shape[0] == fine.n_fe
    return out


@pytest.mark.parametrize(("space", "exact", "not_exact"), [
    ("TE2", [(0, 0), (1, 0), (0, 1), (2, 0), (1, 1), (0, 2)], [(2, 1), (1, 2)]),
    ("TE1", [(0, 0), (1, 0), (0, 1)], [(1, 1), (2, 0)]),
    ("LP1", [(0, 0), (1, 0), (0, 1), (1, 1)], [(2, 0), (0, 2)]),
])
def test_fe_coarse_space_reproduces_its_fields(bar_l9, space, exact, not_exact):
    """The FE block of P_0 holds exactly the fields of its coarse space at the L9 section nodes.

    A field ``u_c = sum a_{i c p} x^p1 z^p2`` (coefficients random per axial node i and
    component c) sampled at the L9 nodes is in the range of P_0's FE block (least-squares
    residual at round-off) for the monomials of the coarse space (TE2: degree 2; LP1: the
    bilinear ones on the one-cell section), and is not for a monomial outside it. The TE1
    beams keep their dofs (identity block).
    """
    _, model = bar_l9
    h = model.hybrid
    Ps, levels = hybrid_prolongations(h, fe_coarse=space, fe_coarse_step=0)
    fine, coarse = levels[0], levels[1]
    assert coarse.n_fe < fine.n_fe and fine.fe_spaces == ("TE1", "L9", "L9", "TE1")
    expected = "TE1" if space == "TE1" else space
    assert coarse.fe_spaces == ("TE1", expected, expected, "TE1")
    Pfe = sp.csr_array(Ps[0][fine.n_pd:, coarse.n_pd:])
    assert Ps[0][fine.n_pd:, : coarse.n_pd].nnz == 0 and Ps[0][: fine.n_pd, coarse.n_pd:].nnz == 0
    rows = _fe_rows(h, fine)
    beams = h.beam_model.beams
    lagrange = np.isin(rows[:, 0], [i for i, b in enumerate(beams) if b.kinematics == "L9"])
    # the TE1 beams' rows: identity onto their own coarse dofs
    taylor = Pfe[np.flatnonzero(~lagrange)]
    assert taylor.nnz == taylor.shape[0] and np.all(taylor.data == 1.0)
    rng = np.random.default_rng(7)

    def residual(powers):
        u = np.zeros(fine.n_fe)
        for b in np.unique(rows[lagrange, 0]):
            sel = np.flatnonzero(rows[:, 0] == b)
            xz = beams[b].expansion.node_coordinates()[rows[sel, 2]]
            a = rng.standard_normal((beams[b].axial.num_nodes, 3, len(powers)))
            mono = np.column_stack([xz[:, 0] ** p * xz[:, 1] ** q for p, q in powers])  # (n, terms)
            u[sel] = np.einsum("nt,nt->n", a[rows[sel, 1], rows[sel, 3]], mono)
        c = np.linalg.lstsq(Pfe.toarray(), u, rcond=None)[0]
        return np.linalg.norm(Pfe @ c - u) / np.linalg.norm(u)

    assert residual(exact) < 1e-10
    for p in not_exact:
        assert residual([p]) > 1e-3


@pytest.mark.parametrize(("space", "step"), [("TE2", 0), ("LP1", 0), ("LP1", -1), ("LP1", None), ("LP1", 9)])
def test_gmg_fe_coarse_matches_kkt(bar_l9, space, step):
    """CG + GMG with an FE coarse space (at the first, the last or an extra step) = the KKT direct solve.

    Measured: 9 - 10 CG iterations (8 with every FE dof kept), U within 2e-12 of the KKT solve.
    """
    case, model = bar_l9
    h = model.hybrid
    ref = h.solve_kkt()
    sol = solve_condensed_gmg(h, multigrid={"fe_coarse": space, "fe_coarse_step": step})
    levels = [v for k, v in sol.info.dofs.items() if k.startswith("mg_level")]
    full = solve_condensed_gmg(h, multigrid={"fe_coarse": None})
    full_levels = [v for k, v in full.info.dofs.items() if k.startswith("mg_level")]
    assert levels[-1] < full_levels[-1]  # the FE block was coarsened
    assert len(levels) == len(full_levels) + (step is None or step == 9)
    print(f"GMG with {space} at step {step}: {sol.info.solve.iterations} CG iterations, levels {levels}, "
          f"|dU|/|U| = {np.linalg.norm(sol.U - ref.U) / np.linalg.norm(ref.U):.1e}")
    assert 0 < sol.info.solve.iterations <= 15
    assert np.linalg.norm(sol.U - ref.U) <= 1e-8 * np.linalg.norm(ref.U)
    assert np.linalg.norm(sol.lam - ref.lam) <= 1e-8 * np.linalg.norm(ref.lam)
    pts = [case.points[k] for k in case.points][:2]
    u_ref = ref.beam_solution().displacement(pts)
    # components that vanish (1e-14, round-off) are compared against the displacement's size
    np.testing.assert_allclose(sol.beam_solution().displacement(pts), u_ref, rtol=1e-8, atol=1e-8 * np.abs(u_ref).max())


def test_fe_coarse_rejects_bad_options(bar_l9):
    _, model = bar_l9
    h = model.hybrid
    assert set(FE_COARSE_SPACES) == {"TE1", "TE2", "LP1"}
    with pytest.raises(InputError, match="fe_coarse='TE3'"):
        hybrid_prolongations(h, fe_coarse="TE3")
    with pytest.raises(InputError, match="fe_coarse_step"):
        hybrid_prolongations(h, fe_coarse="LP1", fe_coarse_step="last")
    with pytest.raises(InputError, match="fe_coarse"):
        solve_condensed_gmg(h, multigrid={"fe_coarse": "L4"})


def test_fe_coarse_default_at_last_pd_step(bar_l9):
    """By default the L9 beams take LP1 at the last PD coarsening step only; the levels above keep every FE dof."""
    _, model = bar_l9
    Ps, levels = hybrid_prolongations(model.hybrid, coarse_pd_dofs=500)
    assert len(levels) >= 3
    for P, fine, coarse in zip(Ps[:-1], levels[:-2], levels[1:-1]):
        assert coarse.fe_spaces == fine.fe_spaces == ("TE1", "L9", "L9", "TE1") and coarse.n_fe == fine.n_fe
        assert (P[fine.n_pd:, coarse.n_pd:] != sp.identity(fine.n_fe)).nnz == 0
    assert levels[-1].fe_spaces == ("TE1", "LP1", "LP1", "TE1") and levels[-1].n_fe < levels[-2].n_fe
    assert levels[-1].n_pd < levels[-2].n_pd
