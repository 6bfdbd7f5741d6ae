"""The controller contract, the shared types and the registry.

A controller is a class with a ``name``, registered with :func:`register` (in-tree) or
through the ``aobench.controllers`` entry-point group (out of tree). The runner calls::

    reset(calibration, rng, settings) once (settings: the class's ``Settings``), then per frame
    act(observation) -> command           # absolute DM command (B, n_act), m
    observe(transition)                   # the frame's outcome, for online learning
    end_episode(episode) -> dict          # every ``protocol.episode_frames`` frames

Identification, refits and training go through ``self.background.submit(label, compute,
install)`` (:class:`Background`): ``compute()`` returns the learned parameters from the data
as they are now, ``install(result)`` puts them into the loop's state. In the ideal loop the
install follows at once; in real-time mode (``suite/realtime.py``) it comes as many frames
later as the work takes, as from a background thread, and the loop runs on meanwhile.

Controllers see slopes, their own commands and the calibration; only a class with
``privileged = True`` gets the plant's oracle in its observations.
"""

from abc import ABC, abstractmethod
from collections import defaultdict
from dataclasses import dataclass
import time
from importlib.metadata import entry_points
from typing import Any, ClassVar

import torch

from suite.calibration import Calibration
from suite.errors import UnknownNameError

__all__ = ["Background", "Observation", "Transition", "Controller", "Settings", "PerLoop", "register", "registry",
           "get_controller", "per_loop", "per_loop_values", "rounded"]

#: a setting that tuning may give one value per loop of a batch (:func:`per_loop`)
PerLoop = float | tuple[float, ...]


@dataclass(frozen=True)
class Settings:
    """Base of a controller's settings: a frozen dataclass whose fields (with units in their
    names) are the settings and whose defaults are their only source. Scenarios override
    them under ``[controllers.<name>]`` and the CLI with ``--set controller.<field>=…``;
    values are converted and type-checked like the scenario config (``suite/config.py``),
    then :meth:`check` tests their ranges with ``suite.config.require``."""

    def check(self, key: str) -> None:
        """Raise ``ConfigError`` naming ``key.<field>`` for a value out of range."""


@dataclass
class Observation:
    """slopes (B, n_slopes) px of frame ``frame``; ``oracle`` only for privileged controllers."""

    frame: int
    slopes: torch.Tensor
    oracle: Any = None


@dataclass
class Transition:
    """What a controller did at ``frame`` and what the loop measured next.

    command (B, n_act) m is the action of ``frame``; next_slopes (B, n_slopes) px are
    the slopes the controller is handed next: of frame + 1, or, in real-time mode
    (``suite/realtime.py``), of the frame it is free again, k + 1 frames later.
    """

    frame: int
    slopes: torch.Tensor
    command: torch.Tensor
    next_slopes: torch.Tensor


class Background:
    """One worker for a controller's work off the loop's critical path.

    ``submit(label, compute, install)`` runs ``compute()`` at once (on the data as they are:
    the snapshot a background thread would take; the loop's emulated time does not move)
    and times it. With no delay for ``label`` (the ideal loop) ``install(result)`` follows
    at once; with ``delays[label]`` = k > 0 frames it follows at the start of frame
    ``now + k`` (:meth:`advance`, called by the runner every frame), and until then a
    submission finds the worker busy: it is not run and ``submit`` returns False.
    ``spent_s`` is the compute time since the runner last zeroed it (not a step's time).
    """

    def __init__(self, delays: dict[str, int] | None = None):
        self.delays = dict(delays or {})
        self.now, self.spent_s, self._pending = 0, 0.0, None
        self.durations_s: dict[str, list[float]] = defaultdict(list)  # every job's compute time, per label
        self.skipped: dict[str, int] = defaultdict(int)  # submissions that found the worker busy

    def submit(self, label: str, compute, install, next_frame: bool = False) -> bool:
        """``next_frame``: asked for after this frame's step, so first used from the next
        frame (the ideal loop's time); a delay of k frames counts from there."""
        if self._pending is not None:
            self.skipped[label] += 1
            return False
        t0 = time.perf_counter()
        result = compute()
        elapsed = time.perf_counter() - t0
        self.spent_s += elapsed
        self.durations_s[label].append(elapsed)
        k = self.delays.get(label, 0)
        if k <= 0:
            install(result)
        else:
            self._pending = (self.now + k + int(next_frame), install, result)
        return True

    def advance(self, frame: int) -> None:
        """The loop is at ``frame``: install the result due by now."""
        self.now = frame
        if self._pending is not None and self._pending[0] <= frame:
            _, install, result = self._pending
            self._pending = None
            install(result)

    def summary(self) -> dict:
        """``background_ms`` (the slowest job of each label, ms), ``background_jobs`` and
        ``background_skipped`` (counts per label); empty for a controller with no such work."""
        if not self.durations_s and not self.skipped:
            return {}
        return {"background_ms": {k: round(max(v) * 1e3, 3) for k, v in sorted(self.durations_s.items())},
                "background_jobs": {k: len(v) for k, v in sorted(self.durations_s.items())},
                "background_skipped": dict(sorted(self.skipped.items()))}


