"""Spillover: stability of the loop as more flexible modes are modelled, controller unchanged.

The paper (Remark 5) argues that the collocated controller - actuator, encoder and strain gauge all at
the hub - is robust to spillover.  Here the same controller (same gains, same structure; it does not
depend on N) closes the loop around plant models with N = 1 .. ``max_modes`` assumed modes, linearised
at one operating point, in continuous time and as the sampled-data loop (ZOH, sensors, computation
delay).  Each row reports the verdict and the least-damped pole.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from flexdesign.defaults import DELAY_SAMPLES, MAX_CHECK_MODES
from flexdesign.params import ParameterSet
from flexdesign.schema import CHECK_CRITERIA, check

from .errors import AnalysisInputError
from .linearize import discretise, linearise
from .margins import closed_loop_poles, stability

__all__ = ["SpilloverRow", "spillover", "spillover_plot"]


@dataclass(frozen=True)
class SpilloverRow:
    """Result for one number of modes.

    Attributes
    ----------
    modes : int
        Number of assumed modes N.
    highest_mode_hz : float
        Clamped-hub frequency of mode N, Hz.
    stable : bool or None
        Continuous-time closed loop asymptotically stable (None, and the other continuous
        figures NaN/None, for a discrete-time law).
    max_real_part : float
        Largest real part of the continuous closed-loop poles, 1/s.
    least_damped_pole : complex or None
        Oscillatory continuous pole with the smallest damping ratio.
    least_damping : float or None
        Its damping ratio.
    sampled_stable : bool
        Sampled loop (with ``delay_samples`` of computation delay) stable.
    sampled_max_abs_z : float
        Spectral radius of the sampled closed loop.
    sampled_least_damped_pole : complex or None
        Least-damped oscillatory pole of the sampled loop, as ln(z)/h.
    sampled_least_damping : float or None
        Its damping ratio.
    delay_samples : int
        Computation delay of the sampled loop.
    """

    modes: int
    highest_mode_hz: float
    stable: bool | None
    max_real_part: float
    least_damped_pole: complex | None
    least_damping: float | None
    sampled_stable: bool
    sampled_max_abs_z: float
    sampled_least_damped_pole: complex | None
    sampled_least_damping: float | None
    delay_samples: int


def spillover(params: ParameterSet, *, max_modes: int = MAX_CHECK_MODES, point: str = "dwell",
              delay_samples: int = DELAY_SAMPLES,
              controller: str | None = None) -> tuple[SpilloverRow, ...]:
    """Closed-loop stability and least-damped pole for N = 1 .. ``max_modes`` (module docstring)."""
    check("max_modes", CHECK_CRITERIA["max_modes"], max_modes, error=AnalysisInputError)
    rows = []
    for n in range(1, max_modes + 1):
        model = linearise(params, point=point, modes=n, controller=controller)
        sm = discretise(model, delay_samples=delay_samples)
        samp = stability(closed_loop_poles(sm.closed_loop), dt=sm.period)
        if model.closed_loop is None:  # a discrete-time law: no continuous-time loop
            cont = None
        else:
            cont = stability(closed_loop_poles(model.closed_loop))
        rows.append(SpilloverRow(modes=n, highest_mode_hz=float(model.modal_frequencies_hz[-1]),
                                 stable=None if cont is None else cont.stable,
                                 max_real_part=math.nan if cont is None else cont.max_real_part,
                                 least_damped_pole=None if cont is None else cont.least_damped,
                                 least_damping=None if cont is None else cont.least_damping,
                                 sampled_stable=samp.stable, sampled_max_abs_z=float(samp.max_abs_z),
                                 sampled_least_damped_pole=samp.least_damped,
                                 sampled_least_damping=samp.least_damping,
                                 delay_samples=delay_samples))
    return tuple(rows)


def spillover_plot(rows: tuple[SpilloverRow, ...], *, axes=None):
    """Least damping ratio (continuous and sampled) and spectral radius against N. Returns the axes."""
    import matplotlib.pyplot as plt

    if axes is None:
        _, axes = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    n = [r.modes for r in rows]
    nan = math.nan
    axes[0].plot(n, [r.least_damping if r.least_damping is not None else nan for r in rows], "o-",
                 label="continuous")
    axes[0].plot(n, [r.sampled_least_damping if r.sampled_least_damping is not None else nan
                     for r in rows], "s--",
                 label=f"sampled, {rows[0].delay_samples if rows else 0}-sample delay")
    axes[0].axhline(0, color="k", lw=0.6)
    axes[0].set_ylabel("least damping ratio")
    axes[0].legend(fontsize=8)
    axes[0].set_title("Spillover: same controller, N assumed modes")
    axes[1].plot(n, [r.sampled_max_abs_z for r in rows], "s--")
    axes[1].axhline(1, color="r", lw=0.8)
    axes[1].set_ylabel("max |z| (sampled loop)")
    axes[1].set_xlabel("number of modes N")
    axes[1].set_xticks(n)
    return axes
