"""Bad and extreme inputs to materials, shapes, sections, gmsh files, kinematics, axial meshes
and the support check, as a new user would give them.

Every case asserts the exact outcome: the right value against an independent expectation, or
the error type and the key words of its message (what was given, what is expected, the fix),
or the warning. Sources of the values: the shoelace area of a polygon (a straight-sided mesh
of it has exactly that area), Euler-Bernoulli / Timoshenko cantilevers (Timoshenko & Goodier,
Theory of Elasticity, 1970), the Poisson-locking factor (1 - nu) / ((1 + nu)(1 - 2 nu)) of TE1
with the full 3D law (Carrera, Giunta & Petrolo, Beam Structures, Wiley 2011, sec. 3.3), and
refinement (the same beam without the degenerate input).
"""

from __future__ import annotations

import time
import warnings
from fractions import Fraction

import numpy as np
import pytest
from mpi4py import MPI

import dolfinx_pdcuf as pc
from dolfinx_pdcuf.errors import InputError, ResourceError, SingularSystemError

pytestmark = pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="sections and beams are serial objects")

MAT = pc.IsotropicMaterial(1.0e4, 0.25)
SQUARE = ((0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0))


def _ngon(n: int, r: float = 1.0) -> pc.Polygon:
    t = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    return pc.Polygon(tuple(zip(r * np.cos(t), r * np.sin(t))))


def _shoelace(v) -> float:
    v = np.asarray(v, dtype=float)
    return 0.5 * abs(float(np.dot(v[:, 0], np.roll(v[:, 1], -1)) - np.dot(np.roll(v[:, 0], -1), v[:, 1])))


def _tri_section(a: float = 1.0, mat=MAT) -> pc.CrossSection:
    return pc.CrossSection.rectangle(a, a, mat, element="L3", n=(1, 1))


def _tip(ends, kin: str = "TE2", a: float = 1.0, mat=MAT, poisson_correction: bool = False, force: float = 1.0,
         supports=None) -> float:
    """Tip deflection -u_z of a cantilever clamped at y = ends[0] under a tip shear ``force``."""
    L = float(ends[-1])
    b = pc.Beam(_tri_section(a, mat), kin, pc.AxialMesh(tuple(ends), "B4"), poisson_correction=poisson_correction)
    sup = [pc.Clamp(float(ends[0]))] if supports is None else supports
    m = pc.BeamModel([b], sup, [pc.SurfaceTraction(L, None, total_force=(0.0, 0.0, -force))])
    return float(-m.solve().displacement([[0.0, L, 0.0]])[0, 2])


def _gmsh(build, **kw):
    return pc.CrossSection.from_gmsh(build, {"a": MAT}, **kw)


def _box(model):
    model.occ.addBox(0, 0, 0, 1, 1, 1)
    model.occ.synchronize()


def _missing_tag(model):
    model.occ.addRectangle(0, 0, 0, 1, 1)
    return {"a": [5]}


def _off_plane(model):
    return {"a": [model.occ.addRectangle(0, 0, 1.0, 1, 1)]}


def _vertical(model):
    t = model.occ.addRectangle(0, 0, 0, 1, 1)
    model.occ.rotate([(2, t)], 0, 0, 0, 1, 0, 0, np.pi / 2)
    return {"a": [t]}


def _curve_only(model):
    model.occ.addCircle(0, 0, 0, 1)
    model.occ.synchronize()
    return {"a": [1]}


