"""Adaptive filtered PIDS controller with friction compensation, and its baselines.

Controller state (continuous time; the sampled controller integrates the same derivatives with the
forward-Euler rule over one sampling period):

    xc = [e_I, s_hat, J_h_hat, EI_hat, F_C_hat, F_SC_hat, F_V_hat]

(state variables are named ``x_e_I``, ``x_s_hat``, ``x_J_h_hat``, ...).

Equations (paper numbers), with e = theta - theta_d (14) and M_0 = EI_g w''(0) the root moment
measured by the strain gauge (EI_g: the gauge's moment calibration, nominally EI):

    s            = (e_dot + Lambda e) + k (e + Lambda e_I) - k_m M_0                    (15)
    e_I_dot      = e                                                                    (16)
    theta_r_ddot = (theta_d_ddot - Lambda e_dot) - k (e_dot + Lambda e) + k_m M_0_dot   (18)
    y            = [theta_r_ddot, -w''(0), S_1(v)]                                      (21), (42)
    u            = y^T p_hat - k_r |M_0 (theta_d_dot - Lambda e)| s - (e_dot + Lambda e)/k_m
                   - k_D s_hat - K_r tanh(s / gamma_1)                                  (22), (35)
    T s_hat_dot  = s - s_hat                                                            (24)
    p_hat_dot    = -Gamma y s                                                           (31)-(33)

Sign of the adaptation law: the printed (23) reads p_hat_dot = +Gamma s y, but with the parameter
error p_tilde = p_hat - p the Lyapunov derivative (28) contains s y^T p_tilde + p_tilde^T Gamma^-1
p_tilde_dot, which cancels only for p_hat_dot = -Gamma y s.  That is also the sign of the component
laws (31)-(33) (J_h: -Gamma theta_r_ddot s; EI: +Gamma w''(0) s; p_f: -Gamma_f S s).  We use it;
``derivation`` checks the cancellation symbolically.

The friction-regressor velocity v is the measured theta_dot in the paper; ``regressor_velocity``
selects the reference velocity theta_r_dot = theta_dot - s (17) or the desired theta_d_dot instead.

Baselines (same plant, same gains):
- ``no_friction_compensation``: no friction feed-forward and no friction estimates (the coupled
  sliding-surface controller in the style of Lee & Prevost 2005, with the J_h, EI adaptation);
- ``unfiltered``: the adaptive controller with s_hat replaced by s in (22).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from .errors import ParameterError
from .friction import smoothed_regressor
from .params import ControllerParams, ParameterSet, PlantParams, field_info
from .system import Variable

__all__ = [
    "CONTROLLERS",
    "ESTIMATES",
    "ControllerVariant",
    "controller_variant",
    "ControllerOutputs",
    "control_law",
    "controller_state_variables",
    "controller_parameter_variables",
]

CONTROLLERS = ("adaptive", "no_friction_compensation", "unfiltered")
ESTIMATES = ("J_h", "EI", "F_C", "F_SC", "F_V")
_GAINS = ("Lambda", "k", "k_m", "k_r", "K_r", "T", "k_D", "gamma_1", "gamma_2")


@dataclass(frozen=True)
class ControllerVariant:
    """Structural options of the controller (fixed at build time)."""

    name: str
    friction_compensation: bool
    filtered: bool
    regressor_velocity: str

    @property
    def estimates(self) -> tuple[str, ...]:
        """Names of the parameters this controller estimates."""
        return ESTIMATES if self.friction_compensation else ESTIMATES[:2]


def controller_variant(name: str, params: ParameterSet) -> ControllerVariant:
    """Return the variant called ``name`` (one of :data:`CONTROLLERS`)."""
    if name not in CONTROLLERS:
        raise ParameterError(f"controller: {name!r} is not one of {', '.join(CONTROLLERS)}")
    return ControllerVariant(
        name=name,
        friction_compensation=name != "no_friction_compensation",
        filtered=name != "unfiltered",
        regressor_velocity=params.controller.regressor_velocity,
    )


def controller_state_variables(params: ParameterSet) -> tuple[Variable, ...]:
    """Table of the controller states with their start values."""
    init = params.controller.initial_estimates
    units = {n: field_info(type(init), n).unit for n in ESTIMATES}
    out = [Variable("x_e_I", "rad.s", "integral of the tracking error (16)", 0.0),
           Variable("x_s_hat", "rad/s", "filtered sliding surface (24)", 0.0)]
    out += [Variable(f"x_{n}_hat", units[n], f"estimate of {n}", getattr(init, n)) for n in ESTIMATES]
    return tuple(out)


def controller_parameter_variables(params: ParameterSet) -> tuple[Variable, ...]:
    """Table of the controller gains (Table 2) and the controller's sensor constants."""
    cp = params.controller
    out = []
    for name in _GAINS:
        info = field_info(ControllerParams, name)
        out.append(Variable(name, info.unit, info.doc, getattr(cp, name), info.min, info.max,
                            info.min_exclusive))
    for name in ESTIMATES:
        info = field_info(type(cp.Gamma), name)
        out.append(Variable(f"Gamma_{name}", info.unit, info.doc, getattr(cp.Gamma, name),
                            info.min, info.max, info.min_exclusive))
    ei = field_info(PlantParams, "EI")
    vs = field_info(PlantParams, "theta_dot_s")
    out.append(Variable("EI_gauge", ei.unit, "moment calibration of the strain gauge (nominal EI)",
                        params.plant.EI, 0.0, None, True))
    out.append(Variable("theta_dot_s_reg", vs.unit, "Stribeck velocity used in the regressor (42)",
                        params.plant.theta_dot_s, 0.0, None, True))
    return tuple(out)


