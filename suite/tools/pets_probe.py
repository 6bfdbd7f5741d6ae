"""``python -m suite.tools.pets_probe [--reward]``: what PETS learns from, and what it learned.

Default: runs one first episode (ci, mag0, seed 0) for each exploration choice, trains the
ensemble as PETS does, and measures the response of the predicted r̂_{t+1} to a
control-space perturbation of the last increment a_{t−1} = v_{t−1} − v_{t−2} (physically
C·D ≈ 1) and of the action a_t (physically 0: the 2-frame delay), each the projection of
Δr̂ on the perturbation.

``--modes [--scenario S] [--set controller.K=V …]``: after one first episode on ``S``
(the scenario's tuned integrator gain), the trained ensemble and the horizon-2 planner
linearised along every KL mode: the response ∂r̂_{t+1}/∂a_{t−1} (physically 1; an
under-fitted model has a fraction), the rollout gain ∂r̂_{t+2}/∂a_t, and the spectral radius
of the closed loop the planner makes with the plant (≥ 1: the mode runs away).

``--oracle [--scenario S] [--set …]``: after that first episode, two planned episodes with
the trained ensemble and two with the exact, noise-free delay physics as the model
(r̂_{t+1} = r_t + a_{t−1}, one linear map), each from the same state: which failures are the
model's and which the planner's (``--set controller.propagation=particle``: what one noise
draw per particle costs).

``--reward``: the paper's reward −‖C·w‖² for a static control-space DM shape of rms a on
a turbulence-free ci plant, against the linear-regime value −n_act·a² (C·D·a = a): where
the SH spots leave their field the reward stops growing with the error.
"""

import argparse
import copy

import numpy as np
import torch

from scenarios import load_scenario
from suite.calibration import calibrate
from suite.plant import Plant
from suite.metrics import marechal_strehl
from suite.tuning import resolve_settings
from scenarios import parse_override
from controllers.base import Observation
from controllers.pets.controller import PETS
from controllers.pets.model import ProbabilisticEnsemble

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


def first_episode(scenario: str, overrides: dict, frames: int | None = None) -> tuple[PETS, Plant, object]:
    """PETS after its first episode (ci, seed 0; ``frames``, default the protocol's episode)
    and training: (controller, plant, scenario)."""
    s = load_scenario(scenario, "ci")
    cfg = resolve_settings(s, "pets", overrides)
    ctrl = PETS()
    ctrl.reset(calibrate(s), torch.Generator().manual_seed(0), cfg)
    plant = Plant(s.plant, seed=0)
    for t in range(frames or s.protocol.episode_frames):
        plant.apply(ctrl.act(Observation(t, plant.measure())))
        plant.step()
    ctrl.end_episode(0)
    return ctrl, plant, s


def linearised_planner(ctrl: PETS, samples: int = 50, amplitude: float = 0.3) -> dict[str, np.ndarray]:
    """The trained ensemble and the horizon-2 planner linearised along each KL mode, assuming
    the modes do not mix (physical units, member mean, around ``samples`` logged states):

    - ``one_step``: ∂r̂_{t+1}/∂a_{t−1} (exact physics: 1);
    - ``rollout``: ∂r̂_{t+2}/∂a_t through the two-step mean rollout (r̂_{t+1} and
      v_t = v_{t−1} + a_t fed back, a_{t+1} = 0): the gain the planner inverts (exact: 1);
    - ``radius``: the spectral radius of the closed loop that the planner's optimum
      a_t = argmin ‖r̂_{t+1}‖² + ‖r̂_{t+2}‖² makes with the true plant r_t = φ_t + v_{t−2}:
      ≥ 1 means that mode runs away (the exact model gives a deadbeat loop, radius 0).
    All (n_modes,)."""
    x, _, sc = ctrl._dataset()
    basis = ctrl.calibration.tensor("kl_basis", ctrl.device, ctrl.dtype)
    dx = ctrl.grid.to_image(basis.T)  # (n_modes, H, W)
    dx = amplitude * dx / dx.pow(2).mean((-2, -1), keepdim=True).sqrt()
    base = x[:samples].clone()
    base[:, 8] = 0  # a_t = 0: the planner's starting point is not needed for a linearisation
    rollout = lambda inp: mean_rollout(ctrl, sc, inp)

    unit = [sc.command] + [sc.action] * 3 + [sc.residual] * 4 + [sc.action]  # per input channel
    n_modes = dx.shape[0]
    d = np.zeros((2, n_modes, 9))  # ∂(r̂_{t+1}, r̂_{t+2})/∂(input channel) along each mode, physical
    with torch.no_grad():
        ref = rollout(base)
        for k in range(n_modes):
            for c in range(9):
                pert = base.clone()
                pert[:, c] += dx[k]
                for h, (out, r0) in enumerate(zip(rollout(pert), ref)):
                    proj = float(((out - r0) * dx[k]).sum((-2, -1)).mean() / (dx[k] * dx[k]).sum())
                    d[h, k, c] = proj * sc.residual / unit[c]
    h1, h2 = d[0, :, 8], d[1, :, 8]
    gain = -(h1[:, None] * d[0, :, :8] + h2[:, None] * d[1, :, :8]) / (h1 ** 2 + h2 ** 2)[:, None]
    radius = np.array([_closed_loop_radius(g) for g in gain])
    return {"one_step": d[0, :, 1], "rollout": h2, "radius": radius}