# ----------------------------------------------------------------------------- files
@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """Small .geo, .msh, .step and .brep files: two touching rectangles 2 x 1 and 2 x 0.5."""
    import gmsh

    d = tmp_path_factory.mktemp("sections")
    (d / "web.geo").write_text(
        "Point(1) = {0, 0, 0}; Point(2) = {2, 0, 0}; Point(3) = {2, 1, 0}; Point(4) = {0, 1, 0};\n"
        "Line(1) = {1, 2}; Line(2) = {2, 3}; Line(3) = {3, 4}; Line(4) = {4, 1};\n"
        "Curve Loop(1) = {1, 2, 3, 4}; Plane Surface(1) = {1};\nPhysical Surface(\"web\") = {1};\n")
    (d / "box.geo").write_text('SetFactory("OpenCASCADE");\nBox(1) = {0, 0, 0, 1, 1, 1};\n')
    (d / "points.geo").write_text("Point(1) = {0, 0, 0};\n")
    (d / "notes.txt").write_text("not a geometry\n")
    started = not gmsh.isInitialized()
    if started:
        gmsh.initialize(interruptible=False)
    gmsh.option.setNumber("General.Terminal", 0)
    gmsh.option.setNumber("Mesh.MeshSizeMax", 0.3)
    for conforming in (False, True):
        gmsh.model.add("files")
        r1 = gmsh.model.occ.addRectangle(0, 0, 0, 2, 1)
        r2 = gmsh.model.occ.addRectangle(0, 1, 0, 2, 0.5)
        gmsh.model.occ.synchronize()
        if conforming:
            gmsh.write(str(d / "two.step"))
            gmsh.write(str(d / "two.brep"))
            gmsh.model.occ.fragment([(2, r1)], [(2, r2)])
            gmsh.model.occ.synchronize()
        gmsh.model.addPhysicalGroup(2, [r1], name="low")
        gmsh.model.addPhysicalGroup(2, [r2], name="up")
        gmsh.model.mesh.generate(2)
        gmsh.write(str(d / ("two.msh" if conforming else "apart.msh")))
        gmsh.model.remove()
    if started:
        gmsh.finalize()
    return d


