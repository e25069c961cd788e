"""Pre-existing cracks in PD zones (dolfinx_pdcuf.peridynamics.cracks).

Sources: the crossing rule of the module docstring, checked against an independent
bond-by-bond reference (plane sides and a rectangle test in the crack's own coordinates);
the null space of a bond-based stiffness (rigid modes of every connected body, Silling &
Askari 2005: a crack is the set of removed bonds); the damage definition counted by hand; the
cracked-plate COD measured by benchmarks/bench_cracks.py (docs/results.md, "Pre-existing cracks").
"""

from __future__ import annotations

from dataclasses import replace

import h5py
import numpy as np
import pytest

import dolfinx_pdcuf as pc
from dolfinx_pdcuf.errors import InputError
from dolfinx_pdcuf.peridynamics import Box, PDBlock, PDZone, PlanarCrack, TriangulatedCrack, cut_bonds
from dolfinx_pdcuf.peridynamics.bonds import find_neighbours, stencil_offsets

E = 1.0


def _block(lo=(0, 0, 0), hi=(6, 6, 6), dx=1.0, m=3.0, **kw) -> PDBlock:
    return PDBlock(PDZone(Box(lo, hi), dx, E, m=m, **kw))


def _reference_cut(x, table, zero, origin, e1, e2, extent, normal, tol=1e-6):
    """Bond-by-bond reference of the crossing rule for a rectangle crack: origin + s e1 + t e2,
    0 <= s <= extent[0], 0 <= t <= extent[1] (e1, e2 orthonormal), + side along ``normal``.
    """
    cut = np.zeros(table.shape, dtype=bool)
    for i in range(table.shape[0]):
        for k in range(table.shape[1]):
            j = table[i, k]
            if j < 0 or k == zero:
                continue
            di, dj = normal @ (x[i] - origin), normal @ (x[j] - origin)
            if (di >= -tol) == (dj >= -tol):
                continue
            X = x[i] + di / (di - dj) * (x[j] - x[i])
            s, t = e1 @ (X - origin), e2 @ (X - origin)
            cut[i, k] = -tol <= s <= extent[0] + tol and -tol <= t <= extent[1] + tol
    return cut


def _rect(origin, e1, e2, a, b, name="crack") -> PlanarCrack:
    o, e1, e2 = (np.asarray(v, float) for v in (origin, e1, e2))
    return PlanarCrack([o, o + a * e1, o + a * e1 + b * e2, o + b * e2], name=name)


def _lattice(lo, hi, dx, m, layout="cell"):
    grid = PDBlock(PDZone(Box(lo, hi), dx, E, m=m, layout=layout)).grid
    return grid.x, find_neighbours(grid.ijk, stencil_offsets(m))


@pytest.mark.parametrize("flip", [False, True])
def test_crack_on_particles_tie_break(flip):
    """Node layout: the plane y = 2 holds a particle layer. Those particles count on the + side
    (the normal's), so the bonds from them to the other side are cut, bonds in the plane and to
    the + side stay; flipping the normal moves them to the other side.
    """
    x, nb = _lattice((0, 0, 0), (4, 4, 4), 1.0, 2.0, layout="node")
    e1, e2 = np.array([1.0, 0, 0]), np.array([0, 0, 1.0])
    if flip:
        e1, e2 = e2, e1
    n = np.cross(e1, e2)  # (0, -1, 0) unflipped, (0, 1, 0) flipped
    c = _rect((-1, 2, -1), e1, e2, 6, 6)
    assert np.allclose(c.normal, n)
    cut = cut_bonds(x, nb, 1.0, [c])
    side = x[:, 1] >= 2 - 1e-12 if n[1] > 0 else x[:, 1] <= 2 + 1e-12
    j = nb.table
    expect = (j >= 0) & (side[:, None] != side[np.where(j >= 0, j, 0)])
    assert np.array_equal(cut, expect) and cut.sum() > 0
    assert np.array_equal(cut, _reference_cut(x, j, nb.zero, np.array([-1, 2, -1.0]), e1, e2, (6, 6), n))


