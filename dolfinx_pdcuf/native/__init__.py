"""Compiled row kernels: the passes over a whole sparse matrix that numpy cannot do in one sweep.

The C source (``rows.c`` beside this module) is compiled on first use with the machine's C
compiler, the one dolfinx's form compiler needs too, and kept in a cache folder, keyed by the
source, the compiler command and the index type; later processes load the cached library.

* :func:`gather_rows`: selected rows of a CSR matrix, their columns renumbered through a map
  (dropping some), merged with rows of additions, written as one CSR matrix, split as
  PETSc's MPIAIJ holds a rank's rows, or as the two parts of a symmetric matrix's upper
  triangle that SBAIJ holds (its entries in the rank's own columns and in other ranks'). The
  condensation ``Z^T K Z`` and the hand-over of rows to PETSc are made of it: one pass over
  K's arrays, where the numpy version took masks, compressions and a loop over steps.
  :class:`RowWriter` is the same pass in pieces of rows (each from its own matrix) into one
  output: the condensation of a K that is never held whole.
* :func:`galerkin_rows`: the Galerkin product ``(R A) P`` of a multigrid level, row by row
  of the result: a row of ``R A`` in a dense accumulator, then times P into another (no
  intermediate ``R A`` is held), each row written sorted; with a second pair ``(A2, P2)`` a
  rank's off-diagonal block is summed in the same pass, and the parts of a symmetric matrix
  with one P in one accumulator. :func:`product_rows` is the plain
  product ``A P`` by the same kernel (sorted rows, which scipy's product does not give).
* :func:`triangle_split`: the two halves of a product ``C1`` that the upper triangle of
  ``C1 + C1^T`` reads, its upper entries kept in place and its lower ones transposed, in two
  passes: the multigrid's coarse operators from the upper triangle of the fine one without
  transposing all of ``C1``.
* :func:`stencil_fill`: the rows of K^PD that copy a row template, written in one pass (the
  stencil assembly's second step); :func:`pattern_ids` forms, hashes, looks up and compares
  the neighbour patterns that pick the templates, in one pass (its first step).
* :func:`grid_rows`: rows of a grid zone's neighbour table looked up in its index map (the
  table is not stored; numpy's sum of the indices and gather took 3 - 4 times as long).
* :func:`seq_sbaij`: a sequential PETSc SBAIJ matrix on the arrays of an upper-triangle CSR
  matrix, no copy (PETSc's ``MatCreateSeqSBAIJWithArrays``, which petsc4py does not wrap;
  called through ``ctypes`` and handed to petsc4py by its C API).

Environment:
    ``CC``: the C compiler (default: the one Python was built with, else ``cc``).
    ``DOLFINX_PDCUF_CACHE_DIR``: the cache folder (default ``$XDG_CACHE_HOME/dolfinx_pdcuf``,
    else ``~/.cache/dolfinx_pdcuf``).
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import os
import platform
import shlex
import shutil
import subprocess
import sysconfig
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import numpy.typing as npt
import scipy.sparse as sp

from dolfinx_pdcuf.errors import CompilerError

__all__ = ["RowWriter", "galerkin_rows", "gather_rows", "grid_rows", "library_path", "pattern_ids", "product_rows",
           "seq_sbaij", "stencil_fill", "triangle_split"]

_SOURCE = Path(__file__).with_name("rows.c")
_FLAGS = ["-O3", "-std=c99", "-fPIC", "-shared"]
_INDEX = {np.dtype(np.int32): "int32_t", np.dtype(np.int64): "int64_t"}


def _compiler() -> list[str]:
    """The compiler command: ``$CC``, else Python's build compiler if it is installed, else ``cc``."""
    cc = os.environ.get("CC", "").strip()
    if cc:
        return shlex.split(cc)
    built = shlex.split(sysconfig.get_config_var("CC") or "")
    if built and shutil.which(built[0]):
        return built
    return ["cc"]


def _cache_dir() -> Path:
    env = os.environ.get("DOLFINX_PDCUF_CACHE_DIR")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "dolfinx_pdcuf"


def library_path(index_dtype: npt.DTypeLike = np.int32) -> Path:
    """The compiled kernels for an index type (int32 or int64), compiled into the cache if missing.

    Raises:
        CompilerError: If the compiler is missing or fails, or the cache folder is not writable.
    """
    if np.dtype(index_dtype) not in _INDEX:
        raise ValueError(f"library_path: index type {np.dtype(index_dtype)}; expected int32 or int64")
    ctype = _INDEX[np.dtype(index_dtype)]
    cmd = _compiler() + _FLAGS + [f"-DIDX={ctype}"]
    source = _SOURCE.read_bytes()
    key = hashlib.sha256(source + "\0".join(cmd + [platform.machine()]).encode()).hexdigest()[:16]
    folder = _cache_dir()
    path = folder / f"rows_{ctype}_{key}.so"
    if path.exists():
        return path
    try:
        folder.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix="build-", dir=folder))
    except OSError as e:
        raise CompilerError(f"dolfinx_pdcuf.native: cannot write the kernel cache {folder} ({e}). Set "
                            f"DOLFINX_PDCUF_CACHE_DIR to a writable folder.") from None
    try:
        out = tmp / path.name
        try:
            p = subprocess.run(cmd + [str(_SOURCE), "-o", str(out)], capture_output=True, text=True)
        except OSError as e:
            raise CompilerError(f"dolfinx_pdcuf.native: the C compiler {cmd[0]!r} could not run ({e}). Install "
                                f"a C compiler (dolfinx's form compiler needs one too) or set CC to one.") from None
        if p.returncode != 0:
            raise CompilerError(f"dolfinx_pdcuf.native: compiling {_SOURCE.name} failed (exit {p.returncode}) "
                                f"with {shlex.join(cmd)}:\n{p.stderr[-2000:]}\nSet CC to a working C compiler.")
        os.replace(out, path)  # atomic: ranks or processes compiling at once each leave a whole file
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return path


