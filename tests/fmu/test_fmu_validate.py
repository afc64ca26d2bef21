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
    with pytest.raises(ParameterError, match=r"^tolerance: atol and rtol must not both be 0$"):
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
    with pytest.raises(ParameterError, match=r"no variables named \['kk'\] \(did you mean 'k'\?\)$"):
        simulate_fmu_file(toy_fmu, duration=1.0, output_interval=0.1, start_values={"kk": 1})


def test_an_euler_step_that_does_not_divide_the_output_interval_is_refused(toy_fmu):
    with pytest.raises(ParameterError, match=r"^output_interval: must be a multiple of the Euler "
                                             r"step 0\.03 \(step_size\), got 0\.1$"):
        simulate_fmu_file(toy_fmu, duration=1.0, output_interval=0.1, solver="Euler",
                          step_size=0.03)


def test_unsafe_archive_member_is_reported(tmp_path, toy_fmu):
    evil = tmp_path / "evil.fmu"
    with zipfile.ZipFile(toy_fmu) as src, zipfile.ZipFile(evil, "w") as dst:
        for info in src.infolist():
            dst.writestr(info, src.read(info))
        dst.writestr("../../outside.txt", "x")
    problems = validate_fmu_file(evil)
    assert problems and f"{evil}: unsafe archive member name '../../outside.txt'" in problems[0]
    with pytest.raises(ParameterError) as exc:  # the message names the archive and the member
        simulate_fmu_file(evil, duration=1.0, output_interval=0.1)
    assert str(exc.value) == f"{evil}: unsafe archive member name '../../outside.txt'"
    assert not (tmp_path.parent / "outside.txt").exists()


@pytest.mark.slow
def test_failed_run_raises_with_fmu_log(toy_fmu, export):
    with pytest.raises(FmuSimulationError, match="rejected k = -1") as info:
        simulate_fmu_file(toy_fmu, duration=1.0, output_interval=0.1, start_values={"k": -1.0})
    assert any("logStatusError" in m for m in info.value.messages)
    with pytest.raises(FmuSimulationError, match="rejected J_h = -1"):       # FMI 2 logger
        simulate_fmu_file(export("plant", 2, "cs"), duration=0.01, output_interval=1e-3,
                          start_values={"J_h": -1.0})


def _loop_samples(params, n: int):
    """The sampled loop of ``params`` and its plant states at samples 0..n (its own step)."""
    from flexdesign.closedloop import sampled_loop

    loop = sampled_loop(params)
    p = loop.p0
    x0 = np.asarray(loop.init(np.array([v.value for v in loop.states]), p)).ravel()
    steps, _ = loop.step.mapaccum("states", n)(x0, np.arange(n) * loop.period,
                                               np.tile(p[:, None], (1, n)))
    states = np.hstack([x0[:, None], np.asarray(steps)])[:loop.n_plant].T
    return loop, p, states


def test_the_replay_gives_the_loops_own_samples_back_and_sees_one_wrong_sample(params):
    """Replayed on the loop's own plant states (the loop's step is these pieces composed), the
    controller's held voltage and one period of the plant give those states back to rounding;
    a held voltage 10 mV off at one sample shows at that period alone, and an angle one
    encoder quantum off at one sample in the controller's reading there."""
    from flexdesign.fmu.reference import replay_on_states

    n = 800   # 0.8 s: the hub breaks away at 0.62 s and slides
    loop, p, states = _loop_samples(params, n)
    first = replay_on_states(loop, p, states, np.zeros(n + 1))
    command = first.controller["u_command"]
    assert np.max(np.abs(command)) > 1.0
    replay = replay_on_states(loop, p, states, command)
    np.testing.assert_allclose(replay.plant, states[1:], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(replay.controller["u_command"], command)
    rate = [v.name for v in loop.states].index("x_theta_dot")
    k = int(np.argmax(np.abs(states[:, rate])))   # where the hub slides fastest
    assert abs(states[k, rate]) > 0.1
    wrong = command.copy()
    wrong[k] += 1e-2
    dev = np.abs(replay_on_states(loop, p, states, wrong).plant[:, rate] - states[1:, rate])
    assert dev[k] > 1e-6 and np.max(np.delete(dev, k)) <= 1e-12   # the period after k alone
    moved = states.copy()
    q = params.sensors.encoder_resolution
    moved[700, 0] += q
    read = replay_on_states(loop, p, moved, command).controller["theta_m"]
    np.testing.assert_allclose(read[700] - first.controller["theta_m"][700], q, rtol=1e-9)
    np.testing.assert_array_equal(read[:700], first.controller["theta_m"][:700])


@pytest.mark.slow
def test_sampled_me_with_the_encoder_checks_u_replayed_and_sees_a_wrong_voltage(export, params,
                                                                                tmp_path):
    """The paper's loop with its encoder as Model Exchange: end to end within the wander, and
    replayed on its own samples the controller's u to rounding and one period of the plant
    to 1e-6 rad; a run whose u is 10 mV off at one sample fails the replay, at that time."""
    from flexdesign.closedloop import sampled_loop
    from flexdesign.fmu.export import kind_model
    from flexdesign.fmu.validate import ME_REFINEMENT, SAMPLED_ME_TOLERANCES, _replay_comparison

    fmu = export("closed-loop", 2, "me")
    report = validate_against_simulation(fmu, params, duration=2.0)
    assert report.passed, report.summary()
    end_to_end, replayed = report.runs
    assert end_to_end.allowed["theta"] == SAMPLED_ME_TOLERANCES[False]["theta"].atol
    assert replayed.label.endswith("replayed on its own samples")
    assert replayed.points == 2001
    assert replayed.allowed["x_theta (1 period)"] == 1e-6
    assert {"u", "u_command", "e", "theta_m"} <= set(replayed.allowed)   # u is checked
    assert replayed.deviations["x_theta (1 period)"] > 0.0   # CVode is not the RK4 sub-steps

    _, source = kind_model("closed-loop", params, timing="sampled")
    loop = sampled_loop(params, substeps=source.substeps * ME_REFINEMENT)
    names = [v.name for v in loop.states[:loop.n_plant]]
    run = simulate_fmu_file(fmu, duration=0.5, output_interval=loop.period,
                            outputs=["u", "u_command", "e", "theta_m", "w0pp_m", *names])
    assert not _replay_comparison(run, loop, loop.p0, 0.0, "run").problems
    signals = dict(run.signals)
    signals["u"] = signals["u"].copy()
    signals["u"][250] += 0.01
    bad = _replay_comparison(FmuSimulation(run.time, signals), loop, loop.p0, 0.0, "run")
    assert len(bad.problems) == 1 and "u: max abs deviation 1.000e-02 at t = 0.25 s" in \
        bad.problems[0], bad.problems
