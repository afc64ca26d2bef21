"""SSP export: the plant and controller CS FMUs, wired, with the parameter set, in one file."""

from __future__ import annotations

import numpy as np
import pytest
from fmpy.ssp.simulation import simulate_ssp
from fmpy.ssp.ssd import read_ssd, read_ssv

from flexdesign.errors import ParameterError
from flexdesign.fmu.cosim import PLANT_CONTROLLER
from flexdesign.fmu.ssp import SSV_MEMBER, export_ssp, read_ssp, simulate_ssp_file
from flexdesign.simulate import simulate

pytestmark = pytest.mark.slow  # the quick subset is -m "not slow"

CHECKED = {"k_m": 0.1, "gamma_1": 0.1}


@pytest.fixture(scope="module")
def ssp(params, tmp_path_factory):
    return export_ssp(params, tmp_path_factory.mktemp("ssp") / "closed-loop.ssp", stop_time=2.0)


def test_ssp_passes_fmpy_schema_validation(ssp):
    ssd = read_ssd(str(ssp), validate=True)
    read_ssv(str(ssp), SSV_MEMBER, validate=True)
    assert sorted(c.name for c in ssd.system.elements) == ["controller", "plant"]
    assert len(ssd.system.connections) == len(PLANT_CONTROLLER)


def test_ssp_content(ssp, params):
    system = read_ssp(ssp)
    assert system.components == {"plant": "resources/plant.fmu",
                                 "controller": "resources/controller.fmu"}
    assert system.connections == PLANT_CONTROLLER
    assert system.parameters["controller"]["k"] == params.controller.k
    assert system.parameters["plant"]["J_h"] == params.plant.J_h
    assert "noise_seed" in system.parameters["controller"]
    assert not any(name.startswith("modal_") for name in system.parameters["plant"])  # derived
    assert system.stop_time == 2.0


def test_package_master_reading_the_ssp_reproduces_the_loop(ssp, params):
    result = simulate_ssp_file(ssp, duration=10.0)
    ref = simulate(params, duration=10.0)
    n = ref.t.size
    assert np.max(np.abs(result["plant.theta"][:n] - ref["theta"])) <= 1e-9
    np.testing.assert_array_equal(result["plant.theta"][:n], ref["theta"])


def test_fmpy_ssp_runner_gives_the_loop_with_one_more_sample_of_delay(ssp, params):
    """FMPy's runner steps both FMUs with the previous step's outputs (Jacobi) and labels each
    row with the start of its step: it is the in-process loop with computation delay 1."""
    parameter_set = read_ssv(str(ssp), SSV_MEMBER)
    for p in parameter_set.parameters:
        name = p.name.removeprefix("controller.")
        if name in CHECKED:
            p.value = repr(CHECKED[name])
    rows = simulate_ssp(str(ssp), stop_time=5.0, step_size=1e-3, parameter_set=parameter_set)
    ref = simulate(params.with_overrides({"controller": CHECKED,
                                          "sensors": {"computation_delay": 1}}), duration=5.0)
    n = min(rows.size, ref.t.size) - 1
    np.testing.assert_array_equal(rows["plant.theta"][:n], ref["theta"][1:n + 1])


def test_ssp_rejects_bad_suffix(params, tmp_path):
    with pytest.raises(ParameterError, match=r"^out: must end in \.ssp, got '.*x\.zip'$"):
        export_ssp(params, tmp_path / "x.zip")
