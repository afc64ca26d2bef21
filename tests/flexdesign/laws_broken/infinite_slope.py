"""Broken: a term |s|^(1/2) sgn(s), whose slope at s = 0 (the dwell) is infinite."""

import casadi as ca

from flexdesign.controllers import Law, Outputs, Parameter

EXPECTED = ("check", 1, r"dwell \(t = 2\.5 s\): the law's Jacobian is not finite there "
                        r"\(d u/d theta = nan\)")


class InfiniteSlope(Law):
    name = "infinite_slope"
    parameters = (Parameter("K", "V.s/rad", "gain on the sliding variable", 3.0),
                  Parameter("lam", "1/s", "slope of the sliding surface", 10.0))

    def equations(self, x, y, p):
        s = (y.theta_dot - y.theta_d_dot) + p["lam"] * (y.theta - y.theta_d)
        return Outputs(u=-p["K"] * (s + ca.sqrt(ca.fabs(s)) * ca.sign(s)), next=[])
