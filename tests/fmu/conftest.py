"""Session fixtures of the FMU tests: every variant is exported once per session.

Binaries are compiled once per model structure and FMI version (cached by ``flexdesign.fmu.build``), so the
Model Exchange and Co-Simulation FMUs of one model share a compilation.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import casadi as ca
import pytest

from flexdesign.fmu.export import export_fmu, export_kind
from flexdesign.params import load_params
from flexdesign.system import SymbolicSystem, Variable

#: Length of the reference shipped by the session's exports [s] (tests run their own).
SHIPPED = 2.0
#: The paper's parameters with exact measurements (the issue's ideal-sensor checks).
IDEAL = {"sensors": {"ideal": True}}
#: A drive of the rig's kind on the preset: a 12 V limit, a 1 ms lag, the paper's 1 kHz gauge
#: filter -- parameters and a state the preset's FMUs do not have, so that a binary whose table
#: starts one elsewhere than its description (``u_max`` at inf: no clip) shows in the tests of
#: tables and start values that run over the configs of :data:`CONFIGS`.
#: On the gains of ``examples/checked_gains.toml``, which keep their margins with the lag (the
#: paper's diverge with it, at once in continuous timing).
DRIVE = {**tomllib.loads((Path(__file__).resolve().parents[2] / "examples"
                          / "checked_gains.toml").read_text()),
         "drive": {"tau_e": 1e-3, "u_max": 12.0}, "sensors": {"gauge_filter_hz": 1000.0}}
#: The configurations the table and start-value tests run over (overrides of the preset, by id).
CONFIGS = {"preset": None, "drive": DRIVE}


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
def export(params, fmu_dir):
    """``export(kind, fmi_version=2, interface="cs", timing="sampled", overrides=None)`` -> the
    FMU file, exported once per session and set of arguments (a loop that diverges within the
    shipped reference is exported with its reference up to the divergence)."""
    cache: dict[tuple, Path] = {}

    def get(kind: str, fmi_version: int = 2, interface: str = "cs", timing: str = "sampled",
            overrides: dict | None = None) -> Path:
        key = (kind, fmi_version, interface, timing, repr(overrides))
        if key not in cache:
            p = params.with_overrides(overrides) if overrides else params
            name = f"{kind}_{fmi_version}{interface}_{timing}_{len(cache)}.fmu"
            cache[key] = export_kind(kind, p, fmu_dir / name, fmi_version=fmi_version,
                                     interface=interface, timing=timing,
                                     reference_duration=SHIPPED, until_divergence=True)
        return cache[key]

    return get
