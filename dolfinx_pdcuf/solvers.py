"""Linear solves through PETSc, the dolfinx way: options prefix + overridable options dict.

:func:`solve_petsc` solves a system PETSc already holds, on any communicator (the
distributed coupled routes); :func:`solve_linear` takes a scipy matrix on one rank, converts
it and calls the same core.

Failures are diagnosed by their cause (:func:`solve_linear`): bad options raise
:class:`~dolfinx_pdcuf.errors.InputError` naming the option (a misspelt name, one PETSc
never read, is matched against :data:`KNOWN_OPTIONS`); a negative KSP converged reason raises
:class:`~dolfinx_pdcuf.errors.ConvergenceError` naming it (``KSP_DIVERGED_ITS``, ...); MUMPS
INFOG(1) is decoded: null pivots, -10 and -6 mean a singular system
(:class:`~dolfinx_pdcuf.errors.SingularSystemError`), workspace estimates too small are
retried with a larger ICNTL(14), allocation failures raise
:class:`~dolfinx_pdcuf.errors.ResourceError`.
"""

from __future__ import annotations

import difflib
import logging
import re
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt
import scipy.sparse as sp
from mpi4py import MPI

from dolfinx_pdcuf.errors import ConvergenceError, InputError, ResourceError, SingularSystemError
from dolfinx_pdcuf.linalg import near_nullspace as linalg_near_nullspace
from dolfinx_pdcuf.linalg import same_on_all_ranks
from dolfinx_pdcuf.progress import Progress
from dolfinx_pdcuf.progress import logger as progress_logger

__all__ = ["DEFAULT_DIRECT", "KNOWN_OPTIONS", "SolveInfo", "check_unused_options", "diagnose_divergence",
           "diagnose_petsc_error", "petsc_matrix", "reason_name",
           "norm_inf", "set_norm_inf", "solve_linear", "solve_petsc", "validate_petsc_options"]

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
    retries: int = 0  # MUMPS factorisations repeated with a larger ICNTL(14) (workspace)
    extended_refinements: int = 0  # steps with the caller's accurate residual (solve_petsc's ``residual``)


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


# --------------------------------------------------------------------------- options
#: Names a KSP/PC option can be nested under (``mg_levels_ksp_type``, ``sub_pc_type``, ...).
_NESTED = re.compile(r"^(?:(?:mg_levels(?:_\d+)?|mg_coarse|sub|redundant|fieldsplit_[A-Za-z0-9]+)_)+")
#: Options whose value must be a real number (or a comma-separated list of them).
_REAL_OPTION = re.compile(r"(?:^|_)(?:rtol|atol|divtol|threshold|shift_amount|fill|damping|scale|omega)$"
                          r"|^mat_mumps_cntl_\d+$")
#: Options whose value must be an integer.
_INT_OPTION = re.compile(r"(?:^|_)(?:max_it|restart|levels|nsmooths|coarse_eq_limit|agg_nsmooths)$"
                         r"|^mat_mumps_icntl_\d+$")
#: PETSc's own words for default values, accepted for numeric options.
_PETSC_DEFAULT_WORDS = frozenset({"default", "petsc_default", "determine", "petsc_determine", "unlimited",
                                  "petsc_unlimited", "current", "petsc_current"})
#: Option names (without prefix and nesting) a user commonly gives: the vocabulary a misspelt,
#: unused key is matched against (``difflib``), and the names whose non-use is no mistake.
KNOWN_OPTIONS: frozenset[str] = frozenset({
    "ksp_type", "ksp_rtol", "ksp_atol", "ksp_divtol", "ksp_max_it", "ksp_norm_type", "ksp_initial_guess_nonzero",
    "ksp_monitor", "ksp_monitor_true_residual", "ksp_converged_reason", "ksp_view", "ksp_error_if_not_converged",
    "ksp_gmres_restart", "ksp_gmres_modifiedgramschmidt", "ksp_pc_side", "ksp_chebyshev_eigenvalues",
    "ksp_chebyshev_esteig", "ksp_chebyshev_esteig_steps", "ksp_richardson_scale", "ksp_reuse_preconditioner",
    "ksp_min_it", "ksp_converged_maxits", "ksp_diagonal_scale", "ksp_knoll",
    "pc_type", "pc_factor_mat_solver_type", "pc_factor_shift_type", "pc_factor_shift_amount",
    "pc_factor_mat_ordering_type", "pc_factor_levels", "pc_factor_fill", "pc_factor_zeropivot",
    "pc_factor_reuse_ordering", "pc_factor_reuse_fill", "pc_jacobi_type", "pc_jacobi_abs", "pc_sor_omega",
    "pc_sor_its", "pc_sor_symmetric", "pc_gamg_type", "pc_gamg_threshold", "pc_gamg_agg_nsmooths",
    "pc_gamg_square_graph", "pc_gamg_aggressive_coarsening", "pc_gamg_coarse_eq_limit",
    "pc_gamg_process_eq_limit", "pc_gamg_repartition", "pc_gamg_reuse_interpolation", "pc_gamg_esteig_ksp_type",
    "pc_gamg_use_sa_esteig", "pc_gamg_sym_graph", "pc_gamg_graph_symmetrize", "pc_mg_levels", "pc_mg_type",
    "pc_mg_cycle_type", "pc_mg_galerkin", "pc_mg_smoothup", "pc_mg_smoothdown", "pc_mg_log",
    "pc_hypre_type", "pc_hypre_boomeramg_strong_threshold", "pc_hypre_boomeramg_coarsen_type",
    "pc_hypre_boomeramg_max_iter", "pc_asm_overlap", "pc_asm_type", "pc_bjacobi_blocks", "pc_fieldsplit_type",
    "pc_fieldsplit_schur_fact_type", "pc_fieldsplit_detect_saddle_point", "pc_use_amat",
    "mat_mumps_use_omp_threads", "mat_superlu_dist_rowperm", "mat_superlu_dist_colperm", "mat_view",
})
#: Options whose non-use is expected: the factorisation options the direct defaults carry into
#: every solve (unused when an iterative method is chosen).
_MAY_BE_IDLE = re.compile(r"^(?:mat_mumps_|mat_superlu|pc_factor_)")
#: Options whose value names a PETSc type, and where PETSc lists the valid names.
_TYPE_OPTIONS: dict[str, tuple[str, str]] = {
    "ksp_type": ("KSP", "Type"), "pc_type": ("PC", "Type"), "pc_factor_mat_solver_type": ("Mat", "SolverType"),
    "pc_gamg_type": ("PC", "GAMGType"), "pc_mg_type": ("PC", "MGType"), "pc_mg_cycle_type": ("PC", "MGCycleType"),
    "pc_factor_mat_ordering_type": ("Mat", "OrderingType"), "pc_asm_type": ("PC", "ASMType"),
    "pc_fieldsplit_type": ("PC", "CompositeType"),
}


