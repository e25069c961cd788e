"""Pure-FE CUF models: one or more beams, supports, loads, the solve, and the solution.

The global FE layout concatenates the beams' reduced dof layouts (beam b occupies
``offsets[b]:offsets[b+1]``), interleaved with block size 3 inside each beam. The
stiffness is block diagonal over beams. Beams are joined to each other by
:class:`~dolfinx_pdcuf.cuf.joints.BeamJoint` (consecutive pieces of different kinematics: the
coarse side's joint dofs are slaves of the fine side's, ``u = Z u``, eliminated in the
solve) or through other blocks (PD zones, interface multipliers) assembled on top of this one.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt
import scipy.sparse as sp
from mpi4py import MPI

from dolfinx_pdcuf.cuf.beam import Beam, beam_rigid_modes, row_range
from dolfinx_pdcuf.cuf.joints import BeamJoint, joint_constraint, joint_map
from dolfinx_pdcuf.cuf.loads import (
    BodyForce,
    Clamp,
    FixDofs,
    LateralTraction,
    PointForce,
    ResultantLoad,
    RigidEnd,
    SurfaceTraction,
    Symmetry,
    VaryingTraction,
)
from dolfinx_pdcuf.cuf.quadrature import cell_quadrature, line_quadrature, patch_quadrature
from dolfinx_pdcuf.errors import InputError, OutsideDomainError, SingularSystemError
from dolfinx_pdcuf.linalg import block_diag_csr, stack_rows
from dolfinx_pdcuf.solvers import SolveInfo, solve_linear

__all__ = ["BeamModel", "BeamSolution"]

Support = Clamp | FixDofs | Symmetry | RigidEnd
Load = PointForce | SurfaceTraction | LateralTraction | BodyForce | ResultantLoad | VaryingTraction


class BeamModel:
    """Several CUF beams with their supports and loads.

    Args:
        beams: the beams (distinct names).
        supports: :class:`Clamp`, :class:`FixDofs`, :class:`Symmetry`, :class:`RigidEnd`.
        loads: :class:`PointForce`, :class:`SurfaceTraction`, :class:`LateralTraction`,
            :class:`BodyForce`, :class:`ResultantLoad`, :class:`VaryingTraction`.
        joints: :class:`~dolfinx_pdcuf.cuf.joints.BeamJoint` between beams that meet end to end
            (variable kinematics along the axis).
        comm: communicator of the solve (serial for now: ``MPI.COMM_SELF``).
    """

    def __init__(
        self,
        beams: Sequence[Beam],
        supports: Sequence[Support] = (),
        loads: Sequence[Load] = (),
        comm: MPI.Comm = MPI.COMM_SELF,
        joints: Sequence[BeamJoint] = (),
    ) -> None:
        self.beams = list(beams)
        if not self.beams:
            raise InputError("BeamModel: no beams given.")
        names = [b.name for b in self.beams]
        if len(set(names)) != len(names):
            raise InputError(f"BeamModel: beam names must be distinct, got {names}.")
        self.supports = list(supports)
        self.loads = list(loads)
        self.comm = comm
        self.offsets = np.concatenate([[0], np.cumsum([b.num_dofs for b in self.beams])]).astype(np.int64)
        self.times: dict[str, float] = {}
        self.joints = list(joints)
        for j in self.joints:
            if not isinstance(j, BeamJoint):
                raise InputError(f"BeamModel: joints holds a {type(j).__name__}, expected BeamJoint instances.")
            self.beam(j.a), self.beam(j.b)  # unknown names raise here
        self._joint_rows: tuple[npt.NDArray[np.int64], sp.csr_array] | None = None
        warn_b2_locking(self.beams, self.loads)

    # ------------------------------------------------------------------ layout
    @property
    def num_dofs(self) -> int:
        """Number of generalised dofs of the model (all beams, in beam order)."""
        return int(self.offsets[-1])

    def beam(self, name: str) -> Beam:
        """The beam named ``name`` (InputError if the model has none)."""
        for b in self.beams:
            if b.name == name:
                return b
        raise InputError(f"no beam named {name!r}; the model has {[b.name for b in self.beams]}.")

    def beam_index(self, beam: Beam) -> int:
        """Position of ``beam`` (the object itself) in the model's beam list."""
        return next(i for i, b in enumerate(self.beams) if b is beam)

    def beams_at(self, y: float, name: str | None = None) -> list[Beam]:
        """Beams whose axial range holds y (the named one only, if given)."""
        if name is not None:
            b = self.beam(name)
            tol = 1e-9 * (b.axial.y1 - b.axial.y0)  # relative to the beam's length, not to |y1|
            if not (b.axial.y0 - tol <= y <= b.axial.y1 + tol):
                raise InputError(f"y = {y} is outside beam {name!r} [{b.axial.y0}, {b.axial.y1}].")
            return [b]
        tol = 1e-10 * max(abs(b.axial.y1 - b.axial.y0) for b in self.beams)
        found = [b for b in self.beams if b.axial.y0 - tol <= y <= b.axial.y1 + tol]
        if not found:
            ranges = [(b.name, b.axial.y0, b.axial.y1) for b in self.beams]
            raise OutsideDomainError(f"y = {y} lies in no beam; the beams span {ranges}.")
        return found

    # ------------------------------------------------------------------ operators
    def stiffness(self) -> sp.csr_array:
        """K^FE (all beams, block diagonal)."""
        t = time.perf_counter()
        parts = [b.stiffness() for b in self.beams]
        if len(parts) == 1 and isinstance(parts[0], sp.csr_array) and parts[0].indices.dtype == np.int32 \
                and parts[0].has_canonical_format:
            K = parts[0].copy()  # what block_diag_csr gives, without its index arithmetic
        else:
            K = block_diag_csr(parts)
        self.times["assemble_fe"] = time.perf_counter() - t
        return K

    def stiffness_rows(self, lo: int, hi: int) -> sp.csr_array:
        """Rows ``[lo, hi)`` of K^FE (all beams, global FE numbering, all columns), the same to the bit as
        those of :meth:`stiffness`, assembled from each beam's rows
        (:meth:`~dolfinx_pdcuf.cuf.beam.Beam.stiffness_rows`: nothing else is assembled or cached for
        sectioned kernels). A rank's FE rows of a distributed model.

        Raises:
            InputError: If not ``0 <= lo <= hi <= num_dofs``.
        """
        n = self.num_dofs
        lo, hi = row_range(lo, hi, n, "BeamModel.", "the FE dofs")
        parts, off = [], 0
        for b in self.beams:
            a, z = max(lo, off), min(hi, off + b.num_dofs)
            if a < z:
                parts.append((b.stiffness_rows(a - off, z - off), off))
            off += b.num_dofs
        if len(parts) == 1 and parts[0][0].shape[1] == n and parts[0][0].indices.dtype == np.int32 \
                and parts[0][0].has_canonical_format:
            return parts[0][0]  # one beam: its rows are new and as stack_rows would write them (no copy)
        return stack_rows(parts, n) if parts else sp.csr_array((0, n))

    def constrained_dofs(self) -> npt.NDArray[np.int64]:
        """Global FE dofs fixed by the supports (sorted, unique)."""
        out = []
        for s in self.supports:
            if isinstance(s, Symmetry):
                beams = [self.beam(s.beam)] if s.beam else (
                    self.beams_at(s.value) if s.plane == "y" else self.beams)
            else:
                beams = self.beams_at(s.y, s.beam)
            for b in beams:
                off = self.offsets[self.beam_index(b)]
                out.append(off + _support_dofs(b, s))
        if not out:
            return np.zeros(0, dtype=np.int64)
        return np.unique(np.concatenate(out)).astype(np.int64)

    def joint_constraints(self) -> tuple[npt.NDArray[np.int64], sp.csr_array]:
        """The joints and the free rigid ends as ``u[slaves] = G @ u`` (global FE layout; G is zero on
        slave columns).

        A free :class:`RigidEnd` adds the rows of :func:`rigid_end_constraint` (its section's dofs
        in the span of the six rigid motions), eliminated like the joints' slaves.

        A supported slave dof stays supported (u = 0) and its joint row is dropped: supports
        win. With a Symmetry plane or a Clamp through the joint the two agree anyway (the
        projection of a symmetric field is symmetric, of zero is zero).

        Returns:
            The slave dofs (sorted as the joints come) and G (len(slaves), num_dofs).

        Raises:
            InputError: a beam end takes part in two joints (a slave would also be a master).
        """
        if self._joint_rows is None:
            n = self.num_dofs
            slaves, rows, cols, vals = [], [], [], []
            r0 = 0
            for j in self.joints:
                ia, ib = self.beam_index(self.beam(j.a)), self.beam_index(self.beam(j.b))
                jc = joint_constraint(j, self.beams[ia], self.beams[ib])
                oc, of = self.offsets[(ia, ib)[jc.coarse]], self.offsets[(ia, ib)[jc.fine]]
                slaves.append(oc + jc.slaves)
                rr, cc = np.meshgrid(np.arange(jc.slaves.size), jc.masters, indexing="ij")
                rows.append(r0 + rr.ravel())
                cols.append(of + cc.ravel())
                vals.append(jc.T.ravel())
                r0 += jc.slaves.size
            for s_ in self.supports:
                if not isinstance(s_, RigidEnd) or s_.fixed:
                    continue
                for b in self.beams_at(s_.y, s_.beam):
                    off = self.offsets[self.beam_index(b)]
                    sl, ms, T = rigid_end_constraint(b, s_)
                    slaves.append(off + sl)
                    rr, cc = np.meshgrid(np.arange(sl.size), ms, indexing="ij")
                    rows.append(r0 + rr.ravel())
                    cols.append(off + cc.ravel())
                    vals.append(T.ravel())
                    r0 += sl.size
            s = np.concatenate(slaves) if slaves else np.zeros(0, dtype=np.int64)
            G = sp.csr_array(sp.coo_array(
                (np.concatenate(vals) if vals else np.zeros(0),
                 (np.concatenate(rows) if rows else np.zeros(0, dtype=np.int64),
                  np.concatenate(cols) if cols else np.zeros(0, dtype=np.int64))), shape=(s.size, n)))
            fixed = self.constrained_dofs()
            keep = ~np.isin(s, fixed)
            s, G = s[keep], sp.csr_array(G[np.flatnonzero(keep)])
            G.eliminate_zeros()
            if np.unique(s).size != s.size or np.isin(G.indices, s).any():
                raise InputError(
                    "BeamModel: a beam end takes part in two joints (or a joint's coarse side is the fine side "
                    "of another joint at the same section, or a RigidEnd sits on a joint); join at most two "
                    "beams per section and put a RigidEnd on a section that is no joint.")
            self._joint_rows = (s.astype(np.int64), G)
        return self._joint_rows

    def joint_map(self) -> sp.csr_array:
        """Z (num_dofs, num_dofs) with ``u = Z u`` for every u that satisfies the joints."""
        s, G = self.joint_constraints()
        return joint_map(self.num_dofs, s, G)

    def joint_groups(self) -> list[list[int]]:
        """Beam indices joined into one structure by the joints (each beam in one group)."""
        edges = [(self.beam_index(self.beam(j.a)), self.beam_index(self.beam(j.b))) for j in self.joints]
        labels = connected_parts(len(self.beams), edges)
        return [np.flatnonzero(labels == k).tolist() for k in np.unique(labels)]

    def load_vector(self) -> npt.NDArray[np.float64]:
        """Consistent nodal load vector of all loads (global FE layout)."""
        F = np.zeros(self.num_dofs)
        for load in self.loads:
            for bi, f in self._load_parts(load):
                F[self.offsets[bi]:self.offsets[bi + 1]] += f
        return F

    def _load_parts(self, load: Load) -> list[tuple[int, npt.NDArray[np.float64]]]:
        if isinstance(load, PointForce):
            x, y, z = load.point
            for b in self.beams_at(y):
                try:
                    E = b.point_operator([load.point])
                except OutsideDomainError:
                    continue
                return [(self.beam_index(b), E.T @ np.asarray(load.force))]
            raise OutsideDomainError(f"PointForce at {load.point} lies in no beam (outside every section).")
        if isinstance(load, SurfaceTraction):
            y = max(b.axial.y1 for b in self.beams) if load.y is None else load.y
            b = self.beams_at(y)[0]
            k = b.segment_at(y)
            deg = 2 * b.expansion.degree + 2
            pts, w = patch_quadrature(b.section, load.patch, b.segment_cells(k), degree=deg)
            area = float(w.sum())
            if area <= 0:
                raise InputError(f"SurfaceTraction at y = {y}: the patch {load.patch} does not overlap the section.")
            t = np.asarray(load.traction if load.traction is not None else np.asarray(load.total_force) / area)
            P = np.column_stack([pts[:, 0], np.full(len(w), y), pts[:, 1]])
            E = b.point_operator(P)
            return [(self.beam_index(b), E.T @ np.kron(w, t))]
        if isinstance(load, (ResultantLoad, VaryingTraction)):
            y = max(b.axial.y1 for b in self.beams) if load.y is None else load.y
            b = self.beams_at(y)[0]
            k = b.segment_at(y)
            extra = 1 if isinstance(load, ResultantLoad) else int(load.degree)
            deg = max(2 * b.expansion.degree + 2, b.expansion.degree + extra)
            pts, w = patch_quadrature(b.section, load.patch, b.segment_cells(k), degree=deg)
            if not w.sum() > 0:
                raise InputError(f"{type(load).__name__} at y = {y}: the patch {load.patch} does not overlap the "
                                 "section; give a patch that covers material of the face.")
            if isinstance(load, ResultantLoad) and load.rule == "saint-venant" and \
                    b.segment_cells(k).size != b.section.num_cells:
                raise InputError(
                    f"ResultantLoad(rule='saint-venant') at y = {y}: beam {b.name!r} there has only part of its "
                    "section (components or footprints left out), while the Saint-Venant stresses belong to the "
                    "whole section; use rule='rigid'.")
            t = load.traction_at(pts, w, b.section) if isinstance(load, ResultantLoad) else load.values(pts)
            E = b.point_operator(np.column_stack([pts[:, 0], np.full(len(w), y), pts[:, 1]]))
            return [(self.beam_index(b), E.T @ (w[:, None] * t).ravel())]
        if isinstance(load, LateralTraction):
            parts = []
            for b in self.beams:
                lo, hi = max(load.y0, b.axial.y0), min(load.y1, b.axial.y1)
                if hi <= lo:
                    continue
                sp_, sw = line_quadrature(b.section, load.p0, load.p1, degree=2 * b.expansion.degree + 2)
                ends = np.asarray(b.axial.ends)
                cuts = np.unique(np.concatenate([[lo, hi], ends[(ends > lo) & (ends < hi)]]))
                xg, wg = np.polynomial.legendre.leggauss(b.axial.degree + 2)
                yq = (0.5 * (cuts[:-1, None] + cuts[1:, None]) + 0.5 * np.diff(cuts)[:, None] * xg).ravel()
                wy = (0.5 * np.diff(cuts)[:, None] * wg).ravel()
                P = np.column_stack([np.repeat(sp_[:, 0], yq.size), np.tile(yq, len(sw)),
                                     np.repeat(sp_[:, 1], yq.size)])
                w = np.repeat(sw, yq.size) * np.tile(wy, len(sw))
                E = b.point_operator(P)
                parts.append((self.beam_index(b), E.T @ np.kron(w, np.asarray(load.traction))))
            if not parts:
                raise InputError(f"LateralTraction over y in [{load.y0}, {load.y1}] meets no beam.")
            return parts
        if isinstance(load, BodyForce):
            parts = []
            for b in ([self.beam(load.beam)] if load.beam else self.beams):
                full = np.zeros(b.used.size)
                for k in range(len(b.segments)):
                    el = b.segment_elements(k)
                    cells = b.segment_cells(k)
                    if load.components is not None:
                        cells = np.intersect1d(cells, b.section.cells(components=load.components))
                        if cells.size == 0:
                            continue
                    a = b.axial.matrices(el)[0][0] @ np.ones(b.axial.num_nodes)  # int N_i dy
                    s = b.expansion.term_integrals(cells)  # int F_tau dOmega
                    full += np.kron(np.kron(a, s), np.asarray(load.b))
                parts.append((self.beam_index(b), full[b.used]))
            return parts
        raise InputError(f"unknown load {load!r}; expected PointForce, SurfaceTraction, LateralTraction, BodyForce, "
                         "ResultantLoad or VaryingTraction.")

    # ------------------------------------------------------------------ solve
    def check_supports(self, fixed: npt.NDArray[np.int64] | None = None) -> None:
        """Raise if the supports leave a rigid-body motion of some beam free.

        Each beam's 6 rigid motions (exact in every TE and LE expansion) are restricted to its
        supported dofs; a combination that vanishes there is a motion without stiffness, and
        K would be singular. This is decided before any factorisation: a singular system whose
        load happens to be orthogonal to the free motion would otherwise be "solved".

        Raises:
            SingularSystemError: naming the beam and the free motions.
        """
        fixed = self.constrained_dofs() if fixed is None else fixed
        for group in self.joint_groups():
            dofs = np.concatenate([np.arange(self.offsets[i], self.offsets[i + 1]) for i in group])
            beams = [self.beams[i] for i in group]
            centre = np.mean([[b.section.centroid[0], 0.5 * (b.axial.y0 + b.axial.y1), b.section.centroid[1]]
                              for b in beams], axis=0)
            parts = [beam_rigid_modes(b, centre) for b in beams]
            if any(R is None for R in parts):
                continue
            R = np.concatenate(parts, axis=1)
            local = np.flatnonzero(np.isin(dofs, fixed))
            free = _free_motions(R, local)
            if free:
                names = ", ".join(repr(self.beams[i].name) for i in group)
                what = f"beam {names}" if len(group) == 1 else f"the joined beams {names}"
                raise SingularSystemError(
                    f"the beam system is singular: the supports of {what} leave {len(free)} rigid-body "
                    f"motion(s) free ({', '.join(free)}), which have no stiffness. Add supports against them "
                    "(e.g. Clamp(y) or FixDofs on the free components).")

    def solve(
        self,
        petsc_options: Mapping[str, Any] | None = None,
        petsc_options_prefix: str = "pdcuf_beam_",
    ) -> BeamSolution:
        """Assemble, eliminate the supported dofs and solve with PETSc (MUMPS LU by default).

        Raises:
            InputError: no supports at all (the beam would be free to move rigidly).
            SingularSystemError: the supports leave a rigid-body motion free, or PETSc fails.
        """
        if not self.supports:
            raise InputError(
                "BeamModel.solve: the model has no supports, so rigid-body motions are free and K is "
                "singular; add e.g. Clamp(y=0.0).")
        K = self.stiffness()
        t0 = time.perf_counter()
        F = self.load_vector()
        fixed = self.constrained_dofs()
        self.check_supports(fixed)
        slaves, G = self.joint_constraints()
        free = np.setdiff1d(np.arange(self.num_dofs), np.union1d(fixed, slaves))
        if slaves.size:
            Zj = self.joint_map()
            Z = sp.csr_array(Zj[:, free])
            Kff, Ff = sp.csr_array(Z.T @ K @ Z), Z.T @ F
        else:
            Kff, Ff = sp.csr_array(K[free][:, free]), F[free]
        self.times["loads_supports"] = time.perf_counter() - t0
        uf, info = solve_linear(Kff, Ff, petsc_options, petsc_options_prefix, self.comm,
                                what="beam system")
        U = np.zeros(self.num_dofs)
        U[free] = uf
        if slaves.size:
            U = Zj @ U
        info.times.update(self.times)
        return BeamSolution(self, U, K @ U - F, fixed, info)


