"""Cross-sections from gmsh: user models, unions of components, footprints."""

from __future__ import annotations

import numpy as np
import pytest
from mpi4py import MPI

import dolfinx_pdcuf as pc

pytestmark = pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="sections are serial objects")

MAT = pc.IsotropicMaterial(1.0e4, 0.25)


def test_user_gmsh_model_with_physical_groups():
    """A hollow circle built by the user in gmsh (OCC), components named by physical groups:
    the area is pi (R^2 - r^2) up to the polygonal approximation of the mesh (h = 0.5 on
    R = 5: chord error < 0.2 %), and a beam on it is exact in uniaxial tension.
    """

    def build(model):
        outer = model.occ.addDisk(0, 0, 0, 5.0, 5.0)
        inner = model.occ.addDisk(0, 0, 0, 3.0, 3.0)
        ring, _ = model.occ.cut([(2, outer)], [(2, inner)])
        model.occ.synchronize()
        model.addPhysicalGroup(2, [t for _, t in ring], name="tube")

    for element in ("L6", "L9"):
        sec = pc.CrossSection.from_gmsh(build, {"tube": MAT}, element=element, mesh_size=0.5)
        assert sec.components == ("tube",)
        assert sec.area() == pytest.approx(np.pi * (25 - 9), rel=2e-3)
        b = pc.Beam(sec, element, pc.AxialMesh.uniform(0, 50, 1, "B2"))
        sol = pc.BeamModel([b], [pc.FixDofs(0.0, components=(1,)), pc.Symmetry("x"), pc.Symmetry("z")],
                           [pc.SurfaceTraction(50.0, None, traction=(0, 2.0, 0))]).solve()
        np.testing.assert_allclose(sol.displacement([[4.0, 50.0, 0.0]])[0], [-0.25 * 4 * 2e-4, 50 * 2e-4, 0],
                                   atol=1e-12)


def test_components_share_nodes_composite_bending():
    """A T-section made of two components (flange, web) meshed separately but conforming:
    the slender cantilever deflects as Euler-Bernoulli with the composite moment of inertia
    (within 0.5 %, the shear and 3D effects at L/h = 50); with the components disconnected
    it would be several times softer.
    """
    comp = {"flange": pc.Rect(-20, 20, 20, 25), "web": pc.Rect(-2.5, 2.5, 0, 20)}
    sec = pc.CrossSection.from_shapes(comp, {"flange": MAT, "web": MAT}, element="L9", mesh_size=2.5)
    areas = {"flange": 200.0, "web": 100.0}
    zc = (200.0 * 22.5 + 100.0 * 10.0) / 300.0
    Iz = 40 * 5**3 / 12 + 200 * (22.5 - zc) ** 2 + 5 * 20**3 / 12 + 100 * (10 - zc) ** 2
    L = 1250.0
    b = pc.Beam(sec, "L9", pc.AxialMesh.uniform(0, L, 8, "B4"))
    sol = pc.BeamModel([b], [pc.Clamp(0.0)], [pc.SurfaceTraction(L, None, total_force=(0, 0, -1.0))]).solve()
    w = -sol.displacement([[0.0, L, zc]])[0, 2]
    assert w == pytest.approx(L**3 / (3 * 1e4 * Iz), rel=5e-3)
    for name, a in areas.items():
        assert sec.area(sec.cells(components=[name])) == pytest.approx(a)


def test_overlapping_components_rejected():
    with pytest.raises(pc.InputError, match="overlap"):
        pc.CrossSection.from_shapes({"a": pc.Rect(0, 2, 0, 2), "b": pc.Rect(1, 3, 0, 2)},
                                    {"a": MAT, "b": MAT}, element="L4")


def test_missing_material_rejected():
    with pytest.raises(pc.InputError, match="no material"):
        pc.CrossSection.from_shapes({"a": pc.Rect(0, 2, 0, 2)}, {}, element="L4")


def test_panel_with_stringers_and_footprints():
    """The S3 section (skin + two blade stringers) with both PD footprints: quad mesh,
    areas per component and with the footprints left out.
    """
    skin = pc.Rect(-150, 150, 0, 4)
    s1, s2 = pc.Rect(-77, -73, 4, 34), pc.Rect(73, 77, 4, 34)
    fps = {"skin_pd": pc.Rect(90, 140, 0, 4), "stringer_pd": pc.Rect(-77, -73, 4, 34)}
    sec = pc.CrossSection.from_shapes({"skin": skin, "stringers": [s1, s2]}, {"skin": MAT, "stringers": MAT},
                                      element="L9", mesh_size=4.0, footprints=fps)
    assert sec.cell_type == "quadrilateral"
    assert sec.area() == pytest.approx(1200 + 240)
    assert sec.area(sec.cells(exclude_footprints=["skin_pd"])) == pytest.approx(1440 - 200)
    assert sec.area(sec.cells(exclude_footprints=True)) == pytest.approx(1440 - 200 - 120)
    assert sec.area(sec.cells(components=["stringers"], exclude_footprints=True)) == pytest.approx(120)
    assert np.all(sec.locate([[75, 34], [-150, 0], [0, 20]]) == np.array([sec.locate([[75, 34]])[0],
                                                                          sec.locate([[-150, 0]])[0], -1]))