class Controller(ABC):
    """Base class: implement ``act``; the rest has sensible no-op defaults.

    Class attributes: ``name`` (registry key), ``privileged`` (reads the oracle),
    ``zero_delay`` (its command is applied in the same frame; privileged only),
    ``learns`` (gets the learning episodes), ``tunable`` (a setting that 0 means "tuned"),
    ``Settings`` (its settings dataclass, a :class:`Settings` subclass). A list-valued
    ``tunable`` setting (type :data:`PerLoop`) gives one value per loop of a batch. ``tune_grid`` replaces ``protocol.tune_gains`` for the tunable;
    ``borrowed`` maps a setting to the controller whose tuned value fills it when 0;
    ``budget_setting`` names a frames setting that 0 fills with the learning budget.
    """

    name: ClassVar[str] = ""
    privileged: ClassVar[bool] = False
    zero_delay: ClassVar[bool] = False
    learns: ClassVar[bool] = False  # gets ``protocol.episodes`` episodes before evaluation
    tunable: ClassVar[str | None] = None  # setting grid-searched by ``aobench tune`` when 0
    Settings: ClassVar[type[Settings]] = Settings
    tune_grid: ClassVar[tuple[float, ...] | None] = None
    borrowed: ClassVar[dict[str, str]] = {}
    budget_setting: ClassVar[str | None] = None

    def reset(self, calibration: Calibration, rng: torch.Generator, settings: Settings,
              device="cpu", dtype=torch.float32, batch: int = 1) -> None:
        self.calibration, self.rng, self.settings = calibration, rng, settings
        self.device, self.dtype, self.batch = torch.device(device), dtype, batch
        self.background = Background()  # the ideal loop's; the runner sets its own after reset

    @abstractmethod
    def act(self, obs: Observation) -> torch.Tensor:
        """Absolute DM command (B, n_act) in m for this frame."""

    def observe(self, transition: Transition) -> None:
        pass

    def end_episode(self, episode: int) -> dict[str, float]:
        return {}

    def info(self) -> dict:
        """Extra fields for the run's JSON (e.g. the gain used)."""
        return {}


def per_loop(value, device, dtype) -> torch.Tensor:
    """A scalar setting, or one value per loop of a batch as a (B, 1) column (e.g. tuning gains)."""
    v = torch.as_tensor(value, device=device, dtype=dtype)
    return v.reshape(-1, 1) if v.ndim else v


def per_loop_values(value) -> tuple:
    """A :data:`PerLoop` setting as a tuple of its values (for range checks)."""
    return tuple(value) if isinstance(value, (list, tuple)) else (value,)


def rounded(t: torch.Tensor, digits: int = 4):
    """A :func:`per_loop` tensor for the run's JSON: a number, or a list of one per loop."""
    return round(float(t), digits) if t.numel() == 1 else [round(float(x), digits) for x in t.flatten()]


_REGISTRY: dict[str, type[Controller]] = {}
_SOURCES: dict[str, str] = {}


def register(cls: type[Controller]) -> type[Controller]:
    """Class decorator adding ``cls`` to the registry under ``cls.name``."""
    if not cls.name:
        raise TypeError(f"{cls.__name__} needs a non-empty class attribute 'name'")
    if cls.name in _REGISTRY and _REGISTRY[cls.name] is not cls:
        raise TypeError(f"controller name {cls.name!r} is already registered by {_REGISTRY[cls.name].__module__}")
    _REGISTRY[cls.name] = cls
    _SOURCES[cls.name] = cls.__module__
    return cls


def registry() -> dict[str, type[Controller]]:
    """All controllers: the in-tree ones and those of installed plugins."""
    import controllers  # noqa: F401  (imports the in-tree modules)

    for ep in entry_points(group="aobench.controllers"):
        if ep.name not in _REGISTRY:
            register(ep.load())
            _SOURCES[ep.name] = f"plugin {ep.value}"
    return dict(_REGISTRY)


def get_controller(name: str) -> type[Controller]:
    reg = registry()
    if name not in reg:
        raise UnknownNameError("controller", name, reg)
    return reg[name]