def test_inclined_crack_through_particles():
    """The plane x + y = 5 (normal (1, 1, 0)/sqrt 2) passes through cell-layout particles
    (e.g. (2.5, 2.5, z)); the cut set equals the bond-by-bond reference.
    """
    x, nb = _lattice((0, 0, 0), (6, 6, 4), 1.0, 2.0)
    e1 = np.array([-1.0, 1.0, 0]) / np.sqrt(2)
    e2 = np.array([0, 0, 1.0])
    o = np.array([5.0, 0.0, -1.0])
    c = _rect(o, e1, e2, 5 * np.sqrt(2), 6)
    cut = cut_bonds(x, nb, 1.0, [c])
    ref = _reference_cut(x, nb.table, nb.zero, o, e1, e2, (5 * np.sqrt(2), 6), np.cross(e1, e2))
    assert np.array_equal(cut, ref) and cut.sum() > 100


def test_crack_ending_inside_the_zone():
    """A crack on y = 3 over x <= 3 only: bonds crossing y = 3 beyond its front stay; a bond that
    crosses exactly on the front is cut (closed crack); the result equals the reference.
    """
    x, nb = _lattice((0, 0, 0), (6, 6, 2), 1.0, 2.0)
    e1, e2 = np.array([1.0, 0, 0]), np.array([0, 0, 1.0])
    o = np.array([-1.0, 3.0, -1.0])
    c = _rect(o, e1, e2, 4.0, 4.0)  # x in [-1, 3]
    cut = cut_bonds(x, nb, 1.0, [c])
    assert np.array_equal(cut, _reference_cut(x, nb.table, nb.zero, o, e1, e2, (4, 4), np.cross(e1, e2)))
    idx = {tuple(np.round(p, 6)): i for i, p in enumerate(x)}

    def bond(p, q):
        i, j = idx[p], idx[q]
        k = int(np.flatnonzero(nb.table[i] == j)[0])
        return cut[i, k]

    assert bond((2.5, 2.5, 0.5), (2.5, 3.5, 0.5))          # crosses at x = 2.5: cut
    assert not bond((3.5, 2.5, 0.5), (3.5, 3.5, 0.5))      # beyond the front: stays
    assert bond((2.5, 2.5, 0.5), (3.5, 3.5, 0.5))          # crosses at x = 3, on the front: cut
    assert not bond((3.5, 2.5, 0.5), (4.5, 3.5, 0.5))


def test_triangulated_crack_equals_planar():
    """The same rectangle as two triangles (TriangulatedCrack) cuts the same bonds (shared edge closed)."""
    x, nb = _lattice((0, 0, 0), (6, 6, 6), 1.0, 3.0)
    c = _rect((1.2, 3.0, -1), (1, 0, 0), (0, 0, 1), 3.3, 8)
    tri = TriangulatedCrack.from_triangles(c.triangles()[:, ::-1], name="t")  # reversed: opposite normal
    # the plane y = 3 holds no particle (cell layout), so the normal's side does not matter
    assert np.array_equal(cut_bonds(x, nb, 1.0, [c]), cut_bonds(x, nb, 1.0, [tri]))


def test_damage_by_hand():
    """4 x 2 x 2 particles, m = 1 (six nearest neighbours), a crack on x = 2: each particle of the
    two middle layers loses 1 of its 4 bonds (phi = 1/4), the end layers (3 bonds) none.
    """
    c = _rect((2, -1, -1), (0, 1, 0), (0, 0, 1), 4, 4)
    b = _block(hi=(4, 2, 2), m=1.0, cracks=[c])
    phi = b.damage
    mid = np.abs(b.x[:, 0] - 2) < 1
    assert np.allclose(phi[mid], 0.25) and np.allclose(phi[~mid], 0.0)
    assert b.n_bonds == b.intact_neighbours.n_bonds - 4


def test_partial_crack_stiffness_symmetric_rigid_modes():
    """A crack over half the section: K^PD symmetric, the 6 rigid modes in its null space and
    only them (the body stays connected).
    """
    c = _rect((-1, 3, -1), (1, 0, 0), (0, 0, 1), 4.0, 8)
    b = _block(hi=(6, 6, 4), cracks=[c])
    K = b.stiffness_scipy().toarray()
    assert np.abs(K - K.T).max() <= 1e-14 * np.abs(K).max()
    R = b.rigid_body_modes()
    assert np.abs(K @ R.T).max() <= 1e-12 * np.abs(K).max()
    w = np.linalg.eigvalsh(K) / np.abs(K).max()
    assert np.all(np.abs(w[:6]) < 1e-12) and w[6] > 1e-4


def test_crack_splits_zone_into_two_bodies():
    """A crack across the whole zone: two bodies, 12 rigid modes (null space of dimension 12)."""
    c = _rect((-1, 3, -1), (1, 0, 0), (0, 0, 1), 8, 8)
    b = _block(cracks=[c])
    w = np.linalg.eigvalsh(b.stiffness_scipy().toarray())
    w /= w[-1]
    assert np.sum(np.abs(w) < 1e-12) == 12 and w[12] > 1e-4


