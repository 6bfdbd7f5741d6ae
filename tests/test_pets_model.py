"""PETS's dynamics model and its training: the ensemble learns a linear Gaussian transition,
bootstrap members differ, batched = per member (outputs and gradients), the first layer's
channel partition, a model without the action input."""

import pytest
import torch

from _pets import GRID, SIDE, ensemble, heldout_nll, linear_gaussian
from controllers.pets.train import gaussian_nll, train_ensemble


def test_ensemble_learns_a_linear_gaussian_transition():
    noise = 0.3
    x, y = linear_gaussian(2000, noise, 0)
    xt, yt = linear_gaussian(500, noise, 1)
    torch.manual_seed(0)
    model = ensemble(members=3, linear_skip=False)
    before, _, _ = heldout_nll(model, xt, yt)
    train_ensemble(model, x, y, GRID.mask, epochs=60, batch_size=64, lr=3e-3, generator=torch.Generator().manual_seed(0))
    after, mean, logvar = heldout_nll(model, xt, yt)
    assert after < before - 1.0
    predicted_std = float(torch.exp(0.5 * logvar).mean())
    assert abs(predicted_std - noise) / noise < 0.2
    assert float(((mean - yt.unsqueeze(1)) ** 2).mean().sqrt()) < 1.2 * noise


