"""Beam cross-sections: gmsh geometry in the (x, z) plane turned into a dolfinx mesh.

A :class:`CrossSection` is the 2D domain of a CUF beam (docs/method/cuf.md). It is meshed
once, by gmsh, into the cell type that the Lagrange expansion asks for (L3/L6 triangles,
L4/L9/L16 quadrilaterals) and converted to a serial dolfinx mesh on ``MPI.COMM_SELF``: the
section is small (hundreds to thousands of cells) and every rank of a distributed run
holds it whole, while the 3D operators built from it are what gets distributed.

Each cell carries two labels:

* its *component* (a named part of the section that owns a material: "web",
  "top_flange", "skin", ...), from the gmsh physical groups;
* its *footprints* (a bit mask, 0 for none; footprints may overlap, e.g. a load patch
  inside a PD footprint): the regions where PD zones will sit or loads act, which the mesh
  is made to conform to by a gmsh fragment, so that a beam segment can leave those cells
  out and the section becomes holed or disconnected there.

The gmsh x axis is the section's x, the gmsh y axis the section's z.
"""

from __future__ import annotations

import contextlib
import itertools
from collections.abc import Callable, Mapping, Sequence

import numpy as np
import numpy.typing as npt
from mpi4py import MPI

from dolfinx_pdcuf.cuf.shapes import Rect, Shape, _as_shapes
from dolfinx_pdcuf.errors import InputError
from dolfinx_pdcuf.materials import Material

#: Section element families of the Lagrange expansion: name -> (cell type, degree).
ELEMENT_FAMILIES: dict[str, tuple[str, int]] = {
    "L3": ("triangle", 1),
    "L6": ("triangle", 2),
    "L4": ("quadrilateral", 1),
    "L9": ("quadrilateral", 2),
    "L16": ("quadrilateral", 3),
}


def element_family(name: str) -> tuple[str, int]:
    """Return (cell type, degree) of a section element name, or raise a clear error."""
    try:
        return ELEMENT_FAMILIES[name]
    except KeyError:
        raise InputError(
            f"unknown section element {name!r}; expected one of {sorted(ELEMENT_FAMILIES)} "
            "(L3/L6 triangles of degree 1/2, L4/L9/L16 quadrilaterals of degree 1/2/3)."
        ) from None


