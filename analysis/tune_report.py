"""What a tuning run gives: :class:`TuneResult` (the start, the tuned set and their summary),
``tuned.toml`` (written through :mod:`flexdesign.configtext`, like every config the toolkit
writes), ``tune_report.json``, ``uncertainty.toml`` and the plots.  The search that makes a result
is :mod:`flexdesign.analysis.tune`."""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from flexdesign.configtext import config_overrides, portable_overrides, relative_law, toml_text
from flexdesign.controllers import get_law, law_for
from flexdesign.params import ParameterSet
from flexdesign.study import StudyFolder
from flexdesign.uncertainty import nest_overrides

from .tune_spec import TuneSpec

__all__ = [
    "TuneResult",
    "STUDY",
    "tuned_overrides",
    "tuned_config_text",
    "write_tune",
    "pareto_front",
    "convergence_plot",
    "pareto_plot",
]

#: The study's name (its folder's ``study.json`` and the command that resumes it).
STUDY = "tune"


@dataclass(frozen=True)
class TuneResult:
    """A finished tuning run (``report`` is what ``tune_report.json`` holds).

    Attributes
    ----------
    spec : TuneSpec
        The spec run.
    base : ParameterSet
        The start (gains) and nominal plant.
    start : dict
        The start's evaluation (per scenario: metrics, check figures, violation, objective).
    best : dict or None
        The tuned candidate (:mod:`flexdesign.analysis.tune`, Selection: the lowest objective, or with
        validation the finalist with the fewest validation failures; a feasible start is one,
        and the result when nothing beats it), or None when none was feasible, the start
        included.
    history : list of dict
        Every candidate evaluated, without per-run records.
    report : dict
        Method, settings, initial and final evaluation per scenario, history, wall time.
    paths : tuple of Path
        The files written (``out_dir`` of :func:`~flexdesign.analysis.tune.run_tune`; none without).
    """

    spec: TuneSpec
    base: ParameterSet
    start: dict[str, Any]
    best: dict[str, Any] | None
    history: list[dict[str, Any]]
    report: dict[str, Any]
    paths: tuple[Path, ...] = ()

    @property
    def kept_start(self) -> bool:
        """Whether the tuned set is the start itself (nothing feasible beat it)."""
        return self.best is not None and self.best["index"] == self.start["index"]

    def start_note(self) -> str:
        """``no improvement over the start: ...`` with the numbers when the start is kept, else
        ``""``."""
        if not self.kept_start:
            return ""
        start = self.start["objective"]
        searched = self.report["search_best_objective"]
        n = self.report["evaluations"]["gain_sets"]
        if searched is None:
            why = f"none of the {n} gain sets searched was feasible"
        elif searched >= start:
            why = f"the best feasible of the {n} gain sets searched has {_fmt(searched)}"
        else:
            why = (f"the feasible sets with less ({_fmt(searched)} the least of {n} searched) "
                   "failed more validation draws")
        return f"no improvement over the start: objective {_fmt(start)} (start); {why}"

    @property
    def tuned(self) -> ParameterSet | None:
        """The tuned parameter set (None when no candidate was feasible)."""
        if self.best is None:
            return None
        return self.base.with_overrides(nest_overrides(self.best["values"]))

    def _repr_html_(self) -> str:
        """The verdict and the tuned variables first, then the search's convergence (as
        ``report.html``)."""
        from flexdesign.htmlreport import result_html
        from flexdesign.htmlview import figure

        fig = figure(convergence_plot(self), alt="the best objective and violation against the "
                     "evaluations", caption="the search's convergence")
        return result_html("tune", self.report, figures=[fig], title="TuneResult")

    def summary(self) -> str:
        """Readable summary: the tuned gains; start vs tuned per scenario (objective term,
        metrics, smallest margins, N used, verdict); evaluations, stop reason, wall time."""
        lines = []
        if self.best is not None:
            lines.append(("tuned gains (the start's): " if self.kept_start else "tuned gains: ")
                         + ", ".join(
                f"{k.removeprefix('controller.')} = {v}" for k, v in self.best["values"].items()))
        head = ("scenario", "set", "J", "dwell max", "move max", "u>50Hz", "GM min", "PM min", "N",
                "verdict")
        rows = [head]
        names = self.spec.scenario_names()
        for label, cand in (("start", self.start),
                            ("tuned", None if self.kept_start else self.best)):
            for rec in [] if cand is None else cand["records"]:
                m, loops = rec["metrics"], rec["check"]["loops"].values()
                gm = min((abs(lp["gm_db"]) for lp in loops if lp["gm_db"] is not None), default=None)
                pm = min((lp["pm_deg"] for lp in loops if lp["pm_deg"] is not None), default=None)
                verdict = "ok" if rec["violation"] == 0 else "FAIL: " + "; ".join(rec["reasons"][:2])
                rows.append((names[rec["scenario"]], label, _num(rec["objective"], ".3f"),
                             _num(m["dwell_error_max_rad"]), _num(m["move_error_max_rad"]),
                             _num(m["control_hf_rms_V"], ".3f"), _num(gm, ".2f"), _num(pm, ".1f"),
                             str(rec["check"]["modes_used"]), verdict))
        order = {name: i for i, name in enumerate(names)}
        rows[1:] = sorted(rows[1:], key=lambda r: (order[r[0]], r[1]))
        widths = [max(len(r[i]) for r in rows) for i in range(len(head) - 1)]
        lines += ["  ".join(c.ljust(w) for c, w in zip(r[:-1], widths, strict=True)) + "  " + r[-1]
                  for r in rows]
        r = self.report
        lines.append(f"{r['evaluations']['gain_sets']} gain sets ({r['evaluations']['runs']} runs), "
                     f"{r['method']['generations']} generations, stop: {r['method']['stop']}; "
                     f"{r['wall_time_s']:.1f} s")
        if self.kept_start:
            lines.append(self.start_note())
        if self.best is None:
            lines.append("FAILED: no candidate met every constraint on every scenario within the "
                         "budget, the start included (the least violation is in "
                         "tune_report.json)")
        return "\n".join(lines)


