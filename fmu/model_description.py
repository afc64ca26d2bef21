"""Repair of the ``modelDescription.xml`` written by ``casadi.DaeBuilder.export_fmu``.

CasADi 3.8.2 writes a model description that FMPy's validator rejects (see ``DESIGN.md``).  The
repair is driven entirely by the :class:`~flexdesign.system.SymbolicSystem` tables and by the
description CasADi wrote; nothing is written per variable by hand:

* helper variables CasADi adds for binding equations (``__assign__der(x)__``, ...) are never
  computed by the wrapper and are not legal names under the declared *structured* naming
  convention; they are removed (their value references simply stay unused);
* ``min``/``max`` come from the tables (an exclusive minimum is written as the next larger
  double, the smallest value the binary accepts);
* every unit in use is declared in ``UnitDefinitions`` (with SI base-unit exponents when the unit
  string is a product of known SI units);
* start values are rewritten in round-trip precision (CasADi prints 6 significant digits while
  the binary holds the exact values), states get ``initial="exact"``;
* the derivative variables get a description and the state's unit per second, the independent
  variable a unit and description;
* ``ModelStructure/InitialUnknown`` is rebuilt as the set FMI 3.0 prescribes (outputs, state
  derivatives and any variable with ``initial`` = ``calculated``/``approx``), without a
  ``dependencies`` list, which FMI reads as "may depend on every known" -- always correct;
* ``LogCategories`` (the categories the guard logs under) and ``DefaultExperiment`` are added.
"""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

from flexdesign.system import SymbolicSystem
from fmu.errors import FmuExportError

__all__ = [
    "DeclaredVariable",
    "LOG_CATEGORIES",
    "declared_variables",
    "derivative_unit",
    "repair_model_description",
    "si_base_units",
]

#: Log categories used by the generated guard (``fmu.guard``).
LOG_CATEGORIES: Mapping[str, str] = {
    "logStatusError": "Rejected FMI calls: out-of-range or non-finite values, failed evaluations",
    "logStatusWarning": "Warnings",
}

# SI base-unit exponents (kg, m, s, A, K, mol, cd, rad) of the unit symbols understood.
_BASE_ORDER = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
_KNOWN_UNITS: Mapping[str, tuple[int, ...]] = {
    "kg": (1, 0, 0, 0, 0, 0, 0, 0),
    "m": (0, 1, 0, 0, 0, 0, 0, 0),
    "s": (0, 0, 1, 0, 0, 0, 0, 0),
    "A": (0, 0, 0, 1, 0, 0, 0, 0),
    "K": (0, 0, 0, 0, 1, 0, 0, 0),
    "mol": (0, 0, 0, 0, 0, 1, 0, 0),
    "cd": (0, 0, 0, 0, 0, 0, 1, 0),
    "rad": (0, 0, 0, 0, 0, 0, 0, 1),
    "N": (1, 1, -2, 0, 0, 0, 0, 0),
    "J": (1, 2, -2, 0, 0, 0, 0, 0),
    "W": (1, 2, -3, 0, 0, 0, 0, 0),
    "V": (1, 2, -3, -1, 0, 0, 0, 0),
    "Ohm": (1, 2, -3, -2, 0, 0, 0, 0),
    "C": (0, 0, 1, 1, 0, 0, 0, 0),
    "Hz": (0, 0, -1, 0, 0, 0, 0, 0),
    "Pa": (1, -1, -2, 0, 0, 0, 0, 0),
    "1": (0, 0, 0, 0, 0, 0, 0, 0),
}
_FACTOR_TOKEN = re.compile(r"^([A-Za-z]+|1)(-?\d+)?$")


