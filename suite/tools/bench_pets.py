"""``make bench-pets``: PETS planning latency per control step, fast planner vs the
straightforward reference, measured in the same run on the same inputs.

448 actuators on the 24 × 24 grid, horizon 2, float32, an untrained ensemble of 3 with the
controller's layers (linear skip included; latency does not depend on the weights), at the
paper's settings (2000 particles, 2001 as a multiple of the 3 members, 200 elites, 20
iterations; every profile plans with them), and on the ``ci`` plant's 9 × 9 grid at the same
settings; ``compiled`` with ``controller.compile`` and ``cpu kernel`` with ``controller.cpu_kernel``
(rows left out, with the reason, where they cannot run). CUDA rows appear when a device is
available.

A second table times one training step (forward, Gaussian NLL, backward, Adam) on one batch
(the controller's ``batch_size`` samples per member) at the same size: ``batched``, the
controller's (all members in one grouped convolution), against ``per member``, the
straightforward loop of one convolution stack per member
(``ProbabilisticEnsemble.member_forward``), and what one retraining costs at it (epochs ×
⌈window / batch⌉ steps, at the ``quick`` and ``paper`` profiles' settings).
"""

import argparse
import dataclasses
import time

import numpy as np
import torch

from controllers.pets.controller import PETS
from controllers.pets.grid import ActuatorGrid
from controllers.pets.model import ProbabilisticEnsemble
from controllers.pets.planner import Scales, cem_settings, compile_unavailable, cpu_kernel_unavailable, plan, plan_reference
from controllers.pets.settings import PETSSettings
from controllers.pets.train import gaussian_nll
from scenarios import load_scenario
from .bench import host
from ..calibration import calibrate
from ..errors import ConfigError
from ..settings import controller_settings

__all__ = ["bench_planners", "bench_training", "main"]


#: (label, profile of the actuator grid, particles, elites, iterations)
SETTINGS = (("paper 2000/200/20", "paper", 2000, 200, 20), ("ci 9×9, 2000/200/20", "ci", 2000, 200, 20))


def _model() -> ProbabilisticEnsemble:
    return ProbabilisticEnsemble(**PETSSettings().network())


def _take_turns(steps: dict, device: torch.device, repeats: int) -> dict:
    """Seconds per call {name: (repeats,)} of each {name: callable}, the callables taking turns
    call by call (a shared machine's slow spells then fall on all of them alike; a first round
    warms up and compiles)."""
    out = {name: [] for name in steps}
    for i in range(repeats + 1):
        for name, step in steps.items():
            if device.type == "cuda":
                torch.cuda.synchronize()
            t0 = time.perf_counter()
            step()
            if device.type == "cuda":
                torch.cuda.synchronize()
            if i:
                out[name].append(time.perf_counter() - t0)
    return {name: np.array(t) for name, t in out.items()}


def bench_planners(planners: dict, device: str, particles: int, elites: int, iterations: int, repeats: int,
                   profile="paper") -> dict:
    """Seconds per planning step {name: (repeats,)} of each {name: (planner, settings)}
    (``settings``: the CEMSettings fields to change) on the calibrated actuator grid of
    ``profile``, the planners taking turns step by step."""
    dev = torch.device(device)
    calib = calibrate(load_scenario("mag0", profile))
    grid = ActuatorGrid(calib.actuator_index, calib.n_side, dev)
    proj = calib.tensor("projector", dev)
    gen = torch.Generator(device=dev).manual_seed(0)
    torch.manual_seed(0)
    model = _model().to(dev).eval()
    side = calib.n_side
    state = torch.randn(1, 8, side, side, generator=gen, device=dev)
    prev = torch.zeros(1, calib.n_actuators, device=dev)
    cfg = cem_settings(PETSSettings(particles=particles, elites=elites, iterations=iterations))

    def step(planner, changes):
        return lambda: planner(model, grid, proj, state, prev, Scales(1.0, 1.0, 1.0),
                               dataclasses.replace(cfg, **changes), gen)

    with torch.inference_mode():
        return _take_turns({name: step(*p) for name, p in planners.items()}, dev, repeats)


