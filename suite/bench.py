"""``make bench``: plant frames per second at paper size, per-stage split, KL timing.

Prints one table; every number is measured in this run. CUDA rows appear when a
device is available.
"""

import argparse
import resource
import time

import numpy as np
import torch

from scenarios import load_scenario
from .calibration import calibrate
from .plant import Plant

__all__ = ["bench_plant", "main"]


def _time(fn, device, repeat):
    for _ in range(3):
        fn()
    if device.type == "cuda":
        torch.cuda.synchronize()
    t0 = time.perf_counter()
    for _ in range(repeat):
        fn()
    if device.type == "cuda":
        torch.cuda.synchronize()
    return (time.perf_counter() - t0) / repeat


def bench_plant(profile: str, batch: int, device: str, frames: int = 100) -> dict:
    """Seconds per frame of the whole loop step and of each stage."""
    s = load_scenario("mag9", profile)  # photon + read noise on
    dev = torch.device(device)
    plant = Plant(s.plant, batch=batch, seed=0, device=dev)
    c = calibrate(s).tensor("reconstructor", dev)
    cmd = torch.zeros(batch, plant.n_actuators, device=dev)

    def frame():
        w = plant.measure()
        plant.apply(cmd - 0.3 * (w @ c.T))
        plant.step()

    opd = plant.residual_opd()
    stages = {
        "atmosphere": lambda: (plant.atmosphere.advance(plant.dt), plant.atmosphere.opd()),
        "dm": lambda: plant.dm.surface(cmd),
        "wfs": lambda: plant.wfs.measure(opd),
        "reconstruction": lambda: w0 @ c.T,
    }
    w0 = plant.measure()
    out = {"frame": _time(frame, dev, frames)}
    out.update({k: _time(f, dev, frames) for k, f in stages.items()})
    return out


def bench_kl(profile: str) -> dict:
    """Full calibration (interaction matrix + KL + reconstructor) without the cache."""
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t0 = time.perf_counter()
    calibrate(load_scenario("mag0", profile), use_cache=False)
    return {"seconds": time.perf_counter() - t0,
            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
            "rss_before_mb": before / 1024}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--profile", default="paper")
    ap.add_argument("--frames", type=int, default=100)
    a = ap.parse_args(argv)
    torch.set_num_threads(torch.get_num_threads())
    kl = bench_kl(a.profile)
    print(f"calibration ({a.profile}): {kl['seconds']:.2f} s, process peak RSS {kl['peak_rss_mb']:.0f} MB "
          f"(before: {kl['rss_before_mb']:.0f} MB)")
    devices = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
    print(f"\nplant at {a.profile} size, torch {torch.__version__}, {torch.get_num_threads()} threads")
    head = f"{'device':6s} {'batch':>5s} {'frames/s':>9s} {'loops·frames/s':>15s} | ms per frame: atmosphere  dm  wfs  reconstruction"
    print(head)
    print("-" * len(head))
    for dev in devices:
        for batch in (1, 8):
            r = bench_plant(a.profile, batch, dev, a.frames)
            fps = 1.0 / r["frame"]
            print(f"{dev:6s} {batch:5d} {fps:9.1f} {fps * batch:15.1f} | "
                  f"{1e3 * r['atmosphere']:.3f}  {1e3 * r['dm']:.3f}  {1e3 * r['wfs']:.3f}  {1e3 * r['reconstruction']:.3f}")


if __name__ == "__main__":
    main()
