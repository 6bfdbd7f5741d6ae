"""Pupil, DM and Shack-Hartmann against geometry and first-principles optics."""

import math

import numpy as np
import pytest
import torch

from scenarios import load_scenario
from suite.optics.dm import DeformableMirror, active_actuators, actuator_coords, influence_1d
from suite.optics.pupil import make_pupil
from suite.optics.shack_hartmann import ShackHartmann, centroid
from suite.plant import Plant, misregistration_shift


def test_paper_geometry_counts():
    pupil = make_pupil(8.0, 0.14, 23, 8)
    assert pupil.n_valid == 412
    assert active_actuators(24, 8.0 / 23, 8.0).sum() == 448


def test_validity_does_not_depend_on_pupil_sampling():
    assert {make_pupil(8.0, 0.14, 23, s).n_valid for s in (6, 8, 10, 12)} == {412}


def test_ci_profile_geometry():
    p = Plant(load_scenario("mag0", "ci").plant)
    assert (p.n_actuators, p.wfs.n_valid, p.pupil.n) == (69, 52, 64)


def test_influence_coupling_is_045_at_the_neighbour():
    pitch = 0.5
    a = actuator_coords(5, pitch)
    dm = DeformableMirror(a, 5, pitch, 0.45, np.ones((5, 5), bool), dtype=torch.float64)
    cmd = torch.zeros(1, 25, dtype=torch.float64)
    cmd[0, 12] = 1.0  # centre actuator
    s = dm.surface(cmd)[0]
    assert s[2, 2].item() == pytest.approx(1.0)
    assert s[2, 3].item() == pytest.approx(0.45) and s[1, 2].item() == pytest.approx(0.45)
    assert s[1, 1].item() == pytest.approx(0.45 ** 2)  # diagonal: separable Gaussian


def test_misregistration_moves_the_surface_by_the_stated_vector():
    cfg = load_scenario("mag0-mr28", "paper").plant
    dx, dy = misregistration_shift(cfg)
    pitch = 8.0 / 23
    assert math.hypot(dx, dy) == pytest.approx(0.28 * pitch)
    assert math.degrees(math.atan2(dy, dx)) == pytest.approx(135.0)
    coords = np.linspace(-4, 4, 41)
    shifted = influence_1d(coords, 24, pitch, 0.45, shift=dx)
    moved_grid = influence_1d(coords - dx, 24, pitch, 0.45)  # same surface sampled at x − δ
    np.testing.assert_allclose(shifted, moved_grid, atol=1e-12)
    # and in the plant: the centroid of a single actuator's surface moves by (dx, dy)
    nominal = Plant(load_scenario("mag0", "paper").plant)
    mr = Plant(cfg)
    cmd = torch.zeros(1, 448)
    centre_actuator = int(np.flatnonzero(nominal.dm.index.numpy() == 11 * 24 + 11)[0])
    cmd[0, centre_actuator] = 1e-6
    x = torch.as_tensor(nominal.pupil.coords, dtype=torch.float32)
    def centre(p):
        s = p.dm.surface(cmd)[0]
        return (s.sum(0) @ x / s.sum()).item(), (s.sum(1) @ x / s.sum()).item()
    (x0, y0), (x1, y1) = centre(nominal), centre(mr)
    assert (x1 - x0, y1 - y0) == pytest.approx((dx, dy), abs=2e-3)


@pytest.fixture(scope="module")
def wfs_setup():
    pupil = make_pupil(8.0, 0.14, 23, 8)
    wfs = ShackHartmann(pupil, 550e-9, 10, dtype=torch.float64)
    return pupil, wfs


def _tilt(pupil, shift_px):
    """OPD (1, n, n) of a tilt along +x that moves a spot by ``shift_px`` Nyquist pixels."""
    x = torch.as_tensor(pupil.coords)[None, None, :].expand(1, pupil.n, pupil.n)
    return x * shift_px * 550e-9 / (2 * pupil.subap_m)


