"""What an FMU contains, independent of the FMI version and interface: :class:`FmuModel`.

An :class:`FmuModel` is a set of ``casadi.Function`` objects with the fixed signatures the C core
(``fmu/c/fd_core.c``) calls, plus the tables that name every scalar.  It has

* an optional **continuous part**: states x, inputs u, held values h (written by the digital
  part), parameters p; ``ode(t, x, u, h, p) -> xdot``, ``out(t, x, u, h, p) -> yc``, one RK4
  ``substep(t, x, u, h, p, dt) -> x_next`` and, for Model Exchange, the forward directional
  derivative ``jac(t, x, u, h, p, dx, du, dh) -> (dxdot, dyc)`` and event indicators
  ``ind(t, x, u, h, p)`` (the switching surfaces of the friction model's stick band);
* an optional **digital part** sampled every ``period`` seconds: ``meas(t, x, u, p) -> m``,
  ``start(m, z, p) -> z0`` and ``update(m, z, t_k, p) -> (z_next, h, yd)``;
* with both: ``period(x, h, z, t_k, u, p)``, a whole period (sub-steps, then the sample) in one
  Function, which is what a Co-Simulation step mostly calls.

The builders map the project's systems onto that shape, calling the same Functions the in-process
simulation uses (:class:`flexdesign.closedloop.SampledParts`), so nothing is re-typed:

* :func:`sampled_closed_loop` -- plant (continuous) + digital controller with its sensors;
* :func:`sampled_plant` -- the plant alone (voltage and disturbance in);
* :func:`sampled_controller` -- the digital controller alone (true plant signals in, held
  voltage out; it reads its sensors itself: encoder quantisation, strain noise, velocity
  estimates);
* :func:`continuous_system` -- any :class:`flexdesign.system.SymbolicSystem` (continuous time).

Parameters are those the Functions depend on (found structurally); a parameter read only when
the controller starts (the noise seed) is *fixed*, the derived ones (modal data, encoder
resolution) are constants.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import casadi as ca
import numpy as np

from flexdesign.fmu.errors import FmuInputError
from flexdesign.fmu.reftable import embedded_reference, reference_phrase, sample_expression
from flexdesign.system import SymbolicSystem, Variable

__all__ = [
    "FUNCTION_NAMES",
    "FmuModel",
    "TIME_NAME",
    "U_APPLIED",
    "U_COMMAND",
    "U_DRIVE",
    "U_HOLD",
    "applied_voltage",
    "continuous_system",
    "deployed_controller",
    "law_numbers",
    "loop_state_peaks",
    "sampled_closed_loop",
    "sampled_controller",
    "sampled_plant",
    "stick_band",
    "with_nominals",
]

#: Name of the independent variable in every FMU.
TIME_NAME = "time"
#: C names of the generated functions (also their order in the generated code).
FUNCTION_NAMES = ("fd_ode", "fd_out", "fd_substep", "fd_jac", "fd_ind", "fd_meas", "fd_start",
                  "fd_update", "fd_period")

#: The command the digital controller holds at the drive's input (an output of the closed loop
#: and of the controller; with no computation delay it equals the signal ``u``).
U_COMMAND = Variable("u_command", "V", "voltage command held at the drive's input over the "
                     "sample period (zero-order hold): u computed sensors.computation_delay samples "
                     "earlier, before the drive's limit u_max and lag tau_e")
#: The voltage the drive applies to the motor (an output of the closed loop and of the plant):
#: the command limited to +-u_max and through the lag tau_e (:func:`applied_voltage`).
U_APPLIED = Variable("u_applied", "V", "voltage the drive applies to the motor: the command "
                     "limited to +-drive.u_max and through the lag drive.tau_e (the command itself "
                     "with neither)")
#: The voltage the standalone controller sends to the drive (:func:`deployed_controller`, the
#: library of ``flexdesign export-c``): the command within +-drive.u_max; the lag is the drive's.
U_DRIVE = Variable("u_drive", "V", "voltage sent to the drive: the command u_command within "
                   "+-drive.u_max (itself without a limit); the drive's lag tau_e is the drive's")


#: The same voltage as a continuous state of a Model Exchange closed loop: zero derivative,
#: re-initialized by the FMU at each sample (FMI ``reinit``), so that the importer learns through
#: ``valuesOfContinuousStatesChanged`` that the held value, and with it the derivatives, jumped.
U_HOLD = Variable("u_hold", "V", "voltage held by the zero-order hold as a continuous state "
                  "(zero derivative, re-initialized at each sample; equals u_command)")


def applied_voltage(plant, x: ca.SX, command: ca.SX, p_table: tuple[Variable, ...],
                    p: ca.SX) -> ca.SX:
    """The voltage the drive applies to the motor, from the plant state ``x`` and the held
    ``command``: the lag's state ``x_u_drive`` when the drive has a lag, else the command after
    the drive's limit (:meth:`~flexdesign.plant.Plant.drive_command`)."""
    if plant.drive_lag:
        return x[plant.drive_index]
    names = [v.name for v in p_table]
    return plant.drive_command(command, {"u_max": p[names.index("u_max")]} if plant.saturated
                               else {})


