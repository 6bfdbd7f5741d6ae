"""PETS's two yardsticks: the planner's closed-form ceiling with a linear model, and CEM at
the paper's sizes against it; the model-quality comparison with least squares."""

import pytest
import torch

from controllers.base import Observation
from controllers.pets.controller import PETS
from scenarios import load_scenario
from suite.calibration import calibrate
from suite.plant import Plant
from suite.settings import controller_settings
from suite.tools.pets_probe import exact_delay_model
from suite.tools.pets_yardsticks import YARDSTICK_EXPLORE_M, cem_error, model_quality, optimal_plan


@pytest.fixture(scope="module")
def explored():
    """PETS after 100 frames of its first episode (ci, mag0) and one training, exploring as the
    yardstick command does (its states closed-loop residuals like a planned episode's)."""
    s = load_scenario("mag0", "ci")
    ctrl = PETS()
    ctrl.reset(calibrate(s), torch.Generator().manual_seed(0),
               controller_settings(PETS, {**s.controllers.get("pets", {}), "epochs": 20, "explore_std_m": YARDSTICK_EXPLORE_M}, {"integrator_gain": 0.5}))
    plant = Plant(s.plant, seed=0)
    for t in range(100):
        plant.apply(ctrl.act(Observation(t, plant.measure())))
        plant.step()
    ctrl.end_episode(0)
    return ctrl


def test_the_closed_form_optimum_of_the_exact_model_cancels_the_known_residual(explored):
    """With r̂_{t+1} = r_t + a_{t−1} and r̂_{t+2} = r̂_{t+1} + a_t, the best a_t is minus the
    control-space part of r_t + a_{t−1} (orthogonal projection in voltage: the reward is a
    voltage norm), and a_{t+1} does not count at T = 2 (0)."""
    ctrl = explored
    x, _, sc = ctrl._dataset(ctrl.scales)
    basis = ctrl.calibration.tensor("kl_basis", dtype=torch.float64)
    q = torch.linalg.qr(basis).Q
    model = exact_delay_model(ctrl)
    for i in (-1, -20):
        state = x[[i], :8]
        known = (ctrl.grid.to_vector(state[0, 4]) * sc.residual + ctrl.grid.to_vector(state[0, 1]) * sc.action).double()
        best = optimal_plan(model, ctrl.grid, basis, state, sc, 2)
        torch.testing.assert_close(best[0], -(q @ (q.T @ known)), atol=1e-3 * float(known.norm()), rtol=0)
        assert float(best[1].norm()) < 1e-6 * float(known.norm())


def test_cem_at_the_papers_sizes_comes_within_10_nm_of_the_optimum_in_every_kl_group(explored):
    """The planner ceiling at the paper's sizes (2000 / 200 / 20) and the default σ0 and
    initial mean, on the exact model."""
    import dataclasses
    ctrl = explored
    default = ctrl.settings
    ctrl.settings = dataclasses.replace(default, particles=2000, elites=200, iterations=20)
    try:
        error = cem_error(ctrl, exact_delay_model(ctrl), states=3, rule=default.initial_mean)
    finally:
        ctrl.settings = default
    assert max(v for k, v in error.items() if k != "all") <= 10.0, error


def test_the_model_yardstick_compares_the_network_with_least_squares(explored):
    q = model_quality(explored)
    assert q["heldout_samples"] == round(0.1 * 95)
    assert 0 < q["least_squares_nmse"] < 1 and q["network_nmse"] > 0  # least squares explains part of the change
    assert q["ratio"] == pytest.approx(q["network_nmse"] / q["least_squares_nmse"], rel=1e-2)
    assert 0 <= q["unstable_modes"] <= explored.calibration.n_modes


def test_an_action_penalty_turns_the_deadbeat_optimum_into_a_gain_of_one_over_one_plus_lambda(explored):
    """min ‖r̂_{t+1} + a‖² + λ‖a‖² (+ λ‖a_{t+1}‖², unseen otherwise): a = −P·r̂_{t+1}/(1 + λ);
    and CEM at the paper's sizes, with the penalty in its reward, finds it within 10 nm."""
    import dataclasses
    ctrl = explored
    x, _, sc = ctrl._dataset(ctrl.scales)
    basis = ctrl.calibration.tensor("kl_basis", dtype=torch.float64)
    model = exact_delay_model(ctrl)
    state = x[[-1], :8]
    plain, penalised = (optimal_plan(model, ctrl.grid, basis, state, sc, 2, lam) for lam in (0.0, 1.5))
    torch.testing.assert_close(penalised[0], plain[0] / 2.5, atol=1e-3 * float(plain[0].norm()), rtol=0)
    default = ctrl.settings
    ctrl.settings = dataclasses.replace(default, particles=2000, elites=200, iterations=20, action_penalty=1.5)
    try:
        error = cem_error(ctrl, model, states=2, rule="zero")
    finally:
        ctrl.settings = default
    assert max(v for k, v in error.items() if k != "all") <= 10.0, error


def test_the_optimal_planner_is_the_least_squares_plan_of_the_rollouts_jacobian(explored):
    """An independent computation: the fitted linear model's rollout differentiated by
    autograd in the plan's KL coefficients, at the state itself, and numpy's least squares
    on the directions above the planner's cut-off; two states and a batch of both."""
    import numpy as np
    from controllers.pets.optimal import RCOND, OptimalPlanner, rollout
    from suite.tools.pets_yardsticks import linear_model
    ctrl = explored
    x, _, sc = ctrl._dataset(ctrl.scales)
    basis = ctrl.calibration.tensor("kl_basis", dtype=torch.float64)
    q = torch.linalg.qr(basis).Q
    model = linear_model(ctrl).double()
    planner = OptimalPlanner(model, ctrl.grid, basis, sc, 2)
    states = x[[-1, -30], :8].double()
    got = planner(states)
    for i in range(2):
        def flat(z):  # plan coefficients (2, K) → the members' rollout (E·2·n_act)
            img = ctrl.grid.to_image(z @ q.T / sc.action).unsqueeze(0)
            return ctrl.grid.to_vector(rollout(model, states[i:i + 1], img, sc)).flatten()
        z0 = torch.zeros(2, q.shape[1], dtype=torch.float64)
        jac = torch.autograd.functional.jacobian(flat, z0).reshape(-1, z0.numel()).numpy()
        c = flat(z0).detach().numpy()
        z, *_ = np.linalg.lstsq(jac, -c, rcond=RCOND)
        want = torch.from_numpy(z).view(2, -1) @ q.T
        scale = float(want[0].norm())
        assert scale > 0
        torch.testing.assert_close(got[i].double(), want, atol=1e-6 * scale, rtol=0)


def test_the_optimal_planner_needs_the_linear_model():
    from suite.errors import ConfigError
    from _pets import reset_pets
    with pytest.raises(ConfigError, match="set model = \"linear\""):
        reset_pets({"planner": "optimal"})
    assert reset_pets({"planner": "optimal", "model": "linear"}).settings.planner == "optimal"
