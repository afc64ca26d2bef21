"""Noise prediction: H2 computation against a Monte-Carlo run, scaling, and the simulated figure."""

from __future__ import annotations

import math

import numpy as np
import pytest

from analysis.errors import AnalysisInputError
from analysis.linearize import discretise, linearise
from analysis.noise import compare_noise, predict_noise
from flexdesign.params import load_params

PARAMS = load_params(None)


def test_prediction_matches_a_monte_carlo_run_of_the_linear_loop():
    pred = predict_noise(PARAMS, point="peak_velocity")
    sys = discretise(linearise(PARAMS, point="peak_velocity"), delay_samples=0).closed_loop
    rng = np.random.default_rng(7)
    n = 200_000
    noise = np.vstack([rng.normal(0, pred.quantisation_std, n), rng.normal(0, pred.strain_std, n)])
    a, b, c, d = (np.asarray(m) for m in (sys.A, sys.B, sys.C[[0], :], sys.D[[0], :]))
    x = np.zeros(a.shape[0])
    u = np.empty(n)
    for k in range(n):
        u[k] = c[0] @ x + d[0] @ noise[:, k]
        x = a @ x + b @ noise[:, k]
    assert np.sqrt(np.mean(u[20_000:] ** 2)) == pytest.approx(pred.rms_V, rel=0.03)
    assert pred.rms_V == pytest.approx(math.hypot(pred.encoder_rms_V, pred.strain_rms_V), rel=1e-12)


def test_prediction_scales_with_the_noise_levels():
    base = predict_noise(PARAMS, sources=("strain",))
    louder = predict_noise(PARAMS.with_overrides({"sensors": {"strain_noise_std": 4e-3}}),
                           sources=("strain",))
    assert base.encoder_rms_V == 0.0
    assert louder.rms_V == pytest.approx(2 * base.rms_V, rel=1e-9)


def test_stuck_hub_prediction_is_finite():
    pred = predict_noise(PARAMS, point="dwell", friction="stuck", sources=("strain",))
    assert pred.rms_V is not None and pred.rms_V > 0


def test_compare_noise_reports_both_variants():
    cmp = compare_noise(PARAMS, point="peak_velocity", duration=6.0)
    for key in ("filtered", "unfiltered"):
        assert cmp.predicted[key].rms_V > 0
        assert cmp.simulated_rms_V[key] > 0
        # same order of magnitude: the linear prediction with the simulated estimates
        assert 0.3 < cmp.simulated_rms_V[key] / cmp.predicted[key].rms_V < 3.0
    with pytest.raises(AnalysisInputError, match="sources"):
        predict_noise(PARAMS, sources=("thermal",))
