"""The figures of one run, declared once: :data:`METRICS`, the table every output reads.

Each figure is a :class:`Metric`: its name, unit and description, how it is computed from a run
(:class:`~flexdesign.simulate.SimulationResult` and its :class:`RunContext`), how its detailed
value (one per move or dwell) reduces to one number, and where it is reported.  From that table
come ``metrics.json`` and the run/reproduce summary (:func:`controller_metrics`, the
experiment), the batch engine's simulation columns and their units (:func:`table_metrics`,
:func:`table_values`), the names a tune spec's objective and limits may use
(:func:`tunable_names`), the robustness study's quantiles and the comparison's columns.  Adding
a figure is one entry in :data:`METRICS`.

A law's estimates are not typed here: the final value of each estimate a built-in law reports
(:attr:`flexdesign.controllers.Law.reported_estimates`,
:data:`~flexdesign.controllers.BUILT_IN_ESTIMATES`) is a column ``<name>_hat_final``
(:func:`estimate_metrics`) and, in ``metrics.json``, an entry of ``final_estimates``.
:func:`truncation_metrics` sets the figures beside those of the same runs with two more assumed
modes.

Tip metrics (per move and per dwell of the trajectory; l the link length, w(l) the tip
deflection):

- ``tip_error_max_rad``: the largest |theta + w(l)/l - theta_d| over each move and each dwell
  (:func:`tip_angle`);
- ``tip_deflection_max_m``: the peak |w(l)| over each move;
- ``tip_residual_vibration_m``: the peak |w(l)| from :data:`TIP_RESIDUAL_DELAY_S` after a move
  ends to the end of its dwell;
- ``tip_settling_time_s``: the time after a move ends until |w(l)| stays within
  :data:`TIP_SETTLING_BAND_M` for the rest of the dwell (None: not settled within the dwell).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from .controllers import BUILT_IN_ESTIMATES
from .params import ParameterSet
from .plant import link_calibration
from .simulate import SimulationResult
from .trajectory import segments

__all__ = [
    "HF_CUTOFF_HZ",
    "METRICS",
    "TIP_RESIDUAL_DELAY_S",
    "TIP_SETTLING_BAND_M",
    "TRUNCATION_FIGURES",
    "Metric",
    "RunContext",
    "controller_metrics",
    "estimate_metrics",
    "final_estimates",
    "high_frequency_rms",
    "run_context",
    "table_metrics",
    "table_values",
    "tip_angle",
    "tip_metrics",
    "truncation_metrics",
    "tunable_names",
    "worst_values",
]

#: Residual vibration is measured from this long after a move ends, s (the issue's definition:
#: the first swing after the stop belongs to the move).
TIP_RESIDUAL_DELAY_S = 0.2
#: A tip has settled when |w(l)| stays within this band, m.
TIP_SETTLING_BAND_M = 1e-3
#: The voltage above this frequency is the high-frequency part (``control_hf_rms_V``), Hz.
HF_CUTOFF_HZ = 50.0


def high_frequency_rms(signal: np.ndarray, *, sample_rate: float, cutoff_hz: float) -> float:
    """RMS of the part of ``signal`` above ``cutoff_hz`` (ideal high-pass via the FFT, Parseval).

    mean(x_hp^2) = sum over the kept bins of |X_k|^2 / n^2, the one-sided bins counted twice
    except the DC and (n even) Nyquist bins, so no inverse transform is needed.
    """
    x = np.asarray(signal, dtype=float)
    spec = np.fft.rfft(x)
    freqs = np.fft.rfftfreq(x.size, d=1.0 / sample_rate)
    power = np.abs(spec) ** 2
    power[1:(x.size + 1) // 2] *= 2.0  # bins with a negative-frequency twin
    return float(np.sqrt(power[freqs > cutoff_hz].sum()) / x.size)


def _interval_slices(t: np.ndarray, intervals) -> list[slice]:
    """Index ranges of the samples with a <= t < b (``t`` sorted), non-empty ones only."""
    bounds = np.searchsorted(t, np.asarray(intervals, dtype=float).reshape(-1, 2), side="left")
    return [slice(int(i), int(j)) for i, j in bounds if j > i]


def _intervals_max(t: np.ndarray, v: np.ndarray, intervals) -> list[float]:
    return [float(np.max(np.abs(v[sl]))) for sl in _interval_slices(t, intervals)]


def _settling_time(t: np.ndarray, w: np.ndarray, band: float) -> float | None:
    """Time from t[0] until |w| stays within ``band`` to the end (None: it never does)."""
    outside = np.flatnonzero(np.abs(w) > band)
    if outside.size == 0:
        return 0.0
    last = int(outside[-1])
    if last == w.size - 1:
        return None
    return float(t[last + 1] - t[0])


def tip_angle(run: SimulationResult, params: ParameterSet) -> np.ndarray:
    """The tip's angle seen from the hub, theta + w(l)/l, rad, of one run."""
    return run["theta"] + run["w_tip"] / link_calibration(params).length


