"""Tuning specs: what ``flexdesign tune`` varies, minimises and requires, parsed and validated.

:func:`parse_tune_spec` and :func:`load_tune_spec` validate a spec against the base parameter set
(the start); :func:`default_tune_spec` is the built-in one around any law's start.  The search that
runs a spec is :mod:`flexdesign.analysis.tune`, the fitness :mod:`flexdesign.analysis.tune_fitness`.

The tuning spec (TOML, :func:`load_tune_spec`; the built-in default is ``analysis/tune_default.toml``,
:func:`default_tune_spec`) is documented in ``docs/tune.md``; in short::

    method = "cma-es"      # the only method
    budget = 600           # candidate gain sets (each evaluated on every scenario)
    seed = 1
    population = 10        # optional; default 4 + floor(3 ln n) for n variables
    sigma0 = 0.25          # initial step in normalised coordinates
    duration = 30.0        # simulated time per run, s

    # [variables] omitted: every key of the law with a Parameter.tune range, over that range
    [variables.controller.k]          # listed: only the listed keys are searched; a number: low /
    low = 0.5                         # high (default: the law's tune range, else start / factor ..
                                      # start * factor, factor = 10), scale = "log" (default when
                                      # low > 0) or "linear"
    [variables.controller.Gamma.F_C]  # adaptation gains are controller keys too
    [variables.controller.regressor_velocity]
    choices = ["actual", "reference", "desired"]   # default: the law's tune values, else all

    [objective]
    risk = "worst"                    # or "mean" over the nominal plant and the scenarios
    [objective.weights]               # metric = weight; each metric divided by its scale
    dwell_error_max_rad = 1.0
    [objective.scales]                # optional; default: the start's value on the nominal plant
    dwell_error_max_rad = 0.1

    [constraints]
    min_phase_margin_deg = 30.0       # the criteria of `flexdesign check` (its options
    min_gain_margin_db = 6.0          # --min-phase-margin, --min-gain-margin, --delay-samples,
    delay_samples = 1                 # --max-modes override them)
    max_modes = 8
    [constraints.metrics.move_error_max_rad]
    max = 0.05                        # absolute, in the metric's unit, and/or
    max_relative = 1.0                # times the start's value on the same scenario
    scenarios = "all"                 # or "nominal"

    [scenarios]                       # an uncertainty spec (flexdesign.uncertainty): runs = number of
    runs = 8                          # fixed draws, seed, noise, and distribution tables; or
    seed = 10                         # uncertainty = "file.toml" (relative to the spec's folder)
    extremes = ["plant.zeta"]         # optional: also each listed key alone at the bounds of its
                                      # distribution (a choice: at each other value), the rest nominal
                                      # (a bound equal to the nominal value is the nominal plant)
    validation = 32                   # optional: further draws the finalists are checked on
    finalists = 5                     # the best feasible candidates so checked
    [scenarios.plant.F_C]
    distribution = "uniform"
    relative = true
    low = 0.7
    high = 1.3

The metrics are the batch engine's columns that :data:`flexdesign.metrics.METRICS` declares tunable
(:func:`flexdesign.metrics.tunable_names`, with their units there).
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from importlib import resources
from pathlib import Path
from typing import Any

from flexdesign.controllers import get_law, law_config, law_for
from flexdesign.controllers.base import unused_parameters
from flexdesign.defaults import (
    DELAY_SAMPLES,
    DURATION_S,
    MAX_CHECK_MODES,
    TUNE_MIN_POPULATION,
    TUNE_RANGE_FACTOR,
)
from flexdesign.errors import CalibrationError, ParameterError
from flexdesign.metrics import METRICS, tunable_names
from flexdesign.params import RENAMED_KEYS, ParameterSet, key_info, read_toml
from flexdesign.schema import CHECK_CRITERIA, DURATION, FieldInfo, check, did_you_mean
from flexdesign.uncertainty import UncertaintySpec, nest_overrides, parse_uncertainty

from .check import DEFAULT_MIN_GAIN_MARGIN_DB, DEFAULT_MIN_PHASE_MARGIN_DEG
from .errors import TuneSpecError
from .robustness import LinearVerdicts

__all__ = [
    "METHOD",
    "DesignVariable",
    "MetricLimit",
    "TuneSpec",
    "SPEC_KEYS",
    "parse_tune_spec",
    "load_tune_spec",
    "default_tune_spec",
]

def _unit(metric: str) -> str:
    return METRICS[metric].unit


#: The search method (the only one).
METHOD = "cma-es"
_TOP = ("method", "budget", "seed", "population", "sigma0", "duration", "variables", "objective",
        "constraints", "scenarios")
_NUMERIC = ("positive", "nonnegative", "any")


def _fail(source: str, key: str, rule: str) -> TuneSpecError:
    return TuneSpecError(f"{source}: {key}: {rule}" if source else f"{key}: {rule}")


#: The command line's options for the criteria of :meth:`TuneSpec.with_options`.
_FLAGS = {"min_phase_margin_deg": "min_phase_margin", "min_gain_margin_db": "min_gain_margin"}


#: The rules of a tuning spec's keys (the check's criteria of ``[constraints]``:
#: :data:`flexdesign.schema.CHECK_CRITERIA`); their defaults are :class:`TuneSpec`'s.
SPEC_KEYS: dict[str, FieldInfo] = {
    "method": FieldInfo("", "the search method", "choice", choices=(METHOD,),
                        why="the only method"),
    "budget": FieldInfo("", "candidate gain sets evaluated", "count"),
    "seed": FieldInfo("", "seed of the search", "seed"),
    "population": FieldInfo("", "CMA-ES population per generation", "count",
                            min_count=TUNE_MIN_POPULATION),
    "sigma0": FieldInfo("", "initial step in normalised coordinates", "fraction",
                        why="coordinates span [0, 1]"),
    "duration": DURATION,
    "objective.risk": FieldInfo("", "worst case or mean over the scenarios", "choice",
                                choices=("worst", "mean")),
    "objective.weights": FieldInfo("", "weight of a metric", "nonnegative"),
    "objective.scales": FieldInfo("", "scale of a metric", "positive"),
    "constraints.metrics.max": FieldInfo("", "absolute limit, in the metric's unit", "positive"),
    "constraints.metrics.max_relative": FieldInfo("", "limit, times the start's value",
                                                  "positive"),
    "constraints.metrics.scenarios": FieldInfo("", "where a limit applies", "choice",
                                               choices=("all", "nominal")),
    "variables.factor": FieldInfo("", "range of a variable around its start", "positive"),
    "variables.low": FieldInfo("", "lower bound of a variable", "any"),
    "variables.high": FieldInfo("", "upper bound of a variable", "any"),
    "variables.scale": FieldInfo("", "how a variable is searched", "choice",
                                 choices=("log", "linear")),
    "scenarios.validation": FieldInfo("", "validation draws of the finalists", "seed"),
    "scenarios.finalists": FieldInfo("", "candidates validated", "count"),
} | {f"constraints.{k}": v for k, v in CHECK_CRITERIA.items()}


def _checked(source: str, key: str, value: Any, rule: str | None = None) -> Any:
    """``value`` of spec key ``key`` checked by the rule of ``SPEC_KEYS[rule or key]``."""
    where = f"{source}: {key}" if source else key
    return check(where, SPEC_KEYS[rule or key], value, error=TuneSpecError)


def _round(value: float) -> float:
    """4 significant digits: what tuned.toml shows is exactly what was evaluated."""
    return float(f"{value:.4g}")


@dataclass(frozen=True)
class DesignVariable:
    """One searched controller key.

    Attributes
    ----------
    key : str
        Configuration key (``controller.k``, ``controller.Gamma.F_C``, ...).
    scale : str
        ``"log"``, ``"linear"`` or ``"choice"``.
    start : float or str
        The key's value in the base parameter set (the search starts there).
    low, high : float
        Bounds (numbers).
    choices : tuple of str
        Admissible values (choices).
    unit : str
        Unit of the key.
    """

    key: str
    scale: str
    start: Any
    low: float = math.nan
    high: float = math.nan
    choices: tuple[str, ...] = ()
    unit: str = ""

    def value(self, x: float) -> Any:
        """The key's value at normalised coordinate ``x`` in [0, 1] (numbers: 4 significant
        digits)."""
        x = min(max(float(x), 0.0), 1.0)
        if self.scale == "choice":
            return self.choices[min(int(x * len(self.choices)), len(self.choices) - 1)]
        if self.scale == "log":
            v = self.low * (self.high / self.low) ** x
        else:
            v = self.low + (self.high - self.low) * x
        return min(max(_round(v), self.low), self.high)

    def coordinate(self, value: Any) -> float:
        """Normalised coordinate of ``value`` (a choice: the middle of its interval)."""
        if self.scale == "choice":
            return (self.choices.index(value) + 0.5) / len(self.choices)
        if self.scale == "log":
            return math.log(value / self.low) / math.log(self.high / self.low)
        return (value - self.low) / (self.high - self.low)

    def describe(self) -> str:
        """Short readable form, e.g. ``log [0.5, 100] 1/s``."""
        if self.scale == "choice":
            return "choice of " + ", ".join(self.choices)
        return f"{self.scale} [{self.low:.4g}, {self.high:.4g}] {self.unit}".rstrip()


@dataclass(frozen=True)
class MetricLimit:
    """Upper limit on a run metric: ``max`` (absolute) and/or ``max_relative`` (times the start's
    value on the same scenario; not applied where the start diverged), on ``scenarios`` = "all" or
    "nominal"."""

    metric: str
    max: float | None = None
    max_relative: float | None = None
    scenarios: str = "all"

    def bound(self, reference: float | None) -> float:
        """The limit given the start's value on the scenario (inf: none applies)."""
        bounds = [] if self.max is None else [self.max]
        if self.max_relative is not None and reference is not None and math.isfinite(reference):
            bounds.append(self.max_relative * reference)
        return min(bounds, default=math.inf)

    def describe(self) -> str:
        """E.g. ``<= 0.01 rad`` or ``<= 1 x start``."""
        parts = [] if self.max is None else [f"<= {self.max:g} {_unit(self.metric)}"]
        if self.max_relative is not None:
            parts.append(f"<= {self.max_relative:g} x start")
        where = "" if self.scenarios == "all" else " (nominal plant only)"
        return " and ".join(parts) + where