# ----------------------------------------------------------------------------- errors
ERRORS = [
    # materials
    pytest.param(lambda: pc.IsotropicMaterial("200", 0.3), InputError, r"E = '200' \(str\).*real number.*float\(",
                 id="E-string"),
    pytest.param(lambda: pc.IsotropicMaterial(200.0, "0.3"), InputError, r"nu = '0.3'.*real number", id="nu-string"),
    pytest.param(lambda: pc.IsotropicMaterial(None, 0.3), InputError, r"E = None.*real number", id="E-None"),
    pytest.param(lambda: pc.IsotropicMaterial(True, 0.3), InputError, r"E = True \(bool\)", id="E-bool"),
    pytest.param(lambda: pc.IsotropicMaterial(1 + 1j, 0.3), InputError, r"E = \(1\+1j\) \(complex\)", id="E-complex"),
    pytest.param(lambda: pc.IsotropicMaterial(np.array([1.0, 2.0]), 0.3), InputError, r"E = array.*real number",
                 id="E-array"),
    pytest.param(lambda: pc.IsotropicMaterial(-1.0, 0.3), InputError, r"E = -1.0 must be a finite positive",
                 id="E-negative"),
    pytest.param(lambda: pc.IsotropicMaterial(1.0, 0.5), InputError, r"nu = 0.5.*\(-1, 0.5\).*0.499",
                 id="nu-incompressible"),
    pytest.param(lambda: pc.orthotropic("1", 1, 1, 0.3, 0.3, 0.3, 1, 1, 1), InputError, r"orthotropic: E1 = '1'",
                 id="orthotropic-string"),
    pytest.param(lambda: pc.orthotropic(1, 1, 1, np.nan, 0.3, 0.3, 1, 1, 1), InputError,
                 r"orthotropic: nu12 = nan.*finite", id="orthotropic-nu-nan"),
    pytest.param(lambda: pc.AnisotropicMaterial("abc"), InputError, r"C = 'abc' is not a 6x6 array.*Voigt",
                 id="anisotropic-string"),
    pytest.param(lambda: pc.AnisotropicMaterial(np.triu(np.ones((6, 6))) + 6 * np.eye(6)), InputError,
                 r"symmetric", id="anisotropic-unsymmetric"),
    # shapes
    pytest.param(lambda: pc.Rect("0", 1, 0, 1), InputError, r"Rect: x0 = '0' \(str\)", id="rect-string"),
    pytest.param(lambda: pc.Rect(0, 1, None, 1), InputError, r"Rect: z0 = None", id="rect-None"),
    pytest.param(lambda: pc.Rect(1, 0, 0, 1), InputError, r"x1 > x0", id="rect-inverted"),
    pytest.param(lambda: pc.Polygon(((0, 0), (1, 1), (1, 0), (0, 1))), InputError,
                 r"self-intersecting: edge 0 \(0, 0\)-\(1, 1\) crosses edge 2.*boundary order", id="polygon-bowtie"),
    pytest.param(lambda: pc.Polygon(((0, 0), (2, 0), (2, 2), (1, 0), (0, 2))), InputError,
                 r"self-intersecting", id="polygon-vertex-on-edge"),
    pytest.param(lambda: pc.Polygon(((0, 0), (4, 0), (4, 1), (1, 1), (1, -1), (0, -1))), InputError,
                 r"self-intersecting", id="polygon-crossing-notch"),
    pytest.param(lambda: pc.Polygon((("a", 0), (1, 0), (1, 1))), InputError, r"not \(x, z\) pairs of real numbers",
                 id="polygon-string"),
    pytest.param(lambda: pc.Polygon(((0, 0), (1, 0), (1, 0), (0, 0))), InputError, r"only 2 distinct vertices",
                 id="polygon-two-distinct"),
    # sections
    pytest.param(lambda: pc.CrossSection.rectangle(1, 1, None), InputError,
                 r"material = None \(NoneType\) is not a material.*IsotropicMaterial", id="section-material-None"),
    pytest.param(lambda: pc.CrossSection.rectangle(1, 1, "steel"), InputError, r"material = 'steel'.*not a material",
                 id="section-material-string"),
    pytest.param(lambda: pc.CrossSection.from_shapes({"a": pc.Rect(0, 1, 0, 1)}, {"a": 7.0}), InputError,
                 r"material of 'a' = 7.0.*not a material", id="section-material-number"),
    pytest.param(lambda: pc.CrossSection.from_shapes({"a": pc.Rect(0, 1, 0, 1)}, [MAT]), InputError,
                 r"materials = .* must be a mapping", id="section-materials-list"),
    pytest.param(lambda: pc.CrossSection.rectangle(1, 1, MAT, mesh_size="0.1"), InputError,
                 r"mesh_size = '0.1' \(str\)", id="section-mesh-size-string"),
    pytest.param(lambda: pc.CrossSection.rectangle(1, 1, MAT, mesh_size=-0.1), InputError,
                 r"mesh_size=-0.1 must be a positive", id="section-mesh-size-negative"),
    pytest.param(lambda: pc.CrossSection.rectangle(1, 1, MAT, element="L3", mesh_size=1e-4), InputError,
                 r"about 2e\+08 cells.*choose mesh_size >= ", id="section-rect-too-fine"),
    pytest.param(lambda: pc.CrossSection.rectangle(1, 1, MAT, n=(100_000, 100_000)), InputError,
                 r"about 1e\+10 cells", id="section-divisions-too-many"),
    pytest.param(lambda: pc.CrossSection.from_shapes({"a": _ngon(12)}, {"a": MAT}, element="L3", mesh_size=1e-4),
                 InputError, r"cells \(limit 1,000,000\); choose mesh_size >=", id="section-polygon-too-fine"),
    pytest.param(lambda: pc.CrossSection.i_section("100", 80, 10, 10, MAT), InputError,
                 r"i_section: height = '100' \(str\)", id="section-i-string"),
    pytest.param(lambda: pc.CrossSection.rectangle(1, 1, MAT, n=2), InputError,
                 r"n=2 must be a pair \(nx, nz\).*n=\(2, 2\)", id="section-n-int"),
    pytest.param(lambda: pc.CrossSection.rectangle(1, 1, MAT, center=("a", 0)), InputError,
                 r"center\[0\] = 'a'", id="section-center-string"),
    pytest.param(lambda: pc.CrossSection.rectangle(1, 1, MAT, element="l9x"), InputError,
                 r"unknown section element 'l9x'", id="section-element-unknown"),
    pytest.param(lambda: pc.CrossSection.from_shapes({"a": pc.Rect(0, 1, 0, 1)}, {"b": MAT}), InputError,
                 r"components \['a'\] have no material", id="section-material-missing"),
    # gmsh models
    pytest.param(lambda: _gmsh(_box), InputError, r"made 1 3D body; a cross-section is 2D", id="gmsh-3d-body"),
    pytest.param(lambda: _gmsh(_missing_tag), InputError,
                 r"surface tags \[5\] that are not 2D entities of the model \(its surfaces are \[1\]\)",
                 id="gmsh-missing-tag"),
    pytest.param(lambda: _gmsh(lambda m: None), InputError, r"made no surfaces", id="gmsh-empty"),
    pytest.param(lambda: _gmsh(_vertical), InputError,
                 r"z in \[0, 1\]; a section must lie in a plane z = const.*rotate", id="gmsh-vertical"),
    pytest.param(lambda: _gmsh(_curve_only), InputError, r"made no surfaces.*only curves", id="gmsh-curve-only"),
    pytest.param(lambda: _gmsh(lambda m: [m.occ.addRectangle(0, 0, 0, 1, 1)]), InputError,
                 r"returned a list; expected None.*or a dict", id="gmsh-returns-list"),
    pytest.param(lambda: _gmsh(lambda m: (m.occ.addRectangle(0, 0, 0, 1, 1), {"a": ["web"]})[1]), InputError,
                 r"surface tags \['web'\]; expected a non-empty list",
                 id="gmsh-string-tags"),
    # kinematics
    pytest.param(lambda: pc.Beam(_tri_section(), "TE0", pc.AxialMesh.uniform(0, 10, 2)), InputError,
                 r"N=0 must be >= 1", id="kin-TE0"),
    pytest.param(lambda: pc.Beam(_tri_section(), "TE2.5", pc.AxialMesh.uniform(0, 10, 2)), InputError,
                 r"expected TE followed by the order", id="kin-TE2.5"),
    pytest.param(lambda: pc.Beam(_tri_section(), 2, pc.AxialMesh.uniform(0, 10, 2)), InputError,
                 r"kinematics is a int without", id="kin-int"),
    pytest.param(lambda: pc.Beam(_tri_section(), "L9", pc.AxialMesh.uniform(0, 10, 2)), InputError,
                 r"needs a section meshed with element='L9'", id="kin-L9-on-L3"),
    pytest.param(lambda: pc.cuf.expansions.TaylorExpansion("section", 2), InputError,
                 r"section must be a CrossSection, got str", id="kin-taylor-no-section"),
    pytest.param(lambda: pc.cuf.expansions.TaylorExpansion(pc.CrossSection.rectangle(1, 1, MAT, element="L3",
                                                                                     n=(50, 50)), 60),
                 ResourceError, r"TE60 section integrals \(5000 cells.*needs about [0-9.]+ GB.*lower order",
                 id="kin-TE60-memory"),
    pytest.param(lambda: pc.Beam(_tri_section(), "TE30", pc.AxialMesh.uniform(0, 10, 20_000)), ResourceError,
                 r"stiffness of beam 'beam' \(TE30, M = 496, 20000 B4 elements\) needs about [0-9.e+]+ GB",
                 id="kin-TE30-beam-memory"),
    # axial meshes
    pytest.param(lambda: pc.AxialMesh(("a", "b")), InputError, r"ends = \('a', 'b'\) must be a sequence of real",
                 id="axial-ends-strings"),
    pytest.param(lambda: pc.AxialMesh.uniform(0, 1, "2"), InputError, r"n='2' must be a positive integer",
                 id="axial-n-string"),
    pytest.param(lambda: pc.AxialMesh.uniform(0, 1, 2.5), InputError, r"n=2.5 must be a positive integer",
                 id="axial-n-fraction"),
    pytest.param(lambda: pc.AxialMesh.uniform(0, 1, 10**9), InputError, r"more than 100,000.*fewer",
                 id="axial-n-huge"),
    pytest.param(lambda: pc.AxialMesh.uniform(0, np.nan, 2), InputError, r"y1 = nan: expected a finite",
                 id="axial-y1-nan"),
    pytest.param(lambda: pc.AxialMesh.uniform(0, "10", 2), InputError, r"y1 = '10' \(str\)", id="axial-y1-string"),
    pytest.param(lambda: pc.AxialMesh(tuple(np.linspace(0, 10, 11)) + (10 + 1e-11,)), InputError,
                 r"element 10 .* has length 1e-11, 1e-12 of the beam length.*Merge its two ends",
                 id="axial-sliver-1e-12"),
    pytest.param(lambda: pc.AxialMesh((0.0, 5.0, 5.0 + 1e-9, 10.0)), InputError,
                 r"element 1 .* 1e-10 of the beam length", id="axial-sliver-interior"),
    pytest.param(lambda: pc.AxialMesh((0.0, 1.0), "b4"), InputError, r"unknown axial element 'b4'",
                 id="axial-element-lowercase"),
    pytest.param(lambda: pc.AxialMesh((0.0, 2.0, 1.0)), InputError, r"must increase strictly",
                 id="axial-decreasing"),
    # supports: really free motions are still found, in any units
    pytest.param(lambda: _tip(np.linspace(0, 10, 3), supports=[pc.FixDofs(0.0, components=(1,))]),
                 SingularSystemError, r"translation along x.*translation along z", id="supports-free-translations"),
    pytest.param(lambda: _tip(np.linspace(0, 1e7, 3), a=1e6, supports=[pc.FixDofs(0.0, components=(0, 1))]),
                 SingularSystemError, r"free \(translation along z", id="supports-free-scaled-1e6"),
]


