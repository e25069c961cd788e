"""Cross-section expansions F_tau(x, z) of the Carrera Unified Formulation.

u(x, y, z) = F_tau(x, z) N_i(y) u_{tau i}. All families implement the :class:`Expansion`
protocol, so beam assembly, supports, joints, ties and output never ask which one they have:

* :class:`LagrangeExpansion` (LE): F_tau is the nodal basis of a scalar dolfinx Lagrange
  space on the section mesh (L3/L6/L4/L9/L16); the unknowns are displacements of the
  section nodes.
* :class:`LagrangePExpansion` (LP-p): the same on the section mesh as it is, with the degree p
  free (p-refinement; GLL-warped nodes).
* :class:`HierarchicalLegendreExpansion` (HL-p): the trunk (serendipity) space of the
  hierarchical Legendre expansions on a quadrilateral section mesh; local to the cells but
  not nodal.
* :class:`TaylorExpansion` (TE-N): the span of the monomials x^a z^b, a + b <= N,
  M = (N+1)(N+2)/2. Its section integrals are Gauss quadratures on the cells of the same
  dolfinx section mesh, mapped by the mesh's coordinate element and exact for the degree 2N
  of the products on straight-sided cells (triangles, parallelograms): S_TE = sum_c R_c, so
  any cell subset (segment, material) is a sum. Raw monomials in physical units are hopeless
  at high N (x^14 in mm); by default the terms are products of Legendre polynomials
  P_a(xi) P_b(zeta) in coordinates scaled to the section's bounding box, which span exactly
  the same space and stay well conditioned up to N = 20 and beyond.

Section integrals are returned as ``S[p][q] = int F_s^{(p)} F_tau^{(q)} dOmega`` (rows s:
test term, columns tau: trial term), p, q in {0: value, 1: d/dx, 2: d/dz}.

Kinematics names (``"TE4"``, ``"L9"``, ``"LE"``) are looked up in one registry
(:func:`register_expansion`, :func:`make_expansion`); beams, scenes, joints, the command line
and sweeps take every registered name. A new expansion is one class implementing
:class:`Expansion` (subclass it to inherit the defaults of its optional members) and one
call::

    register_expansion("MYX", lambda section, order: MyExpansion(section, order),
                       ordered=True)                      # "MYX3", "MYX5", ...
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt
import scipy.sparse as sp

from dolfinx_pdcuf.cuf.section import CrossSection
from dolfinx_pdcuf.errors import InputError, OutsideDomainError, ResourceError
from dolfinx_pdcuf.registry import Registry

__all__ = [
    "Expansion",
    "ExpansionKind",
    "HierarchicalLegendreExpansion",
    "LagrangeExpansion",
    "LagrangePExpansion",
    "SectionIntegrals",
    "TaylorExpansion",
    "expansion_kind",
    "expansion_names",
    "make_expansion",
    "missing_members",
    "register_expansion",
    "unregister_expansion",
]


@dataclass(frozen=True)
class SectionIntegrals:
    """The nine section matrices of a cell subset.

    Attributes:
        S: ``S[p][q]`` (M, M) with entries int F_s^{(p)} F_tau^{(q)}, p, q in {0, 1, 2} for
           (value, d/dx, d/dz); scipy sparse for LE, dense numpy for TE.
    """

    S: tuple[tuple[object, object, object], ...]


@runtime_checkable
class Expansion(Protocol):
    """What beams, supports, joints, ties and output need of a cross-section expansion.

    Any class with these members is an expansion. :attr:`nodal`,
    :attr:`admits_poisson_correction` and :meth:`symmetry_terms` have defaults here (not
    nodal, no Poisson correction, no symmetry support): a class that subclasses
    ``Expansion`` explicitly inherits them and needs to write only the others.
    """

    section: CrossSection

    @property
    def name(self) -> str:
        """Name of the kinematics (e.g. ``"TE4"``, ``"L9"``)."""
        ...

    @property
    def M(self) -> int:
        """Number of expansion terms."""
        ...

    @property
    def degree(self) -> int:
        """Polynomial degree of the terms on each section cell (sets quadrature rules)."""
        ...

    def integrals(self, cells: npt.NDArray[np.int32]) -> SectionIntegrals:
        """Section matrices over a subset of the section cells."""
        ...

    def term_integrals(self, cells: npt.NDArray[np.int32]) -> npt.NDArray[np.float64]:
        """(M,) int F_tau dOmega over a subset of cells."""
        ...

    def support(self, cells: npt.NDArray[np.int32]) -> npt.NDArray[np.bool_]:
        """(M,) which terms are not identically zero on the given cells."""
        ...

    def evaluate(self, xz: npt.ArrayLike, derivatives: bool = False,
                 cells: npt.NDArray[np.int32] | None = None) -> list[sp.csr_array]:
        """F_tau (and d/dx, d/dz) at points: a list of 1 or 3 sparse (n, M) matrices.

        Raises :class:`~dolfinx_pdcuf.errors.OutsideDomainError` for a point outside the
        section (or outside ``cells`` when given).
        """
        ...

    def constant_coefficients(self) -> npt.NDArray[np.float64]:
        """(M,) coefficients a with sum_tau a_tau F_tau = 1 (a rigid translation)."""
        ...

    @property
    def nodal(self) -> bool:
        """Whether the terms are the nodal basis of a Lagrange space on the section mesh.

        True (LE): each term is a piecewise polynomial of :attr:`degree` on the section cells,
        nonzero on the cells around one section node, and its coefficients are that node's
        displacements; the Gram matrix int F_s F_tau is a mass matrix (conditioned like the
        mesh) and point evaluations are sparse. False (TE; the default): every term is one
        polynomial of :attr:`degree` over the whole section, so output must resolve that
        degree across the section, and at high degree the terms can become numerically
        dependent on thin walls (:meth:`~dolfinx_pdcuf.cuf.beam.Beam.term_conditioning`).
        """
        return False

    @property
    def admits_poisson_correction(self) -> bool:
        """Whether the reduced, Poisson-locking-corrected material law suits these kinematics.

        True only where the in-plane section strains are too poor for the full 3D law (TE1,
        TE2: constant or linear in-plane strains lock in bending); the reduced law would leave
        zero-energy modes in richer kinematics. Default False.
        """
        return False

    def symmetry_terms(self, axis: int, value: float) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]]:
        """Terms to fix for symmetry about the section line ``(x, z)[axis] = value``.

        The displacement component normal to the plane must be odd about it, the two others
        even (a frictionless roller).

        Args:
            axis: 0 for the plane x = value, 1 for the plane z = value.
            value: the plane's position.

        Returns:
            ``(normal, in_plane)``: term indices whose coefficients are fixed to zero in the
            normal component and in each of the two other components.

        Raises:
            InputError: If the expansion cannot impose this symmetry (the default: not
                implemented; LE: no section node on the line; TE: a line off the centre of
                the terms).
        """
        raise InputError(
            f"Symmetry supports are not implemented for the {self.name} expansion ({type(self).__name__}); "
            "give it a symmetry_terms(axis, value) method, or model the whole section with Clamp/FixDofs.")


# --------------------------------------------------------------------------- memory
def available_memory() -> float:
    """Bytes of memory available to this process now.

    ``MemAvailable`` of /proc/meminfo on Linux, else the physical memory; infinity when
    neither can be read.
    """
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) * 1024.0
    except OSError:
        pass
    try:
        import os

        return float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        return float("inf")


def require_memory(nbytes: float, what: str, fix: str) -> None:
    """Raise :class:`~dolfinx_pdcuf.errors.ResourceError` before allocating ``nbytes`` that the
    machine does not have (more than 90 % of :func:`available_memory`), with the estimate.

    Args:
        nbytes: estimated bytes of the allocation.
        what: what would be allocated (for the message).
        fix: how to make it smaller.
    """
    avail = available_memory()
    if nbytes > 0.9 * avail:
        raise ResourceError(
            f"{what} needs about {nbytes / 2**30:.3g} GB, but {avail / 2**30:.3g} GB of memory are available; "
            f"{fix}.")


# --------------------------------------------------------------------------- forms
class _SectionForms:
    """Compiled dolfinx forms for the section integrals of a scalar Lagrange space.

    A DG0 indicator ``chi`` selects the cells, so one compilation serves every subset
    (beam segments, materials).
    """

    def __init__(self, section: CrossSection, degree: int, element=None,
                 quadrature_degree: int | None = None) -> None:
        import ufl
        from dolfinx import fem

        msh = section.mesh
        # ``element``: a basix.ufl element (LP, HL); default the equispaced Lagrange element of ``degree``.
        self.V = fem.functionspace(msh, ("Lagrange", degree) if element is None else element)
        Q = fem.functionspace(msh, ("DG", 0))
        self.chi = fem.Function(Q)
        u, v = ufl.TrialFunction(self.V), ufl.TestFunction(self.V)
        d = [lambda w: w, lambda w: w.dx(0), lambda w: w.dx(1)]
        dx = ufl.dx if quadrature_degree is None else ufl.dx(metadata={"quadrature_degree": int(quadrature_degree)})
        self._pairs = [(p, q) for p in range(3) for q in range(p, 3)]
        self._bilinear = fem.form([self.chi * d[q](u) * d[p](v) * dx for p, q in self._pairs])
        self._linear = fem.form(self.chi * v * dx)
        self._ncells = msh.topology.index_map(2).size_local

    def set_cells(self, cells: npt.NDArray[np.int32]) -> None:
        vals = np.zeros(self._ncells)
        vals[cells] = 1.0
        # DG0 dofs coincide with cells in serial (one dof per cell, cell order).
        dm = self.chi.function_space.dofmap.list[:, 0]
        self.chi.x.array[dm] = vals
        self.chi.x.scatter_forward()

    def matrices(self, cells: npt.NDArray[np.int32]) -> list[list[sp.csr_array]]:
        from dolfinx import fem

        self.set_cells(cells)
        S: list[list[sp.csr_array | None]] = [[None] * 3 for _ in range(3)]
        for (p, q), f in zip(self._pairs, self._bilinear):
            A = sp.csr_array(fem.assemble_matrix(f).to_scipy())
            S[p][q] = A
            if p != q:
                S[q][p] = sp.csr_array(A.T)
        return S  # type: ignore[return-value]

    def vector(self, cells: npt.NDArray[np.int32]) -> npt.NDArray[np.float64]:
        from dolfinx import fem

        self.set_cells(cells)
        b = fem.assemble_vector(self._linear)
        return np.array(b.array[: self.V.dofmap.index_map.size_local])


class _CellwiseIntegrals:
    """Per-cell section matrices of polynomial terms, by Gauss quadrature on each cell.

    R_c[p, q] = sum_g w_g F^{(p)}(x_g) F^{(q)}(x_g)^T over the Gauss points of cell c, with a
    rule exact for the degree 2N of the products (straight-sided cells: the terms are
    polynomials of degree N in the reference coordinates too). The matrices of any cell
    subset are sums of R_c, so beam segments and materials cost nothing more.

    Why not dolfinx forms on the degree-N Lagrange space (P_c^T A_c P_c with the nodal
    interpolation P_c of the terms): the products with the element matrices lose digits as N
    grows; at N = 20 the section matrices carried relative errors up to 3.5e-11 and uniaxial
    tension came out 2e-7 wrong. Tabulating the terms at the Gauss points keeps every entry
    at round-off (tests/test_extremes.py).
    """

    #: Bytes of term values tabulated at once (cells are processed in chunks).
    CHUNK_BYTES = 64 * 2**20

    def __init__(self, section: CrossSection, N: int, terms) -> None:
        from dolfinx_pdcuf.cuf.quadrature import cell_quadrature

        M = (N + 1) * (N + 2) // 2
        require_memory(6.0 * section.num_cells * M * M * 8.0 + self.CHUNK_BYTES,
                       f"the TE{N} section integrals ({section.num_cells} cells x 6 matrices of {M} x {M})",
                       "use a lower order, or mesh the section more coarsely (a Taylor expansion only needs the "
                       "section mesh to integrate its terms: a few cells per wall)")
        pts, w = cell_quadrature(section, 2 * N)
        nc, nq = w.shape
        M = terms(pts[0, :1], True)[0].shape[1]
        pairs = [(p, q) for p in range(3) for q in range(p, 3)]
        self.R = {pq: np.empty((nc, M, M)) for pq in pairs}
        self.r = np.empty((nc, M))
        step = max(1, int(self.CHUNK_BYTES // (3 * nq * M * 8)))
        for c0 in range(0, nc, step):
            c1 = min(nc, c0 + step)
            F = [f.reshape(c1 - c0, nq, M) for f in terms(pts[c0:c1].reshape(-1, 2), True)]
            wc = w[c0:c1, :, None]
            for p, q in pairs:
                self.R[p, q][c0:c1] = np.matmul((F[p] * wc).transpose(0, 2, 1), F[q])
            self.r[c0:c1] = np.einsum("cqm,cq->cm", F[0], w[c0:c1])

    def matrices(self, cells: npt.NDArray[np.int32]) -> list[list[npt.NDArray[np.float64]]]:
        S: list[list[npt.NDArray[np.float64] | None]] = [[None] * 3 for _ in range(3)]
        for (p, q), R in self.R.items():
            S[p][q] = R[cells].sum(axis=0)
            if p != q:
                S[q][p] = S[p][q].T.copy()
        return S  # type: ignore[return-value]

    def vector(self, cells: npt.NDArray[np.int32]) -> npt.NDArray[np.float64]:
        return self.r[cells].sum(axis=0)


# --------------------------------------------------------------------------- point evaluation
def _pull_back(section: CrossSection, cells: npt.NDArray[np.int32],
               p: npt.NDArray[np.float64]) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Reference coordinates X and inverse Jacobians of points p in their cells, vectorised.

    Newton iteration on x(X) = sum_k phi_k(X) x_k (exact in one step for affine cells).
    Returns X (n, 2) and Jinv (n, 2, 2) with Jinv[n] = (dx/dX)^-1.
    """
    import basix

    g = section.mesh.geometry
    cmap = g.cmaps[0]
    ctype = basix.CellType.triangle if section.cell_type == "triangle" else basix.CellType.quadrilateral
    celt = basix.create_element(basix.ElementFamily.P, ctype, cmap.degree, basix.LagrangeVariant(cmap.variant))
    xg = g.x[:, :2][g.dofmaps[0][cells]]  # (n, ndofs_geom, 2)
    X = np.full((p.shape[0], 2), 1.0 / 3.0 if section.cell_type == "triangle" else 0.5)
    for _ in range(20):
        tab = celt.tabulate(1, X)[:, :, :, 0]  # (3, n, ndofs)
        x = np.einsum("nk,nkj->nj", tab[0], xg)
        J = np.einsum("dnk,nkj->njd", tab[1:], xg)  # J[n, j, d] = dx_j/dX_d
        r = x - p
        dX = np.linalg.solve(J, r[..., None])[..., 0]
        X = X - dX
        if np.max(np.abs(dX)) < 1e-14:
            break
    tab = celt.tabulate(1, X)[:, :, :, 0]
    J = np.einsum("dnk,nkj->njd", tab[1:], xg)
    return X, np.linalg.inv(J)


