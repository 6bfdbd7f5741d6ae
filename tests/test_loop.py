"""Loop timing, Maréchal, stability detection, and closed-loop claims at the ci profile."""

import math

import numpy as np
import pytest
import torch

from scenarios import load_scenario
from suite.metrics import find_instability, marechal_strehl
from suite.plant import Plant
from suite.runner import run
from suite.tuning import tuned_value

SCENARIOS = ("mag0", "mag9", "mag10", "mag0-mr14", "mag0-mr28")


def _quiet_plant(**kw):
    """ci plant with negligible turbulence (r0 = 1 km) and no noise."""
    s = load_scenario("mag0", "ci", ["plant.atmosphere.r0_m=1000.0", "plant.wfs.photon_noise=false",
                                     "plant.wfs.read_noise_e=0.0"])
    return Plant(s.plant, **kw)


def test_a_command_first_shows_two_frames_later():
    p = _quiet_plant()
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
    from controllers.integrator import Integrator
    from suite.calibration import calibrate
    from controllers.base import Observation
    s = load_scenario("mag0", "ci")
    p = _quiet_plant()
    calib = calibrate(s)
    ctrl = Integrator()
    ctrl.reset(calib, torch.Generator(), {"gain": 0.5}, batch=1)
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


def test_residual_rms_and_marechal_on_a_known_residual():
    """A sinusoidal OPD of amplitude a has rms a/√2; Maréchal ≈ the PSF peak ratio."""
    p = _quiet_plant()
    n, x = p.pupil.n, torch.as_tensor(p.pupil.coords, dtype=torch.float32)
    a = 30e-9
    opd = (a * torch.sin(2 * math.pi * 3 * x / p.pupil.diameter))[None, None, :].expand(1, n, n) * p._mask_f
    rms = p.rms(opd).item()
    assert rms == pytest.approx(a / math.sqrt(2), rel=0.02)
    lam = 1.65e-6
    field = p._mask_f.double() * torch.exp(1j * 2 * math.pi / lam * opd[0].double())
    peak = lambda f: (torch.fft.fft2(f, s=(4 * n, 4 * n)).abs() ** 2).max().item()
    psf_strehl = peak(field) / peak(p._mask_f.double().to(torch.complex128))
    assert marechal_strehl(np.array([rms]), lam) == pytest.approx(psf_strehl, rel=0.005)
    assert marechal_strehl(np.array([rms]), lam) == pytest.approx(math.exp(-(2 * math.pi * rms / lam) ** 2))


def test_instability_detector():
    ol = np.full((2, 300), 600e-9)
    good = np.full(300, 100e-9)
    bad = good.copy()
    bad[200:] = 400e-9
    frames = find_instability(np.stack([good, bad]), ol, 0.5, 50, start=100)
    assert frames[0] == -1 and 200 <= frames[1] <= 250


def test_a_too_high_gain_is_reported_unstable():
    s = load_scenario("mag0", "ci")
    r = run(s, "integrator", frames=400, settings={"gain": [0.5, 1.6]}, batch=2,
            shared_turbulence=True, progress=False)
    assert r.summary["stable"] == [True, False]
    assert r.summary["unstable_frame"][1] is not None


@pytest.fixture(scope="module")
def closed_loop():
    out = {}
    for name in SCENARIOS:
        s = load_scenario(name, "ci")
        out[name] = {c: run(s, c, progress=False).summary for c in ("integrator", "theoretical")}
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


def test_the_progress_bar_says_when_a_learning_controller_learns(monkeypatch):
    """While ``end_episode`` runs (a PETS retraining takes minutes) the frame bar stands
    still; its postfix gives the episode's Strehl and says the controller is learning."""
    import suite.runner as runner
    from controllers import base
    from controllers.integrator import Integrator

    class Bar:  # what the runner uses of tqdm
        def __init__(self, iterable, **_):
            self.iterable, self.postfix = iterable, ""

        def __iter__(self):
            return iter(self.iterable)

        def set_postfix_str(self, text):
            self.postfix = text

        def close(self):
            pass

    bars, shown = [], []
    monkeypatch.setattr(runner, "tqdm", lambda iterable, **kw: bars.append(Bar(iterable)) or bars[-1])

    class Learner(Integrator):
        name, learns = "test-learner", True

        def end_episode(self, episode):
            shown.append(bars[0].postfix)
            return {}

    monkeypatch.setitem(base._REGISTRY, Learner.name, Learner)
    s = load_scenario("mag0", "ci", ["protocol.episodes=2", "protocol.episode_frames=50"])
    r = run(s, Learner.name, frames=50, settings={"gain": 0.4})
    label = [f"episode {e['episode']}: Strehl {e['strehl_h'][0]:.3f}" for e in r.episodes]
    assert len(r.summary["learning_curve"]) == 2 and len(r.episodes) == 5  # and through transient, evaluation
    assert shown == [text + ", learning…" for text in label]
    assert bars[0].postfix == label[-1]
    assert float(label[0].split()[-1]) > 0.1  # a closed loop's Strehl, not a placeholder


def test_same_seed_same_result_other_seed_differs():
    s = load_scenario("mag9", "ci")
    a = run(s, "integrator", seed=3, frames=200, settings={"gain": 0.4}, progress=False).summary
    b = run(s, "integrator", seed=3, frames=200, settings={"gain": 0.4}, progress=False).summary
    c = run(s, "integrator", seed=4, frames=200, settings={"gain": 0.4}, progress=False).summary
    strip = lambda d: {k: v for k, v in d.items() if not k.startswith("latency")}
    assert strip(a) == strip(b)
    assert a["strehl_h"] != c["strehl_h"]
