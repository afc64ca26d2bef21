"""Any input, not only the paper's trajectory: a reference from a file ([trajectory] kind =
"file") and the open loop driven by a voltage file (law open_loop, flexdesign run --voltage), in
the sampled and the continuous loop; bad files exit 2 naming the row and the column."""

from __future__ import annotations

import json

import numpy as np
import pytest

from flexdesign.cli import main
from flexdesign.closedloop import sampled_loop, structure_key
from flexdesign.errors import ParameterError
from flexdesign.inputsignals import VoltageSignal, read_voltage, reference_from_samples
from flexdesign.params import load_params, load_preset
from flexdesign.plant import build_plant
from flexdesign.simulate import simulate
from flexdesign.trajectory import reference

PRESET = load_preset()
PD = PRESET.with_overrides({"controller": {"law": "pd_strain"}})


def _write(path, columns: dict[str, np.ndarray]):
    header = ",".join(columns)
    np.savetxt(path, np.column_stack(list(columns.values())), delimiter=",", header=header,
               comments="", fmt="%.17g")
    return path


def _paper_file(tmp_path, *, derivatives: bool, duration: float = 4.0):
    """The paper's trajectory sampled at 1 kHz into a reference file."""
    t = np.arange(0.0, duration + 1e-9, 1e-3)
    ref = reference(PRESET.trajectory, t)
    cols = {"t [s]": t, "theta_d [rad]": ref[0]}
    if derivatives:
        cols |= {"theta_d_dot [rad/s]": ref[1], "theta_d_ddot [rad/s2]": ref[2]}
    return _write(tmp_path / "ref.csv", cols)


def _with_file(params, path):
    return params.with_overrides({"trajectory": {"kind": "file", "file": str(path)}})


def test_a_file_of_the_papers_reference_with_its_derivatives_reproduces_the_papers_run(tmp_path):
    """The quintic Hermite rule reproduces the samples exactly (its power-basis coefficients at
    a sample are the sample's value, rate and half acceleration), so the paper's law with
    realistic sensors (quantised encoder, gauge noise) runs bit for bit as on (50)-(51)."""
    params = _with_file(PRESET, _paper_file(tmp_path, derivatives=True))
    assert structure_key(params) != structure_key(PRESET)
    a, b = simulate(PRESET, duration=4.0), simulate(params, duration=4.0)
    for name in ("theta_d", "theta", "u", "F_C_hat", "theta_m", "w0pp_m"):
        np.testing.assert_array_equal(b[name], a[name])


