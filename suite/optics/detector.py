"""WFS detector: guide-star flux, photon (Poisson) and read-out noise.

Flux table (SPEC §2): photons per frame per fully lit lenslet. Other magnitudes use
the magnitude-0 zero point, F = F0 · 10^(−0.4 m).
"""

import torch

__all__ = ["FLUX_TABLE", "photons_per_lenslet", "add_detector_noise"]

FLUX_TABLE = {0.0: 2_033_000.0, 9.0: 511.0, 10.0: 210.0}


def photons_per_lenslet(magnitude: float) -> float:
    """Photons per frame per fully lit lenslet for a guide star of ``magnitude``."""
    return FLUX_TABLE.get(float(magnitude), FLUX_TABLE[0.0] * 10 ** (-0.4 * magnitude))


def add_detector_noise(images: torch.Tensor, read_noise: float, generator: torch.Generator,
                       photon_noise: bool = True) -> torch.Tensor:
    """Photo-electron counts: Poisson(images) + N(0, read_noise²) per pixel, same shape."""
    out = torch.poisson(images, generator=generator) if photon_noise else images
    if read_noise > 0:
        out = out + read_noise * torch.randn(images.shape, generator=generator,
                                             device=images.device, dtype=images.dtype)
    return out
