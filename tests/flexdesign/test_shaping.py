"""Input shapers: impulses against their closed forms and the published EI fit, the shaped
reference in the loop, and a shaped move on the link's linear modal model."""

import math

import casadi as ca
import numpy as np
import pytest
import scipy.signal

from flexdesign.closedloop import parameter_values, sampled_loop
from flexdesign.errors import ParameterError
from flexdesign.params import load_preset
from flexdesign.plant import build_plant
from flexdesign.shaping import residual_vibration, shaper
from flexdesign.trajectory import reference, segments, shaped_reference_expressions

PARAMS = load_preset()


@pytest.mark.parametrize("zeta", [0.0, 0.01, 0.1, 0.3])
def test_zv_and_zvd_equal_their_closed_forms(zeta):
    f = 2.5
    k = math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2))
    t = 1 / (f * math.sqrt(1 - zeta**2))  # T = 2 pi / omega_d
    zv, zvd = shaper("zv", f, zeta), shaper("zvd", f, zeta)
    np.testing.assert_allclose(zv.amplitudes, np.array([1, k]) / (1 + k), rtol=1e-14)
    np.testing.assert_allclose(zv.times_s, [0, t / 2], rtol=1e-14)
    np.testing.assert_allclose(zvd.amplitudes, np.array([1, 2 * k, k**2]) / (1 + k) ** 2, rtol=1e-14)
    np.testing.assert_allclose(zvd.times_s, [0, t / 2, t], rtol=1e-14)
    for sh in (zv, zvd):
        assert residual_vibration(sh.amplitudes, sh.times_s, f, zeta) < 1e-14


def test_ei_undamped_closed_form_and_damped_against_the_published_fit():
    v = 0.05
    ei = shaper("ei", 2.0, 0.0)
    np.testing.assert_allclose(ei.amplitudes, [(1 + v) / 4, (1 - v) / 2, (1 + v) / 4], rtol=1e-14)
    np.testing.assert_allclose(ei.times_s, [0, 0.25, 0.5], rtol=1e-14)
    for z in (0.02, 0.05, 0.1, 0.2):
        # Singhose's curve fits of the damped EI shaper for V_tol = 5 % (Singhose, Seering &
        # Singer 1997, in units of the damped period T_d; t_3 = T_d)
        a1 = 0.24968 + 0.24961 * v + 0.80008 * z + 1.23328 * v * z + 0.49599 * z**2 \
            + 3.17316 * v * z**2
        a3 = 0.25149 + 0.21474 * v - 0.83249 * z + 1.41498 * v * z + 0.85181 * z**2 \
            - 4.90094 * v * z**2
        t2 = (0.49990 + 0.46159 * v * z + 4.26169 * v * z**2 + 1.75601 * v * z**3
              + 8.57843 * v**2 * z - 108.644 * v**2 * z**2 + 336.989 * v**2 * z**3)
        sh = shaper("ei", 2.0, z)
        td = 1 / (2.0 * math.sqrt(1 - z**2))
        np.testing.assert_allclose(sh.amplitudes, [a1, 1 - a1 - a3, a3], atol=1e-3)
        np.testing.assert_allclose(np.array(sh.times_s) / td, [0, t2, 1.0], atol=1e-3)
        # its defining property: 5 % at the design frequency, zero on either side
        assert residual_vibration(sh.amplitudes, sh.times_s, 2.0, z) == pytest.approx(v, abs=1e-9)
        grid = np.linspace(0.7, 1.3, 601) * 2.0
        vib = np.array([residual_vibration(sh.amplitudes, sh.times_s, g, z) for g in grid])
        assert vib[grid < 2.0].min() < 1e-3 and vib[grid > 2.0].min() < 1e-3


def test_bad_shaper_settings_are_refused():
    with pytest.raises(ParameterError, match="trajectory.shaper: must be one of none, zv, zvd, ei, got 'zz'"):
        shaper("zz", 1.0, 0.0)
    with pytest.raises(ParameterError, match="shaper_frequency_hz: must be > 0"):
        shaper("zv", math.nan, 0.1)
    with pytest.raises(ParameterError, match="needs its design mode"):
        sampled_loop(PARAMS.with_overrides({"trajectory": {"shaper": "zv"}}))
    with pytest.raises(ParameterError, match="leaves no dwell"):
        segments(PARAMS.with_overrides({"trajectory": {"shaper": "zvd", "shaper_frequency_hz":
                                                       0.9, "shaper_damping": 0.0}}).trajectory, 6)


