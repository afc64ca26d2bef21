"""Are the check's operating points where the law operates?  Their consistency, point by point.

The stability check (:mod:`flexdesign.analysis.check`) linearises the loop at the points of
:data:`flexdesign.analysis.linearize.POINTS`; its margins say something about the loop only if the
law is sane *there*.  A law whose voltage at the dwell is 1e9 V, or whose Jacobian at the dwell is
NaN, would otherwise pass with margins of a loop that does not exist.  :func:`point_problems`
returns one readable problem per inconsistency of a linearised point:

- the law's voltage at the point is a finite number within the drive's limit ``drive.u_max``, or,
  without a limit, within the plausibility bound :data:`flexdesign.defaults.POINT_VOLTAGE_BOUND_V`;
- the law's states at the point (its :meth:`~flexdesign.controllers.Law.operating_state`) and their
  rates are finite;
- the law's Jacobians at the point (the linear controller) are finite: a term whose slope is
  infinite there (``sqrt(fabs(s))`` at s = 0) has no linearisation, and the check says so instead
  of analysing NaN;
- the dwell is an equilibrium of the closed loop, as the check claims (hub at rest on a constant
  reference): the law's voltage equals the voltage that holds the hub (zero on the sliding
  branch) and its states do not move, each within
  :data:`flexdesign.defaults.POINT_EQUILIBRIUM_TOLERANCE`.  The peak velocity is a frozen-time
  point, claimed as an equilibrium of the plant only (the voltage that holds the hub on the
  reference): a law without a full feed-forward lags there, so it is not required of the law.

What this cannot see (:data:`NOT_SEEN`): a fault that appears only along the trajectory, away
from these points (a NaN after 10 s, a voltage that grows during a move, a state that drifts
between the points): ``flexdesign run`` simulates the whole move and refuses a diverging run.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

from flexdesign import defaults

from .linearize import LinearModel

__all__ = ["NOT_SEEN", "point_problems", "jacobian_problems", "point_lines"]

#: What the consistency of the operating points cannot see (the check prints it).
NOT_SEEN = ("not seen by this check: a fault that appears only along the trajectory, away from "
            "its operating points (a NaN or a voltage out of bounds during a move, a state that "
            "drifts): `flexdesign run` simulates the whole move")


def _bound(model: LinearModel) -> tuple[float, str]:
    """The voltage bound at a point and how the problems name it."""
    u_max = model.params.drive.u_max
    if math.isfinite(u_max):
        return u_max, f"the drive's limit drive.u_max = {u_max:g} V"
    return defaults.POINT_VOLTAGE_BOUND_V, (f"the plausibility bound {defaults.POINT_VOLTAGE_BOUND_V:g} V "
                                            "(the drive has no limit)")


def jacobian_problems(model: LinearModel) -> tuple[str, ...]:
    """The point's linear controller has a non-finite entry (nothing can be analysed then)."""
    c = model.controller
    where = f"{model.point.name} (t = {model.point.time:g} s)"
    for matrix, rows, cols in ((c.D, c.output_labels, c.input_labels),
                               (c.C, c.output_labels, c.state_labels),
                               (c.B, [f"next {n}" for n in c.state_labels], c.input_labels),
                               (c.A, [f"next {n}" for n in c.state_labels], c.state_labels)):
        bad = np.argwhere(~np.isfinite(np.asarray(matrix, dtype=float)))
        if bad.size:
            i, j = bad[0]
            return (f"{where}: the law's Jacobian is not finite there (d {rows[i]}/d {cols[j]} = "
                    f"{np.asarray(matrix)[i, j]}): a term with an infinite slope at the point, "
                    "such as |s|^(1/2) at s = 0, has no linearisation; smooth it (e.g. "
                    "s / (s^2 + eps^2)^(1/4) for |s|^(1/2) sgn(s))",)
    return ()


def point_problems(models: Iterable[LinearModel]) -> tuple[str, ...]:
    """One readable problem per inconsistency of the linearised points (module docstring).

    Parameters
    ----------
    models : iterable of LinearModel
        The check's linearisations, one per operating point.
    """
    problems: list[str] = []
    for model in models:
        op = model.point
        where = f"{op.name} (t = {op.time:g} s)"
        bound, what = _bound(model)
        u = op.controller_voltage
        if not math.isfinite(u):
            problems.append(f"{where}: the law's voltage is {u} V (not a finite number)")
        elif abs(u) > bound:
            problems.append(f"{where}: the law's voltage is {u:.6g} V, beyond {what}")
        for name, x, rate in zip(op.controller_states, op.controller_state, op.controller_rate,
                                 strict=True):
            if not math.isfinite(x):
                problems.append(f"{where}: the law's state {name} is {x} (not a finite number)")
            elif not math.isfinite(rate):
                problems.append(f"{where}: the rate of the law's state {name} is {rate} (not a "
                                "finite number)")
        problems += jacobian_problems(model)
        if op.name == "dwell" and not problems:
            problems += _equilibrium(model)
    return tuple(problems)


def _equilibrium(model: LinearModel) -> list[str]:
    """The dwell as an equilibrium of the loop: the law holds the hub and its states rest."""
    op, tol = model.point, defaults.POINT_EQUILIBRIUM_TOLERANCE
    where = f"{op.name} (t = {op.time:g} s)"
    out = []
    if abs(op.controller_voltage - op.voltage) > tol * max(1.0, abs(op.voltage)):
        out.append(f"{where}: not an equilibrium of the loop: the law's voltage is "
                   f"{op.controller_voltage:.6g} V where {op.voltage:.6g} V holds the hub at rest "
                   "on the reference (a bias or a feed-forward that does not vanish at rest)")
    h = 1.0 if model.controller.dt else model.params.sensors.period  # a change over one sample
    for name, x, rate in zip(op.controller_states, op.controller_state, op.controller_rate,
                             strict=True):
        if abs(rate) * h > tol * max(1.0, abs(x)):
            what = "changes by" if model.controller.dt else "moves at"
            out.append(f"{where}: not an equilibrium of the loop: the law's state {name} = "
                       f"{x:.6g} {what} {rate:.6g}{'' if model.controller.dt else ' per s'} "
                       "with the hub at rest on the reference (its operating_state is not a "
                       "rest of its equations)")
    return out


def point_lines(models: Iterable[LinearModel]) -> list[str]:
    """What the check's summary says of its points: the law's voltage at each, and what the
    check cannot see (:data:`NOT_SEEN`)."""
    parts = []
    for model in models:
        op = model.point
        parts.append(f"{op.name} (t = {op.time:g} s) u = {op.controller_voltage + 0.0:.4g} V "
                     f"(holding {op.voltage:.4g} V)")
    return ["operating points: " + "; ".join(parts), NOT_SEEN]