def _num(x: float | None, fmt: str = ".4f") -> str:
    return "-" if x is None else format(x, fmt)


# -- outputs -------------------------------------------------------------------------------------

def tuned_overrides(base: ParameterSet, tuned: ParameterSet) -> dict[str, Any]:
    """Keys (flat) where ``tuned`` differs from the preset it is based on: the tuned gains and any
    key the base configuration had already changed (:func:`flexdesign.configtext.config_overrides`;
    ``base`` names the preset, which ``tuned`` shares)."""
    return config_overrides(tuned)


def _start_text(result: TuneResult, folder: Path | None) -> str:
    """Where the start came from: its config file (relative to ``folder``, where tuned.toml is
    written) or the preset, and its law (a law file relative to ``folder`` too)."""
    config = result.report["inputs"].get("config")
    law = result.base.controller.law
    if folder is not None:
        law = relative_law(law, folder)
        if config:
            config = Path(os.path.relpath(os.path.abspath(config), os.path.abspath(folder))).as_posix()
    where = f"config {config}" if config else f"the preset {result.base.name}"
    return f"{where} (law {law!r}; paths relative to this file)" if folder is not None and (
        config or law != result.base.controller.law) else f"{where} (law {law!r})"


def tuned_config_text(result: TuneResult, folder: str | Path | None = None) -> str:
    """``tuned.toml``: a configuration holding only the keys that differ from the preset (the
    changed gains, with their start values as comments, and what the base configuration already
    changed), loadable by every command.

    ``folder``, where it is written: a law file and the start's config are named relative to it
    (the file runs from any working directory); None: absolute.
    """
    if result.best is None:
        raise ValueError("no feasible candidate: nothing to write")
    folder = None if folder is None else Path(folder)
    start = {v.key: v.start for v in result.spec.variables}
    flat = tuned_overrides(result.base, result.tuned)
    if folder is not None:
        flat = portable_overrides(flat, folder)
    notes = {k: (f"start {start[k]!r}" if k in start else "from the base configuration")
             for k in flat}
    r = result.report
    head = [f"# Tuned by `flexdesign tune` ({r['method']['name']}, seed {result.spec.seed}, "
            f"{r['evaluations']['gain_sets']} gain sets; spec: {result.spec.source})",
            f"# from the start: {_start_text(result, folder)}.",
            f"# Worst case over the nominal plant and {len(r['scenarios']) - 1} scenarios:",
            f"# objective {_fmt(result.start['objective'])} -> {_fmt(result.best['objective'])}; "
            "the check passes on all of them." + _validation_note(result),
            *([f"# {result.start_note()}."] if result.kept_start else []),
            "#   flexdesign check --config tuned.toml",
            f"#   flexdesign {_run_command(result.tuned)} --config tuned.toml", ""]
    return "\n".join(head) + toml_text(nest_overrides(flat), notes).rstrip() + "\n"


