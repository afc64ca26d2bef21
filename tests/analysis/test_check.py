"""The stability check tells stable gain sets from destabilising ones."""

from __future__ import annotations

import pytest
from pins import TUNING_RUN_CASE, TUNING_RUN_GM_MOVE_DB

from flexdesign.analysis.check import (
    DEFAULT_MIN_GAIN_MARGIN_DB,
    DEFAULT_MIN_PHASE_MARGIN_DEG,
    Tolerances,
    check_stability,
)
from flexdesign.analysis.errors import AnalysisInputError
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
                             min_phase_margin_deg=30.0, min_gain_margin_db=6.0, modes=3)
    assert result.passed, result.summary()
    assert result.failures == ()
    assert "PASSED" in result.summary()
    assert {(v.point, v.loop) for v in result.verdicts} == {
        (p, loop) for p in ("dwell", "peak_velocity") for loop in ("continuous", "sampled")}


def test_destabilising_gain_set_fails_with_a_reason():
    params = PARAMS.with_overrides({"controller": DESTABILISING})  # passes parameter validation
    result = check_stability(params, min_phase_margin_deg=30.0, min_gain_margin_db=6.0, modes=3)
    assert not result.passed
    unstable = [f for f in result.failures if "unstable" in f]
    assert len(unstable) == 2  # both operating points
    assert all("sampled loop" in f and "|z|" in f for f in unstable)
    assert not any(v.stable for v in result.verdicts if v.loop == "sampled")
    assert all(v.stable for v in result.verdicts if v.loop == "continuous")
    assert "FAILED" in result.summary()


@pytest.mark.slow
def test_paper_gains_fail_in_the_sampled_loop_but_pass_in_continuous_time():
    sampled = check_stability(PARAMS, min_phase_margin_deg=30.0, min_gain_margin_db=6.0)
    assert not sampled.passed
    assert any("mode 3 (clamped 115.4 Hz)" in f and "unstable" in f for f in sampled.failures)
    continuous = check_stability(PARAMS, min_phase_margin_deg=30.0, min_gain_margin_db=6.0,
                                 sampled=False)
    assert continuous.passed, continuous.summary()


@pytest.mark.slow
def test_paper_gains_converge_at_six_modes():
    result = check_stability(PARAMS)
    assert result.converged is True and result.modes_used == 6
    assert [row.modes for row in result.convergence] == [3, 4, 5, 6, 7, 8]
    assert "N = 6 assumed modes: converged" in result.summary()
    # the sampled loop is unstable at every N, the continuous one stable at every N
    for row in result.convergence:
        assert all(v.stable == (v.loop == "continuous") for v in row.verdicts)
    # the rule, checked on the table's rows (each the fixed-N check of its N: N = 6 is compared
    # with a fixed-N check below): at N = 6 the figures of N = 7 and 8 are within the tolerances;
    # at N = 5 the continuous delay margin or some other figure is not
    tol = result.tolerances
    fixed = {row.modes: row for row in result.convergence}
    for later in (7, 8):
        for a, b in zip(fixed[6].verdicts, fixed[later].verdicts, strict=True):
            assert abs(b.phase_margin_deg - a.phase_margin_deg) <= tol.phase_margin_deg
            assert abs(b.delay_margin_s - a.delay_margin_s) <= tol.delay_margin_rel * a.delay_margin_s
            assert abs(b.least_damping - a.least_damping) <= tol.least_damping
            if a.gain_margin_db is not None:
                assert abs(b.gain_margin_db - a.gain_margin_db) <= tol.gain_margin_db
    moved = [abs(b.phase_margin_deg - a.phase_margin_deg) > tol.phase_margin_deg
             or abs(b.least_damping - a.least_damping) > tol.least_damping
             for later in (6, 7)
             for a, b in zip(fixed[5].verdicts, fixed[later].verdicts, strict=True)]
    assert any(moved)
    assert result.verdicts == fixed[6].verdicts == check_stability(PARAMS, modes=6).verdicts


@pytest.mark.slow
def test_fixed_n_check_has_no_convergence_study():
    result = check_stability(PARAMS, modes=3)
    assert result.converged is None and result.modes_used == 3
    assert [row.modes for row in result.convergence] == [3]
    assert "fixed; no convergence study" in result.summary()
    # the truncation matters: the sampled gain margin at N = 3 is ~3 dB, at the converged N < 1 dB
    assert result.verdict("dwell", "sampled").gain_margin_db > 2.5
    assert check_stability(PARAMS).verdict("dwell", "sampled").gain_margin_db < 1.0


