"""Monte Carlo robustness of a gain set: simulation + linear verdicts over an uncertainty spec.

The study lives in ``analysis`` because it needs both the nonlinear simulation (``flexdesign``) and
the linear stability check (:func:`flexdesign.analysis.check.check_stability`); ``flexdesign``'s batch engine
(:mod:`flexdesign.batch`) stays ignorant of the check and receives it as an evaluator
(:class:`LinearVerdicts`).

- :func:`run_robustness` samples the runs of an :class:`~flexdesign.uncertainty.UncertaintySpec`,
  evaluates them with :func:`flexdesign.batch.run_batch` and summarises them;
- :func:`summarise` reduces the table: probabilities of failing the check, of diverging and of
  either (with 95 % Wilson score intervals), quantiles of each metric, and a ranking of the sampled
  parameters by their influence on failure;
- :func:`write_robustness` writes ``runs.parquet``, ``robustness.json`` and the plots into the
  study folder (:class:`flexdesign.study.StudyFolder`, which also keeps the inputs for resume);
- the ``*_plot`` functions draw metric histograms, the top-ranked parameters coloured by pass/fail
  and the failure region in the two most influential parameters.

Each drawn plant is a true plant the controller does not know: a law's designed values (the
``lqg`` gains, say) are designed once on the nominal parameter set -- the base configuration, with
a run's own ``[controller]`` keys if the spec draws any -- and that design runs on every drawn
plant, in the simulation and in the check (``design="nominal"``, :mod:`flexdesign.design`; the
calibrations a law takes on the arm it runs, ``basis="plant"``, are made on each drawn plant).
``robustness.json`` says so under ``"design"``, with the nominal values.

Ranking method (regional sensitivity analysis, Spear & Hornberger 1980): the runs are split into
failing and passing ones, and each sampled parameter is scored by the distance between its
distribution in the two groups -- the two-sample Kolmogorov-Smirnov statistic for numbers (choices of
numbers included, as ordinal values), the total-variation distance between the category frequencies
for strings and booleans.  Both lie in [0, 1] (0: the parameter does not separate failing from
passing runs) and coincide for a two-valued parameter.  Numeric parameters also get Spearman's rank
correlation with the failure indicator, whose sign tells the direction.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from flexdesign.batch import BatchOptions, BatchResult, run_batch
from flexdesign.defaults import DELAY_SAMPLES, DURATION_S
from flexdesign.design import design_summary
from flexdesign.metrics import table_metrics
from flexdesign.params import ParameterSet
from flexdesign.schema import FieldInfo, check
from flexdesign.study import StudyFolder
from flexdesign.uncertainty import UncertaintySpec

from .check import (
    DEFAULT_MAX_MODES,
    DEFAULT_MIN_GAIN_MARGIN_DB,
    DEFAULT_MIN_PHASE_MARGIN_DEG,
    CheckResult,
    check_stability,
)
from .linearize import POINTS

__all__ = [
    "Z_95",
    "LOOPS",
    "RANKING_METHOD",
    "CHECK_MODES",
    "check_verdicts",
    "LinearVerdicts",
    "STUDY",
    "wilson_interval",
    "summarise",
    "RobustnessResult",
    "run_robustness",
    "write_robustness",
    "metric_histograms_plot",
    "parameter_scatter_plot",
    "failure_flags",
    "failure_by",
    "margin_correlation",
    "FailureRegion",
    "failure_region",
    "failure_region_plot",
]

#: Two-sided 95 % standard-normal quantile.
Z_95 = 1.959963984540054
#: Loops the check judges, in the order of its verdicts.
LOOPS = ("continuous", "sampled")
RANKING_METHOD = ("regional sensitivity analysis: distance between the parameter's distribution in "
                  "failing and in passing runs (two-sample Kolmogorov-Smirnov statistic for numbers, "
                  "total-variation distance for categories; 0 = no influence, 1 = full separation); "
                  "spearman = rank correlation with the failure indicator (numbers only)")
#: Failure criteria (columns of :func:`failure_flags`), the first the one that counts.
_CRITERIA = ("failed", "check_failed", "unstable", "diverged")


def _metric_names() -> list[str]:
    """The batch table's metric columns (:func:`flexdesign.metrics.table_metrics`)."""
    return [m.name for m in table_metrics()]


