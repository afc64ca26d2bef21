"""LQG on the N-mode model: discrete-time LQR with integral action and a steady-state Kalman
filter, designed at the sampling rate from the linearised plant.

Design model (:meth:`LqgLaw.design`).  The plant expressions the simulation and the check run
(:func:`flexdesign.closedloop.plant_system`, i.e. :meth:`flexdesign.plant.Plant.equations`) with
``N_design`` assumed modes, linearised by CasADi at the check's small-signal point
(:mod:`flexdesign.analysis.linearize`, ``"dwell"``), as the design context gives it
(:attr:`~flexdesign.controllers.DesignContext.linear_model`, the loop layer's
:func:`flexdesign.closedloop.dwell_model`: the same Jacobians the check evaluates; the law builds
no model of its own): hub at rest on theta_d = R, link undeformed,
u = 0, friction on its sliding branch (the stick band v_stick = 0: CasADi differentiates sgn to 0,
so only the viscous slope F_V remains; a LuGre plant is designed on the same static-friction
model).  The drive's lag (``drive.tau_e``) and the gauge's analogue low-pass
(``sensors.gauge_filter_hz``) are left out of the design model: the design knows the arm, and
its state table stays the same whatever the electronics (the loop it runs in, the check and the
lag margin hold them; ``tests/flexdesign/test_lqg.py`` checks that a design with a 1 ms drive lag
is the ideal drive's, and what the lag costs its margins).  State
x = [theta, q_1 .. q_N, theta_dot, q_1_dot .. q_N_dot] (the plant's own coordinates), input the
voltage, outputs the two measurements y = [theta, w''(x_g)].  The model is discretised with a
zero-order hold at the sampling period h (``scipy.signal.cont2discrete``):
x[k+1] = A x[k] + B u[k].

LQR (``control.dlqr``) on the augmented model z = [x; u_prev; x_e] with

- ``design_delay``: one sample of computation delay as a state, u_prev[k+1] = u[k], the plant
  driven by u_prev (x[k+1] = A x + B u_prev): the voltage computed at sample k acts from k + 1 on,
  as in ``flexdesign check``'s sampled loop (1-sample delay by default);
- integral action on the hub error, x_e[k+1] = x_e[k] + h (theta[k] - theta_d[k]);
- weights by Bryson's rule: Q = sum of c c^T / m^2 over the hub error (m = ``theta_max``), the hub
  velocity error (``theta_dot_max``), the tip deflection w(l) = l sum psi_i(1) q_i (``w_tip_max``)
  and the integral (``x_e_max``); R = 1 / ``voltage_max`` ^ 2.

Defaults from the paper's move (R = pi/2 in t_m = 2 s, peak velocity 15 R / (8 t_m) = 1.47 rad/s,
peak voltage about F_C + F_V 1.47 + J a = 8 V): a hub error of 0.2 % of R (``theta_max`` = 3e-3
rad), a velocity error of a tenth of the peak (0.15 rad/s), 5 mm of tip deflection, the integral
of the hub error over 20 ms (6e-5 rad.s), against 10 V.  ``N_design`` = 2 models the first two
modes (2.5 and 36 Hz clamped); the check converges at a larger N (3 on the preset): the modes
the model leaves out are the spillover.  The assumed modes are the clamped link's eigenfunctions,
the same at any N (:mod:`flexdesign.beam`), so the model's q_1 .. q_N_design are the loop's first
modal coordinates; the filter estimates them from y alone, and the higher modes reach it only
through y.

Kalman filter (``control.dlqe``) for the plant state x from y, with process noise the hub torque
(through B, std ``sigma_torque`` per sample: friction and model error) and a disturbance of each
modal rate q_i_dot (std ``sigma_modal`` per sample), and measurement noise the encoder's
quantisation (variance Delta^2 / 12) and the gauge noise (``sensors.strain_noise_std``^2), each
times a factor (``noise_theta_scale``, ``noise_w0pp_scale``).  The modal process noise is the
filter's allowance for error in the modes the model holds: without it the filter trusts a lightly
damped first mode so much that a controller designed on the nominal plant loses stability when
the payload is 20 % lighter (sampled loop, N = 4: |z|max 1.00015), and keeps only -6.3 dB of gain
margin when it is 20 % heavier; with the default 3e-4 1/s it keeps 8.8 dB and 33.8 deg in both
cases, and 8.8 dB, 33.8 deg on the nominal plant (8.4 dB, 34.1 deg without).

``dlqe`` returns the predictor gain L (x_p[k+1] = A x_p + B u + L (y - C x_p)) and the a-priori
covariance P; the law uses the same filter in its current-estimate form, with the gain
M = P C^T (C P C^T + R_n)^-1 (L = A M): the estimate at sample k uses y[k] (the encoder and gauge
reading of that sample).  The separation principle holds for it as for the predictor: the design
model in closed loop has the poles of A_z - B_z K (``dlqr``) and of A - L C (``dlqe``),
``tests/flexdesign/test_lqg.py`` checks both to 1e-9.

The law at sample k (x_p the law's a-priori estimate, r = [theta_d, theta_d_dot, theta_d_ddot]):

    x_hat  = x_p + M (y - C x_p)                                   (measurement update)
    u_lin  = U_r r - K_x (x_hat - X_r r) - K_u (u_prev - U_r r) - K_e x_e
    u      = u_lin + F_ff tanh(theta_d_dot / gamma_ff)               (Coulomb feed-forward)
    x_p+   = A x_hat + B (u_prev if design_delay else u_lin)          (time update)
    u_prev+ = u_lin,   x_e+ = x_e + h (theta_m - theta_d)

The filter's input is the linear part u_lin: the Coulomb feed-forward is meant to cancel the
plant's Coulomb friction, which the design model does not hold.  X_r r and U_r r are the model's
quasi-static reference: the hub on theta_d, theta_d_dot, the link deformed by the acceleration
theta_d_ddot (q_i = -rho l^3 c_i theta_d_ddot / k_i) and the voltage that holds it,
U_r r = J_total theta_d_ddot + F_V theta_d_dot.

Anti-windup (a drive with a voltage limit, ``drive.u_max`` finite; :meth:`LqgLaw.limited`): at
the limit the drive applies u_a = clip(u, -u_max, u_max), and the law, which knows its drive's
limit,

- feeds the filter the voltage the plant receives: the time update (and u_prev) take the linear
  part of u_a, u_a - (u - u_lin), instead of u_lin, so the estimate follows the plant, not the
  command it cannot have;
- stops integrating x_e when integrating would drive u further past the limit (conditional
  integration: u falls by K_e h e per step of x_e, so a step pushes u out when
  K_e e (u - u_a) < 0); x_e holds, and integrates again as soon as e would bring u back.

Away from the limit the law is the one above; without a limit this code is not part of the model.

The velocity estimate and the gauge's rate estimate are not read: both are filtered differences
of the same encoder and gauge samples the filter already has, so they add no information, only
noise correlated with y and a lag the model would have to hold.

Every gain is a ``designed`` parameter (:meth:`LqgLaw.parameter_table`, sized by ``N_design`` and
``design_delay``), so one compiled loop serves every design of the same size; the weights are read
by the design step only (``symbolic=False``).  ``flexdesign run`` writes K, L, M and the poles to
``metrics.json`` (:meth:`LqgLaw.design_report`).  Every designed number has the basis
``"nominal"`` (:mod:`flexdesign.controllers.base`, Design basis): ``run`` and ``check`` design on
the configuration's plant, and a study whose runs draw the plant (``robustness``, ``compare``
under an uncertainty spec, the scenarios of ``tune``) designs once on its nominal parameter set
(the nominal plant, sensors and F_C with the run's own weights) and runs that design, unchanged,
on every drawn plant: the controller does not know the true plant.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np
import scipy.signal
from threadpoolctl import threadpool_limits

from ..cache import LruCache, memoize
from ..schema import MAX_MODES
from .base import DesignContext, Inputs, Law, LawError, Outputs, Parameter, PointContext, Signal, State

__all__ = ["LqgLaw", "LqgDesign", "lqg_design"]

_REFS = ("theta_d", "theta_d_dot", "theta_d_ddot")
_REF_UNITS = ({"rad": 1}, {"rad": 1, "s": -1}, {"rad": 1, "s": -2})
_MEAS = ("theta", "w0pp")
_MEAS_UNITS = ({"rad": 1}, {"m": -1})
_VOLT = {"V": 1}


def _unit(exps: Mapping[str, int]) -> str:
    """A unit string in the grammar of the parameter tables (``"rad/s2"``, ``"1/(m.s)"``)."""
    num = [f"{k}{'' if e == 1 else e}" for k, e in sorted(exps.items()) if e > 0]
    den = [f"{k}{'' if e == -1 else -e}" for k, e in sorted(exps.items()) if e < 0]
    top = ".".join(num) or "1"
    if not den:
        return top
    return f"{top}/{den[0]}" if len(den) == 1 else f"{top}/({'.'.join(den)})"


def _ratio(a: Mapping[str, int], b: Mapping[str, int]) -> str:
    out = dict(a)
    for k, e in b.items():
        out[k] = out.get(k, 0) - e
    return _unit({k: e for k, e in out.items() if e})


def _state_units(n: int) -> list[tuple[str, dict[str, int], str]]:
    """Names, units and descriptions of the design model's plant state for n modes."""
    out = [("theta", {"rad": 1}, "hub angle")]
    out += [(f"q_{i + 1}", {}, f"modal coordinate {i + 1}") for i in range(n)]
    out += [("theta_dot", {"rad": 1, "s": -1}, "hub velocity")]
    out += [(f"q_{i + 1}_dot", {"s": -1}, f"rate of modal coordinate {i + 1}") for i in range(n)]
    return out


