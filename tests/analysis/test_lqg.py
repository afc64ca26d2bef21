"""The LQG law through the analysis: its design model is the check's linearisation, and its
default weights pass the converged check on the preset plant."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from flexdesign.analysis.check import check_stability
from flexdesign.analysis.linearize import linearise
from flexdesign.analysis.margins import analyse_point
from flexdesign.analysis.tune import _run_command, default_tune_spec, violation
from flexdesign.batch import BatchOptions, run_batch
from flexdesign.closedloop import design_context, parameter_values
from flexdesign.controllers import get_law, law_config
from flexdesign.controllers.lqg import lqg_design
from flexdesign.params import load_params, load_preset
from flexdesign.plant import link_calibration

LQG = load_params(Path(__file__).resolve().parents[2] / "examples" / "controllers" / "lqg.toml")


@pytest.mark.parametrize("friction", ["static", "lugre"])
def test_the_design_model_is_the_checks_dwell_linearisation(friction):
    params = LQG.with_overrides({"friction": {"model": friction}})
    d = lqg_design(design_context(params), law_config(params))
    # the check's small-signal model: the dwell, friction on its sliding branch (static model)
    static = params.with_overrides({"friction": {"model": "static"}})
    plant = linearise(static, point="dwell", modes=d.n_modes).plant
    a, b, c = np.asarray(plant.A), np.asarray(plant.B)[:, 0], np.asarray(plant.C)
    outputs = list(plant.output_labels)
    assert list(plant.state_labels) == list(d.state_names)
    np.testing.assert_allclose(d.A_c, a, rtol=1e-12, atol=1e-12 * np.abs(a).max())
    np.testing.assert_allclose(d.B_c, b, rtol=1e-12)
    np.testing.assert_allclose(d.C, c[[outputs.index("theta"), outputs.index("w0pp")]],
                               rtol=1e-12)
    np.testing.assert_allclose(d.C_tip, c[outputs.index("w_tip")], rtol=1e-12)
    # only the viscous slope acts on the hub velocity: the sliding branch at v = 0
    n = d.n_modes
    j_eff = 1.0 / d.B_c[n + 1]
    assert d.A_c[n + 1, n + 1] * j_eff == pytest.approx(-params.plant.F_V, rel=1e-9)


def test_the_default_weights_pass_the_converged_check():
    result = check_stability(LQG)
    assert result.passed and result.converged, result.summary()
    assert {v.loop for row in result.convergence for v in row.verdicts} == {"sampled"}
    # the design model has 2 modes; the check converges at more: the rest is spillover
    assert law_config(LQG)["N_design"] == 2 < result.modes_used
    assert all(v.gain_margin_db >= 6 and v.phase_margin_deg >= 30 for v in result.verdicts)


def test_the_default_tune_spec_of_lqg_tunes_its_weights_and_judges_its_sampled_loop():
    spec = default_tune_spec(LQG)
    assert {v.key.removeprefix("controller.") for v in spec.variables} == {
        "theta_max", "theta_dot_max", "w_tip_max", "x_e_max", "sigma_torque", "sigma_modal"}
    assert all(v.scale == "log" for v in spec.variables)
    (row,) = run_batch(LQG, [{}], options=BatchOptions(duration=3.0),
                       evaluators=[spec.verdicts()]).table.to_pylist()
    assert row["check_passed"] and row["dwell_continuous_stable"] is None
    # a discrete-time law has no continuous loop: not counted as an unstable one
    assert violation(row, spec, row, nominal=True) == (0.0, [])


@pytest.mark.parametrize("sigma_modal, robust", [(3e-4, True), (0.0, False)])
def test_modal_process_noise_keeps_a_nominal_design_stable_for_another_payload(sigma_modal, robust):
    # the gains designed once on the nominal plant, applied to plants with a payload 20 % lighter
    # and heavier (what a deployed controller meets); sampled loop at N = 4
    params = LQG.with_overrides({"controller": {"sigma_modal": sigma_modal}})
    table = get_law("lqg").parameter_table(law_config(params))
    designed = {p.symbol for p in table if p.designed}
    gains = {k: v for k, v in parameter_values(params).items() if k in designed}
    cal = link_calibration(params)
    verdicts = []
    for factor in (0.8, 1.2):
        plant = params.with_overrides({"link": {"tip_mass": factor * cal.tip_mass,
                                                "length": cal.length}})
        la = analyse_point(plant, point="dwell", modes=4, overrides=gains,
                           loops=("sampled",)).loop("sampled")
        verdicts.append(la.stability.stable and abs(la.margins.gain_margin_db) >= 6.0
                        and la.margins.phase_margin_deg >= 30.0)
    assert all(verdicts) is robust


def test_a_tuned_config_of_lqg_names_run_not_the_papers_experiment():
    # tuned.toml's comment names the command that runs it: reproduce refuses any other law
    assert _run_command(LQG) == "run"
    assert _run_command(load_preset()) == "reproduce"


@pytest.mark.parametrize("n_design", [1, 2])
def test_the_delayed_design_is_the_undelayed_one_acting_on_the_predicted_state(n_design):
    """One sample of computation delay (x[k+1] = A x[k] + B u[k-1]) with no weight on the delayed
    voltage: the optimal u[k] is the undelayed regulator's on the state u[k] reaches,
    z[k+1] = F z[k] + G u[k-1] (F, G the undelayed model of z = [x; x_e]), so
    K_delay = K [F, G] and the delayed loop's poles are the undelayed ones and the origin."""
    def design(delay):
        params = LQG.with_overrides({"controller": {"N_design": n_design, "design_delay": delay}})
        return lqg_design(design_context(params), law_config(params))

    now, late = design(False), design(True)
    nx = now.A.shape[0]
    np.testing.assert_array_equal(late.A, now.A)                  # the same plant model
    assert late.A_z.shape == (nx + 2, nx + 2) and now.A_z.shape == (nx + 1, nx + 1)
    predicted = now.K @ np.column_stack([now.A_z, now.B_z])        # on [x; x_e; u_prev]
    want = np.concatenate([predicted[:nx], predicted[nx + 1:], predicted[nx:nx + 1]])
    np.testing.assert_allclose(late.K, want, rtol=1e-6, atol=1e-9 * np.abs(want).max())
    poles = np.sort_complex(np.asarray(late.regulator_poles, dtype=complex))
    origin = np.argmin(np.abs(poles))
    assert abs(poles[origin]) < 1e-8
    rest = np.delete(poles, origin)
    want_poles = np.asarray(now.regulator_poles, dtype=complex)
    cost = np.abs(rest[:, None] - want_poles[None, :])
    assert np.all(cost.min(axis=1) < 1e-6) and np.all(cost.min(axis=0) < 1e-6)
    assert np.all(np.abs(want_poles) < 1.0)
