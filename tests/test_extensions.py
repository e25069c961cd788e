"""Extension points that work alone: a section expansion and a region shape defined here,
outside the package, registered by name, and used by beams, scenes, PD zones and blocks.

* ``LIN``: a linear expansion written from scratch (terms 1, xi, zeta in coordinates scaled
  to the section's bounding box, integrals by Gauss quadrature on the section cells). It
  spans exactly the space of the built-in TE1, so every result must equal TE1's to round-off.
* ``cylinder``: a circular cylinder along y (centre, radius, y-range).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import pytest
import scipy.sparse as sp
from mpi4py import MPI

import dolfinx_pdcuf as pc
from dolfinx_pdcuf.cuf.expansions import Expansion, SectionIntegrals
from dolfinx_pdcuf.cuf.quadrature import cell_quadrature
from dolfinx_pdcuf.errors import InputError, OutsideDomainError
from dolfinx_pdcuf.peridynamics import (
    PDBlock,
    PDZone,
    PrescribedDisplacement,
    Region,
    solve_static,
)
from dolfinx_pdcuf.scene.builtin import bar_scene

pytestmark = pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="serial section/beam objects")

E, NU = 1.0e4, 0.25
MAT = pc.IsotropicMaterial(E, NU)
#: Relative agreement required between LIN and TE1 (same span: round-off, amplified by the
#: condition of the stiffness matrices).
RTOL = 1e-9


# --------------------------------------------------------------------------- a toy expansion
class LinearExpansion(Expansion):
    """u = a + b xi + c zeta on the section: 3 terms, degree 1 (a from-scratch TE1).

    Subclasses :class:`Expansion` to inherit its optional members: not nodal, no Poisson
    correction, no symmetry support.
    """

    def __init__(self, section: pc.CrossSection) -> None:
        self.section = section
        lo, hi = section.bounding_box()
        self.centre = 0.5 * (lo + hi)
        self.half = 0.5 * (hi - lo)
        pts, w = cell_quadrature(section, 2)  # products of linear terms: degree 2
        nc, nq = w.shape
        F = self._terms(pts.reshape(-1, 2))
        self._R = {(p, q): np.einsum("cgs,cgt->cst", (F[p] * w.reshape(-1, 1)).reshape(nc, nq, 3),
                                     F[q].reshape(nc, nq, 3))
                   for p in range(3) for q in range(3)}
        self._r = np.einsum("cgs,cg->cs", F[0].reshape(nc, nq, 3), w)

    def _terms(self, xz: npt.NDArray[np.float64]) -> list[npt.NDArray[np.float64]]:
        s = (xz - self.centre) / self.half
        n = xz.shape[0]
        one, zero = np.ones(n), np.zeros(n)
        return [np.column_stack([one, s[:, 0], s[:, 1]]),
                np.column_stack([zero, one / self.half[0], zero]),
                np.column_stack([zero, zero, one / self.half[1]])]

    @property
    def name(self) -> str:
        """The kinematics name."""
        return "LIN"

    @property
    def M(self) -> int:
        """Three terms."""
        return 3

    @property
    def degree(self) -> int:
        """Linear."""
        return 1

    def integrals(self, cells: npt.NDArray[np.int32]) -> SectionIntegrals:
        """Sums of the per-cell Gauss sums."""
        c = np.asarray(cells)
        return SectionIntegrals(tuple(tuple(self._R[p, q][c].sum(axis=0) for q in range(3)) for p in range(3)))

    def term_integrals(self, cells: npt.NDArray[np.int32]) -> npt.NDArray[np.float64]:
        """Int F_tau over the cells."""
        return self._r[np.asarray(cells)].sum(axis=0)

    def support(self, cells: npt.NDArray[np.int32]) -> npt.NDArray[np.bool_]:
        """Every term lives on every cell."""
        return np.full(3, len(cells) > 0)

    def evaluate(self, xz: npt.ArrayLike, derivatives: bool = False,
                 cells: npt.NDArray[np.int32] | None = None) -> list[sp.csr_array]:
        """Terms (and derivatives) at points of the section."""
        p = np.atleast_2d(np.asarray(xz, dtype=np.float64))
        if np.any(self.section.locate(p, cells=cells) < 0):
            raise OutsideDomainError("LIN expansion: a point lies outside the section.")
        F = self._terms(p)
        return [sp.csr_array(f) for f in (F if derivatives else F[:1])]

    def constant_coefficients(self) -> npt.NDArray[np.float64]:
        """The first term is 1."""
        return np.array([1.0, 0.0, 0.0])


@pytest.fixture
def lin():
    """"LIN" registered for one test, unregistered afterwards."""
    pc.register_expansion("LIN", LinearExpansion, description="linear terms, from the tests")
    yield "LIN"
    pc.unregister_expansion("LIN")


def _cantilever_tip(kin: str, L: float = 100.0, a: float = 10.0) -> tuple[np.ndarray, np.ndarray]:
    s = pc.CrossSection.rectangle(a, a, MAT, element="L4", n=(2, 2))
    b = pc.Beam(s, kin, pc.AxialMesh.uniform(0.0, L, 6, "B4"))
    load = [pc.SurfaceTraction(L, None, total_force=(0.0, 100.0, -1.0))]  # tension + bending
    sol = pc.BeamModel([b], [pc.Clamp(0.0)], load).solve()
    P = np.array([[0.0, L, 0.0], [4.0, 0.5 * L, -3.0]])
    return sol.displacement(P), sol.stress(P)


def test_registered_expansion_matches_te1_in_a_cantilever(lin):
    """Tension + bending of a cantilever: LIN and TE1 span the same space, so they agree to round-off."""
    assert "LIN" in pc.expansion_names()
    u_lin, s_lin = _cantilever_tip(lin)
    u_te1, s_te1 = _cantilever_tip("TE1")
    assert abs(u_te1[0, 2]) > 1e-3  # the load bends the beam
    np.testing.assert_allclose(u_lin, u_te1, rtol=0, atol=RTOL * np.abs(u_te1).max())
    np.testing.assert_allclose(s_lin, s_te1, rtol=0, atol=RTOL * np.abs(s_te1).max())


def test_registered_expansion_is_case_insensitive_and_unregisters(lin):
    s = pc.CrossSection.rectangle(10.0, 10.0, MAT, element="L4", n=(1, 1))
    assert isinstance(pc.make_expansion(s, "lin"), LinearExpansion)
    pc.unregister_expansion("LIN")
    with pytest.raises(InputError, match=r"unknown kinematics 'LIN'.*TE<N>.*register_expansion"):
        pc.make_expansion(s, "LIN")
    pc.register_expansion("LIN", LinearExpansion)  # the fixture's teardown removes it again


def test_protocol_defaults_give_clear_errors(lin):
    """The inherited optional members: no Poisson correction, no symmetry support."""
    s = pc.CrossSection.rectangle(10.0, 10.0, MAT, element="L4", n=(1, 1))
    with pytest.raises(InputError, match="poisson_correction"):
        pc.Beam(s, lin, pc.AxialMesh.uniform(0.0, 10.0, 1, "B2"), poisson_correction=True)
    b = pc.Beam(s, lin, pc.AxialMesh.uniform(0.0, 10.0, 1, "B2"))
    assert b.term_conditioning() and b.term_conditioning()[0][2] < 10  # not nodal: checked, well conditioned
    with pytest.raises(InputError, match="Symmetry supports are not implemented for the LIN expansion"):
        pc.BeamModel([b], [pc.Clamp(0.0), pc.Symmetry("x")], []).constrained_dofs()


def test_registry_rejects_bad_registrations(lin):
    with pytest.raises(InputError, match="registered already"):
        pc.register_expansion("lin", LinearExpansion)
    with pytest.raises(InputError, match="not callable"):
        pc.register_expansion("FOO", 3)
    with pytest.raises(InputError, match="ends with a digit"):
        pc.register_expansion("H2", lambda section, order: None, ordered=True)
    s = pc.CrossSection.rectangle(10.0, 10.0, MAT, element="L4", n=(1, 1))
    pc.register_expansion("NOTONE", lambda section: object())
    try:
        with pytest.raises(InputError, match="without section, name, M"):
            pc.make_expansion(s, "NOTONE")
    finally:
        pc.unregister_expansion("NOTONE")
    with pytest.raises(InputError, match="without"):
        pc.Beam(s, object(), pc.AxialMesh.uniform(0.0, 10.0, 1, "B2"))


def test_ordered_family_registration():
    """An ordered family: "LINx<N>" names, factory(section, order)."""
    orders = []

    def factory(section, order):
        orders.append(order)
        return LinearExpansion(section)

    pc.register_expansion("LINX", factory, ordered=True)
    try:
        s = pc.CrossSection.rectangle(10.0, 10.0, MAT, element="L4", n=(1, 1))
        pc.make_expansion(s, "linx7")
        assert orders == [7] and "LINX<N>" in pc.expansion_names()
        with pytest.raises(InputError, match="expected LINX followed by the order"):
            pc.make_expansion(s, "LINXa")
    finally:
        pc.unregister_expansion("LINX")
    assert "LINX<N>" not in pc.expansion_names()


def _scene(kinematics, L: float = 100.0) -> pc.Scene:
    s = pc.CrossSection.rectangle(10.0, 10.0, MAT, element="L9", n=(2, 2))
    part = pc.BeamPart("b", s, kinematics, tuple(np.linspace(0.0, L, 5)), "B4")
    return pc.Scene((part,), (), (pc.Clamp(0.0),), (pc.SurfaceTraction(L, None, total_force=(0.0, 0.0, -1.0)),))


@pytest.mark.parametrize("pair", [("LIN", "TE1"), (((0.0, 50.0, "L9"), (50.0, 100.0, "LIN")),
                                                   ((0.0, 50.0, "L9"), (50.0, 100.0, "TE1")))])
def test_registered_expansion_in_a_scene_by_name(lin, pair):
    """BeamPart(kinematics="LIN"), alone and joined to an L9 piece (variable kinematics)."""
    P = np.array([[0.0, 100.0, 0.0], [3.0, 75.0, 2.0]])
    got = pc.build(_scene(pair[0])).solve().fe.displacement(P)
    ref = pc.build(_scene(pair[1])).solve().fe.displacement(P)
    np.testing.assert_allclose(got, ref, rtol=0, atol=RTOL * np.abs(ref).max())


def test_registered_expansion_in_a_builtin_hybrid_scene(lin):
    """The built-in S1 bar with a PD zone takes the registered name (ties, hybrid solve)."""
    tip = {}
    for kin in ("LIN", "TE1"):
        case = bar_scene(kinematics=kin, dx=2.0, m=2.0, layout="cell")
        sol = pc.build(case.scene).solve(route="kkt")
        tip[kin] = sol.fe.displacement([case.points["tip"]])[0]
    assert tip["TE1"][1] > 0
    np.testing.assert_allclose(tip["LIN"], tip["TE1"], rtol=0, atol=1e-8 * abs(tip["TE1"][1]))


# --------------------------------------------------------------------------- a toy region
@dataclass(frozen=True)
class Cylinder(Region):
    """Circular cylinder along y: (x - cx)^2 + (z - cz)^2 <= r^2, y0 <= y <= y1.

    Subclasses :class:`Region` to inherit ``as_boxes() -> None``.
    """

    centre: tuple[float, float]
    radius: float
    y0: float
    y1: float

    def __post_init__(self) -> None:
        if not self.radius > 0 or not self.y1 > self.y0:
            raise InputError(f"Cylinder: radius={self.radius} must be > 0 and y1={self.y1} > y0={self.y0}.")

    def bounds(self) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """The bounding box."""
        cx, cz = self.centre
        r = self.radius
        return np.array([cx - r, self.y0, cz - r]), np.array([cx + r, self.y1, cz + r])

    def contains(self, points: npt.NDArray[np.float64], tol: float) -> npt.NDArray[np.bool_]:
        """Inside the circle and the y-range, within tol."""
        d = np.hypot(points[:, 0] - self.centre[0], points[:, 2] - self.centre[1])
        return (d <= self.radius + tol) & (points[:, 1] >= self.y0 - tol) & (points[:, 1] <= self.y1 + tol)


@pytest.fixture
def cylinder():
    """"cylinder" registered for one test, unregistered afterwards."""
    pc.register_region("cylinder", Cylinder)
    yield "cylinder"
    pc.unregister_region("cylinder")


def _cylinder_block(shape: str) -> PDBlock:
    spec = {"shape": shape, "centre": (1.0, -2.0), "radius": 2.0, "y0": 0.0, "y1": 6.0}
    return PDBlock(PDZone(spec, dx=0.5, E=E, m=3.0, name="cyl"))


def test_registered_region_particles_inside(cylinder):
    block = _cylinder_block(cylinder)
    assert isinstance(block.zone.region, Cylinder) and block.zone.region.as_boxes() is None
    x = block.x
    r = np.hypot(x[:, 0] - 1.0, x[:, 2] + 2.0)
    assert r.max() <= 2.0 + 1e-12 and x[:, 1].min() >= 0.0 and x[:, 1].max() <= 6.0
    # the cell-layout particles fill the cylinder: volume within 5 % at 4 particles per radius
    assert block.volume.sum() == pytest.approx(np.pi * 2.0**2 * 6.0, rel=0.05)
    made = pc.make_region(cylinder, centre=(0.0, 0.0), radius=1.0, y0=0.0, y1=1.0)
    assert made == Cylinder((0.0, 0.0), 1.0, 0.0, 1.0)


def test_registered_region_stiffness_and_solve(cylinder):
    """K^PD of the cylinder: symmetric, the 6 rigid-body modes in its null space; a rigid motion
    prescribed on both end layers is reproduced in the whole zone.
    """
    block = _cylinder_block(cylinder)
    K = sp.csr_array(block.stiffness_scipy())
    scale = abs(K).max()
    assert abs(K - K.T).max() <= 1e-12 * scale
    R = block.rigid_body_modes()
    assert np.abs(K @ R.T).max() <= 1e-10 * scale * np.abs(R).max()
    w, t = np.array([0.01, -0.02, 0.03]), np.array([1e-3, 2e-3, -1e-3])

    def rigid(P):
        return t + np.cross(w, P - np.array([1.0, 3.0, -2.0]))

    ends = np.concatenate([block.surface_layer("y-", block.delta), block.surface_layer("y+", block.delta)])
    bc = block.prescribe(ends, rigid)
    assert isinstance(bc, PrescribedDisplacement)
    u = solve_static(block, np.zeros(block.n_dofs), bc, petsc_options={"ksp_rtol": 1e-12}).reshape(-1, 3)
    np.testing.assert_allclose(u, rigid(block.x), rtol=0, atol=1e-8 * np.abs(rigid(block.x)).max())


def test_region_registry_errors(cylinder):
    with pytest.raises(InputError, match=r"unknown region shape 'sphere'.*'cylinder'"):
        _cylinder_block("sphere")
    with pytest.raises(InputError, match="do not fit its factory"):
        pc.make_region(cylinder, centre=(0.0, 0.0), radius=1.0)
    with pytest.raises(InputError, match="has no 'shape'"):
        PDZone({"radius": 1.0}, dx=0.5, E=E)
    with pytest.raises(InputError, match="without as_boxes"):
        PDZone(type("R", (), {"bounds": lambda self: (np.zeros(3), np.ones(3)),
                              "contains": lambda self, p, tol: np.ones(len(p), bool)})(), dx=0.5, E=E)
    pc.unregister_region(cylinder)
    with pytest.raises(InputError, match="unknown region shape 'cylinder'"):
        _cylinder_block(cylinder)


def test_builtin_shapes_by_name():
    """The built-in regions are registered too; boxes keep their exact grid checks."""
    block = PDBlock(PDZone({"shape": "box", "lo": (0, 0, 0), "hi": (2, 1, 1)}, dx=0.5, E=E, m=2))
    assert block.volume.sum() == pytest.approx(2.0, rel=1e-12)
    u = pc.make_region("box_union", boxes=[((0, 0, 0), (2, 1, 1)), {"lo": (0, 0, 0), "hi": (1, 2, 1)}])
    assert len(u.as_boxes()) == 2
    with pytest.raises(InputError, match="not on the grid"):
        PDBlock(PDZone({"shape": "box", "lo": (0, 0, 0), "hi": (1.25, 1, 1)}, dx=0.5, E=E, m=2, origin=(0, 0, 0)))
