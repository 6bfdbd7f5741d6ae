"""The one loop that couples a controller to the plant."""

from dataclasses import dataclass, field
import os
import time

import numpy as np
import torch
from tqdm.auto import tqdm

from controllers.base import Background, Observation, Transition, get_controller
from .calibration import calibrate
from .contrast import CONTRAST_BANDS, ContrastAccumulator, CoronagraphImager, band_mean
from .config import SEED_LIMIT, Scenario, to_dict
from .errors import AobenchError
from .metrics import find_instability, latency_summary, marechal_strehl, strehl_per_frame, voltage_reward
from .plant import Plant
from .realtime import ComputeSchedule
from .settings import controller_settings, resolve

__all__ = ["RunResult", "check_length", "run", "resolve_device"]


def resolve_device(device: str, available: bool = True) -> torch.device:
    """``device`` as a torch device; an unknown name is an error, and with ``available`` a
    CUDA device this machine lacks (False: only the name is checked, e.g. to read a CUDA run's key)."""
    if device not in ("cpu", "cuda") and not device.startswith("cuda:"):
        raise AobenchError(f"unknown device {device!r}; valid choices: cpu, cuda")
    if available and device.startswith("cuda") and not torch.cuda.is_available():
        raise AobenchError("--device cuda: no CUDA device is available on this machine")
    return torch.device(device)


@dataclass
class RunResult:
    """Summary (JSON-ready) plus per-frame arrays (B, T) of the whole run."""

    summary: dict
    residual_rms_m: np.ndarray
    open_loop_rms_m: np.ndarray
    latency_s: np.ndarray
    episodes: list = field(default_factory=list)
    commands: np.ndarray | None = None  # (T, B, n_record) of recorded actuators
    reward: np.ndarray | None = None  # (B, T) −‖C·w_t‖² in m²
    contrast: np.ndarray | None = None  # (B, M, M) raw contrast map, 2 px per λ/D (suite/contrast.py)


def check_length(scenario: Scenario, controller: str, frames: int | None = None, batch: int = 1) -> int:
    """The run's total frames (learning + transient + evaluation), checked before anything is
    computed: ``frames`` > 0 and the per-frame arrays (4 float64 columns a loop) within this
    machine's memory."""
    proto = scenario.protocol
    frames = proto.frames if frames is None else int(frames)
    if frames <= 0:
        raise AobenchError(f"--frames must be > 0, got {frames}")
    learn = proto.episodes * proto.episode_frames if get_controller(controller).learns else 0
    total = learn + proto.transient_frames + frames
    need = total * (4 * batch + 1) * 8
    have = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    if need > have:
        raise AobenchError(f"--frames {frames}: a run of {total} frames needs {need / 2 ** 30:.1f} GiB for its "
                           f"per-frame arrays, more than this machine's {have / 2 ** 30:.1f} GiB")
    return total


