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

Serial: the matrices are built on one process (PETSc objects on ``MPI.COMM_SELF``).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
import scipy.sparse as sp
from mpi4py import MPI
from petsc4py import PETSc

from dolfinx_pdcuf.errors import InputError
from dolfinx_pdcuf.peridynamics.bonds import Neighbours
from dolfinx_pdcuf.peridynamics.corrections import bond_factors
from dolfinx_pdcuf.peridynamics.material import DEFAULT_PD_MATERIAL, PDMaterial, make_pd_material

_CHUNK = 1 << 15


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
    table = nbrs.table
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
    n, n_off = nbrs.table.shape
    bond = nbrs.bond_mask
    pos9 = blocks.reshape(n_off, 9)
    diag = np.empty((n, 9))
    for s in range(0, n, _CHUNK):  # chunks of rows, vectorised inside
        rows = slice(s, min(s + _CHUNK, n))
        G = bond_factors(surface_method, surface, nbrs, rows)
        w = bond[rows].astype(np.float64) if G is None else np.where(bond[rows], G, 0.0)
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
