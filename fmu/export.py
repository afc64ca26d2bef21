"""FMI 3.0 Model Exchange export of any :class:`~flexdesign.system.SymbolicSystem`.

The pipeline uses CasADi's own FMU support and adds only what CasADi 3.8.2 lacks:

1. build a ``casadi.DaeBuilder`` with one scalar variable per entry of the system's tables (an
   explicit independent variable ``time``; tunable parameters; inputs; states with exact start
   values; outputs) and bind the derivatives and outputs to a call of the system's own
   ``casadi.Function`` -- the model equations are not re-typed;
2. ``DaeBuilder.export_fmu`` writes the C sources, ``buildDescription.xml`` and
   ``modelDescription.xml``;
3. :mod:`fmu.guard` generates ``<model>_guard.h`` (range/finiteness checks from the tables) and
   hooks it into the wrapper; :mod:`fmu.model_description` repairs the model description;
4. ``DaeBuilder.compile_fmu`` compiles against the FMI 3 headers FMPy ships; ``pack_fmu`` zips
   binary, sources and descriptions into a temporary file next to the target, which is validated
   with ``fmpy.validation.validate_fmu`` and then renamed into place.

The exporter knows nothing about the flexible arm; :func:`export_kind` maps the three FMU kinds of
the project to the system builders of :mod:`flexdesign.closedloop`.
"""

from __future__ import annotations

import contextlib
import math
import os
import re
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import casadi as ca

from flexdesign.system import SymbolicSystem, Variable, override_vector
from fmu.errors import FmuExportError, FmuInputError, FmuValidationError
from fmu.guard import GuardEntry, guard_header, patch_wrapper
from fmu.model_description import declared_variables, repair_model_description

__all__ = [
    "COMPILER_FLAGS",
    "KINDS",
    "KIND_REFERENCE_DURATION",
    "REFERENCE_INTERVAL",
    "REFERENCE_MEMBER",
    "TIME_NAME",
    "export_fmu",
    "export_kind",
    "fmi3_include_dir",
    "kind_excitation",
]

#: Name of the independent variable in every exported FMU.
TIME_NAME = "time"
#: Flags passed to the C compiler by ``compile_fmu`` (the binary must not need Python or CasADi).
COMPILER_FLAGS: tuple[str, ...] = ("-O2",)
#: Linker flags (the generated code calls libm).
LINKER_FLAGS: tuple[str, ...] = ("-lm",)
#: Archive member holding the shipped reference output (see ``reference_duration``).
REFERENCE_MEMBER = "extra/org.flexdesign.reference/reference.csv"
#: Output interval of the shipped reference [s].
REFERENCE_INTERVAL = 0.01
#: Length of the shipped reference of :func:`export_kind` [s] (the paper's scenario).
KIND_REFERENCE_DURATION = 30.0
#: FMU kinds of the project and the :mod:`flexdesign.closedloop` builder of each.
KINDS: dict[str, str] = {
    "closed-loop": "closed_loop_system",
    "plant": "plant_system",
    "controller": "controller_system",
}

_IDENTIFIER = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


def fmi3_include_dir() -> Path:
    """Directory holding ``fmi3Functions.h`` (the copy FMPy ships in ``fmpy/c-code``)."""
    import fmpy

    path = Path(fmpy.__file__).parent / "c-code"
    if not (path / "fmi3Functions.h").is_file():
        raise FmuExportError(f"FMI 3 headers not found in {path} (FMPy installation incomplete)")
    return path


