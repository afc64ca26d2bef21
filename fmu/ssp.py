"""SSP export of the wired digital loop: plant and controller Co-Simulation FMUs in one file.

An SSP (System Structure and Parameterization, SSP 1.0) is a zip archive with

* ``SystemStructure.ssd`` -- the system: the components (``resources/plant.fmu``,
  ``resources/controller.fmu``), their connectors, the connections of
  :data:`flexdesign.fmu.cosim.PLANT_CONTROLLER` (measured signals -> controller, voltage -> plant), a default
  experiment, and a parameter binding;
* ``resources/parameters.ssv`` -- the parameter set: every tunable parameter of both FMUs, named
  ``<component>.<variable>`` as SSP names the variables of a system's elements, with units.

:func:`export_ssp` writes it (``flexdesign export-ssp``); :func:`read_ssp` reads one back and
:func:`simulate_ssp_file` runs it with the package's master (:func:`flexdesign.fmu.cosim.run_cs_master`).

FMPy's own runner, ``fmpy.ssp.simulation.simulate_ssp``, reads the SSD but not its parameter
bindings (the parameter set is passed as an argument), initialises every connector to 0 instead
of the FMUs' initial outputs, and steps all components with the outputs of the previous step
(Jacobi): it reproduces the in-process loop with one more sample of computation delay than the
controller's own.
"""

from __future__ import annotations

import io
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from flexdesign.defaults import DURATION_S, FMI_VERSION
from flexdesign.fmu.archive import read_member, safe_extract
from flexdesign.fmu.cosim import PLANT_CONTROLLER, Connection, CosimResult, run_cs_master
from flexdesign.fmu.errors import FmuInputError, FmuValidationError
from flexdesign.fmu.generate import si_base_units
from flexdesign.fmu.inputs import check_input
from flexdesign.progress import step

__all__ = ["SSD_MEMBER", "SSV_MEMBER", "SspSystem", "export_ssp", "read_ssp",
           "simulate_ssp_file"]

SSD_MEMBER = "SystemStructure.ssd"
SSV_MEMBER = "resources/parameters.ssv"
_NS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
       "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
       "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues"}
_SYSTEM_NAME = "digital_loop"


def _q(prefix: str, tag: str) -> str:
    return f"{{{_NS[prefix]}}}{tag}"


def _units(units: list[str], prefix: str) -> ET.Element:
    element = ET.Element(_q(prefix, "Units"))
    for unit in units:
        u = ET.SubElement(element, _q("ssc", "Unit"), {"name": unit})
        ET.SubElement(u, _q("ssc", "BaseUnit"),
                      {k: str(v) for k, v in (si_base_units(unit) or {}).items()})
    return element


def _ssd(components: Mapping[str, Any], connections: tuple[Connection, ...],
         stop_time: float) -> bytes:
    """The system description; ``components`` maps names to FMU models (tables)."""
    for prefix, uri in _NS.items():
        ET.register_namespace(prefix, uri)
    root = ET.Element(_q("ssd", "SystemStructureDescription"),
                      {"version": "1.0", "name": _SYSTEM_NAME})
    system = ET.SubElement(root, _q("ssd", "System"), {
        "name": _SYSTEM_NAME,
        "description": "flexible arm (plant) and its 1 kHz digital controller with sensors"})
    bindings = ET.SubElement(system, _q("ssd", "ParameterBindings"))
    ET.SubElement(bindings, _q("ssd", "ParameterBinding"), {"source": SSV_MEMBER})
    elements = ET.SubElement(system, _q("ssd", "Elements"))
    units: list[str] = []
    for name, model in components.items():
        comp = ET.SubElement(elements, _q("ssd", "Component"), {
            "name": name, "type": "application/x-fmu-sharedlibrary",
            "source": f"resources/{name}.fmu"})
        connectors = ET.SubElement(comp, _q("ssd", "Connectors"))
        used = {c.output for c in connections if c.source == name} | {
            c.input for c in connections if c.target == name}
        for kind, table in (("input", model.inputs), ("output", model.outputs)):
            for var in table:
                if var.name not in used:
                    continue
                conn = ET.SubElement(connectors, _q("ssd", "Connector"),
                                     {"name": var.name, "kind": kind})
                ET.SubElement(conn, _q("ssc", "Real"), {"unit": var.unit} if var.unit else {})
                if var.unit and var.unit not in units:
                    units.append(var.unit)
    links = ET.SubElement(system, _q("ssd", "Connections"))
    for c in connections:
        ET.SubElement(links, _q("ssd", "Connection"), {
            "startElement": c.source, "startConnector": c.output, "endElement": c.target,
            "endConnector": c.input})
    if units:
        root.append(_units(units, "ssd"))
    ET.SubElement(root, _q("ssd", "DefaultExperiment"),
                  {"startTime": "0.0", "stopTime": repr(float(stop_time))})
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True) + b"\n"


