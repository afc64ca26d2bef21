"""Joint friction: the paper's static model (6)-(10), its smoothed regressor (42), LuGre.

All functions take and return CasADi ``SX`` expressions, so that the plant (which must be able to
stick) and the controller's compensation are built from the same formulas.

Static model with stick logic
-----------------------------
Sliding friction is (8)  F_m(v) = [F_C + F_SC exp(-(v/v_s)^2)] sgn(v) + F_V v.  A plain ``sgn`` cannot
hold a hub at rest under a torque below the breakaway level F_S = F_C + F_SC (it chatters), and a
``tanh`` regularisation lets it creep.  The plant therefore uses Karnopp's stick logic: inside the
velocity band |v| < ``v_stick`` the friction is the torque that would hold the hub, F_req, clipped to
+-F_S.  F_req is computed from the hub equation so that the hub's velocity decays to zero with the
time constant ``t_stick``; a hub at rest with |F_req| <= F_S therefore stays exactly at rest, and it
breaks away as soon as the required holding torque exceeds F_S.

LuGre model
-----------
Canudas de Wit et al. (1995): bristle state z with dz/dt = v - sigma_0 |v| z / g(v),
g(v) = F_C + F_SC exp(-(v/v_s)^2), F = sigma_0 z + sigma_1 dz/dt + F_V v.  Under a constant torque
below F_C the bristles deflect by about F/sigma_0 (presliding) and the hub then only drifts slowly,
a known property of the LuGre model (Dupont et al., 2002); the static model is the one that holds a
hub exactly at rest.
"""

from __future__ import annotations

import casadi as ca

__all__ = [
    "stribeck_level",
    "regressor",
    "smoothed_regressor",
    "sliding_friction",
    "karnopp_friction",
    "lugre_friction",
]


def stribeck_level(v: ca.SX, *, F_C: ca.SX, F_SC: ca.SX, theta_dot_s: ca.SX) -> ca.SX:
    """Velocity-dependent dry-friction level g(v) = F_C + F_SC exp(-(v/v_s)^2) of (8)."""
    return F_C + F_SC * ca.exp(-((v / theta_dot_s) ** 2))


def regressor(v: ca.SX, *, theta_dot_s: ca.SX) -> ca.SX:
    """Regressor S(v) = [sgn v, exp(-(v/v_s)^2) sgn v, v] of the LIP model (9)."""
    sgn = ca.sign(v)
    return ca.vertcat(sgn, ca.exp(-((v / theta_dot_s) ** 2)) * sgn, v)


def smoothed_regressor(v: ca.SX, *, theta_dot_s: ca.SX, gamma_2: ca.SX) -> ca.SX:
    """Smoothed regressor S_1(v) of (42): sgn replaced by tanh(v/gamma_2)."""
    th = ca.tanh(v / gamma_2)
    return ca.vertcat(th, ca.exp(-((v / theta_dot_s) ** 2)) * th, v)


def sliding_friction(v: ca.SX, *, F_C: ca.SX, F_SC: ca.SX, F_V: ca.SX,
                     theta_dot_s: ca.SX) -> ca.SX:
    """Static friction model (8) = S(v)^T p_f with p_f = [F_C, F_SC, F_V] (10)."""
    return ca.dot(regressor(v, theta_dot_s=theta_dot_s), ca.vertcat(F_C, F_SC, F_V))


def karnopp_friction(v: ca.SX, holding: ca.SX, *, F_C: ca.SX, F_SC: ca.SX, F_V: ca.SX,
                     theta_dot_s: ca.SX, v_stick: ca.SX) -> ca.SX:
    """Static model (8) with Karnopp stick logic.

    Parameters
    ----------
    v : SX
        Hub velocity, rad/s.
    holding : SX
        Friction torque F_req that would bring the hub to rest (see module docstring), V.
    v_stick : SX
        Half-width of the stick band, rad/s.
    """
    f_s = F_C + F_SC
    stuck = ca.fmin(ca.fmax(holding, -f_s), f_s)
    slide = sliding_friction(v, F_C=F_C, F_SC=F_SC, F_V=F_V, theta_dot_s=theta_dot_s)
    return ca.if_else(ca.fabs(v) < v_stick, stuck, slide)


def lugre_friction(v: ca.SX, z: ca.SX, *, F_C: ca.SX, F_SC: ca.SX, F_V: ca.SX,
                   theta_dot_s: ca.SX, sigma_0: ca.SX, sigma_1: ca.SX) -> tuple[ca.SX, ca.SX]:
    """LuGre friction torque and bristle rate ``(F, dz/dt)``."""
    g = stribeck_level(v, F_C=F_C, F_SC=F_SC, theta_dot_s=theta_dot_s)
    zdot = v - sigma_0 * ca.fabs(v) * z / g
    return sigma_0 * z + sigma_1 * zdot + F_V * v, zdot
