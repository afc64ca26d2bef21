"""Grey-box identification: keys, noise weights, estimates against a known truth within their
error bars, identifiability, model mismatch in the residuals, the outputs, and failures.

The synthetic rig: a plant whose true values differ from the preset, run open loop by the model
itself at 1 kHz, read by the configured sensors (the encoder's quantisation, the gauge's Gaussian
noise).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from flexdesign.analysis.errors import IdentificationFailed
from flexdesign.analysis.identified import identify_report
from flexdesign.analysis.identify import estimation_keys, identify, noise_levels, synthetic_log
from flexdesign.cli import main
from flexdesign.errors import ParameterError
from flexdesign.params import key_value, load_params, load_preset
from flexdesign.rig import RigLog, write_log
from flexdesign.uncertainty import load_uncertainty

PRESET = load_preset()
#: The start: the preset with a drive lag (so that drive.tau_e is a symbol of the model).
START = PRESET.with_overrides({"drive": {"tau_e": 0.5e-3}})
#: The arm the synthetic rig logs: every estimated key away from the start.
TRUTH = START.with_overrides({"drive": {"tau_e": 1e-3},
                              "plant": {"F_C": 5.0, "F_SC": 0.9, "F_V": 1.1, "J_h": 0.3,
                                        "zeta_1": 0.02}})
SIX = ["plant.F_C", "plant.F_SC", "plant.F_V", "plant.J_h", "plant.zeta_1", "drive.tau_e"]


def excitation(duration: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A multisine of 2.5 V RMS over 0.5-60 Hz on a +-8 V square wave at 0.25 Hz (the hub slides
    both ways and sticks at each reversal)."""
    t = np.arange(int(round(duration / PRESET.sensors.period))) * PRESET.sensors.period
    rng = np.random.default_rng(seed)
    freqs = np.arange(0.5, 60.0, 0.5)
    phases = rng.uniform(0, 2 * np.pi, freqs.size)
    multisine = np.sin(2 * np.pi * freqs[:, None] * t[None, :] + phases[:, None]).sum(axis=0)
    return t, 2.5 * multisine / multisine.std() + 8.0 * np.sign(np.sin(2 * np.pi * 0.25 * t))


def rig_log(truth, t, u, seed: int, name: str = "rig") -> RigLog:
    """What the rig's sensors read while ``truth`` runs open loop on ``u``."""
    return synthetic_log(truth, t, u, seed=seed + 1000, name=name)


# -- the keys and the weights --------------------------------------------------------------------

@pytest.mark.parametrize("keys, message", [
    ([], r"--estimate: name at least one key"),
    (["plant.F_X"], r"plant.F_X: unknown key \(did you mean 'plant.F_"),
    (["plant.zeta"], r"plant.zeta: enters the model as each mode's damping; estimate "
                     r"plant.zeta_1, plant.zeta_2, plant.zeta_3"),
    (["drive.tau_e"], r"drive.tau_e: cannot be estimated: the configured drive has no lag"),
    (["friction.sigma_0"], r"friction.sigma_0: cannot be estimated: the configured friction "
                           r"model is not LuGre"),
    (["controller.k"], r"controller.k: only keys of the plant model can be estimated"),
    (["plant.F_C", "plant.F_C"], r"plant.F_C is named twice"),
])
def test_keys_the_model_cannot_estimate_are_refused_naming_the_rule(keys, message):
    with pytest.raises(ParameterError, match=message):
        estimation_keys(PRESET, keys)


def test_logs_of_the_applied_voltage_fit_a_model_without_the_drive():
    t = np.arange(300) * PRESET.sensors.period
    zero = np.zeros(t.size)
    applied = RigLog(t, zero, zero, zero, "a.csv", voltage_is="applied")
    with pytest.raises(ParameterError, match=r"drive.tau_e: cannot be estimated from the applied "
                                             r"voltage"):
        identify(START, [applied], ["plant.F_C", "drive.tau_e"])
    with pytest.raises(ParameterError, match=r"--data: the logs mix the commanded and the applied"):
        identify(START, [applied, RigLog(t, zero, zero, zero, "b.csv")], ["plant.F_C"])


def test_estimated_keys_start_at_the_models_values_within_their_ranges():
    keys = estimation_keys(START, ["plant.zeta_2", "drive.tau_e", "plant.F_C", "gauge_offset"])
    zeta, tau, f_c, offset = keys
    assert zeta.symbol == "zeta_2" and zeta.start == PRESET.plant.zeta  # unset: plant.zeta
    assert tau.start == 0.5e-3 and tau.lower > 0   # tau_e = 0 would be another structure
    assert f_c.lower == 0.0                          # F_C >= 0
    assert offset.start == 0.0 and offset.lower == -math.inf


