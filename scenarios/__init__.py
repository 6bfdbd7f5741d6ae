"""Scenario registry: one TOML file per scenario, one per profile, merged over the defaults.

Resolution order (later wins): SPEC defaults (``suite.config``) < profile file
(``profiles/<profile>.toml``) < scenario file (``<name>.toml``) < ``--set`` overrides.
A key path may name one element of a list by its index, from 0:
``plant.atmosphere.layers.0.speed_m_s=20`` changes the first layer's wind only.
"""

from pathlib import Path
import tomllib

from suite.config import Scenario, from_dict, to_dict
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


def _merge(base: dict, top: dict, key: str = "") -> dict:
    """``top`` over ``base``, tables key by key; a table of indices over a list, element by element."""
    out = dict(base)
    for k, v in top.items():
        sub = f"{key}.{k}" if key else k
        old = out.get(k)
        if isinstance(v, dict) and isinstance(old, dict):
            out[k] = _merge(old, v, sub)
        elif isinstance(v, dict) and isinstance(old, list) and all(i.isdigit() for i in v):
            out[k] = _merge_elements(old, v, sub)
        else:
            out[k] = v
    return out


def _merge_elements(base: list, top: dict, key: str) -> list:
    """``{"0": {...}}`` over a list: element 0 merged (a table) or replaced (a value)."""
    out = list(base)
    for i, v in top.items():
        if int(i) >= len(out):
            raise ConfigError(f"{key}.{i}: no such element; {key} has {len(out)} (indices 0–{len(out) - 1})")
        old = out[int(i)]
        out[int(i)] = _merge(old, v, f"{key}.{i}") if isinstance(v, dict) and isinstance(old, dict) else v
    return out


def _defaults() -> dict:
    """The SPEC defaults as nested dicts, the base every scenario is merged over."""
    data = to_dict(Scenario(name="", profile=""))
    for k in ("name", "profile", "description"):
        data.pop(k)
    return data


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
    data = _merge(_merge(_defaults(), _read(HERE / "profiles" / f"{profile}.toml")), _read(Path(path)))
    data.pop("description", None)
    description = _read(Path(path)).get("description", "")
    for o in overrides:
        data = _merge(data, parse_override(o) if isinstance(o, str) else o)
    scenario = from_dict(Scenario, {"name": name, "profile": profile, "description": description, **data})
    scenario.check()
    return scenario
