"""Empirical-orthogonal-function predictor (Guyon & Males 2017) on POL KL modes.

The turbulence modes d frames ahead are a linear function of the last n POL vectors of
*all* modes: p̂_{t+d} = F·x_t, x_t = [p_t, p_{t−1}, …, p_{t−n+1}] (n·n_modes). F is the
Tikhonov-regularised least-squares solution on the last ``window`` frames,

    F = Y·Xᵀ·(X·Xᵀ + λ·I)⁻¹,  λ = α·tr(X·Xᵀ)/n_features,

with α chosen from ``reg_grid`` by the error on the last ``heldout_fraction`` of the
window (fitted on the rest), then refitted on the whole window of ``window_frames``; F is
refreshed every ``refresh_frames`` frames (background work: in real-time mode the loop
predicts with the last F until the new one is installed). The fit is float64; one
eigendecomposition serves every α.
"""

from dataclasses import dataclass

import torch

from suite.config import require
from .base import register
from .predictive import PredictiveController, PredictiveSettings

__all__ = ["EOF", "EOFSettings", "fit_predictor", "regression_pairs"]


def regression_pairs(p: torch.Tensor, history: int, ahead: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Features (B, S, n_modes·history) and targets (B, S, n_modes) from POL p (B, T, n_modes)."""
    feats = p.unfold(1, history, 1)  # (B, T − history + 1, M, history), oldest first
    feats = feats.reshape(*feats.shape[:2], -1)
    return feats[:, : feats.shape[1] - ahead], p[:, history - 1 + ahead:]


def _solutions(x: torch.Tensor, y: torch.Tensor, alphas: torch.Tensor) -> torch.Tensor:
    """F for every α of each loop, alphas (B, A): (B, A, n_modes, n_features)."""
    gram = x.transpose(1, 2) @ x
    e, v = torch.linalg.eigh(gram)
    e = e.clamp(min=0)
    lam = (alphas * e.mean(-1, keepdim=True)).unsqueeze(-1)  # (B, A, 1)
    yxv = (y.transpose(1, 2) @ x) @ v  # (B, M, F)
    scaled = yxv.unsqueeze(1) / (e.unsqueeze(1) + lam).unsqueeze(2)  # (B, A, M, F)
    return scaled @ v.transpose(1, 2).unsqueeze(1)


def fit_predictor(p: torch.Tensor, history: int, ahead: int, alphas, heldout: float = 0.2):
    """Predictor F (B, n_modes, n_modes·history) and the chosen α (B,) from POL p (B, T, M)."""
    p = p.double()
    x, y = regression_pairs(p, history, ahead)
    alphas = torch.as_tensor(alphas, dtype=p.dtype, device=p.device).expand(p.shape[0], -1)
    n_val = max(1, int(round(heldout * x.shape[1])))
    fits = _solutions(x[:, :-n_val], y[:, :-n_val], alphas)
    pred = torch.einsum("bamf,bsf->basm", fits, x[:, -n_val:])
    err = ((pred - y[:, -n_val:].unsqueeze(1)) ** 2).mean(dim=(2, 3))  # (B, A)
    chosen = alphas.gather(1, err.argmin(dim=1, keepdim=True))  # (B, 1)
    return _solutions(x, y, chosen)[:, 0], chosen[:, 0]


@dataclass(frozen=True)
class EOFSettings(PredictiveSettings):
    history_frames: int = 4  # n: past POL vectors of all modes in the features
    window_frames: int = 4000  # frames of POL telemetry fitted
    refresh_frames: int = 400  # frames between refits
    reg_grid: tuple[float, ...] = (1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 1e-1, 1.0)  # α candidates (relative)
    heldout_fraction: float = 0.2  # the window's last fraction on which α is chosen

    def check(self, key):
        super().check(key)
        for name in ("history_frames", "window_frames", "refresh_frames"):
            require(getattr(self, name) >= 1, f"{key}.{name}", f"must be ≥ 1, got {getattr(self, name)}")
        require(len(self.reg_grid) > 0 and all(a > 0 for a in self.reg_grid), f"{key}.reg_grid",
                f"must be a non-empty list of positive numbers, got {list(self.reg_grid)}")
        require(0 < self.heldout_fraction < 1, f"{key}.heldout_fraction",
                f"must be in (0, 1), got {self.heldout_fraction}")


@register
class EOF(PredictiveController):
    name = "eof"
    Settings = EOFSettings

    def telemetry_capacity(self) -> int:
        return self.settings.window_frames

    def identify(self, telemetry: torch.Tensor):
        """(F, α) on the last ``window_frames`` of POL telemetry (the one fit, first and refits)."""
        s = self.settings
        return fit_predictor(telemetry[:, -s.window_frames:], s.history_frames, self.delay,
                             s.reg_grid, s.heldout_fraction)

    def install(self, model) -> None:
        f, self.alpha = model
        self.F = f.to(self.dtype)
        if not self.identified:  # refits come every refresh_frames loop frames from the switch
            self.fit_frame = None

    def predict(self, pol: torch.Tensor) -> torch.Tensor:
        if self.fit_frame is None:
            self.fit_frame = self.frame  # the switch
        if self.frame - self.fit_frame >= self.settings.refresh_frames:  # a refit, as background work
            self.fit_frame = self.frame
            window = self.telemetry.last(self.settings.window_frames)
            self.background.submit("refit", lambda: self.identify(window), self.install)
        n = self.settings.history_frames
        x = self.telemetry.last(n).transpose(1, 2).reshape(pol.shape[0], -1)
        return torch.einsum("bmf,bf->bm", self.F, x)

    def info(self) -> dict:
        out = super().info()
        if self.switch_frame is not None:
            alpha = [float(f"{a:.1e}") for a in self.alpha.flatten()]
            out["regularisation"] = alpha[0] if len(alpha) == 1 else alpha
        return out
