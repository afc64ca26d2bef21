"""Co-simulation masters for the plant and controller FMUs.

Co-Simulation FMUs (the default export, FMI 2.0 or 3.0): :func:`run_cs_master` steps any set of
CS FMUs wired by a list of :class:`Connection` on a fixed communication grid ``t_k = k h``, in
one of two orders:

* ``"gauss-seidel"``: the components step one after the other in ``sequence``; a component's
  inputs take the outputs of those already stepped in this round (at ``t_(k+1)``), the others'
  at ``t_k``;
* ``"jacobi"``: every component's inputs take the outputs at ``t_k``, then all step.

With the sampled controller, whose outputs after the step from ``t_k`` are the update computed
from its inputs at ``t_k`` (no direct feedthrough), Gauss-Seidel with the controller first
reproduces the in-process loop with the controller's own ``sensors.computation_delay`` d, and
Jacobi the loop with delay d + 1 (the plant sees the voltage one step later).
:data:`PLANT_CONTROLLER` is the wiring of the project's pair (also written to the SSP) and
:func:`cosimulate` runs it.

Model Exchange FMUs (continuous timing): :func:`run_master` integrates a plant and a controller
with a classical fourth-order Runge-Kutta scheme with a fixed step in which the coupling signals
are exchanged at **every stage**; signals are wired by name and every other input must be given
by the ``sources`` callable (reference trajectory, disturbance).  The plant outputs fed to the
controller must not depend directly on the plant inputs the controller drives (checked from the
``ModelStructure``), so there is no algebraic loop.  :func:`cosimulate_continuous` is the
project's set-up with the reference trajectory of :mod:`flexdesign.trajectory`.
"""

from __future__ import annotations

import contextlib
import ctypes
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from flexdesign.fmu.archive import safe_extract
from flexdesign.fmu.errors import FmuInputError, FmuSimulationError
from flexdesign.fmu.inputs import ORDERS, check_input, whole_steps
from flexdesign.fmu.instance import CoSimulationInstance, ModelExchangeInstance
from flexdesign.schema import did_you_mean, rule_error

__all__ = ["ORDERS", "PLANT_CONTROLLER", "Connection", "CosimResult", "cosimulate",
           "cosimulate_continuous", "run_cs_master", "run_master"]

# ORDERS (in which run_cs_master steps the components): flexdesign.fmu.inputs's, re-exported.


@dataclass(frozen=True)
class Connection:
    """Output ``output`` of component ``source`` drives input ``input`` of ``target``."""

    source: str
    output: str
    target: str
    input: str


#: Wiring of the project's plant and controller Co-Simulation FMUs: the true signals the
#: controller's sensors read, and the voltage it applies to the motor.
PLANT_CONTROLLER: tuple[Connection, ...] = (
    Connection("plant", "theta", "controller", "theta"),
    Connection("plant", "theta_dot", "controller", "theta_dot"),
    Connection("plant", "w0pp", "controller", "w0pp"),
    Connection("plant", "w0pp_dot", "controller", "w0pp_dot"),
    Connection("controller", "u_command", "plant", "u"),
)

#: ``sources(t) -> {input name: values}``, vectorised over an array of times.
Sources = Callable[[np.ndarray], Mapping[str, np.ndarray]]


@dataclass(frozen=True)
class CosimResult:
    """Result of :func:`run_master`.

    Attributes
    ----------
    time : ndarray
        Communication points 0, h, ..., duration [s].
    signals : dict of str to ndarray
        Outputs of both FMUs and the source signals, by name (plant outputs first; a controller
        output of the same name as a plant output is stored as ``"controller.<name>"``).
    step : float
        Fixed step h [s].
    wall_time_s : float
        Wall-clock time of the integration loop.
    """

    time: np.ndarray
    signals: dict[str, np.ndarray]
    step: float
    wall_time_s: float

    def __getitem__(self, name: str) -> np.ndarray:
        return self.signals[name]


@contextlib.contextmanager
def _instances(log: list[str]):
    """A list to put opened instances in; they are freed (last first) on leaving, and an FMI
    error becomes :class:`FmuSimulationError` with the FMUs' log."""
    from fmpy.fmi1 import FMICallException

    opened: list = []
    try:
        yield opened
    except FMICallException as exc:
        detail = f"; FMU log: {log[-1]}" if log else ""
        raise FmuSimulationError(f"co-simulation failed: {exc}{detail}", messages=log) from exc
    finally:
        for inst in reversed(opened):
            inst.free()


