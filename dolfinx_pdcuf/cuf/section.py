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
import os
from collections.abc import Callable, Mapping, Sequence

import numpy as np
import numpy.typing as npt
from mpi4py import MPI

from dolfinx_pdcuf.cuf.shapes import Rect, Shape, _as_shapes
from dolfinx_pdcuf.errors import InputError
from dolfinx_pdcuf.materials import Material, real_number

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
    :meth:`from_shapes` or, for any geometry, :meth:`from_gmsh` (a gmsh model built in Python)
    or :meth:`from_file` (a ``.geo``, ``.msh``, STEP or BREP file).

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
        width, height = real_number(width, "rectangle: width"), real_number(height, "rectangle: height")
        if not (width > 0 and height > 0):
            raise InputError(f"rectangle: width={width}, height={height} must be positive.")
        _check_material(material, "rectangle: material")
        if np.shape(center) != (2,):
            raise InputError(f"rectangle: center={center!r} must be an (x, z) pair.")
        cx, cz = (real_number(c, f"rectangle: center[{i}]") for i, c in enumerate(center))
        r = Rect(cx - width / 2, cx + width / 2, cz - height / 2, cz + height / 2)
        if n is not None:
            if mesh_size is not None:
                raise InputError("rectangle: give either n=(nx, nz) or mesh_size, not both.")
            if np.shape(n) != (2,) or isinstance(n, str):
                raise InputError(f"rectangle: n={n!r} must be a pair (nx, nz) of element counts, e.g. n=({n!r}, "
                                 f"{n!r}) for as many elements along x and z.")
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
        height, flange_width, web_thickness, flange_thickness = (
            real_number(v, f"i_section: {k}") for k, v in dict(
                height=height, flange_width=flange_width, web_thickness=web_thickness,
                flange_thickness=flange_thickness).items())
        for key, val in dict(height=height, flange_width=flange_width, web_thickness=web_thickness,
                             flange_thickness=flange_thickness).items():
            if not val > 0:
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
        _check_materials(materials, "from_shapes")
        mesh_size = _check_mesh_size(mesh_size)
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
        element_family(element)
        fps = {name: _as_shapes(s, f"footprint {name!r}") for name, s in (footprints or {}).items()}
        _check_footprint_count(fps)
        _check_materials(materials, "from_gmsh")
        size = _check_mesh_size(mesh_size)
        with _gmsh_model("dolfinx_pdcuf_section"):
            groups = build(gmsh.model)
            gmsh.model.occ.synchronize()
            groups = _component_groups(gmsh.model, groups, "from_gmsh", "the build function")
            section = _mesh_model(gmsh.model, groups, materials, element, size, fps, "from_gmsh")
        return section

    @classmethod
    def from_file(
        cls,
        path: str | os.PathLike,
        components: str | Sequence[str] | None = None,
        materials: Mapping[str, Material] | Material | None = None,
        element: str = "L9",
        mesh_size: float | None = None,
    ) -> CrossSection:
        """Section from a gmsh ``.geo``, ``.msh``, STEP (``.step``/``.stp``) or BREP (``.brep``) file.

        The file's surfaces must lie in a plane z = const (gmsh x = section x, gmsh y = section
        z). ``.geo``, STEP and BREP geometries are meshed here (STEP/BREP surfaces are
        fragmented so that touching components share nodes; a ``.geo`` must be conforming
        itself); a ``.msh`` file is used as meshed, so its cells must be of the element's cell
        type (triangles for L3/L6, quadrilaterals for L4/L9/L16).

        Args:
            path: the file.
            components: None: one component per 2D physical group (named by the group), or a
                single component "section" when the file has none; a string: all surfaces as
                one component of that name; a list of names: those physical groups only.
            materials: component name -> material, or one material for every component.
            element: section element family (L3, L6, L4, L9, L16).
            mesh_size: target element size (default: 1/10 of the section size); not for ``.msh``.

        Returns:
            The meshed section.

        Raises:
            InputError: unknown suffix, missing file, an empty model, 3D bodies, surfaces not in
                a plane z = const, physical groups that are not in the file, missing materials, a
                mesh that is not conforming.
        """
        import gmsh

        fname = os.fspath(path)
        suffix = os.path.splitext(fname)[1].lower()
        if suffix not in _FILE_SUFFIXES:
            raise InputError(f"from_file: {fname!r} has suffix {suffix!r}; expected one of "
                             f"{', '.join(_FILE_SUFFIXES)} (gmsh geometry, gmsh mesh, STEP or BREP).")
        if not os.path.isfile(fname):
            raise InputError(f"from_file: no file {fname!r}; check the path.")
        if suffix == ".msh" and mesh_size is not None:
            raise InputError(f"from_file: {fname!r} is already meshed, so mesh_size={mesh_size!r} cannot apply; "
                             "omit mesh_size, or give the geometry (.geo/.step/.brep) to mesh it at that size.")
        cell_type, _ = element_family(element)
        if materials is not None and not isinstance(materials, Mapping):
            _check_material(materials, "from_file: materials")
        size = _check_mesh_size(mesh_size)
        with _gmsh_model("dolfinx_pdcuf_section_file"):
            try:
                if suffix in (".step", ".stp", ".brep"):
                    gmsh.model.occ.importShapes(fname)
                    gmsh.model.occ.synchronize()
                else:
                    gmsh.merge(fname)
            except Exception as exc:
                raise InputError(f"from_file: gmsh could not read {fname!r}: {exc}; check that the file is a "
                                 f"valid {suffix} file.") from None
            who = f"from_file({os.path.basename(fname)!r})"
            if components is None or isinstance(components, str):
                groups = _component_groups(gmsh.model, None, who, "the file", default=components or "section",
                                           single=isinstance(components, str))
            else:
                wanted = list(components)
                found = _component_groups(gmsh.model, None, who, "the file", default=None)
                missing = [c for c in wanted if c not in found]
                if missing:
                    raise InputError(f"{who}: physical groups {missing} are not in the file; it has 2D physical "
                                     f"groups {sorted(found)}. Pass components=None for all of them.")
                groups = {c: found[c] for c in wanted}
            mats = materials if isinstance(materials, Mapping) else {c: materials for c in groups}
            if materials is None:
                raise InputError(f"{who}: no materials given; pass materials={{name: Material}} for the components "
                                 f"{list(groups)} (or one Material for all).")
            _check_materials(mats, who)
            meshed = suffix == ".msh"
            if meshed:
                types = gmsh.model.mesh.getElementTypes(2)
                if len(types) == 0:
                    raise InputError(f"{who}: the .msh file holds no 2D elements; mesh the surfaces (gmsh -2).")
                names = {gmsh.model.mesh.getElementProperties(t)[0].split()[0].lower() for t in types}
                want = "triangle" if cell_type == "triangle" else "quadrilateral"
                if names != {want}:
                    raise InputError(f"{who}: the mesh has {sorted(names)} cells but element={element!r} needs "
                                     f"{want} cells; choose element {'L3/L6' if 'triangle' in names else 'L4/L9/L16'} "
                                     "or remesh the geometry.")
            section = _mesh_model(gmsh.model, groups, mats, element, size, {}, who,
                                  fragment=suffix in (".step", ".stp", ".brep"), generate=not meshed)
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

    def properties(self, component: str | Sequence[str] | None = None, degree: int = 2,
                   reference_modulus: float | None = None, poisson: bool = True):
        """Classical section properties (area, moments, J, shear centre, I_w, shear areas).

        A thin wrapper of :func:`dolfinx_pdcuf.cuf.properties.section_properties`, which
        documents the arguments and the formulas; returns its ``SectionProperties``.
        """
        from dolfinx_pdcuf.cuf.properties import section_properties

        return section_properties(self, component=component, degree=degree,
                                  reference_modulus=reference_modulus, poisson=poisson)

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

