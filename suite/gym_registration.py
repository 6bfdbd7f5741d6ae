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


def _episode_frames(profile: str) -> int:
    """``protocol.episode_frames`` of the default scenario at ``profile``, read from the TOML
    files without importing ``scenarios`` (which imports ``suite``: registering on ``import
    suite`` must not import it back). ``tests/test_gym.py`` checks it against
    ``load_scenario``."""
    import importlib.util
    import tomllib
    from pathlib import Path
    from .config import ProtocolConfig
    folder = Path(importlib.util.find_spec("scenarios").submodule_search_locations[0])
    frames = ProtocolConfig.episode_frames
    for path in (folder / "profiles" / f"{profile}.toml", folder / "mag0.toml"):  # later wins, as in the loader
        try:
            frames = tomllib.loads(path.read_text()).get("protocol", {}).get("episode_frames", frames)
        except (OSError, ValueError):  # a broken file: the loader says so when the env is made
            pass
    return int(frames)


def register() -> None:
    """Register every id of :data:`ENV_IDS` (idempotent); a machine without gymnasium skips it."""
    try:
        import gymnasium as gym
    except ImportError:  # gymnasium is a dependency; a partial install still imports suite
        return
    for profile, env_id in ENV_IDS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point="suite.gym_env:AOEnv", vector_entry_point="suite.gym_env:AOVectorEnv",
                         max_episode_steps=_episode_frames(profile), kwargs={"profile": profile})
