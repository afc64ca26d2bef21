"""Validation of exported FMUs: model description, FMPy simulation, agreement with the model.

* :func:`validate_fmu_file` -- ``fmpy.validation.validate_fmu`` plus a safety check of the archive;
  returns a list of readable problems (empty when valid), never raises for an invalid FMU.
* :func:`simulate_fmu_file` -- run an FMU with FMPy (CVode or fixed-step Euler) after extracting it
  safely; FMI errors become :class:`~fmu.errors.FmuSimulationError` carrying the FMU's log.
* :func:`compare_with_simulation` -- simulate the FMU and the in-process CasADi model
  (:func:`flexdesign.simulate.simulate_system`) from the same parameters and compare the outputs.
* :func:`compare_with_shipped_reference` -- compare an FMU (e.g. rebuilt from its sources) with
  the reference output it ships, without the Python model;
* :func:`validate_against_simulation` -- what ``flexdesign validate-fmu FILE`` runs.

Tolerances
----------
Each checked output ``y`` passes when ``max|y_fmu - y_ref| <= atol + rtol * max|y_ref|``.
:data:`DEFAULT_TOLERANCES`: the hub angle ``theta`` (and the tracking error ``e``) within
``1e-4`` rad; the voltage ``u`` and the five estimates within ``1e-3`` of their peak magnitude
(plus a tiny absolute floor so that an identically zero signal can pass).
Both runs use tight tolerances (FMPy CVode ``rtol = 1e-8``, CasADi CVODES ``rtol = 1e-9``); the
deviations measured on the paper's 30 s scenario are far below these bounds (see ``README``).
"""

from __future__ import annotations

import io
import math
import tempfile
import time
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from flexdesign.system import SymbolicSystem
from fmu.archive import read_member, safe_extract
from fmu.errors import FmuInputError, FmuSimulationError

__all__ = [
    "DEFAULT_TOLERANCES",
    "ESTIMATE_NAMES",
    "FmuSimulation",
    "ComparisonReport",
    "Tolerance",
    "compare_with_shipped_reference",
    "compare_with_simulation",
    "model_name_of",
    "read_shipped_reference",
    "simulate_fmu_file",
    "validate_against_simulation",
    "validate_fmu_file",
]


