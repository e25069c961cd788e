"""The linearised bond-based stiffness K^PD as a block-sparse matrix with 3x3 blocks.

Equilibrium of particle i (docs/method/peridynamics.md, linearised PMB of Silling & Askari 2005):

    sum_j C(xi_ij) (u_j - u_i) V_i V_j w_ij G_ij + b_i V_i = 0,   C(xi) = c xi xi^T / |xi|^3,

i.e. ``K U = F`` with off-diagonal blocks ``K_ij = -c w_ij G_ij V_i V_j xi xi^T / |xi|^3`` and
diagonal blocks ``K_ii = -sum_j K_ij`` (so that rigid translations are in the null space
exactly, and rotations to round-off). Here w is the lattice-level factor of the offset
(:func:`.corrections.offset_weights`) and G the surface-correction factor of the bond.

Assembly from the grid stencil: on a uniform grid the off-diagonal block of every bond with
offset o is the same constant 3x3 matrix (times G), so the block-CSR arrays are gathered
straight from the neighbour table (whose valid entries are already sorted per row): no COO
list, no sort, no duplicate summation. Memory: the final matrix (9 values + one int32 index
per block) plus one int16/int32 per block of temporaries.

:func:`assemble_csr_rows` writes the scalar CSR matrix (what the coupled system and PETSc AIJ
take) of any subset of particle rows the same way, without the BSR matrix and its conversion,
with the bonds among a set of particles (the tied ones) left out. :class:`StencilRows` is the
same in two steps (plan, then fill arrays the caller gives), so that the coupled model's K is
written in place, every block into its slice.

The block's own PETSc objects are serial (``MPI.COMM_SELF``); :func:`assemble_csr_rows` gives
any subset of rows, what one rank of the distributed coupled system assembles.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt
import scipy.sparse as sp
from mpi4py import MPI
from petsc4py import PETSc

from dolfinx_pdcuf.errors import InputError
from dolfinx_pdcuf.native import pattern_ids, stencil_fill
from dolfinx_pdcuf.peridynamics.bonds import Neighbours, bond_entries
from dolfinx_pdcuf.peridynamics.corrections import bond_factors
from dolfinx_pdcuf.peridynamics.material import DEFAULT_PD_MATERIAL, PDMaterial, make_pd_material

_CHUNK = 1 << 15
_CSR_ENTRIES = 1 << 19  # scalar entries per chunk of rows in assemble_csr_rows (temporaries ~ 6 MB)
_INDEX_MAX = int(np.iinfo(np.int32).max)  # largest int32 index (CSR indptr and columns)
_PATTERN_CHUNK = 1 << 12  # rows per chunk of the pattern lookup (temporaries ~ 12 bytes per table entry)
_MAX_TEMPLATES = 1024  # neighbour patterns kept as row templates by assemble_csr_rows (~13 kB each at m = 3)
_MISSING = np.iinfo(np.int32).min  # marks a missing or dropped neighbour in a template key


def stencil_blocks(
    offsets: npt.NDArray[np.int64],
    weights: npt.NDArray[np.float64],
    E: float,
    m: float,
    dx: float,
    material: PDMaterial | str = DEFAULT_PD_MATERIAL,
) -> npt.NDArray[np.float64]:
    """Bond stiffness of every offset (positive semidefinite): the material's pair kernel.

    Bond-based PMB (the default): ``c w V^2 xi xi^T / |xi|^3``, in grid units (xi = o dx,
    V = dx^3, c = 12 E / (pi m^4 dx^4)) ``12 E dx w / (pi m^4) o o^T / |o|^3``
    (:meth:`.material.PDMaterial.pair_blocks`).

    Args:
        offsets: Stencil offsets (n, 3).
        weights: Lattice-level bond factors (0 for the zero offset).
        E: Young's modulus.
        m: Horizon in grid spacings.
        dx: Grid spacing.
        material: The PD material (instance or registered name).

    Returns:
        Blocks (n, 3, 3); the zero-offset block is 0.
    """
    return make_pd_material(material).pair_blocks(offsets, weights, E, m, dx)


def assemble_bsr(
    nbrs: Neighbours,
    blocks: npt.NDArray[np.float64],
    surface_method: str = "none",
    surface: npt.NDArray[np.float64] | None = None,
) -> sp.bsr_matrix:
    """Assemble K^PD as a scipy BSR matrix with 3x3 blocks from the stencil.

    Args:
        nbrs: Neighbour table (rows sorted, diagonal included).
        blocks: Bond stiffness per offset (n_off, 3, 3), from :func:`stencil_blocks`.
        surface_method: ``"none"``, ``"volume"`` or ``"energy"``.
        surface: Particle surface factors from :func:`.corrections.surface_factors`.

    Returns:
        The symmetric positive semidefinite stiffness (3N x 3N, interleaved dofs 3 i + c).
    """
    table = nbrs.rows(slice(None))  # the whole table, for this call only
    n, n_off = table.shape
    present = table >= 0  # includes the diagonal entry (zero offset)
    counts = present.sum(axis=1)
    indptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(counts, out=indptr[1:])
    if indptr[-1] >= np.iinfo(np.int32).max:
        raise InputError(f"assemble_bsr: {indptr[-1]} blocks exceed the int32 index range.")
    indptr = indptr.astype(np.int32)
    indices = table[present]
    oidx = np.broadcast_to(np.arange(n_off, dtype=np.int16 if n_off < 32000 else np.int32), (n, n_off))[present]
    neg = -blocks.reshape(n_off, 9)
    data = np.take(neg, oidx, axis=0)  # off-diagonal blocks; zero at the diagonal position
    del oidx
    diag = np.empty((n, 9))
    bond = present.copy()
    bond[:, nbrs.zero] = False
    pos9 = blocks.reshape(n_off, 9)
    for s in range(0, n, _CHUNK):  # chunks of rows, vectorised inside
        rows = slice(s, min(s + _CHUNK, n))
        G = bond_factors(surface_method, surface, nbrs, rows)
        if G is None:
            diag[rows] = bond[rows].astype(np.float64) @ pos9
        else:
            G = np.where(bond[rows], G, 0.0)
            diag[rows] = G @ pos9
            lo, hi = indptr[rows.start], indptr[rows.stop]
            data[lo:hi] *= G[present[rows]][:, None]
    dpos = indptr[:-1] + present[:, : nbrs.zero].sum(axis=1)
    data[dpos] = diag
    return sp.bsr_matrix((data.reshape(-1, 3, 3), indices, indptr), shape=(3 * n, 3 * n), copy=False)


def _row_selection(rows: npt.ArrayLike | None, n: int) -> npt.NDArray[np.int64] | None:
    """Check a subset of particle rows (1-D integers, strictly increasing, in [0, n)); None = all."""
    if rows is None:
        return None
    sel = np.asarray(rows)
    if sel.ndim != 1 or (sel.size and not np.issubdtype(sel.dtype, np.integer)):
        raise InputError(f"assemble_csr_rows: rows must be a 1-D array of integer particle indices, got shape "
                         f"{sel.shape} and dtype {sel.dtype}; pass e.g. np.arange(lo, hi) or None for all rows.")
    sel = sel.astype(np.int64, copy=False)
    if sel.size and np.any(np.diff(sel) <= 0):
        raise InputError("assemble_csr_rows: rows must be strictly increasing particle indices; sort them and "
                         "drop duplicates (np.unique).")
    if sel.size and (sel[0] < 0 or sel[-1] >= n):
        raise InputError(f"assemble_csr_rows: rows from {sel[0]} to {sel[-1]} fall outside the {n} particles "
                         f"[0, {n}) of the neighbour table.")
    return sel


class _RowTemplates:
    """The 3 scalar rows of K^PD (no surface factors) of every neighbour pattern met, for :func:`assemble_csr_rows`.

    A pattern is a particle's row of the neighbour table relative to the particle: the kept
    offsets and ``j - i``. Its template holds the values of the 3 rows (the diagonal block
    ``sum_k B_k`` over its kept bonds included) and their column indices ``3 (j - i) + d``.
    The entries that are zero in the block of their offset are left out (:func:`_stored_entries`).
    Patterns are looked up by a hash of the relative row and then compared in full; at most
    ``_MAX_TEMPLATES`` are kept. :meth:`ids` gives -1 for a row it cannot serve (too many
    patterns, or a hash collision); a chunk with such a row is assembled on the full stencil.
    """

    def __init__(self, blocks: npt.NDArray[np.float64], zero: int, stored: npt.NDArray[np.bool_]) -> None:
        n_off = blocks.shape[0]
        self.neg = -blocks.transpose(1, 0, 2)  # (row c, offset k, column d) = -B_k[c, d]
        self.stored = stored.transpose(1, 0, 2)  # (c, k, d) as neg; stored: _stored_entries (k, c, d)
        self.pos9 = blocks.reshape(n_off, 9)
        self.zero = zero
        self.mult = _hash_multipliers(n_off)
        self._keys = np.zeros(0, dtype=np.int32)  # the patterns' keys, sorted, and their templates
        self._key_ids = np.zeros(0, dtype=np.int64)
        self.n = 0  # templates
        # the templates' values and relative columns, one array per batch formed together (flat() joins them)
        self._values: list[npt.NDArray[np.float64]] = []
        self._columns: list[npt.NDArray[np.int32]] = []
        self._lens: list[npt.NDArray[np.int64]] = []
        self.rel = np.zeros((0, n_off), dtype=np.int32)  # the templates' patterns
        self.row_counts = np.zeros((0, 3), dtype=np.int64)  # stored entries of each of a template's 3 rows
        self._flat: tuple[npt.NDArray[np.int64], npt.NDArray[np.float64], npt.NDArray[np.int32]] | None = None

    def ids(self, tbl: npt.NDArray[np.int32], mark: npt.NDArray[np.int32] | None,
            i32: npt.NDArray[np.int32]) -> npt.NDArray[np.int64]:
        """Template of every row of a chunk (particles ``i32``), new patterns added; -1 for a row it cannot serve.

        One compiled pass (:func:`~dolfinx_pdcuf.native.pattern_ids`) hashes every row's pattern, with the
        kept mask formed on the fly from the dropped sets ``mark`` (as :class:`StencilRows` labels them),
        looks the hash up among the known templates and compares the pattern in full. Then each new hash's
        first row (in row order, while there is room) gives a template, and the rows it did not serve are
        passed again; a hash collision stays -1.
        """
        args = (self.zero, self.mult)
        out, keys = pattern_ids(tbl, i32, mark, *args, self._keys, self._key_ids, self.rel, with_keys=True)
        miss = np.flatnonzero(out < 0)
        unknown = miss[self._find(keys[miss]) < 0]  # the others are collisions
        if unknown.size:
            new, at = np.unique(keys[unknown], return_index=True)
            order = np.argsort(at, kind="stable")[: max(0, _MAX_TEMPLATES - self.n)]
            if order.size:
                rows = unknown[at[order]]
                keep = _kept_mask(tbl[rows], i32[rows], mark, self.zero)
                rel = np.where(keep, tbl[rows] - i32[rows, None], _MISSING)  # their patterns
                self._add_many(new[order], rel, keep)
                out[miss] = pattern_ids(tbl[miss], i32[miss], mark, *args, self._keys, self._key_ids, self.rel)
        return out

    def _find(self, keys: npt.NDArray[np.int32]) -> npt.NDArray[np.int64]:
        """The template of each key (-1 for none), vectorised: the sorted keys searched, not the dict per row."""
        out = np.full(keys.size, -1, dtype=np.int64)
        if self._keys.size:
            pos = np.minimum(np.searchsorted(self._keys, keys), self._keys.size - 1)
            hit = self._keys[pos] == keys
            out[hit] = self._key_ids[pos[hit]]
        return out

    def flat(self) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.float64], npt.NDArray[np.int32]]:
        """The templates concatenated: each one's first entry, the values, the relative columns."""
        if self._flat is None or self._flat[0].size != self.n + 1:
            offsets = np.zeros(self.n + 1, dtype=np.int64)
            if self.n:
                np.cumsum(np.concatenate(self._lens), out=offsets[1:])
            self._flat = (offsets, np.concatenate([np.zeros(0)] + self._values),
                          np.concatenate([np.zeros(0, dtype=np.int32)] + self._columns).astype(np.int32))
        return self._flat

    def _add_many(self, keys: npt.NDArray[np.int32], rel: npt.NDArray[np.int32], keep: npt.NDArray[np.bool_]) -> None:
        """Templates of new patterns (one per key; rel, keep: their rows (R, n_off)), formed together.

        Per pattern the 3 rows on the full stencil ``-B_k`` with the diagonal block ``sum_k B_k``
        over the kept bonds (summed in the order of the offsets, adding exact zeros for the
        others), then the stored entries of the kept offsets in (row, offset, column) order.
        """
        n_off = self.pos9.shape[0]
        r_new = len(keys)
        bond = keep.copy()
        bond[:, self.zero] = False
        diag = (self.pos9[None, :, :] * bond[:, :, None]).sum(axis=1)  # (R, 9)
        full = np.broadcast_to(self.neg, (r_new, 3, n_off, 3)).copy()
        full[:, :, self.zero, :] = diag.reshape(r_new, 3, 3)
        sel = keep[:, None, :, None] & self.stored[None]  # (R, 3 rows, n_off, 3 columns)
        col = np.broadcast_to((3 * rel[:, :, None] + np.arange(3, dtype=np.int32))[:, None], sel.shape)
        counts = sel.reshape(r_new, 3, -1).sum(axis=2)
        base = self.n
        self._values.append(full[sel])  # per template (R), its 3 rows' stored entries in order
        self._columns.append(col[sel])
        self._lens.append(counts.sum(axis=1).astype(np.int64))
        self.row_counts = np.concatenate([self.row_counts, counts.astype(np.int64)])
        self.rel = np.concatenate([self.rel, np.asarray(rel, dtype=np.int32)])
        self.n += r_new
        known = np.concatenate([self._keys, np.asarray(keys, dtype=np.int32)])
        ids = np.concatenate([self._key_ids, base + np.arange(r_new, dtype=np.int64)])
        order = np.argsort(known, kind="stable")
        self._keys, self._key_ids = known[order], ids[order]