class CrossSection:
    """A meshed beam cross-section with components (materials) and footprints.

    Build one with the class methods :meth:`rectangle`, :meth:`i_section`,
    :meth:`from_shapes` or, for any geometry, :meth:`from_gmsh`.

    Attributes:
        mesh: serial dolfinx mesh (gdim 2, coordinates (x, z)) on ``MPI.COMM_SELF``.
        element: section element name (L3, L6, L4, L9, L16).
        cell_type, degree: what ``element`` stands for.
        components: component names, in id order.
        materials: material of each component, by name.
        footprints: footprint names, in id order.
        cell_component: (ncells,) component id of each cell.
        cell_footprint: (ncells,) bit mask of the footprints holding each cell (bit f for
            footprint id f; 0 outside every footprint).
    """

    def __init__(
        self,
        mesh,
        cell_component: npt.NDArray[np.int32],
        cell_footprint: npt.NDArray[np.int32],
        components: Sequence[str],
        materials: Mapping[str, Material],
        footprints: Sequence[str],
        element: str,
        footprint_shapes: Mapping[str, list[Shape]] | None = None,
    ) -> None:
        self.mesh = mesh
        self.element = element
        self.cell_type, self.degree = element_family(element)
        self.components = tuple(components)
        self.materials = dict(materials)
        self.footprints = tuple(footprints)
        self.footprint_shapes = dict(footprint_shapes or {})
        self.cell_component = np.asarray(cell_component, dtype=np.int32)
        self.cell_footprint = np.asarray(cell_footprint, dtype=np.int64)
        missing = [c for c in self.components if c not in self.materials]
        if missing:
            raise InputError(
                f"CrossSection: components {missing} have no material; pass materials={{name: Material}} "
                f"for every component of {list(self.components)}."
            )
        self._tree = None
        self._centroid, self._size = self._bbox_stats()

    # ------------------------------------------------------------------ builders
    @classmethod
    def rectangle(
        cls,
        width: float,
        height: float,
        material: Material,
        element: str = "L9",
        n: tuple[int, int] | None = None,
        mesh_size: float | None = None,
        center: tuple[float, float] = (0.0, 0.0),
        footprints: Mapping[str, Shape | Sequence[Shape]] | None = None,
        name: str = "section",
    ) -> CrossSection:
        """Rectangular section [-w/2, w/2] x [-h/2, h/2] about ``center``.

        Args:
            width: extent along x.
            height: extent along z.
            material: the single component's material.
            element: section element family (L3, L6, L4, L9, L16).
            n: number of elements (nx, nz); alternative to ``mesh_size``.
            mesh_size: target element size; default one element per side.
            center: (x, z) of the section centre.
            footprints: named regions the mesh must conform to.
            name: component name.
        """
        if not (np.isfinite(width) and np.isfinite(height) and width > 0 and height > 0):
            raise InputError(f"rectangle: width={width}, height={height} must be positive.")
        cx, cz = center
        r = Rect(cx - width / 2, cx + width / 2, cz - height / 2, cz + height / 2)
        if n is not None:
            if mesh_size is not None:
                raise InputError("rectangle: give either n=(nx, nz) or mesh_size, not both.")
            nx, nz = n
            if int(nx) != nx or int(nz) != nz or nx < 1 or nz < 1:
                raise InputError(f"rectangle: n={n} must be two positive integers.")
            divisions = (int(nx), int(nz))
            return cls.from_shapes({name: r}, {name: material}, element=element,
                                   divisions=divisions, footprints=footprints)
        return cls.from_shapes({name: r}, {name: material}, element=element,
                               mesh_size=mesh_size, footprints=footprints)

    @classmethod
    def i_section(
        cls,
        height: float,
        flange_width: float,
        web_thickness: float,
        flange_thickness: float,
        material: Material | Mapping[str, Material],
        element: str = "L9",
        mesh_size: float | None = None,
        footprints: Mapping[str, Shape | Sequence[Shape]] | None = None,
    ) -> CrossSection:
        """Doubly symmetric I-section centred at the origin, web along z.

        Components "web", "top_flange", "bottom_flange" (scene S2 is
        ``i_section(100, 80, 10, 10, ...)``).
        """
        for key, val in dict(height=height, flange_width=flange_width, web_thickness=web_thickness,
                             flange_thickness=flange_thickness).items():
            if not (np.isfinite(val) and val > 0):
                raise InputError(f"i_section: {key}={val} must be positive.")
        if 2 * flange_thickness >= height or web_thickness >= flange_width:
            raise InputError(
                f"i_section: flanges ({flange_thickness} thick) must leave a web (height {height}) and the "
                f"web ({web_thickness}) must be narrower than the flanges ({flange_width})."
            )
        h2, b2, t2 = height / 2, flange_width / 2, web_thickness / 2
        zf = h2 - flange_thickness
        shapes = {
            "web": Rect(-t2, t2, -zf, zf),
            "top_flange": Rect(-b2, b2, zf, h2),
            "bottom_flange": Rect(-b2, b2, -h2, -zf),
        }
        mats = material if isinstance(material, Mapping) else {k: material for k in shapes}
        return cls.from_shapes(shapes, mats, element=element, mesh_size=mesh_size, footprints=footprints)

    @classmethod
    def from_shapes(
        cls,
        components: Mapping[str, Shape | Sequence[Shape]],
        materials: Mapping[str, Material],
        element: str = "L9",
        mesh_size: float | None = None,
        footprints: Mapping[str, Shape | Sequence[Shape]] | None = None,
        divisions: tuple[int, int] | None = None,
    ) -> CrossSection:
        """Section made of named components, each a union of rectangles/polygons.

        Components that touch share nodes (a conforming mesh), as the component-wise
        models of reinforced sections need. When every shape is an axis-aligned
        rectangle, the section is cut into a grid of rectangles along all edges
        (of components and footprints) and meshed structured, so quadrilateral meshes are
        all-quad and regular; otherwise gmsh fragments the shapes and meshes them
        unstructured (quads by recombination).

        Args:
            components: component name -> shape(s).
            materials: component name -> material.
            element: section element family (L3, L6, L4, L9, L16).
            mesh_size: target element size (default: one element across each grid cell).
            footprints: footprint name -> shape(s) the mesh must conform to.
            divisions: (nx, nz) for a single-rectangle section (used by :meth:`rectangle`).
        """
        element_family(element)
        comp = {name: _as_shapes(s, f"component {name!r}") for name, s in components.items()}
        if not comp:
            raise InputError("from_shapes: no components given.")
        fps = {name: _as_shapes(s, f"footprint {name!r}") for name, s in (footprints or {}).items()}
        _check_footprint_count(fps)
        if mesh_size is not None and not (np.isfinite(mesh_size) and mesh_size > 0):
            raise InputError(f"mesh_size={mesh_size} must be a positive number.")
        all_rect = all(isinstance(s, Rect) for ss in itertools.chain(comp.values(), fps.values()) for s in ss)
        if all_rect:
            return _rect_grid_section(comp, materials, element, mesh_size, fps, divisions)

        def build(model) -> dict[str, list[int]]:
            groups: dict[str, list[int]] = {}
            for name, shapes in comp.items():
                groups[name] = [_occ_shape(model, s) for s in shapes]
            model.occ.synchronize()
            return groups

        return cls.from_gmsh(build, materials, element=element, mesh_size=mesh_size, footprints=fps)

    @classmethod
    def from_gmsh(
        cls,
        build: Callable[[object], Mapping[str, Sequence[int]] | None],
        materials: Mapping[str, Material],
        element: str = "L9",
        mesh_size: float | None = None,
        footprints: Mapping[str, Shape | Sequence[Shape]] | None = None,
        comm: MPI.Comm = MPI.COMM_SELF,
    ) -> CrossSection:
        """Section from any gmsh geometry the user builds (OpenCASCADE kernel).

        Args:
            build: called with ``gmsh.model`` (a fresh, current model); it adds 2D OCC
                surfaces in the plane (gmsh x = section x, gmsh y = section z) and either
                returns ``{component name: [surface tags]}`` or creates 2D physical groups
                whose names are the component names.
            materials: component name -> material.
            element: section element family (L3, L6, L4, L9, L16).
            mesh_size: target element size (default: 1/10 of the section size).
            footprints: footprint name -> shape(s) the mesh must conform to (fragmented in).
            comm: must be a serial communicator: the section is a serial object.

        Returns:
            The meshed section.
        """
        import gmsh

        if comm.size != 1:
            raise InputError("CrossSection meshes are serial: pass comm=MPI.COMM_SELF.")
        cell_type, degree = element_family(element)
        fps = {name: _as_shapes(s, f"footprint {name!r}") for name, s in (footprints or {}).items()}
        _check_footprint_count(fps)
        with _gmsh_model("dolfinx_pdcuf_section"):
            groups = build(gmsh.model)
            gmsh.model.occ.synchronize()
            if not groups:
                groups = {}
                for dim, ptag in gmsh.model.getPhysicalGroups(2):
                    groups[gmsh.model.getPhysicalName(dim, ptag)] = list(
                        gmsh.model.getEntitiesForPhysicalGroup(dim, ptag))
                gmsh.model.removePhysicalGroups()
            if not groups:
                raise InputError(
                    "from_gmsh: the build function made no components: return {name: [surface tags]} "
                    "or add 2D physical groups named for the components.")
            names = list(groups)
            fp_names = list(fps)
            fp_tags = [[_occ_shape(gmsh.model, s) for s in fps[n]] for n in fp_names]
            objects = [(2, t) for n in names for t in groups[n]]
            tools = [(2, t) for tags in fp_tags for t in tags]
            # Fragment everything so touching components share nodes and footprints conform.
            out, out_map = gmsh.model.occ.fragment(objects, tools) if (tools or len(objects) > 1) \
                else (objects, [[o] for o in objects])
            gmsh.model.occ.synchronize()
            comp_of: dict[int, int] = {}
            fp_of: dict[int, int] = {}
            k = 0
            for ci, n in enumerate(names):
                for _ in groups[n]:
                    for d, t in out_map[k]:
                        if t in comp_of and comp_of[t] != ci:
                            raise InputError(
                                f"from_gmsh: components {names[comp_of[t]]!r} and {n!r} overlap; "
                                "components must not overlap (they may touch).")
                        comp_of[t] = ci
                    k += 1
            for fi, tags in enumerate(fp_tags):
                for _ in tags:
                    for d, t in out_map[k]:
                        fp_of[t] = fp_of.get(t, 0) | (1 << fi)
                    k += 1
            # Footprint pieces outside every component are not part of the section.
            stray = [(2, t) for _, t in out if t not in comp_of]
            if stray:
                gmsh.model.occ.remove(stray, recursive=True)
                gmsh.model.occ.synchronize()
            _add_encoded_groups(gmsh.model, comp_of, fp_of)
            size = mesh_size
            if size is None:
                xmin, ymin, _, xmax, ymax, _ = gmsh.model.getBoundingBox(-1, -1)
                size = max(xmax - xmin, ymax - ymin) / 10.0
            gmsh.option.setNumber("Mesh.MeshSizeMax", size)
            gmsh.option.setNumber("Mesh.MeshSizeMin", 0.0)
            if cell_type == "quadrilateral":
                gmsh.option.setNumber("Mesh.RecombineAll", 1)
                gmsh.option.setNumber("Mesh.Algorithm", 8)
                gmsh.option.setNumber("Mesh.RecombinationAlgorithm", 2)
                # Subdivision guarantees an all-quad mesh where recombination leaves triangles.
                gmsh.option.setNumber("Mesh.SubdivisionAlgorithm", 1)
            gmsh.model.mesh.generate(2)
            section = _to_section(gmsh.model, names, materials, fp_names, element, fps)
        return section

    # ------------------------------------------------------------------ queries
    @property
    def num_cells(self) -> int:
        """Number of section cells."""
        return int(self.cell_component.size)

    def component_id(self, name: str) -> int:
        """Index of component ``name`` in :attr:`components` (InputError if absent)."""
        try:
            return self.components.index(name)
        except ValueError:
            raise InputError(f"no component {name!r} in this section; it has {list(self.components)}.") from None

    def footprint_id(self, name: str) -> int:
        """Index of footprint ``name`` in :attr:`footprints` (InputError if absent)."""
        try:
            return self.footprints.index(name)
        except ValueError:
            raise InputError(f"no footprint {name!r} in this section; it has {list(self.footprints)}.") from None

    def cells(
        self,
        components: Sequence[str] | None = None,
        exclude_footprints: Sequence[str] | bool = (),
    ) -> npt.NDArray[np.int32]:
        """Cell indices of the given components, leaving out the given footprints.

        Args:
            components: component names (default all).
            exclude_footprints: footprint names to leave out, or True for all of them.
        """
        mask = np.ones(self.num_cells, dtype=bool)
        if components is not None:
            ids = [self.component_id(c) for c in components]
            mask &= np.isin(self.cell_component, ids)
        if exclude_footprints is True:
            mask &= self.cell_footprint == 0
        elif exclude_footprints:
            bits = sum(1 << self.footprint_id(f) for f in set(exclude_footprints))
            mask &= (self.cell_footprint & bits) == 0
        return np.flatnonzero(mask).astype(np.int32)

    def area(self, cells: npt.NDArray[np.int32] | None = None) -> float:
        """Area of the section (or of a subset of its cells)."""
        a = self.cell_areas()
        return float(a.sum() if cells is None else a[cells].sum())

    def cell_areas(self) -> npt.NDArray[np.float64]:
        """Area of each cell (straight-sided cells: shoelace of its vertices)."""
        v = self.cell_vertices()
        x, z = v[..., 0], v[..., 1]
        return 0.5 * np.abs(np.sum(x * np.roll(z, -1, axis=1) - np.roll(x, -1, axis=1) * z, axis=1))

    def cell_vertices(self) -> npt.NDArray[np.float64]:
        """(ncells, nv, 2) vertex coordinates in counter-clockwise boundary order."""
        g = self.mesh.geometry
        dm = g.dofmaps[0]
        x = g.x[:, :2]
        if self.cell_type == "quadrilateral":
            # dolfinx quadrilateral vertex order is tensor-product (0,1,3,2 around the boundary).
            dm = dm[:, [0, 1, 3, 2]]
        else:
            dm = dm[:, :3]
        return x[dm]

    @property
    def centroid(self) -> npt.NDArray[np.float64]:
        """Centre of the section's bounding box (x, z)."""
        return self._centroid

    @property
    def size(self) -> float:
        """Half of the larger bounding-box side: the length used to scale Taylor terms."""
        return self._size

    def bounding_box(self) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """Lower and upper corners (x, z) of the section mesh's bounding box."""
        x = self.mesh.geometry.x[:, :2]
        return x.min(axis=0), x.max(axis=0)

    def _bbox_stats(self) -> tuple[npt.NDArray[np.float64], float]:
        lo, hi = self.bounding_box()
        return 0.5 * (lo + hi), 0.5 * float(np.max(hi - lo))

    def locate(self, xz: npt.ArrayLike, cells: npt.NDArray[np.int32] | None = None,
               tol: float = 1e-9) -> npt.NDArray[np.int32]:
        """Cell containing each point, -1 where none does.

        Args:
            xz: (n, 2) points of the section plane.
            cells: restrict the search to these cells (e.g. a holed segment).
            tol: relative tolerance (times the section size) for points on the boundary.
        """
        from dolfinx import geometry

        p = np.atleast_2d(np.asarray(xz, dtype=np.float64))
        if p.shape[1] != 2:
            raise InputError(f"locate: points must have shape (n, 2) (x, z), got {p.shape}.")
        if not np.all(np.isfinite(p)):
            raise InputError("locate: points contain NaN or infinite coordinates.")
        if self._tree is None:
            self._tree = geometry.bb_tree(self.mesh, 2, padding=tol * self.size)
        p3 = np.zeros((p.shape[0], 3))
        p3[:, :2] = p
        cand = geometry.compute_collisions_points(self._tree, p3)
        offs, links = cand.offsets, cand.array
        owner = np.repeat(np.arange(p.shape[0]), np.diff(offs))
        inside = _points_in_cells(self.cell_vertices()[links], p[owner], tol * self.size)
        if cells is not None:
            allowed = np.zeros(self.num_cells, dtype=bool)
            allowed[cells] = True
            inside &= allowed[links]
        result = np.full(p.shape[0], -1, dtype=np.int32)
        # First hit per point, vectorised: reverse assignment keeps the smallest index.
        hit = np.flatnonzero(inside)[::-1]
        result[owner[hit]] = links[hit]
        return result

    def __repr__(self) -> str:
        return (f"CrossSection(element={self.element}, cells={self.num_cells}, "
                f"components={list(self.components)}, footprints={list(self.footprints)})")


