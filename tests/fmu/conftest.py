"""Session fixtures of the FMU tests: FMUs are exported once per session."""

from __future__ import annotations

from pathlib import Path

import casadi as ca
import pytest

from flexdesign.params import load_params
from flexdesign.system import SymbolicSystem, Variable
from fmu.export import KINDS, export_fmu, export_kind


def make_toy_system() -> SymbolicSystem:
    """Damped oscillator with Coulomb friction tracking a square-wave reference (fmod of time).

    State order: pos, vel.  Knows nothing about the flexible arm; exercises time dependence,
    ``if_else``, parameter ranges with exclusive minima, one input and three outputs.
    """
    t = ca.SX.sym("t")
    x = ca.SX.sym("x", 2)
    u = ca.SX.sym("u", 1)
    p = ca.SX.sym("p", 3)
    ref = ca.if_else(ca.fmod(t, 4.0) < 2.0, 1.0, -1.0)
    friction = p[2] * ca.tanh(x[1] / 1e-2)
    ode = ca.vertcat(x[1], -p[0] * (x[0] - ref) - p[1] * x[1] + u[0] - friction)
    out = ca.vertcat(x[0], ref, x[0] - ref)
    return SymbolicSystem(
        "toy", "damped oscillator with Coulomb friction", t, x, u, p, ode, out,
        (Variable("pos", "m", "position", 0.5), Variable("vel", "m/s", "velocity", 0.0)),
        (Variable("F", "N", "external force", 0.0, -100.0, 100.0),),
        (Variable("k", "N/m", "stiffness", 4.0, 0.0, None, True),
         Variable("c", "N.s/m", "damping", 0.5, 0.0, 10.0),
         Variable("F_c", "N", "Coulomb friction level", 0.1, 0.0, 5.0)),
        (Variable("y_pos", "m", "position"), Variable("y_ref", "m", "reference"),
         Variable("y_err", "m", "tracking error")),
    )


@pytest.fixture(scope="session")
def params():
    return load_params(None)


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("fmus")


@pytest.fixture(scope="session")
def toy() -> SymbolicSystem:
    return make_toy_system()


@pytest.fixture(scope="session")
def toy_fmu(toy, fmu_dir) -> Path:
    return export_fmu(toy, fmu_dir / "toy.fmu", reference_duration=4.0)


@pytest.fixture(scope="session")
def fmus(params, fmu_dir) -> dict[str, Path]:
    """The three project FMUs from the default preset, by kind."""
    return {kind: export_kind(kind, params, fmu_dir / f"{kind}.fmu") for kind in KINDS}


@pytest.fixture(scope="session")
def systems(params) -> dict[str, SymbolicSystem]:
    from flexdesign import closedloop

    return {kind: getattr(closedloop, builder)(params) for kind, builder in KINDS.items()}
