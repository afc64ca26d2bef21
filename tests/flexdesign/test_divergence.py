"""The divergence rule of the simulation: a signal beyond its bound, or not finite, stops the run at
its first bad sample, naming the signal; at the bound itself the run goes on."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexdesign.errors import SimulationDiverged
from flexdesign.params import load_preset
from flexdesign.simulate import BOUNDS, check_bounds, simulate

T = np.arange(10) * 1e-3


def signals(**changes) -> dict[str, np.ndarray]:
    out = {name: np.zeros(T.size) for name in BOUNDS}
    for name, (index, value) in changes.items():
        out[name][index] = value
    return out


@pytest.mark.parametrize("name", sorted(BOUNDS))
def test_at_the_bound_the_run_goes_on_and_beyond_it_diverges(name):
    bound = BOUNDS[name]
    check_bounds(T, signals(**{name: (4, bound)}))
    check_bounds(T, signals(**{name: (4, -bound)}))
    with pytest.raises(SimulationDiverged, match=rf"t = 0\.0040 s: {name} = .* \(\|{name}\| > ") as info:
        check_bounds(T, signals(**{name: (4, math.nextafter(bound, math.inf))}))
    assert info.value.time == T[4] and info.value.signal == name
    with pytest.raises(SimulationDiverged, match=f"{name} = nan \\(is not finite\\)"):
        check_bounds(T, signals(**{name: (7, math.nan)}))


def test_the_first_bad_sample_decides_which_signal_is_named():
    with pytest.raises(SimulationDiverged) as info:
        check_bounds(T, signals(u=(6, math.inf), theta=(3, 2 * BOUNDS["theta"])))
    assert info.value.signal == "theta" and info.value.time == T[3]


def test_bounds_are_far_above_what_a_stable_run_reaches():
    """The limits sit orders of magnitude above the paper's 3 s run (no false alarms)."""
    run = simulate(load_preset(), duration=3.0)
    for name, bound in BOUNDS.items():
        assert np.max(np.abs(run[name])) < 1e-2 * bound, name
