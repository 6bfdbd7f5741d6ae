"""Controller settings (suite/settings.py): one typed dataclass per controller, every bad value a
one-line error naming the key, placeholders filled from the tuner and the learning budget."""

import dataclasses
import math
import re
import subprocess
import sys
import typing

import pytest

from controllers.base import registry
from suite.errors import ConfigError
from suite.settings import controller_settings, defaults, resolve, tuned_placeholders

CONTROLLERS = sorted(registry())


def _wrong_value(tp):
    """A value of the wrong type for a field of type ``tp``."""
    if typing.get_origin(tp) is typing.Literal or tp is str:
        return 3
    return "ten"


def _cases():
    for name in CONTROLLERS:
        cls = registry()[name]
        hints = typing.get_type_hints(cls.Settings)
        for f in dataclasses.fields(cls.Settings):
            yield name, f.name, _wrong_value(hints[f.name])
            yield name, f.name, math.nan
            yield name, f.name, math.inf


@pytest.mark.parametrize("controller, key, value", list(_cases()))
def test_a_wrong_type_or_a_non_finite_value_is_a_one_line_error_naming_the_key(controller, key, value):
    cls = registry()[controller]
    with pytest.raises(ConfigError) as e:
        controller_settings(cls, {}, {key: value})
    assert str(e.value).startswith(f"controllers.{controller}.{key}: ")
    assert "\n" not in str(e.value)


@pytest.mark.parametrize("controller, key, value, message", [
    ("theoretical", "max_iterations", 0, "controllers.theoretical.max_iterations: must be ≥ 1, got 0"),
    ("theoretical", "tolerance", -1e-3, "controllers.theoretical.tolerance: must be > 0"),
    ("integrator", "gain", -0.3, "controllers.integrator.gain: must be ≥ 0"),
    ("integrator", "gain", [0.3, -0.1], "controllers.integrator.gain: must be ≥ 0"),
    ("lqg", "radius", 1.2, "controllers.lqg.radius: must be in (0, 1)"),
    ("eof", "reg_grid", [], "controllers.eof.reg_grid: must be a non-empty list"),
    ("eof", "reg_grid", [1e-3, math.nan], "controllers.eof.reg_grid[1]: expected a number, got nan"),
    ("eof", "heldout_fraction", 1.0, "controllers.eof.heldout_fraction: must be in (0, 1)"),
    ("pets", "iterations", 0, "controllers.pets.iterations: must be ≥ 1"),
    ("pets", "learning_rate", 0.0, "controllers.pets.learning_rate: must be > 0"),
    ("pets", "elites", 5000, "controllers.pets: need 0 < elites (5000) ≤ candidates (667"),
    ("pets", "initial_mean", "last", "controllers.pets.initial_mean: 'last'; valid choices: previous, zero, shift"),
    ("pets", "compile", 1, "controllers.pets.compile: expected true or false"),
])
def test_out_of_range_values_are_one_line_errors(controller, key, value, message):
    from controllers.pets.planner import cem_settings
    cls = registry()[controller]
    with pytest.raises(ConfigError, match="^" + re.escape(message)):
        s = controller_settings(cls, {}, {key: value})
        if controller == "pets":
            cem_settings(s)  # elites against the candidates: where the planner is built


def test_an_unknown_setting_and_a_non_table_are_clear_errors():
    cls = registry()["integrator"]
    with pytest.raises(ConfigError, match="--set controller: unknown setting 'gian' for controller 'integrator'; valid: gain"):
        controller_settings(cls, {}, {"gian": 0.3})
    with pytest.raises(ConfigError, match="controllers.integrator: expected a table of settings, got 3"):
        controller_settings(cls, 3, {})


def test_defaults_come_from_the_dataclass_and_the_scenario_and_overrides_win_in_order():
    cls = registry()["pets"]
    assert defaults(cls)["particles"] == cls.Settings().particles == 2000
    s = controller_settings(cls, {"particles": 600, "elites": 20}, {"elites": 30})
    assert (s.particles, s.elites, s.iterations) == (600, 30, cls.Settings().iterations)
    assert isinstance(controller_settings(cls, {}, {"learning_rate": 1}).learning_rate, float)  # 1 → 1.0


def test_placeholders_are_filled_by_the_tuner_and_the_learning_budget():
    lqg = registry()["lqg"]
    s = controller_settings(lqg, {}, {})
    assert tuned_placeholders(lqg, s) == {"gain": "lqg", "integrator_gain": "integrator"}
    asked = []
    r = resolve(lqg, s, 1600, lambda owner: asked.append(owner) or {"lqg": 0.6, "integrator": 0.4}[owner])
    assert (r.gain, r.integrator_gain, r.identification_frames) == (0.6, 0.4, 1600) and asked == ["lqg", "integrator"]
    given = controller_settings(lqg, {}, {"gain": 0.5, "integrator_gain": 0.3, "identification_frames": 800})
    assert resolve(lqg, given, 1600) == given  # nothing to fill: the tuner is not needed


def test_a_bad_controller_setting_on_the_command_line_is_one_line_and_exit_2():
    for value, message in (("nan", "controllers.integrator.gain: expected a number or a list of numbers, got nan"),
                           ("abc", "controllers.integrator.gain: expected a number or a list of numbers, got 'abc'")):
        r = subprocess.run([sys.executable, "-m", "suite.cli", "run", "mag0", "integrator", "--no-store",
                            "--set", f"controller.gain={value}"], capture_output=True, text=True)
        assert r.returncode == 2 and "Traceback" not in r.stderr
        assert r.stderr.strip().splitlines() == [f"aobench: error: {message}"]
