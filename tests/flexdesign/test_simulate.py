"""Closed-loop simulation: bounded estimates, cross-checks between modes, divergence errors."""

import numpy as np
import pytest

from flexdesign.errors import ParameterError, SimulationDiverged
from flexdesign.experiment import controller_metrics, high_frequency_rms
from flexdesign.params import load_preset
from flexdesign.simulate import simulate
from flexdesign.trajectory import reference, segments


@pytest.fixture(scope="module")
def paper_run():
    params = load_preset()
    return params, simulate(params, controller="adaptive", duration=30.0)


def lyapunov_bounds(params) -> dict[str, float]:
    """Largest |p_hat - p| the Lyapunov function allows, by hand: V = 1/2 J s^2 + 1/2 p_tilde^T
    Gamma^-1 p_tilde + (elastic and filter terms >= 0) does not increase (ideal continuous loop),
    and at t = 0 the arm is at rest on the trajectory (s = 0) with zero estimates (p_tilde = -p), so
    p_tilde_i^2 / Gamma_i <= 2 V(0) = sum_j p_j^2 / Gamma_j."""
    gamma, plant = params.controller.Gamma, params.plant
    names = ("J_h", "EI", "F_C", "F_SC", "F_V")
    two_v0 = sum(getattr(plant, n) ** 2 / getattr(gamma, n) for n in names)
    return {n: float(np.sqrt(getattr(gamma, n) * two_v0)) for n in names}


def test_estimates_stay_within_the_lyapunov_bound_over_the_30_s_run(paper_run):
    params, run = paper_run
    bounds = lyapunov_bounds(params)
    assert bounds["J_h"] == pytest.approx(0.391, abs=1e-3)  # sqrt(6.38e-3 * 23.99)
    for name, bound in bounds.items():
        est = run[f"{name}_hat"]
        assert np.all(np.isfinite(est))
        assert np.max(np.abs(est - getattr(params.plant, name))) < bound, name
    assert np.max(np.abs(run["e"])) < 1.0
    assert run.t.size == 30000
    np.testing.assert_allclose(run.t[1] - run.t[0], 1e-3)


def test_friction_estimates_settle_while_j_h_ei_and_f_sc_drift_slowly(paper_run):
    """F_C_hat and F_V_hat stop growing after the first 20 s; J_h_hat, EI_hat and F_SC_hat keep
    drifting (about linearly, with ideal sensors too: no persistent excitation), slowly."""
    params, run = paper_run
    for name in ("F_C", "F_V"):
        est = np.abs(run[f"{name}_hat"])
        assert np.max(est[20000:]) <= 1.05 * np.max(est[:20000]), name
    for name, rate in (("J_h", 0.03), ("EI", 0.5), ("F_SC", 0.01)):   # per 10 s, in its unit
        peaks = [np.max(np.abs(run[f"{name}_hat"][a:a + 10000])) for a in (0, 10000, 20000)]
        growth = np.diff(peaks)
        assert np.all(growth > 0) and np.all(growth < rate), (name, peaks)


def test_friction_estimate_moves_toward_the_true_coulomb_level(paper_run):
    params, run = paper_run
    f_c = params.plant.F_C
    assert abs(run["F_C_hat"][-1] - f_c) < 0.15 * f_c        # ends ~10 % above F_C
    assert abs(np.mean(run["F_C_hat"][20000:]) - f_c) < 0.15 * f_c
    assert run["F_C_hat"][-1] > f_c                           # from above (see README)


def test_same_seed_same_noise_same_result():
    params = load_preset()
    a = simulate(params, duration=1.0)
    b = simulate(params, duration=1.0)
    np.testing.assert_array_equal(a["u"], b["u"])
    c = simulate(params.with_overrides({"sensors": {"noise_seed": 7}}), duration=1.0)
    assert not np.array_equal(a["u"], c["u"])


