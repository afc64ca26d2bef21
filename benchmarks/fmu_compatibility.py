"""The FMU compatibility table: every variant through the importers at hand, as measured.

For each kind (closed loop, plant, controller) x FMI 2.0 / 3.0 x Co-Simulation / Model Exchange
x sampled / continuous timing: FMPy's validation, then ``flexdesign validate-fmu`` (FMPy
``simulate_fmu``: Co-Simulation at communication steps of 1 ms and 10 ms, Model Exchange with
CVode ``rtol = 1e-8``) against the matching in-process run, over ``--duration`` seconds.  Prints
one Markdown row per variant and the FMPy version.  When ``libcosimpy`` is
installed, the FMI 2.0 Co-Simulation closed loop and the SSP archive also run in libcosim (FMI
Library's parser, a Jacobi master), against the in-process loop (the SSP: with one more sample
of computation delay, which a Jacobi master adds).  When fmusim's sources are beside the
checkout (``../shared/tools/fmusim``, see :mod:`flexdesign.fmu.fmusim`), every variant also runs
in fmusim, the FMI project's reference simulator: Co-Simulation at 1 ms and 10 ms, Model
Exchange with CVODE (rtol 1e-8), against the same in-process run and tolerances.

Run: ``python benchmarks/fmu_compatibility.py [--duration S] [--config FILE] [--only KIND]``.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np
from _record import Record

from flexdesign.errors import SimulationDiverged
from flexdesign.fmu import fmusim, libcosim
from flexdesign.fmu.errors import FmusimUnavailable
from flexdesign.fmu.export import FMI_VERSIONS, INTERFACES, KINDS, TIMINGS, export_kind
from flexdesign.fmu.ssp import export_ssp
from flexdesign.fmu.validate import validate_against_simulation, validate_fmu_file
from flexdesign.params import load_params
from flexdesign.simulate import simulate

__all__ = ["main"]


def main(argv: list[str] | None = None) -> int:
    """Export every variant, run it, print the table."""
    import fmpy

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=30.0, help="scenario length [s]")
    parser.add_argument("--config", type=Path, default=None, help="parameter TOML file")
    parser.add_argument("--only", choices=KINDS, default=None, help="one kind only")
    args = parser.parse_args(argv)
    params = load_params(args.config)
    rec = Record("fmu_compatibility", __doc__)
    rec.line(f"FMPy {fmpy.__version__}, {args.duration:g} s, "
             f"{'ideal' if params.sensors.ideal else 'realistic'} sensors")
    runners = [None]
    source = fmusim.locate(Path(__file__).resolve().parents[1])
    try:
        if source is None:
            raise FmusimUnavailable("sources not beside the checkout (../shared/tools/fmusim)")
        runners.append(fmusim.Fmusim(fmusim.build(source)))
    except FmusimUnavailable as exc:
        rec.line(f"fmusim rows left out: {exc}")
    rec.table(["kind", "FMI", "interface", "timing", "validation problems", "importer run",
               "max abs deviation", "result"])
    with tempfile.TemporaryDirectory(prefix="flexdesign_compat_") as tmp:
        for kind in (args.only,) if args.only else KINDS:
            for timing in TIMINGS:
                if kind == "plant" and timing == "continuous":
                    continue  # the same plant
                for version in FMI_VERSIONS:
                    for interface in INTERFACES:
                        path = export_kind(kind, params, Path(tmp) / f"{kind}.fmu",
                                           fmi_version=version, interface=interface,
                                           timing=timing, reference_duration=1.0,
                                           with_compatibility_files=False)
                        problems = len(validate_fmu_file(path))
                        for runner in runners:
                            report = validate_against_simulation(path, params,
                                                                 duration=args.duration,
                                                                 runner=runner)
                            _rows(rec, report, kind, version, interface, timing, problems)
        if libcosim.available():
            _libcosim_rows(rec, params, args.duration, Path(tmp))
    rec.write()
    return 0


def _rows(rec: Record, report, kind: str, version: int, interface: str, timing: str,
          problems: int) -> None:
    """The rows of one variant's runs through one importer."""
    variant = [kind, f"{version}.0", interface.upper(), timing, str(problems)]
    for run in report.runs:
        name = next(n for n in ("theta", "u_applied", "u_command", "u") if n in run.deviations)
        rec.row(variant + [run.label, f"{name} {run.deviations[name]:.1e}",
                           "pass" if not run.problems else "FAIL"])
    if not report.runs:
        rec.row(variant + ["-", "-", f"FAIL: {'; '.join(report.problems)}"])


def _compare(run, name: str, params, duration: float) -> tuple[str, bool]:
    """max |run - in-process| on the sample grid (or where both stopped, when the in-process loop
    diverges) and whether they agree."""
    try:
        ref = simulate(params, duration=duration)
    except SimulationDiverged as exc:
        agree = not run.completed and abs(run.time[-1] - exc.time) <= 2 * params.sensors.period
        return f"stops at {run.time[-1]:.3f} s, in process diverges at {exc.time:.3f} s", agree
    k = np.rint(run.time / params.sensors.period).astype(int)
    ok = k < ref.t.size
    dev = float(np.max(np.abs(run[name][ok] - ref["theta"][k[ok]])))
    return f"θ {dev:.1e}", run.completed and dev <= 1e-9


def _libcosim_rows(rec: Record, params, duration: float, tmp: Path) -> None:
    label = f"libcosim (libcosimpy {libcosim.version()}), step 1 ms"
    delayed = params.with_overrides(
        {"sensors": {"computation_delay": params.sensors.computation_delay + 1}})
    path = export_kind("closed-loop", params, tmp / "closed-loop.fmu", fmi_version=2,
                       interface="cs", timing="sampled", reference_duration=1.0,
                       with_compatibility_files=False)
    ssp = export_ssp(params, tmp / "loop.ssp", stop_time=duration)
    rows = (("closed-loop", libcosim.run_fmu(path, duration=duration, step=1e-3,
                                             outputs=["theta"]), "theta", params, ""),
            ("SSP (plant + controller)", libcosim.run_ssp(ssp, duration=duration, step=1e-3,
                                                          outputs={"plant": ["theta"]}),
             "plant.theta", delayed, " (delay + 1)"))
    for what, run, name, reference, note in rows:
        parse = [line for line in run.errors if "FMI Library" in line]
        text, agree = _compare(run, name, reference, duration)
        rec.row([what, "2.0", "CS", "sampled", f"{len(parse)} (FMI Library)", label,
                 f"{text}{note}", "pass" if agree and not parse else "FAIL"])


if __name__ == "__main__":
    raise SystemExit(main())