def _check_system(system: SymbolicSystem, identifier: str) -> None:
    if not _IDENTIFIER.match(identifier):
        raise FmuInputError(f"model name {identifier!r} is not a C identifier")
    for table, label in ((system.states, "state"), (system.inputs, "input"),
                         (system.parameters, "parameter"), (system.outputs, "output")):
        for var in table:
            if not _IDENTIFIER.match(var.name) or var.name == TIME_NAME:
                raise FmuInputError(
                    f"{system.name}: {label} name {var.name!r} is not a valid FMU variable name "
                    f"(C identifier other than {TIME_NAME!r})")
            if label in ("parameter", "input") and not var.admits(var.value):
                raise FmuInputError(
                    f"{system.name}: {label} {var.name} = {var.value!r} is outside its own "
                    f"admissible range [{var.min}, {var.max}]")
            if label == "state" and not math.isfinite(var.value):
                raise FmuInputError(f"{system.name}: state {var.name} has no finite start value")
    undefined = [var.name for i, var in enumerate(system.outputs)
                 if system.output[i].is_constant() and not math.isfinite(float(system.output[i]))]
    if undefined:
        # The FMU reports a non-finite value as an error, so such an output could never be read.
        raise FmuInputError(f"{system.name}: outputs {undefined} are constant NaN/inf "
                            f"(not defined for this system)")


def _options(var: Variable, *, with_range: bool) -> dict[str, Any]:
    opts: dict[str, Any] = {}
    if var.unit:
        opts["unit"] = var.unit
    if var.description:
        opts["description"] = var.description
    if with_range:
        if var.min is not None:
            opts["min"] = float(var.min)
        if var.max is not None:
            opts["max"] = float(var.max)
    return opts


def _dae_builder(system: SymbolicSystem, identifier: str) -> ca.DaeBuilder:
    """DaeBuilder whose equations call ``system.function()`` (scalar variables only)."""
    dae = ca.DaeBuilder(identifier)
    t = dae.add(TIME_NAME, "independent", "continuous", {})
    p = [dae.add(v.name, "parameter", "tunable",
                 {"start": float(v.value), **_options(v, with_range=True)})
         for v in system.parameters]
    u = [dae.add(v.name, "input", "continuous",
                 {"start": float(v.value), **_options(v, with_range=True)})
         for v in system.inputs]
    x = [dae.add(v.name, "local", "continuous",
                 {"start": float(v.value), "initial": "exact", **_options(v, with_range=False)})
         for v in system.states]
    y = [dae.add(v.name, "output", "continuous", _options(v, with_range=False))
         for v in system.outputs]

    def column(items: list[ca.MX]) -> ca.MX:
        return ca.vertcat(*items) if items else ca.MX(0, 1)

    ode, out = system.function()(t, column(x), column(u), column(p))
    for i, xi in enumerate(x):
        dae.eq(dae.der(xi), ode[i])
    for i, yi in enumerate(y):
        dae.eq(yi, out[i])
    return dae


def _guard_entries(system: SymbolicSystem, xml: bytes) -> tuple[list[GuardEntry], int]:
    settable: dict[str, Variable] = {v.name: v for v in (*system.parameters, *system.inputs)}
    states = {v.name for v in system.states}
    listed = {TIME_NAME, *settable, *states, *(v.name for v in system.outputs),
              *(f"der({name})" for name in states)}
    entries = []
    time_vr = -1
    for declared in declared_variables(xml):
        name = declared.name
        if name == TIME_NAME:
            time_vr = declared.value_reference
        if name in settable:
            var = settable[name]
            entries.append(GuardEntry(
                name=name, settable=True, listed=True,
                min=-math.inf if var.min is None else float(var.min),
                max=math.inf if var.max is None else float(var.max),
                min_exclusive=bool(var.min_exclusive and var.min is not None)))
        else:
            # States may be set (finite values only); ranges of states are not enforced because
            # an integrator's trial steps may legitimately leave them.
            entries.append(GuardEntry(name=name, settable=name in states,
                                      listed=name in listed))
    if time_vr < 0:
        raise FmuExportError("exported model has no independent variable")
    return entries, time_vr


def _patch_build_description(text: bytes, identifier: str) -> bytes:
    root = ET.fromstring(text)
    config = root.find("BuildConfiguration")
    source_set = config.find("SourceFileSet") if config is not None else None
    if source_set is None:
        raise FmuExportError("buildDescription.xml has no BuildConfiguration/SourceFileSet")
    ET.SubElement(source_set, "SourceFile", {"name": f"{identifier}_guard.h"})
    ET.SubElement(config, "Library", {"name": "m", "description": "C math library"})
    ET.indent(root, space="    ")
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True) + b"\n"


