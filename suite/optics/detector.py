"""WFS detector: guide-star flux, photon (Poisson) and read-out noise.

Flux table (SPEC §2): photons per frame per fully lit lenslet. Other magnitudes use
the magnitude-0 zero point, F = F0 · 10^(−0.4 m).
"""

from concurrent.futures import ThreadPoolExecutor
import os

import torch

__all__ = ["FLUX_TABLE", "POISSON_STREAMS", "photons_per_lenslet", "DetectorNoise"]

FLUX_TABLE = {0.0: 2_033_000.0, 9.0: 511.0, 10.0: 210.0}

#: independent blocks of pixels, each with its own generator, for photon noise on the CPU
POISSON_STREAMS = 4

_pool: ThreadPoolExecutor | None = None


def _thread_pool() -> ThreadPoolExecutor:
    global _pool
    if _pool is None:
        _pool = ThreadPoolExecutor(max_workers=min(POISSON_STREAMS, torch.get_num_threads()))
    return _pool


def _forget_pool():  # a forked child has none of its parent's threads
    global _pool
    _pool = None


os.register_at_fork(after_in_child=_forget_pool)


def photons_per_lenslet(magnitude: float) -> float:
    """Photons per frame per fully lit lenslet for a guide star of ``magnitude``."""
    return FLUX_TABLE.get(float(magnitude), FLUX_TABLE[0.0] * 10 ** (-0.4 * magnitude))


class DetectorNoise:
    """Photo-electron counts of mean images: Poisson(images) + N(0, read_noise²) per pixel.

    On the CPU ``torch.poisson`` draws one pixel at a time on one core, and it is the
    slowest stage of the plant. The pixels are therefore split into
    :data:`POISSON_STREAMS` fixed blocks, each drawn from its own generator (seeded from
    ``generator``) on a thread pool: torch releases the GIL, so the blocks run on all
    cores. The block count does not depend on the machine, so a seed gives the same
    counts on any number of cores. On CUDA one call draws every pixel.
    """

    def __init__(self, read_noise: float, generator: torch.Generator, photon_noise: bool = True):
        self.read_noise, self.photon_noise, self.generator = read_noise, photon_noise, generator
        self._streams = None
        if photon_noise and generator.device.type == "cpu":
            seeds = torch.randint(0, 2 ** 62, (POISSON_STREAMS,), generator=generator).tolist()
            self._streams = [torch.Generator().manual_seed(s) for s in seeds]

    def _poisson(self, images: torch.Tensor) -> torch.Tensor:
        if self._streams is None:
            return torch.poisson(images, generator=self.generator)
        blocks = images.reshape(-1).chunk(POISSON_STREAMS)
        counts = _thread_pool().map(torch.poisson, blocks, self._streams[: len(blocks)])
        return torch.cat(list(counts)).view(images.shape)

    def __call__(self, images: torch.Tensor) -> torch.Tensor:
        """(…) mean photons → (…) photo-electrons, same shape and dtype."""
        out = self._poisson(images) if self.photon_noise else images.clone()
        if self.read_noise > 0:
            out.add_(torch.randn(images.shape, generator=self.generator, device=images.device,
                                 dtype=images.dtype), alpha=self.read_noise)
        return out