def mean_rollout(ctrl: PETS, sc, inp: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The two-step rollout the planner scores, member means: (r̂_{t+1}, r̂_{t+2}) (N, H, W),
    normalised, from inputs (N, 9, H, W) whose action channel holds a_t (v_t = v_{t−1} + a_t
    and r̂_{t+1} fed back, a_{t+1} = 0)."""
    e = ctrl.model.members
    step = lambda x: ctrl.model(x.unsqueeze(1).expand(-1, e, -1, -1, -1))[0]  # r̂_{t+1} − r_t per member
    r1 = inp[:, 4:5] + step(inp)
    r2 = []
    for m in range(e):
        nxt = torch.cat([inp[:, :1] + inp[:, 8:9] * sc.action / sc.command, inp[:, 8:9], inp[:, 1:3],
                         r1[:, m:m + 1], inp[:, 4:7], torch.zeros_like(inp[:, :1])], 1)
        r2.append(r1[:, m] + step(nxt)[:, m])
    return r1.mean(1), torch.stack(r2, 1).mean(1)


def _closed_loop_radius(k: np.ndarray) -> float:
    """Spectral radius of v_t = v_{t−1} + a_t with a_t = k · (v_{t−1}, a_{t−1}, a_{t−2}, a_{t−3},
    r_t, r_{t−1}, r_{t−2}, r_{t−3}), a_{t−i} = v_{t−i} − v_{t−i−1}, r_{t−i} = v_{t−i−2} (no turbulence)."""
    k0, k1, k2, k3, k4, k5, k6, k7 = k
    poly = [1.0, -(1 + k0 + k1), -(-k1 + k2 + k4), -(-k2 + k3 + k5), -(-k3 + k6), -k7]
    return float(np.abs(np.roots(poly)).max())


def exact_delay_model(ctrl: PETS) -> ProbabilisticEnsemble:
    """The noise-free physics r̂_{t+1} − r_t = a_{t−1} (C·D = 1 on the control space, 2-frame
    delay) as an ensemble: only the linear skip's a_{t−1} weight is set; the log-variance is
    the exact model's error on the logged data."""
    x, y, sc = ctrl._dataset()
    e = ctrl.settings.members
    model = ProbabilisticEnsemble(e, ctrl.settings.hidden, action_input=True, predicts_change=True, linear_skip=True)
    model = model.to(ctrl.device, ctrl.dtype)
    with torch.no_grad():
        for p in model.parameters():
            p.zero_()
        k = model.conv1.weight.shape[-1] // 2
        model.conv1.weight.view(e, model.width, model.in_channels, *model.conv1.weight.shape[-2:])[
            :, model.hidden, 1, k, k] = sc.action / sc.residual
        mean, _ = model(x.unsqueeze(1).expand(-1, e, -1, -1, -1))
        mse = ((mean[:, 0] - y) ** 2 * ctrl.grid.mask).sum() / (ctrl.grid.mask.sum() * y.shape[0])
        model.out.bias.view(e, 2)[:, 1] = float(torch.log(mse))
        model.max_logvar.fill_(5.0)
        model.min_logvar.fill_(-40.0)
    return model.eval()


def planned_episodes(ctrl: PETS, plant: Plant, s, episodes: int = 2) -> list[float]:
    """H-band Strehl of each planned episode (after 50 frames), model fixed, from a copy of the state."""
    ctrl, plant = copy.deepcopy(ctrl), copy.deepcopy(plant)
    t0 = s.protocol.episode_frames
    out = []
    for ep in range(episodes):
        rms = []
        for t in range(t0 + ep * s.protocol.episode_frames, t0 + (ep + 1) * s.protocol.episode_frames):
            plant.apply(ctrl.act(Observation(t, plant.measure())))
            plant.step()
            rms.append(float(plant.rms(plant.residual_opd())))
        out.append(round(float(marechal_strehl(np.asarray(rms[50:]), s.plant.science_wavelength_m).mean()), 3))
    return out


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


def main():
    p = argparse.ArgumentParser(prog="python -m suite.tools.pets_probe")
    p.add_argument("--reward", action="store_true", help="the reward vs the size of a static DM error")
    p.add_argument("--modes", action="store_true", help="the trained model's response along each KL mode")
    p.add_argument("--oracle", action="store_true", help="planned episodes: trained model vs exact physics")
    p.add_argument("--scenario", default="mag0", help="for --modes and --oracle (ci profile, seed 0)")
    p.add_argument("--set", action="append", default=[], metavar="controller.KEY=VALUE",
                   help="PETS setting for --modes and --oracle")
    args = p.parse_args()
    overrides = {}
    for o in args.set:
        if not o.startswith("controller."):
            p.error(f"--set {o!r}: only controller.KEY=VALUE settings")
        overrides.update(parse_override(o[len("controller."):]))
    if args.modes or args.oracle:
        ctrl, plant, s = first_episode(args.scenario, overrides)
        lin = linearised_planner(ctrl)
        print(f"{args.scenario}, ci, seed 0, {overrides or 'ci settings'}; along the {lin['radius'].size} KL modes:")
        labels = {"one_step": "dr(t+1)/da(t-1), one step (exact 1)", "rollout": "dr(t+2)/da(t), rollout (exact 1)",
                  "radius": "closed-loop spectral radius (exact 0)"}
        for key, label in labels.items():
            g = lin[key]
            print(f"  {label:38s} min {g.min():5.2f}  median {np.median(g):5.2f}  max {g.max():5.2f}")
            if args.modes:
                print("    per mode:", " ".join(f"{v:.2f}" for v in g))
        print(f"  modes with radius ≥ 1 (run away): {int((lin['radius'] >= 1).sum())}")
        if args.oracle:
            print("planned-episode Strehl, trained model:", planned_episodes(ctrl, plant, s))
            ctrl.model = exact_delay_model(ctrl)
            print("planned-episode Strehl, exact model:  ", planned_episodes(ctrl, plant, s))
        return
    if args.reward:
        print(f"{'command rms nm':>14s} {'residual rms nm':>15s} {'reward µm²':>11s} {'reward / linear':>15s}")
        for r in reward_curve():
            print(f"{r['command_rms_nm']:14d} {r['residual_rms_nm']:15.1f} {r['reward_um2']:11.4f} "
                  f"{r['reward_over_linear']:15.3f}")
        return
    print(f"{'first episode':14s} {'explore nm':>10s} {'frames':>6s}  dr/da_(t-1) per member      dr/da_t per member")
    for first, explore, frames in CASES:
        ctrl, _, _ = first_episode("mag0", {"first_episode": first, "integrator_gain": 0.6,
                                            "explore_std_m": explore}, frames)
        print(f"{first:14s} {explore * 1e9:10.0f} {frames:6d}  {response(ctrl, 1)!s:28s} {response(ctrl, 8)}")


if __name__ == "__main__":
    main()
