"""Robustness of the FMU binaries: Euler and CVode, bad values, any-time reads, instances.

The call-by-call checks use the continuous-timing closed loop as FMI 3.0 Model Exchange (the
FMU the package exported before the sampled ones); the instance checks the default export
(FMI 2.0 Co-Simulation, sampled)."""

from __future__ import annotations

import ctypes
import json
import math
import subprocess
import sys
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi3 import FMU3Model

from flexdesign.fmu.archive import read_member, safe_extract
from flexdesign.fmu.errors import FmuSimulationError
from flexdesign.fmu.stress import run_instances
from flexdesign.fmu.validate import simulate_fmu_file
from flexdesign.trajectory import reference

from .conftest import DRIVE

pytestmark = pytest.mark.slow  # the quick subset is -m "not slow"

ERROR = 3  # fmi3Error


class Raw:
    """An FMU instance driven call by call (FMPy's FMI 3 API), collecting the log."""

    def __init__(self, fmu_path: Path, tmp: Path, *, token: str | None = None) -> None:
        self.dir = safe_extract(fmu_path, tmp)
        self.md = read_model_description(str(self.dir))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.log: list[str] = []

        def logger(env, status, category, message):
            self.log.append(message.decode())

        self.fmu = FMU3Model(guid=token or self.md.instantiationToken,
                             unzipDirectory=str(self.dir),
                             modelIdentifier=self.md.modelExchange.modelIdentifier,
                             instanceName="raw")
        self.fmu.instantiate(logMessage=logger)

    def get(self, *names: str) -> list[float]:
        return self.fmu.getFloat64([self.vr[n] for n in names])

    def set(self, name: str, value: float) -> None:
        self.fmu.setFloat64([self.vr[name]], [value])

    def start(self) -> None:
        self.fmu.enterInitializationMode(startTime=0.0)
        self.fmu.exitInitializationMode()
        self.fmu.updateDiscreteStates()
        self.fmu.enterContinuousTimeMode()

    def free(self) -> None:
        self.fmu.terminate()
        self.fmu.freeInstance()


@pytest.fixture(scope="module")
def continuous(export):
    return export("closed-loop", 3, "me", "continuous")


@pytest.fixture(scope="module")
def system(params):
    from flexdesign.closedloop import closed_loop_system

    return closed_loop_system(params)


@pytest.fixture
def raw(continuous, tmp_path):
    instance = Raw(continuous, tmp_path / "raw")
    yield instance
    instance.free()


# -- fixed-step and variable-step integration -----------------------------------------------------

def test_euler_converges_to_cvode(continuous):
    """FMPy's fixed-step Euler runs the FMU; its error halves with the step (first order).

    The hub breaks away from static friction at about 0.75 s, so the first second is used.

    The link's third mode (about -9.4 +- 738j 1/s) bounds the explicit-Euler step below 3.4e-5 s.
    """
    fmu = continuous
    ref = simulate_fmu_file(fmu, duration=1.0, output_interval=0.01, solver="CVode")
    errors = []
    for step in (2e-5, 1e-5):
        run = simulate_fmu_file(fmu, duration=1.0, output_interval=0.01, solver="Euler",
                                step_size=step)
        assert run.time.size == ref.time.size
        errors.append(np.max(np.abs(run["theta"] - ref["theta"])))
    assert errors[1] <= 1e-4
    assert 1.5 <= errors[0] / errors[1] <= 2.5


def test_euler_on_toy_model_without_event_indicators(toy_fmu):
    ref = simulate_fmu_file(toy_fmu, duration=4.0, output_interval=0.01)
    run = simulate_fmu_file(toy_fmu, duration=4.0, output_interval=0.01, solver="Euler",
                            step_size=1e-4)
    assert np.max(np.abs(run["y_pos"] - ref["y_pos"])) < 5e-3


def test_unstable_euler_step_gives_error_status_not_nan(continuous):
    with pytest.raises(FmuSimulationError, match="status 3") as info:
        simulate_fmu_file(continuous, duration=2.0, output_interval=0.01,
                          solver="Euler", step_size=1e-3)
    assert any("simulation diverged at t = " in m for m in info.value.messages)


