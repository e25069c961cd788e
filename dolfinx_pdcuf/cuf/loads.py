"""Plain descriptions of supports and loads of a scene (frozen dataclasses).

They say *what* is applied; the model turns them into constrained dofs and consistent
nodal load vectors (docs/method/cuf.md: F_{tau i} = F_tau(x, z) N_i(y) P for a point load,
int F_tau t dOmega for a traction, int int F_tau N_i b for a body force).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from dolfinx_pdcuf.cuf.shapes import Rect
from dolfinx_pdcuf.errors import InputError

__all__ = [
    "BodyForce",
    "Clamp",
    "FixDofs",
    "LateralTraction",
    "PointForce",
    "ResultantLoad",
    "RigidEnd",
    "SurfaceTraction",
    "Symmetry",
    "VaryingTraction",
    "face_moments",
    "rigid_traction",
]


def _vec3(v, what: str) -> tuple[float, float, float]:
    a = np.asarray(v, dtype=float).ravel()
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise InputError(f"{what}: expected three finite components (x, y, z), got {v!r}.")
    return (float(a[0]), float(a[1]), float(a[2]))


@dataclass(frozen=True)
class Clamp:
    """All displacements of the section at axial position ``y`` are zero (a fully clamped section)."""

    y: float
    beam: str | None = None

    def __post_init__(self) -> None:
        if not np.isfinite(self.y):
            raise InputError(f"Clamp: y = {self.y!r} must be a finite number.")


@dataclass(frozen=True)
class FixDofs:
    """Chosen generalised dofs u_{tau i c} = 0 at the axial node at ``y``.

    Args:
        y: axial node position.
        terms: expansion term indices (None: all).
        components: displacement components 0, 1, 2 = x, y, z (None: all).
        beam: beam name (None: the beam whose range holds y).
    """

    y: float
    terms: tuple[int, ...] | None = None
    components: tuple[int, ...] | None = None
    beam: str | None = None

    def __post_init__(self) -> None:
        if self.components is not None and not set(self.components) <= {0, 1, 2}:
            raise InputError(f"FixDofs: components {self.components} must be among 0, 1, 2 (x, y, z).")


@dataclass(frozen=True)
class Symmetry:
    """Symmetry plane ``plane = value`` for plane in "x", "z" (planes of every section) or "y"
    (a cross-section plane).

    The normal displacement is odd about the plane, the in-plane ones even (a frictionless
    roller). Beams: for "y" the axial component of the whole section at the node at
    ``value`` is fixed; for "x"/"z" with Lagrange expansions the normal component of the
    section nodes on the plane, with Taylor expansions the terms of the wrong parity, which
    needs the plane through the centre of the Taylor terms (the section's bounding-box
    centre). 3D solids: the normal component of the mesh nodes on the plane.
    """

    plane: str
    value: float = 0.0
    beam: str | None = None

    def __post_init__(self) -> None:
        if self.plane not in ("x", "y", "z"):
            raise InputError(f"Symmetry: plane={self.plane!r}; expected 'x', 'y' or 'z' (the plane's normal).")
        if not np.isfinite(self.value):
            raise InputError(f"Symmetry: value = {self.value!r} must be a finite number.")


@dataclass(frozen=True)
class PointForce:
    """Force ``force`` at the point ``point`` = (x, y, z)."""

    point: tuple[float, float, float]
    force: tuple[float, float, float]

    def __post_init__(self) -> None:
        object.__setattr__(self, "point", _vec3(self.point, "PointForce.point"))
        object.__setattr__(self, "force", _vec3(self.force, "PointForce.force"))


@dataclass(frozen=True)
class SurfaceTraction:
    """Uniform traction on a patch of the section plane at ``y`` (an end face of a beam).

    Give either ``traction`` (force per area) or ``total_force`` (spread uniformly over the
    patch area that lies in the section). For the 3D solid the patch should conform to the
    section mesh (make it a footprint): the solid loads the end-face facets inside it.

    Args:
        y: the axial position of the face (None: the free end, the largest y of the body).
        patch: the patch (None: the whole section).
    """

    y: float | None = None
    patch: Rect | None = None
    traction: tuple[float, float, float] | None = None
    total_force: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        if (self.traction is None) == (self.total_force is None):
            raise InputError("SurfaceTraction: give exactly one of traction=(tx, ty, tz) or total_force=(Fx, Fy, Fz).")
        if self.patch is not None and not isinstance(self.patch, Rect):
            raise InputError(f"SurfaceTraction: patch must be a Rect (x0, x1, z0, z1) or None, got {self.patch!r}.")
        if self.traction is not None:
            object.__setattr__(self, "traction", _vec3(self.traction, "SurfaceTraction.traction"))
        if self.total_force is not None:
            object.__setattr__(self, "total_force", _vec3(self.total_force, "SurfaceTraction.total_force"))


@dataclass(frozen=True)
class LateralTraction:
    """Uniform traction on a lateral face: the section boundary segment p0-p1 times [y0, y1]."""

    p0: tuple[float, float]
    p1: tuple[float, float]
    y0: float
    y1: float
    traction: tuple[float, float, float]

    def __post_init__(self) -> None:
        object.__setattr__(self, "traction", _vec3(self.traction, "LateralTraction.traction"))
        if not self.y1 > self.y0:
            raise InputError(f"LateralTraction: need y1 > y0, got [{self.y0}, {self.y1}].")


@dataclass(frozen=True)
class BodyForce:
    """Uniform body force ``b`` (force per volume) over the beams (or over one named beam),
    on all section components or on the named ones.
    """

    b: tuple[float, float, float]
    beam: str | None = None
    components: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "b", _vec3(self.b, "BodyForce.b"))
        if self.components is not None:
            object.__setattr__(self, "components", tuple(self.components))


def _point2(v, what: str) -> tuple[float, float] | None:
    if v is None:
        return None
    a = np.asarray(v, dtype=float).ravel()
    if a.shape != (2,) or not np.all(np.isfinite(a)):
        raise InputError(f"{what}: expected the section coordinates (x, z) of a point (two finite numbers), got {v!r}.")
    return (float(a[0]), float(a[1]))


def _patch(v, what: str) -> None:
    if v is not None and not isinstance(v, Rect):
        raise InputError(f"{what}: patch must be a Rect (x0, x1, z0, z1) or None (the whole face), got {v!r}.")


def _y_or_none(v, what: str) -> None:
    if v is not None and not np.isfinite(v):
        raise InputError(f"{what}: y = {v!r} must be a finite number or None (the free end).")


#: Rules that spread a :class:`ResultantLoad` over its face.
RESULTANT_RULES = ("rigid", "saint-venant")

def _saint_venant(section):
    """The section's St-Venant stress fields (built once per section)."""
    from dolfinx_pdcuf.cuf.properties import of_section

    return of_section(section, "saint-venant")


