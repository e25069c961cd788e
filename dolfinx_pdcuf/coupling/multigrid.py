"""Geometric multigrid for the condensed coupled system (the route ``"condensed-gmg"``).

The condensed system ``Kc v = Z^T K Z v = Z^T F`` of the coupled model
(:meth:`~dolfinx_pdcuf.coupling.hybrid.HybridModel.condensed_system`) has as unknowns v the
free PD particles (not tied) and the unsupported FE dofs. The PD particles sit on a regular
Cartesian grid (:attr:`PDBlock.ijk`), so a hierarchy of grids of spacing ``2^l dx`` gives the
prolongations of a geometric multigrid:

* PD dofs: trilinear interpolation (per component, the ``3 i + c`` layout) from the grid
  of twice the spacing. A direction is coarsened only while it holds at least
  ``min_nodes`` grid lines (semi-coarsening): a wall 10 particles thick is coarsened
  across its thickness twice (10 -> 6 -> 4 lines), the long directions further.
  Trilinear interpolation reproduces linear fields, so the rigid-body motions are in the
  range of every prolongation. Piecewise-constant aggregation of 2 x 2 x 2 particles
  instead took 38 against 7 CG iterations on S2 (dx = 2, TE4), 78 against 8 on S3
  (dx = 2, L9).
* Tied particles: the prolongation is built on all particles of a block and then
  restricted to the rows of the independent (free) dofs; the coarse nodes left without
  any row are dropped. Every row of a free fine particle keeps all its coarse parents, so
  the rows sum to one everywhere (near the tied layer too). Measured against the
  alternative of keeping only the coarse nodes that sit on a free particle (rows
  renormalised): 7 against 15 CG iterations on S2 (dx = 2, TE4), 8 against 84 on S3
  (dx = 2, L9).
* FE dofs: the identity on every level (the CUF dofs are few next to the PD ones: 1,395
  for TE4 and 44,910 for L9 on S2), so the coarsest level carries the whole beam and the
  coarse PD fields, solved by MUMPS Cholesky.

The coarse operators are the Galerkin products ``P^T A P``, computed with scipy
(:func:`galerkin_operators`; PETSc's default PtAP is ten times slower on this stencil);
smoother Chebyshev + Jacobi, two sweeps; CG outside (:data:`GMG_OPTIONS`).

Serial (scipy matrices, PETSc on ``MPI.COMM_SELF``).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt
import scipy.sparse as sp

from dolfinx_pdcuf.errors import InputError
from dolfinx_pdcuf.linalg import block_diag_csr
from dolfinx_pdcuf.progress import logger as _log


class CondensedLayout(Protocol):
    """What the hierarchy needs of a coupled model: its particle grids and dof layout.

    :class:`~dolfinx_pdcuf.coupling.hybrid.HybridModel` satisfies it: ``blocks`` (each with
    the integer grid indices ``ijk`` of its particles), ``block_dofs(b)`` (the slice of block
    b's dofs in the global layout), ``fe_offset`` (the first FE dof) and ``condensation()``
    (the map Z and the independent dofs).
    """

    blocks: Sequence[Any]
    fe_offset: int

    def block_dofs(self, b: int) -> slice:
        """The slice of block b's dofs in the global dof layout."""

    def condensation(self) -> tuple[sp.csr_array, npt.NDArray[np.int64]]:
        """The map Z (``u = Z v``, num_dofs x n_indep) and the global indices of the independent dofs v."""

__all__ = ["GMG_OPTIONS", "GridLevel", "condensed_mg_setup", "galerkin_operators", "grid_prolongation",
           "hybrid_prolongations", "mg_setup", "CondensedLayout"]

#: Options of the GMG-preconditioned condensed solve (names without the KSP prefix); the
#: level count and the interpolations come from :func:`mg_setup`.
GMG_OPTIONS: dict[str, Any] = {
    "ksp_type": "cg",
    "ksp_rtol": 1e-12,
    "pc_type": "mg",
    "pc_mg_galerkin": "none",
    "pc_mg_type": "multiplicative",
    "pc_mg_cycle_type": "v",
    "mg_levels_ksp_type": "chebyshev",
    "mg_levels_ksp_max_it": 2,
    "mg_levels_pc_type": "jacobi",
    "mg_levels_ksp_chebyshev_esteig": "0,0.1,0,1.1",
    "mg_coarse_ksp_type": "preonly",
    "mg_coarse_pc_type": "cholesky",
    "mg_coarse_pc_factor_mat_solver_type": "mumps",
}


def grid_prolongation(ijk: npt.ArrayLike, min_nodes: int = 5
                      ) -> tuple[sp.csr_array, npt.NDArray[np.int64], tuple[bool, bool, bool]]:
    """Trilinear interpolation from the grid of twice the spacing to the nodes ``ijk``.

    Along a coarsened direction node i gets ``1`` from coarse node ``i / 2`` (i even) or
    ``1/2`` from each of ``(i - 1) / 2`` and ``(i + 1) / 2`` (i odd); along a direction with
    fewer than ``min_nodes`` grid lines it keeps its index (weight 1). The weights are the
    tensor products, so every row sums to one and linear fields are reproduced exactly.

    Args:
        ijk: Integer grid indices (N, 3) of the fine nodes (any subset of a grid).
        min_nodes: A direction is coarsened only if the nodes span at least this many grid
            lines along it.

    Returns:
        The scalar prolongation (N, Nc) as CSR, the coarse nodes' grid indices (Nc, 3) on
        the coarse grid (sorted lexicographically) and which directions were coarsened.

    Raises:
        InputError: If ``ijk`` is not an (N, 3) integer array or ``min_nodes < 3``.
    """
    ijk = np.asarray(ijk)
    if ijk.ndim != 2 or ijk.shape[1] != 3 or ijk.shape[0] == 0 or not np.issubdtype(ijk.dtype, np.integer):
        raise InputError(f"grid_prolongation: ijk has shape {ijk.shape} and dtype {ijk.dtype}; expected a "
                         "non-empty (N, 3) integer array of grid indices.")
    if min_nodes < 3:
        raise InputError(f"grid_prolongation: min_nodes = {min_nodes}; a coarsened direction needs at least 3 lines.")
    ijk = ijk.astype(np.int64) - ijk.min(axis=0)
    n = ijk.shape[0]
    span = ijk.max(axis=0) + 1
    coarsen = [bool(s >= min_nodes) for s in span]
    idx = np.empty((3, n, 2), dtype=np.int64)
    w = np.empty((3, n, 2))
    for d in range(3):  # three directions, vectorised over the nodes
        i = ijk[:, d]
        if coarsen[d]:
            odd = (i % 2).astype(bool)
            idx[d, :, 0] = i // 2
            idx[d, :, 1] = i // 2 + odd
            w[d, :, 0] = np.where(odd, 0.5, 1.0)
            w[d, :, 1] = np.where(odd, 0.5, 0.0)
        else:
            idx[d, :, 0] = idx[d, :, 1] = i
            w[d, :, 0], w[d, :, 1] = 1.0, 0.0
    # all 8 corner combinations (a, b, c) of the two candidates per direction
    a, b, c = np.meshgrid([0, 1], [0, 1], [0, 1], indexing="ij")
    a, b, c = a.ravel(), b.ravel(), c.ravel()
    weights = w[0][:, a] * w[1][:, b] * w[2][:, c]  # (n, 8)
    cijk = np.stack([idx[0][:, a], idx[1][:, b], idx[2][:, c]], axis=-1)  # (n, 8, 3)
    keep = weights > 0
    rows = np.broadcast_to(np.arange(n)[:, None], (n, 8))[keep]
    cijk = cijk[keep]
    cspan = cijk.max(axis=0) + 1
    key = (cijk[:, 0] * cspan[1] + cijk[:, 1]) * cspan[2] + cijk[:, 2]
    ukey, cols = np.unique(key, return_inverse=True)
    coarse = np.stack([ukey // (cspan[1] * cspan[2]), (ukey // cspan[2]) % cspan[1], ukey % cspan[2]], axis=-1)
    P = sp.csr_array(sp.coo_array((weights[keep], (rows, cols)), shape=(n, ukey.size)))
    return P, coarse.astype(np.int64), (coarsen[0], coarsen[1], coarsen[2])


@dataclass(frozen=True)
class GridLevel:
    """The dofs of one level of the hierarchy.

    Attributes:
        pd_nodes: Per PD block, the grid indices (n_b, 3) of the level's nodes.
        pd_dofs: Per PD block, the level's dofs ``3 node + component`` among those nodes.
        n_fe: Number of FE dofs (the same on every level, placed last).
        coarsened: Per PD block, the directions coarsened to reach this level (fine: none).
    """

    pd_nodes: tuple[npt.NDArray[np.int64], ...]
    pd_dofs: tuple[npt.NDArray[np.int64], ...]
    n_fe: int
    coarsened: tuple[tuple[bool, bool, bool], ...]

    @property
    def n_pd(self) -> int:
        """Number of PD dofs of the level."""
        return int(sum(d.size for d in self.pd_dofs))

    @property
    def size(self) -> int:
        """Number of dofs of the level (PD + FE)."""
        return self.n_pd + self.n_fe


def _coarsen_level(level: GridLevel, min_nodes: int) -> tuple[sp.csr_array, GridLevel]:
    """The prolongation from the next coarser level to ``level`` and that coarser level."""
    blocks: list[sp.csr_array] = []
    nodes: list[npt.NDArray[np.int64]] = []
    dofs: list[npt.NDArray[np.int64]] = []
    flags: list[tuple[bool, bool, bool]] = []
    for ijk, d in zip(level.pd_nodes, level.pd_dofs):
        if d.size == 0:  # a block without free dofs (every particle tied) stays empty
            blocks.append(sp.csr_array((0, 0)))
            nodes.append(ijk[:0])
            dofs.append(d)
            flags.append((False, False, False))
            continue
        Ps, cijk, fl = grid_prolongation(ijk, min_nodes)
        # per component (3 i + c), restricted to the level's dofs; coarse dofs with no row dropped
        P = sp.csr_array(sp.kron(Ps, sp.identity(3, format="csr"), format="csr")[d])
        used = np.flatnonzero(np.diff(P.tocsc().indptr) > 0)
        blocks.append(sp.csr_array(P[:, used]))
        cn = np.unique(used // 3)
        nodes.append(cijk[cn])
        # the dofs of the coarse level, renumbered on the kept coarse nodes
        dofs.append(3 * np.searchsorted(cn, used // 3) + used % 3)
        flags.append(fl)
    blocks.append(sp.csr_array(sp.identity(level.n_fe, format="csr")))
    P = block_diag_csr(blocks)
    return P, GridLevel(tuple(nodes), tuple(dofs), level.n_fe, tuple(flags))


def hybrid_prolongations(model: CondensedLayout, max_levels: int = 6, coarse_pd_dofs: int = 20_000,
                         min_nodes: int = 5, indep: npt.NDArray[np.int64] | None = None
                         ) -> tuple[list[sp.csr_array], list[GridLevel]]:
    """The GMG prolongations of the condensed system of a coupled model.

    Level 0 is the condensed system's own dof set, in the order of
    :meth:`HybridModel.condensation` (free PD dofs block by block, then the unsupported FE
    dofs). Coarsening stops when the PD part has at most ``coarse_pd_dofs`` dofs, no
    direction can be coarsened any more, or ``max_levels`` levels are reached.

    Args:
        model: The coupled model.
        max_levels: Most levels (fine one included).
        coarse_pd_dofs: Coarsening stops once a level has at most this many PD dofs.
        min_nodes: Fewest grid lines along a direction for it to be coarsened.
        indep: The independent dofs of :meth:`HybridModel.condensation` if already at hand.

    Returns:
        The prolongations ``P_l`` (fine to coarse order: ``P_0`` maps level 1 to level 0) and
        the levels (fine first).

    Raises:
        InputError: If ``max_levels < 2``.
    """
    if max_levels < 2:
        raise InputError(f"hybrid_prolongations: max_levels = {max_levels}; a multigrid needs at least 2 levels.")
    if indep is None:
        _, indep = model.condensation()
    indep = np.asarray(indep, dtype=np.int64)
    nodes, dofs = [], []
    for b, block in enumerate(model.blocks):
        sl = model.block_dofs(b)
        d = indep[(indep >= sl.start) & (indep < sl.stop)] - sl.start
        nodes.append(np.asarray(block.ijk, dtype=np.int64))
        dofs.append(d.astype(np.int64))
    n_fe = int(np.count_nonzero(indep >= model.fe_offset))
    level = GridLevel(tuple(nodes), tuple(dofs), n_fe, tuple((False, False, False) for _ in nodes))
    levels = [level]
    Ps: list[sp.csr_array] = []
    while len(levels) < max_levels and level.n_pd > coarse_pd_dofs:
        P, coarse = _coarsen_level(level, min_nodes)
        if coarse.size >= level.size:  # nothing left to coarsen
            break
        Ps.append(P)
        levels.append(coarse)
        level = coarse
    if not Ps:
        P, coarse = _coarsen_level(level, min_nodes)
        Ps.append(P)
        levels.append(coarse)
    return Ps, levels


def galerkin_operators(A: sp.csr_array, prolongations: Sequence[sp.csr_array]) -> list[sp.csr_array]:
    """The Galerkin coarse operators ``A_{l+1} = P_l^T A_l P_l`` (scipy sparse products).

    Computed here rather than by PETSc's ``pc_mg_galerkin``: for the wide PD stencil (123
    blocks a row for m = 3) PETSc's default symbolic PtAP took 20.6 s on the fine level of
    S2 at dx = 1 against 1.2 s for ``(P^T) (A P)`` with scipy.

    Args:
        A: The fine operator (level 0).
        prolongations: ``P_0, P_1, ...`` (``P_l`` maps level l + 1 onto level l).

    Returns:
        ``[A_1, A_2, ...]`` (CSR), one per prolongation.

    Raises:
        InputError: If the shapes do not chain.
    """
    out: list[sp.csr_array] = []
    Al = sp.csr_array(A)
    for lvl, P in enumerate(prolongations):
        if P.shape[0] != Al.shape[0]:
            raise InputError(f"galerkin_operators: P_{lvl} has {P.shape[0]} rows but level {lvl} has "
                             f"{Al.shape[0]} dofs.")
        Al = sp.csr_array(sp.csr_array(P.T) @ (Al @ P))
        out.append(Al)
    return out


def mg_setup(prolongations: Sequence[sp.csr_array], operators: Sequence[sp.csr_array] | None = None
             ) -> Callable[[Any], None]:
    """A KSP callback that makes the KSP's PC a PCMG with the given prolongations.

    Args:
        prolongations: ``P_0, P_1, ...`` as returned by :func:`hybrid_prolongations`
            (``P_0`` maps level 1 onto the finest level).
        operators: The coarse operators ``A_1, A_2, ...`` (:func:`galerkin_operators`);
            None leaves them to PETSc (then pass ``pc_mg_galerkin`` in the options).

    Returns:
        ``setup(ksp)``, to be called before ``ksp.setFromOptions()`` (see
        :func:`~dolfinx_pdcuf.solvers.solve_linear`'s ``ksp_setup``).

    Raises:
        InputError: If ``operators`` does not hold one matrix per prolongation.
    """
    from dolfinx_pdcuf.solvers import petsc_matrix

    if operators is not None and len(operators) != len(prolongations):
        raise InputError(f"mg_setup: {len(operators)} coarse operators for {len(prolongations)} prolongations; "
                         "expected one per prolongation.")

    def setup(ksp: Any) -> None:
        pc = ksp.getPC()
        pc.setType("mg")
        n = len(prolongations) + 1
        pc.setMGLevels(n)
        # PETSc numbers the levels coarse (0) to fine (n - 1); P_l maps level l + 1 onto l here
        for lvl, P in enumerate(prolongations):
            M = petsc_matrix(P)
            pc.setMGInterpolation(n - 1 - lvl, M)
            M.destroy()  # the PC holds its own reference
        if operators is not None:
            for lvl, A in enumerate(operators):
                M = petsc_matrix(A)
                smoother = pc.getMGCoarseSolve() if lvl == n - 2 else pc.getMGSmoother(n - 2 - lvl)
                smoother.setOperators(M, M)
                M.destroy()

    return setup


def condensed_mg_setup(model: CondensedLayout, Kc: sp.csr_array, indep: npt.NDArray[np.int64],
                       multigrid: Mapping[str, Any] | None = None
                       ) -> tuple[Callable[[Any], None], dict[str, float], list[GridLevel]]:
    """Everything the ``"condensed-gmg"`` route (:func:`~dolfinx_pdcuf.coupling.routes.solve_condensed_gmg`) needs.

    Args:
        model: The coupled model.
        Kc: Its condensed matrix ``Z^T K Z``.
        indep: The independent dofs (:meth:`HybridModel.condensation`).
        multigrid: Keyword arguments of :func:`hybrid_prolongations` (``max_levels``,
            ``coarse_pd_dofs``, ``min_nodes``).

    Returns:
        The KSP callback (:func:`mg_setup`), the times of its phases (``mg_hierarchy``:
        prolongations, ``mg_galerkin``: coarse operators) and the levels.

    Raises:
        InputError: If ``multigrid`` holds an unknown key.
    """
    kw = dict(multigrid or {})
    unknown = set(kw) - {"max_levels", "coarse_pd_dofs", "min_nodes"}
    if unknown:
        raise InputError(f"multigrid options {sorted(unknown)} unknown; expected max_levels, coarse_pd_dofs, "
                         "min_nodes.")
    t0 = time.perf_counter()
    Ps, levels = hybrid_prolongations(model, indep=indep, **kw)
    t1 = time.perf_counter()
    As = galerkin_operators(Kc, Ps)
    t2 = time.perf_counter()
    _log.info("geometric multigrid: %d levels, dofs %s (PD + FE), set up in %.1f s", len(levels),
              " > ".join(f"{lv.n_pd} + {lv.n_fe}" for lv in levels), t2 - t0)
    return mg_setup(Ps, As), {"mg_hierarchy": t1 - t0, "mg_galerkin": t2 - t1}, levels
