"""Exceptions raised by the :mod:`flexdesign` package.

Every error subclasses a builtin so that callers can catch it generically, and every message names
the offending key or signal and the rule it broke.
"""

from __future__ import annotations

__all__ = ["ParameterError", "SimulationDiverged", "CalibrationError", "CompilerError",
           "RenamedKeyWarning"]


class ParameterError(ValueError):
    """A parameter set or a user option is invalid (unknown key, wrong type, rule broken)."""


class RenamedKeyWarning(FutureWarning):
    """A configuration key was renamed: the old name still works, mapped to the new one."""


class CalibrationError(ParameterError):
    """The link cannot be calibrated to the requested natural frequencies (bad input: a
    :class:`ParameterError`)."""


class CompilerError(RuntimeError):
    """Strict mode (``FLEXDESIGN_STRICT=1``): no C compiler, or the compilation failed."""


class SimulationDiverged(RuntimeError):
    """A simulation produced NaN/inf or left the sane state bounds.

    Attributes
    ----------
    time : float
        Simulation time [s] of the first bad sample.
    signal : str
        Name of the first signal found bad.
    """

    def __init__(self, message: str, *, time: float, signal: str) -> None:
        super().__init__(message)
        self.time = time
        self.signal = signal
