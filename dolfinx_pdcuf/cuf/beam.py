"""Refined 1D CUF beams: stiffness by Kronecker products, point operators, dof layout.

The stiffness of a CUF beam follows from the principle of virtual work with the full 3D
constitutive law (docs/method/cuf.md). Writing the engineering strains as
eps = D_x u,x + D_y u,y + D_z u,z with constant 6x3 operators D_d, and
u = F_tau(x, z) N_i(y) u_{tau i}, the 3x3 fundamental nucleus of the pair (tau, s, i, j) is

    K^{tau s i j} = sum_{d, e} A^{a(d) a(e)}_{j i} S^{s(d) s(e)}_{s tau} D_d^T C D_e,

with a(x) = a(z) = 0, a(y) = 1 (the axial factor is N or N,y) and s(x) = 1, s(y) = 0,
s(z) = 2 (the section factor is F,x, F or F,z). Summed over nodes and terms this is
*exactly*

    K = sum_{p, q in {0, 1}} A^{pq} (x) G^{pq},   G^{pq} = sum_{a(d)=p, a(e)=q} S^{s(d)s(e)} (x) D_d^T C D_e,

summed per beam segment (axial elements with their own set of section cells) and per
material. No loop over elements or nuclei is needed: K is written block by block (one 3 x 3
block per pair of terms of two axial nodes that share an element), straight into block CSR
for sparse section integrals (Lagrange) and as dense 3M x 3M node blocks for Taylor.

Dof layout of one beam: ``(i * M + tau) * 3 + c`` for axial node i, term tau,
component c (x, y, z), then restricted to the dofs that some element uses (the
``used`` mask), so the numbering is interleaved with block size 3.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import scipy.sparse as sp

from dolfinx_pdcuf.cuf.axial import AxialMesh
from dolfinx_pdcuf.cuf.expansions import Expansion, make_expansion, missing_members, require_memory
from dolfinx_pdcuf.cuf.section import CrossSection
from dolfinx_pdcuf.errors import InputError, OutsideDomainError
from dolfinx_pdcuf.linalg import rigid_body_motions

__all__ = ["Beam", "BeamSegment", "beam_rigid_modes", "poisson_locking_corrected", "strain_operators"]


def strain_operators() -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """D_x, D_y, D_z (6x3) with eps = D_x u,x + D_y u,y + D_z u,z, Voigt [xx, yy, zz, yz, xz, xy]."""
    Dx, Dy, Dz = np.zeros((6, 3)), np.zeros((6, 3)), np.zeros((6, 3))
    Dx[0, 0] = 1.0  # eps_xx = u_x,x
    Dy[1, 1] = 1.0  # eps_yy = u_y,y
    Dz[2, 2] = 1.0  # eps_zz = u_z,z
    Dz[3, 1] = Dy[3, 2] = 1.0  # gamma_yz = u_y,z + u_z,y
    Dz[4, 0] = Dx[4, 2] = 1.0  # gamma_xz = u_x,z + u_z,x
    Dy[5, 0] = Dx[5, 1] = 1.0  # gamma_xy = u_x,y + u_y,x
    return Dx, Dy, Dz


_AXIAL_FACTOR = (0, 1, 0)  # x, y, z -> N, N,y, N
_SECTION_FACTOR = (1, 0, 2)  # x, y, z -> F,x, F, F,z
#: Rows of D_x and D_z that are transverse shear strains (gamma_xy = u_y,x + ..., gamma_yz =
#: u_y,z + ...): with MITC tying their axial factor is the tied N-bar (factor 2) instead of N.
_SHEAR_ROWS = {0: (5,), 2: (3,)}


def _strain_parts(mitc: bool) -> list[tuple[npt.NDArray[np.float64], int, int]]:
    """(D, axial factor, section factor) terms with eps = sum D B^(axial) F^(section) u.

    Without tying: D_x (N, F,x), D_y (N,y, F), D_z (N, F,z). With tying, the shear rows of
    D_x and D_z move to the tied axial factor 2.
    """
    D = strain_operators()
    parts = []
    for d in range(3):
        if mitc and d in _SHEAR_ROWS:
            shear = np.zeros_like(D[d])
            rows = list(_SHEAR_ROWS[d])
            shear[rows] = D[d][rows]
            parts += [(D[d] - shear, _AXIAL_FACTOR[d], _SECTION_FACTOR[d]), (shear, 2, _SECTION_FACTOR[d])]
        else:
            parts.append((D[d], _AXIAL_FACTOR[d], _SECTION_FACTOR[d]))
    return [(Dm, a, s) for Dm, a, s in parts if np.any(Dm)]


def poisson_locking_corrected(C: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """Reduced constitutive matrix with sigma_xx = sigma_zz = 0 imposed.

    The standard Poisson-locking correction of low-order CUF beams (TE1, TE2; Carrera,
    Giunta & Petrolo, *Beam Structures*, Wiley 2011, sec. 3.3): a linear in-plane field
    cannot represent the lateral contraction that bending needs, so with the full 3D law
    the beam is too stiff by 1/(1 - 2 nu^2/(1 - nu)) for nu > 0. Condensing out the
    in-plane normal stresses gives E for the axial stiffness exactly. The rows and columns
    of eps_xx and eps_zz are zero in the returned matrix.
    """
    S = np.linalg.inv(C)
    keep = [1, 3, 4, 5]
    Cr = np.zeros((6, 6))
    Cr[np.ix_(keep, keep)] = np.linalg.inv(S[np.ix_(keep, keep)])
    return Cr


#: Bending over-stiffness of TE1 with the full law, C_yy / E_y, above which Beam warns. Measured
#: on a clamped 1 x 1 x 10 cantilever (10 B4 elements, tip deflection over Euler-Bernoulli):
#: TE1 0.749 at nu = 0.3, 0.271 at 0.45, 0.066 at 0.49, 0.013 at 0.499 (factor 1.35, 3.7, 15, 74),
#: while TE2 stays within 0.2 % of TE3 at every nu (0.964 and 0.965 at 0.499: no locking) and
#: TE1 with the correction within 0.8 %. Uniaxial tension is exact either way.
POISSON_LOCKING_WARN = 2.0


def row_range(lo: object, hi: object, n: int, who: str, dofs: str) -> tuple[int, int]:
    """``(lo, hi)`` as ints, checked as a range of rows ``0 <= lo <= hi <= n`` (``stiffness_rows`` of a beam or
    a beam model; ``who`` prefixes the message, ``dofs`` names what the n rows are).

    Raises:
        InputError: If lo or hi is not an integer or the range is not inside ``[0, n]``.
    """
    if not (isinstance(lo, (int, np.integer)) and isinstance(hi, (int, np.integer)) and 0 <= lo <= hi <= n):
        raise InputError(f"{who}stiffness_rows({lo!r}, {hi!r}) needs integers 0 <= lo <= hi <= {n} ({dofs}).")
    return int(lo), int(hi)


def _warn_poisson_locking(section: CrossSection, name: str, kinematics: str) -> None:
    """Warn when the full 3D law makes a TE1 beam of ``section``'s materials lock in bending.

    The locking factor of a material is C_yy / E_y with E_y = 1 / S_yy the axial modulus
    (isotropic: (1 - nu) / ((1 + nu)(1 - 2 nu)), Carrera, Giunta & Petrolo 2011, sec. 3.3).
    """
    import warnings

    worst, comp = 1.0, None
    for cname in section.components:
        C = np.asarray(section.materials[cname].C, dtype=float)
        factor = float(C[1, 1] * np.linalg.inv(C)[1, 1])
        if factor > worst:
            worst, comp = factor, cname
    if worst > POISSON_LOCKING_WARN:
        warnings.warn(
            f"Beam {name!r}: {kinematics} with the full 3D law locks in bending for the material of component "
            f"{comp!r}: its bending stiffness comes out {worst:.3g} times too high (Poisson locking; uniaxial "
            "tension is unaffected). Pass poisson_correction=True, or use TE2 or richer kinematics.",
            UserWarning, stacklevel=3)


@dataclass(frozen=True)
class BeamSegment:
    """An axial range of a beam with the section cells it uses.

    Args:
        y0, y1: axial range; must fall on element ends.
        exclude_footprints: section footprints left out here (True: all of them), e.g.
            where a PD zone sits: the section is holed or disconnected over this range.
        components: section components used (default all).
    """

    y0: float
    y1: float
    exclude_footprints: tuple[str, ...] | bool = ()
    components: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        if not (np.isfinite(self.y0) and np.isfinite(self.y1) and self.y1 > self.y0):
            raise InputError(f"BeamSegment: need y1 > y0, got [{self.y0}, {self.y1}] (zero or negative length).")
        if not isinstance(self.exclude_footprints, bool):
            object.__setattr__(self, "exclude_footprints", tuple(self.exclude_footprints))
        if self.components is not None:
            object.__setattr__(self, "components", tuple(self.components))


class Beam:
    """A CUF beam: cross-section x expansion x axial mesh, in segments.

    Args:
        section: the meshed cross-section.
        kinematics: an :class:`~dolfinx_pdcuf.cuf.expansions.Expansion` or a registered name
            ("TE2", "TE14", "L9" for the section's own Lagrange mesh, or any name added with
            :func:`~dolfinx_pdcuf.cuf.expansions.register_expansion`).
        axial: the axial mesh (element ends and type B2/B3/B4).
        segments: axial ranges with their section cells; default one segment, whole
            section, whole length. Every element must belong to exactly one segment.
        poisson_correction: use the reduced law of :func:`poisson_locking_corrected`
            (for kinematics that admit it, ``Expansion.admits_poisson_correction``: TE1/TE2;
            the default keeps the full 3D law, as the paper does).
        name: label used in messages.
    """

    def __init__(
        self,
        section: CrossSection,
        kinematics: Expansion | str,
        axial: AxialMesh,
        segments: Sequence[BeamSegment] | None = None,
        poisson_correction: bool = False,
        name: str = "beam",
    ) -> None:
        if not isinstance(section, CrossSection):
            raise InputError(f"Beam {name!r}: section must be a CrossSection, got {type(section).__name__}.")
        if not isinstance(axial, AxialMesh):
            raise InputError(f"Beam {name!r}: axial must be an AxialMesh, got {type(axial).__name__}.")
        self.name = name
        self.section = section
        self.expansion: Expansion = (
            make_expansion(section, kinematics) if isinstance(kinematics, str) else kinematics)
        missing = missing_members(self.expansion)
        if missing:
            raise InputError(
                f"Beam {name!r}: kinematics is a {type(kinematics).__name__} without {', '.join(missing)}; give a "
                "registered kinematics name (e.g. 'TE2', 'L9') or an object implementing the Expansion protocol "
                "(subclass dolfinx_pdcuf.cuf.expansions.Expansion to inherit its optional members).")
        if self.expansion.section is not section:
            raise InputError(f"Beam {name!r}: the expansion was built on a different CrossSection.")
        self.axial = axial
        self.poisson_correction = bool(poisson_correction)
        if self.poisson_correction and not self.expansion.admits_poisson_correction:
            raise InputError(
                f"Beam {name!r}: poisson_correction is the remedy for TE1/TE2 only; with {self.expansion.name} "
                "the reduced law leaves zero-energy modes (higher terms lose their in-plane normal stiffness). "
                "Higher orders do not lock: use the full law (poisson_correction=False).")
        if not self.poisson_correction and self.expansion.admits_poisson_correction and self.expansion.degree == 1:
            _warn_poisson_locking(section, name, self.expansion.name)
        segs = list(segments) if segments else [BeamSegment(axial.y0, axial.y1)]
        owner = np.full(axial.num_elements, -1)
        self._seg_elements: list[npt.NDArray[np.int64]] = []
        self._seg_cells: list[npt.NDArray[np.int32]] = []
        for k, s in enumerate(segs):
            el = axial.elements_in(s.y0, s.y1)
            if el.size == 0:
                raise InputError(f"Beam {name!r}: segment [{s.y0}, {s.y1}] contains no axial element.")
            if np.any(owner[el] >= 0):
                raise InputError(f"Beam {name!r}: segment [{s.y0}, {s.y1}] overlaps another segment.")
            owner[el] = k
            cells = section.cells(components=s.components, exclude_footprints=s.exclude_footprints)
            if cells.size == 0:
                raise InputError(f"Beam {name!r}: segment [{s.y0}, {s.y1}] leaves no section cell.")
            self._seg_elements.append(el)
            self._seg_cells.append(cells)
        if np.any(owner < 0):
            k = int(np.flatnonzero(owner < 0)[0])
            raise InputError(
                f"Beam {name!r}: axial element {k} [{axial.ends[k]}, {axial.ends[k + 1]}] belongs to no "
                "segment; segments must cover the beam.")
        self.segments = tuple(segs)
        self._element_segment = owner
        if not self.expansion.nodal and not sp.issparse(self.expansion.integrals(self._seg_cells[0]).S[0][0]):
            # dense 3M x 3M blocks per pair of coupled axial nodes, ~3 copies (TE; a non-nodal expansion
            # with sparse section integrals, e.g. HL, is assembled sparse like LE)
            npe = axial.connectivity.shape[1]
            pairs = axial.num_elements * npe ** 2 - (axial.num_elements - 1)
            m3 = 3 * self.expansion.M
            require_memory(3.0 * pairs * m3 ** 2 * 8.0,
                           f"the stiffness of beam {name!r} ({self.expansion.name}, M = {self.expansion.M}, "
                           f"{axial.num_elements} {axial.element} elements)",
                           "use a lower order, fewer axial elements, or variable kinematics (the high order only "
                           "where it is needed, BeamJoint)")
        M = self.expansion.M
        used_nt = np.zeros((axial.num_nodes, M), dtype=bool)
        for el, cells in zip(self._seg_elements, self._seg_cells):
            used_nt |= np.outer(axial.node_mask(el), self.expansion.support(cells))
        #: (nn*M*3,) which full-layout dofs some element uses
        self.used = np.repeat(used_nt.ravel(), 3)
        self._full_to_reduced = np.full(self.used.size, -1, dtype=np.int64)
        self._full_to_reduced[self.used] = np.arange(int(self.used.sum()))
        self._K: sp.csr_array | None = None

    # ------------------------------------------------------------------ layout
    @property
    def M(self) -> int:
        """Number of section terms M of the expansion."""
        return self.expansion.M

    @property
    def num_dofs(self) -> int:
        """Number of (used) generalised dofs."""
        return int(self.used.sum())

    @property
    def kinematics(self) -> str:
        """Name of the section kinematics (the expansion's, e.g. ``"TE4"``, ``"L9"``)."""
        return self.expansion.name

    def dof(self, node: npt.ArrayLike, term: npt.ArrayLike, comp: npt.ArrayLike) -> npt.NDArray[np.int64]:
        """Reduced dof index of (axial node, term, component); -1 where unused."""
        full = (np.asarray(node) * self.M + np.asarray(term)) * 3 + np.asarray(comp)
        return self._full_to_reduced[full]

    def node_dofs(self, node: int) -> npt.NDArray[np.int64]:
        """All used dofs of an axial node (a whole section)."""
        d = self.dof(node, np.arange(self.M)[:, None], np.arange(3)[None, :]).ravel()
        return d[d >= 0]

    def segment_at(self, y: float) -> int:
        """Segment index of the element containing y (the first one at an element end)."""
        e = np.asarray(self.axial.ends)
        tol = 1e-10 * (e[-1] - e[0])
        if y < e[0] - tol or y > e[-1] + tol:
            raise OutsideDomainError(f"Beam {self.name!r}: y = {y:g} lies outside [{e[0]:g}, {e[-1]:g}].")
        k = int(np.clip(np.searchsorted(e, y, side="right") - 1, 0, self.axial.num_elements - 1))
        return int(self._element_segment[k])

    def term_conditioning(self) -> list[tuple[float, float, float]]:
        """Per segment (y0, y1, cond): the condition number of the Gram matrix int F_s F_tau
        of a non-nodal (e.g. Taylor) expansion over the segment's section material.

        Near 1 / eps = 4.5e15 the terms are numerically dependent on that material: high
        Taylor orders on sections whose walls fill little of their bounding box (on S3's skin
        and one stringer: TE8 9e14, TE12 6e16). Lagrange expansions give [] (their Gram
        matrix is a mass matrix, conditioned like the section mesh), as does every
        ``Expansion.nodal`` one.
        """
        if self.expansion.nodal:
            return []
        out = []
        for seg, cells in zip(self.segments, self._seg_cells):
            G = self.expansion.integrals(cells).S[0][0]
            G = G.toarray() if sp.issparse(G) else np.asarray(G)
            w = np.linalg.eigvalsh(0.5 * (G + G.T))
            out.append((seg.y0, seg.y1, float(w[-1] / w[0]) if w[0] > 0 else np.inf))
        return out

    def segment_cells(self, k: int) -> npt.NDArray[np.int32]:
        """Section cells of segment k (its components, footprints excluded as the segment says)."""
        return self._seg_cells[k]

    def segment_elements(self, k: int) -> npt.NDArray[np.int64]:
        """Axial elements of segment k."""
        return self._seg_elements[k]

    # ------------------------------------------------------------------ stiffness
    def stiffness(self) -> sp.csr_array:
        """K^FE of the beam (reduced layout): the sum of Kronecker products, assembled blockwise (cached)."""
        if self._K is None:
            self._K = self._assemble()
        return self._K

    def stiffness_rows(self, lo: int, hi: int) -> sp.csr_array:
        """Rows ``[lo, hi)`` of K^FE (reduced layout, all columns), the same to the bit as those of
        :meth:`stiffness`.

        From the cache if K^FE is assembled; else a sectioned kernel (LE, HL) assembles only the
        blocks of the axial nodes those rows belong to, and caches nothing (a rank's rows of a
        distributed model: on the full S2, L9, the whole K^FE holds 8.8 M entries, 0.105 GB).
        Taylor kernels, whose K^FE is small, are assembled whole (and cached) and sliced.

        Raises:
            InputError: If not ``0 <= lo <= hi <= num_dofs``.
        """
        n = self.num_dofs
        lo, hi = row_range(lo, hi, n, f"Beam {self.name!r}: ", "the beam's dofs")
        if self._K is not None or self._dense_kernels():
            return sp.csr_array(self.stiffness()[lo:hi])
        if lo == hi:
            return sp.csr_array((0, n))
        return self._assemble_sparse(row_range=(lo, hi))

    def material_law(self, name: str) -> npt.NDArray[np.float64]:
        """6 x 6 constitutive matrix C of section material ``name`` as the beam uses it (Poisson-corrected if set)."""
        C = np.asarray(self.section.materials[name].C, dtype=float)
        return poisson_locking_corrected(C) if self.poisson_correction else C

    def _section_kernels(self, cells: npt.NDArray[np.int32]) -> list[list[object]]:
        """G^{pq} (3M x 3M) of one segment: sum over materials of S^{s(d)s(e)} (x) D_d^T C D_e."""
        parts = _strain_parts(self.axial.mitc)
        G: list[list[object]] = [[None] * 3 for _ in range(3)]
        for ci, cname in enumerate(self.section.components):
            cc = cells[self.section.cell_component[cells] == ci]
            if cc.size == 0:
                continue
            S = self.expansion.integrals(cc).S
            C = self.material_law(cname)
            for Dd, p, sd in parts:
                for De, q, se in parts:
                    Q = Dd.T @ C @ De
                    if not np.any(Q):
                        continue
                    Sde = S[sd][se]
                    if isinstance(Sde, np.ndarray):
                        term = np.kron(Sde, Q)
                    else:
                        term = sp.kron(sp.csr_array(Sde), Q, format="csr")
                    G[p][q] = term if G[p][q] is None else G[p][q] + term
        return G

    def _block_kernel(self, cells: npt.NDArray[np.int32]) -> _BlockKernel:
        """G^{pq} of one segment as 3 x 3 blocks on the pattern of its section integrals (term level).

        Block (s, tau) of G^{pq} is sum over materials and strain parts of S^{s(d)s(e)}_{s tau} D_d^T C D_e,
        the entries of :meth:`_section_kernels` without the Kronecker products; blocks that are zero
        for every (p, q) are left out of the pattern.
        """
        M = self.M
        parts = _strain_parts(self.axial.mitc)
        mats, laws = [], []
        for ci, cname in enumerate(self.section.components):
            cc = cells[self.section.cell_component[cells] == ci]
            if cc.size:
                mats.append(self.expansion.integrals(cc).S)
                laws.append(self.material_law(cname))
        ukeys, Sv = _union_pattern([S for S_ in mats for row in S_ for S in row], M)
        # summed in the order of _section_kernels (material, D_d, D_e), by the same products, so that
        # every entry comes out as there: sums that cancel there (to exact zero) cancel here too
        V = np.zeros((9, ukeys.size, 3, 3))
        for m, C in enumerate(laws):
            for Dd, p, sd in parts:
                for De, q, se in parts:
                    Q = Dd.T @ C @ De
                    if np.any(Q):
                        V[3 * p + q] += Sv[9 * m + 3 * sd + se][:, None, None] * Q[None, :, :]
        keep = np.flatnonzero(np.any(V != 0.0, axis=(0, 2, 3)))
        ukeys, V = ukeys[keep], V[:, keep]
        rows, cols = ukeys // M, ukeys % M
        indptr = np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=M))])
        return _BlockKernel(indptr, cols, V, np.array([np.any(V[pq]) for pq in range(9)]))

    def _dense_kernels(self) -> bool:
        """Whether every section integral is dense (Taylor expansions): K^FE of dense node blocks."""
        integrals = [self.expansion.integrals(cells[self.section.cell_component[cells] == ci]).S
                     for cells in self._seg_cells for ci in range(len(self.section.components))
                     if np.any(self.section.cell_component[cells] == ci)]
        return all(isinstance(S, np.ndarray) for Ss in integrals for row in Ss for S in row)

    def _assemble(self) -> sp.csr_array:
        """K^FE: dense 3M x 3M node blocks when every section integral is dense (Taylor), block CSR otherwise."""
        if self._dense_kernels():
            return self._assemble_dense([self._section_kernels(cells) for cells in self._seg_cells])
        return self._assemble_sparse()

    def _assemble_sparse(self, row_range: tuple[int, int] | None = None) -> sp.csr_array:
        """Sparse section kernels (LE, HL): K = sum_seg sum_pq A^{pq}_seg (x) G^{pq}_seg written straight into CSR.

        Node pairs (j, i) that share an element get the axial coefficients A^{pq}_{ji} of each segment
        they belong to (two at a node between segments); block (j s, i tau) of K is then
        sum_seg sum_pq A^{pq}_{seg, ji} G^{pq}_{seg, s tau}, vectorised over the node pairs that belong
        to the same segments. The block-CSR positions follow from the patterns (rows j s in order,
        columns i tau in order), so nothing is sorted or summed as COO; exact zeros are dropped. The
        entries are those of the Kronecker sum bit for bit (same products, summed in the same order).
        With ``row_range = (lo, hi)`` (``lo < hi``, reduced layout) only the blocks of the axial nodes
        those rows belong to are computed (each block on its own, so the rows are the same) and
        only the rows ``[lo, hi)`` are written: the result is (hi - lo) x num_dofs, without a
        matrix of every row to slice (on the full S2 a rank's half of K^FE took as long as all of
        it on one rank, most of it writing and copying arrays of the rows it then dropped).
        """
        ax = self.axial
        nn, M, npe = ax.num_nodes, self.M, ax.connectivity.shape[1]
        # one kernel per distinct cell set (segments on either side of a hole share theirs)
        kernel_of: dict[bytes, int] = {}
        kernels: list[_BlockKernel] = []
        seg_kernel = []
        for cells in self._seg_cells:
            key = np.asarray(cells, dtype=np.int32).tobytes()
            if key not in kernel_of:
                kernel_of[key] = len(kernels)
                kernels.append(self._block_kernel(cells))
            seg_kernel.append(kernel_of[key])
        active = np.flatnonzero(np.any([k.active for k in kernels], axis=0))  # the (p, q) with a kernel
        ns, na = len(self._seg_elements), active.size
        # axial coefficients A^{pq}_{ji} per (node j, node i, segment), summed over the segment's elements
        pkey, pcoef = [], []
        for k, el in enumerate(self._seg_elements):
            ke = ax.element_matrices(el)
            conn = ax.connectivity[el]
            nj, ni = np.repeat(conn, npe, axis=1).ravel(), np.tile(conn, (1, npe)).ravel()
            pkey.append((nj * nn + ni) * ns + k)
            pcoef.append(np.stack([ke[pq // 3][pq % 3].ravel() for pq in active], axis=1))
        ukey, inv = np.unique(np.concatenate(pkey), return_inverse=True)
        coef = np.zeros((ukey.size, na))
        np.add.at(coef, inv, np.concatenate(pcoef))
        pair, seg = ukey // ns, ukey % ns  # sorted by (j, i), then segment
        upair, first, count = np.unique(pair, return_index=True, return_counts=True)
        if row_range is not None:  # the pairs of the rows' axial nodes (every node has its diagonal pair)
            j0, j1 = np.flatnonzero(self.used)[[row_range[0], row_range[1] - 1]] // (3 * M)
            keep = (upair // nn >= j0) & (upair // nn <= j1)
            upair, first, count = upair[keep], first[keep], count[keep]
        Jp, Ip = upair // nn, upair % nn
        # pairs grouped by the segments they belong to
        sig = np.full((upair.size, int(count.max())), -1, dtype=np.int64)
        for m in range(sig.shape[1]):
            has = count > m
            sig[has, m] = seg[first[has] + m]
        usig, gof = np.unique(sig, axis=0, return_inverse=True)
        gof = gof.ravel()
        groups = [_merged_kernel([kernels[seg_kernel[k]] for k in row if k >= 0], active) for row in usig]
        # block-CSR layout: row (j, s) holds the blocks of its pairs (j, i) in increasing i
        RL = np.stack([np.diff(g.indptr) for g in groups])[gof]  # (pairs, M) blocks per row of each pair
        ex = np.cumsum(RL, axis=0) - RL
        jstart = np.flatnonzero(np.concatenate([[True], Jp[1:] != Jp[:-1]]))
        off = ex - ex[np.repeat(jstart, np.diff(np.concatenate([jstart, [upair.size]])))]
        rowtot = np.zeros((nn, M), dtype=np.int64)
        rowtot[Jp[jstart]] = np.add.reduceat(RL, jstart, axis=0)
        bptr = np.concatenate([[0], np.cumsum(rowtot.ravel())])
        nb = int(bptr[-1])
        bdata = np.empty((nb, 3, 3))
        bcol = np.empty(nb, dtype=np.int64)
        for g, G in enumerate(groups):
            P = np.flatnonzero(gof == g)
            rows = np.repeat(np.arange(M), np.diff(G.indptr))
            within = np.arange(G.indices.size) - G.indptr[rows]
            C = np.concatenate([coef[first[P] + m] for m in range(G.merged)], axis=1)
            pos = bptr[Jp[P, None] * M + rows[None, :]] + off[P][:, rows] + within[None, :]
            # sum_seg sum_pq in the order of the Kronecker sum, by products and additions (no fused
            # multiply-add as in a matrix product): exact cancellations there stay exact zeros here.
            # Per block entry (c1, c2), only the terms whose kernel has that entry somewhere.
            planes = np.ascontiguousarray(G.V.reshape(C.shape[1], -1, 9).transpose(0, 2, 1))  # (t, c1 c2, s tau)
            acc = np.empty((9, P.size, planes.shape[2]))
            tmp = np.empty(acc.shape[1:])
            for c in range(9):
                terms = np.flatnonzero(np.any(planes[:, c] != 0.0, axis=1))
                if terms.size == 0:
                    acc[c] = 0.0
                for n, t in enumerate(terms):
                    if n == 0:
                        np.multiply(C[:, t, None], planes[t, c][None, :], out=acc[c])
                    else:
                        acc[c] += np.multiply(C[:, t, None], planes[t, c][None, :], out=tmp)
            bdata[pos.ravel()] = acc.reshape(9, -1).T.reshape(-1, 3, 3)
            bcol[pos.ravel()] = (Ip[P, None] * M + G.indices[None, :]).ravel()
        # to the reduced layout: used is per (node, term), repeated over the 3 components
        used = self.used[::3]
        red = np.cumsum(used) - 1
        if np.any(rowtot.ravel()[~used]) or not np.all(used[bcol]):
            raise RuntimeError(f"Beam {self.name!r}: the section integrals couple terms outside the expansion's "
                               "support (internal inconsistency)")
        nr = int(used.sum())
        idx = np.int32 if 9 * nb < np.iinfo(np.int32).max else np.int64
        bptr_used = np.concatenate([[0], bptr[1:][used]])
        lo, hi = (0, 3 * nr) if row_range is None else row_range
        b0, b1 = lo // 3, (hi + 2) // 3  # the block rows (3 scalar rows each) that hold [lo, hi)
        p0, p1 = int(bptr_used[b0]), int(bptr_used[b1])
        K = sp.bsr_array((bdata[p0:p1], red[bcol[p0:p1]].astype(idx), (bptr_used[b0:b1 + 1] - p0).astype(idx)),
                         shape=(3 * (b1 - b0), 3 * nr)).tocsr()
        if (lo - 3 * b0, hi - 3 * b0) != (0, K.shape[0]):  # a range that starts or ends inside a block row
            K = sp.csr_array(K[lo - 3 * b0: hi - 3 * b0])
        K.eliminate_zeros()
        return K

    def _assemble_dense(self, kernels: list[list[list[object]]]) -> sp.csr_array:
        """Dense section kernels (Taylor): K directly in block-CSR with one 3M x 3M block per
        pair of axial nodes that share an element, K_ij = sum_seg sum_pq A^{pq}_seg,ij G^{pq}_seg.
        """
        conn = self.axial.connectivity
        npe = conn.shape[1]
        pairs = np.unique(np.column_stack([np.repeat(conn, npe, axis=1).ravel(),
                                           np.tile(conn, (1, npe)).ravel()]), axis=0)  # sorted by row
        rows, cols = pairs[:, 0], pairs[:, 1]
        m = 3 * self.M
        blocks = np.zeros((pairs.shape[0], m, m))
        for el, G in zip(self._seg_elements, kernels):
            A = self.axial.matrices(el)
            for p in range(3):
                for q in range(3):
                    if G[p][q] is None:
                        continue
                    coef = np.asarray(A[p][q][rows, cols]).ravel()
                    nz = np.flatnonzero(coef)
                    blocks[nz] += coef[nz, None, None] * np.asarray(G[p][q])[None, :, :]
        nn = self.axial.num_nodes
        indptr = np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=nn))])
        K = sp.bsr_array((blocks, cols, indptr), shape=(nn * m, nn * m)).tocsr()
        if not self.used.all():
            K = K[self.used][:, self.used]
        K = sp.csr_array(K)
        K.eliminate_zeros()
        return K

    # ------------------------------------------------------------------ point operators
    def _segments_vectorised(self, y: npt.NDArray[np.float64]) -> npt.NDArray[np.int64]:
        e = np.asarray(self.axial.ends)
        tol = 1e-10 * (e[-1] - e[0])
        bad = (y < e[0] - tol) | (y > e[-1] + tol)
        if bad.any():
            raise OutsideDomainError(
                f"Beam {self.name!r}: y = {y[bad][0]:g} lies outside [{e[0]:g}, {e[-1]:g}].")
        k = np.clip(np.searchsorted(e, y, side="right") - 1, 0, self.axial.num_elements - 1)
        return self._element_segment[k]

    def locate_segments(self, points: npt.ArrayLike) -> npt.NDArray[np.int64]:
        """Segment holding each 3D point in its material, -1 where none does.

        A point on an element end between two segments (e.g. the face of a hole) belongs
        to whichever of them has material at its (x, z); the beam field is continuous there.
        """
        P = np.atleast_2d(np.asarray(points, dtype=float))
        e = np.asarray(self.axial.ends)
        tol = 1e-10 * (e[-1] - e[0])
        y = P[:, 1]
        out = np.full(P.shape[0], -1, dtype=np.int64)
        inside = (y >= e[0] - tol) & (y <= e[-1] + tol)
        k = np.clip(np.searchsorted(e, y, side="right") - 1, 0, self.axial.num_elements - 1)
        right = self._element_segment[k]
        # the element on the other side of an element end
        near = np.argmin(np.abs(y[:, None] - e[None, :]), axis=1)
        at_end = np.abs(y - e[near]) <= tol
        other_el = np.where(near == k, k - 1, k + 1)
        other_el = np.clip(other_el, 0, self.axial.num_elements - 1)
        left = np.where(at_end, self._element_segment[other_el], right)
        xz = P[:, [0, 2]]
        for cand in (right, left):
            todo = np.flatnonzero(inside & (out < 0))
            for seg in np.unique(cand[todo]):
                idx = todo[cand[todo] == seg]
                found = self.section.locate(xz[idx], cells=self._seg_cells[seg])
                out[idx[found >= 0]] = seg
        return out

    def contains(self, points: npt.ArrayLike) -> npt.NDArray[np.bool_]:
        """Which 3D points lie in the beam's material (holes excluded, boundaries included)."""
        return self.locate_segments(points) >= 0

    def point_operator(self, points: npt.ArrayLike, derivative: str | None = None,
                       tied: bool = False) -> sp.csr_array:
        """Sparse (3n, ndofs) map from beam dofs to u (or a derivative of u) at 3D points.

        Row 3 p + c is component c of u at point p: u_c(x_p) = F_tau(x_p, z_p) N_i(y_p)
        u_{tau i c}. With ``derivative`` in {"x", "y", "z"} the rows give u_{c,d}; ``tied``
        uses the tied axial functions N-bar of an MITC mesh (for its shear strains).
        Points are located in the section cells of the segment that holds their y (a
        point in a hole raises :class:`OutsideDomainError`).
        """
        P = np.atleast_2d(np.asarray(points, dtype=float))
        if P.ndim != 2 or P.shape[1] != 3:
            raise InputError(f"Beam {self.name!r}: points must be an (n, 3) array of (x, y, z), got {P.shape}.")
        if not np.all(np.isfinite(P)):
            raise InputError(f"Beam {self.name!r}: points contain NaN or infinite coordinates.")
        n = P.shape[0]
        if n == 0:  # e.g. a rank of a distributed output mesh that holds no part of this beam
            return sp.csr_array((0, self.num_dofs))
        self._segments_vectorised(P[:, 1])  # raises for y outside the beam
        seg = self.locate_segments(P)
        if np.any(seg < 0):
            p = P[np.flatnonzero(seg < 0)[0]]
            raise OutsideDomainError(
                f"Beam {self.name!r}: point ({p[0]:g}, {p[1]:g}, {p[2]:g}) lies outside the beam's material "
                "(outside its section or in a hole of the segment at that y).")
        blocks = []
        order = []
        for k in np.unique(seg):
            idx = np.flatnonzero(seg == k)
            Fs = self.expansion.evaluate(P[idx][:, [0, 2]], derivatives=derivative in ("x", "z"),
                                         cells=self._seg_cells[k])
            Ns = self.axial.evaluate(P[idx, 1], derivatives=derivative == "y", elements=self._seg_elements[k],
                                     tied=tied)
            F = {None: Fs[0], "y": Fs[0], "x": Fs[1] if len(Fs) > 1 else None,
                 "z": Fs[2] if len(Fs) > 1 else None}[derivative]
            N = Ns[1] if derivative == "y" else Ns[0]
            blocks.append(_face_split(N, F, self.M))
            order.append(idx)
        R = sp.vstack(blocks, format="csr")
        perm = np.empty(n, dtype=np.int64)
        perm[np.concatenate(order)] = np.arange(n)
        R = R[perm]  # back to the caller's point order
        # interleave components: row 3p+c, column 3 col + c
        R = sp.kron(R, sp.eye_array(3), format="coo")
        cols = self._full_to_reduced[R.col]
        keep = cols >= 0
        if np.any(np.abs(R.data[~keep]) > 1e-12 * max(1.0, np.abs(R.data).max())):
            raise RuntimeError("point operator touches unused dofs (internal inconsistency)")
        return sp.csr_array((R.data[keep], (R.row[keep], cols[keep])), shape=(3 * n, self.num_dofs))

    def strain_operator(self, points: npt.ArrayLike) -> sp.csr_array:
        """Sparse (6n, ndofs) map from beam dofs to the engineering strains at points (Voigt)."""
        P = np.atleast_2d(np.asarray(points, dtype=float))
        n = P.shape[0]
        E = None
        for D, a, s in _strain_parts(self.axial.mitc):
            d = "xyz"[[1, 0, 2].index(s)]  # the section factor names the derivative (F,x F F,z)
            G = self.point_operator(P, derivative=d, tied=a == 2)  # (3n, ndof), rows 3p + c = u_{c,d}
            term = sp.kron(sp.eye_array(n), D, format="csr") @ G
            E = term if E is None else E + term
        return sp.csr_array(E)

    def __repr__(self) -> str:
        return (f"Beam({self.name!r}, {self.kinematics}, {self.axial.num_elements} x {self.axial.element}, "
                f"dofs={self.num_dofs}, segments={len(self.segments)})")


@dataclass(frozen=True)
class _BlockKernel:
    """Section kernels G^{pq} of a segment as 3 x 3 blocks on an (M, M) term pattern.

    Attributes:
        indptr, indices: CSR pattern of the blocks (rows s, columns tau, sorted).
        V: (9, nnz, 3, 3) block values of G^{pq}, pq = 3 p + q.
        active: (9,) which G^{pq} are not zero.
        merged: number of kernels merged onto this pattern (:func:`_merged_kernel`; V then holds
            their active G^{pq}, one kernel after another).
    """

    indptr: npt.NDArray[np.int64]
    indices: npt.NDArray[np.int64]
    V: npt.NDArray[np.float64]
    active: npt.NDArray[np.bool_]
    merged: int = 1


def _union_pattern(mats: list[object], M: int) -> tuple[npt.NDArray[np.int64], list[npt.NDArray[np.float64]]]:
    """The union of the patterns of sparse (M, M) matrices, as sorted keys ``row * M + col``, and each
    matrix's entries on it (zero where it has none; duplicates summed).

    Section integrals of one space usually share their pattern: then it is taken as it is.
    """
    csr = []
    for A in mats:
        A = sp.csr_array(A)
        if not A.has_canonical_format:
            A = A.copy()
            A.sum_duplicates()
        csr.append(A)
    ref = csr[0]
    if all(np.array_equal(A.indptr, ref.indptr) and np.array_equal(A.indices, ref.indices) for A in csr[1:]):
        keys = np.repeat(np.arange(M, dtype=np.int64), np.diff(ref.indptr)) * M + ref.indices
        return keys, [np.asarray(A.data, dtype=float) for A in csr]
    keys_each = [np.repeat(np.arange(M, dtype=np.int64), np.diff(A.indptr)) * M + A.indices for A in csr]
    keys = np.unique(np.concatenate(keys_each))
    vals = []
    for A, k in zip(csr, keys_each):
        v = np.zeros(keys.size)
        v[np.searchsorted(keys, k)] = A.data
        vals.append(v)
    return keys, vals


def _merged_kernel(kernels: list[_BlockKernel], active: npt.NDArray[np.int64]) -> _BlockKernel:
    """The kernels' active G^{pq} on the union of their patterns: V (len(kernels) * len(active), nnz, 3, 3)."""
    on = np.isin(np.arange(9), active)
    if len(kernels) == 1:
        k = kernels[0]
        return _BlockKernel(k.indptr, k.indices, k.V[active], on)
    M = kernels[0].indptr.size - 1
    keys = [np.repeat(np.arange(M), np.diff(k.indptr)) * M + k.indices for k in kernels]
    ukeys = np.unique(np.concatenate(keys))
    V = np.zeros((len(kernels), active.size, ukeys.size, 3, 3))
    for m, (k, key) in enumerate(zip(kernels, keys)):
        V[m][:, np.searchsorted(ukeys, key)] = k.V[active]
    rows = ukeys // M
    indptr = np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=M))])
    return _BlockKernel(indptr, ukeys % M, V.reshape(-1, ukeys.size, 3, 3), on, len(kernels))