def _points_in_cells(verts: npt.NDArray[np.float64], p: npt.NDArray[np.float64], tol: float) -> npt.NDArray[np.bool_]:
    """Point-in-convex-polygon test, vectorised: verts (n, nv, 2) CCW or CW, p (n, 2)."""
    e = np.roll(verts, -1, axis=1) - verts
    r = p[:, None, :] - verts
    cross = e[..., 0] * r[..., 1] - e[..., 1] * r[..., 0]
    elen = np.linalg.norm(e, axis=2)
    d = cross / np.maximum(elen, 1e-300)
    return np.all(d >= -tol, axis=1) | np.all(d <= tol, axis=1)


@contextlib.contextmanager
def _gmsh_model(name: str):
    """A fresh, current gmsh model (gmsh initialised if needed), removed afterwards."""
    import gmsh

    started = not gmsh.isInitialized()
    if started:
        gmsh.initialize(interruptible=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add(name)
        yield gmsh.model
    finally:
        gmsh.model.remove()
        if started:
            gmsh.finalize()


def _check_footprint_count(fps: Mapping[str, object]) -> None:
    if len(fps) > MAX_FOOTPRINTS:
        raise InputError(f"a section takes at most {MAX_FOOTPRINTS} footprints, got {len(fps)}; merge some.")


def _occ_shape(model, s: Shape) -> int:
    if isinstance(s, Rect):
        return model.occ.addRectangle(s.x0, s.z0, 0.0, s.x1 - s.x0, s.z1 - s.z0)
    v = s.vertices()
    pts = [model.occ.addPoint(x, z, 0.0) for x, z in v]
    lines = [model.occ.addLine(pts[i], pts[(i + 1) % len(pts)]) for i in range(len(pts))]
    loop = model.occ.addCurveLoop(lines)
    return model.occ.addPlaneSurface([loop])


MAX_FOOTPRINTS = 20  # the footprint bit mask goes into a gmsh physical tag (int32)


def _encode(comp: int, fp_mask: int) -> int:
    """Physical tag of a (component, footprint mask) pair; decoded in :func:`_to_section`."""
    return 1 + comp + 1000 * fp_mask


def _add_encoded_groups(model, comp_of: Mapping[int, int], fp_of: Mapping[int, int]) -> None:
    by_tag: dict[int, list[int]] = {}
    for t, c in comp_of.items():
        by_tag.setdefault(_encode(c, fp_of.get(t, 0)), []).append(t)
    for ptag, tags in by_tag.items():
        model.addPhysicalGroup(2, tags, tag=ptag)


def _to_section(model, names, materials, fp_names, element, fp_shapes) -> CrossSection:
    from dolfinx.io import gmsh as gmshio

    data = gmshio.model_to_mesh(model, MPI.COMM_SELF, 0, gdim=2)
    msh = data.mesh
    ncells = msh.topology.index_map(2).size_local
    tags = np.zeros(ncells, dtype=np.int32)
    tags[data.cell_tags.indices] = data.cell_tags.values
    if np.any(tags == 0):
        raise InputError("section mesh has cells outside every component (internal error in tagging).")
    comp = (tags - 1) % 1000
    fp = (tags - 1) // 1000
    cell_type = element_family(element)[0]
    got = msh.topology.cell_name()
    if got != cell_type:
        raise InputError(
            f"section element {element} needs {cell_type} cells but gmsh produced {got} cells; "
            "for quadrilaterals the geometry must be recombinable (use from_shapes or set a mesh size).")
    return CrossSection(msh, comp, fp, names, materials, fp_names, element, fp_shapes)


def _rect_grid_section(comp, materials, element, mesh_size, fps, divisions) -> CrossSection:
    """Structured section from axis-aligned rectangles (see :meth:`CrossSection.from_shapes`)."""
    import gmsh

    cell_type, _ = element_family(element)
    rects = [(ci, r) for ci, (n, rs) in enumerate(comp.items()) for r in rs]
    frects = [(fi, r) for fi, (n, rs) in enumerate(fps.items()) for r in rs]
    allr = [r for _, r in rects] + [r for _, r in frects]
    scale = max(max(r.x1 for r in allr) - min(r.x0 for r in allr), max(r.z1 for r in allr) - min(r.z0 for r in allr))
    snap = 1e-9 * scale

    def breaks(vals):
        v = np.unique(np.asarray(vals))
        keep = np.concatenate([[True], np.diff(v) > snap])
        return v[keep]

    xs = breaks([c for r in allr for c in (r.x0, r.x1)])
    zs = breaks([c for r in allr for c in (r.z0, r.z1)])
    xm, zm = 0.5 * (xs[:-1] + xs[1:]), 0.5 * (zs[:-1] + zs[1:])
    owner = np.full((xm.size, zm.size), -1)
    fp_owner = np.zeros((xm.size, zm.size), dtype=np.int64)
    X, Z = np.meshgrid(xm, zm, indexing="ij")
    pts = np.column_stack([X.ravel(), Z.ravel()])
    names = list(comp)
    for ci, r in rects:
        inside = r.contains(pts).reshape(owner.shape)
        clash = inside & (owner >= 0) & (owner != ci)
        if clash.any():
            other = names[int(owner[clash][0])]
            raise InputError(f"from_shapes: components {other!r} and {names[ci]!r} overlap; they may only touch.")
        owner[inside] = ci
    for fi, r in frects:
        fp_owner[r.contains(pts).reshape(owner.shape)] |= 1 << fi
    if divisions is not None:
        if xs.size != 2 or zs.size != 2:
            raise InputError("divisions=(nx, nz) applies to a single rectangle without footprints; use mesh_size.")
        nx_cols, nz_rows = [divisions[0]], [divisions[1]]
    elif mesh_size is None:
        nx_cols, nz_rows = [1] * xm.size, [1] * zm.size
    else:
        nx_cols = [max(1, int(np.ceil((xs[i + 1] - xs[i]) / mesh_size - 1e-9))) for i in range(xm.size)]
        nz_rows = [max(1, int(np.ceil((zs[j + 1] - zs[j]) / mesh_size - 1e-9))) for j in range(zm.size)]

    with _gmsh_model("dolfinx_pdcuf_rect_section"):
        geo = gmsh.model.geo
        pt = {}
        for i, j in itertools.product(range(xs.size), range(zs.size)):
            pt[i, j] = geo.addPoint(xs[i], zs[j], 0.0)
        hline, vline = {}, {}
        comp_of, fp_of = {}, {}

        def line(a, b, key, store):
            if key not in store:
                store[key] = geo.addLine(pt[a], pt[b])
            return store[key]

        for i, j in zip(*np.nonzero(owner >= 0)):
            bottom = line((i, j), (i + 1, j), (i, j), hline)
            right = line((i + 1, j), (i + 1, j + 1), (i + 1, j), vline)
            top = line((i, j + 1), (i + 1, j + 1), (i, j + 1), hline)
            left = line((i, j), (i, j + 1), (i, j), vline)
            loop = geo.addCurveLoop([bottom, right, -top, -left])
            s = geo.addPlaneSurface([loop])
            comp_of[s] = int(owner[i, j])
            if fp_owner[i, j]:
                fp_of[s] = int(fp_owner[i, j])
        geo.synchronize()
        for (i, j), tag in hline.items():
            gmsh.model.mesh.setTransfiniteCurve(tag, nx_cols[i] + 1)
        for (i, j), tag in vline.items():
            gmsh.model.mesh.setTransfiniteCurve(tag, nz_rows[j] + 1)
        for s in comp_of:
            gmsh.model.mesh.setTransfiniteSurface(s)
            if cell_type == "quadrilateral":
                gmsh.model.mesh.setRecombine(2, s)
        _add_encoded_groups(gmsh.model, comp_of, fp_of)
        gmsh.model.mesh.generate(2)
        section = _to_section(gmsh.model, names, materials, list(fps), element, fps)
    return section