def test_the_weights_are_the_encoder_quantum_and_the_gauge_noise_with_its_adc_step():
    s = PRESET.sensors
    assert noise_levels(PRESET)[0] == pytest.approx(2 * math.pi / (400 * 4 * 37) / math.sqrt(12))
    assert noise_levels(PRESET)[1] == pytest.approx(s.strain_noise_std)
    adc = PRESET.with_overrides({"sensors": {"gauge_adc_bits": 12}})
    step = 2 * 0.4 / 2**12
    assert noise_levels(adc)[1] == pytest.approx(math.hypot(s.strain_noise_std, step / math.sqrt(12)))


def _quantisation_errors(theta: np.ndarray, quantum: float, draws: int, seed: int) -> np.ndarray:
    """The encoder's error Q(theta) - theta in units of quantum / sqrt(12), for ``draws`` grids
    at uniform random offsets (draws x samples): what the rig's encoder would read."""
    offset = np.random.default_rng(seed).uniform(0.0, quantum, (draws, 1))
    read = quantum * np.floor((theta[None, :] - offset) / quantum + 0.5) + offset
    return (read - theta[None, :]) / (quantum / math.sqrt(12.0))


def test_the_encoder_error_covariance_is_the_quantisation_errors_over_random_grids():
    """A path that sticks, creeps and slides (and comes back to where it stuck): the covariance
    of G e over 20 000 random grid offsets is the formula's, within the draws' spread; it is
    not the white one (a stuck hub's error is the same every sample)."""
    from flexdesign.analysis.identify_model import encoder_error_covariance
    q = 1e-3
    theta = np.concatenate([np.full(300, 0.2e-3),                  # stuck
                            0.2e-3 + np.linspace(0.0, 2.7e-3, 300),   # creeping, ~9 quanta
                            2.9e-3 + np.cumsum(np.full(300, 0.37e-3)),  # sliding
                            np.full(100, 0.2e-3)])                  # back where it stuck
    gain = np.random.default_rng(1).standard_normal((3, theta.size)) / theta.size
    gain[2] = 1.0 / theta.size                                       # the mean error
    errors = _quantisation_errors(theta, q, 20_000, seed=2)
    measured = np.cov(gain @ errors.T)
    model = encoder_error_covariance(gain, [theta], q)
    assert np.allclose(np.diag(model), np.diag(measured), rtol=0.05), (model, measured)
    corr = lambda c: c / np.sqrt(np.outer(np.diag(c), np.diag(c)))  # noqa: E731
    assert np.allclose(corr(model), corr(measured), atol=0.03)
    white = gain @ gain.T
    assert model[2, 2] > 50 * white[2, 2]  # 400 of 1000 samples at one angle
    # two logs: each its own grid, so their errors are independent
    two = encoder_error_covariance(gain, [theta[:500], theta[500:]], q)
    one_each = (encoder_error_covariance(gain[:, :500], [theta[:500]], q)
                + encoder_error_covariance(gain[:, 500:], [theta[500:]], q))
    assert np.allclose(two, one_each)


def test_the_chunked_passes_give_the_one_pass_readings_and_sensitivities():
    """A record longer than a chunk and not a whole number of them: the state carried between
    chunks gives what one accumulated pass over the whole record gives."""
    from flexdesign.analysis.identify_model import (
        CHUNK,
        accumulated,
        sample_function,
        sensitivities,
        sensitivity_function,
        simulate_record,
    )
    from flexdesign.closedloop import sampled_loop
    n = 2 * CHUNK + 137
    t, u = excitation(n * PRESET.sensors.period, seed=2)
    log = RigLog(t, u, np.zeros(n), np.zeros(n))
    loop = sampled_loop(START, ideal=True)
    x0 = np.zeros(loop.n_plant)
    whole = accumulated(sample_function(loop, ()), n, ("test-whole", loop.key))
    ys = np.asarray(whole(x0, u[None, :], np.zeros(0), loop.parameter_vector(START))[1])
    assert np.allclose(simulate_record(START, log, x0=x0), ys, rtol=0, atol=1e-12)
    symbols = ("F_C", "J_h")
    th = np.array([START.plant.F_C, START.plant.J_h])
    g = sensitivity_function(loop, symbols)
    nt, nx = len(symbols), loop.n_plant
    start = np.concatenate([x0, np.hstack([np.zeros((nx, nt)), np.eye(nx)]).T.ravel()])
    one = np.asarray(accumulated(g, n, ("test-whole-s", loop.key))(
        start, u[None, :], th, loop.parameter_vector(START))[1])
    readings, jac = sensitivities(loop, symbols, log, x0, th, loop.parameter_vector(START))
    assert np.allclose(readings, one[:2], rtol=1e-12, atol=1e-12)
    dy = one[2:].reshape(nt + nx, 2, n).transpose(2, 1, 0).reshape(2 * n, nt + nx)
    assert np.allclose(jac, dy, rtol=1e-12, atol=1e-12)


