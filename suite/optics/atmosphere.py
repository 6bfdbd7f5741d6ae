"""Frozen-flow von Kármán layers on infinite phase screens.

Each layer keeps a square window of ``N = n + 3`` screen pixels (``n`` pupil pixels
plus the taps of cubic sub-pixel sampling) per batch element. When the pupil's
fractional position in the window leaves [0, 1) the window is extended by one
column (or row) on that side with the autoregressive method of Assémat et al.
(2006, Opt. Express 14, 988): new = A·stencil + B·noise, A and B from the exact
von Kármán covariance. The screen is therefore unbounded in every direction and
never wraps. Screens are generated in OPD (m); arrays are (batch, N, N) float32.
"""

from dataclasses import dataclass
from functools import lru_cache
import math

import numpy as np
import torch

from .vonkarman import phase_covariance

__all__ = ["ar_operator", "cubic_weights", "LayerSpec", "InfiniteLayer", "Atmosphere"]

# Wavelength at which r0 is quoted (m); OPD does not depend on it otherwise.
R0_WAVELENGTH = 550e-9


def _stencil_columns(n_avail: int, width: int) -> list[int]:
    """Columns (distance-1 from the new column) used to condition a new column.

    The two nearest columns in full, then columns 3, 7, 15, … (sparse rows)
    to carry the large-scale correlation.
    """
    cols = [c for c in (0, 1) if c < n_avail]
    k = 2
    while (c := 2 ** k - 1) < min(n_avail, width):
        cols.append(c)
        k += 1
    return cols


def _stencil_points(n_avail: int, width: int, row_step: int) -> np.ndarray:
    """(n_z, 2) integer (row, col) coordinates of the stencil inside the window."""
    if n_avail == 0:
        return np.zeros((0, 2), dtype=np.int64)
    rows_full = np.arange(width)
    rows_sparse = np.unique(np.r_[np.arange(0, width, row_step), width - 1])
    pts = []
    for c in _stencil_columns(n_avail, width):
        rows = rows_full if c < 2 else rows_sparse
        pts.append(np.stack([rows, np.full_like(rows, c)], axis=1))
    return np.concatenate(pts, axis=0)


@lru_cache(maxsize=32)
def ar_operator(width: int, n_avail: int, pixel_m: float, L0: float, row_step: int = 4):
    """AR extension operator for adding one column left of a ``width``-row window.

    Parameters
    ----------
    width : rows of the window (pixels).
    n_avail : columns already present (the stencil uses only those).
    pixel_m : pixel size (m). L0 : outer scale (m).

    Returns
    -------
    (stencil (n_z, 2) int array of (row, col), A (width, n_z), B (width, width)),
    float64, for phase at r0 = 1 m (scale B by r0^{-5/6} and the OPD factor).
    The new column sits at column index −1.
    """
    z = _stencil_points(n_avail, width, row_step).astype(np.float64)
    x = np.stack([np.arange(width), np.full(width, -1)], axis=1).astype(np.float64)

    def cov(a, b):
        d = np.hypot(a[:, None, 0] - b[None, :, 0], a[:, None, 1] - b[None, :, 1]) * pixel_m
        return phase_covariance(d, 1.0, L0)

    cxx = cov(x, x)
    if len(z):
        czz, cxz = cov(z, z), cov(x, z)
        a = np.linalg.solve(czz, cxz.T).T  # A = Cxz Czz⁻¹
        bbt = cxx - a @ cxz.T  # B Bᵀ = Cxx − A Czx
    else:
        a, bbt = np.zeros((width, 0)), cxx
    w, v = np.linalg.eigh(0.5 * (bbt + bbt.T))
    b = v * np.sqrt(np.clip(w, 0.0, None))
    return z.astype(np.int64), a, b


def cubic_weights(t: float) -> tuple[float, float, float, float]:
    """Keys (1981) cubic-convolution weights (a = −1/2) of taps −1, 0, 1, 2 at offset t ∈ [0, 1)."""
    a = -0.5
    return (a * (t ** 3 - 2 * t ** 2 + t),
            (a + 2) * t ** 3 - (a + 3) * t ** 2 + 1,
            -(a + 2) * t ** 3 + (2 * a + 3) * t ** 2 - a * t,
            -a * (t ** 3 - t ** 2))


@dataclass(frozen=True)
class LayerSpec:
    """One layer: r0 (m at 550 nm) of this layer alone, wind (m/s, deg from +x), L0 (m)."""

    r0: float
    speed: float
    direction_deg: float
    L0: float


