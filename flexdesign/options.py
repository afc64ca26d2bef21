"""Every option of the ``flexdesign`` command line, defined once: flag, type, metavar or choices,
and help (:data:`OPTIONS`), its rule (:data:`RULES_OF`, in the vocabulary of
:mod:`flexdesign.schema`), with the groups several subcommands share (:data:`CHECK`,
:data:`STUDY`).  Options default to ``None``, leaving the value to the library; the help quotes
the defaults from :mod:`flexdesign.defaults`.  A bad value exits 2 naming the option and the rule.

An option's help speaks of the command it is shown in: a text with ``{command}`` (and, for
``--out`` and ``--duration``, ``{what}`` and ``{default}``) filled per command, or one text per
command (a dict; ``"*"``: every other command).  Every command writes into its own folder,
``results/<command>`` (:func:`out_default`).
"""

from __future__ import annotations

import argparse
import re
import sys
from collections.abc import Callable, Mapping

from . import defaults as D
from .errors import ParameterError
from .fmu.inputs import INPUTS as FMU_INPUTS
from .schema import CHECK_CRITERIA, DURATION, EXCITATION_MODE, MAX_MODES, FieldInfo, from_text

__all__ = ["OPTIONS", "RULES_OF", "CHECK", "STUDY", "OUT_OPTIONAL", "Parser", "add_option", "out_default",
           "EXIT_OK", "EXIT_FAILED", "EXIT_BAD_INPUT", "EXIT_INTERRUPTED"]

#: Exit codes: success; checked and failed; bad input; interrupted.
EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130


class Parser(argparse.ArgumentParser):
    """The parser of the command line and of each subcommand: a bad option exits 2."""

    def error(self, message: str) -> None:
        """Exit 2 with ``message``, which names the option (without argparse's "argument")."""
        self.print_usage(sys.stderr)
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message.removeprefix('argument ')}\n")


def _typed(info: FieldInfo) -> Callable[[str], object]:
    """argparse type of an option under ``info``'s rule (:func:`flexdesign.schema.from_text`): a
    bad value reads ``--option: <rule sentence>, got <text>``, as a config key's does."""
    def parse(text: str) -> object:
        try:
            return from_text(info, text)
        except ParameterError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
    parse.__name__ = info.rule  # argparse names the type in its own messages
    return parse


#: The rules of the options that take a value (dest -> FieldInfo): :func:`add_option` gives each
#: the type ``_typed`` of its entry; the check's criteria are
#: :data:`flexdesign.schema.CHECK_CRITERIA`, the FMU options' ``flexdesign.fmu.inputs.INPUTS``.
RULES_OF: dict[str, FieldInfo] = {
    "duration": DURATION,
    "modes": FieldInfo("", "number of assumed modes", "count", max_count=MAX_MODES),
    "runs": FieldInfo("", "number of runs", "count"),
    "max_failure_probability": FieldInfo("", "largest failure probability", "probability"),
    "chunk_size": FieldInfo("", "runs per task", "count"),
    "budget": FieldInfo("", "gain sets to evaluate", "count", min_count=D.TUNE_MIN_POPULATION,
                        why="one CMA-ES generation: at least the spec's population, itself >= "
                            f"{D.TUNE_MIN_POPULATION}"),
    "seed": FieldInfo("", "seed", "seed"),
    "workers": FieldInfo("", "parallel workers", "count"),
    "laws": FieldInfo("", "laws to compare", "names"),
    "min_phase_margin": CHECK_CRITERIA["min_phase_margin_deg"],
    "min_gain_margin": CHECK_CRITERIA["min_gain_margin_db"],
    "delay_samples": CHECK_CRITERIA["delay_samples"],
    "max_modes": CHECK_CRITERIA["max_modes"],
    "estimate": FieldInfo("", "keys to estimate", "names"),
    "starts": FieldInfo("", "solver starts", "count"),
    "restarts": FieldInfo("", "restarts from the estimate", "count", min_count=0),
    "band": FieldInfo("Hz", "the multisine's band LOW,HIGH", "names"),
    "amplitude": FieldInfo("V or rad", "peak of the multisine", "positive"),
    "angle_range": FieldInfo("rad", "hub-angle range LOW,HIGH", "names"),
    "keys": FieldInfo("", "keys to estimate", "names"),
    # the FMU package's choices (flexdesign.fmu.inputs.INPUTS)
    **{name: FMU_INPUTS[name] for name in ("kind", "fmi_version", "interface", "timing", "real")},
}


