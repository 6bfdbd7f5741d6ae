"""PO4AO on the controller contract (Nousiainen et al. 2022, A&A 664, A71; the authors' public
code jnousi/PO4AO, ``po4ao/po4ao.py``).

Per frame t: residual voltages r_t = C·w_t; the state is the last n residual voltages
r_t … r_{t−n+1} and the last n − 1 increments a_{t−1} … a_{t−n+1}, as normalised images on
the actuator grid. The command is v_t = leak·v_{t−1} + a_t. The first ``warmup_episodes``
run the integrator, a_t = −g·r_t, plus projected random-sign noise whose std falls linearly
to 0 over the warm-up (their ``run_episode_warmup``); then each frame is one forward pass of
the policy, a_t = π(state) (``policy.py``), with no search. After the warm-up and after
every later episode the dynamics model (an ensemble of PETS's model module, predicting
r_{t+1} from the state and a_t) is refitted by least squares on every logged frame
(``model = "linear"``), or (``network``, theirs) takes ``model_steps`` gradient steps of MSE
on windows drawn from the whole log (a ``warmup_fraction`` of each batch from the warm-up
frames); then the policy ``policy_steps`` steps of the loss Σ_h mean(r̂_{t+h}²) + λ·mean(a_{t+h−1}²),
backpropagated through the ensemble over ``horizon`` frames from logged states, each step
fed the ensemble mean (their ``train_dynamics``, ``train_policy``).
The settings and their defaults: ``controllers/po4ao/settings.py``.
"""

import copy
import time

import torch

from ..base import Controller, Observation, register
from ..pets.grid import ActuatorGrid
from ..pets.model import ProbabilisticEnsemble
from ..pets.train import fit_linear
from .policy import Policy
from .settings import PO4AOSettings

__all__ = ["PO4AO", "rollout_loss"]


