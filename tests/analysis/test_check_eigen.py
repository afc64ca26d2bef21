"""The check's fast path (truncated loops, margins by eigenvalue problems) against the reference
computation (a linearisation per N, margins from frequency sweeps)."""

from __future__ import annotations

import re

import pytest

from flexdesign.analysis import check
from flexdesign.analysis.check import check_stability
from flexdesign.analysis.lag import LAG_RTOL
from flexdesign.params import load_params

PARAMS = load_params(None)
#: Gain sets: the paper's (sampled loop unstable, continuous loop without phase crossover), a robust
#: one, a destabilising one, one whose sampled gain margin is near the 6 dB requirement, and the
#: paper's under the LuGre friction model, and the robust one with a 1 ms drive lag, a 24 V limit and
#: the 1 kHz gauge filter (two more plant states).
ROBUST = PARAMS.with_overrides({"controller": {"k_m": 0.1, "gamma_1": 0.1}})
CASES = {
    "paper": PARAMS,
    "robust": ROBUST,
    "drive": ROBUST.with_overrides({"drive": {"tau_e": 1e-3, "u_max": 24.0},
                                    "sensors": {"gauge_filter_hz": 1000.0}}),
    "destabilising": PARAMS.with_overrides({"controller": {"k_m": 2.0, "gamma_1": 0.1}}),
    "near_6_db": PARAMS.with_overrides({"controller": {"k_m": 0.24, "gamma_1": 0.1}}),
    "lugre": PARAMS.with_overrides({"friction": {"model": "lugre"}}),
    # draw 31 of examples/uncertainty.toml: balancing scales a nearly decoupled state of its
    # sampled loop by 1e-25, which once made C B = 0.1 look like zero next to |B| |C| ~ 1e25 and
    # lost the phase crossover at 118.8 Hz (GM 1.95 dB) at N = 3 .. 6: not converged by the cap,
    # where the reference converges at N = 6
    "draw_31": PARAMS.with_overrides({
        "plant": {"F_C": 6.10925361568682, "F_V": 1.1032384833735878, "F_SC": 0.8720657649988635,
                  "theta_dot_s": 0.0932657080499041, "J_h": 0.28873446668360875,
                  "EI": 6.306871577771297, "zeta": 0.01347065111552479,
                  "zeta_3": 0.08977259165024651},
        "link": {"tip_mass": 1.8533346816937872, "length": 0.3337773020590265},
        "drive": {"tau_e": 1.6044711651571176e-05, "u_max": 15.513956732504662},
        "sensors": {"noise_seed": 871568045}}),
}
#: The stated tolerances of the fast path: 0.01 dB, 0.01 deg; the other figures to the digits
#: the convergence table prints (delay margin 0.01 ms, damping ratio and |z| 1e-4).
TOL = {"gain_margin_db": 0.01, "phase_margin_deg": 0.01, "delay_margin_s": 1e-5,
       "least_damping": 1e-4, "max_abs_z": 1e-4}
KW = dict(min_pm=30.0, min_gm=6.0, delay_samples=1, sampled=True, controller="adaptive")


#: The pole value in a stability failure: a marginal pole (an integrator, the presliding hub) sits
#: at the rounding level (Re s ~ 1e-10 1/s), a value the two computations need not share.
_POLE = re.compile(r"pole (Re\(s\)|\|z\|) = ([-+0-9.e]+)")


def _failures(v) -> tuple[list[str], list[float]]:
    return ([_POLE.sub(r"pole \1 = X", f) for f in v.failures],
            [float(m.group(2)) for f in v.failures for m in _POLE.finditer(f)])


def _same(fast, ref) -> None:
    assert (fast.point, fast.loop, fast.modes) == (ref.point, ref.loop, ref.modes)
    assert fast.stable == ref.stable
    (text_a, poles_a), (text_b, poles_b) = _failures(fast), _failures(ref)
    assert text_a == text_b
    assert poles_a == pytest.approx(poles_b, abs=1e-6)
    for name, tol in TOL.items():
        x, y = getattr(fast, name), getattr(ref, name)
        assert (x is None) == (y is None), name  # a crossover found by one is found by the other
        if x is not None:
            assert x == pytest.approx(y, abs=tol), name
    if not ref.stable:  # the pole named in the failure (an unstable mode is well conditioned)
        assert fast.worst_pole == ref.worst_pole


@pytest.mark.parametrize("name", list(CASES))
@pytest.mark.parametrize("n", [3, 5, 8])
def test_fast_rows_equal_the_reference_rows(name, n):
    params = CASES[name]
    fast = check._eigen_rows(params, 8, **KW)(n)
    ref = check._sweep_rows(params, 8, **KW)(n)
    assert fast.highest_mode_hz == pytest.approx(ref.highest_mode_hz, rel=1e-12)
    for a, b in zip(fast.verdicts, ref.verdicts, strict=True):
        _same(a, b)


