"""Frequency responses from a log: the Welch H1 estimate, modes read from it, and the model's.

The non-parametric cross-check of an identification (``docs/frf.md``): from the voltage ``u`` and
the logged hub angle and curvature, the responses u -> theta_dot and u -> w''(0) with their
coherence, the natural frequencies and damping ratios of the lightly damped modes read from them,
and the same responses of a parameter set's linearised plant, drawn on one Bode plot.

Estimate (:func:`estimate_frf`)
    H1 = S_uy / S_uu with the Welch averages of :func:`scipy.signal.csd` and
    :func:`scipy.signal.welch` (Hann window, half-overlapping segments), and the magnitude-squared
    coherence of :func:`scipy.signal.coherence` on the same segments.  H1 is unbiased by noise on
    the output; noise on the input (or a torque that enters with it, e.g. the Coulomb friction
    switching at a velocity reversal) lowers the coherence and, where it correlates with u, biases
    H1.  The default segment is :data:`flexdesign.defaults.FRF_SEGMENT_S` long (at most half the
    record, so that three segments are averaged).

theta_dot (:func:`hub_velocity_frf`)
    The encoder logs a quantised angle, not the velocity.  The response u -> theta_dot is the
    estimate of u -> theta multiplied by j omega: differentiation is linear and commutes with the
    cross-spectrum, so this is the response of the exact derivative at every frequency below
    Nyquist, where a central difference of the log has the gain sin(omega h) / (omega h) (-1.6 % at
    50 Hz, -10 % at 125 Hz at 1 kHz) and a backward difference adds half a sample of delay.  The
    noise is the same either way (H1 is linear in the output; the coherence is that of u -> theta).
    The angle of a sliding hub drifts: its segments are detrended linearly, so that a ramp does not
    leak through the window into every bin.

Closed loop (``reference=``)
    With a controller in the loop the voltage is correlated with the output's noise (it feeds
    back), and H1 is biased towards minus the inverse of the controller where the noise
    dominates.  Given the reference r the controller tracks (uncorrelated with the noise), the
    estimate is H = S_ry / S_ru, the ratio of the two closed-loop responses r -> y and r -> u
    (the joint input-output method of closed-loop identification: Ljung, "System Identification",
    2nd ed., ch. 13), and the coherence is that of r and y.

Modes (:func:`modal_estimates`)
    Each peak of |H| with a high coherence is fitted, over the bins around it down to half its
    magnitude (at least three each side), with one second-order resonance plus a background,
    H(s) = (b_0 + b_1 s + b_2 s^2) / (s^2 + a_1 s + a_0): first linearly (Levy 1959,
    "Complex-curve fitting", IRE Trans. Autom. Control AC-4; the single-mode rational-fraction fit
    of Richardson & Formenti 1982), then by weighted nonlinear least squares
    (:func:`scipy.optimize.least_squares`) with each bin weighted by the inverse of the random
    error of H1, |H| sqrt(1 - gamma^2) / (|gamma| sqrt(2 n_d)) (Bendat & Piersol, "Random Data",
    4th ed., ch. 9: the random error of a gain-factor estimate).  omega_n = sqrt(a_0),
    zeta = a_1 / (2 omega_n); their standard errors follow from the fit's Jacobian.
    ``method="half_power"`` reads zeta = (f_2 - f_1) / (2 f_n) from the -3 dB points instead
    (Ewins, "Modal Testing", 2nd ed.), which needs several bins inside the half-power band.

Model (:func:`sliding_model`, :func:`model_frf`)
    The plant's own Jacobians (:func:`flexdesign.closedloop.plant_jacobians`) at a steady slide:
    hub at the velocity ``velocity`` (:data:`flexdesign.defaults.FRF_SLIDING_VELOCITY`), link
    undeformed, the voltage that holds the slide (it equals the friction torque there).  A hub
    that is stuck does not respond to the voltage at all, so an FRF can only be measured while the
    hub slides; past the Stribeck velocity the static friction model's slope there is the viscous
    F_V (the Stribeck term has decayed as exp(-(v / theta_dot_s)^2)), which is the dwell model of
    the check (:func:`flexdesign.closedloop.dwell_model`, sliding branch) as well.  For LuGre the
    bristle state sits at its steady deflection and the slide's velocity sets its pole.
    ``sample_time`` gives the response of the zero-order-held, sampled plant, which is what a log
    of a digitally commanded voltage shows (about half a sample of extra lag).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from math import isfinite, pi

import control as ct
import numpy as np
from scipy import optimize, signal

from flexdesign.closedloop import plant_jacobians
from flexdesign.defaults import FRF_MIN_COHERENCE, FRF_SEGMENT_S, FRF_SLIDING_VELOCITY
from flexdesign.errors import ParameterError
from flexdesign.params import ParameterSet
from flexdesign.plant import build_plant

__all__ = [
    "OUTPUTS",
    "FrfEstimate",
    "ModalEstimate",
    "uniform_sample_time",
    "estimate_frf",
    "hub_velocity_frf",
    "arm_frf",
    "modal_estimates",
    "sliding_model",
    "model_frf",
    "model_modes",
    "frf_plot",
]

#: The responses of the arm from the voltage u [V], by output name: the unit of H.
OUTPUTS: dict[str, str] = {"theta_dot": "rad/(V.s)", "w0pp": "1/(V.m)", "theta": "rad/V"}
#: Input PSD, relative to its largest, below which a bin is drawn as not excited (:func:`frf_plot`).
_QUIET = 1e-6
#: A peak is read as a mode only where the input's power is at least this fraction of its largest
#: (inside the excited band; beyond it the output is noise).
_EXCITED = 1e-5
#: Largest step of a log's time column relative to its median step that still counts as uniform.
_JITTER = 0.01


@dataclass(frozen=True)
class FrfEstimate:
    """A frequency response estimated from a log (:func:`estimate_frf`).

    Attributes
    ----------
    f : ndarray
        Frequencies, Hz (0 to the Nyquist frequency in steps of fs / nperseg).
    H : ndarray of complex
        H1 estimate S_uy / S_uu at ``f``.
    coherence : ndarray
        Magnitude-squared coherence gamma^2 in [0, 1] at ``f``.
    fs : float
        Sample rate of the log, Hz.
    nperseg : int
        Samples per Welch segment (resolution fs / nperseg).
    window, detrend : str
        Window and per-segment detrending of the Welch averages.
    segments : int
        Number of half-overlapping segments averaged.
    output, unit : str
        What H is the response of (``"w0pp"``, ...) and its unit.
    input_psd : ndarray
        Welch power spectral density of the input S_uu, V^2/Hz: bins where the input has next to
        no power (outside a multisine's band) carry no information on H.
    estimator : str
        ``"H1"`` (S_uy / S_uu) or ``"S_ry/S_ru"`` (closed loop, with the reference r).
    """

    f: np.ndarray
    H: np.ndarray
    coherence: np.ndarray
    fs: float
    nperseg: int
    window: str
    detrend: str
    segments: int
    output: str = "y"
    unit: str = ""
    input_psd: np.ndarray | None = None
    estimator: str = "H1"

    @property
    def resolution_hz(self) -> float:
        """Bin width fs / nperseg, Hz."""
        return self.fs / self.nperseg

    def as_dict(self, *, data: bool = False) -> dict[str, object]:
        """JSON-ready settings (and with ``data`` the arrays: f, Re H, Im H, coherence)."""
        out: dict[str, object] = {
            "output": self.output, "unit": self.unit, "fs_hz": self.fs, "nperseg": self.nperseg,
            "resolution_hz": self.resolution_hz, "window": self.window, "detrend": self.detrend,
            "segments": self.segments, "estimator": self.estimator}
        if data:
            out |= {"f_hz": self.f.tolist(), "H_real": self.H.real.tolist(),
                    "H_imag": self.H.imag.tolist(), "coherence": self.coherence.tolist()}
        return out


@dataclass(frozen=True)
class ModalEstimate:
    """One lightly damped mode: natural frequency and damping ratio.

    Attributes
    ----------
    frequency_hz, damping : float
        Natural frequency f_n [Hz] and damping ratio zeta.
    frequency_std_hz, damping_std : float
        Their standard errors (NaN where the method gives none): the random error only, not the
        window's resolution bias (``docs/frf.md``).
    peak_hz : float
        Frequency of the peak of |H| (of the pole, for the model).
    band_hz : tuple of float
        The frequencies the estimate was read from.
    coherence : float
        Coherence at the peak (NaN for the model).
    method : str
        ``"fit"``, ``"half_power"`` or ``"model"``.
    output : str
        The response it was read from.
    """

    frequency_hz: float
    damping: float
    frequency_std_hz: float
    damping_std: float
    peak_hz: float
    band_hz: tuple[float, float]
    coherence: float
    method: str
    output: str

    def as_dict(self) -> dict[str, object]:
        """JSON-ready dictionary."""
        return {"frequency_hz": self.frequency_hz, "damping": self.damping,
                "frequency_std_hz": self.frequency_std_hz, "damping_std": self.damping_std,
                "peak_hz": self.peak_hz, "band_hz": list(self.band_hz),
                "coherence": self.coherence, "method": self.method, "output": self.output}


def _column(name: str, values, n: int | None = None) -> np.ndarray:
    a = np.asarray(values, dtype=float)
    if a.ndim != 1:
        raise ParameterError(f"{name}: must be a 1-D array, got shape {a.shape}")
    if n is not None and a.size != n:
        raise ParameterError(f"{name}: must have as many samples as t ({n}), got {a.size}")
    bad = np.flatnonzero(~np.isfinite(a))
    if bad.size:
        raise ParameterError(f"{name}: must be finite, got {a[bad[0]]} at row {bad[0]}")
    return a


def uniform_sample_time(t) -> float:
    """The sample time of a log's time column [s], checked uniform.

    Raises
    ------
    ParameterError
        ``t`` not 1-D, shorter than 2 samples, not finite, or a step that differs from the median
        step by more than 1 % (the row is named).
    """
    t = _column("t", t)
    if t.size < 2:
        raise ParameterError(f"t: needs at least 2 samples, got {t.size}")
    dt = np.diff(t)
    h = float(np.median(dt))
    if not h > 0:
        raise ParameterError(f"t: must increase, got a median step of {h} s")
    bad = np.flatnonzero(np.abs(dt - h) > _JITTER * h)
    if bad.size:
        k = int(bad[0])
        raise ParameterError(f"t: the sample time must be uniform (every step within "
                             f"{_JITTER:.0%} of the median {h:.6g} s), got a step of "
                             f"{dt[k]:.6g} s from row {k} to row {k + 1}")
    return h


def _segments(n: int, nperseg: int) -> int:
    return 1 + (n - nperseg) // (nperseg // 2)


def estimate_frf(t, u, y, *, nperseg: int | None = None, window: str = "hann",
                 detrend: str = "constant", output: str = "y", unit: str = "",
                 reference=None) -> FrfEstimate:
    """Welch H1 estimate of the frequency response u -> y and its coherence.

    Parameters
    ----------
    t : array_like
        Sample times, s, uniform (:func:`uniform_sample_time`).
    u, y : array_like
        Input and output, one sample per entry of ``t``.
    nperseg : int, optional
        Samples per segment; default :data:`~flexdesign.defaults.FRF_SEGMENT_S` seconds, at most
        half the record.  Segments overlap by half.
    window : str
        Window of :func:`scipy.signal.get_window` (default Hann).
    detrend : {"constant", "linear"}
        What is removed from each segment before its transform.
    output, unit : str
        Name and unit of the response, carried on the result.
    reference : array_like, optional
        In closed loop, the reference the controller tracked: H = S_ry / S_ru and the coherence
        of r and y (module docstring).

    Returns
    -------
    FrfEstimate

    Raises
    ------
    ParameterError
        Bad time column, arrays of other lengths or with NaN, an input without variance, or a
        segment length that leaves fewer than two segments.
    """
    h = uniform_sample_time(t)
    n = len(t)
    u = _column("u", u, n)
    y = _column(output, y, n)
    if np.ptp(u) == 0:
        raise ParameterError("u: is constant; a frequency response needs an input that varies")
    if detrend not in ("constant", "linear"):
        raise ParameterError(f"detrend: must be 'constant' or 'linear', got {detrend!r}")
    fs = 1.0 / h
    if nperseg is None:
        nperseg = min(int(round(FRF_SEGMENT_S * fs)), n // 2)
    if not isinstance(nperseg, (int, np.integer)) or nperseg < 8:
        raise ParameterError(f"nperseg: must be an integer >= 8, got {nperseg!r}")
    nperseg = int(nperseg)
    if nperseg > n or _segments(n, nperseg) < 2:
        raise ParameterError(f"nperseg: a segment of {nperseg} samples leaves fewer than two "
                             f"segments in a record of {n} samples (the coherence of one "
                             "segment is 1 whatever the data)")
    try:
        signal.get_window(window, nperseg)
    except ValueError as exc:
        raise ParameterError(f"window: {window!r} is not a scipy.signal window ({exc})") from None
    opts = dict(fs=fs, window=window, nperseg=nperseg, noverlap=nperseg // 2, detrend=detrend)
    _, s_uu = signal.welch(u, **opts)
    if reference is None:
        f, s_uy = signal.csd(u, y, **opts)
        _, coh = signal.coherence(u, y, **opts)
        den = s_uu
    else:
        r = _column("reference", reference, n)
        if np.ptp(r) == 0:
            raise ParameterError("reference: is constant; a closed-loop estimate needs a "
                                 "reference that varies")
        f, s_uy = signal.csd(r, y, **opts)  # S_ry
        _, den = signal.csd(r, u, **opts)  # S_ru
        _, coh = signal.coherence(r, y, **opts)
    with np.errstate(divide="ignore", invalid="ignore"):
        hh = np.where(np.abs(den) > 0, s_uy / den, np.nan + 0j)
    return FrfEstimate(f=f, H=hh, coherence=np.clip(np.nan_to_num(coh), 0.0, 1.0), fs=fs,
                       nperseg=nperseg, window=window, detrend=detrend,
                       segments=_segments(n, nperseg), output=output, unit=unit,
                       input_psd=s_uu, estimator="H1" if reference is None else "S_ry/S_ru")


def hub_velocity_frf(t, u, theta, *, nperseg: int | None = None, window: str = "hann",
                     reference=None) -> FrfEstimate:
    """u -> theta_dot from the logged (quantised) hub angle: the estimate of u -> theta with
    linear detrending, times j omega (module docstring)."""
    est = estimate_frf(t, u, theta, nperseg=nperseg, window=window, detrend="linear",
                       output="theta", unit=OUTPUTS["theta"], reference=reference)
    return replace(est, H=est.H * (2j * pi * est.f), output="theta_dot", unit=OUTPUTS["theta_dot"])


def arm_frf(t, u, *, theta, w0pp, nperseg: int | None = None, window: str = "hann",
            reference=None) -> dict[str, FrfEstimate]:
    """The two responses of an arm's log: ``{"theta_dot": u -> theta_dot, "w0pp": u -> w''(0)}``.

    ``theta`` is the hub angle [rad], ``w0pp`` the gauge's curvature [1/m], ``u`` the voltage [V];
    ``reference`` the hub-angle reference of a closed-loop log (the module docstring).
    """
    return {"theta_dot": hub_velocity_frf(t, u, theta, nperseg=nperseg, window=window,
                                          reference=reference),
            "w0pp": estimate_frf(t, u, w0pp, nperseg=nperseg, window=window, output="w0pp",
                                 unit=OUTPUTS["w0pp"], reference=reference)}


# ---------------------------------------------------------------------------------------------
# modes from the data


def _band_around(mag: np.ndarray, k: int, lo: int, hi: int) -> tuple[int, int]:
    """Bins around peak k down to half its magnitude (at least 3 each side), within [lo, hi]."""
    half = mag[k] / 2
    a = k
    while a > lo and mag[a - 1] > half and mag[a - 1] <= mag[a] * 1.5:
        a -= 1
    b = k
    while b < hi and mag[b + 1] > half and mag[b + 1] <= mag[b] * 1.5:
        b += 1
    return max(lo, min(a, k - 3)), min(hi, max(b, k + 3))


def _resonance(w: np.ndarray, x: np.ndarray) -> np.ndarray:
    s = 1j * w
    a0, a1, b0, b1, b2 = x
    return (b0 + b1 * s + b2 * s * s) / (s * s + a1 * s + a0)


def _fit(est: FrfEstimate, a: int, b: int, k: int, *,
         inside: bool) -> tuple[float, float, float, float] | None:
    """Second-order resonance fitted to bins a..b (module docstring); None if no resonance (with
    ``inside``, also when its half-power band is wider than the bins: a broad fit to a spike)."""
    sel = np.arange(a, b + 1)
    sel = sel[np.isfinite(est.H[sel]) & (np.abs(est.H[sel]) > 0)]
    if sel.size < 7:
        return None
    w0 = 2 * pi * est.f[k]
    w = 2 * pi * est.f[sel] / w0  # frequencies scaled by the peak's
    hh = est.H[sel]
    g2 = np.clip(est.coherence[sel], 1e-6, 1 - 1e-9)
    sigma = np.abs(hh) * np.sqrt((1 - g2) / g2 / (2 * est.segments))
    sigma = np.maximum(sigma, 1e-3 * np.abs(hh).max())
    s = 1j * w
    # Levy: H (s^2 + a1 s + a0) = b0 + b1 s + b2 s^2, linear in the real unknowns
    m = np.column_stack([hh, hh * s, -np.ones_like(s), -s, -s * s]) / sigma[:, None]
    rhs = -hh * s * s / sigma
    x0, *_ = np.linalg.lstsq(np.vstack([m.real, m.imag]), np.concatenate([rhs.real, rhs.imag]),
                             rcond=None)

    def residual(x: np.ndarray) -> np.ndarray:
        r = (_resonance(w, x) - hh) / sigma
        return np.concatenate([r.real, r.imag])

    sol = optimize.least_squares(residual, x0, method="lm")
    a0, a1 = sol.x[:2]
    if not (a0 > 0 and a1 > 0):
        return None
    wn = np.sqrt(a0)
    zeta = a1 / (2 * wn)
    if not (zeta < 1 and w[0] <= wn <= w[-1]):
        return None
    bandwidth = 2 * zeta * wn * est.f[k]
    if bandwidth < est.resolution_hz:
        return None  # narrower than a bin: not a mode this estimate can resolve (a noise spike)
    if inside and bandwidth > est.f[b] - est.f[a]:
        return None
    dof = max(2 * w.size - sol.x.size, 1)
    scale = float(np.sum(sol.fun**2)) / dof
    try:
        cov = np.linalg.inv(sol.jac.T @ sol.jac) * max(scale, 1.0)
    except np.linalg.LinAlgError:
        cov = np.full((5, 5), np.nan)
    # f_n = f_pk sqrt(a0), zeta = a1 / (2 sqrt(a0)): gradients with respect to (a0, a1)
    g_f = np.array([0.5 / wn, 0.0]) * est.f[k]
    g_z = np.array([-a1 / (4 * a0 * wn), 1 / (2 * wn)])
    c2 = cov[:2, :2]
    return (float(wn * est.f[k]), float(zeta), float(np.sqrt(g_f @ c2 @ g_f)),
            float(np.sqrt(g_z @ c2 @ g_z)))


def _crossing(f: np.ndarray, mag: np.ndarray, k: int, level: float, step: int) -> float | None:
    j = k
    while 0 < j < len(f) - 1 and mag[j] > level:
        j += step
    if mag[j] > level:
        return None
    i = j - step  # mag[i] > level >= mag[j]
    return float(np.interp(level, [mag[j], mag[i]], [f[j], f[i]]))


def _half_power(est: FrfEstimate, k: int) -> tuple[float, float, float, float] | None:
    mag = np.abs(np.nan_to_num(est.H))
    if not 1 <= k <= len(mag) - 2:
        return None
    level = mag[k] / np.sqrt(2)
    f1 = _crossing(est.f, mag, k, level, -1)
    f2 = _crossing(est.f, mag, k, level, +1)
    if f1 is None or f2 is None:
        return None
    # the peak of a parabola through the three bins around k
    y0, y1, y2 = np.log(mag[k - 1:k + 2])
    d = y0 - 2 * y1 + y2
    fn = est.f[k] + (0.5 * (y0 - y2) / d if d < 0 else 0.0) * est.resolution_hz
    return float(fn), float((f2 - f1) / (2 * fn)), float("nan"), float("nan")


def modal_estimates(frf: FrfEstimate, *, bands: Sequence[tuple[float, float]] | None = None,
                    min_coherence: float = FRF_MIN_COHERENCE,
                    method: str = "fit") -> list[ModalEstimate]:
    """Natural frequencies and damping ratios of the lightly damped modes of a response.

    Parameters
    ----------
    frf : FrfEstimate
        Typically u -> w''(0), whose peaks are the modes (the curvature sees every mode).
    bands : sequence of (f_lo, f_hi), optional
        One mode per band, Hz: the highest |H| in the band, fitted over the band.  Default: every
        peak of |H| that stands 6 dB above its surroundings (:func:`scipy.signal.find_peaks`
        prominence) with a mean coherence of at least ``min_coherence`` over its five bins, inside
        the excited band (input power at least 1e-5 of its largest), fitted over the bins around
        it down to half its magnitude (all excited, their median coherence at least
        ``min_coherence``); a fitted resonance whose half-power band is narrower than one bin or
        wider than those bins is a noise spike, not a mode, and is left out.
    min_coherence : float
        Least coherence at a peak (default :data:`~flexdesign.defaults.FRF_MIN_COHERENCE`).
    method : {"fit", "half_power"}
        The local second-order fit or the half-power bandwidth (module docstring).

    Returns
    -------
    list of ModalEstimate
        By frequency.  Without ``bands``, a peak the method cannot read (no resonance in the
        fitted bins, a half-power point outside the record) is left out.

    Notes
    -----
    With a model at hand, pass bands around its modes (e.g. 0.6 to 1.4 times each frequency of
    :func:`model_modes`).  The search without bands is for a response of unknown modes: where
    the response is near the noise floor it can take a bump of the noise for a mode, and it
    misses a mode whose peak is less coherent than ``min_coherence`` (measured on the rig logs
    of ``benchmarks/frf.py``: ``docs/frf.md``).

    Raises
    ------
    ParameterError
        A bad band, a band with no resonance in it, an unknown method.
    """
    if method not in ("fit", "half_power"):
        raise ParameterError(f"method: must be 'fit' or 'half_power', got {method!r}")
    if not 0 <= min_coherence < 1:
        raise ParameterError(f"min_coherence: must be in [0, 1), got {min_coherence}")
    f, mag = frf.f, np.abs(np.nan_to_num(frf.H))
    last = len(f) - 1
    candidates: list[tuple[int, int, int, int | None]] = []  # (peak, lo, hi, band index)
    if bands is None:
        peaks, _ = signal.find_peaks(np.log(np.maximum(mag, 1e-300)), prominence=np.log(2))
        psd = frf.input_psd if frf.input_psd is not None else np.ones_like(f)
        excited = psd >= _EXCITED * psd.max()
        for k in peaks:
            # a mode is read where the input drives the output: coherent around the peak (not one
            # lucky bin of noise) and inside the excited band
            if not (k >= 4 and k <= last - 4 and frf.coherence[k - 2:k + 3].mean() >= min_coherence
                    and excited[k]):
                continue
            a, b = _band_around(mag, int(k), 1, last)
            # ... and over the bins it is fitted on
            if excited[a:b + 1].all() and np.median(frf.coherence[a:b + 1]) >= min_coherence:
                candidates.append((int(k), a, b, None))
    else:
        for i, band in enumerate(bands):
            lo, hi = (float(v) for v in band)
            if not (isfinite(lo) and isfinite(hi) and 0 < lo < hi <= f[-1]):
                raise ParameterError(f"bands[{i}]: must be 0 < f_lo < f_hi <= {f[-1]:g} Hz "
                                     f"(the Nyquist frequency), got ({lo:g}, {hi:g})")
            a, b = int(np.searchsorted(f, lo)), int(np.searchsorted(f, hi, side="right")) - 1
            if b - a < 6:
                raise ParameterError(f"bands[{i}]: ({lo:g}, {hi:g}) Hz holds {b - a + 1} bins; a "
                                     f"mode needs at least 7 (resolution {frf.resolution_hz:g} Hz)")
            k = a + int(np.argmax(mag[a:b + 1]))
            candidates.append((k, a, b, i))
    out = []
    for k, a, b, i in candidates:
        got = _fit(frf, a, b, k, inside=i is None) if method == "fit" else _half_power(frf, k)
        if got is None:
            if i is not None:
                raise ParameterError(f"bands[{i}]: no lightly damped resonance in "
                                     f"{f[a]:g}-{f[b]:g} Hz ({method})")
            continue
        fn, zeta, sf, sz = got
        out.append(ModalEstimate(frequency_hz=fn, damping=zeta, frequency_std_hz=sf,
                                 damping_std=sz, peak_hz=float(f[k]),
                                 band_hz=(float(f[a]), float(f[b])),
                                 coherence=float(frf.coherence[k]), method=method,
                                 output=frf.output))
    return sorted(out, key=lambda m: m.frequency_hz)


# ---------------------------------------------------------------------------------------------
# the model's responses


def sliding_model(params: ParameterSet, *, modes: int | None = None,
                  velocity: float = FRF_SLIDING_VELOCITY) -> ct.StateSpace:
    """The plant linearised at a steady slide, from u [V] to (theta, theta_dot, w0pp).

    Hub at ``velocity`` [rad/s], link undeformed, the drive's and the bristles' states at their
    steady values, u the voltage that holds the slide (module docstring).  ``w0pp`` is the gauge's
    signal (through its analogue low-pass when it has one).

    Raises
    ------
    ParameterError
        A velocity that is not above the static model's stick band, or a slide the drive's
        voltage limit cannot hold.
    """
    plant = build_plant(params, modes=modes)
    jac = plant_jacobians(params, plant)
    system = jac.system
    v_stick = params.friction.v_stick if plant.friction_model == "static" else 0.0
    if not (isfinite(velocity) and velocity > v_stick):
        raise ParameterError(f"velocity: must be above the stick band ({v_stick:g} rad/s) for the "
                             f"hub to slide, got {velocity}")
    values = dict(plant.nominal)
    p = np.array([values[v.name] for v in system.parameters])
    nx = system.x.numel()
    n = plant.n_modes
    free = [i for i in range(nx) if i not in (0, n + 1)]  # every state but theta and theta_dot
    x = np.zeros(nx)
    x[n + 1] = velocity
    uu = np.array([0.0, 0.0])
    for _ in range(50):  # Newton on (free states, u): every derivative but d theta/dt is zero
        dx, _, a, b, _, _ = (np.array(v) for v in jac.function(x, uu, p))
        r = dx.ravel()[1:]
        if np.max(np.abs(r)) < 1e-12:
            break
        m = np.column_stack([a[1:, free], b[1:, 0]])
        step = np.linalg.solve(m, r)
        x[free] -= step[:-1]
        uu[0] -= step[-1]
    else:
        raise ParameterError(f"velocity: no steady slide at {velocity} rad/s (the drive's limit "
                             f"u_max = {params.drive.u_max} V cannot hold it)")
    _, _, a, b, c, d = (np.array(v) for v in jac.function(x, uu, p))
    names = [v.name for v in system.outputs]
    rows = [names.index(o) for o in ("theta", "theta_dot", "w0pp")]
    return ct.ss(a, b[:, :1], c[rows], d[rows][:, :1], states=[v.name for v in system.states],
                 inputs=["u"], outputs=["theta", "theta_dot", "w0pp"], name="sliding plant")


def model_frf(params: ParameterSet, f, *, output: str, modes: int | None = None,
              velocity: float = FRF_SLIDING_VELOCITY,
              sample_time: float | None = None) -> np.ndarray:
    """The model's frequency response u -> ``output`` at the frequencies ``f`` [Hz].

    Parameters
    ----------
    params : ParameterSet
        The model (the start, or the identified parameter set).
    f : array_like
        Frequencies, Hz.
    output : {"theta_dot", "w0pp", "theta"}
        The response.
    modes : int, optional
        Assumed modes N (default ``params.link.modes``).
    velocity : float
        Hub velocity of the slide it is linearised at, rad/s (:func:`sliding_model`).
    sample_time : float, optional
        With a sample time h [s], the response of the zero-order-held plant sampled at h (what a
        log at that rate shows, up to the Nyquist frequency); default the continuous plant.

    Returns
    -------
    ndarray of complex
    """
    if output not in OUTPUTS:
        raise ParameterError(f"output: must be one of {', '.join(OUTPUTS)}, got {output!r}")
    f = np.asarray(f, dtype=float)
    sys = sliding_model(params, modes=modes, velocity=velocity)[output, "u"]
    if output != "theta":
        # nothing depends on the hub angle itself: without its state (a pole at 0, z = 1 sampled)
        # the response is finite at f = 0
        sys = ct.ss(sys.A[1:, 1:], sys.B[1:], sys.C[:, 1:], sys.D)
    if sample_time is not None:
        if not (isfinite(sample_time) and sample_time > 0):
            raise ParameterError(f"sample_time: must be positive, got {sample_time}")
        if np.any(f > 0.5 / sample_time * (1 + 1e-9)):
            raise ParameterError(f"f: must not exceed the Nyquist frequency {0.5 / sample_time:g} "
                                 f"Hz of sample_time = {sample_time:g} s")
        sys = ct.sample_system(sys, sample_time, method="zoh")
    return np.asarray(sys(np.exp(2j * pi * f * sample_time)) if sample_time else
                      sys(2j * pi * f)).reshape(f.shape)


def model_modes(params: ParameterSet, *, modes: int | None = None,
                velocity: float = FRF_SLIDING_VELOCITY) -> list[ModalEstimate]:
    """The lightly damped modes of the sliding model: the complex pole pairs of
    :func:`sliding_model`, f_n = |lambda| / 2 pi and zeta = -Re(lambda) / |lambda|, by frequency."""
    poles = np.linalg.eigvals(sliding_model(params, modes=modes, velocity=velocity).A)
    out = []
    for lam in poles[poles.imag > 0]:
        fn = float(abs(lam) / (2 * pi))
        out.append(ModalEstimate(frequency_hz=fn, damping=float(-lam.real / abs(lam)),
                                 frequency_std_hz=0.0, damping_std=0.0,
                                 peak_hz=float(lam.imag / (2 * pi)), band_hz=(fn, fn),
                                 coherence=float("nan"), method="model", output="poles"))
    return sorted(out, key=lambda m: m.frequency_hz)


# ---------------------------------------------------------------------------------------------
# plot


def frf_plot(estimate: FrfEstimate, *, models: Mapping[str, np.ndarray] | None = None,
             modal: Sequence[ModalEstimate] = (), title: str = ""):
    """Bode magnitude and phase of an estimate with model curves over it, the coherence below.

    ``models`` maps a label (``"start"``, ``"identified"``) to the model's response at
    ``estimate.f`` (:func:`model_frf`); ``modal`` marks modes read from the data.  Bins below the
    first are left out (log axis).  Returns the matplotlib Figure.
    """
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9, 8), layout="constrained")
    ax_m, ax_p, ax_c = fig.subplots(3, 1, sharex=True, height_ratios=(3, 2, 1.2))
    sel = estimate.f > 0
    f = estimate.f[sel]
    # bins where the input has next to no power (outside the excited band) hold noise only
    psd = estimate.input_psd if estimate.input_psd is not None else np.ones_like(estimate.f)
    quiet = (psd < _QUIET * psd[sel].max())[sel]
    data = np.where(quiet, np.nan, estimate.H[sel])
    ax_m.loglog(f, np.abs(data), color="k", lw=0.9, label="data (H1)")
    ax_p.semilogx(f, np.degrees(np.angle(data)), color="k", lw=0.9)
    for i, (label, hm) in enumerate((models or {}).items()):
        hm = np.asarray(hm)
        if hm.shape != estimate.f.shape:
            raise ParameterError(f"models[{label!r}]: must hold one value per frequency of the "
                                 f"estimate ({estimate.f.size}), got shape {hm.shape}")
        ax_m.loglog(f, np.abs(hm[sel]), color=f"C{i}", lw=1.4, label=label)
        ax_p.semilogx(f, np.degrees(np.angle(hm[sel])), color=f"C{i}", lw=1.4)
    ax_c.semilogx(f, estimate.coherence[sel], color="k", lw=0.9)
    for m in modal:
        for ax in (ax_m, ax_p, ax_c):
            ax.axvline(m.frequency_hz, color="r", ls=":", lw=0.9)
        ax_m.annotate(f"{m.frequency_hz:.3g} Hz, zeta {m.damping:.3f}", (m.frequency_hz,
                      np.nanmax(np.abs(data))), textcoords="offset points",
                      xytext=(3, -12), fontsize=8, color="r")
    unit = f" [{estimate.unit}]" if estimate.unit else ""
    ax_m.set_ylabel(f"|H|{unit}")
    ax_p.set_ylabel("phase [deg]")
    ax_c.set_ylabel("coherence")
    ax_c.set_ylim(0, 1.05)
    ax_c.set_xlabel(f"frequency [Hz] (Welch, {estimate.window} window, {estimate.segments} "
                    f"segments of {estimate.nperseg / estimate.fs:g} s)")
    for ax in (ax_m, ax_p, ax_c):
        ax.grid(alpha=0.3, which="both")
    ax_m.legend(loc="best", fontsize=8)
    ax_m.set_title(title or f"u -> {estimate.output}")
    return fig
