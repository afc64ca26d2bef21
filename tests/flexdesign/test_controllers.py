"""The controller interface: laws by name and from files, their tables, and what a bad law says."""

import math
import textwrap

import casadi as ca
import numpy as np
import pytest

from flexdesign.closedloop import controller_system, design_context, sampled_loop, structure_key
from flexdesign.controllers import BUILT_IN_ESTIMATES, LAWS, check_law, get_law, law_for
from flexdesign.errors import ParameterError
from flexdesign.params import load_params, load_preset

PARAMS = load_preset()

# a valid law file; the bad ones below each change one thing
GOOD = '''
import casadi as ca
from flexdesign.controllers import Law, Outputs, Parameter, Signal, State


class MyLaw(Law):
    name = "my_law"
    parameters = (Parameter("K_p", "V/rad", "gain", 10.0, tune=(1.0, 100.0)),
                  Parameter("K_d", "V.s/rad", "gain", 1.0))
    states = (State("x_int", "rad.s", "integral"),)
    signals = (Signal("u_p", "V", "proportional part"),)

    def equations(self, x, y, p):
        u_p = -p["K_p"] * (y.theta - y.theta_d)
        return Outputs(u=u_p - p["K_d"] * y.theta_dot, next=ca.vertcat(y.theta - y.theta_d),
                       signals={"u_p": u_p})
'''


def _config(tmp_path, code: str, *, extra: str = "") -> str:
    (tmp_path / "my_law.py").write_text(textwrap.dedent(code))
    cfg = tmp_path / "cfg.toml"
    cfg.write_text(f'[controller]\nlaw = "my_law.py:MyLaw"\n{extra}')
    return str(cfg)


def test_every_built_in_law_passes_the_checks():
    assert set(LAWS) >= {"adaptive", "no_friction_compensation", "unfiltered", "pd_strain"}
    for name in LAWS:
        check_law(get_law(name))
    # what a run reports as estimates comes from the laws' tables, not from a name list
    assert [n for n, _ in BUILT_IN_ESTIMATES] == ["J_h", "EI", "F_C", "F_SC", "F_V"]
    assert get_law("lqg").reported_estimates == () == get_law("pd_strain").reported_estimates


def test_a_law_file_is_found_relative_to_its_config_and_runs(tmp_path):
    params = load_params(_config(tmp_path, GOOD, extra="K_p = 12.5\n"))
    assert params.controller.law == f"{(tmp_path / 'my_law.py').resolve()}:MyLaw"
    assert params.controller.K_p == 12.5 and params.controller.K_d == 1.0
    loop = sampled_loop(params, ideal=True)
    assert [v.name for v in loop.signals][7] == "u_p"
    assert [v.name for v in loop.states][loop.n_plant] == "x_int"
    assert "K_p" in [v.name for v in loop.parameters]


@pytest.mark.parametrize("change, message", [
    (("def equations", "def equations(self, x, y, p):\n        return (\n    def _x"),
     r"my_law\.py: syntax error in line \d+"),
    (("class MyLaw(Law):", "class Other(Law):"), r"has no class 'MyLaw' \(laws in it: Other\)"),
    (("class MyLaw(Law):", "class MyLaw:"), r"MyLaw is not a class derived from"),
    (("    def equations(self, x, y, p):", "    def equation(self, x, y, p):"),
     r"law 'my_law': equations raised NotImplementedError"),
    (("next=ca.vertcat(y.theta - y.theta_d)", "next=ca.vertcat(y.theta, y.theta)"),
     r"law 'my_law': next has 2 entries for 1 states"),
    (('"gain", 10.0, tune', '"gain", float("nan"), tune'),
     r"law 'my_law': parameter 'K_p': default nan is not finite"),
    (('Parameter("K_d", "V.s/rad",', 'Parameter("K_d", "",'),
     r"law 'my_law': parameter 'K_d' has no unit"),
    (('Parameter("K_d", "V.s/rad",', 'Parameter("theta", "V.s/rad",'),
     r"law 'my_law': parameter name 'theta' clashes with a name of the law interface"),
    (('signals={"u_p": u_p}', "signals={}"), r"signals returned do not match the table "
                                             r"\(missing \['u_p'\]\)"),
    (("return Outputs(u=u_p - p[\"K_d\"] * y.theta_dot,", "return Outputs(u=ca.vertcat(u_p, u_p),"),
     r"u must be a scalar, got 2x1"),
    (("u_p = -p[\"K_p\"] * (y.theta - y.theta_d)", "u_p = -ca.SX.sym('k') * y.theta"),
     r"depend on symbols that are not the law's state, inputs or parameters: \['k'\]"),
    (("tune=(1.0, 100.0)", "tune=(20.0, 100.0)"), r"default 10 lies outside its tune range"),
    (('Parameter("K_d", "V.s/rad", "gain", 1.0))',
      'Parameter("K_d", "V.s/rad", "gain", 1.0),\n                  Parameter("mode", "", "a mode", '
      '"a", "choice", choices=("a", "b"), tune=("a", "c")))'),
     r"parameter 'mode': tune of a choice must be two or more distinct values of its choices"),
    (('Parameter("K_d", "V.s/rad", "gain", 1.0))',
      'Parameter("K_d", "V.s/rad", "gain", 1.0),\n                  Parameter("mode", "", "a mode", '
      '"a", "choice", choices=("a", "b", "c"), tune=("b", "c")))'),
     r"parameter 'mode': default 'a' is not among its tune values"),
    (("import casadi as ca", "import casadi as ca\nraise RuntimeError('no licence')"),
     r"importing the law file raised RuntimeError: no licence"),
    (('    states = (State', '    reported_estimates = (("K", "V"),)\n    states = (State'),
     r"law 'my_law': reported_estimates: 'K' needs the signal K_hat with the unit 'V'"),
])
def test_a_bad_law_file_is_refused_naming_the_file_and_the_problem(tmp_path, change, message):
    old, new = change
    assert old in GOOD
    with pytest.raises(ParameterError, match=message) as info:
        load_params(_config(tmp_path, GOOD.replace(old, new)))
    assert "my_law.py" in str(info.value)


