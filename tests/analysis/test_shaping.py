"""Shaper design from the loop and the shapers' sensitivity to a frequency error."""

import math

import numpy as np
import pytest

from flexdesign.analysis.shaping import residual_mode, resolve_shaper, shaper_designs, shaper_mode
from flexdesign.errors import ParameterError
from flexdesign.params import load_params
from flexdesign.plots import shaper_sensitivity_plot
from flexdesign.shaping import sensitivity

CHECKED = load_params("examples/checked_gains.toml")


def test_sensitivity_curves_have_their_defining_shapes():
    ratios = np.linspace(0.7, 1.3, 61)
    data = sensitivity(("zv", "zvd", "ei"), 0.02, ratios)
    r = data["residual"]
    at = {k: float(np.interp(1.0, ratios, v)) for k, v in r.items()}
    assert at["zv"] < 1e-12 and at["zvd"] < 1e-12
    assert at["ei"] == pytest.approx(0.05, abs=1e-9)
    # ZVD and EI are flatter than ZV: at a 20 % frequency error ZV leaves most
    for err in (0.8, 1.2):
        v = {k: float(np.interp(err, ratios, x)) for k, x in r.items()}
        assert v["zvd"] < v["zv"] and v["ei"] < v["zv"]
    # EI keeps the vibration at or below 5 % over a wider band than ZV does
    band = {k: np.ptp(ratios[x <= 0.05 + 1e-12]) for k, x in r.items()}
    assert band["ei"] > band["zvd"] > band["zv"]
    ax = shaper_sensitivity_plot(data)
    assert len(ax.lines) == 4  # three shapers and the 5 % line


def test_the_shaper_mode_is_the_first_modes_closed_loop_pole():
    mode = shaper_mode(CHECKED)
    assert mode.mode == 1 and mode.tip_shares[0] > 0.99
    assert 2.0 < mode.frequency_hz < 3.0 and 0.0 < mode.damping < 0.3


def test_resolve_fills_only_what_is_unset():
    p = CHECKED.with_overrides({"trajectory": {"shaper": "zv", "shaper_damping": 0.2}})
    resolved, info = resolve_shaper(p)
    assert resolved.trajectory.shaper_damping == 0.2
    assert resolved.trajectory.shaper_frequency_hz == pytest.approx(shaper_mode(p).frequency_hz)
    assert info["kind"] == "zv" and info["source"].startswith("least-damped")
    assert len(info["amplitudes"]) == 2 and math.isclose(sum(info["amplitudes"]), 1.0)
    same, info = resolve_shaper(resolved)
    assert same is resolved and info["source"] == "configured"


def test_the_residual_mode_is_the_clamped_hub_mode_the_tip_rings_at():
    """In every dwell of the nominal run the hub sticks, and the tip rings at the clamped-hub
    mode (2.500 Hz, zeta 0.0100): the residual design's mode, not the loop's pole."""
    p = CHECKED.with_overrides({"trajectory": {"shaper": "zv", "shaper_mode": "residual"}})
    mode = residual_mode(p)
    assert mode.frequency_hz == pytest.approx(2.5, abs=1e-4)
    assert mode.damping == pytest.approx(0.01, abs=1e-4)
    assert mode.dwells == mode.stuck == 10 and mode.unexplained < 1e-3
    resolved, info = resolve_shaper(p)
    assert resolved.trajectory.shaper_frequency_hz == mode.frequency_hz
    assert info["source"].startswith("tip's ringing in the dwells of the nominal run (2.500 Hz")
    # the loop's pole is another mode (the sliding loop's, 2.40 Hz, damping 0.10)
    loop = shaper_mode(p)
    assert abs(loop.frequency_hz - 2.5) > 0.05 and loop.damping > 5 * mode.damping


def test_both_designs_and_what_is_missing():
    """pd_strain's loop pole is damped 0.51: no EI shaper exists for it, the residual one does."""
    p = CHECKED.with_overrides({"controller": {"law": "pd_strain"}, "trajectory": {"shaper": "ei"}})
    designs = shaper_designs(p)
    assert designs["loop"][0] is None and "no EI shaper for damping 0.51" in designs["loop"][1]["error"]
    resolved, info = designs["residual"]
    assert resolved.trajectory.shaper_frequency_hz == pytest.approx(2.5, abs=1e-4)
    assert info["kind"] == "ei" and len(info["amplitudes"]) == 3
    assert shaper_designs(p.with_overrides({"trajectory": {"shaper": "none"}})) == {}


def test_an_unknown_design_mode_is_refused():
    with pytest.raises(ParameterError, match="trajectory.shaper_mode: must be one of loop, "
                                             "residual, got 'pole'"):
        CHECKED.with_overrides({"trajectory": {"shaper_mode": "pole"}})
