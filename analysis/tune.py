"""Gain tuning: controller gains that pass the linear check on every scenario and track best.

:func:`run_tune` searches controller gains (and documented discrete choices such as the friction
regressor's velocity) for the nonlinear sampled-data loop of :mod:`flexdesign.closedloop`, under the
criteria of ``flexdesign check`` (:func:`~flexdesign.analysis.check.check_stability`, converged in the number
of modes) on the nominal plant and on fixed draws of an uncertainty spec, and writes what it found with
:func:`write_tune`.  The controller's structure stays the paper's (15)-(25), (35), (41)-(42): only the
values of its keys change.

The tuning spec (TOML, :func:`load_tune_spec`; the built-in default is ``analysis/tune_default.toml``,
:func:`default_tune_spec`)::

    method = "cma-es"      # the only method
    budget = 600           # candidate gain sets (each evaluated on every scenario)
    seed = 1
    population = 10        # optional; default 4 + floor(3 ln n) for n variables
    sigma0 = 0.25          # initial step in normalised coordinates
    duration = 30.0        # simulated time per run, s

    [variables.controller.k]          # a number: low / high (default start / factor, start * factor,
    low = 0.5                         # factor = 10), scale = "log" (default when low > 0) or "linear"
    [variables.controller.Gamma.F_C]  # adaptation gains are controller keys too
    [variables.controller.regressor_velocity]
    choices = ["actual", "reference", "desired"]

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

Method
------
CMA-ES (Hansen's ``cma`` package) in coordinates normalised to [0, 1] between each variable's bounds,
on a log scale for strictly positive gains (so a step is a factor, whatever the gain's size), with
cma's bound transformation; a choice is one coordinate cut into equal intervals.  Why: the cost is a
30 s nonlinear simulation with stick-slip switching, so it is non-smooth (piecewise, with jumps where
the hub sticks or breaks away) and has no usable gradient in the gains; the constraints (margins of
the converged linear check) are cheap to evaluate but not smooth either (crossovers appear and
vanish).  CMA-ES needs only the ranking of a population, copes with such costs and with gains that
interact (it learns their covariance), and evaluates a whole population at once, which is what the
batch engine parallelises.  A gradient refinement through a smoothed loop would optimise a different
(smoothed) problem; it is not done.

Ranking (feasibility first, then the objective; Deb's rules): a candidate is *feasible* when on the
nominal plant and on every scenario the check passes (stable, margins, converged), the simulation
does not diverge and every metric limit holds.  Its fitness is the objective ``risk`` over the
nominal plant and the scenarios (worst case by default) of ``sum_m w_m metric_m / scale_m``.  An
infeasible candidate ranks after every feasible one, by its constraint violation (:func:`violation`):
first those that fail on the nominal plant (fitness ``2e9 + V_nominal``), then those that pass there
but fail on some scenario (``1e9 + sum of V``), so the search moves towards feasibility before it
optimises.  The nominal plant is evaluated first for every candidate of a generation (simulation and
converged check): a candidate that fails there is not evaluated on the scenarios (a pre-filter that
loses nothing, since it is infeasible whatever the scenarios give).

Design basis: a scenario's plant is a true plant the controller does not know.  A law with a
design step (the ``lqg`` law's gains from its weights) is designed for each candidate once, on
the nominal plant with the candidate's keys, and that design is simulated and checked on every
scenario and validation draw (the batch engine's ``design="nominal"``, :mod:`flexdesign.design`;
calibrations with ``basis="plant"`` are made on each scenario's plant).  ``tune_report.json``
says so under ``"design"``; each run's record carries its ``design`` (``"nominal"``, or ``"own"``
for a law without designed values to hold).

Selection: the tuned set is the feasible candidate with the lowest objective, unless
``scenarios.validation`` > 0: then the ``finalists`` best feasible candidates are also run on that
many further draws of the same uncertainty (runs ``runs`` .. ``runs + validation - 1`` of its seed,
never seen by the search), and the tuned set is the finalist with the fewest validation failures
(the check fails or the simulation diverges, as ``flexdesign robustness`` counts them), then the
lowest objective.  The search optimises over a few plants; this guards the choice against a
plant the draws missed.  A feasible start is a candidate (index 0): never worse than the start,
the finalists are those no worse than it, the start among them, and the start is the tuned set when
nothing beats it (``tuned.toml`` then holds its values and says "no improvement over the start"
with the numbers; ``tune_report.json``: ``kept_start``).  Nothing is tuned only when nothing is
feasible, the start included.

Determinism and resume: the search's random numbers come from its own generator seeded by ``seed``
(never numpy's global one), every row of the batch engine depends only on its inputs (not on the
backend, the number of workers, the chunking or what a worker ran before), so a run is a function
of (base parameters, spec, seed): the same ``tuned.toml``, byte for byte, serially, on a process
pool and on Dask (tested with the built-in spec).  The run's folder is a study folder
(:class:`flexdesign.study.StudyFolder`): ``study.json`` keeps the inputs it was started with; after
the start and after each generation the state -- the candidates asked and their fitness, the
history and the best candidate -- is written whole to ``tune_state.json``; ``resume=True``
rebuilds the search by replaying the saved generations (asking again must give the saved
candidates exactly) and continues, so an interrupted and resumed run gives the same result as an
uninterrupted one.
"""

from __future__ import annotations

import math
import os
import time
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from flexdesign.batch import BatchOptions, run_batch
from flexdesign.configtext import config_overrides, portable_overrides, relative_law, toml_text
from flexdesign.controllers import get_law, law_for
from flexdesign.defaults import DELAY_SAMPLES, DURATION_S, MAX_CHECK_MODES, TUNE_MIN_POPULATION
from flexdesign.design import design_summary
from flexdesign.errors import CalibrationError, ParameterError
from flexdesign.metrics import METRICS, tunable_names
from flexdesign.params import RENAMED_KEYS, ParameterSet, key_info, read_toml
from flexdesign.progress import note
from flexdesign.schema import CHECK_CRITERIA, DURATION, FieldInfo, check, did_you_mean
from flexdesign.study import Progress, StudyFolder, fingerprint
from flexdesign.uncertainty import UncertaintySpec, nest_overrides, parse_uncertainty

