"""Grid search of a controller's ``tunable`` setting on H-band Strehl, cached per scenario,
and the settings of a run with every tuned placeholder filled (:func:`resolve_settings`)."""

import hashlib
import json
import math
import os
import sys
import tempfile

from controllers.base import get_controller
from .calibration import cache_dir
from .config import to_dict
from .errors import AobenchError
from .runner import run
from .threads import fixed_threads
from .settings import controller_settings, defaults, resolve
from .version import code_version

__all__ = ["choose", "resolve_settings", "tune", "tuned_value", "tuning_key"]

TUNING_VERSION = 3
TUNING_THREADS = 1  # torch threads of a tuning run: one tuning, one answer, whoever computes it
#: values whose Strehl is within this of the best count as tied; the lowest tied value wins,
#: the one farther from the stability edge of a flat optimum
TIE_STREHL = 0.002


def resolve_settings(scenario, controller: str, overrides: dict | None = None, device: str = "cpu"):
    """The controller's ``Settings`` for a run of ``scenario``: defaults < the scenario's
    ``[controllers.<name>]`` < ``overrides``, each 0 placeholder filled (tuned values from
    :func:`tuned_value`, computed once per scenario and cached; the learning budget)."""
    cls = get_controller(controller)
    learn = scenario.protocol.episodes * scenario.protocol.episode_frames if cls.learns else 0
    settings = controller_settings(cls, scenario.controllers.get(cls.name, {}), overrides or {})
    return resolve(cls, settings, learn, lambda other: tuned_value(scenario, other, device=device)["best"])


def tuning_key(scenario, controller: str) -> str:
    """Hash of the scenario, the controller, its defaults and its grid, and the code that
    runs it (``code_version``: a tuning made on an older plant is not reused)."""
    cls = get_controller(controller)
    payload = {"v": TUNING_VERSION, "scenario": to_dict(scenario), "controller": controller,
               "defaults": defaults(cls), "grid": cls.tune_grid, "code": code_version(controller)}
    return hashlib.sha256(json.dumps(payload, sort_keys=True, default=str).encode()).hexdigest()[:16]


def tune(scenario, controller: str, device: str = "cpu", progress: bool = True) -> dict:
    """Run every value of the controller's ``tune_grid`` (default ``protocol.tune_gains``)
    as one batch on the same turbulence.

    Returns {"setting", "grid", "strehl_h", "stable", "best"}; unstable values are
    skipped (misregistration narrows the stable range); among values within
    ``TIE_STREHL`` of the best Strehl the lowest is taken. Raises if none is stable.
    """
    cls = get_controller(controller)
    if not cls.tunable:
        raise AobenchError(f"controller {controller!r} has no tunable setting")
    grid = list(cls.tune_grid or scenario.protocol.tune_gains)
    settings = resolve_settings(scenario, controller, {cls.tunable: grid}, device)
    with fixed_threads(TUNING_THREADS):
        result = run(scenario, controller, frames=scenario.protocol.tune_frames, settings=settings, device=device,
                     batch=len(grid), shared_turbulence=True, progress=progress)
    s = result.summary
    strehl = s["strehl_h"] if len(grid) > 1 else [s["strehl_h"]]
    stable = s["stable"] if len(grid) > 1 else [s["stable"]]
    if not any(stable):
        raise AobenchError(f"tune {scenario.name}/{controller}: every {cls.tunable} in {grid} is unstable")
    best = choose(grid, strehl, stable)
    return {"setting": cls.tunable, "grid": grid, "strehl_h": strehl, "stable": stable,
            "best": grid[best], "best_strehl_h": strehl[best], "frames": scenario.protocol.tune_frames}


def choose(grid, strehl, stable) -> int:
    """Index of the chosen value: stable, and the lowest within ``TIE_STREHL`` of the best Strehl."""
    ok = [i for i in range(len(grid)) if stable[i]]
    top = max(strehl[i] for i in ok)
    return min((i for i in ok if strehl[i] >= top - TIE_STREHL), key=lambda i: grid[i])


def _read_cache(path, scenario, controller: str) -> dict | None:
    """A cached :func:`tune` result, or None unless it is whole and consistent: its grid the
    controller's, its best value a stable one of the grid, chosen by :func:`choose`."""
    cls = get_controller(controller)
    grid = list(cls.tune_grid or scenario.protocol.tune_gains)
    try:
        r = json.loads(path.read_text())
        ok = (r["setting"] == cls.tunable and r["grid"] == grid and len(r["strehl_h"]) == len(r["stable"]) == len(grid)
              and all(isinstance(x, (int, float)) and math.isfinite(x) for x in r["strehl_h"])
              and r["best"] == grid[choose(grid, r["strehl_h"], r["stable"])])
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return r if ok else None


def tuned_value(scenario, controller: str, device: str = "cpu", progress: bool = True) -> dict:
    """The cached :func:`tune` result for (scenario, profile, controller), computed once."""
    path = cache_dir() / "tuning" / f"{scenario.name}-{scenario.profile}-{controller}-{tuning_key(scenario, controller)}.json"
    if path.exists():
        if (cached := _read_cache(path, scenario, controller)) is not None:
            return cached
        print(f"aobench: warning: the tuning cache {path} is damaged; tuning again", file=sys.stderr)
    result = tune(scenario, controller, device=device, progress=progress)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".json")
    with os.fdopen(fd, "w") as f:
        json.dump(result, f, indent=1)
    os.replace(tmp, path)
    return result
