"""Margins against python-control on known systems; poles and modal damping of the paper preset."""

from __future__ import annotations

import math

import control as ct
import numpy as np
import pytest

from analysis.errors import AnalysisInputError
from analysis.margins import analyse_point, loop_margins, root_locus_km, stability
from flexdesign.params import load_params

MARGIN_RTOL = 1e-6
PARAMS = load_params(None)


@pytest.mark.parametrize("dt", [0.0, 0.05])
def test_margins_match_python_control_on_a_known_loop(dt):
    loop = ct.tf([4.0], [1.0, 3.0, 2.0, 0.0])  # 4 / (s (s+1) (s+2)): GM = 20 log10(1.5)
    if dt:
        loop = ct.sample_system(loop, dt, method="zoh")
    gm, pm, _sm, wpc, wgc, _ = ct.stability_margins(loop, method="poly")
    ours = loop_margins(ct.ss(loop))
    assert ours.gain_margin_db == pytest.approx(20 * math.log10(gm), rel=MARGIN_RTOL)
    assert ours.phase_margin_deg == pytest.approx(pm, rel=MARGIN_RTOL)
    assert ours.delay_margin_s == pytest.approx(math.radians(pm) / wgc, rel=MARGIN_RTOL)
    assert ours.phase_crossovers_rad_s[0] == pytest.approx(wpc, rel=MARGIN_RTOL)
    assert ours.gain_crossovers_rad_s[0] == pytest.approx(wgc, rel=MARGIN_RTOL)
    if not dt:
        assert ours.gain_margin_db == pytest.approx(20 * math.log10(1.5), rel=MARGIN_RTOL)
        assert wpc == pytest.approx(math.sqrt(2.0), rel=MARGIN_RTOL)


def test_delay_margin_is_the_delay_that_destabilises():
    loop = ct.ss(ct.tf([4.0], [1.0, 3.0, 2.0, 0.0]))
    dm = loop_margins(loop).delay_margin_s
    for factor, stable in ((0.9, True), (1.1, False)):
        num, den = ct.pade(factor * dm, 12)
        cl = ct.feedback(loop * ct.tf(num, den), 1)
        assert stability(cl.poles()).stable is stable


def test_peak_sensitivity_matches_its_definition():
    loop = ct.ss(ct.tf([4.0], [1.0, 3.0, 2.0, 0.0]))
    w = np.logspace(-2, 2, 20001)
    s = 1 / np.abs(1 + np.asarray(loop.frequency_response(w).complex).ravel())
    assert loop_margins(loop, omega=w).peak_sensitivity == pytest.approx(s.max(), rel=1e-12)


def test_margins_need_siso():
    with pytest.raises(AnalysisInputError, match="SISO"):
        loop_margins(ct.ss(np.zeros((1, 1)), np.ones((1, 2)), np.ones((1, 1)), np.zeros((1, 2))))


def test_paper_preset_continuous_stable_sampled_with_delay_unstable():
    pa = analyse_point(PARAMS, point="dwell")
    cont, samp, free = pa.loop("continuous"), pa.loop("sampled"), pa.loop("sampled_no_delay")
    assert cont.stability.stable
    assert cont.stability.max_real_part == pytest.approx(-PARAMS.controller.Lambda, rel=1e-3)
    assert cont.margins.phase_margin_deg == pytest.approx(79.0, abs=0.5)
    assert cont.margins.gain_margin_db is None  # the collocated loop never crosses -180 deg
    assert free.stability.stable
    assert not samp.stability.stable
    mode3 = samp.modes[2]
    assert mode3.damping < 0 and 110 < mode3.frequency_hz < 130


def test_strain_feedback_damps_the_flexible_modes():
    pa = analyse_point(PARAMS, point="peak_velocity", loops=("continuous", "continuous_no_strain"))
    with_strain, without = pa.loop("continuous").modes, pa.loop("continuous_no_strain").modes
    for mp in without[1:]:  # without the gauge the modes keep about their structural damping
        assert mp.damping == pytest.approx(PARAMS.plant.zeta, abs=0.005)
        assert mp.frequency_hz == pytest.approx(mp.open_loop_frequency_hz, rel=0.01)
    assert with_strain[1].damping > 10 * without[1].damping
    assert with_strain[2].damping > 3 * without[2].damping


def test_root_locus_km_returns_poles_per_value():
    locus = root_locus_km(PARAMS, values=[0.1, 0.87, 5.0])
    assert locus.poles.shape[0] == 3
    assert np.all(locus.poles.real.max(axis=1) < 0)
    with pytest.raises(AnalysisInputError, match="loops"):
        analyse_point(PARAMS, loops=("nonsense",))