def test_operator_paths_on_a_cut_lattice():
    """The FFT path assumes the uncut lattice: refused for a cracked zone, 'auto' falls back to
    the gather path, which matches K^PD; an uncracked zone keeps the FFT path.
    """
    c = _rect((-1, 3, -1), (1, 0, 0), (0, 0, 1), 4.0, 8)
    for sc in ("none", "volume"):
        b = _block(cracks=[c], surface_correction=sc)
        with pytest.raises(InputError, match="uncut lattice"):
            b.operator("fft")
        op = b.operator()
        assert op.path == "gather"
        u = np.random.default_rng(0).standard_normal(b.n_dofs)
        Ku = b.stiffness_scipy() @ u
        assert np.abs(op.apply(u) - Ku).max() <= 1e-12 * np.abs(Ku).max()
        assert _block(surface_correction=sc).operator().path == "fft"


def test_surface_factors_from_the_uncut_lattice():
    """The surface correction is computed on the intact body, so the crack faces are not
    corrected stiffer: the factors equal those of the uncracked zone.
    """
    c = _rect((-1, 3, -1), (1, 0, 0), (0, 0, 1), 4.0, 8)
    for sc in ("volume", "energy"):
        a, b = _block(surface_correction=sc), _block(surface_correction=sc, cracks=[c])
        assert np.array_equal(a.surface, b.surface)
        assert b.n_bonds < a.n_bonds


def test_several_cracks():
    """Two cracks cut the union of their bonds; damage counts both."""
    c1 = _rect((-1, 2, -1), (1, 0, 0), (0, 0, 1), 4.0, 8, name="a")
    c2 = _rect((3, 4, -1), (1, 0, 0), (0, 0, 1), 4.0, 8, name="b")
    b = _block(cracks=[c1, c2])
    x, nb = b.x, b.intact_neighbours
    both = cut_bonds(x, nb, 1.0, [c1]) | cut_bonds(x, nb, 1.0, [c2])
    assert np.array_equal(b.neighbours.table, nb.without_bonds(both).table)


@pytest.mark.parametrize("verts, match", [
    ([(0, 0, 0), (1, 0, 0), (1, 1, 0.1), (0, 1, 0)], "not in one plane"),
    ([(0, 0, 0), (1, 0, 0), (2, 0, 0)], "collinear"),
    ([(0, 0, 0), (2, 0, 0), (1, 0.2, 0), (2, 2, 0), (0, 2, 0)], "not convex"),
    ([(0, 0, 0), (1, 0, 0), (1, 0, 0), (0, 1, 0)], "repeat a corner"),
    ([(0, 0, 0), (1, 0, 0)], "at least three"),
    ([(0, 0, np.nan), (1, 0, 0), (0, 1, 0)], "NaN"),
])
def test_bad_polygons(verts, match):
    with pytest.raises(InputError, match=match):
        PlanarCrack(verts)


def test_bad_crack_inputs():
    with pytest.raises(InputError, match="degenerate"):
        TriangulatedCrack(np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0.0]]), np.array([[0, 1, 2]]))
    with pytest.raises(InputError, match="out of range"):
        TriangulatedCrack(np.eye(3), np.array([[0, 1, 3]]))
    with pytest.raises(InputError, match="cracks"):
        PDZone(Box((0, 0, 0), (6, 6, 6)), 1.0, E, cracks="crack")
    with pytest.raises(InputError, match="repeat"):
        PDZone(Box((0, 0, 0), (6, 6, 6)), 1.0, E, cracks=[_rect((0, 3, 0), (1, 0, 0), (0, 0, 1), 2, 2)] * 2)
    with pytest.raises(InputError, match="cuts no bond"):
        _block(cracks=[_rect((0, 10, 0), (1, 0, 0), (0, 0, 1), 2, 2)])
    # three cracks boxing in the corner particle (0.5, 0.5, 0.5) of an m = 1 lattice
    box = [_rect((1, 0, 0), (0, 1, 0), (0, 0, 1), 1, 1, "x"), _rect((0, 1, 0), (1, 0, 0), (0, 0, 1), 1, 1, "y"),
           _rect((0, 0, 1), (1, 0, 0), (0, 1, 0), 1, 1, "z")]
    with pytest.raises(InputError, match=r"cut every bond of 1 particles \(first at \(0.5, 0.5, 0.5\)\)"):
        _block(hi=(3, 3, 3), m=1.0, cracks=box)


