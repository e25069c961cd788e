"""Lagrange-multiplier coupling of PD zones and CUF beams (docs/method/coupling.md, scene S1).

The scene is the bar of Pagani & Carrera (IJNME 2020) section 5.1: section 10 x 10, beams
y in [0, 40] and [60, 100] with one B2 element each, PD zone the whole section for
40 <= y <= 60 on the grid-node layout (11 x 11 x 21 particles, dx = 1), E = 1e4, nu = 0.25,
clamped at y = 0, 100 N axial force as a uniform traction on y = 100. The volume-layer
variant extends the zone by one horizon into each beam (y in [40 - delta, 60 + delta]).
"""

from __future__ import annotations

from functools import cache

import numpy as np
import numpy.typing as npt
import pytest
import scipy.sparse as sp

import dolfinx_pdcuf as pc
from dolfinx_pdcuf.coupling.hybrid import HybridModel, HybridSolution
from dolfinx_pdcuf.coupling.ties import Tie, tied_particles
from dolfinx_pdcuf.errors import InputError, OutsideDomainError
from dolfinx_pdcuf.peridynamics import Box, PDBlock, PDZone
from dolfinx_pdcuf.peridynamics.stiffness import remove_bonds_among
from dolfinx_pdcuf.studies import measures as measure
from dolfinx_pdcuf.studies.measures import measured_nu

E, NU, P = 1.0e4, 0.25, 100.0
MAT = pc.IsotropicMaterial(E, NU)


def _beams(kin: str) -> pc.BeamModel:
    element = "L9" if kin == "L9" else "L4"
    sec = pc.CrossSection.rectangle(10, 10, MAT, element=element, n=(1, 1))
    left = pc.Beam(sec, kin, pc.AxialMesh((0.0, 40.0), "B2"), name="left")
    right = pc.Beam(sec, kin, pc.AxialMesh((60.0, 100.0), "B2"), name="right")
    return pc.BeamModel([left, right], [pc.Clamp(0.0)], [pc.SurfaceTraction(100.0, None, total_force=(0, P, 0))])


def _zone(m: int, overlap: float = 0.0, pv: str = "none", x: tuple[float, float] = (-5.0, 5.0)) -> PDZone:
    return PDZone(Box((x[0], 40.0 - overlap, -5.0), (x[1], 60.0 + overlap, 5.0)), dx=1.0, E=E, m=m,
                  layout="node", partial_volume=pv, name="bar")


@cache
def _model(kin: str, m: int, overlap: float = 0.0, pv: str = "none", tied_bonds: str = "auto") -> HybridModel:
    block = PDBlock(_zone(m, overlap, pv))
    return HybridModel(_beams(kin), [block], [Tie(0, "left", tied_bonds=tied_bonds),
                                              Tie(0, "right", tied_bonds=tied_bonds)])


@cache
def _solve(kin: str, m: int, overlap: float = 0.0, pv: str = "none", tied_bonds: str = "auto",
           method: str = "kkt") -> HybridSolution:
    hm = _model(kin, m, overlap, pv, tied_bonds)
    return hm.solve_kkt() if method == "kkt" else hm.solve_condensed()


def kink(x: npt.NDArray[np.float64], u: npt.NDArray[np.float64], y_last_tied: float = 40.0) -> float:
    """Axial strain between the last tied and the first free layer over the mid-zone strain."""
    return measure.kink(x, u, y_last_tied, 50.0, side=+1)


