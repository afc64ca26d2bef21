"""The LQG law: its design against dlqr/dlqe and the Riccati equations, its reference, its
tables, what a bad configuration says, a run's metrics with the gains, its design model without
the drive's electronics and its anti-windup."""

import json
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from flexdesign.analysis.check import check_stability
from flexdesign.batch import BatchOptions, run_batch
from flexdesign.cli import main
from flexdesign.closedloop import controller_system, design_context, parameter_values, structure_key
from flexdesign.controllers import get_law, law_config
from flexdesign.controllers.lqg import lqg_design
from flexdesign.errors import ParameterError
from flexdesign.experiment import controller_metrics
from flexdesign.params import load_params
from flexdesign.simulate import simulate

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "controllers" / "lqg.toml"
LQG = load_params(EXAMPLE)
NO_ANTI_WINDUP = Path(__file__).resolve().parent / "laws_no_antiwindup.py"


def _with(**values):
    return LQG.with_overrides({"controller": values})


def _law_jacobians(params, n_modes):
    """The law's own update and voltage, linearised by CasADi: (A_c, B_c, C_c, D_c) in the
    measurements (theta, w0pp)."""
    cs = controller_system(params, modes=n_modes)
    names = [v.name for v in cs.inputs]
    iy = [names.index("theta"), names.index("w0pp")]
    f = ca.Function("law_jacobians", [cs.x, cs.u, cs.p],
                    [ca.jacobian(cs.ode, cs.x), ca.jacobian(cs.ode, cs.u),
                     ca.jacobian(cs.output[0], cs.x), ca.jacobian(cs.output[0], cs.u)])
    a, b, c, d = (np.array(v) for v in f(np.zeros(cs.x.numel()), np.zeros(cs.u.numel()),
                                         cs.p0))
    return a, b[:, iy], c, d[:, iy], [v.name for v in cs.states]


def _match(got, want):
    """Largest distance between two sets of eigenvalues, paired optimally."""
    cost = np.abs(np.asarray(got)[:, None] - np.asarray(want)[None, :])
    rows, cols = linear_sum_assignment(cost)
    assert len(rows) == len(got) == len(want)
    return cost[rows, cols].max()


@pytest.mark.parametrize("n_design, delay", [(1, True), (2, True), (2, False), (3, True)])
def test_closed_loop_poles_of_the_design_model_are_the_dlqr_and_dlqe_poles(n_design, delay):
    params = _with(N_design=n_design, design_delay=delay)
    d = lqg_design(design_context(params), law_config(params))
    ac, bc, cc, dc, states = _law_jacobians(params, n_design)
    nx = d.A.shape[0]
    assert len(states) == nx + int(delay) + 1
    # the design model, driven by the law: directly by its voltage, or (delay) by the voltage
    # of the last sample, which is the law's state x_u_prev
    if delay:
        drive = np.zeros((1, ac.shape[0]))
        drive[0, states.index("x_u_prev")] = 1.0
        acl = np.block([[d.A, np.outer(d.B, drive)], [bc @ d.C, ac]])
    else:
        acl = np.block([[d.A + np.outer(d.B, dc @ d.C), np.outer(d.B, cc)], [bc @ d.C, ac]])
    poles = np.linalg.eigvals(acl)
    predicted = np.concatenate([d.regulator_poles, d.estimator_poles])
    assert _match(poles, predicted) < 1e-9
    # separation: the regulator's poles are those of A_z - B_z K, the estimator's of A - L C
    assert _match(np.linalg.eigvals(d.A_z - np.outer(d.B_z, d.K)), d.regulator_poles) < 1e-9
    assert _match(np.linalg.eigvals(d.A - d.L @ d.C), d.estimator_poles) < 1e-9
    assert np.all(np.abs(predicted) < 1.0)


def test_the_filter_solves_its_riccati_equation_and_the_current_gain_is_the_predictors():
    d = lqg_design(design_context(LQG), law_config(LQG))
    a, c, p = d.A, d.C, d.P
    s = c @ p @ c.T + d.R_n
    # a-priori covariance: P = A P A' - A P C' S^-1 C P A' + G Q G'
    residual = a @ p @ a.T - a @ p @ c.T @ np.linalg.solve(s, c @ p @ a.T) \
        + d.G @ d.Q_n @ d.G.T - p
    assert np.abs(residual).max() < 1e-9 * np.abs(p).max()
    np.testing.assert_allclose(d.A @ d.M, d.L, rtol=1e-9, atol=1e-12 * np.abs(d.L).max())
    # the measurement noise is the encoder's quantisation and the gauge's noise
    sp = LQG.sensors
    np.testing.assert_allclose(np.diag(d.R_n), [sp.encoder_resolution**2 / 12,
                                                sp.strain_noise_std**2], rtol=1e-14)


