"""The modes read from a log of the toolkit's own arm are the sliding model's
(``benchmarks/frf.py`` makes the log: open loop, the plant's CasADi step, quantised encoder, noisy
gauge; 60 s at 1 kHz, a 3 V RMS multisine on an 8 V square wave that keeps the hub sliding)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from flexdesign.analysis.frf import arm_frf, modal_estimates, model_frf, model_modes
from flexdesign.params import load_preset

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
import frf as bench  # noqa: E402


@pytest.fixture(scope="module")
def rig():
    params = load_preset()
    t = np.arange(60_000) / params.sensors.sample_rate
    u = bench.excitation(t, square_v=8.0, square_period=20.0, rms_v=3.0, band=(0.5, 80.0),
                         seed=0)
    log = bench.open_loop_log(params, u, seed=0)
    return params, t, u, log


def test_modes_from_the_log_are_the_sliding_models(rig):
    params, t, u, log = rig
    assert np.mean(log["theta_dot_true"] > 0.1) > 0.45  # the hub slides both ways, most of the
    assert np.mean(log["theta_dot_true"] < -0.1) > 0.45  # time out of the Stribeck region
    est = arm_frf(t, u, theta=log["theta"], w0pp=log["w0pp"])
    found = modal_estimates(est["w0pp"], bands=[(2.0, 6.0), (30.0, 45.0)])
    truth = model_modes(params)
    # 10 seeds of benchmarks/frf.py: f_1 within 1.0 %, zeta_1 20 %, f_2 0.05 %, zeta_2 8 %
    assert found[0].frequency_hz == pytest.approx(truth[0].frequency_hz, rel=0.015)
    assert found[0].damping == pytest.approx(truth[0].damping, rel=0.35)
    assert found[1].frequency_hz == pytest.approx(truth[1].frequency_hz, rel=0.003)
    assert found[1].damping == pytest.approx(truth[1].damping, rel=0.25)
    # the peaks are the sliding (free-hub) modes, not the clamped-hub 2.5 Hz
    assert abs(found[0].frequency_hz - params.link.f_1) > 0.5


def test_measured_responses_follow_the_sampled_model_where_coherent(rig):
    params, t, u, log = rig
    est = arm_frf(t, u, theta=log["theta"], w0pp=log["w0pp"])
    for name, e in est.items():
        sel = (e.f > 3) & (e.f < 60) & (e.coherence > 0.9)
        model = model_frf(params, e.f[sel], output=name, sample_time=1 / params.sensors.sample_rate)
        rel = np.abs(e.H[sel] / model - 1)
        assert np.median(rel) < 0.1, name
