"""Classical cross-section properties and Saint-Venant shear stresses, from dolfinx forms.

Everything is computed on the section's own dolfinx mesh (:attr:`CrossSection.mesh`, or a
submesh of the chosen components): geometric integrals are ufl forms assembled with
:func:`dolfinx.fem.assemble_scalar`, the warping and flexure functions are Lagrange finite
element solutions of Neumann problems on the section (one dof pinned, then shifted to zero
mean), solved through :func:`dolfinx_pdcuf.solvers.solve_linear`.

Conventions (beam axis y, section plane (x, z), (x, y, z) right-handed):

* ``I_xx = int z^2 dA`` (about the x axis), ``I_zz = int x^2 dA`` (about the z axis),
  ``I_xz = int x z dA``, all about the centroid.
* Twist theta about +y: ``u_x = theta y z``, ``u_z = -theta y x``, ``u_y = theta omega(x, z)``;
  shear strains ``gamma_xy = theta (omega_x + z)``, ``gamma_zy = theta (omega_z - x)``.
* Torque ``T = int (z tau_xy - x tau_zy) dA`` (moment about +y), shear forces
  ``V_x = int tau_xy dA``, ``V_z = int tau_zy dA``.

Material data per component, from the 6x6 Voigt stiffness ``C`` (order xx, yy, zz, yz, xz,
xy) and its inverse ``S``: axial modulus ``E = 1 / S_yy,yy``, Poisson ratios
``nu_x = -S_xx,yy / S_yy,yy`` and ``nu_z = -S_zz,yy / S_yy,yy``, shear moduli
``G_xy = C_xy,xy`` and ``G_zy = C_yz,yz`` (couplings beyond these are ignored: exact for
isotropic and for orthotropic materials aligned with the beam axes).
"""

from __future__ import annotations

import weakref
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from dolfinx_pdcuf.errors import InputError, OutsideDomainError
from dolfinx_pdcuf.solvers import solve_linear

__all__ = ["SaintVenantStresses", "SectionProperties", "of_section", "saint_venant_stresses", "section_properties"]


@dataclass(frozen=True)
class SectionProperties:
    """Classical properties of a cross-section (or of some of its components).

    Geometric properties (unweighted):

    Attributes:
        area: A = int dA.
        centroid: (x_c, z_c) = int (x, z) dA / A.
        I_xx: int z^2 dA about the centroid (bending about the x axis).
        I_zz: int x^2 dA about the centroid (bending about the z axis).
        I_xz: int x z dA about the centroid (product of area).
        I_1, I_2: principal second moments, I_1 >= I_2 (eigenvalues of
            [[I_xx, -I_xz], [-I_xz, I_zz]]).
        principal_angle: angle (rad, from +x towards +z, in (-pi/2, pi/2]) of the principal
            axis about which the second moment is I_1 (the strong axis).
        I_p: polar moment I_xx + I_zz about the centroid.
        J: Saint-Venant torsion constant, J = I_p - int (x omega_z - z omega_x) dA with the
            warping function omega of the geometry (unit shear modulus).
        shear_centre: (x_s, z_s), Trefftz's shear centre (the twist centre whose warping
            omega_s does no work with axial strains: int omega_s x = int omega_s z = 0).
        I_w: warping constant int omega_s^2 dA, omega_s the warping about the shear centre,
            normalised to zero mean.
        A_sx, A_sz: shear areas GA_sx / G_ref,xy and GA_sz / G_ref,zy (energy definition, see
            :func:`section_properties`; G_ref,xy and G_ref,zy are the reference component's
            G_xy and G_zy times E_ref / E of that component, both G for isotropic materials).
        k_x, k_z: shear correction factors A_sx / A, A_sz / A.

    Modulus-weighted properties (equal to the geometric ones for one material):

    Attributes:
        reference_modulus: E_ref dividing the E-weighted integrals.
        reference_shear_modulus: G_ref dividing the G-weighted ones: G_xy of the reference
            component times E_ref / E of that component (E_ref / (2 (1 + nu)) if isotropic).
        area_E: int E dA / E_ref.
        centroid_E: int E (x, z) dA / int E dA (the neutral axis of bending).
        I_xx_E, I_zz_E, I_xz_E: E-weighted second moments about centroid_E, over E_ref.
        J_G: torsional stiffness GJ / G_ref, GJ = int (z tau_xy - x tau_zy) dA per unit twist.
        EA, EI_xx, EI_zz, EI_xz, GJ: the stiffnesses themselves (N, N mm^2).
        GA_sx, GA_sz: shear stiffnesses 1 / C_xx, 1 / C_zz (N) of the shear compliance C.
        homogeneous: True when every component has the same material.
        degree: Lagrange degree of the warping and flexure solutions.
    """

    area: float
    centroid: tuple[float, float]
    I_xx: float
    I_zz: float
    I_xz: float
    I_1: float
    I_2: float
    principal_angle: float
    I_p: float
    J: float
    shear_centre: tuple[float, float]
    I_w: float
    A_sx: float
    A_sz: float
    k_x: float
    k_z: float
    reference_modulus: float
    reference_shear_modulus: float
    area_E: float
    centroid_E: tuple[float, float]
    I_xx_E: float
    I_zz_E: float
    I_xz_E: float
    J_G: float
    EA: float
    EI_xx: float
    EI_zz: float
    EI_xz: float
    GJ: float
    GA_sx: float
    GA_sz: float
    homogeneous: bool
    degree: int


