"""Linearisation: Jacobians against finite differences, a rigid-link hand derivation, the sensor model
and the core's own sampled loop."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from flexdesign.analysis.errors import AnalysisInputError
from flexdesign.analysis.linearize import discretise, linearise, operating_point, sensor_model
from flexdesign.closedloop import closed_loop_system, controller_system, plant_system, sampled_loop
from flexdesign.params import load_params
from flexdesign.sensors import measure

FD_RTOL = 1e-5
FD_ATOL = 1e-6
PARAMS = load_params(None)


def _fd_jacobian(fun, x0: np.ndarray, step: float = 1e-6) -> np.ndarray:
    cols = []
    for i in range(x0.size):
        dx = np.zeros_like(x0)
        dx[i] = step * max(1.0, abs(x0[i]))
        cols.append((fun(x0 + dx) - fun(x0 - dx)) / (2 * dx[i]))
    return np.array(cols).T


def test_plant_jacobian_matches_finite_differences_at_peak_velocity():
    model = linearise(PARAMS, point="peak_velocity")
    ps = plant_system(PARAMS)
    f = ps.function()
    x0 = np.array(model.point.plant_state)
    u0 = np.array([model.point.voltage, 0.0])

    def ode_x(x):
        return np.array(f(0.0, x, u0, ps.p0)[0]).ravel()

    def out_x(x):
        return np.array(f(0.0, x, u0, ps.p0)[1]).ravel()

    def ode_u(u):
        return np.array(f(0.0, x0, u, ps.p0)[0]).ravel()

    np.testing.assert_allclose(model.plant.A, _fd_jacobian(ode_x, x0), rtol=FD_RTOL, atol=FD_ATOL)
    np.testing.assert_allclose(model.plant.C, _fd_jacobian(out_x, x0), rtol=FD_RTOL, atol=FD_ATOL)
    np.testing.assert_allclose(model.plant.B, _fd_jacobian(ode_u, u0), rtol=FD_RTOL, atol=FD_ATOL)


def test_controller_jacobian_matches_finite_differences_at_peak_velocity():
    model = linearise(PARAMS, point="peak_velocity")
    cs = controller_system(PARAMS)
    f = cs.function()
    op = model.point
    xc = np.zeros(len(cs.states))
    for name, value in op.estimates:
        xc[[v.name for v in cs.states].index(f"x_{name}_hat")] = value
    m0 = np.array([op.theta_d, op.theta_d_dot, 0.0, 0.0, op.theta_d, op.theta_d_dot, op.theta_d_ddot])

    def out_m(m):
        return np.array(f(0.0, xc, m, cs.p0)[1]).ravel()

    def ode_m(m):
        return np.array(f(0.0, xc, m, cs.p0)[0]).ravel()[:2]

    # gamma_1 = 0.01: the tanh slope needs a step well inside the boundary layer
    np.testing.assert_allclose(model.controller.D, _fd_jacobian(out_m, m0, step=1e-8), rtol=1e-4,
                               atol=1e-4)
    np.testing.assert_allclose(model.controller.B, _fd_jacobian(ode_m, m0, step=1e-8), rtol=1e-4,
                               atol=1e-4)


def test_closed_loop_matches_jacobian_of_core_closed_loop_with_frozen_estimates():
    model = linearise(PARAMS, point="peak_velocity")
    cl = closed_loop_system(PARAMS)
    op = model.point
    names = [v.name for v in cl.states]
    x = np.zeros(len(names))
    x[:len(op.plant_state)] = op.plant_state
    for name, value in op.estimates:
        x[names.index(f"x_{name}_hat")] = value
    p = cl.parameter_vector({f"Gamma_{n}": 0.0 for n in ("J_h", "EI", "F_C", "F_SC", "F_V")})
    jac = ca.Function("j", [cl.t, cl.x, cl.u, cl.p], [ca.jacobian(cl.ode, cl.x)])
    a = np.array(jac(op.time, x, 0.0, p))
    keep = [i for i, n in enumerate(names) if not n.endswith("_hat") or n == "x_s_hat"]
    a = a[np.ix_(keep, keep)]
    np.testing.assert_allclose(model.closed_loop.A, a, rtol=1e-9, atol=1e-9)
    assert list(model.closed_loop.state_labels) == [names[i] for i in keep]


def test_rigid_link_limit_matches_hand_derived_hub_transfer():
    # a link a million times stiffer: the hub channel is the rigid body 1 / (J_tot s^2 + F_V s)
    model = linearise(PARAMS, point="dwell", overrides={"EI": 6.5e6})
    from flexdesign.plant import build_plant

    cal = build_plant(PARAMS).calibration
    j_tot = PARAMS.plant.J_h + cal.rho * cal.length**3 * (1 / 3 + cal.mu)  # hub + link + tip mass
    w = np.array([0.1, 1.0, 10.0, 100.0])
    s = 1j * w
    expected = 1.0 / (j_tot * s**2 + PARAMS.plant.F_V * s)
    got = np.asarray(model.plant[0, 0].frequency_response(w).complex).ravel()
    np.testing.assert_allclose(got, expected, rtol=1e-3)


def test_stuck_hub_ignores_the_voltage_and_sliding_keeps_viscous_friction():
    stuck = linearise(PARAMS, point="dwell", friction="stuck")
    assert np.all(stuck.plant.B[:, 0] == 0.0)
    sliding = linearise(PARAMS, point="dwell")
    n = sliding.modes
    ps = plant_system(PARAMS)
    # hub row: theta_ddot = (u - F_V theta_dot + elastic) / J_eff -> d/du = 1/J_eff, d/dtheta_dot = -F_V/J_eff
    j_eff_inv = sliding.plant.B[n + 1, 0]
    assert j_eff_inv > 0
    np.testing.assert_allclose(sliding.plant.A[n + 1, n + 1], -PARAMS.plant.F_V * j_eff_inv, rtol=1e-12)
    assert len(ps.states) == sliding.plant.nstates


def test_operating_points_are_consistent():
    dwell = operating_point(PARAMS, "dwell")
    peak = operating_point(PARAMS, "peak_velocity")
    assert dwell.theta_d == pytest.approx(PARAMS.trajectory.R)
    assert dwell.theta_d_dot == 0.0 and dwell.voltage == 0.0
    assert peak.theta_d == pytest.approx(PARAMS.trajectory.R / 2)
    assert peak.theta_d_dot == pytest.approx(15 * PARAMS.trajectory.R / (8 * PARAMS.trajectory.t_m))
    assert peak.theta_d_ddot == pytest.approx(0.0, abs=1e-12)
    # friction torque at the peak velocity held by the motor, and the controller delivers it
    expected = PARAMS.plant.F_C + PARAMS.plant.F_V * peak.theta_d_dot
    assert peak.voltage == pytest.approx(expected, rel=1e-9)
    assert peak.controller_voltage == pytest.approx(peak.voltage, rel=1e-9)


def test_bad_options_raise_with_the_option_named():
    with pytest.raises(AnalysisInputError, match="point"):
        linearise(PARAMS, point="nowhere")
    with pytest.raises(AnalysisInputError, match="friction"):
        linearise(PARAMS, point="peak_velocity", friction="stuck")
    with pytest.raises(AnalysisInputError, match="overrides.k_m"):
        linearise(PARAMS, overrides={"k_m": -1.0})
    with pytest.raises(AnalysisInputError, match="unknown parameter"):
        linearise(PARAMS, overrides={"k_x": 1.0})
    with pytest.raises(AnalysisInputError, match="delay_samples"):
        discretise(linearise(PARAMS), delay_samples=-1)


@pytest.mark.parametrize("estimator", ["difference", "exact"])
def test_sensor_model_reproduces_measure_on_the_encoder_grid(estimator):
    params = PARAMS.with_overrides({"sensors": {"velocity_estimator": estimator}})
    sp = params.sensors
    lin = sensor_model(params)
    par = {"encoder_resolution": sp.encoder_resolution, "velocity_cutoff": sp.velocity_cutoff}
    th, thd, w, wd, n = (ca.SX.sym(name) for name in ("th", "thd", "w", "wd", "n"))
    xs = ca.SX.sym("xs", 4)
    m, xn = measure(th, w, n, xs, par=par, period=sp.period, estimator=estimator, theta_dot=thd,
                    w0pp_dot=wd)
    step = ca.Function("step", [th, thd, w, wd, n, xs],
                       [ca.vertcat(m.theta, m.theta_dot, m.w0pp, m.w0pp_dot), xn])
    rng = np.random.default_rng(1)
    k = 50
    theta = sp.encoder_resolution * np.cumsum(rng.integers(-3, 4, k))  # exactly on the grid
    theta_dot, w0pp_dot = rng.normal(0, 1.0, k), rng.normal(0, 0.1, k)
    w0pp = rng.normal(0, 0.01, k)
    noise = rng.normal(0, 0.002, k)
    x = np.zeros(4)
    xl = np.zeros(4)
    for i in range(k):
        y, x = (np.array(v).ravel() for v in step(theta[i], theta_dot[i], w0pp[i], w0pp_dot[i],
                                                  noise[i], x))
        u = np.array([theta[i], theta_dot[i], w0pp[i], w0pp_dot[i], 0.0, noise[i]])
        yl = lin.C @ xl + lin.D @ u
        xl = lin.A @ xl + lin.B @ u
        np.testing.assert_allclose(yl, y, rtol=1e-9, atol=1e-9)
    if estimator == "exact":  # the rates the controller sees are the true ones
        np.testing.assert_allclose(lin.D[1, 1], 1.0)
        np.testing.assert_allclose(lin.D[3, 3], 1.0)


def test_sampled_loop_matches_jacobian_of_core_sampled_loop():
    # ideal sensors and no computation delay: what flexdesign.closedloop.sampled_loop integrates
    # (plant by RK4 sub-steps, controller by forward Euler) against our exact ZOH + Euler model
    model = linearise(PARAMS, point="peak_velocity")
    ours = np.linalg.eigvals(discretise(model, delay_samples=0, ideal=True).closed_loop.A)
    loop = sampled_loop(PARAMS, ideal=True, substeps=20)  # RK4 close to the exact ZOH
    names = [v.name for v in loop.states]
    op = model.point
    X = np.zeros(len(names))
    X[:loop.n_plant] = op.plant_state
    for name, value in op.estimates:
        X[names.index(f"x_{name}_hat")] = value
    pnames = [v.name for v in loop.parameters]
    p = loop.p0.copy()
    for n in ("J_h", "EI", "F_C", "F_SC", "F_V"):
        p[pnames.index(f"Gamma_{n}")] = 0.0
    xs = ca.SX.sym("X", len(names))
    jac = ca.Function("j", [xs], [ca.jacobian(loop.step(xs, op.time, p)[0], xs)])
    a = np.array(jac(X))
    keep = [i for i, n in enumerate(names) if n.startswith("x_q") or n in ("x_theta", "x_theta_dot",
                                                                            "x_e_I", "x_s_hat")]
    core = np.linalg.eigvals(a[np.ix_(keep, keep)])
    np.testing.assert_allclose(np.sort_complex(ours), np.sort_complex(core), rtol=1e-6, atol=1e-8)


def test_named_signals():
    model = linearise(PARAMS)
    assert list(model.plant.input_labels) == ["u", "tau_d"]
    assert list(model.plant.output_labels) == ["theta", "theta_dot", "w0pp", "w0pp_dot", "w_tip"]
    assert list(model.controller.state_labels) == ["x_e_I", "x_s_hat"]
    assert list(model.controller.output_labels) == ["u", "s", "e"]
    assert model.loop.input_labels == ["u"] and model.loop.output_labels == ["u_return"]
    assert "x_q_1" in model.closed_loop.state_labels
    assert list(model.closed_loop.input_labels) == ["theta_d", "theta_d_dot", "theta_d_ddot", "tau_d"]


def test_sampled_plant_is_the_zero_order_hold_of_the_continuous_plant():
    # The exact ZOH, by another route than a matrix exponential: integrate dx/dt = A x + B u over
    # one period h with u held, from each unit state (columns of Ad) and from rest with u = 1 (Bd).
    from scipy.integrate import solve_ivp

    model = linearise(PARAMS, point="peak_velocity")
    h = PARAMS.sensors.period
    assert h == 1e-3  # 1 kHz (paper)
    a, b = np.asarray(model.plant.A), np.asarray(model.plant.B)[:, 0]
    n = a.shape[0]

    def flow(x0, u):
        sol = solve_ivp(lambda _t, x: a @ x + b * u, (0.0, h), x0, method="DOP853", rtol=1e-12,
                        atol=1e-14)
        return sol.y[:, -1]

    ad = np.column_stack([flow(np.eye(n)[i], 0.0) for i in range(n)])
    bd = flow(np.zeros(n), 1.0)
    sm = discretise(model, delay_samples=0)
    scale = np.abs(ad).max()
    np.testing.assert_allclose(np.asarray(sm.open_loop.A)[:n, :n], ad, rtol=1e-8, atol=1e-9 * scale)
    np.testing.assert_allclose(np.asarray(sm.open_loop.B)[:n, 0], bd, rtol=1e-8,
                               atol=1e-9 * np.abs(bd).max())


def test_one_sample_of_delay_is_one_pole_at_zero_and_a_factor_z_inverse():
    from flexdesign.analysis.margins import frequency_response

    model = linearise(PARAMS)
    l0, l1 = discretise(model, delay_samples=0).loop, discretise(model, delay_samples=1).loop
    p0, p1 = np.linalg.eigvals(np.asarray(l0.A)), np.linalg.eigvals(np.asarray(l1.A))
    assert p1.size == p0.size + 1
    zero0, zero1 = np.abs(p0) < 1e-9, np.abs(p1) < 1e-9
    assert zero1.sum() == zero0.sum() + 1          # one more pole at z = 0 ...
    np.testing.assert_allclose(np.sort_complex(p1[~zero1]), np.sort_complex(p0[~zero0]),
                               rtol=1e-9, atol=1e-12)  # ... and the others unchanged
    w = np.array([1.0, 10.0, 2 * np.pi * 36.2, 2 * np.pi * 115.0, 2500.0])
    z = np.exp(1j * w * 1e-3)
    np.testing.assert_allclose(frequency_response(l1, w), frequency_response(l0, w) / z, rtol=1e-9)


def test_closed_loop_is_what_control_interconnect_builds():
    import control as ct

    from flexdesign.analysis.linearize import REFERENCES

    for point in ("dwell", "peak_velocity"):
        m = linearise(PARAMS, point=point)
        ref = ct.ss(ct.interconnect([m.plant, m.controller], inputs=list(REFERENCES) + ["tau_d"],
                                    outputs=list(m.plant.output_labels) + ["u", "s", "e"],
                                    states=list(m.closed_loop.state_labels)))
        for name in "ABCD":
            ours, theirs = np.asarray(getattr(m.closed_loop, name)), np.asarray(getattr(ref, name))
            np.testing.assert_allclose(ours, theirs, rtol=1e-12, atol=1e-12 * np.abs(theirs).max())


def test_parameter_sets_that_differ_in_numbers_share_the_model_functions():
    import flexdesign.analysis.linearize as lin

    linearise(PARAMS)
    discretise(linearise(PARAMS), delay_samples=1)
    built, sensors = len(lin._FUNCTIONS), len(lin._sensor_function.cache)
    other = PARAMS.with_overrides({"controller": {"k_m": 0.3, "gamma_1": 0.05},
                                   "plant": {"J_h": 0.31, "J_p": 1e-4, "zeta": 0.02},
                                   "link": {"f_1": 2.7, "f_2": 38.0},
                                   "sensors": {"velocity_cutoff": 150.0, "encoder_ppr": 1000}})
    warm = discretise(linearise(other), delay_samples=1)
    assert len(lin._FUNCTIONS) == built
    assert len(lin._sensor_function.cache) == sensors
    # and the values really are the other set's: the same as a cold build of it
    lin._FUNCTIONS.clear()
    lin._sensor_function.cache.clear()
    cold = discretise(linearise(other), delay_samples=1)
    for name in "ABCD":
        np.testing.assert_array_equal(np.asarray(getattr(warm.closed_loop, name)),
                                      np.asarray(getattr(cold.closed_loop, name)))
    assert not np.allclose(np.asarray(warm.closed_loop.A),
                           np.asarray(discretise(linearise(PARAMS), delay_samples=1).closed_loop.A))
