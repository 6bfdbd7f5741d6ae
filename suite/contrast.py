"""Raw PSF contrast behind a perfect coronagraph (Cavarroc et al. 2006), in λ/D.

Field in the pupil E = P·exp(iφ), φ = 2π·OPD/λ_H; perfect-coronagraph field
E_c = P·(exp(iφ) − ⟨exp(iφ)⟩_P). Images are |FFT|² of the pupil zero-padded to
``oversampling`` × the pupil diameter in pixels, so the focal plane has ``oversampling``
pixels per λ/D (2 = Nyquist) and a half-field of n_D/2 λ/D (n_D pupil pixels across D:
±32 λ/D at ci, ±92 λ/D at paper size), cropped to ±``field`` λ/D. Long exposures are sums
over frames (every k-th frame of a run, ``protocol.contrast_every``); the contrast map is
the mean coronagraphic image over the peak of the mean non-coronagraphic image.
"""

import math

import numpy as np
import torch

__all__ = ["CONTRAST_BANDS", "CoronagraphImager", "ContrastAccumulator", "azimuthal_profile", "band_mean",
           "separation_map"]

#: separation bands (λ/D at paper size, control radius 11.5 λ/D; scaled for other sizes)
CONTRAST_BANDS = {"2_5": (2.0, 5.0), "5_8": (5.0, 8.0), "8_11": (8.0, 11.0), "12_15": (12.0, 15.0)}


class CoronagraphImager:
    """Coronagraphic and direct H-band images (B, M, M) of residual OPDs (B, n, n) in m."""

    def __init__(self, mask: np.ndarray, pixels_across_d: float, wavelength_m: float,
                 oversampling: int = 2, field: float = 24.0, device="cpu"):
        self.device = torch.device(device)
        self.mask = torch.as_tensor(mask, dtype=torch.float32, device=self.device)
        self.k = 2 * math.pi / wavelength_m
        self.px_per_ld = float(oversampling)
        self.n_fft = int(round(oversampling * pixels_across_d / 2)) * 2
        half = min(int(math.ceil(field * oversampling)), self.n_fft // 2 - 1)
        c = self.n_fft // 2
        self._crop = slice(c - half, c + half + 1)
        self.size = 2 * half + 1
        self.center = half  # pixel of (0, 0) λ/D in the cropped image

    def _image(self, field: torch.Tensor) -> torch.Tensor:
        n = field.shape[-1]
        pad = torch.zeros(*field.shape[:-2], self.n_fft, self.n_fft, dtype=field.dtype, device=field.device)
        pad[..., :n, :n] = field
        img = torch.fft.fftshift(torch.fft.fft2(pad), dim=(-2, -1)).abs() ** 2
        return img[..., self._crop, self._crop]

    def images(self, opd: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(coronagraphic, direct) intensities, unnormalised, (B, M, M)."""
        e = self.mask * torch.exp(1j * self.k * opd.to(torch.float32))
        mean = e.sum(dim=(-2, -1), keepdim=True) / self.mask.sum()
        return self._image(e - self.mask * mean), self._image(e)

    def radius_map(self) -> np.ndarray:
        """Separation of every pixel of the cropped image, in λ/D."""
        return separation_map(self.size, self.px_per_ld)


def separation_map(size: int, px_per_ld: float = 2.0) -> np.ndarray:
    """Separation (λ/D) of every pixel of a (size, size) map centred on pixel size // 2."""
    i = (np.arange(size) - size // 2) / px_per_ld
    return np.hypot(*np.meshgrid(i, i, indexing="ij"))


class ContrastAccumulator:
    """Long-exposure sums without storing frames; ``contrast_map`` (B, M, M)."""

    def __init__(self, imager: CoronagraphImager, batch: int):
        self.imager = imager
        self.coro = torch.zeros(batch, imager.size, imager.size, device=imager.device)
        self.direct = torch.zeros_like(self.coro)
        self.frames = 0

    def add(self, opd: torch.Tensor) -> None:
        c, d = self.imager.images(opd.to(self.imager.device))
        self.coro += c
        self.direct += d
        self.frames += 1

    def contrast_map(self) -> np.ndarray:
        peak = self.direct.flatten(1).max(dim=1).values.clamp_min(1e-30)
        return (self.coro / peak[:, None, None]).cpu().numpy()


def azimuthal_profile(image: np.ndarray, radius: np.ndarray, bin_width: float = 0.5,
                      r_max: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Mean of ``image`` (…, M, M) in annuli of ``bin_width`` λ/D: (centres, values (…, n_bins))."""
    r_max = radius.max() if r_max is None else r_max
    edges = np.arange(0.0, r_max + bin_width, bin_width)
    which = np.digitize(radius.ravel(), edges) - 1
    flat = image.reshape(*image.shape[:-2], -1)
    out = np.full((*image.shape[:-2], len(edges) - 1), np.nan)
    for i in range(len(edges) - 1):
        sel = which == i
        if sel.any():
            out[..., i] = flat[..., sel].mean(axis=-1)
    return 0.5 * (edges[:-1] + edges[1:]), out


def band_mean(image: np.ndarray, radius: np.ndarray, r_in: float, r_out: float) -> np.ndarray:
    """Mean of ``image`` (…, M, M) over r_in ≤ r < r_out λ/D."""
    sel = (radius >= r_in) & (radius < r_out)
    return image.reshape(*image.shape[:-2], -1)[..., sel.ravel()].mean(axis=-1)