def _column(table: tuple[Variable, ...], name: str) -> ca.SX:
    return ca.SX.sym(name, len(table)) if table else ca.SX(0, 1)


@dataclass(frozen=True)
class FmuModel:
    """The content of an FMU (see the module docstring).

    Attributes
    ----------
    identifier : str
        Model identifier (C identifier, name of the binary).
    description : str
        One-line description (``modelDescription`` ``description``).
    functions : dict of str to casadi.Function
        Generated functions by C name (subset of :data:`FUNCTION_NAMES`).
    states, inputs, parameters, constants : tuple of Variable
        x, u, the settable parameters and the derived (constant) parameters, in the order of p
        (parameters first, then constants).
    fixed : frozenset of str
        Parameters that may be set only before the end of initialization.
    continuous_outputs, discrete_outputs : tuple of Variable
        yc and yd.
    discrete_states : tuple of Variable
        z; ``settable_discrete`` names those whose start value is used (the others are computed
        when the controller starts).
    n_held : int
        Size of h.
    held : tuple of Variable
        Names of h when the model has both parts: h is then also exposed as continuous states
        (after x) that the FMU re-initializes at each sample (empty otherwise).
    period : float
        Sampling period of the digital part [s] (the nominal step of a continuous model).
    substep : float
        Length of one RK4 sub-step of the continuous part [s]; a whole period is
        ``period / substep`` sub-steps.
    fixed_step : bool
        True for a digital part alone: a co-simulation step must be one period.
    bounds : tuple of (str, float)
        Outputs checked against :data:`flexdesign.simulate.BOUNDS` (divergence).
    indicators : tuple of Variable
        Event indicators of the continuous part (Model Exchange: the importer locates their
        zero crossings).
    nominals : tuple of float
        Nominal magnitude of each state (FMI ``nominal``; importers scale their absolute
        tolerances with it), 1 when unknown.
    metadata : dict
        What :mod:`flexdesign.fmu.validate` needs to rebuild the matching in-process model (JSON-able).
    """

    identifier: str
    description: str
    functions: dict[str, ca.Function]
    states: tuple[Variable, ...]
    inputs: tuple[Variable, ...]
    parameters: tuple[Variable, ...]
    constants: tuple[Variable, ...]
    fixed: frozenset[str]
    continuous_outputs: tuple[Variable, ...]
    discrete_outputs: tuple[Variable, ...]
    discrete_states: tuple[Variable, ...]
    settable_discrete: frozenset[str]
    n_held: int
    period: float
    substep: float
    fixed_step: bool
    bounds: tuple[tuple[str, float], ...]
    indicators: tuple[Variable, ...] = ()
    nominals: tuple[float, ...] = ()
    held: tuple[Variable, ...] = ()
    metadata: dict[str, Any] = field(default_factory=dict)

    @property
    def has_continuous(self) -> bool:
        """True when the model has a continuous part (``ode``, ``out``, ``substep``)."""
        return "fd_substep" in self.functions

    @property
    def has_discrete(self) -> bool:
        """True when the model has a digital part (``meas``, ``start``, ``update``)."""
        return "fd_update" in self.functions

    @property
    def outputs(self) -> tuple[Variable, ...]:
        """All outputs (continuous, then discrete)."""
        return self.continuous_outputs + self.discrete_outputs

    def output_dependencies(self) -> dict[str, tuple[tuple[str, ...], tuple[str, ...]]]:
        """States (held values included) and inputs each continuous output depends on directly
        (structurally)."""
        out: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {}
        if not self.continuous_outputs:
            return out
        f = self.functions["fd_out"]
        t, x, u, h, p = (ca.SX.sym(n, f.size1_in(i)) for i, n in enumerate("txuhp"))
        y = f(t, x, u, h, p)
        jx, ju = ca.jacobian(y, x).sparsity(), ca.jacobian(y, u).sparsity()
        jh = ca.jacobian(y, h).sparsity()
        for i, var in enumerate(self.continuous_outputs):
            out[var.name] = (tuple(s.name for j, s in enumerate(self.states) if jx.has_nz(i, j))
                             + tuple(s.name for j, s in enumerate(self.held) if jh.has_nz(i, j)),
                             tuple(s.name for j, s in enumerate(self.inputs) if ju.has_nz(i, j)))
        return out


