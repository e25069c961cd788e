"""dolfinx_pdcuf: 3D bond-based peridynamics coupled with refined 1D CUF beam elements.

Global/local hybrid of Pagani & Carrera (IJNME 2020): refined one-dimensional finite
elements of the Carrera Unified Formulation (Taylor and Lagrange cross-section expansions)
model most of a beam, 3D bond-based peridynamics the zones of interest, Lagrange
multipliers glue them. Cross-sections are gmsh models turned into dolfinx meshes; the
section integrals come from dolfinx forms.
"""

from __future__ import annotations

# mpi4py must initialise MPI before dolfinx/petsc4py load libmpi (the wheel's requirement).
from mpi4py import MPI  # noqa: F401  (import order matters)

from dolfinx_pdcuf.errors import PDCUFError, SingularSystemError
from dolfinx_pdcuf.materials import (
    AnisotropicMaterial,
    IsotropicMaterial,
    Material,
    orthotropic,
)

__all__ = [
    "AnisotropicMaterial",
    "IsotropicMaterial",
    "Material",
    "PDCUFError",
    "SingularSystemError",
    "orthotropic",
]

__version__ = "0.1.0"
