"""The dynamics model: an ensemble of probabilistic CNNs on the actuator grid.

Each member maps the state images and the action (C_in = 9 channels, normalised: v_{t−1},
the increments a_{t−1…t−3}, the residual voltages r_t…r_{t−3}, the action a_t; see
``controller.state_images``) through two hidden 3×3 convolutions of ``hidden`` maps with LeakyReLU
(plus, with ``linear_skip``, one linear map straight to the mean) to the mean of the change
r_{t+1} − r_t (``predicts_change``; else of r_{t+1}) and its log-variance. All members run
in one grouped convolution: inputs (N, E, C_in, H, W), outputs (N, E, H, W).
The log-variance is bounded softly between learned limits (Chua et al. 2018).

The first convolution is linear in its input channels, so the planner evaluates it as a
sum over a partition of the channels (:meth:`first_partial`): what every particle shares
once, what differs per particle for each particle.
"""

import torch
from torch import nn
import torch.nn.functional as F

__all__ = ["ProbabilisticEnsemble", "STATE_CHANNELS"]

STATE_CHANNELS = 8  # 4 commands + 4 residual voltages; the action is channel 8


def _channels_last(x: torch.Tensor) -> torch.Tensor:
    """Grouped convolutions run about 2× faster on CPU in channels-last layout (same numbers)."""
    return x.contiguous(memory_format=torch.channels_last)


