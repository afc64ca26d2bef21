"""Noise in the control signal: linear prediction beside the nonlinear simulation.

Prediction: the sampled closed loop of :func:`flexdesign.analysis.linearize.discretise` (ZOH plant,
sensor model,
forward-Euler controller, no computation delay - as in the core's simulation) driven by

- encoder quantisation, modelled as white noise n_theta, uniform on one count: variance Delta^2 / 12
  with Delta = ``params.sensors.encoder_resolution``;
- strain-gauge noise n_w0pp, white with variance ``params.sensors.strain_noise_std``^2, plus
  step^2 / 12 for the gauge's A/D quantisation when it has one (``sensors.gauge_adc_bits`` > 0);

both at the sampling rate and independent.  The RMS of u is sqrt(sum_i var_i ||G_i||_2^2), with the
discrete H2 norms from the controllability Gramian (``scipy.linalg.solve_discrete_lyapunov``).
"With the filter" is the paper's controller ("adaptive", k_D acting on s_hat); "without" is the
"unfiltered" variant (k_D acting on s).

Measurement: two sampled simulations of the nonlinear loop (:func:`flexdesign.simulate.simulate`), one
with the noisy sensors and one with exact ones; the noise-induced voltage is their difference,
high-pass filtered (4th-order Butterworth, forward-backward, ``highpass_hz``) to remove the slow drift
between the two runs, and its RMS is taken over the windows of the chosen operating point (the middle
half of each move for "peak_velocity", the second half of each dwell for "dwell").
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.linalg import solve_discrete_lyapunov
from scipy.signal import butter, sosfiltfilt

from flexdesign.controllers import get_law, law_for
from flexdesign.params import ParameterSet
from flexdesign.simulate import simulate
from flexdesign.trajectory import segments

from .errors import AnalysisInputError
from .linearize import discretise, linearise
from .margins import stability

__all__ = ["SOURCES", "NoisePrediction", "NoiseComparison", "predict_noise", "simulated_noise",
           "compare_noise"]


@dataclass(frozen=True)
class NoisePrediction:
    """Predicted RMS of the control voltage caused by sensor noise.

    Attributes
    ----------
    controller : str, optional
        A law with the configured keys (default: the configured law).
    point : str
        Operating point of the linearisation.
    rms_V : float or None
        Total RMS, V (None when the linear loop is unstable).
    encoder_rms_V, strain_rms_V : float or None
        Contributions of the two sources, V.
    quantisation_std : float
        Delta / sqrt(12), rad.
    strain_std : float
        Strain noise standard deviation, 1/m.
    """

    controller: str
    point: str
    rms_V: float | None
    encoder_rms_V: float | None
    strain_rms_V: float | None
    quantisation_std: float
    strain_std: float


@dataclass(frozen=True)
class NoiseComparison:
    """Predicted and simulated noise RMS, with and without the filter (24).

    Attributes
    ----------
    point : str
        Operating point / simulation window.
    predicted : dict
        ``{"filtered": NoisePrediction, "unfiltered": NoisePrediction}`` with the estimates frozen
        at their simulated values.
    predicted_true_estimates : dict
        Same with the estimates frozen at the true plant values.
    simulated_rms_V : dict
        ``{"filtered": float | None, "unfiltered": float | None}``.
    estimates : dict
        Mean simulated estimates over the windows, per variant.
    duration_s : float
        Simulated time of each run, s.
    highpass_hz : float
        High-pass cut-off applied to the simulated difference, Hz.
    friction : str
        Friction treatment of the prediction.
    sources : tuple of str
        Noise sources of the prediction.
    """

    point: str
    predicted: dict[str, NoisePrediction]
    predicted_true_estimates: dict[str, NoisePrediction]
    simulated_rms_V: dict[str, float | None]
    estimates: dict[str, dict[str, float]]
    duration_s: float
    highpass_hz: float
    friction: str
    sources: tuple[str, ...]


_VARIANTS = {"filtered": "adaptive", "unfiltered": "unfiltered"}
#: Noise sources, in the order of the sampled loop's noise inputs.
SOURCES = ("encoder", "strain")


def _reachable(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Indices of the states structurally reachable from the columns of ``b`` (graph of nonzeros)."""
    n = a.shape[0]
    seen = np.abs(b).sum(axis=1) > 0
    frontier = list(np.where(seen)[0])
    nz = np.abs(a) > 0
    while frontier:
        j = frontier.pop()
        for i in np.where(nz[:, j] & ~seen)[0]:
            seen[i] = True
            frontier.append(i)
    return np.where(seen)[0] if n else np.zeros(0, dtype=int)


