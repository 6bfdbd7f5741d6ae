"""``fixed_threads``: the number of threads a computation's float sums run on, fixed.

Sums split over another number of threads add in another order, so a run, a tuning or a
calibration gives other numbers (to ~1e-3 relative, and a chaotic loop diverges from
there). Inside the block torch (``torch.set_num_threads``) and the BLAS that numpy and
scipy call (``threadpoolctl``) use ``n`` threads.
"""

import contextlib

import torch

__all__ = ["fixed_threads", "torch_threads"]


@contextlib.contextmanager
def torch_threads(n: int):
    """torch computes with ``n`` threads inside the block (cheap: for every env step)."""
    before = torch.get_num_threads()
    if before != n:
        torch.set_num_threads(n)
    try:
        yield
    finally:
        if before != n:
            torch.set_num_threads(before)


@contextlib.contextmanager
def fixed_threads(n: int):
    """torch and the BLAS libraries compute with ``n`` threads inside the block."""
    from threadpoolctl import threadpool_limits
    with torch_threads(n), threadpool_limits(limits=n):
        yield