def test_polygon_vertices_accepted():
    """cracks= takes a polygon's vertex list; the zone stores PlanarCrack objects."""
    z = PDZone(Box((0, 0, 0), (6, 6, 6)), 1.0, E, cracks=[[(0, 3, 0), (4, 3, 0), (4, 3, 6), (0, 3, 6)]])
    assert isinstance(z.cracks[0], PlanarCrack) and z.cracks[0].name == "crack0"


def test_scene_crack_leaving_the_core():
    """S1 with a crack in the PD part: accepted inside the core; a crack running out of the core
    into the beam (here along y+, 5 mm past the core face y = 60) is refused with the growth (whole
    grid spacings: 6 at dx = 2).
    """
    from dolfinx_pdcuf.scene.builder import build
    from dolfinx_pdcuf.scene.builtin import bar_scene

    case = bar_scene("L4", dx=2.0)
    part = case.scene.zones[0]
    inside = _rect((-6, 50, -6), (1, 0, 0), (0, 0, 1), 8.0, 12.0)  # x <= 2, open to the free faces
    ok = replace(part, zone=replace(part.zone, cracks=(inside,)))
    model = build(replace(case.scene, zones=(ok,)))
    assert model.blocks[0].damage.max() > 0.2
    out = _rect((0, 45, -6), (0, 1, 0), (0, 0, 1), 20.0, 12.0)  # the plane x = 0, 45 <= y <= 65
    bad = replace(part, zone=replace(part.zone, cracks=(out,)))
    with pytest.raises(InputError, match=r"y\+ by 6 \(to y = 66\)"):
        build(replace(case.scene, zones=(bad,)))
    with pytest.raises(InputError, match="cracks"):
        pc.PDPart("z", (-5, 40, -5), (5, 60, 5), 2.0, 1e4, cracks=42)


def test_output_damage_and_crack_surfaces(tmp_path):
    """write_hybrid_xdmf writes the damage per particle and the crack triangles (cracks_<zone>)."""
    import meshio

    from dolfinx_pdcuf.coupling.hybrid import HybridModel
    from dolfinx_pdcuf.coupling.ties import Tie
    from dolfinx_pdcuf.io import xdmf as output

    mat = pc.IsotropicMaterial(1.0e4, 0.25)
    sec = pc.CrossSection.rectangle(10, 10, mat, element="L4", n=(1, 1))
    left = pc.Beam(sec, "L4", pc.AxialMesh((0.0, 40.0), "B2"), name="left")
    right = pc.Beam(sec, "L4", pc.AxialMesh((60.0, 100.0), "B2"), name="right")
    beams = pc.BeamModel([left, right], [pc.Clamp(0.0)], [pc.SurfaceTraction(100.0, None, total_force=(0, 100.0, 0))])
    crack = _rect((-6, 51, -6), (1, 0, 0), (0, 0, 1), 8.0, 12.0, name="edge")
    block = PDBlock(PDZone(Box((-5.0, 40.0, -5.0), (5.0, 60.0, 5.0)), dx=2.0, E=1.0e4, m=3, layout="node",
                           name="bar", cracks=[crack]))
    sol = HybridModel(beams, [block], [Tie(0, "left"), Tie(0, "right")]).solve_kkt()
    written = output.write_hybrid_xdmf(sol, tmp_path, n_sub=1)
    assert "cracks_bar" in written
    with h5py.File(written["pd_bar"][1], "r") as f:
        assert np.array_equal(f["fields/damage"][:], block.damage) and f["fields/damage"][:].max() > 0.2
    m = meshio.read(written["cracks_bar"][0])
    assert m.cells[0].type == "triangle" and m.cells[0].data.shape == (2, 3)
    assert np.allclose(m.points[m.cells[0].data].reshape(-1, 3), crack.triangles().reshape(-1, 3))
    assert np.array_equal(m.cell_data["crack"][0], [0, 0])


