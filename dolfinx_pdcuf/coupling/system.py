"""The assembled coupled problem as data, distributed over the ranks of the model's communicator.

A :class:`CoupledSystem` holds what the solver routes consume: the dof layout (which rank owns
which particle, FE dof and multiplier, :mod:`~dolfinx_pdcuf.coupling.layout`), each rank's
rows of ``K = diag(K^PD_0, ..., K^FE)`` (assembled on the rank that owns them: the stencil
rows of its particles, the rows of its FE dofs), the coupling rows B (ties and beam joints),
the load F and the particle grids of the geometric multigrid. From these it builds the
PETSc matrix a route solves, distributed by rows (MPIAIJ):

* :meth:`CoupledSystem.kkt`: the scaled saddle-point matrix ``[[K_ff, s B_f^T], [s B_f, 0]]``;
  a multiplier row lives with the rank of its tied particle (its slave dof).
* :meth:`CoupledSystem.condensed`: ``Kc = Z^T K Z`` computed as ``sum_r Z_r^T (K_r Z)`` over
  the ranks' rows r; the products are local, and PETSc sums the few rows that land on
  another rank (the FE rows that tied particles contribute to) by its COO assembly. A solve
  that releases K afterwards (the CG routes) forms K's rows in pieces inside it, so that K is
  never held whole (:class:`_RowPieces`).
* :meth:`CoupledSystem.galerkin`: the same for a multigrid level, ``P^T A P``.

What is replicated on every rank (small next to the matrices): the scene's geometry (section
meshes, particle positions, each zone's grid index map: its neighbour table is never held whole
on the solve's path, the rows a rank assembles are formed from the map), the beam model (each
rank assembles only its rows of K^FE), B and the condensation map Z, the multigrid levels' nodes
and dofs (each rank forms only the prolongation rows it reads), the load vector, and the
solution (gathered by a PETSc scatter so that output and evaluation work as in serial). Zones
with a symmetry plane and materials with their own assembly (LPS) are assembled whole on
every rank, and each keeps its rows.

On one rank the layout is the identity and every product is the serial one, so the
numbers are those of the serial code to round-off.
"""

from __future__ import annotations

import time
import weakref
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import numpy.typing as npt
import scipy.sparse as sp
from mpi4py import MPI

from dolfinx_pdcuf.coupling.layout import DofLayout, model_owners
from dolfinx_pdcuf.errors import InputError
from dolfinx_pdcuf.linalg import EXTENDED, matvec_extended, same_on_all_ranks, stack_rows
from dolfinx_pdcuf.native import RowWriter, galerkin_rows, gather_rows, product_rows, seq_sbaij, triangle_split
from dolfinx_pdcuf.solvers import set_norm_inf

__all__ = ["CoupledSystem", "SBAIJOperator", "SplitRows", "TriangleRows", "petsc_from_rows",
           "petsc_symmetric_from_rows"]


def petsc_from_rows(rows: sp.csr_array, row_layout: DofLayout, col_layout: DofLayout, block_size: int = 1):
    """A distributed PETSc AIJ matrix from each rank's owned rows.

    Args:
        rows: This rank's rows (``row_layout.n_local``, ``col_layout.n``), in the order of
            ``row_layout.owned``, columns in the natural numbering of ``col_layout``; or a
            :class:`SplitRows` (PETSc keeps its arrays).
        row_layout: The row layout.
        col_layout: The column layout.
        block_size: PETSc block size (used when every rank's local sizes are multiples of it).

    Returns:
        The assembled Mat (the caller owns it). On one rank it shares the arrays of ``rows``
        (when they are sorted and of PETSc's index type): do not modify ``rows`` while it lives.
    """
    from petsc4py import PETSc

    comm = row_layout.comm
    ok = row_layout.n_local % block_size == 0 and col_layout.n_local % block_size == 0
    bs = block_size if comm.allreduce(ok, op=MPI.LAND) else 1
    it = PETSc.IntType
    if not isinstance(rows, SplitRows):
        A = sp.csr_array(rows)
        if not A.has_sorted_indices:
            A = A.copy()
            A.sort_indices()
        if comm.size == 1:
            # PETSc works on the CSR arrays themselves (MatCreateSeqAIJWithArrays, kept alive by
            # petsc4py): no second copy of the matrix; ``rows`` must not be modified afterwards
            csr = (A.indptr.astype(it, copy=False), A.indices.astype(it, copy=False), A.data)
            M = PETSc.Mat().createAIJWithArrays(size=(row_layout.sizes, col_layout.sizes), csr=csr, bsize=bs,
                                                comm=comm)
            M.assemble()
            return M
        # split into the diagonal block (local columns) and the off-diagonal one (global
        # columns), which PETSc takes as they are (MatCreateMPIAIJWithSplitArrays: 2.2 s of
        # PETSc's row-by-row copy saved on each rank of the full S2's condensed matrix)
        rows = split_rows(A, col_layout)
    d, o = rows.diag, rows.off
    # PETSc renumbers the off-diagonal columns in place (to its compact ghost numbering): it
    # gets a copy of them (a small part), so the caller's split rows stay valid (the multigrid's
    # Galerkin products read them after this)
    M = PETSc.Mat().createAIJWithArrays(
        size=(row_layout.sizes, col_layout.sizes), bsize=bs, comm=comm,
        csr=((d.indptr.astype(it, copy=False), d.indices.astype(it, copy=False), d.data),
             (o.indptr.astype(it, copy=False), o.indices.astype(it, copy=True), o.data)))
    M.assemble()
    return M


def petsc_symmetric_from_rows(rows: sp.csr_array | SplitRows | TriangleRows, layout: DofLayout, sbaij: bool = True,
                              in_place: bool = False):
    """A distributed PETSc matrix, flagged symmetric, from each rank's rows of a symmetric matrix:
    SBAIJ (block size 1), or with ``sbaij=False`` the AIJ of :func:`petsc_from_rows` (block
    size 3 where every rank's local size allows it).

    SBAIJ keeps only the upper triangle (in the PETSc numbering): half the entries, and a
    product reads each stored entry once for both of its places. On the condensed matrix of
    the full S2 (63.7 M nonzeros, one rank) a MatMult took 38 ms against 64 ms for AIJ (AIJ
    with block size 3: 64 ms, SBAIJ with block size 3: 49 ms), and the CG iterations of the
    ``"condensed-gmg"`` route went from 5.4 to 3.5 s.

    From :class:`TriangleRows` (what the condensation and the multigrid's Galerkin products
    write for SBAIJ) the upper triangle goes to PETSc as it is: on one rank PETSc works on its
    arrays; on N ranks it copies them into its MPISBAIJ, or with ``in_place`` works on them in
    an operator of products and the diagonal (:class:`SBAIJOperator`; :func:`_sbaij_from_upper`).
    Other rows are first made an AIJ matrix (:func:`petsc_from_rows`), which PETSc converts
    (0.44 s for the condensed matrix of the full S2 on one rank, 0.64 - 0.94 s per rank on two).

    Args:
        rows: This rank's rows, as :func:`petsc_from_rows` takes them, or their
            :class:`TriangleRows`. As SBAIJ their lower triangle is not read (TriangleRows
            have none): the caller vouches for the symmetry.
        layout: The layout of the rows and the columns.
        sbaij: SBAIJ (the upper triangle) or AIJ (both triangles; not from :class:`TriangleRows`).
        in_place: From :class:`TriangleRows` on N ranks: an :class:`SBAIJOperator` on the
            arrays (for Krylov methods, Chebyshev and Jacobi: the multigrid's smoothed levels)
            instead of an MPISBAIJ copy (for factorisations and the rest). One rank: no
            difference (a SeqSBAIJ on the arrays).

    Returns:
        The assembled Mat (the caller owns it). As SBAIJ it does not refer to ``rows``, except
        to the upper triangle of :class:`TriangleRows` on one rank or ``in_place``; as AIJ it
        does on one rank (:func:`petsc_from_rows`).

    Raises:
        ValueError: For :class:`TriangleRows` with ``sbaij=False`` or of another layout.
    """
    from petsc4py import PETSc

    if isinstance(rows, TriangleRows):
        if not sbaij:
            raise ValueError("petsc_symmetric_from_rows: TriangleRows are for SBAIJ; give full rows for AIJ")
        if rows.layout.sizes != layout.sizes:
            raise ValueError(f"petsc_symmetric_from_rows: the rows are of a layout of sizes {rows.layout.sizes}, "
                             f"not {layout.sizes}")
        return _sbaij_from_upper(rows, in_place=in_place)
    if not sbaij:
        A = petsc_from_rows(rows, layout, layout, block_size=3)
        A.setOption(A.Option.SYMMETRIC, True)
        # PETSc takes a symmetric matrix to be structurally symmetric too, but the stored pattern need not
        # be: an entry whose sum cancels to exactly zero is dropped on one side and kept as round-off on
        # the other. Trusting it, PETSc's own nested-dissection ordering (its LU or Cholesky of an AIJ
        # level) looped forever on a multigrid's coarse operator.
        A.setOption(A.Option.STRUCTURALLY_SYMMETRIC, False)
        return A
    A = petsc_from_rows(rows, layout, layout)
    try:
        A.setOption(A.Option.SYMMETRIC, True)  # the conversion requires it
        # into a new Mat (petsc4py converts in place by default, and the converted Mat would
        # then keep the arrays of ``rows`` alive)
        S = A.convert("sbaij", out=PETSc.Mat())
    finally:
        A.destroy()
    S.setOption(S.Option.SYMMETRIC, True)
    return S


