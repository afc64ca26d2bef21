"""Gain tuning: improvement, feasibility, determinism, resume, tuned.toml, spec errors."""

from __future__ import annotations

import json
import math
import tomllib
from dataclasses import fields as dataclass_fields
from pathlib import Path

import pytest

from flexdesign.analysis import tune as tune_module
from flexdesign.analysis.check import check_stability
from flexdesign.analysis.errors import TuneSpecError
from flexdesign.analysis.tune import (
    SPEC_KEYS,
    DesignVariable,
    TuneSpec,
    _chosen,
    default_tune_spec,
    load_tune_spec,
    pareto_front,
    parse_tune_spec,
    run_tune,
    tuned_overrides,
)
from flexdesign.batch import ProcessBackend, SerialBackend
from flexdesign.cli import main
from flexdesign.configtext import toml_text
from flexdesign.errors import ParameterError
from flexdesign.params import load_params, load_preset
from flexdesign.schema import CHECK_CRITERIA
from flexdesign.uncertainty import nest_overrides

BASE = load_preset()
EXAMPLES = Path(__file__).resolve().parents[2] / "examples"

#: A small search from the paper's gains (infeasible: the delayed sampled loop is unstable) over a
#: 3 s run (one move, one dwell), the nominal plant and one scenario with 25 % less Coulomb friction.
SMALL = {
    "budget": 36, "population": 6, "seed": 3, "duration": 3.0,
    "variables": {"controller": {"k_m": {"low": 0.01}, "K_r": {"low": 0.05, "high": 20.0},
                                 "gamma_1": {"low": 1e-3, "high": 1.0}}},
    "objective": {"weights": {"dwell_error_max_rad": 1.0, "control_hf_rms_V": 0.5}},
    "constraints": {"metrics": {"control_hf_rms_V": {"max_relative": 1.0}}},
    "scenarios": {"runs": 1, "seed": 4, "validation": 2, "finalists": 3,
                  "plant": {"F_C": {"distribution": "uniform", "relative": True, "low": 0.7,
                                    "high": 0.8}}},
}


def small_spec(**changes):
    return parse_tune_spec(SMALL | changes, BASE, source="small spec")


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("tune")
    return run_tune(BASE, small_spec(), out_dir=out, progress=False), out


@pytest.mark.slow
def test_search_reaches_feasibility_and_improves_on_the_start(small_run):
    result, _ = small_run
    start, best = result.start, result.best
    assert not start["feasible"]  # the paper's gains fail the check (delayed sampled loop)
    assert best is not None and best["feasible"]
    assert best["objective"] < 0.5 * start["objective"]
    assert len(result.history) == 36 and result.report["evaluations"]["runs"] > 36
    # the tuned set passes the check itself, on the nominal plant and on the scenario
    scenarios = result.spec.scenario_overrides()
    assert len(scenarios) == 2
    for overrides in scenarios:
        params = result.tuned.with_overrides(nest_overrides(overrides))
        check = check_stability(params)
        assert check.passed and check.converged, check.summary()
    # every constraint recorded per scenario, and the limit holds
    for rec, ref in zip(best["records"], start["records"], strict=True):
        assert rec["violation"] == 0 and rec["check"]["passed"]
        assert rec["metrics"]["control_hf_rms_V"] <= ref["metrics"]["control_hf_rms_V"]
    assert result.report["final"]["objective"] == best["objective"]
    # the finalists were run on the validation draws; the tuned set has the fewest failures there
    finalists = result.report["validation"]["finalists"]
    assert len(finalists) == 3 and all(f["draws"] == 2 for f in finalists)
    assert [f["objective"] for f in finalists] == sorted(f["objective"] for f in finalists)
    chosen = next(f for f in finalists if f["index"] == best["index"])
    assert chosen["failures"] == min(f["failures"] for f in finalists)


@pytest.mark.slow
def test_tuned_toml_holds_only_the_changed_keys_and_loads(small_run):
    result, out = small_run
    data = tomllib.loads((out / "tuned.toml").read_text())
    assert set(data) == {"controller"}
    changed = {k.split(".")[1] for k, v in result.best["values"].items()
               if v != getattr(BASE.controller, k.split(".")[1])}
    assert changed and set(data["controller"]) == changed
    assert load_params(out / "tuned.toml") == result.tuned
    assert tuned_overrides(BASE, result.tuned) == {k: v for k, v in result.best["values"].items()
                                                   if k.split(".")[1] in data["controller"]}
    report = json.loads((out / "tune_report.json").read_text())
    assert report["initial"]["objective"] == result.start["objective"]
    assert len(report["history"]) == 36 and report["method"]["name"] == "CMA-ES"
    assert len(report["final"]["per_scenario"]) == 2
    for name in ("convergence.png", "tracking.png", "pareto.png", "uncertainty.toml"):
        assert (out / name).stat().st_size > 0


