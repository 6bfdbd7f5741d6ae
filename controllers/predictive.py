"""Shared frame of the POL predictive controllers (``lqg``, ``eof``).

Protocol (the same learning budget as PETS's episodes): for ``identification_frames``
(0: the whole learning budget, ``protocol.episodes × episode_frames``) the controller
*is* the integrator with the tuned integrator gain, and records POL telemetry. At the
end of that window (counted in loop frames: a real-time step that skips frames records
fewer vectors, and still switches on time) it identifies its model (:meth:`identify`, as background work:
``controllers.base.Background``) and switches once the model is installed (:meth:`install`:
at once in the ideal loop); from then on every frame it predicts the turbulence d frames
ahead (:meth:`predict`) and sends

    v_t = (1 − k)·v_{t−1} + k·(−B·p̂_{t+d|t}),

with the loop gain (blend) k tuned per scenario like the integrator's gain. k < 1 damps
the loop through the WFS: the diffractive SH's optical gain is below 1 and falls with
flux, so a POL estimate contains (1 − g_opt) of the controller's own residual, and a
prediction that extrapolates amplifies it (``tests/test_predictive.py`` shows a full
k = 1 loop losing to a blended one at magnitude 10).
"""

from abc import abstractmethod
from dataclasses import dataclass

import torch

from suite.config import require
from .base import Controller, Observation, PerLoop, Settings, per_loop, per_loop_values, rounded
from .pseudo_open_loop import CommandHistory, PseudoOpenLoop

__all__ = ["PredictiveController", "PredictiveSettings", "ModalTelemetry"]


@dataclass(frozen=True)
class PredictiveSettings(Settings):
    """The settings every POL predictor shares (subclassed by each controller's settings)."""

    #: loop gain (blend) k, dimensionless; 0: tuned per scenario
    gain: PerLoop = 0.0
    #: integrator gain while identifying; 0: the integrator's tuned gain
    integrator_gain: PerLoop = 0.0
    #: frames of integrator telemetry before the switch; 0: the whole learning budget
    identification_frames: int = 0

    def check(self, key):
        for name in ("gain", "integrator_gain"):
            value = getattr(self, name)
            require(all(g >= 0 for g in per_loop_values(value)), f"{key}.{name}", f"must be ≥ 0, got {value}")
        require(self.identification_frames >= 0, f"{key}.identification_frames",
                f"must be ≥ 0 (0: the learning budget), got {self.identification_frames}")


class ModalTelemetry:
    """Ring buffer of the last ``capacity`` POL vectors, (B, capacity, n_modes)."""

    def __init__(self, batch: int, capacity: int, n_modes: int, device, dtype):
        self.buffer = torch.zeros(batch, capacity, n_modes, device=device, dtype=dtype)
        self.capacity, self.count = capacity, 0

    def append(self, p: torch.Tensor) -> None:
        self.buffer[:, self.count % self.capacity] = p
        self.count += 1

    def last(self, n: int) -> torch.Tensor:
        """The last n vectors in time order, oldest first: (B, n, n_modes)."""
        n = min(n, self.count, self.capacity)
        idx = torch.arange(self.count - n, self.count, device=self.buffer.device) % self.capacity
        return self.buffer[:, idx]


class PredictiveController(Controller):
    """Integrator while identifying, then a blended POL prediction (see the module docstring).

    Subclasses set ``Settings`` (a :class:`PredictiveSettings` subclass), implement
    :meth:`identify`, :meth:`install` and :meth:`predict`, and may override :meth:`telemetry_capacity`.
    """

    learns = True
    tunable = "gain"
    tune_grid = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0)
    borrowed = {"integrator_gain": "integrator"}
    budget_setting = "identification_frames"
    min_identification_frames = 50
    Settings = PredictiveSettings

    def reset(self, calibration, rng, settings, device="cpu", dtype=torch.float32, batch=1):
        super().reset(calibration, rng, settings, device, dtype, batch)
        n_id = settings.identification_frames
        require(n_id >= self.min_identification_frames, f"controllers.{self.name}.identification_frames",
                f"needs ≥ {self.min_identification_frames} frames of telemetry, got {n_id} "
                "(or 0 for the whole learning budget with protocol.episodes > 0)")
        self.identification_frames = n_id
        self.delay = calibration.delay_frames
        self.pol = PseudoOpenLoop(calibration, device, dtype)
        self.C = calibration.tensor("reconstructor", device, dtype)
        self.gain = per_loop(settings.gain, self.device, dtype)
        self.integrator_gain = per_loop(settings.integrator_gain, self.device, dtype)
        zero = torch.zeros(batch, calibration.n_actuators, device=device, dtype=dtype)
        self.command, self.history = zero, CommandHistory(self.delay, zero)
        self.telemetry = ModalTelemetry(batch, max(n_id, self.telemetry_capacity()), calibration.n_modes,
                                        device, dtype)
        self.switch_frame, self.identified, self.asked = None, False, False

    def telemetry_capacity(self) -> int:
        """Frames of POL telemetry the controller needs to keep (≥ identification_frames)."""
        return 0

    @abstractmethod
    def identify(self, telemetry: torch.Tensor):
        """The model fitted on POL telemetry (B, T, n_modes), oldest first; changes no loop state."""

    @abstractmethod
    def install(self, model) -> None:
        """Put an :meth:`identify` result into the loop (its filter state from the telemetry now)."""

    @abstractmethod
    def predict(self, pol: torch.Tensor) -> torch.Tensor:
        """Turbulence modes d frames ahead (B, n_modes) from this frame's POL vector."""

    def act(self, obs: Observation) -> torch.Tensor:
        pol = self.pol(obs.slopes, self.history.on_dm)
        self.telemetry.append(pol)
        if self.identified and self.switch_frame is None:
            self.switch_frame = obs.frame  # the first frame on the installed model
        self.frame = obs.frame
        if self.switch_frame is None:
            v = self.command - self.integrator_gain * (obs.slopes @ self.C.T)
            if not self.asked and obs.frame + 1 >= self.identification_frames:  # the window's last frame
                self.asked = True
                snapshot = self.telemetry.last(self.identification_frames)
                self.background.submit("identification", lambda: self.identify(snapshot), self._switch,
                                       next_frame=True)  # this frame's command is the integrator's
        else:
            target = -(self.predict(pol) @ self.pol.modes_to_command.T)
            v = (1 - self.gain) * self.command + self.gain * target
        self.command = v
        self.history.push(v)
        return v

    def _switch(self, model) -> None:
        self.install(model)
        self.identified = True

    def info(self) -> dict:
        return {"gain": rounded(self.gain), "integrator_gain": rounded(self.integrator_gain),
                "switch_frame": self.switch_frame}
