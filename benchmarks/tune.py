"""Benchmark: the default tuning run serially, on a 2-worker Dask cluster and on a 2-process pool.

``flexdesign tune`` (the built-in spec, ``--budget``, default the spec's 600) on each backend, in
one run of this script: the wall time of each, and whether the three ``tuned.toml`` are the same
byte for byte (tuning is a function of configuration, spec and seed), and whether the tuned gains
are those of ``examples/tuned_gains.toml``.  The figures (also written to
``benchmarks/results/tune.json``)::

    <backend>_wall_s: W          wall time of the whole run (search and validation)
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
import tempfile
import tomllib
from pathlib import Path

from _record import Record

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
    with tempfile.TemporaryDirectory(prefix="flexdesign_tune_") as tmp:
        root = args.records_of or args.out or Path(tmp)
        tuned, reports = {}, {}
        for name, options in backends.items():
            out = root / name
            code = 0 if args.records_of else flexdesign(["tune", *budget, "--out", str(out), *options])
            if code != 0:
                rec.line(f"{name}: flexdesign tune exited {code}")
                rec.write()
                return code
            tuned[name] = (out / "tuned.toml").read_bytes()
            reports[name] = json.loads((out / "tune_report.json").read_text())
            rec.figure(f"{name}_wall_s", round(reports[name]["wall_time_s"], 1),
                       f"{reports[name]['wall_time_s']:.1f} ({reports[name]['backend']})")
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


if __name__ == "__main__":
    raise SystemExit(main())
