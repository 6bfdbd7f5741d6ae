"""Push–pull interaction matrix on a noise-free, turbulence-free Shack-Hartmann."""

import numpy as np
import torch

__all__ = ["interaction_matrix"]


def interaction_matrix(dm, wfs, n: int, push: float, chunk: int = 64) -> np.ndarray:
    """D (n_slopes, n_actuators) in pixels per metre of actuator command, float64.

    Each actuator is pushed and pulled by ``push`` (m); D[:, j] = (w₊ − w₋) / (2·push).
    ``dm`` and ``wfs`` must be float64 objects without misregistration or noise.
    """
    n_act = int(dm.index.numel())
    cols = []
    for start in range(0, n_act, chunk):
        idx = torch.arange(start, min(start + chunk, n_act))
        cmd = torch.zeros(len(idx), n_act, dtype=dm.gx.dtype, device=dm.gx.device)
        cmd[torch.arange(len(idx)), idx] = push
        plus = wfs.measure(dm.surface(cmd), noise=False)
        minus = wfs.measure(dm.surface(-cmd), noise=False)
        cols.append(((plus - minus) / (2 * push)).cpu().numpy())
    return np.concatenate(cols, axis=0).T.astype(np.float64)
