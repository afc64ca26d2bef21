"""``flexdesign compare``: several laws on the same arm, trajectory, sensors and uncertainty.

Each item of a comparison is a law with its keys and, optionally, a shaper of the reference:

- ``NAME`` -- a built-in law (or ``file.py:Class``) at its defaults;
- ``FILE.toml`` -- the ``[controller]`` section of a config (a tuned gain set, say), read
  relative to that file;
- either with ``+SHAPER`` (``lqg+zvd``): the reference shaped by ZV, ZVD or EI, designed from the
  item's own loop or run (``trajectory.shaper_mode``,
  :func:`flexdesign.analysis.shaping.resolve_shaper`).  Unless the base configuration sets the design mode,
  the shaper is designed in both of :data:`~flexdesign.analysis.shaping.SHAPER_MODES` as well
  (:func:`~flexdesign.analysis.shaping.shaper_designs`) and each design's nominal run is reported
  (``shaper_designs`` of the row: its frequency, damping and tip residual; the second table of
  ``compare.md``), so that the two designs are seen side by side for every law.

Everything else -- plant, link, friction, sensors, trajectory -- is the base configuration's, so
the laws face the same arm.  For each item the study reports what the law's own commands report,
computed by the same functions: the nominal run of ``flexdesign run``
(:func:`flexdesign.experiment.run_law`: tracking and tip metrics, the voltage's peak, RMS, high-
frequency RMS and its energy, the integral of u^2), the converged check of ``flexdesign check``
(:func:`flexdesign.analysis.check.check_stability`: the smallest sampled GM, PM and DM over the
operating points), and under an uncertainty spec the study of ``flexdesign robustness``
(:func:`flexdesign.analysis.robustness.run_robustness`: P(check fails) and P(unstable) with 95 %
Wilson intervals), every law on the same draws of the plant.  A drawn plant is one the controller
does not know: each item's law is designed on the item's nominal parameter set (what its nominal
run and check use) and that design runs on every draw (:mod:`flexdesign.design`); each row's
``design`` says so, with the values held fixed.

Like the other studies, a comparison with an output folder keeps it as a study folder
(:class:`flexdesign.study.StudyFolder`: ``study.json``, the inputs it was started with) and stores
each law's uncertainty runs there as the batch engine finishes them (:data:`RUNS_DIR`); an
interrupted comparison continues with ``resume=True`` (``flexdesign compare --resume DIR``),
reusing every finished chunk of runs.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from flexdesign.controllers import law_for
from flexdesign.defaults import DURATION_S
from flexdesign.errors import SimulationDiverged
from flexdesign.experiment import run_law
from flexdesign.metrics import METRICS, Metric, worst_values
from flexdesign.params import ParameterSet, read_toml
from flexdesign.schema import check
from flexdesign.shaping import SHAPER, SHAPERS
from flexdesign.study import StudyFolder

from .check import check_stability
from .errors import AnalysisInputError
from .robustness import LinearVerdicts, run_robustness
from .shaping import SHAPER_MODES, resolve_shaper, shaper_designs

__all__ = ["STUDY", "RUNS_DIR", "CompareItem", "CompareResult", "compare_items", "run_compare",
           "compare_markdown",
           "compare_plot", "write_compare"]


@dataclass(frozen=True)
class CompareItem:
    """One law of a comparison: its label and its whole parameter set (the base's plant).

    The label is the config file's stem for a config (a gain set: two configs of one law are two
    items), the law's :attr:`~flexdesign.controllers.Law.name` for a law (``pd_strain``,
    ``my_law.py:MyLaw``: what ``flexdesign run`` names it), with ``+<shaper>`` when shaped."""

    label: str
    params: ParameterSet
    shaper: dict = field(default_factory=lambda: {"kind": "none"})
    designs: dict = field(default_factory=dict)


@dataclass(frozen=True)
class CompareResult:
    """A finished comparison: per item its row (``compare.json``), nominal runs and checks."""

    items: tuple[CompareItem, ...]
    rows: tuple[dict[str, Any], ...]
    runs: dict[str, Any]
    duration_s: float
    uncertainty: dict[str, Any] | None

    def summary(self) -> str:
        """The comparison table (:func:`compare_markdown`)."""
        return compare_markdown(self)

    def as_dict(self) -> dict[str, Any]:
        """What ``compare.json`` holds: the duration, the uncertainty runs, a row per law."""
        return {"duration_s": self.duration_s, "uncertainty": self.uncertainty,
                "laws": list(self.rows)}

    def _repr_html_(self) -> str:
        """Each law's verdict, the laws side by side and their runs (as ``report.html``)."""
        from flexdesign.htmlreport import result_html
        from flexdesign.htmlview import figure

        fig = figure(compare_plot(self), alt="the compared laws' nominal runs: tracking error, tip "
                     "deflection and voltage", caption="the nominal runs")
        return result_html("compare", self.as_dict(), figures=[fig], title="CompareResult")


