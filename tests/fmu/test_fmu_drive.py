"""The drive (lag, voltage limit, anti-windup) and the gauge's analogue low-pass in the FMUs: they
are parameters of the FMUs, the controller FMU still reads the true signals, and validated runs
agree with the in-process loop as those of the ideal hardware do."""

from __future__ import annotations

import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import pytest

from flexdesign.closedloop import MEASURED
from flexdesign.fmu.export import export_kind
from flexdesign.fmu.validate import validate_against_simulation
from flexdesign.params import load_params

#: Seven FMUs exported with the drive (the module fixture) and validated against simulations:
#: 14 s CPU for the module with a warm compile cache, 25 s with a cold one (7-8 s in two tests).
pytestmark = pytest.mark.slow

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
#: A 1 ms drive lag, a 12 V limit and the paper's 1 kHz gauge filter, on gains that keep their
#: margins with them (the paper's gains diverge with a 1 ms lag).
HARDWARE = {"drive": {"tau_e": 1e-3, "u_max": 12.0}, "sensors": {"gauge_filter_hz": 1000.0}}


@pytest.fixture(scope="module")
def hardware():
    return load_params(EXAMPLES / "checked_gains.toml").with_overrides(HARDWARE)


@pytest.fixture(scope="module")
def fmus(hardware, tmp_path_factory):
    folder = tmp_path_factory.mktemp("drive_fmus")
    cache: dict[tuple, Path] = {}

    def get(kind, fmi_version=2, interface="cs", timing="sampled", params=None):
        key = (kind, fmi_version, interface, timing, params is not None)
        if key not in cache:
            cache[key] = export_kind(kind, params or hardware, folder / f"{kind}_{len(cache)}.fmu",
                                     fmi_version=fmi_version, interface=interface, timing=timing,
                                     reference_duration=1.0)
        return cache[key]

    return get


def _variables(path: Path) -> dict[str, tuple[str, str]]:
    with zipfile.ZipFile(path) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    return {v.get("name"): (v.get("causality"), v.get("variability"))
            for v in root.iter("ScalarVariable")}


def test_the_drive_and_the_gauge_filter_are_parameters_and_states_of_the_fmus(fmus):
    closed = _variables(fmus("closed-loop"))
    for name in ("tau_e", "u_max", "gauge_filter_hz"):
        assert closed[name][0] == "parameter", name
    assert {"x_u_drive", "x_w0pp_gauge"} <= set(closed)
    controller = _variables(fmus("controller"))
    assert [n for n, (c, _) in controller.items() if c == "input"] == [v.name for v in MEASURED]
    assert controller["u_max"][0] == "parameter"          # its anti-windup sees the limit
    assert "tau_e" not in controller and "gauge_filter_hz" not in controller
    plant = _variables(fmus("plant"))
    assert {"tau_e", "u_max", "gauge_filter_hz"} <= {n for n, (c, _) in plant.items()
                                                      if c == "parameter"}


def test_the_closed_loop_with_a_1_ms_drive_lag_validates_as_the_ideal_one(fmus, hardware):
    report = validate_against_simulation(fmus("closed-loop"), hardware, duration=10.0)
    assert report.passed, report.summary()
    assert report.deviations["theta"] == 0.0 and report.deviations["u"] == 0.0


@pytest.mark.parametrize("kind, interface", [("plant", "cs"), ("controller", "cs"),
                                             ("plant", "me")])
def test_plant_and_controller_with_the_drive_validate(fmus, hardware, kind, interface):
    report = validate_against_simulation(fmus(kind, 2, interface), hardware, duration=3.0)
    assert report.passed, report.summary()


def test_model_exchange_closed_loop_with_the_drive_validates(fmus, hardware):
    ideal = hardware.with_overrides({"sensors": {"ideal": True}})
    report = validate_against_simulation(fmus("closed-loop", 3, "me", params=ideal), ideal,
                                         duration=2.0)
    assert report.passed, report.summary()
    # replayed on its own samples, with the lag's and the filter's states among the plant's
    replayed = report.runs[1]
    assert replayed.label.endswith("replayed on its own samples")
    assert {"u", "u_command", "x_theta (1 period)"} <= set(replayed.allowed)


def test_continuous_timing_with_the_drive_validates(fmus, hardware):
    report = validate_against_simulation(fmus("closed-loop", 3, "me", "continuous"), hardware,
                                         duration=3.0)
    assert report.passed, report.summary()
    assert report.deviations["theta"] <= 1e-4


def test_u_applied_is_the_voltage_at_the_motor_and_u_command_the_drives_input(fmus):
    """With the FMU's own start values (no parameter set from outside, so a binary whose table
    started u_max elsewhere would show): the command passes 12 V, the voltage at the motor is
    the drive's lag state and stays within the limit; the plant FMU driven at 20 V the same."""
    import numpy as np

    from flexdesign.fmu.validate import simulate_fmu_file

    closed = fmus("closed-loop")
    run = simulate_fmu_file(closed, duration=2.0, output_interval=1e-3,
                            outputs=["u_command", "u_applied", "x_u_drive"])
    assert np.max(np.abs(run["u_command"])) > 13.0
    np.testing.assert_array_equal(run["u_applied"], run["x_u_drive"])
    assert 11.9 < np.max(np.abs(run["u_applied"])) <= 12.0
    with zipfile.ZipFile(closed) as z:
        described = {v.get("name"): v.get("description")
                     for v in ET.fromstring(z.read("modelDescription.xml")).iter("ScalarVariable")}
    assert "applies to the motor" in described["u_applied"] and "command" in described["u_command"]
    plant = simulate_fmu_file(fmus("plant"), duration=0.05, output_interval=1e-3,
                              start_values={"u": 20.0}, outputs=["u_applied"])
    lag = 1 - np.exp(-plant.time / HARDWARE["drive"]["tau_e"])   # the lag's step response to 12 V
    np.testing.assert_allclose(plant["u_applied"], 12.0 * lag, rtol=0, atol=1e-9)


