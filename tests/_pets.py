"""Shared by the PETS tests: a small actuator grid, a linear Gaussian data set, and builders
of the model, the planner's settings and the controller from ``PETSSettings``."""

import numpy as np
import torch

from controllers.pets.controller import PETS
from controllers.pets.grid import ActuatorGrid
from controllers.pets.model import ProbabilisticEnsemble
from controllers.pets.planner import cem_settings
from controllers.pets.settings import PETSSettings
from controllers.pets.train import gaussian_nll
from scenarios import load_scenario
from suite.calibration import calibrate
from suite.settings import controller_settings

SIDE = 6
GRID = ActuatorGrid(np.arange(SIDE * SIDE), SIDE)


def ensemble(**changes) -> ProbabilisticEnsemble:
    """The ensemble of ``PETSSettings(**changes)``."""
    return ProbabilisticEnsemble(**PETSSettings(**changes).network())


def planner_settings(**changes):
    """The planner's settings of ``PETSSettings(**changes)``, with the initial sampling std 1
    (these tests' actions are O(1) in their units, not nm) unless ``changes`` sets it."""
    return cem_settings(PETSSettings(**{"init_std_m": 1.0, **changes}))


def reset_pets(changes: dict) -> PETS:
    """A PETS controller reset on the ci mag0 calibration with the profile's settings and ``changes``."""
    s = load_scenario("mag0", "ci")
    settings = controller_settings(PETS, {**s.controllers.get("pets", {}), **changes}, {"integrator_gain": 0.5})
    ctrl = PETS()
    ctrl.reset(calibrate(s), torch.Generator().manual_seed(0), settings)
    return ctrl


def linear_gaussian(samples, noise_std, seed):
    """Next image = 0.8·(channel 4) − 0.5·(action channel) + N(0, noise²), per pixel."""
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(samples, 9, SIDE, SIDE, generator=g)
    y = 0.8 * x[:, 4] - 0.5 * x[:, 8] + noise_std * torch.randn(samples, SIDE, SIDE, generator=g)
    return x, y


def heldout_nll(model, x, y):
    with torch.no_grad():
        mean, logvar = model(x.unsqueeze(1).expand(-1, model.members, -1, -1, -1))
        return float(gaussian_nll(mean, logvar, y.unsqueeze(1), GRID.mask)), mean, logvar


def pets_on_the_exact_model(frames: int = 100) -> PETS:
    """``reset_pets({})`` after ``frames`` exploring frames of a ci mag0 plant (seed 0), its
    model the exact delay physics (``pets_probe.exact_delay_model``)."""
    from controllers.base import Observation
    from suite.plant import Plant
    from suite.tools.pets_probe import exact_delay_model
    ctrl = reset_pets({})
    plant = Plant(load_scenario("mag0", "ci").plant, seed=0)
    for t in range(frames):
        plant.apply(ctrl.act(Observation(t, plant.measure())))
        plant.step()
    ctrl.model = exact_delay_model(ctrl)
    return ctrl
