"""PETS's compiled CPU kernel: the torch path's rewards and plan, and clear errors where it
cannot run."""

import dataclasses
import functools
import re
import shutil

import numpy as np
import pytest
import torch

from _pets import ensemble, planner_settings, reset_pets
from controllers.pets import cpu_kernel, planner
from controllers.pets.grid import ActuatorGrid
from controllers.pets.planner import Scales, plan


KERNEL_UNAVAILABLE = planner.cpu_kernel_unavailable(planner_settings(cpu_kernel=True), "cpu", (8, True, True))


@pytest.mark.skipif(KERNEL_UNAVAILABLE is not None, reason=str(KERNEL_UNAVAILABLE))
@pytest.mark.parametrize("horizon, hidden, linear_skip, predicts_change, lanes",
                         [(2, 8, True, True, None), (1, 5, False, False, None),
                          (2, 8, True, True, 4), (2, 8, True, True, 8), (2, 8, True, True, 16)])
def test_the_cpu_kernel_gives_the_torch_paths_rewards_and_plan(monkeypatch, horizon, hidden, linear_skip,
                                                               predicts_change, lanes):
    """A 7 × 7 grid without its corners (pixels off the actuators; rows that are no multiple of
    the kernel's pixel tiles), two loops of 50 candidates (no multiple of its blocks of 16);
    at the machine's vector width and at each width forced (its own layout and tiles), so
    every width's code is checked on any machine."""
    if lanes:
        native = cpu_kernel.library
        monkeypatch.setattr(cpu_kernel, "library", lambda *shape: native(*shape, lanes=lanes))
    side = 7
    index = np.array([i for i in range(side * side) if i not in (0, side - 1, side * (side - 1), side * side - 1)])
    grid = ActuatorGrid(index, side)
    torch.manual_seed(0)
    model = ensemble(members=3, hidden=hidden, linear_skip=linear_skip, predict_change=predicts_change)
    state = torch.randn(2, 8, side, side)
    prev = torch.randn(2, len(index)) * 0.1
    cfg = planner_settings(particles=150, members=3, elites=15, iterations=3, horizon=horizon)
    kernel_cfg = dataclasses.replace(cfg, cpu_kernel=True)
    args = (model, grid, torch.eye(len(index)), state, prev, Scales(1.0, 2.0, 0.5))
    reward_fns, plan_actions = [], planner._plan_actions
    monkeypatch.setattr(planner, "_plan_actions", lambda reward_fn, *_: reward_fns.append(reward_fn))
    with torch.inference_mode():
        for c in (cfg, kernel_cfg):
            plan(*args, c, torch.Generator().manual_seed(3))
        actions = torch.randn(2, 50, horizon, len(index))
        torch_reward, kernel_reward = (fn(actions) for fn in reward_fns)
    torch.testing.assert_close(kernel_reward, torch_reward, atol=1e-5, rtol=1e-5)
    monkeypatch.setattr(planner, "_plan_actions", plan_actions)  # the planner's own again (the width stays)
    with torch.inference_mode():
        fast, kernel = (plan(*args, c, torch.Generator().manual_seed(3)) for c in (cfg, kernel_cfg))
    torch.testing.assert_close(kernel, fast, atol=1e-5, rtol=1e-4)
    assert (kernel[:, 0] - prev).abs().max() > 1e-3  # the plan moved


@pytest.mark.parametrize("key, message", [("compile", "torch.compile on CPU needs a C.. compiler"),
                                          ("cpu_kernel", "the PETS CPU kernel needs a C.. compiler")])
def test_compile_or_the_cpu_kernel_without_a_cpu_compiler_is_a_clear_error(monkeypatch, key, message):
    from suite.errors import ConfigError
    monkeypatch.setattr(shutil, "which", lambda name: None)
    monkeypatch.setattr(cpu_kernel, "library", functools.cache(cpu_kernel.library.__wrapped__))  # none built yet
    with pytest.raises(ConfigError, match=f"controllers.pets.{key}: {message}"):
        reset_pets({key: True})


def test_the_cpu_kernel_for_settings_it_does_not_cover_is_a_clear_error():
    from suite.errors import ConfigError
    for changes, why in (({"propagation": "particle"}, "needs propagation = mean (particle)"),
                         ({"horizon": 3}, "plans (1, 2) steps ahead (horizon 3)"),
                         ({"member_average": False, "compile": True}, "needs member_average = true; replaces")):
        with pytest.raises(ConfigError, match=re.escape(f"controllers.pets.cpu_kernel: the CPU kernel {why}")):
            reset_pets({"cpu_kernel": True, **changes})


@pytest.mark.skipif(KERNEL_UNAVAILABLE is not None, reason=str(KERNEL_UNAVAILABLE))
def test_the_cpu_kernels_rewards_are_the_same_bits_at_every_vector_width(monkeypatch):
    """Each lane is one candidate and every sum runs in the same order in every lane (no sum
    across lanes), so the kernel built for 4, 8 or 16 floats a vector (SSE, AVX2, AVX-512
    hosts) gives bit-identical rewards: the PETS planner's scores do not depend on the host's
    vector width (docs/RESULTS.md: what does)."""
    side = 7
    index = np.array([i for i in range(side * side) if i not in (0, side - 1, side * (side - 1), side * side - 1)])
    grid = ActuatorGrid(index, side)
    torch.manual_seed(0)
    model = ensemble(members=3, hidden=8, linear_skip=True, predict_change=True)
    state, prev = torch.randn(2, 8, side, side), torch.randn(2, len(index)) * 0.1
    cfg = planner_settings(particles=150, members=3, elites=15, iterations=3, horizon=2, cpu_kernel=True)
    actions = torch.randn(2, 50, 2, len(index))
    native, rewards = cpu_kernel.library, {}
    for lanes in (4, 8, 16):
        reward_fns = []
        monkeypatch.setattr(cpu_kernel, "library", lambda *shape, lanes=lanes: native(*shape, lanes=lanes))
        monkeypatch.setattr(planner, "_plan_actions", lambda reward_fn, *_: reward_fns.append(reward_fn))
        with torch.inference_mode():
            plan(model, grid, torch.eye(len(index)), state, prev, Scales(1.0, 2.0, 0.5), cfg,
                 torch.Generator().manual_seed(3))
            rewards[lanes] = reward_fns[0](actions)
    assert torch.equal(rewards[4], rewards[8]) and torch.equal(rewards[8], rewards[16]), \
        {k: float((v - rewards[16]).abs().max()) for k, v in rewards.items()}