@register
class PO4AO(Controller):
    """The loop and the learning; ``act`` is one policy forward pass once the warm-up is over."""

    name, Settings = "po4ao", PO4AOSettings
    learns = True
    borrowed = {"integrator_gain": "integrator"}

    def reset(self, calibration, rng, settings, device="cpu", dtype=torch.float32, batch=1):
        super().reset(calibration, rng, settings, device, dtype, batch)
        history = settings.history
        self.C = calibration.tensor("reconstructor", device, dtype)
        self.P = calibration.tensor("projector", device, dtype)
        self.grid = ActuatorGrid(calibration.actuator_index, calibration.n_side, device, dtype)
        n_act = calibration.n_actuators
        zero = torch.zeros(batch, n_act, device=device, dtype=dtype)
        self.command = zero
        self.residuals = [zero] * history  # r_t … r_{t−n+1}
        self.increments = [zero] * (history - 1)  # a_{t−1} … a_{t−n+1}
        self.r_log, self.a_log = [], []  # per frame (B, n_act): r_t, a_t
        self.episode, self.warmup_frames = 0, None
        self.model, self.policy, self.scales = None, None, None

    # -- acting ------------------------------------------------------------------
    def act(self, obs: Observation) -> torch.Tensor:
        s = self.settings
        r = obs.slopes @ self.C.T
        self.residuals = [r] + self.residuals[:-1]
        if self.policy is None:  # warm-up: the integrator plus noise of a falling std
            std = s.explore_std_m * max(0.0, 1.0 - self.episode / s.warmup_episodes)
            sign = torch.randn(self.command.shape, generator=self.rng, device=self.device, dtype=self.dtype).sign()
            a = -s.integrator_gain * r + (std * sign) @ self.P.T
        else:
            with torch.inference_mode():
                a = self.policy(self._policy_input()) * self.scales[1]
        self.command = s.leak * self.command + a
        self.r_log.append(r)
        self.a_log.append(a)
        self.increments = [a] + self.increments[:-1]
        return self.command

    def _policy_input(self) -> torch.Tensor:
        sr, sa = self.scales
        img = self.grid.to_image
        return torch.cat([img(torch.stack(self.residuals, 1)) / sr, img(torch.stack(self.increments, 1)) / sa], 1)

    # -- learning ----------------------------------------------------------------
    def end_episode(self, episode: int) -> dict[str, float]:
        """After the warm-up, train the model and the policy as background work
        (``controllers.base.Background``): the loop runs on the installed policy (or the
        warm-up integrator) until the trained copies are installed."""
        s = self.settings
        self.episode = episode + 1
        if self.episode < s.warmup_episodes:
            return {}
        stats = {}

        def compute():
            trained, out = self._train()
            stats.update(out)
            return trained

        label = "first_training" if self.model is None else "training"  # the long one (*_steps_warmup), the later ones
        if not self.background.submit(label, compute, self._install):
            return {"train_skipped": 1}  # the last training still runs (real-time mode)
        return stats

    def _install(self, trained) -> None:
        self.model, self.policy, self.model_opt, self.policy_opt, self.scales = trained

    def _train(self):
        """((model, policy, their optimisers, scales), stats): the installed networks trained
        on as copies (built on the first call); no loop state changes."""
        s = self.settings
        t0 = time.perf_counter()
        first = self.model is None
        if first:
            self.warmup_frames = len(self.r_log)
            nets = self._build()
        else:  # one deepcopy, so each optimiser keeps pointing at its own network's copy
            nets = copy.deepcopy((self.model, self.policy, self.model_opt, self.policy_opt, self.scales))
        model, policy, model_opt, policy_opt, scales = nets
        r, a = torch.stack(self.r_log), torch.stack(self.a_log)  # (T, B, n_act)
        windows = Windows(r / scales[0], a / scales[1], self.warmup_frames, s.warmup_fraction)
        if s.model == "linear":
            model_loss = self._fit_linear(model, r / scales[0], a / scales[1])
        else:
            model_loss = self._train_model(model, model_opt, windows, s.model_steps_warmup if first else s.model_steps)
        policy_loss = self._train_policy(policy, policy_opt, model, scales, windows,
                                         s.policy_steps_warmup if first else s.policy_steps)
        return nets, {"model_loss": round(model_loss, 5), "policy_loss": round(policy_loss, 5),
                      "train_seconds": round(time.perf_counter() - t0, 3)}

    def _build(self):
        """Model, policy, their optimisers and the scales (rms of r and a over the warm-up, fixed
        from here on, as the networks train on across episodes), seeded from the run's generator."""
        s = self.settings
        r, a = torch.stack(self.r_log), torch.stack(self.a_log)
        scales = (max(float(r.pow(2).mean().sqrt()), 1e-12), max(float(a.pow(2).mean().sqrt()), 1e-12))
        seed = int(torch.randint(0, 2 ** 31 - 1, (1,), generator=self.rng, device=self.device))
        with torch.random.fork_rng(devices=[self.device] if self.device.type == "cuda" else []):
            torch.manual_seed(seed)
            # their ConvDynamics: the mean of r_{t+1}; the linear model is the ensemble's linear skip map
            # alone (its hidden path zeroed), so that path is built at its smallest: one map
            linear = s.model == "linear"
            model = ProbabilisticEnsemble(s.members, 1 if linear else s.hidden, action_input=True,
                                          predicts_change=False, linear_skip=linear, in_channels=2 * s.history)
            policy = Policy(s.history, s.hidden, self.grid, self.P, s.action_clip_m / scales[1])
        model.to(self.device, self.dtype)
        policy.to(self.device, self.dtype)
        return (model, policy, torch.optim.Adam(model.parameters(), lr=s.model_lr),
                torch.optim.Adam(policy.net.parameters(), lr=s.policy_lr), scales)

    def _train_model(self, model, opt, windows: "Windows", steps: int) -> float:
        """MSE of every member's mean r̂_{t+1} on its own batch of windows, active pixels."""
        s, e, mask = self.settings, self.settings.members, self.grid.mask
        model.train()
        loss = torch.zeros(())
        for _ in range(steps):
            r, a = windows.sample(s.batch_size * e, self.rng, s.history + 1)  # (N, n + 1, n_act) each, oldest first
            x = model_input(self.grid, r[:, :-1], a[:, :-1]).view(e, s.batch_size, -1, *mask.shape).transpose(0, 1)
            mean, _ = model(x)  # (b, E, H, W)
            target = self.grid.to_image(r[:, -1]).view(e, s.batch_size, *mask.shape).transpose(0, 1)
            loss = ((mean - target) ** 2 * mask).sum() / (mask.sum() * mean.shape[0] * e)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), s.clip_norm)
            opt.step()
        model.eval()
        return float(loss.detach())

    def _fit_linear(self, model, r: torch.Tensor, a: torch.Tensor) -> float:
        """Least squares of r_{t+1} on every logged window (T, B, n_act normalised), PETS's
        ``fit_linear``; its residual variance (normalised units)."""
        n = self.settings.history
        t = torch.arange(n - 1, r.shape[0] - 1, device=r.device)
        win = t[:, None] + torch.arange(-n + 1, 1, device=r.device)  # (S, n): t−n+1 … t
        rw, aw = r[win].transpose(1, 2).flatten(0, 1), a[win].transpose(1, 2).flatten(0, 1)  # (S·B, n, n_act)
        target = r[t + 1].flatten(0, 1)
        return fit_linear(model, model_input(self.grid, rw, aw), self.grid.to_image(target), self.grid.mask).losses[0]

    def _train_policy(self, policy, opt, model, scales, windows: "Windows", steps: int) -> float:
        s = self.settings
        weight = s.action_penalty * (scales[1] / scales[0]) ** 2  # λ in the normalised units
        for p in model.parameters():
            p.requires_grad_(False)
        policy.train()
        loss = torch.zeros(())
        for _ in range(steps):
            r, a = windows.sample(s.batch_size, self.rng, s.history)  # a_t of the window's last frame unused
            loss = rollout_loss(policy, model, self.grid, r, a[:, :-1], s.horizon, weight)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
        for p in model.parameters():
            p.requires_grad_(True)
        policy.eval()
        return float(loss.detach())

    def info(self) -> dict:
        return {"integrator_gain": self.settings.integrator_gain}


