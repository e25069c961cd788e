"""The linearised state-based PD material (LPS, dolfinx_pdcuf.peridynamics.lps).

Sources: Silling, Epton, Weckner, Xu & Askari, J. Elasticity 88 (2007) 151-184 (the linear
peridynamic solid: weighted volume m, dilatation theta, energy density
``W = K theta^2 / 2 + 15 mu / (2 m) sum w (e - theta |xi| / 3)^2 V``), evaluated here
independently from the particle coordinates (k-d tree pairs, the unexpanded energy); the
closed forms of isotropic elasticity for the patch tests (``div sigma`` of a quadratic field)
and the Cauchy-Born constants of the periodic lattice.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.spatial import cKDTree

import dolfinx_pdcuf  # noqa: F401  (MPI before PETSc)
from dolfinx_pdcuf.errors import InputError
from dolfinx_pdcuf.peridynamics import (
    BondBased,
    Box,
    LinearLPS,
    PDBlock,
    PDStencil,
    PDZone,
    assemble_bsr,
    lattice_constants,
    make_pd_material,
    partial_volume_factor,
    pd_material_names,
    solve_static,
)
from dolfinx_pdcuf.peridynamics.lps import lame
from dolfinx_pdcuf.peridynamics.stiffness import remove_bonds_among

E = 5.0


def lps_block(nu: float = 0.3, m: float = 3.0, rule: str = "none", zone_surface: str = "none",
              n: tuple[int, int, int] = (7, 6, 5), dx: float = 0.5, **mat: object) -> PDBlock:
    """A small LPS block; ``mat`` are LinearLPS parameters, ``zone_surface`` the zone's surface_correction."""
    lo = np.array([0.3, -1.0, 2.0])
    return PDBlock(PDZone(Box(tuple(lo), tuple(lo + np.array(n) * dx)), dx=dx, E=E, m=m, partial_volume=rule,
                          surface_correction=zone_surface, material={"model": "lps", "nu": nu, **mat}))


def assert_symmetric_with_rigid_null_space(block: PDBlock) -> None:
    K = block.stiffness_scipy()
    scale = np.abs(K.data).max()
    assert K.blocksize == (3, 3)
    assert abs(K - K.T).max() <= 1e-14 * scale
    R = block.rigid_body_modes()
    assert np.abs(K @ R[:3].T).max() <= 1e-13 * scale
    assert np.abs(K @ R.T).max() <= 1e-13 * scale * np.abs(block.x).max()


# --------------------------------------------------------------------------- registry, input
def test_registry_and_descriptions() -> None:
    assert {"lps", "state-based"} <= set(pd_material_names())
    assert make_pd_material("lps", nu=0.3) == LinearLPS(0.3)
    assert make_pd_material({"model": "State-Based", "nu": 0.33, "influence": "inverse"}) == LinearLPS(0.33, "inverse")
    zone = PDZone(Box((0, 0, 0), (1, 1, 1)), dx=0.25, E=E, material={"model": "lps", "nu": 0.33})
    assert zone.material == LinearLPS(0.33) and zone.material.poisson_ratio == 0.33
    assert LinearLPS(0.2, influence=lambda r: 1.0 - r * r / 2).omega(np.array([1.0])) == pytest.approx([0.5])


@pytest.mark.parametrize("kwargs,match", [
    ({"nu": 0.5}, "incompressible"),
    ({"nu": 0.7}, "incompressible"),
    ({"nu": -1.0}, "needs nu > -1"),
    ({"nu": "0.3"}, "must be a finite real Poisson ratio"),
    ({"nu": float("nan")}, "must be a finite real Poisson ratio"),
    ({"nu": 0.3, "influence": "cubic"}, "influence = 'cubic'; expected one of"),
    ({"nu": 0.3, "influence": lambda r: -r}, "finite positive value"),
    ({"nu": 0.3, "influence": lambda r: 1.0}, "finite positive value"),
    ({"nu": 0.3, "calibration": "shells"}, "calibration = 'shells'; expected one of"),
    ({"nu": 0.3, "surface": "energy"}, "surface = 'energy'; expected one of"),
])
def test_bad_parameters(kwargs: dict, match: str) -> None:
    with pytest.raises(InputError, match=match):
        make_pd_material("lps", **kwargs)


def test_lps_refuses_the_scalar_calibrations_and_a_too_small_horizon() -> None:
    """The bulk calibrations scale the bond factors; LPS is invariant to that scale (m_i normalises it)."""
    box = Box((0, 0, 0), (2, 2, 2))
    for kw in ({"bulk_correction": "bulk_modulus"}, {"bulk_correction": "uniaxial_strain"},
               {"isotropic_calibration": True}):
        with pytest.raises(InputError, match="not proportional to the bond factors"):
            PDBlock(PDZone(box, dx=0.25, E=E, material={"model": "lps", "nu": 0.3}, **kw))
    with pytest.raises(InputError, match="no opposite cubic anisotropies"):
        lattice_constants(1.0, material=LinearLPS(0.3))
    with pytest.raises(InputError, match="no shear stiffness"):
        lattice_constants(1.0, material=LinearLPS(0.3, calibration="none"))
    with pytest.raises(InputError, match="path = 'dense'"):
        lps_block().assembly.operator("dense")