def _h2_squared(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray) -> float | None:
    """Squared discrete H2 norm on the reachable part; None if that part is not stable."""
    keep = _reachable(a, b)
    a, b, c = a[np.ix_(keep, keep)], b[keep, :], c[:, keep]
    if a.size and not stability(np.linalg.eigvals(a), dt=1.0).stable:
        return None
    w = solve_discrete_lyapunov(a, b @ b.T) if a.size else np.zeros((0, 0))
    return float((c @ w @ c.T + d @ d.T)[0, 0])


def predict_noise(params: ParameterSet, *, controller: str | None = None,
                  point: str = "peak_velocity",
                  modes: int | None = None, delay_samples: int = 0, friction: str | None = None,
                  estimates: str | Mapping[str, float] = "true",
                  sources: Sequence[str] = SOURCES) -> NoisePrediction:
    """Predicted RMS of u from encoder quantisation and strain-gauge noise (module docstring).

    Parameters
    ----------
    params : ParameterSet
        Parameter set (sensor noise levels, sampling).
    controller : str, optional
        A law with the configured keys (default: the configured law).
    point : str
        Operating point of the linearisation.
    modes : int, optional
        Number of assumed modes.
    delay_samples : int
        Computation delay (0: as in the core's simulation).
    friction, estimates
        As in :func:`flexdesign.analysis.linearize.linearise`.
    sources : sequence of {"encoder", "strain"}
        Noise sources to include (a stuck hub's quantisation error is constant, not white).

    Only the states the noise can reach are kept (structurally), so a locked hub (friction "stuck")
    whose voltage has no effect leaves a finite answer.  None when that part is unstable.
    """
    bad = [s for s in sources if s not in SOURCES]
    if bad:
        raise AnalysisInputError(f"sources: unknown noise source(s) {bad} (one of {', '.join(SOURCES)})")
    model = linearise(params, point=point, controller=controller, modes=modes, friction=friction,
                      estimates=estimates)
    sm = discretise(model, delay_samples=delay_samples)
    sys = sm.closed_loop
    sens = params.sensors
    q_std = sens.encoder_resolution / math.sqrt(12.0)
    w_std = math.hypot(sens.strain_noise_std, sens.gauge_adc_step / math.sqrt(12.0))
    a, c, d = np.asarray(sys.A), np.asarray(sys.C)[[0], :], np.asarray(sys.D)[[0], :]
    parts: list[float | None] = []
    for j, (name, std) in enumerate(zip(SOURCES, (q_std, w_std), strict=True)):
        if name not in sources:
            parts.append(0.0)
            continue
        h2 = _h2_squared(a, np.asarray(sys.B)[:, [j]], c, d[:, [j]])
        parts.append(None if h2 is None else std**2 * h2)
    if any(p is None for p in parts):
        return NoisePrediction(controller, point, None, None, None, q_std, w_std)
    return NoisePrediction(controller=controller, point=point, rms_V=math.sqrt(sum(parts)),
                           encoder_rms_V=math.sqrt(parts[0]), strain_rms_V=math.sqrt(parts[1]),
                           quantisation_std=q_std, strain_std=w_std)


