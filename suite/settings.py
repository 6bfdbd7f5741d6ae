"""A controller's settings: merged from its defaults, the scenario and the command line,
validated, and their 0 placeholders filled.

Order (later wins): the ``Settings`` dataclass's defaults < the scenario's
``[controllers.<name>]`` < explicit overrides (``--set controller.<field>=…``). A value
is converted and type-checked by ``suite.config.from_dict`` and range-checked by the
dataclass's ``check``; a bad one is a one-line ``ConfigError`` naming the key.

Placeholders (a setting at 0): the ``tunable`` setting means "the value tuned for this
scenario"; a ``borrowed`` setting "the tuned value of another controller"; the
``budget_setting`` "the whole learning budget". :func:`resolve` fills them, the tuned
ones through a callback (``suite.tuning.resolve_settings`` passes the tuner), so this
module needs neither the tuner nor the loop.
"""

from collections.abc import Callable
import dataclasses

from .config import from_dict, to_dict
from .errors import ConfigError

__all__ = ["controller_settings", "defaults", "resolve", "tuned_placeholders"]


def defaults(cls) -> dict:
    """The controller's default settings as a plain dict (JSON-ready)."""
    return to_dict(cls.Settings())


def controller_settings(cls, scenario_settings, overrides: dict):
    """``cls.Settings`` from defaults < ``scenario_settings`` < ``overrides``; unknown keys,
    wrong types and out-of-range values raise ``ConfigError``."""
    key = f"controllers.{cls.name}"
    if not isinstance(scenario_settings, dict):
        raise ConfigError(f"{key}: expected a table of settings, got {scenario_settings!r}")
    valid = [f.name for f in dataclasses.fields(cls.Settings)]
    for where, src in ((key, scenario_settings), ("--set controller", overrides)):
        for k in src:
            if k not in valid:
                raise ConfigError(f"{where}: unknown setting {k!r} for controller {cls.name!r}; "
                                  f"valid: {', '.join(sorted(valid)) or 'none'}")
    settings = from_dict(cls.Settings, {**scenario_settings, **overrides}, key)
    settings.check(key)
    return settings


def tuned_placeholders(cls, settings) -> dict[str, str]:
    """{setting: controller whose tuned value fills it} for the settings still at 0: the
    ``tunable`` (its own) and the ``borrowed`` ones."""
    owners = ({cls.tunable: cls.name} if cls.tunable else {}) | dict(cls.borrowed)
    return {name: owner for name, owner in owners.items() if _is_zero(getattr(settings, name))}


def resolve(cls, settings, learning_frames: int, tuned: Callable[[str], float] | None = None):
    """``settings`` with every placeholder filled: the tunable with ``tuned(cls.name)``, a
    borrowed setting with ``tuned(other)``, the budget setting with ``learning_frames``
    (and checked against it). ``tuned`` None: a tuned placeholder left is an error."""
    key = f"controllers.{cls.name}"
    fill = {}
    for name, owner in tuned_placeholders(cls, settings).items():
        if tuned is None:
            raise ConfigError(f"{key}.{name} = 0 means the tuned value of {owner!r}; resolve the settings "
                              "with suite.tuning.resolve_settings or give a value")
        fill[name] = tuned(owner)
    if name := cls.budget_setting:
        frames = getattr(settings, name) or learning_frames
        if frames > learning_frames:
            raise ConfigError(f"{key}.{name} = {frames} exceeds the learning budget "
                              f"protocol.episodes × episode_frames = {learning_frames} frames")
        fill[name] = frames
    return dataclasses.replace(settings, **fill)


def _is_zero(value) -> bool:
    return not isinstance(value, (list, tuple)) and value == 0
