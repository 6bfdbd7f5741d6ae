"""Cross-entropy-method planning through the ensemble with trajectory sampling.

State (B, 8, H, W), normalised images on the actuator grid (``controller.state_images``):
v_{t−1}, the increments a_{t−1}, a_{t−2}, a_{t−3}, and r_t … r_{t−3} with r = C·w. An action
is a command increment a_t (v_t = v_{t−1} + a_t), sampled as a vector (…, n_act), projected
onto the control space with P, laid out on the grid. Each candidate action sequence
propagates through every member (``averaged``; else particle j through member j mod E) for
the whole horizon, r̂_{t+1} from N(μ_θ, σ²_θ)(s_t, a_t) as ``propagation`` says. Reward
−Σ_h ‖r̂_{t+h}‖² (the paper's, on the residual voltages), averaged over the members, minus
an optional action penalty λ·Σ_h ‖a_{t+h−1}‖².
Candidates are drawn per actuator from a normal distribution truncated at ±2σ, σ starting at
``init_std_m``; the elites (highest reward) refit its mean and variance per actuator,
smoothed by ``alpha``, until the iterations run
out or every σ is below ``min_std_m`` (mbrl-lib's ``CEMOptimizer``, handful-of-trials'
``CEMOptimizer``); the final mean is the plan. Rewards are computed in normalised units (the
ranking is the same).

``plan`` is the fast path: all members in one grouped call, the state's part of the
first convolution computed once per member for every particle, at the second step only
the channels that differ between particles recomputed, and on CPU the particles taken in
chunks that fit the cache (``CPU_CHUNK_PIXELS``; the rewards do not depend on the chunking),
or with ``cpu_kernel`` the whole reward through one compiled kernel (``cpu_kernel.py``).
``plan_reference`` is the straightforward version kept for the benchmark and the equality
test: the full input of every particle through each member separately, nothing reused.
"""

import functools
from dataclasses import dataclass

import torch

from suite.errors import ConfigError
from suite.metrics import voltage_reward
from . import cpu_kernel
from .grid import ActuatorGrid
from .model import ProbabilisticEnsemble
from .settings import PETSSettings

__all__ = ["CEMSettings", "Scales", "advance", "cem", "cem_settings", "compile_unavailable",
           "cpu_kernel_unavailable", "frame_reward", "plan", "plan_reference"]


@dataclass(frozen=True)
class CEMSettings:
    """The planner's sizes and choices; :func:`cem_settings` builds them from ``PETSSettings``
    (the one source of their defaults)."""

    particles: int
    elites: int
    iterations: int
    horizon: int
    init_std_m: float  # the sampling std of each actuator's increment at each step's start (m)
    propagation: str  # how r̂ is drawn from N(μ, σ²): mean or particle (see _noise)
    members: int
    #: True: each candidate action sequence propagates through every member (E particles) and
    #: is ranked by their mean reward (Chua et al.'s TS with one particle per member), so
    #: particles // members candidates; False: every particle is its own candidate through one
    #: member, which lets CEM pick whichever member is most optimistic.
    averaged: bool
    #: the network's layers after the first through ``torch.compile`` (inductor: the same
    #: numbers; on CPU it needs a C++ compiler and takes ~20 s per chunk shape the first time)
    compiled: bool
    #: on CPU, the reward through the compiled kernel of ``cpu_kernel.py`` (the same numbers up
    #: to float rounding; needs a C++ compiler and the settings of ``cpu_kernel_unavailable``)
    cpu_kernel: bool
    #: μ ← α·μ + (1 − α)·(elite mean), σ² likewise (mbrl-lib's CEMOptimizer ``alpha``)
    alpha: float = 0.1
    #: CEM stops once every sampling std is below this (m; handful-of-trials' ``epsilon`` rule)
    min_std_m: float = 0.0
    #: λ of the reward −Σ_h (‖r̂_{t+h}‖² + λ·‖a_{t+h−1}‖²), both in voltage (0: the paper's)
    action_penalty: float = 0.0

    @property
    def candidates(self) -> int:
        return self.particles // self.members if self.averaged else self.particles


