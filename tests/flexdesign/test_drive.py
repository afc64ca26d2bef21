"""The drive (lag, voltage limit, anti-windup) and the strain gauge's hardware (analogue low-pass,
A/D): defaults, exact integration, the linear models, errors."""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import casadi as ca
import control as ct
import numpy as np
import pytest

from flexdesign.analysis.linearize import linearise
from flexdesign.closedloop import controller_system, design_context, sampled_loop, structure_key
from flexdesign.controllers import INPUTS, Inputs, get_law
from flexdesign.controllers.base import parameter_symbols
from flexdesign.controllers.loader import law_config
from flexdesign.controllers.lqg import lqg_design
from flexdesign.errors import ParameterError, RenamedKeyWarning
from flexdesign.experiment import controller_metrics
from flexdesign.params import key_info, load_params, load_preset
from flexdesign.plant import build_plant
from flexdesign.sensors import measure, sensor_parameter_variables
from flexdesign.simulate import simulate
from flexdesign.uncertainty import parse_uncertainty

PRESET = load_preset()
HERE = Path(__file__).resolve().parent
NO_ANTI_WINDUP = f"{HERE / 'laws_no_antiwindup.py'}:AdaptiveNoAntiWindup"


def test_the_default_drive_and_gauge_are_ideal_and_add_nothing_to_the_model():
    assert PRESET.drive.tau_e == 0.0 and math.isinf(PRESET.drive.u_max) and PRESET.drive.ideal
    assert PRESET.sensors.gauge_filter_hz == 0.0 and PRESET.sensors.gauge_adc_bits == 0
    plant = build_plant(PRESET)
    assert (plant.saturated, plant.drive_lag, plant.gauge_filter) == (False, False, False)
    names = [v.name for v in plant.state_variables()]
    assert "x_u_drive" not in names and "x_w0pp_gauge" not in names
    assert not {"tau_e", "u_max", "gauge_filter_hz"} & {n for n, _ in plant.nominal}
    assert not {"gauge_adc_step", "gauge_adc_range"} & {
        v.name for v in sensor_parameter_variables(PRESET)}
    hw = PRESET.with_overrides({"drive": {"tau_e": 1e-3, "u_max": 12.0},
                                "sensors": {"gauge_filter_hz": 1000.0, "gauge_adc_bits": 12}})
    key, hw_key = structure_key(PRESET), structure_key(hw)
    assert key != hw_key and len(key) == len(hw_key)
    hw_plant = build_plant(hw)
    assert [v.name for v in hw_plant.state_variables()][-2:] == ["x_u_drive", "x_w0pp_gauge"]
    # the drive's values are symbols: another lag, the same compiled loop
    assert structure_key(hw.with_overrides({"drive": {"tau_e": 2e-4, "u_max": 20.0}})) == hw_key


def test_the_old_key_plant_u_max_is_read_as_drive_u_max_with_a_warning(tmp_path):
    cfg = tmp_path / "old.toml"
    cfg.write_text("[plant]\nu_max = 12.0\n")
    with pytest.warns(RenamedKeyWarning, match="plant.u_max: renamed drive.u_max"):
        params = load_params(cfg)
    assert params.drive.u_max == 12.0 and build_plant(params).saturated
    with pytest.warns(RenamedKeyWarning):
        assert key_info(PRESET, "plant.u_max").unit == "V"
    with pytest.warns(RenamedKeyWarning):
        spec = parse_uncertainty({"runs": 2, "plant": {"u_max": {
            "distribution": "uniform", "low": 12.0, "high": 24.0}}}, PRESET)
    assert [d.key for d in spec.distributions] == ["drive.u_max"]
    assert spec.sample(0)["drive.u_max"] >= 12.0
    both = tmp_path / "both.toml"
    both.write_text("[plant]\nu_max = 12.0\n[drive]\nu_max = 24.0\n")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RenamedKeyWarning)
        with pytest.raises(ParameterError, match=r"plant.u_max, drive.u_max: both given"):
            load_params(both)


@pytest.mark.parametrize(("overrides", "message"), [
    ({"drive": {"tau_e": -1e-3}}, r"drive.tau_e: must be >= 0"),
    ({"drive": {"u_max": 0.0}}, r"drive.u_max: must be > 0 \(inf allowed\)"),
    ({"drive": {"L": 1e-3}}, r"drive.L: unknown key"),
    ({"sensors": {"gauge_filter_hz": -1.0}}, r"sensors.gauge_filter_hz: must be >= 0"),
    ({"sensors": {"gauge_adc_bits": 1.5}}, r"sensors.gauge_adc_bits: must be an integer >= 0"),
    ({"sensors": {"gauge_adc_range": 0.0}}, r"sensors.gauge_adc_range: must be > 0"),
])
def test_bad_drive_and_gauge_values_name_the_key(overrides, message):
    with pytest.raises(ParameterError, match=message):
        PRESET.with_overrides(overrides)


