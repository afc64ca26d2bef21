"""Broken: the law says its state at the operating points is NaN."""

from flexdesign.controllers import Law, Outputs, Parameter, State

EXPECTED = ("check", 1, r"dwell \(t = 2\.5 s\): the law's state x_int is nan")


class NanState(Law):
    name = "nan_state"
    parameters = (Parameter("K_p", "V/rad", "gain on the hub error", 20.0),
                  Parameter("K_d", "V.s/rad", "gain on the hub velocity error", 3.0))
    states = (State("x_int", "rad.s", "integral of the hub error"),)

    def equations(self, x, y, p):
        e = y.theta - y.theta_d
        return Outputs(u=-p["K_p"] * e - p["K_d"] * (y.theta_dot - y.theta_d_dot), next=[e])

    def operating_state(self, context, config):
        return {"x_int": float("nan")}
