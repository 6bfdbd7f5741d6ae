"""Calibration: interaction matrix, KL basis, reconstructor, projector, cache."""

import numpy as np
import pytest
import torch

from scenarios import load_scenario
from suite.calibration import cache_dir, calibrate, calibration_key
from suite.plant import build_dm, build_pupil


@pytest.fixture(scope="module")
def ci_calibration():
    return calibrate(load_scenario("mag0", "ci"))


def test_reconstructor_inverts_the_controlled_modes(ci_calibration):
    c = ci_calibration
    b_pinv = np.linalg.pinv(c.kl_basis)
    np.testing.assert_allclose(b_pinv @ c.reconstructor @ c.interaction_matrix @ c.kl_basis,
                               np.eye(c.n_modes), atol=1e-8)
    assert c.condition_number <= 10.0


def test_projector_is_idempotent_onto_the_modes(ci_calibration):
    p, b = ci_calibration.projector, ci_calibration.kl_basis
    np.testing.assert_allclose(p @ p, p, atol=1e-10)
    np.testing.assert_allclose(p @ b, b, atol=1e-10)


def test_kl_modes_are_pupil_orthonormal_piston_free_and_sorted(ci_calibration):
    s = load_scenario("mag0", "ci")
    pupil = build_pupil(s.plant)
    dm = build_dm(s.plant, pupil)
    c = ci_calibration
    surfaces = np.stack([dm.surface(torch.as_tensor(c.kl_basis[:, [k]].T, dtype=dm.gx.dtype))[0].numpy()
                         for k in range(c.n_modes)])[:, pupil.mask].astype(np.float64)
    piston = surfaces.mean(axis=1)
    surfaces -= piston[:, None]
    assert np.abs(piston).max() < 1e-4  # piston-free (float32 surfaces)
    gram = surfaces @ surfaces.T / pupil.mask.sum()
    np.testing.assert_allclose(gram, np.eye(c.n_modes), atol=2e-3)  # float32 DM surfaces
    assert np.all(np.diff(c.kl_variance) <= 1e-12)
    # the first two modes are tip and tilt (a degenerate pair), ~90 % of the phase variance
    assert c.kl_variance[0] == pytest.approx(c.kl_variance[1], rel=1e-6)


def test_interaction_matrix_sees_each_actuator(ci_calibration):
    norms = np.linalg.norm(ci_calibration.interaction_matrix, axis=0)
    assert norms.min() > 0.05 * norms.max()


def test_calibration_is_cached_on_disk():
    s = load_scenario("mag9", "ci")  # same optics as mag0: same key, no recalibration
    assert calibration_key(s) == calibration_key(load_scenario("mag0", "ci"))
    assert calibration_key(s) == calibration_key(load_scenario("mag0-mr28", "ci"))  # calibrated without MR
    first = calibrate(s)
    path = cache_dir() / "calibration" / f"{first.key}.npz"
    assert path.exists()
    second = calibrate(s)
    np.testing.assert_array_equal(first.reconstructor, second.reconstructor)
    assert calibration_key(load_scenario("mag0", "paper")) != first.key


@pytest.mark.slow
def test_paper_size_calibration():
    c = calibrate(load_scenario("mag0", "paper"))
    assert (c.n_actuators, c.n_slopes) == (448, 824)