# -- rejected values -------------------------------------------------------------------------

def _bad_values(var) -> list[float]:
    bad = [math.nan, math.inf, -math.inf]
    if var.min is not None:
        bad.append(var.min if var.min_exclusive else var.min - 1.0 - abs(var.min))
    if var.max is not None:
        bad.append(var.max + 1.0 + abs(var.max))
    return bad


def test_every_out_of_range_parameter_is_rejected(raw, system):
    for var in (v for v in system.parameters if not v.derived):
        for value in _bad_values(var):
            raw.log.clear()
            with pytest.raises(FMICallException) as info:
                raw.set(var.name, value)
            assert info.value.status == ERROR
            assert raw.log and f"rejected {var.name} = " in raw.log[-1]
            assert raw.get(var.name) == [var.value]         # rejected call changed nothing
    # the instance is still usable afterwards
    raw.start()
    assert all(math.isfinite(v) for v in raw.get("theta", "u"))


def test_a_drive_configs_limit_and_lag_are_kept_to_their_ranges(export, tmp_path):
    """With the drive's limit and lag on (``DRIVE``), the binary starts at the configured limit
    (not at a table's inf), refuses a limit or a lag outside its range (the lag's is open at 0:
    the structure needs a lag) with a message and no change, and applies a new limit from the
    first call on."""
    raw = Raw(export("closed-loop", 3, "me", "continuous", DRIVE), tmp_path / "drive")
    try:
        assert raw.get("u_max", "tau_e") == [12.0, 1e-3]
        for name, value in (("u_max", -1.0), ("u_max", math.nan), ("tau_e", 0.0),
                            ("tau_e", -1e-3)):
            raw.log.clear()
            with pytest.raises(FMICallException) as info:
                raw.set(name, value)
            assert info.value.status == ERROR
            assert raw.log and f"rejected {name} = " in raw.log[-1], raw.log
        assert raw.get("u_max", "tau_e") == [12.0, 1e-3]   # the refused calls changed nothing
        raw.set("u_max", 0.5)
        raw.set("x_theta", 1.0)  # 1 rad from the reference: the law asks for far more than 0.5 V
        raw.start()
        u, x_u, rate = raw.get("u", "x_u_drive", "der(x_u_drive)")
        assert abs(u) > 0.5   # the drive's lag moves toward the command clipped at the new limit
        assert rate == pytest.approx((math.copysign(0.5, u) - x_u) / 1e-3, rel=1e-12)
    finally:
        raw.free()


def test_boundary_values_are_accepted(raw, system):
    for var in (v for v in system.parameters if not v.derived):
        if var.min is not None and not var.min_exclusive:
            raw.set(var.name, var.min)
        if var.max is not None:
            raw.set(var.name, var.max)
    assert not raw.log


def test_nan_input_and_state_are_rejected(raw):
    raw.start()
    for name, value in (("tau_d", math.nan), ("tau_d", math.inf), ("x_theta", math.nan)):
        raw.log.clear()
        with pytest.raises(FMICallException) as info:
            raw.set(name, value)
        assert info.value.status == ERROR and "rejected" in raw.log[-1]
    nx = raw.md.numberOfContinuousStates
    states = (ctypes.c_double * nx)(*([math.nan] * nx))
    with pytest.raises(FMICallException):
        raw.fmu.setContinuousStates(states, nx)


def test_not_settable_and_unknown_references_are_errors(raw, system):
    derived = next(v.name for v in system.parameters if v.derived)
    for name in ("theta", "der(x_theta)", "time", derived):
        raw.log.clear()
        with pytest.raises(FMICallException):
            raw.set(name, 0.0)
        assert "cannot be set" in raw.log[-1]
    with pytest.raises(FMICallException):
        raw.fmu.getFloat64([10_000])
    with pytest.raises(FMICallException):
        raw.fmu.setFloat64([10_000], [1.0])
    assert any("unknown value reference 10000" in m for m in raw.log)


def test_wrong_instantiation_token_is_refused(continuous, tmp_path):
    with pytest.raises(Exception, match="Failed to instantiate"):
        Raw(continuous, tmp_path / "tok", token="not-the-token")


# -- reading any variable whenever the standard allows ---------------------------------------------

