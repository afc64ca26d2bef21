"""The model an identification fits, and what its sensitivities say about the keys.

- The keys (:func:`estimation_keys`): a key can be estimated when it is a symbol of the plant model
  of the configuration (``[plant]``, ``[drive]``, ``[friction]``), or the log's ``gauge_offset``.
- The model of one sample (:func:`sample_function`): the plant over one controller period with the
  voltage held, integrated by the simulation's own :attr:`flexdesign.closedloop.SampledParts.substep`
  and read by its :attr:`~flexdesign.closedloop.SampledParts.measure` (hub angle, gauge); compiled
  with a Jacobian that has no columns for the fixed parameters.
- Its sensitivities over a record (:func:`sensitivities`): the readings and their derivatives with
  respect to the keys and the initial state, by forward propagation in compiled passes over
  chunks of the record (:func:`run_chunked`: one compiled length serves every log length).
- The weights (:func:`noise_levels`) and the covariance of the keys (:func:`covariance`): the
  inverse Fisher information, or the linearised estimate's under the sensors' error models (the
  encoder's quantisation error, :func:`encoder_error_covariance`), the scaled singular
  values, the keys the data cannot determine (:func:`unidentifiable_keys`), and the predicted
  errors of a planned experiment (:func:`predicted_errors`).

The estimator itself is :mod:`flexdesign.analysis.identify`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..cache import LruCache
from ..closedloop import SampledLoop, sampled_loop
from ..compile import compile_function
from ..defaults import IDENTIFY_MAX_RELATIVE_ERROR
from ..errors import ParameterError
from ..params import ParameterSet, key_info
from ..rig import RigLog
from ..schema import did_you_mean

__all__ = [
    "ESTIMABLE_SECTIONS", "GAUGE_OFFSET", "EstimatedKey", "estimation_keys", "noise_levels",
    "sample_function", "sensitivity_function", "accumulated", "chunk_pass", "run_chunked",
    "trajectory_function",
    "start_values", "rest_state", "check_record", "simulate_record", "sensitivities",
    "stack_sensitivities", "covariance", "encoder_error_covariance", "unidentifiable_keys",
    "residuals",
    "predicted_errors", "synthetic_log",
]

#: Sections whose numeric keys can be estimated: the plant's, the drive's and the friction
#: model's (a key is estimable when it is a symbol of the plant model).
ESTIMABLE_SECTIONS = ("plant", "drive", "friction")
#: The gauge's offset, 1/m: a key of the measurement, not of the parameter set (a strain
#: gauge's bridge is rarely balanced to the microstrain).
GAUGE_OFFSET = "gauge_offset"


@dataclass(frozen=True)
class EstimatedKey:
    """One estimated key: its dotted name, the model symbol, unit, start value and bounds."""

    key: str
    symbol: str
    unit: str
    start: float
    lower: float
    upper: float

    @property
    def scale(self) -> float:
        """Scale of the decision variable (the start's magnitude)."""
        return abs(self.start) if self.start != 0 else 1e-3


def estimation_keys(params: ParameterSet, keys: Sequence[str], *,
                    loop: SampledLoop | None = None) -> tuple[EstimatedKey, ...]:
    """Check the keys to estimate and describe them.

    A key is estimable when it is a number of ``[plant]``, ``[drive]`` or ``[friction]`` that is a
    symbol of the plant model of this configuration (not a derived one), or ``gauge_offset``.

    Raises
    ------
    ParameterError
        An unknown key (with a suggestion), a key of another section, a key the configured
        structure does not have (``drive.tau_e`` with no drive lag, ``friction.sigma_0`` with the
        static model), a key named twice.
    """
    if not keys:
        raise ParameterError("--estimate: name at least one key (e.g. plant.F_C,plant.J_h)")
    loop = loop or sampled_loop(params, ideal=True)
    symbols = {v.name: v for v in loop.parameters[:_n_plant_parameters(loop)]}
    model_values = dict(zip((v.name for v in loop.parameters), loop.parameter_vector(params),
                            strict=True))
    out: list[EstimatedKey] = []
    for key in keys:
        if key in (k.key for k in out):
            raise ParameterError(f"--estimate: {key} is named twice")
        if key == GAUGE_OFFSET:
            out.append(EstimatedKey(key, key, "1/m", 0.0, -math.inf, math.inf))
            continue
        info = key_info(params, key)  # unknown keys: ParameterError with a suggestion
        section, _, name = key.partition(".")
        if section not in ESTIMABLE_SECTIONS:
            raise ParameterError(f"{key}: only keys of the plant model can be estimated (sections "
                                 f"{', '.join(ESTIMABLE_SECTIONS)}, and {GAUGE_OFFSET})")
        if name == "zeta":
            raise ParameterError(f"{key}: enters the model as each mode's damping; estimate "
                                 + ", ".join(f"plant.zeta_{i + 1}"
                                             for i in range(loop.plant.n_modes)))
        if name not in symbols or symbols[name].derived:
            why = {"tau_e": "the configured drive has no lag (drive.tau_e = 0); give it a start "
                            "value > 0",
                   "u_max": "the configured drive has no limit",
                   "sigma_0": "the configured friction model is not LuGre",
                   "sigma_1": "the configured friction model is not LuGre"}.get(
                name, "it is not a parameter of this configuration's plant model")
            options = [f"{_section_of(n, params)}.{n}" for n, v in symbols.items()
                       if not v.derived and _section_of(n, params)]
            raise ParameterError(f"{key}: cannot be estimated: {why}"
                                 f"{did_you_mean(key, options)}")
        start = float(model_values[name])  # the model's value (plant.zeta_i unset: plant.zeta)
        low = info.min if info.min is not None else -math.inf
        if info.min_exclusive or name == "tau_e":  # tau_e = 0 is another structure (no lag)
            low = max(low, 1e-9 * max(abs(start), 1.0))
        high = info.max if info.max is not None else math.inf
        out.append(EstimatedKey(key, name, info.unit, start, low, high))
    return tuple(out)


def _section_of(symbol: str, params: ParameterSet) -> str:
    for section in ESTIMABLE_SECTIONS:
        if hasattr(getattr(params, section), symbol):
            return section
    return ""


def _n_plant_parameters(loop: SampledLoop) -> int:
    """The plant's symbols come first in the loop's parameter vector."""
    return len(loop.plant.parameter_variables())


def noise_levels(params: ParameterSet) -> np.ndarray:
    """Standard deviations of the angle and gauge readings the fit weighs by: the encoder quantum
    over sqrt(12), and the gauge noise with its A/D step (module docstring)."""
    sp = params.sensors
    s_theta = sp.encoder_resolution / math.sqrt(12.0)
    s_gauge = math.sqrt(sp.strain_noise_std**2 + sp.gauge_adc_step**2 / 12.0)
    if s_gauge == 0:
        raise ParameterError("sensors.strain_noise_std: must be > 0 to weigh the gauge in a fit "
                             "(with no A/D quantisation), got 0")
    return np.array([s_theta, s_gauge])


# --- the model of one sample -------------------------------------------------------------------

_SAMPLE: LruCache[ca.Function] = LruCache(
    "identify.sample_functions", maxsize=8,
    holds="the compiled model of one sample with its Jacobian by (structure_key, keys)")


def sample_expressions(loop: SampledLoop,
                        symbols: tuple[str, ...]) -> tuple[ca.Function, ca.Function]:
    """``f(x, u, theta, p) -> (x_next, y)``: the plant over one period with ``u`` held and the
    readings y = (hub angle, gauge) at the period's start; ``theta`` the estimated symbols (and
    the gauge offset), ``p`` the loop's whole parameter vector (its entries of ``theta`` unused);
    and its Jacobian ``jac_f`` in CasADi's layout with no columns for ``p`` (structurally zero),
    so that differentiating costs only the estimated directions.  Both SX, not compiled."""
    parts = loop.parts
    names = [v.name for v in loop.parameters]
    nx = loop.n_plant
    x, u = ca.SX.sym("x", nx), ca.SX.sym("u")
    th = ca.SX.sym("theta", len(symbols))
    p = ca.SX.sym("p", len(names))
    index = {s: i for i, s in enumerate(symbols)}
    pp = ca.vertcat(*(th[index[n]] if n in index else p[i] for i, n in enumerate(names)))
    x_next = x
    for _ in range(loop.substeps):
        x_next = parts.substep(x_next, u, 0.0, pp, loop.period / loop.substeps)
    y = parts.measure(x, pp)
    offset = th[index[GAUGE_OFFSET]] if GAUGE_OFFSET in index else 0.0
    y = ca.vertcat(y[0], y[2] + offset)
    f = ca.Function("identify_sample", [x, u, th, p], [x_next, y],
                    ["x", "u", "theta", "p"], ["x_next", "y"])
    wrt = {"x": x, "u": u, "theta": th}
    outs = {"x_next": x_next, "y": y}
    blocks = [ca.jacobian(o, wrt[i]) if i in wrt else ca.SX(o.numel(), p.numel())
              for o in outs.values() for i in ("x", "u", "theta", "p")]
    jac = ca.Function("jac_identify_sample",
                      [x, u, th, p, ca.SX.sym("out_x_next", nx), ca.SX.sym("out_y", 2)],
                      blocks, ["x", "u", "theta", "p", "out_x_next", "out_y"],
                      [f"jac_{o}_{i}" for o in outs for i in ("x", "u", "theta", "p")])
    return f, jac


def sample_function(loop: SampledLoop, symbols: tuple[str, ...]) -> ca.Function:
    """The model of one sample (``sample_expressions``) compiled with its Jacobian."""
    def build() -> ca.Function:
        f, jac = sample_expressions(loop, symbols)
        return compile_function(f, what=f"the identification model, N = {loop.plant.n_modes}",
                                derivatives=(jac,))
    return _SAMPLE.get((loop.key, symbols), build)


_SENSITIVITY: LruCache[ca.Function] = LruCache(
    "identify.sensitivity_functions", maxsize=8,
    holds="the compiled sensitivity propagation of one sample by (structure_key, keys)")


def sensitivity_function(loop: SampledLoop, symbols: tuple[str, ...]) -> ca.Function:
    """``g(xS, u, theta, p) -> (xS_next, [y; dy])``: one sample of the model and of its
    sensitivities S = d x / d (theta, x_0) (forward propagation, S_next = A S + [B 0]), with
    the readings' sensitivities dy = C S + [D 0]; xS = [x; vec(S)].  Compiled, so the error
    bars of a long record cost one pass over it."""
    def build() -> ca.Function:
        f, jac = sample_expressions(loop, symbols)
        nx, nt = loop.n_plant, len(symbols)
        xs = ca.SX.sym("xS", nx + nx * (nt + nx))
        x, sens = xs[:nx], ca.reshape(xs[nx:], nx, nt + nx)
        u, th, p = ca.SX.sym("u"), ca.SX.sym("theta", nt), ca.SX.sym("p", f.size1_in(3))
        x_next, y = f(x, u, th, p)
        blocks = jac(x, u, th, p, x_next, y)
        a, b, c, d = blocks[0], blocks[2], blocks[4], blocks[6]  # x_next/x, x_next/theta, y/...
        pad = ca.SX(nx, nx)
        s_next = a @ sens + ca.horzcat(b, pad)
        dy = c @ sens + ca.horzcat(d, ca.SX(2, nx))
        g = ca.Function("identify_sensitivity", [xs, u, th, p],
                        [ca.vertcat(x_next, ca.vec(s_next)), ca.vertcat(y, ca.vec(dy))],
                        ["xS", "u", "theta", "p"], ["xS_next", "y_dy"])
        return compile_function(g, what="the identification's sensitivities")
    return _SENSITIVITY.get((loop.key, symbols), build)


_ACCUMULATED: LruCache[ca.Function] = LruCache(
    "identify.accumulated", maxsize=32,
    holds="a sample Function accumulated over n samples (building one costs ~1 s per 10^4)")


def accumulated(f: ca.Function, n: int, key: tuple) -> ca.Function:
    """``f.mapaccum(n)``, built once per (what ``f`` is, ``n``): ``key`` names ``f``."""
    return _ACCUMULATED.get((*key, n), lambda: f.mapaccum(f"{f.name()}_acc{n}", n))


#: Samples per call of an accumulated Function in :func:`run_chunked`: one Function of this length
#: serves every log and window length (building one costs ~0.1 s per 1000 samples).
CHUNK = 1000


def chunk_pass(f: ca.Function, n: int, key: tuple) -> ca.Function:
    """``(x0, U (1 x n), theta, p) -> (x_n, Y)``: ``f`` over ``n`` samples, its last state and
    every sample's output (the states in between stay inside: for the sensitivity pass 144
    numbers a sample)."""
    def build() -> ca.Function:
        acc = accumulated(f, n, key)
        args = [ca.MX.sym(acc.name_in(i), acc.sparsity_in(i)) for i in range(acc.n_in())]
        xs, ys = acc(*args)
        return ca.Function(f"{f.name()}_pass{n}", args, [xs[:, -1], ys])
    return _ACCUMULATED.get(("pass", *key, n), build)


def run_chunked(f: ca.Function, key: tuple, x0: np.ndarray, u: np.ndarray, th: np.ndarray,
                p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``f`` (``key`` names it) from ``x0`` over the voltages ``u`` in chunks of ``CHUNK``
    samples, the state carried between: (the state after the last sample, the outputs with one
    column a sample)."""
    x, outs = np.asarray(x0, dtype=float), []
    for a in range(0, u.size, CHUNK):
        b = min(a + CHUNK, u.size)
        x_end, ys = chunk_pass(f, b - a, key)(x, u[None, a:b], th, p)
        x = np.asarray(x_end).ravel()
        outs.append(np.asarray(ys))
    return x, np.hstack(outs)


def trajectory_function(f: ca.Function, n: int) -> ca.Function:
    """``(x0, U (1 x n), theta, p) -> (x_n, Y (2 x n))``: ``n`` samples of ``f``."""
    acc = f.mapaccum(f"{f.name()}_acc{n}", n)
    x0 = ca.MX.sym("x0", f.size1_in(0))
    us = ca.MX.sym("u", 1, n)
    th = ca.MX.sym("theta", f.size1_in(2))
    p = ca.MX.sym("p", f.size1_in(3))
    xs, ys = acc(x0, us, th, p)
    return ca.Function(f"interval{n}", [x0, us, th, p], [xs[:, -1], ys])


def start_values(keys: Sequence[EstimatedKey], values: Sequence[float] | None = None) -> np.ndarray:
    """The keys' values as an array: ``values``, or each key's start value."""
    return np.array([k.start for k in keys] if values is None else list(values), dtype=float)


def rest_state(loop: SampledLoop, theta0: float) -> np.ndarray:
    """The plant's state at rest at hub angle ``theta0``."""
    x0 = np.zeros(loop.n_plant)
    x0[0] = theta0
    return x0


def check_record(record: RigLog, period: float) -> None:
    """Raise :class:`~flexdesign.errors.ParameterError` unless ``record`` has at least 2 samples,
    one every ``period`` s."""
    n = len(record)
    if n < 2:
        raise ParameterError(f"{record.name}: a log needs at least 2 samples, got {n}")
    dt = np.diff(record.t)
    if np.any(np.abs(dt - period) > 1e-3 * period):
        i = int(np.argmax(np.abs(dt - period) > 1e-3 * period))
        raise ParameterError(f"{record.name}: row {i + 2}: the samples must be the controller's, "
                             f"every {period:g} s (sensors.sample_rate), got a step of "
                             f"{dt[i]:.6g} s")


def simulate_record(params: ParameterSet, record: RigLog, *,
                    x0: np.ndarray | None = None) -> np.ndarray:
    """The model's readings (2 x n: hub angle, gauge) of ``params`` for the record's voltage from
    ``x0`` (default: at rest at the first measured angle)."""
    loop = sampled_loop(params, ideal=True)
    x0 = rest_state(loop, float(record.theta[0])) if x0 is None else np.asarray(x0, float)
    _, ys = run_chunked(sample_function(loop, ()), ("sample", loop.key, ()), x0, record.u,
                        np.zeros(0), loop.parameter_vector(params))
    return ys


def synthetic_log(params: ParameterSet, t: np.ndarray, u: np.ndarray, *, seed: int = 0,
                  name: str = "synthetic") -> RigLog:
    """What a rig's sensors would log while the arm ``params`` runs open loop on ``u`` from rest:
    the model's readings (:func:`simulate_record`) through the configured encoder's quantum and
    with the configured gauge noise (numpy's generator, seeded).  The rig of the tests and the
    benchmarks; ``flexdesign run --voltage`` is the same rig with the loop's own noise generator
    and sensor models."""
    t, u = np.asarray(t, dtype=float), np.asarray(u, dtype=float)
    zeros = np.zeros(t.size)
    y = simulate_record(params, RigLog(t, u, zeros, zeros), x0=np.zeros(
        sampled_loop(params, ideal=True).n_plant))
    res = params.sensors.encoder_resolution
    noise = params.sensors.strain_noise_std * np.random.default_rng(seed).standard_normal(t.size)
    return RigLog(t, u, res * np.floor(y[0] / res + 0.5), y[1] + noise, name)


def sensitivities(loop: SampledLoop, symbols: tuple[str, ...], rec: RigLog, x0: np.ndarray,
                 th: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Readings (2 x n) and d readings / d (theta, x0) (2n x (n_theta + nx), rows in sample
    order, angle then gauge) over the record: the single-shooting trajectory and its forward
    sensitivities in one compiled pass."""
    g = sensitivity_function(loop, symbols)
    nx, nt, n = loop.n_plant, len(symbols), len(rec)
    start = np.concatenate([x0, np.hstack([np.zeros((nx, nt)), np.eye(nx)]).T.ravel()])
    _, out = run_chunked(g, ("sensitivity", loop.key, symbols), start, rec.u, th, p)
    ys = out[:2]
    dy = out[2:].reshape(nt + nx, 2, n)   # vec of the 2 x (nt + nx) matrix, column-major
    return ys, dy.transpose(2, 1, 0).reshape(2 * n, nt + nx)


def stack_sensitivities(blocks: Sequence[np.ndarray], n_theta: int, nx: int) -> np.ndarray:
    """The sensitivities of all logs in one matrix: columns theta, then each log's own x0."""
    rows = sum(b.shape[0] for b in blocks)
    full = np.zeros((rows, n_theta + len(blocks) * nx))
    r0 = 0
    for j, b in enumerate(blocks):
        full[r0:r0 + b.shape[0], :n_theta] = b[:, :n_theta]
        full[r0:r0 + b.shape[0], n_theta + j * nx:n_theta + (j + 1) * nx] = b[:, n_theta:]
        r0 += b.shape[0]
    return full


def covariance(keys: Sequence[EstimatedKey], jac: np.ndarray, n_theta: int, *,
               residual: np.ndarray | None = None,
               encoder_angles: Sequence[np.ndarray] = (),
               resolution: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Standard errors, correlation and scaled singular values of the keys from the weighted
    sensitivities ``jac`` (rows: residuals, each log's samples in turn, angle then gauge;
    columns: keys, then nuisance states).

    Without ``residual``: the inverse Fisher information (J^T J)^-1, as if the residuals were
    white with unit variance.  With it: the covariance of the linearised estimate, A S A^T with
    A = (J^T J)^-1 J^T and S the covariance of the sensors' errors
    (:func:`encoder_error_covariance`): the encoder's error is the quantisation error of the
    angle the arm took (``encoder_angles``, one array per log, the encoder's quantum
    ``resolution``), the gauge's white; each sensor's part scaled by the mean square of its
    weighted residuals when that exceeds 1 (noise or a model error the configuration does not
    state).
    """
    keep = np.r_[np.ones(n_theta, bool), np.linalg.norm(jac[:, n_theta:], axis=0) > 0]
    full = jac[:, keep]  # nuisance columns the data do not see at all are dropped
    col = np.linalg.norm(full, axis=0)
    col[col == 0] = 1.0
    _, s_, vt = np.linalg.svd(full / col, full_matrices=False)  # equilibrated: robust to scaling
    tiny = s_ < s_[0] * 1e-12
    v = vt.T / col[:, None]                       # A^-1 = v diag(1/s^2) v^T
    inv_s2 = np.where(tiny, 0.0, 1.0 / np.where(tiny, 1.0, s_) ** 2)
    if residual is None:
        cov = (v[:n_theta] * inv_s2) @ v[:n_theta].T
    else:
        gain = ((v[:n_theta] * inv_s2) @ v.T) @ full.T   # the keys' rows of (J^T J)^-1 J^T
        angle_rows, gauge_rows = gain[:, 0::2], gain[:, 1::2]
        scale_angle = max(1.0, float(np.mean(residual[0::2] ** 2)))
        scale_gauge = max(1.0, float(np.mean(residual[1::2] ** 2)))
        cov = (scale_angle * encoder_error_covariance(angle_rows, encoder_angles, resolution)
               + scale_gauge * gauge_rows @ gauge_rows.T)
    se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    if np.any(tiny):  # a combination the data cannot see at all: its keys' errors are infinite
        blind = np.abs(vt[tiny][:, :n_theta]).max(axis=0) > 1e-6
        se = np.where(blind, np.inf, se)
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(se, se)
    corr[~np.isfinite(corr)] = 0.0
    np.fill_diagonal(corr, 1.0)
    scales = np.array([max(abs(k.start), 1e-12) for k in keys])
    sv = np.linalg.svd(full[:, :n_theta] * scales, compute_uv=False)
    return se, corr, sv


#: Harmonics of the encoder's quantisation error summed exactly in
#: :func:`encoder_error_covariance` (the variance of the rest, 0.6 % of the whole, taken as white).
ENCODER_HARMONICS = 100


def encoder_error_covariance(gain: np.ndarray, angles: Sequence[np.ndarray],
                             resolution: float) -> np.ndarray:
    """G S G^T for the encoder's part ``gain`` of the estimate's linear map (columns: the angle
    samples of all logs, in units of the weight Delta / sqrt(12)), S the covariance of the
    encoder's error at the ``angles`` the arm took (one array per log).

    An encoder reads the angle rounded to its quantum Delta: its error e = Q(theta) - theta is
    the sawtooth of the true angle, the same whenever the hub is at the same angle (a stuck hub
    keeps it for as long as it is stuck), not white noise.  With the encoder's grid at a uniform
    random offset from the model's zero (each log's initial angle is estimated), it has mean
    zero, variance Delta^2 / 12 and, from the sawtooth's Fourier series,

        E[e_i e_j] = sum_m Delta^2 / (2 pi^2 m^2) cos(2 pi m (theta_i - theta_j) / Delta),

    so G S G^T = sum_m w_m (c_m c_m^T + s_m s_m^T), c_m = G cos(2 pi m theta / Delta) (s_m with
    sin), w_m = 6 / (pi^2 m^2) in units of the weight: ``ENCODER_HARMONICS`` terms (no N x N
    matrix), the rest as white.  Logs are independent (each its own offset).  With no
    ``angles`` or no quantum, the encoder's error is white."""
    if resolution <= 0 or not len(angles):
        return gain @ gain.T
    m = np.arange(1, ENCODER_HARMONICS + 1)
    weight = 6.0 / (math.pi**2 * m**2)
    out = (1.0 - float(weight.sum())) * (gain @ gain.T)
    start = 0
    for theta in angles:
        g = gain[:, start:start + theta.size]
        start += theta.size
        phase = np.outer(2.0 * math.pi * np.asarray(theta) / resolution, m)  # samples x m
        for trig in (np.cos, np.sin):
            proj = g @ trig(phase)                                            # keys x m
            out += (proj * weight) @ proj.T
    return out


def unidentifiable_keys(keys: Sequence[EstimatedKey], estimate: np.ndarray, se: np.ndarray,
                    corr: np.ndarray) -> dict[str, str]:
    """The keys the data do not determine (key -> why): a relative standard error above
    ``IDENTIFY_MAX_RELATIVE_ERROR`` (the gauge offset excepted), with the key it is most
    correlated with when that correlation exceeds 0.9."""
    out = {}
    for i, k in enumerate(keys):
        ref = abs(estimate[i]) if k.symbol != GAUGE_OFFSET else 0.0
        relative = se[i] / ref if ref > 0 else (0.0 if se[i] == 0 else math.inf)
        if k.symbol == GAUGE_OFFSET or relative <= IDENTIFY_MAX_RELATIVE_ERROR:
            continue
        others = [(abs(corr[i, j]), keys[j].key) for j in range(len(keys)) if j != i]
        partner = max(others, default=(0.0, ""))
        reason = (f"its standard error is {relative:.0%} of its value" if math.isfinite(relative)
                  else "the data do not depend on it")
        if partner[0] > 0.9:
            reason += f" (correlation {partner[0]:.3f} with {partner[1]})"
        out[k.key] = reason
    return out


def residuals(loop: SampledLoop, symbols: tuple[str, ...], records: Sequence[RigLog],
               theta: np.ndarray, init: Sequence[np.ndarray], p: np.ndarray,
               sigma: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Weighted residuals of all logs by single shooting from their initial states, and their
    sensitivities (columns: theta, then each log's initial state)."""
    blocks, residuals = [], []
    for rec, x0 in zip(records, init, strict=True):
        ys, jac = sensitivities(loop, symbols, rec, x0, theta, p)
        weights = np.repeat(sigma[None, :], len(rec), axis=0).ravel()
        blocks.append(jac / weights[:, None])
        residuals.append(((ys - np.vstack([rec.theta, rec.gauge])).T.ravel()) / weights)
    return np.concatenate(residuals), stack_sensitivities(blocks, len(theta), loop.n_plant)


def predicted_errors(params: ParameterSet, *, t: np.ndarray, u: np.ndarray,
                     keys: Sequence[str]) -> dict[str, float]:
    """Predicted standard errors of ``keys`` for an open-loop experiment with voltage ``u`` at
    times ``t`` (the controller's samples), from the Fisher information of the model at the
    configured values and noise levels, the arm starting at rest (its initial state estimated
    with the keys, as :func:`~flexdesign.analysis.identify.identify` does).  Infinite for a key
    the signal does not excite."""
    loop = sampled_loop(params, ideal=True)
    est = estimation_keys(params, keys, loop=loop)
    rec = RigLog(np.asarray(t, float), np.asarray(u, float), np.zeros(len(t)), np.zeros(len(t)),
                 "planned")
    check_record(rec, loop.period)
    sigma = noise_levels(params)
    _, jac = sensitivities(loop, tuple(k.symbol for k in est), rec, rest_state(loop, 0.0),
                          start_values(est), loop.parameter_vector(params))
    jac = jac / np.repeat(sigma[None, :], len(rec), axis=0).ravel()[:, None]
    se, _, _ = covariance(est, stack_sensitivities([jac], len(est), loop.n_plant), len(est))
    return {k.key: float(s) for k, s in zip(est, se, strict=True)}
