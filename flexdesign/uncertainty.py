"""Uncertainty specifications: distributions over preset keys, sampled per run from a master seed.

An uncertainty spec is a TOML file with the configuration's layout in which a key holds a
distribution table instead of a value::

    runs = 200                 # number of runs (the CLI's --runs overrides it)
    seed = 2024                # master seed (--seed overrides it)
    noise = "per-run"          # "per-run": each run its own sensors.noise_seed; "fixed": the config's

    [plant.F_C]                # Coulomb level, +-15 % around the configured value
    distribution = "uniform"
    relative = true
    low = 0.85
    high = 1.15

    [sensors.velocity_estimator]
    distribution = "choice"
    values = ["difference", "exact"]
    weights = [3, 1]

Distributions (``relative = true`` makes every number a factor of the nominal value):

- ``uniform``: ``low``, ``high`` (low < high);
- ``normal``: ``mean`` (default: the nominal), ``std`` > 0, optional truncation ``low``/``high``;
- ``lognormal``: ``median`` (default: the nominal), ``sigma`` > 0 (standard deviation of the log),
  optional truncation ``low``/``high``;
- ``choice``: ``values`` (numbers, strings or booleans as the key takes), optional ``weights`` >= 0.

Discrete keys (integers such as ``link.modes``, strings, booleans) take only ``choice``.  Every value a
distribution can produce must be admissible for its key (:func:`flexdesign.params.field_info`): a
normal or lognormal distribution on a bounded key needs truncation bounds inside the admissible
range.  ``link.tip_mass`` and ``link.length`` are calibrated when unset; their nominal is then the
calibrated value, and a run that samples one of them keeps the other at its calibrated value.
``sensors.noise_seed`` is not sampled: with ``noise = "per-run"`` it is derived per run.

Correlated keys: a top-level table ``[correlation]`` with ``keys`` (continuous keys of the spec)
and ``matrix`` (their correlation matrix: symmetric, ones on the diagonal, positive definite)
draws those keys together through a Gaussian copula: each key's uniform draw is mapped to a
standard normal, the normals are correlated by the Cholesky factor of the matrix and mapped back,
so every key keeps its own distribution (truncation included) and two normals get the correlation
asked.  ``flexdesign identify --uncertainty-out`` writes one with the fit's correlations::

    [correlation]
    keys = ["plant.F_C", "plant.F_V"]
    matrix = [[1.0, -0.98], [-0.98, 1.0]]

Seeds: run ``i`` draws its values from ``numpy.random.SeedSequence([seed, i])`` (first spawned
child) and its noise seed from the second child, so a run's values depend only on the master seed
and its index, never on how the runs are split into chunks or workers.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.special import ndtr, ndtri

from .defaults import UNCERTAINTY_RUNS, UNCERTAINTY_SEED
from .errors import CalibrationError, ParameterError
from .params import RENAMED_KEYS, FieldInfo, ParameterSet, key_info, key_value, read_toml
from .schema import NUMERIC_RULES, check, did_you_mean

__all__ = [
    "DISTRIBUTIONS",
    "SPEC_KEYS",
    "Distribution",
    "UncertaintySpec",
    "load_uncertainty",
    "parse_uncertainty",
    "run_seeds",
    "nest_overrides",
]

#: Distribution names and the keys each accepts (besides ``distribution`` and ``relative``).
DISTRIBUTIONS: dict[str, tuple[str, ...]] = {
    "uniform": ("low", "high"),
    "normal": ("mean", "std", "low", "high"),
    "lognormal": ("median", "sigma", "low", "high"),
    "choice": ("values", "weights"),
}
_REQUIRED = {"uniform": ("low", "high"), "normal": ("std",), "lognormal": ("sigma",),
             "choice": ("values",)}
_TOP_LEVEL = ("runs", "seed", "noise", "correlation")
#: The rules of a spec's keys: its top level, and the keys of a distribution's table.
SPEC_KEYS: dict[str, FieldInfo] = {
    "runs": FieldInfo("", "number of runs", "count"),
    "seed": FieldInfo("", "master seed of the draws", "seed"),
    "noise": FieldInfo("", "sensor noise seeds per run or fixed", "choice",
                       choices=("per-run", "fixed")),
    "distribution": FieldInfo("", "the distribution", "choice", choices=tuple(DISTRIBUTIONS)),
    "relative": FieldInfo("", "numbers are times the nominal value", "bool"),
    "low": FieldInfo("", "lower bound (truncation)", "any"),
    "high": FieldInfo("", "upper bound (truncation)", "any"),
    "mean": FieldInfo("", "mean of a normal distribution", "any"),
    "std": FieldInfo("", "standard deviation of a normal distribution", "positive"),
    "median": FieldInfo("", "median of a lognormal distribution", "any"),
    "sigma": FieldInfo("", "standard deviation of the log of a lognormal distribution",
                       "positive"),
}
_SECTIONS = ("plant", "drive", "link", "friction", "controller", "trajectory", "sensors")
_CALIBRATED = ("link.length", "link.tip_mass")


def run_seeds(master: int, index: int) -> tuple[np.random.Generator, int]:
    """Generator for the sampled values of run ``index`` and its noise seed (< 2^32).

    Both come from ``SeedSequence([master, index])`` (its two spawned children), so they depend on
    the master seed and the run index only.
    """
    values, noise = np.random.SeedSequence([int(master), int(index)]).spawn(2)
    return np.random.default_rng(values), int(noise.generate_state(1, np.uint32)[0])


def nest_overrides(flat: Mapping[str, Any]) -> dict[str, Any]:
    """``{"plant.F_C": 5.0}`` -> ``{"plant": {"F_C": 5.0}}`` (the layout of a TOML config)."""
    out: dict[str, Any] = {}
    for key, value in flat.items():
        *path, name = key.split(".")
        node = out
        for part in path:
            node = node.setdefault(part, {})
        node[name] = value
    return out


@dataclass(frozen=True)
class Distribution:
    """The distribution of one key, with every number already absolute (relative forms resolved).

    Attributes
    ----------
    key : str
        Configuration key, ``section.name`` (``controller.Gamma.F_C`` for sub-tables).
    kind : str
        One of :data:`DISTRIBUTIONS`.
    nominal : object
        The key's value in the base parameter set (calibrated value for the link geometry).
    low, high : float
        Support (uniform) or truncation bounds (normal, lognormal; +-inf when not truncated).
    loc, scale : float
        normal: mean and std; lognormal: log of the median and sigma.
    values : tuple
        choice: the values.
    weights : tuple of float
        choice: probabilities (normalised).
    unit : str
        Unit of the key.
    """

    key: str
    kind: str
    nominal: Any
    low: float = -math.inf
    high: float = math.inf
    loc: float = math.nan
    scale: float = math.nan
    values: tuple = ()
    weights: tuple[float, ...] = ()
    unit: str = ""

    def sample(self, rng: np.random.Generator) -> Any:
        """One value drawn with ``rng`` (exactly one ``rng.random()`` call per value)."""
        return self.quantile(rng.random())

    def quantile(self, u: float) -> Any:
        """The value at probability ``u`` in [0, 1) (the inverse of the distribution function)."""
        if self.kind == "uniform":
            return self.low + (self.high - self.low) * u
        if self.kind == "choice":
            edges = np.cumsum(self.weights)
            i = min(int(np.searchsorted(edges, u * edges[-1], side="right")), len(self.values) - 1)
            return self.values[i]
        lo, hi = self.low, self.high
        if self.kind == "lognormal":
            lo = math.log(lo) if lo > 0 else -math.inf
            hi = math.log(hi) if hi < math.inf else math.inf
        a = float(ndtr((lo - self.loc) / self.scale))
        b = float(ndtr((hi - self.loc) / self.scale))
        q = min(max(a + (b - a) * u, 1e-300), 1.0 - 1e-16)
        x = self.loc + self.scale * float(ndtri(q))
        x = min(max(x, lo), hi)  # inverse-CDF round-off at a truncation bound
        return math.exp(x) if self.kind == "lognormal" else x

    def describe(self) -> str:
        """Short readable form, e.g. ``uniform(4.65, 6.29) V``."""
        if self.kind == "choice":
            body = ", ".join(f"{v!r}: {w:.3g}" for v, w in zip(self.values, self.weights,
                                                                strict=True))
        elif self.kind == "uniform":
            body = f"{self.low:.4g}, {self.high:.4g}"
        else:
            centre = self.loc if self.kind == "normal" else math.exp(self.loc)
            body = f"{'mean' if self.kind == 'normal' else 'median'} {centre:.4g}, " \
                   f"{'std' if self.kind == 'normal' else 'sigma'} {self.scale:.4g}"
            if math.isfinite(self.low) or math.isfinite(self.high):
                body += f", truncated to [{self.low:.4g}, {self.high:.4g}]"
        return f"{self.kind}({body}) {self.unit}".rstrip()


@dataclass(frozen=True)
class UncertaintySpec:
    """A validated uncertainty spec (see the module docstring).

    Attributes
    ----------
    runs : int
        Number of runs.
    seed : int
        Master seed.
    noise : str
        ``"per-run"`` or ``"fixed"``.
    distributions : tuple of Distribution
        In the order of the file.
    calibrated : dict
        Calibrated nominal ``link.length`` / ``link.tip_mass`` to fill in when a run samples only
        one of them (empty when the base set fixes both or the spec varies neither).
    source : str
        Where the spec came from (file name), for messages.
    correlation : tuple
        ``(keys, cholesky)``: the keys drawn together and the lower Cholesky factor of their
        correlation matrix (``((), None)``: every key independent).
    """

    runs: int
    seed: int
    noise: str
    distributions: tuple[Distribution, ...]
    calibrated: dict[str, float]
    source: str = "uncertainty"
    correlation: tuple = ((), None)

    @property
    def keys(self) -> tuple[str, ...]:
        """The sampled keys, in the order of the file."""
        return tuple(d.key for d in self.distributions)

    def sample(self, index: int) -> dict[str, Any]:
        """Overrides of run ``index`` as a flat mapping ``{"plant.F_C": 5.2, ...}``.

        Includes ``sensors.noise_seed`` when ``noise == "per-run"`` and the calibrated partner
        of a sampled link length / tip mass.
        """
        rng, noise_seed = run_seeds(self.seed, index)
        u = {d.key: rng.random() for d in self.distributions}  # one draw per key, in file order
        keys, chol = self.correlation
        if keys:  # the Gaussian copula (module docstring)
            z = chol @ ndtri(np.clip([u[k] for k in keys], 1e-300, 1.0 - 1e-16))
            u |= dict(zip(keys, (float(v) for v in ndtr(z)), strict=True))
        out: dict[str, Any] = {d.key: d.quantile(u[d.key]) for d in self.distributions}
        for key, value in self.calibrated.items():
            out.setdefault(key, value)
        if self.noise == "per-run":
            out["sensors.noise_seed"] = noise_seed
        return out

    def runs_overrides(self, runs: int | None = None) -> list[dict[str, Any]]:
        """Overrides of runs 0 .. runs-1 (default ``self.runs``)."""
        return [self.sample(i) for i in range(self.runs if runs is None else runs)]

    def with_options(self, *, runs: int | None = None, seed: int | None = None) -> UncertaintySpec:
        """Copy with another run count and/or master seed (validated)."""
        n = self.runs if runs is None else check(f"{self.source}: runs", SPEC_KEYS["runs"], runs)
        s = self.seed if seed is None else check(f"{self.source}: seed", SPEC_KEYS["seed"], seed)
        return UncertaintySpec(n, s, self.noise, self.distributions, self.calibrated, self.source,
                               self.correlation)

    def as_dict(self) -> dict[str, Any]:
        """JSON-friendly summary (runs, seed, noise, one readable line per key)."""
        return {"runs": self.runs, "seed": self.seed, "noise": self.noise,
                "distributions": {d.key: d.describe() for d in self.distributions}}


def _numbers(key: str, table: Mapping[str, Any], names: Sequence[str]) -> dict[str, float]:
    """The numbers of a distribution's table, each checked by its rule (:data:`SPEC_KEYS`)."""
    return {name: check(f"{key}.{name}", SPEC_KEYS[name], table[name])
            for name in names if name in table}