def test_the_drive_lag_is_integrated_exactly_over_a_sub_step():
    """With the command held, v(t) = c + (v0 - c) exp(-t / tau_e), c the command after the limit;
    the sub-step is exact for any tau_e (no stiffness: 10 microseconds over 0.5 ms)."""
    for tau in (1e-3, 1e-5):
        params = PRESET.with_overrides({"drive": {"tau_e": tau, "u_max": 12.0}})
        loop = sampled_loop(params)
        plant = loop.plant
        xp = np.array([v.value for v in loop.states[:loop.n_plant]])
        xp[plant.drive_index] = 3.0
        dt = loop.period / loop.substeps
        nxt = np.asarray(loop.parts.substep(xp, 20.0, 0.0, loop.p0, dt)).ravel()
        assert nxt[plant.drive_index] == pytest.approx(12.0 + (3.0 - 12.0) * math.exp(-dt / tau),
                                                       rel=1e-14)
        assert np.all(np.isfinite(nxt))
        # the continuous-time model (Model Exchange FMUs, the linearisation) has the lag's ODE
        rate = np.asarray(loop.parts.ode(xp, 20.0, 0.0, loop.p0)).ravel()
        assert rate[plant.drive_index] == pytest.approx((12.0 - 3.0) / tau)


def test_the_drive_lag_and_the_gauge_filter_are_in_the_linear_plant():
    tau, f_g = 1e-3, 1000.0
    base = linearise(PRESET, point="dwell", modes=3)
    hw = linearise(PRESET.with_overrides({"drive": {"tau_e": tau},
                                          "sensors": {"gauge_filter_hz": f_g}}),
                   point="dwell", modes=3)
    poles = np.linalg.eigvals(np.asarray(hw.plant.A))
    assert np.min(np.abs(poles + 1 / tau)) < 1e-9 / tau
    assert np.min(np.abs(poles + 2 * math.pi * f_g)) < 1e-9 * f_g
    w = np.array([2.0, 30.0, 300.0, 3000.0])
    out = list(base.plant.output_labels)

    def response(model, name):
        p = model.plant
        i = out.index(name)
        return np.asarray(ct.ss(p.A, p.B[:, [0]], p.C[[i], :], p.D[[i], [0]])(1j * w)).ravel()

    lag = 1 / (1 + 1j * w * tau)
    np.testing.assert_allclose(response(hw, "theta"), response(base, "theta") * lag, rtol=1e-8)
    np.testing.assert_allclose(response(hw, "w0pp"), response(base, "w0pp") * lag
                               / (1 + 1j * w / (2 * math.pi * f_g)), rtol=1e-8)


def test_the_gauge_filter_needs_no_more_sub_steps():
    """A 1 kHz filter (6283 1/s) would make RK4 unstable at the loop's 0.5 ms sub-steps; it is
    integrated exactly for a curvature linear over the sub-step, so 2 sub-steps follow 200."""
    params = PRESET.with_overrides({"sensors": {"gauge_filter_hz": 1000.0}})
    u = 1.3 * (PRESET.plant.F_C + PRESET.plant.F_SC)   # the hub slides, the link vibrates

    def gauge_after(substeps: int, duration: float = 0.3) -> np.ndarray:
        loop = sampled_loop(params, substeps=substeps)
        x = ca.SX.sym("x", loop.n_plant)
        y = x
        for _ in range(substeps):
            y = loop.parts.substep(y, u, 0.0, loop.p0, loop.period / substeps)
        body = ca.Function("period", [x], [y, loop.parts.measure(x, loop.p0)[2]])
        x0 = np.array([v.value for v in loop.states[:loop.n_plant]])
        _, ys = body.mapaccum("acc", int(round(duration / loop.period)))(x0)
        return np.asarray(ys).ravel()

    coarse, fine = gauge_after(2), gauge_after(200)
    assert np.abs(fine).max() > 1e-3
    assert np.abs(coarse - fine).max() < 2e-3 * np.abs(fine).max()