_PARAMETERS: tuple[Parameter, ...] = (
    Parameter("N_design", "", "number of assumed modes of the design model", 2, "count"),
    Parameter("design_delay", "", "the design model holds one sample of computation delay "
              "(the delay of the check's sampled loop)", True, "bool"),
    Parameter("theta_max", "rad", "Bryson scale of the hub error (LQR weight 1/theta_max^2)", 3e-3,
              symbolic=False, tune=(3e-4, 3e-2)),
    Parameter("theta_dot_max", "rad/s", "Bryson scale of the hub velocity error", 0.15,
              symbolic=False, tune=(0.015, 1.5)),
    Parameter("w_tip_max", "m", "Bryson scale of the tip deflection w(l)", 5e-3,
              symbolic=False, tune=(5e-4, 5e-2)),
    Parameter("x_e_max", "rad.s", "Bryson scale of the integral of the hub error", 6e-5,
              symbolic=False, tune=(6e-6, 6e-3)),
    Parameter("voltage_max", "V", "Bryson scale of the voltage (LQR weight 1/voltage_max^2)", 10.0,
              symbolic=False),
    Parameter("sigma_torque", "V", "std of the hub torque disturbance per sample (process noise "
              "of the Kalman filter)", 0.3, symbolic=False, tune=(0.01, 10.0)),
    Parameter("sigma_modal", "1/s", "std of the disturbance of each modal rate q_i_dot per sample "
              "(process noise: the filter's allowance for modal model error)", 3e-4,
              "nonnegative", symbolic=False, tune=(3e-5, 3e-3)),
    Parameter("noise_theta_scale", "1", "factor on the encoder's quantisation variance "
              "Delta^2/12 (measurement noise of the filter)", 1.0, symbolic=False),
    Parameter("noise_w0pp_scale", "1", "factor on the gauge's noise variance "
              "sensors.strain_noise_std^2", 1.0, symbolic=False),
    Parameter("coulomb_ff", "1", "Coulomb feed-forward as a fraction of the plant's F_C (0: none)",
              1.0, "nonnegative", symbolic=False),
    Parameter("gamma_ff", "rad/s", "smoothing width of the feed-forward's sign", 0.01),
    Parameter("F_ff", "V", "Coulomb feed-forward level coulomb_ff F_C", rule="nonnegative",
              designed=True),
)


