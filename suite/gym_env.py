"""The plant as a ``gymnasium.Env``: ``gymnasium.make("aobench/AO-v0", scenario="mag0")``.

``import suite`` registers the ids (``suite.gym_registration``: ``aobench/AO-v0`` is the
``ci`` profile, ``aobench/AO-quick-v0`` and ``aobench/AO-paper-v0`` the others, each with
its episode length as ``max_episode_steps``); ``gymnasium.make("suite:aobench/AO-v0")``
imports it for you in a fresh interpreter.

Observation: the WFS slopes w_t (n_slopes,) in pixels, or the residual voltages C·w_t
(n_act,) divided by ``action_scale_m`` (``observation="voltages"``). Action: the DM command
increment (n_act,) in units of ``action_scale_m`` (default 1 µm, so ±1 µm per frame at most), in [−1, 1], projected onto the
control space (P) and applied with the plant's 2-frame delay; commands saturate at the
DM stroke. Reward: −‖C·w_{t+1}‖² / (n_act · action_scale_m²), the paper's reward made
O(1). An episode is ``protocol.episode_frames`` steps (truncation); info carries the
true residual rms (m) and the H-band Maréchal Strehl of the frame. ``AOVectorEnv`` steps
``num_envs`` loops as one batched plant. ``render_mode="rgb_array"``: the residual phase
and the short-exposure H-band PSF side by side (:func:`render_frame`). ``threads``: the
torch threads a step computes with (default 1: RL libraries step many envs in parallel,
and on a shared 2-core machine one thread ran ~90× faster than torch's default).
"""

import gymnasium as gym
import numpy as np
import torch

from scenarios import load_scenario
from .calibration import calibrate
from .contrast import CoronagraphImager
from .gym_registration import ENV_IDS, register
from .metrics import strehl_per_frame, voltage_reward
from .plant import Plant
from .threads import torch_threads

__all__ = ["AOEnv", "AOVectorEnv", "ENV_ID", "ENV_IDS", "register", "render_frame"]

ENV_ID = ENV_IDS["ci"]
RENDER_PIXELS = 256  # height of each panel of a rendered frame, pixels

#: residual-phase panel range, rad at the science wavelength (±π: one wave peak to valley)
_PHASE_RANGE = np.pi
#: PSF panel range, log10 of the intensity over the diffraction-limited peak
_PSF_DECADES = 5.0


def _colour(values: np.ndarray, cmap: str, size: int) -> np.ndarray:
    """(n, n) values in [0, 1] → (size, size, 3) uint8 through a matplotlib colour map
    (nearest-neighbour upsampling, NaN → black)."""
    from matplotlib import colormaps
    idx = (np.arange(size) * values.shape[0]) // size
    v = values[np.ix_(idx, idx)]
    rgb = colormaps[cmap](np.nan_to_num(v, nan=0.0))[..., :3]
    rgb[np.isnan(v)] = 0.0
    return (rgb * 255).round().astype(np.uint8)


def render_frame(opd: np.ndarray, mask: np.ndarray, imager: CoronagraphImager, wavelength_m: float,
                 size: int = RENDER_PIXELS) -> np.ndarray:
    """One frame as an RGB image (size, 2·size, 3) uint8: left the residual phase
    2π·OPD/λ (piston removed, ±π rad, black outside the pupil, colour map ``RdBu_r``),
    right the short-exposure PSF |FFT(P·e^{iφ})|² over the diffraction-limited peak, on
    a log scale of ``_PSF_DECADES`` decades (colour map ``inferno``), ±``imager`` field."""
    inside = mask > 0
    phase = 2 * np.pi * (opd - opd[inside].mean()) / wavelength_m
    phase_panel = np.where(inside, np.clip(phase / (2 * _PHASE_RANGE) + 0.5, 0, 1), np.nan)
    _, direct = imager.images(torch.as_tensor(opd, dtype=torch.float32)[None])
    _, perfect = imager.images(torch.zeros(1, *opd.shape))
    psf = (direct[0] / perfect[0].max()).numpy()
    psf_panel = np.clip(np.log10(np.maximum(psf, 1e-30)) / _PSF_DECADES + 1, 0, 1)
    return np.concatenate([_colour(phase_panel, "RdBu_r", size), _colour(psf_panel, "inferno", size)], axis=1)


