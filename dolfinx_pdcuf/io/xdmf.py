"""Files for ParaView: CUF beam fields on extruded 3D meshes, PD particle clouds, force vectors.

Beams. A CUF beam's displacement u(x, y, z) = F_tau(x, z) N_i(y) u_{tau i} is shown on the
section mesh extruded along y (:func:`dolfinx_pdcuf.solid.extrude`, the same mesh builder
as the 3D reference solid), with every axial element cut into ``n_sub`` layers and, where
the section expansion needs it (Taylor terms on a coarse section mesh, L16), every section
cell cut into ``section_sub`` x ``section_sub`` pieces. Where the kinematics are quadratic
or higher (L6, L9, L16, TE2+, or B3/B4 axially) the output mesh has *quadratic geometry*
(27-node hexahedra from quadrilateral sections, 10-node tetrahedra from triangular ones)
and the fields are degree-2 Lagrange on it; otherwise everything is linear. The nodal
values are the beam solution evaluated at the nodes (no projection), so each output cell
holds the Lagrange interpolant of the CUF field: the field itself where it lies in the
output space (L4 x B2 on trilinear hexahedra; L9, TE1, TE2 x B2, B3 on triquadratic ones),
a layer-by-layer interpolant otherwise (B4, TE3+, L16, and tetrahedra, whose complete
polynomials miss the products of in-plane and axial terms).

Formats (checked with the dolfinx 0.11 wheel):

* XDMF (``<beam>.xdmf`` + ``.h5``, dolfinx :class:`~dolfinx.io.XDMFFile`): XDMF carries
  Lagrange fields whose degree equals the geometry degree (or DG0), and it knows
  second-order cells (``Hexahedron_27``, ``Tetrahedron_10``), so degree-2 fields on the
  quadratic output mesh are written exactly, as node data. Each field is its own grid in
  the file (dolfinx's layout); ParaView's "Xdmf3 Reader" shows them as blocks. The
  section component of every cell is written as mesh tags ("component").
* VTX (``<beam>.bp``, ADIOS2 via :class:`~dolfinx.io.VTXWriter`, built into this wheel):
  the same fields in one ADIOS2 file (ParaView's "ADIOS2VTXReader"; Python: ``adios2``
  ``FileReader``, variables ``geometry``, ``u``, ...), requested with
  ``formats=("xdmf", "vtx")``. VTX would also take degrees above 2 (XDMF stops at second-order
  cells); this module does not need them, the layers resolve the kinematics.
* VTX with discontinuous fields (``<beam>_dg.bp``, ``formats=(..., "vtx-dg")``): strain,
  stress and von Mises in DG spaces of the same degree, each cell with its own values.

Tensors are written as full 3x3 tensors (XDMF ``AttributeType="Tensor"``, 9 components in
row-major order xx, xy, xz, yx, ...), which ParaView reads as a 9-component tensor array
(eigenvalues, glyphs, components by name). The strain tensor has tensorial shears,
eps_xy = gamma_xy / 2; the package's Voigt vectors elsewhere use engineering shears.
Strains and stresses of the CUF solution jump across section cells, materials and axial
element ends; in the continuous fields a node on such an interface carries the value that
:meth:`~dolfinx_pdcuf.cuf.beam_model.BeamSolution.strain` returns there (one side), the DG
fields of "vtx-dg" keep both sides.

Particles. :func:`write_particles_xdmf` writes a point cloud (XDMF ``Polyvertex``
topology, HDF5 via h5py) with any per-particle fields (scalars, vectors,
3x3 tensors, integer ids and flags; :func:`pd_particle_fields` makes the standard set of a
PD block: displacement, strain energy density, nonlocal strain, zone id, tied flag, and the
dilatation theta of a state-based zone); :func:`write_vectors` writes
force vectors on points (interface multipliers: ParaView "Glyph" filter, "Arrow", scale by
the vector). Both take plain arrays so any solution object can call them.

Serial note: the beam output mesh is built on rank 0 and distributed over ``comm``; the
beam solution must be available on every rank. The particle writers are serial (the PD
block lives on one process): call them on one rank.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt
from mpi4py import MPI

from dolfinx_pdcuf.cuf.beam import Beam
from dolfinx_pdcuf.cuf.beam_model import BeamSolution
from dolfinx_pdcuf.cuf.extrusion import Hole, axial_layers, extrude
from dolfinx_pdcuf.errors import InputError
from dolfinx_pdcuf.solid import SolidSolution

if TYPE_CHECKING:
    import dolfinx.mesh

    from dolfinx_pdcuf.coupling.hybrid import HybridSolution
    from dolfinx_pdcuf.scene.builder import SceneSolution
from dolfinx_pdcuf.materials import voigt_to_tensor, von_mises
from dolfinx_pdcuf.peridynamics.cracks import Crack
from dolfinx_pdcuf.peridynamics.fields import pd_particle_fields

__all__ = [
    "BeamOutputMesh",
    "beam_fields",
    "beam_output_mesh",
    "default_section_sub",
    "kinematics_degree",
    "write_beam_xdmf",
    "write_cracks_xdmf",
    "write_hybrid_xdmf",
    "write_particles_series",
    "write_particles_xdmf",
    "write_scene",
    "write_solid_xdmf",
    "write_vectors",
]


#: Output file formats of :func:`write_beam_xdmf` ("vtx-dg": discontinuous strains and
#: stresses, VTX only).
BEAM_FORMATS = ("xdmf", "vtx", "vtx-dg")






# --------------------------------------------------------------------- beam meshes
@dataclass
class BeamOutputMesh:
    """The 3D output mesh of one beam.

    Attributes:
        beam: the beam.
        mesh: dolfinx 3D mesh (geometry degree ``degree``) distributed over the comm.
        degree: Lagrange degree of the geometry and of the output fields (1 or 2).
        y_layers: axial positions of the mesh layers.
        cell_component: (local cells,) section component id of each local cell.
    """

    beam: Beam
    mesh: dolfinx.mesh.Mesh
    degree: int
    y_layers: npt.NDArray[np.float64]
    cell_component: npt.NDArray[np.int32]


def kinematics_degree(beam: Beam) -> int:
    """Highest polynomial degree of the beam's expansion and axial element."""
    return max(int(beam.expansion.degree), beam.axial.degree)


