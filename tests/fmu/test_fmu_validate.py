"""FMU vs in-process simulation, parameter round trip, validate-fmu entry point."""

from __future__ import annotations

import zipfile

import numpy as np
import pytest

from flexdesign.errors import ParameterError
from fmu.errors import FmuSimulationError
from fmu.validate import (
    DEFAULT_TOLERANCES,
    ESTIMATE_NAMES,
    Tolerance,
    compare_with_simulation,
    simulate_fmu_file,
    validate_against_simulation,
    validate_fmu_file,
)

THETA_TOL = 1e-4  # rad, required by the issue


def test_closed_loop_fmu_matches_in_process_simulation(fmus, params):
    report = validate_against_simulation(fmus["closed-loop"], params, duration=30.0)
    assert report.passed, report.summary()
    assert report.deviations["theta"] <= THETA_TOL
    for name in ("u", *ESTIMATE_NAMES):
        assert name in report.allowed and report.deviations[name] <= report.allowed[name]
    text = report.summary()
    assert "PASSED" in text and "theta" in text and "F_V_hat" in text


def test_plant_fmu_matches_with_constant_voltage(fmus, systems):
    # 8 V exceeds the static friction level, so the hub moves and the link vibrates.
    report = compare_with_simulation(fmus["plant"], systems["plant"], duration=5.0,
                                     tolerances={"theta": THETA_TOL, "w0pp": 1e-4},
                                     inputs={"u": 8.0})
    assert report.passed, report.summary()


def test_controller_fmu_matches_with_constant_measurements(fmus, systems):
    report = compare_with_simulation(
        fmus["controller"], systems["controller"], duration=5.0,
        tolerances={"u": Tolerance(atol=1e-6, rtol=1e-4)},
        inputs={"theta": 0.1, "theta_dot": 0.2, "w0pp": 0.01, "theta_d": 0.3})
    assert report.passed, report.summary()


@pytest.mark.parametrize("name, value", [("k", 8.0), ("J_h", 0.35)])
def test_parameter_round_trip(fmus, systems, name, value):
    """Changing a gain / a plant parameter through FMPy start values changes the FMU's result
    exactly as the in-process model (same parameter vector) predicts."""
    fmu, system = fmus["closed-loop"], systems["closed-loop"]
    changed = compare_with_simulation(fmu, system, duration=10.0, parameters={name: value},
                                      tolerances=DEFAULT_TOLERANCES, skip_missing=True)
    assert changed.passed, changed.summary()
    nominal = simulate_fmu_file(fmu, duration=10.0, output_interval=0.01)
    altered = simulate_fmu_file(fmu, duration=10.0, output_interval=0.01,
                                start_values={name: value})
    effect = np.max(np.abs(altered["theta"] - nominal["theta"]))
    # The change is visible, far above the FMU/model disagreement.
    assert effect > 20 * THETA_TOL
    assert effect > 1000 * changed.deviations["theta"]


def test_report_fails_on_tight_tolerance(fmus, systems):
    report = compare_with_simulation(fmus["closed-loop"], systems["closed-loop"], duration=2.0,
                                     tolerances={"theta": 1e-15})
    assert not report.passed
    assert any("theta: max abs deviation" in p for p in report.problems)
    assert "FAILED" in report.summary()


def test_unknown_tolerance_or_parameter_is_bad_input(fmus, systems):
    with pytest.raises(ParameterError, match="no outputs \\['nope'\\]"):
        compare_with_simulation(fmus["plant"], systems["plant"], duration=1.0,
                                tolerances={"nope": 1.0})
    with pytest.raises(ParameterError, match="parameters"):
        compare_with_simulation(fmus["plant"], systems["plant"], duration=1.0,
                                tolerances={"theta": 1.0}, parameters={"nope": 1.0})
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


def test_validate_against_simulation_rejects_foreign_model(toy_fmu, params):
    with pytest.raises(ParameterError, match="model 'toy' is not one of"):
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


def test_failed_run_raises_with_fmu_log(toy_fmu):
    with pytest.raises(FmuSimulationError, match="rejected k = -1") as info:
        simulate_fmu_file(toy_fmu, duration=1.0, output_interval=0.1, start_values={"k": -1.0})
    assert any("logStatusError" in m for m in info.value.messages)


def test_config_parameters_are_applied_and_noted(fmus, params):
    """An FMU exported from the preset, validated against a changed configuration: the
    configuration's values are set as start values (noted), and the comparison passes."""
    from dataclasses import replace

    from flexdesign import closedloop

    system = closedloop.closed_loop_system(params)
    k = system.parameters[[v.name for v in system.parameters].index("k")]
    changed = replace(system, parameters=tuple(replace(v, value=8.0) if v is k else v
                                               for v in system.parameters))
    report = compare_with_simulation(fmus["closed-loop"], changed, duration=2.0,
                                     tolerances={"theta": THETA_TOL})
    assert report.passed, report.summary()
    assert any("1 parameter default(s)" in n and "k" in n for n in report.notes)
    assert "note:" in report.summary()


def test_structure_mismatch_is_a_problem(fmus, systems):
    report = compare_with_simulation(fmus["plant"], systems["controller"], duration=1.0,
                                     tolerances={"u": 1.0})
    assert not report.passed
    assert "lacks variables" in report.problems[0]
