"""Collocated PD on the hub with strain-rate feedback and Coulomb feed-forward: the classic
flexible-link baseline (as in the Quanser rotary flexible link labs).

    u = -K_p e - K_d e_dot + K_s M_0_dot + F_ff tanh(theta_d_dot / gamma_ff)

with e = theta - theta_d, M_0 = EI_g w''(0) the root moment the strain gauge measures
(EI_g: its calibration, the plant's EI) and M_0_dot its rate estimate.  The PD acts on the
collocated hub signals only, so on its own it leaves the link's modes to their structural damping.
The moment-rate term damps them: the root moment drives the hub (J_eff theta_ddot = u + M_0 + ...,
:mod:`flexdesign.plant`), and for a hub coupled to a tip by a spring, a hub torque K_s M_0_dot with
K_s > 0 adds the damping K_s k / J to the relative motion (a two-mass model: M_0 = k delta,
delta_ddot = -k (1/m + 1/J) delta - K_s k delta_dot / J).  The feed-forward cancels the Coulomb
friction during the moves only: it reads the desired velocity, so it adds nothing at rest and
nothing to the linearised loop (set F_ff = 0 to turn it off).

The law has no state, so nothing winds up at a drive's voltage limit (``drive.u_max``): it keeps
the default :meth:`~flexdesign.controllers.Law.limited`, and the drive clips its voltage.
Defaults: checked on the preset plant with ``flexdesign check`` (``tests/analysis/test_laws.py``);
tuning ranges a decade around them, and K_p up to 2000
V/rad, K_d up to 100 V.s/rad: without integral action the hub sticks as soon as the voltage falls
inside the stiction band, so the dwell error is bounded by F_S / K_p only.  A dwell limit of
0.01 rad on every scenario (the built-in tuning spec's until issue 27; Coulomb and stiction levels
+30 %: F_S = 8.1 V) was met by no gain set with K_p <= 200 (150 candidates); K_p = 300,
K_d = 18.8 holds 0.006 rad with both levels +30 %.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import casadi as ca

from .base import DesignContext, Inputs, Law, Outputs, Parameter

__all__ = ["PdStrainLaw"]


class PdStrainLaw(Law):
    """Collocated PD + strain-rate feedback + Coulomb feed-forward (module docstring)."""

    name = "pd_strain"
    description = ("collocated PD on the hub with root-moment-rate feedback and Coulomb "
                   "feed-forward")
    time = "continuous"
    parameters = (
        Parameter("K_p", "V/rad", "proportional gain on the hub error", 20.0, tune=(2.0, 2000.0)),
        Parameter("K_d", "V.s/rad", "derivative gain on the hub error rate", 3.0,
                  tune=(0.3, 100.0)),
        Parameter("K_s", "s", "gain on the root-moment rate M_0_dot (active damping)", 0.05,
                  "nonnegative", tune=(0.0, 0.5)),
        Parameter("F_ff", "V", "Coulomb feed-forward level (0: none)", 5.47, "nonnegative"),
        Parameter("gamma_ff", "rad/s", "smoothing width of the feed-forward's sign", 0.01),
        Parameter("EI_gauge", "V.m", "moment calibration of the strain gauge (the arm's EI)",
                  designed=True, basis="plant"),
    )

    def equations(self, x: ca.SX, y: Inputs, p: Mapping[str, Any]) -> Outputs:
        e = y.theta - y.theta_d
        e_dot = y.theta_dot - y.theta_d_dot
        moment_dot = p["EI_gauge"] * y.w0pp_dot
        u = (-p["K_p"] * e - p["K_d"] * e_dot + p["K_s"] * moment_dot
             + p["F_ff"] * ca.tanh(y.theta_d_dot / p["gamma_ff"]))
        return Outputs(u=u, next=ca.SX(0, 1))

    def design(self, context: DesignContext, config: Mapping[str, Any]) -> dict[str, float]:
        """The gauge's moment calibration: the plant's EI (``basis="plant"``: calibrated on the
        arm the gauge is mounted on, so a drawn plant's own EI)."""
        return {"EI_gauge": context.params.plant.EI}