def _sync(device):
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def run(scenario: Scenario, controller: str, seed: int | None = None, frames: int | None = None,
        settings: dict | None = None, device: str = "cpu", batch: int = 1,
        shared_turbulence: bool = False, progress: bool = True, record_actuators=(),
        telemetry=None, realtime_delay_frames: int | None = None,
        background_frames: dict[str, int] | None = None) -> RunResult:
    """Run ``controller`` on ``scenario``; frames = learning episodes + transient + evaluation.

    Parameters
    ----------
    seed : overrides ``protocol.seed``. frames : overrides ``protocol.frames`` (evaluation).
    settings : the controller's settings, a ``Settings`` instance or a dict overriding the
        scenario's ``[controllers.<name>]``; a tuned placeholder (0) left is an error, so
        tuned settings come resolved (``suite.tuning.resolve_settings``).
    batch : independent loops stepped together (a list-valued setting gives one per loop).
    record_actuators : indices of actuators whose commands are kept every frame.
    telemetry : a :class:`suite.telemetry.TelemetryWriter` fed every frame (None: off).
    realtime_delay_frames : real-time mode (``suite.realtime``): the extra frames k of delay a
        step costs; the controller is called every k + 1 frames. None: the ideal loop (as
        k = 0, bit for bit), and no real-time fields in the summary.
    background_frames : real-time mode: per label of the controller's background work
        (identification, refits, training; ``controllers.base.Background``) the frames its
        result comes after it is asked for. None or 0: at once (the ideal loop).
    """
    dev = resolve_device(device)
    proto = scenario.protocol
    seed = proto.seed if seed is None else int(seed)
    if not 0 <= seed < SEED_LIMIT:
        raise AobenchError(f"--seed {seed}: must be in [0, 2^63)")
    check_length(scenario, controller, frames, batch)
    frames = proto.frames if frames is None else int(frames)
    cls = get_controller(controller)
    learn = proto.episodes * proto.episode_frames if cls.learns else 0
    if not isinstance(settings, cls.Settings):
        settings = controller_settings(cls, scenario.controllers.get(cls.name, {}), settings or {})
    cfg = resolve(cls, settings, learn)  # fills the learning budget; tuned values must be given
    calib = calibrate(scenario)
    plant = Plant(scenario.plant, batch=batch, seed=seed, device=dev, shared_turbulence=shared_turbulence)
    ctrl = cls()
    rng = torch.Generator(device=dev)
    rng.manual_seed((seed + 1_000_003) % 2 ** 64)
    ctrl.reset(calib, rng, cfg, device=dev, dtype=plant.dtype, batch=batch)
    background = ctrl.background = Background(background_frames)

    start_eval = learn + proto.transient_frames
    total = start_eval + frames
    res = np.empty((batch, total))
    ol = np.empty((batch, total))
    lat = np.empty(total)
    reward = np.empty((batch, total))  # −‖C·w_t‖² (m²): the paper's reward, for every controller
    dropped = torch.zeros(batch, dtype=torch.int64, device=dev)  # lenslet-frames below the WFS's flux floor
    recon = calib.tensor("reconstructor", dev, plant.dtype)
    rec = np.empty((total, batch, len(record_actuators))) if len(record_actuators) else None
    contrast = None
    if proto.contrast_every:
        imager = CoronagraphImager(plant.pupil.mask, plant.pupil.n, scenario.plant.science_wavelength_m, device=dev)
        contrast = ContrastAccumulator(imager, batch)
    episodes, prev = [], None
    diverged = np.full(batch, -1)  # first frame a loop's command was not finite
    k = 0 if realtime_delay_frames is None or cls.zero_delay else int(realtime_delay_frames)  # the bound stays ideal
    schedule = ComputeSchedule(k, torch.zeros(batch, calib.n_actuators, device=dev, dtype=plant.dtype))
    called = np.zeros(total, dtype=bool)  # frames the controller was handed
    bar = tqdm(range(total), desc=f"{scenario.name}/{controller}", unit="frame", delay=2.0,
               disable=None if progress else True, leave=False)
    phases = {0: "learning" if learn else "transient", learn: "transient", start_eval: "evaluation"}
    for t in bar:
        if telemetry is not None and t in phases:
            telemetry.event(t, "phase", phases[t])
        background.advance(t)  # a refit or training due by now is installed before the frame's step
        w = plant.measure()
        dropped += plant.wfs.dropped  # lenslets without a slope this frame (below the flux floor)
        reward[:, t] = voltage_reward(w @ recon.T).cpu().numpy()
        lat[t] = np.nan  # a frame the controller is busy for has no act() time
        if schedule.free(t):
            called[t] = True
            if prev is not None:
                ctrl.observe(Transition(prev[2], prev[0], prev[1], w))
            obs = Observation(t, w, plant.oracle if cls.privileged else None)
            _sync(dev)
            background.spent_s = 0.0
            t0 = time.perf_counter()
            v = ctrl.act(obs)
            _sync(dev)
            lat[t] = time.perf_counter() - t0 - background.spent_s  # the step's own time: background work is not on its path
            finite = torch.isfinite(v).all(dim=1)
            if not bool(finite.all()):  # a diverged loop: open it (zero command), mark it unstable
                lost = (~finite).cpu().numpy() & (diverged < 0)
                diverged[lost] = t
                v = torch.where(finite[:, None], v, torch.zeros_like(v))
            schedule.issue(t, v)
            prev = (w, v, t)
        v = schedule.command(t)  # the command that lands now, else the one the DM holds
        (plant.apply_now if cls.zero_delay else plant.apply)(v)
        res[:, t] = plant.rms(plant.residual_opd()).cpu().numpy()
        ol[:, t] = plant.rms(plant.turbulence_opd()).cpu().numpy()
        if contrast is not None and t >= start_eval and (t - start_eval) % proto.contrast_every == 0:
            contrast.add(plant.residual_opd())
        if rec is not None:
            rec[t] = plant.dm_command[:, list(record_actuators)].cpu().numpy()
        if telemetry is not None:
            telemetry.frame(t, w.cpu().numpy(), v.cpu().numpy(), res[:, t],
                            strehl_per_frame(res[:, t], scenario.plant.science_wavelength_m), lat[t], reward[:, t],
                            plant.wfs.dropped.cpu().numpy())
        if (t + 1) % proto.episode_frames == 0:
            ep = (t + 1) // proto.episode_frames - 1
            seg = res[:, t + 1 - proto.episode_frames: t + 1]
            strehl_ep = marechal_strehl(seg, scenario.plant.science_wavelength_m)
            if cls.learns:  # the bar stands still while the controller learns: say why (PETS: minutes)
                done = f"episode {ep}: {'Strehl' if batch == 1 else 'mean Strehl'} {np.mean(strehl_ep):.3f}"
                bar.set_postfix_str(done + ", learning…")
            background.now = t + 1  # the episode's work is asked for between frames t and t + 1
            stats = ctrl.end_episode(ep)
            if cls.learns:
                bar.set_postfix_str(done)
            episodes.append({"episode": ep, "frames_end": t + 1, "strehl_h": strehl_ep.tolist(),
                             "reward": reward[:, t + 1 - proto.episode_frames: t + 1].sum(1).tolist(),
                             **stats})
            if telemetry is not None:
                telemetry.event(t, "episode_end", ep, **{k: v for k, v in episodes[-1].items() if k != "episode"})
        plant.step()
    bar.close()

    unstable = find_instability(res, ol, proto.unstable_factor, proto.unstable_window,
                                start=max(proto.unstable_window, start_eval))
    unstable = np.where((diverged >= 0) & ((unstable < 0) | (diverged < unstable)), diverged, unstable)
    strehl = marechal_strehl(res[:, start_eval:], scenario.plant.science_wavelength_m)
    rms_nm = np.sqrt(np.mean(res[:, start_eval:] ** 2, axis=1)) * 1e9
    one = (lambda a: a[0]) if batch == 1 else (lambda a: list(a))
    summary = {
        "scenario": scenario.name, "profile": scenario.profile, "controller": controller,
        "seed": seed, "frames": frames, "transient_frames": proto.transient_frames,
        "learning_frames": learn, "device": str(dev), "batch": batch,
        "strehl_h": one([round(float(s), 5) for s in strehl]),
        "residual_rms_nm": one([round(float(r), 3) for r in rms_nm]),
        "open_loop_rms_nm": round(float(np.sqrt(np.mean(ol[:, start_eval:] ** 2)) * 1e9), 3),
        **latency_summary(lat[start_eval:][called[start_eval:]].tolist()),
        "stable": one([bool(u < 0) for u in unstable]),
        "unstable_frame": one([int(u) if u >= 0 else None for u in unstable]),
        "settings": to_dict(cfg),
        **ctrl.info(),
        **background.summary(),
        "n_actuators": calib.n_actuators, "n_modes": calib.n_modes,
        "wfs_dropped_fraction": one([round(float(d) / (total * plant.wfs.n_valid), 6) for d in dropped.cpu()]),
    }
    if realtime_delay_frames is not None:
        summary["realtime_delay_frames"] = k
        summary["realtime_called_fraction"] = round(float(called[start_eval:].mean()), 6)
        summary["realtime_background_frames"] = dict(sorted((background_frames or {}).items()))
    cmap = None
    if contrast is not None:
        cmap = contrast.contrast_map()
        r, scale = imager.radius_map(), scenario.plant.telescope.n_subapertures / 2 / 11.5
        summary["control_radius_lambda_d"] = scenario.plant.telescope.n_subapertures / 2
        summary["contrast_frames"] = contrast.frames
        for name, (lo, hi) in CONTRAST_BANDS.items():  # bands of the paper-size system, scaled
            summary[f"contrast_{name}"] = one([float(f"{v:.4g}") for v in band_mean(cmap, r, lo * scale, hi * scale)])
    if cls.learns:  # the learning curve: per episode Strehl, total reward and training stats
        summary["learning_curve"] = [e for e in episodes if e["frames_end"] <= learn]
    return RunResult(summary, res, ol, lat, episodes, rec, reward, cmap)