def test_the_gauge_adc_quantises_and_clips_the_reading():
    par = {"encoder_resolution": 1e-4, "velocity_cutoff": 0.0, "gauge_adc_step": 0.01,
           "gauge_adc_range": 0.05}
    xs = ca.DM.zeros(4)
    for w, expected in ((0.0234, 0.02), (0.0251, 0.03), (-0.0349, -0.03), (0.2, 0.05),
                        (-0.2, -0.05)):
        m, _ = measure(ca.DM(0.0), ca.DM(w), ca.DM(0.0), xs, par=par, period=1e-3,
                       gauge_adc=True)
        assert float(m.w0pp) == pytest.approx(expected, abs=1e-15)
    m, _ = measure(ca.DM(0.0), ca.DM(0.0234), ca.DM(0.0), xs, par=par, period=1e-3)
    assert float(m.w0pp) == pytest.approx(0.0234)
    hw = PRESET.with_overrides({"sensors": {"gauge_adc_bits": 12}})
    step = {v.name: v for v in sensor_parameter_variables(hw)}["gauge_adc_step"]
    assert step.derived and step.value == pytest.approx(2 * 0.4 / 4096)


def test_the_anti_windup_stops_the_integrators_at_the_limit_only():
    law = get_law("adaptive")
    config = law_config(PRESET)
    p = parameter_symbols(law, config)
    designed = {"EI_gauge": PRESET.plant.EI, "theta_dot_s_reg": PRESET.plant.theta_dot_s}
    numbers = [(p[q.key], float(designed[q.key] if q.key in designed else config[q.key]))
               for q in law.parameters if q.in_loop]
    x = ca.SX.sym("x", 7)
    y = Inputs(*(ca.SX.sym(name) for name, _, _ in INPUTS))
    out = law.equations(x, y, p)
    applied = ca.SX.sym("applied")
    lim = law.limited(x, y, p, out, applied)
    others = [getattr(y, name) for name, _, _ in INPUTS if name != "theta"]
    f = ca.Function("f", [x, y.theta, applied, *(s for s, _ in numbers)],
                    [ca.substitute(e, ca.vertcat(*others), ca.DM.zeros(len(others)))
                     for e in (out.u, out.next, lim.next)])

    def evaluate(theta, limit, s_hat=0.1):
        xs = np.array([0.0, s_hat, 0.3, 6.0, 5.0, 0.7, 0.9])   # e_I, s_hat, estimates
        u = float(f(xs, theta, 0.0, *(v for _, v in numbers))[0])
        u_a = max(-limit, min(limit, u))
        _, free, held = f(xs, theta, u_a, *(v for _, v in numbers))
        return u, u_a, np.asarray(free).ravel(), np.asarray(held).ravel()

    u, u_a, free, held = evaluate(0.2, math.inf)      # below the limit: (15)-(42) unchanged
    assert u == u_a
    np.testing.assert_array_equal(held, free)
    assert np.any(free[2:] != 0)
    frozen_e_int = []
    # at the limit: estimates frozen, filter on; the filtered surface s_hat (-k_D s_hat in (22))
    # can hold u at the limit against the error's sign
    for theta, s_hat in ((0.2, 0.1), (-0.2, 0.1), (0.02, -50.0), (-0.02, 50.0)):
        u, u_a, free, held = evaluate(theta, 0.5, s_hat)
        assert abs(u) > 0.5 and np.all(held[2:] == 0) and held[1] == free[1]
        # e_I (e_I_dot = e = theta here) holds when integrating pushes u further past the limit:
        # u falls with e_I, so when e (u - u_a) < 0
        assert held[0] == (0.0 if theta * (u - u_a) < 0 else theta)
        frozen_e_int.append(held[0] == 0.0)
    assert any(frozen_e_int) and not all(frozen_e_int)



