"""Broken: a state that integrates a constant, so it moves at the dwell (no equilibrium)."""

from flexdesign.controllers import Law, Outputs, Parameter, State

EXPECTED = ("check", 1, r"dwell \(t = 2\.5 s\): not an equilibrium of the loop: the law's state "
                        r"x_clock = 0 moves at 1 per s")


class DriftingState(Law):
    name = "drifting_state"
    parameters = (Parameter("K_p", "V/rad", "gain on the hub error", 20.0),
                  Parameter("K_d", "V.s/rad", "gain on the hub velocity error", 3.0))
    states = (State("x_clock", "s", "a clock"),)

    def equations(self, x, y, p):
        u = -p["K_p"] * (y.theta - y.theta_d) - p["K_d"] * (y.theta_dot - y.theta_d_dot)
        return Outputs(u=u + 0.0 * x[0], next=[1.0])