def _valid_type_names(option: str) -> list[str]:
    """The names PETSc accepts for a type option (e.g. every ``KSP.Type`` for ``ksp_type``)."""
    from petsc4py import PETSc

    cls, attr = _TYPE_OPTIONS[option]
    kind = getattr(getattr(PETSc, cls), attr)
    names = {a: getattr(kind, a) for a in dir(kind) if a.isupper()}
    # string-valued types (KSP.Type, ...) by value; enumerations (PC.MGType, ...) by name
    return sorted({(v if isinstance(v, str) else a).lower() for a, v in names.items()})


def _closest(word: str, choices: Sequence[str], cutoff: float = 0.6) -> str:
    """``" (did you mean 'x'?)"`` for the closest of ``choices`` (difflib), or ``""``."""
    m = difflib.get_close_matches(word, list(choices), n=1, cutoff=cutoff)
    return f" (did you mean {m[0]!r}?)" if m else ""


def _is_number_list(text: str, kind: type) -> bool:
    parts = [t.strip() for t in text.split(",")]
    try:
        for t in parts:
            if t.lower() in _PETSC_DEFAULT_WORDS:
                continue
            v = float(t)
            if not np.isfinite(v) or (kind is int and not v.is_integer()):
                return False
    except ValueError:
        return False
    return bool(parts) and (kind is float or len(parts) == 1)


def validate_petsc_options(petsc_options: Mapping[str, Any] | None, what: str = "solve") -> dict[str, Any]:
    """Check PETSc options where they enter, before PETSc sees them.

    A mapping (or (name, value) pairs) of option names without the prefix (a leading ``-``
    is dropped) to values: text, numbers, booleans (given to PETSc as ``true``/``false``) or
    None (a flag). Type options
    (``ksp_type``, ``pc_type``, ``pc_factor_mat_solver_type``, ...) must name a type PETSc
    has, numeric options (tolerances, iteration limits, MUMPS ICNTL/CNTL) must hold numbers;
    ``ksp_rtol`` must lie in [0, 1), ``ksp_atol`` be >= 0, ``ksp_divtol`` > 0 and
    ``ksp_max_it`` >= 1 (PETSc reads a negative tolerance as "keep the default", silently).

    Args:
        petsc_options: the options, or None.
        what: the caller, named in the messages.

    Returns:
        The options with normalised keys and values.

    Raises:
        InputError: naming the option, the value given, what is expected and the closest valid name.
    """
    if petsc_options is None:
        return {}
    if not isinstance(petsc_options, (Mapping, str, bytes)):
        try:  # (name, value) pairs
            petsc_options = dict(petsc_options)
        except (TypeError, ValueError):
            pass
    if not isinstance(petsc_options, Mapping):
        raise InputError(f"{what}: petsc_options must be a mapping of option name to value, got "
                         f"{type(petsc_options).__name__} {petsc_options!r}; e.g. {{'ksp_type': 'cg', "
                         "'pc_type': 'gamg'}.")
    out: dict[str, Any] = {}
    for key, value in petsc_options.items():
        if not isinstance(key, str) or not key.strip().lstrip("-") or any(c.isspace() or c == "=" for c in
                                                                           key.strip()):
            raise InputError(f"{what}: PETSc option name {key!r} is not an option name; expected text such as "
                             "'ksp_rtol' (no spaces, no '=', no prefix).")
        k = key.strip().lstrip("-")
        if isinstance(value, (bool, np.bool_)):
            value = "true" if value else "false"
        elif value is None or isinstance(value, str):
            pass
        elif isinstance(value, (int, float, np.integer, np.floating)):
            value = value.item() if isinstance(value, np.generic) else value
        else:
            raise InputError(f"{what}: PETSc option {k!r} = {value!r} ({type(value).__name__}); expected a number, "
                             "text, a boolean or None; give lists as comma-separated text, e.g. '0.01,0.005'.")
        base = _NESTED.sub("", k)
        text = "" if value is None else str(value).strip()
        valid = _valid_type_names(base) if base in _TYPE_OPTIONS else []
        if valid:
            if not text:
                raise InputError(f"{what}: PETSc option {k!r} needs a value; expected one of {', '.join(valid)}.")
            if text.lower() not in valid:
                raise InputError(f"{what}: PETSc option {k} = {text!r} is not a type this PETSc knows"
                                 f"{_closest(text.lower(), valid)}; expected one of {', '.join(valid)}.")
        for kind, pattern, word in ((float, _REAL_OPTION, "a real number"), (int, _INT_OPTION, "an integer")):
            if not pattern.search(base):
                continue
            if isinstance(value, (int, float)) and not isinstance(value, bool):
                if not np.isfinite(value):
                    raise InputError(f"{what}: PETSc option {k} = {value!r} is not finite; give {word}, "
                                     f"e.g. {k}={'1e-10' if kind is float else '100'}.")
                ok = kind is float or float(value).is_integer()
            else:
                ok = _is_number_list(text, kind)
            if not ok:
                raise InputError(f"{what}: PETSc option {k} = {value!r} is not {word}; give {word}, "
                                 f"e.g. {k}={'1e-10' if kind is float else '100'}.")
        if base in ("ksp_rtol", "ksp_atol", "ksp_divtol", "ksp_max_it") and text.lower() not in _PETSC_DEFAULT_WORDS:
            try:
                v = float(text)
            except ValueError:
                raise InputError(f"{what}: PETSc option {k} = {value!r}; expected one number.") from None
            ok = {"ksp_rtol": 0.0 <= v < 1.0, "ksp_atol": 0.0 <= v < np.inf, "ksp_divtol": v > 0,
                  "ksp_max_it": v >= 1}[base]
            if not ok:
                expected = {"ksp_rtol": "0 <= ksp_rtol < 1 (a relative residual reduction, e.g. 1e-10)",
                            "ksp_atol": "a finite ksp_atol >= 0", "ksp_divtol": "ksp_divtol > 0 (e.g. 1e5)",
                            "ksp_max_it": "ksp_max_it >= 1"}[base]
                raise InputError(f"{what}: PETSc option {k} = {value!r} is out of range; expected {expected} "
                                 "(PETSc would silently replace it by its default).")
        out[k] = value
    return out


