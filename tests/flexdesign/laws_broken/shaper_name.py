"""Broken: a parameter named like an impulse time of the trajectory's shaper (with shaper = "zv"
the loop would have two parameters of that name)."""

from flexdesign.controllers import Law, Outputs, Parameter

EXPECTED = ("check", 2, r"shaper_name\.py: law 'shaper_name': parameter name 'shaper_t_1' clashes "
                        r"with a trajectory or shaper parameter")
#: The config's other sections (the shaper that has the name).
CONFIG = "[trajectory]\nshaper = \"zv\"\nshaper_frequency_hz = 2.4\nshaper_damping = 0.1\n"


class ShaperName(Law):
    name = "shaper_name"
    parameters = (Parameter("shaper_t_1", "s", "a time constant of the law", 0.1),)

    def equations(self, x, y, p):
        return Outputs(u=-20.0 * (y.theta - y.theta_d) - 3.0 * y.theta_dot * p["shaper_t_1"] * 10,
                       next=[])