# ---------------------------------------------------------------------------- operators
def test_tied_layers_and_coupling_matrix() -> None:
    """Face tie: the 11 x 11 particles on y = 40 and on y = 60; volume tie: 4 layers each.

    B has +I on the tied particle's PD dofs and annihilates a common rigid translation of PD
    and FE (the beam's constant-term coefficients reproduce u = t exactly), to round-off.
    """
    hm = _model("L4", 3)
    x = hm.blocks[0].x
    for r, y in zip(hm.ties, (40.0, 60.0)):
        assert r.particles.size == 121
        np.testing.assert_allclose(x[r.particles, 1], y, atol=0)
    assert hm.num_multipliers == 3 * 242
    B = hm.B
    pd = B[:, : hm.fe_offset]
    assert pd.nnz == B.shape[0] and np.all(pd.data == 1.0)
    t = np.array([0.3, -1.1, 0.7])
    U = np.zeros(hm.num_dofs)
    U[: hm.fe_offset] = np.tile(t, hm.blocks[0].n_particles)
    for bi, beam in enumerate(hm.beam_model.beams):
        a = beam.expansion.constant_coefficients()
        full = np.kron(np.ones(beam.axial.num_nodes), np.kron(a, t))
        U[hm.fe_offset + hm.beam_model.offsets[bi]: hm.fe_offset + hm.beam_model.offsets[bi + 1]] = full[beam.used]
    assert np.abs(B @ U).max() < 1e-12 * np.abs(t).max()

    thick = PDBlock(_zone(3, overlap=3.0))
    beams = _beams("L4")
    p = tied_particles(thick, beams.beam("left"))
    assert p.size == 4 * 121  # layers y = 37, 38, 39, 40 (overlap = delta = 3)
    np.testing.assert_allclose(np.unique(thick.x[p, 1]), [37.0, 38.0, 39.0, 40.0])
    assert tied_particles(thick, beams.beam("left"), thickness=0.0).size == 121


def test_remove_bonds_among_keeps_rigid_modes() -> None:
    """Dropping the bonds among tied particles keeps symmetry and the 6 rigid-body modes
    (to 1e-12 relative), leaves the rest of K untouched, and dropping all bonds gives 0.
    """
    block = PDBlock(PDZone(Box((0, 0, 0), (4, 5, 4)), dx=1.0, E=E, m=2, layout="node"))
    K = sp.csr_array(block.stiffness_scipy())
    tied = block.layer("y", 0.0, 1.0)
    Kd = remove_bonds_among(K, tied)
    scale = abs(K).max()
    assert abs(Kd - Kd.T).max() < 1e-14 * scale
    assert np.abs(Kd @ block.rigid_body_modes().T).max() < 1e-12 * scale * np.abs(block.x).max()
    free = np.setdiff1d(np.arange(block.n_particles), tied)
    fd = (3 * free[:, None] + np.arange(3)).ravel()
    assert abs(Kd[fd][:, fd] - K[fd][:, fd]).max() < 1e-14 * scale
    assert abs(remove_bonds_among(K, np.arange(block.n_particles))).max() < 1e-12 * scale


# ---------------------------------------------------------------------------- solves
@pytest.mark.parametrize("overlap", [0.0, 3.0])
@pytest.mark.parametrize("kin", ["TE1", "L4"])
def test_kkt_equals_condensed(kin: str, overlap: float) -> None:
    """The saddle-point (MUMPS LU) and the condensed SPD (MUMPS Cholesky) routes give the same U
    and the same multipliers (rel 1e-8: both are direct solves with backward error ~1e-16);
    both satisfy equilibrium and the constraint to round-off.
    """
    a = _solve(kin, 3, overlap, method="kkt")
    b = _solve(kin, 3, overlap, method="condensed")
    assert np.abs(a.U - b.U).max() <= 1e-8 * np.abs(a.U).max()
    assert np.abs(a.lam - b.lam).max() <= 1e-8 * np.abs(a.lam).max()
    for s in (a, b):
        assert s.info.residual_equilibrium < 1e-10
        assert s.info.constraint_relative < 1e-12
        assert set(s.info.times) >= {"assemble", "system", "factor_setup", "solve", "recover"}
    assert a.info.dofs["pd:bar"] == 3 * 11 * 11 * (21 + 2 * int(overlap))
    assert a.info.dofs["fe"] == {"TE1": 36, "L4": 48}[kin]  # 2 beams x 2 nodes x M x 3, the paper's 36 / 48
    assert a.info.dofs["system"] == b.info.dofs["system"] + 2 * a.info.dofs["multipliers"]


def test_condensed_cg_gamg() -> None:
    """CG + GAMG on the condensed system, with the structure's rigid-body motions as near null
    space, agrees with the KKT solve (rel 1e-8 at ksp_rtol 1e-12) in 21 iterations (54 without
    the near null space; limit 35).
    """
    a = _solve("TE1", 3, 3.0)
    b = _model("TE1", 3, 3.0).solve_condensed(
        {"ksp_type": "cg", "pc_type": "gamg", "pc_gamg_threshold": 0.01, "ksp_rtol": 1e-12})
    assert b.info.solve is not None and 1 < b.info.solve.iterations <= 35
    assert np.abs(a.U - b.U).max() <= 1e-8 * np.abs(a.U).max()
    assert np.abs(a.lam - b.lam).max() <= 1e-8 * np.abs(a.lam).max()


