"""The paper's law: adaptive filtered PIDS control with adaptive friction compensation, and its
two baselines.

Controller state (continuous time; the sampled controller integrates the derivatives with the
forward-Euler rule over one sampling period):

    xc = [e_I, s_hat, J_h_hat, EI_hat, F_C_hat, F_SC_hat, F_V_hat]

(state variables are named ``x_e_I``, ``x_s_hat``, ``x_J_h_hat``, ...).

Equations (paper numbers), with e = theta - theta_d (14) and M_0 = EI_g w''(0) the root moment
measured by the strain gauge (EI_g: the gauge's moment calibration, nominally EI)::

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
``flexdesign.derivation`` checks the cancellation symbolically.

The friction-regressor velocity v is the measured theta_dot in the paper; ``regressor_velocity``
selects the reference velocity theta_r_dot = theta_dot - s (17) or the desired theta_d_dot instead.

The defaults are the gains of the experiment (Table 2) and the smoothing widths the paper states.

Baselines (same plant, same gains, same keys):

- ``no_friction_compensation``: no friction feed-forward and no friction estimates (the coupled
  sliding-surface controller in the style of Lee & Prevost 2005, with the J_h, EI adaptation);
- ``unfiltered``: the adaptive controller with s_hat replaced by s in (22).

Linearisation: the estimates are frozen (:attr:`Law.frozen`), by default at the true plant values,
with the dry-friction estimates at zero at the dwell (:mod:`flexdesign.analysis.linearize`).

Anti-windup (a drive with a voltage limit, ``drive.u_max`` finite; :meth:`AdaptiveLaw.limited`)
-------------------------------------------------------------------------------------------------
The law integrates twice: the error integral e_I (16) and the estimates p_hat (31)-(33).  When
the command u of (22) exceeds the limit the motor receives u_a = clip(u, -u_max, u_max) instead,
and both integrators keep running on a tracking error the law cannot correct (windup).  What the
law sees is u_a (it knows its drive's limit, as the controller board clips its own output), and
at the limit (u != u_a) it

- stops integrating e_I when integrating would drive u further past the limit (conditional
  integration): u decreases with e_I (through s in (15): -k_r |.| s - K_r tanh(s / gamma_1) and,
  via s_hat, -k_D s_hat, all with k, Lambda >= 0), so e_I_dot = e pushes u further out when
  e (u - u_a) < 0; e_I then holds, and integrates again as soon as e would bring u back;
- freezes the estimates, p_hat_dot = 0: (31)-(33) adapt on s, which at the limit no longer
  measures the parameter error (the regressor's prediction y^T p_hat is not what the motor
  receives), so adapting on it would wind the estimates up;
- leaves the filter (24) alone (a first-order filter of s, bounded whatever u does).

Away from the limit the law is (15)-(42) unchanged; without a limit (``u_max = inf``) this code
is not part of the model at all.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from ..friction import smoothed_regressor
from .base import (
    DesignContext,
    Inputs,
    Law,
    LawError,
    Outputs,
    Parameter,
    PointContext,
    Signal,
    State,
    column,
)

__all__ = ["ESTIMATES", "VARIANTS", "AdaptiveLaw", "AdaptiveTerms"]

#: The parameters the law estimates, in the order of its state (and of Gamma).
ESTIMATES = ("J_h", "EI", "F_C", "F_SC", "F_V")
_ESTIMATE_UNITS = ("V.s2/rad", "V.m", "V", "V", "V.s/rad")
_GAMMA = (("J_h", "V.s4/rad3", 6.38e-3), ("EI", "V.m2/rad", 5.87), ("F_C", "V/rad", 11.48),
          ("F_SC", "V/rad", 0.45), ("F_V", "V.s2/rad3", 1.28))

#: The law and its two baselines: name -> (friction compensation, filtered surface in (22)).
VARIANTS: dict[str, tuple[bool, bool]] = {
    "adaptive": (True, True),
    "no_friction_compensation": (False, True),
    "unfiltered": (True, False),
}

_PARAMETERS: tuple[Parameter, ...] = (
    Parameter("Lambda", "1/s", "integral weight Lambda in (15)", 1e-7, "nonnegative"),
    Parameter("k", "1/s", "sliding-surface gain k (15)", 5.0, tune=(0.5, 100.0)),
    Parameter("k_m", "rad/(V.s)", "strain (moment) feedback gain k_m (15)", 0.87,
              tune=(0.01, 8.7)),
    Parameter("k_r", "s2/rad2", "gain k_r of the coupling term in (22)", 55.4, "nonnegative",
              tune=(0.05, 554.0)),
    Parameter("K_r", "V", "robust gain K_r of u_r (35)", 0.97, "nonnegative", tune=(0.01, 20.0)),
    Parameter("T", "s", "time constant T of the low-pass filter (24)", 0.01, tune=(1e-3, 0.1)),
    Parameter("k_D", "V.s/rad", "filtered-surface gain k_D (22)", 1.15, tune=(0.115, 100.0)),
    Parameter("gamma_1", "rad/s", "smoothing width gamma_1 of u_r = K_r tanh(s/gamma_1)", 0.01,
              tune=(1e-3, 1.0)),
    Parameter("gamma_2", "rad/s", "smoothing width gamma_2 of the friction regressor (42)", 0.01),
    Parameter("regressor_velocity", "", "velocity used in the friction regressor", "actual",
              "choice", choices=("actual", "reference", "desired"),
              tune=("actual", "reference", "desired")),
    *(Parameter(f"Gamma.{n}", unit, f"adaptation gain of {n}", value, "nonnegative",
                tune=(value / 10, value * 10) if n == "F_C" else None)
      for n, unit, value in _GAMMA),
    *(Parameter(f"initial_estimates.{n}", unit, f"initial estimate of {n}", 0.0, "any",
                symbolic=False) for n, unit in zip(ESTIMATES, _ESTIMATE_UNITS, strict=True)),
    Parameter("EI_gauge", "V.m", "moment calibration of the strain gauge (the arm's EI)",
              designed=True, basis="plant"),
    Parameter("theta_dot_s_reg", "rad/s", "Stribeck velocity used in the regressor (42)",
              designed=True),
)

_STATES: tuple[State, ...] = (
    State("x_e_I", "rad.s", "integral of the tracking error (16)"),
    State("x_s_hat", "rad/s", "filtered sliding surface (24)"),
    *(State(f"x_{n}_hat", unit, f"estimate of {n}", f"initial_estimates.{n}")
      for n, unit in zip(ESTIMATES, _ESTIMATE_UNITS, strict=True)),
)

_SIGNALS: tuple[Signal, ...] = (
    Signal("s", "rad/s", "sliding surface (15)"),
    Signal("s_hat", "rad/s", "filtered sliding surface (24)"),
    *(Signal(f"{n}_hat", unit, f"estimate of {n}")
      for n, unit in zip(ESTIMATES, _ESTIMATE_UNITS, strict=True)),
)


@dataclass(frozen=True)
class AdaptiveTerms:
    """The terms of the law at one point (CasADi SX): what :meth:`AdaptiveLaw.terms` returns."""

    u: ca.SX
    xdot: ca.SX
    e: ca.SX
    e_dot: ca.SX
    s: ca.SX
    theta_r_ddot: ca.SX
    regressor: ca.SX


class AdaptiveLaw(Law):
    """Adaptive filtered PIDS controller with friction compensation (15)-(42), or a baseline.

    Parameters
    ----------
    variant : str
        One of :data:`VARIANTS`.
    """

    time = "continuous"
    parameters = _PARAMETERS
    states = _STATES
    signals = _SIGNALS
    frozen = {n: f"x_{n}_hat" for n in ESTIMATES}
    reported_estimates = tuple(zip(ESTIMATES, _ESTIMATE_UNITS, strict=True))

    def __init__(self, variant: str = "adaptive") -> None:
        if variant not in VARIANTS:
            raise LawError(f"adaptive law: variant {variant!r} is not one of {', '.join(VARIANTS)}")
        self.name = variant
        self.friction_compensation, self.filtered = VARIANTS[variant]
        self.description = {
            "adaptive": "the paper's adaptive filtered PIDS controller with adaptive friction "
                        "compensation (15)-(42)",
            "no_friction_compensation": "the paper's controller without friction compensation "
                                        "(J_h, EI adaptation only)",
            "unfiltered": "the paper's controller with the unfiltered surface s in (22)",
        }[variant]

    @property
    def estimates(self) -> tuple[str, ...]:
        """Names of the parameters this variant estimates."""
        return ESTIMATES if self.friction_compensation else ESTIMATES[:2]

    def equations(self, x: ca.SX, y: Inputs, p: Mapping[str, Any]) -> Outputs:
        """Control voltage (22), controller-state derivatives and signals."""
        c = self.terms(x, y, p)
        signals = {"s": c.s, "s_hat": x[1]}
        for i, name in enumerate(ESTIMATES):
            signals[f"{name}_hat"] = x[2 + i] if name in self.estimates else ca.SX(np.nan)
        return Outputs(u=c.u, next=c.xdot, signals=signals)

    def limited(self, x: ca.SX, y: Inputs, p: Mapping[str, Any], out: Outputs,
                applied: ca.SX) -> Outputs:
        """Anti-windup at the drive's voltage limit (module docstring): conditional integration
        of e_I, estimates frozen."""
        excess = out.u - applied
        nxt = column(out.next)
        e = y.theta - y.theta_d
        e_int_dot = ca.if_else(e * excess < 0, 0.0, nxt[0])
        at_limit = excess != 0
        adapt = ca.vertcat(*(ca.if_else(at_limit, 0.0, nxt[i]) for i in range(2, nxt.numel())))
        return Outputs(u=out.u, next=ca.vertcat(e_int_dot, nxt[1], adapt), signals=out.signals)

    def terms(self, x: ca.SX, y: Inputs, p: Mapping[str, Any]) -> AdaptiveTerms:
        """The terms of (15)-(42) for the given state, measurements and parameters."""
        e_int, s_hat = x[0], x[1]
        p_hat = x[2:2 + len(ESTIMATES)]
        lam, k, k_m = p["Lambda"], p["k"], p["k_m"]
        e = y.theta - y.theta_d
        e_dot = y.theta_dot - y.theta_d_dot
        moment = p["EI_gauge"] * y.w0pp
        moment_dot = p["EI_gauge"] * y.w0pp_dot
        s = (e_dot + lam * e) + k * (e + lam * e_int) - k_m * moment
        theta_r_ddot = (y.theta_d_ddot - lam * e_dot) - k * (e_dot + lam * e) + k_m * moment_dot
        velocity = {"actual": y.theta_dot, "reference": y.theta_dot - s,
                    "desired": y.theta_d_dot}[p["regressor_velocity"]]
        s1 = smoothed_regressor(velocity, theta_dot_s=p["theta_dot_s_reg"], gamma_2=p["gamma_2"])
        reg = ca.vertcat(theta_r_ddot, -y.w0pp, s1)
        gamma = ca.vertcat(*(p[f"Gamma_{n}"] for n in ESTIMATES))
        if not self.friction_compensation:
            mask = ca.DM([1, 1, 0, 0, 0])
            reg = reg * mask
            gamma = gamma * mask
        damping_term = s_hat if self.filtered else s
        u = (ca.dot(reg, p_hat)
             - p["k_r"] * ca.fabs(moment * (y.theta_d_dot - lam * e)) * s
             - (e_dot + lam * e) / k_m
             - p["k_D"] * damping_term
             - p["K_r"] * ca.tanh(s / p["gamma_1"]))
        xdot = ca.vertcat(e, (s - s_hat) / p["T"], -gamma * reg * s)
        return AdaptiveTerms(u=u, xdot=xdot, e=e, e_dot=e_dot, s=s, theta_r_ddot=theta_r_ddot,
                             regressor=reg)

    def design(self, context: DesignContext, config: Mapping[str, Any]) -> dict[str, float]:
        """The gauge's moment calibration and the regressor's Stribeck velocity: the plant's.

        The calibration has ``basis="plant"``: a static load at the tip calibrates the gauge on
        the arm it is mounted on, so on a drawn plant it is that plant's EI.  The Stribeck
        velocity is identified on the nominal rig (Table 1) and enters (42) nonlinearly, so the
        law does not adapt it: in a study it keeps the nominal value on every drawn plant
        (``basis="nominal"``; :mod:`flexdesign.controllers.base`, Design basis).
        """
        plant = context.params.plant
        return {"EI_gauge": plant.EI, "theta_dot_s_reg": plant.theta_dot_s}

    def operating_state(self, context: PointContext,
                        config: Mapping[str, Any]) -> dict[str, float]:
        """Frozen estimates: the true plant values (F_C_hat = F_SC_hat = 0 at the dwell), all
        zero, or values by name (missing names take the "true" choice)."""
        true = context.plant_values
        est = {n: float(true[n]) for n in ESTIMATES}
        if context.point == "dwell":
            est["F_C"] = est["F_SC"] = 0.0
        estimates = context.estimates
        if isinstance(estimates, str):
            if estimates == "zero":
                est = dict.fromkeys(ESTIMATES, 0.0)
            elif estimates != "true":
                raise LawError(f"estimates: {estimates!r} is not one of true, zero or a mapping")
        else:
            for key, value in estimates.items():
                if key not in ESTIMATES:
                    raise LawError(f"estimates: unknown estimate {key!r} (one of "
                                   f"{', '.join(ESTIMATES)})")
                est[key] = float(value)
        return {f"x_{n}_hat": v for n, v in est.items()}
