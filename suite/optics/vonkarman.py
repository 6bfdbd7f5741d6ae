"""Von Kármán turbulence statistics (theory, float64 numpy).

All functions work in phase radians at the wavelength where ``r0`` is defined;
multiply by (λ/2π)² to get OPD in m².
"""

import numpy as np
from scipy.special import gamma, kv

__all__ = ["phase_psd", "phase_covariance", "structure_function", "phase_variance"]

# 0.0229 ≈ (24/5 Γ(6/5))^{5/6} Γ(11/6)² / (2 π^{11/3}) (Noll/Fried constant).
_PSD_CONST = (24.0 / 5.0 * gamma(6.0 / 5.0)) ** (5.0 / 6.0) * gamma(11.0 / 6.0) ** 2 / (2.0 * np.pi ** (11.0 / 3.0))
_COV_CONST = (24.0 / 5.0 * gamma(6.0 / 5.0)) ** (5.0 / 6.0) * gamma(11.0 / 6.0) / (2.0 ** (5.0 / 6.0) * np.pi ** (8.0 / 3.0))


def phase_psd(f, r0: float, L0: float):
    """Phase power spectral density W(f) in rad² m² at spatial frequency ``f`` (cycles/m)."""
    f = np.asarray(f, dtype=np.float64)
    return _PSD_CONST * r0 ** (-5.0 / 3.0) * (f ** 2 + L0 ** -2) ** (-11.0 / 6.0)


def phase_variance(r0: float, L0: float) -> float:
    """Total (unfiltered) phase variance in rad², finite for a finite outer scale ``L0``."""
    return _COV_CONST * (L0 / r0) ** (5.0 / 3.0) * gamma(5.0 / 6.0) / 2.0 ** (1.0 / 6.0)


def phase_covariance(r, r0: float, L0: float):
    """Phase covariance C(r) in rad² at separation ``r`` (m), any array shape."""
    r = np.asarray(r, dtype=np.float64)
    u = 2.0 * np.pi * np.maximum(r, 1e-12) / L0
    cov = _COV_CONST * (L0 / r0) ** (5.0 / 3.0) * u ** (5.0 / 6.0) * kv(5.0 / 6.0, u)
    return np.where(r < 1e-10, phase_variance(r0, L0), cov)


def structure_function(r, r0: float, L0: float):
    """Phase structure function D(r) = 2 (C(0) − C(r)) in rad²."""
    return 2.0 * (phase_variance(r0, L0) - phase_covariance(r, r0, L0))
