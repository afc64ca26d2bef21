"""Runs on the paper's trajectory (or the configured reference): the paper's experiment (three
controllers) or one law, with their metrics and output files.

:func:`run_experiment` simulates the adaptive controller and both baselines (or any laws that read
the configured keys) on the same plant, the same trajectory and the same sensor noise;
:func:`run_law` simulates the configured law alone (``flexdesign run``; with a voltage signal the
open loop, law ``open_loop``: ``flexdesign run --voltage``).  Each run is reduced to
the figures of ``metrics.json`` by :func:`~flexdesign.metrics.controller_metrics` (tracking,
voltage, the tip; with :func:`~flexdesign.metrics.truncation_metrics` beside those of the same
runs with two more assumed modes: :mod:`flexdesign.metrics`, whose names this module
re-exports); :func:`write_outputs` writes the figures, ``timeseries.csv`` and ``metrics.json``
(each file written whole: temporary name, then rename).

A law with a design step may report it (:meth:`flexdesign.controllers.Law.design_report`):
``metrics["design"][law]`` holds what it returns (the ``lqg`` law: its gains K, L, M and poles).
"""

from __future__ import annotations

import io
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .closedloop import law_design_report
from .controllers import law_for
from .controllers.adaptive import VARIANTS
from .defaults import DURATION_S
from .errors import ParameterError
from .files import write_atomic, write_json
from .inputsignals import VoltageSignal
from .metrics import (
    METRICS,
    TIP_RESIDUAL_DELAY_S,
    TIP_SETTLING_BAND_M,
    TRUNCATION_FIGURES,
    Metric,
    controller_metrics,
    high_frequency_rms,
    tip_angle,
    tip_metrics,
    truncation_metrics,
)
from .params import ParameterSet
from .progress import step
from .rig import write_log
from .simulate import SimulationResult, simulate
from .trajectory import trajectory_shaper

__all__ = [
    "PAPER_CONTROLLERS",
    "TIP_RESIDUAL_DELAY_S",
    "TIP_SETTLING_BAND_M",
    "ExperimentResult",
    "experiment_laws",
    "run_experiment",
    "run_law",
    "controller_metrics",
    "tip_angle",
    "tip_metrics",
    "high_frequency_rms",
    "TRUNCATION_FIGURES",
    "truncation_metrics",
    "write_outputs",
]


#: The paper's experiment: its law and both baselines.
PAPER_CONTROLLERS: tuple[str, ...] = tuple(VARIANTS)


@dataclass(frozen=True)
class ExperimentResult:
    """Runs of every controller plus the metrics."""

    params: ParameterSet
    duration_s: float
    runs: dict[str, SimulationResult]
    metrics: dict[str, object]
    voltage: VoltageSignal | None = None

    def _repr_html_(self) -> str:
        """The paper's experiment: its claims about Figure 3 checked, the metrics and Figure 3;
        one law's run: its metrics and figure (the sections of ``report.html``)."""
        from .htmlreport import result_html
        from .htmlview import figure
        from .plots import figure3_plot, run_plot

        paper = "adaptive" in self.runs and len(self.runs) > 1
        run = self.runs["adaptive"] if paper else next(iter(self.runs.values()))
        fig = (figure3_plot if paper else run_plot)(run, self.params)
        return result_html("reproduce" if paper else "run", self.metrics, title="ExperimentResult",
                           figures=[figure(fig, alt=f"{run.controller}'s run in the layout of the "
                                           "paper's Figure 3", caption="Figure 3 of this run")])

    def summary(self) -> str:
        """What ran, the comparison table (worst dwell/move values per controller), how the
        figures move with N + 2 modes (when the runs were repeated so), and the wall time of
        the runs and their metrics (``metrics["wall_time_s"]``: not the process's start-up and
        imports, nor plots and files, which come after) with the part spent building and
        compiling loops (paid once per model structure: compiled loops are cached, see
        :mod:`flexdesign.compile`)."""
        m, p = self.metrics, self.params
        sensors = f"{p.link.modes} modes, sensors {'ideal' if p.sensors.ideal else 'realistic'}"
        if set(self.runs) == set(PAPER_CONTROLLERS):
            head = (f"Erfanian & Kabganian (2009): {self.duration_s:g} s, {sensors}, regressor "
                    f"velocity '{p.controller.regressor_velocity}'")
        elif self.voltage is not None:
            head = (f"run: open loop, {self.duration_s:g} s driven by the voltage of "
                    f"{self.voltage.source.partition(': ')[2] or 'the signal given'}, {sensors}")
        else:
            shaper = p.trajectory.shaper
            on = (f"the reference of {p.trajectory.file}" if p.trajectory.kind == "file"
                  else "the paper's trajectory")
            head = (f"run: law {p.controller.law!r}, {self.duration_s:g} s on {on}"
                    f"{'' if shaper == 'none' else ', shaped by ' + shaper}, {sensors}")
        lines = [head, _comparison_table(m)]
        if "truncation" in m:
            lines.append(_truncation_table(m["truncation"]))
        lines.append(f"runs and metrics: wall time {m['wall_time_s']:.2f} s, of which "
                     f"{m['compile_time_s']:.2f} s building and compiling loops (cached for later "
                     "runs; start-up, plots and files not counted)")
        return "\n".join(lines)