def _ssv(components: Mapping[str, Any]) -> bytes:
    for prefix, uri in _NS.items():
        ET.register_namespace(prefix, uri)
    root = ET.Element(_q("ssv", "ParameterSet"), {"version": "1.0", "name": "parameters"})
    parameters = ET.SubElement(root, _q("ssv", "Parameters"))
    units: list[str] = []
    for name, model in components.items():
        for var in model.parameters:
            p = ET.SubElement(parameters, _q("ssv", "Parameter"), {"name": f"{name}.{var.name}"})
            attrs = {"value": repr(float(var.value))}
            if var.unit:
                attrs["unit"] = var.unit
                if var.unit not in units:
                    units.append(var.unit)
            ET.SubElement(p, _q("ssv", "Real"), attrs)
    if units:
        root.append(_units(units, "ssv"))
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True) + b"\n"


def export_ssp(params: Any, out: Path, *, fmi_version: int = FMI_VERSION,
               stop_time: float = DURATION_S) -> Path:
    """Pack the plant and controller Co-Simulation FMUs, their wiring and the parameter set.

    Parameters
    ----------
    params
        Parameter set (:func:`flexdesign.params.load_params`): the FMUs' structure and the
        values of the SSV.
    out : Path
        Target ``.ssp`` file, written atomically after validation.
    fmi_version : {2, 3}
        FMI version of the two FMUs (default 2; FMPy's SSP runner takes FMI 1 and 2 only).
    stop_time : float
        Stop time of the default experiment [s].

    Raises
    ------
    FmuInputError
        A path not ending in ``.ssp``, a bad version or stop time
        (:data:`flexdesign.fmu.inputs.INPUTS`).
    FmuValidationError
        The SSD or SSV fails FMPy's SSP 1.0 schema validation (``.problems``).
    """
    from flexdesign.files import write_atomic
    from flexdesign.fmu.export import export_kind, kind_model

    out = Path(check_input("ssp_path", str(out), where="out"))
    check_input("stop_time", stop_time)
    members: dict[str, bytes] = {}
    models = {}
    with tempfile.TemporaryDirectory(prefix="flexdesign_ssp_") as tmp:
        for name in ("plant", "controller"):  # each export reports its own steps
            path = export_kind(name, params, Path(tmp) / f"{name}.fmu", fmi_version=fmi_version,
                               interface="cs", reference_duration=stop_time,
                               with_compatibility_files=False)
            members[f"resources/{name}.fmu"] = path.read_bytes()
            with step(f"building the {name}'s model again", "its tables for the SSD and SSV"):
                models[name] = kind_model(name, params)[0]
    with step(f"packing {out.name}", "system structure, connections, parameter set"):
        members[SSD_MEMBER] = _ssd(models, PLANT_CONTROLLER, stop_time)
        members[SSV_MEMBER] = _ssv(models)
        buffer = io.BytesIO()
        with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as archive:
            for name, data in members.items():
                archive.writestr(name, data)
    with (step("validating the SSD and SSV (FMPy, SSP 1.0 schema)"),
          tempfile.TemporaryDirectory(prefix="flexdesign_ssp_check_") as tmp):
        candidate = Path(tmp) / out.name
        candidate.write_bytes(buffer.getvalue())
        problems = _validate(candidate)
        if problems:
            raise FmuValidationError(f"{out.name}: {len(problems)} SSP validation problem(s)",
                                     problems=problems)
    return write_atomic(out, buffer.getvalue())


