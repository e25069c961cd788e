"""The built peridynamic block of a zone: particles, bonds, stiffness, operators, loads.

A block lives whole on every rank (positions, bonds, stencil); its own PETSc objects are
serial (``MPI.COMM_SELF``; they refuse a communicator of size > 1). The distributed coupled
system takes each rank's rows from it (:mod:`dolfinx_pdcuf.coupling.system`).
"""

from __future__ import annotations

import copy
import time
from collections.abc import Callable
from functools import cached_property

import numpy as np
import numpy.typing as npt
import scipy.sparse as sp
from mpi4py import MPI
from petsc4py import PETSc

from dolfinx_pdcuf.errors import InputError
from dolfinx_pdcuf.linalg import near_nullspace, rigid_body_motions
from dolfinx_pdcuf.peridynamics.bonds import (
    Neighbours,
    find_neighbours,
    partial_volume_factor,
    stencil_offsets,
)
from dolfinx_pdcuf.peridynamics.corrections import offset_weights, surface_factors
from dolfinx_pdcuf.peridynamics.cracks import cut_bonds, damage
from dolfinx_pdcuf.peridynamics.lattice import LatticeConstants, constants_from_weights
from dolfinx_pdcuf.peridynamics.loads import (
    PrescribedDisplacement,
    body_force_vector,
    dofs_of,
    face_layer,
    parse_face,
)
from dolfinx_pdcuf.peridynamics.material import PDAssembly, PDMaterial, PDOperator, PDStencil
from dolfinx_pdcuf.peridynamics.operator import StencilOperator, shell_mat
from dolfinx_pdcuf.peridynamics.stiffness import (
    assemble_bsr,
    bsr_to_petsc,
    diagonal_blocks,
    stencil_blocks,
)
from dolfinx_pdcuf.peridynamics.zone import ParticleGrid, PDZone, generate_particles
from dolfinx_pdcuf.progress import logger as _progress_log

#: A phase (block build, K^PD assembly) taking longer than this many seconds is logged.
_REPORT_AFTER: float = 2.0


