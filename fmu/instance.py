"""Thin wrappers around FMPy's low-level FMI API for the package's own drivers.

* :class:`CoSimulationInstance` -- an FMI 2.0 or 3.0 Co-Simulation FMU: instantiate, set start
  values, initialise, ``do_step``, get/set by value reference with preallocated ``ctypes``
  buffers, FMU state get/set/serialize, free.  Used by the co-simulation master
  (:mod:`flexdesign.fmu.cosim`), the SSP runner (:mod:`flexdesign.fmu.ssp`) and the robustness drivers
  (:mod:`flexdesign.fmu.stress`).
* :class:`ModelExchangeInstance` -- an FMI 3.0 Model Exchange FMU in continuous-time mode, set
  time/states and read derivatives (the RK4 master of :mod:`flexdesign.fmu.cosim`,
  :mod:`flexdesign.fmu.stress`).
"""

from __future__ import annotations

import ctypes
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from flexdesign.fmu.errors import FmuInputError
from flexdesign.schema import did_you_mean

__all__ = ["CoSimulationInstance", "ModelExchangeInstance"]


def _logger_for(label: str, log: list[str]):
    def logger(*args: Any) -> None:
        message = args[-1]
        text = message.decode("utf-8", "replace") if isinstance(message, bytes) else str(message)
        log.append(f"{label}: {text}")
    return logger


class _Instance:
    """What both interfaces share: the model description, value references, buffers.

    Parameters of the subclasses: ``unzipdir`` (extracted FMU directory), ``label`` (instance
    name, also prefixes log messages), ``start_values`` (values set before initialisation, by
    variable name), ``log`` (receives the FMU's log messages).
    """

    def __init__(self, unzipdir: Path, label: str, log: list[str]) -> None:
        from fmpy import read_model_description

        self.md = read_model_description(str(unzipdir))
        self.label = label
        self.unzipdir = unzipdir
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.inputs = [v.name for v in self.md.modelVariables if v.causality == "input"]
        self.outputs = [v.name for v in self.md.modelVariables if v.causality == "output"]
        self.fmi3 = self.md.fmiVersion.startswith("3")
        self._log = log
        self._alive = False
        self.fmu: Any = None

    def references(self, names: Sequence[str]) -> ctypes.Array:
        """``ctypes`` array of the value references of ``names``."""
        unknown = sorted(set(names) - set(self.vr))
        if unknown:
            raise FmuInputError(f"{self.label}: no variables named {unknown}"
                                f"{did_you_mean(unknown[0], self.vr)}")
        return (ctypes.c_uint32 * len(names))(*(self.vr[n] for n in names))

    def get(self, vrs: ctypes.Array, out: ctypes.Array) -> None:
        """Read values into ``out``."""
        if self.fmi3:
            self.fmu.fmi3GetFloat64(self.fmu.component, vrs, len(vrs), out, len(out))
        else:
            self.fmu.fmi2GetReal(self.fmu.component, vrs, len(vrs), out)

    def set(self, vrs: ctypes.Array, values: ctypes.Array) -> None:
        """Write ``values``."""
        if self.fmi3:
            self.fmu.fmi3SetFloat64(self.fmu.component, vrs, len(vrs), values, len(values))
        else:
            self.fmu.fmi2SetReal(self.fmu.component, vrs, len(vrs), values)

    def values(self, names: Sequence[str]) -> dict[str, float]:
        """Current values by name (convenience; allocates)."""
        buf = (ctypes.c_double * len(names))()
        self.get(self.references(names), buf)
        return dict(zip(names, buf[:], strict=True))

    def _start(self, start_values: Mapping[str, float] | None) -> None:
        if start_values:
            names = list(start_values)
            self.set(self.references(names),
                     (ctypes.c_double * len(names))(*map(float, start_values.values())))

    def free(self) -> None:
        """Terminate and free the instance (idempotent)."""
        if self._alive:
            self._alive = False
            try:
                self.fmu.terminate()
            finally:
                self.fmu.freeInstance()