def cem_settings(settings: PETSSettings) -> CEMSettings:
    """The planner's settings from PETS's: particles rounded up to a multiple of the ensemble
    size (2000 → 2001 for 3 members), so that every member propagates the same number;
    ``elites`` checked against the candidates."""
    s = settings
    cfg = CEMSettings(-(-s.particles // s.members) * s.members, s.elites, s.iterations, s.horizon, s.init_std_m,
                      propagation=s.propagation, members=s.members, averaged=s.member_average,
                      compiled=s.compile, cpu_kernel=s.cpu_kernel, alpha=s.cem_alpha, min_std_m=s.min_std_m,
                      action_penalty=s.action_penalty)
    if not s.elites <= cfg.candidates:
        raise ConfigError(f"controllers.pets: need 0 < elites ({s.elites}) ≤ candidates ({cfg.candidates}: "
                          f"{s.particles} particles{' / ' + str(s.members) + ' members' if cfg.averaged else ''})")
    return cfg


@dataclass(frozen=True)
class Scales:
    """Normalisation: command, residual and action scales (m)."""

    command: float
    residual: float
    action: float


#: Φ(−2): samples are N(0, 1) truncated to ±2σ (mbrl-lib's ``truncated_normal_``,
#: handful-of-trials' ``truncnorm(-2, 2)``), drawn exactly by inversion of the normal CDF
_TAIL = 0.022750131948179195


def _sample(mu, std, n_particles, generator, projector):
    """Samples (B, P, T, n) ~ N(μ, σ²) truncated at ±2σ, projected with ``projector`` (n, n)
    unless None; μ, σ (B, T, n)."""
    u = torch.rand(mu.shape[0], n_particles, *mu.shape[1:], generator=generator, device=mu.device, dtype=mu.dtype)
    eps = torch.special.ndtri(_TAIL + u * (1 - 2 * _TAIL))
    x = mu.unsqueeze(1) + std.unsqueeze(1) * eps
    return x if projector is None else x @ projector.T


def _refit(actions, reward, mu, var, n_elites, alpha):
    """The elites' mean and (biased) variance, smoothed with the previous ones by ``alpha``."""
    elite = reward.topk(n_elites, dim=1).indices  # (B, K)
    chosen = actions.gather(1, elite[:, :, None, None].expand(-1, -1, *actions.shape[2:]))
    return (alpha * mu + (1 - alpha) * chosen.mean(1),
            alpha * var + (1 - alpha) * chosen.var(1, unbiased=False))


def cem(reward_fn, mu: torch.Tensor, std: float, cfg: CEMSettings, generator: torch.Generator,
        projector: torch.Tensor | None, min_std: float = 0.0) -> torch.Tensor:
    """Cross-entropy maximisation of reward_fn(samples (B, P, T, n)) → (B, P) from mean μ
    (B, T, n) and std ``std``, for ``cfg.iterations`` or until every std is below ``min_std``
    (both in μ's units); returns the final mean (mbrl-lib's ``return_mean_elites``)."""
    var = torch.full_like(mu, std ** 2)
    for _ in range(cfg.iterations):
        if float(var.max()) < min_std ** 2:
            break
        actions = _sample(mu, var.sqrt(), cfg.candidates, generator, projector)
        mu, var = _refit(actions, reward_fn(actions), mu, var, cfg.elites, cfg.alpha)
    return mu


def _plan_actions(reward_fn, initial, scales, cfg, generator, projector):
    """CEM over normalised action sequences (B, P, T, n_act), i.i.d. per actuator and projected
    with P, for ``reward_fn`` (minus the action penalty) from the initial mean ``initial``
    (B, T, n_act) in m; the plan (B, T, n_act) in m."""
    std, floor = cfg.init_std_m / scales.action, cfg.min_std_m / scales.action
    if cfg.action_penalty:  # λ‖a‖² in the rewards' normalised residual units
        weight, plain = cfg.action_penalty * (scales.action / scales.residual) ** 2, reward_fn
        reward_fn = lambda a: plain(a) - weight * a.pow(2).sum((-2, -1))
    return cem(reward_fn, initial / scales.action, std, cfg, generator, projector, floor) * scales.action


#: on CPU, one pass of the network takes about this many pixels (particles × members ×
#: H × W) at a time, so that its activations stay in cache: at paper size (24 × 24) 42
#: particles per member, 128 images. On CUDA the whole population goes in one pass.
CPU_CHUNK_PIXELS = 128 * 576


def compile_unavailable(device) -> str | None:
    """Why ``CEMSettings.compiled`` cannot work on ``device``, or None: inductor builds C++ on CPU."""
    if torch.device(device).type == "cpu" and cpu_kernel.compiler() is None:
        return "torch.compile on CPU needs a C++ compiler (g++, c++ or $CXX) and none is on the PATH"
    return None


def cpu_kernel_unavailable(cfg: CEMSettings, device, shape: tuple[int, bool, bool]) -> str | None:
    """Why ``cfg.cpu_kernel`` cannot plan on ``device`` (None: it can), named by the PETS
    settings; ``shape`` (hidden maps, linear skip, predicted change) is the network's, whose
    kernel is built here if it is not yet."""
    needs = (("runs on the CPU only", torch.device(device).type == "cpu"),
             (f"plans {cpu_kernel.HORIZONS} steps ahead (horizon {cfg.horizon})", cfg.horizon in cpu_kernel.HORIZONS),
             (f"needs propagation = mean ({cfg.propagation})", cfg.propagation == "mean"),
             ("needs member_average = true", cfg.averaged),
             ("replaces the network head that compile compiles: set one of the two", not cfg.compiled))
    if why := [text for text, ok in needs if not ok]:
        return "the CPU kernel " + "; ".join(why)
    try:
        cpu_kernel.library(*shape)
    except cpu_kernel.KernelUnavailable as e:
        return str(e)
    return None


def _network_head(model: ProbabilisticEnsemble, pre: torch.Tensor, variance: bool):
    return model.head(pre, variance)


@functools.cache
def _compiled_network_head():
    return torch.compile(_network_head, dynamic=False)


def frame_reward(residual: torch.Tensor, grid: ActuatorGrid) -> torch.Tensor:
    """One frame's reward (…,) of residual images (…, H, W): −‖r‖² over the actuators."""
    return voltage_reward(residual * grid.mask, dim=(-2, -1))


def plan(model: ProbabilisticEnsemble, grid: ActuatorGrid, projector: torch.Tensor, state: torch.Tensor,
         initial: torch.Tensor, scales: Scales, cfg: CEMSettings, generator: torch.Generator) -> torch.Tensor:
    """The CEM plan a_t … a_{t+T−1} (B, T, n_act) in m from the normalised state (B, 8, H, W)
    and the initial mean ``initial`` (B, T, n_act), or (B, n_act) for every step, in m."""
    b, e = state.shape[0], model.members
    n = _particles_per_member(cfg, e)  # cem_settings makes it exact
    hw = (grid.n_side, grid.n_side)
    ratio = scales.action / scales.command
    members = lambda x: x.unsqueeze(1).expand(-1, e, *x.shape[1:])  # (B, …) → (B, E, …)
    # layer-1 pre-activations shared by all particles of a loop, per member: (B, 1, E·width, H, W)
    shared = [model.first_partial(members(state), range(8), bias=True).unsqueeze(1)]
    if cfg.horizon > 1:  # step 2: channels 0 (v_t), 1 (a_t), 4 (r̂_{t+1}) differ per particle
        zero = torch.zeros_like(state[:, :1])
        hist = torch.cat([state[:, :1], zero, state[:, 1:3], zero, state[:, 4:7]], 1)
        shared.append(model.first_partial(members(hist), range(8), bias=True).unsqueeze(1))
    if cfg.cpu_kernel:
        if why := cpu_kernel_unavailable(cfg, state.device, model.shape):
            raise ValueError(why)
        reward_fn = cpu_kernel.KernelReward(model, grid, state, shared, ratio, cfg.horizon)
        return _plan_actions(reward_fn, _horizon(initial, cfg), scales, cfg, generator, projector)
    r_t = state[:, 4:5].unsqueeze(1)  # (B, 1, 1, H, W), the base of a predicted change
    per_loop = lambda x, c: x.view(b, c, *x.shape[1:])  # (B·c, …) ↔ (B, c, …)
    head = _compiled_network_head() if cfg.compiled else _network_head

    def chunk_reward(img, noise):  # img (B, c, E, T, H, W), noise [(B, c, E, H, W) or None] → (B, c, E)
        c = img.shape[1]
        img = img.flatten(0, 1)
        reward = torch.zeros(b * c, e, device=img.device, dtype=img.dtype)
        nxt = r_t  # r̂_{t+k} per loop: (B, c, E, H, W) after the first step
        for k in range(cfg.horizon):
            a = img[:, :, k]
            if k == 0:
                pre = per_loop(model.first_partial(a.unsqueeze(2), [8]), c) + shared[0]
            elif k == 1:
                own = torch.stack([img[:, :, 0] * ratio, img[:, :, 0], nxt.flatten(0, 1), a], dim=2)
                pre = per_loop(model.first_partial(own, [0, 1, 4, 8]), c) + shared[1]
            else:  # longer horizons: the whole state per particle
                pre = per_loop(model.first_partial(torch.cat([s, a.unsqueeze(2)], 2), range(9), bias=True), c)
            mean, logvar = head(model, pre.flatten(0, 1), noise[k] is not None)
            nxt = per_loop(_next(mean, logvar, noise[k]), c) + (nxt if model.predicts_change else 0.0)
            reward += frame_reward(nxt.flatten(0, 1), grid)
            if cfg.horizon > 2:
                s = advance(s if k else members(state).repeat_interleave(c, 0), a, nxt.flatten(0, 1), ratio)
        return per_loop(reward, c)

    step = n if state.device.type == "cuda" else max(1, CPU_CHUNK_PIXELS // (e * hw[0] * hw[1]))

    def reward_fn(actions):  # (B, P, T, n_act), normalised
        img = per_loop(_layout(grid.to_image(actions), b, n, e, cfg), n)  # (B, n, E, T, H, W)
        noise = [z if z is None else per_loop(z, n)
                 for z in _noise(b, n, e, cfg.horizon, hw, generator, actions, cfg.propagation)]
        chunks = [chunk_reward(img[:, i:i + step], [z if z is None else z[:, i:i + step].flatten(0, 1) for z in noise])
                  for i in range(0, n, step)]
        return _rank_reward(torch.cat(chunks, 1).flatten(0, 1), b, cfg)

    return _plan_actions(reward_fn, _horizon(initial, cfg), scales, cfg, generator, projector)


def _horizon(initial, cfg):
    """The initial mean (B, T, n_act): ``initial`` itself, or (B, n_act) repeated over the horizon."""
    return initial if initial.dim() == 3 else initial.unsqueeze(1).expand(-1, cfg.horizon, -1).contiguous()


def _particles_per_member(cfg, e):
    if cfg.members != e:
        raise ValueError(f"CEMSettings for {cfg.members} members, ensemble of {e}: build them with cem_settings")
    return cfg.particles // e


def _layout(img, b, n, e, cfg):
    """Candidate action images (B, candidates, T, H, W) → one per particle (B·n, E, T, H, W):
    averaged, candidate i through every member; else particle j through member j mod E."""
    if cfg.averaged:
        return img.flatten(0, 1).unsqueeze(1).expand(-1, e, -1, -1, -1)
    return img.reshape(b * n, e, *img.shape[2:])


def _rank_reward(reward, b, cfg):
    """Per-particle rewards (B·n, E) → per-candidate (B, candidates)."""
    return reward.mean(1).view(b, -1) if cfg.averaged else reward.view(b, -1)


def _noise(b, n, e, horizon, hw, generator, like, propagation):
    """Standard normal draws ε (B·n, E, H, W) per horizon step for r̂ = μ + σ·ε, one per
    particle (``particle``: Chua et al.'s trajectory sampling), or None (``mean``: r̂ = μ)."""
    if propagation == "mean":
        return [None] * horizon
    return [torch.randn((b * n, e, *hw), generator=generator, device=like.device, dtype=like.dtype)
            for _ in range(horizon)]


def _next(mean, logvar, eps):
    return mean if eps is None else mean + torch.exp(0.5 * logvar) * eps


def advance(state, a, nxt, ratio):
    """The state (N, E, 8, H, W) one frame on: v_t = v_{t−1} + a_t, a_t and r̂_{t+1} enter first."""
    command = (state[:, :, 0] + a * ratio).unsqueeze(2)
    return torch.cat([command, a.unsqueeze(2), state[:, :, 1:3], nxt.unsqueeze(2), state[:, :, 4:7]], 2)


def plan_reference(model: ProbabilisticEnsemble, grid: ActuatorGrid, projector: torch.Tensor, state: torch.Tensor,
                   initial: torch.Tensor, scales: Scales, cfg: CEMSettings,
                   generator: torch.Generator) -> torch.Tensor:
    """The same plan, straightforwardly: every particle's full input through its member, one member at a time."""
    b, e = state.shape[0], model.members
    n = _particles_per_member(cfg, e)
    hw = (grid.n_side, grid.n_side)
    ratio = scales.action / scales.command

    def reward_fn(actions):
        img = _layout(grid.to_image(actions), b, n, e, cfg)
        noise = _noise(b, n, e, cfg.horizon, hw, generator, actions, cfg.propagation)
        reward = torch.zeros(b * n, e, device=actions.device, dtype=actions.dtype)
        for m in range(e):
            s = state.repeat_interleave(n, 0).unsqueeze(1)
            for k in range(cfg.horizon):
                a = img[:, m:m + 1, k]
                mean, logvar = model.member_forward(m, torch.cat([s, a.unsqueeze(2)], 2)[:, 0])
                nxt = _next(mean, logvar, None if noise[k] is None else noise[k][:, m])
                nxt = (nxt + s[:, 0, 4] if model.predicts_change else nxt).unsqueeze(1)
                reward[:, m] += frame_reward(nxt[:, 0], grid)
                s = advance(s, a, nxt, ratio)
        return _rank_reward(reward, b, cfg)

    return _plan_actions(reward_fn, _horizon(initial, cfg), scales, cfg, generator, projector)
