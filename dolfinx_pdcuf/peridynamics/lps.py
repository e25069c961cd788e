r"""The linearised state-based peridynamic solid (LPS): a PD material with any Poisson ratio.

Silling, Epton, Weckner, Xu & Askari, "Peridynamic states and constitutive modeling",
J. Elasticity 88 (2007) 151-184, sec. 15 (the linear peridynamic solid), linearised for small
displacements as in Peridigm's "Linear LPS" material. For particle i with bonds
``xi = x_j - x_i`` of bond factor ``w_ij`` (influence function x partial volume x shell
weight) and the linearised extension ``e_ij = (xi / |xi|) . (u_j - u_i)``:

.. math::

   m_i = \sum_j w_{ij} |\xi|^2 V_j, \qquad
   \theta_i = \frac{3}{m_i} \sum_j w_{ij} |\xi|\, e_{ij} V_j,

.. math::

   W_i = \frac{K}{2}\theta_i^2 + \frac{15\mu}{2 m_i} \sum_j w_{ij}
         \Big(e_{ij} - \frac{\theta_i |\xi|}{3}\Big)^2 V_j
       = \frac{\lambda - \mu}{2}\theta_i^2 + \frac{15\mu}{2 m_i} \sum_j w_{ij} e_{ij}^2 V_j .

The second form (the cross term is ``-theta_i^2 m_i / 9``) splits the stiffness into a pair
part, bond-based blocks ``p V_i V_j w_ij (1/m_i + 1/m_j) n n^T`` (``p = 15 mu``, ``n`` the bond
direction) with per-particle coefficients, and a dilatation part ``(lambda - mu) D^T diag(V) D``
with D the (N x 3N) dilatation operator ``theta = D u`` (its product couples particles two
horizons apart). At nu = 1/4 (lambda = mu) the model is a pair model. Both parts are rows of
one sparse operator ``g`` with 1x3 blocks (a bond's extension, or a particle's dilatation), so
that ``K = g^T diag(c) g`` with c the pair stiffnesses and ``(lambda - mu) V_i``: one sparse
product gives the 3x3-block matrix (:class:`LPSAssembly`); the matrix-free operator applies
``g^T (c * (g u))`` without forming it.

Near free surfaces a particle's family is truncated. The plain model
(``surface="weighted-volume"``) only normalises by the smaller m_i, which leaves the
truncated second and fourth moments anisotropic: under a homogeneous strain the skin is too
stiff (the clamped tension bar of benchmarks/bench_lps.py by 14 %). The default
``surface="position-aware"`` gives every surface particle its own non-negative bond weights,
closest to the nominal ones, with the fourth moments (hence also the second) of a full family
(:func:`_position_aware_weights`): theta and W are then exact for every homogeneous strain at
every particle whose family allows it (all but the edges of a box, where no non-negative
weights do), the bar is within 1.5 %. The zone's ``surface_correction`` ("volume",
"energy"), made for the bond-based model, scales the pair part on top; it stiffens the skin
further and is not needed. A cut neighbour table (cracks) is a free surface to m_i and to the
position-aware weights alike: the families are those of the table the block hands over.
Broken bonds (crack growth, ``PDStencil.families``: the table before they broke) are not: they
drop out of theta and the pair sums, while the weights and m_i stay those of the families.

Exact for homogeneous strains is not exact under a strain gradient: in bending a surface
particle's bonds, all pointing into the wall, see the strain at their midpoints, less than its
own, and a 4 mm plate four particles thick keeps 74 % of its bending energy. ``surface="ghost"``
completes every family truncated by the zone's boundary with ghost neighbours (the stencil
points outside the zone, volume dx^3, nominal weights) whose displacement is the particle's own
second-order least-squares fit over its family (:func:`_ghost_gradients`): the particle then
has the theta and W of a particle inside a larger body for every field the fit reproduces
(quadratic fields, where the family spans them), edges and corners included, and K stays
``g^T diag(c) g`` with up to 16 more rows per surface particle (:meth:`LPSAssembly._ghost_rows`).
What remains is PD's own nonlocality, of order (delta / t)^2 in bending (the same plate: +12 %
in twist at m = 3, +4.8 % at m = 2). A cut bond (a crack, a broken bond) is a ghost bond as
well: the fit sees only the particle's own side, so a crack face is a free face like the
zone's outer ones, and nothing couples across it.

On the periodic cubic lattice theta is exact for homogeneous strains (the second moments of
the offsets are isotropic) and so is the bulk modulus K, whatever the weights; the fourth
moments are cubic, so the two shear moduli C44 and (C11 - C12)/2 differ. The default
``calibration="isotropic"`` sets per-shell weights (the ones closest to 1) that make the
fourth moments isotropic: then C11, C12, C44 are those of the continuum (E, nu) exactly and
the quadratic patch tests are exact in the bulk.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property
from typing import ClassVar

import numpy as np
import numpy.typing as npt
import scipy.sparse as sp

from dolfinx_pdcuf.errors import InputError
from dolfinx_pdcuf.peridynamics.bonds import Neighbours, bond_entries
from dolfinx_pdcuf.peridynamics.corrections import bond_factors
from dolfinx_pdcuf.peridynamics.material import PDMaterial, PDStencil, _norms, register_pd_material

#: Named influence functions omega(r) of the normalised bond length r = |xi| / delta in (0, 1].
INFLUENCES: dict[str, Callable[[npt.NDArray[np.float64]], npt.NDArray[np.float64]]] = {
    "constant": lambda r: np.ones_like(r),
    "inverse": lambda r: 1.0 / r,
    "gaussian": lambda r: np.exp(-4.0 * r * r),
}

#: Bulk calibrations of :class:`LinearLPS`.
LPS_CALIBRATIONS: tuple[str, ...] = ("isotropic", "moments", "none")

#: Surface treatments of :class:`LinearLPS`.
LPS_SURFACES: tuple[str, ...] = ("weighted-volume", "position-aware", "ghost")

_OPERATOR_PATHS: tuple[str, ...] = ("auto", "fft", "gather")

# 64-point Gauss-Legendre rule on (0, 1), for the continuum moment of an influence function.
_GL_X, _GL_W = np.polynomial.legendre.leggauss(64)
_GL_X, _GL_W = 0.5 * (_GL_X + 1.0), 0.5 * _GL_W


def lame(E: float, nu: float) -> tuple[float, float]:
    """Lame constants ``lambda = E nu / ((1 + nu)(1 - 2 nu))``, ``mu = E / (2 (1 + nu))``."""
    return E * nu / ((1.0 + nu) * (1.0 - 2.0 * nu)), E / (2.0 * (1.0 + nu))


@dataclass(frozen=True)
class LPSCoefficients:
    """The bulk-lattice data of an LPS material for one stencil (grid units, V = 1, xi = o).

    Attributes:
        w: Effective bond factor of every offset (n_off,): the given weights x influence x
            shell weight; 0 for the zero offset.
        p: Coefficient of the pair part, ``W_pair = p / (2 m_i) sum_j w e^2 V_j`` (15 mu raw).
        kd: Coefficient of the dilatation part, ``W_dil = kd theta^2 / 2`` (lambda - mu raw).
        m_bulk: Weighted volume of a bulk particle, ``sum_o w_o |o|^2``.
        A: Fourth moment ``sum_o w_o o_x^4 / |o|^2``.
        B: Fourth moment ``sum_o w_o o_x^2 o_y^2 / |o|^2`` (isotropic when A = 3 B).
    """

    w: npt.NDArray[np.float64]
    p: float
    kd: float
    m_bulk: float
    A: float
    B: float

    def moduli(self) -> tuple[float, float, float]:
        """Cubic constants ``C11 = kd + p A / m``, ``C12 = kd + p B / m``, ``C44 = p B / m`` (Cauchy-Born)."""
        return (self.kd + self.p * self.A / self.m_bulk, self.kd + self.p * self.B / self.m_bulk,
                self.p * self.B / self.m_bulk)


@dataclass(frozen=True)
class LinearLPS(PDMaterial):
    """The linearised LPS material (module docstring), registered as ``"lps"`` and ``"state-based"``.

    ``PDZone(..., material={"model": "lps", "nu": 0.33})``. Use it with the zone's
    ``bulk_correction="none"`` and ``isotropic_calibration=False`` (the calibrations of
    :mod:`.corrections` scale bond factors, to which LPS is invariant; it calibrates itself).

    Args:
        nu: Poisson ratio, in (-1, 1/2).
        influence: Influence function of ``r = |xi| / delta``: ``"constant"`` (1, default),
            ``"inverse"`` (1 / r; its pair part is the PMB kernel, and at nu = 1/4 in the bulk
            LPS is the PMB with the exact bulk modulus), ``"gaussian"`` (exp(-4 r^2)), or a
            vectorised callable returning positive values on (0, 1].
        calibration: ``"isotropic"`` (default: per-shell weights making the fourth moments of
            the lattice isotropic, so that C11, C12, C44 are the continuum's; needs
            m >= sqrt 2), ``"moments"`` (the pair coefficient scaled so that C44 = mu and the
            dilatation one so that K is exact; C11 - C12 keeps the cubic anisotropy) or
            ``"none"`` (the plain model: K exact, both shear moduli off).
        surface: ``"position-aware"`` (default: per-particle weights with the moments of a
            full family, :func:`_position_aware_weights`), ``"ghost"`` (the families truncated by
            the zone's boundary and by cracks completed by ghost bonds from a second-order fit,
            module docstring; no zone surface correction) or ``"weighted-volume"`` (the plain
            model, nominal weights everywhere).

    Raises:
        InputError: If nu is outside (-1, 1/2), or influence / calibration / surface is unknown.
    """

    nu: float
    influence: str | Callable[[npt.NDArray[np.float64]], npt.NDArray[np.float64]] = "constant"
    calibration: str = "isotropic"
    surface: str = "position-aware"
    name: ClassVar[str] = "lps"

    def __post_init__(self) -> None:
        nu = self.nu
        if isinstance(nu, bool) or not isinstance(nu, (int, float, np.floating, np.integer)) or not np.isfinite(nu):
            raise InputError(f"LinearLPS: nu = {nu!r} must be a finite real Poisson ratio in (-1, 0.5).")
        if nu >= 0.5:
            raise InputError(
                f"LinearLPS: nu = {nu!r}; at nu = 0.5 the material is incompressible (bulk modulus "
                "K = E / (3 (1 - 2 nu)) infinite) and beyond it unstable. Give nu < 0.5 (e.g. 0.49 for a "
                "nearly incompressible solid, with a conditioning price).")
        if nu <= -1.0:
            raise InputError(f"LinearLPS: nu = {nu!r}; the shear modulus E / (2 (1 + nu)) needs nu > -1. "
                             "Give nu in (-1, 0.5).")
        object.__setattr__(self, "nu", float(nu))
        if isinstance(self.influence, str):
            key = self.influence.strip().lower()
            if key not in INFLUENCES:
                raise InputError(f"LinearLPS: influence = {self.influence!r}; expected one of "
                                 f"{tuple(INFLUENCES)} or a callable omega(|xi| / delta).")
            object.__setattr__(self, "influence", key)
        elif callable(self.influence):
            r = np.linspace(0.05, 1.0, 20)
            try:
                val = np.asarray(self.influence(r), dtype=np.float64)
            except Exception as exc:  # noqa: BLE001  (any failure of user code is bad input here)
                raise InputError(f"LinearLPS: influence {self.influence!r} failed on an array of r = |xi| / delta "
                                 f"({exc}); give a vectorised function of a numpy array.") from None
            if val.shape != r.shape or not np.all(np.isfinite(val)) or np.any(val <= 0.0):
                raise InputError(f"LinearLPS: influence {self.influence!r} must return one finite positive value "
                                 f"per r in (0, 1]; got {val!r} for r = linspace(0.05, 1, 20).")
        else:
            raise InputError(f"LinearLPS: influence = {self.influence!r}; expected one of {tuple(INFLUENCES)} "
                             "or a callable omega(|xi| / delta).")
        if self.calibration not in LPS_CALIBRATIONS:
            raise InputError(f"LinearLPS: calibration = {self.calibration!r}; expected one of {LPS_CALIBRATIONS}.")
        if self.surface not in LPS_SURFACES:
            raise InputError(f"LinearLPS: surface = {self.surface!r}; expected one of {LPS_SURFACES}.")

    # -- the model's data ------------------------------------------------------------------
    @property
    def poisson_ratio(self) -> float:
        """The given nu."""
        return self.nu

    def omega(self, r: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """Influence function at the normalised bond lengths ``r = |xi| / delta``."""
        f = INFLUENCES[self.influence] if isinstance(self.influence, str) else self.influence
        return np.asarray(f(np.asarray(r, dtype=np.float64)), dtype=np.float64)

    def coefficients(
        self, offsets: npt.NDArray[np.int64], weights: npt.NDArray[np.float64], E: float, m: float
    ) -> LPSCoefficients:
        """Effective bond factors and the two coefficients of the bulk lattice (see :class:`LPSCoefficients`).

        Args:
            offsets: Stencil offsets (n_off, 3).
            weights: Lattice-level bond factors of the zone (partial volume), 0 at the zero offset.
            E: Young's modulus.
            m: Horizon in grid spacings.

        Raises:
            InputError: If the stencil has no shear stiffness (m < sqrt 2) or the isotropic
                shell weights are not all positive.
        """
        o, n = _norms(offsets)
        nz = ~np.all(offsets == 0, axis=1)
        w = np.where(nz, np.asarray(weights, dtype=np.float64) * self.omega(n / m), 0.0)
        q4 = (o[:, 0] ** 4 - 3.0 * o[:, 0] ** 2 * o[:, 1] ** 2) / n**2  # A - 3 B per unit weight
        if self.calibration == "isotropic":
            w = w * _isotropic_shell_weights(offsets, w * q4, m)
        m_bulk = float(np.sum(w * n**2))
        A = float(np.sum(w * o[:, 0] ** 4 / n**2))
        B = float(np.sum(w * o[:, 0] ** 2 * o[:, 1] ** 2 / n**2))
        if B <= 1e-14 * max(A, 1e-300):
            raise InputError(f"LinearLPS: horizon m = {m} has bonds along the grid axes only; the lattice has no "
                             "shear stiffness (C44 = 0). Use m >= sqrt(2) (typically 2 to 4).")
        lam, mu = lame(E, self.nu)
        if self.calibration == "moments":
            p = mu * m_bulk / B
            kd = lam + 2.0 * mu / 3.0 - p / 9.0
        else:
            p, kd = 15.0 * mu, lam - mu
        return LPSCoefficients(w=w, p=float(p), kd=float(kd), m_bulk=m_bulk, A=A, B=B)

    # -- PDMaterial members -----------------------------------------------------------------
    def micromodulus(self, E: float, delta: float) -> float:
        r"""Constant c of the continuum pair part, ``C(xi) = c (omega(|xi|/delta) |xi|/delta) xi xi^T / |xi|^3``.

        ``c = 30 mu delta / m`` with the continuum weighted volume
        ``m = int_H omega |xi|^2 dV = 4 pi delta^5 int_0^1 omega(r) r^4 dr``: constant influence
        ``c = 75 mu / (2 pi delta^4)``; inverse ``c = 30 mu / (pi delta^4)``, at nu = 1/4 the PMB's
        ``12 E / (pi delta^4)``.
        """
        _, mu = lame(E, self.nu)
        i4 = float(np.sum(_GL_W * self.omega(_GL_X) * _GL_X**4))
        return 30.0 * mu / (4.0 * np.pi * delta**4 * i4)

    def pair_blocks(
        self, offsets: npt.NDArray[np.int64], weights: npt.NDArray[np.float64], E: float, m: float, dx: float
    ) -> npt.NDArray[np.float64]:
        """Pair part of a bulk bond, ``p V^2 w (2 / m_bulk) n n^T``; grid units ``2 p dx w / m_bulk n n^T``.

        Only the pair part: the dilatation part is not a per-offset block (it reaches two
        horizons); K^PD comes from :meth:`assembly`.
        """
        c = self.coefficients(offsets, weights, E, m)
        o, n = _norms(offsets)
        u = o / n[:, None]
        k = 2.0 * c.p * dx * c.w / c.m_bulk
        return k[:, None, None] * u[:, :, None] * u[:, None, :]

    def lattice_moduli(
        self, offsets: npt.NDArray[np.int64], weights: npt.NDArray[np.float64], E: float, m: float
    ) -> tuple[float, float, float]:
        """Cubic constants of the periodic bulk, dilatation term included (:meth:`LPSCoefficients.moduli`).

        Under a homogeneous strain eps, ``e = xi . eps . xi / |xi|`` and (the second moments of the
        cubic lattice being isotropic) ``theta = tr eps`` exactly, so
        ``W = kd (tr eps)^2 / 2 + (p / (2 m)) sum_o w (o . eps . o)^2 / |o|^2``. They are invariant
        to a common scale of ``weights`` (m_i normalises them): the scalar bulk calibrations of
        :mod:`.corrections` refuse this material.
        """
        return self.coefficients(offsets, weights, E, m).moduli()

    def uniaxial_energy_weights(
        self, offsets: npt.NDArray[np.int64], weights: npt.NDArray[np.float64]
    ) -> npt.NDArray[np.float64]:
        """Pair-part energy of each offset under a uniaxial strain along d, ``w o_d^4 / |o|^2`` (up to p / (2 m)).

        The protocol gives no horizon here; it is taken as the longest offset, which is exact
        for the scale-free influences (constant, inverse) and approximate for the others.
        """
        o, n = _norms(offsets)
        m = float(np.linalg.norm(offsets, axis=1).max())
        w = self.coefficients(offsets, weights, 1.0, m).w
        return w[:, None] * o**4 / n[:, None] ** 2

    def assembly(self, stencil: PDStencil) -> LPSAssembly:
        """The block's LPS operators (:class:`LPSAssembly`)."""
        return LPSAssembly(self, stencil)