@pytest.mark.parametrize("delay", [True, False])
def test_the_lqg_anti_windup_feeds_the_filter_the_applied_voltage_and_holds_the_integral(delay):
    """The LQG law's update with and without a 7 V limit, evaluated at hand-picked states (the
    run at the limit is tests/flexdesign/test_lqg.py's): below the limit the same; at it the
    voltage unchanged, the filter (u_prev, or the prediction without the delay state) driven by
    the applied voltage's linear part, the integral x_e held exactly when a step of it would push
    u further past the limit (u falls by K_e h e per step: K_e e (u - u_a) < 0)."""
    lqg = load_params(HERE.parents[1] / "examples" / "controllers" / "lqg.toml").with_overrides(
        {"controller": {"design_delay": delay}})
    u_max = 7.0
    free, lim = (controller_system(p) for p in (lqg, lqg.with_overrides({"drive": {"u_max": u_max}})))
    assert [v.name for v in lim.parameters] == [v.name for v in free.parameters] + ["u_max"]
    np.testing.assert_array_equal(lim.p0[:-1], free.p0)            # one design, limit or not
    states = [v.name for v in free.states]
    i_e = states.index("x_e_int")
    k_e = free.p0[[v.name for v in free.parameters].index("K_e")]
    h = lqg.sensors.period
    b = lqg_design(design_context(lqg), law_config(lqg)).B
    n_filter = b.size

    def step(system, x, e):
        u = system.input_vector({"theta": e, "theta_d": 0.0, "theta_d_dot": 0.0})
        nxt, out = system.function()(0.0, x, u, system.p0)
        return np.asarray(nxt).ravel(), float(out[0])

    seen = set()
    for push, e in ((0.0, 1e-4), (25.0, 1e-4), (25.0, -1e-4), (-25.0, 1e-4), (-25.0, -1e-4)):
        x = np.zeros(len(states))
        x[i_e] = -push / k_e                                       # u_lin = ... - K_e x_e
        (want, u), (got, u_lim) = step(free, x, e), step(lim, x, e)
        assert u_lim == u                                          # the drive limits it, not the law
        excess = u - min(u_max, max(-u_max, u))
        if excess == 0.0:
            np.testing.assert_array_equal(got, want)
            seen.add("below")
            continue
        assert abs(u) > u_max + 10.0 and np.sign(u) == np.sign(push)
        assert want[i_e] == x[i_e] + h * e                         # the law without a limit
        held = k_e * e * excess < 0
        assert got[i_e] == (x[i_e] if held else want[i_e])
        seen.add("held" if held else "integrating")
        if delay:   # u_prev takes the linear part of the applied voltage; the prediction is u_prev's
            i_u = states.index("x_u_prev")
            assert got[i_u] == pytest.approx(want[i_u] - excess, rel=1e-12, abs=1e-12)
            np.testing.assert_array_equal(got[:n_filter], want[:n_filter])
        else:       # the prediction takes it: A x_hat + B (u_lin - excess)
            np.testing.assert_allclose(got[:n_filter], want[:n_filter] - b * excess,
                                       rtol=1e-12, atol=1e-12 * abs(excess) * np.abs(b).max())
    assert seen == {"below", "held", "integrating"}

def test_saturation_winds_the_estimates_up_without_the_anti_windup():
    """The paper's gains ask for 175 V in the first move; at 8 V the estimates of the law without
    anti-windup wind up (F_C_hat to ~3x the true F_C) and the first dwell error quadruples; with it
    they stay where the unlimited run takes them."""
    def run(u_max, law=None):
        params = PRESET.with_overrides({"drive": {"u_max": u_max}})
        if law:
            params = params.with_overrides({"controller": {"law": law}})
        res = simulate(params, duration=3.0)
        return res, controller_metrics(res, params)

    (free, m_free), (aw, m_aw), (wound, m_wound) = (
        run(math.inf), run(8.0), run(8.0, NO_ANTI_WINDUP))
    f_c = PRESET.plant.F_C
    assert np.abs(aw["u"]).max() > 100.0                         # deep in saturation
    assert wound["F_C_hat"].max() > 2.0 * f_c
    assert aw["F_C_hat"].max() < 1.2 * max(free["F_C_hat"].max(), f_c)
    assert m_wound["dwell_error_max_rad"][0] > 3.0 * m_free["dwell_error_max_rad"][0]
    assert m_aw["dwell_error_max_rad"][0] == pytest.approx(m_free["dwell_error_max_rad"][0],
                                                           rel=0.05)
    assert all(np.all(np.isfinite(aw[k])) for k in ("u", "theta", "F_C_hat"))


def test_a_very_short_drive_lag_does_not_make_the_slow_integrator_marginal():
    """The lag's pole at -1 / tau_e (2e5 1/s at 5 us) sets the scale of the stability tolerance;
    the paper's integrator pole at -Lambda = -1e-7 1/s must still count as stable."""
    from flexdesign.analysis.check import check_stability

    params = load_params(HERE.parents[1] / "examples" / "checked_gains.toml")
    for tau in (5e-6, 5e-7):
        result = check_stability(params.with_overrides({"drive": {"tau_e": tau}}), modes=3,
                                 lag_margin=False)
        assert result.passed, result.failures
        assert all(v.stable for v in result.verdicts)