def test_lqr_weights_follow_brysons_rule():
    d = lqg_design(design_context(LQG), law_config(LQG))
    cfg = law_config(LQG)
    names = d.augmented_names
    assert names[-2:] == ("u_prev", "x_e")
    q = np.diag(d.Q)
    assert q[names.index("x_theta")] == pytest.approx(1 / cfg["theta_max"] ** 2)
    assert q[names.index("x_e")] == pytest.approx(1 / cfg["x_e_max"] ** 2)
    assert q[names.index("u_prev")] == 0.0
    assert d.R[0, 0] == pytest.approx(1 / cfg["voltage_max"] ** 2)
    # the tip deflection's weight: w(l) = l sum psi_i(1) q_i
    tip = np.outer(d.C_tip, d.C_tip) / cfg["w_tip_max"] ** 2
    q_1 = names.index("x_q_1")
    assert d.Q[q_1, q_1 + 1] == pytest.approx(tip[q_1, q_1 + 1])


def test_the_reference_is_the_quasi_static_motion_of_the_model():
    d = lqg_design(design_context(LQG), law_config(LQG))
    n = d.n_modes
    values = parameter_values(LQG)
    j_total = values["J_h"] + values["rho"] * values["l"] ** 3 * values["modal_rigid_inertia"]
    # the voltage: inertia of hub and link times theta_d_ddot, viscous friction times theta_d_dot
    np.testing.assert_allclose(d.U_r, [0.0, values["F_V"], j_total], rtol=1e-9, atol=1e-12)
    for j, (th, thd, thdd) in enumerate(np.eye(3)):
        x = d.X_r[:, j]
        assert (x[0], x[n + 1]) == (th, thd) and np.all(x[n + 2:] == 0)
        xdot = d.A_c @ x + d.B_c * d.U_r[j]
        np.testing.assert_allclose(xdot, np.r_[thd, np.zeros(n), thdd, np.zeros(n)], atol=1e-9)


def test_one_loop_serves_every_design_of_a_size():
    other = _with(theta_max=1e-2, sigma_torque=1.0)
    assert structure_key(other) == structure_key(LQG)
    a, b = parameter_values(LQG), parameter_values(other)
    assert a["K_1"] != b["K_1"] and a["M_1_1"] != b["M_1_1"]
    assert structure_key(_with(N_design=3)) != structure_key(LQG)
    # the design step's weights are no symbols of the loop
    names = [v.name for v in controller_system(LQG).parameters]
    assert "theta_max" not in names and "K_1" in names and "A_6_6" in names
    assert "A_7_7" not in names


def test_the_weights_reach_the_runs_through_the_design():
    # what `flexdesign tune` varies: a weight, through the batch engine, changes the run.  Ten
    # times the process noise makes the filter trust the measurements more: a faster filter,
    # more of the encoder's and the gauge's noise in the voltage
    rows = run_batch(LQG, [{}, {"controller.sigma_torque": 3.0}],
                     options=BatchOptions(duration=2.5)).table.to_pylist()
    assert all(r["error"] == "" and not r["diverged"] for r in rows)
    assert rows[1]["control_hf_rms_V"] > 2 * rows[0]["control_hf_rms_V"]


def test_bad_lqg_configurations_are_refused_naming_the_key(tmp_path, capsys):
    with pytest.raises(ParameterError, match=r"controller\.N_design: must be an integer between "
                                             r"1 and 12, got 13"):
        parameter_values(_with(N_design=13))
    with pytest.raises(ParameterError, match=r"law 'lqg': the Kalman filter needs measurement "
                                             r"noise on both signals"):
        parameter_values(LQG.with_overrides({"sensors": {"strain_noise_std": 0.0}}))
    with pytest.raises(ParameterError, match=r"controller\.K_1: unknown key \(computed by the "
                                             r"law's design step\)"):
        _with(K_1=3.0)
    cfg = tmp_path / "bad.toml"
    cfg.write_text('[controller]\nlaw = "lqg"\ntheta_mx = 0.01\n')
    assert main(["check", "--config", str(cfg)]) == 2
    assert "did you mean 'theta_max'" in capsys.readouterr().err
    cfg.write_text('[controller]\nlaw = "lqg"\n[sensors]\nstrain_noise_std = 0.0\n')
    assert main(["check", "--config", str(cfg)]) == 2
    err = capsys.readouterr().err
    assert "measurement noise" in err and "Traceback" not in err


