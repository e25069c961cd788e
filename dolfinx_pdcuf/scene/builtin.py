"""The built-in scenes S1 bar, S2 I-beam, S3 stiffened panel (docs/scenes.md).

Each factory returns a :class:`~dolfinx_pdcuf.scene.builder.Scene` with its quantities of
interest; the demos, the command line and the tests share them. Units N, mm, MPa.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from dolfinx_pdcuf.cuf.expansions import ExpansionKind, expansion_kind, expansion_names
from dolfinx_pdcuf.cuf.loads import Clamp, FixDofs, SurfaceTraction
from dolfinx_pdcuf.cuf.section import CrossSection
from dolfinx_pdcuf.cuf.shapes import Rect
from dolfinx_pdcuf.errors import InputError
from dolfinx_pdcuf.materials import IsotropicMaterial
from dolfinx_pdcuf.scene.types import BeamPart, PDPart, Scene

__all__ = ["E_PAPER", "SceneCase", "bar_scene", "ibeam_scene", "panel_scene", "solid_section", "SCENES"]

#: The paper's material for FE and PD alike (10 GPa), with nu = 1/4 (bond-based PD).
E_PAPER = 1.0e4


@dataclass(frozen=True)
class SceneCase:
    """A scene and where to read its results.

    Attributes:
        scene: the scene.
        points: named points where -u_z (S2, S3) or u (S1) is reported.
        stress_points: named points where sigma_yy is reported.
    """

    scene: Scene
    points: dict[str, tuple[float, float, float]]
    stress_points: dict[str, tuple[float, float, float]]


def _beam_part(name, sec, kinematics, ends, element, far_kinematics, near_margin) -> BeamPart:
    """One kinematics, or ``kinematics`` near the PD zones and ``far_kinematics`` elsewhere."""
    if far_kinematics is None:
        return BeamPart(name, sec, kinematics, ends, element)
    return BeamPart(name, sec, far_kinematics, ends, element, near_zones=kinematics, near_margin=near_margin)


#: Section elements the built-in scenes can mesh their (rectangle-based) sections with.
_SCENE_ELEMENTS = ("L4", "L9", "L16")


def _kind(kinematics: str) -> ExpansionKind:
    """The registered kind of a kinematics name, with the built-in scenes' message if unknown."""
    try:
        return expansion_kind(kinematics)[0]
    except InputError:
        raise InputError(
            f"kinematics {kinematics!r}: the built-in scenes take TE<N>, L4, L9 or L16, or another registered "
            f"name whose section element is one of those or None (registered: {', '.join(expansion_names())}; "
            "see dolfinx_pdcuf.cuf.expansions.register_expansion).") from None


def _section_element(kinematics: str) -> str:
    el = _kind(kinematics).section_element
    if el is None:
        return "L4"  # any mesh serves: quadrilaterals (exact integrals on rectangles)
    if el in _SCENE_ELEMENTS:
        return el
    raise InputError(f"kinematics {kinematics!r}: the built-in scenes take TE<N>, L4, L9 or L16; {kinematics} "
                     f"needs sections meshed with {el}.")


def _integration_mesh_only(kinematics: str, far_kinematics: str | None) -> bool:
    """Whether no kinematics of the scene is nodal (the section mesh only integrates the terms,
    a coarse one will do: TE).
    """
    return not any(_kind(k).nodal for k in (kinematics, far_kinematics) if k is not None)


