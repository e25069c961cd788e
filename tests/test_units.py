"""Unit independence: the same model in m, mm and um gives the same dimensionless answers.

Source: dimensional analysis. With lengths scaled by s (mm -> m: s = 1e-3, mm -> um: s = 1e3)
and forces by f, moduli scale by f / s^2 and displacements by s, so u / L is unchanged; any
check with an absolute tolerance (a free-motion test, a length snap, a planarity test) breaks
this. The models are the package's S1 bar (10 x 10 x 100 mm, PD over 40 <= y <= 60) and a
clamped 1 x 1 x L cantilever.
"""

from __future__ import annotations

import numpy as np
import pytest
from mpi4py import MPI

import dolfinx_pdcuf as pc
from dolfinx_pdcuf.errors import InputError, SingularSystemError
from dolfinx_pdcuf.scene.builder import build
from dolfinx_pdcuf.scene.types import BeamPart, PDPart, Scene

pytestmark = pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="serial section/beam objects")

#: (length factor s from mm, force factor f from N): m with kN, mm with N, um with mN.
UNITS = {"m": (1e-3, 1e-3), "mm": (1.0, 1.0), "um": (1e3, 1e3)}
E_MM, NU = 7.0e4, 0.3


def _cantilever(s: float, f: float, kin: str, length: float = 100.0, supports=None) -> float:
    """Tip deflection / length of a clamped a x a x L cantilever (a = 10 mm) under a tip shear of 1 N."""
    mat = pc.IsotropicMaterial(E_MM * f / s**2, NU)
    el = kin if kin.startswith("L") else "L4"
    sec = pc.CrossSection.rectangle(10.0 * s, 10.0 * s, mat, element=el, n=(2, 2))
    L = length * s
    b = pc.Beam(sec, kin, pc.AxialMesh.uniform(0.0, L, 4, "B4"))
    sup = [pc.Clamp(0.0)] if supports is None else supports
    m = pc.BeamModel([b], sup, [pc.SurfaceTraction(L, None, total_force=(0.0, 0.0, -1.0 * f))])
    return float(-m.solve().displacement([[0.0, L, 0.0]])[0, 2]) / L


@pytest.mark.parametrize("kin", ["TE2", "L9"])
def test_cantilever_same_in_m_mm_um(kin):
    """u_tip / L agrees to 1e-10 in the three unit systems (and is Timoshenko's within 2 %)."""
    vals = {u: _cantilever(s, f, kin) for u, (s, f) in UNITS.items()}
    for u in ("m", "um"):
        assert vals[u] == pytest.approx(vals["mm"], rel=1e-10)
    G = E_MM / (2 * (1 + NU))
    k = 10 * (1 + NU) / (12 + 11 * NU)
    timo = (100.0**3 / (3 * E_MM * 1e4 / 12) + 100.0 / (k * G * 100.0)) / 100.0
    assert vals["mm"] == pytest.approx(timo, rel=2e-2)


@pytest.mark.parametrize("slenderness", [1e3, 1e4])
def test_slender_cantilever_supported_in_every_unit(slenderness):
    """A clamped cantilever of slenderness L / a = 1e3, 1e4 (was refused as singular in mm at 1e4,
    and any model scaled up by 1e6) solves in every unit system, u / L to 1e-5 of each other
    (the condition number grows as (L / a)^4, so round-off sets this tolerance, not units:
    measured 1.4e-6 at L / a = 1e4), and is Euler-Bernoulli's F L^3 / (3 C_yy I) within 0.1 %:
    TE1 with the full 3D law bends with C_yy = E (1 - nu) / ((1 + nu)(1 - 2 nu)) (Poisson locking).
    """
    vals = [_cantilever(s, f, "TE1", length=10.0 * slenderness) for s, f in UNITS.values()]
    np.testing.assert_allclose(vals, vals[1], rtol=1e-5)
    scaled = _cantilever(1e6, 1.0, "TE1", length=10.0 * slenderness)
    assert scaled == pytest.approx(vals[1], rel=1e-5)
    L = 10.0 * slenderness
    C_yy = E_MM * (1 - NU) / ((1 + NU) * (1 - 2 * NU))
    assert vals[1] == pytest.approx(L**2 / (3 * C_yy * 1e4 / 12), rel=1e-3)


