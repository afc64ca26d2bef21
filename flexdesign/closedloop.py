"""The plant, the controller and the closed loop as CasADi expressions: built once, reused everywhere.

- :func:`plant_system` - voltage and disturbance torque in, hub and strain signals out.
- :func:`controller_system` - continuous-time controller: measurements and reference in, voltage out.
- :func:`closed_loop_system` - plant + continuous controller + reference trajectory (ideal sensors).
- :func:`sampled_loop` - one controller sample of the digital loop as a ``casadi.Function``: sensors,
  control law, zero-order hold, plant integrated over the sampling period with RK4 sub-steps.

All four use the same expression builders (:meth:`flexdesign.plant.Plant.equations`,
:func:`flexdesign.controller.control_law`, :func:`flexdesign.trajectory.reference_expressions`), and
every parameter is a symbol, so simulation, linearisation (``analysis``) and FMU export (``fmu``) work
on the same equations and can change parameters without rebuilding.
"""

from __future__ import annotations

from dataclasses import dataclass
from math import ceil, pi

import casadi as ca
import numpy as np

from .controller import (
    ESTIMATES,
    ControllerVariant,
    control_law,
    controller_parameter_variables,
    controller_state_variables,
    controller_variant,
)
from .errors import ParameterError
from .params import ParameterSet, TrajectoryParams, field_info
from .plant import Plant, build_plant
from .sensors import measure, sensor_state_variables
from .system import SymbolicSystem, Variable
from .trajectory import reference_expressions

__all__ = [
    "SIGNALS",
    "plant_system",
    "controller_system",
    "closed_loop_system",
    "SampledLoop",
    "sampled_loop",
]

#: Signals recorded by the simulations and output by the closed-loop system, with units.
SIGNALS: tuple[Variable, ...] = (
    Variable("theta", "rad", "hub angle"),
    Variable("theta_dot", "rad/s", "hub angular velocity"),
    Variable("theta_d", "rad", "desired hub angle (51)"),
    Variable("e", "rad", "tracking error theta - theta_d (14)"),
    Variable("u", "V", "control voltage (22)"),
    Variable("w0pp", "1/m", "root curvature w''(0) (strain-gauge signal)"),
    Variable("w_tip", "m", "tip deflection w(l)"),
    Variable("s", "rad/s", "sliding surface (15)"),
    Variable("s_hat", "rad/s", "filtered sliding surface (24)"),
    Variable("J_h_hat", "V.s2/rad", "estimate of J_h"),
    Variable("EI_hat", "V.m", "estimate of EI"),
    Variable("F_C_hat", "V", "estimate of F_C"),
    Variable("F_SC_hat", "V", "estimate of F_SC"),
    Variable("F_V_hat", "V.s/rad", "estimate of F_V"),
    Variable("friction", "V", "joint friction torque"),
)
_SIGNAL_NAMES = tuple(v.name for v in SIGNALS)


def _symbols(table: tuple[Variable, ...]) -> tuple[ca.SX, dict[str, ca.SX]]:
    syms = [ca.SX.sym(v.name) for v in table]
    return (ca.vertcat(*syms) if syms else ca.SX(0, 1)), {v.name: s for v, s in
                                                           zip(table, syms, strict=True)}


def _trajectory_variables(traj: TrajectoryParams) -> tuple[Variable, ...]:
    out = []
    for name in ("t_m", "t_f", "R"):
        info = field_info(TrajectoryParams, name)
        out.append(Variable(name, info.unit, info.doc, getattr(traj, name), info.min, info.max,
                            info.min_exclusive))
    return tuple(out)


def plant_system(params: ParameterSet, *, modes: int | None = None,
                 plant: Plant | None = None) -> SymbolicSystem:
    """Plant as a symbolic system: inputs ``u`` [V], ``tau_d`` [V]; outputs theta, theta_dot, w0pp,
    w0pp_dot, w_tip (all depend on the state only)."""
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
        Variable("w0pp", "1/m", "root curvature w''(0)"),
        Variable("w0pp_dot", "1/(m.s)", "rate of the root curvature"),
        Variable("w_tip", "m", "tip deflection w(l)"),
    )
    y = ca.vertcat(out.theta, out.theta_dot, out.w0pp, out.w0pp_dot, out.w_tip)
    return SymbolicSystem("plant", "flexible-link arm with joint friction (voltage in)",
                          ca.SX.sym("t"), x, u, p, out.ode, y, states, inputs, p_table, outputs)