# --------------------------------------------------------------------------- the operators
@pytest.mark.parametrize("nu,rule,surface,influence", [
    (0.3, "none", "none", "constant"), (0.1, "linear", "none", "gaussian"), (0.45, "linear", "volume", "inverse"),
    (0.33, "none", "energy", "constant"), (-0.2, "none", "none", "inverse"),
])
def test_symmetry_rigid_modes_energy_and_operator(nu: float, rule: str, surface: str, influence: str) -> None:
    block = lps_block(nu, 3.015, rule, surface, influence=influence)
    assert_symmetric_with_rigid_null_space(block)
    K = block.stiffness_scipy()
    u = np.sin(0.37 * np.arange(block.n_dofs)) + 0.2 * np.cos(0.05 * np.arange(block.n_dofs))
    W = block.energy_density(u)
    assert np.sum(W * block.volume) == pytest.approx(u @ (K @ u) / 2, rel=1e-12)
    assert np.all(W >= -1e-12 * np.abs(W).max())
    op = block.operator()
    np.testing.assert_allclose(op.apply(u), K @ u, rtol=0, atol=1e-12 * np.abs(K @ u).max())
    np.testing.assert_allclose(op.diagonal(), K.diagonal(), rtol=0, atol=1e-13 * np.abs(K.data).max())
    np.testing.assert_allclose(block.diagonal_blocks[:, 0, 0], K.diagonal()[0::3], rtol=1e-14)
    M = block.shell_operator(petsc_options_prefix="t_lps_")
    x, y = M.createVecs()
    x.array[:] = u
    M.mult(x, y)
    np.testing.assert_allclose(y.array, K @ u, rtol=0, atol=1e-12 * np.abs(K @ u).max())
    for obj in (M, x, y):
        obj.destroy()


def _independent_lps(block: PDBlock, nu: float, u: np.ndarray, rule: str) -> tuple[np.ndarray, np.ndarray]:
    """Dilatation and energy density of the raw LPS (constant influence) from k-d tree pairs (Silling et al. 2007)."""
    x, dx, m = block.x, block.dx, block.zone.m
    V = block.volume
    pairs = cKDTree(x).query_pairs(m * dx * (1 + 1e-9), output_type="ndarray")
    i = np.concatenate([pairs[:, 0], pairs[:, 1]])
    j = np.concatenate([pairs[:, 1], pairs[:, 0]])
    xi = x[j] - x[i]
    r = np.linalg.norm(xi, axis=1)
    w = partial_volume_factor(r / dx, m, rule)
    u3 = u.reshape(-1, 3)
    e = np.einsum("ka,ka->k", xi / r[:, None], u3[j] - u3[i])
    n = x.shape[0]
    mw = np.bincount(i, w * r**2 * V[j], minlength=n)
    theta = 3.0 / mw * np.bincount(i, w * r * e * V[j], minlength=n)
    lam, mu = lame(E, nu)
    K = lam + 2 * mu / 3
    dev = np.bincount(i, w * (e - theta[i] * r / 3) ** 2 * V[j], minlength=n)
    return theta, K * theta**2 / 2 + 15 * mu / (2 * mw) * dev


@pytest.mark.parametrize("nu,rule", [(0.3, "none"), (0.12, "linear"), (0.45, "none")])
def test_energy_and_dilatation_against_the_unexpanded_formulas(nu: float, rule: str) -> None:
    """W_i and theta_i equal the Silling et al. (2007) formulas evaluated from the coordinates."""
    block = lps_block(nu, 3.015, rule, calibration="none", surface="weighted-volume")
    u = np.cos(0.21 * np.arange(block.n_dofs)) * np.linspace(0.5, 2.0, block.n_dofs)
    theta, W = _independent_lps(block, nu, u, rule)
    np.testing.assert_allclose(block.assembly.dilatation(u), theta, rtol=0, atol=1e-12 * np.abs(theta).max())
    np.testing.assert_allclose(block.energy_density(u), W, rtol=1e-11, atol=1e-13 * W.max())
    K = block.stiffness_scipy()
    assert u @ (K @ u) / 2 == pytest.approx(np.sum(W * block.volume), rel=1e-12)


@pytest.mark.parametrize("nu,cal,rule", [(0.3, "isotropic", "none"), (0.1, "isotropic", "linear"),
                                         (0.45, "moments", "none")])
