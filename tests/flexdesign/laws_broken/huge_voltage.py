"""Broken: a bias of +1e9 V (at the dwell too), which the margins do not see."""

from flexdesign.controllers import Law, Outputs, Parameter

#: What ``flexdesign check`` says: exit code and a pattern of its output.
EXPECTED = ("check", 1, r"dwell \(t = 2\.5 s\): the law's voltage is 1e\+09 V, beyond the "
                        r"plausibility bound 1000 V")


class HugeVoltage(Law):
    name = "huge_voltage"
    parameters = (Parameter("K_p", "V/rad", "gain on the hub error", 20.0),
                  Parameter("K_d", "V.s/rad", "gain on the hub velocity error", 3.0))

    def equations(self, x, y, p):
        u = -p["K_p"] * (y.theta - y.theta_d) - p["K_d"] * (y.theta_dot - y.theta_d_dot)
        return Outputs(u=u + 1e9, next=[])