def _layout(config: Mapping[str, Any]) -> tuple[int, int, bool]:
    """(N_design, plant states of the design model, design_delay), N_design range-checked."""
    n = int(config["N_design"])
    if not 1 <= n <= MAX_MODES:
        raise LawError(f"controller.N_design: must be an integer between 1 and {MAX_MODES}, "
                       f"got {n}")
    return n, 2 * n + 2, bool(config["design_delay"])


@memoize("controllers.lqg.designed_tables", maxsize=2 * MAX_MODES,  # a constant table per (n, delay)
         holds="the designed parameters of a design of n modes, by (n, delay)")
def _designed_table(n: int, delay: bool) -> tuple[Parameter, ...]:
    """The designed parameters of a design of n modes: model, gains, reference, tip row."""
    states = _state_units(n)
    out: list[Parameter] = []

    def add(key: str, unit: str, what: str) -> None:
        out.append(Parameter(key, unit, what, rule="any", designed=True))

    meas = tuple(zip(_MEAS, _MEAS_UNITS, strict=True))
    refs = tuple(zip(_REFS, _REF_UNITS, strict=True))
    for i, (ni, ui, _) in enumerate(states):
        for j, (nj, uj, _) in enumerate(states):
            add(f"A_{i + 1}_{j + 1}", _ratio(ui, uj), f"design model A[{ni}, {nj}] (ZOH)")
    for i, (ni, ui, _) in enumerate(states):
        add(f"B_{i + 1}", _ratio(ui, _VOLT), f"design model B[{ni}] (ZOH)")
    for r, (nr, ur) in enumerate(meas):
        for j, (nj, uj, _) in enumerate(states):
            add(f"C_{r + 1}_{j + 1}", _ratio(ur, uj), f"measurement row C[{nr}, {nj}]")
    for i, (ni, ui, _) in enumerate(states):
        for r, (nr, ur) in enumerate(meas):
            add(f"M_{i + 1}_{r + 1}", _ratio(ui, ur),
                f"Kalman measurement-update gain M[{ni}, {nr}]")
    for j, (nj, uj, _) in enumerate(states):
        add(f"K_{j + 1}", _ratio(_VOLT, uj), f"LQR gain on the estimate of {nj}")
    if delay:
        add("K_u", "1", "LQR gain on the delayed voltage u_prev")
    add("K_e", _ratio(_VOLT, {"rad": 1, "s": 1}), "LQR gain on the integral of the hub error")
    for i, (ni, ui, _) in enumerate(states):
        for r, (nr, ur) in enumerate(refs):
            add(f"Xr_{i + 1}_{r + 1}", _ratio(ui, ur), f"reference state X_r[{ni}, {nr}]")
    for r, (nr, ur) in enumerate(refs):
        add(f"Ur_{r + 1}", _ratio(_VOLT, ur), f"reference voltage U_r[{nr}]")
    for j, (nj, uj, _) in enumerate(states):
        add(f"Ctip_{j + 1}", _ratio({"m": 1}, uj), f"tip deflection w(l) per unit of {nj}")
    return tuple(out)


