"""Benchmark: ``flexdesign.analysis.check.check_stability`` against the reference computation, same run.

The check computes its rows from one linearisation per operating point at the cap N, truncated to
each N (:mod:`flexdesign.analysis.truncation`), with the margins from eigenvalue problems
(:mod:`flexdesign.analysis.crossovers`); it analyses a loop only when the convergence study reads
it, names poles only when a failure is read, and analyses once the loops two points share to the
bit (:mod:`flexdesign.analysis.check`, "How the rows are computed").  Baseline: the same check
with the reference rows (``check._sweep_rows``: a linearisation per N and point, margins from
frequency sweeps (:func:`flexdesign.analysis.margins.loop_margins`) - the check as it was before),
swapped into the same function, so both see the same machine.  The two are timed alternately (one
baseline call, then the fast path ``--ratio`` times) and medians are reported: wall time, and CPU
time of this process, which a loaded shared machine disturbs less.  The figures::

    converged_check_ms: X           median wall time, converged check of the paper preset: the
                                    verdicts, as a study's runs use it (``lag_margin=False``)
    baseline_converged_check_ms: Y  the same with the reference rows
    converged_check_cpu_ms          the same two from CPU time
    converged_check_speedup: Y / X  (and the same from CPU time)
    converged_checked_ms ...        examples/checked_gains.toml, with its baseline and speedup
    fixed_n{N}_ms                   fixed-N checks, N = 3 .. 8 (N = 3 with its baseline)
    max_gm_diff_db, max_pm_diff_deg, max_dm_rel_diff   largest differences of the margins between
                                    the two, over every loop of every row of the three checks
    same_verdicts: True             stability, failures, N used, convergence identical
    converged_<set>_lag_margin_cpu_ms  the check with its lag margins (``flexdesign check``, the
                                    robustness columns; :mod:`flexdesign.analysis.lag`), CPU ms

BLAS threads matter on a loaded 2-core machine: run with ``OPENBLAS_NUM_THREADS=1`` for the
serial figure (the batch engine's setting); the script prints the setting it ran with.  The
figures are also written to ``benchmarks/results/check.json``.

Run: ``python benchmarks/check.py [--repeat R] [--ratio K]``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

from _record import Record

import flexdesign.analysis.check as check
from flexdesign.analysis.check import check_stability
from flexdesign.params import load_params

ROOT = Path(__file__).resolve().parents[1]


def _timed(fun):
    wall, cpu = time.perf_counter(), time.process_time()
    out = fun()
    return 1e3 * (time.perf_counter() - wall), 1e3 * (time.process_time() - cpu), out


def _compare(fun, repeat: int, ratio: int) -> dict:
    """Median wall and CPU ms of ``fun`` with the fast rows and with the reference rows,
    alternating (``ratio`` fast calls per reference call), after one warm call of each."""
    fast, ref = [], []
    out = {}
    for rows, key in ((check._eigen_rows, "fast"), (check._sweep_rows, "ref")):
        check._ROWS = rows
        out[key] = fun()  # warm: model functions of each structure built
    try:
        for _ in range(repeat):
            check._ROWS = check._sweep_rows
            ref.append(_timed(fun)[:2])
            check._ROWS = check._eigen_rows
            fast += [_timed(fun)[:2] for _ in range(ratio)]
    finally:
        check._ROWS = check._eigen_rows
    med = {name: (statistics.median(t[0] for t in ts), statistics.median(t[1] for t in ts))
           for name, ts in (("fast", fast), ("ref", ref))}
    return {"fast": med["fast"], "ref": med["ref"], "results": (out["fast"], out["ref"])}


def _differences(a, b) -> tuple[float, float, float, bool]:
    """Largest |dGM| dB, |dPM| deg, relative dDM over all rows; whether the verdicts are equal."""
    same = (a.passed, a.converged, a.modes_used, [r.modes for r in a.convergence]) == \
        (b.passed, b.converged, b.modes_used, [r.modes for r in b.convergence])
    gm = pm = dm = 0.0
    for ra, rb in zip(a.convergence, b.convergence, strict=True):
        for va, vb in zip(ra.verdicts, rb.verdicts, strict=True):
            same &= va.stable == vb.stable and bool(va.failures) == bool(vb.failures)
            for name in ("gain_margin_db", "phase_margin_deg", "delay_margin_s"):
                x, y = getattr(va, name), getattr(vb, name)
                same &= (x is None) == (y is None)
                if x is None or y is None:
                    continue
                if name == "gain_margin_db":
                    gm = max(gm, abs(x - y))
                elif name == "phase_margin_deg":
                    pm = max(pm, abs(x - y))
                else:
                    dm = max(dm, abs(x - y) / abs(y))
    return gm, pm, dm, same


def _figures(rec: Record, name: str, c: dict) -> None:
    (fw, fc), (rw, rc) = c["fast"], c["ref"]
    rec.figure(f"{name}_ms", round(fw, 1), f"{fw:.1f}")
    rec.figure(f"baseline_{name}_ms", round(rw, 1), f"{rw:.1f}")
    rec.figure(f"{name}_cpu_ms", round(fc, 1), f"{fc:.1f} (baseline {rc:.1f})")
    rec.figure(f"{name}_speedup", round(rw / fw, 1), f"{rw / fw:.1f} (CPU time {rc / fc:.1f})")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7, help="baseline calls per check (medians)")
    ap.add_argument("--ratio", type=int, default=3, help="fast calls per baseline call")
    args = ap.parse_args()
    rec = Record("check", __doc__)
    rec.line(f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}")
    paper = load_params(None)
    checked = load_params(str(ROOT / "examples" / "checked_gains.toml"))
    diffs = []

    for name, what, fun in (("converged_check", "paper preset",
                             lambda: check_stability(paper, lag_margin=False)),
                            ("converged_checked", "checked_gains",
                             lambda: check_stability(checked, lag_margin=False)),
                            ("fixed_n3", "paper preset, N = 3",
                             lambda: check_stability(paper, modes=3, lag_margin=False))):
        c = _compare(fun, args.repeat, args.ratio)
        res = c["results"][0]
        rec.line(f"{what}: N used {res.modes_used}, visited "
                 f"{res.convergence[0].modes}..{res.convergence[-1].modes}")
        _figures(rec, name, c)
        diffs.append(_differences(*c["results"]))
    check._ROWS = check._eigen_rows
    for n in range(4, 9):
        check_stability(paper, modes=n, lag_margin=False)
        ms = statistics.median(
            _timed(lambda n=n: check_stability(paper, modes=n, lag_margin=False))[0]
            for _ in range(args.repeat))
        rec.figure(f"fixed_n{n}_ms", round(ms, 1), f"{ms:.1f}")
    for i, key in enumerate(("max_gm_diff_db", "max_pm_diff_deg", "max_dm_rel_diff")):
        worst = max(d[i] for d in diffs)
        rec.figure(key, worst, f"{worst:.1e}")
    rec.figure("same_verdicts", all(d[3] for d in diffs))
    for name, params in (("paper", paper), ("checked", checked)):
        check_stability(params)
        ms = statistics.median(_timed(lambda p=params: check_stability(p))[1]
                               for _ in range(args.repeat))
        rec.figure(f"converged_{name}_lag_margin_cpu_ms", round(ms, 1), f"{ms:.1f}")
    rec.write()


if __name__ == "__main__":
    main()