#: Largest section mesh built (estimated before meshing). A million cells take minutes in gmsh
#: and gigabytes in the section integrals; a beam section rarely needs more than a few thousand.
MAX_SECTION_CELLS = 1_000_000

_FILE_SUFFIXES = (".geo", ".msh", ".step", ".stp", ".brep")


def _check_material(m: object, what: str) -> None:
    C = getattr(m, "C", None)
    shape = np.shape(C) if C is not None else None
    if shape != (6, 6):
        raise InputError(f"{what} = {m!r} ({type(m).__name__}) is not a material: expected an object with a "
                         "6x6 stiffness C, e.g. IsotropicMaterial(E, nu).")


def _check_materials(materials: object, who: str) -> None:
    if not isinstance(materials, Mapping):
        raise InputError(f"{who}: materials = {materials!r} must be a mapping {{component name: Material}}.")
    for name, m in materials.items():
        _check_material(m, f"{who}: material of {name!r}")


def _check_mesh_size(mesh_size: object) -> float | None:
    if mesh_size is None:
        return None
    h = real_number(mesh_size, "mesh_size")
    if h <= 0:
        raise InputError(f"mesh_size={mesh_size} must be a positive number (a target element size).")
    return h


def _check_cell_count(estimate: float, size: float, extent: float, who: str) -> None:
    """Refuse a section mesh estimated above :data:`MAX_SECTION_CELLS` cells, naming the fix."""
    if estimate > MAX_SECTION_CELLS:
        fix = size * np.sqrt(estimate / (0.5 * MAX_SECTION_CELLS))
        raise InputError(
            f"{who}: mesh_size={size:g} on a section of extent {extent:g} would give about {estimate:.3g} cells "
            f"(limit {MAX_SECTION_CELLS:,}); choose mesh_size >= {fix:.3g} (a beam section rarely needs more "
            "than a few thousand cells).")