def test_position_aware_surface_is_exact_for_homogeneous_strains(nu: float, cal: str, rule: str) -> None:
    """Default surface treatment: at every particle except those on the box edges (where no
    non-negative weights have the full-family moments: their family lies in a quarter space),
    theta_i = tr eps and W_i = eps : C : eps / 2 with the bulk lattice's C, for any homogeneous
    strain; the plain weighted-volume model is off by tens of per cent in the skin.
    """
    block = lps_block(nu, 3.015, rule, n=(9, 8, 7), calibration=cal)
    plain = lps_block(nu, 3.015, rule, n=(9, 8, 7), calibration=cal, surface="weighted-volume")
    kept = block.assembly.nominal_weights
    lo, hi = block.ijk.min(axis=0), block.ijk.max(axis=0)
    on_face = ((block.ijk == lo) | (block.ijk == hi)).sum(axis=1)
    assert np.array_equal(kept, on_face >= 2)  # the edges (and corners) of the box, nothing else
    C = block.lattice.voigt()
    rng = np.random.default_rng(3)
    for _ in range(3):
        g = rng.standard_normal((3, 3)) * 1e-3
        eps = 0.5 * (g + g.T)
        u = (block.x @ g.T).reshape(-1)  # a rotation part too: it must not matter
        ev = np.array([eps[0, 0], eps[1, 1], eps[2, 2], 2 * eps[1, 2], 2 * eps[0, 2], 2 * eps[0, 1]])
        W_exact = 0.5 * ev @ C @ ev
        W, theta = block.energy_density(u), block.assembly.dilatation(u)
        np.testing.assert_allclose(W[~kept], W_exact, rtol=1e-9)
        np.testing.assert_allclose(theta[~kept], np.trace(eps), rtol=1e-9, atol=1e-12)
        Wp = plain.energy_density(u)
        assert np.abs(Wp[~kept] / W_exact - 1).max() > 0.1
    assert_symmetric_with_rigid_null_space(block)


def test_quarter_poisson_ratio_is_a_pair_model() -> None:
    """At nu = 1/4 (lambda = mu) LPS is bond-based: K = sum_bonds 15 mu V^2 w (1/m_i + 1/m_j) n n^T,
    i.e. the stencil assembly of its bulk pair blocks (2 p w / m_bulk n n^T V^2) with the bond factor
    G_ij = (m_bulk/m_i + m_bulk/m_j) / 2 (the volume-method form with lambda_i = m_bulk / m_i).
    With the inverse influence those blocks are the PMB's with the exact bulk modulus
    (bulk_correction="bulk_modulus"): c = 30 mu delta / m_bulk against 12 E / (pi delta^4).
    """
    for influence in ("constant", "inverse"):
        block = lps_block(0.25, 3.015, "linear", calibration="none", influence=influence, surface="weighted-volume")
        mat, st = block.material, block.assembly
        m_bulk = st.coefficients.m_bulk * block.dx**5  # grid units -> length^5
        lam_i = m_bulk / st.weighted_volume
        ref = assemble_bsr(block.neighbours, block.blocks, "volume", lam_i)
        K = block.stiffness_scipy()
        assert abs(sp.csr_array(K) - sp.csr_array(ref)).max() <= 1e-13 * np.abs(ref.data).max()
        assert K.indices.size == ref.indices.size  # no dilatation rows at nu = 1/4: the bond-based sparsity
        assert lam_i.min() >= 1.0 - 1e-12 and lam_i.max() > 3.0  # m_i <= m_bulk; the corners miss most of it
        if influence == "inverse":
            pmb = PDBlock(PDZone(block.zone.region, dx=block.dx, E=E, m=3.015, partial_volume="linear",
                                 bulk_correction="bulk_modulus"))
            np.testing.assert_allclose(block.blocks, pmb.blocks, rtol=0, atol=1e-13 * np.abs(pmb.blocks).max())
            assert mat.micromodulus(E, 1.7) == pytest.approx(BondBased().micromodulus(E, 1.7), rel=1e-14)


def test_micromodulus_of_the_continuum_pair_part() -> None:
    """Pair constant c = 30 mu delta / m, m = 4 pi delta^5 int omega r^4 dr: 75 mu / (2 pi delta^4) for omega = 1."""
    _, mu = lame(E, 0.3)
    assert LinearLPS(0.3).micromodulus(E, 2.0) == pytest.approx(75 * mu / (2 * np.pi * 16), rel=1e-13)
    assert LinearLPS(0.3, "inverse").micromodulus(E, 2.0) == pytest.approx(30 * mu / (np.pi * 16), rel=1e-13)


# --------------------------------------------------------------------------- bulk patch tests
def stencil_of(block: PDBlock) -> PDStencil:
    """The stencil data a block hands its material (to try several LPS materials on one grid)."""
    z = block.zone
    return PDStencil(x=block.x, ijk=block.ijk, volume=block.volume, neighbours=block.neighbours, beta=block.beta,
                     weights=block.offset_weights, E=float(z.E), m=float(z.m), dx=float(z.dx),
                     surface_method=z.surface_correction, surface=block.surface)


