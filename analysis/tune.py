"""Gain tuning: values of a law's keys that pass the linear check on every scenario and track best.

:func:`run_tune` searches the configured law's keys (gains, and documented discrete choices such as
the adaptive law's friction regressor velocity) for the nonlinear sampled-data loop of
:mod:`flexdesign.closedloop`, under the criteria of ``flexdesign check``
(:func:`~flexdesign.analysis.check.check_stability`, converged in the number of modes) on the
nominal plant and on fixed draws of an uncertainty spec, and writes what it found with
:func:`write_tune`.  It is any law's tuner: the law stays the configured one (a built-in law or a
user's file), only the values of its keys change.

By concept: the spec (:mod:`flexdesign.analysis.tune_spec`: its format, parsing, validation and
the built-in spec), the fitness (:mod:`flexdesign.analysis.tune_fitness`: violation, objective,
risk, the ranking), the search (this module: CMA-ES, resume, finalists and selection) and the
output (:mod:`flexdesign.analysis.tune_report`: the result, ``tuned.toml``, the report, the plots).
Their public names are importable from this module.

Method
------
CMA-ES (Hansen's ``cma`` package) in coordinates normalised to [0, 1] between each variable's bounds,
on a log scale for strictly positive gains (so a step is a factor, whatever the gain's size), with
cma's bound transformation; a choice is one coordinate cut into equal intervals.  Why: the cost is a
30 s nonlinear simulation with stick-slip switching, so it is non-smooth (piecewise, with jumps where
the hub sticks or breaks away) and has no usable gradient in the gains; the constraints (margins of
the converged linear check) are cheap to evaluate but not smooth either (crossovers appear and
vanish).  CMA-ES needs only the ranking of a population, copes with such costs and with gains that
interact (it learns their covariance), and evaluates a whole population at once, which is what the
batch engine parallelises.  A gradient refinement through a smoothed loop would optimise a different
(smoothed) problem; it is not done.

Design basis: a scenario's plant is a true plant the controller does not know.  A law with a
design step (the ``lqg`` law's gains from its weights) is designed for each candidate once, on
the nominal plant with the candidate's keys, and that design is simulated and checked on every
scenario and validation draw (the batch engine's ``design="nominal"``, :mod:`flexdesign.design`;
calibrations with ``basis="plant"`` are made on each scenario's plant).  ``tune_report.json``
says so under ``"design"``; each run's record carries its ``design`` (``"nominal"``, or ``"own"``
for a law without designed values to hold).

Selection: the tuned set is the feasible candidate with the lowest objective, unless
``scenarios.validation`` > 0: then the ``finalists`` best feasible candidates are also run on that
many further draws of the same uncertainty (runs ``runs`` .. ``runs + validation - 1`` of its seed,
never seen by the search), and the tuned set is the finalist with the fewest validation failures
(the check fails or the simulation diverges, as ``flexdesign robustness`` counts them), then the
lowest objective.  The search optimises over a few plants; this guards the choice against a
plant the draws missed.  A feasible start is a candidate (index 0): never worse than the start,
the finalists are those no worse than it, the start among them, and the start is the tuned set when
nothing beats it (``tuned.toml`` then holds its values and says "no improvement over the start"
with the numbers; ``tune_report.json``: ``kept_start``).  Nothing is tuned only when nothing is
feasible, the start included.

Determinism and resume: the search's random numbers come from its own generator seeded by ``seed``
(never numpy's global one), every row of the batch engine depends only on its inputs (not on the
backend, the number of workers, the chunking or what a worker ran before), so a run is a function
of (base parameters, spec, seed): the same ``tuned.toml``, byte for byte, serially, on a process
pool and on Dask (tested with the built-in spec).  The run's folder is a study folder
(:class:`flexdesign.study.StudyFolder`): ``study.json`` keeps the inputs it was started with; after
the start and after each generation the state -- the candidates asked and their fitness, the
history and the best candidate -- is written whole to ``tune_state.json``; ``resume=True``
rebuilds the search by replaying the saved generations (asking again must give the saved
candidates exactly) and continues, so an interrupted and resumed run gives the same result as an
uninterrupted one.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from flexdesign.batch import BatchOptions, run_batch, run_staged
from flexdesign.design import design_summary
from flexdesign.metrics import tunable_names
from flexdesign.params import ParameterSet
from flexdesign.progress import note
from flexdesign.study import Progress, StudyFolder, fingerprint

from .errors import TuneSpecError
from .tune_fitness import _candidate, _compact, _finite, _record, _scales, violation
from .tune_report import (
    STUDY,
    TuneResult,
    _fmt,
    _run_command,  # noqa: F401  (imported from here by the tests)
    convergence_plot,
    pareto_front,
    pareto_plot,
    tuned_config_text,
    tuned_overrides,
    write_tune,
)
from .tune_spec import (
    METHOD,
    SPEC_KEYS,
    DesignVariable,
    MetricLimit,
    TuneSpec,
    default_tune_spec,
    load_tune_spec,
    parse_tune_spec,
)

__all__ = [
    "METHOD",
    "DesignVariable",
    "MetricLimit",
    "TuneSpec",
    "SPEC_KEYS",
    "parse_tune_spec",
    "load_tune_spec",
    "default_tune_spec",
    "violation",
    "TuneResult",
    "STUDY",
    "run_tune",
    "tuned_overrides",
    "tuned_config_text",
    "write_tune",
    "pareto_front",
    "convergence_plot",
    "pareto_plot",
]

#: What the runs' laws are designed on (module docstring, Design basis).
_DESIGN = "nominal"
_STATE = "tune_state.json"


def _options(spec: TuneSpec) -> BatchOptions:
    # each run's law designed on base + its controller keys; chunks: flexdesign.study.chunk_size
    return BatchOptions(duration=spec.duration, design=_DESIGN)


def _rows(base: ParameterSet, runs: list[dict[str, Any]], spec: TuneSpec,
          backend: Any) -> list[dict[str, Any]]:
    batch = run_batch(base, runs, options=_options(spec), evaluators=(spec.verdicts(),),
                      backend=backend, progress=False)
    return batch.table.to_pylist()


def _evaluate(base: ParameterSet, spec: TuneSpec, candidates: list[dict[str, Any]],
              scenarios: list[dict[str, Any]], start: Mapping[str, Any] | None,
              scales: Mapping[str, float] | None, backend: Any, first_index: int,
              generation: int) -> tuple[list[dict[str, Any]], int, dict[str, int]]:
    """Evaluate gain sets: the nominal plant for all, the scenarios for those feasible there.

    ``start`` None: evaluating the start itself (every scenario, its own reference, scales from
    its nominal metrics).  Returns the candidates, the number of runs made and how the work was
    split (``tasks``, ``critical_path_runs``: :class:`flexdesign.batch.StagedResult`).

    The scenarios of a candidate are run as soon as its nominal run shows it feasible there
    (:func:`flexdesign.batch.run_staged`), not after the generation's last nominal run: the
    pre-filter keeps its saving (no scenario of a candidate that fails on the nominal plant)
    without a barrier that idles the workers.
    """
    n = len(scenarios)
    if start is None:
        rows = _rows(base, [dict(s) for s in scenarios], spec, backend)
        nominal = {m: _finite(rows[0].get(m)) for m in tunable_names()}
        scales = _scales(spec, nominal)
        records = [_record(r, i, spec, scales, {m: _finite(r.get(m)) for m in tunable_names()})
                   for i, r in enumerate(rows)]
        values = {v.key: v.start for v in spec.variables}
        return [_candidate(0, 0, values, records, n, spec)], n, {}
    refs = [r["metrics"] for r in start["records"]]

    def then(i: int, row: dict[str, Any]) -> list[dict[str, Any]]:
        if _record(row, 0, spec, scales, refs[0])["violation"] > 0:
            return []
        return [{**scenarios[s], **candidates[i]} for s in range(1, n)]

    staged = run_staged(base, [dict(c) for c in candidates], then, options=_options(spec),
                        evaluators=(spec.verdicts(),), backend=backend)
    out, runs = [], len(candidates)
    for i, (row, rest) in enumerate(zip(staged.first.to_pylist(), staged.then, strict=True)):
        records = [_record(row, 0, spec, scales, refs[0])]
        for k, r in enumerate([] if rest is None else rest.to_pylist()):
            records.append(_record(r, k + 1, spec, scales, refs[k + 1]))
        runs += len(records) - 1
        out.append(_candidate(first_index + i, generation, candidates[i], records, n, spec))
    return out, runs, {"tasks": staged.tasks, "critical_path_runs": staged.critical_path_runs}


# -- the search ----------------------------------------------------------------------------------

class _Randn:
    """The search's own normal generator (``cma``'s ``randn`` option), never numpy's global one."""

    def __init__(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)

    def __call__(self, *shape: int) -> np.ndarray:
        return self.rng.standard_normal(shape)