@pytest.mark.slow
def test_every_command_accepts_tuned_toml(small_run, tmp_path, capsys):
    _, out = small_run
    cfg = str(out / "tuned.toml")
    assert main(["check", "--config", cfg]) == 0
    assert main(["reproduce", "--config", cfg, "--duration", "0.5", "--out", str(tmp_path / "r")]) == 0
    assert main(["robustness", "--config", cfg, "--uncertainty", str(out / "uncertainty.toml"),
                 "--runs", "1", "--duration", "0.5", "--out", str(tmp_path / "rob")]) == 0
    assert "P(failed) = 0.000" in capsys.readouterr().out


class _Interrupt(SerialBackend):
    """Serial backend that is interrupted at its n-th batch (as Ctrl-C would)."""

    def __init__(self, n: int) -> None:
        self.n = n

    def map(self, fn, tasks, keys, more=None):
        self.n -= 1
        if self.n == 0:
            raise KeyboardInterrupt
        yield from super().map(fn, tasks, keys, more)


def _comparable(result):
    return result.history, result.best, result.report["initial"]


@pytest.mark.slow
def test_resumed_run_equals_the_uninterrupted_one_and_workers_do_not_matter(small_run, tmp_path):
    result, _ = small_run
    with pytest.raises(KeyboardInterrupt):  # the start, then 1 or 2 batches per generation
        run_tune(BASE, small_spec(), out_dir=tmp_path, backend=_Interrupt(4), progress=False)
    state = json.loads((tmp_path / "tune_state.json").read_text())
    assert 1 <= len(state["generations"]) < 4
    resumed = run_tune(BASE, small_spec(), out_dir=tmp_path, resume=True, progress=False)
    assert _comparable(resumed) == _comparable(result)
    assert (tmp_path / "tuned.toml").read_text() == (small_run[1] / "tuned.toml").read_text()
    with ProcessBackend(2) as backend:
        parallel = run_tune(BASE, small_spec(budget=12), backend=backend, progress=False)
    assert parallel.history == result.history[:12]


def test_the_finalist_with_fewest_validation_failures_is_chosen():
    top = [{"index": 3, "objective": 0.2}, {"index": 9, "objective": 0.3},
           {"index": 5, "objective": 0.4}]
    validation = [{"index": 3, "failures": 2}, {"index": 9, "failures": 0},
                  {"index": 5, "failures": 0}]
    assert _chosen(top, validation)["index"] == 9
    assert _chosen(top, [])["index"] == 3
    assert _chosen([], []) is None


@pytest.mark.slow
def test_resume_refuses_another_spec(small_run):
    _, out = small_run
    with pytest.raises(ParameterError, match="tune_state.json was written by another tune study"):
        run_tune(BASE, small_spec(seed=4), out_dir=out, resume=True, progress=False)


def test_default_spec_is_the_documented_one():
    spec = default_tune_spec(BASE)
    keys = {v.key for v in spec.variables}
    assert {"controller.k", "controller.k_m", "controller.K_r", "controller.gamma_1",
            "controller.regressor_velocity"} <= keys
    assert spec.risk == "worst" and spec.delay_samples == 1 and spec.duration == 30.0
    # no metric limit: the errors and the noise are traded in the objective (docs/tune.md)
    assert spec.limits == ()
    assert dict(spec.weights) == {"dwell_error_max_rad": 1.0, "move_error_max_rad": 1.0,
                                  "control_hf_rms_V": 1.0}
    names = spec.scenario_names()
    assert len(names) == len(spec.scenario_overrides()) == 16
    assert names[0] == "nominal" and names[8] == "draw 8"
    # the drive's extremes: tau_e = 1 ms (its lower bound 0 is the nominal plant) and the supply
    assert names[9:] == ["plant.zeta = 0.002", "plant.zeta = 0.05", "link.tip_mass = 1.541",
                         "link.tip_mass = 2.311", "drive.tau_e = 0.001", "drive.u_max = 12",
                         "drive.u_max = 24"]
    assert spec.scenario_overrides()[9] == {"plant.zeta": 0.002}
    assert spec.scenario_overrides()[13] == {"drive.tau_e": 1e-3}
    draws = spec.scenario_overrides()[1:9]
    assert all(0.0 <= d["drive.tau_e"] <= 1e-3 and 12.0 <= d["drive.u_max"] <= 24.0
               for d in draws)
    example = load_tune_spec(EXAMPLES / "tune.toml", BASE)
    assert example.variables and example.scenarios is not None


