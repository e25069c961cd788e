"""Output files, plots and progress reporting (the parts without the coupled scene).

The beam files are read back with h5py (independently of dolfinx) and their nodal fields
checked against :class:`BeamSolution` evaluated at the same node coordinates: the writer
evaluates the beam at the nodes, so the values must agree to round-off (tolerance 1e-10
relative to the field's maximum, a few hundred ulps of the sparse products). The particle
files are read back with meshio (an independent XDMF reader) and h5py and must be bit-exact.
"""

from __future__ import annotations

import logging
import re
import xml.etree.ElementTree as ET

import h5py
import numpy as np
import pytest
from mpi4py import MPI

import dolfinx_pdcuf as pc
from dolfinx_pdcuf import progress
from dolfinx_pdcuf.io import plots
from dolfinx_pdcuf.io import xdmf as output
from dolfinx_pdcuf.materials import voigt_to_tensor, von_mises
from dolfinx_pdcuf.peridynamics import Box, PDBlock, PDZone
from dolfinx_pdcuf.peridynamics.fields import pd_particle_fields, pd_strain

serial = pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="serial beam / PD / plot objects")

MAT = pc.IsotropicMaterial(1.0e4, 0.25)
HOLE = pc.Rect(0.0, 5.0, 0.0, 5.0)
RTOL = 1e-10  # round-off of the nodal evaluation (see the module docstring)


def _shared(tmp_path):
    """One folder for all ranks (pytest gives every rank its own tmp_path)."""
    return MPI.COMM_WORLD.bcast(tmp_path, root=0)


def _solve(case: str) -> pc.BeamSolution:
    """Small cantilevers (10 x 10 x 100, tip load): the kinematics under test (the beam
    model is serial; under MPI every rank holds the same solution).
    """
    segments = None
    if case == "L9":
        sec = pc.CrossSection.rectangle(10, 10, MAT, element="L9", n=(2, 2))
        beam = pc.Beam(sec, "L9", pc.AxialMesh.uniform(0, 100, 4, "B3"))
    elif case == "TE3":
        sec = pc.CrossSection.rectangle(10, 10, MAT, element="L4", n=(2, 2))
        beam = pc.Beam(sec, "TE3", pc.AxialMesh.uniform(0, 100, 3, "B4"))
    elif case == "L4-B2":
        sec = pc.CrossSection.rectangle(10, 10, MAT, element="L4", n=(2, 2))
        beam = pc.Beam(sec, "L4", pc.AxialMesh.uniform(0, 100, 6, "B2"))
    elif case == "L6":
        sec = pc.CrossSection.rectangle(10, 10, MAT, element="L6", n=(2, 2))
        beam = pc.Beam(sec, "L6", pc.AxialMesh.uniform(0, 100, 4, "B3"))
    elif case == "L9-holed":
        sec = pc.CrossSection.rectangle(10, 10, MAT, element="L9", mesh_size=5.0, footprints={"hole": HOLE})
        segments = [pc.BeamSegment(0, 50), pc.BeamSegment(50, 75, exclude_footprints=True),
                    pc.BeamSegment(75, 100)]
        beam = pc.Beam(sec, "L9", pc.AxialMesh.uniform(0, 100, 4, "B3"), segments=segments)
    else:  # pragma: no cover
        raise ValueError(case)
    model = pc.BeamModel([beam], [pc.Clamp(0.0)], [pc.SurfaceTraction(100.0, None, total_force=(0, 0, -1.0))])
    return model.solve()


CASES = {  # case -> (XDMF topology, nodes per cell, output degree)
    "L9": ("Hexahedron_27", 27, 2),
    "TE3": ("Hexahedron_27", 27, 2),
    "L4-B2": ("Hexahedron", 8, 1),
    "L6": ("Tetrahedron_10", 10, 2),
    "L9-holed": ("Hexahedron_27", 27, 2),
}


@pytest.fixture(scope="module")
def solutions() -> dict[str, pc.BeamSolution]:
    return {case: _solve(case) for case in CASES}


def _read_beam(h5path) -> dict[str, np.ndarray]:
    with h5py.File(h5path, "r") as f:
        out = {"x": f["Mesh/mesh/geometry"][:], "cells": f["Mesh/mesh/topology"][:],
               "component": f["MeshTags/component/Values"][:]}
        for name in ("u", "strain", "stress", "von_mises"):
            out[name] = f[f"Function/{name}/0"][:]
    return out


