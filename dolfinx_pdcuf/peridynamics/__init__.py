"""3D bond-based peridynamics (linearised PMB) on a uniform grid: the PD block of the hybrid.

Data flow: zone (region, grid, corrections) -> particles -> stencil bonds -> lattice and
corrections -> K^PD (block-CSR, PETSc) or matrix-free operator -> loads -> stand-alone solve.
docs/method/peridynamics.md; Silling & Askari, Comput. Struct. 83 (2005) 1526-1535 (PMB, c = 12 E / (pi delta^4)).

Serial: the PD block lives on one process.
"""

from __future__ import annotations

from dolfinx_pdcuf.peridynamics.block import PDBlock
from dolfinx_pdcuf.peridynamics.bonds import (
    Neighbours,
    find_neighbours,
    partial_volume_factor,
    stencil_offsets,
)
from dolfinx_pdcuf.peridynamics.corrections import (
    BULK_CORRECTIONS,
    bond_factors,
    bulk_modulus_factor,
    isotropic_shell_weights,
    offset_weights,
    surface_factors,
    uniaxial_strain_factor,
)
from dolfinx_pdcuf.peridynamics.cracks import (
    CRACK_RTOL,
    Crack,
    PlanarCrack,
    TriangulatedCrack,
    crack_triangles,
    cut_bonds,
    damage,
)
from dolfinx_pdcuf.peridynamics.fracture import (
    BondBreak,
    bond_stretch,
    break_bonds,
    calibrated_critical_stretch,
    critical_stretch,
    first_failure_factor,
    plane_fracture_energy,
    with_neighbours,
    zone_critical_stretch,
)
from dolfinx_pdcuf.peridynamics.lattice import (
    LatticeConstants,
    constants_from_weights,
    lattice_constants,
)
from dolfinx_pdcuf.peridynamics.loads import FACES, PrescribedDisplacement, dofs_of
from dolfinx_pdcuf.peridynamics.lps import LPS_CALIBRATIONS, LPS_SURFACES, LinearLPS, LPSAssembly, LPSOperator
from dolfinx_pdcuf.peridynamics.material import (
    DEFAULT_PD_MATERIAL,
    BondBased,
    PDAssembly,
    PDMaterial,
    PDOperator,
    PDStencil,
    continuum_moduli,
    make_pd_material,
    pd_material_names,
    register_pd_material,
    unregister_pd_material,
)
from dolfinx_pdcuf.peridynamics.operator import StencilOperator, lattice_is_complete, shell_mat
from dolfinx_pdcuf.peridynamics.solve import DEFAULT_PETSC_OPTIONS, solve_static
from dolfinx_pdcuf.peridynamics.stiffness import (
    assemble_bsr,
    bsr_to_petsc,
    diagonal_blocks,
    stencil_blocks,
)
from dolfinx_pdcuf.peridynamics.zone import (
    Box,
    BoxUnion,
    GmshVolume,
    ParticleGrid,
    PDZone,
    PredicateRegion,
    Region,
    generate_particles,
    make_region,
    region_names,
    register_region,
    unregister_region,
)

__all__ = [
    "BULK_CORRECTIONS",
    "CRACK_RTOL",
    "DEFAULT_PD_MATERIAL",
    "DEFAULT_PETSC_OPTIONS",
    "FACES",
    "LPS_CALIBRATIONS",
    "LPS_SURFACES",
    "BondBased",
    "Box",
    "BoxUnion",
    "BondBreak",
    "Crack",
    "GmshVolume",
    "LPSAssembly",
    "LPSOperator",
    "LatticeConstants",
    "LinearLPS",
    "Neighbours",
    "PDAssembly",
    "PDBlock",
    "PDMaterial",
    "PDOperator",
    "PDStencil",
    "PDZone",
    "ParticleGrid",
    "PlanarCrack",
    "PredicateRegion",
    "PrescribedDisplacement",
    "Region",
    "StencilOperator",
    "TriangulatedCrack",
    "assemble_bsr",
    "bond_factors",
    "bond_stretch",
    "break_bonds",
    "bsr_to_petsc",
    "bulk_modulus_factor",
    "calibrated_critical_stretch",
    "constants_from_weights",
    "continuum_moduli",
    "critical_stretch",
    "crack_triangles",
    "cut_bonds",
    "damage",
    "diagonal_blocks",
    "dofs_of",
    "find_neighbours",
    "first_failure_factor",
    "generate_particles",
    "isotropic_shell_weights",
    "lattice_is_complete",
    "lattice_constants",
    "make_pd_material",
    "make_region",
    "offset_weights",
    "partial_volume_factor",
    "pd_material_names",
    "plane_fracture_energy",
    "region_names",
    "register_pd_material",
    "register_region",
    "shell_mat",
    "solve_static",
    "stencil_blocks",
    "stencil_offsets",
    "surface_factors",
    "uniaxial_strain_factor",
    "unregister_pd_material",
    "unregister_region",
    "with_neighbours",
    "zone_critical_stretch",
]
