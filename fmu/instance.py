"""A thin wrapper around FMPy's FMI 3 Model Exchange API for fixed-step drivers.

Used by the co-simulation master (:mod:`fmu.cosim`) and the robustness drivers
(:mod:`fmu.stress`): instantiate, initialise, then set time/states, get/set values by value
reference with preallocated ``ctypes`` buffers, and free.
"""

from __future__ import annotations

import ctypes
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from fmu.errors import FmuInputError

__all__ = ["ModelExchangeInstance"]


class ModelExchangeInstance:
    """One instantiated, initialised FMI 3 Model Exchange FMU (in continuous-time mode).

    Parameters
    ----------
    unzipdir : Path
        Extracted FMU directory.
    label : str
        Instance name (also prefixes log messages).
    start_values : mapping, optional
        Values set before initialisation, by variable name.
    log : list of str
        Receives the FMU's log messages.
    """

    def __init__(self, unzipdir: Path, label: str,
                 start_values: Mapping[str, float] | None, log: list[str]) -> None:
        from fmpy import read_model_description
        from fmpy.fmi3 import FMU3Model

        self.md = read_model_description(str(unzipdir))
        if self.md.modelExchange is None:
            raise FmuInputError(f"{label}: not a Model Exchange FMU")
        self.label = label
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.inputs = [v.name for v in self.md.modelVariables if v.causality == "input"]
        self.outputs = [v.name for v in self.md.modelVariables if v.causality == "output"]
        self.nx = self.md.numberOfContinuousStates
        self._x = (ctypes.c_double * max(self.nx, 1))()
        self._dx = (ctypes.c_double * max(self.nx, 1))()
        self._log = log

        def logger(env: Any, status: int, category: bytes, message: bytes) -> None:
            self._log.append(f"{label}: {message.decode('utf-8', 'replace')}")

        self.fmu = FMU3Model(guid=self.md.instantiationToken, unzipDirectory=str(unzipdir),
                             modelIdentifier=self.md.modelExchange.modelIdentifier,
                             instanceName=label)
        self.fmu.instantiate(logMessage=logger)
        self._alive = True
        try:
            if start_values:
                unknown = sorted(set(start_values) - set(self.vr))
                if unknown:
                    raise FmuInputError(f"{label}: no variables named {unknown}")
                self.fmu.setFloat64([self.vr[n] for n in start_values],
                                    [float(v) for v in start_values.values()])
            self.fmu.enterInitializationMode(startTime=0.0)
            self.fmu.exitInitializationMode()
            self.fmu.updateDiscreteStates()
            self.fmu.enterContinuousTimeMode()
        except BaseException:
            self.free()
            raise

    def references(self, names: Sequence[str]) -> ctypes.Array:
        return (ctypes.c_uint32 * len(names))(*(self.vr[n] for n in names))

    def get(self, vrs: ctypes.Array, out: ctypes.Array) -> None:
        self.fmu.fmi3GetFloat64(self.fmu.component, vrs, len(vrs), out, len(out))

    def set(self, vrs: ctypes.Array, values: ctypes.Array) -> None:
        self.fmu.fmi3SetFloat64(self.fmu.component, vrs, len(vrs), values, len(values))

    def states(self) -> np.ndarray:
        if self.nx:
            self.fmu.fmi3GetContinuousStates(self.fmu.component, self._x, self.nx)
        return np.array(self._x[:self.nx])

    def set_time_and_states(self, t: float, x: np.ndarray) -> None:
        self.fmu.fmi3SetTime(self.fmu.component, t)
        if self.nx:
            self._x[:] = x.tolist()
            self.fmu.fmi3SetContinuousStates(self.fmu.component, self._x, self.nx)

    def derivatives(self) -> np.ndarray:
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

    def free(self) -> None:
        if self._alive:
            self._alive = False
            try:
                self.fmu.terminate()
            finally:
                self.fmu.freeInstance()
