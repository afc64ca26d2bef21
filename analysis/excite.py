"""The identification experiment: a signal that makes the configured arm's parameters identifiable.

:func:`design_excitation` designs it for the configured arm, :func:`excitation_plot` draws it and
:func:`write_excitation` writes the signal file, the plot and ``excite.json`` (with the predicted
standard errors of the keys to be estimated, :func:`predicted_standard_errors`).  What the parts
excite and why is in ``docs/excite.md``; the defaults are :mod:`flexdesign.defaults`'s
``EXCITE_*``.

The signal is the sum of two parts:

- **A multisine** over ``band``: equal-amplitude lines at every harmonic k / T of its period T
  inside the band, with Schroeder's phases phi_j = -pi j (j - 1) / K (j = 1..K, the lines in
  order) for a low crest factor (peak / RMS; below :data:`CREST_FACTOR_BOUND` on the sample
  grid, where random phases give about 3 to 4).  T is fitted to the record: the record is a
  whole number of periods (the most that keep the fundamental 1 / T at or below the band's low
  edge), so one period's DFT holds power on the band's lines and nowhere else.  It excites the
  modes, their damping and the inertia while the hub slides.
- **Slow reversals**: open loop, a sine of period ``EXCITE_REVERSAL_PERIOD_S`` and a peak
  slightly above the breakaway level F_C + F_SC, so that the hub breaks away near each peak,
  slides, slows through the Stribeck region and sticks near each zero, in both directions
  (F_C, F_SC, theta_dot_s, F_V); closed loop, a sine of the reference over most of the angle
  range (the hub slowly through zero velocity at each reversal), the whole reference faded in
  from the start angle 0 over the first ``_FADE_IN_S`` (a raised cosine).

Open loop, the configured arm (ideal sensors, its drive) is simulated with the loop's own
plant step (:attr:`flexdesign.closedloop.SampledLoop.parts`: ``loop.substeps`` RK4 sub-steps
per sample, ``mapaccum`` over chunks of the record compiled once) to check that the hub angle
stays within ``angle_range``.  The reversals are balanced half period by half period (the first
one's peak scaled down by bisection so that it ends half way through a whole one's travel, at
most ``_SWING`` of the range's half width from its centre, and each later one's when it would
end further out than that), so that the hub swings about the range's centre and does not creep
to one side; if the angle still leaves the range,
the reversals are reduced (their peak down to the breakaway level, then their period halved).
The result says what was done (:attr:`Excitation.adjustments`).
When nothing fits, :class:`~flexdesign.errors.ParameterError` names the reason.  Closed loop, the
reference itself stays within the range by construction (the hub follows it with the configured
law's tracking error, not simulated here); it is written as ``reference.csv`` (columns
``t,theta_d``) for a ``[trajectory] kind = "file"`` run.

``seed`` sets where in its period the multisine starts (a circular shift by a whole number of
samples): repeated experiments with other seeds meet the reversals at other phases of the
multisine; the same seed gives the same signal.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flexdesign import defaults as D
from flexdesign.closedloop import sampled_loop
from flexdesign.errors import ParameterError
from flexdesign.files import atomic_path, write_json
from flexdesign.frequencies import natural_frequencies
from flexdesign.params import ParameterSet
from flexdesign.schema import EXCITATION_MODE, check

from .identify_model import accumulated, estimation_keys, predicted_errors, sample_function

__all__ = ["CREST_FACTOR_BOUND", "MODES", "Multisine", "Excitation", "default_band",
           "schroeder_multisine", "open_loop_response", "design_excitation", "check_keys",
           "predicted_standard_errors", "excitation_plot", "write_excitation", "run_excite",
           "errors_summary"]

#: Largest crest factor (peak / RMS on the sample grid) of a Schroeder-phased multisine of equal
#: lines: Schroeder's phases keep it near that of one sine (sqrt 2 = 1.41), random phases give 3-4.
CREST_FACTOR_BOUND = 2.0
#: The experiment's modes: a voltage to run open loop, or a reference for the configured law.
MODES = EXCITATION_MODE.choices
#: Samples per call of the compiled open-loop simulation (the record is padded to whole chunks).
_CHUNK = 250
#: Bisection steps of a reversal's balance; halvings of the reversal period tried.
_BALANCE_STEPS = 12
_PERIOD_HALVINGS = 2
#: How far the open-loop reversals may take the hub from the range's centre: this fraction of the
#: range's half width (the rest is room for the multisine and the model's error).
_SWING = 0.6
#: Fraction of the angle range's half width the closed-loop reversals and multisine fill.
_CLOSED_LOOP_FILL = 0.8
#: Time over which the closed-loop reference fades in from the start angle, s.
_FADE_IN_S = 1.0


@dataclass(frozen=True)
class Multisine:
    """A periodic sum of equal-amplitude cosines on harmonics of ``1 / period``.

    Attributes
    ----------
    frequencies : ndarray
        The lines, Hz (harmonics ``harmonics / period``).
    harmonics : ndarray of int
        Their harmonic numbers.
    phases : ndarray
        Phase of each line, rad (Schroeder's).
    line_amplitude : float
        Amplitude of each line (the unit of the signal).
    period : float
        Period T, s.
    samples : int
        Samples per period.
    shift : int
        Samples by which the period is shifted circularly (from the seed).
    crest_factor : float
        Peak / RMS over one sampled period.
    """

    frequencies: np.ndarray
    harmonics: np.ndarray
    phases: np.ndarray
    line_amplitude: float
    period: float
    samples: int
    shift: int
    crest_factor: float

    def one_period(self) -> np.ndarray:
        """The signal at the ``samples`` sample times of one period (exact: an inverse DFT)."""
        spectrum = np.zeros(self.samples // 2 + 1, dtype=complex)
        spectrum[self.harmonics] = self.samples / 2 * self.line_amplitude * np.exp(1j * self.phases)
        return np.roll(np.fft.irfft(spectrum, self.samples), self.shift)

    def sampled(self, n: int) -> np.ndarray:
        """The signal at the first ``n`` sample times (periods repeated)."""
        reps = -(-n // self.samples)
        return np.tile(self.one_period(), reps)[:n]

    @property
    def peak(self) -> float:
        """Largest |value| on the sample grid."""
        return float(np.abs(self.one_period()).max())


@dataclass(frozen=True)
class Excitation:
    """An identification experiment for one arm (:func:`design_excitation`).

    Attributes
    ----------
    mode : str
        ``"open-loop"`` (:attr:`u` is the voltage to apply) or ``"closed-loop"``
        (:attr:`theta_d` is the reference for the configured law).
    t : ndarray
        Sample times, s (the controller's sampling period).
    sample_rate : float
        ``sensors.sample_rate``, Hz.
    u : ndarray or None
        Voltage, V (open loop).
    theta_d : ndarray or None
        Reference hub angle, rad (closed loop).
    multisine : Multisine
        The multisine part (V open loop, rad closed loop).
    reversal : ndarray
        The slow reversals (same unit), sample by sample.
    duration, band, amplitude, angle_range, seed : ...
        The settings used (the band in Hz, the angle range in rad).
    reversal_peak, reversal_period : float
        Peak (V or rad) and period (s) of the reversals.
    reversal_scales : tuple of float
        Open loop, the scale of each half period's peak (the balance, in [0, 1]; 1: none).
    theta : ndarray or None
        Simulated hub angle, rad (open loop).
    sliding_fraction : float or None
        Share of the samples at which the simulated hub slides (|theta_dot| > friction.v_stick).
    breakaway : float
        F_C + F_SC, V.
    u_max : float
        The drive's limit, V (inf: none).
    free_hub_hz, clamped_hub_hz : tuple of float
        The model's natural frequencies (N-mode), Hz.
    checks : tuple of str
        What was checked, with the figures.
    adjustments : tuple of str
        What was changed to meet the angle range (empty: nothing).
    """

    mode: str
    t: np.ndarray
    sample_rate: float
    u: np.ndarray | None
    theta_d: np.ndarray | None
    multisine: Multisine
    reversal: np.ndarray
    duration: float
    band: tuple[float, float]
    amplitude: float
    angle_range: tuple[float, float]
    seed: int
    reversal_peak: float
    reversal_period: float
    reversal_scales: tuple[float, ...]
    theta: np.ndarray | None
    sliding_fraction: float | None
    breakaway: float
    u_max: float
    free_hub_hz: tuple[float, ...]
    clamped_hub_hz: tuple[float, ...]
    checks: tuple[str, ...] = ()
    adjustments: tuple[str, ...] = field(default=())

    def summary(self) -> str:
        """A few lines: the signal, the checks, what was adjusted."""
        ms = self.multisine
        head = (f"excite ({self.mode}): {self.duration:g} s at {self.sample_rate:g} Hz; multisine "
                f"{len(ms.frequencies)} lines {ms.frequencies[0]:g}-{ms.frequencies[-1]:g} Hz "
                f"(every {1 / ms.period:g} Hz, {len(self.t) // ms.samples} periods), peak "
                f"{self.amplitude:.3g} {self.unit}; reversals every {self.reversal_period / 2:g} "
                f"s, peak {self.reversal_peak:.3g} {self.unit}")
        lines = [head] + [f"  checked: {c}" for c in self.checks]
        return "\n".join(lines + [f"  adjusted: {a}" for a in self.adjustments])

    @property
    def signal(self) -> np.ndarray:
        """The signal to write: :attr:`u` open loop, :attr:`theta_d` closed loop."""
        return self.u if self.mode == "open-loop" else self.theta_d

    @property
    def unit(self) -> str:
        return "V" if self.mode == "open-loop" else "rad"

    def as_dict(self) -> dict:
        """The settings and the signal's facts (JSON-ready, no time series)."""
        sig = self.signal
        out = {
            "mode": self.mode, "duration_s": self.duration, "sample_rate_hz": self.sample_rate,
            "samples": len(self.t), "seed": self.seed, "band_hz": list(self.band),
            "angle_range_rad": list(self.angle_range),
            "multisine": {"amplitude": self.amplitude, "unit": self.unit,
                          "period_s": self.multisine.period,
                          "periods": len(self.t) // self.multisine.samples,
                          "lines": len(self.multisine.frequencies),
                          "line_spacing_hz": 1 / self.multisine.period,
                          "lowest_hz": float(self.multisine.frequencies[0]),
                          "highest_hz": float(self.multisine.frequencies[-1]),
                          "phases": "Schroeder", "crest_factor": self.multisine.crest_factor,
                          "shift_samples": self.multisine.shift},
            "reversals": {"peak": self.reversal_peak, "unit": self.unit,
                          "period_s": self.reversal_period,
                          "half_period_scales": list(self.reversal_scales)},
            "signal": {"unit": self.unit, "peak": float(np.abs(sig).max()),
                       "rms": float(np.sqrt(np.mean(sig**2)))},
            "breakaway_v": self.breakaway, "u_max_v": self.u_max,
            "natural_frequencies_hz": {"free_hub": list(self.free_hub_hz),
                                       "clamped_hub": list(self.clamped_hub_hz)},
            "checks": list(self.checks), "adjustments": list(self.adjustments),
        }
        if self.mode == "closed-loop":
            out["reference_fade_in_s"] = _FADE_IN_S
        if self.theta is not None:
            out["simulated_hub_angle_rad"] = {"min": float(self.theta.min()),
                                              "max": float(self.theta.max()),
                                              "sliding_fraction": self.sliding_fraction}
        return out


# -- the multisine ----------------------------------------------------------------------------------

def default_band(params: ParameterSet) -> tuple[float, float]:
    """``(EXCITE_BAND_LOW_HZ, EXCITE_BAND_MODE_FACTOR x the second free-hub frequency)``, Hz (the
    N-mode model's, at N >= 2)."""
    nf = natural_frequencies(params, modes=max(2, params.link.modes))
    return D.EXCITE_BAND_LOW_HZ, D.EXCITE_BAND_MODE_FACTOR * nf.free_model[1]


def schroeder_multisine(*, band: tuple[float, float], period_samples: int, sample_rate: float,
                        amplitude: float, shift: int = 0) -> Multisine:
    """Equal-amplitude multisine on every harmonic of ``sample_rate / period_samples`` inside
    ``band`` (Hz, ends included), Schroeder-phased, scaled to the peak ``amplitude`` on the sample
    grid.

    Raises
    ------
    ParameterError
        When the band holds no harmonic.
    """
    n = int(period_samples)
    period = n / sample_rate
    k = np.arange(math.ceil(band[0] * period - 1e-9), math.floor(band[1] * period + 1e-9) + 1)
    k = k[(k >= 1) & (k < n / 2)]
    if k.size == 0:
        raise ParameterError(f"band: holds no line of a multisine of period {period:g} s (lines "
                             f"every {1 / period:g} Hz), got {band[0]:g},{band[1]:g}")
    j = np.arange(1, k.size + 1)
    phases = -np.pi * j * (j - 1) / k.size
    unit = Multisine(k / period, k, phases, 1.0, period, n, int(shift) % n, 0.0)
    x = unit.one_period()
    crest = float(np.abs(x).max() / np.sqrt(np.mean(x**2)))
    return Multisine(k / period, k, phases, amplitude / float(np.abs(x).max()), period, n,
                     int(shift) % n, crest)


# -- the open-loop simulation ------------------------------------------------------------------------

class _OpenLoop:
    """The configured arm driven open loop, segment by segment (the state carried between): the
    identification's model of one sample (:func:`flexdesign.analysis.identify_model.sample_function`:
    the loop's plant, its drive, friction and modes, the same RK4 sub-steps, the voltage held)
    accumulated over chunks of ``_CHUNK`` samples, so no Python runs per sample."""

    def __init__(self, params: ParameterSet) -> None:
        self.loop = sampled_loop(params, ideal=True)
        f = sample_function(self.loop, ())
        self.fun = accumulated(f, _CHUNK, ("sample", self.loop.key, ()))
        self.x0 = self.loop.x0[:self.loop.n_plant]
        self.p = self.loop.p0

    def run(self, u: np.ndarray, x0: np.ndarray | None = None):
        """(theta, theta_dot, state after the last sample) for the voltages ``u``."""
        n, rate_row = u.size, self.loop.plant.n_modes + 1   # x = [theta, q, theta_dot, ...]
        padded = np.zeros(-(-n // _CHUNK) * _CHUNK)
        padded[:n] = u
        state = np.asarray(self.x0 if x0 is None else x0, dtype=float)
        theta, rate = np.empty(padded.size), np.empty(padded.size)
        last = state
        for j in range(padded.size // _CHUNK):
            sl = slice(j * _CHUNK, (j + 1) * _CHUNK)
            xs, ys = self.fun(state, padded[sl][None, :], np.zeros(0), self.p)
            xs = np.asarray(xs)          # the state after each sample
            theta[sl] = np.asarray(ys)[0]
            rate[sl] = np.concatenate([[state[rate_row]], xs[rate_row, :-1]])  # before each
            if sl.start <= n - 1 < sl.stop:
                last = xs[:, (n - 1) % _CHUNK]
            state = xs[:, -1]
        return theta[:n], rate[:n], last


def open_loop_response(params: ParameterSet, *, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Hub angle and rate (rad, rad/s) of the configured arm, at rest at 0 at t = 0, driven open
    loop by the voltage ``u`` held over each sampling period (sample k at t = k h).

    The plant is the loop's (:func:`flexdesign.closedloop.sampled_loop` with ideal sensors: its
    drive, friction and modes, the same RK4 sub-steps); no Python runs per sample.
    """
    theta, theta_dot, _ = _OpenLoop(params).run(np.asarray(u, dtype=float).ravel())
    return theta, theta_dot


# -- the design ---------------------------------------------------------------------------------------

def _name(key: str, flags: bool) -> str:
    return "--" + key.replace("_", "-") if flags else key


def _pair(value: Sequence[float], key: str, flags: bool) -> tuple[float, float]:
    try:
        low, high = (float(v) for v in value)
    except (TypeError, ValueError):
        shown = ",".join(map(str, value)) if isinstance(value, list | tuple) else repr(value)
        raise ParameterError(f"{_name(key, flags)}: must be two numbers LOW,HIGH, got "
                             f"{shown}") from None
    if not (math.isfinite(low) and math.isfinite(high)):
        raise ParameterError(f"{_name(key, flags)}: must be two finite numbers, got {low:g},{high:g}")
    if not low < high:
        raise ParameterError(f"{_name(key, flags)}: must be increasing (LOW < HIGH), got "
                             f"{low:g},{high:g}")
    return low, high


def _reversal_wave(n: int, half: int, scales: Sequence[float] = ()) -> np.ndarray:
    """sin(pi k / half) at samples k = 0..n-1 (a sine of period 2 ``half`` samples), half period
    i scaled by ``scales[i]`` (1 past their end)."""
    k = np.arange(n)
    lobe_scale = np.ones(-(-n // half))
    lobe_scale[:len(scales)] = scales[:lobe_scale.size]
    return np.sin(np.pi * k / half) * lobe_scale[k // half]


def _balanced_lobes(arm: _OpenLoop, ms: np.ndarray, *, peak: float, half: int, centre: float,
                    swing: float) -> tuple[list[float], np.ndarray, np.ndarray]:
    """Scales of the half periods of the reversals (in [0, 1], found in turn by bisection) such
    that each ends no further from the centre in its direction than the first one: that one
    (from rest) ends half way through a whole half period's travel (at most ``swing``), so the hub
    swings about the centre by the same reach both ways and cannot creep to one side.  Returns
    the scales and the simulated theta, theta_dot of the whole record."""
    n = ms.size
    wave = _reversal_wave(n, half)
    state, scales, thetas, rates = None, [], [], []
    for i, start in enumerate(range(0, n, half)):
        sl = slice(start, min(start + half, n))
        sign = 1.0 if i % 2 == 0 else -1.0

        def run(scale: float, sl=sl, state=state):
            return arm.run(ms[sl] + scale * peak * wave[sl], state)

        full = run(1.0)
        if i == 0:  # from rest: half of what a whole half period moves, at most the swing
            reach = min(swing, abs(full[0][-1] - centre) / 2)
        target = centre + sign * reach
        best, scale = full, 1.0
        if sign * (full[0][-1] - target) > 0:    # it would end beyond the target: scale it down
            lo, hi = 0.0, 1.0
            for _ in range(_BALANCE_STEPS):
                mid = (lo + hi) / 2
                res = run(mid)
                if abs(res[0][-1] - target) < abs(best[0][-1] - target):
                    best, scale = res, mid
                lo, hi = (lo, mid) if sign * (res[0][-1] - target) > 0 else (mid, hi)
        scales.append(scale)
        thetas.append(best[0])
        rates.append(best[1])
        state = best[2]
    return scales, np.concatenate(thetas), np.concatenate(rates)


def _open_loop(params: ParameterSet, ms: np.ndarray, *, peak: float, period: float,
               angle_range: tuple[float, float], flags: bool):
    """The reversals (peak, period, scales per half period, theta, theta_dot, adjustments) that
    keep the simulated angle within ``angle_range`` (module docstring)."""
    low, high = angle_range
    centre, width = (low + high) / 2, (high - low) / 2
    breakaway = params.plant.F_C + params.plant.F_SC
    fs = params.sensors.sample_rate
    arm = _OpenLoop(params)
    peaks = [peak] + [p for p in (0.5 * (peak + breakaway), breakaway) if p < peak - 1e-12]
    for per in (period / 2**i for i in range(_PERIOD_HALVINGS + 1)):
        half = max(1, int(round(per * fs / 2)))
        for pk in peaks:
            scales, theta, theta_dot = _balanced_lobes(arm, ms, peak=pk, half=half, centre=centre,
                                                       swing=_SWING * width)
            if low <= theta.min() and theta.max() <= high:
                done = []
                if pk != peak:
                    done.append(f"reversal peak reduced from {peak:.3g} V to {pk:.3g} V to keep "
                                "the hub angle within the range")
                if per != period:
                    done.append(f"reversal period shortened from {period:g} s to {per:g} s to "
                                "keep the hub angle within the range")
                scaled = [s for s in scales if s < 1.0]
                if scaled:
                    done.append(f"{len(scaled)} of {len(scales)} half periods of the reversals "
                                f"scaled down (to {min(scaled):.2f}-{max(scaled):.2f} of the peak) "
                                f"so that the hub swings about the range's centre {centre:.3g} rad by "
                                f"the same reach either way")
                return pk, 2 * half / fs, scales, theta, theta_dot, tuple(done)
    raise ParameterError(
        f"{_name('angle_range', flags)}: the simulated hub angle leaves [{low:.3g}, {high:.3g}] "
        f"rad even with the reversals reduced to a peak of {pk:.3g} V (the breakaway level "
        f"F_C + F_SC) every {per:g} s and balanced: it reaches [{theta.min():.3g}, "
        f"{theta.max():.3g}] rad; lower {_name('amplitude', flags)}, shorten "
        f"{_name('duration', flags)}, widen the range or use the closed-loop mode")


def design_excitation(params: ParameterSet, *, duration: float = D.DURATION_S,
                      band: tuple[float, float] | None = None, amplitude: float | None = None,
                      angle_range: tuple[float, float] | None = None,
                      mode: str = D.EXCITE_MODE, seed: int = 0, flags: bool = False) -> Excitation:
    """Design the identification experiment of the configured arm (module docstring).

    Parameters
    ----------
    params : ParameterSet
        The arm (its friction, drive limit, modes and sampling rate).
    duration : float
        Length of the record, s: at least one period of the band's lowest frequency and one
        reversal period.
    band : (float, float), optional
        The multisine's band, Hz, below the Nyquist frequency (default :func:`default_band`).
    amplitude : float, optional
        Peak of the multisine: V open loop (default ``EXCITE_AMPLITUDE_BREAKAWAY_FRACTION`` x
        (F_C + F_SC)), rad closed loop (default ``EXCITE_REFERENCE_AMPLITUDE_RAD``).
    angle_range : (float, float), optional
        Hub-angle range, rad, containing the start angle 0 (default ``EXCITE_ANGLE_RANGE_RAD``).
    mode : str
        One of :data:`MODES`.
    seed : int
        Where the multisine starts in its period (module docstring).
    flags : bool
        Messages name the command line's options (``--band``) instead of the keywords.

    Raises
    ------
    ParameterError
        A bad setting, naming it and the rule; an angle range the open-loop experiment cannot
        keep, with what was tried.
    """
    check(_name("mode", flags), EXCITATION_MODE, mode)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ParameterError(f"{_name('seed', flags)}: must be an integer >= 0, got {seed!r}")
    fs = params.sensors.sample_rate
    nyquist = fs / 2
    band = default_band(params) if band is None else _pair(band, "band", flags)
    if band[0] <= 0:
        raise ParameterError(f"{_name('band', flags)}: its low end must be > 0 Hz (the slow "
                             f"reversals carry the signal below it), got {band[0]:g},{band[1]:g}")
    if band[1] >= nyquist:
        raise ParameterError(f"{_name('band', flags)}: its high end must be below the Nyquist "
                             f"frequency sensors.sample_rate / 2 = {nyquist:g} Hz, got "
                             f"{band[0]:g},{band[1]:g}")
    angle_range = D.EXCITE_ANGLE_RANGE_RAD if angle_range is None else _pair(
        angle_range, "angle_range", flags)
    if not angle_range[0] < 0 < angle_range[1]:
        raise ParameterError(f"{_name('angle_range', flags)}: must contain the start angle 0 "
                             f"inside it, got {angle_range[0]:g},{angle_range[1]:g}")
    rev_period = D.EXCITE_REVERSAL_PERIOD_S
    shortest = max(1 / band[0], rev_period)
    if not (isinstance(duration, int | float) and math.isfinite(duration)) or duration < shortest:
        raise ParameterError(f"{_name('duration', flags)}: must be >= {shortest:g} s (one period "
                             f"of the band's lowest frequency, 1 / {band[0]:g} Hz = "
                             f"{1 / band[0]:g} s, and one reversal period, {rev_period:g} s), "
                             f"got {duration:g}")
    breakaway = params.plant.F_C + params.plant.F_SC
    u_max = params.drive.u_max
    open_loop = mode == "open-loop"
    if amplitude is None:
        amplitude = (D.EXCITE_AMPLITUDE_BREAKAWAY_FRACTION * breakaway if open_loop
                     else D.EXCITE_REFERENCE_AMPLITUDE_RAD)
    if not (isinstance(amplitude, int | float) and math.isfinite(amplitude) and amplitude > 0):
        raise ParameterError(f"{_name('amplitude', flags)}: must be > 0, got {amplitude!r}")
    amplitude = float(amplitude)
    rev_peak = D.EXCITE_BREAKAWAY_FACTOR * breakaway
    checks = []
    if open_loop and math.isfinite(u_max):
        if amplitude > u_max:
            raise ParameterError(f"{_name('amplitude', flags)}: must be <= drive.u_max = "
                                 f"{u_max:g} V, got {amplitude:g}")
        if amplitude + breakaway > u_max:
            raise ParameterError(
                f"{_name('amplitude', flags)}: must be <= drive.u_max - (F_C + F_SC) = "
                f"{u_max - breakaway:.3g} V (the reversals reach the breakaway level "
                f"{breakaway:.3g} V and the voltage stays within drive.u_max = {u_max:g} V), got "
                f"{amplitude:g}")
        rev_peak = min(rev_peak, u_max - amplitude)
    if not open_loop:
        half = (angle_range[1] - angle_range[0]) / 2
        if amplitude >= _CLOSED_LOOP_FILL * half:
            raise ParameterError(f"{_name('amplitude', flags)}: must be < {_CLOSED_LOOP_FILL:g} x "
                                 f"half the angle range = {_CLOSED_LOOP_FILL * half:.3g} rad (room "
                                 f"for the reversals), got {amplitude:g}")

    n = int(round(duration * fs))
    periods = max(1, math.floor(duration * band[0] + 1e-9))
    while n % periods:
        periods -= 1
    rng = np.random.default_rng(seed)
    ms = schroeder_multisine(band=band, period_samples=n // periods, sample_rate=fs,
                             amplitude=amplitude, shift=int(rng.integers(n // periods)))
    t = np.arange(n) / fs
    m = ms.sampled(n)
    nf = natural_frequencies(params, modes=max(2, params.link.modes))
    theta = sliding = None
    adjustments: tuple[str, ...] = ()
    scales: list[float] = []
    if open_loop:
        rev_peak, rev_period, scales, theta, theta_dot, adjustments = _open_loop(
            params, m, peak=rev_peak, period=rev_period, angle_range=angle_range, flags=flags)
        reversal = rev_peak * _reversal_wave(n, int(round(rev_period * fs / 2)), scales)
        u, theta_d = m + reversal, None
        sliding = float(np.mean(np.abs(theta_dot) > params.friction.v_stick))
        limit = "none" if math.isinf(u_max) else f"{u_max:g} V"
        checks += [f"|u| <= drive.u_max ({limit}): peak {np.abs(u).max():.3g} V",
                   f"simulated hub angle within [{angle_range[0]:.3g}, {angle_range[1]:.3g}] rad: "
                   f"[{theta.min():.3g}, {theta.max():.3g}] rad, sliding {100 * sliding:.0f} % "
                   "of the time"]
    else:
        low, high = angle_range
        centre, half = (low + high) / 2, (high - low) / 2
        rev_peak = _CLOSED_LOOP_FILL * half - amplitude
        fade = np.where(t < _FADE_IN_S, 0.5 * (1 - np.cos(np.pi * t / _FADE_IN_S)), 1.0)
        reversal = rev_peak * _reversal_wave(n, int(round(rev_period * fs / 2)))
        theta_d, u = fade * (centre + reversal + m), None
        checks.append(f"reference within [{low:.3g}, {high:.3g}] rad: [{theta_d.min():.3g}, "
                      f"{theta_d.max():.3g}] rad (the hub follows it with the configured law's "
                      "tracking error, not simulated here)")
    checks.append(f"multisine crest factor {ms.crest_factor:.3f} (Schroeder phases; bound "
                  f"{CREST_FACTOR_BOUND:g})")
    return Excitation(mode=mode, t=t, sample_rate=fs, u=u, theta_d=theta_d, multisine=ms, reversal=reversal,
                      duration=n / fs, band=band, amplitude=amplitude, angle_range=angle_range,
                      seed=seed, reversal_peak=float(rev_peak), reversal_period=float(rev_period),
                      reversal_scales=tuple(scales), theta=theta, sliding_fraction=sliding,
                      breakaway=breakaway, u_max=u_max, free_hub_hz=nf.free_model,
                      clamped_hub_hz=nf.clamped_model, checks=tuple(checks),
                      adjustments=adjustments)


# -- the predicted standard errors ----------------------------------------------------------------------

def check_keys(params: ParameterSet, keys: Sequence[str] | None, *,
               flags: bool = False) -> tuple[str, ...]:
    """The keys to estimate (default ``EXCITE_KEYS``), each one the estimator can estimate
    (:func:`flexdesign.analysis.identify.estimation_keys`).

    Raises
    ------
    ParameterError
        An unknown key (with the closest known one) or one the model cannot estimate.
    """
    keys = D.EXCITE_KEYS if keys is None else tuple(keys)
    try:
        estimation_keys(params, keys)
    except ParameterError as exc:
        raise ParameterError(f"{_name('keys', flags)}: {exc}") from None
    return keys


def predicted_standard_errors(params: ParameterSet, excitation: Excitation, *,
                              keys: Sequence[str]) -> dict[str, float] | None:
    """Predicted standard errors of ``keys`` for the open-loop experiment, from the Fisher
    information of the model at the configured values with the configured sensor noise
    (:func:`flexdesign.analysis.identify.predicted_errors`); None when the experiment is closed
    loop (the prediction is the open loop's)."""
    if excitation.mode != "open-loop":
        return None
    return dict(predicted_errors(params, t=excitation.t, u=excitation.u, keys=tuple(keys)))


# -- the plot and the files --------------------------------------------------------------------------------

def excitation_plot(excitation: Excitation):
    """Three panels: the signal and its parts; its amplitude spectrum against the model's natural
    frequencies and the band; the simulated hub angle (the reference, closed loop) within the
    angle range."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    exc = excitation
    sig, unit = exc.signal, exc.unit
    fig, (ax_s, ax_f, ax_a) = plt.subplots(3, 1, figsize=(9, 9), constrained_layout=True)
    name = "u" if exc.mode == "open-loop" else "theta_d"
    ax_s.plot(exc.t, sig, lw=0.5, label=f"{name} (multisine + reversals)")
    ax_s.plot(exc.t, exc.reversal, lw=1.2, label="reversals")
    if exc.mode == "open-loop":
        for sign in (1, -1):
            ax_s.axhline(sign * exc.breakaway, color="0.5", ls=":", lw=0.8,
                         label="breakaway F_C + F_SC" if sign > 0 else None)
            if math.isfinite(exc.u_max):
                ax_s.axhline(sign * exc.u_max, color="r", ls="--", lw=0.8,
                             label="drive.u_max" if sign > 0 else None)
    ax_s.set(xlabel="t [s]", ylabel=f"{name} [{unit}]", title=f"{exc.mode} excitation, "
             f"{exc.duration:g} s, band {exc.band[0]:g}-{exc.band[1]:.3g} Hz")
    ax_s.legend(loc="upper right", fontsize=7)

    n = len(sig)
    freq = np.fft.rfftfreq(n, d=exc.t[1])
    spec = 2 * np.abs(np.fft.rfft(sig)) / n
    ax_f.semilogy(freq[1:], np.maximum(spec[1:], 1e-12), lw=0.6, label="amplitude spectrum")
    ax_f.axvspan(*exc.band, color="C2", alpha=0.1, label="band")
    for i, f in enumerate(exc.free_hub_hz):
        ax_f.axvline(f, color="C3", ls="--", lw=0.8, label="free-hub modes" if i == 0 else None)
    for i, f in enumerate(exc.clamped_hub_hz):
        ax_f.axvline(f, color="C4", ls=":", lw=0.8, label="clamped-hub modes" if i == 0 else None)
    top = max(exc.band[1], max(exc.free_hub_hz)) * 1.3
    ax_f.set(xlim=(0, min(top, freq[-1])), ylim=(max(spec.max() * 1e-6, 1e-12), spec.max() * 3),
             xlabel="f [Hz]", ylabel=f"|{name}| [{unit}]")
    ax_f.legend(loc="upper right", fontsize=7)

    low, high = exc.angle_range
    if exc.theta is not None:
        ax_a.plot(exc.t, exc.theta, lw=0.8, label="simulated hub angle (open loop)")
    else:
        ax_a.plot(exc.t, exc.theta_d, lw=0.6, label="reference theta_d")
    for i, v in enumerate((low, high)):
        ax_a.axhline(v, color="r", ls="--", lw=0.8, label="angle range" if i == 0 else None)
    ax_a.set(xlabel="t [s]", ylabel="theta [rad]")
    ax_a.legend(loc="upper right", fontsize=7)
    return fig


def write_excitation(excitation: Excitation, out_dir: str | Path, *, params: ParameterSet,
                     keys: Sequence[str] | None = None,
                     errors: dict[str, float] | None = None) -> list[Path]:
    """Write the signal file (``voltage.csv``, columns ``t,u`` in s and V, or ``reference.csv``,
    ``t,theta_d`` in s and rad), ``excite.png`` and ``excite.json`` (the settings, the checks and
    the predicted standard errors of ``keys``, :func:`predicted_standard_errors`) into
    ``out_dir``; returns the paths, each written whole."""
    out = Path(out_dir)
    keys = check_keys(params, keys)
    exc = excitation
    column = "u" if exc.mode == "open-loop" else "theta_d"
    csv = out / ("voltage.csv" if exc.mode == "open-loop" else "reference.csv")
    rows = np.column_stack([exc.t, exc.signal])
    with atomic_path(csv) as tmp:
        np.savetxt(tmp, rows, delimiter=",", header=f"t,{column}", comments="", fmt="%.9g")
    png = out / "excite.png"
    fig = excitation_plot(exc)
    with atomic_path(png) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    import matplotlib.pyplot as plt

    plt.close(fig)
    if errors is None:
        errors = predicted_standard_errors(params, exc, keys=keys)
    note = (None if errors is not None else "closed loop: the prediction is of the open-loop "
            "experiment")
    use = (f"open loop: flexdesign run --voltage {csv.name}" if exc.mode == "open-loop" else
           f'closed loop with the configured law: [trajectory] kind = "file", file = "{csv.name}"')
    data = exc.as_dict() | {"config": params.name, "signal_file": csv.name,
                            "signal_columns": {"t": "s", column: exc.unit}, "use": use,
                            "keys": list(keys),
                            "predicted_standard_errors": errors,
                            "predicted_standard_errors_note": note}
    return [csv, png, write_json(out / "excite.json", data)]


def run_excite(params: ParameterSet, out_dir: str | Path, *, keys: Sequence[str] | None = None,
               duration: float = D.DURATION_S, band: tuple[float, float] | None = None,
               amplitude: float | None = None, angle_range: tuple[float, float] | None = None,
               mode: str = D.EXCITE_MODE, seed: int = 0,
               flags: bool = False) -> tuple[Excitation, list[Path]]:
    """``flexdesign excite``: the keys checked (:func:`check_keys`), the experiment designed
    (:func:`design_excitation`, same settings) and written (:func:`write_excitation`); returns
    the experiment, the predicted standard errors (None closed loop) and the paths written.
    Nothing is written when a setting is refused."""
    keys = check_keys(params, keys, flags=flags)
    excitation = design_excitation(params, duration=duration, band=band, amplitude=amplitude,
                                   angle_range=angle_range, mode=mode, seed=seed, flags=flags)
    errors = predicted_standard_errors(params, excitation, keys=keys)
    return excitation, errors, write_excitation(excitation, out_dir, params=params, keys=keys,
                                                errors=errors)


def errors_summary(errors: dict[str, float] | None, params: ParameterSet) -> str:
    """Lines for the terminal: each key's predicted standard error, absolute and relative to its
    configured value (the closed loop: why there is none)."""
    if errors is None:
        return "  predicted standard errors: none (closed loop: the prediction is the open loop's)"
    values = dict(zip((k.key for k in estimation_keys(params, list(errors))),
                      (k.start for k in estimation_keys(params, list(errors))), strict=True))
    width = max(map(len, errors))
    lines = ["  predicted standard errors (Fisher information at the configured values, white "
             "sensor noise: a lower bound, the fit's errors are larger where the hub sticks and "
             "the encoder's quantisation error lasts):"]
    for key, se in errors.items():
        rel = se / abs(values[key]) if values[key] else math.inf
        lines.append(f"    {key:<{width}}  +- {se:.3g}  ({100 * rel:.2g} % of {values[key]:.4g})"
                     + ("  NOT IDENTIFIABLE by this experiment"
                        if rel > D.IDENTIFY_MAX_RELATIVE_ERROR else ""))
    return "\n".join(lines)