@dataclass(frozen=True)
class TuneSpec:
    """A validated tuning spec (module docstring).

    ``extremes`` are the one-key scenarios ``(key, value)`` added to the draws.  ``scenario_table``
    is the scenarios' uncertainty spec as a TOML-layout mapping (None: the nominal plant only),
    written out as ``uncertainty.toml`` for ``flexdesign robustness``.
    """

    variables: tuple[DesignVariable, ...]
    weights: tuple[tuple[str, float], ...]
    method: str = METHOD
    budget: int = 600
    seed: int = 1
    population: int = 10
    sigma0: float = 0.25
    duration: float = DURATION_S
    scales: tuple[tuple[str, float], ...] = ()
    risk: str = "worst"
    min_phase_margin_deg: float = DEFAULT_MIN_PHASE_MARGIN_DEG
    min_gain_margin_db: float = DEFAULT_MIN_GAIN_MARGIN_DB
    delay_samples: int = DELAY_SAMPLES
    max_modes: int = MAX_CHECK_MODES
    limits: tuple[MetricLimit, ...] = ()
    scenarios: UncertaintySpec | None = None
    extremes: tuple[tuple[str, Any], ...] = ()
    validation: int = 0
    finalists: int = 5
    scenario_table: Mapping[str, Any] | None = field(default=None, compare=False)
    source: str = "tune spec"

    def with_options(self, *, budget: int | None = None, seed: int | None = None,
                     min_phase_margin_deg: float | None = None,
                     min_gain_margin_db: float | None = None, delay_samples: int | None = None,
                     max_modes: int | None = None, flags: bool = False) -> TuneSpec:
        """Copy with another budget, seed or check criteria (None: keep the spec's), validated.

        Messages name the spec's key, or with ``flags=True`` the command line's option
        (``--budget: must be >= the spec's population (10), got 5``).
        """
        def name(key: str) -> str:
            return "--" + _FLAGS.get(key, key).replace("_", "-") if flags else key

        where = "" if flags else self.source
        given = {"budget": budget, "seed": seed, "min_phase_margin_deg": min_phase_margin_deg,
                 "min_gain_margin_db": min_gain_margin_db, "delay_samples": delay_samples,
                 "max_modes": max_modes}
        changes = {key: _checked(where, name(key), value,
                                 key if key in SPEC_KEYS else f"constraints.{key}")
                   for key, value in given.items() if value is not None}
        if budget is not None and budget < self.population:
            raise _fail(where, name("budget"), f"must be >= the spec's population "
                                               f"({self.population}), got {budget}")
        return replace(self, **changes)

    def describe(self) -> str:
        """One line: method, variables, budget, population, seed, scenarios, run length."""
        names = ", ".join(v.key.removeprefix("controller.") for v in self.variables)
        return (f"CMA-ES over {len(self.variables)} variables ({names}), budget {self.budget} "
                f"gain sets, population {self.population}, seed {self.seed}; nominal plant + "
                f"{len(self.scenario_overrides()) - 1} scenarios, {self.duration:g} s runs")

    def scenario_overrides(self) -> list[dict[str, Any]]:
        """Overrides per scenario: the nominal plant (``{}``) first, then the fixed draws, then the
        extremes (with the calibrated partner of a link length / tip mass)."""
        if self.scenarios is None:
            return [{}]
        extremes = []
        for key, value in self.extremes:
            partner = self.scenarios.calibrated if key in ("link.length", "link.tip_mass") else {}
            extremes.append({key: value} | {k: v for k, v in partner.items() if k != key})
        return [{}] + self.scenarios.runs_overrides() + extremes

    def validation_overrides(self) -> list[dict[str, Any]]:
        """Overrides of the validation draws: runs ``runs`` .. ``runs + validation - 1`` of the
        scenarios' uncertainty spec (the search never sees them)."""
        if self.scenarios is None:
            return []
        return [self.scenarios.sample(i) for i in range(self.scenarios.runs,
                                                        self.scenarios.runs + self.validation)]

    def scenario_names(self) -> list[str]:
        """``nominal``, ``draw i``, ``<key> = <value>`` (extremes), in the order of
        :meth:`scenario_overrides`."""
        draws = 0 if self.scenarios is None else self.scenarios.runs
        return (["nominal"] + [f"draw {i}" for i in range(1, draws + 1)]
                + [f"{k} = {v:.4g}" if isinstance(v, float) else f"{k} = {v}"
                   for k, v in self.extremes])

    def verdicts(self) -> LinearVerdicts:
        """The batch evaluator of the check with this spec's criteria (the verdicts only: the lag
        margin is a figure, not a criterion, and its cost is skipped)."""
        return LinearVerdicts(min_phase_margin_deg=self.min_phase_margin_deg,
                              min_gain_margin_db=self.min_gain_margin_db,
                              delay_samples=self.delay_samples, max_modes=self.max_modes,
                              lag_margin=False)

    def as_dict(self) -> dict[str, Any]:
        """JSON-friendly summary (what the report and the state fingerprint hold)."""
        return {
            "method": self.method, "budget": self.budget, "seed": self.seed,
            "population": self.population, "sigma0": self.sigma0, "duration_s": self.duration,
            "variables": {v.key: v.describe() for v in self.variables},
            "objective": {"risk": self.risk, "weights": dict(self.weights),
                          "scales": dict(self.scales)},
            "constraints": {"min_phase_margin_deg": self.min_phase_margin_deg,
                            "min_gain_margin_db": self.min_gain_margin_db,
                            "delay_samples": self.delay_samples, "max_modes": self.max_modes,
                            "metrics": {lim.metric: lim.describe() for lim in self.limits}},
            "scenarios": None if self.scenarios is None else self.scenarios.as_dict(),
            "extremes": [list(e) for e in self.extremes],
            "validation": {"draws": self.validation, "finalists": self.finalists},
            "source": self.source,
        }