def _merged_options(petsc_options: Mapping[str, Any] | None, what: str) -> dict[str, Any]:
    """:data:`DEFAULT_DIRECT` updated with the validated ``petsc_options``.

    MUMPS has no incomplete factorisations: with ``pc_type`` ilu or icc the default
    ``pc_factor_mat_solver_type = mumps`` is dropped (PETSc's own ILU/ICC run instead).
    """
    options = dict(DEFAULT_DIRECT)
    options.update(validate_petsc_options(petsc_options, what))
    if str(options.get("pc_type", "")).lower() in ("ilu", "icc") and \
            str(options.get("pc_factor_mat_solver_type", "")).lower() == "mumps":
        del options["pc_factor_mat_solver_type"]
    return options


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


def check_unused_options(prefix: str, options: Mapping[str, Any], what: str = "solve") -> None:
    """After a solve: options of ``options`` PETSc never read (``PetscOptionsUsed``).

    An unused name that is not a known option (:data:`KNOWN_OPTIONS`, MUMPS ICNTL/CNTL) is a
    misspelling when a known name lies close to it (difflib ratio >= 0.8): InputError naming
    both; otherwise a warning. Known options left unused by the chosen KSP/PC (e.g.
    ``pc_gamg_threshold`` with the direct solver) give a warning, except the factorisation
    options the direct defaults carry into every solve.

    Raises:
        InputError: a misspelt option name.
    """
    from petsc4py import PETSc

    opts = PETSc.Options()
    unused = [k for k in options if not opts.used(f"{prefix}{k}")]
    for k in unused:
        base = _NESTED.sub("", k)
        known = base in KNOWN_OPTIONS or re.fullmatch(r"mat_mumps_i?cntl_\d+", base) is not None
        if known:
            if not _MAY_BE_IDLE.match(base):
                warnings.warn(f"{what}: PETSc did not use option {k!r}: the chosen solver "
                              f"({options.get('ksp_type', '?')}/{options.get('pc_type', '?')}) does not read it; "
                              "drop it or choose the solver it belongs to.", UserWarning, stacklevel=3)
            continue
        vocab = sorted(KNOWN_OPTIONS | {_NESTED.sub("", o) for o in options if o not in unused})
        hint = _closest(base, vocab, cutoff=0.8)
        if hint:
            raise InputError(f"{what}: PETSc option {k!r} was never read by PETSc: a misspelt name{hint}; "
                             "fix the name.")
        warnings.warn(f"{what}: PETSc never read option {k!r} (not an option of the chosen solver "
                      f"{options.get('ksp_type', '?')}/{options.get('pc_type', '?')}, or misspelt"
                      f"{_closest(base, vocab)}); it had no effect.", UserWarning, stacklevel=3)


# --------------------------------------------------------------------------- diagnosis
#: MUMPS INFOG(1) values meaning a workspace estimate was too small: retried with a larger ICNTL(14).
MUMPS_WORKSPACE = (-8, -9, -11, -12, -14, -15, -17, -20)
#: MUMPS INFOG(1) values meaning an allocation failed or the ICNTL(23) memory limit was hit.
MUMPS_MEMORY = (-5, -7, -13, -19)
#: MUMPS INFOG(1) values meaning a singular matrix (numerically, structurally).
MUMPS_SINGULAR = (-10, -6)
_MUMPS_TEXT = {
    -5: "real workspace allocation failed during analysis", -6: "the matrix is structurally singular",
    -7: "integer workspace allocation failed during analysis",
    -8: "the integer work array IS is too small for the factorisation",
    -9: "the real work array S is too small for the factorisation", -10: "the matrix is numerically singular",
    -11: "the real work array is too small for the solution", -12: "the real work array is too small for "
    "iterative refinement", -13: "a workspace allocation failed (out of memory)",
    -14: "the integer work array is too small for the solution", -15: "the integer work array is too small for "
    "iterative refinement", -17: "the internal send buffer is too small",
    -19: "the memory limit ICNTL(23) is too small", -20: "the internal reception buffer is too small",
    -40: "the matrix was declared positive definite but is not",
}
#: Retries of a MUMPS factorisation whose workspace estimate was too small, ICNTL(14) doubled each time.
MUMPS_RETRIES: int = 3
#: ICNTL(14) of the first retry (MUMPS's default is 20: 20 % above the analysis estimate).
MUMPS_RETRY_ICNTL14: int = 50
#: PETSc error codes (petscerror.h) named in messages.
_PETSC_ERRORS = {
    55: "PETSC_ERR_MEM (out of memory)", 56: "PETSC_ERR_SUP (not supported)", 60: "PETSC_ERR_ARG_SIZ",
    62: "PETSC_ERR_ARG_WRONG", 63: "PETSC_ERR_ARG_OUTOFRANGE", 71: "PETSC_ERR_MAT_LU_ZRPVT (zero pivot in LU)",
    73: "PETSC_ERR_ARG_WRONGSTATE", 75: "PETSC_ERR_ARG_INCOMP", 76: "PETSC_ERR_LIB (error in an external library)",
    81: "PETSC_ERR_MAT_CH_ZRPVT (zero pivot in Cholesky)", 84: "PETSC_ERR_INT_OVERFLOW",
    83: "PETSC_ERR_USER (an operation the matrix type does not have, or a callback failed)",
    86: "PETSC_ERR_ARG_UNKNOWN_TYPE", 91: "PETSC_ERR_NOT_CONVERGED", 92: "PETSC_ERR_MISSING_FACTOR",
    101: "PETSC_ERR_PYTHON (an error in a Python callback of PETSc)",
}