@pytest.mark.parametrize("m", [2, 3, 4])
def test_bulk_patch_tests(m: int) -> None:
    """Quadratic patch tests at the centre of a box 4 m + 1 particles wide.

    The centre is two horizons from every face (the dilatation of every neighbour sees a full
    family). A linear field gives no force; the quadratic fields give the force density of
    isotropic elasticity, -div sigma (per volume):

        u_x = a x^2:  f_x = -(lambda + 2 mu) 2 a;   u_x = a y^2:  f_x = -mu 2 a;   u_x = a x y:  f_y = -(lambda + mu) a

    with the default isotropic shell calibration exactly (round-off), for every nu. With the
    other calibrations the forces are those of the cubic Cauchy-Born constants of the lattice
    (C11, C44, C12 + C44, :meth:`LinearLPS.lattice_moduli`), to round-off as well: "moments"
    keeps mu (C44) and K exact, "none" K only.
    """
    n, dx, a = 4 * m + 1, 0.5, 1e-3
    lo = np.array([0.3, -1.0, 2.0])
    block = PDBlock(PDZone(Box(tuple(lo), tuple(lo + n * dx)), dx=dx, E=E, m=m))
    st = stencil_of(block)
    centre = np.flatnonzero(np.all(block.ijk == 2 * m, axis=1))
    assert centre.size == 1
    x = block.x
    lin = x @ (a * np.array([[1.0, 2.0, 3.0], [-0.5, 0.7, 0.2], [0.1, -0.3, 0.4]])).T + a
    fields = {k: np.zeros_like(x) for k in ("xx", "yy", "xy")}
    fields["xx"][:, 0] = a * x[:, 0] ** 2
    fields["yy"][:, 0] = a * x[:, 1] ** 2
    fields["xy"][:, 0] = a * x[:, 0] * x[:, 1]
    cases = [(nu, "isotropic") for nu in (0.0, 0.25, 0.3, 0.33, 0.45)] + [(0.3, "moments"), (0.3, "none")]
    for nu, cal in cases:
        mat = LinearLPS(nu, calibration=cal, surface="weighted-volume")  # the centre's families are full anyway
        op = mat.assembly(st).operator()
        f = {k: op.apply(v.reshape(-1)).reshape(-1, 3)[centre[0]] / block.volume[centre[0]]
             for k, v in (*fields.items(), ("lin", lin))}
        lam, mu = lame(E, nu)
        C11, C12, C44 = mat.lattice_moduli(block.neighbours.offsets, block.offset_weights, E, m)
        assert np.abs(f["lin"]).max() <= 1e-12 * a * E
        got = (f["xx"][0], f["yy"][0], f["xy"][1])
        np.testing.assert_allclose(got, (-2 * a * C11, -2 * a * C44, -a * (C12 + C44)), rtol=1e-11)
        if cal == "isotropic":
            np.testing.assert_allclose(got, (-2 * a * (lam + 2 * mu), -2 * a * mu, -a * (lam + mu)), rtol=1e-11)
        else:
            assert abs(f["xx"][0] / (-2 * a * (lam + 2 * mu)) - 1) > 1e-3  # the cubic anisotropy stays
            three_K = got[0] / (-2 * a) + 2 * (got[2] / -a - got[1] / (-2 * a))  # C11 + 2 C12
            assert three_K == pytest.approx(3 * lam + 2 * mu, rel=1e-11)
            if cal == "moments":
                assert got[1] == pytest.approx(-2 * a * mu, rel=1e-11)


@pytest.mark.parametrize("m,nu,cal,E_axis,nu_axis", [
    (2, 0.3, "none", 1.1307, 0.2739), (3, 0.3, "none", 0.8536, 0.3293), (4, 0.45, "none", 0.9723, 0.4514),
    (2, 0.33, "moments", 1.2454, 0.2883), (3, 0.1, "moments", 0.8052, 0.1779), (4, 0.25, "moments", 0.9607, 0.2598),
    (3, 0.4, "isotropic", 1.0, 0.4),
])
def test_periodic_bulk_constants_table(m: int, nu: float, cal: str, E_axis: float, nu_axis: float) -> None:
    """Entries of the table in docs/results.md (benchmarks/bench_lps.py constants), and its two laws:
    K exact for every calibration, the Zener ratio 2 C44 / (C11 - C12) = 2 B / (A - B) of the fourth
    moments alone (0.7778, 1.3299, 1.0491 for m = 2, 3, 4 whatever nu), 1 with the isotropic weights.
    """
    L = lattice_constants(m, material=LinearLPS(nu, calibration=cal), E=E)
    assert L.E / E == pytest.approx(E_axis, abs=1e-4) and L.nu == pytest.approx(nu_axis, abs=1e-4)
    lam, mu = lame(E, nu)
    assert L.K == pytest.approx(lam + 2 * mu / 3, rel=1e-12)
    zener = {2: 0.7778, 3: 1.3299, 4: 1.0491}[m] if cal != "isotropic" else 1.0
    assert L.anisotropy == pytest.approx(zener, abs=1e-4)


