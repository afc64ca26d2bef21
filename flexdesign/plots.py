"""Plots of simulation results (matplotlib, Agg backend): the paper's Figure 3 and a comparison.

Computing and plotting are separate: these functions take results and return figures;
:func:`save_figure` writes a figure whole (temporary name, then rename).
"""

from __future__ import annotations

import io
from collections.abc import Mapping
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from .files import write_atomic  # noqa: E402
from .metrics import TIP_SETTLING_BAND_M, tip_angle  # noqa: E402
from .params import ParameterSet, TrajectoryParams  # noqa: E402
from .simulate import SimulationResult  # noqa: E402
from .trajectory import segments  # noqa: E402

__all__ = ["figure3_plot", "run_plot", "comparison_plot", "shaper_sensitivity_plot", "save_figure"]

_LABELS = {"adaptive": "adaptive (filtered, friction comp.)",
           "no_friction_compensation": "no friction compensation",
           "unfiltered": "adaptive, unfiltered"}


def _shade_dwells(axes, traj: TrajectoryParams, duration: float) -> None:
    """Shade the dwell intervals (desired trajectory at rest) on every axis."""
    for ax in axes:
        for a, b in segments(traj, duration).dwells:
            ax.axvspan(a, b, color="0.92", lw=0, zorder=0)


def _voltage_and_curvature(ax_u, ax_w, run: SimulationResult) -> None:
    """Panels (c) and (d) of Figure 3: the control signal and the root curvature."""
    ax_u.plot(run.t, run["u"], lw=0.6)
    ax_u.set_ylabel("u [V]")
    ax_u.set_title("(c) control signal")
    ax_w.plot(run.t, run["w0pp"], lw=0.6)
    ax_w.set_ylabel(r"$w''(0)$ [1/m]")
    ax_w.set_title("(d) bending curvature at the root")


def figure3_plot(run: SimulationResult, params: ParameterSet) -> Figure:
    """The six panels of the paper's Figure 3 for one run."""
    fig, axes = plt.subplots(3, 2, figsize=(12, 10), sharex=True, layout="constrained")
    t = run.t
    a = axes.ravel()
    a[0].plot(t, run["theta_d"], "k--", lw=1, label=r"$\theta_d$")
    a[0].plot(t, run["theta"], lw=1, label=r"$\theta$")
    a[0].set_ylabel("angle [rad]")
    a[0].legend(loc="upper right")
    a[0].set_title("(a) trajectory tracking")
    a[1].plot(t, run["e"], lw=1)
    a[1].set_ylabel("e [rad]")
    a[1].set_title("(b) tracking error")
    _voltage_and_curvature(a[2], a[3], run)
    for name, style in (("F_C", "-"), ("F_SC", "--"), ("F_V", ":")):
        a[4].plot(t, run[f"{name}_hat"], style, lw=1.2, label=rf"$\hat F_{{{name[2:]}}}$")
        a[4].axhline(getattr(params.plant, name), color="gray", ls=style, lw=0.6)
    a[4].set_ylabel(r"estimate [V], [V$\cdot$s/rad]")
    a[4].legend(loc="lower right")
    a[4].set_title("(e) friction estimates (gray: true)")
    a[5].plot(t, run["J_h_hat"], lw=1.2, label=r"$\hat J_h$ [V$\cdot$s$^2$/rad]")
    a[5].plot(t, run["EI_hat"], "--", lw=1.2, label=r"$\hat{EI}$ [V$\cdot$m]")
    a[5].axhline(params.plant.J_h, color="gray", lw=0.6)
    a[5].axhline(params.plant.EI, color="gray", ls="--", lw=0.6)
    a[5].set_ylabel("estimate")
    a[5].legend(loc="lower right")
    a[5].set_title("(f) dynamic-parameter estimates (gray: true)")
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    for ax in a:
        ax.grid(alpha=0.3)
    _shade_dwells(a, params.trajectory, float(t[-1]))
    fig.suptitle(f"{_LABELS.get(run.controller, run.controller)} - {run.mode} simulation "
                 "(shaded: dwells)")
    return fig


#: Line styles of the runs of :func:`comparison_plot`, in order: each later line is narrower,
#: dashed and drawn above the earlier ones, so that runs that coincide over long stretches (the
#: adaptive controller with and without its filter track alike) all stay visible.
_STYLES = ({"lw": 2.6, "ls": "-"}, {"lw": 1.5, "ls": (0, (5, 2))}, {"lw": 1.2, "ls": (0, (2, 1.5))},
           {"lw": 0.7, "ls": "-."})
