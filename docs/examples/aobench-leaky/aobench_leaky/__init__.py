"""A leaky integrator, v_t = (1 − leak)·v_{t−1} − gain·C·w_t, as an out-of-tree aobench controller."""

import torch

from controllers.base import Controller, per_loop, rounded


class LeakyIntegrator(Controller):
    name = "leaky"
    tunable = "gain"  # 0 means: grid-search it (aobench tune), cached per scenario
    defaults = {"gain": 0.0, "leak": 0.01}

    def reset(self, calibration, rng, settings, device="cpu", dtype=torch.float32, batch=1):
        super().reset(calibration, rng, settings, device, dtype, batch)
        self.reconstructor = calibration.tensor("reconstructor", device, dtype)  # (n_act, n_slopes) m/px
        self.gain = per_loop(settings["gain"], device, dtype)  # a number, or (B, 1) when tuning
        self.keep = 1.0 - float(settings["leak"])
        self.command = torch.zeros(batch, calibration.n_actuators, device=device, dtype=dtype)

    def act(self, obs):
        residual = obs.slopes @ self.reconstructor.T  # (B, n_act) m
        self.command = self.keep * self.command - self.gain * residual
        return self.command

    def info(self):
        return {"gain": rounded(self.gain), "leak": float(self.settings["leak"])}