def _admissible(info: FieldInfo, value: float) -> bool:
    if info.min is not None and (value < info.min or (info.min_exclusive and value == info.min)):
        return False
    return info.max is None or value < info.max or (value == info.max and info.rule != "ratio")


def _range_text(info: FieldInfo) -> str:
    lo = "-inf" if info.min is None else f"{info.min:g}"
    hi = "inf" if info.max is None else f"{info.max:g}"
    return (f"{'(' if info.min_exclusive or info.min is None else '['}{lo}, {hi}"
            f"{')' if info.max is None or info.rule == 'ratio' else ']'}")


def _check_in_base(base: ParameterSet, key: str, value: Any, what: str,
                   nominals: Mapping[str, Any]) -> None:
    """The one validation path: the value applied to the base set and its plant built (type, rule,
    cross-field rules such as a gauge beyond the link's end; a sampled link length or tip mass
    with the calibrated value of the other)."""
    flat = {k: v for k, v in nominals.items() if key in _CALIBRATED and k != key}
    from .plant import build_plant

    try:
        build_plant(base.with_overrides(nest_overrides(flat | {key: value})))
    except (ParameterError, CalibrationError) as exc:
        raise ParameterError(f"{key}: {what} {value!r} is not admissible ({exc})") from None


def _distribution(base: ParameterSet, key: str, table: Mapping[str, Any],
                  nominals: Mapping[str, Any]) -> Distribution:
    info = key_info(base, key)
    if key == "sensors.noise_seed":
        raise ParameterError(f"{key}: is derived per run from the master seed (noise = "
                             "\"per-run\"); it cannot have a distribution")
    kind = check(f"{key}.distribution", SPEC_KEYS["distribution"], table.get("distribution"))
    allowed = set(DISTRIBUTIONS[kind]) | {"distribution", "relative"}
    extra = sorted(set(table) - allowed)
    if extra:
        raise ParameterError(f"{key}: {kind} takes {', '.join(DISTRIBUTIONS[kind])} (and relative), "
                             f"not {', '.join(extra)}")
    missing = [n for n in _REQUIRED[kind] if n not in table]
    if missing:
        raise ParameterError(f"{key}: {kind} needs {', '.join(missing)}")
    relative = check(f"{key}.relative", SPEC_KEYS["relative"], table.get("relative", False))
    nominal = nominals.get(key, key_value(base, key))
    numeric = info.rule in NUMERIC_RULES
    if kind != "choice" and not numeric:
        raise ParameterError(f"{key}: takes {_rule_kind(info)}, so only distribution = \"choice\"")
    if relative and not (numeric and isinstance(nominal, float) and math.isfinite(nominal)
                         and nominal != 0):
        raise ParameterError(f"{key}: relative needs a finite non-zero numeric nominal value, "
                             f"got {nominal!r}")
    factor = nominal if relative else 1.0
    if kind == "choice":
        return _choice(base, key, table, info, nominal, factor if relative else None, nominals)
    nums = _numbers(key, table, DISTRIBUTIONS[kind])
    low = nums.get("low", -math.inf) * factor
    high = nums.get("high", math.inf) * factor
    if factor < 0:
        low, high = high, low
    if kind == "uniform" and not low < high:
        raise ParameterError(f"{key}: uniform needs low < high, got {low:g} >= {high:g}")
    if kind != "uniform" and not low < high:
        raise ParameterError(f"{key}: truncation needs low < high, got {low:g} >= {high:g}")
    loc = scale = math.nan
    if kind == "normal":
        scale = nums["std"] * abs(factor)
        loc = nums.get("mean", 1.0 if relative else nominal) * factor
        if not (low < loc + 8 * scale and high > loc - 8 * scale):
            raise ParameterError(f"{key}: the truncation [{low:g}, {high:g}] leaves no "
                                 f"probability around the mean {loc:g}")
    if kind == "lognormal":
        median = nums.get("median", 1.0 if relative else nominal) * factor
        if not median > 0:
            raise ParameterError(f"{key}: median must be > 0, got {median:g}")
        if high <= 0:
            raise ParameterError(f"{key}: lognormal values are > 0; high = {high:g} leaves none")
        low = max(low, 0.0)
        loc, scale = math.log(median), nums["sigma"]
    # every value the distribution can produce must be admissible for the key
    lo_support = low if math.isfinite(low) else (0.0 if kind == "lognormal" else -math.inf)
    for bound, label in ((lo_support, "low"), (high, "high")):
        if bound == -math.inf:
            inside = info.min is None
        elif bound == math.inf:
            inside = info.max is None
        else:  # a lognormal's support starts just above 0
            inside = _admissible(info, bound) or (kind == "lognormal" and label == "low"
                                                  and bound == 0.0 and info.min == 0.0)
        if not inside:
            what = "without truncation " if not math.isfinite(bound) else ""
            raise ParameterError(f"{key}: {kind} {what}reaches {label} = {bound:g}, outside the "
                                 f"admissible range {_range_text(info)} of {key} "
                                 f"({info.doc})")
    for bound, label in ((low, "low"), (high, "high")):
        if math.isfinite(bound) and not (kind == "lognormal" and bound == 0.0):
            _check_in_base(base, key, bound, label, nominals)
    return Distribution(key=key, kind=kind, nominal=nominal, low=low, high=high, loc=loc,
                        scale=scale, unit=info.unit)


