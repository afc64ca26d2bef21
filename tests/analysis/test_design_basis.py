"""The studies design a law once on the nominal plant and run that design on every drawn plant:
robustness, compare under an uncertainty spec, and the scenarios of tune."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from flexdesign.analysis.compare import compare_items, run_compare, write_compare
from flexdesign.analysis.robustness import LinearVerdicts, run_robustness
from flexdesign.analysis.tune import parse_tune_spec, run_tune
from flexdesign.batch import run_metrics, simulation_columns, tables_identical
from flexdesign.cli import main
from flexdesign.design import nominal_design
from flexdesign.params import load_params
from flexdesign.simulate import simulate
from flexdesign.uncertainty import nest_overrides, parse_uncertainty

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
LQG = load_params(EXAMPLES / "controllers" / "lqg.toml")
DURATION = 1.5
#: A softer link with a heavier payload: the LQG's first mode moves away from its model's.
DRAWS = {
    "runs": 2, "seed": 7,
    "plant": {"EI": {"distribution": "uniform", "relative": True, "low": 0.85, "high": 0.9}},
    "link": {"tip_mass": {"distribution": "uniform", "relative": True, "low": 1.15, "high": 1.2}},
}
SPEC = parse_uncertainty(DRAWS, LQG)
_VERDICTS = ("check_passed", "check_stable", "check_modes_used")


def _metrics(params, design):
    run = simulate(params, duration=DURATION, design=design)
    return run_metrics(run.t, np.column_stack(list(run.signals.values())), params)


def _equal(a, b):
    return a == b or (isinstance(a, float) and isinstance(b, float) and math.isnan(a)
                      and math.isnan(b))


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("robustness")
    return run_robustness(LQG, SPEC, duration=DURATION, out_dir=out, progress=False), out


def test_a_drawn_run_of_robustness_is_the_drawn_plant_with_the_nominal_design(study):
    result, out = study
    nominal = nominal_design(LQG)
    verdicts = LinearVerdicts()
    for overrides, row in zip(SPEC.runs_overrides(), result.batch.table.to_pylist(), strict=True):
        plant = LQG.with_overrides(nest_overrides(overrides))
        assert row["design"] == "nominal" and row["error"] == ""
        ref = _metrics(plant, nominal)
        assert all(_equal(row[k], v) for k, v in ref.items())
        own = _metrics(plant, None)  # what the study gave before: a design on the drawn plant
        assert not all(_equal(row[k], v) for k, v in own.items())
        fixed, redesigned = verdicts(plant, design=nominal), verdicts(plant)
        assert all(_equal(row[k], v) for k, v in fixed.items())
        margins = [k for k in fixed if k.endswith(("_gm_db", "_pm_deg")) and
                   not math.isnan(fixed[k])]
        assert max(abs(fixed[k] - redesigned[k]) for k in margins) > 1e-3
    report = json.loads((out / "robustness.json").read_text())
    assert report["design"]["basis"] == "nominal" and report["design"]["per_run_plant"] == []
    assert report["design"]["nominal_values"] == nominal
    assert sorted(report["design"]["fixed"]) == sorted(nominal)


def test_the_optimistic_study_designs_each_draw_on_its_own_plant(study):
    result, _ = study
    own = run_robustness(LQG, SPEC, duration=DURATION, progress=False, design="own")
    assert own.report["design"]["basis"] == "own" and own.report["design"]["fixed"] == []
    assert "design" not in own.batch.table.column_names
    for overrides, row in zip(SPEC.runs_overrides(), own.batch.table.to_pylist(), strict=True):
        ref = _metrics(LQG.with_overrides(nest_overrides(overrides)), None)
        assert all(_equal(row[k], v) for k, v in ref.items())
    sims = [c[0] for c in simulation_columns() if c[1] == "float"]
    assert not tables_identical(own.batch.table.select(sims), result.batch.table.select(sims))


def test_compare_runs_each_items_nominal_design_on_the_draws(tmp_path):
    items = compare_items(LQG, ["lqg", str(EXAMPLES / "tuned_lqg.toml")])
    result = run_compare(LQG, items, duration=DURATION, uncertainty=SPEC)
    write_compare(result, tmp_path)
    doc = json.loads((tmp_path / "compare.json").read_text())
    for item, row in zip(items, doc["laws"], strict=True):
        assert row["design"]["basis"] == "nominal"
        assert row["design"]["nominal_values"] == nominal_design(item.params)
    # the two items are designed from different weights: different designs held fixed
    assert doc["laws"][0]["design"]["nominal_values"] != doc["laws"][1]["design"]["nominal_values"]
    assert "designed once on the nominal plant and held on every draw" in \
        (tmp_path / "compare.md").read_text()


def test_each_tune_candidate_is_designed_on_the_nominal_plant_and_run_on_every_scenario():
    spec = parse_tune_spec({
        "budget": 2, "population": 2, "seed": 2, "duration": DURATION,
        "variables": {"controller": {"theta_max": {"low": 1e-3, "high": 1e-2}}},
        "objective": {"weights": {"move_error_max_rad": 1.0}},
        "scenarios": DRAWS | {"runs": 1},
    }, LQG, source="test spec")
    result = run_tune(LQG, spec, progress=False)
    assert result.report["design"]["basis"] == "nominal"
    scenarios = spec.scenario_overrides()
    checked = 0
    for cand in [result.start, *([result.best] if result.best else [])]:
        nominal = LQG.with_overrides(nest_overrides(cand["values"]))
        design = nominal_design(nominal)
        for rec in cand["records"][1:]:
            plant = nominal.with_overrides(nest_overrides(scenarios[rec["scenario"]]))
            assert rec["design"] == "nominal"
            ref = {k: None if math.isnan(v) else v for k, v in _metrics(plant, design).items()}
            assert all(rec["metrics"][k] == ref[k] for k in rec["metrics"])
            own = {k: None if math.isnan(v) else v for k, v in _metrics(plant, None).items()}
            assert any(rec["metrics"][k] != own[k] for k in rec["metrics"])
            checked += 1
    assert result.best is not None and checked == 2
    # the tuned candidate's design is its own (its weights), not the start's
    assert result.best["values"] != result.start["values"]
    assert nominal_design(result.tuned) != nominal_design(LQG)


@pytest.mark.parametrize("config", [None, "controllers/pd_strain.toml", "controllers/pid_notch.toml"])
def test_a_law_with_nothing_to_hold_fixed_gives_the_table_it_gave(config):
    # design="own" is the study as it was: each draw designed on its own plant.  The paper's law
    # holds only its regressor's Stribeck velocity, which this spec does not draw; pd_strain and
    # the user law hold nothing (a gauge calibration is made on each drawn plant)
    base = load_params(None if config is None else EXAMPLES / config)
    spec = parse_uncertainty({**DRAWS, "plant": DRAWS["plant"] | {
        "F_C": {"distribution": "uniform", "relative": True, "low": 0.85, "high": 1.15}}}, base)
    nominal = run_robustness(base, spec, duration=DURATION, progress=False).batch.table
    own = run_robustness(base, spec, duration=DURATION, progress=False, design="own").batch.table
    held = "nominal" if config is None else "own"
    assert nominal.column("design").to_pylist() == [held, held]
    assert tables_identical(nominal.drop_columns(["design"]), own)


@pytest.mark.slow  # two robustness studies through the command line: 3.4-5.1 s CPU
def test_the_robustness_command_takes_the_design_basis(tmp_path, capsys):
    spec = tmp_path / "draws.toml"
    spec.write_text('runs = 2\nseed = 7\n[plant.EI]\ndistribution = "uniform"\nrelative = true\n'
                    'low = 0.85\nhigh = 0.9\n')
    config = str(EXAMPLES / "controllers" / "lqg.toml")
    for design in ("own", None):
        out = tmp_path / f"study_{design}"
        args = ["robustness", "--config", config, "--uncertainty", str(spec), "--duration",
                "1.5", "--out", str(out)] + (["--design", design] if design else [])
        assert main(args) == 0
        report = json.loads((out / "robustness.json").read_text())
        assert report["design"]["basis"] == (design or "nominal")
        assert ("design: own" if design else "design: nominal") in capsys.readouterr().out
    assert main(["robustness", "--uncertainty", str(spec), "--design", "drawn"]) == 2
    assert "--design: invalid choice: 'drawn'" in capsys.readouterr().err
