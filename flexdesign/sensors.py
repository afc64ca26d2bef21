"""Sensors of the digital controller: encoder, strain gauge, velocity estimation, noise generator.

At each sample the controller sees

- the joint angle quantised by the encoder: theta_m = Delta round(theta / Delta), with
  Delta = 2 pi / (PPR x decoding x gear ratio) (400 PPR behind the 1/37 gearbox);
- the strain-gauge signal with additive Gaussian noise: w''_m = w_g + n_k, where w_g is the
  curvature at the gauge w''(x_g), or the output of the gauge's analogue low-pass when it has one
  (``sensors.gauge_filter_hz``; a state of the plant, :mod:`flexdesign.plant`); with an A/D
  resolution (``sensors.gauge_adc_bits`` = b > 0) that reading is quantised to the step
  2 r / 2^b and clipped to the A/D's full scale +-r (``sensors.gauge_adc_range``);
- velocity and curvature rate, by ``velocity_estimator``:

  - ``"difference"``: as a real controller would, the backward difference of the sampled signal,
    smoothed by a first-order discrete low-pass filter with cut-off ``velocity_cutoff``
    (pole a = exp(-2 pi f_c h); f_c = 0 disables the filter);
  - ``"exact"``: the exact rates at the sample (a tachometer and a perfect differentiator; the
    angle is still quantised and the curvature still noisy).

Sensor state xs = [theta_m_prev, w0pp_m_prev, theta_dot_est, w0pp_dot_est].

Every sensor constant (encoder resolution, noise level, cut-off, A/D step and range) is a symbol, so
one compiled loop serves any values.  The sampling period is structural (it fixes the discrete
filter and the hold), and so is whether the gauge's A/D quantises (``gauge_adc_bits`` > 0).

Noise generator
---------------
The strain-gauge noise is generated inside the sampled step itself, so the compiled simulation and
any exported FMU, which run the same generated C, produce the same sequence sample for sample.  The
generator is L'Ecuyer's combined multiple recursive generator MRG32k3a (L'Ecuyer 1999, "Good
parameters and implementations for combined multiple recursive random number generators",
Operations Research 47(1)), designed for double-precision arithmetic: every product stays below
2^53, so the modular reductions are exact and the sequence is bit-identical on any IEEE-754 machine.  Two
uniforms per sample give one standard normal by the Box-Muller transform.  The six generator states
are part of the loop state; :func:`rng_seed_state` maps ``noise_seed`` to them.
"""

from __future__ import annotations

from dataclasses import dataclass
from math import pi

import casadi as ca

from .params import ParameterSet, SensorParams, field_info
from .system import Variable

__all__ = [
    "SENSOR_STATES",
    "RNG_STATES",
    "Measurement",
    "measure",
    "quantise",
    "sensor_state_variables",
    "sensor_parameter_variables",
    "rng_state_variables",
    "rng_seed_state",
    "rng_normal",
    "rig_reading_variables",
    "rig_calibration_variables",
    "rig_signals",
]

SENSOR_STATES = ("theta_m_prev", "w0pp_m_prev", "theta_dot_est", "w0pp_dot_est")
#: Number of states of the noise generator.
RNG_STATES = 6

# MRG32k3a constants (L'Ecuyer 1999, Table III)
_M1, _M2 = 4294967087.0, 4294944443.0
_A12, _A13N = 1403580.0, 810728.0
_A21, _A23N = 527612.0, 1370589.0
_NORM = 1.0 / (_M1 + 1.0)
_SEED_FILL = 12345.0
_WARMUP = 4


def sensor_state_variables() -> tuple[Variable, ...]:
    """Table of the sampled sensor states."""
    return (
        Variable("x_theta_m_prev", "rad", "previous quantised joint angle", 0.0),
        Variable("x_w0pp_m_prev", "1/m", "previous measured gauge curvature", 0.0),
        Variable("x_theta_dot_est", "rad/s", "estimated joint velocity", 0.0),
        Variable("x_w0pp_dot_est", "1/(m.s)", "estimated gauge-curvature rate", 0.0),
    )


def sensor_parameter_variables(params: ParameterSet) -> tuple[Variable, ...]:
    """Table of the sensor constants that are symbols of the sampled loop."""
    sp = params.sensors
    out = [Variable("encoder_resolution", "rad", "joint-angle quantum of the encoder "
                    "2 pi / (PPR x decoding x gear ratio)", sp.encoder_resolution, 0.0, None, True,
                    derived=True)]
    for name in ("strain_noise_std", "velocity_cutoff"):
        info = field_info(SensorParams, name)
        out.append(Variable(name, info.unit, info.doc, float(getattr(sp, name)), info.min,
                            info.max, info.min_exclusive))
    info = field_info(SensorParams, "noise_seed")
    out.append(Variable("noise_seed", info.unit, info.doc, float(sp.noise_seed), 0.0,
                        float(info.max_count)))
    if sp.gauge_adc_bits > 0:
        out.append(Variable("gauge_adc_step", "1/m", "curvature quantum of the gauge's A/D "
                            "2 range / 2^bits", sp.gauge_adc_step, 0.0, None, True, derived=True))
        info = field_info(SensorParams, "gauge_adc_range")
        out.append(Variable("gauge_adc_range", info.unit, info.doc, sp.gauge_adc_range, info.min,
                            info.max, info.min_exclusive))
    return tuple(out)


