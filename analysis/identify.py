"""Grey-box identification of the arm from a rig's logs: the plant's own CasADi expressions fitted
to the measured hub angle and gauge curvature, with standard errors and identifiability.

The model
---------
An open-loop log holds, at the controller's sample times t_k = k h, the voltage u_k the drive was
commanded (held over the period, as the digital controller holds it), the encoder's angle and the
gauge's curvature.  The model of one sample is the simulation's own: the plant integrated over
the period by :attr:`flexdesign.closedloop.SampledParts.substep` (the RK4 sub-steps of
:func:`flexdesign.closedloop.sampled_loop`, the drive's limit and lag, the gauge's analogue
filter) and read by :attr:`~flexdesign.closedloop.SampledParts.measure`; no second model is
written.  The estimated keys are symbols of that model's parameter vector (:func:`estimation_keys`
says which keys can be); every other symbol keeps the configured value.

The estimator
-------------
Weighted least squares, the maximum-likelihood estimate under white Gaussian sensor noise:

    minimise  1/2 sum_k  ((theta_k - theta_m,k) / s_theta)^2 + ((w_k - w_m,k) / s_w)^2

with s_theta = Delta / sqrt(12) (the encoder's quantum Delta as uniform noise) and
s_w^2 = s_n^2 + q^2 / 12 (the gauge's noise ``sensors.strain_noise_std`` and its A/D step q).
It is solved by **multiple shooting** (Bock): each log is cut into intervals of
:data:`~flexdesign.defaults.IDENTIFY_INTERVAL_S`; the state at the start of each interval is a
decision variable and continuity between intervals an equality constraint, so an error in the
parameters cannot accumulate over the whole record (an open-loop hub drifts) and the start needs
only be near the measured path (the nodes start on the start model's path with the measured
angle).  IPOPT (through ``casadi.nlpsol``) solves it with a **Gauss-Newton** Hessian J^T J of the
residuals (passed as ``hess_lag``; it needs first derivatives only) plus a small
Levenberg-Marquardt term :data:`~flexdesign.defaults.IDENTIFY_REGULARISATION` that keeps the
steps bounded in directions the data do not see (a stuck hub forgets its velocity).  The key's
admissible ranges (:func:`flexdesign.params.key_info`) are bounds.  The per-sample model and its
Jacobian are compiled to native code (:func:`flexdesign.compile.compile_function`).

The stick switch.  The static friction model's Karnopp band (``friction.v_stick``) and its
stick arrest (``friction.t_stick``) are kept exactly as the simulation runs them: changing them
would identify another model than the one every other command uses.  Karnopp friction is
continuous in the velocity and the holding force, so the cost is continuous, but its derivative
jumps where a sample enters or leaves the band; Gauss-Newton uses the derivative of the branch
each sample is on, which converges near the solution, and several starts (``starts``, spread
around the configured values) guard against the local minima stick-slip can make.  The LuGre
model is smooth and needs none of this.

Error bars
----------
At the estimate, the sensitivities of the outputs to the keys and to each log's initial state
(nuisance parameters) are propagated through the whole record (single shooting: the same model
once more, differentiated), J = d r / d (keys, x_0).  The covariance of the keys is the keys'
block of s^2 (J^T J)^-1, s^2 = 2 cost / (N - n) the a-posteriori variance factor (1 when the
configured noise levels are right).  The singular values of J with its columns scaled by the
keys' values (the scaled sensitivity) show how many combinations the data determine.  A key is
**unidentifiable** when its relative standard error exceeds
:data:`~flexdesign.defaults.IDENTIFY_MAX_RELATIVE_ERROR`; it is named, with the key it is most
correlated with, never silently returned as if it were known.

:func:`predicted_errors` evaluates the same covariance at the configured values for a planned
voltage (the experiment design of ``flexdesign excite``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..cache import LruCache
from ..closedloop import SampledLoop, sampled_loop
from ..compile import compile_function
from ..defaults import (
    IDENTIFY_CLUSTER_S,
    IDENTIFY_INTERVAL_S,
    IDENTIFY_MAX_DEFECT,
    IDENTIFY_MAX_ITERATIONS,
    IDENTIFY_MAX_REFINEMENTS,
    IDENTIFY_MAX_RELATIVE_ERROR,
    IDENTIFY_REGULARISATION,
    IDENTIFY_SETTLED,
)
from ..errors import ParameterError
from ..params import ParameterSet, key_info
from ..progress import note
from ..rig import RigLog
from ..schema import did_you_mean
from .errors import IdentificationFailed

__all__ = [
    "EstimatedKey",
    "Identification",
    "IdentificationFailed",
    "estimation_keys",
    "noise_levels",
    "identify",
    "simulate_record",
    "predicted_errors",
    "ESTIMABLE_SECTIONS",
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


def _sample_expressions(loop: SampledLoop,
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


def _sample_function(loop: SampledLoop, symbols: tuple[str, ...]) -> ca.Function:
    """The model of one sample (:func:`_sample_expressions`) compiled with its Jacobian."""
    def build() -> ca.Function:
        f, jac = _sample_expressions(loop, symbols)
        return compile_function(f, what=f"the identification model, N = {loop.plant.n_modes}",
                                derivatives=(jac,))
    return _SAMPLE.get((loop.key, symbols), build)


_SENSITIVITY: LruCache[ca.Function] = LruCache(
    "identify.sensitivity_functions", maxsize=8,
    holds="the compiled sensitivity propagation of one sample by (structure_key, keys)")


def _sensitivity_function(loop: SampledLoop, symbols: tuple[str, ...]) -> ca.Function:
    """``g(xS, u, theta, p) -> (xS_next, [y; dy])``: one sample of the model and of its
    sensitivities S = d x / d (theta, x_0) (forward propagation, S_next = A S + [B 0]), with
    the readings' sensitivities dy = C S + [D 0]; xS = [x; vec(S)].  Compiled, so the error
    bars of a long record cost one pass over it."""
    def build() -> ca.Function:
        f, jac = _sample_expressions(loop, symbols)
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
    "identify.accumulated", maxsize=16,
    holds="a sample Function accumulated over n samples (building one costs ~1 s per 10^4)")


def _accumulated(f: ca.Function, n: int, key: tuple) -> ca.Function:
    """``f.mapaccum(n)``, built once per (what ``f`` is, ``n``): ``key`` names ``f``."""
    return _ACCUMULATED.get((*key, n), lambda: f.mapaccum(f"{f.name()}_acc{n}", n))


def _readings_pass(g: ca.Function, n: int, key: tuple) -> ca.Function:
    """``(xS0, U, theta, p) -> [y; dy] (each sample)``: ``g`` over ``n`` samples, its readings
    only (the accumulated states and sensitivities stay inside: 144 numbers a sample)."""
    def build() -> ca.Function:
        acc = _accumulated(g, n, key)
        args = [ca.MX.sym(acc.name_in(i), acc.sparsity_in(i)) for i in range(acc.n_in())]
        return ca.Function(f"{g.name()}_readings{n}", args, [acc(*args)[1]])
    return _ACCUMULATED.get(("readings", *key, n), build)


def _trajectory_function(f: ca.Function, n: int) -> ca.Function:
    """``(x0, U (1 x n), theta, p) -> (x_n, Y (2 x n))``: ``n`` samples of ``f``."""
    acc = f.mapaccum(f"{f.name()}_acc{n}", n)
    x0 = ca.MX.sym("x0", f.size1_in(0))
    us = ca.MX.sym("u", 1, n)
    th = ca.MX.sym("theta", f.size1_in(2))
    p = ca.MX.sym("p", f.size1_in(3))
    xs, ys = acc(x0, us, th, p)
    return ca.Function(f"interval{n}", [x0, us, th, p], [xs[:, -1], ys])


# --- the estimate ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Identification:
    """The result of :func:`identify`.

    Attributes
    ----------
    keys : tuple of EstimatedKey
        The estimated keys (their start values and bounds).
    estimate, standard_error : ndarray
        The estimates and their standard errors (same order as ``keys``).
    correlation : ndarray
        Correlation matrix of the estimates.
    singular_values : ndarray
        Singular values of the scaled sensitivity (keys' columns scaled by their values), largest
        first.
    unidentifiable : dict of str to str
        Keys the data cannot determine, each with the reason.
    cost, start_cost : float
        Weighted least-squares cost 1/2 sum r^2 at the estimate and at the start.
    variance_factor : float
        s^2 = 2 cost / (N - n): 1 when the configured noise levels are right.
    samples : int
        Samples fitted (all logs).
    iterations : int
        Solver iterations (of the best start).
    starts : int
        Starts tried.
    wall_time_s : float
        Time of the whole estimation, s.
    initial_states : tuple of ndarray
        Estimated plant state at the start of each log.
    status : str
        What each phase ended with.
    noise : ndarray
        The weights' standard deviations (angle, gauge).
    standard_error_white : ndarray
        The standard errors if the residuals were white: s (J^T J)^-1/2 (``standard_error`` is
        the cluster-robust one, module docstring).
    stationary : bool
        False when the single-shooting phase ended settled but not at a stationary point (a
        kink of the cost where the stick band switches): the estimate may then lie further from
        the optimum than its standard errors say.
    """

    keys: tuple[EstimatedKey, ...]
    estimate: np.ndarray
    standard_error: np.ndarray
    correlation: np.ndarray
    singular_values: np.ndarray
    unidentifiable: dict[str, str]
    cost: float
    start_cost: float
    variance_factor: float
    samples: int
    iterations: int
    starts: int
    wall_time_s: float
    initial_states: tuple[np.ndarray, ...]
    status: str
    noise: np.ndarray
    standard_error_white: np.ndarray = field(default_factory=lambda: np.zeros(0))
    stationary: bool = True

    def values(self) -> dict[str, float]:
        """Estimates by key."""
        return {k.key: float(v) for k, v in zip(self.keys, self.estimate, strict=True)}

    def errors(self) -> dict[str, float]:
        """Standard errors by key."""
        return {k.key: float(v) for k, v in zip(self.keys, self.standard_error, strict=True)}

    def covariance(self) -> np.ndarray:
        """Covariance matrix of the estimates."""
        s = self.standard_error
        return self.correlation * np.outer(s, s)


def _parameter_vector(loop: SampledLoop, params: ParameterSet) -> np.ndarray:
    return loop.parameter_vector(params)


def _theta(keys: Sequence[EstimatedKey], values: Sequence[float] | None = None) -> np.ndarray:
    return np.array([k.start for k in keys] if values is None else list(values), dtype=float)


def _rest_state(loop: SampledLoop, theta0: float) -> np.ndarray:
    x0 = np.zeros(loop.n_plant)
    x0[0] = theta0
    return x0


def _check_record(record: RigLog, period: float) -> None:
    n = len(record)
    if n < 2:
        raise ParameterError(f"{record.name}: a log needs at least 2 samples, got {n}")
    dt = np.diff(record.t)
    if np.any(np.abs(dt - period) > 1e-3 * period):
        i = int(np.argmax(np.abs(dt - period) > 1e-3 * period))
        raise ParameterError(f"{record.name}: row {i + 2}: the samples must be the controller's, "
                             f"every {period:g} s (sensors.sample_rate), got a step of "
                             f"{dt[i]:.6g} s")


def simulate_record(params: ParameterSet, record: RigLog, *, x0: np.ndarray | None = None,
                    values: Mapping[str, float] | None = None) -> np.ndarray:
    """The model's readings (2 x n: hub angle, gauge) for the record's voltage from ``x0``
    (default: at rest at the first measured angle), with ``values`` by key (default: the
    configured ones)."""
    loop = sampled_loop(params, ideal=True)
    keys = estimation_keys(params, list(values or {}) or ["plant.J_h"], loop=loop)
    th = _theta(keys, [values[k.key] for k in keys] if values else None)
    f = _sample_function(loop, tuple(k.symbol for k in keys))
    x0 = _rest_state(loop, float(record.theta[0])) if x0 is None else np.asarray(x0, float)
    sim = _accumulated(f, len(record), ("sample", loop.key, tuple(k.symbol for k in keys)))
    _, ys = sim(x0, record.u[None, :], th, _parameter_vector(loop, params))
    return np.asarray(ys)


@dataclass
class _Problem:
    """The multiple-shooting NLP of one set of logs (built once, solved from several starts)."""

    solver: ca.Function
    n_theta: int
    node_counts: list[int]
    nx: int
    state_scale: np.ndarray
    lbx: np.ndarray
    ubx: np.ndarray
    cost: ca.Function


def _build_problem(loop: SampledLoop, f: ca.Function, keys: Sequence[EstimatedKey],
                   records: Sequence[RigLog], p: np.ndarray, sigma: np.ndarray,
                   state_scale: np.ndarray, interval: int, max_iter: int) -> _Problem:
    nx, n_th = loop.n_plant, len(keys)
    scale = np.array([k.scale for k in keys])
    th_s = ca.MX.sym("theta_scaled", n_th)
    th = th_s * ca.DM(scale)
    seg = _trajectory_function(f, interval)
    residuals, defects, nodes, counts = [], [], [], []
    d_scale = ca.DM(state_scale)
    for j, rec in enumerate(records):
        m = len(rec) // interval
        counts.append(m)
        s = ca.MX.sym(f"nodes_{j}", nx, m)
        nodes.append(ca.vec(s))
        phys = ca.diag(d_scale) @ s
        us = ca.DM(rec.u[None, :m * interval])  # the intervals side by side, as map takes them
        x_end, ys = seg.map(m, "thread", 2)(phys, us, th, ca.DM(p))
        meas = ca.DM(np.vstack([rec.theta, rec.gauge])[:, :m * interval])
        residuals.append(ca.vec((ys - meas) / ca.DM(sigma)))
        if m > 1:
            defects.append(ca.vec((x_end[:, :-1] - phys[:, 1:]) / d_scale))
    r = ca.vertcat(*residuals)
    g = ca.vertcat(*defects) if defects else ca.MX(0, 1)
    w = ca.vertcat(th_s, *nodes)
    n_r = r.numel()
    jr = ca.jacobian(r, w)
    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", g.numel())
    hess = lam_f * (ca.mtimes(jr.T, jr) / n_r
                    + IDENTIFY_REGULARISATION * ca.MX.eye(w.numel()))
    hess_lag = ca.Function("nlp_hess_l", [w, ca.MX.sym("p", 0), lam_f, lam_g], [ca.triu(hess)])
    # stop as soon as the cost has settled with the intervals nearly joined: the single-shooting
    # phase (:func:`_refine`) finishes from there
    ipopt = {"print_level": 0, "sb": "yes", "max_iter": max_iter, "tol": 1e-8,
             "nlp_scaling_method": "none", "mu_strategy": "adaptive",
             "acceptable_tol": 1e10, "acceptable_dual_inf_tol": 1e10,
             "acceptable_compl_inf_tol": 1e10, "acceptable_obj_change_tol": 1e-4,
             "acceptable_constr_viol_tol": IDENTIFY_MAX_DEFECT, "acceptable_iter": 2}
    opts = {"hess_lag": hess_lag, "print_time": False, "ipopt": ipopt}
    solver = ca.nlpsol("identify", "ipopt", {"x": w, "f": 0.5 * ca.sumsqr(r) / n_r, "g": g}, opts)
    lbx = np.full(w.numel(), -np.inf)
    ubx = np.full(w.numel(), np.inf)
    lbx[:n_th] = [k.lower / k.scale for k in keys]
    ubx[:n_th] = [k.upper / k.scale for k in keys]
    cost = ca.Function("cost", [w], [0.5 * ca.sumsqr(r)])
    return _Problem(solver, n_th, counts, nx, state_scale, lbx, ubx, cost)


def _initial_nodes(f: ca.Function, rec: RigLog, x0: np.ndarray, th: np.ndarray, p: np.ndarray,
                   interval: int, key: tuple) -> np.ndarray:
    """Node states on the start model's path, with the measured angle (nx x m)."""
    m = len(rec) // interval
    xs, _ = _accumulated(f, m * interval, key)(x0, rec.u[None, :m * interval], th, p)
    xs = np.hstack([x0[:, None], np.asarray(xs)[:, :m * interval - 1]])
    nodes = xs[:, ::interval][:, :m].copy()
    nodes[0] = rec.theta[:m * interval:interval]
    return nodes


def _sensitivity(loop: SampledLoop, symbols: tuple[str, ...], rec: RigLog, x0: np.ndarray,
                 th: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Readings (2 x n) and d readings / d (theta, x0) (2n x (n_theta + nx), rows in sample
    order, angle then gauge) over the record: the single-shooting trajectory and its forward
    sensitivities in one compiled pass."""
    g = _sensitivity_function(loop, symbols)
    nx, nt, n = loop.n_plant, len(symbols), len(rec)
    start = np.concatenate([x0, np.hstack([np.zeros((nx, nt)), np.eye(nx)]).T.ravel()])
    out = np.asarray(_readings_pass(g, n, ("sensitivity", loop.key, symbols))(
        start, rec.u[None, :], th, p))
    ys = out[:2]
    dy = out[2:].reshape(nt + nx, 2, n)   # vec of the 2 x (nt + nx) matrix, column-major
    return ys, dy.transpose(2, 1, 0).reshape(2 * n, nt + nx)


def _stack(blocks: Sequence[np.ndarray], n_theta: int, nx: int) -> np.ndarray:
    """The sensitivities of all logs in one matrix: columns theta, then each log's own x0."""
    rows = sum(b.shape[0] for b in blocks)
    full = np.zeros((rows, n_theta + len(blocks) * nx))
    r0 = 0
    for j, b in enumerate(blocks):
        full[r0:r0 + b.shape[0], :n_theta] = b[:, :n_theta]
        full[r0:r0 + b.shape[0], n_theta + j * nx:n_theta + (j + 1) * nx] = b[:, n_theta:]
        r0 += b.shape[0]
    return full


def _covariance(keys: Sequence[EstimatedKey], jac: np.ndarray, n_theta: int, *,
                residual: np.ndarray | None = None,
                cluster_rows: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Standard errors, correlation and scaled singular values of the keys from the weighted
    sensitivities ``jac`` (rows: residuals; columns: keys, then nuisance states).

    Without ``residual``: the inverse Fisher information (J^T J)^-1.  With it: the
    cluster-robust (sandwich) covariance A^-1 B A^-1, A = J^T J, B = sum_c g_c g_c^T over
    clusters of ``cluster_rows`` consecutive rows, g_c = J_c^T r_c; it stays right when the
    residuals are correlated within a cluster (an encoder's quantisation error is constant
    while the hub is stuck), where the inverse Fisher information is too small.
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
        n_c = max(1, full.shape[0] // max(cluster_rows, 1))
        edges = np.linspace(0, full.shape[0], n_c + 1).astype(int)
        scores = np.add.reduceat(full * residual[:, None], edges[:-1], axis=0)  # g_c^T rows
        left = (v[:n_theta] * inv_s2) @ v.T          # the keys' rows of A^-1
        half = left @ scores.T
        cov = half @ half.T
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


def _unidentifiable(keys: Sequence[EstimatedKey], estimate: np.ndarray, se: np.ndarray,
                    corr: np.ndarray) -> dict[str, str]:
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


def _starts(keys: Sequence[EstimatedKey], count: int, seed: int) -> list[np.ndarray]:
    """The configured values, then ``count - 1`` starts with each key's value times a factor drawn
    log-uniformly in [1/1.5, 1.5] (within the key's bounds)."""
    base = _theta(keys)
    out = [base]
    rng = np.random.default_rng(seed)
    for _ in range(count - 1):
        factor = np.exp(rng.uniform(-math.log(1.5), math.log(1.5), base.size))
        cand = np.where(base != 0, base * factor, base)
        low = np.array([k.lower for k in keys])
        high = np.array([k.upper for k in keys])
        out.append(np.clip(cand, low, high))
    return out


def identify(params: ParameterSet, records: Sequence[RigLog], keys: Sequence[str], *,
             starts: int = 1, seed: int = 0, interval_s: float = IDENTIFY_INTERVAL_S,
             max_iterations: int = IDENTIFY_MAX_ITERATIONS) -> Identification:
    """Estimate ``keys`` (dotted names, :func:`estimation_keys`) from open-loop ``records``.

    Parameters
    ----------
    params : ParameterSet
        The configuration: the start values of the keys, every other value, the structure (N,
        friction model, drive, gauge filter) and the sensors' noise levels.
    records : sequence of RigLog
        Logs at the controller's sample times (:func:`flexdesign.rig.read_log`).
    keys : sequence of str
        Keys to estimate.
    starts : int
        Starts of the solver: the configured values, then values spread around them (the
        lowest cost wins).
    seed : int
        Seed of the spread starts.
    interval_s : float
        Length of a shooting interval, s.

    Raises
    ------
    ParameterError
        Bad keys, a record not at the sample period, too short for one interval.
    IdentificationFailed
        No start converged.
    """
    begin = time.perf_counter()
    loop = sampled_loop(params, ideal=True)
    est = estimation_keys(params, keys, loop=loop)
    interval = max(1, int(round(interval_s / loop.period)))
    for rec in records:
        _check_record(rec, loop.period)
        if len(rec) < 2 * interval:
            raise ParameterError(f"{rec.name}: too short to fit: {len(rec)} samples, the fit "
                                 f"needs at least two shooting intervals ({2 * interval} samples, "
                                 f"{2 * interval * loop.period:g} s)")
    sigma = noise_levels(params)
    p = _parameter_vector(loop, params)
    symbols = tuple(k.symbol for k in est)
    f = _sample_function(loop, symbols)
    th0 = _theta(est)
    x0s = [_rest_state(loop, float(r.theta[0])) for r in records]
    key = ("sample", loop.key, symbols)
    paths = [np.asarray(_accumulated(f, len(r), key)(x0, r.u[None, :], th0, p)[0]) for r, x0 in
             zip(records, x0s, strict=True)]
    state_scale = np.maximum(np.max([np.abs(x).max(axis=1) for x in paths], axis=0), 1e-6)
    problem = _build_problem(loop, f, est, records, p, sigma, state_scale, interval,
                             max_iterations)
    scale = np.array([k.scale for k in est])
    best = None
    candidates = _starts(est, max(1, int(starts)), seed)
    statuses = []
    for i, th_start in enumerate(candidates):
        note(f"identify: start {i + 1} of {len(candidates)}")
        nodes = [(_initial_nodes(f, r, x0, th_start, p, interval, key) / state_scale[:, None])
                 for r, x0 in zip(records, x0s, strict=True)]
        w0 = np.concatenate([th_start / scale] + [n.T.ravel() for n in nodes])
        sol = problem.solver(x0=w0, lbx=problem.lbx, ubx=problem.ubx, lbg=0, ubg=0)
        stats = problem.solver.stats()
        w = np.asarray(sol["x"]).ravel()
        defect = float(np.max(np.abs(np.asarray(sol["g"])), initial=0.0))
        statuses.append(f"{stats['return_status']}, largest defect {defect:.2g}")
        if not np.all(np.isfinite(w)):
            continue
        # the keys where multiple shooting left them (inside their bounds), even with the
        # intervals not yet joined (a model that misses part of the arm joins them last)
        theta_ms = np.clip(w[:len(est)] * scale, [k.lower for k in est], [k.upper for k in est])
        init, off = [], len(est)
        for m in problem.node_counts:
            init.append(w[off:off + loop.n_plant] * state_scale)
            off += m * loop.n_plant
        # each log from its first node (when the intervals are nearly joined), or at rest at its
        # first angle (where a rig's log starts): whichever fits the estimate better
        init = [min((x_node, x_rest) if defect <= IDENTIFY_MAX_DEFECT else (x_rest,),
                    key=lambda x0, r=rec: _cost(loop, symbols, r, theta_ms, x0, p, sigma))
                for rec, x_node, x_rest in zip(records, init, x0s, strict=True)]
        refined = _refine(loop, symbols, est, records, theta_ms, init, p, sigma, state_scale)
        if refined is None:
            statuses[-1] += "; the single-shooting refinement did not converge"
            continue
        if best is None or refined[0] < best[0]:
            best = (*refined, stats, float(problem.cost(w0)))
    if best is None:
        raise IdentificationFailed(f"identify: the solver did not converge from any of "
                                   f"{len(candidates)} start(s) ({'; '.join(statuses)}); nothing "
                                   "was written.  Try more --starts, a start config nearer the "
                                   "arm, or a longer log")
    cost, theta, init, jac_all, r_all, n_refine, stationary, stats, start_cost = best
    variance = float(r_all @ r_all) / max(r_all.size - len(est), 1)
    se, corr, sv = _covariance(est, jac_all, len(est), residual=r_all,
                               cluster_rows=2 * max(1, int(round(IDENTIFY_CLUSTER_S
                                                                 / loop.period))))
    se_white = _covariance(est, jac_all, len(est))[0] * math.sqrt(variance)
    return Identification(
        keys=est, estimate=theta, standard_error=se, correlation=corr, singular_values=sv,
        unidentifiable=_unidentifiable(est, theta, se, corr), cost=cost, start_cost=start_cost,
        variance_factor=variance, samples=sum(len(r) for r in records),
        iterations=int(stats["iter_count"]) + n_refine, starts=len(candidates),
        wall_time_s=time.perf_counter() - begin, initial_states=tuple(init),
        status=(f"multiple shooting: {stats['return_status']} after {stats['iter_count']} "
                f"iterations; single shooting: "
                + ("converged" if stationary else "settled at a kink of the cost, not at a "
                   "stationary point") + f" after {n_refine} evaluations"),
        noise=sigma, standard_error_white=se_white, stationary=stationary)


def _cost(loop: SampledLoop, symbols: tuple[str, ...], rec: RigLog, theta: np.ndarray,
          x0: np.ndarray, p: np.ndarray, sigma: np.ndarray) -> float:
    """The weighted cost 1/2 sum r^2 of one log by single shooting from ``x0``."""
    f = _sample_function(loop, symbols)
    _, ys = _accumulated(f, len(rec), ("sample", loop.key, symbols))(x0, rec.u[None, :], theta, p)
    r = (np.asarray(ys) - np.vstack([rec.theta, rec.gauge])) / sigma[:, None]
    return 0.5 * float(np.sum(r * r))


#: Evaluations over which the refinement's cost must have settled when it runs out of them.
_SETTLE = 8


def _residuals(loop: SampledLoop, symbols: tuple[str, ...], records: Sequence[RigLog],
               theta: np.ndarray, init: Sequence[np.ndarray], p: np.ndarray,
               sigma: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Weighted residuals of all logs by single shooting from their initial states, and their
    sensitivities (columns: theta, then each log's initial state)."""
    blocks, residuals = [], []
    for rec, x0 in zip(records, init, strict=True):
        ys, jac = _sensitivity(loop, symbols, rec, x0, theta, p)
        weights = np.repeat(sigma[None, :], len(rec), axis=0).ravel()
        blocks.append(jac / weights[:, None])
        residuals.append(((ys - np.vstack([rec.theta, rec.gauge])).T.ravel()) / weights)
    return np.concatenate(residuals), _stack(blocks, len(theta), loop.n_plant)


def _refine(loop: SampledLoop, symbols: tuple[str, ...], keys: Sequence[EstimatedKey],
            records: Sequence[RigLog], theta: np.ndarray, init: Sequence[np.ndarray],
            p: np.ndarray, sigma: np.ndarray, state_scale: np.ndarray):
    """Phase two: the single-shooting least-squares problem in the keys and the logs' initial
    states, from the multiple-shooting solution (SciPy's trust-region reflective method with the
    model's exact sensitivities).  Multiple shooting brings the estimate near the optimum however
    far the start; near it, where stick-slip makes the continuity constraints hard to close to
    the last digit, the single-shooting problem has no constraints left to close.  Returns
    (cost, theta, initial states, sensitivities, residuals, evaluations) or None."""
    from scipy.optimize import least_squares

    n_t, nx = len(keys), loop.n_plant
    scale = np.array([k.scale for k in keys])
    col = np.concatenate([scale, np.tile(state_scale, len(records))])
    memo: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}
    costs: list[float] = []

    def split(z: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
        v = z * col
        return v[:n_t], [v[n_t + j * nx:n_t + (j + 1) * nx] for j in range(len(records))]

    def evaluate(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        key = z.tobytes()
        if key not in memo:
            memo.clear()
            th, x0 = split(z)
            memo[key] = _residuals(loop, symbols, records, th, x0, p, sigma)
            costs.append(0.5 * float(memo[key][0] @ memo[key][0]))
        return memo[key]

    lower = np.concatenate([[k.lower for k in keys], np.full(nx * len(records), -np.inf)]) / col
    upper = np.concatenate([[k.upper for k in keys], np.full(nx * len(records), np.inf)]) / col
    z0 = np.clip(np.concatenate([theta, *init]) / col, lower, upper)
    inside = np.isfinite(lower) & (z0 <= lower)
    z0[inside] = lower[inside] + 1e-9 * np.maximum(np.abs(lower[inside]), 1.0)
    # the cost's derivative jumps where a sample crosses the stick band, so its gradient never
    # vanishes at the optimum: the refinement ends when its steps or its gains become negligible
    try:
        sol = least_squares(lambda z: evaluate(z)[0], z0, jac=lambda z: evaluate(z)[1] * col,
                            bounds=(lower, upper), method="trf", x_scale="jac", ftol=1e-9,
                            xtol=1e-8, gtol=1e-12, max_nfev=IDENTIFY_MAX_REFINEMENTS)
    except (ValueError, np.linalg.LinAlgError):
        return None
    # out of evaluations while creeping along a kink: accepted once the cost has settled
    settled = len(costs) > _SETTLE and min(costs[:-_SETTLE]) - min(costs) <= IDENTIFY_SETTLED
    if sol.status < 0 or (sol.status == 0 and not settled) or not np.all(np.isfinite(sol.x)):
        return None
    th, x0 = split(sol.x)
    r, jac = evaluate(sol.x)
    # gtol or ftol (with the local model agreeing): stationary; xtol or out of evaluations: the
    # trust region shrank onto a kink
    return 0.5 * float(r @ r), th, x0, jac, r, int(sol.nfev), sol.status in (1, 2)


def predicted_errors(params: ParameterSet, *, t: np.ndarray, u: np.ndarray,
                     keys: Sequence[str]) -> dict[str, float]:
    """Predicted standard errors of ``keys`` for an open-loop experiment with voltage ``u`` at
    times ``t`` (the controller's samples), from the Fisher information of the model at the
    configured values and noise levels, the arm starting at rest (its initial state estimated
    with the keys, as :func:`identify` does).  Infinite for a key the signal does not excite."""
    loop = sampled_loop(params, ideal=True)
    est = estimation_keys(params, keys, loop=loop)
    rec = RigLog(np.asarray(t, float), np.asarray(u, float), np.zeros(len(t)), np.zeros(len(t)),
                 "planned")
    _check_record(rec, loop.period)
    sigma = noise_levels(params)
    _, jac = _sensitivity(loop, tuple(k.symbol for k in est), rec, _rest_state(loop, 0.0),
                          _theta(est), _parameter_vector(loop, params))
    jac = jac / np.repeat(sigma[None, :], len(rec), axis=0).ravel()[:, None]
    se, _, _ = _covariance(est, _stack([jac], len(est), loop.n_plant), len(est))
    return {k.key: float(s) for k, s in zip(est, se, strict=True)}
