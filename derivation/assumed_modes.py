r"""Assumed-modes (Lagrange) equations of hub + flexible link + payload.

With :math:`w(x, t) = \sum_{i=1}^N \phi_i(x) q_i(t)` and generalised coordinates
:math:`(\theta, q_1, \dots, q_N)`, the kinetic and potential energies are

.. math::

    T = \tfrac12 J_h\dot\theta^2 + \tfrac12\int_0^l\rho(x\dot\theta + \dot w)^2dx
        + \tfrac12 M_p(l\dot\theta + \dot w_l)^2 + \tfrac12 J_p(\dot\theta + \dot w'_l)^2,
    \qquad
    V = \tfrac12\int_0^l EI\,w''^2dx

(horizontal arm, no gravity, linear model as in the paper; the kinetic part matches (11)). The
generalised force of the joint torque and friction is :math:`(\tau - F)\delta\theta`, cf. (2).
Lagrange's equations give :math:`M\ddot{\mathbf q} + K\mathbf q = \mathbf f`.

Also derived: for clamped eigenmodes, :math:`EI\phi_i''(0) = \omega_i^2 c_i` and
:math:`K_{ij} = \omega_j^2 M_{ij}` (flexible block), the identities the numeric modal model uses.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import sympy as sp

from flexdesign.derivation.beam import (
    EI,
    J_h,
    J_p,
    M_p,
    clamped_mode_boundary_values,
    evaluate_mode_at,
    l,
    mode_symbol,
    rho,
    x,
)
from flexdesign.derivation.calculus import integrate_by_parts, is_zero
from flexdesign.derivation.errors import DerivationError, ParameterError
from flexdesign.derivation.result import CheckResult, verdict

__all__ = [
    "AssumedModesModel",
    "ModalIdentities",
    "derive_assumed_modes",
    "clamped_modal_identities",
    "check_modal_identities",
    "tau",
    "F",
]

tau, F = sp.symbols("tau F", real=True)


@dataclass(frozen=True)
class AssumedModesModel:
    r"""Linear equations of motion :math:`M\ddot{\mathbf q} + K\mathbf q = \mathbf f`.

    Attributes
    ----------
    coordinates : tuple of sympy.Symbol
        :math:`(\theta, q_1, \dots, q_N)`.
    velocities, accelerations : tuple of sympy.Symbol
        Their first and second time derivatives (as plain symbols).
    modes : tuple of sympy.Expr
        Admissible functions :math:`\phi_i(x)` (undefined, clamped at the hub).
    kinetic_energy, potential_energy : sympy.Expr
        :math:`T` and :math:`V`, integrals left unevaluated where they involve :math:`\phi_i`.
    mass_matrix : sympy.Matrix
        :math:`(N+1)\times(N+1)`, :math:`M_{\theta\theta} = J_h + \rho l^3/3 + M_p l^2 + J_p`,
        :math:`M_{\theta i} = c_i`,
        :math:`M_{ij} = \int\rho\phi_i\phi_j + M_p\phi_i(l)\phi_j(l) + J_p\phi_i'(l)\phi_j'(l)`.
    stiffness_matrix : sympy.Matrix
        :math:`K_{ij} = \int EI\phi_i''\phi_j''`, zero row/column for :math:`\theta`.
    coupling_vector : sympy.Matrix
        :math:`c_i = \int_0^l\rho x\phi_i\,dx + M_p l\phi_i(l) + J_p\phi_i'(l)` (N x 1).
    root_curvature : sympy.Expr
        :math:`w''(0, t) = \sum_i \phi_i''(0) q_i`.
    forcing : sympy.Matrix
        Generalised forces :math:`(\tau - F, 0, \dots, 0)^T`.
    equations : sympy.Matrix
        Lagrange's equations :math:`\frac{d}{dt}\partial_{\dot q}L - \partial_q L - f`, which
        equal ``mass_matrix * acc + stiffness_matrix * q - forcing`` (checked on construction).
    """

    coordinates: tuple[sp.Symbol, ...]
    velocities: tuple[sp.Symbol, ...]
    accelerations: tuple[sp.Symbol, ...]
    modes: tuple[sp.Expr, ...]
    kinetic_energy: sp.Expr
    potential_energy: sp.Expr
    mass_matrix: sp.Matrix
    stiffness_matrix: sp.Matrix
    coupling_vector: sp.Matrix
    root_curvature: sp.Expr
    forcing: sp.Matrix
    equations: sp.Matrix


def _integral_quadratic(integrand: sp.Expr, variables: tuple[sp.Symbol, ...]) -> sp.Expr:
    """Integrate a quadratic form in ``variables`` over (0, l) coefficient by coefficient."""
    poly = sp.Poly(sp.expand(integrand), *variables)
    total = sp.Integer(0)
    for monom, coeff in poly.terms():
        term = sp.Mul(*[v**k for v, k in zip(variables, monom, strict=True)])
        if coeff.has(sp.Function):
            const, rest = coeff.as_independent(x, as_Add=False)
            total += term * const * sp.Integral(rest, (x, 0, l))
        else:
            total += term * sp.integrate(coeff, (x, 0, l))
    return total


@lru_cache(maxsize=8)  # a constant table, derived per n (theory: no flexdesign.cache)
def derive_assumed_modes(n: int) -> AssumedModesModel:
    r"""Derive the assumed-modes model with ``n`` admissible functions.

    Parameters
    ----------
    n : int
        Number of modes, 1 <= n <= 6.

    Returns
    -------
    AssumedModesModel

    Raises
    ------
    ParameterError
        If ``n`` is not an integer in 1..6.
    DerivationError
        If the Lagrange equations are not of the form M acc + K q - f.
    """
    if not isinstance(n, int) or isinstance(n, bool) or not 1 <= n <= 6:
        raise ParameterError(f"n (number of modes) must be an integer in 1..6, got {n!r}")
    th = sp.Symbol("theta", real=True)
    qs = sp.symbols(f"q_1:{n + 1}", real=True)
    coords = (th, *qs)
    vel = tuple(sp.Symbol(r"\dot{" + str(c) + "}", real=True) for c in coords)
    acc = tuple(sp.Symbol(r"\ddot{" + str(c) + "}", real=True) for c in coords)
    phis = tuple(sp.Function(f"phi_{i}", real=True)(x) for i in range(1, n + 1))
    w_dot = sum((p * v for p, v in zip(phis, vel[1:], strict=True)), sp.Integer(0))
    w = sum((p * q for p, q in zip(phis, qs, strict=True)), sp.Integer(0))
    th_dot = vel[0]

    def at_l(expr: sp.Expr) -> sp.Expr:
        return evaluate_mode_at(expr, phis, l, "l")

    T = (
        J_h * th_dot**2 / 2
        + _integral_quadratic(rho * (x * th_dot + w_dot) ** 2 / 2, vel)
        + at_l(M_p * (x * th_dot + w_dot) ** 2 / 2)
        + at_l(J_p * (th_dot + sp.diff(w_dot, x)) ** 2 / 2)
    )
    V = _integral_quadratic(EI * sp.diff(w, x, 2) ** 2 / 2, qs)
    forcing = sp.Matrix([tau - F] + [0] * n)

    # Lagrange: d/dt(dL/dv) - dL/dq = f, with d/dt by the chain rule over (q, v).
    L = T - V
    eqs = []
    for k in range(n + 1):
        p = sp.diff(L, vel[k])
        dp_dt = sum(
            (sp.diff(p, c) * v + sp.diff(p, v) * a for c, v, a in zip(coords, vel, acc, strict=True)),
            sp.Integer(0),
        )
        eqs.append(sp.expand(dp_dt - sp.diff(L, coords[k]) - forcing[k]))
    equations = sp.Matrix(eqs)
    mass = sp.hessian(T, vel)
    stiffness = sp.hessian(V, coords)
    if not all(
        is_zero(e) for e in equations - (mass * sp.Matrix(acc) + stiffness * sp.Matrix(coords) - forcing)
    ):
        raise DerivationError("Lagrange equations are not of the form M acc + K q - f")
    coupling = sp.Matrix(mass[0, 1:]).T
    root_curvature = sum(
        (
            evaluate_mode_at(sp.diff(p, x, 2), phis, sp.Integer(0), "0") * q
            for p, q in zip(phis, qs, strict=True)
        ),
        sp.Integer(0),
    )
    return AssumedModesModel(
        coordinates=coords,
        velocities=vel,
        accelerations=acc,
        modes=phis,
        kinetic_energy=T,
        potential_energy=V,
        mass_matrix=mass,
        stiffness_matrix=stiffness,
        coupling_vector=coupling,
        root_curvature=root_curvature,
        forcing=forcing,
        equations=equations,
    )


@dataclass(frozen=True)
class ModalIdentities:
    r"""Identities satisfied by clamped eigenmodes (from (1), (3) and the derived tip conditions).

    Attributes
    ----------
    root_curvature_residual : sympy.Expr
        :math:`\omega_i^2 c_i - EI\phi_i''(0)` reduced to boundary values: zero, i.e.
        :math:`EI\phi_i''(0) = +\omega_i^2 c_i`.
    stiffness_residual : sympy.Expr
        :math:`K_{ij} - \omega_j^2 M_{ij}` reduced to boundary values: zero.
    """

    root_curvature_residual: sp.Expr
    stiffness_residual: sp.Expr


@lru_cache(maxsize=1)  # a constant table, derived once (theory: no flexdesign.cache)
def clamped_modal_identities() -> ModalIdentities:
    r"""Derive :math:`EI\phi_i''(0) = \omega_i^2 c_i` and :math:`K_{ij} = \omega_j^2 M_{ij}`.

    Integrals are removed by exact integration by parts with the eigen-ODE
    :math:`EI\phi'''' = \rho\omega^2\phi`:
    :math:`\omega_i^2\int\rho x\phi_i = \int EI x\phi_i'''' = [EI(x\phi_i''' - \phi_i'')]_0^l` and
    :math:`\int EI\phi_i''\phi_j'' = [EI(\phi_j''\phi_i' - \phi_j'''\phi_i)]_0^l +
    \omega_j^2\int\rho\phi_i\phi_j`.

    Returns
    -------
    ModalIdentities
    """
    wi, wj = sp.symbols("omega_i omega_j", positive=True)
    phi_i = sp.Function("phi_i", real=True)(x)
    phi_j = sp.Function("phi_j", real=True)(x)
    values = clamped_mode_boundary_values("phi_i", wi) | clamped_mode_boundary_values("phi_j", wj)
    sym = mode_symbol

    def boundary(F_: sp.Expr) -> sp.Expr:
        return evaluate_mode_at(F_, (phi_i, phi_j), l, "l") - evaluate_mode_at(
            F_, (phi_i, phi_j), sp.Integer(0), "0"
        )

    # omega_i^2 * int rho x phi_i = int EI x phi_i''''  (eigen-ODE), by parts 4 times
    F1, R1 = integrate_by_parts(EI * x, phi_i, 4, x)
    if not is_zero(R1):
        raise DerivationError("remainder of int x phi'''' is non-zero")
    c_i_times_w2 = boundary(F1) + wi**2 * (M_p * l * sym("phi_i", 0, "l") + J_p * sym("phi_i", 1, "l"))
    rc_residual = sp.expand((c_i_times_w2 - EI * sym("phi_i", 2, "0")).subs(values))

    # K_ij = int EI phi_j'' phi_i'' = [F2] + int EI phi_j'''' phi_i = [F2] + omega_j^2 int rho phi_i phi_j
    F2, R2 = integrate_by_parts(EI * sp.diff(phi_j, x, 2), phi_i, 2, x)
    if not is_zero(R2 - EI * sp.diff(phi_j, x, 4) * phi_i):
        raise DerivationError("remainder of int phi_i'' phi_j'' is not EI phi_j'''' phi_i")
    tip_mass = M_p * sym("phi_i", 0, "l") * sym("phi_j", 0, "l") + J_p * sym("phi_i", 1, "l") * sym(
        "phi_j", 1, "l"
    )
    k_minus_wm = boundary(F2) - wj**2 * tip_mass  # the interior omega_j^2 int rho phi_i phi_j cancels
    st_residual = sp.expand(k_minus_wm.subs(values))
    return ModalIdentities(root_curvature_residual=rc_residual, stiffness_residual=st_residual)


def check_modal_identities() -> CheckResult:
    r"""Check :math:`EI\phi_i''(0) = \omega_i^2 c_i` and :math:`K_{ij} = \omega_j^2 M_{ij}`.

    Returns
    -------
    CheckResult
    """
    ident = clamped_modal_identities()
    rc_ok = is_zero(ident.root_curvature_residual)
    st_ok = is_zero(ident.stiffness_residual)
    ok = rc_ok and st_ok
    stmt = (
        r"EI\phi_i''(0) = \omega_i^2 c_i,\ c_i = \int_0^l\rho x\phi_i\,dx + M_p l\phi_i(l) + "
        r"J_p\phi_i'(l);\quad K_{ij} = \omega_j^2 M_{ij}"
    )
    return CheckResult(
        id="clamped_modal_identities",
        equations=(1, 2, 3, 4, 5),
        status=verdict(ok, False),
        statement=stmt,
        result=(
            r"\omega_i^2 c_i - EI\phi_i''(0) = "
            + sp.latex(ident.root_curvature_residual)
            + r",\quad K_{ij} - \omega_j^2 M_{ij} = "
            + sp.latex(ident.stiffness_residual)
        ),
        correction=None if ok else r"\text{identity fails}",
        note=(
            "Derived (not printed in the paper): with clamped eigenmodes the hub reaction "
            f"EI w''(0) = sum omega_i^2 c_i q_i (sign +): {rc_ok}; the stiffness matrix is "
            f"diagonal in the mass-orthogonal modes, K = diag(omega_i^2) M: {st_ok}."
        ),
    )