def _moduli(C: npt.NDArray[np.float64]) -> tuple[float, float, float, float, float]:
    """(E, nu_x, nu_z, G_xy, G_zy) of a Voigt stiffness (see the module docstring)."""
    C = np.asarray(C, dtype=float)
    S = np.linalg.inv(C)
    E = 1.0 / S[1, 1]
    return float(E), float(-S[0, 1] / S[1, 1]), float(-S[2, 1] / S[1, 1]), float(C[5, 5]), float(C[3, 3])


class _SectionFE:
    """The dolfinx pieces shared by the section problems: (sub)mesh, spaces, moduli per cell."""

    def __init__(self, section, component: str | Sequence[str] | None, degree: int) -> None:
        import ufl
        from dolfinx import fem
        from dolfinx import mesh as dmesh

        if int(degree) != degree or degree < 1:
            raise InputError(f"section properties: degree={degree!r} must be a positive integer (1, 2, 3, ...).")
        self.degree = int(degree)
        names = None if component is None else ([component] if isinstance(component, str) else list(component))
        if names is not None and not names:
            raise InputError("section properties: component=[] selects no cells; pass None for the whole section.")
        cells = section.cells(names)
        if names is None:
            self.mesh = section.mesh
            parent = np.arange(section.num_cells, dtype=np.int32)
        else:
            self.mesh, emap, _, _ = dmesh.create_submesh(section.mesh, 2, cells)
            n = self.mesh.topology.index_map(2).size_local
            parent = np.asarray(emap.sub_topology_to_topology(np.arange(n, dtype=np.int32), False))
        comp_ids = section.cell_component[parent]
        used = sorted(set(comp_ids.tolist()))
        self.components = tuple(section.components[i] for i in used)
        mods = {i: _moduli(section.materials[section.components[i]].C) for i in used}
        Cs = [np.asarray(section.materials[section.components[i]].C, dtype=float) for i in used]
        self.homogeneous = all(np.allclose(c, Cs[0], rtol=1e-12, atol=0.0) for c in Cs[1:])
        self.ref_moduli = mods[used[0]]
        Q = fem.functionspace(self.mesh, ("DG", 0))
        dm = Q.dofmap.list[:, 0]
        self.E, self.nu_x, self.nu_z, self.G_xy, self.G_zy = (fem.Function(Q) for _ in range(5))
        table = np.array([mods.get(i, (0.0,) * 5) for i in range(max(used) + 1)])
        for k, f in enumerate((self.E, self.nu_x, self.nu_z, self.G_xy, self.G_zy)):
            f.x.array[dm] = table[comp_ids, k]
        self.V = fem.functionspace(self.mesh, ("Lagrange", self.degree))
        self.x = ufl.SpatialCoordinate(self.mesh)
        self.dx = ufl.Measure("dx", domain=self.mesh)
        self._K: dict[bool, sp.csr_array] = {}

    def const(self, value: float):
        """A dolfinx Constant (not a literal: forms keep one signature, so the JIT cache is reused)."""
        from dolfinx import fem

        return fem.Constant(self.mesh, float(value))

    def integral(self, expr) -> float:
        """Integral of ``expr`` over the (sub)section, assembled by dolfinx."""
        from dolfinx import fem

        return float(fem.assemble_scalar(fem.form(expr * self.dx)))

    def D(self, weighted: bool):
        """In-plane shear stiffness diag(G_xy, G_zy), or the identity (geometry only)."""
        import ufl

        if not weighted:
            return ufl.Identity(2)
        return ufl.as_matrix([[self.G_xy, 0.0], [0.0, self.G_zy]])

    def solve_neumann(self, weighted: bool, rhs, what: str):
        """Solve int D grad u . grad v dA = rhs(v) for all v: one dof pinned, then zero mean.

        The right-hand side must be compatible (rhs(1) = 0); the pinned dof only fixes the
        constant, which is then removed: u <- u - int u dA / A.
        """
        import ufl
        from dolfinx import fem

        u, v = ufl.TrialFunction(self.V), ufl.TestFunction(self.V)
        if weighted not in self._K:
            a = fem.form(ufl.inner(self.D(weighted) * ufl.grad(u), ufl.grad(v)) * self.dx)
            self._K[weighted] = sp.csr_array(fem.assemble_matrix(a).to_scipy())
            pieces = connected_components(self._K[weighted], directed=False)[0]
            if pieces > 1:
                raise InputError(
                    f"section properties: the cells of components {list(self.components)} form {pieces} "
                    "disconnected pieces; torsion and shear need a connected section. Pass component= "
                    "for one piece (or a set of touching components) at a time.")
        K = self._K[weighted]
        b = fem.assemble_vector(fem.form(rhs(v))).array.copy()
        n = K.shape[0]
        free = np.arange(1, n)
        sol = np.zeros(n)
        sol[free], _ = solve_linear(sp.csr_array(K[free][:, free]), b[free], petsc_options_prefix="pdcuf_section_",
                                    what=what)
        w = fem.Function(self.V)
        w.x.array[:] = sol
        w.x.array[:] -= self.integral(w) / self.integral(1.0)
        return w


