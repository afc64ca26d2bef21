"""Frequency and damping of a free ring-down: one damped mode fitted to one or more records.

A lightly damped mode left to ring after an excitation is, in each record k (its own start
t_k0, amplitude and phase),

    y(t) = exp(-zeta omega (t - t_k0)) [a_k cos(omega_d (t - t_k0)) + b_k sin(omega_d (t - t_k0))],

omega_d = omega sqrt(1 - zeta^2).  :func:`fit_ringdown` fits omega and zeta, shared by every
record, and each record's a_k, b_k, in the least-squares sense.  The amplitudes enter linearly, so
for given (omega, zeta) they are solved exactly (``numpy.linalg.lstsq``) and the outer search is
over the two nonlinear parameters only (variable projection, Golub & Pereyra 1973), with
``scipy.optimize.least_squares``.  Its start: the highest peak of the records' zero-padded
spectrum (Hann window) for the frequency, a damping of :data:`START_DAMPING`; the search keeps the
frequency within :data:`SEARCH_SPAN` of that start, so it cannot wander to another mode.  A
negative damping ratio is a ringing that grows.

Records of a few periods suffice: the fit uses every sample, not the spacing of zero crossings or
peaks.  A second mode in the records (the link's 36 Hz mode beside its 2.5 Hz one, say) is left in
the residual; :attr:`Ringdown.residual_ratio` says how much of the records the fitted mode leaves
unexplained.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from .errors import ParameterError

__all__ = ["START_DAMPING", "SEARCH_SPAN", "MIN_PERIODS", "Ringdown", "fit_ringdown"]

#: Damping ratio the search starts from.
START_DAMPING = 0.05
#: The search keeps the frequency within this fraction of its start (or one spectral resolution
#: 1 / T of the longest record T, whichever is wider): a damped mode's spectral peak lies within
#: a few per cent of its frequency, another mode of a beam (the link's second, at 14 times the
#: first) well outside.
SEARCH_SPAN = 0.3
#: Least length of the longest record, in periods of the fitted mode, for a fit to be made.
MIN_PERIODS = 1.0


@dataclass(frozen=True)
class Ringdown:
    """A fitted ring-down.

    Attributes
    ----------
    frequency_hz, damping : float
        Natural frequency omega / (2 pi) and damping ratio zeta of the fitted mode (zeta < 0: the
        ringing grows).
    amplitudes : tuple of float
        Each record's amplitude sqrt(a_k^2 + b_k^2) at its start.
    residual_ratio : float
        RMS of the fit's residual over the RMS of the records (0: one mode explains them all).
    records : int
        How many records were fitted.
    """

    frequency_hz: float
    damping: float
    amplitudes: tuple[float, ...]
    residual_ratio: float
    records: int

    def as_dict(self) -> dict:
        """JSON-ready form."""
        return {"frequency_hz": self.frequency_hz, "damping": self.damping,
                "amplitudes": list(self.amplitudes), "residual_ratio": self.residual_ratio,
                "records": self.records}


def _basis(tau: np.ndarray, omega: float, zeta: float) -> np.ndarray:
    decay = np.exp(-zeta * omega * tau)
    wd = omega * math.sqrt(1.0 - zeta**2)
    return np.column_stack([decay * np.cos(wd * tau), decay * np.sin(wd * tau)])


def _projected(records, omega: float, zeta: float) -> tuple[np.ndarray, list[np.ndarray]]:
    """Residuals of every record with its best amplitudes for (omega, zeta), and those."""
    res, coef = [], []
    for tau, y in records:
        basis = _basis(tau, omega, zeta)
        c, *_ = np.linalg.lstsq(basis, y, rcond=None)
        res.append(y - basis @ c)
        coef.append(c)
    return np.concatenate(res), coef


def _start_frequency(records) -> tuple[float, float]:
    """The highest peak of the records' summed spectrum, Hz, and its resolution (1 / longest)."""
    dt = min(float(np.median(np.diff(tau))) for tau, _ in records)
    longest = max(float(tau[-1] - tau[0]) for tau, _ in records)
    n = 1 << int(math.ceil(math.log2(max(16 * longest / dt, 1024))))  # zero padding: fine grid
    freqs = np.fft.rfftfreq(n, d=dt)
    power = np.zeros(freqs.size)
    for tau, y in records:
        grid = np.arange(tau[0], tau[-1], dt)
        yy = np.interp(grid, tau, y)
        power += np.abs(np.fft.rfft(yy * np.hanning(yy.size), n)) ** 2
    k = int(np.argmax(power[1:])) + 1
    return float(freqs[k]), 1.0 / longest


def fit_ringdown(records: Sequence[tuple[np.ndarray, np.ndarray]]) -> Ringdown:
    """Fit one damped mode to free ring-down records (module docstring).

    Parameters
    ----------
    records : sequence of (t, y)
        Each record's sample times (s, increasing) and values; each starts its own ring-down.

    Raises
    ------
    ParameterError
        No record, a record shorter than 8 samples, times not increasing, values not finite,
        records that are all zero, or records shorter than :data:`MIN_PERIODS` periods of the
        mode found.
    """
    recs = []
    for k, (t, y) in enumerate(records):
        t, y = np.asarray(t, dtype=float).ravel(), np.asarray(y, dtype=float).ravel()
        if t.size != y.size or t.size < 8:
            raise ParameterError(f"ringdown record {k}: needs at least 8 samples of t and y of "
                                 f"the same length, got {t.size} and {y.size}")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(y))) or np.any(np.diff(t) <= 0):
            raise ParameterError(f"ringdown record {k}: times must increase and values be finite")
        recs.append((t - t[0], y))
    if not recs:
        raise ParameterError("ringdown: give at least one record")
    total = math.sqrt(sum(float(np.sum(y**2)) for _, y in recs) / sum(y.size for _, y in recs))
    if total == 0.0:
        raise ParameterError("ringdown: the records are all zero (nothing rings)")
    f0, width = _start_frequency(recs)
    longest = max(float(tau[-1]) for tau, _ in recs)
    if f0 * longest < MIN_PERIODS:
        raise ParameterError(f"ringdown: the longest record lasts {longest:.3g} s, under "
                             f"{MIN_PERIODS:g} period of the {f0:.3g} Hz it rings at")

    def residual(z: np.ndarray) -> np.ndarray:
        return _projected(recs, 2 * math.pi * z[0], z[1])[0] / total

    reach = max(width, SEARCH_SPAN * f0)
    fit = least_squares(residual, [f0, START_DAMPING],
                        bounds=([max(f0 - reach, 0.5 * f0), -0.99], [f0 + reach, 0.99]),
                        x_scale=[width, 0.01], xtol=1e-12, ftol=1e-12, gtol=1e-12)
    f, zeta = (float(v) for v in fit.x)
    res, coef = _projected(recs, 2 * math.pi * f, zeta)
    ratio = float(np.sqrt(np.mean(res**2))) / total
    return Ringdown(frequency_hz=f, damping=zeta,
                    amplitudes=tuple(float(np.hypot(*c)) for c in coef),
                    residual_ratio=ratio, records=len(recs))