def _reference_csv(system: SymbolicSystem, duration: float,
                   inputs: Mapping[str, float] | None) -> str:
    """In-process run on the reference grid as CSV: time, the (constant) inputs, the outputs."""
    from flexdesign.simulate import simulate_system

    names = [v.name for v in system.inputs]
    u = override_vector(system.inputs, inputs, label="reference_inputs")
    try:
        t, _, y = simulate_system(system, duration=duration, dt_out=REFERENCE_INTERVAL, u=u)
    except RuntimeError as exc:
        raise FmuExportError(f"{system.name}: reference simulation failed: {exc}") from exc
    lines = [",".join([TIME_NAME, *names, *(v.name for v in system.outputs)])]
    lines += [",".join(repr(float(v)) for v in (ti, *u, *row))
              for ti, row in zip(t, y, strict=True)]
    return "\n".join(lines) + "\n"


def kind_excitation(kind: str, system: SymbolicSystem) -> dict[str, float]:
    """Constant inputs of the reference run and of ``validate-fmu`` for each FMU kind.

    The closed loop runs the paper's scenario with no disturbance.  The plant alone is driven by
    a constant voltage of 1.3 times its breakaway level ``F_C + F_SC``, so that the hub slides
    and the link vibrates; the controller alone sees a constant measured angle of 0.1 rad, a
    desired angle of 0.3 rad and small constant rates, so that its integrator, filter and
    adaptation all move.  With zero inputs both would stay at rest and prove little.
    """
    if kind == "plant":
        p = dict(zip((v.name for v in system.parameters), system.p0, strict=True))
        return {"u": 1.3 * float(p["F_C"] + p["F_SC"])}
    if kind == "controller":
        return {"theta": 0.1, "theta_dot": 0.2, "w0pp": 0.01, "theta_d": 0.3,
                "theta_d_dot": 0.1}
    return {}