def check_verdicts(params: ParameterSet, *, min_phase_margin_deg: float, min_gain_margin_db: float,
                   delay_samples: int, controller: str, modes: int | None,
                   max_modes: int, design: Mapping[str, float] | None = None,
                   lag_margin: bool = True) -> CheckResult:
    """The linear check of one parameter set (the one call into :mod:`flexdesign.analysis.check`),
    with the designed values ``design`` held fixed."""
    return check_stability(params, min_phase_margin_deg=min_phase_margin_deg,
                           min_gain_margin_db=min_gain_margin_db, delay_samples=delay_samples,
                           controller=controller, modes=modes, max_modes=max_modes, design=design,
                           lag_margin=lag_margin)


def _opt(value: Any) -> float:
    return math.nan if value is None else float(value)


#: How the check picks the number of modes: converged from the run's N (``flexdesign check``'s
#: default), or the run's own N only (to see the truncation itself, e.g. when N is sampled).
CHECK_MODES = ("converged", "run")


@dataclass(frozen=True)
class LinearVerdicts:
    """Batch evaluator: the verdicts of ``flexdesign check`` for a run's parameter set.

    Columns: ``check_passed``, ``check_stable`` (every loop at every point), ``check_modes_used``,
    ``check_converged`` (null for ``modes="run"``), ``check_lm_s`` (the smallest lag margin), and
    per operating point and loop (``<point>_<loop>_...``): ``stable``, ``gm_db``, ``pm_deg``,
    ``dm_s``, ``lm_s`` (lag margin), ``least_damping`` and ``max_abs_z`` (NaN where there is no
    crossover, or for |z| of a continuous loop; the lag margins NaN with ``lag_margin=False``,
    which saves their cost).  Called with ``design`` (the batch engine's
    ``BatchOptions(design="nominal")``), it checks the loop with those designed values held fixed.
    """

    min_phase_margin_deg: float = DEFAULT_MIN_PHASE_MARGIN_DEG
    min_gain_margin_db: float = DEFAULT_MIN_GAIN_MARGIN_DB
    delay_samples: int = DELAY_SAMPLES
    controller: str | None = None
    modes: str = "converged"
    max_modes: int = DEFAULT_MAX_MODES
    lag_margin: bool = True

    def __post_init__(self) -> None:
        check("check modes", FieldInfo("", "N of the check", "choice", choices=CHECK_MODES),
              self.modes)

    @property
    def columns(self) -> tuple[tuple[str, str, str], ...]:
        cols = [("check_passed", "bool", ""), ("check_stable", "bool", ""),
                ("check_modes_used", "int", "1"), ("check_converged", "bool", ""),
                ("check_lm_s", "float", "s")]
        for point in POINTS:
            for loop in LOOPS:
                p = f"{point}_{loop}"
                cols += [(f"{p}_stable", "bool", ""), (f"{p}_gm_db", "float", "dB"),
                         (f"{p}_pm_deg", "float", "deg"), (f"{p}_dm_s", "float", "s"),
                         (f"{p}_lm_s", "float", "s"),
                         (f"{p}_least_damping", "float", "1"), (f"{p}_max_abs_z", "float", "1")]
        return tuple(cols)

    def __call__(self, params: ParameterSet, *,
                 design: Mapping[str, float] | None = None) -> dict[str, Any]:
        result = check_verdicts(params, min_phase_margin_deg=self.min_phase_margin_deg,
                                min_gain_margin_db=self.min_gain_margin_db,
                                delay_samples=self.delay_samples, controller=self.controller,
                                modes=params.link.modes if self.modes == "run" else None,
                                max_modes=self.max_modes, design=design,
                                lag_margin=self.lag_margin)
        out: dict[str, Any] = {"check_passed": bool(result.passed),
                               "check_stable": all(v.stable for v in result.verdicts),
                               "check_modes_used": result.modes_used,
                               "check_converged": result.converged,
                               "check_lm_s": _opt(result.lag_margin_s)}
        for v in result.verdicts:
            p = f"{v.point}_{v.loop}"
            out.update({f"{p}_stable": bool(v.stable), f"{p}_gm_db": _opt(v.gain_margin_db),
                        f"{p}_pm_deg": _opt(v.phase_margin_deg), f"{p}_dm_s": _opt(v.delay_margin_s),
                        f"{p}_lm_s": _opt(v.lag_margin_s),
                        f"{p}_least_damping": _opt(v.least_damping),
                        f"{p}_max_abs_z": _opt(v.max_abs_z)})
        return out


