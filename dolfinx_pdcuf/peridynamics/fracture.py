"""Bond failure: the critical stretch, bond stretches, breaking bonds on a PD block, damage.

Brittle bond failure of the prototype microelastic brittle (PMB) model (Silling & Askari,
Comput. Struct. 83 (2005) 1526-1535): a bond breaks, for good, once its stretch exceeds the
critical stretch s0. With the linearised kinematics of the package the stretch of the bond
``xi = x_j - x_i`` is

    s_ij = (|xi + eta| - |xi|) / |xi|  ~  xi . (u_j - u_i) / |xi|^2,   eta = u_j - u_i,

and s0 follows from the fracture energy G_c: the work to break every bond across a unit
area of a plane crack equals G_c (Silling & Askari 2005, eq. 26; Ha & Bobaru, Int. J.
Fract. 162 (2010) 229-244), which for the bond-based micro-modulus ``c = 18 K / (pi delta^4)``
in 3D gives

    s0 = sqrt(5 G_c / (9 K delta)),   K = E / (3 (1 - 2 nu))  (bulk modulus; nu = 1/4: K = 2E/3).

For an ordinary state-based solid Madenci & Oterkus (Peridynamic Theory and Its
Applications, Springer 2014, section 6.3) give, 3D,

    s0 = sqrt(G_c / ((3 mu + (3/4)^4 (K - 5 mu / 3)) delta)),

which is the bond-based value at nu = 1/4 (K = 5 mu / 3); :func:`critical_stretch` takes
this form for any material that is not bond-based (its Poisson ratio from the material).

A broken bond is removed from the neighbour table (:meth:`.bonds.Neighbours.without_bonds`,
both ends), so the stiffness K^PD, the operators and the bond counts of the block built
from the new table (:func:`with_neighbours`) see the cut lattice. The surface-correction
factors stay those of the intact zone (the usual choice: they describe the body's free
surfaces, not the crack; Madenci & Oterkus 2014, section 4.2), the lattice constants of
the bulk too. Likewise a state-based (LPS) block keeps the weights and weighted volumes of
the families it had before the bonds broke: the broken bond drops out of the dilatation and
the pair sums, as in Peridigm's damage model. Re-weighting the cut families instead, as for a
pre-existing crack, hands a broken bond's stiffness on to its neighbours and makes the crack
jump a horizon at a time (the double cantilever beam at m = 3, dx = 0.5: 1.48 G_c dissipated,
against 1.33 with the families kept).

Damage is that of :func:`.cracks.damage` (the share of a particle's bonds lost against a
reference table, the uncut lattice or the table when growth started).

Serial.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import numpy.typing as npt

from dolfinx_pdcuf.errors import InputError
from dolfinx_pdcuf.peridynamics.block import PDBlock
from dolfinx_pdcuf.peridynamics.bonds import Neighbours
from dolfinx_pdcuf.peridynamics.material import BondBased, PDMaterial

__all__ = [
    "BondBreak",
    "break_bonds",
    "bond_stretch",
    "calibrated_critical_stretch",
    "critical_stretch",
    "first_failure_factor",
    "plane_fracture_energy",
    "with_neighbours",
    "zone_critical_stretch",
]

_CHUNK = 1 << 14


def _state_based_terms(E: float, nu: float) -> tuple[float, float]:
    """Madenci & Oterkus' state-based ``G_c / (delta s0^2)`` split into its pair and dilatation parts.

    ``(3 mu, (3/4)^4 (K - 5 mu / 3))``, ``mu = E / (2 (1 + nu))``, ``K = E / (3 (1 - 2 nu))``; the
    second is 0 at nu = 1/4.
    """
    K = E / (3.0 * (1.0 - 2.0 * nu))
    mu = E / (2.0 * (1.0 + nu))
    return 3.0 * mu, 0.75**4 * (K - 5.0 * mu / 3.0)


def critical_stretch(G_c: float, E: float, delta: float, nu: float = 0.25, state_based: bool = False) -> float:
    """Critical stretch s0 from the fracture energy (3D).

    Bond-based (Silling & Askari 2005; Ha & Bobaru 2010): ``s0 = sqrt(5 G_c / (9 K delta))``,
    ``K = E / (3 (1 - 2 nu))``. Ordinary state-based (Madenci & Oterkus 2014, section 6.3):
    ``s0 = sqrt(G_c / ((3 mu + (3/4)^4 (K - 5 mu / 3)) delta))``, ``mu = E / (2 (1 + nu))``;
    both agree at nu = 1/4.

    Args:
        G_c: Fracture energy (energy / area, N/mm in the scene units).
        E: Young's modulus.
        delta: Horizon.
        nu: Poisson ratio (bond-based PD: 1/4, the only value it has).
        state_based: Use the state-based form.

    Returns:
        s0 (dimensionless).

    Raises:
        InputError: If G_c, E or delta is not a finite positive number, nu is outside
            (-1, 1/2), or a bond-based s0 is asked for nu != 1/4.
    """
    for name, v in (("G_c", G_c), ("E", E), ("delta", delta)):
        if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) or not (
                np.isfinite(v) and v > 0):
            raise InputError(f"critical_stretch: {name} = {v!r}; expected a finite positive number.")
    if not (-1.0 < nu < 0.5):
        raise InputError(f"critical_stretch: nu = {nu!r}; expected -1 < nu < 1/2.")
    if not state_based:
        if abs(nu - 0.25) > 1e-12:
            raise InputError(f"critical_stretch: nu = {nu!r} for a bond-based solid, whose Poisson ratio is 1/4; "
                             "pass nu=0.25 or state_based=True.")
        K = E / (3.0 * (1.0 - 2.0 * nu))
        return float(np.sqrt(5.0 * G_c / (9.0 * K * delta)))
    pair, dilatation = _state_based_terms(E, nu)
    return float(np.sqrt(G_c / ((pair + dilatation) * delta)))


def zone_critical_stretch(block: PDBlock, G_c: float) -> float:
    """The critical stretch of a block's material from its fracture energy (:func:`critical_stretch`).

    Bond-based materials get the bond-based s0 with the zone's E and horizon; any other material
    the state-based form with its own Poisson ratio.
    """
    mat: PDMaterial = block.material
    return critical_stretch(G_c, float(block.zone.E), block.delta, float(mat.poisson_ratio),
                            state_based=not isinstance(mat, BondBased))


def plane_fracture_energy(block: PDBlock, s0: float, axis: int, value: float) -> float:
    """Energy per unit area to break, at stretch s0, every bond of a block crossing a grid plane.

    ``G(s0) = sum_{ij crossing} k_ij (s0 |xi_ij|)^2 / 2 / A``: each bond is a spring of axial
    stiffness ``k_ij = trace(-K_ij)`` (the off-diagonal 3x3 block of K^PD, surface factors
    included), stretched by ``s0 |xi|`` when it fails; ``A`` is the plane's area inside the zone,
    the particles of the first layer above the plane times dx^2. On the continuum this is the
    G_c of :func:`critical_stretch`; on the discrete lattice it differs (bulk lattice, m = 3, no
    partial volumes: 1.148 G_c), and near free surfaces the surface correction adds to it.

    State-based (LPS) blocks: the springs are the pair part's
    (:meth:`.lps.LPSAssembly.pair_springs`, the surface weights in them), and the dilatation
    part, which is no sum over bonds, adds what it adds in Madenci & Oterkus' continuum value
    relative to the pair part: ``G = G_pair (1 + (3/4)^4 (K - 5 mu / 3) / (3 mu))``, a factor
    of 1 at nu = 1/4, where the LPS is a pair model (with the isotropic calibration, to its
    small kd).

    Args:
        block: A bond-based PD block (its K^PD is a sum of bond springs) or an LPS block.
        s0: Critical stretch.
        axis: Normal of the plane (0, 1, 2).
        value: Its position; no particle may lie on it.

    Returns:
        G(s0) in energy / area.

    Raises:
        InputError: For a material with its own assembly that is not an LPS, a particle on the
            plane, or a plane that no bond crosses.
    """
    springs = getattr(block.assembly, "pair_springs", None)
    if block.assembly is not None and springs is None:
        raise InputError(f"plane_fracture_energy: PD zone {block.zone.name!r} has material {block.material.name!r}, "
                         "whose stiffness is neither a sum of bond springs nor an LPS; use "
                         "critical_stretch(..., state_based=True).")
    xa = block.x[:, int(axis)]
    d = xa - float(value)
    if np.any(np.abs(d) <= 1e-9 * block.dx):
        raise InputError(f"plane_fracture_energy: particles of PD zone {block.zone.name!r} lie on the plane "
                         f"{'xyz'[int(axis)]} = {value:g}; put the plane between two particle layers.")
    factor = 1.0
    if springs is None:
        K = block.stiffness_scipy()
        i = np.repeat(np.arange(block.n_particles), np.diff(K.indptr))
        j = K.indices
        k = -np.trace(K.data, axis1=1, axis2=2)
    else:
        i, j, k = springs()
        pair, dilatation = _state_based_terms(float(block.zone.E), float(block.material.poisson_ratio))
        factor = 1.0 + dilatation / pair
    sel = (d[i] > 0) & (d[j] < 0) if springs is None else (d[i] > 0) != (d[j] > 0)
    if not sel.any():
        raise InputError(f"plane_fracture_energy: no bond of PD zone {block.zone.name!r} crosses the plane "
                         f"{'xyz'[int(axis)]} = {value:g}.")
    xi2 = np.sum((block.x[j[sel]] - block.x[i[sel]]) ** 2, axis=1)
    area = np.count_nonzero((d > 0) & (d <= block.dx * (1 + 1e-9))) * block.dx**2
    return float(0.5 * s0**2 * factor * np.sum(k[sel] * xi2) / area)


def calibrated_critical_stretch(block: PDBlock, G_c: float, axis: int, value: float) -> float:
    """The critical stretch at which breaking the bonds across a grid plane of the block costs G_c.

    ``s0 = s0_c sqrt(G_c / G(s0_c))`` with s0_c from :func:`critical_stretch` and G from
    :func:`plane_fracture_energy` (G is quadratic in s0): the continuum formula corrected for
    the discrete lattice and the surface factors of this block, on the plane a mode-I crack
    follows (e.g. the symmetry plane of a double cantilever beam).
    """
    s0 = zone_critical_stretch(block, G_c)
    return float(s0 * np.sqrt(G_c / plane_fracture_energy(block, s0, axis, value)))


def bond_stretch(block: PDBlock, u: npt.ArrayLike, neighbours: Neighbours | None = None) -> npt.NDArray[np.float64]:
    """Linearised stretch of every bond, ``s_ik = xi_k . (u_j - u_i) / |xi_k|^2``, j = table[i, k].

    Args:
        block: The PD block.
        u: Displacement, interleaved (3N,) or (N, 3).
        neighbours: The table to evaluate (default the block's).

    Returns:
        (N, n_off) stretches; 0 where there is no bond (and on the zero offset).
    """
    nb = block.neighbours if neighbours is None else neighbours
    n = block.n_particles
    u3 = np.asarray(u, dtype=np.float64).reshape(n, 3)
    o = nb.offsets.astype(np.float64)
    n2 = np.einsum("kd,kd->k", o, o)
    n2[nb.zero] = 1.0
    w = o / (n2[:, None] * block.dx)  # xi / |xi|^2 in grid units
    out = np.zeros(nb.shape)
    for s in range(0, n, _CHUNK):  # chunks of rows, vectorised inside
        t = nb.rows(slice(s, s + _CHUNK))
        du = u3[np.maximum(t, 0)] - u3[s: s + _CHUNK, None, :]
        out[s: s + _CHUNK] = np.where(t >= 0, np.einsum("ikd,kd->ik", du, w), 0.0)
    out[:, nb.zero] = 0.0
    return out


def first_failure_factor(block: PDBlock, u: npt.ArrayLike, s0: float) -> float:
    """The load factor at which the first bond reaches s0, ``s0 / max_ij s_ij(u)``.

    Linear elasticity: the stretches of the solution under ``lambda F`` are ``lambda s(u)``,
    so the first failure is at ``lambda = s0 / max s(u)`` exactly (inf if no bond is stretched).
    """
    smax = float(bond_stretch(block, u).max(initial=0.0))
    return float(s0 / smax) if smax > 0 else float("inf")


def with_neighbours(block: PDBlock, neighbours: Neighbours, keep_families: bool = False) -> PDBlock:
    """A copy of the block on another neighbour table of the same particles (e.g. with bonds broken).

    :meth:`.block.PDBlock.with_neighbours`: the stiffness is recomputed from the new table, a
    material with operators of its own (state-based) rebuilds them; the surface factors and
    the bulk lattice constants are those of the original block (module notes). With
    ``keep_families`` a state-based material keeps this block's weights and weighted volumes
    (broken bonds, what :func:`break_bonds` does); without, the new table's missing bonds are a
    crack with free faces (a pre-existing crack).

    Raises:
        InputError: If the table does not belong to the block's particles and stencil.
    """
    return block.with_neighbours(neighbours, keep_families=keep_families)


class BondBreak:
    """The bonds one breaking pass removes and the block it leaves.

    Attributes:
        block: The block without the broken bonds (the input block if none broke).
        cut: (N, n_off) bool, the broken bonds (both ends marked).
        n_broken: Number of (unordered) bonds broken.
        s_max: Largest stretch over s0 among the intact bonds before the pass.
    """

    def __init__(self, block: PDBlock, cut: npt.NDArray[np.bool_], n_broken: int, s_max: float) -> None:
        self.block = block
        self.cut = cut
        self.n_broken = n_broken
        self.s_max = s_max


def break_bonds(block: PDBlock, u: npt.ArrayLike, s0: float, max_bonds: int | None = None,
                keep: Callable[[npt.NDArray[np.bool_]], npt.NDArray[np.bool_]] | None = None,
                rtol: float = 1e-9) -> BondBreak:
    """Break the bonds whose stretch under ``u`` exceeds s0 (tension only).

    Rule: every bond with ``s > s0 (1 - rtol)`` breaks; with ``max_bonds`` only the most
    stretched ``max_bonds`` of them (ties included), the rest waits for the re-solve.

    Args:
        block: The PD block.
        u: Displacement (3N,) or (N, 3).
        s0: Critical stretch.
        max_bonds: At most this many bonds per pass (None: all over s0).
        keep: Optional filter ``keep(candidates) -> candidates`` on the (N, n_off) mask
            (e.g. bonds that must not break, such as those of a tied layer).
        rtol: Relative tolerance on s0 (the bond at the exact first-failure load breaks).

    Returns:
        The :class:`BondBreak`.
    """
    if not (np.isfinite(s0) and s0 > 0):
        raise InputError(f"break_bonds: s0 = {s0!r}; expected a finite positive critical stretch.")
    s = bond_stretch(block, u)
    s_max = float(s.max(initial=0.0)) / s0
    over = s > s0 * (1.0 - rtol)
    if keep is not None:
        over = keep(over)
    if max_bonds is not None and over.sum() > 2 * max_bonds:
        vals = np.sort(s[over])[::-1]
        over &= s >= vals[min(2 * max_bonds, vals.size) - 1]
    n_broken = int(over.sum())
    if n_broken == 0:
        return BondBreak(block, over, 0, s_max)
    nb = block.neighbours.without_bonds(over)
    cut = block.neighbours.bond_mask & ~nb.bond_mask
    return BondBreak(with_neighbours(block, nb, keep_families=True), cut, int(cut.sum() // 2), s_max)
