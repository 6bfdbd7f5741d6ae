"""The plant as a ``gymnasium.Env``: ``gymnasium.make("aobench/AO-v0", scenario="mag0", profile="ci")``.

Observation: the WFS slopes w_t (n_slopes,) in pixels, or the residual voltages C·w_t
(n_act,) divided by ``action_scale_m`` (``observation="voltages"``). Action: the DM command
increment (n_act,) in units of ``action_scale_m`` (default 1 µm, so ±1 µm per frame at most), in [−1, 1], projected onto the
control space (P) and applied with the plant's 2-frame delay; commands saturate at the
DM stroke. Reward: −‖C·w_{t+1}‖² / (n_act · action_scale_m²), the paper's reward made
O(1). An episode is ``protocol.episode_frames`` steps (truncation); info carries the
true residual rms (m) and the H-band Maréchal Strehl of the frame. ``AOVectorEnv`` steps
``num_envs`` loops as one batched plant.
"""

import gymnasium as gym
import numpy as np
import torch

from scenarios import load_scenario
from .calibration import calibrate
from .metrics import strehl_per_frame, voltage_reward
from .plant import Plant

__all__ = ["AOEnv", "AOVectorEnv", "ENV_ID"]

ENV_ID = "aobench/AO-v0"


class _Loop:
    """What both envs share: the scenario, calibration, spaces and a batched plant (B loops)."""

    def __init__(self, scenario, profile, observation, action_scale_m, max_action, overrides):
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

    def start(self, seed: int, batch: int) -> np.ndarray:
        self.plant = Plant(self.scenario.plant, batch=batch, seed=seed)
        self.command = torch.zeros(batch, self.n_act)
        self.steps = 0
        return self._observe()

    def _observe(self) -> np.ndarray:
        self._w = self.plant.measure()
        obs = self._w if self.kind == "slopes" else (self._w @ self.C.T) / self.scale
        return obs.numpy().astype(np.float32)

    def info(self) -> dict:
        rms = self.plant.rms(self.plant.residual_opd()).numpy().astype(np.float64)
        return {"residual_rms_m": rms, "strehl_h": strehl_per_frame(rms, self.scenario.plant.science_wavelength_m)}

    def step(self, actions) -> tuple[np.ndarray, np.ndarray, bool]:
        """actions (B, n_act) → (observations (B, n), rewards (B,), truncated)."""
        a = np.clip(np.asarray(actions, dtype=np.float32).reshape(self.command.shape),
                    self.action_space.low, self.action_space.high)
        self.command = self.command + (torch.as_tensor(a) * self.scale) @ self.P.T
        self.plant.apply(self.command)
        self.plant.step()
        obs = self._observe()
        reward = voltage_reward(self._w @ self.C.T).numpy().astype(np.float64) / (self.n_act * self.scale ** 2)
        self.steps += 1
        return obs, reward, self.steps >= self.max_steps


class AOEnv(gym.Env):
    """One AO loop. kwargs: scenario, profile, observation ("slopes" | "voltages"),
    action_scale_m, max_action, overrides (``--set`` strings)."""

    metadata = {"render_modes": []}

    def __init__(self, scenario: str = "mag0", profile: str = "ci", observation: str = "slopes",
                 action_scale_m: float = 1e-6, max_action: float = 1.0, overrides=()):
        self.loop = _Loop(scenario, profile, observation, action_scale_m, max_action, overrides)
        self.scenario, self.n_act, self.max_steps = self.loop.scenario, self.loop.n_act, self.loop.max_steps
        self.observation_space, self.action_space = self.loop.observation_space, self.loop.action_space

    def _info(self):
        return {k: float(v[0]) for k, v in self.loop.info().items()}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        obs = self.loop.start(int(self.np_random.integers(0, 2 ** 31 - 1)), batch=1)
        return obs[0], self._info()

    def step(self, action):
        obs, reward, truncated = self.loop.step(np.asarray(action)[None])
        return obs[0], float(reward[0]), False, truncated, self._info()


class AOVectorEnv(gym.vector.VectorEnv):
    """``num_envs`` independent loops stepped as one batched plant (same kwargs as AOEnv).

    ``gymnasium.make_vec(ENV_ID, num_envs=8, vectorization_mode="vector_entry_point")``.
    All loops truncate together after ``protocol.episode_frames`` steps and reset on the
    next step (gymnasium's next-step autoreset: that step returns the first observations,
    reward 0).
    """

    metadata = {"render_modes": [], "autoreset_mode": gym.vector.AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, scenario: str = "mag0", profile: str = "ci", observation: str = "slopes",
                 action_scale_m: float = 1e-6, max_action: float = 1.0, overrides=()):
        self.loop = _Loop(scenario, profile, observation, action_scale_m, max_action, overrides)
        self.num_envs = num_envs
        self.single_observation_space, self.single_action_space = self.loop.observation_space, self.loop.action_space
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, num_envs)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, num_envs)
        self._autoreset = False

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._autoreset = False
        return self.loop.start(int(self.np_random.integers(0, 2 ** 31 - 1)), batch=self.num_envs), self.loop.info()

    def step(self, actions):
        none = np.zeros(self.num_envs, dtype=bool)
        if self._autoreset:
            obs, info = self.reset()
            return obs, np.zeros(self.num_envs), none, none, info
        obs, reward, truncated = self.loop.step(actions)
        self._autoreset = truncated
        return obs, reward, none, np.full(self.num_envs, truncated), self.loop.info()


def register() -> None:
    """Register ``aobench/AO-v0`` (idempotent); also reached via the ``gymnasium.envs`` entry point."""
    if ENV_ID not in gym.registry:
        gym.register(id=ENV_ID, entry_point="suite.gym_env:AOEnv", vector_entry_point="suite.gym_env:AOVectorEnv")


register()
