"""The tuner and the closed-loop claims at the ci profile: the theoretical limit beats the
tuned integrator, Strehl falls with magnitude and misregistration, no unstable gain is
chosen, ties go to the lowest gain."""

import pytest

from scenarios import load_scenario
from suite.runner import run
from suite.tuning import resolve_settings, tuned_value

SCENARIOS = ("mag0", "mag9", "mag10", "mag0-mr14", "mag0-mr28")


@pytest.fixture(scope="module")
def closed_loop():
    out = {}
    for name in SCENARIOS:
        s = load_scenario(name, "ci")
        out[name] = {c: run(s, c, settings=resolve_settings(s, c), progress=False).summary
                     for c in ("integrator", "theoretical")}
        out[name]["tune"] = tuned_value(s, "integrator", progress=False)
    return out


@pytest.mark.parametrize("name", SCENARIOS)
def test_theoretical_limit_beats_the_tuned_integrator(closed_loop, name):
    r = closed_loop[name]
    assert r["integrator"]["stable"] and r["theoretical"]["stable"]
    assert r["theoretical"]["strehl_h"] >= r["integrator"]["strehl_h"]


def test_integrator_strehl_falls_with_magnitude_and_misregistration(closed_loop):
    s = {k: v["integrator"]["strehl_h"] for k, v in closed_loop.items()}
    assert s["mag0"] > s["mag9"] > s["mag10"]
    assert s["mag0"] > s["mag0-mr14"] > s["mag0-mr28"]


def test_tuner_skips_unstable_gains(closed_loop):
    for name, r in closed_loop.items():
        t = r["tune"]
        assert t["stable"][t["grid"].index(t["best"])]
        assert r["integrator"]["settings"]["gain"] == t["best"]


def test_the_tuner_takes_the_lowest_of_tied_gains_and_never_an_unstable_one():
    from suite.tuning import choose
    grid = [0.5, 0.6, 0.7, 0.8, 0.9]
    assert choose(grid, [0.80, 0.84, 0.843, 0.8435, 0.0], [True, True, True, True, False]) == 2
    assert choose(grid, [0.80, 0.84, 0.843, 0.85, 0.9], [True, True, True, True, False]) == 3
