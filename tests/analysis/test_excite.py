"""The identification experiment (issue 25, item 2): the multisine's spectrum and crest factor,
the open-loop plant it is checked on, the reversals through the Stribeck region within the hub-angle
range and the drive's limit, determinism, the closed-loop reference, the files and the command
line's refusals."""

from __future__ import annotations

import json

import numpy as np
import pytest

from flexdesign import defaults as D
from flexdesign.analysis.excite import (
    CREST_FACTOR_BOUND,
    check_keys,
    default_band,
    design_excitation,
    excitation_plot,
    open_loop_response,
    schroeder_multisine,
)
from flexdesign.cli import main
from flexdesign.errors import ParameterError
from flexdesign.frequencies import natural_frequencies
from flexdesign.params import load_params

FS = 1000.0


@pytest.fixture(scope="module")
def params():
    return load_params()


@pytest.fixture(scope="module")
def limited(params):
    """The arm with a 10 V drive."""
    return params.with_overrides({"drive": {"u_max": 10.0}})


@pytest.fixture(scope="module")
def short(params):
    """A 10 s open-loop experiment of the preset arm."""
    return design_excitation(params, duration=10.0, amplitude=3.0)


def _lines(x: np.ndarray, freq_step: float, fs: float = FS):
    """Frequencies (Hz) and one-sided amplitudes of a record's DFT."""
    spec = 2 * np.abs(np.fft.rfft(x)) / x.size
    return np.arange(spec.size) * fs / x.size, spec


# -- the multisine ------------------------------------------------------------------------------------

@pytest.mark.parametrize("band, samples", [((0.5, 54.4), 2000), ((2.0, 80.0), 500), ((1.0, 7.3), 1000)])
def test_one_period_holds_power_on_every_line_of_the_band_and_nowhere_else(band, samples):
    ms = schroeder_multisine(band=band, period_samples=samples, sample_rate=FS, amplitude=3.0,
                             shift=123)
    freq, spec = _lines(ms.one_period(), FS / samples)
    inside = (freq >= band[0]) & (freq <= band[1])
    assert np.all(spec[inside] > 0.01 * spec.max())           # every harmonic in the band
    np.testing.assert_allclose(spec[inside], spec[inside][0], rtol=1e-9)    # flat
    assert spec[~inside].max() < 1e-12 * spec.max()           # nothing outside, DC included
    np.testing.assert_allclose(ms.frequencies, freq[inside])
    assert ms.peak == pytest.approx(3.0, rel=1e-12)            # scaled to the peak asked for


