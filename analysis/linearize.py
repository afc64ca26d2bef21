"""Linearised plant, controller and loop at stated operating points (CasADi Jacobians).

The expressions linearised are the ones the simulation runs: :func:`flexdesign.closedloop.plant_system`
and :func:`flexdesign.closedloop.controller_system`.  Their Jacobians with respect to state and input
are built once per model structure (CasADi ``Function`` with the parameters as an input) and evaluated
at an operating point with the system's nominal parameter vector ``p0`` (optionally with named entries
replaced), so gain sweeps never rebuild anything.

Operating points
----------------
``"dwell"``
    Middle of the first dwell: theta_d = R, theta_d_dot = theta_d_ddot = 0, hub at rest on the
    reference, link undeformed, e = e_I = s = s_hat = 0, u = 0.
``"peak_velocity"``
    Middle of the first move, t = t_m / 2: theta_d = R / 2, theta_d_dot = 15 R / (8 t_m) (its
    maximum), theta_d_ddot = 0.  With zero hub acceleration the link is undeformed, so the hub
    tracking the reference exactly is an equilibrium of the error dynamics; u equals the friction
    torque.  The reference is frozen at that instant (frozen-time linearisation).

Treatment of the non-smooth terms
---------------------------------
Plant friction (Karnopp stick logic, :func:`flexdesign.friction.karnopp_friction`):

- ``friction="sliding"`` (default at the dwell): the Jacobian of the sliding branch (8).  CasADi
  differentiates ``sign`` to 0, so at v = 0 only the viscous slope F_V remains: the hub is free and
  viscously damped, "sliding through zero".  This is the small-signal model of a hub that is just
  breaking away and the least damped one, hence the one used for margins.  It is obtained by
  evaluating the unchanged expressions with the stick band v_stick = 0 (a linearisation device only).
- ``friction="stuck"`` (dwell only): the Jacobian of the branch the model actually takes at rest.  The
  hub is locked (its velocity decays with t_stick, the voltage has no effect on it), so the loop is
  open: no crossover, no margins, flexible modes clamped.
- At the peak velocity |theta_dot| >> v_stick, the sliding branch applies by itself and is smooth: slope
  F_V plus the Stribeck slope -2 F_SC v / v_s^2 exp(-(v/v_s)^2) (negligible at 1.47 rad/s).
- The LuGre model is linearised as it stands (at rest: presliding spring sigma_0, z = 0; moving: the
  bristle state at its steady value z = g(v) sgn(v) / sigma_0).

Drive and gauge electronics: the drive's lag tau_e and the gauge's analogue low-pass are states of
the plant (:mod:`flexdesign.plant`) and linear, so the Jacobians carry them as they stand (the
loop, broken at the plant input, then includes the drive).  At an operating point the drive
applies the voltage that holds it and the filter's output is the curvature there (zero: the link
is undeformed); the drive's voltage limit is not reached at either point.

Controller (22): the Jacobian at the point.  K_r tanh(s / gamma_1) at s = 0 contributes the slope
K_r / gamma_1 on s (the small-signal, i.e. largest, gain of the robust term).  The coupling term
k_r |M_0 (theta_d_dot - Lambda e)| s (M_0 = EI w''(0)) has |X| s with X = 0 and s = 0 at both points,
so its Jacobian is zero (CasADi differentiates |X| to sgn(X) = 0 at X = 0).  Along a move the link is
deformed and the term has the gain k_r |X| on s, which the frozen model misses.  Measured (encoder
quantisation's share of u in the middle half of the moves: 400-pulse encoder against a 10^6 times
finer one), the simulation gives 1.1 to 3.4 times the prediction for the paper's and the checked
gains, and within 2 % of it with k_r = 0, gamma_1 = 1 rad/s and the estimates fixed at the true
values (``tests/analysis/test_noise.py``).

Any control law: the law's own Jacobians at the operating point, its states there from the law's
:meth:`~flexdesign.controllers.Law.operating_state` (zero unless the law says otherwise), and the
states it declares ``frozen`` removed.  A discrete-time law has no continuous-time loop: its
controller is the discrete Jacobian of its update, used as it stands by :func:`discretise`.

Adaptation (the paper's law): frozen-estimate linearisation. The adaptation states are removed
(Gamma is irrelevant once p_hat is constant) and the estimates are frozen at ``estimates``: by
default the true plant values (converged adaptation). At the dwell, the dry-friction estimates
F_C_hat and F_SC_hat are frozen at 0 instead: the compensation F_C_hat tanh(theta_dot / gamma_2) has
the slope (F_C_hat + F_SC_hat) / gamma_2 (620 V.s/rad for the paper's values) at rest, and it faces
the plant's own dry friction, whose small-signal slope the "sliding" model drops. The pair F_C (sgn
v - tanh(v / gamma_2)) is passive (same sign as v), so dropping both sides is the conservative
choice; keeping only the compensator side would predict a violent instability that the plant's relay
prevents.

Strain feedback: ``strain_feedback=False`` disconnects the strain gauge from the controller (the
controller's w0pp and w0pp_dot inputs are cut), i.e. removes k_m EI w''(0) from s (15), k_m EI
w''_dot(0) from theta_r_ddot (18) and the feed-forward EI_hat w''(0) from y^T p_hat.  The joint gains,
including 1 / k_m in (22), are unchanged.  This is "the same controller without its strain gauge".

Sign convention of the loop: the loop is broken at the plant input; ``loop`` is L = -K P with P the
plant from voltage to the four measured signals and K the controller from the measurements to the
voltage, so the closed loop is the negative unit feedback of L and 1 + L is the return difference.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from functools import partial

import casadi as ca
import control as ct
import numpy as np
import scipy.linalg

from flexdesign.cache import LruCache, memoize
from flexdesign.closedloop import controller_system, parameter_values, plant_jacobians
from flexdesign.controllers import PointContext, law_config, law_for
from flexdesign.errors import ParameterError
from flexdesign.params import ParameterSet
from flexdesign.plant import build_plant
from flexdesign.sampling import controller_sample, loop_sample
from flexdesign.sensors import measure, sensor_parameter_variables, sensor_state_variables
from flexdesign.structure import law_structure
from flexdesign.system import SymbolicSystem, override_vector
from flexdesign.trajectory import reference

from .errors import AnalysisInputError, OperatingPointError

__all__ = [
    "POINTS",
    "MEASUREMENTS",
    "REFERENCES",
    "OperatingPoint",
    "LinearModel",
    "ModalEnergy",
    "SampledModel",
    "operating_point",
    "linearise",
    "discretise",
    "zero_order_hold",
    "sensor_model",
]

#: Names of the operating points.
POINTS = ("dwell", "peak_velocity")
#: Controller inputs fed by the sensors.
MEASUREMENTS = ("theta", "theta_dot", "w0pp", "w0pp_dot")
#: Controller inputs fed by the reference trajectory.
REFERENCES = ("theta_d", "theta_d_dot", "theta_d_ddot")
_NOISE = ("n_theta", "n_w0pp")


@dataclass(frozen=True)
class OperatingPoint:
    """Where a linearisation is taken.

    Attributes
    ----------
    name : str
        ``"dwell"`` or ``"peak_velocity"``.
    description : str
        One line saying what the point is.
    time : float
        Time on the reference trajectory, s.
    theta_d, theta_d_dot, theta_d_ddot : float
        Reference at that time (rad, rad/s, rad/s2).
    friction : str
        Friction treatment, ``"sliding"`` or ``"stuck"`` (see module docstring).
    estimates : tuple of (str, float)
        Frozen states by the law's label (the paper's law: the estimates p_hat by name).
    controller_state : tuple of float
        The law's state at the point (order of its state table).
    plant_state : tuple of float
        Plant state at the point (order of the plant's state table).
    voltage : float
        Plant input that holds the point (hub acceleration zero), V.
    controller_voltage : float
        Voltage the controller outputs at the point, V; equal to ``voltage`` up to the smoothing of
        sgn (a consistency check of the point).
    controller_rate : tuple of float
        How the law's state moves at the point (order of its state table): dx/dt of a
        continuous-time law, x[k+1] - x[k] of a discrete-time one; zero where the point is an
        equilibrium of the law (:mod:`flexdesign.analysis.operating_points` checks it).
    controller_states : tuple of str
        Names of the law's states (of ``controller_state``, the frozen ones included).
    """

    name: str
    description: str
    time: float
    theta_d: float
    theta_d_dot: float
    theta_d_ddot: float
    friction: str
    estimates: tuple[tuple[str, float], ...]
    controller_state: tuple[float, ...]
    plant_state: tuple[float, ...]
    voltage: float
    controller_voltage: float
    controller_rate: tuple[float, ...] = ()
    controller_states: tuple[str, ...] = ()


@dataclass(frozen=True)
class LinearModel:
    """Continuous-time linearisation at one operating point.

    Attributes
    ----------
    point : OperatingPoint
        The operating point.
    plant : control.StateSpace
        Inputs ``u``, ``tau_d``; outputs theta, theta_dot, w0pp, w0pp_dot, w_tip; plant states.
    controller : control.StateSpace
        Inputs :data:`MEASUREMENTS` + :data:`REFERENCES`; outputs ``u``, the law's signals and
        ``e`` (:func:`flexdesign.closedloop.controller_system`); the law's states without the
        frozen ones (the paper's law: ``x_e_I``, ``x_s_hat``, outputs ``u``, ``s``, ``e``).
        Discrete-time (``dt`` = the sampling period) for a discrete-time law.
    loop : control.StateSpace or None
        L = -K P broken at the plant input (input ``u``, output ``u_return``); None for a
        discrete-time law.
    closed_loop : control.StateSpace or None
        Inputs :data:`REFERENCES` + ``tau_d``; outputs plant outputs + the controller's outputs;
        None for a discrete-time law (or when not asked for, :func:`linearise`).
    params : ParameterSet
        Parameter set the model was built from.
    values : tuple of (str, float)
        Plant and controller parameter values used (overrides applied).
    modes : int
        Number of assumed modes.
    controller_name : str
        The law's name.
    strain_feedback : bool
        False when the strain gauge is disconnected from the controller.
    modal_frequencies_hz : tuple of float
        Clamped-hub natural frequencies of the N modes (at the values used).
    energy : ModalEnergy
        Weights of the plant coordinates in the energy of a motion (names the closed-loop poles,
        :func:`flexdesign.analysis.poles.pole_shares`).
    """

    point: OperatingPoint
    plant: ct.StateSpace
    controller: ct.StateSpace
    loop: ct.StateSpace | None
    closed_loop: ct.StateSpace | None
    params: ParameterSet
    values: tuple[tuple[str, float], ...]
    modes: int
    controller_name: str
    strain_feedback: bool
    modal_frequencies_hz: tuple[float, ...]
    energy: ModalEnergy

    def value(self, name: str) -> float:
        """Value of a plant or controller parameter used in this model."""
        return dict(self.values)[name]


@dataclass(frozen=True)
class ModalEnergy:
    """Weights of the plant coordinates (theta, q_1 .. q_N) in the energy of a motion.

    Kinetic energy (theta_dot, q_dot)^T M (theta_dot, q_dot) / 2 with the assumed-modes mass matrix
    M = [[J_h + rho l^3 (1/3 + mu + eta), rho l^3 c^T], [rho l^3 c, rho l^3 I]]
    (:mod:`flexdesign.beam`), potential energy sum (EI / l) lam_i^4 q_i^2 / 2; everything divided by
    rho l^3 here, so the modal stiffness is omega_i^2.

    Attributes
    ----------
    mass : ndarray (N + 1, N + 1)
        M / (rho l^3).
    hub : float
        J_h / (rho l^3): the hub's own part of M[0, 0].
    """

    mass: np.ndarray
    hub: float


def _modal_energy(n: int, vals: Mapping[str, float]) -> ModalEnergy:
    link = vals["rho"] * vals["l"] ** 3
    mass = np.eye(n + 1)
    mass[0, 0] = vals["J_h"] / link + vals["modal_rigid_inertia"]
    mass[0, 1:] = mass[1:, 0] = [vals[f"modal_c_{i + 1}"] for i in range(n)]
    return ModalEnergy(mass=mass, hub=float(vals["J_h"] / link))


@dataclass(frozen=True)
class SampledModel:
    """Sampled-data loop: ZOH plant, sensors, forward-Euler controller, computation delay.

    Attributes
    ----------
    open_loop : control.StateSpace or None
        Discrete system broken at the plant input: inputs ``u`` (plant voltage) and the noise
        ``n_theta`` (encoder quantisation, rad), ``n_w0pp`` (strain gauge, 1/m); outputs ``u_ctrl``
        (the voltage the delay chain applies) and the plant outputs.  None when not asked for
        (:func:`discretise`), as ``closed_loop``.
    loop : control.StateSpace
        SISO L(z) = -(u -> u_ctrl), same sign convention as :attr:`LinearModel.loop`.
    closed_loop : control.StateSpace or None
        Loop closed (u = u_ctrl); inputs the two noise signals, outputs ``u_ctrl`` and plant outputs.
    period : float
        Sampling period h, s.
    delay_samples : int
        Computation delay in samples.
    ideal : bool
        True when the controller sees exact theta, theta_dot, w0pp, w0pp_dot.
    """

    open_loop: ct.StateSpace | None
    loop: ct.StateSpace
    closed_loop: ct.StateSpace | None
    period: float
    delay_samples: int
    ideal: bool


@dataclass(frozen=True)
class _Functions:
    n_modes: int
    plant_system: SymbolicSystem
    controller_system: SymbolicSystem
    plant_jac: ca.Function
    controller_jac: ca.Function
    hold: ca.Function       # (x, u, p) -> (hub acceleration, its slope in u; the drive steady)
    bristles: ca.Function   # (x, p) -> (derivative of the extra states, its Jacobian in them)
    law: object             # the control law (flexdesign.controllers.Law)
    plant: object = None    # the plant structure (flexdesign.plant.Plant)
    controller_rate: ca.Function | None = None  # (t, x, u, p) -> dx/dt (x[k+1] discrete)


#: Model functions by structure (:func:`_structure`); every number is a parameter of them.
_FUNCTIONS: LruCache[_Functions] = LruCache(
    "analysis.linearize.functions", maxsize=32,
    holds="the plant's and controller's systems and Jacobian functions by _structure")


def _structure(params: ParameterSet, modes: int | None, controller: str | None = None) -> tuple:
    """What fixes the expressions of the plant and controller systems (everything else is a
    value of their parameter vectors): the plant's structure (N, friction model, drive limit and
    lag, gauge filter), the law's."""
    plant = build_plant(params, modes=modes)
    return (*plant.structure, law_structure(params, law_for(params, controller)))


def _functions(params: ParameterSet, modes: int | None, controller: str | None) -> _Functions:
    """The Jacobian functions of the structure of ``params``, built on first use and reused for
    every parameter set of that structure (the values come from :func:`_parameter_vectors`)."""
    return _FUNCTIONS.get(_last_of(_structure, params, modes, controller=controller),
                          partial(_build_functions, params, modes, controller))


def _build_functions(params: ParameterSet, modes: int | None, controller: str | None) -> _Functions:
    """Build the :class:`_Functions` of the structure of ``params`` (:func:`_functions`)."""
    plant = build_plant(params, modes=modes)
    jac = plant_jacobians(params, plant)  # the Jacobians a law's design model is evaluated from
    ps, pj = jac.system, jac.function
    cs = controller_system(params, controller=controller, plant=plant)
    cj = ca.Function("controller_jac", [cs.t, cs.x, cs.u, cs.p],
                     [cs.output, ca.jacobian(cs.ode, cs.x), ca.jacobian(cs.ode, cs.u),
                      ca.jacobian(cs.output, cs.x), ca.jacobian(cs.output, cs.u)])
    n, nm = plant.n_modes, plant.n_mechanical
    acc = ps.ode[n + 1]
    if plant.drive_lag:  # at a steady point the drive applies its (limited) command
        par = dict(zip((v.name for v in ps.parameters), ca.vertsplit(ps.p), strict=True))
        acc = ca.substitute(acc, ps.x[plant.drive_index], plant.drive_command(ps.u[0], par))
    hold = ca.Function("hold", [ps.x, ps.u, ps.p], [acc, ca.jacobian(acc, ps.u[0])])
    extra = ps.ode[2 * n + 2:nm]
    bristles = ca.Function("bristles", [ps.x, ps.p], [extra, ca.jacobian(extra, ps.x[2 * n + 2:nm])])
    rate = ca.Function("controller_rate", [cs.t, cs.x, cs.u, cs.p], [cs.ode])
    return _Functions(n, ps, cs, pj, cj, hold, bristles, law_for(params, controller), plant, rate)


#: The last result of each function memoised by :func:`_last_of` (a few functions: one entry each).
_LAST: LruCache[tuple] = LruCache(
    "analysis.linearize.last", maxsize=8,
    holds="(parameter set, arguments, result) of the last call of a function, by its name")


def _last_of(fun, params: ParameterSet, modes: int | None, **options):
    """``fun(params, modes=modes, **options)``, reused when called again with the same
    (immutable) parameter set object, N and options: the check linearises both operating points
    of one parameter set in a row.  The entry holds a reference to ``params``, so its identity
    cannot be reused by another."""
    key = (fun.__name__,)
    args = (modes, tuple(sorted(options.items())))
    hit = _LAST.peek(key)
    if hit is not None and hit[0] is params and hit[1] == args:
        return hit[2]
    value = fun(params, modes=modes, **options)
    _LAST.put(key, (params, args, value))
    return value


def _parameter_vectors(f: _Functions, params: ParameterSet, modes: int | None,
                       overrides: Mapping[str, float] | None,
                       controller: str | None = None,
                       design: Mapping[str, float] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Plant and controller parameter vectors of ``params`` (derived modal data included, from
    :func:`flexdesign.closedloop.parameter_values`, with the designed values ``design`` held
    fixed), with ``overrides`` applied and range-checked."""
    values = dict(_last_of(parameter_values, params, modes, controller=controller,
                           design=dict(design) if design else None))
    tables = (f.plant_system.parameters, f.controller_system.parameters)
    names = [[v.name for v in t] for t in tables]
    overrides = dict(overrides or {})
    unknown = sorted(set(overrides) - set(names[0]) - set(names[1]))
    if unknown:
        raise AnalysisInputError(f"overrides: unknown parameter {unknown[0]!r} (plant: "
                                 f"{', '.join(sorted(names[0]))}; controller: "
                                 f"{', '.join(sorted(names[1]))})")
    out = []
    for table, nm in zip(tables, names, strict=True):
        vec = np.array([values[n] for n in nm])
        mine = {k: v for k, v in overrides.items() if k in nm}
        try:
            override_vector(table, mine)  # range checks of the overridden entries
        except ParameterError as exc:
            raise AnalysisInputError(str(exc)) from None
        for k, v in mine.items():
            vec[nm.index(k)] = float(v)
        out.append(vec)
    return out[0], out[1]


def _newton(fun, x0: np.ndarray, *, iterations: int = 30) -> np.ndarray:
    """Newton iteration on ``fun(x) -> (residual, Jacobian)`` (numpy arrays)."""
    x = np.array(x0, dtype=float)
    for _ in range(iterations):
        r, jac = (np.atleast_2d(np.asarray(v, dtype=float)) for v in fun(x))
        r = r.ravel()
        if np.all(np.abs(r) < 1e-13):
            break
        try:
            step = np.linalg.solve(jac, r)
        except np.linalg.LinAlgError:
            break
        x = x - step
    return x


def operating_point(params: ParameterSet, name: str, *, friction: str | None = None,
                    estimates: str | Mapping[str, float] = "true", modes: int | None = None,
                    controller: str | None = None,
                    overrides: Mapping[str, float] | None = None,
                    design: Mapping[str, float] | None = None) -> OperatingPoint:
    """Compute an operating point (see the module docstring).

    Parameters
    ----------
    params : ParameterSet
        Parameter set.
    name : {"dwell", "peak_velocity"}
        Which point.
    friction : {"sliding", "stuck"}, optional
        Friction treatment; default "sliding".  "stuck" is only defined at the dwell.
    estimates : "true", "zero" or mapping
        Frozen estimates of the paper's law: the true plant values (F_C_hat = F_SC_hat = 0 at the
        dwell), all zero, or explicit values by name (J_h, EI, F_C, F_SC, F_V; missing names take
        the "true" choice).  Other laws decide their states themselves
        (:meth:`~flexdesign.controllers.Law.operating_state`).
    modes, controller, overrides, design
        As in :func:`linearise`.

    Raises
    ------
    AnalysisInputError
        Unknown point, friction treatment or estimate name.
    OperatingPointError
        The point cannot be held (e.g. the friction torque exceeds the voltage saturation).
    """
    f = _functions(params, modes, controller)
    pp, pc = _parameter_vectors(f, params, modes, overrides, controller, design)
    return _operating_point(f, pp, pc, params, name, friction=friction, estimates=estimates)


def _operating_point(f: _Functions, pp: np.ndarray, pc: np.ndarray, params: ParameterSet,
                     name: str, *, friction: str | None,
                     estimates: str | Mapping[str, float]) -> OperatingPoint:
    if name not in POINTS:
        raise AnalysisInputError(f"point: {name!r} is not one of {', '.join(POINTS)}")
    friction = "sliding" if friction is None else friction
    if friction not in ("sliding", "stuck"):
        raise AnalysisInputError(f"friction: {friction!r} is not one of sliding, stuck")
    if friction == "stuck" and name != "dwell":
        raise AnalysisInputError("friction: 'stuck' is only defined at the dwell (hub at rest)")
    traj = params.trajectory
    if name == "dwell":
        t = traj.t_m + 0.5 * (traj.t_f - traj.t_m)
        desc = "middle of the first dwell: hub at rest at theta_d = R"
    else:
        t = 0.5 * traj.t_m
        desc = "middle of the first move: theta_d_dot at its maximum, theta_d_ddot = 0"
    th, thd, thdd = (float(v[0]) for v in reference(traj, np.array([t])))
    pp = _friction_vector(f, pp, friction)
    true = dict(zip([v.name for v in f.plant_system.parameters], pp, strict=True))
    n, nm = f.n_modes, f.plant.n_mechanical
    nx = len(f.plant_system.states)
    x = np.zeros(nx)  # link undeformed: the gauge filter's state (zero curvature) is zero too
    x[0], x[n + 1] = th, thd
    # extra states (LuGre bristles): their derivative = 0
    if nm > 2 * n + 2:
        def bristle_residual(z):
            x[2 * n + 2:nm] = z
            return f.bristles(x, pp)

        x[2 * n + 2:nm] = _newton(bristle_residual, np.zeros(nm - 2 * n - 2))
    u0 = float(_newton(lambda v: f.hold(x, [float(v[0]), 0.0], pp), np.zeros(1))[0])
    residual = float(f.hold(x, [u0, 0.0], pp)[0])
    if abs(residual) > 1e-8 * max(1.0, abs(thd)):
        raise OperatingPointError(f"point {name}: no voltage holds the hub acceleration at zero "
                                  f"(residual {residual:.3g} rad/s2; voltage saturation?)")
    if f.plant.drive_lag:  # the drive's lag at rest: it applies the voltage that holds the point
        x[f.plant.drive_index] = u0
    ctx = PointContext(point=name, theta_d=th, theta_d_dot=thd, theta_d_ddot=thdd,
                       voltage=u0, plant_values=true, estimates=estimates)
    try:
        state = dict(f.law.operating_state(ctx, law_config(params)))
    except ParameterError as exc:
        raise AnalysisInputError(str(exc)) from None
    names = [v.name for v in f.controller_system.states]
    unknown = sorted(set(state) - set(names))
    if unknown:
        raise AnalysisInputError(f"law {f.law.name!r}: operating_state names unknown states "
                                 f"{unknown}")
    est = {label: float(state.get(st, 0.0)) for label, st in f.law.frozen.items()}
    xc = np.array([float(state.get(v, 0.0)) for v in names])
    m = np.array([th, thd, 0.0, 0.0, th, thd, thdd])
    uc = float(f.controller_jac(t, xc, m, pc)[0][0])
    rate = np.asarray(f.controller_rate(t, xc, m, pc), dtype=float).ravel()
    if f.controller_system.period:  # a discrete-time law: the change over one sample
        rate = rate - xc
    return OperatingPoint(name=name, description=desc, time=float(t), theta_d=th, theta_d_dot=thd,
                          theta_d_ddot=thdd, friction=friction, estimates=tuple(est.items()),
                          controller_state=tuple(xc),
                          plant_state=tuple(float(v) for v in x), voltage=float(u0),
                          controller_voltage=uc, controller_rate=tuple(float(v) for v in rate),
                          controller_states=tuple(names))


def _friction_vector(f: _Functions, pp: np.ndarray, friction: str) -> np.ndarray:
    names = [v.name for v in f.plant_system.parameters]
    if friction == "sliding" and "v_stick" in names:
        pp = pp.copy()
        pp[names.index("v_stick")] = 0.0  # selects the sliding branch (8) at v = 0
    return pp


def sensor_parameter_values(params: ParameterSet) -> dict[str, float]:
    """Sensor constants of a parameter set by symbol name (encoder resolution, cut-off, ...)."""
    return {v.name: v.value for v in sensor_parameter_variables(params)}


def _ss(a, b, c, d, *, states, inputs, outputs, dt=0, name=None) -> ct.StateSpace:
    return ct.ss(np.atleast_2d(a), np.atleast_2d(b), np.atleast_2d(c), np.atleast_2d(d), dt,
                 states=list(states), inputs=list(inputs), outputs=list(outputs), name=name)


def _close(a, b, c, d, pin, pout, ac, bc, cc, dc, cin, cout, *, states) -> ct.StateSpace:
    """Plant and controller connected by signal name (what ``control.interconnect`` does).

    The controller's measurement inputs take the plant outputs of the same name and the plant's
    input ``u`` takes the controller output ``u``; inputs :data:`REFERENCES` + ``tau_d``, outputs
    the plant outputs + the controller outputs.
    """
    iu, itau = pin.index("u"), pin.index("tau_d")
    iy = [pout.index(s) for s in MEASUREMENTS]
    im = [cin.index(s) for s in MEASUREMENTS]
    ir = [cin.index(s) for s in REFERENCES]
    cu = cout.index("u")
    npl, nc = a.shape[0], ac.shape[0]
    # u = kx [xp; xc] + kw [r; tau] + dc_um d_m,u u  ->  solve the (scalar) algebraic loop
    loop_gain = float(dc[cu, im] @ d[iy, iu])
    if abs(1.0 - loop_gain) < 1e-12:
        raise AnalysisInputError("closed loop: algebraic loop through the feedthroughs is singular")
    kx = np.concatenate([dc[cu, im] @ c[iy, :], cc[cu, :]]) / (1.0 - loop_gain)
    kw = np.concatenate([dc[cu, ir], [float(dc[cu, im] @ d[iy, itau])]]) / (1.0 - loop_gain)
    nw = len(REFERENCES) + 1
    # plant outputs y = [cp, 0] x + d_u u + [0, d_tau] w ; controller outputs from y and r
    ey = np.hstack([c, np.zeros((c.shape[0], nc))]) + np.outer(d[:, iu], kx)
    fy = np.outer(d[:, iu], kw)
    fy[:, -1] += d[:, itau]
    ec = np.hstack([dc[:, im] @ ey[iy, :npl], cc + dc[:, im] @ ey[iy, npl:]])
    fc = dc[:, im] @ fy[iy, :]
    fc[:, :-1] += dc[:, ir]
    acl = np.zeros((npl + nc, npl + nc))
    bcl = np.zeros((npl + nc, nw))
    acl[:npl, :npl] = a
    acl[:npl] += np.outer(b[:, iu], kx)
    bcl[:npl] = np.outer(b[:, iu], kw)
    bcl[:npl, -1] += b[:, itau]
    acl[npl:, npl:] = ac
    acl[npl:] += bc[:, im] @ ey[iy, :]
    bcl[npl:] = bc[:, im] @ fy[iy, :]
    bcl[npl:, :-1] += bc[:, ir]
    return _ss(acl, bcl, np.vstack([ey, ec]), np.vstack([fy, fc]), states=states,
               inputs=list(REFERENCES) + ["tau_d"], outputs=list(pout) + list(cout),
               name="closed_loop")


def linearise(params: ParameterSet, *, point: str = "dwell", controller: str | None = None,
              modes: int | None = None, friction: str | None = None,
              estimates: str | Mapping[str, float] = "true", strain_feedback: bool = True,
              overrides: Mapping[str, float] | None = None,
              design: Mapping[str, float] | None = None,
              closed_loop: bool = True) -> LinearModel:
    """Linearise plant, controller and loop at an operating point.

    Parameters
    ----------
    params : ParameterSet
        Parameter set (structure, nominal values).
    point : {"dwell", "peak_velocity"}
        Operating point (module docstring).
    controller : str, optional
        A law with the configured keys (default: the configured law).
    modes : int, optional
        Number of assumed modes N (default ``params.link.modes``).
    friction : {"sliding", "stuck"}, optional
        Friction treatment at the dwell (default "sliding").
    estimates : "true", "zero" or mapping
        Frozen parameter estimates (see :func:`operating_point`).
    strain_feedback : bool
        False: the strain gauge is disconnected from the controller (module docstring).
    overrides : mapping, optional
        Plant or controller parameter values by name (e.g. ``{"k_m": 0.5}``), checked against
        their admissible ranges; no model is rebuilt.
    design : mapping, optional
        The law's designed values by key, held fixed instead of its design step's on ``params``
        (:func:`flexdesign.closedloop.parameter_values`; e.g. a nominal design on a drawn plant).
    closed_loop : bool
        Build :attr:`LinearModel.closed_loop` (default True; False leaves it None: the stability
        check reads the loop only and saves its construction).

    Returns
    -------
    LinearModel
    """
    f = _functions(params, modes, controller)
    pp, pc = _parameter_vectors(f, params, modes, overrides, controller, design)
    op = _operating_point(f, pp, pc, params, point, friction=friction, estimates=estimates)
    pp = _friction_vector(f, pp, op.friction)
    ps, cs = f.plant_system, f.controller_system
    _, _, a, b, c, d = (np.array(v) for v in f.plant_jac(np.array(op.plant_state),
                                                         [op.voltage, 0.0], pp))
    plant = _ss(a, b, c, d, states=[v.name for v in ps.states], inputs=[v.name for v in ps.inputs],
                outputs=[v.name for v in ps.outputs], name="plant")
    xc = np.array(op.controller_state)
    m = np.array([op.theta_d, op.theta_d_dot, 0.0, 0.0, op.theta_d, op.theta_d_dot, op.theta_d_ddot])
    _, ac, bc, cc, dc = (np.atleast_2d(np.array(v))
                         for v in f.controller_jac(op.time, xc, m, pc))
    frozen = set(f.law.frozen.values())
    keep = [i for i, v in enumerate(cs.states) if v.name not in frozen]
    ny, nm = len(cs.outputs), len(cs.inputs)
    ac = ac.reshape(len(cs.states), len(cs.states))[np.ix_(keep, keep)]
    bc = bc.reshape(len(cs.states), nm)[keep, :]
    cc = cc.reshape(ny, len(cs.states))[:, keep]
    dc = dc.reshape(ny, nm)
    cin = [v.name for v in cs.inputs]
    if not strain_feedback:
        for sig in ("w0pp", "w0pp_dot"):
            bc[:, cin.index(sig)] = 0.0
            dc[:, cin.index(sig)] = 0.0
    ctrl = _ss(ac, bc, cc, dc, states=[cs.states[i].name for i in keep], inputs=cin,
               outputs=[v.name for v in cs.outputs], dt=cs.period or 0, name="controller")
    values = tuple(zip([v.name for v in ps.parameters], (float(v) for v in pp), strict=True)) + \
        tuple(zip([v.name for v in cs.parameters], (float(v) for v in pc), strict=True))
    vals = dict(values)
    lam = np.array([vals[f"modal_lam_{i + 1}"] for i in range(f.n_modes)])
    freqs = lam**2 * np.sqrt(vals["EI"] / (vals["rho"] * vals["l"] ** 4)) / (2 * np.pi)
    common = dict(point=op, plant=plant, controller=ctrl, params=params, values=values,
                  modes=f.n_modes, controller_name=f.law.name,
                  strain_feedback=bool(strain_feedback),
                  modal_frequencies_hz=tuple(float(v) for v in freqs),
                  energy=_modal_energy(f.n_modes, vals))
    if cs.period:  # a discrete-time law: no continuous-time loop
        return LinearModel(loop=None, closed_loop=None, **common)
    # loop broken at the plant input: L = -K P
    iy = [[v.name for v in ps.outputs].index(s) for s in MEASUREMENTS]
    im = [cin.index(s) for s in MEASUREMENTS]
    ap, bu, cy = a, b[:, [0]], c[iy, :]
    km_c, km_d = cc[[0], :], dc[np.ix_([0], im)]
    nl_p, nl_c = ap.shape[0], ac.shape[0]
    a_l = np.block([[ap, np.zeros((nl_p, nl_c))], [bc[:, im] @ cy, ac]])
    b_l = np.vstack([bu, np.zeros((nl_c, 1))])
    c_l = -np.hstack([km_d @ cy, km_c])
    states = [v.name for v in ps.states] + [cs.states[i].name for i in keep]
    loop = _ss(a_l, b_l, c_l, np.zeros((1, 1)), states=states, inputs=["u"], outputs=["u_return"],
               name="loop")
    closed = _close(a, b, c, d, [v.name for v in ps.inputs], [v.name for v in ps.outputs],
                    ac, bc, cc, dc, cin, [v.name for v in cs.outputs], states=states) \
        if closed_loop else None
    return LinearModel(loop=loop, closed_loop=closed, **common)


@memoize("analysis.linearize.sensor_functions", maxsize=8,
         holds="the sensors' Jacobian function by (estimator, period, sensor parameter names)")
def _sensor_function(estimator: str, period: float, names: tuple[str, ...]) -> ca.Function:
    """Jacobians of ``measure`` in (state, [theta, theta_dot, w0pp, w0pp_dot, n_theta, n_w0pp]),
    built once per estimator and period with the sensor constants as a parameter vector."""
    xs = ca.SX.sym("xs", 4)
    sig = ca.SX.sym("sig", 4)  # theta, theta_dot, w0pp, w0pp_dot
    noise = ca.SX.sym("n", 2)
    par = {name: ca.SX.sym(name) for name in names}
    meas, xs_next = measure(sig[0] + noise[0], sig[2], noise[1], xs, par=par, period=period,
                            estimator=estimator, theta_dot=sig[1], w0pp_dot=sig[3],
                            quantised=False)
    out = ca.vertcat(meas.theta, meas.theta_dot, meas.w0pp, meas.w0pp_dot)
    u = ca.vertcat(sig, noise)
    return ca.Function("sensor_jac", [xs, u, ca.vertcat(*par.values())],
                       [ca.jacobian(xs_next, xs), ca.jacobian(xs_next, u),
                        ca.jacobian(out, xs), ca.jacobian(out, u)])


def _sensor_matrices(params: ParameterSet) -> tuple[np.ndarray, ...]:
    return tuple(m.copy() for m in _last_of(_sensor_jacobians, params, None))


def _sensor_jacobians(params: ParameterSet, modes: None = None) -> tuple[np.ndarray, ...]:
    sp = params.sensors
    values = sensor_parameter_values(params)
    jac = _sensor_function(sp.velocity_estimator, sp.period, tuple(values))
    return tuple(np.array(v) for v in jac(np.zeros(4), np.zeros(6), list(values.values())))


def sensor_model(params: ParameterSet) -> ct.StateSpace:
    """Linear discrete model of the sensors of :func:`flexdesign.sensors.measure`.

    The Jacobian of ``measure`` (the same expressions the sampled loop runs, with the parameter
    set's sensor constants and velocity estimator); the encoder's rounding is modelled as the
    identity plus additive noise ``n_theta`` (uniform, variance Delta^2 / 12).

    Returns
    -------
    control.StateSpace
        States ``x_theta_m_prev``, ``x_w0pp_m_prev``, ``x_theta_dot_est``, ``x_w0pp_dot_est``; inputs
        theta, theta_dot, w0pp, w0pp_dot (true signals at the sample; the rates matter only for
        the ``"exact"`` estimator), ``n_theta``, ``n_w0pp``; outputs ``theta_m``, ``theta_dot_m``,
        ``w0pp_m``, ``w0pp_dot_m`` (what the controller sees).
    """
    sp = params.sensors
    a, b, c, d = _sensor_matrices(params)
    return _ss(a, b, c, d, states=[v.name for v in sensor_state_variables()],
               inputs=[*MEASUREMENTS, *_NOISE],
               outputs=["theta_m", "theta_dot_m", "w0pp_m", "w0pp_dot_m"], dt=sp.period,
               name="sensors")


def zero_order_hold(a: np.ndarray, b: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretisation (Ad, Bd) of (A, B) over the period ``h``:
    expm([[A, B], [0, 0]] h) = [[Ad, Bd], [0, I]]."""
    n, m = b.shape
    aug = np.zeros((n + m, n + m))
    aug[:n, :n], aug[:n, n:] = a * h, b * h
    e = scipy.linalg.expm(aug)
    return e[:n, :n], e[:n, n:]


def discretise(model: LinearModel, *, delay_samples: int = 1, ideal: bool = False,
               closed_loop: bool = True) -> SampledModel:
    """Sampled-data version of a linear model: what the 1 kHz digital loop does.

    The plant is discretised exactly with a zero-order hold (the matrix exponential of the augmented
    matrix [[A, B], [0, 0]] h); a continuous-time controller is integrated with the forward-Euler
    rule over one period, as :func:`flexdesign.closedloop.sampled_loop` does (a discrete-time one
    is used as it stands); the sensors are :func:`sensor_model` (or exact
    samples with ``ideal=True``); ``delay_samples`` samples of computation delay sit between the
    controller and the hold (the core's sampled simulation has none: ``delay_samples=0`` matches it).

    The blocks are composed by :mod:`flexdesign.sampling`, the routine that composes the nonlinear
    sampled step (:func:`flexdesign.closedloop.sampled_loop`), on linear values: each signal is the
    matrix of its dependence on the states, ``u`` and the noise, so the order of the blocks, the
    law's update rule and the delay line are the simulation's.  Only the blocks are linear: the
    plant's is its exact ZOH (the simulation's is RK4 sub-steps of the nonlinear plant, which
    approximate it: their linearisation at the dwell would move the sampled margins of the paper's
    gains by 0.0017 dB and 0.0011 deg and of ``examples/tuned_gains.toml`` by 0.016 dB, measured
    with the default sub-steps), the sensors' and the law's are the Jacobians of the expressions
    the simulation runs.

    Parameters
    ----------
    model : LinearModel
        Continuous-time linearisation.
    delay_samples : int
        Computation delay, samples (>= 0).
    ideal : bool
        Exact measurements instead of the sensor model.
    closed_loop : bool
        Build ``open_loop`` and ``closed_loop`` (default True; False leaves them None: the
        stability check and the lag margin read the loop only).
    """
    if isinstance(delay_samples, bool) or not isinstance(delay_samples, int) or delay_samples < 0:
        raise AnalysisInputError(f"delay_samples: must be an integer >= 0, got {delay_samples!r}")
    h = model.params.sensors.period
    p = model.plant
    ap, bp = zero_order_hold(np.asarray(p.A), np.asarray(p.B)[:, [0]], h)
    cp = np.asarray(p.C)
    pout = list(p.output_labels)
    cin = list(model.controller.input_labels)
    im = [cin.index(s) for s in MEASUREMENTS]
    ac, bc, cc, dc = (model.controller.A, model.controller.B[:, im], model.controller.C[[0], :],
                      model.controller.D[np.ix_([0], im)])
    discrete = model.controller.isdtime(strict=True)
    npl, nc, nd = ap.shape[0], ac.shape[0], delay_samples
    ns = 0 if ideal else len(sensor_state_variables())
    n = npl + ns + nc + nd
    # the sample of flexdesign.sampling on the linear blocks: each signal is the matrix of its
    # dependence on [states (plant, sensors, controller, delay line); u; n_theta, n_w0pp]
    rows = np.eye(n + 3)
    cuts = np.cumsum([0, npl, ns, nc, nd])
    xp, xs, xc, xd = (rows[i:j] for i, j in zip(cuts[:-1], cuts[1:], strict=True))
    u_in, noise = rows[n:n + 1], rows[n + 1:]
    cy = cp[[pout.index(s) for s in MEASUREMENTS], :]
    if ideal:
        def sensors(y: np.ndarray, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            return y, state
    else:
        sa, sb, sc, sd = _sensor_matrices(model.params)

        def sensors(y: np.ndarray, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            return (sc @ state + sd[:, :4] @ y + sd[:, 4:] @ noise,
                    sa @ state + sb[:, :4] @ y + sb[:, 4:] @ noise)

    def controller(y: np.ndarray, z: tuple) -> tuple:
        cs = controller_sample(y, z[1], z[0], z[2], sensors=sensors,
                               law=lambda m, x: (cc @ x + dc @ m, ac @ x + bc @ m, None),
                               period=h, discrete=discrete, delay=nd, cat=np.vstack)
        return (cs.sensors_next, cs.law_next, cs.line_next), cs.applied, None

    xp_next, z_next, applied, _ = loop_sample(xp, (xs, xc, xd), measure=lambda x: cy @ x,
                                              controller=controller,
                                              hold=lambda x, v: ap @ x + bp @ v,
                                              plant_input=u_in)
    nxt = np.vstack([xp_next, *z_next])
    A, Bu, Bn = nxt[:, :n], nxt[:, n:n + 1], nxt[:, n + 1:]
    out_row, out_d = applied[:, :n], applied[:, n + 1:]
    states = list(p.state_labels)
    if not ideal:
        states += [v.name for v in sensor_state_variables()]
    states += list(model.controller.state_labels) + [f"x_u_delay_{j + 1}" for j in range(nd)]
    loop = _ss(A, Bu, -out_row, np.zeros((1, 1)), states=states, inputs=["u"], outputs=["u_return"],
               dt=h, name="sampled_loop")
    if not closed_loop:
        return SampledModel(open_loop=None, loop=loop, closed_loop=None, period=h,
                            delay_samples=nd, ideal=bool(ideal))
    B = np.hstack([Bu, Bn])
    C = np.vstack([out_row, np.hstack([cp, np.zeros((cp.shape[0], n - npl))])])
    D = np.vstack([np.hstack([np.zeros((1, 1)), out_d]), np.zeros((cp.shape[0], 3))])
    open_loop = _ss(A, B, C, D, states=states, inputs=["u", *_NOISE], outputs=["u_ctrl", *pout],
                    dt=h, name="sampled_open_loop")
    # close u = u_ctrl (no feedthrough from u to u_ctrl: the plant outputs depend on the state only)
    a_cl = A + Bu @ out_row
    b_cl = Bn + Bu @ out_d
    c_cl = C + D[:, [0]] @ out_row
    d_cl = D[:, 1:] + D[:, [0]] @ out_d
    closed = _ss(a_cl, b_cl, c_cl, d_cl, states=states, inputs=list(_NOISE),
                 outputs=["u_ctrl", *pout], dt=h, name="sampled_closed_loop")
    return SampledModel(open_loop=open_loop, loop=loop, closed_loop=closed, period=h,
                        delay_samples=nd, ideal=bool(ideal))
