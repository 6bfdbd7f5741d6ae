"""MCAP telemetry: what is written reads back exactly."""

import datetime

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
    meta = t["metadata"]
    assert {k: meta[k] for k in ("scenario", "seed", "telemetry_format")} == {"scenario": "mag0", "seed": 3,
                                                                              "telemetry_format": 2}
    assert meta["start_utc"].startswith(str(datetime.date.today().year)) and meta["start_ns"] > 0


def test_each_schema_is_written_once_and_arrays_are_protobuf_floats(tmp_path):
    from mcap.reader import make_reader
    w = TelemetryWriter(tmp_path / "t.mcap", 500.0)
    w.frame(0, np.zeros((1, 4), np.float32), np.zeros((1, 3), np.float32), [1e-7], [0.9], 1e-4, [-1.0])
    w.close()
    with open(tmp_path / "t.mcap", "rb") as f:
        summary = make_reader(f).get_summary()
    names = sorted(s.name for s in summary.schemas.values())
    assert names == ["aobench.Array", "aobench.Event", "aobench.Metrics"]
    encodings = {c.topic: c.message_encoding for c in summary.channels.values()}
    assert encodings["/wfs/slopes"] == encodings["/dm/command"] == "protobuf" and encodings["/loop/metrics"] == "json"
    from mcap.records import DataEnd, Schema
    from mcap.stream_reader import StreamReader
    with open(tmp_path / "t.mcap", "rb") as f:
        records = list(StreamReader(f).records)
    data_section = records[:next(i for i, r in enumerate(records) if isinstance(r, DataEnd))]
    assert sorted(r.name for r in data_section if isinstance(r, Schema)) == names  # each once
    start = w.start_ns
    with open(tmp_path / "t.mcap", "rb") as f:
        times = [m.log_time for _, _, m in make_reader(f).iter_messages()]
    assert min(times) == start  # frame 0 logs at the run's wall-clock start


def _write_format_1(path, slopes, command):
    """A telemetry file as aobench wrote it before format 2: JSON arrays of base64 float32 bytes."""
    import base64
    import json
    from mcap.writer import Writer
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="", library="aobench")
        sid = w.register_schema("aobench.Array", "jsonschema", b"{}")
        channels = {t: w.register_channel(t, "json", sid) for t in ("/wfs/slopes", "/dm/command", "/loop/metrics")}
        for frame, (s, c) in enumerate(zip(slopes, command)):
            for topic, a, unit in (("/wfs/slopes", s, "px"), ("/dm/command", c, "m")):
                msg = {"frame": frame, "unit": unit, "dtype": "<f4", "shape": list(a.shape),
                       "data": base64.b64encode(a.astype("<f4").tobytes()).decode()}
                w.add_message(channels[topic], frame, json.dumps(msg).encode(), frame)
            w.add_message(channels["/loop/metrics"], frame, json.dumps(
                {"frame": frame, "residual_rms_nm": [100.0], "strehl_h": [0.8], "latency_ms": 0.1,
                 "reward": [-1.0]}).encode(), frame)
        w.add_metadata("aobench", {"scenario": json.dumps("mag0"), "controller": json.dumps("integrator")})
        w.finish()


def test_files_of_format_1_still_read(tmp_path):
    rng = np.random.default_rng(1)
    slopes, command = rng.normal(size=(3, 1, 8)).astype(np.float32), rng.normal(size=(3, 1, 5)).astype(np.float32)
    _write_format_1(tmp_path / "old.mcap", slopes, command)
    t = read_telemetry(tmp_path / "old.mcap")
    assert np.array_equal(t["slopes"], slopes) and np.array_equal(t["command"], command)
    s = telemetry_summary(tmp_path / "old.mcap")
    assert s["telemetry_format"] == 1 and s["frames"] == [0, 2] and s["start_utc"] is None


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


def test_the_typescript_reader_foxglove_uses_reads_every_message(tmp_path):
    """@mcap/core, installed from npm in this test's folder, reads a run's file, and decodes a
    command from the file's own protobuf schema as Foxglove does (protobufjs)."""
    import json
    import shutil
    import subprocess
    from pathlib import Path
    if shutil.which("node") is None or shutil.which("npm") is None:
        pytest.skip("node and npm are not installed: the TypeScript MCAP reader cannot run here")
    install = subprocess.run(["npm", "install", "--silent", "--no-audit", "--no-fund", "--prefix", str(tmp_path),
                              "@mcap/core@2", "fzstd@0.1", "protobufjs@7"],
                             capture_output=True, text=True, timeout=300)
    if install.returncode != 0:
        pytest.skip(f"npm could not install @mcap/core (no registry access?): {install.stderr.strip()[-300:]}")
    shutil.copy(Path(__file__).parent / "js" / "read_mcap.js", tmp_path)
    spec = RunSpec("mag0", "integrator", "ci", settings={"gain": 0.4}, frames=20, telemetry_every=2)
    path = RunStore(tmp_path / "store").get(spec, progress=False).telemetry_path
    out = subprocess.run(["node", str(tmp_path / "read_mcap.js"), str(path)], capture_output=True, text=True,
                         timeout=120, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    js = json.loads(out.stdout)
    t = read_telemetry(path)
    assert js["counts"] == {"/wfs/slopes": len(t["slopes_frame"]), "/dm/command": len(t["command_frame"]),
                            "/loop/metrics": len(t["metrics_frame"]), "/loop/events": len(t["events"])}
    assert sorted(js["schemas"]) == [["aobench.Array", "protobuf"], ["aobench.Event", "jsonschema"],
                                     ["aobench.Metrics", "jsonschema"]]
    assert js["metrics"]["residual_rms_nm"] == list(t["residual_rms_nm"][0])
    assert js["command"]["shape"] == list(t["command"].shape[1:])
    assert np.array_equal(np.float32(js["command"]["data"]), t["command"][0].ravel())
    assert js["metadata"] == ["aobench"]


def test_the_foxglove_layout_plots_fields_the_telemetry_has():
    import json
    import re
    from pathlib import Path
    from suite.telemetry import _METRICS, _array_type
    layout = json.loads((Path(__file__).parent.parent / "docs" / "foxglove-layout.json").read_text())
    fields = {"/loop/metrics": set(_METRICS["properties"]),
              "/wfs/slopes": {f.name for f in _array_type()[0].DESCRIPTOR.fields}}
    paths = [p["value"] for panel in layout["configById"].values() for p in panel["paths"]]
    assert len(paths) >= 5
    for path in paths:
        topic, field = re.fullmatch(r"(/[a-z/]+)\.([a-z_]+)\[\d+\]", path).groups()
        assert field in fields[topic], path
    panels = set(layout["configById"])
    assert set(re.findall(r"Plot![a-z]+", json.dumps(layout["layout"]))) == panels


def test_a_folder_is_not_a_telemetry_file(tmp_path):
    with pytest.raises(AobenchError, match="is a folder: give a run's telemetry.mcap"):
        read_telemetry(tmp_path)
