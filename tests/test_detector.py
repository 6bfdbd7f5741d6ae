"""Detector noise: photon counts are Poisson (χ² against the pmf), read noise is Gaussian
(Kolmogorov–Smirnov against N(0, σ²)), and a seed gives the same counts however the pixels
are split across threads."""

from concurrent.futures import ThreadPoolExecutor
import math

import numpy as np
import pytest
import torch
from scipy import stats

from suite.optics import detector
from suite.optics.counts import draw_counts
from suite.optics.detector import DetectorNoise

SHAPE = (8, 412, 10, 10)  # eight paper-size frames, 329 600 pixels


def _chi2_pvalue(counts: np.ndarray, rate: float) -> float:
    """χ² goodness of fit of integer ``counts`` to Poisson(rate): bins of expected ≥ 20, the
    tails lumped into the end bins."""
    n = counts.size
    lo, hi = int(stats.poisson.ppf(1e-4, rate)), int(stats.poisson.isf(1e-4, rate))
    ks = np.arange(lo, hi + 1)
    expected = n * stats.poisson.pmf(ks, rate)
    expected[0] += n * stats.poisson.cdf(lo - 1, rate)
    expected[-1] += n * stats.poisson.sf(hi, rate)
    observed = np.bincount(np.clip(counts.astype(np.int64), lo, hi) - lo, minlength=ks.size)
    keep = expected >= 20  # merge the thin bins into their neighbours towards the centre
    edges = np.cumsum(keep) - 1
    edges[edges < 0] = 0
    obs = np.bincount(edges, observed).astype(float)
    exp = np.bincount(edges, expected)
    return float(stats.chisquare(obs, exp * obs.sum() / exp.sum()).pvalue)


@pytest.mark.parametrize("rate", [0.05, 0.7, 3.0, 9.99, 10.0, 10.5, 35.0, 1e3, 2e5])
def test_photon_counts_follow_the_poisson_pmf(rate):
    """Both branches of the sampler (inversion below 10, PTRS from 10 on) and their seam."""
    counts = draw_counts(np.full(400_000, rate), key=12345, first=0)
    assert np.array_equal(counts, np.round(counts)) and counts.min() >= 0
    assert _chi2_pvalue(counts, rate) > 1e-4


@pytest.mark.parametrize("rate", [0.7, 9.99, 35.0, 2e5])
def test_the_pmf_test_rejects_a_sampler_off_by_a_small_factor(rate):
    """Power: the same χ² rejects counts whose mean is 2 % (0.7 % at 2·10⁵) off the rate."""
    off = 1.007 if rate > 1e4 else 1.02
    counts = draw_counts(np.full(400_000, rate * off), key=12345, first=0)
    assert _chi2_pvalue(counts, rate) < 1e-6


def test_counts_are_zero_for_a_dark_pixel_and_keep_the_dtype():
    images = torch.zeros(2, 3, 4, 4)
    assert torch.equal(DetectorNoise(0.0, torch.Generator().manual_seed(0))(images), images)
    out = DetectorNoise(0.0, torch.Generator().manual_seed(0))(torch.full((5,), 3.0, dtype=torch.float64))
    assert out.dtype == torch.float64


def test_read_noise_is_gaussian_with_the_stated_sigma():
    e = DetectorNoise(5.0, torch.Generator().manual_seed(2), photon_noise=False)(torch.zeros(SHAPE))
    assert stats.kstest(e.reshape(-1).double().numpy(), "norm", args=(0.0, 5.0)).pvalue > 1e-4
    assert stats.kstest(e.reshape(-1).double().numpy(), "norm", args=(0.0, 5.1)).pvalue < 1e-6  # power: 2 % in σ


def test_photon_plus_read_noise_has_the_summed_variance():
    rate, sigma = 4.0, 3.0
    c = DetectorNoise(sigma, torch.Generator().manual_seed(4))(torch.full(SHAPE, rate)).double()
    n = c.numel()
    assert abs(c.mean().item() - rate) < 5 * math.sqrt((rate + sigma ** 2) / n)
    assert c.var().item() == pytest.approx(rate + sigma ** 2, rel=0.01)


def test_counts_do_not_depend_on_the_thread_split(monkeypatch):
    images = torch.rand((1, 412, 10, 10), generator=torch.Generator().manual_seed(0)) * 30.0
    draws = []
    for workers, blocks in ((1, 1), (2, 4), (3, 7)):
        monkeypatch.setattr(detector, "_pool", ThreadPoolExecutor(workers))
        monkeypatch.setattr(detector, "PIXEL_BLOCKS", blocks)
        draws.append(DetectorNoise(5.0, torch.Generator().manual_seed(3))(images))
    assert torch.equal(draws[0], draws[1]) and torch.equal(draws[0], draws[2])


def test_a_seed_fixes_the_stream_and_each_frame_draws_new_counts():
    images = torch.full((1, 412, 10, 10), 7.0)
    a, b = DetectorNoise(5.0, torch.Generator().manual_seed(3)), DetectorNoise(5.0, torch.Generator().manual_seed(3))
    first, second = a(images), a(images)
    assert torch.equal(first, b(images)) and torch.equal(second, b(images))
    assert not torch.equal(first, second)
    assert not torch.equal(first, DetectorNoise(5.0, torch.Generator().manual_seed(4))(images))
    # successive frames are uncorrelated: the counter moves on, it does not repeat
    assert abs(np.corrcoef(first.reshape(-1).numpy(), second.reshape(-1).numpy())[0, 1]) < 0.02
