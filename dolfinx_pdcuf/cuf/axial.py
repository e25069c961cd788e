"""Axial (beam-axis, y) Lagrange elements B2, B3, B4 of the CUF beam.

u(x, y, z) = F_tau(x, z) N_i(y) u_{tau i}: N_i are the 1D Lagrange shape functions of
degree p = 1, 2, 3 (B2, B3, B4) on equally spaced nodes in each element
(docs/method/cuf.md). The axial matrices ``A[p][q] = int N_j^{(p)} N_i^{(q)} dy`` (p, q in
{0: value, 1: d/dy}) are assembled for any subset of elements, vectorised over elements.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
import scipy.sparse as sp

from dolfinx_pdcuf.errors import InputError, OutsideDomainError
from dolfinx_pdcuf.materials import real_number

__all__ = ["AXIAL_ELEMENTS", "MITC_DEFAULT", "AxialMesh"]

#: Axial element names -> polynomial degree.
AXIAL_ELEMENTS: dict[str, int] = {"B2": 1, "B3": 2, "B4": 3}

#: Whether an element ties its transverse shear strains when ``AxialMesh(mitc=None)``. Measured
#: (docs/results.md, shear locking): untied B2 gives 0.39 of Euler-Bernoulli with five elements
#: on the standard cantilever and B3 stays at 15/16 of B4 on a slender one; tied, B2 gives
#: 0.95 and B3 matches B4 to 1e-5. B4 moves by less than 0.03 % and stays untied, as every
#: B4 result of the package was measured.
MITC_DEFAULT: dict[str, bool] = {"B2": True, "B3": True, "B4": False}

#: Shortest element accepted, relative to the beam length. Measured on a clamped TE2 cantilever
#: (10 B4 elements, one of them cut off as a sliver of length g L): tip deflection error 8e-8 at
#: g = 1e-6, 2e-6 at 1e-7, 4e-5 at 1e-8, +0.1 % at 1e-10 and -21 % at 1e-12 (stiffness terms
#: 1/h^3 swamp the others in round-off), while the solver's residual stayed at 1e-17.
MIN_RELATIVE_LENGTH = 1e-6

#: Most axial elements accepted (a refined beam needs tens; 1e5 already costs seconds).
MAX_AXIAL_ELEMENTS = 100_000


def _lagrange_1d(deg: int, s: npt.NDArray[np.float64]) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Values and d/ds of the degree-``deg`` Lagrange basis on equispaced nodes of [0, 1]."""
    nodes = np.linspace(0.0, 1.0, deg + 1)
    s = np.asarray(s, dtype=float)
    N = np.ones((s.size, deg + 1))
    dN = np.zeros((s.size, deg + 1))
    for k in range(deg + 1):
        others = [m for m in range(deg + 1) if m != k]
        denom = np.prod([nodes[k] - nodes[m] for m in others])
        terms = np.array([s - nodes[m] for m in others])  # (deg, n)
        N[:, k] = np.prod(terms, axis=0) / denom
        for j in range(deg):
            dN[:, k] += np.prod(np.delete(terms, j, axis=0), axis=0) / denom
    return N, dN