def test_sampled_ideal_loop_approaches_continuous_loop_at_high_rate():
    params = load_preset().with_overrides({"sensors": {"sample_rate": 20000.0}})
    cont = simulate(params, duration=1.0, mode="continuous")
    fast = simulate(params, duration=1.0, ideal=True)
    # continuous output every 1/20 kHz as well; compare theta on the common grid
    np.testing.assert_allclose(fast["theta"][::20], cont["theta"][:-1][::20], atol=2e-3)


def test_divergence_names_time_and_signal():
    params = load_preset()
    pattern = r"diverged at t = [0-9.]+ s: (theta|theta_dot|u|s|w0pp)"
    with pytest.raises(SimulationDiverged, match=pattern) as info:
        simulate(params, duration=2.0, ideal=True, overrides={"k_D": 1e5})
    assert info.value.time < 2.0
    assert info.value.signal in ("theta", "theta_dot", "u", "s", "w0pp")


def test_bad_simulation_options():
    params = load_preset()
    with pytest.raises(ParameterError, match="duration: must be > 0, got -1"):
        simulate(params, duration=-1)
    with pytest.raises(ParameterError, match=r"duration: must be at least one sampling period"):
        simulate(params, duration=0.0004)
    with pytest.raises(ParameterError, match="mode: must be one of sampled, continuous, got 'fast'"):
        simulate(params, duration=1, mode="fast")
    with pytest.raises(ParameterError, match="controller: 'pid' is not one of"):
        simulate(params, controller="pid", duration=1)
    with pytest.raises(ParameterError, match="overrides.k_m: .* outside the admissible range"):
        simulate(params, duration=1, overrides={"k_m": -1.0})
    with pytest.raises(ParameterError, match="overrides: unknown name 'km' \\(did you mean 'k_m'\\?\\)"):
        simulate(params, duration=1, overrides={"km": 1.0})


def test_trajectory_derivatives_are_consistent():
    traj = load_preset().trajectory
    t = np.linspace(0, 12, 120001)
    th, thd, thdd = reference(traj, t)
    dt = t[1] - t[0]
    np.testing.assert_allclose(np.gradient(th, dt)[1:-1], thd[1:-1], atol=2e-3)
    np.testing.assert_allclose(np.gradient(thd, dt)[1:-1], thdd[1:-1], atol=3e-2)
    assert th.max() == pytest.approx(traj.R)
    seg = segments(traj, 12.0)
    assert len(seg.moves) == 4 and len(seg.dwells) == 4
    assert seg.dwells[0] == (2.0, 3.0)


def test_high_frequency_rms_of_known_signals():
    fs = 1000.0
    t = np.arange(10000) / fs
    x = 2.0 * np.sin(2 * np.pi * 5 * t) + 0.5 * np.sin(2 * np.pi * 200 * t)
    assert high_frequency_rms(x, sample_rate=fs, cutoff_hz=50.0) == pytest.approx(0.5 / np.sqrt(2), rel=1e-6)


def test_metrics_for_a_short_run():
    params = load_preset()
    run = simulate(params, controller="no_friction_compensation", duration=6.0)
    m = controller_metrics(run, params)
    assert len(m["dwell_error_max_rad"]) == 2 and len(m["move_error_max_rad"]) == 2
    assert m["final_estimates"]["F_C"] is None and m["final_estimates"]["J_h"] is not None
    assert m["control_hf_rms_V"] < m["control_rms_V"]


def test_one_sample_computation_delay_destabilises_the_paper_gains():
    """The nonlinear loop agrees with the linear analysis: with the paper's gains the 1 kHz loop is
    stable without computation delay and unstable with one sample of delay (link mode 3)."""
    params = load_preset()
    simulate(params, duration=3.0, ideal=True)  # no delay: runs through
    delayed = params.with_overrides({"sensors": {"computation_delay": 1}})
    with pytest.raises(SimulationDiverged):
        simulate(delayed, duration=3.0, ideal=True)
    # a gain set that the linear check passes with the delay also runs through in the nonlinear loop
    calm = delayed.with_overrides({"controller": {"k_m": 0.1, "gamma_1": 0.1}})
    run = simulate(calm, duration=3.0, ideal=True)
    assert np.max(np.abs(run["u"])) < 100.0