def _isotropic_shell_weights(
    offsets: npt.NDArray[np.int64], q: npt.NDArray[np.float64], m: float
) -> npt.NDArray[np.float64]:
    """Per-shell weights closest to 1 with ``sum_o s_o q_o = 0`` (isotropic fourth moments, A = 3 B).

    Least squares weighted by the shell populations: ``s = 1 - t q_s / n_s`` with
    ``t = sum q_s / sum (q_s^2 / n_s)``, q_s the sum of q over shell s (offsets of one |o|^2).
    """
    n2 = np.einsum("ij,ij->i", offsets, offsets)
    nz = n2 > 0
    shells, inv = np.unique(n2[nz], return_inverse=True)
    qs = np.bincount(inv, q[nz], minlength=shells.size)
    cnt = np.bincount(inv, minlength=shells.size).astype(np.float64)
    scale = np.abs(qs).max()
    if not (qs.max() > 1e-12 * scale and qs.min() < -1e-12 * scale):
        raise InputError(f"LinearLPS: calibration 'isotropic' at horizon m = {m}: the shells {shells.tolist()} "
                         "have no opposite cubic anisotropies to balance; use m >= sqrt(2) or "
                         "calibration='moments'.")
    t = qs.sum() / np.sum(qs**2 / cnt)
    s = 1.0 - t * qs / cnt
    if np.any(s <= 0.0):
        raise InputError(f"LinearLPS: calibration 'isotropic' at horizon m = {m} gives non-positive shell weights "
                         f"{s.round(3).tolist()}; use another m or calibration='moments'.")
    out = np.zeros(offsets.shape[0])
    out[nz] = s[inv]
    return out


