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
