r"""3D linear-elastic solid reference on the extruded cross-section.

The beam geometry of the package (a :class:`~dolfinx_pdcuf.cuf.section.CrossSection` in the
(x, z) plane, extruded along the beam axis y) solved as 3D linear elasticity with
quadratic dolfinx elements and the same supports and loads as the beam models. It is the
package's judge of accuracy: every CUF / PD model is compared with it on identical geometry.

Mesh. Each section cell is extruded through the axial layers: quadrilaterals give
hexahedra (Q2 by default), triangles give prisms that are cut into three tetrahedra (P2 by
default) by the rule of the smallest global vertex index (Dompierre et al., "How to
subdivide pyramids, prisms and hexahedra into tetrahedra", 1999): each rectangular prism
face is split along the diagonal through its smallest-index vertex, which depends only on
that face's vertices, so neighbouring prisms agree and the tetrahedral mesh is conforming.
The mesh is built on rank 0 and distributed by dolfinx over ``comm``.

Physics. Small-strain elasticity with a 6x6 law per section component, in the package's
Voigt order ``[xx, yy, zz, yz, xz, xy]`` with engineering shear strains:

$$ \int_\Omega \boldsymbol\varepsilon(\mathbf v)^T \mathbf C\, \boldsymbol\varepsilon(\mathbf u)\, dV
   = \int_\Omega \mathbf v\cdot\mathbf b\, dV + \int_{\Gamma_t} \mathbf v\cdot\mathbf t\, dA , $$

$$ \boldsymbol\varepsilon = [u_{x,x},\ u_{y,y},\ u_{z,z},\ u_{y,z}+u_{z,y},\ u_{x,z}+u_{z,x},\ u_{x,y}+u_{y,x}]^T . $$

Supports are Dirichlet conditions (:class:`Clamp`, :class:`Symmetry`, a fixed
:class:`RigidEnd`) and free rigid faces (:class:`RigidEnd` with ``fixed=False``, an RBE2: the
face's dofs follow the six rigid dofs of a reference point, eliminated master-slave with
PETSc, see :meth:`SolidModel._rigid_prolongation`); loads are uniform tractions over rectangular patches of an end face
(:class:`SurfaceTraction`), resultant end loads (:class:`ResultantLoad`, the beams' traction
field), varying tractions (:class:`VaryingTraction`) and body forces (:class:`BodyForce`).
A point force is deliberately not offered: in 3D elasticity its displacement is infinite
at the point of application (Kelvin/Boussinesq solutions), so a mesh-converged value does
not exist; spread it over a small patch with :class:`SurfaceTraction` instead.

Typical use (scene S2, docs/scenes.md)::

    patch = Rect(30, 40, 40, 50)
    sec = CrossSection.i_section(100, 80, 10, 10, mat, element="L4", mesh_size=5,
                                 footprints={"load": patch})
    model = SolidModel(sec, y=(0.0, 1000.0), axial_size=10.0)
    sol = model.solve([Clamp(0.0)], [SurfaceTraction(1000.0, patch, total_force=(0, 0, -100))])
    uA, uB = sol.displacement([[0, 1000, 0], [40, 1000, 45]])

Recommended reference meshes (Q2 hexahedra from L4/L9 section meshes; convergence study
on 2 cores, serial, MUMPS; "error" is against the finest meshes of the study):

* S2 I-beam: section ``mesh_size=5`` (2 elements through each 10 mm wall, load patch as a
  footprint), ``axial_size=10``: 292,455 dofs, 36 s, 2.8 GB; -u_z(A) = 0.93179,
  -u_z(B) = 1.35206, within 0.01 % / 0.1 % of the converged values (about 0.9319 / 1.3529).
  ``axial_size=20`` (146,955 dofs, 16 s) is within 0.05 % / 0.2 %.
* S3 panel: section ``mesh_size=2`` (2 elements through the 4 mm walls), break point at
  y = 100 (point C), ``axial_size=10``: 658,845 dofs, 110 s, 6.3 GB; -u_z(A) = 31.393,
  -u_z(B) = -5.315, sigma_yy(C) = 37.20 (estimated errors 0.15 % / 0.3 % / 0.05 %).
  ``mesh_size=4`` (one element through the walls, 203,643 dofs, 11 s) is 0.2 % / 0.5 % /
  0.1 % below.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from mpi4py import MPI

from dolfinx_pdcuf.cuf.extrusion import Hole, axial_layers, extrude
from dolfinx_pdcuf.cuf.loads import (
    BodyForce,
    Clamp,
    ResultantLoad,
    RigidEnd,
    SurfaceTraction,
    Symmetry,
    VaryingTraction,
    rigid_traction,
)
from dolfinx_pdcuf.cuf.section import CrossSection
from dolfinx_pdcuf.cuf.shapes import Rect
from dolfinx_pdcuf.errors import InputError, OutsideDomainError, SingularSystemError
from dolfinx_pdcuf.linalg import near_nullspace, rigid_body_motions

__all__ = [
    "DIRECT_SOLVER_MAX_DOFS",
    "Hole",
    "NodeSupport",
    "Slit",
    "SolidModel",
    "SolidSolution",
    "default_petsc_options",
]


#: Above this many dofs :meth:`SolidModel.solve` switches by default from MUMPS Cholesky
#: to CG + smoothed-aggregation AMG (GAMG) with the rigid-body near null space. Measured on
#: this package's thin-walled Q2 extrusions (2 cores, serial run): MUMPS takes 36 s / 2.8 GB
#: at 2.9e5 dofs (S2) and 110 s / 6.3 GB at 6.6e5 dofs (S3); GAMG needs 81 CG iterations,
#: 82 s but only 1.1 GB at 2.9e5 dofs (S2), so it pays only where memory runs out.
DIRECT_SOLVER_MAX_DOFS: int = 800_000


_AXES = {"x": 0, "y": 1, "z": 2}


# --------------------------------------------------------------------- descriptions
@dataclass(frozen=True)
class NodeSupport:
    """Displacement components zero at one mesh node (e.g. a 3-2-1 statically determinate support).

    Meant for removing rigid-body modes of a body whose loads are self-equilibrated; a
    node carrying a finite reaction gives a singular 3D stress field (see the module notes
    on point forces).

    Args:
        point: (x, y, z) of a mesh vertex of the body.
        axes: the restrained components, any of "x", "y", "z" (default all three).
    """

    point: tuple[float, float, float]
    axes: str = "xyz"

    def __post_init__(self) -> None:
        p = np.asarray(self.point, dtype=float)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise InputError(f"NodeSupport: point = {self.point!r} must be 3 finite numbers (x, y, z).")
        if not self.axes or any(a not in _AXES for a in self.axes) or len(set(self.axes)) != len(self.axes):
            raise InputError(f"NodeSupport: axes = {self.axes!r}, expected a non-empty combination of 'x', 'y', 'z'.")
        object.__setattr__(self, "point", tuple(float(c) for c in p))


@dataclass(frozen=True)
class Slit:
    """A zero-width planar crack on an axial mesh layer (normal y): the reference of a PD crack.

    The nodes of the layer ``y`` that belong only to section cells inside ``rect`` are
    duplicated for the cells above the layer (y > ``y``), so the two crack faces move
    independently; nodes shared with a section cell outside ``rect`` (the crack front) stay
    shared, nodes on the section's free boundary inside ``rect`` are duplicated (a crack open to
    a free surface). The mesh must conform to ``rect`` (make it a footprint of the section) and
    ``y`` must be a break point of the model.

    Args:
        y: Axial position of the crack plane (a break point of :class:`SolidModel`).
        rect: The crack's extent in the section, a :class:`~dolfinx_pdcuf.cuf.shapes.Rect`
            (x0, x1, z0, z1) inside the section.
    """

    y: float
    rect: Rect

    def __post_init__(self) -> None:
        if not isinstance(self.rect, Rect):
            raise InputError(f"Slit: rect = {self.rect!r}; expected a Rect(x0, x1, z0, z1) of the section plane.")
        if not np.isfinite(self.y):
            raise InputError(f"Slit: y = {self.y!r} must be a finite axial position.")
        object.__setattr__(self, "y", float(self.y))

    def section_cells(self, section: CrossSection) -> npt.NDArray[np.int64]:
        """Section cells of the crack (centroid inside ``rect``); checked to tile ``rect``.

        Raises:
            InputError: If the cells do not cover ``rect`` (the mesh does not conform to it or it
                leaves the section).
        """
        g = section.mesh.geometry
        nv = 4 if section.cell_type == "quadrilateral" else 3
        dm = np.asarray(g.dofmaps[0], dtype=np.int64)[:, :nv]
        c = g.x[dm, :2].mean(axis=1)
        r = self.rect
        cells = np.flatnonzero((c[:, 0] > r.x0) & (c[:, 0] < r.x1) & (c[:, 1] > r.z0) & (c[:, 1] < r.z1))
        want = (r.x1 - r.x0) * (r.z1 - r.z0)
        got = section.area(cells.astype(np.int32)) if cells.size else 0.0
        if abs(got - want) > 1e-6 * want:
            raise InputError(
                f"Slit at y = {self.y:g}: the section cells inside {r} cover {got:.6g} of its area {want:.6g}; the "
                "section mesh must conform to the crack (give the Rect as a footprint of the section) and the "
                "Rect must lie inside the section.")
        return cells


def cut_slits(cells: npt.NDArray[np.int64], x: npt.NDArray[np.float64], sec_cell: npt.NDArray[np.int64],
              slits: Sequence[tuple[float, npt.NDArray[np.int64]]], tol: float
              ) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.float64]]:
    """Duplicate the crack-face nodes of slits in an extruded mesh (see :class:`Slit`).

    Args:
        cells: 3D cells (n, nodes per cell), node indices.
        x: Node coordinates (n_nodes, 3).
        sec_cell: Section cell of every 3D cell.
        slits: (y, section cells) of every crack.
        tol: Geometric tolerance on y.

    Returns:
        The cells with the upper faces' nodes renumbered, and the coordinates with the copies
        appended.
    """
    cells = cells.copy()
    for y, sc in slits:  # a few slits
        on = np.abs(x[:, 1] - y) <= tol
        touch = on[cells].any(axis=1)
        cracked = np.isin(sec_cell, sc)
        face_nodes = lambda sel: np.unique(cells[sel][on[cells[sel]]])  # noqa: E731
        dup = np.setdiff1d(face_nodes(touch & cracked), face_nodes(touch & ~cracked))
        above = touch & cracked & (x[cells].mean(axis=1)[:, 1] > y)
        new = np.full(x.shape[0], -1, dtype=np.int64)
        new[dup] = x.shape[0] + np.arange(dup.size)
        sub = cells[above]
        m = new[sub] >= 0
        sub[m] = new[sub[m]]
        cells[above] = sub
        x = np.concatenate([x, x[dup]])
    return cells, x


Support = Clamp | Symmetry | NodeSupport | RigidEnd


Load = SurfaceTraction | BodyForce | ResultantLoad | VaryingTraction
_FACE_LOADS = (SurfaceTraction, ResultantLoad, VaryingTraction)


def default_petsc_options(num_dofs: int, max_direct_dofs: int = DIRECT_SOLVER_MAX_DOFS) -> dict:
    """Solver options :meth:`SolidModel.solve` uses when the user passes none.

    Args:
        num_dofs: global number of dofs.
        max_direct_dofs: largest problem solved by the direct solver.

    Returns:
        MUMPS Cholesky for ``num_dofs <= max_direct_dofs``, else CG preconditioned by GAMG
        (smoothed aggregation with the six rigid-body modes as near null space), relative
        tolerance 1e-10.
    """
    if num_dofs <= max_direct_dofs:
        # The stiffness matrix is symmetric positive definite (dolfinx applies Dirichlet
        # conditions symmetrically): Cholesky halves MUMPS' flops and memory against LU.
        return {"ksp_type": "preonly", "pc_type": "cholesky", "pc_factor_mat_solver_type": "mumps"}
    return {
        "ksp_type": "cg",
        # Converge the true residual, the quantity SolidModel.solve checks afterwards.
        "ksp_norm_type": "unpreconditioned",
        "ksp_rtol": 1.0e-10,
        "ksp_atol": 0.0,
        "ksp_max_it": 5000,
        "pc_type": "gamg",
        "pc_gamg_type": "agg",
        "pc_gamg_threshold": 0.01,
        "pc_gamg_coarse_eq_limit": 2000,
        "mg_levels_ksp_type": "chebyshev",
        "mg_levels_pc_type": "jacobi",
        "mg_levels_ksp_max_it": 3,
    }


# --------------------------------------------------------------------- the model
class SolidModel:
    """3D dolfinx solid of a cross-section extruded along y.

    Args:
        section: the cross-section (serial, identical on every rank).
        y: axial break points, increasing (at least two: ``(y0, y1)``). Every break point is
            an axial mesh layer, so supports, loads and holes can be placed there.
        n_layers: number of element layers in each interval between break points (an int
            for all, or one per interval). Alternative to ``axial_size``.
        axial_size: target layer thickness; each interval gets ``ceil(length/axial_size)``
            layers. Default: the mean section cell size (cells of aspect ratio about one).
        degree: Lagrange degree of the displacement (2: P2 tetrahedra / Q2 hexahedra).
        holes: section cells to leave out over axial ranges.
        comm: MPI communicator the 3D mesh is distributed over.
        slits: zero-width cracks on axial layers (:class:`Slit`; each y must be a break point).

    Attributes:
        mesh: the dolfinx 3D mesh.
        V: the vector displacement space.
        y_layers: (n,) axial positions of the mesh layers.
        cell_tags: 3D cell tags, value = section component id.
    """

    def __init__(
        self,
        section: CrossSection,
        y: Sequence[float],
        n_layers: int | Sequence[int] | None = None,
        axial_size: float | None = None,
        degree: int = 2,
        holes: Sequence[Hole] = (),
        comm: MPI.Comm = MPI.COMM_WORLD,
        slits: Sequence[Slit] = (),
    ) -> None:
        import basix.ufl
        from dolfinx import fem
        from dolfinx import mesh as dmesh

        if not isinstance(section, CrossSection):
            raise InputError(f"SolidModel: section must be a CrossSection, got {type(section).__name__}.")
        if int(degree) != degree or degree < 1:
            raise InputError(f"SolidModel: degree = {degree!r}, expected an integer >= 1 (2 for P2/Q2).")
        t0 = time.perf_counter()
        self.section = section
        self.comm = comm
        self.degree = int(degree)
        self.holes = tuple(holes)
        for h in self.holes:
            if not isinstance(h, Hole):
                raise InputError(f"SolidModel: holes must be Hole objects, got {h!r}.")
            if max(h.cells) >= section.num_cells or min(h.cells) < 0:
                raise InputError(
                    f"Hole: cell indices must lie in [0, {section.num_cells}), got {min(h.cells)}..{max(h.cells)}.")
        self.slits = tuple(slits)
        for sl in self.slits:
            if not isinstance(sl, Slit):
                raise InputError(f"SolidModel: slits must be Slit objects, got {sl!r}.")
        self.y_layers = axial_layers(section, y, n_layers, axial_size, self.holes)
        self.y0, self.y1 = float(self.y_layers[0]), float(self.y_layers[-1])
        self.length = self.y1 - self.y0
        self._tol = 1e-8 * max(self.length, 2.0 * section.size)

        cells, x, sec_cell = extrude(section, self.y_layers, self.holes)
        if self.slits:
            for sl in self.slits:
                self._on_layer(sl.y, "Slit")
                if not (self.y0 + self._tol < sl.y < self.y1 - self._tol):
                    raise InputError(f"SolidModel: {sl!r} lies on an end face of the body; a crack needs material "
                                     "on both sides.")
            cells, x = cut_slits(cells, x, sec_cell, [(sl.y, sl.section_cells(section)) for sl in self.slits],
                                 self._tol)
        self._cell_component_input = section.cell_component[sec_cell]
        cell3 = "hexahedron" if section.cell_type == "quadrilateral" else "tetrahedron"
        self.cell_type = cell3
        coord_el = basix.ufl.element("Lagrange", cell3, 1, shape=(3,))
        if comm.rank == 0:
            msh = dmesh.create_mesh(comm, cells, coord_el, x)
        else:
            msh = dmesh.create_mesh(comm, np.empty((0, cells.shape[1]), dtype=np.int64), coord_el,
                                    np.empty((0, 3)))
        self.mesh = msh
        tdim = 3
        nloc = msh.topology.index_map(tdim).size_local
        orig = np.asarray(msh.topology.original_cell_index[:nloc], dtype=np.int64)
        local_cells = np.arange(nloc, dtype=np.int32)
        self.cell_tags = dmesh.meshtags(msh, tdim, local_cells, self._cell_component_input[orig].astype(np.int32))
        msh.topology.create_connectivity(tdim - 1, tdim)
        self.V = fem.functionspace(msh, ("Lagrange", self.degree, (3,)))
        self.timings: dict[str, float] = {"mesh": time.perf_counter() - t0}

    # ------------------------------------------------------------------ sizes
    @property
    def num_dofs(self) -> int:
        """Global number of displacement dofs."""
        im = self.V.dofmap.index_map
        return int(im.size_global * self.V.dofmap.index_map_bs)

    @property
    def num_cells(self) -> int:
        """Global number of 3D cells."""
        return int(self.mesh.topology.index_map(3).size_global)

    def volume(self) -> float:
        """Volume of the 3D mesh (assembled)."""
        import ufl
        from dolfinx import fem

        one = fem.Constant(self.mesh, 1.0)
        val = fem.assemble_scalar(fem.form(one * ufl.dx(domain=self.mesh)))
        return float(self.comm.allreduce(val, op=MPI.SUM))

    # ------------------------------------------------------------------ solve
    def solve(
        self,
        supports: Sequence[Support],
        loads: Sequence[Load],
        petsc_options: Mapping[str, object] | None = None,
        petsc_options_prefix: str = "pdcuf_solid_",
        max_direct_dofs: int = DIRECT_SOLVER_MAX_DOFS,
        residual_rtol: float = 1.0e-6,
    ) -> SolidSolution:
        """Assemble and solve the 3D elasticity problem.

        Args:
            supports: :class:`Clamp`, :class:`Symmetry`, :class:`NodeSupport` conditions (at least
                one) and :class:`RigidEnd` faces: fixed (Dirichlet: the same as a Clamp) or free (the
                face moves rigidly with the six dofs of its reference point; solved as
                P^T A P v = P^T b, u = P v, with the solver options chosen on the full dof count;
                ``solver_info["rigid_ends"]`` reports each end's master load (F, M about the point)
                and its solved translation t and rotation theta). Face loads on a free rigid face
                act on it through their work F . t + M . theta.
            loads: :class:`SurfaceTraction`, :class:`BodyForce`, :class:`ResultantLoad` (the
                beam's traction field: the rigid rule's coefficients from this mesh's end-face
                facets, so the resultant is exact here too) and :class:`VaryingTraction`
                (interpolated in the displacement space, exact up to its degree).
            petsc_options: KSP/PC options; replace the defaults of
                :func:`default_petsc_options` (MUMPS Cholesky up to ``max_direct_dofs`` dofs,
                CG + GAMG beyond) when given.
            petsc_options_prefix: options prefix of the PETSc objects.
            max_direct_dofs: dof threshold of the default solver choice.
            residual_rtol: the solve is accepted when ``||b - A u|| <= residual_rtol ||b||``.

        Returns:
            The solution.

        Raises:
            InputError: bad supports or loads (plane not at nodes, patch covering no face...).
            SingularSystemError: the solver failed or the residual check did not pass
                (typically an insufficiently supported body).
        """
        import ufl
        from dolfinx import fem
        from dolfinx.fem.petsc import LinearProblem
        from petsc4py import PETSc

        supports, loads = list(supports), list(loads)
        if not supports:
            raise InputError(
                "SolidModel.solve: no supports given; the body has six rigid-body modes. "
                "Add e.g. Clamp(y0) or enough Symmetry planes.")
        for s in supports:
            if not isinstance(s, (Clamp, Symmetry, NodeSupport, RigidEnd)):
                raise InputError(
                    f"SolidModel.solve: unknown support {s!r}; expected Clamp, Symmetry, NodeSupport or RigidEnd.")
        for f in loads:
            if not isinstance(f, (*_FACE_LOADS, BodyForce)):
                raise InputError(
                    f"SolidModel.solve: unknown load {f!r}; expected SurfaceTraction, ResultantLoad, "
                    "VaryingTraction or BodyForce "
                    "(a point force has no finite 3D solution: use a small SurfaceTraction patch).")
        t0 = time.perf_counter()
        msh, V = self.mesh, self.V
        rigid = [s for s in supports if isinstance(s, RigidEnd) and not s.fixed]
        bcs = [bc for s in supports if s not in rigid for bc in self._dirichlet(s)]

        u, v = ufl.TrialFunction(V), ufl.TestFunction(V)
        md = {"quadrature_degree": 2 * self.degree}
        dx = ufl.Measure("dx", domain=msh, subdomain_data=self.cell_tags, metadata=md)
        a = None
        for C, comps in self._material_groups():
            Cc = fem.Constant(msh, np.asarray(C, dtype=PETSc.ScalarType))
            term = ufl.dot(Cc * _eps_voigt(u), _eps_voigt(v)) * dx(comps)
            a = term if a is None else a + term

        zero = fem.Constant(msh, np.zeros(3, dtype=PETSc.ScalarType))
        L = ufl.dot(zero, v) * dx
        tractions = [f for f in loads if isinstance(f, _FACE_LOADS)]
        ds, areas = self._traction_measure(tractions)
        for i, f in enumerate(tractions):
            if isinstance(f, ResultantLoad):
                L = L + ufl.dot(self._resultant_traction(f, ds(i + 1)), v) * ds(i + 1)
                continue
            if isinstance(f, VaryingTraction):
                tf = fem.Function(V)
                tf.interpolate(lambda x, f=f: f.values(np.column_stack([x[0], x[2]])).T)
                L = L + ufl.dot(tf, v) * ds(i + 1)
                continue
            vec = np.asarray(f.total_force if f.total_force is not None else f.traction, dtype=float)
            t = vec / areas[i] if f.total_force is not None else vec
            L = L + ufl.dot(fem.Constant(msh, t.astype(PETSc.ScalarType)), v) * ds(i + 1)
        for f in loads:
            if isinstance(f, BodyForce):
                comps = (tuple(range(len(self.section.components))) if f.components is None
                         else tuple(self.section.component_id(c) for c in f.components))
                b = fem.Constant(msh, np.asarray(f.b, dtype=PETSc.ScalarType))
                L = L + ufl.dot(b, v) * dx(comps)

        opts = dict(petsc_options) if petsc_options is not None else default_petsc_options(
            self.num_dofs, max_direct_dofs)
        if rigid:
            u_out, info, t1, t2 = self._solve_rigid(a, L, bcs, rigid, opts, petsc_options_prefix)
            self._check_solve(info, info["reason"] > 0 and np.isfinite(info["residual"])
                              and info["residual"] <= residual_rtol * max(info["rhs_norm"], 1e-300))
            return SolidSolution(self, u_out, dict(self.timings, setup=t1 - t0, solve=t2 - t1), info, areas)
        problem = LinearProblem(a, L, bcs=bcs, petsc_options_prefix=petsc_options_prefix,
                                petsc_options=opts)
        nns = self._rigid_body_modes(problem.A)
        problem.A.setNearNullSpace(nns)
        t1 = time.perf_counter()
        uh = problem.solve()
        t2 = time.perf_counter()
        ksp = problem.solver
        reason, its = ksp.getConvergedReason(), ksp.getIterationNumber()
        r = problem.b.duplicate()
        problem.A.mult(problem.x, r)
        r.axpy(-1.0, problem.b)
        bnorm, rnorm = problem.b.norm(), r.norm()
        r.destroy()
        nns.destroy()
        ok = reason > 0 and np.isfinite(rnorm) and rnorm <= residual_rtol * max(bnorm, 1e-300)
        info = {"ksp_type": ksp.getType(), "pc_type": ksp.getPC().getType(), "reason": int(reason),
                "iterations": int(its), "residual": float(rnorm), "rhs_norm": float(bnorm)}
        self._check_solve(info, ok)
        u_out = fem.Function(V, name="u")
        u_out.x.array[:] = uh.x.array
        del problem
        timings = dict(self.timings, setup=t1 - t0, solve=t2 - t1)
        return SolidSolution(self, u_out, timings, info, areas)

    # ------------------------------------------------------------------ helpers
    @staticmethod
    def _check_solve(info: dict, ok: bool) -> None:
        if not ok:
            raise SingularSystemError(
                f"SolidModel.solve: the linear solve failed (KSP {info['ksp_type']}/{info['pc_type']}, "
                f"converged reason {info['reason']}, {info['iterations']} iterations, ||b - A u|| = "
                f"{info['residual']:.3e} vs ||b|| = {info['rhs_norm']:.3e}). Check that the supports remove "
                "all six rigid-body modes; for an iterative solve raise ksp_max_it or use the direct solver "
                "(petsc_options=None with a larger max_direct_dofs).")

    def _rigid_prolongation(self, rigid: Sequence[RigidEnd], bcs: Sequence):
        r"""Prolongation P (n_full x n_reduced, PETSc MPIAIJ) of the free rigid ends, u = P v.

        Master-slave elimination of an RBE2 face: every displacement dof on the plane y = y_e
        follows the rigid motion of the reference point p = (x_p, y_e, z_p),

        $$ \mathbf u(\mathbf x) = \mathbf t + \boldsymbol\theta \times (\mathbf x - \mathbf p), $$

        i.e. (u_x, u_y, u_z) = (t_x + theta_y r_z, t_y + theta_z r_x - theta_x r_z, t_z - theta_y r_x)
        with r = x - p (r_y = 0 on the face): the same rigid fields as the rigid rule of
        :class:`~dolfinx_pdcuf.cuf.loads.ResultantLoad`, so a face traction does the work
        F . t + M . theta (M about p) on the masters. P is the identity on the other dofs; the six
        masters (t, theta) of each rigid end are new columns owned by rank 0 (after its own dofs).

        Returns:
            P, the reduced global indices of the masters (6 per rigid end, in order), the local
            unrolled slave mask and the reference points (3,) per end.

        Raises:
            InputError: a rigid face not on an axial layer, carrying no node, overlapping another
                rigid face or a Dirichlet support (Clamp / Symmetry / NodeSupport on its dofs).
        """
        from dolfinx import fem
        from petsc4py import PETSc

        V, tol, comm = self.V, self._tol, self.comm
        bs = V.dofmap.index_map_bs
        nown = V.dofmap.index_map.size_local
        n = bs * nown
        X = V.tabulate_dof_coordinates()[:nown]
        owner = np.full(nown, -1, dtype=np.int64)
        points = []
        for k, s in enumerate(rigid):
            self._on_layer(s.y, "RigidEnd")
            blocks = fem.locate_dofs_geometrical(V, lambda x, y=s.y: np.abs(x[1] - y) <= tol)
            self._check_found(blocks, repr(s), "an axial layer of the body")
            blocks = blocks[blocks < nown]
            other = comm.allreduce(int(owner[blocks].max()) if blocks.size else -1, op=MPI.MAX)
            if other >= 0:  # collective, so every rank raises
                raise InputError(f"SolidModel.solve: {s!r} shares its face with {rigid[other]!r}; "
                                 "give each rigid face once.")
            owner[blocks] = k
            px, pz = self.section.centroid if s.point is None else s.point
            points.append(np.array([px, s.y, pz], dtype=float))
        slave = np.repeat(owner >= 0, bs)
        for bc in bcs:
            dofs, first_ghost = bc.dof_indices()
            hit = comm.allreduce(int(np.count_nonzero(slave[np.asarray(dofs[:first_ghost])])), op=MPI.SUM)
            if hit:
                raise InputError(
                    f"SolidModel.solve: a Clamp / Symmetry / NodeSupport fixes {hit} dof(s) on the face of a free "
                    f"RigidEnd ({', '.join(repr(s) for s in rigid)}): the face's dofs follow the rigid motion "
                    "only. Use RigidEnd(..., fixed=True) for a clamped face, or move the support off the face.")
        nfree = n - int(np.count_nonzero(slave))
        nm = 6 * len(rigid)
        nred = nfree + (nm if comm.rank == 0 else 0)
        start = comm.exscan(nred) or 0
        masters = np.arange(nm, dtype=np.int64) + nfree + start  # valid on rank 0
        masters = comm.bcast(masters, root=0)
        # identity rows
        free = np.flatnonzero(~slave)
        rows = [free]
        cols = [start + np.arange(nfree, dtype=np.int64)]
        vals = [np.ones(nfree)]
        # rigid rows: (component, master k, coefficient function of r)
        sb = np.flatnonzero(owner >= 0)
        r = X[sb] - np.asarray(points)[owner[sb]] if sb.size else np.zeros((0, 3))
        base = masters[6 * owner[sb]] if sb.size else np.zeros(0, dtype=np.int64)
        one = np.ones(sb.size)
        for comp, m, coef in ((0, 0, one), (0, 4, r[:, 2]), (1, 1, one), (1, 3, -r[:, 2]), (1, 5, r[:, 0]),
                              (2, 2, one), (2, 4, -r[:, 0])):
            rows.append(bs * sb + comp)
            cols.append(base + m)
            vals.append(coef)
        rows, cols, vals = np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)
        order = np.lexsort((cols, rows))
        rows, cols, vals = rows[order], cols[order], vals[order]
        indptr = np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=n))]).astype(PETSc.IntType)
        P = PETSc.Mat().createAIJ(size=((n, PETSc.DETERMINE), (nred, PETSc.DETERMINE)),
                                  csr=(indptr, cols.astype(PETSc.IntType), vals.astype(PETSc.ScalarType)), comm=comm)
        P.assemble()
        return P, masters, slave, points, nfree, start

    def _solve_rigid(self, a, L, bcs: Sequence, rigid: Sequence[RigidEnd], opts: Mapping[str, object],
                     prefix: str):
        r"""Solve with free rigid ends by master-slave elimination: P^T A P v = P^T b, u = P v.

        A and b are assembled by dolfinx with the Dirichlet conditions (unit diagonal, zero
        rows/columns and rhs on the fixed dofs), P is :meth:`_rigid_prolongation`, and the
        Galerkin product P^T A P is PETSc's ``Mat.PtAP`` (MPIAIJ, any number of ranks). The KSP
        uses ``opts`` (the size rule of :func:`default_petsc_options` on the full dof count);
        for GAMG the near null space is rebuilt in the reduced space: a global rigid mode
        (a, omega) about c has the values a + omega x (p - c) and omega on the masters of a
        rigid end at p and is unchanged on the other dofs.

        Returns:
            The displacement Function, the solver info (``info["rigid_ends"]``: per end its y,
            reference point, master load P^T b = (F, M about p) and solved (t, theta)), and the
            setup / solve end times.
        """
        from dolfinx import fem
        from dolfinx.fem import petsc as fpetsc
        from petsc4py import PETSc

        comm, V = self.comm, self.V
        a_f, L_f = fem.form(a), fem.form(L)
        A = fpetsc.assemble_matrix(a_f, bcs=list(bcs))
        A.assemble()
        b = fpetsc.assemble_vector(L_f)
        fpetsc.apply_lifting(b, [a_f], bcs=[list(bcs)])
        b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        fpetsc.set_bc(b, list(bcs))
        P, masters, slave, points, nfree, start = self._rigid_prolongation(rigid, bcs)
        Ar = A.PtAP(P)
        br = Ar.createVecLeft()
        P.multTranspose(b, br)
        vr = Ar.createVecRight()
        # near null space of the reduced operator (used by GAMG, harmless otherwise)
        nown = V.dofmap.index_map.size_local
        X = V.tabulate_dof_coordinates()[:nown]
        c = comm.allreduce(X.sum(axis=0), op=MPI.SUM) / max(comm.allreduce(nown, op=MPI.SUM), 1)
        modes = rigid_body_motions(X, c).reshape(6, -1)[:, ~slave]
        if comm.rank == 0:
            extra = np.zeros((6, 6 * len(rigid)))
            for k, p in enumerate(points):
                for m in range(3):
                    extra[m, 6 * k + m] = 1.0
                    e = np.eye(3)[m]
                    extra[3 + m, 6 * k:6 * k + 3] = np.cross(e, p - c)
                    extra[3 + m, 6 * k + 3 + m] = 1.0
            modes = np.hstack([modes, extra])
        nns = near_nullspace(modes, comm, template=Ar)
        Ar.setNearNullSpace(nns)
        ksp = PETSc.KSP().create(comm)
        ksp.setOperators(Ar)
        ksp.setOptionsPrefix(prefix)
        db = PETSc.Options()
        for k, v in opts.items():
            db[f"{prefix}{k}"] = v
        ksp.setFromOptions()
        for k in opts:
            del db[f"{prefix}{k}"]
        t1 = time.perf_counter()
        ksp.solve(br, vr)
        t2 = time.perf_counter()
        reason, its = ksp.getConvergedReason(), ksp.getIterationNumber()
        res = br.duplicate()
        Ar.mult(vr, res)
        res.axpy(-1.0, br)
        bnorm, rnorm = br.norm(), res.norm()
        # the masters' load and solution, gathered to every rank
        loc = (masters - start) if comm.rank == 0 else np.zeros(0, dtype=np.int64)
        mload = comm.bcast(br.array_r[loc].copy() if comm.rank == 0 else None, root=0)
        mval = comm.bcast(vr.array_r[loc].copy() if comm.rank == 0 else None, root=0)
        u_out = fem.Function(V, name="u")
        P.mult(vr, u_out.x.petsc_vec)
        u_out.x.scatter_forward()
        info = {"ksp_type": ksp.getType(), "pc_type": ksp.getPC().getType(), "reason": int(reason),
                "iterations": int(its), "residual": float(rnorm), "rhs_norm": float(bnorm),
                "reduced_dofs": int(Ar.getSize()[0]),
                "rigid_ends": [{"y": float(s.y), "point": tuple(points[k][[0, 2]]),
                                "load": mload[6 * k:6 * k + 6], "t": mval[6 * k:6 * k + 3],
                                "theta": mval[6 * k + 3:6 * k + 6]} for k, s in enumerate(rigid)]}
        for obj in (res, vr, br, nns, Ar, P, b, A, ksp):
            obj.destroy()
        return u_out, info, t1, t2

    def _material_groups(self) -> list[tuple[npt.NDArray[np.float64], tuple[int, ...]]]:
        """Components grouped by identical 6x6 law: one integral per distinct material."""
        groups: list[tuple[npt.NDArray[np.float64], list[int]]] = []
        for cid, name in enumerate(self.section.components):
            C = np.asarray(self.section.materials[name].C, dtype=float)
            if C.shape != (6, 6):
                raise InputError(f"material of component {name!r} has C of shape {C.shape}, expected (6, 6).")
            for Cg, ids in groups:
                if np.array_equal(Cg, C):
                    ids.append(cid)
                    break
            else:
                groups.append((C, [cid]))
        return [(C, tuple(ids)) for C, ids in groups]

    def _on_layer(self, y: float, what: str) -> None:
        if np.min(np.abs(self.y_layers - y)) > self._tol:
            raise InputError(
                f"{what}: y = {y} is not an axial mesh layer of this model (layers from {self.y0} to "
                f"{self.y1}); add {y} to the axial break points y=... of SolidModel.")

    def _dirichlet(self, s: Support) -> list:
        """The dolfinx DirichletBCs of one support."""
        from dolfinx import fem
        from petsc4py import PETSc

        V, tol = self.V, self._tol
        if isinstance(s, (Clamp, RigidEnd)):  # a fixed rigid end is a clamped face
            self._on_layer(s.y, type(s).__name__)
            dofs = fem.locate_dofs_geometrical(V, lambda x: np.abs(x[1] - s.y) <= tol)
            self._check_found(dofs, f"Clamp(y={s.y})", "a face of the body or an axial layer")
            return [fem.dirichletbc(np.zeros(3, dtype=PETSc.ScalarType), dofs, V)]
        if isinstance(s, Symmetry):
            if s.plane == "y":
                self._on_layer(s.value, "Symmetry")
            pairs = [(_AXES[s.plane], lambda x, i=_AXES[s.plane]: np.abs(x[i] - s.value) <= tol)]
            where = "a face of the body, a section mesh line or an axial layer"
        else:
            p = np.asarray(s.point)
            pairs = [(_AXES[a], lambda x: np.linalg.norm(x.T - p, axis=1) <= tol) for a in s.axes]
            where = "a vertex of the mesh"
        bcs = []
        for i, marker in pairs:
            Vi, _ = V.sub(i).collapse()
            dofs = fem.locate_dofs_geometrical((V.sub(i), Vi), marker)
            self._check_found(dofs[0], repr(s), where)
            bcs.append(fem.dirichletbc(PETSc.ScalarType(0.0), dofs[0], V.sub(i)))
        return bcs

    def _check_found(self, dofs, what: str, where: str) -> None:
        if self.comm.allreduce(int(np.asarray(dofs).size), op=MPI.SUM) == 0:
            raise InputError(f"{what}: no mesh node lies there; place it on {where}.")

    def _traction_measure(self, tractions: Sequence[SurfaceTraction | ResultantLoad | VaryingTraction]):
        """Facet measure with tag i+1 on the facets of traction i, and the loaded areas."""
        import ufl
        from dolfinx import fem
        from dolfinx import mesh as dmesh

        msh, tol = self.mesh, self._tol
        fdim = 2
        all_f, all_v = [], []
        for i, f in enumerate(tractions):
            y = self.y1 if f.y is None else float(f.y)
            if min(abs(y - self.y0), abs(y - self.y1)) > tol:
                raise InputError(
                    f"{type(f).__name__}: y = {f.y} is not an end face of the model (y0 = {self.y0}, y1 = {self.y1}).")
            patch = f.patch

            def marker(x, y=y, patch=patch):
                on = np.abs(x[1] - y) <= tol
                if patch is not None:
                    on &= patch.contains(np.column_stack([x[0], x[2]]), tol=tol)
                return on

            facets = dmesh.locate_entities_boundary(msh, fdim, marker)
            all_f.append(facets)
            all_v.append(np.full(facets.size, i + 1, dtype=np.int32))
        if all_f:
            facets = np.concatenate(all_f)
            values = np.concatenate(all_v)
            if np.unique(facets).size != facets.size:
                names = sorted({type(f).__name__ for f in tractions})
                raise InputError(f"{' / '.join(names)}: two face loads' patches overlap ({len(tractions)} face loads "
                                 "given); merge them into one load or make their patches disjoint.")
            order = np.argsort(facets)
            ft = dmesh.meshtags(msh, fdim, facets[order].astype(np.int32), values[order])
        else:
            ft = dmesh.meshtags(msh, fdim, np.empty(0, dtype=np.int32), np.empty(0, dtype=np.int32))
        ds = ufl.Measure("ds", domain=msh, subdomain_data=ft)
        areas = []
        one = fem.Constant(msh, 1.0)
        for i, f in enumerate(tractions):
            area = self.comm.allreduce(fem.assemble_scalar(fem.form(one * ds(i + 1))), op=MPI.SUM)
            if area <= 0.0:
                raise InputError(
                    f"{type(f).__name__}: the patch {f.patch} covers no whole facet of the end face; make the "
                    "section mesh conform to it (footprints={'load': patch} in the section builder) "
                    "or enlarge it.")
            areas.append(float(area))
        return ds, areas

    def _resultant_traction(self, f: ResultantLoad, ds_i):
        """UFL traction of a :class:`ResultantLoad` on its facets ``ds_i``.

        The raw area moments of the loaded facets give the coefficients of
        :func:`~dolfinx_pdcuf.cuf.loads.rigid_traction`, t = (l0 + l4 dz, l1 - l3 dz + l5 dx, l2 - l4 dx).
        Rule "saint-venant": the Saint-Venant shear part (interpolated in V on the cells at the
        face) plus the rigid rule for the remainder of the resultant, computed on these facets.
        """
        import ufl
        from dolfinx import fem
        from petsc4py import PETSc

        msh = self.mesh
        X = ufl.SpatialCoordinate(msh)
        c = fem.Constant(msh, np.zeros(6, dtype=PETSc.ScalarType))
        form = fem.form((c[0] + c[1] * X[0] + c[2] * X[2] + c[3] * X[0] ** 2 + c[4] * X[0] * X[2]
                         + c[5] * X[2] ** 2) * ds_i)
        moments = np.zeros(6)
        for k in range(6):
            c.value[:] = 0.0
            c.value[k] = 1.0
            moments[k] = self.comm.allreduce(fem.assemble_scalar(form), op=MPI.SUM)
        field = f.shear_field(self.section)
        force, moment = np.asarray(f.force), np.asarray(f.moment)
        px, pz = (moments[1] / moments[0], moments[2] / moments[0]) if f.point is None else f.point
        base = None
        if field is not None:
            if f.point is None:
                px, pz = self.section.centroid
            y = self.y1 if f.y is None else float(f.y)
            cells = _cells_at(self.mesh, y, self._tol)
            base = fem.Function(self.V)
            base.interpolate(lambda x: field(np.column_stack([x[0], x[2]])).T, cells0=cells)
            pp = fem.Constant(msh, np.array([px, pz], dtype=PETSc.ScalarType))
            r = ufl.as_vector([X[0] - pp[0], 0.0, X[2] - pp[1]])
            e = fem.Constant(msh, np.zeros(6, dtype=PETSc.ScalarType))
            rform = fem.form((ufl.dot(ufl.as_vector([e[0], e[1], e[2]]), base)
                              + ufl.dot(ufl.as_vector([e[3], e[4], e[5]]), ufl.cross(r, base))) * ds_i)
            res = np.zeros(6)
            for k in range(6):
                e.value[:] = 0.0
                e.value[k] = 1.0
                res[k] = self.comm.allreduce(fem.assemble_scalar(rform), op=MPI.SUM)
            force, moment = force - res[:3], moment - res[3:]
        lam, (px, pz) = rigid_traction(moments, force, moment, (px, pz))
        lc = fem.Constant(msh, lam.astype(PETSc.ScalarType))
        pc_ = fem.Constant(msh, np.array([px, pz], dtype=PETSc.ScalarType))
        dx, dz = X[0] - pc_[0], X[2] - pc_[1]
        t = ufl.as_vector([lc[0] + lc[4] * dz, lc[1] - lc[3] * dz + lc[5] * dx, lc[2] - lc[4] * dx])
        return t if base is None else t + base

    def _rigid_body_modes(self, A):
        """The six rigid-body modes (orthonormalised) as a PETSc near null space of A."""
        V = self.V
        n = V.dofmap.index_map.size_local
        X = V.tabulate_dof_coordinates()[:n]
        c = self.comm.allreduce(X.sum(axis=0), op=MPI.SUM) / max(self.comm.allreduce(n, op=MPI.SUM), 1)
        return near_nullspace(rigid_body_motions(X, c).reshape(6, -1), self.comm, template=A)


def _cells_at(msh, y: float, tol: float) -> npt.NDArray[np.int32]:
    """Local 3D cells (ghosts included) with a vertex on the plane y (the cells at an end face)."""
    from dolfinx import mesh as dmesh

    verts = dmesh.locate_entities(msh, 0, lambda x: np.abs(x[1] - y) <= tol)
    msh.topology.create_connectivity(0, 3)
    v2c = msh.topology.connectivity(0, 3)
    cells = [v2c.links(v) for v in verts]
    return (np.unique(np.concatenate(cells)) if cells else np.zeros(0)).astype(np.int32)


# --------------------------------------------------------------------- solution
class SolidSolution:
    """Displacement field of a solved :class:`SolidModel`, evaluated at arbitrary points.

    Attributes:
        model: the model.
        u: the dolfinx displacement Function (for output).
        timings: wall times in s: "mesh" (build/distribute), "setup" (forms, JIT, sparsity),
            "solve" (assembly, factorisation/iterations).
        solver_info: KSP/PC types, converged reason, iterations, residual norm.
        loaded_areas: the mesh area of each SurfaceTraction patch, in load order.
    """

    def __init__(self, model: SolidModel, u, timings: dict[str, float], solver_info: dict,
                 loaded_areas: Sequence[float]) -> None:
        self.model = model
        self.u = u
        self.timings = timings
        self.solver_info = solver_info
        self.loaded_areas = tuple(loaded_areas)
        self._stress_fn = None
        self._tree = None

    @property
    def num_dofs(self) -> int:
        """Global number of displacement dofs of the solved model."""
        return self.model.num_dofs

    def displacement(self, points: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Displacement (u_x, u_y, u_z) at points (n, 3) of the body; collective over the comm.

        Raises:
            OutsideDomainError: a point lies outside the body.
        """
        return self._evaluate(self.u, points, "displacement")

    def stress(self, points: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Stress (n, 6) in Voigt order [xx, yy, zz, yz, xz, xy] at points (n, 3).

        The stress is C eps(u) of the cell containing the point (exact for P2 tetrahedra
        and affine Q2 hexahedra, via a cell-wise discontinuous interpolation); at a point on
        cell boundaries it is the average over the cells that share the point.
        """
        if self._stress_fn is None:
            self._stress_fn = self._make_stress()
        return self._evaluate(self._stress_fn, points, "stress")

    def write_xdmf(self, path: str) -> None:
        """Write the mesh and the displacement (interpolated at the vertices) to XDMF."""
        from dolfinx import fem, io

        msh = self.model.mesh
        V1 = fem.functionspace(msh, ("Lagrange", 1, (3,)))
        u1 = fem.Function(V1, name="u")
        u1.interpolate(self.u)
        with io.XDMFFile(self.model.comm, path, "w") as f:
            f.write_mesh(msh)
            f.write_function(u1)

    # ------------------------------------------------------------------ internals
    def _make_stress(self):
        from dolfinx import fem
        from petsc4py import PETSc

        m = self.model
        deg = m.degree if m.cell_type == "hexahedron" else m.degree - 1
        W = fem.functionspace(m.mesh, ("DG", deg, (6,)))
        s = fem.Function(W, name="stress")
        X = W.element.interpolation_points
        X = X() if callable(X) else X
        for C, comps in m._material_groups():
            cells = m.cell_tags.indices[np.isin(m.cell_tags.values, comps)].astype(np.int32)
            Cc = fem.Constant(m.mesh, np.asarray(C, dtype=PETSc.ScalarType))
            s.interpolate(fem.Expression(Cc * _eps_voigt(self.u), X), cells0=cells)
        s.x.scatter_forward()
        return s

    def _evaluate(self, fn, points: npt.ArrayLike, what: str) -> npt.NDArray[np.float64]:
        from dolfinx import geometry

        m = self.model
        p = np.asarray(points, dtype=np.float64)
        if p.ndim == 1:
            p = p.reshape(1, -1)
        if p.ndim != 2 or p.shape[1] != 3 or not np.all(np.isfinite(p)):
            raise InputError(f"{what}: points must be finite with shape (n, 3) (x, y, z), got shape {p.shape}.")
        msh = m.mesh
        if self._tree is None:
            nloc = msh.topology.index_map(3).size_local
            self._tree = geometry.bb_tree(msh, 3, padding=m._tol,
                                          entities=np.arange(nloc, dtype=np.int32))
        cand = geometry.compute_collisions_points(self._tree, p)
        hits = geometry.compute_colliding_cells(msh, cand, p)
        offs, links = hits.offsets, hits.array
        owner = np.repeat(np.arange(p.shape[0]), np.diff(offs))
        bs = int(np.prod(fn.ufl_shape))
        total = np.zeros((p.shape[0], bs))
        count = np.zeros(p.shape[0])
        if links.size:
            vals = fn.eval(p[owner], links.astype(np.int32)).reshape(-1, bs)
            np.add.at(total, owner, vals)
            np.add.at(count, owner, 1.0)
        total = m.comm.allreduce(total, op=MPI.SUM)
        count = m.comm.allreduce(count, op=MPI.SUM)
        if np.any(count == 0):
            bad = p[count == 0]
            raise OutsideDomainError(
                f"{what}: {bad.shape[0]} point(s) lie outside the body, e.g. {bad[:3].tolist()}; the body is "
                f"the section extruded over y in [{m.y0}, {m.y1}] (minus holes).")
        return total / count[:, None]


# --------------------------------------------------------------------- functions
def _eps_voigt(u):
    """Voigt strain [xx, yy, zz, yz, xz, xy] with engineering shears (gamma = 2 eps)."""
    import ufl

    e = ufl.sym(ufl.grad(u))
    return ufl.as_vector([e[0, 0], e[1, 1], e[2, 2], 2 * e[1, 2], 2 * e[0, 2], 2 * e[0, 1]])