def _lagrange_eval(section: CrossSection, V, xz: npt.NDArray[np.float64], cells_found: npt.NDArray[np.int32],
                   derivatives: bool) -> list[sp.csr_array]:
    X, Jinv = _pull_back(section, cells_found, xz)
    elt = V.element.basix_element
    tab = elt.tabulate(1 if derivatives else 0, X)[..., 0]  # (nd, n, ndofs_cell)
    if V.element.needs_dof_transformations:
        tab = _to_physical_basis(section, V, cells_found, tab)
    dofs = V.dofmap.list[cells_found]  # (n, ndofs_cell)
    n, nd = dofs.shape
    rows = np.repeat(np.arange(n), nd)
    M = V.dofmap.index_map.size_local
    out = [sp.csr_array((tab[0].ravel(), (rows, dofs.ravel())), shape=(n, M))]
    if derivatives:
        # grad_x phi = J^-T grad_X phi
        gX = tab[1:3]  # (2, n, ndofs)
        gx = np.einsum("nde,dnk->enk", Jinv, gX)
        out += [sp.csr_array((gx[c].ravel(), (rows, dofs.ravel())), shape=(n, M)) for c in range(2)]
    return out


def _to_physical_basis(section: CrossSection, V, cells: npt.NDArray[np.int32],
                       tab: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """Reference basis values (nd, n, ndofs) turned into the cells' physical basis.

    Elements whose dofs are not point values at shared positions (the Legendre moments of
    the serendipity element on edges) carry a per-cell transformation phi = T_c phi_ref that
    depends on the orientation of the cell's edges (dolfinx's cell permutation info; the
    forms apply it inside their kernels). T_c is built once per distinct orientation code by
    ``FiniteElement.T_apply`` on the identity and applied to the points of those cells.
    """
    topo = section.mesh.topology
    topo.create_entity_permutations()
    info = topo.get_cell_permutation_info()[cells]
    nd = tab.shape[2]
    out = np.empty_like(tab)
    for code in np.unique(info):
        T = np.eye(nd).ravel()
        V.element.T_apply(T, np.array([code], dtype=np.uint32), nd)
        sel = info == code
        out[:, sel] = tab[:, sel] @ T.reshape(nd, nd).T
    return out


def _locate_or_raise(section: CrossSection, xz: npt.ArrayLike, cells, who: str):
    p = np.atleast_2d(np.asarray(xz, dtype=np.float64))
    if p.ndim != 2 or p.shape[1] != 2:
        raise InputError(f"{who}: points must be an (n, 2) array of (x, z), got shape {p.shape}.")
    if not np.all(np.isfinite(p)):
        raise InputError(f"{who}: points contain NaN or infinite coordinates.")
    found = section.locate(p, cells=cells)
    bad = np.flatnonzero(found < 0)
    if bad.size:
        lo, hi = section.bounding_box()
        where = "the section" if cells is None else "the section cells in use here (holes excluded)"
        raise OutsideDomainError(
            f"{who}: {bad.size} point(s) lie outside {where}, e.g. (x, z) = ({p[bad[0], 0]:g}, {p[bad[0], 1]:g}); "
            f"the section's bounding box is x in [{lo[0]:g}, {hi[0]:g}], z in [{lo[1]:g}, {hi[1]:g}].")
    return p, found


# --------------------------------------------------------------------------- Lagrange
class _SpaceExpansion(Expansion):
    """What every expansion whose terms are the basis of a scalar dolfinx space on the section shares.

    A subclass sets ``section``, ``_forms`` (its :class:`_SectionForms`), ``V`` (the space) and
    ``_cache`` (an empty dict) in its constructor; the terms are the space's dofs, local to the
    cells, so the section integrals are sparse.
    """

    section: CrossSection

    @property
    def M(self) -> int:
        """Number of expansion terms M: the dofs of the section space."""
        return int(self.V.dofmap.index_map.size_local)

    def integrals(self, cells: npt.NDArray[np.int32]) -> SectionIntegrals:
        """Section matrices (sparse) over a subset of the section cells, cached per subset."""
        key = np.asarray(cells, dtype=np.int32).tobytes()
        if key not in self._cache:
            S = self._forms.matrices(cells)
            self._cache[key] = SectionIntegrals(tuple(tuple(r) for r in S))
        return self._cache[key]

    def term_integrals(self, cells: npt.NDArray[np.int32]) -> npt.NDArray[np.float64]:
        """(M,) int F_tau dOmega over a subset of cells."""
        return self._forms.vector(cells)

    def support(self, cells: npt.NDArray[np.int32]) -> npt.NDArray[np.bool_]:
        """(M,) which terms belong to the given cells (nonzero there: their nodes, or vertex, edge and face modes)."""
        mask = np.zeros(self.M, dtype=bool)
        mask[self.V.dofmap.list[cells].ravel()] = True
        return mask

    def evaluate(self, xz: npt.ArrayLike, derivatives: bool = False,
                 cells: npt.NDArray[np.int32] | None = None) -> list[sp.csr_array]:
        """F_tau (and d/dx, d/dz) at points: 1 or 3 sparse (n, M) matrices, see :meth:`Expansion.evaluate`."""
        p, found = _locate_or_raise(self.section, xz, cells, f"{self.name} expansion")
        return _lagrange_eval(self.section, self.V, p, found, derivatives)


class LagrangeExpansion(_SpaceExpansion):
    """Lagrange expansion (LE): F_tau = nodal basis of the section mesh's Lagrange space.

    Args:
        section: the meshed section; its element (L3, L6, L4, L9, L16) sets the degree.
    """

    def __init__(self, section: CrossSection) -> None:
        if not isinstance(section, CrossSection):
            raise InputError(f"LagrangeExpansion: section must be a CrossSection, got {type(section).__name__}.")
        self.section = section
        self._forms = _SectionForms(section, section.degree)
        self.V = self._forms.V
        self._cache: dict[bytes, SectionIntegrals] = {}

    @property
    def name(self) -> str:
        """Name of the kinematics: the section element (L3, L6, L4, L9, L16)."""
        return self.section.element

    @property
    def degree(self) -> int:
        """Polynomial degree of the section element's shape functions."""
        return int(self.section.degree)

    def constant_coefficients(self) -> npt.NDArray[np.float64]:
        """(M,) ones: the nodal shape functions sum to 1."""
        return np.ones(self.M)

    @property
    def nodal(self) -> bool:
        """True: the terms are the section nodes' shape functions."""
        return True

    @property
    def admits_poisson_correction(self) -> bool:
        """False: Lagrange sections deform in their plane and do not lock."""
        return False

    def symmetry_terms(self, axis: int, value: float) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]]:
        """The section nodes on the line (their normal component); nothing in-plane."""
        xz = self.node_coordinates()
        on = np.flatnonzero(np.abs(xz[:, axis] - value) <= 1e-9 * self.section.size).astype(np.int64)
        if on.size == 0:
            raise InputError(f"Symmetry plane {'xz'[axis]} = {value}: no section node lies on it.")
        return on, np.zeros(0, dtype=np.int64)

    def node_coordinates(self) -> npt.NDArray[np.float64]:
        """(M, 2) (x, z) of the section nodes: the points whose displacements are the unknowns."""
        return self.V.tabulate_dof_coordinates()[:, :2]

    def __repr__(self) -> str:
        return f"LagrangeExpansion({self.name}, M={self.M})"


