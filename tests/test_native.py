"""The compiled row kernel against scipy, its split as PETSc holds a rank's rows, and its build errors."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from dolfinx_pdcuf.errors import CompilerError
from dolfinx_pdcuf.native import (
    RowWriter,
    galerkin_rows,
    gather_rows,
    library_path,
    product_rows,
    seq_sbaij,
    triangle_split,
)


def _case(index_dtype, seed: int = 0):
    """K (200 x 150, stored zeros), 120 rows in a random order, 100 kept columns, two additions."""
    rng = np.random.default_rng(seed)
    K = sp.random_array((200, 150), density=0.1, rng=rng, format="csr")
    K.data[::7] = 0.0  # stored zeros
    K = sp.csr_array((K.data, K.indices.astype(index_dtype), K.indptr.astype(index_dtype)), shape=K.shape)
    K.sort_indices()
    rows = rng.permutation(200)[:120]
    kept = np.sort(rng.permutation(150)[:100])
    cmap = np.full(150, -1)
    cmap[kept] = np.arange(100)
    A = sp.random_array((120, 100), density=0.05, rng=rng, format="csr")
    B = sp.random_array((120, 100), density=0.05, rng=rng, format="csr")
    return K, rows, kept, cmap, A, B


@pytest.mark.parametrize("index_dtype", [np.int32, np.int64])
def test_gather_rows_is_the_scipy_expression(index_dtype) -> None:
    K, rows, kept, cmap, A, B = _case(index_dtype)
    ref = sp.csr_array(sp.csr_array(K[rows])[:, kept] + (A + B))
    for drop in (False, True):
        out = gather_rows(K, 100, rows=rows, column_map=cmap, add=(A, B), drop_zeros=drop)
        assert out.shape == (120, 100) and out.indices.dtype == index_dtype
        assert out.has_sorted_indices
        assert abs(out - ref).max() == 0.0
        for r in range(120):  # every row sorted, strictly (no duplicate column)
            cols = out.indices[out.indptr[r]:out.indptr[r + 1]]
            assert np.all(np.diff(cols) > 0)
        if drop:
            assert out.nnz == ref.nnz and np.all(out.data != 0)
        else:  # K's stored zeros in the kept columns stay
            assert out.nnz > ref.nnz
    whole = gather_rows(K, 150)
    assert abs(whole - K).max() == 0.0 and whole.nnz == K.nnz


def test_gather_rows_drops_sums_that_cancel() -> None:
    K = sp.csr_array(np.array([[1.0, 2.0, 0.0], [0.0, 3.0, 4.0]]))
    A = sp.csr_array(np.array([[0.0, -2.0, 5.0], [0.0, 0.0, 0.0]]))
    out = gather_rows(K, 3, add=(A,), drop_zeros=True)
    assert out.nnz == 4 and np.array_equal(out.toarray(), [[1.0, 0.0, 5.0], [0.0, 3.0, 4.0]])
    kept = gather_rows(K, 3, add=(A,))
    assert kept.nnz == 5 and kept[0, 1] == 0.0  # the cancelled entry stays stored


def test_gather_rows_split_as_petsc_holds_a_rank() -> None:
    K, rows, kept, cmap, A, B = _case(np.int32, seed=1)
    rng = np.random.default_rng(5)
    petsc = rng.permutation(100)
    lo, hi = 30, 70
    diag, off = gather_rows(K, 100, rows=rows, column_map=cmap, add=(A, B), drop_zeros=True, split=(petsc, lo, hi))
    ref = sp.csr_array(sp.csr_array(K[rows])[:, kept] + (A + B)).tocoo()
    g = petsc[ref.col]
    inside = (g >= lo) & (g < hi)
    want_d = sp.csr_array((ref.data[inside], (ref.row[inside], g[inside] - lo)), shape=(120, hi - lo))
    want_o = sp.csr_array((ref.data[~inside], (ref.row[~inside], g[~inside])), shape=(120, 100))
    assert diag.shape == (120, 40) and off.shape == (120, 100)
    assert abs(diag - want_d).max() == 0.0 and abs(off - want_o).max() == 0.0
    assert diag.nnz + off.nnz == ref.nnz


def _symmetric(n: int, seed: int, index_dtype=np.int32) -> sp.csr_array:
    rng = np.random.default_rng(seed)
    A = sp.random_array((n, n), density=0.06, rng=rng, format="csr")
    A = sp.csr_array(A + A.T + 4.0 * sp.eye_array(n))
    A.sort_indices()
    A.indices, A.indptr = A.indices.astype(index_dtype), A.indptr.astype(index_dtype)
    return A


@pytest.mark.parametrize("index_dtype", [np.int32, np.int64])
def test_gather_rows_triangles_as_sbaij_holds_a_rank(index_dtype) -> None:
    """triangles: the upper rows in the rank's own columns (local, from the row's own PETSc index on, sorted) and
    the upper entries in other ranks' columns (PETSc columns); the strict lower rest is not stored, but counts in
    the row sums of |a|; on one rank and on each of two ranks whose dofs interleave in the natural order.
    """
    n = 120
    A = _symmetric(n, 3, index_dtype)
    U, G, sums = gather_rows(A, n, split=(np.arange(n), 0, n), triangles=True)
    np.testing.assert_allclose(sums, abs(A).sum(axis=1), rtol=1e-14)
    assert abs(U - sp.triu(A)).max() == 0.0 and U.nnz == sp.triu(A).nnz and G.nnz == 0
    assert U.indices.dtype == index_dtype and U.shape == (n, n) and G.shape == (n, n)
    owner = np.random.default_rng(4).integers(0, 2, n)
    natural = np.argsort(owner, kind="stable")  # rank 0's dofs first, natural order inside a rank
    petsc = np.empty(n, dtype=np.int64)
    petsc[natural] = np.arange(n)
    lo0 = int((owner == 0).sum())
    # a second addition: the same rows twice as the sum, on half of the entries
    for r, (lo, hi) in enumerate([(0, lo0), (lo0, n)]):
        rows = natural[lo:hi]
        half = sp.csr_array(A[rows] * 0.5)
        U, G, sums = gather_rows(sp.csr_array(A[rows] * 0.5), n, rows=None, add=(half,),
                                 split=(petsc, lo, hi), triangles=True)
        assert U.shape == (hi - lo, hi - lo) and U.has_sorted_indices
        want = sp.csr_array(sp.csr_array(A[rows])[:, natural])  # these rows, PETSc columns
        np.testing.assert_allclose(sums, abs(want).sum(axis=1), rtol=1e-14)
        own = lo + np.arange(hi - lo)
        w = sp.coo_array(want)
        up = w.col >= own[w.row]  # the upper triangle of these rows (PETSc numbering)
        upper = sp.csr_array(sp.coo_array((w.data[up], (w.row[up], w.col[up])), shape=want.shape))
        own_cols = sp.csr_array((U.data, U.indices + lo, U.indptr), shape=(hi - lo, n))
        assert abs(sp.csr_array(own_cols + G) - upper).max() == 0.0 and U.nnz + G.nnz == upper.nnz
        u, g = sp.coo_array(U), sp.coo_array(G)
        assert np.all(u.col + lo >= own[u.row]) and np.all(g.col >= hi)
        for i in range(hi - lo):  # sorted rows
            for M in (U, G):
                assert np.all(np.diff(M.indices[M.indptr[i]:M.indptr[i + 1]]) > 0)
        assert (r == 0) == bool(G.nnz)  # only the lower rank has upper columns of another
    with pytest.raises(ValueError, match="triangles"):
        gather_rows(A, n, triangles=True)
    with pytest.raises(ValueError, match="triangles"):
        gather_rows(A, n, split=(np.arange(n), 0, n - 1), triangles=True)


@pytest.mark.parametrize("form", ["plain", "split", "triangles"])
def test_row_writer_in_pieces_writes_what_one_gather_writes(form, same_csr) -> None:
    """The output rows written piece by piece, each piece from its own matrix of rows (a column map, a row
    selection and additions per piece), are those of one gather over the stacked pieces, to the bit.
    """
    n = 150
    A = _symmetric(n, 5, np.dtype(np.int32))
    rng = np.random.default_rng(7)
    keep = np.sort(rng.choice(n, 120, replace=False))  # the columns kept, renumbered 0 .. 119
    cmap = np.full(n, -1)
    cmap[keep] = np.arange(keep.size)
    rows = keep  # the kept rows, as a condensation takes them: square and symmetric in the new numbering
    add = sp.csr_array(sp.random(rows.size, keep.size, density=0.05, random_state=3))
    add = sp.csr_array(add + add.T[:rows.size])  # any additions (symmetry is not needed for the split forms)
    m = keep.size
    split = {"plain": None, "split": (np.arange(m), 20, 20 + m), "triangles": (np.arange(m), 0, m)}[form]
    tri = form == "triangles"
    if form == "split":  # a rank owning [20, 20 + m) of m + 40 columns: columns numbered in a wider space
        m_cols = m + 40
        cmap2 = np.where(cmap >= 0, cmap + 20, -1)
        split = (np.arange(m_cols), 20, 20 + rows.size)
        add2 = sp.csr_array((add.data, add.indices + 20, add.indptr), shape=(rows.size, m_cols))
    else:
        m_cols, cmap2, add2 = m, cmap, add
    whole = gather_rows(A, m_cols, rows=rows, column_map=cmap2, add=(add2,), drop_zeros=True, split=split,
                        triangles=tri)
    cut = [0, 7, 40, 41, 90, rows.size]
    # room for everything at once, or none at first and grown before each piece (what it needs: its rows'
    # entries and its additions'), the entries written so far copied into the larger arrays
    for grow in (False, True):
        writer = RowWriter(rows.size, m_cols, 0 if grow else A.nnz + add2.nnz, split=split, triangles=tri)
        for a, b in zip(cut[:-1], cut[1:]):
            lo, hi = int(rows[a]), int(rows[b - 1]) + 1  # each piece its own matrix: rows lo .. hi - 1 of A
            piece = sp.csr_array(A[lo:hi])
            if grow:
                need = writer.used + int(np.diff(piece.indptr)[rows[a:b] - lo].sum()) + add2[a:b].nnz
                writer.reserve(need)
                assert writer.capacity >= need
            writer.write(piece, rows=rows[a:b] - lo, column_map=cmap2, add=(add2[a:b],), drop_zeros=True)
        got = writer.result()
        if form == "plain":
            assert same_csr(got, whole)
        else:
            assert all(same_csr(x, y) for x, y in zip(got[:2], whole[:2]))
            if tri:
                assert np.array_equal(got[2], whole[2])
    with pytest.raises(ValueError, match="rows written"):
        RowWriter(3, m_cols, 10).result()
    w = RowWriter(2, n, 10)
    with pytest.raises(ValueError, match="more rows"):
        w.write(A, rows=[0, 1, 2])
    with pytest.raises(ValueError, match="capacity"):
        w.write(A, rows=[0, 1])  # more entries than its room of 10
    with pytest.raises(ValueError, match="int32"):
        RowWriter(2, 2**31, 10)


def test_seq_sbaij_works_on_the_upper_triangle_arrays() -> None:
    from petsc4py import PETSc

    A = _symmetric(90, 6, np.dtype(PETSc.IntType))
    U, *_ = gather_rows(A, 90, split=(np.arange(90), 0, 90), triangles=True)
    M = seq_sbaij(U)
    assert M.getType() == "seqsbaij" and M.getSize() == (90, 90) and M.getInfo()["nz_used"] == U.nnz
    x, y = M.createVecs()
    x.array[:] = np.arange(90) % 5 - 2.0
    M.mult(x, y)
    np.testing.assert_allclose(y.array, A @ x.array, rtol=1e-14)
    U.data[0] *= 2.0  # PETSc works on the arrays themselves (no copy)
    M.mult(x, y)
    assert y.array[0] == pytest.approx((A @ x.array)[0] + A[0, 0] * x.array[0])
    for o in (M, x, y):
        o.destroy()
    with pytest.raises(ValueError, match="square"):
        seq_sbaij(sp.csr_array(A[:10]))
    with pytest.raises(ValueError, match="below the diagonal"):
        seq_sbaij(A)
    bad = sp.csr_array((np.ones(2), np.array([1, 0]), np.array([0, 2, 2])), shape=(2, 2))
    with pytest.raises(ValueError, match="sorted"):
        seq_sbaij(bad)


def test_gather_rows_refuses_what_it_cannot_merge() -> None:
    K = sp.csr_array((np.ones(2), np.array([1, 0]), np.array([0, 2])), shape=(1, 2))  # unsorted row
    with pytest.raises(ValueError, match="sorted"):
        gather_rows(K, 2)
    K.sort_indices()
    with pytest.raises(ValueError, match="at most two"):
        gather_rows(K, 2, add=(K, K, K))
    with pytest.raises(ValueError, match="shape"):
        gather_rows(K, 2, add=(sp.csr_array((2, 2)),))
    # what would make the kernel read or write out of bounds
    with pytest.raises(ValueError, match="rows outside"):
        gather_rows(K, 2, rows=[1])
    with pytest.raises(ValueError, match="more than n_cols"):
        gather_rows(K, 1)
    with pytest.raises(ValueError, match="column_map"):
        gather_rows(K, 2, column_map=[0])
    with pytest.raises(ValueError, match="column_map"):
        gather_rows(K, 1, column_map=[0, 1])
    with pytest.raises(ValueError, match="split"):
        gather_rows(K, 2, split=(np.arange(3), 0, 1))
    with pytest.raises(ValueError, match="int32 or int64"):
        library_path(np.int16)


@pytest.mark.parametrize("with_pos", [False, True])
@pytest.mark.parametrize("index_dtype", [np.int32, np.int64])
def test_triangle_split_keeps_the_upper_half_and_transposes_the_lower(index_dtype, with_pos) -> None:
    """C keeps its entries with key[c] >= key[r] (in place), T[pos[c], r] = C[r, c] for key[c] <= key[r];
    sorted rows; upper(C) + T is the upper triangle of C + C^T in the order key.
    """
    rng = np.random.default_rng(3)
    n = 60
    C = sp.random_array((n, n), density=0.2, format="csr", rng=rng)
    C.setdiag(rng.random(n) + 1.0)
    C.sort_indices()
    C.indices, C.indptr = C.indices.astype(index_dtype), C.indptr.astype(index_dtype)
    ref = C.toarray()
    key = rng.permutation(n)
    n_t = n + 7 if with_pos else n
    pos = rng.permutation(n_t)[:n] if with_pos else np.arange(n)
    data_buffer = C.data
    T = triangle_split(C, key, pos if with_pos else None, n_t if with_pos else None)
    assert C.data.base is data_buffer or C.data is data_buffer  # compacted in place
    upper = key[None, :] >= key[:, None]
    np.testing.assert_array_equal(C.toarray(), np.where(upper, ref, 0.0))
    want = np.zeros((n_t, n))
    want[pos] = np.where(key[None, :] <= key[:, None], ref, 0.0).T
    np.testing.assert_array_equal(T.toarray(), want)
    for M in (C, T):
        assert all(np.all(np.diff(M.indices[M.indptr[i]:M.indptr[i + 1]]) > 0) for i in range(M.shape[0]))
    assert T.has_sorted_indices and T.indices.dtype == index_dtype
    if not with_pos:
        np.testing.assert_array_equal(C.toarray() + T.toarray(), np.where(upper, ref + ref.T, 0.0))
    with pytest.raises(ValueError, match="square"):
        triangle_split(sp.csr_array((3, 4)), np.arange(3))
    with pytest.raises(ValueError, match="key"):
        triangle_split(sp.csr_array((3, 3)), np.arange(4))
    with pytest.raises(ValueError, match="pos"):
        triangle_split(sp.csr_array((3, 3)), np.arange(3), np.array([0, 1, 5]), 4)


@pytest.mark.parametrize("index_dtype", [np.int32, np.int64])
def test_galerkin_rows_is_r_a_p(index_dtype) -> None:
    rng = np.random.default_rng(2)
    A = sp.random_array((300, 300), density=0.05, rng=rng, format="csr")
    A = sp.csr_array(A + A.T)
    A.indices = A.indices.astype(index_dtype)
    A.indptr = A.indptr.astype(index_dtype)
    P = sp.random_array((300, 70), density=0.04, rng=rng, format="csr")
    R = sp.csr_array(P.T)
    ref = sp.csr_array(R @ A @ P)
    for cap in (None, 1, 150):  # the estimate; room for less than a row; a few rows at a time
        C = galerkin_rows(R, [(A, P)], 70, capacity=cap)
        assert C.shape == (70, 70) and C.has_sorted_indices and C.indices.dtype == index_dtype
        assert abs(C - ref).max() <= 1e-13 * abs(ref).max() and np.all(C.data != 0)
        for r in range(70):
            assert np.all(np.diff(C.indices[C.indptr[r]:C.indptr[r + 1]]) > 0)
    # a second pair (a rank's off-diagonal block and the prolongation rows of its columns)
    A2 = sp.random_array((300, 50), density=0.05, rng=rng, format="csr")
    P2 = sp.random_array((50, 70), density=0.1, rng=rng, format="csr")
    C2 = galerkin_rows(R, [(A, P), (A2, P2)], 70)
    ref2 = sp.csr_array(R @ (A @ P + A2 @ P2))
    assert abs(C2 - ref2).max() <= 1e-13 * abs(ref2).max()
    # the two triangles of a symmetric A with one P (summed in one accumulator)
    C3 = galerkin_rows(R, [(sp.csr_array(sp.triu(A)), P), (sp.csr_array(sp.tril(A, -1)), P)], 70)
    assert abs(C3 - ref).max() <= 1e-13 * abs(ref).max()
    # three parts with one P, the first in local columns (a rank's diagonal block of the upper triangle: its
    # columns 100 .. 199 are P's rows 100 .. 199)
    up, low = sp.csr_array(sp.triu(A)), sp.csr_array(sp.tril(A, -1))
    block = np.zeros(300, dtype=bool)
    block[100:200] = True
    keep = sp.csr_array(sp.diags_array(block.astype(float)))
    diag_local = sp.csr_array(sp.csr_array(up @ keep)[:, 100:200])
    C4 = galerkin_rows(R, [(diag_local, P, 100), (sp.csr_array(up - up @ keep), P), (low, P)], 70)
    assert abs(C4 - ref).max() <= 1e-13 * abs(ref).max()
    AP = product_rows(A, P)  # the plain product, summed in the order of A's rows as scipy does
    assert AP.has_sorted_indices and abs(AP - sp.csr_array(A @ P)).max() <= 1e-15 * abs(AP).max()
    with pytest.raises(ValueError, match="do not chain"):
        galerkin_rows(R, [(A, P2)], 70)
    with pytest.raises(ValueError, match="do not chain"):  # the offset runs past P's rows
        galerkin_rows(R, [(diag_local, P, 201)], 70)
    with pytest.raises(ValueError, match="one to three"):
        galerkin_rows(R, [], 70)
    with pytest.raises(ValueError, match="same P"):
        galerkin_rows(R, [(up, P), (low, P), (A2, P2)], 70)
    with pytest.raises(ValueError, match="only the first"):
        galerkin_rows(R, [(up, P), (low, P, 3)], 70)


def test_kernels_are_cached_and_build_errors_name_the_fix(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("DOLFINX_PDCUF_CACHE_DIR", str(tmp_path / "cache"))
    path = library_path(np.int64)
    assert path.parent == tmp_path / "cache" and path.exists()
    stamp = path.stat().st_mtime_ns
    assert library_path(np.int64) == path and path.stat().st_mtime_ns == stamp  # cached: not built again
    monkeypatch.setenv("CC", str(tmp_path / "no-such-compiler"))  # the compiler is part of the key
    with pytest.raises(CompilerError, match="no-such-compiler.*set CC"):
        library_path(np.int64)
    monkeypatch.setenv("CC", "false")  # a compiler that fails
    with pytest.raises(CompilerError, match="(?s)failed.*Set CC"):
        library_path(np.int32)
    monkeypatch.delenv("CC")
    blocker = tmp_path / "file"
    blocker.write_text("")
    monkeypatch.setenv("DOLFINX_PDCUF_CACHE_DIR", str(blocker / "cache"))
    with pytest.raises(CompilerError, match="DOLFINX_PDCUF_CACHE_DIR"):
        library_path(np.int32)


@pytest.mark.parametrize("index_dtype", [np.int32, np.int64])
def test_stencil_fill_copies_templates_shifted(index_dtype) -> None:
    """stencil_fill writes each served particle's template at its rows, columns shifted by 3 i + offset, and leaves
    the other particles' entries alone; arrays that do not fit together are refused.
    """
    from dolfinx_pdcuf.native import stencil_fill

    toff = np.array([0, 3, 5])  # two templates: 3 and 2 entries (one per scalar row here)
    tv = np.array([1.0, 2.0, 3.0, 4.0, 5.0])
    tj = np.array([-3, 0, 3, 0, 1], dtype=np.int32)
    tid = np.array([1, -1, 0])
    part = np.array([4, 7, 9], dtype=np.int32)
    counts = np.array([[1, 1, 0], [1, 1, 1], [1, 1, 1]])  # entries per scalar row of each particle
    start = np.concatenate([[0], np.cumsum(counts.ravel())])
    data, indices = np.full(start[-1], -1.0), np.full(start[-1], -1, dtype=index_dtype)
    assert stencil_fill(tid, part, start, toff, tv, tj, data, indices, col_offset=100) == 5
    np.testing.assert_array_equal(data, [4.0, 5.0, -1.0, -1.0, -1.0, 1.0, 2.0, 3.0])
    np.testing.assert_array_equal(indices, [112, 113, -1, -1, -1, 124, 127, 130])
    with pytest.raises(ValueError, match="as long as its template"):
        stencil_fill(np.array([0, -1, 0]), part, start, toff, tv, tj, data, indices)
    with pytest.raises(ValueError, match="template ids below"):
        stencil_fill(np.array([2, -1, 0]), part, start, toff, tv, tj, data, indices)
    with pytest.raises(ValueError, match="contiguous entries"):
        stencil_fill(tid, part, start, toff, tv, tj, data[:5], indices)


def test_pattern_ids_are_the_numpy_patterns_hashed_looked_up_and_compared() -> None:
    """pattern_ids gives each row the template whose pattern (the kept mask formed from the dropped sets as
    StencilRows forms it) is the row's, found by the int32 (wrapping) hash; -1 for unknown hashes and for
    collisions (a known hash, another pattern); the hashes on request; inputs that do not fit are refused.
    """
    from dolfinx_pdcuf.native import pattern_ids

    rng = np.random.default_rng(11)
    n_p, n_off, zero = 300, 27, 13
    tbl = rng.integers(-1, n_p, (200, n_off)).astype(np.int32)
    rows = rng.integers(0, n_p, 200).astype(np.int32)
    tbl[:, zero] = rows
    tbl[150:] = tbl[:50]  # rows with the patterns of others
    rows[150:] = rows[:50]
    mark = np.full(n_p + 1, -1, dtype=np.int32)
    mark[rng.choice(n_p, 120, replace=False)] = rng.integers(0, 3, 120)  # three dropped sets
    li = mark[rows]
    keep = (tbl >= 0) & ~((li[:, None] >= 0) & (mark[tbl] == li[:, None]))
    keep[:, zero] = True
    assert (~keep[li >= 0]).sum() > (tbl[li >= 0] < 0).sum()  # some bonds dropped
    mult = rng.integers(1, 2**31 - 1, n_off, dtype=np.int32) | 1
    pat = np.where(keep, tbl - rows[:, None], np.iinfo(np.int32).min).astype(np.int32)

    def hashed(p):  # sum of pattern * mult modulo 2^32, as int32
        return ((p.astype(np.int64) @ mult.astype(np.int64)) % 2**32).astype(np.uint32).view(np.int32)

    want_keys = hashed(pat)
    known = np.arange(40)  # the patterns of rows 0 - 39 are templates 0 - 39
    patterns = pat[known].copy()
    patterns[0, 1] += 1  # template 0 differs from row 0's pattern: row 0's hash then collides
    order = np.argsort(want_keys[known])
    keys, key_ids = want_keys[known][order], known[order].astype(np.int64)
    got, hashes = pattern_ids(tbl, rows, mark, zero, mult, keys, key_ids, patterns, with_keys=True)
    np.testing.assert_array_equal(hashes, want_keys)
    want = np.full(200, -1, dtype=np.int64)
    for r in range(200):
        same = np.flatnonzero((patterns == pat[r]).all(axis=1) & (want_keys[known] == want_keys[r]))
        want[r] = same[0] if same.size else -1
    np.testing.assert_array_equal(got, want)
    assert got[0] == -1 and (got[1:40] == np.arange(1, 40)).all() and (got[150:190] == got[:40]).all()
    assert (got[40:150] == -1).all()  # unknown patterns
    # without dropped sets every neighbour in the table is kept
    pat0 = np.where(tbl >= 0, tbl - rows[:, None], np.iinfo(np.int32).min).astype(np.int32)
    _, k0 = pattern_ids(tbl, rows, None, zero, mult, keys[:0], key_ids[:0], patterns[:0], with_keys=True)
    np.testing.assert_array_equal(k0, hashed(pat0))
    with pytest.raises(ValueError, match="do not cover"):
        pattern_ids(tbl, rows, mark[:100], zero, mult, keys, key_ids, patterns)
    with pytest.raises(ValueError, match="do not fit"):
        pattern_ids(tbl, rows, mark, n_off, mult, keys, key_ids, patterns)
    with pytest.raises(ValueError, match="do not fit"):
        pattern_ids(tbl, rows, mark, zero, mult[:3], keys, key_ids, patterns)
