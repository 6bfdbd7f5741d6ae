"""Empirical-orthogonal-function predictor (Guyon & Males 2017) on POL KL modes.

The turbulence modes d frames ahead are a linear function of the last n POL vectors of
*all* modes: p̂_{t+d} = F·x_t, x_t = [p_t, p_{t−1}, …, p_{t−n+1}] (n·n_modes). F is the
Tikhonov-regularised least-squares solution on the last ``window`` frames,

    F = Y·Xᵀ·(X·Xᵀ + λ·I)⁻¹,  λ = α·tr(X·Xᵀ)/n_features,

with α chosen from ``reg_grid`` by the error on the last ``heldout`` fraction of the
window (fitted on the rest), then refitted on the whole window; F is refreshed every
``refresh`` frames. The fit is float64; one eigendecomposition serves every α.
"""

import torch

from .base import register
from .predictive import PredictiveController

__all__ = ["EOF", "fit_predictor", "regression_pairs"]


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


@register
class EOF(PredictiveController):
    name = "eof"
    #: history n (frames of all modes), window (frames fitted), refresh (frames between
    #: refits), reg_grid (α candidates), heldout (fraction of the window for choosing α).
    defaults = {**PredictiveController.COMMON_DEFAULTS, "history": 4, "window": 4000, "refresh": 400,
                "reg_grid": [1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 1e-1, 1.0], "heldout": 0.2}

    def telemetry_capacity(self) -> int:
        return int(self.settings["window"])

    def identify(self, telemetry: torch.Tensor) -> None:
        self._fit()

    def _fit(self) -> None:
        s = self.settings
        f, alpha = fit_predictor(self.telemetry.last(int(s["window"])), int(s["history"]), self.delay,
                                 s["reg_grid"], float(s["heldout"]))
        self.F, self.alpha = f.to(self.dtype), alpha
        self.frames_since_fit = 0

    def predict(self, pol: torch.Tensor) -> torch.Tensor:
        if self.frames_since_fit == int(self.settings["refresh"]):
            self._fit()
        self.frames_since_fit += 1
        n = int(self.settings["history"])
        x = self.telemetry.last(n).transpose(1, 2).reshape(pol.shape[0], -1)
        return torch.einsum("bmf,bf->bm", self.F, x)

    def info(self) -> dict:
        out = super().info()
        if self.switch_frame is not None:
            alpha = [float(f"{a:.1e}") for a in self.alpha.flatten()]
            out["regularisation"] = alpha[0] if len(alpha) == 1 else alpha
        return out
