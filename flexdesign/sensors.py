"""Sensors of the digital controller: encoder, strain gauge, velocity estimation.

At each sample the controller sees

- the joint angle quantised by the encoder: theta_m = Delta round(theta / Delta), with
  Delta = 2 pi / (PPR x decoding x gear ratio) (400 PPR behind the 1/37 gearbox);
- the root curvature with additive Gaussian noise: w''_m = w''(0) + n_k (seeded, reproducible);
- velocity and curvature rate estimated as a real controller would: the backward difference of the
  sampled signal, smoothed by a first-order discrete low-pass filter with cut-off ``velocity_cutoff``
  (pole a = exp(-2 pi f_c h); f_c = 0 disables the filter).

Sensor state xs = [theta_m_prev, w0pp_m_prev, theta_dot_est, w0pp_dot_est].
"""

from __future__ import annotations

from dataclasses import dataclass
from math import exp, pi

import casadi as ca

from .params import SensorParams
from .system import Variable

__all__ = ["SENSOR_STATES", "Measurement", "measure", "sensor_state_variables"]

SENSOR_STATES = ("theta_m_prev", "w0pp_m_prev", "theta_dot_est", "w0pp_dot_est")


def sensor_state_variables() -> tuple[Variable, ...]:
    """Table of the sampled sensor states."""
    return (
        Variable("x_theta_m_prev", "rad", "previous quantised joint angle", 0.0),
        Variable("x_w0pp_m_prev", "1/m", "previous measured root curvature", 0.0),
        Variable("x_theta_dot_est", "rad/s", "estimated joint velocity", 0.0),
        Variable("x_w0pp_dot_est", "1/(m.s)", "estimated root-curvature rate", 0.0),
    )


@dataclass(frozen=True)
class Measurement:
    """Signals the controller uses at one sample (CasADi SX)."""

    theta: ca.SX
    theta_dot: ca.SX
    w0pp: ca.SX
    w0pp_dot: ca.SX


def quantise(theta: ca.SX, resolution: float) -> ca.SX:
    """Encoder reading: ``theta`` rounded to the nearest multiple of ``resolution``."""
    return resolution * ca.floor(theta / resolution + 0.5)


def measure(theta: ca.SX, w0pp: ca.SX, noise: ca.SX, xs: ca.SX, *,
            sensors: SensorParams) -> tuple[Measurement, ca.SX]:
    """Measured signals and next sensor state for one sample.

    Parameters
    ----------
    theta, w0pp : SX
        True joint angle and root curvature at the sample.
    noise : SX
        Strain-gauge noise sample n_k, 1/m.
    xs : SX
        Sensor state (see module docstring).
    """
    h = sensors.period
    a = exp(-2 * pi * sensors.velocity_cutoff * h) if sensors.velocity_cutoff > 0 else 0.0
    theta_m = quantise(theta, sensors.encoder_resolution)
    w_m = w0pp + noise
    theta_dot = a * xs[2] + (1 - a) * (theta_m - xs[0]) / h
    w_dot = a * xs[3] + (1 - a) * (w_m - xs[1]) / h
    return Measurement(theta_m, theta_dot, w_m, w_dot), ca.vertcat(theta_m, w_m, theta_dot, w_dot)
