# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # 1. The flexible link: energy rate, tip conditions, frequency equations
#
# This notebook re-derives the beam part of Erfanian & Kabganian (2009) with
# `flexdesign.derivation.beam` and `flexdesign.derivation.assumed_modes`. Equation numbers refer to the paper.
#
# * PDE (1): $EI\,w'''' + \rho(x\ddot\theta + \ddot w) = 0$, hub (2):
#   $J_h\ddot\theta - EI w''_0 + F = \tau$, clamp (3): $w = w' = 0$ at $x = 0$.
# * Printed tip conditions (4)-(5) — which we are going to test, not trust.

# %%
import sympy as sp
from IPython.display import Math, display

from flexdesign.derivation import assumed_modes, beam
from flexdesign.derivation.calculus import field_as_symbols, integrate_by_parts


def show(expr, prefix=""):
    """Render an expression with w(x,t), theta(t) shown as dotted/primed symbols."""
    display(Math(prefix + sp.latex(field_as_symbols(expr, beam.w, beam.x, beam.t))))


# %% [markdown]
# ## Link energy (11) and its rate (12)
# The energy density and the payload part (evaluated at $x = l$):

# %%
density, tip = beam.link_energy()
show(density, r"e(x,t) = ")
show(tip, r"E_{tip} = ")

# %% [markdown]
# Differentiating under the integral gives the integrand of (12). The printed first term reads
# $EI\dot w''\dot w''$; the derivative of $\tfrac12 EI w''^2$ is $EI w''\dot w''$:

# %%
d = beam.derive_link_energy_rate()
show(sp.factor_terms(d.rate_integrand), r"\partial_t e = ")
show(beam.printed_energy_rate_integrand(), r"\text{printed (12): } ")
print(beam.check_link_energy_rate().status)

# %% [markdown]
# ## Integration by parts
# `integrate_by_parts(u, v, n, x)` returns $F, R$ with $u\,\partial_x^n v = \partial_x F + R$,
# and *checks* it by differentiation. The stiffness term, twice by parts:

# %%
w_xx = sp.diff(beam.w, beam.x, 2)
F1, R1 = integrate_by_parts(beam.EI * w_xx, sp.diff(beam.w, beam.t), 2, beam.x)
show(F1, r"F_1 = ")
show(R1, r"R_1 = ")

# %% [markdown]
# With (1) the interior integrand collapses to $-EI\,x\dot\theta\,w''''$, which is integrated by
# parts four times with zero remainder. After the clamp (3) only tip values remain. Writing the
# tip velocities through the payload's absolute velocities $v_T = l\dot\theta + \dot w_l$ and
# $v_R = \dot\theta + \dot w'_l$:

# %%
show(d.boundary_terms, r"\dot E_L + EI w''_0\dot\theta = ")

# %% [markdown]
# (13) claims this is zero for every motion. With the printed (4)-(5) it is not:

# %%
for eq in beam.printed_tip_conditions():
    show(eq, r"\text{printed: } ")
show(d.boundary_terms_printed, r"\text{left over: } ")

# %% [markdown]
# Requiring both coefficients (of $v_T$ and $v_R$) to vanish and *solving* for $w''_l, w'''_l$
# gives the tip conditions that make (13) true — (4)-(5) with $w''$ and $w'''$ exchanged:

# %%
for eq in d.tip_conditions:
    show(eq, r"\text{derived: } ")
show(d.boundary_terms_corrected, r"\text{left over: } ")
r = beam.check_tip_boundary_conditions()
print(r.status)

# %% [markdown]
# ## Frequency equations
# Clamped hub ($\theta \equiv 0$), $\lambda = \beta l$, $\mu = M_p/(\rho l)$,
# $\eta = J_p/(\rho l^3)$; rows from (3) and the derived tip conditions:

# %%
fe = beam.clamped_frequency_equation()
display(Math(sp.latex(fe.boundary_matrix)))
display(Math(sp.latex(sp.collect(fe.expression, [beam.mu, beam.eta])) + "= 0"))

# %% [markdown]
# Roots against the published clamped-free tables (Blevins; Laura et al.):

# %%
for m, e, table in [(0.0, 0.0, (1.8751, 4.6941, 7.8548)), (1.0, 0.0, (1.2479, 4.0311))]:
    roots = beam.clamped_eigenvalues(m, e, len(table))
    print(f"mu={m}, eta={e}:", ", ".join(f"{v:.5f}" for v in roots), " table:", table)

# %% [markdown]
# Free (pinned, unactuated) hub with inertia $\chi = J_h/(\rho l^3)$. The coefficient of $\chi$
# is $\lambda^3$ times the clamped expression, so $\chi \to \infty$ recovers the clamped hub;
# $\chi = 0$ is the pinned-free beam ($\tan\lambda = \tanh\lambda$):

# %%
ff = beam.free_hub_frequency_equation()
display(Math(sp.latex(sp.collect(ff.expression, [beam.chi])) + "= 0"))
print("pinned-free:", beam.free_hub_eigenvalues(0.0, 0.0, 0.0, 3))
print("chi = 10:   ", beam.free_hub_eigenvalues(10.0, 0.0, 0.0, 3))

# %% [markdown]
# ## Mode shapes and orthogonality
# $\phi(\xi) = \cosh\lambda\xi - \cos\lambda\xi - \sigma(\sinh\lambda\xi - \sin\lambda\xi)$:

# %%
shape = beam.clamped_mode_shape()
display(Math(r"\sigma = " + sp.latex(shape.sigma)))

# %% [markdown]
# Orthogonality with respect to the mass operator *including the payload terms*: the interior
# integral is replaced by its exact by-parts antiderivative and the clamp plus the derived tip
# conditions cancel everything.

# %%
o = beam.clamped_mode_orthogonality()
display(Math(r"\langle\phi_i,\phi_j\rangle_M = " + sp.latex(o.mass_product)))
display(Math(r"(\omega_i^2-\omega_j^2)\langle\phi_i,\phi_j\rangle_M = " + sp.latex(o.identity)))
display(Math(r"\text{after BCs: } " + sp.latex(o.bracket)))

# %% [markdown]
# ## Assumed modes (Lagrange)
# $w = \sum_i\phi_i(x)q_i(t)$; two modes:

# %%
am = assumed_modes.derive_assumed_modes(2)
display(Math(r"M = " + sp.latex(am.mass_matrix)))
display(Math(r"K = " + sp.latex(am.stiffness_matrix)))
display(Math(r"w''(0,t) = " + sp.latex(am.root_curvature)))

# %% [markdown]
# For clamped eigenmodes, $EI\phi_i''(0) = +\omega_i^2 c_i$ and $K_{ij} = \omega_j^2 M_{ij}$
# (residuals reduced to boundary values):

# %%
ident = assumed_modes.clamped_modal_identities()
print(ident)
result = assumed_modes.check_modal_identities()
print(result.status)

# %% [markdown]
# Every check returns a result that shows itself: its verdict, the paper's statement, what was
# derived and how.

# %%
result