# -- the table -----------------------------------------------------------------------------------

@dataclass(frozen=True)
class RunContext:
    """What a metric reads beside the run's signals.

    Attributes
    ----------
    params : ParameterSet
        The run's parameter set.
    moves, dwells : tuple of (float, float)
        The trajectory's move and dwell intervals [a, b) over the run, s
        (:func:`flexdesign.trajectory.segments`).
    """

    params: ParameterSet
    moves: tuple[tuple[float, float], ...]
    dwells: tuple[tuple[float, float], ...]


def run_context(run: SimulationResult, params: ParameterSet) -> RunContext:
    """The :class:`RunContext` of ``run`` (the segments up to one sample after its last)."""
    seg = segments(params.trajectory, float(run.t[-1]) + params.sensors.period)
    return RunContext(params=params, moves=tuple(seg.moves), dwells=tuple(seg.dwells))


def _flat(value: Any) -> list:
    """A detailed value as one list: a number as [it], a mapping's lists joined in order."""
    if isinstance(value, dict):
        return [v for part in value.values() for v in _flat(part)]
    if isinstance(value, list | tuple):
        return list(value)
    return [value]


def _worst(value: Any) -> float | None:
    """The largest known value (None: none is known)."""
    known = [v for v in _flat(value) if v is not None]
    return max(known) if known else None


@dataclass(frozen=True)
class Metric:
    """One figure of a run.

    Attributes
    ----------
    name : str
        Its key in ``metrics.json``, its column in the batch table, its name in a tune spec.
    unit : str
        Unit of the value (``"1"`` for a pure number).
    description : str
        What it is, in a line (the batch columns' documentation).
    compute : callable
        ``compute(run, context) -> value``: a number, a list with one value per move or dwell
        (None where it is undefined), or a mapping of such lists; what ``metrics.json`` holds.
    group : str
        What it is about (``tracking``, ``voltage``, ``shape``, ``tip``): the comparison orders
        its columns by group; ``metrics.json`` puts the final estimates after the tracking.
    label : str, optional
        Its column in the run/reproduce summary (None: not in the summary).
    compare_label : str, optional
        Its column in ``compare.md`` (None: not compared).
    worst : callable
        ``worst(value) -> float | None``: the one number of a detailed value (default: the
        largest known value; None: none).
    column : callable, optional
        ``column(value, context) -> float``: the batch table's value (default: ``worst``, NaN for
        None).
    unknown : str
        What a table shows when ``worst`` is None.
    reported : bool
        In ``metrics.json`` and the summary.
    tabled : bool
        A column of the batch table (and so a robustness quantile).
    tunable : bool
        Usable in a tune spec's objective and limits (a tabled metric only).
    """

    name: str
    unit: str
    description: str
    compute: Callable[[SimulationResult, RunContext], Any]
    group: str
    label: str | None = None
    compare_label: str | None = None
    worst: Callable[[Any], float | None] = _worst
    column: Callable[[Any, RunContext], float] | None = None
    unknown: str = "-"
    reported: bool = True
    tabled: bool = True
    tunable: bool = True

    def column_value(self, value: Any, context: RunContext) -> float:
        """The batch table's value of a computed ``value``."""
        if self.column is not None:
            return self.column(value, context)
        worst = self.worst(value)
        return math.nan if worst is None else float(worst)


def _dwell_error_max(run: SimulationResult, ctx: RunContext) -> list[float]:
    return _intervals_max(run.t, run["e"], ctx.dwells)


def _dwell_error_final(run: SimulationResult, ctx: RunContext) -> list[float]:
    e = run["e"]
    return [float(abs(e[sl.stop - 1])) for sl in _interval_slices(run.t, ctx.dwells)]


def _move_error_max(run: SimulationResult, ctx: RunContext) -> list[float]:
    return _intervals_max(run.t, run["e"], ctx.moves)


def _u_peak(run: SimulationResult, ctx: RunContext) -> float:
    return float(np.max(np.abs(run["u"])))


def _control_rms(run: SimulationResult, ctx: RunContext) -> float:
    return float(np.sqrt(np.mean(run["u"] ** 2)))


def _control_hf_rms(run: SimulationResult, ctx: RunContext) -> float:
    return high_frequency_rms(run["u"], sample_rate=ctx.params.sensors.sample_rate,
                              cutoff_hz=HF_CUTOFF_HZ)