def test_a_missing_law_file_and_a_malformed_spec_are_refused(tmp_path):
    cfg = tmp_path / "cfg.toml"
    cfg.write_text('[controller]\nlaw = "nowhere.py:MyLaw"\n')
    with pytest.raises(ParameterError, match=r"nowhere\.py: cannot read the law file"):
        load_params(cfg)
    cfg.write_text('[controller]\nlaw = "pd_strian"\n')
    with pytest.raises(ParameterError, match=r"controller\.law: 'pd_strian' is not a built-in law "
                                             r"\(built-in: .*\) nor .* \(did you mean 'pd_strain'\?\)$"):
        load_params(cfg)


def test_an_unknown_key_of_the_law_is_refused_with_a_suggestion(tmp_path):
    cfg = tmp_path / "cfg.toml"
    cfg.write_text('[controller]\nlaw = "pd_strain"\nK_pp = 3.0\n')
    with pytest.raises(ParameterError, match=r"controller\.K_pp: unknown key \(did you mean 'K_p'\?"):
        load_params(cfg)
    cfg.write_text('[controller]\nlaw = "pd_strain"\nK_p = -3.0\n')
    with pytest.raises(ParameterError, match=r"controller\.K_p: must be > 0, got -3"):
        load_params(cfg)
    # a designed parameter is the law's to compute
    cfg.write_text('[controller]\nlaw = "pd_strain"\nEI_gauge = 3.0\n')
    with pytest.raises(ParameterError, match=r"controller\.EI_gauge: unknown key \(computed by"):
        load_params(cfg)


def test_switching_the_law_starts_from_its_defaults():
    pd = PARAMS.with_overrides({"controller": {"law": "pd_strain", "K_p": 40.0}})
    assert dict(pd.controller.values) == {"K_p": 40.0, "K_d": 3.0, "K_s": 0.05, "F_ff": 5.47,
                                          "gamma_ff": 0.01}
    back = pd.with_overrides({"controller": {"law": "adaptive"}})
    assert back.controller == PARAMS.controller


def test_laws_with_the_same_keys_share_a_config_and_others_do_not():
    assert law_for(PARAMS, "unfiltered").name == "unfiltered"
    with pytest.raises(ParameterError, match="reads other \\[controller\\] keys"):
        law_for(PARAMS, "pd_strain")
    pd = PARAMS.with_overrides({"controller": {"law": "pd_strain"}})
    assert structure_key(pd) != structure_key(PARAMS)
    assert structure_key(pd) == structure_key(pd.with_overrides({"controller": {"K_p": 3.0}}))


