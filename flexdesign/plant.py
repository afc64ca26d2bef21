"""The calibrated plant: hub + flexible link + payload (assumed modes), friction, DC motor, drive
and the strain gauge's analogue electronics.

State order (N assumed modes; LuGre adds the bristle state z, a drive with a lag the applied
voltage v, a gauge with an analogue low-pass its output w_g):

    x = [theta, q_1 .. q_N, theta_dot, q_1_dot .. q_N_dot, (z), (v), (w_g)]

State variables are named with an ``x_`` prefix (``x_theta``, ``x_q_1``, ...) so that they never
clash with output names (``theta`` is also an output).

Equations (scaled units (45)-(49): torques in V; see :mod:`flexdesign.beam` for the modal data):

    M [theta_ddot; q_ddot] + diag(0, D) [theta_dot; q_dot] + diag(0, K) [theta; q] = [Q - F; 0]

with Q = v + tau_d the applied motor voltage (49) plus an external disturbance torque, F the joint
friction, D = 2 zeta_i omega_i rho l^3 (modal damping; zeta_i = ``plant.zeta_i`` when set, else
``plant.zeta``), K = (EI/l) lam_i^4.  Because the q-block of M
is rho l^3 I, the hub row reduces to the paper's hub equation (2) with the effective inertia
J_eff = J_h + rho l^3 (1/3 + mu + eta - |c|^2) (-> J_h as N -> infinity):

    J_eff theta_ddot - EI w''(0) - c^T D q_dot + F = Q.

The motor (43)-(44) enters through the scaling (46)-(49): the input is the motor voltage, the
back-EMF is part of F_V.

Drive (``[drive]``): the commanded voltage u is limited to +-u_max (the drive's supply; none when
u_max = inf) and reaches the motor through a first-order lag tau_e,

    tau_e v_dot = sat(u) - v        (v = sat(u) when tau_e = 0),

the electrical pole L/R the paper neglects (Remark 8), or an amplifier of bandwidth
1 / (2 pi tau_e).  As the motor's L/R the lag is placed before the back-EMF, which the scaling
folds into F_V: the exact circuit tau_e d(R i)/dt = u - K_emf theta_dot - R i differs from it by
K_emf (theta_dot - lag(theta_dot)) ~ K_emf tau_e theta_ddot, an added inertia K_emf tau_e <= F_V tau_e
(< 0.4 % of J_h at 1 ms).  The model does not carry the current on its own (the paper's scaled
units fold R, K_T and K_emf into its parameters), so it has no current limit.

The strain gauge sits at x_g = ``sensors.gauge_position`` (the paper: at the root, x_g = 0); the
output ``w0pp`` is the curvature there, sum psi_i''(x_g / l) q_i / l.  With an analogue low-pass
(``sensors.gauge_filter_hz`` = f_g > 0; the paper's rig has 1 kHz) the signal the A/D reads is its
output, w_g_dot = 2 pi f_g (w0pp - w_g): :attr:`PlantOutputs.gauge`.

Structure and values: only N, the friction model, whether the voltage saturates, whether the drive
has a lag and whether the gauge has a filter are fixed when the expressions are built.  Every
number -- physical parameters and the modal data of the link
(eigenvalues, coupling, curvature at the gauge, tip shape, rigid inertia; :data:`MODAL_DATA`) -- is
a symbol, so one compiled model serves every parameter set with the same structure; the modal data
are derived parameters that :func:`build_plant` computes from the calibration, payload and gauge.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from math import isfinite, isinf, pi

import casadi as ca
import numpy as np

from . import friction as fr
from .beam import Calibration, ModalShapes, calibrate, eigenvalues, evaluate_mode, modal_shapes
from .cache import memoize
from .errors import CalibrationError, ParameterError
from .params import (
    MAX_MODES,
    DriveParams,
    FrictionParams,
    ParameterSet,
    PlantParams,
    SensorParams,
    field_info,
)
from .system import Variable

__all__ = ["MODAL_DATA", "Plant", "PlantOutputs", "build_plant"]

#: Derived modal parameters of the link (``modal_<name>_<i>`` per mode, ``modal_rigid_inertia``),
#: computed by :func:`build_plant` from the calibration, the payload and the gauge position.
MODAL_DATA: dict[str, str] = {
    "lam": "dimensionless clamped eigenvalue beta_i l",
    "c": "rigid-body coupling c_i = int xi psi_i + mu psi_i(1) + eta psi_i'(1)",
    "curv": "mode curvature psi_i'' at the strain gauge",
    "tip": "tip deflection psi_i(1)",
    "rigid_inertia": "rigid inertia of link and payload about the hub / (rho l^3): 1/3 + mu + eta",
}


#: Parameters of the plant that a section other than ``[plant]`` holds.
_SECTION_OF: dict[str, type] = {
    "v_stick": FrictionParams, "t_stick": FrictionParams, "sigma_0": FrictionParams,
    "sigma_1": FrictionParams, "tau_e": DriveParams, "u_max": DriveParams,
    "gauge_filter_hz": SensorParams,
}


@dataclass(frozen=True)
class PlantOutputs:
    """Plant expressions returned by :meth:`Plant.equations` (CasADi SX).

    ``w0pp``, ``w0pp_dot`` are the true curvature at the gauge and its rate; ``gauge``,
    ``gauge_dot`` the signal the gauge's A/D reads and its rate (the same without an analogue
    filter).  ``command`` is the voltage the drive is asked for after its limit, ``voltage`` the
    one it applies to the motor (the same without a lag).
    """

    ode: ca.SX
    theta: ca.SX
    theta_dot: ca.SX
    w0pp: ca.SX
    w0pp_dot: ca.SX
    w_tip: ca.SX
    friction: ca.SX
    energy: ca.SX
    voltage: ca.SX
    gauge: ca.SX
    gauge_dot: ca.SX
    command: ca.SX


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
        True when the drive's voltage limit u_max is finite.
    nominal : tuple of (name, value)
        Values of the parameters (tunable and derived), in the order of
        :meth:`parameter_variables`.
    drive_lag : bool
        True when the drive has a lag (tau_e > 0): the applied voltage is a state.
    gauge_filter : bool
        True when the gauge has an analogue low-pass (``sensors.gauge_filter_hz`` > 0).
    """

    shapes: ModalShapes
    calibration: Calibration
    friction_model: str
    saturated: bool
    nominal: tuple[tuple[str, float], ...]
    drive_lag: bool = False
    gauge_filter: bool = False

    @property
    def n_modes(self) -> int:
        """Number of assumed modes N."""
        return self.shapes.n

    @property
    def structure(self) -> tuple:
        """What fixes the plant's expressions: N, friction model, voltage limit, drive lag, gauge
        filter."""
        return (self.n_modes, self.friction_model, self.saturated, self.drive_lag,
                self.gauge_filter)

    @property
    def n_mechanical(self) -> int:
        """Number of states of the arm and its friction (the states before the drive's)."""
        return 2 * self.n_modes + 2 + (self.friction_model == "lugre")

    @property
    def drive_index(self) -> int | None:
        """Position of the applied-voltage state ``x_u_drive`` (None without a drive lag)."""
        return self.n_mechanical if self.drive_lag else None

    @property
    def gauge_index(self) -> int | None:
        """Position of the gauge-filter state ``x_w0pp_gauge`` (None without a filter)."""
        return self.n_mechanical + self.drive_lag if self.gauge_filter else None

    def drive_command(self, u: ca.SX, par: dict[str, ca.SX]) -> ca.SX:
        """The commanded voltage ``u`` after the drive's limit (the input of its lag)."""
        return ca.fmin(ca.fmax(u, -par["u_max"]), par["u_max"]) if self.saturated else u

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
        if self.drive_lag:
            out.append(Variable("x_u_drive", "V", "voltage the drive applies to the motor (the "
                                "limited command through the lag tau_e)", 0.0))
        if self.gauge_filter:
            out.append(Variable("x_w0pp_gauge", "1/m", "output of the gauge's analogue low-pass "
                                "(what its A/D reads)", 0.0))
        return tuple(out)

    def parameter_variables(self) -> tuple[Variable, ...]:
        """Table of the plant parameters with their nominal values and ranges.

        The modal data of the link (``modal_*``, see :data:`MODAL_DATA`) are derived parameters:
        symbols of the model, computed from the parameter set by :func:`build_plant`.
        """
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
            if name == "modal_rigid_inertia":
                out.append(Variable(name, "1", MODAL_DATA["rigid_inertia"], value, derived=True))
                continue
            if name.startswith("modal_"):
                base, _, index = name.removeprefix("modal_").rpartition("_")
                out.append(Variable(name, "1", f"{MODAL_DATA[base]} of mode {index}", value,
                                    derived=True))
                continue
            info = field_info(_SECTION_OF.get(name, PlantParams), name)
            # a parameter here is in the model: a structural "none" is out of its range
            out.append(Variable(name, info.unit, info.doc, value, info.min, info.max,
                                info.min_exclusive_when_on))
        return tuple(out)

    def equations(self, x: ca.SX, u: ca.SX, tau_d: ca.SX, par: dict[str, ca.SX]) -> PlantOutputs:
        """Plant expressions for state ``x``, motor voltage ``u``, disturbance ``tau_d``.

        ``par`` maps every name of :meth:`parameter_variables` to a symbol or number.
        """
        n = self.n_modes
        theta, q = x[0], x[1:n + 1]
        theta_dot, q_dot = x[n + 1], x[n + 2:2 * n + 2]

        def modal(base: str) -> ca.SX:
            return ca.vertcat(*(par[f"modal_{base}_{i + 1}"] for i in range(n)))

        lam, c, curv, tip = modal("lam"), modal("c"), modal("curv"), modal("tip")
        rigid = par["modal_rigid_inertia"]
        m_link = par["rho"] * par["l"] ** 3
        omega = lam**2 * ca.sqrt(par["EI"] / (par["rho"] * par["l"] ** 4))
        stiff = par["EI"] / par["l"] * lam**4
        zeta = ca.vertcat(*(par[f"zeta_{i + 1}"] for i in range(n)))
        damp = 2 * zeta * omega * m_link
        j_eff = par["J_h"] + m_link * (rigid - ca.dot(c, c))
        elastic = damp * q_dot + stiff * q  # modal forces D q_dot + K q
        command = self.drive_command(u, par)
        voltage = x[self.drive_index] if self.drive_lag else command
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
        w0pp = ca.dot(curv, q) / par["l"]
        w0pp_dot = ca.dot(curv, q_dot) / par["l"]
        gauge, gauge_dot = w0pp, w0pp_dot
        if self.drive_lag:
            extra.append((command - voltage) / par["tau_e"])
        if self.gauge_filter:
            gauge = x[self.gauge_index]
            gauge_dot = 2 * pi * par["gauge_filter_hz"] * (w0pp - gauge)
            extra.append(gauge_dot)
        ode = ca.vertcat(theta_dot, q_dot, theta_ddot, q_ddot, *extra)
        w_tip = par["l"] * ca.dot(tip, q)
        j_total = par["J_h"] + m_link * rigid
        kinetic = 0.5 * (j_total * theta_dot**2 + 2 * m_link * theta_dot * ca.dot(c, q_dot)
                         + m_link * ca.dot(q_dot, q_dot))
        energy = kinetic + 0.5 * ca.dot(stiff * q, q)
        return PlantOutputs(ode=ode, theta=theta, theta_dot=theta_dot, w0pp=w0pp,
                            w0pp_dot=w0pp_dot, w_tip=w_tip, friction=friction, energy=energy,
                            voltage=voltage, gauge=gauge, gauge_dot=gauge_dot, command=command)

    def modal_frequencies_hz(self, par: dict[str, float] | None = None) -> np.ndarray:
        """Clamped-hub natural frequencies of the N modes at the nominal (or given) EI, rho, l."""
        p = dict(self.nominal) | dict(par or {})
        return self.shapes.lam**2 * np.sqrt(p["EI"] / (p["rho"] * p["l"] ** 4)) / (2 * np.pi)


