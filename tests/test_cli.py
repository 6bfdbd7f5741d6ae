"""The ``aobench`` command as a user runs it."""

import json
import os
import subprocess
import sys

import pytest

from scenarios import load_scenario
from suite.errors import ConfigError, UnknownNameError


def aobench(*args):
    return subprocess.run([sys.executable, "-m", "suite.cli", *args], capture_output=True, text=True)


def test_run_json_has_the_contract_fields():
    r = aobench("run", "mag0", "integrator", "--frames", "50", "--set", "controller.gain=0.4", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    for key in ("scenario", "profile", "controller", "seed", "frames", "strehl_h", "residual_rms_nm",
                "latency_ms_p50", "latency_ms_p99", "stable"):
        assert key in out
    assert out["frames"] == 50 and out["settings"]["gain"] == 0.4


def test_calibrate_json():
    out = json.loads(aobench("calibrate", "mag0", "--json").stdout)
    assert (out["n_actuators"], out["n_valid_subapertures"]) == (69, 52)
    assert out["n_modes"] > 0 and out["condition_number"] >= 1


def test_scenarios_lists_the_five_paper_scenarios():
    names = {s["name"] for s in json.loads(aobench("scenarios", "--json").stdout)}
    assert names == {"mag0", "mag9", "mag10", "mag0-mr14", "mag0-mr28"}


@pytest.mark.parametrize("args,message", [
    (("run", "mag5", "integrator"), "unknown scenario 'mag5'; valid choices: mag0, mag0-mr14"),
    (("run", "mag0", "pid"), "unknown controller 'pid'; valid choices: eof, integrator, lqg"),
    (("run", "mag0", "integrator", "--profile", "huge"), "unknown profile 'huge'; valid choices: ci, paper, quick"),
    (("run", "mag0", "integrator", "--set", "plant.atmosphere.r0_m=-0.1"), "plant.atmosphere.r0_m: must be > 0"),
    (("run", "mag0", "integrator", "--set", "plant.wfs.magnitud=9"), "unknown key 'plant.wfs.magnitud'; valid keys:"),
    (("run", "mag0", "integrator", "--set", "protocol.frames=\"many\""), "protocol.frames: expected an integer"),
    (("run", "mag0", "integrator", "--set", "controller.gian=0.3"), "unknown setting 'gian' for controller 'integrator'"),
    (("report", "tables", "--profile", "huge"), "unknown profile 'huge'; valid choices: ci, paper, quick"),
    (("scenarios", "--profile", "huge"), "unknown profile 'huge'; valid choices: ci, paper, quick"),
    (("runs", "--profile", "huge"), "unknown profile 'huge'; valid choices: ci, paper, quick"),
    (("report", "tables", "--skip", "pets"), "--controllers and --skip apply to regress-runs only"),
    (("report", "regress-runs", "--controllers", "pid"), "unknown controller 'pid'"),
])
def test_errors_are_one_line_without_traceback(args, message):
    r = aobench(*args)
    assert r.returncode == 2
    assert message in r.stderr
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("args,option", [(("report", "tables"), "--out"), (("report", "figures"), "--out"),
                                         (("report", "fig2"), "--out"), (("report", "realtime"), "--out"),
                                         (("report", "update-reference"), "--reference"), (("demo",), "--out")])
def test_an_output_folder_that_cannot_be_written_stops_before_any_run(tmp_path, args, option):
    a_file = tmp_path / "taken"
    a_file.write_text("")
    store = tmp_path / "store"
    for out, message in ((a_file, "is a file, not a folder"), (a_file / "sub", "cannot create the folder")):
        r = subprocess.run([sys.executable, "-m", "suite.cli", *args, option, str(out)], capture_output=True,
                           text=True, env={**os.environ, "AOBENCH_STORE": str(store)}, timeout=120)
        assert r.returncode == 2, r.stderr
        assert f"{option} {out}: {message}" in r.stderr
        assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not store.exists() or not any(store.iterdir())  # nothing ran


def test_bad_scenario_file(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text("[plant.telescope]\nn_subapertures = 'eight'\n")
    with pytest.raises(ConfigError, match="plant.telescope.n_subapertures: expected an integer"):
        load_scenario("bad", "ci", path=f)
    f.write_text("[plant\n")
    with pytest.raises(ConfigError, match="bad.toml: not valid TOML"):
        load_scenario("bad", "ci", path=f)
    with pytest.raises(UnknownNameError):
        load_scenario("nope", "ci")


def test_version_and_python_dash_m_suite():
    import suite
    for cmd in ([sys.executable, "-m", "suite", "--version"], [sys.executable, "-m", "suite.cli", "--version"]):
        r = subprocess.run(cmd, capture_output=True, text=True)
        assert r.returncode == 0 and r.stdout.strip() == f"aobench {suite.__version__}"
    from importlib import metadata
    assert suite.__version__ == metadata.version("aobench")


def test_run_a_scenario_file_outside_the_registry(tmp_path):
    site = tmp_path / "windy-site.toml"
    site.write_text('description = "r0 of 8 cm"\n[plant.atmosphere]\nr0_m = 0.08\n')
    base = ("--frames", "30", "--set", "controller.gain=0.4", "--json", "--store", str(tmp_path / "store"))
    r = aobench("run", "--scenario-file", str(site), "integrator", *base)
    assert r.returncode == 0, r.stderr
    out, ref = json.loads(r.stdout), json.loads(aobench("run", "mag0", "integrator", *base).stdout)
    assert out["scenario"] == "windy-site" and out["open_loop_rms_nm"] > 1.5 * ref["open_loop_rms_nm"]  # r0^(-5/6)
    copy = tmp_path / "elsewhere" / "windy-site.toml"
    copy.parent.mkdir()
    copy.write_text(site.read_text())
    again = json.loads(aobench("run", "--scenario-file", str(copy), "integrator", *base).stdout)
    assert again["reused"] and again["key"] == out["key"]  # the key holds the scenario, not the path
    for args, message in ((("run", "--scenario-file", str(tmp_path / "no.toml"), "integrator"), "no such file"),
                          (("run", "--scenario-file", str(site), "mag0", "integrator"), "give only the controller"),
                          (("run", "mag0"), "give a scenario and a controller")):
        r = aobench(*args)
        assert r.returncode == 2 and message in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_compare_prints_paired_differences_and_checks_its_arguments(tmp_path):
    store = ("--store", str(tmp_path / "store"))
    r = aobench("compare", "integrator", "theoretical", "--seeds", "0-1", "--json", *store)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert [row["controller"] for row in out["rows"]] == ["integrator", "theoretical"]
    (d,) = out["differences"]
    strehl = {row["controller"]: row["strehl_h"] for row in out["rows"]}
    assert d["n"] == 2 and d["few_seeds"] and abs(d["delta_strehl_mean"] - (strehl["theoretical"] - strehl["integrator"])) < 1e-12
    assert d["delta_strehl_lo"] <= d["delta_strehl_mean"] <= d["delta_strehl_hi"]
    assert d["verdict"] == "better"  # no delay, no noise: the bound
    text = aobench("compare", "integrator", "theoretical", "--seeds", "0-1", *store).stdout
    assert "theoretical − integrator" in text and "a rough interval" in text
    # --stored-only runs nothing: seed 2 is listed, the differences pair seeds 0-1
    r = aobench("compare", "integrator", "theoretical", "--seeds", "0-2", "--stored-only", "--json", *store)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert [row["n"] for row in out["rows"]] == [2, 2] and out["differences"][0]["seeds"] == [0, 1]
    assert [(n["controller"], n["seeds"]) for n in out["not_run"]] == [("integrator", "2"), ("theoretical", "2")]
    assert len(json.loads(aobench("runs", "--json", *store).stdout)) == 4
    # a table row's name compares that variant: the integrator at gain 0.1, far below its tuned one, loses
    r = aobench("compare", "integrator", "integrator[gain=0.1]", "--seeds", "0", "--json", *store)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert [row["controller"] for row in out["rows"]] == ["integrator", "integrator[gain=0.1]"]
    assert out["differences"][0]["delta_strehl_mean"] < 0
    # run and sweep take the row's name too: the very run compare computed, reused
    for args in (("run", "mag0", "integrator[gain=0.1]", "--seed", "0"),
                 ("run", "mag0", "integrator", "--seed", "0", "--set", "controller.gain=0.1")):
        r = aobench(*args, "--json", *store)
        assert r.returncode == 0 and json.loads(r.stdout)["reused"] is True, r.stderr
    r = aobench("sweep", "--scenarios", "mag0", "--controllers", "integrator[gain=0.1]", "--seeds", "0", "--json", *store)
    assert r.returncode == 0 and json.loads(r.stdout)["reused"] == 1, r.stderr
    r = aobench("run", "mag0", "integrator[gain=0.1]", "--set", "controller.gain=0.2", *store)
    assert r.returncode == 2 and "give gain two values" in r.stderr
    # the run list names each run's row, so a variant is not mistaken for the default
    listed = json.loads(aobench("runs", "--controller", "integrator", "--json", *store).stdout)
    assert sorted(r["row"] for r in listed) == ["integrator", "integrator", "integrator[gain=0.1]"]
    assert {r["realtime"] for r in listed} == {"off"} and {r["threads"] for r in listed} == {1}
    assert "integrator[gain=0.1]" in aobench("runs", *store).stdout
    keys = [row["key"] for row in json.loads(aobench("runs", "--json", *store).stdout)][:2]
    r = aobench("compare", "--runs", *keys, "--json", *store)
    assert r.returncode == 0 and len(json.loads(r.stdout)["rows"]) == 2
    for args, message in ((("compare", "integrator"), "two or more controllers"),
                          (("compare", "integrator", "pid"), "unknown controller 'pid'"),
                          (("compare", "integrator", "lqg", "--runs", "abc"), "not both")):
        r = aobench(*args, *store)
        assert r.returncode == 2 and message in r.stderr and len(r.stderr.strip().splitlines()) == 1