@pytest.mark.parametrize("unit", list(UNITS))
def test_free_motions_named_the_same_in_every_unit(unit):
    """Supports that leave motions free are refused with the same diagnosis in every unit."""
    s, f = UNITS[unit]
    with pytest.raises(SingularSystemError, match=r"2 rigid-body motion\(s\) free \(translation along x, "
                                                  r"translation along z\)"):
        _cantilever(s, f, "TE2", supports=[pc.FixDofs(0.0, components=(1,)), pc.FixDofs(0.0, terms=(1, 2))])


@pytest.mark.parametrize("unit", list(UNITS))
def test_degenerate_element_refused_in_every_unit(unit):
    """An element 1e-9 of the beam length long is refused in every unit, with the same ratio."""
    s, _ = UNITS[unit]
    with pytest.raises(InputError, match=r"has length [0-9.e+-]+, 1e-09 of the beam length"):
        pc.AxialMesh((0.0, 50.0 * s, (50.0 + 1e-7) * s, 100.0 * s))


@pytest.mark.parametrize("unit", list(UNITS))
def test_polygon_checks_in_every_unit(unit):
    """A self-intersecting polygon is refused and a finely sampled circle meshes to the shoelace
    area, in every unit (the tolerances are relative to the polygon's size).
    """
    s, _ = UNITS[unit]
    with pytest.raises(InputError, match="self-intersecting"):
        pc.Polygon(((0, 0), (s, s), (s, 0), (0, s)))
    t = np.linspace(0, 2 * np.pi, 300, endpoint=False)
    v = np.column_stack([np.cos(t), np.sin(t)]) * 5.0 * s
    sec = pc.CrossSection.from_shapes({"a": pc.Polygon(tuple(map(tuple, v)))},
                                      {"a": pc.IsotropicMaterial(1.0, 0.3)}, element="L9")
    area = 0.5 * abs(np.dot(v[:, 0], np.roll(v[:, 1], -1)) - np.dot(np.roll(v[:, 0], -1), v[:, 1]))
    assert sec.area() == pytest.approx(area, rel=1e-10)


def _bar(s: float, f: float) -> float:
    """S1-type bar with a PD zone (face interface, TE1, dx = 2.5 mm, m = 2): u_y(tip) / L."""
    E = 1.0e4 * f / s**2
    mat = pc.IsotropicMaterial(E, 0.25)
    sec = pc.CrossSection.rectangle(10 * s, 10 * s, mat, element="L4", n=(1, 1),
                                    footprints={"z": pc.Rect(-5 * s, 5 * s, -5 * s, 5 * s)})
    sc = Scene((BeamPart("bar", sec, "TE1", (0, 40 * s, 60 * s, 100 * s), "B2"),),
               (PDPart("z", (-5 * s, 40 * s, -5 * s), (5 * s, 60 * s, 5 * s), 2.5 * s, E, m=2, layout="node",
                       interface="face"),),
               (pc.Clamp(0.0),), (pc.SurfaceTraction(100 * s, None, total_force=(0, 100 * f, 0)),))
    sol = build(sc).solve()
    return float(sol.fe.displacement([[0.0, 100 * s, 0.0]])[0, 1]) / (100 * s)


def test_coupled_bar_same_in_m_mm_um():
    """The PD-coupled bar gives the same u_y / L to 1e-10 in m, mm and um, and is within 10 % of
    the FE bar's F L / (E A) (the PD zone's lattice stiffness differs from the continuum's).
    """
    vals = {u: _bar(s, f) for u, (s, f) in UNITS.items()}
    for u in ("m", "um"):
        assert vals[u] == pytest.approx(vals["mm"], rel=1e-10)
    assert vals["mm"] == pytest.approx(100.0 / (1e4 * 100.0), rel=0.1)
