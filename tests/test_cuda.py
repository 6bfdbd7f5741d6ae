"""The same code on CUDA: skipped without a GPU; `make gpu-check` runs them on a lent device.

``AOBENCH_TEST_DEVICE=cpu`` runs them on the CPU instead, to check the checks themselves
where no GPU is lent (the cross-device comparisons then compare the CPU with itself).
"""

import os

import pytest
import torch

from controllers.base import registry
from scenarios import load_scenario
from suite.calibration import calibrate
from suite.conformance import check_controller
from suite.plant import Plant
from suite.runner import run

DEVICE = os.environ.get("AOBENCH_TEST_DEVICE", "cuda")
pytestmark = pytest.mark.skipif(DEVICE == "cuda" and not torch.cuda.is_available(), reason="needs a CUDA device")


@pytest.mark.parametrize("profile", ["ci", "paper"])
def test_the_noise_free_wfs_and_the_dm_agree_with_the_cpu(profile):
    """The same OPD and command on both devices: slopes within 1e-4 px, DM surfaces within
    1e-4 of their peak (float32, other kernels and summation orders)."""
    s = load_scenario("mag0", profile)
    cpu, dev = Plant(s.plant, seed=0), Plant(s.plant, seed=0, device=DEVICE)
    cmd = 2e-7 * torch.randn(1, cpu.n_actuators, generator=torch.Generator().manual_seed(1))  # m
    opd = cpu.turbulence_opd()
    surface = cpu.dm.surface(cmd)
    on_dev = dev.dm.surface(cmd.to(DEVICE)).cpu()
    torch.testing.assert_close(on_dev, surface, atol=1e-4 * surface.abs().max().item(), rtol=0)
    slopes = cpu.wfs.measure(opd + surface, noise=False)
    torch.testing.assert_close(dev.wfs.measure((opd + surface).to(DEVICE), noise=False).cpu(), slopes,
                               atol=1e-4, rtol=0)


def test_photon_and_read_noise_on_the_device_have_the_right_moments():
    """Mean images of 0.5, 5 and 500 photons a pixel, 200 draws each: the counts' mean within
    5 standard errors of λ, their variance within 10 % of λ + σ_read²."""
    s = load_scenario("mag9", "ci")
    plant = Plant(s.plant, seed=0, device=DEVICE)
    det = plant.wfs.detector
    for lam in (0.5, 5.0, 500.0):
        images = torch.full((200, 64, 10, 10), lam, device=DEVICE)
        counts = det(images).double()
        var = lam + det.read_noise ** 2
        assert abs(counts.mean().item() - lam) < 5 * (var / counts.numel()) ** 0.5
        assert abs(counts.var().item() / var - 1) < 0.1


@pytest.mark.parametrize("name", sorted(registry()))
def test_every_controller_honours_the_contract_on_the_device(name):
    check_controller(registry()[name], device=DEVICE)


def test_a_closed_loop_on_the_device_corrects_as_on_the_cpu():
    """The integrator at gain 0.4, ci mag0, 600 frames: each device's turbulence is its own
    random stream, so the Strehls agree to the spread of seeds (~0.01), not bit for bit."""
    s = load_scenario("mag0", "ci")
    calibrate(s)  # the cache, so both runs start from the same calibration
    strehl = {d: run(s, "integrator", frames=600, settings={"gain": 0.4}, device=d, progress=False).summary["strehl_h"]
              for d in ("cpu", DEVICE)}  # one loop: a float each
    assert strehl["cpu"] > 0.7
    assert abs(strehl[DEVICE] - strehl["cpu"]) < 0.03