def _finish(identifier: str, description: str, *, x: ca.SX, u: ca.SX, h: ca.SX, p: ca.SX,
            t: ca.SX, states, inputs, p_table, yc_table, ode: ca.SX | None, yc: ca.SX | None,
            substep: ca.SX | None, dt: ca.SX, disc: dict[str, Any] | None, period: float,
            sub_length: float, fixed_step: bool, metadata: dict[str, Any],
            indicators: tuple[ca.SX, tuple[Variable, ...]] | None = None,
            keep: frozenset[str] = frozenset()) -> FmuModel:
    """Restrict p to what the functions use (and the parameters named in ``keep``: the law's,
    which stay FMU variables whether its equations use them or not), build the Functions,
    classify parameters."""
    exprs = [e for e in (ode, yc, substep, indicators and indicators[0]) if e is not None]
    if disc is not None:
        exprs += [disc["m"], disc["z0"], disc["z_next"], disc["h"], disc["yd"]]
    used = [any(ca.depends_on(e, p[i]) for e in exprs) for i in range(p.numel())]
    in_start = [disc is not None and ca.depends_on(disc["z0"], p[i]) for i in range(p.numel())]
    elsewhere = [any(ca.depends_on(e, p[i]) for e in exprs if disc is None
                     or e is not disc["z0"]) for i in range(p.numel())]
    kept = [i for i in range(p.numel()) if used[i] or p_table[i].name in keep]
    order = [i for i in kept if not p_table[i].derived] + [i for i in kept if p_table[i].derived]
    p_new = ca.SX.sym("p", len(order)) if order else ca.SX(0, 1)
    p_sub = ca.vertcat(*(p_new[order.index(i)] if i in order else ca.SX(p_table[i].value)
                         for i in range(p.numel()))) if p.numel() else ca.SX(0, 1)

    def sub(expr: ca.SX) -> ca.SX:
        return ca.substitute(expr, p, p_sub) if p.numel() else expr

    functions: dict[str, ca.Function] = {}
    if ode is not None:
        ode_s, yc_s = sub(ode), sub(yc)
        functions["fd_ode"] = ca.Function("fd_ode", [t, x, u, h, p_new], [ode_s],
                                          ["t", "x", "u", "h", "p"], ["xdot"])
        functions["fd_out"] = ca.Function("fd_out", [t, x, u, h, p_new], [yc_s],
                                          ["t", "x", "u", "h", "p"], ["yc"])
        functions["fd_substep"] = ca.Function("fd_substep", [t, x, u, h, p_new, dt],
                                              [sub(substep)],
                                              ["t", "x", "u", "h", "p", "dt"], ["x_next"])
        dx, du, dh = (ca.SX.sym(n, v.numel()) for n, v in (("dx", x), ("du", u), ("dh", h)))
        xu, dxu = ca.vertcat(x, u, h), ca.vertcat(dx, du, dh)
        functions["fd_jac"] = ca.Function(
            "fd_jac", [t, x, u, h, p_new, dx, du, dh],
            [ca.jtimes(ode_s, xu, dxu), ca.jtimes(yc_s, xu, dxu)],
            ["t", "x", "u", "h", "p", "dx", "du", "dh"], ["dxdot", "dyc"])
        if indicators is not None:
            functions["fd_ind"] = ca.Function("fd_ind", [t, x, u, h, p_new],
                                              [sub(indicators[0])],
                                              ["t", "x", "u", "h", "p"], ["ind"])
    disc_tables: dict[str, Any] = {"outputs": (), "states": (), "settable": frozenset(), "nh": 0}
    if disc is not None:
        m_sym, z, t_k = disc["m_sym"], disc["z"], disc["t_k"]
        functions["fd_meas"] = ca.Function("fd_meas", [t, x, u, p_new], [sub(disc["m"])],
                                           ["t", "x", "u", "p"], ["m"])
        functions["fd_start"] = ca.Function("fd_start", [m_sym, z, p_new], [sub(disc["z0"])],
                                            ["m", "z", "p"], ["z0"])
        functions["fd_update"] = ca.Function(
            "fd_update", [m_sym, z, t_k, p_new],
            [sub(disc["z_next"]), sub(disc["h"]), sub(disc["yd"])],
            ["m", "z", "t_k", "p"], ["z_next", "h", "yd"])
        if ode is not None:
            functions["fd_period"] = _period(functions, period, sub_length)
        settable = frozenset(v.name for i, v in enumerate(disc["z_table"])
                             if ca.is_equal(disc["z0"][i], z[i]))
        disc_tables = {"outputs": disc["yd_table"], "states": disc["z_table"],
                       "settable": settable, "nh": disc["h"].numel()}
    parameters = tuple(p_table[i] for i in order if not p_table[i].derived)
    constants = tuple(p_table[i] for i in order if p_table[i].derived)
    fixed = frozenset(p_table[i].name for i in order if in_start[i] and not elsewhere[i])
    from flexdesign.simulate import BOUNDS

    names = {v.name for v in (*yc_table, *disc_tables["outputs"])}
    bounds = tuple((name, float(b)) for name, b in BOUNDS.items() if name in names)
    return FmuModel(identifier=identifier, description=description, functions=functions,
                    states=tuple(states), inputs=tuple(inputs), parameters=parameters,
                    constants=constants, fixed=fixed, continuous_outputs=tuple(yc_table),
                    discrete_outputs=tuple(disc_tables["outputs"]),
                    discrete_states=tuple(disc_tables["states"]),
                    settable_discrete=disc_tables["settable"], n_held=disc_tables["nh"],
                    period=float(period), substep=float(sub_length), fixed_step=fixed_step,
                    bounds=bounds, indicators=indicators[1] if indicators else (),
                    held=disc["h_table"] if disc is not None and ode is not None else (),
                    metadata=metadata)


