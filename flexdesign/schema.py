"""The vocabulary of parameter tables: a key's unit, description and rule, and the checks.

Every table of keys -- the sections of a parameter set (:mod:`flexdesign.params`), a control
law's ``[controller]`` table (:class:`flexdesign.controllers.Parameter`), the symbols of a model
(:class:`flexdesign.system.Variable`) -- states a key's admissible values by one of the
:data:`RULES` and checks a value with :func:`check_value`, so a broken rule reads the same
wherever it is found.  An unknown key is answered with the closest known one
(:func:`did_you_mean`).

This module sits below the laws and the parameter set (``docs/architecture.md``): the laws
validate their tables with it, and the parameter set validates the ``[controller]`` section
against the law's table.  :mod:`flexdesign.params` re-exports :class:`FieldInfo`,
:func:`check_value`, :func:`field_info` and :data:`MAX_MODES`.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Iterable
from dataclasses import dataclass, fields
from typing import Any

from .errors import ParameterError

__all__ = [
    "RULES",
    "NUMERIC_RULES",
    "MAX_MODES",
    "FieldInfo",
    "field_info",
    "check_value",
    "did_you_mean",
]

#: The rules of a key, with what a broken one says: "positive" (> 0), "nonnegative" (>= 0),
#: "any" (finite), "ratio" (0 <= v < 1), "positive_or_inf" (> 0, inf allowed), "choice" (one
#: of the key's choices), "bool", "count" (integer >= 1), "seed" (integer >= 0).
RULES: tuple[str, ...] = ("positive", "nonnegative", "any", "ratio", "positive_or_inf", "choice",
                          "bool", "count", "seed")
#: The rules of a real number (the others: a string, a switch, an integer).
NUMERIC_RULES: tuple[str, ...] = ("positive", "nonnegative", "any", "ratio", "positive_or_inf")

_RULE_TEXT = {
    "positive": "must be > 0",
    "nonnegative": "must be >= 0",
    "any": "must be a finite number",
    "ratio": "must satisfy 0 <= value < 1",
    "positive_or_inf": "must be > 0 (inf allowed)",
    "count": "must be an integer >= 1",
    "seed": "must be an integer >= 0",
    "bool": "must be true or false",
}

#: Largest number of assumed modes (``link.modes``) and of per-mode damping keys ``plant.zeta_i``.
MAX_MODES = 12


@dataclass(frozen=True)
class FieldInfo:
    """Unit, description and validation rule of one parameter."""

    unit: str
    doc: str
    rule: str
    choices: tuple[str, ...] = ()
    max_count: int | None = None
    optional: bool = False  # NaN (the preset's "not set") is accepted and means "derive it"

    @property
    def min(self) -> float | None:
        """Lower bound of the admissible range (None when unbounded)."""
        return 0.0 if self.rule in ("positive", "nonnegative", "ratio", "positive_or_inf") else None

    @property
    def min_exclusive(self) -> bool:
        """True when the lower bound itself is not admissible."""
        return self.rule in ("positive", "positive_or_inf")

    @property
    def max(self) -> float | None:
        """Upper bound of the admissible range (None when unbounded)."""
        return 1.0 if self.rule == "ratio" else None


def field_info(cls: type, name: str) -> FieldInfo:
    """Return the :class:`FieldInfo` of field ``name`` of parameter dataclass ``cls``."""
    for f in fields(cls):
        if f.name == name:
            return f.metadata["info"]
    raise KeyError(name)


def check_value(section: str, name: str, info: FieldInfo, value: Any) -> Any:
    """Validate and normalise one value; raise ParameterError naming ``section.name``."""
    key = f"{section}.{name}"
    rule = info.rule
    if rule == "choice":
        if not isinstance(value, str):
            raise ParameterError(f"{key}: expected a string, got {type(value).__name__}")
        if value not in info.choices:
            raise ParameterError(f"{key}: {value!r} is not one of {', '.join(info.choices)}")
        return value
    if rule == "bool":
        if not isinstance(value, bool):
            raise ParameterError(f"{key}: {_RULE_TEXT[rule]}, got {value!r}")
        return value
    if rule in ("count", "seed"):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ParameterError(f"{key}: {_RULE_TEXT[rule]}, got {value!r}")
        if value < (1 if rule == "count" else 0):
            raise ParameterError(f"{key}: {_RULE_TEXT[rule]}, got {value}")
        if info.max_count is not None and value > info.max_count:
            raise ParameterError(f"{key}: must be <= {info.max_count}, got {value}")
        return value
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ParameterError(f"{key}: expected a number, got {type(value).__name__} {value!r}")
    value = float(value)
    if math.isnan(value):
        if info.optional:
            return value
        raise ParameterError(f"{key}: must not be NaN")
    if math.isinf(value) and rule != "positive_or_inf":
        raise ParameterError(f"{key}: must be finite, got {value}")
    ok = {
        "positive": value > 0,
        "positive_or_inf": value > 0,
        "nonnegative": value >= 0,
        "ratio": 0 <= value < 1,
        "any": True,
    }[rule]
    if not ok:
        raise ParameterError(f"{key}: {_RULE_TEXT[rule]}, got {value:g}")
    return value


def did_you_mean(key: str, options: Iterable[str], *, section: bool = False) -> str:
    """``" (did you mean 'closest'?)"`` for the known key closest to ``key`` (a TOML section:
    ``" (did you mean [closest]?)"``), ``""`` when none is close: the end of an "unknown key"
    message."""
    close = difflib.get_close_matches(key, list(options), n=1)
    if not close:
        return ""
    return f" (did you mean [{close[0]}]?)" if section else f" (did you mean {close[0]!r}?)"