#: The defaults of the spec's optional keys: those of :class:`TuneSpec`.
_DEFAULT = {f.name: f.default for f in fields(TuneSpec)}


# -- parsing -------------------------------------------------------------------------------------

def _tune_ranges(base: ParameterSet) -> dict[str, Any]:
    """The law's ``Parameter.tune`` by configuration key (``controller.<key>``): the design
    variables a spec without ``[variables]`` gets, and the bounds of a listed one it gives none."""
    return {f"controller.{p.key}": p.tune for p in law_for(base).parameters
            if p.tune is not None and not p.designed}


def _variable(base: ParameterSet, key: str, opts: Any, start: Any,
              source: str) -> DesignVariable:
    info = key_info(base, key)
    where = f"variables.{key}"
    if not isinstance(opts, Mapping):
        raise _fail(source, where, "expected a table (low / high / factor / scale, or choices)")
    law_range = _tune_ranges(base).get(key)
    if info.rule == "choice":
        extra = sorted(set(opts) - {"choices"})
        if extra:
            raise _fail(source, where, f"a choice takes only choices, not {', '.join(extra)}")
        choices = opts.get("choices", list(law_range or info.choices))
        if not isinstance(choices, list) or len(choices) < 2 or len(set(choices)) != len(choices) \
                or any(c not in info.choices for c in choices):
            raise _fail(source, where, f"choices must be at least two distinct values of "
                                       f"{', '.join(info.choices)}, got {choices!r}")
        if start not in choices:
            raise _fail(source, where, f"the start value {start!r} must be one of the choices")
        return DesignVariable(key, "choice", start, choices=tuple(choices))
    if info.rule not in _NUMERIC:
        raise _fail(source, where, f"is a {info.rule} key, not a gain or a choice: it cannot be "
                                   "a design variable")
    extra = sorted(set(opts) - {"low", "high", "factor", "scale"})
    if extra:
        raise _fail(source, where, f"a number takes low, high, factor and scale, not "
                                   f"{', '.join(extra)}")
    factor = _checked(source, f"{where}.factor", opts.get("factor", TUNE_RANGE_FACTOR),
                      "variables.factor")
    if factor <= 1:
        raise _fail(source, f"{where}.factor", f"must be > 1, got {factor:g}")
    bounds = {}
    for b in ("low", "high"):
        if b in opts:
            bounds[b] = _checked(source, f"{where}.{b}", opts[b], f"variables.{b}")
        elif law_range is not None and "factor" not in opts:
            # the law's range (Parameter.tune), widened to hold a start the config put outside it
            bounds[b] = (min(float(law_range[0]), start) if b == "low"
                         else max(float(law_range[1]), start))
        elif not start > 0:
            raise _fail(source, where, f"the start value {start:g} has no factor range: give low "
                                       "and high")
        else:
            bounds[b] = start / factor if b == "low" else start * factor
    low, high = bounds["low"], bounds["high"]
    if not low < high:
        raise _fail(source, where, f"needs low < high, got {low:g} >= {high:g}")
    scale = _checked(source, f"{where}.scale", opts.get("scale", "log" if low > 0 else "linear"),
                     "variables.scale")
    if scale == "log" and not low > 0:
        raise _fail(source, f"{where}.scale", f"log needs low > 0, got {low:g}")
    if not low <= start <= high:
        raise _fail(source, where, f"the start value {start:g} lies outside [{low:g}, {high:g}]")
    for b, value in (("low", low), ("high", high)):
        try:
            base.with_overrides(nest_overrides({key: value}))
        except (ParameterError, CalibrationError) as exc:
            raise _fail(source, f"{where}.{b}", f"{value:g} is not admissible ({exc})") from None
    return DesignVariable(key, scale, start, low=low, high=high, unit=info.unit)


