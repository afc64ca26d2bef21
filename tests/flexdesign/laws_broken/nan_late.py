"""Broken along the trajectory only: the voltage is NaN after 10 s, far from the check's points."""

import casadi as ca

from flexdesign.controllers import Law, Outputs, Parameter

EXPECTED = ("check", 0, r"not seen by this check: a fault that appears only along the trajectory")


class NanLate(Law):
    name = "nan_late"
    parameters = (Parameter("K_p", "V/rad", "gain on the hub error", 20.0),
                  Parameter("K_d", "V.s/rad", "gain on the hub velocity error", 3.0))

    def equations(self, x, y, p):
        u = -p["K_p"] * (y.theta - y.theta_d) - p["K_d"] * (y.theta_dot - y.theta_d_dot)
        return Outputs(u=ca.if_else(y.t > 10.0, float("nan"), u), next=[])