def test_pd_strain_voltage_against_hand_computation():
    pd = PARAMS.with_overrides({"controller": {"law": "pd_strain", "K_p": 25.0, "K_d": 2.5,
                                               "K_s": 0.07, "F_ff": 4.0, "gamma_ff": 0.02}})
    cs = controller_system(pd)
    assert [v.name for v in cs.outputs] == ["u", "e"] and cs.states == ()
    th, thd, w, wd, th_d, thd_d, thdd_d = 0.31, -0.4, 0.012, 0.9, 0.35, 0.05, 1.2
    u, e = (float(v) for v in np.asarray(cs.function()(0.0, [], [th, thd, w, wd, th_d, thd_d,
                                                                  thdd_d], cs.p0)[1]).ravel())
    ei = PARAMS.plant.EI  # the gauge's calibration: the plant's EI
    expected = (-25.0 * (th - th_d) - 2.5 * (thd - thd_d) + 0.07 * ei * wd
                + 4.0 * math.tanh(thd_d / 0.02))
    assert u == pytest.approx(expected, rel=1e-14)
    assert e == pytest.approx(th - th_d, rel=1e-14)


def test_the_adaptive_law_signals_and_parameters_keep_their_order():
    loop = sampled_loop(PARAMS)
    assert [v.name for v in loop.signals] == [
        "theta", "theta_dot", "theta_d", "e", "u", "w0pp", "w_tip", "s", "s_hat", "J_h_hat",
        "EI_hat", "F_C_hat", "F_SC_hat", "F_V_hat", "friction",
        "theta_m", "w0pp_m"]  # what the controller read, after the signals that were there before
    names = [v.name for v in loop.parameters]
    gains = ["Lambda", "k", "k_m", "k_r", "K_r", "T", "k_D", "gamma_1", "gamma_2", "Gamma_J_h",
             "Gamma_EI", "Gamma_F_C", "Gamma_F_SC", "Gamma_F_V", "EI_gauge", "theta_dot_s_reg"]
    assert names[names.index("Lambda"):names.index("Lambda") + len(gains)] == gains


def test_a_discrete_law_has_no_continuous_closed_loop(tmp_path):
    from flexdesign.closedloop import closed_loop_system

    code = GOOD.replace('name = "my_law"', 'name = "my_law"\n    time = "discrete"')
    params = load_params(_config(tmp_path, code))
    with pytest.raises(ParameterError, match="discrete-time; it has no continuous-time"):
        closed_loop_system(params)
    cs = controller_system(params)
    assert cs.period == params.sensors.period
    # x[k+1] = e: the update is the law's, not an Euler step
    xn = cs.function()(0.0, [7.0], [0.5, 0, 0, 0, 0.2, 0, 0], cs.p0)[0]
    assert float(xn) == pytest.approx(0.3)


def test_the_example_notch_removes_the_first_mode_from_the_controller():
    from flexdesign.analysis.linearize import linearise

    params = load_params("examples/controllers/pid_notch.toml")
    model = linearise(params, point="dwell")
    k = model.controller
    assert k.isdtime(strict=True) and k.dt == params.sensors.period
    f = params.controller.f_notch
    z = np.exp(1j * 2 * math.pi * np.array([f, 0.3 * f, 3 * f]) * k.dt)
    resp = [abs(complex(k(zz)[0, 0])) for zz in z]  # u / theta
    assert resp[0] < 1e-9 * resp[1]          # a zero of the notch at f_notch
    assert resp[2] > 0.3 * params.controller.K_p
    assert ca.__version__  # casadi imported: the law's expressions are CasADi's


def test_a_design_step_gets_the_plants_linear_model_from_its_context():
    # the loop builds the context; its model is the check's dwell linearisation, bit for bit
    from flexdesign.analysis.linearize import linearise

    model = design_context(PARAMS).linear_model(modes=2, outputs=("w_tip", "theta"))
    plant = linearise(PARAMS, point="dwell", modes=2).plant
    assert model.states == tuple(plant.state_labels) and model.inputs == ("u", "tau_d")
    assert model.outputs == ("w_tip", "theta")
    np.testing.assert_array_equal(model.A, np.asarray(plant.A))
    np.testing.assert_array_equal(model.C[1], np.eye(6)[0])
    assert model.values["v_stick"] == 0.0  # the sliding branch
    lagged = design_context(PARAMS).linear_model(modes=2, outputs=("theta",),
                                                 overrides={"drive": {"tau_e": 1e-3}})
    assert lagged.states[-1] == "x_u_drive" and lagged.A.shape == (7, 7)
    with pytest.raises(ParameterError, match=r"outputs: 'tip' is not a plant output \(one of "
                                             r"theta, theta_dot, w0pp, w0pp_dot, w_tip\)"):
        design_context(PARAMS).linear_model(modes=2, outputs=("tip",))
