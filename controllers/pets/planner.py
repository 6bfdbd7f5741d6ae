"""Cross-entropy-method planning through the ensemble with trajectory sampling.

State (normalised images on the actuator grid): commands (B, 4, H, W) = v_{t−1} … v_{t−4},
residuals (B, 4, H, W) = r_t … r_{t−3} with r = C·w. An action is a command increment
a_t (v_t = v_{t−1} + a_t), sampled as a vector (…, n_act), projected onto the control
space with P, laid out on the grid. Particle j of a loop propagates through member
j mod E for the whole horizon (particles are i.i.d., so this is a random assignment):
s_{t+1} ~ N(μ_θ, σ²_θ)(s_t, a_t). Reward −Σ_h ‖r̂_{t+h}‖². The elites
(highest reward) refit the sampling mean and standard deviation; the final mean's first
action is returned. Rewards are computed in normalised units (the ranking is the same).

``plan`` is the fast path: all members in one grouped call, the state's part of the
first convolution computed once per member for every particle, and at the second step
only the channels that differ between particles recomputed. ``plan_reference`` is the
straightforward version kept for the benchmark and the equality test: the full input of
every particle through each member separately, nothing reused.
"""

from dataclasses import dataclass

import torch

from .grid import ActuatorGrid
from .model import ProbabilisticEnsemble

__all__ = ["CEMSettings", "Scales", "cem", "plan", "plan_reference"]


