"""Extension point of the PD constitutive model: toy materials defined here, outside the
package, registered by name and used by zones, blocks, the lattice tables and the solve.

* ``scaled-pmb``: the bond-based PMB with its micro-modulus times ``s``. Without a bulk
  calibration K^PD must be exactly ``s`` times the PMB's (``s`` a power of two: bit for bit);
  with one the calibration, which asks the material, must take the factor out again.
* ``inverse-length``: bond-based with the influence function ``omega = delta / |xi|`` and its
  micro-modulus ``c = 9 E / (pi delta**4)`` (the continuum bulk modulus 2E/3 over the horizon
  sphere: ``c/4 int omega |xi| dV = c pi delta**4 / 3 = 9 K / 2``). K^PD must equal a kernel
  computed here from the particle coordinates.
* ``self-assembled``: the PMB through the :class:`PDAssembly` hook, K^PD built here from the
  neighbour table, the way a model with another reach (state-based) would plug in.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import numpy.typing as npt
import pytest
import scipy.sparse as sp
from scipy.spatial import cKDTree

import dolfinx_pdcuf  # noqa: F401  (MPI before PETSc)
from dolfinx_pdcuf.errors import InputError
from dolfinx_pdcuf.peridynamics import (
    BondBased,
    Box,
    PDBlock,
    PDMaterial,
    PDStencil,
    PDZone,
    lattice_constants,
    make_pd_material,
    partial_volume_factor,
    pd_material_names,
    register_pd_material,
    solve_static,
    unregister_pd_material,
)
from dolfinx_pdcuf.peridynamics.corrections import bond_factors

E = 5.0


# --------------------------------------------------------------------------- toy materials
@dataclass(frozen=True)
class ScaledPMB(BondBased):
    """The PMB with the micro-modulus times ``s`` (every other member follows from it)."""

    s: float = 2.0
    name: ClassVar[str] = "scaled-pmb"

    def micromodulus(self, E: float, delta: float) -> float:
        """``s`` times the PMB's."""
        return self.s * super().micromodulus(E, delta)


@dataclass(frozen=True)
class InverseLength(BondBased):
    """Bond-based with omega = delta / |xi| (grid units: m / |o|), calibrated to E."""

    name: ClassVar[str] = "inverse-length"

    def micromodulus(self, E: float, delta: float) -> float:
        """``9 E / (pi delta**4)``: the continuum bulk modulus 2E/3 with omega = delta / |xi|."""
        return 9.0 * E / (np.pi * delta**4)

    @staticmethod
    def _omega(offsets: npt.NDArray[np.int64], m: float) -> npt.NDArray[np.float64]:
        n = np.linalg.norm(offsets.astype(np.float64), axis=1)
        return np.divide(m, n, out=np.zeros_like(n), where=n > 0)

    def pair_blocks(self, offsets, weights, E, m, dx):
        """The PMB's blocks with omega on the weights."""
        return super().pair_blocks(offsets, weights * self._omega(offsets, m), E, m, dx)

    def lattice_moduli(self, offsets, weights, E, m):
        """The PMB's moduli with omega on the weights."""
        return super().lattice_moduli(offsets, weights * self._omega(offsets, m), E, m)

    def uniaxial_energy_weights(self, offsets, weights):
        """The PMB's, with omega / m (a positive factor off) on the weights."""
        return super().uniaxial_energy_weights(offsets, weights * self._omega(offsets, 1.0))  # up to a factor


