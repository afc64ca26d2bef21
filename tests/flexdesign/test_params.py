"""Parameter sets: preset values, overrides, and every bad-input rule."""

import math

import pytest

from flexdesign.errors import ParameterError
from flexdesign.params import load_params, load_preset, preset_names


def test_preset_carries_the_paper_tables():
    p = load_preset("erfanian2009")
    assert (p.plant.J_h, p.plant.EI, p.plant.F_C, p.plant.F_SC, p.plant.F_V) == \
        (0.28, 6.50, 5.47, 0.73, 0.96)
    c = p.controller
    assert (c.Lambda, c.k, c.k_m, c.k_r, c.K_r, c.T, c.k_D) == (1e-7, 5.0, 0.87, 55.4, 0.97, 0.01, 1.15)
    assert (c.Gamma.J_h, c.Gamma.EI, c.Gamma.F_C, c.Gamma.F_SC, c.Gamma.F_V) == \
        (6.38e-3, 5.87, 11.48, 0.45, 1.28)
    assert (c.gamma_1, c.gamma_2, p.plant.theta_dot_s) == (0.01, 0.01, 0.1)
    assert (p.trajectory.t_m, p.trajectory.t_f, p.trajectory.R) == (2.0, 3.0, math.pi / 2)
    assert (p.sensors.sample_rate, p.sensors.encoder_ppr, p.sensors.gear_ratio) == (1000.0, 400, 37.0)
    assert (p.link.f_1, p.link.f_2, p.link.thickness) == (2.5, 36.2, 1.1e-3)
    assert p.sensors.encoder_resolution == pytest.approx(2 * math.pi / (400 * 4 * 37))
    assert "erfanian2009" in preset_names()


def _write(tmp_path, text):
    path = tmp_path / "user.toml"
    path.write_text(text)
    return path


def test_user_toml_overrides_a_subset(tmp_path):
    p = load_params(_write(tmp_path, "[controller]\nk_m = 0.5\n[controller.Gamma]\nF_C = 2\n"))
    assert p.controller.k_m == 0.5
    assert p.controller.Gamma.F_C == 2.0
    assert p.controller.k == 5.0  # untouched
    assert p.plant.EI == 6.5


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("[plant]\nEI = 0\n", r"plant\.EI: must be > 0"),
        ("[plant]\nEI = -6.5\n", r"plant\.EI: must be > 0"),
        ("[plant]\nJ_h = 0.0\n", r"plant\.J_h: must be > 0"),
        ("[controller]\nT = 0\n", r"controller\.T: must be > 0"),
        ("[controller]\nk = -1\n", r"controller\.k: must be > 0"),
        ("[controller]\nk_m = 0\n", r"controller\.k_m: must be > 0"),
        ("[controller]\nk_D = 0\n", r"controller\.k_D: must be > 0"),
        ("[controller.Gamma]\nEI = -1\n", r"controller\.Gamma\.EI: must be >= 0"),
        ("[plant]\nF_C = nan\n", r"plant\.F_C: must not be NaN, got nan"),
        ("[controller]\nkk = 1\n", r"controller\.kk: unknown key \(did you mean 'k'\?\)"),
        ("[plannt]\nEI = 1\n", r"\[plannt\]: unknown section \(did you mean \[plant\]\?\)"),
        ("[controller]\nk = \"five\"\n", r"controller\.k: must be a number, got 'five'"),
        ("[controller]\nk = true\n", r"controller\.k: must be a number, got True"),
        ("[sensors]\nencoder_ppr = 400.5\n", r"sensors\.encoder_ppr: must be an integer >= 1"),
        ("[controller]\nregressor_velocity = \"fast\"\n",
         r"controller\.regressor_velocity: must be one of actual, reference, desired, got 'fast'"),
        ("[trajectory]\nt_m = 4\n", r"trajectory\.t_f: must be > trajectory\.t_m"),
        ("[plant]\nzeta = 1.5\n", r"plant\.zeta: must satisfy 0 <= value < 1"),
        ("[link]\nlength = 0.3\n", r"link\.length, link\.tip_mass: set both or neither"),
        ("[link]\nlength = -0.3\ntip_mass = 1.0\n", r"link\.length: must be > 0"),
        ("[link]\nlength = 0.3\ntip_mass = -1.0\n", r"link\.tip_mass: must be >= 0"),
        ("[plant]\nEI = inf\n", r"plant\.EI: must be finite, got inf"),
        ("[controller]\nGamma = 3\n", r"controller\.Gamma: expected a table"),
        ("[plant\nEI = 1\n", r"not valid TOML"),
        ("preset = \"nope\"\n", r"preset: unknown preset 'nope'"),
    ],
)
def test_bad_input_names_the_key_and_the_rule(tmp_path, text, match):
    with pytest.raises(ParameterError, match=match):
        load_params(_write(tmp_path, text))


def test_missing_config_file_is_a_parameter_error(tmp_path):
    with pytest.raises(ParameterError, match="cannot read"):
        load_params(tmp_path / "missing.toml")


def test_with_overrides_validates_too():
    with pytest.raises(ParameterError, match=r"controller\.T: must be > 0"):
        load_preset().with_overrides({"controller": {"T": -0.01}})


def test_explicit_link_geometry_skips_calibration(tmp_path):
    from flexdesign.plant import build_plant

    p = load_params(_write(tmp_path, "[link]\nlength = 0.5\ntip_mass = 1.0\n"))
    plant = build_plant(p)
    assert plant.calibration.length == 0.5
    assert plant.calibration.tip_mass == 1.0
