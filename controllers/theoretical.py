"""The paper's theoretical limit: no delay, no noise (privileged: reads the oracle).

At frame t the DM is set from noiseless measurements of frame t's turbulence. The
open-loop slopes of the full turbulence leave the SH's linear range, so it closes a
zero-delay, noise-free loop inside the frame: starting from the previous command,
c ← c − C·w(φ_t + DM(c)) until the update is below ``tolerance`` of the command.
Fitting and aliasing errors remain, as they should.
"""

from dataclasses import dataclass

import torch

from suite.config import require
from .base import Controller, Observation, Settings, register

__all__ = ["Theoretical", "TheoreticalSettings"]


@dataclass(frozen=True)
class TheoreticalSettings(Settings):
    max_iterations: int = 10  # zero-delay loop iterations per frame, at most
    tolerance: float = 1e-3  # stop when ‖update‖ ≤ tolerance·‖command‖ (relative)

    def check(self, key):
        require(self.max_iterations >= 1, f"{key}.max_iterations", f"must be ≥ 1, got {self.max_iterations}")
        require(self.tolerance > 0, f"{key}.tolerance", f"must be > 0, got {self.tolerance}")


@register
class Theoretical(Controller):
    name = "theoretical"
    privileged = True
    zero_delay = True
    Settings = TheoreticalSettings

    def reset(self, calibration, rng, settings, device="cpu", dtype=torch.float32, batch=1):
        super().reset(calibration, rng, settings, device, dtype, batch)
        self.C = calibration.tensor("reconstructor", device, dtype)
        self.command = torch.zeros(batch, calibration.n_actuators, device=device, dtype=dtype)
        self.iterations = []

    def act(self, obs: Observation) -> torch.Tensor:
        c = self.command
        for i in range(self.settings.max_iterations):
            update = obs.oracle.noiseless_slopes(c) @ self.C.T
            c = c - update
            if update.norm() <= self.settings.tolerance * c.norm():
                break
        self.iterations.append(i + 1)
        self.command = c
        return c

    def info(self):
        its = self.iterations or [0]
        return {"iterations_mean": round(sum(its) / len(its), 2), "iterations_max": max(its)}
