"""A leaky integrator, v_t = (1 − leak)·v_{t−1} − gain·C·w_t, as an out-of-tree aobench controller."""

from dataclasses import dataclass

import torch

from controllers.base import Controller, PerLoop, Settings, per_loop, rounded
from suite.config import require


@dataclass(frozen=True)
class LeakySettings(Settings):
    gain: PerLoop = 0.0  # 0 means: grid-search it (aobench tune), cached per scenario
    leak: float = 0.01  # fraction of the command forgotten per frame

    def check(self, key):
        require(0 <= self.leak < 1, f"{key}.leak", f"must be in [0, 1), got {self.leak}")


class LeakyIntegrator(Controller):
    name = "leaky"
    tunable = "gain"
    Settings = LeakySettings

    def reset(self, calibration, rng, settings, device="cpu", dtype=torch.float32, batch=1):
        super().reset(calibration, rng, settings, device, dtype, batch)
        self.reconstructor = calibration.tensor("reconstructor", device, dtype)  # (n_act, n_slopes) m/px
        self.gain = per_loop(settings.gain, device, dtype)  # a number, or (B, 1) when tuning
        self.keep = 1.0 - settings.leak
        self.command = torch.zeros(batch, calibration.n_actuators, device=device, dtype=dtype)

    def act(self, obs):
        residual = obs.slopes @ self.reconstructor.T  # (B, n_act) m
        self.command = self.keep * self.command - self.gain * residual
        return self.command

    def info(self):
        return {"gain": rounded(self.gain), "leak": self.settings.leak}
