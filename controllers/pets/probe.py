"""``python -m controllers.pets.probe``: what the trained ensemble learned about the commands.

Runs one first episode (ci, mag0, seed 0) for each exploration choice, trains the
ensemble as PETS does, and measures the response of the predicted r̂_{t+1} to a
control-space perturbation of v_{t−1} (physically C·D ≈ 1) and of the action a_t
(physically 0: the 2-frame delay), each the projection of Δr̂ on the perturbation.
"""

import torch

from scenarios import load_scenario
from suite.calibration import calibrate
from suite.plant import Plant
from ..base import Observation, controller_settings
from .controller import PETS

CASES = [("integrator", 10e-9, 200), ("integrator", 40e-9, 1000), ("random", 30e-9, 200)]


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
    unit = sc.command if channel == 0 else sc.action
    gain = ((m1 - m0) * dx).sum((-2, -1)) / (dx * dx).sum() * (sc.residual / unit)
    return [round(float(g), 3) for g in gain.mean(0)]


def main():
    s = load_scenario("mag0", "ci")
    calib = calibrate(s)
    print(f"{'first episode':14s} {'explore nm':>10s} {'frames':>6s}  dr/dv_(t-1) per member      dr/da_t per member")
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
        print(f"{first:14s} {explore * 1e9:10.0f} {frames:6d}  {response(ctrl, 0)!s:28s} {response(ctrl, 8)}")


if __name__ == "__main__":
    main()
