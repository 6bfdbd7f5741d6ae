"""``python -m controllers.pets.probe [--reward]``: what PETS learns from, and what it learned.

Default: runs one first episode (ci, mag0, seed 0) for each exploration choice, trains the
ensemble as PETS does, and measures the response of the predicted r̂_{t+1} to a
control-space perturbation of the last increment a_{t−1} = v_{t−1} − v_{t−2} (physically
C·D ≈ 1) and of the action a_t (physically 0: the 2-frame delay), each the projection of
Δr̂ on the perturbation.

``--split CONTROLLER …``: replays each stored ci mag0 seed-0 run (its telemetry commands, in
a fresh plant with the same seed) and splits its evaluation residual into the part the DM
can correct (least squares on the influence functions) and the rest, next to the measured
reward −‖C·w‖²: a loop can score a better reward with a larger correctable error.

``--reward``: the paper's reward −‖C·w‖² for a static control-space DM shape of rms a on
a turbulence-free ci plant, against the linear-regime value −n_act·a² (C·D·a = a): where
the SH spots leave their field the reward stops growing with the error.
"""

import argparse

import torch

from scenarios import load_scenario
from suite.calibration import calibrate
from suite.plant import Plant
from ..base import Observation, controller_settings
from .controller import PETS

CASES = [("integrator", 10e-9, 200), ("integrator", 50e-9, 200), ("random", 30e-9, 200)]


def response(ctrl: PETS, channel: int, samples: int = 50, amplitude: float = 0.3) -> list[float]:
    """Per member, Δr̂_{t+1}·Δx / |Δx|² in physical units for a perturbation of input ``channel``."""
    x, _, sc = ctrl._dataset()
    gen = torch.Generator().manual_seed(5)
    dx = ctrl.grid.to_image(torch.randn(1, ctrl.P.shape[0], generator=gen) @ ctrl.P.T)[0]
    dx = amplitude * dx / dx.pow(2).mean().sqrt()
    base = x[:samples]
    pert = base.clone()
    pert[:, channel] += dx
    e = ctrl.model.members
    with torch.no_grad():
        m0, _ = ctrl.model(base.unsqueeze(1).expand(-1, e, -1, -1, -1))
        m1, _ = ctrl.model(pert.unsqueeze(1).expand(-1, e, -1, -1, -1))
    unit = sc.command if channel == 0 else sc.action  # channel 0 is v_{t−1}; 1–3 and 8 increments
    gain = ((m1 - m0) * dx).sum((-2, -1)) / (dx * dx).sum() * (sc.residual / unit)
    return [round(float(g), 3) for g in gain.mean(0)]


def reward_curve(amplitudes_nm=(10, 30, 100, 300, 1000, 2000, 3000, 5000, 10000)) -> list[dict]:
    """Rows {command rms nm, residual OPD rms nm, reward µm², reward / linear-regime reward}."""
    s = load_scenario("mag0", "ci", ["plant.atmosphere.r0_m=1000.0"])  # (almost) no turbulence
    calib = calibrate(s)
    recon, proj = calib.tensor("reconstructor"), calib.tensor("projector")
    shape = torch.randn(1, calib.n_actuators, generator=torch.Generator().manual_seed(3)) @ proj.T
    shape = shape / shape.pow(2).mean().sqrt()
    rows = []
    for a in amplitudes_nm:
        plant = Plant(s.plant, seed=0)
        plant.apply_now(shape * a * 1e-9)
        reward = -float((plant.measure() @ recon.T).pow(2).sum())
        linear = -calib.n_actuators * (a * 1e-9) ** 2
        rows.append({"command_rms_nm": a, "residual_rms_nm": round(float(plant.rms(plant.residual_opd())) * 1e9, 1),
                     "reward_um2": round(reward * 1e12, 4), "reward_over_linear": round(reward / linear, 3)})
    return rows


