"""Scenario configuration: frozen dataclasses built from nested dicts with clear errors.

Field defaults are the paper's system (SPEC §2); profiles and scenario files
override them. Units are in the field names (``_m``, ``_hz``, ``_deg``, ``_e``).
"""

from dataclasses import MISSING, dataclass, field, fields, is_dataclass, asdict
import math
import types
import typing

from .errors import ConfigError

__all__ = ["LayerConfig", "AtmosphereConfig", "TelescopeConfig", "WFSConfig", "DMConfig",
           "MisregistrationConfig", "PlantConfig", "CalibrationConfig", "ProtocolConfig",
           "Scenario", "from_dict", "require", "to_dict"]


def require(cond: bool, key: str, msg: str):
    """Raise ``ConfigError("<key>: <msg>")`` unless ``cond``: the one-line error of a bad value."""
    if not cond:
        raise ConfigError(f"{key}: {msg}")


@dataclass(frozen=True)
class LayerConfig:
    fraction: float
    speed_m_s: float
    direction_deg: float
    altitude_km: float = 0.0
    L0_m: float = 30.0

    def check(self, key):
        require(0 < self.fraction <= 1, f"{key}.fraction", f"must be in (0, 1], got {self.fraction}")
        require(self.speed_m_s >= 0, f"{key}.speed_m_s", f"must be ≥ 0, got {self.speed_m_s}")
        require(self.L0_m > 0, f"{key}.L0_m", f"must be > 0, got {self.L0_m}")


_PAPER_LAYERS = (LayerConfig(0.70, 15.0, 0.0, 0.0), LayerConfig(0.25, 3.0, 45.0, 4.0),
                 LayerConfig(0.05, 7.5, 90.0, 10.0))


@dataclass(frozen=True)
class AtmosphereConfig:
    r0_m: float = 0.15  # at 550 nm
    layers: tuple[LayerConfig, ...] = _PAPER_LAYERS

    def check(self, key):
        require(self.r0_m > 0, f"{key}.r0_m", f"must be > 0 (Fried parameter in m), got {self.r0_m}")
        require(len(self.layers) > 0, f"{key}.layers", "needs at least one layer")
        for i, layer in enumerate(self.layers):
            layer.check(f"{key}.layers[{i}]")
        total = sum(layer.fraction for layer in self.layers)
        require(abs(total - 1) < 1e-6, f"{key}.layers", f"Cn² fractions must sum to 1, got {total}")


@dataclass(frozen=True)
class TelescopeConfig:
    diameter_m: float = 8.0
    obstruction: float = 0.14  # fraction of D
    n_subapertures: int = 23
    pupil_samples: int = 8  # pupil pixels per subaperture side

    def check(self, key):
        require(self.diameter_m > 0, f"{key}.diameter_m", f"must be > 0, got {self.diameter_m}")
        require(0 <= self.obstruction < 1, f"{key}.obstruction", f"must be in [0, 1), got {self.obstruction}")
        require(self.n_subapertures >= 2, f"{key}.n_subapertures", f"must be ≥ 2, got {self.n_subapertures}")
        require(self.pupil_samples >= 4, f"{key}.pupil_samples", f"must be ≥ 4, got {self.pupil_samples}")


@dataclass(frozen=True)
class WFSConfig:
    wavelength_m: float = 550e-9
    pixels: int = 10  # detector pixels per lenslet side
    magnitude: float = 0.0
    read_noise_e: float = 5.0
    threshold_sigma: float = 1.0  # CoG threshold in units of the read noise (docs/CONVENTIONS.md)
    photon_noise: bool = True

    def check(self, key):
        require(self.wavelength_m > 0, f"{key}.wavelength_m", f"must be > 0, got {self.wavelength_m}")
        require(self.pixels >= 2, f"{key}.pixels", f"must be ≥ 2, got {self.pixels}")
        require(self.read_noise_e >= 0, f"{key}.read_noise_e", f"must be ≥ 0, got {self.read_noise_e}")
        require(self.threshold_sigma >= 0, f"{key}.threshold_sigma", f"must be ≥ 0, got {self.threshold_sigma}")
        require(-5 <= self.magnitude <= 25, f"{key}.magnitude", f"must be in [−5, 25], got {self.magnitude}")