def _sbaij_from_upper(rows: TriangleRows, in_place: bool = False):
    """SBAIJ (block size 1) from this rank's rows of the upper triangle.

    On one rank PETSc works on the arrays themselves (:func:`~dolfinx_pdcuf.native.seq_sbaij`):
    no conversion and no copy, where the conversion of the AIJ took 0.44 s for the condensed
    matrix of the full S2. On N ranks with ``in_place`` the same holds for the diagonal block,
    in an operator of PETSc's products (:class:`SBAIJOperator`); else PETSc copies the rows
    into its MPISBAIJ, preallocated exactly, all of a row at once (``MAT_SORTED_FULL``): 0.46
    - 0.66 s per rank and 0.17 - 0.18 GB more per rank for the full S2's Kc on two ranks.
    """
    from petsc4py import PETSc

    layout, upper = rows.layout, rows.upper
    if layout.comm.size == 1:
        S = seq_sbaij(upper)
    elif in_place:
        S = SBAIJOperator.mat(rows)
    else:
        it = PETSc.IntType
        whole = rows.upper_petsc()
        S = PETSc.Mat().createSBAIJ(size=(layout.sizes, layout.sizes), bsize=1, comm=layout.comm,
                                    nnz=(np.diff(upper.indptr).astype(it), np.diff(rows.ghost.indptr).astype(it)))
        S.setOption(S.Option.SORTED_FULL, True)
        S.setOption(S.Option.NEW_NONZERO_ALLOCATION_ERR, True)
        S.setValuesCSR(whole.indptr.astype(it, copy=False), whole.indices.astype(it, copy=False), whole.data)
        S.assemble()
    S.setOption(S.Option.SYMMETRIC, True)
    # the infinity norm, which PETSc's SBAIJ computes slowly (0.5 s, 13 products, for the full S2's Kc);
    # rows without their sums (a multigrid level's) leave it to PETSc, should anything ask for it
    if rows.abs_row_sums is not None:
        local = float(rows.abs_row_sums.max()) if rows.abs_row_sums.size else 0.0
        set_norm_inf(S, layout.comm.allreduce(local, op=MPI.MAX))
    return S


class SBAIJOperator:
    """A distributed symmetric matrix as PETSc's MPISBAIJ holds it, on the arrays of its :class:`TriangleRows`.

    The context of a PETSc Mat of type ``python`` (:meth:`mat`): each rank's diagonal block of
    the upper triangle is a SeqSBAIJ on the arrays of ``rows.upper`` (not copied), the upper
    entries in other ranks' columns a SeqAIJ over the ghost columns they touch, and a PETSc
    VecScatter moves the ghost values in and the transposed part's sums back, as MPISBAIJ's
    own product does. So the rows that the condensation and the Galerkin products wrote are
    used as they are: no copy of them into an MPISBAIJ (0.46 - 0.66 s per rank and 0.17 -
    0.18 GB more per rank for the full S2's Kc on two ranks); a product takes as long as
    MPISBAIJ's (19 ms for that Kc, median of 20, both).

    It has the products (``mult``, ``multAdd``, the transposed ones) and the diagonal: what CG,
    Chebyshev and Jacobi need (the multigrid's levels). Factorisations, SOR and ILU need an
    assembled matrix (``in_place=False`` of :func:`petsc_symmetric_from_rows`).
    """

    def __init__(self, rows: TriangleRows) -> None:
        from petsc4py import PETSc

        lay = rows.layout
        it = PETSc.IntType
        self.n = lay.n_local
        self.diag = seq_sbaij(rows.upper)
        G = rows.ghost
        ghosts, cols = np.unique(np.asarray(G.indices), return_inverse=True)
        self.n_ghost = ghosts.size
        self.off = PETSc.Mat().createAIJWithArrays(
            (self.n, self.n_ghost), (G.indptr.astype(it), cols.astype(it), np.ascontiguousarray(G.data)),
            comm=PETSc.COMM_SELF)
        self.off.assemble()
        self.g = PETSc.Vec().createSeq(self.n_ghost, comm=PETSc.COMM_SELF)  # ghost values in
        self.t = self.g.duplicate()  # the transposed part's sums out
        self.xs = PETSc.Vec().createSeq(self.n, comm=PETSc.COMM_SELF)  # views of the local arrays
        self.ys = self.xs.duplicate()
        template = PETSc.Vec().createMPI((self.n, lay.n), comm=lay.comm)
        index = PETSc.IS().createGeneral(ghosts.astype(it), comm=PETSc.COMM_SELF)
        self.scatter = PETSc.Scatter().create(template, index, self.g, None)
        template.destroy()
        index.destroy()
        self._work = None

    @classmethod
    def mat(cls, rows: TriangleRows):
        """The PETSc Mat (type ``python``, the caller owns it) of these rows. Collective."""
        from petsc4py import PETSc

        lay = rows.layout
        M = PETSc.Mat().createPython(((lay.n_local, lay.n), (lay.n_local, lay.n)), context=cls(rows), comm=lay.comm)
        M.setUp()
        return M

    def mult(self, mat, x, y) -> None:
        """``y = A x``: the diagonal block's product, the ghost columns' and their transposed sums."""
        from petsc4py import PETSc

        fwd, rev = PETSc.ScatterMode.FORWARD, PETSc.ScatterMode.REVERSE
        self.scatter.begin(x, self.g, PETSc.InsertMode.INSERT, fwd)
        self.xs.placeArray(x.getArray(readonly=True))
        self.ys.placeArray(y.getArray())
        try:
            self.diag.mult(self.xs, self.ys)
            self.off.multTranspose(self.xs, self.t)  # y_j += a_ij x_i for the ghost columns j
            self.scatter.end(x, self.g, PETSc.InsertMode.INSERT, fwd)
            self.off.multAdd(self.g, self.ys, self.ys)
        finally:
            self.xs.resetArray()
            self.ys.resetArray()
        self.scatter.begin(self.t, y, PETSc.InsertMode.ADD, rev)
        self.scatter.end(self.t, y, PETSc.InsertMode.ADD, rev)

    def multTranspose(self, mat, x, y) -> None:
        """``y = A^T x = A x``."""
        self.mult(mat, x, y)

    def multAdd(self, mat, x, v, y) -> None:
        """``y = v + A x``."""
        if self._work is None:
            self._work = y.duplicate()
        self.mult(mat, x, self._work)
        if y.handle != v.handle:
            v.copy(y)
        y.axpy(1.0, self._work)

    def multTransposeAdd(self, mat, x, v, y) -> None:
        """``y = v + A^T x = v + A x``."""
        self.multAdd(mat, x, v, y)

    def getDiagonal(self, mat, d) -> None:
        """The diagonal into ``d`` (the diagonal block's)."""
        self.ys.placeArray(d.getArray())
        try:
            self.diag.getDiagonal(self.ys)
        finally:
            self.ys.resetArray()


def owned_rows_summed(C: sp.csr_array, layout: DofLayout, split: bool = False) -> sp.csr_array | SplitRows:
    """Each rank's contributions C (rows and columns natural, any rows) summed into the rows each rank owns.

    Rows this rank owns are taken as they are; the others are sent to their owners by a
    PETSc COO assembly (``MatSetValuesCOO`` with ADD) and added there. Collective. C's rows
    are sorted in place.

    Args:
        C: This rank's contributions (layout.n, n_cols), CSR.
        layout: The row layout.
        split: Give the owned rows as PETSc holds them (:class:`SplitRows`, columns in the
            same layout: a square operator), written in one pass from C's arrays (C's rows
            are sorted in place): no copy of the owned rows, of the merged ones or of a
            sorted version before the split, which cost the Galerkin products on N ranks
            three passes over the coarse matrix.

    Returns:
        The owned rows (layout.n_local, n_cols) with every rank's contributions, CSR, natural
        columns (on N ranks sorted, without stored zeros); with ``split`` (on more than one
        rank) their :class:`SplitRows`.
    """
    comm = layout.comm
    if comm.size == 1:
        return sp.csr_array(C)
    C = sp.csr_array(C)
    n_cols = C.shape[1]
    remote = np.ones(layout.n, dtype=bool)
    remote[layout.owned] = False
    rr = np.flatnonzero(remote & (np.diff(C.indptr) > 0))
    got = _sent_to_owners(sp.csr_array(C[rr]), rr, layout, n_cols)
    C.sort_indices()  # in place
    if split:
        return split_rows(C, layout, rows=layout.owned, add=(got,))
    # the owned rows of C merged with the other ranks' in one compiled pass (sorted rows, no stored
    # zeros): on the full S2 the condensation's FE rows took 0.2 - 0.35 s on two ranks as a copy of the
    # owned rows, a sparse sum of the received ones and a rebuild
    return gather_rows(C, n_cols, rows=layout.owned, add=(got,), drop_zeros=True)


def _sent_to_owners(R: sp.csr_array, rows: npt.NDArray[np.int64], layout: DofLayout, n_cols: int) -> sp.csr_array:
    """Rows of other ranks (``R``'s row k is the natural row ``rows[k]``) sent to their owners; what the
    ranks sent to this rank's rows, summed (``layout.n_local`` x ``n_cols``, owned order, CSR, natural
    columns). A PETSc COO assembly with ADD. Collective.
    """
    from petsc4py import PETSc

    comm = layout.comm
    Rc = R.tocoo()
    # the column layout only has to be consistent: columns keep their natural number here
    col_lo = (n_cols * comm.rank) // comm.size
    col_hi = (n_cols * (comm.rank + 1)) // comm.size
    M = PETSc.Mat().create(comm=comm)
    M.setSizes(((layout.n_local, layout.n), (col_hi - col_lo, n_cols)))
    M.setType("aij")
    it = PETSc.IntType
    M.setPreallocationCOO(layout.petsc[rows[Rc.row]].astype(it), Rc.col.astype(it))
    M.setValuesCOO(Rc.data, addv=PETSc.InsertMode.ADD_VALUES)
    M.assemble()
    ai, aj, av = M.getValuesCSR()
    M.destroy()
    return sp.csr_array((av, aj, ai), shape=(layout.n_local, n_cols))


