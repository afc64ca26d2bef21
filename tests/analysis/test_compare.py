"""flexdesign compare: every law's row equals its own run and check; items and their errors."""

from pathlib import Path

import numpy as np
import pytest

from flexdesign.analysis.check import check_stability
from flexdesign.analysis.compare import compare_items, compare_markdown, run_compare, write_compare
from flexdesign.analysis.errors import AnalysisInputError
from flexdesign.experiment import run_law
from flexdesign.params import load_params
from flexdesign.uncertainty import load_uncertainty

pytestmark = pytest.mark.slow  # exports and runs FMUs / whole studies

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
BASE = load_params(None)


@pytest.fixture(scope="module")
def result():
    items = compare_items(BASE, ["pd_strain", str(EXAMPLES / "checked_gains.toml"),
                                 "pd_strain+zv"])
    spec = load_uncertainty(EXAMPLES / "uncertainty.toml", BASE).with_options(runs=4, seed=2)
    return run_compare(BASE, items, duration=6.0, uncertainty=spec)


def test_items_take_the_law_and_keys_but_keep_the_base_plant():
    items = compare_items(BASE, ["pd_strain", str(EXAMPLES / "tuned_gains.toml"), "lqg+zvd"])
    assert [i.label for i in items] == ["pd_strain", "tuned_gains", "lqg+zvd"]
    assert items[1].params.controller.law == "adaptive"
    assert items[1].params.controller.k_D != BASE.controller.k_D  # the file's gains
    for item in items:
        assert item.params.plant == BASE.plant and item.params.sensors == BASE.sensors
    shaped = items[2]
    assert shaped.params.trajectory.shaper == "zvd" and shaped.shaper["kind"] == "zvd"
    assert len(shaped.shaper["amplitudes"]) == 3


@pytest.mark.parametrize("laws, message", [
    ([], "give at least one law"),
    (["pd_strain+zz"], "shaper: must be one of none, zv, zvd, ei, got 'zz'"),
    (["pd_strain", "pd_strain"], "pd_strain given twice"),
    (["nowhere.toml"], "cannot read"),
])
def test_bad_items_are_refused(laws, message):
    with pytest.raises(AnalysisInputError, match=message):
        compare_items(BASE, laws)


def test_each_row_equals_the_laws_own_run_and_check(result):
    for item, row in zip(result.items, result.rows, strict=True):
        own = run_law(item.params, duration=6.0, truncation=False)
        (m,) = own.metrics["controllers"].values()
        assert row["dwell_error_max_rad"] == max(m["dwell_error_max_rad"])
        assert row["tip_residual_vibration_m"] == max(m["tip_residual_vibration_m"])
        assert row["control_hf_rms_V"] == m["control_hf_rms_V"]
        (run,) = own.runs.values()
        assert row["u_squared_integral_V2s"] == pytest.approx(
            float(np.sum(run["u"] ** 2)) * item.params.sensors.period, rel=1e-12)
        check = check_stability(item.params)
        assert row["check_passed"] == check.passed
        sampled = [v for v in check.verdicts if v.loop == "sampled"]
        assert row["sampled_pm_deg"] == min(v.phase_margin_deg for v in sampled)
        assert row["runs"] == 4 and 0.0 <= row["p_check_fails"]["probability"] <= 1.0


def test_outputs_are_written(result, tmp_path):
    paths = write_compare(result, tmp_path)
    assert [p.name for p in paths] == ["compare.json", "compare.md", "compare.png"]
    table = compare_markdown(result)
    shaped = sum(bool(r.get("shaper_designs")) for r in result.rows)
    assert shaped == 1  # pd_strain+zv: the shaper designs' table, its header and one row
    assert sum(line.startswith("| ") for line in table.splitlines()) == 1 + len(result.rows) + 1 + shaped
    assert "| law | loop: f [Hz] | loop: damping | loop: tip residual [mm] | residual: f [Hz]" in table
    assert "P(check fails)" in table


def test_the_command_writes_the_table_and_refuses_bad_options(tmp_path, capsys):
    from flexdesign.cli import main

    out = tmp_path / "cmp"
    assert main(["compare", "--laws", "pd_strain,pd_strain+zvd", "--duration", "4",
                 "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "| pd_strain |" in text and "| pd_strain+zvd |" in text
    assert sorted(p.name for p in out.iterdir()) == ["compare.json", "compare.md", "compare.png",
                                                     "compare_state.json", "provenance.json",
                                                     "report.html", "study.json"]
    assert (out / "compare.md").read_text() in text
    for argv, message in ((["--laws", "pd_strain,,lqg"], "--laws: must be a comma-separated"),
                          (["--runs", "5"], "--runs, --seed: draw the uncertainty runs"),
                          (["--laws", "pd_strain+xx"], "shaper: must be one of none, zv, zvd, ei, got 'xx'")):
        assert main(["compare", *argv, "--out", str(tmp_path / "bad")]) == 2
        assert message in capsys.readouterr().err
    assert not (tmp_path / "bad").exists() or not any((tmp_path / "bad").iterdir())


def test_the_criteria_given_hold_for_the_nominal_check_too():
    from flexdesign.analysis.robustness import LinearVerdicts

    items = compare_items(BASE, ["pd_strain"])  # sampled PM 51.3 deg at its defaults
    loose = run_compare(BASE, items, duration=2.0)
    strict = run_compare(BASE, items, duration=2.0, linear=LinearVerdicts(min_phase_margin_deg=60.0))
    assert loose.rows[0]["check_passed"] and not strict.rows[0]["check_passed"]
    assert strict.rows[0]["sampled_pm_deg"] == loose.rows[0]["sampled_pm_deg"]


def test_a_shaped_law_shows_the_tip_residual_of_both_shaper_designs(result):
    """pd_strain+zv: its own design (the base's shaper_mode, "loop") is its row's run; the other
    (the tip's ringing, 2.5 Hz) is run on its own, and its figure is that run's."""
    (item,) = [i for i in result.items if i.label == "pd_strain+zv"]
    (row,) = [r for r in result.rows if r["label"] == "pd_strain+zv"]
    designs = row["shaper_designs"]
    assert designs["loop"]["frequency_hz"] == item.params.trajectory.shaper_frequency_hz
    assert designs["loop"]["tip_residual_vibration_m"] == row["tip_residual_vibration_m"]
    assert designs["residual"]["frequency_hz"] == pytest.approx(2.5, abs=1e-4)
    params = item.designs["residual"][0]
    (m,) = run_law(params, duration=6.0, truncation=False).metrics["controllers"].values()
    assert designs["residual"]["tip_residual_vibration_m"] == max(m["tip_residual_vibration_m"])
    assert designs["residual"]["tip_residual_vibration_m"] != row["tip_residual_vibration_m"]
    assert not [r for r in result.rows if r["label"] == "pd_strain" and "shaper_designs" in r]
