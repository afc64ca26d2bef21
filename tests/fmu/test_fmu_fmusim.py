"""The FMUs under fmusim, the FMI project's reference simulator (Reference-FMUs v0.0.39).

fmusim is built once into the tool cache from ``<checkout>/../shared/tools/fmusim`` (see
:mod:`flexdesign.fmu.fmusim`); without those sources, or when the build fails (e.g. missing
Debian packages and no root to install them), the tests that need it skip and say why.

The Model Exchange regression: fmusim re-initializes CVODE after an event only when the FMU
reports ``valuesOfContinuousStatesChanged`` (or changed nominals).  The sampled closed loop now
exposes the held voltage as a continuous state ``u_hold`` (zero derivative, ``reinit``) and raises
the flag exactly when a sample changes it; before, CVODE stepped past the time events with the
hub at rest and theta stayed 0 for the whole run.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import fmpy
import numpy as np
import pytest

from flexdesign.fmu.errors import FmusimUnavailable
from flexdesign.fmu.export import FMI_VERSIONS, INTERFACES, KINDS, TIMINGS
from flexdesign.fmu.fmusim import Fmusim, build, locate
from flexdesign.fmu.validate import simulate_fmu_file, validate_against_simulation

from .conftest import IDEAL

pytestmark = pytest.mark.slow  # exports and runs FMUs / whole studies

CHECKOUT = Path(__file__).resolve().parents[2]
#: The variants of benchmarks/fmu_compatibility.py (the plant has one timing).
VARIANTS = [(kind, timing, version, interface) for kind in KINDS for timing in TIMINGS
            if not (kind == "plant" and timing == "continuous")
            for version in FMI_VERSIONS for interface in INTERFACES]


@pytest.fixture(scope="session")
def fmusim_binary() -> Path:
    source = locate(CHECKOUT)
    if source is None:
        pytest.skip(f"fmusim sources not found beside the checkout "
                    f"({CHECKOUT.parent / 'shared' / 'tools' / 'fmusim'})")
    try:
        return build(source)
    except FmusimUnavailable as exc:
        pytest.skip(f"fmusim could not be built: {exc}")


@pytest.fixture(scope="module")
def ideal(params):
    return params.with_overrides(IDEAL)


# -- the Model Exchange fix: the flag and what it does -------------------------------------------

def _held_flags(fmu: Path, n_events: int) -> list[tuple[float, bool, float]]:
    """(time, valuesOfContinuousStatesChanged, u_hold) of the first ``n_events`` events of an FMI
    2.0 Model Exchange run driven by hand (no integration: the states stay where they are)."""
    md = fmpy.read_model_description(str(fmu))
    unzip = fmpy.extract(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    model = fmpy.fmi2.FMU2Model(guid=md.guid, unzipDirectory=unzip,
                                modelIdentifier=md.modelExchange.modelIdentifier,
                                instanceName="flags")
    model.instantiate()
    model.setupExperiment(startTime=0.0)
    model.enterInitializationMode()
    model.exitInitializationMode()
    out = []
    t = 0.0
    for _ in range(n_events):
        # FMPy returns (newDiscreteStatesNeeded, terminateSimulation, nominalsChanged,
        # valuesOfContinuousStatesChanged, nextEventTimeDefined, nextEventTime)
        _, _, _, changed, defined, next_time = model.newDiscreteStates()
        assert defined
        out.append((t, bool(changed), model.getReal([vr["u_hold"]])[0]))
        model.enterContinuousTimeMode()
        t = next_time
        model.setTime(t)
        model.enterEventMode()
    model.terminate()
    model.freeInstance()
    return out


def test_sample_event_reports_changed_state_exactly_when_the_voltage_changes(export):
    """valuesOfContinuousStatesChanged is true at a sample iff u_hold got a new value (FMI 2.0:
    it must be false when no state changed), and u_hold is the held voltage u_applied."""
    fmu = export("closed-loop", 2, "me", overrides=IDEAL)
    flags = _held_flags(fmu, 6)
    previous = 0.0
    for t, changed, held in flags:
        assert changed == (held != previous), (t, changed, held, previous)
        previous = held
    assert flags[0][2] == 0.0 and not flags[0][1]   # at rest on the reference: 0 V, no change
    assert all(changed for _, changed, _ in flags[1:])  # then the voltage moves every sample
    md = fmpy.read_model_description(str(fmu))
    names = [v.name for v in md.modelVariables]
    states = [d.variable.derivative.name for d in md.derivatives]
    assert states[-1] == "u_hold" and "der(u_hold)" in names
    root = ET.fromstring(zipfile.ZipFile(fmu).read("modelDescription.xml"))
    (element,) = [sv.find("Real") for sv in root.iter("ScalarVariable")
                  if sv.get("name") == "u_hold"]
    assert element.get("reinit") == "true"      # the FMU may re-initialize it at an event


@pytest.mark.parametrize("version", FMI_VERSIONS)
def test_me_closed_loop_leaves_stiction_under_fmusim_cvode(fmusim_binary, export, ideal, version):
    """The issue's run (paper preset, ideal sensors, sampled timing, CVODE rtol 1e-8, 5 s): the
    hub breaks away as in process, theta within 1e-5 rad of the refined in-process loop (it
    stayed 0 before the fix)."""
    fmu = export("closed-loop", version, "me", overrides=IDEAL)
    report = validate_against_simulation(fmu, ideal, duration=5.0, runner=Fmusim(fmusim_binary))
    assert report.passed, report.summary()
    run, replayed = report.runs   # end to end, and replayed on its own samples
    assert run.label.startswith("fmusim 0.0.39 Model Exchange, CVODE")
    assert replayed.label.endswith("replayed on its own samples") and "u" in replayed.allowed
    assert run.deviations["theta"] <= 1e-5
    out = Fmusim(fmusim_binary)(fmu, duration=5.0, output_interval=0.01, interface="me",
                                outputs=["theta"])
    assert np.max(np.abs(out["theta"])) > 0.1   # the arm moved


@pytest.mark.parametrize("version", FMI_VERSIONS)
def test_me_controller_under_fmusim_cvode(fmusim_binary, export, ideal, version):
    """The controller alone (no continuous state) under fmusim's CVODE loop: its time events
    every period, the voltage as in process."""
    fmu = export("controller", version, "me", overrides=IDEAL)
    report = validate_against_simulation(fmu, ideal, duration=5.0, runner=Fmusim(fmusim_binary))
    assert report.passed, report.summary()
    assert report.runs[0].deviations["u_command"] <= 1e-9


def _on_grid(run, name: str, interval: float = 0.01, end: float = 0.99) -> np.ndarray:
    """``run[name]`` at the multiples of ``interval`` up to ``end`` (after the events there)."""
    t = np.arange(0.0, end + 1e-9, interval)
    k = np.searchsorted(run.time, t - 1e-9)
    assert np.max(np.abs(run.time[k] - t)) <= 1e-9
    return run[name][k]


@pytest.mark.parametrize("version", FMI_VERSIONS)
def test_me_closed_loop_under_fmusim_euler(fmusim_binary, export, version):
    """fmusim's forward Euler (one step per output interval) over 1 s at 10 us and 20 us (the
    link's third mode needs < 34 us): at 10 us the trajectory FMPy's Euler computes, up to
    rounding; the error against CVODE halves with the step (first order)."""
    fmu = export("closed-loop", version, "me", overrides=IDEAL)
    euler = Fmusim(fmusim_binary, solver="euler")
    cvode = _on_grid(Fmusim(fmusim_binary)(fmu, duration=1.0, output_interval=0.01,
                                           interface="me", outputs=["theta"]), "theta")
    errors = []
    for step in (2e-5, 1e-5):
        run = euler(fmu, duration=1.0, output_interval=step, interface="me", outputs=["theta"])
        errors.append(np.max(np.abs(_on_grid(run, "theta") - cvode)))
    fmpy_run = simulate_fmu_file(fmu, duration=1.0, output_interval=0.01, solver="Euler",
                                 step_size=1e-5, outputs=["theta"])
    assert np.max(np.abs(_on_grid(run, "theta") - _on_grid(fmpy_run, "theta"))) <= 1e-12
    assert errors[1] <= 1e-4
    assert 1.8 <= errors[0] / errors[1] <= 2.2


@pytest.mark.parametrize("version", FMI_VERSIONS)
def test_me_controller_under_fmusim_euler(fmusim_binary, export, ideal, version):
    """The controller has no continuous state: Euler at the 10 ms output interval still meets
    every time event, and the voltage is the in-process one."""
    fmu = export("controller", version, "me", overrides=IDEAL)
    report = validate_against_simulation(fmu, ideal, duration=5.0,
                                         runner=Fmusim(fmusim_binary, solver="euler"))
    assert report.passed, report.summary()
    assert report.runs[0].label.endswith("Euler step 10 ms")
    assert report.runs[0].deviations["u_command"] <= 1e-9


# -- every variant of the compatibility table -----------------------------------------------------

@pytest.mark.parametrize("kind, timing, version, interface", VARIANTS)
def test_every_variant_agrees_under_fmusim(fmusim_binary, export, params, kind, timing, version,
                                           interface):
    """What ``benchmarks/fmu_compatibility.py`` prints as fmusim rows: Co-Simulation at 1 ms and
    10 ms, Model Exchange with CVODE, each against the in-process model with the tolerances of
    FMPy's runs (2 s, realistic sensors)."""
    fmu = export(kind, version, interface, timing)
    report = validate_against_simulation(fmu, params, duration=2.0,
                                         runner=Fmusim(fmusim_binary))
    assert report.passed, report.summary()
    assert report.runs and all(run.label.startswith("fmusim") for run in report.runs)
    if interface == "cs" and timing == "sampled" and kind != "controller":
        assert [run.label.rsplit(" ", 2)[-2] for run in report.runs] == ["1", "10"]