def _period(functions: dict[str, ca.Function], period: float, sub_length: float) -> ca.Function:
    """One whole period of a model with both parts, as one Function (the pieces inlined, as in
    ``SampledLoop.step``): ``period(x, h, z, t_k, u, p) -> (x_k, z_next, h_k, yd_k, yc_k)`` --
    the plant from the previous sample to t_k with h held, then the sample at t_k."""
    n = int(round(period / sub_length))
    if abs(n * sub_length - period) > 1e-12 * period:
        raise FmuInputError(f"period {period} is not a whole number of sub-steps {sub_length}")
    sub, meas, update, out = (functions[k] for k in ("fd_substep", "fd_meas", "fd_update",
                                                     "fd_out"))
    x, h, z, t_k, u, p = (ca.SX.sym(name, size) for name, size in (
        ("x", sub.size1_in(1)), ("h", sub.size1_in(3)), ("z", update.size1_in(1)),
        ("t_k", 1), ("u", sub.size1_in(2)), ("p", sub.size1_in(4))))
    t_prev = t_k - period
    xk = x
    for i in range(n):
        xk = sub(t_prev + i * sub_length, xk, u, h, p, sub_length)
    z_next, h_k, yd = update(meas(t_k, xk, u, p), z, t_k, p)
    return ca.Function("fd_period", [x, h, z, t_k, u, p],
                       [xk, z_next, h_k, yd, out(t_k, xk, u, h_k, p)],
                       ["x", "h", "z", "t_k", "u", "p"], ["x_k", "z_next", "h_k", "yd", "yc"])


