"""Lag margin: the largest first-order lag at the plant input that a loop takes with every criterion
of the check still holding.

The check breaks its loops at the plant input (L = -K P, :mod:`flexdesign.analysis.linearize`),
where a drive's electrical lag sits (``drive.tau_e``, :mod:`flexdesign.plant`).  The lag margin of
a loop is

    sup { tau >= 0 : for every tau' in [0, tau] the loop with 1 / (tau' s + 1) in series at the
          plant input is stable, has PM >= min_phase_margin_deg and |GM| >= min_gain_margin_db }

-- the criteria of :func:`~flexdesign.analysis.check.check_stability` -- on top of whatever drive the
model already has (the margin of a model with tau_e = 0.5 ms is the lag it takes beyond that).
0 when the criteria fail already without a lag; None when no lag up to :data:`MAX_LAG_S` breaks
them.  Where a delay margin is the extra dead time a loop takes before it goes unstable, the lag
margin is the extra drive lag before it breaks the design rules.

How the loops with a lag are built: a continuous loop gets the lag in series (one more state); a
sampled loop gets it as a state of the plant before the zero-order hold, and is discretised again
with :func:`~flexdesign.analysis.linearize.discretise` (the lag acts on the held voltage, as the
drive does).  Stability is that of the loop closed by negative unit feedback (the closed loop of
the check: one loop, broken at one point), the margins those of
:func:`~flexdesign.analysis.margins.eigen_margins` (crossovers by eigenvalue problems, as the
check finds them).

Search
------
1. A guess from the frequency response of the loop without the lag, L(j w) (a sampled loop:
   L(exp(j w h))), times 1 / (1 + j w tau).  A frequency w becomes a gain crossover at the lag
   tau_g(w) = sqrt(|L|^2 - 1) / w, where the phase margin is the distance of
   angle L - atan(sqrt(|L|^2 - 1)) from -180 deg; it becomes a phase crossover at
   tau_p(w) = tan(phi) / w, phi = (angle L + 180 deg) mod 360 in [0, 90 deg), where the loop gain is
   |L| cos(phi).  The smallest tau at which some frequency breaks a criterion this way is the lag
   margin of a continuous loop (to the grid's resolution; boundaries interpolated); for a sampled
   loop the lag before the hold is not exactly the factor, and the guess is only close.
2. Exact evaluations of the loop with the lag: from the guess, steps of a factor 1.25 down to a
   lag that passes and up to one that fails, then bisection until they are within ``rtol``.  The
   result is the largest lag found to pass.  Between 0 and the guess the loop is not evaluated
   exactly: the guess is the first failure the response predicts, so this relies on its being
   close (exact for continuous loops).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import replace

import control as ct
import numpy as np

from .errors import AnalysisInputError
from .linearize import LinearModel, discretise
from .margins import eigen_margins, frequency_response, loop_margins, margin_grid, stability

__all__ = ["MAX_LAG_S", "LAG_RTOL", "lag_margin", "lagged_loop", "lagged_plant", "loop_lag_margin",
           "lag_guess"]

#: Largest lag searched, s; a loop that passes with it has no lag margin (None).
MAX_LAG_S = 1.0
#: Relative resolution of the lag margin (the bracket [passes, fails] at the end of the search).
LAG_RTOL = 5e-3
_STEP = 1.25
_OFFSETS = np.logspace(-9, math.log10(0.05), 120)
_SMALLEST = 1e-9   # a loop that fails with max_lag * _SMALLEST takes no lag: margin 0


def lagged_loop(loop: ct.StateSpace, tau: float) -> ct.StateSpace:
    """A continuous SISO loop with the lag 1 / (tau s + 1) in series at its input."""
    if loop.isdtime(strict=True):
        raise AnalysisInputError("lagged_loop: a sampled loop takes the lag before its hold "
                                 "(lagged_plant, then discretise)")
    if tau == 0:
        return loop
    a, b, c, d = (np.asarray(m, dtype=float) for m in (loop.A, loop.B, loop.C, loop.D))
    n = a.shape[0]
    a2 = np.zeros((n + 1, n + 1))
    a2[:n, :n], a2[:n, n:], a2[n, n] = a, b, -1.0 / tau
    b2 = np.zeros((n + 1, 1))
    b2[n, 0] = 1.0 / tau
    c2 = np.hstack([c, d])
    return ct.ss(a2, b2, c2, np.zeros((1, 1)), states=[*loop.state_labels, "x_lag"],
                 inputs=list(loop.input_labels), outputs=list(loop.output_labels))


def lagged_plant(plant: ct.StateSpace, tau: float) -> ct.StateSpace:
    """The linear plant (inputs ``u``, ``tau_d``) with the lag 1 / (tau s + 1) on ``u``: one more
    state ``x_lag``, the voltage that reaches the plant."""
    if tau == 0:
        return plant
    a, b, c, d = (np.asarray(m, dtype=float) for m in (plant.A, plant.B, plant.C, plant.D))
    n = a.shape[0]
    iu = list(plant.input_labels).index("u")
    a2 = np.zeros((n + 1, n + 1))
    a2[:n, :n], a2[:n, n], a2[n, n] = a, b[:, iu], -1.0 / tau
    b2 = np.vstack([b, np.zeros((1, b.shape[1]))])
    b2[:n, iu] = 0.0
    b2[n, iu] = 1.0 / tau
    c2 = np.hstack([c, d[:, [iu]]])
    d2 = d.copy()
    d2[:, iu] = 0.0
    return ct.ss(a2, b2, c2, d2, states=[*plant.state_labels, "x_lag"],
                 inputs=list(plant.input_labels), outputs=list(plant.output_labels), name="plant")


def _holds(loop: ct.StateSpace, min_pm: float, min_gm: float) -> bool:
    """The check's criteria on a loop: closed (negative unit feedback) stable, PM and |GM|."""
    a, b, c, d = (np.asarray(m, dtype=float) for m in (loop.A, loop.B, loop.C, loop.D))
    dt = float(loop.dt) if loop.isdtime(strict=True) else 0.0
    poles = np.linalg.eigvals(a - b @ c / (1.0 + d[0, 0])) if a.size else np.zeros(0)
    if not stability(poles, dt=dt).stable:
        return False
    m = eigen_margins(a, b, c, float(d[0, 0]), dt=dt, closed_poles=poles)
    if m.phase_margin_deg is not None and m.phase_margin_deg < min_pm:
        return False
    return not (m.gain_margin_db is not None and abs(m.gain_margin_db) < min_gm)