class ProbabilisticEnsemble(nn.Module):
    def __init__(self, members: int, hidden: int, *, action_input: bool, predicts_change: bool, linear_skip: bool,
                 in_channels: int = STATE_CHANNELS + 1, kernel: int = 3, negative_slope: float = 0.01):
        """The settings' defaults are ``PETSSettings``'s (``ProbabilisticEnsemble(**settings.network())``)."""
        super().__init__()
        # linear_skip: one more first-layer map per member that bypasses the hidden layers and
        # adds to the mean, so a member can represent a linear predictor exactly
        self.width = hidden + int(linear_skip)
        self.predicts_change = predicts_change  # the mean is of r_{t+1} − r_t (Chua et al.), else of r_{t+1}
        self.members, self.in_channels, self.hidden, self.pad = members, in_channels, hidden, kernel // 2
        self.slope = negative_slope
        self.conv1 = nn.Conv2d(members * in_channels, members * self.width, kernel, padding=self.pad, groups=members)
        self.conv2 = nn.Conv2d(members * hidden, members * hidden, kernel, padding=self.pad, groups=members)
        self.out = nn.Conv2d(members * hidden, members * 2, kernel, padding=self.pad, groups=members)
        self.max_logvar = nn.Parameter(torch.full((members, 1, 1), 0.5))
        self.min_logvar = nn.Parameter(torch.full((members, 1, 1), -10.0))
        if not action_input:  # the known delay: a_t cannot change r_{t+1}; keep its weights at 0
            keep = torch.ones_like(self.conv1.weight)
            keep[:, -1] = 0.0
            self.register_buffer("_action_keep", keep)  # moves with .to(device)
            with torch.no_grad():
                self.conv1.weight.mul_(keep)
            self.conv1.weight.register_hook(lambda g: g * self._action_keep)

    @property
    def shape(self) -> tuple[int, bool, bool]:
        """(hidden maps, linear skip, predicts the change): what the CPU kernel is built for."""
        return self.shape_of(self.hidden, self.width > self.hidden, self.predicts_change)

    @staticmethod
    def shape_of(hidden: int, linear_skip: bool, predicts_change: bool, **_) -> tuple[int, bool, bool]:
        """:attr:`shape` from the constructor's keyword arguments, before a model is built."""
        return int(hidden), bool(linear_skip), bool(predicts_change)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """x (N, E, C_in, H, W) → mean, log-variance (N, E, H, W)."""
        n, e, c, h, w = x.shape
        return self.head(self.conv1(_channels_last(x.reshape(n, e * c, h, w))))

    def head(self, pre1: torch.Tensor, variance: bool = True) -> tuple[torch.Tensor, torch.Tensor | None]:
        """From the first layer's pre-activation (N, E·width, H, W) to the mean and (unless
        ``variance`` is false: None) the log-variance, (N, E, H, W). Channels-last throughout."""
        n, _, h, w = pre1.shape
        hid, skip = _FirstLayerSplit.apply(pre1, self.members, self.hidden, self.slope)
        o = self.out(F.leaky_relu(self.conv2(hid), self.slope)).view(n, self.members, 2, h, w)
        mean = o[:, :, 0] + skip if skip is not None else o[:, :, 0]
        return mean, (self._bound(o[:, :, 1], slice(None)) if variance else None)

    def _bound(self, logvar, member):
        logvar = self.max_logvar[member] - F.softplus(self.max_logvar[member] - logvar)
        return self.min_logvar[member] + F.softplus(logvar - self.min_logvar[member])

    def scale_output(self, factor: float) -> None:
        """Multiply the predicted mean by ``factor`` (and the variance by factor²), exactly: the
        output convolution's mean maps, the linear skip map and the log-variance's bias and
        bounds (the soft bounds are shift-invariant). Training fits targets in units of their
        own rms and folds that unit in here."""
        e, k = self.members, self.conv1.weight.shape[-2:]
        shift = 2.0 * float(torch.log(torch.tensor(factor)))
        with torch.no_grad():
            self.out.weight.view(e, 2, self.hidden, *k)[:, 0] *= factor
            self.out.bias.view(e, 2)[:, 0] *= factor
            self.out.bias.view(e, 2)[:, 1] += shift
            if self.width > self.hidden:
                self.conv1.weight.view(e, self.width, self.in_channels, *k)[:, self.hidden] *= factor
                self.conv1.bias.view(e, self.width)[:, self.hidden] *= factor
            self.max_logvar += shift
            self.min_logvar += shift

    def first_partial(self, x: torch.Tensor, channels, bias: bool = False) -> torch.Tensor:
        """First-layer pre-activation of some input channels only: x (N, E, len(channels), H, W)
        → (N, E·hidden, H, W). By linearity the full pre-activation is the sum over a
        partition of the channels (plus the bias once)."""
        n, e, c, h, w = x.shape
        k = self.conv1.weight.shape[-2:]
        weight = self.conv1.weight.view(e, self.width, self.in_channels, *k)[:, :, list(channels)]
        return F.conv2d(_channels_last(x.reshape(n, e * c, h, w)), weight.reshape(e * self.width, c, *k),
                        self.conv1.bias if bias else None, padding=self.pad, groups=e)

    def member_forward(self, i: int, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Member i alone, x (N, C_in, H, W): the per-member reference for the batched call."""
        def part(conv, c_out):
            w = conv.weight[i * c_out:(i + 1) * c_out]
            b = conv.bias[i * c_out:(i + 1) * c_out]
            return w, b
        pre1 = F.conv2d(x, *part(self.conv1, self.width), padding=self.pad)
        h1 = F.leaky_relu(pre1[:, :self.hidden], self.slope)
        h2 = F.leaky_relu(F.conv2d(h1, *part(self.conv2, self.hidden), padding=self.pad), self.slope)
        o = F.conv2d(h2, *part(self.out, 2), padding=self.pad)
        mean = o[:, 0] + pre1[:, self.hidden] if self.width > self.hidden else o[:, 0]
        return mean, self._bound(o[:, 1], i)


class _FirstLayerSplit(torch.autograd.Function):
    """The first layer's pre-activation (N, E·width, H, W), channels-last → the LeakyReLU of
    each member's hidden maps (N, E·hidden, H, W), channels-last, and the linear-skip map
    (N, E, H, W; None without one). The activation runs on the whole layer, because a channel
    slice of a channels-last tensor is strided and slow on CPU; the backward builds the
    gradient in the input's layout, because autograd's slice backward would return a
    contiguous one, which sends CPU's leaky_relu_backward down a slow path
    (docs/PERFORMANCE.md). The numbers are autograd's."""

    @staticmethod
    def forward(ctx, pre1, members: int, hidden: int, slope: float):
        n, _, h, w = pre1.shape
        per_member = pre1.view(n, members, -1, h, w)
        hid = torch.empty(n, members * hidden, h, w, device=pre1.device, dtype=pre1.dtype,
                          memory_format=torch.channels_last)
        hid.view(n, members, hidden, h, w).copy_(F.leaky_relu(per_member, slope)[:, :, :hidden])
        skip = per_member[:, :, hidden] if per_member.shape[2] > hidden else None
        ctx.save_for_backward(pre1)
        ctx.dims = members, hidden, slope
        return hid, skip

    @staticmethod
    def backward(ctx, grad_hid, grad_skip):
        (pre1,), (members, hidden, slope) = ctx.saved_tensors, ctx.dims
        n, _, h, w = pre1.shape
        grad = torch.zeros_like(pre1)  # keeps pre1's layout
        if grad_hid is not None:
            grad.view(n, members, -1, h, w)[:, :, :hidden] = grad_hid.view(n, members, hidden, h, w)
            grad = torch.ops.aten.leaky_relu_backward(grad, pre1, slope, False)
        if grad_skip is not None:
            grad.view(n, members, -1, h, w)[:, :, hidden] = grad_skip
        return grad, None, None, None
