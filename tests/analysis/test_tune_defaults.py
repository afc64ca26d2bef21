"""Default tuning specs: any law's design variables are its Parameter(tune=...) ranges, a spec
listing some variables tunes those, and the built-in constraints leave a start that trades move
error against voltage noise feasible neighbours (docs/tune.md); the committed tuned configurations of
the built-in laws each pass the converged check and lie inside their law's tuning ranges."""

from __future__ import annotations

from pathlib import Path

import pytest

from flexdesign.analysis.check import check_stability
from flexdesign.analysis.errors import TuneSpecError
from flexdesign.analysis.tune import default_tune_spec, parse_tune_spec, violation
from flexdesign.analysis.tune_fitness import _objective_value, _risk
from flexdesign.cli import main
from flexdesign.configtext import toml_text
from flexdesign.controllers import get_law, law_for
from flexdesign.params import load_params, load_preset

from .test_tune_rules import row

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
TUNED = {"adaptive": EXAMPLES / "tuned_gains.toml", "pd_strain": EXAMPLES / "tuned_pd_strain.toml",
         "lqg": EXAMPLES / "tuned_lqg.toml"}
#: Each built-in law's default config and a user's law (examples/controllers/pid_notch.py).
CONFIGS = {"adaptive": None, "pd_strain": EXAMPLES / "controllers" / "pd_strain.toml",
           "lqg": EXAMPLES / "controllers" / "lqg.toml",
           "pid_notch": EXAMPLES / "controllers" / "pid_notch.toml"}
OBJECTIVE = {"weights": {"move_error_max_rad": 1.0}}


def _params(name):
    return load_preset() if CONFIGS[name] is None else load_params(CONFIGS[name])


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_the_default_variables_are_the_laws_tune_ranges(name):
    params = _params(name)
    declared = {f"controller.{p.key}": p.tune for p in law_for(params).parameters
                if p.tune is not None}
    found = {v.key: v.choices if v.scale == "choice" else (v.low, v.high)
             for v in default_tune_spec(params).variables}
    assert found == declared and len(found) >= 3
    for v in default_tune_spec(params).variables:
        if v.scale != "choice":
            assert v.scale == ("log" if v.low > 0 else "linear")
            assert v.low <= v.start <= v.high


def test_the_paper_laws_variables_are_those_its_spec_listed_before():
    # the ranges moved from analysis/tune_default.toml into the law's table, unchanged
    got = {v.key.removeprefix("controller."): v.choices or (v.low, v.high)
           for v in default_tune_spec(load_preset()).variables}
    assert got == {"k": (0.5, 100.0), "k_m": (0.01, 8.7), "K_r": (0.01, 20.0),
                   "gamma_1": (1e-3, 1.0), "k_D": (0.115, 100.0), "T": (1e-3, 0.1),
                   "k_r": (0.05, 554.0), "Gamma.F_C": pytest.approx((1.148, 114.8)),
                   "regressor_velocity": ("actual", "reference", "desired")}


def test_a_spec_listing_some_variables_tunes_only_those():
    user = _params("pid_notch")
    data = {"objective": OBJECTIVE,
            "variables": {"controller": {"K_p": {}, "K_d": {"low": 0.5}, "f_notch": {"factor": 2}}}}
    spec = parse_tune_spec(data, user, source="partial")
    got = {v.key.removeprefix("controller."): (v.low, v.high) for v in spec.variables}
    # K_p: the law's range; K_d: its own low, the law's high; f_notch: 3.4 / 2 .. 3.4 x 2
    assert got == {"K_p": (2.0, 200.0), "K_d": (0.5, 30.0), "f_notch": (1.7, 6.8)}
    # no [variables]: every tunable parameter of the law
    alone = parse_tune_spec({"objective": OBJECTIVE}, user, source="no variables")
    assert {v.key for v in alone.variables} == {v.key for v in default_tune_spec(user).variables}
    # a key without a tune range: a decade around its start; a choice: the law's tune values
    paper = parse_tune_spec({"objective": OBJECTIVE, "variables": {"controller": {
        "gamma_2": {}, "regressor_velocity": {}}}}, load_preset(), source="paper")
    g2, rv = paper.variables
    assert (g2.low, g2.high) == pytest.approx((1e-3, 0.1)) and g2.scale == "log"
    assert rv.choices == ("actual", "reference", "desired")
    # a start the config put outside the law's range widens it to the start
    stiff = user.with_overrides({"controller": {"K_p": 500.0}})
    kp = next(v for v in default_tune_spec(stiff).variables if v.key == "controller.K_p")
    assert (kp.low, kp.start, kp.high) == (2.0, 500.0, 500.0)


