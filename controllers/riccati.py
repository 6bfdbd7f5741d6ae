"""Batched discrete algebraic Riccati equation by the structure-preserving doubling algorithm.

Solves X = Aᵀ X A − Aᵀ X B (R + Bᵀ X B)⁻¹ Bᵀ X A + Q for a stack of small systems at
once (one per KL mode and loop). Why not ``control.dare``/``dlqe`` mode by mode: one
Python call per mode; for the 67 modes of ``ci`` it took 172 ms with scipy 1.17 and 49 ms
with slycot 0.7.1 against 2.7 ms here (docs/DEPENDENCIES.md). Doubling (Chu et al. 2005)
converges quadratically for stabilisable, detectable systems; ``tests/test_lqg.py`` checks
it against ``control.dare``/``control.dlqe`` (an AR(2) root at the stability margin with a
process/noise ratio of 1.3e-4 included) and against filterpy.
"""

import numpy as np

from suite.errors import AobenchError

__all__ = ["solve_dare", "lq_gain", "kalman_gain"]


def solve_dare(a, b, q, r, max_iterations: int = 80, tol: float = 1e-13) -> np.ndarray:
    """X (N, n, n) for A (N, n, n), B (N, n, m), Q (N, n, n) ⪰ 0, R (N, m, m) ≻ 0."""
    a, b, q, r = (np.asarray(x, dtype=float) for x in (a, b, q, r))
    eye = np.eye(a.shape[-1])
    ak = a.copy()
    gk = b @ np.linalg.solve(r, np.swapaxes(b, -1, -2))  # B R⁻¹ Bᵀ
    hk = q.copy()
    for _ in range(max_iterations):
        w = eye + gk @ hk
        w_a = np.linalg.solve(w, ak)  # (I + G H)⁻¹ A
        w_g = np.linalg.solve(w, gk)
        h_next = hk + np.swapaxes(ak, -1, -2) @ hk @ w_a
        gk = gk + ak @ w_g @ np.swapaxes(ak, -1, -2)
        ak = ak @ w_a
        step = np.abs(h_next - hk).max(axis=(-2, -1)) / np.maximum(np.abs(h_next).max(axis=(-2, -1)), 1e-300)
        hk = h_next
        if (step < tol).all():
            break
    else:
        raise AobenchError(f"Riccati doubling did not converge in {max_iterations} iterations "
                           f"(worst relative step {step.max():.2e}): is the system stabilisable?")
    return 0.5 * (hk + np.swapaxes(hk, -1, -2))


def lq_gain(a, b, q, r) -> np.ndarray:
    """State-feedback gains K (N, m, n): u = −K x minimises Σ xᵀQx + uᵀRu."""
    x = solve_dare(a, b, q, r)
    bt = np.swapaxes(b, -1, -2)
    return np.linalg.solve(r + bt @ x @ b, bt @ x @ a)


def kalman_gain(a, h, q, r) -> tuple[np.ndarray, np.ndarray]:
    """Steady-state filter gains M (N, n, p) and prior covariances P (N, n, n).

    x̂_{t|t} = x̂_{t|t−1} + M (z_t − H x̂_{t|t−1}) for x_{t+1} = A x_t + w (cov Q),
    z_t = H x_t + v (cov R); P solves the dual (filter) Riccati equation.
    """
    at, ht = np.swapaxes(a, -1, -2), np.swapaxes(h, -1, -2)
    p = solve_dare(at, ht, q, r)
    m = p @ ht @ np.linalg.inv(h @ p @ ht + r)
    return m, p
