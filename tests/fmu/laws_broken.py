"""Laws that break on purpose, for the FMU tests (loaded by ``[controller] law =
"<this file>:<Class>"``)."""

from __future__ import annotations

import casadi as ca

from flexdesign.controllers import Law, Outputs, Parameter


class FlipsAt(Law):
    """A PD on the hub angle whose gains change sign at ``t_flip``: a sane loop until then, a
    diverging one after (the hub runs away and the voltage grows without bound)."""

    name = "flips_at"
    description = "PD on the hub angle, gains negated from t_flip on"
    time = "discrete"
    parameters = (
        Parameter("K_p", "V/rad", "proportional gain", 20.0),
        Parameter("K_d", "V.s/rad", "derivative gain", 3.0),
        Parameter("t_flip", "s", "when the gains change sign", 0.5, "nonnegative"),
    )
    states = ()

    def equations(self, x, y, p):
        sign = ca.if_else(y.t < p["t_flip"], 1.0, -1.0)
        u = -sign * (p["K_p"] * (y.theta - y.theta_d) + p["K_d"] * (y.theta_dot - y.theta_d_dot))
        return Outputs(u=u, next=ca.DM.zeros(0, 1))