def test_cracked_plate_cod_regression():
    """The stand-alone cracked plate of benchmarks/bench_cracks.py at dx = 2 (2,400 dofs): the
    crack opening at the centre and the elongation as measured there (docs/results.md,
    "Pre-existing cracks", first row), to 1e-4; the opening also within 25 % of the 3D solid's
    value at the same points (the table's solid column; PD is +5.3 % off at this coarsest grid).
    """
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    try:
        from bench_cracks import plate_pd
    finally:
        sys.path.pop(0)
    r = plate_pd(2.0)
    assert r["dofs"] == 2400
    assert abs(r["cod"] / PLATE_COD_DX2 - 1) < 1e-4 and abs(r["elong"] / PLATE_ELONG_DX2 - 1) < 1e-4
    assert abs(r["cod"] / PLATE_COD_SOLID_DX2 - 1) < 0.25


#: Measured by benchmarks/bench_cracks.py plate (docs/results.md): PD at dx = 2 and the solid.
PLATE_COD_DX2 = 0.0283384
PLATE_ELONG_DX2 = 0.0408021
PLATE_COD_SOLID_DX2 = 0.02692


def test_solid_slit():
    """The solid's zero-width slit: a 2 x 2 section (4 cells) with the crack over the cells x > 0 on
    y = 1: the 3 section nodes on x = 1 (free edge) are duplicated, those on x = 0 (the crack
    front, shared with uncracked cells) are not; in tension the faces open behind the front only.
    """
    from mpi4py import MPI

    from dolfinx_pdcuf.solid import Slit, SolidModel

    mat = pc.IsotropicMaterial(1.0e3, 0.25)
    sec = pc.CrossSection.rectangle(2.0, 2.0, mat, element="L4", n=(2, 2))
    crack = pc.Rect(0.0, 1.0, -1.0, 1.0)
    plain = SolidModel(sec, y=(0.0, 1.0, 2.0), n_layers=1, comm=MPI.COMM_SELF)
    model = SolidModel(sec, y=(0.0, 1.0, 2.0), n_layers=1, slits=[Slit(1.0, crack)], comm=MPI.COMM_SELF)
    nv = lambda m: m.mesh.topology.index_map(0).size_local  # noqa: E731
    assert nv(plain) == 27 and nv(model) == 30
    sol = model.solve([pc.Clamp(0.0)], [pc.SurfaceTraction(2.0, None, traction=(0.0, 1.0, 0.0))])
    e = 1e-4
    u = sol.displacement([[0.9, 1 + e, 0.0], [0.9, 1 - e, 0.0], [-0.5, 1 + e, 0.0], [-0.5, 1 - e, 0.0]])[:, 1]
    assert u[0] - u[1] > 1e-4 and abs(u[2] - u[3]) < 1e-3 * (u[0] - u[1])
    with pytest.raises(InputError, match="not an axial mesh layer"):
        SolidModel(sec, y=(0.0, 2.0), n_layers=2, slits=[Slit(0.5, crack)], comm=MPI.COMM_SELF)
    with pytest.raises(InputError, match="conform"):
        SolidModel(sec, y=(0.0, 1.0, 2.0), n_layers=1, slits=[Slit(1.0, pc.Rect(0.0, 0.5, -1.0, 1.0))],
                   comm=MPI.COMM_SELF)


def test_crack_from_gmsh_surface():
    """A crack from a meshed gmsh surface (the rectangle 1.2 <= x <= 4.5, -1 <= z <= 7 on y = 3, in
    triangles) cuts the same bonds as the PlanarCrack of that rectangle.
    """
    import gmsh

    x, nb = _lattice((0, 0, 0), (6, 6, 6), 1.0, 3.0)
    gmsh.initialize()
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add("crack")
        s = gmsh.model.occ.addRectangle(1.2, -1.0, 0.0, 3.3, 8.0)  # in the (x, y) plane at z = 0
        gmsh.model.occ.rotate([(2, s)], 0, 0, 0, 1, 0, 0, np.pi / 2)  # y -> z
        gmsh.model.occ.translate([(2, s)], 0, 3.0, 0)
        gmsh.model.occ.synchronize()
        gmsh.option.setNumber("Mesh.MeshSizeMax", 2.0)
        gmsh.model.mesh.generate(2)
        crack = TriangulatedCrack.from_gmsh(s, name="g")
        with pytest.raises(InputError, match="not in the gmsh model"):
            TriangulatedCrack.from_gmsh(s + 10)
    finally:
        gmsh.finalize()
    assert crack.cells.shape[0] > 2 and np.allclose(crack.points[:, 1], 3.0)
    ref = _rect((1.2, 3.0, -1), (1, 0, 0), (0, 0, 1), 3.3, 8)
    assert np.array_equal(cut_bonds(x, nb, 1.0, [crack]), cut_bonds(x, nb, 1.0, [ref]))
