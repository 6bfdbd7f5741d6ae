"""``check_controller``: does a controller class honour the contract? (like gymnasium's check_env)

Each ``check_*`` raises :class:`ContractError` with a fix-it message.
"""

import dataclasses
import json

import torch

from controllers.base import Controller, Observation, Settings, Transition
from .plant import Plant
from .settings import controller_settings

__all__ = ["ContractError", "check_controller"]


BUDGET_FRAMES = 60  # learning budget given to a controller with a ``budget_setting``


class ContractError(TypeError):
    """A controller breaks the contract of controllers/base.py."""


def check_class(cls):
    if not (isinstance(cls, type) and issubclass(cls, Controller)):
        raise ContractError(f"{cls!r} must subclass controllers.base.Controller")
    if not cls.name:
        raise ContractError(f"{cls.__name__}: set a class attribute name = '...'")
    if cls.zero_delay and not cls.privileged:
        raise ContractError(f"{cls.__name__}: zero_delay is only allowed with privileged = True")
    if not (isinstance(cls.Settings, type) and issubclass(cls.Settings, Settings) and dataclasses.is_dataclass(cls.Settings)
            and cls.Settings.__dataclass_params__.frozen):
        raise ContractError(f"{cls.__name__}: Settings must be a frozen dataclass subclassing controllers.base.Settings")
    names = {f.name for f in dataclasses.fields(cls.Settings)}
    for role, key in ([("tunable", cls.tunable)] if cls.tunable else []) + [("borrowed", k) for k in cls.borrowed] + \
            ([("budget_setting", cls.budget_setting)] if cls.budget_setting else []):
        if key not in names:
            raise ContractError(f"{cls.__name__}: {role} {key!r} must be a field of its Settings")


def check_act(cls, scenario, calibration, settings, batch=2, frames=3, device="cpu"):
    plant = Plant(scenario.plant, batch=batch, seed=0, device=device)
    ctrl = cls()
    ctrl.reset(calibration, torch.Generator(device=device).manual_seed(0), settings, batch=batch, device=device)
    prev = None
    for t in range(frames):
        w = plant.measure()
        if prev is not None:
            ctrl.observe(Transition(t - 1, prev[0], prev[1], w))
        v = ctrl.act(Observation(t, w, plant.oracle if cls.privileged else None))
        if not isinstance(v, torch.Tensor):
            raise ContractError(f"{cls.name}.act must return a torch.Tensor, got {type(v).__name__}")
        if tuple(v.shape) != (batch, calibration.n_actuators):
            raise ContractError(f"{cls.name}.act returned shape {tuple(v.shape)}; expected "
                                f"(batch, n_actuators) = {(batch, calibration.n_actuators)}")
        if v.dtype != w.dtype or v.device != w.device:
            raise ContractError(f"{cls.name}.act returned {v.dtype} on {v.device}; use the slopes' "
                                f"dtype and device ({w.dtype}, {w.device})")
        if not torch.isfinite(v).all():
            raise ContractError(f"{cls.name}.act returned non-finite commands")
        (plant.apply_now if cls.zero_delay else plant.apply)(v)
        prev = (w, v)
        plant.step()
    stats = ctrl.end_episode(0)
    if not isinstance(stats, dict):
        raise ContractError(f"{cls.name}.end_episode must return a dict of floats")
    try:
        json.dumps({**stats, **ctrl.info()})
    except TypeError as e:
        raise ContractError(f"{cls.name}: end_episode() and info() must be JSON-serialisable ({e})") from None


def check_controller(cls, scenario=None, calibration=None, device="cpu"):
    """Run every check on ``cls`` (a ci-profile plant by default), its plant and controller on
    ``device`` (the commands must come back on the slopes' device)."""
    from scenarios import load_scenario
    from .calibration import calibrate
    check_class(cls)
    scenario = scenario or load_scenario("mag0", "ci")
    calibration = calibration or calibrate(scenario)
    values = {key: 0.3 for key in ([cls.tunable] if cls.tunable else []) + list(cls.borrowed)}
    frames = 3
    if cls.budget_setting:  # learn briefly, then run past the end of the budget
        values[cls.budget_setting] = BUDGET_FRAMES
        frames += BUDGET_FRAMES
    settings = controller_settings(cls, {}, values)
    check_act(cls, scenario, calibration, settings, frames=frames, device=device)
