"""dolfinx_pdcuf: 3D bond-based peridynamics coupled with refined 1D CUF beam elements.

Global/local hybrid of Pagani & Carrera (IJNME 2020): refined one-dimensional finite
elements of the Carrera Unified Formulation (Taylor and Lagrange cross-section expansions)
model most of a beam, 3D bond-based peridynamics the zones of interest, Lagrange
multipliers glue them. Cross-sections are gmsh models turned into dolfinx meshes; the
section integrals come from dolfinx forms.

Data flows one way: section / PD zones (geometry) -> expansions, axial elements,
particles (discretisation) -> K^FE, K^PD, B (operators) -> system -> solve -> solution.
"""

from __future__ import annotations

# mpi4py must initialise MPI before dolfinx/petsc4py load libmpi (the wheel's requirement).
from mpi4py import MPI  # noqa: F401  (import order matters)

from dolfinx_pdcuf.coupling.growth import GrowthResult, grow
from dolfinx_pdcuf.coupling.hybrid import HybridModel, HybridSolution
from dolfinx_pdcuf.coupling.ties import Tie
from dolfinx_pdcuf.cuf.axial import AxialMesh
from dolfinx_pdcuf.cuf.beam import Beam, BeamSegment
from dolfinx_pdcuf.cuf.beam_model import BeamModel, BeamSolution
from dolfinx_pdcuf.cuf.expansions import (
    Expansion,
    HierarchicalLegendreExpansion,
    LagrangeExpansion,
    LagrangePExpansion,
    TaylorExpansion,
    expansion_names,
    make_expansion,
    register_expansion,
    unregister_expansion,
)
from dolfinx_pdcuf.cuf.joints import BeamJoint
from dolfinx_pdcuf.cuf.loads import (
    BodyForce,
    Clamp,
    FixDofs,
    LateralTraction,
    PointForce,
    ResultantLoad,
    RigidEnd,
    SurfaceTraction,
    Symmetry,
    VaryingTraction,
)
from dolfinx_pdcuf.cuf.properties import SectionProperties, section_properties
from dolfinx_pdcuf.cuf.section import CrossSection
from dolfinx_pdcuf.cuf.shapes import Polygon, Rect
from dolfinx_pdcuf.errors import (
    ConvergenceError,
    InputError,
    OutsideDomainError,
    PDCUFError,
    ResourceError,
    SingularSystemError,
)
from dolfinx_pdcuf.io.xdmf import (
    write_beam_xdmf,
    write_cracks_xdmf,
    write_hybrid_xdmf,
    write_particles_xdmf,
)
from dolfinx_pdcuf.materials import (
    AnisotropicMaterial,
    IsotropicMaterial,
    Material,
    orthotropic,
)
from dolfinx_pdcuf.peridynamics import (
    Box,
    BoxUnion,
    GmshVolume,
    PDBlock,
    PDZone,
    PlanarCrack,
    PredicateRegion,
    Region,
    TriangulatedCrack,
    make_region,
    region_names,
    register_region,
    unregister_region,
)
from dolfinx_pdcuf.progress import Progress, SolveSummary
from dolfinx_pdcuf.scene.builder import SceneModel, SceneSolution, build
from dolfinx_pdcuf.scene.types import BeamPart, PDPart, Scene
from dolfinx_pdcuf.solid import SolidModel, SolidSolution
from dolfinx_pdcuf.studies.adapt import AdaptResult, AdaptStep, adapt_kinematics
from dolfinx_pdcuf.studies.sweep import TradeoffResult, sweep

__all__ = [
    "AdaptResult",
    "AdaptStep",
    "AnisotropicMaterial",
    "AxialMesh",
    "Beam",
    "BeamJoint",
    "BeamModel",
    "BeamPart",
    "BeamSegment",
    "BeamSolution",
    "BodyForce",
    "Box",
    "BoxUnion",
    "Clamp",
    "ConvergenceError",
    "CrossSection",
    "Expansion",
    "FixDofs",
    "GmshVolume",
    "GrowthResult",
    "HierarchicalLegendreExpansion",
    "HybridModel",
    "HybridSolution",
    "InputError",
    "IsotropicMaterial",
    "LagrangeExpansion",
    "LagrangePExpansion",
    "LateralTraction",
    "Material",
    "OutsideDomainError",
    "PDBlock",
    "PDCUFError",
    "PDPart",
    "PDZone",
    "PlanarCrack",
    "PointForce",
    "Polygon",
    "PredicateRegion",
    "Progress",
    "Rect",
    "Region",
    "ResourceError",
    "ResultantLoad",
    "RigidEnd",
    "Scene",
    "SceneModel",
    "SceneSolution",
    "SectionProperties",
    "SingularSystemError",
    "SolidModel",
    "SolidSolution",
    "SolveSummary",
    "SurfaceTraction",
    "Symmetry",
    "TaylorExpansion",
    "Tie",
    "TradeoffResult",
    "TriangulatedCrack",
    "VaryingTraction",
    "adapt_kinematics",
    "build",
    "expansion_names",
    "grow",
    "make_expansion",
    "make_region",
    "orthotropic",
    "region_names",
    "register_expansion",
    "register_region",
    "section_properties",
    "sweep",
    "unregister_expansion",
    "unregister_region",
    "write_beam_xdmf",
    "write_cracks_xdmf",
    "write_hybrid_xdmf",
    "write_particles_xdmf",
]

__version__ = "0.1.0"
