"""POL reconstruction, the identify-then-switch protocol, and the ci closed-loop claims of
``lqg`` and ``eof`` against the tuned integrator."""

import pytest
import torch

from controllers.pseudo_open_loop import CommandHistory, PseudoOpenLoop
from controllers.predictive import ModalTelemetry
from scenarios import load_scenario
from suite.calibration import calibrate
from suite.errors import AobenchError
from suite.plant import Plant
from suite.runner import run
from suite.tuning import resolve_settings, tuned_value


def test_pol_recovers_the_open_loop_modes_behind_a_known_dm_sequence():
    """Weak turbulence (r0 = 2 m, linear SH range), no noise, random modal commands."""
    s = load_scenario("mag0", "ci", ["plant.atmosphere.r0_m=2.0", "plant.wfs.photon_noise=false",
                                     "plant.wfs.read_noise_e=0.0"])
    calib = calibrate(s)
    plant = Plant(s.plant, seed=3)
    pol = PseudoOpenLoop(calib, dtype=torch.float32)
    history = CommandHistory(calib.delay_frames, torch.zeros(1, calib.n_actuators))
    gen = torch.Generator().manual_seed(0)
    errors, wrong, scale = [], [], []
    for t in range(30):
        w = plant.measure()
        reference = plant.oracle.noiseless_slopes(torch.zeros(1, calib.n_actuators)) @ pol.modal_reconstructor.T
        errors.append((pol(w, history.on_dm) - reference).norm())
        wrong.append((pol(w, history.previous(1)) - reference).norm())  # a one-frame timing error
        scale.append(reference.norm())
        command = (torch.randn(1, calib.n_modes, generator=gen) * 2.5e-9) @ pol.modes_to_command.T  # ~40 nm rms
        plant.apply(command)
        history.push(command)
        plant.step()
    rel = torch.stack(errors[2:]).mean() / torch.stack(scale[2:]).mean()
    rel_wrong = torch.stack(wrong[2:]).mean() / torch.stack(scale[2:]).mean()
    assert rel < 0.03 and rel_wrong > 10 * rel


def test_modal_telemetry_keeps_the_last_frames_in_order():
    tel = ModalTelemetry(batch=1, capacity=4, n_modes=1, device="cpu", dtype=torch.float32)
    for t in range(6):
        tel.append(torch.full((1, 1), float(t)))
    assert tel.last(3)[0, :, 0].tolist() == [3.0, 4.0, 5.0]
    assert tel.last(10)[0, :, 0].tolist() == [2.0, 3.0, 4.0, 5.0]


@pytest.mark.parametrize("name", ["lqg", "eof"])
def test_switch_frame_is_the_end_of_the_learning_budget(name):
    s = load_scenario("mag0", "ci", ["protocol.episodes=1", "protocol.episode_frames=120",
                                     "protocol.transient_frames=10"])
    r = run(s, name, frames=20, settings={"gain": 0.5, "integrator_gain": 0.5}, progress=False)
    assert r.summary["switch_frame"] == 120 == r.summary["learning_frames"]
    assert r.summary["stable"] and r.residual_rms_m.shape == (1, 150)


def test_identification_settings_are_checked():
    s = load_scenario("mag0", "ci", ["protocol.episodes=0"])
    with pytest.raises(AobenchError, match="identification_frames: needs ≥ 50 frames"):
        run(s, "lqg", frames=5, settings={"gain": 0.5, "integrator_gain": 0.5}, progress=False)
    s = load_scenario("mag0", "ci")
    with pytest.raises(AobenchError, match="exceeds the learning budget"):
        run(s, "eof", frames=5, settings={"gain": 0.5, "integrator_gain": 0.5,
                                           "identification_frames": 5000}, progress=False)


def _strehl(scenario, name):
    return run(scenario, name, settings=resolve_settings(scenario, name), progress=False).summary["strehl_h"]


def test_lqg_and_eof_beat_the_tuned_integrator_at_mag0():
    s = load_scenario("mag0", "ci")
    integrator = _strehl(s, "integrator")
    assert _strehl(s, "lqg") > integrator
    assert _strehl(s, "eof") > integrator


def test_lqg_is_at_least_as_good_as_the_integrator_at_mag10():
    s = load_scenario("mag10", "ci")
    assert _strehl(s, "lqg") >= _strehl(s, "integrator")


@pytest.mark.parametrize("name", ["lqg", "eof"])
def test_the_loop_gain_is_needed_under_misregistration(name):
    """With 28 % MR the POL estimate keeps (R·D_MR·B − I) of the controller's own command,
    and an extrapolating prediction fed back in full (k = 1) diverges; a tuned k < 1 is
    stable and still beats the tuned integrator."""
    s = load_scenario("mag0-mr28", "ci")
    tuned = tuned_value(s, name)
    by_gain = dict(zip(tuned["grid"], tuned["stable"]))
    assert not by_gain[1.0]
    assert tuned["best"] < 1.0 and by_gain[tuned["best"]]
    assert tuned["best_strehl_h"] > tuned_value(s, "integrator")["best_strehl_h"]
