"""A HIL-style loop: the exported C controller (:mod:`flexdesign.fmu.standalone`, host build
loaded with ctypes) in closed loop with the plant FMU at the sampling rate.

It is the loop a user wires with a real-time target and the arm: at each sample t_k the master
reads the plant FMU's true signals, turns them into the rig's readings with the simulated sensors
(:attr:`flexdesign.closedloop.SampledParts.rig_sensors`: the encoder's quantisation, the gauge's
noise and A/D, the same generator as the in-process loop), calls ``fdc_step`` and holds its
voltage over the plant FMU's step to t_k+1.  In double precision it reproduces ``flexdesign run``
sample for sample (Δθ = 0).
"""

from __future__ import annotations

import ctypes
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from flexdesign.compile import compile_function
from flexdesign.fmu.archive import safe_extract
from flexdesign.fmu.cosim import _instances
from flexdesign.fmu.errors import FmuInputError, FmuSimulationError
from flexdesign.fmu.inputs import whole_steps
from flexdesign.fmu.instance import CoSimulationInstance
from flexdesign.fmu.model import FmuModel

__all__ = ["HilResult", "CController", "hil_run"]


@dataclass(frozen=True)
class HilResult:
    """The run of :func:`hil_run`, at the samples t_k = k h.

    Attributes
    ----------
    t : ndarray
        Sample times.
    signals : dict of str to ndarray
        The plant FMU's outputs at t_k (``theta``, ...), ``u`` (the controller's voltage at t_k)
        the readings by name, and what the simulated sensors measured (``theta_m``,
        ``w0pp_m``: the angle and the curvature the readings encode).
    wall_time_s : float
        Wall-clock time of the loop.
    """

    t: np.ndarray
    signals: dict[str, np.ndarray]
    wall_time_s: float

    def __getitem__(self, name: str) -> np.ndarray:
        return self.signals[name]


class CController:
    """The exported library (``libfdc.so``, ``make shared``) through ctypes: one instance."""

    def __init__(self, library: Path, model: FmuModel, *, real: str, n_params: int) -> None:
        self.lib = ctypes.CDLL(str(Path(library).resolve()))
        self.real = ctypes.c_float if real == "float" else ctypes.c_double
        self.params_type = self.real * n_params  # fdc_params: fdc_real fields only
        size = ctypes.c_size_t.in_dll(self.lib, "fdc_instance_size").value
        self.instance = ctypes.create_string_buffer(size)
        self.input = ctypes.create_string_buffer(8 * max(len(model.inputs), 1) + 16)
        self.values = (ctypes.c_double * max(len(model.inputs), 1))()
        self.voltage = self.real()
        self.lib.fdc_init.restype = ctypes.c_int
        self.lib.fdc_step.restype = ctypes.c_int
        status = self.lib.fdc_init(self.instance, None)
        if status:
            raise FmuInputError(f"{library}: default parameter {status} out of its range")

    def default_params(self) -> list[float]:
        """``fdc_default_params``: the fields of ``fdc_params`` in order."""
        prm = self.params_type()
        self.lib.fdc_default_params(prm)
        return list(prm)

    def set_params(self, values: list[float]) -> int:
        """``fdc_set_params``: 0, or the 1-based position of the first value refused."""
        return int(self.lib.fdc_set_params(self.instance, self.params_type(*values)))

    def reset(self) -> None:
        """``fdc_reset``."""
        self.lib.fdc_reset(self.instance)

    def step(self, readings: np.ndarray) -> float:
        """One sample: the readings in, the voltage out."""
        self.values[:] = [float(v) for v in readings]
        self.lib.fdc_input_from(self.values, self.input)
        if self.lib.fdc_step(self.instance, self.input, ctypes.byref(self.voltage)):
            raise FmuSimulationError("the C controller's state is not finite")
        return float(self.voltage.value)


def hil_run(params: Any, library: Path, plant_fmu: Path, *, duration: float,
            real: str = "double") -> HilResult:
    """Run the C controller ``library`` (built by ``make shared`` in an exported folder of
    ``params``) with the plant FMU ``plant_fmu`` (``export-fmu --kind plant``, Co-Simulation) for
    ``duration`` seconds at the sampling period.

    Raises
    ------
    FmuInputError
        A duration that is not a positive multiple of the period.
    FmuSimulationError
        An FMI call failed, or the controller's state stopped being finite.
    """
    from flexdesign.fmu.standalone import library_model, readings, state_starts

    model, loop = library_model(params)
    h = loop.period
    n = whole_steps(duration, h, of="the period")
    sensors = compile_function(loop.parts.rig_sensors)
    first = loop.n_plant + loop.n_controller
    xs = loop.x0[first:first + loop.n_sensor + loop.n_rng]
    p = loop.p0
    controller = CController(library, model, real=real, n_params=len(model.parameters)
                             + len(state_starts(params, loop)))
    log: list[str] = []
    with tempfile.TemporaryDirectory(prefix="flexdesign_hil_") as tmp, _instances(log) as opened:
        plant = CoSimulationInstance(safe_extract(Path(plant_fmu), Path(tmp) / "plant"), "plant",
                                     None, log)
        opened.append(plant)
        names = plant.outputs
        out_vr = plant.references(names)
        out_buf = (ctypes.c_double * len(names))()
        in_vr = plant.references(["u"])
        in_buf = (ctypes.c_double * 1)()
        rows = np.empty((n, len(names)))
        volts = np.empty(n)
        read = np.empty((n, len(model.inputs)))
        measured = np.empty((n, 2))
        start = time.perf_counter()
        for k in range(n):
            plant.get(out_vr, out_buf)
            rows[k] = out_buf[:]
            true = dict(zip(names, rows[k], strict=True))
            y = np.array([true[name] for name in ("theta", "theta_dot", "w0pp", "w0pp_dot")])
            theta_m, w0pp_m, rng_next = sensors(y, xs, p)
            xs = np.concatenate([xs[:loop.n_sensor], np.asarray(rng_next).ravel()])
            measured[k] = float(theta_m), float(w0pp_m)
            read[k] = readings(model, loop, float(theta_m), float(w0pp_m), true)[0]
            volts[k] = controller.step(read[k])
            in_buf[0] = volts[k]
            plant.set(in_vr, in_buf)
            plant.do_step(k * h, h)
        wall = time.perf_counter() - start
    signals = {name: rows[:, i] for i, name in enumerate(names)} | {"u": volts}
    signals |= {v.name: read[:, i] for i, v in enumerate(model.inputs)}
    signals |= {"theta_m": measured[:, 0], "w0pp_m": measured[:, 1]}
    return HilResult(t=np.arange(n) * h, signals=signals, wall_time_s=wall)