def export_fmu(system: SymbolicSystem, path: Path, *, model_name: str | None = None,
               stop_time: float | None = None,
               reference_duration: float | None = None,
               reference_inputs: Mapping[str, float] | None = None) -> Path:
    """Export a symbolic system as a validated FMI 3.0 Model Exchange FMU.

    Parameters
    ----------
    system : SymbolicSystem
        The system to export; every FMU variable is generated from its tables.
    path : Path
        Target ``.fmu`` file; written atomically (temporary name, then rename).
    model_name : str, optional
        Model name and FMI model identifier (a C identifier); default ``system.name``.
    stop_time : float, optional
        ``DefaultExperiment/stopTime`` of the FMU (default ``reference_duration``).
    reference_duration : float, optional
        When given, the in-process simulation of the system over this many seconds (nominal
        values, 10 ms grid, :func:`flexdesign.simulate.simulate_system`) is shipped in the FMU
        as :data:`REFERENCE_MEMBER`, so that a rebuilt or imported FMU can be checked against it
        without the Python model (:func:`fmu.validate.compare_with_shipped_reference`).
    reference_inputs : mapping, optional
        Constant input values of the reference run by name (default: the inputs' start values);
        they are stored as columns of the reference.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    FmuInputError
        If a name is not a valid identifier or a nominal value violates its own range.
    FmuExportError
        If CasADi fails to generate, compile or pack the FMU.
    FmuValidationError
        If the packed FMU still has model-description problems (``.problems``).

    Notes
    -----
    ``DaeBuilder.export_fmu`` writes into the current directory, so the export temporarily
    changes the working directory of the process to a private temporary directory; do not run
    exports concurrently from several threads of one process.
    """
    import fmpy.validation

    path = Path(path).resolve()
    if path.suffix != ".fmu":
        raise FmuInputError(f"FMU path {str(path)!r} must end in .fmu")
    identifier = model_name or system.name
    _check_system(system, identifier)
    if reference_duration is not None and not (math.isfinite(reference_duration)
                                               and reference_duration >= REFERENCE_INTERVAL):
        raise FmuInputError(f"reference_duration: {reference_duration!r} must be finite and "
                            f">= {REFERENCE_INTERVAL}")
    if stop_time is None:
        stop_time = reference_duration
    path.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="flexdesign_fmu_") as tmp, contextlib.chdir(tmp):
        try:
            dae = _dae_builder(system, identifier)
            files = dict(dae.export_fmu({"no_warning": True}))
        except RuntimeError as exc:
            raise FmuExportError(f"{identifier}: DaeBuilder.export_fmu failed: {exc}") from exc

        raw_md = Path("modelDescription.xml").read_bytes()
        entries, time_vr = _guard_entries(system, raw_md)
        token = ET.fromstring(raw_md).get("instantiationToken", "")
        Path(f"{identifier}_guard.h").write_text(
            guard_header(model_identifier=identifier, instantiation_token=token,
                         entries=entries, time_vr=time_vr), encoding="utf-8")
        files[f"{identifier}_guard.h"] = f"sources/{identifier}_guard.h"
        wrapper = Path(f"{identifier}_wrap.c")
        wrapper.write_text(patch_wrapper(wrapper.read_text(encoding="utf-8"),
                                         model_identifier=identifier), encoding="utf-8")
        build = Path("buildDescription.xml")
        build.write_bytes(_patch_build_description(build.read_bytes(), identifier))
        Path("modelDescription.xml").write_bytes(repair_model_description(
            raw_md, system=system, time_name=TIME_NAME, stop_time=stop_time,
            generation_tool=f"flexdesign fmu.export (CasADi {ca.__version__} DaeBuilder)"))
        if reference_duration is not None:
            Path("reference.csv").write_text(
                _reference_csv(system, reference_duration, reference_inputs), encoding="utf-8")
            files["reference.csv"] = REFERENCE_MEMBER

        try:
            files = dict(dae.compile_fmu(files, {
                "include_dirs": [str(fmi3_include_dir())],
                "compiler_options": {"compiler_flags": list(COMPILER_FLAGS),
                                     "linker_flags": list(LINKER_FLAGS)},
            }))
        except RuntimeError as exc:
            raise FmuExportError(f"{identifier}: DaeBuilder.compile_fmu failed: {exc}") from exc

        fd, tmp_fmu = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=".fmu", dir=path.parent)
        os.close(fd)
        try:
            try:
                dae.pack_fmu(files, {"path": tmp_fmu})
            except RuntimeError as exc:
                raise FmuExportError(f"{identifier}: DaeBuilder.pack_fmu failed: {exc}") from exc
            problems = fmpy.validation.validate_fmu(tmp_fmu)
            if problems:
                raise FmuValidationError(
                    f"{identifier}: exported FMU has {len(problems)} validation problem(s)",
                    problems=problems)
            os.replace(tmp_fmu, path)
        finally:
            Path(tmp_fmu).unlink(missing_ok=True)
    return path


def export_kind(kind: str, params: Any, out: Path) -> Path:
    """Export one of the project's FMUs (``flexdesign export-fmu --kind KIND``).

    Parameters
    ----------
    kind : {"closed-loop", "plant", "controller"}
        Which system of :mod:`flexdesign.closedloop` to export.
    params
        Parameter set from :func:`flexdesign.params.load_params`.
    out : Path
        Target ``.fmu`` file.

    Returns
    -------
    Path
        The written FMU; it ships the in-process outputs of the
        :data:`KIND_REFERENCE_DURATION` s scenario (inputs from :func:`kind_excitation`) as
        :data:`REFERENCE_MEMBER`.

    Raises
    ------
    FmuInputError
        For an unknown kind.
    """
    if kind not in KINDS:
        raise FmuInputError(f"unknown FMU kind {kind!r}; choose one of {sorted(KINDS)}")
    from flexdesign import closedloop

    system = getattr(closedloop, KINDS[kind])(params)
    return export_fmu(system, Path(out), reference_duration=KIND_REFERENCE_DURATION,
                      reference_inputs=kind_excitation(kind, system))
