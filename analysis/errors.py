"""Exceptions raised by the :mod:`analysis` package.

Each subclasses a builtin (through :class:`flexdesign.errors.ParameterError`, a ``ValueError``), so a
caller that already catches the core's parameter errors - the CLI maps them to exit code 2 - catches
these too.  Messages name the offending option and the rule it broke.
"""

from __future__ import annotations

from flexdesign.errors import ParameterError as _CoreParameterError

__all__ = ["AnalysisInputError", "OperatingPointError", "TuneSpecError", "IdentificationFailed"]


class AnalysisInputError(_CoreParameterError):
    """An option of an analysis function is invalid (unknown name, out-of-range value, bad grid)."""


class OperatingPointError(_CoreParameterError):
    """No consistent operating point exists for the requested name and parameter set."""


class TuneSpecError(AnalysisInputError):
    """A tuning spec is invalid (unknown key, bad bounds, weights, constraints or scenarios)."""


class IdentificationFailed(RuntimeError):
    """The estimator did not converge from any start: the fit failed, and nothing is written (the
    CLI exits 1, "checked and failed")."""
