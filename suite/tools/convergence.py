"""``make convergence``: does the pupil sampling change the integrator's Strehl?

Runs the integrator (fixed gain, same seed) at ``pupil_samples`` = 8 (the default) and 10
pixels per subaperture and prints both Strehls and their difference (target < 0.01).
"""

import argparse

from scenarios import load_scenario
from ..runner import run

__all__ = ["main"]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--profile", default="quick")
    ap.add_argument("--scenario", default="mag0")
    ap.add_argument("--gain", type=float, default=0.4)
    ap.add_argument("--frames", type=int, default=None)
    ap.add_argument("--samples", type=int, nargs="+", default=[8, 10])
    a = ap.parse_args(argv)
    strehl = {}
    for n in a.samples:
        s = load_scenario(a.scenario, a.profile, [f"plant.telescope.pupil_samples={n}"])
        strehl[n] = run(s, "integrator", frames=a.frames, settings={"gain": a.gain}).summary["strehl_h"]
        print(f"pupil_samples={n:3d}  Strehl H = {strehl[n]:.4f}", flush=True)
    ref = a.samples[0]
    for n in a.samples[1:]:
        print(f"|S({n}) − S({ref})| = {abs(strehl[n] - strehl[ref]):.4f}  (target < 0.01)")


if __name__ == "__main__":
    main()
