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
# # 2. Machine check of the stability proof (14)-(42)
#
# Uses `flexdesign.derivation.controller` and `flexdesign.derivation.smoothing`. All signals are SymPy functions of
# $t$; every verdict below is computed.

# %%
import sympy as sp
from IPython.display import Math, display

from flexdesign.derivation import controller as c
from flexdesign.derivation import report, smoothing
from flexdesign.derivation.calculus import time_signals_as_symbols


def show(expr, prefix=""):
    display(Math(prefix + sp.latex(time_signals_as_symbols(expr))))


sig = c.controller_signals()

# %% [markdown]
# ## Sliding surface (15), reference signals (17)-(18), sliding dynamics (19)-(21)

# %%
show(sig.s, r"s = ")
show(sig.theta_r_ddot, r"\ddot\theta_r^{(18)} = ")
for check in (c.check_reference_acceleration, c.check_sliding_dynamics):
    r = check()
    print(r.id, "->", r.status, "|", r.note)

# %% [markdown]
# ## Lyapunov functional (26) and its derivative
# $V$ is differentiated with (13) $\dot E_L = -EI w''_0\dot\theta$ (proved in notebook 1 with the
# corrected tip conditions), the filter (24), the closed loop (2)+(22) and a *general* adaptation
# law $\dot{\hat{\mathbf p}} = \sigma\Gamma\mathbf y s$.

# %%
show(c.lyapunov_function(), r"V = ")
for check in (c.check_lyapunov_derivative_27, c.check_closed_loop_28, c.check_identity_29):
    r = check()
    print(r.id, "->", r.status)

# %% [markdown]
# ## Which adaptation sign cancels the parameter-error terms?
# $\dot V$ is affine in each $\tilde p_i$; setting every coefficient to zero and solving for
# $\sigma$:

# %%
rate = c.derive_lyapunov_rate()
display(Math(r"\sigma = " + sp.latex(rate.sigma_solution)))
for check in (c.check_adaptation_law_23, c.check_adaptation_laws_31_33):
    r = check()
    print(r.id, "->", r.status, "|", r.note)

# %% [markdown]
# So the printed (23) $\dot{\hat{\mathbf p}} = \Gamma s\mathbf y$ has the wrong sign; the
# component laws (31)-(33) have the right one.
#
# ## The exact rate and the bounds (34), (36)

# %%
r34 = c.check_bound_34()
display(Math(r34.result))
print(r34.status, "|", r34.note)
print(c.check_bound_36().status)

# %% [markdown]
# ## Is $\dot V \le 0$?
# The bound $-k_r|X|(s^2 - 1/k_r) - \dots$ is positive whenever $k_r s^2 < 1$ and $X \ne 0$.
# The exact $\dot V$ is positive at a consistent instantaneous state:

# %%
reg = c.bound_positive_region()
display(Math(r"\text{bound} > 0 \text{ for } s \in " + sp.latex(reg.s_interval)))
display(Math(r"\dot V\big|_{\text{state}} = " + sp.latex(reg.exact_at_state)))
r = c.check_asymptotic_conclusion()
print(r.status)
print(r.note)

# %% [markdown]
# ## Two small slips: Assertion 1 and the limit of (15)

# %%
for check in (c.check_assertion_1, c.check_integral_limit):
    r = check()
    print(r.id, "->", r.status)
    display(Math(r.result))

# %% [markdown]
# ## Smoothing inequality (37)
# With $s = \gamma x$: $|s| - s\tanh(s/\gamma) = \gamma\,g(|x|)$, $g(x) = x(1 - \tanh x)$.
# $g'(x)\cosh^2 x = h(x)$ is strictly decreasing, so the unique critical point is the global
# maximum:

# %%
sb = smoothing.smoothing_bound()
x = sp.Symbol("x", nonnegative=True)
display(Math(r"g'(x) = " + sp.latex(sb.g_prime)))
display(Math(r"h(x) = " + sp.latex(sb.h) + r",\quad h'(x) = " + sp.latex(sb.h_prime)))
display(Math(r"x^* = " + sp.latex(sb.x_star) + f" = {sb.x_star_numeric:.10f}"))
display(Math(r"\max g = " + sp.latex(sb.maximum) + f" = {sb.maximum_numeric:.12f}"))
print(smoothing.check_smoothing_constant_37().status)

# %% [markdown]
# ## (38)-(42)

# %%
for check in (
    smoothing.check_smoothed_bound_38,
    smoothing.check_smoothed_bound_39,
    smoothing.check_residual_set_40,
    smoothing.check_smoothed_regressor_42,
):
    r = check()
    print(r.id, "->", r.status)
    if r.correction:
        display(Math(r"\text{correction: } " + r.correction))

# %% [markdown]
# ## All checks
# The same list `flexdesign verify` writes to `proof_report.md` / `proof_report.json`:

# %%
proof = report.run_checks()
print("\n".join(report.summary_lines(proof)))

# %% [markdown]
# In a notebook the list shows itself: a verdict per check, then the table (the page
# `flexdesign verify` writes as `report.html` shows the same).

# %%
proof

# %% [markdown]
# ## The numeric check of the same law
# What the proof cannot settle, the check of `flexdesign check` does on the linearised loop: the
# paper's gains at N = 3 assumed modes, its verdict first, then each loop's margins.

# %%
from flexdesign.analysis.check import check_stability
from flexdesign.params import load_params

check_stability(load_params(), modes=3)
