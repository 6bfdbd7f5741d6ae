"""The closed-loop AO plant: atmosphere + DM + Shack-Hartmann with an exact frame delay.

Timing (docs/CONVENTIONS.md): at frame t the WFS sees r_t = φ_t + DM(a_t), where a_t is
the DM shape held during frame t. A command v_t passed to :meth:`Plant.apply` after
measuring w_t is held from frame t + delay on (delay = 2 in the paper): w_{t+2} is the
first measurement that shows it. Every array has the batch dimension first; several
independent loops are stepped at once.
"""

from collections import deque
import math

import numpy as np
import torch

from .config import PlantConfig
from .optics.atmosphere import Atmosphere, LayerSpec
from .optics.detector import photons_per_lenslet
from .optics.dm import DeformableMirror, active_actuators
from .optics.pupil import make_pupil
from .optics.shack_hartmann import ShackHartmann

__all__ = ["Plant", "Oracle", "build_pupil", "build_dm", "misregistration_shift"]


def build_pupil(cfg: PlantConfig):
    t = cfg.telescope
    return make_pupil(t.diameter_m, t.obstruction, t.n_subapertures, t.pupil_samples)


def misregistration_shift(cfg: PlantConfig) -> tuple[float, float]:
    """DM shift (x, y) in m: ``shift`` pitches towards ``angle_deg``."""
    pitch = cfg.telescope.diameter_m / cfg.telescope.n_subapertures
    th = math.radians(cfg.misregistration.angle_deg)
    amp = cfg.misregistration.shift * pitch
    return amp * math.cos(th), amp * math.sin(th)


def build_dm(cfg: PlantConfig, pupil, shift=(0.0, 0.0), device="cpu", dtype=torch.float32):
    n_act, pitch = cfg.n_actuators_side, pupil.subap_m
    active = active_actuators(n_act, pitch, cfg.telescope.diameter_m)
    return DeformableMirror(pupil.coords, n_act, pitch, cfg.dm.coupling, active, shift, device, dtype)


def layer_specs(cfg: PlantConfig) -> list[LayerSpec]:
    """Per-layer r0 = r0 · fraction^(−3/5) so that the layers add to r0."""
    a = cfg.atmosphere
    return [LayerSpec(a.r0_m * l.fraction ** (-3 / 5), l.speed_m_s, l.direction_deg, l.L0_m) for l in a.layers]


class Oracle:
    """What only the simulator knows: true OPDs and noise-free slopes. For metrics and
    privileged controllers (``theoretical``) only."""

    def __init__(self, plant: "Plant"):
        self._plant = plant

    def turbulence_opd(self) -> torch.Tensor:
        return self._plant.turbulence_opd()

    def residual_opd(self) -> torch.Tensor:
        return self._plant.residual_opd()

    def noiseless_slopes(self, command: torch.Tensor) -> torch.Tensor:
        """Noise-free slopes (B, n_slopes) of this frame's turbulence with ``command`` on the DM."""
        p = self._plant
        return p.wfs.measure(p.turbulence_opd() + p.dm.surface(command), noise=False)


class Plant:
    """Batched closed-loop plant of a :class:`PlantConfig`.

    Parameters
    ----------
    batch : number of independent loops. seed : seeds the atmosphere and the noise.
    shared_turbulence : all loops see the same turbulence (e.g. to compare gains).
    """

    def __init__(self, cfg: PlantConfig, batch: int = 1, seed: int = 0, device="cpu",
                 dtype=torch.float32, shared_turbulence: bool = False):
        self.cfg, self.batch, self.device, self.dtype = cfg, batch, torch.device(device), dtype
        self.dt = 1.0 / cfg.frame_rate_hz
        self.pupil = build_pupil(cfg)
        self.mask = torch.as_tensor(self.pupil.mask, device=self.device)
        self._mask_f = self.mask.to(dtype)
        self._n_mask = float(self.pupil.mask.sum())
        self.dm = build_dm(cfg, self.pupil, misregistration_shift(cfg), self.device, dtype)
        self.n_actuators = int(self.dm.index.numel())
        self._noise = torch.Generator(device=self.device)
        self._noise.manual_seed((int(seed) * 7919 + 17) % 2 ** 64)  # any seed in [0, 2^63)
        w = cfg.wfs
        self.wfs = ShackHartmann(self.pupil, w.wavelength_m, w.pixels, photons_per_lenslet(w.magnitude),
                                 w.read_noise_e, w.threshold_sigma * w.read_noise_e, w.photon_noise,
                                 self._noise, self.device, dtype)
        self._shared = shared_turbulence
        self.atmosphere = Atmosphere(layer_specs(cfg), self.pupil.n, self.pupil.pixel_m,
                                     1 if shared_turbulence else batch, seed, self.device, dtype)
        self.frame = 0
        zero = torch.zeros(batch, self.n_actuators, device=self.device, dtype=dtype)
        self.dm_command = zero  # a_t, held during the current frame
        self._queue = deque([zero] * (cfg.delay_frames - 1))
        self._turbulence = None
        self.oracle = Oracle(self)

    @property
    def n_slopes(self) -> int:
        return self.wfs.n_slopes

    # -- frame t -------------------------------------------------------------------
    def turbulence_opd(self) -> torch.Tensor:
        """Turbulence OPD φ_t (B, n, n) in m, zero outside the pupil."""
        if self._turbulence is None:
            opd = self.atmosphere.opd() * self._mask_f
            self._turbulence = opd.expand(self.batch, -1, -1) if self._shared else opd
        return self._turbulence

    def residual_opd(self) -> torch.Tensor:
        """Residual OPD r_t = φ_t + DM(a_t), (B, n, n) m, zero outside the pupil."""
        return (self.turbulence_opd() + self.dm.surface(self.dm_command)) * self._mask_f

    def measure(self) -> torch.Tensor:
        """Noisy WFS slopes w_t (B, n_slopes) in pixels."""
        return self.wfs.measure(self.residual_opd())

    def rms(self, opd: torch.Tensor) -> torch.Tensor:
        """Piston-removed rms over the pupil (B,) in m of an OPD (B, n, n) zero outside it."""
        mean = opd.sum(dim=(-2, -1)) / self._n_mask
        sq = (opd * opd).sum(dim=(-2, -1)) / self._n_mask
        return torch.sqrt(torch.clamp(sq - mean * mean, min=0.0))

    # -- commands ----------------------------------------------------------------
    def _saturate(self, command: torch.Tensor) -> torch.Tensor:
        s = self.cfg.dm.stroke_m
        return command.to(self.dtype).detach().clamp(-s, s)

    def apply(self, command: torch.Tensor):
        """Queue command v_t (B, n_actuators) m, clipped to ±stroke; held from frame t + delay on."""
        self._queue.append(self._saturate(command))

    def apply_now(self, command: torch.Tensor):
        """Zero-delay application (privileged controllers only): a_t = command, clipped to ±stroke."""
        self.dm_command = self._saturate(command)

    def step(self):
        """Advance to frame t + 1: move the layers, shift the delay line."""
        self.atmosphere.advance(self.dt)
        self._turbulence = None
        if self._queue:
            self.dm_command = self._queue.popleft()
        self.frame += 1
