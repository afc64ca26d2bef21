r"""Euler-Bernoulli link with hub and payload: energy rate, tip conditions, frequency equations.

The model is the paper's PDE (1) :math:`EI w'''' + \rho(x\ddot\theta + \ddot w) = 0`, the hub
equation (2) :math:`J_h\ddot\theta - EI w''_0 + F = \tau`, the clamp (3) :math:`w = w' = 0` at
:math:`x = 0` and tip conditions at :math:`x = l` carrying a payload of mass :math:`M_p` and
rotary inertia :math:`J_p`.

What is derived here
--------------------
* :func:`derive_link_energy_rate` differentiates the link energy (11), integrates by parts and uses
  (1) and (3) to obtain :math:`\dot E_L` as boundary terms. Requiring (13),
  :math:`\dot E_L = -EI w''_0\dot\theta`, for every motion is solved for the tip values
  :math:`w''_l, w'''_l`, giving the tip conditions that make (13) true.
* :func:`clamped_frequency_equation` and :func:`free_hub_frequency_equation`: determinants of the
  boundary-condition matrices in dimensionless form, :math:`\lambda = \beta l`,
  :math:`\mu = M_p/(\rho l)`, :math:`\eta = J_p/(\rho l^3)`, :math:`\chi = J_h/(\rho l^3)`.
* :func:`clamped_mode_shape`, :func:`clamped_eigenvalues`, :func:`free_hub_eigenvalues`.
* :func:`clamped_mode_orthogonality`: orthogonality of clamped modes with respect to the mass
  operator including the payload terms.

Notes
-----
The tip conditions used by the frequency equations are the ones *derived* from (13), not the
printed (4)-(5); :func:`check_tip_boundary_conditions` reports the difference.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import mpmath
import sympy as sp

from flexdesign.derivation.calculus import (
    boundary_symbol,
    evaluate_at,
    field_as_symbols,
    integrate_by_parts,
    is_zero,
)
from flexdesign.derivation.errors import DerivationError, ParameterError
from flexdesign.derivation.result import FAILS, CheckResult, verdict

__all__ = [
    "x",
    "t",
    "l",
    "EI",
    "rho",
    "M_p",
    "J_p",
    "J_h",
    "lam",
    "mu",
    "eta",
    "chi",
    "xi",
    "w",
    "theta",
    "EnergyRateDerivation",
    "FrequencyEquation",
    "ModeShape",
    "ModeOrthogonality",
    "link_energy",
    "printed_energy_rate_integrand",
    "printed_tip_conditions",
    "derive_link_energy_rate",
    "clamped_frequency_equation",
    "free_hub_frequency_equation",
    "clamped_mode_shape",
    "clamped_eigenvalues",
    "free_hub_eigenvalues",
    "clamped_mode_orthogonality",
    "mode_symbol",
    "evaluate_mode_at",
    "clamped_mode_boundary_values",
    "check_link_energy_rate",
    "check_tip_boundary_conditions",
    "check_clamped_frequency_equation",
    "check_free_hub_frequency_equation",
    "check_mode_orthogonality",
]

x, t = sp.symbols("x t", real=True)
l, EI, rho = sp.symbols("l EI rho", positive=True)
M_p, J_p, J_h = sp.symbols("M_p J_p J_h", nonnegative=True)
lam = sp.Symbol("lambda", positive=True)
mu, eta, chi = sp.symbols("mu eta chi", nonnegative=True)
xi = sp.Symbol("xi", real=True)
_MU, _ETA, _CHI = mu, eta, chi  # aliases: numeric helpers take arguments of the same names
w = sp.Function("w", real=True)(x, t)
theta = sp.Function("theta", real=True)(t)

_th_d = sp.diff(theta, t)
_th_dd = sp.diff(theta, t, 2)


def _tex(expr: sp.Expr) -> str:
    """LaTeX with w(x, t), theta(t) and their derivatives shown as dotted/primed symbols."""
    return sp.latex(field_as_symbols(expr, w, x, t))


def _wb(x_order: int, t_order: int, at: str) -> sp.Symbol:
    return boundary_symbol("w", x_order, t_order, at)


# --------------------------------------------------------------------------------------------
# Energy rate (11)-(13) and tip conditions (4)-(5)
# --------------------------------------------------------------------------------------------


def link_energy() -> tuple[sp.Expr, sp.Expr]:
    r"""Link-plus-payload energy (11), split into density and tip part.

    Returns
    -------
    density : sympy.Expr
        Integrand :math:`\tfrac12 EI w''^2 + \tfrac12\rho(\dot w + x\dot\theta)^2`.
    tip : sympy.Expr
        :math:`\tfrac12 M_p(x\dot\theta + \dot w)^2 + \tfrac12 J_p(\dot\theta + \dot w')^2`, to be
        evaluated at :math:`x = l`.
    """
    density = EI * sp.diff(w, x, 2) ** 2 / 2 + rho * (sp.diff(w, t) + x * _th_d) ** 2 / 2
    tip = M_p * (x * _th_d + sp.diff(w, t)) ** 2 / 2 + J_p * (_th_d + sp.diff(w, x, t)) ** 2 / 2
    return density, tip


def printed_energy_rate_integrand() -> sp.Expr:
    r"""Integrand of the first two terms of (12) as printed (OCR copy).

    The first term reads :math:`EI\dot w''\dot w''`.
    """
    w_t = sp.diff(w, t)
    return EI * sp.diff(w_t, x, 2) * sp.diff(w_t, x, 2) + rho * (sp.diff(w, t, 2) + x * _th_dd) * (
        w_t + x * _th_d
    )


def printed_tip_conditions() -> tuple[sp.Eq, sp.Eq]:
    r"""Tip conditions (4)-(5) as printed, in boundary symbols.

    (4) :math:`EI w''_l = M_p(l\ddot\theta + \ddot w_l)`,
    (5) :math:`EI w'''_l = -J_p(\ddot\theta + \ddot w'_l)`.
    """
    return (
        sp.Eq(EI * _wb(2, 0, "l"), M_p * (l * _th_dd + _wb(0, 2, "l"))),
        sp.Eq(EI * _wb(3, 0, "l"), -J_p * (_th_dd + _wb(1, 2, "l"))),
    )


@dataclass(frozen=True)
class EnergyRateDerivation:
    r"""Time derivative of the link energy (11) reduced to boundary terms.

    Attributes
    ----------
    rate_integrand : sympy.Expr
        :math:`\partial_t` of the energy density of (11) (the correct integrand of (12)).
    rate : sympy.Expr
        :math:`\dot E_L` after integration by parts, (1) and (3); only tip values remain, as
        boundary symbols such as :math:`\dot w'_l`.
    boundary_terms : sympy.Expr
        ``rate`` minus the claimed (13) :math:`-EI w''_0\dot\theta`.
    boundary_terms_printed : sympy.Expr
        ``boundary_terms`` after imposing the printed (4)-(5); non-zero means (13) fails with them.
    tip_conditions : tuple of sympy.Eq
        The conditions solved from ``boundary_terms = 0`` for all tip velocities:
        ``EI w'''_l = ...`` and ``EI w''_l = ...``.
    boundary_terms_corrected : sympy.Expr
        ``boundary_terms`` after imposing ``tip_conditions`` (zero).
    """

    rate_integrand: sp.Expr
    rate: sp.Expr
    boundary_terms: sp.Expr
    boundary_terms_printed: sp.Expr
    tip_conditions: tuple[sp.Eq, sp.Eq]
    boundary_terms_corrected: sp.Expr


@lru_cache(maxsize=1)  # a constant table, derived once (theory: no flexdesign.cache)
def derive_link_energy_rate() -> EnergyRateDerivation:
    r"""Derive :math:`\dot E_L` from (11) with (1), (3) and find the tip conditions giving (13).

    Steps: differentiate (11) under the integral; integrate
    :math:`EI w''\,\partial_x^2\dot w` by parts twice; replace :math:`\rho\ddot w` by (1); the
    remaining integrand :math:`-EI x\dot\theta w''''` is integrated by parts four times (the
    remainder vanishes); evaluate at :math:`x = 0, l`; impose (3) (all time derivatives of
    :math:`w, w'` vanish at 0).

    Returns
    -------
    EnergyRateDerivation

    Raises
    ------
    DerivationError
        If an intermediate identity fails (non-zero remainder, non-linear tip terms).
    """
    density, tip = link_energy()
    rate_integrand = sp.diff(density, t)
    w_t = sp.diff(w, t)
    w_xx = sp.diff(w, x, 2)
    # EI w'' * d^2/dx^2 (w_t): by parts twice
    stiff_term = EI * w_xx * sp.diff(w_t, x, 2)
    F1, R1 = integrate_by_parts(EI * w_xx, w_t, 2, x)
    inertia_term = sp.expand(rate_integrand - stiff_term)
    # PDE (1): rho * w_tt = -EI w'''' - rho x theta''
    w_tt_from_pde = sp.solve(
        sp.Eq(EI * sp.diff(w, x, 4) + rho * (x * _th_dd + sp.diff(w, t, 2)), 0),
        sp.diff(w, t, 2),
    )[0]
    interior = sp.expand((R1 + inertia_term).subs(sp.diff(w, t, 2), w_tt_from_pde))
    w4 = sp.diff(w, x, 4)
    coeff = interior.coeff(w4)
    if not is_zero(interior - coeff * w4) or coeff.has(w):
        raise DerivationError("interior integrand after (1) is not proportional to w''''")
    F2, R2 = integrate_by_parts(coeff, w, 4, x)
    if not is_zero(R2):
        raise DerivationError("interior remainder after integrating x*w'''' by parts is non-zero")
    boundary = F1 + F2
    tip_rate = sp.diff(tip, t)
    rate_l = evaluate_at(boundary + tip_rate, w, x, t, l, "l")
    rate_0 = evaluate_at(boundary, w, x, t, sp.Integer(0), "0")
    clamp = {_wb(a, b, "0"): 0 for a in (0, 1) for b in range(4)}
    rate = sp.expand(rate_l - rate_0.subs(clamp))
    claimed = -EI * _wb(2, 0, "0") * _th_d
    leftover = sp.expand(rate - claimed)

    # Write the tip velocities through the payload's absolute velocities
    # v_T = l theta_dot + w_dot_l (translation) and v_R = theta_dot + w_dot'_l (rotation);
    # theta_dot must then drop out, and (13) holding for every motion means both coefficients
    # vanish.
    v_T, v_R = sp.symbols("v_T v_R", real=True)
    to_abs = {_wb(0, 1, "l"): v_T - l * _th_d, _wb(1, 1, "l"): v_R - _th_d}
    leftover = sp.expand(leftover.subs(to_abs))
    v_tip = (v_T, v_R)
    if leftover.has(_th_d) or sp.Poly(leftover, *v_tip).total_degree() != 1:
        raise DerivationError("boundary terms are not linear in the payload velocities")
    unknowns = (_wb(3, 0, "l"), _wb(2, 0, "l"))
    sol = sp.solve([leftover.coeff(v) for v in v_tip], unknowns, dict=True)
    if len(sol) != 1:
        raise DerivationError("tip conditions are not uniquely determined")
    sol = sol[0]
    tip_conditions = tuple(sp.Eq(EI * u, sp.factor(EI * sol[u])) for u in unknowns)
    corrected = sp.expand(leftover.subs(sol))

    printed = printed_tip_conditions()
    printed_sol = sp.solve(list(printed), unknowns, dict=True)[0]
    leftover_printed = sp.factor(sp.expand(leftover.subs(printed_sol)))
    return EnergyRateDerivation(
        rate_integrand=rate_integrand,
        rate=rate,
        boundary_terms=sp.factor_terms(sp.collect(leftover, v_tip)),
        boundary_terms_printed=leftover_printed,
        tip_conditions=tip_conditions,  # type: ignore[arg-type]
        boundary_terms_corrected=corrected,
    )


def check_link_energy_rate() -> CheckResult:
    """Check that (12) is the time derivative of (11).

    Returns
    -------
    CheckResult
        ``holds-with-correction``: the printed first term :math:`EI\\dot w''\\dot w''` must read
        :math:`EI w''\\dot w''` (possibly an OCR artefact).
    """
    d = derive_link_energy_rate()
    printed = printed_energy_rate_integrand()
    printed_ok = is_zero(d.rate_integrand - printed)
    w_t = sp.diff(w, t)
    corrected = printed - EI * sp.diff(w_t, x, 2) ** 2 + EI * sp.diff(w, x, 2) * sp.diff(w_t, x, 2)
    corrected_ok = is_zero(d.rate_integrand - corrected)
    status = verdict(printed_ok, corrected_ok)
    return CheckResult(
        id="link_energy_rate",
        equations=(11, 12),
        status=status,
        statement=r"\dot E_L = \int_0^l \left[" + _tex(printed) + r"\right]dx + \dots",
        result=r"\partial_t(\text{density of (11)}) = " + _tex(sp.factor_terms(d.rate_integrand)),
        correction=None if printed_ok else _tex(corrected),
        note=(
            "d/dt of the integrand of (11) was compared with the printed integrand of (12); "
            f"difference is zero as printed: {printed_ok}; with EI w'' w_t'' in the first term: "
            f"{corrected_ok}. The tip terms of (12) are the plain time derivatives of those of "
            "(11). The printed first term may be an OCR artefact."
        ),
    )


def check_tip_boundary_conditions() -> CheckResult:
    """Check (13) from (1), (3), (11) and the printed tip conditions (4)-(5).

    Returns
    -------
    CheckResult
        Verdict computed from the boundary terms left after integration by parts.
    """
    d = derive_link_energy_rate()
    printed_ok = is_zero(d.boundary_terms_printed)
    corrected_ok = is_zero(d.boundary_terms_corrected)
    status = verdict(printed_ok, corrected_ok)
    p4, p5 = printed_tip_conditions()
    c1, c2 = d.tip_conditions
    return CheckResult(
        id="tip_boundary_conditions",
        equations=(1, 3, 4, 5, 11, 13),
        status=status,
        statement=(
            r"\dot E_L = -EI w''_0\dot\theta \text{ with (4) } " + _tex(p4) + r",\ \text{(5) } " + _tex(p5)
        ),
        result=(
            r"\dot E_L + EI w''_0\dot\theta = "
            + _tex(d.boundary_terms)
            + r";\ \text{with (4)-(5) this is } "
            + _tex(d.boundary_terms_printed)
        ),
        correction=None if printed_ok else _tex(c1) + r",\quad " + _tex(c2),
        note=(
            "Integration by parts leaves (l theta_dot + w_dot_l)(M_p(l theta_ddot + w_ddot_l) - "
            "EI w'''_l) + (theta_dot + w_dot'_l)(EI w''_l + J_p(theta_ddot + w_ddot'_l)). "
            "Solving its coefficients of the independent tip velocities for w''_l, w'''_l gives "
            "the corrected conditions: the printed (4)-(5) exchange w'' and w''' (shear force "
            "balances the payload's translation, bending moment its rotation). With them the "
            f"remainder simplifies to zero: {corrected_ok}."
        ),
    )


# --------------------------------------------------------------------------------------------
# Frequency equations and mode shapes
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class FrequencyEquation:
    r"""Characteristic equation ``expression = 0`` in :math:`\lambda = \beta l`.

    Attributes
    ----------
    expression : sympy.Expr
        Normalised determinant (non-zero factors :math:`c\lambda^k` removed).
    lam : sympy.Symbol
        Frequency parameter, :math:`\lambda^4 = \rho\omega^2 l^4/EI`.
    parameters : tuple of sympy.Symbol
        Dimensionless parameters (:math:`\mu, \eta` and, for the free hub, :math:`\chi`).
    boundary_matrix : sympy.Matrix
        Boundary-condition matrix acting on the coefficients of ``basis``.
    basis : tuple of sympy.Expr
        Basis functions of :math:`\xi = x/l`.
    removed_factor : sympy.Expr
        ``det(boundary_matrix) = removed_factor * expression``.
    """

    expression: sp.Expr
    lam: sp.Symbol
    parameters: tuple[sp.Symbol, ...]
    boundary_matrix: sp.Matrix
    basis: tuple[sp.Expr, ...]
    removed_factor: sp.Expr


def _modal_tip_rows(Y: sp.Expr) -> list[sp.Expr]:
    r"""Tip rows from the *derived* tip conditions under harmonic motion.

    ``Y`` is the total transverse displacement amplitude :math:`x\Theta + \phi(x)` in
    :math:`\xi`; accelerations are :math:`-\omega^2` times displacements, with
    :math:`\omega^2 = EI\lambda^4/(\rho l^4)` and :math:`\partial_x = l^{-1}\partial_\xi`.
    """
    omega2 = EI * lam**4 / (rho * l**4)

    def dx(k: int) -> sp.Expr:
        return sp.diff(Y, xi, k).subs(xi, 1) / l**k

    # Y'' and Y''' equal w'', w''' (x*Theta is linear in x); the tip accelerations enter only
    # as l*theta_dd + w_dd_l = -omega^2 Y(l) and theta_dd + w_dd'_l = -omega^2 Y'(l).
    acc_trans, acc_rot = sp.symbols("a_trans a_rot")
    rows = []
    for cond in derive_link_energy_rate().tip_conditions:
        e = sp.expand(
            (cond.lhs - cond.rhs).subs(
                {_wb(0, 2, "l"): acc_trans - l * _th_dd, _wb(1, 2, "l"): acc_rot - _th_dd}
            )
        )
        if e.has(_th_dd):
            raise DerivationError("tip condition does not depend on tip accelerations only")
        e = e.subs(
            {
                acc_trans: -omega2 * dx(0),
                acc_rot: -omega2 * dx(1),
                _wb(2, 0, "l"): dx(2),
                _wb(3, 0, "l"): dx(3),
            }
        )
        rows.append(sp.expand(e))
    return rows


def _dimensionless(expr: sp.Expr) -> sp.Expr:
    """Substitute the ratios mu, eta, chi and drop the remaining factor in EI, rho, l."""
    subs = {M_p: mu * rho * l, J_p: eta * rho * l**3, J_h: chi * rho * l**3}
    row = sp.factor_terms(sp.expand(expr.subs(subs)))
    dims = {EI, rho, l}
    kept = [
        f
        for f in sp.Mul.make_args(row)
        if not (f.free_symbols and f.free_symbols <= dims) and not f.is_number
    ]
    out = sp.expand(sp.Mul(*kept))
    if out.free_symbols & dims:
        raise DerivationError("boundary row is not dimensionless after scaling")
    return out


def _trig_reduce(expr: sp.Expr) -> sp.Expr:
    expr = sp.expand(expr)
    return sp.expand(
        expr.subs({sp.cosh(lam) ** 2: 1 + sp.sinh(lam) ** 2, sp.cos(lam) ** 2: 1 - sp.sin(lam) ** 2})
    )


def _split_factor(det: sp.Expr) -> tuple[sp.Expr, sp.Expr]:
    """Split ``det`` into (non-zero factor c * lambda**k, rest); c is free of mu, eta, chi."""
    ft = sp.factor_terms(det)
    factor, rest = sp.Integer(1), sp.Integer(1)
    for f in sp.Mul.make_args(ft):
        free_of_params = not f.has(mu, eta, chi)
        if free_of_params and (not f.has(lam) or (f.is_Pow and f.base == lam) or f == lam):
            factor *= f
        else:
            rest *= f
    return factor, rest


def _basis() -> tuple[sp.Expr, ...]:
    return (sp.cosh(lam * xi), sp.sinh(lam * xi), sp.cos(lam * xi), sp.sin(lam * xi))


@lru_cache(maxsize=1)  # a constant table, derived once (theory: no flexdesign.cache)
def clamped_frequency_equation() -> FrequencyEquation:
    r"""Frequency equation of the link clamped at the hub, with payload :math:`M_p, J_p`.

    Mode amplitude :math:`\phi(\xi) = A\cosh\lambda\xi + B\sinh\lambda\xi + C\cos\lambda\xi +
    D\sin\lambda\xi` solves :math:`\phi'''' = \lambda^4\phi` (from (1) with
    :math:`\theta \equiv 0`). Rows: (3) at :math:`\xi = 0` and the tip conditions derived by
    :func:`derive_link_energy_rate` at :math:`\xi = 1`. Normalised so that the constant term is 1.

    Returns
    -------
    FrequencyEquation
        With ``expression`` equal to
        :math:`1 + \cos\lambda\cosh\lambda + \mu\lambda(\cos\lambda\sinh\lambda -
        \sin\lambda\cosh\lambda) - \eta\lambda^3(\sin\lambda\cosh\lambda + \cos\lambda\sinh\lambda)
        + \mu\eta\lambda^4(1 - \cos\lambda\cosh\lambda)` (checked in the tests).
    """
    basis = _basis()
    coeffs = sp.symbols("A B C D")
    phi = sum((c * b for c, b in zip(coeffs, basis, strict=True)), sp.Integer(0))
    rows = [phi.subs(xi, 0), sp.diff(phi, xi).subs(xi, 0)]
    rows += [_dimensionless(r) for r in _modal_tip_rows(phi)]
    matrix, _ = sp.linear_eq_to_matrix(rows, list(coeffs))
    matrix = sp.Matrix(matrix.applyfunc(sp.expand))
    det = _trig_reduce(matrix.det(method="berkowitz"))
    factor, rest = _split_factor(det)
    const = sp.expand(rest).as_independent(lam)[0]
    if const == 0:
        raise DerivationError("clamped frequency determinant has no constant term")
    expression = sp.expand(rest / const)
    return FrequencyEquation(
        expression=expression,
        lam=lam,
        parameters=(mu, eta),
        boundary_matrix=matrix,
        basis=basis,
        removed_factor=factor * const,
    )


@lru_cache(maxsize=1)  # a constant table, derived once (theory: no flexdesign.cache)
def free_hub_frequency_equation() -> FrequencyEquation:
    r"""Frequency equation of the link on a free (pinned, unactuated) hub of inertia :math:`J_h`.

    With :math:`\tau = F = 0` in (2) and harmonic motion, the total displacement
    :math:`Y = x\Theta + \phi` solves :math:`Y'''' = \lambda^4 Y`; rows are :math:`Y(0) = 0`,
    the hub equation (2) :math:`EI Y''(0) = -J_h\omega^2 Y'(0)` and the derived tip conditions.
    Normalised so that the coefficient of :math:`\chi` is :math:`\lambda^3` times the clamped
    expression (the :math:`\chi \to \infty` limit is the clamped hub).

    Returns
    -------
    FrequencyEquation
    """
    basis = _basis()
    coeffs = sp.symbols("A B C D")
    Y = sum((c * b for c, b in zip(coeffs, basis, strict=True)), sp.Integer(0))
    omega2 = EI * lam**4 / (rho * l**4)
    hub = EI * sp.diff(Y, xi, 2).subs(xi, 0) / l**2 + J_h * omega2 * sp.diff(Y, xi).subs(xi, 0) / l
    rows = [Y.subs(xi, 0), _dimensionless(hub)]
    rows += [_dimensionless(r) for r in _modal_tip_rows(Y)]
    matrix, _ = sp.linear_eq_to_matrix(rows, list(coeffs))
    matrix = sp.Matrix(matrix.applyfunc(sp.expand))
    det = _trig_reduce(matrix.det(method="berkowitz"))
    factor, rest = _split_factor(det)
    rest = sp.expand(rest)
    clamped = clamped_frequency_equation().expression
    ratio = sp.cancel(sp.simplify(rest.coeff(chi) / clamped))
    if ratio.has(sp.sin, sp.cos, sp.sinh, sp.cosh, mu, eta):
        raise DerivationError("coefficient of chi is not a multiple of the clamped expression")
    scale = ratio / lam**3
    expression = sp.expand(rest / scale)
    return FrequencyEquation(
        expression=expression,
        lam=lam,
        parameters=(chi, mu, eta),
        boundary_matrix=matrix,
        basis=basis,
        removed_factor=factor * scale,
    )


@dataclass(frozen=True)
class ModeShape:
    r"""Clamped mode shape :math:`\phi(\xi)` (unnormalised) and its eigen-ODE.

    Attributes
    ----------
    expression : sympy.Expr
        :math:`\phi(\xi) = \cosh\lambda\xi - \cos\lambda\xi - \sigma(\sinh\lambda\xi -
        \sin\lambda\xi)`.
    sigma : sympy.Expr
        Ratio from the tip shear condition.
    xi, lam : sympy.Symbol
    """

    expression: sp.Expr
    sigma: sp.Expr
    xi: sp.Symbol
    lam: sp.Symbol


@lru_cache(maxsize=1)  # a constant table, derived once (theory: no flexdesign.cache)
def clamped_mode_shape() -> ModeShape:
    r"""Mode shape of the clamped link with payload, valid at roots of the clamped equation.

    Uses the clamp-satisfying basis :math:`\cosh - \cos`, :math:`\sinh - \sin` and the tip shear
    row of the derived tip conditions to fix the ratio :math:`\sigma`.

    Returns
    -------
    ModeShape
    """
    u1 = sp.cosh(lam * xi) - sp.cos(lam * xi)
    u2 = sp.sinh(lam * xi) - sp.sin(lam * xi)
    a, b = sp.symbols("a b")
    rows = [_dimensionless(r) for r in _modal_tip_rows(a * u1 + b * u2)]
    shear = rows[0]  # from EI w'''_l = M_p(...)
    # shear = a*r_a + b*r_b = 0 with phi = u1 - sigma*u2, i.e. a = 1, b = -sigma
    r_a, r_b = sp.diff(shear, a), sp.diff(shear, b)
    sigma = sp.factor_terms(sp.cancel(r_a / r_b))
    return ModeShape(expression=u1 - sigma * u2, sigma=sigma, xi=xi, lam=lam)


def _check_ratio(name: str, value: float) -> float:
    if not isinstance(value, int | float) or isinstance(value, bool):
        raise ParameterError(f"{name} must be a real number, got {type(value).__name__}")
    value = float(value)
    if not math.isfinite(value) or value < 0:
        raise ParameterError(f"{name} must be finite and >= 0, got {value}")
    return value


def _roots(expr: sp.Expr, subs: dict, n: int, lam_min: float) -> tuple[float, ...]:
    if not isinstance(n, int) or isinstance(n, bool) or n < 1:
        raise ParameterError(f"n must be a positive integer, got {n!r}")
    scaled = sp.expand(expr.subs(subs)) / sp.cosh(lam)
    f_float = sp.lambdify(lam, scaled, modules="math")
    f_mp = sp.lambdify(lam, scaled, modules="mpmath")
    roots: list[float] = []
    step = 0.01
    a = lam_min
    fa = f_float(a)
    while len(roots) < n:
        b = a + step
        fb = f_float(b)
        if fa == 0.0:
            roots.append(a)
        elif fa * fb < 0:  # sign change of a continuous function brackets a root
            with mpmath.workdps(30):
                r = mpmath.findroot(f_mp, (a, b), solver="anderson")
            roots.append(float(r))
        a, fa = b, fb
        if a > 50.0 * n + 50.0:
            raise DerivationError("root scan did not find the requested number of roots")
    return tuple(roots[:n])


def clamped_eigenvalues(mu: float, eta: float, n: int) -> tuple[float, ...]:
    r"""First ``n`` roots :math:`\lambda_i` of the clamped frequency equation.

    Parameters
    ----------
    mu : float
        Tip-mass ratio :math:`M_p/(\rho l)`, >= 0.
    eta : float
        Tip-inertia ratio :math:`J_p/(\rho l^3)`, >= 0.
    n : int
        Number of roots, >= 1.

    Returns
    -------
    tuple of float
        Increasing :math:`\lambda_i = \beta_i l`; :math:`\omega_i = \lambda_i^2\sqrt{EI/(\rho
        l^4)}`.

    Raises
    ------
    ParameterError
        On negative or non-finite ratios or a non-positive ``n``.

    Notes
    -----
    The expression divided by :math:`\cosh\lambda` is scanned on a grid of step 0.01 from
    :math:`\lambda = 0.01`; each sign change brackets a root refined with mpmath.
    """
    m = _check_ratio("mu", mu)
    e = _check_ratio("eta", eta)
    expr = clamped_frequency_equation().expression
    return _roots(expr, {_MU: m, _ETA: e}, n, 0.01)


def free_hub_eigenvalues(chi: float, mu: float, eta: float, n: int) -> tuple[float, ...]:
    r"""First ``n`` non-zero roots of the free-hub frequency equation.

    Parameters
    ----------
    chi : float
        Hub-inertia ratio :math:`J_h/(\rho l^3)`, >= 0.
    mu, eta : float
        Tip-mass and tip-inertia ratios, >= 0.
    n : int
        Number of roots, >= 1.

    Returns
    -------
    tuple of float
        Flexible-mode :math:`\lambda_i` (the rigid-body root :math:`\lambda = 0` is excluded).
    """
    c = _check_ratio("chi", chi)
    m = _check_ratio("mu", mu)
    e = _check_ratio("eta", eta)
    expr = free_hub_frequency_equation().expression
    return _roots(expr, {_CHI: c, _MU: m, _ETA: e}, n, 0.01)


def mode_symbol(name: str, k: int, at: str) -> sp.Symbol:
    r"""Symbol for the k-th x-derivative of mode ``name`` at boundary ``at``, e.g.
    :math:`\phi_i''_{l}`."""
    return sp.Symbol("{" + sp.latex(sp.Symbol(name)) + "'" * k + "}_{" + at + "}", real=True)


def evaluate_mode_at(expr: sp.Expr, phis: tuple[sp.Expr, ...], point: sp.Expr, at: str) -> sp.Expr:
    """Evaluate ``expr`` at ``x = point``, replacing each mode ``phi(x)`` in ``phis`` and its
    derivatives (up to 4th) by :func:`mode_symbol` symbols."""
    mapping: dict[sp.Expr, sp.Expr] = {}
    for phi in phis:
        name = str(phi.func)
        mapping[phi] = mode_symbol(name, 0, at)
        for k in range(1, 5):
            mapping[sp.diff(phi, x, k)] = mode_symbol(name, k, at)
    return expr.xreplace(mapping).subs(x, point)


def clamped_mode_boundary_values(name: str, omega: sp.Symbol) -> dict[sp.Symbol, sp.Expr]:
    r"""Boundary values of a clamped mode :math:`\phi` of circular frequency ``omega``.

    From (3) :math:`\phi(0) = \phi'(0) = 0`, and from the tip conditions derived by
    :func:`derive_link_energy_rate` with :math:`\theta \equiv 0`, :math:`w = \phi(x)\cos\omega t`:
    :math:`EI\phi'''(l) = -M_p\omega^2\phi(l)`, :math:`EI\phi''(l) = J_p\omega^2\phi'(l)`.

    Returns
    -------
    dict
        Substitution for :func:`mode_symbol` symbols ``name_{0}``, ``name'_{0}``,
        ``name'''_{l}``, ``name''_{l}``.
    """
    values: dict[sp.Symbol, sp.Expr] = {
        mode_symbol(name, 0, "0"): sp.Integer(0),
        mode_symbol(name, 1, "0"): sp.Integer(0),
    }
    for cond in derive_link_energy_rate().tip_conditions:
        e = (cond.lhs - cond.rhs).subs(_th_dd, 0)
        e = e.subs(
            {
                _wb(0, 2, "l"): -(omega**2) * mode_symbol(name, 0, "l"),
                _wb(1, 2, "l"): -(omega**2) * mode_symbol(name, 1, "l"),
                _wb(2, 0, "l"): mode_symbol(name, 2, "l"),
                _wb(3, 0, "l"): mode_symbol(name, 3, "l"),
            }
        )
        target = mode_symbol(name, 3, "l")
        if not e.has(target):
            target = mode_symbol(name, 2, "l")
        values[target] = sp.solve(e, target)[0]
    return values


@dataclass(frozen=True)
class ModeOrthogonality:
    r"""Symbolic orthogonality of two clamped modes under the mass operator.

    Attributes
    ----------
    mass_product : sympy.Expr
        :math:`\langle\phi_i,\phi_j\rangle_M = \int_0^l\rho\phi_i\phi_j\,dx +
        M_p\phi_i(l)\phi_j(l) + J_p\phi_i'(l)\phi_j'(l)`.
    identity : sympy.Expr
        :math:`(\omega_i^2 - \omega_j^2)\langle\phi_i,\phi_j\rangle_M` written as boundary values
        (the interior integral is replaced by its exact by-parts antiderivative).
    bracket : sympy.Expr
        ``identity`` after the clamp and the tip conditions: zero, so modes with distinct
        frequencies are orthogonal.
    """

    mass_product: sp.Expr
    identity: sp.Expr
    bracket: sp.Expr


@lru_cache(maxsize=1)  # a constant table, derived once (theory: no flexdesign.cache)
def clamped_mode_orthogonality() -> ModeOrthogonality:
    r"""Prove :math:`\langle\phi_i,\phi_j\rangle_M = 0` for clamped modes with
    :math:`\omega_i \ne \omega_j`.

    With :math:`EI\phi'''' = \rho\omega^2\phi` (from (1), :math:`\theta \equiv 0`),
    :math:`\rho(\omega_i^2-\omega_j^2)\phi_i\phi_j = EI(\phi_i''''\phi_j - \phi_i\phi_j'''')`,
    which is the exact x-derivative of
    :math:`EI(\phi_i'''\phi_j - \phi_i''\phi_j' + \phi_i'\phi_j'' - \phi_i\phi_j''')`
    (verified). Evaluating at 0 (clamp) and l (derived tip conditions, harmonic motion) gives
    zero for the full mass product including the payload terms. Since
    :math:`\omega^2 = EI\lambda^4/(\rho l^4)`, the prefactor is
    :math:`(\lambda_i^4 - \lambda_j^4)\,EI/(\rho l^4)`.

    Returns
    -------
    ModeOrthogonality
    """
    wi, wj = sp.symbols("omega_i omega_j", positive=True)
    phi_i = sp.Function("phi_i", real=True)(x)
    phi_j = sp.Function("phi_j", real=True)(x)
    # EI phi_j phi_i'''' = d/dx F + R with R = EI phi_i phi_j'''', so the antisymmetric
    # combination EI (phi_i'''' phi_j - phi_i phi_j'''') is exactly d/dx F
    antider, R = integrate_by_parts(EI * phi_j, phi_i, 4, x)
    if not is_zero(R - EI * phi_i * sp.diff(phi_j, x, 4)):
        raise DerivationError("by-parts remainder is not EI phi_i phi_j''''")
    ode = {
        sp.diff(phi_i, x, 4): rho * wi**2 * phi_i / EI,
        sp.diff(phi_j, x, 4): rho * wj**2 * phi_j / EI,
    }
    integrand = sp.expand((EI * sp.diff(phi_i, x, 4) * phi_j - EI * phi_i * sp.diff(phi_j, x, 4)).subs(ode))
    if not is_zero(integrand - rho * (wi**2 - wj**2) * phi_i * phi_j):
        raise DerivationError("eigen-ODE substitution failed")

    def at(expr: sp.Expr, point: sp.Expr, tag: str) -> sp.Expr:
        return evaluate_mode_at(expr, (phi_i, phi_j), point, tag)

    sym = mode_symbol
    tip_mass = M_p * sym("phi_i", 0, "l") * sym("phi_j", 0, "l") + J_p * sym("phi_i", 1, "l") * sym(
        "phi_j", 1, "l"
    )
    mass_product = sp.Integral(rho * phi_i * phi_j, (x, 0, l)) + tip_mass
    identity = at(antider, l, "l") - at(antider, 0, "0") + (wi**2 - wj**2) * tip_mass
    values = clamped_mode_boundary_values("phi_i", wi) | clamped_mode_boundary_values("phi_j", wj)
    clamp = {k: v for k, v in values.items() if k.name.endswith("_{0}")}
    tips = {k: v for k, v in values.items() if k not in clamp}
    bracket = sp.expand(identity.subs(clamp).subs(tips))
    return ModeOrthogonality(
        mass_product=mass_product, identity=sp.factor_terms(identity.subs(clamp)), bracket=bracket
    )


def check_mode_orthogonality() -> CheckResult:
    """Check orthogonality of clamped modes w.r.t. the mass operator with payload terms.

    Returns
    -------
    CheckResult
    """
    o = clamped_mode_orthogonality()
    ok = is_zero(o.bracket)
    wi, wj = sp.symbols("omega_i omega_j", positive=True)
    return CheckResult(
        id="clamped_mode_orthogonality",
        equations=(1, 3, 4, 5),
        status=verdict(ok, False),
        statement=(r"(\omega_i^2-\omega_j^2)\left(" + _tex(o.mass_product) + r"\right) = 0"),
        result=r"(\omega_i^2-\omega_j^2)\langle\phi_i,\phi_j\rangle_M = "
        + _tex(o.identity)
        + r" = "
        + _tex(o.bracket),
        correction=None if ok else r"\text{not orthogonal}",
        note=(
            "Derived, not printed in the paper (it is implied by the modal model). The interior "
            "integral is replaced by its exact by-parts antiderivative; the clamp and the derived "
            f"tip conditions make the boundary terms vanish: {ok}."
        ),
    )


_TABLE_CLAMPED = {  # published clamped-free values (Blevins; Laura et al. 1974)
    (0.0, 0.0): (1.8751, 4.6941, 7.8548),
    (1.0, 0.0): (1.2479, 4.0311),
}
_TABLE_PINNED_FREE = (3.9266, 7.0686)  # chi = mu = eta = 0: tan(lambda) = tanh(lambda)
_TABLE_RTOL = 1e-4


def _hand_clamped() -> sp.Expr:
    s, c, sh, ch = sp.sin(lam), sp.cos(lam), sp.sinh(lam), sp.cosh(lam)
    return (
        1
        + c * ch
        + mu * lam * (c * sh - s * ch)
        - eta * lam**3 * (s * ch + c * sh)
        + mu * eta * lam**4 * (1 - c * ch)
    )


def check_clamped_frequency_equation() -> CheckResult:
    """Check the derived clamped frequency equation against published tables.

    Returns
    -------
    CheckResult
        ``holds`` when every tabulated root is reproduced within ``rtol = 1e-4``.
    """
    fe = clamped_frequency_equation()
    rows = []
    ok = True
    for (m, e), ref in _TABLE_CLAMPED.items():
        got = clamped_eigenvalues(m, e, len(ref))
        good = all(abs(g - r) <= _TABLE_RTOL * r for g, r in zip(got, ref, strict=True))
        ok = ok and good
        rows.append(f"mu={m}, eta={e}: " + ", ".join(f"{g:.5f}" for g in got) + f" (table {ref})")
    return CheckResult(
        id="clamped_frequency_equation",
        equations=(1, 3, 4, 5),
        status=verdict(ok, False),
        statement=r"\det B(\lambda;\mu,\eta) = 0 \text{ (clamped hub, payload } M_p, J_p)",
        result=sp.latex(sp.collect(fe.expression, [mu, eta])) + " = 0",
        correction=None if ok else r"\text{table mismatch}",
        note="Roots vs published clamped-free tables (rtol 1e-4): " + "; ".join(rows),
    )


def check_free_hub_frequency_equation() -> CheckResult:
    """Check the free-hub frequency equation: chi -> infinity limit and pinned-free roots.

    Returns
    -------
    CheckResult
    """
    fe = free_hub_frequency_equation()
    clamped = clamped_frequency_equation().expression
    limit_ok = is_zero(sp.expand(fe.expression).coeff(chi) - lam**3 * clamped)
    got = free_hub_eigenvalues(0.0, 0.0, 0.0, len(_TABLE_PINNED_FREE))
    roots_ok = all(abs(g - r) <= _TABLE_RTOL * r for g, r in zip(got, _TABLE_PINNED_FREE, strict=True))
    ok = limit_ok and roots_ok
    status = verdict(ok, False)
    return CheckResult(
        id="free_hub_frequency_equation",
        equations=(1, 2, 3, 4, 5),
        status=status,
        statement=r"\det B(\lambda;\chi,\mu,\eta) = 0 \text{ (free hub of inertia } J_h)",
        result=sp.latex(sp.collect(fe.expression, [chi, mu, eta])) + " = 0",
        correction=None if status != FAILS else r"\text{limit or table mismatch}",
        note=(
            f"Coefficient of chi equals lambda^3 times the clamped expression: {limit_ok} "
            f"(chi -> infinity recovers the clamped hub). chi=mu=eta=0 roots "
            + ", ".join(f"{g:.5f}" for g in got)
            + f" vs pinned-free table {_TABLE_PINNED_FREE}: {roots_ok}."
        ),
    )
