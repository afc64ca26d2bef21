"""What a user gives the FMU package, in the vocabulary of :mod:`flexdesign.schema`.

:data:`INPUTS` is the table of every argument of ``export-fmu``, ``export-ssp``, ``export-c``,
``validate-fmu`` and the package's drivers (co-simulation masters, FMPy and fmusim runs, the
instance and HIL runs, the fuzzer) that has a rule of its own: a kind, a version, an interface,
a timing, a precision, a platform, a solver, a time, a step, a tolerance, a count, a file's
ending.  Each is checked with :func:`check_input` (:func:`flexdesign.schema.check`), so a bad
value reads as every other input's does::

    kind: must be one of closed-loop, plant, controller, got 'closedloop' (did you mean 'closed-loop'?)

A rule that ties one argument to another (a duration that is a whole number of steps, an output
interval within the duration) has the same shape (:func:`whole_steps`,
:func:`flexdesign.schema.rule_error`).  The command line's options of the same names read these
rules (:data:`flexdesign.options.RULES_OF`); the defaults stay in :mod:`flexdesign.defaults`.

This module imports nothing of the package but its errors and the platforms' table, so the
command line reads it without loading CasADi.
"""

from __future__ import annotations

from typing import Any

from flexdesign.fmu.errors import FmuInputError
from flexdesign.fmu.platforms import PLATFORM
from flexdesign.schema import DURATION, FieldInfo, check, rule_error

__all__ = ["KINDS", "FMI_VERSIONS", "INTERFACES", "TIMINGS", "REALS", "ORDERS", "FMPY_SOLVERS",
           "FMUSIM_SOLVERS", "INPUTS", "check_input", "whole_steps"]

#: FMU kinds of the project (``flexdesign export-fmu --kind``).
KINDS: tuple[str, ...] = ("closed-loop", "plant", "controller")
#: FMI versions (``--fmi-version``).
FMI_VERSIONS: tuple[int, ...] = (2, 3)
#: Interfaces: Co-Simulation, Model Exchange (``--interface``).
INTERFACES: tuple[str, ...] = ("cs", "me")
#: Timings: the sampled digital controller, or continuous (``--timing``).
TIMINGS: tuple[str, ...] = ("sampled", "continuous")
#: Precisions of the standalone controller library (``flexdesign export-c --real``).
REALS: tuple[str, ...] = ("double", "float")
#: Orders of the co-simulation master's steps (:func:`flexdesign.fmu.cosim.run_cs_master`).
ORDERS: tuple[str, ...] = ("gauss-seidel", "jacobi")
#: Model Exchange solvers of an FMPy run (:func:`flexdesign.fmu.validate.simulate_fmu_file`).
FMPY_SOLVERS: tuple[str, ...] = ("CVode", "Euler")
#: Model Exchange solvers of an fmusim run (:class:`flexdesign.fmu.fmusim.Fmusim`).
FMUSIM_SOLVERS: tuple[str, ...] = ("cvode", "euler")

_TIME = "positive"  # a time of a run, an interval, a step: > 0 and finite

#: Every argument of the package with a rule, by the name its functions take (``where`` of the
#: message).
INPUTS: dict[str, FieldInfo] = {
    "kind": FieldInfo("", "the system of the FMU: the closed loop, the plant or the controller",
                      "choice", choices=KINDS),
    "fmi_version": FieldInfo("", "FMI version", "choice", choices=FMI_VERSIONS),
    "interface": FieldInfo("", "Co-Simulation or Model Exchange", "choice", choices=INTERFACES),
    "timing": FieldInfo("", "the digital controller at its period or the continuous one",
                        "choice", choices=TIMINGS),
    "real": FieldInfo("", "precision the standalone library computes in", "choice",
                      choices=REALS),
    "platforms": PLATFORM,
    "path": FieldInfo("", "the FMU file written", "path", suffix=".fmu"),
    "ssp_path": FieldInfo("", "the SSP file written", "path", suffix=".ssp"),
    "stop_time": FieldInfo("s", "DefaultExperiment stopTime of the FMU", _TIME),
    "reference_duration": FieldInfo("s", "length of the shipped in-process reference", _TIME),
    "duration": DURATION,
    "step": FieldInfo("s", "communication step: of a co-simulation, of an instance run, of an "
                      "exported system's FMU", _TIME),
    "output_interval": FieldInfo("s", "output interval of an FMU run", _TIME),
    "step_size": FieldInfo("s", "the fixed step of an Euler run", _TIME),
    "solver": FieldInfo("", "Model Exchange solver of an FMPy run", "choice",
                        choices=FMPY_SOLVERS),
    "order": FieldInfo("", "order of the co-simulation master's steps", "choice",
                       choices=ORDERS),
    "tolerance.atol": FieldInfo("", "absolute part of the allowed deviation", "nonnegative"),
    "tolerance.rtol": FieldInfo("", "relative part of the allowed deviation (of the reference's "
                                "peak)", "nonnegative"),
    "fmusim.solver": FieldInfo("", "Model Exchange solver of an fmusim run", "choice",
                               choices=FMUSIM_SOLVERS),
    "fmusim.tolerance": FieldInfo("", "CVODE relative tolerance of an fmusim run", "positive"),
    "relative_tolerance": FieldInfo("", "CVode relative tolerance of an FMPy run", "positive"),
    "calls": FieldInfo("", "FMI calls of a fuzzing run", "count"),
    "seed": FieldInfo("", "seed of the fuzzing harness's random sequence", "seed"),
    "timeout": FieldInfo("s", "wall-clock limit of a fuzzing run", _TIME),
    "cycles": FieldInfo("", "load/instantiate/simulate/free cycles", "count"),
    "warmup": FieldInfo("", "cycles left out of the growth figure", "count"),
}


def check_input(name: str, value: Any, *, where: str | None = None) -> Any:
    """Check ``value`` of argument ``name`` by its rule in :data:`INPUTS`; return it normalised
    (:func:`flexdesign.schema.check`: a time as a float).

    Raises
    ------
    FmuInputError
        ``<where>: <rule sentence>, got <value>`` (``where`` defaults to ``name``).
    """
    return check(where or name, INPUTS[name], value, error=FmuInputError)


def whole_steps(duration: float, step: float, *, where: str = "duration",
                of: str = "step") -> int:
    """The number of steps ``step`` in ``duration``, both checked as times (> 0, finite);
    ``duration`` must be a whole number of them (to 1e-9 of ``max(1, duration)``).

    Raises
    ------
    FmuInputError
        ``duration: must be a multiple of step 0.001, got 0.0015`` (``where`` and ``of`` name
        the two: ``of="the period"``).
    """
    duration = check_input("duration", duration, where=where)
    step = check_input("step", step, where=of)
    n = int(round(duration / step))
    if n < 1 or abs(n * step - duration) > 1e-9 * max(1.0, duration):
        raise rule_error(where, f"must be a multiple of {of} {step:g}", duration, error=FmuInputError)
    return n