def stick_band(plant, x: ca.SX, p_table: tuple[Variable, ...],
               p: ca.SX) -> tuple[ca.SX, tuple[Variable, ...]] | None:
    """Event indicators of the static friction model: the hub velocity at the edges of the
    Karnopp stick band, ``theta_dot -/+ v_stick`` (None for LuGre, which is smooth).

    The friction torque switches between sticking and sliding where they cross zero; a Model
    Exchange importer that locates the crossings integrates across the switch exactly.
    ``x`` starts with the plant state (``x_theta_dot`` at index N + 1).
    """
    if plant.friction_model != "static":
        return None
    v = x[plant.n_modes + 1]
    v_stick = p[[var.name for var in p_table].index("v_stick")]
    return (ca.vertcat(v - v_stick, v + v_stick),
            (Variable("stick_band_upper", "rad/s", "hub velocity minus v_stick (event indicator "
                      "of the friction switch)"),
             Variable("stick_band_lower", "rad/s", "hub velocity plus v_stick (event indicator "
                      "of the friction switch)")))


def _defined(expr: ca.SX, table: tuple[Variable, ...]) -> list[int]:
    """Indices of the entries of ``expr`` that are not constant NaN (estimates a controller
    variant does not have)."""
    return [i for i in range(len(table)) if not (expr[i].is_constant()
                                                 and math.isnan(float(expr[i])))]


def _loop_metadata(loop, kind: str) -> dict[str, Any]:
    out = {"kind": kind, "timing": "sampled", "controller": loop.law.name,
           "modes": loop.plant.n_modes, "ideal": loop.ideal, "substeps": loop.substeps,
           "period": loop.period, "computation_delay": loop.n_delay,
           "velocity_estimator": loop.estimator, "structure_key": list(loop.key)}
    if loop.reference is not None and kind in ("closed-loop", "controller"):
        out["reference"] = embedded_reference(loop.reference, timing="sampled",
                                              loop=loop).metadata()
    return out


def _reference_phrase(loop, kind: str) -> str:
    """What a sampled model's description says of its reference (the file's table it carries,
    or the paper's trajectory)."""
    embedded = (embedded_reference(loop.reference, timing="sampled", loop=loop)
                if loop.reference is not None else None)
    return reference_phrase(kind, "sampled", embedded)


def law_numbers(law) -> frozenset[str]:
    """The law's numbers of the loop by symbol name: parameters of the closed-loop and the
    controller FMUs even where the law's equations do not use them (the README's promise: every
    parameter of the law is a variable of the FMU)."""
    return frozenset(q.symbol for q in law.parameters if q.in_loop)


def _controller_tables(loop):
    by_name = {v.name: v for v in loop.signals}
    return tuple(by_name[n] for n in loop.controller_signals)


def _digital_part(loop, m: ca.SX, z: ca.SX, p: ca.SX, t_k: ca.SX, m_sym: ca.SX, *,
                  update=None, start=None, z_table=None,
                  output: Variable = U_COMMAND) -> dict[str, Any]:
    """The digital part of a model from the loop's controller sample (``update``, ``start``:
    its simulated sensors by default, or the rig's readings; ``output``: what its voltage is).

    A loop whose step takes a file's reference as per-sample inputs r_k gets them from the
    table the model carries (:func:`flexdesign.fmu.reftable.sample_expression`): the same
    samples as the in-process run, looked up by t_k."""
    parts = loop.parts
    extra = [sample_expression(loop, t_k)] if update is None and loop.inputs else []
    update = update or parts.update
    z_next, command, csig = update(m_sym, z, t_k, p, *extra)
    c_table = _controller_tables(loop)
    keep = _defined(csig, c_table)
    yd = ca.vertcat(*(csig[i] for i in keep), command)
    return {"m": m, "m_sym": m_sym, "z": z, "t_k": t_k, "z0": (start or parts.start)(m_sym, z, p),
            "z_next": z_next, "h": command, "h_table": (U_HOLD,), "yd": yd,
            "yd_table": tuple(c_table[i] for i in keep) + (output,),
            "z_table": loop.states[loop.n_plant:] if z_table is None else z_table}