# --------------------------------------------------------------------------- a solve
def _free_bar(material: dict) -> tuple[float, float]:
    """Free bar 2 x 0.5 x 0.5 (20 x 5 x 5 particles, delta = 3.015 dx) pulled by opposite tractions:
    elongation between the end layers over sigma L / E, and the Poisson ratio of the middle half.
    """
    block = PDBlock(PDZone(Box((0, 0, 0), (2.0, 0.5, 0.5)), dx=0.1, E=E, m=3.015, material=material, name="bar"))
    s = 1e-3
    F = block.traction("x+", (s, 0, 0)) + block.traction("x-", (-s, 0, 0))
    u = solve_static(block, F, petsc_options={"ksp_rtol": 1e-12}, petsc_options_prefix="t_lps_bar_").reshape(-1, 3)
    x = block.x
    left, right = block.surface_layer("x-"), block.surface_layer("x+")
    ratio = (u[right, 0].mean() - u[left, 0].mean()) / (s / E * (x[right, 0].mean() - x[left, 0].mean()))
    mid = np.flatnonzero(np.abs(x[:, 0] - 1.0) <= 0.5 + 1e-9)
    exx, eyy, ezz = (np.polyfit(x[mid, d], u[mid, d], 1)[0] for d in range(3))
    return float(ratio), float(-(eyy + ezz) / (2 * exx))


def test_position_aware_surface_in_a_thin_bar() -> None:
    """A section 5 particles wide is all skin: the plain model's elongation is 24 % short, the
    position-aware default's 7.6 % (the 4 edge particles of every section keep the nominal
    weights); pinned values (benchmarks/bench_lps.py has the 10 x 10 section bar: 1.2 %).
    """
    r_pa, nu_pa = _free_bar({"model": "lps", "nu": 0.25})
    r_wv, nu_wv = _free_bar({"model": "lps", "nu": 0.25, "surface": "weighted-volume"})
    assert r_pa == pytest.approx(0.9236, abs=2e-3) and nu_pa == pytest.approx(0.2535, abs=2e-3)
    assert r_wv == pytest.approx(0.7611, abs=2e-3) and nu_wv == pytest.approx(0.2877, abs=2e-3)


def test_standalone_solve() -> None:
    """solve_static with an LPS block: residual of the PETSc solve and the symmetric elongation."""
    block = lps_block(0.3, 3.015, n=(12, 5, 5), dx=0.5)
    F = block.traction("x+", (1e-3, 0, 0)) + block.traction("x-", (-1e-3, 0, 0))
    u = solve_static(block, F, petsc_options={"ksp_rtol": 1e-12}, petsc_options_prefix="t_lps_bar_")
    K = block.stiffness_scipy()
    assert np.linalg.norm(K @ u - F) <= 1e-8 * np.linalg.norm(F)
    u3 = u.reshape(-1, 3)
    assert u3[block.surface_layer("x+"), 0].mean() > 0 > u3[block.surface_layer("x-"), 0].mean()


# --------------------------------------------------------------------------- the layer tie
@pytest.mark.parametrize("nu", [0.45, 0.1])
def test_stiffness_without_the_tied_layer(nu: float) -> None:
    """K^PD without the tied layer's energy (LPSAssembly.stiffness_without, the layer tie).

    Sources: the energy as a sum of family energies ``sum_i V_i W_i`` (Silling et al. 2007), each
    ``>= K theta_i^2 / 2 >= 0`` and zero for rigid motions. "families" is exactly the free
    particles' energy ``sum_{i free} V_i W_i`` (1e-12); both modes are symmetric positive
    semidefinite with the rigid modes in the null space (dense spectrum, 1e-12 of lambda_max),
    where taking the pair blocks out of the assembled K (the bond-based rule) gives eigenvalues
    below -1 % of lambda_max at nu = 0.45 and 0.1 (measured -13 % / -4 %).
    """
    block = lps_block(nu, 3.015, n=(5, 9, 5))
    x, a = block.x, block.assembly
    tied = np.flatnonzero(x[:, 1] < x[:, 1].min() + 1.2)  # three particle layers, the horizon 1.5
    assert 0 < tied.size < block.n_particles // 2
    R = block.rigid_body_modes()
    u = np.sin(0.37 * np.arange(block.n_dofs)) + 0.2 * np.cos(0.05 * np.arange(block.n_dofs))
    free = np.ones(block.n_particles, dtype=bool)
    free[tied] = False
    for mode in ("bonds", "families"):
        Kt = a.stiffness_without(tied, mode)
        scale = np.abs(Kt.data).max()
        assert Kt.blocksize == (3, 3) and abs(Kt - Kt.T).max() <= 1e-14 * scale
        assert np.abs(Kt @ R.T).max() <= 1e-13 * scale * np.abs(x).max()
        ev = np.linalg.eigvalsh(Kt.toarray())
        assert ev[0] >= -1e-12 * ev[-1]
        if mode == "families":
            W = block.energy_density(u)
            assert u @ (Kt @ u) / 2 == pytest.approx(np.sum((W * block.volume)[free]), rel=1e-12)
    old = remove_bonds_among(block.stiffness_scipy(), tied).toarray()
    ev = np.linalg.eigvalsh(old)
    assert ev[0] < -0.01 * ev[-1]
    with pytest.raises(InputError, match="mode = 'all'"):
        a.stiffness_without(tied, "all")
    with pytest.raises(InputError, match="must lie in"):
        a.stiffness_without([block.n_particles])