from .check import DEFAULT_MIN_GAIN_MARGIN_DB, DEFAULT_MIN_PHASE_MARGIN_DEG
from .errors import TuneSpecError
from .linearize import POINTS
from .robustness import LOOPS, LinearVerdicts

__all__ = [
    "METHOD",
    "DesignVariable",
    "MetricLimit",
    "TuneSpec",
    "SPEC_KEYS",
    "parse_tune_spec",
    "load_tune_spec",
    "default_tune_spec",
    "violation",
    "TuneResult",
    "STUDY",
    "run_tune",
    "tuned_overrides",
    "tuned_config_text",
    "write_tune",
    "pareto_front",
    "convergence_plot",
    "pareto_plot",
]

def _unit(metric: str) -> str:
    return METRICS[metric].unit


#: The search method (the only one).
METHOD = "cma-es"
#: What the runs' laws are designed on (module docstring, Design basis).
_DESIGN = "nominal"
_TOP = ("method", "budget", "seed", "population", "sigma0", "duration", "variables", "objective",
        "constraints", "scenarios")
_NUMERIC = ("positive", "nonnegative", "any")
_CHECK_FIELDS = ("stable", "gm_db", "pm_deg", "dm_s", "least_damping", "max_abs_z")
#: Fitness offsets of candidates infeasible on a scenario / on the nominal plant (module docstring).
_TIER_OFFSET = {0: 0.0, 1: 1e9, 2: 2e9}
_STATE = "tune_state.json"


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

def _variable(base: ParameterSet, key: str, opts: Any, start: Any,
              source: str) -> DesignVariable:
    info = key_info(base, key)
    where = f"variables.{key}"
    if not isinstance(opts, Mapping):
        raise _fail(source, where, "expected a table (low / high / factor / scale, or choices)")
    if info.rule == "choice":
        extra = sorted(set(opts) - {"choices"})
        if extra:
            raise _fail(source, where, f"a choice takes only choices, not {', '.join(extra)}")
        choices = opts.get("choices", list(info.choices))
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
    factor = _checked(source, f"{where}.factor", opts.get("factor", 10.0), "variables.factor")
    if factor <= 1:
        raise _fail(source, f"{where}.factor", f"must be > 1, got {factor:g}")
    bounds = {}
    for b in ("low", "high"):
        if b in opts:
            bounds[b] = _checked(source, f"{where}.{b}", opts[b], f"variables.{b}")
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


def _variables(base: ParameterSet, data: Any, source: str) -> tuple[DesignVariable, ...]:
    if not isinstance(data, Mapping) or not data:
        raise _fail(source, "variables", "needs at least one design variable "
                                         "([variables.controller.<key>])")
    out: list[DesignVariable] = []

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
    """The built-in spec (``analysis/tune_default.toml``), around ``base``'s gains.

    For a law other than the paper's (and its baselines), the design variables are the law's
    tunable parameters over their ``tune`` ranges (:class:`flexdesign.controllers.Parameter`);
    objective, constraints and scenarios are the built-in spec's, as the law's
    :meth:`~flexdesign.controllers.Law.tune_spec` changes them (``pd_strain``: an absolute limit
    on the voltage noise).
    """
    text = (resources.files("flexdesign.analysis") / "tune_default.toml").read_text("utf-8")
    data = tomllib.loads(text)
    law = law_for(base)
    source = "built-in tune spec"
    if not law.same_table(get_law("adaptive")):
        source += f" for law {law.name!r}"
        variables: dict[str, Any] = {}
        for par in law.parameters:
            if par.tune is None:
                continue
            *path, name = par.key.split(".")
            table = variables
            for part in path:
                table = table.setdefault(part, {})
            low, high = par.tune
            table[name] = {"low": low, "high": high} | ({} if low > 0 else {"scale": "linear"})
        if not variables:
            raise TuneSpecError(f"law {law.name!r} declares no tunable parameter (Parameter.tune); "
                                "give a spec with --spec")
        data["variables"] = {"controller": variables}
        data = law.tune_spec(data)  # the law's own changes (Law.tune_spec)
    return parse_tune_spec(data, base, source=source)


# -- evaluation ----------------------------------------------------------------------------------

def _finite(value: Any) -> float | None:
    return None if value is None or not math.isfinite(float(value)) else float(value)


