"""Gain maps and the analysis report (plots + analysis.json)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from flexdesign.analysis.errors import AnalysisInputError
from flexdesign.analysis.gainmap import gain_map
from flexdesign.analysis.report import write_analysis
from flexdesign.files import json_safe as to_jsonable
from flexdesign.params import load_params

PARAMS = load_params(None)


def test_gain_map_finds_the_sampled_stability_boundary_in_k_m():
    gm = gain_map(PARAMS, x_name="k", y_name="k_m", x=[2.0, 5.0], y=[0.1, 0.87, 2.0])
    assert gm.stable.shape == (3, 2)
    assert gm.stable.all()
    assert gm.sampled_stable[0].all() and not gm.sampled_stable[1:].any()
    assert np.all(gm.least_damping[1:] < 0)
    with pytest.raises(AnalysisInputError, match="gain"):
        gain_map(PARAMS, x_name="regressor_velocity", y_name="k")


def test_to_jsonable_removes_non_finite_numbers():
    data = to_jsonable({"a": math.nan, "b": [math.inf, 1.0], "c": 1 + 2j, "d": np.array([1.0, np.nan])})
    assert data == {"a": None, "b": [None, 1.0], "c": [1.0, 2.0], "d": [1.0, None]}


@pytest.mark.slow
def test_write_analysis(tmp_path):
    messages = []
    written = write_analysis(PARAMS, tmp_path / "out", progress=messages.append)
    path = written.path
    assert path == tmp_path / "out" / "analysis.json"
    assert [p.name for p in written.plots] == json.loads(path.read_text())["plots"]
    assert written.check.passed is json.loads(path.read_text())["check"]["passed"]
    data = json.loads(path.read_text(), parse_constant=lambda c: pytest.fail(f"non-JSON {c}"))
    assert messages
    assert set(data) >= {"filter", "operating_points", "spillover", "noise"}
    assert data["filter"]["bandwidth_hz"] == pytest.approx(1 / (2 * math.pi * 0.01))
    # the linear analysis runs at the N where the check's margins converged (6 for the paper)
    assert data["settings"]["modes"] == data["convergence"]["modes_used"] == 6
    assert data["settings"]["simulation_modes"] == 3
    assert len(data["filter"]["attenuation_db"]) == len(data["filter"]["phase_deg"]) == 6
    conv = data["convergence"]
    assert conv["converged"] is True and [r["modes"] for r in conv["rows"]] == [3, 4, 5, 6, 7, 8]
    assert conv["tolerances"] == {"gain_margin_db": 0.5, "phase_margin_deg": 0.5,
                                  "delay_margin_relative": 0.05, "least_damping": 0.005,
                                  "max_abs_z": 0.001, "lag_margin_relative": 0.05,
                                  "lag_margin_s": 5e-5}
    for row in conv["rows"]:
        assert {(x["point"], x["loop"]) for x in row["loops"]} == {
            (p, loop) for p in ("dwell", "peak_velocity") for loop in ("continuous", "sampled")}
        assert all(x["stable"] is (x["loop"] == "continuous") for x in row["loops"])
        # the lag margin beside the delay margin: 0 for the unstable sampled loop
        assert all((x["lag_margin_s"] > 0) is (x["loop"] == "continuous") for x in row["loops"])
    assert data["check"]["lag_margin_s"] == 0.0
    assert data["settings"]["drive"]["tau_e_s"] == 0.0 and data["settings"]["drive"]["u_max_V"] is None
    assert "convergence.png" in data["plots"]
    assert data["check"]["modes_used"] == 6 and data["check"]["passed"] is False
    names = [op["name"] for op in data["operating_points"]]
    assert names == ["dwell", "peak_velocity"]
    for op in data["operating_points"]:
        for key in ("closed_loop_poles", "stable", "mode_damping", "gain_margin_db", "phase_margin_deg",
                    "delay_margin_s"):
            assert key in op and key in op["sampled"]
        assert all(len(p) == 2 for p in op["closed_loop_poles"])
        assert op["stable"] is True and op["sampled"]["stable"] is False
    assert [r["modes"] for r in data["spillover"]] == list(range(1, 9))
    assert all({"modes", "stable", "max_real_part"} <= set(r) for r in data["spillover"])
    for key in ("predicted_rms_V", "simulated_rms_V"):
        assert set(data["noise"][key]) == {"filtered", "unfiltered"}
    for name in data["plots"]:
        assert (tmp_path / "out" / name).stat().st_size > 1000
    assert not list((tmp_path / "out").glob(".*tmp"))