def controller_system(params: ParameterSet, *, controller: str = "adaptive") -> SymbolicSystem:
    """Continuous-time controller: inputs measurements and reference, output voltage ``u``."""
    variant = controller_variant(controller, params)
    states = controller_state_variables(params)
    xc, _ = _symbols(states)
    inputs = (
        Variable("theta", "rad", "measured hub angle", 0.0),
        Variable("theta_dot", "rad/s", "measured hub angular velocity", 0.0),
        Variable("w0pp", "1/m", "measured root curvature w''(0)", 0.0),
        Variable("w0pp_dot", "1/(m.s)", "measured rate of the root curvature", 0.0),
        Variable("theta_d", "rad", "desired hub angle", 0.0),
        Variable("theta_d_dot", "rad/s", "desired hub angular velocity", 0.0),
        Variable("theta_d_ddot", "rad/s2", "desired hub angular acceleration", 0.0),
    )
    u, m = _symbols(inputs)
    p_table = controller_parameter_variables(params)
    p, par = _symbols(p_table)
    c = control_law(xc, par=par, variant=variant, **m)
    outputs = (Variable("u", "V", "control voltage (22)"),
               Variable("s", "rad/s", "sliding surface (15)"),
               Variable("e", "rad", "tracking error (14)"))
    return SymbolicSystem("controller", f"{variant.name} controller (continuous time)",
                          ca.SX.sym("t"), xc, u, p, c.xdot, ca.vertcat(c.u, c.s, c.e), states,
                          inputs, p_table, outputs)


def _signal_vector(values: dict[str, ca.SX]) -> ca.SX:
    return ca.vertcat(*(values[n] for n in _SIGNAL_NAMES))


def _loop_tables(params: ParameterSet, plant: Plant) -> tuple[tuple[Variable, ...], ...]:
    return (plant.state_variables(), controller_state_variables(params),
            plant.parameter_variables() + controller_parameter_variables(params)
            + _trajectory_variables(params.trajectory))


def closed_loop_system(params: ParameterSet, *, controller: str = "adaptive",
                       modes: int | None = None, plant: Plant | None = None) -> SymbolicSystem:
    """Plant + continuous-time controller + reference trajectory, ideal sensors.

    State ``[plant states, controller states]``; input ``tau_d``; outputs :data:`SIGNALS`.
    """
    plant = plant or build_plant(params, modes=modes)
    variant = controller_variant(controller, params)
    xp_table, xc_table, p_table = _loop_tables(params, plant)
    xp, _ = _symbols(xp_table)
    xc, _ = _symbols(xc_table)
    inputs = (Variable("tau_d", "V", "external disturbance torque at the hub", 0.0),)
    u, uu = _symbols(inputs)
    p, par = _symbols(p_table)
    t = ca.SX.sym("t")
    ref = reference_expressions(t, t_m=par["t_m"], t_f=par["t_f"], R=par["R"])
    u_sym = ca.SX.sym("u_cmd")
    po = plant.equations(xp, u_sym, uu["tau_d"], par)
    c = control_law(xc, theta=po.theta, theta_dot=po.theta_dot, w0pp=po.w0pp,
                    w0pp_dot=po.w0pp_dot, theta_d=ref[0], theta_d_dot=ref[1],
                    theta_d_ddot=ref[2], par=par, variant=variant)
    ode = ca.substitute(ca.vertcat(po.ode, c.xdot), u_sym, c.u)
    sig = _signals(po, c, xc, ref[0], variant)
    y = ca.substitute(_signal_vector(sig), u_sym, c.u)
    return SymbolicSystem("closed_loop", f"flexible arm + {variant.name} controller + trajectory",
                          t, ca.vertcat(xp, xc), u, p, ode, y, xp_table + xc_table, inputs,
                          p_table, SIGNALS)


def _signals(po, c, xc: ca.SX, theta_d: ca.SX, variant: ControllerVariant) -> dict[str, ca.SX]:
    sig = {"theta": po.theta, "theta_dot": po.theta_dot, "theta_d": theta_d, "e": c.e,
           "u": c.u, "w0pp": po.w0pp, "w_tip": po.w_tip, "s": c.s, "s_hat": xc[1],
           "friction": po.friction}
    for i, name in enumerate(ESTIMATES):
        sig[f"{name}_hat"] = xc[2 + i] if name in variant.estimates else ca.SX(np.nan)
    return sig


@dataclass(frozen=True)
class SampledLoop:
    """One sample of the digital closed loop.

    Attributes
    ----------
    step : casadi.Function
        ``step(X, t_k, noise_k, p) -> (X_next, signals_k)`` with X = [plant; controller; sensor]
        states, ``noise_k`` the strain-gauge noise sample, ``p`` the parameter vector (order of
        ``parameters``) and ``signals_k`` the :data:`SIGNALS` at t_k (before the update).
    states, parameters : tuple of Variable
        Tables of X and p.
    n_plant, n_controller : int
        Sizes of the plant and controller parts of X.
    period : float
        Sampling period h, s.
    substeps : int
        RK4 sub-steps per sampling period.
    variant : ControllerVariant
        Controller structure.
    plant : Plant
        Plant structure.
    ideal : bool
        True when the controller sees exact signals.
    """

    step: ca.Function
    states: tuple[Variable, ...]
    parameters: tuple[Variable, ...]
    n_plant: int
    n_controller: int
    period: float
    substeps: int
    variant: ControllerVariant
    plant: Plant
    ideal: bool

    @property
    def p0(self) -> np.ndarray:
        """Nominal parameter vector."""
        return np.array([v.value for v in self.parameters])


