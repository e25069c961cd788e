"""3D bond-based peridynamics (linearised PMB) on a uniform grid: the PD block of the hybrid.

Data flow: zone (region, grid, corrections) -> particles -> stencil bonds -> lattice and
corrections -> K^PD (block-CSR, PETSc) or matrix-free operator -> loads -> stand-alone solve.
METHOD.md section 1; Silling & Askari, Comput. Struct. 83 (2005) 1526-1535 (PMB, c = 12 E / (pi delta^4)).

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
    offset_weights,
    surface_factors,
    uniaxial_strain_factor,
)
from dolfinx_pdcuf.peridynamics.lattice import (
    LatticeConstants,
    constants_from_weights,
    isotropic_shell_weights,
    lattice_constants,
)
from dolfinx_pdcuf.peridynamics.loads import FACES, PrescribedDisplacement, dofs_of
from dolfinx_pdcuf.peridynamics.operator import StencilOperator, shell_mat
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
)

__all__ = [
    "BULK_CORRECTIONS",
    "DEFAULT_PETSC_OPTIONS",
    "FACES",
    "Box",
    "BoxUnion",
    "GmshVolume",
    "LatticeConstants",
    "Neighbours",
    "PDBlock",
    "PDZone",
    "ParticleGrid",
    "PredicateRegion",
    "PrescribedDisplacement",
    "Region",
    "StencilOperator",
    "assemble_bsr",
    "bond_factors",
    "bsr_to_petsc",
    "bulk_modulus_factor",
    "constants_from_weights",
    "diagonal_blocks",
    "dofs_of",
    "find_neighbours",
    "generate_particles",
    "isotropic_shell_weights",
    "lattice_constants",
    "offset_weights",
    "partial_volume_factor",
    "shell_mat",
    "solve_static",
    "stencil_blocks",
    "stencil_offsets",
    "surface_factors",
    "uniaxial_strain_factor",
]