def _centred(fe: _SectionFE, c: tuple[float, float]):
    """(x - x_c, z - z_c) as ufl expressions."""
    return fe.x[0] - fe.const(c[0]), fe.x[1] - fe.const(c[1])


def _second_moments(fe: _SectionFE, weight) -> tuple[float, tuple[float, float], float, float, float]:
    """(int w, centroid, int w z^2, int w x^2, int w x z) about the w-weighted centroid."""
    A = fe.integral(weight)
    c = (fe.integral(weight * fe.x[0]) / A, fe.integral(weight * fe.x[1]) / A)  # python floats
    X, Z = _centred(fe, c)
    return A, c, fe.integral(weight * Z * Z), fe.integral(weight * X * X), fe.integral(weight * X * Z)


def _torsion(fe: _SectionFE, weighted: bool, c: tuple[float, float]):
    """Warping function omega (zero mean) and the torsional stiffness per unit twist.

    Solves div(D (grad omega + (z, -x))) = 0 in the section with D (grad omega + (z, -x)) . n = 0
    on its boundary, i.e. Laplace's equation with d omega/dn = x n_z - z n_x (homogeneous
    D), weakly: int D grad omega . grad v dA = -int D (z, -x) . grad v dA. Returns omega and
    int (z tau_xy - x tau_zy) dA for theta = 1 (= J when D = I).
    """
    import ufl

    X, Z = _centred(fe, c)
    D = fe.D(weighted)
    r = ufl.as_vector([Z, -X])
    omega = fe.solve_neumann(weighted, lambda v: -ufl.inner(D * r, ufl.grad(v)) * fe.dx, "section torsion")
    tau = D * (ufl.grad(omega) + r)
    return omega, fe.integral(Z * tau[0] - X * tau[1])