@dataclass(frozen=True)
class DMConfig:
    coupling: float = 0.45  # influence at the neighbouring actuator
    stroke_m: float = 10e-6  # commands saturate at ±stroke (3× the largest closed-loop command)

    def check(self, key):
        require(0 < self.coupling < 1, f"{key}.coupling", f"must be in (0, 1), got {self.coupling}")
        require(self.stroke_m > 0, f"{key}.stroke_m", f"must be > 0, got {self.stroke_m}")


@dataclass(frozen=True)
class MisregistrationConfig:
    shift: float = 0.0  # fraction of the subaperture pitch
    angle_deg: float = 0.0  # direction of the DM shift, from +x towards +y

    def check(self, key):
        require(0 <= self.shift < 1, f"{key}.shift", f"must be in [0, 1) pitch, got {self.shift}")


@dataclass(frozen=True)
class PlantConfig:
    telescope: TelescopeConfig = TelescopeConfig()
    atmosphere: AtmosphereConfig = AtmosphereConfig()
    wfs: WFSConfig = WFSConfig()
    dm: DMConfig = DMConfig()
    misregistration: MisregistrationConfig = MisregistrationConfig()
    frame_rate_hz: float = 500.0
    delay_frames: int = 2
    science_wavelength_m: float = 1.65e-6

    def check(self, key):
        for f in ("telescope", "atmosphere", "wfs", "dm", "misregistration"):
            getattr(self, f).check(f"{key}.{f}")
        require(self.frame_rate_hz > 0, f"{key}.frame_rate_hz", f"must be > 0, got {self.frame_rate_hz}")
        require(self.delay_frames in (1, 2, 3), f"{key}.delay_frames", f"must be 1, 2 or 3, got {self.delay_frames}")
        require(self.science_wavelength_m > 0, f"{key}.science_wavelength_m", "must be > 0")

    @property
    def n_actuators_side(self) -> int:
        return self.telescope.n_subapertures + 1  # Fried geometry


@dataclass(frozen=True)
class CalibrationConfig:
    max_condition: float = 25.0  # keep the most KL modes with cond(D·B) ≤ this (docs/CONVENTIONS.md)
    n_modes: int = 0  # > 0 overrides max_condition
    push_m: float = 10e-9  # push–pull amplitude (m OPD)

    def check(self, key):
        require(self.max_condition > 1, f"{key}.max_condition", f"must be > 1, got {self.max_condition}")
        require(self.n_modes >= 0, f"{key}.n_modes", f"must be ≥ 0, got {self.n_modes}")
        require(self.push_m > 0, f"{key}.push_m", f"must be > 0, got {self.push_m}")


SEED_LIMIT = 2 ** 63  # seeds are in [0, 2^63)


@dataclass(frozen=True)
class ProtocolConfig:
    frames: int = 8000  # evaluation frames
    transient_frames: int = 100  # discarded before the evaluation window
    seed: int = 0
    episode_frames: int = 400  # learning controllers train per episode
    episodes: int = 20  # learning budget in episodes (before evaluation)
    tune_gains: tuple[float, ...] = (0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8)
    tune_frames: int = 2000
    unstable_factor: float = 0.5  # unstable if window-mean residual > factor × open-loop rms
    unstable_window: int = 50
    contrast_every: int = 10  # accumulate the long-exposure contrast every k-th evaluation frame (0: off)

    def check(self, key):
        require(self.frames > 0, f"{key}.frames", f"must be > 0, got {self.frames}")
        require(0 <= self.seed < SEED_LIMIT, f"{key}.seed", f"must be in [0, 2^63), got {self.seed}")
        require(self.transient_frames >= 0, f"{key}.transient_frames", "must be ≥ 0")
        require(self.episode_frames > 0, f"{key}.episode_frames", "must be > 0")
        require(self.episodes >= 0, f"{key}.episodes", "must be ≥ 0")
        require(len(self.tune_gains) > 0 and all(0 < g < 2 for g in self.tune_gains),
                 f"{key}.tune_gains", f"must be a non-empty list of gains in (0, 2), got {self.tune_gains}")
        require(self.tune_frames > 0, f"{key}.tune_frames", "must be > 0")
        require(0 < self.unstable_factor, f"{key}.unstable_factor", "must be > 0")
        require(self.unstable_window > 0, f"{key}.unstable_window", "must be > 0")
        require(self.contrast_every >= 0, f"{key}.contrast_every", "must be ≥ 0 (0 switches it off)")