@pytest.mark.parametrize("kin", ["TE1", "L4", "L9"])
def test_rigid_body_modes_of_the_coupled_structure(kin: str) -> None:
    """The 6 rigid motions (PD particles and fitted beam coefficients) satisfy the tie, B R = 0,
    and carry no energy, K R = 0 (both to 1e-12 relative).
    """
    hm = _model(kin, 2)
    R = hm.rigid_body_modes()
    assert R is not None and R.shape == (6, hm.num_dofs)
    assert np.abs(hm.B @ R.T).max() < 1e-12 * np.abs(R).max()
    K = hm.stiffness()
    assert np.abs(K @ R.T).max() < 1e-12 * abs(K).max() * np.abs(R).max()


@pytest.mark.parametrize("method", ["kkt", "condensed"])
@pytest.mark.parametrize("overlap", [0.0, 3.0])
def test_multipliers_balance_the_load(overlap: float, method: str) -> None:
    """Each interface transmits the axial load: the multipliers (forces of the PD zone on the beam)
    sum to +P e_y at y = 40 and -P e_y at y = 60 (rel 1e-8); the clamp reacts -P e_y.
    """
    s = _solve("L4", 3, overlap, method=method)
    np.testing.assert_allclose(s.interface_force(0), [0.0, P, 0.0], rtol=0, atol=1e-8 * P)
    np.testing.assert_allclose(s.interface_force(1), [0.0, -P, 0.0], rtol=0, atol=1e-8 * P)
    np.testing.assert_allclose(s.beam_solution().reaction(0.0), [0.0, -P, 0.0], rtol=0, atol=1e-8 * P)


@pytest.mark.parametrize("pv", ["none", "linear"])
@pytest.mark.parametrize("m", [2, 3])
def test_nu_follows_the_lattice(m: int, pv: str) -> None:
    """The nu measured in the PD zone (S1 definition) is set by the PD lattice: within 0.03 of the
    lattice's nu_bulk for the same bond rule (the outermost particles sit in the soft
    surface skin, which shifts nu by 0.005 - 0.022 here). TE1-PD and L4-PD give the same nu and
    the same PD field to round-off (1e-10): TE1 with the full 3D law holds the uniform in-plane
    stretch, and the xz term of one L4 element has no load in this symmetric scene.
    """
    te1, l4 = _solve("TE1", m, pv=pv), _solve("L4", m, pv=pv)
    block = _model("TE1", m, pv=pv).blocks[0]
    nu_te1 = measured_nu(block.x, te1.pd_displacement())
    nu_l4 = measured_nu(block.x, l4.pd_displacement())
    assert abs(nu_te1 - block.nu_bulk) < 0.03
    assert abs(nu_te1 - nu_l4) < 1e-10
    assert np.abs(te1.pd_displacement() - l4.pd_displacement()).max() < 1e-10 * np.abs(te1.U).max()


def test_l9_close_to_l4() -> None:
    """L9-PD differs from L4-PD by less than 0.002 in nu (scene S1), delta = 3."""
    block = _model("L9", 3).blocks[0]
    nu9 = measured_nu(block.x, _solve("L9", 3).pd_displacement())
    nu4 = measured_nu(block.x, _solve("L4", 3).pd_displacement())
    assert abs(nu9 - nu4) < 0.002


def test_volume_layer_removes_the_kink() -> None:
    """Interface distortion: with the face tie the strain next to the interface is
    2.37 times the mid-zone strain at delta = 3 (the PD skin at the zone's end face); a tied
    layer one horizon thick (zone overlapping the beams) brings it to 1.06 (< 1.25).
    """
    block = _model("TE1", 3).blocks[0]
    k_face = kink(block.x, _solve("TE1", 3).pd_displacement())
    thick = _model("TE1", 3, 3.0).blocks[0]
    k_vol = kink(thick.x, _solve("TE1", 3, 3.0).pd_displacement())
    assert 2.0 < k_face < 2.8
    assert k_vol < 1.25