def default_section_sub(beam: Beam, degree: int) -> int:
    """In-plane subdivisions per section cell that resolve the cross-section expansion.

    Nodal (Lagrange) expansions live on the section cells: ceil(section degree / output
    degree) (1 for L4/L9 with linear/quadratic output, 2 for L16 with quadratic). The terms
    of a non-nodal expansion (Taylor TE-N: degree N) span the whole section, so the output
    cells across its larger side are made at least degree / output degree.
    """
    e = beam.expansion
    sec = beam.section
    if not e.nodal:
        lo, hi = sec.bounding_box()
        across = float(np.max(hi - lo)) / float(np.sqrt(sec.cell_areas().mean()))
        return max(1, int(np.ceil(int(e.degree) / degree / max(across, 1e-12) - 1e-9)))
    in_plane = int(e.degree)
    return max(1, int(np.ceil(in_plane / degree - 1e-9)))


@dataclass
class _PlaneMesh:
    """A section-like object for :func:`dolfinx_pdcuf.solid.extrude`: mesh and cell type."""

    mesh: object
    cell_type: str


def _subdivide_section(section, s: int) -> tuple[_PlaneMesh, npt.NDArray[np.int64]]:
    """Each straight-sided section cell cut into s x s quadrilaterals (s^2 triangles).

    Returns:
        The refined plane mesh (a serial dolfinx mesh) and the parent section cell of each
        of its cells.
    """
    import basix.ufl
    from dolfinx import mesh as dmesh

    g = section.mesh.geometry
    quad = section.cell_type == "quadrilateral"
    nv = 4 if quad else 3
    V = g.x[np.asarray(g.dofmaps[0])[:, :nv], :2]  # (nc, nv, 2) in dolfinx vertex order
    nc = V.shape[0]
    t = np.linspace(0.0, 1.0, s + 1)
    if quad:  # tensor-product vertex order (0,0), (1,0), (0,1), (1,1)
        r, q = (a.ravel() for a in np.meshgrid(t, t, indexing="ij"))
        W = np.stack([(1 - r) * (1 - q), r * (1 - q), (1 - r) * q, r * q], axis=1)
        idx = np.arange((s + 1) ** 2).reshape(s + 1, s + 1)
        sub = np.stack([idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[:-1, 1:].ravel(),
                        idx[1:, 1:].ravel()], axis=1)
    else:
        i, j = (a.ravel() for a in np.meshgrid(np.arange(s + 1), np.arange(s + 1), indexing="ij"))
        keep = i + j <= s
        i, j = i[keep], j[keep]
        W = np.stack([1.0 - (i + j) / s, i / s, j / s], axis=1)
        lut = -np.ones((s + 1, s + 1), dtype=np.int64)
        lut[i, j] = np.arange(i.size)
        ii, jj = np.meshgrid(np.arange(s), np.arange(s), indexing="ij")
        up = ii + jj < s
        down = ii + jj < s - 1
        a, b = ii[up], jj[up]
        c, d = ii[down], jj[down]
        sub = np.concatenate([np.stack([lut[a, b], lut[a + 1, b], lut[a, b + 1]], axis=1),
                              np.stack([lut[c + 1, d], lut[c + 1, d + 1], lut[c, d + 1]], axis=1)])
    npc = W.shape[0]
    X = np.einsum("pv,cvd->cpd", W, V).reshape(-1, 2)
    cells = (sub[None, :, :] + (np.arange(nc) * npc)[:, None, None]).reshape(-1, sub.shape[1])
    parent_in = np.repeat(np.arange(nc), sub.shape[0])
    # Merge the nodes that neighbouring cells share (same coordinates up to round-off).
    scale = float(np.max(np.ptp(X, axis=0))) or 1.0
    key = np.round((X - X.min(axis=0)) / scale * 2.0 ** 30).astype(np.int64)
    _, first, inv = np.unique(key, axis=0, return_index=True, return_inverse=True)
    X, cells = X[first], inv.ravel()[cells]
    el = basix.ufl.element("Lagrange", section.cell_type, 1, shape=(2,))
    msh = dmesh.create_mesh(MPI.COMM_SELF, cells.astype(np.int64), el, X)
    n = msh.topology.index_map(2).size_local
    parent = parent_in[np.asarray(msh.topology.original_cell_index[:n], dtype=np.int64)]
    return _PlaneMesh(msh, section.cell_type), parent


def _holes(beam: Beam, parent: npt.NDArray[np.int64]) -> list[Hole]:
    """Cells (of the plane mesh with these parent section cells) a segment leaves out."""
    out = []
    ends = np.asarray(beam.axial.ends)
    for k in range(len(beam.segments)):
        gone = ~np.isin(parent, beam.segment_cells(k))
        if gone.any():
            # the segment's range exactly on element ends (its y0, y1 may differ by round-off)
            el = beam.segment_elements(k)
            out.append(Hole(tuple(int(c) for c in np.flatnonzero(gone)), float(ends[el.min()]),
                            float(ends[el.max() + 1])))
    return out


