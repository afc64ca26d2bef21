"""Desired joint trajectory (50)-(51): quintic moves of amplitude R with dwells, period 2 t_f.

Each half period starts with a move of duration t_m along the quintic Theta (50) and ends with a dwell
t_m <= t - a t_f < t_f.  Even half periods move from 0 to R, odd ones back from R to 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from .params import TrajectoryParams

__all__ = ["reference_expressions", "reference", "Segments", "segments"]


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


def _reference_function() -> ca.Function:
    t, t_m, t_f, r = (ca.SX.sym(n) for n in ("t", "t_m", "t_f", "R"))
    out = reference_expressions(t, t_m=t_m, t_f=t_f, R=r)
    return ca.Function("reference", [t, t_m, t_f, r], list(out))


_REFERENCE = _reference_function()


def reference(traj: TrajectoryParams, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Evaluate theta_d [rad], its rate [rad/s] and acceleration [rad/s2] at times ``t`` [s]."""
    t = np.atleast_1d(np.asarray(t, dtype=float))
    f = _REFERENCE.map(t.size)
    out = f(t[None, :], traj.t_m, traj.t_f, traj.R)
    return tuple(np.asarray(o).ravel() for o in out)  # type: ignore[return-value]


@dataclass(frozen=True)
class Segments:
    """Move and dwell intervals inside [0, duration): lists of (start, end) in seconds."""

    moves: tuple[tuple[float, float], ...]
    dwells: tuple[tuple[float, float], ...]


def segments(traj: TrajectoryParams, duration: float) -> Segments:
    """Move intervals [a t_f, a t_f + t_m) and dwell intervals [a t_f + t_m, (a+1) t_f)."""
    moves, dwells = [], []
    a = 0
    while a * traj.t_f < duration:
        start = a * traj.t_f
        moves.append((start, min(start + traj.t_m, duration)))
        if start + traj.t_m < duration:
            dwells.append((start + traj.t_m, min(start + traj.t_f, duration)))
        a += 1
    return Segments(tuple(moves), tuple(dwells))