class _MumpsWorkspace(Exception):
    """Internal: MUMPS ran out of workspace (retried with a larger ICNTL(14))."""

    def __init__(self, infog1: int, infog2: int) -> None:
        super().__init__(infog1, infog2)
        self.infog1, self.infog2 = infog1, infog2


def reason_name(reason: int) -> str:
    """PETSc's name of a KSP converged reason, e.g. -3 -> ``KSP_DIVERGED_ITS``."""
    from petsc4py import PETSc

    names = {getattr(PETSc.KSP.ConvergedReason, a): a for a in dir(PETSc.KSP.ConvergedReason) if a.isupper()}
    names.update({-3: "DIVERGED_ITS", -11: "DIVERGED_PC_FAILED"})  # the C names (petsc4py says MAX_IT, PCSETUP)
    name = names.get(int(reason))
    return f"KSP_{name}" if name else f"KSP reason {int(reason)}"


def _pc_failed_reason(ksp) -> int:
    try:
        return int(ksp.getPC().getFailedReason())
    except Exception:  # noqa: BLE001 - informational only
        return 0


def _mumps_text(infog1: int, infog2: int) -> str:
    return (f"MUMPS INFOG(1) = {infog1}, INFOG(2) = {infog2}: "
            f"{_MUMPS_TEXT.get(infog1, 'see the MUMPS user guide, section Error diagnostics')}")


def _factor_failure(ksp, what: str, n: int, options: Mapping[str, Any], retry: bool = False) -> None:
    """Raise the error a failed factorisation's evidence points to (MUMPS INFOG, PC failed reason).

    With ``retry`` a too small MUMPS workspace raises the internal signal of
    :func:`solve_linear`'s retries, else a :class:`ResourceError`.
    """
    from petsc4py import PETSc

    infog1, infog2 = _mumps_info(ksp, 1), _mumps_info(ksp, 2)
    if infog1 in MUMPS_WORKSPACE:
        if retry:
            raise _MumpsWorkspace(infog1, infog2)
        raise ResourceError(f"the {what} ({n} dofs): the MUMPS factorisation ran out of workspace "
                            f"({_mumps_text(infog1, infog2)}); raise mat_mumps_icntl_14 (e.g. 100) or use an "
                            "iterative solve.")
    if infog1 in MUMPS_MEMORY:
        fix = ("raise or drop mat_mumps_icntl_23 (the memory limit per process, MB)" if infog1 == -19 else
               "free memory, or use an iterative solve (petsc_options {'ksp_type': 'cg', 'pc_type': 'gamg'}; "
               "route='condensed-gamg' for coupled scenes)")
        raise ResourceError(f"the {what} ({n} dofs): the MUMPS factorisation ran out of memory "
                            f"({_mumps_text(infog1, infog2)}); {fix}.")
    if infog1 in MUMPS_SINGULAR:
        raise SingularSystemError(f"the {what} ({n} dofs) is singular ({_mumps_text(infog1, infog2)}): check that "
                                  "the structure is supported against every rigid-body motion and that no part "
                                  "is left floating.")
    if infog1 == -40:
        raise InputError(f"the {what} ({n} dofs): {_mumps_text(infog1, infog2)}; pc_type cholesky with a matrix "
                         "marked SPD needs an SPD matrix: use pc_type lu.")
    failed = _pc_failed_reason(ksp)
    FR = PETSc.PC.FailedReason
    pc_type = str(options.get("pc_type", "")).lower()
    if failed in (FR.FACTOR_NUMERIC_ZEROPIVOT, FR.FACTOR_STRUCT_ZEROPIVOT) and pc_type in ("ilu", "icc"):
        raise ConvergenceError(f"the {what} ({n} dofs): the incomplete factorisation pc_type {pc_type} met a zero "
                               "pivot; that says nothing about singularity (e.g. the zero diagonal of the "
                               "multipliers of a KKT system): use pc_factor_shift_type nonzero, another pc_type "
                               "(gamg, jacobi) or the direct default.")
    if failed in (FR.FACTOR_NUMERIC_ZEROPIVOT, FR.FACTOR_STRUCT_ZEROPIVOT):
        kind = "structurally" if failed == FR.FACTOR_STRUCT_ZEROPIVOT else "numerically"
        raise SingularSystemError(f"the {what} ({n} dofs) is singular: the {options.get('pc_type', '?')} "
                                  f"factorisation met a zero pivot ({kind}). Check that the structure is supported "
                                  "against every rigid-body motion and that no part is left floating.")
    if failed == FR.FACTOR_OUTMEMORY:
        raise ResourceError(f"the {what} ({n} dofs): the factorisation ran out of memory; free memory or use an "
                            "iterative solve (petsc_options {'ksp_type': 'cg', 'pc_type': 'gamg'}).")
    if infog1 < 0:
        raise ConvergenceError(f"the {what} ({n} dofs): the MUMPS factorisation failed "
                               f"({_mumps_text(infog1, infog2)}).")


