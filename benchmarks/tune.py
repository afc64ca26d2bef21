"""Benchmark: the default tuning run serially, on a 2-worker Dask cluster and on a 2-process pool.

``flexdesign tune`` (the built-in spec, ``--budget``, default the spec's 600) on each backend, in
one run of this script: the wall time of each, and whether the three ``tuned.toml`` are the same
byte for byte (tuning is a function of configuration, spec and seed), and whether the tuned gains
are those of ``examples/tuned_gains.toml``.  The figures (also written to
``benchmarks/results/tune.json``)::

    <backend>_wall_s: W          wall time of the whole run (search and validation)
    <backend>_speedup: S         serial wall time / this backend's, measured in this run
    <backend>_cpu_s: C           CPU time of the run, the tuner's process and its workers
    <backend>_cpu_ratio: R       its CPU time / the serial run's
    machine_parallel_capacity_cores: K   cores the machine gives W CPU-bound processes just
                                 before the runs (``_record.parallel_capacity``): while it holds,
                                 no speed-up can exceed it
    tasks_per_generation: T      tasks a generation is split into with --workers W (median;
                                 min and max in the text): at most T workers can be busy
    tasks_per_generation_16: T   the same split for 16 workers (from the serial run's records)
    critical_path_runs: P        runs one after the other in a generation with a worker per
                                 task (a nominal chunk, then a scenario chunk)
    runs: R                      simulations (each with the converged check)
    identical_tuned_toml: B      the three tuned.toml are byte-identical
    objective: J                 worst-case objective of the tuned set
    matches_examples: B          the tuned gains are those of examples/tuned_gains.toml

Run: ``python benchmarks/tune.py [--budget N] [--workers W] [--out DIR]`` (the default run takes
4-5 minutes per backend on two cores, longer on a loaded machine).
"""

from __future__ import annotations

import argparse
import json
import resource
import tempfile
import tomllib
from pathlib import Path

from _record import Record, parallel_capacity

from flexdesign.cli import main as flexdesign

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "tuned_gains.toml"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--budget", type=int, default=None, help="gain sets (default: the spec's)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, default=None, help="keep the three runs in DIR")
    ap.add_argument("--records-of", type=Path, default=None, metavar="DIR",
                    help="record the three runs an earlier --out DIR kept, without running them")
    args = ap.parse_args(argv)
    rec = Record("tune", __doc__)
    if args.records_of:
        rec.line(f"the runs an earlier `--out {args.records_of}` run of this script kept, recorded "
                 "without running them again (their wall times are theirs)")
    backends = {"serial": [], "dask": ["--workers", str(args.workers)],
                "processes": ["--workers", str(args.workers), "--backend", "processes"]}
    budget = [] if args.budget is None else ["--budget", str(args.budget)]
    if not args.records_of:
        capacity = parallel_capacity(args.workers)
        rec.figure("machine_parallel_capacity_cores", round(capacity, 2),
                   f"{capacity:.2f} of {args.workers} (CPU-bound spin test, measured before the runs)")
    with tempfile.TemporaryDirectory(prefix="flexdesign_tune_") as tmp:
        root = args.records_of or args.out or Path(tmp)
        tuned, reports, cpu = {}, {}, {}
        for name, options in backends.items():
            out = root / name
            before = _cpu()
            code = 0 if args.records_of else flexdesign(["tune", *budget, "--out", str(out), *options])
            cpu[name] = _cpu() - before  # the workers' too: the CLI closes its backend
            if code != 0:
                rec.line(f"{name}: flexdesign tune exited {code}")
                rec.write()
                return code
            tuned[name] = (out / "tuned.toml").read_bytes()
            reports[name] = json.loads((out / "tune_report.json").read_text())
            rec.figure(f"{name}_wall_s", round(reports[name]["wall_time_s"], 1),
                       f"{reports[name]['wall_time_s']:.1f} ({reports[name]['backend']})")
            if not args.records_of:
                rec.figure(f"{name}_cpu_s", round(cpu[name], 1))
        split = {name: json.loads((root / name / "tune_state.json").read_text())["generations"]
                 for name in backends}
    for name in ("dask", "processes"):
        ratio = reports["serial"]["wall_time_s"] / reports[name]["wall_time_s"]
        rec.figure(f"{name}_speedup", round(ratio, 2), f"{ratio:.2f}x serial ({args.workers} workers)")
        if not args.records_of:
            rec.figure(f"{name}_cpu_ratio", round(cpu[name] / cpu["serial"], 2),
                       f"{cpu[name] / cpu['serial']:.2f} (its CPU time / the serial run's: what the "
                       "workers, their start and the backend's traffic cost beyond the runs)")
    tasks = sorted(g["tasks"] for g in split["processes"])
    rec.figure("tasks_per_generation", tasks[len(tasks) // 2],
               f"{tasks[len(tasks) // 2]} (min {tasks[0]}, max {tasks[-1]}; {args.workers} workers)")
    scenarios = len(reports["serial"]["scenarios"]) - 1
    many = sorted(_tasks_for(g, 16, scenarios) for g in split["serial"])
    rec.figure("tasks_per_generation_16", many[len(many) // 2],
               f"{many[len(many) // 2]} (min {many[0]}, max {many[-1]})")
    rec.figure("critical_path_runs", max(g["critical_path_runs"] for g in split["processes"]))
    rec.line("the machine may be shared (its load average before and after is recorded): the "
             "ratios compare runs made back to back in this script, the task counts and the "
             "critical path do not depend on the load")
    serial = reports["serial"]
    rec.figure("gain_sets", serial["evaluations"]["gain_sets"])
    rec.figure("runs", serial["evaluations"]["runs"])
    rec.figure("identical_tuned_toml", len(set(tuned.values())) == 1)
    start = serial["initial"]["objective"]
    rec.figure("objective", serial["final"]["objective"], f"{serial['final']['objective']:.4g} "
               f"(start {'undefined' if start is None else format(start, '.4g')})")
    values = {k.removeprefix("controller."): v for k, v in serial["final"]["values"].items()}
    rec.line("tuned gains: " + ", ".join(f"{k} = {v}" for k, v in values.items()))
    example = tomllib.loads(EXAMPLE.read_text())["controller"]
    flat = {k: v for k, v in example.items() if not isinstance(v, dict)}
    flat |= {f"Gamma.{k}": v for k, v in example.get("Gamma", {}).items()}
    rec.figure("matches_examples", all(flat.get(k, v) == v for k, v in values.items())
               and all(values.get(k) == v for k, v in flat.items()))
    rec.write()
    return 0


def _cpu() -> float:
    """CPU seconds of this process and of its children that have ended (the workers)."""
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def _tasks_for(generation: dict, workers: int, scenarios: int) -> int:
    """Tasks of a generation for ``workers`` workers: its nominal runs and the scenario runs of
    each candidate feasible there, chunked as the batch engine chunks them."""
    from flexdesign.study import chunk_size

    fitness = generation["fitness"]
    feasible_nominal = sum(f < 2e9 for f in fitness)  # tier 2: failed on the nominal plant
    n = len(fitness)
    return (-(-n // chunk_size(n, workers))
            + feasible_nominal * -(-scenarios // chunk_size(scenarios, workers)))


if __name__ == "__main__":
    raise SystemExit(main())
