"""Joints between CUF beams of different kinematics: variable kinematics along the axis.

A scene pays for section-deformable kinematics (LE) only where it needs them (next to the
PD zones) and uses cheap ones (TE1, TE2) elsewhere: the beam is cut into pieces, one
:class:`~dolfinx_pdcuf.cuf.beam.Beam` per kinematics, and consecutive pieces meet at a
:class:`BeamJoint`.

The pieces are joined by Lagrange multipliers in the space of the *coarser* expansion c
(the one with fewer terms), the mortar choice: over the joint section Omega,

    int_Omega F^c_s (u^c - u^f) dOmega = 0     for every term s of c and every component,

i.e. the coarse section's displacement is the L2 projection of the fine one,
``u^c = S_cc^-1 S_cf u^f`` (S_cc the coarse section mass matrix, S_cf the mixed one). The
coarse dofs of the joint's axial node are thereby *slaves* of the fine ones, and the joint is
eliminated exactly (``u = Z u``, no multiplier unknowns; SPD systems stay SPD). Why this
side: a multiplier space no richer than the coarse trace is inf-sup stable and passes the
patch test (any field the coarse kinematics represents is represented by the fine one as
well, and the projection reproduces it); collocating the fine nodes on the coarse field
instead would force the LE section to stay TE-shaped at the joint.

All section integrals are Gauss quadratures on the fine side's cells at the joint
(exact when both expansions live on the same section mesh, or the coarse one is TE).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import scipy.linalg as sla
import scipy.sparse as sp

from dolfinx_pdcuf.cuf.beam import Beam
from dolfinx_pdcuf.cuf.quadrature import cell_quadrature
from dolfinx_pdcuf.errors import InputError

__all__ = ["BeamJoint", "JointConstraint", "joint_constraint", "joint_map"]


@dataclass(frozen=True)
class BeamJoint:
    """Beam ``a`` and beam ``b`` meet at the section y (an end of each; their kinematics may differ).

    Args:
        a, b: names of the two beams.
        y: the joint's axial coordinate; default the end of ``a`` that is an end of ``b``.
    """

    a: str
    b: str
    y: float | None = None

    def __post_init__(self) -> None:
        if self.a == self.b:
            raise InputError(f"BeamJoint: a beam cannot be joined to itself ({self.a!r}).")
        if self.y is not None and not np.isfinite(self.y):
            raise InputError(f"BeamJoint({self.a!r}, {self.b!r}): y={self.y!r} must be finite.")


@dataclass(frozen=True)
class JointConstraint:
    """``u[slaves] = T @ u[masters]`` in the local dof layouts of two beams.

    Attributes:
        coarse, fine: indices (0: a, 1: b) of the slave and master beam.
        slaves: dofs of the coarse beam at the joint node (3 M_c).
        masters: dofs of the fine beam at the joint node.
        T: dense (slaves, masters) map.
        y: the joint section.
    """

    coarse: int
    fine: int
    slaves: npt.NDArray[np.int64]
    masters: npt.NDArray[np.int64]
    T: npt.NDArray[np.float64]
    y: float


def _end_at(beam: Beam, y: float, tol: float) -> int:
    """0 if the beam starts at y, 1 if it ends there, -1 otherwise."""
    if abs(beam.axial.y0 - y) <= tol:
        return 0
    if abs(beam.axial.y1 - y) <= tol:
        return 1
    return -1


def joint_constraint(joint: BeamJoint, a: Beam, b: Beam) -> JointConstraint:
    """The mortar constraint of a joint (module notes), as slave dofs of the coarser beam.

    Raises:
        InputError: the beams do not meet at y (y must be the end of one and the start of the
            other), their joint sections differ in area, or the coarse section mass matrix is
            singular there (the coarse expansion vanishes on the joint's cells).
    """
    tol = 1e-9 * max(abs(a.axial.y1 - a.axial.y0), abs(b.axial.y1 - b.axial.y0))
    if joint.y is None:
        ys = [v for v in (a.axial.y0, a.axial.y1) if _end_at(b, v, tol) >= 0]
        if not ys:
            raise InputError(
                f"{joint}: beams {a.name!r} [{a.axial.y0:g}, {a.axial.y1:g}] and {b.name!r} "
                f"[{b.axial.y0:g}, {b.axial.y1:g}] share no end; a joint needs the end of one to be the start "
                "of the other.")
        y = float(ys[0])
    else:
        y = float(joint.y)
    ea, eb = _end_at(a, y, tol), _end_at(b, y, tol)
    if ea < 0 or eb < 0 or ea == eb:
        raise InputError(
            f"{joint}: y = {y:g} must be the end of one beam and the start of the other; beam {a.name!r} spans "
            f"[{a.axial.y0:g}, {a.axial.y1:g}], beam {b.name!r} [{b.axial.y0:g}, {b.axial.y1:g}].")
    coarse, fine = (0, 1) if a.M <= b.M else (1, 0)
    bc, bf = (a, b) if coarse == 0 else (b, a)
    cells_f = bf.segment_cells(bf.segment_at(y))
    cells_c = bc.segment_cells(bc.segment_at(y))
    area_f, area_c = bf.section.area(cells_f), bc.section.area(cells_c)
    if abs(area_f - area_c) > 1e-8 * max(area_f, area_c):
        raise InputError(
            f"{joint}: the sections of {bc.name!r} and {bf.name!r} at y = {y:g} differ (areas {area_c:g} and "
            f"{area_f:g}); joined beams must have the same section (and the same holes) at the joint. A joint "
            "cannot sit on the face of a PD zone: move it at least one element away.")
    pts, w = cell_quadrature(bf.section, bc.expansion.degree + bf.expansion.degree + 1, cells_f)
    P = np.column_stack([pts.reshape(-1, 2)[:, 0], np.full(w.size, y), pts.reshape(-1, 2)[:, 1]])
    node_c = 0 if _end_at(bc, y, tol) == 0 else bc.axial.num_nodes - 1
    node_f = 0 if _end_at(bf, y, tol) == 0 else bf.axial.num_nodes - 1
    slaves, masters = bc.node_dofs(node_c), bf.node_dofs(node_f)
    # At the joint node's section only that node's shape function is nonzero: restrict the
    # point operators to its dofs before forming the (small, dense) mass matrices.
    Ec = bc.point_operator(P)[:, slaves].toarray()  # (3 nq, 3 M_c), dense for TE
    Ef = sp.csc_array(bf.point_operator(P)[:, masters])
    WEc = np.repeat(w.ravel(), 3)[:, None] * Ec
    S = Ec.T @ WEc
    C = np.asarray((Ef.T @ WEc).T)
    try:
        Lc = sla.cholesky(S, lower=True)
        d = np.diag(Lc) ** 2
        ok = d.size > 0 and d.min() > 1e-12 * d.max()
    except sla.LinAlgError:
        ok = False
    if not ok:
        raise InputError(
            f"{joint}: the section mass matrix of {bc.kinematics} at y = {y:g} is singular on the joint's cells; "
            "some of its terms vanish there.")
    T = sla.cho_solve((Lc, True), C)
    return JointConstraint(coarse, fine, slaves.astype(np.int64), masters.astype(np.int64), T, y)


def joint_map(n: int, slaves: npt.NDArray[np.int64], rows: sp.csr_array) -> sp.csr_array:
    """``Z`` with ``u = Z u`` for every u satisfying the joints: identity, slave rows replaced.

    Args:
        n: number of dofs.
        slaves: the slave dofs (each once; never a master of another joint).
        rows: (len(slaves), n) the maps ``u[slave] = rows @ u`` (zero on slave columns).
    """
    keep = np.ones(n, dtype=bool)
    keep[slaves] = False
    kept = sp.diags_array(keep.astype(float)).tocsr()
    P = sp.csr_array(sp.coo_array((np.ones(slaves.size), (slaves, np.arange(slaves.size))), shape=(n, slaves.size)))
    return sp.csr_array(kept + P @ rows)