def _law_variables(base: ParameterSet, source: str) -> dict[str, Any]:
    """``[variables]`` in TOML layout for the law's tunable keys (each with no options: its
    bounds are its ``Parameter.tune``), less those its equations do not use (dead dimensions)."""
    law = law_for(base)
    unused = {f"controller.{k}" for k in unused_parameters(law, law_config(base))}
    ranges = {key: r for key, r in _tune_ranges(base).items() if key not in unused}
    if not ranges:
        raise _fail(source, "variables", f"none given, and law {law_for(base).name!r} declares no "
                    "tunable parameter (Parameter.tune): list [variables.controller.<key>]")
    variables: dict[str, Any] = {}
    for key in ranges:
        *path, name = key.split(".")
        table = variables
        for part in path:
            table = table.setdefault(part, {})
        table[name] = {}
    return variables


def _variables(base: ParameterSet, data: Any, source: str) -> tuple[DesignVariable, ...]:
    if data is None:  # not listed: the law's tunable parameters
        data = _law_variables(base, source)
    if not isinstance(data, Mapping) or not data:
        raise _fail(source, "variables", "needs at least one design variable "
                                         "([variables.controller.<key>])")
    out: list[DesignVariable] = []
    law = law_for(base)
    unused = {f"controller.{k}" for k in unused_parameters(law, law_config(base))}

    def walk(table: Mapping[str, Any], keys: Mapping[str, Any], prefix: str) -> None:
        names = list(keys)
        for name, opts in table.items():
            key = f"{prefix}.{name}"
            if name not in names:
                raise _fail(source, f"variables.{key}", f"unknown key{did_you_mean(name, names)}")
            value = keys[name]
            if isinstance(value, Mapping):
                if not isinstance(opts, Mapping):
                    raise _fail(source, f"variables.{key}", "is a table of keys")
                walk(opts, value, key)
            elif key in unused:
                raise _fail(source, f"variables.{key}", f"law {law.name!r} does not use it in its "
                                                         "equations: a dead dimension of the "
                                                         "search (remove it)")
            else:
                out.append(_variable(base, key, opts, value, source))

    for section, table in data.items():
        if section != "controller":
            raise _fail(source, f"variables.{section}", "only controller keys can be design "
                        "variables (the law stays the configured one; the plant, link, sensors "
                        "and trajectory are not designed)")
        if not isinstance(table, Mapping):
            raise _fail(source, "variables.controller", "is a table of keys")
        keys = base.controller.as_dict()
        keys.pop("law")
        walk(table, keys, "controller")
    if not out:
        raise _fail(source, "variables", "needs at least one design variable")
    return tuple(out)


