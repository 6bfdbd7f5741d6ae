"""Training of the ensemble: Gaussian NLL, Adam with weight decay, one bootstrap resample of
the data per member, early stopping on a held-out split (mbrl-lib's ModelTrainer); and the
least-squares linear model of the same inputs (``model = "linear"``).

The held-out split is the last ``holdout`` of the samples in time (closed-loop frames are
correlated, so a random split would score the model on near-copies of its training data).
Each epoch scores every member's mean on it (MSE, mbrl-lib's ``eval_score``); weights are kept
when some member improves on its best by more than 1 % (mbrl-lib's ``maybe_get_best_weights``),
training stops after ``patience`` epochs without, and the kept weights are the model's.
Targets are trained on in units of their own rms over the active pixels, and that scale is
folded into the model's output afterwards (``ProbabilisticEnsemble.scale_output``), so the
model predicts in the units of its inputs' residual channels, as the planner needs.
"""

import copy
from dataclasses import dataclass

import torch

from .model import ProbabilisticEnsemble

__all__ = ["Training", "fit_linear", "gaussian_nll", "least_squares", "set_linear_skip", "split", "train_ensemble"]

#: the relative improvement of a member's held-out MSE that keeps the weights (mbrl-lib's threshold)
IMPROVEMENT = 0.01


@dataclass(frozen=True)
class Training:
    losses: list[float]  # training loss per epoch
    heldout_mse: float | None  # the kept model's held-out MSE over the members (target units); None without a split
    epochs: int  # epochs run
    best_epoch: int  # the epoch whose weights were kept (0: the initial ones)


def gaussian_nll(mean, logvar, target, mask) -> torch.Tensor:
    """Mean negative log-likelihood (without ½·log 2π) over the active pixels, (…, H, W) inputs."""
    per_px = 0.5 * ((mean - target) ** 2 * torch.exp(-logvar) + logvar)
    return (per_px * mask).sum() / (mask.sum() * per_px[..., 0, 0].numel())


def split(samples: int, holdout: float) -> int:
    """How many of ``samples`` (in time order) are trained on; the rest are held out."""
    return samples - int(round(samples * holdout)) if holdout > 0 else samples


def member_mse(model: ProbabilisticEnsemble, inputs, targets, mask, chunk: int = 512) -> torch.Tensor:
    """Each member's MSE (E,) of its mean on inputs (S, C_in, H, W) → targets (S, H, W), active pixels."""
    total = torch.zeros(model.members, dtype=torch.float64, device=inputs.device)
    with torch.no_grad():
        for i in range(0, inputs.shape[0], chunk):
            x = inputs[i:i + chunk]
            mean, _ = model(x.unsqueeze(1).expand(-1, model.members, -1, -1, -1))
            total += ((mean - targets[i:i + chunk].unsqueeze(1)) ** 2 * mask).sum((0, 2, 3)).double()
    return total / (mask.sum() * inputs.shape[0])


def train_ensemble(model: ProbabilisticEnsemble, inputs: torch.Tensor, targets: torch.Tensor,
                   mask: torch.Tensor, epochs: int, batch_size: int, lr: float,
                   generator: torch.Generator, *, weight_decay: float = 0.0, holdout: float = 0.0,
                   patience: int | None = None, logvar_bound_weight: float = 0.01,
                   least_squares_start: bool = False) -> Training:
    """Fit ``model`` to inputs (S, C_in, H, W) → targets (S, H, W) for at most ``epochs``.

    Member e sees its own bootstrap resample of the training split. Without a held-out split
    (``holdout`` 0) every epoch runs and the last weights are kept; with one, the initial
    weights count as epoch 0. ``least_squares_start``: training starts from the
    least-squares model of the training split (the linear skip map, the hidden path's mean
    output zeroed, the log-variance at the fit's residual variance), so the network learns
    what least squares leaves and early stopping never keeps a model worse than it.
    """
    n_train = split(inputs.shape[0], holdout)
    (x, y), (x_val, y_val) = (inputs[:n_train], targets[:n_train]), (inputs[n_train:], targets[n_train:])
    scale = float(((y ** 2 * mask).sum() / (mask.sum() * y.shape[0])).sqrt().clamp_min(1e-12))
    y, y_val = y / scale, y_val / scale
    if least_squares_start:
        coef, variance = least_squares(model, x, y, mask, n_train)
        e, k = model.members, model.out.kernel_size
        with torch.no_grad():
            set_linear_skip(model, coef)
            model.out.weight.view(e, 2, model.hidden, *k)[:, 0] = 0.0
            model.out.bias.view(e, 2)[:, 0] = 0.0
            model.out.bias.view(e, 2)[:, 1] = float(torch.log(torch.tensor(variance)))
    s, e = n_train, model.members
    boot = torch.randint(0, s, (e, s), generator=generator, device=generator.device).to(inputs.device)
    opt = torch.optim.Adam(model.parameters(), lr=lr, weight_decay=weight_decay)
    validate = x_val.shape[0] > 0
    best = member_mse(model, x_val, y_val, mask) if validate else None
    kept, best_epoch, since, history = copy.deepcopy(model.state_dict()) if validate else None, 0, 0, []
    for epoch in range(1, epochs + 1):
        order = torch.randperm(s, generator=generator, device=generator.device).to(inputs.device)
        total = torch.zeros((), dtype=torch.float64, device=inputs.device)  # summed where the loss is: no sync per step
        for start in range(0, s, batch_size):
            idx = boot[:, order[start:start + batch_size]].T  # (n, E): each member its own samples
            mean, logvar = model(x[idx])
            loss = gaussian_nll(mean, logvar, y[idx], mask)
            loss = loss + logvar_bound_weight * (model.max_logvar.sum() - model.min_logvar.sum())
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            total += loss.detach().double() * idx.shape[0]
        history.append(float(total) / s)
        if not validate:
            continue
        score = member_mse(model, x_val, y_val, mask)
        if bool(((best - score) / best > IMPROVEMENT).any()):
            best, kept, best_epoch, since = torch.minimum(best, score), copy.deepcopy(model.state_dict()), epoch, 0
        else:
            since += 1
            if patience is not None and since >= patience:
                break
    if validate:
        model.load_state_dict(kept)
        heldout = float(member_mse(model, x_val, y_val, mask).mean()) * scale ** 2
    else:
        heldout, best_epoch = None, len(history)
    model.scale_output(scale)
    return Training(history, heldout, len(history), best_epoch)


