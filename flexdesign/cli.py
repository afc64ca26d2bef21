"""The ``flexdesign`` command line: one library call per subcommand.

Exit codes: 0 success; 1 checked and failed; 2 bad input (naming the option or key and the rule);
130 interrupted (a study prints the command that continues it).  Every option is defined once, in
:data:`flexdesign.options.OPTIONS` (default ``None``: the library's value); a subcommand is a
function ``_<name>(args)`` and a row of :data:`COMMANDS` naming its options.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Callable, Iterable
from pathlib import Path

from . import defaults as D
from .errors import ParameterError, SimulationDiverged
from .files import check_writable
from .options import (
    CHECK,
    EXIT_BAD_INPUT,
    EXIT_FAILED,
    EXIT_INTERRUPTED,
    EXIT_OK,
    OUT_OPTIONAL,
    STUDY,
    Parser,
    add_option,
    out_default,
)
from .params import load_params
from .progress import counter, reporting
from .study import StudyFolder, fraction_progress

__all__ = ["main", "COMMANDS"]

def _out(args: argparse.Namespace) -> Path:
    """The --out path (default: the command's own ``results/<command>``, or the file in it its
    row names, :func:`flexdesign.options.out_default`), checked creatable and writable before
    any work."""
    entry = next(e for e in COMMANDS[args.command][3] if e.partition("=")[0] == "out")
    file = entry.partition("=")[2].removeprefix("file:")
    suffix = Path(file).suffix if file else None
    out = Path(args.out or out_default(args.command, entry, vars(args)))
    if suffix is not None and out.suffix != suffix:
        raise ParameterError(f"--out: must end in {suffix}, got {out}")
    return check_writable(out, name="--out", folder=suffix is None)


def _shown(path: str | Path) -> str:
    """``path`` relative to the current directory when it is under it, else absolute."""
    full, here = Path(os.path.abspath(path)), Path.cwd()
    return str(full.relative_to(here)) if full.is_relative_to(here) else str(full)


def _wrote(paths: Iterable[str | Path], note: str = "") -> None:
    """Print the files a command wrote, every command the same way: ``wrote A, B, ... (note)``."""
    print("wrote " + ", ".join(map(_shown, paths)) + (f" ({note})" if note else ""))


def _given(options, **names: str) -> dict:
    """Library keyword -> option value, for the options given (in args or a study's inputs)."""
    get = options.get if isinstance(options, dict) else lambda k: getattr(options, k, None)
    return {key: get(dest) for key, dest in names.items() if get(dest) is not None}


def _check_kwargs(options, params) -> dict:
    """The check's criteria given; --max-modes below link.modes + 2 is refused (not raised)."""
    kw, low = _given(options, **CHECK), params.link.modes + 2
    if kw.get("max_modes", low) < low:
        raise ParameterError(f"--max-modes: must be >= link.modes + 2 = {low} (convergence "
                             f"compares N with N + 1 and N + 2), got {kw['max_modes']}")
    return kw


def _backend(args: argparse.Namespace):
    from .batch import make_backend
    return make_backend(workers=args.workers, scheduler=args.scheduler, backend=args.backend, dask=True)


def _reported(args: argparse.Namespace, out: Path, paths: Iterable[str | Path], params=None) -> list:
    """``paths`` and the folder's ``report.html`` (:func:`flexdesign.htmlreport.write_report`,
    with the command line and ``params``)."""
    from .htmlreport import write_report
    return [*paths, write_report(out, command=args.argv, params=params)]


def _study(args: argparse.Namespace, names: tuple[str, ...], may_change: tuple[str, ...] = ()):
    """(inputs, folder, resume) of the study (:meth:`flexdesign.study.StudyFolder.open`)."""
    out = None if args.resume else _out(args)
    inputs, folder = StudyFolder.open(args.command, {k: getattr(args, k) for k in names}, out=out,
                                      resume=args.resume, may_change=may_change)
    args.resume_command = folder.resume_command  # printed on Ctrl-C
    return inputs, folder.path, args.resume is not None


def _reproduce(args: argparse.Namespace) -> int:
    from .experiment import run_experiment, write_outputs
    out = _out(args)
    result = run_experiment(load_params(args.config), progress=fraction_progress(),
                            **_given(args, duration="duration"))
    print(result.summary())
    _wrote(_reported(args, out, write_outputs(result, out), result.params))
    return EXIT_OK


def _run(args: argparse.Namespace) -> int:
    from flexdesign.analysis.shaping import resolve_shaper

    from .experiment import run_law, write_outputs
    from .inputsignals import read_voltage
    out = _out(args)
    params, shaper = resolve_shaper(load_params(args.config))
    voltage = args.voltage and read_voltage(args.voltage, what="--voltage",
                                            period=params.sensors.period)
    duration = _given(args, duration="duration") or ({"duration": float(voltage.t[-1])}
                                                     if voltage else {})
    result = run_law(params, progress=fraction_progress(), shaper_source=shaper.get("source", "configured"),
                     voltage=voltage or None, **duration)
    print(result.summary())
    _wrote(_reported(args, out, write_outputs(result, out), params))
    return EXIT_OK


def _identify(args: argparse.Namespace) -> int:
    from flexdesign.analysis.identified import identify_report, write_identification
    from flexdesign.analysis.identify import identify

    from .rig import read_log, spec_for
    out = _out(args)
    spec_out = (check_writable(args.uncertainty_out, name="--uncertainty-out", folder=False)
                if args.uncertainty_out else None)
    params = load_params(args.config)
    logs = [read_log(path, params, spec_for(path, args.log_spec)) for path in args.data]
    validate = [read_log(path, params, spec_for(path, args.log_spec)) for path in args.validate or ()]
    ident = identify(params, logs, args.estimate, **_given(args, starts="starts", seed="seed",
                                                               restarts="restarts"))
    report = identify_report(params, ident, logs, validate=validate,
                             sources=[args.config or "(preset)"])
    print(report.summary())
    _wrote(_reported(args, out, write_identification(out, params=params, ident=ident, report=report,
                                                      uncertainty_out=spec_out), params))
    return EXIT_OK


def _modes(args: argparse.Namespace) -> int:
    from .frequencies import natural_frequencies
    nf = natural_frequencies(load_params(args.config), **_given(args, modes="modes"))
    print(json.dumps(nf.as_dict(), indent=2) if args.json else nf.summary())
    return EXIT_OK


def _verify(args: argparse.Namespace) -> int:
    from flexdesign.derivation.report import run_checks, summary_lines, write_report

    from .controllers import get_law, law_for
    params = load_params(args.config)
    law = law_for(params)
    if not law.same_table(get_law("adaptive")):
        raise ParameterError(f"--config: verify checks the paper's derivation and its law's stability "
                             f"proof; the config's law is {law.name!r}, which has no proof here")
    out = _out(args)
    results = run_checks(progress=counter("checks", unit="check"))
    paths = _reported(args, out, write_report(out, results=results), params)
    print("\n".join(summary_lines(results)))
    _wrote(paths)
    if args.strict and (failed := [r.id for r in results if r.status == "fails"]):
        print(f"FAILED (--strict): {len(failed)} check(s) fail: {', '.join(failed)}")
        return EXIT_FAILED
    return EXIT_OK


def _analyze(args: argparse.Namespace) -> int:
    from flexdesign.analysis.report import write_analysis
    out, params = _out(args), load_params(args.config)
    written = write_analysis(params, out, progress=lambda m: print(f"  {m}", file=sys.stderr))
    print(written.check.headline())
    _wrote(_reported(args, out, [*written.plots, written.path], params))
    return EXIT_OK


def _check(args: argparse.Namespace) -> int:
    from flexdesign.analysis.check import check_stability
    from flexdesign.analysis.report import write_check
    from flexdesign.analysis.shaping import resolve_shaper

    from .dwells import dwells_summary

    params = load_params(args.config)
    out = args.out and _out(args)
    kw = _check_kwargs(args, params) if args.modes is None else _given(args, **CHECK)
    result = check_stability(params, **kw, **_given(args, modes="modes"))
    print(result.summary() + ("" if result.converged is None else "\n\nconvergence in the number of "
          "modes (two added modes within the tolerances):\n" + result.convergence_table()))
    print("\n" + dwells_summary(resolve_shaper(params)[0]))
    if out:
        _wrote(_reported(args, out, [write_check(result, params, out)], params))
    if result.converged is False:
        print(f"flexdesign check: the margins did not converge in the number of modes by "
              f"N = {result.max_modes}, so the verdict cannot be trusted", file=sys.stderr)
    return EXIT_OK if result.passed else EXIT_FAILED


def _robustness(args: argparse.Namespace) -> int:
    from flexdesign.analysis.robustness import LinearVerdicts, run_robustness

    from .uncertainty import load_uncertainty
    inputs, out, resume = _study(args, ("config", "uncertainty", "runs", "seed", "duration",
                                        "no_linear", "check_modes", "design", *CHECK.values()))
    if "uncertainty" not in inputs:
        raise ParameterError("--uncertainty: required (or --resume DIR)")
    params = load_params(inputs.get("config"))
    spec = load_uncertainty(inputs["uncertainty"], params).with_options(
        runs=inputs.get("runs"), seed=inputs.get("seed"))
    linear = None if inputs.get("no_linear") else LinearVerdicts(
        **_check_kwargs(inputs, params), **_given(inputs, modes="check_modes"))
    with _backend(args) as backend:
        print(f"robustness: {spec.runs} runs, seed {spec.seed}, {', '.join(spec.keys)} varied; "
              f"{backend.description}" + ("" if linear is None else "; linear check per run"))
        result = run_robustness(params, spec, linear=linear, backend=backend, out_dir=out,
                                resume=resume, inputs=inputs,
                                **_given(inputs, duration="duration", design="design"),
                                **_given(args, chunk_size="chunk_size"))
    print(result.summary())
    _wrote(_reported(args, out, result.paths, params))
    if (limit := args.max_failure_probability) is not None and not result.failure_probability <= limit:
        print(f"FAILED: failure probability {result.failure_probability:.3f} > {limit:g}")
        return EXIT_FAILED
    return EXIT_OK


def _tune(args: argparse.Namespace) -> int:
    from flexdesign.analysis.tune import default_tune_spec, load_tune_spec, run_tune
    inputs, out, resume = _study(args, ("config", "spec", "seed", "budget", *CHECK.values()),
                                 may_change=("budget",))
    params = load_params(inputs.get("config"))
    spec = load_tune_spec(inputs["spec"], params) if "spec" in inputs else default_tune_spec(params)
    spec = spec.with_options(budget=inputs.get("budget"), seed=inputs.get("seed"), flags=True,
                             **_check_kwargs(inputs, params))
    with _backend(args) as backend:
        print(f"tune: {spec.describe()}; {backend.description}")
        result = run_tune(params, spec, backend=backend, out_dir=out, resume=resume, inputs=inputs)
    print(result.summary())
    _wrote(_reported(args, out, result.paths, params))
    return EXIT_OK if result.best is not None else EXIT_FAILED


def _export_fmu(args: argparse.Namespace) -> int:
    from flexdesign.fmu.export import compatibility_paths, export_kind
    from flexdesign.fmu.validate import describe_fmu
    out = _out(args)
    if args.kind == "plant" and args.timing is not None:
        raise ParameterError("--timing: applies to the closed loop and the controller; the plant "
                             "has no controller, leave it out")
    path = export_kind(args.kind, load_params(args.config), out, **_given(
        args, fmi_version="fmi_version", interface="interface", timing="timing",
        reference_duration="duration", platforms="platforms", until_divergence="until_divergence"))
    _wrote([path, *compatibility_paths(path)], note=describe_fmu(path))
    return EXIT_OK


def _compare(args: argparse.Namespace) -> int:
    from flexdesign.analysis.compare import compare_items, run_compare, write_compare
    from flexdesign.analysis.robustness import LinearVerdicts

    from .uncertainty import load_uncertainty
    args.laws = args.laws and [_law_file_absolute(text) for text in args.laws]
    inputs, out, resume = _study(args, ("laws", "config", "shaper", "duration", "uncertainty", "runs",
                                        "seed", *CHECK.values()))
    base = load_params(inputs.get("config"))
    items = compare_items(base, inputs.get("laws") or D.COMPARE_LAWS, shaper=inputs.get("shaper"))
    if "uncertainty" not in inputs and ("runs" in inputs or "seed" in inputs):
        raise ParameterError("--runs, --seed: draw the uncertainty runs; give --uncertainty SPEC.toml")
    spec = None if "uncertainty" not in inputs else load_uncertainty(
        inputs["uncertainty"], base).with_options(runs=inputs.get("runs"), seed=inputs.get("seed"))
    with _backend(args) as backend:
        result = run_compare(base, items, uncertainty=spec, backend=backend,
                             linear=LinearVerdicts(**_check_kwargs(inputs, base)),
                             progress=lambda m: print(f"  {m}", file=sys.stderr), out_dir=out,
                             resume=resume, inputs=inputs, **_given(inputs, duration="duration"))
    print(result.summary(), end="")
    _wrote(_reported(args, out, write_compare(result, out), base))
    return EXIT_OK


def _report(args: argparse.Namespace) -> int:
    from .htmlreport import write_report
    _wrote([write_report(Path(args.folder))], note="rebuilt from the folder's files")
    return EXIT_OK


def _law_file_absolute(text: str) -> str:
    """A ``--laws`` item with its file (``FILE.toml``, ``file.py:Class``) made absolute, so that a
    resumed comparison finds it from any folder (the label stays the file's stem or the class)."""
    spec, plus, shaper = text.partition("+")
    name, colon, cls = spec.partition(":")
    if spec.endswith(".toml"):
        spec = os.path.abspath(spec)
    elif colon and name.endswith(".py"):
        spec = f"{os.path.abspath(name)}:{cls}"
    return spec + plus + shaper


def _validate_fmu(args: argparse.Namespace) -> int:
    from flexdesign.fmu.validate import validate_against_simulation
    report = validate_against_simulation(Path(args.file), load_params(args.config),
                                         **_given(args, duration="duration"))
    print(report.summary())
    return EXIT_OK if report.passed else EXIT_FAILED


def _excite(args: argparse.Namespace) -> int:
    from flexdesign.analysis.excite import errors_summary, run_excite
    params = load_params(args.config)
    out = _out(args)
    excitation, errors, paths = run_excite(params, out, flags=True, **_given(
        args, keys="keys", duration="duration", band="band", amplitude="amplitude",
        angle_range="angle_range", mode="mode", seed="seed"))
    print(excitation.summary())
    print(errors_summary(errors, params))
    _wrote(paths)
    return EXIT_OK


def _export_ssp(args: argparse.Namespace) -> int:
    from flexdesign.fmu.ssp import export_ssp
    out = _out(args)
    path = export_ssp(load_params(args.config), out, **_given(args, fmi_version="fmi_version"))
    _wrote([path], note="plant + controller Co-Simulation FMUs, connections, parameter set")
    return EXIT_OK


def _export_c(args: argparse.Namespace) -> int:
    from flexdesign.fmu.standalone import export_c
    out = _out(args)
    params = load_params(args.config)
    library = export_c(params, out, **_given(args, real="real", duration="duration"))
    print(library.summary())
    survives = True
    if library.real == "float":
        from flexdesign.fmu.precision import single_precision
        report = single_precision(params, library.folder, duration=args.duration or D.DURATION_S)
        print(report.summary())
        survives = report.survives
    _wrote([library.folder], note=f"{len(library.files)} files: make check builds and replays")
    return EXIT_OK if survives else EXIT_FAILED


_FMU_OUT = "out=file:{kind}.fmu"  # export-fmu's --out: results/export-fmu/<kind>.fmu
#: name -> (runner, what it does, example, options); ``out`` and ``duration`` carry their subject and
#: default: ``out`` the command's own folder results/<name>, ``out=file:NAME`` the file NAME in it
#: (``{kind}``: the option's value; :func:`flexdesign.options.out_default`).
COMMANDS: dict[str, tuple[Callable[[argparse.Namespace], int], str, str, tuple[str, ...]]] = {
    "reproduce": (_reproduce, "simulate the paper's experiment: the adaptive controller and two baselines",
                  "flexdesign reproduce", ("config", "duration=each run", "out")),
    "run": (_run, "simulate the configured law on the configured reference (the paper's trajectory, "
            "or [trajectory] kind = \"file\"), or with --voltage the open loop: metrics (tip "
            "included), time series, run.png", "flexdesign run --config "
            "examples/controllers/pd_strain.toml\n  flexdesign run --voltage u.csv    # open loop",
            ("config", "voltage", "duration=the run", "out")),
    "identify": (_identify, "grey-box estimation of model keys from rig logs, with standard errors, "
                 "identifiability, fit and residual whiteness", "flexdesign identify --data "
                 "results/run/log.csv --estimate plant.F_C,plant.F_V,plant.J_h",
                 ("config", "data", "estimate", "validate", "log_spec", "starts", "restarts",
                  "seed", "uncertainty_out", "out")),
    "modes": (_modes, "natural frequencies (exact and N-mode) for clamped and free hub",
              "flexdesign modes --modes 5 --json", ("config", "modes", "json")),
    "verify": (_verify, "machine-check the paper's derivation and proof (a report: exit 0 whatever it "
               "finds, unless --strict)", "flexdesign verify", ("config", "out", "strict")),
    "analyze": (_analyze, "linear analysis: margins, poles, filter, noise, spillover, gain maps, and "
                "the check's verdict (a report: exit 0 whatever it finds)",
                "flexdesign analyze --config my_gains.toml", ("config", "out")),
    "check": (_check, "stability check of a gain set, converged in the number of modes (exit 1 when it "
              "fails)", "flexdesign check --config examples/checked_gains.toml\n  flexdesign check "
              "--modes 3    # fixed N\n  flexdesign check --out results/check    # with report.html",
              ("config", *CHECK.values(), "modes", OUT_OPTIONAL)),
    "robustness": (_robustness, "Monte Carlo robustness of a gain set over an uncertainty spec",
                   "flexdesign robustness --uncertainty examples/uncertainty.toml --workers 2",
                   ("config", "uncertainty", "runs", "duration=each run", *CHECK.values(), "check_modes",
                    "no_linear", "design", "max_failure_probability", "chunk_size", *STUDY)),
    "tune": (_tune, "tune controller gains: pass the check on every scenario, least worst-case error and "
             "noise (CMA-ES)", "flexdesign tune --workers 2\n  flexdesign tune --resume "
             + out_default("tune"),
             ("config", "spec", "budget", *CHECK.values(), *STUDY)),
    "export-fmu": (_export_fmu, "export an FMU of the closed loop, the plant or the controller",
                   "flexdesign export-fmu --kind closed-loop --fmi-version 3 --interface me",
                   ("config", "kind", "fmi_version", "interface", "timing",
                    "duration=the reference output shipped in the FMU", "until_divergence", "platforms",
                    _FMU_OUT)),
    "compare": (_compare, "compare laws on the same arm: nominal run, converged check and, with an "
                "uncertainty spec, failure probabilities on the same draws", "flexdesign compare --laws "
                "examples/tuned_gains.toml,pd_strain,lqg+zvd --uncertainty examples/uncertainty.toml\n"
                "  flexdesign compare --laws lqg --shaper zvd\n  flexdesign compare --resume "
                + out_default("compare"),
                ("laws", "config", "shaper", "duration=each run", "uncertainty", "runs", *CHECK.values(),
                 *STUDY)),
    "validate-fmu": (_validate_fmu, "validate an FMU and compare it with the in-process model",
                     "flexdesign validate-fmu "
                     + out_default("export-fmu", _FMU_OUT, {"kind": "closed-loop"}),
                     ("file", "config", "duration=the runs")),
    "excite": (_excite, "design an identification experiment for the configured arm: a voltage (open "
               "loop) or a reference (closed loop), its plot, the predicted standard errors",
               "flexdesign excite --duration 60 --band 0.5,80 --amplitude 3 --keys plant.F_C,"
               "plant.F_V\n  flexdesign excite --mode closed-loop --amplitude 0.02",
               ("config", "duration=the experiment", "band", "amplitude", "angle_range", "keys",
                "mode", "seed", "out")),
    "export-c": (_export_c, "export the configured law as a standalone C99 library (init, step, "
                 "reset, run-time parameters; a replay main, a Makefile, a README) for the rig's "
                 "microcontroller or real-time PC",
                 "flexdesign export-c --config examples/controllers/pid_notch.toml --out "
                 "results/controller-c\n  flexdesign export-c --real float",
                 ("config", "real", "duration=the trace shipped with the library", "out")),
    "report": (_report, "(re)build report.html of a result folder from its files (run, reproduce, "
               "check, analyze, robustness, tune, compare, identify, verify)",
               "flexdesign report results/reproduce", ("folder",)),
    "export-ssp": (_export_ssp, "export the plant and controller FMUs, wired, with their parameters, as "
                   "an SSP", "flexdesign export-ssp", ("config", "fmi_version", "out=file:closed-loop.ssp")),
}


def _build_parser() -> argparse.ArgumentParser:
    fmt = argparse.RawDescriptionHelpFormatter
    parser = Parser(prog="flexdesign", formatter_class=fmt, epilog="example:\n  flexdesign "
                     "reproduce", description="Design, verify and export controllers for a "
                     "flexible-link arm with joint friction (Erfanian & Kabganian 2009).")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    for name, (run, help_, example, options) in COMMANDS.items():
        p = sub.add_parser(name, help=help_, description=help_, formatter_class=fmt,
                           epilog=f"example:\n  {example}")
        for entry in options:
            add_option(p, entry, name)
        p.set_defaults(run=run, parser=p)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit code."""
    from flexdesign.analysis.errors import IdentificationFailed
    from flexdesign.fmu.errors import FmuExportError, FmuSimulationError, FmuValidationError
    try:
        args, extra = _build_parser().parse_known_args(argv)
        if extra:  # reported with the subcommand's usage, not the top-level one
            args.parser.error(f"unrecognized arguments: {' '.join(extra)}")
    except SystemExit as exc:  # --help, or a bad option (reported already)
        return exc.code if isinstance(exc.code, int) else EXIT_BAD_INPUT
    name = f"flexdesign {args.command}"
    args.argv = ["flexdesign", *(sys.argv[1:] if argv is None else argv)]
    try:
        with reporting(name, whole_process=argv is None):  # steps, progress, the time in all
            return args.run(args)
    except (ParameterError, OSError) as exc:
        text = exc if isinstance(exc, ParameterError) else f"{exc.strerror or exc}: {exc.filename or ''}"
        print(f"{name}: error: {str(text).rstrip(': ')}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except (SimulationDiverged, FmuExportError, FmuSimulationError, FmuValidationError,
            IdentificationFailed) as exc:
        print(f"{name}: {exc}", file=sys.stderr)
        for problem in getattr(exc, "problems", None) or getattr(exc, "messages", ()):
            print(f"  - {problem}", file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt:
        resume = getattr(args, "resume_command", None)
        print(f"{name}: interrupted" + (f"; continue with: {resume}" if resume else ""), file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