@dataclass(frozen=True)
class LqgDesign:
    """One LQG design (:func:`lqg_design`); n = 2 N + 2 plant states.

    Attributes
    ----------
    n_modes : int
        N of the design model.
    delay : bool
        The model holds one sample of computation delay.
    A_c, B_c : ndarray
        Continuous-time linearisation (n x n, n).
    A, B, C, C_tip : ndarray
        Its ZOH discretisation, the measurement rows [theta, w''(x_g)] (2 x n) and the tip row
        w(l) (n).
    A_z, B_z : ndarray
        The augmented model of z = [x; u_prev (with ``delay``); x_e] the LQR is designed on.
    Q, R : ndarray
        LQR weights on z and u.
    K : ndarray
        LQR gain (``dlqr``), u = -K z.
    G, Q_n, R_n : ndarray
        Process-noise input ([B, the modal-rate columns] or B when ``sigma_modal`` = 0), process
        and measurement noise covariances.
    L, P : ndarray
        Kalman predictor gain (n x 2) and a-priori covariance (``dlqe``).
    M : ndarray
        Measurement-update gain P C^T (C P C^T + R_n)^-1, n x 2 (A M = L).
    X_r, U_r : ndarray
        Quasi-static reference state (n x 3) and voltage (3) per (theta_d, theta_d_dot,
        theta_d_ddot).
    regulator_poles, estimator_poles : ndarray
        eig(A_z - B_z K) and eig(A - L C) as ``dlqr`` and ``dlqe`` return them.
    F_ff : float
        Coulomb feed-forward level, V.
    period : float
        Sampling period h, s.
    state_names : tuple of str
        The plant states of the model (the plant's own names).
    """

    n_modes: int
    delay: bool
    A_c: np.ndarray
    B_c: np.ndarray
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    C_tip: np.ndarray
    A_z: np.ndarray
    B_z: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    K: np.ndarray
    G: np.ndarray
    Q_n: np.ndarray
    R_n: np.ndarray
    L: np.ndarray
    P: np.ndarray
    M: np.ndarray
    X_r: np.ndarray
    U_r: np.ndarray
    regulator_poles: np.ndarray
    estimator_poles: np.ndarray
    F_ff: float
    period: float
    state_names: tuple[str, ...]

    @property
    def augmented_names(self) -> tuple[str, ...]:
        """Names of the entries of z."""
        return self.state_names + (("u_prev",) if self.delay else ()) + ("x_e",)

    def values(self) -> dict[str, float]:
        """The designed parameters by key (:meth:`LqgLaw.parameter_table`)."""
        nx = self.A.shape[0]
        out: dict[str, float] = {"F_ff": self.F_ff}
        for i in range(nx):
            out |= {f"A_{i + 1}_{j + 1}": self.A[i, j] for j in range(nx)}
            out[f"B_{i + 1}"] = self.B[i]
            out |= {f"C_{r + 1}_{i + 1}": self.C[r, i] for r in range(2)}
            out |= {f"M_{i + 1}_{r + 1}": self.M[i, r] for r in range(2)}
            out[f"K_{i + 1}"] = self.K[i]
            out |= {f"Xr_{i + 1}_{r + 1}": self.X_r[i, r] for r in range(3)}
            out[f"Ctip_{i + 1}"] = self.C_tip[i]
        if self.delay:
            out["K_u"] = self.K[nx]
        out["K_e"] = self.K[-1]
        out |= {f"Ur_{r + 1}": self.U_r[r] for r in range(3)}
        return {k: float(v) for k, v in out.items()}