def residual_split(controller: str, scenario: str = "mag0", profile: str = "ci") -> dict:
    """{reward µm² per frame, residual nm, DM-correctable nm, rest nm} over the evaluation frames
    after the transient of the stored seed-0 run (computed into the store if missing)."""
    import numpy as np
    from controllers.base import get_controller
    from suite.store import RunSpec, RunStore, default_store_root
    from suite.telemetry import read_telemetry
    if get_controller(controller).zero_delay:
        raise ValueError(f"{controller} applies its command without the delay: a replay cannot reproduce it")
    spec = RunSpec(scenario, controller, profile, 0)
    run = RunStore(default_store_root()).get(spec)
    s, summary = spec.load(), run.summary
    commands = read_telemetry(run.path / "telemetry.mcap")["command"]
    plant = Plant(s.plant, seed=0)
    inside = plant.mask.flatten()
    eye = torch.eye(plant.n_actuators)
    dm = torch.stack([plant.dm.surface(eye[i:i + 1])[0].flatten()[inside] for i in range(plant.n_actuators)],
                     1).double()  # influence functions (n_pupil_px, n_act)
    fit = torch.linalg.pinv(dm)
    recon = calibrate(s).tensor("reconstructor")
    start = commands.shape[0] - summary["frames"] + summary["transient_frames"]
    reward, total, correctable, rest = [], [], [], []
    for t in range(commands.shape[0]):
        w = plant.measure()
        if t >= start:
            res = plant.residual_opd()[0].flatten()[inside].double()
            res = res - res.mean()
            part = dm @ (fit @ res)
            reward.append(float((w @ recon.T).pow(2).sum()))
            total.append(float(res.pow(2).mean()))
            correctable.append(float(part.pow(2).mean()))
            rest.append(float((res - part).pow(2).mean()))
        plant.apply(torch.as_tensor(commands[t]))
        plant.step()
    nm = lambda v: round(float(np.sqrt(np.mean(v))) * 1e9, 1)
    stored = run.frames["reward"][0, summary["learning_frames"] + summary["transient_frames"]:]
    return {"controller": controller, "reward_um2": round(-float(np.mean(reward)) * 1e12, 3),
            "stored_reward_um2": round(float(np.mean(stored)) * 1e12, 3),
            "residual_nm": nm(total), "correctable_nm": nm(correctable), "rest_nm": nm(rest),
            "strehl_h": summary["strehl_h"]}


def main():
    p = argparse.ArgumentParser(prog="python -m controllers.pets.probe")
    p.add_argument("--reward", action="store_true", help="the reward vs the size of a static DM error")
    p.add_argument("--split", nargs="+", metavar="CONTROLLER", help="correctable vs other residual of stored runs")
    args = p.parse_args()
    if args.split:
        print(f"{'controller':12s} {'Strehl H':>8s} {'reward µm²':>11s} {'residual nm':>11s} {'correctable nm':>14s} {'rest nm':>8s}")
        for name in args.split:
            r = residual_split(name)
            print(f"{name:12s} {r['strehl_h']:8.4f} {r['reward_um2']:11.3f} {r['residual_nm']:11.1f} "
                  f"{r['correctable_nm']:14.1f} {r['rest_nm']:8.1f}")
        return
    if args.reward:
        print(f"{'command rms nm':>14s} {'residual rms nm':>15s} {'reward µm²':>11s} {'reward / linear':>15s}")
        for r in reward_curve():
            print(f"{r['command_rms_nm']:14d} {r['residual_rms_nm']:15.1f} {r['reward_um2']:11.4f} "
                  f"{r['reward_over_linear']:15.3f}")
        return
    s = load_scenario("mag0", "ci")
    calib = calibrate(s)
    print(f"{'first episode':14s} {'explore nm':>10s} {'frames':>6s}  dr/da_(t-1) per member      dr/da_t per member")
    for first, explore, frames in CASES:
        cfg = controller_settings(PETS, s.controllers.get("pets", {}),
                                  {"first_episode": first, "integrator_gain": 0.6, "explore_std_m": explore})
        ctrl = PETS()
        ctrl.reset(calib, torch.Generator().manual_seed(0), cfg)
        plant = Plant(s.plant, seed=0)
        for t in range(frames):
            plant.apply(ctrl.act(Observation(t, plant.measure())))
            plant.step()
        ctrl.end_episode(0)
        print(f"{first:14s} {explore * 1e9:10.0f} {frames:6d}  {response(ctrl, 1)!s:28s} {response(ctrl, 8)}")


if __name__ == "__main__":
    main()
