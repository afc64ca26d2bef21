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
It is solved in two phases, on a horizon that grows.

1. **Multiple shooting** (Bock) on each log's first window
   (:data:`~flexdesign.defaults.IDENTIFY_WINDOWS_S`: 3 s, and again 4 s): the window is cut
   into intervals of :data:`~flexdesign.defaults.IDENTIFY_INTERVAL_S`; the state at the start of
   each interval is a decision variable and continuity between intervals an equality
   constraint, so an error in the parameters cannot accumulate (an open-loop hub drifts) and the
   start needs only be near the measured path (the nodes start on the start model's path with
   the measured angle).  IPOPT (through ``casadi.nlpsol``) solves it with a **Gauss-Newton**
   Hessian J^T J of the residuals (passed as ``hess_lag``; it needs first derivatives only) plus
   a small Levenberg-Marquardt term :data:`~flexdesign.defaults.IDENTIFY_REGULARISATION` that
   keeps the steps bounded in directions the data do not see (a stuck hub forgets its velocity);
   the keys' admissible ranges (:func:`flexdesign.params.key_info`) are bounds.  It hands over
   once its cost has settled with the intervals within
   :data:`~flexdesign.defaults.IDENTIFY_MAX_DEFECT` of joined (or after
   :data:`~flexdesign.defaults.IDENTIFY_MAX_ITERATIONS`).  The single-shooting problem of the
   window (below) then finishes it, each log started from its first node and from rest at its
   first angle, the lower cost kept.
2. **Single shooting** in the keys and each log's initial state (SciPy's trust-region
   reflective least squares with the model's exact sensitivities,
   :func:`~flexdesign.analysis.identify_model.sensitivities`) on the logs' first samples, the
   horizon grown by sqrt(2) a step, each step from the last one's keys and initial states.  The
   fits from the two windows are grown to :data:`~flexdesign.defaults.IDENTIFY_SCREEN_S` (12 s,
   or the whole logs when shorter) and compared there; the lower cost is restarted from
   around its estimate (below) and alone grown to the whole logs.  Steps short of the whole
   logs, and the restarts, end at a relative cost change of 1e-6 and solve their trust-region
   steps by LSMR; the last step is solved to the end with exact steps.