# --------------------------------------------------------------------------- p-refinement
def _order(order: object, who: str) -> int:
    if isinstance(order, bool) or not isinstance(order, (int, np.integer)):
        raise InputError(f"{who}: degree p={order!r} must be an integer >= 1.")
    if order < 1:
        raise InputError(f"{who}: degree p={order} must be >= 1 (p = 1 is the bilinear/linear section element).")
    return int(order)


def _exact_quadrature_degree(section: CrossSection, p: int) -> int | None:
    """Quadrature degree of the section integrals of degree-p terms: 2p on affine cells.

    The products F_s F_tau have degree 2p (Q_2p on parallelograms: Gauss with p + 1 points
    per direction is exact), the derivative products less. dolfinx's own estimate adds 2 on
    quadrilaterals (it cannot know that the cells are parallelograms); on curved geometry
    (a section meshed with L9/L16 or L6 keeps its degree-2/3 coordinate element) the
    estimate is kept.
    """
    return 2 * p if section.mesh.geometry.cmaps[0].degree == 1 else None


class LagrangePExpansion(LagrangeExpansion):
    """Lagrange expansion of any degree p on the section mesh as it is (``"LP<p>"``).

    F_tau is the nodal basis of the scalar degree-p Lagrange space on the section's cells
    (quadrilaterals: Q_p, (p + 1)^2 nodes per cell; triangles: P_p), whatever element the
    section was meshed with (its cells and coordinate element are kept): p-refinement of the
    Lagrange expansion on a fixed, coarse section mesh, where L4/L9/L16 are p = 1, 2, 3 with
    the mesh refined alongside. The nodes are basix's GLL-warped points
    (``basix.LagrangeVariant.gll_warped``): equispaced nodes make the basis ill conditioned
    as p grows (Runge), the warped Gauss-Lobatto-Legendre points keep the section mass
    matrix conditioned like a low-order one (tests/test_section_p.py: p = 8 on one square
    cell, cond 2.8e2 against 4.8e4 equispaced; p = 12: 5.3e2 against 2.3e8). Everything nodal works as for L9: supports,
    symmetry (section nodes on the plane), joints, PD ties, output.

    Args:
        section: the meshed section (any element; only its cells are used).
        p: the degree, >= 1.
        variant: a ``basix.LagrangeVariant`` name, ``"gll_warped"`` (default) or
            ``"equispaced"`` (the L4/L9/L16 points; for comparison).
    """

    _VARIANTS = ("gll_warped", "equispaced")

    def __init__(self, section: CrossSection, p: int, variant: str = "gll_warped") -> None:
        import basix
        import basix.ufl

        if not isinstance(section, CrossSection):
            raise InputError(f"LagrangePExpansion: section must be a CrossSection, got {type(section).__name__}.")
        self.p = _order(p, "LagrangePExpansion")
        if variant not in self._VARIANTS:
            raise InputError(f"LagrangePExpansion: variant={variant!r}; expected one of {self._VARIANTS}.")
        self.variant = variant
        self.section = section
        el = basix.ufl.element("Lagrange", section.cell_type, self.p,
                               lagrange_variant=getattr(basix.LagrangeVariant, variant))
        self._forms = _SectionForms(section, self.p, el, _exact_quadrature_degree(section, self.p))
        self.V = self._forms.V
        self._cache: dict[bytes, SectionIntegrals] = {}

    @property
    def name(self) -> str:
        """Name of the kinematics, ``"LP<p>"``."""
        return f"LP{self.p}"

    @property
    def degree(self) -> int:
        """Polynomial degree p of the terms on each section cell."""
        return self.p

    def __repr__(self) -> str:
        return f"LagrangePExpansion(p={self.p}, M={self.M}, variant={self.variant!r})"


