"""``make bench``: plant frames per second at paper size, per-stage split, KL timing, the
per-step latency of the classical controllers (the integrator is the baseline), and the
gymnasium env's steps per second (one thread, the default, against torch's default threads).

Prints tables; every number is measured in this run. CUDA rows appear when a
device is available.
"""

import argparse
import resource
import time

import numpy as np
import torch

from scenarios import load_scenario
from ..calibration import calibrate
from ..plant import Plant

__all__ = ["bench_plant", "bench_controller", "bench_env", "main"]


def _time(fn, device, repeat, trials=5):
    """Median over ``trials`` blocks of ``repeat`` calls of the seconds per call: on a
    shared machine single blocks vary by 2× with the hypervisor's steal time."""
    for _ in range(3):
        fn()
    blocks = []
    for _ in range(trials):
        if device.type == "cuda":
            torch.cuda.synchronize()
        t0 = time.perf_counter()
        for _ in range(repeat):
            fn()
        if device.type == "cuda":
            torch.cuda.synchronize()
        blocks.append((time.perf_counter() - t0) / repeat)
    return float(np.median(blocks))


def _cpu_ticks() -> tuple[int, int] | None:
    """(steal, total) CPU ticks of the machine so far, from /proc/stat (Linux only)."""
    try:
        with open("/proc/stat") as f:
            fields = [int(v) for v in f.readline().split()[1:]]
    except (OSError, ValueError):
        return None
    return fields[7], sum(fields)


def host() -> str:
    """The machine a timing came from: CPU model and core count, and the GPU when one is used."""
    import os
    import platform
    model = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            model = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    gpu = f", {torch.cuda.get_device_name()}" if torch.cuda.is_available() else ""
    return f"{model}, {os.cpu_count()} cores{gpu}"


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


def bench_controller(name: str, profile: str, device: str, identification: int = 400,
                     frames: int = 200, budget: int = 8000, window: int = 4000) -> dict:
    """act() latency (s) per step after the switch on a live plant, plus the one-off costs:
    identification on ``budget`` frames of telemetry (lqg), a refit on ``window`` frames (eof),
    or one episode's training, model refit and policy steps (po4ao, after ``identification``
    warm-up frames)."""
    import dataclasses

    from controllers.base import Observation, get_controller
    from controllers.eof import fit_predictor

    s = load_scenario("mag9", profile)
    dev = torch.device(device)
    calib = calibrate(s)
    cls = get_controller(name)
    if name == "po4ao":  # one warm-up episode, the policy built untrained: act() is one forward pass
        settings = dataclasses.replace(cls.Settings(), integrator_gain=0.5, warmup_episodes=1, policy_steps_warmup=0)
    else:
        settings = dataclasses.replace(cls.Settings(), gain=0.5)
    if cls.budget_setting:
        settings = dataclasses.replace(settings, integrator_gain=0.5, identification_frames=identification)
    ctrl = cls()
    ctrl.reset(calib, torch.Generator(device=dev).manual_seed(0), settings, device=dev)
    plant = Plant(s.plant, seed=0, device=dev)
    lat = []
    for t in range(identification + frames):
        w = plant.measure()
        if dev.type == "cuda":
            torch.cuda.synchronize()
        t0 = time.perf_counter()
        v = ctrl.act(Observation(t, w))
        if dev.type == "cuda":
            torch.cuda.synchronize()
        lat.append(time.perf_counter() - t0)
        plant.apply(v)
        plant.step()
        if name == "po4ao" and t == identification - 1:
            ctrl.end_episode(0)
    steps = np.array(lat[identification:])
    out = {"p50": float(np.median(steps)), "p99": float(np.percentile(steps, 99)), "one_off": None}
    telemetry = torch.randn(1, budget, calib.n_modes, generator=torch.Generator().manual_seed(0))
    t0 = time.perf_counter()
    if name == "lqg":
        ctrl.identify(telemetry.to(dev))
        out["one_off"] = ("identification", time.perf_counter() - t0)
    elif name == "eof":
        fit_predictor(telemetry[:, -window:].to(dev), settings.history_frames, calib.delay_frames, settings.reg_grid)
        out["one_off"] = ("refit", time.perf_counter() - t0)
    elif name == "po4ao":
        ctrl.end_episode(1)
        out["one_off"] = ("episode training", time.perf_counter() - t0)
    return out