def test_the_law_table():
    law = get_law("lqg")
    assert law.time == "discrete"
    config = law_config(LQG)
    states = [s.name for s in law.state_table(config)]
    assert states[:2] == ["x_hat_theta", "x_hat_q_1"] and states[-2:] == ["x_u_prev", "x_e_int"]
    table = {p.key: p for p in law.parameter_table(config)}
    assert table["A_1_4"].unit == "s" and table["B_4"].unit == "rad/(V.s)"
    assert table["M_2_2"].unit == "m" and table["K_e"].unit == "V/(rad.s)"
    tuned = {p.key for p in law.parameters if p.tune}
    assert tuned == {"theta_max", "theta_dot_max", "w_tip_max", "x_e_max", "sigma_torque",
                     "sigma_modal"}


@pytest.mark.slow
def test_a_run_reports_dwell_error_tip_vibration_and_the_gains(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", "--config", str(EXAMPLE), "--duration", "6", "--out", str(out)]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    m = metrics["controllers"]["lqg"]
    assert len(m["dwell_error_max_rad"]) == 2 and max(m["dwell_error_max_rad"]) < 2e-3
    assert len(m["tip_residual_vibration_m"]) == 2
    assert all(0 < v < 3e-3 for v in m["tip_residual_vibration_m"])
    design = metrics["design"]["lqg"]
    d = lqg_design(design_context(LQG), law_config(LQG))
    assert design["N_design"] == 2 and design["N_loop"] == LQG.link.modes == 3
    np.testing.assert_array_equal(list(design["K"].values()), d.K)
    np.testing.assert_array_equal(design["L"]["matrix"], d.L)
    assert design["L"]["measurements"] == ["theta", "w0pp"]
    assert len(design["regulator_poles"]) == len(d.K)
    assert all(p["abs"] < 1 for p in design["regulator_poles"] + design["estimator_poles"])
    # the delay state: the optimal regulator of a delayed plant puts one pole at the origin
    # (u[k] acts on the predicted state), reported with no continuous-time frequency
    assert [p["f_hz"] is None for p in design["regulator_poles"]].count(True) == 1
    assert min(p["abs"] for p in design["regulator_poles"]) < 1e-9
    assert "tip residual" in capsys.readouterr().out



def test_the_design_model_leaves_the_drive_lag_and_the_gauge_filter_out():
    """The design knows the arm only: a 1 ms drive lag, a 24 V limit and the 1 kHz gauge filter
    leave the design as it is; the check sees what the lag costs (the sampled PM falls with it,
    and the ideal design's lag margin is where it stops passing)."""
    hw = LQG.with_overrides({"drive": {"tau_e": 1e-3, "u_max": 24.0},
                             "sensors": {"gauge_filter_hz": 1000.0}})
    ideal = lqg_design(design_context(LQG), law_config(LQG))
    lagged = lqg_design(design_context(hw), law_config(hw))
    for name in ("A", "B", "C", "K", "L", "M", "X_r", "U_r"):
        np.testing.assert_array_equal(getattr(lagged, name), getattr(ideal, name))
    assert lagged.state_names == ideal.state_names
    base = check_stability(LQG)
    margin = base.lag_margin_s
    assert base.passed and base.lag_margin_converged and 0 < margin < 1e-3
    below, above = (check_stability(LQG.with_overrides({"drive": {"tau_e": f * margin}}),
                                    lag_margin=False) for f in (0.8, 1.25))
    assert below.passed and not above.passed
    pm = [min(v.phase_margin_deg for v in c.verdicts) for c in (base, below, above)]
    assert pm[0] > pm[1] >= 30.0 > pm[2]


@pytest.mark.slow
def test_the_anti_windup_keeps_the_filter_on_the_plant_at_the_voltage_limit():
    """The move asks for 7.9 V; at 7 V the law with its anti-windup (the filter driven by the
    applied voltage, the integral conditional) still settles on the dwell, the same law with
    the base class's ``limited`` (the filter told the command) does not."""
    def run(law=None):
        params = LQG.with_overrides({"drive": {"u_max": 7.0}})
        if law:
            params = params.with_overrides({"controller": {"law": law}})
        res = simulate(params, duration=3.0)
        return res, controller_metrics(res, params)

    free = simulate(LQG, duration=3.0)
    assert 7.5 < np.abs(free["u"]).max() < 8.5                       # the limit binds
    (aw, m_aw), (_, m_wound) = run(), run(f"{NO_ANTI_WINDUP}:LqgNoAntiWindup")
    assert m_aw["dwell_error_final_rad"][0] < 2e-3
    assert m_wound["dwell_error_final_rad"][0] > 0.1
    assert all(np.all(np.isfinite(aw[k])) for k in ("u", "theta", "theta_hat"))