def _tensor_to_voigt(T: np.ndarray, engineering_shear: bool) -> np.ndarray:
    T = T.reshape(-1, 3, 3)
    f = 2.0 if engineering_shear else 1.0
    return np.column_stack([T[:, 0, 0], T[:, 1, 1], T[:, 2, 2], f * T[:, 1, 2], f * T[:, 0, 2], f * T[:, 0, 1]])


# --------------------------------------------------------------------- beam files
@pytest.mark.parametrize("case", list(CASES))
def test_beam_xdmf_round_trip(solutions, case, tmp_path):
    """Also under mpirun: the output mesh is distributed over COMM_WORLD, the file is one."""
    comm = MPI.COMM_WORLD
    sol = solutions[case]
    beam = sol.model.beams[0]
    written = output.write_beam_xdmf(sol, _shared(tmp_path), n_sub=3, comm=comm)
    comm.barrier()
    xdmf, h5 = written[beam.name]
    topo, npc, degree = CASES[case]
    assert f'TopologyType="{topo}"' in xdmf.read_text()
    d = _read_beam(h5)
    assert d["cells"].shape[1] == npc

    # Cell count: every section cell in every layer (3 per axial element), minus the hole's
    # cells in the holed segment; triangles become 3 tetrahedra per prism.
    per_prism = 3 if beam.section.cell_type == "triangle" else 1
    layers = 3 * beam.axial.num_elements
    expected = beam.section.num_cells * layers
    if case == "L9-holed":
        n_hole = beam.section.cells().size - beam.segment_cells(1).size
        expected -= n_hole * 3 * beam.segment_elements(1).size
    assert d["cells"].shape[0] == per_prism * expected

    X = d["x"]
    ends = np.asarray(beam.axial.ends)
    dist = np.abs(X[:, 1][:, None] - ends[None, :]).min(axis=1)
    # Displacement is continuous: every node except hole-face nodes (evaluated 1e-9 L off).
    if case == "L9-holed":
        on_face = (np.isclose(X[:, 1], 50.0) | np.isclose(X[:, 1], 75.0)) & HOLE.contains(X[:, [0, 2]], tol=1e-9)
        on_face_bottom = np.isclose(X[:, 1], 50.0) & HOLE.contains(X[:, [0, 2]], tol=1e-9) \
            & ~np.isclose(X[:, 0], 0.0) & ~np.isclose(X[:, 2], 0.0)
        assert on_face_bottom.any()
        ok = ~on_face
        # nodes of the hole's bottom face (beam material only below): one-sided, 1e-9 L off
        ub = sol.displacement(X[on_face_bottom] - [0.0, 1e-7, 0.0])
        assert np.allclose(d["u"][on_face_bottom], ub, rtol=0, atol=1e-7 * np.abs(d["u"]).max())
    else:
        ok = np.ones(X.shape[0], dtype=bool)
    u_ref = sol.displacement(X[ok])
    umax = np.abs(u_ref).max()
    assert umax > 0
    assert np.abs(d["u"][ok] - u_ref).max() <= RTOL * umax

    # Strains and stresses jump at element ends: compare away from them (one-sided there).
    inner = ok & (dist > 1e-6 * (ends[-1] - ends[0]))
    eps_ref, sig_ref = sol.strain(X[inner]), sol.stress(X[inner])
    eps = _tensor_to_voigt(d["strain"][inner], engineering_shear=True)
    sig = _tensor_to_voigt(d["stress"][inner], engineering_shear=False)
    assert np.abs(eps - eps_ref).max() <= RTOL * np.abs(eps_ref).max()
    assert np.abs(sig - sig_ref).max() <= RTOL * np.abs(sig_ref).max()
    assert np.allclose(d["stress"].reshape(-1, 3, 3), d["stress"].reshape(-1, 3, 3).transpose(0, 2, 1))
    assert np.allclose(d["von_mises"][inner].ravel(), von_mises(sig_ref), rtol=1e-10)
    assert np.all(d["component"] == 0)

    if case == "L9-holed":  # no output cell inside the hole over its axial range
        c = X[d["cells"][:, :8]].mean(axis=1)
        in_hole = (c[:, 1] > 50) & (c[:, 1] < 75) & HOLE.contains(c[:, [0, 2]])
        assert not in_hole.any()
        assert ((c[:, 1] > 50) & (c[:, 1] < 75)).any()


