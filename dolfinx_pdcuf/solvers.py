"""Linear solves through PETSc, the dolfinx way: options prefix + overridable options dict.

Serial for now (the operators are assembled on one rank and handed to PETSc on
``MPI.COMM_SELF``); the functions take the communicator so the distributed path can be
added without changing callers.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt
import scipy.sparse as sp
from mpi4py import MPI

from dolfinx_pdcuf.errors import InputError, SingularSystemError
from dolfinx_pdcuf.linalg import near_nullspace as linalg_near_nullspace
from dolfinx_pdcuf.progress import Progress
from dolfinx_pdcuf.progress import logger as progress_logger

__all__ = ["DEFAULT_DIRECT", "SolveInfo", "petsc_matrix", "solve_linear"]

#: Sparse direct solve (MUMPS LU; the default for beam systems).
DEFAULT_DIRECT: dict[str, Any] = {
    "ksp_type": "preonly",
    "pc_type": "lu",
    "pc_factor_mat_solver_type": "mumps",
    # null-pivot detection: a singular system (free rigid-body motion) is reported, not solved
    "mat_mumps_icntl_24": 1,
}


@dataclass
class SolveInfo:
    """What a solve reports: sizes, residual, iterations, times per phase (s)."""

    num_dofs: int
    residual: float  # normwise backward error |b - A x| / (|A| |x| + |b|)
    iterations: int
    converged_reason: int
    times: dict[str, float] = field(default_factory=dict)
    options: dict[str, Any] = field(default_factory=dict)
    refinements: int = 0


def petsc_matrix(A: sp.csr_array, comm: MPI.Comm = MPI.COMM_SELF, block_size: int = 1):
    """PETSc AIJ matrix from a scipy CSR matrix (serial: ``comm`` must have one rank)."""
    from petsc4py import PETSc

    if comm.size != 1:
        raise NotImplementedError("petsc_matrix: the distributed assembly path is not implemented yet; "
                                  "use MPI.COMM_SELF.")
    A = sp.csr_array(A)
    A.sort_indices()
    M = PETSc.Mat().createAIJ(size=A.shape, csr=(A.indptr.astype(PETSc.IntType),
                                                 A.indices.astype(PETSc.IntType), A.data), comm=comm)
    if block_size > 1:
        M.setBlockSize(block_size)
    M.assemble()
    return M


def _set_options(prefix: str, options: Mapping[str, Any]) -> None:
    from petsc4py import PETSc

    opts = PETSc.Options()
    for k, v in options.items():
        opts[f"{prefix}{k}"] = v


def _clear_options(prefix: str, options: Mapping[str, Any]) -> None:
    from petsc4py import PETSc

    opts = PETSc.Options()
    for k in options:
        opts.delValue(f"{prefix}{k}")


def solve_linear(
    A: sp.csr_array,
    b: npt.NDArray[np.float64],
    petsc_options: Mapping[str, Any] | None = None,
    petsc_options_prefix: str = "pdcuf_",
    comm: MPI.Comm = MPI.COMM_SELF,
    rtol_check: float = 1e-10,
    max_refinements: int = 3,
    near_nullspace: npt.NDArray[np.float64] | None = None,
    block_size: int = 1,
    what: str = "system",
    ksp_setup: Callable[[Any], None] | None = None,
) -> tuple[npt.NDArray[np.float64], SolveInfo]:
    """Solve A x = b with a PETSc KSP and check the residual.

    Args:
        A: square sparse matrix.
        b: right-hand side.
        petsc_options: overrides of :data:`DEFAULT_DIRECT` (PETSc option names without
            the prefix), e.g. ``{"ksp_type": "cg", "pc_type": "gamg"}``.
        petsc_options_prefix: options prefix of the KSP.
        comm: communicator (serial only for now).
        rtol_check: the normwise backward error |b - A x| / (|A| |x| + |b|) (infinity
            norms) must be below this after at most ``max_refinements`` steps of iterative
            refinement, else :class:`SingularSystemError` (a singular or ill-posed system,
            e.g. an unsupported structure, must not return garbage).
        max_refinements: refinement steps reusing the factorisation.
        near_nullspace: optional (nvec, n) rigid-body vectors for algebraic multigrid.
        block_size: PETSc block size of the matrix (3 for displacement dofs).
        what: name used in error messages.
        ksp_setup: optional ``ksp_setup(ksp)`` called after the operators and the options
            prefix are set and before ``ksp.setFromOptions()``, for what options cannot say
            (e.g. the interpolations of a geometric multigrid,
            :func:`dolfinx_pdcuf.coupling.multigrid.mg_setup`).

    Returns:
        The solution and a :class:`SolveInfo`.
    """
    from petsc4py import PETSc

    if A.shape[0] != A.shape[1] or A.shape[0] != b.shape[0]:
        raise InputError(f"solve_linear: matrix {A.shape} and vector {b.shape} do not match.")
    options = dict(DEFAULT_DIRECT)
    options.update(petsc_options or {})
    t0 = time.perf_counter()
    Ap = petsc_matrix(A, comm, block_size=block_size)
    if near_nullspace is not None:
        # GAMG wants an orthonormal basis
        Ap.setNearNullSpace(linalg_near_nullspace(near_nullspace, comm, template=Ap))
    t1 = time.perf_counter()
    ksp = PETSc.KSP().create(comm)
    ksp.setOperators(Ap)
    ksp.setOptionsPrefix(petsc_options_prefix)
    _set_options(petsc_options_prefix, options)
    try:
        if ksp_setup is not None:
            ksp_setup(ksp)
        ksp.setFromOptions()
        bp, xp = Ap.createVecRight(), Ap.createVecLeft()
        bp.array[:] = b
        ksp.setUp()
        null_pivots = _mumps_null_pivots(ksp)
        mumps_status = _mumps_info(ksp, 1)
        t2 = time.perf_counter()
        if t2 - t1 > _REPORT_AFTER:
            progress_logger.info("%s: PETSc set-up (%s %s, %d dofs) took %.1f s", what, ksp.getType(),
                                 ksp.getPC().getType(), A.shape[0], t2 - t1)
        progress = _ksp_progress(ksp, what, A.shape[0], options)
        ksp.solve(bp, xp)
        reason = ksp.getConvergedReason()
        its = ksp.getIterationNumber()
        x = xp.array.copy()
        res = _backward_error(A, x, b)
        # Iterative refinement with the same factorisation: slender beams and stiff/soft
        # contrasts give condition numbers where one LU solve leaves ~1e-9.
        refinements = 0
        while reason >= 0 and res > rtol_check and refinements < max_refinements and np.all(np.isfinite(x)):
            bp.array[:] = b - A @ x
            ksp.solve(bp, xp)
            x += xp.array
            res = _backward_error(A, x, b)
            refinements += 1
        t3 = time.perf_counter()
        if progress is not None:
            progress.close()
    except PETSc.Error as exc:
        raise SingularSystemError(
            f"PETSc failed to solve the {what} ({A.shape[0]} dofs): {exc}. A failing factorisation "
            "usually means a singular system: check the supports (rigid-body motion left free?).") from exc
    finally:
        _clear_options(petsc_options_prefix, options)
        ksp.destroy()
        Ap.destroy()
    info = SolveInfo(A.shape[0], res, its, reason,
                     {"petsc_setup": t1 - t0, "factor_setup": t2 - t1, "solve": t3 - t2}, options,
                     refinements)
    nb = float(np.linalg.norm(b))
    rel = float(np.linalg.norm(b - A @ x)) / (nb if nb > 0 else 1.0) if np.all(np.isfinite(x)) else np.inf
    if null_pivots > 0:
        raise SingularSystemError(
            f"the {what} ({A.shape[0]} dofs) is singular: the factorisation found {null_pivots} null pivot(s), "
            "i.e. that many independent motions without stiffness. Check that the structure is supported "
            "against every rigid-body motion and that no part is left floating.")
    if mumps_status in (-8, -9, -11, -12, -13, -14, -15, -17, -19, -20):
        raise SingularSystemError(
            f"the {what} ({A.shape[0]} dofs): the MUMPS factorisation ran out of memory or workspace "
            f"(INFOG(1) = {mumps_status}). The system is too large for a direct solve on this machine: use an "
            "iterative route (e.g. route='condensed-gamg' for coupled scenes, or petsc_options "
            "{'ksp_type': 'cg', 'pc_type': 'gamg'}), or more memory.")
    # Judged by the backward error: slender beams reach cond(K) ~ 1e12, where no backward-stable
    # solve gets |b - A x| / |b| small; singular systems are caught before (supports checked
    # against the rigid-body modes) and by MUMPS's null-pivot detection.
    if reason < 0 or res > rtol_check:
        raise SingularSystemError(
            f"the {what} ({A.shape[0]} dofs) could not be solved: PETSc reason {reason}, backward error "
            f"{res:.3g} (limit {rtol_check:g}), relative residual {rel:.3g}. The system is singular or nearly "
            "so: check that the structure is supported against every rigid-body motion.")
    return x, info


#: Seconds a phase must last before it is reported (progress lines, set-up times).
_REPORT_AFTER: float = 2.0
#: Time source of the progress lines (replaceable in tests).
_clock = time.perf_counter


def _ksp_progress(ksp, what: str, n: int, options: Mapping[str, Any]) -> Progress | None:
    """A :class:`~dolfinx_pdcuf.progress.Progress` monitor on an iterative KSP, or None.

    None for ``preonly`` (a direct solve has no iterations to report) and when the progress
    logger would drop INFO lines anyway, so the default (quiet) run pays nothing per iteration.
    """
    if ksp.getType() == "preonly" or not progress_logger.isEnabledFor(logging.INFO):
        return None
    try:
        rtol: float | None = float(options["ksp_rtol"]) if "ksp_rtol" in options else ksp.getTolerances()[0]
    except (TypeError, ValueError):
        rtol = None
    p = Progress(f"{what} ({ksp.getType()}/{ksp.getPC().getType()}, {n} dofs)", unit="its",
                 delay=_REPORT_AFTER, interval=_REPORT_AFTER, clock=_clock)
    ksp.setMonitor(p.ksp_monitor(rtol=rtol))
    return p


def _mumps_info(ksp, k: int) -> int:
    """MUMPS INFOG(k) after the factorisation (0 when MUMPS is not the factoriser)."""
    try:
        pc = ksp.getPC()
        if pc.getType() not in ("lu", "cholesky") or pc.getFactorSolverType() != "mumps":
            return 0
        return int(pc.getFactorMatrix().getMumpsInfog(k))
    except Exception:  # noqa: BLE001 - informational only
        return 0


def _mumps_null_pivots(ksp) -> int:
    """Number of null pivots MUMPS found (INFOG(28)); 0 when MUMPS is not the factoriser."""
    return _mumps_info(ksp, 28)


def _backward_error(A: sp.csr_array, x: npt.NDArray[np.float64], b: npt.NDArray[np.float64]) -> float:
    """Normwise backward error |b - A x|_inf / (|A|_inf |x|_inf + |b|_inf)."""
    if not np.all(np.isfinite(x)):
        return float("inf")
    r = b - A @ x
    normA = float(abs(A).sum(axis=1).max()) if A.nnz else 0.0
    den = normA * float(np.abs(x).max(initial=0.0)) + float(np.abs(b).max(initial=0.0))
    return float(np.abs(r).max(initial=0.0)) / (den if den > 0 else 1.0)