def default_substeps(params: ParameterSet, plant: Plant) -> int:
    """RK4 sub-steps per sample so that h_sub * (fastest rate of the plant) <= 0.5.

    The fastest rates are the highest modal frequency of the free-hub arm (estimated as 1.1 times
    the highest clamped-hub one, which it exceeds only slightly for the higher modes), the
    stick-arrest rate 1/t_stick of the static friction model, and, for LuGre, the bristle rates
    sigma_0 |v|/F_C (at 3 rad/s) and sigma_1 / J_h.
    """
    rates = [2 * pi * 1.1 * plant.modal_frequencies_hz().max()]
    fp = params.friction
    if fp.model == "lugre":
        rates += [fp.sigma_0 * 3.0 / max(params.plant.F_C, 1e-3), fp.sigma_1 / params.plant.J_h]
    else:
        rates.append(1.0 / fp.t_stick)
    return max(2, ceil(params.sensors.period * max(rates) / 0.5))


def sampled_loop(params: ParameterSet, *, controller: str = "adaptive", modes: int | None = None,
                 ideal: bool | None = None, substeps: int | None = None,
                 plant: Plant | None = None) -> SampledLoop:
    """Build one sample of the digital loop (sensors, ZOH, plant integrated with RK4 sub-steps).

    Parameters
    ----------
    params : ParameterSet
        Parameter set (sampling, sensors and structure are taken from it).
    controller : str
        One of :data:`flexdesign.controller.CONTROLLERS`.
    modes : int, optional
        Number of assumed modes (default ``params.link.modes``).
    ideal : bool, optional
        Exact measurements (default ``params.sensors.ideal``).
    substeps : int, optional
        RK4 sub-steps per sampling period (default :func:`default_substeps`).
    """
    plant = plant or build_plant(params, modes=modes)
    variant = controller_variant(controller, params)
    ideal = params.sensors.ideal if ideal is None else bool(ideal)
    n_sub = default_substeps(params, plant) if substeps is None else int(substeps)
    if n_sub < 1:
        raise ParameterError(f"substeps: must be an integer >= 1, got {n_sub}")
    h = params.sensors.period
    xp_table, xc_table, p_table = _loop_tables(params, plant)
    delay = params.sensors.computation_delay
    xs_table = sensor_state_variables() + tuple(
        Variable(f"x_u_delay_{j + 1}", "V", f"control voltage computed {j + 1} samples ago", 0.0)
        for j in range(delay))
    xp, _ = _symbols(xp_table)
    xc, _ = _symbols(xc_table)
    xs, _ = _symbols(xs_table)
    p, par = _symbols(p_table)
    t_k, noise = ca.SX.sym("t_k"), ca.SX.sym("noise_k")
    u_sym, tau0 = ca.SX.sym("u_cmd"), ca.SX(0)
    po = plant.equations(xp, u_sym, tau0, par)
    n_sens = len(sensor_state_variables())
    if ideal:
        meas = dict(theta=po.theta, theta_dot=po.theta_dot, w0pp=po.w0pp, w0pp_dot=po.w0pp_dot)
        xs_next = xs[:n_sens]
    else:
        m, xs_next = measure(po.theta, po.w0pp, noise, xs[:n_sens], sensors=params.sensors)
        meas = dict(theta=m.theta, theta_dot=m.theta_dot, w0pp=m.w0pp, w0pp_dot=m.w0pp_dot)
    ref = reference_expressions(t_k, t_m=par["t_m"], t_f=par["t_f"], R=par["R"])
    c = control_law(xc, theta_d=ref[0], theta_d_dot=ref[1], theta_d_ddot=ref[2], par=par,
                    variant=variant, **meas)
    # computation delay: the voltage applied now was computed `delay` samples ago (shift register)
    applied = xs[n_sens + delay - 1] if delay else c.u
    xs_next = ca.vertcat(xs_next, c.u, xs[n_sens:n_sens + delay - 1]) if delay else xs_next
    # zero-order hold: the plant sees the applied voltage for the whole period; RK4 sub-steps
    f = ca.Function("f", [xp, u_sym, p], [po.ode])
    hs = h / n_sub
    x = xp
    for _ in range(n_sub):
        k1 = f(x, applied, p)
        k2 = f(x + hs / 2 * k1, applied, p)
        k3 = f(x + hs / 2 * k2, applied, p)
        k4 = f(x + hs * k3, applied, p)
        x = x + hs / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    xc_next = xc + h * c.xdot
    sig = ca.substitute(_signal_vector(_signals(po, c, xc, ref[0], variant)), u_sym, applied)
    X = ca.vertcat(xp, xc, xs)
    step = ca.Function("step", [X, t_k, noise, p], [ca.vertcat(x, xc_next, xs_next), sig],
                       ["X", "t_k", "noise_k", "p"], ["X_next", "signals"])
    return SampledLoop(step=step, states=xp_table + xc_table + xs_table, parameters=p_table,
                       n_plant=len(xp_table), n_controller=len(xc_table), period=h,
                       substeps=n_sub, variant=variant, plant=plant, ideal=ideal)
