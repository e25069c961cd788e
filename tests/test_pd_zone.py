"""Zones, particles, layers, loads, unit invariance and bad input of the PD block."""

from __future__ import annotations

import numpy as np
import pytest

import dolfinx_pdcuf  # noqa: F401  (MPI before PETSc)
from dolfinx_pdcuf.errors import InputError
from dolfinx_pdcuf.peridynamics import (
    Box,
    BoxUnion,
    GmshVolume,
    PDBlock,
    PDZone,
    PredicateRegion,
    PrescribedDisplacement,
    solve_static,
    stencil_offsets,
)


def test_paper_node_layout_counts() -> None:
    """Pagani & Carrera 2020, sec. 5.1: the 10 x 10 x 20 mm zone, dx = 1 mm, has 11 x 11 x 21 particles."""
    block = PDBlock(PDZone(Box((-5, 40, -5), (5, 60, 5)), dx=1.0, E=1e4, m=3, layout="node"))
    assert block.n_particles == 11 * 11 * 21 == 2541 and block.n_dofs == 7623  # paper: 7623 PD dofs
    assert tuple(block.grid.shape) == (11, 21, 11)
    assert np.allclose(block.x.min(axis=0), (-5, 40, -5)) and np.allclose(block.x.max(axis=0), (5, 60, 5))


def test_cell_layout_volume_sums_to_zone_volume() -> None:
    box = Box((0.0, 0.0, 0.0), (0.7, 0.3, 0.2))
    block = PDBlock(PDZone(box, dx=0.1, E=1.0, m=2))
    assert block.n_particles == 7 * 3 * 2
    assert block.volume.sum() == pytest.approx(box.volume, rel=1e-12)
    # x = origin + (ijk + 1/2) dx, particles sorted by grid index
    assert np.allclose(block.x, block.grid.origin + (block.ijk + 0.5) * 0.1)
    lin = np.ravel_multi_index(tuple(block.ijk.T), block.grid.shape)
    assert np.all(np.diff(lin) > 0)


def test_union_and_predicate_regions() -> None:
    u = BoxUnion((Box((0, 0, 0), (4, 1, 1)), Box((0, 0, 0), (1, 4, 1))))
    b = PDBlock(PDZone(u, dx=0.5, E=1.0, m=2))
    assert b.volume.sum() == pytest.approx(4 + 3, rel=1e-12)  # overlap counted once
    ball = PredicateRegion(lambda x: np.linalg.norm(x, axis=1) <= 1.0, (-1, -1, -1), (1, 1, 1))
    b = PDBlock(PDZone(ball, dx=0.1, E=1.0, m=3))
    # discretisation error of the ball volume on a 0.1 grid is below 1 %
    assert b.volume.sum() == pytest.approx(4 / 3 * np.pi, rel=0.01)


def test_gmsh_volume_region() -> None:
    gmsh = pytest.importorskip("gmsh")
    gmsh.initialize()
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add("pdzone")
        tag = gmsh.model.occ.addCylinder(0, 0, 0, 0, 2.0, 0, 0.5)
        gmsh.model.occ.synchronize()
        region = GmshVolume((tag,))
        b = PDBlock(PDZone(region, dx=0.1, E=1.0, m=2, name="cyl"))
        # cylinder r = 0.5, length 2: volume pi/2, grid error below 2 %
        assert b.volume.sum() == pytest.approx(np.pi * 0.25 * 2.0, rel=0.02)
    finally:
        gmsh.finalize()


