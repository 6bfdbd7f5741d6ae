"""The late-runaway yardstick (suite/tools/pets_runaway.py): the replay is the stored run,
and the measured modal growth recovers a known rate."""

import numpy as np
import torch

from suite.store import RunSpec, RunStore
from suite.tools.pets_runaway import BLOCK, modal_growth, model_frame, replay, runaway_onset


def test_modal_growth_recovers_a_known_rate_per_frame():
    """Mode 0 grows by 1.03 a frame under noise, mode 1 is stationary noise: the fit gives
    1.03 and 1.00, and only mode 0's last block is far above its first."""
    rng = np.random.default_rng(0)
    t = np.arange(300)
    c = rng.standard_normal((300, 2)) * 1e-9
    c[:, 0] *= 1.03 ** t
    growth, ratio = modal_growth(c, window=100)
    assert abs(growth[0] - 1.03) < 0.005
    assert abs(growth[1] - 1.0) < 0.005
    assert ratio[0] > 1.03 ** (300 - 2 * BLOCK) / 3 and 0.3 < ratio[1] < 3
    growth, _ = modal_growth(1.5 ** np.arange(13)[:, None] * np.ones((1, 2)), window=100)  # a 13-frame runaway
    assert np.allclose(growth, 1.5)


def test_the_replay_is_the_stored_run_and_taps_the_controller(tmp_path):
    """Recomputed with the taps, a stored run gives its own numbers bit for bit; the tapped
    controller is the one handed frame 20 (a copy), and every command from 20 on is kept."""
    spec = RunSpec("mag0", "integrator", "ci", 1, settings={"gain": 0.4}, frames=60)
    store = RunStore(tmp_path)
    stored = store.get(spec, progress=False).summary
    result, ctrl, commands, frames = replay(spec, 20, progress=False)
    assert result.summary["strehl_h"] == stored["strehl_h"]
    assert result.summary["residual_rms_nm"] == stored["residual_rms_nm"]
    total = stored["learning_frames"] + stored["transient_frames"] + stored["frames"]
    assert frames.tolist() == list(range(20, total))
    assert commands.shape == (total - 20, stored["n_actuators"])
    delay = spec.load().plant.delay_frames  # the DM applies the command of frame t − delay
    recorded = np.load(tmp_path / stored["key"] / "frames.npz")["command"][20 + delay:, 0, 0]
    assert np.array_equal(commands[:-delay, stored["recorded_actuator"]].astype(np.float32), recorded)
    assert ctrl is not None and ctrl.__class__.__name__ == "Integrator"


def test_a_runaway_is_laid_at_the_model_installed_at_the_start_of_its_episode():
    # ci: 8 learning episodes of 200 frames, then the evaluation's retrainings at 1800, 2000, …
    assert model_frame(2027, 1600, 200) == 2000  # an evaluation episode's model, not learning's last
    assert model_frame(213, 1600, 200) == 200  # the first model
    assert model_frame(None, 1600, 200) == 1600  # a loop that holds: the end of learning's


def test_the_runaway_onset_is_the_first_frame_above_the_turbulence():
    ol = np.full(50, 100e-9)
    res = np.full(50, 30e-9)
    assert runaway_onset(res, ol) is None
    res[[17, 30]] = 150e-9
    assert runaway_onset(res, ol) == 17


def test_the_planner_linearised_from_perturbations_is_the_closed_form_law():
    """With the exact delay model the optimal plan is a_t = −P(r_t + a_{t−1}) (the deadbeat
    loop, radius 0): the perturbation fit recovers gains (0, −1, 0, 0, −1, 0, 0, 0) on every
    KL mode; with the model's response at g = 0.4 the planner over-corrects by 1/g and every
    mode runs away (radius √1.5), as ``pets_probe``'s linearisation says."""
    import torch
    from controllers.pets.optimal import OptimalPlanner
    from suite.tools.pets_probe import linearised_planner
    from suite.tools.pets_runaway import planner_gains
    from tests._pets import pets_on_the_exact_model
    ctrl = pets_on_the_exact_model()
    _, _, sc = ctrl._dataset(ctrl.scales)
    basis = ctrl.calibration.tensor("kl_basis", ctrl.device, torch.float64)

    def optimum(state):
        return OptimalPlanner(ctrl.model, ctrl.grid, basis, sc, ctrl.settings.horizon, 0.0)(state)[:, 0]

    fit = planner_gains(ctrl, optimum, pairs=60)
    law = np.zeros(8)
    law[[1, 4]] = -1.0
    assert np.abs(fit["gain"] - law).max() < 0.05
    assert fit["radius"].max() < 0.3  # a 5-fold root at 0 moves as ε^⅕
    with torch.no_grad():
        ctrl.model.conv1.weight.mul_(0.4)
    fit = planner_gains(ctrl, optimum, pairs=60)
    lin = linearised_planner(ctrl, samples=10)["radius"]
    assert np.allclose(fit["radius"], lin, atol=0.1) and fit["radius"].min() > 1.1


