"""A reference from a file ([trajectory] kind = "file") inside the closed-loop and controller
FMUs: a table in the generated C holding the very samples the sampled simulation feeds its step
(fmu/reftable.py); the FMUs replay `flexdesign run`'s move, the open loop is refused with a
pointer to the plant FMU, a file too long for the table is refused, and validation refuses a
configuration whose file is not the one the FMU carries."""

from __future__ import annotations

import json
import zipfile

import casadi as ca
import numpy as np
import pytest

from flexdesign.cli import main
from flexdesign.closedloop import sampled_loop
from flexdesign.fmu.errors import FmuInputError
from flexdesign.fmu.export import METADATA_MEMBER, export_kind, kind_model
from flexdesign.fmu.reftable import MAX_TABLE_ROWS, sample_expression, sample_rows
from flexdesign.fmu.validate import (
    SAMPLED_CS_TOLERANCES,
    simulate_fmu_file,
    validate_against_simulation,
)
from flexdesign.params import load_preset
from flexdesign.simulate import simulate

PRESET = load_preset()


def _smooth(t: np.ndarray, a: float, b: float) -> np.ndarray:
    s = np.clip((t - a) / (b - a), 0.0, 1.0)
    return s * s * (3 - 2 * s)


def _write(path, t, theta_d, *extra):
    names = ["t [s]", "theta_d [rad]", "theta_d_dot [rad/s]"][:2 + len(extra)]
    np.savetxt(path, np.column_stack([t, theta_d, *extra]), delimiter=",",
               header=",".join(names), comments="", fmt="%.17g")
    return path


def _move(tmp_path, name="ref.csv", *, scale=1.0):
    """Up 1.2 rad from 0.2 s to 1.2 s, back by 0.6 rad from 1.8 s to 2.6 s, 10 ms samples to
    3 s: the hub breaks away, sticks in the dwell and reverses (the paper's law, preset)."""
    t = np.arange(0.0, 3.0 + 1e-9, 0.01)
    return _write(tmp_path / name, t, scale * (1.2 * _smooth(t, 0.2, 1.2)
                                               - 0.6 * _smooth(t, 1.8, 2.6)))


def _with_file(params, path):
    return params.with_overrides({"trajectory": {"kind": "file", "file": str(path)}})


def test_the_table_holds_the_simulations_samples_and_the_hold_past_the_end(tmp_path):
    """Uneven samples with rates (cubic Hermite), ending between two samples of the loop: the
    table's row at every sample t_k = k h, past its last row too, is bit for bit the sampled
    simulation's per-sample input; its last row is the first sample after the file (rates 0)."""
    t = np.array([0.0, 0.13, 0.4, 0.41, 0.9, 1.2345])
    path = _write(tmp_path / "r.csv", t, np.sin(3 * t), 3 * np.cos(3 * t))
    loop = sampled_loop(_with_file(PRESET, path))
    rows = sample_rows(loop)
    assert rows.shape == (1236, 3)              # k = 0..1235: 1.235 < 1.2345 < 1.236
    t_k = ca.SX.sym("t_k")
    lookup = ca.Function("lookup", [t_k], [sample_expression(loop, t_k)]).map(1400)
    k = np.arange(1400)
    got = np.asarray(lookup(k * loop.period)).T
    np.testing.assert_array_equal(got, loop.input_rows(k * loop.period))
    np.testing.assert_array_equal(got[1235:], np.tile(got[1235], (165, 1)))
    assert got[1235, 0] == pytest.approx(np.sin(3 * 1.2345), abs=1e-12)
    assert got[1235, 1] == got[1235, 2] == 0.0
    assert got[1234, 1] == pytest.approx(3 * np.cos(3 * 1.234), abs=1e-2)   # still moving


def test_the_open_loop_has_no_closed_loop_or_controller_fmu():
    """The voltage of an open-loop run is not carried: the message points to the plant FMU."""
    params = PRESET.with_overrides({"controller": {"law": "open_loop"}})
    for kind in ("closed-loop", "controller"):
        with pytest.raises(FmuInputError, match=rf"controller.law: 'open_loop' is driven by a "
                                                rf"voltage signal; there is no {kind} FMU of it: "
                                                r"export the plant FMU \(--kind plant\)"):
            kind_model(kind, params)


