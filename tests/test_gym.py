"""The gymnasium environment: the checker passes, rollouts are seeded, the reward is the paper's."""

import gymnasium as gym
import numpy as np
from gymnasium.utils.env_checker import check_env

import suite.gym_env  # noqa: F401  (registers aobench/AO-v0)


def test_env_passes_the_gymnasium_checker():
    for kind in ("slopes", "voltages"):
        env = gym.make("aobench/AO-v0", scenario="mag0", profile="ci", observation=kind)
        check_env(env.unwrapped, skip_render_check=True)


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
