"""Real-time mode: a step's compute time becomes delay, frames are skipped while it computes."""

import numpy as np
import pytest
import torch

from controllers import base
from controllers.base import Controller
from scenarios import load_scenario
from suite.errors import AobenchError
from suite.realtime import ComputeSchedule, delay_frames
from suite.runner import run
from suite.store import RunSpec, RunStore


@pytest.mark.parametrize("latency_ms,speedup,k", [
    (0.0, 1, 0), (0.05, 1, 0), (2.0, 1, 0),  # within one frame (2 ms at 500 Hz): the plant's delay only
    (2.01, 1, 1), (4.0, 1, 1), (4.5, 1, 2), (217.3, 1, 108), (217.3, 10, 10), (217.3, 100, 1), (217.3, 1000, 0)])
def test_a_step_of_l_seconds_adds_ceil_l_over_dt_minus_one_frames(latency_ms, speedup, k):
    assert delay_frames(latency_ms / 1e3, 500.0, speedup) == k


class _Stamp(Controller):
    """Computes nothing: its command is (its call's frame + 1) nm on every actuator, so the
    DM shows which call it holds."""

    name = "stamp"

    def reset(self, *args, **kw):
        super().reset(*args, **kw)
        self.calls = []

    def act(self, obs):
        self.calls.append(obs.frame)
        return torch.full((self.batch, self.calibration.n_actuators), (obs.frame + 1.0) * 1e-9)


@pytest.mark.parametrize("k", [0, 1, 3])
def test_the_loop_skips_k_frames_and_lands_each_command_k_frames_late(k, monkeypatch):
    monkeypatch.setitem(base._REGISTRY, "stamp", _Stamp)
    made = []
    monkeypatch.setattr(_Stamp, "__init__", lambda self: made.append(self))
    s = load_scenario("mag0", "ci", ["protocol.transient_frames=0", "protocol.contrast_every=0"])
    r = run(s, "stamp", frames=40, progress=False, record_actuators=(0,), realtime_delay_frames=k)
    calls = made[0].calls
    assert calls == list(range(0, 40, k + 1))  # handed only the frames it is free for, the latest one
    dm = r.commands[:, 0, 0]  # the DM's command during frame t, m
    for t in range(40):
        issued = [c for c in calls if c + k + 2 <= t]  # lands k frames after the plant's 2-frame delay
        assert dm[t] == (np.float32((issued[-1] + 1.0) * 1e-9) if issued else 0.0), t
    assert np.isnan(r.latency_s).sum() == 40 - len(calls)
    assert r.summary["realtime_delay_frames"] == k and r.summary["realtime_called_fraction"] == len(calls) / 40


class _Refitter(Controller):
    """Asks for a "fit" at frames 5 and 8 (from act) and at each episode's end; its command
    is the number of fits installed so far (nm), so the DM shows when each one arrived."""

    name = "refitter"

    def reset(self, *args, **kw):
        super().reset(*args, **kw)
        self.fits, self.asked = 0, []

    def _install(self, n):
        self.fits = n

    def act(self, obs):
        if obs.frame in (5, 8):
            self.asked.append((obs.frame, self.background.submit("fit", lambda: self.fits + 1, self._install)))
        return torch.full((self.batch, self.calibration.n_actuators), self.fits * 1e-9)

    def end_episode(self, episode):
        return {"accepted": float(self.background.submit("episode", lambda: self.fits + 1, self._install))}