@pytest.mark.parametrize("mode", ["sampled", "continuous"])
def test_a_file_of_the_papers_angle_alone_reproduces_the_run_to_the_spline_accuracy(tmp_path, mode):
    """theta_d alone: the rates are the cubic spline's (its acceleration is off by up to 1.5e-5
    rad/s2 where the quintic's jerk jumps); the PD law's run moves by 9e-13 rad sampled,
    2e-11 rad continuous (CVODES at rtol 1e-9)."""
    params = _with_file(PD, _paper_file(tmp_path, derivatives=False))
    a, b = simulate(PD, duration=3.0, mode=mode), simulate(params, duration=3.0, mode=mode)
    np.testing.assert_allclose(b["theta_d"], a["theta_d"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(b["theta"], a["theta"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(b["u"], a["u"], rtol=0, atol=1e-4)


def test_the_derivative_rule_and_the_hold_past_the_ends():
    t = np.linspace(0.0, 1.0, 201)
    spline = reference_from_samples(t, t**3)  # a cubic: the not-a-knot spline is exact
    th, d1, d2 = spline(np.array([0.3, 0.7, 1.5, -1.0]))
    np.testing.assert_allclose(th, [0.027, 0.343, 1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(d1, [3 * 0.09, 3 * 0.49, 0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(d2, [1.8, 4.2, 0.0, 0.0], atol=1e-7)
    quintic = reference_from_samples(t, np.sin(t), np.cos(t), -np.sin(t))
    assert quintic.rule == "quintic Hermite"
    for k, f in enumerate((np.sin, np.cos, lambda x: -np.sin(x))):  # the samples, reproduced
        np.testing.assert_allclose(quintic(t)[k], f(t), rtol=0, atol=1e-12)


def test_the_quintic_hermite_is_scipys_on_uneven_samples():
    """The closed-form coefficients are the polynomial BPoly.from_derivatives builds."""
    from scipy.interpolate import BPoly

    rng = np.random.default_rng(0)
    t = np.cumsum(rng.uniform(0.5, 1.5, 40))
    y, yd, ydd = rng.normal(size=(3, 40))
    ours = reference_from_samples(t, y, yd, ydd)
    theirs = BPoly.from_derivatives(t, np.column_stack([y, yd, ydd]))
    tt = np.linspace(t[0], t[-1], 2001)
    for k in range(3):
        np.testing.assert_allclose(ours(tt)[k], theirs.derivative(k)(tt) if k else theirs(tt),
                                   rtol=0, atol=1e-11)
    with pytest.raises(ParameterError, match="'theta_d_ddot' needs 'theta_d_dot'"):
        reference_from_samples(t, t, None, t)


def test_a_voltage_signal_is_held_over_each_sample():
    v = VoltageSignal(np.array([0.0, 0.1, 0.3]), np.array([1.0, 2.0, 3.0]))
    np.testing.assert_array_equal(v(np.array([-1.0, 0.0, 0.099, 0.1, 0.3 - 1e-9, 0.3, 9.0])),
                                  [1.0, 1.0, 1.0, 2.0, 3.0, 3.0, 3.0])


def _j_eff(params) -> float:
    """J_eff = J_h + rho l^3 (rigid - |c|^2), the hub's inertia at t = 0+ (flexdesign.plant)."""
    pl = dict(build_plant(params).nominal)
    c2 = sum(pl[f"modal_c_{i + 1}"] ** 2 for i in range(params.link.modes))
    return pl["J_h"] + pl["rho"] * pl["l"] ** 3 * (pl["modal_rigid_inertia"] - c2)


OPEN = PRESET.with_overrides({"controller": {"law": "open_loop"},
                              "sensors": {"sample_rate": 10000.0}})


@pytest.mark.parametrize("mode", ["sampled", "continuous"])
def test_open_loop_below_the_breakaway_friction_the_hub_stays_at_rest(mode):
    u = 6.0  # above F_C = 5.47 V, below F_C + F_SC = 6.2 V: stiction holds it
    assert PRESET.plant.F_C < u < PRESET.plant.F_C + PRESET.plant.F_SC
    run = simulate(OPEN, duration=0.3, mode=mode,
                   voltage=VoltageSignal(np.array([0.0, 1.0]), np.array([u, u])))
    np.testing.assert_array_equal(run["u"], u)
    assert np.max(np.abs(run["theta"])) < 1e-9 and np.max(np.abs(run["theta_dot"])) < 1e-9


@pytest.mark.parametrize("mode", ["sampled", "continuous"])
def test_open_loop_above_the_breakaway_friction_the_hub_accelerates_as_by_hand(mode):
    """theta_ddot(0+) = (u - F_C - F_SC) / J_eff: the link is undeformed and at rest, so the
    hub row of the plant is J_eff theta_ddot = u - F (measured: within 2e-5 after 0.1 ms)."""
    u = 8.0
    run = simulate(OPEN, duration=0.01, mode=mode,
                   voltage=VoltageSignal(np.array([0.0, 1.0]), np.array([u, u])))
    expected = (u - PRESET.plant.F_C - PRESET.plant.F_SC) / _j_eff(OPEN)
    np.testing.assert_allclose(run["theta_dot"][1] / run.t[1], expected, rtol=1e-3)
    assert run["theta"][-1] > 0


def test_a_voltage_files_run_is_deterministic_and_applies_its_samples(tmp_path):
    rng = np.random.default_rng(3)
    t = np.arange(0.0, 0.5, 1e-3)
    u = 9.0 * np.sign(np.sin(2 * np.pi * 2 * t)) + rng.normal(0, 1, t.size)
    voltage = read_voltage(_write(tmp_path / "u.csv", {"t": t, "u [V]": u}))
    params = PRESET.with_overrides({"controller": {"law": "open_loop"}})
    a = simulate(params, duration=0.5, voltage=voltage)
    b = simulate(params, duration=0.5, voltage=voltage)
    for name in a.signals:
        np.testing.assert_array_equal(a[name], b[name])
    np.testing.assert_array_equal(a["u"], u)  # at the file's own rate: sample for sample
    # what the controller read: the encoder's quanta, the gauge's noise
    res = params.sensors.encoder_resolution
    np.testing.assert_allclose(a["theta_m"] / res, np.round(a["theta_m"] / res), atol=1e-6)
    assert 0.5 < np.std(a["w0pp_m"] - a["w0pp"]) / params.sensors.strain_noise_std < 1.5


def test_an_open_loop_without_a_voltage_is_refused():
    with pytest.raises(ParameterError, match=r"controller.law: 'open_loop' is driven by a "
                                             r"voltage signal .*--voltage"):
        simulate(PRESET.with_overrides({"controller": {"law": "open_loop"}}), duration=0.1)


def test_the_reference_keys_and_their_rules(tmp_path):
    cfg = tmp_path / "cfg" / "c.toml"
    cfg.parent.mkdir()
    cfg.write_text('[trajectory]\nkind = "file"\nfile = "ref.csv"\n')
    assert load_params(cfg).trajectory.file == str((cfg.parent / "ref.csv").resolve())
    with pytest.raises(ParameterError, match=r"trajectory.file: kind = 'file' needs"):
        PRESET.with_overrides({"trajectory": {"kind": "file"}})
    with pytest.raises(ParameterError, match=r"trajectory.kind: must be one of paper, file"):
        PRESET.with_overrides({"trajectory": {"kind": "spline"}})
    with pytest.raises(ParameterError, match=r"trajectory.shaper: shapes the paper's"):
        PRESET.with_overrides({"trajectory": {"kind": "file", "file": "r.csv", "shaper": "zv"}})
    with pytest.raises(ParameterError, match=r"trajectory.file: .*missing.csv: cannot read"):
        sampled_loop(_with_file(PRESET, tmp_path / "missing.csv"))


def test_the_closed_loop_fmu_carries_a_file_reference_and_refuses_the_open_loop(tmp_path):
    """A file's reference is a table inside the FMU (tests/fmu/test_fmu_file_reference.py); an
    open-loop voltage is not: the plant FMU takes it as its input."""
    from flexdesign.fmu.errors import FmuInputError
    from flexdesign.fmu.export import kind_model

    params = _with_file(PD, _paper_file(tmp_path, derivatives=False, duration=1.0))
    model, _ = kind_model("closed-loop", params)
    assert "reference: the file ref.csv (the cubic spline through its 1001 samples" in \
        model.description
    assert [v.name for v in model.inputs] == ["tau_d"]
    with pytest.raises(FmuInputError, match=r"controller.law: 'open_loop' .*--kind plant"):
        kind_model("controller", PRESET.with_overrides({"controller": {"law": "open_loop"}}))


# -- the command line -----------------------------------------------------------------------------

@pytest.mark.slow  # cold: compiles the open loop at N and N + 2 and plots (7 s; 3 s cached)
def test_run_voltage_writes_its_results(tmp_path, capsys):
    t = np.arange(0.0, 0.4 + 1e-9, 1e-3)
    u = np.where(t < 0.2, 8.0, -8.0)
    path = _write(tmp_path / "u.csv", {"t [s]": t, "u [V]": u})
    out = tmp_path / "out"
    assert main(["run", "--voltage", str(path), "--out", str(out)]) == 0
    assert "open loop" in capsys.readouterr().out
    header = (out / "timeseries.csv").read_text().splitlines()[0].split(",")
    data = np.loadtxt(out / "timeseries.csv", delimiter=",", skiprows=1)
    assert data.shape[0] == 400  # the file's last time, 0.4 s, is the default duration
    np.testing.assert_array_equal(data[:, header.index("open_loop.u [V]")], u[:400])
    assert "open_loop.theta_m [rad]" in header and "open_loop.w0pp_m [1/m]" in header
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["law"] == "open_loop" and metrics["voltage_file"] == str(path)


BAD = {
    "nan": ("t,u\n0,1\n0.001,nan\n0.002,1\n", r"row 2 \(line 3\), column 'u': NaN"),
    "inf": ("t,u\n0,1\n0.001,-inf\n0.002,1\n", r"row 2 \(line 3\), column 'u': -inf"),
    "back": ("t,u\n0,1\n0.002,1\n0.001,1\n", r"row 3 \(line 4\), column 't': time 0.001 s is not "
                                             r"after the previous row's 0.002 s"),
    "one row": ("t,u\n0,1\n", r"too short: 1 row"),
    "sub-period": ("t,u\n0,1\n0.0005,1\n", r"too short: it spans 0.0005 s, less than one "
                                           r"sampling period \(0.001 s\)"),
    "column": ("t,volts\n0,1\n1,1\n", r"missing column 'u' \(the file has: 't', 'volts'"),
    "text": ("t,u\n0,1\n1,high\n", r"row 2 \(line 3\), column 'u': 'high' is not a number"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_a_bad_voltage_file_exits_2_naming_the_problem(tmp_path, capsys, case):
    text, match = BAD[case]
    path = tmp_path / "u.csv"
    path.write_text(text)
    assert main(["run", "--voltage", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert err.startswith(f"flexdesign run: error: --voltage: {path}: ")
    assert __import__("re").search(match, err), err
    assert not (tmp_path / "out").exists()


def test_an_unreadable_voltage_file_exits_2(tmp_path, capsys):
    assert main(["run", "--voltage", str(tmp_path / "none.csv"), "--out", str(tmp_path)]) == 2
    assert "--voltage: " in (err := capsys.readouterr().err) and "cannot read the file" in err


@pytest.mark.parametrize("case", ["nan", "back", "one row"])
def test_a_bad_reference_file_exits_2_naming_the_problem(tmp_path, capsys, case):
    text, match = BAD[case]
    (tmp_path / "ref.csv").write_text(text.replace("u", "theta_d"))
    cfg = tmp_path / "c.toml"
    cfg.write_text('[trajectory]\nkind = "file"\nfile = "ref.csv"\n')
    assert main(["run", "--config", str(cfg), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("flexdesign run: error: trajectory.file: ") and "Traceback" not in err
    assert __import__("re").search(match.replace("'u'", "'theta_d'"), err), err


def test_the_batch_engine_runs_each_reference_file_of_one_structure(tmp_path):
    """Two reference files, one loop structure: each batch run follows its own file (the
    compiled loop is shared, the samples are not) and gives the metrics simulate gives."""
    from flexdesign.batch import BatchOptions, run_batch
    from flexdesign.metrics import table_values

    t = np.arange(0.0, 1.0 + 1e-9, 1e-3)
    ref = reference(PD.trajectory, t)
    got, expected = [], []
    for scale in (1.0, 0.5):
        path = _write(tmp_path / f"ref{scale}.csv", {"t": t, **{n: scale * r for n, r in zip(
            ("theta_d", "theta_d_dot", "theta_d_ddot"), ref, strict=True)}})
        params = _with_file(PD, path)
        table = run_batch(params, [{}], options=BatchOptions(duration=1.0), progress=False).table
        got.append(table.column("move_error_max_rad")[0].as_py())
        expected.append(table_values(simulate(params, duration=1.0), params)["move_error_max_rad"])
    assert got == expected and got[0] > 1.5 * got[1]