@pytest.mark.parametrize("name", ["paper", "drive"])
def test_fast_lag_margins_equal_the_reference(name):
    # the fast path searches the truncated model, the reference a linearisation at N: the same
    # lagged loops, so the same margin to the search's resolution
    kw = dict(KW, lag_margin=True)
    fast = check._eigen_rows(CASES[name], 6, **kw)(4)
    ref = check._sweep_rows(CASES[name], 6, **kw)(4)
    for a, b in zip(fast.verdicts, ref.verdicts, strict=True):
        assert (a.lag_margin_s is None) == (b.lag_margin_s is None)
        assert a.lag_margin_s == pytest.approx(b.lag_margin_s, rel=LAG_RTOL)
        assert (a.lag_margin_s == 0.0) == bool(a.failures)
    assert all(v.lag_margin_s > 0 for v in fast.verdicts if v.loop == "continuous")


def test_the_cases_cover_what_they_claim():
    rows = {name: check._eigen_rows(p, 8, **KW)(3) for name, p in CASES.items()}
    verdict = {name: {(v.point, v.loop): v for v in row.verdicts} for name, row in rows.items()}
    assert not verdict["paper"][("dwell", "sampled")].stable
    assert verdict["paper"][("dwell", "continuous")].gain_margin_db is None
    assert not verdict["destabilising"][("peak_velocity", "sampled")].stable
    assert all(not v.failures for v in rows["robust"].verdicts)
    near = verdict["near_6_db"][("dwell", "sampled")].gain_margin_db
    assert 6.0 < near < 6.2


def test_a_badly_balanced_loop_keeps_its_phase_crossover():
    fast = check._eigen_rows(CASES["draw_31"], 8, **KW)(3)
    sampled = {v.point: v for v in fast.verdicts if v.loop == "sampled"}
    assert sampled["dwell"].gain_margin_db == pytest.approx(1.952, abs=1e-3)
    result = check_stability(CASES["draw_31"], lag_margin=False)
    assert result.converged and result.modes_used == 6


@pytest.mark.slow
@pytest.mark.parametrize("name", ["paper", "robust", "near_6_db"])
def test_the_converged_check_equals_the_reference(name, monkeypatch):
    params = CASES[name]
    fast = check_stability(params)
    monkeypatch.setattr(check, "_ROWS", check._sweep_rows)
    ref = check_stability(params)
    assert (fast.passed, fast.converged, fast.modes_used) == (ref.passed, ref.converged, ref.modes_used)
    assert [r.modes for r in fast.convergence] == [r.modes for r in ref.convergence]
    assert fast.failures == ref.failures
    for row_a, row_b in zip(fast.convergence, ref.convergence, strict=True):
        for a, b in zip(row_a.verdicts, row_b.verdicts, strict=True):
            _same(a, b)
    # every figure of the convergence table as printed
    assert fast.convergence_table() == ref.convergence_table()


def test_a_point_takes_an_earlier_points_analysis_only_when_its_loops_are_the_same(monkeypatch):
    """Rows of one N of the robust gain set (tests/analysis/test_check_lazy.py counts a whole
    check of the paper's gains, against LuGre friction): with the preset's Stribeck velocity the
    friction slope at the peak velocity (1.47 rad/s) is the dwell's, so the two points share one
    analysis per loop; with a Stribeck velocity of 1 rad/s it is
    F_V - 2 F_SC v / v_s^2 exp(-(v / v_s)^2) there, the points differ, and each has its own
    analysis: the reference computation's figures at its own point."""
    calls = []
    eigen = check.eigen_margins

    def counted(*a, **k):
        calls.append(1)
        return eigen(*a, **k)

    monkeypatch.setattr(check, "eigen_margins", counted)
    figures = ("stable", *TOL)

    def by_point(row):
        return {(v.point, v.loop): v for v in row.verdicts}

    shared = by_point(check._eigen_rows(ROBUST, 4, **KW)(4))
    loops = {loop for _, loop in shared}
    assert len(calls) == len(loops) and len(shared) == 2 * len(loops)
    for loop in loops:
        a, b = shared["dwell", loop], shared["peak_velocity", loop]
        assert [getattr(a, f) for f in figures] == [getattr(b, f) for f in figures]
    calls.clear()
    stribeck = ROBUST.with_overrides({"plant": {"theta_dot_s": 1.0}})
    own = by_point(check._eigen_rows(stribeck, 4, **KW)(4))
    n_own = len(calls)
    ref = by_point(check._sweep_rows(stribeck, 4, **KW)(4))
    for key, v in own.items():
        _same(v, ref[key])
    assert n_own == 2 * len(loops)
    assert any(abs(own["dwell", loop].phase_margin_deg - own["peak_velocity", loop].phase_margin_deg)
               > 10 * TOL["phase_margin_deg"] for loop in loops)
