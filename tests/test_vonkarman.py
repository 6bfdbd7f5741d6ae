"""Von Kármán theory: the covariance formula against the Hankel transform of the PSD."""

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.special import j0

from suite.optics.vonkarman import phase_covariance, phase_psd, phase_variance, structure_function


@pytest.mark.parametrize("r", [0.0, 0.1, 1.0, 4.0, 20.0])
def test_covariance_is_hankel_transform_of_psd(r):
    r0, L0 = 0.15, 30.0
    edges = np.r_[0.0, np.logspace(-4, 3, 120)]
    integrand = lambda f: 2 * np.pi * f * phase_psd(f, r0, L0) * j0(2 * np.pi * f * r)
    numeric = sum(quad(integrand, a, b, limit=200)[0] for a, b in zip(edges[:-1], edges[1:]))
    assert phase_covariance(r, r0, L0) == pytest.approx(numeric, rel=1e-4)


def test_structure_function_tends_to_kolmogorov_at_small_separation():
    # D(r) → 6.88 (r/r0)^{5/3} for r ≪ L0
    r0, r = 0.15, 0.01
    assert structure_function(r, r0, 1e6) == pytest.approx(6.88 * (r / r0) ** (5 / 3), rel=0.01)


def test_structure_function_saturates_at_twice_the_variance():
    assert structure_function(1e4, 0.15, 30.0) == pytest.approx(2 * phase_variance(0.15, 30.0), rel=1e-6)