# -- the estimates ------------------------------------------------------------------------------

@pytest.mark.slow
@pytest.mark.parametrize("seed, restarted", [(0, False), (8, True)])
def test_a_fit_that_whole_log_shooting_left_in_a_local_minimum_reaches_the_truths_basin(seed,
                                                                                      restarted):
    """Seeds of benchmarks/identify.py's rig (12 s).  Seed 0: multiple shooting over the whole
    log ended at cost 13518 against 11669 at the truth.  Seed 8: the growing horizon ended 1922
    above the truth's cost (a stick event made or unmade), which only a restart leaves.  Both
    end at or below the truth's cost, with every key within 3 standard errors."""
    from flexdesign.analysis.identify_model import simulate_record
    from flexdesign.closedloop import sampled_loop
    t, u = excitation(12.0, seed=seed)
    log = rig_log(TRUTH, t, u, seed=seed)
    ys = simulate_record(TRUTH, log, x0=np.zeros(sampled_loop(TRUTH, ideal=True).n_plant))
    r = (ys - np.vstack([log.theta, log.gauge])) / noise_levels(START)[:, None]
    truth_cost = 0.5 * float(np.sum(r * r))
    fit = identify(START, [log], SIX)
    assert fit.cost <= truth_cost, (fit.cost, truth_cost, fit.status)
    assert (": 0 lowered the cost" not in fit.status) == restarted, fit.status
    truth = np.array([key_value(TRUTH, k) for k in SIX])
    assert np.all(np.abs(fit.estimate - truth) <= 3 * fit.standard_error), fit.values()



@pytest.mark.slow
def test_six_keys_lie_within_three_standard_errors_of_the_truth_and_the_outputs_hold(tmp_path,
                                                                                      capsys):
    t, u = excitation(12.0, seed=3)
    fit = rig_log(TRUTH, t, u, seed=3)
    t_v, u_v = excitation(4.0, seed=4)
    val = rig_log(TRUTH, t_v, u_v, seed=4)
    paths = {}
    for name, log in (("fit", fit), ("val", val)):
        paths[name] = write_log(tmp_path / f"{name}.csv", t=log.t, u=log.u, theta=log.theta,
                                gauge=log.gauge)[0]
    config = tmp_path / "start.toml"
    config.write_text("[drive]\ntau_e = 0.5e-3\n")
    out, spec = tmp_path / "id", tmp_path / "spec.toml"
    code = main(["identify", "--config", str(config), "--data", str(paths["fit"]), "--validate",
                 str(paths["val"]), "--estimate", ",".join(SIX), "--out", str(out),
                 "--uncertainty-out", str(spec)])
    printed = capsys.readouterr().out
    assert code == 0, printed
    report = json.loads((out / "identify.json").read_text())
    for key in SIX:
        est = report["keys"][key]
        truth = key_value(TRUTH, key)
        assert abs(est["estimate"] - truth) <= 3 * est["standard_error"], (key, est, truth)
        assert est["standard_error"] < 0.02 * abs(truth)  # and they are tight
    assert report["unidentifiable"] == {}
    assert report["residuals_white"], report["whiteness"]  # the right model: white residuals
    fits = report["logs"][0]["fit_percent"]
    assert fits["identified"]["w0pp"] > 95 and fits["identified"]["w0pp"] > fits["start"]["w0pp"]
    assert report["validation"][0]["fit_percent"]["identified"]["theta"] > 99
    # the identified config is a config of every command, with the estimates
    identified = load_params(out / "identified.toml")
    for key in SIX:
        assert key_value(identified, key) == pytest.approx(report["keys"][key]["estimate"])
    # the uncertainty spec draws around the estimates with their errors
    unc = load_uncertainty(spec, PRESET)
    dist = {d.key: d for d in unc.distributions}
    assert set(dist) == set(SIX) and unc.correlation[0] == tuple(SIX)  # drawn together
    assert dist["plant.F_C"].loc == pytest.approx(report["keys"]["plant.F_C"]["estimate"])
    assert dist["plant.F_C"].scale == pytest.approx(report["keys"]["plant.F_C"]["standard_error"])
    for png in ("fit.png", "whiteness.png", "frf_w0pp.png", "frf_theta_dot.png"):
        assert (out / png).stat().st_size > 10_000
    # the modes read from the data sit at the identified model's (first mode while sliding)
    data, model = report["modes"]["data"], report["modes"]["identified"]
    assert data and abs(data[0]["frequency_hz"] - model[0]["frequency_hz"]) < 0.1 * model[0]["frequency_hz"]
    assert "plant.F_C" in printed and f"validation on {paths['val']}" in printed
    # static friction: the printout says stick-slip makes local minima
    assert report["standard_errors"]["local_minima_with_stick_slip"]
    assert "with stick-slip friction the cost has local minima" in printed
    assert "8 restarts from the estimate" in report["solver"]["status"]


