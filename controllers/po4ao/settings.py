"""PO4AO's settings: the one source of every default. Where the authors' public code
(jnousi/PO4AO, ``po4ao/po4ao_config.py``) states a value it is theirs; ``docs/CONTROLLERS.md``
tables each setting's source."""

from dataclasses import dataclass
from typing import Literal

from suite.config import require
from ..base import Settings

__all__ = ["PO4AOSettings"]


@dataclass(frozen=True)
class PO4AOSettings(Settings):
    history: int = 4  # n: frames of residual voltages and of increments in the state
    # the dynamics model: the ensemble of PETS's model module, predicting r_{t+1}
    #: ``linear`` PETS's least-squares 3 × 3 kernel, refitted on every logged frame after each
    #: episode (``controllers/pets/train.fit_linear``; measured here); ``network`` their CNNs
    #: of ``hidden`` maps predicting r_{t+1}, trained by MSE
    model: Literal["network", "linear"] = "linear"
    members: int = 5  # their n_models
    hidden: int = 32  # feature maps per hidden layer of the model and of the policy
    model_lr: float = 1e-3  # Adam (their default)
    clip_norm: float = 0.5  # the model's gradient-norm clip (theirs)
    # the policy: a CNN of the history to a_t, clipped and projected on the control space
    horizon: int = 4  # H: frames the policy loss is rolled through the ensemble (theirs)
    action_penalty: float = 0.15  # λ of the loss mean(r̂²) + λ·mean(a²), both in voltage (theirs)
    action_clip_m: float = 1e-6  # the largest |a_t| of one actuator in one frame (m)
    policy_lr: float = 1e-3  # Adam (their default)
    leak: float = 0.99  # v_t = leak·v_{t−1} + a_t (theirs)
    # learning: warm-up episodes of the integrator plus noise, then episodes on the policy
    warmup_episodes: int = 2  # of protocol.episodes
    explore_std_m: float = 50e-9  # warm-up noise per actuator (m), down to 0 over the warm-up (theirs: linear)
    integrator_gain: float = 0.0  # the integrator's gain while warming up; 0: its tuned gain
    batch_size: int = 32  # windows per member and step (theirs)
    warmup_fraction: float = 0.2  # share of each batch drawn from the warm-up frames (theirs)
    model_steps_warmup: int = 300  # gradient steps after the warm-up (theirs)
    policy_steps_warmup: int = 3000  # 10× theirs, measured here (their count leaves the policy undertrained)
    model_steps: int = 20  # gradient steps after each later episode (theirs)
    policy_steps: int = 200  # 10× theirs, measured here

    def check(self, key):
        for name in ("history", "members", "hidden", "horizon", "batch_size", "warmup_episodes"):
            require(getattr(self, name) >= 1, f"{key}.{name}", f"must be ≥ 1, got {getattr(self, name)}")
        for name in ("model_lr", "policy_lr", "clip_norm", "action_clip_m"):
            require(getattr(self, name) > 0, f"{key}.{name}", f"must be > 0, got {getattr(self, name)}")
        for name in ("action_penalty", "explore_std_m", "integrator_gain", "model_steps", "policy_steps",
                     "model_steps_warmup", "policy_steps_warmup"):
            require(getattr(self, name) >= 0, f"{key}.{name}", f"must be ≥ 0, got {getattr(self, name)}")
        require(0 < self.leak <= 1, f"{key}.leak", f"must be in (0, 1], got {self.leak}")
        require(0 <= self.warmup_fraction <= 1, f"{key}.warmup_fraction", f"must be in [0, 1], got {self.warmup_fraction}")