def connected_parts(n: int, edges: Sequence[tuple[int, int]]) -> npt.NDArray[np.int64]:
    """Label (n,) of the connected part of each of n items joined by the given pairs."""
    from scipy.sparse.csgraph import connected_components

    e = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    graph = sp.coo_array((np.ones(e.shape[0]), (e[:, 0], e[:, 1])), shape=(n, n))
    return connected_components(graph, directed=False)[1].astype(np.int64)


_MODE_NAMES = ("translation along x", "translation along y", "translation along z",
               "rotation about x", "rotation about y", "rotation about z")


def _free_motions(R: npt.NDArray[np.float64], fixed: npt.NDArray[np.int64], rtol: float = 1e-9) -> list[str]:
    """Rigid motions (rows of R, 6 x n) that the fixed dofs leave free, named by their main part.

    Unit-independent: the rows of R (translations ~1, rotations ~ the model's length) are
    first replaced by an orthonormal basis Q of their span, so every combination of rigid
    motions has norm 1 over the whole model; a combination whose restriction to the fixed
    dofs has norm <= ``rtol`` (the singular values of Q[:, fixed]) is free. Scaling all
    lengths (mm -> m -> um) or stretching the beam changes nothing but that fraction, which
    for a supported motion is at least ~ (section size / length) / sqrt(nodes).
    """
    if fixed.size == 0:
        return list(_MODE_NAMES)
    U0, s0, Vt = np.linalg.svd(R, full_matrices=False)
    rank = int(np.sum(s0 > 1e-12 * s0[0]))
    Q = Vt[:rank]  # orthonormal rows spanning the rigid motions
    U, sv, _ = np.linalg.svd(Q[:, fixed], full_matrices=True)
    sv = np.concatenate([sv, np.zeros(rank - sv.size)])
    # combinations free at the supports, back in terms of the named motions (rows of R)
    free_q = U[:, sv <= rtol]
    if free_q.shape[1] == 0:
        return []
    coef = (U0[:, :rank] / s0[:rank]) @ free_q  # R-coefficients: free = coef^T R
    coef *= np.linalg.norm(R, axis=1)[:, None]  # weigh each motion by its size, to name the main part
    names = sorted({int(np.argmax(np.abs(v))) for v in coef.T})
    return [_MODE_NAMES[k] for k in names] if len(names) == free_q.shape[1] else \
        [f"{free_q.shape[1]} combinations of " + ", ".join(_MODE_NAMES[k] for k in names)]