class HierarchicalLegendreExpansion(_SpaceExpansion):
    """Hierarchical Legendre expansion (HLE) of degree p on a quadrilateral section mesh (``"HL<p>"``).

    The span of the hierarchical Legendre expansions of the CUF literature (Carrera, de
    Miguel, Pagani, Int. J. Mech. Sci. 2017; Pagani, de Miguel, Petrolo, Carrera, Compos.
    Struct. 2016): on each cell the trunk (serendipity) space of Szabo and Babuska,
    P_p + span{xi^p eta, xi eta^p} in the cell's reference coordinates -- four vertex
    (bilinear) modes, p - 1 Legendre edge modes per edge, and (p - 2)(p - 3) / 2 face modes for
    p >= 4 -- continuous across the cells, 4 + 4(p - 1) + (p - 2)(p - 3) / 2 terms per cell (p >= 2)
    instead of Q_p's (p + 1)^2. It is basix's serendipity element with Legendre variants
    (``basix.ElementFamily.serendipity``, ``LagrangeVariant.legendre``,
    ``DPCVariant.legendre``) through dolfinx: its vertex dofs are point values, its edge and
    face dofs are moments against orthonormal Legendre polynomials (the hierarchical
    modes, in a basis dual to those moments), and dolfinx supplies the sign flips of the edge
    modes on cells whose edges are oriented against the reference ones.

    Not nodal (``nodal`` False): most coefficients are modal amplitudes, not displacements of
    points. What that means where the other parts of the package meet the terms:

    * supports: :class:`~dolfinx_pdcuf.cuf.loads.Clamp`, ``RigidEnd`` and ``FixDofs`` act on
      the coefficients of a whole section (any expansion); a
      :class:`~dolfinx_pdcuf.cuf.loads.Symmetry` plane x or z cannot be imposed by fixing
      terms (:meth:`symmetry_terms` raises): model the whole section, or use ``LP<p>``;
    * joints (mortar L2 projection), PD ties (point evaluations), reactions
      (:meth:`constant_coefficients`, the interpolant of 1) and output work as for any
      expansion;
    * the section mesh is the expansion's support (the terms are local to the cells), so the
      section integrals are sparse and the beam is assembled sparse, as for LE.

    Serendipity spaces lose their polynomial reproduction on general (non-parallelogram)
    quadrilaterals (Arnold, Boffi, Falk 2002); the sections built from rectangles have
    rectangular cells.

    Args:
        section: a section meshed with quadrilaterals (L4, L9, L16; the cells are used, their
            coordinate element is kept).
        p: the degree, >= 1 (HL1 spans the same space as L4).
    """

    def __init__(self, section: CrossSection, p: int) -> None:
        import basix
        import basix.ufl
        from dolfinx import fem

        if not isinstance(section, CrossSection):
            raise InputError(f"HierarchicalLegendreExpansion: section must be a CrossSection, got "
                             f"{type(section).__name__}.")
        self.p = _order(p, "HierarchicalLegendreExpansion")
        if section.cell_type != "quadrilateral":
            raise InputError(
                f"HL{self.p} needs a section meshed with quadrilaterals (L4, L9 or L16), this one is meshed with "
                f"{section.element} triangles; on triangles the trunk space is the full P_p, use LP{self.p}.")
        self.section = section
        el = basix.ufl.element("S", "quadrilateral", self.p, lagrange_variant=basix.LagrangeVariant.legendre,
                               dpc_variant=basix.DPCVariant.legendre)
        self._forms = _SectionForms(section, self.p, el, _exact_quadrature_degree(section, self.p))
        self.V = self._forms.V
        one = fem.Function(self.V)
        one.interpolate(lambda x: np.ones(x.shape[1]))
        a = np.array(one.x.array[: self.M])
        a[np.abs(a) < 1e-12] = 0.0
        self._one = a
        self._cache: dict[bytes, SectionIntegrals] = {}

    @property
    def name(self) -> str:
        """Name of the kinematics, ``"HL<p>"``."""
        return f"HL{self.p}"

    @property
    def degree(self) -> int:
        """Polynomial degree p of the terms (superlinear: xi^p eta, xi eta^p) on each cell."""
        return self.p

    def constant_coefficients(self) -> npt.NDArray[np.float64]:
        """(M,) the interpolant of 1: ones on the vertex modes, zero on the edge and face modes."""
        return self._one.copy()

    @property
    def nodal(self) -> bool:
        """False: edge and face coefficients are Legendre moments, not point displacements."""
        return False

    def symmetry_terms(self, axis: int, value: float) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]]:
        """Not available: raises :class:`~dolfinx_pdcuf.errors.InputError`.

        The normal displacement on the plane is a combination of vertex, edge and face modes
        of the cells beside it; no subset of terms set to zero makes it vanish on the line
        and nothing else (that would need a constraint, not fixed terms).
        """
        raise InputError(
            f"Symmetry plane {'xz'[axis]} = {value}: the {self.name} expansion's terms are hierarchical Legendre "
            "modes (not nodal), so symmetry cannot be imposed by fixing terms; model the whole section (Clamp, "
            f"FixDofs), or use the nodal LP{self.p} (or TE<N>) where the symmetry plane is.")

    def __repr__(self) -> str:
        return f"HierarchicalLegendreExpansion(p={self.p}, M={self.M})"


