"""Residual analysis of a fit: the NRMSE fit, the whiteness test, and their plots.

NRMSE fit (:func:`nrmse_fit`)
    fit = 100 (1 - ||y - y_hat|| / ||y - mean(y)||) percent, the "NRMSE" fit of MATLAB's System
    Identification Toolbox (``compare``, ``goodnessOfFit``): 100 for a perfect model, 0 for a
    model no better than the measured signal's mean, negative for a worse one.

Whiteness (:func:`whiteness`)
    The residual's normalised autocorrelation r_k = sum_t e_t e_(t+k) / sum_t e_t^2 (mean
    removed; :func:`scipy.signal.correlate`) for lags k = 0..L.  For white noise of N samples each
    r_k (k >= 1) is asymptotically normal with standard deviation 1 / sqrt(N), so 95 % of the lags
    lie within +-1.96 / sqrt(N) (the band of the plot; z_(1 - alpha / 2) / sqrt(N) in general).
    The verdict is the Ljung-Box portmanteau test (Ljung & Box 1978, Biometrika 65(2)):
    Q = N (N + 2) sum_(k=1..L) r_k^2 / (N - k), chi-squared with L degrees of freedom under
    whiteness (:data:`scipy.stats.chi2`); the residual is called white when the p-value exceeds
    alpha.  A model that misses dynamics leaves correlated residuals: Q grows with N and the test
    rejects.  Defaults: L = :data:`~flexdesign.defaults.WHITENESS_LAGS` (25) lags and alpha =
    :data:`~flexdesign.defaults.WHITENESS_ALPHA` (5 %).  The lags are samples: at 1 kHz, 25 lags
    are 25 ms, a tenth of the period of the preset's first mode.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from scipy import signal, stats

from flexdesign.defaults import WHITENESS_ALPHA, WHITENESS_LAGS
from flexdesign.errors import ParameterError

__all__ = ["WhitenessTest", "nrmse_fit", "whiteness", "fit_plot", "whiteness_plot"]


def _vector(name: str, values) -> np.ndarray:
    a = np.asarray(values, dtype=float)
    if a.ndim != 1:
        raise ParameterError(f"{name}: must be a 1-D array, got shape {a.shape}")
    bad = np.flatnonzero(~np.isfinite(a))
    if bad.size:
        raise ParameterError(f"{name}: must be finite, got {a[bad[0]]} at row {bad[0]}")
    return a


def nrmse_fit(measured, simulated) -> float:
    """The NRMSE fit of ``simulated`` to ``measured``, percent (module docstring).

    Raises
    ------
    ParameterError
        Arrays of other lengths, not finite, or a constant measured signal (the fit is undefined).
    """
    y = _vector("measured", measured)
    y_hat = _vector("simulated", simulated)
    if y_hat.size != y.size:
        raise ParameterError(f"simulated: must have as many samples as measured ({y.size}), got "
                             f"{y_hat.size}")
    spread = float(np.linalg.norm(y - y.mean()))
    if spread == 0:
        raise ParameterError("measured: is constant; the NRMSE fit (relative to its spread about "
                             "its mean) is undefined")
    return 100.0 * (1.0 - float(np.linalg.norm(y - y_hat)) / spread)


@dataclass(frozen=True)
class WhitenessTest:
    """The whiteness test of a residual (:func:`whiteness`).

    Attributes
    ----------
    lags : ndarray of int
        0..L.
    autocorrelation : ndarray
        Normalised autocorrelation r_k at ``lags`` (r_0 = 1).
    band : float
        Half-width of the confidence band z_(1 - alpha / 2) / sqrt(N) (1.96 / sqrt(N) at 5 %).
    outside : float
        Fraction of the lags 1..L with |r_k| > band.
    ljung_box : float
        The Ljung-Box statistic Q over lags 1..L.
    p_value : float
        P(chi2_L > Q).
    alpha : float
        Significance level.
    samples : int
        N.
    white : bool
        ``p_value > alpha``.
    """

    lags: np.ndarray
    autocorrelation: np.ndarray
    band: float
    outside: float
    ljung_box: float
    p_value: float
    alpha: float
    samples: int
    white: bool

    def as_dict(self) -> dict[str, object]:
        """JSON-ready dictionary."""
        return {"lags": int(self.lags[-1]), "samples": self.samples, "alpha": self.alpha,
                "band": self.band, "fraction_outside": self.outside,
                "ljung_box": self.ljung_box, "p_value": self.p_value, "white": self.white,
                "autocorrelation": [float(v) for v in self.autocorrelation]}


def whiteness(residual, *, lags: int = WHITENESS_LAGS,
              alpha: float = WHITENESS_ALPHA) -> WhitenessTest:
    """Autocorrelation of a residual and the Ljung-Box test of its whiteness (module docstring).

    Parameters
    ----------
    residual : array_like
        Measured minus simulated, one signal.
    lags : int
        L, the largest lag (default :data:`~flexdesign.defaults.WHITENESS_LAGS`).
    alpha : float
        Significance level (default :data:`~flexdesign.defaults.WHITENESS_ALPHA`).

    Raises
    ------
    ParameterError
        A residual that is not finite or not longer than 2 L samples; L < 1; alpha outside
        (0, 1).  (A constant residual, e.g. a simulation against itself, is white: r_k = 0.)
    """
    e = _vector("residual", residual)
    if isinstance(lags, bool) or not isinstance(lags, (int, np.integer)) or lags < 1:
        raise ParameterError(f"lags: must be an integer >= 1, got {lags!r}")
    if not 0 < alpha < 1:
        raise ParameterError(f"alpha: must be in (0, 1), got {alpha}")
    n = e.size
    if n <= 2 * lags:
        raise ParameterError(f"residual: needs more than 2 x lags = {2 * lags} samples, got {n}")
    e = e - e.mean()
    full = signal.correlate(e, e, mode="full")
    r0 = full[n - 1]
    if r0 > 0:
        r = full[n - 1:n + lags] / r0
    else:  # a constant residual leaves nothing to explain: no correlation at any lag
        r = np.r_[1.0, np.zeros(lags)]
    k = np.arange(1, lags + 1)
    q = float(n * (n + 2) * np.sum(r[1:] ** 2 / (n - k)))
    p = float(stats.chi2.sf(q, lags))
    band = float(stats.norm.ppf(1 - alpha / 2) / np.sqrt(n))
    return WhitenessTest(lags=np.arange(lags + 1), autocorrelation=r, band=band,
                         outside=float(np.mean(np.abs(r[1:]) > band)), ljung_box=q, p_value=p,
                         alpha=float(alpha), samples=n, white=p > alpha)


def fit_plot(t, measured: Mapping[str, np.ndarray],
             simulated: Mapping[str, Mapping[str, np.ndarray]], *,
             units: Mapping[str, str] | None = None):
    """Measured and simulated signals (one column each), the residuals below.

    Parameters
    ----------
    t : array_like
        Sample times, s.
    measured : mapping
        Signal name (``"theta"``, ``"w0pp"``) -> measured values.
    simulated : mapping
        Model label (``"start"``, ``"identified"``) -> signal name -> simulated values; each
        model's residual measured - simulated is drawn below, with its NRMSE fit in the legend.
    units : mapping, optional
        Signal name -> unit for the axis labels.

    Returns
    -------
    matplotlib Figure
    """
    from matplotlib.figure import Figure

    t = _vector("t", t)
    if not measured:
        raise ParameterError("measured: needs at least one signal")
    units = units or {}
    fig = Figure(figsize=(6 * len(measured), 7), layout="constrained")
    axes = fig.subplots(2, len(measured), sharex=True, squeeze=False, height_ratios=(3, 2))
    for j, (name, y) in enumerate(measured.items()):
        y = _vector(f"measured[{name!r}]", y)
        if y.size != t.size:
            raise ParameterError(f"measured[{name!r}]: must have as many samples as t ({t.size}), "
                                 f"got {y.size}")
        unit = f" [{units[name]}]" if name in units else ""
        top, bottom = axes[0, j], axes[1, j]
        top.plot(t, y, color="k", lw=1.0, label="measured")
        for i, (label, signals) in enumerate(simulated.items()):
            if name not in signals:
                raise ParameterError(f"simulated[{label!r}]: has no signal {name!r} (it has "
                                     f"{', '.join(signals) or 'none'})")
            y_hat = _vector(f"simulated[{label!r}][{name!r}]", signals[name])
            fit = nrmse_fit(y, y_hat)
            top.plot(t, y_hat, color=f"C{i}", lw=0.9, label=f"{label} (fit {fit:.1f} %)")
            bottom.plot(t, y - y_hat, color=f"C{i}", lw=0.6, label=label)
        top.set_ylabel(f"{name}{unit}")
        bottom.set_ylabel(f"residual{unit}")
        bottom.set_xlabel("t [s]")
        top.legend(loc="best", fontsize=8)
        top.set_title(f"{name}: measured and simulated (NRMSE fit)")
        for ax in (top, bottom):
            ax.grid(alpha=0.3)
    return fig


def whiteness_plot(tests: Mapping[str, WhitenessTest]):
    """Autocorrelation stems of each residual with its confidence band and Ljung-Box verdict.

    ``tests`` maps a label (``"theta, identified"``) to its :func:`whiteness` result.  Returns the
    matplotlib Figure.
    """
    from matplotlib.figure import Figure

    if not tests:
        raise ParameterError("tests: needs at least one whiteness test")
    fig = Figure(figsize=(8, 2.6 * len(tests)), layout="constrained")
    axes = fig.subplots(len(tests), 1, squeeze=False)[:, 0]
    for ax, (label, w) in zip(axes, tests.items(), strict=True):
        ax.stem(w.lags, w.autocorrelation, basefmt=" ")
        ax.axhspan(-w.band, w.band, color="C1", alpha=0.2, lw=0,
                   label=f"{1 - w.alpha:.0%} band +-{w.band:.3g}")
        verdict = "white" if w.white else "not white"
        ax.set_title(f"{label}: Ljung-Box Q = {w.ljung_box:.1f}, p = {w.p_value:.3g} -> {verdict}"
                     f" ({w.outside:.0%} of lags outside the band)", fontsize=9)
        ax.set_ylabel("autocorrelation")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("lag [samples]")
    return fig