@pytest.mark.parametrize("k", [0, 2, 4])
def test_background_work_is_installed_k_frames_late_and_a_busy_worker_refuses(k, monkeypatch):
    monkeypatch.setitem(base._REGISTRY, "refitter", _Refitter)
    made = []
    monkeypatch.setattr(_Refitter, "__init__", lambda self: made.append(self))
    s = load_scenario("mag0", "ci", ["protocol.transient_frames=0", "protocol.contrast_every=0",
                                     "protocol.episode_frames=20"])
    r = run(s, "refitter", frames=40, progress=False, record_actuators=(0,), background_frames={"fit": k, "episode": k})
    ctrl = made[0]
    # the fit asked at frame 5 is first used by the step of frame 5 + k (k = 0: that same step);
    # the one asked at 8 finds the worker busy while the first is pending (k = 4: until frame 9);
    # an episode's work, asked between frames 19 and 20, by the step of frame 20 + k
    assert ctrl.asked == [(5, True), (8, k < 3)]
    fits_seen = r.commands[:, 0, 0] / 1e-9  # the DM during frame t holds the step of frame t − 2
    used_from = [t - 2 for t in range(3, 40) if round(fits_seen[t]) > round(fits_seen[t - 1])]
    assert used_from == [5 + k] + ([8 + k] if k < 3 else []) + [20 + k]
    assert r.summary["background_jobs"] == {"episode": 2, "fit": 1 + (k < 3)}
    assert set(r.summary["background_ms"]) == {"episode", "fit"}


@pytest.mark.parametrize("controller", ["lqg", "eof"])
def test_a_late_identification_switches_exactly_k_frames_later(controller):
    """The integrator runs on while the model is identified: the switch comes k_b frames after
    the ideal loop's (EOF's refits, every 50 frames, go through the same worker)."""
    s = load_scenario("mag0", "ci", ["protocol.transient_frames=0", "protocol.contrast_every=0",
                                     "protocol.episodes=1", "protocol.episode_frames=100"])
    settings = {"gain": 0.5, "integrator_gain": 0.4, "identification_frames": 60}
    if controller == "eof":
        settings |= {"refresh_frames": 50, "window_frames": 60}
    switch = {}
    for k in (0, 1, 4):
        r = run(s, controller, frames=100, settings=settings, progress=False,
                background_frames={"identification": k, "refit": k})
        switch[k] = r.summary["switch_frame"]
        assert r.summary["background_jobs"]["identification"] == 1
        assert controller == "lqg" or r.summary["background_jobs"]["refit"] >= 2
    assert switch == {0: 60, 1: 61, 4: 64}
    # a slow step (called every other frame) identifies when the 60 frames are over, not
    # after 60 calls; it switches at its next call and refits every 50 frames, not calls
    r = run(s, controller, frames=100, settings=settings, progress=False, realtime_delay_frames=1,
            background_frames={"identification": 0, "refit": 0})
    assert r.summary["switch_frame"] == 62 and r.summary["background_jobs"]["identification"] == 1
    assert controller == "lqg" or r.summary["background_jobs"]["refit"] == 2  # frames 112 and 162


def test_the_schedule_holds_the_last_command_while_busy():
    sched = ComputeSchedule(2, "zero")
    assert sched.free(0)
    sched.issue(0, "a")
    assert [sched.command(t) for t in range(3)] == ["zero", "zero", "a"]
    assert not sched.free(2) and sched.free(3) and sched.command(3) == "a"  # held
    with pytest.raises(ValueError):
        ComputeSchedule(-1, None)


def test_an_integrator_in_real_time_mode_gives_the_ideal_numbers_bit_for_bit(tmp_path):
    store = RunStore(tmp_path)
    spec = RunSpec("mag0", "integrator", "ci", settings={"gain": 0.4}, frames=60, telemetry_every=0)
    rt = store.get(RunSpec("mag0", "integrator", "ci", settings={"gain": 0.4}, frames=60, telemetry_every=0,
                           realtime="measured"), progress=False)
    ideal = store.load(rt.summary["realtime_ideal_key"])
    assert ideal.key == spec.key() and rt.key != ideal.key
    assert rt.summary["realtime_delay_frames"] == 0 and rt.summary["realtime_latency_ms"] == ideal.summary["latency_ms_p99"]
    for column in ("residual_rms_m", "open_loop_rms_m", "reward", "command"):
        assert np.array_equal(rt.frames[column], ideal.frames[column]), column
    assert rt.summary["strehl_h"] == ideal.summary["strehl_h"]


