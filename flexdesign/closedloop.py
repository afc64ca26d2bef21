"""The plant, the controller and the closed loop as CasADi expressions: built once, reused everywhere.

- :func:`plant_system` - voltage and disturbance torque in, hub and strain signals out.
- :func:`controller_system` - continuous-time controller: measurements and reference in, voltage out.
- :func:`closed_loop_system` - plant + continuous controller + reference trajectory (ideal sensors).
- :func:`sampled_loop` - one controller sample of the digital loop as a ``casadi.Function``: sensors
  (with the strain-gauge noise generator), control law, zero-order hold, plant integrated over the
  sampling period with RK4 sub-steps; the blocks are composed in the order of
  :mod:`flexdesign.sampling`, which the linear sampled model
  (:func:`flexdesign.analysis.linearize.discretise`) composes as well.
- :func:`structure_key` / :func:`parameter_values` - what fixes the expressions, and the value of
  every parameter symbol for a parameter set: loops of equal structure are built once and serve
  any values.
- :func:`loop_names` / :func:`loop_law` - every name of the loop's tables (plant, drive, sensors,
  trajectory, shaper, the loop's signals and inputs), over every structure: the names a law must
  not take, derived from the tables; the law of a parameter set, refused when it takes one.
- :func:`plant_jacobians` / :func:`dwell_model` / :func:`design_context` - the plant's Jacobians
  (built once per plant structure; the linearisation of :mod:`flexdesign.analysis.linearize` uses
  them), the plant linearised at the dwell, and the :class:`~flexdesign.controllers.DesignContext`
  a law's design step receives: the laws sit below this module and never import it, so the model
  a design step needs is passed to it here (``docs/architecture.md``).

What comes from outside the loop at each sample besides t_k -- a file's reference
(``[trajectory] kind = "file"``) and the voltage signal of an open-loop run (a law with
``voltage_input``, :mod:`flexdesign.controllers.open_loop`) -- is a per-sample input ``r_k`` of
the sampled step (:func:`sample_input_variables`; :mod:`flexdesign.inputsignals` samples it), and
an expression of time in the continuous loop; with neither, the step is ``(X, t_k, p)`` and
computes (50)-(51) from t_k as before.

All four use the same expression builders (:meth:`flexdesign.plant.Plant.equations`, the control
law's :meth:`~flexdesign.controllers.Law.equations`,
:func:`flexdesign.trajectory.reference_expressions`), and every parameter is a symbol, so
simulation, linearisation (``analysis``) and FMU export (``fmu``) work on the same equations and
can change parameters without rebuilding.

The law is the one the parameter set names (``[controller] law``) unless ``controller`` names
another law with the same keys (the paper's law and its baselines).  Its designed parameters come
from its design step on the parameter set, except those given as ``design`` (by key: a design
held fixed, e.g. the nominal one of a study, :mod:`flexdesign.design`).  With a drive voltage
limit the law's anti-windup (:meth:`~flexdesign.controllers.Law.limited`) sees the limited
voltage.  A continuous-time law's state is integrated over a sampling period with the
forward-Euler rule; a discrete-time law's update is used as it stands (it has no continuous-time
closed loop).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from functools import partial
from math import pi
from typing import Any

import casadi as ca
import numpy as np

from .cache import LruCache, memoize
from .controllers import DesignContext, Inputs, Law, LawError, Outputs, law_config, law_for
from .controllers.base import RESERVED, DesignModel, column
from .errors import ParameterError
from .inputsignals import FileReference, VoltageSignal, file_reference
from .params import ParameterSet, TrajectoryParams, field_info, load_preset
from .plant import Plant, build_plant
from .sampling import controller_sample, loop_sample
from .schema import MAX_MODES
from .sensors import (
    RNG_STATES,
    measure,
    quantise,
    rig_calibration_variables,
    rig_reading_variables,
    rig_signals,
    rng_normal,
    rng_seed_state,
    rng_state_variables,
    sensor_parameter_variables,
    sensor_state_variables,
)
from .shaping import IMPULSES
from .structure import (
    default_substeps,
    key_difference,
    structure_difference,
    structure_key,
)
from .system import SymbolicSystem, Variable
from .trajectory import shaped_reference_expressions, trajectory_shaper

__all__ = [
    "COMMON_SIGNALS",
    "PLANT_SIGNALS",
    "MEASURED_SIGNALS",
    "MEASURED",
    "CONTROLLER_INPUTS",
    "REFERENCE_INPUTS",
    "VOLTAGE_INPUT",
    "loop_signals",
    "loop_names",
    "loop_law",
    "sample_input_variables",
    "law_parameter_variables",
    "law_design_report",
    "law_state_variables",
    "plant_system",
    "PlantJacobians",
    "plant_jacobians",
    "plant_jacobians_key",
    "dwell_model",
    "design_context",
    "controller_system",
    "closed_loop_system",
    "SampledLoop",
    "SampledParts",
    "sampled_loop",
    "structure_key",
    "structure_difference",
    "parameter_values",
    "default_substeps",
]

#: Signals of every loop, whatever its law: the plant's, the reference, the tracking error (the
#: measured hub angle minus theta_d (14)) and the voltage; :func:`loop_signals` puts the law's own
#: signals between ``w_tip`` and ``friction``.
COMMON_SIGNALS: tuple[Variable, ...] = (
    Variable("theta", "rad", "hub angle"),
    Variable("theta_dot", "rad/s", "hub angular velocity"),
    Variable("theta_d", "rad", "desired hub angle (51)"),
    Variable("e", "rad", "tracking error theta - theta_d (14)"),
    Variable("u", "V", "control voltage"),
    Variable("w0pp", "1/m", "root curvature w''(0) (strain-gauge signal)"),
    Variable("w_tip", "m", "tip deflection w(l)"),
    Variable("friction", "V", "joint friction torque"),
)
#: Signals computed by the plant from its state (and the applied voltage), at any time.
PLANT_SIGNALS: tuple[str, ...] = ("theta", "theta_dot", "w0pp", "w_tip", "friction")
#: What the digital controller read at the sample: the encoder's quantised hub angle and the
#: strain gauge's reading (noise, A/D quantisation); the true signals with ideal sensors and in
#: the continuous loop.  A rig's log holds these (with t and u).
MEASURED_SIGNALS: tuple[Variable, ...] = (
    Variable("theta_m", "rad", "hub angle the controller read at the sample (encoder, quantised)"),
    Variable("w0pp_m", "1/m", "gauge curvature the controller read at the sample (noise, A/D "
             "quantisation)"),
)


def loop_signals(law: Law) -> tuple[Variable, ...]:
    """The signals a loop with ``law`` records and outputs, in order: the common ones with the
    law's own between ``w_tip`` and ``friction``, then the measured ones
    (:data:`MEASURED_SIGNALS`)."""
    own = tuple(Variable(s.name, s.unit, s.description) for s in law.signals)
    return COMMON_SIGNALS[:-1] + own + COMMON_SIGNALS[-1:] + MEASURED_SIGNALS


#: True plant signals the sensors of the digital controller read at a sample (the input ``y`` of
#: :attr:`SampledParts.update`).
MEASURED: tuple[Variable, ...] = (
    Variable("theta", "rad", "hub angle (read by the encoder)", 0.0),
    Variable("theta_dot", "rad/s", "hub angular velocity (read by the exact estimator)", 0.0),
    Variable("w0pp", "1/m", "curvature at the strain gauge (after its analogue low-pass, if "
             "any: what its A/D reads)", 0.0),
    Variable("w0pp_dot", "1/(m.s)", "rate of the strain-gauge signal (read by the exact "
             "estimator)", 0.0),
)


#: The reference as per-sample inputs of the sampled loop (``[trajectory] kind = "file"``): the
#: file's reference at t_k (:mod:`flexdesign.inputsignals`), instead of (50)-(51) computed from t_k.
REFERENCE_INPUTS: tuple[Variable, ...] = (
    Variable("theta_d", "rad", "desired hub angle at the sample (the reference file's)", 0.0),
    Variable("theta_d_dot", "rad/s", "desired hub velocity at the sample", 0.0),
    Variable("theta_d_ddot", "rad/s2", "desired hub acceleration at the sample", 0.0),
)
#: The voltage signal of the run as a per-sample input (a law with ``voltage_input``).
VOLTAGE_INPUT = Variable("u_in", "V", "voltage of the run's input signal at the sample", 0.0)


def sample_input_variables(params: ParameterSet, law: Law) -> tuple[Variable, ...]:
    """What the sampled loop receives at each sample besides t_k, in order: the reference
    (:data:`REFERENCE_INPUTS`, with ``[trajectory] kind = "file"``) and the voltage signal
    (:data:`VOLTAGE_INPUT`, for a law with ``voltage_input``); empty for the paper's trajectory
    and a feedback law (the step's inputs are then ``(X, t_k, p)`` alone)."""
    return ((REFERENCE_INPUTS if params.trajectory.kind == "file" else ())
            + ((VOLTAGE_INPUT,) if law.voltage_input else ()))


@memoize("closedloop.loop_names", maxsize=1,
         holds="every name of the loop's tables over every structure, with the table it is in")
def loop_names() -> Mapping[str, str]:
    """Every name of the loop's tables, over every structure, with the table it is in: the names
    a law's parameters, states and signals must not take (they share the namespace of the
    compiled loop, of its parameter vector and of the FMUs).

    Derived from the tables themselves, at the structure that has them all (N = ``MAX_MODES``,
    either friction model, a drive with a lag and a limit, a gauge filter and A/D, noisy sensors,
    ``computation_delay`` up to its maximum, every shaper, a file's reference, a voltage input),
    and from :data:`flexdesign.controllers.base.RESERVED`, the names of the law's interface.
    """
    base = load_preset()
    delay = field_info(type(base.sensors), "computation_delay").max_count
    out: dict[str, str] = {}

    def add(what: str, table) -> None:
        for v in table:
            out.setdefault(v.name, what)

    for model in ("static", "lugre"):
        params = base.with_overrides({"friction": {"model": model},
                                      "drive": {"tau_e": 1e-3, "u_max": 10.0},
                                      "sensors": {"gauge_filter_hz": 100.0, "gauge_adc_bits": 12}})
        plant = build_plant(params, modes=MAX_MODES)
        add("a plant state", plant.state_variables())
        add("a plant parameter", plant.parameter_variables())
        add("a sensor parameter", sensor_parameter_variables(params))
    add("a sensor state", sensor_state_variables() + rng_state_variables())
    add("a state of the computation delay", (Variable(f"x_u_delay_{j + 1}", "V", "")
                                              for j in range(delay)))
    for shaper in ("none", *IMPULSES):
        add("a trajectory or shaper parameter", _trajectory_variables(
            replace(base.trajectory, shaper=shaper), strict=False))
    add("a signal of the loop", COMMON_SIGNALS + MEASURED_SIGNALS + MEASURED)
    add("an input of the loop", REFERENCE_INPUTS + (VOLTAGE_INPUT,) + CONTROLLER_INPUTS + (
        Variable("u", "V", ""), Variable("tau_d", "V", ""), Variable("w0pp_dot", "1/(m.s)", "")))
    add("a name of the law interface or of the FMUs", (Variable(n, "", "") for n in RESERVED))
    return out


def loop_law(params: ParameterSet, controller: str | None = None) -> Law:
    """The law of a loop (:func:`flexdesign.controllers.law_for`), refused when one of its names
    is a name of the loop's tables (:func:`loop_names`).

    Raises
    ------
    LawError
        A parameter, state or signal of the law takes a name of the loop; the message names the
        law's file, the law, the name and the table it is in.
    """
    law = law_for(params, controller)
    config = law_config(params)
    names = {}
    for kind, table in (("parameter", (q.symbol for q in law.parameter_table(config))),
                        ("state", (st.name for st in law.state_table(config))),
                        ("signal", (sig.name for sig in law.signals))):
        names |= {n: kind for n in table}
    taken = loop_names()
    clash = [n for n in names if n in taken]
    if clash:
        spec = params.controller.law if controller is None else controller
        source = spec.rpartition(":")[0] if ":" in spec else ""
        raise LawError(f"{source + ': ' if source else ''}law {law.name!r}: {names[clash[0]]} "
                       f"name {clash[0]!r} clashes with {taken[clash[0]]} (a name of the loop's "
                       "tables: rename it)")
    return law


def _symbols(table: tuple[Variable, ...]) -> tuple[ca.SX, dict[str, ca.SX]]:
    syms = [ca.SX.sym(v.name) for v in table]
    return (ca.vertcat(*syms) if syms else ca.SX(0, 1)), {v.name: s for v, s in
                                                           zip(table, syms, strict=True)}


def _trajectory_variables(traj: TrajectoryParams, *,
                          strict: bool = True) -> tuple[Variable, ...]:
    """t_m, t_f, R and, with a shaper, its impulses (derived from its design mode; NaN when that
    is unset and not ``strict``: the linear analysis never reads them)."""
    out = []
    for name in ("t_m", "t_f", "R"):
        info = field_info(TrajectoryParams, name)
        out.append(Variable(name, info.unit, info.doc, getattr(traj, name), info.min, info.max,
                            info.min_exclusive))
    if traj.shaper != "none":
        n = IMPULSES[traj.shaper]
        try:
            sh = trajectory_shaper(traj)
            amplitudes, times = sh.amplitudes, sh.times_s
        except ParameterError:
            if strict:
                raise
            amplitudes = times = (float("nan"),) * n
        for i, (a, t) in enumerate(zip(amplitudes, times, strict=True)):
            out.append(Variable(f"shaper_A_{i + 1}", "1", f"amplitude of impulse {i + 1} of the "
                                f"{traj.shaper} shaper", a, derived=True))
            out.append(Variable(f"shaper_t_{i + 1}", "s", f"time of impulse {i + 1} of the "
                                f"{traj.shaper} shaper", t, derived=True))
    return tuple(out)


def _loop_reference(t: ca.SX, par: dict[str, ca.SX], traj: TrajectoryParams, *,
                    period: float | None = None) -> tuple[ca.SX, ...]:
    """theta_d, theta_d_dot, theta_d_ddot at ``t`` as the law receives them (shaped or not; a
    file's reference as expressions of ``t`` with ``kind = "file"``)."""
    if traj.kind == "file":
        return file_reference(traj, period=period).expressions(t)
    n = IMPULSES[traj.shaper] if traj.shaper != "none" else 0
    return shaped_reference_expressions(
        t, t_m=par["t_m"], t_f=par["t_f"], R=par["R"],
        amplitudes=tuple(par[f"shaper_A_{i + 1}"] for i in range(n)),
        times=tuple(par[f"shaper_t_{i + 1}"] for i in range(n)))


def plant_system(params: ParameterSet, *, modes: int | None = None,
                 plant: Plant | None = None) -> SymbolicSystem:
    """Plant as a symbolic system: inputs ``u`` [V], ``tau_d`` [V]; outputs theta, theta_dot, w0pp,
    w0pp_dot, w_tip (all depend on the state only).

    ``w0pp`` and ``w0pp_dot`` are the strain-gauge signal the controller reads
    (:attr:`~flexdesign.plant.PlantOutputs.gauge`: the curvature at the gauge, through its analogue
    low-pass when it has one); the drive (limit, lag) is part of the plant.
    """
    plant = plant or build_plant(params, modes=modes)
    states = plant.state_variables()
    x, _ = _symbols(states)
    inputs = (Variable("u", "V", "motor voltage (49)", 0.0),
              Variable("tau_d", "V", "external disturbance torque at the hub", 0.0))
    u, uu = _symbols(inputs)
    p_table = plant.parameter_variables()
    p, par = _symbols(p_table)
    out = plant.equations(x, uu["u"], uu["tau_d"], par)
    outputs = (
        Variable("theta", "rad", "hub angle"),
        Variable("theta_dot", "rad/s", "hub angular velocity"),
        Variable("w0pp", "1/m", "root curvature w''(0) (strain-gauge signal)"),
        Variable("w0pp_dot", "1/(m.s)", "rate of the root curvature (strain-gauge signal)"),
        Variable("w_tip", "m", "tip deflection w(l)"),
    )
    y = ca.vertcat(out.theta, out.theta_dot, out.gauge, out.gauge_dot, out.w_tip)
    return SymbolicSystem("plant", "flexible-link arm with joint friction (voltage in)",
                          ca.SX.sym("t"), x, u, p, out.ode, y, states, inputs, p_table, outputs)


@dataclass(frozen=True)
class PlantJacobians:
    """The plant system of a plant structure and its Jacobians (:func:`plant_jacobians`).

    Attributes
    ----------
    system : SymbolicSystem
        :func:`plant_system` of the structure.
    function : casadi.Function
        (x, u, p) -> (dx/dt, y, df/dx, df/du, dy/dx, dy/du) of ``system``: every number is in p.
    """

    system: SymbolicSystem
    function: ca.Function


#: Plant Jacobians by plant structure and parameter names (every number is a parameter of them).
_PLANT_JACOBIANS: LruCache[PlantJacobians] = LruCache(
    "closedloop.plant_jacobians", maxsize=32,
    holds="PlantJacobians (the plant system and its Jacobian function) by plant_jacobians_key")


def plant_jacobians_key(plant: Plant) -> tuple:
    """What fixes the plant's Jacobian functions: :attr:`~flexdesign.plant.Plant.structure` and
    the names of its parameters (the key of :func:`plant_jacobians`)."""
    return (*plant.structure, tuple(name for name, _ in plant.nominal))


def plant_jacobians(params: ParameterSet, plant: Plant) -> PlantJacobians:
    """The plant system of ``plant`` and its Jacobians, built once per structure and reused for
    every parameter set of that structure (the values are the function's parameter vector)."""
    def build() -> PlantJacobians:
        ps = plant_system(params, plant=plant)
        f = ca.Function("plant_jac", [ps.x, ps.u, ps.p],
                        [ps.ode, ps.output, ca.jacobian(ps.ode, ps.x), ca.jacobian(ps.ode, ps.u),
                         ca.jacobian(ps.output, ps.x), ca.jacobian(ps.output, ps.u)])
        return PlantJacobians(ps, f)
    return _PLANT_JACOBIANS.get(plant_jacobians_key(plant), build)


def dwell_model(params: ParameterSet, *, modes: int, outputs: Sequence[str],
                overrides: Mapping[str, Any] | None = None) -> DesignModel:
    """The plant linearised at the dwell of the check's small-signal model: hub at rest on
    theta_d = R, link undeformed, u = 0, friction on its sliding branch (the stick band
    v_stick = 0: CasADi differentiates sgn to 0, so only the viscous slope F_V remains, as in
    :mod:`flexdesign.analysis.linearize`).

    Parameters
    ----------
    params : ParameterSet
        Parameter set.
    modes : int
        Number of assumed modes N of the model.
    outputs : sequence of str
        The rows of C, by the name of a :func:`plant_system` output.
    overrides : mapping, optional
        Changes to ``params``, nested like a TOML document (``{"drive": {"tau_e": 0.0}}``).

    Raises
    ------
    ParameterError
        An output that is not one of the plant's, a bad override.
    """
    if overrides:
        params = params.with_overrides(overrides)
    plant = build_plant(params, modes=modes)
    jac = plant_jacobians(params, plant)
    names = [v.name for v in jac.system.outputs]
    unknown = [o for o in outputs if o not in names]
    if unknown:
        raise ParameterError(f"outputs: {unknown[0]!r} is not a plant output (one of "
                             f"{', '.join(names)})")
    values = dict(plant.nominal)
    if "v_stick" in values:
        values["v_stick"] = 0.0  # the sliding branch (8) at v = 0
    p = [values[v.name] for v in jac.system.parameters]
    x = np.zeros(jac.system.x.numel())
    x[0] = params.trajectory.R  # the dwell (nothing depends on the hub angle itself)
    _, _, a, b, c, _ = (np.array(v) for v in jac.function(x, [0.0, 0.0], p))
    return DesignModel(A=a, B=b, C=c[[names.index(o) for o in outputs]],
                       states=tuple(v.name for v in jac.system.states),
                       inputs=tuple(v.name for v in jac.system.inputs), outputs=tuple(outputs),
                       values=values)


#: Inputs of the controller on its own (:func:`controller_system`): the measured signals and the
#: reference; time is the system's own ``t``.
CONTROLLER_INPUTS: tuple[Variable, ...] = (
    Variable("theta", "rad", "measured hub angle", 0.0),
    Variable("theta_dot", "rad/s", "measured hub angular velocity", 0.0),
    Variable("w0pp", "1/m", "measured root curvature w''(0)", 0.0),
    Variable("w0pp_dot", "1/(m.s)", "measured rate of the root curvature", 0.0),
    Variable("theta_d", "rad", "desired hub angle", 0.0),
    Variable("theta_d_dot", "rad/s", "desired hub angular velocity", 0.0),
    Variable("theta_d_ddot", "rad/s2", "desired hub angular acceleration", 0.0),
)


def controller_system(params: ParameterSet, *, controller: str | None = None,
                      modes: int | None = None, plant: Plant | None = None) -> SymbolicSystem:
    """The controller on its own: inputs :data:`CONTROLLER_INPUTS`, outputs the voltage ``u``,
    the law's signals that are not plain copies of its states, and the tracking error ``e``.

    For a discrete-time law the system is discrete (``period`` = the sampling period) and its
    ``ode`` is the update x[k+1].  ``modes``/``plant`` give the plant the law's design step sees.
    """
    plant = plant or build_plant(params, modes=modes)
    law = loop_law(params, controller)
    states = law_state_variables(params, law)
    xc, _ = _symbols(states)
    u, m = _symbols(CONTROLLER_INPUTS)
    p_table = law_parameter_variables(params, law, plant) + _limit_variables(plant)
    p, par = _symbols(p_table)
    t = ca.SX.sym("t")
    c, e = _law_outputs(law, params, xc, par, theta=m["theta"], theta_dot=m["theta_dot"],
                        w0pp=m["w0pp"], w0pp_dot=m["w0pp_dot"],
                        ref=(m["theta_d"], m["theta_d_dot"], m["theta_d_ddot"]), t=t,
                        plant=plant)
    own = [sig for sig in law.signals
           if not any(ca.is_equal(ca.SX(c.signals[sig.name]), xc[i]) for i in range(xc.numel()))
           and not (ca.SX(c.signals[sig.name]).is_constant()
                    and not np.isfinite(float(ca.SX(c.signals[sig.name]))))]
    outputs = (Variable("u", "V", "control voltage"),
               *(Variable(sig.name, sig.unit, sig.description) for sig in own),
               Variable("e", "rad", "tracking error (14)"))
    y = ca.vertcat(c.u, *(ca.SX(c.signals[sig.name]) for sig in own), e)
    discrete = law.time == "discrete"
    return SymbolicSystem("controller", f"{law.name} controller ("
                          f"{'discrete' if discrete else 'continuous'} time)",
                          t, xc, u, p, column(c.next), y, states, CONTROLLER_INPUTS, p_table,
                          outputs, period=params.sensors.period if discrete else 0.0)


def law_parameter_variables(params: ParameterSet, law: Law, plant: Plant, *,
                            design: Mapping[str, float] | None = None) -> tuple[Variable, ...]:
    """The law's numbers that are symbols of the loop, with their values (config keys, and the
    designed ones: those given in ``design`` by key, the others from the law's design step on
    ``params``, which is not called when ``design`` gives them all) and admissible ranges.

    Raises
    ------
    ParameterError
        ``design`` names a key that is not a designed parameter of the law, or a value that is
        not a finite number.
    """
    config = law_config(params)
    table = law.parameter_table(config)
    designed = [q.key for q in table if q.designed]
    fixed = _fixed_design(law, designed, design)
    todo = [k for k in designed if k not in fixed]
    values = dict(law.design(design_context(params, plant=plant), config)) if todo else {}
    values.update(fixed)
    missing = sorted(set(designed) - set(values))
    if missing:
        raise ParameterError(f"controller: law {law.name!r}: its design step gave no value for "
                             f"{', '.join(missing)}")
    out = []
    for q in table:
        if not q.in_loop:
            continue
        value = float(values[q.key]) if q.designed else float(config[q.key])
        info = q.info
        out.append(Variable(q.symbol, q.unit, q.description, value, info.min, info.max,
                            info.min_exclusive))
    return tuple(out)


def _fixed_design(law: Law, designed: list[str],
                  design: Mapping[str, float] | None) -> dict[str, float]:
    """``design`` checked against the law's designed keys, as floats."""
    out: dict[str, float] = {}
    for key, value in dict(design or {}).items():
        if key not in designed:
            raise ParameterError(f"design: {key!r} is not a designed parameter of law "
                                 f"{law.name!r} (its designed parameters: "
                                 f"{', '.join(designed) or 'none'})")
        if isinstance(value, bool) or not isinstance(value, int | float) \
                or not np.isfinite(value):
            raise ParameterError(f"design.{key}: must be a finite number, got {value!r}")
        out[key] = float(value)
    return out


def design_context(params: ParameterSet, *, plant: Plant | None = None) -> DesignContext:
    """What a law's design step receives (:class:`~flexdesign.controllers.DesignContext`): the
    parameter set, the plant (default: at ``params.link.modes``), its values, the sampling period
    and the linear model of the plant (:func:`dwell_model` of ``params``)."""
    plant = build_plant(params) if plant is None else plant
    return DesignContext(params=params, plant=plant, plant_values=dict(plant.nominal),
                         period=params.sensors.period, linear_model=partial(dwell_model, params))


# a law's design step called with a bare parameter set gets its context from here


def law_design_report(params: ParameterSet, *, controller: str | None = None) -> dict:
    """What the law reports about its design for a parameter set
    (:meth:`~flexdesign.controllers.Law.design_report`; empty for a law without one), with the
    plant at ``params.link.modes``."""
    law = loop_law(params, controller)
    return dict(law.design_report(design_context(params), law_config(params)))


def law_state_variables(params: ParameterSet, law: Law) -> tuple[Variable, ...]:
    """The law's states with their start values (a number, or the config key holding it)."""
    config = law_config(params)
    return tuple(Variable(st.name, st.unit, st.description,
                          float(config[st.initial] if isinstance(st.initial, str) else st.initial))
                 for st in law.state_table(config))


def _law_symbols(law: Law, params: ParameterSet, par: dict[str, ca.SX]) -> dict:
    """The ``p`` mapping of :meth:`Law.equations`: loop symbols by key and by symbol name, the
    structural choices as their configured values."""
    config = law_config(params)
    out: dict = {"period": params.sensors.period}
    for q in law.parameter_table(config):
        value = par[q.symbol] if q.in_loop else config[q.key]
        out[q.key] = out[q.symbol] = value
    return out


def _limit_variables(plant: Plant) -> tuple[Variable, ...]:
    """The drive's voltage limit as a parameter of a controller on its own (its anti-windup reads
    it), when the drive has one."""
    return tuple(v for v in plant.parameter_variables() if v.name == "u_max") \
        if plant.saturated else ()


def _law_outputs(law: Law, params: ParameterSet, xc: ca.SX, par: dict[str, ca.SX], *, theta,
                 theta_dot, w0pp, w0pp_dot, ref: tuple, t: ca.SX, plant: Plant, u_in=0.0):
    """The law's equations on the given signals, with the tracking error e (14); with a drive
    voltage limit, the state update of the law's anti-windup (:meth:`Law.limited`)."""
    inputs = Inputs(theta=theta, theta_dot=theta_dot, w0pp=w0pp, w0pp_dot=w0pp_dot,
                    theta_d=ref[0], theta_d_dot=ref[1], theta_d_ddot=ref[2], t=t, u_in=u_in)
    p = _law_symbols(law, params, par)
    out = law.equations(xc, inputs, p)
    if plant.saturated:
        applied = plant.drive_command(out.u, par)
        limited = law.limited(xc, inputs, p, out, applied)
        out = Outputs(u=out.u, next=column(limited.next), signals=out.signals)
    return out, theta - ref[0]


def _loop_tables(params: ParameterSet, plant: Plant, law: Law, *, strict: bool = True,
                 design: Mapping[str, float] | None = None) -> tuple[tuple[Variable, ...], ...]:
    return (plant.state_variables(), law_state_variables(params, law),
            plant.parameter_variables() + law_parameter_variables(params, law, plant,
                                                                  design=design)
            + _trajectory_variables(params.trajectory, strict=strict))


def closed_loop_system(params: ParameterSet, *, controller: str | None = None,
                       modes: int | None = None, plant: Plant | None = None,
                       design: Mapping[str, float] | None = None,
                       voltage: VoltageSignal | None = None) -> SymbolicSystem:
    """Plant + continuous-time controller + reference trajectory, ideal sensors.

    State ``[plant states, controller states]``; input ``tau_d``; outputs :func:`loop_signals`;
    ``design``: designed values held fixed (:func:`law_parameter_variables`).  The reference is
    the paper's (50)-(51) or, with ``[trajectory] kind = "file"``, the file's as an expression of
    time (:meth:`flexdesign.inputsignals.FileReference.expressions`); ``voltage`` is the signal
    a law with ``voltage_input`` reads (the open loop: its hold at every time).

    Raises
    ------
    ParameterError
        The law is discrete-time (it exists only at the samples); a law that reads a voltage
        signal without ``voltage``.
    """
    plant = plant or build_plant(params, modes=modes)
    law = loop_law(params, controller)
    if law.time != "continuous":
        raise ParameterError(f"controller: law {law.name!r} is discrete-time; it has no "
                             "continuous-time closed loop (use the sampled loop)")
    xp_table, xc_table, p_table = _loop_tables(params, plant, law, design=design)
    xp, _ = _symbols(xp_table)
    xc, _ = _symbols(xc_table)
    inputs = (Variable("tau_d", "V", "external disturbance torque at the hub", 0.0),)
    u, uu = _symbols(inputs)
    p, par = _symbols(p_table)
    t = ca.SX.sym("t")
    ref = _loop_reference(t, par, params.trajectory, period=params.sensors.period)
    u_sym = ca.SX.sym("u_cmd")
    po = plant.equations(xp, u_sym, uu["tau_d"], par)
    u_in = _voltage_signal(law, voltage).expression(t) if law.voltage_input else 0.0
    c, e = _law_outputs(law, params, xc, par, theta=po.theta, theta_dot=po.theta_dot,
                        w0pp=po.gauge, w0pp_dot=po.gauge_dot, ref=ref, t=t, plant=plant,
                        u_in=u_in)
    ode = ca.substitute(ca.vertcat(po.ode, column(c.next)), u_sym, c.u)
    signals = loop_signals(law)
    sig = _signals(po, c, e, ref[0]) | {"theta_m": po.theta, "w0pp_m": po.gauge}  # ideal
    y = ca.substitute(ca.vertcat(*(sig[v.name] for v in signals)), u_sym, c.u)
    return SymbolicSystem("closed_loop", f"flexible arm + {law.name} controller + trajectory",
                          t, ca.vertcat(xp, xc), u, p, ode, y, xp_table + xc_table, inputs,
                          p_table, signals)


def _voltage_signal(law: Law, voltage: VoltageSignal | None) -> VoltageSignal:
    """``voltage``, required by a law that reads one."""
    if voltage is None:
        raise ParameterError(f"controller.law: {law.name!r} is driven by a voltage signal given "
                             "with the run (flexdesign run --voltage u.csv; in Python "
                             "voltage=flexdesign.inputsignals.read_voltage(path)), got none")
    return voltage


def _signals(po, c, e: ca.SX, theta_d: ca.SX) -> dict[str, ca.SX]:
    """The loop's signals by name: plant side from ``po`` (omitted when None), controller side
    from the law's outputs ``c``."""
    sig = {"theta_d": theta_d, "e": e, "u": c.u} | {k: ca.SX(v) for k, v in c.signals.items()}
    if po is not None:
        sig |= {"theta": po.theta, "theta_dot": po.theta_dot, "w0pp": po.w0pp, "w_tip": po.w_tip,
                "friction": po.friction}
    return sig


@dataclass(frozen=True)
class SampledParts:
    """The named pieces of one sample of the digital loop; ``SampledLoop.step`` is their
    composition, and the FMUs (:mod:`fmu`) call the same Functions one by one.

    With xp the plant state, z = [controller; sensor; noise generator; delay line] states, y the
    true signals of :data:`MEASURED` and p the parameter vector of the loop:

    Attributes
    ----------
    measure : casadi.Function
        ``measure(xp, p) -> y``: what the sensors read (a function of the plant state only).
    update : casadi.Function
        ``update(y, z, t_k, p[, r_k]) -> (z_next, u_applied, signals)``: the controller at sample
        t_k (``r_k``: the loop's per-sample inputs :attr:`SampledLoop.inputs`, when it has any) --
        encoder quantisation, strain noise, velocity estimates, the control law, its state update
        (forward Euler for a continuous-time law), delay line; ``u_applied`` is the voltage held
        over the coming period (ZOH), ``signals`` the loop's :attr:`SampledLoop.controller_signals`.
    start : casadi.Function
        ``start(y, z, p) -> z0``: the controller state at its first sample from the table start
        values ``z`` (sensors hold the first reading, generator seeded from ``noise_seed``).
    ode : casadi.Function
        ``ode(xp, u, tau_d, p) -> xp_dot``: the plant (voltage ``u``, disturbance ``tau_d``).
    substep : casadi.Function
        ``substep(xp, u, tau_d, p, dt) -> xp_next``: one classical RK4 step of length ``dt`` with
        ``u`` and ``tau_d`` held; the period is ``SampledLoop.substeps`` such steps.
    plant_signals : casadi.Function
        ``plant_signals(xp, u, tau_d, p) -> signals``: the :data:`PLANT_SIGNALS`.
    rig_update, rig_start : casadi.Function
        The controller as it runs on the arm (:mod:`flexdesign.fmu.standalone`): ``update`` and
        ``start`` fed with what the rig's I/O reads (``r``:
        :func:`flexdesign.sensors.rig_reading_variables`, calibrated by ``c``:
        :func:`flexdesign.sensors.rig_calibration_variables`) instead of the true signals; the same law
        block, update rule and delay line, and no noise generator (the readings carry the noise): ``zr`` is z
        without the generator's states.  ``rig_update(r, zr, t_k, p, c[, r_k]) -> (zr_next,
        u_drive, signals)`` (``u_drive``: ``u_applied`` within the drive's limit, when it has
        one), ``rig_start(r, zr, p, c) -> zr0``.
    rig_sensors : casadi.Function
        ``rig_sensors(y, xs, p) -> (theta_m, w0pp_m, rng_next)``: the simulated sensors alone
        (the sensor block of ``update``) -- what they read from the true signals ``y`` with the
        sensor and generator states ``xs``, and the generator's next state: the arm's side of a
        loop around a deployed controller.
    """

    measure: ca.Function
    update: ca.Function
    start: ca.Function
    ode: ca.Function
    substep: ca.Function
    plant_signals: ca.Function
    rig_update: ca.Function
    rig_start: ca.Function
    rig_sensors: ca.Function


@dataclass(frozen=True)
class SampledLoop:
    """One sample of the digital closed loop.

    Attributes
    ----------
    step : casadi.Function
        ``step(X, t_k, p[, r_k]) -> (X_next, signals_k)`` with X = [plant; controller; sensor; noise
        generator; delay line] states, ``p`` the parameter vector (order of ``parameters``) and
        ``signals_k`` the loop's :attr:`signals` at t_k (before the update).  The strain-gauge noise is
        generated inside (:mod:`flexdesign.sensors`).
    init : casadi.Function
        ``init(X, p) -> X_0``: the state at t = 0 from the table start values ``X`` (plant and
        controller parts are kept; the sensors read the initial plant state, the noise generator
        is seeded from the ``noise_seed`` parameter).
    states, parameters : tuple of Variable
        Tables of X and p (values from the parameter set the loop was built for).
    n_plant, n_controller, n_sensor, n_rng, n_delay : int
        Sizes of the parts of X, in this order.
    period : float
        Sampling period h, s.
    substeps : int
        RK4 sub-steps per sampling period.
    law : flexdesign.controllers.Law
        The control law.
    signals : tuple of Variable
        What ``step`` outputs (:func:`loop_signals`).
    plant : Plant
        Plant structure.
    ideal : bool
        True when the controller sees exact signals.
    estimator : str
        Velocity estimator (``sensors.velocity_estimator``).
    key : tuple
        :func:`structure_key` of the loop: loops with equal keys share ``step`` and ``init``.
    parts : SampledParts
        The pieces ``step`` and ``init`` are composed of (X = [xp; z], xp the first ``n_plant``
        entries).
    inputs : tuple of Variable
        The per-sample inputs ``r_k`` of ``step`` and ``update`` besides t_k
        (:func:`sample_input_variables`; empty: they take ``t_k`` alone).
    reference : FileReference, optional
        The reference file's (``[trajectory] kind = "file"``), which :meth:`input_rows` samples.
    """

    step: ca.Function
    init: ca.Function
    states: tuple[Variable, ...]
    parameters: tuple[Variable, ...]
    n_plant: int
    n_controller: int
    n_sensor: int
    n_rng: int
    n_delay: int
    period: float
    substeps: int
    law: Law
    signals: tuple[Variable, ...]
    plant: Plant
    ideal: bool
    estimator: str
    key: tuple
    parts: SampledParts
    inputs: tuple[Variable, ...] = ()
    reference: FileReference | None = None

    def input_rows(self, t: np.ndarray, *, voltage: VoltageSignal | None = None) -> np.ndarray:
        """The per-sample inputs at the sample times ``t``: one row per sample, one column per
        entry of :attr:`inputs` (the file's reference, then the voltage signal's hold).

        Raises
        ------
        ParameterError
            A law that reads a voltage signal without ``voltage``.
        """
        t = np.asarray(t, dtype=float)
        cols: list[np.ndarray] = []
        if self.reference is not None:
            cols += list(self.reference(t))
        if self.law.voltage_input:
            cols.append(_voltage_signal(self.law, voltage)(t))
        return np.column_stack(cols) if cols else np.zeros((t.size, 0))

    @property
    def controller_signals(self) -> tuple[str, ...]:
        """Names of the signals the digital controller computes at a sample (held until the next
        one): the loop's signals that are not :data:`PLANT_SIGNALS`."""
        return tuple(v.name for v in self.signals if v.name not in PLANT_SIGNALS)

    @property
    def p0(self) -> np.ndarray:
        """Parameter vector of the parameter set the loop was built for."""
        return np.array([v.value for v in self.parameters])

    @property
    def x0(self) -> np.ndarray:
        """State at t = 0 for that parameter set (``init`` applied to the table start values)."""
        return np.asarray(self.init(np.array([v.value for v in self.states]), self.p0)).ravel()

    def parameter_vector(self, params: ParameterSet, *,
                         design: Mapping[str, float] | None = None) -> np.ndarray:
        """Parameter vector of another parameter set with the same structure (``design``:
        designed values held fixed, :func:`parameter_values`).

        The loop's own N, sensor idealisation and sub-steps apply (``params.link.modes`` is not
        looked at); every other structural choice must agree.

        Raises
        ------
        ParameterError
            When ``params`` has a different structure (another N, friction model, controller
            variant, sensor layout, ...): build a loop for it instead.
        """
        controller = None if law_for(params) is self.law else self.law.name
        key = structure_key(params, controller=controller, modes=self.plant.n_modes,
                            ideal=self.ideal, substeps=self.substeps)
        if key != self.key:
            raise ParameterError("parameter set: its structure differs from the loop's "
                                 f"({key_difference(key, self.key)}); build a loop for it")
        values = parameter_values(params, modes=self.plant.n_modes, controller=controller,
                                  design=design)
        return np.array([values[v.name] for v in self.parameters])


def parameter_values(params: ParameterSet, *, modes: int | None = None,
                     controller: str | None = None,
                     design: Mapping[str, float] | None = None) -> dict[str, float]:
    """Value of every parameter symbol of the loops (plant incl. the derived modal data, the
    law's numbers incl. its designed ones, trajectory, sensors) for a parameter set, by name.

    ``design`` holds designed values by key, used instead of the design step's on ``params``
    (:func:`law_parameter_variables`): a design made on another parameter set, e.g. the nominal
    one of a study (:func:`flexdesign.design.nominal_design`).
    """
    plant = build_plant(params, modes=modes)
    _, _, p_table = _loop_tables(params, plant, loop_law(params, controller), strict=False,
                                 design=design)
    return {v.name: float(v.value) for v in p_table + sensor_parameter_variables(params)}


#: The sampled loops' functions (step, init, parts) by :func:`structure_key`.
_LOOPS: LruCache[tuple[ca.Function, ca.Function, SampledParts]] = LruCache(
    "closedloop.loops", maxsize=16,
    holds="(step, init, parts) CasADi functions of one sample of the digital loop by structure_key")


def sampled_loop(params: ParameterSet, *, controller: str | None = None,
                 modes: int | None = None, ideal: bool | None = None,
                 substeps: int | None = None, plant: Plant | None = None,
                 design: Mapping[str, float] | None = None) -> SampledLoop:
    """Build one sample of the digital loop (sensors, ZOH, plant integrated with RK4 sub-steps).

    The expressions are built once per :func:`structure_key` and reused; the tables carry the
    values of ``params``.

    Parameters
    ----------
    params : ParameterSet
        Parameter set (sampling, sensors and structure are taken from it).
    controller : str, optional
        A law with the same keys as the configured one (default: the configured law,
        ``params.controller.law``).
    modes : int, optional
        Number of assumed modes (default ``params.link.modes``).
    ideal : bool, optional
        Exact measurements (default ``params.sensors.ideal``).
    substeps : int, optional
        RK4 sub-steps per sampling period (default :func:`default_substeps`).
    design : mapping, optional
        Designed values by key held fixed instead of the design step's on ``params``
        (:func:`law_parameter_variables`); they are values of the tables, the loop is the same.
    """
    plant = plant or build_plant(params, modes=modes)
    law = loop_law(params, controller)
    ideal = params.sensors.ideal if ideal is None else bool(ideal)
    n_sub = default_substeps(params, plant) if substeps is None else int(substeps)
    if n_sub < 1:
        raise ParameterError(f"substeps: must be an integer >= 1, got {n_sub}")
    key = structure_key(params, controller=controller, modes=plant.n_modes, ideal=ideal,
                        substeps=n_sub)
    sp = params.sensors
    xp_table, xc_table, p_table = _loop_tables(params, plant, law, design=design)
    p_table = p_table + sensor_parameter_variables(params)
    rng_table = () if ideal else rng_state_variables(sp.noise_seed)
    delay = sp.computation_delay
    xs_table = sensor_state_variables() + rng_table + tuple(
        Variable(f"x_u_delay_{j + 1}", "V", f"control voltage computed {j + 1} samples ago", 0.0)
        for j in range(delay))
    step, init, parts = _LOOPS.get(key, partial(
        _build_sampled, plant, law, params, xp_table, xc_table, xs_table, p_table, ideal=ideal,
        estimator=sp.velocity_estimator, delay=delay, period=sp.period, substeps=n_sub))
    reference = (file_reference(params.trajectory, period=sp.period)
                 if params.trajectory.kind == "file" else None)
    return SampledLoop(step=step, init=init, states=xp_table + xc_table + xs_table,
                       parameters=p_table, n_plant=len(xp_table), n_controller=len(xc_table),
                       n_sensor=len(sensor_state_variables()), n_rng=len(rng_table),
                       n_delay=delay, period=sp.period, substeps=n_sub, law=law,
                       signals=loop_signals(law), plant=plant, ideal=ideal,
                       estimator=sp.velocity_estimator, key=key,
                       parts=parts, inputs=sample_input_variables(params, law),
                       reference=reference)


def _substep_linear_parts(plant: Plant, ode: ca.Function, xp: ca.SX, u: ca.SX, tau_d: ca.SX,
                          p: ca.SX, par: dict[str, ca.SX], dt: ca.SX, po) -> ca.SX:
    """One sub-step of a plant with a drive lag and/or a gauge filter: both are linear and
    integrated exactly, so that their fast poles (tau_e down to 0, 2 pi f_g = 6283 1/s at 1 kHz)
    never limit the sub-step (:func:`default_substeps` does not look at them).

    - Drive: over the sub-step the limited command c = sat(u) is held, so the applied voltage is
      v(t) = c + (v_0 - c) exp(-t / tau_e) exactly; the arm's RK4 step sees its mean over the
      sub-step, c + (v_0 - c) (tau_e / dt)(1 - exp(-dt / tau_e)) (the impulse of the voltage exact
      for any tau_e; the shape inside the sub-step enters at second order), and v is advanced
      exactly.
    - Gauge filter (driven by the arm, no feedback into it): the curvature is taken linear in
      time between the sub-step's ends (the arm's RK4 result), for which the filter's response is
      exact: w_g1 = F w_g0 + (1 - F) w_0 + (w_1 - w_0) (1 - (1 - F) / (a dt)), a = 2 pi f_g,
      F = exp(-a dt).
    """
    nm = plant.n_mechanical
    x = ca.vertsplit(xp)
    if plant.drive_lag:
        d = plant.drive_index
        command, tau = plant.drive_command(u, par), par["tau_e"]
        decay = ca.exp(-dt / tau)
        mean = (tau / dt) * (1 - decay)
        # as weighted sums: v - c written as a difference would let ca.cse in the composed step
        # cancel c against the next sub-step's - c, a different rounding from the FMUs' pieces
        x[d] = xp[d] * mean + command * (1 - mean)   # the mean voltage over the sub-step
        v_next = xp[d] * decay + command * (1 - decay)
    held = ca.vertcat(*x)

    def mech(k: ca.SX) -> ca.SX:
        return ca.vertcat(k[:nm], ca.SX.zeros(xp.numel() - nm))

    k1 = mech(ode(held, u, tau_d, p))
    k2 = mech(ode(held + dt / 2 * k1, u, tau_d, p))
    k3 = mech(ode(held + dt / 2 * k2, u, tau_d, p))
    k4 = mech(ode(held + dt * k3, u, tau_d, p))
    arm = (held + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4))[:nm]
    out = [arm]
    if plant.drive_lag:
        out.append(v_next)
    if plant.gauge_filter:
        g = plant.gauge_index
        curvature = ca.Function("curvature", [xp, p], [po.w0pp])
        w0 = curvature(xp, p)
        w1 = curvature(ca.vertcat(arm, xp[nm:]), p)
        a = 2 * pi * par["gauge_filter_hz"]
        fall = ca.exp(-a * dt)
        out.append(fall * xp[g] + (1 - fall) * w0 + (w1 - w0) * (1 - (1 - fall) / (a * dt)))
    return ca.vertcat(*out)