def run_master(plant_fmu: Path, controller_fmu: Path, *, sources: Sources, duration: float,
               step: float, plant_start_values: Mapping[str, float] | None = None,
               controller_start_values: Mapping[str, float] | None = None) -> CosimResult:
    """Couple a plant and a controller Model Exchange FMU with a fixed-step RK4 master.

    Parameters
    ----------
    plant_fmu, controller_fmu : Path
        The two FMUs (extracted safely to a private temporary directory).
    sources : callable
        ``sources(t)`` returns, for an array of times, the values of every input not wired to
        the other FMU.
    duration : float
        Simulated time [s]; must be a multiple of ``step``.
    step : float
        Fixed step h [s].
    plant_start_values, controller_start_values : mapping, optional
        Start values (parameters, states) by name.

    Returns
    -------
    CosimResult

    Raises
    ------
    FmuInputError
        Bad step/duration, an input that is neither wired nor given by ``sources``, or an
        algebraic loop between the two FMUs.
    FmuSimulationError
        When an FMI call fails (``.messages`` holds the FMUs' logs).
    """

    n = whole_steps(duration, step)
    log: list[str] = []
    with tempfile.TemporaryDirectory(prefix="flexdesign_cosim_") as tmp:
        plant_dir = safe_extract(Path(plant_fmu), Path(tmp) / "plant")
        ctrl_dir = safe_extract(Path(controller_fmu), Path(tmp) / "controller")
        with _instances(log) as instances:
            plant = ModelExchangeInstance(plant_dir, "plant", plant_start_values, log)
            instances.append(plant)
            ctrl = ModelExchangeInstance(ctrl_dir, "controller", controller_start_values, log)
            instances.append(ctrl)
            return _integrate(plant, ctrl, sources, n, step, log)


