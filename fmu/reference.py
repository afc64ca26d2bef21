"""In-process runs an FMU is compared with: what each FMU variant should output.

* the sampled closed loop: :func:`flexdesign.simulate.simulate` itself (the compiled loop);
* the plant alone and the digital controller alone: the same
  :class:`~flexdesign.closedloop.SampledParts` Functions the loop is composed of, evaluated on the
  sample grid by CasADi (``mapaccum``, no Python per sample);
* continuous-time systems: :func:`flexdesign.simulate.simulate_system` (CVODES).

Each run returns a :class:`Reference` on the grid ``0, h, ..., duration`` as the FMU reports it
at those communication points: a Co-Simulation controller outputs the update of sample k at the
end of its step, i.e. at t_(k+1), so its reference is shifted by one period (zeros before the
first sample).  Inputs are held constant (:func:`excitation`); a reference from a file is not
an input of the FMUs (they carry it, :mod:`flexdesign.fmu.reftable`), and the in-process runs
take it as the sampled simulation does, its samples r_k beside t_k.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import casadi as ca
import numpy as np

from flexdesign.errors import SimulationDiverged
from flexdesign.fmu.errors import FmuInputError, ReferenceDiverged
from flexdesign.fmu.inputs import whole_steps
from flexdesign.fmu.model import U_APPLIED, U_COMMAND, FmuModel, applied_voltage
from flexdesign.system import SymbolicSystem, override_vector

__all__ = ["Reference", "Replay", "excitation", "replay_on_states", "sampled_reference",
           "system_reference", "thin"]


@dataclass(frozen=True)
class Reference:
    """Outputs of an in-process run on a time grid.

    Attributes
    ----------
    time : ndarray
        Grid [s].
    inputs : dict of str to float
        Constant input values of the run.
    outputs : dict of str to ndarray
        Output values at the grid points, by FMU output name.
    divergence : SimulationDiverged or None
        The divergence of a run kept up to it (``until_divergence``; the grid ends before it).
    """

    time: np.ndarray
    inputs: dict[str, float]
    outputs: dict[str, np.ndarray]
    divergence: SimulationDiverged | None = None


def excitation(kind: str, model: FmuModel) -> dict[str, float]:
    """Constant inputs of the reference run and of ``validate-fmu`` for each FMU kind.

    The closed loop runs the paper's scenario with no disturbance.  The plant alone is driven by
    a constant voltage of 1.3 times its breakaway level ``F_C + F_SC``, so that the hub slides
    and the link vibrates; the controller alone sees a constant measured angle of 0.1 rad, small
    constant rates and curvature, so that its integrator, filter and adaptation all move while
    the reference trajectory runs.  With zero inputs both would stay at rest and prove little.
    """
    names = {v.name for v in model.inputs}
    if kind == "plant":
        p = {v.name: float(v.value) for v in model.parameters}
        return {"u": 1.3 * (p["F_C"] + p["F_SC"]), "tau_d": 0.0}
    if kind == "controller":
        values = {"theta": 0.1, "theta_dot": 0.2, "w0pp": 0.01, "w0pp_dot": 0.0,
                  "theta_d": 0.3, "theta_d_dot": 0.1, "theta_d_ddot": 0.0}
        return {k: v for k, v in values.items() if k in names}
    return {v.name: float(v.value) for v in model.inputs}


def thin(reference: Reference, interval: float) -> Reference:
    """The reference on a coarser grid (every ``interval`` seconds)."""
    step = reference.time[1] - reference.time[0]
    stride = int(round(interval / step))
    if stride < 1 or abs(stride * step - interval) > 1e-9 * interval:
        raise FmuInputError(f"interval {interval} is not a multiple of the grid step {step}")
    return Reference(reference.time[::stride].copy(), dict(reference.inputs),
                     {k: v[::stride].copy() for k, v in reference.outputs.items()},
                     reference.divergence)


def _closed_loop(loop, p: np.ndarray, n: int, model: FmuModel, *,
                 until_divergence: bool) -> tuple[dict[str, np.ndarray], SimulationDiverged | None]:
    from flexdesign.simulate import compiled_loop

    names = [v.name for v in loop.signals]
    diverged = None
    try:
        _, out = compiled_loop(loop, chunk=min(1000, n + 1)).run(p, (n + 1) * loop.period)
    except SimulationDiverged as exc:
        duration = n * loop.period
        if not until_divergence:
            raise ReferenceDiverged(f"the in-process run of {duration:g} s diverges: {exc}",
                                    time=exc.time, signal=exc.signal) from None
        # the reference up to the last 10 ms before the divergence
        stride = max(1, int(round(0.01 / loop.period)))
        n = (int(exc.time / loop.period) // stride - 1) * stride
        if n < stride:
            raise ReferenceDiverged(f"the in-process run diverges at once: {exc}",
                                    time=exc.time, signal=exc.signal) from None
        diverged = exc
        _, out = compiled_loop(loop, chunk=min(1000, n + 1)).run(p, (n + 1) * loop.period)
    signals = {name: out[:, names.index(name)] for name in names}
    u = signals["u"]
    d = loop.n_delay
    signals[U_COMMAND.name] = np.concatenate([np.zeros(d), u[:len(u) - d]]) if d else u
    signals[U_APPLIED.name] = _applied(loop, p, signals[U_COMMAND.name])
    return {v.name: signals[v.name] for v in model.outputs}, diverged


def _applied(loop, p: np.ndarray, command: np.ndarray) -> np.ndarray:
    """The voltage at the motor at each sample (after the sample's update) from the held
    command; with a drive lag from the plant states of the loop's own step (``mapaccum``)."""
    n = command.size
    x = ca.SX.sym("x", loop.n_plant)
    h, ps = ca.SX.sym("h"), ca.SX.sym("p", p.size)
    f = ca.Function("applied", [x, h, ps], [applied_voltage(loop.plant, x, h, loop.parameters,
                                                            ps)]).map(n)
    xs = np.zeros((loop.n_plant, n))
    if loop.plant.drive_lag:
        x0 = np.asarray(loop.init(np.array([v.value for v in loop.states]), p)).ravel()
        t = np.arange(n - 1) * loop.period
        steps, _ = loop.step.mapaccum("states", n - 1)(x0, t, np.tile(p[:, None], (1, n - 1)),
                                                        *_input_rows(loop, t))
        xs = np.hstack([x0[:loop.n_plant, None], np.asarray(steps)[:loop.n_plant]])
    return np.asarray(f(xs, command[None, :], np.tile(p[:, None], (1, n)))).ravel()


def _input_rows(loop, t: np.ndarray) -> tuple[np.ndarray, ...]:
    """The loop's per-sample inputs r_k at the sample times ``t`` as CasADi columns (a file's
    reference: the in-process samples, which the FMU carries as a table), none without."""
    return (loop.input_rows(t).T,) if loop.inputs else ()


def _update_args(loop) -> tuple[list[ca.SX], list[ca.SX]]:
    """Symbols of the controller update's arguments after (y, z): t_k and, with per-sample
    inputs, r_k (``update(y, z, t_k, p, r_k)``)."""
    t_k = ca.SX.sym("t_k")
    r_k = [ca.SX.sym("r_k", len(loop.inputs))] if loop.inputs else []
    return [t_k], r_k


def _accumulate(body: ca.Function, x0: np.ndarray, rows: np.ndarray, n: int) -> np.ndarray:
    """Evaluate ``body(x, row) -> (x_next, y)`` over n samples; returns y (n, ny)."""
    acc = body.mapaccum("acc", n)
    _, ys = acc(x0, rows)
    return np.asarray(ys).T


def _plant(loop, p: np.ndarray, n: int, u: float, tau_d: float) -> dict[str, np.ndarray]:
    from flexdesign.closedloop import MEASURED

    parts = loop.parts
    x = ca.SX.sym("x", loop.n_plant)
    k = ca.SX.sym("k")
    x_next = x
    for _ in range(loop.substeps):
        x_next = parts.substep(x_next, u, tau_d, p, loop.period / loop.substeps)
    psig = parts.plant_signals(x, u, tau_d, p)
    y = ca.vertcat(parts.measure(x, p), psig[3], psig[4],
                   applied_voltage(loop.plant, x, u, loop.parameters, p))
    body = ca.Function("plant_period", [x, k], [x_next, y])
    x0 = np.array([v.value for v in loop.states[:loop.n_plant]])
    ys = _accumulate(body, x0, np.zeros((1, n)), n)
    names = [v.name for v in MEASURED] + ["w_tip", "friction", U_APPLIED.name]
    return {name: ys[:, i] for i, name in enumerate(names)}


def _controller(loop, p: np.ndarray, n: int, y: np.ndarray,
                model: FmuModel) -> dict[str, np.ndarray]:
    parts = loop.parts
    z = ca.SX.sym("z", len(loop.states) - loop.n_plant)
    (t_k,), r_k = _update_args(loop)
    z_next, u_applied, csig = parts.update(y, z, t_k, p, *r_k)
    body = ca.Function("controller_sample", [z, ca.vertcat(t_k, *r_k)],
                       [z_next, ca.vertcat(csig, u_applied)])
    z0 = np.asarray(parts.start(y, np.array([v.value for v in loop.states[loop.n_plant:]]),
                                p)).ravel()
    t = np.arange(n) * loop.period
    ys = _accumulate(body, z0, np.vstack([t[None, :], *_input_rows(loop, t)]), n)
    names = list(loop.controller_signals) + [U_COMMAND.name]
    out = {name: ys[:, i] for i, name in enumerate(names)}
    return {v.name: out[v.name] for v in model.outputs}


def sampled_reference(model: FmuModel, loop, p: np.ndarray, *, duration: float,
                      inputs: Mapping[str, float], interface: str,
                      until_divergence: bool = False) -> Reference:
    """In-process run of a sampled model's kind (``model.metadata["kind"]``).

    Parameters
    ----------
    model : FmuModel
        The FMU's model (outputs, kind).
    loop : SampledLoop
        The sampled loop of the same structure.
    p : ndarray
        Parameter vector of ``loop`` (order of ``loop.parameters``).
    duration : float
        Length [s] (a multiple of the period); the grid is ``0, h, ..., duration``.
    inputs : mapping
        Constant inputs by name (:func:`excitation`).
    interface : {"cs", "me"}
        The FMU's interface (the timing of a controller's outputs depends on it).
    until_divergence : bool
        A closed loop that diverges before ``duration``: keep its run up to the last 10 ms
        before the divergence (``Reference.divergence`` says where) instead of raising.

    Raises
    ------
    ReferenceDiverged
        The closed loop diverges before ``duration`` (and ``until_divergence`` is false), or at
        once.
    """
    kind = model.metadata.get("kind")
    n = whole_steps(duration, loop.period, of="the sampling period")
    unknown = sorted(set(inputs) - {v.name for v in model.inputs})
    if unknown:
        raise FmuInputError(f"inputs: {model.identifier} has no inputs {unknown}")
    values = {v.name: float(inputs.get(v.name, v.value)) for v in model.inputs}
    diverged = None
    if kind == "closed-loop":
        if values.get("tau_d", 0.0) != 0.0:
            raise FmuInputError("inputs.tau_d: the in-process loop runs without disturbance")
        outputs, diverged = _closed_loop(loop, p, n, model, until_divergence=until_divergence)
        n = len(outputs["theta"]) - 1   # shorter when the loop diverges
    elif kind == "plant":
        outputs = _plant(loop, p, n + 1, values["u"], values["tau_d"])
    elif kind == "controller":
        y = np.array([values[v.name] for v in model.inputs])
        outputs = _controller(loop, p, n + 1, y, model)
        if interface == "cs":  # the update of t_k is an output at the end of its step
            outputs = {k: np.concatenate([[0.0], v[:-1]]) for k, v in outputs.items()}
    else:
        raise FmuInputError(f"{model.identifier}: not a sampled kind ({kind!r})")
    return Reference(np.arange(n + 1) * loop.period, values, outputs,
                     diverged)


@dataclass(frozen=True)
class Replay:
    """The in-process pieces of a sampled loop evaluated on an FMU's own run
    (:func:`replay_on_states`).

    Attributes
    ----------
    controller : dict of str to ndarray
        The digital controller's signals at samples 0..n (``loop.controller_signals`` and
        ``u_command``), fed with what the sensors read from the FMU's plant states.
    plant : ndarray
        (n, n_plant): the plant states at samples 1..n, each integrated over one period from
        the FMU's state at the sample before, with the voltage the FMU held over it.
    """

    controller: dict[str, np.ndarray]
    plant: np.ndarray


def replay_on_states(loop, p: np.ndarray, states: np.ndarray, command: np.ndarray, *,
                     tau_d: float = 0.0) -> Replay:
    """Replay a sampled loop's pieces on a Model Exchange FMU's own samples.

    A Model Exchange FMU's importer integrates the plant, so its run and the in-process loop
    drift apart by the integration error, and with the encoder a reading that a drift moves
    across a quantum changes the controller's path: an end-to-end comparison can only be as
    tight as that wander.  Fed with the FMU's own plant states at the samples instead, the
    controller must give the FMU's voltage to rounding, and one period of the plant from the
    FMU's state with the FMU's held voltage must give the FMU's next state to the importer's
    integration error over one period.

    Parameters
    ----------
    loop : SampledLoop
        The loop of the FMU's structure (with the sub-steps to integrate the plant with).
    p : ndarray
        Its parameter vector.
    states : ndarray
        (n + 1, n_plant): the FMU's plant states at samples 0..n.
    command : ndarray
        (n + 1,): the voltage the FMU held after each sample (``u_command``).
    """
    parts = loop.parts
    n = states.shape[0] - 1
    if states.shape != (n + 1, loop.n_plant) or command.shape != (n + 1,) or n < 1:
        raise FmuInputError(f"replay: states of shape {states.shape} and commands of shape "
                            f"{command.shape} for {loop.n_plant} plant states")
    # the controller on the sensors' readings of the FMU's states
    z = ca.SX.sym("z", len(loop.states) - loop.n_plant)
    y = ca.SX.sym("y", parts.measure.size1_out(0))
    (t_k,), r_k = _update_args(loop)
    z_next, held, csig = parts.update(y, z, t_k, p, *r_k)
    body = ca.Function("replayed_sample", [z, ca.vertcat(y, t_k, *r_k)],
                       [z_next, ca.vertcat(csig, held)])
    x = ca.SX.sym("x", loop.n_plant)
    read = ca.Function("read", [x], [parts.measure(x, p)]).map(n + 1)
    ys = np.asarray(read(states.T))
    z_start = np.array([v.value for v in loop.states[loop.n_plant:]])
    z0 = np.asarray(parts.start(ys[:, 0], z_start, p)).ravel()
    t = np.arange(n + 1) * loop.period
    rows = np.vstack([ys, t, *_input_rows(loop, t)])
    out = _accumulate(body, z0, rows, n + 1)
    names = list(loop.controller_signals) + [U_COMMAND.name]
    controller = {name: out[:, i] for i, name in enumerate(names)}
    # one period of the plant from each FMU state, with the voltage the FMU held over it
    u = ca.SX.sym("u")
    x_next = x
    for _ in range(loop.substeps):
        x_next = parts.substep(x_next, u, tau_d, p, loop.period / loop.substeps)
    period = ca.Function("plant_period", [x, u], [x_next]).map(n)
    plant = np.asarray(period(states[:-1].T, command[None, :-1])).T
    return Replay(controller, plant)


def system_reference(system: SymbolicSystem, *, duration: float, interval: float,
                     inputs: Mapping[str, float] | None = None,
                     p: np.ndarray | None = None) -> Reference:
    """CVODES run of a continuous-time system with constant inputs.

    Raises
    ------
    ReferenceDiverged
        The run fails or an output leaves :data:`flexdesign.simulate.BOUNDS` before ``duration``.
    """
    from flexdesign.simulate import check_bounds, simulate_system

    u = override_vector(system.inputs, inputs, label="inputs")
    try:
        t, _, y = simulate_system(system, duration=duration, dt_out=interval, u=u, p=p)
    except RuntimeError as exc:
        raise ReferenceDiverged(f"{system.name}: the in-process run of {duration:g} s failed: "
                                f"{exc}", time=math.nan, signal="state") from None
    outputs = {v.name: y[:, i] for i, v in enumerate(system.outputs)}
    try:
        check_bounds(t, outputs)
    except SimulationDiverged as exc:
        raise ReferenceDiverged(f"the in-process run of {duration:g} s diverges: {exc}",
                                time=exc.time, signal=exc.signal) from None
    return Reference(t, {v.name: float(x) for v, x in zip(system.inputs, u, strict=True)}, outputs)
