"""Bond failure and quasi-static crack growth (dolfinx_pdcuf.peridynamics.fracture, dolfinx_pdcuf.coupling.growth).

Sources: the critical stretch of Silling & Askari (Comput. Struct. 83, 2005) and of Madenci &
Oterkus (Peridynamic Theory and Its Applications, 2014, section 6.3); the bar of scene S1
(docs/scenes.md) in uniform tension, whose axial bonds in the middle of the zone stretch by the
axial strain P / (E_bulk A).
"""

from __future__ import annotations

import numpy as np
import pytest

from dolfinx_pdcuf.coupling.growth import grow, with_blocks
from dolfinx_pdcuf.errors import InputError
from dolfinx_pdcuf.peridynamics import Box, PDBlock, PDZone
from dolfinx_pdcuf.peridynamics.fracture import (
    break_bonds,
    calibrated_critical_stretch,
    critical_stretch,
    first_failure_factor,
    plane_fracture_energy,
    with_neighbours,
)
from dolfinx_pdcuf.scene.builder import build
from dolfinx_pdcuf.scene.builtin import bar_scene

S0 = 1e-3


@pytest.fixture(scope="module")
def bar():
    """S1 at dx = 2 (node layout, 612 particles): the coupled model and its PD block."""
    return build(bar_scene("L4", m=3.0, dx=2.0, layout="node").scene).hybrid


def _middle(block, half_width: float) -> np.ndarray:
    """Bonds with both ends within half_width of the zone's middle section y = 50."""
    near = np.abs(block.x[:, 1] - 50.0) <= half_width + 1e-9
    t = block.neighbours.table
    return block.neighbours.bond_mask & near[:, None] & near[np.maximum(t, 0)]


def test_critical_stretch_formulas():
    """Bond-based 3D: s0 = sqrt(5 G_c / (9 K delta)), K = 2E/3 at nu = 1/4; the state-based form of
    Madenci & Oterkus equals it at nu = 1/4; at nu = 0.3 it is sqrt(G_c / ((3 mu + (3/4)^4 (K - 5 mu/3)) delta)).
    """
    G, E, d = 0.1, 1.0e4, 1.5
    assert critical_stretch(G, E, d) == pytest.approx(np.sqrt(5 * G / (9 * (2 * E / 3) * d)), rel=1e-14)
    assert critical_stretch(G, E, d) == pytest.approx(np.sqrt(5 * G / (6 * E * d)), rel=1e-14)
    assert critical_stretch(G, E, d, state_based=True) == pytest.approx(critical_stretch(G, E, d), rel=1e-14)
    K, mu = E / (3 * (1 - 0.6)), E / 2.6
    want = np.sqrt(G / ((3 * mu + 0.75**4 * (K - 5 * mu / 3)) * d))
    assert critical_stretch(G, E, d, nu=0.3, state_based=True) == pytest.approx(want, rel=1e-14)
    with pytest.raises(InputError, match="Poisson ratio is 1/4"):
        critical_stretch(G, E, d, nu=0.3)
    with pytest.raises(InputError, match="G_c"):
        critical_stretch(-1.0, E, d)


def test_plane_energy_and_calibration():
    """The energy of the bonds across a grid plane at the calibrated s0 is G_c; a zone with free faces
    has fewer bonds across the plane than the bulk lattice (1.148 G_c at m = 3 without partial volumes),
    the volume surface correction adds stiffness (and energy) near the faces.
    """
    zone = PDZone(Box((0, 0, -2), (6, 6, 2)), 0.5, 1.0e4, m=3.0)
    b = PDBlock(zone)
    s0 = critical_stretch(0.1, 1.0e4, b.delta)
    g = plane_fracture_energy(b, s0, 2, 0.0) / 0.1
    assert 0.85 < g < 1.148  # measured 0.944
    gv = plane_fracture_energy(PDBlock(PDZone(Box((0, 0, -2), (6, 6, 2)), 0.5, 1.0e4, m=3.0,
                                              surface_correction="volume")), s0, 2, 0.0) / 0.1
    assert gv > g  # measured 1.167
    sc = calibrated_critical_stretch(b, 0.1, 2, 0.0)
    assert plane_fracture_energy(b, sc, 2, 0.0) == pytest.approx(0.1, rel=1e-12)
    with pytest.raises(InputError, match="lie on the plane"):
        plane_fracture_energy(b, s0, 2, 0.25)


