"""The late-runaway yardstick (suite/tools/pets_runaway.py): the replay is the stored run,
and the measured modal growth recovers a known rate."""

import numpy as np

from suite.store import RunSpec, RunStore
from suite.tools.pets_runaway import BLOCK, modal_growth, replay, runaway_onset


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


def test_the_runaway_onset_is_the_first_frame_above_the_turbulence():
    ol = np.full(50, 100e-9)
    res = np.full(50, 30e-9)
    assert runaway_onset(res, ol) is None
    res[[17, 30]] = 150e-9
    assert runaway_onset(res, ol) == 17
