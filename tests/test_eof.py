"""The EOF predictor on synthetic frozen flow: better than persistence, better with history."""

import numpy as np
import torch

from controllers.eof import fit_predictor, regression_pairs

AHEAD = 2


def frozen_flow(frames, n_modes=12, speed=0.37, noise=0.05, seed=0):
    """A smooth 1-D screen blowing past n_modes sensors at ``speed`` sensor pitches per frame,
    measured with white noise; (1, T, n_modes)."""
    rng = np.random.default_rng(seed)
    k = rng.uniform(0.05, 1.2, size=40)  # spatial frequencies, rad per pitch
    amp = k ** (-11 / 6) * rng.normal(size=40)  # a Kolmogorov-like slope
    phase = rng.uniform(0, 2 * np.pi, size=40)
    x = np.arange(n_modes)[None, :, None] - speed * np.arange(frames)[:, None, None]
    clean = (amp * np.sin(k * x + phase)).sum(-1)
    clean /= clean.std()
    noisy = clean + noise * rng.normal(size=clean.shape)
    return torch.as_tensor(noisy[None]), torch.as_tensor(clean[None])


def heldout_error(history, train=3000, test=2000):
    noisy, clean = frozen_flow(train + test)
    f, _ = fit_predictor(noisy[:, :train], history, AHEAD, [1e-8, 1e-6, 1e-4, 1e-2])
    x, _ = regression_pairs(noisy[:, train:], history, AHEAD)
    target = clean[:, train + history - 1 + AHEAD:]
    pred = torch.einsum("bmf,bsf->bsm", f, x)
    return float(((pred - target) ** 2).mean()), noisy, clean, train


def test_eof_beats_persistence_and_improves_with_history():
    errors = {n: heldout_error(n)[0] for n in (1, 2, 4)}
    _, noisy, clean, train = heldout_error(1)
    persistence = float(((noisy[:, train:-AHEAD] - clean[:, train + AHEAD:]) ** 2).mean())
    assert errors[1] < 0.5 * persistence
    assert errors[4] < errors[2] < errors[1]


def test_regression_pairs_align_features_with_the_target_d_frames_ahead():
    p = torch.arange(10.0).reshape(1, 10, 1).expand(1, 10, 2) * torch.tensor([1.0, 100.0])
    x, y = regression_pairs(p, history=3, ahead=2)
    # the first row holds frames 0, 1, 2 of each mode (oldest first); its target is frame 4
    assert x[0, 0].tolist() == [0.0, 1.0, 2.0, 0.0, 100.0, 200.0]
    assert y[0, 0].tolist() == [4.0, 400.0]
    assert x.shape[1] == y.shape[1] == 10 - 3 - 2 + 1


def test_regularisation_is_chosen_on_heldout_data():
    rng = torch.Generator().manual_seed(0)
    noise_only = torch.randn(1, 400, 30, generator=rng, dtype=torch.float64)  # nothing to predict
    _, alpha = fit_predictor(noise_only, 4, AHEAD, [1e-8, 1e-4, 1.0, 100.0])
    assert float(alpha) >= 1.0  # white noise: the held-out error wants the strongest shrinkage
    noisy, _ = frozen_flow(3000, noise=0.0)
    _, alpha = fit_predictor(noisy, 2, AHEAD, [1e-8, 1e-4, 1.0, 100.0])
    assert float(alpha) <= 1e-4  # a clean, predictable signal wants little
