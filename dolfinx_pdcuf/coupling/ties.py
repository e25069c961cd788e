"""Coupling of PD zones to CUF beams: interface detection, tied particles, the matrix B.

Lagrange-multiplier coupling of Pagani & Carrera (IJNME 2020), docs/method/coupling.md. For
every tied particle k

    Pi_k = lambda_k^T (u_k^PD - u^FE(x_k)),   u^FE(x_k) = F_tau(x_k, z_k) N_i(y_k) u_{tau i},

which assembles to the constraint ``B U = 0`` with, in the global layout
``[PD dofs of block 0 | PD dofs of block 1 | ... | FE dofs]``,

    B_k = [ ... +I_3 (on the dofs of particle k) ... | -E(x_k) (beam point operator) ].

Interfaces handled here are the *end-face* interfaces of the bar benchmark (scene
S1): a beam whose axial range ends inside (or on the boundary of) the y-range of a PD zone.
The interface plane is that beam end y_I. The tied particles are the particles of the zone
that lie on the beam side of y_I within ``thickness`` of it:

- ``thickness = 0`` (variant (a), the paper's): only the particles on the plane y = y_I (the
  zone's face layer in the grid-node layout). They sit on the beam's end section.
- ``thickness > 0`` (variant (b), a volume layer for the PD boundary condition): the tied
  layer must lie where the beam is (the beam field is never extrapolated beyond the beam's
  end). So the PD zone must *overlap* the beam by at least ``thickness``: for S1 with
  delta = 3 the zone is y in [37, 63] while the beams stay [0, 40] and [60, 100].
- ``thickness = None`` (default): the whole overlap, i.e. every particle where the beam is;
  the zone's geometry then selects (a) or (b).

Double counting in the overlap. The tied particles follow the beam exactly, so the bonds
*between two tied particles* only add stiffness to the beam over the overlap, where the beam
already carries the material. ``tied_bonds="drop"`` removes these bonds from K^PD (the tied
layer becomes a pure PD volume boundary condition: a fictitious layer whose mutual bonds are
irrelevant to the free particles); the bonds from tied to free particles are the load path
and are always kept. ``tied_bonds="keep"`` keeps K^PD as it is (the paper's model for the
face layer). Default ``"auto"``: drop for a volume layer, keep for the face layer. A material
with its own assembly drops the tied layer's energy by its own rule when it has one
(``stiffness_without``; LPS: the tied-tied pair terms and the tied particles' dilatation energy,
:meth:`~dolfinx_pdcuf.peridynamics.lps.LPSAssembly.stiffness_without`).

Measured on S1 (TE1, delta = 3, node layout; tests/test_coupling.py), axial displacement of
the end y = 40 of the clamped beam [0, 40] against the same beam alone under the same load:
face layer -0.1 % (keep) / +0.3 % (drop); volume layer one horizon thick -1.2 % (drop) and
-6.4 % (keep: the double counting). The volume layer removes the interface kink (strain next
to the interface over mid-zone strain): 2.37 with the face layer, 1.06 with the volume layer
(1.40 / 1.06 at delta = 2); nu in the zone changes by < 0.001.

:func:`tied_particles` (what a :class:`Tie` without explicit particles uses) finds end-face
interfaces only and raises a clear error for a lateral one (a PD zone embedded in a beam whose
section has a hole, S2/S3); scenes tie every interface, end faces and lateral faces alike, by
the general rule of :func:`material_particles` (explicit particles of each Tie).

Every rank builds the ties and B whole (scipy); the coupled system distributes their rows
(:mod:`~dolfinx_pdcuf.coupling.system`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import numpy.typing as npt
import scipy.sparse as sp

from dolfinx_pdcuf.cuf.beam import Beam
from dolfinx_pdcuf.errors import InputError, OutsideDomainError
from dolfinx_pdcuf.peridynamics import PDBlock

__all__ = [
    "TIED_BONDS",
    "Interface",
    "Tie",
    "coupling_matrix",
    "find_interface",
    "material_particles",
    "tied_particles",
]


TiedBonds = Literal["auto", "keep", "drop"]


TIED_BONDS: tuple[str, ...] = ("auto", "keep", "drop")


#: Tolerance, in units of the grid spacing dx, of the geometric tests on particle positions.
PLANE_RTOL: float = 1e-6


@dataclass(frozen=True)
class Tie:
    """Declarative tie of one PD zone to one beam across an end-face interface.

    Args:
        block: Index of the PD block in the hybrid model's list of blocks, or the zone's name.
        beam: Name of the beam (``Beam.name``).
        thickness: Depth of the tied layer, measured from the interface plane into the beam
            side (length unit of the scene). 0: the face layer only (variant (a)); about one
            horizon: a volume layer (variant (b)), which needs the zone to overlap the beam
            by at least this length. None (default): the whole overlap of zone and beam, i.e.
            every particle that lies where the beam is; the zone's geometry then chooses the
            variant (the paper's zone [40, 60]: face layer; a zone [40 - delta, 60 + delta]:
            volume layer one horizon thick).
        tied_bonds: ``"keep"``, ``"drop"`` (remove the bonds between two tied particles, so
            that the overlap is not counted twice) or ``"auto"`` (drop for a volume layer,
            keep for the face layer, see :attr:`drops_tied_bonds`).
        particles: explicit tied particle indices (e.g. chosen by the scene builder from the
            geometry, :func:`material_particles`, for zones embedded in a holed beam); then
            ``thickness`` is the depth of that layer (0: a face layer) and no end-face
            interface is looked for.
    """

    block: int | str
    beam: str
    thickness: float | None = None
    tied_bonds: TiedBonds = "auto"
    particles: npt.NDArray[np.int64] | None = field(default=None, compare=False, repr=False)

    def __post_init__(self) -> None:
        if isinstance(self.block, bool) or not isinstance(self.block, (int, np.integer, str)):
            raise InputError(f"Tie: block = {self.block!r} must be a block index (int) or a PD zone name (str).")
        if not isinstance(self.beam, str):
            raise InputError(f"Tie: beam = {self.beam!r} must be a beam name (str).")
        t = self.thickness
        if t is not None and (isinstance(t, bool) or not isinstance(t, (int, float, np.floating, np.integer))
                              or not np.isfinite(t) or t < 0):
            raise InputError(
                f"Tie: thickness = {t!r} must be None (the whole overlap) or a finite length >= 0 (0: face layer).")
        if self.tied_bonds not in TIED_BONDS:
            raise InputError(f"Tie: tied_bonds = {self.tied_bonds!r}; expected one of {TIED_BONDS}.")
        if self.particles is not None:
            p = np.unique(np.asarray(self.particles, dtype=np.int64).ravel())
            if p.size == 0:
                raise InputError(
                    f"Tie of PD zone {self.block!r} to beam {self.beam!r}: the explicit particle set is empty.")
            if t is None:
                raise InputError("Tie: with explicit particles give the layer's thickness (0 for a face layer).")
            object.__setattr__(self, "particles", p)

    def drops_tied_bonds(self, interface: Interface) -> bool:
        """Whether the bonds among the tied particles are removed from K^PD.

        ``"auto"``: dropped when the tied layer has a thickness (the zone overlaps the beam),
        kept for the face layer (whose in-plane bonds carry no axial load; the paper's model).

        Args:
            interface: The tie's interface (gives the thickness when ``thickness`` is None).
        """
        if self.tied_bonds == "auto":
            return self.layer_thickness(interface) > 0.0
        return self.tied_bonds == "drop"

    def layer_thickness(self, interface: Interface) -> float:
        """The tied layer's depth: ``thickness``, or the overlap when it is None."""
        return float(interface.overlap if self.thickness is None else self.thickness)


@dataclass(frozen=True)
class Interface:
    """An end-face interface between a PD zone and a beam (plain data).

    Attributes:
        y: Position of the interface plane (an end of the beam's axial range).
        side: ``-1`` if the beam lies at y <= y_I (the beam ends there), ``+1`` if it lies at
            y >= y_I (the beam starts there).
        overlap: Length over which the zone reaches into the beam (0 for the paper's layout).
    """

    y: float
    side: int
    overlap: float


def find_interface(block: PDBlock, beam: Beam) -> Interface:
    """Find the end-face interface between a PD zone and a beam from their geometry.

    Args:
        block: The PD block.
        beam: The beam.

    Returns:
        The interface (plane position, beam side, overlap length).

    Raises:
        InputError: If the zone and the beam do not touch, if the beam runs through the zone
            (a lateral interface, not supported yet), or if both beam ends lie in the zone.
    """
    lo, hi = block.bounds()
    ylo, yhi = float(lo[1]), float(hi[1])
    a, b = float(beam.axial.y0), float(beam.axial.y1)
    tol = PLANE_RTOL * block.dx
    name = f"PD zone {block.zone.name!r} (y in [{ylo:g}, {yhi:g}]) and beam {beam.name!r} (y in [{a:g}, {b:g}])"
    if b < ylo - tol or a > yhi + tol:
        raise InputError(
            f"{name} do not touch: the zone is tied to a beam it does not reach. Tie it to the beam whose "
            "end lies on the zone's face, or move the zone.")
    a_in = ylo - tol <= a <= yhi + tol
    b_in = ylo - tol <= b <= yhi + tol
    if a_in and b_in:
        raise InputError(
            f"{name}: both beam ends lie in the zone, so the interface plane is ambiguous; split the beam "
            "so that each piece ends on one face of the zone.")
    if not (a_in or b_in):
        raise InputError(
            f"{name}: the beam runs through the zone (a lateral interface through a holed section); Tie "
            "handles end-face interfaces only so far.")
    if b_in:
        return Interface(y=b, side=-1, overlap=max(0.0, b - ylo))
    return Interface(y=a, side=+1, overlap=max(0.0, yhi - a))


def tied_particles(block: PDBlock, beam: Beam, thickness: float | None = None) -> npt.NDArray[np.int64]:
    """Particles of a PD zone tied to a beam: those on the beam side of the interface plane.

    A particle k is tied if ``0 <= side * (y_k - y_I) <= thickness`` (the interface
    zone I), with a tolerance of ``1e-6 dx``. Every tied particle lies in the beam's
    axial range, so the beam's point operator evaluates it without extrapolation.

    Args:
        block: The PD block.
        beam: The beam.
        thickness: Depth of the tied layer into the beam side (0: the face layer; None: the
            whole overlap of zone and beam).

    Returns:
        Sorted particle indices.

    Raises:
        InputError: If the zone does not touch the beam, if ``thickness`` exceeds the overlap
            of zone and beam (the layer would lie beyond the beam's end), or if no particle
            lies in the layer (e.g. the cell layout with a face-only tie).
    """
    itf = find_interface(block, beam)
    tol = PLANE_RTOL * block.dx
    thickness = itf.overlap if thickness is None else float(thickness)
    z = f"PD zone {block.zone.name!r} tied to beam {beam.name!r} at y = {itf.y:g}"
    if thickness > itf.overlap + tol:
        lo, hi = block.bounds()
        want = (itf.y - thickness, float(hi[1])) if itf.side < 0 else (float(lo[1]), itf.y + thickness)
        raise InputError(
            f"{z}: the tied layer of thickness {thickness:g} must lie where the beam is, but the zone overlaps "
            f"the beam by only {itf.overlap:g}. Extend the zone into the beam (its y-range towards "
            f"{want[0]:g} .. {want[1]:g}) or use thickness <= {itf.overlap:g}.")
    d = itf.side * (block.x[:, 1] - itf.y)
    idx = np.flatnonzero((d >= -tol) & (d <= thickness + tol))
    if idx.size == 0:
        raise InputError(
            f"{z}: no particle lies within {thickness:g} of the interface plane on the beam side (layout "
            f"{block.zone.layout!r}, dx = {block.dx:g}). Use the 'node' layout for a face-layer tie, or a "
            "zone overlapping the beam with thickness >= dx/2 for the 'cell' layout.")
    return idx.astype(np.int64)


def material_particles(block: PDBlock, beam: Beam, core_lo: npt.ArrayLike, core_hi: npt.ArrayLike,
                       rtol: float = PLANE_RTOL) -> npt.NDArray[np.int64]:
    """Particles of a PD zone that lie in the beam's material and not strictly inside the core.

    The general interface rule (end faces and lateral faces alike, docs/method/coupling.md):
    the PD *core* is the box modelled by PD only (the footprint the beam's section leaves
    out over the core's y-range); the zone may reach beyond it into the surrounding beam
    material by an overlap. The particles that lie in beam material (its section cells at
    their y, holes excluded, boundaries included) are the tied ones: on the core's faces
    that touch the beam (the face layer, overlap 0) and in the overlap. Particles on free
    faces touch no beam material and stay free.

    Args:
        block: The PD block.
        beam: The beam.
        core_lo: Lower corner of the core box.
        core_hi: Upper corner of the core box.
        rtol: Tolerance in units of dx for "strictly inside".

    Returns:
        Sorted particle indices (possibly empty).
    """
    lo, hi = np.asarray(core_lo, dtype=float), np.asarray(core_hi, dtype=float)
    x = block.x
    tol = rtol * block.dx
    interior = np.all((x > lo + tol) & (x < hi - tol), axis=1)
    a, b = beam.axial.y0, beam.axial.y1
    cand = np.flatnonzero(~interior & (x[:, 1] >= a - tol) & (x[:, 1] <= b + tol))
    if cand.size == 0:
        return cand.astype(np.int64)
    return cand[beam.contains(x[cand])].astype(np.int64)


def beam_operator_at(beam: Beam, points: npt.NDArray[np.float64], what: str) -> sp.csr_array:
    """The beam's point operator at tied particles, with an error that names the particle.

    Args:
        beam: The beam.
        points: Particle coordinates (n, 3).
        what: Description of the tie, for messages.

    Returns:
        Sparse (3n, beam.num_dofs), rows ``3p + c`` = u_c at point p.

    Raises:
        OutsideDomainError: If a tied particle lies outside the beam's section (or in a hole).
    """
    try:
        return beam.point_operator(points)
    except OutsideDomainError as exc:
        raise OutsideDomainError(
            f"{what}: a tied particle lies outside the beam's cross-section ({exc}). The PD zone's face must "
            "lie within the section it is tied to; check the zone's x/z extent against the section.") from exc


def coupling_matrix(
    blocks: Sequence[PDBlock],
    beams: Sequence[Beam],
    pd_offsets: npt.ArrayLike,
    fe_offsets: npt.ArrayLike,
    tied: Sequence[tuple[int, int, npt.NDArray[np.int64]]],
) -> tuple[sp.csr_array, list[slice]]:
    """Assemble B (docs/method/coupling.md): 3 rows per tied particle, ``+I`` on PD, ``-E`` on FE.

    Args:
        blocks: The PD blocks.
        beams: The beams (in the FE layout's order).
        pd_offsets: Start of each block's dofs in the global layout (len(blocks) + 1 entries).
        fe_offsets: Start of each beam's dofs in the global layout (len(beams) + 1 entries,
            already shifted by the number of PD dofs).
        tied: One ``(block index, beam index, particle indices)`` per tie.

    Returns:
        B as CSR (3 n_tied, n_total) and, per tie, the slice of its rows.
    """
    pdo = np.asarray(pd_offsets, dtype=np.int64)
    feo = np.asarray(fe_offsets, dtype=np.int64)
    n_total = int(feo[-1])
    data: list[npt.NDArray[np.float64]] = []
    ri: list[npt.NDArray[np.int64]] = []
    ci: list[npt.NDArray[np.int64]] = []
    rows: list[slice] = []
    r0 = 0
    for bi, mi, p in tied:
        n = p.size
        what = f"tie of PD zone {blocks[bi].zone.name!r} to beam {beams[mi].name!r}"
        E = sp.coo_array(beam_operator_at(beams[mi], blocks[bi].x[p], what))
        # +I on the particle's own dofs: row 3k + c -> column pd_offset + 3 p_k + c
        data += [np.ones(3 * n), -E.data]
        ri += [r0 + np.arange(3 * n), r0 + E.row.astype(np.int64)]
        ci += [pdo[bi] + (3 * p[:, None] + np.arange(3)[None, :]).ravel(), feo[mi] + E.col.astype(np.int64)]
        rows.append(slice(r0, r0 + 3 * n))
        r0 += 3 * n
    if r0 == 0:
        return sp.csr_array((0, n_total)), rows
    B = sp.csr_array(sp.coo_array((np.concatenate(data), (np.concatenate(ri), np.concatenate(ci))),
                                  shape=(r0, n_total)))
    B.sum_duplicates()
    return B, rows