def _run_command(params: ParameterSet) -> str:
    """The command that runs a configuration on the paper's trajectory: ``reproduce`` for the
    paper's law (its experiment with both baselines), ``run`` for any other law."""
    return "reproduce" if law_for(params).same_table(get_law("adaptive")) else "run"


def _validation_note(result: TuneResult) -> str:
    entry = [v for v in result.report["validation"]["finalists"]
             if v["index"] == result.best["index"]]
    if not entry:
        return ""
    return (f"\n# Validation: the check fails on {entry[0]['failures']} of {entry[0]['draws']} "
            "further draws of the scenarios' uncertainty.")


def _fmt(value: float | None) -> str:
    return "-" if value is None else f"{value:.4g}"


def pareto_front(points: np.ndarray) -> np.ndarray:
    """Indices of the non-dominated rows of ``points`` (minimise every column), sorted by the
    first column."""
    pts = np.asarray(points, dtype=float)
    keep = [i for i in range(len(pts))
            if not np.any(np.all(pts <= pts[i], axis=1) & np.any(pts < pts[i], axis=1))]
    return np.array(sorted(keep, key=lambda i: tuple(pts[i])), dtype=int)


def _tracking(candidate: Mapping[str, Any]) -> float | None:
    w = candidate["worst"]
    vals = [w["dwell_error_max_rad"], w["move_error_max_rad"]]
    return None if any(v is None for v in vals) else max(vals)


def write_tune(result: TuneResult, out_dir: str | Path) -> list[Path]:
    """Write ``tuned.toml`` (when a candidate is feasible), ``tune_report.json``,
    ``uncertainty.toml`` (the scenarios, for ``flexdesign robustness``) and the plots
    ``convergence.png``, ``tracking.png`` (start vs tuned on the nominal plant: error and voltage)
    and ``pareto.png``."""
    from flexdesign.plots import comparison_plot, save_figure
    from flexdesign.simulate import simulate

    folder = StudyFolder(out_dir, STUDY)
    out = folder.path
    paths = []
    if result.best is not None:
        paths.append(folder.write("tuned.toml", tuned_config_text(result, out).encode()))
    paths.append(folder.write_json("tune_report.json", result.report, indent=1))
    if result.spec.scenario_table is not None:
        text = ("# The tuning scenarios as an uncertainty spec, for\n#   flexdesign robustness "
                "--config tuned.toml --uncertainty uncertainty.toml --runs 200\n"
                "# (runs 0 .. runs-1 of this seed are the tuning draws; --seed S tests new ones)\n")
        paths.append(folder.write("uncertainty.toml",
                                  (text + toml_text(result.spec.scenario_table)).encode()))
    paths.append(save_figure(convergence_plot(result), out / "convergence.png"))
    if result.best is not None:
        runs = {"start gains": simulate(result.base, duration=result.spec.duration),
                "tuned gains": simulate(result.tuned, duration=result.spec.duration)}
        paths.append(save_figure(comparison_plot(runs, result.base), out / "tracking.png"))
    if any(c["feasible"] and _tracking(c) is not None for c in result.history):
        paths.append(save_figure(pareto_plot(result), out / "pareto.png"))
    return paths


