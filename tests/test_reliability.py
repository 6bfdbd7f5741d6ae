"""The store, the CLI and sweeps under damage, races and bad input (docs/RUNS.md says what
is guaranteed). Each test reproduces a failure of the suite before these guarantees."""

import json
import os
from pathlib import Path
import shutil
import signal
import sqlite3
import subprocess
import sys
import time

import numpy as np
import pytest

from suite.cli import main
from suite.store import RunSpec, RunStore

SPEC = dict(settings={"gain": 0.4}, frames=40, telemetry_every=0)


def aobench(*args, **kw):
    return subprocess.run([sys.executable, "-m", "suite.cli", *args], capture_output=True, text=True, **kw)


# -- the run store under damage ------------------------------------------------------------
@pytest.fixture
def store_with_a_run(tmp_path):
    store = RunStore(tmp_path / "store")
    run = store.get(RunSpec("mag0", "integrator", "ci", 0, **SPEC), progress=False)
    return store, run


@pytest.mark.parametrize("damage", ["stray folder", "truncated summary", "garbage summary", "no frames"])
def test_a_damaged_or_stray_folder_is_skipped_listed_and_never_served(store_with_a_run, damage, capsys):
    store, run = store_with_a_run
    if damage == "stray folder":
        (store.root / "notes").mkdir()
        bad = "notes"
    else:
        victim = store.get(RunSpec("mag0", "integrator", "ci", 1, **SPEC), progress=False)
        bad = victim.key
        if damage == "truncated summary":
            text = (victim.path / "summary.json").read_text()
            (victim.path / "summary.json").write_text(text[: len(text) // 2])
        elif damage == "garbage summary":
            (victim.path / "summary.json").write_bytes(b"\x00\xff garbage")
        else:
            (victim.path / "frames.npz").unlink()
    reopened = RunStore(store.root)
    assert bad in reopened.damaged()
    assert [r["key"] for r in reopened.query()] == [run.key]  # the good run is still listed
    assert main(["runs", "--store", str(store.root)]) == 0
    assert bad in capsys.readouterr().err
    if damage != "stray folder":  # asking for the damaged run computes it again: never "reused"
        again = reopened.get(RunSpec("mag0", "integrator", "ci", 1, **SPEC), progress=False)
        assert not again.reused and again.key == bad and not reopened.damaged()


def test_a_corrupt_index_is_rebuilt_from_the_run_folders(store_with_a_run, capsys):
    store, run = store_with_a_run
    (store.root / "index.sqlite").write_bytes(b"SQLite format 3\x00" + os.urandom(600))
    reopened = RunStore(store.root)
    assert [r["key"] for r in reopened.query()] == [run.key]
    assert "rebuilding it from the run folders" in capsys.readouterr().err
    with sqlite3.connect(store.root / "index.sqlite") as con:
        assert con.execute("SELECT count(*) FROM runs").fetchone()[0] == 1


def test_two_processes_asking_for_one_run_compute_it_once(tmp_path):
    args = ["run", "mag0", "integrator", "--set", "controller.gain=0.4", "--frames", "300", "--store",
            str(tmp_path), "--json", "--telemetry-every", "0"]
    procs = [subprocess.Popen([sys.executable, "-m", "suite.cli", *args], stdout=subprocess.PIPE, text=True)
             for _ in range(2)]
    outs = [json.loads(p.communicate(timeout=300)[0]) for p in procs]
    assert sorted(o["reused"] for o in outs) == [False, True]
    assert outs[0]["key"] == outs[1]["key"] and outs[0]["residual_rms_nm"] == outs[1]["residual_rms_nm"]
    assert len(RunStore(tmp_path).query()) == 1


def test_a_reader_never_sees_a_run_half_replaced(store_with_a_run):
    """One thread replaces a run again and again (``--force``) while another reads it: every
    read is whole (before the swap, every load of a run being replaced failed 0.5 % of the time)."""
    import threading
    store, run = store_with_a_run
    spec = RunSpec("mag0", "integrator", "ci", 0, **SPEC)
    stop, errors, reads = threading.Event(), [], [0]

    def replace():
        try:
            for _ in range(6):
                RunStore(store.root).get(spec, force=True, progress=False)
        except Exception as e:  # noqa: BLE001
            errors.append(e)
        stop.set()

    def read():
        reader = RunStore(store.root)
        while not stop.is_set():
            try:
                got = reader.load(run.key)
                assert got.frames["residual_rms_m"].shape == run.frames["residual_rms_m"].shape
                reads[0] += 1
            except Exception as e:  # noqa: BLE001
                errors.append(e)
                return

    threads = [threading.Thread(target=replace), threading.Thread(target=read)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=300)
    assert not errors, errors
    assert reads[0] > 10


def test_run_and_sweep_store_bit_identical_arrays_for_one_key(tmp_path):
    """Whatever OMP_NUM_THREADS and the number of workers, a key holds one set of numbers."""
    a = aobench("run", "mag9", "integrator", "--set", "controller.gain=0.4", "--frames", "200", "--store",
                str(tmp_path / "run"), "--json", env={**os.environ, "OMP_NUM_THREADS": "2"})
    b = aobench("sweep", "--scenarios", "mag9", "--controllers", "integrator", "--set", "controller.gain=0.4",
                "--frames", "200", "--jobs", "2", "--store", str(tmp_path / "sweep"), "--json")
    assert a.returncode == 0 and b.returncode == 0, a.stderr + b.stderr
    key = json.loads(a.stdout)["key"]
    fa, fb = RunStore(tmp_path / "run").load(key).frames, RunStore(tmp_path / "sweep").load(key).frames
    for column in ("residual_rms_m", "open_loop_rms_m", "reward", "command"):
        assert np.array_equal(fa[column], fb[column]), column


def test_a_plugin_controllers_source_is_part_of_the_key(tmp_path, monkeypatch):
    """Wherever the plugin lives (here: a module outside controllers/), editing it changes the key."""
    import importlib
    from controllers import base
    from suite.version import controller_source
    src = tmp_path / "myplugin.py"
    body = ("from dataclasses import dataclass\nfrom controllers.integrator import Integrator\n"
            "class Mine(Integrator):\n    name = 'mine-{}'\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    hashes = []
    for version in (1, 2):
        src.write_text(body.format(version))
        sys.modules.pop("myplugin", None)
        cls = importlib.import_module("myplugin").Mine
        monkeypatch.setitem(base._REGISTRY, cls.name, cls)
        hashes.append(controller_source(cls))
    assert hashes[0] != hashes[1] and "in-tree" not in hashes


def test_scenario_files_are_not_in_the_code_version_and_a_broken_one_breaks_only_itself(tmp_path, monkeypatch,
                                                                                       capsys):
    import scenarios
    from suite.version import _files
    assert not [p for p in _files() if p.suffix == ".toml"]  # the key holds the resolved scenario instead
    copy = tmp_path / "scenarios"
    shutil.copytree(scenarios.HERE, copy, ignore=shutil.ignore_patterns("*.py", "__pycache__"))
    (copy / "broken.toml").write_text("[plant.wfs]\nmagnitude = 'bright'\n")
    monkeypatch.setattr(scenarios, "HERE", copy)
    assert main(["scenarios", "--json"]) == 0
    out = capsys.readouterr()
    assert {s["name"] for s in json.loads(out.out)} == {"mag0", "mag9", "mag10", "mag0-mr14", "mag0-mr28"}
    assert "scenario 'broken' is skipped: plant.wfs.magnitude: expected a number" in out.err


# -- sweeps ----------------------------------------------------------------------------------
def test_ctrl_c_stops_a_sweep_at_once_and_keeps_the_finished_runs(tmp_path):
    cmd = [sys.executable, "-m", "suite.cli", "sweep", "--scenarios", "mag0", "--controllers", "integrator",
           "--seeds", "0-7", "--frames", "300", "--set", "controller.gain=0.4", "--jobs", "1", "--store", str(tmp_path)]
    # SIGINT as at a terminal: a test session started in the background inherits it ignored
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    runs = lambda: [d for d in tmp_path.iterdir() if d.is_dir() and not d.name.startswith(".")]  # noqa: E731
    deadline = time.time() + 180
    while time.time() < deadline and not runs():
        time.sleep(0.05)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130 and "Traceback" not in err
    done = len(runs())
    time.sleep(3)
    assert 1 <= len(runs()) == done < 8  # nothing started after Ctrl-C, the finished ones stayed
    assert not RunStore(tmp_path).damaged()


# -- bad input: one line, exit 2, the store unchanged ---------------------------------------
def _bad_inputs(tmp: Path) -> list[list[str]]:
    (tmp / "a-file").write_text("x")
    (tmp / "latin1.toml").write_bytes("description = 'caf\xe9'\n".encode("latin-1"))
    (tmp / "truncated.mcap").write_bytes(b"\x89MCAP0\r\n" + b"\x01" * 40)
    (tmp / "garbage.mcap").write_bytes(os.urandom(300))
    (tmp / "empty.mcap").write_bytes(b"")
    readonly = tmp / "readonly"
    readonly.mkdir()
    readonly.chmod(0o500)
    run = ["run", "mag0", "integrator", "--no-store", "--frames", "5"]
    s = lambda *kv: [x for k in kv for x in ("--set", k)]  # noqa: E731
    return [
        # controller settings
        run + s("controller.gain=nan"), run + s("controller.gain=inf"), run + s("controller.gain=-inf"),
        run + s("controller.gain=abc"), run + s("controller.gain=-0.5"), run + s("controller.gain=[0.3, 'x']"),
        run + s("controller.gian=0.3"), run + s("controller.gain=true"),
        ["run", "mag0", "theoretical", "--no-store", "--frames", "5", "--set", "controller.max_iterations=0"],
        ["run", "mag0", "theoretical", "--no-store", "--frames", "5", "--set", "controller.max_iterations=2.5"],
        ["run", "mag0", "theoretical", "--no-store", "--frames", "5", "--set", "controller.tolerance=nan"],
        ["run", "mag0", "lqg", "--no-store", "--frames", "5", "--set", "controller.radius=1.5"],
        ["run", "mag0", "lqg", "--no-store", "--frames", "5", "--set", "controller.ar_lags=\"ten\""],
        ["run", "mag0", "eof", "--no-store", "--frames", "5", "--set", "controller.reg_grid=[]"],
        ["run", "mag0", "eof", "--no-store", "--frames", "5", "--set", "controller.heldout_fraction=2"],
        ["run", "mag0", "pets", "--no-store", "--frames", "5", "--set", "controller.iterations=\"ten\""],
        ["run", "mag0", "pets", "--no-store", "--frames", "5", "--set", "controller.initial_mean=\"last\""],
        ["run", "mag0", "pets", "--no-store", "--frames", "5", "--set", "controller.learning_rate=0"],
        ["run", "mag0", "pets", "--no-store", "--frames", "5", "--set", "controller.compile=1"],
        # scenario keys
        run + s("plant.wfs.magnitude=nan"), run + s("plant.wfs.magnitude=99"), run + s("plant.wfs.magnitud=9"),
        run + s("plant.atmosphere.r0_m=-0.1"), run + s("plant.atmosphere.r0_m=\"big\""),
        run + s("plant.atmosphere.layers.7.speed_m_s=3"), run + s("plant.atmosphere.layers.0.speed_m_s=-3"),
        run + s("plant.atmosphere.layers=[]"), run + s("plant.telescope.n_subapertures=1.5"),
        run + s("plant.delay_frames=7"), run + s("plant.wfs.photon_noise=2"), run + s("protocol.frames=\"many\""),
        run + s("protocol.tune_gains=[]"), run + s("protocol.seed=-4"), run + s("calibration.n_modes=-1"),
        run + s("name=\"../../x\""), run + s("profile=\"paper\""), run + s("noequals"), run + s("=3"),
        run + s("controllers=3"),
        # names, numbers, flags
        ["run", "mag5", "integrator"], ["run", "mag0", "pid"], ["run", "mag0", "integrator", "--profile", "huge"],
        ["run", "mag0", "integrator", "--seed", "-1"], ["run", "mag0", "integrator", "--seed", str(2 ** 63)],
        ["run", "mag0", "integrator", "--frames", "0"], ["run", "mag0", "integrator", "--frames", "-3"],
        ["run", "mag0", "integrator", "--frames", str(10 ** 13)], ["run", "mag0", "integrator", "--threads", "0"],
        ["run", "mag0", "integrator", "--telemetry-every", "-1"], ["run", "mag0", "integrator", "--device", "tpu"],
        ["tune", "mag0", "theoretical"], ["tune", "mag0", "integrator", "--set", "name=\"../../x\""],
        # stores
        ["runs", "--store", str(tmp / "a-file")], ["runs", "--store", ""],
        *([["runs", "--store", str(readonly / "s")], ["runs", "--store", str(readonly)]]
          if os.geteuid() != 0 else []),  # root writes anywhere
        # sweeps
        ["sweep", "--scenarios", "", "--controllers", "integrator"],
        ["sweep", "--scenarios", "mag0", "--controllers", ","], ["sweep", "--scenarios", "mag0", "--controllers",
                                                                 "integrator", "--seeds", "x-y"],
        ["sweep", "--scenarios", "mag0", "--controllers", "integrator", "--seeds", "-5"],
        ["sweep", "--scenarios", "mag0", "--controllers", "integrator", "--jobs", "0"],
        ["sweep", "--scenarios", "mag0", "--controllers", "integrator", "--backend", "spark"],
        ["sweep", "--scenarios", "mag0", "--controllers", "integrator", "--set", "controller.gain=nan"],
        ["sweep", "--scenarios", "mag0,mag5", "--controllers", "integrator"],
        # telemetry files
        ["telemetry", str(tmp / "truncated.mcap")], ["telemetry", str(tmp / "garbage.mcap")],
        ["telemetry", str(tmp / "empty.mcap")], ["telemetry", str(tmp / "missing.mcap")],
        ["telemetry", str(tmp / "a-file")],
        # reports
        ["report", "tables", "--skip", "pets"], ["report", "regress-runs", "--controllers", "pid"],
        # a scenario file that is not UTF-8 (loaded through the Python API below too)
    ]


def test_at_least_sixty_bad_inputs_are_one_line_errors_with_exit_2_and_leave_the_store_alone(
        tmp_path, capsys, monkeypatch):
    store = tmp_path / "store"
    RunStore(store)
    monkeypatch.setenv("AOBENCH_STORE", str(store))
    before = sorted(p.relative_to(store).as_posix() for p in store.rglob("*"))
    cases = _bad_inputs(tmp_path)
    assert len(cases) >= 60
    problems = []
    for argv in cases:
        try:
            rc = main(argv)
        except SystemExit as e:  # argparse's own usage errors exit 2 too
            rc = e.code
        err = capsys.readouterr().err.strip().splitlines()
        usage = err and err[0].startswith("usage:")
        lines = err[-1:] if usage else err
        if rc != 2 or len(lines) != 1 or "Traceback" in "".join(err):
            problems.append(f"{argv}: rc {rc}, stderr {err}")
    (tmp_path / "readonly").chmod(0o700)
    assert not problems, "\n".join(problems)
    assert sorted(p.relative_to(store).as_posix() for p in store.rglob("*")) == before


def test_a_non_utf8_scenario_file_is_a_one_line_error(tmp_path):
    from scenarios import load_scenario
    from suite.errors import ConfigError
    f = tmp_path / "latin1.toml"
    f.write_bytes("description = 'caf\xe9'\n".encode("latin-1"))
    with pytest.raises(ConfigError, match="latin1.toml: not valid TOML"):
        load_scenario("latin1", "ci", path=f)


def test_json_output_has_no_nan_or_infinity(capsys):
    from suite.cli import _print
    _print({"strehl_h": float("nan"), "x": [1.0, float("inf")], "stable": False}, True)
    out = capsys.readouterr().out
    assert json.loads(out) == {"strehl_h": None, "x": [1.0, None], "stable": False}
    assert "NaN" not in out and "Infinity" not in out


def test_a_closed_pipe_ends_the_cli_without_a_traceback():
    p = subprocess.Popen([sys.executable, "-m", "suite.cli", "controllers", "--json"], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    p.stdout.read(10)
    p.stdout.close()
    err = p.stderr.read().decode()
    p.wait(timeout=60)
    assert "Traceback" not in err and "BrokenPipeError" not in err


def test_n_modes_above_the_basis_is_an_error_not_a_silent_clamp(tmp_path, monkeypatch):
    from scenarios import load_scenario
    from suite.calibration import calibrate
    from suite.errors import ConfigError
    monkeypatch.setenv("AOBENCH_CACHE", str(tmp_path))
    with pytest.raises(ConfigError, match=r"calibration.n_modes = 500: this plant's KL basis has 68 modes"):
        calibrate(load_scenario("mag0", "ci", ["calibration.n_modes=500"]))


def test_damaged_calibration_and_tuning_caches_are_recomputed_with_a_warning(tmp_path, monkeypatch, capsys):
    from scenarios import load_scenario
    from suite.calibration import cache_dir, calibrate, calibration_key
    from suite.tuning import tuned_value, tuning_key
    monkeypatch.setenv("AOBENCH_CACHE", str(tmp_path))
    s = load_scenario("mag0", "ci", ["protocol.tune_frames=100"])
    good = calibrate(s)
    path = cache_dir() / "calibration" / f"{calibration_key(s)}.npz"
    path.write_bytes(path.read_bytes()[:500])
    again = calibrate(s)
    assert "calibration cache" in capsys.readouterr().err
    assert np.array_equal(again.reconstructor, good.reconstructor)
    tuned = tuned_value(s, "integrator", progress=False)
    tpath = cache_dir() / "tuning" / f"mag0-ci-integrator-{tuning_key(s, 'integrator')}.json"
    tpath.write_text(json.dumps({**tuned, "best": 7.5}))
    assert tuned_value(s, "integrator", progress=False)["best"] == tuned["best"]
    assert "tuning cache" in capsys.readouterr().err


# -- extreme but legal physics ---------------------------------------------------------------
@pytest.mark.parametrize("magnitude", [10, 12])
def test_a_plain_centre_of_gravity_does_not_blow_up_at_low_flux(magnitude):
    """Without a threshold, read noise makes pixels negative and a lenslet's total can fall
    to or below zero: those lenslets give no slope that frame (counted in the summary).
    Before, the loop diverged at mag 10 (5.6 µm rms) and reached 4.3 µm at mag 12."""
    from scenarios import load_scenario
    from suite.runner import run
    s = load_scenario("mag10", "ci", [f"plant.wfs.magnitude={magnitude}", "plant.wfs.threshold_sigma=0"])
    r = run(s, "integrator", settings={"gain": 0.7}, progress=False).summary
    assert r["wfs_dropped_fraction"] > 0
    if magnitude == 10:
        assert r["stable"] and r["strehl_h"] > 0.4
    else:  # next to no light: the loop is as good as open, but does not run away
        assert r["residual_rms_nm"] < 1.2 * r["open_loop_rms_nm"]


def test_tuning_a_plain_centre_of_gravity_at_mag10_finds_a_stable_gain():
    from scenarios import load_scenario
    from suite.tuning import tune
    t = tune(load_scenario("mag10", "ci", ["plant.wfs.threshold_sigma=0"]), "integrator", progress=False)
    assert any(t["stable"]) and t["stable"][t["grid"].index(t["best"])]


# -- the compiled kernel ---------------------------------------------------------------------
def test_a_planted_kernel_is_refused_and_the_kernel_folder_is_private(tmp_path, monkeypatch):
    import functools
    from controllers.pets import cpu_kernel
    if cpu_kernel.compiler() is None:
        pytest.skip("no C++ compiler")
    monkeypatch.setenv("AOBENCH_CACHE", str(tmp_path))
    monkeypatch.setattr(cpu_kernel, "library", functools.cache(cpu_kernel.library.__wrapped__))
    path = cpu_kernel.kernel_path(cpu_kernel.compiler(), 8, True, True)
    path.parent.mkdir(parents=True, mode=0o700)
    path.write_bytes(b"\x7fELF planted")  # never loaded: refused before dlopen
    with pytest.raises(cpu_kernel.KernelUnavailable, match="refusing to load .*not the kernel this suite built"):
        cpu_kernel.library(8, True, True)
    path.unlink()
    cpu_kernel.library(8, True, True)  # built here, recorded, loaded
    assert path.parent.stat().st_mode & 0o077 == 0
    tampered = path.with_name("tampered.so")  # a new file moved over it: the loaded one stays mapped
    tampered.write_bytes(path.read_bytes() + b"\x00")
    os.replace(tampered, path)
    cpu_kernel.library.cache_clear()
    with pytest.raises(cpu_kernel.KernelUnavailable, match="refusing to load"):
        cpu_kernel.library(8, True, True)