def test_the_coupled_linearisation_of_the_exact_delay_model():
    """The exact model gives the deadbeat law a_t = −(r_t + a_{t−1}) on the coupled modes as
    well (radius ~0); its response at 0.4 over-corrects every mode (radius √1.5)."""
    import torch
    from suite.tools.pets_runaway import coupled_radius
    from tests._pets import pets_on_the_exact_model
    ctrl = pets_on_the_exact_model()
    fit = coupled_radius(ctrl, samples=10)
    k = fit["law"].shape[0]
    law = np.zeros((k, 8 * k))
    law[:, k:2 * k] = law[:, 4 * k:5 * k] = -np.eye(k)
    assert np.abs(fit["law"] - law).max() < 0.02
    assert fit["radius"] < 0.3
    with torch.no_grad():
        ctrl.model.conv1.weight.mul_(0.4)
    assert abs(coupled_radius(ctrl, samples=10)["radius"] - np.sqrt(1.5)) < 0.1


def test_a_stopped_replay_ends_at_the_tap():
    spec = RunSpec("mag0", "integrator", "ci", 1, settings={"gain": 0.4}, frames=60)
    result, ctrl, commands, _ = replay(spec, 20, progress=False, stop=True)
    assert result is None and commands.size == 0 and ctrl.__class__.__name__ == "Integrator"


def test_the_loop_radius_with_a_plant_response_other_than_the_calibration():
    """The deadbeat law a_t = −(r_t + a_{t−1}) against a plant of response g on every mode,
    r_{t+1} = r_t + g·a_{t−1}: the characteristic polynomial is z² = 1 − g, so the radius is
    √|1 − g| (0.6 → √0.4; 2.5 → √1.5, unstable); a response that differs on one mode only
    moves that mode's pair of roots."""
    from suite.tools.pets_runaway import loop_radius
    k = 3
    law = np.zeros((k, 8 * k))
    law[:, k:2 * k] = law[:, 4 * k:5 * k] = -np.eye(k)
    assert loop_radius(law) < 1e-3  # roots at 0 (a 5-fold one is exact here: no perturbation)
    assert abs(loop_radius(law, 0.6 * np.eye(k)) - np.sqrt(0.4)) < 1e-6
    assert abs(loop_radius(law, 2.5 * np.eye(k)) - np.sqrt(1.5)) < 1e-6
    assert abs(loop_radius(law, np.diag([1.0, 1.0, 1.9])) - np.sqrt(0.9)) < 1e-6
    assert abs(loop_radius(law, np.zeros((k, k))) - 1) < 1e-6  # nothing seen: a_t = −a_{t−1}, z² = 1


def test_a_window_loaded_from_telemetry_is_the_one_the_controller_logged():
    """``log_window`` rebuilds a run's training window from its telemetry: the same inputs and
    targets as the controller that acted on those slopes, with a window and with every frame."""
    from _pets import reset_pets
    from controllers.base import Observation
    from suite.tools.pets_runaway import log_window
    for window in (0, 120):
        acted = reset_pets({"window_frames": window})
        g = torch.Generator().manual_seed(4)
        slopes, commands = [], []
        for t in range(300):
            w = torch.randn(1, acted.C.shape[1], generator=g)
            slopes.append(w)
            commands.append(acted.act(Observation(t, w)).clone())
        loaded = reset_pets({"window_frames": window})
        start = log_window(loaded, torch.stack(slopes), torch.stack(commands), 300)
        assert start == (0 if window == 0 else 180)
        for a, b in zip(acted._dataset()[:2], loaded._dataset()[:2]):
            assert torch.allclose(a, b, rtol=1e-4, atol=1e-5 * float(a.abs().max()))  # float32 matmul order