def sampled_closed_loop(loop, *, identifier: str = "closed_loop") -> FmuModel:
    """The digital closed loop of a :class:`~flexdesign.closedloop.SampledLoop`: plant
    (continuous part; input ``tau_d``) and controller with its sensors (digital part).

    Outputs: the plant signals and ``u_applied`` (the voltage at the motor) at any time, the
    controller signals and ``u_command`` (the held command) from the last sample.
    """
    from flexdesign.closedloop import MEASURED, PLANT_SIGNALS

    parts = loop.parts
    xp_table = loop.states[:loop.n_plant]
    x, p = _column(xp_table, "x"), _column(loop.parameters, "p")
    t, dt, t_k = ca.SX.sym("t"), ca.SX.sym("dt"), ca.SX.sym("t_k")
    u, h = ca.SX.sym("u", 1), ca.SX.sym("h", 1)
    z = _column(loop.states[loop.n_plant:], "z")
    by_name = {v.name: v for v in loop.signals}
    m_sym = ca.SX.sym("m", len(MEASURED))
    disc = _digital_part(loop, parts.measure(x, p), z, p, t_k, m_sym)
    return _finish(
        identifier, f"flexible arm + {loop.law.name} digital controller at "
        f"{1 / loop.period:g} Hz (sensors, ZOH, delay {loop.n_delay}); "
        f"{_reference_phrase(loop, 'closed-loop')}",
        x=x, u=u, h=h, p=p, t=t, states=xp_table,
        inputs=(Variable("tau_d", "V", "external disturbance torque at the hub", 0.0),),
        p_table=loop.parameters,
        yc_table=tuple(by_name[n] for n in PLANT_SIGNALS) + (U_APPLIED,),
        ode=parts.ode(x, h, u, p),
        yc=ca.vertcat(parts.plant_signals(x, h, u, p),
                      applied_voltage(loop.plant, x, h, loop.parameters, p)),
        substep=parts.substep(x, h, u, p, dt), dt=dt, disc=disc, period=loop.period,
        sub_length=loop.period / loop.substeps, fixed_step=False,
        metadata=_loop_metadata(loop, "closed-loop"),
        indicators=stick_band(loop.plant, x, loop.parameters, p), keep=law_numbers(loop.law))


def sampled_plant(loop, *, identifier: str = "plant") -> FmuModel:
    """The plant of a sampled loop alone: inputs ``u`` [V] and ``tau_d`` [V] held over each step;
    outputs the true signals the controller's sensors read
    (:data:`~flexdesign.closedloop.MEASURED`), the tip deflection, the joint friction and the
    voltage the drive applies."""
    from flexdesign.closedloop import MEASURED

    parts = loop.parts
    xp_table = loop.states[:loop.n_plant]
    x, p = _column(xp_table, "x"), _column(loop.parameters, "p")
    t, dt = ca.SX.sym("t"), ca.SX.sym("dt")
    u = ca.SX.sym("u", 2)
    by_name = {v.name: v for v in loop.signals}
    psig = parts.plant_signals(x, u[0], u[1], p)
    yc = ca.vertcat(parts.measure(x, p), psig[3], psig[4],
                    applied_voltage(loop.plant, x, u[0], loop.parameters, p))
    yc_table = tuple(Variable(v.name, v.unit, v.description.replace(" (read by the encoder)", "")
                              .replace(" (read by the exact estimator)", ""))
                     for v in MEASURED) + (by_name["w_tip"], by_name["friction"], U_APPLIED)
    return _finish(
        identifier, "flexible-link arm with joint friction (voltage in)", x=x, u=u,
        h=ca.SX(0, 1), p=p, t=t, states=xp_table,
        inputs=(Variable("u", "V", "voltage command at the drive's input (the motor voltage (49) "
                         "with no drive limit or lag), held over each communication step", 0.0),
                Variable("tau_d", "V", "external disturbance torque at the hub", 0.0)),
        p_table=loop.parameters, yc_table=yc_table, ode=parts.ode(x, u[0], u[1], p), yc=yc,
        substep=parts.substep(x, u[0], u[1], p, dt), dt=dt, disc=None, period=loop.period,
        sub_length=loop.period / loop.substeps, fixed_step=False,
        metadata=_loop_metadata(loop, "plant"),
        indicators=stick_band(loop.plant, x, loop.parameters, p))


