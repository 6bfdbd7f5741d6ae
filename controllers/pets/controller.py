"""PETS on the controller contract (Nousiainen et al. 2021, Algorithms 1–2).

Per frame t: residual voltages r_t = C·w_t (the paper's ΔV); state = the last 4 commands
v_{t−1} … v_{t−4} and the last 4 residual voltages r_t … r_{t−3}, as images on the
actuator grid. Action a_t = P·Δv (a command increment, projected onto the control
space); v_t = v_{t−1} + a_t. The first episode sends zero-mean Gaussian random voltages
(std ``explore_std_m``, projected; the paper's "random actions (DM control voltages)"),
or with ``first_episode = "integrator"`` the tuned integrator plus Gaussian increments;
after each episode the ensemble is re-initialised and retrained on the last ``window``
frames; every later frame plans with CEM (controllers/pets/planner.py).
"""

import time

import torch

from suite.errors import ConfigError
from ..base import Controller, Observation, register
from .grid import ActuatorGrid
from .model import ProbabilisticEnsemble
from .planner import CEMSettings, ModalSampling, Scales, compile_unavailable, cpu_kernel_unavailable, plan
from .train import train_ensemble

__all__ = ["PETS"]

HISTORY = 4  # m = k = 4 frames of commands and of residual voltages (the paper's table 2)
#: ``reward``, what the planner minimises: ``voltage`` the paper's −‖C·w‖² (C = B(DB)⁺,
#: SPEC §4), whose voltages weigh a KL mode by its voltage norm per m of OPD (at ci 3 for
#: tip-tilt, 220 for the last mode); ``modal`` −‖B⁺C·w‖² = −‖(DB)⁺w‖², the residual's KL
#: coefficients (pupil rms in m each: the WFS's estimate of the residual variance that
#: Maréchal's Strehl depends on). ``sampling``, how CEM draws actions: ``voltage`` i.i.d. per
#: actuator, projected with P (the paper's); ``modal`` i.i.d. KL coefficients (ModalSampling).
SPACES = ("voltage", "modal")
#: how the first episode explores: ``integrator`` the integrator plus Gaussian increments,
#: ``random`` zero-mean Gaussian voltages
FIRST_EPISODES = ("integrator", "random")
#: where each step's CEM starts: ``previous`` the previous action a_{t−1} (the paper's), ``zero``
#: no change
INITIAL_MEANS = ("previous", "zero")
#: how the planner takes r̂ from N(μ, σ²) (planner._noise): ``mean`` r̂ = μ (default);
#: ``expected`` r̂ = μ, ranked by the expected reward −E‖r̂‖² = −‖μ‖² − Σσ²; ``common`` and
#: ``particle`` draw r̂ = μ + σε, one ε per member or per particle
PROPAGATIONS = ("mean", "expected", "common", "particle")