def _right_handed(cells: npt.NDArray[np.int64], x: npt.NDArray[np.float64]) -> npt.NDArray[np.int64]:
    """Cells reordered where needed so that every cell has a positive Jacobian.

    A counter-clockwise section cell in the (x, z) plane extruded along +y is a
    left-handed cell in (x, y, z); dolfinx does not mind, but ParaView/VTK then see
    negative volumes (and inward face normals). Hexahedra (tensor order) swap their
    bottom and top faces, tetrahedra their first two vertices.
    """
    c = cells.copy()
    if c.shape[1] == 8:
        a, b = 4, 2  # third axis: vertex 4; second axis: vertex 2
        flip_perm = [4, 5, 6, 7, 0, 1, 2, 3]
    else:
        a, b = 3, 2
        flip_perm = [1, 0, 2, 3]
    v0 = x[c[:, 0]]
    det = np.einsum("ij,ij->i", np.cross(x[c[:, 1]] - v0, x[c[:, b]] - v0), x[c[:, a]] - v0)
    neg = det < 0
    c[neg] = c[neg][:, flip_perm]
    return c


def beam_output_mesh(beam: Beam, n_sub: int | None = None, degree: int | None = None,
                     comm: MPI.Comm = MPI.COMM_SELF, section_sub: int | None = None) -> BeamOutputMesh:
    """The extruded section mesh on which a beam's fields are written.

    Args:
        beam: the beam.
        n_sub: layers per axial element (default 2 x the axial degree: 2, 4, 6 for B2-B4).
        degree: geometry / field degree, 1 or 2 (default 2 if the kinematics are quadratic
            or higher, else 1).
        comm: communicator the mesh is distributed over (built on rank 0).
        section_sub: in-plane subdivisions of every section cell (default
            :func:`default_section_sub`: 1 for L4/L6/L9, 2 for L16 at degree 2, enough
            for the Taylor order on coarse sections).

    Returns:
        The mesh; cells of a segment's excluded section cells (holes) are left out over
        that segment's axial range.
    """
    import basix.ufl
    from dolfinx import fem
    from dolfinx import mesh as dmesh

    if not isinstance(beam, Beam):
        raise InputError(f"beam_output_mesh: expected a Beam, got {type(beam).__name__}.")
    if n_sub is None:
        n_sub = 2 * beam.axial.degree
    if int(n_sub) != n_sub or n_sub < 1:
        raise InputError(f"beam_output_mesh: n_sub = {n_sub!r}, expected a positive integer (layers per element).")
    if degree is None:
        degree = 2 if kinematics_degree(beam) >= 2 else 1
    if degree not in (1, 2):
        raise InputError(
            f"beam_output_mesh: degree = {degree!r}, expected 1 or 2 (XDMF holds at most second-order cells).")
    if section_sub is None:
        section_sub = default_section_sub(beam, degree)
    if int(section_sub) != section_sub or section_sub < 1:
        raise InputError(f"beam_output_mesh: section_sub = {section_sub!r}, expected a positive integer.")
    sec = beam.section
    if section_sub > 1:
        plane, parent = _subdivide_section(sec, int(section_sub))
    else:
        plane, parent = sec, np.arange(sec.num_cells)
    holes = _holes(beam, parent)
    ys = axial_layers(sec, np.asarray(beam.axial.ends), int(n_sub), None, holes)
    cell3 = "hexahedron" if sec.cell_type == "quadrilateral" else "tetrahedron"
    nodes_per_cell = {("hexahedron", 1): 8, ("hexahedron", 2): 27,
                      ("tetrahedron", 1): 4, ("tetrahedron", 2): 10}[cell3, degree]
    if comm.rank == 0:
        cells, x, plane_cell = extrude(plane, ys, holes)
        cells = _right_handed(cells, x)
        comp_in = sec.cell_component[parent[plane_cell]].astype(np.int32)
        if degree == 2:
            # Quadratic geometry from the P2 dof layout of the linear mesh: the P2 cell dofs are
            # in the element's dof order, which is the node order create_mesh expects.
            m1 = dmesh.create_mesh(MPI.COMM_SELF, cells, basix.ufl.element("Lagrange", cell3, 1, shape=(3,)), x)
            V2 = fem.functionspace(m1, ("Lagrange", 2))
            x = V2.tabulate_dof_coordinates()
            cells = np.asarray(V2.dofmap.list, dtype=np.int64)
            nloc1 = m1.topology.index_map(3).size_local
            comp_in = comp_in[np.asarray(m1.topology.original_cell_index[:nloc1], dtype=np.int64)]
    else:
        cells, x = np.empty((0, nodes_per_cell), dtype=np.int64), np.empty((0, 3))
        comp_in = np.empty(0, dtype=np.int32)
    coord_el = basix.ufl.element("Lagrange", cell3, degree, shape=(3,))
    msh = dmesh.create_mesh(comm, cells, coord_el, x)
    nloc = msh.topology.index_map(3).size_local
    orig = np.asarray(msh.topology.original_cell_index[:nloc], dtype=np.int64)
    # Input cells live on rank 0 only: broadcast their component ids to map original indices.
    comp_all = comm.bcast(comp_in if comm.rank == 0 else None, root=0)
    return BeamOutputMesh(beam, msh, int(degree), ys, comp_all[orig].astype(np.int32))