def lag_guess(loop: ct.StateSpace, *, min_phase_margin_deg: float, min_gain_margin_db: float,
              crossovers: Sequence[float] | None = None) -> float | None:
    """The lag at which the loop's response times 1 / (1 + j w tau) first breaks a criterion
    (step 1 of the module docstring); None when no frequency does.

    The frequencies are the margin grid (:func:`~flexdesign.analysis.margins.margin_grid`) and, on
    both sides of every crossover of the loop (``crossovers``, rad/s: default those of
    :func:`~flexdesign.analysis.margins.loop_margins`), offsets from 1e-9 to 5 % of it: near a gain
    crossover the lag that moves it there grows with the square root of the offset.
    """
    grid = margin_grid(loop)
    if crossovers is None:
        m = loop_margins(loop, omega=grid)
        crossovers = [*m.gain_crossovers_rad_s, *m.phase_crossovers_rad_s]
    cross = np.asarray(crossovers, dtype=float).reshape(-1)
    offsets = np.concatenate([-_OFFSETS[::-1], [0.0], _OFFSETS])
    local = (cross[:, None] * (1.0 + offsets[None, :])).ravel()
    w = np.unique(np.concatenate([grid, local[(local >= grid[0]) & (local <= grid[-1])]]))
    resp = frequency_response(loop, w)
    mag, ang = np.abs(resp), np.degrees(np.angle(resp))
    found: list[float] = []

    def first(tau: np.ndarray, bad: np.ndarray, slack: np.ndarray) -> None:
        # grid points that break the criterion, and the boundaries of such stretches (linear in
        # the slack between two neighbours that are both on the branch)
        if bad.any():
            found.append(float(tau[bad].min()))
        edge = np.where(bad[1:] != bad[:-1])[0]
        edge = edge[np.isfinite(tau[edge]) & np.isfinite(tau[edge + 1])]
        if edge.size:
            frac = slack[edge] / (slack[edge] - slack[edge + 1])
            found.append(float((tau[edge] + frac * (tau[edge + 1] - tau[edge])).min()))

    with np.errstate(invalid="ignore", divide="ignore"):
        rise = np.sqrt(np.maximum(mag**2 - 1.0, 0.0))
        tau_g = np.where(mag > 1.0, rise / w, np.nan)
        pm = np.abs(np.remainder(ang - np.degrees(np.arctan(rise)), 360.0) - 180.0)
        first(tau_g, (mag > 1.0) & (pm < min_phase_margin_deg), pm - min_phase_margin_deg)
        phi = np.remainder(ang + 180.0, 360.0)
        on = phi < 90.0
        tau_p = np.where(on, np.tan(np.radians(phi)) / w, np.nan)
        gm = np.abs(20.0 * np.log10(mag * np.cos(np.radians(phi))))
        first(tau_p, on & (gm < min_gain_margin_db), gm - min_gain_margin_db)
    found = [t for t in found if math.isfinite(t) and t >= 0.0]
    return min(found) if found else None


