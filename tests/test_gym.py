"""The gymnasium environment: the checker passes, rollouts are seeded, the reward is the paper's."""

import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env

import suite  # noqa: F401  (registers the aobench ids)
from suite.contrast import CoronagraphImager
from suite.gym_env import render_frame


def test_env_passes_the_gymnasium_checker():
    for kind in ("slopes", "voltages"):
        env = gym.make("aobench/AO-v0", scenario="mag0", profile="ci", observation=kind)
        check_env(env.unwrapped, skip_render_check=True)
    check_env(gym.make("aobench/AO-v0", render_mode="rgb_array").unwrapped)


@pytest.mark.parametrize("code", [
    "import gymnasium as gym, suite; env = gym.make('aobench/AO-v0', scenario='mag0', profile='ci')",
    "import gymnasium as gym; env = gym.make('suite:aobench/AO-v0', scenario='mag0')",
    "import gymnasium as gym; env = gym.make('suite.gym_env:aobench/AO-paper-v0')",
])
def test_both_documented_forms_make_the_env_in_a_fresh_interpreter(code):
    out = subprocess.run([sys.executable, "-c", code + "; print(env.spec.id, env.spec.max_episode_steps)"],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    env_id, steps = out.stdout.split()
    assert steps == ("400" if "paper" in env_id else "200")  # the profile's protocol.episode_frames


def test_the_id_cuts_episodes_at_its_profiles_episode_length():
    from scenarios import load_scenario
    for env_id, profile in (("aobench/AO-v0", "ci"), ("aobench/AO-quick-v0", "quick"), ("aobench/AO-paper-v0", "paper")):
        assert gym.spec(env_id).max_episode_steps == load_scenario("mag0", profile).protocol.episode_frames
        assert gym.spec(env_id).kwargs["profile"] == profile


def test_render_shows_the_pupil_phase_and_a_psf_that_a_tilt_moves_by_one_lambda_over_d():
    n, wavelength = 64, 1.65e-6
    y, x = (np.mgrid[:n, :n] + 0.5) / n - 0.5  # across the pupil, in units of D
    mask = (np.hypot(x, y) <= 0.5).astype(np.float32)
    imager = CoronagraphImager(mask, n, wavelength)
    size = imager.size * 4  # 4 display pixels per focal-plane pixel

    def psf_peak(opd):
        img = render_frame(opd, mask, imager, wavelength, size=size)
        assert img.shape == (size, 2 * size, 3) and img.dtype == np.uint8
        brightness = img[:, size:].astype(float).sum(axis=-1)
        return np.array(np.unravel_index(brightness.argmax(), brightness.shape)) // 4, img

    flat, img = psf_peak(np.zeros((n, n)))
    assert tuple(flat) == (imager.center, imager.center)  # the diffraction-limited PSF is centred
    assert (img[0, 0] == 0).all()  # outside the pupil: black
    tilted, _ = psf_peak(x * wavelength * mask)  # one wave of tilt across D: the PSF moves by 1 λ/D
    assert tuple(tilted - flat) == (0, int(imager.px_per_ld))


def test_an_env_step_computes_with_its_threads_and_gives_the_callers_back(monkeypatch):
    from suite.plant import Plant
    seen, step = [], Plant.step
    monkeypatch.setattr(Plant, "step", lambda self: (seen.append(torch.get_num_threads()), step(self))[1])
    before = torch.get_num_threads()
    for threads in (1, 2):
        env = gym.make("aobench/AO-v0", threads=threads)
        env.reset(seed=0)
        env.step(env.action_space.sample() * 0)
        assert seen[-1] == threads and torch.get_num_threads() == before


def _rollout(seed, steps=20):
    env = gym.make("aobench/AO-v0", scenario="mag9", profile="ci")
    obs, _ = env.reset(seed=seed)
    env.action_space.seed(seed)
    out = [obs]
    for _ in range(steps):
        obs, reward, *_ = env.step(env.action_space.sample() * 0.01)
        out.append(obs)
        out.append(np.array([reward]))
    return np.concatenate(out)


def test_seeded_rollouts_are_deterministic():
    np.testing.assert_array_equal(_rollout(3), _rollout(3))
    assert not np.array_equal(_rollout(3), _rollout(4))


def test_a_leaky_integrator_policy_earns_more_reward_than_open_loop():
    env = gym.make("aobench/AO-v0", scenario="mag0", profile="ci", observation="voltages")
    totals = {}
    for gain in (0.0, 0.5):
        obs, _ = env.reset(seed=0)
        rewards, strehl = [], []
        for t in range(env.unwrapped.max_steps):
            obs, reward, terminated, truncated, info = env.step(-gain * obs)
            rewards.append(reward)
            strehl.append(info["strehl_h"])
        assert truncated
        totals[gain] = (np.mean(rewards[50:]), np.mean(strehl[50:]))  # after the loop has closed
    assert totals[0.5][0] > totals[0.0][0] / 3 and totals[0.5][1] > 0.7 > totals[0.0][1]  # rewards are < 0


def test_the_vector_env_steps_independent_seeded_loops_and_autoresets():
    envs = gym.make_vec("aobench/AO-v0", num_envs=3, vectorization_mode="vector_entry_point",
                        scenario="mag0", profile="ci", observation="voltages")
    obs, info = envs.reset(seed=5)
    assert obs.shape == (3, 69) and envs.action_space.shape == (3, 69)
    assert not np.allclose(obs[0], obs[1])  # independent turbulence per loop
    n = envs.unwrapped.loop.max_steps
    rewards = []
    for t in range(n):
        obs, reward, terminated, truncated, info = envs.step(-0.5 * obs)
        rewards.append(reward)
        assert truncated.all() == (t == n - 1) and not terminated.any()
    assert np.mean(rewards[50:], axis=0).shape == (3,) and info["strehl_h"].min() > 0.7  # closed loops
    first, reward, *_ = envs.step(np.zeros((3, 69)))  # next-step autoreset: back to the first frame
    again, _ = envs.reset(seed=5)
    np.testing.assert_array_equal(reward, 0.0)
    assert first.shape == again.shape
    obs1, _ = gym.make_vec("aobench/AO-v0", num_envs=3, vectorization_mode="vector_entry_point").reset(seed=5)
    assert obs1.shape == (3, 104)


def test_the_vector_env_takes_a_seed_per_loop_and_masks_its_info():
    envs = gym.make_vec("aobench/AO-v0", num_envs=2, vectorization_mode="vector_entry_point")
    a, info = envs.reset(seed=[3, 4])
    b, _ = envs.reset(seed=[3, 4])
    c, _ = envs.reset(seed=[4, 3])
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    for key in ("strehl_h", "residual_rms_m"):
        assert info[key].shape == (2,) and info[f"_{key}"].dtype == bool and info[f"_{key}"].all()
    *_, info = envs.step(np.zeros((2, 69)))
    assert info["_strehl_h"].all()
    with pytest.raises(ValueError, match="3 seeds for 2 loops"):
        envs.reset(seed=[1, 2, 3])
    assert envs.unwrapped.loop.max_steps == gym.spec("aobench/AO-v0").max_episode_steps
    assert envs.render() is None
    shown = gym.make_vec("aobench/AO-v0", num_envs=2, vectorization_mode="vector_entry_point", render_mode="rgb_array")
    shown.reset(seed=0)
    assert shown.render().shape == (256, 512, 3)