def _build_sampled(plant: Plant, law: Law, params: ParameterSet, xp_table, xc_table, xs_table,
                   p_table, *, ideal: bool, estimator: str, delay: int, period: float,
                   substeps: int) -> tuple[ca.Function, ca.Function, SampledParts]:
    """The ``step`` and ``init`` Functions of :class:`SampledLoop` for one structure, built as
    compositions of the :class:`SampledParts` (calling an SX Function with SX arguments inlines
    it operation for operation, so ``step`` evaluates exactly the pieces an FMU calls one by one).
    """
    h = period
    xp, _ = _symbols(xp_table)
    z, _ = _symbols(xc_table + xs_table)
    p, par = _symbols(p_table)
    y, yy = _symbols(MEASURED)
    t_k, u_sym, tau_d, dt = ca.SX.sym("t_k"), ca.SX.sym("u"), ca.SX.sym("tau_d"), ca.SX.sym("dt")
    n_c, n_sens = len(xc_table), len(sensor_state_variables())
    n_rng = 0 if ideal else RNG_STATES
    xc, xs = z[:n_c], z[n_c:]

    # the plant: true signals read by the sensors, derivative, one RK4 sub-step, plant signals
    po = plant.equations(xp, u_sym, tau_d, par)
    measure_fn = ca.Function("measure", [xp, p],
                             [ca.vertcat(po.theta, po.theta_dot, po.gauge, po.gauge_dot)],
                             ["xp", "p"], ["y"])
    ode = ca.Function("ode", [xp, u_sym, tau_d, p], [po.ode], ["xp", "u", "tau_d", "p"], ["xp_dot"])
    if plant.drive_lag or plant.gauge_filter:
        x_next = _substep_linear_parts(plant, ode, xp, u_sym, tau_d, p, par, dt, po)
    else:
        k1 = ode(xp, u_sym, tau_d, p)
        k2 = ode(xp + dt / 2 * k1, u_sym, tau_d, p)
        k3 = ode(xp + dt / 2 * k2, u_sym, tau_d, p)
        k4 = ode(xp + dt * k3, u_sym, tau_d, p)
        x_next = xp + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    substep = ca.Function("substep", [xp, u_sym, tau_d, p, dt], [x_next],
                          ["xp", "u", "tau_d", "p", "dt"], ["xp_next"])
    psig = {"theta": po.theta, "theta_dot": po.theta_dot, "w0pp": po.w0pp, "w_tip": po.w_tip,
            "friction": po.friction}
    plant_signals = ca.Function("plant_signals", [xp, u_sym, tau_d, p],
                                [ca.vertcat(*(psig[n] for n in PLANT_SIGNALS))],
                                ["xp", "u", "tau_d", "p"], ["signals"])

    # the digital controller at one sample (flexdesign.sampling): sensors (+ noise generator),
    # control law, its state update (forward Euler for a continuous-time law), delay line
    d0 = n_sens + n_rng
    # the per-sample inputs beside t_k: a file's reference, a voltage signal (none: the step
    # takes t_k alone and computes the paper's reference from it)
    inputs = sample_input_variables(params, law)
    r_k, rr = _symbols(inputs)
    extra, extra_names = ([r_k], ["r_k"]) if inputs else ([], [])
    ref = ((rr["theta_d"], rr["theta_d_dot"], rr["theta_d_ddot"])
           if params.trajectory.kind == "file" else _loop_reference(t_k, par, params.trajectory))
    u_in = rr.get("u_in", 0.0)

    seen: dict[str, ca.SX] = {}  # what the controller read (theta_m, w0pp_m)

    def sensors(y_: ca.SX, xs_: ca.SX) -> tuple[dict[str, ca.SX], ca.SX]:
        theta, theta_dot, w0pp, w0pp_dot = ca.vertsplit(y_)
        if ideal:
            seen.update(theta_m=theta, w0pp_m=w0pp)
            return dict(theta=theta, theta_dot=theta_dot, w0pp=w0pp, w0pp_dot=w0pp_dot), xs_
        normal, rng_next = rng_normal(xs_[n_sens:])
        m, sens_next = measure(theta, w0pp, par["strain_noise_std"] * normal, xs_[:n_sens],
                               par=par, period=h, estimator=estimator, theta_dot=theta_dot,
                               w0pp_dot=w0pp_dot, gauge_adc=params.sensors.gauge_adc_bits > 0)
        seen.update(theta_m=m.theta, w0pp_m=m.w0pp)
        return (dict(theta=m.theta, theta_dot=m.theta_dot, w0pp=m.w0pp, w0pp_dot=m.w0pp_dot),
                ca.vertcat(sens_next, rng_next))

    def law_block(meas: dict[str, ca.SX], xc_: ca.SX) -> tuple[ca.SX, ca.SX, tuple]:
        c_, e_ = _law_outputs(law, params, xc_, par, ref=ref, t=t_k, plant=plant, u_in=u_in,
                              **meas)
        return c_.u, column(c_.next), (c_, e_)

    cs = controller_sample(y, xc, xs[:d0], xs[d0:], sensors=sensors, law=law_block, period=h,
                           discrete=law.time == "discrete", delay=delay,
                           cat=lambda rows: ca.vertcat(*rows))
    c, e = cs.law_outputs
    xc_next, applied = cs.law_next, cs.applied
    xs_next = ca.vertcat(cs.sensors_next, cs.line_next)
    csig = _signals(None, c, e, ref[0]) | seen
    signals = loop_signals(law)
    controller_signals = [v.name for v in signals if v.name not in PLANT_SIGNALS]
    update = ca.Function("update", [y, z, t_k, p, *extra],
                         [ca.vertcat(xc_next, xs_next), applied,
                          ca.vertcat(*(csig[n] for n in controller_signals))],
                         ["y", "z", "t_k", "p", *extra_names], ["z_next", "u_applied", "signals"])
    # start of the controller: sensors hold the first reading (no noise), generator seeded from
    # noise_seed, controller and delay line keep their table values
    parts = [xc, quantise(yy["theta"], par["encoder_resolution"]), yy["w0pp"], 0.0, 0.0]
    if not ideal:
        parts.append(rng_seed_state(par["noise_seed"]))
    if delay:
        parts.append(xs[d0:d0 + delay])
    start = ca.Function("start", [y, z, p], [ca.vertcat(*parts)], ["y", "z", "p"], ["z0"])
    # the simulated sensors alone, for a master that feeds a deployed controller (a HIL loop):
    # what they read from the true signals and the generator's next state (no law behind them)
    xs_sym = ca.SX.sym("xs", d0)
    _, sens_next = sensors(y, xs_sym)
    rig_sensors = ca.Function("rig_sensors", [y, xs_sym, p],
                              [seen["theta_m"], seen["w0pp_m"], sens_next[n_sens:]],
                              ["y", "xs", "p"], ["theta_m", "w0pp_m", "rng_next"])
    rig_update, rig_start = _rig_functions(
        params, law_block, start, p, par, t_k, extra, extra_names, n_c=n_c, n_sens=n_sens,
        n_rng=n_rng, delay=delay, ideal=ideal, estimator=estimator, period=h,
        discrete=law.time == "discrete", theta_d=ref[0], names=controller_signals,
        limit=lambda u: plant.drive_command(u, par), xs_table=xs_table, xc_table=xc_table)

    # one sample of the loop = the pieces in sequence (zero disturbance, ZOH over the period)

    def hold(x: ca.SX, u_k: ca.SX) -> ca.SX:
        for _ in range(substeps):
            x = substep(x, u_k, 0.0, p, h / substeps)
        return x

    x, z_next, u_k, c_k = loop_sample(xp, z, measure=lambda x_: measure_fn(x_, p),
                                      controller=lambda y_, z_: update(y_, z_, t_k, p, *extra),
                                      hold=hold)
    p_k = plant_signals(xp, u_k, 0.0, p)
    named = dict(zip(PLANT_SIGNALS, ca.vertsplit(p_k), strict=True))
    named |= dict(zip(controller_signals, ca.vertsplit(c_k), strict=True))
    X = ca.vertcat(xp, z)
    # common subexpressions of the inlined pieces (the parameter-only terms of the eight plant
    # evaluations per sample, ...) computed once: the same operations on the same values
    outputs = ca.cse([ca.vertcat(x, z_next), ca.vertcat(*(named[v.name] for v in signals))])
    step = ca.Function("step", [X, t_k, p, *extra], outputs, ["X", "t_k", "p", *extra_names],
                       ["X_next", "signals"])
    init = ca.Function("init", [X, p], [ca.vertcat(xp, start(measure_fn(xp, p), z, p))],
                       ["X", "p"], ["X0"])
    return step, init, SampledParts(measure=measure_fn, update=update, start=start, ode=ode,
                                    substep=substep, plant_signals=plant_signals,
                                    rig_update=rig_update, rig_start=rig_start,
                                    rig_sensors=rig_sensors)


