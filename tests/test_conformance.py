import pytest
import torch

from controllers.base import Controller, registry
from suite.conformance import ContractError, check_controller


@pytest.mark.parametrize("name", sorted(registry()))
def test_every_registered_controller_conforms(name):
    check_controller(registry()[name])


class _WrongShape(Controller):
    name = "wrong-shape"

    def act(self, obs):
        return torch.zeros(3)


class _NotPrivileged(Controller):
    name = "cheat"
    zero_delay = True

    def act(self, obs):
        return torch.zeros(obs.slopes.shape[0], self.calibration.n_actuators)


def test_checker_rejects_broken_controllers():
    with pytest.raises(ContractError, match=r"returned shape \(3,\); expected \(batch, n_actuators\)"):
        check_controller(_WrongShape)
    with pytest.raises(ContractError, match="zero_delay is only allowed with privileged"):
        check_controller(_NotPrivileged)


def test_the_documented_example_plugin_installs_and_runs(tmp_path):
    """docs/examples/aobench-leaky, installed as a real package, found through its entry point."""
    import json
    import os
    import subprocess
    import sys
    from pathlib import Path
    example = Path(__file__).resolve().parent.parent / "docs" / "examples" / "aobench-leaky"
    target = tmp_path / "site"
    pip = subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation",
                          "--target", str(target), str(example)], capture_output=True, text=True)
    assert pip.returncode == 0, pip.stderr
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(target), os.environ.get("PYTHONPATH", "")])}

    def aobench(*args):
        out = subprocess.run([sys.executable, "-m", "suite.cli", *args], capture_output=True, text=True, env=env)
        assert out.returncode == 0, out.stderr
        return out.stdout

    listed = {c["name"]: c["source"] for c in json.loads(aobench("controllers", "--json"))}
    assert listed["leaky"] == "plugin aobench_leaky:LeakyIntegrator"
    run = json.loads(aobench("run", "mag0", "leaky", "--frames", "200", "--set", "controller.gain=0.4",
                             "--store", str(tmp_path / "store"), "--json"))
    assert run["controller"] == "leaky" and run["stable"] and run["strehl_h"] > 0.7 and run["leak"] == 0.01
    check = subprocess.run([sys.executable, "-c", "from controllers.base import get_controller; "
                            "from suite.conformance import check_controller; "
                            "check_controller(get_controller('leaky')); print('conforms')"],
                           capture_output=True, text=True, env=env)
    assert check.stdout.strip() == "conforms", check.stderr