# --------------------------------------------------------------------------- Taylor
def taylor_exponents(N: int) -> npt.NDArray[np.int64]:
    """(M, 2) exponents (a, b) of x^a z^b in CUF order: by degree, then x-power descending.

    TE1: 1, x, z; TE2 adds x^2, xz, z^2; ... (Carrera, Giunta, Petrolo 2011).
    """
    return np.array([(n - b, b) for n in range(N + 1) for b in range(n + 1)], dtype=np.int64)


class TaylorExpansion:
    """Taylor expansion TE-N: the span of x^a z^b, a + b <= N.

    Args:
        section: the meshed section used for integration and point location (its cells
            must be straight-sided triangles or parallelograms for exact integrals).
        N: expansion order, >= 1 (TE1 contains Euler-Bernoulli and Timoshenko theory).
        basis: ``"legendre"`` (default; P_a(xi) P_b(zeta) in bounding-box coordinates,
            well conditioned) or ``"monomial"`` (xi^a zeta^b, the classical terms in
            coordinates scaled to the section; same span, worse conditioning at high N).
    """

    def __init__(self, section: CrossSection, N: int, basis: str = "legendre") -> None:
        if isinstance(N, bool) or not isinstance(N, (int, np.integer)):
            raise InputError(f"TaylorExpansion: order N={N!r} must be an integer >= 1.")
        if N < 1:
            raise InputError(f"TaylorExpansion: order N={N} must be >= 1 (TE1 is the lowest CUF beam).")
        if basis not in ("legendre", "monomial"):
            raise InputError(f"TaylorExpansion: basis={basis!r}; expected 'legendre' or 'monomial'.")
        if not isinstance(section, CrossSection):
            raise InputError(f"TaylorExpansion: section must be a CrossSection, got {type(section).__name__}.")
        if section.cell_type == "quadrilateral":
            _check_parallelograms(section)
        self.section = section
        self.N = int(N)
        self.basis = basis
        self.exponents = taylor_exponents(self.N)
        lo, hi = section.bounding_box()
        self.center = 0.5 * (lo + hi)
        self.half = np.maximum(0.5 * (hi - lo), 1e-300)
        self._forms = _CellwiseIntegrals(section, self.N, self._terms)
        self._cache: dict[bytes, SectionIntegrals] = {}

    @property
    def name(self) -> str:
        """Name of the kinematics, ``"TE<N>"``."""
        return f"TE{self.N}"

    @property
    def M(self) -> int:
        """Number of expansion terms M = (N + 1)(N + 2) / 2."""
        return int(self.exponents.shape[0])

    @property
    def degree(self) -> int:
        """Polynomial degree of the terms: the order N."""
        return self.N

    def _terms(self, xz: npt.NDArray[np.float64], derivatives: bool) -> list[npt.NDArray[np.float64]]:
        from numpy.polynomial import legendre, polynomial

        s = (xz - self.center) / self.half  # scaled to [-1, 1]^2 on the bounding box
        N = self.N
        if self.basis == "legendre":
            vander, der = legendre.legvander, legendre.legder
        else:
            vander, der = polynomial.polyvander, polynomial.polyder
        Vx, Vz = vander(s[:, 0], N), vander(s[:, 1], N)  # (n, N+1)
        a, b = self.exponents[:, 0], self.exponents[:, 1]
        out = [Vx[:, a] * Vz[:, b]]
        if derivatives:
            # Derivative of each 1D basis function as coefficients in the same basis.
            Dm = np.zeros((N + 1, N + 1))
            for k in range(N + 1):
                c = np.zeros(N + 1)
                c[k] = 1.0
                dc = der(c)
                Dm[: dc.size, k] = dc
            dVx, dVz = Vx @ Dm, Vz @ Dm
            out.append(dVx[:, a] * Vz[:, b] / self.half[0])
            out.append(Vx[:, a] * dVz[:, b] / self.half[1])
        return out

    def integrals(self, cells: npt.NDArray[np.int32]) -> SectionIntegrals:
        """Section matrices (dense) over a subset of the section cells, cached per subset."""
        key = np.asarray(cells, dtype=np.int32).tobytes()
        if key not in self._cache:
            S = self._forms.matrices(np.asarray(cells))
            self._cache[key] = SectionIntegrals(tuple(tuple(r) for r in S))
        return self._cache[key]

    def term_integrals(self, cells: npt.NDArray[np.int32]) -> npt.NDArray[np.float64]:
        """(M,) int F_tau dOmega over a subset of cells."""
        return self._forms.vector(np.asarray(cells))

    def support(self, cells: npt.NDArray[np.int32]) -> npt.NDArray[np.bool_]:
        """(M,) all terms where any cell is given (each term spans the whole section), else none."""
        return np.full(self.M, len(cells) > 0)

    def evaluate(self, xz: npt.ArrayLike, derivatives: bool = False,
                 cells: npt.NDArray[np.int32] | None = None) -> list[sp.csr_array]:
        """F_tau (and d/dx, d/dz) at points: 1 or 3 sparse (n, M) matrices, see :meth:`Expansion.evaluate`."""
        p, _ = _locate_or_raise(self.section, xz, cells, f"{self.name} expansion")
        return [sp.csr_array(t) for t in self._terms(p, derivatives)]

    def constant_coefficients(self) -> npt.NDArray[np.float64]:
        """(M,) the unit vector of the constant term (term 0)."""
        a = np.zeros(self.M)
        a[0] = 1.0  # P_0 = 1 (and xi^0 zeta^0 = 1)
        return a

    @property
    def nodal(self) -> bool:
        """False: every term is a polynomial over the whole section."""
        return False

    @property
    def admits_poisson_correction(self) -> bool:
        """True for TE1 and TE2 (their constant / linear in-plane strains lock)."""
        return self.N <= 2

    def symmetry_terms(self, axis: int, value: float) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]]:
        """The terms of the wrong parity: even powers of the normal coordinate in the normal
        component, odd ones in the others (the plane must pass through the terms' centre).
        """
        if abs(self.center[axis] - value) > 1e-9 * self.section.size:
            plane = "xz"[axis]
            raise InputError(
                f"Symmetry plane {plane} = {value} does not pass through the centre of the Taylor "
                f"terms ({plane} = {self.center[axis]:g}, the section's bounding-box centre).")
        power = self.exponents[:, axis]
        return np.flatnonzero(power % 2 == 0).astype(np.int64), np.flatnonzero(power % 2 == 1).astype(np.int64)

    def __repr__(self) -> str:
        return f"TaylorExpansion(N={self.N}, M={self.M}, basis={self.basis!r})"


