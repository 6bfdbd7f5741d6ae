"""``python -m suite.tools.pets_yardsticks planner|model``: PETS's planner and its model, each
measured against a known answer (issue 22's two yardsticks).

``planner [--scenario S] [--states N] [--set controller.K=V …]``: the planner ceiling. After
one first episode on ``S`` (ci, seed 0, exploring with :data:`YARDSTICK_EXPLORE_M`), on N consecutive logged states, with a linear model
(``exact``: the noise-free delay physics r̂_{t+1} = r_t + a_{t−1}; ``fitted``: the
least-squares model PETS's ``model = "linear"`` fits to the episode) the optimal plan of the
reward −Σ_h ‖r̂_{t+h}‖² has a closed form (:func:`optimal_plan`: the rollout is affine in the
actions, so the optimum is a least-squares solution). CEM at the settings the runs use plans
from the same states, each initial-mean rule carrying its own previous plan; the table gives
CEM's first action minus the optimum, nm rms per KL group (target: ≤ 10 nm in every group).

``model [--scenarios S,S…] [--set …]``: the model quality. After the first episode of each
scenario, the trained ensemble's one-step prediction error on the held-out split, over the
target's mean square (NMSE), against the least-squares linear model's on the same split
(target: ≤ 1.05 × least squares), and the number of KL modes whose linearised planner makes an
unstable closed loop with the plant (``pets_probe --modes``; target 0).
"""

import argparse
import numpy as np
import torch

from controllers.pets.controller import PETS
from controllers.pets.model import ProbabilisticEnsemble
from controllers.pets.optimal import OptimalPlanner
from controllers.pets.planner import Scales, cem_settings, plan
from controllers.pets.train import fit_linear, member_mse, split
from scenarios import parse_override
from .error_budget import mode_groups
from .pets_probe import exact_delay_model, first_episode, linearised_planner

__all__ = ["cem_error", "linear_model", "model_quality", "optimal_plan"]

RULES = ("previous", "zero", "shift")


def optimal_plan(model: ProbabilisticEnsemble, grid, basis: torch.Tensor, state: torch.Tensor, scales: Scales,
                 horizon: int, action_penalty: float = 0.0) -> torch.Tensor:
    """For a model that is affine in its inputs: the plan (T, n_act) in m from one normalised
    state (1, 8, H, W) that maximises the planner's reward −(1/E)·Σ_e Σ_h ‖r̂^e_{t+h}‖² −
    λ·Σ_h ‖a_{t+h}‖² over plans in the control space (``basis`` (n_act, K)):
    ``controllers.pets.optimal.OptimalPlanner``. The exact delay model has singular values 1
    (a_t through r̂_{t+2}) and 0 (a_t on r̂_{t+1}, a_{t+1} at T = 2); a fitted one has small
    spurious ones instead of the 0s, which the planner's truncation leaves out."""
    return OptimalPlanner(model, grid, basis, scales, horizon, action_penalty)(state)[0].double()


def linear_model(ctrl: PETS) -> ProbabilisticEnsemble:
    """The least-squares linear model (``model = "linear"``) of the controller's logged window."""
    x, y, _ = ctrl._dataset(ctrl.scales)
    model = ProbabilisticEnsemble(**{**ctrl.settings.network(), "linear_skip": True}).to(ctrl.device, ctrl.dtype)
    fit_linear(model, x, y, ctrl.grid.mask, ctrl.settings.holdout)
    return model.eval()


def cem_error(ctrl: PETS, model: ProbabilisticEnsemble, states: int = 20, rule: str = "previous",
              seed: int = 0) -> dict[str, float]:
    """CEM's first action minus the closed-form optimum for ``model`` on the last ``states``
    consecutive logged states, as nm of pupil rms per KL group (rms over the states; ``error_budget.mode_groups``) and
    ``all``. ``rule``: the initial mean (``previous``: the logged a_{t−1}; ``shift``: CEM's own
    previous plan one step on, padded with 0; ``zero``)."""
    x, _, sc = ctrl._dataset(ctrl.scales)
    basis = ctrl.calibration.tensor("kl_basis", ctrl.device, torch.float64)
    pinv = torch.linalg.pinv(basis)
    cfg, gen = cem_settings(ctrl.settings), torch.Generator().manual_seed(seed)
    horizon, n_act = cfg.horizon, basis.shape[0]
    last = torch.zeros(1, horizon, n_act, dtype=ctrl.dtype)
    errors = []
    for i in range(x.shape[0] - states, x.shape[0]):  # the episode's last states: the loop closed
        state = x[i:i + 1, :8]
        best = optimal_plan(model, ctrl.grid, basis, state, sc, horizon, cfg.action_penalty)[0]
        if rule == "previous":
            initial = ctrl.grid.to_vector(state[:, 1]) * sc.action  # a_{t−1}, m
        elif rule == "shift":
            initial = torch.cat([last[:, 1:], torch.zeros_like(last[:, :1])], 1)
        else:
            initial = torch.zeros(1, n_act, dtype=ctrl.dtype)
        with torch.inference_mode():
            last = plan(model, ctrl.grid, ctrl.P, state, initial, sc, cfg, gen)
        errors.append((pinv @ (last[0, 0].double() - best)).numpy())
    coefficients = np.array(errors)  # (states, K), m of pupil rms
    group = lambda c: round(float(np.sqrt(np.square(c).sum(1).mean())) * 1e9, 1)
    out = {f"{a}-{b}": group(coefficients[:, a - 1:b]) for a, b in mode_groups(basis.shape[1])}
    out["all"] = group(coefficients)
    return out


