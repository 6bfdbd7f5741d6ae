"""Identification of per-mode AR(2) turbulence models, stable by construction.

Model of one KL mode seen through POL telemetry: z_t = φ_t + n_t, with
φ_t = a1·φ_{t−1} + a2·φ_{t−2} + ν_t (process variance q) and white measurement noise
n_t (variance r). The autocovariance c_k of z obeys c_k = a1·c_{k−1} + a2·c_{k−2} for
k ≥ 3 free of the noise, and for k = 1, 2 with c0 replaced by the noise-free variance
c0_φ. (a1, a2) come from lags 1 … L by least squares, for all modes at once as one cvxpy
problem constrained to the AR(2) stability triangle shrunk to roots of modulus ≤
``radius`` (a convex polytope: |a2| ≤ ρ², a2 ± ρ·a1 ≤ ρ²), alternating with the
closed-form c0_φ; then r = c0 − c0_φ and q follows from the AR(2) stationary variance.
"""

from dataclasses import dataclass

import cvxpy as cp
import numpy as np

from suite.errors import AobenchError

__all__ = ["AR2Model", "autocovariance", "fit_stable_ar2", "identify_ar2", "spectral_radius"]


@dataclass
class AR2Model:
    """Per-mode AR(2)+noise models, arrays of shape (N,) (a: (N, 2))."""

    a: np.ndarray
    process_var: np.ndarray
    noise_var: np.ndarray


def autocovariance(z: np.ndarray, max_lag: int) -> np.ndarray:
    """Biased autocovariance c_k, k = 0 … max_lag, of z (T, N) → (max_lag + 1, N)."""
    z = z - z.mean(axis=0)
    t = z.shape[0]
    return np.stack([(z[k:] * z[:t - k]).sum(axis=0) / t for k in range(max_lag + 1)])


def spectral_radius(a: np.ndarray) -> np.ndarray:
    """Largest root modulus of z² − a1·z − a2 for each row of a (N, 2)."""
    disc = (a[:, 0] ** 2 + 4 * a[:, 1]).astype(complex)
    roots = np.stack([(a[:, 0] + np.sqrt(disc)) / 2, (a[:, 0] - np.sqrt(disc)) / 2])
    return np.abs(roots).max(axis=0)


def fit_stable_ar2(c: np.ndarray, c0_phi: np.ndarray | None = None, radius: float = 0.999) -> np.ndarray:
    """(a1, a2) per mode (N, 2) from autocovariances c (L + 1, N), L ≥ 4, stable by constraint.

    Minimises Σ_modes Σ_k (c_k − a1·c'_{k−1} − a2·c'_{k−2})² / c0², where c' is c with the
    lag-0 value replaced by the noise-free variance ``c0_phi``, over k = 1 … L, or over the
    noise-free equations k = 3 … L only when ``c0_phi`` is None; subject to every model's
    roots lying within ``radius``.
    """
    if c.shape[0] < 5:
        raise AobenchError(f"fit_stable_ar2 needs lags up to ≥ 4, got {c.shape[0] - 1}")
    scale = np.where(c[0] > 0, c[0], 1.0)
    cn = c / scale
    full = np.concatenate([cn[1:2], cn[:1] if c0_phi is None else (c0_phi / scale)[None], cn[1:]])  # lags −1 … L
    first = 2 if c0_phi is None else 0
    target, lag1, lag2 = full[2 + first:].T, full[1 + first:-1].T, full[first:-2].T  # (N, L − first)
    a = cp.Variable((c.shape[1], 2))
    resid = target - cp.multiply(a[:, 0:1], lag1) - cp.multiply(a[:, 1:2], lag2)
    rho = radius
    cons = [a[:, 1] <= rho ** 2, a[:, 1] >= -rho ** 2,
            a[:, 1] + rho * a[:, 0] <= rho ** 2, a[:, 1] - rho * a[:, 0] <= rho ** 2]
    prob = cp.Problem(cp.Minimize(cp.sum_squares(resid)), cons)
    prob.solve(solver=cp.CLARABEL)
    if a.value is None or prob.status not in ("optimal", "optimal_inaccurate"):
        raise AobenchError(f"AR(2) identification failed: solver status {prob.status}")
    out = a.value
    # solver tolerance may sit a hair outside the polytope: shrink onto it
    r = spectral_radius(out)
    over = r > radius
    if over.any():
        s = radius / r[over]
        out[over] = out[over] * np.stack([s, s * s], axis=1)
    return out


def identify_ar2(z: np.ndarray, max_lag: int = 10, radius: float = 0.999, iterations: int = 4,
                 floor: float = 1e-9) -> AR2Model:
    """AR(2)+white-noise model of each column of POL telemetry z (T, N).

    Starts from the noise-free equations (k ≥ 3), then alternates the closed-form c0_φ of
    the lag-1 and lag-2 equations at fixed (a1, a2) with the constrained fit of (a1, a2)
    on all equations at fixed c0_φ.
    Variances are floored at ``floor`` × the column's variance.
    """
    c = autocovariance(z, max_lag)
    tiny = floor * np.where(c[0] > 0, c[0], 1.0)
    c0_phi = None
    for _ in range(iterations):
        a = fit_stable_ar2(c, c0_phi, radius)
        a1, a2 = a[:, 0], a[:, 1]
        # c1 = a1·c0φ + a2·c1 and c2 = a1·c1 + a2·c0φ, solved for c0φ
        den = np.maximum(a1 ** 2 + a2 ** 2, 1e-12)
        c0_phi = (a1 * c[1] * (1 - a2) + a2 * (c[2] - a1 * c[1])) / den
        c0_phi = np.clip(c0_phi, tiny, np.maximum(c[0], tiny))
    noise = np.maximum(c[0] - c0_phi, tiny)
    # stationary variance of AR(2): c0 = q (1 − a2) / ((1 + a2)((1 − a2)² − a1²))
    q = c0_phi * (1 + a2) * ((1 - a2) ** 2 - a1 ** 2) / (1 - a2)
    return AR2Model(a, np.maximum(q, tiny), noise)
