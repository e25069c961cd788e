"""Small linear-algebra helpers shared by every stage: rigid-body motions, orthonormalisation, block diagonals.

* :func:`rigid_body_motions`: the six rigid-body displacement fields (three translations,
  three rotations ``e_a x (x - c)``) at a set of points. They span the null space of an
  unsupported elastic body (PD block, 3D solid) and, fitted into a beam's expansion, of a
  free beam; algebraic multigrid takes them as its near null space.
* :func:`orthonormalise`: modified Gram-Schmidt on rows, with the dot products summed over
  the ranks of a communicator when the rows are distributed; nearly dependent rows are
  dropped.
* :func:`near_nullspace`: a PETSc near null space (``MatSetNearNullSpace``) from such rows.
* :func:`stack_rows` / :func:`block_diag_csr`: row blocks (column-shifted) and block
  diagonals in CSR, written once into the result's arrays; a part may be a planned assembly
  that writes itself there (the PD stencil rows), so K is never held twice.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt
import scipy.sparse as sp
from mpi4py import MPI

from dolfinx_pdcuf.errors import InputError

__all__ = ["EXTENDED", "block_diag_csr", "index32", "matvec_extended", "near_nullspace", "orthonormalise",
           "rigid_body_motions", "same_on_all_ranks", "stack_rows"]

#: The floating type of the extended-precision residuals (:func:`matvec_extended`): numpy's
#: ``longdouble``, the x87 80-bit format on x86-64 (64-bit significand: products and sums
#: 2,048 times more accurate than in double). Where it is plain double (some platforms), an
#: extended residual is no more accurate than a double one.
EXTENDED = np.longdouble

_EXTENDED_CHUNK_NNZ = 1 << 20
"""Stored entries that :func:`matvec_extended` converts to extended precision at a time."""


def matvec_extended(A: Any, x: npt.ArrayLike) -> npt.NDArray[np.longdouble]:
    """``A x`` with every product and sum in extended precision (:data:`EXTENDED`).

    A's values are converted a chunk of rows at a time (no copy of A): for the residual
    ``b - A x`` of a refinement step that does not lose to round-off what the solve gained.

    Args:
        A: A sparse matrix (CSR, or anything scipy converts to it).
        x: The vector (double or extended).

    Returns:
        ``A x`` (extended precision).
    """
    A = sp.csr_array(A)
    xe = np.asarray(x, dtype=EXTENDED)
    n = A.shape[0]
    out = np.empty(n, dtype=EXTENDED)
    step = max(1, (_EXTENDED_CHUNK_NNZ * n) // max(A.nnz, 1))
    for a in range(0, n, step):
        b = min(a + step, n)
        p0, p1 = A.indptr[a], A.indptr[b]
        part = sp.csr_array((A.data[p0:p1].astype(EXTENDED), A.indices[p0:p1], A.indptr[a:b + 1] - p0),
                            shape=(b - a, A.shape[1]))
        out[a:b] = part @ xe
    return out


def rigid_body_motions(x: npt.ArrayLike, centre: npt.ArrayLike | None = None) -> npt.NDArray[np.float64]:
    """The six rigid-body displacement fields at the points ``x``.

    Args:
        x: Points (n, 3).
        centre: Centre of the rotations (3,); default the mean of ``x``.

    Returns:
        (6, n, 3): ``u_a = e_a`` (a = 0, 1, 2: translations along x, y, z) and
        ``u_{3+a} = e_a x (x - centre)`` (rotations about x, y, z).
    """
    X = np.asarray(x, dtype=np.float64).reshape(-1, 3)
    c = X.mean(axis=0) if centre is None else np.asarray(centre, dtype=np.float64)
    R = np.zeros((6, X.shape[0], 3))
    d = X - c
    for a in range(3):
        R[a, :, a] = 1.0
        R[3 + a] = np.cross(np.eye(3)[a], d)
    return R


def orthonormalise(rows: npt.ArrayLike, comm: MPI.Comm | None = None, rtol: float = 1e-10
                   ) -> npt.NDArray[np.float64]:
    """Orthonormal rows spanning the rows of ``rows`` (modified Gram-Schmidt, in order).

    Args:
        rows: (k, n) vectors, or each rank's part (k, n_local) of distributed vectors.
        comm: The communicator over which the columns are distributed (dot products are
            summed over it); None for local vectors.
        rtol: A row whose norm after projection is below ``rtol`` times its norm before is
            dropped as dependent.

    Returns:
        (k', n) orthonormal rows, k' <= k.
    """
    V = np.array(rows, dtype=np.float64, ndmin=2, copy=True)

    def dot(a: npt.NDArray[np.float64], b: npt.NDArray[np.float64]) -> float:
        d = float(a @ b)
        return comm.allreduce(d, op=MPI.SUM) if comm is not None and comm.size > 1 else d

    out: list[npt.NDArray[np.float64]] = []
    for v in V:
        n0 = np.sqrt(dot(v, v))
        for u in out:
            v -= dot(v, u) * u
        n = np.sqrt(dot(v, v))
        if n0 > 0 and n > rtol * n0:
            out.append(v / n)
    return np.array(out).reshape(len(out), V.shape[1])


def near_nullspace(rows: npt.ArrayLike, comm: MPI.Comm = MPI.COMM_SELF, template=None):
    """A PETSc near null space (orthonormal basis) from vectors given as rows.

    Args:
        rows: (k, n_local) vectors: each rank's owned entries in the matrix's row layout.
        comm: The matrix's communicator.
        template: A PETSc Mat whose ``createVecLeft()`` gives the layout; default plain
            vectors of ``n_local`` entries per rank.

    Returns:
        The ``PETSc.NullSpace`` (its vectors are owned by it).
    """
    from petsc4py import PETSc

    Q = orthonormalise(rows, comm)
    vecs = []
    for q in Q:
        if template is not None:
            v = template.createVecLeft()
        else:
            v = PETSc.Vec().createMPI((q.size, PETSc.DECIDE), comm=comm)
        v.array[:] = q
        vecs.append(v)
    ns = PETSc.NullSpace().create(vectors=vecs, comm=comm)
    for v in vecs:
        v.destroy()
    return ns


def block_diag_csr(parts: Sequence[Any]) -> sp.csr_array:
    """``diag(parts[0], parts[1], ...)`` as CSR (:func:`stack_rows` with the column offsets of the diagonal).

    scipy's ``block_diag`` goes through COO and a sort of all entries; on the full S2 system
    (105 M nonzeros) that took 8 s, this takes a copy of the arrays, and none for the parts
    that write themselves (:func:`stack_rows`).
    """
    offsets = np.cumsum([0] + [p.shape[1] for p in parts])
    return stack_rows(list(zip(parts, offsets[:-1].tolist())), int(offsets[-1]))


def index32(M: sp.csr_array) -> sp.csr_array:
    """M (CSR) with int32 ``indices`` and ``indptr`` where its shape and entries fit (else M as it is).

    scipy keeps the index type of the arrays a matrix is built from, and its sums and products
    that of their operands: B, assembled from int64 row and column lists, and Z, formed from B,
    held int64 indices, 4 bytes an entry more than they need (on the full S2 4.8 M entries, 19 MB
    on every rank, each holding both whole). The arrays are cast, not shared.
    """
    M = sp.csr_array(M)
    if M.indices.dtype == np.int32 and M.indptr.dtype == np.int32:
        return M
    if max(M.shape[0], M.shape[1], M.nnz) >= np.iinfo(np.int32).max:
        return M
    out = sp.csr_array((M.data, M.indices.astype(np.int32), M.indptr.astype(np.int32)), shape=M.shape)
    out.has_sorted_indices = M.has_sorted_indices
    return out


def stack_rows(parts: Sequence[tuple[Any, int]], n_cols: int) -> sp.csr_array:
    """Row blocks stacked into one CSR matrix, each with its columns shifted by its offset.

    The result's arrays are allocated once and every part is written into its slice. A part
    is a sparse matrix (its CSR arrays copied, canonicalised on a copy if they are not) or a
    planned assembly that writes itself: an object with ``shape``, ``nnz``,
    ``indptr(dtype)`` (its row pointer from 0) and ``fill(data, indices, col_offset)``, as
    :class:`~dolfinx_pdcuf.peridynamics.stiffness.StencilRows`. With such parts the matrix
    is assembled straight into the whole (on S2 the copy of K^PD into K took 1.8 s and
    doubled its memory for a moment).

    Args:
        parts: ``(part, column offset)`` pairs, in row order.
        n_cols: Columns of the result.

    Returns:
        The stacked matrix (int32 indices when they fit, else int64).
    """
    blocks = []
    for p, off in parts:
        if not hasattr(p, "fill"):
            p = p if isinstance(p, sp.csr_array) else sp.csr_array(p)
            if not p.has_canonical_format:  # sorted, no duplicates; on a copy, not on the caller's
                p = p.copy()
                p.sum_duplicates()
        blocks.append((p, int(off)))
    nr = np.cumsum([0] + [p.shape[0] for p, _ in blocks])
    nz = np.cumsum([0] + [p.nnz for p, _ in blocks])
    idx = np.int32 if max(n_cols, nz[-1]) < np.iinfo(np.int32).max else np.int64
    indptr = np.empty(int(nr[-1]) + 1, dtype=idx)
    indices = np.empty(int(nz[-1]), dtype=idx)
    dtypes = [np.float64 if hasattr(p, "fill") else p.data.dtype for p, _ in blocks]
    data = np.empty(int(nz[-1]), dtype=np.result_type(*dtypes) if dtypes else np.float64)
    for k, (p, off) in enumerate(blocks):
        rows, ents = slice(nr[k], nr[k + 1]), slice(nz[k], nz[k + 1])
        if hasattr(p, "fill"):
            np.add(p.indptr(np.int64)[:-1], nz[k], out=indptr[rows], casting="unsafe")
            p.fill(data[ents], indices[ents], off)
        else:
            np.add(p.indptr[:-1], nz[k], out=indptr[rows], casting="unsafe")
            np.add(p.indices, off, out=indices[ents], casting="unsafe")
            data[ents] = p.data
    indptr[-1] = nz[-1]
    A = sp.csr_array((data, indices, indptr), shape=(int(nr[-1]), int(n_cols)))
    A.has_canonical_format = True  # every row is one part's row, and the parts are canonical
    return A


def same_on_all_ranks(comm: MPI.Comm, value: Any, what: str) -> None:
    """Check, collectively, that every rank holds the same ``value`` (a picklable description).

    A model or an option that differs between the ranks would make them take different
    paths through collective operations and hang; this turns it into the same error on
    every rank, before the first collective of the solve.

    Raises:
        InputError: On every rank, naming the ranks whose value differs from rank 0's.
    """
    if comm.size == 1:
        return
    values = comm.allgather(value)
    differ = [r for r, v in enumerate(values) if v != values[0]]
    if differ:
        raise InputError(
            f"{what} differs between the MPI ranks: rank(s) {differ} hold {values[differ[0]]!r}, rank 0 holds "
            f"{values[0]!r}. Every rank must build the same model with the same options (give each rank the "
            "same input; do not make it depend on the rank).")