def _support_dofs(b: Beam, s: Support) -> npt.NDArray[np.int64]:
    if isinstance(s, RigidEnd):  # fixed: the whole section (a clamp); free: constraints, no support
        return b.node_dofs(b.axial.node_at(s.y)) if s.fixed else np.zeros(0, dtype=np.int64)
    if isinstance(s, Clamp):
        return b.node_dofs(b.axial.node_at(s.y))
    if isinstance(s, FixDofs):
        node = b.axial.node_at(s.y)
        terms = np.arange(b.M) if s.terms is None else np.asarray(s.terms)
        if terms.size and (terms.min() < 0 or terms.max() >= b.M):
            raise InputError(f"FixDofs: term indices {s.terms} out of range for {b.kinematics} (M = {b.M}).")
        comps = np.arange(3) if s.components is None else np.asarray(s.components)
        d = b.dof(node, terms[:, None], comps[None, :]).ravel()
        return d[d >= 0]
    if isinstance(s, Symmetry) and s.plane == "y":
        node = b.axial.node_at(s.value)
        d = b.dof(node, np.arange(b.M), 1)
        return d[d >= 0]
    if isinstance(s, Symmetry):
        axis = 0 if s.plane == "x" else 1
        normal = 0 if s.plane == "x" else 2
        nodes = np.arange(b.axial.num_nodes)
        # u_normal must be odd about the plane, the other components even: the expansion says
        # which of its terms break that (LE: the nodes on the plane; TE: the wrong parities).
        on_normal, on_in_plane = b.expansion.symmetry_terms(axis, s.value)
        fix = []
        for c in range(3):
            terms = np.asarray(on_normal if c == normal else on_in_plane, dtype=np.int64)
            fix.append(b.dof(nodes[:, None], terms[None, :], c).ravel())
        d = np.concatenate(fix)
        return d[d >= 0]
    raise InputError(f"unknown support {s!r}; expected Clamp, FixDofs, Symmetry or RigidEnd.")