def _check_parallelograms(section: CrossSection) -> None:
    v = section.cell_vertices()  # (n, 4, 2) CCW
    d = (v[:, 0] + v[:, 2]) - (v[:, 1] + v[:, 3])
    scale = np.linalg.norm(v[:, 2] - v[:, 0], axis=1)
    if np.any(np.linalg.norm(d, axis=1) > 1e-8 * scale):
        raise InputError(
            "TaylorExpansion on a quadrilateral section mesh needs parallelogram cells for exact "
            "section integrals; this mesh has general quadrilaterals. Mesh the section with "
            "element='L3' (triangles) or with from_shapes on axis-aligned rectangles.")


# --------------------------------------------------------------------------- registry
#: ``factory(section)``, or ``factory(section, order)`` for an ordered family.
ExpansionFactory = Callable[..., Expansion]


@dataclass(frozen=True)
class ExpansionKind:
    """A registered kinematics name (see :func:`register_expansion`).

    Attributes:
        name: the name (upper case), or the family prefix of an ordered family ("TE").
        factory: ``factory(section)``, or ``factory(section, order)`` when ``ordered``.
        ordered: kinematics strings are ``name`` followed by an integer order ("TE4").
        section_element: the Lagrange element the section must be meshed with ("L9"), or None
            if any section mesh serves.
        nodal: ``Expansion.nodal`` of what the factory builds: the terms live on the section
            mesh, so its refinement is the kinematics' refinement (LE); False if the mesh only
            integrates the terms and a coarse one will do (TE).
        description: one line for listings.
    """

    name: str
    factory: ExpansionFactory
    ordered: bool = False
    section_element: str | None = None
    nodal: bool = False
    description: str = ""

    @property
    def label(self) -> str:
        """How the name is written in listings: ``"TE<N>"`` for an ordered family."""
        return f"{self.name}<N>" if self.ordered else self.name


