"""The figures of one run: tracking, voltage and the tip, and how they move with the truncation.

:func:`controller_metrics` reduces one run (:class:`~flexdesign.simulate.SimulationResult`) to the
figures of ``metrics.json`` and of the batch table (tracking, voltage, the final estimates of a
law that estimates plant parameters, and the tip: :func:`tip_metrics`); :func:`truncation_metrics`
sets them beside those of the same runs with two more assumed modes.  The experiment
(:mod:`flexdesign.experiment`), the batch engine and the plots read them from here.

Tip metrics (per move and per dwell of the trajectory; l the link length, w(l) the tip
deflection):

- ``tip_error_max_rad``: the largest |theta + w(l)/l - theta_d| over each move and each dwell
  (:func:`tip_angle`);
- ``tip_deflection_max_m``: the peak |w(l)| over each move;
- ``tip_residual_vibration_m``: the peak |w(l)| from :data:`TIP_RESIDUAL_DELAY_S` after a move
  ends to the end of its dwell;
- ``tip_settling_time_s``: the time after a move ends until |w(l)| stays within
  :data:`TIP_SETTLING_BAND_M` for the rest of the dwell (None: not settled within the dwell).
"""

from __future__ import annotations

import math

import numpy as np

from .params import ParameterSet
from .plant import link_calibration
from .simulate import SimulationResult
from .trajectory import segments

__all__ = [
    "TIP_RESIDUAL_DELAY_S",
    "TIP_SETTLING_BAND_M",
    "TRUNCATION_FIGURES",
    "controller_metrics",
    "high_frequency_rms",
    "tip_angle",
    "tip_metrics",
    "truncation_metrics",
]

#: Residual vibration is measured from this long after a move ends, s (the issue's definition:
#: the first swing after the stop belongs to the move).
TIP_RESIDUAL_DELAY_S = 0.2
#: A tip has settled when |w(l)| stays within this band, m.
TIP_SETTLING_BAND_M = 1e-3