def test_design_variable_coordinates_round_trip():
    v = DesignVariable("controller.k", "log", 5.0, low=0.5, high=50.0)
    assert v.value(v.coordinate(5.0)) == 5.0 and v.value(0.0) == 0.5 and v.value(1.0) == 50.0
    assert v.value(0.25) == pytest.approx(0.5 * 100 ** 0.25, rel=1e-3)
    c = DesignVariable("controller.regressor_velocity", "choice", "actual",
                       choices=("actual", "reference", "desired"))
    assert [c.value(x) for x in (0.0, 0.34, 0.99, 1.0)] == ["actual", "reference", "desired",
                                                             "desired"]
    assert c.value(c.coordinate("reference")) == "reference"


def test_pareto_front_keeps_the_non_dominated_points():
    pts = [[1.0, 5.0], [2.0, 2.0], [3.0, 3.0], [4.0, 1.0], [2.0, 2.5]]
    assert pareto_front(pts).tolist() == [0, 1, 3]


BAD_SPECS = [
    ({"bogus": 1}, "bogus: unknown key"),
    ({"budget": 3}, "budget: must be >= population (6)"),
    ({"method": "nelder-mead"}, "method: must be one of cma-es (the only method), got 'nelder-mead'"),
    ({"variables": {"plant": {"F_C": {}}}}, "variables.plant: only controller keys"),
    ({"variables": {"controller": {"kk": {}}}}, "variables.controller.kk: unknown key (did you "
                                                "mean 'k'?)"),
    ({"variables": {"controller": {"k": {"low": 6.0, "high": 2.0}}}},
     "variables.controller.k: needs low < high"),
    ({"variables": {"controller": {"k": {"low": 6.0, "high": 9.0}}}},
     "variables.controller.k: the start value 5 lies outside"),
    ({"variables": {"controller": {"k_r": {"low": 0.0, "high": 90.0, "scale": "log"}}}},
     "variables.controller.k_r.scale: log needs low > 0"),
    ({"variables": {"controller": {"T": {"low": -1.0, "high": 1.0}}}},
     "variables.controller.T.low: -1 is not admissible"),
    ({"variables": {"controller": {"regressor_velocity": {"choices": ["reference", "desired"]}}}},
     "the start value 'actual' must be one of the choices"),
    ({"objective": {"weights": {"dwell_err": 1.0}}}, "objective.weights.dwell_err: unknown metric"),
    ({"objective": {"weights": {"u_peak_V": 0.0}}}, "objective.weights: needs at least one"),
    ({"objective": {"weights": {"u_peak_V": 1.0}, "risk": "cvar"}}, "objective.risk: must be"),
    ({"constraints": {"min_gain_margin_db": -1}}, "constraints.min_gain_margin_db: must be >= 0"),
    ({"constraints": {"max_modes": 13}},
     "constraints.max_modes: must be an integer >= 1 and <= 12, got 13"),
    ({"sigma0": 1.5}, "sigma0: must satisfy 0 < value <= 1 (coordinates span [0, 1]), got 1.5"),
    ({"population": 1}, "population: must be an integer >= 2, got 1"),
    ({"constraints": {"metrics": {"u_peak_V": {"min": 3}}}},
     "constraints.metrics.u_peak_V: needs max and/or max_relative"),
    ({"scenarios": {"runs": 2, "plant": {"F_C": {"distribution": "uniform", "low": 2.0,
                                                 "high": 1.0}}}},
     "scenarios: plant.F_C: uniform needs low < high"),
    ({"scenarios": {"runs": 2, "controller": {"K_r": {"distribution": "uniform", "low": 1.0,
                                                      "high": 2.0}}}},
     "scenarios.controller.K_r: is also a design variable"),
]