def _rule_kind(info: FieldInfo) -> str:
    return {"count": "integers", "seed": "integers", "choice": f"one of {', '.join(info.choices)}",
            "bool": "true/false"}.get(info.rule, info.rule)


def _choice(base: ParameterSet, key: str, table: Mapping[str, Any], info: FieldInfo,
            nominal: Any, factor: float | None, nominals: Mapping[str, Any]) -> Distribution:
    values = table["values"]
    if not isinstance(values, list) or not values:
        raise ParameterError(f"{key}: values must be a non-empty list")
    if factor is not None:
        if any(isinstance(v, bool) or not isinstance(v, int | float) for v in values):
            raise ParameterError(f"{key}: relative choice values must be numbers")
        values = [float(v) * factor for v in values]
    if info.rule in NUMERIC_RULES:
        values = [float(v) if isinstance(v, int) and not isinstance(v, bool) else v for v in values]
    for v in values:
        _check_in_base(base, key, v, "value", nominals)
    weights = table.get("weights", [1.0] * len(values))
    if not isinstance(weights, list) or len(weights) != len(values):
        raise ParameterError(f"{key}: weights must be a list as long as values ({len(values)})")
    if any(isinstance(w, bool) or not isinstance(w, int | float) or not math.isfinite(w) or w < 0
           for w in weights) or not sum(weights) > 0:
        raise ParameterError(f"{key}: weights must be finite numbers >= 0 with a positive sum, "
                             f"got {weights!r}")
    total = float(sum(weights))
    return Distribution(key=key, kind="choice", nominal=nominal, values=tuple(values),
                        weights=tuple(float(w) / total for w in weights), unit=info.unit)


