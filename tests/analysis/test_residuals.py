"""Residual analysis: the NRMSE fit by hand, and the whiteness test's size and power."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal, stats

from flexdesign.analysis.residuals import fit_plot, nrmse_fit, whiteness, whiteness_plot
from flexdesign.errors import ParameterError


def test_nrmse_fit_is_100_for_the_signal_and_0_for_its_mean():
    y = np.sin(np.linspace(0, 7, 300)) + 0.3
    assert nrmse_fit(y, y) == pytest.approx(100.0)
    assert nrmse_fit(y, np.full_like(y, y.mean())) == pytest.approx(0.0, abs=1e-12)


def test_nrmse_fit_by_hand():
    # y = [1, 2, 3, 6]: mean 3, ||y - mean|| = sqrt(4 + 1 + 0 + 9) = sqrt(14);
    # y_hat = [1, 2, 4, 4]: ||y - y_hat|| = sqrt(0 + 0 + 1 + 4) = sqrt(5)
    got = nrmse_fit([1, 2, 3, 6], [1, 2, 4, 4])
    assert got == pytest.approx(100 * (1 - np.sqrt(5 / 14)))
    assert nrmse_fit([1, 2, 3, 6], [7, 7, 7, 7]) < 0  # worse than the mean


@pytest.mark.parametrize(("measured", "simulated", "match"), [
    ([1.0, 1.0, 1.0], [1.0, 2.0, 3.0], "measured: is constant"),
    ([1.0, 2.0, 3.0], [1.0, 2.0], "simulated: must have as many samples as measured"),
    ([1.0, np.nan, 3.0], [1.0, 2.0, 3.0], "measured: must be finite, got nan at row 1"),
])
def test_nrmse_fit_refuses_bad_input(measured, simulated, match):
    with pytest.raises(ParameterError, match=match):
        nrmse_fit(measured, simulated)


def test_whiteness_autocorrelation_and_statistic_by_hand():
    e = np.array([1.0, -1.0, 2.0, 0.0, -2.0, 1.0, 0.5, -0.5])
    w = whiteness(e, lags=3)
    d = e - e.mean()
    r = [np.dot(d[:d.size - k], d[k:]) / np.dot(d, d) for k in range(4)]
    np.testing.assert_allclose(w.autocorrelation, r, rtol=1e-12)
    n = e.size
    q = n * (n + 2) * sum(r[k] ** 2 / (n - k) for k in range(1, 4))
    assert w.ljung_box == pytest.approx(q)
    assert w.p_value == pytest.approx(stats.chi2.sf(q, 3))
    assert w.band == pytest.approx(1.959964 / np.sqrt(n), rel=1e-6)


def test_white_noise_is_rejected_at_about_the_level_alpha():
    runs, alpha = 200, 0.05
    rejected = sum(not whiteness(np.random.default_rng(seed).normal(size=2000)).white
                   for seed in range(runs))
    # the test's size: rejections ~ Binomial(200, 0.05) (mean 10, sd 3.1) for a correct test
    lo, hi = stats.binom.ppf([0.001, 0.999], runs, alpha)
    assert lo <= rejected <= hi


def test_ar1_residual_is_not_white():
    rng = np.random.default_rng(3)
    e = signal.lfilter([1.0], [1.0, -0.5], rng.normal(size=2000))  # e_t = 0.5 e_(t-1) + n_t
    w = whiteness(e)
    assert not w.white and w.p_value < 1e-10
    assert w.autocorrelation[1] == pytest.approx(0.5, abs=0.06)
    assert w.outside > 0.05


@pytest.mark.parametrize(("kwargs", "residual", "match"), [
    ({"lags": 0}, np.ones(100), "lags: must be an integer >= 1"),
    ({"alpha": 1.5}, np.arange(100.0), r"alpha: must be in \(0, 1\)"),
    ({"lags": 25}, np.arange(40.0), "residual: needs more than 2 x lags = 50 samples"),
    ({}, np.r_[np.zeros(60), np.inf], "residual: must be finite, got inf at row 60"),
])
def test_whiteness_refuses_bad_input(kwargs, residual, match):
    with pytest.raises(ParameterError, match=match):
        whiteness(residual, **kwargs)


def test_a_constant_residual_is_white():
    w = whiteness(np.full(100, 2.0), lags=5)
    assert w.white and w.ljung_box == 0 and w.outside == 0
    np.testing.assert_array_equal(w.autocorrelation, [1, 0, 0, 0, 0, 0])


def test_plots_draw_every_model_and_signal():
    t = np.arange(200) * 1e-3
    y = {"theta": np.sin(20 * t), "w0pp": np.cos(30 * t)}
    sims = {"start": {k: 0.9 * v for k, v in y.items()},
            "identified": {k: v + 0.01 for k, v in y.items()}}
    fig = fit_plot(t, y, sims, units={"theta": "rad", "w0pp": "1/m"})
    assert len(fig.axes) == 4
    assert len(fig.axes[0].lines) == 3 and len(fig.axes[2].lines) == 2  # measured + 2 models
    legend = [x.get_text() for x in fig.axes[0].get_legend().get_texts()]
    assert legend[1] == f"start (fit {nrmse_fit(y['theta'], sims['start']['theta']):.1f} %)"
    with pytest.raises(ParameterError, match="simulated\\['start'\\]: has no signal 'w0pp'"):
        fit_plot(t, y, {"start": {"theta": y["theta"]}})
    tests = {"white": whiteness(np.random.default_rng(0).normal(size=500)),
             "ar1": whiteness(signal.lfilter([1.0], [1.0, -0.5],
                                             np.random.default_rng(1).normal(size=500)))}
    fig = whiteness_plot(tests)
    assert len(fig.axes) == 2 and "not white" in fig.axes[1].get_title()
