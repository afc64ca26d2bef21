"""Every option of the ``flexdesign`` command line, defined once: flag, type, metavar or choices,
and help (:data:`OPTIONS`), with the groups several subcommands share (:data:`CHECK`,
:data:`STUDY`).  Options default to ``None``, leaving the value to the library; the help quotes
the defaults from :mod:`flexdesign.defaults`.  A bad value exits 2 naming the option and the rule.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable

from . import defaults as D
from .schema import MAX_MODES

__all__ = ["OPTIONS", "CHECK", "STUDY", "Parser", "add_option", "EXIT_OK", "EXIT_FAILED",
           "EXIT_BAD_INPUT", "EXIT_INTERRUPTED"]

#: Exit codes: success; checked and failed; bad input; interrupted.
EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130


class Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # exit 2 naming the option (no "argument" prefix)
        self.print_usage(sys.stderr)
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message.removeprefix('argument ')}\n")


def _number(low: float, *, integer: bool = False, strict: bool = False,
            high: float = math.inf) -> Callable[[str], float]:
    """argparse type: a finite number (an integer) >= low (> low when strict), <= high."""
    rule = f"{'an integer' if integer else 'a number'} {'>' if strict else '>='} {low:g}" + (
        "" if high == math.inf else f" and <= {high:g}")

    def parse(text: str) -> float:
        try:
            value = int(text) if integer else float(text)
        except ValueError:
            value = math.nan
        if not (math.isfinite(value) and (value > low if strict else value >= low) and value <= high):
            raise argparse.ArgumentTypeError(f"must be {rule}, got {text}")
        return value
    return parse


_N, _I, _M = _number(1, integer=True), _number(0, integer=True), _number(1, integer=True, high=MAX_MODES)


def _names(text: str) -> list[str]:
    """argparse type: a comma-separated list of names (none empty)."""
    names = [n.strip() for n in text.split(",")]
    if not all(names):
        raise argparse.ArgumentTypeError(f"must be a comma-separated list of names, got {text!r}")
    return names


def _o(kind, meta: str | tuple | None, help_: str, **kw) -> dict:
    """An option: its type (or ``bool``: a flag), metavar (or a tuple of choices), help."""
    kw |= {"action": "store_true"} if kind is bool else {"type": kind} if kind else {}
    kw |= {"choices": meta} if isinstance(meta, tuple) else {"metavar": meta} if meta else {}
    return kw | {"help": help_}


#: Every option: dest -> argparse keywords (flag: --dest with dashes unless given).  ``out`` and
#: ``duration`` take their subject and default from the subcommand's row.
OPTIONS: dict[str, dict] = {
    "config": _o(None, "FILE", "TOML file overriding preset keys (default: preset erfanian2009)"),
    "out": _o(None, None, "output {what} (default {default})"),
    "duration": _o(_number(0, strict=True), "S", f"simulated time of {{what}}, s (default {D.DURATION_S:g})"),
    "modes": _o(_M, "N", "number of assumed modes N (default: link.modes; check: converged from there)"),
    "json": _o(bool, None, "print JSON instead of a table"),
    "strict": _o(bool, None, "exit 1 when a check fails (neither statement nor correction holds); for CI"),
    "min_phase_margin": _o(_number(0), "DEG", "required phase margin of the check, deg (default "
                           f"{D.MIN_PHASE_MARGIN_DEG:g}; tune: the spec's)"),
    "min_gain_margin": _o(_number(0), "DB", "required |gain margin| of the check, dB (default "
                          f"{D.MIN_GAIN_MARGIN_DB:g}; tune: the spec's)"),
    "delay_samples": _o(_I, "N", "computation delay of the check's sampled loop, samples (default "
                        f"{D.DELAY_SAMPLES}; tune: the spec's)"),
    "max_modes": _o(_M, "N", "cap of the check's convergence in N, at least link.modes + 2 (default "
                    f"{D.MAX_CHECK_MODES}; tune: the spec's)"),
    "uncertainty": _o(None, "SPEC.toml", "the uncertainty spec (examples/uncertainty.toml; robustness: "
                      "unless --resume)"),
    "runs": _o(_N, "N", "number of runs (default: the spec's)"),
    "check_modes": _o(None, ("converged", "run"), "N of the check: converged from the run's N (default, "
                      "as flexdesign check) or the run's N only"),
    "no_linear": _o(bool, None, "skip the linear check per run"),
    "design": _o(None, ("nominal", "own"), "what each draw's law is designed on: the nominal plant, "
                 "that design held on every draw (default), or the drawn plant itself (a controller "
                 "that knows the true plant)"),
    "max_failure_probability": _o(_number(0, high=1), "P", "exit 1 when the failure probability exceeds P"),
    "chunk_size": _o(_N, "N", "runs per task (default: 4 per worker, at most 20)"),
    "spec": _o(None, "TUNE.toml", "tuning spec (default: analysis/tune_default.toml)"),
    "budget": _o(_N, "EVALS", "gain sets to evaluate (default: the spec's; may be raised on --resume)"),
    "seed": _o(_I, "S", "master seed of the study (default: the spec's)"),
    "workers": _o(_N, "N", "parallel workers: Dask LocalCluster of N processes, or a process pool "
                  "with --backend processes (default: serial)"),
    "backend": _o(None, ("dask", "processes"), "with --workers: Dask (default) or local process pool"),
    "scheduler": _o(None, "ADDR", "a Dask scheduler tcp://host:port (its workers import flexdesign)"),
    "resume": _o(None, "DIR", "continue the interrupted study in DIR (inputs from DIR/study.json)"),
    "kind": _o(None, ("closed-loop", "plant", "controller"), "the closed loop, the plant alone (input "
               "u) or the controller alone (inputs: true signals)", required=True),
    "fmi_version": _o(int, (2, 3), f"FMI version (default {D.FMI_VERSION})"),
    "interface": _o(None, ("cs", "me"), f"Co-Simulation or Model Exchange (default {D.FMU_INTERFACE})"),
    "timing": _o(None, ("sampled", "continuous"), "closed loop and controller: the 1 kHz digital "
                 f"controller or the continuous one (default {D.FMU_TIMING})"),
    "file": _o(None, "FILE", "the FMU (exported by flexdesign export-fmu)", flag="file"),
    "platforms": _o(None, "{native,all,LIST}", "binaries to ship: this machine's (default), all, or a "
                    "comma-separated list of x86_64-linux, x86_64-windows, aarch64-linux, x86_64-darwin, "
                    "aarch64-darwin (mingw-w64, gcc-aarch64-linux-gnu, PyPI's ziglang); a missing "
                    "compiler exits 2"),
    "laws": _o(_names, "LAW,...", "laws to compare, comma-separated: a name (adaptive, pd_strain, lqg, "
               "file.py:Class) at its defaults or a config FILE.toml (its [controller]), each optionally "
               f"+SHAPER (lqg+zvd); default {','.join(D.COMPARE_LAWS)}"),
    "shaper": _o(None, ("zv", "zvd", "ei"), "shape every law's reference (designed from its own loop)"),
}
#: The check's criteria: library keyword -> option (check, robustness, tune).
CHECK = {"min_phase_margin_deg": "min_phase_margin", "min_gain_margin_db": "min_gain_margin",
         "delay_samples": "delay_samples", "max_modes": "max_modes"}
#: Options of the resumable studies (robustness, tune; compare has all but --resume).
STUDY = ("seed", "workers", "backend", "scheduler", "out", "resume")


def add_option(p: argparse.ArgumentParser, entry: str, command: str) -> None:
    name, _, detail = entry.partition("=")
    kw = dict(OPTIONS[name])
    what, _, default = detail.partition(":") if name == "out" else (detail, "", "")
    default = D.OUT_DIR if what == "folder" else f"{D.OUT_DIR}/{default or command}"
    kw["help"] = kw["help"].format(what=what or "folder", default=default)
    if name == "out":
        kw["metavar"] = "FILE" if what == "file" else "DIR"
    p.add_argument(kw.pop("flag", "--" + name.replace("_", "-")), **kw)
