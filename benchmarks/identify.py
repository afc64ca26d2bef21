"""Benchmark: the grey-box identification (`flexdesign.analysis.identify`): its speed, growth and coverage.

The synthetic rig of ``tests/analysis/test_identify.py``: the start is the preset with a drive lag
(``drive.tau_e = 0.5 ms``); the arm the rig logs has F_C = 5, F_SC = 0.9, F_V = 1.1, J_h = 0.3,
zeta_1 = 0.02 and tau_e = 1 ms.  The voltage is a multisine of 2.5 V RMS with lines every 0.5 Hz
over 0.5-60 Hz (random phases from the seed) on a +-8 V square wave at 0.25 Hz; the readings are
the model's own (``simulate_record``, 1 kHz), the angle quantised to the encoder and the gauge
with its configured Gaussian noise (seeded).  Six keys are estimated: plant.F_C, plant.F_SC,
plant.F_V, plant.J_h, plant.zeta_1, drive.tau_e.

1. Speed (issue 25, item 8): ``identify`` of the six keys from a 60 s log, its first call in the
   process (cold) and a second one (warm: the compiled functions and the accumulated functions of
   this length are cached), against the plain simulation of the same log (``simulate_record``,
   warm) timed in the same run.  Target: <= 60 s wall on a 2-core machine.
2. Growth: the wall time against the log length (six keys) and the number of keys (one log).
   Each cell is one call after the keys' functions were compiled (a short warm-up log), so it
   includes building the accumulated functions of that length, as a user's first fit of a log
   does.  A fit of fewer keys starts from the truth with those keys at their start values (the
   others at their true values), so that it fits the right model.
3. Coverage (item 7): over many seeds (own phases and noise), the fraction whose 95 % interval
   (estimate +- 1.96 standard errors) covers the truth, per key, for the ``standard_error`` the
   toolkit reports (the sensors' error models: the encoder's quantisation error on the fitted
   angle) and for ``standard_error_white``, over all seeds and over the fits in the truth's basin
   (the fit's cost at or below the truth's); the mean and spread of the z-scores.  Target:
   >= 90 % per key for ``standard_error``.  The seeds run on ``--workers`` processes.  And per
   seed (:func:`_linear_error`): the fit's error against the linear one, the Gauss-Newton step
   -(J^T J)^+ J^T r from the truth (J and r at the truth, the initial state's columns included),
   and that step from the gauge's residuals alone, in the fit's standard errors.  When the first
   agree and the gauge's part is small, the estimate's error is a linear image of the encoder's
   quantisation error, which is what the reported covariance models.

One warm call is profiled (cProfile) to tell the multiple-shooting IPOPT phase from the
single-shooting SciPy ``least_squares`` phase.

Run: ``python benchmarks/identify.py [--seeds N] [--coverage-duration S] [--workers N]
[--v-stick V] [--restarts N] [--fresh-cache] [--quick]``.  ``--v-stick`` sets the stick band of
the start and of the rig (the same model), ``--restarts`` the coverage fits' restarts.
"""

from __future__ import annotations

import argparse
import cProfile
import math
import os
import pstats
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _record import Record  # noqa: E402

import flexdesign.analysis.identify as estimator  # noqa: E402
from flexdesign.analysis.errors import IdentificationFailed  # noqa: E402
from flexdesign.analysis.identify import (  # noqa: E402
    Identification,
    identify,
    noise_levels,
    simulate_record,
    synthetic_log,
)
from flexdesign.analysis.identify_model import residuals  # noqa: E402
from flexdesign.closedloop import sampled_loop  # noqa: E402
from flexdesign.params import ParameterSet, key_value, load_preset  # noqa: E402
from flexdesign.rig import RigLog  # noqa: E402

#: The start: the preset with a drive lag (so that drive.tau_e is a symbol of the model).
START = load_preset().with_overrides({"drive": {"tau_e": 0.5e-3}})
#: The arm the synthetic rig logs.
TRUTH = START.with_overrides({"drive": {"tau_e": 1e-3},
                              "plant": {"F_C": 5.0, "F_SC": 0.9, "F_V": 1.1, "J_h": 0.3,
                                        "zeta_1": 0.02}})
