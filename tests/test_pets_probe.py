"""The PETS probe (suite/tools/pets_probe.py): the reward curve, the residual split of a stored
run, the closed-loop radius and the linearised planner of the exact delay model."""

import numpy as np
import pytest
import torch


def test_the_reward_is_quadratic_for_small_dm_errors_and_not_monotone_for_large_ones():
    """−‖C·w‖² for a static control-space DM error of rms a (no turbulence): −n_act·a² within
    25 % up to 300 nm; past ~2 µm the SH spots leave their 10-pixel field and the reward gets
    *better* again, so a 10 µm error scores above a 1 µm one. PETS maximises this reward."""
    from suite.tools.pets_probe import reward_curve
    rows = {r["command_rms_nm"]: r for r in reward_curve((10, 100, 300, 1000, 10000))}
    assert all(0.9 < rows[a]["reward_over_linear"] < 1.25 for a in (10, 100, 300))
    assert rows[10000]["reward_um2"] > rows[1000]["reward_um2"]


def test_the_residual_split_adds_up_and_its_replay_reproduces_the_stored_reward():
    """Replaying a stored integrator run's commands in a fresh plant gives back its reward
    (within 3 %), correctable² + rest² = residual² (orthogonal least-squares split), and the
    command's increment per KL group is the gain times the WFS's view."""
    from suite.tools.pets_probe import residual_split
    from suite.store import RunSpec, RunStore, default_store_root
    r = residual_split("integrator")
    assert abs(r["reward_um2"] - r["stored_reward_um2"]) < 0.03 * abs(r["stored_reward_um2"])
    assert abs(r["correctable_nm"] ** 2 + r["rest_nm"] ** 2 - r["residual_nm"] ** 2) < 0.01 * r["residual_nm"] ** 2
    assert 0 < r["correctable_nm"] < r["residual_nm"]
    # the KL groups' true errors make up the correctable part (the 67 modes span nearly all
    # of the 69 actuators' surfaces), and the voltage reward is nearly all in modes 31–67
    true2 = sum(m["true_nm"] ** 2 for m in r["modes"])
    assert 0.95 * r["correctable_nm"] ** 2 < true2 <= 1.01 * r["correctable_nm"] ** 2
    assert r["modes"][-1]["reward_share"] > 0.9 > r["modes"][0]["reward_share"]
    # the integrator's increment is −g·C·w, and C·w lies in the KL modes' span: per group its
    # size is the gain times the WFS's view (to the 0.1 nm rounding and the replay's 1.5 %)
    gain = RunStore(default_store_root()).get(RunSpec("mag0", "integrator", "ci", 0, settings={})).summary["gain"]
    for m in r["modes"]:
        assert abs(m["increment_nm"] - gain * m["seen_nm"]) < 0.02 * gain * m["seen_nm"] + 0.1


def test_the_closed_loop_radius_of_an_integrator_is_the_root_of_its_gain():
    """z² − z + g = 0 for a_t = −g·r_t with the 2-frame delay: |z| = √g for g > ¼, and the
    delay-compensated deadbeat a_t = −r_t − a_{t−1} puts every pole at 0."""
    from suite.tools.pets_probe import _closed_loop_radius
    for g in (0.3, 0.6, 0.9, 1.2):
        k = np.zeros(8)
        k[4] = -g
        assert abs(_closed_loop_radius(k) - np.sqrt(g)) < 1e-9
    k = np.zeros(8)
    k[[1, 4]] = -1.0
    assert _closed_loop_radius(k) < 1e-3


@pytest.mark.parametrize("response, radius", [(1.0, 0.0), (0.4, np.sqrt(1.5))])
def test_the_linearised_planner_of_the_exact_delay_model(response, radius):
    """The exact model r̂_{t+1} − r_t = g·a_{t−1} linearises to one-step and rollout gains g
    on every KL mode; g = 1 gives a deadbeat loop (radius 0), g = 0.4 makes the planner
    over-correct by 1/g: poles at |1 − 1/g|^½ = √1.5, a runaway."""
    from suite.tools.pets_probe import linearised_planner
    from tests._pets import pets_on_the_exact_model
    ctrl = pets_on_the_exact_model()
    with torch.no_grad():
        ctrl.model.conv1.weight.mul_(response)
    lin = linearised_planner(ctrl, samples=10)
    assert np.allclose(lin["one_step"], response, atol=0.02)
    assert np.allclose(lin["rollout"], response, atol=0.02)
    assert np.allclose(lin["radius"], radius, atol=0.15)  # a 5-fold root at 0 moves as ε^⅕
