"""A straightforward scipy/numpy implementation of the sampled-data loop, for benchmarking only.

It re-types the plant (assumed modes + Karnopp friction), the control law (22) with the adaptation
(31)-(33) and filter (24), and the trajectory (50)-(51) in numpy, and steps
``scipy.integrate.solve_ivp`` from sample to sample with the voltage held constant (zero-order hold),
ideal sensors.  The modal constants come from the package (they are data, not equations).  This is
the "obvious" implementation the compiled CasADi loop is compared against in ``simulation.py``.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.integrate import solve_ivp

from flexdesign.params import ParameterSet
from flexdesign.plant import build_plant

__all__ = ["simulate_reference"]


def _reference(t: float, t_m: float, t_f: float, r: float) -> tuple[float, float, float]:
    half = math.floor(t / t_f)
    tau = t - half * t_f
    sign = 1.0 if half % 2 == 0 else -1.0
    base = 0.0 if half % 2 == 0 else r
    if tau < t_m:
        x = tau / t_m
        return (base + sign * r * x**3 * (10 - 15 * x + 6 * x**2),
                sign * r * 30 * x**2 * (1 - x) ** 2 / t_m,
                sign * r * 60 * x * (1 - x) * (1 - 2 * x) / t_m**2)
    return base + sign * r, 0.0, 0.0


def simulate_reference(params: ParameterSet, *, duration: float, rtol: float = 1e-8,
                       atol: float = 1e-10) -> tuple[np.ndarray, np.ndarray]:
    """Return sample times and theta of the adaptive controller, ideal sensors."""
    plant = build_plant(params)
    sh, cal = plant.shapes, plant.calibration
    pl, fp, cp, tr = params.plant, params.friction, params.controller, params.trajectory
    n = sh.n
    l, rho = cal.length, cal.rho
    m_link = rho * l**3
    c = sh.coupling
    stiff = pl.EI / l * sh.lam**4
    damp = 2 * pl.zeta * sh.lam**2 * math.sqrt(pl.EI / (rho * l**4)) * m_link
    j_eff = pl.J_h + m_link * (sh.rigid_inertia - c @ c)
    f_s = pl.F_C + pl.F_SC
    gamma = np.array([cp.Gamma.J_h, cp.Gamma.EI, cp.Gamma.F_C, cp.Gamma.F_SC, cp.Gamma.F_V])

    def rhs(_t: float, x: np.ndarray, u: float) -> np.ndarray:
        q, v, qd = x[1:n + 1], x[n + 1], x[n + 2:]
        elastic = damp * qd + stiff * q
        load = u + c @ elastic
        if abs(v) < fp.v_stick:
            fric = min(max(load + j_eff * v / fp.t_stick, -f_s), f_s)
        else:
            fric = (pl.F_C + pl.F_SC * math.exp(-((v / pl.theta_dot_s) ** 2))) * math.copysign(1, v) \
                + pl.F_V * v
        acc = (load - fric) / j_eff
        return np.concatenate(([v], qd, [acc], -c * acc - elastic / m_link))

    h = params.sensors.period
    steps = int(round(duration / h))
    x = np.zeros(2 * n + 2)
    e_int, s_hat, p_hat = 0.0, 0.0, np.zeros(5)
    theta = np.empty(steps)
    for k in range(steps):
        t = k * h
        th, thd, thdd = _reference(t, tr.t_m, tr.t_f, tr.R)
        w0pp = sh.root_curvature @ x[1:n + 1] / l
        w0pp_dot = sh.root_curvature @ x[n + 2:] / l
        e, e_dot = x[0] - th, x[n + 1] - thd
        s = (e_dot + cp.Lambda * e) + cp.k * (e + cp.Lambda * e_int) - cp.k_m * pl.EI * w0pp
        th_r_dd = (thdd - cp.Lambda * e_dot) - cp.k * (e_dot + cp.Lambda * e) + cp.k_m * pl.EI * w0pp_dot
        v = x[n + 1]
        tanh_v = math.tanh(v / cp.gamma_2)
        y = np.array([th_r_dd, -w0pp, tanh_v, math.exp(-((v / pl.theta_dot_s) ** 2)) * tanh_v, v])
        u = (y @ p_hat - cp.k_r * abs(pl.EI * w0pp * (thd - cp.Lambda * e)) * s
             - (e_dot + cp.Lambda * e) / cp.k_m - cp.k_D * s_hat - cp.K_r * math.tanh(s / cp.gamma_1))
        theta[k] = x[0]
        sol = solve_ivp(rhs, (t, t + h), x, args=(u,), rtol=rtol, atol=atol)
        x = sol.y[:, -1]
        e_int, s_hat, p_hat = e_int + h * e, s_hat + h * (s - s_hat) / cp.T, p_hat - h * gamma * y * s
    return np.arange(steps) * h, theta