def test_a_file_too_long_for_the_table_exits_2_naming_the_limit(tmp_path, capsys):
    """Two samples 250 s apart: the sampled table needs a row per 1 ms sample up to the first
    one after the file's end (k = 0..250 001), more than MAX_TABLE_ROWS; refused before
    anything is built or written."""
    path = _write(tmp_path / "long.csv", np.array([0.0, 250.0]), np.array([0.0, 1.0]))
    config = tmp_path / "c.toml"
    config.write_text(f'[trajectory]\nkind = "file"\nfile = "{path.name}"\n')
    out = tmp_path / "cl.fmu"
    assert main(["export-fmu", "--config", str(config), "--kind", "closed-loop",
                 "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert (f"trajectory.file: long.csv: the FMU carries the reference as a table of at most "
            f"{MAX_TABLE_ROWS} rows, this one needs 250002 (its samples at 1000 Hz up to 250 s); "
            f"end the file sooner"
            in err), err
    assert "--kind plant" in err and "Traceback" not in err
    assert not out.exists() and not list(tmp_path.glob("cl*"))


def test_the_continuous_tables_limit_counts_the_files_pieces(tmp_path, monkeypatch):
    """Continuous timing carries the file's polynomial (a piece between each two samples): a
    file of n rows needs n - 1; the limit is lowered here so the file stays small."""
    import flexdesign.fmu.reftable as reftable

    path = _move(tmp_path)                          # 301 rows, 300 pieces
    params = _with_file(PRESET, path)
    monkeypatch.setattr(reftable, "MAX_TABLE_ROWS", 299)
    with pytest.raises(FmuInputError, match=r"at most 299 rows, this one needs 300 \(its "
                                            r"polynomial pieces\)"):
        kind_model("closed-loop", params, timing="continuous")
    monkeypatch.setattr(reftable, "MAX_TABLE_ROWS", 300)
    model, _ = kind_model("closed-loop", params, timing="continuous")
    assert ("reference: the file ref.csv (the cubic spline through its 301 samples from 0 to "
            "3 s, held before and after them), carried inside as 300 polynomial pieces x 4 "
            "coefficients") in model.description
    assert model.metadata["reference"]["rows"] == 300
    controller, _ = kind_model("controller", params, timing="continuous")
    assert controller.description.endswith(
        "reference: its inputs theta_d, theta_d_dot, theta_d_ddot (the configuration's "
        "trajectory.file is not inside it)")
    assert "reference" not in controller.metadata


@pytest.mark.slow  # two compilations (the closed loop, the controller) and a Model Exchange run
def test_the_fmus_replay_the_files_move_as_the_simulation_does(tmp_path):
    """The closed-loop FMU (FMI 2.0 CS and ME, one binary) and the controller FMU carry the
    file's reference: FMPy runs them with no reference wired and they agree with the in-process
    run of the same file to the paper's-reference tolerances (CS: bit for bit; ME: the replay on
    its own samples to rounding); a configuration with another file is refused."""
    params = _with_file(PRESET, _move(tmp_path))
    duration = 3.5                                   # past the file's end: the hold
    run = simulate(params, duration=duration)
    assert run["theta"].max() > 1.0 and abs(run["theta"][-1] - run["theta"][3000]) < 1e-3

    cs = export_kind("closed-loop", params, tmp_path / "cl.fmu", reference_duration=duration,
                     with_compatibility_files=False)
    with zipfile.ZipFile(cs) as z:
        meta = json.loads(z.read(METADATA_MEMBER))
        md = z.read("modelDescription.xml").decode()
    assert meta["reference"]["file"] == "ref.csv" and meta["reference"]["rows"] == 3002
    assert "reference: the file ref.csv (the cubic spline through its 301 samples" in md
    assert 'causality="input"' in md and md.count('causality="input"') == 1   # tau_d only
    fmu = simulate_fmu_file(cs, duration=duration, output_interval=1e-3,
                            outputs=["theta", "theta_d", "u"])
    for name in ("theta", "theta_d", "u"):   # the FMU's own run, nothing wired: bit for bit
        np.testing.assert_array_equal(fmu[name][:run[name].size], run[name])
    report = validate_against_simulation(cs, params, duration=duration)
    assert report.passed, report.summary()
    assert all(report.deviations[n] <= SAMPLED_CS_TOLERANCES[n].atol
               for n in ("theta", "theta_d", "e", "u"))

    me = export_kind("closed-loop", params, tmp_path / "cl_me.fmu", interface="me",
                     reference_duration=2.0, with_compatibility_files=False)
    report = validate_against_simulation(me, params, duration=2.0)
    assert report.passed, report.summary()
    replay = report.runs[1]
    assert "replayed on its own samples" in replay.label
    assert replay.deviations["u"] <= 1e-12 and replay.deviations["e"] <= 1e-12

    ctrl = export_kind("controller", params, tmp_path / "ctrl.fmu", reference_duration=duration,
                       with_compatibility_files=False)
    report = validate_against_simulation(ctrl, params, duration=duration)
    assert report.passed, report.summary()
    assert report.deviations["e"] <= 1e-12 and report.deviations["u_command"] <= 1e-12

    other = _with_file(PRESET, _move(tmp_path, "other.csv", scale=0.5))
    with pytest.raises(FmuInputError, match=r"the FMU carries the reference the file 'ref.csv' "
                                            r"\(301 samples, table sha256 [0-9a-f]{12}\), the "
                                            r"configuration's is the file 'other.csv'"):
        validate_against_simulation(cs, other, duration=1.0)


def test_the_master_feeds_the_continuous_controller_the_files_reference(tmp_path, monkeypatch):
    """The continuous controller FMU takes the reference as inputs: with a file the master of
    cosimulate_continuous feeds it the file's (the continuous loop's interpolation, held past
    the end), not the paper's."""
    import flexdesign.fmu.cosim as cosim
    from flexdesign.inputsignals import file_reference

    params = _with_file(PRESET, _move(tmp_path))
    seen = {}
    monkeypatch.setattr(cosim, "run_master", lambda *a, sources, **k: seen.update(sources=sources))
    cosim.cosimulate_continuous(tmp_path / "p.fmu", tmp_path / "c.fmu", params, duration=1.0)
    t = np.array([0.0, 0.55, 1.0, 2.2, 3.0, 3.7])
    fed = seen["sources"](t)
    expected = file_reference(params.trajectory, period=params.sensors.period)(t)
    for name, want in zip(("theta_d", "theta_d_dot", "theta_d_ddot"), expected, strict=True):
        np.testing.assert_array_equal(fed[name], want)
    assert fed["theta_d"][-1] == pytest.approx(0.6, abs=1e-12) and fed["theta_d_dot"][-1] == 0.0
    np.testing.assert_array_equal(fed["tau_d"], np.zeros(t.size))
