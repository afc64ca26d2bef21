"""Beam model: frequency equations against published tables, modes, calibration, convergence."""

import numpy as np
import pytest

from flexdesign import beam
from flexdesign.errors import CalibrationError
from flexdesign.frequencies import natural_frequencies
from flexdesign.params import load_preset

TABLE_RTOL = 5e-5  # published tables give 5 significant digits


def test_clamped_free_without_tip_mass_matches_published_eigenvalues():
    np.testing.assert_allclose(beam.eigenvalues(3, mu=0.0), [1.8751, 4.6941, 7.8548],
                               rtol=TABLE_RTOL)


def test_clamped_with_unit_tip_mass_ratio_matches_published_eigenvalues():
    np.testing.assert_allclose(beam.eigenvalues(2, mu=1.0), [1.2479, 4.0311], rtol=TABLE_RTOL)


def test_infinite_tip_mass_tends_to_clamped_pinned():
    # M_p -> infinity pins the tip: the second root tends to the clamped-pinned 3.9266
    lam = beam.eigenvalues(2, mu=1e6)
    assert lam[1] == pytest.approx(3.9266, rel=1e-4)


def test_clamped_modes_are_mass_orthonormal_with_tip_terms():
    mu, eta = 2.0, 0.05
    sh = beam.modal_shapes(5, mu=mu, eta=eta)
    x, w = np.polynomial.legendre.leggauss(400)
    xi, w = 0.5 * (x + 1), 0.5 * w
    psi = np.array([beam.evaluate_mode(l, c, xi) for l, c in zip(sh.lam, sh.coefficients, strict=True)])
    tip = np.array([beam.evaluate_mode(l, c, 1.0) for l, c in zip(sh.lam, sh.coefficients, strict=True)])
    slope = np.array([beam.evaluate_mode(l, c, 1.0, 1) for l, c in zip(sh.lam, sh.coefficients, strict=True)])
    gram = (psi * w) @ psi.T + mu * np.outer(tip, tip) + eta * np.outer(slope, slope)
    np.testing.assert_allclose(gram, np.eye(5), atol=1e-9)


def test_root_curvature_identity_psi2_equals_lam4_times_coupling():
    sh = beam.modal_shapes(6, mu=2.28, eta=0.01)
    np.testing.assert_allclose(sh.root_curvature, sh.lam**4 * sh.coupling, rtol=1e-8)


def test_free_hub_model_frequencies_converge_to_exact():
    mu, chi = 2.28, 2.98
    exact = beam.eigenvalues(3, mu=mu, hub="free", chi=chi)
    errors = []
    for n in (3, 4, 6, 8):
        model = beam.assumed_modes_frequencies(beam.modal_shapes(n, mu=mu), chi=chi)[:3]
        assert np.all(model >= exact * (1 - 1e-12)), "Rayleigh-Ritz bounds from above"
        errors.append(np.max(np.abs(model / exact - 1)))
    assert all(b < a for a, b in zip(errors[:-1], errors[1:], strict=True))
    assert errors[-1] < 1e-7


def test_free_hub_with_huge_hub_inertia_tends_to_clamped():
    lam_free = beam.eigenvalues(2, mu=1.0, hub="free", chi=1e9)
    np.testing.assert_allclose(lam_free, beam.eigenvalues(2, mu=1.0), rtol=1e-6)


def test_calibration_reproduces_reported_frequencies():
    p = load_preset()
    cal = beam.calibrate(2.5, 36.2, stiffness_per_mass=p.link.stiffness_per_mass, EI=p.plant.EI)
    np.testing.assert_allclose(cal.frequencies_hz, (2.5, 36.2), rtol=1e-10)
    # round trip: independent evaluation of the calibrated link's clamped frequencies
    lam = beam.eigenvalues(2, mu=cal.mu)
    f = lam**2 * np.sqrt(p.link.stiffness_per_mass) / cal.length**2 / (2 * np.pi)
    np.testing.assert_allclose(f, (2.5, 36.2), rtol=1e-10)
    assert cal.tip_mass == pytest.approx(cal.mu * cal.rho * cal.length)
    assert cal.rho == pytest.approx(p.plant.EI / p.link.stiffness_per_mass)


def test_calibration_with_tip_rotary_inertia_and_user_frequencies():
    cal = beam.calibrate(3.0, 40.0, stiffness_per_mass=2.5, EI=6.5, J_p=0.002)
    eta = 0.002 / (cal.rho * cal.length**3)
    lam = beam.eigenvalues(2, mu=cal.mu, eta=eta)
    f = lam**2 * np.sqrt(2.5) / cal.length**2 / (2 * np.pi)
    np.testing.assert_allclose(f, (3.0, 40.0), rtol=1e-9)


def test_calibration_rejects_unreachable_ratio():
    # a tip mass can only raise f2/f1 above the bare-beam ratio 6.27
    with pytest.raises(CalibrationError, match="not reachable"):
        beam.calibrate(2.5, 10.0, stiffness_per_mass=2.5, EI=6.5)


def test_natural_frequencies_of_preset():
    nf = natural_frequencies(load_preset(), modes=3)
    np.testing.assert_allclose(nf.clamped_exact[:2], (2.5, 36.2), rtol=1e-9)
    np.testing.assert_allclose(nf.free_model, nf.free_exact, rtol=1e-5)
    assert nf.free_exact[0] > nf.clamped_exact[0]