@serial
def test_beam_output_degree_and_layers(solutions):
    sol = solutions["L9"]
    beam = sol.model.beams[0]
    m = output.beam_output_mesh(beam)  # default n_sub = 2 x axial degree (B3: 4)
    assert m.degree == 2 and m.y_layers.size == 4 * 4 + 1
    assert output.beam_output_mesh(solutions["L4-B2"].model.beams[0]).degree == 1
    assert output.beam_output_mesh(beam, degree=1).degree == 1
    with pytest.raises(pc.InputError, match="degree"):
        output.beam_output_mesh(beam, degree=3)
    with pytest.raises(pc.InputError, match="n_sub"):
        output.beam_output_mesh(beam, n_sub=0)
    with pytest.raises(pc.InputError, match="formats"):
        output.write_beam_xdmf(sol, "unused", formats=("vtk",))


@serial
def test_beam_vtx(solutions, tmp_path):
    from dolfinx import io

    if not io.has_adios2:
        pytest.skip("dolfinx built without ADIOS2")
    sol = solutions["TE3"]
    written = output.write_beam_xdmf(sol, tmp_path, formats=("xdmf", "vtx"))
    bp = written["beam"][-1]
    assert bp.suffix == ".bp" and bp.is_dir() and (bp / "md.idx").stat().st_size > 0
    adios2 = pytest.importorskip("adios2")  # reading back needs the ADIOS2 Python bindings
    with adios2.FileReader(str(bp)) as f:
        u = f.read("u")
        x = f.read("geometry")
    assert np.abs(u.reshape(-1, 3) - sol.displacement(x)).max() <= RTOL * np.abs(u).max()


@serial
def test_voigt_and_von_mises():
    s = np.array([[1.0, 2.0, 3.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0, 0.0, 1.0]])
    assert np.allclose(von_mises(s), [np.sqrt(3.0), np.sqrt(3.0)])  # 0.5*(1+1+4)=3; 3*tau^2
    T = voigt_to_tensor([[1, 2, 3, 4, 5, 6]], engineering_shear=True)[0]
    assert np.allclose(T, [[1, 3, 2.5], [3, 2, 2], [2.5, 2, 3]])


# --------------------------------------------------------------------- particles
def _pd_block() -> tuple[PDBlock, np.ndarray]:
    block = PDBlock(PDZone(Box((0.0, 0.0, 0.0), (4.0, 6.0, 4.0)), dx=1.0, E=1.0e4, m=3.0))
    x = block.x
    # homogeneous strain eps_yy = 1e-3 (u = eps . x): the bulk energy density is C11 eps^2 / 2
    u = np.column_stack([np.zeros(len(x)), 1e-3 * x[:, 1], np.zeros(len(x))])
    return block, u


@serial
def test_particles_round_trip(tmp_path):
    meshio = pytest.importorskip("meshio")
    block, u = _pd_block()
    x = block.x
    W = block.energy_density(u.ravel())
    tied = x[:, 1] < 1.0
    zone = np.full(len(x), 3, dtype=np.int32)
    voigt = np.tile(np.arange(6.0), (len(x), 1))
    path = output.write_particles_xdmf(tmp_path / "pd.xdmf", x,
                                       {"u": u, "energy_density": W, "zone": zone, "tied": tied, "eps": voigt})
    m = meshio.read(path)
    assert np.array_equal(m.points, x)
    assert m.cells[0].type == "vertex" and len(m.cells[0].data) == len(x)
    assert np.array_equal(m.point_data["u"], u)
    assert np.array_equal(m.point_data["energy_density"], W)
    assert np.array_equal(m.point_data["zone"], zone)
    assert np.array_equal(m.point_data["tied"], tied.astype(np.int32))
    assert np.array_equal(m.point_data["eps"], voigt)
    root = ET.parse(path).getroot()
    kinds = {a.get("Name"): a.get("AttributeType") for a in root.iter("Attribute")}
    assert kinds == {"u": "Vector", "energy_density": "Scalar", "zone": "Scalar", "tied": "Scalar", "eps": "Matrix"}
    assert W.max() > 0

    # Forces on tied particles (as the interface multipliers will be): vectors + magnitude.
    f = np.column_stack([np.zeros(tied.sum()), -np.ones(tied.sum()), np.zeros(tied.sum())])
    vpath = output.write_vectors(tmp_path / "forces.xdmf", x[tied], f, name="interface_force")
    with h5py.File(vpath.with_suffix(".h5"), "r") as h:
        assert np.array_equal(h["geometry"][:], x[tied])
        assert np.array_equal(h["fields/interface_force"][:], f)
        assert np.allclose(h["fields/magnitude"][:], 1.0)