def _u_squared_integral(run: SimulationResult, ctx: RunContext) -> float:
    return float(np.sum(run["u"] ** 2) * ctx.params.sensors.period)


def _curvature_dwell_max(run: SimulationResult, ctx: RunContext) -> float | None:
    return max(_intervals_max(run.t, run["w0pp"], ctx.dwells), default=None)


def _tip_error_max(run: SimulationResult, ctx: RunContext) -> dict[str, list[float]]:
    tip_error = tip_angle(run, ctx.params) - run["theta_d"]
    return {"moves": _intervals_max(run.t, tip_error, ctx.moves),
            "dwells": _intervals_max(run.t, tip_error, ctx.dwells)}


def _tip_deflection_max(run: SimulationResult, ctx: RunContext) -> list[float]:
    return _intervals_max(run.t, run["w_tip"], ctx.moves)


def _tip_residual(run: SimulationResult, ctx: RunContext) -> list[float | None]:
    t, w = run.t, run["w_tip"]
    out = []
    for a, b in ctx.dwells:
        after = _interval_slices(t, [(a + TIP_RESIDUAL_DELAY_S, b)])
        out.append(float(np.max(np.abs(w[after[0]]))) if after else None)
    return out


def _tip_settling(run: SimulationResult, ctx: RunContext) -> list[float | None]:
    t, w = run.t, run["w_tip"]
    out = []
    for a, b in ctx.dwells:
        dwell = _interval_slices(t, [(a, b)])
        out.append(_settling_time(t[dwell[0]], w[dwell[0]], TIP_SETTLING_BAND_M)
                   if dwell else None)
    return out


def _settled_worst(value: list[float | None]) -> float | None:
    """The longest settling time; None when a dwell did not settle (or there is none)."""
    return None if None in value else _worst(value)


def _settling_column(value: list[float | None], ctx: RunContext) -> float:
    """The longest settling time, a dwell that did not settle counted as the dwell's length."""
    dwell = ctx.params.trajectory.t_f - ctx.params.trajectory.t_m
    worst = _worst([dwell if v is None else v for v in value])
    return math.nan if worst is None else worst


def _metric_table(*metrics: Metric) -> dict[str, Metric]:
    return {m.name: m for m in metrics}


#: Every figure of a run, by name, in the order of the batch table and of ``metrics.json``.
METRICS: dict[str, Metric] = _metric_table(
    Metric("dwell_error_max_rad", "rad", "max |e| over all dwells", _dwell_error_max,
           "tracking", label="dwell |e| max", compare_label="dwell e max"),
    Metric("dwell_error_final_rad", "rad", "max over the dwells of |e| at the dwell's end",
           _dwell_error_final, "tracking", label="dwell |e| end"),
    Metric("move_error_max_rad", "rad", "max |e| over all moves", _move_error_max, "tracking",
           label="move |e| max", compare_label="move e max"),
    Metric("u_peak_V", "V", "max |u|", _u_peak, "voltage", compare_label="u peak",
           reported=False),
    Metric("control_rms_V", "V", "RMS of u", _control_rms, "voltage", label="u rms",
           compare_label="u RMS"),
    Metric("control_hf_rms_V", "V", f"RMS of the part of u above {HF_CUTOFF_HZ:g} Hz",
           _control_hf_rms, "voltage", label="u >50Hz rms", compare_label="u >50 Hz"),
    Metric("u_squared_integral_V2s", "V^2 s", "integral of u^2 over the run (its energy)",
           _u_squared_integral, "voltage", compare_label="int u^2", reported=False,
           tabled=False, tunable=False),
    Metric("curvature_dwell_max", "1/m", "max |w''(x_g)| over the dwells", _curvature_dwell_max,
           "shape", label="dwell |w''0|", tunable=False),
    Metric("tip_error_max_rad", "rad", "max |theta + w(l)/l - theta_d| over moves and dwells",
           _tip_error_max, "tip", label="tip |e| max", compare_label="tip e max"),
    Metric("tip_deflection_max_m", "m", "max |w(l)| over the moves", _tip_deflection_max, "tip",
           label="tip |w| move", compare_label="tip w move"),
    Metric("tip_residual_vibration_m", "m",
           f"max |w(l)| over the dwells, from {TIP_RESIDUAL_DELAY_S:g} s after each move",
           _tip_residual, "tip", label="tip residual", compare_label="tip residual"),
    Metric("tip_settling_time_s", "s", "longest time after a move until |w(l)| stays within "
           f"{1e3 * TIP_SETTLING_BAND_M:g} mm (a dwell's length when it does not settle in it)",
           _tip_settling, "tip", label="tip settles", compare_label="tip settles",
           worst=_settled_worst, column=_settling_column, unknown="not settled"),
)