def diagnose_petsc_error(exc: Exception, ksp, stage: str, what: str, n: int, options: Mapping[str, Any],
                         retry: bool = False) -> None:
    """Raise the package's error for a PETSc error, by its code and the factorisation's evidence.

    Args:
        exc: the ``PETSc.Error`` (its ``ierr``: the code of petscerror.h).
        ksp: the KSP, still alive (its PC's failed reason and MUMPS INFOG are read).
        stage: "options" (``setFromOptions``), "setup" (``setUp``, the factorisation) or "solving".
        what: the system's name in the message.
        n: its size.
        options: the options in force.
        retry: a too small MUMPS workspace raises :func:`solve_linear`'s internal retry signal.
    """
    code = int(getattr(exc, "ierr", 0))
    name = _PETSC_ERRORS.get(code, f"PETSc error {code}")
    if stage == "setup":
        _factor_failure(ksp, what, n, options, retry)
    given = ", ".join(f"{k}={v}" for k, v in options.items())
    if code == 92:
        raise InputError(f"the {what}: PETSc has no factorisation {options.get('pc_factor_mat_solver_type', '?')!r} "
                         f"for pc_type {options.get('pc_type', '?')!r} in this build ({name}); choose "
                         "pc_factor_mat_solver_type mumps or petsc, or another pc_type.")
    if code in (62, 63, 75, 86) and stage in ("options", "setup"):
        doing = "reading the options" if stage == "options" else "setting up"
        raise InputError(f"the {what}: PETSc rejected an option while {doing} "
                         f"({name}); options given: {given}. Check each option's value against the PETSc manual.")
    if code == 55:
        raise ResourceError(f"the {what} ({n} dofs): PETSc ran out of memory ({name}); free memory or use an "
                            "iterative solve (petsc_options {'ksp_type': 'cg', 'pc_type': 'gamg'}).")
    if code in (71, 81):
        raise SingularSystemError(f"the {what} ({n} dofs) is singular: {name}. Check that the structure is supported "
                                  "against every rigid-body motion.")
    raise ConvergenceError(f"PETSc failed while {stage} the {what} ({n} dofs): {name}; options: {given}.")


def diagnose_divergence(reason: int, ksp, what: str, n: int, options: Mapping[str, Any], rel: float,
                        retry: bool = False) -> None:
    """Raise the error a negative KSP converged reason means, naming it (``KSP_DIVERGED_ITS``, ...) and the fix.

    Args:
        reason: ``ksp.getConvergedReason()`` (< 0).
        ksp: the KSP, still alive.
        what: the system's name in the message.
        n: its size.
        options: the options in force.
        rel: the relative residual |b - A x| / |b| reached.
        retry: as in :func:`diagnose_petsc_error`.
    """
    from petsc4py import PETSc

    R = PETSc.KSP.ConvergedReason
    its = ksp.getIterationNumber()
    name = reason_name(reason)
    kp = f"{options.get('ksp_type', '?')}/{options.get('pc_type', '?')}"
    head = f"the {what} ({n} dofs, {kp}) did not converge: {name} after {its} iteration(s), relative residual {rel:.3g}"
    if reason == R.DIVERGED_PCSETUP_FAILED:
        _factor_failure(ksp, what, n, options, retry)
        raise ConvergenceError(f"{head}: the preconditioner {options.get('pc_type', '?')} failed to set up "
                               f"(PC failed reason {_pc_failed_reason(ksp)}); use another pc_type.")
    fixes = {
        R.DIVERGED_MAX_IT: f"the iteration limit ksp_max_it = {ksp.getTolerances()[3]} was reached: raise ksp_max_it, "
        "use a stronger preconditioner (pc_type gamg) or the direct default",
        R.DIVERGED_DTOL: "the residual grew beyond ksp_divtol: the iteration diverges with this preconditioner; "
        "use ksp_type cg or gmres with pc_type gamg, or the direct default",
        R.DIVERGED_BREAKDOWN: "the Krylov method broke down (a zero inner product): the operator or preconditioner "
        "does not suit the method; use ksp_type gmres or the direct default (which reports a singular system)",
        R.DIVERGED_BREAKDOWN_BICG: "BiCG broke down: use ksp_type gmres or the direct default",
        R.DIVERGED_NONSYMMETRIC: "CG needs a symmetric operator and preconditioner: use ksp_type gmres",
        R.DIVERGED_INDEFINITE_PC: "the preconditioner is not positive definite, which CG requires: use an SPD "
        "preconditioner (pc_type gamg, jacobi) or ksp_type minres/gmres",
        R.DIVERGED_INDEFINITE_MAT: "the matrix is not positive definite, which CG requires (a KKT system with "
        "multipliers is indefinite by construction): use ksp_type minres or gmres, or the direct default",
        R.DIVERGED_NANORINF: "NaN or Inf appeared in the iteration (e.g. a preconditioner dividing by a zero "
        "diagonal): use another pc_type or the direct default",
        R.DIVERGED_NULL: "the method broke down on a null-space component: use the direct default, which reports "
        "a singular system",
    }
    raise ConvergenceError(f"{head}: {fixes.get(reason, 'see the PETSc manual of KSPConvergedReason')}.")