def bar_scene(kinematics: str = "L9", m: float = 3.0, dx: float = 1.0, interface: str = "layer",
              layout: str = "node", partial_volume: str = "none", isotropic_calibration: bool = False,
              rigid_section: bool = False, with_pd: bool = True, far_kinematics: str | None = None,
              near_margin: float = 0.0, n_elements: int = 1, nu: float = 0.25, pd_material: Any = "bond-based",
              poisson_mismatch: str = "error") -> SceneCase:
    """S1: bar 10 x 10 x 100 in tension, PD over 40 <= y <= 60, one B2 element per beam.

    Args:
        kinematics: TE<N>, L4 or L9 (one section element covering the section).
        m: PD horizon delta = m dx.
        dx: PD grid spacing.
        interface: PD/FE interface variant, "face", "layer" or "overlap" (see :class:`PDPart`).
        layout: particle layout of the PD zone, "node" (on grid nodes) or "cell" (at cell centres).
        partial_volume: partial-volume rule of the PD bonds, "none" or "linear".
        isotropic_calibration: calibrate the PD micro-moduli so that the bulk lattice is
            isotropic (see :class:`~dolfinx_pdcuf.peridynamics.PDZone`).
        rigid_section: fix the in-plane linear terms of the section (torsion-free here), the
            classical rigid-section beam as a restriction of TE1.
        with_pd: False gives the pure-FE bar.
        far_kinematics: variable kinematics as in :func:`ibeam_scene`: ``kinematics`` near the
            PD zone and this one elsewhere (None: one kinematics).
        near_margin: widening of the PD zone's y-range that gets ``kinematics``, as in
            :func:`ibeam_scene`.
        n_elements: B2 elements per 40 mm beam piece (the paper: 1).
        nu: Poisson ratio of the beam material (default 1/4, the paper's; the PD zones take
            it with a PD material of adjustable nu).
        pd_material: the PD zones' material (:class:`~dolfinx_pdcuf.peridynamics.PDZone`):
            "bond-based" (default; nu = 1/4 only) or "lps" (state-based, any nu), or a
            description ``{"model": ..., ...}``.
        poisson_mismatch: ``PDPart(poisson_mismatch=...)``: "error" (default) or "allow" (build
            a bond-based zone in a beam of nu != 1/4 anyway, the mismatch recorded).
    """
    mat = IsotropicMaterial(E_PAPER, nu)
    sec = CrossSection.rectangle(10.0, 10.0, mat, element=_section_element(kinematics), n=(1, 1),
                                 footprints={"bar_pd": Rect(-5, 5, -5, 5)})
    supports: list = [Clamp(0.0)]
    if rigid_section:
        supports += [FixDofs(y, terms=(1, 2), components=(0, 2)) for y in (0.0, 40.0, 60.0, 100.0)]
    zones = (PDPart("bar_pd", (-5.0, 40.0, -5.0), (5.0, 60.0, 5.0), dx=dx, m=m, layout=layout,
                    partial_volume=partial_volume, isotropic_calibration=isotropic_calibration,
                    interface=interface, material=pd_material, poisson_mismatch=poisson_mismatch),) if with_pd else ()
    if isinstance(n_elements, bool) or not isinstance(n_elements, (int, np.integer)) or n_elements < 1:
        raise InputError(f"bar_scene: n_elements={n_elements!r} must be an integer >= 1.")
    ends = tuple(np.concatenate([np.linspace(0.0, 40.0, n_elements + 1), [60.0],
                                 np.linspace(60.0, 100.0, n_elements + 1)[1:]]))
    scene = Scene((_beam_part("bar", sec, kinematics, ends, "B2", far_kinematics, near_margin),), zones,
                  tuple(supports), (SurfaceTraction(100.0, None, total_force=(0.0, 100.0, 0.0)),), name="S1")
    return SceneCase(scene, {"tip": (0.0, 100.0, 0.0)}, {})


#: S2's I-section (CrossSection.i_section arguments: height, flange width, web and flange
#: thickness) and its load patch (the flange tip: bending + torsion).
IBEAM_DIMENSIONS = (100, 80, 10, 10)
IBEAM_CORNER_PATCH = Rect(30.0, 40.0, 40.0, 50.0)


