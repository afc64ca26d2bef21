"""The calibrated plant: hub + flexible link + payload (assumed modes), friction, DC motor.

State order (N assumed modes; LuGre adds the bristle state z):

    x = [theta, q_1 .. q_N, theta_dot, q_1_dot .. q_N_dot, (z)]

State variables are named with an ``x_`` prefix (``x_theta``, ``x_q_1``, ...) so that they never
clash with output names (``theta`` is also an output).

Equations (scaled units (45)-(49): torques in V; see :mod:`flexdesign.beam` for the modal data):

    M [theta_ddot; q_ddot] + diag(0, D) [theta_dot; q_dot] + diag(0, K) [theta; q] = [Q - F; 0]

with Q = sat(u) + tau_d the motor voltage (49) plus an external disturbance torque, F the joint
friction, D = 2 zeta omega_i rho l^3 (modal damping), K = (EI/l) lam_i^4.  Because the q-block of M
is rho l^3 I, the hub row reduces to the paper's hub equation (2) with the effective inertia
J_eff = J_h + rho l^3 (1/3 + mu + eta - |c|^2) (-> J_h as N -> infinity):

    J_eff theta_ddot - EI w''(0) - c^T D q_dot + F = Q.

The motor (43)-(44) enters through the scaling (46)-(49): the input is the motor voltage, the
back-EMF is part of F_V; an optional saturation |u| <= u_max models the amplifier's supply.
"""

from __future__ import annotations

from dataclasses import dataclass
from math import isinf

import casadi as ca
import numpy as np

from . import friction as fr
from .beam import Calibration, ModalShapes, calibrate, eigenvalues, modal_shapes
from .errors import ParameterError
from .params import FrictionParams, ParameterSet, PlantParams, field_info
from .system import Variable

__all__ = ["Plant", "PlantOutputs", "build_plant"]


@dataclass(frozen=True)
class PlantOutputs:
    """Plant expressions returned by :meth:`Plant.equations` (CasADi SX)."""

    ode: ca.SX
    theta: ca.SX
    theta_dot: ca.SX
    w0pp: ca.SX
    w0pp_dot: ca.SX
    w_tip: ca.SX
    friction: ca.SX
    energy: ca.SX
    voltage: ca.SX


@dataclass(frozen=True)
class Plant:
    """Structure of the plant model (everything that is fixed at build time).

    Attributes
    ----------
    shapes : ModalShapes
        Dimensionless clamped modes for the calibrated tip-mass ratio.
    calibration : Calibration
        Link length, mass per length and payload in scaled units.
    friction_model : str
        ``"static"`` (Karnopp stick logic) or ``"lugre"``.
    saturated : bool
        True when the voltage saturation u_max is finite.
    nominal : tuple of (name, value)
        Nominal values of the tunable parameters, in the order of :meth:`parameter_variables`.
    """

    shapes: ModalShapes
    calibration: Calibration
    friction_model: str
    saturated: bool
    nominal: tuple[tuple[str, float], ...]

    @property
    def n_modes(self) -> int:
        """Number of assumed modes N."""
        return self.shapes.n

    def state_variables(self) -> tuple[Variable, ...]:
        """Table of the plant states (order of the state vector)."""
        n = self.n_modes
        out = [Variable("x_theta", "rad", "hub angle", 0.0)]
        out += [Variable(f"x_q_{i + 1}", "1", f"modal coordinate {i + 1} (w = l sum psi_i q_i)", 0.0)
                for i in range(n)]
        out += [Variable("x_theta_dot", "rad/s", "hub angular velocity", 0.0)]
        out += [Variable(f"x_q_{i + 1}_dot", "1/s", f"rate of modal coordinate {i + 1}", 0.0)
                for i in range(n)]
        if self.friction_model == "lugre":
            out.append(Variable("x_z", "rad", "LuGre bristle deflection", 0.0))
        return tuple(out)

    def parameter_variables(self) -> tuple[Variable, ...]:
        """Table of the tunable plant parameters with their nominal values and ranges."""
        infos = {
            "rho": ("V.s2/m3", "mass per unit length rho* of the link (scaled units)"),
            "l": ("m", "link length"),
        }
        out = []
        for name, value in self.nominal:
            if name in infos:
                unit, doc = infos[name]
                out.append(Variable(name, unit, doc, value, 0.0, None, True))
                continue
            cls = FrictionParams if name in ("v_stick", "t_stick", "sigma_0", "sigma_1") \
                else PlantParams
            info = field_info(cls, name)
            out.append(Variable(name, info.unit, info.doc, value, info.min, info.max,
                                info.min_exclusive))
        return tuple(out)

    def equations(self, x: ca.SX, u: ca.SX, tau_d: ca.SX, par: dict[str, ca.SX]) -> PlantOutputs:
        """Plant expressions for state ``x``, motor voltage ``u``, disturbance ``tau_d``.

        ``par`` maps every name of :meth:`parameter_variables` to a symbol or number.
        """
        n = self.n_modes
        sh = self.shapes
        theta, q = x[0], x[1:n + 1]
        theta_dot, q_dot = x[n + 1], x[n + 2:2 * n + 2]
        c = ca.DM(sh.coupling)
        m_link = par["rho"] * par["l"] ** 3
        omega = ca.DM(sh.lam**2) * ca.sqrt(par["EI"] / (par["rho"] * par["l"] ** 4))
        stiff = par["EI"] / par["l"] * ca.DM(sh.lam**4)
        damp = 2 * par["zeta"] * omega * m_link
        j_eff = par["J_h"] + m_link * (sh.rigid_inertia - float(sh.coupling @ sh.coupling))
        elastic = damp * q_dot + stiff * q  # modal forces D q_dot + K q
        voltage = ca.fmin(ca.fmax(u, -par["u_max"]), par["u_max"]) if self.saturated else u
        load = voltage + tau_d + ca.dot(c, elastic)
        fric_args = dict(F_C=par["F_C"], F_SC=par["F_SC"], F_V=par["F_V"],
                         theta_dot_s=par["theta_dot_s"])
        extra = []
        if self.friction_model == "lugre":
            friction, zdot = fr.lugre_friction(theta_dot, x[2 * n + 2], sigma_0=par["sigma_0"],
                                               sigma_1=par["sigma_1"], **fric_args)
            extra = [zdot]
        else:
            holding = load + j_eff * theta_dot / par["t_stick"]
            friction = fr.karnopp_friction(theta_dot, holding, v_stick=par["v_stick"], **fric_args)
        theta_ddot = (load - friction) / j_eff
        q_ddot = -c * theta_ddot - elastic / m_link
        ode = ca.vertcat(theta_dot, q_dot, theta_ddot, q_ddot, *extra)
        w0pp = ca.dot(ca.DM(sh.root_curvature), q) / par["l"]
        w0pp_dot = ca.dot(ca.DM(sh.root_curvature), q_dot) / par["l"]
        w_tip = par["l"] * ca.dot(ca.DM(sh.tip), q)
        j_total = par["J_h"] + m_link * sh.rigid_inertia
        kinetic = 0.5 * (j_total * theta_dot**2 + 2 * m_link * theta_dot * ca.dot(c, q_dot)
                         + m_link * ca.dot(q_dot, q_dot))
        energy = kinetic + 0.5 * ca.dot(stiff * q, q)
        return PlantOutputs(ode=ode, theta=theta, theta_dot=theta_dot, w0pp=w0pp,
                            w0pp_dot=w0pp_dot, w_tip=w_tip, friction=friction, energy=energy,
                            voltage=voltage)

    def modal_frequencies_hz(self, par: dict[str, float] | None = None) -> np.ndarray:
        """Clamped-hub natural frequencies of the N modes at the nominal (or given) EI, rho, l."""
        p = dict(self.nominal) | dict(par or {})
        return self.shapes.lam**2 * np.sqrt(p["EI"] / (p["rho"] * p["l"] ** 4)) / (2 * np.pi)


