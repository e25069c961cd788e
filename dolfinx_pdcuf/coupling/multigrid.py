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
* FE dofs (``fe_coarse``, ``fe_coarse_step`` of :func:`hybrid_prolongations`): the dofs of a
  beam with a nodal (Lagrange) expansion are mapped, per axial node and component (the
  axial nodes are kept), from a coarse section space at one coarsening step. The default is
  ``"LP1"``, the linear / bilinear Lagrange space of the same section mesh (nested in L9,
  L16: the fine nodes get its interpolant), at the last step of the PD hierarchy; Taylor
  beams keep their dofs (TE4 on S2 has 1,395). Measured on S2 at dx = 1 (L9, 43,425
  unsupported FE dofs; benchmarks/bench_gmg_coarse.py, two runs): the coarsest level drops
  from 50,769 to 20,529 dofs, PC set-up + CG from 13.4 / 19.0 s to 10.4 / 12.7 s, with 12
  CG iterations instead of 8. LP1 at the first step took 16 iterations (10.6 / 13.5 s); on
  one more level below the PD ones 10 (9.9 / 18.7 s: that level's smoother set-up and
  sweeps). The Taylor terms TE2 / TE1 at the section nodes, nested as well, are far too
  small a coarse space for the thin walls: more than 80 iterations on S2 at dx = 1, 370
  (TE2) and more than 500 (TE1) at dx = 2, more than 500 for both on S3 at dx = 2, where
  every FE dof kept takes 8.
  ``fe_coarse=None`` keeps every FE dof on every level.

The coarse operators are the Galerkin products ``P^T A P``, computed by a compiled kernel
(:func:`galerkin_operators`, :func:`~dolfinx_pdcuf.native.galerkin_rows`; PETSc's default
PtAP is ten times slower on this stencil);
smoother Chebyshev + Jacobi; CG outside (:data:`GMG_OPTIONS`).

Smoothing (``smoothing=(finest, coarser)`` among the multigrid options,
:func:`multigrid_options`): the Chebyshev sweeps on the finest level and on every coarser
smoothed level, by default :data:`SMOOTHING` = (2, 2). A V-cycle applies the finest operator
``2 finest + 1`` times per CG iteration with CG's own product (one sweep fewer before the
coarse correction, whose guess is zero; the residual; the sweeps after), so moving sweeps to a
cheaper level saves work where the coarse correction, not the fine smoothing, limits the
convergence. Which one does depends on the scene, and no rule we tried tells it beforehand
(one rank; the same model solved in turn with each setting in one process, two or three times
each; benchmarks/bench_gmg_coarse.py):

* full S2 (L9, dx = 1; levels 265,425 > 81,603 > 20,529 dofs): (2, 2) 12 iterations,
  CG 2.33 - 2.51 s; (1, 3) 12, 1.61 - 1.69 s (on two ranks 1.11 - 1.17 against 1.40 - 1.49
  s); (2, 3) 10, 1.76 - 2.04 s; (2, 4) 9.
* against it, on other three-level hierarchies: S3 at dx = 1 (the 4 mm skin, not coarsened
  across) (2, 2) 14 iterations, 2.06 - 2.35 s; (1, 3) 23, 2.54 - 2.86 s. S2 with TE4 beams
  (dx = 1) 8 against 14 iterations, 1.19 - 1.30 against 1.52 - 2.01 s. S2 with zones twice as
  long 12 against 18 iterations, 3.46 - 4.45 against 3.94 - 5.00 s. The S1 bar at dx = 1/3
  13 against 14 iterations, 1.19 - 1.29 against 1.05 - 1.07 s.
* on two-level hierarchies (the quick S2 and S3, dx = 2; S1 at dx = 0.5) the finest level
  is the only smoothed one: one sweep took 11 - 29 iterations against 6 - 17, and longer.

So (2, 2) is the default, and the others are a choice to measure on one's own model.
PETSc's options ``mg_levels_ksp_max_it`` (every level) and ``mg_levels_<l>_ksp_max_it``
(level l, 0 the coarsest) still override it.

The prolongations are grid arithmetic on replicated data (the levels' nodes and dofs, which
every rank finds): :func:`hybrid_prolongation_rows` gives each as a
:class:`LevelProlongation`, which forms the rows asked for, so that on N ranks
:meth:`~dolfinx_pdcuf.coupling.system.CoupledSystem.multigrid` forms only each rank's rows and
those of the ghost columns its rows of the Galerkin products read (no rank holds a whole
prolongation: on the full S2 the first one is 10.7 MB, and a copy of it in the PETSc order was
held beside it on N ranks). :func:`hybrid_prolongations` gives the whole matrices.
:func:`mg_setup` and :func:`condensed_mg_setup` are the serial path (scipy matrices handed to
PETSc) for a condensed matrix at hand; the routes and crack growth use the distributed one.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt
import scipy.linalg
import scipy.sparse as sp
import scipy.sparse.linalg

from dolfinx_pdcuf.cuf.expansions import taylor_exponents
from dolfinx_pdcuf.errors import InputError
from dolfinx_pdcuf.linalg import block_diag_csr, stack_rows
from dolfinx_pdcuf.native import galerkin_rows
from dolfinx_pdcuf.progress import logger as _log


class CondensedLayout(Protocol):
    """What the hierarchy needs of a coupled model: its particle grids and dof layout.

    :class:`~dolfinx_pdcuf.coupling.hybrid.HybridModel` satisfies it: ``blocks`` (each with
    the integer grid indices ``ijk`` of its particles), ``block_dofs(b)`` (the slice of block
    b's dofs in the global layout), ``fe_offset`` (the first FE dof) and ``condensation()``
    (the map Z and the independent dofs); for an FE coarse space also ``beam_model`` (the
    :class:`~dolfinx_pdcuf.cuf.beam_model.BeamModel`: its beams' expansions, dof layouts and
    sections).
    """

    blocks: Sequence[Any]
    fe_offset: int

    def block_dofs(self, b: int) -> slice:
        """The slice of block b's dofs in the global dof layout."""

    def condensation(self) -> tuple[sp.csr_array, npt.NDArray[np.int64]]:
        """The map Z (``u = Z v``, num_dofs x n_indep) and the global indices of the independent dofs v."""

