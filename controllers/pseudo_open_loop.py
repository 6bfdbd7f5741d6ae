"""Pseudo-open-loop (POL) reconstruction: the turbulence seen by the WFS, in KL modes.

With r_t = φ_t + DM(a_t) and linearised slopes w_t = D·(c_φ + a_t), the modal
reconstructor R = (D B)⁺ = B⁺ C gives R·w_t = m_φ + B⁺ a_t, so the turbulence's
modal coefficients are

    p_t = R·w_t − B⁺·a_t,

where a_t is the command *on the DM while w_t was measured*: with a delay of d
frames, the command computed d frames earlier (``CommandHistory`` keeps it). The DM
then cancels the turbulence with the command −B·p.
"""

from collections import deque

import numpy as np
import torch

__all__ = ["PseudoOpenLoop", "CommandHistory"]


class PseudoOpenLoop:
    """p = R·w − B⁺·a: slopes (B, n_slopes) px and DM command (B, n_act) m → (B, n_modes) m."""

    def __init__(self, calibration, device="cpu", dtype=torch.float32):
        b_pinv = np.linalg.pinv(calibration.kl_basis)  # float64 calibration
        self.modal_reconstructor = torch.as_tensor(b_pinv @ calibration.reconstructor, device=device, dtype=dtype)
        self.command_to_modes = torch.as_tensor(b_pinv, device=device, dtype=dtype)
        self.modes_to_command = calibration.tensor("kl_basis", device, dtype)

    def __call__(self, slopes: torch.Tensor, dm_command: torch.Tensor) -> torch.Tensor:
        return slopes @ self.modal_reconstructor.T - dm_command @ self.command_to_modes.T


class CommandHistory:
    """The last ``delay`` commands a controller sent; ``on_dm`` is the one held now.

    The plant holds v_{t−d} during frame t (and zeros before the first command arrives).
    """

    def __init__(self, delay: int, zero: torch.Tensor):
        self._past = deque([zero] * delay, maxlen=delay)

    @property
    def on_dm(self) -> torch.Tensor:
        return self._past[0]

    def previous(self, k: int) -> torch.Tensor:
        """v_{t−k} for k = 1 … delay."""
        return self._past[-k]

    def push(self, command: torch.Tensor) -> None:
        self._past.append(command)