def _distribution_tables(data: Mapping[str, Any], prefix: str = ""):
    for name, value in data.items():
        key = f"{prefix}{name}"
        if not prefix and name in _TOP_LEVEL:
            continue
        if not isinstance(value, Mapping):
            if not prefix:
                hint = did_you_mean(name, list(_TOP_LEVEL) + list(_SECTIONS))
                raise ParameterError(f"{key}: unknown key{hint}")
            raise ParameterError(f"{key}: expected a distribution table (distribution = ...), "
                                 f"got {value!r}")
        if "distribution" in value:
            yield key, value
        else:
            yield from _distribution_tables(value, f"{key}.")


def parse_uncertainty(data: Mapping[str, Any], base: ParameterSet, *,
                      source: str = "uncertainty") -> UncertaintySpec:
    """Validate a spec (already parsed TOML) against the base parameter set.

    Raises
    ------
    ParameterError
        Names the key and the rule: unknown key, unknown distribution, missing or extra
        distribution keys, non-positive std/sigma, low >= high, a value or bound outside the key's
        admissible range, a continuous distribution on a discrete key, bad weights, ...
    """
    runs, seed, noise = (check(f"{source}: {k}", SPEC_KEYS[k], data.get(k, default))
                         for k, default in (("runs", UNCERTAINTY_RUNS), ("seed", UNCERTAINTY_SEED),
                                            ("noise", "per-run")))
    from .plant import link_calibration

    link = base.link
    nominals: dict[str, Any] = {}
    if link.calibrate:
        cal = link_calibration(base)
        nominals = {"link.length": cal.length, "link.tip_mass": cal.tip_mass}
    dists = []
    try:
        for key, table in _distribution_tables(data):
            if key in RENAMED_KEYS:  # the old name of a key: warn once, sample the new one
                key_info(base, key)
                key = RENAMED_KEYS[key]
            dists.append(_distribution(base, key, table, nominals))
    except ParameterError as exc:
        raise ParameterError(f"{source}: {exc}") from None
    if not dists:
        raise ParameterError(f"{source}: no distribution given (a table with distribution = ...)")
    keys = [d.key for d in dists]
    calibrated = {}
    if link.calibrate and any(k in keys for k in _CALIBRATED):
        calibrated = {k: nominals[k] for k in _CALIBRATED if k not in keys}
    correlation = _correlation(data.get("correlation"), dists, source)
    return UncertaintySpec(runs, seed, noise, tuple(dists), calibrated, source, correlation)


