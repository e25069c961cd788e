"""Cross-section expansions F_tau(x, z) of the Carrera Unified Formulation.

u(x, y, z) = F_tau(x, z) N_i(y) u_{tau i} (METHOD.md section 2). Both families implement
the :class:`Expansion` protocol, so beam assembly never asks which one it has:

* :class:`LagrangeExpansion` (LE): F_tau is the nodal basis of a scalar dolfinx Lagrange
  space on the section mesh (L3/L6/L4/L9/L16); the unknowns are displacements of the
  section nodes.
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
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt
import scipy.sparse as sp

from dolfinx_pdcuf.cuf.section import CrossSection
from dolfinx_pdcuf.errors import InputError, OutsideDomainError

__all__ = [
    "Expansion",
    "LagrangeExpansion",
    "SectionIntegrals",
    "TaylorExpansion",
    "make_expansion",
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
    """What beam assembly needs of a cross-section expansion."""

    section: CrossSection

    @property
    def name(self) -> str: ...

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


# --------------------------------------------------------------------------- forms
class _SectionForms:
    """Compiled dolfinx forms for the section integrals of a scalar Lagrange space.

    A DG0 indicator ``chi`` selects the cells, so one compilation serves every subset
    (beam segments, materials).
    """

    def __init__(self, section: CrossSection, degree: int) -> None:
        import ufl
        from dolfinx import fem

        msh = section.mesh
        self.V = fem.functionspace(msh, ("Lagrange", degree))
        Q = fem.functionspace(msh, ("DG", 0))
        self.chi = fem.Function(Q)
        u, v = ufl.TrialFunction(self.V), ufl.TestFunction(self.V)
        d = [lambda w: w, lambda w: w.dx(0), lambda w: w.dx(1)]
        self._pairs = [(p, q) for p in range(3) for q in range(p, 3)]
        self._bilinear = fem.form([self.chi * d[q](u) * d[p](v) * ufl.dx for p, q in self._pairs])
        self._linear = fem.form(self.chi * v * ufl.dx)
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
class LagrangeExpansion:
    """Lagrange expansion (LE): F_tau = nodal basis of the section mesh's Lagrange space.

    Args:
        section: the meshed section; its element (L3, L6, L4, L9, L16) sets the degree.
    """

    def __init__(self, section: CrossSection) -> None:
        self.section = section
        self._forms = _SectionForms(section, section.degree)
        self.V = self._forms.V
        self._cache: dict[bytes, SectionIntegrals] = {}

    @property
    def name(self) -> str:
        return self.section.element

    @property
    def M(self) -> int:
        return int(self.V.dofmap.index_map.size_local)

    @property
    def degree(self) -> int:
        return int(self.section.degree)

    def integrals(self, cells: npt.NDArray[np.int32]) -> SectionIntegrals:
        key = np.asarray(cells, dtype=np.int32).tobytes()
        if key not in self._cache:
            S = self._forms.matrices(cells)
            self._cache[key] = SectionIntegrals(tuple(tuple(r) for r in S))
        return self._cache[key]

    def term_integrals(self, cells: npt.NDArray[np.int32]) -> npt.NDArray[np.float64]:
        return self._forms.vector(cells)

    def support(self, cells: npt.NDArray[np.int32]) -> npt.NDArray[np.bool_]:
        mask = np.zeros(self.M, dtype=bool)
        mask[self.V.dofmap.list[cells].ravel()] = True
        return mask

    def evaluate(self, xz: npt.ArrayLike, derivatives: bool = False,
                 cells: npt.NDArray[np.int32] | None = None) -> list[sp.csr_array]:
        p, found = _locate_or_raise(self.section, xz, cells, f"{self.name} expansion")
        return _lagrange_eval(self.section, self.V, p, found, derivatives)

    def constant_coefficients(self) -> npt.NDArray[np.float64]:
        return np.ones(self.M)

    def node_coordinates(self) -> npt.NDArray[np.float64]:
        """(M, 2) (x, z) of the section nodes: the points whose displacements are the unknowns."""
        return self.V.tabulate_dof_coordinates()[:, :2]

    def __repr__(self) -> str:
        return f"LagrangeExpansion({self.name}, M={self.M})"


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
        return f"TE{self.N}"

    @property
    def M(self) -> int:
        return int(self.exponents.shape[0])

    @property
    def degree(self) -> int:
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
        key = np.asarray(cells, dtype=np.int32).tobytes()
        if key not in self._cache:
            S = self._forms.matrices(np.asarray(cells))
            self._cache[key] = SectionIntegrals(tuple(tuple(r) for r in S))
        return self._cache[key]

    def term_integrals(self, cells: npt.NDArray[np.int32]) -> npt.NDArray[np.float64]:
        return self._forms.vector(np.asarray(cells))

    def support(self, cells: npt.NDArray[np.int32]) -> npt.NDArray[np.bool_]:
        return np.full(self.M, len(cells) > 0)

    def evaluate(self, xz: npt.ArrayLike, derivatives: bool = False,
                 cells: npt.NDArray[np.int32] | None = None) -> list[sp.csr_array]:
        p, _ = _locate_or_raise(self.section, xz, cells, f"{self.name} expansion")
        return [sp.csr_array(t) for t in self._terms(p, derivatives)]

    def constant_coefficients(self) -> npt.NDArray[np.float64]:
        a = np.zeros(self.M)
        a[0] = 1.0  # P_0 = 1 (and xi^0 zeta^0 = 1)
        return a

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


def make_expansion(section: CrossSection, kinematics: str) -> Expansion:
    """Expansion from a kinematics name: ``"TE<N>"`` (e.g. TE1, TE14) or ``"LE"``/the section's
    own element name (L3, L6, L4, L9, L16) for the Lagrange expansion on that section.
    """
    if not isinstance(kinematics, str):
        raise InputError(f"kinematics must be a string such as 'TE2' or 'L9', got {kinematics!r}.")
    k = kinematics.strip().upper()
    if k.startswith("TE"):
        try:
            N = int(k[2:])
        except ValueError:
            raise InputError(f"kinematics {kinematics!r}: expected TE followed by the order, e.g. 'TE4'.") from None
        return TaylorExpansion(section, N)
    if k in ("LE", section.element):
        return LagrangeExpansion(section)
    if k in ("L3", "L6", "L4", "L9", "L16"):
        raise InputError(
            f"kinematics {kinematics!r} needs a section meshed with element={k!r}, but this section "
            f"is meshed with {section.element}; build the CrossSection with element={k!r}.")
    raise InputError(
        f"unknown kinematics {kinematics!r}; expected 'TE<N>' (N >= 1) or a Lagrange element "
        "name L3, L6, L4, L9, L16 matching the section mesh.")