def violation(row: Mapping[str, Any], spec: TuneSpec, reference: Mapping[str, Any] | None, *,
              nominal: bool) -> tuple[float, list[str]]:
    """Constraint violation V >= 0 of one run (a batch row with the check's columns) and why.

    V = 0 exactly when the run meets every constraint.  Terms: per operating point and loop (a
    discrete-time law has only the sampled one: the row's continuous columns are empty), an
    unstable loop 1 + 100 (|z|max - 1) (sampled) or 1 + 10 max(0, -least damping) (continuous);
    a phase margin below the minimum (min - PM) / min; a |gain margin| below the minimum
    (min - |GM|) / min; a check that did not converge in the number of modes 0.5; a diverged
    simulation 2 + the fraction of the run it did not complete; a metric above its limit
    (value / limit - 1).  A run that could not be evaluated counts 10.

    Parameters
    ----------
    row : mapping
        A row of the batch table (simulation and :class:`~flexdesign.analysis.robustness.LinearVerdicts`).
    spec : TuneSpec
        Criteria and limits.
    reference : mapping, optional
        The start's metrics on the same scenario (for relative limits).
    nominal : bool
        The row is the nominal plant's (limits restricted to it apply).
    """
    if row.get("error"):
        return 10.0, [f"not evaluated: {row['error']}"]
    v, why = 0.0, []
    for point in POINTS:
        for loop in LOOPS:
            p = f"{point}_{loop}"
            if row[f"{p}_stable"] is None:  # no such loop: a discrete-time law has no continuous one
                continue
            if not row[f"{p}_stable"]:
                z, damping = _finite(row[f"{p}_max_abs_z"]), _finite(row[f"{p}_least_damping"])
                extra = (100 * max(0.0, z - 1) if z is not None
                         else 10 * max(0.0, -damping) if damping is not None else 0.0)
                v += 1 + extra
                why.append(f"{point}, {loop} loop unstable"
                           + (f" (|z|max {z:.4f})" if z is not None else ""))
            pm, gm = _finite(row[f"{p}_pm_deg"]), _finite(row[f"{p}_gm_db"])
            if pm is not None and pm < spec.min_phase_margin_deg:
                v += (spec.min_phase_margin_deg - pm) / max(spec.min_phase_margin_deg, 1e-9)
                why.append(f"{point}, {loop} loop: phase margin {pm:.1f} deg < "
                           f"{spec.min_phase_margin_deg:g} deg")
            if gm is not None and abs(gm) < spec.min_gain_margin_db:
                v += (spec.min_gain_margin_db - abs(gm)) / max(spec.min_gain_margin_db, 1e-9)
                why.append(f"{point}, {loop} loop: gain margin {gm:.1f} dB, |GM| < "
                           f"{spec.min_gain_margin_db:g} dB")
    if row["check_converged"] is False:
        v += 0.5
        why.append("check not converged in the number of modes")
    if not row["check_passed"] and v == 0:
        v, why = 0.1, why + ["check failed"]
    if row["diverged"]:
        done = _finite(row["diverged_time_s"]) or 0.0
        v += 2 + max(0.0, 1 - done / spec.duration)
        why.append(f"simulation diverged at {done:.3g} s ({row['diverged_signal']})")
        return v, why
    for lim in spec.limits:
        if lim.scenarios == "nominal" and not nominal:
            continue
        ref = None if reference is None else reference.get(lim.metric)
        bound, value = lim.bound(ref), _finite(row[lim.metric])
        if value is not None and value > bound:
            v += value / bound - 1
            why.append(f"{lim.metric} {value:.4g} > {bound:.4g} {_unit(lim.metric)}")
    return v, why


def _objective_value(metrics: Mapping[str, float | None], spec: TuneSpec,
                     scales: Mapping[str, float]) -> float | None:
    total = 0.0
    for name, weight in spec.weights:
        value = metrics[name]
        if value is None:
            return None
        total += weight * value / scales[name]
    return total


def _record(row: Mapping[str, Any], scenario: int, spec: TuneSpec, scales: Mapping[str, float],
            reference: Mapping[str, Any] | None) -> dict[str, Any]:
    """What the tuner keeps of one run: metrics, check figures, objective term, violation."""
    metrics = {m: _finite(row.get(m)) for m in tunable_names()}
    loops = {f"{p}_{lp}": {f: (row[f"{p}_{lp}_{f}"] if f == "stable"
                               else _finite(row[f"{p}_{lp}_{f}"])) for f in _CHECK_FIELDS}
             for p in POINTS for lp in LOOPS}
    v, why = violation(row, spec, reference, nominal=scenario == 0)
    return {"scenario": scenario, "error": row.get("error", ""), "diverged": bool(row["diverged"]),
            "design": row.get("design"), "metrics": metrics,
            "check": {"passed": row["check_passed"], "converged": row["check_converged"],
                      "modes_used": row["check_modes_used"], "loops": loops},
            "objective": None if row["diverged"] or row.get("error")
            else _objective_value(metrics, spec, scales),
            "violation": v, "reasons": why}


def _risk(values: Sequence[float | None], risk: str) -> float | None:
    if not values or any(v is None for v in values):
        return None
    return max(values) if risk == "worst" else float(np.mean(values))


def _candidate(index: int, generation: int, values: Mapping[str, Any],
               records: list[dict[str, Any]], n_scenarios: int, spec: TuneSpec) -> dict[str, Any]:
    """Aggregate one gain set's runs: tier (0 feasible, 1 fails a scenario, 2 fails the nominal
    plant), violation, objective and fitness (module docstring)."""
    if records[0]["violation"] > 0:
        tier, v = 2, records[0]["violation"]
    else:
        v = float(sum(r["violation"] for r in records))
        tier = 1 if v > 0 else 0
    objective = _risk([r["objective"] for r in records], spec.risk) \
        if len(records) == n_scenarios else None
    fitness = objective if tier == 0 else _TIER_OFFSET[tier] + v
    worst = {m: max((r["metrics"][m] for r in records if r["metrics"][m] is not None),
                    default=None) for m in tunable_names()}
    return {"index": index, "generation": generation, "values": dict(values), "tier": tier,
            "feasible": tier == 0, "fitness": fitness, "objective": objective, "violation": v,
            "scenarios_evaluated": len(records), "worst": worst, "records": records}


def _compact(candidate: Mapping[str, Any]) -> dict[str, Any]:
    """A candidate without its per-run records (what the history keeps), plus the nominal check's
    smallest margins."""
    out = {k: v for k, v in candidate.items() if k != "records"}
    loops = candidate["records"][0]["check"]["loops"].values()
    for name in ("gm_db", "pm_deg"):
        vals = [abs(lp[name]) if name == "gm_db" else lp[name] for lp in loops
                if lp[name] is not None]
        out[f"nominal_min_{name}"] = min(vals, default=None)
    return out


def _rows(base: ParameterSet, runs: list[dict[str, Any]], spec: TuneSpec,
          backend: Any) -> list[dict[str, Any]]:
    # chunks: flexdesign.study.chunk_size; each run's law designed on base + its controller keys
    options = BatchOptions(duration=spec.duration, design=_DESIGN)
    batch = run_batch(base, runs, options=options, evaluators=(spec.verdicts(),), backend=backend,
                      progress=False)
    return batch.table.to_pylist()