@register
class PETS(Controller):
    name = "pets"
    learns = True
    borrowed = {"integrator_gain": "integrator"}
    #: the paper's values; the ci and quick profiles reduce particles, iterations, epochs
    #: (scenarios/profiles/*.toml, docs/CONTROLLERS.md).
    defaults = {"members": 3, "hidden": 8, "particles": 2000, "elites": 200, "iterations": 20,
                "horizon": 2, "init_std": 1.0, "epochs": 40, "batch_size": 64, "lr": 1e-3,
                "window": 8000, "explore_std_m": 50e-9, "first_episode": "integrator", "integrator_gain": 0.0,
                "action_input": True, "propagation": "mean", "predict_change": True, "linear_skip": True,
                "member_average": True, "compile": False, "cpu_kernel": False, "reward": "voltage",
                "sampling": "voltage", "initial_mean": "previous", "reinitialise": True}

    def reset(self, calibration, rng, settings, device="cpu", dtype=torch.float32, batch=1):
        super().reset(calibration, rng, settings, device, dtype, batch)
        s = settings
        for key, choices in (("first_episode", FIRST_EPISODES), ("reward", SPACES), ("sampling", SPACES),
                             ("initial_mean", INITIAL_MEANS), ("propagation", PROPAGATIONS)):
            if s[key] not in choices:
                raise ConfigError(f"controllers.pets.{key}: {s[key]!r}; valid choices: {', '.join(choices)}")
        if s["compile"] and (why := compile_unavailable(device)):
            raise ConfigError(f"controllers.pets.compile: {why}; set it to false")
        self.C = calibration.tensor("reconstructor", device, dtype)
        self.P = calibration.tensor("projector", device, dtype)
        self.grid = ActuatorGrid(calibration.actuator_index, calibration.n_side, device, dtype)
        kl = calibration.tensor("kl_basis", device, torch.float64)
        self.reward_map = None if s["reward"] == "voltage" else modal_reward_map(self.grid, kl)
        self.sampling = None if s["sampling"] == "voltage" else ModalSampling.from_kl(kl, dtype)
        self.cem = CEMSettings.for_ensemble(int(s["particles"]), int(s["members"]), int(s["elites"]),
                                            int(s["iterations"]), int(s["horizon"]), float(s["init_std"]),
                                            propagation=str(s["propagation"]), averaged=bool(s["member_average"]),
                                            compiled=bool(s["compile"]), cpu_kernel=bool(s["cpu_kernel"]),
                                            warm_start=s["initial_mean"] == "previous")
        shape = ProbabilisticEnsemble.shape_of(**self._network())
        if s["cpu_kernel"] and (why := cpu_kernel_unavailable(self.cem, device, s["reward"] == "modal", shape)):
            raise ConfigError(f"controllers.pets.cpu_kernel: {why}; set it to false")
        n_act = calibration.n_actuators
        zero = torch.zeros(batch, n_act, device=device, dtype=dtype)
        self.command, self.action = zero, zero
        self.commands = [zero] * HISTORY  # v_{t−1} … v_{t−4}
        self.residuals = [zero] * HISTORY  # r_t … r_{t−3} (after this frame's measurement)
        cap = int(s["window"])
        self.r_log = torch.zeros(cap, batch, n_act, device=device, dtype=dtype)  # r_t
        self.v_log = torch.zeros(cap, batch, n_act, device=device, dtype=dtype)  # v_t
        self.frames = 0
        self.model, self.scales = None, None

    # -- acting ------------------------------------------------------------------
    def act(self, obs: Observation) -> torch.Tensor:
        r = obs.slopes @ self.C.T
        self.residuals = [r] + self.residuals[:-1]
        if self.model is None:  # first episode: exploration
            noise = torch.randn(self.command.shape, generator=self.rng, device=self.device, dtype=self.dtype)
            noise = (noise * float(self.settings["explore_std_m"])) @ self.P.T
            if self.settings["first_episode"] == "random":  # zero-mean Gaussian voltages
                a = noise - self.command
            else:  # the integrator, with zero-mean Gaussian increments added
                a = -float(self.settings["integrator_gain"]) * r + noise
        else:
            a = self._plan()
        self.command = self.command + a
        self.action = a
        slot = self.frames % self.r_log.shape[0]
        self.r_log[slot], self.v_log[slot] = r, self.command
        self.frames += 1
        self.commands = [self.command] + self.commands[:-1]
        return self.command

    def _plan(self) -> torch.Tensor:
        v = torch.stack(self.commands, 1)  # (B, 4, n_act): v_{t−1} … v_{t−4}
        r = torch.stack(self.residuals, 1)  # r_t … r_{t−3}
        state = state_images(self.grid, v, r, self.scales)
        with torch.inference_mode():
            return plan(self.model, self.grid, self.P, state, self.action, self.scales, self.cem, self.rng,
                        self.reward_map, self.sampling)

    # -- learning ----------------------------------------------------------------
    def _network(self) -> dict:
        """The ensemble's constructor arguments from the settings."""
        s = self.settings
        return {"members": int(s["members"]), "hidden": int(s["hidden"]), "action_input": bool(s["action_input"]),
                "predicts_change": bool(s["predict_change"]), "linear_skip": bool(s["linear_skip"])}

    def _dataset(self, scales: Scales | None = None):
        """Inputs (S, 9, H, W) and targets (S, H, W) from the logged window, normalised by
        ``scales`` (None: the window's own rms), and the scales."""
        n = min(self.frames, self.r_log.shape[0])
        order = (torch.arange(self.frames - n, self.frames, device=self.device) % self.r_log.shape[0])
        r, v = self.r_log[order], self.v_log[order]  # (T, B, n_act), oldest first
        t = torch.arange(HISTORY, n - 1, device=self.device)  # frames with a full history and a next frame
        a = v[t] - v[t - 1]
        cmds = torch.stack([v[t - 1 - i] for i in range(HISTORY)], 2)  # (S, B, 4, n_act)
        ress = torch.stack([r[t - i] for i in range(HISTORY)], 2)
        if scales is None:
            scales = Scales(command=_rms(v), residual=_rms(r), action=_rms(a))
        img = self.grid.to_image
        x = torch.cat([state_images(self.grid, cmds.flatten(0, 1), ress.flatten(0, 1), scales),
                       img(a.flatten(0, 1)).unsqueeze(1) / scales.action], 1)
        y = img(r[t + 1] - r[t] if self.settings["predict_change"] else r[t + 1]) / scales.residual
        return x, y.flatten(0, 1), scales

    def end_episode(self, episode: int) -> dict[str, float]:
        t0 = time.perf_counter()
        if self.frames < HISTORY + 2 + int(self.settings["batch_size"]):
            return {"train_samples": 0}  # too short to learn from: keep exploring
        goes_on = self.model is not None and not self.settings["reinitialise"]
        x, y, scales = self._dataset(self.scales if goes_on else None)  # goes on in the units it learned in
        if goes_on:
            model = self.model.train()
        else:
            seed = int(torch.randint(0, 2 ** 31 - 1, (1,), generator=self.rng, device=self.device))
            with torch.random.fork_rng(devices=[self.device] if self.device.type == "cuda" else []):
                torch.manual_seed(seed)
                model = ProbabilisticEnsemble(**self._network())
            model = model.to(self.device, self.dtype)
        losses = train_ensemble(model, x, y, self.grid.mask, int(self.settings["epochs"]),
                                int(self.settings["batch_size"]), float(self.settings["lr"]), self.rng)
        self.model, self.scales = model.eval(), scales
        return {"train_loss": round(losses[-1], 5), "train_seconds": round(time.perf_counter() - t0, 3),
                "train_samples": int(x.shape[0])}


