"""Uncertainty specs: validation names the key and the rule; sampling per (seed, run index)."""

import math

import numpy as np
import pytest

from flexdesign.cli import main
from flexdesign.errors import ParameterError
from flexdesign.params import load_preset
from flexdesign.plant import build_plant
from flexdesign.uncertainty import load_uncertainty, parse_uncertainty, run_seeds

BASE = load_preset()


def _spec(**tables):
    return parse_uncertainty({"runs": 400, "seed": 3, **tables}, BASE)


def test_draws_stay_in_their_support_and_follow_the_weights():
    spec = _spec(
        plant={"F_C": {"distribution": "uniform", "relative": True, "low": 0.8, "high": 1.2},
               "F_V": {"distribution": "normal", "std": 0.2, "low": 0.7, "high": 1.0},
               "zeta_3": {"distribution": "lognormal", "median": 0.02, "sigma": 0.8,
                          "high": 0.1}},
        sensors={"velocity_estimator": {"distribution": "choice", "values": ["exact", "difference"],
                                        "weights": [1, 3]}},
        link={"modes": {"distribution": "choice", "values": [3, 5]}})
    runs = spec.runs_overrides()
    f_c = np.array([r["plant.F_C"] for r in runs])
    assert f_c.min() >= 0.8 * 5.47 and f_c.max() < 1.2 * 5.47
    assert abs(f_c.mean() - 5.47) < 0.05 * 5.47
    f_v = np.array([r["plant.F_V"] for r in runs])
    assert f_v.min() >= 0.7 and f_v.max() <= 1.0
    zeta = np.array([r["plant.zeta_3"] for r in runs])
    assert zeta.max() <= 0.1 and zeta.min() > 0 and abs(np.median(zeta) - 0.02) < 0.005
    exact = np.mean([r["sensors.velocity_estimator"] == "exact" for r in runs])
    assert abs(exact - 0.25) < 0.06                 # 4.3 standard errors at n = 400
    assert {r["link.modes"] for r in runs} == {3, 5}
    assert all(isinstance(r["link.modes"], int) for r in runs)


def test_a_run_depends_only_on_the_master_seed_and_its_index():
    spec = _spec(plant={"F_C": {"distribution": "uniform", "low": 4.0, "high": 6.0}})
    assert spec.sample(17) == spec.sample(17)
    assert spec.runs_overrides(30)[17] == spec.with_options(runs=20).sample(17)
    assert spec.sample(17) != spec.sample(18)
    assert spec.with_options(seed=4).sample(17) != spec.sample(17)
    _, noise = run_seeds(3, 17)
    assert spec.sample(17)["sensors.noise_seed"] == noise and 0 <= noise < 2**32
    fixed = parse_uncertainty({"noise": "fixed", "plant": {"F_C": {"distribution": "uniform",
                                                                   "low": 4.0, "high": 6.0}}}, BASE)
    assert "sensors.noise_seed" not in fixed.sample(0)


def test_a_relative_payload_uses_the_calibrated_nominal_and_keeps_the_length():
    cal = build_plant(BASE).calibration
    spec = _spec(link={"tip_mass": {"distribution": "uniform", "relative": True, "low": 0.8,
                                    "high": 1.2}})
    run = spec.sample(0)
    assert run["link.length"] == cal.length
    assert 0.8 * cal.tip_mass <= run["link.tip_mass"] < 1.2 * cal.tip_mass
    assert spec.distributions[0].nominal == cal.tip_mass


@pytest.mark.parametrize("tables, match", [
    ({"plant": {"F_X": {"distribution": "uniform", "low": 1, "high": 2}}},
     r"plant\.F_X: unknown key \(did you mean 'plant\.F_V'\?\)"),
    ({"plant": {"F_C": {"distribution": "normal", "std": 0.0, "low": 0}}},
     r"plant\.F_C\.std: must be > 0, got"),
    ({"plant": {"F_C": {"distribution": "normal", "std": 1.0}}},
     r"plant\.F_C: normal without truncation reaches low = -inf, outside the admissible "
     r"range \[0, inf\)"),
    ({"plant": {"zeta_3": {"distribution": "uniform", "low": 0.5, "high": 1.5}}},
     r"plant\.zeta_3: uniform reaches high = 1\.5, outside the admissible range \[0, 1\)"),
    ({"plant": {"F_C": {"distribution": "uniform", "low": 6, "high": 5}}},
     r"plant\.F_C: uniform needs low < high"),
    ({"plant": {"F_C": {"distribution": "lognormal", "sigma": -1}}},
     r"plant\.F_C\.sigma: must be > 0, got"),
    ({"plant": {"F_C": {"distribution": "gauss", "std": 1}}},
     r"plant\.F_C\.distribution: must be one of uniform, normal, lognormal, choice, got"),
    ({"plant": {"F_C": {"distribution": "uniform", "low": 1, "high": 2, "std": 1}}},
     r"plant\.F_C: uniform takes low, high \(and relative\), not std"),
    ({"link": {"modes": {"distribution": "uniform", "low": 3, "high": 8}}},
     r"link\.modes: takes integers, so only distribution = \"choice\""),
    ({"link": {"modes": {"distribution": "choice", "values": [3, 13]}}},
     r"link\.modes: value 13 is not admissible \(link\.modes: must be an integer >= 1 and <= 12, got 13"),
    ({"sensors": {"velocity_estimator": {"distribution": "choice", "values": ["exakt"]}}},
     r"sensors\.velocity_estimator: value 'exakt' is not admissible"),
    ({"sensors": {"gauge_position": {"distribution": "uniform", "low": 0.0, "high": 0.5}}},
     r"sensors\.gauge_position: high 0\.5 is not admissible .*must be < the link length"),
    ({"sensors": {"noise_seed": {"distribution": "choice", "values": [1, 2]}}},
     r"sensors\.noise_seed: is derived per run"),
    ({"plant": {"F_C": {"distribution": "choice", "values": [1, 2], "weights": [1, -1]}}},
     r"plant\.F_C: weights must be finite numbers >= 0"),
    ({"rnus": 3, "plant": {"F_C": {"distribution": "uniform", "low": 1, "high": 2}}},
     r"rnus: unknown key \(did you mean 'runs'\?\)"),
    ({}, r"no distribution given"),
])
def test_bad_specs_name_the_key_and_the_rule(tables, match):
    with pytest.raises(ParameterError, match=match):
        parse_uncertainty(tables, BASE, source="spec.toml")