def _strategy(spec: TuneSpec):
    import cma

    x0 = [min(max(v.coordinate(v.start), 0.0), 1.0) for v in spec.variables]
    opts = {"bounds": [0.0, 1.0], "popsize": spec.population, "randn": _Randn(spec.seed),
            "seed": math.nan, "verbose": -9, "verb_log": 0, "verb_disp": 0,
            "maxfevals": math.inf, "tolflatfitness": 5}
    return cma.CMAEvolutionStrategy(x0, spec.sigma0, opts)


def _decode(spec: TuneSpec, x: Sequence[float]) -> dict[str, Any]:
    return {v.key: v.value(xi) for v, xi in zip(spec.variables, x, strict=True)}


def _fingerprint(base: ParameterSet, spec: TuneSpec) -> str:
    settings = spec.as_dict()
    settings.pop("budget")  # a resumed run may have another budget
    return fingerprint({"base": base.as_dict(), "name": base.name, "spec": settings,
                        "scenarios": spec.scenario_overrides(), "design": _DESIGN})


def _load_state(folder: StudyFolder, digest: str, budget: int) -> dict[str, Any]:
    state = folder.read_state(_STATE, digest)
    done = sum(len(g["fitness"]) for g in state["generations"])
    if done > budget:
        raise TuneSpecError(f"resume: the interrupted run already evaluated {done} gain sets, "
                            f"more than budget = {budget}")
    return state