# --------------------------------------------------------------------------- solve
def _check_system(A, b, what: str) -> tuple[sp.csr_array, npt.NDArray[np.float64]]:
    """A as real CSR and b as a real vector; InputError for shapes, types and non-finite entries."""
    try:
        Ac = sp.csr_array(A)
    except (TypeError, ValueError) as exc:
        raise InputError(f"solve_linear ({what}): A must be a sparse or dense 2D matrix, got "
                         f"{type(A).__name__} ({exc}).") from None
    bv = np.asarray(b)
    if bv.ndim == 2 and bv.shape[1] == 1:
        bv = bv[:, 0]
    if Ac.ndim != 2 or Ac.shape[0] != Ac.shape[1] or bv.ndim != 1 or Ac.shape[0] != bv.shape[0]:
        raise InputError(f"solve_linear ({what}): matrix {Ac.shape} and vector {bv.shape} do not match; expected a "
                         "square (n, n) matrix and a right-hand side of shape (n,).")
    for name, arr in (("A", Ac.data), ("b", bv)):
        if np.iscomplexobj(arr):
            raise InputError(f"solve_linear ({what}): {name} is complex ({arr.dtype}); this PETSc is real: "
                             "solve the real and imaginary parts separately.")
        if not np.issubdtype(arr.dtype, np.number) and arr.dtype != bool:
            raise InputError(f"solve_linear ({what}): {name} has dtype {arr.dtype}; expected numbers.")
        bad = ~np.isfinite(arr.astype(np.float64))
        if bad.any():
            raise InputError(f"solve_linear ({what}): {name} has {int(bad.sum())} non-finite entries (NaN or Inf); "
                             "check the model's data (moduli, loads, geometry) that produced them.")
    Ac = sp.csr_array(Ac, dtype=np.float64)
    coo = Ac.tocoo()
    on_diag = np.zeros(Ac.shape[0], dtype=bool)
    on_diag[coo.row[coo.row == coo.col]] = True
    if not on_diag.all():
        # PETSc's own factorisations (LU, ILU, ICC) need every diagonal entry stored: add the
        # missing ones as explicit zeros, so that a zero pivot is reported as such
        miss = np.flatnonzero(~on_diag)
        Ac = sp.coo_array((np.r_[coo.data, np.zeros(miss.size)], (np.r_[coo.row, miss], np.r_[coo.col, miss])),
                          shape=Ac.shape).tocsr()
    return Ac, bv.astype(np.float64)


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
    """Solve A x = b with a PETSc KSP and check the residual; failures are diagnosed by cause.

    The right-hand side is scaled to unit maximum for the solve (x scales back), so PETSc's
    absolute tolerance ``ksp_atol`` acts relative to the load and the outcome does not depend
    on the units. Options are checked where they enter (:func:`validate_petsc_options`) and
    after the solve for names PETSc never read (:func:`check_unused_options`). A MUMPS
    factorisation whose workspace estimate is too small (INFOG(1) in
    :data:`MUMPS_WORKSPACE`) is retried up to :data:`MUMPS_RETRIES` times with ICNTL(14)
    (extra workspace, %) doubled, from :data:`MUMPS_RETRY_ICNTL14`.

    Args:
        A: square sparse (or dense) real matrix.
        b: right-hand side, shape (n,) or (n, 1).
        petsc_options: overrides of :data:`DEFAULT_DIRECT` (PETSc option names without
            the prefix), e.g. ``{"ksp_type": "cg", "pc_type": "gamg"}``.
        petsc_options_prefix: options prefix of the KSP.
        comm: communicator (serial only for now).
        rtol_check: the normwise backward error |b - A x| / (|A| |x| + |b|) (infinity
            norms) must be below this (or below ``ksp_rtol`` of an iterative solve, when
            larger) after at most ``max_refinements`` steps of iterative refinement.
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

    Raises:
        InputError: bad matrix, vector, options (unknown type, non-numeric or out-of-range
            value, misspelt name) or arguments.
        SingularSystemError: evidence of singularity (null or zero pivots, a structurally
            singular matrix, a backward error the refinement cannot reduce).
        ResourceError: out of memory or workspace (after the ICNTL(14) retries).
        ConvergenceError: an iterative solve stopped (the KSP reason named) or PETSc failed
            otherwise.
    """
    A, b = _check_system(A, b, what)
    n = A.shape[0]
    if not (isinstance(rtol_check, (int, float)) and 0 < rtol_check < 1):
        raise InputError(f"solve_linear ({what}): rtol_check = {rtol_check!r}; expected a number in (0, 1), "
                         "e.g. 1e-10 (a normwise backward error).")
    if not isinstance(max_refinements, (int, np.integer)) or max_refinements < 0:
        raise InputError(f"solve_linear ({what}): max_refinements = {max_refinements!r}; expected an integer >= 0.")
    if not isinstance(block_size, (int, np.integer)) or block_size < 1 or n % block_size:
        raise InputError(f"solve_linear ({what}): block_size = {block_size!r} does not divide the {n} dofs; "
                         "expected a positive divisor (3 for displacement dofs, 1 otherwise).")
    if not isinstance(petsc_options_prefix, str) or petsc_options_prefix.startswith("-"):
        raise InputError(f"solve_linear ({what}): petsc_options_prefix = {petsc_options_prefix!r}; expected text "
                         "without a leading '-' (PETSc adds it), e.g. 'pdcuf_'.")
    if near_nullspace is not None:
        N = np.asarray(near_nullspace, dtype=np.float64)
        if N.ndim != 2 or N.shape[1] != n or not np.all(np.isfinite(N)):
            raise InputError(f"solve_linear ({what}): near_nullspace has shape {N.shape}; expected finite (nvec, {n}).")
    options = _merged_options(petsc_options, f"solve_linear ({what})")
    if n == 0:
        return np.zeros(0), SolveInfo(0, 0.0, 0, 0, {}, options, 0)
    t0 = time.perf_counter()
    Ap = petsc_matrix(A, comm, block_size=block_size)
    nns = None
    if near_nullspace is not None:
        # GAMG wants an orthonormal basis
        nns = linalg_near_nullspace(near_nullspace, comm, template=Ap)
    bp = Ap.createVecLeft()
    bp.array[:] = b
    t_convert = time.perf_counter() - t0
    try:
        xp, info = _solve_checked(Ap, bp, options, petsc_options_prefix, rtol_check, max_refinements, nns, what,
                                  ksp_setup)
        x = xp.array.copy()
        xp.destroy()
    finally:
        Ap.destroy()
        bp.destroy()
    info.times["petsc_setup"] += t_convert
    return x, info