_EXPANSIONS: Registry[ExpansionKind] = Registry(
    "kinematics", "dolfinx_pdcuf.cuf.expansions.register_expansion", normalise=lambda k: k.strip().upper())


def register_expansion(name: str, factory: ExpansionFactory, *, ordered: bool = False,
                       section_element: str | None = None, nodal: bool = False, description: str = "",
                       replace: bool = False) -> ExpansionKind:
    """Make a section expansion available by name to beams, scenes, joints, output and sweeps.

    Args:
        name: the kinematics name (case-insensitive, e.g. ``"MYX"``), or with ``ordered`` the
            family prefix (``"TE"``: the names are ``"TE1"``, ``"TE2"``, ...); a prefix must
            not end with a digit.
        factory: ``factory(section)`` returning an :class:`Expansion` built on that
            :class:`~dolfinx_pdcuf.cuf.section.CrossSection`; with ``ordered``,
            ``factory(section, order)`` with the integer that follows the prefix.
        ordered: see ``name``.
        section_element: the section element the expansion needs (e.g. ``"L9"``), or None if
            any section mesh serves; the built-in scenes mesh their sections with it.
        nodal: whether the expansions built are nodal (``Expansion.nodal``: the section mesh
            is their refinement); the built-in scenes then mesh finely.
        description: one line for listings.
        replace: allow replacing a registered name (built-ins included).

    Returns:
        The registered :class:`ExpansionKind`.

    Raises:
        InputError: If the factory is not callable, the name is malformed or taken.

    Exact names take precedence over ordered families: with ``"TE"`` ordered and ``"TEX"``
    exact, ``"TEX"`` is the exact one. Names are looked up by :func:`expansion_kind`.
    """
    if not callable(factory):
        raise InputError(f"register_expansion: factory {factory!r} for {name!r} is not callable; give a "
                         "function of (section) or, for an ordered family, of (section, order).")
    key = _EXPANSIONS.key(name)
    if ordered and key[-1:].isdigit():
        raise InputError(f"register_expansion: the family prefix {name!r} ends with a digit, so its names "
                         f"({key}1, {key}2, ...) would be ambiguous; choose a prefix ending with a letter.")
    if section_element is not None and not isinstance(section_element, str):
        raise InputError(f"register_expansion: section_element={section_element!r} must be a section element "
                         "name such as 'L9', or None.")
    kind = ExpansionKind(key, factory, bool(ordered), section_element, bool(nodal), str(description))
    return _EXPANSIONS.register(key, kind, replace=replace)