@serial
def test_particles_bad_input(tmp_path):
    with pytest.raises(pc.InputError, match=r"\(n, 3\)"):
        output.write_particles_xdmf(tmp_path / "a.xdmf", np.zeros((4, 2)))
    with pytest.raises(pc.InputError, match="rows"):
        output.write_particles_xdmf(tmp_path / "a.xdmf", np.zeros((4, 3)), {"w": np.zeros(3)})
    with pytest.raises(pc.InputError, match=".xdmf"):
        output.write_particles_xdmf(tmp_path / "a.h5", np.zeros((4, 3)))


# --------------------------------------------------------------------- plots
def _is_png(p) -> bool:
    return p.stat().st_size > 1000 and p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@serial
def test_plots(solutions, tmp_path):
    sol, holed = solutions["L9"], solutions["L9-holed"]
    block, u = _pd_block()
    p1 = plots.plot_displacement_along_line(
        tmp_path / "line.png", {"L9": sol, "TE3": solutions["TE3"]}, (0, 0, 0), (0, 100, 0),
        component="z", markers={"PD": (block.x, u)})
    p2 = plots.plot_section_stress(tmp_path / "section.png", holed, 60.0, "yy")
    p3 = plots.plot_section_stress(tmp_path / "section_tri.png", solutions["L6"], 10.0, "von_mises")
    p4 = plots.plot_deformed(tmp_path / "deformed.png", holed, particles=(block.x + [0, 100, 0], u))
    p5 = plots.plot_pareto(tmp_path / "pareto.png", [1.0, 2.0, 4.0, 3.0], [0.1, 0.02, 0.001, 0.05],
                           labels=["TE1", "TE3", "L9", "TE2"], groups=["TE", "TE", "LE", "TE"])
    solid = pc.SolidModel(sol.model.beams[0].section, y=(0.0, 100.0), n_layers=4, degree=1).solve(
        [pc.Clamp(0.0)], [pc.SurfaceTraction(100.0, None, total_force=(0, 0, -1.0))])
    p6 = plots.plot_section_stress(tmp_path / "section_solid.png", solid, 50.0, "yy")
    assert all(_is_png(p) for p in (p1, p2, p3, p4, p5, p6))
    # the solid's own XDMF (vertex displacement) through the wrapper
    xs = output.write_solid_xdmf(solid, tmp_path / "solid.xdmf")
    with h5py.File(xs.with_suffix(".h5"), "r") as f:
        X, U = f["Mesh/mesh/geometry"][:], f["Function/u/0"][:]
    assert np.abs(U - solid.displacement(X)).max() <= 1e-10 * np.abs(U).max()
    assert list(plots.pareto_front([1.0, 2.0, 4.0, 3.0], [0.1, 0.02, 0.001, 0.05])) == [0, 1, 2]
    with pytest.raises(pc.InputError, match="positive"):
        plots.plot_pareto(tmp_path / "bad.png", [0.0, 1.0], [0.1, 0.2])
    with pytest.raises(pc.InputError, match="component"):
        plots.plot_section_stress(tmp_path / "bad.png", sol, 10.0, "qq")


@serial
def test_section_samples_stay_in_their_cells(solutions):
    """The contour samples of a cell lie inside that cell (the per-cell stress is drawn)."""
    sec = solutions["L6"].model.beams[0].section
    cells = np.arange(sec.num_cells, dtype=np.int32)
    xz, tri = plots._cell_samples(sec, cells, 4, 1e-6)
    npc = xz.shape[0] // cells.size
    owner = sec.locate(xz, tol=0.0)
    assert np.array_equal(owner, np.repeat(cells, npc))
    assert tri.max() < xz.shape[0]


# --------------------------------------------------------------------- progress
class FakeClock:
    """A clock for :class:`progress.Progress` that reads ``t``, advanced by hand in the tests."""

    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        """The current time t in seconds."""
        return self.t