def rng_state_variables(seed: int = 0) -> tuple[Variable, ...]:
    """Table of the generator states, with the start values that ``seed`` gives."""
    values = [float(v) for v in ca.evalf(rng_seed_state(ca.DM(float(seed)))).full().ravel()]
    return tuple(Variable(f"x_rng_{i + 1}", "1", f"state {i + 1} of the MRG32k3a noise generator",
                          values[i], 0.0, None) for i in range(RNG_STATES))


def _mod(value: ca.SX, m: float) -> ca.SX:
    """value mod m in [0, m) for an integer-valued |value| < 2^53, exactly.

    floor(value / m) may be one too large when the quotient rounds up to an integer; the product
    and the difference are exact (below 2^53), and the one correction restores [0, m).  (Cheaper
    than fmod, which costs about ten times more per call.)
    """
    r = value - m * ca.floor(value / m)
    return ca.if_else(r < 0, r + m, r)


def _rng_next(state: ca.SX) -> tuple[ca.SX, ca.SX]:
    """One MRG32k3a step: (uniform in (0, 1), next state)."""
    s10, s11, s12, s20, s21, s22 = (state[i] for i in range(RNG_STATES))
    p1 = _mod(_A12 * s11 - _A13N * s10, _M1)
    p2 = _mod(_A21 * s22 - _A23N * s20, _M2)
    u = ca.if_else(p1 <= p2, (p1 - p2 + _M1) * _NORM, (p1 - p2) * _NORM)
    return u, ca.vertcat(s11, s12, p1, s21, s22, p2)


def rng_seed_state(seed: ca.SX) -> ca.SX:
    """Generator state for ``seed`` (an integer 0 <= seed < 2^32 held in a double).

    The seed sets the first component; the others start at L'Ecuyer's customary 12345, and a few
    steps are discarded so that neighbouring seeds do not start with neighbouring outputs.
    """
    s10 = 1.0 + ca.fmod(ca.floor(seed), _M1 - 1.0)
    state = ca.vertcat(s10, _SEED_FILL, _SEED_FILL, _SEED_FILL, _SEED_FILL, _SEED_FILL)
    for _ in range(_WARMUP):
        state = _rng_next(state)[1]
    return state


def rng_normal(state: ca.SX) -> tuple[ca.SX, ca.SX]:
    """A standard normal sample (Box-Muller from two uniforms) and the next generator state."""
    u1, state = _rng_next(state)
    u2, state = _rng_next(state)
    return ca.sqrt(-2.0 * ca.log(u1)) * ca.cos(2.0 * pi * u2), state


@dataclass(frozen=True)
class Measurement:
    """Signals the controller uses at one sample (CasADi SX)."""

    theta: ca.SX
    theta_dot: ca.SX
    w0pp: ca.SX
    w0pp_dot: ca.SX


def quantise(theta: ca.SX, resolution: ca.SX) -> ca.SX:
    """Encoder reading: ``theta`` rounded to the nearest multiple of ``resolution``."""
    return resolution * ca.floor(theta / resolution + 0.5)


def filter_pole(cutoff: ca.SX, period: float) -> ca.SX:
    """Pole a = exp(-2 pi f_c h) of the first-order velocity filter (0 for f_c = 0: no filter)."""
    return ca.if_else(cutoff > 0, ca.exp(-2 * pi * cutoff * period), 0.0)


