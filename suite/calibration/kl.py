"""Karhunen–Loève basis of the DM by double diagonalisation (Gendron & Léna 1994).

1. Geometric covariance of the piston-removed influence functions over the pupil,
   G = M_prᵀ M_pr / n_pix, restricted to commands Z whose surface has zero pupil mean and
   diagonalised: Q = Z U Λ^(−1/2) gives pupil-orthonormal, piston-free modes.
2. Von Kármán covariance of the coefficients in that basis, Qᵀ X Q with
   X_ij = ⟨M_pr,i , Cφ M_pr,j⟩ / n_pix², diagonalised and sorted by decreasing variance.
Cφ M is a convolution with the covariance function, done by FFT, so the (n_pix²)
phase covariance matrix is never formed.
"""

import numpy as np
from scipy.linalg import null_space

from ..optics.vonkarman import phase_covariance

__all__ = ["influence_functions", "covariance_kernel", "kl_basis"]


def influence_functions(gx: np.ndarray, gy: np.ndarray, active_index: np.ndarray) -> np.ndarray:
    """(n_act, n, n) float64 influence functions from the separable factors (n, n_side)."""
    n_side = gx.shape[1]
    iy, ix = np.divmod(active_index, n_side)
    return gy.T[iy][:, :, None] * gx.T[ix][:, None, :]


def covariance_kernel(n: int, pixel_m: float, layers) -> np.ndarray:
    """Circular (2n, 2n) phase-covariance kernel, lag 0 at [0, 0]; ``layers`` = [(fraction, L0)].

    Scaled for r0 = 1 m: only the shape matters for the KL basis.
    """
    lag = np.fft.fftfreq(2 * n, d=1.0 / (2 * n)) * pixel_m
    r = np.hypot(lag[:, None], lag[None, :])
    return sum(f * phase_covariance(r, 1.0, L0) for f, L0 in layers)


def kl_basis(functions: np.ndarray, mask: np.ndarray, kernel: np.ndarray, chunk: int = 32,
             rel_cutoff: float = 1e-6):
    """KL modes of the DM.

    Parameters
    ----------
    functions : (n_act, n, n) influence functions (m per m of command).
    mask : (n, n) bool pupil. kernel : (2n, 2n) from :func:`covariance_kernel`.

    Returns
    -------
    B (n_act, n_modes) float64: voltages of each mode, pupil rms 1 m per unit coefficient,
    sorted by decreasing turbulence variance; and those variances (n_modes,). The modes
    live in the commands whose surface has zero mean over the pupil, so none carries
    piston (piston is invisible to the WFS and would only cost stroke).
    """
    n_act, n, _ = functions.shape
    w = mask.astype(np.float64)
    n_pix = w.sum()
    mean = (functions * w).sum(axis=(1, 2)) / n_pix
    f_pr = (functions - mean[:, None, None]) * w  # piston removed, zero outside the pupil
    flat = f_pr.reshape(n_act, -1)
    z = null_space(mean[None, :])  # (n_act, n_act − 1): commands with zero surface mean
    g = z.T @ (flat @ flat.T / n_pix) @ z
    lam, u = np.linalg.eigh(g)
    keep = lam > rel_cutoff * lam.max()
    q = z @ u[:, keep] / np.sqrt(lam[keep])
    k_hat = np.fft.rfft2(kernel)
    x = np.empty((n_act, n_act))
    for s in range(0, n_act, chunk):
        conv = np.fft.irfft2(np.fft.rfft2(f_pr[s:s + chunk], s=(2 * n, 2 * n)) * k_hat, s=(2 * n, 2 * n))
        x[:, s:s + chunk] = flat @ conv[:, :n, :n].reshape(conv.shape[0], -1).T / n_pix ** 2
    cov = q.T @ (0.5 * (x + x.T)) @ q
    var, v = np.linalg.eigh(cov)
    order = np.argsort(var)[::-1]
    return q @ v[:, order], var[order]
