"""The gymnasium ids of the plant, registered when ``suite`` is imported.

gymnasium ≥ 1.0 loads no plugin entry points, so ``import suite`` (or the module-qualified
id ``gym.make("suite:aobench/AO-v0")``) is what registers them. One id per profile,
because the id fixes the episode length (``spec.max_episode_steps``, gymnasium's
``TimeLimit``): ``aobench/AO-v0`` is the ``ci`` profile, ``aobench/AO-quick-v0`` and
``aobench/AO-paper-v0`` the others. Only strings are registered: nothing heavier than
gymnasium and the profile files is imported until ``gym.make``.
"""

__all__ = ["ENV_IDS", "register"]

#: profile → gymnasium id
ENV_IDS = {"ci": "aobench/AO-v0", "quick": "aobench/AO-quick-v0", "paper": "aobench/AO-paper-v0"}


def register() -> None:
    """Register every id of :data:`ENV_IDS` (idempotent); a machine without gymnasium skips it."""
    try:
        import gymnasium as gym
    except ImportError:  # gymnasium is a dependency; a partial install still imports suite
        return
    from scenarios import DEFAULT_SCENARIO, load_scenario
    for profile, env_id in ENV_IDS.items():
        if env_id in gym.registry:
            continue
        steps = load_scenario(DEFAULT_SCENARIO, profile).protocol.episode_frames
        gym.register(id=env_id, entry_point="suite.gym_env:AOEnv", vector_entry_point="suite.gym_env:AOVectorEnv",
                     max_episode_steps=steps, kwargs={"profile": profile})
