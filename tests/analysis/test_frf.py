"""Frequency responses from logs: H1 against known systems, modes read back, the sliding model."""

from __future__ import annotations

import control as ct
import numpy as np
import pytest
from scipy import signal

from flexdesign.analysis.frf import (
    FrfEstimate,
    estimate_frf,
    frf_plot,
    hub_velocity_frf,
    modal_estimates,
    model_frf,
    model_modes,
    sliding_model,
    uniform_sample_time,
)
from flexdesign.closedloop import dwell_model
from flexdesign.errors import ParameterError
from flexdesign.frequencies import natural_frequencies
from flexdesign.params import load_preset

FS = 100.0
#: Modes of the synthetic systems: (f_n [Hz], zeta).
MODE_A, MODE_B = (5.0, 0.02), (31.0, 0.01)


def _mode(fn: float, zeta: float, gain: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    w = 2 * np.pi * fn
    return np.array([gain * w**2]), np.array([1.0, 2 * zeta * w, w**2])


def _simulate(num, den, *, seconds: float, seed: int, noise: float = 0.05, fs: float = FS):
    """Noise-driven response of num/den sampled at fs (ZOH), with white output noise of
    ``noise`` times the output's RMS; returns t, u, y and the discrete system."""
    rng = np.random.default_rng(seed)
    n = int(seconds * fs)
    t = np.arange(n) / fs
    u = rng.normal(size=n)
    sysd = signal.cont2discrete(signal.tf2ss(num, den), 1 / fs, method="zoh")
    y = signal.dlsim(sysd, u)[1]
    y = y.ravel()
    return t, u, y + noise * y.std() * rng.normal(size=n), sysd


def _exact(sysd, f: np.ndarray) -> np.ndarray:
    """Frequency response of a discrete state-space system (A, B, C, D, dt) at f [Hz]."""
    *abcd, dt = sysd
    return np.asarray(ct.ss(*abcd, dt)(np.exp(2j * np.pi * np.asarray(f) * dt))).ravel()


@pytest.fixture(scope="module")
def one_mode():
    t, u, y, sysd = _simulate(*_mode(*MODE_A), seconds=800, seed=1)
    return estimate_frf(t, u, y, nperseg=int(40 * FS)), sysd


def test_h1_matches_the_known_response_within_its_random_error(one_mode):
    est, sysd = one_mode
    assert est.resolution_hz == pytest.approx(0.025) and est.segments == 39
    # where the coherence is high (its estimate is biased upwards where it is low)
    sel = (est.f > 0.5) & (est.coherence > 0.5)
    assert sel.sum() > 300  # 0.5 to about 20 Hz
    exact = _exact(sysd, est.f[sel])
    g = np.sqrt(est.coherence[sel])
    # normalised random error of |H1| (Bendat & Piersol, Random Data, ch. 9)
    eps = np.sqrt(1 - g**2) / (g * np.sqrt(2 * est.segments))
    within = np.abs(est.H[sel] / exact - 1) < 3 * eps
    assert within.mean() > 0.9


def test_modes_of_a_known_second_order_system_are_read_back(one_mode):
    est, _ = one_mode
    (m,) = modal_estimates(est)
    fn, zeta = MODE_A
    # the half-power band 2 zeta f_n = 0.2 Hz spans 8 bins: the window's resolution bias on zeta
    # is about +2 % (20 seeds: +2.0 % mean, 3.3 % at most), the rest is the random error
    assert m.frequency_hz == pytest.approx(fn, rel=0.002)
    assert m.damping == pytest.approx(zeta, rel=0.08)
    assert m.damping_std < 0.05 * zeta
    assert abs(m.damping - zeta) < 0.03 * zeta + 3 * m.damping_std
    assert m.band_hz[0] < fn < m.band_hz[1] and m.coherence > 0.8
    (hp,) = modal_estimates(est, method="half_power")
    assert hp.frequency_hz == pytest.approx(fn, rel=0.01)
    assert hp.damping == pytest.approx(zeta, rel=0.25)


def test_two_modes_are_found_and_nothing_else():
    num_a, den_a = _mode(*MODE_A)
    num_b, den_b = _mode(*MODE_B, gain=0.5)
    num = np.polyadd(np.polymul(num_a, den_b), np.polymul(num_b, den_a))
    den = np.polymul(den_a, den_b)
    t, u, y, _ = _simulate(num, den, seconds=300, seed=2)
    est = estimate_frf(t, u, y, nperseg=int(20 * FS))
    found = modal_estimates(est)
    assert len(found) == 2
    for m, (fn, zeta) in zip(found, (MODE_A, MODE_B), strict=True):
        assert m.frequency_hz == pytest.approx(fn, rel=0.005)
        assert m.damping == pytest.approx(zeta, rel=0.2)
    banded = modal_estimates(est, bands=[(25.0, 40.0)])
    assert len(banded) == 1 and banded[0].frequency_hz == pytest.approx(MODE_B[0], rel=0.005)
    with pytest.raises(ParameterError, match=r"bands\[0\]: must be 0 < f_lo < f_hi"):
        modal_estimates(est, bands=[(40.0, 25.0)])
    with pytest.raises(ParameterError, match=r"bands\[1\]: no lightly damped resonance in 1[0-9.]*-"):
        modal_estimates(est, bands=[(25.0, 40.0), (12.0, 20.0)])
    assert est.as_dict()["segments"] == est.segments and "f_hz" not in est.as_dict()


def test_hub_velocity_is_the_angle_response_times_j_omega():
    # theta = 1 / (s (s / 20 + 1)) u, quantised as an encoder would: theta_dot = 1 / (s / 20 + 1)
    fs = 1000.0
    t, u, theta, _ = _simulate([1.0], [1 / 20, 1.0, 0.0], seconds=100, seed=3, noise=0.0, fs=fs)
    theta = 1e-5 * np.round(theta / 1e-5)  # an encoder of 1e-5 rad (the preset: 1.1e-4)
    est = hub_velocity_frf(t, u, theta, nperseg=int(10 * fs))
    assert est.output == "theta_dot" and est.detrend == "linear"
    sel = (est.f > 0.5) & (est.f < 100)  # a tenth of the sample rate: ZOH aliasing is small
    exact = _exact(signal.cont2discrete(signal.tf2ss([1.0], [1 / 20, 1.0]), 1 / fs,
                                        method="zoh"), est.f[sel])
    rel = np.abs(est.H[sel] / exact - 1)
    assert np.median(rel) < 0.02 and rel.max() < 0.1


@pytest.mark.parametrize(("t", "match"), [
    (np.r_[np.arange(100) * 1e-3, 0.2 + np.arange(100) * 1e-3], "uniform.*row 99 to row 100"),
    (np.r_[0.0, np.nan, np.arange(2, 10) * 1e-3], "t: must be finite, got nan at row 1"),
    (np.arange(10.0)[::-1], "t: must increase"),
])
def test_time_column_must_be_uniform(t, match):
    with pytest.raises(ParameterError, match=match):
        uniform_sample_time(t)


def test_estimate_refuses_bad_input():
    t = np.arange(1000) * 1e-3
    u = np.sin(50 * t)
    with pytest.raises(ParameterError, match="w0pp: must be finite, got nan at row 3"):
        estimate_frf(t, u, np.r_[0, 0, 0, np.nan, np.zeros(996)], output="w0pp")
    with pytest.raises(ParameterError, match="fewer than two segments"):
        estimate_frf(t, u, u, nperseg=900)
    with pytest.raises(ParameterError, match="u: is constant"):
        estimate_frf(t, np.ones(1000), u)
    with pytest.raises(ParameterError, match="y: must have as many samples as t"):
        estimate_frf(t, u, u[:-1])


@pytest.fixture(scope="module")
def preset():
    return load_preset()


def test_sliding_model_is_the_dwell_model_and_slides_at_one_over_f_v(preset):
    f = np.array([0.002, 1.0, 3.4, 20.0, 36.3, 100.0])
    for output in ("theta_dot", "w0pp"):
        m = dwell_model(preset, modes=3, outputs=[output])
        a, b, c = m.A, m.B[:, :1], m.C
        dwell = np.array([(c @ np.linalg.solve(2j * np.pi * x * np.eye(len(a)) - a, b)).item()
                          for x in f])
        np.testing.assert_allclose(model_frf(preset, f, output=output), dwell, rtol=1e-9)
    # a steady slide: velocity per volt 1 / F_V at low frequency (static and LuGre friction)
    lugre = preset.with_overrides({"friction": {"model": "lugre"}})
    for params in (preset, lugre):
        low = model_frf(params, [1e-4], output="theta_dot")[0]
        assert abs(low) == pytest.approx(1 / params.plant.F_V, rel=1e-3)
    with pytest.raises(ParameterError, match="velocity: must be above the stick band"):
        sliding_model(preset, velocity=1e-4)


def test_sampled_model_lags_by_half_a_sample(preset):
    f = np.array([0.5, 2.0, 10.0])
    h = 1e-3
    cont = model_frf(preset, f, output="theta_dot")
    held = model_frf(preset, f, output="theta_dot", sample_time=h)
    np.testing.assert_allclose(np.angle(held / cont), -np.pi * f * h, rtol=0.01)
    np.testing.assert_allclose(np.abs(held / cont), 1, atol=1e-3)
    with pytest.raises(ParameterError, match="Nyquist"):
        model_frf(preset, [600.0], output="w0pp", sample_time=h)


def test_sliding_modes_are_the_free_hub_modes(preset):
    free = natural_frequencies(preset).free_model
    got = model_modes(preset)
    assert len(got) == 3
    for m, fn in zip(got, free, strict=True):
        assert m.frequency_hz == pytest.approx(fn, rel=0.005)  # F_V only damps
    assert got[1].damping == pytest.approx(preset.plant.zeta, rel=0.05)
    assert got[0].damping > 2 * preset.plant.zeta  # the hub's viscous friction damps mode 1


def test_frf_plot_draws_the_estimate_models_and_modes(one_mode):
    est, sysd = one_mode
    modes = modal_estimates(est)
    fig = frf_plot(est, models={"exact": _exact(sysd, est.f)}, modal=modes)
    mag, phase, coh = fig.axes
    assert len(mag.lines) == 2 + len(modes) and len(coh.lines) == 1 + len(modes)
    assert isinstance(est, FrfEstimate)
    with pytest.raises(ParameterError, match=r"models\['bad'\]: must hold one value"):
        frf_plot(est, models={"bad": np.ones(3)})


def test_closed_loop_estimate_with_the_reference_is_unbiased_where_h1_is_not():
    # P = 1 / (s / (2 pi 5) + 1), y = P u + n measured, u = k (r - y): the noise feeds back
    a, b, c, _, _ = signal.cont2discrete(signal.tf2ss([1.0], [1 / (2 * np.pi * 5), 1.0]), 1 / FS,
                                         method="zoh")
    rng = np.random.default_rng(4)
    n_samples, k = int(600 * FS), 2.0
    r = rng.normal(size=n_samples)
    noise = 0.3 * rng.normal(size=n_samples)
    x = np.zeros(a.shape[0])
    u, y = np.empty(n_samples), np.empty(n_samples)
    for i in range(n_samples):  # no feed-through (ZOH): y_i depends on u up to i - 1
        y[i] = (c @ x).item() + noise[i]
        u[i] = k * (r[i] - y[i])
        x = a @ x + b[:, 0] * u[i]
    t = np.arange(n_samples) / FS
    open_loop = estimate_frf(t, u, y, nperseg=int(10 * FS))
    closed = estimate_frf(t, u, y, nperseg=int(10 * FS), reference=r)
    assert closed.estimator == "S_ry/S_ru" and open_loop.estimator == "H1"
    sel = (closed.f > 1) & (closed.f < 15)
    exact = _exact((a, b, c, np.zeros((1, 1)), 1 / FS), closed.f[sel])
    err_closed = np.median(np.abs(closed.H[sel] / exact - 1))
    err_h1 = np.median(np.abs(open_loop.H[sel] / exact - 1))
    assert err_closed < 0.06 and err_h1 > 3 * err_closed
    with pytest.raises(ParameterError, match="reference: is constant"):
        estimate_frf(t, u, y, nperseg=int(10 * FS), reference=np.ones(n_samples))
