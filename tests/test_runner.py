"""The loop (suite/runner.py): instability reported per loop of a batch, the progress bar of a
learning controller, seeds, and settings that must come resolved."""

import pytest

from controllers.integrator import IntegratorSettings
from scenarios import load_scenario
from suite.errors import ConfigError
from suite.runner import run


def test_a_too_high_gain_is_reported_unstable():
    s = load_scenario("mag0", "ci")
    r = run(s, "integrator", frames=400, settings={"gain": [0.5, 1.6]}, batch=2,
            shared_turbulence=True, progress=False)
    assert r.summary["stable"] == [True, False]
    assert r.summary["unstable_frame"][1] is not None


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


def test_a_tuned_placeholder_left_in_the_settings_is_a_clear_error():
    """The loop never tunes: a setting at its tuned placeholder (0) must come resolved
    (``suite.tuning.resolve_settings``), given as a dict or as the controller's Settings."""
    s = load_scenario("mag0", "ci")
    for settings in (None, {"gain": 0.0}, IntegratorSettings()):
        with pytest.raises(ConfigError, match=r"controllers.integrator.gain = 0 means the tuned value of 'integrator'"):
            run(s, "integrator", frames=5, settings=settings, progress=False)


def test_settings_given_as_a_dict_or_as_the_dataclass_give_the_same_run():
    s = load_scenario("mag0", "ci")
    a = run(s, "integrator", frames=30, settings={"gain": 0.4}, progress=False)
    b = run(s, "integrator", frames=30, settings=IntegratorSettings(gain=0.4), progress=False)
    assert a.summary["settings"] == b.summary["settings"] == {"gain": 0.4}
    assert (a.residual_rms_m == b.residual_rms_m).all()


def test_the_learning_budget_fills_its_placeholder_and_bounds_it():
    s = load_scenario("mag0", "ci", ["protocol.episodes=1", "protocol.episode_frames=60"])
    r = run(s, "lqg", frames=5, settings={"gain": 0.5, "integrator_gain": 0.5}, progress=False)
    assert r.summary["settings"]["identification_frames"] == 60
    with pytest.raises(ConfigError, match="identification_frames = 61 exceeds the learning budget"):
        run(s, "lqg", frames=5, settings={"gain": 0.5, "integrator_gain": 0.5, "identification_frames": 61},
            progress=False)
