"""One sample of the digital loop (flexdesign.sampling): the order of its blocks, on symbols and on
the rows of a linear model alike."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from flexdesign.sampling import controller_sample, delay_line, law_update, loop_sample

TOL = 1e-12


@pytest.mark.parametrize("delay", [0, 1, 2, 3])
def test_a_voltage_computed_at_k_is_applied_at_k_plus_delay(delay):
    line = np.zeros((delay, 1))
    applied = []
    for k in range(8):
        out, line = delay_line(np.array([[float(k + 1)]]), line, delay=delay, cat=np.vstack)
        applied.append(float(out[0, 0]))
        assert line.shape == (delay, 1)
    assert applied == [0.0] * delay + [float(k + 1) for k in range(8 - delay)]


def test_law_update_is_forward_euler_or_the_update_itself():
    assert law_update(2.0, 3.0, period=1e-3, discrete=False) == pytest.approx(2.003, abs=TOL)
    assert law_update(2.0, 3.0, period=1e-3, discrete=True) == 3.0


def _sample(values, blocks, *, delay, discrete, cat, plant_input=None):
    """One sample with linear blocks on ``values`` (xp, xs, xc, xd, u)."""
    xp, xs, xc, xd, u = values
    ap, bp, cy, sa, sb, sc, sd, ac, bc, cc, dc = blocks

    def controller(y, z):
        cs = controller_sample(y, z[1], z[0], z[2],
                               sensors=lambda y_, s: (sc @ s + sd @ y_, sa @ s + sb @ y_),
                               law=lambda m, x: (cc @ x + dc @ m, ac @ x + bc @ m, None),
                               period=1e-3, discrete=discrete, delay=delay, cat=cat)
        return cat([cs.sensors_next, cs.law_next, cs.line_next]), cs.applied, None

    xp_next, z_next, applied, _ = loop_sample(
        xp, (xs, xc, xd), measure=lambda x: cy @ x,
        controller=controller, hold=lambda x, v: ap @ x + bp @ v,
        plant_input=u if plant_input else None)
    return cat([xp_next, z_next]), applied


@pytest.mark.parametrize("delay, discrete, broken", [(0, False, True), (1, False, True),
                                                     (2, True, False), (3, False, False)])
def test_rows_of_a_linear_model_are_the_jacobian_of_the_same_sample_on_symbols(
        delay, discrete, broken):
    rng = np.random.default_rng(delay)
    npl, ny = 3, 2
    blocks = (rng.normal(size=(npl, npl)), rng.normal(size=(npl, 1)), rng.normal(size=(ny, npl)),
              rng.normal(size=(2, 2)), rng.normal(size=(2, ny)), rng.normal(size=(ny, 2)),
              rng.normal(size=(ny, ny)), rng.normal(size=(2, 2)), rng.normal(size=(2, ny)),
              rng.normal(size=(1, 2)), rng.normal(size=(1, ny)))
    n = npl + 2 + 2 + delay
    # on the rows of the linear model: each signal the matrix of its dependence on [X; u]
    rows = np.eye(n + 1)
    cuts = [0, npl, npl + 2, npl + 4, n, n + 1]
    values = [rows[i:j] for i, j in zip(cuts[:-1], cuts[1:], strict=True)]
    nxt, applied = _sample(values, blocks, delay=delay, discrete=discrete, cat=np.vstack,
                              plant_input=broken)
    # on CasADi symbols, then differentiated
    X, u = ca.SX.sym("X", n), ca.SX.sym("u")
    sym = [X[i:j] for i, j in zip(cuts[:-2], cuts[1:-1], strict=True)] + [u]
    blocks_dm = tuple(ca.DM(b) for b in blocks)
    nxt_s, applied_s = _sample(sym, blocks_dm, delay=delay, discrete=discrete,
                               cat=lambda v: ca.vertcat(*v), plant_input=broken)
    assert nxt_s.shape == (n, 1) and applied_s.shape == (1, 1)
    jac = ca.Function("sample_jacobian", [X, u], [ca.jacobian(nxt_s, ca.vertcat(X, u)),
                                                  ca.jacobian(applied_s, ca.vertcat(X, u))])
    j_next, j_applied = (np.array(v) for v in jac(np.zeros(n), 0.0))
    np.testing.assert_allclose(nxt, j_next, atol=TOL)
    np.testing.assert_allclose(applied, j_applied, atol=TOL)
    # the delay line's last row is what the loop applies; without delay the law's voltage
    if delay:
        assert np.array_equal(applied, rows[n - 1:n])
    # the loop broken at the plant input: the plant is driven by u, not by the applied voltage
    assert (nxt[:npl, n] != 0).any() == broken