@functools.cache
def _hash_multipliers(n_off: int) -> npt.NDArray[np.int32]:
    """The odd multipliers of the pattern hash of a stencil of ``n_off`` offsets (fixed; read-only, shared)."""
    mult = np.random.default_rng(12345).integers(1, 2**31 - 1, n_off, dtype=np.int32) | 1
    mult.flags.writeable = False
    return mult


def _kept_mask(tbl: npt.NDArray[np.int32], particles: slice | npt.NDArray[np.integer],
               mark: npt.NDArray[np.int32] | None, zero: int) -> npt.NDArray[np.bool_]:
    """Which entries of the table rows ``tbl`` (of ``particles``) are bonds kept: a neighbour, not in the row
    particle's dropped set (``mark``, :func:`_dropped_labels`; the particle itself, at ``zero``, always kept).
    """
    keep = tbl >= 0
    if mark is not None:
        li = mark[particles]
        mi = np.flatnonzero(li >= 0)  # rows of dropped particles: lose their bonds within their set
        if mi.size:
            cut = mark[tbl[mi]] == li[mi, None]
            cut[:, zero] = False
            keep[mi] &= ~cut
    return keep


def _stored_entries(blocks: npt.NDArray[np.float64], zero: int) -> npt.NDArray[np.bool_]:
    """Which entries of a bond's 3x3 block K^PD stores, per offset (n_off, 3, 3).

    An entry that is zero in the offset's block B_k is zero in every bond of the offset (the
    surface factors scale a bond's block): it is not stored. Such structural zeros are the
    off-axis entries of the bonds along a grid axis or in a grid plane, a third of the
    entries of K^PD at m = 3. The diagonal block (at ``zero``) is stored whole.
    """
    stored = np.asarray(blocks) != 0.0
    stored[zero] = True
    return stored


