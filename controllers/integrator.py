"""Classical integrator: v_t = v_{t−1} − g·C·w_t (the minus: C estimates the command
that reproduces the residual, which the DM must cancel; docs/CONVENTIONS.md)."""

import torch

from .base import Controller, Observation, per_loop, register, rounded

__all__ = ["Integrator"]


@register
class Integrator(Controller):
    name = "integrator"
    tunable = "gain"
    #: gain 0 means "use the gain tuned for this scenario and profile" (``aobench tune``).
    defaults = {"gain": 0.0}

    def reset(self, calibration, rng, settings, device="cpu", dtype=torch.float32, batch=1):
        super().reset(calibration, rng, settings, device, dtype, batch)
        self.C = calibration.tensor("reconstructor", device, dtype)
        self.gain = per_loop(settings["gain"], device, dtype)  # a (B,) gain tunes B loops at once
        self.command = torch.zeros(batch, calibration.n_actuators, device=device, dtype=dtype)

    def act(self, obs: Observation) -> torch.Tensor:
        self.command = self.command - self.gain * (obs.slopes @ self.C.T)
        return self.command

    def info(self):
        return {"gain": rounded(self.gain)}