class InfiniteLayer:
    """One frozen-flow layer sampled on an ``n × n`` pupil grid of ``pixel_m`` pixels."""

    def __init__(self, spec: LayerSpec, n: int, pixel_m: float, batch: int,
                 generator: torch.Generator, device="cpu", dtype=torch.float32):
        self.spec, self.n, self.pixel_m, self.batch = spec, n, pixel_m, batch
        self.N = n + 3  # taps −1..+2 of cubic convolution around each pupil pixel
        self.device, self.dtype, self.gen = torch.device(device), dtype, generator
        self._opd_scale = spec.r0 ** (-5.0 / 6.0) * R0_WAVELENGTH / (2 * math.pi)
        # Per-frame pupil displacement in screen pixels: frozen flow φ(x,t)=φ0(x−vt).
        self._ops, self._edges = {}, {}
        self.window = torch.zeros(batch, self.N, 0, device=self.device, dtype=dtype)
        for _ in range(self.N):  # bootstrap the window by AR alone: one method, no FFT.
            self.window = self._extend_left(self.window)
        self.position = np.zeros(2)  # (row, col) fractional pupil origin in [0, 1)

    def _operator(self, n_avail: int):
        n_avail = min(n_avail, self.N)
        key = max(c for c in _stencil_columns(n_avail, self.N)) if n_avail else -1
        if key not in self._ops:
            z, a, b = ar_operator(self.N, n_avail, self.pixel_m, self.spec.L0)
            t = lambda m: torch.as_tensor(m, dtype=self.dtype, device=self.device)
            flat = torch.as_tensor(z[:, 0] * self.N + z[:, 1], device=self.device)
            self._ops[key] = (z, flat, t(a.T), t(b.T * self._opd_scale))
        return self._ops[key]

    def _extend_left(self, w: torch.Tensor) -> torch.Tensor:
        """Bootstrap: add one AR column at column −1 of a window with m < N columns. w: (B, N, m)."""
        m = w.shape[-1]
        noise = torch.randn(self.batch, self.N, generator=self.gen, device=self.device, dtype=self.dtype)
        if m == 0:
            new = noise @ self._operator(0)[3]
        else:
            _, flat, at, bt = self._operator(m)
            stencil = torch.nn.functional.pad(w, (0, self.N - m)).reshape(self.batch, -1)[:, flat]
            new = stencil @ at + noise @ bt
        return torch.cat([new[:, :, None], w], dim=-1)

    def _edge_index(self, axis: int, side: int) -> torch.Tensor:
        """Flat indices into the full (N, N) window of the stencil for a new line on that edge.

        The operator's stencil is (row, col) for a new column left of the window; the other
        edges are the same stencil mirrored (side +1) and transposed (axis 0).
        """
        key = (axis, side)
        if key not in self._edges:
            z = self._operator(self.N)[0]
            along, depth = z[:, 0], (z[:, 1] if side < 0 else self.N - 1 - z[:, 1])
            rows, cols = (along, depth) if axis == 1 else (depth, along)
            self._edges[key] = torch.as_tensor(rows * self.N + cols, device=self.device)
        return self._edges[key]

    def _extend(self, axis: int, side: int):
        """Add one AR line on side −1 (low index) or +1 (high index) of ``axis`` (0 rows,
        1 columns) and drop the line on the opposite edge; the window stays (B, N, N)."""
        noise = torch.randn(self.batch, self.N, generator=self.gen, device=self.device, dtype=self.dtype)
        _, _, at, bt = self._operator(self.N)
        stencil = self.window.reshape(self.batch, -1)[:, self._edge_index(axis, side)]
        new = (stencil @ at + noise @ bt).unsqueeze(axis + 1)
        w = self.window
        if axis == 1:
            parts = [new, w[:, :, :-1]] if side < 0 else [w[:, :, 1:], new]
        else:
            parts = [new, w[:, :-1]] if side < 0 else [w[:, 1:], new]
        self.window = torch.cat(parts, dim=axis + 1)

    def advance(self, dt: float):
        """Move the pupil by −v·dt through the screen, extending it as needed."""
        th = math.radians(self.spec.direction_deg)
        # round off cos(90°) ≈ 6e-17: a cross-wind of 1e-17 px would extend the window
        # on one side and back on the other every frame
        unit = np.round([math.sin(th), math.cos(th)], 12)
        step = unit * (-self.spec.speed * dt / self.pixel_m)
        self.position += step
        for axis in (0, 1):
            while self.position[axis] < 0.0:
                self._extend(axis, -1)
                self.position[axis] += 1.0
            while self.position[axis] >= 1.0:
                self._extend(axis, +1)
                self.position[axis] -= 1.0

    def opd(self) -> torch.Tensor:
        """Layer OPD on the pupil grid, (B, n, n) m, cubic convolution at the fractional position.

        Bilinear sampling would low-pass the screen by up to 13 % in D(0.1 m) at
        half-pixel offsets; Keys' cubic kernel keeps it within a few per cent.
        """
        wy, wx = cubic_weights(self.position[0]), cubic_weights(self.position[1])
        w, n = self.window, self.n
        rows = w[:, :, 0:n] * wx[0]
        for k in range(1, 4):
            rows.add_(w[:, :, k : k + n], alpha=wx[k])
        out = rows[:, 0:n] * wy[0]
        for k in range(1, 4):
            out.add_(rows[:, k : k + n], alpha=wy[k])
        return out


class Atmosphere:
    """Sum of independent frozen-flow layers; OPD in m on the (B, n, n) pupil grid."""

    def __init__(self, layers: list[LayerSpec], n: int, pixel_m: float, batch: int,
                 seed: int, device="cpu", dtype=torch.float32):
        self.layers = []
        for i, spec in enumerate(layers):
            g = torch.Generator(device=device)
            g.manual_seed((int(seed) * 1000 + i) % 2 ** 64)
            self.layers.append(InfiniteLayer(spec, n, pixel_m, batch, g, device, dtype))

    def advance(self, dt: float):
        for layer in self.layers:
            layer.advance(dt)

    def opd(self) -> torch.Tensor:
        out = self.layers[0].opd()
        for layer in self.layers[1:]:
            out = out + layer.opd()
        return out
