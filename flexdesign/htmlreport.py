"""``report.html``: a result folder as one page a person reads.

Every command that writes a folder (``run``, ``reproduce``, ``check``, ``analyze``,
``robustness``, ``tune``, ``compare``, ``identify``, ``verify``) ends with
:func:`write_report`, and ``flexdesign report DIR`` calls it on a folder written before (or by
a script): the page is built from the folder's files alone, so an old folder gets one too.

The page is one self-contained file (figures embedded as PNG ``data:`` URIs; no script, no
network) rendered from the package's Jinja2 templates (:mod:`flexdesign.htmlview`, the same
templates the results' ``_repr_html_`` uses).  In order: the verdicts (what the folder's kind
decides: the check's pass or fail, a study's failure probability, the paper's claims about its
Figure 3 on a reproduction, ...), then the kind's tables and figures with their captions and alt
texts, then every other field of its JSON files as tables (generically: a field a writer adds
shows up without a template edit), links to the files and folders it names, and how it was run:
the command line, the versions, the effective configuration with the ``ASSUMED`` keys marked.

What the page cannot find in the folder's own files, the command line and the configuration,
:func:`write_report` records in ``provenance.json`` (:data:`PROVENANCE`) when the caller gives
them; without it the page says they were not recorded.
"""

from __future__ import annotations

import json
import platform
import shlex
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from importlib import metadata
from pathlib import Path
from typing import Any

from .errors import ParameterError
from .figure3 import PANELS, claim_verdicts
from .files import write_atomic, write_json
from .htmlview import (
    Figure,
    Section,
    Table,
    Verdict,
    figure,
    format_value,
    json_tables,
    render,
    repr_html,
    section,
    table,
    transposed,
)
from .metrics import METRICS
from .params import ParameterSet, effective_config

__all__ = ["KINDS", "PROVENANCE", "REPORT", "Kind", "folder_kind", "report_html", "result_html",
           "write_report"]

#: The page's file name in its folder.
REPORT = "report.html"
#: The command line, versions and effective configuration of the command that wrote a folder.
PROVENANCE = "provenance.json"
#: The distributions whose versions a page names.
_VERSIONS = ("flexdesign", "numpy", "scipy", "casadi", "control", "fmpy", "matplotlib")
#: Files never linked from a page (the page itself and the study's bookkeeping).
_NOT_LISTED = {REPORT, PROVENANCE}

#: Caption of every figure a command writes (by file name); alt texts are built from them.
CAPTIONS: dict[str, str] = {
    "figure3.png": "The reproduction in the layout of the paper's Figure 3: (a) trajectory "
                   "tracking, (b) tracking error, (c) control signal, (d) bending curvature at the "
                   "root, (e) friction estimates, (f) dynamical estimates, for the paper's law",
    "comparison.png": "The paper's law and its baselines (no friction compensation; no filter "
                      "(24)) on the same arm: tracking error, control signal and root curvature",
    "run.png": "The configured law's run in the layout of Figure 3: tracking (hub and tip), "
               "errors, voltage, root curvature and estimates",
    "shaper_sensitivity.png": "Residual vibration of the shaped reference against the error of "
                              "the mode frequency it was designed for",
    "bode_loop.png": "Bode plot of the loop broken at the plant input, at each operating point",
    "bode_filter.png": "Bode plot of the filter (24) of the paper's law",
    "pole_map.png": "Closed-loop poles of the linearised loop (continuous and sampled)",
    "root_locus_k_m.png": "Root locus of the loop against the gain k_m",
    "spillover.png": "Spillover: the check's figures against the number of modes N",
    "convergence.png": "Convergence of the check's margins in the number of modes N (or, for "
                       "tune, the best objective against the evaluations)",
    "gain_map_k_k_m.png": "Gain map: the check's verdict over the gains k and k_m",
    "gain_map_k_D_T.png": "Gain map: the check's verdict over the gains k_D and T",
    "metric_histograms.png": "Histograms of the metrics over the uncertainty runs",
    "top_parameters.png": "The metrics against the parameters that separate failing from passing "
                          "runs most",
    "failure_region.png": "Failure rate over the two most influential parameters",
    "tracking.png": "Tracking of the tuned gains against the starting gains",
    "pareto.png": "Tuning: the objectives of the evaluated gain sets (Pareto front)",
    "compare.png": "The compared laws' nominal runs: tracking error, voltage and tip",
    "fit.png": "Identification: the logs against the identified model's simulation",
    "whiteness.png": "Identification: autocorrelation of the residuals (whiteness)",
}


