"""The policy π(history) → a_t: a CNN on the actuator grid, its output projected on the
control space and bounded.

Input (N, 2n − 1, H, W), normalised: r_t … r_{t−n+1} (residual voltages r = C·w) and
a_{t−1} … a_{t−n+1} (the past increments), as in the authors' ``ConvPolicyFastFast``; three
3 × 3 convolutions with LeakyReLU between. The output image's actuators are projected with
P = BB⁺ (the controlled KL space) and the vector is scaled down as a whole where one
actuator would exceed ``clip``: still in the control space, and within the bound (the
authors clamp, then project, which keeps neither exactly).
"""

import torch
from torch import nn

from ..pets.grid import ActuatorGrid

__all__ = ["Policy"]


class Policy(nn.Module):
    def __init__(self, history: int, hidden: int, grid: ActuatorGrid, projector: torch.Tensor, clip: float):
        """``projector`` P (n_act, n_act); ``clip`` the bound of |a| in the input's action units."""
        super().__init__()
        self.grid, self.clip = grid, clip
        self.register_buffer("projector", projector)
        self.net = nn.Sequential(nn.Conv2d(2 * history - 1, hidden, 3, padding=1), nn.LeakyReLU(),
                                 nn.Conv2d(hidden, hidden, 3, padding=1), nn.LeakyReLU(),
                                 nn.Conv2d(hidden, 1, 3, padding=1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x (N, 2n − 1, H, W) → a_t (N, n_act), normalised."""
        a = self.grid.to_vector(self.net(x)[:, 0]) @ self.projector.T
        peak = a.abs().amax(-1, keepdim=True)
        return a * torch.clamp(self.clip / peak.clamp_min(1e-30), max=1.0)
