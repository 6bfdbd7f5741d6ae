"""Scenario registry: one TOML file per scenario, one per profile, merged over the defaults.

Resolution order (later wins): SPEC defaults (``suite.config``) < profile file
(``profiles/<profile>.toml``) < scenario file (``<name>.toml``) < ``--set`` overrides.
A key path may name one element of a list by its index, from 0:
``plant.atmosphere.layers.0.speed_m_s=20`` changes the first layer's wind only.
"""

from pathlib import Path
import re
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
    except UnicodeDecodeError:
        raise ConfigError(f"{path.name}: not valid TOML (not UTF-8 text)") from None
    except OSError as e:
        raise ConfigError(f"{path}: cannot read it ({e.strerror})") from None


#: keys a scenario file or ``--set`` may not give: the name and profile are the file's and
#: the ``--profile``'s (a run stored under another name would be mislabelled)
_IDENTITY = ("name", "profile")
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")


def _no_identity(data: dict, where: str) -> None:
    for k in _IDENTITY:
        if k in data:
            raise ConfigError(f"{where}: '{k}' cannot be set; a scenario's name is its file's and its profile "
                              "is --profile")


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
    if not _NAME.match(name):
        raise ConfigError(f"scenario name {name!r}: use letters, digits, '.', '_' and '-' only")
    profile_data, own = _read(HERE / "profiles" / f"{profile}.toml"), _read(Path(path))
    _no_identity(profile_data, f"profiles/{profile}.toml")
    _no_identity(own, Path(path).name)
    data = _merge(_merge(_defaults(), profile_data), own)
    data.pop("description", None)
    description = own.get("description", "")
    for o in overrides:
        top = parse_override(o) if isinstance(o, str) else o
        _no_identity(top, f"--set {o}" if isinstance(o, str) else "overrides")
        data = _merge(data, top)
    scenario = from_dict(Scenario, {"name": name, "profile": profile, "description": description, **data})
    scenario.check()
    return scenario