def test_stiffness_without_at_a_quarter_is_the_bond_based_rule() -> None:
    """At nu = 1/4 (kd = 0) LPS is a pair model, and mode "bonds" equals the removal of the tied-tied
    pair blocks from the assembled K (stiffness.remove_bonds_among), to 1e-13.
    """
    block = lps_block(0.25, 3.015, "linear", n=(5, 9, 5))
    tied = np.flatnonzero(block.x[:, 1] < block.x[:, 1].min() + 1.2)
    ref = sp.csr_array(remove_bonds_among(block.stiffness_scipy(), tied))
    Kt = sp.csr_array(block.assembly.stiffness_without(tied))
    assert abs(Kt - ref).max() <= 1e-13 * np.abs(ref.data).max()


# --------------------------------------------------------------------------- the ghost surface
def _quadratic_field(x: np.ndarray, centre: np.ndarray, seed: int = 5) -> np.ndarray:
    """A random quadratic displacement field about ``centre`` (linear and quadratic terms), interleaved."""
    rng = np.random.default_rng(seed)
    c = x - centre
    mono = np.column_stack([c, c[:, 0] ** 2, c[:, 1] ** 2, c[:, 2] ** 2, c[:, 0] * c[:, 1], c[:, 0] * c[:, 2],
                            c[:, 1] * c[:, 2]])
    return (mono @ (1e-3 * rng.standard_normal((9, 3)))).reshape(-1)


@pytest.mark.parametrize("nu,m,n", [(0.33, 3.015, (7, 6, 5)), (0.1, 2.0, (6, 5, 4)), (0.45, 2.0, (5, 6, 2))])
def test_ghost_surface_operators(nu: float, m: float, n: tuple[int, int, int]) -> None:
    """surface="ghost": K symmetric positive semidefinite with exactly the rigid modes in its null space
    (dense spectrum), sum W_i V_i = u^T K u / 2 to 1e-12, the matrix-free operator and the diagonal
    equal K; every particle with a bond leaving the zone is completed (the (5, 6, 2) block is two
    particles thick: its fit is linear through the thickness).
    """
    block = lps_block(nu, m, n=n, surface="ghost")
    a = block.assembly
    assert_symmetric_with_rigid_null_space(block)
    K = block.stiffness_scipy()
    ev = np.linalg.eigvalsh(K.toarray())
    assert np.all(np.abs(ev[:6]) <= 1e-12 * ev[-1]) and ev[6] > 1e-6 * ev[-1]
    lo, hi = block.ijk.min(axis=0), block.ijk.max(axis=0)
    near = ((block.ijk - lo < np.ceil(m)) | (hi - block.ijk < np.ceil(m))).any(axis=1)
    assert np.array_equal(a.ghost_completed, near) and a.nominal_weights.all()
    u = np.sin(0.37 * np.arange(block.n_dofs)) + 0.2 * np.cos(0.05 * np.arange(block.n_dofs))
    W = block.energy_density(u)
    assert np.sum(W * block.volume) == pytest.approx(u @ (K @ u) / 2, rel=1e-12)
    assert np.all(W >= -1e-12 * np.abs(W).max())
    np.testing.assert_allclose(block.operator().apply(u), K @ u, rtol=0, atol=1e-12 * np.abs(K @ u).max())
    np.testing.assert_allclose(block.operator().diagonal(), K.diagonal(), rtol=0, atol=1e-13 * np.abs(K.data).max())


@pytest.mark.parametrize("nu,m", [(0.33, 3.015), (0.1, 2.0)])
def test_ghost_surface_is_the_bulk_for_quadratic_fields(nu: float, m: float) -> None:
    """Every particle of a ghost-completed block has the dilatation and the energy density it has as
    an interior particle of a larger block (the same grid padded by a horizon on every side) under
    the same quadratic field, to round-off, edges and corners included: the fit is exact for
    quadratic fields, so the ghost bonds see what real bonds would. Hence theta and W are exact for
    homogeneous strains everywhere; the position-aware weights (the default) are not at the edges,
    and in a quadratic field the surface particles differ from the bulk by tens of per cent.
    """
    dx, n = 0.5, np.array((7, 6, 5))
    block = lps_block(nu, m, n=tuple(n), dx=dx, surface="ghost")
    pad = int(np.ceil(m))
    lo = np.array([0.3, -1.0, 2.0]) - pad * dx
    big = PDBlock(PDZone(Box(tuple(lo), tuple(lo + (n + 2 * pad) * dx)), dx=dx, E=E, m=m,
                         material={"model": "lps", "nu": nu}))
    inner = np.all((big.ijk >= pad) & (big.ijk < n + pad), axis=1)
    np.testing.assert_allclose(big.x[inner], block.x, atol=1e-12)
    u, ub = _quadratic_field(block.x, centre=block.x.mean(axis=0)), _quadratic_field(big.x, centre=block.x.mean(axis=0))
    W, Wb = block.energy_density(u), big.energy_density(ub)[inner]
    th, thb = block.assembly.dilatation(u), big.assembly.dilatation(ub)[inner]
    np.testing.assert_allclose(W, Wb, rtol=1e-9, atol=1e-12 * Wb.max())
    np.testing.assert_allclose(th, thb, rtol=0, atol=1e-10 * np.abs(thb).max())
    Wp = lps_block(nu, m, n=tuple(n), dx=dx).energy_density(u)  # position-aware
    assert np.abs(Wp / Wb - 1).max() > 0.1
    g = np.random.default_rng(4).standard_normal((3, 3)) * 1e-3  # homogeneous: the bulk's value everywhere
    W = block.energy_density((block.x @ g.T).reshape(-1))
    np.testing.assert_allclose(W, W[0], rtol=1e-9)
    np.testing.assert_allclose(block.assembly.dilatation((block.x @ g.T).reshape(-1)), np.trace(g), rtol=1e-9)


