"""Plant FMU + controller FMU through the fixed-step master reproduce the closed-loop FMU."""

from __future__ import annotations

import numpy as np
import pytest

from flexdesign.errors import ParameterError
from fmu.cosim import cosimulate, run_master
from fmu.validate import simulate_fmu_file

DURATION = 10.0     # s (covers moves and dwells in both directions)
STEP = 5e-4         # s, RK4 step of the master
THETA_TOL = 1e-4    # rad, max abs deviation from the closed-loop FMU (CVode)
U_TOL_P99 = 0.05    # V, 99th percentile of |delta u|
W0PP_TOL = 1e-3     # 1/m


@pytest.fixture(scope="module")
def closed_loop_run(fmus):
    return simulate_fmu_file(fmus["closed-loop"], duration=DURATION, output_interval=0.01)


def _deviation(ref, result, name):
    return np.abs(np.interp(ref.time, result.time, result[name]) - ref[name])


def test_cosimulation_reproduces_closed_loop_fmu(fmus, params, closed_loop_run):
    result = cosimulate(fmus["plant"], fmus["controller"], params, duration=DURATION, step=STEP)
    assert result.time[-1] == pytest.approx(DURATION)
    assert _deviation(closed_loop_run, result, "theta").max() <= THETA_TOL
    assert np.percentile(_deviation(closed_loop_run, result, "u"), 99) <= U_TOL_P99
    assert _deviation(closed_loop_run, result, "w0pp").max() <= W0PP_TOL
    np.testing.assert_allclose(np.interp(closed_loop_run.time, result.time, result["theta_d"]),
                               closed_loop_run["theta_d"], atol=1e-12)


def test_cosimulation_converges_with_step(fmus, params, closed_loop_run):
    coarse = cosimulate(fmus["plant"], fmus["controller"], params, duration=2.0, step=2e-3)
    fine = cosimulate(fmus["plant"], fmus["controller"], params, duration=2.0, step=1e-3)
    ref = closed_loop_run
    n = int(round(2.0 / 0.01)) + 1
    e_coarse = np.max(np.abs(np.interp(ref.time[:n], coarse.time, coarse["theta"])
                             - ref["theta"][:n]))
    e_fine = np.max(np.abs(np.interp(ref.time[:n], fine.time, fine["theta"]) - ref["theta"][:n]))
    assert e_fine < e_coarse


def test_cosimulation_gain_change_matches_closed_loop(fmus, params):
    ref = simulate_fmu_file(fmus["closed-loop"], duration=3.0, output_interval=0.01,
                            start_values={"k": 8.0})
    result = cosimulate(fmus["plant"], fmus["controller"], params, duration=3.0, step=STEP,
                        controller_start_values={"k": 8.0})
    assert _deviation(ref, result, "theta").max() <= THETA_TOL


def test_master_reports_missing_sources(fmus):
    with pytest.raises(ParameterError, match="neither wired nor given by sources"):
        run_master(fmus["plant"], fmus["controller"], sources=lambda t: {}, duration=0.01,
                   step=1e-3)


def test_master_rejects_bad_step(fmus):
    with pytest.raises(ParameterError, match="not a multiple of step"):
        run_master(fmus["plant"], fmus["controller"], sources=lambda t: {}, duration=0.0105,
                   step=1e-3)


# -- the master on two small systems with a known answer ------------------------------------------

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


def test_master_matches_analytic_closed_loop(tmp_path):
    from fmu.export import export_fmu

    plant, ctrl = _first_order_pair(0.0)
    p = export_fmu(plant, tmp_path / "lag.fmu")
    c = export_fmu(ctrl, tmp_path / "pctrl.fmu")
    result = run_master(p, c, sources=lambda t: {"r": np.ones_like(t)}, duration=2.0,
                        step=1e-3, controller_start_values={"K": 3.0})
    expected = 3.0 / 4.0 * (1.0 - np.exp(-4.0 * result.time))
    np.testing.assert_allclose(result["y"], expected, rtol=0, atol=1e-10)
    np.testing.assert_allclose(result["u"], 3.0 * (1.0 - expected), rtol=0, atol=1e-9)


def test_master_detects_algebraic_loop(tmp_path):
    from fmu.export import export_fmu

    plant, ctrl = _first_order_pair(0.5)
    p = export_fmu(plant, tmp_path / "lag.fmu")
    c = export_fmu(ctrl, tmp_path / "pctrl.fmu")
    with pytest.raises(ParameterError, match="algebraic loop: plant output y depends directly"):
        run_master(p, c, sources=lambda t: {"r": np.ones_like(t)}, duration=0.1, step=1e-3)