def _o(kind, meta: str | tuple | None, help_: str | Mapping[str, str], **kw) -> dict:
    """An option: its type (or ``bool``: a flag), metavar (or a tuple of choices), help (a text,
    or per command a text, ``"*"`` for every other command)."""
    kw |= {"action": "store_true"} if kind is bool else {"type": kind} if kind else {}
    kw |= {"choices": meta} if isinstance(meta, tuple) else {"metavar": meta} if meta else {}
    return kw | {"help": help_}


#: Whose check the check's criteria are, per command that takes them.
_CHECK_OF = {"check": "the check", "robustness": "each run's check",
             "tune": "the check on every scenario", "compare": "every law's check (nominal and per draw)"}


def _criterion(text: str, key: str, default: float) -> dict[str, str]:
    """Help of one of the check's criteria per command: ``text`` with ``{of}`` (whose check) and
    its default (tune: the spec's ``constraints.<key>``)."""
    return {c: text.replace("{of}", of) + (f" (default: the spec's constraints.{key})" if c == "tune"
                                           else f" (default {default:g})") for c, of in _CHECK_OF.items()}


#: Every option: dest -> argparse keywords (flag: --dest with dashes unless given).  ``out`` and
#: ``duration`` take their subject and default from the subcommand's row.
OPTIONS: dict[str, dict] = {
    "config": _o(None, "FILE", "TOML file overriding preset keys (default: preset erfanian2009)"),
    "out": _o(None, None, "output {what} (default {default})"),
    "duration": _o(None, "S", f"simulated time of {{what}}, s (default {D.DURATION_S:g})"),
    "modes": _o(None, "N", {"check": "check at this number of assumed modes N only (default: converged "
                           "in N, from link.modes up to --max-modes)",
                           "*": "number of assumed modes N (default: link.modes)"}),
    "json": _o(bool, None, "print JSON instead of a table"),
    "strict": _o(bool, None, "exit 1 when a check fails (neither statement nor correction holds); for CI"),
    "min_phase_margin": _o(None, "DEG", _criterion("required phase margin of {of}, deg",
                                                         "min_phase_margin_deg", D.MIN_PHASE_MARGIN_DEG)),
    "min_gain_margin": _o(None, "DB", _criterion("required |gain margin| of {of}, dB",
                                                       "min_gain_margin_db", D.MIN_GAIN_MARGIN_DB)),
    "delay_samples": _o(None, "N", _criterion("computation delay of the sampled loop in {of}, samples",
                                            "delay_samples", D.DELAY_SAMPLES)),
    "max_modes": _o(None, "N", _criterion("cap of the convergence in N of {of}, at least link.modes + 2",
                                        "max_modes", D.MAX_CHECK_MODES)),
    "uncertainty": _o(None, "SPEC.toml", {
        "robustness": "the uncertainty spec: what varies, the number of runs, the seed (e.g. "
                      "examples/uncertainty.toml); required unless --resume",
        "compare": "an uncertainty spec (e.g. examples/uncertainty.toml): every law also runs on the "
                   "same draws of the plant (default: none, nominal runs and checks only)"}),
    "runs": _o(None, "N", {"robustness": "number of runs (default: the uncertainty spec's runs)",
                         "compare": "number of draws every law runs on (default: the uncertainty "
                                    "spec's runs; needs --uncertainty)"}),
    "check_modes": _o(None, ("converged", "run"), "N of the check: converged from the run's N (default, "
                      "as flexdesign check) or the run's N only"),
    "no_linear": _o(bool, None, "skip the linear check per run"),
    "design": _o(None, ("nominal", "own"), "what each draw's law is designed on: the nominal plant, "
                 "that design held on every draw (default), or the drawn plant itself (a controller "
                 "that knows the true plant)"),
    "max_failure_probability": _o(None, "P", "exit 1 when the failure probability exceeds P"),
    "chunk_size": _o(None, "N", "runs per task (default: 4 per worker, at most 20)"),
    "spec": _o(None, "TUNE.toml", "tuning spec (default: analysis/tune_default.toml)"),
    "budget": _o(None, "EVALS", "gain sets to evaluate, at least the spec's population (one CMA-ES "
                 f"generation; >= {D.TUNE_MIN_POPULATION}, 10 for the built-in spec and the paper's "
                 "law) (default: the spec's budget; may be raised on --resume)"),
    "seed": _o(None, "S", {"excite": "where the multisine starts in its period, a circular shift "
                                     "(default 0; the same seed, the same signal)",
                           "tune": "seed of the CMA-ES search (default: the spec's seed)",
                         "robustness": "master seed of the draws (default: the uncertainty spec's seed)",
                         "compare": "master seed of the draws (default: the uncertainty spec's seed; "
                                    "needs --uncertainty)",
                         "identify": "seed of the spread starts and of the restarts (default 0)"}),
    "workers": _o(None, "N", "parallel workers: Dask LocalCluster of N processes, or a process pool "
                  "with --backend processes (default: serial)"),
    "backend": _o(None, ("dask", "processes"), "with --workers: Dask (default) or local process pool"),
    "scheduler": _o(None, "ADDR", "a Dask scheduler tcp://host:port (its workers import flexdesign)"),
    "resume": _o(None, "DIR", "continue the interrupted {command} study in DIR, keeping what it "
                 "finished (inputs from DIR/study.json)"),
    "kind": _o(None, FMU_INPUTS["kind"].choices, "the closed loop, the plant alone (input "
               "u) or the controller alone (inputs: true signals)", required=True),
    "fmi_version": _o(None, FMU_INPUTS["fmi_version"].choices, {
        "export-ssp": f"FMI version of the plant and controller FMUs (default {D.FMI_VERSION})",
        "*": f"FMI version (default {D.FMI_VERSION})"}),
    "interface": _o(None, FMU_INPUTS["interface"].choices,
                    f"Co-Simulation or Model Exchange (default {D.FMU_INTERFACE})"),
    "timing": _o(None, FMU_INPUTS["timing"].choices, "closed loop and controller: the 1 kHz digital "
                 f"controller or the continuous one (default {D.FMU_TIMING})"),
    "file": _o(None, "FILE", "the FMU (exported by flexdesign export-fmu)", flag="file"),
    "real": _o(None, FMU_INPUTS["real"].choices, "precision the library computes in: double (the "
               "toolkit's numbers bit for bit) or float (a single-precision FPU: the deviation is "
               "measured, in the open loop and in closed loop with the plant FMU, into "
               "precision.json; exit 1 when a figure of the run moves by more than 1 %%) "
               f"(default {D.C_REAL})"),
    "folder": _o(None, "DIR", "a result folder written by flexdesign", flag="folder"),
    "until_divergence": _o(bool, None, "a closed loop whose reference run diverges before --duration: "
                           "ship the reference up to the divergence, with stopTime there (said in the "
                           "output and the FMU's description), instead of exiting 1"),
    "platforms": _o(None, "{native,all,LIST}", "binaries to ship: this machine's (default), all, or a "
                    "comma-separated list of x86_64-linux, x86_64-windows, aarch64-linux, x86_64-darwin, "
                    "aarch64-darwin (mingw-w64, gcc-aarch64-linux-gnu, PyPI's ziglang); this "
                    "machine's binary is always included (validate-fmu runs it); a missing "
                    "compiler exits 2"),
    "laws": _o(None, "LAW,...", "laws to compare, comma-separated: a name (adaptive, pd_strain, lqg, "
               "file.py:Class) at its defaults or a config FILE.toml (its [controller]), each optionally "
               f"+SHAPER (lqg+zvd); default {','.join(D.COMPARE_LAWS)}"),
    "shaper": _o(None, ("zv", "zvd", "ei"), "shape every law's reference (designed from its own loop)"),
    "data": _o(None, "LOG", "a rig log to fit (CSV or Parquet, one row per controller sample; its "
               "layout: the [log] table in the TOML beside it, or --log-spec); repeat for several "
               "logs", action="append", required=True),
    "estimate": _o(None, "KEY,...", "keys to estimate, comma-separated: numbers of [plant], [drive], "
                   "[friction] that are symbols of the model (plant.F_C, plant.J_h, plant.zeta_1, "
                   "drive.tau_e, friction.sigma_0, ...) and gauge_offset", required=True),
    "validate": _o(None, "LOG", "a log not used for fitting, starting at rest: the fit (NRMSE %%) of the "
                   "start and the identified model on it; repeat for several", action="append"),
    "log_spec": _o(None, "SPEC.toml", "the [log] table of every log (default: the TOML beside each "
                   "log with its name, else columns t,u,theta,w0pp in s, V, rad, 1/m)"),
    "starts": _o(None, "N", "solver starts: the config's values, then values spread around them; the "
                 "lowest cost wins (default 1)"),
    "restarts": _o(None, "N", f"restarts at {D.IDENTIFY_SCREEN_S:g} s from the estimate moved by a "
                   f"random draw from its covariance ({D.IDENTIFY_RESTART_SPREAD:g} standard errors), "
                   "to leave the local minima stick-slip makes; the lowest cost wins (default "
                   f"{D.IDENTIFY_RESTARTS}; 0: none)"),
    "uncertainty_out": _o(None, "SPEC.toml", "also write an uncertainty spec of the identified keys "
                          "(the format robustness and tune read)"),
    "band": _o(None, "LOW,HIGH", f"band of the multisine, Hz, below the Nyquist frequency (default "
               f"{D.EXCITE_BAND_LOW_HZ:g} to {D.EXCITE_BAND_MODE_FACTOR:g} x the arm's second "
               "free-hub natural frequency)"),
    "amplitude": _o(None, "A", "peak of the multisine: V open loop (default "
                    f"{D.EXCITE_AMPLITUDE_BREAKAWAY_FRACTION:g} x the breakaway level F_C + F_SC), "
                    f"rad closed loop (default {D.EXCITE_REFERENCE_AMPLITUDE_RAD:g})"),
    "angle_range": _o(None, "LOW,HIGH", "hub-angle range the experiment stays within, rad, about "
                      "the start angle 0 (default "
                      f"{D.EXCITE_ANGLE_RANGE_RAD[0]:.4g},{D.EXCITE_ANGLE_RANGE_RAD[1]:.4g}; a "
                      "negative LOW is written --angle-range=LOW,HIGH)"),
    "keys": _o(None, "KEY,...", "keys whose predicted standard errors are reported, dotted config "
               f"names (default {','.join(D.EXCITE_KEYS)})"),
    "mode": _o(None, EXCITATION_MODE.choices, "a voltage to apply open loop (default) or a "
               "reference for the configured law (for an arm that must not run open loop)"),
    "voltage": _o(None, "FILE", "open loop: no controller (law open_loop), the voltage of FILE drives "
                  "the plant, held over each sample; CSV (header row) or Parquet with columns t [s], "
                  "u [V]; held at its last value past its end (default --duration: the file's last "
                  "time; docs/inputs.md)"),
}
#: The check's criteria: library keyword -> option (check, robustness, tune, compare).
CHECK = {"min_phase_margin_deg": "min_phase_margin", "min_gain_margin_db": "min_gain_margin",
         "delay_samples": "delay_samples", "max_modes": "max_modes"}