Why the horizon grows.  Fitted at once, a whole open-loop log with stick-slip has local minima
far from the truth: a stick event a sample early or late offsets the hub angle for the rest of
the log, and multiple shooting over the whole log, with its continuity constraints closed, ends
in them as single shooting does (``benchmarks/identify.py`` measured fits of 12 s logs ending
240-2 000 000 above the truth's cost, with estimates up to 55 standard errors off).  A short
window has few stick events and a narrow spread of drift, so its fit lands in the truth's basin;
each longer horizon's minimum then lies within the basin of the estimate of the one before.  A
window can still lead into a local minimum at a later step that the other window does not,
hence two, compared at the screening horizon: cheap starts, then one full fit.  ``starts`` adds
starts spread around the configured values to each window's multiple-shooting phase.

Restarts.  Whether the hub's velocity enters the stick band near a reversal decides whether it
sticks there, so the cost jumps where a change of the keys makes or unmakes a stick event (on
a line from an estimate in a local minimum to the truth, the cost rose by 1700 and then fell by
2300 within a twentieth of the way, ``benchmarks/identify.py`` seed 37); a fit in the wrong
branch cannot see the lower one by its derivatives.  At the screening horizon the fit is
therefore restarted :data:`~flexdesign.defaults.IDENTIFY_RESTARTS` times from its estimate with
the keys moved by a random draw from its covariance times
:data:`~flexdesign.defaults.IDENTIFY_RESTART_SPREAD`, each from the best so far, the lowest cost
kept (a search among the branches near the estimate, seeded by ``seed``).

The per-sample model and its Jacobian are compiled to native code
(:func:`flexdesign.compile.compile_function`).

The stick switch.  The static friction model's Karnopp band (``friction.v_stick``) and its
stick arrest (``friction.t_stick``) are kept exactly as the simulation runs them: changing them
would identify another model than the one every other command uses.  Karnopp friction is
continuous in the velocity and the holding force, so the cost is continuous, but its derivative
jumps where a sample enters or leaves the band: the gradient never vanishes at the optimum, so
the second phase ends when its cost has settled (:data:`~flexdesign.defaults.IDENTIFY_SETTLED`)
and says whether that was at a stationary point (:attr:`Identification.stationary`).  A change of
the parameters that moves a stick event by a sample makes local minima; the growing horizon
and the two windows above guard against them, and the benchmark (``benchmarks/identify.py``)
measures how often a fit still ends above the truth's cost.  The LuGre model is smooth and has
none of this.

Error bars
----------
At the estimate, the sensitivities of the outputs to the keys and to each log's initial state
(nuisance parameters) are propagated through the whole record, J = d r / d (keys, x_0).  The
estimate's error is, to first order, A e with A = (J^T J)^-1 J^T and e the sensors' errors, so
its covariance is A S A^T with S theirs (:func:`~flexdesign.analysis.identify_model.covariance`):
the gauge's noise is white, but the encoder's error is its quantisation error Q(theta) - theta of
the angle the arm took, the same whenever the hub is at the same angle (a stuck hub keeps it for
as long as it sticks), with the encoder's grid at a random offset
(:func:`~flexdesign.analysis.identify_model.encoder_error_covariance`).  Each sensor's part is
scaled by its residuals' mean square where that exceeds the configured noise.  The inverse Fisher
information s^2 (J^T J)^-1, s^2 = 2 cost / (N - n), as if the residuals were white, is kept as
``standard_error_white``: with a stuck hub it is far too small.  The singular values of J with
its columns scaled by the keys' values (the scaled sensitivity) show how many combinations the
data determine.  A key is **unidentifiable** when its relative standard error exceeds
:data:`~flexdesign.defaults.IDENTIFY_MAX_RELATIVE_ERROR`; it is named, with the key it is most
correlated with, never silently returned as if it were known.

:func:`~flexdesign.analysis.identify_model.predicted_errors` evaluates the white-noise covariance
at the configured values for a planned voltage (the experiment design of ``flexdesign excite``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import casadi as ca
import numpy as np

from ..closedloop import SampledLoop, sampled_loop
from ..defaults import (
    IDENTIFY_INTERVAL_S,
    IDENTIFY_MAX_DEFECT,
    IDENTIFY_MAX_ITERATIONS,
    IDENTIFY_MAX_REFINEMENTS,
    IDENTIFY_REGULARISATION,
    IDENTIFY_RESTART_SPREAD,
    IDENTIFY_RESTARTS,
    IDENTIFY_SCREEN_S,
    IDENTIFY_SETTLED,
    IDENTIFY_WINDOWS_S,
)
from ..errors import ParameterError
from ..params import ParameterSet
from ..progress import note
from ..rig import RigLog
from .errors import IdentificationFailed
from .identify_model import (
    CHUNK,
    ESTIMABLE_SECTIONS,
    GAUGE_OFFSET,
    EstimatedKey,
    accumulated,
    check_record,
    covariance,
    estimation_keys,
    noise_levels,
    predicted_errors,
    residuals,
    rest_state,
    run_chunked,
    sample_function,
    simulate_record,
    start_values,
    synthetic_log,
    trajectory_function,
    unidentifiable_keys,
)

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
    "GAUGE_OFFSET",
    "synthetic_log",
]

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
        the one under the sensors' error models, module docstring).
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


@dataclass
class _Problem:
    """The multiple-shooting NLP of one set of logs (built once, solved from several starts)."""

    solver: ca.Function
    node_counts: list[int]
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
    seg = trajectory_function(f, interval)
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
    return _Problem(solver, counts, lbx, ubx, cost)


def _initial_nodes(f: ca.Function, rec: RigLog, x0: np.ndarray, th: np.ndarray, p: np.ndarray,
                   interval: int, key: tuple) -> np.ndarray:
    """Node states on the start model's path, with the measured angle (nx x m)."""
    m = len(rec) // interval
    xs, _ = accumulated(f, m * interval, key)(x0, rec.u[None, :m * interval], th, p)
    xs = np.hstack([x0[:, None], np.asarray(xs)[:, :m * interval - 1]])
    nodes = xs[:, ::interval][:, :m].copy()
    nodes[0] = rec.theta[:m * interval:interval]
    return nodes


def _starts(keys: Sequence[EstimatedKey], count: int, seed: int) -> list[np.ndarray]:
    """The configured values, then ``count - 1`` starts with each key's value times a factor drawn
    log-uniformly in [1/1.5, 1.5] (within the key's bounds)."""
    base = start_values(keys)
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
             max_iterations: int = IDENTIFY_MAX_ITERATIONS,
             restarts: int = IDENTIFY_RESTARTS) -> Identification:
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
        Starts of each first window's multiple-shooting phase: the configured values, then
        values spread around them (the lowest cost wins).
    seed : int
        Seed of the spread starts and of the restarts.
    interval_s : float
        Length of a shooting interval, s.
    max_iterations : int
        Iterations of the multiple-shooting phase from one start.
    restarts : int
        Restarts of the fit at the screening horizon from its estimate perturbed by its
        covariance (module docstring); the lowest cost kept.

    Raises
    ------
    ParameterError
        Bad keys, a record not at the sample period, too short for one interval.
    IdentificationFailed
        No start converged.
    """
    begin = time.perf_counter()
    params = _drive_of(params, records, keys)
    loop = sampled_loop(params, ideal=True)
    est = estimation_keys(params, keys, loop=loop)
    interval = max(1, int(round(interval_s / loop.period)))
    for rec in records:
        check_record(rec, loop.period)
        if len(rec) < 2 * interval:
            raise ParameterError(f"{rec.name}: too short to fit: {len(rec)} samples, the fit "
                                 f"needs at least two shooting intervals ({2 * interval} samples, "
                                 f"{2 * interval * loop.period:g} s)")
    sigma = noise_levels(params)
    p = loop.parameter_vector(params)
    symbols = tuple(k.symbol for k in est)
    f = sample_function(loop, symbols)
    th0 = start_values(est)
    x0s = [rest_state(loop, float(r.theta[0])) for r in records]
    key = ("sample", loop.key, symbols)
    start_cost = _cost(f, key, records, th0, x0s, p, sigma)
    candidates = _starts(est, max(1, int(starts)), seed)
    longest = max(len(r) for r in records)
    screen = min(longest, int(round(IDENTIFY_SCREEN_S / loop.period)))
    fit = _Fit(loop, f, key, est, records, p, sigma, interval, max_iterations,
               params.sensors.encoder_resolution)
    # phase 1 on each log's first window, for each window length (the whole logs when they are
    # not much longer); each grown to the screening horizon, where the lowest cost is kept
    paths, statuses, seen = [], [], set()
    for window_s in IDENTIFY_WINDOWS_S:
        window = max(2 * interval, int(round(window_s / loop.period)))
        heads = [r if len(r) < 2 * window else r.window(0, window) for r in records]
        if (lengths := tuple(map(len, heads))) in seen:
            continue
        seen.add(lengths)
        first = fit.first_window(heads, x0s, candidates, statuses)
        if first is None:
            continue
        path = fit.grow(first, max(lengths), window, screen)
        if isinstance(path, str):
            statuses.append(path)
            continue
        paths.append(path)
    if not paths:
        raise IdentificationFailed(f"identify: the solver did not converge from any of "
                                   f"{len(candidates)} start(s) ({'; '.join(statuses)}); nothing "
                                   "was written.  Try more --starts, a start config nearer the "
                                   "arm, or a longer log")
    best = min(paths, key=lambda path: path.cost)
    best, hops = fit.hop(best, screen, restarts, np.random.default_rng(seed))
    if screen < longest:  # phase 2 to the whole logs, from the screened estimate
        best = fit.grow(best, screen, best.window, longest)
        if isinstance(best, str):
            raise IdentificationFailed(f"identify: {best} (multiple shooting: "
                                       f"{'; '.join(statuses)}); nothing was written.  Try a "
                                       "start config nearer the arm or a shorter log")
    se, corr, sv = fit.errors(best, fit.records)
    variance = float(best.residual @ best.residual) / max(best.residual.size - len(est), 1)
    with np.errstate(invalid="ignore"):  # an infinite error stays infinite
        se_white = covariance(est, best.jac, len(est))[0] * math.sqrt(variance)
    grown_text = (f" on the first {best.window * loop.period:g} s, then grown to "
                  + ", ".join(f"{h * loop.period:g}" for h in best.horizons) + " s"
                  if best.horizons else "")
    screened = (f"; the lowest of {len(paths)} window lengths' fits at "
                f"{screen * loop.period:g} s kept" if len(paths) > 1 else "")
    stats = best.stats
    return Identification(
        keys=est, estimate=best.theta, standard_error=se, correlation=corr, singular_values=sv,
        unidentifiable=unidentifiable_keys(est, best.theta, se, corr), cost=best.cost,
        start_cost=start_cost, variance_factor=variance, samples=sum(len(r) for r in records),
        iterations=int(stats["iter_count"]) + best.evaluations, starts=len(candidates),
        wall_time_s=time.perf_counter() - begin, initial_states=tuple(best.init),
        status=(f"multiple shooting: {stats['return_status']} after {stats['iter_count']} "
                f"iterations; single shooting{grown_text}: "
                + ("converged" if best.stationary else "settled at a kink of the cost, not at a "
                   "stationary point") + f" after {best.evaluations} evaluations{screened}"
                + f"; {hops}"),
        noise=sigma, standard_error_white=se_white, stationary=best.stationary)


@dataclass(frozen=True)
class _Path:
    """One fit of the logs' first ``horizon`` samples: the single-shooting phase's result."""

    cost: float
    theta: np.ndarray
    init: list[np.ndarray]
    jac: np.ndarray
    residual: np.ndarray
    evaluations: int
    stationary: bool
    stats: dict
    window: int
    horizons: tuple[int, ...] = ()


@dataclass
class _Fit:
    """What the phases of one :func:`identify` share."""

    loop: SampledLoop
    f: ca.Function
    key: tuple
    est: tuple[EstimatedKey, ...]
    records: Sequence[RigLog]
    p: np.ndarray
    sigma: np.ndarray
    interval: int
    max_iterations: int
    resolution: float
    state_scale: np.ndarray | None = None

    def errors(self, path: _Path,
               records: Sequence[RigLog]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Standard errors, correlation and scaled singular values of the keys at ``path``'s
        estimate (a fit of ``records``), under the sensors' error models (:func:`covariance`),
        the encoder's on the angles the model took."""
        angles, start = [], 0
        for rec in records:
            angles.append(rec.theta + self.sigma[0] * path.residual[start:start + 2 * len(rec):2])
            start += 2 * len(rec)
        return covariance(self.est, path.jac, len(self.est), residual=path.residual,
                          encoder_angles=angles, resolution=self.resolution)

    def hop(self, path: _Path, n: int, count: int,
            rng: np.random.Generator) -> tuple[_Path, str]:
        """``count`` restarts of ``path``, the single-shooting fit of the logs' first ``n``
        samples, each from the best estimate so far with its keys moved by a draw from its
        covariance times ``IDENTIFY_RESTART_SPREAD`` squared (the initial states kept); a restart
        replaces the estimate when it lowers the cost by more than ``IDENTIFY_SETTLED``.  The
        best path, and what the restarts did."""
        est, lowered, before, spent = self.est, 0, path.cost, path.evaluations
        heads = [r if len(r) <= n else r.window(0, n) for r in self.records]
        final = n >= max(len(r) for r in self.records)
        low = np.array([k.lower for k in est])
        high = np.array([k.upper for k in est])
        symbols = tuple(k.symbol for k in est)
        root = None
        for i in range(count):
            note(f"identify: restart {i + 1} of {count} from the estimate of the first "
                 f"{n * self.loop.period:g} s")
            if root is None:  # the best estimate's covariance: its eigenvectors, sqrt(eigenvalues)
                se, corr, _ = self.errors(path, heads)
                finite = np.isfinite(se)
                cov = np.where(np.outer(finite, finite), corr * np.outer(se, se), 0.0)
                w, vecs = np.linalg.eigh(np.nan_to_num(cov))
                root = vecs, np.sqrt(np.maximum(w, 0.0))
            step = IDENTIFY_RESTART_SPREAD * root[0] @ (root[1] * rng.standard_normal(len(est)))
            theta = np.clip(path.theta + step, low, high)
            out = _refine(self.loop, symbols, est, heads, theta, path.init, self.p,
                          self.sigma, self.state_scale, final=False)
            spent += out[5] if out is not None else 0
            if out is None or out[0] >= path.cost - IDENTIFY_SETTLED:
                continue
            lowered, root = lowered + 1, None
            path = _Path(*out, stats=path.stats, window=path.window, horizons=path.horizons)
        if lowered and final:  # the restarts' steps are cheap ones: the fit's own finish
            out = _refine(self.loop, symbols, est, heads, path.theta, path.init, self.p,
                          self.sigma, self.state_scale, final=True)
            spent += out[5] if out is not None else 0
            if out is not None and out[0] <= path.cost:
                path = _Path(*out, stats=path.stats, window=path.window, horizons=path.horizons)
        path = replace(path, evaluations=spent)
        if not count:
            return path, "no restarts"
        return path, (f"{count} restarts from the estimate of the first "
                      f"{n * self.loop.period:g} s ({IDENTIFY_RESTART_SPREAD:g} standard "
                      f"errors): {lowered} lowered the cost"
                      + (f", by {before - path.cost:.4g} in all" if lowered else ""))

    def first_window(self, heads: Sequence[RigLog], x0s: Sequence[np.ndarray],
                     candidates: Sequence[np.ndarray], statuses: list[str]) -> _Path | None:
        """Phase 1 on ``heads``: multiple shooting from each start, then single shooting from
        its first nodes and from rest; the lowest cost, or None (``statuses`` says why)."""
        loop, est, interval, f, p = self.loop, self.est, self.interval, self.f, self.p
        symbols = tuple(k.symbol for k in est)
        scale_x = _state_scale(f, self.key, heads, x0s, candidates[0], p)
        if self.state_scale is None:
            self.state_scale = scale_x
        problem = _build_problem(loop, f, est, heads, p, self.sigma, scale_x, interval,
                                 self.max_iterations)
        scale = np.array([k.scale for k in est])
        best = None
        final = all(len(h) == len(r) for h, r in zip(heads, self.records, strict=True))
        for i, th_start in enumerate(candidates):
            note(f"identify: start {i + 1} of {len(candidates)} on the first "
                 f"{len(heads[0]) * loop.period:g} s")
            nodes = [(_initial_nodes(f, r, x0, th_start, p, interval, self.key)
                      / scale_x[:, None]) for r, x0 in zip(heads, x0s, strict=True)]
            w0 = np.concatenate([th_start / scale] + [n.T.ravel() for n in nodes])
            sol = problem.solver(x0=w0, lbx=problem.lbx, ubx=problem.ubx, lbg=0, ubg=0)
            stats = problem.solver.stats()
            w = np.asarray(sol["x"]).ravel()
            defect = float(np.max(np.abs(np.asarray(sol["g"])), initial=0.0))
            statuses.append(f"{stats['return_status']} on the first "
                            f"{len(heads[0]) * loop.period:g} s, largest defect {defect:.2g}")
            if not np.all(np.isfinite(w)):
                continue
            # the keys where multiple shooting left them (inside their bounds), even with the
            # intervals not yet joined (a model that misses part of the arm joins them last)
            theta_ms = np.clip(w[:len(est)] * scale, [k.lower for k in est],
                               [k.upper for k in est])
            init, off = [], len(est)
            for m in problem.node_counts:
                init.append(w[off:off + loop.n_plant] * scale_x)
                off += m * loop.n_plant
            # the logs from their first nodes (when the intervals are nearly joined), and from
            # rest at their first angles (where a rig's log starts): both refined, the lower
            # cost kept (stick-slip makes local minima that a start in the initial state alone
            # decides)
            candidates_x0 = [list(x0s)] + ([init] if defect <= IDENTIFY_MAX_DEFECT else [])
            refined_any = False
            for x0_start in candidates_x0:
                refined = _refine(loop, symbols, est, heads, theta_ms, x0_start, p, self.sigma,
                                  self.state_scale, final=final)
                if refined is None:
                    continue
                refined_any = True
                if best is None or refined[0] < best.cost:
                    best = _Path(*refined, stats=stats, window=max(map(len, heads)))
            if not refined_any:
                statuses[-1] += "; the single-shooting refinement did not converge"
        return best

    def grow(self, path: _Path, n: int, window: int, target: int) -> _Path | str:
        """The single-shooting problem on the logs' first samples, the horizon ``n`` grown by
        ``_GROWTH`` each step up to ``target``, each step from the last one's keys and initial
        states; the last fit, or why it failed."""
        loop = self.loop
        symbols = tuple(k.symbol for k in self.est)
        evaluations, horizons = path.evaluations, list(path.horizons)
        while n < target:
            step = CHUNK * int(round(_GROWTH * n / CHUNK))  # whole chunks: no new lengths
            last, n = n, (step if step < target - window // 2 else target)
            heads = [r if len(r) <= n else r.window(0, n) for r in self.records]
            final = n >= max(len(r) for r in self.records)
            grown = _refine(loop, symbols, self.est, heads, path.theta, path.init, self.p,
                            self.sigma, self.state_scale, final=final)
            if grown is None:
                return (f"the single-shooting phase did not settle on the first "
                        f"{n * loop.period:g} s of the logs (from the estimate of the first "
                        f"{last * loop.period:g} s)")
            horizons.append(n)
            evaluations += grown[5]
            path = _Path(*grown, stats=path.stats, window=path.window,
                         horizons=tuple(horizons))
            path = replace(path, evaluations=evaluations)
        return path


def _cost(f: ca.Function, key: tuple, records: Sequence[RigLog], th: np.ndarray,
          init: Sequence[np.ndarray], p: np.ndarray, sigma: np.ndarray) -> float:
    """The weighted least-squares cost 1/2 sum r^2 of the logs by single shooting (no
    sensitivities)."""
    total = 0.0
    for rec, x0 in zip(records, init, strict=True):
        ys = run_chunked(f, key, x0, rec.u, th, p)[1]
        r = (ys - np.vstack([rec.theta, rec.gauge])) / sigma[:, None]
        total += 0.5 * float(np.sum(r * r))
    return total


def _state_scale(f: ca.Function, key: tuple, records: Sequence[RigLog],
                 init: Sequence[np.ndarray], th: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Each state's largest magnitude on the start model's path over the logs (the scale of
    the multiple-shooting nodes)."""
    peaks = [np.abs(np.asarray(accumulated(f, len(r), key)(x0, r.u[None, :], th, p)[0])).max(
        axis=1) for r, x0 in zip(records, init, strict=True)]
    return np.maximum(np.max(peaks, axis=0), 1e-6)


#: Factor by which the single-shooting phase grows its horizon.
_GROWTH = math.sqrt(2.0)
#: Relative cost change at which a fit short of the whole logs ends (1e-6 of a cost of 10^4 is
#: 0.01, a fifth of IDENTIFY_SETTLED), its trust-region steps solved by LSMR (SciPy's iterative
#: solver: no SVD of the sensitivities each iteration); only the fit of the whole logs is solved
#: to the end with exact steps (LSMR's steps end it a few cost units higher, measured).
_STEP_FTOL = 1e-6
#: Evaluations over which the refinement's cost must have settled when it runs out of them.
_SETTLE = 8


def _drive_of(params: ParameterSet, records: Sequence[RigLog],
              keys: Sequence[str]) -> ParameterSet:
    """The model's drive for the logs: the configured one for the commanded voltage; none (no
    limit, no lag) for the applied voltage, which is what came out of the drive."""
    kinds = {r.voltage_is for r in records}
    if kinds != {"applied"}:
        if len(kinds) > 1:
            raise ParameterError("--data: the logs mix the commanded and the applied voltage "
                                 "(log.voltage_is); fit logs of one kind together")
        return params
    drive = [k for k in keys if k.startswith("drive.")]
    if drive:
        raise ParameterError(f"{drive[0]}: cannot be estimated from the applied voltage "
                             "(log.voltage_is = \"applied\": the voltage after the drive); log "
                             "the commanded voltage to estimate the drive")
    return params.with_overrides({"drive": {"tau_e": 0.0, "u_max": math.inf}})


def _refine(loop: SampledLoop, symbols: tuple[str, ...], keys: Sequence[EstimatedKey],
            records: Sequence[RigLog], theta: np.ndarray, init: Sequence[np.ndarray],
            p: np.ndarray, sigma: np.ndarray, state_scale: np.ndarray, *, final: bool = True):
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
            memo[key] = residuals(loop, symbols, records, th, x0, p, sigma)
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
                            bounds=(lower, upper), method="trf", x_scale="jac",
                            ftol=1e-9 if final else _STEP_FTOL,
                            tr_solver="exact" if final else "lsmr",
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