def model_quality(ctrl: PETS) -> dict[str, float]:
    """Held-out NMSE of the trained ensemble and of least squares on the same split (the
    controller's ``holdout``), their ratio, and the linearised planner's unstable KL modes."""
    x, y, _ = ctrl._dataset(ctrl.scales)
    n_train = split(x.shape[0], ctrl.settings.holdout)
    x_val, y_val, mask = x[n_train:], y[n_train:], ctrl.grid.mask
    mean_square = float((y_val ** 2 * mask).sum() / (mask.sum() * y_val.shape[0]))
    network = float(member_mse(ctrl.model, x_val, y_val, mask).mean()) / mean_square
    linear = float(member_mse(linear_model(ctrl), x_val, y_val, mask).mean()) / mean_square
    radius = linearised_planner(ctrl)["radius"]
    return {"network_nmse": round(network, 4), "least_squares_nmse": round(linear, 4),
            "ratio": round(network / linear, 3), "unstable_modes": int((radius >= 1).sum()),
            "heldout_samples": int(x_val.shape[0])}


#: the first episode's exploration the yardsticks measure at (m per actuator and frame), unless
#: --set says otherwise: its states are then closed-loop residuals like a planned episode's
#: (Strehl 0.5–0.7), not the 200 nm default's (Strehl 0.03–0.07)
YARDSTICK_EXPLORE_M = 50e-9


def _overrides(sets, parser) -> dict:
    out = {}
    for o in sets:
        if not o.startswith("controller."):
            parser.error(f"--set {o!r}: only controller.KEY=VALUE settings")
        out.update(parse_override(o[len("controller."):]))
    return out


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m suite.tools.pets_yardsticks")
    p.add_argument("yardstick", choices=["planner", "model"])
    p.add_argument("--scenario", default="mag0", help="planner: the scenario of the first episode (ci, seed 0)")
    p.add_argument("--scenarios", default="mag0,mag9,mag10,mag0-mr28", help="model: comma-separated scenarios")
    p.add_argument("--states", type=int, default=20, help="planner: consecutive logged states")
    p.add_argument("--rules", default=",".join(RULES), help="planner: initial-mean rules to measure")
    p.add_argument("--set", action="append", default=[], metavar="controller.KEY=VALUE", help="a PETS setting")
    args = p.parse_args(argv)
    overrides = {"explore_std_m": YARDSTICK_EXPLORE_M, **_overrides(args.set, p)}
    if args.yardstick == "planner":
        ctrl, _, _ = first_episode(args.scenario, overrides)
        s = ctrl.settings
        print(f"{args.scenario}, ci, seed 0, CEM {s.particles}/{s.elites}/{s.iterations}, σ0 {s.init_std_m * 1e9:g} nm, "
              f"α {s.cem_alpha}, {args.states} states; CEM − optimum, nm rms per KL group")
        models = {"exact": exact_delay_model(ctrl), "fitted": linear_model(ctrl)}
        header = None
        for name, model in models.items():
            for rule in args.rules.split(","):
                row = cem_error(ctrl, model, args.states, rule)
                if header is None:
                    header = "  ".join(f"{g:>6s}" for g in row)
                    print(f"{'model':7s} {'initial':9s} {header}")
                print(f"{name:7s} {rule:9s} " + "  ".join(f"{v:6.1f}" for v in row.values()))
        return
    print("one-step prediction on the held-out split of the first episode (ci, seed 0): NMSE = MSE / mean square")
    print(f"{'scenario':10s} {'network':>8s} {'least sq.':>9s} {'ratio':>6s} {'unstable modes':>14s}")
    for scenario in args.scenarios.split(","):
        ctrl, _, _ = first_episode(scenario, overrides)
        q = model_quality(ctrl)
        print(f"{scenario:10s} {q['network_nmse']:8.4f} {q['least_squares_nmse']:9.4f} {q['ratio']:6.3f} "
              f"{q['unstable_modes']:14d}")


if __name__ == "__main__":
    main()
