"""Diffractive Shack-Hartmann: lenslet optics (light → detector) and centroid estimator.

Optics: each valid lenslet's field A·exp(2πi·OPD/λ) on ``s × s`` pupil pixels is
Fourier transformed at the frequencies of a 2s-point transform (the field zero-padded to
2s), which makes detector pixels λ/(2d): Nyquist, diffraction FWHM ≈ 2 px. Only the
central ``n_pix × n_pix`` pixels are computed (light outside is lost, as on a real
detector with field stops), shifted by half a pixel so that the flat-wavefront spot sits
on the corner of the four central pixels: a separable matrix DFT, image = |E·F·Eᵀ|² with
E (n_pix, s), E[u, p] = exp(−2πi·(u − ⌊n_pix/2⌋ + 1/2)·p / (2s)). That is the cropped
2s × 2s FFT of the zero-padded field (``tests/test_optics.py`` checks it against
``torch.fft.fft2``) at a quarter of the cost: two small matrix products.

Estimator: thresholded centre of gravity; slopes in detector pixels, x then y,
shape (B, 2·n_valid), relative to the flat-wavefront reference.
"""

import math

import numpy as np
import torch

from .detector import DetectorNoise

__all__ = ["LensletArray", "ShackHartmann", "centroid"]


class LensletArray:
    """Lenslet optics of the valid subapertures; images (B, n_valid, n_pix, n_pix) photons."""

    def __init__(self, pupil, wavelength: float, n_pix: int, device="cpu", dtype=torch.float32):
        s, ns = pupil.samples, pupil.n_subap
        if n_pix > 2 * s:
            raise ValueError(f"n_pix={n_pix} exceeds the 2·samples={2 * s} pixels of a Nyquist lenslet image")
        self.s, self.ns, self.n_pix, self.wavelength = s, ns, n_pix, wavelength
        self.valid_index = torch.as_tensor(np.flatnonzero(pupil.valid.ravel()), device=device)
        amp = pupil.mask.reshape(ns, s, ns, s).transpose(0, 2, 1, 3).reshape(ns * ns, s, s)
        amp = amp[pupil.valid.ravel()].astype(np.float64)
        u = np.arange(n_pix) - n_pix // 2 + 0.5  # pixel centres, λ/(2d) from the spot corner
        dft = np.exp(-2j * math.pi * u[:, None] * np.arange(s)[None, :] / (2 * s))  # E, (n_pix, s)
        cdtype = torch.complex64 if dtype == torch.float32 else torch.complex128
        self._dft_t = torch.as_tensor(dft.T.copy(), device=device, dtype=cdtype)  # Eᵀ, (s, n_pix)
        self.amplitude = torch.as_tensor(amp, device=device, dtype=dtype)
        #: lit fraction of each valid lenslet on the sampled pupil, (n_valid,)
        self.lit_fraction = torch.as_tensor(amp.mean(axis=(1, 2)), device=device, dtype=dtype)
        self._norm = 1.0 / (4 * s * s * s * s)  # Σ|F|² = (2s)²·Σ|f|²; per full-lenslet photon

    def subaperture_opd(self, opd: torch.Tensor) -> torch.Tensor:
        """(B, n, n) → (B, n_valid, s, s)."""
        b, s, ns = opd.shape[0], self.s, self.ns
        blocks = opd.reshape(b, ns, s, ns, s).permute(0, 1, 3, 2, 4).reshape(b, ns * ns, s, s)
        return blocks[:, self.valid_index]

    def images(self, opd: torch.Tensor, photons: float) -> torch.Tensor:
        """Noise-free mean photon images (B, n_valid, n_pix, n_pix) for ``photons`` per full lenslet."""
        k = 2 * math.pi / self.wavelength
        phase = k * self.subaperture_opd(opd)
        field = torch.complex(self.amplitude * torch.cos(phase), self.amplitude * torch.sin(phase))
        rows = (field @ self._dft_t).transpose(-1, -2).contiguous()  # (F·Eᵀ)ᵀ, (B, n_valid, v, p)
        spec = rows @ self._dft_t  # (E·F·Eᵀ)ᵀ, (B, n_valid, v, u); contiguous: one matrix product
        img = (spec.real.square() + spec.imag.square()) * (photons * self._norm)
        return img.transpose(-1, -2).contiguous()