class _MatrixOperator:
    """Matrix-free view of an assembled matrix (what PDOperator asks)."""

    def __init__(self, K: sp.bsr_matrix) -> None:
        self.K, self.n = K, K.shape[0] // 3

    def apply(self, u: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        return self.K @ u

    def diagonal(self) -> npt.NDArray[np.float64]:
        return self.K.diagonal()


class _NeighbourListAssembly:
    """K^PD of the PMB built from the neighbour table, bond by bond (no stencil blocks), with the
    surface factors G of the zone's correction.
    """

    def __init__(self, st: PDStencil, c_grid: float) -> None:
        nb = st.neighbours
        i, k = np.nonzero(nb.bond_mask)
        j = nb.table[i, k]
        o = nb.offsets[k].astype(np.float64)
        r = np.linalg.norm(o, axis=1)
        G = bond_factors(st.surface_method, st.surface, nb, slice(0, st.ijk.shape[0]))
        g = 1.0 if G is None else G[i, k]
        B = (c_grid * st.dx * st.weights[k] * g / r**3)[:, None, None] * o[:, :, None] * o[:, None, :]
        n = st.ijk.shape[0]
        blocks = np.concatenate([-B, B])  # K_ij = -B_ij; K_ii = sum_j B_ij (each bond seen from both ends)
        rows, cols = np.concatenate([i, i]), np.concatenate([j, i])
        self.K = sp.bsr_matrix(sp.coo_matrix(
            (blocks.reshape(-1), (np.repeat(3 * rows, 9) + np.tile(np.repeat(np.arange(3), 3), rows.size),
                                  np.repeat(3 * cols, 9) + np.tile(np.tile(np.arange(3), 3), rows.size))),
            shape=(3 * n, 3 * n)).tocsr(), blocksize=(3, 3))
        self.volume = st.volume
        self.pairs = (i, j, B)

    def stiffness(self) -> sp.bsr_matrix:
        return self.K

    def operator(self, path: str) -> _MatrixOperator:
        return _MatrixOperator(self.K)

    def energy_density(self, u: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        i, j, B = self.pairs
        u3 = u.reshape(-1, 3)
        du = u3[j] - u3[i]
        return np.bincount(i, np.einsum("kab,ka,kb->k", B, du, du), minlength=u3.shape[0]) / (4.0 * self.volume)


@dataclass(frozen=True)
class SelfAssembled(BondBased):
    """The PMB, assembled by the material itself through the assembly hook."""

    name: ClassVar[str] = "self-assembled"

    def assembly(self, stencil: PDStencil) -> _NeighbourListAssembly:
        """K^PD from the neighbour table (see :class:`_NeighbourListAssembly`)."""
        return _NeighbourListAssembly(stencil, self.micromodulus(stencil.E, stencil.m))


@pytest.fixture
def toys():
    """The three toy materials registered for one test, unregistered afterwards."""
    register_pd_material("scaled-pmb", ScaledPMB)
    register_pd_material("inverse-length", InverseLength)
    register_pd_material("self-assembled", SelfAssembled)
    yield
    for name in ("scaled-pmb", "inverse-length", "self-assembled"):
        unregister_pd_material(name)


def small_block(material: object = "bond-based", m: float = 3.0, rule: str = "none", surface: str = "none",
                bulk: str = "none", iso: bool = False, n: tuple[int, int, int] = (7, 6, 5),
                dx: float = 0.5) -> PDBlock:
    lo = np.array([0.3, -1.0, 2.0])
    return PDBlock(PDZone(Box(tuple(lo), tuple(lo + np.array(n) * dx)), dx=dx, E=E, m=m, partial_volume=rule,
                          surface_correction=surface, bulk_correction=bulk, isotropic_calibration=iso,
                          material=material))


def assert_rigid_null_space(block: PDBlock) -> None:
    K = block.stiffness_scipy()
    scale = np.abs(K.data).max()
    assert abs(K - K.T).max() <= 1e-14 * scale
    R = block.rigid_body_modes()
    assert np.abs(K @ R[:3].T).max() <= 1e-13 * scale
    assert np.abs(K @ R.T).max() <= 1e-13 * scale * np.abs(block.x).max()


# --------------------------------------------------------------------------- tests
@pytest.mark.parametrize("rule", ["none", "linear"])
@pytest.mark.parametrize("surface", ["none", "volume", "energy"])
def test_scaled_micromodulus_scales_the_stiffness_exactly(toys, rule: str, surface: str) -> None:
    ref = small_block("bond-based", 3.015, rule, surface)
    two = small_block("scaled-pmb", 3.015, rule, surface)
    assert isinstance(two.material, ScaledPMB) and two.zone.material == ScaledPMB(2.0)
    assert two.zone.micromodulus == 2.0 * ref.zone.micromodulus
    K, K2 = ref.stiffness_scipy(), two.stiffness_scipy()
    assert np.array_equal(K2.indices, K.indices) and np.array_equal(K2.data, 2.0 * K.data)  # bit for bit
    three = small_block({"model": "Scaled-PMB", "s": 3.0}, 3.015, rule, surface)  # names are case-insensitive
    np.testing.assert_allclose(three.stiffness_scipy().data, 3.0 * K.data, rtol=0, atol=1e-14 * 3 * abs(K).max())
    assert_rigid_null_space(three)
    u = np.sin(0.37 * np.arange(ref.n_dofs))
    np.testing.assert_allclose(three.operator().apply(u), 3.0 * ref.operator().apply(u),
                               rtol=0, atol=1e-12 * np.abs(K @ u).max())
    np.testing.assert_allclose(three.energy_density(u), 3.0 * ref.energy_density(u), rtol=1e-14)
    L, L3 = ref.lattice, three.lattice
    assert (L3.C11, L3.C12, L3.C44) == pytest.approx((3 * L.C11, 3 * L.C12, 3 * L.C44), rel=1e-15)


@pytest.mark.parametrize("bulk", ["bulk_modulus", "uniaxial_strain"])
def test_calibrations_ask_the_material(toys, bulk: str) -> None:
    """A bulk calibration of the scaled PMB scales c back: the same K^PD and lattice as the PMB's."""
    ref = small_block("bond-based", 3.0, "linear", "energy", bulk)
    four = small_block(ScaledPMB(4.0), 3.0, "linear", "energy", bulk)
    np.testing.assert_allclose(four.offset_weights, ref.offset_weights / 4.0, rtol=1e-14)
    K, K4 = ref.stiffness_scipy(), four.stiffness_scipy()
    np.testing.assert_allclose(K4.data, K.data, rtol=0, atol=1e-14 * np.abs(K.data).max())
    L = lattice_constants(3.0, "linear", bulk_correction=bulk, E=E, material="scaled-pmb")
    L_ref = lattice_constants(3.0, "linear", bulk_correction=bulk, E=E)
    assert (L.C11, L.C12, L.C44) == pytest.approx((L_ref.C11, L_ref.C12, L_ref.C44), rel=1e-14)


def test_isotropic_calibration_asks_the_material(toys) -> None:
    """The shell weights of the scaled PMB (the ones closest to 1) differ from the PMB's, and its
    bulk is still exactly isotropic with C11 = 1.2 E.
    """
    ref = small_block("bond-based", 3.0, "linear", iso=True)
    four = small_block(ScaledPMB(4.0), 3.0, "linear", iso=True)
    assert not np.allclose(four.offset_weights, ref.offset_weights, rtol=1e-3)
    for L in (four.lattice, lattice_constants(3.0, "linear", isotropic_calibration=True, E=E,
                                              material={"model": "scaled-pmb", "s": 4.0})):
        assert L.C11 == pytest.approx(1.2 * E, rel=1e-12) and L.anisotropy == pytest.approx(1.0, rel=1e-12)
        assert L.K == pytest.approx(2 * E / 3, rel=1e-12)


@pytest.mark.parametrize("rule", ["none", "linear"])
def test_influence_function_matches_an_independent_kernel(toys, rule: str) -> None:
    """K^PD of the inverse-length material equals the bond sum computed from coordinates."""
    m, dx = 3.0, 0.5
    block = small_block("inverse-length", m, rule, dx=dx)
    x = block.x
    pairs = cKDTree(x).query_pairs(m * dx * (1 + 1e-9), output_type="ndarray")
    xi = x[pairs[:, 1]] - x[pairs[:, 0]]
    r = np.linalg.norm(xi, axis=1)
    beta = partial_volume_factor(r / dx, m, rule)
    delta = m * dx
    c = 9 * E / (np.pi * delta**4)
    k = c * (delta / r) * beta * dx**6 / r**3
    B = k[:, None, None] * xi[:, :, None] * xi[:, None, :]
    n = block.n_particles
    ref = np.zeros((n, n, 3, 3))
    ref[pairs[:, 0], pairs[:, 1]] = ref[pairs[:, 1], pairs[:, 0]] = -B
    np.add.at(ref, (pairs[:, 0], pairs[:, 0]), B)
    np.add.at(ref, (pairs[:, 1], pairs[:, 1]), B)
    ref = ref.transpose(0, 2, 1, 3).reshape(3 * n, 3 * n)
    K = block.stiffness_scipy().toarray()
    assert np.abs(K - ref).max() <= 1e-13 * np.abs(ref).max()
    assert block.n_bonds == pairs.shape[0]
    assert_rigid_null_space(block)


def test_influence_function_calibrations(toys) -> None:
    """The isotropic calibration sees the inverse-length kernel: an exact isotropic bulk with
    C11 = 1.2 E from other shell weights than the PMB's; the bulk-modulus correction K = 2E/3.
    """
    L = lattice_constants(3.0, "linear", isotropic_calibration=True, E=E, material="inverse-length")
    assert L.C11 == pytest.approx(1.2 * E, rel=1e-12) and L.C11 == pytest.approx(3 * L.C12, rel=1e-12)
    assert L.C44 == L.C12 and L.nu == pytest.approx(0.25, rel=1e-12)
    pmb, inv = small_block(iso=True, rule="linear"), small_block("inverse-length", iso=True, rule="linear")
    assert not np.allclose(pmb.offset_weights, inv.offset_weights, rtol=1e-3)
    assert inv.lattice.anisotropy == pytest.approx(1.0, rel=1e-12)
    Lk = lattice_constants(3.0, "none", bulk_correction="bulk_modulus", E=E, material="inverse-length")
    assert Lk.K == pytest.approx(2 * E / 3, rel=1e-12)


def test_self_assembled_material_through_the_hook(toys) -> None:
    """A material that builds K^PD itself from the neighbour lists: the block uses its matrix,
    operator and energy density, which here must equal the pair-stencil PMB's.
    """
    ref = small_block("bond-based", 3.015, "linear", "energy")
    own = small_block("self-assembled", 3.015, "linear", "energy")
    assert ref.assembly is None and own.assembly is not None
    K, Ko = ref.stiffness_scipy(), own.stiffness_scipy()
    scale = np.abs(K.data).max()
    assert abs(sp.csr_array(K) - sp.csr_array(Ko)).max() <= 1e-13 * scale
    np.testing.assert_allclose(own.diagonal_blocks, ref.diagonal_blocks, rtol=0, atol=1e-13 * scale)
    u = np.cos(0.11 * np.arange(ref.n_dofs))
    np.testing.assert_allclose(own.operator().apply(u), ref.operator().apply(u), rtol=0,
                               atol=1e-12 * np.abs(K @ u).max())
    np.testing.assert_allclose(own.energy_density(u), ref.energy_density(u), rtol=1e-12)
    M = own.shell_operator(petsc_options_prefix="t_own_")
    x, y = M.createVecs()
    x.array[:] = u
    M.mult(x, y)
    np.testing.assert_allclose(y.array, K @ u, rtol=0, atol=1e-12 * np.abs(K @ u).max())
    for obj in (M, x, y):
        obj.destroy()
    assert_rigid_null_space(own)


def _bar(material: object) -> tuple[PDBlock, np.ndarray]:
    """Free bar 2 x 0.5 x 0.5 pulled by opposite tractions on its ends: the stand-alone solve."""
    block = PDBlock(PDZone(Box((0, 0, 0), (2.0, 0.5, 0.5)), dx=0.1, E=E, m=3.015, surface_correction="energy",
                           bulk_correction="uniaxial_strain", material=material, name="bar"))
    s = 1e-3
    F = block.traction("x+", (s, 0, 0)) + block.traction("x-", (-s, 0, 0))
    return block, solve_static(block, F, petsc_options={"ksp_rtol": 1e-12}, petsc_options_prefix="t_bar_")


def _elongation_ratio(block: PDBlock, u: np.ndarray) -> float:
    u3 = u.reshape(-1, 3)
    left, right = block.surface_layer("x-"), block.surface_layer("x+")
    exact = 1e-3 / E * (block.x[right, 0].mean() - block.x[left, 0].mean())
    return float((u3[right, 0].mean() - u3[left, 0].mean()) / exact)


def test_standalone_tension_solve(toys) -> None:
    """solve_static with registered materials: the calibrated scaled PMB gives the PMB's solution,
    the uncalibrated one (no bulk correction) 1/s of it; inverse-length is a stiffness within
    15 % of E's (its skin differs), and the self-assembled PMB the PMB's solution.
    """
    ref, u = _bar("bond-based")
    r = _elongation_ratio(ref, u)
    assert 0.9 < r < 1.1
    for name in ("scaled-pmb", "self-assembled"):
        block, v = _bar(name)
        np.testing.assert_allclose(v, u, rtol=0, atol=1e-8 * np.abs(u).max())
    block = PDBlock(PDZone(Box((0, 0, 0), (2.0, 0.5, 0.5)), dx=0.1, E=E, m=3.015, material=ScaledPMB(2.0)))
    base = PDBlock(PDZone(Box((0, 0, 0), (2.0, 0.5, 0.5)), dx=0.1, E=E, m=3.015))
    F = base.traction("x+", (1e-3, 0, 0)) + base.traction("x-", (-1e-3, 0, 0))
    np.testing.assert_allclose(2.0 * solve_static(block, F, petsc_options={"ksp_rtol": 1e-12}),
                               solve_static(base, F, petsc_options={"ksp_rtol": 1e-12}),
                               rtol=0, atol=1e-7 * np.abs(u).max())
    inv, w = _bar("inverse-length")
    assert abs(_elongation_ratio(inv, w) - 1.0) < 0.15


def test_registry(toys) -> None:
    assert pd_material_names()[:2] == ("bond-based", "pmb")
    assert {"scaled-pmb", "inverse-length", "self-assembled"} <= set(pd_material_names())
    assert make_pd_material() == BondBased() and make_pd_material("PMB") == BondBased()
    assert PDZone(Box((0, 0, 0), (1, 1, 1)), dx=0.25, E=E).material == BondBased()
    assert isinstance(make_pd_material("scaled-pmb", s=8.0), PDMaterial)
    inst = InverseLength()
    assert make_pd_material(inst) is inst
    with pytest.raises(InputError, match="unknown PD material 'no-such-model'; registered: 'bond-based', 'pmb'"):
        PDZone(Box((0, 0, 0), (1, 1, 1)), dx=0.25, E=E, material="no-such-model")
    with pytest.raises(InputError, match="registered already"):
        register_pd_material("scaled-pmb", ScaledPMB)
    with pytest.raises(InputError, match="not callable"):
        register_pd_material("broken", 3.0)  # type: ignore[arg-type]
    with pytest.raises(InputError, match="do not fit its factory"):
        make_pd_material("scaled-pmb", t=1.0)
    with pytest.raises(InputError, match="with a material instance"):
        make_pd_material(inst, s=2.0)
    with pytest.raises(InputError, match="has no 'model'"):
        make_pd_material({"s": 2.0})

    class Incomplete:
        name = "incomplete"

        def micromodulus(self, E: float, delta: float) -> float:
            return E

    with pytest.raises(InputError, match="without poisson_ratio, pair_blocks, lattice_moduli"):
        PDZone(Box((0, 0, 0), (1, 1, 1)), dx=0.25, E=E, material=Incomplete())
    register_pd_material("incomplete", Incomplete)
    try:
        with pytest.raises(InputError, match="factory returned a Incomplete"):
            make_pd_material("incomplete")
    finally:
        unregister_pd_material("incomplete")
    unregister_pd_material("scaled-pmb")
    with pytest.raises(InputError, match="unknown PD material 'scaled-pmb'"):
        make_pd_material("scaled-pmb")
    register_pd_material("scaled-pmb", ScaledPMB)  # the fixture's teardown removes it again


def test_tied_layer_of_a_self_assembled_material_needs_its_rule(toys) -> None:
    """The layer tie drops the tied particles' energy; a material with its own assembly and no
    ``stiffness_without`` gets an error naming the cures (removing pair blocks from its matrix
    would be wrong for a state-based K), not a silently wrong K.
    """
    from dataclasses import replace

    from dolfinx_pdcuf.scene.builder import build
    from dolfinx_pdcuf.scene.builtin import bar_scene
    from dolfinx_pdcuf.scene.types import PDPart

    scene = bar_scene("TE1", dx=2.0).scene
    z = scene.zones[0]
    own = PDPart(z.name, z.lo, z.hi, z.dx, m=z.m, material=SelfAssembled())
    with pytest.raises(InputError, match=r"stiffness_without.*tied_bonds='keep'"):
        build(replace(scene, zones=(own,))).solve("kkt")