def test_slopes_are_linear_in_an_injected_tilt(wfs_setup):
    """Small tilts: slopes proportional to the tilt, along +x only."""
    pupil, wfs = wfs_setup
    gains = []
    for shift_px in (0.02, 0.05, 0.1, 0.2):
        slopes = wfs.measure(_tilt(pupil, shift_px), noise=False)[0]
        sx, sy = slopes[: wfs.n_valid], slopes[wfs.n_valid:]
        gains.append(sx.median().item() / shift_px)
        assert sy.abs().median().item() < 1e-3 * shift_px
        assert sy.abs().max().item() < 0.05 * shift_px  # partial lenslets couple x into y slightly
    assert max(gains) / min(gains) < 1.03
    # a 10-px field cuts the spot's wings, so the CoG sees ~85 % of the geometric tilt
    assert 0.80 < gains[0] < 0.90


def test_full_field_centroid_measures_the_geometric_tilt():
    """With the whole 2s-pixel Nyquist field the CoG follows the centroid theorem."""
    pupil = make_pupil(8.0, 0.14, 23, 8)
    wfs = ShackHartmann(pupil, 550e-9, 16, dtype=torch.float64)
    sx = wfs.measure(_tilt(pupil, 0.5), noise=False)[0, : wfs.n_valid]
    assert sx.median().item() == pytest.approx(0.5, rel=0.02)


def test_flat_wavefront_spot_is_centred(wfs_setup):
    pupil, wfs = wfs_setup
    img = wfs.lenslets.images(torch.zeros(1, pupil.n, pupil.n, dtype=torch.float64), 1e4)
    assert centroid(img)[0].abs().max().item() < 1e-9
    full = img[0, np.flatnonzero(pupil.lit_fraction[pupil.valid] == 1.0)[0]]
    assert full.sum().item() == pytest.approx(1e4 * 0.91, rel=0.05)  # ~9 % of light falls outside 10 px


@pytest.mark.parametrize("n_pix", [10, 9, 16])
def test_lenslet_images_are_the_cropped_fft_of_the_zero_padded_field(wfs_setup, n_pix):
    """The matrix DFT against the definition: each lenslet's field, zero-padded to 2s,
    FFT'd, shifted by half a pixel (spot on the corner of the central pixels), the
    central n_pix × n_pix pixels of |·|², normalised to photons per full lenslet."""
    pupil, _ = wfs_setup
    wfs = ShackHartmann(pupil, 550e-9, n_pix, dtype=torch.float64)
    lens, s = wfs.lenslets, pupil.samples
    g = torch.Generator().manual_seed(3)
    opd = 200e-9 * torch.randn(2, pupil.n, pupil.n, generator=g, dtype=torch.float64)
    field = lens.amplitude * torch.exp(2j * math.pi / 550e-9 * lens.subaperture_opd(opd))
    p = torch.arange(s, dtype=torch.float64)
    half_pixel = torch.exp(-1j * math.pi * (p[:, None] + p[None, :]) / (2 * s))
    spec = torch.fft.fftshift(torch.fft.fft2(field * half_pixel, s=(2 * s, 2 * s)), dim=(-2, -1))
    lo = s - n_pix // 2
    expected = spec.abs().square()[..., lo:lo + n_pix, lo:lo + n_pix] * 1e4 / (2 * s) ** 2 / s ** 2
    got = lens.images(opd, 1e4)
    assert got.shape == expected.shape
    assert torch.allclose(got, expected, rtol=1e-9, atol=1e-9 * float(expected.max()))


def test_slope_noise_grows_as_the_star_gets_fainter():
    stds = []
    for mag in (0.0, 9.0, 10.0):
        p = Plant(load_scenario("mag0", "ci", [f"plant.wfs.magnitude={mag}"]).plant, batch=64)
        flat = torch.zeros(64, p.pupil.n, p.pupil.n)
        stds.append(p.wfs.measure(flat).std().item())
    assert stds[0] < stds[1] < stds[2]
    assert stds[0] < 0.01  # 2·10⁶ photons: nearly noiseless