def least_squares(model: ProbabilisticEnsemble, inputs: torch.Tensor, targets: torch.Tensor, mask: torch.Tensor,
                  n_train: int, chunk: int = 256) -> tuple[torch.Tensor, float]:
    """Least squares of targets (S, H, W) on the inputs' 3 × 3 neighbourhoods (S, C_in, H, W)
    over the first ``n_train`` samples, one kernel and bias shared by every active pixel (an
    autoregressive model): the coefficients (C_in·k² + 1,) float64, bias last, and the residual
    variance per pixel. Normal equations in float64."""
    if not model.width > model.hidden:
        raise ValueError("the linear model is the linear skip map: build the ensemble with linear_skip")
    k = model.conv1.kernel_size[0]
    active = mask.flatten().bool()

    def design(x):  # (n, C_in, H, W) → (n·active, C_in·k² + 1)
        cols = torch.nn.functional.unfold(x.double(), k, padding=model.pad)  # (n, C_in·k², H·W)
        cols = cols[:, :, active].transpose(1, 2).reshape(-1, cols.shape[1])
        return torch.cat([cols, torch.ones_like(cols[:, :1])], 1)

    gram, rhs = 0.0, 0.0
    for i in range(0, n_train, chunk):
        a = design(inputs[i:min(i + chunk, n_train)])
        gram = gram + a.T @ a
        rhs = rhs + a.T @ targets[i:min(i + chunk, n_train)].flatten(1)[:, active].reshape(-1, 1).double()
    coef = torch.linalg.lstsq(gram, rhs).solution[:, 0]
    residual = 0.0
    for i in range(0, n_train, chunk):
        pred = design(inputs[i:min(i + chunk, n_train)]) @ coef
        residual += float(((targets[i:min(i + chunk, n_train)].flatten(1)[:, active].reshape(-1).double() - pred) ** 2)
                          .sum())
    return coef, max(residual / (n_train * int(active.sum())), 1e-30)


def set_linear_skip(model: ProbabilisticEnsemble, coef: torch.Tensor) -> None:
    """Every member's linear skip map ← the kernel and bias ``coef`` (C_in·k² + 1,)."""
    e, c, k = model.members, model.in_channels, model.conv1.kernel_size[0]
    with torch.no_grad():
        model.conv1.weight.view(e, model.width, c, k, k)[:, model.hidden] = coef[:-1].view(c, k, k).to(model.conv1.weight)
        model.conv1.bias.view(e, model.width)[:, model.hidden] = float(coef[-1])


def fit_linear(model: ProbabilisticEnsemble, inputs: torch.Tensor, targets: torch.Tensor, mask: torch.Tensor,
               holdout: float = 0.0, chunk: int = 256) -> Training:
    """The least-squares model (:func:`least_squares` on the training split, the paper's §5
    alternative) set as every member's linear skip map; the hidden path's output is zeroed
    and the log-variance is the fit's residual variance."""
    n_train = split(inputs.shape[0], holdout)
    coef, variance = least_squares(model, inputs, targets, mask, n_train, chunk)
    log_variance = float(torch.log(torch.tensor(variance)))
    with torch.no_grad():
        for p in model.parameters():
            p.zero_()
        set_linear_skip(model, coef)
        model.out.bias.view(model.members, 2)[:, 1] = log_variance
        model.max_logvar.fill_(log_variance + 5.0)
        model.min_logvar.fill_(log_variance - 5.0)
    heldout = None
    if n_train < inputs.shape[0]:
        heldout = float(member_mse(model, inputs[n_train:], targets[n_train:], mask).mean())
    return Training([variance], heldout, 0, 0)