@pytest.mark.parametrize("make, error, match", ERRORS)
def test_bad_input_is_refused_clearly(make, error, match):
    """Bad input raises the package's error type, whose message names it and the fix."""
    with pytest.raises(error, match=match):
        make()


FILE_ERRORS = [
    pytest.param("notes.txt", {}, InputError, r"suffix '.txt'; expected one of .geo, .msh, .step", id="file-suffix"),
    pytest.param("missing.geo", {}, InputError, r"no file .*missing.geo", id="file-missing"),
    pytest.param("two.msh", {"mesh_size": 0.1}, InputError, r"already meshed, so mesh_size=0.1 cannot apply",
                 id="file-msh-mesh-size"),
    pytest.param("two.msh", {"element": "L9"}, InputError,
                 r"\['triangle'\] cells but element='L9' needs quadrilateral cells; choose element L3/L6",
                 id="file-msh-wrong-cells"),
    pytest.param("two.msh", {"components": ["low", "flange"], "element": "L3"}, InputError,
                 r"physical groups \['flange'\] are not in the file; it has 2D physical groups \['low', 'up'\]",
                 id="file-missing-group"),
    pytest.param("box.geo", {}, InputError, r"3D bod", id="file-3d-body"),
    pytest.param("points.geo", {}, InputError, r"made no surfaces", id="file-empty"),
    pytest.param("web.geo", {"materials": None}, InputError, r"no materials given.*\['web'\]",
                 id="file-no-materials"),
    pytest.param("apart.msh", {"element": "L3"}, InputError, r"not conforming: [0-9]+ node\(s\) coincide.*Fragment",
                 id="file-msh-not-conforming"),
]


