"""The ``aobench`` command as a user runs it."""

import json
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
    (("report", "tables", "--skip", "pets"), "--controllers and --skip apply to regress-runs only"),
    (("report", "regress-runs", "--controllers", "pid"), "unknown controller 'pid'"),
])
def test_errors_are_one_line_without_traceback(args, message):
    r = aobench(*args)
    assert r.returncode == 2
    assert message in r.stderr
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1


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
