"""Never worse than the start: a feasible start is a candidate, kept when nothing beats it."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import pytest

from flexdesign import progress
from flexdesign.analysis.tune import _chosen, _finalists, parse_tune_spec, run_tune
from flexdesign.cli import main
from flexdesign.configtext import toml_text
from flexdesign.params import load_params

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
START = EXAMPLES / "tuned_gains.toml"  # regressor_velocity = "desired": the least u > 50 Hz

#: Two points only: the start ("desired") and "actual", which gives 3 % more u RMS above 50 Hz on
#: the nominal 2 s run (0.2654 V against 0.2569 V; both pass the check).  k's range rounds to its
#: start (4 significant digits): a second coordinate, since cma does not search one.
TWO_POINTS = {
    "budget": 6, "population": 2, "seed": 3, "sigma0": 1.0, "duration": 2.0,
    "variables": {"controller": {"regressor_velocity": {"choices": ["desired", "actual"]},
                                 "k": {"low": 34.87, "high": 34.8701}}},
    "objective": {"weights": {"control_hf_rms_V": 1.0}},
}


def _tune(tmp_path, spec, capsys):
    path = tmp_path / "spec.toml"
    path.write_text(toml_text(spec))
    out = tmp_path / "out"
    code = main(["tune", "--config", str(START), "--spec", str(path), "--out", str(out)])
    printed = capsys.readouterr().out
    report = json.loads((out / "tune_report.json").read_text())
    return code, out, printed, report


@pytest.mark.parametrize("other", ["infeasible", "worse"])
def test_a_start_nothing_beats_is_the_tuned_set(other, tmp_path, capsys):
    spec = TWO_POINTS | ({"constraints": {"metrics": {"control_hf_rms_V": {"max_relative": 1.0}}}}
                         if other == "infeasible" else {})
    code, out, printed, report = _tune(tmp_path, spec, capsys)
    assert code == 0, printed
    # the search visited the other point: infeasible (over the start's u > 50 Hz), or worse
    visited = [c for c in report["history"] if c["values"]["controller.regressor_velocity"]
               == "actual"]
    assert visited
    if other == "infeasible":
        assert not any(c["feasible"] for c in visited)
    else:
        assert all(c["feasible"] and c["objective"] > 1.0 for c in visited)
    assert report["initial"]["feasible"] and report["initial"]["objective"] == pytest.approx(1.0)
    assert report["kept_start"] is True and report["improvement"] == 0.0
    assert report["final"]["objective"] <= report["initial"]["objective"]
    # tuned.toml is the start's set, says so, and loads
    text = (out / "tuned.toml").read_text()
    assert "no improvement over the start: objective 1 (start)" in text
    assert load_params(out / "tuned.toml") == load_params(START)
    assert tomllib.loads(text)["controller"]["regressor_velocity"] == "desired"
    assert "no improvement over the start" in printed and "FAILED" not in printed


def _candidate(index, objective, feasible=True):
    return {"index": index, "objective": objective, "feasible": feasible}


def test_the_finalists_are_never_worse_than_a_feasible_start():
    spec = parse_tune_spec(TWO_POINTS | {"scenarios": {"runs": 1, "validation": 4, "finalists": 3,
                                                       "plant": {"F_C": {
                                                           "distribution": "uniform",
                                                           "relative": True, "low": 0.9,
                                                           "high": 1.1}}}},
                           load_params(START), source="finalists spec")
    top = [_candidate(4, 0.3), _candidate(7, 0.5), _candidate(2, 0.6)]
    state = {"start": _candidate(0, 0.5), "top": top}
    finalists = _finalists(state, spec)
    # the start ties with candidate 7 and ranks first of the two; 0.6 is worse: left out
    assert [c["index"] for c in finalists] == [4, 0, 7]
    assert max(c["objective"] for c in finalists) <= 0.5
    # the best by objective failed more validation draws: the start is kept
    validation = [{"index": 4, "failures": 2}, {"index": 0, "failures": 0},
                  {"index": 7, "failures": 0}]
    assert _chosen(finalists, validation)["index"] == 0
    # an infeasible start is no candidate: the search's best ones, whatever their objective
    state = {"start": _candidate(0, None, feasible=False), "top": top}
    assert [c["index"] for c in _finalists(state, spec)] == [4, 7, 2]
    # nothing feasible anywhere: no tuned set
    assert _chosen(_finalists({"start": _candidate(0, None, False), "top": []}, spec), []) is None


def test_tuned_toml_names_its_start_and_runs_from_another_folder(tmp_path, capsys, monkeypatch):
    """A user law's start: the header names the config and the law, the law file is stored
    relative to tuned.toml, and the file loads and checks from another working directory."""
    config = EXAMPLES / "controllers" / "pid_notch.toml"
    spec = {"budget": 2, "population": 2, "seed": 1, "duration": 1.0,
            "variables": {"controller": {"K_p": {"low": 15.0, "high": 25.0},
                                         "K_d": {"low": 2.5, "high": 3.5}}},
            "objective": {"weights": {"move_error_max_rad": 1.0}}}
    (tmp_path / "spec.toml").write_text(toml_text(spec))
    out = tmp_path / "results" / "tune"
    monkeypatch.chdir(tmp_path)
    assert main(["tune", "--config", str(config), "--spec", "spec.toml", "--out", str(out)]) == 0
    capsys.readouterr()
    text = (out / "tuned.toml").read_text()
    law = tomllib.loads(text)["controller"]["law"]
    assert not Path(law.partition(":")[0]).is_absolute() and law.endswith("pid_notch.py:PidNotch")
    assert (out / law.partition(":")[0]).resolve() == EXAMPLES / "controllers" / "pid_notch.py"
    header = text.split("[controller]")[0]
    assert "erfanian2009" not in header.replace("preset erfanian2009", "")
    assert "from the start: config ../../" in header and "pid_notch.toml" in header
    assert f"law {law!r}" in header
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    tuned = load_params(out / "tuned.toml")
    assert tuned.controller.law == str(EXAMPLES / "controllers" / "pid_notch.py") + ":PidNotch"
    assert main(["check", "--config", str(out / "tuned.toml")]) == 0


def test_a_tune_in_a_log_prints_a_line_per_generation(capsys, monkeypatch):
    """Off a terminal (pytest's stderr), with reporting on as on the command line: the start's
    verdict, then per generation the elapsed time and the best objective so far."""
    monkeypatch.setattr(progress, "LINE_INTERVAL_S", 0.0)  # generations of 2 short runs
    base = load_params(START)
    spec = parse_tune_spec(TWO_POINTS, base, source="two points")
    with progress.reporting():
        result = run_tune(base, spec)
    lines = capsys.readouterr().err.splitlines()
    assert "tune: start feasible (1 of 1 runs pass), objective 1: a candidate" in lines[0]
    gens = [line for line in lines if line.startswith("gain sets: ")]
    generations = result.report["method"]["generations"]
    assert generations >= 2 and len(gens) == generations  # cma stops on the flat fitness
    for g, line in enumerate(gens, start=1):
        assert f"({2 * g:g}/6 gain sets), " in line and f"generation {g}: feasible " in line
        assert line.endswith("best so far 1") and " s; generation" in line
