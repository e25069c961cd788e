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


class SingularSystemError(PDCUFError, RuntimeError):
    """The assembled system is singular (e.g. an unsupported structure) or the solve failed."""
