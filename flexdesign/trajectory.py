"""Desired joint trajectory (50)-(51): quintic moves of amplitude R with dwells, period 2 t_f.

Each half period starts with a move of duration t_m along the quintic Theta (50) and ends with a dwell
t_m <= t - a t_f < t_f.  Even half periods move from 0 to R, odd ones back from R to 0.

With ``trajectory.shaper`` the reference the law receives is shaped (:mod:`flexdesign.shaping`):
sum A_i theta_d(t - t_i) for angle, rate and acceleration alike, the arm at rest at 0 before
t = 0; a shaped move lasts t_m plus the shaper's duration (:func:`segments`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .errors import ParameterError
from .params import TrajectoryParams
from .shaping import Shaper, shaper

__all__ = ["reference_expressions", "shaped_reference_expressions", "reference",
           "trajectory_shaper", "Segments", "segments"]


def reference_expressions(t: ca.SX, *, t_m: ca.SX, t_f: ca.SX, R: ca.SX) -> tuple[ca.SX, ...]:
    """theta_d, its first and second derivatives at time ``t`` as CasADi expressions (50)-(51)."""
    half = ca.floor(t / t_f)
    tau = t - half * t_f
    direction = 1 - 2 * ca.fmod(half, 2)  # +1 on even half periods, -1 on odd
    base = R * (1 - direction) / 2        # 0 or R
    x = ca.fmin(tau / t_m, 1)
    moving = tau < t_m
    big_theta = x**3 * (10 - 15 * x + 6 * x**2)
    d1 = ca.if_else(moving, 30 * x**2 * (1 - x) ** 2 / t_m, 0)
    d2 = ca.if_else(moving, 60 * x * (1 - x) * (1 - 2 * x) / t_m**2, 0)
    return base + direction * R * big_theta, direction * R * d1, direction * R * d2


def shaped_reference_expressions(t: ca.SX, *, t_m: ca.SX, t_f: ca.SX, R: ca.SX,
                                 amplitudes: tuple = (), times: tuple = ()) -> tuple[ca.SX, ...]:
    """The reference shaped by impulses (amplitudes, times): sum A_i theta_d(max(t - t_i, 0)) and
    its derivatives.  No impulses: the reference itself (:func:`reference_expressions`)."""
    if not amplitudes:
        return reference_expressions(t, t_m=t_m, t_f=t_f, R=R)
    out = [0.0, 0.0, 0.0]
    for a, ti in zip(amplitudes, times, strict=True):
        delayed = ca.fmax(t - ti, 0.0)
        ref = reference_expressions(delayed, t_m=t_m, t_f=t_f, R=R)
        out = [o + a * r for o, r in zip(out, ref, strict=True)]
    return tuple(out)


def trajectory_shaper(traj: TrajectoryParams) -> Shaper:
    """The impulse sequence of the trajectory's shaper (one unit impulse for ``"none"``).

    Raises
    ------
    ParameterError
        A shaper whose design frequency or damping is not set (let
        :func:`flexdesign.analysis.shaping.resolve_shaper` design it from the loop, or set them).
    """
    if traj.shaper != "none" and (math.isnan(traj.shaper_frequency_hz)
                                  or math.isnan(traj.shaper_damping)):
        raise ParameterError("trajectory.shaper_frequency_hz, trajectory.shaper_damping: the "
                             f"{traj.shaper} shaper needs its design mode; set both, or let "
                             "flexdesign.analysis.shaping.resolve_shaper design it from the loop "
                             "(flexdesign run / compare do)")
    return shaper(traj.shaper, traj.shaper_frequency_hz, traj.shaper_damping)


def _reference_function() -> ca.Function:
    t, t_m, t_f, r = (ca.SX.sym(n) for n in ("t", "t_m", "t_f", "R"))
    out = reference_expressions(t, t_m=t_m, t_f=t_f, R=r)
    return ca.Function("reference", [t, t_m, t_f, r], list(out))


_REFERENCE = _reference_function()


def reference(traj: TrajectoryParams, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Evaluate theta_d [rad], its rate [rad/s] and acceleration [rad/s2] at times ``t`` [s]."""
    t = np.atleast_1d(np.asarray(t, dtype=float))
    f = _REFERENCE if t.size == 1 else _REFERENCE.map(t.size)  # a map costs ~0.1 ms to build
    out = f(t[None, :], traj.t_m, traj.t_f, traj.R)
    return tuple(np.asarray(o).ravel() for o in out)  # type: ignore[return-value]


@dataclass(frozen=True)
class Segments:
    """Move and dwell intervals inside [0, duration): lists of (start, end) in seconds."""

    moves: tuple[tuple[float, float], ...]
    dwells: tuple[tuple[float, float], ...]


def segments(traj: TrajectoryParams, duration: float) -> Segments:
    """Move intervals [a t_f, a t_f + t_m') and dwell intervals [a t_f + t_m', (a+1) t_f), with
    t_m' = t_m plus the duration of the shaper (t_m without one)."""
    move = traj.t_m + (trajectory_shaper(traj).duration_s if traj.shaper != "none" else 0.0)
    if not move < traj.t_f:
        raise ParameterError(f"trajectory.shaper: the shaped move lasts {move:.4g} s, which leaves "
                             f"no dwell before t_f = {traj.t_f:g} s (a lower shaper frequency "
                             "than the move allows)")
    moves, dwells = [], []
    a = 0
    while a * traj.t_f < duration:
        start = a * traj.t_f
        moves.append((start, min(start + move, duration)))
        if start + move < duration:
            dwells.append((start + move, min(start + traj.t_f, duration)))
        a += 1
    return Segments(tuple(moves), tuple(dwells))
