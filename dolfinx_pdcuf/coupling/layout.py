"""Which rank owns which dof: the parallel layout of the coupled system.

The coupled model numbers its dofs in a *natural* order, the same on every rank and for
every number of ranks: ``[PD block 0 | PD block 1 | ... | FE]`` (interleaved ``3 i + c``,
:class:`~dolfinx_pdcuf.coupling.hybrid.HybridModel`). PETSc wants each rank to own one
contiguous range of the global numbering, so a :class:`DofLayout` assigns every natural dof
an owner and numbers the dofs rank after rank, keeping the natural order inside a rank
(the *PETSc* order). On one rank the two orders are the same.

Ownership (:func:`model_owners`):

* PD particles: each zone is cut into ``comm.size`` slabs of equal particle count across its
  longest grid direction (:func:`grid_slabs`), so a rank's particles are a box of the grid and
  its ghosts (the neighbours it reads) are one horizon deep on at most two faces.
* FE dofs: contiguous chunks of the natural FE numbering (whole displacement triples), one
  per rank: the beam block is distributed by its rows.
* Multipliers and condensed unknowns: the owner of the dof they belong to (a tie row lives
  with its tied particle, a coarse multigrid dof with the first fine dof it interpolates).

The layout itself (owners, PETSc indices) is replicated: one int32 and two int64 per dof,
small next to the matrices, which are distributed by rows.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt
from mpi4py import MPI

from dolfinx_pdcuf.errors import InputError

__all__ = ["DofLayout", "grid_slabs", "model_owners"]


class DofLayout:
    """The owners of a set of ``n`` naturally numbered dofs and their PETSc numbering.

    Args:
        comm: The communicator.
        owner: The owning rank of every dof (n,), identical on every rank.

    Attributes:
        comm: The communicator.
        owner: Owner rank per natural dof (n,).
        petsc: PETSc global index per natural dof (n,).
        natural: Natural dof of every PETSc index (n,), the inverse of ``petsc``.
        ranges: Ownership ranges (size + 1,): rank r owns PETSc indices ``ranges[r]:ranges[r + 1]``.
        owned: The natural dofs this rank owns, ascending (their PETSc indices are
            ``lo, lo + 1, ...``).

    Raises:
        InputError: If an owner is not a rank of ``comm``.
    """

    def __init__(self, comm: MPI.Comm, owner: npt.ArrayLike) -> None:
        self.comm = comm
        own = np.asarray(owner, dtype=np.int32).reshape(-1)
        if own.size and (own.min() < 0 or own.max() >= comm.size):
            raise InputError(f"DofLayout: owners must be ranks 0 .. {comm.size - 1}, got {own.min()} .. {own.max()}.")
        self.owner = own
        self.natural = np.argsort(own, kind="stable").astype(np.int64)
        self.petsc = np.empty(own.size, dtype=np.int64)
        self.petsc[self.natural] = np.arange(own.size, dtype=np.int64)
        self.ranges = np.concatenate([[0], np.cumsum(np.bincount(own, minlength=comm.size))]).astype(np.int64)
        self.owned = self.natural[self.ranges[comm.rank]:self.ranges[comm.rank + 1]]

    @property
    def n(self) -> int:
        """Number of dofs (global)."""
        return int(self.owner.size)

    @property
    def lo(self) -> int:
        """First PETSc index owned by this rank."""
        return int(self.ranges[self.comm.rank])

    @property
    def hi(self) -> int:
        """One past the last PETSc index owned by this rank."""
        return int(self.ranges[self.comm.rank + 1])

    @property
    def n_local(self) -> int:
        """Number of dofs this rank owns."""
        return self.hi - self.lo

    @property
    def sizes(self) -> tuple[int, int]:
        """``(local, global)`` sizes, as PETSc takes them."""
        return (self.n_local, self.n)

    def subset(self, dofs: npt.ArrayLike) -> DofLayout:
        """The layout of a subset: dof k of the subset is ``dofs[k]`` here, with the same owner."""
        return DofLayout(self.comm, self.owner[np.asarray(dofs, dtype=np.int64)])

    def local_array(self, full: npt.ArrayLike) -> npt.NDArray[Any]:
        """The owned entries of a replicated natural-order array, in PETSc order."""
        return np.asarray(full)[self.owned]

    def vec(self, full: npt.ArrayLike | None = None, block_size: int = 1):
        """A PETSc Vec of this layout, filled from a replicated natural-order array (zero if None)."""
        from petsc4py import PETSc

        v = PETSc.Vec().createMPI(self.sizes, bsize=block_size, comm=self.comm)
        if full is None:
            v.set(0.0)
        else:
            v.array[:] = self.local_array(full)
        return v

    def gather(self, v) -> npt.NDArray[np.float64]:
        """A PETSc Vec of this layout as a natural-order numpy array on every rank (PETSc's scatter to all)."""
        from petsc4py import PETSc

        if self.comm.size == 1:
            out = np.empty(self.n)
            out[self.owned] = v.getArray(readonly=True)
            return out
        scatter, seq = PETSc.Scatter.toAll(v)
        try:
            scatter.scatter(v, seq, PETSc.InsertMode.INSERT, PETSc.ScatterMode.FORWARD)
            return np.asarray(seq.getArray(readonly=True))[self.petsc].copy()
        finally:
            scatter.destroy()
            seq.destroy()

    def gather_array(self, local: npt.ArrayLike) -> npt.NDArray[Any]:
        """Every rank's owned entries (``local``, in the order of ``owned``) as a natural-order array on
        every rank, of any dtype (extended precision included, which a PETSc Vec cannot hold). Collective.
        """
        loc = np.asarray(local)
        if loc.shape[:1] != (self.n_local,):
            raise InputError(f"gather_array: {loc.shape[0]} entries on rank {self.comm.rank}, expected {self.n_local} "
                             "(this rank's owned dofs).")
        if self.comm.size == 1:
            out = np.empty_like(loc)
            out[self.owned] = loc
            return out
        out = np.empty((self.n, *loc.shape[1:]), dtype=loc.dtype)
        out[self.natural] = np.concatenate(self.comm.allgather(loc))
        return out

    def __repr__(self) -> str:
        return f"DofLayout(n={self.n}, ranks={self.comm.size}, local={self.n_local})"


def grid_slabs(ijk: npt.ArrayLike, n_parts: int) -> npt.NDArray[np.int32]:
    """Cut a particle grid into ``n_parts`` slabs of equal particle count across its longest direction.

    Args:
        ijk: Integer grid indices (N, 3).
        n_parts: Number of slabs (ranks).

    Returns:
        The slab (rank) of every particle (N,). Particles of one grid plane go to one slab
        where the counts allow; a plane is split only to keep the counts equal.
    """
    ijk = np.asarray(ijk, dtype=np.int64)
    n = ijk.shape[0]
    if n_parts == 1 or n == 0:
        return np.zeros(n, dtype=np.int32)
    axis = int(np.argmax(ijk.max(axis=0) - ijk.min(axis=0)))
    # by the long direction, then the natural order: contiguous slabs of the grid
    order = np.lexsort((np.arange(n), ijk[:, axis]))
    part = np.empty(n, dtype=np.int32)
    part[order] = (np.arange(n) * n_parts) // n
    return part


def model_owners(pd_ijk: Sequence[npt.ArrayLike], n_fe: int, comm: MPI.Comm) -> npt.NDArray[np.int32]:
    """The owner of every natural dof ``[PD 0 | PD 1 | ... | FE]`` of a coupled model (see the module notes).

    Args:
        pd_ijk: Grid indices (N_b, 3) of each PD block's particles.
        n_fe: Number of FE dofs.
        comm: The communicator.

    Returns:
        Owner rank per dof.
    """
    size = comm.size
    parts = [np.repeat(grid_slabs(ijk, size), 3) for ijk in pd_ijk]
    n_fe_nodes = n_fe // 3
    fe = (np.arange(n_fe) // 3 * size) // max(n_fe_nodes, 1) if n_fe % 3 == 0 else (np.arange(n_fe) * size) // max(
        n_fe, 1)
    parts.append(np.asarray(fe, dtype=np.int32))
    return np.concatenate(parts).astype(np.int32)
