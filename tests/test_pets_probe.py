"""The PETS probe (suite/tools/pets_probe.py): the reward curve, the closed-loop radius and the
linearised planner of the exact delay model."""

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