def bench_env(profile: str, threads: int | None, num_envs: int = 1, steps: int = 50) -> float:
    """Env steps per second (loop-steps for ``num_envs`` > 1) of ``aobench`` ids with zero
    actions; ``threads`` None = torch's default thread count."""
    import gymnasium as gym
    from ..gym_registration import ENV_IDS
    threads = threads or torch.get_num_threads()
    if num_envs == 1:
        env = gym.make(ENV_IDS[profile], scenario="mag9", threads=threads)
    else:
        env = gym.make_vec(ENV_IDS[profile], num_envs=num_envs, vectorization_mode="vector_entry_point",
                           scenario="mag9", threads=threads)
    env.reset(seed=0)
    zero = np.zeros(env.action_space.shape, dtype=np.float32)
    per_step = _time(lambda: env.step(zero), torch.device("cpu"), steps)
    return num_envs / per_step


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--profile", default="paper")
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--only", choices=["plant", "controllers", "env"], help="run one part")
    a = ap.parse_args(argv)
    devices = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
    print(f"host: {host()}")
    if a.only in (None, "plant"):
        _plant_tables(a, devices)
    if a.only in (None, "env"):
        _env_table(a)
    if a.only in (None, "controllers"):
        print(f"\ncontroller act() latency per step at {a.profile} size (mag9; after identification)")
        head = f"{'device':6s} {'controller':11s} {'p50 ms':>8s} {'p99 ms':>8s}  one-off cost"
        print(head)
        print("-" * len(head))
        for dev in devices:
            for name in ("integrator", "lqg", "eof", "po4ao"):
                r = bench_controller(name, a.profile, dev)
                extra = f"{r['one_off'][0]} {r['one_off'][1]:.2f} s" if r["one_off"] else ""
                print(f"{dev:6s} {name:11s} {1e3 * r['p50']:8.3f} {1e3 * r['p99']:8.3f}  {extra}")


def _env_table(a):
    default = torch.get_num_threads()
    print(f"\ngymnasium env steps/s, mag9, zero actions (median of 5 blocks of 50 steps; torch default: {default} threads)")
    head = f"{'profile':7s} {'envs':>4s} {'1 thread':>9s} {f'{default} threads':>11s}"
    print(head)
    print("-" * len(head))
    for profile in dict.fromkeys(("ci", a.profile)):
        for n in (1, 8):
            print(f"{profile:7s} {n:4d} {bench_env(profile, 1, n):9.1f} {bench_env(profile, None, n):11.1f}")


def _plant_tables(a, devices):
    kl = bench_kl(a.profile)
    print(f"calibration ({a.profile}): {kl['seconds']:.2f} s, process peak RSS {kl['peak_rss_mb']:.0f} MB "
          f"(before: {kl['rss_before_mb']:.0f} MB)")
    print(f"\nplant at {a.profile} size, torch {torch.__version__}, {torch.get_num_threads()} threads "
          f"(median of 5 blocks of {a.frames} frames)")
    head = f"{'device':6s} {'batch':>5s} {'frames/s':>9s} {'loops·frames/s':>15s} | ms per frame: atmosphere  dm  wfs  reconstruction"
    print(head)
    print("-" * len(head))
    before = _cpu_ticks()
    for dev in devices:
        for batch in (1, 8):
            r = bench_plant(a.profile, batch, dev, a.frames)
            fps = 1.0 / r["frame"]
            print(f"{dev:6s} {batch:5d} {fps:9.1f} {fps * batch:15.1f} | "
                  f"{1e3 * r['atmosphere']:.3f}  {1e3 * r['dm']:.3f}  {1e3 * r['wfs']:.3f}  {1e3 * r['reconstruction']:.3f}")
    after = _cpu_ticks()
    if before and after and after[1] > before[1]:
        share = (after[0] - before[0]) / (after[1] - before[1])
        print(f"hypervisor steal during the plant rows: {100 * share:.0f} % of CPU time "
              "(time the cores ran other guests; above a few % the rows read low)")


if __name__ == "__main__":
    main()
