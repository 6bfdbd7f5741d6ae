"""The scenario config (suite/config.py, scenarios/): conversion and validation, merge order,
and ``--set`` addressing one element of a list."""

import dataclasses
import typing

import pytest

from scenarios import load_scenario
from suite.config import Scenario, from_dict, to_dict
from suite.errors import ConfigError


def test_a_list_element_is_overridden_alone():
    base = load_scenario("mag0", "ci")
    s = load_scenario("mag0", "ci", ["plant.atmosphere.layers.1.speed_m_s=20"])
    assert s.plant.atmosphere.layers[1].speed_m_s == 20.0
    assert s.plant.atmosphere.layers[1] == dataclasses.replace(base.plant.atmosphere.layers[1], speed_m_s=20.0)
    assert s.plant.atmosphere.layers[0] == base.plant.atmosphere.layers[0]
    assert s.plant.atmosphere.layers[2] == base.plant.atmosphere.layers[2]
    g = load_scenario("mag0", "ci", ["protocol.tune_gains.0=0.25"]).protocol.tune_gains
    assert g == (0.25, *base.protocol.tune_gains[1:])


def test_a_list_element_out_of_range_or_a_bad_element_value_is_a_one_line_error():
    with pytest.raises(ConfigError, match=r"^plant.atmosphere.layers.3: no such element; plant.atmosphere.layers "
                                          r"has 3 \(indices 0–2\)$"):
        load_scenario("mag0", "ci", ["plant.atmosphere.layers.3.speed_m_s=20"])
    with pytest.raises(ConfigError, match=r"^plant.atmosphere.layers\[0\].speed_m_s: must be ≥ 0"):
        load_scenario("mag0", "ci", ["plant.atmosphere.layers.0.speed_m_s=-1"])


def test_a_whole_list_still_replaces_the_list():
    s = load_scenario("mag0", "ci", ["plant.atmosphere.layers=[{fraction=1.0, speed_m_s=10.0, direction_deg=0.0}]"])
    assert len(s.plant.atmosphere.layers) == 1 and s.plant.atmosphere.layers[0].speed_m_s == 10.0


def test_the_resolved_scenario_round_trips_through_plain_dicts():
    for name in ("mag0", "mag0-mr28"):
        s = load_scenario(name, "ci")
        assert from_dict(Scenario, to_dict(s)) == s


def test_later_sources_win_profile_then_scenario_then_set():
    assert load_scenario("mag9", "ci").plant.wfs.magnitude == 9.0  # the scenario file over the default
    assert load_scenario("mag0", "ci").plant.telescope.n_subapertures == 8  # the profile over the default
    assert load_scenario("mag9", "ci", ["plant.wfs.magnitude=10"]).plant.wfs.magnitude == 10.0


@dataclasses.dataclass(frozen=True)
class _Typed:
    choice: typing.Literal["a", "b"] = "a"
    value: float | tuple[float, ...] = 0.0


def test_literal_and_union_fields_convert_and_reject_with_the_key():
    assert from_dict(_Typed, {"choice": "b", "value": [1, 2]}) == _Typed("b", (1.0, 2.0))
    assert from_dict(_Typed, {"value": 3}).value == 3.0
    with pytest.raises(ConfigError, match=r"^x.choice: 'c'; valid choices: a, b$"):
        from_dict(_Typed, {"choice": "c"}, "x")
    with pytest.raises(ConfigError, match=r"^x.value: expected a number or a list of numbers, got 'high'$"):
        from_dict(_Typed, {"value": "high"}, "x")
