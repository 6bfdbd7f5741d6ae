"""The run store: computed once, recomputed on --force, atomic, indexed."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
import torch

import suite.runner
from suite.errors import AobenchError
from suite.host import widest_isa
from suite.store import RunSpec, RunStore

SPEC = RunSpec("mag0", "integrator", "ci", seed=0, settings={"gain": 0.4}, frames=60)


@pytest.fixture
def counted(monkeypatch):
    """Counts the runner's calls (the store imports it at call time)."""
    calls = []
    real = suite.runner.run

    def run(*args, **kw):
        calls.append(args)
        return real(*args, **kw)

    monkeypatch.setattr(suite.runner, "run", run)
    return calls


def test_the_same_run_twice_computes_once_and_force_recomputes(tmp_path, counted):
    store = RunStore(tmp_path)
    first = store.get(SPEC, progress=False)
    again = store.get(SPEC, progress=False)
    assert len(counted) == 1 and again.summary == first.summary
    forced = store.get(SPEC, force=True, progress=False)
    assert len(counted) == 2 and forced.key == first.key
    assert [r["key"] for r in store.query()] == [first.key]


def test_the_key_follows_what_changes_the_run():
    keys = {SPEC.key(), RunSpec("mag0", "integrator", "ci", seed=1, settings={"gain": 0.4}, frames=60).key(),
            RunSpec("mag0", "integrator", "ci", seed=0, settings={"gain": 0.5}, frames=60).key(),
            RunSpec("mag9", "integrator", "ci", seed=0, settings={"gain": 0.4}, frames=60).key(),
            RunSpec("mag0", "integrator", "ci", seed=0, settings={"gain": 0.4}, frames=61).key()}
    assert len(keys) == 5
    assert SPEC.key() == RunSpec("mag0", "integrator", "ci", 0, (), {"gain": 0.4}, 60).key()


def test_a_run_folder_holds_every_part(tmp_path):
    r = RunStore(tmp_path).get(SPEC, progress=False)
    names = {p.name for p in r.path.iterdir()}
    assert names == {"config.json", "summary.json", "frames.npz", "learning.json", "contrast.npy", "telemetry.mcap"}
    total = 60 + 100  # evaluation + transient
    assert r.frames["residual_rms_m"].shape == (1, total) and r.frames["command"].shape == (total, 1, 1)
    assert r.config["seed"] == 0 and r.config["settings"] == {"gain": 0.4}
    # the Strehl in the summary is the Maréchal value of the stored per-frame residual
    rms = r.frames["residual_rms_m"][0, 100:]
    assert r.summary["strehl_h"] == pytest.approx(np.exp(-(2 * np.pi / 1.65e-6) ** 2 * np.mean(rms ** 2)), abs=1e-5)
    # the host it computed on, which the key leaves out (docs/RESULTS.md: the spread across instruction sets)
    host = r.summary["host"]
    assert host["threads"] == SPEC.threads and host["torch"] == torch.__version__ and host["numpy"] == np.__version__
    assert host["isa"] == widest_isa() and host["torch_isa"] == torch.backends.cpu.get_cpu_capability().lower()


def test_the_widest_isa_is_read_from_the_cpu_flags_and_torch_can_be_held_below_it(monkeypatch):
    import suite.host
    for flags, isa in (({"sse4_2", "avx", "avx2", "avx512f"}, "avx512"), ({"sse4_2", "avx", "avx2"}, "avx2"),
                       ({"sse4_2"}, "sse4.2")):
        monkeypatch.setattr(suite.host, "_cpuinfo", lambda flags=flags: ("a CPU", flags))
        assert widest_isa() == isa
    if widest_isa() in ("avx512", "avx2"):
        code = "from suite.host import host_facts; h = host_facts(1); print(h['torch_isa'], h['onednn_max_cpu_isa'])"
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                             env={**os.environ, "ATEN_CPU_CAPABILITY": "default", "ONEDNN_MAX_CPU_ISA": "SSE41"})
        assert out.stdout.split() == ["default", "SSE41"]