def link_calibration(params: ParameterSet) -> Calibration:
    """Calibration of the link: from the configured length/tip mass, or from f_1, f_2."""
    link, plant = params.link, params.plant
    c2 = link.stiffness_per_mass
    rho = plant.EI / c2
    if link.calibrate:
        return calibrate(link.f_1, link.f_2, stiffness_per_mass=c2, EI=plant.EI, J_p=plant.J_p)
    mu = link.tip_mass / (rho * link.length)
    lam = eigenvalues(2, mu=mu, eta=plant.J_p / (rho * link.length**3))
    f = lam**2 * np.sqrt(c2) / link.length**2 / (2 * np.pi)
    return Calibration(length=link.length, mu=mu, rho=rho, tip_mass=link.tip_mass,
                       frequencies_hz=(float(f[0]), float(f[1])))


def build_plant(params: ParameterSet, *, modes: int | None = None) -> Plant:
    """Build the plant structure from a parameter set (calibrating the link when needed).

    Parameters
    ----------
    params : ParameterSet
        Parameter set.
    modes : int, optional
        Number of assumed modes; default ``params.link.modes``.
    """
    cal = link_calibration(params)
    n = params.link.modes if modes is None else int(modes)
    if n < 1:
        raise ParameterError(f"modes: must be an integer >= 1, got {n}")
    eta = params.plant.J_p / (cal.rho * cal.length**3)
    shapes = modal_shapes(n, mu=cal.mu, eta=eta)
    pl, fp = params.plant, params.friction
    values = [("J_h", pl.J_h), ("EI", pl.EI), ("rho", cal.rho), ("l", cal.length),
              ("F_C", pl.F_C), ("F_SC", pl.F_SC), ("F_V", pl.F_V),
              ("theta_dot_s", pl.theta_dot_s), ("zeta", pl.zeta)]
    if fp.model == "lugre":
        values += [("sigma_0", fp.sigma_0), ("sigma_1", fp.sigma_1)]
    else:
        values += [("v_stick", fp.v_stick), ("t_stick", fp.t_stick)]
    saturated = not isinf(pl.u_max)
    if saturated:
        values.append(("u_max", pl.u_max))
    return Plant(shapes=shapes, calibration=cal, friction_model=fp.model, saturated=saturated,
                 nominal=tuple(values))
