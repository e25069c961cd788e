"""K^PD: structure, null space, patch tests, energy densities, PETSc and matrix-free views.

Sources: docs/method/peridynamics.md (linearised PMB, K_ii = -sum_j K_ij); continuum linear
elasticity with nu = 1/4 (lambda = mu = 0.4 E): isotropic stretch energy 9/2 K s^2 = 3 E s^2,
uniaxial strain energy (lambda + 2 mu) eps^2 / 2 = 0.6 E eps^2, div sigma of u_x = a x^2 is
(lambda + 2 mu) 2 a and of u_x = a y^2 is mu 2 a.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import scipy.sparse as sp
from mpi4py import MPI
from scipy.spatial import cKDTree

import dolfinx_pdcuf  # noqa: F401  (MPI before PETSc)
import dolfinx_pdcuf.peridynamics.stiffness as stiffness
from dolfinx_pdcuf.errors import InputError
from dolfinx_pdcuf.linalg import stack_rows
from dolfinx_pdcuf.peridynamics import (
    Box,
    BoxUnion,
    PDBlock,
    PDZone,
    partial_volume_factor,
)
from dolfinx_pdcuf.peridynamics.stiffness import assemble_bsr, assemble_csr_rows, remove_bonds_among

E = 5.0


def small_block(m: float, rule: str = "none", surface: str = "none", bulk: str = "none",
                iso: bool = False, n: tuple[int, int, int] = (9, 8, 7), dx: float = 0.5) -> PDBlock:
    lo = np.array([0.3, -1.0, 2.0])
    return PDBlock(PDZone(Box(tuple(lo), tuple(lo + np.array(n) * dx)), dx=dx, E=E, m=m, partial_volume=rule,
                          surface_correction=surface, bulk_correction=bulk, isotropic_calibration=iso))


def interior(block: PDBlock, depth: float) -> np.ndarray:
    lo, hi = block.bounds()
    d = np.minimum(block.x - lo, hi - block.x).min(axis=1)
    idx = np.flatnonzero(d > depth)
    assert idx.size > 0
    return idx


CASES = list(itertools.product([2, 3, 3.015], ["none", "linear"], ["none", "volume", "energy"]))


@pytest.mark.parametrize("m,rule,surface", CASES)
def test_symmetry_and_rigid_body_modes(m: float, rule: str, surface: str) -> None:
    block = small_block(m, rule, surface, n=(7, 6, 5))
    K = block.stiffness_scipy()
    scale = np.abs(K.data).max()
    assert abs(K - K.T).max() <= 1e-14 * scale  # symmetric to round-off
    R = block.rigid_body_modes()
    # K R = 0: translations exactly (diagonal = -sum of rows), rotations to round-off.
    assert np.abs(K @ R[:3].T).max() <= 1e-13 * scale
    assert np.abs(K @ R.T).max() <= 1e-13 * scale * np.abs(block.x).max()
    # exactly 6 zero eigenvalues: the 7th is well away from zero
    ev = np.linalg.eigvalsh(K.toarray())
    assert np.all(np.abs(ev[:6]) < 1e-10 * ev[-1]) and ev[6] > 1e-6 * ev[-1]


@pytest.mark.parametrize("m,rule,surface", CASES[:6])
def test_stencil_assembly_equals_kdtree_reference(m: float, rule: str, surface: str) -> None:
    """Block-CSR from the grid stencil equals a brute-force k-d tree + COO assembly.

    L-shaped union of boxes (the mask path). The reference implements the bond sum of
    docs/method/peridynamics.md directly from coordinates; agreement to 1e-13 relative.
    """
    dx = 0.25
    region = BoxUnion((Box((0, 0, 0), (2.5, 1.0, 1.5)), Box((0, 0, 0), (1.0, 2.5, 1.5))))
    block = PDBlock(PDZone(region, dx=dx, E=E, m=m, partial_volume=rule))
    x = block.x
    pairs = cKDTree(x).query_pairs(m * dx * (1 + 1e-9), output_type="ndarray")
    xi = x[pairs[:, 1]] - x[pairs[:, 0]]
    r = np.linalg.norm(xi, axis=1)
    beta = partial_volume_factor(r / dx, m, rule)
    c = 12 * E / (np.pi * (m * dx) ** 4)
    k = c * beta * dx**6 / r**3
    blocks = k[:, None, None] * xi[:, :, None] * xi[:, None, :]
    n = block.n_particles
    ii, jj = pairs[:, 0], pairs[:, 1]
    rows, cols, vals = [], [], []
    for a in range(3):  # loop over the 3x3 block entries, not over bonds
        for b in range(3):
            v = blocks[:, a, b]
            rows += [3 * ii + a, 3 * jj + a, 3 * ii + a, 3 * jj + a]
            cols += [3 * jj + b, 3 * ii + b, 3 * ii + b, 3 * jj + b]
            vals += [-v, -v, v, v]
    ref = sp.coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                        shape=(3 * n, 3 * n)).tocsr()
    K = block.stiffness_scipy().tocsr()
    assert block.n_bonds == pairs.shape[0]
    assert abs(K - ref).max() <= 1e-13 * np.abs(ref.data).max()


@pytest.mark.parametrize("m", [2, 3, 3.015])
@pytest.mark.parametrize("rule", ["none", "linear"])
@pytest.mark.parametrize("surface", ["none", "volume", "energy"])
def test_linear_patch(m: float, rule: str, surface: str) -> None:
    """A linear displacement field gives zero force on bulk particles (to round-off).

    Bulk: all neighbours present and, with a surface correction, all their bond factors 1,
    i.e. farther than delta (2 delta with a correction) from the surface.
    """
    block = small_block(m, rule, surface, n=(16, 15, 14))
    A = np.random.default_rng(2).standard_normal((3, 3))
    u = (block.x @ A.T + [1.0, -2.0, 0.5]).reshape(-1)
    f = (block.stiffness_scipy() @ u).reshape(-1, 3)
    depth = (2.0 if surface != "none" else 1.0) * block.delta
    scale = np.abs(block.stiffness_scipy().data).max() * np.abs(u).max()
    assert np.abs(f[interior(block, depth)]).max() < 1e-12 * scale


@pytest.mark.parametrize("m", [2, 3, 4])
@pytest.mark.parametrize("rule", ["none", "linear"])
@pytest.mark.parametrize("corr", ["uniaxial_strain", "isotropic"])
def test_quadratic_patch(m: int, rule: str, corr: str) -> None:
    """u_x = a x^2 gives the body force (lambda + 2 mu) 2 a in the bulk; u_x = a y^2 gives mu 2 a.

    With the uniaxial-strain modulus correction C11 = lambda + 2 mu exactly, so the first
    holds to round-off; the second needs C44 = mu, which only the isotropic calibration gives
    (with the cubic lattice C44 = C12 != mu, checked against the lattice value instead).
    (K u)_i = -V_i L_i, L the PD internal force density.
    """
    block = small_block(m, rule, bulk=corr if corr != "isotropic" else "none", iso=corr == "isotropic",
                        n=(2 * m + 3,) * 3, dx=1.0)
    lam = mu = 0.4 * E
    idx = interior(block, block.delta)
    K = block.stiffness_scipy()
    a = 0.37
    for axis, modulus in ((0, lam + 2 * mu), (1, mu if corr == "isotropic" else block.lattice.C44)):
        u = np.zeros((block.n_particles, 3))
        u[:, 0] = a * block.x[:, axis] ** 2
        L = -(K @ u.reshape(-1)).reshape(-1, 3) / block.volume[:, None]
        assert np.allclose(L[idx, 0], 2 * a * modulus, rtol=1e-10, atol=0)
        assert np.abs(L[idx, 1:]).max() < 1e-10 * 2 * a * modulus


@pytest.mark.parametrize("m", [2, 3, 4])
@pytest.mark.parametrize("rule", ["none", "linear"])
def test_energy_densities(m: int, rule: str) -> None:
    """Isotropic stretch 3 E s^2 and uniaxial strain 0.6 E eps^2 at a bulk particle.

    With the isotropic calibration both are exact (1e-12). With the scalar corrections only
    the one each is built for is exact; the other is off by the lattice anisotropy, which is
    stated here as measured: the bare lattice error, and its size for m = 2, 3, 4.
    """
    s = 1e-3
    for corr, iso in (("none", True), ("bulk_modulus", False), ("uniaxial_strain", False)):
        block = small_block(m, rule, bulk=corr, iso=iso, n=(2 * m + 3,) * 3, dx=1.0)
        i = interior(block, block.delta)
        W_iso = block.energy_density((s * block.x).reshape(-1))[i]
        u = np.zeros((block.n_particles, 3))
        u[:, 0] = s * block.x[:, 0]
        W_uni = block.energy_density(u.reshape(-1))[i]
        if iso or corr == "bulk_modulus":
            assert np.allclose(W_iso, 3 * E * s**2, rtol=1e-12)
        if iso or corr == "uniaxial_strain":
            assert np.allclose(W_uni, 0.6 * E * s**2, rtol=1e-12)
        # always: the energy equals the lattice prediction
        assert np.allclose(W_iso, 4.5 * block.lattice.K * s**2, rtol=1e-12)
        assert np.allclose(W_uni, 0.5 * block.lattice.C11 * s**2, rtol=1e-12)


@pytest.mark.parametrize("surface", ["none", "volume", "energy"])
@pytest.mark.parametrize("kind", ["aij", "baij"])
def test_petsc_matrix_equals_scipy(surface: str, kind: str) -> None:
    block = small_block(3, "linear", surface)
    K = block.stiffness_scipy()
    A = block.stiffness_petsc(MPI.COMM_SELF, kind=kind, petsc_options_prefix="t_K_")
    assert A.getBlockSize() == 3 and A.getOptionsPrefix() == "t_K_"
    u = np.random.default_rng(3).standard_normal(block.n_dofs)
    x, y = A.createVecs()
    x.array[:] = u
    A.mult(x, y)
    ref = K @ u
    assert np.abs(y.array - ref).max() <= 1e-13 * np.abs(ref).max()
    A.destroy()


@pytest.mark.parametrize("surface,path", [("none", "fft"), ("none", "gather"), ("volume", "fft"),
                                          ("volume", "gather"), ("energy", "gather")])
@pytest.mark.parametrize("rule", ["none", "linear"])
def test_matrix_free_operator_equals_spmv(surface: str, path: str, rule: str) -> None:
    """The shell Mat (no stored matrix) applies the same K^PD as the assembled one (1e-13)."""
    region = BoxUnion((Box((0, 0, 0), (3.0, 1.5, 2.0)), Box((0, 0, 0), (1.0, 3.0, 2.0))))
    block = PDBlock(PDZone(region, dx=0.25, E=E, m=3.015, partial_volume=rule, surface_correction=surface,
                           isotropic_calibration=True))
    M = block.shell_operator(petsc_options_prefix="t_S_", path=path)
    u = np.random.default_rng(4).standard_normal(block.n_dofs)
    x, y = M.createVecs()
    x.array[:] = u
    M.mult(x, y)
    ref = block.stiffness_scipy() @ u
    assert np.abs(y.array - ref).max() <= 1e-13 * np.abs(ref).max()
    d = M.createVecLeft()
    M.getDiagonal(d)
    assert np.allclose(d.array, block.stiffness_scipy().diagonal(), rtol=1e-14)
    M.destroy()


# -- scalar CSR rows straight from the stencil ------------------------------------------------
def l_block(surface: str = "none", m: float = 3.015) -> PDBlock:
    """L-shaped union of boxes: missing neighbours, and j - i varies between the legs."""
    region = BoxUnion((Box((0, 0, 0), (3.0, 1.5, 2.0)), Box((0, 0, 0), (1.25, 3.0, 2.0))))
    return PDBlock(PDZone(region, dx=0.25, E=E, m=m, partial_volume="linear", surface_correction=surface))


def dof_rows(rows: np.ndarray) -> np.ndarray:
    return (3 * rows[:, None] + np.arange(3)).reshape(-1)


def old_path(block: PDBlock, dropped: np.ndarray | None) -> sp.csr_array:
    K = assemble_bsr(block.neighbours, block.blocks, block.zone.surface_correction, block.surface)
    return sp.csr_array(K if dropped is None else remove_bonds_among(K, dropped))


def stored_part(ref: sp.csr_array, rows: np.ndarray | None = None) -> sp.csr_array:
    """``ref`` (all rows, or the rows of the particles ``rows``) without the zeros outside its diagonal 3x3 blocks.

    The structural zeros of the bond blocks (the off-axis entries of axis- and plane-aligned
    bonds), which the stencil assembly does not store; the diagonal blocks are stored whole.
    """
    coo = sp.coo_array(ref)
    own = np.arange(ref.shape[0]) // 3 if rows is None else np.repeat(rows, 3)
    keep = (coo.data != 0.0) | (coo.col // 3 == own[coo.row])
    out = sp.csr_array((coo.data[keep], (coo.row[keep], coo.col[keep])), shape=ref.shape)
    out.sort_indices()
    return out


def assert_same_csr(K: sp.csr_array, ref: sp.csr_array) -> None:
    """Same shape and stored pattern (no extra zeros), values to 1e-14 relative."""
    assert K.shape == ref.shape
    assert K.data.dtype == np.float64 and K.indices.dtype == np.int32 and K.indptr.dtype == np.int32
    assert np.array_equal(K.indptr, ref.indptr) and np.array_equal(K.indices, ref.indices)
    assert np.abs(K.data - ref.data).max() <= 1e-14 * np.abs(ref.data).max()


@pytest.mark.parametrize("surface", ["none", "volume", "energy"])
@pytest.mark.parametrize("subset", ["all", "random", "upper half"])
@pytest.mark.parametrize("drop", [False, True])
def test_csr_rows_equal_bsr_path(surface: str, subset: str, drop: bool, monkeypatch: pytest.MonkeyPatch) -> None:
    """assemble_csr_rows = csr(remove_bonds_among(assemble_bsr)) restricted to the rows, in small chunks."""
    monkeypatch.setattr(stiffness, "_CSR_ENTRIES", 20 * 9 * 123)  # ~20 particle rows per chunk
    block = l_block(surface)
    n = block.n_particles
    dropped = np.flatnonzero(block.x[:, 1] < 1.0) if drop else None  # a slab across both legs
    rows = {"all": None, "random": np.sort(np.random.default_rng(5).choice(n, n // 3, replace=False)),
            "upper half": np.arange(n // 2, n)}[subset]
    ref = old_path(block, dropped)
    ref = stored_part(ref if rows is None else ref[dof_rows(rows)], rows)
    K = assemble_csr_rows(block.neighbours, block.blocks, rows, surface, block.surface, dropped)
    assert_same_csr(K, ref)
    inner = np.ones(K.nnz - 1, dtype=bool)  # consecutive entries of one row
    inner[K.indptr[1:-1] - 1] = False
    assert K.has_sorted_indices and np.all(np.diff(K.indices)[inner] > 0)  # strictly increasing columns


@pytest.mark.parametrize("surface", ["none", "energy"])
def test_stencil_rows_written_into_a_stacked_matrix(surface: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """StencilRows written by stack_rows into a larger matrix, columns shifted, beside a copied part and
    a second stencil part = the parts assembled alone and stacked by scipy (values bit for bit).
    """
    monkeypatch.setattr(stiffness, "_CSR_ENTRIES", 20 * 9 * 123)  # several chunks per part
    block = l_block(surface)
    n = block.n_particles
    dropped = np.flatnonzero(block.x[:, 1] < 1.0)
    rows = np.sort(np.random.default_rng(7).choice(n, n // 2, replace=False))
    args = (block.neighbours, block.blocks)
    a = assemble_csr_rows(*args, rows, surface, block.surface, dropped)
    b = assemble_csr_rows(*args, None, surface, block.surface)
    other = sp.random_array((5, 40), density=0.3, format="csr", rng=np.random.default_rng(1))
    plan_a = stiffness.StencilRows(*args, rows, surface, block.surface, dropped)
    plan_b = stiffness.StencilRows(*args, None, surface, block.surface)
    assert (plan_a.nnz, plan_a.shape, plan_b.nnz) == (a.nnz, a.shape, b.nnz)
    offsets = [7, 3 * n + 7 + 11, 0]
    n_cols = 2 * 3 * n + 7 + 11
    ref = sp.csr_array(sp.vstack([
        sp.hstack([sp.csr_array((a.shape[0], 7)), a, sp.csr_array((a.shape[0], n_cols - 7 - a.shape[1]))]),
        sp.hstack([sp.csr_array((b.shape[0], offsets[1])), b]),
        sp.hstack([other, sp.csr_array((5, n_cols - 40))])], format="csr"))
    ref.sort_indices()
    got = stack_rows([(plan_a, offsets[0]), (plan_b, offsets[1]), (other, offsets[2])], n_cols)
    assert got.indices.dtype == np.int32 and got.has_canonical_format
    assert np.array_equal(got.indptr, ref.indptr) and np.array_equal(got.indices, ref.indices)
    assert np.array_equal(got.data, ref.data)
    with pytest.raises(InputError, match="entries needed"):
        plan_a.fill(np.empty(plan_a.nnz - 1), np.empty(plan_a.nnz - 1, dtype=np.int32))


@pytest.mark.parametrize("surface", ["none", "energy"])
def test_stencil_rows_filled_in_pieces_are_the_whole(surface: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """fill(particles=(first, last)) writes those particles' rows alone (entries from 0, the row pointer of
    piece_indptr): the pieces side by side are the whole fill, bit for bit, the template rows and the
    others (surface factors); a range outside the rows or arrays of the wrong size are refused.
    """
    monkeypatch.setattr(stiffness, "_CSR_ENTRIES", 20 * 9 * 123)  # several chunks of the non-template path
    block = l_block(surface)
    n = block.n_particles
    rows = np.sort(np.random.default_rng(3).choice(n, 2 * n // 3, replace=False))
    plan = stiffness.StencilRows(block.neighbours, block.blocks, rows, surface, block.surface,
                                 np.flatnonzero(block.x[:, 1] < 1.0))
    whole = plan.matrix()
    unit = plan.piece_unit
    assert (unit == 1) == (surface == "none")  # templates serve every row without surface factors
    cut = [0, unit, 3 * unit, rows.size] if unit > 1 else [0, 1, 17, 60, rows.size]
    for a, b in zip(cut[:-1], cut[1:]):
        m = plan.entries(a, b)
        data, indices = np.empty(m), np.empty(m, dtype=np.int32)
        plan.fill(data, indices, particles=(a, b))
        ptr = plan.piece_indptr(a, b)
        part = sp.csr_array(whole[3 * a: 3 * b])
        assert np.array_equal(ptr, part.indptr) and np.array_equal(indices, part.indices)
        assert np.array_equal(data, part.data)
    assert plan.entries(0, rows.size) == plan.nnz
    with pytest.raises(InputError, match="outside"):
        plan.fill(np.empty(0), np.empty(0, dtype=np.int32), particles=(5, rows.size + 1))
    with pytest.raises(InputError, match="entries needed"):
        plan.fill(np.empty(1), np.empty(1, dtype=np.int32), particles=(0, 2))


@pytest.mark.parametrize("surface", ["none", "volume"])
def test_csr_rows_drop_several_disjoint_sets(surface: str) -> None:
    """Several disjoint dropped sets (one per tie) in one pass = remove_bonds_among once per set; a
    bond between two sets stays. Overlapping sets are refused.
    """
    block = l_block(surface)
    x = block.x
    low, high = np.flatnonzero(x[:, 1] < 0.6), np.flatnonzero(x[:, 1] > 2.4)
    side = np.flatnonzero((x[:, 0] > 2.4) & (x[:, 1] >= 0.6))  # touches `low`: bonds between the two stay
    K = assemble_bsr(block.neighbours, block.blocks, surface, block.surface)
    for p in (low, high, side):
        K = remove_bonds_among(K, p)
    ref = sp.csr_array(K)
    rows = np.arange(block.n_particles // 3, block.n_particles)
    assert_same_csr(assemble_csr_rows(block.neighbours, block.blocks, None, surface, block.surface,
                                      dropped=[low, high, side]), stored_part(ref))
    assert_same_csr(assemble_csr_rows(block.neighbours, block.blocks, rows, surface, block.surface,
                                      dropped=[low, high, side]), stored_part(ref[dof_rows(rows)], rows))
    both = sp.csr_array(remove_bonds_among(assemble_bsr(block.neighbours, block.blocks, surface, block.surface),
                                           np.concatenate([low, side])))
    assert abs(ref - both).max() > 0  # the bonds between low and side are kept by the per-set removal
    with pytest.raises(InputError, match="overlap"):
        assemble_csr_rows(block.neighbours, block.blocks, dropped=[low, np.concatenate([low[:3], high])])


def test_csr_rows_equal_kdtree_reference_without_tied_bonds() -> None:
    """Against a brute-force k-d tree + COO sum over the bonds, the bonds among the dropped set left out.

    Independent of assemble_bsr and remove_bonds_among: values to 1e-13, the stored entries are
    9 per particle and, per kept bond, twice the nonzero entries of its block (those the offset
    does not zero); translations are in the null space and K is symmetric.
    """
    block = l_block("none", m=3.015)
    x, z = block.x, block.zone
    dropped = np.flatnonzero(x[:, 0] < 0.6)
    pairs = cKDTree(x).query_pairs(z.m * z.dx * (1 + 1e-9), output_type="ndarray")
    mark = np.zeros(block.n_particles, dtype=bool)
    mark[dropped] = True
    pairs = pairs[~(mark[pairs[:, 0]] & mark[pairs[:, 1]])]
    xi = x[pairs[:, 1]] - x[pairs[:, 0]]
    r = np.linalg.norm(xi, axis=1)
    k = 12 * E / (np.pi * (z.m * z.dx) ** 4) * partial_volume_factor(r / z.dx, z.m, "linear") * z.dx**6 / r**3
    blocks = k[:, None, None] * xi[:, :, None] * xi[:, None, :]
    ii, jj = pairs[:, 0], pairs[:, 1]
    a, b = np.divmod(np.arange(9), 3)
    rows = np.concatenate([3 * ii[:, None] + a, 3 * jj[:, None] + a, 3 * ii[:, None] + a, 3 * jj[:, None] + a])
    cols = np.concatenate([3 * jj[:, None] + b, 3 * ii[:, None] + b, 3 * ii[:, None] + b, 3 * jj[:, None] + b])
    vals = np.concatenate([-blocks, -blocks, blocks, blocks]).reshape(-1, 9)
    nd = block.n_dofs
    ref = sp.coo_array((vals.ravel(), (rows.ravel(), cols.ravel())), shape=(nd, nd)).tocsr()
    K = assemble_csr_rows(block.neighbours, block.blocks, dropped=dropped)
    assert K.nnz == 9 * block.n_particles + 2 * np.count_nonzero(blocks)
    assert 0 < np.count_nonzero(blocks == 0.0)  # the axis- and plane-aligned bonds' zeros are not stored
    scale = np.abs(ref.data).max()
    assert abs(K - ref).max() <= 1e-13 * scale
    assert abs(K - K.T).max() <= 1e-14 * scale
    assert np.abs(K @ block.rigid_body_modes()[:3].T).max() <= 1e-13 * scale


def test_csr_rows_template_fallbacks(monkeypatch: pytest.MonkeyPatch) -> None:
    """Rows the row templates cannot serve (pattern cap reached, hash collisions) give the same matrix."""
    block = l_block("none")
    dropped = np.flatnonzero(block.x[:, 2] > 1.4)
    ref = stored_part(old_path(block, dropped))
    monkeypatch.setattr(stiffness, "_CSR_ENTRIES", 30 * 9 * 123)
    monkeypatch.setattr(stiffness, "_PATTERN_CHUNK", 50)

    def fraction_served() -> float:
        """The same matrix as the reference; the fraction of its rows copied from a template."""
        rows = stiffness.StencilRows(block.neighbours, block.blocks, dropped=dropped)
        assert_same_csr(rows.matrix(), ref)
        return float((rows._tid >= 0).mean())

    assert fraction_served() == 1.0  # every row from a template
    monkeypatch.setattr(stiffness, "_MAX_TEMPLATES", 40)
    assert 0.0 < fraction_served() < 1.0  # mixed: templates, then the full-stencil selection
    init = stiffness._RowTemplates.__init__

    def colliding(self, *args):  # noqa: ANN001, ANN202
        init(self, *args)
        self.mult = np.zeros_like(self.mult)  # every pattern gets the same key

    monkeypatch.setattr(stiffness, "_MAX_TEMPLATES", 1024)
    monkeypatch.setattr(stiffness._RowTemplates, "__init__", colliding)
    assert 0.0 < fraction_served() < 0.5  # only the rows of the first pattern met pass the full comparison
    monkeypatch.setattr(stiffness, "_MAX_TEMPLATES", 0)
    assert fraction_served() == 0.0


def test_csr_rows_input_errors(monkeypatch: pytest.MonkeyPatch) -> None:
    block = small_block(2, n=(4, 4, 4))
    nb, B = block.neighbours, block.blocks
    with pytest.raises(InputError, match="strictly increasing"):
        assemble_csr_rows(nb, B, rows=[3, 1])
    with pytest.raises(InputError, match="strictly increasing"):
        assemble_csr_rows(nb, B, rows=[1, 1])
    with pytest.raises(InputError, match="outside"):
        assemble_csr_rows(nb, B, rows=[0, block.n_particles])
    with pytest.raises(InputError, match="integer"):
        assemble_csr_rows(nb, B, rows=[0.0, 1.0])
    with pytest.raises(InputError, match="dropped"):
        assemble_csr_rows(nb, B, dropped=[-1, 2])
    with pytest.raises(InputError, match="blocks of shape"):
        assemble_csr_rows(nb, B[:-1])
    with pytest.raises(InputError, match="surface_method"):
        assemble_csr_rows(nb, B, surface_method="Volume")
    K = assemble_csr_rows(nb, B, rows=np.zeros(0, dtype=np.int64))
    assert K.shape == (0, block.n_dofs) and K.nnz == 0
    monkeypatch.setattr(stiffness, "_INDEX_MAX", 9 * 10 * nb.n_offsets)  # columns fit, nonzeros do not
    with pytest.raises(InputError, match="nonzeros exceed the int32"):
        assemble_csr_rows(nb, B)
    assert assemble_csr_rows(nb, B, rows=np.arange(5)).shape == (15, block.n_dofs)  # fewer rows fit
    monkeypatch.setattr(stiffness, "_INDEX_MAX", 3 * block.n_particles - 1)
    with pytest.raises(InputError, match="columns exceed the int32"):
        assemble_csr_rows(nb, B, rows=np.arange(1))
