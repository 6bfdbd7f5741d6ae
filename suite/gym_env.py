"""The plant as a ``gymnasium.Env``: ``gymnasium.make("aobench/AO-v0", scenario="mag0", profile="ci")``.

Observation: the WFS slopes w_t (n_slopes,) in pixels, or the residual voltages C·w_t
(n_act,) divided by ``action_scale_m`` (``observation="voltages"``). Action: the DM command
increment (n_act,) in units of ``action_scale_m`` (default 1 µm, so ±1 µm per frame at most), in [−1, 1], projected onto the
control space (P) and applied with the plant's 2-frame delay; commands saturate at the
DM stroke. Reward: −‖C·w_{t+1}‖² / (n_act · action_scale_m²), the paper's reward made
O(1). An episode is ``protocol.episode_frames`` steps (truncation); info carries the
true residual rms (m) and the H-band Maréchal Strehl of the frame.
"""

import gymnasium as gym
import numpy as np
import torch

from scenarios import load_scenario
from .calibration import calibrate
from .metrics import strehl_per_frame
from .plant import Plant

__all__ = ["AOEnv", "ENV_ID"]

ENV_ID = "aobench/AO-v0"


class AOEnv(gym.Env):
    metadata = {"render_modes": []}

    def __init__(self, scenario: str = "mag0", profile: str = "ci", observation: str = "slopes",
                 action_scale_m: float = 1e-6, max_action: float = 1.0, overrides=()):
        if observation not in ("slopes", "voltages"):
            raise ValueError(f"observation must be 'slopes' or 'voltages', got {observation!r}")
        self.scenario = load_scenario(scenario, profile, list(overrides))
        calib = calibrate(self.scenario)
        self.C = torch.as_tensor(calib.reconstructor, dtype=torch.float32)
        self.P = torch.as_tensor(calib.projector, dtype=torch.float32)
        self.n_act, self.scale, self.kind = calib.n_actuators, float(action_scale_m), observation
        if observation == "slopes":  # a centroid stays inside the lenslet's field: ±pixels/2
            half = self.scenario.plant.wfs.pixels / 2
            self.observation_space = gym.spaces.Box(-half, half, (calib.n_slopes,), np.float32)
        else:
            self.observation_space = gym.spaces.Box(-np.inf, np.inf, (calib.n_actuators,), np.float32)
        self.action_space = gym.spaces.Box(-max_action, max_action, (calib.n_actuators,), np.float32)
        self.max_steps = self.scenario.protocol.episode_frames
        self.plant = None

    def _observe(self):
        self._w = self.plant.measure()
        obs = self._w if self.kind == "slopes" else (self._w @ self.C.T) / self.scale
        return obs[0].numpy().astype(np.float32)

    def _info(self):
        rms = float(self.plant.rms(self.plant.residual_opd())[0])
        return {"residual_rms_m": rms,
                "strehl_h": float(strehl_per_frame(np.array([rms]), self.scenario.plant.science_wavelength_m)[0])}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        plant_seed = int(self.np_random.integers(0, 2 ** 31 - 1))
        self.plant = Plant(self.scenario.plant, batch=1, seed=plant_seed)
        self.command = torch.zeros(1, self.n_act)
        self.steps = 0
        return self._observe(), self._info()

    def step(self, action):
        a = torch.as_tensor(np.clip(action, self.action_space.low, self.action_space.high),
                            dtype=torch.float32).reshape(1, -1)
        self.command = self.command + (a * self.scale) @ self.P.T
        self.plant.apply(self.command)
        self.plant.step()
        obs = self._observe()
        reward = -float((self._w @ self.C.T).pow(2).sum()) / (self.n_act * self.scale ** 2)
        self.steps += 1
        return obs, reward, False, self.steps >= self.max_steps, self._info()


def register() -> None:
    """Register ``aobench/AO-v0`` (idempotent); also reached via the ``gymnasium.envs`` entry point."""
    if ENV_ID not in gym.registry:
        gym.register(id=ENV_ID, entry_point="suite.gym_env:AOEnv")


register()
