"""Scenario registry: one TOML file per scenario, one per profile, merged over the defaults.

Resolution order (later wins): SPEC defaults (``suite.config``) < profile file
(``profiles/<profile>.toml``) < scenario file (``<name>.toml``) < ``--set`` overrides.
"""

from pathlib import Path
import tomllib

from suite.config import Scenario, from_dict
from suite.errors import ConfigError, UnknownNameError

__all__ = ["DEFAULT_SCENARIO", "DEFAULT_PROFILE", "list_scenarios", "list_profiles",
           "load_scenario", "parse_override"]

HERE = Path(__file__).parent
DEFAULT_SCENARIO = "mag0"
DEFAULT_PROFILE = "ci"


def list_scenarios() -> list[str]:
    return sorted(p.stem for p in HERE.glob("*.toml"))


def list_profiles() -> list[str]:
    return sorted(p.stem for p in (HERE / "profiles").glob("*.toml"))


def _read(path: Path) -> dict:
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path.name}: not valid TOML ({e})") from None


def _merge(base: dict, top: dict) -> dict:
    out = dict(base)
    for k, v in top.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def parse_override(text: str) -> dict:
    """``'plant.wfs.magnitude=9'`` → ``{'plant': {'wfs': {'magnitude': 9}}}`` (value in TOML syntax)."""
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ConfigError(f"--set {text!r}: expected KEY=VALUE, e.g. plant.wfs.magnitude=9")
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()  # bare words are strings
    out = value
    for part in reversed(key.split(".")):
        out = {part: out}
    return out


def load_scenario(name: str = DEFAULT_SCENARIO, profile: str = DEFAULT_PROFILE,
                  overrides=(), path: str | Path | None = None) -> Scenario:
    """Resolve and validate a scenario; ``path`` loads a file outside the registry."""
    if profile not in list_profiles():
        raise UnknownNameError("profile", profile, list_profiles())
    if path is None:
        if name not in list_scenarios():
            raise UnknownNameError("scenario", name, list_scenarios())
        path = HERE / f"{name}.toml"
    data = _merge(_read(HERE / "profiles" / f"{profile}.toml"), _read(Path(path)))
    data.pop("description", None)
    description = _read(Path(path)).get("description", "")
    for o in overrides:
        data = _merge(data, parse_override(o) if isinstance(o, str) else o)
    scenario = from_dict(Scenario, {"name": name, "profile": profile, "description": description, **data})
    scenario.check()
    return scenario