def _item(base: ParameterSet, text: str, *, shaper: str | None,
          base_dir: Path | None) -> CompareItem:
    spec, plus, kind = text.strip().partition("+")
    kind = kind or shaper or "none"
    if plus and not kind:
        raise AnalysisInputError(f"--laws: {text!r}: give a shaper after '+' "
                                 f"({', '.join(SHAPERS[1:])})")
    check(f"--laws: {text!r}: shaper", SHAPER, kind, error=AnalysisInputError)
    if spec.endswith(".toml"):
        path = Path(spec) if Path(spec).is_absolute() else Path(base_dir or Path.cwd()) / spec
        table = read_toml(path, what="--laws", error=AnalysisInputError).get("controller", {})
        params = base.with_overrides({"controller": {"law": "adaptive"} | table},
                                     base_dir=path.parent)
        label = path.stem
    else:
        params = base.with_overrides({"controller": {"law": spec}}, base_dir=base_dir)
        label = law_for(params).name  # the law's name, as a run of it names it
    params = params.with_overrides({"trajectory": {"shaper": kind}})
    traj = params.trajectory
    designs = shaper_designs(params) if math.isnan(traj.shaper_frequency_hz) \
        and math.isnan(traj.shaper_damping) else {}
    params, info = resolve_shaper(params)
    return CompareItem(label=label + ("" if kind == "none" else f"+{kind}"), params=params,
                       shaper=info, designs=designs)


def compare_items(base: ParameterSet, laws: Sequence[str], *, shaper: str | None = None,
                  base_dir: str | Path | None = None) -> tuple[CompareItem, ...]:
    """The items of a comparison (module docstring) on ``base``'s plant.

    Raises
    ------
    AnalysisInputError
        An empty list, an unknown shaper, an unreadable file or a repeated label.
    """
    if not laws:
        raise AnalysisInputError("--laws: give at least one law")
    items = tuple(_item(base, text, shaper=shaper, base_dir=Path(base_dir) if base_dir else None)
                  for text in laws)
    labels = [i.label for i in items]
    twice = sorted({x for x in labels if labels.count(x) > 1})
    if twice:
        raise AnalysisInputError(f"--laws: {', '.join(twice)} given twice")
    return items


#: The order of the compared metrics' groups (:attr:`flexdesign.metrics.Metric.group`); a group
#: not named here comes last.
_GROUP_ORDER = ("tracking", "tip", "voltage")
#: How compare.md shows a value of each unit: (scale, unit shown, significant digits); other
#: units as they are, 4 digits.
_UNITS = {"rad": (1.0, "rad", 4), "m": (1e3, "mm", 3), "s": (1.0, "s", 3), "V": (1.0, "V", 3)}


def _compared() -> list[Metric]:
    """The metrics with a column in compare.md, their groups in :data:`_GROUP_ORDER`."""
    shown = [m for m in METRICS.values() if m.compare_label is not None]

    def rank(m: Metric) -> int:
        return _GROUP_ORDER.index(m.group) if m.group in _GROUP_ORDER else len(_GROUP_ORDER)

    return sorted(shown, key=rank)


def _shown(metric: Metric) -> tuple[float, str, int]:
    return _UNITS.get(metric.unit, (1.0, metric.unit, 4))