def _brute_force_table(ijk: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """The neighbour table by a dictionary of the grid points: an independent reference."""
    where = {tuple(p): i for i, p in enumerate(ijk.tolist())}
    return np.array([[where.get(tuple(p + o), -1) for o in offsets.tolist()] for p in ijk], dtype=np.int32)


def test_neighbour_rows_formed_from_the_grid() -> None:
    """A table found on the grid is not stored: its rows (any selection), the bond mask and counts, the cut
    table and the whole table formed on demand all equal a brute-force table; only ``table`` forms it.
    """
    from dolfinx_pdcuf.peridynamics.bonds import find_neighbours

    u = BoxUnion((Box((0, 0, 0), (4, 1, 1)), Box((0, 0, 0), (1, 4, 1.5))))  # an L: holes in the grid box
    b = PDBlock(PDZone(u, dx=0.25, E=1.0, m=3, surface_correction="volume"))
    nb = b.neighbours
    ref = _brute_force_table(b.ijk, nb.offsets)
    assert not nb.stored and nb.complete and nb.shape == ref.shape
    sel = np.array([0, 7, 3, b.n_particles - 1])
    assert np.array_equal(nb.rows(sel), ref[sel])
    assert np.array_equal(nb.rows(slice(5, 40)), ref[5:40])
    mask = ref >= 0
    mask[:, nb.zero] = False
    assert np.array_equal(nb.bond_mask, mask)
    assert np.array_equal(nb.n_bonds_per_particle(), mask.sum(axis=1))
    assert b.n_bonds == mask.sum() // 2
    cut = np.zeros(ref.shape, dtype=bool)
    cut[sel, 10] = True
    stored = type(nb)(offsets=nb.offsets, zero=nb.zero, table=ref.copy())
    assert np.array_equal(nb.without_bonds(cut).table, stored.without_bonds(cut).table)
    K = b.stiffness_scipy()  # the serial assembly, the surface factors: row blocks only
    assert not nb.stored
    assert np.array_equal(nb.table, ref) and nb.stored
    assert abs(PDBlock(b.zone).with_neighbours(stored).stiffness_scipy() - K).max() == 0.0
    # a grid box the particles fill sparsely (two zones far apart): the table is stored, the same
    far = BoxUnion((Box((0, 0, 0), (1, 1, 1)), Box((20, 20, 20), (21, 21, 21))))
    ijk = PDBlock(PDZone(far, dx=0.25, E=1.0, m=2)).ijk
    nf = find_neighbours(ijk, stencil_offsets(2.0))
    assert nf.stored and not nf.complete
    assert np.array_equal(nf.table, _brute_force_table(ijk, nf.offsets))
    # a table that does not fit its offsets, or no table at all, is refused where it enters
    Nb = type(nb)
    for table, match in ((ref[:, :5], r"expected \(N, 123\) int32"), (ref.astype(np.int64), "dtype int64"),
                         (None, "not both or neither")):
        with pytest.raises(InputError, match=match):
            Nb(offsets=nb.offsets, zero=nb.zero, table=table)
    with pytest.raises(InputError, match="index of the zero offset"):
        Nb(offsets=nb.offsets, zero=nb.n_offsets, table=ref)


@pytest.mark.parametrize("m", [2.0, 3.0, 4.0])
def test_bonds_at_exactly_delta_are_included(m: float) -> None:
    # integer m: the axis neighbour at |o| = m is a bond, independent of round-off
    offsets = stencil_offsets(m)
    assert np.any(np.all(offsets == (int(m), 0, 0), axis=1))
    assert offsets.shape[0] == {2.0: 33, 3.0: 123, 4.0: 257}[m]  # lattice points in the closed ball


def test_mm_and_m_give_the_same_scaled_solution() -> None:
    """Same bar in m (Pa) and mm (MPa), m = 3 (many bonds at |xi| = delta exactly).

    Prescribed displacement on volume layers one horizon thick at both ends (u = 0 / u_x = 1e-4
    of the length). Same bonds, and u_mm = 1000 u_m to solver precision (rtol 1e-12 -> 1e-9).
    """
    res = []
    for unit, E in ((1.0, 200e9), (1000.0, 200e3)):
        zone = PDZone(Box((0, 0, 0), (0.2 * unit, 0.05 * unit, 0.06 * unit)), dx=0.01 * unit, E=E, m=3.0,
                      partial_volume="linear", surface_correction="energy", bulk_correction="uniaxial_strain")
        block = PDBlock(zone)
        left = block.surface_layer("x-", block.delta)
        right = block.surface_layer("x+", block.delta)
        bc = PrescribedDisplacement.merge(block.prescribe(left, (0, 0, 0)),
                                          block.prescribe(right, (2e-5 * unit, 0, 0), "x"))
        F = block.body_force((0, 0, -7.85e4 / unit**3))  # gravity-like load, N/m^3 -> N/mm^3
        u = solve_static(block, F, bc, petsc_options={"ksp_rtol": 1e-12})
        res.append((block.n_bonds, u, unit))
    (nb_m, u_m, _), (nb_mm, u_mm, _) = res
    assert nb_m == nb_mm
    assert np.abs(u_mm - 1000.0 * u_m).max() <= 1e-8 * np.abs(u_mm).max()


def test_traction_and_body_force_resultants() -> None:
    block = PDBlock(PDZone(Box((0, 0, 0), (1.0, 0.5, 0.4)), dx=0.1, E=1.0, m=2))
    F = block.traction("y+", (0.0, 3.0, -1.0)).reshape(-1, 3)
    assert np.allclose(F.sum(axis=0), np.array([0.0, 3.0, -1.0]) * 1.0 * 0.4, rtol=1e-12)
    assert np.count_nonzero(F[:, 1]) == 10 * 4  # one particle layer
    Fb = block.body_force((0, 0, 2.0)).reshape(-1, 3)
    assert Fb[:, 2].sum() == pytest.approx(2.0 * 0.2, rel=1e-12)
    node = PDBlock(PDZone(Box((0, 0, 0), (1.0, 0.5, 0.4)), dx=0.1, E=1.0, m=2, layout="node"))
    Fn = node.traction("x-", (-2.0, 0, 0)).reshape(-1, 3)
    assert Fn[:, 0].sum() == pytest.approx(-2.0 * 0.5 * 0.4, rel=1e-12)  # resultant t A in the node layout too
    assert node.surface_layer("x-", node.delta).size == 2 * 6 * 5  # |x| < 2 dx: two node layers


# -- bad input ----------------------------------------------------------------------------------
BOX = Box((0, 0, 0), (1, 1, 1))


@pytest.mark.parametrize("kwargs,match", [
    (dict(dx=0.0), r"PDZone 'z1': dx = 0.0"),
    (dict(dx=-0.1), r"PDZone 'z1': dx = -0.1"),
    (dict(dx=float("nan")), r"PDZone 'z1': dx = nan"),
    (dict(dx=0.1, m=0.5), r"PDZone 'z1': horizon delta .* smaller than dx"),
    (dict(dx=0.1, E=-1.0), r"PDZone 'z1': E = -1.0"),
    (dict(dx=0.1, layout="corner"), r"layout = 'corner'"),
    (dict(dx=0.1, partial_volume="cubic"), r"partial_volume = 'cubic'"),
    (dict(dx=0.1, surface_correction="magic"), r"surface_correction = 'magic'"),
    (dict(dx=0.1, bulk_correction="yes"), r"bulk_correction = 'yes'"),
    (dict(dx=0.3), r"not on the grid of spacing dx = 0.3"),
    (dict(dx=0.1, origin=(0.0, float("nan"), 0.0)), r"origin .* NaN"),
])
def test_bad_zone_parameters(kwargs: dict, match: str) -> None:
    with pytest.raises(InputError, match=match):
        PDBlock(PDZone(BOX, E=kwargs.pop("E", 1.0), name="z1", **kwargs))


def test_nan_coordinates() -> None:
    with pytest.raises(InputError, match=r"Box: lo = \(nan, 0.0, 0.0\) contains NaN"):
        Box((float("nan"), 0, 0), (1, 1, 1))
    with pytest.raises(InputError, match="must exceed lo"):
        Box((0, 0, 0), (1, -1, 1))


def test_empty_zone() -> None:
    empty = PredicateRegion(lambda x: np.zeros(len(x), bool), (0, 0, 0), (1, 1, 1))
    with pytest.raises(InputError, match=r"PDZone 'hole': no particle .* the zone is empty"):
        PDBlock(PDZone(empty, dx=0.1, E=1.0, name="hole"))


def test_too_few_particles_to_bond() -> None:
    with pytest.raises(InputError, match=r"PDZone 'one': .*single layer along x, y, z"):
        PDBlock(PDZone(Box((0, 0, 0), (0.1, 0.1, 0.1)), dx=0.1, E=1.0, m=3, name="one"))
    with pytest.raises(InputError, match=r"PDZone 'plate': .*single layer along z"):
        PDBlock(PDZone(Box((0, 0, 0), (1, 1, 0.1)), dx=0.1, E=1.0, m=3, name="plate"))
    # two clusters 5 dx apart with m = 2: the isolated corner particle is reported
    far = BoxUnion((Box((0, 0, 0), (0.3, 0.3, 0.3)), Box((0.8, 0.8, 0.8), (0.9, 0.9, 0.9))))
    with pytest.raises(InputError, match=r"PDZone 'apart': 1 of 28 particles have no neighbour within delta = 0.2"):
        PDBlock(PDZone(far, dx=0.1, E=1.0, m=2, name="apart"))


def test_unbalanced_free_load_is_rejected() -> None:
    block = PDBlock(PDZone(Box((0, 0, 0), (0.5, 0.3, 0.3)), dx=0.1, E=1.0, m=2))
    with pytest.raises(InputError, match="non-zero resultant"):
        solve_static(block, block.body_force((1.0, 0, 0)))