def _evaluate(base: ParameterSet, spec: TuneSpec, candidates: list[dict[str, Any]],
              scenarios: list[dict[str, Any]], start: Mapping[str, Any] | None,
              scales: Mapping[str, float] | None, backend: Any, first_index: int,
              generation: int) -> tuple[list[dict[str, Any]], int]:
    """Evaluate gain sets: the nominal plant for all, the scenarios for those feasible there.

    ``start`` None: evaluating the start itself (every scenario, its own reference, scales from
    its nominal metrics).  Returns the candidates and the number of runs made.
    """
    n = len(scenarios)
    if start is None:
        rows = _rows(base, [dict(s) for s in scenarios], spec, backend)
        nominal = {m: _finite(rows[0].get(m)) for m in tunable_names()}
        scales = _scales(spec, nominal)
        records = [_record(r, i, spec, scales, {m: _finite(r.get(m)) for m in tunable_names()})
                   for i, r in enumerate(rows)]
        values = {v.key: v.start for v in spec.variables}
        return [_candidate(0, 0, values, records, n, spec)], n
    refs = [r["metrics"] for r in start["records"]]
    first = _rows(base, [dict(c) for c in candidates], spec, backend)
    records = [[_record(r, 0, spec, scales, refs[0])] for r in first]
    ok = [i for i, rec in enumerate(records) if rec[0]["violation"] == 0]
    runs = [{**scenarios[s], **candidates[i]} for i in ok for s in range(1, n)]
    if runs:
        rest = _rows(base, runs, spec, backend)
        for j, i in enumerate(ok):
            for k, row in enumerate(rest[j * (n - 1):(j + 1) * (n - 1)]):
                records[i].append(_record(row, k + 1, spec, scales, refs[k + 1]))
    out = [_candidate(first_index + i, generation, c, records[i], n, spec)
           for i, c in enumerate(candidates)]
    return out, len(candidates) + len(runs)


def _scales(spec: TuneSpec, nominal: Mapping[str, float | None]) -> dict[str, float]:
    scales = dict(spec.scales)
    for name, _ in spec.weights:
        if name not in scales:
            value = nominal[name]
            if value is None or not value > 0:
                raise _fail(spec.source, f"objective.weights.{name}",
                            f"the start's nominal value ({value}) cannot normalise it (the start "
                            f"diverged or gives 0): give objective.scales.{name}")
            scales[name] = value
    return scales


# -- the search ----------------------------------------------------------------------------------

class _Randn:
    """The search's own normal generator (``cma``'s ``randn`` option), never numpy's global one."""

    def __init__(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)

    def __call__(self, *shape: int) -> np.ndarray:
        return self.rng.standard_normal(shape)


def _strategy(spec: TuneSpec):
    import cma

    x0 = [min(max(v.coordinate(v.start), 0.0), 1.0) for v in spec.variables]
    opts = {"bounds": [0.0, 1.0], "popsize": spec.population, "randn": _Randn(spec.seed),
            "seed": math.nan, "verbose": -9, "verb_log": 0, "verb_disp": 0,
            "maxfevals": math.inf, "tolflatfitness": 5}
    return cma.CMAEvolutionStrategy(x0, spec.sigma0, opts)


def _decode(spec: TuneSpec, x: Sequence[float]) -> dict[str, Any]:
    return {v.key: v.value(xi) for v, xi in zip(spec.variables, x, strict=True)}


@dataclass(frozen=True)
class TuneResult:
    """A finished tuning run (``report`` is what ``tune_report.json`` holds).

    Attributes
    ----------
    spec : TuneSpec
        The spec run.
    base : ParameterSet
        The start (gains) and nominal plant.
    start : dict
        The start's evaluation (per scenario: metrics, check figures, violation, objective).
    best : dict or None
        The tuned candidate (module docstring, Selection: the lowest objective, or with
        validation the finalist with the fewest validation failures; a feasible start is one,
        and the result when nothing beats it), or None when none was feasible, the start
        included.
    history : list of dict
        Every candidate evaluated, without per-run records.
    report : dict
        Method, settings, initial and final evaluation per scenario, history, wall time.
    paths : tuple of Path
        The files written (``out_dir`` of :func:`run_tune`; none without).
    """

    spec: TuneSpec
    base: ParameterSet
    start: dict[str, Any]
    best: dict[str, Any] | None
    history: list[dict[str, Any]]
    report: dict[str, Any]
    paths: tuple[Path, ...] = ()

    @property
    def kept_start(self) -> bool:
        """Whether the tuned set is the start itself (nothing feasible beat it)."""
        return self.best is not None and self.best["index"] == self.start["index"]

    def start_note(self) -> str:
        """``no improvement over the start: ...`` with the numbers when the start is kept, else
        ``""``."""
        if not self.kept_start:
            return ""
        start = self.start["objective"]
        searched = self.report["search_best_objective"]
        n = self.report["evaluations"]["gain_sets"]
        if searched is None:
            why = f"none of the {n} gain sets searched was feasible"
        elif searched >= start:
            why = f"the best feasible of the {n} gain sets searched has {_fmt(searched)}"
        else:
            why = (f"the feasible sets with less ({_fmt(searched)} the least of {n} searched) "
                   "failed more validation draws")
        return f"no improvement over the start: objective {_fmt(start)} (start); {why}"

    @property
    def tuned(self) -> ParameterSet | None:
        """The tuned parameter set (None when no candidate was feasible)."""
        if self.best is None:
            return None
        return self.base.with_overrides(nest_overrides(self.best["values"]))

    def summary(self) -> str:
        """Readable summary: the tuned gains; start vs tuned per scenario (objective term,
        metrics, smallest margins, N used, verdict); evaluations, stop reason, wall time."""
        lines = []
        if self.best is not None:
            lines.append(("tuned gains (the start's): " if self.kept_start else "tuned gains: ")
                         + ", ".join(
                f"{k.removeprefix('controller.')} = {v}" for k, v in self.best["values"].items()))
        head = ("scenario", "set", "J", "dwell max", "move max", "u>50Hz", "GM min", "PM min", "N",
                "verdict")
        rows = [head]
        names = self.spec.scenario_names()
        for label, cand in (("start", self.start),
                            ("tuned", None if self.kept_start else self.best)):
            for rec in [] if cand is None else cand["records"]:
                m, loops = rec["metrics"], rec["check"]["loops"].values()
                gm = min((abs(lp["gm_db"]) for lp in loops if lp["gm_db"] is not None), default=None)
                pm = min((lp["pm_deg"] for lp in loops if lp["pm_deg"] is not None), default=None)
                verdict = "ok" if rec["violation"] == 0 else "FAIL: " + "; ".join(rec["reasons"][:2])
                rows.append((names[rec["scenario"]], label, _num(rec["objective"], ".3f"),
                             _num(m["dwell_error_max_rad"]), _num(m["move_error_max_rad"]),
                             _num(m["control_hf_rms_V"], ".3f"), _num(gm, ".2f"), _num(pm, ".1f"),
                             str(rec["check"]["modes_used"]), verdict))
        order = {name: i for i, name in enumerate(names)}
        rows[1:] = sorted(rows[1:], key=lambda r: (order[r[0]], r[1]))
        widths = [max(len(r[i]) for r in rows) for i in range(len(head) - 1)]
        lines += ["  ".join(c.ljust(w) for c, w in zip(r[:-1], widths, strict=True)) + "  " + r[-1]
                  for r in rows]
        r = self.report
        lines.append(f"{r['evaluations']['gain_sets']} gain sets ({r['evaluations']['runs']} runs), "
                     f"{r['method']['generations']} generations, stop: {r['method']['stop']}; "
                     f"{r['wall_time_s']:.1f} s")
        if self.kept_start:
            lines.append(self.start_note())
        if self.best is None:
            lines.append("FAILED: no candidate met every constraint on every scenario within the "
                         "budget, the start included (the least violation is in "
                         "tune_report.json)")
        return "\n".join(lines)