def test_plane_energy_state_based():
    """LPS blocks: the springs are the pair part's. At nu = 1/4 without the isotropic calibration the LPS
    is a pair model (kd = 0), K is the sum of those springs, and the plane energy equals the one read from
    K's off-diagonal blocks as for a bond-based block; at nu = 0.3 the dilatation part adds Madenci &
    Oterkus' share, (3/4)^4 (K - 5 mu/3) / (3 mu) of the pair part; the calibrated s0 costs G_c.
    """
    from dolfinx_pdcuf.peridynamics.lps import LinearLPS

    box = Box((0, 0, -2), (4, 4, 2))
    b = PDBlock(PDZone(box, 0.5, 1.0e4, m=3.0, material=LinearLPS(0.25, calibration="none")))
    assert b.assembly.coefficients.kd == 0.0
    K = b.stiffness_scipy()
    rows = np.repeat(np.arange(b.n_particles), np.diff(K.indptr))
    z = b.x[:, 2]
    sel = (z[rows] > 0) & (z[K.indices] < 0)
    xi2 = np.sum((b.x[K.indices[sel]] - b.x[rows[sel]]) ** 2, axis=1)
    area = np.count_nonzero((z > 0) & (z <= b.dx * (1 + 1e-9))) * b.dx**2
    from_k = 0.5 * 1e-3**2 * np.sum(-np.trace(K.data[sel], axis1=1, axis2=2) * xi2) / area
    assert plane_fracture_energy(b, 1e-3, 2, 0.0) == pytest.approx(from_k, rel=1e-12)
    pair = PDBlock(PDZone(box, 0.5, 1.0e4, m=3.0, material=LinearLPS(0.3)))
    E, nu = 1.0e4, 0.3
    mu, bulk = E / (2 * (1 + nu)), E / (3 * (1 - 2 * nu))
    i, j, k = pair.assembly.pair_springs()
    cross = (pair.x[i, 2] > 0) != (pair.x[j, 2] > 0)
    g_pair = 0.5 * 1e-3**2 * np.sum(k[cross] * np.sum((pair.x[j] - pair.x[i])[cross] ** 2, axis=1)) / area
    assert plane_fracture_energy(pair, 1e-3, 2, 0.0) == pytest.approx(
        g_pair * (1 + 0.75**4 * (bulk - 5 * mu / 3) / (3 * mu)), rel=1e-12)
    sc = calibrated_critical_stretch(pair, 0.1, 2, 0.0)
    assert plane_fracture_energy(pair, sc, 2, 0.0) == pytest.approx(0.1, rel=1e-12)
    assert 0.8 < sc / critical_stretch(0.1, E, pair.delta, nu=0.3, state_based=True) < 1.25


def test_bar_first_failure_exact(bar):
    """S1 bar, only the bonds of the middle section may break: the jump to the first failure puts the
    middle's axial strain at s0 (within 2 %: the axial bonds there stretch by the axial strain, up to the
    section's non-uniformity); just below lambda_1 no bond breaks, at lambda_1 the critical one does.
    P_1 = s0 E A-ish: s0 E_bulk A (A = particles per layer x dx^2, node layout) times the bar's own
    softening: at dx = 2 the bar is 6 particles across with delta = 6, every particle within a horizon
    of a free face (measured P_1 = 0.777 s0 E_bulk A).
    """
    from dolfinx_pdcuf.coupling import routes

    b = bar.blocks[0]
    mask = _middle(b, 2.0)
    res = grow(bar, S0, [1.0], route="kkt", breakable=[mask], max_resolves=1)
    lam1 = res.steps[1].load_factor
    u1 = routes.solve(bar, "kkt").pd_displacement(0)
    lay = [np.abs(b.x[:, 1] - y) < 1e-9 for y in (48.0, 52.0)]
    eps_mid = (u1[lay[1], 1].mean() - u1[lay[0], 1].mean()) / 4.0
    assert lam1 * eps_mid == pytest.approx(S0, rel=0.02)
    A = np.unique(np.round(b.x[:, [0, 2]], 6), axis=0).shape[0] * b.dx**2
    P1 = 100.0 * lam1  # the scene's load is 100 N
    assert 0.7 < P1 / (S0 * b.E_bulk * A) < 0.85
    keep = lambda c: c & mask  # noqa: E731
    assert break_bonds(b, (1 - 1e-6) * lam1 * u1, S0, keep=keep).n_broken == 0
    assert break_bonds(b, lam1 * u1, S0, keep=keep).n_broken >= 1
    assert first_failure_factor(b, u1, S0) < lam1  # unrestricted, the interface bonds fail first


