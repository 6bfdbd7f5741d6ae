"""Loop metrics against theory: residual rms and Maréchal on a known residual, the
instability detector, the paper's reward."""

import math

import numpy as np
import pytest
import torch

from _plant import quiet_plant
from suite.metrics import find_instability, marechal_strehl, voltage_reward


def test_residual_rms_and_marechal_on_a_known_residual():
    """A sinusoidal OPD of amplitude a has rms a/√2; Maréchal ≈ the PSF peak ratio."""
    p = quiet_plant()
    n, x = p.pupil.n, torch.as_tensor(p.pupil.coords, dtype=torch.float32)
    a = 30e-9
    opd = (a * torch.sin(2 * math.pi * 3 * x / p.pupil.diameter))[None, None, :].expand(1, n, n) * p._mask_f
    rms = p.rms(opd).item()
    assert rms == pytest.approx(a / math.sqrt(2), rel=0.02)
    lam = 1.65e-6
    field = p._mask_f.double() * torch.exp(1j * 2 * math.pi / lam * opd[0].double())
    peak = lambda f: (torch.fft.fft2(f, s=(4 * n, 4 * n)).abs() ** 2).max().item()
    psf_strehl = peak(field) / peak(p._mask_f.double().to(torch.complex128))
    assert marechal_strehl(np.array([rms]), lam) == pytest.approx(psf_strehl, rel=0.005)
    assert marechal_strehl(np.array([rms]), lam) == pytest.approx(math.exp(-(2 * math.pi * rms / lam) ** 2))


def test_instability_detector():
    ol = np.full((2, 300), 600e-9)
    good = np.full(300, 100e-9)
    bad = good.copy()
    bad[200:] = 400e-9
    frames = find_instability(np.stack([good, bad]), ol, 0.5, 50, start=100)
    assert frames[0] == -1 and 200 <= frames[1] <= 250


def test_the_voltage_reward_is_minus_the_squared_residual_voltages_summed_over_the_actuators():
    """−‖r‖² against a float64 sum, for actuator vectors (B, n_act) and for the same
    voltages laid out as images zero off the actuators (B, H, W), summed over (−2, −1)."""
    g = torch.Generator().manual_seed(0)
    r = torch.randn(3, 69, generator=g) * 1e-7
    expected = -(r.double().numpy() ** 2).sum(1)
    np.testing.assert_allclose(voltage_reward(r).numpy(), expected, rtol=1e-5)
    images = torch.zeros(3, 10, 10)
    index = torch.randperm(100, generator=g)[:69]
    images.view(3, -1)[:, index] = r
    np.testing.assert_allclose(voltage_reward(images, dim=(-2, -1)).numpy(), expected, rtol=1e-5)