__all__ = ["FE_COARSE_DEFAULT", "FE_COARSE_SPACES", "FE_COARSE_STEP_DEFAULT", "GMG_OPTIONS", "SMOOTHING", "GridLevel",
           "LevelProlongation", "condensed_mg_setup", "galerkin_operators", "galerkin_product", "grid_prolongation",
           "hybrid_prolongation_rows", "hybrid_prolongations", "mg_setup", "multigrid_options", "CondensedLayout"]

#: Options of the GMG-preconditioned condensed solve (names without the KSP prefix); the
#: level count, the interpolations and the sweeps of each level (:data:`SMOOTHING`) come from
#: :func:`mg_setup`.
GMG_OPTIONS: dict[str, Any] = {
    "ksp_type": "cg",
    "ksp_rtol": 1e-12,
    "pc_type": "mg",
    "pc_mg_galerkin": "none",
    "pc_mg_type": "multiplicative",
    "pc_mg_cycle_type": "v",
    "mg_levels_ksp_type": "chebyshev",
    "mg_levels_pc_type": "jacobi",
    "mg_levels_ksp_chebyshev_esteig": "0,0.1,0,1.1",
    # the largest eigenvalue of D^-1 A by 6 steps of CG (Lanczos) instead of PETSc's 10 of GMRES: on
    # the full S2 the PCMG set-up took 0.88 against 1.15 s (its fine level: 4 products fewer), with
    # the same 12 CG iterations; 5 steps of GMRES underestimate it (the PC is then indefinite)
    "mg_levels_esteig_ksp_type": "cg",
    "mg_levels_esteig_ksp_max_it": 6,
    "mg_coarse_ksp_type": "preonly",
    "mg_coarse_pc_type": "cholesky",
    "mg_coarse_pc_factor_mat_solver_type": "mumps",
    # QAMD ordering of the coarse factorisation: on the full S2 (20,529 coarse dofs) its symbolic
    # phase takes 0.07 s against 0.40 s for MUMPS's automatic choice, for 0.45 against 0.37 s of
    # numeric factorisation and the same solves (PETSc log, one run each)
    "mg_coarse_mat_mumps_icntl_7": 6,
}
#: Chebyshev sweeps of the smoother on the finest level and on every coarser smoothed level (the
#: multigrid option ``smoothing``; module notes).
SMOOTHING: tuple[int, int] = (2, 2)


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
    rows, keys, weights, cspan, coarsen = _grid_parents(ijk, min_nodes)
    ukey, cols = np.unique(keys, return_inverse=True)
    P = sp.csr_array(sp.coo_array((weights, (rows, cols.ravel())), shape=(ijk.shape[0], ukey.size)))
    return P, _grid_indices(ukey, cspan), coarsen