def test_broken_bond_stays_broken(bar):
    """A broken bond leaves the table from both ends; unloading does not bring it back; K^PD loses it."""
    b = bar.blocks[0]
    from dolfinx_pdcuf.coupling import routes

    u1 = routes.solve(bar, "kkt").pd_displacement(0)
    lam = 1.2 * first_failure_factor(b, u1, S0)
    br = break_bonds(b, lam * u1, S0)
    assert br.n_broken > 0 and br.block.n_bonds == b.n_bonds - br.n_broken
    nb = br.block.neighbours
    i, k = np.nonzero(br.cut)
    assert np.all(nb.table[i, k] == -1)
    again = break_bonds(br.block, 0.0 * u1, S0)  # unloaded: nothing breaks, nothing heals
    assert again.n_broken == 0 and again.block.n_bonds == br.block.n_bonds
    K0, K1 = b.stiffness_scipy(), br.block.stiffness_scipy()
    assert K1.indices.size == K0.indices.size - 2 * br.n_broken
    # the cut model solves, and the broken-bond count of a growth run never decreases
    model = with_blocks(bar, [br.block])
    assert np.isfinite(routes.solve(model, "kkt").U).all()
    with pytest.raises(InputError, match="other particles"):
        with_blocks(bar, [PDBlock(PDZone(Box((0, 0, 0), (4, 4, 4)), 1.0, 1.0e4))])
    with pytest.raises(InputError, match="expected"):
        with_neighbours(PDBlock(PDZone(Box((0, 0, 0), (4, 4, 4)), 1.0, 1.0e4)), nb)


def test_growth_stops_at_tied_layer(bar):
    """Unrestricted, the bar's first bonds fail next to the tied layer: the run stops with the message."""
    res = grow(bar, S0, [1.0, 20.0], route="kkt")
    assert res.stopped == "interface"
    assert "tied layer" in res.message and "one horizon" in res.message
    totals = [s.broken_total for s in res.steps]
    assert totals == sorted(totals) and totals[-1] > 0
    assert res.damage(0).max() > 0


def test_grow_bad_input(bar):
    """Bad targets, s0 and reuse are refused where they enter."""
    with pytest.raises(InputError, match="increasing positive"):
        grow(bar, S0, [2.0, 1.0])
    with pytest.raises(InputError, match="critical stretch"):
        grow(bar, [S0, S0], [1.0])
    with pytest.raises(InputError, match="reuse"):
        grow(bar, S0, [1.0], reuse="sometimes")
    with pytest.raises(InputError, match="breakable"):
        grow(bar, S0, [1.0], breakable=[np.ones((3, 3), dtype=bool)])


def test_particle_time_series(tmp_path):
    """The growth output: one HDF5 file with the points once and every frame's fields, an XDMF temporal
    collection with one grid and time value per frame (what ParaView reads as time steps).
    """
    import h5py

    from dolfinx_pdcuf.io.xdmf import write_particles_series

    x = np.random.default_rng(0).random((5, 3))
    frames = [{"u": np.full((5, 3), k), "damage": np.full(5, 0.1 * k)} for k in range(3)]
    path = write_particles_series(tmp_path / "series.xdmf", x, frames, [0.0, 1.0, 2.5])
    xml = path.read_text()
    assert xml.count('<Time Value="') == 3 and 'CollectionType="Temporal"' in xml and '<Time Value="2.5"/>' in xml
    with h5py.File(path.with_suffix(".h5")) as f:
        np.testing.assert_array_equal(f["geometry"][...], x)
        assert f["frames/2/damage"][...] == pytest.approx(0.2)
        assert f["frames/1/u"].shape == (5, 3)
    with pytest.raises(InputError, match="one finite time"):
        write_particles_series(tmp_path / "bad.xdmf", x, frames, [0.0, 1.0])


def test_kept_multigrid_reads_the_routes_options(bar):
    """The kept multigrid of ``reuse="pc"`` is the route's: Chebyshev-Jacobi levels and MUMPS's Cholesky on the
    coarse level (PCMG reads its levels' options in its set-up, which must come before they are cleared),
    and a caller's options reach its levels; its solve is the route's solution.
    """
    from dolfinx_pdcuf.coupling import routes
    from dolfinx_pdcuf.coupling.growth import _ReusedPC

    kept = _ReusedPC("condensed-gmg", {"mg_levels_ksp_max_it": 3}, None)
    try:
        sol = kept.solve(bar)
        pc = kept.ksp.getPC()
        assert pc.getType() == "mg" and pc.getMGLevels() >= 2
        coarse = pc.getMGCoarseSolve().getPC()
        assert coarse.getType() == "cholesky" and coarse.getFactorSolverType() == "mumps"
        fine = pc.getMGSmoother(pc.getMGLevels() - 1)
        assert fine.getType() == "chebyshev" and fine.getPC().getType() == "jacobi"
        assert fine.getTolerances()[3] == 3
    finally:
        kept.close()
    ref = routes.solve(bar, "condensed-gmg")
    assert np.linalg.norm(sol.U - ref.U) <= 1e-9 * np.linalg.norm(ref.U)
    assert sol.info.residual_equilibrium < 1e-8
