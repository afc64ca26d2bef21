"""The tuner's decision rules on hand-made batch rows: each constraint on both sides of its
threshold, with the violation worked out by hand from the documented formula
(:func:`flexdesign.analysis.tune.violation`), and the feasibility tiers of the ranking."""

from __future__ import annotations

import math

import pytest

from flexdesign.analysis.linearize import POINTS
from flexdesign.analysis.robustness import LOOPS
from flexdesign.analysis.tune import (
    _candidate,
    default_tune_spec,
    parse_tune_spec,
    violation,
)
from flexdesign.metrics import tunable_names
from flexdesign.params import load_preset

BASE = load_preset()
VARIABLES = {"controller": {"k_m": {"low": 0.01}}}
OBJECTIVE = {"weights": {"dwell_error_max_rad": 1.0}}


def spec(constraints=None, **top):
    data = {"variables": VARIABLES, "objective": OBJECTIVE, "duration": 30.0, **top}
    if constraints is not None:
        data["constraints"] = constraints
    return parse_tune_spec(data, BASE, source="rule spec")


def row(**changes):
    """A run that meets every default constraint: stable loops, PM 45 deg, GM 10 dB, converged,
    passed, not diverged, small metrics.  ``changes`` replace columns (``dwell_sampled_pm_deg``...)."""
    out = {"error": "", "check_passed": True, "check_converged": True, "diverged": False,
           "diverged_time_s": math.nan, "diverged_signal": "",
           "dwell_error_max_rad": 0.005, "dwell_error_final_rad": 0.001, "move_error_max_rad": 0.05,
           "control_hf_rms_V": 0.2, "control_rms_V": 3.0, "u_peak_V": 10.0}
    for point in POINTS:
        for loop in LOOPS:
            p = f"{point}_{loop}"
            out |= {f"{p}_stable": True, f"{p}_pm_deg": 45.0, f"{p}_gm_db": 10.0,
                    f"{p}_dm_s": 0.01, f"{p}_least_damping": 0.05,
                    f"{p}_max_abs_z": 0.99 if loop == "sampled" else math.nan}
    unknown = set(changes) - set(out)
    assert not unknown, unknown
    return out | changes


def test_a_run_that_meets_every_constraint_has_no_violation():
    assert violation(row(), default_tune_spec(BASE), None, nominal=True) == (0.0, [])


@pytest.mark.parametrize("make_spec", [lambda: default_tune_spec(BASE), lambda: spec()],
                         ids=["built-in spec", "spec without constraints (check's defaults)"])
@pytest.mark.parametrize(("pm", "expected"), [(45.0, 0.0), (30.0, 0.0), (29.0, 1 / 30),
                                              (25.0, 5 / 30), (21.0, 9 / 30), (10.0, 20 / 30)])
def test_phase_margin_below_30_deg_is_a_violation(make_spec, pm, expected):
    """The default minimum is 30 deg: a PM between 20 and 30 deg violates it by (30 - PM) / 30."""
    s = make_spec()
    assert s.min_phase_margin_deg == 30.0
    v, why = violation(row(dwell_sampled_pm_deg=pm), s, None, nominal=True)
    assert v == pytest.approx(expected, rel=1e-12, abs=1e-15)
    assert bool(why) == (expected > 0)
    if why:
        assert why == [f"dwell, sampled loop: phase margin {pm:.1f} deg < 30 deg"]


def test_phase_margin_rule_follows_the_spec_and_every_loop():
    s = spec({"min_phase_margin_deg": 50.0})
    v, why = violation(row(), s, None, nominal=True)  # 45 deg everywhere: 4 loops x 5/50
    assert v == pytest.approx(4 * 5 / 50) and len(why) == 4
    assert violation(row(), spec({"min_phase_margin_deg": 45.0}), None, nominal=True)[0] == 0.0
    none = row(**{f"{p}_{lp}_pm_deg": math.nan for p in POINTS for lp in LOOPS})
    assert violation(none, s, None, nominal=True) == (0.0, [])  # no gain crossover: no PM


@pytest.mark.parametrize(("gm", "expected"), [(10.0, 0.0), (6.0, 0.0), (-6.5, 0.0), (5.0, 1 / 6),
                                              (-4.5, 1.5 / 6), (0.6, 5.4 / 6), (math.nan, 0.0)])
def test_gain_margin_below_6_db_in_magnitude_is_a_violation(gm, expected):
    s = default_tune_spec(BASE)
    assert s.min_gain_margin_db == 6.0
    v, why = violation(row(peak_velocity_continuous_gm_db=gm), s, None, nominal=True)
    assert v == pytest.approx(expected, rel=1e-12, abs=1e-15)
    assert bool(why) == (expected > 0)
    if why:
        assert "peak_velocity, continuous loop: gain margin" in why[0] and "|GM| < 6 dB" in why[0]


def test_unstable_loops_count_by_how_far_they_are_unstable():
    s = default_tune_spec(BASE)
    v, why = violation(row(dwell_sampled_stable=False, dwell_sampled_max_abs_z=1.02), s, None,
                       nominal=True)
    assert v == pytest.approx(1 + 100 * 0.02) and why == ["dwell, sampled loop unstable (|z|max 1.0200)"]
    v, why = violation(row(peak_velocity_continuous_stable=False,
                           peak_velocity_continuous_least_damping=-0.05), s, None, nominal=True)
    assert v == pytest.approx(1 + 10 * 0.05) and why == ["peak_velocity, continuous loop unstable"]