@pytest.mark.parametrize(("change", "message"), BAD_SPECS)
def test_bad_spec_exits_2_naming_the_key(change, message, tmp_path, capsys):
    spec = SMALL | change
    path = tmp_path / "spec.toml"
    path.write_text(toml_text(spec))
    assert main(["tune", "--spec", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()


def test_the_built_in_spec_and_the_spec_defaults_agree():
    # one default: a key the built-in spec states has the value a spec without it gets
    built_in = tomllib.loads((Path(tune_module.__file__).parent / "tune_default.toml").read_text())
    default = {f.name: f.default for f in dataclass_fields(TuneSpec)}
    stated = {k: v for k, v in built_in.items() if not isinstance(v, dict)}
    stated |= {k: v for k, v in built_in["constraints"].items() if k != "metrics"}
    assert {"budget", "seed", "sigma0", "duration", "min_phase_margin_deg"} <= set(stated)
    assert {k: default[k] for k in stated} == stated
    assert set(SPEC_KEYS) >= set(stated) - set(CHECK_CRITERIA)


def test_command_line_options_are_checked(tmp_path, capsys):
    assert main(["tune", "--budget", "0"]) == 2
    assert "--budget: must be an integer >= 2 (one CMA-ES generation" in capsys.readouterr().err
    assert main(["tune", "--resume", str(tmp_path)]) == 2
    assert "holds no tune study (study.json missing" in capsys.readouterr().err
    with pytest.raises(TuneSpecError, match="budget: must be >= the spec's population"):
        default_tune_spec(BASE).with_options(budget=5)
    assert math.isfinite(default_tune_spec(BASE).sigma0)


@pytest.mark.slow
def test_committed_tuned_gains_pass_the_check_on_every_default_scenario():
    params = load_params(EXAMPLES / "tuned_gains.toml")
    spec = default_tune_spec(BASE)
    assert {f"controller.{k}" for k in tomllib.loads((EXAMPLES / "tuned_gains.toml").read_text())
            ["controller"]} <= {v.key for v in spec.variables} | {"controller.Gamma"}
    for name, overrides in zip(spec.scenario_names(), spec.scenario_overrides(), strict=True):
        check = check_stability(params.with_overrides(nest_overrides(overrides)), lag_margin=False)
        assert check.passed, f"{name}: {check.failures}"


def test_committed_tuned_gains_keep_their_margins_with_the_drive_lag_they_were_tuned_for():
    """Designed against tau_e up to 1 ms: PM >= 30 deg and |GM| >= 6 dB with 0.5 and 1 ms of
    drive lag, and a lag margin of more than 1 ms on the ideal drive (the set tuned on the ideal
    drive had 0.3 ms)."""
    params = load_params(EXAMPLES / "tuned_gains.toml")
    for tau in (0.5e-3, 1e-3):
        check = check_stability(params.with_overrides({"drive": {"tau_e": tau}}),
                                lag_margin=False)
        assert check.passed, f"tau_e = {tau}: {check.failures}"
        assert all(v.phase_margin_deg >= 30.0 for v in check.verdicts)
        assert all(abs(v.gain_margin_db) >= 6.0 for v in check.verdicts
                   if v.gain_margin_db is not None)
    ideal = check_stability(params)
    assert ideal.passed and ideal.lag_margin_s > 1e-3


@pytest.mark.slow
def test_a_candidate_that_fails_only_a_scenario_is_infeasible_and_ranks_after_feasible_ones():
    """From the committed tuned gains (which pass the check), search only adaptation gains (the
    check, with its estimates frozen, does not see them) with u_peak <= 12 V: the nominal plant
    needs ~8 V, the scenario with 3 x the Coulomb friction ~20 V.  Every candidate then passes on
    the nominal plant and fails on the scenario: tier 1, infeasible, fitness 1e9 + its violation;
    nothing is tuned."""
    base = load_params(EXAMPLES / "tuned_gains.toml")
    spec = parse_tune_spec({
        "budget": 4, "population": 4, "seed": 2, "duration": 2.0,
        "variables": {"controller": {"Gamma": {"F_C": {"low": 1.0, "high": 300.0},
                                               "F_SC": {"low": 0.05, "high": 5.0}}}},
        "objective": {"weights": {"move_error_max_rad": 1.0}},
        "constraints": {"metrics": {"u_peak_V": {"max": 12.0}}},
        "scenarios": {"runs": 1, "seed": 1, "plant": {"F_C": {"distribution": "uniform",
                                                              "relative": True, "low": 2.9,
                                                              "high": 3.0}}},
    }, base, source="tier spec")
    result = run_tune(base, spec, progress=False)
    for candidate in [result.start, *result.history]:
        assert candidate["tier"] == 1 and candidate["feasible"] is False
        assert candidate["violation"] > 0
        assert candidate["fitness"] == pytest.approx(1e9 + candidate["violation"])
    nominal, scenario = result.start["records"]
    assert nominal["violation"] == 0
    assert scenario["violation"] > 0 and any("u_peak_V" in r for r in scenario["reasons"])
    assert result.best is None