def _metric_table(data: Any, source: str, key: str) -> dict[str, float]:
    if not isinstance(data, Mapping):
        raise _fail(source, key, "expected a table of metric = number")
    out = {}
    for name, value in data.items():
        names = tunable_names()
        if name not in names:
            raise _fail(source, f"{key}.{name}", f"unknown metric{did_you_mean(name, names)}; the "
                        f"metrics are {', '.join(names)}")
        out[name] = _checked(source, f"{key}.{name}", value, key)
    return out


def _objective(data: Any, source: str) -> tuple[str, dict[str, float], dict[str, float]]:
    if not isinstance(data, Mapping):
        raise _fail(source, "objective", "expected a table with weights")
    names = ("risk", "weights", "scales")
    extra = sorted(set(data) - set(names))
    if extra:
        raise _fail(source, f"objective.{extra[0]}", f"unknown key{did_you_mean(extra[0], names)}")
    risk = _checked(source, "objective.risk", data.get("risk", _DEFAULT["risk"]))
    weights = _metric_table(data.get("weights", {}), source, "objective.weights")
    if not any(w > 0 for w in weights.values()):
        raise _fail(source, "objective.weights", "needs at least one metric with a weight > 0")
    scales = _metric_table(data.get("scales", {}), source, "objective.scales")
    return risk, weights, scales