class CoSimulationInstance(_Instance):
    """One instantiated, initialised Co-Simulation FMU (FMI 2.0 or 3.0) in step mode (parameters
    as ``_Instance``, and ``start_time``, the start of the experiment)."""

    def __init__(self, unzipdir: Path, label: str, start_values: Mapping[str, float] | None,
                 log: list[str], *, start_time: float = 0.0) -> None:
        super().__init__(unzipdir, label, log)
        if self.md.coSimulation is None:
            raise FmuInputError(f"{label}: not a Co-Simulation FMU")
        kwargs = dict(guid=self.md.guid, unzipDirectory=str(unzipdir),
                      modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=label)
        logger = _logger_for(label, log)
        if self.fmi3:
            from fmpy.fmi3 import FMU3Slave

            self.fmu = FMU3Slave(**kwargs)
            self.fmu.instantiate(logMessage=lambda env, status, cat, msg: logger(msg))
        else:
            from fmpy.fmi2 import (
                FMU2Slave,
                defaultCallbacks,
                fmi2CallbackFunctions,
                fmi2CallbackLoggerTYPE,
            )

            self.fmu = FMU2Slave(**kwargs)
            self._callbacks = fmi2CallbackFunctions()
            self._callbacks.logger = fmi2CallbackLoggerTYPE(
                lambda env, name, status, cat, msg: logger(msg))
            self._callbacks.allocateMemory = defaultCallbacks.allocateMemory
            self._callbacks.freeMemory = defaultCallbacks.freeMemory
            self.fmu.instantiate(callbacks=self._callbacks)
        self._alive = True
        try:
            if not self.fmi3:
                self.fmu.setupExperiment(startTime=start_time)
            self._start(start_values)
            if self.fmi3:
                self.fmu.enterInitializationMode(startTime=start_time)
            else:
                self.fmu.enterInitializationMode()
            self.fmu.exitInitializationMode()
        except BaseException:
            self.free()
            raise
        self._step = self.fmu.fmi3DoStep if self.fmi3 else self.fmu.fmi2DoStep
        self._flags = [ctypes.c_bool() for _ in range(3)] + [ctypes.c_double()]

    def do_step(self, t: float, h: float) -> None:
        """One communication step from ``t`` to ``t + h``."""
        if self.fmi3:
            f = self._flags
            self._step(self.fmu.component, t, h, True, ctypes.byref(f[0]), ctypes.byref(f[1]),
                       ctypes.byref(f[2]), ctypes.byref(f[3]))
        else:
            self._step(self.fmu.component, t, h, 1)

    def get_state(self) -> Any:
        """The FMU state (``fmi2GetFMUstate`` / ``fmi3GetFMUState``)."""
        return self.fmu.getFMUState()

    def set_state(self, state: Any) -> None:
        """Restore an FMU state."""
        self.fmu.setFMUState(state)

    def free_state(self, state: Any) -> None:
        """Free an FMU state."""
        self.fmu.freeFMUState(state)

    def serialize(self, state: Any) -> bytes:
        """Serialized form of an FMU state."""
        return self.fmu.serializeFMUState(state)

    def deserialize(self, data: bytes) -> Any:
        """FMU state from its serialized form."""
        return self.fmu.deserializeFMUState(data)


class ModelExchangeInstance(_Instance):
    """One instantiated, initialised FMI 3.0 Model Exchange FMU in continuous-time mode
    (parameters as ``_Instance``)."""

    def __init__(self, unzipdir: Path, label: str,
                 start_values: Mapping[str, float] | None, log: list[str]) -> None:
        from fmpy.fmi3 import FMU3Model

        super().__init__(unzipdir, label, log)
        if self.md.modelExchange is None or not self.fmi3:
            raise FmuInputError(f"{label}: not an FMI 3.0 Model Exchange FMU")
        self.nx = self.md.numberOfContinuousStates
        self._x = (ctypes.c_double * max(self.nx, 1))()
        self._dx = (ctypes.c_double * max(self.nx, 1))()
        logger = _logger_for(label, log)
        self.fmu = FMU3Model(guid=self.md.instantiationToken, unzipDirectory=str(unzipdir),
                             modelIdentifier=self.md.modelExchange.modelIdentifier,
                             instanceName=label)
        self.fmu.instantiate(logMessage=lambda env, status, cat, msg: logger(msg))
        self._alive = True
        try:
            self._start(start_values)
            self.fmu.enterInitializationMode(startTime=0.0)
            self.fmu.exitInitializationMode()
            self.fmu.updateDiscreteStates()
            self.fmu.enterContinuousTimeMode()
        except BaseException:
            self.free()
            raise

    def states(self) -> np.ndarray:
        """Continuous states."""
        if self.nx:
            self.fmu.fmi3GetContinuousStates(self.fmu.component, self._x, self.nx)
        return np.array(self._x[:self.nx])

    def set_time_and_states(self, t: float, x: np.ndarray) -> None:
        """Set time and continuous states."""
        self.fmu.fmi3SetTime(self.fmu.component, t)
        if self.nx:
            self._x[:] = x.tolist()
            self.fmu.fmi3SetContinuousStates(self.fmu.component, self._x, self.nx)

    def derivatives(self) -> np.ndarray:
        """State derivatives at the current time and states."""
        if self.nx:
            self.fmu.fmi3GetContinuousStateDerivatives(self.fmu.component, self._dx, self.nx)
        return np.array(self._dx[:self.nx])

    def direct_dependencies(self, output: str) -> set[str]:
        """Inputs an output depends on directly (all inputs when not declared)."""
        for unknown in self.md.outputs:
            if unknown.variable.name == output:
                if unknown.dependencies is None:
                    return set(self.inputs)
                return {d.name for d in unknown.dependencies if d.causality == "input"}
        return set(self.inputs)
