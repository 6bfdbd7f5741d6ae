"""PETS's CEM planner: a known quadratic's optimum, the random walk along flat directions,
truncated draws, the σ floor, projection onto the control space, fast = reference plan,
chunking, the compiled head, ranking by the member mean, per-particle noise."""

import dataclasses

import pytest
import torch

from _pets import GRID, SIDE, ensemble, planner_settings
from controllers.pets import planner
from controllers.pets.planner import Scales, _noise, _sample, cem, plan, plan_reference
from scenarios import load_scenario
from suite.calibration import calibrate


def test_cem_finds_the_optimum_of_a_known_quadratic():
    n = 20
    target = torch.linspace(-1, 1, 2 * n).view(1, 2, n)
    weights = torch.linspace(0.5, 2.0, n)
    cfg = planner_settings(particles=1000, elites=100, iterations=40, horizon=2, members=1)
    reward = lambda a: -(weights * (a - target.unsqueeze(1)) ** 2).sum(dim=(-2, -1))
    mu = cem(reward, torch.zeros(1, 2, n), 1.0, cfg, torch.Generator().manual_seed(0), torch.eye(n))
    assert float((mu - target).abs().max()) < 0.05


def test_where_the_reward_is_flat_cem_returns_its_initial_mean_plus_a_random_walk():
    """In a direction the reward does not weigh, each iteration moves the sampling mean by
    (1 − α) times the mean of K draws that were not selected on it, and shrinks the variance
    v to α·v + (1 − α)·τ·v·(K − 1)/K, τ = 0.7737 the variance of a unit normal truncated at
    ±2: the plan is the initial mean plus noise of variance Σ_i (1 − α)²·τ·v_i / K."""
    b, n, half = 256, 20, 10
    cfg = planner_settings(particles=200, elites=20, iterations=10, horizon=2, members=1, init_std_m=1.0,
                           min_std_m=0.0)
    tau = 1 - 4 * 0.05399096651318806 / (1 - 2 * 0.022750131948179195)
    v, walk = 1.0, 0.0
    for _ in range(cfg.iterations):
        walk += (1 - cfg.alpha) ** 2 * tau * v / cfg.elites
        v = cfg.alpha * v + (1 - cfg.alpha) * tau * v * (cfg.elites - 1) / cfg.elites
    walk **= 0.5
    reward = lambda a: -(a[..., :half] ** 2).sum(dim=(-2, -1))  # the last 10 coordinates are flat
    for centre in (3.0, 0.0):
        a = planner._plan_actions(reward, torch.full((b, 2, n), centre), Scales(1.0, 1.0, 1.0), cfg,
                                  torch.Generator().manual_seed(0), None)[:, 0]
        flat = a[:, half:] - centre
        assert abs(float(flat.mean())) < 0.1 * walk + 0.02
        assert 0.85 * walk < float(flat.pow(2).mean().sqrt()) < 1.15 * walk


def test_candidates_are_normal_draws_truncated_at_two_sigma():
    """Within μ ± 2σ, with the truncated normal's variance 0.7737·σ² and mean μ."""
    mu, std = torch.full((1, 1, 4), 0.5), torch.full((1, 1, 4), 2.0)
    x = _sample(mu, std, 200_000, torch.Generator().manual_seed(0), None)
    assert float(x.min()) >= 0.5 - 4.0 - 1e-4 and float(x.max()) <= 0.5 + 4.0 + 1e-4
    assert float(x.mean()) == pytest.approx(0.5, abs=0.01)
    assert float(x.var()) == pytest.approx(0.7737 * 4.0, rel=0.01)


def test_cem_stops_once_every_std_is_below_the_floor():
    calls = []
    reward = lambda a: calls.append(1) or -(a ** 2).sum(dim=(-2, -1))
    cfg = planner_settings(particles=100, elites=10, iterations=50, horizon=1, members=1)
    cem(reward, torch.zeros(1, 1, 3), 1.0, cfg, torch.Generator().manual_seed(0), None, min_std=0.05)
    assert 1 < len(calls) < 50


def test_sampled_actions_lie_in_the_control_space():
    calib = calibrate(load_scenario("mag0", "ci"))
    p = torch.as_tensor(calib.projector, dtype=torch.float32)
    a = _sample(torch.zeros(2, 2, calib.n_actuators), torch.ones(2, 2, calib.n_actuators), 10,
                torch.Generator().manual_seed(0), p)
    torch.testing.assert_close(a @ p.T, a, atol=1e-4, rtol=1e-4)
    # what lies outside the KL control space (piston, the truncated modes) is removed
    v = torch.randn(1, calib.n_actuators, generator=torch.Generator().manual_seed(1))
    assert float((v @ p.T).norm()) < float(v.norm())