def test_ghost_surface_stiffness_without_the_tied_layer() -> None:
    """The layer tie on a ghost-completed block: both modes symmetric PSD with the rigid modes in the
    null space, "families" exactly the free particles' energy (their ghost rows kept, the tied ones'
    dropped).
    """
    block = lps_block(0.33, 3.015, n=(5, 9, 5), surface="ghost")
    x, a = block.x, block.assembly
    tied = np.flatnonzero(x[:, 1] < x[:, 1].min() + 1.2)
    free = np.ones(block.n_particles, dtype=bool)
    free[tied] = False
    R = block.rigid_body_modes()
    u = np.sin(0.37 * np.arange(block.n_dofs)) + 0.2 * np.cos(0.05 * np.arange(block.n_dofs))
    for mode in ("bonds", "families"):
        Kt = a.stiffness_without(tied, mode)
        scale = np.abs(Kt.data).max()
        assert abs(Kt - Kt.T).max() <= 1e-14 * scale
        assert np.abs(Kt @ R.T).max() <= 1e-13 * scale * np.abs(x).max()
        ev = np.linalg.eigvalsh(Kt.toarray())
        assert ev[0] >= -1e-12 * ev[-1]
    W = block.energy_density(u)
    assert u @ (a.stiffness_without(tied, "families") @ u) / 2 == pytest.approx(np.sum((W * block.volume)[free]),
                                                                                rel=1e-12)


def test_ghost_surface_with_a_crack() -> None:
    """A cut bond is a ghost bond too (the crack face is a free face): a crack through the whole block
    leaves two free bodies, 12 zero eigenvalues and nothing coupled across it; a crack through part
    of it keeps 6, and a homogeneous strain stays exact at every particle, the crack faces included.
    A bond-based surface correction on top is refused.
    """
    from dolfinx_pdcuf.peridynamics import PlanarCrack

    lo, n, dx = np.array([0.3, -1.0, 2.0]), np.array((7, 6, 5)), 0.5
    hi = lo + n * dx
    xc = lo[0] + 3 * dx  # between two particle planes
    for z_top, zero_modes in ((hi[2] + 1.0, 12), (lo[2] + 3 * dx, 6)):
        crack = PlanarCrack([(xc, lo[1] - 1, lo[2] - 1), (xc, hi[1] + 1, lo[2] - 1), (xc, hi[1] + 1, z_top),
                             (xc, lo[1] - 1, z_top)])
        block = PDBlock(PDZone(Box(tuple(lo), tuple(hi)), dx=dx, E=E, m=3.015, cracks=(crack,),
                               material={"model": "lps", "nu": 0.3, "surface": "ghost"}))
        K = block.stiffness_scipy()
        assert abs(K - K.T).max() <= 1e-14 * np.abs(K.data).max()
        ev = np.linalg.eigvalsh(K.toarray())
        assert np.all(np.abs(ev[:zero_modes]) <= 1e-11 * ev[-1]) and ev[zero_modes] > 1e-7 * ev[-1]
        assert block.assembly.ghost_completed.all()
        if zero_modes == 12:
            left = block.x[:, 0] < xc
            assert np.abs(K.toarray()[np.repeat(left, 3)][:, np.repeat(~left, 3)]).max() == 0.0
        g = np.random.default_rng(4).standard_normal((3, 3)) * 1e-3
        W = block.energy_density((block.x @ g.T).reshape(-1))
        np.testing.assert_allclose(W, W[0], rtol=1e-9)
    with pytest.raises(InputError, match="surface_correction = 'volume'"):
        lps_block(0.3, 3.015, zone_surface="volume", surface="ghost")


