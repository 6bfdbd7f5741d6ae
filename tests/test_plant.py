"""The plant's timing: a command shows in the slopes two frames after the measurement it
answers; an integrator's step response starts two frames after the step."""

import pytest
import torch

from _plant import quiet_plant
from controllers.integrator import IntegratorSettings
from scenarios import load_scenario


def test_a_command_first_shows_two_frames_later():
    p = quiet_plant()
    base = [p.measure()]
    cmd = torch.zeros(1, p.n_actuators)
    cmd[0, 30] = 50e-9
    p.apply(cmd)  # computed after measuring w_0
    for _ in range(3):
        p.step()
        p.apply(cmd)
        base.append(p.measure())
    change = [(w - base[0]).abs().max().item() for w in base]
    assert change[2] > 1e-2 and change[1] < change[2] / 20  # w_1 only sees r0 = 1 km drift


def test_integrator_step_response_starts_two_frames_after_the_step():
    """A static aberration appears at frame 5; the residual first moves at frame 7."""
    from controllers.base import Observation
    from controllers.integrator import Integrator
    from suite.calibration import calibrate
    s = load_scenario("mag0", "ci")
    p = quiet_plant()
    calib = calibrate(s)
    ctrl = Integrator()
    ctrl.reset(calib, torch.Generator(), IntegratorSettings(gain=0.5), batch=1)
    step = torch.zeros(1, p.n_actuators)
    step[0, 20] = 30e-9
    aberration = p.dm.surface(step)
    p.atmosphere.opd = lambda: aberration * (p.frame >= 5)  # the turbulence: a step at frame 5
    rms = []
    for t in range(10):
        w = p.measure()
        p.apply(ctrl.act(Observation(t, w)))
        rms.append(p.rms(p.residual_opd()).item())
        p.step()
    assert rms[4] < 1e-9 and rms[5] == pytest.approx(rms[6]) and rms[7] < 0.9 * rms[6]
