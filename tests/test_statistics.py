"""The paired-difference interval against known answers."""

import numpy as np
import pytest

from suite.report.statistics import FEW_SEEDS, paired_difference, verdict


def test_the_interval_covers_the_true_difference_at_its_level():
    rng = np.random.default_rng(0)
    covered, trials = 0, 200
    for _ in range(trials):
        shared = rng.normal(0.8, 0.05, 20)  # seed-to-seed variation both controllers see
        a, b = shared + 0.01 + rng.normal(0, 0.005, 20), shared + rng.normal(0, 0.005, 20)
        d = paired_difference(a, b, resamples=999, seed=1)
        covered += d["lo"] <= 0.01 <= d["hi"]
    assert 0.88 <= covered / trials <= 0.99  # 95 % nominal (BCa at n = 20)


def test_pairing_removes_the_shared_seed_variation():
    rng = np.random.default_rng(2)
    shared = rng.normal(0.8, 0.05, 8)
    d = paired_difference(shared + 0.01, shared + rng.normal(0, 1e-4, 8))
    assert d["lo"] > 0.009 and d["hi"] < 0.011 and verdict(d) == "better"  # an unpaired interval would span ±0.05


@pytest.mark.parametrize("n", [0, 1])
def test_fewer_than_two_seeds_have_no_interval(n):
    d = paired_difference(np.ones(n), np.zeros(n))
    assert d["lo"] is None and d["hi"] is None and d["few_seeds"] and verdict(d).startswith("one seed")


def test_equal_differences_give_a_point_and_few_seeds_are_flagged():
    d = paired_difference([0.5, 0.6, 0.7], [0.4, 0.5, 0.6])
    assert d["lo"] == pytest.approx(0.1) and d["hi"] == pytest.approx(0.1) and d["few_seeds"]
    assert not paired_difference(np.arange(FEW_SEEDS), np.arange(FEW_SEEDS) * 0.5)["few_seeds"]
    assert verdict(paired_difference([0.1, -0.1, 0.05, -0.05, 0.0], np.zeros(5))) == "not distinguishable"