def sampled_controller(loop, *, identifier: str = "controller") -> FmuModel:
    """The digital controller of a sampled loop alone.

    Inputs: the true plant signals of :data:`~flexdesign.closedloop.MEASURED` (the controller
    does its own encoder quantisation, strain noise and velocity estimation, as its I/O board
    does).  Outputs: ``u_command`` (the voltage command to the drive) and the controller signals.  It
    executes one update per period, at the start of each co-simulation step, from the inputs
    at that communication point; the results are outputs at the end of the step.
    """
    from flexdesign.closedloop import MEASURED

    u = ca.SX.sym("y", len(MEASURED))
    p = _column(loop.parameters, "p")
    t, dt, t_k = ca.SX.sym("t"), ca.SX.sym("dt"), ca.SX.sym("t_k")
    z = _column(loop.states[loop.n_plant:], "z")
    m_sym = ca.SX.sym("m", len(MEASURED))
    disc = _digital_part(loop, u, z, p, t_k, m_sym)
    return _finish(
        identifier, f"{loop.law.name} digital controller at {1 / loop.period:g} Hz with its "
        f"sensors (encoder, strain gauge, velocity estimates), delay {loop.n_delay}; "
        f"{_reference_phrase(loop, 'controller')}",
        x=ca.SX(0, 1), u=u, h=ca.SX(0, 1), p=p, t=t, states=(), inputs=MEASURED,
        p_table=loop.parameters, yc_table=(), ode=None, yc=None, substep=None, dt=dt, disc=disc,
        period=loop.period, sub_length=loop.period, fixed_step=True,
        metadata=_loop_metadata(loop, "controller"), keep=law_numbers(loop.law))


def deployed_controller(loop, calibration: tuple[Variable, ...], *,
                        identifier: str = "controller") -> FmuModel:
    """The digital controller of a sampled loop as it runs on the arm
    (:mod:`flexdesign.fmu.standalone`): :func:`sampled_controller` with the rig's readings
    (:func:`flexdesign.sensors.rig_reading_variables`: encoder count, gauge A/D reading) in
    place of the true signals, no noise generator, and the calibration ``calibration``
    (:func:`flexdesign.sensors.rig_calibration_variables`) as more parameters after the loop's.
    Its output ``u_drive`` (:data:`U_DRIVE`) is the voltage to the drive (the command within
    the drive's limit, when it has one).
    """
    from flexdesign.sensors import rig_reading_variables

    readings = rig_reading_variables(ideal=loop.ideal, estimator=loop.estimator)
    rig_update, rig_start = loop.parts.rig_update, loop.parts.rig_start
    r = ca.SX.sym("r", len(readings))
    p = _column(loop.parameters + calibration, "p")
    n_p = len(loop.parameters)
    p_loop, c = p[:n_p], p[n_p:]
    t, dt, t_k = ca.SX.sym("t"), ca.SX.sym("dt"), ca.SX.sym("t_k")
    n_keep = loop.n_controller + loop.n_sensor
    z_table = loop.states[loop.n_plant:][:n_keep] + loop.states[loop.n_plant:][n_keep + loop.n_rng:]
    z = _column(z_table, "z")
    disc = _digital_part(loop, r, z, p, t_k, r, z_table=z_table,
                         update=lambda m_, z_, t_, _p: rig_update(m_, z_, t_, p_loop, c),
                         start=lambda m_, z_, _p: rig_start(m_, z_, p_loop, c), output=U_DRIVE)
    return _finish(
        identifier, f"{loop.law.name} digital controller at {1 / loop.period:g} Hz on the rig's "
        f"readings (encoder count, gauge A/D), delay {loop.n_delay}",
        x=ca.SX(0, 1), u=r, h=ca.SX(0, 1), p=p, t=t, states=(), inputs=readings,
        p_table=loop.parameters + calibration, yc_table=(), ode=None, yc=None, substep=None,
        dt=dt, disc=disc, period=loop.period, sub_length=loop.period, fixed_step=True,
        metadata=_loop_metadata(loop, "deployed controller"), keep=law_numbers(loop.law))