_P, _I64 = ctypes.c_void_p, ctypes.c_int64
#: The argument types of each kernel of ``rows.c`` (pointers, 64-bit integers, one int flag).
_ARGTYPES = {
    "gather_rows": [_I64] + [_P] * 11 + [ctypes.c_int, _P, _I64, _I64, _I64, ctypes.c_int, _P, _P, _P, _P] + [_P] * 7,
    "galerkin_rows": [_I64, _I64] + [_P] * 6 + [_I64] + [_P] * 12 + [_I64] + [_P] * 11 + [_I64, _P],
    "stencil_fill": [_I64] + [_P] * 6 + [_I64, _P, _P],
    "pattern_ids": [_I64, _I64, _P, _P, _P, _I64, _I64, _P, _I64] + [_P] * 6,
    "triangle_split": [_I64, _P, _P, _P, _P, _P, _I64, _P, _P, _P],
    "grid_rows": [_I64, _I64, _P, _P, _P, _P],
}


@functools.cache
def _library(index_dtype: np.dtype) -> ctypes.CDLL:
    return ctypes.CDLL(str(library_path(index_dtype)))


@functools.cache
def _kernel(name: str, index_dtype: np.dtype):
    """The kernel ``name`` of ``rows.c`` for an index type, its argument types set."""
    f = getattr(_library(index_dtype), name)
    f.argtypes = _ARGTYPES[name]
    f.restype = _I64
    return f


def _ptr(a: npt.NDArray | None) -> int | None:
    return None if a is None else a.ctypes.data


def _csr(M) -> sp.csr_array:
    """M itself if it is a CSR array, else M as one: scipy's constructor copies the arrays of a CSR
    matrix that are views of less than half their buffers, as :func:`gather_rows` gives them.
    """
    return M if isinstance(M, sp.csr_array) else sp.csr_array(M)


def _csr_arrays(M: sp.csr_array, it: np.dtype) -> tuple[npt.NDArray, npt.NDArray, npt.NDArray[np.float64]]:
    """M's row pointer and columns as ``it`` and its values as double, contiguous (copies only where needed)."""
    return (np.ascontiguousarray(M.indptr, dtype=it), np.ascontiguousarray(M.indices, dtype=it),
            np.ascontiguousarray(M.data, dtype=np.float64))


def gather_rows(K: sp.csr_array, n_cols: int, rows: npt.ArrayLike | None = None,
                column_map: npt.ArrayLike | None = None, add: Sequence[sp.csr_array] = (), drop_zeros: bool = False,
                split: tuple[npt.ArrayLike, int, int] | None = None, triangles: bool = False
                ) -> sp.csr_array | tuple[sp.csr_array, ...]:
    """Rows of K through a column map, with rows added, in one pass (module notes).

    Args:
        K: The matrix (CSR, sorted rows).
        n_cols: Columns of the result (the new numbering).
        rows: The rows of K to take, in output order (default: all).
        column_map: The new column of each column of K, negative to drop it (default: the
            same); increasing on the columns it keeps.
        add: At most two matrices of rows added to the output rows (CSR, ``len(rows)`` x
            ``n_cols``, new numbering; sorted here if they are not). An entry is summed as
            ``K + (add[0] + add[1])``.
        drop_zeros: Drop K's stored zeros and sums that are exactly zero.
        split: ``(petsc, lo, hi)``: split as PETSc's MPIAIJ holds the rows of a rank owning
            ``[lo, hi)``, ``petsc`` the PETSc index of each new column.
        triangles: With ``split``, give the upper triangle of the rows of a symmetric matrix
            instead (the strict lower one is not stored: its entries are other rows' upper
            ones): output row r is the row of PETSc index ``lo + r``.

    Returns:
        The rows (``len(rows)`` x ``n_cols``, CSR, sorted); with ``split`` the diagonal block
        (``hi - lo`` local columns) and the off-diagonal one (``n_cols`` columns, PETSc
        numbers; sorted per other rank, not across ranks). With ``triangles``: the upper
        triangle in this rank's columns (the columns from the row's own PETSc index on, ``hi -
        lo`` local columns, sorted: the diagonal block of an MPISBAIJ), the upper entries in
        other ranks' columns (``n_cols`` PETSc columns, sorted per other rank: its
        off-diagonal part) and per row the sum of the absolute values of the whole row (for
        the infinity norm, which PETSc's SBAIJ computes slowly).
    """
    n_out = K.shape[0] if rows is None else len(rows)
    adds = [_csr(A) for A in add]
    lens = np.diff(K.indptr)
    sel = _selected(K, rows)
    capacity = int(lens.sum() if sel is None else lens[sel].sum()) + sum(A.nnz for A in adds)
    big = max(capacity, n_cols, K.shape[1], int(K.indptr[-1])) >= np.iinfo(np.int32).max
    it = np.dtype(np.int64 if big or K.indices.dtype == np.int64 else np.int32)
    writer = RowWriter(n_out, n_cols, capacity, split=split, triangles=triangles, index_dtype=it)
    writer.write(K, rows=sel, column_map=column_map, add=adds, drop_zeros=drop_zeros)
    return writer.result()