@pytest.mark.slow
def test_a_model_that_misses_the_arms_structure_leaves_residuals_that_are_not_white():
    """Data from LuGre friction and N = 6 modes; the model static friction and N = 3."""
    truth = TRUTH.with_overrides({"friction": {"model": "lugre"}, "link": {"modes": 6}})
    t, u = excitation(8.0, seed=5)
    log = rig_log(truth, t, u, seed=5)
    keys = ["plant.F_C", "plant.F_V", "plant.J_h", "plant.zeta_1"]
    ident = identify(START, [log], keys)
    report = identify_report(START, ident, [log])
    assert not report.data["residuals_white"], report.data["whiteness"]
    assert "NOT white" in report.summary()
    # the model's friction is static (the data's LuGre): the stick-slip note is the model's
    assert report.data["standard_errors"]["local_minima_with_stick_slip"]


@pytest.mark.slow
def test_a_lugre_model_gets_no_stick_slip_note_on_its_errors():
    """The note on the linearised errors is the static friction model's (its stick switch), not
    every fit's: LuGre's model is smooth."""
    lugre = START.with_overrides({"friction": {"model": "lugre"}})
    t, u = excitation(3.0, seed=6)
    log = rig_log(lugre, t, u, seed=6)
    report = identify_report(lugre, identify(lugre, [log], ["plant.F_C"]), [log])
    assert not report.data["standard_errors"]["local_minima_with_stick_slip"]
    assert "with stick-slip friction" not in report.summary()


@pytest.mark.slow
def test_a_key_the_signal_does_not_excite_is_named_unidentifiable():
    """A smooth 1 Hz voltage (ramped in, the hub sliding one way) hardly moves the second mode
    (36 Hz): its damping cannot be read from the data; the hub's keys can."""
    t = np.arange(8000) * PRESET.sensors.period
    ramp = np.where(t < 2, 0.5 - 0.5 * np.cos(np.pi * t / 2), 1.0)
    u = 8.0 * ramp + np.sin(2 * np.pi * t)
    log = rig_log(PRESET, t, u, seed=6)
    ident = identify(PRESET, [log], ["plant.F_V", "plant.J_h", "plant.zeta_2"])
    assert list(ident.unidentifiable) == ["plant.zeta_2"], ident.unidentifiable
    assert "standard error" in ident.unidentifiable["plant.zeta_2"]


@pytest.mark.slow
def test_a_fit_that_fails_exits_1_and_writes_nothing(tmp_path, capsys, monkeypatch):
    """A fit whose phases run out of iterations before it settles is a failed fit."""
    from flexdesign.analysis import identify as module
    monkeypatch.setattr(module, "IDENTIFY_MAX_REFINEMENTS", 3)  # fewer than it needs to settle
    t, u = excitation(2.0, seed=7)
    log = rig_log(TRUTH, t, u, seed=7)
    with pytest.raises(IdentificationFailed, match="did not converge from any of 1 start"):
        identify(START, [log], SIX, max_iterations=2)
    path = write_log(tmp_path / "rig.csv", t=t, u=u, theta=log.theta, gauge=log.gauge)[0]
    monkeypatch.setitem(module.identify.__kwdefaults__, "max_iterations", 2)
    out = tmp_path / "id"
    config = tmp_path / "start.toml"
    config.write_text("[drive]\ntau_e = 0.5e-3\n")
    code = main(["identify", "--config", str(config), "--data", str(path), "--estimate",
                 ",".join(SIX), "--out", str(out)])
    assert code == 1
    assert "nothing was written" in capsys.readouterr().err
    assert not out.exists()