def _window_mask(params: ParameterSet, t: np.ndarray, point: str) -> np.ndarray:
    seg = segments(params.trajectory, float(t[-1]) + params.sensors.period)
    mask = np.zeros(t.shape, dtype=bool)
    if point == "peak_velocity":
        for a, b in seg.moves:
            mid, half = 0.5 * (a + b), 0.25 * (b - a)
            mask |= (t >= mid - half) & (t < mid + half)
    else:
        for a, b in seg.dwells:
            mask |= (t >= 0.5 * (a + b)) & (t < b)
    return mask


def _runs(params: ParameterSet, controller: str | None, duration: float):
    from flexdesign.errors import SimulationDiverged

    try:
        return (simulate(params, controller=controller, duration=duration, ideal=False),
                simulate(params, controller=controller, duration=duration, ideal=True))
    except SimulationDiverged:
        return None


def _measure(params: ParameterSet, runs, point: str, highpass_hz: float) -> tuple[float | None, dict]:
    if runs is None:
        return None, {}
    noisy, clean = runs
    diff = noisy.signals["u"] - clean.signals["u"]
    sos = butter(4, highpass_hz, btype="highpass", fs=params.sensors.sample_rate, output="sos")
    hp = sosfiltfilt(sos, diff)
    mask = _window_mask(params, noisy.t, point)
    if not mask.any():
        return None, {}
    est = {}
    for name, _ in clean.estimates:
        if f"{name}_hat" not in clean.signals:
            continue
        sig = clean.signals[f"{name}_hat"][mask]
        if np.all(np.isfinite(sig)):
            est[name] = float(np.mean(sig))
    return float(np.sqrt(np.mean(hp[mask] ** 2))), est


def simulated_noise(params: ParameterSet, *, controller: str | None = None,
                    point: str = "peak_velocity",
                    duration: float = 12.0, highpass_hz: float = 5.0) -> float | None:
    """RMS of the noise-induced voltage in the nonlinear sampled simulation (module docstring).

    Returns None when either run diverges.
    """
    if point not in ("dwell", "peak_velocity"):
        raise AnalysisInputError(f"point: {point!r} is not one of dwell, peak_velocity")
    return _measure(params, _runs(params, controller, duration), point, highpass_hz)[0]


def compare_noise(params: ParameterSet, *, point: str = "peak_velocity", duration: float = 12.0,
                  highpass_hz: float = 5.0, modes: int | None = None) -> NoiseComparison:
    """Predicted and simulated noise RMS with the filter ("adaptive") and without ("unfiltered"),
    for a config of the paper's law; of the configured law alone for any other law.

    The prediction freezes the estimates at their mean over the simulation windows (the adaptation in
    the simulation starts from zero, as in the experiment, and J_h_hat moves slowly), so that both
    numbers describe the same controller; ``predicted_true_estimates`` freezes them at the true values.
    At the dwell the hub of the simulation is stuck (Karnopp), so the prediction uses the "stuck"
    linearisation and the strain noise only: a stuck hub's quantisation error is constant.
    """
    if point not in ("dwell", "peak_velocity"):
        raise AnalysisInputError(f"point: {point!r} is not one of dwell, peak_velocity")
    stuck = point == "dwell" and params.friction.model == "static"
    kw = dict(point=point, modes=modes, friction="stuck" if stuck else None,
              sources=("strain",) if stuck else SOURCES)
    predicted, true_pred, simulated, estimates = {}, {}, {}, {}
    law = law_for(params)
    variants = _VARIANTS if law.same_table(get_law("adaptive")) else {law.name: None}
    for key, ctrl in variants.items():
        rms, est = _measure(params, _runs(params, ctrl, duration), point, highpass_hz)
        simulated[key], estimates[key] = rms, est
        predicted[key] = predict_noise(params, controller=ctrl, estimates=est or "true", **kw)
        true_pred[key] = predict_noise(params, controller=ctrl, **kw)
    return NoiseComparison(point=point, predicted=predicted, predicted_true_estimates=true_pred,
                           simulated_rms_V=simulated, estimates=estimates, duration_s=float(duration),
                           highpass_hz=float(highpass_hz), friction="stuck" if stuck else "sliding",
                           sources=tuple(kw["sources"]))