#: Options of the resumable studies (robustness, tune, compare).
STUDY = ("seed", "workers", "backend", "scheduler", "out", "resume")


#: The ``--out`` entry of a command that prints its result and writes a folder only when given one.
OUT_OPTIONAL = "out=print only"


def out_default(command: str, entry: str = "out", values: Mapping[str, object] | None = None) -> str:
    """The default of ``command``'s ``--out``, from its row's entry: ``out``, the command's own
    folder ``results/<command>``; ``out=file:NAME``, the file NAME in it.  ``{field}`` in NAME
    is filled from ``values`` (the parsed options), or shown as ``FIELD`` (``values`` None: the
    help).

    >>> out_default("tune"), out_default("export-fmu", "out=file:{kind}.fmu")
    ('results/tune', 'results/export-fmu/KIND.fmu')
    >>> out_default("export-fmu", "out=file:{kind}.fmu", {"kind": "plant"})
    'results/export-fmu/plant.fmu'
    """
    name = entry.partition("=")[2].removeprefix("file:")
    name = (re.sub(r"\{(\w+)\}", lambda m: m.group(1).upper(), name) if values is None
            else name.format_map(values))
    return f"{D.OUT_DIR}/{command}" + (f"/{name}" if name else "")


def add_option(p: argparse.ArgumentParser, entry: str, command: str) -> None:
    """Add to ``command``'s parser ``p`` the option of its row's ``entry``: ``name``, or
    ``name=detail`` (``duration=`` its subject; ``out=file:NAME`` a file, :func:`out_default`),
    with the help text for this command."""
    name, _, detail = entry.partition("=")
    kw = dict(OPTIONS[name])
    if name in RULES_OF:
        kw["type"] = _typed(RULES_OF[name])
    text = kw["help"] if isinstance(kw["help"], str) else kw["help"].get(command, kw["help"].get("*"))
    if text is None:
        raise KeyError(f"option {name!r} has no help for command {command!r}")
    what = ("file" if detail.startswith("file:") else "folder") if name == "out" else detail
    kw["help"] = text.format(command=command, what=what,
                             default=out_default(command, entry) if name == "out" else "")
    if entry == OUT_OPTIONAL:  # a command that writes a folder only when asked
        kw["help"] = f"also write the result and its report.html into this folder (default: {detail})"
    if name == "out":
        kw["metavar"] = "FILE" if what == "file" else "DIR"
    p.add_argument(kw.pop("flag", "--" + name.replace("_", "-")), **kw)
