"""Broken: a constant 2 V bias, within every bound, but the dwell is then no equilibrium."""

from flexdesign.controllers import Law, Outputs, Parameter

EXPECTED = ("check", 1, r"dwell \(t = 2\.5 s\): not an equilibrium of the loop: the law's voltage "
                        r"is 2 V where 0 V holds the hub at rest")


class Bias(Law):
    name = "bias"
    parameters = (Parameter("K_p", "V/rad", "gain on the hub error", 20.0),
                  Parameter("K_d", "V.s/rad", "gain on the hub velocity error", 3.0))

    def equations(self, x, y, p):
        u = -p["K_p"] * (y.theta - y.theta_d) - p["K_d"] * (y.theta_dot - y.theta_d_dot)
        return Outputs(u=u + 2.0, next=[])
