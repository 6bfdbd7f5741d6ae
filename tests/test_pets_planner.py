"""PETS's CEM planner: a known quadratic's optimum, the random walk along flat directions,
projection onto the control space, modal sampling, fast = reference plan, the expected
reward, chunking, the compiled head, ranking by the member mean, common noise."""

import dataclasses

import pytest
import torch

from _pets import GRID, SIDE, ensemble, planner_settings
from controllers.pets import planner
from controllers.pets.grid import ActuatorGrid
from controllers.pets.planner import ModalSampling, Scales, _noise, _sample, cem, frame_reward, plan, plan_reference
from scenarios import load_scenario
from suite.calibration import calibrate


def test_cem_finds_the_optimum_of_a_known_quadratic():
    n = 20
    target = torch.linspace(-1, 1, 2 * n).view(1, 2, n)
    weights = torch.linspace(0.5, 2.0, n)
    cfg = planner_settings(particles=400, elites=40, iterations=30, horizon=2, members=1)
    reward = lambda a: -(weights * (a - target.unsqueeze(1)) ** 2).sum(dim=(-2, -1))
    mu = cem(reward, torch.zeros(1, 2, n), cfg, torch.Generator().manual_seed(0), torch.eye(n))
    assert float((mu - target).abs().max()) < 0.05


def test_where_the_reward_is_flat_cem_returns_its_initial_mean_plus_a_random_walk():
    """In a direction the reward does not weigh, each iteration moves the sampling mean by the
    mean of K draws that were not selected on it: the plan is the initial mean (the previous
    action, or 0 without ``warm_start``) plus noise of rms σ·√(iterations / elites)."""
    b, n, half = 256, 20, 10
    cfg = planner_settings(particles=200, elites=20, iterations=10, horizon=2, members=1)
    walk = (cfg.iterations / cfg.elites) ** 0.5
    reward = lambda a: -(a[..., :half] ** 2).sum(dim=(-2, -1))  # the last 10 coordinates are flat
    for warm, centre in ((True, 3.0), (False, 0.0)):
        a = planner._plan_first_action(reward, torch.full((b, n), 3.0), Scales(1.0, 1.0, 1.0),
                                       dataclasses.replace(cfg, warm_start=warm), torch.Generator().manual_seed(0),
                                       None, None)
        flat = a[:, half:] - centre
        assert abs(float(flat.mean())) < 0.1
        assert 0.8 * walk < float(flat.pow(2).mean().sqrt()) < 1.2 * walk


def test_sampled_actions_lie_in_the_control_space():
    calib = calibrate(load_scenario("mag0", "ci"))
    p = torch.as_tensor(calib.projector, dtype=torch.float32)
    a = _sample(torch.zeros(2, 2, calib.n_actuators), torch.ones(2, 2, calib.n_actuators), 10,
                torch.Generator().manual_seed(0), p)
    torch.testing.assert_close(a @ p.T, a, atol=1e-4, rtol=1e-4)
    # what lies outside the KL control space (piston, the truncated modes) is removed
    v = torch.randn(1, calib.n_actuators, generator=torch.Generator().manual_seed(1))
    assert float((v @ p.T).norm()) < float(v.norm())


def test_modal_sampling_spreads_the_opd_evenly_over_the_modes_with_the_voltage_samplings_total():
    """ci calibration: projected i.i.d. unit voltages put most of their OPD variance in the low
    modes (mode k: ‖B⁺_k‖²); unit ModalSampling coefficients put the same total in every mode."""
    calib = calibrate(load_scenario("mag0", "ci"))
    kl = calib.tensor("kl_basis", dtype=torch.float64)
    inverse = torch.linalg.pinv(kl)
    voltage_var = inverse.pow(2).sum(1)  # OPD variance per mode of P·ε, ε i.i.d. unit voltages
    modes = ModalSampling.from_kl(kl, torch.float64)
    modal_var = (inverse @ modes.basis).pow(2).sum(1)  # of basis·c, c i.i.d. unit
    torch.testing.assert_close(modal_var, torch.full_like(modal_var, float(voltage_var.mean())))
    assert float(voltage_var[:2].mean() / voltage_var[-5:].mean()) > 100
    torch.testing.assert_close(modes.inverse @ modes.basis, torch.eye(calib.n_modes, dtype=torch.float64))