def measure(theta: ca.SX, w0pp: ca.SX, noise: ca.SX, xs: ca.SX, *, par: dict[str, ca.SX],
            period: float, estimator: str = "difference", theta_dot: ca.SX | None = None,
            w0pp_dot: ca.SX | None = None, quantised: bool = True,
            gauge_adc: bool = False) -> tuple[Measurement, ca.SX]:
    """Measured signals and next sensor state for one sample.

    Parameters
    ----------
    theta, w0pp : SX
        True joint angle and strain-gauge signal at the sample.
    noise : SX
        Strain-gauge noise sample n_k, 1/m.
    xs : SX
        Sensor state (see module docstring).
    par : dict
        ``encoder_resolution`` and ``velocity_cutoff`` (symbols or numbers).
    period : float
        Sampling period h, s.
    estimator : {"difference", "exact"}
        Velocity estimator (module docstring); ``"exact"`` needs ``theta_dot`` and ``w0pp_dot``.
    quantised : bool
        False replaces the encoder's rounding (and the gauge A/D's) by the identity (for linear
        models, which treat the quantisation error as additive noise).
    gauge_adc : bool
        Quantise and clip the gauge reading (``par`` then has ``gauge_adc_step`` and
        ``gauge_adc_range``).
    """
    theta_m = quantise(theta, par["encoder_resolution"]) if quantised else theta
    w_m = w0pp + noise
    if gauge_adc and quantised:
        full = par["gauge_adc_range"]
        w_m = ca.fmin(ca.fmax(quantise(w_m, par["gauge_adc_step"]), -full), full)
    if estimator == "exact":
        if theta_dot is None or w0pp_dot is None:
            raise ValueError("measure: the exact estimator needs theta_dot and w0pp_dot")
        rate, w_rate = theta_dot, w0pp_dot
    elif estimator == "difference":
        a = filter_pole(par["velocity_cutoff"], period)
        rate = a * xs[2] + (1 - a) * (theta_m - xs[0]) / period
        w_rate = a * xs[3] + (1 - a) * (w_m - xs[1]) / period
    else:
        raise ValueError(f"measure: unknown velocity estimator {estimator!r}")
    return Measurement(theta_m, rate, w_m, w_rate), ca.vertcat(theta_m, w_m, rate, w_rate)


# -- the controller on a rig --------------------------------------------------------------------
# What a controller deployed on the arm reads (flexdesign.fmu.standalone): its I/O board's raw
# numbers, not the true signals.  The encoder count and the gauge's A/D reading are turned into
# the quantised angle and the noisy curvature the simulated sensors produce, by a calibration
# whose defaults reproduce the model: theta_m = encoder_resolution (count - encoder_offset),
# w''_m = gauge_scale (reading - gauge_offset), with gauge_scale the A/D step when the model has
# one (gauge_adc_bits > 0) and 1 otherwise (the reading is then the curvature itself, 1/m).


def rig_reading_variables(*, ideal: bool, estimator: str) -> tuple[Variable, ...]:
    """What a deployed controller reads at each sample, in order: with ideal sensors the exact
    signals; else the encoder count and the gauge's A/D reading, and with the ``"exact"``
    estimator the tachometer's rates."""
    exact = (Variable("theta_dot", "rad/s", "hub angular velocity (tachometer)", 0.0),
             Variable("w0pp_dot", "1/(m.s)", "rate of the strain-gauge signal", 0.0))
    if ideal:
        return (Variable("theta", "rad", "hub angle (exact)", 0.0), exact[0],
                Variable("w0pp", "1/m", "curvature at the strain gauge (exact)", 0.0), exact[1])
    own = (Variable("encoder_count", "count", "hub encoder count (quadrature decoder, signed; "
                    "counts from the encoder's zero)", 0.0),
           Variable("gauge_reading", "count", "strain-gauge A/D reading, counts (the curvature "
                    "in 1/m when the model has no A/D: gauge_scale = 1)", 0.0))
    return own + (exact if estimator == "exact" else ())


def rig_calibration_variables(params: ParameterSet, *, initial_curvature: float = 0.0,
                              ideal: bool = False) -> tuple[Variable, ...]:
    """The calibration of a deployed controller's readings (module comment above), with the
    values that reproduce the model; ``initial_curvature`` is the gauge's reading the velocity
    estimator starts from (the curvature of the arm's initial state: 0 at rest), as the
    simulated sensors start from the true one.  Empty with ideal sensors."""
    if ideal:
        return ()
    sp = params.sensors
    scale = sp.gauge_adc_step if sp.gauge_adc_bits > 0 else 1.0
    return (Variable("encoder_offset", "count", "encoder count at zero hub angle", 0.0),
            Variable("gauge_scale", "1/m", "curvature per A/D count of the gauge (its "
                     "calibration; 2 range / 2^bits as modelled)", float(scale), 0.0, None, True),
            Variable("gauge_offset", "count", "A/D reading of the unstrained link", 0.0),
            Variable("gauge_initial", "1/m", "curvature the rate estimator starts from (the "
                     "arm's initial state)", float(initial_curvature)))


def rig_signals(r: dict[str, ca.SX], c: dict[str, ca.SX], par: dict[str, ca.SX], *,
                ideal: bool) -> tuple[ca.SX, ca.SX]:
    """The hub angle and gauge curvature a deployed controller derives from its readings
    ``r`` with the calibration ``c`` (:func:`rig_reading_variables`,
    :func:`rig_calibration_variables`)."""
    if ideal:
        return r["theta"], r["w0pp"]
    return (par["encoder_resolution"] * (r["encoder_count"] - c["encoder_offset"]),
            c["gauge_scale"] * (r["gauge_reading"] - c["gauge_offset"]))
