"""The dwells of a run: when the hub sticks, the mode the tip rings at, the clamped-hub mode."""

import math

import numpy as np
import pytest

from flexdesign.dwells import clamped_hub_mode, dwell_report, dwells_summary, nominal_dwells
from flexdesign.errors import ParameterError
from flexdesign.params import load_preset
from flexdesign.simulate import SimulationResult

PARAMS = load_preset()


def _run(t, theta_dot, w_tip) -> SimulationResult:
    return SimulationResult(t=t, signals={"theta_dot": theta_dot, "w_tip": w_tip},
                            controller="synthetic", mode="sampled", wall_time_s=0.0,
                            compile_time_s=0.0)


def _ringing(t, start, f=3.0, zeta=0.02, phase=0.0):
    tau = np.maximum(t - start, 0.0)
    omega = 2 * math.pi * f
    return np.exp(-zeta * omega * tau) * np.cos(omega * math.sqrt(1 - zeta**2) * tau + phase) * 1e-3


def test_stick_times_and_the_ringing_of_a_made_up_run():
    """Dwells [2, 3), [5, 6), [8, 9) of the preset's trajectory: the hub stuck from the first
    dwell's start, sliding 0.4 s into the second, sliding at the third's end."""
    t = np.arange(0.0, 9.0, 1e-3)
    v = np.full(t.size, 0.5)                                  # the moves
    v[(t >= 2.0) & (t < 3.0)] = 0.0
    v[(t >= 5.0) & (t < 6.0)] = np.where(t[(t >= 5.0) & (t < 6.0)] < 5.4, 0.01, 2e-4)
    v[(t >= 8.0) & (t < 9.0)] = 0.02
    w = np.zeros(t.size)
    for k, start in enumerate((2.0, 5.0, 8.0)):
        sl = (t >= start) & (t < start + 1.0)
        w[sl] = _ringing(t[sl], start, phase=k) * (k + 1)
    report = dwell_report(_run(t, v, w), PARAMS)
    d = report.dwells
    assert [(x.start_s, x.end_s) for x in d] == [(2.0, 3.0), (5.0, 6.0), (8.0, 9.0)]
    assert [x.sticks for x in d] == [True, True, False] and report.stuck == 2
    assert d[0].stuck_from_s == 0.0
    assert d[1].stuck_from_s == pytest.approx(0.4, abs=1e-9)  # the first sample back in the band
    assert d[2].stuck_from_s is None
    for x in d:  # every window holds the same damped mode, from its own start
        assert x.ringing.frequency_hz == pytest.approx(3.0, rel=1e-8)
        assert x.ringing.damping == pytest.approx(0.02, abs=1e-8)
    assert report.ringing.records == 3 and report.ringing.frequency_hz == pytest.approx(3.0, rel=1e-8)
    # the windows: from 0.2 s after the move, or from the stick if later -- the amplitude at each
    # window's start says where it began
    decay = [math.exp(-0.02 * 2 * math.pi * 3.0 * s) for s in (0.2, 0.4, 0.2)]
    amps = [x.ringing.amplitudes[0] / 1e-3 / (k + 1) for k, x in enumerate(d)]
    np.testing.assert_allclose(amps, decay, rtol=0.05)  # |cos| at the start differs from 1
    doc = report.as_dict()
    assert doc["dwells_stuck"] == 2 and doc["dwells"][2]["stuck_from_s"] is None
    text = report.summary()
    assert "sticks (|theta_dot| < 0.001 rad/s) in 2 of 3" in text and " NO " in text


def test_a_tip_that_does_not_ring_as_one_mode_has_no_fit():
    t = np.arange(0.0, 6.0, 1e-3)
    w = np.random.default_rng(1).normal(0.0, 1e-4, t.size)
    report = dwell_report(_run(t, np.zeros(t.size), w), PARAMS)
    assert [x.ringing for x in report.dwells] == [None, None] and report.ringing is None
    with pytest.raises(ParameterError, match="duration: the run of 1.5 s holds no dwell"):
        dwell_report(_run(t[:1501], np.zeros(1501), w[:1501]), PARAMS)


def test_the_clamped_hub_mode_is_the_first_with_its_damping():
    mode = clamped_hub_mode(PARAMS)  # the link is calibrated to the reported f_1 = 2.5 Hz
    assert mode.mode == 1 and mode.tip_share > 0.99
    assert mode.frequency_hz == pytest.approx(PARAMS.link.f_1, rel=1e-9)
    assert mode.damping == PARAMS.plant.zeta == 0.01
    assert clamped_hub_mode(PARAMS.with_overrides({"plant": {"zeta_1": 0.03}})).damping == 0.03


@pytest.fixture(scope="module")
def nominal():
    return nominal_dwells(PARAMS)


def test_the_paper_run_sticks_in_every_dwell_and_rings_at_the_clamped_hub_mode(nominal):
    """The issue's finding: every dwell of the paper's 30 s run sticks (the paper's law), and the
    tip then rings at the clamped-hub mode, 2.500 Hz and zeta = 0.0100."""
    assert len(nominal.dwells) == 10 and nominal.stuck == 10
    assert all(d.stuck_from_s == 0.0 for d in nominal.dwells)
    for fit in [nominal.ringing, *(d.ringing for d in nominal.dwells)]:
        assert fit.frequency_hz == pytest.approx(2.5, abs=1e-4)
        assert fit.damping == pytest.approx(0.01, abs=1e-4)
    assert nominal.ringing.residual_ratio < 1e-3
    assert nominal.clamped.frequency_hz == pytest.approx(2.5, rel=1e-9)


def test_the_summary_says_when_the_run_diverges():
    wild = PARAMS.with_overrides({"controller": {"k": 1e6}})
    text = dwells_summary(wild, duration=2.5)
    assert text.startswith("dwells of the nominal run: none, the run diverged")