@dataclass(frozen=True)
class Kind:
    """A kind of result folder: the file that marks it, its page's title and description, and
    ``sections(doc, folder)``, its own sections (``doc``: the marker file's JSON; ``folder`` None
    for a result in memory, whose figures the caller gives), verdicts first."""

    name: str
    marker: str
    title: str
    description: str
    sections: Callable[[Path, dict], list[Section]]


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text("utf-8"))
    except (OSError, ValueError) as exc:
        raise ParameterError(f"{path}: not readable as JSON ({exc})") from None


def _figures(folder: Path | None, names: Sequence[str] | None = None) -> list[Figure]:
    """The folder's PNG figures (``names`` in that order, else every PNG), with their captions
    (none without a folder: a result in memory)."""
    if folder is None:
        return []
    paths = ([folder / n for n in names if (folder / n).is_file()] if names is not None
             else sorted(folder.glob("*.png")))
    out = []
    for path in paths:
        caption = CAPTIONS.get(path.name, path.stem.replace("_", " "))
        out.append(figure(path, alt=f"{caption} ({path.name})", caption=caption))
    return out


def _metric_rows(controllers: Mapping[str, Mapping[str, Any]]) -> Table:
    """One row per reported metric, one column per controller: its worst value (the figure the
    summary prints), with unit and description from :data:`flexdesign.metrics.METRICS`."""
    rows = []
    for m in METRICS.values():
        if not any(m.name in c for c in controllers.values()):
            continue
        row = {"metric": m.name, "unit": m.unit, "what": m.description}
        for law, values in controllers.items():
            v = values.get(m.name)
            row[law] = None if v is None else m.worst(v)
        rows.append(row)
    return table(rows, caption="metrics (the worst value over the moves or dwells)")


def _estimates(controllers: Mapping[str, Mapping[str, Any]]) -> list[Table]:
    found = {law: c["final_estimates"] for law, c in controllers.items() if c.get("final_estimates")}
    return [table([{"": law, **v} for law, v in found.items()],
                  caption="estimates at the end of the run")] if found else []


def _run_sections(doc: dict, folder: Path | None) -> list[Section]:
    controllers = doc.get("controllers", {})
    law = doc.get("law", next(iter(controllers), "?"))
    head = section("Verdict", verdicts=[Verdict(None, f"{law}: {format_value(doc.get('duration_s'))} s "
                                        f"simulated at {format_value(doc.get('sample_rate_hz'))} Hz "
                                        f"with N = {doc.get('modes')} modes, no divergence")])
    return [head, section("Metrics", tables=[_metric_rows(controllers), *_estimates(controllers)]),
            section("Figures", figures=_figures(folder)),
            section("Settings", tables=json_tables(doc, skip=("controllers",)))]


def _reproduce_sections(doc: dict, folder: Path | None) -> list[Section]:
    claims = claim_verdicts(doc)
    said = {True: "reproduced", False: "NOT reproduced", None: "not decidable"}
    verdicts = [Verdict(c.holds, f"Figure 3({c.claim.panels}), the paper: {c.claim.statement} -- "
                        f"{said[c.holds]} ({c.figures})") for c in claims]
    paper = Table(("panel", "the paper's caption"), tuple((f"({k})", text) for k, text in PANELS),
                  "the paper's Figure 3: Experimental results (the rig)")
    rules = table([{"panel": c.claim.panels, "the paper says": c.claim.statement,
                    "rule on the reproduction": c.claim.rule, "figures": c.figures,
                    "verdict": said[c.holds]}
                   for c in claims], caption="the text's statements about Figure 3, checked")
    controllers = doc.get("controllers", {})
    return [section("Verdicts: the paper's claims about Figure 3", id="verdicts", verdicts=verdicts),
            section("Figure 3: the paper and the reproduction", id="figure-3", tables=[paper, rules],
                    figures=_figures(folder, ["figure3.png"]), figures_beside=True,
                    note="The paper's figure shows the rig's measurements; its image is not shipped "
                         "(the text keeps only its caption and what the text says about it), so "
                         "the page sets the caption and the statements beside the reproduction."),
            section("Metrics", tables=[_metric_rows(controllers), *_estimates(controllers)]),
            section("Figures", figures=_figures(folder, ["comparison.png", "shaper_sensitivity.png"])),
            section("Settings", tables=json_tables(doc, skip=("controllers",)))]


