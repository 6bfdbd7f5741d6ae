"""Photon counts on the CPU: exact Poisson photo-electrons drawn by a compiled, counter-based
sampler.

Each pixel's random numbers are a pure function of (key, pixel counter, draw index): the
SplitMix64 finaliser of key + counter·γ (Steele, Lea & Flood 2014, the generator of Java's
``SplittableRandom``), so the counts do not depend on how the pixels are split across
threads, and a run is reproducible from its seed on any number of cores.

Poisson(λ), exact up to double-precision rounding:
- λ < 10: inversion by sequential search from 0 (one uniform per pixel);
- λ ≥ 10: Hörmann's transformed rejection with squeeze, PTRS (Hörmann 1993, Insurance:
  Mathematics and Economics 12, 39; the algorithm of numpy's ``random_poisson_ptrs``).
``tests/test_detector.py`` checks the counts against the Poisson pmf (χ² at several means).
"""

import math

import numpy as np
from numba import njit

__all__ = ["DRAWS_PER_PIXEL", "draw_counts"]

#: uniforms reserved per pixel and call: slot 0 inversion, then 2 a PTRS trial (63 trials; PTRS
#: accepts ≥ 89 % of trials at λ ≥ 10, so a pixel that rejected all 63 and kept its last
#: candidate has probability < 10⁻⁶⁰)
DRAWS_PER_PIXEL = 128
_GAMMA = np.uint64(0x9E3779B97F4A7C15)
_M1, _M2 = np.uint64(0xBF58476D1CE4E5B9), np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)
_TWO53 = 1.0 / 9007199254740992.0
_INVERSE = 1.0 / np.arange(1, 257, dtype=np.float64)  # 1/k of the inversion's pmf recursion


@njit(inline="always", error_model="numpy")
def _uniform(key, counter):
    """U[0, 1) with 53 random bits: SplitMix64 of key + counter·γ."""
    z = key + counter * _GAMMA
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    z = z ^ (z >> _S31)
    return float(z >> _S11) * _TWO53


@njit(inline="always", error_model="numpy")
def _poisson(lam, key, base):
    if lam <= 0.0:
        return 0.0
    if lam < 10.0:  # inversion
        u = _uniform(key, base)
        p = math.exp(-lam)
        cdf, k = p, 0
        while u > cdf and p > 0.0 and k < 255:  # p or the table run out only past a tail < 10⁻²⁰⁰
            p *= lam * _INVERSE[k]
            k += 1
            cdf += p
        return float(k)
    slam, loglam = math.sqrt(lam), math.log(lam)
    b = 0.931 + 2.53 * slam
    a = -0.059 + 0.02483 * b
    inv_alpha = 1.1239 + 1.1328 / (b - 3.4)
    vr = 0.9277 - 3.6224 / (b - 2.0)
    k = 0.0
    for trial in range(1, DRAWS_PER_PIXEL - 1, 2):
        u = _uniform(key, base + np.uint64(trial)) - 0.5
        v = _uniform(key, base + np.uint64(trial + 1))
        us = 0.5 - abs(u)
        k = math.floor((2.0 * a / us + b) * u + lam + 0.43)
        if us >= 0.07 and v <= vr:
            return k
        if k < 0.0 or (us < 0.013 and v > us):
            continue
        if math.log(v) + math.log(inv_alpha) - math.log(a / (us * us) + b) <= -lam + k * loglam - math.lgamma(k + 1.0):
            return k
    return k


@njit(nogil=True, cache=True, error_model="numpy")
def _draw(lam, out, key, first):
    """out[i] = Poisson(lam[i]), pixel i of the call at counter first + i."""
    for i in range(lam.shape[0]):
        out[i] = _poisson(float(lam[i]), key, (first + np.uint64(i)) * np.uint64(DRAWS_PER_PIXEL))


def draw_counts(lam: np.ndarray, key: int, first: int, out: np.ndarray | None = None) -> np.ndarray:
    """Poisson counts of mean images ``lam`` (1-D, float32 or float64, photons), pixel i drawn at
    counter ``first + i`` of stream ``key``; same dtype. Releases the GIL."""
    out = np.empty_like(lam) if out is None else out
    _draw(lam, out, np.uint64(key), np.uint64(first))
    return out
