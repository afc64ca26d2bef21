"""The numeric beam model against the SymPy derivation (frequency equations, assumed modes)."""

import numpy as np
import pytest

from derivation import beam as theory
from flexdesign import beam

CASES = [(0.0, 0.0), (1.0, 0.0), (2.2803, 0.0), (2.0, 0.05)]


@pytest.mark.parametrize(("mu", "eta"), CASES)
def test_clamped_roots_agree_with_the_derived_frequency_equation(mu, eta):
    np.testing.assert_allclose(beam.eigenvalues(4, mu=mu, eta=eta),
                               theory.clamped_eigenvalues(mu, eta, 4), rtol=1e-9)


@pytest.mark.parametrize(("chi", "mu", "eta"), [(2.976, 2.2803, 0.0), (0.5, 1.0, 0.02)])
def test_free_hub_roots_agree_with_the_derived_frequency_equation(chi, mu, eta):
    np.testing.assert_allclose(beam.eigenvalues(4, mu=mu, eta=eta, hub="free", chi=chi),
                               theory.free_hub_eigenvalues(chi, mu, eta, 4), rtol=1e-9)
