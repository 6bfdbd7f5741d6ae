"""Detector noise: photon counts are Poisson, read noise is Gaussian, and the parallel
photon-noise streams give the same counts on any number of cores."""

from concurrent.futures import ThreadPoolExecutor
import math

import pytest
import torch

from suite.optics import detector
from suite.optics.detector import POISSON_STREAMS, DetectorNoise

SHAPE = (8, 412, 10, 10)  # eight paper-size frames, 329 600 pixels


@pytest.mark.parametrize("rate", [0.3, 4.0, 60.0, 2e4])
def test_photon_counts_have_poisson_mean_variance_and_zeros(rate):
    counts = DetectorNoise(0.0, torch.Generator().manual_seed(1))(torch.full(SHAPE, rate))
    n = counts.numel()
    assert torch.equal(counts, counts.round()) and counts.min().item() >= 0
    assert abs(counts.mean().item() - rate) < 5 * math.sqrt(rate / n)
    var_sd = math.sqrt((rate + 2 * rate ** 2) / n)  # sd of a Poisson sample variance
    assert abs(counts.var().item() - rate) < 5 * var_sd
    p0 = math.exp(-rate)
    assert abs((counts == 0).double().mean().item() - p0) < 5 * math.sqrt(p0 * (1 - p0) / n) + 1e-12


def test_read_noise_is_gaussian_with_the_stated_sigma():
    e = DetectorNoise(5.0, torch.Generator().manual_seed(2), photon_noise=False)(torch.zeros(SHAPE))
    assert abs(e.mean().item()) < 0.05
    assert e.std().item() == pytest.approx(5.0, rel=0.01)
    assert (e.abs() > 3 * 5.0).double().mean().item() == pytest.approx(0.0027, rel=0.1)


def test_photon_counts_do_not_depend_on_the_number_of_threads(monkeypatch):
    images = torch.full((1, 412, 10, 10), 7.0)
    draws = []
    for workers in (1, POISSON_STREAMS):
        monkeypatch.setattr(detector, "_pool", ThreadPoolExecutor(workers))
        draws.append(DetectorNoise(5.0, torch.Generator().manual_seed(3))(images))
    assert torch.equal(draws[0], draws[1])
    blocks = draws[0].reshape(-1).chunk(POISSON_STREAMS)
    assert not torch.equal(blocks[0], blocks[1])  # independent streams, not copies