def wilson_interval(k: int, n: int, *, z: float = Z_95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion k/n (default 95 %).

    (p + z^2/2n -+ z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n) with p = k/n.
    """
    if n <= 0:
        return (math.nan, math.nan)
    p = k / n
    centre = p + z * z / (2 * n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    lo = 0.0 if k == 0 else max(0.0, (centre - half) / (1 + z * z / n))
    hi = 1.0 if k == n else min(1.0, (centre + half) / (1 + z * z / n))
    return (lo, hi)


def _probability(flags: np.ndarray) -> dict[str, Any]:
    k, n = int(np.sum(flags)), int(flags.size)
    lo, hi = wilson_interval(k, n)
    return {"count": k, "runs": n, "probability": k / n if n else math.nan,
            "ci95": [lo, hi], "interval": "Wilson score, 95 %"}


def _column(table, name: str) -> np.ndarray:
    """A column as Python values (ints stay ints, so choices of numbers rank as numbers)."""
    return np.array(table.column(name).to_pylist(), dtype=object)


def _flags(table, name: str) -> np.ndarray:
    """Boolean column with nulls as False."""
    return np.array([bool(v) for v in table.column(name).to_pylist()], dtype=bool)


def failure_flags(table) -> dict[str, np.ndarray]:
    """Per run: ``check_failed`` and ``unstable`` (some loop of the check unstable; when the table
    has verdicts), ``diverged``, ``failed`` (check failed or diverged) and ``evaluated`` (no
    error), over all rows."""
    names = table.column_names
    evaluated = np.array([e == "" for e in table.column("error").to_pylist()], dtype=bool)
    diverged = _flags(table, "diverged") if "diverged" in names else np.zeros(table.num_rows, bool)
    out = {"evaluated": evaluated, "diverged": diverged}
    failed = diverged.copy()
    if "check_passed" in names:
        out["check_failed"] = ~_flags(table, "check_passed") & evaluated
        out["unstable"] = ~_flags(table, "check_stable") & evaluated
        failed |= out["check_failed"]
    out["failed"] = failed & evaluated
    return out


def _rank(values: np.ndarray, failed: np.ndarray) -> dict[str, Any] | None:
    from scipy.stats import ks_2samp, spearmanr

    numeric = all(isinstance(v, int | float) and not isinstance(v, bool) for v in values)
    if len(set(values.tolist())) < 2:
        return None
    if numeric:
        x = values.astype(float)
        score = float(ks_2samp(x[failed], x[~failed]).statistic)
        rho = float(spearmanr(x, failed.astype(float)).statistic)
        return {"score": score, "statistic": "kolmogorov-smirnov", "spearman": rho}
    cats = sorted(set(values.tolist()), key=str)
    pf = np.array([np.mean(values[failed] == c) for c in cats])
    pp = np.array([np.mean(values[~failed] == c) for c in cats])
    rate = {str(c): float(np.mean(failed[values == c])) for c in cats}
    return {"score": float(0.5 * np.abs(pf - pp).sum()), "statistic": "total-variation",
            "failure_rate_by_value": rate}


def summarise(table, keys: Sequence[str]) -> dict[str, Any]:
    """Probabilities with Wilson intervals, metric quantiles and the parameter ranking.

    Parameters
    ----------
    table : pyarrow.Table
        A batch table (:func:`flexdesign.batch.run_batch`).
    keys : sequence of str
        The sampled parameters to rank (columns of the table).
    """
    flags = failure_flags(table)
    ok = flags["evaluated"]
    out: dict[str, Any] = {"runs": table.num_rows, "evaluated": int(ok.sum()),
                           "errors": int((~ok).sum())}
    probs = {name: _probability(flags[name][ok]) for name in _CRITERIA if name in flags}
    out["probabilities"] = probs
    out["failure_definition"] = ("failed = the linear check fails or the simulation diverges"
                                 if "check_failed" in flags else "failed = the simulation diverges")
    quantiles = {}
    for name in [n for n in _metric_names() if n in table.column_names] + [
            n for n in table.column_names if n.endswith(("_gm_db", "_pm_deg", "_dm_s", "_lm_s"))]:
        x = _column(table, name).astype(float)[ok]
        x = x[np.isfinite(x)]
        if x.size:
            q = np.quantile(x, [0.05, 0.25, 0.5, 0.75, 0.95])
            quantiles[name] = {"n": int(x.size), "mean": float(x.mean()),
                               **{f"q{int(p * 100):02d}": float(v) for p, v in
                                  zip((0.05, 0.25, 0.5, 0.75, 0.95), q, strict=True)}}
    out["metric_quantiles"] = quantiles
    rankings = {}
    for name in _CRITERIA:
        flag = flags.get(name)
        if flag is None or not flag[ok].any() or flag[ok].all():
            continue  # every run in one class: nothing separates them
        ranking = [{"parameter": key, **r} for key in keys if key in table.column_names
                   for r in [_rank(_column(table, key)[ok], flag[ok])] if r is not None]
        rankings[name] = sorted(ranking, key=lambda r: -r["score"])
    out["rankings"] = rankings
    out["ranking_method"] = RANKING_METHOD
    criterion = next((c for c in ("failed", "unstable", "diverged") if c in rankings), None)
    out["ranking_criterion"] = criterion
    out["ranking"] = rankings.get(criterion, [])
    if criterion is None:
        out["ranking_note"] = "no ranking: under every criterion all runs are in one class"
    out["failure_by_parameter"] = {key: failure_by(table, key) for key in keys
                                   if key in table.column_names}
    out["margin_correlation"] = margin_correlation(table, keys)
    return out


def margin_correlation(table, keys: Sequence[str]) -> dict[str, dict[str, float]]:
    """Spearman rank correlation of each numeric sampled parameter with the sampled loop's worst
    phase margin and worst |gain margin| over the operating points (what moves the margins even
    when no run fails); empty without linear verdicts."""
    from scipy.stats import spearmanr

    ok = failure_flags(table)["evaluated"]
    targets = {}
    for what, suffix in (("sampled_pm_deg", "_sampled_pm_deg"), ("sampled_gm_db", "_sampled_gm_db")):
        cols = [n for n in table.column_names if n.endswith(suffix)]
        if cols:
            values = np.abs(np.column_stack([_column(table, c).astype(float) for c in cols]))
            with np.errstate(invalid="ignore"):
                targets[what] = np.nanmin(np.where(np.isnan(values), np.inf, values), axis=1)[ok]
    out: dict[str, dict[str, float]] = {}
    for key in keys:
        if key not in table.column_names:
            continue
        x = _column(table, key)[ok]
        if not all(isinstance(v, int | float) and not isinstance(v, bool) for v in x) \
                or len(set(x.tolist())) < 2:
            continue
        row = {}
        for what, y in targets.items():
            finite = np.isfinite(y)
            if finite.sum() > 2 and len(set(y[finite].tolist())) > 1:
                row[what] = float(spearmanr(x[finite].astype(float), y[finite]).statistic)
        if row:
            out[key] = row
    return out


def failure_by(table, key: str, *, bins: int = 4) -> list[dict[str, Any]]:
    """Failure counts per value of ``key`` (a choice: each value; numbers with more than ``bins``
    distinct values: ``bins`` equal-count bins), with Wilson intervals."""
    flags = failure_flags(table)
    ok = flags["evaluated"]
    values = _column(table, key)[ok]
    numeric = all(isinstance(v, int | float) and not isinstance(v, bool) for v in values)
    distinct = sorted(set(values.tolist()), key=lambda v: (str(type(v)), v))
    if numeric and len(distinct) > bins:
        x = values.astype(float)
        edges = np.quantile(x, np.linspace(0, 1, bins + 1))
        index = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, bins - 1)
        groups = [(f"[{edges[i]:.4g}, {edges[i + 1]:.4g}{']' if i == bins - 1 else ')'}",
                   index == i) for i in range(bins)]
    else:
        groups = [(v, values == v) for v in distinct]
    out = []
    for label, mask in groups:
        row: dict[str, Any] = {"value": label, "runs": int(mask.sum())}
        for name in _CRITERIA:
            if name in flags:
                k = int(flags[name][ok][mask].sum())
                row[name] = k
                row[f"{name}_ci95"] = list(wilson_interval(k, int(mask.sum())))
        out.append(row)
    return out


@dataclass(frozen=True)
class RobustnessResult:
    """A finished study: the batch, its report (what ``robustness.json`` holds) and the files
    written (``out_dir`` of :func:`run_robustness`; none without)."""

    batch: BatchResult
    report: dict[str, Any]
    paths: tuple[Path, ...] = ()

    @property
    def failure_probability(self) -> float:
        """P(failed): the check fails or the simulation diverges (NaN: no run evaluated)."""
        return self.report["probabilities"]["failed"]["probability"]

    def _repr_html_(self) -> str:
        """The probabilities first, then the metrics' histograms (as ``report.html``)."""
        from flexdesign.htmlreport import result_html
        from flexdesign.htmlview import figure

        fig = figure(metric_histograms_plot(self.batch.table), alt="histograms of the metrics "
                     "over the runs", caption="the metrics over the uncertainty runs")
        return result_html("robustness", self.report, figures=[fig], title="RobustnessResult")

    def summary(self) -> str:
        """Readable summary: runs evaluated, each probability with its 95 % interval, the five
        most influential parameters."""
        r = self.report
        lines = [f"{r['evaluated']} of {r['runs']} runs evaluated ({r['errors']} could not be)"]
        for name, p in r["probabilities"].items():
            lo, hi = p["ci95"]
            lines.append(f"  P({name}) = {p['probability']:.3f}  ({p['count']}/{p['runs']}; 95 % "
                         f"Wilson {lo:.3f}-{hi:.3f})")
        d = r.get("design")
        if d and (d["fixed"] or d["basis"] == "own"):
            lines.append(f"  design: {d['basis']} ({len(d['fixed'])} designed value(s) of "
                         f"{d['law']!r} designed once on the nominal plant and held fixed on "
                         "every draw)" if d["basis"] == "nominal" else
                         f"  design: own (each run's {d['law']!r} designed on its drawn plant)")
        if r["ranking"]:
            lines.append(f"  parameters by influence on '{r['ranking_criterion']}' "
                         "(KS / total-variation distance):")
            lines += [f"    {x['parameter']:<34} {x['score']:.3f}" for x in r["ranking"][:5]]
        b = self.batch
        lines.append(f"{b.chunks_computed} chunk(s) computed, {b.chunks_reused} reused; "
                     f"{b.wall_time_s:.1f} s")
        return "\n".join(lines)


#: The study's name (its folder's ``study.json`` and the command that resumes it).
STUDY = "robustness"


def run_robustness(base: ParameterSet, spec: UncertaintySpec, *, duration: float = DURATION_S,
                   linear: LinearVerdicts | None = LinearVerdicts(), backend: Any = None,
                   out_dir: str | Path | None = None, resume: bool = False,
                   chunk_size: int | None = None, progress: bool | None = None,
                   inputs: Mapping[str, Any] | None = None,
                   design: str = "nominal", outputs: bool = True) -> RobustnessResult:
    """Run the study (see the module docstring) and, with ``out_dir``, write its outputs.

    Parameters
    ----------
    base : ParameterSet
        The gain set and nominal plant.
    spec : UncertaintySpec
        What varies, the run count and the master seed.
    duration : float
        Simulated time per run, s.
    linear : LinearVerdicts or None
        The linear check per run (None: simulation only).
    backend : flexdesign.batch backend, optional
        Serial (default), local processes or Dask.
    out_dir : path, optional
        The study folder: ``study.json``, the chunk parts, ``runs.parquet``,
        ``robustness.json`` and the plots.
    resume : bool
        Continue an interrupted study in ``out_dir`` (its finished chunks are reused).
    chunk_size : int, optional
        Runs per task (default: :func:`flexdesign.study.chunk_size`).
    inputs : mapping, optional
        What the caller started the study with, kept in ``study.json`` (the command line keeps
        its options there, so that ``--resume DIR`` needs nothing else).
    design : {"nominal", "own"}
        What each run's law is designed on: the nominal parameter set, held fixed on the drawn
        plant (default; module docstring), or the run's own (the controller knows the drawn
        plant: an optimistic bound, what the study did before the design basis existed).
    outputs : bool
        False: ``out_dir`` holds only the batch's chunk parts (no ``study.json``, no outputs),
        for a study that keeps its own folder around this one (``flexdesign compare``).
    """
    summary = design_summary(base, design=design)  # also checks the design (before any run)
    folder = None if out_dir is None or not outputs else StudyFolder(out_dir, STUDY)
    if folder is not None:
        if resume:
            folder.inputs()  # a robustness study is there
        else:
            folder.start(inputs)
    options = BatchOptions(duration=duration, chunk_size=chunk_size, design=design)
    batch = run_batch(base, spec.runs_overrides(), options=options,
                      evaluators=() if linear is None else (linear,), backend=backend,
                      out_dir=out_dir, resume=resume, progress=progress)
    report = summarise(batch.table, spec.keys)
    report["spec"] = spec.as_dict()
    report["base"] = base.name
    report["duration_s"] = float(duration)
    report["design"] = summary
    report["linear_check"] = None if linear is None else {
        "min_phase_margin_deg": linear.min_phase_margin_deg,
        "min_gain_margin_db": linear.min_gain_margin_db, "delay_samples": linear.delay_samples,
        "modes": linear.modes, "max_modes": linear.max_modes}
    report["time_per_run_s"] = _time_split(batch)
    result = RobustnessResult(batch=batch, report=report)
    if folder is not None:
        result = replace(result, paths=tuple(write_robustness(result, folder.path)))
    return result


def _time_split(batch: BatchResult) -> dict[str, float]:
    t = batch.timings
    out = {name.removeprefix("time_").removesuffix("_s"): float(np.mean(t.column(name).to_numpy()))
           for name in t.column_names if name != "run"}
    out["wall_per_run"] = batch.wall_time_s / max(1, batch.table.num_rows)
    return out


def write_robustness(result: RobustnessResult, out_dir: str | Path) -> list[Path]:
    """Write ``runs.parquet``, ``robustness.json`` and the plots into ``out_dir`` (each whole)."""
    import io

    import pyarrow.parquet as pq

    from flexdesign.plots import save_figure

    folder = StudyFolder(out_dir, STUDY)
    out_dir = folder.path
    buf = io.BytesIO()
    pq.write_table(result.batch.table, buf)
    paths = [folder.write("runs.parquet", buf.getvalue())]
    paths.append(folder.write_json("robustness.json", result.report))
    table, summary = result.batch.table, result.report
    paths.append(save_figure(metric_histograms_plot(table), out_dir / "metric_histograms.png"))
    top = [r["parameter"] for r in summary["ranking"][:2]]
    criterion = summary["ranking_criterion"]
    if top:
        paths.append(save_figure(parameter_scatter_plot(table, top, criterion=criterion),
                                 out_dir / "top_parameters.png"))
    if len(top) == 2:
        region = failure_region(table, top[0], top[1], criterion=criterion)
        paths.append(save_figure(failure_region_plot(region), out_dir / "failure_region.png"))
    return paths


# -- plots ---------------------------------------------------------------------------------------

def _axis_values(values: np.ndarray) -> tuple[np.ndarray, list[str] | None]:
    """Numbers as they are; categories as 0, 1, ... with their labels."""
    if all(isinstance(v, int | float) and not isinstance(v, bool) for v in values):
        return values.astype(float), None
    cats = sorted(set(values.tolist()), key=str)
    return np.array([cats.index(v) for v in values], dtype=float), [str(c) for c in cats]


def metric_histograms_plot(table):
    """Histogram of each simulation metric (diverged runs have none)."""
    import matplotlib.pyplot as plt

    names = [n for n in _metric_names() if n in table.column_names]
    cols = 3
    rows = max(1, -(-len(names) // cols))
    fig, axes = plt.subplots(rows, cols, figsize=(12, 2.6 * rows), squeeze=False)
    units = {f.name: (f.metadata or {}).get(b"unit", b"").decode() for f in table.schema}
    for ax, name in zip(axes.flat, names, strict=False):
        x = _column(table, name).astype(float)
        x = x[np.isfinite(x)]
        if x.size:
            ax.hist(x, bins=min(40, max(5, x.size // 5)), color="tab:blue", alpha=0.8)
        ax.set_title(f"{name} [{units.get(name, '')}]", fontsize=9)
    for ax in list(axes.flat)[len(names):]:
        ax.axis("off")
    fig.tight_layout()
    return fig


def parameter_scatter_plot(table, keys: Sequence[str], *, criterion: str = "failed"):
    """The one or two top-ranked parameters against each other (or against the run index),
    coloured by pass/fail under ``criterion`` (a key of :func:`failure_flags`; categories
    jittered)."""
    import matplotlib.pyplot as plt

    flags = failure_flags(table)
    ok = flags["evaluated"]
    rng = np.random.default_rng(0)
    axes_data = []
    for key in keys[:2]:
        x, labels = _axis_values(_column(table, key)[ok])
        if labels is not None:
            x = x + rng.uniform(-0.15, 0.15, x.size)
        axes_data.append((key, x, labels))
    if len(axes_data) == 1:
        axes_data.append(("run", _column(table, "run")[ok].astype(float), None))
    fig, ax = plt.subplots(figsize=(6, 4.5))
    failed = flags[criterion][ok]
    (kx, x, lx), (ky, y, ly) = axes_data
    ax.scatter(x[~failed], y[~failed], s=10, c="tab:green", label="pass")
    ax.scatter(x[failed], y[failed], s=10, c="tab:red", label="fail")
    for setter, labels in ((ax.set_xticks, lx), (ax.set_yticks, ly)):
        if labels is not None:
            setter(range(len(labels)), labels)
    ax.set_xlabel(kx)
    ax.set_ylabel(ky)
    ax.legend()
    ax.set_title(f"top-ranked parameters, red: {criterion}")
    fig.tight_layout()
    return fig


@dataclass(frozen=True)
class FailureRegion:
    """Failure fraction on a grid of two parameters (``rate[i, j]``: bin i of x, bin j of y)."""

    criterion: str
    x_key: str
    y_key: str
    x_edges: np.ndarray
    y_edges: np.ndarray
    rate: np.ndarray
    count: np.ndarray
    x_labels: list[str] | None
    y_labels: list[str] | None


def failure_region(table, x_key: str, y_key: str, *, bins: int = 8,
                   criterion: str = "failed") -> FailureRegion:
    """Fraction of runs failing ``criterion`` per bin of two parameters (categories: one bin
    each)."""
    flags = failure_flags(table)
    ok = flags["evaluated"]
    x, lx = _axis_values(_column(table, x_key)[ok])
    y, ly = _axis_values(_column(table, y_key)[ok])

    def edges(v: np.ndarray, labels: list[str] | None) -> np.ndarray:
        if labels is not None:
            return np.arange(len(labels) + 1) - 0.5
        distinct = np.unique(v)
        if distinct.size <= bins:  # a choice of numbers: one bin per value
            mid = (distinct[1:] + distinct[:-1]) / 2
            pad = (distinct[-1] - distinct[0]) / 10 or 0.5
            return np.concatenate([[distinct[0] - pad], mid, [distinct[-1] + pad]])
        return np.linspace(v.min(), v.max(), bins + 1)

    xe, ye = edges(x, lx), edges(y, ly)
    count, _, _ = np.histogram2d(x, y, bins=[xe, ye])
    bad = flags[criterion][ok]
    fails, _, _ = np.histogram2d(x[bad], y[bad], bins=[xe, ye])
    with np.errstate(invalid="ignore", divide="ignore"):
        rate = np.where(count > 0, fails / count, np.nan)
    return FailureRegion(criterion, x_key, y_key, xe, ye, rate, count, lx, ly)


def failure_region_plot(region: FailureRegion):
    """Failure fraction per bin of the two most influential parameters (grey: no runs)."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 5))
    mesh = ax.pcolormesh(region.x_edges, region.y_edges, np.ma.masked_invalid(region.rate.T),
                         cmap="RdYlGn_r", vmin=0.0, vmax=1.0)
    ax.set_facecolor("0.85")
    fig.colorbar(mesh, ax=ax, label=f"fraction of runs: {region.criterion}")
    for setter, labels in ((ax.set_xticks, region.x_labels), (ax.set_yticks, region.y_labels)):
        if labels is not None:
            setter(range(len(labels)), labels)
    ax.set_xlabel(region.x_key)
    ax.set_ylabel(region.y_key)
    ax.set_title("failure region")
    fig.tight_layout()
    return fig