class _Instance:
    """One FMI 2 instance of an FMU (FMPy's API, call by call), collecting its log."""

    def __init__(self, unzipped: Path, cs: bool) -> None:
        from fmpy import read_model_description
        from fmpy.fmi2 import defaultCallbacks, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE

        self.unzipped, self.cs = unzipped, cs
        self.md = read_model_description(str(unzipped))
        self.log: list[str] = []
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.outputs = [v.valueReference for v in self.md.modelVariables
                        if v.causality == "output"]
        # our own logger, kept alive with the instance (as tests/fmu/test_fmu_clock.py does)
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = fmi2CallbackLoggerTYPE(
            lambda env, name, status, category, message: self.log.append(message.decode()))
        self._callbacks.allocateMemory = defaultCallbacks.allocateMemory
        self._callbacks.freeMemory = defaultCallbacks.freeMemory

    def run(self, name: str, value: float) -> list[float] | None:
        """Set parameter ``name`` at the start and evaluate everything once (ME: derivatives,
        outputs, event indicators; CS: 50 steps of 1 ms); the values, or None when the FMU
        refused with an error status (and a message)."""
        from fmpy.fmi1 import FMICallException
        from fmpy.fmi2 import FMU2Model, FMU2Slave

        self.log.clear()
        kind = self.md.coSimulation if self.cs else self.md.modelExchange
        # a new object each time: FMPy's freeInstance unloads the library
        self.fmu = (FMU2Slave if self.cs else FMU2Model)(
            guid=self.md.guid, unzipDirectory=str(self.unzipped),
            modelIdentifier=kind.modelIdentifier, instanceName="ranges")
        self.fmu.instantiate(callbacks=self._callbacks, loggingOn=True)
        try:
            self.fmu.setupExperiment(startTime=0.0)
            self.fmu.enterInitializationMode()
            self.fmu.setReal([self.vr[name]], [value])
            self.fmu.exitInitializationMode()
            if self.cs:
                for k in range(50):
                    self.fmu.doStep(currentCommunicationPoint=k * 1e-3, communicationStepSize=1e-3)
                return list(self.fmu.getReal(self.outputs))
            self.fmu.enterContinuousTimeMode()
            import ctypes

            nx, ni = self.md.numberOfContinuousStates, self.md.numberOfEventIndicators
            dx, z = (ctypes.c_double * nx)(), (ctypes.c_double * ni)()
            self.fmu.getDerivatives(dx, nx)
            self.fmu.getEventIndicators(z, ni)
            return [*dx, *self.fmu.getReal(self.outputs), *z]
        except FMICallException:
            assert self.log, f"{name} = {value!r}: an error status without a message"
            return None
        finally:
            self.fmu.freeInstance()


def _edges(variable) -> list[float]:
    """A parameter's declared extremes (an exclusive minimum is declared as the next number up)
    and, unbounded above, a value a thousand times its start."""
    out = [float(variable.min)] if variable.min is not None else []
    out.append(float(variable.max) if variable.max is not None
               else 1e3 * max(abs(float(variable.start)), 1.0))
    return out


@pytest.mark.parametrize("kind, interface", [("closed-loop", "me"), ("closed-loop", "cs"),
                                             ("plant", "me")])
def test_every_declared_parameter_range_keeps_the_fmus_functions_finite(fmus, kind, interface,
                                                                       tmp_path):
    """The issue's rule: at either end of every tunable parameter's declared range the FMU's
    derivatives, sub-steps, outputs and event indicators are finite, or it says why it stops
    (an error status with a message), never a NaN; a structural "none" (tau_e = 0,
    gauge_filter_hz = 0) is outside the range where the part is in the model."""
    import math

    from flexdesign.fmu.archive import safe_extract

    instance = _Instance(safe_extract(fmus(kind, 2, interface), tmp_path), interface == "cs")
    tunable = [v for v in instance.md.modelVariables
               if v.causality == "parameter" and v.variability == "tunable"]
    assert {"tau_e", "gauge_filter_hz", "u_max"} <= {v.name for v in tunable}
    refused = []
    for variable in tunable:
        for value in _edges(variable):
            got = instance.run(variable.name, value)
            if got is None:
                refused.append(variable.name)
            else:
                assert all(math.isfinite(x) for x in got), f"{variable.name} = {value!r}"
    for name in ("tau_e", "gauge_filter_hz"):
        assert instance.run(name, 0.0) is None
        assert any(f"rejected {name} = 0: the value is below the admissible range" in line
                   for line in instance.log), instance.log
    assert len(set(refused)) < len(tunable) / 2, refused   # most extremes run
