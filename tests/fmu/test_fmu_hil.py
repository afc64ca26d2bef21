"""The HIL-style loop (:mod:`flexdesign.fmu.hil`): the exported C controller, host build loaded
with ctypes, in closed loop with the plant FMU at 1 kHz reproduces ``flexdesign run`` (Δθ = 0 in
double); and the library's run-time interface through the same ctypes binding (parameters with
their range check, reset)."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from flexdesign.closedloop import sampled_loop
from flexdesign.fmu.hil import CController, hil_run
from flexdesign.fmu.standalone import build_host, export_c, state_starts
from flexdesign.simulate import simulate

pytestmark = pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None,
                                reason="no C compiler")
#: Length of the HIL run: the first move and the start of its dwell (the hub sticks there).
DURATION = 3.0


@pytest.fixture(scope="module")
def library(params, tmp_path_factory):
    lib = export_c(params, tmp_path_factory.mktemp("hil") / "controller-c", duration=0.2)
    return lib, build_host(lib.folder, target="shared")


@pytest.mark.slow
def test_hil_loop_with_the_plant_fmu_reproduces_run(params, export, library):
    lib, so = library
    hil = hil_run(params, so, export("plant"), duration=DURATION)
    run = simulate(params, duration=DURATION)
    assert hil.t.size == run.t.size == 3000
    np.testing.assert_array_equal(hil["theta"], run["theta"])  # Δθ = 0
    np.testing.assert_array_equal(hil["u"], run["u"])
    np.testing.assert_array_equal(hil["w_tip"], run["w_tip"])
    assert np.max(np.abs(run["theta"])) > 1.0  # the arm moved through most of the first move


def test_runtime_parameters_range_check_and_reset(params, library):
    lib, so = library
    model = lib.model
    loop_law_starts = state_starts(params, sampled_loop(params))
    c = CController(so, model, real="double",
                    n_params=len(model.parameters) + len(loop_law_starts))
    names = [v.name for v in model.parameters] + [v.name for v in loop_law_starts.values()]
    defaults = c.default_params()
    assert defaults[names.index("k")] == 5.0  # the preset's sliding-surface gain
    # the adaptive law's initial estimates are run-time parameters too
    assert "initial_estimates_F_C" in names
    readings = np.loadtxt(lib.folder / "trace.csv", delimiter=",", skiprows=1)[:50]
    first = [c.step(r) for r in readings]
    c.reset()
    assert [c.step(r) for r in readings] == first  # reset: the same samples again
    bad = list(defaults)
    bad[names.index("velocity_cutoff")] = -1.0    # a cut-off must not be negative
    assert c.set_params(bad) == names.index("velocity_cutoff") + 1
    bad[names.index("velocity_cutoff")] = defaults[names.index("velocity_cutoff")]
    bad[names.index("initial_estimates_F_C")] = float("nan")
    assert c.set_params(bad) == names.index("initial_estimates_F_C") + 1
    stiffer = list(defaults)
    stiffer[names.index("k")] = 10.0
    assert c.set_params(stiffer) == 0
    c.reset()
    assert [c.step(r) for r in readings] != first  # the new gain acts
