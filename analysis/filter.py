"""The low-pass filter (24) on the sliding surface: bandwidth, attenuation and phase at the modes.

(24) reads T s_hat_dot = s - s_hat, i.e. s_hat = s / (T s + 1): a first-order low-pass with the
-3 dB bandwidth 1 / (2 pi T) Hz.  The filter is not typed here: its state-space model is read off the
linearised controller (the ``x_s_hat`` row of the controller's Jacobian, driven by s through the
theta_dot input, whose weight in s (15) is 1), so a change of the controller's filter shows up here.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import control as ct
import numpy as np

from flexdesign.params import ParameterSet

from .linearize import LinearModel, linearise

#: The -3 dB of "bandwidth" taken exactly: the half-power point, 20 log10(1/sqrt 2) dB.
_HALF_POWER_DB = -10 * math.log10(2.0)

__all__ = ["ModalAttenuation", "FilterAnalysis", "filter_system", "analyse_filter", "filter_bode_plot"]


@dataclass(frozen=True)
class ModalAttenuation:
    """Filter response at one modal frequency.

    Attributes
    ----------
    mode : int
        Mode number (1-based).
    frequency_hz : float
        Clamped-hub natural frequency, Hz.
    attenuation_db : float
        20 log10 |H(j 2 pi f)| (negative: attenuated), dB.
    phase_deg : float
        angle H(j 2 pi f), deg.
    """

    mode: int
    frequency_hz: float
    attenuation_db: float
    phase_deg: float


@dataclass(frozen=True)
class FilterAnalysis:
    """Bandwidth and modal attenuation of the filter (24).

    Attributes
    ----------
    system : control.StateSpace
        s -> s_hat.
    time_constant_s : float
        T read from the model (-1 / A), s.
    bandwidth_hz : float
        Half-power (-3.01 dB) bandwidth computed by ``control.bandwidth``, Hz.
    bandwidth_closed_form_hz : float
        1 / (2 pi T), Hz.
    modes : tuple of ModalAttenuation
        Response at each modal frequency.
    """

    system: ct.StateSpace
    time_constant_s: float
    bandwidth_hz: float
    bandwidth_closed_form_hz: float
    modes: tuple[ModalAttenuation, ...]


def filter_system(model: LinearModel) -> ct.StateSpace:
    """The filter s -> s_hat taken from the linearised controller (see the module docstring)."""
    ctrl = model.controller
    i = list(ctrl.state_labels).index("x_s_hat")
    j = list(ctrl.input_labels).index("theta_dot")
    # d s_hat/dt = (s - s_hat)/T: diagonal entry -1/T, weight of s = weight of theta_dot (ds/dtheta_dot = 1)
    a = np.array([[ctrl.A[i, i]]])
    b = np.array([[ctrl.B[i, j]]])
    return ct.ss(a, b, [[1.0]], [[0.0]], inputs=["s"], outputs=["s_hat"], states=["x_s_hat"],
                 name="filter_24")


def analyse_filter(params: ParameterSet, *, modes: int | None = None,
                   frequencies_hz: Sequence[float] | None = None) -> FilterAnalysis:
    """Bandwidth of (24) and its attenuation and phase at the link's modal frequencies.

    Parameters
    ----------
    params : ParameterSet
        Parameter set.
    modes : int, optional
        Number of modes whose frequencies are evaluated (default ``params.link.modes``).
    frequencies_hz : sequence of float, optional
        Evaluate at these frequencies instead of the clamped-hub modal frequencies.
    """
    model = linearise(params, point="dwell", modes=modes)
    sys = filter_system(model)
    tc = -1.0 / float(sys.A[0, 0])
    bw = float(ct.bandwidth(sys, dbdrop=_HALF_POWER_DB)) / (2 * math.pi)
    freqs = model.modal_frequencies_hz if frequencies_hz is None else tuple(frequencies_hz)
    r = np.asarray(sys.frequency_response(2 * math.pi * np.asarray(freqs, dtype=float)).complex).ravel()
    out = tuple(ModalAttenuation(mode=i + 1, frequency_hz=float(f),
                                 attenuation_db=float(20 * math.log10(abs(v))),
                                 phase_deg=float(math.degrees(np.angle(v))))
                for i, (f, v) in enumerate(zip(freqs, r, strict=True)))
    return FilterAnalysis(system=sys, time_constant_s=tc, bandwidth_hz=bw,
                          bandwidth_closed_form_hz=1.0 / (2 * math.pi * tc), modes=out)


def filter_bode_plot(analysis: FilterAnalysis, *, axes=None):
    """Bode plot of the filter with the bandwidth and modal frequencies marked. Returns the axes."""
    import matplotlib.pyplot as plt

    if axes is None:
        _, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    f = np.logspace(-1, 3.5, 800)
    r = np.asarray(analysis.system.frequency_response(2 * math.pi * f).complex).ravel()
    axes[0].semilogx(f, 20 * np.log10(np.abs(r)), label="filter (24)")
    axes[1].semilogx(f, np.degrees(np.angle(r)))
    for ax in axes:
        ax.axvline(analysis.bandwidth_hz, color="r", ls="--", lw=0.8)
        for m in analysis.modes:
            ax.axvline(m.frequency_hz, color="grey", ls=":", lw=0.8)
    for m in analysis.modes:
        axes[0].plot(m.frequency_hz, m.attenuation_db, "ko", ms=4)
        axes[0].annotate(f"mode {m.mode}: {m.attenuation_db:.1f} dB", (m.frequency_hz, m.attenuation_db),
                         textcoords="offset points", xytext=(4, 4), fontsize=8)
    axes[0].set_ylabel("|H|, dB")
    axes[1].set_ylabel("angle H, deg")
    axes[1].set_xlabel(f"frequency, Hz (dashed: bandwidth {analysis.bandwidth_hz:.2f} Hz; dotted: modes)")
    axes[0].set_title("Filter (24): s_hat = s / (T s + 1)")
    return axes
