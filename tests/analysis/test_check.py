"""The stability check tells stable gain sets from destabilising ones."""

from __future__ import annotations

import pytest

from analysis.check import DEFAULT_MIN_GAIN_MARGIN_DB, DEFAULT_MIN_PHASE_MARGIN_DEG, check_stability
from analysis.errors import AnalysisInputError
from flexdesign.errors import ParameterError
from flexdesign.params import load_params

PARAMS = load_params(None)
#: A gain set with good margins everywhere (smaller strain gain, wider boundary layer of u_r).
ROBUST = {"k_m": 0.1, "gamma_1": 0.1}
#: The same with a strain gain 20x larger: valid, but it destabilises the sampled loop.
DESTABILISING = {"k_m": 2.0, "gamma_1": 0.1}


def test_defaults():
    assert DEFAULT_MIN_PHASE_MARGIN_DEG == 30.0
    assert DEFAULT_MIN_GAIN_MARGIN_DB == 6.0


def test_robust_gain_set_passes():
    result = check_stability(PARAMS.with_overrides({"controller": ROBUST}),
                             min_phase_margin_deg=30.0, min_gain_margin_db=6.0)
    assert result.passed, result.summary()
    assert result.failures == ()
    assert "PASSED" in result.summary()
    assert {(v.point, v.loop) for v in result.verdicts} == {
        (p, loop) for p in ("dwell", "peak_velocity") for loop in ("continuous", "sampled")}


def test_destabilising_gain_set_fails_with_a_reason():
    params = PARAMS.with_overrides({"controller": DESTABILISING})  # passes parameter validation
    result = check_stability(params, min_phase_margin_deg=30.0, min_gain_margin_db=6.0)
    assert not result.passed
    unstable = [f for f in result.failures if "unstable" in f]
    assert len(unstable) == 2  # both operating points
    assert all("sampled loop" in f and "|z|" in f for f in unstable)
    assert not any(v.stable for v in result.verdicts if v.loop == "sampled")
    assert all(v.stable for v in result.verdicts if v.loop == "continuous")
    assert "FAILED" in result.summary()


def test_paper_gains_fail_in_the_sampled_loop_but_pass_in_continuous_time():
    sampled = check_stability(PARAMS, min_phase_margin_deg=30.0, min_gain_margin_db=6.0)
    assert not sampled.passed
    assert any("mode 3" in f for f in sampled.failures)
    continuous = check_stability(PARAMS, min_phase_margin_deg=30.0, min_gain_margin_db=6.0,
                                 sampled=False)
    assert continuous.passed, continuous.summary()


def test_margin_requirements_are_applied():
    params = PARAMS.with_overrides({"controller": ROBUST})
    strict = check_stability(params, min_phase_margin_deg=80.0, min_gain_margin_db=6.0)
    assert not strict.passed
    assert all("phase margin" in f for f in strict.failures)


def test_bad_input():
    with pytest.raises(AnalysisInputError, match="min_phase_margin_deg"):
        check_stability(PARAMS, min_phase_margin_deg=-1.0, min_gain_margin_db=6.0)
    with pytest.raises(AnalysisInputError, match="min_gain_margin_db"):
        check_stability(PARAMS, min_phase_margin_deg=30.0, min_gain_margin_db=float("nan"))
    with pytest.raises(ParameterError, match="controller.k_m"):
        PARAMS.with_overrides({"controller": {"k_m": -2.0}})
    assert issubclass(AnalysisInputError, ParameterError)