def test_a_fixed_latency_costs_strehl_and_the_bound_stays_ideal(tmp_path):
    store = RunStore(tmp_path)
    common = dict(settings={"gain": 0.4}, frames=200, telemetry_every=0)
    ideal = store.get(RunSpec("mag0", "integrator", "ci", **common), progress=False)
    slow = store.get(RunSpec("mag0", "integrator", "ci", **common, realtime="fixed", latency_ms=6.0), progress=False)
    assert slow.summary["realtime_delay_frames"] == 2 and slow.summary["strehl_h"] < ideal.summary["strehl_h"] - 0.02
    bound = store.get(RunSpec("mag0", "theoretical", "ci", frames=50, telemetry_every=0, realtime="fixed",
                              latency_ms=10.0), progress=False)
    assert bound.summary["realtime_delay_frames"] == 0  # the no-delay bound is not a real-time controller


@pytest.mark.parametrize("fields,message", [
    ({"realtime": "soon"}, "valid choices: off, measured, fixed"),
    ({"realtime": "fixed"}, "needs --latency-ms"),
    ({"realtime": "measured", "latency_ms": 3.0}, "applies to --realtime fixed only"),
    ({"compute_speedup": 10.0}, "--speedup applies to --realtime measured or fixed only"),
    ({"realtime": "measured", "compute_speedup": 0.0}, "must be a finite number > 0"),
])
def test_bad_real_time_settings_are_one_line_errors(fields, message):
    with pytest.raises(AobenchError, match=message):
        RunSpec("mag0", "integrator", "ci", **fields).key()


def test_the_real_time_table_and_fig8_from_stored_runs(tmp_path, monkeypatch):
    from suite.report import realtime as rt
    monkeypatch.setattr(rt, "SCENARIOS", ("mag0",))
    monkeypatch.setattr(rt, "REALTIME_CONTROLLERS", ("integrator",))
    monkeypatch.setattr(rt, "CONTROLLERS", ("integrator", "theoretical"))
    monkeypatch.setattr(rt, "BUDGET_FRAMES", (1, 2))
    monkeypatch.setattr(rt, "SPEEDUPS", (1.0, 10.0))
    monkeypatch.setattr(rt, "seeds_for", lambda c, p: range(1))
    store = RunStore(tmp_path / "store")
    # from an empty store with --stored-only: nothing runs, every run is listed as left out
    rows, missing = rt.make_realtime_table("ci", tmp_path / "tables", store, jobs=1, progress=False, stored_only=True)
    assert rows == [] and [sp.realtime for sp in missing] == ["off", "measured"] and store.query() == []
    assert "- mag0 integrator seed 0, ideal: not run yet (--stored-only)" in \
        (tmp_path / "tables" / "realtime.md").read_text()
    ((row,), missing) = rt.make_realtime_table("ci", tmp_path / "tables", store, jobs=1, progress=False)
    assert missing == [] and "Left out" not in (tmp_path / "tables" / "realtime.md").read_text()
    assert row["strehl_realtime"] == row["strehl_ideal"] and row["realtime_delay_frames"] == 0  # 0.05 ms steps
    # one extra frame (4 ms) costs the integrator more than 0.01 of Strehl at ci: its budget is the frame
    slow = store.load(rt.realtime_specs("ci")["budget"][0].key())
    assert slow.summary["realtime_delay_frames"] == 1
    assert row["latency_budget_ms"] == (2.0 if slow.summary["strehl_h"] < row["strehl_ideal"] - 0.01 else 4.0)
    assert "latency_budget_ms" in (tmp_path / "tables" / "realtime.md").read_text()
    assert row["strehl_by_latency_ms"].split()[0] == f"4:{slow.summary['strehl_h']:.4f}"
    # the theoretical bound's ideal run is not stored yet: --stored-only draws without it and says so
    assert [(sp.controller, sp.realtime) for sp in rt.draw_fig8("ci", tmp_path / "f2", store, stored_only=True)[1]] \
        == [("theoretical", "off")]
    path, missing = rt.draw_fig8("ci", tmp_path / "figures", store, jobs=1, progress=False)
    assert path.name == "fig8_strehl_vs_speedup.png" and path.stat().st_size > 10_000 and missing == []
