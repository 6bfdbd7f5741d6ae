"""Sweeps: resumable after SIGKILL, failures isolated, Dask gives the local results."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from suite.errors import AobenchError
from suite.store import RunSpec, RunStore
from suite.sweep import expand, parse_seeds, sweep
from suite.telemetry import read_telemetry

FAST = {"settings": {"gain": 0.4}, "frames": 60}


def test_parse_seeds():
    assert parse_seeds("0-4") == [0, 1, 2, 3, 4] and parse_seeds("3,1,1") == [1, 3] and parse_seeds("7") == [7]
    with pytest.raises(AobenchError, match="expected a range like 0-4"):
        parse_seeds("a-b")


def test_bad_names_fail_before_anything_runs(tmp_path):
    with pytest.raises(AobenchError, match="unknown scenario 'mag5'"):
        expand(["mag5"], ["integrator"], [0])
    with pytest.raises(AobenchError, match="unknown backend 'spark'; valid choices: local, dask"):
        sweep(expand(["mag0"], ["integrator"], [0], **FAST), tmp_path, backend="spark")


def test_a_failed_run_is_reported_and_the_others_finish(tmp_path):
    specs = [RunSpec("mag0", "integrator", "ci", 0, **FAST),
             RunSpec("mag0", "integrator", "ci", 0, settings={"gain": 0.4, "nonsense": 1}, frames=60)]
    rep = sweep(specs, tmp_path, jobs=2, progress=False)
    assert len(rep.done) == 1 and len(rep.failed) == 1
    assert "unknown setting 'nonsense'" in rep.failed[0][1]
    again = sweep(specs[:1], tmp_path, jobs=1, progress=False)
    assert again.reused == [specs[0].label()] and not again.done


def _complete(run) -> bool:
    json.loads((run.path / "summary.json").read_text())
    assert run.frames["residual_rms_m"].shape[1] == 160
    read_telemetry(run.telemetry_path)
    return True


def test_a_sweep_killed_mid_way_finishes_on_restart(tmp_path):
    cmd = [sys.executable, "-m", "suite.cli", "sweep", "--scenarios", "mag0", "--controllers", "integrator",
           "--seeds", "0-5", "--frames", "60", "--set", "controller.gain=0.4", "--jobs", "2",
           "--store", str(tmp_path), "--json"]
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.time() + 240
    while time.time() < deadline and len([d for d in tmp_path.iterdir() if d.is_dir() and d.name[0] != "."]) < 2:
        time.sleep(0.2)
    os.killpg(p.pid, signal.SIGKILL)  # the CLI and its pool workers, mid-way
    p.wait()
    done_before = {d.name for d in tmp_path.iterdir() if d.is_dir() and d.name[0] != "."}
    assert 2 <= len(done_before) < 6, "the sweep was not interrupted mid-way"
    out = subprocess.run(cmd, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout)
    assert summary["reused"] == len(done_before) and summary["computed"] == 6 - len(done_before)
    store = RunStore(tmp_path)
    folders = sorted(d.name for d in tmp_path.iterdir() if d.is_dir())
    rows = store.query()
    assert folders == sorted(r["key"] for r in rows) and len(rows) == 6  # no temporaries, none twice
    assert sorted(r["seed"] for r in rows) == list(range(6))
    assert all(_complete(store.load(r["key"])) for r in rows)


def test_the_dask_backend_gives_the_local_results(tmp_path):
    pytest.importorskip("distributed")
    specs = expand(["mag0"], ["integrator"], [0, 1], **FAST) + expand(["mag0"], ["theoretical"], [0, 1], frames=60)
    local = sweep(specs, tmp_path / "local", jobs=2, progress=False)
    dask = sweep(specs, tmp_path / "dask", jobs=2, backend="dask", progress=False)
    assert not local.failed and not dask.failed and len(dask.done) == 4
    a, b = RunStore(tmp_path / "local"), RunStore(tmp_path / "dask")
    for sp in specs:
        ra, rb = a.load(sp.key()), b.load(sp.key())
        assert ra.summary["strehl_h"] == rb.summary["strehl_h"]
        assert np.array_equal(ra.frames["residual_rms_m"], rb.frames["residual_rms_m"])