class PDBlock:
    """Particles, bonds and linearised bond-based stiffness of one PD zone.

    Dofs are interleaved, ``3 i + c`` for particle i and component c in (x, y, z).

    Args:
        zone: The zone description.

    Raises:
        InputError: If the zone is empty, only one particle thick in some direction, or has
            particles without any neighbour within the horizon (K^PD would be singular
            beyond its rigid-body modes).
    """

    def __init__(self, zone: PDZone) -> None:
        if not isinstance(zone, PDZone):
            raise InputError(f"PDBlock: got {type(zone).__name__}, expected a PDZone.")
        self.zone = zone
        t0 = time.perf_counter()
        _progress_log.debug("PD zone %r: generating particles and bonds", zone.name)
        self.grid: ParticleGrid = generate_particles(zone)
        z = f"PDZone {zone.name!r}"
        thin = [("x", "y", "z")[d] for d in range(3) if self.grid.shape[d] < 2]
        if thin:
            raise InputError(
                f"{z}: the {self.grid.x.shape[0]} particles form a single layer along {', '.join(thin)} "
                f"(grid shape {self.grid.shape}); bond-based PD then has no stiffness out of that layer. "
                "Use at least two particle layers in every direction (decrease dx)."
            )
        offsets = stencil_offsets(zone.m, zone.bond_rtol)
        self.neighbours: Neighbours = find_neighbours(self.grid.ijk, offsets)
        nb = self.neighbours.n_bonds_per_particle()
        lonely = np.flatnonzero(nb == 0)
        if lonely.size:
            raise InputError(
                f"{z}: {lonely.size} of {nb.size} particles have no neighbour within delta = {zone.delta} "
                f"(first at {tuple(self.grid.x[lonely[0]])}); K^PD would be singular. Increase m, decrease dx "
                "or remove the isolated parts of the region."
            )
        #: Neighbour table of the uncut lattice (``neighbours`` itself when the zone has no crack).
        self.intact_neighbours: Neighbours = self.neighbours
        if zone.cracks:
            self._cut_cracks(zone, z)
        norm = np.linalg.norm(offsets.astype(np.float64), axis=1)
        self.beta = np.zeros(offsets.shape[0])
        nz = norm > 0
        self.beta[nz] = partial_volume_factor(norm[nz], zone.m, zone.partial_volume, zone.bond_rtol)
        mat = self.material
        #: Lattice-level bond factor per offset (beta x shell weight x bulk factor).
        self.offset_weights = offset_weights(
            offsets, zone.m, zone.partial_volume, bulk_correction=zone.bulk_correction,
            isotropic_calibration=zone.isotropic_calibration, rtol=zone.bond_rtol, material=mat,
        )
        #: Bond stiffness block of every offset (n_off, 3, 3), the material's pair kernel.
        self.blocks = stencil_blocks(offsets, self.offset_weights, zone.E, zone.m, zone.dx, material=mat)
        #: Surface-correction particle factors (None, (N,) or (N, 3)), from the uncut lattice: the
        #: crack faces are not "corrected" stiffer (the usual choice in PD fracture).
        self.surface = surface_factors(zone.surface_correction, self.intact_neighbours, self.beta,
                                       self.offset_weights, material=mat)
        #: The material's own operators (None: K^PD from the pair stencil, what bond-based does).
        self.assembly: PDAssembly | None = self._material_assembly(self.neighbours)
        #: The table whose families set the state-based weights and weighted volumes (None: the
        #: block's own; :meth:`with_neighbours` with ``keep_families``).
        self.families: Neighbours | None = None
        t = time.perf_counter() - t0
        if t > _REPORT_AFTER:
            _progress_log.info("PD zone %r: %d particles, %d bonds built in %.1f s", zone.name, self.n_particles,
                               self.n_bonds, t)

    def _cut_cracks(self, zone: PDZone, z: str) -> None:
        """Remove the bonds crossing the zone's cracks from ``neighbours`` (:mod:`.cracks`)."""
        pt = lambda p: tuple(round(float(v), 6) for v in p)  # noqa: E731
        cut = np.zeros(self.intact_neighbours.shape, dtype=bool)
        for c in zone.cracks:  # a few cracks; each must cut something
            ci = cut_bonds(self.grid.x, self.intact_neighbours, zone.dx, (c,))
            if not ci.any():
                raise InputError(
                    f"{z}: crack {c.name!r} cuts no bond of the zone (its surface lies outside the zone's "
                    f"particles, bounding box {pt(self.grid.x.min(axis=0))} - {pt(self.grid.x.max(axis=0))}); "
                    "move it into the zone or drop it.")
            cut |= ci
        self.neighbours = self.intact_neighbours.without_bonds(cut)
        nb = self.neighbours.n_bonds_per_particle()
        lonely = np.flatnonzero(nb == 0)
        if lonely.size:
            raise InputError(
                f"{z}: the cracks cut every bond of {lonely.size} particles (first at "
                f"{pt(self.grid.x[lonely[0]])}); K^PD would be singular. Keep cracks at least one grid "
                "spacing apart and away from thin parts of the zone.")

    @property
    def damage(self) -> npt.NDArray[np.float64]:
        """Damage per particle, ``1 - bonds / bonds of the uncut lattice`` (N,) (:func:`.cracks.damage`)."""
        return damage(self.neighbours, self.intact_neighbours)

    def _material_assembly(self, neighbours: Neighbours, families: Neighbours | None = None) -> PDAssembly | None:
        """The material's own operators on a neighbour table of this block's particles (None: the pair stencil)."""
        zone = self.zone
        return self.material.assembly(PDStencil(
            x=self.grid.x, ijk=self.grid.ijk, volume=self.grid.volume, neighbours=neighbours,
            beta=self.beta, weights=self.offset_weights, E=float(zone.E), m=float(zone.m), dx=float(zone.dx),
            surface_method=zone.surface_correction, surface=self.surface, families=families,
        ))

    def with_neighbours(self, neighbours: Neighbours, keep_families: bool = False) -> PDBlock:
        """A copy of the block on another neighbour table of the same particles (e.g. with bonds broken).

        The stiffness and the diagonal blocks are recomputed from the new table on first use; a
        material with operators of its own (state-based) rebuilds them; the particles, the
        surface factors, the bulk lattice constants and the uncut table (:attr:`intact_neighbours`,
        hence :attr:`damage`) are those of this block.

        Args:
            neighbours: The new table; its bonds must be among this block's.
            keep_families: What the new table's missing bonds are to a state-based material.
                False (default): a cut, the families of the new table are those of a body
                with that crack as a free surface (weights, weighted volumes, ghost bonds made
                anew: a pre-existing crack). True: broken bonds (crack growth), which drop out
                of the sums while the weights and weighted volumes stay those of this block's
                families (the usual damage model of state-based PD: the weighted volume of
                the reference configuration). Bond-based blocks are the same either way.

        Raises:
            InputError: If the table does not belong to the block's particles and stencil, or
                (``keep_families``) holds a bond this block does not have.
        """
        if neighbours.shape != self.neighbours.shape or not np.array_equal(neighbours.offsets,
                                                                            self.neighbours.offsets):
            raise InputError(f"with_neighbours: a table of shape {neighbours.shape} for PD zone "
                             f"{self.zone.name!r}, expected {self.neighbours.shape} on the block's stencil.")
        families = (self.families if self.families is not None else self.neighbours) if keep_families else None
        if families is not None and np.any(neighbours.bond_mask & ~families.bond_mask):
            raise InputError(f"with_neighbours(keep_families=True): the table of PD zone {self.zone.name!r} has "
                             "bonds its families do not; only broken bonds (removed ones) keep the families. "
                             "Pass keep_families=False for a table of other bonds.")
        new = copy.copy(self)
        new.__dict__.pop("_K", None)
        new.__dict__.pop("diagonal_blocks", None)
        new.neighbours = neighbours
        new.families = families
        if self.assembly is not None:
            new.assembly = self._material_assembly(neighbours, families)
        return new

    @property
    def material(self) -> PDMaterial:
        """The zone's PD constitutive model."""
        return self.zone.material  # type: ignore[return-value]  # an instance after PDZone.__post_init__

    # -- particles ------------------------------------------------------------------------
    @property
    def x(self) -> npt.NDArray[np.float64]:
        """Particle coordinates (N, 3)."""
        return self.grid.x

    @property
    def ijk(self) -> npt.NDArray[np.int64]:
        """Integer grid indices (N, 3)."""
        return self.grid.ijk

    @property
    def volume(self) -> npt.NDArray[np.float64]:
        """Particle volumes (N,)."""
        return self.grid.volume

    @property
    def n_particles(self) -> int:
        """Number of particles N."""
        return int(self.grid.x.shape[0])

    @property
    def n_dofs(self) -> int:
        """Number of dofs 3N."""
        return 3 * self.n_particles

    @property
    def n_bonds(self) -> int:
        """Number of (unordered) bonds."""
        return self.neighbours.n_bonds

    @property
    def dx(self) -> float:
        """Grid spacing."""
        return float(self.zone.dx)

    @property
    def delta(self) -> float:
        """Horizon."""
        return self.zone.delta

    def bounds(self) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """Bounding box of the zone's region (faces of the load helpers lie on it)."""
        return self.zone.region.bounds()

    # -- bulk lattice ---------------------------------------------------------------------
    @cached_property
    def lattice(self) -> LatticeConstants:
        """Effective cubic constants of the zone's bulk lattice (see :mod:`.lattice`)."""
        return constants_from_weights(self.neighbours.offsets, self.offset_weights, self.zone.m, self.zone.E,
                                      self.material)

    @property
    def nu_bulk(self) -> float:
        """Uniaxial Poisson ratio of the bulk lattice along a grid axis."""
        return self.lattice.nu

    @property
    def E_bulk(self) -> float:
        """Young's modulus of the bulk lattice along a grid axis."""
        return self.lattice.E

    # -- operators ------------------------------------------------------------------------
    def stiffness_scipy(self) -> sp.bsr_matrix:
        """K^PD as a scipy BSR matrix (3x3 blocks), symmetric; cached.

        Returns:
            The matrix (do not modify it in place).
        """
        if "_K" not in self.__dict__:
            t0 = time.perf_counter()
            _progress_log.debug("PD zone %r: assembling K^PD (%d dofs)", self.zone.name, self.n_dofs)
            self._K = (assemble_bsr(self.neighbours, self.blocks, self.zone.surface_correction, self.surface)
                       if self.assembly is None else self.assembly.stiffness())
            t = time.perf_counter() - t0
            if t > _REPORT_AFTER:
                _progress_log.info("PD zone %r: K^PD assembled (%d dofs, %d nonzero 3x3 blocks) in %.1f s",
                                   self.zone.name, self.n_dofs, self._K.indices.size, t)
        return self._K

    def stiffness_petsc(
        self,
        comm: MPI.Comm = MPI.COMM_SELF,
        kind: str = "aij",
        petsc_options_prefix: str = "pd_K_",
    ) -> PETSc.Mat:
        """K^PD as a PETSc matrix with block size 3 (serial).

        Args:
            comm: Communicator of size 1.
            kind: ``"aij"`` (AIJ, block size 3; for GAMG) or ``"baij"``.
            petsc_options_prefix: Options prefix.

        Returns:
            A new Mat; the caller owns it (``destroy()``).
        """
        return bsr_to_petsc(self.stiffness_scipy(), comm, kind, petsc_options_prefix)

    @cached_property
    def diagonal_blocks(self) -> npt.NDArray[np.float64]:
        """Diagonal 3x3 blocks of K^PD (N, 3, 3), computed without the matrix (pair stencil) or from it."""
        if self.assembly is not None:
            K = self.stiffness_scipy()
            rows = np.repeat(np.arange(self.n_particles), np.diff(K.indptr))
            d = np.zeros((self.n_particles, 3, 3))
            on = K.indices == rows
            d[rows[on]] = K.data[on]
            return d
        return diagonal_blocks(self.neighbours, self.blocks, self.zone.surface_correction, self.surface)

    def operator(self, path: str = "auto") -> StencilOperator | PDOperator:
        """Matrix-free K^PD (numpy), see :mod:`.operator`; the material's own if it assembles itself.

        Args:
            path: ``"auto"``, ``"fft"`` or ``"gather"``.
        """
        if self.assembly is not None:
            return self.assembly.operator(path)
        return StencilOperator(
            self.ijk, self.neighbours, self.blocks, self.diagonal_blocks,
            self.zone.surface_correction, self.surface, path,
            complete=True if self.neighbours is self.intact_neighbours else None,
        )

    def shell_operator(
        self,
        comm: MPI.Comm = MPI.COMM_SELF,
        petsc_options_prefix: str = "pd_shell_",
        path: str = "auto",
    ) -> PETSc.Mat:
        """Matrix-free K^PD as a PETSc shell (python) Mat, for iterative solvers (serial).

        Args:
            comm: Communicator of size 1.
            petsc_options_prefix: Options prefix.
            path: ``"auto"``, ``"fft"`` or ``"gather"``.

        Returns:
            The shell Mat; the caller owns it.
        """
        return shell_mat(self.operator(path), comm, petsc_options_prefix)

    def rigid_body_modes(self) -> npt.NDArray[np.float64]:
        """The 6 rigid-body modes (3 translations, 3 rotations about the centroid), (6, 3N).

        They span the null space of K^PD of a connected zone (GAMG near null space).
        """
        return rigid_body_motions(self.x).reshape(6, -1)

    def near_nullspace(self, comm: MPI.Comm = MPI.COMM_SELF) -> PETSc.NullSpace:
        """Orthonormalised rigid-body modes as a PETSc NullSpace (serial)."""
        if comm.size != 1:
            raise InputError(f"near_nullspace: communicator of size {comm.size}; the PD block is serial.")
        return near_nullspace(self.rigid_body_modes(), comm)

    # -- energy ---------------------------------------------------------------------------
    def energy_density(self, u: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Strain energy density of every particle, ``W_i = 1/(4 V_i) sum_j du^T B_ij du``.

        ``sum_i W_i V_i = u^T K u / 2``. In the bulk under a homogeneous strain it equals the
        lattice's ``eps : C : eps / 2``.

        Args:
            u: Interleaved displacement (3N,).

        Returns:
            W (N,) (the material's own if it assembles itself).
        """
        if self.assembly is not None:
            return self.assembly.energy_density(np.asarray(u, dtype=np.float64).reshape(-1))
        K = self.stiffness_scipy()
        u3 = np.asarray(u, dtype=np.float64).reshape(self.n_particles, 3)
        rows = np.repeat(np.arange(self.n_particles), np.diff(K.indptr))
        du = u3[K.indices] - u3[rows]
        q = -np.einsum("kab,ka,kb->k", K.data, du, du)
        return np.bincount(rows, q, minlength=self.n_particles) / (4.0 * self.volume)

    # -- layers and loads -----------------------------------------------------------------
    def surface_layer(self, face: str, thickness: float | None = None) -> npt.NDArray[np.int64]:
        """Particles within ``thickness`` (default dx: one particle layer) of a bounding-box face.

        Args:
            face: ``"x-"``, ``"x+"``, ``"y-"``, ``"y+"``, ``"z-"`` or ``"z+"``.
            thickness: Layer thickness; use ``block.delta`` for a boundary-condition layer.

        Returns:
            Sorted particle indices.
        """
        lo, hi = self.bounds()
        idx = face_layer(self.x, lo, hi, face, self.dx if thickness is None else thickness)
        if idx.size == 0:
            raise InputError(f"PDZone {self.zone.name!r}: no particle within {thickness} of face {face!r}.")
        return idx

    def layer(self, axis: int | str, lo: float, hi: float) -> npt.NDArray[np.int64]:
        """Particles with ``lo <= x[axis] <= hi``.

        Args:
            axis: 0, 1, 2 or ``"x"``, ``"y"``, ``"z"``.
            lo: Lower bound.
            hi: Upper bound.
        """
        a = "xyz".index(axis) if isinstance(axis, str) else int(axis)
        tol = 1e-9 * self.dx
        return np.flatnonzero((self.x[:, a] >= lo - tol) & (self.x[:, a] <= hi + tol))

    def dofs(self, particles: npt.ArrayLike, components: str | tuple[int, ...] = "xyz") -> npt.NDArray[np.int64]:
        """Interleaved dofs ``3 i + c`` of particles."""
        return dofs_of(particles, components)

    def body_force(self, b: npt.ArrayLike, particles: npt.ArrayLike | None = None) -> npt.NDArray[np.float64]:
        """Force vector of a body force density b (force / volume): ``F_i = b V_i``."""
        return body_force_vector(self.n_particles, self.volume, b, particles)

    def traction(
        self,
        face: str,
        t: npt.ArrayLike,
        thickness: float | None = None,
        area: float | None = None,
    ) -> npt.NDArray[np.float64]:
        """Force vector of a uniform traction t on a face, as a body force on the surface layer.

        The resultant is ``t A``. A is ``area`` if given, else the face area of the box for
        regions that are one box (``Region.as_boxes``), else ``n_layer dx^3 / thickness``
        (each layer particle stands for dx^2 of the face). For the cell layout of a box all
        three agree and the body force density is exactly ``t / thickness``.

        Args:
            face: Face name (see :meth:`surface_layer`).
            t: Traction vector (force / area).
            thickness: Layer thickness (default dx).
            area: Loaded area (default: see above).

        Returns:
            Interleaved force vector (3N,).
        """
        h = self.dx if thickness is None else float(thickness)
        idx = self.surface_layer(face, h)
        tt = np.asarray(t, dtype=np.float64).reshape(3)
        if not np.all(np.isfinite(tt)):
            raise InputError(f"traction: t = {t!r} contains NaN or infinite values.")
        if area is None:
            axis, _ = parse_face(face)
            boxes = self.zone.region.as_boxes()
            if boxes is not None and len(boxes) == 1:
                ext = np.subtract(boxes[0].hi, boxes[0].lo)
                area = float(np.prod(np.delete(ext, axis)))
            else:
                area = float(self.volume[idx].sum() / h)
        F = np.zeros((self.n_particles, 3))
        F[idx] = tt * area * self.volume[idx, None] / self.volume[idx].sum()
        return F.reshape(-1)

    def prescribe(
        self,
        particles: npt.ArrayLike,
        value: npt.ArrayLike | Callable[[npt.NDArray[np.float64]], npt.NDArray[np.float64]],
        components: str = "xyz",
    ) -> PrescribedDisplacement:
        """Displacement prescribed on a volume layer of particles.

        Args:
            particles: Particle indices (e.g. ``surface_layer("y-", block.delta)``).
            value: A 3-vector, or a function of the coordinates (n, 3) -> (n, 3).
            components: Components prescribed, e.g. ``"xyz"`` or ``"y"``.

        Returns:
            The prescription (dofs and values).
        """
        p = np.asarray(particles, dtype=np.int64).reshape(-1)
        vals = value(self.x[p]) if callable(value) else np.broadcast_to(np.asarray(value, float), (p.size, 3))
        vals = np.asarray(vals, dtype=np.float64).reshape(p.size, 3)
        comps = [("xyz").index(c) for c in components]
        return PrescribedDisplacement(dofs_of(p, components), vals[:, comps].reshape(-1))