#: The outputs of the design model: the two measurements and the tip deflection.
_ROWS = ("theta", "w0pp", "w_tip")


def _plant_model(context: DesignContext, n: int) -> tuple:
    """A_c, B_c, the rows [theta, w0pp] and w_tip, the state names and the plant values of the
    design model: the check's dwell linearisation, from the context (module docstring)."""
    params = context.params
    over: dict[str, dict[str, Any]] = {}
    if params.friction.model != "static":  # the sliding linearisation is the static model's
        over["friction"] = {"model": "static"}
    if params.drive.tau_e > 0:  # the design model has no drive lag (module docstring)
        over["drive"] = {"tau_e": 0.0}
    if params.sensors.gauge_filter_hz > 0:  # nor the gauge's analogue filter
        over["sensors"] = {"gauge_filter_hz": 0.0}
    model = context.linear_model(modes=n, outputs=_ROWS, overrides=over or None)
    got = model.states
    expected = tuple(f"x_{nm}" for nm, _, _ in _state_units(n))
    if got != expected:
        raise LawError(f"law 'lqg': the design model knows the plant states "
                       f"{', '.join(expected)}; this plant has {', '.join(got)}")
    c = model.C
    return model.A, model.B[:, model.inputs.index("u")], c[:2], c[2], got, dict(model.values)