def _face_split(N: sp.csr_array, F: sp.csr_array, M: int) -> sp.csr_array:
    """Row-wise Kronecker product: row p = kron(N[p], F[p]), columns i * M + tau."""
    N = sp.coo_array(N)
    F = sp.csr_array(F)
    F.sum_duplicates()
    n = N.shape[0]
    # Pair every nonzero of N with the nonzeros of F in the same row.
    Fptr = F.indptr
    counts = Fptr[N.row + 1] - Fptr[N.row]
    rep_row = np.repeat(N.row, counts)
    rep_col = np.repeat(N.col, counts)
    rep_val = np.repeat(N.data, counts)
    starts = np.repeat(Fptr[N.row], counts)
    within = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    fidx = starts + within
    cols = rep_col * M + F.indices[fidx]
    vals = rep_val * F.data[fidx]
    return sp.csr_array((vals, (rep_row, cols)), shape=(n, N.shape[1] * M))


def _cell_sample_points(section: CrossSection, cells: npt.NDArray[np.int32], per_side: int) -> npt.NDArray[np.float64]:
    """Interior sample points (n, 2) of section cells: a per_side x per_side bilinear grid in each
    quadrilateral, the interior points of the degree ``per_side + 2`` barycentric lattice in each triangle.
    """
    v = section.cell_vertices()[cells]  # (nc, nv, 2), counter-clockwise
    if v.shape[1] == 4:
        s = (np.arange(per_side) + 0.5) / per_side
        a, b = (g.ravel() for g in np.meshgrid(s, s, indexing="ij"))
        w = np.stack([(1 - a) * (1 - b), a * (1 - b), a * b, (1 - a) * b], axis=1)  # (np, 4)
    else:
        d = per_side + 2
        ij = np.array([(i, j) for i in range(1, d) for j in range(1, d - i)])
        w = np.column_stack([ij[:, 0], ij[:, 1], d - ij.sum(axis=1)]) / d
    return np.einsum("pv,cvk->cpk", w, v).reshape(-1, 2)