def high_frequency_rms(signal: np.ndarray, *, sample_rate: float, cutoff_hz: float) -> float:
    """RMS of the part of ``signal`` above ``cutoff_hz`` (ideal high-pass via the FFT, Parseval).

    mean(x_hp^2) = sum over the kept bins of |X_k|^2 / n^2, the one-sided bins counted twice
    except the DC and (n even) Nyquist bins, so no inverse transform is needed.
    """
    x = np.asarray(signal, dtype=float)
    spec = np.fft.rfft(x)
    freqs = np.fft.rfftfreq(x.size, d=1.0 / sample_rate)
    power = np.abs(spec) ** 2
    power[1:(x.size + 1) // 2] *= 2.0  # bins with a negative-frequency twin
    return float(np.sqrt(power[freqs > cutoff_hz].sum()) / x.size)


def _interval_slices(t: np.ndarray, intervals) -> list[slice]:
    """Index ranges of the samples with a <= t < b (``t`` sorted), non-empty ones only."""
    bounds = np.searchsorted(t, np.asarray(intervals, dtype=float).reshape(-1, 2), side="left")
    return [slice(int(i), int(j)) for i, j in bounds if j > i]


def _intervals_max(t: np.ndarray, v: np.ndarray, intervals) -> list[float]:
    return [float(np.max(np.abs(v[sl]))) for sl in _interval_slices(t, intervals)]


def _settling_time(t: np.ndarray, w: np.ndarray, band: float) -> float | None:
    """Time from t[0] until |w| stays within ``band`` to the end (None: it never does)."""
    outside = np.flatnonzero(np.abs(w) > band)
    if outside.size == 0:
        return 0.0
    last = int(outside[-1])
    if last == w.size - 1:
        return None
    return float(t[last + 1] - t[0])


def tip_angle(run: SimulationResult, params: ParameterSet) -> np.ndarray:
    """The tip's angle seen from the hub, theta + w(l)/l, rad, of one run."""
    return run["theta"] + run["w_tip"] / link_calibration(params).length


def tip_metrics(run: SimulationResult, params: ParameterSet) -> dict[str, object]:
    """The tip figures of one run (module docstring), per move and per dwell."""
    t, w = run.t, run["w_tip"]
    seg = segments(params.trajectory, float(t[-1]) + params.sensors.period)
    tip_error = tip_angle(run, params) - run["theta_d"]
    residual, settling = [], []
    for (a, b) in seg.dwells:
        after = _interval_slices(t, [(a + TIP_RESIDUAL_DELAY_S, b)])
        residual.append(float(np.max(np.abs(w[after[0]]))) if after else None)
        dwell = _interval_slices(t, [(a, b)])
        settling.append(_settling_time(t[dwell[0]], w[dwell[0]], TIP_SETTLING_BAND_M)
                        if dwell else None)
    return {
        "tip_error_max_rad": {"moves": _intervals_max(t, tip_error, seg.moves),
                              "dwells": _intervals_max(t, tip_error, seg.dwells)},
        "tip_deflection_max_m": _intervals_max(t, w, seg.moves),
        "tip_residual_vibration_m": residual,
        "tip_settling_time_s": settling,
    }


def controller_metrics(run: SimulationResult, params: ParameterSet) -> dict[str, object]:
    """Figures of one controller run (see the ``reproduce`` command's documentation), the tip
    figures (:func:`tip_metrics`) included."""
    t, e, u = run.t, run["e"], run["u"]
    seg = segments(params.trajectory, float(t[-1]) + params.sensors.period)
    final = {}
    for name, _ in run.estimates:
        if f"{name}_hat" not in run.signals:
            continue
        v = float(run[f"{name}_hat"][-1])
        final[name] = None if math.isnan(v) else v
    dwell_final = [float(abs(e[sl.stop - 1])) for sl in _interval_slices(t, seg.dwells)]
    return {
        "dwell_error_max_rad": _intervals_max(t, e, seg.dwells),
        "dwell_error_final_rad": dwell_final,
        "move_error_max_rad": _intervals_max(t, e, seg.moves),
        "final_estimates": final,
        "control_rms_V": float(np.sqrt(np.mean(u**2))),
        "control_hf_rms_V": high_frequency_rms(u, sample_rate=params.sensors.sample_rate,
                                               cutoff_hz=50.0),
        "curvature_dwell_max": max(_intervals_max(t, run["w0pp"], seg.dwells), default=None),
        **tip_metrics(run, params),
        "simulation_wall_time_s": run.wall_time_s,
    }


#: Figures compared between N and N + 2 modes (:func:`truncation_metrics`).
TRUNCATION_FIGURES = ("dwell_error_max_rad", "dwell_error_final_rad", "move_error_max_rad",
                      "control_rms_V", "control_hf_rms_V", "final_F_C_hat",
                      "tip_residual_vibration_m")


def _figure(m: dict, name: str) -> float | None:
    if name == "final_F_C_hat":
        return m["final_estimates"].get("F_C")
    value = m[name]
    if isinstance(value, list):
        known = [v for v in value if v is not None]
        return max(known) if known else None
    return value


def truncation_metrics(at_n: dict[str, dict], at_n2: dict[str, dict], *, modes: int) -> dict:
    """The run figures at N and at N + 2 modes, per controller, with their relative change.

    ``at_n`` / ``at_n2`` map controller names to :func:`controller_metrics`; lists (one value per
    dwell or move) are reduced to their worst (largest) value.
    """
    out = {}
    for name, m in at_n.items():
        rows = {}
        for fig in TRUNCATION_FIGURES:
            a, b = _figure(m, fig), _figure(at_n2[name], fig)
            change = None if a is None or b is None or a == 0 else (b - a) / abs(a)
            rows[fig] = {"N": a, "N+2": b, "relative_change": change}
        out[name] = rows
    return {"modes": modes, "check_modes": modes + 2,
            "note": "worst dwell/move values; relative_change = (N+2 - N) / |N|",
            "controllers": out}
