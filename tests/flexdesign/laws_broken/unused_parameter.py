"""A law with a parameter its equations do not use: warned about at load, kept as a parameter of
the FMUs, not searched by tune."""

from flexdesign.controllers import Law, Outputs, Parameter

EXPECTED = ("check", 0, r"PASSED")


class UnusedParameter(Law):
    name = "unused_parameter"
    parameters = (Parameter("K_p", "V/rad", "gain on the hub error", 20.0, tune=(2.0, 200.0)),
                  Parameter("K_d", "V.s/rad", "gain on the hub velocity error", 3.0,
                            tune=(0.3, 30.0)),
                  Parameter("K_i", "V/(rad.s)", "an integral gain never wired in", 1.0,
                            tune=(0.1, 10.0)))

    def equations(self, x, y, p):
        u = -p["K_p"] * (y.theta - y.theta_d) - p["K_d"] * (y.theta_dot - y.theta_d_dot)
        return Outputs(u=u, next=[])