@pytest.mark.parametrize("name, kw, error, match", FILE_ERRORS)
def test_bad_file_is_refused_clearly(files, name, kw, error, match):
    """CrossSection.from_file refuses what it cannot use, naming the file's content and the fix."""
    kw = {"materials": MAT, **kw}
    with pytest.raises(error, match=match):
        pc.CrossSection.from_file(files / name, **kw)


# ----------------------------------------------------------------------------- right values
def test_polygon_closing_vertex_repeated_is_the_same_polygon():
    """A ring closed by repeating its first vertex (and a doubled vertex) is the unit square: the
    L3 mesh has the shoelace area 1 exactly.
    """
    sec = pc.CrossSection.from_shapes({"a": pc.Polygon(SQUARE + (SQUARE[0],))}, {"a": MAT}, element="L3")
    assert sec.area() == pytest.approx(1.0, rel=1e-13)
    sec = pc.CrossSection.from_shapes({"a": pc.Polygon(SQUARE[:2] + SQUARE[1:])}, {"a": MAT}, element="L6")
    assert sec.area() == pytest.approx(1.0, rel=1e-13)


@pytest.mark.parametrize("n, element, seconds", [(50, "L9", 5.0), (200, "L9", 5.0), (2000, "L3", 10.0),
                                                 (2000, "L9", 15.0)])
