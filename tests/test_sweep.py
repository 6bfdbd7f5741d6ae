"""Sweeps: resumable after SIGKILL, failures isolated, Dask gives the local results."""

import json
from pathlib import Path
import random
import shutil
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


def test_a_run_starts_once_its_own_tunings_are_done(tmp_path, monkeypatch):
    """With one job the sweep interleaves: mag0's tuning, mag0's run, mag9's tuning, mag9's
    run (not every tuning first), so a long sweep stores runs from its first tunings on."""
    monkeypatch.setenv("AOBENCH_CACHE", str(tmp_path / "cache"))  # nothing tuned yet
    specs = expand(["mag0", "mag9"], ["integrator"], [0], frames=60)  # gain 0: tuned per scenario
    rep = sweep(specs, tmp_path / "store", jobs=1, progress=False)
    assert not rep.failed and len(rep.done) == 2
    tuned = {f.name.split("-ci-")[0]: f.stat().st_mtime for f in (tmp_path / "cache" / "tuning").glob("*.json")}
    created = {r["scenario"]: r["created"] for r in RunStore(tmp_path / "store").query()}
    assert tuned["mag0"] < created["mag0"] < tuned["mag9"] < created["mag9"]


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
    folders = sorted(d.name for d in tmp_path.iterdir() if d.is_dir() and d.name != ".locks")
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


def _children(pid: int) -> list[int]:
    out = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True).stdout.split()
    return [int(x) for x in out]


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"


@pytest.mark.skipif(not Path("/proc").is_dir() or shutil.which("pgrep") is None, reason="needs /proc and pgrep")
def test_a_killed_worker_costs_its_run_a_killed_sweep_leaves_no_worker_and_a_rerun_completes(tmp_path):
    """SIGKILL one worker of a sweep: only its run fails, the others finish. SIGKILL the
    sweep's own process (not its group): its workers die with it. The rerun then completes
    the sweep: no run lost, none twice, every array equal to an uninterrupted sweep's."""
    rng = random.Random(0)
    cmd = [sys.executable, "-m", "suite.cli", "sweep", "--scenarios", "mag0", "--controllers", "integrator",
           "--seeds", "0-5", "--frames", "300", "--set", "controller.gain=0.4", "--jobs", "2", "--json"]
    store_dir = tmp_path / "store"
    p = subprocess.Popen(cmd + ["--store", str(store_dir)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while time.time() < deadline and not _children(p.pid):
        time.sleep(0.05)
    time.sleep(rng.uniform(0.5, 3.0))
    victim = [c for c in _children(p.pid) if "spawn_main" in Path(f"/proc/{c}/cmdline").read_text()]
    assert victim, "no worker to kill"
    os.kill(victim[0], signal.SIGKILL)
    out, err = p.communicate(timeout=600)
    assert p.returncode == 2 and "the worker died" in out + err
    first = json.loads(out)
    assert len(first["failed"]) == 1 and first["computed"] == 5

    # the sweep's own process killed: no worker outlives it
    p = subprocess.Popen(cmd + ["--store", str(store_dir), "--force"], stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while time.time() < deadline and len([c for c in _children(p.pid)
                                          if "spawn_main" in Path(f"/proc/{c}/cmdline").read_text()]) < 2:
        time.sleep(0.05)
    time.sleep(rng.uniform(0.2, 2.0))
    workers = _children(p.pid)
    os.kill(p.pid, signal.SIGKILL)
    p.wait()
    deadline = time.time() + 20
    while time.time() < deadline and any(_alive(w) for w in workers):
        time.sleep(0.1)
    assert not any(_alive(w) for w in workers), "workers outlived the sweep"

    again = subprocess.run(cmd + ["--store", str(store_dir)], capture_output=True, text=True)
    assert again.returncode == 0, again.stderr
    clean = subprocess.run(cmd + ["--store", str(tmp_path / "clean")], capture_output=True, text=True)
    assert clean.returncode == 0, clean.stderr
    a, b = RunStore(store_dir), RunStore(tmp_path / "clean")
    rows = a.query()
    assert len(rows) == 6 and sorted(r["seed"] for r in rows) == list(range(6)) and not a.damaged()
    assert {r["key"] for r in rows} == {r["key"] for r in b.query()}
    for r in rows:
        fa, fb = a.load(r["key"]).frames, b.load(r["key"]).frames
        assert all(np.array_equal(fa[k], fb[k]) for k in ("residual_rms_m", "open_loop_rms_m", "reward", "command"))