def _tied_1d(deg: int, s: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """The tied (MITC) shape functions of degree ``deg``: N-bar_i(s) = sum_m L_m(s) N_i(s_m).

    s_m are the ``deg`` Gauss-Legendre points of [0, 1] (the tying points) and L_m the
    Lagrange polynomials of degree ``deg - 1`` through them: N-bar is N interpolated one
    degree lower, from the points where the element's transverse shear strain is exact.
    """
    g, _ = np.polynomial.legendre.leggauss(deg)
    sm = 0.5 * (g + 1.0)
    Nm, _ = _lagrange_1d(deg, sm)  # (deg, deg + 1): N_i(s_m)
    s = np.asarray(s, dtype=float)
    L = np.ones((s.size, deg))
    for m in range(deg):
        for k in range(deg):
            if k != m:
                L[:, m] *= (s - sm[k]) / (sm[m] - sm[k])
    return L @ Nm  # (n, deg + 1)


@dataclass(frozen=True)
class AxialMesh:
    """1D mesh of B2/B3/B4 elements along the beam axis.

    Args:
        ends: element end coordinates y_0 < y_1 < ... < y_ne (strictly increasing).
        element: "B2", "B3" or "B4".
        mitc: tie the transverse shear strains gamma_xy, gamma_yz (MITC-type): their parts
            with the axial shape functions N (not N,y) use N interpolated from the element's
            p Gauss points (the tying points), which removes shear locking; the parts with N,y
            are unchanged (already exact at those points). See :func:`_tied_1d`. None (the
            default) ties B2 and B3 and leaves B4 untied (:data:`MITC_DEFAULT`): untied, B2
            locks (1e-3 of Timoshenko with two elements at L/h = 100) and B3 stays at 15/16 of
            B4, while tying moves B4 by less than 0.03 % on the standard cantilever.

    Attributes:
        nodes: (nn,) node coordinates (element ends and equispaced interior nodes).
        connectivity: (ne, p+1) node indices of each element, in increasing y.
    """

    ends: tuple[float, ...]
    element: str = "B4"
    mitc: bool | None = None
    nodes: npt.NDArray[np.float64] = field(init=False, repr=False)
    connectivity: npt.NDArray[np.int64] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if not isinstance(self.element, str) or self.element not in AXIAL_ELEMENTS:
            raise InputError(f"unknown axial element {self.element!r}; expected one of {list(AXIAL_ELEMENTS)}.")
        if self.mitc is None:
            object.__setattr__(self, "mitc", MITC_DEFAULT[self.element])
        if not isinstance(self.mitc, (bool, np.bool_)):
            raise InputError(f"AxialMesh: mitc={self.mitc!r} must be True, False or None (the element's default, "
                             f"{MITC_DEFAULT}).")
        object.__setattr__(self, "mitc", bool(self.mitc))
        try:
            y = np.asarray(self.ends, dtype=float)
        except (TypeError, ValueError):
            raise InputError(f"AxialMesh: ends = {self.ends!r} must be a sequence of real numbers (element end "
                             "coordinates y_0 < y_1 < ...).") from None
        if y.ndim == 1 and y.size - 1 > MAX_AXIAL_ELEMENTS:
            raise InputError(f"AxialMesh: {y.size - 1:,} elements, more than {MAX_AXIAL_ELEMENTS:,}; refined CUF "
                             "beams converge with tens of elements: use fewer (B4) elements.")
        if y.ndim != 1 or y.size < 2:
            raise InputError(f"AxialMesh: ends must list at least 2 coordinates (one element), got {self.ends!r}.")
        if not np.all(np.isfinite(y)):
            raise InputError("AxialMesh: element ends must be finite numbers.")
        h = np.diff(y)
        if np.any(h <= 0):
            k = int(np.flatnonzero(h <= 0)[0])
            raise InputError(
                f"AxialMesh: element ends must increase strictly; element {k} runs from {y[k]} to {y[k + 1]} "
                "(zero or negative length).")
        length = y[-1] - y[0]
        if h.min() < MIN_RELATIVE_LENGTH * length:
            k = int(np.argmin(h))
            raise InputError(
                f"AxialMesh: element {k} [{y[k]!r}, {y[k + 1]!r}] has length {h[k]:.3g}, {h[k] / length:.2g} of the "
                f"beam length {length:g} (at least {MIN_RELATIVE_LENGTH:g} expected): so short an element "
                "makes the stiffness lose digits and gives wrong deflections without a solver warning. "
                "Merge its two ends into one.")
        p = self.degree
        ne = y.size - 1
        conn = np.arange(ne)[:, None] * p + np.arange(p + 1)[None, :]
        loc = np.linspace(0.0, 1.0, p + 1)
        nodes = np.empty(ne * p + 1)
        nodes[conn] = y[:-1, None] + h[:, None] * loc[None, :]
        nodes[conn[:, -1]] = y[1:]  # exact element ends
        object.__setattr__(self, "ends", tuple(float(v) for v in y))
        object.__setattr__(self, "nodes", nodes)
        object.__setattr__(self, "connectivity", conn)

    @classmethod
    def uniform(cls, y0: float, y1: float, n: int, element: str = "B4", mitc: bool | None = None) -> AxialMesh:
        """``n`` equal elements on [y0, y1] (``mitc``: tied shear strains, see the class)."""
        y0, y1 = real_number(y0, "AxialMesh.uniform: y0"), real_number(y1, "AxialMesh.uniform: y1")
        if isinstance(n, (bool, str)) or not isinstance(n, (int, float, np.integer, np.floating)) \
                or int(n) != n or n < 1:
            raise InputError(f"AxialMesh.uniform: n={n!r} must be a positive integer.")
        if n > MAX_AXIAL_ELEMENTS:
            raise InputError(f"AxialMesh.uniform: n={int(n):,} elements, more than {MAX_AXIAL_ELEMENTS:,}; refined "
                             "CUF beams converge with tens of elements: use fewer (B4) elements.")
        if not y1 > y0:
            raise InputError(f"AxialMesh.uniform: need y1 > y0, got [{y0}, {y1}] (zero or negative length).")
        return cls(tuple(np.linspace(y0, y1, int(n) + 1)), element, mitc)

    @property
    def degree(self) -> int:
        """Polynomial degree p of the axial Lagrange element (1, 2, 3 for B2, B3, B4)."""
        return AXIAL_ELEMENTS[self.element]

    @property
    def num_elements(self) -> int:
        """Number of axial elements ne."""
        return len(self.ends) - 1

    @property
    def num_nodes(self) -> int:
        """Number of axial nodes nn (element ends and interior nodes)."""
        return int(self.nodes.size)

    @property
    def y0(self) -> float:
        """Axial coordinate of the mesh's first end."""
        return self.ends[0]

    @property
    def y1(self) -> float:
        """Axial coordinate of the mesh's last end."""
        return self.ends[-1]

    def elements_in(self, y0: float, y1: float) -> npt.NDArray[np.int64]:
        """Elements whose midpoints lie in [y0, y1]; the range must fall on element ends."""
        e = np.asarray(self.ends)
        tol = 1e-10 * (e[-1] - e[0])
        for v in (y0, y1):
            if np.min(np.abs(e - v)) > tol:
                raise InputError(
                    f"axial range [{y0}, {y1}] does not fall on element ends {list(self.ends)}; "
                    "add the range's ends to the beam's element ends.")
        mid = 0.5 * (e[:-1] + e[1:])
        return np.flatnonzero((mid > y0) & (mid < y1))

    def node_at(self, y: float) -> int:
        """Index of the node at y (raises if none is there)."""
        d = np.abs(self.nodes - y)
        k = int(np.argmin(d))
        if d[k] > 1e-10 * abs(self.y1 - self.y0):
            raise InputError(
                f"no axial node at y = {y}; the nodes are at {np.round(self.nodes, 10).tolist()}. "
                "Supports go on nodes: make y an element end.")
        return k

    def element_matrices(self, elements: npt.NDArray[np.int64] | None = None) -> list[list[npt.NDArray[np.float64]]]:
        """Element axial matrices ``ke[p][q][e, j, i] = int_e B_j^{(p)} B_i^{(q)} dy`` (ne, p+1, p+1).

        Local node j of element e is ``connectivity[elements[e], j]``; see :meth:`matrices` for B.
        """
        el = np.arange(self.num_elements) if elements is None else np.asarray(elements, dtype=np.int64)
        p = self.degree
        xq, wq = np.polynomial.legendre.leggauss(p + 1)
        s, w = 0.5 * (xq + 1.0), 0.5 * wq
        N, dN = _lagrange_1d(p, s)  # (nq, p+1)
        h = np.diff(np.asarray(self.ends))[el]  # (ne,)
        Nt = _tied_1d(p, s) if self.mitc else N
        ones = np.ones((el.size, 1, 1))
        basis = [N[None, :, :] * ones, dN[None, :, :] / h[:, None, None], Nt[None, :, :] * ones]
        # ke[e, j, i] = sum_q w_q h_e B_a[e, q, j] B_b[e, q, i]
        return [[np.einsum("q,e,eqj,eqi->eji", w, h, basis[a], basis[b]) for b in range(3)] for a in range(3)]

    def matrices(self, elements: npt.NDArray[np.int64] | None = None) -> list[list[sp.csr_array]]:
        """Axial matrices ``A[p][q][j, i] = int B_j^{(p)} B_i^{(q)} dy`` over the given elements.

        B^(0) = N, B^(1) = N,y, B^(2) = the tied N-bar (MITC; N itself when ``mitc`` is off).
        Gauss-Legendre quadrature with p + 1 points is exact for the products of degree 2p.
        """
        el = np.arange(self.num_elements) if elements is None else np.asarray(elements, dtype=np.int64)
        ke = self.element_matrices(el)
        npe = self.degree + 1
        conn = self.connectivity[el]
        rows = np.repeat(conn, npe, axis=1).ravel()
        cols = np.tile(conn, (1, npe)).ravel()
        nn = self.num_nodes
        return [[sp.csr_array(sp.coo_array((ke[a][b].ravel(), (rows, cols)), shape=(nn, nn))) for b in range(3)]
                for a in range(3)]

    def node_mask(self, elements: npt.NDArray[np.int64]) -> npt.NDArray[np.bool_]:
        """(nn,) nodes used by the given elements."""
        m = np.zeros(self.num_nodes, dtype=bool)
        m[self.connectivity[np.asarray(elements, dtype=np.int64)].ravel()] = True
        return m

    def evaluate(self, y: npt.ArrayLike, derivatives: bool = False,
                 elements: npt.NDArray[np.int64] | None = None, tied: bool = False) -> list[sp.csr_array]:
        """N_i(y) (and dN_i/dy) at points: sparse (n, nn) matrices.

        Args:
            y: axial coordinates, inside [y0, y1] (round-off tolerated).
            derivatives: also return the y-derivatives.
            elements: restrict to these elements (the point must lie in one of them).
            tied: give the tied N-bar (MITC) instead of N (N itself when ``mitc`` is off).
        """
        yv = np.atleast_1d(np.asarray(y, dtype=float)).ravel()
        if not np.all(np.isfinite(yv)):
            raise InputError("axial evaluation: y contains NaN or infinite values.")
        e = np.asarray(self.ends)
        tol = 1e-10 * (e[-1] - e[0])
        out = (yv < e[0] - tol) | (yv > e[-1] + tol)
        if out.any():
            raise OutsideDomainError(
                f"y = {yv[out][0]:g} lies outside the beam's axial range [{e[0]:g}, {e[-1]:g}].")
        k = np.clip(np.searchsorted(e, yv, side="right") - 1, 0, self.num_elements - 1)
        if elements is not None:
            allowed = np.zeros(self.num_elements, dtype=bool)
            allowed[np.asarray(elements)] = True
            # a point on an element end may belong to the neighbour
            alt = np.clip(k - 1, 0, self.num_elements - 1)
            use_alt = ~allowed[k] & allowed[alt] & (np.abs(yv - e[k]) <= tol)
            k = np.where(use_alt, alt, k)
            if np.any(~allowed[k]):
                raise OutsideDomainError(
                    f"y = {yv[~allowed[k]][0]:g} is not in the elements of this beam segment.")
        h = e[k + 1] - e[k]
        s = np.clip((yv - e[k]) / h, 0.0, 1.0)
        N, dN = _lagrange_1d(self.degree, s)
        if tied and self.mitc:
            N = _tied_1d(self.degree, s)
        conn = self.connectivity[k]
        rows = np.repeat(np.arange(yv.size), self.degree + 1)
        res = [sp.csr_array((N.ravel(), (rows, conn.ravel())), shape=(yv.size, self.num_nodes))]
        if derivatives:
            res.append(sp.csr_array(((dN / h[:, None]).ravel(), (rows, conn.ravel())),
                                    shape=(yv.size, self.num_nodes)))
        return res