#: How the summary shows a value of each unit: (scale, unit shown, decimals); other units as
#: they are, 4 significant digits.
_SUMMARY_UNITS: dict[str, tuple[float, str, int]] = {
    "rad": (1.0, "rad", 4), "V": (1.0, "V", 3), "1/m": (1.0, "1/m", 4), "m": (1e3, "mm", 2),
    "s": (1.0, "s", 3)}


def _summary_cell(metric: Metric, value: object) -> str:
    """A metric's worst value as the summary shows it ("-": no move or dwell to measure)."""
    if isinstance(value, list) and not value:
        return "-"
    worst = metric.worst(value)
    if worst is None:
        return metric.unknown
    if metric.unit not in _SUMMARY_UNITS:
        return f"{worst:.4g} {metric.unit}"
    scale, unit, digits = _SUMMARY_UNITS[metric.unit]
    return f"{scale * worst:.{digits}f} {unit}"


def _comparison_table(metrics: dict) -> str:
    """One row per controller, one column per reported metric with a label (worst values)."""
    shown = [m for m in METRICS.values() if m.reported and m.label is not None]
    rows = [("controller", *(m.label for m in shown))]
    for name, values in metrics["controllers"].items():
        rows.append((name, *(_summary_cell(m, values[m.name]) for m in shown)))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip() for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def _truncation_table(trunc: dict) -> str:
    short = {"dwell_error_max_rad": "dwell |e| max", "dwell_error_final_rad": "dwell |e| end",
             "move_error_max_rad": "move |e| max", "control_rms_V": "u rms",
             "control_hf_rms_V": "u >50Hz rms", "final_F_C_hat": "final F_C_hat"}
    lines = [f"truncation: the same runs with N = {trunc['modes']} and N = {trunc['check_modes']} "
             "assumed modes (worst dwell/move values)"]
    for name, rows in trunc["controllers"].items():
        cells = []
        for key, label in short.items():
            r = rows[key]
            if r["N"] is None or r["N+2"] is None:
                continue
            change = "" if r["relative_change"] is None else f" ({100 * r['relative_change']:+.1f} %)"
            cells.append(f"{label} {r['N']:.4g} -> {r['N+2']:.4g}{change}")
        lines.append(f"  {name}: " + "; ".join(cells))
    return "\n".join(lines)


def run_experiment(params: ParameterSet, *, duration: float = DURATION_S,
                   controllers: tuple[str | None, ...] = PAPER_CONTROLLERS,
                   progress: Callable[[str, float], None] | None = None,
                   truncation: bool = True, shaper_source: str = "configured",
                   voltage: VoltageSignal | None = None) -> ExperimentResult:
    """Simulate the experiment (sampled-data loop, zero initial estimates) for each controller.

    Parameters
    ----------
    controllers : tuple of str or None
        Laws that read the configured ``[controller]`` keys (default: the paper's law and both
        baselines, which need a config of the paper's law); None is the configured law.
    progress : callable, optional
        ``progress(controller, fraction)`` after each simulated chunk.
    truncation : bool
        Also run every controller with N + 2 assumed modes (N = ``params.link.modes``) and report
        the figures at both (``metrics["truncation"]``, :func:`truncation_metrics`), so the reader
        sees how much they depend on the truncation.
    shaper_source : str
        Where the reference shaper's design mode came from (``metrics["shaper"]["source"]``).
    voltage : VoltageSignal, optional
        The voltage signal of a law that reads one (``open_loop``), for every run.
    """
    start = time.perf_counter()
    laws = experiment_laws(params, controllers)
    runs: dict[str, SimulationResult] = {}
    for label, name in laws.items():
        cb = (lambda f, n=label: progress(n, f)) if progress else None
        runs[label] = simulate(params, controller=name, duration=duration, progress=cb,
                               voltage=voltage)
    n = params.link.modes
    metrics: dict[str, object] = {
        "duration_s": float(duration),
        "sample_rate_hz": params.sensors.sample_rate,
        "modes": n,
        "ideal_sensors": params.sensors.ideal,
        "drive": {"tau_e_s": params.drive.tau_e,   # u_max null: no voltage limit
                  "u_max_V": params.drive.u_max if math.isfinite(params.drive.u_max) else None},
        **{k: v for k, v in params.controller.values if k == "regressor_velocity"},
        "law": params.controller.law,
        "shaper": trajectory_shaper(params.trajectory).as_dict() | (
            {} if params.trajectory.shaper == "none" else {"source": shaper_source}),
        "controllers": {name: controller_metrics(run, params) for name, run in runs.items()},
    }
    compile_s = sum(run.compile_time_s for run in runs.values())
    # what a law reports about its design step (gain matrices, poles; Law.design_report)
    design = {label: law_design_report(params, controller=name) for label, name in laws.items()}
    if any(design.values()):
        metrics["design"] = {label: report for label, report in design.items() if report}
    if truncation:
        more = {}
        for label, name in laws.items():
            cb = (lambda f, c=label: progress(f"{c}, N = {n + 2}", f)) if progress else None
            run = simulate(params, controller=name, duration=duration, modes=n + 2, progress=cb,
                           voltage=voltage)
            compile_s += run.compile_time_s
            more[label] = controller_metrics(run, params)
        metrics["truncation"] = truncation_metrics(metrics["controllers"], more, modes=n)
    metrics["compile_time_s"] = compile_s
    metrics["wall_time_s"] = time.perf_counter() - start
    if voltage is not None:
        metrics["voltage_file"] = voltage.source.partition(": ")[2] or None
    if params.trajectory.kind == "file":
        metrics["reference_file"] = params.trajectory.file
    return ExperimentResult(params=params, duration_s=float(duration), runs=runs, metrics=metrics,
                            voltage=voltage)