def test_the_loop_receives_the_shaped_reference_consistently():
    params = PARAMS.with_overrides({"trajectory": {"shaper": "zvd", "shaper_frequency_hz": 2.4,
                                                   "shaper_damping": 0.05}})
    sh = shaper("zvd", 2.4, 0.05)
    vals = parameter_values(params)
    t = ca.SX.sym("t")
    ref = shaped_reference_expressions(t, t_m=vals["t_m"], t_f=vals["t_f"], R=vals["R"],
                                       amplitudes=sh.amplitudes, times=sh.times_s)
    f = ca.Function("r", [t], list(ref))
    grid = np.arange(0.0, 6.0, 1e-3)
    got = np.array([np.asarray(v).ravel() for v in f.map(grid.size)(grid[None, :])])
    expected = sum(a * np.array(reference(params.trajectory, np.maximum(grid - ti, 0.0)))
                   for a, ti in zip(sh.amplitudes, sh.times_s, strict=True))
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12)
    # rate and acceleration are the derivatives of the angle
    np.testing.assert_allclose(np.gradient(got[0], grid)[5:-5], got[1][5:-5], atol=2e-4)
    np.testing.assert_allclose(np.gradient(got[1], grid)[5:-5], got[2][5:-5], atol=5e-3)
    # and the sampled loop outputs it as theta_d
    loop = sampled_loop(params, ideal=True)
    _, sig = loop.step.mapaccum("acc", 3000)(loop.x0, grid[None, :3000],
                                             np.tile(loop.p0[:, None], (1, 3000)))
    theta_d = np.asarray(sig)[[v.name for v in loop.signals].index("theta_d")]
    np.testing.assert_allclose(theta_d, expected[0][:3000], atol=1e-12)
    # a shaped move lasts longer by the shaper's duration
    assert segments(params.trajectory, 6.0).moves[0] == (0.0, params.trajectory.t_m + sh.times_s[-1])


def test_zv_leaves_under_one_percent_of_the_residual_vibration_of_the_link():
    """The link's linear modal model with the hub following the reference: q_ddot + 2 zeta omega
    q_dot + omega^2 q = -c theta_d_ddot, tip w = l sum psi_i(1) q_i (flexdesign.plant)."""
    plant = build_plant(PARAMS, modes=3)
    vals = dict(plant.nominal)
    n = plant.n_modes
    omega = 2 * math.pi * plant.modal_frequencies_hz()
    zeta = np.array([vals[f"zeta_{i + 1}"] for i in range(n)])
    c = np.array([vals[f"modal_c_{i + 1}"] for i in range(n)])
    tip = vals["l"] * np.array([vals[f"modal_tip_{i + 1}"] for i in range(n)])
    a = np.block([[np.zeros((n, n)), np.eye(n)], [-np.diag(omega**2), -np.diag(2 * zeta * omega)]])
    b = np.concatenate([np.zeros(n), -c])[:, None]
    sys = scipy.signal.StateSpace(a, b, np.concatenate([tip, np.zeros(n)])[None, :], [[0.0]])
    t = np.arange(0.0, 3.0, 1e-4)

    def residual(sh) -> float:
        acc = sum(amp * reference(PARAMS.trajectory, np.maximum(t - ti, 0.0))[2]
                  for amp, ti in zip(sh.amplitudes, sh.times_s, strict=True))
        _, w, _ = scipy.signal.lsim(sys, acc, t)
        return float(np.max(np.abs(w[t >= PARAMS.trajectory.t_m + sh.times_s[-1]])))

    unshaped = residual(shaper("none"))
    zv = residual(shaper("zv", omega[0] / (2 * math.pi), zeta[0]))
    assert unshaped > 1e-4  # the unshaped move leaves a fraction of a millimetre at the tip
    assert zv <= 0.01 * unshaped, (zv, unshaped)