def _limits(data: Any, source: str) -> tuple[MetricLimit, ...]:
    if not isinstance(data, Mapping):
        raise _fail(source, "constraints.metrics", "expected tables [constraints.metrics.<metric>]")
    out = []
    for name, table in data.items():
        key = f"constraints.metrics.{name}"
        if name not in tunable_names():
            raise _fail(source, key, f"unknown metric{did_you_mean(name, tunable_names())}")
        if not isinstance(table, Mapping) or not ({"max", "max_relative"} & set(table)):
            raise _fail(source, key, "needs max and/or max_relative")
        extra = sorted(set(table) - {"max", "max_relative", "scenarios"})
        if extra:
            raise _fail(source, f"{key}.{extra[0]}", "unknown key (max, max_relative, scenarios)")
        values = {b: _checked(source, f"{key}.{b}", table[b], f"constraints.metrics.{b}")
                  for b in ("max", "max_relative") if b in table}
        where = _checked(source, f"{key}.scenarios", table.get("scenarios", "all"),
                         "constraints.metrics.scenarios")
        out.append(MetricLimit(name, values.get("max"), values.get("max_relative"), where))
    return tuple(out)


def _scenarios(data: Any, base: ParameterSet, source: str, root: Path | None
               ) -> tuple[UncertaintySpec | None, dict[str, Any], dict[str, Any] | None]:
    """(uncertainty spec, tune-only options: extremes, validation, finalists, the spec's table)."""
    if data is None:
        return None, {}, None
    if not isinstance(data, Mapping):
        raise _fail(source, "scenarios", "expected a table (an uncertainty spec, or uncertainty = "
                                         "\"file.toml\")")
    table = dict(data)
    extreme_keys = table.pop("extremes", [])
    if not isinstance(extreme_keys, list) or not all(isinstance(k, str) for k in extreme_keys):
        raise _fail(source, "scenarios.extremes", f"expected a list of keys, got {extreme_keys!r}")
    options = {k: _checked(source, f"scenarios.{k}", table.pop(k, _DEFAULT[k]))
               for k in ("validation", "finalists")}
    if "uncertainty" in table:
        ref = table.pop("uncertainty")
        if not isinstance(ref, str):
            raise _fail(source, "scenarios.uncertainty", f"expected a file name, got {ref!r}")
        extra = sorted(set(table) - {"runs", "seed"})
        if extra:
            raise _fail(source, f"scenarios.{extra[0]}", "with uncertainty = file only runs and "
                                                         "seed may be given")
        path = Path(ref) if root is None or Path(ref).is_absolute() else root / ref
        what = f"{source}: scenarios.uncertainty" if source else "scenarios.uncertainty"
        table = read_toml(path, what=what, error=TuneSpecError) | table
    try:
        spec = parse_uncertainty(table, base, source=f"{source}: scenarios")
    except ParameterError as exc:
        raise TuneSpecError(str(exc)) from None
    table["runs"], table["seed"] = spec.runs, spec.seed
    return spec, options | {"extremes": _extremes(spec, extreme_keys, source)}, table