def _num(x: float | None, fmt: str = ".4f") -> str:
    return "-" if x is None else format(x, fmt)


#: The study's name (its folder's ``study.json`` and the command that resumes it).
STUDY = "tune"


def _fingerprint(base: ParameterSet, spec: TuneSpec) -> str:
    settings = spec.as_dict()
    settings.pop("budget")  # a resumed run may have another budget
    return fingerprint({"base": base.as_dict(), "name": base.name, "spec": settings,
                        "scenarios": spec.scenario_overrides(), "design": _DESIGN})


def _load_state(folder: StudyFolder, digest: str, budget: int) -> dict[str, Any]:
    state = folder.read_state(_STATE, digest)
    done = sum(len(g["fitness"]) for g in state["generations"])
    if done > budget:
        raise TuneSpecError(f"resume: the interrupted run already evaluated {done} gain sets, "
                            f"more than budget = {budget}")
    return state


def _replay(es, state: Mapping[str, Any]) -> None:
    """Rebuild the search by asking again and telling the saved fitness (exactly the saved
    candidates, or the state is not this search's)."""
    for g, gen in enumerate(state["generations"], start=1):
        xs = es.ask()
        if not np.array_equal(np.asarray(xs), np.asarray(gen["x"])):
            raise TuneSpecError(f"resume: generation {g} does not replay (another version of "
                                "cma or a changed state file); start a new run")
        es.tell(xs, gen["fitness"])


def run_tune(base: ParameterSet, spec: TuneSpec, *, backend: Any = None,
             out_dir: str | Path | None = None, resume: bool = False,
             progress: bool | None = None, inputs: Mapping[str, Any] | None = None) -> TuneResult:
    """Search gains (module docstring) and, with ``out_dir``, write the outputs.

    Parameters
    ----------
    base : ParameterSet
        Start gains and nominal plant.
    spec : TuneSpec
        Variables, objective, constraints, scenarios, budget and seed.
    backend : flexdesign.batch backend, optional
        Serial (default), local processes or Dask; not closed here.
    out_dir : path, optional
        Folder for ``tune_state.json`` (after every generation) and the outputs of
        :func:`write_tune`; needed for ``resume``.
    resume : bool
        Continue the interrupted run in ``out_dir`` (same base and spec; the budget may differ).
    progress : bool, optional
        Progress bar on stderr (default: when stderr is a terminal).
    inputs : mapping, optional
        What the caller started the run with, kept in ``study.json`` (the command line keeps
        its options there, so that ``--resume DIR`` needs nothing else); on resume, default: the
        saved ones.
    """
    started = time.perf_counter()
    if resume and out_dir is None:
        raise TuneSpecError("resume: needs the output folder of the interrupted run")
    folder = None if out_dir is None else StudyFolder(out_dir, STUDY)
    digest = _fingerprint(base, spec)
    scenarios = spec.scenario_overrides()
    state = None
    if resume:
        saved = folder.inputs()
        inputs = saved if inputs is None else inputs
        if (folder.path / _STATE).exists():  # else interrupted before the start was evaluated
            state = _load_state(folder, digest, spec.budget)
    if folder is not None:
        folder.start(inputs)  # a resumed run keeps what it now runs with (e.g. a raised budget)
    if state is None:
        (start,), runs = _evaluate(base, spec, [], scenarios, None, None, backend, 0, 0)
        state = {"fingerprint": digest, "start": start, "generations": [], "history": [],
                 "top": [], "runs": runs, "elapsed_s": 0.0}
    state["budget"] = spec.budget
    start = state["start"]
    scales = _scales(spec, start["records"][0]["metrics"])
    es = _strategy(spec)
    _replay(es, state)
    done = len(state["history"])
    elapsed0 = state["elapsed_s"]
    stop: dict[str, Any] = {}
    note(f"tune: start {_start_line(start, len(scenarios))}")
    with Progress(spec.budget, unit="gain set", initial=done, enabled=progress,
                  line_every=spec.population) as bar:  # off a terminal: a line per generation
        if folder is not None:
            folder.write_json(_STATE, state, indent=None)
        while done + spec.population <= spec.budget:
            stop = dict(es.stop())
            if stop:
                break
            xs = es.ask()
            cands = [_decode(spec, x) for x in xs]
            gen = len(state["generations"]) + 1
            evaluated, runs = _evaluate(base, spec, cands, scenarios, start, scales, backend,
                                        done + 1, gen)
            fitness = [c["fitness"] for c in evaluated]
            es.tell(xs, fitness)
            state["generations"].append({"x": [list(map(float, x)) for x in xs],
                                         "fitness": fitness})
            state["history"] += [_compact(c) for c in evaluated]
            state["runs"] += runs
            top = sorted(state["top"] + [c for c in evaluated if c["feasible"]],
                         key=lambda c: (c["objective"], c["index"]))
            state["top"] = top[:max(1, spec.finalists if spec.validation else 1)]
            best = state["top"][0] if state["top"] else None
            done += len(evaluated)
            state["elapsed_s"] = elapsed0 + time.perf_counter() - started
            if folder is not None:
                folder.write_json(_STATE, state, indent=None)
            bar.update(len(evaluated), note=_generation_note(gen, evaluated, best, start))
    finalists = _finalists(state, spec)
    state["validation"] = _validate(base, spec, finalists, backend)
    state["runs"] += len(state["validation"]) * spec.validation
    if folder is not None:
        folder.write_json(_STATE, state, indent=None)
    stop_reason = "budget" if not stop else "cma-es: " + ", ".join(f"{k}={v}" for k, v in stop.items())
    result = _result(base, spec, state, finalists, stop_reason,
                     elapsed0 + time.perf_counter() - started, backend, inputs or {})
    if folder is not None:
        result = replace(result, paths=tuple(write_tune(result, folder.path)))
    return result