@pytest.mark.slow
def test_not_converged_by_the_cap_fails_with_its_own_message():
    result = check_stability(PARAMS, max_modes=5)
    assert result.converged is False and not result.passed
    assert result.failures[0].startswith("margins not converged in the number of modes by the cap "
                                         "N = 5")
    assert "delay margin" in result.failures[0]
    assert "NOT converged" in result.summary()


def test_checked_gain_set_passes_converged_at_three_modes():
    result = check_stability(PARAMS.with_overrides({"controller": ROBUST}))
    assert result.passed and result.converged and result.modes_used == 3
    assert [row.modes for row in result.convergence] == [3, 4, 5]
    v = result.verdict("peak_velocity", "sampled")
    assert v.stable and v.gain_margin_db > 10.0 and v.phase_margin_deg > 60.0
    assert v.max_abs_z < 1.0


def test_margin_requirements_are_applied():
    params = PARAMS.with_overrides({"controller": ROBUST})
    strict = check_stability(params, min_phase_margin_deg=80.0, min_gain_margin_db=6.0, modes=3)
    assert not strict.passed
    assert all("phase margin" in f for f in strict.failures)
    # each requirement decides on both sides of the loop's own margin, 1 deg / 1 dB away
    pm = min(v.phase_margin_deg for v in strict.verdicts)
    gm = min(abs(v.gain_margin_db) for v in strict.verdicts if v.gain_margin_db is not None)
    assert check_stability(params, min_phase_margin_deg=pm - 1.0, min_gain_margin_db=6.0,
                           modes=3).passed
    above = check_stability(params, min_phase_margin_deg=pm + 1.0, min_gain_margin_db=6.0, modes=3)
    assert not above.passed and all("phase margin" in f for f in above.failures)
    assert check_stability(params, min_phase_margin_deg=30.0, min_gain_margin_db=gm - 1.0,
                           modes=3).passed
    above = check_stability(params, min_phase_margin_deg=30.0, min_gain_margin_db=gm + 1.0, modes=3)
    assert not above.passed and all("gain margin" in f for f in above.failures)


def test_bad_input():
    with pytest.raises(AnalysisInputError, match="modes: must be an integer >= 1 and <= 12, got"):
        check_stability(PARAMS, modes=0)
    with pytest.raises(AnalysisInputError, match="tolerances.phase_margin_deg"):
        check_stability(PARAMS, tolerances=Tolerances(phase_margin_deg=-1.0))
    with pytest.raises(AnalysisInputError, match="min_phase_margin_deg"):
        check_stability(PARAMS, min_phase_margin_deg=-1.0, min_gain_margin_db=6.0)
    with pytest.raises(AnalysisInputError, match="min_gain_margin_db"):
        check_stability(PARAMS, min_phase_margin_deg=30.0, min_gain_margin_db=float("nan"))
    with pytest.raises(AnalysisInputError, match="delay_samples: must be an integer >= 0, got -1"):
        check_stability(PARAMS, delay_samples=-1)
    with pytest.raises(ParameterError, match="controller.k_m"):
        PARAMS.with_overrides({"controller": {"k_m": -2.0}})
    assert issubclass(AnalysisInputError, ParameterError)


@pytest.mark.slow
def test_a_gain_margin_far_above_the_requirement_converges_relatively():
    # A regression pin (tests/pins.py): a plant of the tuning study's uncertainty under a gain set
    # an earlier tuning run produced, whose continuous gain margin (~71 dB) moves by 0.93 dB
    # between N = 6 and N = 7. With only the absolute 0.5 dB tolerance that loop is "not
    # converged" by N = 8, although no verdict depends on it; 5 % of |GM| accepts it, while a
    # margin near 6 dB still gets 0.5 dB.
    params = PARAMS.with_overrides(TUNING_RUN_CASE)
    absolute_only = check_stability(params, tolerances=Tolerances(gain_margin_rel=0.0))
    assert absolute_only.converged is False
    before, after = TUNING_RUN_GM_MOVE_DB
    assert f"gain margin moved from {before:.2f} to {after:.2f} dB" in absolute_only.failures[0]
    result = check_stability(params)
    assert result.converged is True and result.passed
    assert Tolerances().gain_margin_rel == 0.05 and Tolerances().gain_margin_db == 0.5