def test_fast_plan_equals_the_reference_plan():
    torch.manual_seed(0)
    model = ensemble(members=3, linear_skip=True)
    state = torch.randn(2, 8, SIDE, SIDE)
    prev = torch.randn(2, SIDE * SIDE) * 0.1
    for horizon, averaged, propagation in ((2, True, "mean"), (2, False, "particle"), (3, True, "particle"),
                                           (1, True, "mean")):
        cfg = planner_settings(particles=150, members=3, elites=15, iterations=3, horizon=horizon,
                               member_average=averaged, propagation=propagation)
        args = (model, GRID, torch.eye(SIDE * SIDE), state, prev, Scales(1.0, 2.0, 0.5), cfg)
        with torch.inference_mode():
            fast, ref = (p(*args, torch.Generator().manual_seed(3)) for p in (plan, plan_reference))
        torch.testing.assert_close(fast, ref, atol=1e-5, rtol=1e-4)


@pytest.mark.parametrize("propagation", ["mean", "particle"])
def test_the_plan_does_not_depend_on_how_the_particles_are_chunked(monkeypatch, propagation):
    """Two loops, 50 particles per member cut into chunks of 7 (the last one short) on CPU:
    the same action as in one pass, noise draws included."""
    torch.manual_seed(0)
    model = ensemble(members=3, linear_skip=True)
    state = torch.randn(2, 8, SIDE, SIDE)
    prev = torch.randn(2, SIDE * SIDE) * 0.1
    cfg = planner_settings(particles=150, members=3, elites=15, iterations=3, horizon=3, propagation=propagation)
    args = (model, GRID, torch.eye(SIDE * SIDE), state, prev, Scales(1.0, 2.0, 0.5), cfg)
    with torch.inference_mode():
        whole = plan(*args, torch.Generator().manual_seed(3))
        monkeypatch.setattr(planner, "CPU_CHUNK_PIXELS", 7 * 3 * SIDE * SIDE)
        chunked = plan(*args, torch.Generator().manual_seed(3))
    torch.testing.assert_close(chunked, whole, atol=1e-6, rtol=1e-5)
    assert (whole[:, 0] - prev).abs().max() > 1e-3  # the plan moved


@pytest.mark.skipif(planner.compile_unavailable("cpu") is not None, reason="no C++ compiler for torch.compile")
def test_the_compiled_plan_equals_the_eager_plan():
    torch.manual_seed(0)
    model = ensemble(members=3, linear_skip=True)
    state = torch.randn(1, 8, SIDE, SIDE)
    prev = torch.randn(1, SIDE * SIDE) * 0.1
    cfg = planner_settings(particles=150, members=3, elites=15, iterations=3, horizon=2)
    args = (model, GRID, torch.eye(SIDE * SIDE), state, prev, Scales(1.0, 2.0, 0.5))
    with torch.inference_mode():
        eager = plan(*args, cfg, torch.Generator().manual_seed(3))
        compiled = plan(*args, dataclasses.replace(cfg, compiled=True), torch.Generator().manual_seed(3))
    torch.testing.assert_close(compiled, eager, atol=1e-6, rtol=1e-5)


@pytest.mark.parametrize("averaged", [True, False])
def test_ranking_by_the_member_mean_ignores_an_optimistic_member(averaged):
    """Member 0 predicts r̂ = a − 1 (optimum a = 1), member 1 predicts r̂ = 0 whatever the
    action. Ranked by the mean over members, CEM finds a = 1; with each particle its own
    candidate through one member, member 1's particles win every ranking and CEM learns nothing."""
    model = ensemble(members=2, linear_skip=True, predict_change=False)
    with torch.no_grad():
        for p in model.parameters():
            p.zero_()
        skip = model.hidden  # member 0's skip map is first-layer output channel `hidden`
        model.conv1.weight[skip, 8, 1, 1] = 1.0
        model.conv1.bias[skip] = -1.0
    cfg = planner_settings(particles=600, members=2, elites=30, iterations=10, horizon=1, member_average=averaged, propagation="mean")
    n = SIDE * SIDE
    with torch.inference_mode():
        a = plan(model, GRID, torch.eye(n), torch.zeros(1, 8, SIDE, SIDE), torch.zeros(1, n),
                 Scales(1.0, 1.0, 1.0), cfg, torch.Generator().manual_seed(0))
    error = float((a[:, 0] - 1.0).abs().mean())
    assert (error < 0.2) if averaged else (error > 0.5)


def test_particle_noise_is_one_draw_per_particle_and_member_and_mean_has_none():
    b, n, e, hw = 2, 5, 3, (SIDE, SIDE)
    like = torch.zeros(1)
    each = _noise(b, n, e, 1, hw, torch.Generator().manual_seed(0), like, "particle")[0].view(b, n, e, *hw)
    assert (each[:, 0] - each[:, 1]).abs().max() > 0.1 and (each[:, :, 0] - each[:, :, 1]).abs().max() > 0.1
    assert _noise(b, n, e, 2, hw, None, like, "mean") == [None, None]
