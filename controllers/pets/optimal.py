"""The closed-form optimum of the planner's reward for a model that is affine in its inputs
(``model = "linear"``): the planner-ceiling yardstick, and ``planner = "optimal"``.

Through a linear model the member rollout r̂ (E·T·n_act, normalised) of a plan
z = (c_0 … c_{T−1}) of KL coefficients (a_{t+h} = Q·c_h, Q an orthonormal basis of the
control space, in m) is affine in both the state and the plan: r̂ = r̂_0(state) + M·z, with M
the same for every state. The plan maximising −(1/E)·Σ_e Σ_h ‖r̂^e_{t+h}‖² − λ·Σ_h ‖a_{t+h}‖²
is the least-squares solution z = −M⁺·r̂_0(state), M⁺ the pseudo-inverse of M (with the
rows √(E·λ)/s_r·I appended for λ > 0) truncated below ``RCOND`` of its largest singular
value: directions that barely move the rollout (the exact delay model's a_t on r̂_{t+1}, and
the last action at T = 2) get 0, instead of an unbounded command cancelling r̂ through the
model's error. M⁺ is computed once per model (float64), so a step is one rollout of the
zero plan and one matrix product.
"""

import copy

import torch

from .grid import ActuatorGrid
from .model import ProbabilisticEnsemble
from .planner import Scales, advance

__all__ = ["OptimalPlanner", "RCOND", "rollout"]

RCOND = 0.1  # singular values of M below this fraction of the largest count as unseen directions


def rollout(model: ProbabilisticEnsemble, state: torch.Tensor, actions: torch.Tensor, scales: Scales) -> torch.Tensor:
    """Member-mean rollout r̂_{t+1} … r̂_{t+T} (N, E, T, H, W) from normalised states
    (N, 8, H, W) and action images (N, T, H, W), in normalised units (what the planner's
    reward sums, ``propagation = mean``)."""
    e = model.members
    s = state.unsqueeze(1).expand(-1, e, -1, -1, -1)
    out, ratio = [], scales.action / scales.command
    for k in range(actions.shape[1]):
        a = actions[:, k].unsqueeze(1).expand(-1, e, -1, -1)
        mean, _ = model(torch.cat([s, a.unsqueeze(2)], 2))
        nxt = mean + s[:, :, 4] if model.predicts_change else mean
        out.append(nxt)
        s = advance(s, a, nxt, ratio)
    return torch.stack(out, 2)


class OptimalPlanner:
    """``OptimalPlanner(model, grid, basis, scales, horizon, λ)(state)``: the optimal plan
    (N, T, n_act) in m from normalised states (N, 8, H, W), for an affine ``model``; ``basis``
    (n_act, K) spans the control space."""

    def __init__(self, model: ProbabilisticEnsemble, grid: ActuatorGrid, basis: torch.Tensor, scales: Scales,
                 horizon: int, action_penalty: float = 0.0):
        self.model, self.grid, self.scales, self.horizon = copy.deepcopy(model).double().eval(), grid, scales, horizon
        self.q = torch.linalg.qr(basis.double()).Q  # (n_act, K), orthonormal, in voltage
        t, k = horizon, self.q.shape[1]
        unit = grid.to_image(self.q.T.to(basis.device) / scales.action).double()  # (K, H, W) unit voltages, normalised
        probes = torch.zeros(t * k + 1, t, *unit.shape[1:], dtype=torch.float64, device=unit.device)
        for h in range(t):
            probes[1 + h * k:1 + (h + 1) * k, h] = unit
        zero = torch.zeros(1, 8, *unit.shape[1:], dtype=torch.float64, device=unit.device)
        with torch.no_grad():
            r = self._flat(rollout(self.model, zero.expand(probes.shape[0], -1, -1, -1), probes, scales))
        m = (r[1:] - r[0]).T  # (E·T·n_act, T·K): the rollout's response to each plan coordinate
        self.rows = m.shape[0]
        if action_penalty:  # rows √(E·λ)·z / s_r (z in m, r̂ in units of s_r): the members' sum plus E·λ‖a‖²
            m = torch.cat([m, (model.members * action_penalty) ** 0.5 / scales.residual
                           * torch.eye(t * k, dtype=m.dtype, device=m.device)], 0)
        u, sv, vh = torch.linalg.svd(m, full_matrices=False)
        keep = sv >= RCOND * sv[0]
        self.pinv = (vh[keep].T / sv[keep]) @ u[:, keep].T  # (T·K, rows [+ T·K])

    def _flat(self, r: torch.Tensor) -> torch.Tensor:
        return self.grid.to_vector(r).flatten(1)  # (N, E·T·n_act)

    def __call__(self, state: torch.Tensor) -> torch.Tensor:
        t, k = self.horizon, self.q.shape[1]
        zero = torch.zeros(state.shape[0], t, *state.shape[2:], dtype=torch.float64, device=state.device)
        with torch.no_grad():
            c = self._flat(rollout(self.model, state.double(), zero, self.scales))  # (N, E·T·n_act)
        z = -(c @ self.pinv[:, :self.rows].T).view(-1, t, k)  # the penalty rows' targets are 0
        return (z @ self.q.T).to(state.dtype)
