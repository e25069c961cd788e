"""Stand-alone static solve of a PD block (verification and PD-only problems).

``K U = F`` with optional prescribed displacements on layers of particles. Without any
prescription the system is singular with the 6 rigid-body modes as null space: the load must
be self-equilibrated, the solution is the one orthogonal to the rigid-body modes.

Serial (PETSc objects on a communicator of size 1).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt
from mpi4py import MPI
from petsc4py import PETSc

from dolfinx_pdcuf.errors import InputError
from dolfinx_pdcuf.linalg import orthonormalise
from dolfinx_pdcuf.peridynamics.block import PDBlock
from dolfinx_pdcuf.peridynamics.loads import PrescribedDisplacement
from dolfinx_pdcuf.solvers import (
    _clear_options,
    _set_options,
    check_unused_options,
    diagnose_divergence,
    diagnose_petsc_error,
    validate_petsc_options,
)

DEFAULT_PETSC_OPTIONS: dict[str, Any] = {
    "ksp_type": "cg",
    "pc_type": "gamg",
    "ksp_rtol": 1e-10,
    "ksp_max_it": 2000,
}


def solve_static(
    block: PDBlock,
    F: npt.ArrayLike,
    prescribed: PrescribedDisplacement | None = None,
    comm: MPI.Comm = MPI.COMM_SELF,
    petsc_options: dict[str, Any] | None = None,
    petsc_options_prefix: str = "pd_solve_",
) -> npt.NDArray[np.float64]:
    """Solve K^PD U = F (CG + GAMG with the rigid-body near null space by default).

    Args:
        block: The PD block.
        F: Interleaved force vector (3N,).
        prescribed: Prescribed displacements (eliminated symmetrically), or None for a
            free body (then F must be self-equilibrated; the rigid-body part of U is removed).
        comm: Communicator of size 1.
        petsc_options: Overrides of :data:`DEFAULT_PETSC_OPTIONS`.
        petsc_options_prefix: Options prefix of the KSP and the matrix.

    Returns:
        U (3N,).

    Raises:
        InputError: bad options (a misspelt name, an unknown type, a non-numeric value).
        ConvergenceError: the KSP stopped (its reason named, e.g. ``KSP_DIVERGED_ITS``).
    """
    F = np.asarray(F, dtype=np.float64).reshape(-1)
    if F.shape != (block.n_dofs,):
        raise InputError(f"solve_static: F has shape {F.shape}, expected ({block.n_dofs},).")
    A = block.stiffness_petsc(comm, "aij", petsc_options_prefix)
    A.setNearNullSpace(block.near_nullspace(comm))
    b = A.createVecLeft()
    x = A.createVecRight()
    b.array[:] = F
    x.array[:] = 0.0
    if prescribed is not None:
        rows = prescribed.dofs.astype(PETSc.IntType)
        x.array[prescribed.dofs] = prescribed.values
        A.zeroRowsColumns(rows, diag=1.0, x=x, b=b)
    else:
        ns = block.near_nullspace(comm)
        scale = np.abs(F).sum()
        R = block.rigid_body_modes()
        if np.abs(R @ F).max() > 1e-8 * max(scale, 1e-300) * max(np.abs(block.x).max(), 1.0):
            raise InputError(
                "solve_static: the load has a non-zero resultant force or moment and nothing is prescribed; "
                "add a PrescribedDisplacement or balance the load."
            )
        A.setNullSpace(ns)
        ns.remove(b)
    options = {**DEFAULT_PETSC_OPTIONS, **validate_petsc_options(petsc_options, "solve_static")}
    # the load scaled to unit maximum (U scales back): PETSc's absolute tolerance ksp_atol
    # then acts relative to the load, whatever the units
    scale = float(np.abs(b.array).max(initial=0.0)) or 1.0
    b.array[:] /= scale
    x.array[:] /= scale
    _set_options(petsc_options_prefix, options)
    ksp = PETSc.KSP().create(comm)
    stage = "options"
    try:
        ksp.setOptionsPrefix(petsc_options_prefix)
        ksp.setOperators(A)
        ksp.setFromOptions()
        stage = "setup"
        ksp.setUp()
        stage = "solving"
        ksp.solve(b, x)  # initial guess: 0, or the prescribed values on their dofs
        reason = ksp.getConvergedReason()
        u = x.array.copy() * scale
        check_unused_options(petsc_options_prefix, options, "solve_static")
        if reason < 0:
            r = b.duplicate()
            A.mult(x, r)
            r.axpy(-1.0, b)
            rel = r.norm() / (b.norm() or 1.0)
            r.destroy()
            diagnose_divergence(reason, ksp, "PD system", block.n_dofs, options, rel)
    except PETSc.Error as exc:
        diagnose_petsc_error(exc, ksp, stage, "PD system", block.n_dofs, options)
        raise  # pragma: no cover - diagnose_petsc_error always raises
    finally:
        _clear_options(petsc_options_prefix, options)
        ksp.destroy()
        A.destroy()
        b.destroy()
        x.destroy()
    if prescribed is None:
        Q = orthonormalise(block.rigid_body_modes())
        u -= Q.T @ (Q @ u)
    return u