def _cell(metric: Metric, value: float | None) -> str:
    if value is None:
        return metric.unknown
    scale, _, digits = _shown(metric)
    return _fmt(value, scale, digits)


def _sampled_margins(check) -> dict[str, float | None]:
    rows = [v for v in check.verdicts if v.loop == "sampled"]

    def smallest(name: str, absolute: bool = False) -> float | None:
        vals = [getattr(v, name) for v in rows if getattr(v, name) is not None]
        vals = [abs(x) for x in vals] if absolute else vals
        return min(vals) if vals else None

    return {"sampled_gm_db": smallest("gain_margin_db", True),
            "sampled_pm_deg": smallest("phase_margin_deg"),
            "sampled_dm_s": smallest("delay_margin_s")}


_RESIDUAL = METRICS["tip_residual_vibration_m"]


def _designs(item: CompareItem, own_residual: float | None, duration: float) -> dict[str, dict]:
    """Each shaper design of ``item`` with its nominal run's tip residual (the item's own design:
    its run's)."""
    out = {}
    for mode, (params, info) in item.designs.items():
        if params is None:
            out[mode] = info
            continue
        t = params.trajectory
        entry = {"frequency_hz": t.shaper_frequency_hz, "damping": t.shaper_damping,
                 "source": info["source"]}
        if t == item.params.trajectory:
            entry["tip_residual_vibration_m"] = own_residual
        else:
            try:
                result = run_law(params, duration=duration, truncation=False)
            except SimulationDiverged as exc:
                out[mode] = {"error": f"the nominal run diverged ({exc})"}
                continue
            (run,) = result.runs.values()
            entry |= worst_values(run, params, (_RESIDUAL,))
        out[mode] = entry
    return out


def _row(item: CompareItem, run, check, robust: dict | None) -> dict[str, Any]:
    row: dict[str, Any] = {
        "label": item.label, "law": item.params.controller.law, "shaper": item.shaper,
        **worst_values(run, item.params, tuple(_compared())),
        "check_passed": check.passed, "check_modes": check.modes_used,
        "check_converged": check.converged, **_sampled_margins(check),
    }
    if robust is not None:
        probs = robust["probabilities"]
        row["p_check_fails"] = probs.get("check_failed")
        row["p_unstable"] = probs.get("unstable")
        row["runs"] = robust["runs"]
        row["design"] = robust["design"]
    return row


#: The study's name (its folder's ``study.json`` and the command that resumes it).
STUDY = "compare"
#: Folder of a comparison's folder that holds each law's uncertainty runs as the batch engine
#: stores them (``<k>_<label>/chunks``, :func:`flexdesign.batch.run_batch`): what a resumed
#: comparison reuses.
RUNS_DIR = "uncertainty_runs"
_STATE = "compare_state.json"  # the laws whose uncertainty runs have started


def _runs_dir(folder: Path, k: int, label: str) -> Path:
    return folder / RUNS_DIR / (f"{k + 1:02d}_" + re.sub(r"[^\w.+-]", "_", label))


def _started(folder: StudyFolder) -> set[str]:
    """The laws (their runs folders) whose uncertainty runs an interrupted comparison started."""
    try:
        started = json.loads((folder.path / _STATE).read_text("utf-8")).get("started", [])
    except (OSError, ValueError, AttributeError):
        return set()  # interrupted before the first law's runs
    return set(started)


