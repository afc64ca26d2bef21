"""Single precision (:mod:`flexdesign.fmu.precision`, ``flexdesign export-c --real float``): the
slow modes of a law's update found and named by hand-built cases, the verdict's arithmetic, the
comparison itself null on the double library (bit for bit), and every built-in law and the
example user law measured over the paper's 30 s: within 1 % of double, or exit 1 naming the law,
its figures and the integrator where the rounding accumulates."""

from __future__ import annotations

import json
import math
import re
import shutil
import subprocess
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from flexdesign.cli import main
from flexdesign.fmu.precision import (
    TOLERANCE,
    PrecisionReport,
    SlowMode,
    single_precision,
    slow_modes,
)
from flexdesign.fmu.standalone import export_c

EXAMPLES = Path(__file__).resolve().parents[2] / "examples" / "controllers"
needs_cc = pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None,
                              reason="no C compiler")
H = 1e-3


def _update() -> ca.Function:
    """z = (x_int, x_fast, x_slow, x_out): an integrator of the reading, a pole at 0.5, a pole
    at 0.9995 (time constant -h/ln 0.9995 = 2.0 s) and a state that is 1e5 times the
    integrator (its right eigenvector of the pole at 1 is nearly all x_out)."""
    m, z, t, p = ca.SX.sym("m", 1), ca.SX.sym("z", 4), ca.SX.sym("t"), ca.SX.sym("p", 1)
    z_next = ca.vertcat(z[0] + H * m[0], 0.5 * z[1], 0.9995 * z[2] + m[0], 1e5 * z[0])
    return ca.Function("fd_update", [m, z, t, p], [z_next, p[0] * z[0]])


def test_slow_modes_names_the_integrator_and_the_slow_pole():
    modes = slow_modes(_update(), readings=np.array([0.1]), state=np.zeros(4),
                       params=np.array([2.0]), names=["x_int", "x_fast", "x_slow", "x_out"],
                       period=H)
    assert [m.state for m in modes] == ["x_int", "x_slow"]
    assert modes[0].pole == 1.0 and math.isinf(modes[0].time_constant_s)
    assert modes[1].pole == pytest.approx(0.9995)
    assert modes[1].time_constant_s == pytest.approx(-H / math.log(0.9995), rel=1e-12)
    assert modes[0].describe() == "x_int (pole 1: an integrator)"
    assert "x_slow (pole 0.9995, time constant 2 s)" == modes[1].describe()


def _report(figures: dict, units: dict, slow=()) -> PrecisionReport:
    return PrecisionReport(law="toy", duration_s=30.0, u_max_abs_V=0.05, u_rms_V=0.02,
                           signal_drift={"u": 0.003}, growth=4.5, slow=list(slow),
                           figures=figures, units=units, count_rad=1e-4)


def test_verdict_relative_change_with_a_floor_and_the_message():
    ok = _report({"a_rad": (0.2, 0.2019), "b_m": (0.0, 5e-8)}, {"a_rad": "rad", "b_m": "m"})
    assert ok.change("a_rad") == pytest.approx(0.0095)
    assert ok.change("b_m") == pytest.approx(0.5)  # 5e-8 against the floor 1e-7 m
    assert ok.failing == ["b_m"] and not ok.survives
    fine = _report({"a_rad": (0.2, 0.2019)}, {"a_rad": "rad"})
    assert fine.survives and "every figure within 0.95 % of double" in fine.summary()
    bad = _report({"a_rad": (0.0016, 0.00171)}, {"a_rad": "rad"},
                  [SlowMode("x_e_int", 1.0 + 0j, math.inf)])
    text = bad.summary()
    assert bad.change("a_rad") == pytest.approx(0.06875) and bad.failing == ["a_rad"]
    assert "law 'toy' does not survive single precision" in text
    assert "a_rad 0.00171 against 0.0016 (6.9 %; 1.1 of an encoder count, the figure 16 counts)" \
        in text
    assert "why: the law's slow modes" in text and "x_e_int (pole 1: an integrator)" in text
    data = bad.as_dict()
    assert data["survives"] is False and data["failing"] == ["a_rad"]
    assert data["slow_modes"] == [{"state": "x_e_int", "pole_abs": 1.0, "pole_angle_rad": 0.0,
                                   "time_constant_s": None}]
    json.dumps(data)


@needs_cc
@pytest.mark.slow
def test_the_comparison_is_null_on_the_double_library(params, tmp_path):
    """The same measurement of the double library: no deviation at all (host build bit for bit,
    HIL Δθ = 0), so what it reports for float is float's."""
    lib = export_c(params, tmp_path / "c", real="double", duration=2.0)
    report = single_precision(params, lib.folder, duration=2.0)
    assert report.u_max_abs_V == 0.0 and set(report.signal_drift.values()) == {0.0}
    assert report.figures and all(d == f for d, f in report.figures.values())
    assert report.survives
    assert json.loads((lib.folder / "precision.json").read_text())["survives"] is True


#: Every built-in law with feedback and the example user law: whether float keeps the figures.
LAWS = {"adaptive": None, "pd_strain": "pd_strain.toml", "lqg": "lqg.toml",
        "pid_notch": "pid_notch.toml"}


@needs_cc
@pytest.mark.slow
@pytest.mark.parametrize("law", sorted(LAWS))
def test_float_export_reports_each_law_over_30_s(law, tmp_path, capsys):
    out = tmp_path / "c"
    config = ["--config", str(EXAMPLES / LAWS[law])] if LAWS[law] else []
    code = main(["export-c", "--real", "float", *config, "--out", str(out)])
    printed = capsys.readouterr().out
    data = json.loads((out / "precision.json").read_text())
    assert data["law"] == law and data["duration_s"] == 30.0
    changes = {n: f["relative_change"] for n, f in data["closed_loop"].items()}
    assert {"dwell_error_max_rad", "move_error_max_rad", "control_rms_V",
            "tip_error_max_rad"} <= set(changes)
    for f in data["closed_loop"].values():  # the float loop tracked as the double one did
        assert f["relative_change"] < 0.05 and f["float"] > 0
    # the open loop: the float voltage within a few tens of mV of double's (the drive's 10 V)
    assert 0 < data["open_loop"]["u_max_abs_V"] < 0.1
    if data["survives"]:
        assert code == 0 and max(changes.values()) <= TOLERANCE
        assert "closed loop with the plant FMU: every figure within" in printed
    else:
        assert code == 1 and data["failing"]
        assert all(changes[n] > TOLERANCE for n in data["failing"])
        assert f"law {law!r} does not survive single precision" in printed
        assert "why: " in printed
    # the folder's own check in float: the largest difference from the double voltages
    check = subprocess.run(["make", "-s", "-C", str(out), "check"], capture_output=True,
                           text=True, check=False)
    assert check.returncode == 0, check.stderr
    largest = float(re.search(r"by (\S+) V at most", check.stdout).group(1))
    assert largest == pytest.approx(data["open_loop"]["u_max_abs_V"], rel=1e-5)
    slow = {m["state"] for m in data["slow_modes"]}
    integrators = {"adaptive": {"x_J_h_hat", "x_EI_hat", "x_F_C_hat", "x_F_SC_hat", "x_F_V_hat",
                                "x_e_I"},
                   "lqg": {"x_e_int"}, "pid_notch": {"x_int"}, "pd_strain": set()}
    assert slow == integrators[law]
    assert data["survives"] == (law != "lqg")  # lqg's integral action: see docs/export-c.md