def _reference_gains(a_c: np.ndarray, b_c: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """X_r (n_x x 3), U_r (3): the state and voltage with the hub on (theta_d, theta_d_dot), the
    modal rates zero and the accelerations (theta_d_ddot, 0): quasi-static deformation."""
    nx = 2 * n + 2
    acc = list(range(n + 1, nx))          # rows of theta_ddot, q_ddot
    free = list(range(1, n + 1))          # unknowns q_1 .. q_N (and u)
    lhs = np.column_stack([a_c[np.ix_(acc, free)], b_c[acc]])
    x_r, u_r = np.zeros((nx, 3)), np.zeros(3)
    for j, (th, thd, thdd) in enumerate(np.eye(3)):
        rhs = np.zeros(n + 1)
        rhs[0] = thdd
        rhs -= a_c[acc, 0] * th + a_c[acc, n + 1] * thd
        sol = np.linalg.solve(lhs, rhs)
        x_r[0, j], x_r[n + 1, j] = th, thd
        x_r[free, j] = sol[:n]
        u_r[j] = sol[n]
    return x_r, u_r


def lqg_design(context: DesignContext, config: Mapping[str, Any]) -> LqgDesign:
    """The LQG design of a design context and the law's configuration (module docstring).

    ``context`` is what the loop layer gives a design step (for a parameter set:
    :func:`flexdesign.closedloop.design_context`).

    Raises
    ------
    LawError
        A weight or noise that leaves a Riccati equation without a solution, or a plant the
        design model does not describe.
    """
    n, nx, delay = _layout(config)
    h = context.params.sensors.period
    sp = context.params.sensors
    key = (n, delay, h, tuple(sorted((k, v) for k, v in config.items())),
           float(sp.encoder_resolution), float(sp.strain_noise_std))
    a_c, b_c, c_meas, c_tip, names, values = _plant_model(context, n)
    key += (tuple(sorted(values.items())),)
    return _design(key, a_c, b_c, c_meas, c_tip, names, values)


_DESIGNS: LruCache[LqgDesign] = LruCache(
    "controllers.lqg.designs", maxsize=64,
    holds="LqgDesign by (N_design, delay, period, config, sensor noise, design model's values)")


def _design(key: tuple, a_c, b_c, c_meas, c_tip, names, values) -> LqgDesign:
    def build() -> LqgDesign:
        # single-threaded BLAS: the matrices are small, and idle OpenBLAS threads were measured
        # to make a design 7 times slower on a loaded two-core machine (111 ms against 15 ms)
        with threadpool_limits(limits=1):
            return _solve(key, a_c, b_c, c_meas, c_tip, names, values)
    return _DESIGNS.get(key, build)


def _solve(key: tuple, a_c, b_c, c_meas, c_tip, names, values) -> LqgDesign:
    n, delay, h, config = key[0], key[1], key[2], dict(key[3])
    encoder, strain = key[4], key[5]
    nx = 2 * n + 2
    sysd = scipy.signal.cont2discrete((a_c, b_c[:, None], c_meas, np.zeros((2, 1))), h,
                                      method="zoh")
    a, b = np.asarray(sysd[0]), np.asarray(sysd[1])[:, 0]
    # augmented model z = [x; u_prev; x_e]
    nz = nx + int(delay) + 1
    a_z, b_z = np.zeros((nz, nz)), np.zeros(nz)
    a_z[:nx, :nx] = a
    if delay:
        a_z[:nx, nx] = b
        b_z[nx] = 1.0
    else:
        b_z[:nx] = b
    a_z[-1, 0], a_z[-1, -1] = h, 1.0
    rows = np.zeros((4, nz))
    rows[0, 0] = 1.0                 # hub error
    rows[1, n + 1] = 1.0             # hub velocity error
    rows[2, :nx] = c_tip             # tip deflection
    rows[3, -1] = 1.0                # integral of the hub error
    scales = np.array([config["theta_max"], config["theta_dot_max"], config["w_tip_max"],
                       config["x_e_max"]])
    q = rows.T @ np.diag(1.0 / scales**2) @ rows
    q = 0.5 * (q + q.T)  # exactly symmetric (dlqr checks)
    r = np.array([[1.0 / config["voltage_max"] ** 2]])
    g = b[:, None]
    q_n = np.array([[config["sigma_torque"] ** 2]])
    if config["sigma_modal"] > 0:  # a disturbance of each modal rate
        g = np.hstack([g, np.eye(nx)[:, n + 2:]])
        q_n = np.diag([config["sigma_torque"] ** 2] + [config["sigma_modal"] ** 2] * n)
    r_n = np.diag([config["noise_theta_scale"] * encoder**2 / 12.0,
                   config["noise_w0pp_scale"] * strain**2])
    if not np.all(np.diag(r_n) > 0):
        raise LawError("law 'lqg': the Kalman filter needs measurement noise on both signals "
                       "(controller.noise_theta_scale, controller.noise_w0pp_scale > 0, "
                       "sensors.encoder_resolution and sensors.strain_noise_std > 0)")
    import control as ct  # here: python-control costs ~1 s of imports to every law's loading

    try:
        k, _, e_reg = ct.dlqr(a_z, b_z[:, None], q, r)
        ell, p, e_est = ct.dlqe(a, g, c_meas, q_n, r_n)
    except (ValueError, ArithmeticError, np.linalg.LinAlgError, ct.ControlArgument) as exc:
        raise LawError(f"law 'lqg': the Riccati equations have no stabilising solution for "
                       f"these weights ({exc})") from None
    k, ell, p = np.asarray(k)[0], np.asarray(ell), np.asarray(p)
    m = p @ c_meas.T @ np.linalg.inv(c_meas @ p @ c_meas.T + r_n)
    x_r, u_r = _reference_gains(a_c, b_c, n)
    out = LqgDesign(n_modes=n, delay=delay, A_c=a_c, B_c=b_c, A=a, B=b, C=c_meas, C_tip=c_tip,
                    A_z=a_z, B_z=b_z, Q=q, R=r, K=k, G=g, Q_n=q_n, R_n=r_n, L=ell, P=p, M=m,
                    X_r=x_r, U_r=u_r, regulator_poles=np.asarray(e_reg),
                    estimator_poles=np.asarray(e_est),
                    F_ff=float(config["coulomb_ff"] * values["F_C"]), period=h,
                    state_names=tuple(names))
    return out


def _poles(z: np.ndarray, h: float) -> list[dict[str, float | None]]:
    """Discrete poles with the continuous frequency and damping they correspond to (None for a
    pole at the origin: a delay, nothing in continuous time), slowest first."""
    out = []
    for v in sorted(np.asarray(z, dtype=complex), key=lambda v: (-abs(v), v.imag)):
        entry: dict[str, float | None] = {"re": float(v.real), "im": float(v.imag),
                                          "abs": float(abs(v)), "f_hz": None, "damping": None}
        if abs(v) > 1e-9:
            s = np.log(v) / h
            w = abs(s)
            entry["f_hz"] = float(w / (2 * np.pi))
            entry["damping"] = float(-s.real / w) if w > 0 else 1.0
        out.append(entry)
    return out


def _terms(x: ca.SX, y: Inputs, p: Mapping[str, Any]) -> dict[str, Any]:
    """The law's expressions at sample k (module docstring); ``next(u_model, x_e_next)`` is the
    state update with the filter (and u_prev) driven by ``u_model``."""
    n, nx, delay = _layout(p)
    h = p["period"]

    def mat(prefix: str, rows: int, cols: int) -> ca.SX:
        return ca.vertcat(*(ca.horzcat(*(p[f"{prefix}_{i + 1}_{j + 1}"] for j in range(cols)))
                            for i in range(rows)))

    def vec(prefix: str, size: int) -> ca.SX:
        return ca.vertcat(*(p[f"{prefix}_{i + 1}"] for i in range(size)))

    a, c, m, x_r = mat("A", nx, nx), mat("C", 2, nx), mat("M", nx, 2), mat("Xr", nx, 3)
    b, k, u_r, c_tip = vec("B", nx), vec("K", nx), vec("Ur", 3), vec("Ctip", nx)
    x_p = x[:nx]
    u_prev = x[nx] if delay else None
    x_e = x[-1]
    r = ca.vertcat(y.theta_d, y.theta_d_dot, y.theta_d_ddot)
    x_hat = x_p + ca.mtimes(m, ca.vertcat(y.theta, y.w0pp) - ca.mtimes(c, x_p))
    u_ref = ca.dot(u_r, r)
    u_lin = u_ref - ca.dot(k, x_hat - ca.mtimes(x_r, r)) - p["K_e"] * x_e
    if delay:
        u_lin = u_lin - p["K_u"] * (u_prev - u_ref)
    u_ff = u_ref + p["F_ff"] * ca.tanh(y.theta_d_dot / p["gamma_ff"])
    u = u_lin + (u_ff - u_ref)

    def nxt(u_model: ca.SX, x_e_next: ca.SX) -> ca.SX:
        x_p_next = ca.mtimes(a, x_hat) + b * (u_prev if delay else u_model)
        return ca.vertcat(*([x_p_next] + ([u_model] if delay else []) + [x_e_next]))

    return {"u": u, "u_lin": u_lin, "u_ff": u_ff, "x_hat": x_hat, "x_e": x_e, "c_tip": c_tip,
            "step": h * (y.theta - y.theta_d), "next": nxt}


class LqgLaw(Law):
    """LQG on the N-mode model (module docstring)."""

    name = "lqg"
    description = ("LQG at the sampling rate: LQR with integral action and computation delay on "
                   "the ZOH N-mode model, steady-state Kalman filter, Coulomb feed-forward")
    time = "discrete"
    parameters = _PARAMETERS
    signals = (
        Signal("theta_hat", "rad", "filtered hub angle (current estimate)"),
        Signal("w_tip_hat", "m", "estimated tip deflection w(l) (current estimate)"),
        Signal("u_ff", "V", "feed-forward voltage U_r r + F_ff tanh(theta_d_dot / gamma_ff)"),
    )

    def state_table(self, config: Mapping[str, Any]) -> tuple[State, ...]:
        n, _, delay = _layout(config)
        out = [State(f"x_hat_{nm}", _unit(u), f"a-priori estimate of the {what}")
               for nm, u, what in _state_units(n)]
        if delay:
            out.append(State("x_u_prev", "V", "linear part of the voltage of the last sample"))
        out.append(State("x_e_int", "rad.s", "integral of the measured hub error"))
        return tuple(out)

    def parameter_table(self, config: Mapping[str, Any]) -> tuple[Parameter, ...]:
        n, _, delay = _layout(config)
        return tuple(self.parameters) + _designed_table(n, delay)

    def equations(self, x: ca.SX, y: Inputs, p: Mapping[str, Any]) -> Outputs:
        t = _terms(x, y, p)
        return Outputs(u=t["u"], next=t["next"](t["u_lin"], t["x_e"] + t["step"]),
                       signals={"theta_hat": t["x_hat"][0],
                                "w_tip_hat": ca.dot(t["c_tip"], t["x_hat"]), "u_ff": t["u_ff"]})

    def limited(self, x: ca.SX, y: Inputs, p: Mapping[str, Any], out: Outputs,
                applied: ca.SX) -> Outputs:
        """Anti-windup at the drive's voltage limit (module docstring): the filter takes the
        linear part of the applied voltage, the integral of the hub error is conditional."""
        t = _terms(x, y, p)
        excess = out.u - applied
        # exactly u_lin below the limit (u - (u - u_lin) would round)
        applied_lin = ca.if_else(excess != 0, applied - (t["u"] - t["u_lin"]), t["u_lin"])
        e = y.theta - y.theta_d
        x_e = ca.if_else(p["K_e"] * e * excess < 0, t["x_e"], t["x_e"] + t["step"])
        return Outputs(u=out.u, next=t["next"](applied_lin, x_e), signals=out.signals)

    def design(self, context: DesignContext, config: Mapping[str, Any]) -> dict[str, float]:
        """Model, Kalman and LQR gains, reference and feed-forward (module docstring)."""
        return lqg_design(context, config).values()

    def operating_state(self, context: PointContext,
                        config: Mapping[str, Any]) -> dict[str, float]:
        """The estimate on the plant's state at the point, the delayed voltage on the linear part
        of the voltage that holds it."""
        super().operating_state(context, config)
        n, _, delay = _layout(config)
        out = {"x_hat_theta": context.theta_d, "x_hat_theta_dot": context.theta_d_dot}
        if delay:
            ff = config["coulomb_ff"] * context.plant_values["F_C"] * float(
                np.tanh(context.theta_d_dot / config["gamma_ff"]))
            out["x_u_prev"] = context.voltage - ff
        return out

    def design_report(self, context: DesignContext, config: Mapping[str, Any]) -> dict[str, Any]:
        """K, L, M, the poles of regulator and estimator, the weights and the design model."""
        d = lqg_design(context, config)
        names = list(d.state_names)
        return {
            "N_design": d.n_modes,
            "N_loop": context.plant.n_modes,
            "delay_state": d.delay,
            "period_s": d.period,
            "K": dict(zip(d.augmented_names, (float(v) for v in d.K), strict=True)),
            "L": {"states": names, "measurements": list(_MEAS), "matrix": d.L.tolist()},
            "M": {"states": names, "measurements": list(_MEAS), "matrix": d.M.tolist()},
            "regulator_poles": _poles(d.regulator_poles, d.period),
            "estimator_poles": _poles(d.estimator_poles, d.period),
            "weights": {"Q_diag": dict(zip(d.augmented_names, np.diag(d.Q).tolist(),
                                           strict=True)),
                        "R": float(d.R[0, 0]),
                        "process_noise_var": {"hub_torque": float(d.Q_n[0, 0]),
                                              "modal_rates": np.diag(d.Q_n)[1:].tolist()},
                        "measurement_noise_var": dict(zip(_MEAS, np.diag(d.R_n).tolist(),
                                                          strict=True))},
            "model": {"states": names, "A": d.A.tolist(), "B": d.B.tolist(),
                      "C": d.C.tolist()},
            "F_ff_V": d.F_ff,
        }