def run_compare(base: ParameterSet, items: Sequence[CompareItem], *, duration: float = DURATION_S,
                uncertainty=None, linear: LinearVerdicts | None = None, backend: Any = None,
                progress: Callable[[str], None] | None = None, out_dir: str | Path | None = None,
                resume: bool = False, inputs: Mapping[str, Any] | None = None) -> CompareResult:
    """Run the comparison (module docstring).

    Parameters
    ----------
    base : ParameterSet
        The plant (and trajectory, sensors) every item runs on.
    items : sequence of CompareItem
        From :func:`compare_items`.
    duration : float
        Simulated time of the nominal runs and of each uncertainty run, s.
    uncertainty : flexdesign.uncertainty.UncertaintySpec, optional
        Draws of the plant, the same for every item.
    linear : LinearVerdicts, optional
        The check's criteria, of the nominal check and of the uncertainty runs (default: the
        check's defaults).
    backend
        Where the uncertainty runs go (serial by default; a process pool or Dask).
    progress : callable, optional
        Called with a line per step.
    out_dir : path, optional
        The study folder (:class:`flexdesign.study.StudyFolder`): ``study.json`` (``inputs``)
        and each law's uncertainty runs, stored as they finish (:data:`RUNS_DIR`).  The outputs
        are :func:`write_compare`'s.
    resume : bool
        Continue the interrupted comparison in ``out_dir``: the nominal runs and checks are
        computed again (seconds), the uncertainty runs that finished are reused.
    inputs : mapping, optional
        What the caller started the comparison with, kept in ``study.json`` (the command line
        keeps its options there, so that ``--resume DIR`` needs nothing else).
    """
    say = progress or (lambda _msg: None)
    crit = linear or LinearVerdicts()  # the check's criteria, nominal and per draw
    if resume and out_dir is None:
        raise AnalysisInputError("resume: needs the folder of the interrupted comparison")
    folder = None if out_dir is None else StudyFolder(out_dir, STUDY)
    started: set[str] = set()
    if folder is not None:
        if resume:
            folder.inputs()  # a comparison is there
            started = _started(folder)
        else:
            folder.start(inputs)
            folder.write_json(_STATE, {"started": []})
    rows, runs = [], {}
    for k, item in enumerate(items):
        say(f"{item.label}: nominal run and check")
        try:
            result = run_law(item.params, duration=duration, truncation=False,
                             shaper_source=item.shaper.get("source", "configured"))
        except SimulationDiverged as exc:
            raise AnalysisInputError(f"{item.label}: the nominal run diverged ({exc})") from None
        (run,) = result.runs.values()
        runs[item.label] = run
        check = check_stability(item.params, min_phase_margin_deg=crit.min_phase_margin_deg,
                                min_gain_margin_db=crit.min_gain_margin_db,
                                delay_samples=crit.delay_samples, max_modes=crit.max_modes)
        robust = None
        if uncertainty is not None:
            say(f"{item.label}: {uncertainty.runs} runs of the uncertainty spec")
            where = None if folder is None else _runs_dir(folder.path, k, item.label)
            again = where is not None and where.name in started and (where / "chunks").is_dir()
            if where is not None and not again:
                started.add(where.name)
                folder.write_json(_STATE, {"started": sorted(started)})
            study = run_robustness(item.params, uncertainty, duration=duration,
                                   linear=crit, backend=backend, out_dir=where, resume=again,
                                   outputs=False, progress=False)
            robust = study.report
            say(f"{item.label}: {study.batch.chunks_computed} chunk(s) computed, "
                f"{study.batch.chunks_reused} reused")
        row = _row(item, run, check, robust)
        if item.designs:
            say(f"{item.label}: the shaper designed from the loop and from the run")
            row["shaper_designs"] = _designs(item, row[_RESIDUAL.name], duration)
        rows.append(row)
    info = None if uncertainty is None else {"runs": uncertainty.runs, "seed": uncertainty.seed,
                                             "spec": uncertainty.as_dict()}
    return CompareResult(items=tuple(items), rows=tuple(rows), runs=runs,
                         duration_s=float(duration), uncertainty=info)


def _fmt(value: Any, scale: float = 1.0, digits: int = 4) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return f"{value * scale:.{digits}g}"


def _prob(p: dict | None) -> str:
    if not p:
        return "-"
    lo, hi = p["ci95"]
    return f"{p['probability']:.2f} [{lo:.2f}, {hi:.2f}]"