def convergence_plot(result: TuneResult):
    """Objective of the feasible candidates and best so far (top); constraint violation of the
    infeasible ones by tier (bottom); against the number of gain sets evaluated.  A panel with
    nothing to draw is left out: a run without a feasible candidate (nor a start objective) shows
    the violation alone, one whose candidates were all feasible the objective alone."""
    import matplotlib.pyplot as plt

    hist = result.history
    idx = np.array([c["index"] for c in hist])
    feas = np.array([c["feasible"] for c in hist], dtype=bool)
    obj = np.array([np.nan if c["objective"] is None else c["objective"] for c in hist])
    start = result.start["objective"]
    tiers = [(np.array([c["tier"] == tier for c in hist], dtype=bool), color, label)
             for tier, color, label in ((2, "tab:red", "fails on the nominal plant"),
                                        (1, "tab:orange", "fails on a scenario"))]
    tiers = [t for t in tiers if t[0].any()]
    panels = (["objective"] if feas.any() or start is not None else []) + (["violation"] if tiers else [])
    fig, axes = plt.subplots(max(len(panels), 1), 1, figsize=(9, 3.5 * max(len(panels), 1) + 0.5),
                             sharex=True, layout="constrained", squeeze=False)
    axes = dict(zip(panels, axes[:, 0], strict=False))
    if (ax_j := axes.get("objective")) is not None:
        if feas.any():
            ax_j.plot(idx[feas], obj[feas], ".", color="tab:blue", ms=4, label="feasible candidate")
            best = np.fmin.accumulate(np.where(feas, obj, np.nan))
            ax_j.plot(idx, best, "-", color="k", lw=1.5, label="best feasible so far")
        if start is not None:
            ax_j.axhline(start, color="tab:red", ls="--", lw=1,
                         label="start" + ("" if result.start["feasible"] else " (infeasible)"))
        ax_j.set_yscale("log")
        ax_j.set_ylabel(f"objective ({result.spec.risk} case)")
        ax_j.legend(fontsize=8)
    if (ax_v := axes.get("violation")) is not None:
        for sel, color, label in tiers:
            ax_v.plot(idx[sel], [hist[i]["violation"] for i in np.flatnonzero(sel)], ".",
                      color=color, ms=4, label=label)
        ax_v.set_yscale("log")
        ax_v.set_ylabel("constraint violation V")
        ax_v.legend(fontsize=8)
    ax = fig.axes[-1]
    ax.set_xlabel("gain sets evaluated")
    if not panels:  # no gain set evaluated (a budget spent before the first generation)
        ax.text(0.5, 0.5, "no gain set evaluated", ha="center", va="center", transform=ax.transAxes)
    fig.axes[0].set_title(f"flexdesign tune: CMA-ES, population {result.spec.population}, "
                          f"seed {result.spec.seed}" + ("" if feas.any() else ": no feasible candidate"))
    return fig


def pareto_plot(result: TuneResult):
    """Worst-case tracking error (max |e|, dwells and moves) against worst-case u RMS above 50 Hz
    of the feasible candidates, the non-dominated ones joined, the start and the tuned set
    marked."""
    import matplotlib.pyplot as plt

    feas = [c for c in result.history if c["feasible"] and _tracking(c) is not None]
    pts = np.array([[_tracking(c), c["worst"]["control_hf_rms_V"]] for c in feas])
    fig, ax = plt.subplots(figsize=(7, 5), layout="constrained")
    ax.plot(pts[:, 0], pts[:, 1], ".", color="0.6", ms=5, label="feasible candidates")
    front = pts[pareto_front(pts)]
    ax.plot(front[:, 0], front[:, 1], "o-", color="tab:blue", ms=4, lw=1, label="Pareto front")
    for cand, marker, label in ((result.start, "x", "start"), (result.best, "*", "tuned")):
        if cand is not None and _tracking(cand) is not None:
            ax.plot(_tracking(cand), cand["worst"]["control_hf_rms_V"], marker, ms=12,
                    color="tab:red" if label == "start" else "k",
                    label=label + ("" if cand["feasible"] else " (infeasible)"))
    ax.set_xscale("log")
    ax.set_xlabel("worst-case max |e| over dwells and moves [rad]")
    ax.set_ylabel("worst-case u RMS above 50 Hz [V]")
    ax.legend(fontsize=8)
    ax.set_title("tracking against voltage noise, feasible candidates")
    return fig