def test_bad_spec_exits_2_on_the_command_line(tmp_path, capsys):
    spec = tmp_path / "spec.toml"
    spec.write_text('runs = 4\n[plant.F_C]\ndistribution = "normal"\nstd = -0.5\nlow = 0.0\n')
    assert main(["robustness", "--uncertainty", str(spec), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "plant.F_C.std: must be > 0, got" in err and "Traceback" not in err
    spec.write_text("runs = 0\n[plant.F_C]\ndistribution = \"uniform\"\nlow = 1\nhigh = 2\n")
    assert main(["robustness", "--uncertainty", str(spec), "--out", str(tmp_path / "o")]) == 2
    assert "runs: must be an integer >= 1" in capsys.readouterr().err


def test_the_shipped_examples_are_valid():
    from pathlib import Path

    root = Path(__file__).parents[2] / "examples"
    for name in ("uncertainty.toml", "modelling_choices_uncertainty.toml"):
        spec = load_uncertainty(root / name, BASE)
        assert spec.runs >= 100 and spec.distributions
        assert all(math.isfinite(v) for r in spec.runs_overrides(5) for v in r.values()
                   if isinstance(v, float))


# -- correlated keys (a Gaussian copula) ---------------------------------------------------------

_PAIR = ('runs = 3000\nseed = 5\n[plant.F_C]\ndistribution = "normal"\nmean = 5.0\nstd = 0.1\n'
         'low = 4.0\nhigh = 6.0\n[plant.F_V]\ndistribution = "uniform"\nlow = 0.9\nhigh = 1.1\n')


def test_correlated_keys_keep_their_distributions_and_get_the_correlation():
    import tomllib

    from flexdesign.uncertainty import parse_uncertainty
    base = load_preset()
    independent = parse_uncertainty(tomllib.loads(_PAIR), base)
    correlated = parse_uncertainty(tomllib.loads(
        _PAIR + '[correlation]\nkeys = ["plant.F_C", "plant.F_V"]\n'
                'matrix = [[1.0, -0.8], [-0.8, 1.0]]\n'), base)
    a = np.array([[d["plant.F_C"], d["plant.F_V"]] for d in independent.runs_overrides()])
    b = np.array([[d["plant.F_C"], d["plant.F_V"]] for d in correlated.runs_overrides()])
    assert abs(np.corrcoef(a.T)[0, 1]) < 0.06                 # 3000 draws: |r| < 0.06 by chance
    # the normal's rank correlation with the uniform is 6/pi asin(rho/2) = -0.786 for rho -0.8
    from scipy.stats import spearmanr
    assert spearmanr(b[:, 0], b[:, 1]).statistic == pytest.approx(-0.786, abs=0.03)
    # each key keeps its own distribution: the first key's draws are the same numbers (to the
    # round-off of the normal's distribution function and its inverse)
    np.testing.assert_allclose(a[:, 0], b[:, 0], rtol=1e-12)
    assert b[:, 1].min() >= 0.9 and b[:, 1].max() <= 1.1
    assert np.mean(b[:, 1]) == pytest.approx(1.0, abs=0.005)


@pytest.mark.parametrize("table, message", [
    ('keys = ["plant.F_C"]\nmatrix = [[1.0]]', r"correlation.keys: must name two or more"),
    ('keys = ["plant.F_C", "plant.F_X"]\nmatrix = [[1, 0], [0, 1]]',
     r"correlation.keys: plant.F_X has no distribution in the spec"),
    ('keys = ["plant.F_C", "plant.F_V"]\nmatrix = [[1, 0.5], [0.4, 1]]',
     r"correlation.matrix: must be symmetric with ones on its diagonal"),
    ('keys = ["plant.F_C", "plant.F_V"]\nmatrix = [[1, 1], [1, 1]]',
     r"correlation.matrix: must be positive definite"),
    ('keys = ["plant.F_C", "plant.F_V"]\nmatrix = [[1, 0]]', r"correlation.matrix: must be 2 x 2"),
    ('keys = ["plant.F_C", "plant.F_V"]', r"correlation: must be a table with keys"),
])
def test_a_bad_correlation_table_names_the_rule(table, message):
    import tomllib

    from flexdesign.uncertainty import parse_uncertainty
    with pytest.raises(ParameterError, match=message):
        parse_uncertainty(tomllib.loads(_PAIR + "[correlation]\n" + table + "\n"), load_preset())
