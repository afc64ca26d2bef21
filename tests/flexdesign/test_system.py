"""SymbolicSystem tables and vectors."""

import dataclasses

import numpy as np
import pytest

from flexdesign.closedloop import closed_loop_system, plant_system
from flexdesign.errors import ParameterError
from flexdesign.params import load_preset


def test_vectors_by_name_and_errors():
    system = plant_system(load_preset())
    u = system.input_vector({"u": 3.0})
    assert u[0] == 3.0 and u[1] == 0.0
    p = system.parameter_vector({"EI": 7.0})
    assert p[system.index("EI")[1]] == 7.0
    with pytest.raises(ParameterError, match="inputs: unknown name 'EI'"):
        system.input_vector({"EI": 1.0})
    with pytest.raises(ParameterError, match="parameters: unknown name 'u'"):
        system.parameter_vector({"u": 1.0})
    with pytest.raises(ParameterError, match=r"parameters\.EI: -1\.0 is outside the admissible range"):
        system.parameter_vector({"EI": -1.0})
    with pytest.raises(ParameterError, match=r"inputs\.u: nan is outside"):
        system.input_vector({"u": float("nan")})
    with pytest.raises(KeyError, match="no variable named 'nope'"):
        system.index("nope")


def test_closed_loop_tables_match_the_expressions():
    system = closed_loop_system(load_preset())
    assert system.x.numel() == len(system.states) == 8 + 7
    names = [v.name for v in system.parameters]
    for key in ("J_h", "EI", "F_C", "k", "k_m", "k_D", "T", "Gamma_F_C", "t_m", "R"):
        assert key in names
    assert all(v.unit is not None and v.description for v in system.parameters)
    # every nominal value is admissible under its own range
    assert all(v.admits(v.value) for v in system.parameters)


def test_replace_gets_a_fresh_function_cache():
    system = plant_system(load_preset())
    f = system.function()
    other = dataclasses.replace(system, ode=2 * system.ode)
    g = other.function()
    assert g is not f
    dx_f, _ = f(0, np.ones(system.x.numel()) * 0.01, [1.0, 0.0], system.p0)
    dx_g, _ = g(0, np.ones(system.x.numel()) * 0.01, [1.0, 0.0], system.p0)
    np.testing.assert_allclose(np.asarray(dx_g), 2 * np.asarray(dx_f))