def test_many_short_edges_mesh_fast_and_exact(n, element, seconds):
    """A finely sampled circle (n-gon, default mesh size): quads mesh (gmsh failed with '1D mesh
    cannot be divided by 2'), and the 2,000-gon meshes in seconds (was 52 s, 740,000 cells); the
    straight-sided mesh has the polygon's shoelace area to round-off.
    """
    poly = _ngon(n)
    t0 = time.perf_counter()
    sec = pc.CrossSection.from_shapes({"a": poly}, {"a": MAT}, element=element)
    assert time.perf_counter() - t0 < seconds
    assert sec.num_cells < 15 * n + 5000
    assert sec.area() == pytest.approx(_shoelace(poly.vertices()), rel=1e-10)


@pytest.mark.parametrize("E, nu", [(Fraction(200), np.float64(0.25)), (np.int64(200), Fraction(1, 4)),
                                   (np.array(200.0), np.array(0.25))], ids=["fraction", "numpy-int", "0d-array"])
def test_material_number_forms(E, nu):
    """Any real scalar is a modulus: the same C as IsotropicMaterial(200.0, 0.25), exactly."""
    np.testing.assert_array_equal(pc.IsotropicMaterial(E, nu).C, pc.IsotropicMaterial(200.0, 0.25).C)


def test_gmsh_surface_in_a_parallel_plane():
    """A rectangle drawn in the plane z = 1 instead of z = 0 is the same section: area 1 x 1."""
    assert _gmsh(_off_plane, element="L3").area() == pytest.approx(1.0, rel=1e-12)


@pytest.mark.parametrize("as_given", [lambda t: t, str, lambda t: [str(t)], lambda t: [float(t)]],
                         ids=["int", "string", "string-list", "float-list"])
def test_gmsh_tag_forms(as_given):
    """A component given as one surface tag (not a list), or as tags written as strings or floats, is
    that surface: area 2 x 3.
    """
    sec = pc.CrossSection.from_gmsh(lambda m: {"a": as_given(m.occ.addRectangle(0, 0, 0, 2, 3))}, {"a": MAT},
                                    element="L3")
    assert sec.area() == pytest.approx(6.0, rel=1e-12)


@pytest.mark.parametrize("name, kw, components, area", [
    pytest.param("web.geo", {"element": "L6", "mesh_size": 0.25}, ("web",), 2.0, id="geo-L6"),
    pytest.param("web.geo", {"element": "L9", "mesh_size": 0.25}, ("web",), 2.0, id="geo-L9"),
    pytest.param("two.msh", {"element": "L3"}, ("low", "up"), 3.0, id="msh-groups"),
    pytest.param("two.msh", {"element": "L6", "components": ["up"]}, ("up",), 1.0, id="msh-one-group"),
    pytest.param("two.step", {"element": "L9", "mesh_size": 0.25}, ("section",), 3.0, id="step"),
    pytest.param("two.brep", {"element": "L3", "mesh_size": 0.25, "components": "skin"}, ("skin",), 3.0,
                 id="brep-named"),
])
def test_from_file(files, name, kw, components, area):
    """Sections read from files: the components of the physical groups (or one) and the exact area
    of the rectangles 2 x 1 and 2 x 0.5; a beam on the section's own Lagrange expansion in
    uniaxial tension (nu = 0, so the clamp restrains nothing) is exact, u_y(L) = sigma L / E =
    1e-3, which it would not be on components meshed apart.
    """
    mat0 = pc.IsotropicMaterial(1e4, 0.0)
    sec = pc.CrossSection.from_file(files / name, materials=mat0, **kw)
    assert sec.components == components
    assert sec.area() == pytest.approx(area, rel=1e-12)
    b = pc.Beam(sec, sec.element, pc.AxialMesh.uniform(0, 10, 1, "B2"))
    sol = pc.BeamModel([b], [pc.Clamp(0.0)], [pc.SurfaceTraction(10.0, None, traction=(0, 1.0, 0))]).solve()
    lo, hi = sec.bounding_box()
    u = sol.displacement([[lo[0], 10.0, lo[1]], [hi[0], 10.0, hi[1]]])
    np.testing.assert_allclose(u[:, 1], 1e-3, rtol=1e-9)