def _check_verdicts(check: Mapping[str, Any]) -> list[Verdict]:
    converged = {True: "converged", False: "NOT converged", None: "fixed N"}[check.get("converged")]
    head = Verdict(bool(check.get("passed")), f"stability check at N = {check.get('modes_used')} "
                   f"assumed modes ({converged}; phase margin >= "
                   f"{format_value(check.get('min_phase_margin_deg'))} deg, gain margin >= "
                   f"{format_value(check.get('min_gain_margin_db'))} dB, "
                   f"{check.get('delay_samples')}-sample delay)")
    return [head, *(Verdict(False, f) for f in check.get("failures", []))]


def _check_sections(doc: dict, folder: Path | None) -> list[Section]:
    check = doc.get("check", {})
    out = [section("Verdict", verdicts=_check_verdicts(check),
                   tables=[table(check.get("verdicts", []), caption="each loop at the N used")])]
    rows = [{"N": r.get("modes"), "f_N Hz": r.get("highest_mode_hz"), **loop}
            for r in doc.get("convergence", {}).get("rows", []) for loop in r.get("loops", [])]
    if rows:
        out.append(section("Convergence in the number of modes", tables=[table(rows)],
                           note=doc["convergence"].get("rule", "")))
    if figures := _figures(folder):
        out.append(section("Figures", figures=figures))
    rest = json_tables(doc, skip=("check", "convergence"))
    return out + ([section("Details", tables=rest)] if rest else [])


def _probability_verdicts(probabilities: Mapping[str, Any]) -> list[Verdict]:
    out = []
    for name, p in probabilities.items():
        if isinstance(p, Mapping) and "probability" in p:
            lo, hi = (p.get("ci95") or [None, None])[:2]
            out.append(Verdict(None, f"P({name.replace('_', ' ')}) = {format_value(p['probability'])} "
                               f"({p.get('count')} of {p.get('runs')} runs; 95 % interval "
                               f"{format_value(lo)} .. {format_value(hi)})"))
    return out


def _robustness_sections(doc: dict, folder: Path | None) -> list[Section]:
    verdicts = [Verdict(doc.get("errors", 0) == 0, f"{doc.get('evaluated')} of {doc.get('runs')} "
                        f"runs evaluated, {doc.get('errors', 0)} errors"),
                *_probability_verdicts(doc.get("probabilities", {}))]
    return [section("Verdicts", verdicts=verdicts, note=doc.get("failure_definition", "")),
            section("Figures", figures=_figures(folder)),
            section("Details", tables=json_tables(doc, skip=("probabilities",)))]


def _compare_sections(doc: dict, folder: Path | None) -> list[Section]:
    laws = doc.get("laws", [])
    verdicts = [Verdict(row.get("check_passed"), f"{row.get('label')}: check "
                        f"{'passes' if row.get('check_passed') else 'fails'} at N = "
                        f"{row.get('check_modes')}"
                        + ("" if row.get("check_converged") else " (not converged)")
                        + "".join(f"; P({k}) {format_value(v.get('probability'))}"
                                  for k, v in row.items() if isinstance(v, Mapping) and "probability" in v))
                for row in laws]
    return [section("Verdicts", verdicts=verdicts),
            section("The laws side by side",
                    tables=[transposed(laws, by="label", caption="one column per law")],
                    figures=_figures(folder)),
            section("Details", tables=json_tables(doc, skip=("laws",)))]


