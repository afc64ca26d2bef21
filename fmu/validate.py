"""Validation of exported FMUs: model description, FMPy simulation, agreement with the model.

* :func:`validate_fmu_file` -- ``fmpy.validation.validate_fmu`` plus a safety check of the
  archive; returns a list of readable problems (empty when valid), never raises for an invalid
  FMU.
* :func:`simulate_fmu_file` -- run an FMU with FMPy (Co-Simulation: the given communication step;
  Model Exchange: CVode or fixed-step Euler) after extracting it safely; FMI errors become
  :class:`~flexdesign.fmu.errors.FmuSimulationError` carrying the FMU's log.
* :func:`compare_run` -- deviations of one FMU run from an in-process
  :class:`~flexdesign.fmu.reference.Reference` at the instants both have.
* :func:`validate_against_simulation` -- what ``flexdesign validate-fmu FILE`` runs, for every
  variant: the FMU says what it is (:data:`flexdesign.fmu.export.METADATA_MEMBER`), the matching in-process
  model is built from the configuration, and the FMU runs through FMPy (Co-Simulation:
  communication steps of 1 ms and 10 ms; Model Exchange: CVode, ``rtol`` :data:`ME_RELATIVE_TOLERANCE`).
* :func:`compare_with_shipped_reference` -- an FMU (e.g. rebuilt from its sources) against the
  reference output it ships, without the Python model.

Tolerances
----------
Each checked output ``y`` passes when ``max|y_fmu - y_ref| <= atol + rtol * max|y_ref|``:

* sampled Co-Simulation (:data:`SAMPLED_CS_TOLERANCES`): every output within ``1e-9`` (+ ``1e-9``
  of its peak) at the sample instants -- the FMU runs the in-process loop's own generated C;
* sampled Model Exchange: the importer integrates the plant (CVode, ``rtol``
  :data:`ME_RELATIVE_TOLERANCE`), so the comparison is with the in-process loop integrated with
  sub-steps 8 times finer (the exact zero-order-hold response to ~1e-8 rad) in two ways.
  End to end (:data:`SAMPLED_ME_TOLERANCES`): ``theta`` and ``e`` within ``1e-5`` rad with ideal
  sensors; with the encoder an integration difference far below its quantum can flip a single
  reading, after which the two loops take different paths (the paper's adaptive law: 2.9e-3
  rad apart after 30 s, 28 quanta; the example user law 3e-6 rad), so end to end they are only
  held within ``1e-2`` rad, a bound on that wander and no judge of the FMU's integration.
  That judge is the replay on the FMU's own samples (:data:`SAMPLED_ME_REPLAY_TOLERANCES`,
  :func:`~flexdesign.fmu.reference.replay_on_states`), which no flip can disturb: the controller
  fed with the sensors' readings of the FMU's plant states gives the FMU's ``u``, ``u_command``,
  ``e`` and readings to rounding, and one period of the plant from each FMU state with the
  FMU's held voltage gives its next ``x_theta`` within ``1e-6`` rad (measured: 2e-8 to 1.3e-7
  rad at the worst period, a friction switch inside it, for the paper's law and the example
  user law) and ``x_theta_dot`` within 1e-3 of its peak -- the integration of one period,
  where the end-to-end runs compare the sum of 30 000;
* continuous timing (:data:`DEFAULT_TOLERANCES`): ``theta`` within ``1e-4`` rad, ``u`` and the
  estimates within ``1e-3`` of their peak (Co-Simulation, :data:`CONTINUOUS_CS_TOLERANCES`:
  ``u`` within 1 % of its peak, see there).
"""

from __future__ import annotations

import io
import json
import math
import tempfile
import time
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from flexdesign.defaults import DURATION_S
from flexdesign.fmu.archive import read_member, safe_extract
from flexdesign.fmu.errors import FmuInputError, FmuSimulationError, ReferenceDiverged
from flexdesign.fmu.inputs import check_input
from flexdesign.fmu.model import U_COMMAND
from flexdesign.fmu.reference import Reference
from flexdesign.schema import did_you_mean, rule_error