def _integrate(plant: ModelExchangeInstance, ctrl: ModelExchangeInstance, sources: Sources,
               n: int, h: float, log: list[str]) -> CosimResult:
    c_from_p = [name for name in ctrl.inputs if name in plant.outputs]
    p_from_c = [name for name in plant.inputs if name in ctrl.outputs]
    c_external = [name for name in ctrl.inputs if name not in c_from_p]
    p_external = [name for name in plant.inputs if name not in p_from_c]
    for name in c_from_p:
        loop = plant.direct_dependencies(name) & set(p_from_c)
        if loop:
            raise FmuInputError(f"algebraic loop: plant output {name} depends directly on "
                                f"{sorted(loop)}, which the controller drives")

    # Sources on the half-step grid t_k and t_k + h/2 (all RK4 stage times).
    half_grid = np.arange(2 * n + 1) * (h / 2)
    src = {k: np.asarray(v, dtype=float).ravel() for k, v in sources(half_grid).items()}
    missing = sorted(set(c_external + p_external) - set(src))
    if missing:
        raise FmuInputError(f"inputs {missing} are neither wired nor given by sources")

    yp_names = list(plant.outputs)
    yc_names = list(ctrl.outputs)
    vr_yp, buf_yp = plant.references(yp_names), (ctypes.c_double * len(yp_names))()
    vr_yc, buf_yc = ctrl.references(yc_names), (ctypes.c_double * len(yc_names))()
    vr_uc = ctrl.references(c_from_p + c_external)
    buf_uc = (ctypes.c_double * len(vr_uc))()
    vr_up = plant.references(p_from_c + p_external)
    buf_up = (ctypes.c_double * len(vr_up))()
    idx_yp = [yp_names.index(name) for name in c_from_p]
    idx_yc = [yc_names.index(name) for name in p_from_c]
    n_cp, n_pc = len(c_from_p), len(p_from_c)

    def stage(j: int, xp: np.ndarray, xc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t = j * (h / 2)
        plant.set_time_and_states(t, xp)
        plant.get(vr_yp, buf_yp)
        for i, k in enumerate(idx_yp):
            buf_uc[i] = buf_yp[k]
        for i, name in enumerate(c_external):
            buf_uc[n_cp + i] = src[name][j]
        ctrl.set_time_and_states(t, xc)
        if len(buf_uc):
            ctrl.set(vr_uc, buf_uc)
        ctrl.get(vr_yc, buf_yc)
        for i, k in enumerate(idx_yc):
            buf_up[i] = buf_yc[k]
        for i, name in enumerate(p_external):
            buf_up[n_pc + i] = src[name][j]
        if len(buf_up):
            plant.set(vr_up, buf_up)
        return plant.derivatives(), ctrl.derivatives()

    xp, xc = plant.states(), ctrl.states()
    rec_p = np.empty((n + 1, len(yp_names)))
    rec_c = np.empty((n + 1, len(yc_names)))
    start = time.perf_counter()
    for k in range(n + 1):
        j = 2 * k
        k1p, k1c = stage(j, xp, xc)
        # The first stage evaluated both FMUs' outputs at (t_k, x_k): record them.
        rec_p[k] = buf_yp[:]
        rec_c[k] = buf_yc[:]
        if k == n:
            break
        k2p, k2c = stage(j + 1, xp + (h / 2) * k1p, xc + (h / 2) * k1c)
        k3p, k3c = stage(j + 1, xp + (h / 2) * k2p, xc + (h / 2) * k2c)
        k4p, k4c = stage(j + 2, xp + h * k3p, xc + h * k3c)
        xp = xp + (h / 6) * (k1p + 2 * k2p + 2 * k3p + k4p)
        xc = xc + (h / 6) * (k1c + 2 * k2c + 2 * k3c + k4c)
    wall = time.perf_counter() - start

    signals: dict[str, np.ndarray] = {name: rec_p[:, i] for i, name in enumerate(yp_names)}
    for i, name in enumerate(yc_names):
        signals["controller." + name if name in signals else name] = rec_c[:, i]
    for name, values in src.items():
        signals.setdefault(name, values[::2].copy())
    return CosimResult(time=np.arange(n + 1) * h, signals=signals, step=h, wall_time_s=wall)


def cosimulate_continuous(plant_fmu: Path, controller_fmu: Path, params: Any, *,
                          duration: float, step: float = 1e-3,
                          disturbance: Callable[[np.ndarray], np.ndarray] | None = None,
                          plant_start_values: Mapping[str, float] | None = None,
                          controller_start_values: Mapping[str, float] | None = None
                          ) -> CosimResult:
    """Plant FMU + continuous-time controller FMU (Model Exchange) + the configuration's
    reference (the paper's (50)-(51), or a file's with ``[trajectory] kind = "file"``: the
    continuous loop's interpolation of it), through the RK4 master :func:`run_master`.

    Parameters
    ----------
    plant_fmu, controller_fmu : Path
        FMI 3.0 Model Exchange FMUs exported with ``export_kind("plant", ...)`` and
        ``export_kind("controller", ..., timing="continuous")``.
    params
        Parameter set; supplies the reference (:func:`flexdesign.trajectory.reference`, or
        :func:`flexdesign.inputsignals.file_reference`).
    duration : float
        Simulated time [s].
    step : float
        Fixed RK4 step [s].
    disturbance : callable, optional
        ``tau_d(t)`` [V], vectorised over an array of times; zero when omitted.
    plant_start_values, controller_start_values : mapping, optional
        Start values by name, e.g. a changed gain.

    Returns
    -------
    CosimResult
        Signals include ``theta``, ``u``, ``e``, the references and ``tau_d``.
    """
    from flexdesign.inputsignals import file_reference
    from flexdesign.trajectory import reference

    traj = params.trajectory
    signal = (file_reference(traj, period=params.sensors.period) if traj.kind == "file"
              else lambda t: reference(traj, t))

    def sources(t: np.ndarray) -> dict[str, np.ndarray]:
        theta_d, theta_d_dot, theta_d_ddot = signal(t)
        tau_d = np.zeros_like(t) if disturbance is None else np.asarray(disturbance(t), float)
        return {"theta_d": theta_d, "theta_d_dot": theta_d_dot, "theta_d_ddot": theta_d_ddot,
                "tau_d": tau_d}

    return run_master(plant_fmu, controller_fmu, sources=sources, duration=duration, step=step,
                      plant_start_values=plant_start_values,
                      controller_start_values=controller_start_values)


def run_cs_master(components: Mapping[str, Path], connections: Sequence[Connection], *,
                  duration: float, step: float, order: str = "gauss-seidel",
                  sequence: Sequence[str] | None = None,
                  start_values: Mapping[str, Mapping[str, float]] | None = None) -> CosimResult:
    """Step Co-Simulation FMUs wired by ``connections`` on the grid ``t_k = k * step``.

    Parameters
    ----------
    components : mapping
        Component name -> FMU file (FMI 2.0 or 3.0 Co-Simulation; extracted safely).
    connections : sequence of Connection
        The wiring; inputs that no connection drives keep their start values.
    duration : float
        Simulated time [s]; must be a multiple of ``step``.
    step : float
        Communication step [s].
    order : {"gauss-seidel", "jacobi"}
        See the module docstring.
    sequence : sequence of str, optional
        Order of the components for Gauss-Seidel (default: the order of ``components``).
    start_values : mapping, optional
        Component name -> start values by variable name.

    Returns
    -------
    CosimResult
        ``signals`` holds every output of every component as ``"component.output"``, at the
        communication points ``0, step, ..., duration``.

    Raises
    ------
    FmuInputError
        Bad step, duration, order, or a connection naming an unknown component or variable.
    FmuSimulationError
        When an FMI call fails (``.messages`` holds the FMUs' logs).
    """

    check_input("order", order)
    n = whole_steps(duration, step)
    sequence = list(sequence or components)
    if sorted(sequence) != sorted(components):
        raise rule_error("sequence", f"must name each of {sorted(components)} once", sequence,
                         error=FmuInputError)
    for c in connections:
        for name in (c.source, c.target):
            if name not in components:
                raise FmuInputError(f"connection {c}: no component {name!r}"
                                    f"{did_you_mean(name, components)}")
    log: list[str] = []
    with tempfile.TemporaryDirectory(prefix="flexdesign_cosim_") as tmp:
        with _instances(log) as opened:
            instances: dict[str, CoSimulationInstance] = {}
            for name in sequence:
                unzipdir = safe_extract(Path(components[name]), Path(tmp) / name)
                instances[name] = CoSimulationInstance(unzipdir, name,
                                                       (start_values or {}).get(name), log)
                opened.append(instances[name])
            return _step_all(instances, sequence, connections, n, step, order)


def _step_all(instances: Mapping[str, CoSimulationInstance], sequence: Sequence[str],
              connections: Sequence[Connection], n: int, h: float, order: str) -> CosimResult:
    outs = {name: inst.outputs for name, inst in instances.items()}
    out_vr = {name: inst.references(outs[name]) for name, inst in instances.items()}
    out_buf = {name: (ctypes.c_double * len(outs[name]))() for name in instances}
    wiring: dict[str, list[tuple[str, int]]] = {name: [] for name in instances}
    in_names: dict[str, list[str]] = {name: [] for name in instances}
    for c in connections:
        if c.output not in outs[c.source]:
            raise FmuInputError(f"connection {c}: {c.source} has no output {c.output!r}"
                                f"{did_you_mean(c.output, outs[c.source])}")
        if c.input not in instances[c.target].inputs:
            raise FmuInputError(f"connection {c}: {c.target} has no input {c.input!r}"
                                f"{did_you_mean(c.input, instances[c.target].inputs)}")
        wiring[c.target].append((c.source, outs[c.source].index(c.output)))
        in_names[c.target].append(c.input)
    in_vr = {name: instances[name].references(in_names[name]) for name in instances}
    in_buf = {name: (ctypes.c_double * len(in_names[name]))() for name in instances}
    records = {name: np.empty((n + 1, len(outs[name]))) for name in instances}

    def read(name: str, k: int) -> None:
        instances[name].get(out_vr[name], out_buf[name])
        records[name][k] = out_buf[name][:]

    def feed(name: str) -> None:
        buf = in_buf[name]
        for j, (src, idx) in enumerate(wiring[name]):
            buf[j] = out_buf[src][idx]
        if len(buf):
            instances[name].set(in_vr[name], buf)

    for name in sequence:
        read(name, 0)
    start = time.perf_counter()
    for k in range(n):
        t = k * h
        if order == "jacobi":
            for name in sequence:
                feed(name)
            for name in sequence:
                instances[name].do_step(t, h)
            for name in sequence:
                read(name, k + 1)
        else:
            for name in sequence:
                feed(name)
                instances[name].do_step(t, h)
                read(name, k + 1)
    wall = time.perf_counter() - start
    signals = {f"{name}.{out}": records[name][:, i] for name in sequence
               for i, out in enumerate(outs[name])}
    return CosimResult(time=np.arange(n + 1) * h, signals=signals, step=h, wall_time_s=wall)


def cosimulate(plant_fmu: Path, controller_fmu: Path, *, duration: float, step: float = 1e-3,
               order: str = "gauss-seidel",
               plant_start_values: Mapping[str, float] | None = None,
               controller_start_values: Mapping[str, float] | None = None) -> CosimResult:
    """The project's plant and sampled controller Co-Simulation FMUs, wired by
    :data:`PLANT_CONTROLLER`, the controller stepped first under Gauss-Seidel.

    Returns
    -------
    CosimResult
        Signals by plain output name (the plant's and the controller's outputs do not clash).
    """
    result = run_cs_master({"controller": controller_fmu, "plant": plant_fmu}, PLANT_CONTROLLER,
                           duration=duration, step=step, order=order,
                           start_values={"plant": dict(plant_start_values or {}),
                                         "controller": dict(controller_start_values or {})})
    signals = {key.split(".", 1)[1]: value for key, value in result.signals.items()}
    return CosimResult(result.time, signals, result.step, result.wall_time_s)
