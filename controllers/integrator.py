"""Classical integrator: v_t = v_{t−1} − g·C·w_t (the minus: C estimates the command
that reproduces the residual, which the DM must cancel; docs/CONVENTIONS.md)."""

from dataclasses import dataclass

import torch

from suite.config import require
from .base import Controller, Observation, PerLoop, Settings, per_loop, per_loop_values, register, rounded

__all__ = ["Integrator", "IntegratorSettings"]


@dataclass(frozen=True)
class IntegratorSettings(Settings):
    #: loop gain g (dimensionless); 0: the gain tuned for this scenario and profile (``aobench tune``)
    gain: PerLoop = 0.0

    def check(self, key):
        require(all(g >= 0 for g in per_loop_values(self.gain)), f"{key}.gain", f"must be ≥ 0, got {self.gain}")


@register
class Integrator(Controller):
    name = "integrator"
    tunable = "gain"
    Settings = IntegratorSettings

    def reset(self, calibration, rng, settings, device="cpu", dtype=torch.float32, batch=1):
        super().reset(calibration, rng, settings, device, dtype, batch)
        self.C = calibration.tensor("reconstructor", device, dtype)
        self.gain = per_loop(settings.gain, device, dtype)  # a (B,) gain tunes B loops at once
        self.command = torch.zeros(batch, calibration.n_actuators, device=device, dtype=dtype)

    def act(self, obs: Observation) -> torch.Tensor:
        self.command = self.command - self.gain * (obs.slopes @ self.C.T)
        return self.command

    def info(self):
        return {"gain": rounded(self.gain)}