__all__ = [
    "CONTINUOUS_CS_TOLERANCES",
    "DEFAULT_TOLERANCES",
    "ESTIMATE_NAMES",
    "ME_REFINEMENT",
    "ME_RELATIVE_TOLERANCE",
    "SAMPLED_CS_TOLERANCES",
    "SAMPLED_ME_REPLAY_TOLERANCES",
    "SAMPLED_ME_TOLERANCES",
    "ComparisonReport",
    "FmuSimulation",
    "RunComparison",
    "Tolerance",
    "compare_run",
    "compare_with_shipped_reference",
    "describe_fmu",
    "fmu_metadata",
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
            check_input(f"tolerance.{name}", getattr(self, name))
        if self.atol == 0 and self.rtol == 0:
            raise rule_error("tolerance", "atol and rtol must not both be 0",
                             error=FmuInputError)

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

#: Continuous timing: FMU (CVode or RK4 sub-steps) against CVODES.
DEFAULT_TOLERANCES: Mapping[str, Tolerance] = {
    "theta": Tolerance(atol=1e-4),
    "e": Tolerance(atol=1e-4),
    "u": Tolerance(atol=1e-6, rtol=1e-3),
    **{name: Tolerance(atol=1e-9, rtol=1e-3) for name in ESTIMATE_NAMES},
}
#: Continuous timing, Co-Simulation: the FMU integrates with fixed RK4 sub-steps, which place the
#: friction's stick-slip switch within a sub-step; the voltage, which feeds the hub velocity back
#: with a high gain, deviates at those instants (0.5 V of 62 V measured), so ``u`` is checked to
#: 1 % of its peak.
CONTINUOUS_CS_TOLERANCES: Mapping[str, Tolerance] = {
    **DEFAULT_TOLERANCES, "u": Tolerance(atol=1e-6, rtol=1e-2)}
_EXACT = Tolerance(atol=1e-9, rtol=1e-9)
#: Sampled timing, Co-Simulation: the in-process loop's own C, up to rounding.
SAMPLED_CS_TOLERANCES: Mapping[str, Tolerance] = {
    name: _EXACT for name in ("theta", "theta_dot", "theta_d", "e", "u", "u_command", "u_applied",
                              "w0pp",
                              "w0pp_dot", "w_tip", "s", "s_hat", "friction", *ESTIMATE_NAMES)}
#: Sampled timing, Model Exchange, end to end: ideal sensors (key ``False``: with the encoder,
#: a bound on the wander a flipped reading starts; the replay judges the FMU).
SAMPLED_ME_TOLERANCES: Mapping[bool, Mapping[str, Tolerance]] = {
    True: {"theta": Tolerance(atol=1e-5), "e": Tolerance(atol=1e-5)},
    False: {"theta": Tolerance(atol=1e-2), "e": Tolerance(atol=1e-2)},
}
#: Sampled timing, Model Exchange closed loop, replayed on the FMU's own samples: the controller
#: to rounding, one period of the plant to the integration error of a period ("(1 period)").
SAMPLED_ME_REPLAY_TOLERANCES: Mapping[str, Tolerance] = {
    **{name: _EXACT for name in ("u", "u_command", "e", "theta_m", "w0pp_m", "s", "s_hat",
                                 *ESTIMATE_NAMES)},
    "x_theta (1 period)": Tolerance(atol=1e-6),
    "x_theta_dot (1 period)": Tolerance(atol=1e-9, rtol=1e-3),
}
#: CVode's relative tolerance in the validation of a Model Exchange FMU (FMPy scales the
#: absolute one by the states' nominals).  1e-6 would take a third less CPU, but with ideal
#: sensors the paper's loop then drifts 8e-5 rad from the in-process one in 2 s and a period's
#: error reaches 1.5e-6 rad.
ME_RELATIVE_TOLERANCE = 1e-8
#: Sub-step refinement of the in-process loop that sampled Model Exchange FMUs are compared with.
ME_REFINEMENT = 8


def validate_fmu_file(path: Path) -> list[str]:
    """Validate an FMU's model description with FMPy.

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


def _model_description(path: Path) -> ET.Element:
    """The root of an FMU's ``modelDescription.xml``.

    Raises
    ------
    FmuInputError
        When the file is no FMU (:func:`~flexdesign.fmu.archive.read_member`) or its model
        description is not well-formed XML (cut short, not XML).
    """
    try:
        return ET.fromstring(read_member(Path(path), "modelDescription.xml"))
    except ET.ParseError as exc:
        raise FmuInputError(f"{path}: its modelDescription.xml is not well-formed XML ({exc}); "
                            f"the FMU is damaged: export it again") from None


def model_name_of(path: Path) -> str:
    """``modelName`` attribute of an FMU's model description."""
    return _model_description(path).get("modelName", "")


def fmu_metadata(path: Path) -> dict[str, Any]:
    """The variant description an FMU of this package ships (:data:`flexdesign.fmu.export.METADATA_MEMBER`).

    Raises
    ------
    FmuInputError
        When the FMU has none (it was not exported by ``flexdesign``) or it is unreadable.
    """
    from flexdesign.fmu.export import METADATA_MEMBER

    try:
        return json.loads(read_member(Path(path), METADATA_MEMBER).decode("utf-8"))
    except FmuInputError as exc:
        raise FmuInputError(f"{path}: not an FMU exported by flexdesign ({exc})") from None
    except ValueError as exc:
        raise FmuInputError(f"{path}: unreadable {METADATA_MEMBER} ({exc})") from None


@dataclass(frozen=True)
class FmuSimulation:
    """Result of :func:`simulate_fmu_file`.

    Attributes
    ----------
    time : ndarray
        Output times [s] (one row per time: after the events at that time).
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
        Output interval [s]; for a Co-Simulation FMU also the communication step.
    start_values : mapping, optional
        Start values by variable name (parameters, inputs, states).
    solver : {"CVode", "Euler"}
        Model Exchange: variable-step CVode (BDF) or fixed-step forward Euler.
    step_size : float, optional
        Euler step [s] (default ``output_interval``, which must be a multiple of it).
    relative_tolerance : float
        CVode relative tolerance (FMPy uses ``rtol * nominal`` as absolute tolerance).
    outputs : sequence of str, optional
        Variables to record (default: all outputs).

    Raises
    ------
    FmuInputError
        Unknown solver, unknown start-value name, bad duration or intervals.
    FmuSimulationError
        When an FMI call fails (e.g. a rejected start value, divergence); ``.messages`` holds
        the FMU's log.
    """
    import fmpy

    check_input("solver", solver)
    check_input("relative_tolerance", relative_tolerance)
    for name, value in (("duration", duration), ("output_interval", output_interval)):
        check_input(name, value)
    if output_interval > duration:
        raise rule_error("output_interval", f"must not exceed duration {duration:g}",
                         output_interval, error=FmuInputError)
    if solver == "Euler" and step_size is not None:
        check_input("step_size", step_size)
    messages: list[str] = []
    with tempfile.TemporaryDirectory(prefix="flexdesign_fmu_run_") as tmp:
        unzipdir = safe_extract(Path(path), Path(tmp))
        md = fmpy.read_model_description(str(unzipdir), validate=False)
        names = {v.name for v in md.modelVariables}
        unknown = sorted(set(start_values or {}) - names) + sorted(set(outputs or ()) - names)
        if unknown:
            raise FmuInputError(f"{Path(path).name}: no variables named {unknown}"
                                f"{did_you_mean(unknown[0], names)}")
        # FMPy's Model Exchange loop takes one solver step per output interval, so a fixed
        # Euler step is obtained by sampling at the step and thinning the result afterwards.
        stride = 1
        fmpy_interval = output_interval
        cs = md.modelExchange is None
        if solver == "Euler" and not cs:
            euler_step = output_interval if step_size is None else step_size
            stride = int(round(output_interval / euler_step))
            if not (euler_step > 0 and stride >= 1
                    and math.isclose(stride * euler_step, output_interval, rel_tol=1e-9)):
                raise rule_error("output_interval", f"must be a multiple of the Euler step "
                                 f"{euler_step:g} (step_size)", output_interval,
                                 error=FmuInputError)
            fmpy_interval = euler_step
        start = time.perf_counter()
        try:
            result = fmpy.simulate_fmu(
                str(unzipdir), start_time=0.0, stop_time=duration,
                fmi_type="CoSimulation" if cs else "ModelExchange", solver=solver,
                step_size=fmpy_interval if solver == "Euler" and not cs else None,
                relative_tolerance=relative_tolerance, output_interval=fmpy_interval,
                start_values=dict(start_values or {}), output=list(outputs) if outputs else None,
                logger=_log_collector(messages), record_events=False)
        except Exception as exc:  # FMPy raises plain Exception / FMICallException
            detail = f"; FMU log: {messages[-1]}" if messages else ""
            raise FmuSimulationError(f"{Path(path).name}: simulation failed: {exc}{detail}",
                                     messages=messages) from exc
        wall = time.perf_counter() - start
    t = np.asarray(result["time"], dtype=float)
    last = np.r_[t[1:] != t[:-1], True]  # after the events at an instant
    result = result[last][::stride]
    signals = {n: np.asarray(result[n], dtype=float) for n in result.dtype.names if n != "time"}
    return FmuSimulation(np.asarray(result["time"], dtype=float), signals, messages, wall)


@dataclass(frozen=True)
class RunComparison:
    """One FMU run against the in-process reference.

    Attributes
    ----------
    label : str
        How the FMU ran (e.g. ``"FMPy Co-Simulation, step 1 ms"``).
    deviations : dict of str to float
        Max abs deviation FMU - in-process per output, at the instants both have.
    allowed : dict of str to float
        Allowed deviation of each checked output.
    tolerances : dict of str to str
        The rule of each checked output (readable).
    problems : tuple of str
        Tolerance violations and failures of this run.
    points : int
        Number of instants compared.
    wall_time_s : float
        Wall-clock time of the FMPy run.
    """

    label: str
    deviations: dict[str, float]
    allowed: dict[str, float]
    tolerances: dict[str, str]
    problems: tuple[str, ...]
    points: int = 0
    wall_time_s: float = float("nan")


def compare_run(run: FmuSimulation, reference: Reference, tolerances: Mapping[str, Tolerance],
                *, label: str) -> RunComparison:
    """Deviations of an FMU run from a reference at the instants both have.

    Outputs the reference lacks are ignored; tolerance entries for outputs absent from either are
    skipped.
    """
    t_ref = reference.time
    idx = np.searchsorted(t_ref, run.time - 1e-9)
    idx = np.minimum(idx, t_ref.size - 1)
    common = np.abs(t_ref[idx] - run.time) <= 1e-9 * np.maximum(1.0, np.abs(run.time))
    problems: list[str] = []
    deviations: dict[str, float] = {}
    allowed: dict[str, float] = {}
    if not common.any():
        problems.append(f"{label}: no instant in common with the reference")
    for name, y_ref in reference.outputs.items():
        if name not in run.signals or not common.any():
            continue
        diff = np.abs(run[name][common] - y_ref[idx[common]])
        deviations[name] = float(np.max(diff)) if np.all(np.isfinite(diff)) else math.inf
        if name in tolerances:
            allowed[name] = tolerances[name].allowed(y_ref[idx[common]])
            if not deviations[name] <= allowed[name]:
                problems.append(f"{label}: {name}: max abs deviation {deviations[name]:.3e} "
                                f"exceeds {allowed[name]:.3e} ({tolerances[name]})")
    if run.time.size and run.time[-1] < t_ref[-1] - 0.5 * (t_ref[1] - t_ref[0]):
        problems.append(f"{label}: FMU run stopped at t = {run.time[-1]:g} s")
    return RunComparison(label, deviations, allowed,
                         {k: str(tolerances[k]) for k in allowed}, tuple(problems),
                         int(np.count_nonzero(common)), run.wall_time_s)


@dataclass(frozen=True)
class ComparisonReport:
    """Outcome of :func:`validate_against_simulation` / :func:`compare_with_shipped_reference`.

    Attributes
    ----------
    fmu_path : Path
        FMU compared.
    model_name : str
        Its ``modelName``.
    variant : str
        FMI version, interface and timing (readable).
    duration : float
        Simulated time [s].
    problems : tuple of str
        Validation problems, simulation failures and tolerance violations; empty when passed.
    runs : tuple of RunComparison
        The FMPy runs and their deviations.
    reference_wall_time_s : float
        Wall-clock time of the in-process run.
    notes : tuple of str
        Remarks that are not problems.
    """

    fmu_path: Path
    model_name: str
    variant: str
    duration: float
    problems: tuple[str, ...]
    runs: tuple[RunComparison, ...] = ()
    reference_wall_time_s: float = float("nan")
    notes: tuple[str, ...] = ()

    @property
    def passed(self) -> bool:
        """True when there is no problem."""
        return not self.problems

    @property
    def deviations(self) -> dict[str, float]:
        """Largest deviation of each output over all runs."""
        out: dict[str, float] = {}
        for run in self.runs:
            for name, dev in run.deviations.items():
                out[name] = max(out.get(name, 0.0), dev)
        return out

    def summary(self) -> str:
        """Multi-line human-readable summary (what ``flexdesign validate-fmu`` prints)."""
        lines = [f"FMU {self.fmu_path} (model {self.model_name}, {self.variant}), "
                 f"{self.duration:g} s scenario: " + ("PASSED" if self.passed else "FAILED")]
        for run in self.runs:
            lines.append(f"  {run.label} ({run.points} instants compared, wall time "
                         f"{run.wall_time_s:.3f} s):")
            width = max([12, *(len(name) for name in run.deviations)])
            lines.append(f"    {'signal':<{width}} {'max |FMU - model|':>18} {'allowed':>12}  rule")
            for name, dev in run.deviations.items():
                if name in run.allowed:
                    mark = "ok" if dev <= run.allowed[name] else "EXCEEDED"
                    lines.append(f"    {name:<{width}} {dev:18.3e} {run.allowed[name]:12.3e}  "
                                 f"{run.tolerances[name]} {mark}")
                else:
                    lines.append(f"    {name:<{width}} {dev:18.3e} {'-':>12}  (not checked)")
        if math.isfinite(self.reference_wall_time_s):
            lines.append(f"  in-process reference: {self.reference_wall_time_s:.3f} s")
        for note in self.notes:
            lines.append(f"  note: {note}")
        for problem in self.problems:
            lines.append(f"  problem: {problem}")
        return "\n".join(lines)


def read_shipped_reference(path: Path) -> Reference:
    """Read the reference output an FMU ships (``flexdesign.fmu.export.REFERENCE_MEMBER``).

    Raises
    ------
    FmuInputError
        If the FMU ships no (readable) reference.
    """
    from flexdesign.fmu.export import REFERENCE_MEMBER

    text = read_member(Path(path), REFERENCE_MEMBER).decode("utf-8")
    header, _, body = text.partition("\n")
    names = header.strip().split(",")
    try:
        data = np.loadtxt(io.StringIO(body), delimiter=",", ndmin=2)
    except ValueError as exc:
        raise FmuInputError(f"{path}: unreadable shipped reference ({exc})") from None
    if data.shape[1] != len(names) or names[0] != "time" or data.shape[0] < 2:
        raise FmuInputError(f"{path}: malformed shipped reference")
    root = _model_description(path)
    inputs = {v.get("name") for v in root.iter() if v.get("causality") == "input"}
    columns = {n: data[:, i] for i, n in enumerate(names) if i > 0}
    return Reference(data[:, 0], {n: float(columns.pop(n)[0]) for n in names if n in inputs},
                     columns)


def _runs_of(meta: Mapping[str, Any], steps: Sequence[float],
             runner: Any = None) -> list[tuple[str, dict]]:
    """The runs of a variant: Co-Simulation at each step (a controller alone only at its
    period), Model Exchange with CVode (FMPy) or the runner's solver."""
    if meta["interface"] == "me":
        # a sampled closed loop at every sample: its replay needs them all
        interval = (float(meta["period"]) if _replayed(meta) else 0.01)
        rtol = f"{ME_RELATIVE_TOLERANCE:.0e}".replace("e-0", "e-")   # 1e-8
        label = (f"FMPy Model Exchange, CVode rtol {rtol}" if runner is None
                 else runner.label("me", interval))
        return [(label, {"output_interval": interval} | (
            {"relative_tolerance": ME_RELATIVE_TOLERANCE} if runner is None else {}))]
    if meta.get("kind") == "controller" and meta.get("timing") == "sampled":
        steps = [meta["period"]]
    return [(f"FMPy Co-Simulation, step {s * 1e3:g} ms" if runner is None
             else runner.label("cs", float(s)), {"output_interval": float(s)}) for s in steps]


def _replayed(meta: Mapping[str, Any]) -> bool:
    """A sampled Model Exchange closed loop: also compared replayed on its own samples."""
    return (meta["interface"] == "me" and meta.get("kind") == "closed-loop"
            and meta.get("timing") == "sampled")


def _tolerances(meta: Mapping[str, Any]) -> Mapping[str, Tolerance]:
    if meta.get("timing") == "continuous" and meta.get("kind") != "plant":
        return CONTINUOUS_CS_TOLERANCES if meta["interface"] == "cs" else DEFAULT_TOLERANCES
    if meta["interface"] == "cs":
        return SAMPLED_CS_TOLERANCES
    return SAMPLED_ME_TOLERANCES[bool(meta.get("ideal", True))]


def _run_all(fmu_path: Path, meta: Mapping[str, Any], reference: Reference,
             start_values: Mapping[str, float], steps: Sequence[float],
             tolerances: Mapping[str, Tolerance] | None,
             runner: Any = None, replay: Any = None) -> tuple[list[RunComparison], list[str]]:
    """Run the FMU as its variant is run and compare; ``replay`` (a sampled Model Exchange
    closed loop): ``(states to record, compare(run, label) -> RunComparison)``."""
    tols = _tolerances(meta) if tolerances is None else tolerances
    duration = float(reference.time[-1])
    runs, problems = [], []
    extra = {}
    if replay is not None:
        extra["outputs"] = [*reference.outputs, *replay[0]]
    for label, kwargs in _runs_of(meta, steps, runner):
        try:
            if runner is None:
                run = simulate_fmu_file(fmu_path, duration=duration, start_values=start_values,
                                        **kwargs, **extra)
            else:
                run = runner(fmu_path, duration=duration, start_values=start_values,
                             interface=meta["interface"], **kwargs, **extra)
        except FmuSimulationError as exc:
            problems.append(f"{label}: {exc}")
            continue
        comparisons = [compare_run(run, reference, tols, label=label)]
        if replay is not None:
            comparisons.append(replay[1](run, label))
        for comparison in comparisons:
            runs.append(comparison)
            problems += comparison.problems
    return runs, problems


def _replay_comparison(run: FmuSimulation, loop: Any, p: np.ndarray, tau_d: float,
                       label: str) -> RunComparison:
    """A sampled Model Exchange closed-loop run against its loop's pieces replayed on the
    run's own samples (:func:`~flexdesign.fmu.reference.replay_on_states`)."""
    from flexdesign.fmu.reference import replay_on_states

    label = f"{label}, replayed on its own samples"
    names = [v.name for v in loop.states[:loop.n_plant]]
    # the rows at the samples (an importer may add rows at state events in between)
    k = np.rint(run.time / loop.period)
    on_grid = np.abs(run.time - k * loop.period) <= 1e-9 * np.maximum(1.0, run.time)
    if not (np.count_nonzero(on_grid) >= 2
            and np.array_equal(k[on_grid], np.arange(np.count_nonzero(on_grid)))):
        return RunComparison(label, {}, {}, {}, (f"{label}: the run does not give every sample "
                                                 f"of {loop.period:g} s",))
    run = FmuSimulation(run.time[on_grid], {n: v[on_grid] for n, v in run.signals.items()},
                        run.log, run.wall_time_s)
    states = np.column_stack([run[n] for n in names])
    replayed = replay_on_states(loop, p, states, run[U_COMMAND.name], tau_d=tau_d)
    pairs = {name: (run[name], y) for name, y in replayed.controller.items() if name in run.signals}
    for name in ("x_theta", "x_theta_dot"):
        i = names.index(name)
        pairs[f"{name} (1 period)"] = (states[1:, i], replayed.plant[:, i])
    deviations, allowed, problems = {}, {}, []
    tols = SAMPLED_ME_REPLAY_TOLERANCES
    for name, (got, expected) in pairs.items():
        diff = np.abs(got - expected)
        deviations[name] = float(np.max(diff)) if np.all(np.isfinite(diff)) else math.inf
        if name in tols:
            allowed[name] = tols[name].allowed(expected)
            if not deviations[name] <= allowed[name]:
                worst = int(np.argmax(np.where(np.isfinite(diff), diff, np.inf)))
                at = run.time[worst + (1 if "(1 period)" in name else 0)]
                problems.append(f"{label}: {name}: max abs deviation {deviations[name]:.3e} at "
                                f"t = {at:.6g} s exceeds {allowed[name]:.3e} ({tols[name]})")
    return RunComparison(label, deviations, allowed, {k: str(tols[k]) for k in allowed},
                         tuple(problems), int(run.time.size), run.wall_time_s)


def compare_with_shipped_reference(fmu_path: Path, *,
                                   tolerances: Mapping[str, Tolerance] | None = None,
                                   steps: Sequence[float] = (1e-3,)) -> ComparisonReport:
    """Compare an FMU with the reference output it ships -- no Python model needed.

    Useful after rebuilding the FMU from its sources on another platform.  The FMU runs with its
    own default parameters and the constant inputs recorded in the reference; tolerances default
    to those of its variant (see the module docstring).
    """
    fmu_path = Path(fmu_path)
    problems = validate_fmu_file(fmu_path)
    if problems:
        return ComparisonReport(fmu_path, "?", "?", 0.0, tuple(problems))
    meta = fmu_metadata(fmu_path)
    reference = read_shipped_reference(fmu_path)
    runs, problems = _run_all(fmu_path, meta, reference, reference.inputs, steps, tolerances)
    return ComparisonReport(fmu_path, model_name_of(fmu_path), _variant_text(meta),
                            float(reference.time[-1]), tuple(problems), tuple(runs),
                            notes=("compared with the reference output shipped in the FMU",))


def _variant_text(meta: Mapping[str, Any]) -> str:
    """E.g. ``FMI 2.0 Co-Simulation, sampled timing``; the plant has no controller, so it has no
    controller timing."""
    interface = "Co-Simulation" if meta.get("interface") == "cs" else "Model Exchange"
    timing = ("plant: no controller, no timing" if meta.get("kind") == "plant"
              else f"{meta.get('timing')} timing")
    return f"FMI {meta.get('fmi_version')}.0 {interface}, {timing}"


def describe_fmu(path: Path) -> str:
    """The variant of an FMU exported by this package, in words (:func:`fmu_metadata`), and
    where its reference ends when its loop diverges."""
    from flexdesign.fmu.export import divergence_note

    meta = fmu_metadata(path)
    diverged = meta.get("reference_divergence")
    if not diverged:
        return _variant_text(meta)
    note = divergence_note(diverged["stop_time"], diverged["time"], diverged["signal"])
    return f"{_variant_text(meta)}; {note[0].lower()}{note[1:].rstrip('.')}"


def _reference_text(record: Mapping[str, Any] | None) -> str:
    if not record:
        return "the paper's (50)-(51)"
    return (f"the file {record.get('file')!r} ({record.get('samples')} samples, table sha256 "
            f"{str(record.get('sha256'))[:12]})")


def _check_reference(fmu_path: Path, meta: Mapping[str, Any], model: Any) -> None:
    """The FMU carries the reference the configuration drives its in-process run with (a file's
    reference is a table inside the FMU, :mod:`flexdesign.fmu.reftable`)."""
    theirs, ours = meta.get("reference"), model.metadata.get("reference")
    if (theirs or {}).get("sha256") != (ours or {}).get("sha256"):
        raise FmuInputError(f"{fmu_path}: the FMU carries the reference {_reference_text(theirs)}, "
                            f"the configuration's is {_reference_text(ours)}: validate it with the "
                            f"configuration and reference file it was exported from, or export it "
                            f"again")


def validate_against_simulation(fmu_path: Path, params: Any, *, duration: float = DURATION_S,
                                steps: Sequence[float] = (1e-3, 1e-2),
                                runner: Any = None) -> ComparisonReport:
    """``flexdesign validate-fmu FILE [--config FILE]``: validate and compare with the model.

    The FMU's metadata names its kind and variant; the matching in-process model is built from
    ``params`` and both run with the parameter values of ``params`` (set as FMU start values)
    and the constant inputs of :func:`flexdesign.fmu.reference.excitation`.

    Parameters
    ----------
    fmu_path : Path
        FMU file.
    params
        Parameter set (:func:`flexdesign.params.load_params`).
    duration : float
        Scenario length [s] (the paper's scenario: 30 s).
    steps : sequence of float
        Communication steps of the Co-Simulation runs [s].
    runner : optional
        Another importer instead of FMPy, e.g. :class:`flexdesign.fmu.fmusim.Fmusim`: called
        as ``runner(path, duration=, output_interval=, start_values=, interface=)`` and
        returning an :class:`FmuSimulation`, with ``runner.label(interface, step)`` naming
        its runs.

    Returns
    -------
    ComparisonReport
        Print ``report.summary()``; exit 1 when ``not report.passed``.

    Raises
    ------
    FmuInputError
        If the file is missing, a directory, not an FMU (or its model description is not
        well-formed XML), not one exported by this package, or exported from another structure
        than ``params`` (naming the keys that differ and both values).
    """
    from flexdesign import closedloop
    from flexdesign.fmu.export import KINDS, kind_model
    from flexdesign.fmu.reference import excitation, sampled_reference, system_reference

    fmu_path = Path(fmu_path)
    check_input("duration", duration)
    problems = validate_fmu_file(fmu_path)
    if problems and not fmu_path.is_file():
        raise FmuInputError(problems[0])
    name = model_name_of(fmu_path)  # first: a damaged model description is said as such
    meta = fmu_metadata(fmu_path)
    if meta.get("kind") not in KINDS:
        raise FmuInputError(f"{fmu_path}: model {name!r} is not one of the project's FMU kinds "
                            f"({', '.join(KINDS)})")
    if meta.get("timing") == "sampled" or meta["kind"] == "plant":  # the key of its sampled loop
        differ = closedloop.structure_difference(meta.get("structure_key", []),
                                                 closedloop.structure_key(params),
                                                 names=("in the FMU", "in the configuration"))
        if differ:
            raise FmuInputError(f"{fmu_path}: the FMU was exported from another structure than "
                                f"the configuration's ({'; '.join(differ)}): export it from this "
                                f"configuration, or validate it with the one it was exported from")
    model, source = kind_model(meta["kind"], params, timing=meta["timing"])
    _check_reference(fmu_path, meta, model)
    notes: list[str] = []
    if problems:
        return ComparisonReport(fmu_path, name, _variant_text(meta), duration, tuple(problems))
    inputs = excitation(meta["kind"], model)
    start = time.perf_counter()
    loop = source
    if isinstance(source, closedloop.SampledLoop):
        if meta["interface"] == "me" and meta["kind"] != "controller":
            loop = closedloop.sampled_loop(params, substeps=source.substeps * ME_REFINEMENT)
            notes.append(f"Model Exchange: compared with the in-process loop integrated with "
                         f"{loop.substeps} RK4 sub-steps per period (the exported structure "
                         f"uses {source.substeps})")
    try:
        if isinstance(source, closedloop.SampledLoop):
            reference = sampled_reference(model, loop, loop.p0, duration=duration,
                                          inputs=inputs, interface=meta["interface"])
        else:
            reference = system_reference(source, duration=duration, interval=0.01,
                                         inputs=inputs)
    except ReferenceDiverged as exc:
        shorter = (f" (--duration below {exc.time:.4g} s compares the part before)"
                   if math.isfinite(exc.time) else "")
        return ComparisonReport(fmu_path, name, _variant_text(meta), duration, (
            f"{exc}; the {duration:g} s scenario cannot be compared: an FMU of this loop "
            f"stops at the divergence with an error status{shorter}",), notes=tuple(notes))
    ref_wall = time.perf_counter() - start
    start_values = {v.name: float(v.value) for v in (*model.parameters, *model.states)}
    start_values |= {v.name: float(v.value) for v in model.discrete_states
                     if v.name in model.settable_discrete}
    start_values |= inputs
    replay = None
    if _replayed(meta):
        replay = ([v.name for v in loop.states[:loop.n_plant]],
                  lambda run, label: _replay_comparison(run, loop, loop.p0,
                                                        inputs.get("tau_d", 0.0), label))
    runs, problems = _run_all(fmu_path, meta, reference, start_values, steps, None, runner,
                              replay)
    return ComparisonReport(fmu_path, name, _variant_text(meta), duration, tuple(problems),
                            tuple(runs), ref_wall, tuple(notes))
