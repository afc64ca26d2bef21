"""The chain of docs/identify.md through the command line: excite -> run (the rig) -> identify ->
robustness on the identified spec, with the repo's example configs."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from flexdesign.cli import main
from flexdesign.params import key_value, load_params

EXAMPLES = Path(__file__).resolve().parents[2] / "examples" / "identify"
KEYS = ["plant.F_C", "plant.F_V", "plant.J_h"]


@pytest.mark.slow
def test_the_chain_identifies_the_rigs_arm_and_feeds_the_studies(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    start, arm = str(EXAMPLES / "start.toml"), str(EXAMPLES / "arm.toml")
    assert main(["excite", "--config", start, "--duration", "10", "--keys", ",".join(KEYS)]) == 0
    voltage = tmp_path / "results" / "excite" / "voltage.csv"
    assert voltage.read_text().splitlines()[0] == "t,u"
    # the rig: the arm's own model driven open loop, logging what its sensors read
    assert main(["run", "--config", arm, "--voltage", str(voltage)]) == 0
    log = tmp_path / "results" / "run" / "log.csv"
    assert (tmp_path / "results" / "run" / "log.toml").is_file()
    capsys.readouterr()
    assert main(["identify", "--config", start, "--data", str(log), "--estimate", ",".join(KEYS),
                 "--uncertainty-out", "spec.toml"]) == 0
    printed = capsys.readouterr().out
    out = tmp_path / "results" / "identify"
    report = json.loads((out / "identify.json").read_text())
    truth = load_params(arm)
    # the keys left at the start's values (F_SC, zeta_1, tau_e: the arm's differ) make the model
    # miss part of the arm: the friction levels are still pulled close to the arm's, the
    # inertia absorbs some of the missing drive lag, and the residuals say the model is short
    for key, tolerance in (("plant.F_C", 0.02), ("plant.F_V", 0.03), ("plant.J_h", 0.12)):
        est, true = report["keys"][key]["estimate"], key_value(truth, key)
        start_value = key_value(load_params(start), key)
        assert abs(est - true) < tolerance * true, (key, est, true)
        if key != "plant.J_h":  # the inertia stands in for the missing lag: not nearer than 0.28
            assert abs(est - true) < abs(start_value - true), (key, est, true, start_value)
    assert not report["residuals_white"] and "NOT white" in printed
    assert report["logs"][0]["fit_percent"]["identified"]["theta"] > 95
    assert "identified 3 key(s)" in printed
    identified = load_params(out / "identified.toml")
    assert key_value(identified, "plant.F_C") == pytest.approx(report["keys"]["plant.F_C"]["estimate"])
    assert key_value(identified, "controller.k") == key_value(load_params(start), "controller.k")
    # the studies run on what was measured
    assert main(["robustness", "--config", str(out / "identified.toml"), "--uncertainty",
                 "spec.toml", "--runs", "2", "--no-linear"]) == 0