def _start_line(start: Mapping[str, Any], n_scenarios: int) -> str:
    """The start's evaluation in a line: its objective, or where it fails."""
    if _start_feasible(start):
        return (f"feasible ({n_scenarios} of {n_scenarios} runs pass), objective "
                f"{_fmt(start['objective'])}: a candidate, the result is never worse")
    failed = sum(r["violation"] > 0 for r in start["records"])
    run = "the nominal plant" if start["records"][0]["violation"] > 0 else "a scenario"
    return (f"infeasible (fails on {run}; {failed} of {len(start['records'])} runs fail): not a "
            "candidate")


def _generation_note(generation: int, evaluated: Sequence[Mapping[str, Any]],
                     best: Mapping[str, Any] | None, start: Mapping[str, Any]) -> str:
    """What a progress line says after a generation: its feasible share and the best objective
    so far (the start's when it is feasible and nothing beat it)."""
    values = [c["objective"] for c in (best, start if _start_feasible(start) else None)
              if c is not None]
    return (f"generation {generation}: feasible {sum(c['feasible'] for c in evaluated)}/"
            f"{len(evaluated)}, best so far {_fmt(min(values, default=None))}")


def _validate(base: ParameterSet, spec: TuneSpec, finalists: list[dict[str, Any]],
              backend: Any) -> list[dict[str, Any]]:
    """Run the finalists on the validation draws; per finalist its failures (check failed or
    diverged) with the reasons."""
    draws = spec.validation_overrides()
    if not draws or not finalists:
        return []
    rows = _rows(base, [{**d, **c["values"]} for c in finalists for d in draws], spec, backend)
    out = []
    for k, c in enumerate(finalists):
        failed = []
        for j, row in enumerate(rows[k * len(draws):(k + 1) * len(draws)]):
            if row["error"] or row["diverged"] or not row["check_passed"]:
                failed.append({"draw": spec.scenarios.runs + j,
                               "reasons": violation(row, spec, None, nominal=False)[1]})
        out.append({"index": c["index"], "objective": c["objective"], "draws": len(draws),
                    "failures": len(failed), "failed_draws": failed})
    return out


def _start_feasible(start: Mapping[str, Any] | None) -> bool:
    return start is not None and start["feasible"] and start["objective"] is not None


def _finalists(state: Mapping[str, Any], spec: TuneSpec) -> list[dict[str, Any]]:
    """The candidates the tuned set is chosen from (module docstring, Selection): the best
    feasible ones by objective, the start among them when it is feasible, none worse than a
    feasible start; ``finalists`` of them with validation draws, else one."""
    start = state.get("start")
    pool = list(state["top"])
    if _start_feasible(start):
        pool = [c for c in pool if c["objective"] <= start["objective"]] + [start]
    pool.sort(key=lambda c: (c["objective"], c["index"]))  # a tie: the start (index 0) first
    return pool[:max(1, spec.finalists if spec.validation else 1)]


def _chosen(finalists: Sequence[Mapping[str, Any]],
            validation: Sequence[Mapping[str, Any]]) -> dict[str, Any] | None:
    """The tuned candidate: the finalist with the fewest validation failures, then the lowest
    objective (without validation: the lowest objective); None without a finalist."""
    if not finalists:
        return None
    failures = {v["index"]: v["failures"] for v in validation}
    return dict(min(finalists, key=lambda c: (failures.get(c["index"], 0), c["objective"],
                                              c["index"])))


