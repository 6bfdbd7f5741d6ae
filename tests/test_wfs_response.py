"""The WFS's modal response (suite/tools/wfs_response.py) against the calibration: without
noise, on a flat wavefront and for a small poke, C·D is the identity on the controlled KL
space; with photon noise and many draws the mean is the same response, within its
standard error."""

import numpy as np

from suite.tools.wfs_response import summary, wfs_response


def test_without_noise_on_a_flat_wavefront_the_response_is_the_calibrations():
    r = wfs_response("mag0", loops=1, amplitude=5e-9, noise=False, closed_loop=False)
    G = r["G"]
    assert G.shape[0] == G.shape[1] > 10
    assert np.abs(G - np.eye(G.shape[0])).max() < 0.01
    assert np.all(r["stderr"] == 0)
    s = summary(G, r["stderr"])
    assert abs(s["diagonal"]["1-2"]["mean"] - 1) < 0.01 and s["max_offdiagonal"] < 0.01


def test_photon_noise_alone_leaves_the_mean_response_within_its_standard_error():
    """mag9's photons with no read noise and no threshold: the centre of gravity of Poisson
    counts is unbiased to O(1/N) (511 photons a lenslet), so the noisy G's diagonal is the
    noise-free one within a few standard errors on every mode. (With the scenario's read
    noise and its 1σ threshold it is not: a thresholded CoG's gain depends on the flux.)"""
    quiet = ("plant.wfs.read_noise_e=0", "plant.wfs.threshold_sigma=0")
    clean = wfs_response("mag9", loops=1, amplitude=50e-9, noise=False, closed_loop=False, overrides=quiet)["G"]
    noisy = wfs_response("mag9", loops=64, amplitude=50e-9, noise=True, closed_loop=False, overrides=quiet)
    z = (np.diag(noisy["G"]) - np.diag(clean)) / noisy["stderr"]
    assert np.all(noisy["stderr"] > 0) and np.abs(z).max() < 4.5
    with_threshold = wfs_response("mag9", loops=64, amplitude=50e-9, noise=True, closed_loop=False)
    z = (np.diag(with_threshold["G"]) - np.diag(clean)) / with_threshold["stderr"]
    assert np.abs(z).max() > 4.5  # the yardstick sees the thresholded CoG's bias
