"""Control law (22) and adaptation (31)-(33) against values computed by hand."""

import math

import numpy as np
import pytest

from flexdesign.closedloop import controller_system
from flexdesign.params import load_preset

MEAS = dict(theta=0.52, theta_dot=0.9, w0pp=-0.08, w0pp_dot=1.5, theta_d=0.5, theta_d_dot=1.1,
            theta_d_ddot=-0.4)
STATE = dict(x_e_I=0.03, x_s_hat=0.05, x_J_h_hat=0.2, x_EI_hat=5.0, x_F_C_hat=4.0,
             x_F_SC_hat=0.5, x_F_V_hat=0.8)


def _evaluate(controller="adaptive", overrides=None):
    params = load_preset().with_overrides(overrides or {})
    system = controller_system(params, controller=controller)
    x = [STATE[v.name] for v in system.states]
    u = [MEAS[v.name] for v in system.inputs]
    xdot, y = system.function()(0.0, x, u, system.p0)
    return params, np.asarray(xdot).ravel(), np.asarray(y).ravel()


def _hand(params, *, filtered=True, friction=True, velocity="actual"):
    c, g = params.controller, params.controller.Gamma
    EI, vs = params.plant.EI, params.plant.theta_dot_s
    m = MEAS
    e = m["theta"] - m["theta_d"]                       # 0.02
    ed = m["theta_dot"] - m["theta_d_dot"]              # -0.2
    s = (ed + c.Lambda * e) + c.k * (e + c.Lambda * STATE["x_e_I"]) - c.k_m * EI * m["w0pp"]
    thr = (m["theta_d_ddot"] - c.Lambda * ed) - c.k * (ed + c.Lambda * e) + c.k_m * EI * m["w0pp_dot"]
    v = {"actual": m["theta_dot"], "reference": m["theta_dot"] - s, "desired": m["theta_d_dot"]}[velocity]
    th = math.tanh(v / c.gamma_2)
    s1 = [th, math.exp(-(v / vs) ** 2) * th, v]
    y = [thr, -m["w0pp"]] + (s1 if friction else [0.0, 0.0, 0.0])
    p_hat = [STATE[f"x_{n}_hat"] for n in ("J_h", "EI", "F_C", "F_SC", "F_V")]
    ff = sum(a * b for a, b in zip(y, p_hat, strict=True))
    u = (ff - c.k_r * abs(EI * m["w0pp"] * (m["theta_d_dot"] - c.Lambda * e)) * s
         - (ed + c.Lambda * e) / c.k_m - c.k_D * (STATE["x_s_hat"] if filtered else s)
         - c.K_r * math.tanh(s / c.gamma_1))
    gam = [g.J_h, g.EI, g.F_C, g.F_SC, g.F_V] if friction else [g.J_h, g.EI, 0, 0, 0]
    p_dot = [-gi * yi * s for gi, yi in zip(gam, y, strict=True)]
    _hand.regressor = y
    return u, s, e, [e, (s - STATE["x_s_hat"]) / c.T] + p_dot


@pytest.mark.parametrize("controller", ["adaptive", "no_friction_compensation", "unfiltered"])
def test_control_law_matches_hand_computation(controller):
    params, xdot, y = _evaluate(controller)
    u, s, e, xdot_hand = _hand(params, filtered=controller != "unfiltered",
                               friction=controller != "no_friction_compensation")
    np.testing.assert_allclose(y, [u, s, e], rtol=1e-12)
    np.testing.assert_allclose(xdot, xdot_hand, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("velocity", ["reference", "desired"])
def test_regressor_velocity_switch(velocity):
    params, xdot, y = _evaluate(overrides={"controller": {"regressor_velocity": velocity}})
    u, s, e, xdot_hand = _hand(params, velocity=velocity)
    np.testing.assert_allclose(y[0], u, rtol=1e-12)
    np.testing.assert_allclose(xdot, xdot_hand, rtol=1e-12)


def test_adaptation_sign_makes_the_lyapunov_cross_terms_cancel():
    """s y^T p_tilde + p_tilde^T Gamma^-1 p_tilde_dot = 0 for any p_tilde (p constant).

    y is the hand-computed regressor (21)/(42); p_tilde_dot = p_hat_dot comes from the model.  The
    printed law (23), p_hat_dot = +Gamma s y, would double the term instead of cancelling it.
    """
    params, xdot, out = _evaluate()
    _hand(params)
    y, s = np.array(_hand.regressor), out[1]
    g = params.controller.Gamma
    gamma = np.array([g.J_h, g.EI, g.F_C, g.F_SC, g.F_V])
    rng = np.random.default_rng(1)
    for _ in range(5):
        p_tilde = rng.normal(size=5)
        cross = s * y @ p_tilde + p_tilde @ (xdot[2:] / gamma)
        assert cross == pytest.approx(0.0, abs=1e-12)
        assert abs(s * y @ p_tilde) > 1e-6  # the term being cancelled is not trivially zero


def test_zero_initial_estimates_by_default():
    system = controller_system(load_preset())
    assert all(v.value == 0.0 for v in system.states)
