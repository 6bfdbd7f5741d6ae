"""Modal LQG: per KL mode an AR(2) turbulence model, a steady-state Kalman filter and an
LQ control law with the d-frame delay in the state, both from discrete Riccati equations.

Per mode (all modes and loops are vectorised; Python loops run only at identification):

- turbulence state x_t = [φ_t, φ_{t−1}], x_{t+1} = A·x_t + [ν_t, 0], measured by POL as
  z_t = φ_t + n_t; filter form x̂_{t|t} = A·x̂_{t−1|t−1} + M·(z_t − [A·x̂_{t−1|t−1}]_0),
  M = P·Hᵀ/(H·P·Hᵀ + r) with P from the filter Riccati equation (the dual system);
- control state s_t = [φ_t, φ_{t−1}, u_{t−1}, …, u_{t−d}] with u the modal command
  (the DM adds B·u to the turbulence and holds u_{t−d} during frame t); cost
  Σ (φ_t + u_{t−d})² + ρ·u_t²; u_t = −K·ŝ_t with K from the control Riccati equation.
  For ρ → 0 this is u_t = −φ̂_{t+d|t} (tested).

Both Riccati equations are solved for all modes at once (controllers/riccati.py, checked
against python-control and filterpy in the tests).

The LQG output is blended into the command with the loop gain k (controllers/predictive.py).
"""

from dataclasses import dataclass

import numpy as np
import torch

from suite.config import require
from .ar2 import AR2Model, identify_ar2, spectral_radius
from .base import register
from .predictive import PredictiveController, PredictiveSettings
from .riccati import kalman_gain, lq_gain

__all__ = ["LQG", "LQGSettings", "kalman_filter_gain", "kalman_update", "delay_control_gain", "transition_matrix"]


def transition_matrix(a: np.ndarray) -> np.ndarray:
    """AR(2) companion matrices (N, 2, 2) from coefficients (N, 2)."""
    out = np.zeros((len(a), 2, 2))
    out[:, 0] = a
    out[:, 1, 0] = 1.0
    return out


def kalman_filter_gain(model: AR2Model) -> tuple[np.ndarray, np.ndarray]:
    """Steady-state filter gains M (N, 2) and prior covariances P (N, 2, 2) in m²."""
    n = len(model.a)
    scale = model.process_var + model.noise_var  # the gain depends on q/r only
    q = np.zeros((n, 2, 2))
    q[:, 0, 0] = model.process_var / scale
    h = np.broadcast_to(np.array([[1.0, 0.0]]), (n, 1, 2))
    m, p = kalman_gain(transition_matrix(model.a), h, q, (model.noise_var / scale)[:, None, None])
    return m[..., 0], p * scale[:, None, None]


def delay_control_gain(a: np.ndarray, delay: int, weight: float) -> np.ndarray:
    """LQ gains K (N, 2 + delay) on s = [φ_t, φ_{t−1}, u_{t−1}, …, u_{t−delay}]."""
    n, k = len(a), 2 + delay
    f = np.zeros((n, k, k))
    f[:, 0, :2] = a
    f[:, 1, 0] = 1.0
    for i in range(3, k):
        f[:, i, i - 1] = 1.0  # shift the command delay line
    g = np.zeros((n, k, 1))
    g[:, 2, 0] = 1.0
    h = np.zeros((k, 1))
    h[0, 0] = h[-1, 0] = 1.0  # residual e_t = φ_t + u_{t−delay}
    q = np.broadcast_to(h @ h.T, (n, k, k))
    return lq_gain(f, g, q, np.full((n, 1, 1), weight))[:, 0]


def kalman_update(state: torch.Tensor, z: torch.Tensor, a: torch.Tensor, gain: torch.Tensor) -> torch.Tensor:
    """x̂_{t|t} (…, 2) from x̂_{t−1|t−1} (…, 2), measurement z (…), AR(2) a (…, 2), gain M (…, 2)."""
    prior = torch.stack([(a * state).sum(-1), state[..., 0]], dim=-1)
    return prior + gain * (z - prior[..., 0]).unsqueeze(-1)


@dataclass(frozen=True)
class LQGSettings(PredictiveSettings):
    ar_lags: int = 10  # autocovariance lags (frames) of the AR(2) fit
    radius: float = 0.999  # the largest AR(2) root modulus allowed (< 1: a stable model)
    control_weight: float = 1e-4  # ρ of the LQ cost, relative to the residual variance's weight 1
    warmup_frames: int = 100  # telemetry frames the Kalman filter runs over before the switch

    def check(self, key):
        super().check(key)
        require(self.ar_lags >= 2, f"{key}.ar_lags", f"must be ≥ 2, got {self.ar_lags}")
        require(0 < self.radius < 1, f"{key}.radius", f"must be in (0, 1), got {self.radius}")
        require(self.control_weight >= 0, f"{key}.control_weight", f"must be ≥ 0, got {self.control_weight}")
        require(self.warmup_frames >= 1, f"{key}.warmup_frames", f"must be ≥ 1, got {self.warmup_frames}")


@register
class LQG(PredictiveController):
    name = "lqg"
    Settings = LQGSettings

    def identify(self, telemetry: torch.Tensor):
        """The AR(2) model per mode and loop, its Kalman gain M and LQ gain K, as tensors (B, M, ·)."""
        b, t, m = telemetry.shape
        z = telemetry.double().cpu().numpy().transpose(1, 0, 2).reshape(t, b * m)
        model = identify_ar2(z, self.settings.ar_lags, self.settings.radius)
        gain, _ = kalman_filter_gain(model)
        k = delay_control_gain(model.a, self.delay, self.settings.control_weight)
        as_t = lambda x: torch.as_tensor(x, device=self.device, dtype=self.dtype).reshape(b, m, -1)
        return model, as_t(model.a), as_t(gain), as_t(k)

    def install(self, model) -> None:
        """The gains, and the filter state run over the last ``warmup_frames`` of telemetry."""
        self.model, self.a, self.M, self.K = model
        b, m = self.a.shape[:2]
        self.state = torch.zeros(b, m, 2, device=self.device, dtype=self.dtype)
        for zt in self.telemetry.last(self.settings.warmup_frames).unbind(1):
            self.state = kalman_update(self.state, zt, self.a, self.M)

    def predict(self, pol: torch.Tensor) -> torch.Tensor:
        self.state = kalman_update(self.state, pol, self.a, self.M)
        past = torch.stack([self.history.previous(i) @ self.pol.command_to_modes.T
                            for i in range(1, self.delay + 1)], dim=-1)
        return (self.K * torch.cat([self.state, past], dim=-1)).sum(-1)  # −u_t = K·ŝ_t

    def info(self) -> dict:
        out = super().info()
        if self.switch_frame is not None:
            out["ar2_max_root"] = round(float(spectral_radius(self.model.a).max()), 5)
        return out
