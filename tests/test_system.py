"""The distributed coupled system on one rank: it is the serial computation (tests/mpi compares N ranks)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from mpi4py import MPI

from dolfinx_pdcuf.coupling.layout import DofLayout, grid_slabs, model_owners
from dolfinx_pdcuf.coupling.system import petsc_from_rows, petsc_symmetric_from_rows
from dolfinx_pdcuf.errors import InputError
from dolfinx_pdcuf.scene.builder import build
from dolfinx_pdcuf.scene.builtin import bar_scene


@pytest.fixture(scope="module")
def bar():
    return build(bar_scene("L9").scene).hybrid


def _dense(M) -> np.ndarray:
    ai, aj, av = M.getValuesCSR()
    return sp.csr_array((av, aj, ai), shape=M.getSize()).toarray()


def test_one_rank_layout_is_the_natural_order() -> None:
    lay = DofLayout(MPI.COMM_SELF, np.zeros(7, dtype=int))
    assert np.array_equal(lay.petsc, np.arange(7)) and np.array_equal(lay.owned, np.arange(7))
    assert lay.sizes == (7, 7) and (lay.lo, lay.hi) == (0, 7)
    full = np.linspace(0.0, 1.0, 7)
    assert np.array_equal(lay.gather(lay.vec(full)), full)
    with pytest.raises(InputError, match="owners must be ranks"):
        DofLayout(MPI.COMM_SELF, [0, 1])


def test_slabs_cut_the_long_direction_into_equal_counts() -> None:
    ijk = np.stack(np.meshgrid(np.arange(4), np.arange(3), np.arange(12), indexing="ij"), -1).reshape(-1, 3)
    part = grid_slabs(ijk, 3)
    assert np.bincount(part).tolist() == [48, 48, 48]
    for r in range(3):  # slab r holds the planes 4 r <= k < 4 r + 4 of the long direction (k)
        assert set(ijk[part == r, 2]) == set(range(4 * r, 4 * r + 4))
    owners = model_owners([ijk], 9, MPI.COMM_SELF)
    assert owners.shape == (3 * ijk.shape[0] + 9,) and not owners.any()


def test_petsc_from_rows_shares_the_arrays_on_one_rank() -> None:
    A = sp.csr_array(sp.random_array((40, 40), density=0.2, random_state=3) + sp.eye_array(40))
    A.sort_indices()
    lay = DofLayout(MPI.COMM_SELF, np.zeros(40, dtype=int))
    M = petsc_from_rows(A, lay, lay)
    assert np.array_equal(_dense(M), A.toarray())
    A.data[0] += 1.0  # the PETSc matrix reads the same memory: no second copy
    assert _dense(M)[0, A.indices[0]] == A.data[0]
    M.destroy()


def test_petsc_symmetric_from_rows_keeps_the_upper_triangle() -> None:
    """SBAIJ of a symmetric matrix: the same products and diagonal as the matrix, half its entries, its own copy."""
    B = sp.random_array((40, 40), density=0.2, random_state=5)
    A = sp.csr_array(B + B.T + 8.0 * sp.eye_array(40))
    A.sort_indices()
    lay = DofLayout(MPI.COMM_SELF, np.zeros(40, dtype=int))
    M = petsc_symmetric_from_rows(A, lay)
    assert M.getType() == "seqsbaij" and M.isSymmetricKnown() == (True, True)
    assert int(M.getInfo()["nz_used"]) == sp.triu(A).nnz
    x, y = M.createVecs()
    x.array[:] = np.arange(40) % 5 - 2.0
    M.mult(x, y)
    np.testing.assert_allclose(y.array, A @ x.array, rtol=1e-14, atol=1e-14)
    np.testing.assert_array_equal(M.getDiagonal().array, A.diagonal())
    A.data[:] = 0.0  # the SBAIJ matrix holds its own copy
    M.mult(x, y)
    assert np.abs(y.array).max() > 0.0
    M.destroy()


def test_triangle_rows_diagonal_reads_each_rows_first_entry() -> None:
    """TriangleRows.diagonal(): the stored diagonal of each row, zero for a row without one or without entries."""
    from dolfinx_pdcuf.coupling.system import TriangleRows

    A = sp.csr_array(np.array([[4.0, 1.0, 0.0, 2.0],   # diagonal stored
                               [0.0, 0.0, 3.0, 0.0],   # upper entries, no diagonal
                               [0.0, 0.0, 0.0, 0.0],   # empty row
                               [0.0, 0.0, 0.0, -5.0]]))
    rows = TriangleRows(A, sp.csr_array((4, 4)), DofLayout(MPI.COMM_SELF, np.zeros(4, dtype=int)), np.zeros(4))
    np.testing.assert_array_equal(rows.diagonal(), [4.0, 0.0, 0.0, -5.0])


def test_system_rows_are_the_serial_matrices(bar) -> None:
    system = bar.system()
    K = bar.stiffness()
    assert system.K_local is K
    A, rhs, lay, free, s = system.kkt()
    A_ref, rhs_ref, free_ref, s_ref = bar.kkt_system()
    assert s == s_ref and np.array_equal(free, free_ref)
    assert np.abs(_dense(A) - A_ref.toarray()).max() == 0.0
    assert np.array_equal(rhs.array, rhs_ref)
    A.destroy()
    rhs.destroy()
    Z, indep, lay, Kc, Fc = system.condensed()
    Kc_ref = sp.csr_array(Z.T @ K @ Z)
    assert abs(Kc - Kc_ref).max() <= 1e-13 * abs(Kc_ref).max()
    assert np.allclose(Fc, Z.T @ bar.load_vector(), rtol=0, atol=0)


def test_condensed_rows_in_triangles_go_to_petsc_without_a_copy(bar, same_csr) -> None:
    """On one rank the TriangleRows of Kc are its upper triangle, and its natural() the whole Kc; the SBAIJ of the
    upper one works on its arrays; the Galerkin product formed from the upper triangle (C1 + C1^T with
    C1 = P^T (U - D / 2) P) equals that of the whole rows and comes as its upper triangle too.
    """
    from dolfinx_pdcuf.coupling.multigrid import hybrid_prolongations
    from dolfinx_pdcuf.coupling.system import TriangleRows

    system = bar.system()
    Z, indep, lay, Kc, Fc = system.condensed()
    *_, Kt, _ = system.condensed(split=True, triangles=True)
    assert isinstance(Kt, TriangleRows) and Kt.ghost.nnz == 0
    assert abs(Kt.upper - sp.triu(Kc)).max() == 0.0 and Kt.nnz == sp.triu(Kc).nnz
    full = Kt.natural()  # both triangles from the upper one: Kc's lower to its round-off asymmetry
    assert np.array_equal(full.indptr, Kc.indptr) and np.array_equal(full.indices, Kc.indices)
    assert abs(full - Kc).max() <= 1e-14 * abs(Kc).max() and abs(full - full.T).max() == 0.0
    np.testing.assert_array_equal(Kt.diagonal(), Kc.diagonal())
    np.testing.assert_allclose(Kt.abs_row_sums, abs(Kc).sum(axis=1), rtol=1e-14)  # of the whole rows
    M = petsc_symmetric_from_rows(Kt, lay)
    assert M.getType() == "seqsbaij" and M.isSymmetricKnown() == (True, True)
    from petsc4py import PETSc

    from dolfinx_pdcuf.solvers import _NORM_INF, norm_inf

    assert M.getAttr(_NORM_INF) is not None  # recorded by its maker, not computed by PETSc's SBAIJ
    assert norm_inf(M) == pytest.approx(M.norm(PETSc.NormType.INFINITY), rel=1e-13)
    x, y = M.createVecs()
    x.array[:] = np.arange(lay.n) % 5 - 2.0
    M.mult(x, y)
    np.testing.assert_allclose(y.array, Kc @ x.array, rtol=1e-12, atol=1e-12 * abs(Kc).max())
    before = y.array.copy()
    Kt.upper.data[0] *= 2.0  # the same memory
    M.mult(x, y)
    assert y.array[0] == pytest.approx(before[0] + Kc[0, 0] * x.array[0])
    for o in (M, x, y):
        o.destroy()
    Kt.upper.data[0] /= 2.0
    with pytest.raises(ValueError, match="layout of sizes"):
        petsc_symmetric_from_rows(Kt, DofLayout(MPI.COMM_SELF, np.zeros(lay.n + 1, dtype=int)))
    Ps, _ = hybrid_prolongations(bar, indep=indep)
    A_tri, _ = system.galerkin(Kt, Ps[0], lay, split=True)
    A_nat, _ = system.galerkin(Kc, Ps[0], lay)
    assert isinstance(A_tri, TriangleRows)
    assert abs(A_tri.natural() - A_nat).max() <= 1e-13 * abs(A_nat).max()
    assert abs(A_tri.natural() - A_tri.natural().T).max() == 0.0  # symmetric by construction
    np.testing.assert_allclose(A_tri.abs_row_sums, abs(A_tri.natural()).sum(axis=1), rtol=1e-13)
    # without the row sums (the multigrid's levels): only the halves of C1 the upper triangle reads
    # are formed, and the upper triangle is the same to the bit
    A_half, coarse = system.galerkin(Kt, Ps[0], lay, split=True, row_sums=False)
    assert A_half.abs_row_sums is None
    assert all(same_csr(getattr(A_tri, part), getattr(A_half, part)) for part in ("upper", "ghost"))
    M = petsc_symmetric_from_rows(A_half, coarse)
    assert M.getAttr(_NORM_INF) is None  # no sums: nothing recorded, PETSc's own norm if asked
    assert norm_inf(M) == pytest.approx(abs(A_tri.natural()).sum(axis=1).max(), rel=1e-13)
    M.destroy()


def test_solutions_recover_the_multipliers_from_the_system(bar) -> None:
    kkt, cond = bar.solve_kkt(), bar.solve_condensed()
    assert np.linalg.norm(kkt.U - cond.U) <= 1e-10 * np.linalg.norm(kkt.U)
    assert np.linalg.norm(kkt.lam - cond.lam) <= 1e-9 * np.linalg.norm(kkt.lam)
    assert kkt.info.residual_equilibrium < 1e-10 and cond.info.residual_equilibrium < 1e-10
    for name in ("layout", "assemble_pd", "assemble_fe"):
        assert name in cond.info.times


def test_a_model_and_its_cached_system_are_freed_without_the_garbage_collector() -> None:
    """The system refers to its model weakly: no reference cycle keeps a dropped model's matrices
    (crack growth makes a model per re-solve).
    """
    import gc
    import weakref

    from dolfinx_pdcuf.coupling.growth import with_blocks

    base = build(bar_scene("L9").scene).hybrid
    model = with_blocks(base, base.blocks)
    system = model.system()
    assert system.model is model and system.K_local is not None
    ref = weakref.ref(model)
    gc.disable()
    try:
        del model
        assert ref() is None
    finally:
        gc.enable()
    with pytest.raises(InputError, match="keep a reference to the model"):
        system.model


def test_pd_stiffness_of_several_ties_from_the_stencil_equals_the_bsr_path(bar, monkeypatch) -> None:
    """S1's zone has a tie at each end (two dropped sets): one stencil pass gives the matrix of the BSR
    assembly with remove_bonds_among once per set, to round-off, with the pattern of its entries that are
    not structural zeros (the zeros of the bond blocks, which the stencil does not store).
    """
    from dolfinx_pdcuf.coupling import hybrid

    assert len(bar._drop_sets(0)) == 2
    fast = bar.pd_stiffness(0)
    monkeypatch.setattr(hybrid, "_disjoint", lambda sets: len(sets) <= 1)
    slow = sp.coo_array(bar.pd_stiffness(0))
    keep = (slow.data != 0.0) | (slow.row // 3 == slow.col // 3)  # the diagonal blocks are stored whole
    slow = sp.csr_array((slow.data[keep], (slow.row[keep], slow.col[keep])), shape=slow.shape)
    assert 0 < fast.nnz < keep.size
    assert np.array_equal(fast.indptr, slow.indptr) and np.array_equal(fast.indices, slow.indices)
    assert np.abs(fast.data - slow.data).max() <= 1e-14 * np.abs(slow.data).max()


@pytest.mark.parametrize("route", ["condensed-gmg", "condensed", "kkt"])
def test_the_coupled_solve_holds_K_FE_once_and_takes_the_reactions_from_its_K_U(route) -> None:
    """K^FE's rows go into K straight from the beams, which cache nothing (K holds them once); the
    reactions of the solution come from the solve's K U (on the CG routes from the kept rows of the
    supported dofs once K is released), the same to the bit as K^FE U.
    """
    from dolfinx_pdcuf.coupling import routes

    model = build(bar_scene("L9").scene).hybrid
    sol = routes.solve(model, route)
    bm = model.beam_model
    assert all(b._K is None for b in bm.beams)
    fe = sol.beam_solution()
    assert all(b._K is None for b in bm.beams)
    ref = bm.stiffness() @ sol.fe_dofs - bm.load_vector() + (model.B.T @ sol.lam)[model.fe_dofs]
    assert np.array_equal(fe.residual_forces[fe.fixed], ref[fe.fixed])
    assert np.abs(fe.residual_forces - ref).max() <= 1e-12 * np.abs(ref).max()
    assert np.abs(fe.residual_forces[fe.fixed]).max() > 0.0  # the reactions


def test_an_iterative_condensed_solve_releases_K_and_recovers_from_its_tied_rows() -> None:
    """CG routes free K once Kc is formed (the multigrid's set-up no longer holds both): lambda comes from the
    tied rows of K that are kept (the same rows, the same sums: bit for bit), K U at the other free dofs from
    Kc v, and the residual of the coupled equations is the one K gives; K_local assembles K again when asked.
    """
    from dolfinx_pdcuf.coupling import routes

    model = build(bar_scene("L9").scene).hybrid
    system = model.system()
    K_before = system.K_local.copy()
    sol = routes.solve(model, "condensed-gmg")
    assert system._K is None and model._K is None  # released, on the system and the model
    K = system.K_local  # assembled again
    assert abs(K - K_before).max() == 0.0
    tied, F, free = model.tied_dofs(), model.load_vector(), model._free()
    assert np.array_equal(sol.lam, F[tied] - (K @ sol.U)[tied])
    r = (K @ sol.U + model.B.T @ sol.lam - F)[free]
    assert sol.info.residual_equilibrium == pytest.approx(np.linalg.norm(r) / np.linalg.norm(F[free]), rel=1e-2)
    assert sol.info.residual_equilibrium < 1e-10
    kept = routes.solve(model, "condensed-gmg", refine=True)  # the extended residual reads K: not released
    assert system._K is not None
    assert np.linalg.norm(kept.U - sol.U) <= 1e-11 * np.linalg.norm(sol.U)


@pytest.mark.parametrize("scene", ["bar", "bar-lps", "ibeam-quick"])
def test_the_condensation_from_K_in_pieces_is_the_one_from_K_whole(scene, monkeypatch, same_csr) -> None:
    """A system made without K forms its rows in pieces inside a releasing condensation (K is never held
    whole); Kc in every form and the kept rows are those of the whole K to the bit, with pieces of a few
    particles (many pieces per zone) and with a zone of its own assembly (LPS, held as one piece).
    """
    from dolfinx_pdcuf.coupling import system as system_module
    from dolfinx_pdcuf.coupling.system import CoupledSystem
    from dolfinx_pdcuf.scene.builtin import ibeam_scene

    if scene == "bar":
        case = bar_scene("L9")
    elif scene == "bar-lps":
        case = bar_scene("L9", dx=2.0, nu=0.3, pd_material="lps")
    else:
        case = ibeam_scene("TE2", dx=2.0)
    from dolfinx_pdcuf.peridynamics.stiffness import StencilRows

    model = build(case.scene).hybrid
    monkeypatch.setattr(system_module, "PIECE_ENTRIES", 5000)
    fills = []
    fill = StencilRows.fill
    monkeypatch.setattr(StencilRows, "fill",
                        lambda self, *a, **k: fills.append(k.get("particles")) or fill(self, *a, **k))
    for split, triangles in ((False, False), (True, False), (True, True)):
        whole = CoupledSystem(model)
        *_, A, _ = whole.condensed(split=split, triangles=triangles, release=True)
        assert not whole.holds_stiffness
        pieces = CoupledSystem(model, stiffness=False)
        assert not pieces.holds_stiffness
        fills.clear()
        *_, B, _ = pieces.condensed(split=split, triangles=triangles, release=True)
        assert not pieces.holds_stiffness and pieces.times["assemble_pd"] > 0.0
        # the product terms land in FE rows only (the ties' masters): each stencil piece is formed once
        planned = [p for p in system_module._RowPieces(pieces, np.zeros(0, dtype=np.int64))._plan if p[4] is not None]
        assert not planned or len(fills) == len(planned) == len(set(map(tuple, fills)))
        if triangles:
            assert all(same_csr(getattr(A, k), getattr(B, k)) for k in ("upper", "ghost"))
            assert np.array_equal(A.abs_row_sums, B.abs_row_sums)
        else:
            assert same_csr(A, B)
        assert same_csr(whole._kept_rows[1], pieces._kept_rows[1])
        model.free_stiffness()
    n_zone = model.blocks[0].n_dofs
    plan = system_module._RowPieces(pieces, np.zeros(0, dtype=np.int64))._plan
    stencil = scene != "bar-lps"
    assert (len([p for p in plan if p[0] < n_zone]) > 3) == stencil  # a stencil zone in many pieces
    K = pieces.K_local  # assembled whole when asked
    assert same_csr(K, model.stiffness())


def test_a_condensed_solve_that_does_not_refine_never_holds_K_whole(monkeypatch) -> None:
    """The CG routes make the system without K: the condensation forms K's rows in pieces, keeps the rows
    of the tied and supported dofs and nothing else; the solution is the one of a system that held K.
    """
    from dolfinx_pdcuf.coupling import routes
    from dolfinx_pdcuf.coupling import system as system_module

    assembled = []
    original = system_module.CoupledSystem._assemble
    monkeypatch.setattr(system_module.CoupledSystem, "_assemble", lambda self: assembled.append(1) or original(self))
    model = build(bar_scene("L9").scene).hybrid
    sol = routes.solve(model, "condensed-gmg")
    assert not assembled and model._K is None and not model.system().holds_stiffness
    assert sol.info.times["assemble"] > 0.0 and sol.info.times["system"] > 0.0
    ref_model = build(bar_scene("L9").scene).hybrid
    ref_model.system()  # K held before the solve: condensed from it, then released
    ref = routes.solve(ref_model, "condensed-gmg")
    assert assembled
    assert np.array_equal(sol.U, ref.U) and np.array_equal(sol.lam, ref.lam)


@pytest.mark.parametrize("masters", ["middle", "first", "last"])
def test_the_condensation_writes_the_rows_before_the_product_terms_as_it_reads_them(masters, same_csr) -> None:
    """Kc = Z^T K Z from K's rows in pieces: the pieces before the first row the product terms land in (an
    independent dof a dependent one depends on) are written in the first pass, the rest in the second
    (formed again); in every form the rows are those of the whole K to the bit and equal Z^T K Z.
    """
    from dolfinx_pdcuf.coupling import system as system_module

    n = 40
    R = sp.random(n, n, density=0.15, random_state=2)
    K = sp.csr_array(R @ R.T + 4.0 * sp.eye(n))  # symmetric, positive definite
    K.sort_indices()
    dep = np.array([3, 4, 21, 30])
    at = {"middle": [12, 13, 27], "first": [0, 13, 27], "last": [38, 39, 37]}[masters]  # the masters
    indep = np.setdiff1d(np.arange(n), dep)
    Zd = np.zeros((n, indep.size))
    Zd[indep, np.arange(indep.size)] = 1.0
    for d, (m, w) in zip(dep, [(at[0], 0.5), (at[1], 1.0), (at[0], 0.25), (at[2], -0.75)]):
        Zd[d, np.searchsorted(indep, m)] = w
        Zd[d, np.searchsorted(indep, at[1])] += 0.125
    Z = sp.csr_array(Zd)
    owned = np.arange(n)
    layout = DofLayout(MPI.COMM_SELF, np.zeros(n, dtype=np.int32)).subset(indep)
    cuts = [0, 6, 11, 17, 25, 33, n]

    class Pieces(system_module._RowPieces):  # the rows of K in held pieces, with a count of their passes
        def __init__(self) -> None:
            self._n_cols, self._kept, self._kept_parts, self._width = n, np.zeros(0, dtype=np.int64), None, 0
            self.times = {"assemble_pd": 0.0, "assemble_fe": 0.0}
            self._plan = [(a, b, sp.csr_array(K[a:b]), 0, None) for a, b in zip(cuts[:-1], cuts[1:])]
            self.read: list[int] = []

        def rows(self, after: int = -1):
            for piece in super().rows(after):
                self.read.append(piece[0])
                yield piece

    want = (Z.T @ K @ Z).toarray()
    for split, triangles in ((False, False), (True, False), (True, True)):
        whole = system_module._condensed_rows(K, owned, Z, indep, layout, split=split, triangles=triangles, n_pd=0)
        pieces = Pieces()
        got = system_module._condensed_rows(pieces, owned, Z, indep, layout, split=split, triangles=triangles,
                                            n_pd=0)
        first = int(np.searchsorted(cuts, min(at), side="right")) - 1  # the piece of the first master row
        assert pieces.read == cuts[:-1] + cuts[first:-1]  # every piece once, those from the first master on twice
        if triangles:
            assert all(same_csr(getattr(whole, k), getattr(got, k)) for k in ("upper", "ghost"))
            assert np.array_equal(whole.abs_row_sums, got.abs_row_sums)
            upper = got.upper.toarray()
            dense = upper + upper.T - np.diag(np.diag(upper))
        elif split:  # one rank: every column is this rank's, the off-diagonal block is empty
            assert same_csr(whole.diag, got.diag) and same_csr(whole.off, got.off) and got.off.nnz == 0
            dense = got.diag.toarray()
        else:
            assert same_csr(whole, got)
            dense = got.toarray()
        assert np.abs(dense - want).max() <= 1e-13 * np.abs(want).max()