def state_images(grid: ActuatorGrid, commands: torch.Tensor, residuals: torch.Tensor, scales: Scales) -> torch.Tensor:
    """The model's 8 state channels (N, 8, H, W), normalised, from commands (N, 4, n_act) =
    v_{t−1} … v_{t−4} and residual voltages (N, 4, n_act) = r_t … r_{t−3}: v_{t−1}, the past
    increments a_{t−1}, a_{t−2}, a_{t−3} (a_{t−i} = v_{t−i} − v_{t−i−1}), then r_t … r_{t−3}.
    The same information as the four commands, in a basis the network can use: in closed loop
    successive commands are nearly equal, and what moves the next residual is their difference."""
    increments = commands[:, :3] - commands[:, 1:]
    return torch.cat([grid.to_image(commands[:, :1]) / scales.command, grid.to_image(increments) / scales.action,
                      grid.to_image(residuals) / scales.residual], 1)


def modal_reward_map(grid: ActuatorGrid, kl_basis: torch.Tensor) -> torch.Tensor:
    """B⁺ of the KL basis B (n_act, n_modes), float64, laid out for the planner's ``reward_map``
    (H·W, n_modes): flat residual images · map = their KL coefficients (m of pupil rms each)."""
    return grid.to_image(torch.linalg.pinv(kl_basis).to(grid.mask.dtype)).flatten(-2).T.contiguous()


def _rms(x: torch.Tensor) -> float:
    return max(float(x.pow(2).mean().sqrt()), 1e-12)
