"""Exceptions raised by the :mod:`fmu` package.

Every error subclasses a builtin so that callers can catch it generically.  Errors caused by what
the caller passed in (an unknown FMU kind, an unknown variable name, a bad tolerance) subclass
:class:`flexdesign.errors.ParameterError`, itself a :class:`ValueError`, so that the command line
maps them to exit status 2.
"""

from __future__ import annotations

from collections.abc import Sequence

from flexdesign.errors import ParameterError, SimulationDiverged

__all__ = [
    "ReferenceDiverged",
    "FmuExportError",
    "FmuInputError",
    "FmuSimulationError",
    "FmuValidationError",
    "FmusimUnavailable",
    "ToolchainMissing",
]


class FmuInputError(ParameterError):
    """An argument given to an :mod:`fmu` function is invalid (names the argument and the rule)."""


class FmuExportError(RuntimeError):
    """Generating, patching, compiling or packing an FMU failed."""


class FmuValidationError(RuntimeError):
    """An FMU failed validation.

    Attributes
    ----------
    problems : list of str
        One readable sentence per problem found.
    """

    def __init__(self, message: str, *, problems: Sequence[str]) -> None:
        super().__init__(message)
        self.problems = list(problems)


class FmuSimulationError(RuntimeError):
    """Running an FMU through FMPy failed (an FMI call returned an error status).

    Attributes
    ----------
    messages : list of str
        Log messages the FMU sent through its ``logMessage`` callback before failing.
    """

    def __init__(self, message: str, *, messages: Sequence[str] = ()) -> None:
        super().__init__(message)
        self.messages = list(messages)


class FmusimUnavailable(RuntimeError):
    """fmusim (the FMI project's reference simulator, a test tool) cannot be built or found;
    the message says why (missing sources, missing Debian packages, a failed build)."""


class ToolchainMissing(FmuInputError):
    """A platform asked of ``export-fmu --platforms`` has no cross compiler here; the message
    names the platform and what to install."""


class ReferenceDiverged(SimulationDiverged):
    """The in-process run an FMU is exported with or validated against diverges before the
    duration asked for: an FMU of that loop stops there with an error status, so ``export-fmu``
    writes nothing (unless told to ship the reference up to the divergence) and ``validate-fmu``
    fails.  ``.time`` and ``.signal`` are the divergence's; the message says both, the duration
    asked for and what to do."""