def _tune_sections(doc: dict, folder: Path | None) -> list[Section]:
    final = doc.get("final")
    verdicts = [Verdict(final is not None, "tuned: a gain set met every constraint on every scenario"
                        + (f" (improvement {format_value(doc.get('improvement'))})" if final else "")
                        if final is not None else "no gain set met every constraint on every scenario "
                        "within the budget, the start included")]
    links = [(n, n) for n in ("tuned.toml", "uncertainty.toml") if folder and (folder / n).is_file()]
    variables = doc.get("variables", {})
    tables = [table([{"variable": k, **v} for k, v in variables.items()],
                    caption="the tuned variables")] if variables else []
    return [section("Verdict", verdicts=verdicts, tables=tables, links=links),
            section("Figures", figures=_figures(folder)),
            section("Details", tables=json_tables(doc, skip=("variables",)))]


def _identify_sections(doc: dict, folder: Path | None) -> list[Section]:
    keys = doc.get("keys", {})
    unidentifiable = set(doc.get("unidentifiable", []))
    verdicts = [Verdict(k not in unidentifiable, f"{k} = {format_value(e.get('estimate'))} +- "
                        f"{format_value(e.get('standard_error'))} {e.get('unit', '')}"
                        + (" UNIDENTIFIABLE" if k in unidentifiable else ""))
                for k, e in keys.items() if isinstance(e, Mapping)]
    verdicts += [Verdict(bool(w.get("white")), f"residuals of {c}: "
                         + ("white" if w.get("white") else "NOT white")
                         + f" (p = {format_value(w.get('p_value'))})")
                 for c, w in doc.get("whiteness", {}).items() if isinstance(w, Mapping) and w.get("counts")]
    links = [("identified.toml", "identified.toml")] if folder and (folder / "identified.toml").is_file() \
        else []
    return [section("Verdicts", verdicts=verdicts, links=links),
            section("Figures", figures=_figures(folder)),
            section("Details", tables=json_tables(doc))]


def _verify_sections(doc: Any, folder: Path | None) -> list[Section]:
    from .derivation.result import proof_sections

    return proof_sections(doc if isinstance(doc, list) else doc.get("checks", []))


#: The kinds of result folder, found by their marker file (the first that is there).
KINDS: tuple[Kind, ...] = (
    Kind("reproduce", "figure3.png", "flexdesign reproduce: the paper's experiment",
         "The paper's law and its two baselines on the paper's 30 s trajectory.",
         _reproduce_sections),
    Kind("run", "metrics.json", "flexdesign run", "One law's run on the configured reference.",
         _run_sections),
    Kind("analyze", "analysis.json", "flexdesign analyze: linear analysis",
         "Margins, poles, filter, noise, spillover, gain maps and the check's verdict.",
         _check_sections),
    Kind("check", "check.json", "flexdesign check: stability check",
         "The linearised loop at the operating points, converged in the number of modes.",
         _check_sections),
    Kind("robustness", "robustness.json", "flexdesign robustness: Monte Carlo study",
         "The gain set over draws of the uncertainty spec.", _robustness_sections),
    Kind("tune", "tune_report.json", "flexdesign tune: gain tuning",
         "CMA-ES over the gains: pass the check on every scenario, least worst-case error.",
         _tune_sections),
    Kind("compare", "compare.json", "flexdesign compare: laws on the same arm",
         "Nominal runs, converged checks and, with an uncertainty spec, failure probabilities.",
         _compare_sections),
    Kind("identify", "identify.json", "flexdesign identify: grey-box estimation",
         "Model keys estimated from rig logs, with standard errors, fit and whiteness.",
         _identify_sections),
    Kind("verify", "proof_report.json", "flexdesign verify: the paper's derivation and proof",
         "Every check of the theory layer, machine-checked.", _verify_sections),
)


#: Sections a notebook's repr leaves out (the page shows them): it is a compact view.
_NOT_IN_REPR = ("Details", "Settings")