def _extremes(spec: UncertaintySpec, keys: Sequence[str], source: str) -> tuple[tuple[str, Any], ...]:
    out: list[tuple[str, Any]] = []
    by_key = {d.key: d for d in spec.distributions}
    for key in keys:
        key = RENAMED_KEYS.get(key, key)
        d = by_key.get(key)
        if d is None:
            raise _fail(source, "scenarios.extremes", f"{key} has no distribution in the "
                        f"scenarios{did_you_mean(key, list(by_key))}")
        if d.kind == "choice":
            out += [(key, v) for v in d.values if v != d.nominal]
        elif d.kind == "lognormal" and d.low == 0.0 or not (math.isfinite(d.low)
                                                             and math.isfinite(d.high)):
            raise _fail(source, "scenarios.extremes", f"{key}: {d.kind} without finite bounds "
                        "has no extremes (truncate it with low and high)")
        else:  # a bound at the nominal value (tau_e = 0, say) is the nominal plant already
            out += [(key, v) for v in (d.low, d.high) if v != d.nominal]
    return tuple(out)


def parse_tune_spec(data: Mapping[str, Any], base: ParameterSet, *, source: str = "tune spec",
                    root: str | Path | None = None) -> TuneSpec:
    """Validate a tuning spec (already parsed TOML) against the base parameter set.

    Parameters
    ----------
    data : mapping
        The spec (module docstring).
    base : ParameterSet
        Start gains and nominal plant; variables without bounds get them around its values.
    source : str
        Name for messages (the file).
    root : path, optional
        Folder that ``scenarios.uncertainty`` is relative to.

    Raises
    ------
    TuneSpecError
        Naming the key and the rule: unknown key, a non-controller or non-gain variable, bounds
        (low >= high, log scale with low <= 0, start outside, inadmissible), unknown metrics,
        negative weights, bad constraints, an invalid scenario spec, a scenario key that is also
        a design variable, budget below the population.
    """
    extra = [k for k in data if k not in _TOP]
    if extra:
        raise _fail(source, extra[0], f"unknown key{did_you_mean(extra[0], _TOP)}")
    method = _checked(source, "method", data.get("method", _DEFAULT["method"]))
    variables = _variables(base, data.get("variables"), source)
    top = {k: _checked(source, k, data.get(k, _DEFAULT[k]))
           for k in ("budget", "seed", "sigma0", "duration")}
    n = len(variables)
    population = _checked(source, "population", data.get("population", 4 + int(3 * math.log(n))))
    budget, seed, sigma0, duration = top["budget"], top["seed"], top["sigma0"], top["duration"]
    if budget < population:
        raise _fail(source, "budget", f"must be >= population ({population}), got {budget}")
    if "objective" not in data:
        raise _fail(source, "objective", "missing (at least [objective.weights] with one metric)")
    risk, weights, scales = _objective(data["objective"], source)
    cons = data.get("constraints", {})
    if not isinstance(cons, Mapping):
        raise _fail(source, "constraints", "expected a table")
    names = (*CHECK_CRITERIA, "metrics")
    extra = [k for k in cons if k not in names]
    if extra:
        raise _fail(source, f"constraints.{extra[0]}", f"unknown key{did_you_mean(extra[0], names)}")
    min_pm, min_gm, delay, max_modes = (
        _checked(source, f"constraints.{k}", cons.get(k, _DEFAULT[k])) for k in CHECK_CRITERIA)
    limits = _limits(cons.get("metrics", {}), source)
    scen, options, table = _scenarios(data.get("scenarios"), base, source,
                                      None if root is None else Path(root))
    if scen is not None:
        clash = sorted(set(scen.keys) & {v.key for v in variables})
        if clash:
            raise _fail(source, f"scenarios.{clash[0]}", "is also a design variable")
    return TuneSpec(variables=variables, weights=tuple(weights.items()), method=method,
                    budget=budget, seed=seed, population=population, sigma0=sigma0,
                    duration=duration, scales=tuple(scales.items()), risk=risk,
                    min_phase_margin_deg=min_pm, min_gain_margin_db=min_gm, delay_samples=delay,
                    max_modes=max_modes, limits=limits, scenarios=scen, scenario_table=table,
                    source=source, **options)