def rigid_end_constraint(b: Beam, s: RigidEnd) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64],
                                                        npt.NDArray[np.float64]]:
    """A rigid section (RBE2) as ``u[slaves] = T @ u[masters]`` in the beam's dof layout.

    The dofs u_n of the axial node at ``s.y`` must be a rigid motion, u_n = R_n^T q with R_n
    (6, n) the coefficients of the six rigid motions at that node
    (:func:`~dolfinx_pdcuf.cuf.beam.beam_rigid_modes`). Six dofs m where R_n[:, m] is best
    conditioned (QR with column pivoting) are the masters, q = R_n[:, m]^-T u_m, and every other
    dof of the node is a slave, u_s = R_n[:, s]^T R_n[:, m]^-T u_m: TE terms of order >= 2 (and
    the non-rigid linear combinations) vanish, LE section nodes follow the reference point.

    Raises:
        InputError: the expansion cannot represent the rigid motions.
    """
    import scipy.linalg as sla

    node = b.axial.node_at(s.y)
    px, pz = b.section.centroid if s.point is None else s.point
    R = beam_rigid_modes(b, (px, b.axial.nodes[node], pz))
    if R is None:
        raise InputError(f"RigidEnd at y = {s.y}: the {b.kinematics} expansion of beam {b.name!r} cannot represent "
                         "the rigid-body motions (use TE1 or richer, or a Lagrange expansion).")
    dofs = b.node_dofs(node)
    Rn = R[:, dofs]
    _, _, piv = sla.qr(Rn, mode="economic", pivoting=True)
    m = np.sort(piv[:6])
    rest = np.setdiff1d(np.arange(dofs.size), m)
    T = np.linalg.solve(Rn[:, m], Rn[:, rest]).T  # (slaves, 6)
    T[np.abs(T) < 1e-14 * max(1.0, np.abs(T).max())] = 0.0
    return dofs[rest].astype(np.int64), dofs[m].astype(np.int64), T


