"""Calibration of a scenario's plant (float64, CPU) with an on-disk cache.

Calibration is made on the nominal plant: no misregistration, no noise, no turbulence,
so a misregistered scenario keeps the calibration made without MR (SPEC §2).
"""

from dataclasses import dataclass
import hashlib
import json
import os
from pathlib import Path
import sys
import tempfile
import time

import numpy as np
import torch

from ..config import Scenario, to_dict
from ..errors import ConfigError
from ..threads import fixed_threads
from ..optics.shack_hartmann import ShackHartmann
from .interaction import interaction_matrix
from .kl import covariance_kernel, influence_functions, kl_basis
from .reconstructor import choose_modes, projector, reconstructor

__all__ = ["Calibration", "calibrate", "cache_dir", "calibration_key"]

CALIBRATION_VERSION = 3  # 3: computed with CALIBRATION_THREADS
CALIBRATION_THREADS = 1  # one optics, one calibration, whoever computes it (suite/threads.py)


def cache_dir() -> Path:
    """``$AOBENCH_CACHE`` or ``~/.cache/aobench``."""
    return Path(os.environ.get("AOBENCH_CACHE", Path.home() / ".cache" / "aobench"))


@dataclass(frozen=True)
class Calibration:
    """Everything a controller may know of the system (float64 numpy).

    interaction_matrix D (n_slopes, n_act) px/m; kl_basis B (n_act, n_modes);
    reconstructor C (n_act, n_slopes) m/px; projector P (n_act, n_act);
    actuator_index (n_act,) flat index of each active actuator on the n_side² grid.
    """

    interaction_matrix: np.ndarray
    kl_basis: np.ndarray
    kl_variance: np.ndarray
    reconstructor: np.ndarray
    projector: np.ndarray
    actuator_index: np.ndarray
    n_side: int
    condition_number: float
    delay_frames: int
    frame_rate_hz: float
    key: str
    seconds: float = 0.0

    @property
    def n_actuators(self) -> int:
        return self.interaction_matrix.shape[1]

    @property
    def n_slopes(self) -> int:
        return self.interaction_matrix.shape[0]

    @property
    def n_modes(self) -> int:
        return self.kl_basis.shape[1]

    def tensor(self, name: str, device="cpu", dtype=torch.float32) -> torch.Tensor:
        """One of the matrices as a torch tensor on ``device``."""
        return torch.as_tensor(getattr(self, name), device=device, dtype=dtype)

    def summary(self) -> dict:
        return {"n_actuators": self.n_actuators, "n_valid_subapertures": self.n_slopes // 2,
                "n_slopes": self.n_slopes, "n_modes": self.n_modes,
                "condition_number": round(self.condition_number, 3), "key": self.key,
                "seconds": round(self.seconds, 3)}


def calibration_key(scenario: Scenario) -> str:
    p = scenario.plant
    payload = {"v": CALIBRATION_VERSION, "telescope": to_dict(p.telescope), "dm": to_dict(p.dm),
               "wfs": [p.wfs.wavelength_m, p.wfs.pixels], "calibration": to_dict(scenario.calibration),
               "layers": [[l.fraction, l.L0_m] for l in p.atmosphere.layers]}
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()[:16]


_ARRAYS = ("interaction_matrix", "kl_basis", "kl_variance", "reconstructor", "projector", "actuator_index")


def _compute(scenario: Scenario, key: str) -> Calibration:
    from ..plant import build_dm, build_pupil  # plant imports nothing from here

    t0 = time.perf_counter()
    cfg, cal = scenario.plant, scenario.calibration
    pupil = build_pupil(cfg)
    dm = build_dm(cfg, pupil, dtype=torch.float64)
    wfs = ShackHartmann(pupil, cfg.wfs.wavelength_m, cfg.wfs.pixels, dtype=torch.float64)
    d = interaction_matrix(dm, wfs, pupil.n, cal.push_m)
    index = dm.index.numpy()
    funcs = influence_functions(dm.gx.numpy(), dm.gy.numpy(), index)
    kernel = covariance_kernel(pupil.n, pupil.pixel_m, [(l.fraction, l.L0_m) for l in cfg.atmosphere.layers])
    b_all, var = kl_basis(funcs, pupil.mask, kernel)
    del funcs
    if cal.n_modes > b_all.shape[1]:
        raise ConfigError(f"calibration.n_modes = {cal.n_modes}: this plant's KL basis has {b_all.shape[1]} modes "
                          f"({len(index)} actuators less piston); give at most {b_all.shape[1]}, or 0 to choose by "
                          "calibration.max_condition")
    k = cal.n_modes if cal.n_modes > 0 else choose_modes(d, b_all, cal.max_condition)
    b = b_all[:, :k]
    c, cond = reconstructor(d, b)
    return Calibration(d, b, var[:k], c, projector(b), index, cfg.n_actuators_side, cond,
                       cfg.delay_frames, cfg.frame_rate_hz, key, time.perf_counter() - t0)


def _read_cache(path: Path, key: str) -> Calibration | None:
    """The cached calibration, or None if the file is unreadable or its arrays disagree."""
    try:
        with np.load(path) as z:
            meta = json.loads(str(z["meta"]))
            calib = Calibration(**{a: z[a] for a in _ARRAYS}, **meta, key=key)
    except Exception:  # noqa: BLE001  (any damage: truncated zip, missing array, bad JSON)
        return None
    n_act, n_slopes, n_modes = calib.n_actuators, calib.n_slopes, calib.kl_basis.shape[1]
    shapes = {"interaction_matrix": (n_slopes, n_act), "kl_basis": (n_act, n_modes), "kl_variance": (n_modes,),
              "reconstructor": (n_act, n_slopes), "projector": (n_act, n_act)}
    ok = all(getattr(calib, a).shape == shape and np.isfinite(getattr(calib, a)).all() for a, shape in shapes.items())
    return calib if ok else None


def calibrate(scenario: Scenario, use_cache: bool = True) -> Calibration:
    """Calibrate ``scenario``'s nominal plant, reading/writing the disk cache."""
    key = calibration_key(scenario)
    path = cache_dir() / "calibration" / f"{key}.npz"
    if use_cache and path.exists():
        if (calib := _read_cache(path, key)) is not None:
            return calib
        print(f"aobench: warning: the calibration cache {path} is damaged; recomputing it", file=sys.stderr)
    with fixed_threads(CALIBRATION_THREADS):
        calib = _compute(scenario, key)
    if use_cache:
        path.parent.mkdir(parents=True, exist_ok=True)
        meta = {"n_side": calib.n_side, "condition_number": calib.condition_number,
                "delay_frames": calib.delay_frames, "frame_rate_hz": calib.frame_rate_hz,
                "seconds": calib.seconds}
        fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".npz")
        os.close(fd)
        np.savez(tmp, meta=json.dumps(meta), **{a: getattr(calib, a) for a in _ARRAYS})
        os.replace(tmp, path)  # atomic: a reader sees the old file or the whole new one
    return calib
