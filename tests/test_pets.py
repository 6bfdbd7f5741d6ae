"""PETS parts: ensemble learning, bootstrap, batched = per-member, CEM, projection, fast = reference plan,
the CPU kernel = the torch path."""

import dataclasses
import functools
import re
import shutil

import numpy as np
import pytest
import torch

from controllers.pets import cpu_kernel, planner
from controllers.pets.grid import ActuatorGrid
from controllers.pets.model import ProbabilisticEnsemble
from controllers.pets.controller import modal_reward_map, state_images
from controllers.pets.planner import (CEMSettings, ModalSampling, Scales, _noise, _sample, cem, frame_reward, plan,
                                     plan_reference)
from controllers.pets.train import gaussian_nll, train_ensemble
from scenarios import load_scenario
from suite.calibration import calibrate

SIDE = 6
GRID = ActuatorGrid(np.arange(SIDE * SIDE), SIDE)


def linear_gaussian(samples, noise_std, seed):
    """Next image = 0.8·(channel 4) − 0.5·(action channel) + N(0, noise²), per pixel."""
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(samples, 9, SIDE, SIDE, generator=g)
    y = 0.8 * x[:, 4] - 0.5 * x[:, 8] + noise_std * torch.randn(samples, SIDE, SIDE, generator=g)
    return x, y


def _heldout_nll(model, x, y):
    with torch.no_grad():
        mean, logvar = model(x.unsqueeze(1).expand(-1, model.members, -1, -1, -1))
        return float(gaussian_nll(mean, logvar, y.unsqueeze(1), GRID.mask)), mean, logvar


def test_ensemble_learns_a_linear_gaussian_transition():
    noise = 0.3
    x, y = linear_gaussian(2000, noise, 0)
    xt, yt = linear_gaussian(500, noise, 1)
    torch.manual_seed(0)
    model = ProbabilisticEnsemble(3)
    before, _, _ = _heldout_nll(model, xt, yt)
    train_ensemble(model, x, y, GRID.mask, epochs=60, batch_size=64, lr=3e-3, generator=torch.Generator().manual_seed(0))
    after, mean, logvar = _heldout_nll(model, xt, yt)
    assert after < before - 1.0
    predicted_std = float(torch.exp(0.5 * logvar).mean())
    assert abs(predicted_std - noise) / noise < 0.2
    assert float(((mean - yt.unsqueeze(1)) ** 2).mean().sqrt()) < 1.2 * noise