def model_input(grid: ActuatorGrid, r: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
    """The model's 2n input channels (N, 2n, H, W) from windows r (N, n, n_act) = r_{t−n+1} …
    r_t and a (N, n, n_act) = a_{t−n+1} … a_t, oldest first: r_t … r_{t−n+1}, a_{t−1} …
    a_{t−n+1}, then a_t (the policy's input is the first 2n − 1)."""
    return torch.cat([grid.to_image(r.flip(1)), grid.to_image(a[:, :-1].flip(1)), grid.to_image(a[:, -1:])], 1)


def rollout_loss(policy: Policy, model: ProbabilisticEnsemble, grid: ActuatorGrid, r: torch.Tensor,
                 a: torch.Tensor, horizon: int, weight: float) -> torch.Tensor:
    """The policy's loss from windows r (N, n, n_act) = r_{t−n+1} … r_t and a (N, n − 1, n_act)
    = a_{t−n+1} … a_{t−1}, normalised: Σ_h [mean over members and active pixels of r̂²_{t+h}
    + weight·mean(a²_{t+h−1})], averaged over the windows; the rollout goes on with the
    ensemble mean. Differentiable in the policy's parameters."""
    mask, e = grid.mask, model.members
    loss = 0.0
    for _ in range(horizon):
        x = model_input(grid, r, torch.cat([a, torch.zeros_like(a[:, :1])], 1))[:, :-1]
        act = policy(x)
        mean, _ = model(torch.cat([x, grid.to_image(act).unsqueeze(1)], 1).unsqueeze(1).expand(-1, e, -1, -1, -1))
        if model.predicts_change:  # the mean is of r_{t+1} − r_t
            mean = mean + x[:, :1]
        loss = loss + (mean ** 2 * mask).sum() / (mask.sum() * e * mean.shape[0]) + weight * act.pow(2).mean()
        r = torch.cat([r[:, 1:], grid.to_vector(mean.mean(1)).unsqueeze(1)], 1)
        a = torch.cat([a[:, 1:], act.unsqueeze(1)], 1)
    return loss / horizon


class Windows:
    """Windows of consecutive logged frames, r and a (T, B, n_act) normalised, for training:
    ``fraction`` of each batch from the first ``warmup`` frames, the rest from all."""

    def __init__(self, r, a, warmup, fraction):
        self.r, self.a, self.warmup, self.fraction = r, a, warmup, fraction

    def sample(self, n: int, generator: torch.Generator, length: int) -> tuple[torch.Tensor, torch.Tensor]:
        """n windows of ``length`` consecutive frames, r and a (n, length, n_act), oldest first,
        each from a random loop of the batch."""
        t, b = self.r.shape[:2]
        n_warm = int(round(n * self.fraction))
        dev = generator.device
        start = torch.cat([torch.randint(0, self.warmup - length + 1, (n_warm,), generator=generator, device=dev),
                           torch.randint(0, t - length + 1, (n - n_warm,), generator=generator, device=dev)])
        loop = torch.randint(0, b, (n,), generator=generator, device=dev)
        idx = (start[:, None] + torch.arange(length, device=dev)).to(self.r.device)
        loop = loop.to(self.r.device)[:, None]
        r, a = self.r[idx, loop], self.a[idx, loop]
        return r, a