# --------------------------------------------------------------------------- broken bonds (crack growth)
def _broken(block: PDBlock, seed: int = 5) -> np.ndarray:
    """A symmetric mask of about 15 % of the block's bonds, both ends marked."""
    nb = block.neighbours
    rnd = np.random.default_rng(seed).random(nb.table.shape) < 0.15
    i, k = np.nonzero(rnd & nb.bond_mask)
    cut = np.zeros(nb.table.shape, dtype=bool)
    cut[i, k] = True
    cut[nb.table[i, k], nb.n_offsets - 1 - k] = True  # the other end (offset -o)
    return cut


@pytest.mark.parametrize("surface", ["position-aware", "ghost"])
def test_broken_bonds_keep_the_families(surface: str) -> None:
    """Broken bonds (``with_neighbours(keep_families=True)``, what bond breaking does) drop out of the
    sums; the weights and weighted volumes stay the families'. At nu = 1/4 without calibration (a pair
    model, kd = 0) K is then exactly the intact K less the broken bonds' own springs, the intact pair
    stiffnesses unchanged; re-weighting (the default, a pre-existing crack) changes the survivors'. At
    nu = 0.3 the dilatation of a field is the intact one less the broken bonds' terms. A second break
    keeps the first families; a table with a bond the families lack is refused.
    """
    zone_kw = {"calibration": "none"} if surface == "position-aware" else {}
    block = lps_block(0.25, 3.015, surface=surface, **zone_kw)
    cut = _broken(block)
    nb = block.neighbours.without_bonds(cut)
    kept = block.with_neighbours(nb, keep_families=True)
    np.testing.assert_array_equal(kept.assembly.weighted_volume, block.assembly.weighted_volume)
    assert_symmetric_with_rigid_null_space(kept)
    if surface == "position-aware":
        i0, j0, k0 = block.assembly.pair_springs()
        i1, j1, k1 = kept.assembly.pair_springs()
        old = dict(zip(zip(i0.tolist(), j0.tolist()), k0))
        np.testing.assert_allclose(k1, [old[b] for b in zip(i1.tolist(), j1.tolist())], rtol=1e-13)
        gone = ~np.isin(i0 * block.n_particles + j0, i1 * block.n_particles + j1)
        assert gone.sum() == cut.sum() // 2
        n = (block.x[j0[gone]] - block.x[i0[gone]])
        n /= np.linalg.norm(n, axis=1)[:, None]
        dK = np.zeros((3 * block.n_particles, 3 * block.n_particles))
        for a, b, kk, nn in zip(i0[gone], j0[gone], k0[gone], n):
            blk = kk * np.outer(nn, nn)
            for p_, q_, sgn in ((a, a, 1), (b, b, 1), (a, b, -1), (b, a, -1)):
                dK[3 * p_: 3 * p_ + 3, 3 * q_: 3 * q_ + 3] += sgn * blk
        K0, K1 = block.stiffness_scipy().toarray(), kept.stiffness_scipy().toarray()
        assert np.abs(K1 - (K0 - dK)).max() <= 1e-12 * np.abs(K0).max()
        refit = block.with_neighbours(nb)  # a pre-existing crack: the survivors re-weighted
        _, _, k2 = refit.assembly.pair_springs()
        assert np.abs(k2 - k1).max() > 1e-2 * k1.max()
    # the dilatation at nu = 0.3: the intact one less the broken bonds' share, the same m_i
    b3 = lps_block(0.3, 3.015, surface=surface)
    cut3 = _broken(b3)
    k3 = b3.with_neighbours(b3.neighbours.without_bonds(cut3), keep_families=True)
    np.testing.assert_array_equal(k3.assembly.weighted_volume, b3.assembly.weighted_volume)
    if surface == "position-aware":
        eye = np.eye(3 * b3.n_particles)
        D0 = np.column_stack([b3.assembly.dilatation(c) for c in eye])  # (N, 3N): theta = D u
        D1 = np.column_stack([k3.assembly.dilatation(c) for c in eye])
        blocks = lambda D: D.reshape(b3.n_particles, b3.n_particles, 3)  # noqa: E731  [i, j, :]
        ii, kk = np.nonzero(cut3)
        jj = b3.neighbours.table[ii, kk]
        dD = blocks(D0 - D1)
        np.testing.assert_allclose(dD[ii, jj], blocks(D0)[ii, jj], rtol=1e-12)  # the broken bonds' terms
        dD[ii, jj] = 0.0
        off = ~np.eye(b3.n_particles, dtype=bool)
        assert np.abs(dD[off]).max() <= 1e-13 * np.abs(D0).max()  # every other bond's term unchanged
    # a second break keeps the first families; a table with more bonds than the families is refused
    again = _broken(k3, 7) & k3.neighbours.bond_mask
    twice = k3.with_neighbours(k3.neighbours.without_bonds(again), keep_families=True)
    assert twice.families is b3.neighbours
    np.testing.assert_array_equal(twice.assembly.weighted_volume, b3.assembly.weighted_volume)
    precut = b3.with_neighbours(b3.neighbours.without_bonds(cut3))  # a pre-existing crack: its own families
    assert precut.families is None
    with pytest.raises(InputError, match="bonds its families do not"):
        precut.with_neighbours(b3.neighbours, keep_families=True)
