"""Modal reconstructor C = B (D B)⁺ with KL-mode truncation, and the projector P = B B⁺."""

import numpy as np

__all__ = ["choose_modes", "reconstructor", "projector"]


def _condition(a: np.ndarray) -> float:
    s = np.linalg.svd(a, compute_uv=False)
    return float(s[0] / s[-1]) if s[-1] > 0 else float("inf")


def choose_modes(d: np.ndarray, b: np.ndarray, max_condition: float) -> int:
    """Largest k with cond(D·B[:, :k]) ≤ ``max_condition`` (bisection; cond grows with k)."""
    lo, hi = 1, b.shape[1]
    db = d @ b
    if _condition(db) <= max_condition:
        return hi
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (mid, hi) if _condition(db[:, :mid]) <= max_condition else (lo, mid)
    return lo


def reconstructor(d: np.ndarray, b: np.ndarray):
    """C (n_act, n_slopes) = B (D B)⁺ and cond(D B), for D (n_slopes, n_act), B (n_act, k)."""
    db = d @ b
    return b @ np.linalg.pinv(db), _condition(db)


def projector(b: np.ndarray) -> np.ndarray:
    """P = B B⁺ (n_act, n_act): projects a command onto the span of the controlled modes."""
    return b @ np.linalg.pinv(b)