def link_calibration(params: ParameterSet) -> Calibration:
    """Calibration of the link: from the configured length/tip mass, or from f_1, f_2.

    In the scaled units rho* and M_p* are proportional to EI* (rho* = EI*/c2 with the material's
    c2 = EI/(rho A)), and the calibrated geometry depends on EI* only through J_p*/EI*: the
    calibration is computed (and cached) for EI* = 1 and scaled, so that a study varying EI*
    solves the frequency equations once.

    Raises
    ------
    CalibrationError
        ``link.f_1, link.f_2: ...`` when no length and tip mass reproduce the two frequencies.
    ParameterError
        Naming the link's keys when the calibration is not finite (values that take it beyond
        the range of the floats).
    """
    link, plant = params.link, params.plant
    try:
        with np.errstate(all="ignore"):
            if not link.calibrate:
                cal = _calibration(link.E, link.density, link.thickness, link.f_1, link.f_2,
                                   link.length, link.tip_mass, plant.EI, plant.J_p, False)
            else:
                unit = _calibration(link.E, link.density, link.thickness, link.f_1, link.f_2,
                                    link.length, link.tip_mass, 1.0, plant.J_p / plant.EI, True)
                cal = replace(unit, rho=unit.rho * plant.EI, tip_mass=unit.tip_mass * plant.EI)
            eta = plant.J_p / (cal.rho * cal.length**3)  # the payload's inertia ratio (modes)
    except CalibrationError as exc:
        raise CalibrationError(f"link.f_1, link.f_2: {str(exc).removeprefix('calibrate: ')}") from None
    except (OverflowError, ZeroDivisionError):
        cal = None
    if cal is None or not (all(isfinite(v) for v in (cal.mu, cal.tip_mass, eta, *cal.frequencies_hz))
                           and 0 < cal.rho < float("inf") and 0 < cal.length < float("inf")):
        given = (f"calibrating the link to {link.f_1:g} and {link.f_2:g} Hz" if link.calibrate
                 else f"a link of {link.length:g} m with a tip mass of {link.tip_mass:g} V.s2/m")
        keys = "link.f_1, link.f_2" if link.calibrate else "link.length, link.tip_mass"
        raise ParameterError(
            f"{keys}: must give a finite calibration (length, density, tip-mass and inertia "
            f"ratios, frequencies); {given} does not, with EI/(rho A) = "
            f"{link.stiffness_per_mass:g} m^4/s^2 (link.E, link.thickness, link.density), "
            f"plant.EI = {plant.EI:g} and plant.J_p = {plant.J_p:g}")
    return cal