def experiment_laws(params: ParameterSet,
                    controllers: tuple[str | None, ...] = PAPER_CONTROLLERS) -> dict[str, str | None]:
    """The laws of an experiment by name (what :func:`run_experiment` runs).

    Raises
    ------
    ParameterError
        A law that does not read the configured keys (the paper's experiment with a config of
        another law).
    """
    laws: dict[str, str | None] = {}
    for name in controllers:
        try:
            laws[law_for(params, name).name] = name
        except ParameterError:
            raise ParameterError(f"controller: the paper's experiment runs {', '.join(controllers)}"
                                 f", which read the paper's law's keys; the config's law is "
                                 f"{params.controller.law!r} (use flexdesign run for one law)"
                                 ) from None
    return laws


def run_law(params: ParameterSet, *, duration: float = DURATION_S,
            progress: Callable[[str, float], None] | None = None,
            truncation: bool = True, shaper_source: str = "configured",
            voltage: VoltageSignal | None = None) -> ExperimentResult:
    """Simulate the configured law alone on the configured reference (``flexdesign run``): its
    metrics, the tip's included, and (``truncation``) the same run with two more modes.

    With ``voltage`` the run is the open loop: the law ``open_loop`` (whatever the config's)
    applies the signal (:func:`flexdesign.inputsignals.read_voltage`; ``flexdesign run
    --voltage``)."""
    if voltage is not None and not law_for(params).voltage_input:
        params = params.with_overrides({"controller": {"law": "open_loop"}})
    return run_experiment(params, duration=duration, controllers=(None,), progress=progress,
                          truncation=truncation, shaper_source=shaper_source, voltage=voltage)


def _timeseries_csv(result: ExperimentResult) -> bytes:
    runs = result.runs
    first = next(iter(runs.values()))
    header = ["t [s]", f"theta_d [{first.units['theta_d']}]"]
    columns = [first.t, first["theta_d"]]
    for name, run in runs.items():
        for sig, values in run.signals.items():
            if sig == "theta_d" or np.all(np.isnan(values)):
                continue
            header.append(f"{name}.{sig} [{run.units[sig]}]")
            columns.append(values)
    buf = io.StringIO()
    np.savetxt(buf, np.column_stack(columns), fmt="%.9g", delimiter=",", header=",".join(header),
               comments="")
    return buf.getvalue().encode()


def write_outputs(result: ExperimentResult, out_dir: Path) -> list[Path]:
    """Write the figures, timeseries.csv and metrics.json into ``out_dir``: figure3.png (the
    paper's law) and comparison.png for several runs, run.png for one law's run (a
    :func:`flexdesign.progress.step`)."""
    with step("plotting and writing the figures, timeseries.csv and metrics.json"):
        return _write_outputs(result, Path(out_dir))


def _write_outputs(result: ExperimentResult, out_dir: Path) -> list[Path]:
    from .plots import comparison_plot, figure3_plot, run_plot, save_figure, shaper_sensitivity_plot
    from .shaping import sensitivity

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    if "adaptive" in result.runs:
        paths.append(save_figure(figure3_plot(result.runs["adaptive"], result.params),
                                 out_dir / "figure3.png"))
    if len(result.runs) > 1:
        paths.append(save_figure(comparison_plot(result.runs, result.params),
                                 out_dir / "comparison.png"))
    else:
        run = next(iter(result.runs.values()))
        paths.append(save_figure(run_plot(run, result.params), out_dir / "run.png"))
        if run.mode == "sampled":  # what a rig would have logged: flexdesign.rig's format
            paths += write_log(out_dir / "log.csv", t=run.t, u=run["u"], theta=run["theta_m"],
                               gauge=run["w0pp_m"],
                               note=f"flexdesign run: {run.controller}, what the digital "
                                    "controller commanded and read at each sample")
    traj = result.params.trajectory
    if traj.shaper != "none":
        data = sensitivity(("zv", "zvd", "ei"), traj.shaper_damping, np.linspace(0.7, 1.3, 121),
                           skip_missing=True)
        paths.append(save_figure(shaper_sensitivity_plot(data).figure,
                                 out_dir / "shaper_sensitivity.png"))
    csv_path = out_dir / "timeseries.csv"
    write_atomic(csv_path, _timeseries_csv(result))
    json_path = write_json(out_dir / "metrics.json", result.metrics)
    return paths + [csv_path, json_path]