def test_a_partial_spec_runs_through_the_command_line_and_a_law_without_ranges_is_refused(
        tmp_path, capsys):
    path = tmp_path / "spec.toml"
    path.write_text(toml_text({"budget": 1, "objective": OBJECTIVE}))
    # the law's five variables give a population of 4 + floor(3 ln 5) = 8: budget 1 is refused
    assert main(["tune", "--config", str(CONFIGS["pid_notch"]), "--spec", str(path)]) == 2
    err = capsys.readouterr().err
    assert "budget: must be >= population (8), got 1" in err and "Traceback" not in err
    (tmp_path / "bare.py").write_text(BARE_LAW)
    (tmp_path / "bare.toml").write_text('[controller]\nlaw = "bare.py:Bare"\n')
    bare = load_params(tmp_path / "bare.toml")
    with pytest.raises(TuneSpecError, match=r"variables: none given, and law 'bare' declares no "
                                            r"tunable parameter \(Parameter.tune\)"):
        default_tune_spec(bare)
    # listed, its key is searched a decade around the start
    spec = parse_tune_spec({"objective": OBJECTIVE, "variables": {"controller": {"K_p": {}}}},
                           bare, source="s")
    assert (spec.variables[0].low, spec.variables[0].high) == pytest.approx((1.0, 100.0))


#: A law that declares no tune range.
BARE_LAW = """
import casadi as ca
from flexdesign.controllers import Law, Outputs, Parameter


class Bare(Law):
    name = "bare"
    parameters = (Parameter("K_p", "V/rad", "gain", 10.0),)

    def equations(self, x, y, p):
        return Outputs(u=-p["K_p"] * (y.theta - y.theta_d), next=ca.SX(0, 1))
"""


def _row(move, noise, dwell=0.005):
    """A run that passes the check with the given metrics (the columns violation reads)."""
    return row(dwell_error_max_rad=dwell, dwell_error_final_rad=dwell / 2,
               move_error_max_rad=move, control_hf_rms_V=noise)


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_the_built_in_limits_leave_a_start_on_the_trade_off_feasible_neighbours(name):
    # the start: move error 0.05 rad and voltage noise 0.3 V on every scenario; its neighbours
    # trade one against the other by 10 % either way (what any gain change does at such a start)
    spec = default_tune_spec(_params(name))
    n = len(spec.scenario_overrides())
    start = [_row(0.05, 0.3) for _ in range(n)]
    refs = [{m: r[m] for m in ("move_error_max_rad", "control_hf_rms_V", "dwell_error_max_rad")}
            for r in start]
    scales = {m: start[0][m] for m, _ in spec.weights}

    def objective(rows):
        return _risk([_objective_value(r, spec, scales) for r in rows], spec.risk)

    better = None
    for move, noise in ((0.045, 0.33), (0.055, 0.27), (0.04, 0.31)):
        rows = [_row(move, noise) for _ in range(n)]
        assert all(violation(r, spec, ref, nominal=i == 0) == (0.0, [])
                   for i, (r, ref) in enumerate(zip(rows, refs, strict=True))), (move, noise)
        if move == 0.04:
            better = objective(rows)
    # the objective makes the trade: 20 % less move error for 3 % more noise is better
    assert better < objective(start)
    # a start far from a task's dwell requirement (a PID's 0.27 rad) and its neighbours are
    # feasible too: the dwell error is in the objective, not a limit
    assert violation(_row(0.05, 0.3, dwell=0.27), spec, refs[1], nominal=False) == (0.0, [])
    # what makes a set infeasible is the check or a divergence
    assert violation(_row(0.05, 0.3) | {"check_passed": False}, spec, refs[0], nominal=True)[0] > 0


def test_a_relative_limit_of_one_on_both_sides_of_the_trade_leaves_no_such_neighbour():
    # what the built-in spec required before (docs/tune.md): each neighbour breaks one limit
    data = {"objective": OBJECTIVE, "constraints": {"metrics": {
        "move_error_max_rad": {"max_relative": 1.0}, "control_hf_rms_V": {"max_relative": 1.0}}}}
    spec = parse_tune_spec(data, load_preset(), source="old limits")
    ref = {"move_error_max_rad": 0.05, "control_hf_rms_V": 0.3}
    for move, noise in ((0.045, 0.33), (0.055, 0.27)):
        v, why = violation(_row(move, noise), spec, ref, nominal=True)
        assert v > 0 and len(why) == 1


@pytest.mark.parametrize("law", sorted(TUNED))
def test_the_committed_tuned_config_passes_the_converged_check(law):
    params = load_params(TUNED[law])
    assert params.controller.law == law
    result = check_stability(params)
    assert result.passed and result.converged, result.summary()
    tunable = {p.key: p.tune for p in get_law(law).parameters if p.tune}
    for key, value in params.controller.values:
        if key in tunable and isinstance(value, str):
            assert value in tunable[key], key
        elif key in tunable:
            low, high = tunable[key]
            assert low <= value <= high, key