def lag_margin(loop_at: Callable[[float], ct.StateSpace], *, min_phase_margin_deg: float,
               min_gain_margin_db: float, guess: float | None = None, rtol: float = LAG_RTOL,
               max_lag: float = MAX_LAG_S, passes: bool = False,
               crossovers: Sequence[float] | None = None) -> float | None:
    """Lag margin of the loop ``loop_at(tau)`` builds with the lag tau (module docstring, step 2).

    Parameters
    ----------
    loop_at : callable
        ``tau -> L`` (SISO ``control.StateSpace``, continuous or sampled), the loop with the lag.
    min_phase_margin_deg, min_gain_margin_db : float
        The criteria (those of the check).
    guess : float, optional
        Where to start (default :func:`lag_guess` of ``loop_at(0)``).
    rtol : float
        The result is a lag that passes, within ``rtol`` of one that fails.
    max_lag : float
        Largest lag searched, s.
    passes : bool
        The loop is known to pass without a lag (the check has just said so): not evaluated again.
    crossovers : sequence of float, optional
        The crossover frequencies of ``loop_at(0)``, rad/s, when known (for :func:`lag_guess`).

    Returns
    -------
    float or None
        The lag margin, s; 0 when the loop fails without a lag, None when it passes with
        ``max_lag``.
    """
    def holds(tau: float) -> bool:
        return _holds(loop_at(tau), min_phase_margin_deg, min_gain_margin_db)

    if not passes and not holds(0.0):
        return 0.0
    if guess is None:
        guess = lag_guess(loop_at(0.0), min_phase_margin_deg=min_phase_margin_deg,
                          min_gain_margin_db=min_gain_margin_db, crossovers=crossovers)
    t = min(max_lag, guess if guess is not None and guess > 0 else max_lag)
    lo, hi = 0.0, None
    if holds(t * (1 - rtol / 2)):
        lo = t * (1 - rtol / 2)
        t = min(max_lag, t * (1 + rtol / 2))
        while hi is None:
            if holds(t):
                if t >= max_lag:
                    return None
                lo, t = t, min(max_lag, t * _STEP)
            else:
                hi = t
    else:
        hi = t * (1 - rtol / 2)
        t = hi / _STEP
        while not holds(t):
            if t < _SMALLEST * max_lag:
                return 0.0
            hi, t = t, t / _STEP
        lo = t
    while hi - lo > rtol * hi:
        mid = 0.5 * (lo + hi)
        if holds(mid):
            lo = mid
        else:
            hi = mid
    return lo


def loop_lag_margin(model: LinearModel, loop: str, *, delay_samples: int = 1,
                    ideal_sensors: bool = False, min_phase_margin_deg: float = 30.0,
                    min_gain_margin_db: float = 6.0, passes: bool = False,
                    crossovers: Sequence[float] | None = None) -> float | None:
    """Lag margin of the check's ``"continuous"`` or ``"sampled"`` loop of a linear model (the
    sampled one with ``delay_samples`` of computation delay and the sensor model, or exact
    samples with ``ideal_sensors``), s; ``passes``: the loop is known to pass without a lag,
    ``crossovers``: its crossover frequencies, rad/s (:func:`lag_margin`)."""
    crit = dict(min_phase_margin_deg=min_phase_margin_deg, min_gain_margin_db=min_gain_margin_db,
                passes=passes, crossovers=crossovers)
    if loop == "continuous":
        if model.loop is None:
            raise AnalysisInputError("loop: a discrete-time law has no continuous loop")
        return lag_margin(lambda tau: lagged_loop(model.loop, tau), **crit)
    if loop == "sampled":
        def sampled(tau: float) -> ct.StateSpace:
            lagged = replace(model, plant=lagged_plant(model.plant, tau))
            return discretise(lagged, delay_samples=delay_samples, ideal=ideal_sensors,
                              closed_loop=False).loop

        return lag_margin(sampled, **crit)
    raise AnalysisInputError(f"loop: {loop!r} is not one of continuous, sampled")
