"""PETS on the controller contract (Nousiainen et al. 2021, Algorithms 1–2).

Per frame t: residual voltages r_t = C·w_t (the paper's ΔV); state = the last 4 commands
v_{t−1} … v_{t−4} and the last 4 residual voltages r_t … r_{t−3}, as images on the
actuator grid. Action a_t = P·Δv (a command increment, projected onto the control
space); v_t = v_{t−1} + a_t. The first episode sends zero-mean Gaussian random voltages
(std ``explore_std_m``, projected; the paper's "random actions (DM control voltages)"),
or with ``first_episode = "integrator"`` the tuned integrator plus Gaussian increments;
after each episode (during the evaluation too) the ensemble is re-initialised and
retrained on every frame so far (or the last ``window_frames``); every later frame plans
with CEM (controllers/pets/planner.py).
The settings and their defaults: ``controllers/pets/settings.py``.
"""

import copy
import math
import time
from dataclasses import replace

import torch

from suite.errors import ConfigError
from ..base import Controller, Observation, register
from .grid import ActuatorGrid
from .model import ProbabilisticEnsemble
from .optimal import OptimalPlanner
from .planner import Scales, cem_settings, compile_unavailable, cpu_kernel_unavailable, plan
from .settings import PETSSettings
from .train import fit_linear, split, train_ensemble

__all__ = ["PETS"]

HISTORY = 4  # m = k = 4 frames of commands and of residual voltages (the paper's table 2)