def _selected(K: sp.csr_array, rows: npt.ArrayLike | None) -> npt.NDArray[np.int64] | None:
    """The rows of K to read (int64, contiguous), checked to lie in K (the kernel trusts them)."""
    sel = None if rows is None else np.ascontiguousarray(rows, dtype=np.int64)
    if sel is not None and sel.size and (sel.min() < 0 or sel.max() >= K.shape[0]):
        raise ValueError(f"gather_rows: rows outside [0, {K.shape[0]})")
    return sel


class RowWriter:
    """:func:`gather_rows` in pieces: the output rows written piece after piece into arrays allocated once.

    For a matrix that is never held whole: each piece of its rows is formed, written and
    dropped (the condensation of the coupled system from K's rows in pieces). The output is
    the same as one :func:`gather_rows` over the stacked pieces. The arrays are allocated at
    ``capacity`` entries per stream and written only as far as used (the rest holds no memory).

    Args:
        n_out: The output rows (all pieces together).
        n_cols: Columns of the result.
        capacity: Room of each stream: at least the entries of every selected row plus every
            addition's (a bound; :meth:`write` refuses a piece that would not fit, :meth:`reserve`
            makes more).
        split, triangles: As in :func:`gather_rows` (the rows of ``[lo, hi)`` are all pieces').
        index_dtype: int32 or int64, the index type of the output (and of the kernel).
    """

    def __init__(self, n_out: int, n_cols: int, capacity: int, split: tuple[npt.ArrayLike, int, int] | None = None,
                 triangles: bool = False, index_dtype: npt.DTypeLike = np.int32) -> None:
        it = np.dtype(index_dtype)
        if it not in _INDEX:
            raise ValueError(f"RowWriter: index type {it}; expected int32 or int64")
        if it == np.int32 and max(capacity, n_cols) >= np.iinfo(np.int32).max:
            raise ValueError(f"RowWriter: {max(capacity, n_cols)} entries or columns exceed int32; use int64")
        if split is not None and (np.shape(split[0]) != (n_cols,) or not 0 <= int(split[1]) <= int(split[2])):
            raise ValueError(f"gather_rows: split = (petsc, lo, hi) needs petsc of {n_cols} entries and 0 <= lo <= hi")
        if triangles and (split is None or int(split[2]) - int(split[1]) != n_out):
            raise ValueError("gather_rows: triangles needs a split whose range [lo, hi) holds the output rows "
                             f"({n_out})")
        self.n_out, self.n_cols, self.capacity, self.it = int(n_out), int(n_cols), int(capacity), it
        self._row = self._nd = self._no = self._nx = 0
        self._dcnt = np.empty(n_out, dtype=np.int64)
        self._dv, self._dj = np.empty(capacity), np.empty(capacity, dtype=it)
        self._xcnt = self._xv = self._xj = self._asum = None
        self._triangles = bool(triangles)
        if split is None:
            self._petsc, self._lo, self._hi = None, 0, 0
            self._ocnt = self._ov = self._oj = None
        else:
            self._petsc, self._lo, self._hi = (np.ascontiguousarray(split[0], dtype=it), int(split[1]),
                                               int(split[2]))
            if triangles:  # the upper entries in other ranks' columns, and the sums of |a|
                self._ocnt = self._ov = self._oj = None
                self._xcnt, self._asum = np.empty(n_out, dtype=np.int64), np.empty(n_out)
                self._xv, self._xj = np.empty(capacity), np.empty(capacity, dtype=it)
            else:
                self._ocnt = np.empty(n_out, dtype=np.int64)
                self._ov, self._oj = np.empty(capacity), np.empty(capacity, dtype=it)

    @property
    def used(self) -> int:
        """The entries written so far into the fullest stream."""
        return max(self._nd, self._no, self._nx)

    def reserve(self, capacity: int) -> None:
        """Room for at least ``capacity`` entries per stream: the streams grow (what is written is copied
        into arrays of ``max(capacity, 1.5 capacity before)`` entries) if they have less.

        Raises:
            ValueError: If the room would exceed the index type of the output.
        """
        capacity = int(capacity)
        if capacity <= self.capacity:
            return
        limit = int(np.iinfo(self.it).max)
        if capacity >= limit:
            raise ValueError(f"RowWriter: {capacity} entries exceed {self.it}"
                             + ("; use int64" if self.it == np.int32 else ""))
        capacity = max(capacity, min(self.capacity + self.capacity // 2, limit - 1))
        for name, n in (("_dv", self._nd), ("_dj", self._nd), ("_ov", self._no), ("_oj", self._no),
                        ("_xv", self._nx), ("_xj", self._nx)):
            old = getattr(self, name)
            if old is not None:
                new = np.empty(capacity, dtype=old.dtype)
                new[:n] = old[:n]
                setattr(self, name, new)
        self.capacity = capacity

    def write(self, K: sp.csr_array, rows: npt.ArrayLike | None = None, column_map: npt.ArrayLike | None = None,
              add: Sequence[sp.csr_array] = (), drop_zeros: bool = False) -> None:
        """The next ``len(rows)`` output rows (arguments as :func:`gather_rows`'; ``add`` has these rows only)."""
        if not K.has_sorted_indices:
            raise ValueError("gather_rows: K's rows must be sorted (K.sort_indices())")
        if len(add) > 2:
            raise ValueError(f"gather_rows: at most two matrices of additions, got {len(add)}")
        n = K.shape[0] if rows is None else len(rows)
        sel = _selected(K, rows)
        n_cols = self.n_cols
        # the kernel trusts its indices: what could make it read or write out of bounds is checked here
        if column_map is None:
            if K.shape[1] > n_cols:
                raise ValueError(f"gather_rows: K has {K.shape[1]} columns, more than n_cols = {n_cols}; give a "
                                 "column_map")
        else:
            column_map = np.asarray(column_map)
            if column_map.shape != (K.shape[1],) or (column_map.size and column_map.max() >= n_cols):
                raise ValueError(f"gather_rows: column_map needs one entry per column of K ({K.shape[1]}), each "
                                 f"below n_cols = {n_cols}; got shape {column_map.shape}")
        if self._row + n > self.n_out:
            raise ValueError(f"RowWriter: {n} more rows past the {self.n_out} of the output ({self._row} written)")
        adds = []
        for A in add:
            A = _csr(A)
            if A.shape != (n, n_cols):
                raise ValueError(f"gather_rows: an addition has the shape {A.shape}, expected {(n, n_cols)}")
            if not A.has_sorted_indices:
                A = A.copy()
                A.sort_indices()
            adds.append(A)
        lens = np.diff(K.indptr)
        need = int(lens.sum() if sel is None else lens[sel].sum()) + sum(A.nnz for A in adds)
        if max(self._nd, self._no, self._nx) + need > self.capacity:
            raise ValueError(f"RowWriter: a piece of up to {need} entries does not fit the capacity {self.capacity} "
                             f"({max(self._nd, self._no, self._nx)} used)")
        it = self.it

        def idx(a):
            return None if a is None else np.ascontiguousarray(a, dtype=it)

        def at(a, k):  # a pointer into an output array from entry k on
            return None if a is None else a[k:]

        kp, kj, kv = _csr_arrays(K, it)
        cmap = idx(column_map)
        parts = [_csr_arrays(A, it) for A in adds]
        (ap, aj, av), (bp, bj, bv) = (parts + [(None, None, None)] * 2)[:2]
        r, nx0 = self._row, self._nx
        n_off = ctypes.c_int64(0)
        arrays = (sel, kp, kj, kv, cmap, ap, aj, av, bp, bj, bv)
        outs = (at(self._dcnt, r), at(self._dv, self._nd), at(self._dj, self._nd), at(self._ocnt, r),
                at(self._ov, self._no), at(self._oj, self._no))
        nd = _kernel("gather_rows", it)(n, *map(_ptr, arrays), int(drop_zeros), _ptr(self._petsc), self._lo,
                                        self._hi, r, int(self._triangles), _ptr(at(self._xcnt, r)),
                                        _ptr(at(self._xv, nx0)), _ptr(at(self._xj, nx0)), _ptr(at(self._asum, r)),
                                        *map(_ptr, outs), ctypes.byref(n_off))
        self._nd += int(nd)
        self._no += n_off.value
        if self._xcnt is not None:
            self._nx += int(self._xcnt[r:r + n].sum())
        self._row += n

    def result(self) -> sp.csr_array | tuple[sp.csr_array, ...]:
        """The output (as :func:`gather_rows` returns it), once every row is written."""
        if self._row != self.n_out:
            raise ValueError(f"RowWriter: {self._row} of {self.n_out} rows written")
        n_out, it, lo, hi = self.n_out, self.it, self._lo, self._hi

        def csr(cnt, v, j, m, width, ordered):
            ptr = np.zeros(n_out + 1, dtype=it)
            np.cumsum(cnt, out=ptr[1:])
            # the arrays set on an empty matrix: scipy's constructor copies a view of less than half its
            # buffer (the triangles are about half each: 0.25 s a copy on the full S2), while the rest
            # of the buffer, never written, holds no memory
            out = sp.csr_array((n_out, width))
            out.data, out.indices, out.indptr = v[:m], j[:m], ptr
            if ordered:
                out.has_sorted_indices = True
            return out

        if self._petsc is None:
            return csr(self._dcnt, self._dv, self._dj, self._nd, self.n_cols, True)
        if self._triangles:  # the other ranks' upper entries are sorted per rank: the caller's to flag or sort
            return (csr(self._dcnt, self._dv, self._dj, self._nd, hi - lo, True),
                    csr(self._xcnt, self._xv, self._xj, self._nx, self.n_cols, False), self._asum)
        # the off-diagonal block is sorted per other rank only: left for the caller to flag or sort
        return (csr(self._dcnt, self._dv, self._dj, self._nd, hi - lo, True),
                csr(self._ocnt, self._ov, self._oj, self._no, self.n_cols, False))


def galerkin_rows(R: sp.csr_array, pairs: Sequence[tuple], n_cols: int,
                  capacity: int | None = None) -> sp.csr_array:
    """``C = R (A_1 P_1 + A_2 P_2 + A_3 P_3)`` (one to three pairs), row by row of C (module notes).

    Args:
        R: The restriction (CSR, coarse rows x fine rows of the A's), usually ``P^T``.
        pairs: One to three ``(A, P)``: A (CSR, R's columns x P's rows; its rows need not be
            sorted), P (CSR, ``n_cols`` columns). The first may be ``(A, P, offset)``: A's
            column c is P's row ``c + offset`` (a rank's diagonal block in local columns). Two
            on N ranks: a rank's diagonal block with the prolongation rows of its own dofs, and
            its off-diagonal block with those of every dof. Two or three with the same P object:
            parts of a symmetric matrix (its triangles), whose rows of ``R A`` are then summed
            in one accumulator (the cost of one A); three only so.
        n_cols: Columns of C (the coarse dofs).
        capacity: The entries the output has room for at first (default: measured on 1/64
            of the rows, plus a quarter; the output grows when it is short).

    Returns:
        C (CSR, ``R.shape[0]`` x ``n_cols``, sorted rows, no stored zeros). Sums in another
        order than scipy's products, so equal to them to round-off.
    """
    if not 1 <= len(pairs) <= 3:
        raise ValueError(f"galerkin_rows: one to three (A, P) pairs, got {len(pairs)}")
    offset = int(pairs[0][2]) if len(pairs[0]) == 3 else 0
    if any(len(pair) != 2 for pair in pairs[1:]) or len(pairs[0]) not in (2, 3):
        raise ValueError("galerkin_rows: pairs are (A, P); only the first may be (A, P, offset)")
    # one P for every pair (the triangles of a symmetric A): summed in one accumulator
    shared = len(pairs) >= 2 and all(pair[1] is pairs[0][1] for pair in pairs[1:])
    if len(pairs) == 3 and not shared:
        raise ValueError("galerkin_rows: three pairs need the same P object in each")
    R = _csr(R)
    pairs = [(_csr(pair[0]), _csr(pair[1])) for pair in pairs]
    for k, (A, P) in enumerate(pairs):
        off = offset if k == 0 else 0
        if A.shape[0] != R.shape[1] or off < 0 or A.shape[1] + off > P.shape[0] or P.shape[1] != n_cols:
            raise ValueError(f"galerkin_rows: shapes R {R.shape}, A {A.shape} (column offset {off}), P {P.shape} "
                             f"and n_cols {n_cols} do not chain")
    mats = [R] + [M for pair in pairs for M in pair]
    n_rows = R.shape[0]
    big = max([n_cols] + [max(M.shape) for M in mats] + [M.nnz for M in mats]) >= np.iinfo(np.int32).max
    it = np.dtype(np.int64 if big or any(M.indices.dtype == np.int64 for M in mats) else np.int32)

    # the kernel's order: R, A1, P1, A2, P2, A3 (the third pair's P is P1: not passed)
    arrays = ([a for M in mats for a in _csr_arrays(M, it)] + [None] * (3 * (7 - len(mats))))[:18]
    if shared:  # the same arrays: the kernel tells a shared P by its pointers
        arrays[12:15] = arrays[6:9]
    work = []  # per P: the accumulator over its rows, their marks and the list of touched rows
    for _, P in pairs[:1] if shared else pairs:
        work += [np.empty(P.shape[0]), np.zeros(P.shape[0], dtype=np.uint8), np.empty(P.shape[0], dtype=it)]
    work += [None] * (6 - len(work))
    acc = np.empty(n_cols)
    bits = np.zeros((n_cols + 63) // 64, dtype=np.uint64)
    cnt = np.empty(n_rows, dtype=np.int64)
    f = _kernel("galerkin_rows", it)

    def rows(a: int, b: int, v: npt.NDArray, j: npt.NDArray, room: int) -> tuple[int, int]:
        """Rows [a, b) into v, j (room entries): the first row not written and the entries written."""
        n_out = ctypes.c_int64(0)
        done = f(a, b, *map(_ptr, arrays[:6]), offset, *map(_ptr, arrays[6:]), n_cols, *map(_ptr, work), _ptr(acc),
                 _ptr(bits), _ptr(cnt[a:]), _ptr(v), _ptr(j), room, ctypes.byref(n_out))
        return int(done), n_out.value

    if capacity is None:
        # the output's size is not known before the pass: measured on 16 blocks of rows spread over
        # R (1/64 of them), with a quarter more room; the output grows if that is short
        block = max(1, n_rows // 1024)
        starts = np.unique(np.linspace(0, max(n_rows - block, 0), 16).astype(np.int64))
        room = n_cols + min(block * n_cols, 1 << 22)  # the kernel stops a block early if it is short
        sv, sj = np.empty(room), np.empty(room, dtype=it)
        sampled = rows_seen = 0
        for a in map(int, starts):
            b, m = rows(a, min(a + block, n_rows), sv, sj, room)
            sampled, rows_seen = sampled + m, rows_seen + b - a
        del sv, sj
        capacity = int(1.25 * sampled / max(rows_seen, 1) * n_rows) + 2 * n_cols
    cap = max(int(capacity), 0)
    ov, oj = np.empty(cap), np.empty(cap, dtype=it)
    r = n = 0
    while r < n_rows:
        r_next, m = rows(r, n_rows, ov[n:], oj[n:], cap - n)
        n += m
        if r_next < n_rows:  # out of room: grow and go on
            cap = max(cap + cap // 2, n + 2 * n_cols)
            grown_v, grown_j = np.empty(cap), np.empty(cap, dtype=it)
            grown_v[:n], grown_j[:n] = ov[:n], oj[:n]
            ov, oj = grown_v, grown_j
        r = r_next
    ptr = np.zeros(n_rows + 1, dtype=it if n < np.iinfo(np.int32).max else np.int64)
    np.cumsum(cnt, out=ptr[1:])
    C = sp.csr_array((ov[:n], oj[:n], ptr), shape=(n_rows, n_cols))
    C.has_sorted_indices = True
    return C


def product_rows(A: sp.csr_array, P: sp.csr_array) -> sp.csr_array:
    """``A P`` with sorted rows and no stored zeros (:func:`galerkin_rows` with ``R = I``).

    Every entry is summed in the order of A's row, as in scipy's product, so the values are
    the same; on the condensation's ``T1`` of the full S2 (6.1 M entries) it took 0.17 -
    0.28 s against 0.29 - 0.38 s for scipy's product and the sort of its rows.
    """
    A = _csr(A)
    return galerkin_rows(sp.eye_array(A.shape[0], format="csr", dtype=np.float64), [(A, P)], P.shape[1])


def triangle_split(C: sp.csr_array, key: npt.ArrayLike, pos: npt.ArrayLike | None = None,
                   n_t: int | None = None) -> sp.csr_array:
    """The halves of C that the upper triangle of ``C + C^T`` reads, in one compiled pass (module notes).

    C keeps, in place, its entries (r, c) with ``key[c] >= key[r]`` (its upper half in the order
    ``key``, the diagonal included); the entries with ``key[c] <= key[r]`` are returned
    transposed (the diagonal once more): ``T[pos[c], r] = C[r, c]``. The upper triangle of
    ``C + C^T`` (in the order ``key``) is then the upper triangle of C's rows merged with T's:
    what the Galerkin product of a symmetric operator held as its upper triangle needs
    (:meth:`~dolfinx_pdcuf.coupling.system.CoupledSystem.galerkin`), without the transpose of
    all of C nor the entries of the strict lower triangle.

    Args:
        C: Square CSR matrix (n x n; rows sorted or not), changed in place: its arrays are
            compacted and its row pointer rewritten (no new arrays for it).
        key: The order of the rows and columns (n,), e.g. their PETSc indices.
        pos: The row of T of each column (n,), distinct (default: the column).
        n_t: The rows of T (default n; with ``pos``, at least ``pos.max() + 1``).

    Returns:
        T (``n_t`` x n, CSR, sorted rows: each lists C's rows in increasing order).

    Raises:
        ValueError: If C is not square or not canonical from 0, or key, pos do not fit it.
    """
    n = C.shape[0]
    if C.shape[1] != n or (n and int(C.indptr[0]) != 0):
        raise ValueError(f"triangle_split: C of shape {C.shape} (row pointer from {int(C.indptr[0])}); expected a "
                         "square CSR matrix whose row pointer starts at 0")
    it = np.dtype(np.int64 if C.indices.dtype == np.int64 or C.indptr.dtype == np.int64 else np.int32)
    key = np.ascontiguousarray(key, dtype=it)
    if key.shape != (n,):
        raise ValueError(f"triangle_split: key of shape {key.shape}; expected ({n},)")
    if pos is not None:
        pos = np.ascontiguousarray(pos, dtype=it)
        if pos.shape != (n,) or (n and pos.min() < 0):
            raise ValueError(f"triangle_split: pos of shape {pos.shape}; expected ({n},) non-negative rows of T")
    n_t = n if n_t is None else int(n_t)
    if pos is not None and n and pos.max() >= n_t:
        raise ValueError(f"triangle_split: pos up to {int(pos.max())} for {n_t} rows of T")
    if C.indptr.dtype != it or C.indices.dtype != it or not (C.indptr.flags.c_contiguous and
                                                             C.indices.flags.c_contiguous):
        C.indptr, C.indices = np.ascontiguousarray(C.indptr, dtype=it), np.ascontiguousarray(C.indices, dtype=it)
    if C.data.dtype != np.float64 or not C.data.flags.c_contiguous:
        C.data = np.ascontiguousarray(C.data, dtype=np.float64)
    cp, cj, cv = C.indptr, C.indices, C.data
    # room for T: at most all of C's entries (those with key[c] <= key[r], counted by the kernel);
    # only the pages written are touched
    tp = np.zeros(n_t + 1, dtype=it)
    m = int(cp[-1] - cp[0])
    tj = np.empty(m, dtype=it)
    tv = np.empty(m)
    kept = int(_kernel("triangle_split", it)(n, *map(_ptr, (cp, cj, cv, key, pos)), n_t, _ptr(tp), _ptr(tj), _ptr(tv)))
    C.data, C.indices = cv[:kept], cj[:kept]  # compaction keeps each row's order
    nt = int(tp[-1])
    T = sp.csr_array((n_t, n), dtype=np.float64)
    T.data, T.indices, T.indptr = tv[:nt], tj[:nt], tp
    T.has_sorted_indices = True
    return T


def stencil_fill(tid: npt.NDArray[np.int64], part: npt.NDArray[np.int32], start: npt.NDArray[np.int64],
                 template_offsets: npt.NDArray[np.int64], template_values: npt.NDArray[np.float64],
                 template_columns: npt.NDArray[np.int32], data: npt.NDArray[np.float64], indices: npt.NDArray,
                 col_offset: int = 0) -> int:
    """Write the rows of the particles that copy a row template into ``data`` and ``indices``, in place.

    The template path of :meth:`~dolfinx_pdcuf.peridynamics.stiffness.StencilRows.fill` in one
    pass: particle s (``tid[s] >= 0``) gets template ``tid[s]``'s values and its relative
    columns plus ``3 part[s] + col_offset`` at its entries ``start[3 s] : start[3 s + 3]``; the
    other particles' entries are left as they are.

    Args:
        tid: The template of each particle (n,), negative for none.
        part: The particle index of each (n,).
        start: The scalar rows' pointer (3 n + 1,).
        template_offsets: Each template's first entry in the two arrays below (n_templates + 1,).
        template_values: The templates' values, concatenated.
        template_columns: Their columns relative to the particle (``3 (j - i) + d``), concatenated.
        data: The output values (``start[-1]`` entries at least).
        indices: The output columns (as many; int32 or int64).
        col_offset: Added to every column.

    Returns:
        The entries written.

    Raises:
        ValueError: If the arrays do not fit together (what the kernel would read or write out of bounds).
    """
    n = int(tid.shape[0])
    it = np.dtype(indices.dtype)
    if it not in _INDEX:
        raise ValueError(f"stencil_fill: indices of type {it}; expected int32 or int64")
    arrays = [np.ascontiguousarray(tid, dtype=np.int64), np.ascontiguousarray(part, dtype=np.int32),
              np.ascontiguousarray(start, dtype=np.int64), np.ascontiguousarray(template_offsets, dtype=np.int64),
              np.ascontiguousarray(template_values, dtype=np.float64),
              np.ascontiguousarray(template_columns, dtype=np.int32)]
    tid, part, start, toff, tv, tj = arrays
    n_t = toff.size - 1
    if part.shape != (n,) or start.shape != (3 * n + 1,) or n_t < 0 or (tid.size and tid.max() >= n_t):
        raise ValueError(f"stencil_fill: {n} particles need part ({n},), start ({3 * n + 1},) and template ids below "
                         f"{n_t}; got {part.shape}, {start.shape}")
    if toff.size and (toff[0] < 0 or toff[-1] > min(tv.size, tj.size)):
        raise ValueError("stencil_fill: template offsets past the template arrays")
    used = np.flatnonzero(tid >= 0)
    if used.size and not np.array_equal(start[3 * used + 3] - start[3 * used], np.diff(toff)[tid[used]]):
        raise ValueError("stencil_fill: a particle's rows are not as long as its template")
    if data.shape[0] < start[-1] or indices.shape[0] < start[-1] or not (data.flags.c_contiguous
                                                                        and indices.flags.c_contiguous):
        raise ValueError(f"stencil_fill: data and indices need {int(start[-1])} contiguous entries")
    if data.dtype != np.float64:
        raise ValueError(f"stencil_fill: data of type {data.dtype}; expected float64")
    return int(_kernel("stencil_fill", it)(n, *map(_ptr, arrays), int(col_offset), _ptr(data), _ptr(indices)))


def pattern_ids(tbl: npt.NDArray, rows: npt.NDArray, mark: npt.NDArray | None, zero: int, mult: npt.NDArray,
                keys: npt.NDArray, key_ids: npt.NDArray, patterns: npt.NDArray, with_keys: bool = False
                ) -> npt.NDArray[np.int64] | tuple[npt.NDArray[np.int64], npt.NDArray[np.int32]]:
    """The known template of each row's neighbour pattern, -1 where there is none, in one compiled pass.

    A row's pattern is, per offset, ``tbl - row`` where the bond is kept and ``INT32_MIN`` where
    not; an entry is kept where the table holds a neighbour that is not in the row particle's
    dropped set (``mark``, as :class:`~dolfinx_pdcuf.peridynamics.stiffness.StencilRows` labels
    the sets; the offset ``zero``, the particle itself, always kept). Its hash is
    ``pattern @ mult`` in int32 (wrapping); the hash is looked up among ``keys`` and the pattern
    then compared in full with its template's, without forming the kept mask or the patterns.

    Args:
        tbl: The table rows (R, n_off), int32.
        rows: Their particles (R,).
        mark: The dropped set of every particle (-1: none; at least ``tbl.max() + 1`` long), or None.
        zero: The offset of the particle itself.
        mult: The hash multipliers (n_off,).
        keys: The hashes of the known patterns, sorted and distinct.
        key_ids: The template of each of them.
        patterns: The templates' patterns (templates, n_off).
        with_keys: Also return the hash of every row.

    Returns:
        The template of each row (int64), -1 where the hash is unknown or the pattern differs;
        with ``with_keys`` also the rows' hashes (int32).
    """
    tbl = np.ascontiguousarray(tbl, dtype=np.int32)
    rows = np.ascontiguousarray(rows, dtype=np.int32)
    mult = np.ascontiguousarray(mult, dtype=np.int32)
    keys = np.ascontiguousarray(keys, dtype=np.int32)
    key_ids = np.ascontiguousarray(key_ids, dtype=np.int64)
    patterns = np.ascontiguousarray(patterns, dtype=np.int32)
    n, n_off = tbl.shape if tbl.ndim == 2 else (0, -1)
    if (n_off < 0 or rows.shape != (n,) or mult.shape != (n_off,) or keys.shape != key_ids.shape
            or not 0 <= zero < n_off or patterns.ndim != 2 or patterns.shape[1] != n_off
            or (key_ids.size and (key_ids.min() < 0 or key_ids.max() >= patterns.shape[0]))):
        raise ValueError(f"pattern_ids: table rows {tbl.shape}, particles {rows.shape}, multipliers {mult.shape}, "
                         f"keys {keys.shape} / {key_ids.shape}, patterns {patterns.shape} and zero {zero} do not "
                         "fit together")
    mark = None if mark is None else np.ascontiguousarray(mark, dtype=np.int32)
    ids = np.empty(n, dtype=np.int64)
    hashes = np.empty(n, dtype=np.int32) if with_keys else None
    missed = _kernel("pattern_ids", np.dtype(np.int32))(
        n, n_off, *map(_ptr, (tbl, rows, mark)), 0 if mark is None else mark.size, int(zero), _ptr(mult), keys.size,
        *map(_ptr, (keys, key_ids, patterns, np.empty(n_off, dtype=np.int32), ids, hashes)))
    if missed < 0:
        raise ValueError(f"pattern_ids: {mark.size} set labels do not cover the particles of the rows and their "
                         "neighbours")
    return (ids, hashes) if with_keys else ids


def grid_rows(index_map: npt.NDArray[np.int32], lin: npt.NDArray[np.int64], shifts: npt.NDArray[np.int64]
              ) -> npt.NDArray[np.int32]:
    """Rows ``index_map[lin[r] + shifts[k]]`` (len(lin), len(shifts)) of a neighbour table, in one compiled pass.

    Args:
        index_map: The padded grid's particle index at every linear grid index (-1: none), int32.
        lin: The linear grid index of each row's particle.
        shifts: The linear shift of each stencil offset.

    Raises:
        ValueError: If some ``lin + shift`` falls outside the map (nothing is read there).
    """
    index_map = np.ascontiguousarray(index_map, dtype=np.int32)
    lin = np.ascontiguousarray(lin, dtype=np.int64)
    shifts = np.ascontiguousarray(shifts, dtype=np.int64)
    out = np.empty((lin.size, shifts.size), dtype=np.int32)
    if lin.size and shifts.size:
        lo, hi = int(lin.min()) + int(shifts.min()), int(lin.max()) + int(shifts.max())
        if lo < 0 or hi >= index_map.size:
            raise ValueError(f"grid_rows: grid indices {lo} .. {hi} outside the index map of {index_map.size}")
        _kernel("grid_rows", np.dtype(np.int32))(lin.size, shifts.size, *map(_ptr, (lin, shifts, index_map, out)))
    return out


@functools.cache
def _petsc_functions():
    """PETSc's ``MatCreateSeqSBAIJWithArrays`` and ``MatDestroy``, and petsc4py's ``PyPetscMat_New``."""
    from mpi4py import MPI
    from petsc4py import PETSc

    lib = ctypes.CDLL(PETSc.__file__)  # its symbol lookup reaches libpetsc, which it links
    pint = ctypes.c_int32 if np.dtype(PETSc.IntType) == np.int32 else ctypes.c_int64
    comm_t = ctypes.c_int if MPI._sizeof(MPI.Comm) == ctypes.sizeof(ctypes.c_int) else ctypes.c_void_p
    create = lib.MatCreateSeqSBAIJWithArrays
    create.argtypes = [comm_t, pint, pint, pint, _P, _P, _P, ctypes.POINTER(_P)]
    create.restype = ctypes.c_int
    destroy = lib.MatDestroy
    destroy.argtypes = [ctypes.POINTER(_P)]
    destroy.restype = ctypes.c_int
    get = ctypes.pythonapi.PyCapsule_GetPointer
    get.argtypes, get.restype = [ctypes.py_object, ctypes.c_char_p], _P
    name = b"PyObject *(Mat)"
    new = ctypes.PYFUNCTYPE(ctypes.py_object, _P)(get(PETSc.__pyx_capi__["PyPetscMat_New"], name))
    return create, destroy, new, MPI._handleof(MPI.COMM_SELF)


def seq_sbaij(upper: sp.csr_array):
    """A sequential PETSc SBAIJ matrix (block size 1) on the arrays of ``upper``, not copied.

    Args:
        upper: The upper triangle of a symmetric matrix (CSR, square, sorted rows, the
            diagonal included). Its arrays are converted to PETSc's index type if they are
            not of it (a copy of those only).

    Returns:
        The assembled ``petsc4py`` Mat (the caller owns it). It keeps the arrays it works on
        alive; do not modify ``upper`` while it lives.

    Raises:
        ValueError: If ``upper`` is not square, has unsorted rows or an entry below the diagonal,
            or PETSc's scalars are not real doubles.
        RuntimeError: If PETSc refuses the arrays (its error code).
    """
    from petsc4py import PETSc

    if np.dtype(PETSc.ScalarType) != np.float64:
        raise ValueError(f"seq_sbaij: PETSc's scalars are {np.dtype(PETSc.ScalarType)}; it needs a real, double "
                         "precision PETSc (the dolfinx-solver-real build)")
    U = _csr(upper)
    n = U.shape[0]
    if U.shape[0] != U.shape[1]:
        raise ValueError(f"seq_sbaij: the matrix is {U.shape}, not square")
    if not U.has_sorted_indices:
        raise ValueError("seq_sbaij: the rows must be sorted")
    it = np.dtype(PETSc.IntType)
    ip, ij, iv = _csr_arrays(U, it)
    first = np.flatnonzero(np.diff(ip))  # rows sorted: their first entries tell
    if np.any(ij[ip[first]] < first):
        raise ValueError("seq_sbaij: an entry below the diagonal; give the upper triangle only")
    create, destroy, new, comm = _petsc_functions()
    handle = _P()
    err = create(comm, 1, n, n, ip.ctypes.data, ij.ctypes.data, iv.ctypes.data, ctypes.byref(handle))
    if err:
        raise RuntimeError(f"seq_sbaij: MatCreateSeqSBAIJWithArrays failed with PETSc error {err}")
    M = new(handle)  # petsc4py takes a reference of its own
    destroy(ctypes.byref(handle))
    M.setAttr("__csr__", (ip, ij, iv))  # PETSc works on these arrays: kept alive as long as M
    return M
