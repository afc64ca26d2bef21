"""validate-fmu for every variant: FMPy validation, FMPy simulation, the matching in-process run."""

from __future__ import annotations

import zipfile

import numpy as np
import pytest

from flexdesign.errors import ParameterError
from flexdesign.fmu.errors import FmuSimulationError
from flexdesign.fmu.reference import Reference
from flexdesign.fmu.validate import (
    SAMPLED_CS_TOLERANCES,
    FmuSimulation,
    Tolerance,
    compare_run,
    simulate_fmu_file,
    validate_against_simulation,
    validate_fmu_file,
)

from .conftest import IDEAL


@pytest.mark.slow
def test_sampled_closed_loop_cs_passes_at_1_and_10_ms(export, params):
    report = validate_against_simulation(export("closed-loop", 2, "cs"), params, duration=30.0)
    assert report.passed, report.summary()
    assert [r.label for r in report.runs] == ["FMPy Co-Simulation, step 1 ms",
                                              "FMPy Co-Simulation, step 10 ms"]
    assert report.deviations["theta"] == 0.0 and report.deviations["u"] == 0.0
    assert set(report.runs[0].allowed) >= {"theta", "u", "u_applied", "F_V_hat"}
    text = report.summary()
    assert "PASSED" in text and "FMI 2.0 Co-Simulation, sampled timing" in text


@pytest.mark.parametrize("kind, version, interface", [
    ("plant", 3, "cs"), ("controller", 2, "cs"), ("controller", 3, "me"), ("plant", 2, "me")])
@pytest.mark.slow
def test_plant_and_controller_variants_pass(export, params, kind, version, interface):
    report = validate_against_simulation(export(kind, version, interface), params,
                                         duration=3.0)
    assert report.passed, report.summary()
    if kind == "controller" and interface == "cs":
        assert [r.label for r in report.runs] == ["FMPy Co-Simulation, step 1 ms"]
    # the plant has no controller: its variant is not labelled with a controller timing
    timing = "plant: no controller, no timing" if kind == "plant" else "sampled timing"
    assert f"FMI {version}.0 {'Co-Simulation' if interface == 'cs' else 'Model Exchange'}, " \
           f"{timing})" in report.summary().splitlines()[0]


@pytest.mark.slow
def test_sampled_me_closed_loop_passes(export, params):
    p = params.with_overrides(IDEAL)
    report = validate_against_simulation(export("closed-loop", 3, "me", overrides=IDEAL), p,
                                         duration=2.0)
    assert report.passed, report.summary()
    assert report.runs[0].label == "FMPy Model Exchange, CVode rtol 1e-8"
    assert any("sub-steps per period" in n for n in report.notes)


@pytest.mark.slow
def test_continuous_timing_passes(export, params):
    report = validate_against_simulation(export("closed-loop", 3, "me", "continuous"), params,
                                         duration=5.0)
    assert report.passed, report.summary()
    assert report.deviations["theta"] <= 1e-4


@pytest.mark.slow
def test_configuration_with_another_structure_is_bad_input(export, params):
    with pytest.raises(ParameterError, match=r"another structure .*sensors\.ideal: false in the "
                                             r"FMU, true in the configuration"):
        validate_against_simulation(export("closed-loop", 2, "cs"), params.with_overrides(IDEAL),
                                    duration=1.0)


@pytest.mark.slow
def test_changed_tunable_value_is_applied_to_both_runs(export, params):
    """A configuration with another gain validates an FMU exported from the preset: the gain is
    a tunable parameter, set as start value."""
    changed = params.with_overrides({"controller": {"k": 8.0}})
    report = validate_against_simulation(export("closed-loop", 2, "cs"), changed, duration=3.0,
                                         steps=(1e-3,))
    assert report.passed, report.summary()
    nominal = simulate_fmu_file(export("closed-loop", 2, "cs"), duration=3.0,
                                output_interval=1e-3)
    altered = simulate_fmu_file(export("closed-loop", 2, "cs"), duration=3.0,
                                output_interval=1e-3, start_values={"k": 8.0})
    assert np.max(np.abs(altered["theta"] - nominal["theta"])) > 1e-3


def test_compare_run_reports_violations():
    t = np.arange(5) * 1e-3
    ref = Reference(t, {}, {"theta": np.zeros(5), "u": np.ones(5)})
    run = FmuSimulation(t, {"theta": np.array([0, 0, 1e-8, 0, 0]), "u": np.ones(5)})
    result = compare_run(run, ref, SAMPLED_CS_TOLERANCES, label="test")
    assert result.points == 5 and result.deviations["u"] == 0.0
    assert result.problems == ("test: theta: max abs deviation 1.000e-08 exceeds 1.000e-09 "
                               "(1e-09 + 1e-09*peak)",)
    short = FmuSimulation(t[:2], {"theta": np.zeros(2)})
    assert any("stopped at t = 0.001 s" in p
               for p in compare_run(short, ref, {}, label="x").problems)
    with pytest.raises(ParameterError, match="atol and rtol cannot both be zero"):
        Tolerance()


def test_validate_against_simulation_bad_files(tmp_path, params):
    with pytest.raises(ParameterError, match="does not exist"):
        validate_against_simulation(tmp_path / "missing.fmu", params)
    not_zip = tmp_path / "bad.fmu"
    not_zip.write_text("hello")
    assert validate_fmu_file(not_zip) != []
    with pytest.raises(ParameterError, match="not an FMU"):
        validate_against_simulation(not_zip, params)


def test_validate_rejects_a_foreign_model(toy_fmu, params):
    with pytest.raises(ParameterError, match="model 'toy' is not one of the project's FMU kinds"):
        validate_against_simulation(toy_fmu, params)


def test_simulate_rejects_unknown_start_value(toy_fmu):
    with pytest.raises(ParameterError, match="no variables named \\['nope'\\]"):
        simulate_fmu_file(toy_fmu, duration=1.0, output_interval=0.1, start_values={"nope": 1})


def test_unsafe_archive_member_is_reported(tmp_path, toy_fmu):
    evil = tmp_path / "evil.fmu"
    with zipfile.ZipFile(toy_fmu) as src, zipfile.ZipFile(evil, "w") as dst:
        for info in src.infolist():
            dst.writestr(info, src.read(info))
        dst.writestr("../../outside.txt", "x")
    problems = validate_fmu_file(evil)
    assert problems and "unsafe archive member" in problems[0]
    with pytest.raises(ParameterError, match="unsafe archive member"):
        simulate_fmu_file(evil, duration=1.0, output_interval=0.1)
    assert not (tmp_path.parent / "outside.txt").exists()


@pytest.mark.slow
def test_failed_run_raises_with_fmu_log(toy_fmu, export):
    with pytest.raises(FmuSimulationError, match="rejected k = -1") as info:
        simulate_fmu_file(toy_fmu, duration=1.0, output_interval=0.1, start_values={"k": -1.0})
    assert any("logStatusError" in m for m in info.value.messages)
    with pytest.raises(FmuSimulationError, match="rejected J_h = -1"):       # FMI 2 logger
        simulate_fmu_file(export("plant", 2, "cs"), duration=0.01, output_interval=1e-3,
                          start_values={"J_h": -1.0})
