"""Actuator vectors (…, n_act) ↔ images (…, n_side, n_side) on the DM's actuator grid."""

import torch

__all__ = ["ActuatorGrid"]


class ActuatorGrid:
    """Lays the active actuators of an n_side × n_side Fried grid out as an image (zeros elsewhere)."""

    def __init__(self, actuator_index, n_side: int, device="cpu", dtype=torch.float32):
        self.index = torch.as_tensor(actuator_index, device=device, dtype=torch.long)
        self.n_side = n_side
        self.mask = torch.zeros(n_side * n_side, device=device, dtype=dtype)
        self.mask[self.index] = 1.0
        self.mask = self.mask.view(n_side, n_side)

    def to_image(self, v: torch.Tensor) -> torch.Tensor:
        out = v.new_zeros(*v.shape[:-1], self.n_side * self.n_side)
        out[..., self.index] = v
        return out.view(*v.shape[:-1], self.n_side, self.n_side)

    def to_vector(self, image: torch.Tensor) -> torch.Tensor:
        return image.flatten(-2)[..., self.index]
