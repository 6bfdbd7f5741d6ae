"""Training of the ensemble: Gaussian NLL, Adam, one bootstrap resample of the data per member."""

import torch

from .model import ProbabilisticEnsemble

__all__ = ["gaussian_nll", "train_ensemble"]


def gaussian_nll(mean, logvar, target, mask) -> torch.Tensor:
    """Mean negative log-likelihood (without ½·log 2π) over the active pixels, (…, H, W) inputs."""
    per_px = 0.5 * ((mean - target) ** 2 * torch.exp(-logvar) + logvar)
    return (per_px * mask).sum() / (mask.sum() * per_px[..., 0, 0].numel())


def train_ensemble(model: ProbabilisticEnsemble, inputs: torch.Tensor, targets: torch.Tensor,
                   mask: torch.Tensor, epochs: int, batch_size: int, lr: float,
                   generator: torch.Generator, logvar_bound_weight: float = 0.01) -> list[float]:
    """Fit ``model`` to inputs (S, C_in, H, W) → targets (S, H, W); returns the loss per epoch.

    Member e sees its own bootstrap resample (S draws with replacement) of the S samples.
    """
    s, e = inputs.shape[0], model.members
    boot = torch.randint(0, s, (e, s), generator=generator, device=generator.device).to(inputs.device)
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    history = []
    for _ in range(epochs):
        order = torch.randperm(s, generator=generator, device=generator.device).to(inputs.device)
        total = torch.zeros((), dtype=torch.float64, device=inputs.device)  # summed where the loss is: no sync per step
        for start in range(0, s, batch_size):
            idx = boot[:, order[start:start + batch_size]].T  # (n, E): each member its own samples
            mean, logvar = model(inputs[idx])
            loss = gaussian_nll(mean, logvar, targets[idx], mask)
            loss = loss + logvar_bound_weight * (model.max_logvar.sum() - model.min_logvar.sum())
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            total += loss.detach().double() * idx.shape[0]
        history.append(float(total) / s)
    return history