def test_overlap_without_double_counting() -> None:
    """Over the overlap the beam carries the material: dropping the bonds among the tied particles
    leaves the beam's end displacement within 1.5 % of the pure-FE beam (the same clamped
    [0, 40] beam under P), keeping them stiffens the beam by more than 5 % (double counting).
    The face tie matches the pure-FE beam within 0.5 %.
    """
    ref_model = _beams("TE1")
    left = ref_model.beam("left")
    ref = pc.BeamModel([left], [pc.Clamp(0.0)], [pc.SurfaceTraction(40.0, None, total_force=(0, P, 0))]).solve()
    u_ref = ref.displacement([[0.0, 40.0, 0.0]])[0, 1]

    def u40(s: HybridSolution) -> float:
        return float(s.beam_solution().displacement([[0.0, 40.0, 0.0]])[0, 1])

    assert abs(u40(_solve("TE1", 3)) / u_ref - 1.0) < 0.005
    # the free beam [60, 100] stretches as a bar in uniaxial stress, P L / (E A) (0.13 % measured)
    b = _solve("TE1", 3).beam_solution()
    du = b.displacement([[0.0, 100.0, 0.0]])[0, 1] - b.displacement([[0.0, 60.0, 0.0]])[0, 1]
    assert du == pytest.approx(P * 40.0 / (E * 100.0), rel=0.005)
    assert abs(u40(_solve("TE1", 3, 3.0, tied_bonds="drop")) / u_ref - 1.0) < 0.015
    assert u40(_solve("TE1", 3, 3.0, tied_bonds="keep")) / u_ref < 0.95


def test_cell_layout_needs_an_overlap() -> None:
    """Cell-centred particles have none on the interface plane: a face tie is refused with a
    hint; with the zone overlapping the beams by one horizon the tied layer is the cell layers
    inside the beam (two at delta = 2), the multipliers carry P (rel 1e-8) and nu is within 0.03 of nu_bulk
    (0.2287 vs 0.2217 measured at delta = 2).
    """
    beams = _beams("TE1")
    flush = PDBlock(PDZone(Box((-5, 40, -5), (5, 60, 5)), dx=1.0, E=E, m=2, layout="cell"))
    with pytest.raises(InputError, match="'node' layout"):
        HybridModel(beams, [flush], [Tie(0, "left"), Tie(0, "right")])
    block = PDBlock(PDZone(Box((-5, 38, -5), (5, 62, 5)), dx=1.0, E=E, m=2, layout="cell"))
    s = HybridModel(beams, [block], [Tie(0, "left"), Tie(0, "right")]).solve_kkt()
    np.testing.assert_allclose(np.unique(block.x[s.tied_particles(0), 1]), [38.5, 39.5])
    np.testing.assert_allclose(s.interface_force(0), [0.0, P, 0.0], rtol=0, atol=1e-8 * P)
    np.testing.assert_allclose(s.interface_force(1), [0.0, -P, 0.0], rtol=0, atol=1e-8 * P)
    assert abs(measured_nu(block.x, s.pd_displacement()) - block.nu_bulk) < 0.03


# ---------------------------------------------------------------------------- bad input
def test_floating_zone_is_refused_before_factorisation(monkeypatch: pytest.MonkeyPatch) -> None:
    """A PD zone tied to no beam floats: HybridModel refuses it before anything is factorised."""
    import dolfinx_pdcuf.coupling.hybrid as hybrid

    def no_solve(*args: object, **kwargs: object) -> None:
        raise AssertionError("solve_petsc must not be reached")

    monkeypatch.setattr(hybrid, "solve_petsc", no_solve)
    a, b = PDBlock(_zone(2)), PDBlock(PDZone(Box((-5, 40, 20), (5, 60, 30)), dx=1.0, E=E, m=2,
                                                layout="node", name="loose"))
    with pytest.raises(InputError, match="'loose'.*tied to no beam"):
        HybridModel(_beams("L4"), [a, b], [Tie(0, "left"), Tie(0, "right")])
    with pytest.raises(InputError, match="tied to no beam"):
        HybridModel(_beams("L4"), [a], [])