def _replay(es, state: Mapping[str, Any]) -> None:
    """Rebuild the search by asking again and telling the saved fitness (exactly the saved
    candidates, or the state is not this search's)."""
    for g, gen in enumerate(state["generations"], start=1):
        xs = es.ask()
        if not np.array_equal(np.asarray(xs), np.asarray(gen["x"])):
            raise TuneSpecError(f"resume: generation {g} does not replay (another version of "
                                "cma or a changed state file); start a new run")
        es.tell(xs, gen["fitness"])


def run_tune(base: ParameterSet, spec: TuneSpec, *, backend: Any = None,
             out_dir: str | Path | None = None, resume: bool = False,
             progress: bool | None = None, inputs: Mapping[str, Any] | None = None) -> TuneResult:
    """Search gains (module docstring) and, with ``out_dir``, write the outputs.

    Parameters
    ----------
    base : ParameterSet
        Start gains and nominal plant.
    spec : TuneSpec
        Variables, objective, constraints, scenarios, budget and seed.
    backend : flexdesign.batch backend, optional
        Serial (default), local processes or Dask; not closed here.
    out_dir : path, optional
        Folder for ``tune_state.json`` (after every generation) and the outputs of
        :func:`write_tune`; needed for ``resume``.
    resume : bool
        Continue the interrupted run in ``out_dir`` (same base and spec; the budget may differ).
    progress : bool, optional
        Progress bar on stderr (default: when stderr is a terminal).
    inputs : mapping, optional
        What the caller started the run with, kept in ``study.json`` (the command line keeps
        its options there, so that ``--resume DIR`` needs nothing else); on resume, default: the
        saved ones.
    """
    started = time.perf_counter()
    if resume and out_dir is None:
        raise TuneSpecError("resume: needs the output folder of the interrupted run")
    folder = None if out_dir is None else StudyFolder(out_dir, STUDY)
    digest = _fingerprint(base, spec)
    scenarios = spec.scenario_overrides()
    state = None
    if resume:
        saved = folder.inputs()
        inputs = saved if inputs is None else inputs
        if (folder.path / _STATE).exists():  # else interrupted before the start was evaluated
            state = _load_state(folder, digest, spec.budget)
    if folder is not None:
        folder.start(inputs)  # a resumed run keeps what it now runs with (e.g. a raised budget)
    if state is None:
        (start,), runs, _ = _evaluate(base, spec, [], scenarios, None, None, backend, 0, 0)
        state = {"fingerprint": digest, "start": start, "generations": [], "history": [],
                 "top": [], "runs": runs, "elapsed_s": 0.0}
    state["budget"] = spec.budget
    start = state["start"]
    scales = _scales(spec, start["records"][0]["metrics"])
    es = _strategy(spec)
    _replay(es, state)
    done = len(state["history"])
    elapsed0 = state["elapsed_s"]
    stop: dict[str, Any] = {}
    note(f"tune: start {_start_line(start, len(scenarios))}")
    with Progress(spec.budget, unit="gain set", initial=done, enabled=progress,
                  line_every=spec.population) as bar:  # off a terminal: a line per generation
        if folder is not None:
            folder.write_json(_STATE, state, indent=None)
        while done + spec.population <= spec.budget:
            stop = dict(es.stop())
            if stop:
                break
            xs = es.ask()
            cands = [_decode(spec, x) for x in xs]
            gen = len(state["generations"]) + 1
            evaluated, runs, split = _evaluate(base, spec, cands, scenarios, start, scales,
                                               backend, done + 1, gen)
            fitness = [c["fitness"] for c in evaluated]
            es.tell(xs, fitness)
            state["generations"].append({"x": [list(map(float, x)) for x in xs],
                                         "fitness": fitness} | split)
            state["history"] += [_compact(c) for c in evaluated]
            state["runs"] += runs
            top = sorted(state["top"] + [c for c in evaluated if c["feasible"]],
                         key=lambda c: (c["objective"], c["index"]))
            state["top"] = top[:max(1, spec.finalists if spec.validation else 1)]
            best = state["top"][0] if state["top"] else None
            done += len(evaluated)
            state["elapsed_s"] = elapsed0 + time.perf_counter() - started
            if folder is not None:
                folder.write_json(_STATE, state, indent=None)
            bar.update(len(evaluated), note=_generation_note(gen, evaluated, best, start))
    finalists = _finalists(state, spec)
    state["validation"] = _validate(base, spec, finalists, backend)
    state["runs"] += len(state["validation"]) * spec.validation
    if folder is not None:
        folder.write_json(_STATE, state, indent=None)
    stop_reason = "budget" if not stop else "cma-es: " + ", ".join(f"{k}={v}" for k, v in stop.items())
    result = _result(base, spec, state, finalists, stop_reason,
                     elapsed0 + time.perf_counter() - started, backend, inputs or {})
    if folder is not None:
        result = replace(result, paths=tuple(write_tune(result, folder.path)))
    return result


