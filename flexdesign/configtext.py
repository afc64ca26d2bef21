"""Configurations as text: the keys in which one parameter set differs from its preset, and a
nested mapping written as TOML, for every command that writes a config another command reads
(``tune``'s ``tuned.toml``, ``identify``'s ``identified.toml``)."""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from .params import ParameterSet, load_preset
from .uncertainty import nest_overrides

__all__ = ["config_overrides", "relative_law", "portable_overrides", "toml_value", "toml_text",
           "config_text"]


def config_overrides(changed: ParameterSet) -> dict[str, Any]:
    """Keys (flat) where ``changed`` differs from the preset it is based on, so that a file of
    them alone gives ``changed`` (``controller.law`` first when the law is not the preset's; its
    keys then differ from that law's defaults)."""
    preset_set = load_preset(changed.name)
    law = changed.controller.law
    other_law = law != preset_set.controller.law
    if other_law:
        preset_set = preset_set.with_overrides({"controller": {"law": law}})
    preset = preset_set.as_dict()

    def diff(a: Mapping[str, Any], b: Mapping[str, Any], prefix: str) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for k, v in b.items():
            key = f"{prefix}{k}"
            if isinstance(v, Mapping):
                out |= diff(a[k], v, f"{key}.")
            elif not (v == a[k] or (isinstance(v, float) and isinstance(a[k], float)
                                    and math.isnan(v) and math.isnan(a[k]))):
                out[key] = v
        return out

    return ({"controller.law": law} if other_law else {}) | diff(preset, changed.as_dict(), "")


def relative_law(law: str, folder: str | Path) -> str:
    """A law spec as a config in ``folder`` names it: a law file's absolute path
    (``"/abs/law.py:Class"``, as :func:`flexdesign.controllers.resolve_spec` normalises it) made
    relative to ``folder`` (the loader reads it relative to the config's folder, so the config runs
    from any working directory); a built-in law or a module path unchanged."""
    target, sep, cls = law.rpartition(":")
    if not sep or not target.endswith(".py") or not os.path.isabs(target):
        return law
    rel = os.path.relpath(target, os.path.abspath(folder))
    return f"{Path(rel).as_posix()}:{cls}"


def portable_overrides(flat: Mapping[str, Any], folder: str | Path) -> dict[str, Any]:
    """``flat`` (:func:`config_overrides`) for a config written in ``folder``: its law file, if
    any, relative to that folder (:func:`relative_law`)."""
    out = dict(flat)
    if isinstance(out.get("controller.law"), str):
        out["controller.law"] = relative_law(out["controller.law"], folder)
    return out


def toml_value(value: Any) -> str:
    """One value in TOML (nan and +-inf as TOML writes them)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        return ("inf" if value > 0 else "-inf") if math.isinf(value) else repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    raise TypeError(f"no TOML form for {value!r}")


def toml_text(table: Mapping[str, Any], notes: Mapping[str, str] | None = None,
              prefix: str = "") -> str:
    """A nested mapping as TOML: scalars of a table under its header, sub-tables after them;
    ``notes`` by dotted key become end-of-line comments."""
    notes = notes or {}
    lines = []
    scalars = [(k, v) for k, v in table.items() if not isinstance(v, Mapping)]
    if prefix and (scalars or not table):  # an empty table is written too (a default variable)
        lines.append(f"[{prefix}]")
    if scalars:
        for k, v in scalars:
            note = notes.get(f"{prefix}.{k}" if prefix else k)
            lines.append(f"{k} = {toml_value(v)}" + (f"  # {note}" if note else ""))
        lines.append("")
    for k, v in table.items():
        if isinstance(v, Mapping):
            lines.append(toml_text(v, notes, f"{prefix}.{k}" if prefix else k))
    return "\n".join(lines)


def config_text(flat: Mapping[str, Any], *, head: str = "",
                notes: Mapping[str, str] | None = None) -> str:
    """A config file of flat keys (``{"plant.F_C": 5.0}``) with a comment head."""
    lines = [f"# {line}" if line else "#" for line in head.splitlines()]
    return "\n".join(lines + [""]) + toml_text(nest_overrides(flat), notes).rstrip() + "\n"
