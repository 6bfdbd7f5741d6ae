"""``make bench-pets``: PETS planning latency per control step, fast planner vs the
straightforward reference, measured in the same run on the same inputs.

Paper settings: 448 actuators on the 24 × 24 grid, 2000 particles (2001: a multiple of
the 3 members), 200 elites, 20 iterations, horizon 2, float32, an untrained ensemble
(latency does not depend on the weights). CUDA rows appear when a device is available.
"""

import argparse
import time

import numpy as np
import torch

from controllers.pets.grid import ActuatorGrid
from controllers.pets.model import ProbabilisticEnsemble
from controllers.pets.planner import CEMSettings, Scales, plan, plan_reference
from scenarios import load_scenario
from .calibration import calibrate

__all__ = ["bench_planner", "main"]


def bench_planner(planner, device: str, particles: int, iterations: int, repeats: int, profile="paper") -> np.ndarray:
    """Seconds per planning step (repeats,) on the calibrated actuator grid of ``profile``."""
    dev = torch.device(device)
    calib = calibrate(load_scenario("mag0", profile))
    grid = ActuatorGrid(calib.actuator_index, calib.n_side, dev)
    proj = calib.tensor("projector", dev)
    gen = torch.Generator(device=dev).manual_seed(0)
    torch.manual_seed(0)
    model = ProbabilisticEnsemble(3).to(dev).eval()
    side = calib.n_side
    state = torch.randn(1, 8, side, side, generator=gen, device=dev)
    prev = torch.zeros(1, calib.n_actuators, device=dev)
    cfg = CEMSettings.for_ensemble(particles, 3, particles // 10, iterations, 2)
    out = []
    with torch.inference_mode():
        for i in range(repeats + 1):  # the first call warms up
            if dev.type == "cuda":
                torch.cuda.synchronize()
            t0 = time.perf_counter()
            planner(model, grid, proj, state, prev, Scales(1.0, 1.0, 1.0), cfg, gen)
            if dev.type == "cuda":
                torch.cuda.synchronize()
            if i:
                out.append(time.perf_counter() - t0)
    return np.array(out)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=3, help="timed planning steps per row (CPU)")
    a = ap.parse_args(argv)
    devices = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
    print(f"PETS planning latency per step at paper size (448 actuators, ensemble 3, horizon 2), "
          f"torch {torch.__version__}, {torch.get_num_threads()} CPU threads")
    head = f"{'device':6s} {'settings':28s} {'planner':10s} {'p50 ms':>10s} {'p99 ms':>10s} {'speedup':>8s}"
    print(head)
    print("-" * len(head))
    for dev in devices:
        repeats = a.repeats if dev == "cpu" else 50
        for particles, iterations in ((2000, 20), (600, 5)):
            label = f"{particles} particles, {iterations} iter"
            ref = bench_planner(plan_reference, dev, particles, iterations, repeats)
            fast = bench_planner(plan, dev, particles, iterations, repeats)
            for name, t in (("reference", ref), ("fast", fast)):
                speed = f"{np.median(ref) / np.median(t):7.2f}×"
                print(f"{dev:6s} {label:28s} {name:10s} {1e3 * np.median(t):10.1f} {1e3 * np.percentile(t, 99):10.1f} {speed:>8s}")


if __name__ == "__main__":
    main()