@pytest.mark.parametrize("linear_skip", [False, True])
def test_bootstrap_members_differ_and_batched_equals_per_member(linear_skip):
    x, y = linear_gaussian(300, 0.3, 2)
    torch.manual_seed(1)
    model = ensemble(members=3, linear_skip=linear_skip)
    train_ensemble(model, x, y, GRID.mask, epochs=5, batch_size=64, lr=3e-3, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        mean, logvar = model(x[:50].unsqueeze(1).expand(-1, 3, -1, -1, -1))
        for m in range(3):
            ref_mean, ref_logvar = model.member_forward(m, x[:50])
            torch.testing.assert_close(mean[:, m], ref_mean, atol=1e-5, rtol=1e-5)
            torch.testing.assert_close(logvar[:, m], ref_logvar, atol=1e-5, rtol=1e-5)
    assert (mean[:, 0] - mean[:, 1]).abs().mean() > 1e-3  # different resamples, different members


@pytest.mark.parametrize("linear_skip", [False, True])
def test_batched_gradients_equal_the_per_member_gradients(linear_skip):
    """The batched head's hand-written backward (model._FirstLayerSplit) against autograd
    through the plain per-member ops."""
    x, y = linear_gaussian(40, 0.3, 3)
    model = ensemble(members=3, linear_skip=linear_skip)
    with torch.no_grad():
        model.conv1.weight.mul_(3.0)  # both signs of the first pre-activation, skip map included
    x = x.unsqueeze(1).expand(-1, 3, -1, -1, -1)
    mean, logvar = model(x)
    batched = torch.autograd.grad(gaussian_nll(mean, logvar, y.unsqueeze(1), GRID.mask), list(model.parameters()))
    per_member = [model.member_forward(m, x[:, m]) for m in range(3)]
    mean, logvar = (torch.stack(t, 1) for t in zip(*per_member))
    reference = torch.autograd.grad(gaussian_nll(mean, logvar, y.unsqueeze(1), GRID.mask), list(model.parameters()))
    for (name, _), got, want in zip(model.named_parameters(), batched, reference):
        torch.testing.assert_close(got, want, atol=1e-6, rtol=1e-4, msg=name)
    assert all(float(g.abs().sum()) > 0 for g in batched)


def test_first_layer_partition_sums_to_the_full_layer():
    model = ensemble(members=3, linear_skip=False)
    x = torch.randn(4, 3, 9, SIDE, SIDE)
    full = model.conv1(x.reshape(4, 27, SIDE, SIDE))
    parts = model.first_partial(x[:, :, :5], range(5), bias=True) + model.first_partial(x[:, :, 5:], range(5, 9))
    torch.testing.assert_close(parts, full, atol=1e-5, rtol=1e-5)


def test_a_model_without_the_action_input_keeps_its_weights_at_zero():
    x, y = linear_gaussian(200, 0.3, 4)
    model = ensemble(members=3, action_input=False, linear_skip=False)
    train_ensemble(model, x, y, GRID.mask, epochs=2, batch_size=64, lr=3e-3, generator=torch.Generator().manual_seed(0))
    assert float(model.conv1.weight[:, -1].abs().max()) == 0.0
    assert float(model.conv1.weight[:, :-1].abs().max()) > 0.0


@pytest.mark.parametrize("linear_skip", [False, True])
def test_scaling_the_output_scales_the_mean_and_the_variance_exactly(linear_skip):
    torch.manual_seed(0)
    model = ensemble(members=2, linear_skip=linear_skip)
    x = torch.randn(5, 2, 9, SIDE, SIDE)
    with torch.no_grad():
        mean, logvar = model(x)
        model.scale_output(3.0)
        scaled_mean, scaled_logvar = model(x)
    torch.testing.assert_close(scaled_mean, 3.0 * mean, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(scaled_logvar, logvar + 2 * torch.log(torch.tensor(3.0)), atol=1e-5, rtol=1e-5)


def test_least_squares_recovers_a_linear_gaussian_transition():
    """y = 0.8·(channel 4) − 0.5·(action) + N(0, 0.3²): the fitted kernel's centre taps, no
    other weight, the noise variance as the predicted variance, members alike."""
    from controllers.pets.train import fit_linear
    x, y = linear_gaussian(1500, 0.3, 0)
    model = ensemble(members=2, linear_skip=True)
    fit = fit_linear(model, x, y, GRID.mask, holdout=0.2)
    w = model.conv1.weight.detach().view(2, model.width, 9, 3, 3)[:, model.hidden].clone()
    assert float(w[:, 4, 1, 1].sub(0.8).abs().max()) < 0.01 and float(w[:, 8, 1, 1].add(0.5).abs().max()) < 0.01
    w[:, 4, 1, 1] = 0.0
    w[:, 8, 1, 1] = 0.0
    assert float(w.abs().max()) < 0.01
    assert fit.heldout_mse == pytest.approx(0.09, rel=0.05)
    _, mean, logvar = heldout_nll(model, *linear_gaussian(200, 0.3, 1))
    assert float(torch.exp(0.5 * logvar).mean()) == pytest.approx(0.3, rel=0.05)
    torch.testing.assert_close(mean[:, 0], mean[:, 1])


def test_early_stopping_keeps_the_best_held_out_weights():
    """Targets that are pure noise: the held-out error cannot keep improving, so training stops
    after ``patience`` epochs without a 1 % gain, and the model kept is the best one seen."""
    from controllers.pets.train import member_mse
    g = torch.Generator().manual_seed(0)
    x, y = torch.randn(600, 9, SIDE, SIDE, generator=g), torch.randn(600, SIDE, SIDE, generator=g)
    torch.manual_seed(0)
    model = ensemble(members=2, linear_skip=True)
    fit = train_ensemble(model, x, y, GRID.mask, epochs=60, batch_size=32, lr=1e-2,
                         generator=torch.Generator().manual_seed(0), holdout=0.25, patience=3)
    assert fit.epochs < 60 and fit.best_epoch <= fit.epochs - 3
    kept = float(member_mse(model, x[450:], y[450:], GRID.mask).mean())
    assert kept == pytest.approx(fit.heldout_mse, rel=1e-4)


def test_least_squares_leaves_the_held_out_samples_out():
    """With a held-out split the fit is that of the training samples alone (600 of 750: the
    last chunk of the normal equations must stop at the split, not run into the held-out)."""
    from controllers.pets.train import fit_linear
    x, y = linear_gaussian(750, 0.3, 5)
    split_fit, alone = ensemble(members=1, linear_skip=True), ensemble(members=1, linear_skip=True)
    fit_linear(split_fit, x, y, GRID.mask, holdout=0.2)
    fit_linear(alone, x[:600], y[:600], GRID.mask)
    torch.testing.assert_close(split_fit.conv1.weight, alone.conv1.weight, atol=1e-6, rtol=0)
    torch.testing.assert_close(split_fit.conv1.bias, alone.conv1.bias, atol=1e-6, rtol=0)


@pytest.mark.parametrize("nonlinear", [0.0, 0.6])
def test_a_least_squares_start_improves_on_least_squares_held_out_only_where_it_can(nonlinear):
    """Training from the least-squares model: on a linear transition the held-out error stays
    at least squares' (the start is kept when nothing improves on it); with a term that no
    linear map fits (``nonlinear``·x₄²) the network learns it and beats least squares."""
    from controllers.pets.train import fit_linear
    x, y = linear_gaussian(2000, 0.3, 6)
    y = y + nonlinear * (x[:, 4] ** 2 - 1.0)
    linear = fit_linear(ensemble(members=2, linear_skip=True), x, y, GRID.mask, holdout=0.2)
    torch.manual_seed(0)
    net = ensemble(members=2, linear_skip=True)
    fit = train_ensemble(net, x, y, GRID.mask, epochs=40, batch_size=64, lr=3e-3, holdout=0.2, patience=5,
                         generator=torch.Generator().manual_seed(0), least_squares_start=True)
    if nonlinear:
        assert fit.best_epoch > 0 and fit.heldout_mse < 0.8 * linear.heldout_mse, (fit, linear)
    else:
        assert fit.heldout_mse <= 1.01 * linear.heldout_mse, (fit, linear)