def test_schroeder_phases_keep_the_crest_factor_low_where_random_phases_do_not():
    rng = np.random.default_rng(1)
    for band, samples in [((0.5, 54.4), 2000), ((0.5, 80.0), 2000), ((2.0, 200.0), 500)]:
        ms = schroeder_multisine(band=band, period_samples=samples, sample_rate=FS, amplitude=1.0)
        x = ms.one_period()
        crest = np.abs(x).max() / np.sqrt(np.mean(x**2))
        assert crest == pytest.approx(ms.crest_factor) and crest < CREST_FACTOR_BOUND, band
        spectrum = np.zeros(samples // 2 + 1, dtype=complex)
        spectrum[ms.harmonics] = np.exp(2j * np.pi * rng.random(ms.harmonics.size))
        random = np.fft.irfft(spectrum, samples)
        assert np.abs(random).max() / np.sqrt(np.mean(random**2)) > CREST_FACTOR_BOUND, band


def test_the_record_is_whole_periods_so_the_multisine_has_no_leakage(short):
    ms, n = short.multisine, len(short.t)
    assert n % ms.samples == 0 and 1 / ms.period <= short.band[0] + 1e-12
    freq, spec = _lines(ms.sampled(n), FS / n)
    on_line = np.isin(np.arange(freq.size), ms.harmonics * (n // ms.samples))
    assert spec[~on_line].max() < 1e-12 * spec.max()
    assert spec[on_line].min() > 0.5 * spec.max()


def test_the_default_band_reaches_past_the_second_free_hub_mode(params):
    low, high = default_band(params)
    second = natural_frequencies(params).free_model[1]
    assert low == D.EXCITE_BAND_LOW_HZ and high == pytest.approx(D.EXCITE_BAND_MODE_FACTOR * second)
    assert natural_frequencies(params).free_model[0] < high and second < high


# -- the open-loop plant ------------------------------------------------------------------------------

def test_the_open_loop_arm_sticks_below_breakaway_and_slides_at_the_viscous_speed_above(params):
    pp = params.plant
    n = 6000
    stuck, _ = open_loop_response(params, u=np.full(n, 0.95 * (pp.F_C + pp.F_SC)))
    assert np.abs(stuck).max() < 1e-6                              # static friction holds it
    u = 1.2 * (pp.F_C + pp.F_SC)
    theta, rate = open_loop_response(params, u=np.full(n, u))
    # far above the Stribeck velocity the friction is F_C + F_V v: steady speed (u - F_C) / F_V
    assert rate[-1] == pytest.approx((u - pp.F_C) / pp.F_V, rel=1e-3)
    np.testing.assert_allclose(np.diff(theta[-100:]) * FS, rate[-100:-1], rtol=2e-3)
    back, back_rate = open_loop_response(params, u=np.full(n, -u))
    np.testing.assert_allclose(back, -theta, atol=1e-9)            # the arm is symmetric


def test_the_reversals_slide_the_hub_both_ways_through_the_stribeck_region(short, params):
    rate = np.gradient(short.theta, short.t)
    vs = params.plant.theta_dot_s
    for sign in (1, -1):
        slow = (sign * rate > 0.3 * vs) & (sign * rate < 3 * vs)
        fast = sign * rate > 3 * vs
        assert slow.sum() > 20 and fast.sum() > 100, sign
    assert 0.2 < short.sliding_fraction < 0.95
    np.testing.assert_allclose(open_loop_response(params, u=short.u)[0], short.theta, atol=1e-12)


def test_the_hub_swings_about_the_centre_of_the_range(short):
    low, high = short.angle_range
    assert low <= short.theta.min() and short.theta.max() <= high
    # balanced: as far one way as the other, no creep to one side
    assert abs(short.theta.max() + short.theta.min()) < 0.2 * (short.theta.max() - short.theta.min())
    assert short.theta.max() > 0.05                                 # and it does move


def test_a_narrow_range_is_met_by_smaller_reversals_and_said(params):
    wide = design_excitation(params, duration=10.0, amplitude=3.0)
    narrow = design_excitation(params, duration=10.0, amplitude=3.0, angle_range=(-0.1, 0.1))
    assert -0.1 <= narrow.theta.min() and narrow.theta.max() <= 0.1
    assert max(narrow.reversal_scales) < 1.0 and np.abs(narrow.reversal).max() < np.abs(
        wide.reversal).max()
    assert any("scaled down" in a for a in narrow.adjustments)


def test_a_range_the_arm_cannot_keep_is_refused_with_what_was_tried(params):
    with pytest.raises(ParameterError, match=r"angle_range: the simulated hub angle leaves "
                       r"\[-0.005, 0.005\] rad even with the reversals reduced.*lower amplitude"):
        design_excitation(params, duration=5.0, amplitude=9.0, angle_range=(-0.005, 0.005))


def test_the_voltage_stays_within_the_drive_limit(limited):
    exc = design_excitation(limited, duration=10.0, amplitude=3.0)
    assert np.abs(exc.u).max() <= 10.0
    assert exc.reversal_peak <= 10.0 - 3.0 and exc.u_max == 10.0
    assert any("drive.u_max (10 V)" in c for c in exc.checks)


def test_the_same_seed_gives_the_same_signal_and_another_a_shifted_multisine(params, short):
    again = design_excitation(params, duration=10.0, amplitude=3.0)
    np.testing.assert_array_equal(again.u, short.u)
    other = design_excitation(params, duration=10.0, amplitude=3.0, seed=5)
    assert not np.allclose(other.multisine.one_period(), short.multisine.one_period())
    # the same lines and amplitudes, only the start within the period differs
    a, b = (np.abs(np.fft.rfft(e.multisine.one_period())) for e in (short, other))
    np.testing.assert_allclose(a, b, atol=1e-9 * a.max())


# -- closed loop -------------------------------------------------------------------------------------

def test_the_closed_loop_reference_starts_at_rest_and_stays_within_the_range(params):
    exc = design_excitation(params, duration=10.0, mode="closed-loop", angle_range=(-0.5, 1.0))
    assert exc.u is None and exc.theta is None
    low, high = exc.angle_range
    assert low <= exc.theta_d.min() and exc.theta_d.max() <= high
    assert exc.theta_d[0] == 0.0 and abs(exc.theta_d[1]) < 1e-5       # faded in from the start
    assert exc.theta_d.max() - exc.theta_d.min() > 0.5 * (high - low)   # it reverses over the range


# -- settings refused -------------------------------------------------------------------------------

@pytest.mark.parametrize("kw, match", [
    (dict(band=(80.0, 0.5)), r"band: must be increasing \(LOW < HIGH\), got 80,0.5"),
    (dict(band=(0.5, 500.0)), r"band: its high end must be below the Nyquist frequency "
                              r"sensors.sample_rate / 2 = 500 Hz"),
    (dict(band=(0.0, 50.0)), r"band: its low end must be > 0 Hz"),
    (dict(duration=1.5), r"duration: must be >= 5 s \(one period of the band's lowest frequency"),
    (dict(band=(0.1, 50.0), duration=8.0), r"duration: must be >= 10 s"),
    (dict(angle_range=(0.1, 1.0)), r"angle_range: must contain the start angle 0"),
    (dict(mode="open"), r"mode: must be one of open-loop, closed-loop, got 'open'"),
    (dict(amplitude=-1.0), r"amplitude: must be > 0, got -1"),
    (dict(mode="closed-loop", amplitude=1.5), r"amplitude: must be < 0.8 x half the angle range"),
])
def test_bad_settings_are_refused_naming_the_setting_and_the_rule(params, kw, match):
    with pytest.raises(ParameterError, match=match):
        design_excitation(params, **({"duration": 10.0} | kw))


def test_an_amplitude_beyond_the_drive_limit_is_refused(limited):
    with pytest.raises(ParameterError, match=r"amplitude: must be <= drive.u_max = 10 V, got 12"):
        design_excitation(limited, duration=10.0, amplitude=12.0)
    with pytest.raises(ParameterError, match=r"amplitude: must be <= drive.u_max - \(F_C \+ F_SC\) "
                                             r"= 3.8 V"):
        design_excitation(limited, duration=10.0, amplitude=5.0)


def test_keys_are_numeric_keys_of_the_parameter_set(params):
    assert check_keys(params, None) == D.EXCITE_KEYS
    with pytest.raises(ParameterError, match=r"keys: plant.F_X: unknown key \(did you mean "
                                             r"'plant.F_"):
        check_keys(params, ["plant.F_C", "plant.F_X"])
    with pytest.raises(ParameterError, match=r"--keys: friction.model: cannot be estimated"):
        check_keys(params, ["friction.model"], flags=True)


# -- the plot, the files, the command line ---------------------------------------------------------------

def test_the_plot_shows_the_signal_its_spectrum_against_the_modes_and_the_angle(short):
    import matplotlib.pyplot as plt

    fig = excitation_plot(short)
    try:
        ax_s, ax_f, ax_a = fig.axes
        modes = {round(line.get_xdata()[0], 6) for line in ax_f.lines[1:]}
        assert {round(f, 6) for f in short.free_hub_hz + short.clamped_hub_hz} == modes
        np.testing.assert_allclose(ax_a.lines[0].get_ydata(), short.theta)
        assert ax_s.get_ylabel() == "u [V]"
    finally:
        plt.close(fig)


def _run(tmp_path, *extra: str) -> tuple[int, str, str]:
    return main(["excite", "--duration", "10", "--amplitude", "3", "--out", str(tmp_path / "x"),
                 *extra])


@pytest.mark.slow  # compiles the identification's sensitivities of its key set (~4.7 s CPU cold)
def test_excite_writes_the_voltage_the_plot_and_the_facts(tmp_path, capsys, params, short):
    assert _run(tmp_path, "--keys", "plant.F_C,plant.J_h") == 0
    out = capsys.readouterr().out
    x = tmp_path / "x"
    assert out.splitlines()[-1] == (f"wrote {x / 'voltage.csv'}, {x / 'excite.png'}, "
                                    f"{x / 'excite.json'}")
    text = (x / "voltage.csv").read_text()
    assert text.splitlines()[0] == "t,u"
    data = np.loadtxt(x / "voltage.csv", delimiter=",", skiprows=1)
    np.testing.assert_allclose(data[:, 0], short.t, atol=1e-12)
    np.testing.assert_allclose(data[:, 1], short.u, rtol=1e-8, atol=1e-8)   # the same signal
    facts = json.loads((x / "excite.json").read_text())
    assert facts["keys"] == ["plant.F_C", "plant.J_h"] and facts["signal_file"] == "voltage.csv"
    assert facts["signal_columns"] == {"t": "s", "u": "V"} and facts["mode"] == "open-loop"
    assert facts["multisine"]["lines"] == len(short.multisine.frequencies)
    assert facts["simulated_hub_angle_rad"]["max"] == pytest.approx(short.theta.max())
    assert (x / "excite.png").read_bytes()[:4] == b"\x89PNG"


def test_closed_loop_writes_the_reference_file(tmp_path, capsys):
    assert main(["excite", "--mode", "closed-loop", "--duration", "10", "--out",
                 str(tmp_path / "x")]) == 0
    assert (tmp_path / "x" / "reference.csv").read_text().splitlines()[0] == "t,theta_d"
    facts = json.loads((tmp_path / "x" / "excite.json").read_text())
    assert facts["predicted_standard_errors"] is None and "closed loop" in \
        facts["predicted_standard_errors_note"]


@pytest.mark.slow  # compiles the identification's sensitivities of its key set (~4.5 s CPU cold)
def test_excite_json_holds_the_predicted_standard_errors_of_the_keys(tmp_path, capsys):
    keys = ["plant.F_C", "plant.F_SC", "plant.F_V", "plant.J_h"]
    assert _run(tmp_path, "--keys", ",".join(keys)) == 0
    errors = json.loads((tmp_path / "x" / "excite.json").read_text())["predicted_standard_errors"]
    assert set(errors) == set(keys)
    assert all(np.isfinite(v) and v > 0 for v in errors.values())
    # the balanced reversals slide the hub in both directions: the friction levels are pinned
    # to a fraction of a percent of the preset's (F_C = 5.47 V, F_V = 0.96 V.s/rad)
    assert errors["plant.F_C"] < 0.01 * 5.47 and errors["plant.F_V"] < 0.01 * 0.96


@pytest.mark.parametrize("argv, message", [
    (["--band", "80,0.5"], "--band: must be increasing (LOW < HIGH), got 80,0.5"),
    (["--band", "0.5,600"], "--band: its high end must be below the Nyquist frequency"),
    (["--band", "a,b"], "--band: must be two numbers LOW,HIGH, got a,b"),
    (["--amplitude", "12", "--config", "LIMITED"], "--amplitude: must be <= drive.u_max = 10 V"),
    (["--amplitude", "0"], "--amplitude: must be > 0, got 0"),
    (["--duration", "1"], "--duration: must be >= 5 s (one period of the band's lowest frequency"),
    (["--keys", "plant.F_C,plant.F_X"], "--keys: plant.F_X: unknown key (did you mean 'plant.F_"),
    (["--angle-range=0.2,1"], "--angle-range: must contain the start angle 0"),
    (["--mode", "open"], "--mode: invalid choice: 'open'"),
])
def test_bad_input_exits_2_naming_the_option_and_the_rule(tmp_path, capsys, argv, message):
    config = tmp_path / "limited.toml"
    config.write_text("[drive]\nu_max = 10.0\n")
    argv = [str(config) if a == "LIMITED" else a for a in argv]
    assert main(["excite", "--out", str(tmp_path / "x"), *argv]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not (tmp_path / "x").exists()                               # nothing written
