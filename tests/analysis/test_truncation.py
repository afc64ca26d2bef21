"""The N-mode loops are the N_top-mode loops without their last modes (truncation in force form)."""

from __future__ import annotations

import numpy as np
import pytest

from flexdesign.analysis.errors import AnalysisInputError
from flexdesign.analysis.linearize import discretise, linearise
from flexdesign.analysis.truncation import LoopFamily, loop_family, truncate
from flexdesign.closedloop import parameter_values
from flexdesign.params import load_params

PARAMS = load_params(None)
LUGRE = PARAMS.with_overrides({"friction": {"model": "lugre"}})
#: The drive's lag and the gauge's filter: plant states after the mechanical ones (and LuGre's z).
HARDWARE = LUGRE.with_overrides({"drive": {"tau_e": 1e-3, "u_max": 24.0},
                                 "sensors": {"gauge_filter_hz": 1000.0}})
#: Relative to the largest entry of each matrix: what rounding leaves of an exact identity.
RTOL = 1e-12


def _close(x, y) -> None:
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    assert x.shape == y.shape
    np.testing.assert_allclose(x, y, rtol=0, atol=RTOL * max(1.0, float(np.abs(y).max())))


def test_the_first_modes_do_not_depend_on_n():
    # the premise: the modal data of mode i are the same whatever N is
    small, large = parameter_values(PARAMS, modes=3), parameter_values(PARAMS, modes=8)
    modal = [k for k in small if k.startswith(("modal_", "zeta_"))]
    assert len(modal) > 10
    assert all(small[k] == large[k] for k in modal)


@pytest.mark.parametrize("params", [PARAMS, LUGRE, HARDWARE], ids=["static", "lugre", "drive"])
@pytest.mark.parametrize("point", ["dwell", "peak_velocity"])
@pytest.mark.parametrize("n", [1, 3, 6])
def test_the_n_mode_loops_are_the_truncated_n_plus_two_mode_loops(params, point, n):
    family = loop_family(params, point=point, top_modes=n + 2)
    loops = family.loops(n)
    model = linearise(params, point=point, modes=n)
    sampled = discretise(model)
    for got, ref, ref_closed in ((loops.continuous, model.loop, model.closed_loop),
                                 (loops.sampled, sampled.loop, sampled.closed_loop)):
        assert got.states == tuple(ref.state_labels)
        for x, y in zip(got.loop, (ref.A, ref.B, ref.C, ref.D), strict=True):
            _close(x, y)
        _close(got.closed_a, ref_closed.A)
        np.testing.assert_allclose(np.sort_complex(got.poles),
                                   np.sort_complex(np.linalg.eigvals(np.asarray(ref.A))),
                                   rtol=1e-9, atol=1e-9)
    assert loops.sampled.dt == sampled.period and loops.sampled.delay_samples == 1
    np.testing.assert_allclose(loops.modal_frequencies_hz, model.modal_frequencies_hz, rtol=1e-14)
    _close(loops.energy.mass, model.energy.mass)
    assert loops.energy.hub == model.energy.hub


@pytest.mark.parametrize("params", [PARAMS, HARDWARE], ids=["ideal", "drive"])
def test_the_truncated_linear_model_is_the_n_mode_linearisation(params):
    # what the check's lag margin searches: plant, loop (and closed loop) of N modes; the check's
    # family is linearised without the closed loop, which it does not read
    assert loop_family(params, point="dwell", top_modes=5).model.closed_loop is None
    family = LoopFamily(linearise(params, point="dwell", modes=5))
    got, ref = family.linear_model(3), linearise(params, point="dwell", modes=3)
    assert family.linear_model(3) is got and family.linear_model(5) is family.model
    assert got.modes == 3 and got.modal_frequencies_hz == pytest.approx(ref.modal_frequencies_hz)
    assert got.point.plant_state == pytest.approx(ref.point.plant_state, abs=1e-12)
    for name in ("plant", "loop", "closed_loop"):
        a, b = getattr(got, name), getattr(ref, name)
        assert list(a.state_labels) == list(b.state_labels), name
        for x, y in zip((a.A, a.B, a.C, a.D), (b.A, b.B, b.C, b.D), strict=True):
            _close(x, y)
    for x, y in zip((discretise(got).loop.A, discretise(got).loop.B),
                    (discretise(ref).loop.A, discretise(ref).loop.B), strict=True):
        _close(x, y)


def test_the_stuck_hub_does_not_truncate():
    # the stuck branch's hub row holds J_eff, a sum over the modes: truncation is not exact there,
    # which is why the check (sliding friction) is the only user of the family
    big = linearise(PARAMS, modes=5, friction="stuck")
    small = linearise(PARAMS, modes=3, friction="stuck")
    a, _, _ = truncate(np.asarray(big.plant.A), np.asarray(big.plant.B), np.asarray(big.plant.C),
                       top_modes=5, modes=3, mass=big.energy.mass)
    ref = np.asarray(small.plant.A)
    nonzero = np.abs(ref) > 0
    assert (np.abs(a - ref)[nonzero] / np.abs(ref)[nonzero]).max() > 1e-4


def test_truncation_checks_its_n():
    m = linearise(PARAMS, modes=3)
    with pytest.raises(AnalysisInputError, match="modes: must be in 1..3"):
        truncate(np.asarray(m.loop.A), np.asarray(m.loop.B), np.asarray(m.loop.C), top_modes=3,
                 modes=4, mass=m.energy.mass)