@dataclass(frozen=True)
class CEMSettings:
    particles: int = 2000
    elites: int = 200
    iterations: int = 20
    horizon: int = 2
    init_std: float = 1.0  # initial sampling std of the action, in units of the action scale
    min_std: float = 1e-3

    @classmethod
    def for_ensemble(cls, particles: int, members: int, elites: int, *args) -> "CEMSettings":
        """Particles rounded up to a multiple of the ensemble size (2000 → 2001 for 3 members),
        so that every member propagates the same number; checked against ``elites``."""
        from suite.errors import ConfigError
        if not 0 < elites <= particles or members < 1:
            raise ConfigError(f"controllers.pets: need 0 < elites ({elites}) ≤ particles ({particles}) "
                              f"and members ≥ 1 ({members})")
        return cls(-(-particles // members) * members, elites, *args)


@dataclass(frozen=True)
class Scales:
    """Normalisation: command, residual and action scales (m)."""

    command: float
    residual: float
    action: float


def _sample(mu, std, n_particles, generator, projector):
    """Actions (B, P, T, n_act) ~ N(μ, σ²) projected with P; μ, σ (B, T, n_act)."""
    eps = torch.randn(mu.shape[0], n_particles, *mu.shape[1:], generator=generator,
                      device=mu.device, dtype=mu.dtype)
    return (mu.unsqueeze(1) + std.unsqueeze(1) * eps) @ projector.T


def _refit(actions, reward, n_elites, min_std):
    elite = reward.topk(n_elites, dim=1).indices  # (B, K)
    chosen = actions.gather(1, elite[:, :, None, None].expand(-1, -1, *actions.shape[2:]))
    return chosen.mean(1), chosen.std(1).clamp_min(min_std)


def cem(reward_fn, mu: torch.Tensor, cfg: CEMSettings, generator: torch.Generator,
        projector: torch.Tensor) -> torch.Tensor:
    """Cross-entropy maximisation of reward_fn(actions (B, P, T, n)) → (B, P) from mean μ (B, T, n)."""
    std = torch.full_like(mu, cfg.init_std)
    for _ in range(cfg.iterations):
        actions = _sample(mu, std, cfg.particles, generator, projector)
        mu, std = _refit(actions, reward_fn(actions), cfg.elites, cfg.min_std)
    return mu


def plan(model: ProbabilisticEnsemble, grid: ActuatorGrid, projector: torch.Tensor, commands: torch.Tensor,
         residuals: torch.Tensor, previous_action: torch.Tensor, scales: Scales, cfg: CEMSettings,
         generator: torch.Generator) -> torch.Tensor:
    """First action a_t (B, n_act) in m of the CEM plan from the normalised state."""
    b, e = commands.shape[0], model.members
    n = cfg.particles // e  # particles per member (CEMSettings.for_ensemble makes it exact)
    hw = (grid.n_side, grid.n_side)
    ratio = scales.action / scales.command
    members = lambda x: x.unsqueeze(1).expand(-1, e, *x.shape[1:])  # (B, …) → (B, E, …)
    # layer-1 pre-activations shared by all particles of a loop, per member: (B, E·hid, H, W)
    shared = [model.first_partial(members(torch.cat([commands, residuals], 1)), range(8), bias=True)]
    if cfg.horizon > 1:  # step 2: v_t = v_{t−1} + a_t and r̂_{t+1} differ per particle, the rest is shared
        hist = torch.cat([commands[:, :1], commands[:, :3], torch.zeros_like(residuals[:, :1]), residuals[:, :3]], 1)
        shared.append(model.first_partial(members(hist), range(8), bias=True))

    def reward_fn(actions):  # (B, P, T, n_act), normalised
        img = grid.to_image(actions).view(b * n, e, cfg.horizon, *hw)  # particle j → member j mod E
        noise = _noise(b * n, e, cfg.horizon, hw, generator, actions)
        reward = torch.zeros(b * n, e, device=actions.device, dtype=actions.dtype)
        for k in range(cfg.horizon):
            a = img[:, :, k]
            if k == 0:
                pre = shared[0].repeat_interleave(n, 0) + model.first_partial(a.unsqueeze(2), [8])
            elif k == 1:
                own = torch.stack([img[:, :, 0] * ratio, nxt, a], dim=2)  # channels 0, 4, 8
                pre = shared[1].repeat_interleave(n, 0) + model.first_partial(own, [0, 4, 8])
            else:  # longer horizons: the whole state per particle
                pre = model.first_partial(torch.cat([cmd, res, a.unsqueeze(2)], 2), range(9), bias=True)
            mean, logvar = model.head(pre)
            nxt = mean + torch.exp(0.5 * logvar) * noise[k]
            reward -= (nxt * grid.mask).pow(2).sum(dim=(-2, -1))
            if cfg.horizon > 2:
                cmd, res = _advance(cmd if k else members(commands).repeat_interleave(n, 0),
                                    res if k else members(residuals).repeat_interleave(n, 0), a, nxt, ratio)
        return reward.view(b, n * e)

    return cem(reward_fn, _initial_mean(previous_action, scales, cfg), cfg, generator, projector)[:, 0] * scales.action


def _initial_mean(previous_action, scales, cfg):
    return (previous_action / scales.action).unsqueeze(1).expand(-1, cfg.horizon, -1).contiguous()


def _noise(n, e, horizon, hw, generator, like):
    return [torch.randn(n, e, *hw, generator=generator, device=like.device, dtype=like.dtype) for _ in range(horizon)]


def _advance(cmd, res, a, nxt, ratio):
    """Shift the histories (N, E, 4, H, W): v_t = v_{t−1} + a_t and r̂_{t+1} enter first."""
    cmd = torch.cat([(cmd[:, :, 0] + a * ratio).unsqueeze(2), cmd[:, :, :3]], 2)
    return cmd, torch.cat([nxt.unsqueeze(2), res[:, :, :3]], 2)


def plan_reference(model: ProbabilisticEnsemble, grid: ActuatorGrid, projector: torch.Tensor, commands: torch.Tensor,
                   residuals: torch.Tensor, previous_action: torch.Tensor, scales: Scales, cfg: CEMSettings,
                   generator: torch.Generator) -> torch.Tensor:
    """The same plan, straightforwardly: every particle's full input through its member, one member at a time."""
    b, e = commands.shape[0], model.members
    n = cfg.particles // e
    hw = (grid.n_side, grid.n_side)
    ratio = scales.action / scales.command

    def reward_fn(actions):
        img = grid.to_image(actions).view(b * n, e, cfg.horizon, *hw)
        noise = _noise(b * n, e, cfg.horizon, hw, generator, actions)
        reward = torch.zeros(b * n, e, device=actions.device, dtype=actions.dtype)
        for m in range(e):
            cmd = commands.repeat_interleave(n, 0).unsqueeze(1)
            res = residuals.repeat_interleave(n, 0).unsqueeze(1)
            for k in range(cfg.horizon):
                a = img[:, m:m + 1, k]
                mean, logvar = model.member_forward(m, torch.cat([cmd, res, a.unsqueeze(2)], 2)[:, 0])
                nxt = (mean + torch.exp(0.5 * logvar) * noise[k][:, m]).unsqueeze(1)
                reward[:, m] -= (nxt[:, 0] * grid.mask).pow(2).sum(dim=(-2, -1))
                cmd, res = _advance(cmd, res, a, nxt, ratio)
        return reward.view(b, n * e)

    return cem(reward_fn, _initial_mean(previous_action, scales, cfg), cfg, generator, projector)[:, 0] * scales.action