def _grid_indices(keys: npt.NDArray[np.int64], cspan: npt.NDArray[np.int64]) -> npt.NDArray[np.int64]:
    """The grid indices (N, 3) of the coarse keys ``(i * cspan_1 + j) * cspan_2 + k`` of :func:`_grid_parents`."""
    return np.stack([keys // (cspan[1] * cspan[2]), (keys // cspan[2]) % cspan[1], keys % cspan[2]],
                    axis=-1).astype(np.int64)


def _grid_parents(ijk: npt.NDArray[np.integer], min_nodes: int, nodes: npt.NDArray[np.int64] | None = None
                  ) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64], npt.NDArray[np.float64],
                             npt.NDArray[np.int64], tuple[bool, bool, bool]]:
    """The coarse parents of grid nodes (:func:`grid_prolongation`'s weights), as entries.

    Args:
        ijk: The grid indices (N, 3) of all the level's nodes (they fix the span, hence what is
            coarsened).
        min_nodes: As in :func:`grid_prolongation`.
        nodes: The nodes whose parents are wanted (default: all), ascending.

    Returns:
        Per entry its position in ``nodes`` (ascending, and per node the parents in increasing
        key: the rows of a sorted CSR), the parent's key ``(i * cspan_1 + j) * cspan_2 + k`` on
        the coarse grid (indices from the level's lowest ones), the weight (positive), then
        ``cspan`` (the coarse grid's extent: every key is below its product) and which
        directions are coarsened.
    """
    ijk = ijk.astype(np.int64) - ijk.min(axis=0)
    span = ijk.max(axis=0) + 1
    coarsen = (bool(span[0] >= min_nodes), bool(span[1] >= min_nodes), bool(span[2] >= min_nodes))
    # a coarsened direction's parents are i // 2 and, for odd i, i // 2 + 1: up to ceil((span - 1) / 2)
    cspan = np.array([s // 2 + 1 if c else s for s, c in zip(span.tolist(), coarsen)], dtype=np.int64)
    sel = ijk if nodes is None else ijk[nodes]
    n = sel.shape[0]
    # per direction: the lower parent, and 1 where the node is odd (two parents, 1/2 each)
    lo = np.empty((n, 3), dtype=np.int64)
    two = np.zeros((n, 3), dtype=np.int64)
    for d in range(3):
        if coarsen[d]:
            lo[:, d] = sel[:, d] // 2
            two[:, d] = sel[:, d] % 2
        else:
            lo[:, d] = sel[:, d]
    count = (1 + two[:, 0]) * (1 + two[:, 1]) * (1 + two[:, 2])
    total = int(count.sum())
    rows = np.repeat(np.arange(n, dtype=np.int64), count)
    # the k-th parent of a node: corner (a, b, c) in lexicographic order among its own corners
    k = np.arange(total, dtype=np.int64) - np.repeat(np.cumsum(count) - count, count)
    t0, t1, t2 = two[rows, 0], two[rows, 1], two[rows, 2]
    c = k % (1 + t2)
    b = (k // (1 + t2)) % (1 + t1)
    a = k // ((1 + t2) * (1 + t1))
    keys = ((lo[rows, 0] + a) * cspan[1] + lo[rows, 1] + b) * cspan[2] + lo[rows, 2] + c
    weights = 0.5 ** (t0 + t1 + t2).astype(np.float64)
    return rows, keys, weights, cspan, coarsen


@dataclass(frozen=True)
class GridLevel:
    """The dofs of one level of the hierarchy.

    Attributes:
        pd_nodes: Per PD block, the grid indices (n_b, 3) of the level's nodes.
        pd_dofs: Per PD block, the level's dofs ``3 node + component`` among those nodes.
        n_fe: Number of FE dofs (placed last; fewer on the levels below an FE coarsening).
        coarsened: Per PD block, the directions coarsened to reach this level (fine: none).
        fe_spaces: Per beam, the section space of the level's FE dofs: the beam's own
            kinematics (e.g. ``"L9"``) until an FE coarsening replaces it (``"TE2"``,
            ``"LP1"``); empty if the hierarchy was built without the beams.
    """

    pd_nodes: tuple[npt.NDArray[np.int64], ...]
    pd_dofs: tuple[npt.NDArray[np.int64], ...]
    n_fe: int
    coarsened: tuple[tuple[bool, bool, bool], ...]
    fe_spaces: tuple[str, ...] = ()

    @property
    def n_pd(self) -> int:
        """Number of PD dofs of the level."""
        return int(sum(d.size for d in self.pd_dofs))

    @property
    def size(self) -> int:
        """Number of dofs of the level (PD + FE)."""
        return self.n_pd + self.n_fe


#: The FE coarse spaces of :func:`hybrid_prolongations` (``fe_coarse``), for beams whose
#: section expansion is nodal (Lagrange: L4, L9, L16, LP<p>): ``"TE1"`` / ``"TE2"`` the Taylor
#: terms (1, x, z / and x^2, xz, z^2) interpolated at the section nodes (nested in the
#: Lagrange space: it holds every polynomial of its degree; the order is lowered to the
#: space's degree, TE2 on L4 is TE1), ``"LP1"`` the linear / bilinear Lagrange space on the
#: same section mesh (nested on straight-sided cells). Taylor and other non-nodal beams keep
#: their dofs.
FE_COARSE_SPACES: tuple[str, ...] = ("TE1", "TE2", "LP1")
#: The defaults of ``fe_coarse`` and ``fe_coarse_step`` of :func:`hybrid_prolongations`: LP1
#: at the last PD coarsening step (the measurements in the module notes).
FE_COARSE_DEFAULT: str | None = "LP1"
FE_COARSE_STEP_DEFAULT: int | None = -1


@dataclass(frozen=True)
class _FESpace:
    """A beam's FE dofs on one level: the section space and the level's dofs in it.

    Attributes:
        name: The section space (``"L9"``, ``"TE2"``, ...).
        M: Its number of terms per axial node.
        degree: Its polynomial degree.
        nodes: (M, 2) section points whose displacements are the coefficients (a nodal
            space), or None (modal: Taylor terms).
        keys: The level's dofs ``(axial node * M + term) * 3 + component``, ascending.
        V: The scalar dolfinx space on the section mesh whose dofs are the terms (nodal
            Lagrange spaces), or None.
    """

    name: str
    M: int
    degree: int
    nodes: npt.NDArray[np.float64] | None
    keys: npt.NDArray[np.int64]
    V: Any = None


def _fe_fine_spaces(beam_model: Any, fe_indep: npt.NDArray[np.int64]) -> list[_FESpace]:
    """Per beam, its own expansion and the independent FE dofs (BeamModel layout) it holds."""
    out = []
    off = beam_model.offsets
    for b, beam in enumerate(beam_model.beams):
        g = fe_indep[(fe_indep >= off[b]) & (fe_indep < off[b + 1])] - off[b]
        ex = beam.expansion
        nodal = ex.nodal and hasattr(ex, "node_coordinates")
        nodes = ex.node_coordinates() if nodal else None
        keys = np.flatnonzero(beam.used)[g].astype(np.int64)  # reduced index -> (node, term, comp) index
        out.append(_FESpace(beam.kinematics, int(beam.M), int(ex.degree), nodes, keys,
                            getattr(ex, "V", None) if nodal else None))
    return out


def _section_prolongation(section: Any, space: _FESpace, kind: str
                          ) -> tuple[sp.csr_array, str, int, int, npt.NDArray[np.float64] | None, Any] | None:
    """The section map E (space.M, Mc) from the coarse space ``kind`` to ``space``'s terms.

    Returns None where ``space`` keeps its dofs (not nodal, or ``kind`` is not smaller).
    Otherwise E, and the coarse space's name, number of terms, degree, nodes (or None) and
    dolfinx space (or None).
    """
    if space.nodes is None:
        return None
    if kind.startswith("TE"):
        N = min(int(kind[2:]), space.degree)
        exps = taylor_exponents(N)
        if exps.shape[0] >= space.M:
            return None
        lo, hi = section.bounding_box()
        s = (space.nodes - 0.5 * (lo + hi)) / np.maximum(0.5 * (hi - lo), 1e-300)  # scaled to [-1, 1]^2
        E = s[:, 0][:, None] ** exps[:, 0] * s[:, 1][:, None] ** exps[:, 1]
        return sp.csr_array(E), f"TE{N}", int(exps.shape[0]), N, None, None
    # "LP1": the degree-1 Lagrange basis of the same section mesh interpolated into the space
    if space.degree <= 1 or space.V is None:
        return None
    from dolfinx import fem

    V1 = fem.functionspace(section.mesh, ("Lagrange", 1))
    E = sp.csr_array(fem.interpolation_matrix(V1, space.V).to_scipy(), copy=True)
    E.data[np.abs(E.data) < 1e-12] = 0.0
    E.eliminate_zeros()
    return E, "LP1", int(E.shape[1]), 1, V1.tabulate_dof_coordinates()[:, :2], V1


def _coarsen_fe(section: Any, space: _FESpace, kind: str | None) -> tuple[sp.csr_array, _FESpace]:
    """The prolongation of one beam's FE dofs from the coarse space ``kind`` and that coarse space.

    Along the axis the coarse dofs keep the axial nodes (identity); per axial node and
    component the fine coefficients are E times the coarse ones. The rows are the level's
    dofs only (supported, tied and joint-slave dofs have none); coarse dofs left without rows
    are dropped, and so are coarse dofs that become linearly dependent on those rows (per
    axial node and component, column-pivoted QR), so the coarse operator stays SPD.
    """
    n = space.keys.size
    res = None if kind is None else _section_prolongation(section, space, kind)
    if res is None:
        return sp.csr_array(sp.identity(n, format="csr")), space
    E, name, Mc, degree, nodes, V = res
    f = space.keys
    node, term, comp = f // (3 * space.M), (f // 3) % space.M, f % 3
    cnt = np.diff(E.indptr)[term]
    at = np.repeat(E.indptr[term] - (np.cumsum(cnt) - cnt), cnt) + np.arange(int(cnt.sum()))
    rows = np.repeat(np.arange(n), cnt)
    ckey = (np.repeat(node, cnt) * Mc + E.indices[at]) * 3 + np.repeat(comp, cnt)
    ukey, cols = np.unique(ckey, return_inverse=True)
    P = sp.csr_array(sp.coo_array((E.data[at], (rows, cols.ravel())), shape=(n, ukey.size)))
    # P is block diagonal over (axial node, component): keep a column basis of every block
    rgroup = node * 3 + comp
    cgroup = (ukey // (3 * Mc)) * 3 + ukey % 3
    keep = []
    Pc = P.tocsc()
    # a group whose columns kept all their rows is E's columns: independent (E is injective)
    complete = np.diff(Pc.indptr) == np.diff(sp.csc_array(E).indptr)[(ukey // 3) % Mc]
    for g in np.unique(cgroup):
        c = np.flatnonzero(cgroup == g)
        if complete[c].all():
            keep.append(c)
            continue
        A = sp.csc_array(Pc[:, c][np.flatnonzero(rgroup == g)])
        G = sp.csc_array(A.T @ A)
        try:  # full column rank: the Gram matrix factorises without pivoting, with sound pivots
            lu = scipy.sparse.linalg.splu(G, permc_spec="NATURAL", diag_pivot_thresh=0.0)
            if np.abs(lu.U.diagonal()).min() > 1e-12 * np.abs(G.diagonal()).max():
                keep.append(c)
                continue
        except RuntimeError:  # exactly singular
            pass
        R, piv = scipy.linalg.qr(A.toarray(), mode="r", pivoting=True)
        d = np.abs(np.diag(R))
        keep.append(c[piv[: int(np.count_nonzero(d > 1e-10 * d[0]))]])
    kept = np.sort(np.concatenate(keep)) if keep else np.zeros(0, dtype=np.int64)
    return sp.csr_array(Pc[:, kept].tocsr()), _FESpace(name, Mc, degree, nodes, ukey[kept], V)


def _pd_entries(ijk: npt.NDArray[np.int64], d: npt.NDArray[np.int64], min_nodes: int
                ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64], npt.NDArray[np.int64], npt.NDArray[np.int64],
                           tuple[bool, bool, bool]]:
    """The entries of the PD prolongation rows of dofs ``d`` (``3 node + component`` of the level's nodes ``ijk``).

    The parents of the dofs' nodes, at the dof level (the same component of each parent): per
    row its weights and coarse keys ``3 * node key + component`` (in the order of the rows of a
    sorted CSR, the parents in increasing key), the entries per row, the coarse grid's extent
    and which directions are coarsened. The entries of kron(grid_prolongation(ijk), I_3)[d],
    formed without the Kronecker product or the row selection.
    """
    node, comp = d // 3, d % 3
    unodes = np.unique(node)
    rows, keys, w, cspan, fl = _grid_parents(ijk, min_nodes, unodes)
    # per node its entries: start and count; per dof the entries of its node
    nstart = np.searchsorted(rows, np.arange(unodes.size + 1))
    at = np.searchsorted(unodes, node)
    cnt = (nstart[1:] - nstart[:-1])[at]
    e = np.repeat(nstart[:-1][at] - (np.cumsum(cnt) - cnt), cnt) + np.arange(int(cnt.sum()))
    return w[e], 3 * keys[e] + np.repeat(comp, cnt), cnt, cspan, fl


def _entries_csr(w: npt.NDArray[np.float64], ckey: npt.NDArray[np.int64], cnt: npt.NDArray[np.int64],
                 used: npt.NDArray[np.int64]) -> sp.csr_array:
    """The rows of :func:`_pd_entries` as CSR, each coarse key's column its position among ``used`` (sorted)."""
    indptr = np.concatenate([[0], np.cumsum(cnt)])
    return sp.csr_array((w, np.searchsorted(used, ckey), indptr), shape=(cnt.size, used.size))


class _PDRows:
    """One PD block of a prolongation, its rows formed on demand for any of the level's dofs.

    Holds the level's nodes and dofs and the coarse dofs' keys (sorted: a coarse dof's column
    is its position among them), not the matrix: :meth:`rows` forms the rows asked for, the
    same to the bit as those rows of the whole (:func:`_pd_entries`).
    """

    __slots__ = ("_whole", "dofs", "ijk", "min_nodes", "used")

    def __init__(self, ijk: npt.NDArray[np.int64], dofs: npt.NDArray[np.int64], min_nodes: int,
                 used: npt.NDArray[np.int64], whole: sp.csr_array | None = None) -> None:
        self.ijk, self.dofs, self.min_nodes, self.used = ijk, dofs, min_nodes, used
        self._whole = whole  # every row, formed with the numbering; handed out (and let go) by rows()

    @property
    def shape(self) -> tuple[int, int]:
        return (int(self.dofs.size), int(self.used.size))

    def rows(self, sel: npt.NDArray[np.int64] | None = None) -> sp.csr_array:
        """The rows of the block's dofs at positions ``sel`` (all if None), in that order."""
        if sel is None and self._whole is not None:
            whole, self._whole = self._whole, None
            return whole
        d = self.dofs if sel is None else self.dofs[sel]
        if d.size == 0:
            return sp.csr_array((0, self.used.size))
        w, ckey, cnt, _, _ = _pd_entries(self.ijk, d, self.min_nodes)
        return _entries_csr(w, ckey, cnt, self.used)


def _used_keys(ckey: npt.NDArray[np.int64], cspan: npt.NDArray[np.int64]) -> npt.NDArray[np.int64]:
    """The distinct coarse dof keys among ``ckey``, ascending: the coarse grid's box marked (a sparse box,
    a zone far from a grid block: sorted keys instead).
    """
    box = 3 * int(np.prod(cspan))
    if box <= 16 * ckey.size + 1024:
        mark = np.zeros(box, dtype=bool)
        mark[ckey] = True
        return np.flatnonzero(mark)
    return np.unique(ckey)


def _coarsen_pd_rows(level: GridLevel, min_nodes: int, keep: bool = False) -> tuple[list[_PDRows], GridLevel]:
    """The PD blocks of the prolongation from the next coarser level to ``level`` (their rows on
    demand, :class:`_PDRows`), and that coarser level (with the FE dofs of ``level``).

    The coarse dofs are the parents that some dof of the level has; they are numbered in the
    order of their keys, found by marking the coarse grid's box (a sparse box, a zone far from
    a grid block: sorted keys instead). With ``keep`` each block also keeps the rows of all its
    dofs, formed with the numbering, for its first ``rows()`` (one rank: no entries formed twice).
    """
    blocks: list[_PDRows] = []
    nodes: list[npt.NDArray[np.int64]] = []
    dofs: list[npt.NDArray[np.int64]] = []
    flags: list[tuple[bool, bool, bool]] = []
    for ijk, d in zip(level.pd_nodes, level.pd_dofs):
        if d.size == 0:  # a block without free dofs (every particle tied) stays empty
            blocks.append(_PDRows(ijk, d, min_nodes, np.empty(0, dtype=np.int64)))
            nodes.append(ijk[:0])
            dofs.append(d)
            flags.append((False, False, False))
            continue
        whole = None
        if keep:  # the entries of every row, for the numbering and the rows at once
            w, ckey, cnt, cspan, fl = _pd_entries(ijk, d, min_nodes)
            used = _used_keys(ckey, cspan)
            whole = _entries_csr(w, ckey, cnt, used)
            del w, ckey
        else:  # the numbering only: each node's parents once, marked for the components its dofs have
            node, comp = d // 3, d % 3
            unodes = np.unique(node)
            prow, pkey, _, cspan, fl = _grid_parents(ijk, min_nodes, unodes)
            has = np.zeros((unodes.size, 3), dtype=bool)
            has[np.searchsorted(unodes, node), comp] = True
            used = _used_keys(np.concatenate([3 * pkey[has[prow, c]] + c for c in range(3)]), cspan)
            del prow, pkey, has
        blocks.append(_PDRows(ijk, d, min_nodes, used, whole))
        cnode = used // 3
        keep_node = np.concatenate([[True], cnode[1:] != cnode[:-1]])
        cn_keys = cnode[keep_node]  # the coarse nodes that keep a dof, ascending
        nodes.append(_grid_indices(cn_keys, cspan))
        # the dofs of the coarse level, renumbered on the kept coarse nodes
        dofs.append((3 * (np.cumsum(keep_node) - 1) + used % 3).astype(np.int64))
        flags.append(fl)
    return blocks, GridLevel(tuple(nodes), tuple(dofs), level.n_fe, tuple(flags), level.fe_spaces)


def _coarsen_pd(level: GridLevel, min_nodes: int) -> tuple[list[sp.csr_array], GridLevel]:
    """The PD blocks of the prolongation from the next coarser level to ``level`` (whole), and
    that coarser level (with the FE dofs of ``level``): :func:`_coarsen_pd_rows`, every row formed.
    """
    blocks, coarse = _coarsen_pd_rows(level, min_nodes, keep=True)
    return [b.rows() for b in blocks], coarse


class LevelProlongation:
    """A prolongation of the hierarchy (:func:`hybrid_prolongation_rows`) whose rows are formed on demand.

    ``diag(PD blocks..., FE block)``: the PD blocks hold the grid rule, not the matrix
    (:class:`_PDRows`), the FE block is small and held. A rank forms only the rows it reads
    (its own dofs' and its ghosts'), not the whole prolongation, which every rank held before:
    on the full S2 10.7 MB for the first level, and a copy in the PETSc order beside it on N ranks.

    Attributes:
        shape: ``(fine dofs, coarse dofs)``.
    """

    def __init__(self, parts: Sequence[_PDRows | sp.csr_array]) -> None:
        self._parts = list(parts)
        self._r0 = np.cumsum([0] + [p.shape[0] for p in self._parts])
        self._c0 = np.cumsum([0] + [p.shape[1] for p in self._parts])
        self.shape = (int(self._r0[-1]), int(self._c0[-1]))

    def rows(self, sel: npt.ArrayLike | None = None) -> sp.csr_array:
        """The rows ``sel`` (fine dofs, any order; all if None) as CSR, the same to the bit as those of the whole."""
        whole = [(p.rows() if isinstance(p, _PDRows) else p) for p in self._parts] if sel is None else None
        if whole is not None:
            return block_diag_csr(whole)
        sel = np.asarray(sel, dtype=np.int64).ravel()
        if sel.size and (sel.min() < 0 or sel.max() >= self.shape[0]):
            raise ValueError(f"LevelProlongation.rows: rows outside [0, {self.shape[0]})")
        order = np.argsort(sel, kind="stable")
        s = sel[order]
        pieces = []
        for b, part in enumerate(self._parts):
            i0, i1 = np.searchsorted(s, [self._r0[b], self._r0[b + 1]])
            loc = s[i0:i1] - self._r0[b]
            M = part.rows(loc) if isinstance(part, _PDRows) else sp.csr_array(part[loc])
            pieces.append((M, int(self._c0[b])))
        out = stack_rows(pieces, self.shape[1])
        if np.any(order != np.arange(order.size)):  # back to the order asked for
            inv = np.empty_like(order)
            inv[order] = np.arange(order.size)
            out = sp.csr_array(out[inv])
        return out


def hybrid_prolongations(model: CondensedLayout, max_levels: int = 6, coarse_pd_dofs: int = 20_000,
                         min_nodes: int = 5, indep: npt.NDArray[np.int64] | None = None,
                         fe_coarse: str | None = FE_COARSE_DEFAULT,
                         fe_coarse_step: int | None = FE_COARSE_STEP_DEFAULT,
                         ) -> tuple[list[sp.csr_array], list[GridLevel]]:
    """The GMG prolongations of the condensed system of a coupled model, as matrices.

    :func:`hybrid_prolongation_rows` (the same arguments) with every row formed; the
    distributed multigrid forms only each rank's rows instead.
    """
    Ps, levels = hybrid_prolongation_rows(model, max_levels=max_levels, coarse_pd_dofs=coarse_pd_dofs,
                                          min_nodes=min_nodes, indep=indep, fe_coarse=fe_coarse,
                                          fe_coarse_step=fe_coarse_step, keep_rows=True)
    return [P.rows() for P in Ps], levels


def hybrid_prolongation_rows(model: CondensedLayout, max_levels: int = 6, coarse_pd_dofs: int = 20_000,
                             min_nodes: int = 5, indep: npt.NDArray[np.int64] | None = None,
                             fe_coarse: str | None = FE_COARSE_DEFAULT,
                             fe_coarse_step: int | None = FE_COARSE_STEP_DEFAULT, keep_rows: bool = False,
                             ) -> tuple[list[LevelProlongation], list[GridLevel]]:
    """The GMG prolongations of the condensed system of a coupled model, their rows formed on demand.

    Level 0 is the condensed system's own dof set, in the order of
    :meth:`HybridModel.condensation` (free PD dofs block by block, then the unsupported FE
    dofs). The PD part is coarsened until it has at most ``coarse_pd_dofs`` dofs, no
    direction can be coarsened any more, or ``max_levels`` levels are reached. The FE dofs
    are kept at every coarsening step but one, ``fe_coarse_step``, which maps them from the
    FE coarse space ``fe_coarse`` (:data:`FE_COARSE_SPACES`); the levels below it hold the
    coarse FE dofs.

    Args:
        model: The coupled model (with ``beam_model``, the beams, unless ``fe_coarse`` is None).
        max_levels: Most levels (fine one included).
        coarse_pd_dofs: Coarsening stops once a level has at most this many PD dofs.
        min_nodes: Fewest grid lines along a direction for it to be coarsened.
        indep: The independent dofs of :meth:`HybridModel.condensation` if already at hand.
        fe_coarse: The FE coarse space, ``"LP1"``, ``"TE2"`` or ``"TE1"``; None keeps every FE
            dof on every level.
        fe_coarse_step: The coarsening step that takes it: 0 the first (level 0 -> 1), -1 the
            last step of the PD hierarchy (into its coarsest level); None, or a step at or past
            the number of PD steps, adds one more level below the PD hierarchy with its
            coarsest PD dofs and the FE coarse space (if ``max_levels`` leaves room, else the
            last step takes it).
        keep_rows: Keep every row formed with each level's numbering for the first ``P.rows()``
            (where all rows are wanted, e.g. on one rank: the entries are not formed twice);
            without, a prolongation holds only its grid rule until rows are asked for.

    Returns:
        The prolongations ``P_l`` (fine to coarse order: ``P_0`` maps level 1 to level 0;
        :class:`LevelProlongation`: ``P.rows(dofs)`` the rows of some fine dofs, ``P.rows()``
        all) and the levels (fine first).

    Raises:
        InputError: If ``max_levels < 2``, ``fe_coarse`` names an unknown space,
            ``fe_coarse_step`` is not an integer, or the model has no ``beam_model`` for
            ``fe_coarse``.
    """
    if max_levels < 2:
        raise InputError(f"hybrid_prolongations: max_levels = {max_levels}; a multigrid needs at least 2 levels.")
    kind = fe_coarse.strip().upper() if isinstance(fe_coarse, str) else fe_coarse
    if kind is not None and kind not in FE_COARSE_SPACES:
        raise InputError(f"hybrid_prolongations: fe_coarse={fe_coarse!r}; expected None or one of "
                         f"{list(FE_COARSE_SPACES)}.")
    if fe_coarse_step is not None and (isinstance(fe_coarse_step, bool)
                                       or not isinstance(fe_coarse_step, (int, np.integer))):
        raise InputError(f"hybrid_prolongations: fe_coarse_step={fe_coarse_step!r}; expected an integer (0: the "
                         "first coarsening step, -1: the last one) or None (one more level below the PD ones).")
    if indep is None:
        _, indep = model.condensation()
    indep = np.asarray(indep, dtype=np.int64)
    nodes, dofs = [], []
    for b, block in enumerate(model.blocks):
        sl = model.block_dofs(b)
        d = indep[(indep >= sl.start) & (indep < sl.stop)] - sl.start
        nodes.append(np.asarray(block.ijk, dtype=np.int64))
        dofs.append(d.astype(np.int64))
    fe_indep = indep[indep >= model.fe_offset] - model.fe_offset
    beam_model = getattr(model, "beam_model", None)
    spaces: list[_FESpace] | None = None
    if kind is not None:
        if beam_model is None:
            raise InputError(f"hybrid_prolongations: fe_coarse={fe_coarse!r} needs the model's beams "
                             "(model.beam_model); pass fe_coarse=None for a layout without them.")
        spaces = _fe_fine_spaces(beam_model, fe_indep)
    names = tuple(c.name for c in spaces) if spaces is not None else ()
    level = GridLevel(tuple(nodes), tuple(dofs), int(fe_indep.size), tuple((False, False, False) for _ in nodes),
                      names)
    # the PD hierarchy, the FE dofs kept
    levels = [level]
    pd_blocks: list[list[_PDRows | sp.csr_array]] = []
    while len(levels) < max_levels and level.n_pd > coarse_pd_dofs:
        blocks, coarse = _coarsen_pd_rows(level, min_nodes, keep_rows)
        if coarse.size >= level.size:  # nothing left to coarsen
            break
        pd_blocks.append(blocks)
        levels.append(coarse)
        level = coarse
    if not pd_blocks:
        blocks, coarse = _coarsen_pd_rows(level, min_nodes, keep_rows)
        pd_blocks.append(blocks)
        levels.append(coarse)
    # the FE coarse space at one step
    fe_blocks: list[sp.csr_array | None] = [None] * len(pd_blocks)
    if spaces is not None:
        n = len(pd_blocks)
        k = n if fe_coarse_step is None else int(fe_coarse_step)
        k = max(k + n, 0) if k < 0 else min(k, n if len(levels) < max_levels else n - 1)
        parts = [_coarsen_fe(beam.section, c, kind) for beam, c in zip(beam_model.beams, spaces)]
        n_fe = int(sum(c.keys.size for _, c in parts))
        if n_fe < levels[k].n_fe:  # else no beam has a smaller coarse space: FE dofs kept
            if k == n:  # one more level: the coarsest PD dofs and the FE coarse space
                last = levels[-1]
                pd_blocks.append([sp.csr_array(sp.identity(d.size, format="csr")) for d in last.pd_dofs])
                fe_blocks.append(None)
                levels.append(dataclasses.replace(last, coarsened=tuple((False, False, False) for _ in last.pd_dofs)))
            fe_blocks[k] = block_diag_csr([P for P, _ in parts])
            coarse_names = tuple(c.name for _, c in parts)
            for lvl in range(k + 1, len(levels)):
                levels[lvl] = dataclasses.replace(levels[lvl], n_fe=n_fe, fe_spaces=coarse_names)
    Ps = []
    for lvl, (blocks, fe) in enumerate(zip(pd_blocks, fe_blocks)):
        fe = sp.csr_array(sp.identity(levels[lvl].n_fe, format="csr")) if fe is None else fe
        Ps.append(LevelProlongation([*blocks, fe]))
    return Ps, levels


def galerkin_product(A_rows: sp.csr_array, P: sp.csr_array, P_rows: sp.csr_array | None = None) -> sp.csr_array:
    """``P_rows^T A_rows P``: the Galerkin product of some rows of A (all: ``P_rows = P``).

    Formed as ``(P_rows^T A_rows) P`` row by row of the result by the compiled
    :func:`~dolfinx_pdcuf.native.galerkin_rows`: the products of scipy's ``(R A) P``, which was
    faster here than ``R (A P)`` (the same 38 M nonzeros of the intermediate on the fine level of
    the full S2), but the intermediate is never held and every row comes out sorted. On that
    level (Kc of 63.7 M nonzeros, P of 3 a row): 0.65 - 0.84 s against 1.05 - 1.09 s for scipy
    plus 0.16 - 0.17 s to sort its rows. PETSc's MatPtAP took 2.3 s ("rap") and 8.6 s
    ("scalable").
    """
    R = sp.csr_array((P if P_rows is None else P_rows).T)
    return galerkin_rows(R, [(A_rows, P)], P.shape[1])


def galerkin_operators(A: sp.csr_array, prolongations: Sequence[sp.csr_array]) -> list[sp.csr_array]:
    """The Galerkin coarse operators ``A_{l+1} = P_l^T A_l P_l`` (:func:`galerkin_product`).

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
        Al = galerkin_product(Al, P)
        out.append(Al)
    return out


def mg_setup(prolongations: Sequence[Any], operators: Sequence[Any] | None = None,
             smoothing: tuple[int, int] = SMOOTHING) -> Callable[[Any], None]:
    """A KSP callback that makes the KSP's PC a PCMG with the given prolongations.

    Args:
        prolongations: ``P_0, P_1, ...`` as returned by :func:`hybrid_prolongations`
            (``P_0`` maps level 1 onto the finest level): scipy matrices (serial) or PETSc
            Mats (distributed ones, :meth:`~dolfinx_pdcuf.coupling.system.CoupledSystem.multigrid`).
        operators: The coarse operators ``A_1, A_2, ...`` (:func:`galerkin_operators`), scipy
            or PETSc as the prolongations; None leaves them to PETSc (then pass
            ``pc_mg_galerkin`` in the options).
        smoothing: The smoother's sweeps on the finest level and on the coarser smoothed
            ones (module notes; checked by :func:`multigrid_options`). Set before the
            options are read, so ``mg_levels_ksp_max_it`` overrides them.

    Returns:
        ``setup(ksp)``, to be called before ``ksp.setFromOptions()`` (see
        :func:`~dolfinx_pdcuf.solvers.solve_linear`'s ``ksp_setup``).

    Raises:
        InputError: If ``operators`` does not hold one matrix per prolongation.
    """
    from petsc4py import PETSc

    from dolfinx_pdcuf.solvers import petsc_matrix

    if operators is not None and len(operators) != len(prolongations):
        raise InputError(f"mg_setup: {len(operators)} coarse operators for {len(prolongations)} prolongations; "
                         "expected one per prolongation.")

    def setup(ksp: Any) -> None:
        pc = ksp.getPC()
        pc.setType("mg")
        n = len(prolongations) + 1
        pc.setMGLevels(n)

        def handed(M: Any, set_it: Callable[[Any], None]) -> None:
            """Give M to the PC; a scipy matrix is copied into PETSc, and that copy let go (the PC holds it)."""
            if isinstance(M, PETSc.Mat):
                set_it(M)
                return
            Mp = petsc_matrix(M)
            set_it(Mp)
            Mp.destroy()

        # PETSc numbers the levels coarse (0) to fine (n - 1); P_l maps level l + 1 onto l here
        for lvl, P in enumerate(prolongations):
            handed(P, lambda M, lvl=lvl: pc.setMGInterpolation(n - 1 - lvl, M))
        if operators is not None:
            for lvl, A in enumerate(operators):
                smoother = pc.getMGCoarseSolve() if lvl == n - 2 else pc.getMGSmoother(n - 2 - lvl)
                handed(A, lambda M, smoother=smoother: smoother.setOperators(M, M))
        for lvl in range(1, n):  # the smoothed levels, the finest n - 1
            pc.getMGSmoother(lvl).setTolerances(max_it=smoothing[0] if lvl == n - 1 else smoothing[1])

    return setup


def multigrid_options(multigrid: Mapping[str, Any] | None) -> tuple[dict[str, Any], tuple[int, int]]:
    """The route's ``multigrid`` options, checked: the keyword arguments of :func:`hybrid_prolongations` and
    the smoothing (:data:`SMOOTHING` unless given).

    Raises:
        InputError: For a key that is neither a parameter of :func:`hybrid_prolongations` nor
            ``smoothing``, or a smoothing that is not two whole numbers of sweeps >= 1.
    """
    import inspect

    kw = dict(multigrid or {})
    known = sorted(set(inspect.signature(hybrid_prolongations).parameters) - {"model", "indep"}) + ["smoothing"]
    unknown = set(kw) - set(known)
    if unknown:
        raise InputError(f"multigrid options {sorted(unknown)} unknown; expected {', '.join(known)}.")
    smoothing = kw.pop("smoothing", SMOOTHING)
    try:
        pair = tuple(smoothing)
    except TypeError:
        pair = ()
    if len(pair) != 2 or not all(isinstance(k, (int, np.integer)) and not isinstance(k, bool) and k >= 1
                                 for k in pair):
        raise InputError(f"multigrid smoothing = {smoothing!r}; expected two whole numbers >= 1, the Chebyshev "
                         f"sweeps on the finest level and on the coarser ones, e.g. {SMOOTHING}.")
    return kw, (int(pair[0]), int(pair[1]))


def condensed_mg_setup(model: CondensedLayout, Kc: sp.csr_array, indep: npt.NDArray[np.int64],
                       multigrid: Mapping[str, Any] | None = None
                       ) -> tuple[Callable[[Any], None], dict[str, float], list[GridLevel]]:
    """Everything the ``"condensed-gmg"`` route (:func:`~dolfinx_pdcuf.coupling.routes.solve_condensed_gmg`) needs.

    Args:
        model: The coupled model.
        Kc: Its condensed matrix ``Z^T K Z``.
        indep: The independent dofs (:meth:`HybridModel.condensation`).
        multigrid: Keyword arguments of :func:`hybrid_prolongations` (``max_levels``,
            ``coarse_pd_dofs``, ``min_nodes``, ``fe_coarse``, ``fe_coarse_step``) and
            ``smoothing`` (:func:`mg_setup`).

    Returns:
        The KSP callback (:func:`mg_setup`), the times of its phases (``mg_hierarchy``:
        prolongations, ``mg_galerkin``: coarse operators) and the levels.

    Raises:
        InputError: If ``multigrid`` holds an unknown key or a bad smoothing (:func:`multigrid_options`).
    """
    kw, smoothing = multigrid_options(multigrid)
    t0 = time.perf_counter()
    Ps, levels = hybrid_prolongations(model, indep=indep, **kw)
    t1 = time.perf_counter()
    As = galerkin_operators(Kc, Ps)
    t2 = time.perf_counter()
    _log.info("geometric multigrid: %d levels, dofs %s (PD + FE), set up in %.1f s", len(levels),
              " > ".join(f"{lv.n_pd} + {lv.n_fe}" for lv in levels), t2 - t0)
    return mg_setup(Ps, As, smoothing), {"mg_hierarchy": t1 - t0, "mg_galerkin": t2 - t1}, levels
