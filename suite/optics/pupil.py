"""Telescope pupil and subaperture geometry.

The pupil grid has ``n_subap × samples`` pixels across the telescope diameter D;
pixel centres sit at (i + ½)·dx − D/2, x along the second array axis (columns),
y along the first (rows); image plots use ``origin='lower'`` so x is horizontal.
"""

from dataclasses import dataclass

import numpy as np

__all__ = ["Pupil", "annulus", "make_pupil"]

# Subpixels per subaperture side used to decide validity independently of the sampling.
_VALIDITY_SUPERSAMPLING = 64


def annulus(coords: np.ndarray, diameter: float, obstruction: float) -> np.ndarray:
    """Boolean annular aperture on the grid ``coords`` (m, 1-D, same for x and y)."""
    x, y = np.meshgrid(coords, coords)
    r = np.hypot(x, y)
    return (r <= diameter / 2) & (r >= obstruction * diameter / 2)


@dataclass(frozen=True)
class Pupil:
    """Pupil mask and subaperture bookkeeping (float64/bool numpy, calibration side).

    mask : (n, n) bool, n = n_subap · samples.
    lit_fraction : (n_subap, n_subap) geometric illuminated fraction of each lenslet.
    valid : (n_subap, n_subap) bool, lit_fraction ≥ 0.5.
    """

    diameter: float
    obstruction: float
    n_subap: int
    samples: int
    mask: np.ndarray
    lit_fraction: np.ndarray
    valid: np.ndarray

    @property
    def n(self) -> int:
        return self.n_subap * self.samples

    @property
    def pixel_m(self) -> float:
        return self.diameter / self.n

    @property
    def subap_m(self) -> float:
        return self.diameter / self.n_subap

    @property
    def coords(self) -> np.ndarray:
        return (np.arange(self.n) + 0.5) * self.pixel_m - self.diameter / 2

    @property
    def n_valid(self) -> int:
        return int(self.valid.sum())


def make_pupil(diameter: float, obstruction: float, n_subap: int, samples: int,
               valid_threshold: float = 0.5) -> Pupil:
    """Build the pupil; a lenslet is valid when its geometric lit fraction ≥ ``valid_threshold``."""
    n = n_subap * samples
    coords = (np.arange(n) + 0.5) * diameter / n - diameter / 2
    s = _VALIDITY_SUPERSAMPLING
    fine = (np.arange(n_subap * s) + 0.5) * diameter / (n_subap * s) - diameter / 2
    lit = annulus(fine, diameter, obstruction).reshape(n_subap, s, n_subap, s).mean(axis=(1, 3))
    return Pupil(diameter, obstruction, n_subap, samples, annulus(coords, diameter, obstruction),
                 lit, lit >= valid_threshold)