def _validate(path: Path) -> list[str]:
    """FMPy's SSD and SSV schema validation, as a list of problems."""
    from fmpy.ssp.ssd import read_ssd, read_ssv

    problems = []
    for reader, args in ((read_ssd, (str(path),)), (read_ssv, (str(path), SSV_MEMBER))):
        try:
            reader(*args, validate=True)
        except Exception as exc:  # FMPy raises plain Exception with the schema errors
            problems.append(str(exc))
    return problems


@dataclass(frozen=True)
class SspSystem:
    """What :func:`read_ssp` finds in an SSP.

    Attributes
    ----------
    components : dict of str to str
        Component name -> archive member of its FMU.
    connections : tuple of Connection
        The wiring.
    parameters : dict of str to dict of str to float
        Component name -> parameter values of the bound parameter set.
    stop_time : float
        Stop time of the default experiment (NaN when absent).
    """

    components: dict[str, str]
    connections: tuple[Connection, ...]
    parameters: dict[str, dict[str, float]]
    stop_time: float


def read_ssp(path: Path) -> SspSystem:
    """Read the components, connections and bound parameter values of a flat SSP."""
    root = ET.fromstring(read_member(Path(path), SSD_MEMBER))
    system = root.find("ssd:System", _NS)
    if system is None:
        raise FmuInputError(f"{path}: {SSD_MEMBER} has no System")
    components = {c.get("name"): c.get("source")
                  for c in system.findall("ssd:Elements/ssd:Component", _NS)}
    connections = tuple(Connection(c.get("startElement"), c.get("startConnector"),
                                   c.get("endElement"), c.get("endConnector"))
                        for c in system.findall("ssd:Connections/ssd:Connection", _NS))
    parameters: dict[str, dict[str, float]] = {name: {} for name in components}
    for binding in system.findall("ssd:ParameterBindings/ssd:ParameterBinding", _NS):
        ssv = ET.fromstring(read_member(Path(path), binding.get("source", "")))
        for p in ssv.findall("ssv:Parameters/ssv:Parameter", _NS):
            element, _, variable = p.get("name", "").partition(".")
            real = p.find("ssv:Real", _NS)
            if element not in parameters or real is None:
                raise FmuInputError(f"{path}: parameter {p.get('name')!r} names no component")
            parameters[element][variable] = float(real.get("value"))
    experiment = root.find("ssd:DefaultExperiment", _NS)
    stop = float(experiment.get("stopTime", "nan")) if experiment is not None else float("nan")
    return SspSystem(components, connections, parameters, stop)


def simulate_ssp_file(path: Path, *, duration: float, step: float = 1e-3,
                      order: str = "gauss-seidel") -> CosimResult:
    """Run an SSP with the package's master: the components it names, wired and parameterised as
    it says, the controller stepped first under Gauss-Seidel."""
    ssp = read_ssp(path)
    with tempfile.TemporaryDirectory(prefix="flexdesign_ssp_run_") as tmp:
        root = safe_extract(Path(path), Path(tmp))
        fmus = {name: root / source for name, source in ssp.components.items()}
        sequence = sorted(fmus, key=lambda n: n != "controller")
        return run_cs_master(fmus, ssp.connections, duration=duration, step=step, order=order,
                             sequence=sequence, start_values=ssp.parameters)