def _fourth_moments(offsets: npt.NDArray[np.int64]) -> npt.NDArray[np.float64]:
    """The 15 fourth moments ``o_a o_b o_c o_d / |o|^2`` (a <= b <= c <= d) of every offset (n_off, 15); 0 at zero."""
    o, n = _norms(offsets)
    four = list(itertools.combinations_with_replacement(range(3), 4))
    b4 = np.stack([o[:, a] * o[:, b] * o[:, c] * o[:, d] for a, b, c, d in four], axis=1) / n[:, None] ** 2
    b4[~offsets.any(axis=1)] = 0.0
    return b4


def _position_aware_weights(
    nb: Neighbours, w: npt.NDArray[np.float64], v: npt.NDArray[np.float64], chunk: int = 1 << 13,
    max_iter: int = 30,
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.bool_]]:
    r"""Per-particle bond weights with the isotropic fourth moments of a full family (grid units).

    For particle i with the nominal weights w_j of its present bonds, neighbour volumes v_j
    (in dx^3) and ``m_i = sum_j w_j v_j |o|^2``, the weights q are the non-negative ones closest
    to w (``sum (q - w)^2 / w`` least) such that

    $$ \sum_j q_j v_j\, rac{o_a o_b o_c o_d}{|o|^2}
       = rac{m_i}{15}(\delta_{ab}\delta_{cd} + \delta_{ac}\delta_{bd} + \delta_{ad}\delta_{bc}) , $$

    the moments of a full isotropic family (15 conditions; contracted over c = d they give the
    isotropic second moments ``sum q v o_a o_b = m_i delta_ab / 3``, so q serves the dilatation
    as well). Then ``theta_i = tr eps`` and ``W_i`` is the continuum energy density for every
    homogeneous strain, at surfaces too, and W_i stays non-negative (one set of non-negative
    weights in theta and in the pair sum: Cauchy-Schwarz gives ``W_i >= K theta_i^2 / 2``).
    Lagrange multipliers, ``q_j = w_j (1 + v_j a_j . lam)``, one 15 x 15 solve per particle,
    batched; bonds whose weight comes out negative are fixed at 0 and the solve repeated (an
    active set). A particle whose remaining family cannot satisfy the conditions (a singular
    system, e.g. at a corner of a thin zone) keeps w. Bulk particles satisfy them with w already
    (the calibrated bulk is isotropic). The idea of position-aware influence functions is that
    of Mitchell, Silling & Littlewood, "A position-aware linear solid constitutive model for
    peridynamics", J. Mech. Mater. Struct. 10 (2015) 539-557; this least-squares form is this
    package's own.

    Returns:
        Dense (N, n_off) weights (0 where there is no bond) and the (N,) mask of the particles
        that kept w.
    """
    table = nb.rows(slice(None))
    n, n_off = table.shape
    basis = _fourth_moments(nb.offsets)
    m2 = np.einsum("ij,ij->i", nb.offsets, nb.offsets).astype(np.float64)
    target = (w @ basis) / (w @ m2)  # the moments of a full family per unit weighted volume
    q = basis.shape[1]
    outer = (basis[:, :, None] * basis[:, None, :]).reshape(n_off, q * q)
    S = np.zeros((n, n_off))
    kept = np.zeros(n, dtype=bool)
    for s in range(0, n, chunk):  # chunks of particles, vectorised inside
        rows = np.arange(s, min(s + chunk, n))
        tbl = table[rows]
        vj = np.where(tbl >= 0, v[np.maximum(tbl, 0)], 0.0)
        vj[:, nb.zero] = 0.0
        wv = w[None, :] * vj
        m_i = wv @ m2
        rhs = m_i[:, None] * target[None, :]
        S[rows] = np.where(vj > 0, w[None, :], 0.0)
        todo = np.flatnonzero(np.abs(rhs - wv @ basis).max(axis=1) > 1e-12 * m_i)  # the bulk needs nothing
        free = wv[todo] > 0
        for _ in range(max_iter):  # active set: bonds with a negative weight are fixed at 0, then solve again
            wf = np.where(free, wv[todo], 0.0)
            A = ((wf * vj[todo]) @ outer).reshape(-1, q, q)
            A += (1e-13 * np.trace(A, axis1=1, axis2=2))[:, None, None] * np.eye(q)
            lam = np.linalg.solve(A, (rhs[todo] - wf @ basis)[:, :, None])[:, :, 0]
            Q = np.where(free, w[None, :] * (1.0 + vj[todo] * (lam @ basis.T)), 0.0)
            neg = Q < 0.0
            done = ~neg.any(axis=1)
            ok = done & (np.abs((Q * vj[todo]) @ basis - rhs[todo]).max(axis=1) <= 1e-9 * m_i[todo])
            S[rows[todo[ok]]] = Q[ok]
            kept[rows[todo[done & ~ok]]] = True  # infeasible: the family keeps w
            todo, free = todo[~done], free[~done] & ~neg[~done]
            if todo.size == 0:
                break
        kept[rows[todo]] = True
    return S, kept