def _dropped_labels(dropped: npt.ArrayLike | Sequence[npt.ArrayLike] | None, n: int) -> npt.NDArray[np.int32] | None:
    """Set label of every particle (-1: none; length n + 1, the last -1) from one or several disjoint sets."""
    if dropped is None:
        return None
    sets = isinstance(dropped, (list, tuple)) and dropped and all(isinstance(d, (np.ndarray, list, tuple))
                                                                   for d in dropped)
    if sets:
        groups = [np.asarray(d) for d in dropped]
    else:
        groups = [np.asarray(dropped)]
    lab = np.full(n + 1, -1, dtype=np.int32)
    for k, d in enumerate(groups):
        if d.size and (d.ndim != 1 or not np.issubdtype(d.dtype, np.integer) or d.min() < 0 or d.max() >= n):
            raise InputError(f"assemble_csr_rows: dropped must be a 1-D array of particle indices in [0, {n}) (or a "
                             f"list of such arrays), got shape {d.shape}, dtype {d.dtype}.")
        if d.size and (lab[d] >= 0).any():
            raise InputError("assemble_csr_rows: the dropped sets overlap; give disjoint sets (or remove the bonds "
                             "of overlapping sets one set at a time with remove_bonds_among).")
        lab[d] = k
    return lab if (lab >= 0).any() else None