@serial
def test_progress_quiet_when_fast(caplog):
    clock = FakeClock()
    caplog.set_level(logging.INFO, logger="dolfinx_pdcuf")
    with progress.Progress("fast", total=100, clock=clock) as p:
        for _ in range(100):
            clock.t += 0.015  # 1.5 s in all: below the 2 s delay
            p.update()
    assert p.lines == 0 and not caplog.records


@serial
def test_progress_lines_when_slow(caplog):
    clock = FakeClock()
    caplog.set_level(logging.INFO, logger="dolfinx_pdcuf")
    p = progress.Progress("PD assembly", total=10, unit="blocks", clock=clock)
    for _ in p.track(range(10)):
        clock.t += 1.0
    msgs = [r.getMessage() for r in caplog.records]
    # lines at t = 2, 4, 6, 8, 10 s (delay 2 s, interval 2 s) and the closing line
    assert len(msgs) == 6 == p.lines
    assert msgs[0] == "PD assembly: 2/10 blocks (20 %), 1 blocks/s, ETA 8.0 s"
    assert msgs[-1] == "PD assembly: done, 10 blocks in 10.0 s (1 blocks/s)"


@serial
def test_progress_silent_by_default_and_enable_logging():
    """The package sets no level and adds only a NullHandler: with Python's default root
    level (WARNING) a slow phase prints nothing; enable_logging() shows its lines.
    """
    import io

    pkg = logging.getLogger("dolfinx_pdcuf")
    root = logging.getLogger()
    saved = (root.level, pkg.level, list(pkg.handlers))
    seen: list[logging.LogRecord] = []

    class Catch(logging.Handler):
        def emit(self, record):
            seen.append(record)

    catch = Catch()
    root.addHandler(catch)
    try:
        root.setLevel(logging.WARNING)
        pkg.setLevel(logging.NOTSET)
        assert all(isinstance(h, logging.NullHandler) for h in pkg.handlers)
        clock = FakeClock()
        with progress.Progress("slow", total=3, clock=clock) as p:
            for _ in range(3):
                clock.t += 5.0
                p.update()
        assert not seen
        stream = io.StringIO()
        progress.enable_logging(stream=stream)
        progress.enable_logging(stream=stream)  # idempotent: one handler
        with progress.Progress("slow", total=3, clock=clock) as p:
            for _ in range(3):
                clock.t += 5.0
                p.update()
        text = stream.getvalue()
        assert text.count("slow: ") == 4 and "ETA" in text
    finally:
        root.removeHandler(catch)
        root.setLevel(saved[0])
        pkg.setLevel(saved[1])
        pkg.handlers[:] = saved[2]


@serial
def test_progress_ksp_monitor(caplog):
    from petsc4py import PETSc

    clock = FakeClock()
    caplog.set_level(logging.INFO, logger="dolfinx_pdcuf")
    p = progress.Progress("CG", unit="its", delay=0.0, interval=1e-9, clock=clock)
    mon = p.ksp_monitor(rtol=1e-8)

    def ticking(ksp, its, rnorm):
        clock.t += 1.0
        mon(ksp, its, rnorm)

    n = 50
    A = PETSc.Mat().createAIJ([n, n], nnz=3, comm=MPI.COMM_SELF)
    for i in range(n):  # 1D Laplacian
        A.setValue(i, i, 2.0)
        if i:
            A.setValue(i, i - 1, -1.0)
            A.setValue(i - 1, i, -1.0)
    A.assemble()
    b = A.createVecLeft()
    b.set(1.0)
    x = A.createVecRight()
    ksp = PETSc.KSP().create(MPI.COMM_SELF)
    ksp.setOperators(A)
    ksp.setType("cg")
    ksp.getPC().setType("none")
    ksp.setTolerances(rtol=1e-8)
    ksp.setMonitor(ticking)
    ksp.solve(b, x)
    its = ksp.getIterationNumber()
    for obj in (ksp, A, b, x):
        obj.destroy()
    msgs = [r.getMessage() for r in caplog.records]
    assert its > 5 and len(msgs) == its + 1  # one line per monitor call (iterations 0..its)
    assert re.search(r"CG: \d+ its, .* relative residual .*, ETA", msgs[-1])


