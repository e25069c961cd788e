"""Bonds on the regular grid: stencil offsets, partial volumes and the neighbour table.

Every particle of a uniform grid sees the same set of neighbour offsets ``o`` (integer
vectors with ``|o| <= m``, bond ``xi = o dx``), so the neighbour search is a stencil lookup in
an index map of the (padded) grid: O(N n_offsets) work, no geometric search, no O(N**2).
Missing particles (outside the zone) are masked with ``-1``.

Bonds of length exactly ``delta`` are frequent for integer m. Whether they bond is decided in
grid units, ``|o|**2 <= m**2 (1 + rtol)``, which involves no length unit and no round-off of
coordinates: the same zone in mm and in m has the same bonds.

Serial.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from dolfinx_pdcuf.errors import InputError
from dolfinx_pdcuf.native import grid_rows

_ROWS = 1 << 14  # rows per block of the bond mask and counts (int32 rows: 8 MB at 123 offsets)


def stencil_offsets(m: float, rtol: float = 1e-9) -> npt.NDArray[np.int64]:
    """Integer neighbour offsets within the horizon, the zero offset included.

    Args:
        m: Horizon in grid spacings (delta = m dx), m >= 1.
        rtol: Relative tolerance on |xi| = delta: offsets with ``|o|**2 <= m**2 (1 + rtol)``.

    Returns:
        Offsets (n, 3), sorted lexicographically (hence by linear shift in any C-ordered
        grid wider than the stencil), containing (0, 0, 0).
    """
    if not np.isfinite(m) or m < 1.0:
        raise InputError(f"stencil_offsets: m = {m!r} must be >= 1 (horizon at least one grid spacing).")
    r = int(np.floor(m * (1.0 + rtol)))
    g = np.arange(-r, r + 1)
    o = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    n2 = np.einsum("ij,ij->i", o, o)
    return o[n2 <= m * m * (1.0 + rtol)].astype(np.int64)


def partial_volume_factor(
    norm: npt.NDArray[np.float64], m: float, rule: str, rtol: float = 1e-9
) -> npt.NDArray[np.float64]:
    """Fraction beta of a neighbour's volume inside the horizon sphere.

    ``"none"``: beta = 1 for every bonded neighbour. ``"linear"``: the LAMMPS/Peridigm rule
    (Parks et al., LAMMPS PD user guide, SAND2011-8523; Peridigm "partial volume"),
    beta = 1 for |xi| <= delta - dx/2, beta = (delta + dx/2 - |xi|) / dx up to delta
    (docs/method/peridynamics.md), in grid units.

    Args:
        norm: |o| = |xi| / dx of the bonds (already within the horizon).
        m: Horizon in grid spacings.
        rule: ``"none"`` or ``"linear"``.
        rtol: Bond tolerance used for the horizon test (beta = 1/2 at |xi| = delta exactly).

    Returns:
        beta for each bond, in (0, 1].
    """
    norm = np.asarray(norm, dtype=np.float64)
    if rule == "none":
        return np.ones_like(norm)
    if rule == "linear":
        # |o| within rtol of delta counts as delta exactly, so beta does not depend on round-off.
        at_edge = np.abs(norm - m) <= 0.5 * rtol * m
        beta = np.clip(m + 0.5 - norm, 0.0, 1.0)
        beta[at_edge] = 0.5
        return beta
    raise InputError(f"partial_volume_factor: rule = {rule!r}; expected 'none' or 'linear'.")


def bond_entries(rows: npt.NDArray[np.int32], zero: int) -> npt.NDArray[np.bool_]:
    """Where rows of a neighbour table hold a bond: a neighbour, not the zero offset (the particle itself).

    :attr:`Neighbours.bond_mask` of rows already formed (:meth:`Neighbours.rows`), a new array.
    """
    mask = rows >= 0
    mask[:, zero] = False
    return mask


class _IndexMap:
    """The grid's padded index map: particle index or -1 at every linear grid index.

    The neighbour at offset k of particle i is ``map[lin[i] + shifts[k]]``; the padding (the
    stencil radius on every side) keeps every such index inside the map. Rows are looked up by
    a compiled pass (:func:`~dolfinx_pdcuf.native.grid_rows`).
    """

    __slots__ = ("lin", "map", "shifts")

    def __init__(self, ijk: npt.NDArray[np.int64], offsets: npt.NDArray[np.int64]) -> None:
        n = ijk.shape[0]
        r = int(np.abs(offsets).max())
        shape = ijk.max(axis=0) + 1 + 2 * r
        strides = np.array([shape[1] * shape[2], shape[2], 1], dtype=np.int64)
        lin = (ijk + r) @ strides
        if n > 1 and np.any(np.diff(lin) <= 0):
            raise InputError("find_neighbours: grid indices must be unique and sorted lexicographically.")
        if n >= np.iinfo(np.int32).max:
            raise InputError(f"find_neighbours: {n} particles exceed the int32 index range.")
        self.map = np.full(int(np.prod(shape)), -1, dtype=np.int32)
        self.map[lin] = np.arange(n, dtype=np.int32)
        self.lin = lin
        self.shifts = offsets @ strides

    def rows(self, sel: slice | npt.NDArray[np.integer]) -> npt.NDArray[np.int32]:
        return grid_rows(self.map, self.lin[sel], self.shifts)


class Neighbours:
    """Neighbour table of a grid zone (the stencil with a mask).

    A table found on the grid (:func:`find_neighbours`) is not stored: its rows are formed
    from the grid's index map when they are read (:meth:`rows`), 4 bytes per point of the
    padded grid box and 8 per particle (its linear grid index) instead of 4 bytes per stencil
    entry (the full S2's two zones: 44.5 MB of tables; a 10-million-particle zone with m = 3:
    4.9 GB on every rank). The whole :attr:`table` is
    formed and kept at its first use; the package's stiffness rows, surface factors and bond
    counts read row blocks and never form it. A table with bonds removed
    (:meth:`without_bonds`: cracks, broken bonds) is stored.

    Args:
        offsets: Integer offsets (n_off, 3), lexicographically sorted, zero included.
        zero: Index of the zero offset in ``offsets``.
        table: (N, n_off) int32 (see :attr:`table`); or None with ``index_map``.
        index_map: The grid's index map (internal; :func:`find_neighbours`).
    """

    def __init__(self, offsets: npt.NDArray[np.int64], zero: int, table: npt.NDArray[np.int32] | None = None,
                 index_map: _IndexMap | None = None) -> None:
        if (table is None) == (index_map is None):
            raise InputError("Neighbours: give the table or the grid's index map (find_neighbours), not both "
                             "or neither.")
        offsets = np.asarray(offsets)
        if offsets.ndim != 2 or offsets.shape[1] != 3 or not 0 <= int(zero) < offsets.shape[0]:
            raise InputError(f"Neighbours: offsets of shape {offsets.shape} with zero = {zero}; expected (n_off, 3) "
                             "stencil offsets (stencil_offsets) and the index of the zero offset among them.")
        if table is not None and (table.ndim != 2 or table.shape[1] != offsets.shape[0] or table.dtype != np.int32):
            raise InputError(f"Neighbours: a table of shape {table.shape} and dtype {table.dtype} for "
                             f"{offsets.shape[0]} offsets; expected (N, {offsets.shape[0]}) int32, one column per "
                             "offset.")
        self.offsets = offsets
        self.zero = int(zero)
        self._table = table
        self._map = index_map
        self._n = int(table.shape[0] if table is not None else index_map.lin.shape[0])  # type: ignore[union-attr]

    def __repr__(self) -> str:
        return f"Neighbours(n_particles={self._n}, n_offsets={self.n_offsets}, stored={self.stored})"

    @property
    def table(self) -> npt.NDArray[np.int32]:
        """(N, n_off) int32: particle index of the neighbour of particle i at offset k, -1 if
        there is none (outside the zone); ``table[:, zero]`` is i itself. For each row the
        valid entries are increasing (particles are sorted like the offsets). Formed and kept
        at the first use when the table is not stored (:meth:`rows` forms row blocks only).
        """
        if self._table is None:
            self._table = self._map.rows(slice(None))  # type: ignore[union-attr]
        return self._table

    @property
    def stored(self) -> bool:
        """Whether the whole table is held (stored, or formed by a use of :attr:`table`)."""
        return self._table is not None

    @property
    def complete(self) -> bool:
        """True when the table is the grid stencil's itself (found on the grid, no bond removed);
        False means unknown (a stored table may still be complete).
        """
        return self._map is not None

    def rows(self, sel: slice | npt.ArrayLike) -> npt.NDArray[np.int32]:
        """The table's rows ``sel`` (a slice or particle indices), (len, n_off) int32, without
        forming the whole table; a new array unless the table is held (then ``table[sel]``).
        """
        if self._table is not None:
            return self._table[sel]
        if not isinstance(sel, slice):
            sel = np.asarray(sel)
        return self._map.rows(sel)

    @property
    def shape(self) -> tuple[int, int]:
        """The table's shape ``(N, n_off)``."""
        return (self._n, self.n_offsets)

    @property
    def n_particles(self) -> int:
        """Number of particles (rows of the table)."""
        return self._n

    @property
    def n_offsets(self) -> int:
        """Number of offsets, the zero offset included."""
        return int(self.offsets.shape[0])

    @property
    def bond_mask(self) -> npt.NDArray[np.bool_]:
        """(N, n_off) True where a bond exists (the zero offset excluded)."""
        mask = np.empty(self.shape, dtype=bool)
        for s in range(0, self._n, _ROWS):  # blocks of rows, vectorised inside
            np.greater_equal(self.rows(slice(s, s + _ROWS)), 0, out=mask[s: s + _ROWS])
        mask[:, self.zero] = False
        return mask

    def n_bonds_per_particle(self) -> npt.NDArray[np.int64]:
        """Number of bonds of each particle."""
        out = np.empty(self._n, dtype=np.int64)
        for s in range(0, self._n, _ROWS):  # blocks of rows, vectorised inside
            out[s: s + _ROWS] = (self.rows(slice(s, s + _ROWS)) >= 0).sum(axis=1) - 1
        return out

    @property
    def n_bonds(self) -> int:
        """Number of (unordered) bonds."""
        return int(self.n_bonds_per_particle().sum() // 2)

    @property
    def reverse(self) -> npt.NDArray[np.int64]:
        """Index of the offset ``-o`` for every offset ``o`` (n_off,).

        The stencil is symmetric and sorted lexicographically, so negation reverses it:
        ``reverse[k] = n_off - 1 - k``; checked here, because the bond removal relies on it.
        """
        rev = np.arange(self.n_offsets - 1, -1, -1, dtype=np.int64)
        if not np.array_equal(self.offsets[rev], -self.offsets):
            raise InputError("Neighbours: the stencil offsets are not symmetric and lexicographically sorted; "
                             "build them with stencil_offsets.")
        return rev

    def without_bonds(self, cut: npt.ArrayLike) -> Neighbours:
        """The table with the bonds marked in ``cut`` removed, from both of their ends.

        A bond (i, k) to ``j = table[i, k]`` is also stored as (j, reverse[k]); both entries
        become -1 when either is marked, so the result stays symmetric whatever ``cut`` holds.
        Everything built from the table (K^PD, the operators, the bond counts) then sees the
        cut lattice.

        Args:
            cut: (N, n_off) bool, True for a bond to remove (entries of missing bonds and of the
                zero offset are ignored).

        Returns:
            A new, stored table (this one is not modified, nor formed whole).

        Raises:
            InputError: If ``cut`` does not have the shape of the table.
        """
        cut = np.asarray(cut, dtype=bool)
        if cut.shape != self.shape:
            raise InputError(f"Neighbours.without_bonds: cut has shape {cut.shape}, expected the table's "
                             f"{self.shape} (particles x offsets).")
        table = self._table.copy() if self._table is not None else self.rows(slice(None))  # formed once
        i, k = np.nonzero(cut & bond_entries(table, self.zero))
        j = table[i, k]
        table[i, k] = -1
        table[j, self.reverse[k]] = -1
        return Neighbours(offsets=self.offsets, zero=self.zero, table=table)


def find_neighbours(ijk: npt.NDArray[np.int64], offsets: npt.NDArray[np.int64]) -> Neighbours:
    """Neighbour table from the grid stencil (no geometric search).

    An index map of the grid, padded by the stencil radius so that no bounds test is needed,
    maps a linear grid index to a particle index or -1; the neighbour at offset o of particle
    i is ``map[lin_i + shift_o]``.

    Args:
        ijk: Grid indices (N, 3), non-negative, sorted lexicographically, unique.
        offsets: Stencil offsets from :func:`stencil_offsets`.

    Returns:
        The neighbour table: kept as the index map, its rows formed when read
        (:class:`Neighbours`); stored where the map would be larger than the table (a grid
        box the particles fill sparsely).
    """
    ijk = np.asarray(ijk, dtype=np.int64)
    offsets = np.asarray(offsets, dtype=np.int64)
    zero = int(np.flatnonzero(~offsets.any(axis=1))[0])
    index_map = _IndexMap(ijk, offsets)
    nbrs = Neighbours(offsets=offsets, zero=zero, index_map=index_map)
    if index_map.map.size > nbrs.shape[0] * nbrs.shape[1]:  # a sparse box (zones far apart): the table is smaller
        nbrs = Neighbours(offsets=offsets, zero=zero, table=nbrs.rows(slice(None)))
    return nbrs