class _Loop:
    """What both envs share: the scenario, calibration, spaces and a batched plant (B loops)."""

    def __init__(self, scenario, profile, observation, action_scale_m, max_action, overrides, threads):
        if observation not in ("slopes", "voltages"):
            raise ValueError(f"observation must be 'slopes' or 'voltages', got {observation!r}")
        if int(threads) < 1:
            raise ValueError(f"threads must be ≥ 1, got {threads!r}")
        self.threads = int(threads)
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
        with torch_threads(self.threads):
            self.plant = Plant(self.scenario.plant, batch=batch, seed=seed)
            self.command = torch.zeros(batch, self.n_act)
            self.steps = 0
            return self._observe()

    def render(self, loop: int = 0) -> np.ndarray:
        """Loop ``loop``'s current frame as an RGB array (:func:`render_frame`)."""
        with torch_threads(self.threads):
            if not hasattr(self, "_imager"):
                self._imager = CoronagraphImager(self.plant.pupil.mask, self.plant.pupil.n,
                                                 self.scenario.plant.science_wavelength_m)
            opd = self.plant.residual_opd()[loop].numpy().astype(np.float64)
            return render_frame(opd, self.plant.pupil.mask, self._imager, self.scenario.plant.science_wavelength_m)

    def _observe(self) -> np.ndarray:
        self._w = self.plant.measure()
        obs = self._w if self.kind == "slopes" else (self._w @ self.C.T) / self.scale
        return obs.numpy().astype(np.float32)

    def info(self) -> dict:
        with torch_threads(self.threads):
            rms = self.plant.rms(self.plant.residual_opd()).numpy().astype(np.float64)
        return {"residual_rms_m": rms, "strehl_h": strehl_per_frame(rms, self.scenario.plant.science_wavelength_m)}

    def step(self, actions) -> tuple[np.ndarray, np.ndarray, bool]:
        """actions (B, n_act) → (observations (B, n), rewards (B,), truncated)."""
        with torch_threads(self.threads):
            return self._step(actions)

    def _step(self, actions):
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
    action_scale_m, max_action, overrides (``--set`` strings), threads (torch threads of
    a step, default 1), render_mode (None | "rgb_array")."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 25}

    def __init__(self, scenario: str = "mag0", profile: str = "ci", observation: str = "slopes",
                 action_scale_m: float = 1e-6, max_action: float = 1.0, overrides=(), threads: int = 1,
                 render_mode: str | None = None):
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.render_mode = render_mode
        self.loop = _Loop(scenario, profile, observation, action_scale_m, max_action, overrides, threads)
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

    def render(self):
        """``render_mode="rgb_array"``: (256, 512, 3) uint8, the residual phase and the PSF."""
        if self.render_mode != "rgb_array":
            return None
        return self.loop.render(0)


def _info_with_masks(info: dict, n: int) -> dict:
    """gymnasium's vector info: every key ``k`` beside ``_k``, which loops have it (all)."""
    return {**info, **{f"_{k}": np.ones(n, dtype=bool) for k in info}}


class AOVectorEnv(gym.vector.VectorEnv):
    """``num_envs`` independent loops stepped as one batched plant (same kwargs as AOEnv).

    ``gymnasium.make_vec("aobench/AO-v0", num_envs=8, vectorization_mode="vector_entry_point")``.
    All loops truncate together after ``max_episode_steps`` (the id's, by default the
    profile's ``protocol.episode_frames``) and reset on the next step (gymnasium's
    next-step autoreset: that step returns the first observations, reward 0).
    ``reset(seed=[s0, s1, ...])`` (one per loop) seeds the batch with the whole list
    (``numpy.random.SeedSequence``): the same list gives the same loops, but loop i is not
    the single env of seed s_i, because one batched plant draws every loop's turbulence
    and noise from one stream. ``render()`` shows loop 0.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 25, "autoreset_mode": gym.vector.AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, scenario: str = "mag0", profile: str = "ci", observation: str = "slopes",
                 action_scale_m: float = 1e-6, max_action: float = 1.0, overrides=(), threads: int = 1,
                 render_mode: str | None = None, max_episode_steps: int | None = None):
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.render_mode = render_mode
        self.loop = _Loop(scenario, profile, observation, action_scale_m, max_action, overrides, threads)
        if max_episode_steps is not None:
            if int(max_episode_steps) < 1:
                raise ValueError(f"max_episode_steps must be ≥ 1, got {max_episode_steps!r}")
            self.loop.max_steps = int(max_episode_steps)
        self.num_envs = num_envs
        self.single_observation_space, self.single_action_space = self.loop.observation_space, self.loop.action_space
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, num_envs)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, num_envs)
        self._autoreset = False

    def reset(self, *, seed=None, options=None):
        if isinstance(seed, (list, tuple, np.ndarray)):
            if len(seed) != self.num_envs:
                raise ValueError(f"reset(seed=...): {len(seed)} seeds for {self.num_envs} loops")
            if any(s is None for s in seed):
                seed = None if all(s is None for s in seed) else [0 if s is None else int(s) for s in seed]
            if seed is not None:
                seed = int(np.random.SeedSequence([int(s) for s in seed]).generate_state(1)[0])
        super().reset(seed=seed)
        self._autoreset = False
        obs = self.loop.start(int(self.np_random.integers(0, 2 ** 31 - 1)), batch=self.num_envs)
        return obs, _info_with_masks(self.loop.info(), self.num_envs)

    def step(self, actions):
        none = np.zeros(self.num_envs, dtype=bool)
        if self._autoreset:
            obs, info = self.reset()
            return obs, np.zeros(self.num_envs), none, none, info
        obs, reward, truncated = self.loop.step(actions)
        self._autoreset = truncated
        return obs, reward, none, np.full(self.num_envs, truncated), _info_with_masks(self.loop.info(), self.num_envs)

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        return self.loop.render(0)


register()