@pytest.mark.parametrize("linear_skip", [False, True])
def test_bootstrap_members_differ_and_batched_equals_per_member(linear_skip):
    x, y = linear_gaussian(300, 0.3, 2)
    torch.manual_seed(1)
    model = ProbabilisticEnsemble(3, linear_skip=linear_skip)
    train_ensemble(model, x, y, GRID.mask, epochs=5, batch_size=64, lr=3e-3, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        mean, logvar = model(x[:50].unsqueeze(1).expand(-1, 3, -1, -1, -1))
        for m in range(3):
            ref_mean, ref_logvar = model.member_forward(m, x[:50])
            torch.testing.assert_close(mean[:, m], ref_mean, atol=1e-5, rtol=1e-5)
            torch.testing.assert_close(logvar[:, m], ref_logvar, atol=1e-5, rtol=1e-5)
    assert (mean[:, 0] - mean[:, 1]).abs().mean() > 1e-3  # different resamples, different members


@pytest.mark.parametrize("linear_skip", [False, True])
def test_batched_gradients_equal_the_per_member_gradients(linear_skip):
    """The batched head's hand-written backward (model._FirstLayerSplit) against autograd
    through the plain per-member ops."""
    x, y = linear_gaussian(40, 0.3, 3)
    model = ProbabilisticEnsemble(3, linear_skip=linear_skip)
    with torch.no_grad():
        model.conv1.weight.mul_(3.0)  # both signs of the first pre-activation, skip map included
    x = x.unsqueeze(1).expand(-1, 3, -1, -1, -1)
    mean, logvar = model(x)
    batched = torch.autograd.grad(gaussian_nll(mean, logvar, y.unsqueeze(1), GRID.mask), list(model.parameters()))
    per_member = [model.member_forward(m, x[:, m]) for m in range(3)]
    mean, logvar = (torch.stack(t, 1) for t in zip(*per_member))
    reference = torch.autograd.grad(gaussian_nll(mean, logvar, y.unsqueeze(1), GRID.mask), list(model.parameters()))
    for (name, _), got, want in zip(model.named_parameters(), batched, reference):
        torch.testing.assert_close(got, want, atol=1e-6, rtol=1e-4, msg=name)
    assert all(float(g.abs().sum()) > 0 for g in batched)


def test_first_layer_partition_sums_to_the_full_layer():
    model = ProbabilisticEnsemble(3)
    x = torch.randn(4, 3, 9, SIDE, SIDE)
    full = model.conv1(x.reshape(4, 27, SIDE, SIDE))
    parts = model.first_partial(x[:, :, :5], range(5), bias=True) + model.first_partial(x[:, :, 5:], range(5, 9))
    torch.testing.assert_close(parts, full, atol=1e-5, rtol=1e-5)


def test_cem_finds_the_optimum_of_a_known_quadratic():
    n = 20
    target = torch.linspace(-1, 1, 2 * n).view(1, 2, n)
    weights = torch.linspace(0.5, 2.0, n)
    cfg = CEMSettings(particles=400, elites=40, iterations=30, horizon=2)
    reward = lambda a: -(weights * (a - target.unsqueeze(1)) ** 2).sum(dim=(-2, -1))
    mu = cem(reward, torch.zeros(1, 2, n), cfg, torch.Generator().manual_seed(0), torch.eye(n))
    assert float((mu - target).abs().max()) < 0.05


def test_where_the_reward_is_flat_cem_returns_its_initial_mean_plus_a_random_walk():
    """In a direction the reward does not weigh, each iteration moves the sampling mean by the
    mean of K draws that were not selected on it: the plan is the initial mean (the previous
    action, or 0 without ``warm_start``) plus noise of rms σ·√(iterations / elites)."""
    b, n, half = 256, 20, 10
    cfg = CEMSettings(particles=200, elites=20, iterations=10, horizon=2)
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
    model = ProbabilisticEnsemble(3, linear_skip=True)
    state = torch.randn(2, 8, SIDE, SIDE)
    prev = torch.randn(2, SIDE * SIDE) * 0.1
    reward_map = torch.randn(SIDE * SIDE, 5)
    modes = ModalSampling.from_kl(torch.randn(SIDE * SIDE, 12, dtype=torch.float64))
    prev_in_span = prev @ modes.inverse.T @ modes.basis.T
    for horizon, averaged, propagation, weights, sampling in (
            (2, True, "mean", None, None), (2, False, "common", None, None), (3, True, "particle", None, None),
            (2, True, "mean", reward_map, None), (2, True, "mean", reward_map, modes),
            (3, True, "expected", None, None), (2, True, "expected", reward_map, None)):
        cfg = CEMSettings.for_ensemble(150, 3, 15, 3, horizon, averaged=averaged, propagation=propagation)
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
    model = ProbabilisticEnsemble(3, linear_skip=True)
    state = torch.randn(2, 8, SIDE, SIDE)
    prev = torch.randn(2, SIDE * SIDE) * 0.1
    cfg = CEMSettings.for_ensemble(150, 3, 15, 3, 3, propagation=propagation)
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
    model = ProbabilisticEnsemble(3, linear_skip=True)
    state = torch.randn(1, 8, SIDE, SIDE)
    prev = torch.randn(1, SIDE * SIDE) * 0.1
    cfg = CEMSettings.for_ensemble(150, 3, 15, 3, 2)
    args = (model, GRID, torch.eye(SIDE * SIDE), state, prev, Scales(1.0, 2.0, 0.5))
    with torch.inference_mode():
        eager = plan(*args, cfg, torch.Generator().manual_seed(3))
        compiled = plan(*args, dataclasses.replace(cfg, compiled=True), torch.Generator().manual_seed(3))
    torch.testing.assert_close(compiled, eager, atol=1e-6, rtol=1e-5)


KERNEL_UNAVAILABLE = planner.cpu_kernel_unavailable(CEMSettings(cpu_kernel=True), "cpu", False, (8, True, True))


@pytest.mark.skipif(KERNEL_UNAVAILABLE is not None, reason=str(KERNEL_UNAVAILABLE))
@pytest.mark.parametrize("horizon, hidden, linear_skip, predicts_change", [(2, 8, True, True), (1, 5, False, False)])
def test_the_cpu_kernel_gives_the_torch_paths_rewards_and_plan(monkeypatch, horizon, hidden, linear_skip,
                                                               predicts_change):
    """A 7 × 7 grid without its corners (pixels off the actuators; rows that are no multiple of
    the kernel's pixel tiles), two loops of 50 candidates (no multiple of its blocks of 16)."""
    side = 7
    index = np.array([i for i in range(side * side) if i not in (0, side - 1, side * (side - 1), side * side - 1)])
    grid = ActuatorGrid(index, side)
    torch.manual_seed(0)
    model = ProbabilisticEnsemble(3, hidden=hidden, linear_skip=linear_skip, predicts_change=predicts_change)
    state = torch.randn(2, 8, side, side)
    prev = torch.randn(2, len(index)) * 0.1
    cfg = CEMSettings.for_ensemble(150, 3, 15, 3, horizon)
    kernel_cfg = dataclasses.replace(cfg, cpu_kernel=True)
    args = (model, grid, torch.eye(len(index)), state, prev, Scales(1.0, 2.0, 0.5))
    reward_fns = []
    monkeypatch.setattr(planner, "_plan_first_action", lambda reward_fn, *_: reward_fns.append(reward_fn))
    with torch.inference_mode():
        for c in (cfg, kernel_cfg):
            plan(*args, c, torch.Generator().manual_seed(3))
        actions = torch.randn(2, 50, horizon, len(index))
        torch_reward, kernel_reward = (fn(actions) for fn in reward_fns)
    torch.testing.assert_close(kernel_reward, torch_reward, atol=1e-5, rtol=1e-5)
    monkeypatch.undo()
    with torch.inference_mode():
        fast, kernel = (plan(*args, c, torch.Generator().manual_seed(3)) for c in (cfg, kernel_cfg))
    torch.testing.assert_close(kernel, fast, atol=1e-5, rtol=1e-4)
    assert (kernel - prev).abs().max() > 1e-3  # the plan moved


@pytest.mark.parametrize("averaged", [True, False])
def test_ranking_by_the_member_mean_ignores_an_optimistic_member(averaged):
    """Member 0 predicts r̂ = a − 1 (optimum a = 1), member 1 predicts r̂ = 0 whatever the
    action. Ranked by the mean over members, CEM finds a = 1; with each particle its own
    candidate through one member, member 1's particles win every ranking and CEM learns nothing."""
    model = ProbabilisticEnsemble(2, predicts_change=False, linear_skip=True)
    with torch.no_grad():
        for p in model.parameters():
            p.zero_()
        skip = model.hidden  # member 0's skip map is first-layer output channel `hidden`
        model.conv1.weight[skip, 8, 1, 1] = 1.0
        model.conv1.bias[skip] = -1.0
    cfg = CEMSettings.for_ensemble(600, 2, 30, 10, 1, averaged=averaged, propagation="mean")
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


def test_state_images_hold_the_last_command_and_its_increments():
    """Channels: v_{t−1}/s_c, (v_{t−i} − v_{t−i−1})/s_a for i = 1…3, r_t…r_{t−3}/s_r; the four
    commands are recovered from them, so the state is the paper's, in another basis."""
    g = torch.Generator().manual_seed(0)
    v, r = torch.randn(4, 4, SIDE * SIDE, generator=g), torch.randn(4, 4, SIDE * SIDE, generator=g)
    sc = Scales(command=2.0, residual=3.0, action=0.5)
    x = state_images(GRID, v, r, sc).flatten(-2)
    recovered = [x[:, 0] * sc.command]
    for i in range(1, 4):
        recovered.append(recovered[-1] - x[:, i] * sc.action)
    torch.testing.assert_close(torch.stack(recovered, 1), v, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(x[:, 4:] * sc.residual, r, atol=1e-5, rtol=1e-5)


def test_a_model_without_the_action_input_keeps_its_weights_at_zero():
    x, y = linear_gaussian(200, 0.3, 4)
    model = ProbabilisticEnsemble(3, action_input=False)
    train_ensemble(model, x, y, GRID.mask, epochs=2, batch_size=64, lr=3e-3, generator=torch.Generator().manual_seed(0))
    assert float(model.conv1.weight[:, -1].abs().max()) == 0.0
    assert float(model.conv1.weight[:, :-1].abs().max()) > 0.0


def test_the_reward_is_quadratic_for_small_dm_errors_and_not_monotone_for_large_ones():
    """−‖C·w‖² for a static control-space DM error of rms a (no turbulence): −n_act·a² within
    25 % up to 300 nm; past ~2 µm the SH spots leave their 10-pixel field and the reward gets
    *better* again, so a 10 µm error scores above a 1 µm one. PETS maximises this reward."""
    from controllers.pets.probe import reward_curve
    rows = {r["command_rms_nm"]: r for r in reward_curve((10, 100, 300, 1000, 10000))}
    assert all(0.9 < rows[a]["reward_over_linear"] < 1.25 for a in (10, 100, 300))
    assert rows[10000]["reward_um2"] > rows[1000]["reward_um2"]


def test_the_modal_reward_is_minus_the_squared_kl_coefficients_and_the_voltage_reward_favours_high_modes():
    """ci calibration: for r = B·m the modal reward is −‖m‖² (each KL mode 1 m of pupil rms),
    whatever the mode; the paper's voltage reward −‖B·m‖² weighs the last mode over 1000×
    more than tip-tilt for the same OPD (the reason PETS's reward and Strehl disagree)."""
    cal = calibrate(load_scenario("mag0", "ci"))
    grid = ActuatorGrid(cal.actuator_index, cal.n_side)
    modes = torch.randn(4, cal.n_modes, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    images = grid.to_image((modes @ cal.tensor("kl_basis", dtype=torch.float64).T).float())
    reward_map = modal_reward_map(grid, cal.tensor("kl_basis", dtype=torch.float64))
    torch.testing.assert_close(frame_reward(images, grid, reward_map), -modes.pow(2).sum(1).float(),
                               rtol=1e-4, atol=1e-4)
    unit = grid.to_image(cal.tensor("kl_basis").T)  # (n_modes, H, W): 1 m rms each
    voltage = -frame_reward(unit, grid)
    assert float(voltage[-1] / voltage[0]) > 1000


def test_the_residual_split_adds_up_and_its_replay_reproduces_the_stored_reward():
    """Replaying a stored integrator run's commands in a fresh plant gives back its reward
    (within 3 %), correctable² + rest² = residual² (orthogonal least-squares split), and the
    command's increment per KL group is the gain times the WFS's view."""
    from controllers.pets.probe import residual_split
    from suite.store import RunSpec, RunStore, default_store_root
    r = residual_split("integrator")
    assert abs(r["reward_um2"] - r["stored_reward_um2"]) < 0.03 * abs(r["stored_reward_um2"])
    assert abs(r["correctable_nm"] ** 2 + r["rest_nm"] ** 2 - r["residual_nm"] ** 2) < 0.01 * r["residual_nm"] ** 2
    assert 0 < r["correctable_nm"] < r["residual_nm"]
    # the KL groups' true errors make up the correctable part (the 67 modes span nearly all
    # of the 69 actuators' surfaces), and the voltage reward is nearly all in modes 31–67
    true2 = sum(m["true_nm"] ** 2 for m in r["modes"])
    assert 0.95 * r["correctable_nm"] ** 2 < true2 <= 1.01 * r["correctable_nm"] ** 2
    assert r["modes"][-1]["reward_share"] > 0.9 > r["modes"][0]["reward_share"]
    # the integrator's increment is −g·C·w, and C·w lies in the KL modes' span: per group its
    # size is the gain times the WFS's view (to the 0.1 nm rounding and the replay's 1.5 %)
    gain = RunStore(default_store_root()).get(RunSpec("mag0", "integrator", "ci", 0, settings={})).summary["gain"]
    for m in r["modes"]:
        assert abs(m["increment_nm"] - gain * m["seen_nm"]) < 0.02 * gain * m["seen_nm"] + 0.1


def test_the_closed_loop_radius_of_an_integrator_is_the_root_of_its_gain():
    """z² − z + g = 0 for a_t = −g·r_t with the 2-frame delay: |z| = √g for g > ¼, and the
    delay-compensated deadbeat a_t = −r_t − a_{t−1} puts every pole at 0."""
    from controllers.pets.probe import _closed_loop_radius
    for g in (0.3, 0.6, 0.9, 1.2):
        k = np.zeros(8)
        k[4] = -g
        assert abs(_closed_loop_radius(k) - np.sqrt(g)) < 1e-9
    k = np.zeros(8)
    k[[1, 4]] = -1.0
    assert _closed_loop_radius(k) < 1e-3


@pytest.mark.parametrize("response, radius", [(1.0, 0.0), (0.4, np.sqrt(1.5))])
def test_the_linearised_planner_of_the_exact_delay_model(response, radius):
    """The exact model r̂_{t+1} − r_t = g·a_{t−1} linearises to one-step and rollout gains g
    on every KL mode; g = 1 gives a deadbeat loop (radius 0), g = 0.4 makes the planner
    over-correct by 1/g: poles at |1 − 1/g|^½ = √1.5, a runaway."""
    from controllers.base import Observation, controller_settings
    from controllers.pets.controller import PETS
    from controllers.pets.probe import exact_delay_model, linearised_planner
    from suite.plant import Plant
    s = load_scenario("mag0", "ci")
    ctrl = PETS()
    ctrl.reset(calibrate(s), torch.Generator().manual_seed(0),
               controller_settings(PETS, s.controllers.get("pets", {}), {"integrator_gain": 0.5}))
    plant = Plant(s.plant, seed=0)
    for t in range(100):
        plant.apply(ctrl.act(Observation(t, plant.measure())))
        plant.step()
    ctrl.model = exact_delay_model(ctrl)
    with torch.no_grad():
        ctrl.model.conv1.weight.mul_(response)
    lin = linearised_planner(ctrl, samples=10)
    assert np.allclose(lin["one_step"], response, atol=0.02)
    assert np.allclose(lin["rollout"], response, atol=0.02)
    assert np.allclose(lin["radius"], radius, atol=0.15)  # a 5-fold root at 0 moves as ε^⅕


def _reset_pets(changes):
    from controllers.base import controller_settings
    from controllers.pets.controller import PETS
    s = load_scenario("mag0", "ci")
    settings = controller_settings(PETS, {**s.controllers.get("pets", {}), **changes}, {"integrator_gain": 0.5})
    ctrl = PETS()
    ctrl.reset(calibrate(s), torch.Generator().manual_seed(0), settings)
    return ctrl


@pytest.mark.parametrize("reinitialise", [True, False])
def test_retraining_starts_afresh_or_goes_on_from_the_last_model(reinitialise):
    """``reinitialise`` (the paper's): a new model and new normalisation each episode; false:
    the last model trained on, in the units it learned in."""
    from controllers.base import Observation
    ctrl = _reset_pets({"reinitialise": reinitialise, "epochs": 1, "particles": 30, "elites": 3, "iterations": 1})
    slopes = torch.Generator().manual_seed(1)
    models = []
    for episode in range(2):
        for t in range(80):
            ctrl.act(Observation(t, torch.randn(1, ctrl.C.shape[1], generator=slopes) * (1 + episode)))
        ctrl.end_episode(episode)
        models.append((ctrl.model, ctrl.scales, ctrl.model.conv1.weight.detach().clone()))
    (first, first_scales, first_weight), (second, second_scales, second_weight) = models
    assert (second is first) == (not reinitialise)
    assert (second_scales == first_scales) == (not reinitialise)  # the slopes doubled: new data, new scales
    assert not torch.equal(second_weight, first_weight)


@pytest.mark.parametrize("key, message", [("compile", "torch.compile on CPU needs a C.. compiler"),
                                          ("cpu_kernel", "the PETS CPU kernel needs a C.. compiler")])
def test_compile_or_the_cpu_kernel_without_a_cpu_compiler_is_a_clear_error(monkeypatch, key, message):
    from suite.errors import ConfigError
    monkeypatch.setattr(shutil, "which", lambda name: None)
    monkeypatch.setattr(cpu_kernel, "library", functools.cache(cpu_kernel.library.__wrapped__))  # none built yet
    with pytest.raises(ConfigError, match=f"controllers.pets.{key}: {message}"):
        _reset_pets({key: True})


def test_the_cpu_kernel_for_settings_it_does_not_cover_is_a_clear_error():
    from suite.errors import ConfigError
    for changes, why in (({"propagation": "particle"}, "needs propagation = mean (particle)"),
                         ({"reward": "modal"}, "needs reward = voltage"),
                         ({"horizon": 3}, "plans (1, 2) steps ahead (horizon 3)"),
                         ({"member_average": False, "compile": True}, "needs member_average = true; replaces")):
        with pytest.raises(ConfigError, match=re.escape(f"controllers.pets.cpu_kernel: the CPU kernel {why}")):
            _reset_pets({"cpu_kernel": True, **changes})


def test_an_unknown_choice_setting_is_a_clear_error():
    from suite.errors import ConfigError
    for key, value, valid in (("first_episode", "lqg", "integrator, random"), ("reward", "strehl", "voltage, modal"),
                              ("sampling", "kl", "voltage, modal"), ("initial_mean", "last", "previous, zero"),
                              ("propagation", "Mean", "mean, expected, common, particle")):
        with pytest.raises(ConfigError, match=f"controllers.pets.{key}: '{value}'; valid choices: {valid}"):
            _reset_pets({key: value})