def result_html(kind: str, doc: Any, *, figures: Sequence[Figure] = (), title: str = "") -> str:
    """The ``_repr_html_`` of a result in memory: what the page of a ``kind`` folder (a name of
    :data:`KINDS`) shows first, built from ``doc`` (what the folder's JSON would hold) by the same
    sections and templates, without its details; ``figures`` (one where it helps) after them."""
    found = next(k for k in KINDS if k.name == kind)
    sections = [s for s in found.sections(doc, None) if s.title not in _NOT_IN_REPR]
    sections = [s for s in sections if s.verdicts or s.tables or s.links]
    if figures:
        sections.append(section("", id="figure", figures=figures))
    return repr_html(title or found.title, sections)


def folder_kind(folder: str | Path) -> Kind:
    """The kind of result folder ``folder`` is (:data:`KINDS`).

    Raises
    ------
    ParameterError
        The folder does not exist, or holds none of the kinds' marker files.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise ParameterError(f"{folder}: not a folder (give a result folder of flexdesign)")
    for kind in KINDS:
        if (folder / kind.marker).is_file() and (kind.name != "reproduce"
                                                  or (folder / "comparison.png").is_file()):
            return kind
    markers = ", ".join(k.marker for k in KINDS if k.name != "reproduce")
    raise ParameterError(f"{folder}: not a result folder of flexdesign (none of {markers} in it)")


def _links(folder: Path) -> list[tuple[str, str]]:
    """Links to what the folder names: the files a study's inputs give and the result folders
    inside it (each with its own page)."""
    out = []
    study = folder / "study.json"
    if study.is_file():
        inputs = _read_json(study).get("inputs", {})
        for key, value in inputs.items():
            for text in value if isinstance(value, list) else [value]:
                path = Path(str(text).partition("+")[0]) if isinstance(text, str) else None
                if path is not None and path.suffix == ".toml" and path.is_file():
                    out.append((path.resolve().as_uri(), f"{key}: {path.name}"))
    for sub in sorted(p for p in folder.rglob(REPORT) if p.parent != folder):
        out.append((sub.relative_to(folder).as_posix(), f"report of {sub.parent.relative_to(folder)}"))
    return out


def _versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for name in _VERSIONS:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
    return out


def report_html(folder: str | Path) -> str:
    """The page of the result folder ``folder``, from its files (see the module docstring)."""
    folder = Path(folder)
    kind = folder_kind(folder)
    doc = _read_json(folder / kind.marker) if kind.marker.endswith(".json") else \
        _read_json(folder / "metrics.json")
    prov = _read_json(folder / PROVENANCE) if (folder / PROVENANCE).is_file() else {}
    sections = kind.sections(doc, folder)
    if links := _links(folder):
        sections.append(section("Linked", links=links))
    files = sorted(p.name + ("/" if p.is_dir() else "") for p in folder.iterdir()
                   if p.name not in _NOT_LISTED and not p.name.startswith("."))
    return render(REPORT + ".j2", title=kind.title, description=kind.description, sections=sections,
                  command=prov.get("command", ""), written=prov.get("written", ""),
                  versions=prov.get("versions", {}), config=prov.get("config", []),
                  folder=str(folder.resolve()), files=files, version=_versions().get("flexdesign", ""))


def write_report(folder: str | Path, *, command: Sequence[str] | None = None,
                 params: ParameterSet | None = None) -> Path:
    """Write ``report.html`` into the result folder ``folder`` (whole) and return its path.

    Parameters
    ----------
    command : sequence of str, optional
        The command line that wrote the folder (``["flexdesign", "run", ...]``).
    params : ParameterSet, optional
        The parameter set it ran with.  With either, ``provenance.json`` is written first: the
        command line, the time, the versions and :func:`flexdesign.params.effective_config`.
        Without both, the page uses the ``provenance.json`` already in the folder, if any.

    Raises
    ------
    ParameterError
        ``folder`` is not a result folder (:func:`folder_kind`) or a JSON file in it is unreadable.
    """
    folder = Path(folder)
    folder_kind(folder)  # refuse before writing anything
    if command is not None or params is not None:
        write_json(folder / PROVENANCE, {
            "command": "" if command is None else shlex.join(command),
            "written": datetime.now(UTC).isoformat(timespec="seconds"),
            "versions": _versions(),
            "config": [] if params is None else effective_config(params)})
    return write_atomic(folder / REPORT, report_html(folder).encode("utf-8"))