@register
class PETS(Controller):
    name = "pets"
    learns = True
    borrowed = {"integrator_gain": "integrator"}
    Settings = PETSSettings

    def reset(self, calibration, rng, settings, device="cpu", dtype=torch.float32, batch=1):
        super().reset(calibration, rng, settings, device, dtype, batch)
        s = settings
        if s.compile and (why := compile_unavailable(device)):
            raise ConfigError(f"controllers.pets.compile: {why}; set it to false")
        self.C = calibration.tensor("reconstructor", device, dtype)
        self.P = calibration.tensor("projector", device, dtype)
        self.grid = ActuatorGrid(calibration.actuator_index, calibration.n_side, device, dtype)
        # the CPU kernel plans on the CPU; on CUDA the torch path, whose one pass takes every particle
        self.cem = replace(cem_settings(s), cpu_kernel=s.cpu_kernel and torch.device(device).type == "cpu")
        shape = ProbabilisticEnsemble.shape_of(**s.network())
        if self.cem.cpu_kernel and (why := cpu_kernel_unavailable(self.cem, device, shape)):
            raise ConfigError(f"controllers.pets.cpu_kernel: {why}; set it to false")
        n_act = calibration.n_actuators
        zero = torch.zeros(batch, n_act, device=device, dtype=dtype)
        self.command, self.action = zero, zero
        self.last_plan = zero.unsqueeze(1).expand(-1, s.horizon, -1)  # a_{t−1} … a_{t+T−2} (m)
        self.commands = [zero] * HISTORY  # v_{t−1} … v_{t−4}
        self.residuals = [zero] * HISTORY  # r_t … r_{t−3} (after this frame's measurement)
        cap = s.window_frames or 1024  # 0: every frame, in a log that doubles when full
        self.r_log = torch.zeros(cap, batch, n_act, device=device, dtype=dtype)  # r_t
        self.v_log = torch.zeros(cap, batch, n_act, device=device, dtype=dtype)  # v_t
        self.frames = 0
        self.model, self.scales, self.optimal = None, None, None

    # -- acting ------------------------------------------------------------------
    def act(self, obs: Observation) -> torch.Tensor:
        r = obs.slopes @ self.C.T
        self.residuals = [r] + self.residuals[:-1]
        if self.model is None:  # first episode: exploration
            noise = torch.randn(self.command.shape, generator=self.rng, device=self.device, dtype=self.dtype)
            noise = (noise * self.settings.explore_std_m) @ self.P.T
            if self.settings.first_episode == "random":  # zero-mean Gaussian voltages
                a = noise - self.command
            else:  # the integrator, with zero-mean Gaussian increments added
                a = -self.settings.integrator_gain * r + noise
        else:
            a = self._plan()
        self.command = self.command + a
        self.action = a
        if not self.settings.window_frames and self.frames == self.r_log.shape[0]:
            self.r_log, self.v_log = (torch.cat([x, torch.zeros_like(x)]) for x in (self.r_log, self.v_log))
        slot = self.frames % self.r_log.shape[0]
        self.r_log[slot], self.v_log[slot] = r, self.command
        self.frames += 1
        self.commands = [self.command] + self.commands[:-1]
        return self.command

    def _plan(self) -> torch.Tensor:
        v = torch.stack(self.commands, 1)  # (B, 4, n_act): v_{t−1} … v_{t−4}
        r = torch.stack(self.residuals, 1)  # r_t … r_{t−3}
        state = state_images(self.grid, v, r, self.scales)
        if self.optimal is not None:
            self.last_plan = self.optimal(state)
            return self.last_plan[:, 0]
        with torch.inference_mode():
            self.last_plan = plan(self.model, self.grid, self.P, state, self._initial_plan(), self.scales, self.cem,
                                  self.rng)
        return self.last_plan[:, 0]

    def _initial_plan(self) -> torch.Tensor:
        """CEM's initial mean (B, T, n_act) in m, as ``initial_mean`` says."""
        rule = self.settings.initial_mean
        if rule == "previous":  # μ ← a_{t−1} at every step (the paper's Algorithm 2)
            return self.action.unsqueeze(1).expand_as(self.last_plan).contiguous()
        if rule == "shift":  # the last plan one step on, padded with 0 (mbrl-lib's TrajectoryOptimizer)
            return torch.cat([self.last_plan[:, 1:], torch.zeros_like(self.last_plan[:, :1])], 1)
        return torch.zeros_like(self.last_plan)

    # -- learning ----------------------------------------------------------------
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
        y = img(r[t + 1] - r[t] if self.settings.predict_change else r[t + 1]) / scales.residual
        return x, y.flatten(0, 1), scales

    def end_episode(self, episode: int) -> dict[str, float]:
        """Train a model on the logged window, as background work (``controllers.base.Background``):
        the loop plans with the last installed model (or explores) until this one is installed."""
        stats = {}

        def compute():
            trained, out = self._train()
            stats.update(out)
            return trained

        if not self.background.submit("training", compute, self._install):
            return {"train_samples": 0, "train_skipped": 1}  # the last training still runs (real-time mode)
        return stats

    def _install(self, trained) -> None:
        if trained is not None:
            self.model, self.scales, self.optimal = trained

    def _train(self):
        """((model, scales, optimal planner) or None, stats) from the logged window; no loop state changes."""
        t0 = time.perf_counter()
        s = self.settings
        if self.frames < HISTORY + 2 + s.batch_size:
            return None, {"train_samples": 0}  # too short to learn from: keep exploring
        goes_on = self.model is not None and not s.reinitialise
        x, y, scales = self._dataset(self.scales if goes_on else None)  # goes on in the units it learned in
        if not (math.isfinite(scales.command * scales.residual * scales.action)
                and bool(torch.isfinite(x).all() and torch.isfinite(y).all())):
            return None, {"train_samples": 0}  # the loop diverged (the runner has opened it): keep the last model
        if goes_on:
            model = copy.deepcopy(self.model).train()  # the installed one plans on meanwhile
        else:
            seed = int(torch.randint(0, 2 ** 31 - 1, (1,), generator=self.rng, device=self.device))
            with torch.random.fork_rng(devices=[self.device] if self.device.type == "cuda" else []):
                torch.manual_seed(seed)
                model = ProbabilisticEnsemble(**s.network())
            model = model.to(self.device, self.dtype)
        if s.model == "linear":
            fit = fit_linear(model, x, y, self.grid.mask, s.holdout)
        else:
            fit = train_ensemble(model, x, y, self.grid.mask, s.epochs, s.batch_size, s.learning_rate, self.rng,
                                 weight_decay=s.weight_decay, holdout=s.holdout, patience=s.patience,
                                 least_squares_start=s.linear_skip)
        optimal = None
        if s.planner == "optimal":
            basis = self.calibration.tensor("kl_basis", self.device, torch.float64)
            optimal = OptimalPlanner(model, self.grid, basis, scales, s.horizon, s.action_penalty)
        out = {"train_loss": round(fit.losses[-1], 5), "train_seconds": round(time.perf_counter() - t0, 3),
               "train_samples": int(x.shape[0]), "train_epochs": fit.epochs,
               "train_best_epoch": fit.best_epoch}
        if fit.heldout_mse is not None:  # the held-out one-step error over the target's variance
            variance = float((y[split(x.shape[0], s.holdout):] ** 2 * self.grid.mask).sum()
                             / (self.grid.mask.sum() * (x.shape[0] - split(x.shape[0], s.holdout))))
            out["heldout_nmse"] = round(fit.heldout_mse / max(variance, 1e-30), 5)
        return (model.eval(), scales, optimal), out


def state_images(grid: ActuatorGrid, commands: torch.Tensor, residuals: torch.Tensor, scales: Scales) -> torch.Tensor:
    """The model's 8 state channels (N, 8, H, W), normalised, from commands (N, 4, n_act) =
    v_{t−1} … v_{t−4} and residual voltages (N, 4, n_act) = r_t … r_{t−3}: v_{t−1}, the past
    increments a_{t−1}, a_{t−2}, a_{t−3} (a_{t−i} = v_{t−i} − v_{t−i−1}), then r_t … r_{t−3}.
    The same information as the four commands, in a basis the network can use: in closed loop
    successive commands are nearly equal, and what moves the next residual is their difference."""
    increments = commands[:, :3] - commands[:, 1:]
    return torch.cat([grid.to_image(commands[:, :1]) / scales.command, grid.to_image(increments) / scales.action,
                      grid.to_image(residuals) / scales.residual], 1)


def _rms(x: torch.Tensor) -> float:
    return max(float(x.pow(2).mean().sqrt()), 1e-12)