@memoize("plant.calibrations", maxsize=256,
         holds="a link's Calibration by its numbers (E, density, thickness, f_1, f_2, ...)")
def _calibration(E: float, density: float, thickness: float, f_1: float, f_2: float,
                 length: float, tip_mass: float, EI: float, J_p: float,
                 calibrated: bool) -> Calibration:
    c2 = E * thickness**2 / (12.0 * density)
    rho = EI / c2
    if calibrated:
        return calibrate(f_1, f_2, stiffness_per_mass=c2, EI=EI, J_p=J_p)
    mu = tip_mass / (rho * length)
    lam = eigenvalues(2, mu=mu, eta=J_p / (rho * length**3))
    f = lam**2 * np.sqrt(c2) / length**2 / (2 * np.pi)
    return Calibration(length=length, mu=mu, rho=rho, tip_mass=tip_mass,
                       frequencies_hz=(float(f[0]), float(f[1])))


@memoize("plant.mode_shapes", maxsize=256, holds="ModalShapes by (N, mu, eta)")
def _shapes(n: int, mu: float, eta: float) -> ModalShapes:
    return modal_shapes(n, mu=mu, eta=eta)


def build_plant(params: ParameterSet, *, modes: int | None = None) -> Plant:
    """Build the plant structure and its values from a parameter set (calibrating the link when
    needed).

    Calibrations and mode shapes are cached by the values they depend on, so building the plant
    for many parameter sets that share link data is cheap.

    Parameters
    ----------
    params : ParameterSet
        Parameter set.
    modes : int, optional
        Number of assumed modes; default ``params.link.modes``.

    Raises
    ------
    ParameterError
        ``modes`` below 1, or a strain gauge beyond the end of the link.
    """
    cal = link_calibration(params)
    n = params.link.modes if modes is None else int(modes)
    if not 1 <= n <= MAX_MODES:
        raise ParameterError(f"modes: must be an integer between 1 and {MAX_MODES}, got {n}")
    xi_gauge = params.sensors.gauge_position / cal.length
    if not xi_gauge < 1.0:
        raise ParameterError(f"sensors.gauge_position: must be < the link length "
                             f"{cal.length:.4g} m, got {params.sensors.gauge_position:g}")
    eta = params.plant.J_p / (cal.rho * cal.length**3)
    shapes = _shapes(n, cal.mu, eta)
    pl, fp = params.plant, params.friction
    values = [("J_h", pl.J_h), ("EI", pl.EI), ("rho", cal.rho), ("l", cal.length),
              ("F_C", pl.F_C), ("F_SC", pl.F_SC), ("F_V", pl.F_V),
              ("theta_dot_s", pl.theta_dot_s)]
    values += [(f"zeta_{i + 1}", pl.mode_damping(i + 1)) for i in range(n)]
    if fp.model == "lugre":
        values += [("sigma_0", fp.sigma_0), ("sigma_1", fp.sigma_1)]
    else:
        values += [("v_stick", fp.v_stick), ("t_stick", fp.t_stick)]
    drive = params.drive
    saturated = not isinf(drive.u_max)
    if saturated:
        values.append(("u_max", drive.u_max))
    drive_lag = field_info(DriveParams, "tau_e").switched_on(drive.tau_e)
    if drive_lag:
        values.append(("tau_e", drive.tau_e))
    gauge_filter = field_info(SensorParams, "gauge_filter_hz").switched_on(
        params.sensors.gauge_filter_hz)
    if gauge_filter:
        values.append(("gauge_filter_hz", params.sensors.gauge_filter_hz))
    curv = shapes.root_curvature if xi_gauge == 0.0 else np.array(
        [float(evaluate_mode(lam, coef, xi_gauge, 2))
         for lam, coef in zip(shapes.lam, shapes.coefficients, strict=True)])
    for base, data in (("lam", shapes.lam), ("c", shapes.coupling), ("curv", curv),
                       ("tip", shapes.tip)):
        values += [(f"modal_{base}_{i + 1}", float(v)) for i, v in enumerate(data)]
    values.append(("modal_rigid_inertia", float(shapes.rigid_inertia)))
    return Plant(shapes=shapes, calibration=cal, friction_model=fp.model, saturated=saturated,
                 nominal=tuple(values), drive_lag=drive_lag, gauge_filter=gauge_filter)
