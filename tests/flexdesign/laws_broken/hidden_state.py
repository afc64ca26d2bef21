"""Broken: hidden Python state, a counter that halves the gain after the first trace."""

from flexdesign.controllers import Law, Outputs, Parameter

EXPECTED = ("check", 2, r"hidden_state\.py: law 'hidden_state': its equations traced twice with "
                        r"fresh symbols give two different expressions")


class HiddenState(Law):
    name = "hidden_state"
    parameters = (Parameter("K_p", "V/rad", "gain on the hub error", 20.0),)
    traces = 0

    def equations(self, x, y, p):
        self.traces += 1
        gain = p["K_p"] if self.traces == 1 else p["K_p"] / 2
        return Outputs(u=-gain * (y.theta - y.theta_d) - 3.0 * y.theta_dot, next=[])