def test_fast_plan_equals_the_reference_plan():
    torch.manual_seed(0)
    model = ensemble(members=3, linear_skip=True)
    state = torch.randn(2, 8, SIDE, SIDE)
    prev = torch.randn(2, SIDE * SIDE) * 0.1
    reward_map = torch.randn(SIDE * SIDE, 5)
    modes = ModalSampling.from_kl(torch.randn(SIDE * SIDE, 12, dtype=torch.float64))
    prev_in_span = prev @ modes.inverse.T @ modes.basis.T
    for horizon, averaged, propagation, weights, sampling in (
            (2, True, "mean", None, None), (2, False, "common", None, None), (3, True, "particle", None, None),
            (2, True, "mean", reward_map, None), (2, True, "mean", reward_map, modes),
            (3, True, "expected", None, None), (2, True, "expected", reward_map, None)):
        cfg = planner_settings(particles=150, members=3, elites=15, iterations=3, horizon=horizon, member_average=averaged, propagation=propagation)
        args = (model, GRID, torch.eye(SIDE * SIDE), state, prev if sampling is None else prev_in_span,
                Scales(1.0, 2.0, 0.5), cfg)
        with torch.inference_mode():
            fast, ref = (p(*args, torch.Generator().manual_seed(3), weights, sampling) for p in (plan, plan_reference))
        torch.testing.assert_close(fast, ref, atol=1e-5, rtol=1e-4)
        if sampling is not None:  # the plan stays in the basis's span
            torch.testing.assert_close(fast @ modes.inverse.T @ modes.basis.T, fast, atol=1e-4, rtol=1e-4)


def test_the_expected_reward_is_the_mean_reward_of_gaussian_draws():
    """frame_reward with a variance against the Monte-Carlo mean of −‖r‖² over r ~ N(μ, σ²),
    on the actuators and through a reward map."""
    torch.manual_seed(0)
    mean, var = torch.randn(SIDE, SIDE, dtype=torch.float64), torch.rand(SIDE, SIDE, dtype=torch.float64) * 2
    draws = mean + var.sqrt() * torch.randn(200_000, SIDE, SIDE, dtype=torch.float64)
    reward_map = torch.randn(SIDE * SIDE, 5, dtype=torch.float64)
    corners = {0, SIDE - 1, SIDE * (SIDE - 1), SIDE * SIDE - 1}  # off the actuators: they must not count
    grid = ActuatorGrid([p for p in range(SIDE * SIDE) if p not in corners], SIDE, dtype=torch.float64)
    for weights in (None, reward_map):
        expected = frame_reward(mean, grid, weights, var)
        sampled = frame_reward(draws, grid, weights).mean()
        assert float(expected) == pytest.approx(float(sampled), rel=0.01)
        assert float(expected) < float(frame_reward(mean, grid, weights)) - 1  # the variance counts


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
    assert (whole - prev).abs().max() > 1e-3  # the plan moved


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
    error = float((a - 1.0).abs().mean())
    assert (error < 0.2) if averaged else (error > 0.5)


def test_common_noise_is_shared_by_the_particles_of_a_loop_and_member_only():
    """The planner's draws of r̂ = μ + σε: ``common`` gives the n particles of one loop and
    member the same ε (their rewards then differ by their actions alone), ``particle`` one ε
    each, ``mean`` none."""
    b, n, e, hw = 2, 5, 3, (SIDE, SIDE)
    like = torch.zeros(1)
    common = _noise(b, n, e, 1, hw, torch.Generator().manual_seed(0), like, "common")[0].view(b, n, e, *hw)
    assert torch.equal(common[:, :1].expand_as(common), common)
    assert (common[0, 0, 0] - common[0, 0, 1]).abs().max() > 0.1 and (common[0, 0] - common[1, 0]).abs().max() > 0.1
    each = _noise(b, n, e, 1, hw, torch.Generator().manual_seed(0), like, "particle")[0].view(b, n, e, *hw)
    assert (each[:, 0] - each[:, 1]).abs().max() > 0.1
    assert _noise(b, n, e, 2, hw, None, like, "mean") == [None, None]