class BeamSolution:
    """Solved beam model: generalised displacements and what can be recovered from them.

    Attributes:
        model: the :class:`BeamModel`.
        U: generalised displacements (global FE layout).
        residual_forces: K U - F (the reactions on the supported dofs, ~0 elsewhere).
        fixed: supported dofs.
        info: the solve's :class:`~dolfinx_pdcuf.solvers.SolveInfo`.
    """

    def __init__(self, model: BeamModel, U: npt.NDArray[np.float64], residual_forces: npt.NDArray[np.float64],
                 fixed: npt.NDArray[np.int64], info: SolveInfo) -> None:
        self.model = model
        self.U = U
        self.residual_forces = residual_forces
        self.fixed = fixed
        self.info = info

    def beam_dofs(self, beam: Beam) -> npt.NDArray[np.float64]:
        """The solved generalised dofs of ``beam`` (its slice of U, reduced layout)."""
        i = self.model.beam_index(beam)
        return self.U[self.model.offsets[i]:self.model.offsets[i + 1]]

    def _dispatch(self, points: npt.NDArray[np.float64]) -> list[tuple[Beam, npt.NDArray[np.int64]]]:
        P = np.atleast_2d(np.asarray(points, dtype=float))
        if P.ndim != 2 or P.shape[1] != 3:
            raise InputError(f"points must be an (n, 3) array of (x, y, z), got shape {P.shape}.")
        left = np.arange(P.shape[0])
        out = []
        for b in self.model.beams:
            tol = 1e-10 * (b.axial.y1 - b.axial.y0)
            inside = (P[left, 1] >= b.axial.y0 - tol) & (P[left, 1] <= b.axial.y1 + tol)
            idx = left[inside]
            if idx.size:
                out.append((b, idx))
                left = left[~inside]
        if left.size:
            raise OutsideDomainError(f"point {tuple(P[left[0]])} lies in no beam's axial range.")
        return out

    def displacement(self, points: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """(n, 3) displacement u(x, y, z) at 3D points."""
        P = np.atleast_2d(np.asarray(points, dtype=float))
        u = np.zeros((P.shape[0], 3))
        for b, idx in self._dispatch(P):
            u[idx] = (b.point_operator(P[idx]) @ self.beam_dofs(b)).reshape(-1, 3)
        return u

    def twist(self, y: float, centre: npt.ArrayLike | str = "shear_centre",
              beam: str | None = None) -> dict[str, float]:
        """The section's rigid in-plane motion at y: the twist and the motion of a centre.

        The least-squares fit (area-weighted, over the section material of the beam at y, on
        Gauss points of its cells) of ``u_x = t_x + theta (z - z_c)``,
        ``u_z = t_z - theta (x - x_c)`` to the beam's in-plane displacement: theta is the
        rotation about +y, (t_x, t_z) the displacement of the centre c. A section that also
        deforms in its plane (Lagrange kinematics, high Taylor orders) is fitted by its mean
        rigid motion. For thin-walled sections the twist about the shear centre is what Vlasov's
        theory predicts and what a load through the shear centre leaves at zero.

        Args:
            y: axial position.
            centre: ``"shear_centre"`` (default: Trefftz's, from
                :func:`~dolfinx_pdcuf.cuf.properties.section_properties` of the beam's section),
                ``"centroid"``, or a point (x, z).
            beam: the beam's name where several beams hold y.

        Returns:
            ``{"twist": theta, "u_x": t_x, "u_z": t_z, "x": x_c, "z": z_c}``.

        Raises:
            OutsideDomainError: if no beam holds y.
        """
        from dolfinx_pdcuf.cuf.properties import of_section

        bs = self.model.beams_at(float(y), beam)
        if not bs:
            raise OutsideDomainError(f"twist: y = {y} lies in no beam's axial range.")
        b = bs[0]
        if isinstance(centre, str):
            if centre not in ("shear_centre", "centroid"):
                raise InputError(f"twist: centre={centre!r}; expected 'shear_centre', 'centroid' or a point (x, z).")
            props = of_section(b.section)  # cached per section: twist is called per position
            c = np.asarray(props.shear_centre if centre == "shear_centre" else props.centroid, dtype=float)
        else:
            c = np.asarray(centre, dtype=float).ravel()
            if c.shape != (2,) or not np.all(np.isfinite(c)):
                raise InputError(f"twist: centre={centre!r}; expected 'shear_centre', 'centroid' or finite (x, z).")
        pts, w = cell_quadrature(b.section, 2 * b.expansion.degree + 2, b.segment_cells(b.segment_at(float(y))))
        pts, w = pts.reshape(-1, 2), w.ravel()
        u = self.displacement(np.column_stack([pts[:, 0], np.full(len(pts), float(y)), pts[:, 1]]))
        dx, dz = pts[:, 0] - c[0], pts[:, 1] - c[1]
        # rows: u_x = t_x + theta dz, u_z = t_z - theta dx
        n = len(pts)
        A = np.zeros((2 * n, 3))
        A[:n, 0], A[:n, 2] = 1.0, dz
        A[n:, 1], A[n:, 2] = 1.0, -dx
        sw = np.sqrt(np.concatenate([w, w]))
        sol = np.linalg.lstsq(A * sw[:, None], np.concatenate([u[:, 0], u[:, 2]]) * sw, rcond=None)[0]
        return {"twist": float(sol[2]), "u_x": float(sol[0]), "u_z": float(sol[1]), "x": float(c[0]), "z": float(c[1])}

    def strain(self, points: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """(n, 6) engineering strains [xx, yy, zz, yz, xz, xy] at 3D points."""
        P = np.atleast_2d(np.asarray(points, dtype=float))
        e = np.zeros((P.shape[0], 6))
        for b, idx in self._dispatch(P):
            e[idx] = (b.strain_operator(P[idx]) @ self.beam_dofs(b)).reshape(-1, 6)
        return e

    def stress(self, points: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """(n, 6) stresses [xx, yy, zz, yz, xz, xy] from the beam's constitutive law at 3D points.

        At a point on a material interface the material of the first cell found is used.
        """
        P = np.atleast_2d(np.asarray(points, dtype=float))
        eps = self.strain(P)
        sig = np.zeros_like(eps)
        for b, idx in self._dispatch(P):
            cells = b.section.locate(P[idx][:, [0, 2]])
            comp = b.section.cell_component[cells]
            for ci, name in enumerate(b.section.components):
                sel = comp == ci
                if sel.any():
                    sig[idx[sel]] = eps[idx[sel]] @ b.material_law(name).T
        return sig

    def along_line(self, p0: npt.ArrayLike, p1: npt.ArrayLike, n: int = 101
                   ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """Points on the segment p0-p1 and the displacement there: ((n, 3), (n, 3))."""
        a, b = np.asarray(p0, dtype=float), np.asarray(p1, dtype=float)
        t = np.linspace(0.0, 1.0, int(n))[:, None]
        P = a + t * (b - a)
        return P, self.displacement(P)

    def reaction(self, y: float, beam: str | None = None) -> npt.NDArray[np.float64]:
        """Resultant force (3,) of the reactions on the supported dofs of the section at y.

        The generalised reactions R_{tau c} are weighted by the coefficients of a rigid
        translation (sum_tau a_tau F_tau = 1), which is exactly the resultant.
        """
        b = self.model.beams_at(y, beam)[0]
        off = self.model.offsets[self.model.beam_index(b)]
        node = b.axial.node_at(y)
        a = b.expansion.constant_coefficients()
        R = np.zeros(3)
        for c in range(3):
            d = b.dof(node, np.arange(b.M), c)
            ok = d >= 0
            dofs = off + d[ok]
            fixed = np.isin(dofs, self.fixed)
            R[c] = np.sum(a[ok][fixed] * self.residual_forces[dofs[fixed]])
        return R

    def summary(self) -> dict[str, Any]:
        """Sizes, residual and times of the solve, as a dict."""
        return {
            "fe_dofs": self.model.num_dofs,
            "free_dofs": self.info.num_dofs,
            "residual": self.info.residual,
            "iterations": self.info.iterations,
            **{f"time_{k}": v for k, v in self.info.times.items()},
        }


#: Shear locking of B2 elements in bending, measured on a square TE2 cantilever with the
#: Poisson correction against Timoshenko (tests/test_extremes.py, L/h = 1 .. 1000 with two
#: elements): ``w / w_exact = 1 / (1 + B2_LOCKING * (Le / h)^2)`` to 1 % over the whole range
#: (0.909 / 0.526 / 0.0909 / 0.0110 at Le/h = 0.5 / 1.5 / 5 / 15, measured 0.909 / 0.526 /
#: 0.0909 / 0.0110 after dividing out the 3D effect that B4 shows at the same L/h).
B2_LOCKING: float = 0.4

#: A B2 mesh whose estimated bending stiffening exceeds this fraction gets a warning.
B2_LOCKING_TOLERANCE: float = 0.05


def _bending_depths(beam: Beam, loads: Sequence[Load]) -> list[float]:
    """Section depths (x or z extent) in the directions of the transverse loads and bending moments."""
    lo, hi = beam.section.bounding_box()
    depth = {"x": float(hi[0] - lo[0]), "z": float(hi[1] - lo[1])}
    dirs: set[str] = set()
    for load in loads:
        vecs = []
        if isinstance(load, PointForce):
            vecs.append(load.force)
        elif isinstance(load, SurfaceTraction):
            vecs.append(load.traction if load.traction is not None else load.total_force)
        elif isinstance(load, (LateralTraction,)):
            vecs.append(load.traction)
        elif isinstance(load, BodyForce):
            vecs.append(load.b)
        elif isinstance(load, ResultantLoad):
            vecs.append(load.force)
            mx, _, mz = load.moment
            if mx:
                dirs.add("z")  # a moment about x bends in the y-z plane
            if mz:
                dirs.add("x")
        elif isinstance(load, VaryingTraction):
            dirs.update(("x", "z"))  # a callable: assume it may act transversely
        for v in vecs:
            if v is not None:
                if v[0]:
                    dirs.add("x")
                if v[2]:
                    dirs.add("z")
    return [depth[d] for d in sorted(dirs)]


def warn_b2_locking(beams: Sequence[Beam], loads: Sequence[Load]) -> None:
    """Warn when B2 elements will lock in shear under the model's transverse loads.

    Linear (B2) elements with full integration cannot bend without shear strain: the
    deflection comes out ``1 / (1 + 0.4 (Le/h)^2)`` of the exact one (:data:`B2_LOCKING`,
    measured), with Le the element length and h the section depth in the bending plane. The
    warning names the estimate and the cures (MITC tying, B3/B4 elements, or enough B2
    elements). Axial loading alone (tension, the S1 bar) does not lock and gives no warning,
    and neither does a tied mesh (the default for B2; only ``mitc=False`` meshes are checked).
    """
    import warnings

    for b in beams:
        if b.axial.element != "B2" or b.axial.mitc:
            continue
        depths = [h for h in _bending_depths(b, loads) if h > 0]
        if not depths:
            continue
        h = min(depths)
        ends = np.asarray(b.axial.ends, dtype=float)
        le = float(np.diff(ends).max())
        ratio = 1.0 / (1.0 + B2_LOCKING * (le / h) ** 2)
        if 1.0 - ratio > B2_LOCKING_TOLERANCE:
            need = int(np.ceil((ends[-1] - ends[0]) / (h * np.sqrt(B2_LOCKING_TOLERANCE / (1 - B2_LOCKING_TOLERANCE)
                                                                      / B2_LOCKING))))
            warnings.warn(
                f"beam {b.name!r}: its B2 elements are up to {le:g} long against a section depth of {h:g} in the "
                f"bending plane (Le/h = {le / h:.3g}). Linear elements lock in shear under transverse load: the "
                f"deflection comes out about {ratio:.2g} of the converged one (1 / (1 + 0.4 (Le/h)^2), measured). "
                f"Tie the shear strains (AxialMesh(..., mitc=True), the default for B2: it then gives "
                f"1 - 1/(4 n^2) of Timoshenko with n elements at any L/h), use B3 or B4 elements (B4 is within "
                f"0.1 % of Timoshenko from L/h = 10 with two elements), or at least {need} B2 elements.", UserWarning,
                stacklevel=3)
