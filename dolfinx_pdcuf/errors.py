"""The package's own exception hierarchy.

User mistakes raise ``ValueError``/``TypeError`` subclasses where the bad input enters, so
that callers can catch them with the builtin types as well as with ours.
"""

from __future__ import annotations


class PDCUFError(Exception):
    """Base class of all errors raised by dolfinx_pdcuf on purpose."""


class InputError(PDCUFError, ValueError):
    """Invalid user input: the message says what was given, what was expected, how to fix it."""


class OutsideDomainError(InputError):
    """A point given for evaluation lies outside the cross-section or body."""


class CompilerError(PDCUFError, RuntimeError):
    """The package's compiled kernels (:mod:`dolfinx_pdcuf.native`) could not be built: no C
    compiler, a failing one (set ``CC``) or an unwritable cache (set ``DOLFINX_PDCUF_CACHE_DIR``).
    """


class SingularSystemError(PDCUFError, RuntimeError):
    """The assembled system is singular (e.g. an unsupported structure) or the solve failed.

    The subclasses :class:`ResourceError` and :class:`ConvergenceError` name the other causes.
    """


class ResourceError(SingularSystemError):
    """The solve ran out of memory or workspace (not a singular system): free memory or use an iterative solve.

    A subclass of :class:`SingularSystemError` so that callers catching a failed solve catch it too.
    """


class ConvergenceError(SingularSystemError):
    """The solver stopped without an answer for another reason than singularity or resources.

    E.g. an iterative solve reaching its iteration limit (``KSP_DIVERGED_ITS``) or an
    indefinite preconditioner under CG; a subclass of :class:`SingularSystemError` so that
    callers catching a failed solve catch it too.
    """