# --------------------------------------------------------------------- beam fields
def beam_fields(solution: BeamSolution, beam: Beam, points: npt.ArrayLike
                ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Displacement (n, 3), engineering strain (n, 6) and stress (n, 6) of one beam at points.

    The beam's own operators are used (so beams that share an axial range are not mixed
    up); the stress uses the material of the section cell found at each point, as
    :meth:`BeamSolution.stress` does.
    """
    P = np.atleast_2d(np.asarray(points, dtype=float))
    d = solution.beam_dofs(beam)
    u = (beam.point_operator(P) @ d).reshape(-1, 3)
    eps = (beam.strain_operator(P) @ d).reshape(-1, 6)
    sig = np.zeros_like(eps)
    comp = beam.section.cell_component[beam.section.locate(P[:, [0, 2]])]
    for ci, name in enumerate(beam.section.components):
        sel = comp == ci
        if sel.any():
            sig[sel] = eps[sel] @ beam.material_law(name).T
    return u, eps, sig


def _evaluation_points(V, beam: Beam) -> npt.NDArray[np.float64]:
    """Dof coordinates of V, snapped to the axial element ends and moved off hole faces.

    The beam evaluates a point on an axial element end in the element *after* it, so a
    node within round-off of an end is put exactly on it, and a node on an end whose next
    segment lacks its section cell (the bottom face of a hole) is evaluated 1e-9 L below,
    in the segment it belongs to (its one-sided limit, within 1e-9 relative).
    """
    e = np.asarray(beam.axial.ends, dtype=float)
    length = float(e[-1] - e[0])
    tol = 1e-10 * length
    X = V.tabulate_dof_coordinates().copy()
    k = np.clip(np.searchsorted(e, X[:, 1]), 1, e.size - 1)
    near = np.where(np.abs(X[:, 1] - e[k - 1]) < np.abs(X[:, 1] - e[k]), e[k - 1], e[k])
    snap = np.abs(X[:, 1] - near) <= tol
    X[snap, 1] = near[snap]
    for yk in e[1:-1]:  # a handful of element ends
        idx = np.flatnonzero(snap & (X[:, 1] == yk))
        if idx.size:
            cells = beam.segment_cells(beam.segment_at(float(yk)))
            miss = beam.section.locate(X[idx][:, [0, 2]], cells=cells) < 0
            X[idx[miss], 1] -= 1e-9 * length
    return X


def _beam_functions(solution: BeamSolution, out: BeamOutputMesh) -> list:
    """u, strain, stress (3x3) and von Mises as dolfinx Functions on the output mesh."""
    from dolfinx import fem

    msh, k, b = out.mesh, out.degree, out.beam
    V = fem.functionspace(msh, ("Lagrange", k, (3,)))
    T = fem.functionspace(msh, ("Lagrange", k, (3, 3)))
    S = fem.functionspace(msh, ("Lagrange", k))
    P = _evaluation_points(S, b)
    u, eps, sig = beam_fields(solution, b, P)
    # The blocked spaces share the scalar space's dof layout (same element, same mesh); check.
    for W in (V, T):
        if not np.array_equal(W.tabulate_dof_coordinates(), S.tabulate_dof_coordinates()):
            raise RuntimeError("output spaces do not share their dof layout (internal inconsistency)")
    fu, fe, fs, fv = (fem.Function(V, name="u"), fem.Function(T, name="strain"),
                      fem.Function(T, name="stress"), fem.Function(S, name="von_mises"))
    fu.x.array[:] = u.ravel()
    fe.x.array[:] = voigt_to_tensor(eps, engineering_shear=True).ravel()
    fs.x.array[:] = voigt_to_tensor(sig).ravel()
    fv.x.array[:] = von_mises(sig)
    return [fu, fe, fs, fv]


def _beam_dg_functions(solution: BeamSolution, out: BeamOutputMesh) -> list:
    """Strain, stress (3x3) and von Mises as discontinuous Lagrange Functions.

    Every DG dof belongs to one cell and is evaluated a relative 1e-9 towards that cell's
    centroid, so it carries that cell's own value: the jumps of the CUF strains across
    section cells, materials and axial element ends are kept.
    """
    from dolfinx import fem

    msh, k, b = out.mesh, out.degree, out.beam
    T = fem.functionspace(msh, ("DG", k, (3, 3)))
    S = fem.functionspace(msh, ("DG", k))
    X = S.tabulate_dof_coordinates()
    dm = np.asarray(S.dofmap.list)
    centroid = X[dm].mean(axis=1)  # (cells, 3): mean of the cell's nodes, inside the cell
    P = X.copy()
    P[dm] = X[dm] + 1e-9 * (centroid[:, None, :] - X[dm])
    if not np.array_equal(T.tabulate_dof_coordinates(), X):
        raise RuntimeError("output spaces do not share their dof layout (internal inconsistency)")
    _, eps, sig = beam_fields(solution, b, P)
    fe, fs, fv = (fem.Function(T, name="strain"), fem.Function(T, name="stress"),
                  fem.Function(S, name="von_mises"))
    fe.x.array[:] = voigt_to_tensor(eps, engineering_shear=True).ravel()
    fs.x.array[:] = voigt_to_tensor(sig).ravel()
    fv.x.array[:] = von_mises(sig)
    return [fe, fs, fv]


def _path(path, func: str, what: str = "path") -> Path:
    """``path`` as a Path; InputError for anything that is not a path."""
    if not isinstance(path, (str, os.PathLike)) or (isinstance(path, str) and not path.strip()):
        raise InputError(f"{func}: {what} = {path!r} ({type(path).__name__}); expected a path (str or "
                         "pathlib.Path).")
    return Path(path)


def _output_folder(folder, func: str, comm: MPI.Comm = MPI.COMM_SELF) -> Path:
    """The output folder, created (with its parents); InputError if it is a file or cannot be created."""
    folder = _path(folder, func, "folder")
    if folder.exists() and not folder.is_dir():
        raise InputError(f"{func}: folder {str(folder)!r} is a file, expected a folder; give a folder name "
                         "(it is created if missing).")
    if comm.rank == 0:
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise InputError(f"{func}: cannot create the folder {str(folder)!r} ({e.strerror or e}); give a "
                             "folder under a writable, existing location.") from None
    comm.barrier()
    return folder


def _xdmf_file(path, func: str) -> Path:
    """An output file path ending in .xdmf, its folder created; InputError otherwise."""
    p = _path(path, func)
    if p.suffix != ".xdmf":
        raise InputError(f"{func}: path {str(p)!r} must end in .xdmf.")
    if p.is_dir():
        raise InputError(f"{func}: path {str(p)!r} is a folder; give a file name ending in .xdmf.")
    _output_folder(p.parent, func)
    return p


def write_beam_xdmf(
    solution: BeamSolution,
    folder: str | os.PathLike,
    comm: MPI.Comm = MPI.COMM_SELF,
    n_sub: int | None = None,
    degree: int | None = None,
    formats: Sequence[str] = ("xdmf",),
    beams: Sequence[str] | None = None,
    section_sub: int | None = None,
) -> dict[str, list[Path]]:
    """Write every beam of a solved model as a 3D field file (one per beam) into ``folder``.

    Fields: ``u`` (vector), ``strain`` (3x3, tensorial shears), ``stress`` (3x3),
    ``von_mises`` (scalar), at the nodes of the extruded output mesh (see the module notes
    for the formats and the mesh).

    Args:
        solution: the solved beam model (for a coupled model, its ``beam_solution()``).
        folder: output folder (created); files are ``<beam name>.xdmf`` / ``.h5`` / ``.bp``.
        comm: communicator of the output mesh (the solution must exist on every rank).
        n_sub: layers per axial element (default 2 x the axial degree).
        degree: 1 or 2 (default: 2 where the kinematics are quadratic or higher).
        formats: any of "xdmf", "vtx" (the same fields in ADIOS2 VTX), "vtx-dg"
            (``<beam>_dg.bp``: strain, stress and von Mises in discontinuous Lagrange
            spaces, each cell with its own values, so the jumps between section cells,
            materials and axial elements show; XDMF cannot hold DG fields above degree 0).
        beams: names of the beams to write (default all).
        section_sub: in-plane subdivisions of each section cell (default: enough for the
            expansion, see :func:`default_section_sub`).

    Returns:
        {beam name: [written paths]}.
    """
    from dolfinx import io
    from dolfinx import mesh as dmesh

    if not isinstance(solution, BeamSolution):
        raise InputError(
            f"write_beam_xdmf: expected a BeamSolution, got {type(solution).__name__}"
            + ("; an unsolved model: pass its solve()" if hasattr(solution, "solve") else "")
            + " (for a coupled solution pass its beam_solution()).")
    fmts = (formats,) if isinstance(formats, str) else tuple(formats)
    bad = [f for f in fmts if f not in BEAM_FORMATS]
    if bad or not fmts:
        raise InputError(f"write_beam_xdmf: formats = {formats!r}; choose from {BEAM_FORMATS}.")
    if any(f.startswith("vtx") for f in fmts) and not io.has_adios2:
        raise InputError("write_beam_xdmf: this dolfinx was built without ADIOS2, so VTX is unavailable; "
                         "use formats=('xdmf',).")
    names = [b.name for b in solution.model.beams] if beams is None else \
        ([beams] if isinstance(beams, str) else list(beams))
    for name in names:  # unknown names before anything is written
        solution.model.beam(name)
    folder = _output_folder(folder, "write_beam_xdmf", comm)
    written: dict[str, list[Path]] = {}
    for name in names:
        b = solution.model.beam(name)
        out = beam_output_mesh(b, n_sub=n_sub, degree=degree, comm=comm, section_sub=section_sub)
        funcs = _beam_functions(solution, out)
        paths = []
        if "xdmf" in fmts:
            p = folder / f"{name}.xdmf"
            msh = out.mesh
            msh.name = "mesh"
            nloc = msh.topology.index_map(3).size_local
            tags = dmesh.meshtags(msh, 3, np.arange(nloc, dtype=np.int32), out.cell_component)
            tags.name = "component"
            with io.XDMFFile(comm, str(p), "w") as f:
                f.write_mesh(msh)
                f.write_meshtags(tags, msh.geometry)
                for fn in funcs:
                    f.write_function(fn, 0.0)
            paths += [p, p.with_suffix(".h5")]
        if "vtx" in fmts:
            p = folder / f"{name}.bp"
            with io.VTXWriter(comm, str(p), funcs, engine="BP4") as f:
                f.write(0.0)
            paths.append(p)
        if "vtx-dg" in fmts:
            p = folder / f"{name}_dg.bp"
            with io.VTXWriter(comm, str(p), _beam_dg_functions(solution, out), engine="BP4") as f:
                f.write(0.0)
            paths.append(p)
        written[name] = paths
    return written


def write_solid_xdmf(solution: SolidSolution, path: str | os.PathLike) -> Path:
    """Write a :class:`~dolfinx_pdcuf.solid.SolidSolution` (mesh + vertex displacement) to XDMF."""
    if not isinstance(solution, SolidSolution):
        raise InputError(f"write_solid_xdmf: expected a SolidSolution (SolidModel(...).solve()), got "
                         f"{type(solution).__name__}.")
    p = _xdmf_file(path, "write_solid_xdmf")
    solution.write_xdmf(str(p))
    return p


# --------------------------------------------------------------------- coupled results
def write_hybrid_xdmf(solution: HybridSolution, folder: str | os.PathLike, comm: MPI.Comm = MPI.COMM_SELF,
                      **beam_options) -> dict[str, list[Path]]:
    """Write a solved coupled model (a :class:`~dolfinx_pdcuf.coupling.hybrid.HybridSolution`) to a folder.

    Files: ``<beam>.xdmf`` per beam (:func:`write_beam_xdmf`), ``pd_<zone>.xdmf`` per PD
    block (:func:`pd_particle_fields`: displacement, strain energy density, nonlocal
    strain, zone id = block index, tied flag, the dilatation of a state-based zone, the damage
    ``1 - bonds / bonds of the uncut lattice``), ``cracks_<zone>.xdmf`` per zone with
    cracks (:func:`write_cracks_xdmf`) and ``interface_<k>.xdmf`` per tie (the
    multipliers as forces at the tied particles: the force each particle exerts on the
    beam, :meth:`HybridSolution.multipliers`).

    Args:
        solution: the coupled solution.
        folder: output folder (created).
        comm: communicator of the beam output meshes; the particle files are written by
            rank 0.
        beam_options: passed to :func:`write_beam_xdmf` (``n_sub``, ``degree``, ``formats``, ...).

    Returns:
        {file stem: [written paths]}.
    """
    from dolfinx_pdcuf.coupling.hybrid import HybridSolution

    if not isinstance(solution, HybridSolution):
        raise InputError(f"write_hybrid_xdmf: expected a HybridSolution (a solved HybridModel), got "
                         f"{type(solution).__name__}; for a BeamSolution use write_beam_xdmf, for a SceneSolution "
                         "write_scene.")
    model = solution.model
    folder = _output_folder(folder, "write_hybrid_xdmf", comm)
    written = write_beam_xdmf(solution.beam_solution(), folder, comm=comm, **beam_options)
    if comm.rank == 0:
        for bi, block in enumerate(model.blocks):
            tied = [solution.tied_particles(t) for t, r in enumerate(model.ties) if r.block == bi]
            tied_idx = np.concatenate(tied) if tied else np.zeros(0, dtype=np.int64)
            fields = pd_particle_fields(block, solution.pd_displacement(bi).ravel(), tied=tied_idx, zone=bi)
            fields.setdefault("damage", block.damage)
            stem = f"pd_{block.zone.name}"
            p = write_particles_xdmf(folder / f"{stem}.xdmf", block.x, fields, name=stem)
            written[stem] = [p, p.with_suffix(".h5")]
            if block.zone.cracks:
                stem = f"cracks_{block.zone.name}"
                p = write_cracks_xdmf(folder / f"{stem}.xdmf", block.zone.cracks, name=stem)
                written[stem] = [p, p.with_suffix(".h5")]
        for t, r in enumerate(model.ties):
            x = model.blocks[r.block].x[solution.tied_particles(t)]
            stem = f"interface_{t}"
            p = write_vectors(folder / f"{stem}.xdmf", x, solution.multipliers(t), name="force")
            written[stem] = [p, p.with_suffix(".h5")]
    return written


def write_scene(solution: SceneSolution, folder: str | os.PathLike, comm: MPI.Comm = MPI.COMM_SELF,
                **beam_options) -> dict[str, list[Path]]:
    """Write a whole solved scene (:class:`~dolfinx_pdcuf.scene.builder.SceneSolution`) to a folder.

    A coupled scene (``solution.hybrid`` set) goes through :func:`write_hybrid_xdmf` (beams,
    ``pd_<zone>`` particle clouds, ``interface_<k>`` multiplier forces), a pure-FE one through
    :func:`write_beam_xdmf` (one file per beam).

    Args:
        solution: the solved scene (``build(scene).solve()``).
        folder: output folder (created).
        comm: communicator of the beam output meshes.
        beam_options: passed to :func:`write_beam_xdmf` (``n_sub``, ``degree``, ``formats``, ...).

    Returns:
        {file stem: [written paths]}.
    """
    fe = getattr(solution, "fe", None)
    if not isinstance(fe, BeamSolution) or not hasattr(solution, "hybrid"):
        raise InputError(
            f"write_scene: expected a SceneSolution (build(scene).solve()), got {type(solution).__name__}; "
            "for a BeamSolution use write_beam_xdmf, for a HybridSolution write_hybrid_xdmf.")
    if solution.hybrid is None:
        return write_beam_xdmf(fe, folder, comm=comm, **beam_options)
    return write_hybrid_xdmf(solution.hybrid, folder, comm=comm, **beam_options)


def _attribute(name: str, a: npt.NDArray, n: int) -> tuple[npt.NDArray, str]:
    """Array in storable form and its XDMF AttributeType."""
    if a.dtype == bool:
        a = a.astype(np.int32)
    if a.shape[0] != n:
        raise InputError(f"particle field {name!r} has {a.shape[0]} rows, expected one per point ({n}).")
    if a.ndim == 3 and a.shape[1:] == (3, 3):
        a = a.reshape(n, 9)
    if a.ndim == 1:
        return a, "Scalar"
    if a.ndim == 2:
        kind = {1: "Scalar", 3: "Vector", 9: "Tensor"}.get(a.shape[1], "Matrix")
        return (a[:, 0] if a.shape[1] == 1 else a), kind
    raise InputError(f"particle field {name!r} has shape {a.shape}; expected (n,), (n, k) or (n, 3, 3).")


def _number_type(a: npt.NDArray) -> tuple[str, int]:
    if np.issubdtype(a.dtype, np.floating):
        return "Float", a.dtype.itemsize
    if np.issubdtype(a.dtype, np.unsignedinteger):
        return "UInt", a.dtype.itemsize
    if np.issubdtype(a.dtype, np.integer):
        return "Int", a.dtype.itemsize
    raise InputError(f"cannot store an array of dtype {a.dtype} in XDMF; use numbers or booleans.")


def _point_fields(f, h5name: str, group: str, fields: Mapping[str, npt.ArrayLike], n: int, who: str,
                  pad: str) -> list[str]:
    """Store per-point fields under ``group/`` of an open HDF5 file; their XDMF ``Attribute`` elements.

    Args:
        f: the open h5py file.
        h5name: the HDF5 file's name as the XDMF file refers to it.
        group: the HDF5 group of the fields (``fields``, ``frames/<k>``).
        fields: name -> array with one row per point (shapes: :func:`write_particles_xdmf`).
        n: number of points.
        who: the writer's name in error messages.
        pad: indentation of the ``Attribute`` elements.
    """
    attrs = []
    for key, val in fields.items():
        if "/" in key or not key:
            raise InputError(f"{who}: field name {key!r} must be non-empty without '/'.")
        a, kind = _attribute(key, np.asarray(val), n)
        f.create_dataset(f"{group}/{key}", data=a)
        nt, prec = _number_type(a)
        dims = " ".join(str(s) for s in a.shape)
        attrs.append(
            f'{pad}<Attribute Name="{key}" AttributeType="{kind}" Center="Node">\n'
            f'{pad}  <DataItem Dimensions="{dims}" NumberType="{nt}" Precision="{prec}" '
            f'Format="HDF">{h5name}:/{group}/{key}</DataItem>\n'
            f'{pad}</Attribute>\n')
    return attrs


def _polyvertex(h5name: str, n: int, pad: str) -> str:
    """XDMF ``Topology`` (one vertex per point) and ``Geometry`` of ``n`` points stored at /topology, /geometry."""
    return (
        f'{pad}<Topology TopologyType="Polyvertex" NumberOfElements="{n}" NodesPerElement="1">\n'
        f'{pad}  <DataItem Dimensions="{n} 1" NumberType="Int" Precision="8" Format="HDF">'
        f'{h5name}:/topology</DataItem>\n'
        f'{pad}</Topology>\n'
        f'{pad}<Geometry GeometryType="XYZ">\n'
        f'{pad}  <DataItem Dimensions="{n} 3" NumberType="Float" Precision="8" Format="HDF">'
        f'{h5name}:/geometry</DataItem>\n'
        f'{pad}</Geometry>\n')


def write_particles_xdmf(path: str | os.PathLike, x: npt.ArrayLike,
                         fields: Mapping[str, npt.ArrayLike] | None = None, name: str = "particles") -> Path:
    """Write points with per-point data as an XDMF point cloud (``Polyvertex``, HDF5 heavy data).

    Typical fields of a PD block: ``u`` (n, 3) displacement, ``energy_density`` (n,),
    ``dilatation`` (n,) (state-based zones), ``zone`` (n,) int id, ``tied`` (n,) bool flag.
    Shapes: (n,) scalar, (n, 3) vector,
    (n, 3, 3) or (n, 9) tensor (XDMF ``Tensor``, row-major), any other (n, k) as a plain
    k-component array (XDMF ``Matrix``; e.g. the package's 6-component Voigt vectors, which
    are written as they are: XDMF's ``Tensor6`` means another component order, so use
    :func:`voigt_to_tensor` for a tensor ParaView understands). Booleans are stored as 0/1
    int32.

    Args:
        path: the ``.xdmf`` file; the data go to the same name with ``.h5``.
        x: (n, 3) point coordinates.
        fields: name -> array with one row per point.
        name: grid name.

    Returns:
        The xdmf path.
    """
    try:
        import h5py
    except ImportError as e:  # an optional dependency (the "test" extra has it)
        raise ImportError("write_particles_xdmf needs h5py for the HDF5 heavy data: pip install h5py") from e

    X = np.asarray(x, dtype=np.float64)
    if X.ndim != 2 or X.shape[1] != 3 or not np.all(np.isfinite(X)):
        raise InputError(f"write_particles_xdmf: x must be finite with shape (n, 3), got shape {X.shape}.")
    n = X.shape[0]
    path = _xdmf_file(path, "write_particles_xdmf")
    h5 = path.with_suffix(".h5")
    with h5py.File(h5, "w") as f:
        f.create_dataset("geometry", data=X)
        f.create_dataset("topology", data=np.arange(n, dtype=np.int64).reshape(n, 1))
        attrs = _point_fields(f, h5.name, "fields", fields or {}, n, "write_particles_xdmf", " " * 6)
    xml = (
        '<?xml version="1.0"?>\n'
        '<Xdmf Version="3.0">\n'
        '  <Domain>\n'
        f'    <Grid Name="{name}" GridType="Uniform">\n'
        + _polyvertex(h5.name, n, " " * 6)
        + "".join(attrs)
        + '    </Grid>\n'
        '  </Domain>\n'
        '</Xdmf>\n')
    path.write_text(xml)
    return path


def write_cracks_xdmf(path: str | os.PathLike, cracks: Sequence[Crack], name: str = "cracks") -> Path:
    """Write crack surfaces (:mod:`dolfinx_pdcuf.peridynamics.cracks`) as XDMF triangles (HDF5 heavy data).

    One cell field ``crack`` (int32) numbers the cracks in the order given, so that ParaView
    can colour or threshold them; open it beside the particle file of the zone (whose
    ``damage`` field shows the cut bonds).

    Args:
        path: the ``.xdmf`` file; the data go to the same name with ``.h5``.
        cracks: the cracks (e.g. ``block.zone.cracks``).
        name: grid name.

    Returns:
        The xdmf path.
    """
    import h5py

    from dolfinx_pdcuf.peridynamics.cracks import crack_triangles

    cracks = tuple(cracks)
    if not cracks:
        raise InputError("write_cracks_xdmf: no cracks given.")
    tri = crack_triangles(cracks)
    ids = np.concatenate([np.full(np.asarray(c.triangles()).reshape(-1, 3, 3).shape[0], k, dtype=np.int32)
                          for k, c in enumerate(cracks)])
    nt = tri.shape[0]
    path = _xdmf_file(path, "write_cracks_xdmf")
    h5 = path.with_suffix(".h5")
    with h5py.File(h5, "w") as f:
        f.create_dataset("geometry", data=tri.reshape(-1, 3))
        f.create_dataset("topology", data=np.arange(3 * nt, dtype=np.int64).reshape(nt, 3))
        f.create_dataset("fields/crack", data=ids)
    xml = (
        '<?xml version="1.0"?>\n'
        '<Xdmf Version="3.0">\n'
        '  <Domain>\n'
        f'    <Grid Name="{name}" GridType="Uniform">\n'
        f'      <Topology TopologyType="Triangle" NumberOfElements="{nt}" NodesPerElement="3">\n'
        f'        <DataItem Dimensions="{nt} 3" NumberType="Int" Precision="8" Format="HDF">'
        f'{h5.name}:/topology</DataItem>\n'
        '      </Topology>\n'
        '      <Geometry GeometryType="XYZ">\n'
        f'        <DataItem Dimensions="{3 * nt} 3" NumberType="Float" Precision="8" Format="HDF">'
        f'{h5.name}:/geometry</DataItem>\n'
        '      </Geometry>\n'
        '      <Attribute Name="crack" AttributeType="Scalar" Center="Cell">\n'
        f'        <DataItem Dimensions="{nt}" NumberType="Int" Precision="4" Format="HDF">'
        f'{h5.name}:/fields/crack</DataItem>\n'
        '      </Attribute>\n'
        '    </Grid>\n'
        '  </Domain>\n'
        '</Xdmf>\n')
    path.write_text(xml)
    return path


def write_vectors(path: str | os.PathLike, points: npt.ArrayLike, vectors: npt.ArrayLike,
                  name: str = "force", fields: Mapping[str, npt.ArrayLike] | None = None) -> Path:
    """Write vectors on points (e.g. interface multipliers as forces on the tied particles).

    In ParaView: open the file, apply "Glyph" (Arrow, orientation and scale by ``name``).

    Args:
        path: the ``.xdmf`` file.
        points: (n, 3) application points.
        vectors: (n, 3) vectors.
        name: the vector field's name.
        fields: further per-point fields.
    """
    V = np.asarray(vectors, dtype=float)
    if V.ndim != 2 or V.shape[1] != 3:
        raise InputError(f"write_vectors: vectors must have shape (n, 3), got {V.shape}.")
    data = {name: V, "magnitude": np.linalg.norm(V, axis=1)}
    data.update(fields or {})
    return write_particles_xdmf(path, points, data, name=name)


def write_particles_series(path: str | os.PathLike, x: npt.ArrayLike,
                           frames: Sequence[Mapping[str, npt.ArrayLike]], times: Sequence[float],
                           name: str = "particles") -> Path:
    """Write a time series of per-point fields on fixed points (an XDMF temporal collection).

    One HDF5 file holds the points once and every frame's fields (``/frames/<k>/<field>``);
    ParaView shows the frames as time steps (e.g. the load steps of a crack growth, with the
    fields ``u`` and ``damage``). Field shapes as in :func:`write_particles_xdmf`.

    Args:
        path: the ``.xdmf`` file; the data go to the same name with ``.h5``.
        x: (n, 3) point coordinates.
        frames: one mapping name -> array (one row per point) per time step.
        times: the time value of every frame (e.g. the load step or the load factor).
        name: grid name.

    Returns:
        The xdmf path.
    """
    import h5py

    X = np.asarray(x, dtype=np.float64)
    if X.ndim != 2 or X.shape[1] != 3 or not np.all(np.isfinite(X)):
        raise InputError(f"write_particles_series: x must be finite with shape (n, 3), got shape {X.shape}.")
    t = np.asarray(times, dtype=np.float64).reshape(-1)
    if t.size != len(frames) or not np.all(np.isfinite(t)):
        raise InputError(f"write_particles_series: {len(frames)} frames and {t.size} times; give one finite time "
                         "per frame.")
    n = X.shape[0]
    path = _xdmf_file(path, "write_particles_series")
    h5 = path.with_suffix(".h5")
    grids = []
    with h5py.File(h5, "w") as f:
        f.create_dataset("geometry", data=X)
        f.create_dataset("topology", data=np.arange(n, dtype=np.int64).reshape(n, 1))
        for k, (tk, fields) in enumerate(zip(t, frames)):
            attrs = _point_fields(f, h5.name, f"frames/{k}", fields, n, "write_particles_series", " " * 8)
            grids.append(
                f'      <Grid Name="{name}_{k}" GridType="Uniform">\n'
                f'        <Time Value="{tk:.17g}"/>\n'
                + _polyvertex(h5.name, n, " " * 8)
                + "".join(attrs)
                + '      </Grid>\n')
    path.write_text(
        '<?xml version="1.0"?>\n<Xdmf Version="3.0">\n  <Domain>\n'
        f'    <Grid Name="{name}" GridType="Collection" CollectionType="Temporal">\n'
        + "".join(grids)
        + '    </Grid>\n  </Domain>\n</Xdmf>\n')
    return path
