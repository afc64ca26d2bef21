"""Broken: the law keeps the expression of its first trace and uses it in every later one."""

from flexdesign.controllers import Law, Outputs, Parameter

EXPECTED = ("check", 2, r"reused_symbols\.py: law 'reused_symbols': its equations use CasADi "
                        r"symbols \['theta', 'theta_d'\] that are not those of this trace "
                        r"\(symbols kept from an earlier trace")


class ReusedSymbols(Law):
    name = "reused_symbols"
    parameters = (Parameter("K_p", "V/rad", "gain on the hub error", 20.0),)
    error = None

    def equations(self, x, y, p):
        if ReusedSymbols.error is None:
            ReusedSymbols.error = y.theta - y.theta_d
        return Outputs(u=-p["K_p"] * ReusedSymbols.error - 3.0 * y.theta_dot, next=[])