def si_base_units(unit: str) -> dict[str, int] | None:
    """Decompose a unit string such as ``"V.s2/rad"`` into SI base-unit exponents.

    The grammar is the one used in the parameter tables: factors separated by ``.``, an optional
    single ``/`` after which every factor is in the denominator (optionally in parentheses,
    ``1/(m.s)``), and an integer exponent glued to each symbol (``s2``, ``m-1``).

    Parameters
    ----------
    unit : str
        Unit string.

    Returns
    -------
    dict or None
        Non-zero exponents keyed by FMI ``BaseUnit`` attribute name, or ``None`` when a symbol is
        not known (the unit is then declared without ``BaseUnit``).
    """
    parts = unit.split("/")
    if len(parts) > 2 or not unit:
        return None
    if len(parts) == 2 and parts[1].startswith("(") and parts[1].endswith(")"):
        parts[1] = parts[1][1:-1]
    total = [0] * len(_BASE_ORDER)
    for sign, part in zip((1, -1), parts, strict=False):
        for token in part.split("."):
            match = _FACTOR_TOKEN.match(token.strip())
            if not match or match.group(1) not in _KNOWN_UNITS:
                return None
            power = int(match.group(2) or 1) * sign
            for i, e in enumerate(_KNOWN_UNITS[match.group(1)]):
                total[i] += e * power
    return {name: e for name, e in zip(_BASE_ORDER, total, strict=True) if e != 0}


def derivative_unit(unit: str) -> str:
    """Unit of the time derivative of a quantity with unit ``unit`` (``"rad/s"`` -> ``"rad/s2"``).

    Parameters
    ----------
    unit : str
        Unit in the grammar of :func:`si_base_units` (``""`` for dimensionless).

    Returns
    -------
    str
        The unit divided by seconds.
    """
    if not unit:
        return "1/s"
    if "/" not in unit:
        return f"{unit}/s"
    num, den = unit.split("/", 1)
    wrapped = den.startswith("(") and den.endswith(")")
    tokens = (den[1:-1] if wrapped else den).split(".")
    for i, token in enumerate(tokens):
        match = _FACTOR_TOKEN.match(token)
        if match and match.group(1) == "s":
            tokens[i] = f"s{int(match.group(2) or 1) + 1}"
            break
    else:
        tokens.append("s")
    joined = ".".join(tokens)
    return f"{num}/({joined})" if len(tokens) > 1 else f"{num}/{joined}"


@dataclass(frozen=True)
class DeclaredVariable:
    """A variable of a model description: name, value reference, causality."""

    name: str
    value_reference: int
    causality: str


def declared_variables(xml: bytes) -> list[DeclaredVariable]:
    """List the ``Float64`` variables of a model description in value-reference order.

    Raises
    ------
    FmuExportError
        If a variable is not ``Float64`` or value references are not ``0..n-1``.
    """
    root = ET.fromstring(xml)
    variables = root.find("ModelVariables")
    if variables is None:
        raise FmuExportError("modelDescription.xml has no ModelVariables")
    out = []
    for element in variables:
        if element.tag != "Float64":
            raise FmuExportError(f"unsupported variable type {element.tag} ({element.get('name')})")
        out.append(DeclaredVariable(element.get("name", ""), int(element.get("valueReference")),
                                    element.get("causality", "local")))
    out.sort(key=lambda v: v.value_reference)
    if [v.value_reference for v in out] != list(range(len(out))):
        raise FmuExportError("value references of the exported model are not 0..n-1")
    return out


def _insert_in_order(root: ET.Element, element: ET.Element) -> None:
    """Insert a top-level element at the place the FMI 3.0 schema orders it."""
    order = ["ModelExchange", "CoSimulation", "ScheduledExecution", "UnitDefinitions",
             "TypeDefinitions", "LogCategories", "DefaultExperiment", "VendorAnnotations",
             "ModelVariables", "ModelStructure"]
    rank = order.index(element.tag)
    for i, child in enumerate(list(root)):
        if child.tag in order and order.index(child.tag) > rank:
            root.insert(i, element)
            return
    root.append(element)


def _fmt(value: float) -> str:
    return repr(float(value))