def load_tune_spec(path: str | Path, base: ParameterSet) -> TuneSpec:
    """Read and validate a tuning spec file (see :func:`parse_tune_spec`)."""
    path = Path(path)
    data = read_toml(path, what="tune spec", error=TuneSpecError)
    return parse_tune_spec(data, base, source=str(path), root=path.parent)


def default_tune_spec(base: ParameterSet) -> TuneSpec:
    """The built-in spec (``analysis/tune_default.toml``, docs/tune.md) around ``base``'s start.

    It lists no design variables, so they are the configured law's tunable parameters over their
    ``tune`` ranges (:class:`flexdesign.controllers.Parameter`), the paper's law as any other,
    less those its equations do not use (dead dimensions:
    :func:`flexdesign.controllers.base.unused_parameters`; the paper's baselines do not have its
    friction adaptation);
    objective, constraints and scenarios are the built-in spec's, as the law's
    :meth:`~flexdesign.controllers.Law.tune_spec` changes them (no built-in law changes them).
    """
    text = (resources.files("flexdesign.analysis") / "tune_default.toml").read_text("utf-8")
    law = law_for(base)
    source = "built-in tune spec"
    if not law.same_table(get_law("adaptive")):
        source += f" for law {law.name!r}"
    data = law.tune_spec(tomllib.loads(text))  # the law's own changes (Law.tune_spec)
    return parse_tune_spec(data, base, source=source)
