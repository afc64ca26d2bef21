"""Laws a new user might write wrong (issue 26): each file of ``laws_broken/`` goes through the
command line and gets the exit code and the message its ``EXPECTED`` says, never a traceback."""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path

import pytest

from flexdesign.cli import main
from flexdesign.closedloop import (
    COMMON_SIGNALS,
    MEASURED_SIGNALS,
    loop_names,
    plant_system,
    sampled_loop,
)
from flexdesign.controllers import LAWS, get_law
from flexdesign.controllers.base import RESERVED
from flexdesign.errors import ParameterError
from flexdesign.params import load_params, load_preset

BROKEN = Path(__file__).resolve().parent / "laws_broken"
EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def _module(path: Path):
    spec = importlib.util.spec_from_file_location(f"broken_{path.stem}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _law_class(module) -> str:
    return next(n for n, v in vars(module).items() if isinstance(v, type)
                and v.__module__ == module.__name__)


def _config(tmp_path: Path, path: Path, extra: str = "") -> Path:
    module = _module(path)
    cfg = tmp_path / f"{path.stem}.toml"
    cfg.write_text(f'[controller]\nlaw = "{path}:{_law_class(module)}"\n'
                   + getattr(module, "CONFIG", "") + extra)
    return cfg


@pytest.mark.parametrize("path", sorted(BROKEN.glob("*.py")), ids=lambda p: p.stem)
def test_a_broken_law_gets_its_exit_code_and_message(path, tmp_path, capsys):
    command, code, pattern = _module(path).EXPECTED
    got = main([command, "--config", str(_config(tmp_path, path)), "--modes", "3"])
    out = capsys.readouterr()
    assert got == code, out.out + out.err
    assert "Traceback" not in out.out + out.err
    assert re.search(pattern, out.err if code == 2 else out.out), out.out + out.err


def test_the_voltage_bound_is_the_drives_limit_when_it_has_one(tmp_path, capsys):
    cfg = _config(tmp_path, BROKEN / "huge_voltage.py", "[drive]\nu_max = 10.0\n")
    assert main(["check", "--config", str(cfg), "--modes", "3"]) == 1
    out = capsys.readouterr().out
    assert "dwell (t = 2.5 s): the law's voltage is 1e+09 V, beyond the drive's limit " \
           "drive.u_max = 10 V" in out


@pytest.mark.parametrize("config", [EXAMPLES / "checked_gains.toml",
                                    EXAMPLES / "controllers" / "pid_notch.toml",
                                    EXAMPLES / "controllers" / "lqg.toml"], ids=lambda p: p.stem)
def test_sane_laws_have_consistent_points_and_the_check_says_what_it_cannot_see(config):
    from flexdesign.analysis.check import check_stability

    result = check_stability(load_params(config), modes=3)
    assert result.point_failures == () and result.passed, result.summary()
    text = result.summary()
    assert "operating points: dwell (t = 2.5 s) u = 0 V (holding 0 V); peak_velocity" in text
    assert "`flexdesign run` simulates the whole move" in text


def test_a_law_that_fails_only_along_the_trajectory_is_refused_by_run(tmp_path, capsys):
    cfg = _config(tmp_path, BROKEN / "nan_late.py")
    assert main(["run", "--config", str(cfg), "--out", str(tmp_path / "run"),
                 "--duration", "10.5"]) == 1
    assert "diverged at t = 10.0010 s: u = nan" in capsys.readouterr().err


# -- item 5: the names a law must not take, derived from the loop's tables ------------------------

def test_every_name_of_the_loops_tables_is_reserved():
    """Real loops of several structures: each table's names are in loop_names()."""
    taken = set(loop_names())
    base = load_preset()
    variants = [
        {},
        {"friction": {"model": "lugre"}, "drive": {"tau_e": 2e-3, "u_max": 12.0},
         "sensors": {"gauge_filter_hz": 50.0, "gauge_adc_bits": 10, "computation_delay": 3},
         "link": {"modes": 5}},
        {"trajectory": {"shaper": "zvd", "shaper_frequency_hz": 2.4, "shaper_damping": 0.1}},
    ]
    for change in variants:
        params = base.with_overrides(change)
        loop = sampled_loop(params, ideal=False)
        config = dict(params.controller.values)
        own = ({q.symbol for q in loop.law.parameter_table(config)}
               | {st.name for st in loop.law.state_table(config)} | {s.name for s in loop.law.signals})
        for table in (loop.states, loop.parameters, loop.signals, loop.inputs):
            names = {v.name for v in table} - own
            assert names <= taken, names - taken
        ps = plant_system(params)
        assert {v.name for v in ps.inputs + ps.outputs} <= taken
    assert {v.name for v in COMMON_SIGNALS + MEASURED_SIGNALS} <= taken
    # the names the FMUs add to the loop's are the law interface's reserved ones
    from flexdesign.fmu.model import TIME_NAME, U_APPLIED, U_HOLD
    assert {TIME_NAME, U_APPLIED.name, U_HOLD.name, "stick_band_upper",
            "stick_band_lower"} <= RESERVED <= taken
    # a law's own names are not the loop's: every built-in law and the example user law load
    for name in LAWS:
        get_law(name)
    assert not {"K_p", "x_int", "shaper_t_4", "x_q_13"} & taken


def test_a_state_named_like_a_plant_state_is_refused_when_it_enters_a_loop(tmp_path):
    law = tmp_path / "law.py"
    law.write_text((BROKEN / "drifting_state.py").read_text().replace('"x_clock"', '"x_theta_dot"'))
    cfg = tmp_path / "c.toml"
    cfg.write_text(f'[controller]\nlaw = "{law}:DriftingState"\n')
    with pytest.raises(ParameterError, match=r"law\.py: law 'drifting_state': state name "
                                             r"'x_theta_dot' clashes with a plant state"):
        sampled_loop(load_params(cfg))


# -- item 4: a parameter the equations do not use ---------------------------------------------------

def test_an_unused_parameter_is_warned_about_kept_in_the_fmus_and_not_tuned(tmp_path, capsys):
    from flexdesign.analysis.tune_spec import default_tune_spec
    from flexdesign.controllers.base import UnusedParameterWarning
    from flexdesign.fmu.model import sampled_closed_loop, sampled_controller

    path = tmp_path / "law.py"  # a file of its own: loaded (and warned about) afresh
    path.write_text((BROKEN / "unused_parameter.py").read_text())
    cfg = tmp_path / "c.toml"
    cfg.write_text(f'[controller]\nlaw = "{path}:UnusedParameter"\n')
    with pytest.warns(UnusedParameterWarning, match=r"law\.py: law 'unused_parameter': "
                                                     r"parameter\(s\) K_i not used by its equations"):
        params = load_params(cfg)
    # a dead dimension: not in the default search, refused in a spec
    assert [v.key for v in default_tune_spec(params).variables] == ["controller.K_p",
                                                                    "controller.K_d"]
    spec = tmp_path / "spec.toml"
    spec.write_text("[variables.controller.K_i]\nlow = 0.1\nhigh = 10.0\n")
    assert main(["tune", "--config", str(cfg), "--spec", str(spec), "--out",
                 str(tmp_path / "tune")]) == 2
    assert "spec.toml: variables.controller.K_i: law 'unused_parameter' does not use it in its " \
           "equations: a dead dimension of the search" in capsys.readouterr().err
    assert not (tmp_path / "tune").exists()
    # every parameter of the law is a parameter of the FMUs that hold the law, and only of those
    loop = sampled_loop(params, ideal=False)
    for model in (sampled_closed_loop(loop), sampled_controller(loop)):
        assert {"K_p", "K_d", "K_i"} <= {v.name for v in model.parameters}
    from flexdesign.fmu.model import sampled_plant
    assert "K_i" not in {v.name for v in sampled_plant(loop).parameters}


# -- item 8: the law writer's doc ---------------------------------------------------------------------

DOC = (Path(__file__).resolve().parents[2] / "docs" / "controllers.md").read_text()
PROSE = " ".join(DOC.split())  # the doc's text with its line breaks as spaces


def test_the_doc_lists_every_rule_a_parameter_takes():
    from flexdesign.controllers.base import _RULES

    table = DOC.split("## The rules of a parameter", 1)[1].split("\n## ", 1)[0]
    assert re.findall(r"^\| `(\w+)`", table, re.M)[1:] == list(_RULES)  # after the header


def test_the_docs_python_example_runs_and_its_signs_hold(capsys, monkeypatch):
    """The example as printed, and the signs the doc states (the dwell model's damping with a
    strain-rate gain of each sign, a positive pulse's response)."""
    import numpy as np
    import scipy.linalg

    from flexdesign.closedloop import dwell_model

    monkeypatch.chdir(Path(__file__).resolve().parents[2])
    code = re.search(r"\*\*The same in Python\*\*.*?```python\n(.*?)```", DOC, re.S).group(1)
    exec(compile(code, "docs/controllers.md", "exec"), {})  # noqa: S102 - the doc's own example
    out = capsys.readouterr().out
    assert "PASSED" in out and "pid_notch " in out
    params = load_preset()
    m = dwell_model(params, modes=3, outputs=("theta", "w0pp", "w_tip", "w0pp_dot"))
    a, b = m.A, m.B[:, [0]]
    n = a.shape[0]
    pulse = scipy.linalg.expm(np.block([[a, b], [np.zeros((1, n + 1))]]) * 0.02)[:n, n]
    theta, w0pp, w_tip, _ = m.C @ pulse
    assert theta > 0 and w0pp < 0 and w_tip < 0
    assert f"theta +{theta:.2g} rad, w0pp {w0pp:.2g} 1/m" in PROSE

    def least_damping(k_s):
        lam = np.linalg.eigvals(a + b @ (k_s * params.plant.EI * m.C[[3]]))
        osc = lam[np.abs(lam.imag) > 1]
        return float(np.min(-osc.real / np.abs(osc)))

    assert least_damping(0.05) > least_damping(0.0) > 0 > least_damping(-0.05)
    assert (f"{least_damping(0.0):.4f} without it, {least_damping(0.05):.4f} with K_s = 0.05 s "
            f"and {least_damping(-0.05):.2f}") in PROSE