def _component_groups(model, groups, who: str, source: str, default: str | None = None,
                      single: bool = False) -> dict[str, list[int]]:
    """Validated ``{component: [surface tags]}`` of the current gmsh model.

    ``groups`` as the build function returned it (None: the model's 2D physical groups, or
    one component ``default`` holding every surface when there are none or ``single``).
    """
    surfaces = {t for _, t in model.getEntities(2)}
    volumes = model.getEntities(3)
    if volumes:
        raise InputError(
            f"{who}: {source} made {len(volumes)} 3D bod{'y' if len(volumes) == 1 else 'ies'}; a cross-section "
            "is 2D: give plane surfaces in z = 0 (e.g. occ.addRectangle, or a face of the body).")
    if not surfaces:
        raise InputError(f"{who}: {source} made no surfaces (the model is empty or has only curves/points); "
                         "add 2D plane surfaces in z = 0.")
    if groups is not None and not isinstance(groups, Mapping):
        raise InputError(f"{who}: {source} returned a {type(groups).__name__}; expected None (components from 2D "
                         "physical groups) or a dict {component name: [surface tags]}.")
    if not groups:
        groups = {}
        if not single:
            for dim, ptag in model.getPhysicalGroups(2):
                name = model.getPhysicalName(dim, ptag) or f"group_{ptag}"
                groups[name] = [int(t) for t in model.getEntitiesForPhysicalGroup(dim, ptag)]
        if not groups and default is not None:
            groups = {default: sorted(surfaces)}
        model.removePhysicalGroups()
    if not groups:
        raise InputError(
            f"{who}: {source} made no components: return {{name: [surface tags]}} "
            "or add 2D physical groups named for the components.")
    out: dict[str, list[int]] = {}
    for name, tags in groups.items():
        if not isinstance(name, str):
            raise InputError(f"{who}: component name {name!r} must be a string.")
        single_tag = isinstance(tags, (int, np.integer, str)) and not isinstance(tags, bool)
        try:
            tl = [tags] if single_tag else list(tags)
        except TypeError:
            tl = []
        tl = [_as_tag(t) for t in tl]
        if not tl or any(t is None for t in tl):
            raise InputError(f"{who}: component {name!r} has surface tags {tags!r}; expected a non-empty list of "
                             "integer gmsh surface tags.")
        missing = [t for t in tl if t not in surfaces]
        if missing:
            raise InputError(
                f"{who}: component {name!r} names surface tags {missing} that are not 2D entities of the model "
                f"(its surfaces are {sorted(surfaces)}); check the tags returned by occ.addRectangle / "
                "addPlaneSurface (curves and points are not surfaces).")
        out[name] = tl
    return out


