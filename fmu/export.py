"""Export of the project's FMUs: one table-driven generator for FMI 2.0 and 3.0, Co-Simulation and
Model Exchange, sampled (the 1 kHz digital controller) or continuous timing.

Pipeline (:func:`export_model`):

1. an :class:`~flexdesign.fmu.model.FmuModel` -- the same ``casadi.Function`` objects the in-process
   simulation uses, with the tables naming every scalar (:mod:`flexdesign.fmu.model`);
2. CasADi generates their C (``fd_casadi.c``), :mod:`flexdesign.fmu.generate` the table header
   (``fd_model.h``) and the model description; the static core and the FMI layer come from
   ``fmu/c`` (:mod:`flexdesign.fmu.build`);
3. the binary is compiled from exactly those sources (cached), the archive packed with the
   sources, ``buildDescription.xml`` (FMI 3), the in-process reference output and a metadata
   file, validated with ``fmpy.validation.validate_fmu`` and renamed into place.

:func:`export_kind` is ``flexdesign export-fmu``: it builds the model of a kind from a parameter
set and writes the FMI project's compatibility files (``_ref.csv``, ``_in.csv``, ``_ref.opt``)
next to the FMU.  :func:`export_fmu` exports any continuous-time
:class:`~flexdesign.system.SymbolicSystem`.

Each stage is a :func:`flexdesign.progress.step` (building the model, simulating the reference,
generating C, compiling per platform, packing, validating): a line each, with its time, when the
command line reports; quiet from Python.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import casadi as ca

from flexdesign.defaults import DURATION_S, FMI_VERSION, FMU_INTERFACE, FMU_TIMING
from flexdesign.files import write_atomic
from flexdesign.fmu import generate
from flexdesign.fmu.build import binary_member, compile_binary, pack_fmu, static_sources
from flexdesign.fmu.errors import FmuInputError, ReferenceDiverged
from flexdesign.fmu.inputs import FMI_VERSIONS, INTERFACES, KINDS, TIMINGS, check_input
from flexdesign.fmu.model import (
    TIME_NAME,
    FmuModel,
    continuous_system,
    law_numbers,
    loop_state_peaks,
    sampled_closed_loop,
    sampled_controller,
    sampled_plant,
    with_nominals,
)
from flexdesign.fmu.platforms import resolve as resolve_platforms
from flexdesign.fmu.reference import Reference, excitation, sampled_reference, system_reference, thin
from flexdesign.fmu.reftable import embedded_reference, reference_phrase
from flexdesign.inputsignals import file_reference
from flexdesign.progress import step
from flexdesign.schema import rule_error
from flexdesign.system import SymbolicSystem

__all__ = [
    "FMI_VERSIONS",
    "INTERFACES",
    "KINDS",
    "KIND_REFERENCE_DURATION",
    "METADATA_MEMBER",
    "REFERENCE_INTERVAL",
    "REFERENCE_MEMBER",
    "TIME_NAME",
    "TIMINGS",
    "Variant",
    "compatibility_files",
    "compatibility_paths",
    "divergence_note",
    "export_fmu",
    "export_kind",
    "export_model",
    "kind_model",
]

# KINDS, FMI_VERSIONS, INTERFACES, TIMINGS: the choices of flexdesign.fmu.inputs, re-exported.
#: Archive member holding the shipped in-process reference output.
REFERENCE_MEMBER = "extra/org.flexdesign.reference/reference.csv"
#: Archive member describing the variant (what :mod:`flexdesign.fmu.validate` rebuilds in process).
METADATA_MEMBER = "extra/org.flexdesign/fmu.json"
#: Output interval of the shipped reference and of the compatibility files [s].
REFERENCE_INTERVAL = 0.01
#: Length of the shipped reference of :func:`export_kind` [s] (the paper's scenario).
KIND_REFERENCE_DURATION = DURATION_S
#: Outputs preferred in ``_ref.csv`` (the FMI project asks for at most 10 variables).
_REF_PRIORITY = ("theta", "u_applied", "u_command", "u", "e", "s", "w0pp", "theta_dot", "theta_d",
                 "w_tip", "s_hat", "friction", "J_h_hat", "F_C_hat", "w0pp_dot")


@dataclass(frozen=True)
class Variant:
    """FMI version, interface and timing of an FMU.

    Raises
    ------
    FmuInputError
        For a value outside :data:`FMI_VERSIONS`, :data:`INTERFACES`, :data:`TIMINGS` (the
        rules of :data:`flexdesign.fmu.inputs.INPUTS`).
    """

    fmi_version: int = FMI_VERSION
    interface: str = FMU_INTERFACE
    timing: str = FMU_TIMING

    def __post_init__(self) -> None:
        for name in ("fmi_version", "interface", "timing"):
            check_input(name, getattr(self, name))

    def __str__(self) -> str:
        name = "Co-Simulation" if self.interface == "cs" else "Model Exchange"
        return f"FMI {self.fmi_version}.0 {name}, {self.timing} timing"


def kind_model(kind: str, params: Any, *, timing: str = FMU_TIMING) -> tuple[FmuModel, Any]:
    """The :class:`FmuModel` of one of the project's kinds and its in-process counterpart.

    Returns
    -------
    model : FmuModel
    source : SampledLoop or SymbolicSystem
        The sampled loop (sampled kinds and the plant) or the continuous-time system the model
        was built from.

    Raises
    ------
    FmuInputError
        An unknown kind or timing; a law driven by a voltage signal (the open loop) for the
        closed loop or the controller (its voltage is the plant FMU's input); a reference file
        longer than the table the FMU carries (:data:`flexdesign.fmu.reftable.MAX_TABLE_ROWS`).
    """
    from flexdesign import closedloop

    check_input("kind", kind)
    Variant(timing=timing)
    if kind != "plant":
        _check_voltage_input(kind, params)
    if timing == "sampled" or kind == "plant":
        loop = closedloop.sampled_loop(params)
        builder = {"closed-loop": sampled_closed_loop, "plant": sampled_plant,
                   "controller": sampled_controller}[kind]
        model = with_nominals(builder(loop), loop_state_peaks(loop))
        model.metadata["timing"] = timing
        return model, loop
    period = params.sensors.period
    metadata: dict[str, Any] = {"kind": kind, "timing": "continuous"}
    embedded = None
    if kind == "closed-loop" and params.trajectory.kind == "file":  # its expressions of time
        embedded = embedded_reference(file_reference(params.trajectory, period=period),
                                      timing="continuous")
        metadata["reference"] = embedded.metadata()
    system = (closedloop.closed_loop_system(params) if kind == "closed-loop"
              else closedloop.controller_system(params))
    loop_substeps = closedloop.default_substeps(params, closedloop.build_plant(params))
    model = continuous_system(system, step=period, substep=period / loop_substeps,
                              metadata=metadata,
                              plant=closedloop.build_plant(params) if kind == "closed-loop"
                              else None, keep=law_numbers(closedloop.law_for(params)))
    model = replace(model, description=f"{model.description}; " + reference_phrase(
        kind, "continuous", embedded, from_file=params.trajectory.kind == "file"))
    return with_nominals(model, loop_state_peaks(closedloop.sampled_loop(params))), system


def _check_voltage_input(kind: str, params: Any) -> None:
    """The closed-loop and controller FMUs drive their law with the paper's reference (50)-(51)
    computed from time, or with a file's reference they carry as a table
    (:mod:`flexdesign.fmu.reftable`; the continuous controller takes the reference as its
    inputs); an open-loop voltage signal is not carried: the plant FMU takes the voltage ``u``
    as its input, so it drives an open loop as it is."""
    from flexdesign.controllers import law_for

    if law_for(params).voltage_input:
        raise FmuInputError(f"controller.law: {law_for(params).name!r} is driven by a voltage "
                            f"signal; there is no {kind} FMU of it: export the plant FMU "
                            "(--kind plant), whose input u is the voltage, and feed it the "
                            "voltage file from the importer or a co-simulation master")


def _csv(reference: Reference, names: list[str], with_inputs: bool) -> str:
    columns = [TIME_NAME, *(reference.inputs if with_inputs else ()), *names]
    lines = [",".join(columns)]
    for i, t in enumerate(reference.time):
        row = [t, *((reference.inputs[n] for n in reference.inputs) if with_inputs else ()),
               *(reference.outputs[n][i] for n in names)]
        lines.append(",".join(repr(float(v)) for v in row))
    return "\n".join(lines) + "\n"


def export_model(model: FmuModel, path: Path, *, variant: Variant, stop_time: float,
                 reference: Reference | None = None, description: str | None = None,
                 platforms: str | tuple[str, ...] = "native") -> Path:
    """Generate, compile, pack and validate one FMU.

    Parameters
    ----------
    model : FmuModel
        The model.
    path : Path
        Target ``.fmu`` file; written atomically (temporary name, validation, rename).
    variant : Variant
        FMI version and interface (``variant.timing`` is recorded in the metadata).
    stop_time : float
        ``DefaultExperiment stopTime``.
    reference : Reference, optional
        In-process output shipped as :data:`REFERENCE_MEMBER` (on its own grid).
    description : str, optional
        ``description`` attribute of the model description (default ``model.description``).
    platforms : str or tuple of str
        Binaries to ship: ``"native"`` (this machine's, default), ``"all"`` or platform names
        (a comma-separated string or a tuple) of :data:`flexdesign.fmu.platforms.PLATFORMS`,
        each compiled from the same sources with the same flags.

    Returns
    -------
    Path
        ``path`` (resolved).

    Raises
    ------
    FmuInputError
        Bad names, a path not ending in ``.fmu``, nominal values outside their own ranges, an
        unknown platform; :class:`~flexdesign.fmu.errors.ToolchainMissing` when a platform's
        compiler is not installed (before anything is compiled).
    FmuExportError
        Code generation or compilation failed.
    FmuValidationError
        The packed FMU has model-description problems (``.problems``); nothing is written.
    """
    path = Path(check_input("path", str(Path(path).resolve())))
    generate.check_identifier(model.identifier)
    check_input("stop_time", stop_time)
    layer = generate.layer_source(variant.fmi_version)
    targets = resolve_platforms(platforms)
    with step("generating C and the model description"):
        casadi_c = generate.casadi_source(model)
        token = generate.instantiation_token(generate.model_header(model, ""), casadi_c,
                                             variant.fmi_version)
        sources = static_sources(layer) | {
            "fd_model.h": generate.model_header(model, token).encode(),
            "fd_casadi.c": casadi_c.encode()}
        md = generate.model_description(
            model, fmi_version=variant.fmi_version, interface=variant.interface, token=token,
            stop_time=stop_time, source_file=layer, description=description,
            generation_tool=f"flexdesign fmu (CasADi {ca.__version__} code generation)")
    members = {"modelDescription.xml": md}
    for target in targets:
        binary = compile_binary(sources, layer=layer, identifier=model.identifier,
                                platform=target)
        members[binary_member(model.identifier, variant.fmi_version, target)] = \
            binary.read_bytes()
    members |= {f"sources/{name}": data for name, data in sources.items()}
    if variant.fmi_version == 3:
        members["sources/buildDescription.xml"] = generate.build_description(
            model, source_file=layer)
    metadata = dict(model.metadata) | {"fmi_version": variant.fmi_version,
                                       "interface": variant.interface,
                                       "period": model.period, "substep": model.substep}
    members[METADATA_MEMBER] = (json.dumps(metadata, indent=2) + "\n").encode()
    if reference is not None:
        members[REFERENCE_MEMBER] = _csv(reference, [v.name for v in model.outputs],
                                         with_inputs=True).encode()
    return pack_fmu(path, members).resolve()


def compatibility_files(path: Path, model: FmuModel, reference: Reference, *,
                        variant: Variant) -> list[Path]:
    """Write ``<stem>_ref.csv``, ``<stem>_in.csv`` (when the FMU has inputs) and
    ``<stem>_ref.opt`` next to an FMU, as the FMI project's cross-check rules ask.

    ``_ref.csv`` holds at most 10 outputs (the most telling ones first); ``_ref.opt`` the start
    and stop time, the communication step (Co-Simulation: the period) or output interval (Model
    Exchange) and the relative tolerance.
    """
    path = Path(path)
    names = [v.name for v in model.outputs]
    chosen = [n for n in _REF_PRIORITY if n in names]
    chosen = (chosen + [n for n in names if n not in chosen])[:10]
    stem = path.with_suffix("")
    written = [write_atomic(Path(f"{stem}_ref.csv"), _csv(reference, chosen, False).encode())]
    if model.inputs:
        t_end = float(reference.time[-1])
        rows = [",".join([TIME_NAME, *reference.inputs])]
        rows += [",".join(repr(float(v)) for v in (t, *reference.inputs.values()))
                 for t in (0.0, t_end)]
        written.append(write_atomic(Path(f"{stem}_in.csv"), ("\n".join(rows) + "\n").encode()))
    step = model.period if variant.interface == "cs" else REFERENCE_INTERVAL
    opt = (f"StartTime, 0.0\nStopTime, {float(reference.time[-1])!r}\nStepSize, {step!r}\n"
           f"RelTol, 1e-08\n")
    written.append(write_atomic(Path(f"{stem}_ref.opt"), opt.encode()))
    return written


def compatibility_paths(path: Path) -> list[Path]:
    """The compatibility files next to the FMU ``path`` (:func:`compatibility_files`), in the
    order ``_ref.csv``, ``_in.csv``, ``_ref.opt``."""
    stem = Path(path).with_suffix("")
    return [p for suffix in ("_ref.csv", "_in.csv", "_ref.opt")
            if (p := Path(f"{stem}{suffix}")).exists()]


def kind_reference(kind: str, model: FmuModel, source: Any, *, interface: str,
                   duration: float, until_divergence: bool = False) -> Reference:
    """The in-process run a kind's FMU is compared with (constant inputs of
    :func:`~flexdesign.fmu.reference.excitation`), on its natural grid (samples or 10 ms);
    a run that diverges raises :class:`~flexdesign.fmu.errors.ReferenceDiverged` (a sampled
    closed loop with ``until_divergence``: kept up to its divergence)."""
    inputs = excitation(kind, model)
    if isinstance(source, SymbolicSystem):
        return system_reference(source, duration=duration, interval=REFERENCE_INTERVAL,
                                inputs=inputs)
    return sampled_reference(model, source, source.p0, duration=duration, inputs=inputs,
                             interface=interface, until_divergence=until_divergence)


def export_kind(kind: str, params: Any, out: Path, *, fmi_version: int = FMI_VERSION,
                interface: str = FMU_INTERFACE, timing: str = FMU_TIMING,
                reference_duration: float = KIND_REFERENCE_DURATION,
                with_compatibility_files: bool = True,
                platforms: str | tuple[str, ...] = "native",
                until_divergence: bool = False) -> Path:
    """Export one of the project's FMUs (``flexdesign export-fmu``).

    Parameters
    ----------
    kind : {"closed-loop", "plant", "controller"}
        Which system.
    params
        Parameter set from :func:`flexdesign.params.load_params`.
    out : Path
        Target ``.fmu`` file.
    fmi_version : {2, 3}
        FMI version (default 2: what nearly every importer reads).
    interface : {"cs", "me"}
        Co-Simulation (default) or Model Exchange.
    timing : {"sampled", "continuous"}
        The digital controller at the sampling rate with ZOH, sensors and computation delay
        (default), or the continuous-time controller with ideal sensors.  The plant is the same
        in both.
    reference_duration : float
        Length of the shipped in-process reference [s].
    with_compatibility_files : bool
        Write ``_ref.csv``, ``_in.csv``, ``_ref.opt`` next to the FMU.
    platforms : str or tuple of str
        Binaries to ship (``export-fmu --platforms``): ``"native"`` (default), ``"all"`` or a
        list of :data:`flexdesign.fmu.platforms.PLATFORMS`; see :func:`export_model`.
    until_divergence : bool
        A sampled closed loop whose reference run diverges before ``reference_duration``: ship
        the reference up to the last 10 ms before the divergence, with ``stopTime`` there, and
        say so in the FMU's description and metadata (``reference_divergence``), instead of
        refusing.

    Returns
    -------
    Path
        The written FMU.

    Raises
    ------
    FmuInputError
        An unknown kind, version, interface, timing or platform, an ``out`` not ending in
        ``.fmu``, a ``reference_duration`` that is not a time > 0 (the rules of
        :data:`flexdesign.fmu.inputs.INPUTS`), or a platform without its compiler
        (:class:`~flexdesign.fmu.errors.ToolchainMissing`).
    ReferenceDiverged
        The reference run diverges before ``reference_duration`` (and ``until_divergence`` is
        false or does not apply): the FMU would stop there with an error status; nothing is
        written.
    """
    variant = Variant(fmi_version, interface, timing)
    check_input("kind", kind)
    check_input("path", str(out), where="out")  # before the reference run, as export_model does
    check_input("reference_duration", reference_duration)
    resolve_platforms(platforms)  # refuse a missing toolchain before the reference run
    with step(f"exporting the {kind} FMU", str(variant) if kind != "plant"   # no timing
              else str(variant).rsplit(", ", 1)[0]):
        with step("building the model and its state nominals"):
            model, source = kind_model(kind, params, timing=timing)
        with step("simulating the reference output", f"{reference_duration:g} s"):
            try:
                reference = kind_reference(kind, model, source, interface=interface,
                                           duration=reference_duration,
                                           until_divergence=until_divergence)
            except ReferenceDiverged as exc:
                raise ReferenceDiverged(
                    f"{kind} FMU: {exc}; an FMU of this loop stops there with an error "
                    f"status, so none is written (export-fmu --until-divergence ships the "
                    f"reference up to the divergence, with a shorter stopTime)",
                    time=exc.time, signal=exc.signal) from None
        shipped = thin(reference, REFERENCE_INTERVAL)
        note = _timing_note(model)
        stop_time = reference_duration
        if reference.divergence is not None:
            stop_time = float(shipped.time[-1])
            note += " " + divergence_note(stop_time, reference.divergence.time,
                                          reference.divergence.signal)
            model.metadata["reference_divergence"] = {
                "time": reference.divergence.time, "signal": reference.divergence.signal,
                "stop_time": stop_time, "message": str(reference.divergence)}
        path = export_model(model, Path(out), variant=variant, stop_time=stop_time,
                            reference=shipped, platforms=platforms,
                            description=f"{model.description}; {variant}. {note}")
        if with_compatibility_files:
            compatibility_files(path, model, shipped, variant=variant)
    return path


def divergence_note(stop_time: float, time: float, signal: str) -> str:
    """What an FMU exported with a reference kept up to its divergence says of it (its
    description, ``export-fmu``'s output)."""
    return (f"The in-process reference diverges at t = {time:.4f} s ({signal}): the shipped "
            f"reference and stopTime end at {stop_time:g} s.")


def _timing_note(model: FmuModel) -> str:
    if model.metadata.get("kind") == "controller" and model.has_discrete:
        return ("Inputs are the true plant signals: the controller quantises the angle, adds "
                "the strain-gauge noise and estimates the rates itself. Co-Simulation: one "
                "update per period at the start of each step from the inputs at that "
                "communication point, its outputs at the end of the step (no direct "
                "feedthrough); Model Exchange: the update at the time event, outputs at once.")
    if model.has_discrete:
        return ("The controller updates at every multiple of the period; between samples the "
                "plant is integrated with the voltage held.")
    return "Continuous time."


def export_fmu(system: SymbolicSystem, path: Path, *, model_name: str | None = None,
               fmi_version: int = 3, interface: str = "me", step: float = 1e-3,
               stop_time: float | None = None, reference_duration: float | None = None,
               reference_inputs: dict[str, float] | None = None) -> Path:
    """Export a continuous-time symbolic system as a validated FMU.

    Parameters
    ----------
    system : SymbolicSystem
        The system; every FMU variable is generated from its tables.
    path : Path
        Target ``.fmu`` file.
    model_name : str, optional
        Model name and identifier (a C identifier); default ``system.name``.
    fmi_version, interface
        As in :func:`export_kind` (default FMI 3 Model Exchange).
    step : float
        Nominal communication step [s]; a Co-Simulation FMU integrates with RK4 sub-steps of a
        quarter of it.
    stop_time : float, optional
        ``DefaultExperiment stopTime`` (default ``reference_duration`` or 1 s).
    reference_duration : float, optional
        Ship the CVODES run of the system over this many seconds (10 ms grid) as
        :data:`REFERENCE_MEMBER`.
    reference_inputs : mapping, optional
        Constant inputs of that run (default: the inputs' start values).
    """
    variant = Variant(fmi_version, interface, "continuous")
    check_input("step", step)
    identifier = model_name or system.name
    generate.check_identifier(identifier)
    model = continuous_system(system, identifier=identifier, step=step)
    reference = None
    if reference_duration is not None:
        if check_input("reference_duration", reference_duration) < REFERENCE_INTERVAL:
            raise rule_error("reference_duration", f"must be >= the shipped reference's output "
                             f"interval {REFERENCE_INTERVAL:g} s", reference_duration,
                             error=FmuInputError)
        reference = system_reference(system, duration=reference_duration,
                                     interval=REFERENCE_INTERVAL, inputs=reference_inputs)
    return export_model(model, Path(path), variant=variant,
                        stop_time=stop_time or reference_duration or 1.0, reference=reference)
