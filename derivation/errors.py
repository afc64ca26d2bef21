"""Errors raised by the :mod:`derivation` package.

All errors subclass builtin exceptions so callers can catch them generically.
"""

from __future__ import annotations

__all__ = ["DerivationError", "ParameterError"]


class ParameterError(ValueError):
    """A numeric argument violates its documented rule (e.g. a negative mass ratio)."""


class DerivationError(RuntimeError):
    """A symbolic step did not produce the structure it must have (e.g. a non-zero remainder).

    Raised when an intermediate derivation result contradicts an identity the algorithm relies on,
    so that no report is ever built from a silently broken derivation.
    """