def assemble_csr_rows(
    nbrs: Neighbours,
    blocks: npt.NDArray[np.float64],
    rows: npt.ArrayLike | None = None,
    surface_method: str = "none",
    surface: npt.NDArray[np.float64] | None = None,
    dropped: npt.ArrayLike | Sequence[npt.ArrayLike] | None = None,
) -> sp.csr_array:
    """The scalar-CSR rows of K^PD of a subset of particles, written straight from the stencil.

    Equal (to round-off) to
    ``sp.csr_array(remove_bonds_among(assemble_bsr(nbrs, blocks, surface_method, surface), dropped))``
    restricted to the dof rows ``3 i + c`` of the particles ``i`` in ``rows``, without its
    structural zeros (the entries that are zero in the block of their offset, a third of the
    matrix at m = 3; the diagonal blocks are stored whole), and without the BSR matrix, the
    conversion, a COO list or a sort: for particle i the three scalar rows ``3 i + c`` hold the
    columns ``3 j + d`` of every kept neighbour j in the (sorted) order of the neighbour table,
    so the CSR arrays are filled chunk by chunk of rows from the table and ``blocks``
    (vectorised inside a chunk). The bonds between two particles of ``dropped``
    are not stored at all, and the diagonal blocks ``K_ii = sum_j G_ij B_ij`` run over the kept
    bonds only.

    Without surface factors the 3 rows of a particle depend only on its neighbour pattern (kept
    offsets and ``j - i``; a box has 7^3 of them at m = 3), so they are copied from one template
    per pattern; with surface factors, or when a zone has too many patterns, a chunk's entries
    are formed on the full stencil and the kept ones selected. Memory: the output plus
    temporaries of a chunk of rows, O(rows) counts and at most ``_MAX_TEMPLATES`` templates.

    What one MPI rank needs of a row-distributed K^PD: its own particle rows, all columns.

    Args:
        nbrs: Neighbour table (rows sorted, diagonal included).
        blocks: Bond stiffness per offset (n_off, 3, 3), from :func:`stencil_blocks`.
        rows: Particle indices of the rows (1-D, strictly increasing); None for all particles.
        surface_method: ``"none"``, ``"volume"`` or ``"energy"``.
        surface: Particle surface factors from :func:`.corrections.surface_factors`.
        dropped: Particle indices whose mutual bonds are removed (None for none), or a list
            of disjoint such sets (one per tie): a bond is removed when its two ends lie in
            the same set, as by :func:`remove_bonds_among` once per set.

    Returns:
        The matrix (3 len(rows) x 3 N), float64 values, int32 indices, sorted column indices.

    Raises:
        InputError: On blocks of the wrong shape, an unknown surface method, bad ``rows`` or
            ``dropped`` indices, or more entries or columns than int32 indices can address.
    """
    return StencilRows(nbrs, blocks, rows, surface_method, surface, dropped).matrix()


