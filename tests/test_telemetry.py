"""MCAP telemetry: what is written reads back exactly."""

import numpy as np
import pytest

from suite.errors import AobenchError
from suite.store import RunSpec, RunStore
from suite.telemetry import TelemetryWriter, read_telemetry, telemetry_summary


def test_write_then_read_returns_every_array_exactly(tmp_path):
    rng = np.random.default_rng(0)
    slopes = rng.normal(size=(7, 2, 104)).astype(np.float32)
    cmd = rng.normal(scale=1e-7, size=(7, 2, 69)).astype(np.float32)
    rms, lat, rew = rng.uniform(1e-7, 2e-7, (7, 2)), rng.uniform(0, 1e-3, 7), -rng.uniform(0, 1e-9, (7, 2))
    w = TelemetryWriter(tmp_path / "t.mcap", 500.0, every=2, metadata={"scenario": "mag0", "seed": 3})
    w.event(0, "phase", "evaluation")
    for t in range(7):
        w.frame(t, slopes[t], cmd[t], rms[t], np.exp(-rms[t]), lat[t], rew[t])
    w.event(6, "episode_end", 0, reward=[1.5])
    w.close()
    t = read_telemetry(tmp_path / "t.mcap")
    assert list(t["slopes_frame"]) == [0, 2, 4, 6]
    assert np.array_equal(t["slopes"], slopes[::2]) and np.array_equal(t["command"], cmd[::2])
    assert t["slopes"].dtype == np.float32
    assert np.array_equal(t["residual_rms_nm"], np.array([[float(x) * 1e9 for x in r] for r in rms]))
    assert np.array_equal(t["latency_ms"], lat * 1e3) and np.array_equal(t["reward"], rew)
    assert [e["kind"] for e in t["events"]] == ["phase", "episode_end"] and t["events"][1]["fields"] == {"reward": [1.5]}
    assert t["metadata"] == {"scenario": "mag0", "seed": 3}


def test_a_run_telemetry_matches_its_stored_frames(tmp_path):
    spec = RunSpec("mag0", "integrator", "ci", settings={"gain": 0.4}, frames=40, telemetry_every=3)
    r = RunStore(tmp_path).get(spec, progress=False)
    t = read_telemetry(r.telemetry_path)
    n = 140
    assert list(t["slopes_frame"]) == list(range(0, n, 3)) and len(t["metrics_frame"]) == n
    assert t["slopes"].shape == (len(range(0, n, 3)), 1, 104) and t["command"].shape[-1] == 69
    act = r.summary["recorded_actuator"]
    # telemetry has the command v_t issued at frame t; the stored column the DM shape a_t = v_{t−2}
    frames = t["command_frame"][t["command_frame"] + 2 < n]
    assert np.array_equal(t["command"][: len(frames), 0, act], r.frames["command"][frames + 2, 0, 0])
    assert np.allclose(t["residual_rms_nm"][:, 0], r.frames["residual_rms_m"][0] * 1e9, rtol=1e-12)
    s = telemetry_summary(r.telemetry_path)
    assert s["channels"]["/loop/metrics"] == n and s["evaluation_from_frame"] == 100
    assert s["controller"] == "integrator"


def test_telemetry_can_be_switched_off(tmp_path):
    spec = RunSpec("mag0", "integrator", "ci", settings={"gain": 0.4}, frames=20, telemetry_every=0)
    assert RunStore(tmp_path).get(spec, progress=False).telemetry_path is None


def test_cli_summary_and_a_bad_file(tmp_path, capsys):
    from suite.cli import main
    spec = RunSpec("mag0", "integrator", "ci", settings={"gain": 0.4}, frames=20)
    path = RunStore(tmp_path).get(spec, progress=False).telemetry_path
    assert main(["telemetry", str(path)]) == 0
    out = capsys.readouterr().out
    assert "/wfs/slopes" in out and "mean_residual_rms_nm" in out
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not mcap")
    with pytest.raises(AobenchError, match="not a readable MCAP file"):
        read_telemetry(bad)
    assert main(["telemetry", str(tmp_path / "none.mcap")]) == 2
    assert "does not exist" in capsys.readouterr().err