@serial
def test_tables():
    s = progress.SolveSummary("KKT solve", dofs={"FE": 1200, "PD": 30000}, times={"assemble": 1.25, "solve": 3.5},
                              residuals={"backward": 1.2345678e-13}, extra={"ksp": "preonly"}, memory_mb=512.0)
    d = s.as_dict()
    assert d["dofs_PD"] == 30000 and d["time_solve"] == 3.5 and d["ksp"] == "preonly"
    text = s.table()
    lines = text.splitlines()
    assert lines[0] == "KKT solve"
    assert any(re.fullmatch(r"residual_backward\s+1\.235e-13", ln) for ln in lines)
    rows = [{"model": "TE3", "dofs": 120, "error": 0.0123456}, {"model": "L9", "dofs": 4800, "error": 1e-4}]
    t = progress.format_table(rows).splitlines()
    assert t[0].split() == ["model", "dofs", "error"]
    assert t[2].split() == ["TE3", "120", "0.01235"] and t[3].split() == ["L9", "4800", "0.0001"]
    # numbers right-aligned: the columns end at the same place
    assert t[2].index("120") + 3 == t[3].index("4800") + 4
    assert progress.peak_memory_mb() > 1.0


@serial
@pytest.mark.parametrize("element", ["L4", "L3"])
def test_section_subdivision(element, tmp_path):
    """TE4 on a one-cell section: the output cuts the cell in-plane (TE4 / degree 2 -> 2 x 2)
    and still carries the beam field at every node; the subdivided mesh is conforming (the
    volume of the extrusion is the section area times the length).
    """
    import ufl
    from dolfinx import fem
    from dolfinx.mesh import compute_midpoints, exterior_facet_indices

    sec = pc.CrossSection.rectangle(10, 10, MAT, element=element, n=(1, 1))
    beam = pc.Beam(sec, "TE4", pc.AxialMesh.uniform(0, 100, 2, "B3"))
    sol = pc.BeamModel([beam], [pc.Clamp(0.0)], [pc.SurfaceTraction(100.0, None, total_force=(0, 0, -1.0))]).solve()
    assert output.default_section_sub(beam, 2) == 2
    m = output.beam_output_mesh(beam, n_sub=2)
    vol = fem.assemble_scalar(fem.form(fem.Constant(m.mesh, 1.0) * ufl.dx(domain=m.mesh)))
    assert vol == pytest.approx(10 * 10 * 100, rel=1e-12)
    tdim = 3
    m.mesh.topology.create_connectivity(tdim - 1, tdim)
    # conforming: exterior facets only on the box surface (none inside)
    ext = exterior_facet_indices(m.mesh.topology)
    mid = compute_midpoints(m.mesh, tdim - 1, ext)
    on_box = np.isclose(np.abs(mid[:, 0]), 5) | np.isclose(np.abs(mid[:, 2]), 5) | np.isclose(mid[:, 1], 0) \
        | np.isclose(mid[:, 1], 100)
    assert on_box.all()
    written = output.write_beam_xdmf(sol, tmp_path, n_sub=2)
    d = _read_beam(written["beam"][1])
    # per layer: every section cell -> 4 sub-cells; a quad -> a hexahedron, a triangle -> 3 tetrahedra
    per_layer = 4 * sec.num_cells * (1 if element == "L4" else 3)
    assert d["cells"].shape[0] == per_layer * 4
    u_ref = sol.displacement(d["x"])
    assert np.abs(d["u"] - u_ref).max() <= RTOL * np.abs(u_ref).max()


@serial
def test_pd_strain_and_fields(tmp_path):
    """A homogeneous strain is recovered exactly at every particle, surface ones included
    (the least-squares gradient is exact for affine fields).
    """
    block, _ = _pd_block()
    x = block.x
    G = np.array([[1.0, 2.0, 0.5], [-1.0, 3.0, 0.0], [0.25, 0.0, -2.0]]) * 1e-3
    u = x @ G.T + [0.1, -0.2, 0.3]
    eps = pd_strain(block, u.ravel())
    S = 0.5 * (G + G.T)
    ref = [S[0, 0], S[1, 1], S[2, 2], 2 * S[1, 2], 2 * S[0, 2], 2 * S[0, 1]]
    assert np.abs(eps - ref).max() <= 1e-12
    # small chunks give the same result as one batch
    assert np.array_equal(pd_strain(block, u, chunk=7), eps)
    tied = block.surface_layer("y-")
    f = pd_particle_fields(block, u.ravel(), tied=tied, zone=2)
    assert f["tied"].sum() == np.unique(tied).size and np.all(f["zone"] == 2)
    assert np.allclose(f["strain"], np.broadcast_to(S, f["strain"].shape), atol=1e-12)
    path = output.write_particles_xdmf(tmp_path / "pd.xdmf", x, f)
    root = ET.parse(path).getroot()
    kinds = {a.get("Name"): a.get("AttributeType") for a in root.iter("Attribute")}
    assert kinds["strain"] == "Tensor" and kinds["tied"] == "Scalar"


