r"""The tanh smoothing of Remark 7: inequality (37), bounds (38)-(40), smoothed regressor (42).

(37) :math:`0 \le |s| - s\tanh(s/\gamma) \le 0.2785\gamma`. With :math:`s = \gamma x` the middle
term is :math:`\gamma\,g(|x|)`, :math:`g(x) = x(1 - \tanh x)`. The stationarity condition
:math:`g'(x) = 0` is equivalent (times :math:`\cosh^2 x > 0`) to
:math:`h(x) = \tfrac12(1 + e^{-2x}) - x = 0`; :math:`h` is strictly decreasing with
:math:`h(0) > 0 > h(1)`, so there is exactly one critical point, it is the global maximum on
:math:`x \ge 0` (:math:`g(0) = 0`, :math:`g \to 0` at infinity), and the maximum value is
:math:`2x^* - 1 = W_0(1/e) = 0.278464\ldots` (Lambert W) — so 0.2785 is a valid, rounded-up
constant.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import mpmath
import sympy as sp

from flexdesign.derivation.calculus import is_zero
from flexdesign.derivation.controller import (
    S,
    S_smooth,
    controller_signals,
    derive_lyapunov_rate,
    p_f,
)
from flexdesign.derivation.errors import DerivationError
from flexdesign.derivation.result import FAILS, CheckResult, verdict

__all__ = [
    "SmoothingBound",
    "smoothing_bound",
    "check_smoothing_constant_37",
    "check_smoothed_bound_38",
    "check_smoothed_bound_39",
    "check_residual_set_40",
    "check_smoothed_regressor_42",
    "PRINTED_CONSTANT",
]

PRINTED_CONSTANT = sp.Rational(2785, 10000)
_x = sp.Symbol("x", nonnegative=True)


@dataclass(frozen=True)
class SmoothingBound:
    r"""Derivation of the constant in (37).

    Attributes
    ----------
    g : sympy.Expr
        :math:`g(x) = x(1 - \tanh x)`, :math:`x = |s|/\gamma`.
    g_prime : sympy.Expr
        :math:`g'(x)`.
    h : sympy.Expr
        :math:`g'(x)\cosh^2 x` rewritten as :math:`\tfrac12(1 + e^{-2x}) - x`.
    h_prime : sympy.Expr
        :math:`h'(x) = -1 - e^{-2x} < 0`.
    bracket : tuple of float
        Interval with a sign change of :math:`h`.
    x_star_numeric : float
        Root of :math:`h` from the bracket (mpmath, 30 digits).
    x_star : sympy.Expr
        Closed form of the root from ``sympy.solve``.
    maximum : sympy.Expr
        :math:`g(x^*)` in closed form.
    maximum_numeric : float
    second_derivative : float
        :math:`g''(x^*) < 0`.
    limit_at_infinity : sympy.Expr
        :math:`\lim_{x\to\infty} g(x) = 0`.
    """

    g: sp.Expr
    g_prime: sp.Expr
    h: sp.Expr
    h_prime: sp.Expr
    bracket: tuple[float, float]
    x_star_numeric: float
    x_star: sp.Expr
    maximum: sp.Expr
    maximum_numeric: float
    second_derivative: float
    limit_at_infinity: sp.Expr


@lru_cache(maxsize=1)  # a constant table, derived once (theory: no flexdesign.cache)
def smoothing_bound() -> SmoothingBound:
    """Derive the sharp constant of (37).

    Returns
    -------
    SmoothingBound

    Raises
    ------
    DerivationError
        If the stationarity condition does not reduce as expected or has no sign change.
    """
    x = _x
    g = x * (1 - sp.tanh(x))
    g_prime = sp.diff(g, x)
    h_expected = (1 + sp.exp(-2 * x)) / 2 - x
    h = sp.simplify((g_prime * sp.cosh(x) ** 2).rewrite(sp.exp))
    if not is_zero(sp.simplify(h - h_expected)):
        raise DerivationError("g'(x) cosh^2(x) did not reduce to (1 + exp(-2x))/2 - x")
    h = h_expected
    h_prime = sp.diff(h, x)
    a, b = 0.0, 1.0
    ha, hb = float(h.subs(x, a)), float(h.subs(x, b))
    if not ha > 0 > hb:
        raise DerivationError("no sign change of h on [0, 1]")
    h_f = sp.lambdify(x, h, modules="mpmath")
    with mpmath.workdps(30):
        root = mpmath.findroot(h_f, (a, b), solver="anderson")
        x_star_numeric = float(root)
    sols = sp.solve(sp.Eq(h, 0), x)
    if len(sols) != 1:
        raise DerivationError("stationarity condition does not have exactly one solution")
    x_star = sols[0]
    # at the root exp(-2x) = 2x - 1, so 1 - tanh x = 2 exp(-2x)/(1 + exp(-2x)) = (2x - 1)/x
    one_minus_tanh = (2 * sp.exp(-2 * x) / (1 + sp.exp(-2 * x))).subs(sp.exp(-2 * x), 2 * x - 1)
    if not is_zero(sp.simplify((1 - sp.tanh(x)).rewrite(sp.exp) - 2 * sp.exp(-2 * x) / (1 + sp.exp(-2 * x)))):
        raise DerivationError("1 - tanh identity failed")
    maximum = sp.simplify((x * one_minus_tanh).subs(x, x_star))
    g2 = float(sp.diff(g, x, 2).subs(x, x_star_numeric))
    lim = sp.limit(g, x, sp.oo)
    return SmoothingBound(
        g=g,
        g_prime=g_prime,
        h=h,
        h_prime=h_prime,
        bracket=(a, b),
        x_star_numeric=x_star_numeric,
        x_star=x_star,
        maximum=maximum,
        maximum_numeric=float(sp.N(maximum, 20)),
        second_derivative=g2,
        limit_at_infinity=lim,
    )


def check_smoothing_constant_37() -> CheckResult:
    """Check (37) and its constant 0.2785 by deriving the sharp constant."""
    sb = smoothing_bound()
    x = _x
    s_, gam = sp.Symbol("s", real=True), sp.Symbol("gamma", positive=True)
    middle = sp.Abs(s_) - s_ * sp.tanh(s_ / gam)
    # reduce to x >= 0: s = gamma*x and s = -gamma*x give the same value gamma*g(x)
    reduces = is_zero(middle.subs(s_, gam * x) - gam * sb.g) and is_zero(
        middle.subs(s_, -gam * x) - gam * sb.g
    )
    # g >= 0 on x >= 0: 1 - tanh x = 2/(e^{2x} + 1) (identity) and the right side is positive
    tanh_identity = is_zero(sp.simplify((1 - sp.tanh(x)).rewrite(sp.exp) - 2 / (sp.exp(2 * x) + 1)))
    lower = tanh_identity and bool((2 / (sp.exp(2 * x) + 1)).is_positive)
    decreasing = bool(sp.simplify(sb.h_prime).is_negative)
    unique_max = decreasing and sb.second_derivative < 0 and sb.limit_at_infinity == 0
    numeric_match = abs(float(sb.g.subs(x, sb.x_star_numeric)) - sb.maximum_numeric) < 1e-12
    agree = abs(sb.x_star_numeric - float(sp.N(sb.x_star))) < 1e-12
    within = bool(sb.maximum < PRINTED_CONSTANT)
    ok = reduces and lower and unique_max and numeric_match and agree and within
    return CheckResult(
        id="smoothing_constant_37",
        equations=(37,),
        status=verdict(ok, False),
        statement=r"0 \le |s| - s\tanh(s/\gamma_1) \le 0.2785\,\gamma_1",
        result=(
            r"|s| - s\tanh(s/\gamma) = \gamma\,g(|s|/\gamma),\ g(x) = "
            + sp.latex(sb.g)
            + r";\ g'(x)\cosh^2 x = "
            + sp.latex(sb.h)
            + r",\ h'(x) = "
            + sp.latex(sb.h_prime)
            + r" < 0;\ x^* = "
            + sp.latex(sb.x_star)
            + rf" = {sb.x_star_numeric:.9f};\ \max g = "
            + sp.latex(sb.maximum)
            + rf" = {sb.maximum_numeric:.12f}"
        ),
        correction=None if ok else r"\text{see result}",
        note=(
            f"Reduction s = +-gamma x: {reduces}; g >= 0 since 1 - tanh x = 2/(e^(2x)+1) > 0: "
            f"{lower}; h strictly decreasing with h(0) > 0 > h(1), root bracketed on "
            f"{sb.bracket} and refined to x* = {sb.x_star_numeric:.12f} (agrees with the Lambert-W "
            f"closed form: {agree}); g''(x*) = {sb.second_derivative:.6f} < 0, g(0) = 0, "
            f"g -> {sb.limit_at_infinity} at infinity, so x* is the global maximum. The sharp "
            f"constant W(1/e) = {sb.maximum_numeric:.10f} is below 0.2785: {within} "
            "(0.2785 is the value rounded up)."
        ),
    )


def check_smoothed_bound_38() -> CheckResult:
    r"""(38): (34) with :math:`u_r = K_r\tanh(s/\gamma_1)` uses :math:`-s\varepsilon \le |s||\varepsilon|`."""
    s_, e_ = sp.symbols("s varepsilon", real=True)
    a, b = sp.symbols("a b", positive=True)
    gap = sp.Abs(s_) * sp.Abs(e_) - (-s_ * e_)  # (38) minus (34) after substituting u_r
    ok = all(sp.simplify(gap.subs({s_: si, e_: ei})).is_nonnegative for si in (a, -a, 0) for ei in (b, -b, 0))
    return CheckResult(
        id="smoothed_bound_38",
        equations=(34, 37, 38),
        status=verdict(ok, False),
        statement=r"\dot V \le \dots + |s||\varepsilon| - K_r s\tanh(s/\gamma_1)",
        result=r"-s(\varepsilon + K_r\tanh(s/\gamma_1)) \le |s||\varepsilon| - K_r s\tanh(s/\gamma_1)",
        correction=None if ok else r"\text{see result}",
        note=f"|s||eps| + s eps >= 0 in all nine sign cases: {ok}.",
    )


def _lambert_simplify(expr: sp.Expr) -> sp.Expr:
    r"""Simplify with the defining identity :math:`e^{W(u)} = u/W(u)` of the Lambert W function."""
    expr = sp.expand_power_exp(sp.expand(expr))

    def rule(e: sp.Expr) -> sp.Expr:
        arg = e.args[0]
        if isinstance(arg, sp.LambertW):
            return arg.args[0] / arg
        return e

    return sp.simplify(expr.replace(lambda e: isinstance(e, sp.exp), rule))


@lru_cache(maxsize=1)  # a constant table, derived once (theory: no flexdesign.cache)
def _bound_39() -> tuple[sp.Expr, sp.Expr, sp.Expr]:
    """sup over s of |s||eps| - K_r s tanh(s/gamma1) at K_r = |eps| (worst case), and a
    counterexample value to the printed (39)."""
    sb = smoothing_bound()
    K, g1 = sp.symbols("K_r gamma_1", positive=True)
    s_ = sp.Symbol("s", real=True)
    term = sp.Abs(s_) * K - K * s_ * sp.tanh(s_ / g1)  # |eps| = K_r
    # K_r(|s| - s tanh(s/gamma1)) = K_r gamma1 g(|s|/gamma1) <= K_r gamma1 max g, attained at
    # |s| = gamma1 x*; evaluate the term there to get the supremum
    at_max = term.subs(s_, g1 * sb.x_star).replace(sp.tanh, lambda a: 1 - 2 / (sp.exp(2 * a) + 1))
    sup = _lambert_simplify(at_max)
    # evaluate the term at s = gamma1 x* with K_r = |eps| = 1, gamma1 = 2
    value = term.subs({K: 1, g1: 2}).subs(s_, 2 * sb.x_star)
    printed = PRINTED_CONSTANT * 1 * 1  # 0.2785 eps K_r at eps = K_r = 1
    return sup, sp.N(value, 15), printed


def check_smoothed_bound_39() -> CheckResult:
    r"""(39): the residual term must be :math:`0.2785\gamma_1 K_r`, not :math:`0.2785\varepsilon K_r`."""
    sb = smoothing_bound()
    sup, value, printed = _bound_39()
    K, g1 = sp.symbols("K_r gamma_1", positive=True)
    # derived: |s||eps| - K s tanh <= K(|s| - s tanh) <= K gamma1 max g  (for K >= |eps|)
    derived_ok = is_zero(sup - K * g1 * sb.maximum) and bool(sb.maximum < PRINTED_CONSTANT)
    printed_violated = bool(value > printed)
    status = verdict(not printed_violated, derived_ok)
    return CheckResult(
        id="smoothed_bound_39",
        equations=(37, 38, 39),
        status=status,
        statement=r"\dot V \le -k_r|X|(s^2 - \tfrac{1}{k_r}) - \tfrac{1}{k_m}(\dot e+\Lambda e)^2 - "
        r"k_D\hat s^2 + 0.2785\,\varepsilon K_r",
        result=(
            r"|s||\varepsilon| - K_r s\tanh(s/\gamma_1) \le K_r(|s| - s\tanh(s/\gamma_1)) \le "
            + sp.latex(sp.Symbol("K_r") * sp.Symbol("gamma_1") * sb.maximum)
            + r";\ \text{at } |\varepsilon| = K_r = 1,\ \gamma_1 = 2,\ s = 2x^*:\ "
            + sp.latex(value)
            + r" > 0.2785\,\varepsilon K_r = "
            + sp.latex(sp.Float(printed, 4))
        ),
        correction=(
            r"\dot V \le -k_r|X|(s^2 - \tfrac{1}{k_r}) - \tfrac{1}{k_m}(\dot e+\Lambda e)^2 - "
            r"k_D\hat s^2 + 0.2785\,\gamma_1 K_r"
        )
        if printed_violated
        else None,
        note=(
            "Using K_r >= |eps| and (37) the residual is K_r gamma_1 W(1/e) <= 0.2785 gamma_1 K_r "
            f"(derived: {derived_ok}); the printed 0.2785 eps K_r is violated at the stated point "
            f"({float(value):.5f} > {float(printed):.4f}): {printed_violated}. The same eps -> "
            "gamma_1 substitution applies to the set D of (40)."
        ),
    )


def check_residual_set_40() -> CheckResult:
    """(40): is the set D outside which dV/dt <= 0 compact (bounded)?"""
    X0 = sp.Symbol("X_0", positive=True)
    k_r, k_m, k_D, K, g1 = sp.symbols("k_r k_m k_D K_r gamma_1", positive=True)
    s_, z_, sh_ = sp.symbols("s z s_hat", real=True)
    rhs = k_r * X0 * (s_**2 - 1 / k_r) + z_**2 / k_m + k_D * sh_**2
    at = rhs.subs({s_: 0, z_: 0, sh_: 0})
    lim = sp.limit(at, X0, sp.oo)
    # D = {0.2785 gamma1 K_r >= rhs}: every |X| = X0 with s = z = s_hat = 0 belongs to D
    member = sp.simplify(PRINTED_CONSTANT * g1 * K - at)
    unbounded = lim == -sp.oo and bool(member.is_positive)
    return CheckResult(
        id="residual_set_40",
        equations=(39, 40),
        status=FAILS if unbounded else verdict(True, False),
        statement=(
            r"D = \{\mathbf r \mid 0.2785\,\epsilon K_r \ge k_r|X|(s^2 - \tfrac{1}{k_r}) + "
            r"\tfrac{1}{k_m}(\dot e + \Lambda e)^2 + k_D s^2\} \text{ is compact}"
        ),
        result=(
            r"\text{at } s = \hat s = \dot e + \Lambda e = 0:\ \text{RHS} = "
            + sp.latex(at)
            + r" \to "
            + sp.latex(lim)
            + r" \ (|X| \to \infty),\ \text{so } 0.2785\gamma_1 K_r - \text{RHS} = "
            + sp.latex(member)
            + r" > 0 \ \forall X_0"
        ),
        correction=(
            r"D = \{0.2785\,\gamma_1 K_r \ge k_r|X|(s^2 - \tfrac{1}{k_r}) + \tfrac{1}{k_m}"
            r"(\dot e + \Lambda e)^2 + k_D\hat s^2\} \text{ is unbounded (in } |X|, e_I, "
            r"\tilde{\mathbf p})\text{; it is not a compact residual set}"
        )
        if unbounded
        else None,
        note=(
            "Inside |s| < 1/sqrt(k_r) the k_r-term is negative, so arbitrarily large |X| (and any "
            "e_I, p_tilde, which do not appear) lie in D: D is not bounded, and 'V_dot <= 0 "
            "outside D' does not give convergence to a small neighbourhood. Also eps should read "
            "gamma_1 and k_D s^2 should read k_D s_hat^2 (cf. (39))."
        ),
    )


def check_smoothed_regressor_42() -> CheckResult:
    r"""(41)-(42): the smoothed regressor leaves :math:`-s(\mathbf S - \mathbf S_1)^T\mathbf p_f`."""
    exact = derive_lyapunov_rate(smoothed_regressor=False).exact
    smoothed = derive_lyapunov_rate(smoothed_regressor=True)
    c = controller_signals()
    extra = sp.expand(smoothed.exact - exact)
    expected = -c.s * sum(((a - b) * p for a, b, p in zip(S, S_smooth, p_f, strict=True)), sp.Integer(0))
    term_ok = is_zero(extra - expected) and smoothed.sigma_solution == -1
    # bound of |sgn(v) - tanh(v/gamma2)|: for v > 0 it is 1 - tanh(y) = 2/(exp(2y) + 1), y = v/gamma2
    y = sp.Symbol("y", positive=True)
    diff = 1 - sp.tanh(y)
    form_ok = is_zero(sp.simplify(diff.rewrite(sp.exp) - 2 / (sp.exp(2 * y) + 1)))
    le_one = bool(sp.simplify(1 - 2 / (sp.exp(2 * y) + 1)).is_positive)
    decays = bool(sp.simplify(2 * sp.exp(-2 * y) - 2 / (sp.exp(2 * y) + 1)).is_positive)
    at_zero = sp.sign(0) - sp.tanh(0)
    bound_ok = form_ok and le_one and decays and at_zero == 0
    ok = term_ok and bound_ok
    F_C, F_SC = sp.symbols("F_C F_SC", positive=True)
    return CheckResult(
        id="smoothed_regressor_42",
        equations=(39, 41, 42),
        status=verdict(False, ok),
        statement=r"\hat F_m = \mathbf S_1^T\hat{\mathbf p} \text{ with (42); (39) unchanged}",
        result=(
            r"\dot V_{\mathbf S_1} - \dot V_{\mathbf S} = "
            + sp.latex(sp.Symbol(r"-s(\mathbf{S} - \mathbf{S}_1)^T \mathbf{p}_f"))
            + r",\ |\mathrm{sgn}\,v - \tanh(v/\gamma_2)| = \frac{2}{e^{2|v|/\gamma_2} + 1} \le "
            r"\min(1, 2e^{-2|v|/\gamma_2})"
        ),
        correction=(
            r"\text{treat } \varepsilon' = \varepsilon + (\mathbf S - \mathbf S_1)^T\mathbf p_f "
            r"\text{ and require } K_r \ge |\varepsilon| + "
            + sp.latex(F_C + F_SC)
            + r" \text{ (or the sharper } |\varepsilon| + (F_C + F_{SC})\frac{2}{e^{2|\dot\theta|"
            r"/\gamma_2}+1})"
        ),
        note=(
            f"Recomputed dV/dt with S_1 in the feed-forward and the adaptation (sign again "
            f"{smoothed.sigma_solution}); the only extra term is -s (S - S_1)^T p_f: {term_ok}. "
            f"It is bounded by |s|(F_C + F_SC), nonzero only near theta_dot = 0 (|sgn - tanh| = "
            f"2/(e^(2|v|/gamma_2)+1) <= 1, decays like 2 e^(-2|v|/gamma_2)): {bound_ok}. Being "
            "proportional to |s|, not to gamma_1, it is not covered by the 0.2785 term of (39), "
            "which ignores it."
        ),
    )