def _result(base: ParameterSet, spec: TuneSpec, state: Mapping[str, Any],
            finalists: Sequence[Mapping[str, Any]], stop: str, wall: float, backend: Any,
            inputs: Mapping[str, Any]) -> TuneResult:
    import cma

    start, best = state["start"], _chosen(finalists, state.get("validation", []))
    searched = min((c["objective"] for c in state["history"] if c["feasible"]), default=None)
    scenarios = spec.scenario_overrides()
    names = spec.scenario_names()
    report = {
        "method": {
            "name": "CMA-ES", "library": f"cma {cma.__version__}", "population": spec.population,
            "sigma0": spec.sigma0, "seed": spec.seed, "budget": spec.budget,
            "generations": len(state["generations"]), "stop": stop,
            "description": "flexdesign.analysis.tune, module docstring (Method)",
        },
        "spec": spec.as_dict(),
        "base": base.name,
        "inputs": dict(inputs),
        "scenarios": [{"name": n, "overrides": o} for n, o in zip(names, scenarios, strict=True)],
        "design": design_summary(base, design=_DESIGN) | {
            "candidates": "each candidate designed once on the nominal plant with its own keys; "
                          "its scenario and validation runs hold that design"},
        "variables": {v.key: {"start": v.start, "tuned": None if best is None
                              else best["values"][v.key], "bounds": v.describe()}
                      for v in spec.variables},
        "initial": _summary(start),
        "final": None if best is None else _summary(best),
        "improvement": None if best is None or start["objective"] is None
        else 1 - best["objective"] / start["objective"],
        "kept_start": best is not None and best["index"] == start["index"],
        "search_best_objective": searched,
        "validation": {"draws": spec.validation, "finalists": state.get("validation", []),
                       "rule": "finalists = the best feasible candidates by objective, a "
                               "feasible start among them and none worse than it; tuned = "
                               "the fewest failures (check failed or diverged) on the validation "
                               "draws, then the lowest objective"},
        "evaluations": {"gain_sets": len(state["history"]), "start": 1,
                        "runs": state["runs"],
                        "runs_note": f"each run = one {spec.duration:g} s simulation + one "
                                     "converged check",
                        "feasible": sum(c["feasible"] for c in state["history"])},
        "history": state["history"],
        "backend": getattr(backend, "description", "serial"),
        "wall_time_s": wall,
    }
    return TuneResult(spec=spec, base=base, start=start, best=best, history=state["history"],
                      report=report)


def _summary(candidate: Mapping[str, Any]) -> dict[str, Any]:
    return {k: candidate[k] for k in ("index", "values", "feasible", "tier", "objective",
                                      "violation", "worst")} | {"per_scenario": candidate["records"]}


# -- outputs -------------------------------------------------------------------------------------

def tuned_overrides(base: ParameterSet, tuned: ParameterSet) -> dict[str, Any]:
    """Keys (flat) where ``tuned`` differs from the preset it is based on: the tuned gains and any
    key the base configuration had already changed (:func:`flexdesign.configtext.config_overrides`;
    ``base`` names the preset, which ``tuned`` shares)."""
    return config_overrides(tuned)


def _start_text(result: TuneResult, folder: Path | None) -> str:
    """Where the start came from: its config file (relative to ``folder``, where tuned.toml is
    written) or the preset, and its law (a law file relative to ``folder`` too)."""
    config = result.report["inputs"].get("config")
    law = result.base.controller.law
    if folder is not None:
        law = relative_law(law, folder)
        if config:
            config = Path(os.path.relpath(os.path.abspath(config), os.path.abspath(folder))).as_posix()
    where = f"config {config}" if config else f"the preset {result.base.name}"
    return f"{where} (law {law!r}; paths relative to this file)" if folder is not None and (
        config or law != result.base.controller.law) else f"{where} (law {law!r})"


def tuned_config_text(result: TuneResult, folder: str | Path | None = None) -> str:
    """``tuned.toml``: a configuration holding only the keys that differ from the preset (the
    changed gains, with their start values as comments, and what the base configuration already
    changed), loadable by every command.

    ``folder``, where it is written: a law file and the start's config are named relative to it
    (the file runs from any working directory); None: absolute.
    """
    if result.best is None:
        raise ValueError("no feasible candidate: nothing to write")
    folder = None if folder is None else Path(folder)
    start = {v.key: v.start for v in result.spec.variables}
    flat = tuned_overrides(result.base, result.tuned)
    if folder is not None:
        flat = portable_overrides(flat, folder)
    notes = {k: (f"start {start[k]!r}" if k in start else "from the base configuration")
             for k in flat}
    r = result.report
    head = [f"# Tuned by `flexdesign tune` ({r['method']['name']}, seed {result.spec.seed}, "
            f"{r['evaluations']['gain_sets']} gain sets; spec: {result.spec.source})",
            f"# from the start: {_start_text(result, folder)}.",
            f"# Worst case over the nominal plant and {len(r['scenarios']) - 1} scenarios:",
            f"# objective {_fmt(result.start['objective'])} -> {_fmt(result.best['objective'])}; "
            "the check passes on all of them." + _validation_note(result),
            *([f"# {result.start_note()}."] if result.kept_start else []),
            "#   flexdesign check --config tuned.toml",
            f"#   flexdesign {_run_command(result.tuned)} --config tuned.toml", ""]
    return "\n".join(head) + toml_text(nest_overrides(flat), notes).rstrip() + "\n"


def _run_command(params: ParameterSet) -> str:
    """The command that runs a configuration on the paper's trajectory: ``reproduce`` for the
    paper's law (its experiment with both baselines), ``run`` for any other law."""
    return "reproduce" if law_for(params).same_table(get_law("adaptive")) else "run"


def _validation_note(result: TuneResult) -> str:
    entry = [v for v in result.report["validation"]["finalists"]
             if v["index"] == result.best["index"]]
    if not entry:
        return ""
    return (f"\n# Validation: the check fails on {entry[0]['failures']} of {entry[0]['draws']} "
            "further draws of the scenarios' uncertainty.")


def _fmt(value: float | None) -> str:
    return "-" if value is None else f"{value:.4g}"


def pareto_front(points: np.ndarray) -> np.ndarray:
    """Indices of the non-dominated rows of ``points`` (minimise every column), sorted by the
    first column."""
    pts = np.asarray(points, dtype=float)
    keep = [i for i in range(len(pts))
            if not np.any(np.all(pts <= pts[i], axis=1) & np.any(pts < pts[i], axis=1))]
    return np.array(sorted(keep, key=lambda i: tuple(pts[i])), dtype=int)


def _tracking(candidate: Mapping[str, Any]) -> float | None:
    w = candidate["worst"]
    vals = [w["dwell_error_max_rad"], w["move_error_max_rad"]]
    return None if any(v is None for v in vals) else max(vals)