@dataclass(frozen=True)
class ResultantLoad:
    """Force and moment about a named point, spread over an end face (or a patch of it).

    The structural engineer's end load: ``force`` = (Fx, Fy, Fz) and ``moment`` =
    (Mx, My, Mz) about the point (x, z) = ``point`` of the face plane y (the point may lie
    outside the material: a shear centre, a bolt axis). My is the torque about the beam axis.

    Rule ``"rigid"`` (the distributing coupling of an RBE3 element with area weights): the
    traction is the field of least L2 norm whose resultant force and moment about the point
    are the given ones. Its Lagrange conditions make it a combination of the face's six rigid
    motions about the point (docs/method/cuf.md, "Loads and supports"),

        t(x, z) = sum_k lambda_k psi_k(x, z),  psi = (e_x, e_y, e_z, e_x x r, e_y x r, e_z x r),
        r = (x - x_p, 0, z - z_p),  sum_l (int psi_k . psi_l dA) lambda_l = (F, M)_k,

    i.e. a uniform shear plus a rotational shear field for (Fx, Fz, My) and the linear normal
    stress of beam theory for (Fy, Mx, Mz). t is linear in (x, z), so a quadrature exact for
    linear x basis products reproduces the resultant to round-off; the work of the consistent
    load on a rigid motion (t, theta) about the point is F . t + M . theta.

    Rule ``"saint-venant"`` (whole faces only): the shear forces and the torque are carried by
    the Saint-Venant shear stresses of the section
    (:func:`~dolfinx_pdcuf.cuf.properties.saint_venant_stresses`: flexure fields of unit V_x,
    V_z resolving at the flexure centre c, and the torsion field of unit torque),

        (t_x, t_z) = F_x tau^x + F_z tau^z + T tau^T,   T = M_y + z_p F_x - x_p F_z - (z_c F_x - x_c F_z),

    and the axial force and bending moments by the linear normal stress. The normal part and
    the (small) discretisation error of the shear fields' resultant are the rigid rule applied
    to the remainder ``(F, M) - resultant(tau)``, so the resultant is again exact to round-off.

    Args:
        y: the face's axial position (None: the free end, the largest y of the body).
        force: resultant force (Fx, Fy, Fz).
        moment: resultant moment (Mx, My, Mz) about the point.
        point: (x, z) of the moment's reference point (None: the centroid of the loaded area).
        patch: part of the face that carries the load (None: the whole face).
        rule: how the resultant is spread: ``"rigid"`` or ``"saint-venant"`` (see above).
    """

    y: float | None = None
    force: tuple[float, float, float] = (0.0, 0.0, 0.0)
    moment: tuple[float, float, float] = (0.0, 0.0, 0.0)
    point: tuple[float, float] | None = None
    patch: Rect | None = None
    rule: str = "rigid"

    def __post_init__(self) -> None:
        _y_or_none(self.y, "ResultantLoad")
        object.__setattr__(self, "force", _vec3(self.force, "ResultantLoad.force"))
        object.__setattr__(self, "moment", _vec3(self.moment, "ResultantLoad.moment"))
        object.__setattr__(self, "point", _point2(self.point, "ResultantLoad.point"))
        _patch(self.patch, "ResultantLoad")
        if self.rule not in RESULTANT_RULES:
            raise InputError(
                f"ResultantLoad: rule={self.rule!r}; expected one of {RESULTANT_RULES} (\"rigid\": the RBE3-like "
                "least-norm traction, linear over the face; \"saint-venant\": the section's shear stresses).")
        if self.rule == "saint-venant" and self.patch is not None:
            raise InputError(
                "ResultantLoad: rule='saint-venant' spreads the load over the whole face (the Saint-Venant stresses "
                f"belong to the section), but patch={self.patch} was given; drop the patch or use rule='rigid'.")

    def shear_field(self, section) -> Callable[[npt.NDArray[np.float64]], npt.NDArray[np.float64]] | None:
        """The Saint-Venant part of the traction as a callable xz (n, 2) -> (n, 3); None for the rigid rule.

        Args:
            section: the :class:`~dolfinx_pdcuf.cuf.section.CrossSection` of the face.
        """
        if self.rule != "saint-venant":
            return None
        sv = _saint_venant(section)
        Fx, _, Fz = self.force
        px, pz = section.centroid if self.point is None else self.point
        xc, zc = sv.flexure_centre
        T = self.moment[1] + pz * Fx - px * Fz - (zc * Fx - xc * Fz)

        def field(xz: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
            p = np.asarray(xz, dtype=float).reshape(-1, 2)
            tau = np.zeros((p.shape[0], 2))
            for amp, fn in ((Fx, sv.shear_x), (Fz, sv.shear_z), (T, sv.torque)):
                if amp != 0.0:
                    tau += amp * fn(p)
            return np.column_stack([tau[:, 0], np.zeros(p.shape[0]), tau[:, 1]])

        return field

    def traction_at(self, xz: npt.ArrayLike, weights: npt.ArrayLike, section=None) -> npt.NDArray[np.float64]:
        """(n, 3) traction at quadrature points ``xz`` (n, 2) of the loaded area (weights (n,)).

        Args:
            xz: the points.
            weights: their quadrature weights.
            section: the face's section (needed by the "saint-venant" rule only).
        """
        xz = np.asarray(xz, dtype=float).reshape(-1, 2)
        w = np.asarray(weights, dtype=float).ravel()
        if self.rule == "saint-venant" and section is None:
            raise InputError("ResultantLoad.traction_at: rule='saint-venant' needs the section.")
        field = self.shear_field(section) if section is not None else None
        base = np.zeros((xz.shape[0], 3)) if field is None else field(xz)
        px, pz = face_moments(xz, w)[1:3] / w.sum() if self.point is None else self.point
        if field is not None and self.point is None:
            px, pz = section.centroid
        Fb, Mb = face_resultant(xz, w, base, (px, pz))
        lam, p = rigid_traction(face_moments(xz, w), np.asarray(self.force) - Fb, np.asarray(self.moment) - Mb,
                                (px, pz))
        return base + _rigid_fields(xz[:, 0] - p[0], xz[:, 1] - p[1]) @ lam


def face_resultant(xz: npt.ArrayLike, weights: npt.ArrayLike, t: npt.ArrayLike, point: tuple[float, float],
                   ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Resultant force int t dA and moment int r x t dA about (x_p, z_p) of a face traction (quadrature)."""
    p = np.asarray(xz, dtype=float).reshape(-1, 2)
    w = np.asarray(weights, dtype=float).ravel()
    t = np.asarray(t, dtype=float).reshape(-1, 3)
    r = np.column_stack([p[:, 0] - point[0], np.zeros(p.shape[0]), p[:, 1] - point[1]])
    return w @ t, w @ np.cross(r, t)


def face_moments(xz: npt.ArrayLike, weights: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Raw area moments (A, int x, int z, int x^2, int x z, int z^2) of a quadrature (xz, w)."""
    p = np.asarray(xz, dtype=float).reshape(-1, 2)
    w = np.asarray(weights, dtype=float).ravel()
    x, z = p[:, 0], p[:, 1]
    return np.array([w.sum(), w @ x, w @ z, w @ (x * x), w @ (x * z), w @ (z * z)])


def _rigid_fields(dx: npt.NDArray[np.float64], dz: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """(n, 3, 6) the face's rigid motions psi_k about the point at offsets (dx, dz)."""
    n = dx.size
    P = np.zeros((n, 3, 6))
    P[:, 0, 0] = P[:, 1, 1] = P[:, 2, 2] = 1.0
    P[:, 1, 3] = -dz          # e_x x r
    P[:, 0, 4], P[:, 2, 4] = dz, -dx   # e_y x r
    P[:, 1, 5] = dx           # e_z x r
    return P


def rigid_traction(
    moments: npt.ArrayLike, force: npt.ArrayLike, moment: npt.ArrayLike, point: tuple[float, float] | None,
) -> tuple[npt.NDArray[np.float64], tuple[float, float]]:
    """Coefficients lambda (6,) of the rigid-rule traction t = sum_k lambda_k psi_k (see :class:`ResultantLoad`).

    Args:
        moments: raw area moments of the loaded area (:func:`face_moments`).
        force: the resultant force (Fx, Fy, Fz).
        moment: the resultant moment (Mx, My, Mz) about the point.
        point: (x, z) of the reference point (None: the centroid).

    Returns:
        lambda and the reference point used. The traction at (x, z) is
        ``(l0 + l4 dz, l1 - l3 dz + l5 dx, l2 - l4 dx)`` with (dx, dz) = (x - x_p, z - z_p).

    Raises:
        InputError: the loaded area is empty or degenerate (its Gram matrix is singular).
    """
    A, Sx, Sz, Ixx, Ixz, Izz = (float(m) for m in moments)
    if not A > 0:
        raise InputError(f"ResultantLoad: the loaded area is {A:g}; the patch does not overlap the face.")
    px, pz = (Sx / A, Sz / A) if point is None else point
    # moments about the point
    mx, mz = Sx - px * A, Sz - pz * A
    mxx = Ixx - 2 * px * Sx + px * px * A
    mzz = Izz - 2 * pz * Sz + pz * pz * A
    mxz = Ixz - px * Sz - pz * Sx + px * pz * A
    G = np.zeros((6, 6))
    G[0, 0] = G[1, 1] = G[2, 2] = A
    G[0, 4] = G[4, 0] = mz
    G[2, 4] = G[4, 2] = -mx
    G[4, 4] = mxx + mzz
    G[1, 3] = G[3, 1] = -mz
    G[1, 5] = G[5, 1] = mx
    G[3, 3], G[5, 5] = mzz, mxx
    G[3, 5] = G[5, 3] = -mxz
    ell = np.sqrt(max(mxx + mzz, 1e-300) / A)  # scale the rotations to length units
    D = np.array([1.0, 1.0, 1.0, 1.0 / ell, 1.0 / ell, 1.0 / ell])
    Gs = D[:, None] * G * D[None, :]
    rhs = np.concatenate([np.asarray(force, dtype=float), np.asarray(moment, dtype=float)]) * D
    ev = np.linalg.eigvalsh(Gs)
    if not ev[0] > 1e-12 * ev[-1]:
        raise InputError(
            "ResultantLoad: the loaded area is degenerate (a line or a point: it cannot carry every moment); "
            "load a patch with extent in both x and z.")
    return D * np.linalg.solve(Gs, rhs), (float(px), float(pz))


@dataclass(frozen=True)
class VaryingTraction:
    """A traction that varies over an end-face patch: ``traction(x, z) -> (n, 3)`` force per area.

    The beam integrates it with the section quadrature (patch cells clipped, triangle Gauss
    rules of degree ``degree`` + the expansion's), exact for tractions polynomial of degree
    ``degree`` on each cell; the 3D solid interpolates it in its displacement space (exact
    up to the solid's degree, quadratic by default).

    Args:
        traction: vectorised callable of the section coordinates, arrays x (n,) and z (n,),
            returning an (n, 3) array (tx, ty, tz).
        y: the face's axial position (None: the free end).
        patch: part of the face (None: the whole face).
        degree: polynomial degree of the traction (quadrature order).
    """

    traction: Callable[[npt.NDArray[np.float64], npt.NDArray[np.float64]], npt.NDArray[np.float64]]
    y: float | None = None
    patch: Rect | None = None
    degree: int = 2

    def __post_init__(self) -> None:
        if not callable(self.traction):
            raise InputError(
                f"VaryingTraction: traction must be a callable (x, z) -> (n, 3) array, got {self.traction!r}; "
                "for a uniform traction use SurfaceTraction.")
        _y_or_none(self.y, "VaryingTraction")
        _patch(self.patch, "VaryingTraction")
        if int(self.degree) != self.degree or self.degree < 0:
            raise InputError(f"VaryingTraction: degree = {self.degree!r}, expected an integer >= 0.")

    def values(self, xz: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """(n, 3) traction at section points ``xz`` (n, 2), checked."""
        p = np.asarray(xz, dtype=float).reshape(-1, 2)
        t = np.asarray(self.traction(p[:, 0], p[:, 1]), dtype=float)
        if t.shape != (p.shape[0], 3) or not np.all(np.isfinite(t)):
            raise InputError(
                f"VaryingTraction: traction(x, z) at {p.shape[0]} points returned shape {t.shape} (or non-finite "
                f"values); expected ({p.shape[0]}, 3) finite values.")
        return t


@dataclass(frozen=True)
class RigidEnd:
    """The section at ``y`` moves as a rigid body (an RBE2 element: 6 dofs of a reference point).

    ``fixed=True`` clamps the rigid motion (the face neither moves nor warps: for beams and
    the solid the same as :class:`Clamp`). ``fixed=False`` leaves the six rigid dofs free: the
    face stays plane and undistorted, and loads at y (e.g. a :class:`ResultantLoad` about
    ``point``) act through it. Beams constrain every dof of the section's axial node to the
    span of the six rigid motions about the point (master-slave elimination as the joints:
    with TE the terms of order >= 2 and the non-rigid linear terms vanish, with LE every
    section node follows the reference point).

    Args:
        y: the section.
        point: (x, z) of the reference point (None: the section centroid). It only sets where
            the rigid rotation is measured; the constraint is the same for every point.
        fixed: clamp the rigid motion.
        beam: beam name (None: the beams at y).
    """

    y: float
    point: tuple[float, float] | None = None
    fixed: bool = False
    beam: str | None = None

    def __post_init__(self) -> None:
        if self.y is None or not np.isfinite(self.y):
            raise InputError(f"RigidEnd: y = {self.y!r} must be a finite number (the axial position of the face).")
        object.__setattr__(self, "point", _point2(self.point, "RigidEnd.point"))
        object.__setattr__(self, "fixed", bool(self.fixed))
