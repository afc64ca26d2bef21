r"""Sliding surface, closed loop and Lyapunov derivative of the adaptive controller (14)-(36).

Signals are functions of time: :math:`\theta, \theta_d, e_I, \hat s, E_L`, the root curvature
:math:`W = w''_0` and the parameter errors :math:`\tilde{\mathbf p} = \hat{\mathbf p} -
\mathbf p`. The derivation substitutes

* (13) :math:`\dot E_L = -EI W\dot\theta` (proved in :mod:`flexdesign.derivation.beam` with the corrected
  tip conditions),
* (2) for :math:`\ddot\theta` with :math:`F = \mathbf S^T\mathbf p_f + \varepsilon` (6)-(7),
* the control law (22), the filter (24) :math:`T\dot{\hat s} = s - \hat s`,
* a general adaptation law :math:`\dot{\hat{\mathbf p}} = \sigma\,\Gamma\mathbf y s` with a sign
  symbol :math:`\sigma`,

and computes :math:`\dot V` of (26) exactly. The sign :math:`\sigma` that removes the
parameter-error terms is *solved for*, the identity (29) and the bounds (34), (36) are checked,
and the region where the bound on :math:`\dot V` is positive is computed.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import sympy as sp

from flexdesign.derivation.calculus import is_zero, time_signals_as_symbols
from flexdesign.derivation.errors import DerivationError
from flexdesign.derivation.result import FAILS, CheckResult, verdict

__all__ = [
    "t",
    "theta",
    "theta_d",
    "e_I",
    "W",
    "s_hat",
    "E_L",
    "J_h",
    "EI",
    "k",
    "k_m",
    "Lam",
    "k_r",
    "k_D",
    "T_f",
    "K_r",
    "eps",
    "sigma",
    "u_r",
    "ControllerSignals",
    "LyapunovRate",
    "controller_signals",
    "derive_lyapunov_rate",
    "check_reference_acceleration",
    "check_sliding_dynamics",
    "check_lyapunov_derivative_27",
    "check_closed_loop_28",
    "check_identity_29",
    "check_adaptation_law_23",
    "check_adaptation_laws_31_33",
    "check_bound_34",
    "check_bound_36",
    "check_asymptotic_conclusion",
    "check_assertion_1",
    "check_integral_limit",
]

t = sp.Symbol("t", real=True)
theta = sp.Function("theta", real=True)(t)
theta_d = sp.Function("theta_d", real=True)(t)
e_I = sp.Function("e_I", real=True)(t)
W = sp.Function("W", real=True)(t)  # w''(0, t)
s_hat = sp.Function(r"\hat{s}", real=True)(t)
E_L = sp.Function("E_L", real=True)(t)
J_h, EI = sp.symbols("J_h EI", positive=True)
k, k_m, k_r, k_D, T_f, K_r = sp.symbols("k k_m k_r k_D T K_r", positive=True)
Lam = sp.Symbol("Lambda", nonnegative=True)
eps = sp.Function("varepsilon", real=True)(t)
u_r = sp.Function("u_r", real=True)(t)
sigma = sp.Symbol("sigma", real=True)
tau = sp.Symbol("tau", real=True)

_N_FRICTION = 3  # (9)-(10): Coulomb, Stribeck, viscous
p_f = sp.symbols(f"p_f1:{_N_FRICTION + 1}", real=True)
S = tuple(sp.Function(f"S_{i}", real=True)(t) for i in range(1, _N_FRICTION + 1))
S_smooth = tuple(sp.Function(f"S_{{1,{i}}}", real=True)(t) for i in range(1, _N_FRICTION + 1))
Gamma = sp.symbols(f"Gamma_1:{_N_FRICTION + 3}", positive=True)
p_tilde = tuple(sp.Function(rf"\tilde{{p}}_{i}", real=True)(t) for i in range(1, _N_FRICTION + 3))

_D = sp.Derivative


def _dt(expr: sp.Expr) -> sp.Expr:
    """Time derivative with the definition (16) of the integral error, :math:`\\dot e_I = e`."""
    return sp.diff(expr, t).subs(_D(e_I, t), theta - theta_d)


@dataclass(frozen=True)
class ControllerSignals:
    r"""Signals (14)-(21) built from the state functions.

    Attributes
    ----------
    e, e_dot : sympy.Expr
        Tracking error (14) and its derivative.
    z : sympy.Expr
        :math:`\dot e + \Lambda e`.
    s : sympy.Expr
        Sliding surface (15).
    theta_r_dot : sympy.Expr
        Reference velocity (17).
    theta_r_ddot : sympy.Expr
        Reference acceleration as printed in (18).
    X : sympy.Expr
        :math:`EI W(\dot\theta_d - \Lambda e)`, the factor in the :math:`k_r` term of (22).
    y : sympy.Matrix
        Regressor (21) :math:`[\ddot\theta_r, -W, \mathbf S^T]^T`.
    p : sympy.Matrix
        Parameters (20) :math:`[J_h, EI, \mathbf p_f^T]^T`.
    friction : sympy.Expr
        :math:`F = \mathbf S^T\mathbf p_f + \varepsilon`, (6)-(7).
    """

    e: sp.Expr
    e_dot: sp.Expr
    z: sp.Expr
    s: sp.Expr
    theta_r_dot: sp.Expr
    theta_r_ddot: sp.Expr
    X: sp.Expr
    y: sp.Matrix
    p: sp.Matrix
    friction: sp.Expr


@lru_cache(maxsize=1)  # a constant table, derived once (theory: no flexdesign.cache)
def controller_signals() -> ControllerSignals:
    """Build the signals of (14)-(21).

    Returns
    -------
    ControllerSignals
    """
    e = theta - theta_d
    e_dot = sp.diff(e, t)
    z = e_dot + Lam * e
    s = z + k * (e + Lam * e_I) - k_m * EI * W
    theta_r_dot = sp.diff(theta, t) - s
    theta_r_ddot = (sp.diff(theta_d, t, 2) - Lam * e_dot) - k * z + k_m * EI * sp.diff(W, t)
    X = EI * W * (sp.diff(theta_d, t) - Lam * e)
    y = sp.Matrix([theta_r_ddot, -W, *S])
    p = sp.Matrix([J_h, EI, *p_f])
    friction = sum((a * b for a, b in zip(S, p_f, strict=True)), sp.Integer(0)) + eps
    return ControllerSignals(e, e_dot, z, s, theta_r_dot, theta_r_ddot, X, y, p, friction)


def _theta_ddot_closed_loop(torque: sp.Expr, friction: sp.Expr) -> sp.Expr:
    """Solve the hub equation (2) :math:`J_h\\ddot\\theta - EI W + F = \\tau` for the acceleration."""
    acc = sp.Symbol("theta_ddot")
    residual = J_h * acc - EI * W + friction - torque  # linear in acc
    coeff = sp.diff(residual, acc)
    if coeff.has(acc) or coeff == 0:
        raise DerivationError("hub equation is not linear in the acceleration")
    return sp.expand(-residual.subs(acc, 0) / coeff)


def control_law(y_ff: sp.Matrix) -> sp.Expr:
    r"""Control law (22) with feed-forward regressor ``y_ff`` and :math:`\hat{\mathbf p} =
    \mathbf p + \tilde{\mathbf p}`."""
    c = controller_signals()
    p_hat = c.p + sp.Matrix(p_tilde)
    return (y_ff.T * p_hat)[0] - k_r * sp.Abs(c.X) * c.s - c.z / k_m - k_D * s_hat - u_r


def lyapunov_function() -> sp.Expr:
    """Candidate (26) with :math:`\\Gamma = \\mathrm{diag}(\\Gamma_i)` (25)."""
    c = controller_signals()
    quad = sum((pt**2 / g for pt, g in zip(p_tilde, Gamma, strict=True)), sp.Integer(0))
    return E_L + J_h * c.s**2 / 2 + k / k_m * (c.e + Lam * e_I) ** 2 / 2 + k_D * T_f * s_hat**2 / 2 + quad / 2


@dataclass(frozen=True)
class LyapunovRate:
    r""":math:`\dot V` along the closed loop.

    Attributes
    ----------
    raw : sympy.Expr
        :math:`\dot V` with only (13), (16), (24) substituted (the form of (27)).
    closed_loop : sympy.Expr
        After (2) with (22): the form of (28), parameter-error rates still symbolic.
    with_adaptation : sympy.Expr
        After :math:`\dot{\tilde{\mathbf p}} = \sigma\Gamma\mathbf y_a s` (symbolic :math:`\sigma`).
    sigma_solution : sympy.Expr
        The :math:`\sigma` for which :math:`\partial\dot V/\partial\tilde p_i = 0` for all i.
    exact : sympy.Expr
        ``with_adaptation`` at ``sigma_solution``.
    """

    raw: sp.Expr
    closed_loop: sp.Expr
    with_adaptation: sp.Expr
    sigma_solution: sp.Expr
    exact: sp.Expr


def derive_lyapunov_rate(smoothed_regressor: bool = False) -> LyapunovRate:
    r"""Compute :math:`\dot V` of (26) along the closed loop (2), (22), (24).

    Parameters
    ----------
    smoothed_regressor : bool
        If True, the feed-forward and the adaptation use the smoothed regressor (42)
        :math:`\mathbf S_1` in place of :math:`\mathbf S`, while the plant friction keeps
        :math:`\mathbf S` (7), as in (41).

    Returns
    -------
    LyapunovRate
    """
    return _lyapunov_rate(bool(smoothed_regressor))


@lru_cache(maxsize=2)  # a constant table, derived per flag (theory: no flexdesign.cache)
def _lyapunov_rate(smoothed_regressor: bool) -> LyapunovRate:
    c = controller_signals()
    y_a = sp.Matrix([c.theta_r_ddot, -W, *(S_smooth if smoothed_regressor else S)])
    V = lyapunov_function()
    raw = _dt(V)
    raw = raw.subs(_D(E_L, t), -EI * W * sp.diff(theta, t))
    raw = raw.subs(_D(s_hat, t), (c.s - s_hat) / T_f)
    torque = control_law(y_a)
    acc = _theta_ddot_closed_loop(torque, c.friction)
    closed = sp.expand(raw.subs(_D(theta, (t, 2)), acc))
    rates = {
        _D(pt, t): sigma * g * y_a[i] * c.s for i, (pt, g) in enumerate(zip(p_tilde, Gamma, strict=True))
    }
    with_adapt = sp.expand(closed.subs(rates))
    # V_dot is affine in each p_tilde_i; its coefficient a_i + sigma b_i must vanish for all i
    terms = sp.Add.make_args(with_adapt)
    for pt in p_tilde:
        if any(term.as_independent(pt, as_Add=False)[1] not in (1, pt) for term in terms):
            raise DerivationError("V_dot is not affine in the parameter errors")
    candidates = set()
    for pt in p_tilde:
        g = with_adapt.coeff(pt)
        a_i, b_i = g.subs(sigma, 0), sp.expand(sp.diff(g, sigma))
        if b_i == 0:
            raise DerivationError("the adaptation sign does not enter the parameter-error terms")
        candidates.add(sp.cancel(-a_i / b_i))
    if len(candidates) != 1:
        raise DerivationError("no single adaptation sign cancels all parameter-error terms")
    (sig,) = candidates
    exact = sp.expand(with_adapt.subs(sigma, sig))
    return LyapunovRate(
        raw=raw, closed_loop=closed, with_adaptation=with_adapt, sigma_solution=sig, exact=exact
    )


def exact_rate_expression() -> sp.Expr:
    r"""Hand form of the exact rate: :math:`-X - k_r|X|s^2 - z^2/k_m - k_D\hat s^2 - s(\varepsilon + u_r)`."""
    c = controller_signals()
    return -c.X - k_r * sp.Abs(c.X) * c.s**2 - c.z**2 / k_m - k_D * s_hat**2 - c.s * (eps + u_r)


def printed_bound_34() -> sp.Expr:
    """Right-hand side of (34)."""
    c = controller_signals()
    return -k_r * sp.Abs(c.X) * (c.s**2 - 1 / k_r) - c.z**2 / k_m - k_D * s_hat**2 - c.s * (eps + u_r)


# --------------------------------------------------------------------------------------------
# Checks
# --------------------------------------------------------------------------------------------


def check_reference_acceleration() -> CheckResult:
    """(18) is the time derivative of (17) given (15), (16)."""
    c = controller_signals()
    derived = _dt(c.theta_r_dot)
    ok = is_zero(derived - c.theta_r_ddot)
    return CheckResult(
        id="reference_acceleration_18",
        equations=(15, 16, 17, 18),
        status=verdict(ok, False),
        statement=r"\ddot\theta_r = " + _tex(c.theta_r_ddot),
        result=r"\frac{d}{dt}\dot\theta_r = " + _tex(derived, (k,)),
        correction=None if ok else _tex(derived),
        note=f"d/dt of (17) with (15), (16) minus printed (18) simplifies to zero: {ok}.",
    )


def check_sliding_dynamics() -> CheckResult:
    """(19)-(21) follow from (2), (6)-(7), (15), (17)."""
    c = controller_signals()
    acc = _theta_ddot_closed_loop(tau, c.friction)
    lhs = J_h * _dt(c.s).subs(_D(theta, (t, 2)), acc)
    rhs = tau - (c.y.T * c.p)[0] - eps
    ok = is_zero(lhs - rhs)
    return CheckResult(
        id="sliding_dynamics_19",
        equations=(2, 6, 7, 15, 17, 19, 20, 21),
        status=verdict(ok, False),
        statement=r"J_h\dot s = \tau - \mathbf y^T\mathbf p - \varepsilon,\ \mathbf y = "
        + _tex(c.y.T)
        + r"^T,\ \mathbf p = "
        + _tex(c.p.T)
        + "^T",
        result=r"J_h\dot s\big|_{(2)} - (\tau - \mathbf y^T\mathbf p - \varepsilon) = "
        + _tex(sp.simplify(lhs - rhs)),
        correction=None if ok else r"\text{see result}",
        note=f"J_h ds/dt with theta_ddot from (2) minus (19) simplifies to zero: {ok}.",
    )


def check_lyapunov_derivative_27() -> CheckResult:
    """(27) is d/dt of (26) with (13), (16), (24)."""
    c = controller_signals()
    quad = sum((pt * _D(pt, t) / g for pt, g in zip(p_tilde, Gamma, strict=True)), sp.Integer(0))
    printed = (
        -EI * W * sp.diff(theta, t)
        + J_h * c.s * _dt(c.s)
        + k / k_m * (c.e + Lam * e_I) * c.z
        + k_D * s_hat * (c.s - s_hat)
        + quad
    )
    raw = derive_lyapunov_rate().raw
    ok = is_zero(raw - printed)
    return CheckResult(
        id="lyapunov_derivative_27",
        equations=(13, 24, 26, 27),
        status=verdict(ok, False),
        statement=r"\dot V = -EI w''_0\dot\theta + J_h s\dot s + \frac{k}{k_m}(e+\Lambda e_I)"
        r"(\dot e+\Lambda e) + k_D\hat s(s-\hat s) + \tilde{\mathbf p}^T\Gamma^{-1}"
        r"\dot{\tilde{\mathbf p}}",
        result=r"\dot V_{\text{computed}} - \dot V_{(27)} = " + _tex(sp.expand(raw - printed)),
        correction=None if ok else r"\text{see result}",
        note=f"Differentiated (26) with (13), (16), (24); difference to (27) is zero: {ok}.",
    )


def check_closed_loop_28() -> CheckResult:
    """(28) follows from (27) with (19) and (22)."""
    c = controller_signals()
    quad = sum((pt * _D(pt, t) / g for pt, g in zip(p_tilde, Gamma, strict=True)), sp.Integer(0))
    y_pt = (c.y.T * sp.Matrix(p_tilde))[0]
    printed = (
        -EI * W * sp.diff(theta, t)
        + c.s * (y_pt - k_r * sp.Abs(c.X) * c.s - c.z / k_m - k_D * s_hat - u_r - eps)
        + k / k_m * (c.e + Lam * e_I) * c.z
        + k_D * c.s * s_hat
        - k_D * s_hat**2
        + quad
    )
    closed = derive_lyapunov_rate().closed_loop
    ok = is_zero(closed - printed)
    return CheckResult(
        id="closed_loop_28",
        equations=(2, 19, 22, 27, 28),
        status=verdict(ok, False),
        statement=r"\dot V = -EI w''_0\dot\theta + s\{\mathbf y^T\tilde{\mathbf p} - k_r|X|s - "
        r"\frac{1}{k_m}(\dot e+\Lambda e) - k_D\hat s - u_r - \varepsilon\} + \dots",
        result=r"\dot V_{\text{computed}} - \dot V_{(28)} = " + _tex(sp.expand(closed - printed)),
        correction=None if ok else r"\text{see result}",
        note=f"Closed loop (2)+(22) substituted into (27); difference to (28) is zero: {ok}.",
    )


def check_identity_29() -> CheckResult:
    """(29) is an identity given (15)."""
    c = controller_signals()
    s_sym = sp.Symbol("s", real=True)
    W_from_15 = sp.solve(sp.Eq(s_sym, c.s), W)[0]
    lhs = EI * W * sp.diff(theta, t)
    rhs = EI * W * (sp.diff(theta_d, t) - Lam * c.e) - (s_sym - c.z - k * (c.e + Lam * e_I)) * c.z / k_m
    diff = (lhs - rhs).subs(W, W_from_15)
    ok = is_zero(diff)
    return CheckResult(
        id="identity_29",
        equations=(15, 29),
        status=verdict(ok, False),
        statement=_tex(sp.Eq(lhs, rhs)),
        result=r"\text{LHS} - \text{RHS}\,\big|_{W\ \text{from (15)}} = " + _tex(sp.simplify(diff)),
        correction=None if ok else r"\text{see result}",
        note=f"With w''_0 eliminated through (15), LHS - RHS of (29) simplifies to zero: {ok}.",
    )


def check_adaptation_law_23() -> CheckResult:
    """Solve for the adaptation sign that removes the parameter-error terms; compare with (23)."""
    r = derive_lyapunov_rate()
    printed_sigma = sp.Integer(1)  # (23): p_hat_dot = Gamma s y
    printed_ok = is_zero(r.sigma_solution - printed_sigma)
    corrected_ok = all(is_zero(sp.diff(r.exact, pt)) for pt in p_tilde)
    c = controller_signals()
    residual = sp.expand(r.with_adaptation.subs(sigma, printed_sigma) - r.exact)
    y_pt = (c.y.T * sp.Matrix(p_tilde))[0]
    residual_is_2syp = is_zero(residual - 2 * c.s * y_pt)
    residual_printed = (
        sp.Symbol(r"2 s \mathbf{y}^T \tilde{\mathbf{p}}")
        if residual_is_2syp
        else time_signals_as_symbols(residual)
    )
    return CheckResult(
        id="adaptation_law_23",
        equations=(23, 25, 26, 30),
        status=verdict(printed_ok, corrected_ok),
        statement=r"\dot{\hat{\mathbf p}} = \Gamma s\mathbf y",
        result=(
            r"\dot{\hat{\mathbf p}} = \sigma\Gamma\mathbf y s:\ \partial\dot V/\partial\tilde p_i = 0"
            r"\ \forall i \iff \sigma = "
            + sp.latex(r.sigma_solution)
            + r";\ \text{with (23), } \dot V \text{ keeps } "
            + sp.latex(residual_printed)
        ),
        correction=None if printed_ok else r"\dot{\hat{\mathbf p}} = -\Gamma\mathbf y s",
        note=(
            f"Solved grad_p_tilde(V_dot) = 0 for sigma: sigma = {r.sigma_solution}. The printed (23) "
            "(sigma = +1) leaves 2 s y^T p_tilde in V_dot, so the cancellation used in (34) needs "
            "the opposite sign."
        ),
    )


def check_adaptation_laws_31_33() -> CheckResult:
    """(31)-(33) against the adaptation law with the solved sign."""
    c = controller_signals()
    r = derive_lyapunov_rate()
    gJ, gEI, *g_f = Gamma
    printed = [-gJ * c.theta_r_ddot * c.s, gEI * W * c.s] + [
        -g * Si * c.s for g, Si in zip(g_f, S, strict=True)
    ]
    solved = [r.sigma_solution * g * yi * c.s for g, yi in zip(Gamma, c.y, strict=True)]
    ok = all(is_zero(a - b) for a, b in zip(printed, solved, strict=True))
    return CheckResult(
        id="adaptation_laws_31_33",
        equations=(31, 32, 33),
        status=verdict(ok, False),
        statement=r"\dot{\tilde J}_h = -\Gamma_{J_h}\ddot\theta_r s,\ \dot{\tilde{EI}} = "
        r"\Gamma_{EI} w''_0 s,\ \dot{\tilde{\mathbf p}}_f = -\Gamma_f\mathbf S s",
        result=r"\sigma\Gamma\mathbf y s\big|_{\sigma="
        + sp.latex(r.sigma_solution)
        + "} = "
        + _tex(sp.Matrix(solved).T)
        + "^T",
        correction=None if ok else r"\text{see result}",
        note=(
            f"Component-wise equal to the law with the solved sign sigma = {r.sigma_solution}: {ok} "
            "(so (31)-(33) are right and contradict (23))."
        ),
    )


_e_display = sp.Function("e", real=True)(t)


def _tex(expr: sp.Expr, collect_in: tuple[sp.Symbol, ...] = ()) -> str:
    """LaTeX for display: theta = theta_d + e, time signals without ``(t)``; optionally
    expanded and collected in ``collect_in``."""
    shown = expr.subs(theta, theta_d + _e_display).doit()
    if collect_in:
        shown = sp.collect(sp.expand(shown), collect_in)
    return sp.latex(time_signals_as_symbols(shown))


def _abbreviate(expr: sp.Expr) -> sp.Expr:
    """Display form (LaTeX only): X, s, z as symbols, time signals without ``(t)``."""
    c = controller_signals()
    Xs, ss, zs = sp.symbols("X s z", real=True)
    out = expr.subs(sp.Abs(c.X), sp.Abs(Xs)).subs(c.X, Xs).subs(c.s, ss).subs(c.z, zs)
    return time_signals_as_symbols(out.subs(theta, theta_d + _e_display).doit())


def _nonneg_by_cases(expr: sp.Expr, var: sp.Symbol) -> bool:
    """Decide ``expr(var) >= 0`` for all real ``var`` by splitting on the sign of ``var``."""
    a = sp.Symbol("a", positive=True)
    cases = [expr.subs(var, a), expr.subs(var, -a), expr.subs(var, 0)]
    return all(sp.simplify(cse).is_nonnegative for cse in cases)


def check_bound_34() -> CheckResult:
    """Exact dV/dt with the solved sign, and the bound (34)."""
    c = controller_signals()
    r = derive_lyapunov_rate()
    exact_ok = is_zero(r.exact - exact_rate_expression())
    gap = sp.expand(printed_bound_34() - r.exact)
    gap_ok = is_zero(gap - (sp.Abs(c.X) + c.X))
    Xs = sp.Symbol("X", real=True)
    bound_ok = exact_ok and gap_ok and _nonneg_by_cases(sp.Abs(Xs) + Xs, Xs)
    return CheckResult(
        id="bound_34",
        equations=(29, 30, 34),
        status=verdict(bool(bound_ok), False),
        statement=r"\dot V \le " + sp.latex(_abbreviate(printed_bound_34())),
        result=r"\dot V = "
        + sp.latex(_abbreviate(exact_rate_expression()))
        + r",\quad \text{(34)} - \dot V = "
        + sp.latex(sp.Abs(Xs) + Xs)
        + r" \ge 0,\ X = "
        + _tex(c.X)
        + r",\ z = \dot e + \Lambda e",
        correction=None if bound_ok else r"\text{see result}",
        note=(
            f"Exact V_dot (solved sign) equals -X - k_r|X|s^2 - z^2/k_m - k_D s_hat^2 - s(eps+u_r): "
            f"{exact_ok}. The gap to (34) is |X| + X >= 0 (checked for X>0, X<0, X=0), i.e. (34) "
            "uses -X <= |X|."
        ),
    )


def check_bound_36() -> CheckResult:
    r"""(36) from (34) with :math:`u_r = K_r\,\mathrm{sgn}(s)` and :math:`K_r \ge |\varepsilon|`."""
    s_, e_ = sp.symbols("s varepsilon", real=True)
    delta = sp.Symbol("delta", nonnegative=True)
    term = -s_ * (e_ + (sp.Abs(e_) + delta) * sp.sign(s_))  # K_r = |eps| + delta
    a, b = sp.symbols("a b", positive=True)
    cases = [term.subs({s_: si, e_: ei}) for si in (a, -a, 0) for ei in (b, -b, 0)]
    ok = all(sp.simplify(cse).is_nonpositive for cse in cases)
    return CheckResult(
        id="bound_36",
        equations=(34, 35, 36),
        status=verdict(ok, False),
        statement=r"-s(\varepsilon + K_r\,\mathrm{sgn}\,s) \le 0 \text{ for } K_r \ge |\varepsilon|",
        result=r"-s(\varepsilon + K_r\,\mathrm{sgn}\,s) \le -|s|(K_r - |\varepsilon|) \le 0",
        correction=None if ok else r"\text{see result}",
        note=f"All nine sign cases of (s, eps) with K_r = |eps| + delta, delta >= 0 give <= 0: {ok}.",
    )


@dataclass(frozen=True)
class PositiveRegion:
    """Where the bound (36) on dV/dt is positive.

    Attributes
    ----------
    s_interval : sympy.Set
        Values of s for which the X-term of (36) is positive.
    bound_at_point : sympy.Expr
        (36) at s = s_hat = 0, e_dot + Lambda e = 0, |X| = X0 > 0.
    exact_at_state : sympy.Expr
        The exact dV/dt at a consistent state (e = e_dot = 0, W = w0 > 0, s = 0, s_hat = 0,
        theta_d_dot = -1), which is positive.
    dwell_limit : sympy.Expr
        X at theta_d_dot = 0 in the limit Lambda -> 0.
    """

    s_interval: sp.Set
    bound_at_point: sp.Expr
    exact_at_state: sp.Expr
    dwell_limit: sp.Expr


@lru_cache(maxsize=1)  # a constant table, derived once (theory: no flexdesign.cache)
def bound_positive_region() -> PositiveRegion:
    """Compute where the bound (36) (and the exact dV/dt) is positive."""
    c = controller_signals()
    s_, X0 = sp.Symbol("s", real=True), sp.Symbol("X_0", positive=True)
    z_, sh_ = sp.symbols("z s_hat", real=True)
    bound36 = -k_r * X0 * (s_**2 - 1 / k_r) - z_**2 / k_m - k_D * sh_**2
    interval = sp.solve_univariate_inequality((-k_r * (s_**2 - 1 / k_r)) > 0, s_, relational=False)
    at_point = sp.simplify(bound36.subs({s_: 0, z_: 0, sh_: 0}))
    # a consistent instantaneous state of the closed loop with V_dot > 0
    w0 = sp.Symbol("w_0", positive=True)
    e_I_val = sp.Symbol("e_I0", real=True)
    v_d = sp.Symbol("v_d", real=True)
    exact = derive_lyapunov_rate().exact
    s_state = c.s
    for step in (
        {_D(theta_d, t): v_d, _D(theta, t): v_d},  # e_dot = 0
        {theta: theta_d},  # e = 0
        {W: w0, e_I: e_I_val, s_hat: 0},
    ):
        exact = exact.subs(step)
        s_state = s_state.subs(step)
    e_I_sol = sp.solve(sp.Eq(sp.expand(s_state), 0), e_I_val)[0]  # s = 0 (needs Lambda > 0)
    exact = sp.simplify(exact.subs(e_I_val, e_I_sol).subs(v_d, -1))
    dwell = sp.limit(c.X.subs(_D(theta_d, t), 0), Lam, 0)
    return PositiveRegion(interval, at_point, exact, dwell)


def check_asymptotic_conclusion() -> CheckResult:
    """Whether (36) supports V_dot <= 0 everywhere and the L2/Barbalat asymptotic conclusion."""
    reg = bound_positive_region()
    positive_somewhere = bool(sp.simplify(reg.bound_at_point).is_positive) and bool(
        reg.exact_at_state.is_positive
    )
    status = FAILS if positive_somewhere else verdict(True, False)
    return CheckResult(
        id="asymptotic_conclusion",
        equations=(26, 36),
        status=status,
        statement=(
            r"\dot V \le -k_r|X|(s^2 - \tfrac{1}{k_r}) - \tfrac{1}{k_m}(\dot e+\Lambda e)^2 - "
            r"k_D\hat s^2 \Rightarrow \hat s, \dot e+\Lambda e \in L_2 \Rightarrow "
            r"e, \dot e, s \to 0"
        ),
        result=(
            r"\text{bound} > 0 \text{ for } s \in "
            + sp.latex(reg.s_interval)
            + r" \text{ when } X \ne 0;\ \text{at } s=\hat s=\dot e+\Lambda e=0,\ |X|=X_0:\ "
            + r"\text{bound} = "
            + sp.latex(reg.bound_at_point)
            + r" > 0"
            + r";\ \text{exact } \dot V \text{ at a consistent state } = "
            + sp.latex(reg.exact_at_state)
            + r" > 0"
        ),
        correction=(
            r"\dot V \le 0 \text{ only where } k_r s^2 \ge 1 \text{ or } X = 0;\ "
            r"\int_0^t\left(\tfrac{1}{k_m}(\dot e+\Lambda e)^2 + k_D\hat s^2\right) \le V(0) - V(t) "
            r"+ \int_0^t |X|\max(0, 1 - k_r s^2)\,dt'"
        )
        if positive_somewhere
        else None,
        note=(
            "dV/dt <= 0 is guaranteed only on {k_r s^2 >= 1} or {X = EI w''_0 (theta_d_dot - "
            "Lambda e) = 0}. Inside |s| < 1/sqrt(k_r) with X != 0 the bound is positive and so is "
            "the exact dV/dt at a consistent state (e = e_dot = 0, s = s_hat = 0, w''_0 = w0 > 0, "
            "theta_d_dot = -1: dV/dt = EI w0). Hence the proof gives at most boundedness/ultimate "
            "boundedness (s driven into |s| < 1/sqrt(k_r), provided |X| stays bounded); the L2 "
            "claim for s_hat, e_dot + Lambda e and the Barbalat step need int |X| dt < oo, which "
            "holds e.g. if X = 0 (in dwells theta_d_dot = 0 with Lambda -> 0: X -> "
            f"{reg.dwell_limit}), not in general during motion."
        ),
    )


def check_assertion_1() -> CheckResult:
    """Assertion 1: from (24), s_hat -> 0 and s_hat_dot -> 0 give s -> 0 (printed: s -> oo)."""
    s_ = sp.Symbol("s", real=True)
    sh, shd = sp.Symbol(r"\hat{s}", real=True), sp.Symbol(r"\dot{\hat{s}}", real=True)
    s_from_24 = sp.solve(sp.Eq(T_f * shd, s_ - sh), s_)[0]
    limit = s_from_24.subs({sh: 0, shd: 0})
    ok = limit == sp.oo
    return CheckResult(
        id="assertion_1",
        equations=(24,),
        status=verdict(ok, limit == 0),
        statement=r"\hat s \to 0 \Rightarrow s \to \infty",
        result=r"s = " + sp.latex(s_from_24) + r" \to " + sp.latex(limit),
        correction=None if ok else r"\hat s \to 0,\ \dot{\hat s} \to 0 \Rightarrow s \to 0",
        note="Solved (24) for s and took the limit s_hat, s_hat_dot -> 0 (the printed "
        "'s -> infinity' is a typo for s -> 0).",
    )


def check_integral_limit() -> CheckResult:
    """From (15) with s, e, e_dot -> 0: the limit relation between e_I and w''_0."""
    c = controller_signals()
    lim = sp.expand(c.s.subs({_D(theta, t): _D(theta_d, t)}).subs(theta, theta_d))
    printed = k * Lam * e_I + k_m * EI * W
    ok = is_zero(lim - printed) or is_zero(lim + printed)  # "-> 0" is insensitive to sign
    return CheckResult(
        id="integral_limit_15",
        equations=(15,),
        status=verdict(ok, lim.has(W) and lim.has(e_I)),
        statement=r"k\Lambda e_I + k_m EI w''_0 \to 0",
        result=r"s\big|_{e=\dot e=0} = " + _tex(lim) + r" \to 0",
        correction=None if ok else _tex(lim) + r" \to 0",
        note="Set e = e_dot = 0 in (15); the relation has a minus sign (possibly an OCR slip).",
    )
