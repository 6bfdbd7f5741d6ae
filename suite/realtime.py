"""Real-time mode: a controller's compute time becomes loop delay.

Model of time (docs/REPORTING.md): frame t's slopes are read out at t·Δt. A controller
that finishes within one frame has its command land with the plant's delay (2 frames). A
step that takes L seconds (measured, divided by ``compute_speedup``) lands
k = ⌈L / Δt⌉ − 1 frames later than that, and while the controller computes it is handed
no new frame: it is next called at frame t + k + 1, with that frame's slopes (the latest),
and the DM holds the last command meanwhile. k is frozen per run (an integer), so a run
is reproducible.

Background work (identification, refits, training: ``controllers.base.Background``) of a
label whose slowest job in the ideal run took L_b is installed k_b = ⌈L_b / Δt⌉ − 1 frames
later than in the ideal loop (:func:`background_delays`), the loop running on meanwhile.
"""

import math
from collections import deque

__all__ = ["ComputeSchedule", "background_delays", "delay_frames", "REALTIME_MODES"]

#: off: ideal (compute takes no time); measured: L = the ideal run's p99 act() time; fixed: L given in ms
REALTIME_MODES = ("off", "measured", "fixed")


def delay_frames(latency_s: float, frame_rate_hz: float, compute_speedup: float = 1.0) -> int:
    """k = max(0, ⌈L / (speedup · Δt)⌉ − 1): the frames a step of L seconds adds to the delay."""
    if not (latency_s >= 0 and math.isfinite(latency_s)) or not compute_speedup > 0:
        raise ValueError(f"latency {latency_s} s and speed-up {compute_speedup} must be ≥ 0 and > 0")
    frames = latency_s / compute_speedup * frame_rate_hz
    return max(0, math.ceil(frames - 1e-9) - 1)  # 1e-9: a latency of exactly n frames is n, not n + 1


def background_delays(background_ms: dict[str, float], frame_rate_hz: float,
                      compute_speedup: float = 1.0) -> dict[str, int]:
    """k_b per label of background work, from its slowest job's time (ms) in the ideal run."""
    return {label: delay_frames(ms / 1e3, frame_rate_hz, compute_speedup) for label, ms in sorted(background_ms.items())}


class ComputeSchedule:
    """Which frames a controller of extra delay k is called at, and which command the DM
    gets at each frame: ``free(t)``, ``issue(t, v)`` after a call, ``command(t)`` every frame
    (the command that lands now, else the one held). k = 0 is the ideal loop exactly."""

    def __init__(self, k: int, zero):
        if k < 0:
            raise ValueError(f"extra delay {k} frames: must be ≥ 0")
        self.k, self.held, self._busy_until, self._pending = k, zero, 0, deque()

    def free(self, t: int) -> bool:
        return t >= self._busy_until

    def issue(self, t: int, command) -> None:
        self._pending.append((t + self.k, command))
        self._busy_until = t + self.k + 1

    def command(self, t: int):
        if self._pending and self._pending[0][0] == t:
            self.held = self._pending.popleft()[1]
        return self.held