def _interior_error(sol, n_sub, section_sub=None, n=400, seed=0):
    """Max |u_file - u_beam| at random points inside the beam, relative to max |u|."""
    from dolfinx import geometry

    beam = sol.model.beams[0]
    out = output.beam_output_mesh(beam, n_sub=n_sub, section_sub=section_sub)
    fu = output._beam_functions(sol, out)[0]
    rng = np.random.default_rng(seed)
    P = rng.uniform([-5, 0, -5], [5, 100, 5], size=(n, 3)) * [0.999, 1, 0.999]
    msh = out.mesh
    tree = geometry.bb_tree(msh, 3)
    hits = geometry.compute_colliding_cells(msh, geometry.compute_collisions_points(tree, P), P)
    cells = np.array([hits.links(i)[0] for i in range(n)], dtype=np.int32)
    u = fu.eval(P, cells)
    ref = sol.displacement(P)
    return np.abs(u - ref).max() / np.abs(ref).max()


@serial
def test_output_space_holds_the_kinematics(solutions):
    """Inside the cells, not only at the nodes: L4 x B2 lies in Q1 and L9 x B3 in Q2, so the
    written field is the beam field to round-off even with one layer per element; TE3 x B4
    (cubic) is interpolated, with an error that falls with the layers (about h^3).
    """
    assert _interior_error(solutions["L4-B2"], n_sub=1) < 1e-10
    assert _interior_error(solutions["L9"], n_sub=1) < 1e-10
    e1 = _interior_error(solutions["TE3"], n_sub=1, section_sub=1)
    e3 = _interior_error(solutions["TE3"], n_sub=3, section_sub=3)
    assert e3 < e1 / 5 and e3 < 1e-2


@serial
def test_two_beams_one_file_each(tmp_path):
    """A model with two beams (as either side of a PD zone) writes one file per beam, each
    with its own beam's field (the beams are evaluated with their own operators).
    """
    sec = pc.CrossSection.rectangle(10, 10, MAT, element="L9", n=(2, 2))
    a = pc.Beam(sec, "L9", pc.AxialMesh.uniform(0, 40, 2, "B3"), name="left")
    b = pc.Beam(sec, "L9", pc.AxialMesh.uniform(60, 100, 2, "B3"), name="right")
    model = pc.BeamModel([a, b], [pc.Clamp(0.0, beam="left"), pc.Clamp(100.0, beam="right")],
                         [pc.SurfaceTraction(40.0, None, total_force=(0, 0, -1.0)),
                          pc.SurfaceTraction(60.0, None, total_force=(0, 0, 1.0))])
    sol = model.solve()
    written = output.write_beam_xdmf(sol, tmp_path, n_sub=2)
    assert sorted(written) == ["left", "right"]
    for name, (lo, hi) in (("left", (0, 40)), ("right", (60, 100))):
        d = _read_beam(written[name][1])
        X = d["x"]
        assert X[:, 1].min() == pytest.approx(lo) and X[:, 1].max() == pytest.approx(hi)
        ref = sol.displacement(X)
        assert np.abs(d["u"] - ref).max() <= RTOL * np.abs(ref).max()
    assert list(output.write_beam_xdmf(sol, tmp_path / "one", beams=["right"])) == ["right"]