#: The coverage's restarts (``--restarts``; empty: identify's default).
RESTARTS: dict[str, int] = {}
#: The six keys of issue 25.
SIX = ("plant.F_C", "plant.F_SC", "plant.F_V", "plant.J_h", "plant.zeta_1", "drive.tau_e")
#: The issue's targets.
TARGET_WALL_S = 60.0
TARGET_COVERAGE = 0.90
Z95 = 1.96


def voltage(duration: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Sample times and the voltage: multisine (2.5 V RMS, lines every 0.5 Hz from 0.5 Hz below
    60 Hz, phases drawn from ``seed``) plus a +-8 V square wave at 0.25 Hz."""
    h = START.sensors.period
    t = h * np.arange(int(round(duration / h)))
    lines = np.arange(0.5, 60.0, 0.5)
    phase = np.random.default_rng(seed).uniform(0.0, 2.0 * np.pi, lines.size)
    ms = np.sin(2.0 * np.pi * np.outer(t, lines) + phase).sum(axis=1)
    return t, 2.5 * ms / ms.std() + 8.0 * np.sign(np.sin(2.0 * np.pi * 0.25 * t))


def rig(duration: float, seed: int) -> RigLog:
    """The log of the synthetic rig: TRUTH run open loop, read by its sensors."""
    t, u = voltage(duration, seed)
    return synthetic_log(TRUTH, t, u, seed=seed + 1000, name=f"seed{seed}")


def _load() -> str:
    return "load average " + "/".join(f"{x:.2f}" for x in os.getloadavg())


def _files(folder: Path) -> set[Path]:
    return set(folder.rglob("*.so")) if folder.exists() else set()


def _timed(params: ParameterSet, log: RigLog, keys: Sequence[str]) -> tuple[float, Identification]:
    begin = time.perf_counter()
    fit = identify(params, [log], list(keys))
    return time.perf_counter() - begin, fit


def _exponent(x: Sequence[float], y: Sequence[float]) -> float:
    """Slope of log y against log x (least squares)."""
    return float(np.polyfit(np.log(x), np.log(y), 1)[0])


def _start_for(keys: Sequence[str]) -> ParameterSet:
    """The truth with ``keys`` at their start values: a fit of fewer keys than six is then of the
    right model (the keys not estimated at their true values), not of a mismatched one."""
    if set(keys) == set(SIX):
        return START
    overrides: dict[str, dict[str, float]] = {}
    for key in keys:
        section, _, name = key.partition(".")
        value = key_value(START, key)
        if math.isnan(value) and name.startswith("zeta_"):  # unset: the modes' plant.zeta
            value = key_value(START, "plant.zeta")
        overrides.setdefault(section, {})[name] = value
    return TRUTH.with_overrides(overrides)


def speed(rec: Record, duration: float, cache: Path) -> tuple[float, Identification]:
    """Item 8: cold and warm ``identify`` of six keys against the plain simulation."""
    log = rig(duration, seed=0)
    before = _files(cache)
    cold, _ = _timed(START, log, SIX)
    compiled = len(_files(cache) - before)
    rec.figure("identify_cold_s", round(cold, 2),
               f"{cold:.2f} (first call in the process, {duration:g} s log, 6 keys; "
               + (f"compiled {compiled} new libraries into the disk cache" if compiled else
                  "its compiled functions were already in the disk cache")
               + f"; {_load()})")
    warm, fit = _timed(START, log, SIX)
    rec.figure("identify_warm_s", round(warm, 2),
               f"{warm:.2f} ({duration:g} s log, 6 keys, {fit.iterations} iterations "
               f"(IPOPT + least-squares evaluations), status {fit.status}; {_load()})")
    simulate_record(TRUTH, log)
    begin = time.perf_counter()
    simulate_record(TRUTH, log)
    sim = time.perf_counter() - begin
    rec.figure("simulate_record_s", round(sim, 4),
               f"{sim:.4f} (the plain simulation of the same {duration:g} s log, warm)")
    rec.figure("identify_over_simulation", round(warm / sim),
               f"{warm / sim:.0f} (warm identify / warm simulation)")
    verdict = "meets" if warm <= TARGET_WALL_S else "does not meet"
    rec.figure("meets_target_60s", warm <= TARGET_WALL_S,
               f"{verdict} the target of <= {TARGET_WALL_S:g} s wall ({warm:.1f} s warm, "
               f"{cold:.1f} s cold; {os.cpu_count()} cores, {_load()})")
    return warm, fit


class _TimedSolver:
    """An NLP solver that keeps the wall time of its calls (its stats are the solver's)."""

    def __init__(self, solver: Any) -> None:
        self.solver, self.wall_s = solver, 0.0

    def __call__(self, **kwargs: Any) -> Any:
        begin = time.perf_counter()
        out = self.solver(**kwargs)
        self.wall_s += time.perf_counter() - begin
        return out

    def stats(self) -> dict[str, Any]:
        return self.solver.stats()


def profile(rec: Record, duration: float) -> None:
    """Where one warm call spends its time: identify's direct callees by cumulative time, and
    the IPOPT solve's callbacks (its problem's solver timed, the estimator unchanged)."""
    log = rig(duration, seed=0)
    identify(START, [log], list(SIX))  # warm: this length's accumulated functions
    original = estimator._build_problem
    problems = []

    built: list[float] = []

    def build(*args: Any, **kwargs: Any) -> Any:
        begin = time.perf_counter()
        problem = original(*args, **kwargs)
        built.append(time.perf_counter() - begin)
        problem.solver = _TimedSolver(problem.solver)
        problems.append(problem)
        return problem

    estimator._build_problem = build
    prof = cProfile.Profile()
    try:
        prof.enable()
        fit = identify(START, [log], list(SIX))
        prof.disable()
    finally:
        estimator._build_problem = original
    stats = pstats.Stats(prof).stats  # type: ignore[attr-defined]
    top = next(k for k in stats if k[2] == "identify" and k[0].endswith("identify.py"))
    total = stats[top][3]
    rec.table(["callee of identify", "calls", "cumulative s", "share"],
              title=f"profile of one warm identify ({duration:g} s log, 6 keys; cProfile, "
                    f"total {total:.2f} s)")
    rows = []
    for func, (_, _, _, _, callers) in stats.items():
        if top in callers:
            nc, ct = callers[top][1], callers[top][3]
            mine = Path(func[0]).resolve() == Path(__file__).resolve()  # the wrappers above
            name = {"build": "_build_problem", "__call__": "the IPOPT solve"}.get(func[2], "")
            rows.append((ct, nc, name if mine and name else f"{Path(func[0]).name}:{func[2]}"))
    for ct, nc, name in sorted(rows, reverse=True)[:6]:
        rec.row([name, str(nc), f"{ct:.2f}", f"{ct / total:.0%}"])
    refine = sum(v[3] for k, v in stats.items()
                 if k[2] == "_refine" and k[0].endswith("identify.py"))
    build_s = sum(built)
    ipopt = sum(pr.solver.wall_s for pr in problems)
    sts = [pr.solver.stats() for pr in problems]
    iters = sum(st["iter_count"] for st in sts)
    rec.figure("profile_ipopt_share", round(ipopt / total, 3),
               f"{ipopt / total:.0%} multiple shooting (the IPOPT solves of {len(problems)} first "
               f"windows: {ipopt:.2f} s, {iters} iterations, "
               f"{', '.join(st['return_status'] for st in sts)}) + {build_s / total:.0%} "
               f"building their NLPs ({build_s:.2f} s)")
    rec.figure("profile_least_squares_share", round(refine / total, 3),
               f"{refine / total:.0%} single shooting (scipy least_squares with the "
               f"sensitivities, _refine, every window and horizon: {refine:.2f} s; the kept "
               f"fit's {fit.iterations} iterations and evaluations)")
    rec.table(["IPOPT callback", "calls", "wall [s]", "share of the solves"],
              title="the IPOPT solves of the profiled call (all first windows)")
    spent = 0.0
    for name in ("nlp_f", "nlp_g", "nlp_grad_f", "nlp_jac_g", "nlp_hess_l"):
        wall = sum(float(st.get(f"t_wall_{name}", 0.0)) for st in sts)
        spent += wall
        calls = sum(int(st.get(f"n_call_{name}", 0)) for st in sts)
        rec.row([name, str(calls), f"{wall:.2f}", f"{wall / ipopt:.0%}"])
    rec.row(["IPOPT itself (the KKT systems' factorisations, the line search)", "",
             f"{ipopt - spent:.2f}", f"{(ipopt - spent) / ipopt:.0%}"])


def growth(rec: Record, lengths: Sequence[float], key_counts: Sequence[int],
           keys_duration: float, known: dict[float, tuple[float, Identification]]) -> None:
    """Wall time against the log length (six keys) and the number of keys; ``known``: calls
    already timed by length (the speed figure's warm call), not repeated."""
    rec.table(["log [s]", "samples", "identify [s]", "iterations", "s per log second",
               "s per iteration"],
              title="growth with the log length (6 keys)")
    walls: list[float] = []
    lengths_done: list[float] = []
    for duration in lengths:
        try:
            wall, fit = known.get(duration) or _timed(START, rig(duration, seed=0), SIX)
        except IdentificationFailed as exc:
            rec.row([f"{duration:g}", "", f"IdentificationFailed: {exc}", "", "", ""])
            continue
        lengths_done.append(duration)
        walls.append(wall)
        rec.row([f"{duration:g}", str(fit.samples),
                 f"{wall:.2f}" + (" (the speed figure's warm call)" if duration in known else ""),
                 str(fit.iterations), f"{wall / duration:.2f}",
                 f"{wall / max(fit.iterations, 1):.2f}"])
    if len(lengths_done) > 1:
        a = _exponent(lengths_done, walls)
        rec.figure("length_exponent", round(a, 2),
                   f"{a:.2f} (time ~ length^a, least squares on log-log over "
                   f"{', '.join(f'{d:g}' for d in lengths_done)} s)")
    log = rig(keys_duration, seed=0)
    warmup = rig(1.0, seed=0)
    rec.table(["keys", "names", "identify [s]", "iterations", "s per iteration"],
              title=f"growth with the number of keys ({keys_duration:g} s log; the keys not "
                    "estimated at their true values)")
    walls, counts_done = [], []
    for n in key_counts:
        keys = SIX[:n]
        start = _start_for(keys)
        try:
            identify(start, [warmup], list(keys))  # compiles this key set's functions
        except IdentificationFailed:
            pass  # compiled all the same
        try:
            wall, fit = _timed(start, log, keys)
        except IdentificationFailed as exc:
            rec.row([str(n), ", ".join(keys), f"IdentificationFailed: {exc}", "", ""])
            continue
        counts_done.append(n)
        walls.append(wall)
        rec.row([str(n), ", ".join(keys), f"{wall:.2f}", str(fit.iterations),
                 f"{wall / max(fit.iterations, 1):.2f}"])
    if len(counts_done) > 1:
        b = _exponent(counts_done, walls)
        rec.figure("keys_exponent", round(b, 2),
                   f"{b:.2f} (time ~ keys^b, least squares on log-log; the iterations vary with "
                   "the key set, so this is indicative)")


def _truth_cost(log: RigLog) -> float:
    """The weighted cost 1/2 sum r^2 of the truth from its initial state (at rest at 0): what a
    fit that found the truth's basin ends at or below."""
    ys = simulate_record(TRUTH, log, x0=np.zeros(sampled_loop(TRUTH, ideal=True).n_plant))
    r = (ys - np.vstack([log.theta, log.gauge])) / noise_levels(START)[:, None]
    return 0.5 * float(np.sum(r * r))


def _linear_error(log: RigLog, truth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """At the truth, from rest at 0 (module docstring, item 3): the keys' Gauss-Newton step and
    the step from the gauge's residuals alone."""
    loop = sampled_loop(START, ideal=True)
    est = estimator.estimation_keys(START, list(SIX), loop=loop)
    sigma = noise_levels(START)
    r, jac = residuals(loop, tuple(k.symbol for k in est), [log], truth,
                       [np.zeros(loop.n_plant)], loop.parameter_vector(START), sigma)
    jac = jac[:, np.linalg.norm(jac, axis=0) > 0]
    col = np.linalg.norm(jac, axis=0)
    gain = (np.linalg.pinv(jac / col) / col[:, None])[:len(SIX)]  # keys per weighted residual
    return -gain @ r, -gain[:, 1::2] @ r[1::2]


def _seed(seed: int, duration: float) -> dict[str, Any]:
    """One coverage seed: the fit of its log against the truth (or why it failed), with BLAS on
    one thread: a fit's estimate depends on the round-off of its linear algebra (a stick event
    made or unmade), so the seeds' results must not depend on how many run at a time."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(1):
        return _fit_seed(seed, duration)


def _fit_seed(seed: int, duration: float) -> dict[str, Any]:
    truth = np.array([key_value(TRUTH, k) for k in SIX])
    log = rig(duration, seed)
    truth_cost = _truth_cost(log)
    begin = time.perf_counter()
    try:
        fit = identify(START, [log], list(SIX), **RESTARTS)
    except IdentificationFailed as exc:
        return {"seed": seed, "wall": time.perf_counter() - begin, "failed": str(exc)}
    wall = time.perf_counter() - begin
    linear, gauge = _linear_error(log, truth)
    return {"seed": seed, "wall": wall, "gap": fit.cost - truth_cost,
            "z": (fit.estimate - truth) / fit.standard_error,
            "z_white": (fit.estimate - truth) / fit.standard_error_white,
            "linear": linear / fit.standard_error, "gauge": gauge / fit.standard_error}


def coverage(rec: Record, seeds: int, duration: float, workers: int) -> None:
    """Item 7: coverage of the 95 % intervals over ``seeds`` logs, both standard errors; the
    seeds on ``workers`` processes."""
    rec.table(["seed", "wall [s]", "cost - truth's cost", *(f"z {k}" for k in SIX),
               "max abs(z - linear z)", "max abs(gauge's z)"],
              title=f"z = (estimate - truth) / standard_error per seed ({duration:g} s logs, "
                    f"{workers} at a time); the fit's cost minus the cost of the truth from its "
                    "initial state (above 0: the optimiser missed the truth's basin); the "
                    "linear error from the truth and its gauge part in the same standard errors "
                    "(module docstring)")
    if workers > 1:
        from concurrent.futures import ProcessPoolExecutor
        with ProcessPoolExecutor(workers) as pool:
            results = list(pool.map(_seed, range(seeds), [duration] * seeds))
    else:
        results = [_seed(seed, duration) for seed in range(seeds)]
    fitted = [r for r in results if "failed" not in r]
    failed = [r["seed"] for r in results if "failed" in r]
    for r in results:
        if "failed" in r:
            rec.row([str(r["seed"]), f"{r['wall']:.1f}", f"IdentificationFailed: {r['failed']}",
                     *[""] * (len(SIX) + 2)])
            continue
        rec.row([str(r["seed"]), f"{r['wall']:.1f}", f"{r['gap']:+.1f}",
                 *(f"{v:+.2f}" for v in r["z"]),
                 f"{np.max(np.abs(r['z'] - r['linear'])):.2f}",
                 f"{np.max(np.abs(r['gauge'])):.2f}"])
    above = [r["seed"] for r in fitted if r["gap"] > 0]
    done = len(fitted)
    rec.figure("coverage_above_truth_cost", len(above),
               f"{len(above)} of {done} fits end above the truth's cost"
               + (f" (seeds {above})" if above else ""))
    rec.figure("coverage_seeds", done, f"{done} of {seeds} seeds fitted ({duration:g} s logs); "
               + (f"IdentificationFailed for seeds {failed}" if failed else "no failure"))
    walls = [r["wall"] for r in fitted]
    if walls:
        rec.figure("coverage_fit_wall_s", round(float(np.median(walls)), 1),
                   f"{np.median(walls):.1f} (median wall of one fit, {min(walls):.1f}-"
                   f"{max(walls):.1f}; {workers} fits at a time)")
    if not done:
        return
    zr = np.array([r["z"] for r in fitted])
    zw = np.array([r["z_white"] for r in fitted])
    basin = np.array([r["gap"] <= 0 for r in fitted])
    rec.table(["key", "truth", "coverage (standard_error)", "... in the truth's basin",
               "coverage (white)", "within 3 standard errors", "z mean +- std (standard_error)",
               "z mean +- std (white)"],
              title=f"coverage of the 95 % intervals over {done} seeds (and over the "
                    f"{int(basin.sum())} fits in the truth's basin)")
    worst = 1.0
    for i, key in enumerate(SIX):
        cr = float(np.mean(np.abs(zr[:, i]) <= Z95))
        cw = float(np.mean(np.abs(zw[:, i]) <= Z95))
        cb = float(np.mean(np.abs(zr[basin, i]) <= Z95)) if basin.any() else math.nan
        c3 = float(np.mean(np.abs(zr[:, i]) <= 3.0))
        worst = min(worst, cr)
        rec.row([key, f"{key_value(TRUTH, key):g}", f"{cr:.0%}", f"{cb:.0%}", f"{cw:.0%}", f"{c3:.0%}",
                 f"{zr[:, i].mean():+.2f} +- {zr[:, i].std(ddof=1) if done > 1 else math.nan:.2f}",
                 f"{zw[:, i].mean():+.2f} +- {zw[:, i].std(ddof=1) if done > 1 else math.nan:.2f}"])
        rec.doc["figures"][f"coverage_{key}"] = {"value": cr, "text": f"{cr:.0%}"}
        rec.doc["figures"][f"coverage_basin_{key}"] = {"value": cb, "text": f"{cb:.0%}"}
        rec.doc["figures"][f"coverage_white_{key}"] = {"value": cw, "text": f"{cw:.0%}"}
    verdict = "meets" if worst >= TARGET_COVERAGE and not failed else "does not meet"
    rec.figure("coverage_worst_key", worst,
               f"{worst:.0%} ({verdict} the target of >= {TARGET_COVERAGE:.0%} per key for "
               f"standard_error over {done} of {seeds} seeds)")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=60.0,
                    help="log length of the speed figure, s (default 60)")
    ap.add_argument("--seeds", type=int, default=40, help="seeds of the coverage (default 40)")
    ap.add_argument("--coverage-duration", type=float, default=12.0,
                    help="log length of each coverage seed, s (default 12)")
    ap.add_argument("--v-stick", type=float, default=None,
                    help="friction.v_stick of the start and the rig, rad/s, in every part "
                         "(default: the preset's)")
    ap.add_argument("--restarts", type=int, default=None,
                    help="identify's restarts in the coverage's fits (default: identify's)")
    ap.add_argument("--workers", type=int, default=2,
                    help="processes the coverage seeds run on (default 2; 1: serially)")
    ap.add_argument("--fresh-cache", action="store_true",
                    help="compile into an empty cache folder, so that the cold call compiles")
    ap.add_argument("--skip", default="", help="parts not to run, comma-separated "
                    "(speed, profile, growth, coverage)")
    ap.add_argument("--quick", action="store_true",
                    help="a short run for the tests: 4 s logs, 2 seeds, 1-2 keys")
    args = ap.parse_args(argv)
    if args.quick:
        args.duration, args.coverage_duration, args.seeds = 4.0, 4.0, min(args.seeds, 2)
    global START, TRUTH
    if args.v_stick is not None:  # before the coverage's workers fork
        START, TRUTH = (c.with_overrides({"friction": {"v_stick": args.v_stick}})
                        for c in (START, TRUTH))
    if args.restarts is not None:
        RESTARTS["restarts"] = args.restarts
    skip = {s.strip() for s in args.skip.split(",") if s.strip()}
    held = tempfile.TemporaryDirectory(prefix="flexdesign-cache-") if args.fresh_cache else None
    if held is not None:
        os.environ["FLEXDESIGN_CACHE"] = held.name
    from flexdesign.compile import cache_dir
    rec = Record("identify", __doc__)
    rec.line(f"{os.cpu_count()} cores, OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS', '-')}; "
             f"{_load()} at the start; disk cache {'fresh' if held else cache_dir()}; "
             f"friction.v_stick = {START.friction.v_stick:g} rad/s, restarts "
             f"{RESTARTS.get('restarts', 'identify default')}")
    known = {}
    if "speed" not in skip:
        known[args.duration] = speed(rec, args.duration, cache_dir())
    if "profile" not in skip:
        profile(rec, args.coverage_duration)
    if "growth" not in skip:
        if args.quick:
            growth(rec, [args.duration], [1, 2], args.duration, known)
        else:
            growth(rec, [10.0, 20.0, 40.0, args.duration], [1, 2, 4, 6], 20.0, known)
    if "coverage" not in skip:
        coverage(rec, args.seeds, args.coverage_duration, max(1, args.workers))
    rec.line(f"{_load()} at the end")
    rec.write()
    if held is not None:
        held.cleanup()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