def unregister_expansion(name: str) -> None:
    """Remove a registered kinematics name or family prefix (built-ins included; no-op if absent)."""
    _EXPANSIONS.unregister(name)


def expansion_names() -> tuple[str, ...]:
    """The registered kinematics, ordered families written ``"TE<N>"``, in registration order."""
    return tuple(kind.label for _, kind in _EXPANSIONS.items())


def expansion_kind(kinematics: str) -> tuple[ExpansionKind, int | None]:
    """The registered kind of a kinematics name and its order (None unless the kind is ordered).

    Raises:
        InputError: If ``kinematics`` is not a string, is a family prefix without a valid
            order, or matches no registered name (the message lists the registered ones).
    """
    if not isinstance(kinematics, str):
        raise InputError(f"kinematics must be a string such as 'TE2' or 'L9', got {kinematics!r}.")
    k = kinematics.strip().upper()
    if k in _EXPANSIONS and not _EXPANSIONS.get(k).ordered:
        return _EXPANSIONS.get(k), None
    families = sorted((kind for _, kind in _EXPANSIONS.items() if kind.ordered and k.startswith(kind.name)),
                      key=lambda kind: -len(kind.name))
    if families:
        kind = families[0]
        rest = k[len(kind.name):]
        if not rest.lstrip("+-").isdigit():
            raise InputError(f"kinematics {kinematics!r}: expected {kind.name} followed by the order, "
                             f"e.g. '{kind.name}4'.")
        return kind, int(rest)
    raise InputError(
        f"unknown kinematics {kinematics!r}; registered: {', '.join(expansion_names())} (<N>: an integer "
        "order; Lagrange names must match the section's element). Register a new expansion with "
        "dolfinx_pdcuf.cuf.expansions.register_expansion.")


def make_expansion(section: CrossSection, kinematics: str) -> Expansion:
    """Expansion from a registered kinematics name: ``"TE<N>"`` (e.g. TE1, TE14), ``"LE"`` or the
    section's own element name (L3, L6, L4, L9, L16) for the Lagrange expansion on that section,
    or any name added with :func:`register_expansion`.

    Raises:
        InputError: If the name is unknown, or the factory rejects the section or order, or
            returns something that is not an :class:`Expansion` on ``section``.
    """
    kind, order = expansion_kind(kinematics)
    ex = kind.factory(section) if order is None else kind.factory(section, order)
    missing = missing_members(ex)
    if missing:
        raise InputError(
            f"kinematics {kinematics!r}: the factory registered as {kind.label!r} returned a "
            f"{type(ex).__name__} without {', '.join(missing)}; an expansion must implement the Expansion "
            "protocol (subclass dolfinx_pdcuf.cuf.expansions.Expansion to inherit its optional members).")
    if ex.section is not section:
        raise InputError(f"kinematics {kinematics!r}: the factory registered as {kind.label!r} built its "
                         "expansion on another CrossSection than the one given.")
    if bool(ex.nodal) != kind.nodal:
        raise InputError(f"kinematics {kinematics!r}: registered with nodal={kind.nodal} but its expansion has "
                         f"nodal={bool(ex.nodal)}; register it again with nodal={bool(ex.nodal)} (replace=True).")
    return ex


def missing_members(obj: object) -> list[str]:
    """The :class:`Expansion` members that ``obj`` lacks (empty for an expansion)."""
    names = ("section", "name", "M", "degree", "integrals", "term_integrals", "support", "evaluate",
             "constant_coefficients", "nodal", "admits_poisson_correction", "symmetry_terms")
    return [n for n in names if not hasattr(obj, n)]


def _lagrange_factory(element: str) -> ExpansionFactory:
    def factory(section: CrossSection) -> Expansion:
        if section.element != element:
            raise InputError(
                f"kinematics {element!r} needs a section meshed with element={element!r}, but this section "
                f"is meshed with {section.element}; build the CrossSection with element={element!r}.")
        return LagrangeExpansion(section)
    return factory


def _register_builtins() -> None:
    register_expansion("TE", lambda section, order: TaylorExpansion(section, order), ordered=True,
                       description="Taylor expansion of order N (x^a z^b, a + b <= N), on any section mesh")
    register_expansion("LE", LagrangeExpansion, nodal=True,
                       description="Lagrange expansion on the section's own element")
    for el in ("L3", "L6", "L4", "L9", "L16"):
        register_expansion(el, _lagrange_factory(el), section_element=el, nodal=True,
                           description=f"Lagrange expansion on a section meshed with {el}")
    register_expansion("LP", lambda section, order: LagrangePExpansion(section, order), ordered=True, nodal=True,
                       description="Lagrange expansion of degree p (GLL-warped nodes) on any section mesh")
    register_expansion("HL", lambda section, order: HierarchicalLegendreExpansion(section, order), ordered=True,
                       description="hierarchical Legendre (trunk/serendipity) expansion of degree p on a "
                       "quadrilateral section mesh")


_register_builtins()