def solve_petsc(
    A,
    b,
    petsc_options: Mapping[str, Any] | None = None,
    petsc_options_prefix: str = "pdcuf_",
    rtol_check: float = 1e-10,
    max_refinements: int = 3,
    near_nullspace=None,
    what: str = "system",
    ksp_setup: Callable[[Any], None] | None = None,
    residual: Callable[[Any, Any], None] | None = None,
):
    """:func:`solve_linear` for a system already held by PETSc (any communicator, distributed or not).

    The same options, checks, MUMPS workspace retries, refinement and diagnosis; the
    backward error and the refinement use the PETSc matrix (``MatMult``, ``MatNorm``), so a
    distributed system is never gathered.

    Args:
        A: The assembled PETSc matrix (AIJ or BAIJ; its block size as the caller wants it).
        b: The right-hand side (a PETSc Vec of A's row layout); not modified.
        petsc_options: Overrides of :data:`DEFAULT_DIRECT` (names without prefix).
        petsc_options_prefix: Options prefix of the KSP.
        rtol_check: Backward-error limit (see :func:`solve_linear`).
        max_refinements: Refinement steps reusing the factorisation.
        near_nullspace: A ``PETSc.NullSpace`` to attach as the near null space (GAMG), or None.
        what: Name used in messages.
        ksp_setup: ``ksp_setup(ksp)`` before ``setFromOptions`` (e.g. a multigrid hierarchy).
        residual: ``residual(x, r)`` writes ``b - A x`` computed more accurately than A's own
            product can (in extended precision, from the operator that A rounds) into the Vec r.
            Then, after the solve, steps ``x += A^-1 r`` with the same factorisation or
            preconditioner (an iterative KSP solves each correction to :data:`CORRECTION_RTOL`)
            until a correction is below :data:`EXTENDED_TOL` of x or stops shrinking, at most
            :data:`EXTENDED_STEPS`: the solution no longer carries cond(A) times the round-off
            of the factorisation or of the iteration, only the residual's own
            (``info.extended_refinements``: the steps taken).

    Returns:
        The solution (a new PETSc Vec of A's column layout, the caller owns it) and a :class:`SolveInfo`.
    """
    comm = A.getComm().tompi4py()
    if comm.size > 1:  # before anything can raise on one rank only
        same_on_all_ranks(comm, repr(sorted((str(k), repr(v)) for k, v in dict(petsc_options or {}).items())),
                          f"the PETSc options of the {what}")
    options = _merged_options(petsc_options, f"solve_linear ({what})")
    return _solve_checked(A, b, options, petsc_options_prefix, rtol_check, max_refinements, near_nullspace, what,
                          ksp_setup, residual)


#: Extended refinement (:func:`solve_petsc`'s ``residual``) stops when a correction is below this
#: fraction of the solution (max-norms) ...
EXTENDED_TOL: float = 1e-15
#: ... or after this many steps, or when a correction is not at least 4 times smaller than the last.
EXTENDED_STEPS: int = 4
#: Relative tolerance of an iterative KSP's correction solves in the extended refinement: each
#: step multiplies the error by about this (and adds the residual's round-off).
CORRECTION_RTOL: float = 1e-6


def _solve_checked(A, b, options: dict[str, Any], prefix: str, rtol_check: float, max_refinements: int,
                   near_nullspace, what: str, ksp_setup: Callable[[Any], None] | None,
                   residual: Callable[[Any, Any], None] | None = None):
    """The MUMPS-workspace retries around :func:`_solve_once` (PETSc objects in and out)."""
    from petsc4py import PETSc

    n = A.getSize()[0]
    scale = b.norm(PETSc.NormType.INFINITY) or 1.0
    bs = b.copy()
    bs.scale(1.0 / scale)
    scaled_residual = None
    if residual is not None:
        def scaled_residual(x, r) -> None:  # the caller's residual of the scaled system bs = b / scale
            xs = x.copy()
            xs.scale(scale)
            try:
                residual(xs, r)
            finally:
                xs.destroy()
            r.scale(1.0 / scale)
    if near_nullspace is not None:
        A.setNearNullSpace(near_nullspace)
    retries = 0
    try:
        while True:
            try:
                x, info = _solve_once(A, bs, options, prefix, rtol_check, max_refinements, what, ksp_setup,
                                      scaled_residual)
                break
            except _MumpsWorkspace as w:
                if retries >= MUMPS_RETRIES:
                    raise ResourceError(
                        f"the {what} ({n} dofs): the MUMPS factorisation ran out of workspace "
                        f"({_mumps_text(w.infog1, w.infog2)}) "
                        f"even with ICNTL(14) = {options.get('mat_mumps_icntl_14')} after {retries} retries; free "
                        "memory, raise mat_mumps_icntl_14 further or use an iterative solve (petsc_options "
                        "{'ksp_type': 'cg', 'pc_type': 'gamg'}; route='condensed-gamg' for coupled scenes).") from None
                old = options.get("mat_mumps_icntl_14")
                try:
                    new = max(MUMPS_RETRY_ICNTL14, 2 * int(float(old))) if old is not None else MUMPS_RETRY_ICNTL14
                except ValueError:
                    new = MUMPS_RETRY_ICNTL14
                options["mat_mumps_icntl_14"] = new
                retries += 1
                progress_logger.info("%s: MUMPS workspace too small (%s); retrying with ICNTL(14) = %d",
                                     what, _mumps_text(w.infog1, w.infog2), new)
    finally:
        bs.destroy()
    x.scale(scale)
    info.retries = retries
    return x, info


#: The attribute of a PETSc Mat that holds its infinity norm, when its maker knows it (:func:`set_norm_inf`).
_NORM_INF = "dolfinx_pdcuf.norm_inf"


def set_norm_inf(A, value: float) -> None:
    """Record the infinity norm of the PETSc matrix A (the largest sum of absolute values of a row), as
    its maker computed it, for :func:`norm_inf`. PETSc's SBAIJ computes it slowly (it walks the
    columns): 0.5 s, the time of 13 products, for the condensed matrix of the full S2. Only for
    a matrix whose values do not change afterwards: nothing updates the recorded value.
    """
    A.setAttr(_NORM_INF, float(value))


def norm_inf(A) -> float:
    """The infinity norm of the PETSc matrix A: as recorded by :func:`set_norm_inf`, else PETSc's."""
    from petsc4py import PETSc

    known = A.getAttr(_NORM_INF)
    return float(A.norm(PETSc.NormType.INFINITY)) if known is None else float(known)


