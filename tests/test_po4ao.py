"""PO4AO: the policy's output lies in the control space within its bound, the policy loss's
gradient through a known linear model matches finite differences, the trained policy of an
exact linear model approaches the closed-form optimum, training is deterministic for a
seed, and the controller passes the contract's checks."""

import numpy as np
import torch

from controllers.pets.grid import ActuatorGrid
from controllers.pets.model import ProbabilisticEnsemble
from controllers.po4ao.controller import PO4AO, model_input, rollout_loss
from controllers.po4ao.policy import Policy
from scenarios import load_scenario
from suite.calibration import calibrate

SIDE, N = 6, 3
GRID = ActuatorGrid(np.arange(SIDE * SIDE), SIDE)


def exact_model(ratio: float, dtype=torch.float32) -> ProbabilisticEnsemble:
    """r̂_{t+1} = r_t + ratio·a_{t−1} (normalised units, ratio = s_a / s_r): the 2-frame delay."""
    m = ProbabilisticEnsemble(2, 4, action_input=True, predicts_change=False, linear_skip=True, in_channels=2 * N)
    m = m.to(dtype)
    with torch.no_grad():
        for p in m.parameters():
            p.zero_()
        w = m.conv1.weight.view(2, m.width, 2 * N, 3, 3)
        w[:, m.hidden, 0, 1, 1] = 1.0  # r_t
        w[:, m.hidden, N, 1, 1] = ratio  # a_{t−1}
    for p in m.parameters():
        p.requires_grad_(False)
    return m


def test_the_policys_output_lies_in_the_control_space_within_its_bound():
    cal = calibrate(load_scenario("mag0", "ci"))
    grid = ActuatorGrid(cal.actuator_index, cal.n_side)
    p = cal.tensor("projector")
    torch.manual_seed(0)
    policy = Policy(N, 8, grid, p, clip=0.05)
    x = 30 * torch.randn(20, 2 * N - 1, cal.n_side, cal.n_side)
    a = policy(x)
    torch.testing.assert_close(a @ p.T, a, atol=1e-5, rtol=1e-4)
    assert float(a.detach().abs().max()) <= 0.05 + 1e-6
    assert float(a.detach().abs().amax(-1).min()) > 0.049  # large inputs: the bound is reached, not undershot


def test_the_policy_gradient_through_a_linear_model_matches_finite_differences():
    torch.manual_seed(0)
    policy = Policy(N, 4, GRID, torch.eye(SIDE * SIDE, dtype=torch.float64), clip=1e3).double()
    model = exact_model(0.5, torch.float64)
    g = torch.Generator().manual_seed(1)
    r = torch.randn(5, N, SIDE * SIDE, generator=g, dtype=torch.float64)
    a = torch.randn(5, N - 1, SIDE * SIDE, generator=g, dtype=torch.float64)
    names, weights = zip(*policy.named_parameters())

    def loss(*w):  # the loss as a function of the policy's parameters
        call = lambda x: torch.func.functional_call(policy, dict(zip(names, w)), (x,))
        return rollout_loss(call, model, GRID, r, a, 3, 0.15)

    assert torch.autograd.gradcheck(loss, tuple(p.detach().clone().requires_grad_() for p in weights),
                                    eps=1e-6, atol=1e-5, rtol=1e-3)


def test_with_the_exact_model_and_no_penalty_the_policy_approaches_the_deadbeat_optimum():
    """min Σ_h ‖r̂_{t+h}‖² with r̂_{t+1} = r_t + ρ·a_{t−1}: a_t = −(r_t + ρ·a_{t−1})/ρ (the
    planner ceiling's closed form); training on random states brings the policy within 5 %."""
    ratio = 0.5
    model = exact_model(ratio)
    torch.manual_seed(0)
    policy = Policy(N, 16, GRID, torch.eye(SIDE * SIDE), clip=100.0)
    opt = torch.optim.Adam(policy.net.parameters(), lr=3e-3)
    g = torch.Generator().manual_seed(0)
    for _ in range(800):
        r = torch.randn(64, N, SIDE * SIDE, generator=g)
        a = torch.randn(64, N - 1, SIDE * SIDE, generator=g)
        loss = rollout_loss(policy, model, GRID, r, a, 4, 0.0)
        opt.zero_grad()
        loss.backward()
        opt.step()
    r, a = torch.randn(200, N, SIDE * SIDE, generator=g), torch.randn(200, N - 1, SIDE * SIDE, generator=g)
    with torch.no_grad():
        act = policy(model_input(GRID, r, torch.cat([a, torch.zeros_like(a[:, :1])], 1))[:, :-1])
    best = -(r[:, -1] + ratio * a[:, -1]) / ratio
    assert float((act - best).norm() / best.norm()) < 0.05


def _learn(seed: int, threads: int = 1) -> list:
    from controllers.base import Observation
    from suite.plant import Plant
    from suite.settings import controller_settings
    from suite.threads import torch_threads
    s = load_scenario("mag0", "ci")
    ctrl = PO4AO()
    settings = controller_settings(PO4AO, {"warmup_episodes": 1, "model_steps_warmup": 5, "policy_steps_warmup": 5,
                                           "hidden": 8}, {"integrator_gain": 0.5})
    ctrl.reset(calibrate(s), torch.Generator().manual_seed(seed), settings)
    plant = Plant(s.plant, seed=0)
    out = []
    with torch_threads(threads):
        for t in range(60):
            command = ctrl.act(Observation(t, plant.measure()))
            out.append(command.clone())
            plant.apply(command)
            plant.step()
            if t == 29:
                ctrl.end_episode(0)
    return out


def test_learning_is_deterministic_for_a_seed():
    first, again, other = _learn(0), _learn(0), _learn(1)
    assert all(torch.equal(x, y) for x, y in zip(first, again))
    assert not torch.equal(first[-1], other[-1])


def test_po4ao_passes_the_controller_checks():
    from suite.conformance import check_controller
    check_controller(PO4AO)