def _correlation(table: Any, dists: Sequence[Distribution], source: str) -> tuple:
    """``(keys, cholesky)`` of a ``[correlation]`` table (``((), None)`` without one)."""
    if table is None:
        return (), None
    where = f"{source}: correlation"
    if not isinstance(table, Mapping) or set(table) != {"keys", "matrix"}:
        raise ParameterError(f"{where}: must be a table with keys = [...] and matrix = [[...]]")
    keys = table["keys"]
    kinds = {d.key: d.kind for d in dists}
    if (not isinstance(keys, list) or len(keys) < 2
            or not all(isinstance(k, str) for k in keys) or len(set(keys)) != len(keys)):
        raise ParameterError(f"{where}.keys: must name two or more different keys, got {keys!r}")
    for k in keys:
        if k not in kinds:
            raise ParameterError(f"{where}.keys: {k} has no distribution in the spec"
                                 f"{did_you_mean(k, kinds)}")
        if kinds[k] == "choice":
            raise ParameterError(f"{where}.keys: {k} is a choice; only continuous keys correlate")
    try:
        matrix = np.array(table["matrix"], dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(f"{where}.matrix: must be a square list of lists of numbers") from None
    n = len(keys)
    if matrix.shape != (n, n) or not np.all(np.isfinite(matrix)):
        raise ParameterError(f"{where}.matrix: must be {n} x {n} finite numbers (one row and "
                             f"column per key), got shape {matrix.shape}")
    if not np.allclose(matrix, matrix.T, atol=1e-12) or not np.allclose(np.diag(matrix), 1.0):
        raise ParameterError(f"{where}.matrix: must be symmetric with ones on its diagonal")
    try:
        chol = np.linalg.cholesky(matrix)
    except np.linalg.LinAlgError:
        raise ParameterError(f"{where}.matrix: must be positive definite (a correlation matrix "
                             "of keys that are not exactly dependent)") from None
    return tuple(keys), chol


def load_uncertainty(path: str | Path, base: ParameterSet) -> UncertaintySpec:
    """Read and validate an uncertainty spec file (see :func:`parse_uncertainty`)."""
    path = Path(path)
    return parse_uncertainty(read_toml(path, what="uncertainty"), base, source=str(path))