def beam_rigid_modes(beam: Beam, centre: npt.ArrayLike, rtol: float = 1e-8) -> npt.NDArray[np.float64] | None:
    """Generalised coefficients (6, beam.num_dofs) of the 6 rigid-body motions of a beam.

    ``u = t`` (3 translations) and ``u = e_a x (x - centre)`` (3 rotations) are linear in
    (x, y, z), hence exact in any TE (N >= 1) or LE expansion and any Lagrange axial element.
    At an axial node only that node's N_i is non-zero, so the coefficients follow node by node
    from a least-squares fit of F_tau at interior points of the section cells of the adjacent
    elements. Used as the GAMG near null space of the condensed system.

    Args:
        beam: The beam.
        centre: Centre of the rotations (3,).
        rtol: Largest relative fit residual accepted.

    Returns:
        The modes, or None if the expansion cannot represent them (fit residual above rtol).
    """
    import scipy.sparse.linalg as spla

    c = np.asarray(centre, dtype=np.float64)
    M = beam.M
    R = np.zeros((6, beam.num_dofs))
    ax = beam.axial
    ends = np.asarray(ax.ends)
    fits: dict[bytes, tuple] = {}  # one fit per distinct cell set (segments repeat along the beam)
    for i in range(ax.num_nodes):
        elems = np.flatnonzero(np.any(ax.connectivity == i, axis=1))
        segs = {beam.segment_at(0.5 * (ends[e] + ends[e + 1])) for e in elems}
        cells = np.unique(np.concatenate([beam.segment_cells(k) for k in segs])).astype(np.int32)
        key = cells.tobytes()
        if key not in fits:
            per_side = max(4, int(np.ceil(np.sqrt(2.0 * M / cells.size))) + 1)
            xz = _cell_sample_points(beam.section, cells, per_side)
            F = sp.csr_array(beam.expansion.evaluate(xz, cells=cells)[0])  # (n, M)
            lu = None
            if M > 300 and (beam.expansion.nodal or F.nnz <= 0.1 * F.shape[0] * M):
                # Large Lagrange (nodal) or other cell-local expansions (HL): F is sparse (a sample sees
                # its cell's terms only) and its normal matrix is a well-conditioned sampled mass matrix;
                # dense least squares cost 30 s for 3,500 section nodes (HL4 on S2: 43 s of a 53 s solve).
                try:
                    lu = spla.splu(sp.csc_matrix(F.T @ F))
                except RuntimeError:  # singular normal matrix: fall back to dense least squares
                    lu = None
            if lu is not None:
                fits[key] = (xz, F, lambda rhs, F=F, lu=lu: lu.solve(np.asarray(F.T @ rhs)))
            else:
                Fd = F.toarray()
                fits[key] = (xz, F, lambda rhs, Fd=Fd: np.linalg.lstsq(Fd, rhs, rcond=None)[0])
        xz, F, fit = fits[key]
        X = np.column_stack([xz[:, 0], np.full(xz.shape[0], ax.nodes[i]), xz[:, 1]])
        U = rigid_body_motions(X, c)
        rhs = U.transpose(1, 0, 2).reshape(xz.shape[0], 18)
        A = fit(rhs)
        if np.linalg.norm(F @ A - rhs) > rtol * np.linalg.norm(rhs):
            return None
        coef = A.reshape(M, 6, 3).transpose(1, 0, 2)  # (mode, term, component)
        d = beam.dof(i, np.arange(M)[:, None], np.arange(3)[None, :])  # (M, 3)
        ok = d >= 0
        R[:, d[ok]] = coef[:, ok]
    return R