def test_every_variable_readable_in_every_state(raw, continuous, params):
    names = [v.name for v in raw.md.modelVariables]
    md = ET.fromstring(read_member(continuous, "modelDescription.xml"))
    starts = {v.get("name"): float(v.get("start")) for v in md.find("ModelVariables")
              if v.get("start") is not None}

    def read_all() -> dict[str, float]:
        values = dict(zip(names, raw.get(*names), strict=True))
        assert all(math.isfinite(v) for v in values.values()), values
        return values

    values = read_all()                                   # instantiated
    for name, start in starts.items():
        assert values[name] == start                      # binary == model description
    raw.fmu.enterInitializationMode(startTime=0.0)
    read_all()
    raw.fmu.exitInitializationMode()
    raw.fmu.updateDiscreteStates()
    raw.fmu.enterContinuousTimeMode()
    for t in (0.5, 1.0, 3.7):                              # only the time changes
        raw.fmu.setTime(t)
        values = read_all()
        assert values["time"] == t
        assert values["theta_d"] == pytest.approx(reference(params.trajectory, t)[0][0],
                                                  abs=1e-12)
    raw.fmu.enterEventMode()
    read_all()
    raw.fmu.enterContinuousTimeMode()
    raw.fmu.terminate()
    read_all()
    raw.fmu.reset()
    values = read_all()
    assert values["time"] == 0.0
    raw.fmu.enterInitializationMode(startTime=0.0)        # reusable after reset
    raw.fmu.exitInitializationMode()


def test_directional_derivative_uses_current_time(raw):
    """d der(x_theta_dot)/d x_theta by the FMU equals a finite difference at t = 1 s."""
    raw.start()
    raw.fmu.setTime(1.0)
    unknown, known = raw.vr["der(x_theta_dot)"], raw.vr["x_theta"]
    nx = raw.md.numberOfContinuousStates
    x = (ctypes.c_double * nx)()
    raw.fmu.getContinuousStates(x, nx)
    x[0] = 0.05
    raw.fmu.setContinuousStates(x, nx)
    analytic = raw.fmu.getDirectionalDerivative([unknown], [known], [1.0])[0]
    h = 1e-6
    f = []
    for delta in (h, -h):
        x[0] = 0.05 + delta
        raw.fmu.setContinuousStates(x, nx)
        f.append(raw.fmu.getFloat64([unknown])[0])
    assert analytic == pytest.approx((f[0] - f[1]) / (2 * h), rel=1e-5, abs=1e-6)


# -- instances ------------------------------------------------------------------------------------

def test_two_instances_do_not_share_state(export):
    fmu = export("closed-loop", 2, "cs")
    a, b = {"k": 5.0, "noise_seed": 1.0}, {"k": 8.0, "noise_seed": 2.0, "x_theta": 0.2}
    together = run_instances(fmu, [a, b], duration=1.0, step=1e-3)
    alone_a = run_instances(fmu, [a], duration=1.0, step=1e-3)[0]
    alone_b = run_instances(fmu, [b], duration=1.0, step=1e-3)[0]
    for name in ("theta", "u", "J_h_hat"):
        np.testing.assert_array_equal(together[0][name], alone_a[name])
        np.testing.assert_array_equal(together[1][name], alone_b[name])
    assert not np.array_equal(together[0]["u"], together[1]["u"])


@pytest.mark.parametrize("version", [2, 3])
def test_200_cycles_do_not_grow_memory(export, version):
    """Load/instantiate/simulate/free 200 times in a fresh process; RSS stays flat."""
    code = ("import json, sys; from flexdesign.fmu.stress import instance_cycles; "
            "r = instance_cycles(sys.argv[1], cycles=200, warmup=20); "
            "print(json.dumps({'growth': r.growth_kib, 'rss': list(r.rss_kib)}))")
    with tempfile.TemporaryDirectory() as tmp:
        proc = subprocess.run([sys.executable, "-c", code, str(export("closed-loop", version))],
                              capture_output=True, text=True, check=True, cwd=tmp, timeout=300)
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    assert len(result["rss"]) == 200
    assert result["growth"] < 1024, result["growth"]       # KiB over cycles 20..200
