"""The vocabulary of every input's keys: a key's unit, description and rule, and the checks.

Every table of keys -- the sections of a parameter set (:mod:`flexdesign.params`), a control
law's ``[controller]`` table (:class:`flexdesign.controllers.Parameter`), the symbols of a model
(:class:`flexdesign.system.Variable`), the batch engine's options
(:class:`flexdesign.batch.BatchOptions`), the check's criteria (:data:`CHECK_CRITERIA`), the
parameters of an uncertainty spec's distributions, a tuning spec's keys, the command line's
options (:mod:`flexdesign.options`) and the FMU package's arguments (``flexdesign.fmu.inputs``:
kind, FMI version, interface, timing, platforms, times, steps, tolerances, the files written)
-- states a key's admissible values by one of the
:data:`RULES` and checks a value with :func:`check` (or :func:`check_value`; text from the
command line: :func:`from_text`), so a broken rule reads the same wherever it is found::

    <where>: <rule sentence>, got <value>

``where`` is the key's path (``plant.EI``), the file and the key (``tune.toml: budget``) or the
command line's option (``--budget``); the rule sentence is :func:`rule_text`.  An unknown key, and
an unknown name given for a choice, is answered with the closest known one (:func:`did_you_mean`:
``got 'closed_loop' (did you mean 'closed-loop'?)``).  A rule that ties a key to another (a
duration that is a whole number of steps) reads the same (:func:`rule_error`).

This module sits below the laws and the parameter set (``docs/architecture.md``) and imports
nothing of flexdesign but its errors; the defaults live in :mod:`flexdesign.defaults`.
:mod:`flexdesign.params` re-exports :class:`FieldInfo`, :func:`check_value`, :func:`field_info`
and :data:`MAX_MODES`.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Iterable
from dataclasses import dataclass, fields
from pathlib import PurePath
from typing import Any

from .errors import ParameterError

__all__ = [
    "RULES",
    "NUMERIC_RULES",
    "INTEGER_RULES",
    "MAX_MODES",
    "CHECK_CRITERIA",
    "DURATION",
    "EXCITATION_MODE",
    "FieldInfo",
    "field_info",
    "rule_text",
    "check",
    "check_value",
    "from_text",
    "shown",
    "rule_error",
    "did_you_mean",
]

#: The rules of a key: "positive" (> 0), "nonnegative" (>= 0), "any" (finite), "ratio"
#: (0 <= v < 1), "fraction" (0 < v <= 1), "probability" (0 <= v <= 1), "positive_or_inf" (> 0,
#: inf allowed), "choice" (one of the key's choices), "bool", "count" (integer >= 1, or >=
#: ``FieldInfo.min_count``), "seed" (integer >= 0), "names" (a comma-separated list of names),
#: "path" (a file's path as text; empty: none; or one ending in ``FieldInfo.suffix``).
RULES: tuple[str, ...] = ("positive", "nonnegative", "any", "ratio", "fraction", "probability",
                          "positive_or_inf", "choice", "bool", "count", "seed", "names", "path")
#: The rules of a real number (the others: a string, a switch, an integer, a list of names).
NUMERIC_RULES: tuple[str, ...] = ("positive", "nonnegative", "any", "ratio", "fraction",
                                  "probability", "positive_or_inf")
#: The rules of an integer.
INTEGER_RULES: tuple[str, ...] = ("count", "seed")

_RULE_TEXT = {
    "positive": "must be > 0",
    "nonnegative": "must be >= 0",
    "any": "must be a finite number",
    "ratio": "must satisfy 0 <= value < 1",
    "fraction": "must satisfy 0 < value <= 1",
    "probability": "must satisfy 0 <= value <= 1",
    "positive_or_inf": "must be > 0 (inf allowed)",
    "bool": "must be true or false",
    "names": "must be a comma-separated list of names",
    "path": "must be a file's path (text; empty: none)",
}
_BOUNDS = {  # rule: (low, low admissible, high, high admissible)
    "positive": (0.0, False, math.inf, True),
    "positive_or_inf": (0.0, False, math.inf, True),
    "nonnegative": (0.0, True, math.inf, True),
    "ratio": (0.0, True, 1.0, False),
    "fraction": (0.0, False, 1.0, True),
    "probability": (0.0, True, 1.0, True),
    "any": (-math.inf, True, math.inf, True),
}

#: Largest number of assumed modes (``link.modes``) and of per-mode damping keys ``plant.zeta_i``.
MAX_MODES = 12


@dataclass(frozen=True)
class FieldInfo:
    """Unit, description and validation rule of one key.

    Attributes
    ----------
    unit, doc : str
        The key's unit and what it is.
    rule : str
        One of :data:`RULES`.
    choices : tuple of str or int
        The admissible values of a ``"choice"`` key: names, or integers (``fmi_version``); a
        value is admissible when it equals one and has its type.
    max_count : int, optional
        Largest admissible value of an integer key.
    optional : bool
        NaN (a preset's "not set") is accepted and means "derive it".
    min_count : int, optional
        Smallest admissible value of a ``"count"`` key (default 1).
    why : str
        The reason of the rule, in its sentence (``must be an integer >= 2 (why)``).
    off : float, optional
        A structural "none": the value at which the part of the model the key describes is left
        out (``drive.tau_e = 0``: no drive lag).  Any other admissible value puts the part in,
        and where it is in (a symbol of that model, a parameter of its FMU) the key's range
        excludes ``off`` (:meth:`switched_on`, :attr:`min_exclusive_when_on`).
    suffix : str
        The ending a ``"path"`` key's file name must have (``".fmu"``); empty: any path, or none.
    """

    unit: str
    doc: str
    rule: str
    choices: tuple[str | int, ...] = ()
    max_count: int | None = None
    optional: bool = False
    min_count: int | None = None
    why: str = ""
    off: float | None = None
    suffix: str = ""

    def switched_on(self, value: float) -> bool:
        """True when ``value`` puts in the part of the model the key describes (any value but
        :attr:`off`; always for a key without one)."""
        return self.off is None or value != self.off

    @property
    def min_exclusive_when_on(self) -> bool:
        """Whether the lower bound is excluded where the key's part is in the model: also when
        the bound is the structural :attr:`off` (a lag of time constant 0 divides by zero)."""
        return self.min_exclusive or (self.off is not None and self.off == self.min)

    @property
    def min(self) -> float | None:
        """Lower bound of a real number's admissible range (None when unbounded or not a real)."""
        low = _BOUNDS.get(self.rule, (-math.inf,))[0]
        return None if low == -math.inf else low

    @property
    def min_exclusive(self) -> bool:
        """True when the lower bound itself is not admissible."""
        return self.rule in _BOUNDS and not _BOUNDS[self.rule][1]

    @property
    def max(self) -> float | None:
        """Upper bound of a real number's admissible range (None when unbounded or not a real)."""
        high = _BOUNDS.get(self.rule, (0, 0, math.inf))[2]
        return None if high == math.inf else high

    def _low_count(self) -> int:
        return (1 if self.rule == "count" else 0) if self.min_count is None else self.min_count


#: The criteria of the stability check (:func:`flexdesign.analysis.check.check_stability`), read
#: by the check, a tuning spec's ``[constraints]`` and the command line; their defaults are in
#: :mod:`flexdesign.defaults`.
CHECK_CRITERIA: dict[str, FieldInfo] = {
    "min_phase_margin_deg": FieldInfo("deg", "required phase margin", "nonnegative"),
    "min_gain_margin_db": FieldInfo("dB", "required |gain margin|", "nonnegative"),
    "delay_samples": FieldInfo("samples", "computation delay of the sampled loop", "seed"),
    "max_modes": FieldInfo("", "cap of the convergence in the number of assumed modes", "count",
                           max_count=MAX_MODES),
}


#: The simulated time of a run (:func:`flexdesign.simulate.simulate`, the batch engine, a tuning
#: spec, the command line's ``--duration``); its default is :data:`flexdesign.defaults.DURATION_S`.
DURATION = FieldInfo("s", "simulated time of a run", "positive")


#: The modes of an identification experiment (:func:`flexdesign.analysis.excite.design_excitation`,
#: ``flexdesign excite --mode``); the default is :data:`flexdesign.defaults.EXCITE_MODE`.
EXCITATION_MODE = FieldInfo("", "the experiment's mode: a voltage to apply open loop, or a "
                            "reference for the configured law", "choice",
                            choices=("open-loop", "closed-loop"))


def field_info(cls: type, name: str) -> FieldInfo:
    """Return the :class:`FieldInfo` of field ``name`` of parameter dataclass ``cls``."""
    for f in fields(cls):
        if f.name == name:
            return f.metadata["info"]
    raise KeyError(name)


def rule_text(info: FieldInfo) -> str:
    """The sentence of ``info``'s rule, e.g. ``must be > 0``, ``must be an integer >= 1 and <= 12``,
    ``must be one of nominal, own`` (and the rule's reason in parentheses, when it has one)."""
    return _sentence(info) + (f" ({info.why})" if info.why else "")


def _sentence(info: FieldInfo) -> str:
    if info.rule == "choice":
        return f"must be one of {', '.join(map(str, info.choices))}"
    if info.rule == "path" and info.suffix:
        return f"must end in {info.suffix}"
    if info.rule in INTEGER_RULES:
        high = "" if info.max_count is None else f" and <= {info.max_count}"
        return f"must be an integer >= {info._low_count()}{high}"
    if info.rule not in _RULE_TEXT:
        raise ValueError(f"rule {info.rule!r} is not one of {', '.join(RULES)}")
    return _RULE_TEXT[info.rule]


def shown(value: Any) -> str:
    """A value as a message shows it: a real number in ``%g`` form, anything else as its repr."""
    return f"{value:g}" if isinstance(value, float) else repr(value)


def _broken(info: FieldInfo, value: Any) -> str | None:
    """The sentence ``value`` breaks (None: it is admissible)."""
    rule = info.rule
    if rule == "choice":
        ok = any(type(value) is type(c) and value == c for c in info.choices)
        return None if ok else rule_text(info)
    if rule == "bool":
        return None if isinstance(value, bool) else rule_text(info)
    if rule == "names":
        ok = isinstance(value, str) and all(n.strip() for n in value.split(","))
        return None if ok else rule_text(info)
    if rule == "path":
        ok = isinstance(value, str) and (not info.suffix or PurePath(value).suffix == info.suffix)
        return None if ok else rule_text(info)
    if rule in INTEGER_RULES:
        ok = (not isinstance(value, bool) and isinstance(value, int) and value >= info._low_count()
              and (info.max_count is None or value <= info.max_count))
        return None if ok else rule_text(info)
    if isinstance(value, bool) or not isinstance(value, int | float):
        return "must be a number"
    if math.isnan(value):
        return None if info.optional else "must not be NaN"
    if math.isinf(value) and rule != "positive_or_inf":
        return rule_text(info) if rule == "any" else "must be finite"
    low, low_in, high, high_in = _BOUNDS[rule]
    ok = (value >= low if low_in else value > low) and (value <= high if high_in else value < high)
    return None if ok else rule_text(info)


def check(where: str, info: FieldInfo, value: Any, *,
          error: type[ParameterError] = ParameterError) -> Any:
    """Validate and normalise one value (a real number: a float; names: a list of str).

    Parameters
    ----------
    where : str
        What the message names: the key's path, ``file: key`` or ``--option``.
    info : FieldInfo
        The key's rule.
    value : object
        The value read.
    error : type
        The :class:`~flexdesign.errors.ParameterError` (subclass) raised.

    Raises
    ------
    ParameterError
        ``<where>: <rule sentence>, got <value>`` (an unknown choice: and the closest one,
        :func:`did_you_mean`).
    """
    sentence = _broken(info, value)
    if sentence is not None:
        got = repr(value) if info.rule == "choice" else shown(value)  # a choice: 2.0 is not 2
        raise rule_error(where, f"{sentence}, got {got}{_closest(info, value)}", error=error)
    if info.rule in NUMERIC_RULES:
        return float(value)
    if info.rule == "names":
        return [n.strip() for n in value.split(",")]
    return value


def rule_error(where: str, sentence: str, value: Any = None, *,
               error: type[ParameterError] = ParameterError) -> ParameterError:
    """The error of a rule broken at ``where``: ``<where>: <sentence>, got <value>`` (``value``
    None: ``sentence`` says it).  For a rule that ties a key to another (``duration: must be a
    multiple of step 0.001, got 0.0015``); a key's own rule is :func:`check`'s."""
    return error(f"{where}: {sentence}" + ("" if value is None else f", got {shown(value)}"))


def _closest(info: FieldInfo, value: Any) -> str:
    """The did-you-mean hint of a text given for a choice of names (``""`` for any other)."""
    if info.rule != "choice" or not isinstance(value, str):
        return ""
    return did_you_mean(value, [c for c in info.choices if isinstance(c, str)])


def check_value(section: str, name: str, info: FieldInfo, value: Any, *,
                error: type[ParameterError] = ParameterError) -> Any:
    """:func:`~flexdesign.schema.check` of key ``name`` of table ``section`` (the message names
    ``section.name``)."""
    return check(f"{section}.{name}", info, value, error=error)


def from_text(info: FieldInfo, text: str) -> Any:
    """The value of ``text`` (a command-line argument) under ``info``'s rule.

    Raises
    ------
    ParameterError
        ``<rule sentence>, got <text>`` (the caller names the option).
    """
    try:
        value: Any = (int(text) if info.rule in INTEGER_RULES
                      else float(text) if info.rule in NUMERIC_RULES else text)
    except ValueError:
        raise ParameterError(f"{rule_text(info)}, got {text}") from None
    if info.rule == "choice":  # an integer choice (``--fmi-version 3``) by its text
        value = next((c for c in info.choices if str(c) == text), text)
    sentence = _broken(info, value)
    if sentence is not None:
        raise ParameterError(f"{sentence}, got {text}{_closest(info, value)}")
    return check("", info, value)


def did_you_mean(key: str, options: Iterable[str], *, section: bool = False) -> str:
    """``" (did you mean 'closest'?)"`` for the known key closest to ``key`` (a TOML section:
    ``" (did you mean [closest]?)"``), ``""`` when none is close: the end of an "unknown key"
    message."""
    close = difflib.get_close_matches(key, list(options), n=1)
    if not close:
        return ""
    return f" (did you mean [{close[0]}]?)" if section else f" (did you mean {close[0]!r}?)"
