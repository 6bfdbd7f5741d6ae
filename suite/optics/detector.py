"""WFS detector: guide-star flux, photon (Poisson) and read-out noise.

Flux table (SPEC §2): photons per frame per fully lit lenslet. Other magnitudes use
the magnitude-0 zero point, F = F0 · 10^(−0.4 m).
"""

from concurrent.futures import ThreadPoolExecutor
import os

import numpy as np
import torch

__all__ = ["FLUX_TABLE", "PIXEL_BLOCKS", "photons_per_lenslet", "DetectorNoise"]

FLUX_TABLE = {0.0: 2_033_000.0, 9.0: 511.0, 10.0: 210.0}

#: blocks of pixels drawn in parallel on the CPU (the draws are counter-based: the counts do
#: not depend on the split)
PIXEL_BLOCKS = 4

_pool: ThreadPoolExecutor | None = None


def _thread_pool() -> ThreadPoolExecutor:
    global _pool
    if _pool is None:
        _pool = ThreadPoolExecutor(max_workers=min(PIXEL_BLOCKS, torch.get_num_threads()))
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

    Photon counts: on the CPU a compiled, counter-based exact sampler (``suite.optics.counts``)
    on :data:`PIXEL_BLOCKS` blocks of pixels on a thread pool; its key comes from ``generator``
    and every call moves the pixel counter on, so a seed gives the same counts on any number
    of cores. On CUDA ``torch.poisson`` with ``generator``. Read noise: ``torch.randn`` with
    ``generator``.
    """

    def __init__(self, read_noise: float, generator: torch.Generator, photon_noise: bool = True):
        self.read_noise, self.photon_noise, self.generator = read_noise, photon_noise, generator
        self._key, self._draw = None, None
        if photon_noise and generator.device.type == "cpu":
            from .counts import draw_counts  # numba: imported, and the kernel loaded (~1.5 s), by a plant that draws
            self._key, self._draw = int(torch.randint(0, 2 ** 62, (1,), generator=generator)), draw_counts
            draw_counts(np.zeros(1, np.float32), 0, 0)  # compile or load it now, not in the first frame
        self._drawn = 0  # pixels drawn so far: the counter of the next call's first pixel

    def _photon_counts(self, images: torch.Tensor) -> torch.Tensor:
        if self._key is None:
            return torch.poisson(images, generator=self.generator)
        lam = images.detach().contiguous().view(-1).numpy()
        out = np.empty_like(lam)
        n, first = lam.shape[0], self._drawn
        self._drawn += n
        edges = np.linspace(0, n, PIXEL_BLOCKS + 1).astype(int)
        blocks = [(lam[a:b], self._key, first + a, out[a:b]) for a, b in zip(edges[:-1], edges[1:]) if b > a]
        list(_thread_pool().map(lambda block: self._draw(*block), blocks))
        return torch.from_numpy(out).view(images.shape)

    def __call__(self, images: torch.Tensor) -> torch.Tensor:
        """(…) mean photons → (…) photo-electrons, same shape and dtype."""
        out = self._photon_counts(images) if self.photon_noise else images.clone()
        if self.read_noise > 0:
            out.add_(torch.randn(images.shape, generator=self.generator, device=images.device,
                                 dtype=images.dtype), alpha=self.read_noise)
        return out
