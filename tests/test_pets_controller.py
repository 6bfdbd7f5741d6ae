"""The PETS controller: its state images, the rewards it plans on, retraining afresh or on,
clear errors for unknown choices."""

import pytest
import torch

from _pets import GRID, SIDE, reset_pets
from controllers.pets.controller import state_images
from controllers.pets.grid import ActuatorGrid
from controllers.pets.planner import Scales, frame_reward
from scenarios import load_scenario
from suite.calibration import calibrate


def test_state_images_hold_the_last_command_and_its_increments():
    """Channels: v_{t−1}/s_c, (v_{t−i} − v_{t−i−1})/s_a for i = 1…3, r_t…r_{t−3}/s_r; the four
    commands are recovered from them, so the state is the paper's, in another basis."""
    g = torch.Generator().manual_seed(0)
    v, r = torch.randn(4, 4, SIDE * SIDE, generator=g), torch.randn(4, 4, SIDE * SIDE, generator=g)
    sc = Scales(command=2.0, residual=3.0, action=0.5)
    x = state_images(GRID, v, r, sc).flatten(-2)
    recovered = [x[:, 0] * sc.command]
    for i in range(1, 4):
        recovered.append(recovered[-1] - x[:, i] * sc.action)
    torch.testing.assert_close(torch.stack(recovered, 1), v, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(x[:, 4:] * sc.residual, r, atol=1e-5, rtol=1e-5)


def test_the_voltage_reward_favours_high_modes():
    """ci calibration: the paper's voltage reward −‖B·m‖² weighs the last KL mode over 1000×
    more than tip-tilt for the same OPD (the reason PETS's reward and Strehl disagree)."""
    cal = calibrate(load_scenario("mag0", "ci"))
    grid = ActuatorGrid(cal.actuator_index, cal.n_side)
    unit = grid.to_image(cal.tensor("kl_basis").T)  # (n_modes, H, W): 1 m rms each
    voltage = -frame_reward(unit, grid)
    assert float(voltage[-1] / voltage[0]) > 1000


@pytest.mark.parametrize("reinitialise", [True, False])
def test_retraining_starts_afresh_or_goes_on_from_the_last_model(reinitialise):
    """``reinitialise`` (the paper's): a new model and new normalisation each episode; false:
    a copy of the last model trained on, in the units it learned in (the installed one is
    not touched: it plans on while the copy trains, as background work)."""
    from controllers.base import Observation
    ctrl = reset_pets({"reinitialise": reinitialise, "epochs": 1, "particles": 30, "elites": 3, "iterations": 1})
    slopes = torch.Generator().manual_seed(1)
    models = []
    for episode in range(2):
        for t in range(80):
            ctrl.act(Observation(t, torch.randn(1, ctrl.C.shape[1], generator=slopes) * (1 + episode)))
        ctrl.end_episode(episode)
        models.append((ctrl.model, ctrl.scales, ctrl.model.conv1.weight.detach().clone()))
    (first, first_scales, first_weight), (second, second_scales, second_weight) = models
    assert second is not first and torch.equal(first.conv1.weight, first_weight)
    assert (second_scales == first_scales) == (not reinitialise)  # the slopes doubled: new data, new scales
    assert not torch.equal(second_weight, first_weight)


def test_an_unknown_choice_setting_is_a_clear_error():
    from suite.errors import ConfigError
    for key, value, valid in (("first_episode", "lqg", "integrator, random"), ("model", "mlp", "network, linear"),
                              ("initial_mean", "last", "previous, zero, shift"), ("propagation", "Mean", "mean, particle")):
        with pytest.raises(ConfigError, match=f"controllers.pets.{key}: '{value}'; valid choices: {valid}"):
            reset_pets({key: value})


def test_after_a_diverged_frame_the_controller_keeps_its_last_model():
    """A non-finite measurement (a loop that ran away: the runner opens it) in the window:
    the episode's retraining is skipped, the last model and its planner stay, nothing raises."""
    from controllers.base import Observation
    ctrl = reset_pets({"model": "linear", "planner": "optimal"})
    slopes = torch.Generator().manual_seed(2)
    for episode in range(2):
        for t in range(80):
            w = torch.randn(1, ctrl.C.shape[1], generator=slopes)
            ctrl.act(Observation(t, w * 1e30 if episode == 1 and t == 40 else w))  # rms² overflows float32
        stats = ctrl.end_episode(episode)
        if episode == 0:
            model, planner = ctrl.model, ctrl.optimal
            assert stats["train_samples"] > 0 and planner is not None
    assert stats == {"train_samples": 0} and ctrl.model is model and ctrl.optimal is planner


@pytest.mark.parametrize("window", [0, 50])
def test_the_model_trains_on_every_frame_so_far_or_on_its_last_window(window):
    """``window_frames = 0`` (the paper's "all data so far"): the log grows past its first
    capacity (1024 frames) and the training set starts at frame 0; a window of 50 keeps only
    the last 50 frames. A sample needs 4 frames of history and a next frame: n − 5 of n."""
    from controllers.base import Observation
    from controllers.pets.controller import HISTORY
    ctrl = reset_pets({"window_frames": window})
    slopes = torch.Generator().manual_seed(3)
    residuals = []
    for t in range(1100):
        w = torch.randn(1, ctrl.C.shape[1], generator=slopes)
        ctrl.act(Observation(t, w))
        residuals.append(w @ ctrl.C.T)
    x, _, scales = ctrl._dataset()
    first = 0 if window == 0 else 1100 - window  # the oldest frame trained on
    assert x.shape[0] == (1100 - first) - HISTORY - 1
    for sample, frame in ((0, first + HISTORY), (-1, 1100 - 2)):  # channel 4 holds r_t
        assert torch.allclose(x[sample, 4], ctrl.grid.to_image(residuals[frame])[0] / scales.residual)
