"""The ring-down fit: known damped sinusoids back, a second mode and noise tolerated, bad records
refused."""

import math

import numpy as np
import pytest

from flexdesign.errors import ParameterError
from flexdesign.ringdown import fit_ringdown


def _mode(t, f, zeta, amplitude, phase):
    omega = 2 * math.pi * f
    return amplitude * np.exp(-zeta * omega * t) * np.cos(omega * math.sqrt(1 - zeta**2) * t + phase)


@pytest.mark.parametrize("f, zeta", [(2.5, 0.01), (3.4, 0.15), (1.5, 0.0), (12.0, 0.3), (2.0, -0.02)])
def test_a_damped_sinusoid_is_found(f, zeta):  # zeta < 0: it grows
    t = np.arange(0.0, 1.0, 1e-3)
    # three records with their own starts, amplitudes and phases, one of them shorter
    records = [(t + 3.0, _mode(t, f, zeta, 1.0, 0.3)), (t + 6.0, _mode(t, f, zeta, 0.4, 2.0)),
               (t[:700] + 9.0, _mode(t[:700], f, zeta, 2.0, -1.0))]
    fit = fit_ringdown(records)
    assert fit.frequency_hz == pytest.approx(f, rel=1e-9)
    assert fit.damping == pytest.approx(zeta, abs=1e-9)
    np.testing.assert_allclose(fit.amplitudes, [1.0, 0.4, 2.0], rtol=1e-8)
    assert fit.residual_ratio < 1e-9 and fit.records == 3


def test_a_second_mode_and_noise_are_left_in_the_residual():
    """The link's case: 2.5 Hz, zeta 0.01 at the tip, its 36.2 Hz mode a hundredth of it, and
    noise; 2.5 periods per record."""
    rng = np.random.default_rng(7)
    t = np.arange(0.0, 1.0, 1e-3)
    records = []
    for k in range(4):
        y = _mode(t, 2.5, 0.01, 1e-3, k) + _mode(t, 36.2, 0.01, 1e-5, 2 * k)
        records.append((t + 3.0 * k, y + rng.normal(0.0, 1e-6, t.size)))
    fit = fit_ringdown(records)
    assert fit.frequency_hz == pytest.approx(2.5, abs=1e-4)
    assert fit.damping == pytest.approx(0.01, abs=1e-4)
    assert 1e-3 < fit.residual_ratio < 0.03  # the 36 Hz mode and the noise, ~1.4 % of the RMS


def test_the_records_amplitude_does_not_matter():
    t = np.arange(0.0, 2.0, 1e-3)
    small = fit_ringdown([(t, _mode(t, 2.5, 0.02, 1e-9, 0.5))])
    large = fit_ringdown([(t, _mode(t, 2.5, 0.02, 1e3, 0.5))])
    assert small.frequency_hz == pytest.approx(large.frequency_hz, rel=1e-10)
    assert small.damping == pytest.approx(large.damping, rel=1e-8)


@pytest.mark.parametrize("records, message", [
    ([], "give at least one record"),
    ([(np.arange(5.0), np.zeros(5))], "record 0: needs at least 8 samples"),
    ([(np.arange(10.0), np.zeros(9))], "record 0: needs at least 8 samples of t and y of the same"),
    ([(np.r_[0.0, 2.0, 1.0, np.arange(3.0, 10.0)], np.ones(10))], "record 0: times must increase"),
    ([(np.arange(10.0), np.r_[np.nan, np.ones(9)])], "values be finite"),
    ([(np.arange(0.0, 1.0, 1e-3), np.zeros(1000))], "all zero"),
    ([(np.arange(0.0, 0.2, 1e-3), _mode(np.arange(0.0, 0.2, 1e-3), 2.0, 0.01, 1.0, 0.0))],
     "under 1 period"),
])
def test_bad_records_are_refused(records, message):
    with pytest.raises(ParameterError, match=message):
        fit_ringdown(records)