def repair_model_description(xml: bytes, *, system: SymbolicSystem, time_name: str,
                             generation_tool: str,
                             stop_time: float | None = None) -> bytes:
    """Return a repaired model description (see the module docstring for what is repaired).

    Parameters
    ----------
    xml : bytes
        ``modelDescription.xml`` as written by CasADi.
    system : SymbolicSystem
        The exported system; its tables are the source of every name, unit and range.
    time_name : str
        Name of the independent variable.
    generation_tool : str
        Value of the ``generationTool`` attribute.
    stop_time : float, optional
        ``DefaultExperiment/stopTime``; omitted when None.

    Returns
    -------
    bytes
        UTF-8 encoded XML.

    Raises
    ------
    FmuExportError
        If the description does not contain exactly the variables of ``system``.
    """
    root = ET.fromstring(xml)
    variables = root.find("ModelVariables")
    structure = root.find("ModelStructure")
    if variables is None or structure is None:
        raise FmuExportError("modelDescription.xml lacks ModelVariables or ModelStructure")

    states = {v.name: v for v in system.states}
    table = {v.name: v for v in (*system.states, *system.inputs, *system.parameters,
                                 *system.outputs)}
    derivative_of = {f"der({name})": name for name in states}
    wanted = {time_name, *table, *derivative_of}

    by_vr: dict[int, ET.Element] = {}
    for element in list(variables):
        name = element.get("name", "")
        if name not in wanted:
            variables.remove(element)
            continue
        by_vr[int(element.get("valueReference"))] = element
    present = {e.get("name") for e in by_vr.values()}
    missing = sorted(wanted - present)
    if missing:
        raise FmuExportError(f"exported model description lacks variables {missing}")

    units: list[str] = []
    for element in by_vr.values():
        name = element.get("name")
        if name == time_name:
            element.set("unit", "s")
            element.set("description", "Simulation time")
        elif name in derivative_of:
            element.set("description", f"Time derivative of {derivative_of[name]}")
            element.set("unit", derivative_unit(states[derivative_of[name]].unit))
        else:
            var = table[name]
            if var.unit:
                element.set("unit", var.unit)
            if var.description:
                element.set("description", var.description)
            if name in states:
                element.set("initial", "exact")
            if name in states or element.get("causality") in ("parameter", "input"):
                # CasADi prints start values with 6 significant digits; the binary holds them
                # exactly.  Write them back in round-trip precision.
                element.set("start", _fmt(var.value))
            if element.get("causality") in ("parameter", "input"):
                if var.min is not None:
                    # FMI's min is inclusive; an exclusive minimum becomes the next double up,
                    # which is exactly the smallest value the guard in the binary accepts.
                    low = math.nextafter(var.min, math.inf) if var.min_exclusive else var.min
                    element.set("min", _fmt(low))
                if var.max is not None:
                    element.set("max", _fmt(var.max))
        unit = element.get("unit")
        if unit and unit not in units:
            units.append(unit)

    # UnitDefinitions
    old = root.find("UnitDefinitions")
    if old is not None:
        root.remove(old)
    unit_defs = ET.Element("UnitDefinitions")
    for unit in units:
        u = ET.SubElement(unit_defs, "Unit", {"name": unit})
        base = si_base_units(unit)
        if base is not None:
            ET.SubElement(u, "BaseUnit", {k: str(v) for k, v in base.items()})
    if units:
        _insert_in_order(root, unit_defs)

    # LogCategories and DefaultExperiment
    for tag in ("LogCategories", "DefaultExperiment"):
        old = root.find(tag)
        if old is not None:
            root.remove(old)
    categories = ET.Element("LogCategories")
    for name, text in LOG_CATEGORIES.items():
        ET.SubElement(categories, "Category", {"name": name, "description": text})
    _insert_in_order(root, categories)
    experiment = {"startTime": "0.0"}
    if stop_time is not None:
        experiment["stopTime"] = _fmt(stop_time)
    _insert_in_order(root, ET.Element("DefaultExperiment", experiment))

    # ModelStructure: keep Outputs and derivatives, rebuild InitialUnknowns.
    for element in list(structure):
        if element.tag == "InitialUnknown":
            structure.remove(element)
        elif int(element.get("valueReference")) not in by_vr:
            raise FmuExportError(f"ModelStructure refers to a removed variable ({element.tag})")
    for vr in _initial_unknowns(by_vr, derivative_of):
        ET.SubElement(structure, "InitialUnknown", {"valueReference": str(vr)})

    root.set("description", system.description)
    root.set("generationTool", generation_tool)
    ET.indent(root, space="    ")
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True) + b"\n"


def _initial_unknowns(by_vr: Mapping[int, ET.Element],
                      derivative_of: Mapping[str, str]) -> Iterable[int]:
    """Value references FMI 3.0 requires in ``ModelStructure/InitialUnknown`` (sorted)."""
    out = []
    for vr, element in sorted(by_vr.items()):
        causality = element.get("causality", "local")
        initial = element.get("initial")
        if causality == "output" or element.get("name") in derivative_of:
            out.append(vr)
        elif causality in ("local", "calculatedParameter") and initial in ("approx", "calculated"):
            out.append(vr)
    return out
