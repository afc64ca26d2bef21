"""Rig logs: the [log] layout, units and scales, the plausibility checks, and bad logs exit 2."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from flexdesign.cli import main
from flexdesign.errors import ParameterError
from flexdesign.params import load_preset
from flexdesign.rig import LogSpec, load_log_spec, read_log, spec_for, write_log

PARAMS = load_preset()
H = PARAMS.sensors.period


def _signals(n: int = 200):
    t = np.arange(n) * H
    return t, 2.0 * np.sin(3 * t), 0.1 * t, 0.05 * np.cos(20 * t)


def test_what_write_log_writes_reads_back_exactly_with_its_spec(tmp_path):
    t, u, theta, gauge = _signals()
    paths = write_log(tmp_path / "rig.csv", t=t, u=u, theta=theta, gauge=gauge, note="synthetic")
    assert [p.name for p in paths] == ["rig.csv", "rig.toml"]
    assert spec_for(paths[0]) == LogSpec()  # the spec beside the log
    log = read_log(paths[0], PARAMS)
    for got, want in ((log.t, t), (log.u, u), (log.theta, theta), (log.gauge, gauge)):
        np.testing.assert_array_equal(got, want)  # 17 significant digits: exact round trip
    assert log.name == str(paths[0]) and log.voltage_is == "commanded" and len(log) == t.size


def test_counts_ms_and_offsets_are_converted_by_the_spec(tmp_path):
    t, u, theta, gauge = _signals()
    res = PARAMS.sensors.encoder_resolution
    counts = np.round(theta / res)
    adc = np.round(gauge / 1e-4) + 2048
    rows = np.column_stack([t * 1e3, u, counts, adc])
    path = tmp_path / "counts.csv"
    path.write_text("time_ms,volts,enc,adc\n" + "\n".join(",".join(repr(float(v)) for v in r) for r in rows))
    spec = tmp_path / "layout.toml"
    spec.write_text('[log]\ntime = "time_ms"\ntime_unit = "ms"\nvoltage = "volts"\nangle = "enc"\n'
                    'angle_unit = "counts"\ngauge = "adc"\ngauge_unit = "counts"\n'
                    'gauge_scale = 1e-4\ngauge_offset = 2048.0\n')
    log = read_log(path, PARAMS, load_log_spec(spec))
    np.testing.assert_allclose(log.t, t, atol=1e-12)
    np.testing.assert_allclose(log.theta, counts * res)  # the configured encoder's scale
    np.testing.assert_allclose(log.gauge, (adc - 2048) * 1e-4)
    assert np.abs(log.theta - theta).max() <= res / 2 + 1e-15


@pytest.mark.parametrize("text, message", [
    ('[log]\nangle_unit = "grad"\n', r"log.angle_unit: must be one of"),
    ('[log]\nanglee = "x"\n', r"log.anglee: unknown key \(did you mean 'angle'\?\)"),
    ('[log]\ngauge_unit = "counts"\n', r"log.gauge_scale: must be set when log.gauge_unit"),
    ('[log]\ntime = ""\n', r"log.time: must name a column"),
    ('[logs]\ntime = "t"\n', r"has no \[log\] table \(did you mean \[logs\]\?\)"),
])
def test_a_bad_spec_names_the_key_and_the_rule(tmp_path, text, message):
    path = tmp_path / "spec.toml"
    path.write_text(text)
    with pytest.raises(ParameterError, match=message):
        load_log_spec(path)


def _csv(path, header, rows):
    path.write_text(header + "\n" + "\n".join(",".join(map(str, r)) for r in rows) + "\n")
    return path


@pytest.mark.parametrize("case, message", [
    ("nan", r"row 3 \(line 4\), column 'theta'"),
    ("backwards", r"row 11 \(line 12\), column 't': .*time must increase strictly"),
    ("short", r"at least 2|fewer than 2|2 rows|1 row"),
    ("missing", r"missing column 'w0pp' \(the file has: 't', 'u', 'theta'"),
    ("counts", r"column 'theta': holds whole numbers up to .*encoder counts read as radians"),
    ("adc", r"column 'w0pp': a curvature of .* A/D counts read as curvature"),
    ("rate", r"rows 1-2: a log has one row per controller sample, every 0.001 s"),
])
def test_bad_logs_exit_2_naming_the_problem(tmp_path, capsys, case, message):
    t, u, theta, gauge = _signals(50)
    rows = np.column_stack([t, u, theta, gauge]).tolist()
    header = "t,u,theta,w0pp"
    if case == "nan":
        rows[2][2] = "nan"
    elif case == "backwards":
        rows[10][0] = rows[8][0]
    elif case == "short":
        rows = rows[:1]
    elif case == "missing":
        header, rows = "t,u,theta", [r[:3] for r in rows]
    elif case == "counts":
        for i, r in enumerate(rows):
            r[2] = 1000 + 37 * i
    elif case == "adc":
        for r in rows:
            r[3] = 2048
    elif case == "rate":
        for i, r in enumerate(rows):
            r[0] = 2 * H * i
    path = _csv(tmp_path / "bad.csv", header, rows)
    out = tmp_path / "out"
    code = main(["identify", "--data", str(path), "--estimate", "plant.F_C", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err
    assert re.search(message, err), err
    assert not out.exists()  # nothing written


def test_the_strain_limit_follows_the_strip():
    # 1 % strain at the surface of the preset's 1.1 mm strip: 18.2 1/m
    assert math.isclose(2 * 0.01 / PARAMS.link.thickness, 18.18, rel_tol=1e-3)