#: Monomials of the second-order fit of a ghost-completed family (grid units): o_a, o_a^2, o_a o_b.
_FIT_LINEAR = (0, 1, 2)
_FIT_QUADRATIC = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))
#: Voigt pairs (a, b) of the symmetric strain s = (e11, e22, e33, e12, e13, e23).
_VOIGT = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))
#: Families per vectorised batch of the ghost fits and rows (bounds the (batch, n_off, 16, 3) temporaries).
_GHOST_CHUNK = 1 << 11


def _levels(offsets: npt.NDArray[np.int64], present: npt.NDArray[np.bool_]) -> npt.NDArray[np.int64]:
    """Number of distinct values of o_a over the present entries and the zero offset (rows, 3)."""
    r = int(np.abs(offsets).max())
    out = np.empty((present.shape[0], 3), dtype=np.int64)
    for a in range(3):
        onehot = np.zeros((offsets.shape[0], 2 * r + 1))
        onehot[np.arange(offsets.shape[0]), offsets[:, a] + r] = 1.0
        hit = (present.astype(np.float64) @ onehot) > 0
        hit[:, r] = True
        out[:, a] = hit.sum(axis=1)
    return out


def _ghost_gradients(
    nb: Neighbours, w: npt.NDArray[np.float64], v: npt.NDArray[np.float64], rows: npt.NDArray[np.int64],
    weights: bool = True,
) -> tuple[npt.NDArray[np.float64] | None, npt.NDArray[np.bool_]]:
    """Displacement-gradient weights of a second-order least-squares fit over each family (grid units).

    For particle i of ``rows`` and its present neighbours j (offsets o_j, fit weights
    ``w_j v_j``), the fit ``u_j - u_i ~ F o_j + (quadratic terms)`` over the monomials o_a,
    o_a^2, o_a o_b gives ``F[:, b] = sum_j (u_j - u_i) G[b, j]``: the gradient at x_i, exact for
    every quadratic field. A monomial is fitted only where the family spans it: o_a^2 needs
    three levels of o_a, o_a and the products two (through a wall two particles thick the fit
    is linear). A family whose fit is singular with the full basis is fitted with the linear
    terms alone; one singular with those too is not fitted.

    Args:
        nb: Neighbour table.
        w: Nominal weight of every offset (n_off,).
        v: Particle volumes in dx^3 (N,).
        rows: The particles to fit.
        weights: False: only which rows can be fitted (the normal matrices, no solve; X is None).

    Returns:
        X (len(rows), 9, n_off), the fit's weights: the coefficient of monomial k (o_1, o_2, o_3,
        then the quadratic ones of ``_FIT_QUADRATIC``) in component a is
        ``sum_j (u_ja - u_ia) X[k, j]``, so ``X[:3]`` is G; zero on absent entries and on the
        monomials not fitted. And the (len(rows),) mask of the fitted rows.
    """
    o = nb.offsets.astype(np.float64)
    A = np.stack([o[:, a] for a in _FIT_LINEAR] + [o[:, a] * o[:, b] for a, b in _FIT_QUADRATIC], axis=1)
    AA = (A[:, :, None] * A[:, None, :]).reshape(-1, 81)  # the normal matrices are W @ AA
    tbl = nb.rows(rows)
    present = tbl >= 0
    present[:, nb.zero] = False
    W = np.where(present, w[None, :] * v[np.maximum(tbl, 0)], 0.0)
    levels = _levels(nb.offsets, present)
    lin = levels >= 2
    full = np.concatenate([lin, levels >= 3, np.stack([lin[:, a] & lin[:, b] for a, b in _FIT_QUADRATIC[3:]],
                                                      axis=1)], axis=1)
    X = np.zeros((rows.size, 9, nb.n_offsets)) if weights else None
    ok = np.zeros(rows.size, dtype=bool)
    for cols in (full, np.concatenate([lin, np.zeros((rows.size, 6), dtype=bool)], axis=1)):
        todo = np.flatnonzero(~ok)
        if todo.size == 0:
            break
        c = cols[todo]
        N = (W[todo] @ AA).reshape(-1, 9, 9) * (c[:, :, None] & c[:, None, :])
        scale = np.maximum(np.einsum("paa->pa", N).max(axis=1), 1e-300)
        N += (np.where(c, 0.0, 1.0) * scale[:, None])[:, :, None] * np.eye(9)  # the unfitted monomials: 0
        good = np.linalg.eigvalsh(N / scale[:, None, None])[:, 0] > 1e-10
        if weights:
            rhs = (A.T[None, :, :] * c[good][:, :, None]) * W[todo[good]][:, None, :]
            X[todo[good]] = np.linalg.solve(N[good], rhs)
        ok[todo[good]] = True
    return X, ok


