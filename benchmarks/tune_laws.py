"""Benchmark: the default tune of every built-in law's default config and of a user's law.

For the paper's law at Table 2 (the preset), ``examples/controllers/pd_strain.toml``,
``examples/controllers/lqg.toml`` and ``examples/controllers/pid_notch.toml`` (a law a user
wrote), two measurements:

- **neighbours** (``--probe``): the start and each design variable alone one step either way
  (``--step`` in normalised coordinates; a choice: the next value), every one on the nominal
  plant and every scenario of the built-in spec; how many are feasible under the built-in limits
  (the check everywhere, no divergence), under the limits the built-in spec had before issue 27
  (also dwell error <= 0.01 rad, move error and voltage noise each <= the start's own on every
  scenario; ``pd_strain``: voltage noise <= 0.35 V instead) and under the old dwell limit alone,
  and how many of those lower the objective.
- **tune** (``--tune``): ``flexdesign tune --config C`` with the built-in spec and budget, serially,
  then ``flexdesign check --config tuned.toml``.  The figures (also written to
  ``benchmarks/results/tune_laws.json``)::

    <law>_start_objective: J0     worst-case objective of the start (None: it diverged somewhere)
    <law>_start_feasible: B       the start meets every constraint
    <law>_tuned_objective: J      worst-case objective of the tuned set
    <law>_improvement: r          1 - J / J0
    <law>_nominal_objective: [a, b]  the same on the nominal plant alone, start and tuned
    <law>_check_exit: c           exit code of `flexdesign check` on the tuned file (0: passed)
    <law>_wall_s: W               wall time of the tune
    <law>_feasible_neighbours_old / _new: n / m   of 2 x variables (neighbours)

Run: ``python benchmarks/tune_laws.py [--laws a,b] [--probe] [--tune] --out DIR`` (the runs are
kept in DIR; ``--records-of DIR`` records what an earlier run kept there, without running).  A tune
takes 5-20 minutes per law on two cores, longer on a loaded machine.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import replace
from pathlib import Path

from _record import Record

from flexdesign.cli import main as flexdesign

ROOT = Path(__file__).resolve().parents[1]
#: The configs: None is the preset (the paper's law at Table 2).
CONFIGS = {"adaptive": None, "pd_strain": ROOT / "examples" / "controllers" / "pd_strain.toml",
           "lqg": ROOT / "examples" / "controllers" / "lqg.toml",
           "pid_notch": ROOT / "examples" / "controllers" / "pid_notch.toml"}
#: Starts for the neighbours only: the committed tuned sets (feasible starts on the trade-off the
#: earlier built-in spec optimised).
TUNED = {"tuned_gains": ROOT / "examples" / "tuned_gains.toml",
         "tuned_pd_strain": ROOT / "examples" / "tuned_pd_strain.toml",
         "tuned_lqg": ROOT / "examples" / "tuned_lqg.toml"}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--laws", default=",".join(CONFIGS), help="comma-separated, of "
                    + ", ".join(CONFIGS) + " (and for --probe only " + ", ".join(TUNED) + ")")
    ap.add_argument("--probe", action="store_true", help="measure the start's neighbours")
    ap.add_argument("--tune", action="store_true", help="run the default tune")
    ap.add_argument("--step", type=float, default=0.05, help="neighbour step (normalised)")
    ap.add_argument("--workers", type=int, default=None,
                    help="tune on W local processes (default: serially; the result is the same)")
    ap.add_argument("--out", type=Path, default=None, help="keep the runs in DIR")
    ap.add_argument("--records-of", type=Path, default=None, metavar="DIR",
                    help="record what an earlier --out DIR kept, without running")
    args = ap.parse_args(argv)
    laws = args.laws.split(",")
    unknown = sorted(set(laws) - set(CONFIGS) - set(TUNED))
    if unknown:
        ap.error(f"--laws: unknown {', '.join(unknown)} (the laws are {', '.join(CONFIGS)}; "
                 f"for --probe also {', '.join(TUNED)})")
    if args.tune and set(laws) & set(TUNED):
        ap.error("--tune: the tuned sets are starts for --probe only")
    root = args.records_of or args.out
    if root is None:
        ap.error("--out DIR (or --records-of DIR) is needed: the runs are kept there")
    if not args.records_of:
        for law in laws:
            if args.probe:
                probe = neighbours(law, step=args.step)
                (root / law).mkdir(parents=True, exist_ok=True)
                (root / law / "neighbours.json").write_text(json.dumps(probe, indent=1))
            if args.tune:
                tune(law, root / law, workers=args.workers)
    return record(root, laws, kept=args.records_of is not None)


def _params(law: str):
    from flexdesign.params import load_params, load_preset

    path = {**CONFIGS, **TUNED}[law]
    return load_preset() if path is None else load_params(path)


def _old_limits(law: str):
    """The limits of the built-in spec before issue 27 (its commit 9e95ebb)."""
    from flexdesign.analysis.tune_spec import MetricLimit

    noise = MetricLimit("control_hf_rms_V", max=0.35) if law.endswith("pd_strain") \
        else MetricLimit("control_hf_rms_V", max_relative=1.0)
    return (MetricLimit("dwell_error_max_rad", max=0.01),
            MetricLimit("move_error_max_rad", max_relative=1.0), noise)


def neighbours(law: str, *, step: float) -> dict:
    """The start and its one-variable neighbours on every scenario, judged by the built-in limits
    and by the old ones (module docstring)."""
    from flexdesign.analysis.tune import _rows, default_tune_spec
    from flexdesign.analysis.tune_fitness import _objective_value, _risk, violation

    base = _params(law)
    spec = default_tune_spec(base)
    old = replace(spec, limits=_old_limits(law))
    dwell = replace(spec, limits=_old_limits(law)[:1])  # the old absolute dwell limit alone
    sets = [{}]
    for v in spec.variables:
        for sign in (-1, 1):
            if v.scale == "choice":
                i = v.choices.index(v.start) + sign
                if 0 <= i < len(v.choices):
                    sets.append({v.key: v.choices[i]})
                continue
            x = min(max(v.coordinate(v.start) + sign * step, 0.0), 1.0)
            if v.value(x) != v.start:
                sets.append({v.key: v.value(x)})
    scenarios = spec.scenario_overrides()
    started = time.perf_counter()
    rows = _rows(base, [{**s, **c} for c in sets for s in scenarios], spec, None)
    n = len(scenarios)
    per = [rows[i * n:(i + 1) * n] for i in range(len(sets))]
    start = per[0]
    refs = [{m: r[m] for m in r} for r in start]
    scales = {name: start[0][name] for name, _ in spec.weights}
    out = []
    for values, runs in zip(sets, per, strict=True):
        objective = _risk([None if r["diverged"] or r.get("error") else
                           _objective_value(r, spec, scales) for r in runs], spec.risk)
        judged = {}
        for name, s in (("new", spec), ("old", old), ("dwell", dwell)):
            vs = [violation(r, s, ref, nominal=i == 0)
                  for i, (r, ref) in enumerate(zip(runs, refs, strict=True))]
            judged[name] = {"feasible": all(v == 0 for v, _ in vs),
                            "reasons": sorted({_kind(w) for _, why in vs for w in why})}
        out.append({"values": values, "objective": objective} | judged)
    return {"law": law, "step": step, "variables": [v.key for v in spec.variables],
            "scenarios": n, "runs": len(rows), "wall_s": time.perf_counter() - started,
            "sets": out}


def _kind(reason: str) -> str:
    """What a violation's reason is about: a metric's limit, the margins, stability, divergence."""
    for kind in ("dwell_error_max_rad", "move_error_max_rad", "control_hf_rms_V", "diverged",
                 "unstable", "phase margin", "gain margin", "converged"):
        if kind in reason:
            return kind
    return "check"


def tune(law: str, out: Path, *, workers: int | None = None) -> None:
    """``flexdesign tune`` with the built-in spec and budget, then ``check`` on its tuned file."""
    config = [] if CONFIGS[law] is None else ["--config", str(CONFIGS[law])]
    backend = [] if workers is None else ["--workers", str(workers), "--backend", "processes"]
    code = flexdesign(["tune", *config, *backend, "--out", str(out / "tune")])
    checked = flexdesign(["check", "--config", str(out / "tune" / "tuned.toml")]) \
        if (out / "tune" / "tuned.toml").exists() else None
    (out / "exits.json").write_text(json.dumps({"tune": code, "check": checked}))


def _failures(report: dict) -> str:
    final = report["final"]
    for v in report["validation"]["finalists"]:
        if v["index"] == final["index"]:
            return f"{v['failures']} of {v['draws']}"
    return "-"


def _fmt(value) -> str:
    return "-" if value is None else f"{value:.4g}"


def record(root: Path, laws: list[str], *, kept: bool = False) -> int:
    rec = Record("tune_laws", __doc__)
    if kept:
        rec.line(f"the runs an earlier `--out {root}` run of this script kept (--tune, --probe), "
                 "recorded without running them again (their wall times are theirs)")
    rec.line("the machine may be shared (its load average before and after is recorded); the "
             "objectives and verdicts do not depend on the load")
    rec.table(["law", "variables", "start feasible", "start objective", "tuned objective",
               "improvement", "check of tuned.toml", "gain sets", "wall s"], title="default tune")
    for law in laws:
        report_path = root / law / "tune" / "tune_report.json"
        if law in TUNED:
            continue
        if not report_path.exists():
            rec.row([law, "-", "not run", "-", "-", "-", "-", "-", "-"])
            continue
        report = json.loads(report_path.read_text())
        exits = json.loads((root / law / "exits.json").read_text())
        start, final = report["initial"], report["final"]
        j0 = start["objective"]
        j = None if final is None else final["objective"]
        gain = None if j is None or j0 is None else 1 - j / j0
        rec.figure(f"{law}_start_feasible", start["feasible"])
        rec.figure(f"{law}_start_objective", j0, _fmt(j0))
        rec.figure(f"{law}_tuned_objective", j, _fmt(j))
        rec.figure(f"{law}_improvement", None if gain is None else round(gain, 4),
                   "-" if gain is None else f"{100 * gain:.1f} %")
        rec.figure(f"{law}_check_exit", exits["check"])
        rec.figure(f"{law}_wall_s", round(report["wall_time_s"], 1))
        rec.row([law, str(len(report["variables"])), str(start["feasible"]), _fmt(j0), _fmt(j),
                 "-" if gain is None else f"{100 * gain:.1f} %",
                 {0: "passed", 1: "failed", None: "no file"}.get(exits["check"], "exit "
                                                                  f"{exits['check']}"),
                 str(report["evaluations"]["gain_sets"]), f"{report['wall_time_s']:.0f}"])
        nominal = [None if c is None else c["per_scenario"][0]["objective"] for c in (start, final)]
        rec.figure(f"{law}_nominal_objective", nominal, f"{_fmt(nominal[0])} -> {_fmt(nominal[1])}"
                   " (the nominal plant alone: defined where a start diverges on a scenario)")
        if final is not None:
            rec.line(f"{law}: tune exit {exits['tune']}; kept the start: {report['kept_start']}; "
                     f"{report['evaluations']['feasible']} feasible of "
                     f"{report['evaluations']['gain_sets']}; validation failures of the tuned set: "
                     f"{_failures(report)}; tuned " + ", ".join(
                f"{k.removeprefix('controller.')} = {v['start']} -> {v['tuned']}"
                for k, v in report["variables"].items()))
    rec.table(["law", "neighbours", "feasible (built-in)", "of them lower objective",
               "feasible (old limits)", "of them lower objective", "feasible (dwell <= 0.01 rad)",
               "old limits broken"], title="the start's one-variable neighbours")
    for law in laws:
        path = root / law / "neighbours.json"
        if not path.exists():
            continue
        probe = json.loads(path.read_text())
        start, sets = probe["sets"][0], probe["sets"][1:]
        j0 = start["objective"]

        def better(s, j0=j0):
            return s["objective"] is not None and j0 is not None and s["objective"] < j0 \
                and math.isfinite(s["objective"])

        counts = {k: (sum(s[k]["feasible"] for s in sets),
                      sum(s[k]["feasible"] and better(s) for s in sets))
                  for k in ("new", "old", "dwell")}
        broken = sorted({w for s in sets if not s["old"]["feasible"] for w in s["old"]["reasons"]})
        rec.figure(f"{law}_feasible_neighbours_new", counts["new"][0],
                   f"{counts['new'][0]} of {len(sets)}")
        rec.figure(f"{law}_feasible_neighbours_old", counts["old"][0],
                   f"{counts['old'][0]} of {len(sets)}")
        rec.row([law, str(len(sets)), str(counts["new"][0]), str(counts["new"][1]),
                 str(counts["old"][0]), str(counts["old"][1]), str(counts["dwell"][0]),
                 ", ".join(broken) or "-"])
        verdict = {k: "feasible" if start[k]["feasible"] else "infeasible (" + ", ".join(
            start[k]["reasons"]) + ")" for k in ("new", "old")}
        rec.line(f"{law}: start {verdict['new']} under the built-in limits, {verdict['old']} under "
                 f"the old ones; objective {_fmt(j0)}; step {probe['step']} in normalised "
                 f"coordinates, {probe['runs']} runs in {probe['wall_s']:.0f} s")
    rec.write()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