class StencilRows:
    """The scalar-CSR rows of K^PD planned from the stencil (:func:`assemble_csr_rows` in two steps).

    The constructor does the first pass (the kept entries of every row, hence ``nnz`` and the
    row pointer, and the row templates); :meth:`fill` the second, into arrays the caller
    gives: a slice of a larger matrix's arrays, with its columns shifted, so that K of the
    coupled model is written once (:func:`dolfinx_pdcuf.linalg.stack_rows`) instead of being
    assembled per block and copied into the whole.

    Args: as :func:`assemble_csr_rows`.

    Attributes:
        shape: ``(3 len(rows), 3 N)``.
        nnz: The stored entries.
    """

    def __init__(
        self,
        nbrs: Neighbours,
        blocks: npt.NDArray[np.float64],
        rows: npt.ArrayLike | None = None,
        surface_method: str = "none",
        surface: npt.NDArray[np.float64] | None = None,
        dropped: npt.ArrayLike | Sequence[npt.ArrayLike] | None = None,
    ) -> None:
        n, n_off = nbrs.shape
        blocks = np.asarray(blocks, dtype=np.float64)
        if blocks.shape != (n_off, 3, 3):
            raise InputError(f"assemble_csr_rows: blocks of shape {blocks.shape}, expected ({n_off}, 3, 3), one 3x3 "
                             "block per stencil offset (stencil_blocks).")
        if surface_method not in ("none", "volume", "energy"):
            raise InputError(f"assemble_csr_rows: surface_method = {surface_method!r}; expected 'none', 'volume' or "
                             "'energy'.")
        if 3 * n > _INDEX_MAX:
            raise InputError(f"assemble_csr_rows: {3 * n} columns exceed the int32 index range; split the PD zone.")
        sel = _row_selection(rows, n)
        n_rows = n if sel is None else int(sel.size)
        first = 0  # rows first, first + 1, ... when sel is None (a contiguous range is read as slices)
        if sel is not None and (sel.size == 0 or sel[-1] - sel[0] == sel.size - 1):
            first, sel = (int(sel[0]) if sel.size else 0), None
        self._nbrs, self._blocks, self._surface_method, self._surface = nbrs, blocks, surface_method, surface
        self._sel, self._first, self._n_rows = sel, first, n_rows
        self._mark = _dropped_labels(dropped, n)  # mark[n] = -1, so the missing neighbours (-1) are in no set

        # pass 1: stored entries per scalar row -> the row pointer; the row template of every row (see fill)
        stored = _stored_entries(blocks, nbrs.zero)
        templates = _RowTemplates(blocks, nbrs.zero, stored) if surface_method == "none" or surface is None else None
        per_offset = stored.sum(axis=2).astype(np.float64)  # (n_off, 3): entries of each scalar row per bond
        tid = np.full(n_rows, -1, dtype=np.int64)
        cnt = np.empty((n_rows, 3), dtype=np.int64)
        step1 = _CHUNK if templates is None else _PATTERN_CHUNK
        for s in range(0, n_rows, step1):  # chunks of rows, vectorised inside
            e = min(s + step1, n_rows)
            idx = self._chunk_rows(s, e)
            tbl = nbrs.rows(idx)
            if templates is not None:
                t = tid[s:e] = templates.ids(tbl, self._mark, self._particles(s, e))
                if t.min() >= 0:
                    cnt[s:e] = templates.row_counts[t]
                    continue
            cnt[s:e] = self._kept(idx, tbl) @ per_offset  # small integers, exact in float64
        start = np.zeros(3 * n_rows + 1, dtype=np.int64)  # the scalar rows' pointer
        np.cumsum(cnt.reshape(-1), out=start[1:])
        self.nnz = int(start[-1])
        if self.nnz > _INDEX_MAX:
            raise InputError(f"assemble_csr_rows: {self.nnz} nonzeros exceed the int32 index range; assemble fewer "
                             "rows at a time (rows=...) or distribute the zone over more MPI ranks.")
        self.shape = (3 * n_rows, 3 * n)
        self._templates, self._tid, self._start, self._stored = templates, tid, start, stored

    def _chunk_rows(self, s: int, e: int) -> slice | npt.NDArray[np.int64]:
        return slice(self._first + s, self._first + e) if self._sel is None else self._sel[s:e]

    def _particles(self, s: int, e: int) -> npt.NDArray[np.int32]:
        if self._sel is None:
            return np.arange(self._first + s, self._first + e, dtype=np.int32)
        return self._sel[s:e].astype(np.int32)

    def _kept(self, idx: slice | npt.NDArray[np.int64], tbl: npt.NDArray[np.int32]) -> npt.NDArray[np.bool_]:
        return _kept_mask(tbl, idx, self._mark, self._nbrs.zero)

    def indptr(self, dtype: npt.DTypeLike = np.int32) -> npt.NDArray[np.integer]:
        """The row pointer of the scalar rows (from 0; ``dtype`` as the matrix it goes into)."""
        return self._start.astype(dtype)

    def matrix(self) -> sp.csr_array:
        """The rows as a matrix of their own (:func:`assemble_csr_rows`): int32 indices, sorted columns."""
        data = np.empty(self.nnz, dtype=np.float64)
        indices = np.empty(self.nnz, dtype=np.int32)
        self.fill(data, indices)
        K = sp.csr_array((data, indices, self.indptr()), shape=self.shape, copy=False)
        K.has_sorted_indices = True
        return K

    @property
    def piece_unit(self) -> int:
        """Pieces of particles (:meth:`fill`'s ``particles``) that start at multiples of this are written bit for
        bit as the whole: 1 where a template serves every row, else the particles of a chunk of the vectorised
        path (whose products round as the chunk's size has them; other pieces agree to round-off).
        """
        n_off = self._nbrs.n_offsets
        if self._templates is not None and (self._n_rows == 0 or self._tid.min() >= 0):
            return 1
        return max(1, _CSR_ENTRIES // (9 * n_off))

    def entries(self, first: int, last: int) -> int:
        """The stored entries of the rows of particles ``first`` to ``last - 1`` (of these rows)."""
        return int(self._start[3 * last] - self._start[3 * first])

    def piece_indptr(self, first: int, last: int, dtype: npt.DTypeLike = np.int32) -> npt.NDArray[np.integer]:
        """The row pointer (from 0) of the scalar rows of particles ``first`` to ``last - 1``."""
        start = self._start[3 * first: 3 * last + 1]
        return (start - start[0]).astype(dtype)

    def fill(self, data: npt.NDArray[np.float64], indices: npt.NDArray[np.integer], col_offset: int = 0,
             particles: tuple[int, int] | None = None) -> None:
        """Write the values and the column indices (plus ``col_offset``) into ``data`` and ``indices`` (``nnz`` each;
        with ``particles = (first, last)`` the rows of those particles of these rows only, :meth:`entries` each).

        Without surface factors the 3 rows of particle i, its diagonal block included, depend
        only on its neighbour pattern, the kept offsets and j - i (one pattern for all bulk
        particles of a box): they are copied from one template per pattern (columns relative
        to 3 i, then shifted), by a compiled pass over all such rows
        (:func:`~dolfinx_pdcuf.native.stencil_fill`: 0.035 s for the full S2's 48.7 M entries,
        against 0.09 - 0.10 s for numpy's copies and shifted add). Chunk by chunk of rows (a
        chunk's rows are one contiguous piece of data/indices), a chunk with a row that no
        template serves (surface factors, too many patterns) is then formed on the full
        stencil (c, 3 rows, n_off, 3 columns) and the stored entries of the kept neighbours
        selected.
        """
        first, last = (0, self._n_rows) if particles is None else (int(particles[0]), int(particles[1]))
        if not 0 <= first <= last <= self._n_rows:
            raise InputError(f"StencilRows.fill: particles {particles} outside [0, {self._n_rows}].")
        need = self.entries(first, last)
        if data.shape != (need,) or indices.shape != (need,):
            raise InputError(f"StencilRows.fill: data and indices of {need} entries needed, got {data.shape} and "
                             f"{indices.shape}.")
        nbrs, z, blocks = self._nbrs, self._nbrs.zero, self._blocks
        n_off = nbrs.n_offsets
        templates, tid, start = self._templates, self._tid, self._start
        if particles is not None:  # the rows of these particles, their entries from 0
            tid, start = tid[first:last], start[3 * first: 3 * last + 1] - start[3 * first]
        n_rows = last - first
        stored = self._stored.transpose(1, 0, 2)  # (row c, offset k, column d)
        pos9 = blocks.reshape(n_off, 9)
        neg = -blocks.transpose(1, 0, 2).reshape(3, 3 * n_off)  # neg[c, 3 k + d] = -B_k[c, d]; 0 at k = zero
        d3 = np.tile(np.arange(3, dtype=indices.dtype), n_off) + col_offset
        step = max(1, _CSR_ENTRIES // (9 * n_off))
        tmp = np.empty((min(step, n_rows), 3, 3 * n_off))  # values of a chunk on the full stencil
        itmp = np.empty(tmp.shape, dtype=indices.dtype)  # their column indices
        if templates is not None and n_rows:  # every row a template serves, in one compiled pass
            stencil_fill(tid, self._particles(first, last), start, *templates.flat(), data, indices, col_offset)
        for s in range(0, n_rows, step):  # the chunks with other rows, vectorised inside
            e = min(s + step, n_rows)
            c = e - s
            lo, hi = int(start[3 * s]), int(start[3 * e])
            if templates is not None and tid[s:e].min() >= 0:
                continue  # written above
            idx = self._chunk_rows(first + s, first + e)
            tbl = nbrs.rows(idx)
            keep = self._kept(idx, tbl)
            bond = keep.copy()
            bond[:, z] = False
            G = bond_factors(self._surface_method, self._surface, self._nbrs, idx)  # type: ignore[arg-type]
            w = bond.astype(np.float64) if G is None else np.where(bond, G, 0.0)
            diag = w @ pos9  # K_ii = sum_j G_ij B_ij over the kept bonds
            v = tmp[:c]
            iv = itmp[:c]
            if G is None:
                v[...] = neg
            else:
                np.multiply(neg, np.repeat(w, 3, axis=1)[:, None, :], out=v)
            v[:, :, 3 * z: 3 * z + 3] = diag.reshape(c, 3, 3)
            np.add(np.repeat(3 * tbl.astype(indices.dtype, copy=False), 3, axis=1), d3, out=iv[:, 0])  # column 3 j + d
            iv[:, 1:] = iv[:, :1]
            sel = keep[:, None, :, None] & stored  # (c, 3 rows, n_off, 3 columns): the entries kept
            np.compress(sel.reshape(-1), v.reshape(-1), out=data[lo:hi])
            np.compress(sel.reshape(-1), iv.reshape(-1), out=indices[lo:hi])


def bsr_to_petsc(
    A: sp.bsr_matrix,
    comm: MPI.Comm = MPI.COMM_SELF,
    kind: str = "baij",
    petsc_options_prefix: str = "pd_K_",
) -> PETSc.Mat:
    """Copy a 3x3-block BSR matrix into a PETSc matrix with block size 3.

    Args:
        A: The matrix (square, blocksize 3).
        comm: Communicator; serial only (size 1), the matrix lives on one process.
        kind: ``"baij"`` (PETSc BAIJ) or ``"aij"`` (AIJ with block size 3, what GAMG and
            most preconditioners prefer).
        petsc_options_prefix: Options prefix of the Mat.

    Returns:
        The assembled PETSc Mat, flagged symmetric. The caller owns it (``destroy()``).
    """
    if comm.size != 1:
        raise InputError(
            f"bsr_to_petsc: communicator of size {comm.size}; the PD stiffness is assembled serially, "
            "pass MPI.COMM_SELF."
        )
    if A.blocksize != (3, 3):
        raise InputError(f"bsr_to_petsc: blocksize {A.blocksize}, expected (3, 3).")
    it = PETSc.IntType
    if kind == "baij":
        # The blocks are symmetric, so PETSc's row/column orientation of a block is immaterial.
        csr = (A.indptr.astype(it, copy=False), A.indices.astype(it, copy=False), A.data.reshape(-1))
        M = PETSc.Mat().createBAIJ(size=A.shape, bsize=3, csr=csr, comm=comm)
    elif kind == "aij":
        C = A.tocsr()
        csr = (C.indptr.astype(it, copy=False), C.indices.astype(it, copy=False), C.data)
        M = PETSc.Mat().createAIJ(size=A.shape, bsize=3, csr=csr, comm=comm)
        del C
    else:
        raise InputError(f"bsr_to_petsc: kind = {kind!r}; expected 'baij' or 'aij'.")
    M.setOptionsPrefix(petsc_options_prefix)
    M.setOption(PETSc.Mat.Option.SYMMETRIC, True)
    M.assemble()
    return M


def diagonal_blocks(
    nbrs: Neighbours,
    blocks: npt.NDArray[np.float64],
    surface_method: str = "none",
    surface: npt.NDArray[np.float64] | None = None,
) -> npt.NDArray[np.float64]:
    """Diagonal blocks ``K_ii = sum_j G_ij B_ij`` (N, 3, 3) without assembling the matrix.

    Args:
        nbrs: Neighbour table.
        blocks: Bond stiffness per offset (n_off, 3, 3).
        surface_method: ``"none"``, ``"volume"`` or ``"energy"``.
        surface: Particle surface factors.

    Returns:
        The diagonal blocks, as in :func:`assemble_bsr`.
    """
    n, n_off = nbrs.shape
    pos9 = blocks.reshape(n_off, 9)
    diag = np.empty((n, 9))
    for s in range(0, n, _CHUNK):  # chunks of rows, vectorised inside
        rows = slice(s, min(s + _CHUNK, n))
        bond = bond_entries(nbrs.rows(rows), nbrs.zero)
        G = bond_factors(surface_method, surface, nbrs, rows)
        w = bond.astype(np.float64) if G is None else np.where(bond, G, 0.0)
        diag[rows] = w @ pos9
    return diag.reshape(n, 3, 3)


def remove_bonds_among(K: sp.sparray | sp.spmatrix, particles: npt.ArrayLike) -> sp.csr_array:
    """Remove from a bond-based stiffness the bonds whose two ends are both in ``particles``.

    Bond-based PD is a sum over bonds of ``[[C, -C], [-C, C]]`` on the two particles'
    dofs (docs/method/peridynamics.md), so the off-diagonal 3x3 block is ``K_ij = -C_ij`` and
    removing the bond (i, j) means ``K_ij = K_ji = 0``, ``K_ii += K_ij``, ``K_jj += K_ji``.
    Rigid-body modes stay in the null space; symmetry is kept.

    Args:
        K: Stiffness with interleaved dofs ``3 i + c`` (scipy, any format; BSR with 3x3
            blocks is used as it is, without a conversion, and not modified).
        particles: Particle indices.

    Returns:
        The reduced stiffness: BSR with 3x3 blocks if ``K`` was, else CSR (the conversions of
        a large K cost more than the removal: do several removals on BSR, convert once).
    """
    bsr_in = K.format == "bsr" and K.blocksize == (3, 3)
    A = K if bsr_in else sp.bsr_array(K, blocksize=(3, 3))
    if not A.has_sorted_indices:
        A = A.copy()
        A.sort_indices()
    n_part = A.shape[0] // 3
    mark = np.zeros(n_part, dtype=bool)
    mark[np.asarray(particles, dtype=np.int64)] = True
    brow = np.repeat(np.arange(n_part), np.diff(A.indptr))  # block row of every stored block
    bcol = A.indices
    sel = mark[brow] & mark[bcol] & (brow != bcol)
    if not sel.any():
        return A if bsr_in else sp.csr_array(A)
    data = A.data.copy()
    # K_ii += K_ij for every removed bond (i, j), then K_ij = 0 (worked on 3x3 blocks in place)
    removed = np.zeros((n_part, 3, 3))
    np.add.at(removed, brow[sel], data[sel])
    diag = np.flatnonzero(brow == bcol)
    data[diag] += removed[brow[diag]]
    data[sel] = 0.0
    keep = ~sel
    indptr = np.concatenate([[0], np.cumsum(np.bincount(brow[keep], minlength=n_part))])
    out = sp.bsr_array((data[keep], bcol[keep], indptr), shape=A.shape)
    return out if bsr_in else sp.csr_array(out)