def _solve_once(A, b, options: dict[str, Any], prefix: str, rtol_check: float, max_refinements: int, what: str,
                ksp_setup: Callable[[Any], None] | None, residual: Callable[[Any, Any], None] | None = None):
    """One KSP set-up and solve of :func:`solve_linear` (the retries wrap it); PETSc objects in and out."""
    from petsc4py import PETSc

    n = A.getSize()[0]
    comm = A.getComm()
    t1 = time.perf_counter()
    ksp = PETSc.KSP().create(comm)
    ksp.setOperators(A)
    ksp.setOptionsPrefix(prefix)
    _set_options(prefix, options)
    stage = "options"
    xp, r = A.createVecRight(), A.createVecLeft()
    normA = norm_inf(A)
    normb = b.norm(PETSc.NormType.INFINITY)

    def backward_error() -> float:
        """|b - A x|_inf / (|A|_inf |x|_inf + |b|_inf), the residual left in r."""
        A.mult(xp, r)
        r.aypx(-1.0, b)
        xn = xp.norm(PETSc.NormType.INFINITY)
        if not np.isfinite(xn):
            return float("inf")
        den = normA * xn + normb
        return float(r.norm(PETSc.NormType.INFINITY)) / (den if den > 0 else 1.0)

    try:
        if ksp_setup is not None:
            ksp_setup(ksp)
        ksp.setFromOptions()
        stage = "setup"
        ksp.setUp()
        null_pivots = _mumps_null_pivots(ksp)
        if _mumps_info(ksp, 1) < 0:
            _factor_failure(ksp, what, n, options, retry=True)
        t2 = time.perf_counter()
        if t2 - t1 > _REPORT_AFTER:
            progress_logger.info("%s: PETSc set-up (%s %s, %d dofs) took %.1f s", what, ksp.getType(),
                                 ksp.getPC().getType(), n, t2 - t1)
        progress = _ksp_progress(ksp, what, n, options)
        stage = "solving"
        ksp.solve(b, xp)
        reason = ksp.getConvergedReason()
        its = ksp.getIterationNumber()
        res = backward_error()
        # Iterative refinement with the same factorisation: slender beams and stiff/soft
        # contrasts give condition numbers where one LU solve leaves ~1e-9.
        refinements = 0
        dx = A.createVecRight()
        while reason >= 0 and res > rtol_check and refinements < max_refinements and np.isfinite(res):
            ksp.solve(r, dx)
            xp.axpy(1.0, dx)
            res = backward_error()
            refinements += 1
        dx.destroy()
        extended = 0
        if residual is not None and reason >= 0 and np.isfinite(res):
            extended = _extended_refinement(ksp, A, xp, r, residual)
            res = backward_error()
        t3 = time.perf_counter()
        if progress is not None:
            progress.close()
        check_unused_options(prefix, options, f"solve_linear ({what})")
        nb = b.norm()
        rel = float(r.norm()) / (nb if nb > 0 else 1.0) if np.isfinite(res) else np.inf
        if null_pivots > 0:
            raise SingularSystemError(
                f"the {what} ({n} dofs) is singular: the factorisation found {null_pivots} null pivot(s), i.e. that "
                "many independent motions without stiffness. Check that the structure is supported against every "
                "rigid-body motion and that no part is left floating.")
        if reason < 0:
            diagnose_divergence(reason, ksp, what, n, options, rel, retry=True)
    except PETSc.Error as exc:
        xp.destroy()
        diagnose_petsc_error(exc, ksp, stage, what, n, options, retry=True)
        raise  # pragma: no cover - diagnose_petsc_error always raises
    except BaseException:
        xp.destroy()
        raise
    finally:
        _clear_options(prefix, options)
        ksp.destroy()
        r.destroy()
    direct = str(options.get("ksp_type", "")).lower() == "preonly"
    limit = rtol_check
    if not direct:
        try:
            limit = max(rtol_check, float(options.get("ksp_rtol", 0.0)))
        except ValueError:
            pass
    # Judged by the backward error: slender beams reach cond(K) ~ 1e12, where no backward-stable
    # solve gets |b - A x| / |b| small; singular systems are caught before (supports checked
    # against the rigid-body modes) and by MUMPS's null-pivot detection.
    if res > limit:
        xp.destroy()
        if direct:
            raise SingularSystemError(
                f"the {what} ({n} dofs) could not be solved to the backward-error limit: {res:.3g} (limit {limit:g}) "
                f"after {refinements} refinement step(s), relative residual {rel:.3g}. The system is singular or "
                "nearly so: check that the structure is supported against every rigid-body motion.")
        raise ConvergenceError(
            f"the {what} ({n} dofs): {options.get('ksp_type')}/{options.get('pc_type')} stopped with "
            f"{reason_name(reason)} after {its} iteration(s), but the backward error is {res:.3g} (limit {limit:g}): "
            "PETSc's convergence test measured another residual norm; tighten ksp_rtol, set ksp_norm_type "
            "unpreconditioned, or use the direct default.")
    info = SolveInfo(n, res, its, reason, {"petsc_setup": 0.0, "factor_setup": t2 - t1, "solve": t3 - t2},
                     dict(options), refinements, extended_refinements=extended)
    return xp, info


def _extended_refinement(ksp, A, x, r, residual: Callable[[Any, Any], None]) -> int:
    """Refine x with the caller's accurate residual (:func:`solve_petsc`); the number of steps taken."""
    from petsc4py import PETSc

    inf = PETSc.NormType.INFINITY
    iterative = ksp.getType() != "preonly"
    tolerances = ksp.getTolerances()
    if iterative:
        ksp.setTolerances(rtol=max(CORRECTION_RTOL, tolerances[0]))
    dx = A.createVecRight()
    steps, last = 0, np.inf
    try:
        while steps < EXTENDED_STEPS:
            residual(x, r)
            ksp.solve(r, dx)
            if ksp.getConvergedReason() < 0:
                break  # the correction failed: keep x as it is
            step = float(dx.norm(inf))
            if not np.isfinite(step) or step > 0.25 * last:
                break  # no longer shrinking: the residual's own round-off is reached
            x.axpy(1.0, dx)
            steps += 1
            last = step
            if step <= EXTENDED_TOL * float(x.norm(inf)):
                break
    finally:
        dx.destroy()
        if iterative:
            ksp.setTolerances(rtol=tolerances[0])
    return steps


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