def test_support_at_round_off_of_zero_on_a_beam_ending_at_zero():
    """A beam on [-10, 0] clamped at y = 1e-12 (round-off of 0) by name: accepted (the range check
    was relative to |y1| = 0, so it refused), and the same tip deflection as Clamp(0.0).
    """
    def tip(y):
        b = pc.Beam(_tri_section(), "TE2", pc.AxialMesh.uniform(-10.0, 0.0, 4))
        m = pc.BeamModel([b], [pc.Clamp(y, beam="beam")],
                         [pc.SurfaceTraction(-10.0, None, total_force=(0.0, 0.0, -1.0))])
        return float(m.solve().displacement([[0.0, -10.0, 0.0]])[0, 2])

    assert tip(1e-12) == pytest.approx(tip(0.0), rel=1e-12)
    assert tip(0.0) == pytest.approx(-1000.0 / (3 * 1e4 / 12), rel=1e-2)


def test_uniform_n_float_integer():
    """A float number of elements that is an integer, n = 2.0, is two elements."""
    assert pc.AxialMesh.uniform(0, 1, 2.0).ends == (0.0, 0.5, 1.0)


def test_axial_sliver_of_1e_minus_6_is_accepted_and_right():
    """An element 1e-6 of the beam length long (the shortest accepted) leaves the tip deflection of
    the clamped TE2 cantilever within 1e-6 of the mesh without it (refinement reference).
    """
    ref = _tip(np.linspace(0, 10, 11))
    ends = np.insert(np.linspace(0, 10, 11), 7, 6.0 + 1.0001e-5)
    assert _tip(ends) == pytest.approx(ref, rel=1e-6)


@pytest.mark.parametrize("length", [1e3, 1e4])
def test_slender_clamped_cantilever_is_not_refused(length):
    """A properly clamped 1 x 1 x L cantilever (was refused as 'translation along x and z free'):
    the tip deflection is Euler-Bernoulli's F L^3 / (3 E I) within 0.5 % (shear is 1e-6 of it).
    """
    w = _tip(np.linspace(0, length, 11))
    assert w == pytest.approx(length ** 3 / (3 * 1e4 / 12), rel=5e-3)


@pytest.mark.parametrize("nu", [0.3, 0.49, 0.499])
def test_te1_with_poisson_correction_near_incompressible(nu):
    """TE1 with poisson_correction=True does not lock: the tip deflection of the 1 x 1 x 10
    cantilever is Timoshenko's F L^3 / (3 E I) + F L / (k G A), k = 10 (1 + nu) / (12 + 11 nu),
    within 0.5 %.
    """
    mat = pc.IsotropicMaterial(1e4, nu)
    k = 10 * (1 + nu) / (12 + 11 * nu)
    timo = 1000.0 / (3 * 1e4 / 12) + 10.0 / (k * mat.G)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        w = _tip(np.linspace(0, 10, 11), kin="TE1", mat=mat, poisson_correction=True)
    assert w == pytest.approx(timo, rel=5e-3)


# ----------------------------------------------------------------------------- warnings
@pytest.mark.parametrize("nu, factor", [(0.45, 3.79), (0.499, 167.0)])
def test_te1_locking_warns(nu, factor):
    """TE1 with the full law at nu >= 0.4 warns, naming the locking factor and the remedy; the
    factor is the measured over-stiffness (nu = 0.45: deflection 0.271 of Euler-Bernoulli, i.e.
    3.7 times too stiff, against (1 - nu) / ((1 + nu)(1 - 2 nu)) = 3.79).
    """
    mat = pc.IsotropicMaterial(1e4, nu)
    with pytest.warns(UserWarning, match=rf"locks in bending.*{factor:.3g} times too high.*poisson_correction=True"):
        pc.Beam(_tri_section(mat=mat), "TE1", pc.AxialMesh.uniform(0, 10, 2))
    assert (1 - nu) / ((1 + nu) * (1 - 2 * nu)) == pytest.approx(factor, rel=5e-3)


def test_te2_does_not_warn_and_does_not_lock():
    """TE2 at nu = 0.499 needs no correction: its tip deflection is TE3's within 0.5 % (measured
    0.9641 and 0.9650 of Euler-Bernoulli), and it raises no warning.
    """
    mat = pc.IsotropicMaterial(1e4, 0.499)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        w2 = _tip(np.linspace(0, 10, 11), kin="TE2", mat=mat)
    w3 = _tip(np.linspace(0, 10, 11), kin="TE3", mat=mat)
    assert w2 == pytest.approx(w3, rel=5e-3)