class SaintVenantStresses:
    """Saint-Venant shear stresses of a section for a unit torque and unit shear forces.

    Built by :func:`saint_venant_stresses`. Each field maps section points (n, 2) (x, z) to
    (n, 2) stresses ``[tau_xy, tau_zy]``:

    * :meth:`torque`: uniform torsion, per unit torque T (1/mm^3 for N mm -> MPa):
      tau = D (grad omega + (z, -x)) / GJ, with int (z tau_xy - x tau_zy) dA = 1.
    * :meth:`shear_x`, :meth:`shear_z`: Saint-Venant flexure (linearly varying bending
      moment) per unit shear force (1/mm^2), without twist: int tau_xy dA = 1 (resp.
      int tau_zy dA = 1) and the other force component zero. These fields resolve to a
      force acting at :attr:`flexure_centre`; a shear force V acting at another point
      (x_p, z_p) is ``V_x shear_x + V_z shear_z`` plus the torque field times
      ``T = z_p V_x - x_p V_z - (z_c V_x - x_c V_z)``, (x_c, z_c) = flexure_centre.

    Attributes:
        centroid: modulus-weighted centroid (x, z) the flexure problems use.
        GJ: torsional stiffness (N mm^2) of the section (or components).
        flexure_centre: (x, z) where the resultant of the shear fields acts; with
            ``poisson=False`` (or nu = 0) it is Trefftz's shear centre.
        compliance: (2, 2) shear compliance int tau_i . D^-1 tau_j dA of the unit fields
            (i, j in x, z), the energy the shear areas come from.
        poisson: whether the flexure fields include the Poisson-ratio terms.
    """

    def __init__(self, fe: _SectionFE, tau_T, tau_x, tau_z, GJ: float, centroid: tuple[float, float],
                 flexure_centre: tuple[float, float], compliance: npt.NDArray[np.float64], poisson: bool) -> None:
        from dolfinx import fem, geometry

        self._fe = fe
        self.GJ = GJ
        self.centroid = centroid
        self.flexure_centre = flexure_centre
        self.compliance = compliance
        self.poisson = poisson
        W = fem.functionspace(fe.mesh, ("DG", max(fe.degree, 2), (2,)))
        pts = W.element.interpolation_points
        self._fields = {}
        for name, tau in (("torque", tau_T), ("shear_x", tau_x), ("shear_z", tau_z)):
            f = fem.Function(W)
            f.interpolate(fem.Expression(tau, pts))
            self._fields[name] = f
        lo = fe.mesh.geometry.x[:, :2].min(axis=0)
        hi = fe.mesh.geometry.x[:, :2].max(axis=0)
        self._tol = 1e-9 * float(np.max(hi - lo))
        self._tree = geometry.bb_tree(fe.mesh, 2, padding=self._tol)

    def _eval(self, name: str, points: npt.ArrayLike) -> npt.NDArray[np.float64]:
        from dolfinx import geometry

        p = np.atleast_2d(np.asarray(points, dtype=np.float64))
        if p.ndim != 2 or p.shape[1] != 2:
            raise InputError(f"SaintVenantStresses.{name}: points must have shape (n, 2) (x, z), got {p.shape}.")
        if not np.all(np.isfinite(p)):
            raise InputError(f"SaintVenantStresses.{name}: points contain NaN or infinite coordinates.")
        p3 = np.zeros((p.shape[0], 3))
        p3[:, :2] = p
        cand = geometry.compute_collisions_points(self._tree, p3)
        hits = geometry.compute_colliding_cells(self._fe.mesh, cand, p3)
        offs = hits.offsets
        if np.any(np.diff(offs) == 0):
            bad = p[np.flatnonzero(np.diff(offs) == 0)[:3]]
            raise OutsideDomainError(
                f"SaintVenantStresses.{name}: points {bad.tolist()} lie outside the section (components "
                f"{list(self._fe.components)}); give points of the section plane inside it.")
        cells = hits.array[offs[:-1]]
        return np.asarray(self._fields[name].eval(p3, cells), dtype=float).reshape(-1, 2)

    def torque(self, points: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """(n, 2) [tau_xy, tau_zy] at section points (n, 2) per unit torque about +y."""
        return self._eval("torque", points)

    def shear_x(self, points: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """(n, 2) [tau_xy, tau_zy] at section points (n, 2) per unit shear force V_x (no twist)."""
        return self._eval("shear_x", points)

    def shear_z(self, points: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """(n, 2) [tau_xy, tau_zy] at section points (n, 2) per unit shear force V_z (no twist)."""
        return self._eval("shear_z", points)


def _flexure(fe: _SectionFE, poisson: bool):
    """Unit shear-force stress fields of Saint-Venant flexure (no twist), weighted by the moduli.

    Kinematics of a linearly varying bending moment about the E-weighted centroid, axial
    strain eps_yy = kx(y) x + kz(y) z with k' = (b, c) constant, the Poisson contraction of
    each material (eps_xx = -nu_x eps_yy, eps_zz = -nu_z eps_yy, sigma_xx = sigma_zz = 0) and
    a warping psi(x, z) of u_y: the shear strains are gamma = grad psi - b h_x - c h_z with

        h_x = (nu_x x^2 - nu_z z^2, 2 nu_z x z) / 2,   h_z = (nu_x x z, (nu_z z^2 - nu_x x^2) / 2),

    and axial equilibrium div tau = -E (b x + c z), tau = D gamma, tau . n = 0, reads weakly

        int D grad psi . grad v dA = int E (b x + c z) v dA + int D (b h_x + c h_z) . grad v dA.

    (b, c) follow from the unit force: (V_x, V_z) = [[int E x^2, int E x z], [int E x z, int E z^2]] (b, c).
    For a homogeneous isotropic section this is the exact Saint-Venant flexure solution
    (Timoshenko & Goodier, Theory of Elasticity, ch. 12); ``poisson=False`` drops the h terms
    (the nu = 0 solution). For sections of several materials the Poisson terms are the
    usual engineering approximation (the in-plane stresses they would induce are neglected).
    """
    import ufl

    A_E, cE, Ixx_E, Izz_E, Ixz_E = _second_moments(fe, fe.E)
    X, Z = _centred(fe, cE)
    M = np.array([[Izz_E, Ixz_E], [Ixz_E, Ixx_E]])  # [[int E x^2, int E x z], [int E x z, int E z^2]]
    D = fe.D(True)
    nx, nz = (fe.nu_x, fe.nu_z) if poisson else (0.0, 0.0)
    hx = ufl.as_vector([0.5 * (nx * X * X - nz * Z * Z), nz * X * Z])
    hz = ufl.as_vector([nx * X * Z, 0.5 * (nz * Z * Z - nx * X * X)])
    taus = []
    for V in ((1.0, 0.0), (0.0, 1.0)):
        b, c = (fe.const(t) for t in np.linalg.solve(M, V))
        h = b * hx + c * hz

        def rhs(v, b=b, c=c, h=h):
            return (fe.E * (b * X + c * Z) * v + ufl.inner(D * h, ufl.grad(v))) * fe.dx

        psi = fe.solve_neumann(True, rhs, "section flexure")
        taus.append(D * (ufl.grad(psi) - h))
    return taus, cE


def _build(section, component, degree: int, poisson: bool):
    """Solve the torsion and flexure problems once; the stress fields and what the properties reuse."""
    import ufl

    fe = _SectionFE(section, component, degree)
    A, c, Ixx, Izz, Ixz = _second_moments(fe, 1.0)
    omega_w, GJ = _torsion(fe, True, c)
    X, Z = _centred(fe, c)
    D = fe.D(True)
    tau_T = D * (ufl.grad(omega_w) + ufl.as_vector([Z, -X])) * fe.const(1.0 / GJ)
    (tau_x, tau_z), cE = _flexure(fe, poisson)
    Dinv = ufl.as_matrix([[1.0 / fe.G_xy, 0.0], [0.0, 1.0 / fe.G_zy]])
    Cs = np.array([[fe.integral(ufl.inner(ti, Dinv * tj)) for tj in (tau_x, tau_z)] for ti in (tau_x, tau_z)])
    # resultant location of the unit fields: a force (V_x, V_z) at (x_c, z_c) has moment z_c V_x - x_c V_z
    z_c = fe.integral(fe.x[1] * tau_x[0] - fe.x[0] * tau_x[1])
    x_c = -fe.integral(fe.x[1] * tau_z[0] - fe.x[0] * tau_z[1])
    svs = SaintVenantStresses(fe, tau_T, tau_x, tau_z, GJ, cE, (x_c, z_c), Cs, poisson)
    return fe, svs, (A, c, Ixx, Izz, Ixz), omega_w


def saint_venant_stresses(section, component: str | Sequence[str] | None = None, degree: int = 3,
                          poisson: bool = True) -> SaintVenantStresses:
    """Saint-Venant shear stress fields of a section for a unit torque and unit shear forces.

    Uniform torsion: the warping omega solves div(D (grad omega + (z, -x))) = 0 with
    D (grad omega + (z, -x)) . n = 0 (Saint-Venant; D = diag(G_xy, G_zy) per component), and
    tau = D (grad omega + (z, -x)) / GJ for T = 1. Shear: Saint-Venant flexure under a linearly
    varying bending moment, see :class:`SaintVenantStresses` and the flexure problem in this
    module (exact for a homogeneous isotropic section; ``poisson=False`` is the nu = 0 variant).

    Args:
        section: a :class:`~dolfinx_pdcuf.cuf.section.CrossSection`.
        component: a component name or names (default the whole section); the fields are
            those of these components alone, as a section of their own.
        degree: Lagrange degree of the warping/flexure functions on the section cells. The
            default 3 holds the cubic flexure warping of a rectangle exactly; pointwise
            stresses converge like h^degree (degree 2 on 24 cells across a rectangle: 1e-3).
        poisson: include the Poisson-ratio terms of the flexure solution.

    Returns:
        A :class:`SaintVenantStresses` with ``torque(points)``, ``shear_x(points)``,
        ``shear_z(points)`` -> (n, 2) [tau_xy, tau_zy].
    """
    return _build(section, component, degree, poisson)[1]


def section_properties(section, component: str | Sequence[str] | None = None, degree: int = 2,
                       reference_modulus: float | None = None, poisson: bool = True) -> SectionProperties:
    """Classical properties of a cross-section, computed with dolfinx on its mesh.

    * Geometry: A, centroid, I_xx = int z^2, I_zz = int x^2, I_xz = int x z (about the
      centroid), principal moments and angle, exact on straight-sided cells.
    * Torsion (Saint-Venant): the warping omega solves Laplace's equation with
      d omega / dn = x n_z - z n_x (weak form int grad omega . grad v = -int (z, -x) . grad v),
      zero mean; J = I_p - int (x omega_z - z omega_x) dA (independent of the origin).
    * Shear centre (Trefftz): omega_s = omega + z_s x - x_s z (coordinates about the centroid)
      is the warping for twist about (x_s, z_s); the shear centre makes it orthogonal to x and
      z: [[-I_xz, I_zz], [-I_xx, I_xz]] (x_s, z_s) = -(int omega x, int omega z) (modulus
      weighted when materials differ). I_w = int omega_s^2 dA (zero mean by construction).
    * Shear areas, energy definition (Mason & Herrmann; Gruttmann & Wagner, Comput. Mech. 1999):
      with tau_i the Saint-Venant flexure stresses of a unit shear force V_i (no twist,
      :func:`saint_venant_stresses`), the shear compliance is C_ij = int tau_i . D^-1 tau_j dA
      and A_si = 1 / (G_ref C_ii), k_i = A_si / A (G_ref: G_xy for x, G_zy for z). For a
      rectangle this gives k = 5/6 at nu = 0 (``poisson=False`` forces nu = 0), 6/7 for a
      circle; with nu > 0 it is the energy factor of the exact flexure solution, which
      differs from Cowper's 10 (1 + nu) / (12 + 11 nu) (Cowper averages displacements
      instead of energies).
    * Modulus-weighted: int E dA, the E-centroid, E-weighted second moments about it (divided
      by E_ref), GJ from the torsion problem with D = diag(G_xy, G_zy) per component.

    Args:
        section: a :class:`~dolfinx_pdcuf.cuf.section.CrossSection`.
        component: a component name or names (default the whole section).
        degree: Lagrange degree of the warping and flexure solutions.
        reference_modulus: E_ref of the weighted properties (default: the axial modulus of
            the first selected component); G_ref scales with it.
        poisson: include the Poisson terms in the flexure problem of the shear areas.

    Returns:
        The :class:`SectionProperties`.
    """
    fe, svs, (A, c, Ixx, Izz, Ixz), omega_w = _build(section, component, degree, poisson)
    E0, _, _, G0, G0_z = fe.ref_moduli
    if reference_modulus is None:
        E_ref = float(E0)
    elif np.isfinite(reference_modulus) and reference_modulus > 0:
        E_ref = float(reference_modulus)
    else:
        raise InputError(f"section_properties: reference_modulus={reference_modulus!r} must be a positive number "
                         "(e.g. the Young's modulus of the section's main material) or None.")
    G_ref = float(G0 * E_ref / E0)
    T = np.array([[Ixx, -Ixz], [-Ixz, Izz]])
    lam, vec = np.linalg.eigh(T)
    I_1, I_2 = float(lam[1]), float(lam[0])
    ang = float(np.arctan2(vec[1, 1], vec[0, 1]))
    if ang <= -np.pi / 2 + 1e-12:
        ang += np.pi
    elif ang > np.pi / 2 + 1e-12:
        ang -= np.pi
    if abs(I_1 - I_2) <= 1e-10 * I_1:
        ang = 0.0
    if fe.homogeneous and np.isclose(fe.ref_moduli[3], fe.ref_moduli[4], rtol=1e-12):
        omega, J = omega_w, svs.GJ / G0  # D = G I: the geometric problem scaled by G
    else:
        omega, J = _torsion(fe, False, c)
    # Trefftz shear centre with the E weighting (equal to the geometric one for one material)
    w = fe.E * fe.const(1.0 / E_ref)
    A_E, cE, Ixx_E, Izz_E, Ixz_E = _second_moments(fe, fe.E)
    Xe, Ze = _centred(fe, cE)
    om_e = omega - fe.const(fe.integral(w * omega) / fe.integral(w))
    Sx, Sz = fe.integral(fe.E * om_e * Xe), fe.integral(fe.E * om_e * Ze)
    # omega about (x_s, z_s) relative to the centroid c used in the torsion problem
    M = np.array([[-Ixz_E, Izz_E], [-Ixx_E, Ixz_E]])
    dxs, dzs = (float(t) for t in np.linalg.solve(M, [-Sx, -Sz]))
    xs, zs = c[0] + dxs, c[1] + dzs
    # omega_s = om_e + dz_s x - dx_s z has zero (E-weighted) mean and is orthogonal to x and z
    omega_s = om_e + fe.const(dzs) * Xe - fe.const(dxs) * Ze
    I_w = fe.integral(w * omega_s * omega_s)
    Cs = svs.compliance
    GA_sx, GA_sz = float(1.0 / Cs[0, 0]), float(1.0 / Cs[1, 1])
    A_sx, A_sz = GA_sx / G_ref, GA_sz / float(G0_z * E_ref / E0)
    return SectionProperties(
        area=A, centroid=(float(c[0]), float(c[1])), I_xx=Ixx, I_zz=Izz, I_xz=Ixz, I_1=I_1, I_2=I_2,
        principal_angle=ang, I_p=Ixx + Izz, J=J, shear_centre=(float(xs), float(zs)), I_w=I_w,
        A_sx=A_sx, A_sz=A_sz, k_x=A_sx / A, k_z=A_sz / A,
        reference_modulus=E_ref, reference_shear_modulus=G_ref, area_E=A_E / E_ref,
        centroid_E=(float(cE[0]), float(cE[1])), I_xx_E=Ixx_E / E_ref, I_zz_E=Izz_E / E_ref,
        I_xz_E=Ixz_E / E_ref, J_G=svs.GJ / G_ref, EA=A_E, EI_xx=Ixx_E, EI_zz=Izz_E, EI_xz=Ixz_E, GJ=svs.GJ,
        GA_sx=GA_sx, GA_sz=GA_sz,
        homogeneous=fe.homogeneous, degree=fe.degree,
    )


#: Default-argument results per section, built once (a few small FE solves each); weak keys, so
#: a section that goes away takes its entries with it.
_PER_SECTION: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def of_section(section, what: str = "properties"):
    """The section's :func:`section_properties` (``"properties"``) or :func:`saint_venant_stresses`
    (``"saint-venant"``) with the default arguments, computed once per section and cached.

    Loads (the St-Venant rule of ``ResultantLoad``) and results (``BeamSolution.twist``) call it
    for every use; the section mesh does not change once built.
    """
    build = {"properties": section_properties, "saint-venant": saint_venant_stresses}
    if what not in build:
        raise InputError(f"of_section: what={what!r}; expected 'properties' or 'saint-venant'.")
    cache = _PER_SECTION.setdefault(section, {})
    if what not in cache:
        cache[what] = build[what](section)
    return cache[what]