def _row_view(M: sp.csr_array, a: int, b: int) -> sp.csr_array:
    """Rows ``[a, b)`` of M (CSR, sorted rows) as views of its arrays, not copies."""
    p0, p1 = int(M.indptr[a]), int(M.indptr[b])
    V = sp.csr_array((b - a, M.shape[1]))
    V.data, V.indices, V.indptr = M.data[p0:p1], M.indices[p0:p1], M.indptr[a:b + 1] - p0
    V.has_sorted_indices = True
    return V


class CoupledSystem:
    """The assembled coupled problem of a :class:`~dolfinx_pdcuf.coupling.hybrid.HybridModel` (module notes).

    Args:
        model: The coupled model; its communicator distributes the system.
        stiffness: Assemble this rank's rows of K now; else when first asked (:attr:`K_local`),
            or in pieces by a condensation that releases them (:meth:`condensed`), which then
            never holds K whole.

    The system refers to its model weakly (the model caches its system; a strong reference
    both ways would keep every cut model of a crack growth alive until the garbage collector
    runs): keep the model while its system is used.

    Attributes:
        comm: The communicator.
        layout: Owners of the model's dofs (natural order ``[PD 0 | ... | FE]``).
        B: The coupling rows (ties, then beam joints), replicated, CSR.
        F: The load vector, replicated.
        grids: Grid indices of every PD block's particles (what the multigrid coarsens).
        times: Assembly times: ``assemble_pd``, ``assemble_fe`` (of the last assembly of K's rows,
            whole or in pieces), ``layout``.
    """

    @property
    def model(self) -> Any:
        """The coupled model of this system (:class:`~dolfinx_pdcuf.errors.InputError` once it has been freed)."""
        m = self._model()
        if m is None:
            raise InputError("CoupledSystem: its HybridModel has been freed; keep a reference to the model while "
                             "its system() is used.")
        return m

    def __init__(self, model: Any, stiffness: bool = True) -> None:
        t0 = time.perf_counter()
        self._model = weakref.ref(model)
        self.comm = model.comm
        same_on_all_ranks(self.comm, _fingerprint(model), "the coupled model")
        self.grids = [np.asarray(b.ijk) for b in model.blocks]
        self.layout = DofLayout(self.comm, model_owners(self.grids, model.beam_model.num_dofs, self.comm))
        t1 = time.perf_counter()
        self.B = model.B
        self.F = model.load_vector()
        self._kept_rows: tuple[DofLayout, sp.csr_array] | None = None
        self.times = {"layout": t1 - t0}
        self._K: sp.csr_array | None = self._assemble() if stiffness else None

    @property
    def K_local(self) -> sp.csr_array:
        """This rank's rows of K (``layout.n_local`` x ``model.num_dofs``), CSR, natural columns (assembled
        again on first use after :meth:`release_stiffness`).
        """
        if self._K is None:
            self._K = self._assemble()
        return self._K

    @property
    def holds_stiffness(self) -> bool:
        """Whether this rank's rows of K are assembled and held (not released, not left to be formed)."""
        return self._K is not None

    def release_stiffness(self) -> None:
        """Free this rank's rows of K (on one rank the model's cached K too), keeping those of the tied
        and the supported dofs.

        What a condensed solve does once Kc is formed, when no extended-precision residual
        needs K: its rows are then the largest array nobody reads until the recovery, which
        needs only the tied rows (the multipliers) and the supported ones (the reactions;
        :meth:`kept_times`; K U on the other free dofs follows from Kc v,
        :meth:`~dolfinx_pdcuf.coupling.hybrid.HybridModel.condensed_solution`). On the
        full S2 on one rank the peak went from 2.67 to 2.17 GB (K holds 0.69 GB).
        :attr:`K_local` assembles K again on first use.
        """
        if self._K is None:
            return
        lay, rows = self._kept_layout()
        self._kept_rows = (lay, sp.csr_array(self._K[rows]))
        self._K = None
        if self.comm.size == 1:
            self.model.free_stiffness()

    def _kept_layout(self) -> tuple[DofLayout, npt.NDArray[np.int64]]:
        """The layout of the kept dofs (:meth:`_kept_dofs`, each with its owner) and the positions of this
        rank's among its rows of K, in the order of the kept dofs.
        """
        kept = self._kept_dofs()
        lay = self.layout.subset(kept)
        return lay, np.searchsorted(self.layout.owned, kept[lay.owned])

    def _kept_dofs(self) -> npt.NDArray[np.int64]:
        """The dofs whose rows of K :meth:`release_stiffness` keeps: the tied ones (``model.tied_dofs()``
        order), then the supported ones (``model.constrained_dofs()`` order: their K U gives the reactions).
        """
        m = self.model
        return np.concatenate([m.tied_dofs(), m.constrained_dofs()]).astype(np.int64)

    def kept_times(self, U: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """``(K U)`` at the tied dofs, then at the supported ones (:meth:`_kept_dofs`), replicated, from their
        rows alone once K is released. Collective.
        """
        if self._K is not None or self._kept_rows is None:
            return self.K_times(np.asarray(U))[self._kept_dofs()]
        lay, rows = self._kept_rows
        return lay.gather_array(rows @ U)

    def _assemble(self) -> sp.csr_array:
        """This rank's rows of K; the assembly times into :attr:`times`."""
        model = self.model
        if self.comm.size == 1:
            K = model.stiffness()
            self.times.update(assemble_pd=model.times["assemble_pd"], assemble_fe=model.times["assemble_fe"])
            return K
        t1 = time.perf_counter()
        owned = self.layout.owned
        parts = []
        for b in range(len(model.blocks)):  # planned, written straight into K_local (stack_rows)
            sl = model.block_dofs(b)
            d = owned[(owned >= sl.start) & (owned < sl.stop)] - sl.start
            parts.append((model.pd_rows_part(b, d), sl.start))
        t2 = time.perf_counter()
        parts.append((self._fe_rows(), model.fe_offset))
        t3 = time.perf_counter()
        K = stack_rows(parts, model.num_dofs)
        self.times.update(assemble_pd=t2 - t1 + time.perf_counter() - t3, assemble_fe=t3 - t2)
        return K

    def _fe_rows(self) -> sp.csr_array:
        """This rank's rows of K^FE (FE columns): assembled alone if they are a range (the owners give one)."""
        model = self.model
        owned = self.layout.owned
        fe = owned[owned >= model.fe_offset] - model.fe_offset
        bm = model.beam_model
        if fe.size == 0:
            return bm.stiffness_rows(0, 0)
        if fe[-1] - fe[0] + 1 == fe.size:  # a range: only these rows are assembled
            return bm.stiffness_rows(int(fe[0]), int(fe[-1]) + 1)
        return sp.csr_array(bm.stiffness())[fe]

    # ------------------------------------------------------------------ products
    def K_times(self, U: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """``K U`` for a replicated natural-order U, replicated (the ranks' rows gathered)."""
        y = self.K_local @ U
        if self.comm.size == 1:
            return y
        v = self.layout.vec()
        v.array[:] = y
        out = self.layout.gather(v)
        v.destroy()
        return out

    def residual_extended(self, U: npt.ArrayLike) -> npt.NDArray[np.longdouble]:
        """``F - K U`` in extended precision (:func:`~dolfinx_pdcuf.linalg.matvec_extended`), replicated.

        Each rank forms its rows from the same rows of K as on one rank, in the same order, so
        the result is the same whatever the number of ranks. Collective.

        Args:
            U: All dofs, natural order, replicated (double or extended).
        """
        y = self.F[self.layout.owned].astype(EXTENDED) - matvec_extended(self.K_local, U)
        return self.layout.gather_array(y)

    def condensed_residual(self, Z: sp.csr_array, layout: DofLayout):
        """The residual ``Z^T (F - K Z v)`` of the condensed system in extended precision, as
        :func:`~dolfinx_pdcuf.solvers.solve_petsc` takes it (``residual(x, r)``: PETSc Vecs of
        ``layout``). It uses K and Z, not the rounded Kc: refined with it, the condensed solve
        converges to the solution of the coupled equations themselves, on any number of ranks.
        """
        Zt = sp.csr_array(Z.T)

        def residual(x, r) -> None:
            U = matvec_extended(Z, layout.gather(x))
            r.array[:] = matvec_extended(Zt, self.residual_extended(U))[layout.owned]

        return residual

    def kkt_residual(self, free: npt.NDArray[np.int64], s: float, layout: DofLayout):
        """The residual of the scaled saddle-point system of :meth:`kkt` in extended precision, as
        :func:`~dolfinx_pdcuf.solvers.solve_petsc` takes it: ``[F - K U - s B^T mu; -s B U]`` on
        ``[free dofs | multipliers]``, from K, B and s (not from the rounded ``s B``).
        """
        n_f = free.size
        B, Bt = sp.csr_array(self.B), sp.csr_array(self.B.T)
        se = EXTENDED(s)

        def residual(x, r) -> None:
            xn = layout.gather(x)
            U = np.zeros(self.layout.n, dtype=EXTENDED)
            U[free] = xn[:n_f]
            r1 = (self.residual_extended(U) - se * matvec_extended(Bt, xn[n_f:]))[free]
            r.array[:] = np.concatenate([r1, -se * matvec_extended(B, U)])[layout.owned]

        return residual

    def diagonal(self) -> npt.NDArray[np.float64]:
        """The diagonal of K, replicated."""
        d = self.K_local[np.arange(self.layout.n_local), self.layout.owned]
        if self.comm.size == 1:
            return np.asarray(d, dtype=np.float64).ravel()
        v = self.layout.vec()
        v.array[:] = np.asarray(d).ravel()
        out = self.layout.gather(v)
        v.destroy()
        return out

    # ------------------------------------------------------------------ KKT
    def kkt(self, scale: float | None = None) -> tuple[Any, Any, DofLayout, npt.NDArray[np.int64], float]:
        """The distributed saddle-point matrix ``[[K_ff, s B_f^T], [s B_f, 0]]`` and its right-hand side.

        The natural numbering of the system is ``[free dofs | multipliers]``; the multiplier
        block is an explicit zero diagonal (PETSc's own factorisations need it).

        Args:
            scale: The scale s of B (default: the median of |diag K_ff|).

        Returns:
            The PETSc matrix, the right-hand side Vec, the system's layout, the free dofs and s.
        """
        from dolfinx_pdcuf.errors import InputError

        m = self.model
        free = m._free()
        n_f, nm = free.size, self.B.shape[0]
        s = float(np.median(np.abs(self.diagonal()[free]))) if scale is None else float(scale)
        if not (np.isfinite(s) and s > 0):
            raise InputError(f"solve_kkt: scale = {scale!r} must be a finite positive number.")
        slaves = m.tied_dofs()
        lay = DofLayout(self.comm, np.concatenate([self.layout.owner[free], self.layout.owner[slaves]]))
        fmap = np.full(m.num_dofs, -1, dtype=np.int64)
        fmap[free] = np.arange(n_f)
        Bf = sp.csr_array(self.B[:, free])
        own = lay.owned
        own_f, own_m = own[own < n_f], own[own >= n_f] - n_f
        # this rank's rows of K_ff: the rows of its free dofs, the columns of the free dofs
        Kr = sp.csr_array(self.K_local[np.searchsorted(self.layout.owned, free[own_f])]).tocoo()
        keep = fmap[Kr.col] >= 0
        Kff = sp.csr_array((Kr.data[keep], (Kr.row[keep], fmap[Kr.col[keep]])), shape=(own_f.size, n_f))
        BT = sp.csr_array(sp.csr_array(Bf.T)[own_f])
        zero = sp.csr_array((np.zeros(own_m.size), (np.arange(own_m.size), own_m)), shape=(own_m.size, nm))
        local = sp.csr_array(sp.bmat([[Kff, s * BT], [s * sp.csr_array(Bf[own_m]), zero]], format="csr"))
        A = petsc_from_rows(local, lay, lay, block_size=3)
        rhs = lay.vec(np.concatenate([self.F[free], np.zeros(nm)]))
        return A, rhs, lay, free, s

    # ------------------------------------------------------------------ condensed
    def condensed(self, split: bool = False, triangles: bool = False, release: bool = False
                  ) -> tuple[sp.csr_array, npt.NDArray[np.int64], DofLayout, sp.csr_array | SplitRows | TriangleRows,
                             npt.NDArray[np.float64]]:
        """The condensed system ``Z^T K Z v = Z^T F``, rows distributed.

        Z: :meth:`~dolfinx_pdcuf.coupling.hybrid.HybridModel.condensation`.

        Kc is formed from the structure of Z (``_condensed_rows``): Z is the identity on the
        independent dofs, so only the rows and columns of the tied dofs take a product; the
        rest of Kc is K's entries in the rows and columns of the independent dofs.

        Args:
            split: On more than one rank, give this rank's rows of Kc as PETSc holds them
                (:class:`SplitRows`, written so as they are formed: on the full S2 that halves
                the memory written per rank and saves the pass of the hand-over to PETSc).
            triangles: On any number of ranks, give their upper triangle
                (:class:`TriangleRows`), for SBAIJ storage: PETSc takes it without a
                conversion, and the multigrid's Galerkin products form the rows from it.
            release: Free K's rows once Kc is formed (:meth:`release_stiffness`). If they are
                not assembled (a system made with ``stiffness=False``, or released before), K
                is then never held whole: its rows are formed in pieces of about
                :data:`PIECE_ENTRIES` entries (:class:`_RowPieces`), each read for the columns
                of the tied dofs and written into Kc (a piece at or after the first row the
                coupling products land in is formed again for that: on the scenes only K^FE's
                rows, held), and dropped; only the rows :meth:`release_stiffness` keeps are held.
                On the full S2 the peak went from 2.03 - 2.08 to 1.66 - 1.74 GB on one rank (K
                holds 0.69 GB, but Kc and the coupling products are then the peak) and from 1.27
                - 1.30 to 1.03 - 1.06 GB per rank on two.

        Returns:
            Z (replicated), the independent dofs, their layout, this rank's rows of Kc (CSR,
            natural columns, no stored zeros, rows sorted if K's are; with ``split`` on N
            ranks a :class:`SplitRows`, with ``triangles`` a :class:`TriangleRows`) and
            ``Fc = Z^T F`` (replicated).
        """
        Z, indep = self.model.condensation()
        lay = self.layout.subset(indep)
        split = split and self.comm.size > 1
        if release and self._K is None:
            kept_lay, kept = self._kept_layout()
            pieces = _RowPieces(self, kept)
            Kc = _condensed_rows(pieces, self.layout.owned, Z, indep, lay, split=split, triangles=triangles,
                                 n_pd=self.model.fe_offset)
            self._kept_rows = (kept_lay, pieces.kept_rows())
            self.times.update(pieces.times)
        else:
            Kc = _condensed_rows(self.K_local, self.layout.owned, Z, indep, lay, split=split, triangles=triangles,
                                 n_pd=self.model.fe_offset)
            if release:
                self.release_stiffness()
        return Z, indep, lay, Kc, Z.T @ self.F

    def galerkin(self, A_rows: sp.csr_array, P: sp.csr_array, fine: DofLayout, split: bool = False,
                 row_sums: bool = True, P_rows: sp.csr_array | None = None
                 ) -> tuple[sp.csr_array | SplitRows, DofLayout]:
        """The coarse operator ``P^T A P`` of a multigrid level, rows distributed.

        A coarse dof is owned by the rank that owns the first fine dof it interpolates to.

        Args:
            A_rows: This rank's rows of the fine operator (natural columns, a :class:`SplitRows`
                or a :class:`TriangleRows`).
            P: The prolongation (fine x coarse, natural numbering): a matrix (every rank holds
                it whole) or a :class:`~dolfinx_pdcuf.coupling.multigrid.LevelProlongation`,
                of which each rank forms only the rows it reads (its own dofs' and, for a
                :class:`SplitRows` or :class:`TriangleRows`, those of the columns of other
                ranks' dofs its rows hold).
            fine: The fine level's layout.
            split: On more than one rank, give the coarse rows as PETSc holds them
                (:class:`SplitRows`, :func:`owned_rows_summed`).
            row_sums: For :class:`TriangleRows`, also the sums of the absolute values of the
                whole coarse rows (their ``abs_row_sums``, the infinity norm PETSc is given).
                Without them (``abs_row_sums`` None) only the halves of ``C1`` the upper
                triangle reads are formed and sent (:func:`~dolfinx_pdcuf.native.triangle_split`):
                what the multigrid's levels need, whose norms nothing reads.
            P_rows: This rank's rows of P (:meth:`rows_of`), where the caller holds them already
                (the multigrid hands the same rows to PETSc); formed here if None.

        Returns:
            This rank's rows of the coarse operator and the coarse layout; for
            :class:`TriangleRows` of the fine level, the coarse rows as :class:`TriangleRows`
            too (on any number of ranks).
        """
        from dolfinx_pdcuf.coupling.multigrid import galerkin_product

        by_rows = hasattr(P, "rows") and not sp.issparse(P)  # a LevelProlongation: rows formed on demand
        if P_rows is not None:
            Po = P_rows
        else:  # the prolongation rows of this rank's dofs
            Po = P.rows(fine.owned) if by_rows else self.rows_of(P, fine)
        coarse = DofLayout(self.comm, fine.owner[self._first_fine_rows(P, Po, fine, by_rows)])

        def petsc_order(cols: npt.NDArray[np.integer]) -> sp.csr_array:
            """P's rows in the PETSc order of the fine dofs (on one rank the natural order: Po); from a
            LevelProlongation only this rank's and those of the PETSc columns ``cols``, the others empty.
            """
            if self.comm.size == 1:
                return Po
            if not by_rows:
                return sp.csr_array(P[fine.natural])
            return _rows_in_petsc_order(P, Po, fine, cols)

        if isinstance(A_rows, TriangleRows):
            return self._galerkin_from_upper(A_rows, Po, petsc_order(A_rows.ghost.indices), fine, coarse,
                                             row_sums), coarse
        if by_rows and (self.comm.size == 1 or not isinstance(A_rows, SplitRows)):
            # a CSR of natural columns reads P in any row: P whole (on one rank Po is all of it)
            P = Po if self.comm.size == 1 else P.rows()
        if self.comm.size == 1:
            return galerkin_product(A_rows, P), coarse
        if isinstance(A_rows, SplitRows):
            # (Po^T A) P = (Po^T D) Po + (Po^T O) P[PETSc order]: the diagonal block's columns are
            # this rank's dofs (the rows of Po), the off-diagonal block's PETSc indices
            pairs = [(A_rows.diag, Po)]
            if A_rows.off.nnz:
                pairs.append((A_rows.off, petsc_order(A_rows.off.indices)))
            C = galerkin_rows(sp.csr_array(Po.T), pairs, P.shape[1])  # both parts summed in one pass
        else:
            C = galerkin_product(A_rows, P, Po)
        return owned_rows_summed(C, coarse, split=split), coarse

    def _first_fine_rows(self, P: Any, Po: sp.csr_array, fine: DofLayout, by_rows: bool) -> npt.NDArray[np.int64]:
        """Per coarse dof the first fine dof (natural) it interpolates to: the rank owning it owns the coarse dof.

        From the whole P, or (``by_rows``) the smallest among each rank's rows ``Po``, reduced over the ranks.
        """
        if not by_rows:
            Pc = sp.csc_array(P)
            Pc.sort_indices()
            return Pc.indices[Pc.indptr[:-1]]  # Pc a copy of all of P: not held through the product
        Pc = sp.csc_array(Po)
        nc = Po.shape[1]
        first = np.full(nc, np.iinfo(np.int64).max, dtype=np.int64)
        filled = np.flatnonzero(np.diff(Pc.indptr) > 0)
        if filled.size:
            natural = np.asarray(fine.owned, dtype=np.int64)[Pc.indices]
            first[filled] = np.minimum.reduceat(natural, Pc.indptr[filled])
        del Pc
        if self.comm.size > 1:
            self.comm.Allreduce(MPI.IN_PLACE, first, op=MPI.MIN)
        if first.max(initial=0) == np.iinfo(np.int64).max:
            raise RuntimeError("galerkin: a coarse dof interpolates to no fine dof (internal inconsistency)")
        return first

    def _galerkin_from_upper(self, A_rows: TriangleRows, Po: sp.csr_array, Pp: sp.csr_array, fine: DofLayout,
                             coarse: DofLayout, row_sums: bool = True) -> TriangleRows:
        """The coarse rows ``P^T A P`` (their upper triangle) from the upper triangle of A's rows (:meth:`galerkin`).

        With ``A = U + U^T - D`` (U this rank's upper rows: the parts upper and ghost; D their
        diagonal), ``P^T A P = sum_r (C1 + C1^T)`` with ``C1 = Po^T (U - D / 2) P``: one
        accumulator for the three parts (U's local columns are P's rows from this rank's first
        PETSc index on, the ghost part's and ``-D / 2``'s the PETSc indices). On one rank its
        upper triangle is written straight from C1 and its transpose. On N ranks the rows of
        other ranks are merged and summed into their owners, and each rank's own rows are
        written from C1, the transpose and what arrived, in one pass: no merged copy of the
        rank's part is formed (on the full S2 on two ranks, 10 M entries per rank for the first
        coarse level). The transpose is a counting sort whose rows come out in that order
        (this rank's rows, the others' it touches, the rest), so both passes read views of it.
        Without ``row_sums`` only C1's entries in the lower triangle are transposed (the upper
        ones stay in C1, compacted in place: :func:`~dolfinx_pdcuf.native.triangle_split`), and
        the rows sent hold only upper entries: on the full S2's first coarse level half of the
        transpose and of the rows sent; the upper triangle is the same to the bit.
        """
        nc, nl, lo = Po.shape[1], fine.n_local, fine.lo
        R = sp.csr_array(Po.T)
        it = A_rows.upper.indices.dtype if fine.n < np.iinfo(np.int32).max else np.int64
        half = sp.csr_array((-0.5 * A_rows.diagonal(), np.arange(lo, lo + nl, dtype=it), np.arange(nl + 1, dtype=it)),
                            shape=(nl, fine.n))
        pairs = [(A_rows.upper, Pp, lo), (half, Pp)] + ([(A_rows.ghost, Pp)] if A_rows.ghost.nnz else [])
        C1 = galerkin_rows(R, pairs, nc)
        del R, half
        if self.comm.size == 1:  # the rows are all this rank's: summed straight into the upper triangle
            if row_sums:
                C1t = sp.csr_array(C1.T)  # a counting-sort transpose: sorted rows
                C1t.has_sorted_indices = True
            else:  # C1 keeps its upper entries (in place), C1t is the transpose of its lower ones
                C1t = triangle_split(C1, coarse.petsc)
            out = split_rows(C1, coarse, add=(C1t,), drop_zeros=True, triangles=True)
            return out if row_sums else replace(out, abs_row_sums=None)
        owned = coarse.owned
        mine = np.zeros(nc, dtype=bool)
        mine[owned] = True
        touched = np.diff(C1.indptr) > 0
        touched[C1.indices] = True  # (a bincount would copy C1's indices to int64: 77 MiB on the full S2)
        rr = np.flatnonzero(touched & ~mine)
        pos = np.empty(nc, dtype=C1.indices.dtype)  # the row of each coarse dof in the transpose
        rest = np.flatnonzero(~touched & ~mine)
        pos[np.concatenate([owned, rr, rest])] = np.arange(nc, dtype=pos.dtype)
        if row_sums:
            C1t = sp.csr_array(sp.csr_array((C1.data, pos[C1.indices], C1.indptr), shape=(nc, nc)).T)
            C1t.has_sorted_indices = True  # columns: C1's rows, in order
        else:  # C1 keeps its upper entries (in place), C1t is the transpose of its lower ones
            C1t = triangle_split(C1, coarse.petsc, pos, nc)
        no, nr = owned.size, rr.size
        theirs = gather_rows(C1, nc, rows=rr, add=(_row_view(C1t, no, no + nr),), drop_zeros=True)
        got = _sent_to_owners(theirs, rr, coarse, nc)
        del theirs
        got.sort_indices()  # in place (the kernel merges sorted rows)
        out = split_rows(C1, coarse, rows=owned, add=(_row_view(C1t, 0, no), got), drop_zeros=True, triangles=True)
        return out if row_sums else replace(out, abs_row_sums=None)

    def multigrid(self, Kc_rows: sp.csr_array, indep: npt.NDArray[np.int64], layout: DofLayout,
                  multigrid: dict[str, Any] | None = None, symmetric: bool = True
                  ) -> tuple[Any, dict[str, float], dict[str, int]]:
        """The geometric multigrid of the condensed system, distributed (the route ``"condensed-gmg"``).

        The prolongations of :func:`~dolfinx_pdcuf.coupling.multigrid.hybrid_prolongation_rows`
        (grid arithmetic: each rank forms only the rows of its own dofs and of the ghost columns
        its rows read), each rank's rows of them and of the Galerkin operators (:meth:`galerkin`)
        as distributed PETSc matrices.

        Args:
            Kc_rows: This rank's rows of the condensed matrix (CSR or :class:`SplitRows`).
            indep: The independent dofs.
            layout: Their layout.
            multigrid: Keyword arguments of ``hybrid_prolongations`` and ``smoothing``
                (:func:`~dolfinx_pdcuf.coupling.multigrid.mg_setup`).
            symmetric: The coarse operators as SBAIJ, their upper triangles
                (:func:`petsc_symmetric_from_rows`; on N ranks the smoothed levels as
                :class:`SBAIJOperator` on their rows, the coarsest as MPISBAIJ); else AIJ.

        Returns:
            ``(setup, times, dofs)``: the KSP callback making its PC a PCMG, the times
            (``mg_hierarchy``, ``mg_galerkin``) and the size of every level (``mg_level<l>``).
        """
        from dolfinx_pdcuf.coupling.multigrid import hybrid_prolongation_rows, mg_setup, multigrid_options
        from dolfinx_pdcuf.progress import logger

        kw, smoothing = multigrid_options(multigrid)
        t0 = time.perf_counter()
        serial = self.comm.size == 1  # one rank reads every row: formed once, with the numbering
        Ps, levels = hybrid_prolongation_rows(self.model, indep=indep, keep_rows=serial, **kw)
        t1 = time.perf_counter()
        P_mats, A_mats = [], []
        A_rows, fine = Kc_rows, layout
        for k, P in enumerate(Ps):
            Po = P.rows() if serial else P.rows(fine.owned)  # this rank's rows only: the Galerkin product, PETSc
            A_rows, coarse = self.galerkin(A_rows, P, fine, split=True, row_sums=False, P_rows=Po)
            P_mats.append(petsc_from_rows(Po, fine, coarse, block_size=3))
            del Po
            # the smoothed levels on their rows as they are; the coarsest assembled (its factorisation)
            A_mats.append(petsc_symmetric_from_rows(A_rows, coarse, sbaij=symmetric, in_place=k < len(Ps) - 1))
            fine = coarse
        del A_rows
        t2 = time.perf_counter()
        logger.info("geometric multigrid: %d levels, dofs %s (PD + FE), set up in %.1f s", len(levels),
                    " > ".join(f"{lv.n_pd} + {lv.n_fe}" for lv in levels), t2 - t0)

        return mg_setup(P_mats, A_mats, smoothing), {"mg_hierarchy": t1 - t0, "mg_galerkin": t2 - t1}, {
            f"mg_level{i}": lv.size for i, lv in enumerate(levels)}

    def rows_of(self, M: sp.csr_array, layout: DofLayout) -> sp.csr_array:
        """This rank's rows (``layout.owned``) of a replicated matrix."""
        return sp.csr_array(M) if self.comm.size == 1 else sp.csr_array(M[layout.owned])


def _rows_in_petsc_order(P: Any, Po: sp.csr_array, fine: DofLayout, cols: npt.NDArray[np.integer]) -> sp.csr_array:
    """The rows of a LevelProlongation in the PETSc order of the fine dofs, formed only where read.

    Rows ``[lo, hi)`` (this rank's: ``Po``) and those of the PETSc indices ``cols`` (other
    ranks' dofs a rank's rows hold) are filled, every other row is empty: a (fine x coarse)
    CSR the Galerkin kernel reads at those rows only.
    """
    lo, hi, n = fine.lo, fine.lo + fine.n_local, fine.n
    ghost = np.unique(np.asarray(cols, dtype=np.int64))
    ghost = ghost[(ghost < lo) | (ghost >= hi)]
    below, above = ghost[ghost < lo], ghost[ghost >= hi]
    parts = [(P.rows(fine.natural[below]), 0), (Po, 0), (P.rows(fine.natural[above]), 0)]
    M = stack_rows(parts, P.shape[1])
    at = np.concatenate([below, np.arange(lo, hi, dtype=np.int64), above])
    counts = np.zeros(n + 1, dtype=np.int64)
    counts[at + 1] = np.diff(M.indptr)
    indptr = np.cumsum(counts).astype(M.indptr.dtype)
    out = sp.csr_array((M.data, M.indices, indptr), shape=(n, P.shape[1]))
    out.has_sorted_indices = M.has_sorted_indices
    return out


def _fingerprint(model: Any) -> tuple[Any, ...]:
    """What must agree between the ranks for the distributed solve to be one solve."""
    F = model.load_vector()
    return (model.num_dofs, tuple(b.n_particles for b in model.blocks), int(model.B.nnz),
            int(model.constrained_dofs().size), float(np.round(np.abs(F).sum(), 9)),
            float(np.round(np.abs(model.B.data).sum(), 9)))



#: Entries of a piece of K's rows when the condensation forms them in pieces (:class:`_RowPieces`):
#: 2 M entries, 24 MB of values and columns, reused from piece to piece.
PIECE_ENTRIES = 2_000_000


class _RowPieces:
    """This rank's rows of K in pieces, in the order of its dofs: for a condensation that never holds K whole.

    Iterating gives ``(s, e, rows, col_offset)``: the rows ``owned[s:e]`` of K (CSR, sorted,
    the columns of their block, which starts at ``col_offset`` in the natural numbering). A
    pair-stencil zone's rows are planned once (:class:`~dolfinx_pdcuf.peridynamics.stiffness.StencilRows`)
    and written, about :data:`PIECE_ENTRIES` entries at a time, into one pair of arrays that
    every piece reuses (so they are faulted in once): a piece is valid until the next. The
    rows of other zones (their own assembly) and of K^FE are formed on the first pass and held.
    Every pass gives the same rows, to the bit.

    Args:
        system: The coupled system (its model and layout).
        kept: Positions among this rank's rows whose rows to keep (:meth:`kept_rows`).
        max_entries: The entries of a stencil piece (default :data:`PIECE_ENTRIES`).

    Attributes:
        times: ``assemble_pd`` and ``assemble_fe``: the time spent forming rows, all passes.
    """

    def __init__(self, system: CoupledSystem, kept: npt.NDArray[np.int64], max_entries: int | None = None) -> None:
        max_entries = PIECE_ENTRIES if max_entries is None else int(max_entries)
        model = system.model
        owned = system.layout.owned
        self._system, self._n_cols = system, int(model.num_dofs)
        self._kept = np.asarray(kept, dtype=np.int64)
        self._kept_parts: list[tuple[npt.NDArray[np.int64], sp.csr_array, int]] | None = None
        self.times = {"assemble_pd": 0.0, "assemble_fe": 0.0}
        t0 = time.perf_counter()
        self._plan: list[tuple[int, int, Any, int, tuple[int, int] | None]] = []
        pos, width = 0, 0
        for b in range(len(model.blocks)):
            sl = model.block_dofs(b)
            d = owned[(owned >= sl.start) & (owned < sl.stop)] - sl.start
            if d.size == 0:
                continue
            part = model.pd_rows_part(b, d)
            if hasattr(part, "fill"):  # planned: pieces of particles cut where the entries pass max_entries
                first = part.piece_indptr(0, d.size // 3, np.int64)[::3]
                cuts = np.searchsorted(first, np.arange(max_entries, first[-1], max_entries))
                unit = part.piece_unit  # cut where the rows come out as in the whole, to the bit
                bounds = np.unique(np.concatenate([[0], (cuts // unit) * unit, [d.size // 3]]))
                for a, z in zip(bounds[:-1].tolist(), bounds[1:].tolist()):
                    self._plan.append((pos + 3 * a, pos + 3 * z, part, sl.start, (a, z)))
                    width = max(width, part.entries(a, z))
            else:
                self._plan.append((pos, pos + d.size, _canonical(part), sl.start, None))
            pos += d.size
        self.times["assemble_pd"] += time.perf_counter() - t0
        n_fe = owned.size - pos
        if n_fe:
            self._plan.append((pos, pos + n_fe, None, model.fe_offset, None))  # K^FE's rows: on the first pass
        self._width = width

    def __iter__(self):
        return self.rows()

    def rows(self, after: int = -1):
        """The pieces ``(s, e, rows, col_offset)`` (as iterating gives them) that end past row ``after``; the
        earlier ones are skipped without being formed. The first pass must be over all of them.
        """
        data = np.empty(self._width)
        indices = np.empty(self._width, dtype=np.int32)
        first_pass = self._kept_parts is None
        if first_pass:
            if after >= 0:
                raise RuntimeError("_RowPieces.rows: the first pass goes over every piece (internal inconsistency)")
            self._kept_parts = []
        for k, (s, e, part, off, piece) in enumerate(self._plan):
            if e <= after:
                continue
            t0 = time.perf_counter()
            if part is None:
                part = _canonical(self._system._fe_rows(), in_place=True)  # new rows, this object's own
                self._plan[k] = (s, e, part, off, None)
                self.times["assemble_fe"] += time.perf_counter() - t0
            if piece is None:
                rows = part
            else:
                a, z = piece
                m = part.entries(a, z)
                part.fill(data[:m], indices[:m], particles=piece)
                rows = sp.csr_array((e - s, part.shape[1]))  # the arrays set: no copy of the views
                rows.data, rows.indices, rows.indptr = data[:m], indices[:m], part.piece_indptr(a, z)
                rows.has_sorted_indices = True
                self.times["assemble_pd"] += time.perf_counter() - t0
            if first_pass:  # the kept rows of this piece (their position among the kept ones, rows, offset)
                at = np.flatnonzero((self._kept >= s) & (self._kept < e))
                if at.size:
                    self._kept_parts.append((at, sp.csr_array(rows[self._kept[at] - s]), off))
            yield s, e, rows, off

    def entries_before(self, stop: int) -> int:
        """A bound on the stored entries of the rows before ``stop`` (the planned and held pieces that end
        there or before; K^FE's rows, formed on the first pass, count once formed).
        """
        total = 0
        for s, e, part, _, piece in self._plan:
            if e <= stop and part is not None:
                total += part.entries(*piece) if piece is not None else int(part.nnz)
        return total

    def kept_rows(self) -> sp.csr_array:
        """The rows of ``kept`` (after a pass), in its order, natural columns."""
        if self._kept_parts is None:
            raise RuntimeError("_RowPieces.kept_rows: no pass over the rows yet (internal inconsistency)")
        at = np.concatenate([p[0] for p in self._kept_parts] + [np.zeros(0, dtype=np.int64)])
        stacked = stack_rows([(p[1], p[2]) for p in self._kept_parts], self._n_cols)
        return sp.csr_array(stacked[np.argsort(at, kind="stable")])


def _canonical(M: Any, in_place: bool = False) -> sp.csr_array:
    """M as CSR with sorted rows and no duplicates (as :func:`~dolfinx_pdcuf.linalg.stack_rows` writes it),
    on a copy unless ``in_place``.
    """
    M = M if isinstance(M, sp.csr_array) else sp.csr_array(M)
    if not M.has_canonical_format:
        if not in_place:
            M = M.copy()
        M.sum_duplicates()
    return M


def _condensed_rows(K_rows: sp.csr_array | _RowPieces, owned: npt.NDArray[np.int64], Z: sp.csr_array,
                    indep: npt.NDArray[np.int64], layout: DofLayout, split: bool = False,
                    triangles: bool = False, n_pd: int = 0) -> sp.csr_array | SplitRows | TriangleRows:
    """This rank's rows of ``Kc = Z^T K Z`` from its rows of K, using the structure of Z.

    Z (:meth:`~dolfinx_pdcuf.coupling.hybrid.HybridModel.condensation`) is the identity on
    the independent dofs (``Z[indep[k]] = e_k``); its other nonzero rows, those of the
    dependent (tied) dofs D, hold the coupling ``Z_D``. With ``K_r`` this rank's rows of K
    and ``Z_r`` the same rows of Z,

        ``K_r Z = K_r[:, indep] + K_r[:, D] Z_D``,
        ``Z_r^T (K_r Z) = (K_r Z)[indep rows] + Z_D[D rows of r]^T (K_r Z)[D rows]``.

    Only the columns and rows of D take a product, and K is symmetric (as every stiffness
    of the package), so one product serves both:

        ``T1 = K_r[indep rows, D] Z_D`` (this rank's rows, from the few entries ``K_r[:, D]``),
        ``sum_r Z_D[D rows of r]^T (K_r Z)[D rows] = sum_r T1^T + Z_D^T K[D, D] Z_D``.

    The second lands in the rows of the dofs that D depends on (FE dofs, possibly another
    rank's: summed by :func:`owned_rows_summed`). ``K_r[indep rows, indep]`` is then read in
    one compiled pass (:class:`~dolfinx_pdcuf.native.RowWriter`) and written into the result:
    K's entries through a column map, merged with the product terms, so no temporary has the
    size of K. Zero values are not stored (as in a sparse product); the rows are sorted.

    T2 lands only in the rows of the independent dofs that dependent ones depend on (Z_D's
    columns: on the scenes the FE dofs the ties interpolate from), so the rows before the
    first of them need only their own piece of K and their rows of T1, which the piece gives:
    they are written into the result as their piece is read (T1 is formed row by row, so its
    rows are the same whether formed per piece or at once). The pieces from that row on are
    read twice, first for ``K_r[:, D]``, then, once T1 and T2 are formed, for the result. From
    K's rows in pieces (:class:`_RowPieces`) the pieces of the second pass are formed again;
    on the scenes that is K^FE's rows alone, which are held, so every stencil piece is formed
    once. Whole or in pieces, the result is the same to the bit.

    Args:
        K_rows: This rank's rows of K (in the order of ``owned``), natural columns; or their
            pieces (:class:`_RowPieces`).
        owned: The natural dofs of those rows.
        Z: The condensation map (num_dofs, n_indep).
        indep: The independent dofs (ascending).
        layout: The layout of the independent dofs (``layout.owned``: the rows of the result).
        split: Return the rows split as PETSc takes them (:class:`SplitRows`), each entry
            written into its part: no array of the size of the result is written twice, and
            there is no separate hand-over pass.
        triangles: Return the rows' upper triangle (:class:`TriangleRows`, on any number of
            ranks): what PETSc's SBAIJ holds.
        n_pd: The PD dofs are the natural dofs below this (K has no entries between them and
            the FE dofs). With ``triangles``, the entries of ``T1^T`` that the upper triangle
            does not read are not formed where ``T1``'s row is a PD dof: there nothing else
            lands on them, so their absolute values go into their rows' sums as they are.
            0 (none known as PD): all of ``T1^T`` is formed.

    Returns:
        The rows ``layout.owned`` of Kc (CSR, natural columns of the independent dofs), or
        with ``split`` their :class:`SplitRows`, with ``triangles`` their :class:`TriangleRows`.

    Raises:
        RuntimeError: If Z is not the identity on the independent dofs (internal inconsistency).
    """
    if isinstance(K_rows, _RowPieces):
        pieces: Any = K_rows
        again, known_entries = K_rows.rows, K_rows.entries_before
    else:
        K = sp.csr_array(K_rows)
        if not K.has_sorted_indices:
            K = K.copy()
            K.sort_indices()
        pieces = [(0, K.shape[0], K, 0)]

        def again(after: int) -> list:
            return [p for p in pieces if p[1] > after]

        def known_entries(stop: int) -> int:
            return int(K.nnz) if K.shape[0] <= stop else 0
    Z = sp.csr_array(Z)
    n, ni = Z.shape
    z_len = np.diff(Z.indptr)
    head = Z.indptr[indep]
    if not (np.all(z_len[indep] == 1) and np.array_equal(Z.indices[head], np.arange(ni))
            and np.all(Z.data[head] == 1.0)):
        raise RuntimeError("condensation: Z is not the identity on the independent dofs (internal inconsistency)")
    is_dep = z_len > 0
    is_dep[indep] = False
    dep = np.flatnonzero(is_dep)
    ZD = sp.csr_array(Z[dep])
    # column code of a dof: k >= 0 for the independent dof k, -2 - j for the dependent dof dep[j], -1 for neither
    code = np.full(n, -1, dtype=np.int32 if 2 * n < np.iinfo(np.int32).max else np.int64)
    code[indep] = np.arange(ni)
    code[dep] = -2 - np.arange(dep.size)
    dep_col = np.where(code <= -2, -2 - code, -1)  # the dependent index of a column, -1 for the others
    row_code = code[owned]
    ri, rd = np.flatnonzero(row_code >= 0), np.flatnonzero(row_code <= -2)

    # the rows the product terms T2 (below) land in: the independent dofs that dependent ones depend on
    # (Z_D's columns; on the scenes FE dofs). The rows before the first of them need only K's rows
    # and their own T1 = K[rows, D] Z_D: they are written as they are read, in the first pass
    masters = np.zeros(ni, dtype=bool)
    masters[ZD.indices] = True
    waiting = ri[masters[row_code[ri]]]
    first_waiting = int(waiting[0]) if waiting.size else owned.size  # a position among this rank's rows
    del masters, waiting
    # the index type from the entries known before the pass (K^FE's rows are formed in it), with room to
    # spare: the writer refuses to grow past int32 rather than wrap
    total = known_entries(owned.size)
    it = np.int64 if max(2 * total, ni) >= np.iinfo(np.int32).max else np.int32
    splitting = split or triangles
    writer = RowWriter(ri.size, ni, known_entries(first_waiting),
                       split=(layout.petsc, layout.lo, layout.hi) if splitting else None, triangles=triangles,
                       index_dtype=it)

    # first pass, per piece, compiled: K_r[:, D] in the independent rows and in the dependent ones (few
    # entries: the neighbours of tied dofs); the pieces before first_waiting written into the result
    # with their T1, the others' room counted
    T1_parts, KDi_parts, KDd_parts, room = [], [], [], 0
    for s, e, rows, off in pieces:
        cmap = dep_col[off: off + rows.shape[1]]
        a, b = np.searchsorted(ri, [s, e])
        c, d = np.searchsorted(rd, [s, e])
        # copies of the few entries, so that each output's room (the piece's size) is freed at once
        KDi = gather_rows(rows, dep.size, rows=ri[a:b] - s, column_map=cmap).copy()
        KDd_parts.append((gather_rows(rows, dep.size, rows=rd[c:d] - s, column_map=cmap).copy(), 0))
        n_k = int(np.diff(rows.indptr)[ri[a:b] - s].sum())
        if e <= first_waiting:
            T1k = product_rows(KDi, ZD)  # row by row: the same rows as one product over all pieces
            T1_parts.append((T1k, 0))
            if a < b:
                writer.reserve(writer.used + n_k + T1k.nnz)
                writer.write(rows, rows=ri[a:b] - s, column_map=code[off: off + rows.shape[1]], add=(T1k,),
                             drop_zeros=True)
        else:
            KDi_parts.append((KDi, 0))
            room += n_k
    KDd = stack_rows(KDd_parts, dep.size)
    del KDd_parts

    # the product terms of the independent rows, before the K entries of the waiting ones are read:
    # T1 = K[indep rows, D] Z_D, and the dependent rows' Z_D^T (K Z)[D rows], which for a
    # symmetric K is T1's transpose plus Z_D^T K[D, D] Z_D (summed into the rows' owners)
    if KDi_parts:  # sorted rows, as the pass below merges them
        T1_parts.append((product_rows(stack_rows(KDi_parts, dep.size), ZD), 0))
    del KDi_parts
    T1 = T1_parts[0][0] if len(T1_parts) == 1 else stack_rows(T1_parts, ni)
    del T1_parts
    # its transpose, the columns numbered as the indep dofs: T1's arrays as the rows row_code[ri]
    # (increasing) of an ni x ni matrix, then one counting-sort transpose (no remap of its columns)
    T1r, below = T1, None
    if triangles:
        # only the upper triangle (PETSc order) is written, so of T1^T only the entries (j, i) with
        # petsc(j) <= petsc(i) are read: the others (on one rank all of them, the tied dofs' FE
        # columns coming after the PD rows; on the full S2 6.1 M entries) are not transposed, summed
        # or sent. Their absolute values still count in their rows' sums (``below``).
        row_petsc = layout.petsc[row_code[ri]]
        row_petsc[owned[ri] >= n_pd] = np.iinfo(np.int64).max  # not PD: all of its row read
        T1r, sums = _upper_of_transpose(T1, row_petsc, layout.petsc, ni)
        cols = np.flatnonzero(sums)
        below = (cols, sums[cols]) if cols.size else None
        del row_petsc, sums
    indptr = np.zeros(ni + 1, dtype=T1r.indptr.dtype)
    indptr[row_code[ri] + 1] = np.diff(T1r.indptr)
    T1t = sp.csr_array(sp.csr_array((T1r.data, T1r.indices, np.cumsum(indptr, out=indptr)), shape=(ni, ni)).T)
    del T1r
    own_d = -2 - row_code[rd]  # the dependent index of each dependent row
    # Z_D^T K[D, D] Z_D as Z_D^T (K[D, D] Z_D): K[D, D] holds few entries (the bonds between tied
    # particles are dropped by default: on the full S2 its 3 x 3 diagonal blocks), so K[D, D] Z_D is cheap
    # and the outer product then runs over Z_D's rows once (0.31 - 0.46 s against 0.59 - 0.65 s
    # for (Z_D^T K[D, D]) Z_D row by row of Z_D^T)
    Tdd = product_rows(sp.csr_array(sp.csr_array(ZD[own_d]).T), product_rows(KDd, ZD))
    T2 = owned_rows_summed(sp.csr_array(T1t + Tdd), layout)
    del KDd, T1t, Tdd
    T2.sort_indices()  # in place (the kernel merges sorted rows)
    a0 = int(np.searchsorted(ri, first_waiting))
    if T2.indptr[a0] != 0:
        raise RuntimeError("condensation: product terms in rows written before them (internal inconsistency)")

    # second pass: the waiting rows, piece by piece (compiled; the pieces from first_waiting on, formed
    # again): K's entries in the independent columns (through ``code``: the others are negative),
    # merged with the product terms T1 and T2
    writer.reserve(writer.used + room + T1.nnz + T2.nnz)
    for s, e, rows, off in again(first_waiting):
        a, b = np.searchsorted(ri, [s, e])
        if a < b:
            writer.write(rows, rows=ri[a:b] - s, column_map=code[off: off + rows.shape[1]],
                         add=(_row_view(T1, a, b), _row_view(T2, a, b)), drop_zeros=True)  # views: no copies
    parts = writer.result()
    if triangles:
        _add_row_sums(parts[2], below, layout)
    return _as_split(parts, layout, triangles) if splitting else parts


def _upper_of_transpose(T: sp.csr_array, row_petsc: npt.NDArray[np.int64], petsc: npt.NDArray[np.int64], n: int,
                        chunk: int = 1 << 20) -> tuple[sp.csr_array, npt.NDArray[np.float64]]:
    """The entries (i, j) of T (rows of PETSc indices ``row_petsc``, columns ``petsc[j]``) that are upper ones
    of ``T^T`` (``petsc[j] <= row_petsc[i]``), and per column j the sum of ``|T_ij|`` over the others.

    Returns:
        Those entries (T itself where they are all of them; an empty matrix of T's shape where none is,
        as on one rank, the columns all after the rows in the PETSc order) and the sums (n,). Worked in
        chunks of about ``chunk`` entries, so that no temporary has T's size in int64.
    """
    sums = np.zeros(n)
    if T.nnz == 0:
        return T, sums
    present = np.zeros(n, dtype=bool)
    present[T.indices] = True
    col_petsc = petsc[present]
    if col_petsc.max() <= row_petsc.min():
        return T, sums
    indptr = T.indptr
    starts = np.searchsorted(indptr, np.arange(0, T.nnz, chunk), side="right") - 1
    bounds = np.unique(np.concatenate([starts, [T.shape[0]]])).tolist()
    none = bool(col_petsc.min() > row_petsc.max())  # no entry is read: no mask needed
    read = None if none else np.empty(T.nnz, dtype=bool)
    for a, b in zip(bounds[:-1], bounds[1:]):
        p0, p1 = int(indptr[a]), int(indptr[b])
        cols, w = T.indices[p0:p1], np.abs(T.data[p0:p1])
        if read is not None:
            r = read[p0:p1]
            np.less_equal(petsc[cols], np.repeat(row_petsc[a:b], np.diff(indptr[a:b + 1])), out=r)
            w[r] = 0.0  # read: not in the sums
        # the column sums as a product with the transpose (a compiled loop; bincount with weights took 8 x longer)
        sums += sp.csr_array((w, cols, indptr[a:b + 1] - p0), shape=(b - a, n)).T @ np.ones(b - a)
    if read is None:
        return sp.csr_array(T.shape, dtype=T.dtype), sums
    if read.all():
        return T, sums
    kept = np.concatenate([[0], np.cumsum(read, dtype=indptr.dtype)])
    return sp.csr_array((T.data[read], T.indices[read], kept[indptr]), shape=T.shape), sums


def _add_row_sums(abs_sums: npt.NDArray[np.float64], below: tuple | None, layout: DofLayout) -> None:
    """Add to the rows' absolute sums (``abs_sums``, this rank's rows in PETSc order) what each rank left
    out of them: ``below = (rows, sums)`` (distinct natural rows of ``layout``, any rank's, and their sums) or
    None. On N ranks a PETSc Vec sums them into the owners (collective).
    """
    comm = layout.comm
    if comm.size == 1:
        if below is not None:
            abs_sums[layout.petsc[below[0]] - layout.lo] += below[1]  # the rows of ``below`` are distinct
        return
    from petsc4py import PETSc

    v = layout.vec()
    try:
        if below is not None:
            v.setValues(layout.petsc[below[0]].astype(PETSc.IntType), below[1], addv=PETSc.InsertMode.ADD_VALUES)
        v.assemble()
        abs_sums += v.getArray(readonly=True)
    finally:
        v.destroy()


def split_rows(K: sp.csr_array, layout: DofLayout, rows: npt.ArrayLike | None = None,
               column_map: npt.ArrayLike | None = None, add: tuple[sp.csr_array, ...] = (),
               drop_zeros: bool = False, triangles: bool = False) -> SplitRows | TriangleRows:
    """Rows of K (sorted), through a column map into the natural columns of ``layout`` and with rows
    added (:func:`~dolfinx_pdcuf.native.gather_rows`), split as PETSc holds this rank's rows:
    one pass, no copy of the rows before the split. With ``triangles`` (K symmetric, the
    output rows ``layout.owned``) their upper triangle instead (:class:`TriangleRows`).
    """
    parts = gather_rows(K, layout.n, rows=rows, column_map=column_map, add=add, drop_zeros=drop_zeros,
                        split=(layout.petsc, layout.lo, layout.hi), triangles=triangles)
    return _as_split(parts, layout, triangles)


def _as_split(parts: tuple, layout: DofLayout, triangles: bool) -> SplitRows | TriangleRows:
    """The split output of :func:`~dolfinx_pdcuf.native.gather_rows` as :class:`SplitRows` or :class:`TriangleRows`."""
    other = parts[1]  # the entries in other ranks' columns (the off-diagonal block, or the upper ones)
    if layout.comm.size > 2:  # the columns of several other ranks: sorted per rank, not across
        other.sort_indices()
    other.has_sorted_indices = True
    if triangles:
        upper, ghost, abs_sums = parts
        return TriangleRows(upper, ghost, layout, abs_sums)
    diag, off = parts
    return SplitRows(diag, off, layout)


@dataclass(frozen=True)
class SplitRows:
    """A rank's rows as PETSc's MPIAIJ holds them (``MatCreateMPIAIJWithSplitArrays``).

    Attributes:
        diag: The columns this rank owns, numbered from its first PETSc index (CSR, local columns).
        off: The other columns, in the PETSc numbering (CSR, ``n`` columns, sorted rows).
        layout: The layout of the columns.

    The PETSc numbering keeps the natural order inside a rank, so sorted natural rows give
    sorted rows in both parts, except the off-diagonal columns of several other ranks (sorted
    per rank): on more than two ranks that (small) part is sorted.
    """

    diag: sp.csr_array
    off: sp.csr_array
    layout: DofLayout

    @property
    def shape(self) -> tuple[int, int]:
        """``(rows, all columns)``, as the natural rows."""
        return (self.diag.shape[0], self.layout.n)

    @property
    def nnz(self) -> int:
        """Stored entries of both parts."""
        return int(self.diag.nnz + self.off.nnz)

    def natural(self) -> sp.csr_array:
        """The same rows with natural column numbers (a new CSR matrix)."""
        order = self.layout.natural
        d, o = sp.coo_array(self.diag), sp.coo_array(self.off)
        rows = np.concatenate([d.row, o.row])
        cols = np.concatenate([order[d.col + self.layout.lo], order[o.col]])
        out = sp.csr_array((np.concatenate([d.data, o.data]), (rows, cols)), shape=self.shape)
        out.sort_indices()
        return out


@dataclass(frozen=True)
class TriangleRows:
    """A rank's rows of a symmetric matrix as PETSc's SBAIJ holds them: their upper triangle, in two parts.

    The strict lower triangle is not stored: its entries are other rows' upper ones. What
    reads whole rows forms them from the upper triangle (the Galerkin products of the
    multigrid, :meth:`CoupledSystem.galerkin`: ``P^T A P = C1 + C1^T`` with ``C1 = P^T (U - D / 2) P``
    for ``A = U + U^T - D``; :meth:`natural`).

    Attributes:
        upper: The upper triangle in this rank's columns: from each row's own PETSc index on,
            numbered from the rank's first PETSc index (CSR, ``n_local`` local columns, sorted
            rows, the diagonal included). On one rank the whole upper triangle, which PETSc
            works on as it is (:func:`petsc_symmetric_from_rows`); on N ranks the diagonal
            block of the distributed operator.
        ghost: The upper entries in other ranks' columns (CSR, ``n`` PETSc columns, sorted
            rows): the off-diagonal part. Empty on one rank.
        layout: The layout of the rows and the columns.
        abs_row_sums: Per row, the sum of the absolute values of the whole row (both triangles);
            None where they were not formed (the multigrid's coarse levels,
            :meth:`CoupledSystem.galerkin` with ``row_sums=False``).
    """

    upper: sp.csr_array
    ghost: sp.csr_array
    layout: DofLayout
    abs_row_sums: npt.NDArray[np.float64] | None

    @property
    def shape(self) -> tuple[int, int]:
        """``(rows, all columns)``, as the natural rows."""
        return (self.upper.shape[0], self.layout.n)

    @property
    def nnz(self) -> int:
        """Stored entries (of the upper triangle)."""
        return int(self.upper.nnz + self.ghost.nnz)

    def diagonal(self) -> npt.NDArray[np.float64]:
        """The diagonal entries of these rows (zero where none is stored).

        Row r's diagonal is its local column r, the first entry of its sorted row in
        :attr:`upper` if it is stored (one read per row, not a pass over the entries).
        """
        U = self.upper
        rows = np.flatnonzero(U.indptr[1:] > U.indptr[:-1])  # the rows with an entry
        first = U.indptr[rows]
        on = U.indices[first] == rows
        d = np.zeros(U.shape[0])
        d[rows[on]] = U.data[first[on]]
        return d

    def upper_petsc(self) -> sp.csr_array:
        """The whole upper triangle of these rows in PETSc columns (a new CSR matrix, sorted rows)."""
        U = self.upper
        own = sp.csr_array((U.data, U.indices.astype(np.int64) + self.layout.lo, U.indptr), shape=self.shape)
        out = sp.csr_array(own + self.ghost)
        out.sort_indices()
        return out

    def natural(self) -> sp.csr_array:
        """The same rows with natural column numbers, both triangles (a new CSR matrix, sorted rows). Collective:
        the strict lower triangle of a rank's rows holds the transposes of its own upper entries and of other
        ranks' (``U + U^T - D``, summed into the rows' owners; every entry is one stored value, not a sum).
        """
        lay = self.layout
        U = sp.coo_array(self.upper_petsc())
        rows, cols = lay.owned[U.row], lay.natural[U.col]
        off = rows != cols
        C = sp.csr_array((np.concatenate([U.data, U.data[off]]),
                          (np.concatenate([rows, cols[off]]), np.concatenate([cols, rows[off]]))), shape=(lay.n, lay.n))
        out = sp.csr_array(owned_rows_summed(C, lay))
        out.sort_indices()
        return out