def test_bad_ties() -> None:
    """Clear errors where the tie is wrong: a beam the zone does not reach, a tied layer thicker
    than the overlap, a face wider than the section, a particle tied twice, a beam left hanging,
    no supports.
    """
    beams = _beams("L4")
    far = PDBlock(PDZone(Box((-5, 45, -5), (5, 55, 5)), dx=1.0, E=E, m=2, layout="node"))
    with pytest.raises(InputError, match="do not touch"):
        tied_particles(far, beams.beam("left"))
    block = PDBlock(_zone(2))
    with pytest.raises(InputError, match="overlaps the beam by only 0"):
        tied_particles(block, beams.beam("left"), thickness=2.0)
    wide = PDBlock(_zone(2, x=(-6.0, 6.0)))
    with pytest.raises(OutsideDomainError, match="outside the beam's cross-section"):
        HybridModel(beams, [wide], [Tie(0, "left"), Tie(0, "right")])
    with pytest.raises(InputError, match="more than one Tie"):
        HybridModel(beams, [block], [Tie(0, "left"), Tie("bar", "left")])
    with pytest.raises(InputError, match="no beam named"):
        HybridModel(beams, [block], [Tie(0, "middle")])
    with pytest.raises(InputError, match="beam 'right'.* no support"):
        HybridModel(beams, [block], [Tie(0, "left")])  # the right beam hangs free
    free = pc.BeamModel(beams.beams, [], beams.loads)
    with pytest.raises(InputError, match="no supports"):
        HybridModel(free, [block], [Tie(0, "left"), Tie(0, "right")])
    with pytest.raises(InputError, match="thickness"):
        Tie(0, "left", thickness=-1.0)


def test_kkt_matrix_structure() -> None:
    """The KKT matrix is symmetric (exactly: K^PD, K^FE and the scaled B blocks are), its
    multiplier block is an explicit zero diagonal (a full diagonal pattern), and B is scaled
    by the median diagonal entry of K.
    """
    hm = _model("L4", 2)
    A, rhs, free, s = hm.kkt_system()
    n = free.size
    assert abs(A - A.T).max() <= 1e-14 * abs(A).max()
    C = A.tocoo()
    assert np.count_nonzero(C.row == C.col) == A.shape[0]  # every diagonal entry is stored
    lower = A[n:][:, n:]
    assert lower.nnz == hm.num_multipliers and abs(lower).max() == 0.0
    assert s == pytest.approx(float(np.median(hm.stiffness()[free][:, free].diagonal())), rel=1e-15)
    np.testing.assert_array_equal(rhs[n:], 0.0)


def test_remove_bonds_among_on_bsr_matches_csr_and_keeps_the_input():
    """The BSR fast path (what HybridModel uses) gives the same matrix as the CSR path and
    leaves the cached K^PD untouched.
    """
    block = PDBlock(PDZone(Box((0, 0, 0), (4, 5, 4)), dx=1.0, E=E, m=2, layout="node"))
    Kb = block.stiffness_scipy()
    before = Kb.data.copy()
    tied = block.layer("y", 0.0, 1.0)
    out = remove_bonds_among(Kb, tied)
    assert out.format == "bsr" and out.blocksize == (3, 3)
    ref = remove_bonds_among(sp.csr_array(Kb), tied)
    assert ref.format == "csr"
    assert abs(sp.csr_array(out) - ref).max() == 0.0
    assert np.array_equal(Kb.data, before)


def test_block_diag_csr_matches_scipy():
    from dolfinx_pdcuf.linalg import block_diag_csr

    rng = np.random.default_rng(1)
    parts = [sp.random_array((5, 7), density=0.4, rng=rng, format="csr"), sp.csr_array((0, 3)),
             sp.random_array((4, 4), density=0.5, rng=rng, format="coo"), sp.eye_array(3, format="bsr")]
    dup = sp.csr_array((np.array([1.0, 2.0]), np.array([1, 1]), np.array([0, 2, 2])), shape=(2, 3))  # duplicates
    parts.append(dup)
    got = block_diag_csr(parts)
    want = sp.csr_array(sp.block_diag(parts, format="csr"))
    assert got.shape == want.shape and abs(got - want).max() == 0.0 and got.has_canonical_format