def final_estimates(run: SimulationResult) -> dict[str, float | None]:
    """The last value of each estimate the run's law reports (``run.estimates``), by name (None:
    NaN at the end)."""
    out = {}
    for name, _ in run.estimates:
        if f"{name}_hat" not in run.signals:
            continue
        v = float(run[f"{name}_hat"][-1])
        out[name] = None if math.isnan(v) else v
    return out


def _final_estimate(name: str, run: SimulationResult, ctx: RunContext) -> float | None:
    return final_estimates(run).get(name)


def estimate_metrics(estimates: tuple[tuple[str, str], ...] = BUILT_IN_ESTIMATES
                     ) -> tuple[Metric, ...]:
    """The final value of each estimate (``(name, unit)`` pairs, by default those the built-in
    laws report) as a metric ``<name>_hat_final`` (a batch column; NaN for a law that does not
    report it)."""
    return tuple(Metric(f"{name}_hat_final", unit, f"final estimate of {name} (NaN for laws "
                        "that do not report it)", functools.partial(_final_estimate, name),
                        "estimate", reported=False, tunable=False)
                 for name, unit in estimates)


def table_metrics() -> tuple[Metric, ...]:
    """The metrics of the batch table, in its column order: the tabled :data:`METRICS`, then the
    final estimates (:func:`estimate_metrics`)."""
    return tuple(m for m in METRICS.values() if m.tabled) + estimate_metrics()


def tunable_names() -> tuple[str, ...]:
    """The metrics a tune spec's objective and limits may name (tabled and tunable)."""
    return tuple(m.name for m in METRICS.values() if m.tabled and m.tunable)


def table_values(run: SimulationResult, params: ParameterSet) -> dict[str, float]:
    """The batch table's metric columns of one run (:func:`table_metrics`; NaN: undefined)."""
    ctx = run_context(run, params)
    return {m.name: m.column_value(m.compute(run, ctx), ctx) for m in table_metrics()}


def worst_values(run: SimulationResult, params: ParameterSet,
                 metrics: tuple[Metric, ...]) -> dict[str, float | None]:
    """The one number of each of ``metrics`` for one run (:attr:`Metric.worst`; None: none)."""
    ctx = run_context(run, params)
    return {m.name: m.worst(m.compute(run, ctx)) for m in metrics}


def tip_metrics(run: SimulationResult, params: ParameterSet) -> dict[str, object]:
    """The tip figures of one run (module docstring), per move and per dwell."""
    ctx = run_context(run, params)
    return {m.name: m.compute(run, ctx) for m in METRICS.values() if m.reported
            and m.group == "tip"}


def controller_metrics(run: SimulationResult, params: ParameterSet) -> dict[str, object]:
    """Figures of one controller run (``metrics.json``): the reported :data:`METRICS` in order,
    the law's final estimates after the tracking figures, and the simulation's wall time."""
    ctx = run_context(run, params)
    out: dict[str, object] = {}
    for m in METRICS.values():
        if not m.reported:
            continue
        if m.group != "tracking" and "final_estimates" not in out:
            out["final_estimates"] = final_estimates(run)
        out[m.name] = m.compute(run, ctx)
    out.setdefault("final_estimates", final_estimates(run))
    out["simulation_wall_time_s"] = run.wall_time_s
    return out


#: Figures compared between N and N + 2 modes (:func:`truncation_metrics`).
TRUNCATION_FIGURES = ("dwell_error_max_rad", "dwell_error_final_rad", "move_error_max_rad",
                      "control_rms_V", "control_hf_rms_V", "final_F_C_hat",
                      "tip_residual_vibration_m")


def _figure(m: dict, name: str) -> float | None:
    if name == "final_F_C_hat":
        return m["final_estimates"].get("F_C")
    return METRICS[name].worst(m[name])


def truncation_metrics(at_n: dict[str, dict], at_n2: dict[str, dict], *, modes: int) -> dict:
    """The run figures at N and at N + 2 modes, per controller, with their relative change.

    ``at_n`` / ``at_n2`` map controller names to :func:`controller_metrics`; lists (one value per
    dwell or move) are reduced to their worst (largest) value.
    """
    out = {}
    for name, m in at_n.items():
        rows = {}
        for fig in TRUNCATION_FIGURES:
            a, b = _figure(m, fig), _figure(at_n2[name], fig)
            change = None if a is None or b is None or a == 0 else (b - a) / abs(a)
            rows[fig] = {"N": a, "N+2": b, "relative_change": change}
        out[name] = rows
    return {"modes": modes, "check_modes": modes + 2,
            "note": "worst dwell/move values; relative_change = (N+2 - N) / |N|",
            "controllers": out}