@dataclass(frozen=True)
class Scenario:
    name: str
    profile: str
    description: str = ""
    plant: PlantConfig = PlantConfig()
    calibration: CalibrationConfig = CalibrationConfig()
    protocol: ProtocolConfig = ProtocolConfig()
    controllers: dict = field(default_factory=dict)  # per-controller settings by name

    def check(self):
        self.plant.check("plant")
        self.calibration.check("calibration")
        self.protocol.check("protocol")
        require(isinstance(self.controllers, dict), "controllers", "must be a table of tables")


def _type_name(tp) -> str:
    return getattr(tp, "__name__", str(tp))


def _expected(tp) -> str:
    """How an error names what ``tp`` accepts."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_expected(arm) for arm in typing.get_args(tp))
    if origin is typing.Literal:
        return "one of " + ", ".join(repr(c) for c in typing.get_args(tp))
    if origin is tuple:
        elem = typing.get_args(tp)[0]
        return "a list of " + {bool: "booleans", int: "integers", float: "numbers", str: "strings"}.get(elem, "tables")
    return {bool: "true or false", int: "an integer", float: "a number", str: "a string"}.get(tp, "a table")


def _convert(value, tp, key: str):
    """Convert a TOML value to ``tp`` (a dataclass, tuple[X, ...], int, float, bool, str, dict,
    a ``Literal`` of choices, or a union of these tried in order)."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        for arm in typing.get_args(tp):
            try:
                return _convert(value, arm, key)
            except ConfigError:
                pass
        raise ConfigError(f"{key}: expected {_expected(tp)}, got {value!r}")
    if origin is typing.Literal:
        if isinstance(value, bool) or value not in typing.get_args(tp):
            raise ConfigError(f"{key}: {value!r}; valid choices: {', '.join(map(str, typing.get_args(tp)))}")
        return value
    if is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(f"{key}: expected a table, got {type(value).__name__}")
        return from_dict(tp, value, key)
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{key}: expected a list, got {type(value).__name__}")
        (elem, _) = typing.get_args(tp)
        return tuple(_convert(v, elem, f"{key}[{i}]") for i, v in enumerate(value))
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key}: expected true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key}: expected an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ConfigError(f"{key}: expected a number, got {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key}: expected a string, got {value!r}")
        return value
    if tp is dict or origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{key}: expected a table, got {type(value).__name__}")
        return value
    raise ConfigError(f"{key}: unsupported type {_type_name(tp)}")


def from_dict(cls, data: dict, key: str = ""):
    """Build dataclass ``cls`` from ``data``; unknown keys and bad types raise ConfigError."""
    hints = typing.get_type_hints(cls)
    names = [f.name for f in fields(cls)]
    unknown = sorted(set(data) - set(names))
    if unknown:
        where = f"{key}." if key else ""
        raise ConfigError(f"unknown key '{where}{unknown[0]}'; valid keys: {', '.join(names)}")
    kwargs = {}
    for f in fields(cls):
        sub = f"{key}.{f.name}" if key else f.name
        if f.name in data:
            kwargs[f.name] = _convert(data[f.name], hints[f.name], sub)
        elif f.default is MISSING and f.default_factory is MISSING:
            raise ConfigError(f"{sub}: required key missing")
    return cls(**kwargs)


def to_dict(obj) -> dict:
    """Plain nested dict (tuples as lists) of a config dataclass."""
    def clean(v):
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [clean(x) for x in v]
        return v
    return clean(asdict(obj))