@dataclass(frozen=True)
class ControllerOutputs:
    """Controller expressions returned by :func:`control_law` (CasADi SX)."""

    u: ca.SX
    xdot: ca.SX
    e: ca.SX
    e_dot: ca.SX
    s: ca.SX
    theta_r_ddot: ca.SX
    regressor: ca.SX


def control_law(xc: ca.SX, *, theta: ca.SX, theta_dot: ca.SX, w0pp: ca.SX, w0pp_dot: ca.SX,
                theta_d: ca.SX, theta_d_dot: ca.SX, theta_d_ddot: ca.SX, par: dict[str, ca.SX],
                variant: ControllerVariant) -> ControllerOutputs:
    """Control voltage (22) and controller-state derivatives for the given measurements.

    ``par`` maps the names of :func:`controller_parameter_variables` to symbols or numbers.
    """
    e_int, s_hat = xc[0], xc[1]
    p_hat = xc[2:2 + len(ESTIMATES)]
    lam, k, k_m = par["Lambda"], par["k"], par["k_m"]
    e = theta - theta_d
    e_dot = theta_dot - theta_d_dot
    moment = par["EI_gauge"] * w0pp
    moment_dot = par["EI_gauge"] * w0pp_dot
    s = (e_dot + lam * e) + k * (e + lam * e_int) - k_m * moment
    theta_r_ddot = (theta_d_ddot - lam * e_dot) - k * (e_dot + lam * e) + k_m * moment_dot
    velocity = {"actual": theta_dot, "reference": theta_dot - s,
                "desired": theta_d_dot}[variant.regressor_velocity]
    s1 = smoothed_regressor(velocity, theta_dot_s=par["theta_dot_s_reg"], gamma_2=par["gamma_2"])
    y = ca.vertcat(theta_r_ddot, -w0pp, s1)
    gamma = ca.vertcat(*(par[f"Gamma_{n}"] for n in ESTIMATES))
    if not variant.friction_compensation:
        mask = ca.DM([1, 1, 0, 0, 0])
        y = y * mask
        gamma = gamma * mask
    damping_term = s_hat if variant.filtered else s
    u = (ca.dot(y, p_hat)
         - par["k_r"] * ca.fabs(moment * (theta_d_dot - lam * e)) * s
         - (e_dot + lam * e) / k_m
         - par["k_D"] * damping_term
         - par["K_r"] * ca.tanh(s / par["gamma_1"]))
    xdot = ca.vertcat(e, (s - s_hat) / par["T"], -gamma * y * s)
    return ControllerOutputs(u=u, xdot=xdot, e=e, e_dot=e_dot, s=s, theta_r_ddot=theta_r_ddot,
                             regressor=y)