def continuous_system(system: SymbolicSystem, *, identifier: str | None = None,
                      step: float = 1e-3, substep: float | None = None,
                      metadata: dict[str, Any] | None = None, plant=None,
                      keep: frozenset[str] = frozenset()) -> FmuModel:
    """A continuous-time :class:`~flexdesign.system.SymbolicSystem` (no digital part).

    Parameters
    ----------
    system : SymbolicSystem
        The system; its tables name every variable.
    identifier : str, optional
        Model identifier (default ``system.name``).
    step : float
        Nominal communication step [s] (``DefaultExperiment stepSize`` of a Co-Simulation FMU).
    substep : float, optional
        RK4 sub-step of a Co-Simulation FMU [s] (default ``step / 4``).
    metadata : dict, optional
        Stored in the FMU for :mod:`flexdesign.fmu.validate`.
    plant : Plant, optional
        When the state starts with this plant's state: its friction switch becomes the event
        indicators (:func:`stick_band`).
    keep : frozenset of str
        Parameters kept as FMU variables even where no expression uses them (the law's,
        :func:`law_numbers`); the others that none uses are left out.

    Raises
    ------
    FmuInputError
        An output that is constant NaN/inf (not defined for this system).
    """
    if system.period:
        raise FmuInputError(f"{system.name}: a discrete-time system (a discrete-time law) has no "
                            "continuous timing; export it with sampled timing")
    undefined = [v.name for i, v in enumerate(system.outputs)
                 if system.output[i].is_constant() and not math.isfinite(float(system.output[i]))]
    if undefined:
        # The FMU reports a non-finite value as an error, so such an output could never be read.
        raise FmuInputError(f"{system.name}: outputs {undefined} are constant NaN/inf "
                            f"(not defined for this system)")
    f = system.function()
    t, dt = ca.SX.sym("t"), ca.SX.sym("dt")
    x, u, p = (_column(table, n) for table, n in ((system.states, "x"), (system.inputs, "u"),
                                                   (system.parameters, "p")))
    ode, yc = f(t, x, u, p)

    def rhs(tt: ca.SX, xx: ca.SX) -> ca.SX:
        return f(tt, xx, u, p)[0]

    k1 = rhs(t, x)
    k2 = rhs(t + dt / 2, x + dt / 2 * k1)
    k3 = rhs(t + dt / 2, x + dt / 2 * k2)
    k4 = rhs(t + dt, x + dt * k3)
    x_next = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return _finish(identifier or system.name, system.description, x=x, u=u, h=ca.SX(0, 1), p=p,
                   t=t, states=system.states, inputs=system.inputs, p_table=system.parameters,
                   yc_table=system.outputs, ode=ode, yc=yc, substep=x_next, dt=dt, disc=None,
                   period=step, sub_length=step / 4 if substep is None else substep,
                   fixed_step=False, metadata=dict(metadata or {"timing": "continuous"}),
                   indicators=None if plant is None else stick_band(plant, x, system.parameters,
                                                                    p), keep=keep)


def with_nominals(model: FmuModel, peaks: dict[str, float]) -> FmuModel:
    """The model with state nominals from observed peak magnitudes by state name: the power of
    ten nearest to each peak (1 for states not given or that stay at zero)."""
    nominal = []
    for v in model.states:
        peak = abs(float(peaks.get(v.name, 0.0)))
        nominal.append(10.0 ** round(math.log10(peak)) if peak > 0 else 1.0)
    return replace(model, nominals=tuple(nominal))


def loop_state_peaks(loop, *, duration: float = 10.0) -> dict[str, float]:
    """Peak magnitude of each state of a sampled loop over its first ``duration`` seconds at the
    nominal parameters (CasADi ``mapaccum`` of the step; a diverging loop gives up to its
    divergence)."""
    n = max(1, int(round(duration / loop.period)))
    acc = loop.step.mapaccum("peaks", n)
    t = np.arange(n) * loop.period
    rows = (loop.input_rows(t).T,) if loop.inputs else ()   # a file's reference at the samples
    xs, _ = acc(loop.x0, t, np.tile(loop.p0[:, None], (1, n)), *rows)
    xs = np.asarray(xs)
    finite = np.where(np.isfinite(xs), np.abs(xs), 0.0)
    return {v.name: float(finite[i].max()) for i, v in enumerate(loop.states)}