def write_tune(result: TuneResult, out_dir: str | Path) -> list[Path]:
    """Write ``tuned.toml`` (when a candidate is feasible), ``tune_report.json``,
    ``uncertainty.toml`` (the scenarios, for ``flexdesign robustness``) and the plots
    ``convergence.png``, ``tracking.png`` (start vs tuned on the nominal plant: error and voltage)
    and ``pareto.png``."""
    from flexdesign.plots import comparison_plot, save_figure
    from flexdesign.simulate import simulate

    folder = StudyFolder(out_dir, STUDY)
    out = folder.path
    paths = []
    if result.best is not None:
        paths.append(folder.write("tuned.toml", tuned_config_text(result, out).encode()))
    paths.append(folder.write_json("tune_report.json", result.report, indent=1))
    if result.spec.scenario_table is not None:
        text = ("# The tuning scenarios as an uncertainty spec, for\n#   flexdesign robustness "
                "--config tuned.toml --uncertainty uncertainty.toml --runs 200\n"
                "# (runs 0 .. runs-1 of this seed are the tuning draws; --seed S tests new ones)\n")
        paths.append(folder.write("uncertainty.toml",
                                  (text + toml_text(result.spec.scenario_table)).encode()))
    paths.append(save_figure(convergence_plot(result), out / "convergence.png"))
    if result.best is not None:
        runs = {"start gains": simulate(result.base, duration=result.spec.duration),
                "tuned gains": simulate(result.tuned, duration=result.spec.duration)}
        paths.append(save_figure(comparison_plot(runs, result.base), out / "tracking.png"))
    if any(c["feasible"] and _tracking(c) is not None for c in result.history):
        paths.append(save_figure(pareto_plot(result), out / "pareto.png"))
    return paths


def convergence_plot(result: TuneResult):
    """Objective of the feasible candidates and best so far (top); constraint violation of the
    infeasible ones by tier (bottom); against the number of gain sets evaluated.  A panel with
    nothing to draw is left out: a run without a feasible candidate (nor a start objective) shows
    the violation alone, one whose candidates were all feasible the objective alone."""
    import matplotlib.pyplot as plt

    hist = result.history
    idx = np.array([c["index"] for c in hist])
    feas = np.array([c["feasible"] for c in hist], dtype=bool)
    obj = np.array([np.nan if c["objective"] is None else c["objective"] for c in hist])
    start = result.start["objective"]
    tiers = [(np.array([c["tier"] == tier for c in hist], dtype=bool), color, label)
             for tier, color, label in ((2, "tab:red", "fails on the nominal plant"),
                                        (1, "tab:orange", "fails on a scenario"))]
    tiers = [t for t in tiers if t[0].any()]
    panels = (["objective"] if feas.any() or start is not None else []) + (["violation"] if tiers else [])
    fig, axes = plt.subplots(max(len(panels), 1), 1, figsize=(9, 3.5 * max(len(panels), 1) + 0.5),
                             sharex=True, layout="constrained", squeeze=False)
    axes = dict(zip(panels, axes[:, 0], strict=False))
    if (ax_j := axes.get("objective")) is not None:
        if feas.any():
            ax_j.plot(idx[feas], obj[feas], ".", color="tab:blue", ms=4, label="feasible candidate")
            best = np.fmin.accumulate(np.where(feas, obj, np.nan))
            ax_j.plot(idx, best, "-", color="k", lw=1.5, label="best feasible so far")
        if start is not None:
            ax_j.axhline(start, color="tab:red", ls="--", lw=1,
                         label="start" + ("" if result.start["feasible"] else " (infeasible)"))
        ax_j.set_yscale("log")
        ax_j.set_ylabel(f"objective ({result.spec.risk} case)")
        ax_j.legend(fontsize=8)
    if (ax_v := axes.get("violation")) is not None:
        for sel, color, label in tiers:
            ax_v.plot(idx[sel], [hist[i]["violation"] for i in np.flatnonzero(sel)], ".",
                      color=color, ms=4, label=label)
        ax_v.set_yscale("log")
        ax_v.set_ylabel("constraint violation V")
        ax_v.legend(fontsize=8)
    ax = fig.axes[-1]
    ax.set_xlabel("gain sets evaluated")
    if not panels:  # no gain set evaluated (a budget spent before the first generation)
        ax.text(0.5, 0.5, "no gain set evaluated", ha="center", va="center", transform=ax.transAxes)
    fig.axes[0].set_title(f"flexdesign tune: CMA-ES, population {result.spec.population}, "
                          f"seed {result.spec.seed}" + ("" if feas.any() else ": no feasible candidate"))
    return fig


def pareto_plot(result: TuneResult):
    """Worst-case tracking error (max |e|, dwells and moves) against worst-case u RMS above 50 Hz
    of the feasible candidates, the non-dominated ones joined, the start and the tuned set
    marked."""
    import matplotlib.pyplot as plt

    feas = [c for c in result.history if c["feasible"] and _tracking(c) is not None]
    pts = np.array([[_tracking(c), c["worst"]["control_hf_rms_V"]] for c in feas])
    fig, ax = plt.subplots(figsize=(7, 5), layout="constrained")
    ax.plot(pts[:, 0], pts[:, 1], ".", color="0.6", ms=5, label="feasible candidates")
    front = pts[pareto_front(pts)]
    ax.plot(front[:, 0], front[:, 1], "o-", color="tab:blue", ms=4, lw=1, label="Pareto front")
    for cand, marker, label in ((result.start, "x", "start"), (result.best, "*", "tuned")):
        if cand is not None and _tracking(cand) is not None:
            ax.plot(_tracking(cand), cand["worst"]["control_hf_rms_V"], marker, ms=12,
                    color="tab:red" if label == "start" else "k",
                    label=label + ("" if cand["feasible"] else " (infeasible)"))
    ax.set_xscale("log")
    ax.set_xlabel("worst-case max |e| over dwells and moves [rad]")
    ax.set_ylabel("worst-case u RMS above 50 Hz [V]")
    ax.legend(fontsize=8)
    ax.set_title("tracking against voltage noise, feasible candidates")
    return fig
