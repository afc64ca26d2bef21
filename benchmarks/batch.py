"""Benchmark: the batch engine serially, on a local process pool and on a 2-worker Dask LocalCluster.

Workload: ``--runs`` runs (default 200) of ``--duration`` s (default 30) sampled from
``examples/uncertainty.toml`` (plant uncertainty, realistic sensors, the paper's gains), each run
simulated and, unless ``--no-linear``, given the linear verdicts of ``flexdesign check``
(:class:`flexdesign.analysis.robustness.LinearVerdicts`; by default at the run's N, ``--check-modes
converged`` for the convergence study in N).  The same workload runs on every backend in this one
run, so the ratios are meaningful on a shared machine; the tables are checked to be identical.

The machine's parallel capacity is measured in the same run (``_record.parallel_capacity``: CPU-bound
processes spinning alone and together), since on a shared machine the efficiency cannot exceed it.

Not timed: building and compiling the loops, starting the pool/cluster, and one untimed pass of
the same workload that lets every worker build its loops (what a long study or a tuner pays
once).  Timed: the whole :func:`flexdesign.batch.run_batch` call.  The per-run split comes from
the serial run (wall time in the worker: parameter set, simulation, metrics, linear check;
overhead = wall time per run minus their sum).  The figures (also written to
``benchmarks/results/batch.json``)::

    serial_runs_per_s: X
    local_parallel_runs_per_s: X
    dask_runs_per_s: X
    parallel_efficiency: X      the lower of the two: parallel runs/s / (workers x serial runs/s)

``--baseline`` adds, in the same run, serial passes of the same workload alternated ``--repeat``
times (after one untimed round): with the check, with the check's reference rows
(``flexdesign.analysis.check._sweep_rows``: a linearisation per N, margins from frequency sweeps -
the check as it was before) and without the linear check (the simulation alone, the bound of any
check speed-up); medians printed as ``baseline_serial_runs_per_s``, ``serial_speedup`` (also from
CPU time, which a loaded machine disturbs less) and ``simulation_only_serial_runs_per_s``.
``--serial-only`` skips the pool and the cluster.

``--no-lag-margin`` gives the check's verdicts without their lag margins (what ``tune`` runs;
recorded as ``batch_verdicts``); by default the robustness columns include them.

Run: ``python benchmarks/batch.py [--runs N] [--duration S] [--workers W] [--no-linear]
[--no-lag-margin] [--check-modes run|converged] [--baseline [--repeat R]] [--serial-only]``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
from _record import Record, parallel_capacity

import flexdesign.analysis.check as check
from flexdesign.analysis.robustness import LinearVerdicts
from flexdesign.batch import (
    BatchOptions,
    DaskBackend,
    ProcessBackend,
    SerialBackend,
    run_batch,
    tables_identical,
)
from flexdesign.params import load_preset
from flexdesign.uncertainty import load_uncertainty

SPEC = Path(__file__).resolve().parents[1] / "examples" / "uncertainty.toml"


def _warm_up(backend, base, runs, options, evaluators) -> float:
    """The whole workload once, untimed: afterwards every worker has built and loaded the loops and
    check functions of every structure it meets (a warm-up of a few short tasks can all land on
    one Dask worker, which steals them, and leave the other to build its loops inside the timed
    run)."""
    start = time.perf_counter()
    run_batch(base, runs, options=options, evaluators=evaluators, backend=backend, progress=False)
    return time.perf_counter() - start


def _split(timings) -> dict[str, float]:
    """Mean seconds per run inside the worker, by part (parameter set, simulation, metrics,
    evaluators)."""
    return {c.removeprefix("time_").removesuffix("_s"): float(np.mean(timings.column(c).to_numpy()))
            for c in timings.column_names if c != "run"}


def _baselines(rec: Record, base, runs, options, evaluators, serial, n: int, repeat: int) -> None:
    """Serial passes of the fast check, the reference check rows and no check, alternated
    ``repeat`` times after one untimed pass each (module docstring); medians of runs/s by wall
    time and by CPU time of this process (the serial backend runs in it)."""
    passes = [("fast", evaluators, check._eigen_rows), ("simulation_only", (), check._eigen_rows)]
    if evaluators:
        passes.insert(1, ("baseline", evaluators, check._sweep_rows))
    rates: dict[str, list[tuple[float, float]]] = {name: [] for name, _, _ in passes}
    last = {}
    with SerialBackend() as backend:
        for round_ in range(repeat + 1):
            for name, evs, rows in passes:
                check._ROWS = rows
                try:
                    cpu = time.process_time()
                    result = run_batch(base, runs, options=options, evaluators=evs,
                                       backend=backend, progress=False)
                    cpu = time.process_time() - cpu
                finally:
                    check._ROWS = check._eigen_rows
                if round_:  # the first round warms every structure up
                    rates[name].append((n / result.wall_time_s, n / cpu))
                last[name] = result
    if evaluators:
        ref = last["baseline"].table
        same = tables_identical(ref.drop_columns(_figure_columns(ref)),
                                serial.table.drop_columns(_figure_columns(serial.table)))
        gm = _max_diff(ref, serial.table, ("_gm_db",))
        pm = _max_diff(ref, serial.table, ("_pm_deg",))
        rec.line(f"baseline (reference check rows): other columns identical to the fast check's: "
                 f"{same}; largest difference {gm:.1e} dB in GM, {pm:.1e} deg in PM")
    med = {name: (float(np.median([r[0] for r in v])), float(np.median([r[1] for r in v])))
           for name, v in rates.items()}
    rec.line(f"alternated serial passes (x{repeat}, medians; runs/s by wall time, by CPU time): "
             + ", ".join(f"{k} {w:.2f} / {c:.2f}" for k, (w, c) in med.items()))
    if evaluators:
        rec.figure("baseline_serial_runs_per_s", round(med["baseline"][0], 2),
                   f"{med['baseline'][0]:.2f}")
        speedup = med["fast"][0] / med["baseline"][0]
        rec.figure("serial_speedup", round(speedup, 2), f"{speedup:.2f} (CPU time "
                   f"{med['fast'][1] / med['baseline'][1]:.2f})")
    sim = med["simulation_only"][0]
    rec.figure("simulation_only_serial_runs_per_s", round(sim, 2), f"{sim:.2f}")


def _max_diff(a, b, suffixes: tuple[str, ...]) -> float:
    """Largest |a - b| over the float columns ending in ``suffixes`` (NaN where both are NaN)."""
    worst = 0.0
    for c in a.column_names:
        if c.endswith(suffixes):
            x, y = a.column(c).to_numpy(), b.column(c).to_numpy()
            if not np.array_equal(np.isnan(x), np.isnan(y)):
                return float("inf")
            d = np.abs(x - y)[~np.isnan(x)]
            worst = max(worst, float(d.max(initial=0.0)))
    return worst


def _figure_columns(table) -> list[str]:
    """The margin and pole figures of the linear verdicts (equal to rounding, not bit for bit)."""
    return [c for c in table.column_names
            if c.endswith(("_gm_db", "_pm_deg", "_dm_s", "_least_damping", "_max_abs_z"))]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=200)
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--chunk-size", type=int, default=10)
    ap.add_argument("--no-linear", action="store_true", help="simulation metrics only")
    ap.add_argument("--no-lag-margin", action="store_true",
                    help="the check's verdicts without its lag margins, as tune runs it "
                         "(recorded as batch_verdicts)")
    ap.add_argument("--check-modes", choices=("run", "converged"), default="run",
                    help="linear check at the run's N (default: the fixed-N check) or converged in N")
    ap.add_argument("--baseline", action="store_true",
                    help="also time serially the reference check rows and the simulation alone")
    ap.add_argument("--repeat", type=int, default=3,
                    help="with --baseline: rounds of the alternated serial passes (medians)")
    ap.add_argument("--serial-only", action="store_true", help="skip the pool and the cluster")
    args = ap.parse_args()

    base = load_preset()
    runs = load_uncertainty(SPEC, base).runs_overrides(args.runs)
    evaluators = () if args.no_linear else \
        (LinearVerdicts(modes=args.check_modes, lag_margin=not args.no_lag_margin),)
    options = BatchOptions(duration=args.duration, chunk_size=args.chunk_size)
    what = "simulation only" if args.no_linear else \
        f"simulation + linear verdicts ({args.check_modes} N" + \
        (", no lag margins)" if args.no_lag_margin else ", with lag margins)")
    rec = Record("batch_simulation_only" if args.no_linear else
                 "batch_verdicts" if args.no_lag_margin else "batch", __doc__)
    rec.line(f"workload: {args.runs} runs of {args.duration:g} s from {SPEC.name}, {what}, "
             f"chunks of {args.chunk_size}")

    results, rates = {}, {}
    backends = (("serial", lambda: SerialBackend()),
                ("local_parallel", lambda: ProcessBackend(args.workers)),
                ("dask", lambda: DaskBackend(workers=args.workers)))
    for name, make in backends[:1] if args.serial_only else backends:
        start = time.perf_counter()
        with make() as backend:
            started = time.perf_counter() - start
            warm = _warm_up(backend, base, runs, options, evaluators)
            result = run_batch(base, runs, options=options, evaluators=evaluators,
                               backend=backend, progress=False)
        results[name] = result
        rates[name] = args.runs / result.wall_time_s
        rec.line(f"{name}: {result.wall_time_s:.2f} s for {args.runs} runs = {rates[name]:.2f} "
                 f"runs/s (backend start {started:.2f} s, warm-up {warm:.2f} s, not timed)")

    serial = results["serial"]
    if args.baseline:
        _baselines(rec, base, runs, options, evaluators, serial, args.runs, args.repeat)
    split = _split(serial.timings)
    serial_run = sum(split.values())
    per_run = serial.wall_time_s / args.runs
    split["overhead"] = per_run - sum(split.values())
    rec.line(f"per-run time split (serial, ms): total {1e3 * per_run:.2f} = "
             + ", ".join(f"{k} {1e3 * v:.2f}" for k, v in split.items()))
    diverged = int(np.sum(serial.table.column("diverged").to_numpy(zero_copy_only=False)))
    rec.line(f"diverged runs: {diverged} of {args.runs}")
    identical = all(tables_identical(results[n].table, serial.table) for n in results)
    rec.figure("tables_identical", identical)
    if args.serial_only:
        rec.figure("serial_runs_per_s", round(rates["serial"], 2), f"{rates['serial']:.2f}")
        rec.write()
        return
    capacity = parallel_capacity(args.workers)
    rec.figure("machine_parallel_capacity_cores", round(capacity, 2), f"{capacity:.2f} of "
               f"{args.workers} (CPU-bound spin test, measured now)")
    # where a parallel backend loses against the serial one: runs that are slower inside the
    # workers (cores contended) or workers that wait (dispatch, stragglers at the end)
    for name in ("local_parallel", "dask"):
        run = sum(_split(results[name].timings).values())
        rec.line(f"{name}: in-worker time per run {1e3 * run:.2f} ms ({run / serial_run:.2f} x "
                 f"serial), workers busy "
                 f"{run * args.runs / (args.workers * results[name].wall_time_s):.0%} of the wall time")
    eff = {n: rates[n] / (args.workers * rates["serial"]) for n in ("local_parallel", "dask")}
    rec.line(f"efficiency: local_parallel {eff['local_parallel']:.2f}, dask {eff['dask']:.2f} "
             f"({args.workers} workers)")
    for name in ("serial", "local_parallel", "dask"):
        rec.figure(f"{name}_runs_per_s", round(rates[name], 2), f"{rates[name]:.2f}")
    rec.figure("parallel_efficiency", round(min(eff.values()), 2), f"{min(eff.values()):.2f}")
    rec.write()


if __name__ == "__main__":
    main()