def _rig_functions(params: ParameterSet, law_block, start: ca.Function, p: ca.SX,
                   par: dict[str, ca.SX], t_k: ca.SX, extra: list, extra_names: list, *,
                   n_c: int, n_sens: int, n_rng: int, delay: int, ideal: bool, estimator: str,
                   period: float, discrete: bool, theta_d: ca.SX, names: list[str],
                   limit, xs_table, xc_table) -> tuple[ca.Function, ca.Function]:
    """:attr:`SampledParts.rig_update` and ``rig_start``: the controller sample of
    :func:`_build_sampled` (the same law block, update rule, delay line and start) with the
    rig's readings in place of the simulated sensors; its voltage is the one sent to the drive,
    within the drive's limit (``limit``) when it has one."""
    r, rr = _symbols(rig_reading_variables(ideal=ideal, estimator=estimator))
    c, cc = _symbols(rig_calibration_variables(params, ideal=ideal))
    zr, _ = _symbols(xc_table + xs_table[:n_sens] + xs_table[n_sens + n_rng:])
    seen: dict[str, ca.SX] = {}
    theta_m, w_m = rig_signals(rr, cc, par, ideal=ideal)

    def sensors(_r: ca.SX, xs_: ca.SX) -> tuple[dict[str, ca.SX], ca.SX]:
        if ideal:
            seen.update(theta_m=theta_m, w0pp_m=w_m)
            return dict(theta=theta_m, theta_dot=rr["theta_dot"], w0pp=w_m,
                        w0pp_dot=rr["w0pp_dot"]), xs_
        m, sens_next = measure(theta_m, w_m, 0.0, xs_, par=par, period=period,
                               estimator=estimator, theta_dot=rr.get("theta_dot"),
                               w0pp_dot=rr.get("w0pp_dot"), quantised=False)
        seen.update(theta_m=m.theta, w0pp_m=m.w0pp)
        return (dict(theta=m.theta, theta_dot=m.theta_dot, w0pp=m.w0pp, w0pp_dot=m.w0pp_dot),
                sens_next)

    xc, xs = zr[:n_c], zr[n_c:]
    cs = controller_sample(r, xc, xs[:n_sens], xs[n_sens:], sensors=sensors, law=law_block,
                           period=period, discrete=discrete, delay=delay,
                           cat=lambda rows: ca.vertcat(*rows))
    law_out, e = cs.law_outputs
    csig = _signals(None, law_out, e, theta_d) | seen
    update = ca.Function("rig_update", [r, zr, t_k, p, c, *extra],
                         [ca.vertcat(cs.law_next, cs.sensors_next, cs.line_next),
                          limit(cs.applied),
                          ca.vertcat(*(csig[n] for n in names))],
                         ["r", "zr", "t_k", "p", "c", *extra_names],
                         ["zr_next", "u_applied", "signals"])
    # the start of the simulated controller, from what the rig knows at its first sample: the
    # encoder's reading (quantise() of it is itself) and the arm's initial curvature
    zero = ca.SX(0.0)
    y0 = ca.vertcat(theta_m, rr.get("theta_dot", zero),
                    w_m if ideal else cc["gauge_initial"], rr.get("w0pp_dot", zero))
    n_keep = n_c + n_sens
    z_full = ca.vertcat(zr[:n_keep], ca.SX.zeros(n_rng), zr[n_keep:])
    z0 = start(y0, z_full, p)
    rig_start = ca.Function("rig_start", [r, zr, p, c],
                            [ca.vertcat(z0[:n_keep], z0[n_keep + n_rng:])],
                            ["r", "zr", "p", "c"], ["zr0"])
    return update, rig_start