#: a plain CoG's flux floor, in standard deviations of a lenslet's summed read noise (σ·P)
FLUX_FLOOR_SIGMA = 3.0


def centroid(images: torch.Tensor, threshold: float = 0.0, flux_floor: float = 0.0) -> tuple[torch.Tensor, torch.Tensor]:
    """Thresholded centre of gravity, (B, n_valid, P, P) → slopes (B, 2·n_valid) pixels (x,
    then y) and the number of lenslets (B,) that gave no slope.

    Pixels are reduced by ``threshold`` (photo-electrons) and clipped at zero, so noise
    below it does not pull the centroid to the centre. A lenslet whose (thresholded) total
    is ≤ ``flux_floor`` (e−; ≥ 0) gives a zero slope that frame, as real centroiders do:
    without a threshold, read noise makes pixels negative and a near-zero total would
    divide noise by noise.
    """
    p = images.shape[-1]
    img = torch.clamp(images - threshold, min=0.0) if threshold > 0 else images
    c = torch.arange(p, device=images.device, dtype=images.dtype) - (p - 1) / 2
    total = img.sum(dim=(-2, -1))
    lit = total > flux_floor
    safe = torch.where(lit, total, torch.ones_like(total))
    cx = torch.where(lit, (img.sum(dim=-2) * c).sum(-1) / safe, 0.0)
    cy = torch.where(lit, (img.sum(dim=-1) * c).sum(-1) / safe, 0.0)
    return torch.cat([cx, cy], dim=-1), (~lit).sum(-1)


class ShackHartmann:
    """Lenslets + detector + estimator: ``measure(opd)`` → slopes (B, 2·n_valid) pixels.

    photons : per frame per fully lit lenslet. threshold : CoG threshold (e−), applied to
    noisy frames only; noise-free measurements (calibration, oracle) use a plain CoG.
    """

    def __init__(self, pupil, wavelength: float, n_pix: int, photons: float = 1e6,
                 read_noise: float = 0.0, threshold: float = 0.0, photon_noise: bool = True,
                 generator: torch.Generator | None = None, device="cpu", dtype=torch.float32):
        self.lenslets = LensletArray(pupil, wavelength, n_pix, device, dtype)
        self.photons, self.read_noise, self.threshold = photons, read_noise, threshold
        self.photon_noise = photon_noise
        generator = generator if generator is not None else torch.Generator(device=device)
        self.detector = DetectorNoise(read_noise, generator, photon_noise)
        self.n_valid = int(pupil.n_valid)
        flat = torch.zeros(1, pupil.n, pupil.n, device=device, dtype=dtype)
        self.reference = torch.zeros(2 * self.n_valid, device=device, dtype=dtype)
        self.reference = self.measure(flat, noise=False)[0]

    @property
    def n_slopes(self) -> int:
        return 2 * self.n_valid

    def measure(self, opd: torch.Tensor, noise: bool = True) -> torch.Tensor:
        """Slopes (B, 2·n_valid) in pixels of the residual OPD (B, n, n) in m; ``dropped``
        (B,) counts the lenslets below the flux floor (no slope) in this measurement."""
        img = self.lenslets.images(opd, self.photons)
        if noise and (self.photon_noise or self.read_noise > 0):
            img = self.detector(img)
            # a plain CoG (no threshold) of read-noisy pixels needs a flux floor; a threshold clips them at 0
            floor = FLUX_FLOOR_SIGMA * self.read_noise * img.shape[-1] if self.threshold == 0 else 0.0
            slopes, self.dropped = centroid(img, self.threshold, floor)
            return slopes - self.reference
        slopes, self.dropped = centroid(img)
        return slopes - self.reference