def _start_line(start: Mapping[str, Any], n_scenarios: int) -> str:
    """The start's evaluation in a line: its objective, or where it fails."""
    if _start_feasible(start):
        return (f"feasible ({n_scenarios} of {n_scenarios} runs pass), objective "
                f"{_fmt(start['objective'])}: a candidate, the result is never worse")
    failed = sum(r["violation"] > 0 for r in start["records"])
    run = "the nominal plant" if start["records"][0]["violation"] > 0 else "a scenario"
    return (f"infeasible (fails on {run}; {failed} of {len(start['records'])} runs fail): not a "
            "candidate")


def _generation_note(generation: int, evaluated: Sequence[Mapping[str, Any]],
                     best: Mapping[str, Any] | None, start: Mapping[str, Any]) -> str:
    """What a progress line says after a generation: its feasible share and the best objective
    so far (the start's when it is feasible and nothing beat it)."""
    values = [c["objective"] for c in (best, start if _start_feasible(start) else None)
              if c is not None]
    return (f"generation {generation}: feasible {sum(c['feasible'] for c in evaluated)}/"
            f"{len(evaluated)}, best so far {_fmt(min(values, default=None))}")


def _validate(base: ParameterSet, spec: TuneSpec, finalists: list[dict[str, Any]],
              backend: Any) -> list[dict[str, Any]]:
    """Run the finalists on the validation draws; per finalist its failures (check failed or
    diverged) with the reasons."""
    draws = spec.validation_overrides()
    if not draws or not finalists:
        return []
    rows = _rows(base, [{**d, **c["values"]} for c in finalists for d in draws], spec, backend)
    out = []
    for k, c in enumerate(finalists):
        failed = []
        for j, row in enumerate(rows[k * len(draws):(k + 1) * len(draws)]):
            if row["error"] or row["diverged"] or not row["check_passed"]:
                failed.append({"draw": spec.scenarios.runs + j,
                               "reasons": violation(row, spec, None, nominal=False)[1]})
        out.append({"index": c["index"], "objective": c["objective"], "draws": len(draws),
                    "failures": len(failed), "failed_draws": failed})
    return out


def _start_feasible(start: Mapping[str, Any] | None) -> bool:
    return start is not None and start["feasible"] and start["objective"] is not None