def bench_training(device: str, repeats: int, batch: int, side: int = 24) -> dict:
    """Seconds per training step {name: (repeats,)}, ``batched`` and ``per member`` taking
    turns on the same random batch (``batch`` samples per member, side × side images)."""
    dev = torch.device(device)
    gen = torch.Generator(device=dev).manual_seed(0)
    torch.manual_seed(0)
    model = _model().to(dev)
    members = model.members
    x = torch.randn(batch, members, model.in_channels, side, side, generator=gen, device=dev)
    y = torch.randn(batch, members, side, side, generator=gen, device=dev)
    mask = torch.ones(side, side, device=dev)
    opt = torch.optim.Adam(model.parameters(), lr=PETSSettings().learning_rate)

    def per_member():
        outputs = [model.member_forward(m, x[:, m]) for m in range(members)]
        return tuple(torch.stack(t, 1) for t in zip(*outputs))

    def step(forward):
        def train_step():
            loss = gaussian_nll(*forward(), y, mask)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
        return train_step

    return _take_turns({"batched": step(lambda: model(x)), "per member": step(per_member)}, dev, repeats)


def _print_training(device: str, repeats: int):
    """The training table; a retraining is epochs × ⌈window / batch⌉ steps at each profile's
    PETS settings."""
    scenarios = {profile: load_scenario("mag0", profile) for profile in ("quick", "paper")}
    sizes = {profile: controller_settings(PETS, sc.controllers.get("pets", {}), {}) for profile, sc in scenarios.items()}
    # frames of the retraining at the end of learning: the window, or with 0 every learning frame
    trained = {profile: sizes[profile].window_frames or sc.protocol.episodes * sc.protocol.episode_frames
               for profile, sc in scenarios.items()}
    batch = sizes["paper"].batch_size
    if any(s.batch_size != batch for s in sizes.values()):
        raise ConfigError("bench-pets: the quick and paper profiles train on different batch sizes")
    print(f"\nPETS training step: batch {batch} per member, ensemble 3, 24 × 24, float32")
    times = bench_training(device, repeats, batch)
    head = (f"{'device':6s} {'training step':14s} {'p50 ms':>8s} {'p99 ms':>8s} {'speedup':>8s} "
            + " ".join(f"{profile + ' retraining s':>18s}" for profile in sizes))
    print(head)
    print("-" * len(head))
    for name, t in times.items():
        speed = f"{np.median(times['per member']) / np.median(t):7.2f}×"
        per_training = " ".join(f"{np.median(t) * s.epochs * -(-trained[p] // batch):18.0f}" for p, s in sizes.items())
        print(f"{device:6s} {name:14s} {1e3 * np.median(t):8.1f} {1e3 * np.percentile(t, 99):8.1f} {speed:>8s} {per_training}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=3, help="timed planning steps per row (CPU)")
    ap.add_argument("--devices", nargs="+", choices=["cpu", "cuda"],
                    help="only these (default: the CPU, and CUDA when available)")
    a = ap.parse_args(argv)
    devices = a.devices or ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
    print(f"PETS planning latency per step at paper size (448 actuators) and ci (9 × 9 grid), ensemble 3, horizon 2, "
          f"torch {torch.__version__}, {torch.get_num_threads()} CPU threads; host: {host()}")
    head = f"{'device':6s} {'settings':28s} {'planner':10s} {'p50 ms':>10s} {'p99 ms':>10s} {'speedup':>8s}"
    print(head)
    print("-" * len(head))
    for dev in devices:
        repeats = a.repeats if dev == "cpu" else 50
        optional = {"compiled": {"compiled": True}, "cpu kernel": {"cpu_kernel": True}}
        why = {"compiled": compile_unavailable(dev),
               "cpu kernel": cpu_kernel_unavailable(cem_settings(PETSSettings(cpu_kernel=True)), dev, _model().shape)}
        for label, profile, particles, elites, iterations in SETTINGS:
            planners = {"reference": (plan_reference, {}), "fast": (plan, {})}
            planners |= {name: (plan, changes) for name, changes in optional.items() if why[name] is None}
            times = bench_planners(planners, dev, particles, elites, iterations, repeats, profile)
            for name, t in times.items():
                speed = f"{np.median(times['reference']) / np.median(t):7.2f}×"
                print(f"{dev:6s} {label:28s} {name:10s} {1e3 * np.median(t):10.1f} {1e3 * np.percentile(t, 99):10.1f} {speed:>8s}")
        for name, reason in why.items():
            if reason:
                print(f"{dev:6s} {name}: not measured ({reason})")
    for dev in devices:
        _print_training(dev, 10 * a.repeats if dev == "cpu" else 100)


if __name__ == "__main__":
    main()