def ibeam_scene(kinematics: str = "L9", dx: float = 1.0, m: float = 3.0, interface: str = "layer",
                n_elements: int = 10, length: float = 1000.0, with_pd: bool = True,
                le_mesh_size: float = 5.0, far_kinematics: str | None = None, near_margin: float = 0.0,
                load: str = "corner", surface_correction: str = "none", nu: float = 0.25,
                pd_material: Any = "bond-based", poisson_mismatch: str = "error") -> SceneCase:
    """S2: I-section cantilever, bending + torsion, PD "cap" and "arm" over 400 <= y <= 600.

    With dx = 2 the cap's inner edge moves from x = 15 to 16 so that it lies on the grid.

    Args:
        kinematics: section kinematics, TE<N>, L4, L9 or L16 (over the PD zones only when
            ``far_kinematics`` is given).
        dx: PD grid spacing.
        m: PD horizon delta = m dx.
        interface: PD/FE interface variant, "face", "layer" or "overlap" (see :class:`PDPart`).
        n_elements: B4 elements along the beam; they must put element ends at y = 0.4 and
            0.6 ``length``.
        length: length of the cantilever (the PD zones span 0.4-0.6 of it, the load is at its tip).
        with_pd: False gives the pure-FE beam.
        le_mesh_size: section mesh size (a TE-only scene integrates on an L4 mesh of size 10).
        near_margin: widening (length, >= 0) of the PD zones' y-range that gets ``kinematics``.
        far_kinematics: variable kinematics: ``kinematics`` over the PD zones (widened by
            ``near_margin``, out to element ends) and this one elsewhere (None: one kinematics).
        load: ``"corner"`` (the paper's: 100 N down on the flange tip 30 <= x <= 40, bending +
            torsion) or ``"centre"`` (the same force over -5 <= x <= 5 above the web: bending only).
        surface_correction: of the PD zones (:class:`~dolfinx_pdcuf.peridynamics.PDZone`):
            "none" (plain PD, the paper's), "volume" or "energy".
        nu: Poisson ratio of the beam material (default 1/4, the paper's; the PD zones take
            it with a PD material of adjustable nu).
        pd_material: the PD zones' material (:class:`~dolfinx_pdcuf.peridynamics.PDZone`):
            "bond-based" (default; nu = 1/4 only) or "lps" (state-based, any nu), or a
            description ``{"model": ..., ...}``.
        poisson_mismatch: ``PDPart(poisson_mismatch=...)``: "error" (default) or "allow" (build
            a bond-based zone in a beam of nu != 1/4 anyway, the mismatch recorded).
    """
    mat = IsotropicMaterial(E_PAPER, nu)
    x_cap = 15.0 if abs(25.0 / dx - round(25.0 / dx)) < 1e-9 else 16.0
    if load not in ("corner", "centre"):
        raise InputError(f"ibeam_scene: load={load!r}; expected 'corner' (bending + torsion) or 'centre' (bending).")
    patch = IBEAM_CORNER_PATCH if load == "corner" else Rect(-5.0, 5.0, 40.0, 50.0)
    fps = {"cap": Rect(x_cap, 40.0, 40.0, 50.0), "arm": Rect(-5.0, 5.0, 0.0, 12.0), "load": patch}
    el = _section_element(kinematics)
    te_only = _integration_mesh_only(kinematics, far_kinematics)
    sec = CrossSection.i_section(*IBEAM_DIMENSIONS, mat, element=el,
                                 mesh_size=10.0 if el == "L4" and te_only else le_mesh_size,
                                 footprints=fps)
    y0, y1 = 0.4 * length, 0.6 * length
    ends = tuple(np.linspace(0.0, length, n_elements + 1))
    if min(abs(np.asarray(ends) - y0)) > 1e-9 or min(abs(np.asarray(ends) - y1)) > 1e-9:
        raise InputError(f"ibeam_scene: n_elements={n_elements} must put element ends at y = {y0:g} and {y1:g}.")
    pd = dict(m=m, interface=interface, surface_correction=surface_correction, material=pd_material,
              poisson_mismatch=poisson_mismatch)
    zones = (PDPart("cap", (x_cap, y0, 40.0), (40.0, y1, 50.0), dx, **pd),
             PDPart("arm", (-5.0, y0, 0.0), (5.0, y1, 12.0), dx, **pd)) if with_pd else ()
    scene = Scene((_beam_part("ibeam", sec, kinematics, ends, "B4", far_kinematics, near_margin),), zones,
                  (Clamp(0.0),), (SurfaceTraction(length, patch, total_force=(0.0, 0.0, -100.0)),), name="S2")
    return SceneCase(scene, {"A": (0.0, length, 0.0), "B": (40.0, length, 45.0)}, {})


#: S3's section: the skin and the two blade stringers (components of the section).
PANEL_COMPONENTS = {"skin": Rect(-150, 150, 0, 4), "stringers": [Rect(-77, -73, 4, 34), Rect(73, 77, 4, 34)]}
#: S3's load patch: the free corner of the skin at the tip.
PANEL_PATCH = Rect(140.0, 150.0, 0.0, 4.0)