def test_a_failed_run_leaves_nothing(tmp_path, monkeypatch):
    def broken(*a, **k):
        raise RuntimeError("killed")
    monkeypatch.setattr(suite.runner, "run", broken)
    store = RunStore(tmp_path)
    with pytest.raises(RuntimeError):
        store.get(SPEC, progress=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == [".locks", "index.sqlite"] and store.query() == []


def test_the_index_follows_the_folders_and_dead_temporaries_go(tmp_path):
    from suite.store import _HOST
    store = RunStore(tmp_path)
    r = store.get(SPEC, progress=False)
    dead = tmp_path / f".tmp-{_HOST}-999999999-0123456789abcdef"
    dead.mkdir()
    (dead / "frames.npz").write_bytes(b"half a file")
    import shutil
    shutil.rmtree(r.path)
    store = RunStore(tmp_path)
    assert not dead.exists() and store.query() == []


def test_stored_threads_names_the_other_thread_counts_a_spec_is_stored_at(tmp_path):
    import dataclasses
    store = RunStore(tmp_path)
    store.get(dataclasses.replace(SPEC, threads=2), progress=False)
    store.get(RunSpec("mag0", "integrator", "ci", seed=1, settings={"gain": 0.4}, frames=60, threads=3), progress=False)
    assert store.stored_threads(SPEC) == [2]  # seed 1's 3-thread run is another spec
    assert store.stored_threads(dataclasses.replace(SPEC, threads=2)) == []
    store.get(SPEC, progress=False)
    assert store.stored_threads(dataclasses.replace(SPEC, threads=2)) == [1]


def test_runs_cli_lists_and_filters(tmp_path, capsys):
    from suite.cli import main
    RunStore(tmp_path).get(SPEC, progress=False)

    def runs(*args):
        capsys.readouterr()
        assert main(["runs", "--store", str(tmp_path), *args]) == 0
        return capsys.readouterr().out

    rows = json.loads(runs("--json"))
    assert [(r["scenario"], r["controller"], r["seed"]) for r in rows] == [("mag0", "integrator", 0)]
    assert json.loads(runs("--controller", "lqg", "--json")) == []
    assert "1 runs" in runs("--scenario", "mag0")


def test_load_of_a_missing_run_is_a_clear_error(tmp_path):
    with pytest.raises(AobenchError, match="no run deadbeef in the store"):
        RunStore(tmp_path).load("deadbeef")


def _interrupt_at(monkeypatch, frame):
    """The integrator's act raises KeyboardInterrupt (Ctrl-C) at ``frame``."""
    from controllers.integrator import Integrator
    real = Integrator.act

    def act(self, obs):
        if obs.frame == frame:
            raise KeyboardInterrupt
        return real(self, obs)

    monkeypatch.setattr(Integrator, "act", act)


def test_an_interrupted_run_stores_nothing_but_keeps_its_telemetry(tmp_path, monkeypatch):
    from suite.store import RunInterrupted
    from suite.telemetry import read_telemetry
    _interrupt_at(monkeypatch, 120)
    store = RunStore(tmp_path)
    with pytest.raises(RunInterrupted) as info:
        store.get(SPEC, progress=False)
    assert isinstance(info.value, KeyboardInterrupt)  # callers that stop on Ctrl-C still do
    assert info.value.kept == tmp_path / ".interrupted" / f"{SPEC.key()}.mcap"
    t = read_telemetry(info.value.kept)
    assert list(t["metrics_frame"]) == list(range(120)) and t["metadata"]["key"] == SPEC.key()
    assert not store.has(SPEC) and store.query() == []
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".tmp")]
    assert RunStore(tmp_path).query() == []  # reopened: the kept file is no run


def test_the_cli_says_where_an_interrupted_runs_telemetry_is(tmp_path, monkeypatch, capsys):
    from suite.cli import main
    _interrupt_at(monkeypatch, 30)
    rc = main(["run", "mag0", "integrator", "--frames", "60", "--set", "controller.gain=0.4",
               "--store", str(tmp_path), "--json"])
    kept = next((tmp_path / ".interrupted").glob("*.mcap"))
    assert rc == 130
    assert capsys.readouterr().err.strip() == f"aobench: interrupted; the run's telemetry so far: aobench telemetry {kept}"
