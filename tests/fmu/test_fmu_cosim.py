"""Plant + controller FMUs through the package's masters reproduce the in-process loop."""

from __future__ import annotations

import numpy as np
import pytest

from flexdesign.errors import ParameterError
from flexdesign.fmu.cosim import (
    PLANT_CONTROLLER,
    cosimulate,
    cosimulate_continuous,
    run_cs_master,
    run_master,
)
from flexdesign.simulate import simulate

#: A gain set that is stable with one sample of computation delay (examples/checked_gains.toml).
CHECKED = {"k_m": 0.1, "gamma_1": 0.1}


@pytest.mark.slow
@pytest.mark.parametrize("version", [2, 3])
def test_gauss_seidel_pair_equals_the_in_process_loop(export, params, version):
    """Controller stepped first: the plant sees the voltage computed from its own state at the
    start of the step -- the in-process loop with the controller's delay (0), bit for bit."""
    duration = 30.0 if version == 2 else 5.0
    result = cosimulate(export("plant", version), export("controller", version),
                        duration=duration, step=1e-3)
    ref = simulate(params, duration=duration)
    n = ref.t.size
    assert np.max(np.abs(result["theta"][:n] - ref["theta"])) <= 1e-9
    np.testing.assert_array_equal(result["theta"][:n], ref["theta"])
    np.testing.assert_array_equal(result["w0pp"][:n], ref["w0pp"])
    # the controller's outputs at t_(k+1) are its update at t_k
    np.testing.assert_array_equal(result["u"][1:n + 1], ref["u"])
    np.testing.assert_array_equal(result["u_command"][1:n + 1], ref["u"])


@pytest.mark.slow
def test_jacobi_pair_equals_the_loop_with_one_more_sample_of_delay(export, params):
    duration = 10.0
    result = cosimulate(export("plant", 2), export("controller", 2), duration=duration,
                        step=1e-3, order="jacobi", controller_start_values=CHECKED)
    ref = simulate(params.with_overrides({"controller": CHECKED,
                                          "sensors": {"computation_delay": 1}}),
                   duration=duration)
    n = ref.t.size
    np.testing.assert_array_equal(result["theta"][:n], ref["theta"])
    np.testing.assert_array_equal(result["u"][1:n + 1], ref["u"])
    gauss_seidel = cosimulate(export("plant", 2), export("controller", 2), duration=duration,
                              step=1e-3, controller_start_values=CHECKED)
    assert np.max(np.abs(gauss_seidel["theta"][:n] - ref["theta"])) > 1e-6


@pytest.mark.slow
def test_master_rejects_bad_arguments(export):
    fmus = {"plant": export("plant", 2), "controller": export("controller", 2)}
    with pytest.raises(ParameterError, match=r"^duration: must be a multiple of step 0\.001, got 0\.0105$"):
        run_cs_master(fmus, PLANT_CONTROLLER, duration=0.0105, step=1e-3)
    with pytest.raises(ParameterError, match=r"^order: must be one of gauss-seidel, jacobi, got 'random'$"):
        run_cs_master(fmus, PLANT_CONTROLLER, duration=0.01, step=1e-3, order="random")
    with pytest.raises(ParameterError, match="no component 'plant'"):
        run_cs_master({"controller": fmus["controller"]}, PLANT_CONTROLLER, duration=0.01,
                      step=1e-3)


@pytest.mark.slow
def test_continuous_pair_through_the_rk4_master(export, params):
    """Continuous timing (Model Exchange): plant + continuous controller through the RK4 master
    against the continuous closed-loop FMU."""
    from flexdesign.fmu.validate import simulate_fmu_file

    closed = simulate_fmu_file(export("closed-loop", 3, "me", "continuous"), duration=2.0,
                               output_interval=0.01)
    result = cosimulate_continuous(export("plant", 3, "me"),
                                   export("controller", 3, "me", "continuous"), params,
                                   duration=2.0, step=5e-4)
    theta = np.interp(closed.time, result.time, result["theta"])
    assert np.max(np.abs(theta - closed["theta"])) <= 1e-4
    np.testing.assert_allclose(np.interp(closed.time, result.time, result["theta_d"]),
                               closed["theta_d"], atol=1e-12)


# -- the RK4 master on two small systems with a known answer -------------------------------------

def _first_order_pair(feedthrough: float):
    """Plant dx/dt = -x + u, y = x + feedthrough*u; stateless controller u = K (r - y)."""
    import casadi as ca

    from flexdesign.system import SymbolicSystem, Variable

    t, x, u = ca.SX.sym("t"), ca.SX.sym("x"), ca.SX.sym("u")
    plant = SymbolicSystem("lag", "first-order lag", t, x, u, ca.SX(0, 1), -x + u,
                           x + feedthrough * u, (Variable("x", "", "state", 0.0),),
                           (Variable("u", "", "input", 0.0),), (),
                           (Variable("y", "", "output"),))
    tc, y, r, k = ca.SX.sym("t"), ca.SX.sym("y"), ca.SX.sym("r"), ca.SX.sym("K")
    ctrl = SymbolicSystem("pctrl", "proportional controller", tc, ca.SX(0, 1),
                          ca.vertcat(y, r), k, ca.SX(0, 1), k * (r - y), (),
                          (Variable("y", "", "measurement", 0.0),
                           Variable("r", "", "reference", 0.0)),
                          (Variable("K", "", "gain", 2.0, 0.0, None, True),),
                          (Variable("u", "", "command"),))
    return plant, ctrl


def test_rk4_master_matches_analytic_closed_loop(tmp_path):
    from flexdesign.fmu.export import export_fmu

    plant, ctrl = _first_order_pair(0.0)
    p = export_fmu(plant, tmp_path / "lag.fmu")
    c = export_fmu(ctrl, tmp_path / "pctrl.fmu")
    result = run_master(p, c, sources=lambda t: {"r": np.ones_like(t)}, duration=2.0,
                        step=1e-3, controller_start_values={"K": 3.0})
    expected = 3.0 / 4.0 * (1.0 - np.exp(-4.0 * result.time))
    np.testing.assert_allclose(result["y"], expected, rtol=0, atol=1e-10)
    np.testing.assert_allclose(result["u"], 3.0 * (1.0 - expected), rtol=0, atol=1e-9)
    with pytest.raises(ParameterError, match="neither wired nor given by sources"):
        run_master(p, c, sources=lambda t: {}, duration=0.1, step=1e-3)


def test_rk4_master_detects_algebraic_loop(tmp_path):
    from flexdesign.fmu.export import export_fmu

    plant, ctrl = _first_order_pair(0.5)
    p = export_fmu(plant, tmp_path / "lag.fmu")
    c = export_fmu(ctrl, tmp_path / "pctrl.fmu")
    with pytest.raises(ParameterError, match="algebraic loop: plant output y depends directly"):
        run_master(p, c, sources=lambda t: {"r": np.ones_like(t)}, duration=0.1, step=1e-3)
