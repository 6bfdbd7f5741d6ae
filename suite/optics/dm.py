"""Deformable mirror: Fried geometry, Gaussian influence functions, analytic surface.

Actuator j of a row sits at x_j = (j − (n_act−1)/2)·d (subaperture corners), d the
subaperture pitch. The influence function h(r) = exp(ln(c)·(r/d)²) is separable, so
the surface for a command grid V (B, n_act, n_act) is S = Gy · V · Gxᵀ with
G[i, j] = exp(ln(c)·((x_i − x_j − δ)/d)²) at pupil coordinates x_i and a
misregistration shift δ. Commands are OPD at the actuator peak (m); the surface
*adds* to the turbulence OPD (docs/CONVENTIONS.md).
"""

import math

import numpy as np
import torch

__all__ = ["actuator_coords", "active_actuators", "influence_1d", "DeformableMirror"]


def actuator_coords(n_act: int, pitch: float) -> np.ndarray:
    """Actuator positions along one axis (m), centred on the pupil."""
    return (np.arange(n_act) - (n_act - 1) / 2) * pitch


def active_actuators(n_act: int, pitch: float, diameter: float) -> np.ndarray:
    """(n_act, n_act) bool: actuator centre within D/2 + d/2 of the pupil centre."""
    a = actuator_coords(n_act, pitch)
    x, y = np.meshgrid(a, a)
    return np.hypot(x, y) <= diameter / 2 + pitch / 2


def influence_1d(coords: np.ndarray, n_act: int, pitch: float, coupling: float,
                 shift: float = 0.0) -> np.ndarray:
    """(n_px, n_act) separable Gaussian factor, float64; ``shift`` (m) moves the DM by +shift."""
    a = actuator_coords(n_act, pitch) + shift
    return np.exp(math.log(coupling) * ((coords[:, None] - a[None, :]) / pitch) ** 2)


class DeformableMirror:
    """DM surface (B, n, n) m from commands (B, n_active) m, on the loop's device and dtype."""

    def __init__(self, coords: np.ndarray, n_act: int, pitch: float, coupling: float,
                 active: np.ndarray, shift_xy=(0.0, 0.0), device="cpu", dtype=torch.float32):
        t = lambda a: torch.as_tensor(a, device=device, dtype=dtype)
        self.gx = t(influence_1d(coords, n_act, pitch, coupling, shift_xy[0]))
        self.gy = t(influence_1d(coords, n_act, pitch, coupling, shift_xy[1]))
        self.n_act = n_act
        self.index = torch.as_tensor(np.flatnonzero(active.ravel()), device=device)

    def command_grid(self, command: torch.Tensor) -> torch.Tensor:
        """Scatter (B, n_active) into (B, n_act, n_act) with zeros on inactive actuators."""
        grid = command.new_zeros(command.shape[0], self.n_act * self.n_act)
        grid[:, self.index] = command
        return grid.view(-1, self.n_act, self.n_act)

    def surface(self, command: torch.Tensor) -> torch.Tensor:
        """OPD (B, n, n) in m of command (B, n_active) in m."""
        return self.gy @ self.command_grid(command) @ self.gx.T
