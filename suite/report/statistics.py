"""Seed statistics by a maintained implementation: ``scipy.stats.bootstrap``.

``mean_interval(x)``: the mean over seeds and its 95 % BCa bootstrap interval (Efron 1987),
falling back to the percentile bootstrap where BCa is undefined (every resample equal);
fewer than 2 seeds have no interval, and fewer than :data:`FEW_SEEDS` are flagged (a
bootstrap of 3 values is nearly their range). ``paired_difference(a, b)``: a and b are one
metric of two controllers on the same seeds (same turbulence and noise streams), so the
seed-to-seed variation they share cancels in d_i = a_i − b_i: the interval of mean(d).
"""

import warnings

import numpy as np

__all__ = ["FEW_SEEDS", "mean_interval", "paired_difference", "verdict"]

FEW_SEEDS = 5


def paired_difference(a, b, level: float = 0.95, resamples: int = 9999, seed: int = 0) -> dict:
    """:func:`mean_interval` of a − b over paired seeds (a, b: (n,))."""
    return mean_interval(np.asarray(a, dtype=float) - np.asarray(b, dtype=float), level, resamples, seed)


def mean_interval(values, level: float = 0.95, resamples: int = 9999, seed: int = 0) -> dict:
    """{n, mean, lo, hi, few_seeds, method} of the mean of ``values`` (n,) over seeds; lo and
    hi None for n < 2; ``level`` is the two-sided confidence."""
    from scipy.stats import bootstrap
    d = np.asarray(values, dtype=float)
    out = {"n": int(d.size), "mean": float(d.mean()) if d.size else float("nan"), "lo": None, "hi": None,
           "few_seeds": d.size < FEW_SEEDS, "method": None}
    if d.size < 2:
        return out
    if np.ptp(d) == 0:  # every resample has the same mean: the interval is that value
        return {**out, "lo": out["mean"], "hi": out["mean"], "method": "constant"}
    for method in ("BCa", "percentile"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # scipy's DegenerateDataWarning: handled by the fallback
            ci = bootstrap((d,), np.mean, confidence_level=level, n_resamples=resamples, method=method,
                           rng=np.random.default_rng(seed)).confidence_interval
        if np.isfinite(ci.low) and np.isfinite(ci.high):
            return {**out, "lo": float(ci.low), "hi": float(ci.high), "method": method}
    return out


def verdict(diff: dict) -> str:
    """'better' / 'worse' when the interval excludes 0, else 'not distinguishable' (or 'one seed')."""
    if diff["lo"] is None:
        return "one seed: no interval"
    if diff["lo"] > 0:
        return "better"
    if diff["hi"] < 0:
        return "worse"
    return "not distinguishable"