class LPSOperator:
    """Matrix-free LPS K^PD: ``K u = g^T (c * (g u))`` with the sparse extension/dilatation rows g.

    Stores g (2 blocks per bond, one per neighbour per particle, 1x3 each) and its transpose,
    not the two-horizon matrix; one apply costs about two bond-based mat-vecs.

    Args:
        assembly: The block's :class:`LPSAssembly`.
    """

    path: str = "sparse"

    def __init__(self, assembly: LPSAssembly) -> None:
        self._a = assembly
        self.n = assembly.n

    def apply(self, u: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """K^PD u for an interleaved dof vector u (3N,); returns (3N,)."""
        a = self._a
        return a._gt @ (a._c * (a._g @ np.asarray(u, dtype=np.float64).reshape(-1)))

    def diagonal(self) -> npt.NDArray[np.float64]:
        """Diagonal entries of K^PD (3N,): ``sum_r c_r g_r^2`` per dof."""
        return self._a._diag.copy()


class LPSAssembly:
    """The operators of an LPS block (a :class:`~.material.PDAssembly`).

    Rows of g (1x3 blocks on the 3N interleaved dofs): one per unordered bond, its
    extension ``e = n . (u_j - u_i)`` with the stiffness
    ``c = p V_i V_j G (w_ij / m_i + w_ji / m_j)`` (w_ij: the weight of the bond in particle i's
    family, position-aware or nominal; G: the zone's surface-correction factor of the bond, 1
    without one), and one per particle, its dilatation ``theta_i`` with ``c = kd V_i``
    (dropped when kd = 0, at nu = 1/4 without calibration). Partial volumes enter through the
    nominal w (they weight V_j in m_i, theta_i and the pair sum alike); m_i is the nominal
    weighted volume. With the ghost surface each completed family adds up to 16 rows of unit
    stiffness, the ghost bonds' energy (:meth:`_ghost_rows`), and its ghost bonds' share to its
    dilatation row.

    Args:
        material: The LPS material.
        stencil: The block's stencil data.
    """

    def __init__(self, material: LinearLPS, stencil: PDStencil) -> None:
        nb = stencil.neighbours
        n = int(stencil.ijk.shape[0])
        self.n, self.material = n, material
        cf = material.coefficients(nb.offsets, stencil.weights, stencil.E, stencil.m)
        self.coefficients = cf
        dx = float(stencil.dx)
        V = np.asarray(stencil.volume, dtype=np.float64)
        self.volume = V
        o, nrm = _norms(nb.offsets)
        unit = o / nrm[:, None]
        self._unit = unit
        table = nb.rows(slice(None))  # formed once here (a table on the grid is not stored)
        i, k = np.nonzero(bond_entries(table, nb.zero))  # directed bonds, row-major: sorted by i, then by neighbour
        j = table[i, k].astype(np.int64)
        r = nrm[k] * dx
        # the families that set the weights and m_i: broken bonds (stencil.families) only drop out
        fam = nb if stencil.families is None else stencil.families
        ftable = table if fam is nb else fam.rows(slice(None))
        fi, fk = (i, k) if fam is nb else np.nonzero(bond_entries(ftable, nb.zero))
        fj = j if fam is nb else ftable[fi, fk].astype(np.int64)
        ws = wp = cf.w[k]  # dilatation and pair weights of the directed bonds
        fw = cf.w[fk]  # the same on the families' bonds (for m_i)
        #: Particles whose family kept the nominal weights (position-aware surface; with the ghost
        #: surface all but the families the fit could not span).
        self.nominal_weights: npt.NDArray[np.bool_] = np.ones(n, dtype=bool)
        #: Particles whose family the ghost bonds complete (surface "ghost" only).
        self.ghost_completed: npt.NDArray[np.bool_] = np.zeros(n, dtype=bool)
        ghost = None
        if material.surface == "ghost":
            if stencil.surface_method != "none":
                raise InputError(f"LPS surface 'ghost' with the zone's surface_correction = "
                                 f"{stencil.surface_method!r}: the ghost bonds complete the families already, a "
                                 "correction on top would count the surface twice. Use surface_correction='none'.")
            gm = ftable < 0  # every missing bond of the families: outside the zone, or cut (a crack face)
            gm[:, nb.zero] = False
            rows = np.flatnonzero(gm.any(axis=1))
            # which families the fit spans (no solve: the fits themselves are made chunk by chunk in _ghost_rows)
            fitted = np.concatenate([_ghost_gradients(nb, cf.w, V / dx**3, rows[s: s + _GHOST_CHUNK], weights=False)[1]
                                     for s in range(0, rows.size, _GHOST_CHUNK)] or [np.zeros(0, dtype=bool)])
            comp = rows[fitted]
            self.ghost_completed[comp] = True
            ghost = (comp, gm[comp])
            if not fitted.all():  # families the fit cannot span keep the position-aware weights
                S, kept = _position_aware_weights(fam, cf.w, V / dx**3)
                self.nominal_weights = kept | self.ghost_completed
                ws = wp = np.where(self.ghost_completed[i], cf.w[k], S[i, k])
                fw = np.where(self.ghost_completed[fi], cf.w[fk], S[fi, fk])
                del S
        elif material.surface == "position-aware":
            S, self.nominal_weights = _position_aware_weights(fam, cf.w, V / dx**3)
            ws = wp = S[i, k]
            fw = S[fi, fk]
            del S
        # m_i of the families' weights: the position-aware ones have the nominal m_i to the solve's
        # round-off, so theta of an isotropic expansion is exact to the summation's; the ghost
        # bonds (volume dx^3) add theirs
        m_i = np.bincount(fi, fw * V[fj] * (nrm[fk] * dx) ** 2, minlength=n)
        if ghost is not None:
            m_i[ghost[0]] += dx**5 * (ghost[1] * (cf.w * nrm**2)[None, :]).sum(axis=1)
        if np.any(m_i <= 0.0):
            raise InputError("LPS: a particle has a zero weighted volume (no bond of positive weight); "
                             "check the influence function and the partial-volume rule.")
        #: Weighted volume m_i of every particle (N,).
        self.weighted_volume = m_i
        G = bond_factors(stencil.surface_method, stencil.surface, nb, slice(0, n))
        g_b = np.ones(i.size) if G is None else G[i, k]
        # pair rows: unordered bonds (i < j, i.e. the offsets after the zero one)
        up = k > nb.zero
        bi, bj, bk = i[up], j[up], k[up]
        wp_dense = np.zeros(table.shape)
        wp_dense[i, k] = wp * g_b
        h_i = 0.5 * cf.p * wp_dense[bi, bk]  # energy halves: p w_ij G / 2 at i, p w_ji G / 2 at j
        h_j = 0.5 * cf.p * wp_dense[bj, nb.n_offsets - 1 - bk]  # the offset -o (the stencil is symmetric)
        del wp_dense
        kb = 2.0 * V[bi] * V[bj] * (h_i / m_i[bi] + h_j / m_i[bj])
        nbnd = bi.size
        self._pair = (bi, bj, bk, h_i, h_j)
        pdata = np.empty((nbnd, 2, 3))
        pdata[:, 0] = -unit[bk]
        pdata[:, 1] = unit[bk]
        pind = np.stack([bi, bj], axis=1).reshape(-1)
        pptr = 2 * np.arange(nbnd + 1, dtype=np.int64)
        # dilatation rows: theta_i = sum_j d_ij n . (u_j - u_i), d_ij = 3 w V_j |xi| / m_i
        d = 3.0 * ws * V[j] * r / m_i[i]
        present = table >= 0
        cnt = present.sum(axis=1)
        dptr = np.zeros(n + 1, dtype=np.int64)
        np.cumsum(cnt, out=dptr[1:])
        dind = table[present].astype(np.int64)
        k_all = np.nonzero(present)[1]
        ddata = np.zeros((dind.size, 3))
        ddata[k_all != nb.zero] = d[:, None] * unit[k]  # the same row-major order as (i, k)
        self_pos = dptr[:-1] + present[:, : nb.zero].sum(axis=1)
        ddata[self_pos] = -np.stack([np.bincount(i, d * unit[k, c], minlength=n) for c in range(3)], axis=1)
        parts = [(pdata.reshape(-1, 3), pind, np.diff(pptr), kb)]
        #: Owner particle of every ghost row of g (up to 16 per completed family).
        self._ghost_owner = np.zeros(0, dtype=np.int64)
        if ghost is not None:
            gdata, gind, gcnt, self._ghost_owner = self._ghost_rows(ghost, cf, V, m_i, dx, nb, ddata, dptr)
        self._D = sp.bsr_matrix((ddata.reshape(-1, 1, 3), dind, dptr), shape=(n, 3 * n))
        self._n_dil = n if cf.kd != 0.0 else 0
        if cf.kd != 0.0:
            parts.append((ddata, dind, cnt, cf.kd * V))
        if ghost is not None:
            parts.append((gdata, gind, gcnt, np.ones(gcnt.size)))
        ptr = np.zeros(sum(p[2].size for p in parts) + 1, dtype=np.int64)
        np.cumsum(np.concatenate([p[2] for p in parts]), out=ptr[1:])
        data = np.concatenate([p[0] for p in parts]).reshape(-1, 1, 3)
        self._g = sp.bsr_matrix((data, np.concatenate([p[1] for p in parts]), ptr), shape=(ptr.size - 1, 3 * n))
        self._c = np.concatenate([p[3] for p in parts])

    @staticmethod
    def _ghost_rows(
        ghost: tuple[npt.NDArray[np.int64], npt.NDArray[np.bool_]],
        cf: LPSCoefficients, V: npt.NDArray[np.float64], m_i: npt.NDArray[np.float64], dx: float,
        nb: Neighbours, ddata: npt.NDArray[np.float64], dptr: npt.NDArray[np.int64],
    ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64], npt.NDArray[np.int64], npt.NDArray[np.int64]]:
        r"""The ghost bonds' energy as rows of g per completed family; their dilatation into ``ddata``.

        A ghost bond of particle i (offset o to a stencil point outside the zone, volume dx^3,
        nominal weight w) takes its extension from the family's second-order fit
        (:func:`_ghost_gradients`) evaluated at the ghost point, ``e = n . P(o)``. Only 16
        combinations of the fit's 27 coefficients enter: the symmetric gradient s (6) and the
        fully symmetric part h of the quadratic terms (10), ``e = |o| b(n) . s + |o|^2 c(n) . h``
        (grid units), ``z = (s, h) = T u`` over the family's dofs. The energy
        ``p V_i / (2 m_i) sum_g w V_g e_g^2 = z^T Q z / 2`` (Q: 16 x 16, positive semidefinite,
        the rigid motions in its null space) is that of the rows ``R T`` with ``R^T R = Q``
        (one per eigenvalue above round-off) and unit stiffness; the ghosts' share of theta_i,
        ``3 / m_i sum_g w V_g |xi| e_g``, is a row over the same dofs, added to particle i's
        dilatation row (same pattern: the fit uses the family).

        Returns:
            The rows' 1x3 blocks (n_blocks, 3), their particle columns, the blocks per row and
            the owner particle of every row.
        """
        comp, gm = ghost
        o, nrm = _norms(nb.offsets)
        u = o / nrm[:, None]
        bv = np.stack([u[:, a] * u[:, b] * (1.0 if a == b else 2.0) for a, b in _VOIGT], axis=1)
        cubes = [e for e in itertools.product(range(4), repeat=3) if sum(e) == 3]  # the 10 cubic monomials
        cv = np.stack([np.prod(u**np.array(e), axis=1) for e in cubes], axis=1)
        beta = np.concatenate([nrm[:, None] * bv, (nrm**2)[:, None] * cv], axis=1)  # (n_off, 16)
        bb = (beta[:, :, None] * beta[:, None, :]).reshape(-1, 256)  # Q is (w V_g) @ bb
        # z = (s, h) from the fit coefficients C[a, mu] = sum_j (u_ja - u_ia) X[mu, j]: Z[z, a, mu]
        Z = np.zeros((16, 3, 9))
        for si, (a, b) in enumerate(_VOIGT):
            Z[si, a, b] += 0.5
            Z[si, b, a] += 0.5
        for a in range(3):
            for q, (b, c) in enumerate(_FIT_QUADRATIC):
                e = [0, 0, 0]
                for d in (a, b, c):
                    e[d] += 1
                Z[6 + cubes.index(tuple(e)), a, 3 + q] += 1.0
        cnt = np.diff(dptr)
        data, ind, nblk, owner = [], [], [], []
        for s0 in range(0, comp.size, _GHOST_CHUNK):  # chunks of families, vectorised inside
            pc = comp[s0: s0 + _GHOST_CHUNK]
            X = _ghost_gradients(nb, cf.w, V / dx**3, pc)[0]  # __init__ found every row of comp fittable
            T = np.tensordot(X, Z, axes=(1, 2))  # (families, offsets, 16, 3)
            del X
            T[:, nb.zero] = -T.sum(axis=1)
            Tz = np.ascontiguousarray(T.transpose(0, 2, 1, 3)).reshape(pc.size, 16, -1)  # (families, 16, offsets x 3)
            del T
            gw = dx**3 * gm[s0: s0 + _GHOST_CHUNK] * cf.w[None, :]  # w V_g of the ghost bonds
            Q = (gw @ bb).reshape(-1, 16, 16) * (cf.p * V[pc] / m_i[pc])[:, None, None]
            lam, U = np.linalg.eigh(Q)
            keep = lam > 1e-12 * lam[:, -1:]
            R = np.sqrt(np.where(keep, lam, 0.0))[:, :, None] * np.swapaxes(U, 1, 2)
            blocks = (R @ Tz).reshape(pc.size, 16, nb.n_offsets, 3)  # (families, 16 rows, offsets, 3)
            tp = nb.rows(pc)
            pres = tp >= 0
            sel = keep[:, :, None] & pres[:, None, :]
            data.append(blocks[sel])
            ind.append(np.broadcast_to(tp[:, None, :], sel.shape)[sel].astype(np.int64))
            nr = keep.sum(axis=1)
            nblk.append(np.repeat(cnt[pc], nr))
            owner.append(np.repeat(pc, nr))
            dv = (3.0 * dx / m_i[pc])[:, None] * ((gw * nrm[None, :]) @ beta)
            start = np.repeat(dptr[pc], cnt[pc])
            local = np.arange(start.size) - np.repeat(np.cumsum(cnt[pc]) - cnt[pc], cnt[pc])
            ddata[start + local] += (dv[:, None, :] @ Tz).reshape(pc.size, nb.n_offsets, 3)[pres]
        return np.concatenate(data), np.concatenate(ind), np.concatenate(nblk), np.concatenate(owner)

    # -- PDAssembly -------------------------------------------------------------------------
    @cached_property
    def _stiffness(self) -> sp.bsr_matrix:
        return self._product(self._c)

    def _product(self, c: npt.NDArray[np.float64]) -> sp.bsr_matrix:
        """``g^T diag(c) g`` by chunks of block rows into preallocated arrays (no full-size temporary)."""
        g, gt, n = self._g, self._gt, self.n
        rows_of = np.repeat(np.arange(g.shape[0]), np.diff(g.indptr))
        cg = sp.bsr_matrix((g.data * c[rows_of][:, None, None], g.indices, g.indptr), shape=g.shape)
        del rows_of
        # the block pattern (positive counts: no cancellation, nothing dropped), for the row pointer
        pat = sp.csr_matrix((np.ones(g.indices.size, dtype=np.float32), g.indices, g.indptr), shape=(g.shape[0], n))
        pat_t = pat.T.tocsr()
        indptr = np.zeros(n + 1, dtype=np.int64)
        step = 1 << 12
        for s in range(0, n, step):  # chunks of particles: the pattern of their rows
            e = min(s + step, n)
            indptr[s + 1: e + 1] = np.diff((pat_t[s:e] @ pat).indptr)
        np.cumsum(indptr, out=indptr)
        del pat, pat_t
        idx_t = np.int32 if indptr[-1] < np.iinfo(np.int32).max else np.int64
        indices = np.empty(indptr[-1], dtype=idx_t)
        data = np.empty((indptr[-1], 3, 3))
        for s in range(0, n, step):  # chunks of particles, each the BSR product of its rows of g^T
            e = min(s + step, n)
            a, b = gt.indptr[s], gt.indptr[e]
            rows = sp.bsr_matrix((gt.data[a:b], gt.indices[a:b], gt.indptr[s: e + 1] - a),
                                 shape=(3 * (e - s), g.shape[0]))
            Kc = sp.bsr_matrix(rows @ cg)
            Kc.sort_indices()
            lo, hi = indptr[s], indptr[e]
            if Kc.blocksize != (3, 3) or Kc.indices.size != hi - lo:
                raise RuntimeError("LPS assembly: a chunk of the product does not have the counted block pattern.")
            indices[lo:hi] = Kc.indices
            data[lo:hi] = Kc.data
        return sp.bsr_matrix((data, indices, indptr), shape=(3 * n, 3 * n))

    def stiffness(self) -> sp.bsr_matrix:
        """K^PD = g^T diag(c) g, symmetric (to round-off), 3x3 blocks, dofs ``3 i + c``; cached."""
        return self._stiffness

    def stiffness_without(self, tied: npt.ArrayLike, mode: str = "bonds") -> sp.bsr_matrix:
        r"""K^PD without the energy of the tied layer (the layer tie), the optional PDAssembly member.

        See :class:`~dolfinx_pdcuf.peridynamics.material.PDAssembly`. The tied particles move
        with the beam, which already carries the material where they are, so the PD energy
        among them is not counted again. With the rows of g (a pair row
        per bond, stiffness ``c = 2 V_i V_j (h_i / m_i + h_j / m_j)``, ``h = p w G / 2``: the
        halves of the two families; a dilatation row per particle, ``c = kd V_i``):

        * ``mode="bonds"`` (default) drops the pair rows of the bonds with both ends tied and
          the dilatation rows of the tied particles: the bond-based rule
          (:func:`~dolfinx_pdcuf.peridynamics.stiffness.remove_bonds_among`; identical at
          nu = 1/4) plus the tied dilatation energies ``kd V_i theta_i^2 / 2``;
        * ``mode="families"`` keeps the families of the free particles only,
          ``u^T K_T u / 2 = sum_{i free} V_i W_i``: a pair row keeps the half of each free end,
          ``c = 2 V_i V_j (h_i [i free] / m_i + h_j [j free] / m_j)``, and ``c = kd V_i [i free]``.
          Its energy is that of the free volume exactly for a homogeneous strain, but the free
          particles next to the tied layer lose the tied families' forces on them: on S1 the
          interface kink is 2.5 (``"bonds"``: 1.1).

        Every kept row is that of the intact family: m_i, theta_i and the (position-aware)
        weights are those of the full neighbour table, so the cut makes no free surface. Both
        modes keep each free family whole and the non-negative pair halves of the tied ones,
        so K_T is a sum of family energies ``W_i >= K theta_i^2 / 2 >= 0`` (or their pair parts)
        that vanish for rigid motions: symmetric positive semidefinite for every nu, the rigid
        modes in the null space. Taking the pair blocks out of the assembled K (the bond-based
        rule applied to the LPS K) is not: it also cuts the dilatation coupling of a free
        particle's two tied neighbours, which made the coupled S1 matrix indefinite for nu > 1/4.

        Args:
            tied: Particle indices of the tied layer (all ties of the block together).
            mode: ``"bonds"`` or ``"families"``.

        Returns:
            The reduced K^PD (BSR, 3x3 blocks; a new matrix, the cached K is untouched).

        Raises:
            InputError: If ``mode`` is unknown or an index is outside the block.
        """
        if mode not in ("bonds", "families"):
            raise InputError(f"LPS stiffness_without: mode = {mode!r}; expected 'bonds' or 'families'.")
        p = np.asarray(tied, dtype=np.int64).ravel()
        if p.size and (p.min() < 0 or p.max() >= self.n):
            raise InputError(f"LPS stiffness_without: tied particle indices must lie in [0, {self.n}); "
                             f"got the range [{p.min()}, {p.max()}].")
        free = np.ones(self.n, dtype=bool)
        free[p] = False
        bi, bj, _, h_i, h_j = self._pair
        c = self._c.copy()
        nb = bi.size
        if mode == "families":
            m_i, V = self.weighted_volume, self.volume
            c[:nb] = 2.0 * V[bi] * V[bj] * (h_i * free[bi] / m_i[bi] + h_j * free[bj] / m_i[bj])
        else:
            c[:nb] *= free[bi] | free[bj]
        c[nb: nb + self._n_dil] *= free[: self._n_dil]  # the dilatation rows (kd != 0)
        c[nb + self._n_dil:] *= free[self._ghost_owner]  # the ghost rows: the tied family's own energy
        return self._product(c)

    @cached_property
    def _gt(self) -> sp.bsr_matrix:
        return self._g.T.tobsr()

    @cached_property
    def _diag(self) -> npt.NDArray[np.float64]:
        g = self._g
        rows = np.repeat(np.arange(g.shape[0]), np.diff(g.indptr))
        cols = 3 * g.indices[:, None].astype(np.int64) + np.arange(3)
        return np.bincount(cols.reshape(-1), (g.data.reshape(-1, 3) ** 2 * self._c[rows, None]).reshape(-1),
                           minlength=3 * self.n)

    def operator(self, path: str = "auto") -> LPSOperator:
        """The matrix-free operator (:class:`LPSOperator`); every path is the same sparse product.

        Args:
            path: ``"auto"``, ``"fft"`` or ``"gather"`` (accepted for the block's interface;
                LPS has no FFT form, its coefficients vary per particle).
        """
        if path not in _OPERATOR_PATHS:
            raise InputError(f"LPS operator: path = {path!r}; expected one of {_OPERATOR_PATHS}.")
        return LPSOperator(self)

    def pair_springs(self) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64], npt.NDArray[np.float64]]:
        """The pair part as springs: ``(i, j, k)`` of every unordered bond, ``k = c`` its axial stiffness.

        The pair energy of a bond is ``k e^2 / 2`` with ``e = n . (u_j - u_i)`` its extension
        (the pair rows of g, surface weights included); the dilatation part and the ghost rows
        are not bond springs and are not in it.
        """
        bi, bj = self._pair[0], self._pair[1]
        return bi, bj, self._c[: bi.size].copy()

    def dilatation(self, u: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """Dilatation theta_i of every particle (N,), ``theta = D u``."""
        return self._D @ np.asarray(u, dtype=np.float64).reshape(-1)

    def energy_density(self, u: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """``W_i = kd theta_i^2 / 2 + p / (2 m_i) sum_j w G e^2 V_j`` (N,); ``sum_i W_i V_i = u^T K u / 2``."""
        u = np.asarray(u, dtype=np.float64).reshape(-1)
        theta = self.dilatation(u)
        bi, bj, bk, h_i, h_j = self._pair
        u3 = u.reshape(-1, 3)
        e2 = np.einsum("ka,ka->k", self._unit[bk], u3[bj] - u3[bi]) ** 2
        m_i, V = self.weighted_volume, self.volume
        W = np.bincount(bi, h_i * e2 * V[bj], minlength=self.n) + np.bincount(bj, h_j * e2 * V[bi], minlength=self.n)
        W /= m_i
        if self._ghost_owner.size:
            gu = (self._g @ u)[self._g.shape[0] - self._ghost_owner.size:]
            W += 0.5 * np.bincount(self._ghost_owner, gu * gu, minlength=self.n) / V
        return W + 0.5 * self.coefficients.kd * theta**2


register_pd_material("lps", LinearLPS)
register_pd_material("state-based", LinearLPS)