def compare_markdown(result: CompareResult) -> str:
    """The comparison as a Markdown table (``compare.md``)."""
    metrics = _compared()
    head = ["law", *(f"{m.compare_label} [{_shown(m)[1]}]" for m in metrics), "GM [dB]",
            "PM [deg]", "DM [ms]", "check"]
    uncertain = result.uncertainty is not None
    if uncertain:
        head += ["P(check fails) [95 %]", "P(unstable) [95 %]"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in result.rows:
        cells = [r["label"],
                 *(_cell(m, r[m.name]) for m in metrics),
                 _fmt(r["sampled_gm_db"], 1, 4), _fmt(r["sampled_pm_deg"], 1, 4),
                 _fmt(r["sampled_dm_s"], 1e3, 3),
                 ("pass" if r["check_passed"] else "FAIL") + f" (N = {r['check_modes']})"]
        if uncertain:
            cells += [_prob(r.get("p_check_fails")), _prob(r.get("p_unstable"))]
        lines.append("| " + " | ".join(cells) + " |")
    notes = [f"Nominal runs of {result.duration_s:g} s on the paper's trajectory; margins: the "
             "smallest over the operating points of the sampled loop of `flexdesign check` "
             "(converged in N)."]
    if uncertain:
        notes.append(f"Uncertainty: {result.uncertainty['runs']} draws (seed "
                     f"{result.uncertainty['seed']}), the same for every law; a law's designed "
                     "values are designed once on the nominal plant and held on every draw.")
    return "\n".join(lines) + "\n\n" + "\n".join(notes) + "\n" + _designs_markdown(result)


def _designs_markdown(result: CompareResult) -> str:
    """The table of each shaped item's shaper in both design modes ("" when none has them)."""
    rows = [r for r in result.rows if r.get("shaper_designs")]
    if not rows:
        return ""
    scale, unit, digits = _shown(_RESIDUAL)
    head = ["law"] + [f"{mode}: {x}" for mode in SHAPER_MODES
                      for x in ("f [Hz]", "damping", f"tip residual [{unit}]")]
    lines = ["", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [r["label"]]
        for mode in SHAPER_MODES:
            d = r["shaper_designs"].get(mode, {})
            if "error" in d:
                cells += ["-", "-", "none: " + d["error"].split(": ", 1)[-1]]
                continue
            cells += [_fmt(d.get("frequency_hz"), 1, 4), _fmt(d.get("damping"), 1, 3),
                      _fmt(d.get("tip_residual_vibration_m"), scale, digits)]
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", "Shaper designs: each shaped law's shaper designed on the least-damped flexible "
              "pole of its linearised loop (`loop`) and on its tip's ringing in the dwells of "
              "its unshaped nominal run (`residual`, `trajectory.shaper_mode`), and the tip "
              "residual of each design's nominal run."]
    return "\n".join(lines) + "\n"


def compare_plot(result: CompareResult):
    """Hub error, tip deflection and voltage of every law's nominal run, overlaid."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(12, 10), sharex=True, layout="constrained")
    n = len(result.runs)
    for k, (label, run) in enumerate(result.runs.items()):
        # each line its colour; later lines narrower so that none hides another
        style = dict(lw=1.6 - 1.0 * k / max(n - 1, 1), color=f"C{k}", label=label, alpha=0.9)
        axes[0].plot(run.t, run["e"], **style)
        axes[1].plot(run.t, 1e3 * run["w_tip"], **style)
        axes[2].plot(run.t, run["u"], **(style | {"lw": 0.5 + 0.5 * (n - k) / n, "alpha": 0.7}))
    axes[0].set_ylabel("hub error e [rad]")
    axes[1].set_ylabel("tip deflection w(l) [mm]")
    axes[2].set_ylabel("voltage u [V]")
    axes[2].set_xlabel("t [s]")
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right")
    fig.suptitle("laws compared on the same arm, trajectory, sensors and noise")
    return fig


def write_compare(result: CompareResult, out_dir: str | Path) -> list[Path]:
    """Write ``compare.json``, ``compare.md`` and ``compare.png`` into ``out_dir`` (each whole)."""
    from flexdesign.files import write_atomic, write_json
    from flexdesign.plots import save_figure

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = [write_json(out / "compare.json", result.as_dict()),
             write_atomic(out / "compare.md", compare_markdown(result).encode()),
             save_figure(compare_plot(result), out / "compare.png")]
    return paths