@dataclass(frozen=True)
class Tolerance:
    """Allowed max abs deviation ``atol + rtol * max|reference signal|``."""

    atol: float = 0.0
    rtol: float = 0.0

    def __post_init__(self) -> None:
        for name in ("atol", "rtol"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise FmuInputError(f"tolerance {name}: {value!r} must be finite and >= 0")
        if self.atol == 0 and self.rtol == 0:
            raise FmuInputError("tolerance: atol and rtol cannot both be zero")

    def allowed(self, reference: np.ndarray) -> float:
        """Allowed deviation for the given reference signal."""
        peak = float(np.max(np.abs(reference))) if reference.size else 0.0
        return self.atol + self.rtol * peak

    def __str__(self) -> str:
        parts = [f"{self.atol:g}"] if self.atol else []
        if self.rtol:
            parts.append(f"{self.rtol:g}*peak")
        return " + ".join(parts)


#: The five adaptive estimates reported by the closed loop.
ESTIMATE_NAMES: tuple[str, ...] = ("J_h_hat", "EI_hat", "F_C_hat", "F_SC_hat", "F_V_hat")

#: Default tolerances of :func:`validate_against_simulation` (outputs absent from an FMU are
#: skipped, so the same table serves the closed loop, the plant and the controller).
DEFAULT_TOLERANCES: Mapping[str, Tolerance] = {
    "theta": Tolerance(atol=1e-4),
    "e": Tolerance(atol=1e-4),
    "u": Tolerance(atol=1e-6, rtol=1e-3),
    "J_h_hat": Tolerance(atol=1e-9, rtol=1e-3),
    "EI_hat": Tolerance(atol=1e-9, rtol=1e-3),
    "F_C_hat": Tolerance(atol=1e-9, rtol=1e-3),
    "F_SC_hat": Tolerance(atol=1e-9, rtol=1e-3),
    "F_V_hat": Tolerance(atol=1e-9, rtol=1e-3),
}


def validate_fmu_file(path: Path) -> list[str]:
    """Validate an FMU's model description with FMPy.

    Parameters
    ----------
    path : Path
        FMU file.

    Returns
    -------
    list of str
        Problems found (empty when the FMU is valid); an unreadable or unsafe archive is reported
        as a problem too.
    """
    import fmpy.validation

    try:
        read_member(Path(path), "modelDescription.xml")
    except FmuInputError as exc:
        return [str(exc)]
    return list(fmpy.validation.validate_fmu(str(path)))


def model_name_of(path: Path) -> str:
    """``modelName`` attribute of an FMU's model description."""
    root = ET.fromstring(read_member(Path(path), "modelDescription.xml"))
    return root.get("modelName", "")


@dataclass(frozen=True)
class FmuSimulation:
    """Result of :func:`simulate_fmu_file`.

    Attributes
    ----------
    time : ndarray
        Output times [s].
    signals : dict of str to ndarray
        Recorded variables by name.
    log : list of str
        Messages the FMU logged.
    wall_time_s : float
        Wall-clock time of the FMPy simulation (extraction excluded).
    """

    time: np.ndarray
    signals: dict[str, np.ndarray]
    log: list[str] = field(default_factory=list)
    wall_time_s: float = float("nan")

    def __getitem__(self, name: str) -> np.ndarray:
        return self.signals[name]


def _text(value: Any) -> str:
    return value.decode("utf-8", "replace") if isinstance(value, bytes) else str(value)


def _log_collector(messages: list[str]) -> Any:
    """FMPy logger callback appending ``[category] message`` to ``messages``."""
    def logger(*args: Any) -> None:
        category = args[-2] if len(args) >= 2 else b""
        messages.append(f"[{_text(category)}] {_text(args[-1])}")
    return logger


def simulate_fmu_file(path: Path, *, duration: float, output_interval: float,
                      start_values: Mapping[str, float] | None = None, solver: str = "CVode",
                      step_size: float | None = None, relative_tolerance: float = 1e-8,
                      outputs: Sequence[str] | None = None) -> FmuSimulation:
    """Simulate an FMU with FMPy.

    Parameters
    ----------
    path : Path
        FMU file (extracted to a private temporary directory after checking member names).
    duration : float
        Stop time [s] (start time 0).
    output_interval : float
        Output sampling interval [s].
    start_values : mapping, optional
        Start values by variable name (parameters, inputs, states).
    solver : {"CVode", "Euler"}
        FMPy solver: variable-step CVode (BDF) or fixed-step forward Euler.
    step_size : float, optional
        Euler step [s] (default ``output_interval``; ``output_interval`` must be a multiple of
        it); ignored by CVode.
    relative_tolerance : float
        CVode relative tolerance (FMPy uses ``rtol * nominal`` as absolute tolerance).
    outputs : sequence of str, optional
        Variables to record (default: all outputs).

    Returns
    -------
    FmuSimulation

    Raises
    ------
    FmuInputError
        Unknown solver, unknown start-value name, bad duration or intervals.
    FmuSimulationError
        When an FMI call fails (e.g. a rejected start value); ``.messages`` holds the FMU's log.
    """
    import fmpy

    if solver not in ("CVode", "Euler"):
        raise FmuInputError(f"solver: {solver!r} is not one of 'CVode', 'Euler'")
    for name, value in (("duration", duration), ("output_interval", output_interval)):
        if not (math.isfinite(value) and value > 0):
            raise FmuInputError(f"{name}: {value!r} must be finite and > 0")
    if output_interval > duration:
        raise FmuInputError("output_interval: must not exceed duration")
    messages: list[str] = []
    with tempfile.TemporaryDirectory(prefix="flexdesign_fmu_run_") as tmp:
        unzipdir = safe_extract(Path(path), Path(tmp))
        md = fmpy.read_model_description(str(unzipdir), validate=False)
        names = {v.name for v in md.modelVariables}
        unknown = sorted(set(start_values or {}) - names) + sorted(set(outputs or ()) - names)
        if unknown:
            raise FmuInputError(f"{Path(path).name}: no variables named {unknown}")
        # FMPy's Model Exchange loop takes one solver step per output interval, so a fixed
        # Euler step is obtained by sampling at the step and thinning the result afterwards.
        stride = 1
        fmpy_interval = output_interval
        if solver == "Euler":
            euler_step = output_interval if step_size is None else step_size
            stride = int(round(output_interval / euler_step))
            if not (euler_step > 0 and stride >= 1
                    and math.isclose(stride * euler_step, output_interval, rel_tol=1e-9)):
                raise FmuInputError(
                    f"step_size: output_interval {output_interval} must be a multiple of the "
                    f"Euler step {euler_step}")
            fmpy_interval = euler_step
        start = time.perf_counter()
        try:
            result = fmpy.simulate_fmu(
                str(unzipdir), start_time=0.0, stop_time=duration, solver=solver,
                step_size=fmpy_interval if solver == "Euler" else None,
                relative_tolerance=relative_tolerance, output_interval=fmpy_interval,
                start_values=dict(start_values or {}), output=list(outputs) if outputs else None,
                logger=_log_collector(messages), record_events=False)
        except Exception as exc:  # FMPy raises plain Exception / FMICallException
            detail = f"; FMU log: {messages[-1]}" if messages else ""
            raise FmuSimulationError(f"{Path(path).name}: simulation failed: {exc}{detail}",
                                     messages=messages) from exc
        wall = time.perf_counter() - start
    result = result[::stride]
    signals = {n: np.asarray(result[n], dtype=float) for n in result.dtype.names if n != "time"}
    return FmuSimulation(np.asarray(result["time"], dtype=float), signals, messages, wall)


@dataclass(frozen=True)
class ComparisonReport:
    """Outcome of :func:`compare_with_simulation`.

    Attributes
    ----------
    fmu_path : Path
        FMU compared.
    model_name : str
        Its ``modelName``.
    duration : float
        Simulated time [s].
    problems : tuple of str
        Validation problems, simulation failures and tolerance violations; empty when passed.
    deviations : dict of str to float
        Max abs deviation FMU - in-process per output.
    allowed : dict of str to float
        Allowed deviation of each checked output.
    tolerances : dict of str to str
        The tolerance rule of each checked output (readable).
    fmu_wall_time_s, reference_wall_time_s : float
        Wall-clock time of the FMPy run and of the in-process run.
    notes : tuple of str
        Remarks that are not problems (e.g. FMU parameter defaults differing from the model's).
    """

    fmu_path: Path
    model_name: str
    duration: float
    problems: tuple[str, ...]
    deviations: dict[str, float]
    allowed: dict[str, float]
    tolerances: dict[str, str]
    fmu_wall_time_s: float = float("nan")
    reference_wall_time_s: float = float("nan")
    notes: tuple[str, ...] = ()

    @property
    def passed(self) -> bool:
        """True when there is no problem."""
        return not self.problems

    def summary(self) -> str:
        """Multi-line human-readable summary (what ``flexdesign validate-fmu`` prints)."""
        lines = [f"FMU {self.fmu_path} (model {self.model_name}), {self.duration:g} s scenario: "
                 + ("PASSED" if self.passed else "FAILED")]
        if self.deviations:
            lines.append(f"  {'signal':<12} {'max |FMU - model|':>18} {'allowed':>12}  rule")
            for name, dev in self.deviations.items():
                if name in self.allowed:
                    mark = "ok" if dev <= self.allowed[name] else "EXCEEDED"
                    lines.append(f"  {name:<12} {dev:18.3e} {self.allowed[name]:12.3e}  "
                                 f"{self.tolerances[name]} {mark}")
                else:
                    lines.append(f"  {name:<12} {dev:18.3e} {'-':>12}  (not checked)")
        if math.isfinite(self.fmu_wall_time_s):
            line = f"  wall time: FMU (FMPy) {self.fmu_wall_time_s:.3f} s"
            if math.isfinite(self.reference_wall_time_s):
                line += f", in-process {self.reference_wall_time_s:.3f} s"
            lines.append(line)
        for note in self.notes:
            lines.append(f"  note: {note}")
        for problem in self.problems:
            lines.append(f"  problem: {problem}")
        return "\n".join(lines)


def _resolve_tolerances(tolerances: Mapping[str, Tolerance | float]) -> dict[str, Tolerance]:
    out = {}
    for name, tol in tolerances.items():
        if isinstance(tol, Tolerance):
            out[name] = tol
        elif isinstance(tol, int | float) and not isinstance(tol, bool):
            out[name] = Tolerance(atol=float(tol))
        else:
            raise FmuInputError(f"tolerances.{name}: expected a float or Tolerance, got {tol!r}")
    return out


def _compare_signals(t_ref: np.ndarray, reference: Mapping[str, np.ndarray], run: FmuSimulation,
                     tols: Mapping[str, Tolerance], deviations: dict[str, float],
                     allowed: dict[str, float]) -> list[str]:
    """Fill ``deviations``/``allowed``; return the tolerance violations."""
    problems = []
    for name, y_ref in reference.items():
        y_fmu = np.interp(t_ref, run.time, run[name])
        deviations[name] = float(np.max(np.abs(y_fmu - y_ref)))
        if name in tols:
            allowed[name] = tols[name].allowed(y_ref)
            if not deviations[name] <= allowed[name]:
                problems.append(f"{name}: max abs deviation {deviations[name]:.3e} exceeds "
                                f"{allowed[name]:.3e} ({tols[name]})")
    step = t_ref[1] - t_ref[0] if t_ref.size > 1 else 0.0
    if run.time[-1] < t_ref[-1] - 0.5 * step:
        problems.append(f"FMU run stopped at t = {run.time[-1]:g} s")
    return problems


def read_shipped_reference(path: Path) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Read the reference output an FMU ships (``fmu.export.REFERENCE_MEMBER``).

    Returns
    -------
    time : ndarray
        Output times [s].
    signals : dict of str to ndarray
        Recorded (constant) inputs and reference outputs by name.

    Raises
    ------
    FmuInputError
        If the FMU ships no (readable) reference.
    """
    from fmu.export import REFERENCE_MEMBER

    text = read_member(Path(path), REFERENCE_MEMBER).decode("utf-8")
    header, _, body = text.partition("\n")
    names = header.strip().split(",")
    try:
        data = np.loadtxt(io.StringIO(body), delimiter=",", ndmin=2)
    except ValueError as exc:
        raise FmuInputError(f"{path}: unreadable shipped reference ({exc})") from None
    if data.shape[1] != len(names) or names[0] != "time" or data.shape[0] < 2:
        raise FmuInputError(f"{path}: malformed shipped reference")
    return data[:, 0], {n: data[:, i] for i, n in enumerate(names) if i > 0}


def compare_with_shipped_reference(fmu_path: Path, *,
                                   tolerances: Mapping[str, Tolerance | float],
                                   solver: str = "CVode",
                                   step_size: float | None = None) -> ComparisonReport:
    """Compare an FMU with the reference output it ships -- no Python model needed.

    Useful after rebuilding the FMU from its sources on another platform.  The FMU runs with its
    own default parameters, the constant inputs recorded in the reference, over the reference's
    time span and grid; tolerance entries for outputs the reference lacks are skipped.

    Parameters
    ----------
    fmu_path : Path
        FMU exported with ``reference_duration`` (all :func:`fmu.export.export_kind` FMUs).
    tolerances : mapping
        Output name -> :class:`Tolerance` (or a float, read as ``atol``).
    solver, step_size
        As in :func:`simulate_fmu_file`.

    Returns
    -------
    ComparisonReport
    """
    fmu_path = Path(fmu_path)
    tols = _resolve_tolerances(tolerances)
    problems = validate_fmu_file(fmu_path)
    deviations: dict[str, float] = {}
    allowed: dict[str, float] = {}
    fmu_wall = float("nan")
    model_name = "?"
    t_ref = np.zeros(1)
    if not problems:
        model_name = model_name_of(fmu_path)
        t_ref, reference = read_shipped_reference(fmu_path)
        root = ET.fromstring(read_member(fmu_path, "modelDescription.xml"))
        inputs = {v.get("name") for v in root.find("ModelVariables")
                  if v.get("causality") == "input"}
        start_values = {n: float(reference.pop(n)[0]) for n in sorted(inputs & set(reference))}
        tols = {k: v for k, v in tols.items() if k in reference}
        try:
            run = simulate_fmu_file(fmu_path, duration=float(t_ref[-1]),
                                    output_interval=float(t_ref[1] - t_ref[0]), solver=solver,
                                    step_size=step_size, outputs=list(reference),
                                    start_values=start_values)
            fmu_wall = run.wall_time_s
            problems += _compare_signals(t_ref, reference, run, tols, deviations, allowed)
        except FmuSimulationError as exc:
            problems.append(str(exc))
    return ComparisonReport(fmu_path=fmu_path, model_name=model_name, duration=float(t_ref[-1]),
                            problems=tuple(problems), deviations=deviations, allowed=allowed,
                            tolerances={k: str(v) for k, v in tols.items()},
                            fmu_wall_time_s=fmu_wall,
                            notes=("compared with the reference output shipped in the FMU",))


def _compare_interfaces(fmu_path: Path, system: SymbolicSystem,
                        p: np.ndarray) -> tuple[list[str], list[str]]:
    """Problems (variables differ) and notes (parameter defaults differ) FMU vs system."""
    root = ET.fromstring(read_member(fmu_path, "modelDescription.xml"))
    fmu_vars = {v.get("name"): v for v in root.find("ModelVariables")}
    wanted = {v.name for v in (*system.states, *system.inputs, *system.parameters,
                               *system.outputs)}
    missing = sorted(wanted - set(fmu_vars))
    if missing:
        return [f"the FMU lacks variables of the model {system.name}: {missing} (exported "
                f"from a different structure?)"], []
    differing = [v.name for v, value in zip(system.parameters, p, strict=True)
                 if float(fmu_vars[v.name].get("start", "nan")) != float(value)]
    notes = []
    if differing:
        notes.append(f"{len(differing)} parameter default(s) of the FMU differ from the model "
                     f"({', '.join(differing[:6])}{', ...' if len(differing) > 6 else ''}); "
                     f"the model's values were set as start values")
    return [], notes


def compare_with_simulation(fmu_path: Path, system: SymbolicSystem, *, duration: float,
                            tolerances: Mapping[str, Tolerance | float],
                            output_interval: float = 0.01,
                            parameters: Mapping[str, float] | None = None,
                            inputs: Mapping[str, float] | None = None,
                            skip_missing: bool = False) -> ComparisonReport:
    """Compare an FMU with the in-process simulation of the system it was exported from.

    Both runs start from the system's start values and use the parameter vector
    ``system.parameter_vector(parameters)``; the FMU receives it as FMPy start values, which also
    exercises the tunable parameters.

    Parameters
    ----------
    fmu_path : Path
        The FMU.
    system : SymbolicSystem
        The reference model.
    duration : float
        Scenario length [s].
    tolerances : mapping
        Output name -> :class:`Tolerance` (or a float, read as ``atol``).
    output_interval : float
        Comparison grid [s].
    parameters : mapping, optional
        Parameter overrides by name (applied to both runs).
    inputs : mapping, optional
        Constant input values by name (default: the inputs' start values), applied to both runs.
    skip_missing : bool
        Skip tolerance entries for outputs the system does not have (instead of raising).

    Returns
    -------
    ComparisonReport

    Raises
    ------
    FmuInputError
        A tolerance or parameter names an unknown variable.
    """
    from flexdesign.simulate import simulate_system

    fmu_path = Path(fmu_path)
    tols = _resolve_tolerances(tolerances)
    output_names = [v.name for v in system.outputs]
    unknown = sorted(set(tols) - set(output_names))
    if unknown and not skip_missing:
        raise FmuInputError(f"tolerances: {system.name} has no outputs {unknown}")
    tols = {k: v for k, v in tols.items() if k in output_names}
    p = system.parameter_vector(parameters)
    u = system.input_vector(inputs)

    problems = validate_fmu_file(fmu_path)
    notes: list[str] = []
    model_name = "?"
    if not problems:
        model_name = model_name_of(fmu_path)
        problems, notes = _compare_interfaces(fmu_path, system, p)
    deviations: dict[str, float] = {}
    allowed: dict[str, float] = {}
    fmu_wall = float("nan")

    start = time.perf_counter()
    t_ref, _, y_ref = simulate_system(system, duration=duration, dt_out=output_interval, p=p,
                                      u=u)
    ref_wall = time.perf_counter() - start

    if not problems:
        start_values = {v.name: float(val) for v, val in zip(system.parameters, p, strict=True)}
        start_values.update({v.name: float(val) for v, val in zip(system.inputs, u, strict=True)})
        try:
            run = simulate_fmu_file(fmu_path, duration=duration, output_interval=output_interval,
                                    start_values=start_values, outputs=output_names)
            fmu_wall = run.wall_time_s
        except FmuSimulationError as exc:
            problems.append(str(exc))
            run = None
        if run is not None:
            reference = {name: y_ref[:, i] for i, name in enumerate(output_names)}
            problems += _compare_signals(t_ref, reference, run, tols, deviations, allowed)
    return ComparisonReport(fmu_path=fmu_path, model_name=model_name, duration=float(duration),
                            problems=tuple(problems), deviations=deviations, allowed=allowed,
                            tolerances={k: str(v) for k, v in tols.items()},
                            fmu_wall_time_s=fmu_wall, reference_wall_time_s=ref_wall,
                            notes=tuple(notes))


def validate_against_simulation(fmu_path: Path, params: Any, *,
                                duration: float = 30.0) -> ComparisonReport:
    """``flexdesign validate-fmu FILE [--config FILE]``: validate and compare with the model.

    The system is chosen by the FMU's ``modelName`` (``closed_loop``, ``plant`` or
    ``controller``, as written by :func:`fmu.export.export_kind`) and built from ``params``.
    The closed loop runs the paper's scenario; the plant and the controller alone run with the
    constant excitation of :func:`fmu.export.kind_excitation`.

    Parameters
    ----------
    fmu_path : Path
        FMU file.
    params
        Parameter set (:func:`flexdesign.params.load_params`).
    duration : float
        Scenario length [s] (the paper's scenario: 30 s).

    Returns
    -------
    ComparisonReport
        Print ``report.summary()``; exit 1 when ``not report.passed``.

    Raises
    ------
    FmuInputError
        If the file is missing, not an FMU, or its model is not one of the project's kinds.
    """
    from flexdesign import closedloop
    from fmu.export import KINDS, kind_excitation

    fmu_path = Path(fmu_path)
    if not (math.isfinite(duration) and duration > 0):
        raise FmuInputError(f"duration: {duration!r} must be finite and > 0")
    problems = validate_fmu_file(fmu_path)
    if problems and not fmu_path.is_file():
        raise FmuInputError(problems[0])
    builders = {kind.replace("-", "_"): builder for kind, builder in KINDS.items()}
    try:
        name = model_name_of(fmu_path)
    except (FmuInputError, ET.ParseError) as exc:
        raise FmuInputError(f"{fmu_path}: cannot read modelDescription.xml ({exc})") from None
    if name not in builders:
        raise FmuInputError(f"{fmu_path}: model {name!r} is not one of {sorted(builders)}")
    system = getattr(closedloop, builders[name])(params)
    kind = next(k for k in KINDS if k.replace("-", "_") == name)
    return compare_with_simulation(fmu_path, system, duration=duration,
                                   tolerances=DEFAULT_TOLERANCES, skip_missing=True,
                                   inputs=kind_excitation(kind, system))