def run_plot(run: SimulationResult, params: ParameterSet) -> Figure:
    """One law's run, in the layout of Figure 3: tracking (hub and tip), errors, voltage, root
    curvature, tip deflection (with the settling band) and the law's own signals."""
    fig, axes = plt.subplots(3, 2, figsize=(12, 10), sharex=True, layout="constrained")
    t, a = run.t, axes.ravel()
    tip = tip_angle(run, params)
    a[0].plot(t, run["theta_d"], "k--", lw=1, label=r"$\theta_d$")
    a[0].plot(t, run["theta"], lw=1, label=r"hub $\theta$")
    a[0].plot(t, tip, lw=0.8, alpha=0.8, label=r"tip $\theta + w(l)/l$")
    a[0].set_ylabel("angle [rad]")
    a[0].legend(loc="upper right")
    a[0].set_title("(a) trajectory tracking")
    a[1].plot(t, run["e"], lw=1, label="hub e (measured)")
    a[1].plot(t, tip - run["theta_d"], lw=0.8, alpha=0.8, label="tip")
    a[1].set_ylabel("error [rad]")
    a[1].legend(loc="upper right")
    a[1].set_title("(b) tracking error")
    _voltage_and_curvature(a[2], a[3], run)
    a[4].plot(t, 1e3 * run["w_tip"], lw=0.6)
    for sign in (1, -1):
        a[4].axhline(sign * 1e3 * TIP_SETTLING_BAND_M, color="gray", ls=":", lw=0.8)
    a[4].set_ylabel("w(l) [mm]")
    a[4].set_title("(e) tip deflection (dotted: settling band)")
    common = {"theta", "theta_dot", "theta_d", "e", "u", "w0pp", "w_tip", "friction", "theta_m",
              "w0pp_m"}
    own = [n for n in run.signals if n not in common and not np.all(np.isnan(run[n]))]
    for name in own:
        a[5].plot(t, run[name], lw=0.8, label=f"{name} [{run.units.get(name, '')}]")
    if own:
        a[5].legend(loc="upper right", fontsize="small")
    else:
        a[5].text(0.5, 0.5, "the law has no internal signals", ha="center", va="center",
                  transform=a[5].transAxes)
    a[5].set_title("(f) the law's signals")
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    for ax in a:
        ax.grid(alpha=0.3)
    _shade_dwells(a, params.trajectory, float(t[-1]))
    fig.suptitle(f"{_LABELS.get(run.controller, run.controller)} - {run.mode} simulation "
                 "(shaded: dwells)")
    return fig


def comparison_plot(runs: Mapping[str, SimulationResult], params: ParameterSet) -> Figure:
    """Tracking error and control signal of several controllers (dwells shaded; every line
    visible where the runs coincide: see ``_STYLES``)."""
    fig, (ax_e, ax_u) = plt.subplots(2, 1, figsize=(12, 8), sharex=True, layout="constrained")
    for k, (name, run) in enumerate(runs.items()):
        style = _STYLES[k % len(_STYLES)]
        label = _LABELS.get(name, name)
        ax_e.plot(run.t, run["e"], color=f"C{k}", zorder=2 + k, label=label, **style)
        ax_u.plot(run.t, run["u"], color=f"C{k}", zorder=2 + k, alpha=0.85, label=label,
                  lw=style["lw"] / 2, ls="-")
    ax_e.set_ylabel("tracking error e [rad]")
    ax_u.set_ylabel("control signal u [V]")
    ax_u.set_xlabel("t [s]")
    ax_e.legend(loc="upper right")
    for ax in (ax_e, ax_u):
        ax.grid(alpha=0.3)
    last = next(iter(runs.values())).t[-1] if runs else 0.0
    _shade_dwells((ax_e, ax_u), params.trajectory, float(last))
    fig.suptitle("controllers compared on the same plant, trajectory and sensor noise "
                 "(shaded: dwells)")
    return fig


def shaper_sensitivity_plot(data: dict, *, ax=None):
    """Residual vibration against the frequency error of each shaper
    (:func:`flexdesign.shaping.sensitivity`; returns the axes)."""
    if ax is None:
        _, ax = plt.subplots(figsize=(7, 4.5), layout="constrained")
    styles = {"zv": "-", "zvd": "--", "ei": "-."}
    for kind, values in data["residual"].items():
        ax.plot(100 * (data["ratios"] - 1), 100 * values, styles.get(kind, "-"), lw=1.5,
                label=kind.upper())
    ax.axhline(5, color="gray", ls=":", lw=0.8)
    ax.set_xlabel("frequency error of the mode [%]")
    ax.set_ylabel("residual vibration [% of unshaped]")
    ax.set_title(f"shaper sensitivity (damping {data['damping']:g})")
    ax.grid(alpha=0.3)
    ax.legend()
    return ax


def save_figure(fig: Figure, path: Path, *, dpi: int = 110) -> Path:
    """Save ``fig`` as PNG whole (render to memory, then atomic write) and close it."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    plt.close(fig)
    write_atomic(Path(path), buf.getvalue())
    return Path(path)