@serial
def test_hybrid_folder(tmp_path):
    """A coupled bar (two L4 beams tied to a PD zone, the set-up of tests/test_coupling.py)
    written in one call: beams, particles, interface forces; the multipliers read back sum
    to the applied axial load (equilibrium of the PD zone).
    """
    from dolfinx_pdcuf.coupling.hybrid import HybridModel
    from dolfinx_pdcuf.coupling.ties import Tie

    sec = pc.CrossSection.rectangle(10, 10, MAT, element="L4", n=(1, 1))
    left = pc.Beam(sec, "L4", pc.AxialMesh((0.0, 40.0), "B2"), name="left")
    right = pc.Beam(sec, "L4", pc.AxialMesh((60.0, 100.0), "B2"), name="right")
    beams = pc.BeamModel([left, right], [pc.Clamp(0.0)], [pc.SurfaceTraction(100.0, None, total_force=(0, 100.0, 0))])
    block = PDBlock(PDZone(Box((-5.0, 40.0, -5.0), (5.0, 60.0, 5.0)), dx=2.0, E=1.0e4, m=3, layout="node", name="bar"))
    sol = HybridModel(beams, [block], [Tie(0, "left"), Tie(0, "right")]).solve_kkt()
    summary = progress.SolveSummary.from_info(sol.info)
    d = summary.as_dict()
    assert summary.title == "kkt solve" and d["dofs_pd:bar"] == 3 * block.n_particles
    assert d["residual_equilibrium"] < 1e-10 and "time_solve" in d and d["constraint_relative"] < 1e-10
    assert "residual_equilibrium" in summary.table()
    written = output.write_hybrid_xdmf(sol, tmp_path, n_sub=1)
    assert sorted(written) == ["interface_0", "interface_1", "left", "pd_bar", "right"]
    with h5py.File(written["pd_bar"][1], "r") as f:
        assert np.array_equal(f["fields/u"][:], sol.pd_displacement(0))
        tied = f["fields/tied"][:]
        assert tied.sum() == sol.tied_particles(0).size + sol.tied_particles(1).size
    for t in (0, 1):
        with h5py.File(written[f"interface_{t}"][1], "r") as f:
            assert np.array_equal(f["fields/force"][:], sol.multipliers(t))
            total = f["fields/force"][:].sum(axis=0)
        # |resultant| = the 100 N axial load carried through the zone (round-off of the KKT solve)
        assert abs(abs(total[1]) - 100.0) < 1e-6 * 100.0


@serial
def test_discontinuous_stress(solutions, tmp_path):
    """DG fields keep each cell's own stress: at a node shared by two axial elements the two
    cells carry the two one-sided values of the beam (which differ: the CUF stress jumps).
    """
    from dolfinx import fem, io

    sol = solutions["L9"]
    beam = sol.model.beams[0]
    out = output.beam_output_mesh(beam, n_sub=1)
    fe, fs, fv = output._beam_dg_functions(sol, out)
    S = fs.function_space
    X = S.tabulate_dof_coordinates()
    dm = np.asarray(S.dofmap.list)
    sig = fs.x.array.reshape(-1, 3, 3)
    # dofs at the element end y = 25 on the free surface point (5, 25, 5), from both sides
    at = np.flatnonzero(np.all(np.isclose(X, [5.0, 25.0, 5.0]), axis=1))
    assert at.size >= 2
    owner = np.zeros(X.shape[0], dtype=np.int64)
    owner[dm.ravel()] = np.repeat(np.arange(dm.shape[0]), dm.shape[1])
    ymid = X[dm].mean(axis=1)[owner[at], 1]
    below, above = at[ymid < 25][0], at[ymid > 25][0]
    ref_below = sol.stress([[5.0, 25.0 - 1e-7, 5.0]])[0]
    ref_above = sol.stress([[5.0, 25.0 + 1e-7, 5.0]])[0]
    scale = np.abs(ref_below).max()
    assert np.abs(_tensor_to_voigt(sig[below], False)[0] - ref_below).max() <= 1e-7 * scale
    assert np.abs(_tensor_to_voigt(sig[above], False)[0] - ref_above).max() <= 1e-7 * scale
    assert np.abs(ref_above - ref_below).max() > 1e-3 * scale  # the jump is real
    assert np.allclose(fv.x.array, von_mises(_tensor_to_voigt(sig, False)))
    if io.has_adios2:
        written = output.write_beam_xdmf(sol, tmp_path, formats=("xdmf", "vtx-dg"))
        dg = written["beam"][-1]
        assert dg.name == "beam_dg.bp" and (dg / "md.idx").exists()
    assert isinstance(fe, fem.Function)
