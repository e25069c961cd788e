"""PD constitutive models: what the PD assembly asks of a material, the bond-based PMB, a registry.

A zone's ``material`` (:class:`~dolfinx_pdcuf.peridynamics.zone.PDZone`) answers every
question of the PD code that depends on the constitutive model:

- the stencil assembly of K^PD (:mod:`.stiffness`) and the matrix-free operator
  (:mod:`.operator`): :meth:`PDMaterial.pair_blocks`, the 3x3 stiffness of a bond of each
  stencil offset, ``C(xi) V^2`` with the pair kernel ``C(xi) = c xi xi^T / |xi|^3`` for
  bond-based models;
- the lattice tables and the bulk calibrations (:mod:`.lattice`, :mod:`.corrections`):
  :meth:`PDMaterial.lattice_moduli`, the cubic constants of the periodic bulk lattice for
  given per-offset bond factors, against the isotropic continuum of
  :attr:`PDMaterial.poisson_ratio` (:func:`continuum_moduli`);
- the energy surface correction (:func:`.corrections.surface_factors`):
  :meth:`PDMaterial.uniaxial_energy_weights`;
- the micro-modulus itself (:attr:`.zone.PDZone.micromodulus`):
  :meth:`PDMaterial.micromodulus`.

A model whose stiffness is not one constant 3x3 block per stencil offset (a state-based
model: its dilatation couples the neighbours of a neighbour, a reach of two horizons, with
per-particle coefficients) builds the block's operators itself from the neighbour lists:
:meth:`PDMaterial.assembly` gets the block's :class:`PDStencil` and returns a
:class:`PDAssembly`. The bond-based model returns None: the block then assembles K^PD from
:meth:`~PDMaterial.pair_blocks` on the grid stencil (:func:`.stiffness.assemble_bsr`,
:class:`.operator.StencilOperator`).

A new model is a class implementing :class:`PDMaterial` (subclass it to inherit the
default :meth:`~PDMaterial.assembly`, or subclass :class:`BondBased` for a bond-based
variant) registered by name with :func:`register_pd_material`; zones then take the name,
``PDZone(..., material="my-model")``, or ``{"model": "my-model", **params}``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar, Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt
import scipy.sparse as sp

from dolfinx_pdcuf.errors import InputError
from dolfinx_pdcuf.peridynamics.bonds import Neighbours
from dolfinx_pdcuf.registry import Registry

#: Name of the model of a zone that names none.
DEFAULT_PD_MATERIAL: str = "bond-based"


def continuum_moduli(E: float, nu: float) -> tuple[float, float, float]:
    """Cubic constants (C11, C12, C44) = (lambda + 2 mu, lambda, mu) of isotropic elasticity.

    For nu = 1/4 (bond-based): (1.2 E, 0.4 E, 0.4 E), bulk modulus 2 E / 3.

    Args:
        E: Young's modulus.
        nu: Poisson ratio, in (-1, 1/2).

    Returns:
        The three constants, in the unit of E.
    """
    lam = E * nu / ((1.0 + nu) * (1.0 - 2.0 * nu))
    mu = E / (2.0 * (1.0 + nu))
    return E * (1.0 - nu) / ((1.0 + nu) * (1.0 - 2.0 * nu)), lam, mu


@dataclass(frozen=True)
class PDStencil:
    """What a PD block hands its material to build operators of its own (plain data).

    Attributes:
        x: Particle coordinates (N, 3).
        ijk: Integer grid indices (N, 3), sorted lexicographically.
        volume: Particle volumes (N,).
        neighbours: Neighbour table on the grid stencil (the bonds within the horizon).
        beta: Partial-volume factor of each offset (n_off,), 0 for the zero offset.
        weights: Lattice-level bond factor of each offset (n_off,): beta x shell weight x
            bulk factor (:func:`.corrections.offset_weights`).
        E: Young's modulus of the zone.
        m: Horizon in grid spacings.
        dx: Grid spacing.
        surface_method: ``"none"``, ``"volume"`` or ``"energy"``.
        surface: Particle surface factors of that method (:func:`.corrections.surface_factors`).
        families: The table whose families set a state-based material's weights and weighted
            volumes (bonds broken by crack growth: the table before they broke, so that a broken
            bond only drops out of the sums); None: ``neighbours`` itself.
    """

    x: npt.NDArray[np.float64] = field(repr=False)
    ijk: npt.NDArray[np.int64] = field(repr=False)
    volume: npt.NDArray[np.float64] = field(repr=False)
    neighbours: Neighbours = field(repr=False)
    beta: npt.NDArray[np.float64] = field(repr=False)
    weights: npt.NDArray[np.float64] = field(repr=False)
    E: float
    m: float
    dx: float
    surface_method: str = "none"
    surface: npt.NDArray[np.float64] | None = field(default=None, repr=False)
    families: Neighbours | None = field(default=None, repr=False)


@runtime_checkable
class PDOperator(Protocol):
    """A matrix-free K^PD: what the PETSc shell Mat (:func:`.operator.shell_mat`) needs."""

    n: int  #: number of particles (the operator acts on 3n interleaved dofs)

    def apply(self, u: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """K^PD u for an interleaved dof vector u (3N,); returns (3N,)."""
        ...

    def diagonal(self) -> npt.NDArray[np.float64]:
        """Diagonal entries of K^PD (3N,)."""
        ...


@runtime_checkable
class PDAssembly(Protocol):
    """The operators of one PD block, built by a material that does not use the pair stencil.

    Optional member: ``stiffness_without(tied) -> sp.bsr_matrix``, K^PD without the energy of
    the tied layer of a layer tie (``tied``: the particle indices; symmetric positive
    semidefinite, the rigid-body modes in its null space). The coupling uses it where a tie
    drops the bonds among tied particles
    (:meth:`~dolfinx_pdcuf.coupling.hybrid.HybridModel.pd_stiffness`); without it the pair
    blocks of those bonds are taken out of :meth:`stiffness`
    (:func:`~dolfinx_pdcuf.peridynamics.stiffness.remove_bonds_among`), which is right for a
    sum of bond blocks only. LPS: :meth:`~dolfinx_pdcuf.peridynamics.lps.LPSAssembly.stiffness_without`.
    """

    def stiffness(self) -> sp.bsr_matrix:
        """K^PD, symmetric, 3x3 blocks, interleaved dofs ``3 i + c``; rigid-body modes in its null space."""
        ...

    def operator(self, path: str) -> PDOperator:
        """Matrix-free K^PD; ``path`` is the block's request (``"auto"``, ``"fft"``, ``"gather"``)."""
        ...

    def energy_density(self, u: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """Strain energy density of every particle (N,), with ``sum_i W_i V_i = u^T K u / 2``."""
        ...


@runtime_checkable
class PDMaterial(Protocol):
    """What the PD assembly, the lattice tables and the corrections ask of a constitutive model.

    Lengths in the stencil members are in grid units: offsets ``o`` (xi = o dx), horizon
    ``m`` (delta = m dx). ``weights`` are the per-offset bond factors of the lattice level
    (partial volume, shell weights, bulk factor); every member must be consistent with
    :meth:`pair_blocks` (the same kernel). The calibrations of :mod:`.corrections` (bulk
    factor, isotropic shell weights) take :meth:`lattice_moduli` to be linear in ``weights``,
    as it is for bond-based models; the isotropic one also takes the Cauchy relation
    C12 = C44 (it checks it).
    """

    name: str  #: label in messages and tables

    @property
    def poisson_ratio(self) -> float:
        """Poisson ratio of the continuum model (1/4 for any bond-based model)."""
        ...

    def micromodulus(self, E: float, delta: float) -> float:
        """Constant c of the pair kernel ``c xi xi^T / |xi|^3`` for Young's modulus E and horizon delta.

        In grid units (``delta = m``) it is ``c dx^4``. A state-based model gives the
        constant of its pair part.
        """
        ...

    def pair_blocks(
        self, offsets: npt.NDArray[np.int64], weights: npt.NDArray[np.float64], E: float, m: float, dx: float
    ) -> npt.NDArray[np.float64]:
        """Stiffness ``w C(xi) V^2`` of a bond of every offset, (n_off, 3, 3), symmetric positive semidefinite.

        The zero offset gets 0. K^PD has the off-diagonal blocks ``-G_ij B_o`` and the
        diagonal blocks ``sum_j G_ij B_o`` (G: surface factor of the bond).
        """
        ...

    def lattice_moduli(
        self, offsets: npt.NDArray[np.int64], weights: npt.NDArray[np.float64], E: float, m: float
    ) -> tuple[float, float, float]:
        """Cubic constants (C11, C12, C44) of the periodic bulk lattice (Cauchy-Born, exact there)."""
        ...

    def uniaxial_energy_weights(
        self, offsets: npt.NDArray[np.int64], weights: npt.NDArray[np.float64]
    ) -> npt.NDArray[np.float64]:
        """Contribution of each offset to the energy density under a uniaxial strain along x, y, z.

        (n_off, 3), up to one positive factor (the energy surface correction uses ratios
        only); 0 for the zero offset.
        """
        ...

    def assembly(self, stencil: PDStencil) -> PDAssembly | None:
        """The block's operators, or None (the default) to assemble them from :meth:`pair_blocks`."""
        return None


def _norms(offsets: npt.NDArray[np.int64]) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Offsets as floats and their lengths, the zero offset's length set to 1 (its terms vanish)."""
    o = offsets.astype(np.float64)
    n = np.linalg.norm(o, axis=1)
    n[n == 0] = 1.0
    return o, n


@dataclass(frozen=True)
class BondBased(PDMaterial):
    """The linearised prototype microelastic brittle (PMB) model, bond-based PD.

    Silling & Askari, Comput. Struct. 83 (2005) 1526-1535: pair kernel
    ``C(xi) = c xi xi^T / |xi|^3``, micro-modulus ``c = 12 E / (pi delta**4)`` (the continuum
    bulk modulus 2E/3 over the horizon sphere), Poisson ratio fixed at 1/4 (the Cauchy
    relations of a pair potential: C12 = C44, lambda = mu).

    Every member goes through :meth:`micromodulus`, the one place of the constant: a variant
    with another constant overrides it alone; one with an influence function ``omega(|xi|)``
    multiplies ``weights`` by it in :meth:`pair_blocks`, :meth:`lattice_moduli` and
    :meth:`uniaxial_energy_weights` alike (and calibrates :meth:`micromodulus` to it).
    """

    name: ClassVar[str] = "bond-based"

    @property
    def poisson_ratio(self) -> float:
        """1/4."""
        return 0.25

    def micromodulus(self, E: float, delta: float) -> float:
        """``c = 12 E / (pi delta**4)``; in grid units (delta = m) ``c dx**4``."""
        return 12.0 * E / (np.pi * delta**4)

    def pair_blocks(
        self, offsets: npt.NDArray[np.int64], weights: npt.NDArray[np.float64], E: float, m: float, dx: float
    ) -> npt.NDArray[np.float64]:
        """``c w V^2 xi xi^T / |xi|^3``; in grid units (xi = o dx, V = dx^3) ``c dx^4 dx w o o^T / |o|^3``."""
        o, n = _norms(offsets)
        k = self.micromodulus(E, m) * dx * np.asarray(weights, dtype=np.float64) / n**3
        return k[:, None, None] * o[:, :, None] * o[:, None, :]

    def lattice_moduli(
        self, offsets: npt.NDArray[np.int64], weights: npt.NDArray[np.float64], E: float, m: float
    ) -> tuple[float, float, float]:
        """``C11 = (c/2) sum w o_x^4 / |o|^3``, ``C12 = C44 = (c/2) sum w o_x^2 o_y^2 / |o|^3`` (c in grid units).

        From the Cauchy-Born energy density
        ``W = 1/(4 V) sum_j c w_j (xi_j . eps . xi_j)**2 / |xi_j|**3 V**2`` (:mod:`.lattice`).
        """
        o = offsets.astype(np.float64)
        n = np.linalg.norm(o, axis=1)
        nz = n > 0
        o, n, w = o[nz], n[nz], np.asarray(weights, dtype=np.float64)[nz]
        A = float(np.sum(w * o[:, 0] ** 4 / n**3))
        B = float(np.sum(w * o[:, 0] ** 2 * o[:, 1] ** 2 / n**3))
        scale = 0.5 * self.micromodulus(E, m)
        return scale * A, scale * B, scale * B

    def uniaxial_energy_weights(
        self, offsets: npt.NDArray[np.int64], weights: npt.NDArray[np.float64]
    ) -> npt.NDArray[np.float64]:
        """``w o_d^4 / |o|^3`` for d = x, y, z: the energy of a bond under a strain along d, over c/4."""
        o, n = _norms(offsets)
        return np.asarray(weights, dtype=np.float64)[:, None] * o**4 / n[:, None] ** 3


# --------------------------------------------------------------------------- registry
#: Material factories by model name: ``factory(**params) -> PDMaterial``.
_PD_MATERIALS: Registry[Callable[..., PDMaterial]] = Registry(
    "PD material", "dolfinx_pdcuf.peridynamics.material.register_pd_material",
    normalise=lambda k: k.strip().lower())

_MEMBERS: tuple[str, ...] = ("name", "poisson_ratio", "micromodulus", "pair_blocks", "lattice_moduli",
                             "uniaxial_energy_weights", "assembly")


def pd_material_missing_members(obj: object) -> list[str]:
    """The :class:`PDMaterial` members that ``obj`` lacks (empty for a PD material)."""
    return [n for n in _MEMBERS if not hasattr(obj, n)]


def register_pd_material(
    name: str, factory: Callable[..., PDMaterial], replace: bool = False
) -> Callable[..., PDMaterial]:
    """Make a PD constitutive model available by name (case-insensitive) to zones.

    Args:
        name: the model name, e.g. ``"lps"``.
        factory: ``factory(**params)`` returning a :class:`PDMaterial` (the class itself will do).
        replace: allow replacing a registered model (built-ins included).

    Returns:
        The factory (so the function can decorate a class).

    Raises:
        InputError: If the factory is not callable, or the name is malformed or taken.
    """
    if not callable(factory):
        raise InputError(f"register_pd_material: factory {factory!r} for {name!r} is not callable; give a "
                         "PDMaterial class or a function of keyword parameters returning one.")
    return _PD_MATERIALS.register(name, factory, replace=replace)


def unregister_pd_material(name: str) -> None:
    """Remove a registered model (built-ins included; no-op if absent)."""
    _PD_MATERIALS.unregister(name)


def pd_material_names() -> tuple[str, ...]:
    """The registered model names, in registration order (the built-ins first)."""
    return _PD_MATERIALS.names()


def make_pd_material(material: PDMaterial | str | Mapping[str, Any] = DEFAULT_PD_MATERIAL,
                     **params: Any) -> PDMaterial:
    """The PD material of a name, a description or an instance.

    Args:
        material: a registered name (``"bond-based"``, ``"pmb"`` or one added with
            :func:`register_pd_material`), a description ``{"model": name, **params}``, or a
            :class:`PDMaterial` instance (returned as it is).
        params: parameters of the model's factory (with a name only).

    Returns:
        The material.

    Raises:
        InputError: If the name is unknown (the message lists the registered ones), the
            parameters do not fit the factory, or the object is not a PD material.
    """
    if isinstance(material, Mapping):
        spec = dict(material)
        if "model" not in spec:
            raise InputError(f"PD material description {material!r} has no 'model'; give "
                             f"{{'model': name, ...}} with name among {pd_material_names()}.")
        return make_pd_material(spec.pop("model"), **{**spec, **params})
    if isinstance(material, str):
        factory = _PD_MATERIALS.get(material)
        try:
            obj = factory(**params)
        except TypeError as exc:
            raise InputError(f"PD material {material!r}: parameters {sorted(params)} do not fit its factory "
                             f"{getattr(factory, '__name__', factory)!r} ({exc}).") from None
        what = f"PD material {material!r}: its factory returned a {type(obj).__name__},"
    else:
        if params:
            raise InputError(f"make_pd_material: parameters {sorted(params)} given with a material instance; "
                             "pass them to its constructor, or give a registered name.")
        obj = material
        what = f"PD material: got {obj!r} of type {type(obj).__name__},"
    missing = pd_material_missing_members(obj)
    if missing:
        raise InputError(
            f"{what} without {', '.join(missing)}; expected a registered name ({', '.join(pd_material_names())}) "
            "or an object implementing dolfinx_pdcuf.peridynamics.material.PDMaterial (subclass it to inherit "
            "assembly() -> None, or subclass BondBased).")
    return obj


register_pd_material("bond-based", BondBased)
register_pd_material("pmb", BondBased)
