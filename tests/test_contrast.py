"""Perfect coronagraph, speckles of a phase ripple, azimuthal averages."""

import math

import numpy as np
import pytest
import torch

from suite.contrast import ContrastAccumulator, CoronagraphImager, azimuthal_profile, band_mean
from suite.optics.pupil import make_pupil

H_BAND = 1.65e-6
PUPIL = make_pupil(8.0, 0.14, 23, 8)


def _imager(**kw):
    return CoronagraphImager(PUPIL.mask, PUPIL.n, H_BAND, **kw)


def test_flat_wavefront_leaves_nothing_behind_the_perfect_coronagraph():
    imager = _imager()
    acc = ContrastAccumulator(imager, batch=1)
    acc.add(torch.zeros(1, PUPIL.n, PUPIL.n))
    assert acc.contrast_map().max() < 1e-10
    direct = imager.images(torch.zeros(1, PUPIL.n, PUPIL.n))[1][0]
    assert tuple(np.unravel_index(int(direct.argmax()), direct.shape)) == (imager.center, imager.center)


def test_phase_ripple_puts_two_speckles_of_contrast_a_half_squared():
    a, f = 0.1, 8  # rad, cycles per pupil diameter
    x = (np.arange(PUPIL.n) + 0.5) * PUPIL.pixel_m
    opd = a * np.cos(2 * math.pi * f * x / PUPIL.diameter)[None, :] * H_BAND / (2 * math.pi)
    imager = _imager()
    acc = ContrastAccumulator(imager, batch=1)
    acc.add(torch.as_tensor(np.broadcast_to(opd, (PUPIL.n, PUPIL.n)).copy())[None])
    c = acc.contrast_map()[0]
    offset = int(round(f * imager.px_per_ld))
    for col in (imager.center - offset, imager.center + offset):
        assert abs(c[imager.center, col] / (a / 2) ** 2 - 1) < 0.1
    # and nothing comparable outside the two speckles' cores (±1.5 λ/D)
    core = 3
    for col in (imager.center - offset, imager.center + offset):
        c[imager.center - core:imager.center + core + 1, col - core:col + core + 1] = 0
    assert c.max() < 0.05 * (a / 2) ** 2


def test_azimuthal_average_of_a_radial_image_is_exact():
    imager = _imager(field=10)
    r = imager.radius_map()
    image = np.floor(r / 0.5)[None]  # constant on each 0.5 λ/D annulus
    centres, prof = azimuthal_profile(image, r, bin_width=0.5, r_max=10)
    np.testing.assert_array_equal(prof[0], np.arange(len(centres)))
    np.testing.assert_allclose(band_mean(image, r, 2.0, 2.5), 4.0)


def _run(name, gain=None, profile="quick", frames=300):
    from scenarios import load_scenario
    from suite.runner import run
    from suite.tuning import resolve_settings
    s = load_scenario("mag0", profile, ["protocol.contrast_every=2"])
    settings = resolve_settings(s, name, {} if gain is None else {"gain": gain})
    return run(s, name, frames=frames, settings=settings, progress=False)


@pytest.mark.slow
def test_dark_hole_ends_at_the_control_radius():
    """Paper size: the theoretical limit is darker at 8–11 λ/D than at 12–15 λ/D (the
    control radius is 11.5 λ/D); an uncorrected PSF falls off instead. At ci size (4 λ/D)
    the scaled bands do not show it (measured: 1.0e-3 vs 8.2e-4), so this runs at paper size."""
    corrected = _run("theoretical").summary
    assert corrected["contrast_8_11"] < corrected["contrast_12_15"]
    uncorrected = _run("integrator", gain=1e-6).summary
    assert uncorrected["contrast_8_11"] > uncorrected["contrast_12_15"]


@pytest.mark.slow
def test_wind_driven_halo_lies_along_the_dominant_wind():
    """Layer 1 (70 %, 15 m/s) blows along +x: the servo lag leaves a halo along the x axis
    of the focal plane, stronger than along y inside the control radius (paper size; at ci
    the two axes differ by < 10 %)."""
    c = _run("integrator", gain=0.4).contrast[0]
    m = c.shape[0] // 2
    inner = int(2 * 11.5 * 0.8)  # 2 px per λ/D, within the control radius
    along = c[m - 1:m + 2, m + 3:m + inner].mean() + c[m - 1:m + 2, m - inner:m - 3].mean()
    across = c[m + 3:m + inner, m - 1:m + 2].mean() + c[m - inner:m - 3, m - 1:m + 2].mean()
    assert along > 1.5 * across