def panel_scene(kinematics: str = "L9", dx: float = 1.0, m: float = 3.0, interface: str = "layer",
                n_elements: int = 6, with_pd: bool = True, le_mesh_size: float = 4.0,
                far_kinematics: str | None = None, near_margin: float = 0.0,
                surface_correction: str = "none", stringer_dx: float | None = None, nu: float = 0.25,
                pd_material: Any = "bond-based", poisson_mismatch: str = "error") -> SceneCase:
    """S3: skin with two blade stringers, PD "skin_pd" (200 <= y <= 400) and "stringer_pd" (100 <= y <= 400).

    ``far_kinematics``, ``near_margin``, ``surface_correction``: as in :func:`ibeam_scene`.
    ``stringer_dx``: grid spacing of the stringer zone (default ``dx``; same m, so its horizon
    scales with it). The 4 mm blade is four particles thick at dx = 1 and six at 2/3: with the
    volume correction, the stringer zone alone moves L9 at B by +1.13 % at dx = 1 and by
    -0.01 % at 2/3. It must divide 4, 30 and 300 (e.g. 2, 1, 2/3, 1/2).
    ``nu``, ``pd_material``, ``poisson_mismatch``: as in :func:`bar_scene`.
    """
    mat = IsotropicMaterial(E_PAPER, nu)
    patch = PANEL_PATCH
    fps = {"skin_pd": Rect(90, 140, 0, 4), "stringer_pd": Rect(-77, -73, 4, 34), "load": patch}
    el = _section_element(kinematics)
    mesh = None if _integration_mesh_only(kinematics, None) and far_kinematics is None else le_mesh_size
    sec = CrossSection.from_shapes(PANEL_COMPONENTS, {"skin": mat, "stringers": mat}, element=el, mesh_size=mesh,
                                   footprints=fps)
    L = 600.0
    ends = tuple(np.linspace(0.0, L, n_elements + 1))
    for v in (100.0, 200.0, 400.0):
        if min(abs(np.asarray(ends) - v)) > 1e-9:
            raise InputError(f"panel_scene: n_elements={n_elements} must put element ends at y = 100, 200, 400.")
    pd = dict(m=m, interface=interface, surface_correction=surface_correction, material=pd_material,
              poisson_mismatch=poisson_mismatch)
    zones = (PDPart("skin_pd", (90.0, 200.0, 0.0), (140.0, 400.0, 4.0), dx, **pd),
             PDPart("stringer_pd", (-77.0, 100.0, 4.0), (-73.0, 400.0, 34.0),
                    dx if stringer_dx is None else stringer_dx, **pd)) if with_pd else ()
    scene = Scene((_beam_part("panel", sec, kinematics, ends, "B4", far_kinematics, near_margin),), zones,
                  (Clamp(0.0),), (SurfaceTraction(L, patch, total_force=(0.0, 0.0, -100.0)),), name="S3")
    return SceneCase(scene, {"A": (150.0, L, 2.0), "B": (-150.0, L, 2.0)}, {"C": (75.0, 100.0, 34.0)})


def solid_section(scene: str, mesh_size: float, nu: float = 0.25) -> CrossSection:
    """The whole section of S2 (``"ibeam"``) or S3 (``"panel"``) for the 3D solid reference:
    L4 quadrilaterals of size ``mesh_size``, the corner load patch as a footprint (so that the
    traction has a face of its own), no PD footprints; material E = :data:`E_PAPER` and ``nu``.
    """
    mat = IsotropicMaterial(E_PAPER, nu)
    if scene == "ibeam":
        return CrossSection.i_section(*IBEAM_DIMENSIONS, mat, element="L4", mesh_size=mesh_size,
                                      footprints={"load": IBEAM_CORNER_PATCH})
    if scene == "panel":
        return CrossSection.from_shapes(PANEL_COMPONENTS, {"skin": mat, "stringers": mat}, element="L4",
                                        mesh_size=mesh_size, footprints={"load": PANEL_PATCH})
    raise InputError(f"solid_section: scene={scene!r}; expected 'ibeam' or 'panel' (the bar's section is "
                     "CrossSection.rectangle(10, 10, ...)).")


#: Built-in scenes by name (the command line's choices).
SCENES = {"bar": bar_scene, "ibeam": ibeam_scene, "panel": panel_scene}