def _finalists(state: Mapping[str, Any], spec: TuneSpec) -> list[dict[str, Any]]:
    """The candidates the tuned set is chosen from (module docstring, Selection): the best
    feasible ones by objective, the start among them when it is feasible, none worse than a
    feasible start; ``finalists`` of them with validation draws, else one."""
    start = state.get("start")
    pool = list(state["top"])
    if _start_feasible(start):
        pool = [c for c in pool if c["objective"] <= start["objective"]] + [start]
    pool.sort(key=lambda c: (c["objective"], c["index"]))  # a tie: the start (index 0) first
    return pool[:max(1, spec.finalists if spec.validation else 1)]


def _chosen(finalists: Sequence[Mapping[str, Any]],
            validation: Sequence[Mapping[str, Any]]) -> dict[str, Any] | None:
    """The tuned candidate: the finalist with the fewest validation failures, then the lowest
    objective (without validation: the lowest objective); None without a finalist."""
    if not finalists:
        return None
    failures = {v["index"]: v["failures"] for v in validation}
    return dict(min(finalists, key=lambda c: (failures.get(c["index"], 0), c["objective"],
                                              c["index"])))


def _result(base: ParameterSet, spec: TuneSpec, state: Mapping[str, Any],
            finalists: Sequence[Mapping[str, Any]], stop: str, wall: float, backend: Any,
            inputs: Mapping[str, Any]) -> TuneResult:
    import cma

    start, best = state["start"], _chosen(finalists, state.get("validation", []))
    searched = min((c["objective"] for c in state["history"] if c["feasible"]), default=None)
    scenarios = spec.scenario_overrides()
    names = spec.scenario_names()
    report = {
        "method": {
            "name": "CMA-ES", "library": f"cma {cma.__version__}", "population": spec.population,
            "sigma0": spec.sigma0, "seed": spec.seed, "budget": spec.budget,
            "generations": len(state["generations"]), "stop": stop,
            "description": "flexdesign.analysis.tune, module docstring (Method)",
        },
        "spec": spec.as_dict(),
        "base": base.name,
        "inputs": dict(inputs),
        "scenarios": [{"name": n, "overrides": o} for n, o in zip(names, scenarios, strict=True)],
        "design": design_summary(base, design=_DESIGN) | {
            "candidates": "each candidate designed once on the nominal plant with its own keys; "
                          "its scenario and validation runs hold that design"},
        "variables": {v.key: {"start": v.start, "tuned": None if best is None
                              else best["values"][v.key], "bounds": v.describe()}
                      for v in spec.variables},
        "initial": _summary(start),
        "final": None if best is None else _summary(best),
        "improvement": None if best is None or start["objective"] is None
        else 1 - best["objective"] / start["objective"],
        "kept_start": best is not None and best["index"] == start["index"],
        "search_best_objective": searched,
        "validation": {"draws": spec.validation, "finalists": state.get("validation", []),
                       "rule": "finalists = the best feasible candidates by objective, a "
                               "feasible start among them and none worse than it; tuned = "
                               "the fewest failures (check failed or diverged) on the validation "
                               "draws, then the lowest objective"},
        "evaluations": {"gain_sets": len(state["history"]), "start": 1,
                        "runs": state["runs"],
                        "runs_note": f"each run = one {spec.duration:g} s simulation + one "
                                     "converged check",
                        "feasible": sum(c["feasible"] for c in state["history"]),
                        "parallelism": _parallelism(state["generations"])},
        "history": state["history"],
        "backend": getattr(backend, "description", "serial"),
        "wall_time_s": wall,
    }
    return TuneResult(spec=spec, base=base, start=start, best=best, history=state["history"],
                      report=report)


def _parallelism(generations: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """How the generations' work was split on this run's backend: tasks per generation and the
    critical path in runs (the nominal run's chunk and a scenario chunk; module docstring of
    :func:`flexdesign.batch.run_staged`).  A generation's runs can keep at most ``tasks``
    workers busy."""
    split = [g for g in generations if "tasks" in g]
    if not split:
        return {}
    tasks = sorted(g["tasks"] for g in split)
    return {"generations": len(split), "tasks_per_generation": {
        "min": tasks[0], "median": tasks[len(tasks) // 2], "max": tasks[-1],
        "mean": round(sum(tasks) / len(tasks), 1)},
        "critical_path_runs": max(g["critical_path_runs"] for g in split),
        "note": "tasks per generation: the nominal chunks plus the scenario chunks of the "
                "candidates feasible on the nominal plant (their number depends on the "
                "backend's workers, never a result)"}


def _summary(candidate: Mapping[str, Any]) -> dict[str, Any]:
    return {k: candidate[k] for k in ("index", "values", "feasible", "tier", "objective",
                                      "violation", "worst")} | {"per_scenario": candidate["records"]}