def _as_tag(t: object) -> int | None:
    """A gmsh entity tag as an int (from an int, an integral float or a string of digits), else None."""
    if isinstance(t, (bool, np.bool_)):
        return None
    if isinstance(t, (int, np.integer)):
        return int(t)
    if isinstance(t, (float, np.floating)) and float(t).is_integer():
        return int(t)
    if isinstance(t, str) and t.strip().isdigit():
        return int(t)
    return None


def _measure(model, dim: int, tag: int, occ: bool) -> float:
    """Length (dim 1) or area (dim 2) of an entity: exact for OCC, its bounding box otherwise."""
    if occ:
        return float(model.occ.getMass(dim, tag))
    x0, y0, _, x1, y1, _ = model.getBoundingBox(dim, tag)
    return float(np.hypot(x1 - x0, y1 - y0)) if dim == 1 else float((x1 - x0) * (y1 - y0))


def _mesh_model(model, groups: Mapping[str, list[int]], materials, element: str, mesh_size: float | None,
                fps: Mapping[str, list[Shape]], who: str, fragment: bool = True,
                generate: bool = True) -> CrossSection:
    """Fragment, label, mesh and convert the current gmsh model (see :meth:`CrossSection.from_gmsh`)."""
    import gmsh

    cell_type, _ = element_family(element)
    xmin, ymin, _, xmax, ymax, _ = model.getBoundingBox(-1, -1)
    extent = max(xmax - xmin, ymax - ymin)
    names = list(groups)
    fp_names = list(fps)
    fp_tags = [[_occ_shape(model, s) for s in fps[n]] for n in fp_names]
    objects = [(2, t) for n in names for t in groups[n]]
    tools = [(2, t) for tags in fp_tags for t in tags]
    # Fragment everything so touching components share nodes and footprints conform.
    if fragment and (tools or len(objects) > 1):
        out, out_map = model.occ.fragment(objects, tools)
    else:
        out, out_map = objects + tools, [[o] for o in objects + tools]
    if fragment:
        model.occ.synchronize()
    comp_of: dict[int, int] = {}
    fp_of: dict[int, int] = {}
    k = 0
    for ci, n in enumerate(names):
        for _ in groups[n]:
            for d, t in out_map[k]:
                if t in comp_of and comp_of[t] != ci:
                    raise InputError(
                        f"{who}: components {names[comp_of[t]]!r} and {n!r} overlap; "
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
        model.occ.remove(stray, recursive=True)
        model.occ.synchronize()
    # Surfaces of the model in no component (physical groups not selected) are left out.
    unused = [(2, t) for _, t in model.getEntities(2) if t not in comp_of]
    if unused:
        model.removeEntities(unused)
        kept = [(2, t) for t in comp_of]
        curves = {abs(t) for _, t in model.getBoundary(kept, combined=False, oriented=False)}
        points = {abs(t) for _, t in model.getBoundary(kept, combined=False, oriented=False, recursive=True)}
        model.removeEntities([(1, t) for _, t in model.getEntities(1) if t not in curves])
        model.removeEntities([(0, t) for _, t in model.getEntities(0) if t not in points])
        if not generate:
            model.mesh.renumberNodes()
            model.mesh.renumberElements()
    _add_encoded_groups(model, comp_of, fp_of)
    if generate:
        size = extent / 10.0 if mesh_size is None else mesh_size
        curves = model.getBoundary([(2, t) for t in comp_of], oriented=False, combined=False)
        lengths = np.array([_measure(model, 1, abs(c), fragment) for _, c in curves])
        area = float(sum(_measure(model, 2, t, fragment) for t in comp_of))
        # Triangles of size h cover sqrt(3)/4 h^2 each; every boundary segment adds a few more.
        estimate = 2.3 * area / size ** 2 + 4.0 * float(np.sum(np.maximum(1.0, np.ceil(lengths / size))))
        _check_cell_count(estimate, size, extent, who)
        gmsh.option.setNumber("Mesh.MeshSizeMax", size)
        gmsh.option.setNumber("Mesh.MeshSizeMin", 0.0)
        if lengths.size and lengths.min() < 0.5 * size:
            # Many short edges (a finely sampled outline): do not spread their length into the
            # interior, which meshed a 2,000-gon into 740,000 cells in 52 s.
            gmsh.option.setNumber("Mesh.MeshSizeExtendFromBoundary", 0)
        if cell_type == "quadrilateral":
            gmsh.option.setNumber("Mesh.RecombineAll", 1)
            gmsh.option.setNumber("Mesh.Algorithm", 8)
            gmsh.option.setNumber("Mesh.RecombinationAlgorithm", 2)
            # Subdivision guarantees an all-quad mesh where recombination leaves triangles.
            gmsh.option.setNumber("Mesh.SubdivisionAlgorithm", 1)
        try:
            model.mesh.generate(2)
        except Exception as exc:
            if cell_type != "quadrilateral" or "divided by 2" not in str(exc):
                raise InputError(f"{who}: gmsh failed to mesh the section: {exc}; check the geometry "
                                 "(overlapping or degenerate surfaces) or try element='L3'/'L6'.") from None
            # Subdivision needs an even number of segments on every curve: short curves got one.
            # The frontal-Delaunay algorithm 6 (not 8) keeps the cells at such curves untangled
            # (a 2,000-gon: 88 of 26,234 quads inverted with 8, none with 6).
            model.mesh.clear()
            for (_, c), length in zip(curves, lengths):
                model.mesh.setTransfiniteCurve(abs(c), 2 * max(1, int(np.ceil(length / (2.0 * size)))) + 1)
            gmsh.option.setNumber("Mesh.Algorithm", 6)
            model.mesh.generate(2)
    x = model.mesh.getNodes()[1].reshape(-1, 3)
    lo, hi = x.min(axis=0), x.max(axis=0)
    if hi[2] - lo[2] > 1e-9 * np.max(hi - lo):  # a plane z = const is fine: its (x, y) are the section
        raise InputError(
            f"{who}: the surfaces span x in [{lo[0]:g}, {hi[0]:g}], y in [{lo[1]:g}, {hi[1]:g}], "
            f"z in [{lo[2]:g}, {hi[2]:g}]; a section must lie in a plane z = const (gmsh x = section x, "
            "gmsh y = section z): rotate it there.")
    # Components meshed apart (not fragmented) have coincident nodes along their common edges:
    # the section would fall apart there without any error downstream.
    ext = float(np.max(hi - lo))
    key = np.round((x[:, :2] - lo[:2]) / (1e-9 * ext)).astype(np.int64)
    n_coincident = x.shape[0] - np.unique(key, axis=0).shape[0]
    if n_coincident:
        raise InputError(
            f"{who}: the mesh is not conforming: {n_coincident} node(s) coincide with others (surfaces that touch "
            "were meshed apart, e.g. two rectangles that were not fragmented), so the section would be cut "
            "there. Fragment the geometry before meshing (gmsh occ.fragment / BooleanFragments, or "
            "Coherence in a .geo), or give the geometry instead of the mesh.")
    return _to_section(model, names, materials, fp_names, element, fps)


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
    geo = msh.geometry
    v = geo.x[:, :2][geo.dofmaps[0][:, [0, 1, 3, 2] if msh.topology.cell_name() == "quadrilateral" else [0, 1, 2]]]
    x, z = v[..., 0], v[..., 1]
    signed = 0.5 * np.sum(x * np.roll(z, -1, axis=1) - np.roll(x, -1, axis=1) * z, axis=1)
    flat = np.abs(signed) <= 1e-12 * np.abs(signed).max()
    n_neg, n_pos = int(np.sum(signed[~flat] < 0)), int(np.sum(signed[~flat] > 0))
    if min(n_neg, n_pos) > 0 or flat.any():
        bad = min(n_neg, n_pos) + int(flat.sum())
        raise InputError(
            f"the section mesh from gmsh is tangled: {bad} of {signed.size} cells are inverted or flat, so areas and "
            "stiffness would be wrong; give a coarser or finer mesh_size, fewer short boundary edges, or "
            "element='L3'/'L6' (triangles).")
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
    estimate = float(np.sum(nx_cols)) * float(np.sum(nz_rows)) * (1 if cell_type == "quadrilateral" else 2)
    _check_cell_count(estimate, mesh_size if mesh_size is not None else scale, scale, "from_shapes")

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