def test_convergence_check_verdict_and_divergence():
    s = default_tune_spec(BASE)
    assert violation(row(check_converged=False), s, None, nominal=True)[0] == 0.5
    assert violation(row(check_converged=None), s, None, nominal=True)[0] == 0.0  # fixed-N check
    # a failed check with no figure below its limit still counts (e.g. a requirement the tuner
    # does not model)
    assert violation(row(check_passed=False), s, None, nominal=True) == (0.1, ["check failed"])
    # diverged at 6 s of 30 s: 2 + the 80 % not completed; the metrics of such a run are not judged
    v, why = violation(row(diverged=True, diverged_time_s=6.0, diverged_signal="u",
                           dwell_error_max_rad=1.0), s, None, nominal=True)
    assert v == pytest.approx(2.8) and why == ["simulation diverged at 6 s (u)"]
    assert violation(row(error="boom"), s, None, nominal=True) == (10.0, ["not evaluated: boom"])


def test_absolute_metric_limit_on_both_sides():
    s = spec({"metrics": {"dwell_error_max_rad": {"max": 0.01}}})
    assert violation(row(dwell_error_max_rad=0.0099), s, None, nominal=False)[0] == 0.0
    assert violation(row(dwell_error_max_rad=0.01), s, None, nominal=False)[0] == 0.0
    v, why = violation(row(dwell_error_max_rad=0.012), s, None, nominal=False)
    assert v == pytest.approx(0.2) and why == ["dwell_error_max_rad 0.012 > 0.01 rad"]


def test_relative_metric_limit_on_both_sides_and_the_tighter_of_two_limits():
    s = spec({"metrics": {"move_error_max_rad": {"max_relative": 1.0}}})  # <= 1 x start
    ref = {"move_error_max_rad": 0.04, "control_hf_rms_V": 0.25}
    assert violation(row(move_error_max_rad=0.039), s, ref, nominal=False)[0] == 0.0
    v, why = violation(row(move_error_max_rad=0.05), s, ref, nominal=False)
    assert v == pytest.approx(0.05 / 0.04 - 1) and why == ["move_error_max_rad 0.05 > 0.04 rad"]
    # without the start's value (it diverged there) no relative limit applies
    assert violation(row(move_error_max_rad=0.05), s, {"move_error_max_rad": math.nan},
                     nominal=False)[0] == 0.0
    assert violation(row(move_error_max_rad=0.05), s, None, nominal=False)[0] == 0.0
    both = spec({"metrics": {"u_peak_V": {"max": 12.0, "max_relative": 2.0}}})
    assert violation(row(u_peak_V=11.0), both, {"u_peak_V": 5.0}, nominal=False)[0] == \
        pytest.approx(11 / 10 - 1)                                  # 2 x 5 V is the tighter
    assert violation(row(u_peak_V=13.0), both, {"u_peak_V": 8.0}, nominal=False)[0] == \
        pytest.approx(13 / 12 - 1)                                  # 12 V is the tighter


def test_a_nominal_only_limit_is_not_applied_to_the_scenarios():
    s = spec({"metrics": {"u_peak_V": {"max": 8.0, "scenarios": "nominal"},
                          "control_rms_V": {"max": 2.0, "scenarios": "all"}}})
    v, why = violation(row(), s, None, nominal=True)
    assert v == pytest.approx(10 / 8 - 1 + 3 / 2 - 1) and len(why) == 2
    v, why = violation(row(), s, None, nominal=False)
    assert v == pytest.approx(3 / 2 - 1) and why == ["control_rms_V 3 > 2 V"]


def test_the_delay_constraint_is_the_one_the_check_is_run_with():
    for delay in (0, 1, 3):
        s = spec({"delay_samples": delay})
        assert s.verdicts().delay_samples == delay
        assert s.verdicts().min_phase_margin_deg == s.min_phase_margin_deg == 30.0
    s = spec({"delay_samples": 2, "min_phase_margin_deg": 40.0, "min_gain_margin_db": 8.0})
    verdicts = s.verdicts()
    assert (verdicts.delay_samples, verdicts.min_phase_margin_deg, verdicts.min_gain_margin_db) \
        == (2, 40.0, 8.0)


def _records(*violations, objectives=None):
    objectives = objectives or [1.0] * len(violations)
    return [{"violation": v, "objective": o, "metrics": dict.fromkeys(tunable_names(), 1.0)}
            for v, o in zip(violations, objectives, strict=True)]


def test_feasibility_tiers_rank_every_feasible_candidate_first():
    s = default_tune_spec(BASE)
    n = 3
    feasible = _candidate(1, 0, {}, _records(0.0, 0.0, 0.0, objectives=[0.5, 0.9, 0.7]), n, s)
    scenario = _candidate(2, 0, {}, _records(0.0, 0.3, 0.2), n, s)
    nominal = _candidate(3, 0, {}, _records(0.4), n, s)  # the scenarios are then not run
    assert feasible["feasible"] and feasible["tier"] == 0
    assert feasible["fitness"] == feasible["objective"] == 0.9  # risk = "worst"
    assert not scenario["feasible"] and scenario["tier"] == 1
    assert scenario["fitness"] == pytest.approx(1e9 + 0.5)
    assert not nominal["feasible"] and nominal["tier"] == 2
    assert nominal["fitness"] == pytest.approx(2e9 + 0.4) and nominal["objective"] is None
    assert feasible["fitness"] < scenario["fitness"] < nominal["fitness"]
    mean = parse_tune_spec({"variables": VARIABLES, "objective": OBJECTIVE | {"risk": "mean"}},
                           BASE)
    assert _candidate(1, 0, {}, _records(0.0, 0.0, 0.0, objectives=[0.5, 0.9, 0.7]), n,
                      mean)["fitness"] == pytest.approx(0.7)
