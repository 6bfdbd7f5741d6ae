"""``python -m suite.tools.pets_runaway [--scenario S] [--seeds 0,1,2] [--tap FRAME]``: does the model a PETS
loop ran on predict whether it runs away, and along which KL modes? (issue 22's yardstick
for the runaways).

PETS retrains after every episode, in the evaluation too (the runner calls ``end_episode``
every ``episode_frames``); at ``ci`` some mag9 seeds ran away 20–30 frames after the model of
frame 2000 (with a 1600-frame window, the first that no longer held episodes 0–1), and a
mag10 seed right after its first model. For each seed the stored ``ci`` run is recomputed the way
the store computed it (its spec, settings and thread count; the tool checks that the
replay gives the stored Strehl and runaway frame), with two taps: the controller at the
tap frame (below), and every command from then on.

- Predicted: that controller's model and horizon-2 planner linearised along every KL mode,
  twice: the model's optimum (``pets_probe.linearised_planner``, around the window's oldest
  50 states, that function's convention) and CEM as it runs (around its last states), fitted
  to random two-sided perturbations of logged states (:func:`planner_gains`): the spectral
  radius ρ of the loop each mode makes with the plant; ρ ≥ 1 runs away, by a factor ρ per
  frame.
  With the modes coupled (:func:`coupled_radius`), the optimum's loop as one matrix.
- Measured: the commands' KL coefficients c = B⁺v from the tap on; per mode the growth per
  frame fitted to the log of its 10-frame rms over the last ``window`` frames before the
  runaway's onset (the first frame whose residual exceeds the turbulence; else the run's
  end), and its rms there over its rms in the first frames after the tap.

The tap is the first frame of the episode the loop was lost in (the model it ran on), or,
for a loop that holds, the first frame after learning.

``--refit F1,F2,…``: the models the stored run trained at those frames (ends of episodes),
refitted from its telemetry without a replay (:func:`refit`), each with the predictions and
the run's own held-out error next to the refit's (equal for ``model = "linear"``).

``--tap FRAME``: the predictions alone for the model a run holds at FRAME (e.g. 200, each
seed's first model), the replay stopped there. ``--plant-response``: with it, the coupled
optimum's loop also with the plant's measured response G (``suite.tools.wfs_response``:
the noisy WFS around an integrator's closed-loop residual) in place of the calibration's
G = 1 (:func:`loop_radius`). ``--set controller.KEY=VALUE``: with it, the replayed run's PETS
settings (e.g. more first-episode exploration, ``controller.explore_std_m=2e-7``). Every
tap also gives the law's loop with no plant response, its own recursion on past commands.

The yardstick holds when the runs with a mode of ρ ≥ 1 are the runs that run away, and the
modes that grow are the ones predicted unstable, at about their ρ.
"""

import argparse
import copy
import json

import numpy as np
import torch

from controllers.base import get_controller
from scenarios import parse_override
from suite.store import RunSpec, RunStore

from .pets_probe import _closed_loop_radius, linearised_planner, mean_rollout

__all__ = ["replay", "planner_gains", "coupled_radius", "loop_radius", "modal_growth", "model_frame", "runaway_onset", "model_at", "log_window", "refit", "runaway_yardstick"]

BLOCK = 10  # frames per rms block of the measured growth


class _Tapped(Exception):
    """Ends a replay once the controller is tapped (``replay(..., stop=True)``)."""


def replay(spec: RunSpec, tap_frame: int, progress: bool = True, stop: bool = False):
    """Recompute ``spec`` as the store does, tapping its controller: (RunResult, the controller
    as it is when handed frame ``tap_frame`` (a deep copy), commands (n, n_act) m of frames
    ``tap_frame`` on, their frames (n,)). ``stop``: end at the tap (RunResult None, no commands)."""
    from suite.runner import run
    from suite.threads import fixed_threads
    from suite.tuning import resolve_settings
    cls = get_controller(spec.controller)
    scenario = spec.load()
    taps, act = {"commands": [], "frames": []}, cls.act

    def tapped(self, obs):
        if obs.frame == tap_frame:
            taps["controller"] = copy.deepcopy(self)
            if stop:
                raise _Tapped
        v = act(self, obs)
        if obs.frame >= tap_frame:
            taps["commands"].append(v[0].detach().double().cpu().numpy())
            taps["frames"].append(obs.frame)
        return v

    cls.act = tapped
    try:
        with fixed_threads(spec.threads):
            settings = resolve_settings(scenario, spec.controller, dict(spec.settings), spec.device)
            result = run(scenario, spec.controller, seed=spec.seed, frames=spec.frames, settings=settings,
                         device=spec.device, progress=progress)
    except _Tapped:
        result = None
    finally:
        cls.act = act
    return result, taps.get("controller"), np.array(taps["commands"]), np.array(taps["frames"])


def planner_gains(ctrl, planner=None, pairs: int = 100, amplitude: float = 0.03, seed: int = 0) -> dict:
    """The planner as it runs, linearised along each KL mode from two-sided random
    perturbations of the window's last ``pairs`` logged states (all modes and channels at
    once, ±``amplitude`` normalised units of image rms per mode and channel; the same
    sampling noise for both sides): per mode the least-squares gains g (8,) of a_t's mode
    coefficient on the mode's (v_{t−1}, a_{t−1}, a_{t−2}, a_{t−3}, r_t, r_{t−1}, r_{t−2},
    r_{t−3}), physical, and the radius of the loop that law makes with the plant
    (``pets_probe._closed_loop_radius``). ``planner(state (B, 8, H, W)) → a_t (B, n_act)`` m;
    None: the controller's CEM with its initial-mean rule (``previous``: a_{t−1} of the
    state; else 0). {"gain": (K, 8), "radius": (K,)}."""
    from controllers.pets.planner import plan
    x, _, sc = ctrl._dataset(ctrl.scales)
    base = x[-min(pairs, x.shape[0]):, :8]
    n, dtype = base.shape[0], base.dtype
    basis = ctrl.calibration.tensor("kl_basis", ctrl.device, torch.float64)  # (n_act, K)
    img = ctrl.grid.to_image(basis.T.to(dtype))  # (K, H, W): a unit coefficient of each mode, m
    size = img.pow(2).sum((-2, -1)).div(ctrl.grid.mask.sum()).sqrt()  # (K,) image rms over the actuators
    units = torch.tensor([sc.command] + [sc.action] * 3 + [sc.residual] * 4, dtype=torch.float64)
    gen = torch.Generator().manual_seed(seed)
    sign = torch.randint(0, 2, (n, img.shape[0], 8), generator=gen).to(dtype) * 2 - 1  # (n, K, 8)
    delta = torch.einsum("nkc,khw->nchw", sign * amplitude / size[None, :, None].to(dtype), img)
    u = sign.double() * amplitude / size[None, :, None].double() * units  # (n, K, 8) coefficients, physical
    if planner is None:
        def planner(state):
            initial = (ctrl.grid.to_vector(state[:, 1]) * sc.action if ctrl.settings.initial_mean == "previous"
                       else torch.zeros(state.shape[0], basis.shape[0], dtype=dtype))
            with torch.inference_mode():
                return plan(ctrl.model, ctrl.grid, ctrl.P, state, initial, sc, ctrl.cem,
                            torch.Generator().manual_seed(seed + 1))[:, 0]
    pinv = torch.linalg.pinv(basis)  # (K, n_act)
    da = (planner(base + delta).double() - planner(base - delta).double()) / 2 @ pinv.T  # (n, K)
    gain = np.stack([np.linalg.lstsq(u[:, k].numpy(), da[:, k].numpy(), rcond=None)[0] for k in range(u.shape[1])])
    return {"gain": gain, "radius": np.array([_closed_loop_radius(g) for g in gain])}


def coupled_radius(ctrl, samples: int = 50, amplitude: float = 0.3) -> dict:
    """The model's optimum linearised with the KL modes coupled: the Jacobians of the mean
    rollout (r̂_{t+1}, r̂_{t+2}) on all K modes of all 9 input channels, by central finite
    differences around the window's last ``samples`` states (averaged), give the optimal
    law a_t = −(Σ_h H_hᵀH_h)⁺ Σ_h H_hᵀ G_h s_t (H_h: the action's, G_h: the state's columns),
    and the loop it makes with the plant r_t = v_{t−2} (no turbulence) is the 5K-state
    companion form of v_t = v_{t−1} + a_t (:func:`loop_radius`); {"radius": its spectral
    radius, "law": (K, 8K)}.
    ``pets_probe.linearised_planner`` is the same with every mode on its own."""
    x, _, sc = ctrl._dataset(ctrl.scales)
    base = x[-min(samples, x.shape[0]):].clone()
    base[:, 8] = 0
    basis = ctrl.calibration.tensor("kl_basis", ctrl.device, torch.float64)
    k_modes = basis.shape[1]
    img = ctrl.grid.to_image(basis.T.to(base.dtype))  # (K, H, W) a unit coefficient, m
    size = float(img.pow(2).sum((-2, -1)).div(ctrl.grid.mask.sum()).sqrt().mean())
    units = [sc.command] + [sc.action] * 3 + [sc.residual] * 4 + [sc.action]
    pinv = torch.linalg.pinv(basis)  # (K, n_act)

    def rollout(inp):  # (2, K) KL coefficients of the member-mean r̂_{t+1}, r̂_{t+2}, m, mean over samples
        out = torch.stack(mean_rollout(ctrl, sc, inp))  # (2, S, H, W) normalised
        return (ctrl.grid.to_vector(out).double() * sc.residual @ pinv.T).mean(1)

    jac = np.zeros((2, k_modes, 9, k_modes))  # ∂(r̂_{t+1}, r̂_{t+2}) coefficients / ∂ input coefficients
    with torch.no_grad():
        for c in range(9):
            for k in range(k_modes):
                d = amplitude * img[k] / size  # normalised image of a coefficient amplitude·units[c]/size
                plus, minus = base.clone(), base.clone()
                plus[:, c] += d
                minus[:, c] -= d
                jac[:, :, c, k] = ((rollout(plus) - rollout(minus)) / (2 * amplitude * units[c] / size)).numpy()
    h = jac[:, :, 8]  # (2, K, K)
    g = jac[:, :, :8].reshape(2, k_modes, 8 * k_modes)
    law = -np.linalg.pinv(sum(h[i].T @ h[i] for i in range(2))) @ sum(h[i].T @ g[i] for i in range(2))
    return {"radius": loop_radius(law), "law": law}


def loop_radius(law: np.ndarray, plant: np.ndarray | None = None) -> float:
    """Spectral radius of the loop a law a_t = law · s_t (K, 8K) makes with the plant
    r_t = G·v_{t−2} (no turbulence) in KL coefficients, G (K, K) the residual's response to
    the command (``plant``; None: the calibration's G = 1). s_t = (v_{t−1}, a_{t−1}, a_{t−2},
    a_{t−3}, r_t … r_{t−3}) in terms of X_t = (v_{t−1}, …, v_{t−5}): a_{t−i} = v_{t−i} −
    v_{t−i−1}, r_{t−i} = G·v_{t−i−2}; v_t = v_{t−1} + a_t, a 5K-state companion form."""
    k_modes = law.shape[0]
    eye = np.eye(k_modes)
    g = eye if plant is None else np.asarray(plant, dtype=float)
    pick = np.zeros((4, 5))  # the command and the increments
    pick[0, 0] = 1
    for i in (1, 2, 3):
        pick[i, i - 1], pick[i, i] = 1, -1
    shift = np.zeros((4, 5))  # r_{t−i} = G·v_{t−i−2}
    for i in range(4):
        shift[i, 1 + i] = 1
    s_of_x = np.vstack([np.kron(pick, eye), np.kron(shift, g)])  # (8K, 5K)
    companion = np.zeros((5 * k_modes, 5 * k_modes))
    companion[:k_modes] = np.kron(np.eye(1, 5), eye) + law @ s_of_x
    companion[k_modes:, :-k_modes] = np.eye(4 * k_modes)
    return float(np.abs(np.linalg.eigvals(companion)).max())


def modal_growth(coefficients: np.ndarray, window: int) -> tuple[np.ndarray, np.ndarray]:
    """Per mode of ``coefficients`` (T, K), consecutive frames: the growth per frame, exp of
    the least-squares slope of log(rms of each block of BLOCK frames; of fewer when T < 4
    BLOCK, down to single frames) over the last ``window`` frames, and the last block's rms
    over the first block's. Both (K,)."""
    size = max(1, min(BLOCK, coefficients.shape[0] // 4))
    n = coefficients.shape[0] // size
    blocks = np.sqrt(np.mean(coefficients[-n * size:].reshape(n, size, -1) ** 2, axis=1))  # (n, K)
    last = blocks[-max(2, min(n, window // size)):]
    t = (np.arange(last.shape[0]) - (last.shape[0] - 1) / 2) * size
    slope = (t[:, None] * np.log(np.maximum(last, 1e-30))).sum(0) / (t ** 2).sum()
    return np.exp(slope), blocks[-1] / np.maximum(blocks[0], 1e-30)


def model_frame(onset: int | None, learning_frames: int, episode_frames: int) -> int:
    """The frame the model a loop ran on at ``onset`` was installed at: the start of the onset's
    episode (PETS retrains after every episode, the evaluation's too); with no runaway, the
    end of learning."""
    return learning_frames if onset is None else onset // episode_frames * episode_frames


def runaway_onset(residual_rms: np.ndarray, open_loop_rms: np.ndarray) -> int | None:
    """The first frame whose residual exceeds the open-loop turbulence, None if none: where a
    loop has run away. The run's ``unstable_frame`` looks only at the evaluation, so a loop
    lost while learning shows there as the evaluation's first checked frame."""
    over = np.flatnonzero(residual_rms > open_loop_rms)
    return int(over[0]) if over.size else None


def _predictions(ctrl, name: str, save: str | None, plant: np.ndarray | None = None) -> tuple[dict, np.ndarray, np.ndarray]:
    """The three linearisations of a tapped controller: (summary fields, per-mode radii of the
    optimum (K,), of CEM (K,)); ``save``: also ``torch.save`` it as DIR/``name``.pt.
    ``coupled_radius_alone``: the coupled law's loop with the plant's response set to 0, its
    own recursion on past commands (the exact model's deadbeat law gives 1: with nothing
    seen it neither grows nor decays).
    ``plant``: a measured response G (K, K) (``wfs_response``), the coupled optimum's loop
    with it as well (``coupled_radius_wfs``)."""
    if save:
        torch.save(ctrl, f"{save}/{name}.pt")
    radius, cem = linearised_planner(ctrl)["radius"], planner_gains(ctrl)["radius"]
    coupled = coupled_radius(ctrl)
    unstable = lambda r: [int(k) + 1 for k in np.flatnonzero(r >= 1)]  # KL mode numbers from 1
    fields = {"predicted_unstable_modes": unstable(radius), "max_radius": round(float(radius.max()), 3),
              "max_radius_mode": int(radius.argmax()) + 1, "coupled_radius": round(coupled["radius"], 3),
              "cem_unstable_modes": unstable(cem), "cem_max_radius": round(float(cem.max()), 3),
              "cem_max_radius_mode": int(cem.argmax()) + 1,
              "coupled_radius_alone": round(loop_radius(coupled["law"], np.zeros((radius.size, radius.size))), 3)}
    if plant is not None:
        fields["coupled_radius_wfs"] = round(loop_radius(coupled["law"], plant), 3)
    return fields, radius, cem


def model_at(scenario: str, seed: int, frame: int, progress: bool = True, save: str | None = None,
             plant: np.ndarray | None = None, settings: dict | None = None) -> dict:
    """The predictions alone for the model a ``ci`` PETS run (with ``settings``, PETS
    settings over the defaults) holds at ``frame`` (the replay stops there): per-mode radii
    of the optimum and of CEM, and the coupled optimum's (with ``plant``, a measured G, also
    with it)."""
    _, ctrl, _, _ = replay(RunSpec(scenario, "pets", "ci", seed, settings=settings or {}), frame, progress, stop=True)
    fields, _, _ = _predictions(ctrl, f"pets-{scenario}-seed{seed}-frame{frame}", save, plant)
    return {"scenario": scenario, "seed": seed, "tap_frame": frame, **fields}


def log_window(ctrl, slopes: torch.Tensor, commands: torch.Tensor, end: int) -> int:
    """Load a reset PETS controller's logs with frames [start, end) of a run's telemetry, as
    its ``act`` logged them (r_t = C·w_t, v_t the command it returned): slopes (N, B, n_slopes),
    commands (N, B, n_act); start = end − ``window_frames`` (0 with ``window_frames = 0``),
    returned. The controller then trains as it did at the end of frame end − 1."""
    window = ctrl.settings.window_frames
    start = max(0, end - window) if window else 0
    cap = end - start
    slots = torch.arange(start, end) % cap  # frame t lives in slot t mod capacity, as in act()
    ctrl.r_log = torch.empty(cap, *commands.shape[1:], dtype=ctrl.dtype)
    ctrl.v_log = torch.empty_like(ctrl.r_log)
    ctrl.r_log[slots] = (slopes[start:end].to(ctrl.dtype) @ ctrl.C.T)
    ctrl.v_log[slots] = commands[start:end].to(ctrl.dtype)
    ctrl.frames = end
    return start


def refit(scenario: str, seed: int, frames: list[int], settings: dict | None = None, store: RunStore | None = None,
          plant: np.ndarray | None = None) -> list[dict]:
    """The models a stored ``ci`` PETS run (``settings`` over the defaults) trained at the ends
    of episodes ``frames``, refitted from its telemetry (:func:`log_window`), each with the
    three linearisations of :func:`_predictions` and the run's own held-out NMSE beside the
    refit's: equal when the refit is the run's model (``model = "linear"``, least squares);
    the network's refit draws other initial weights."""
    from suite.calibration import calibrate
    from suite.errors import AobenchError
    from suite.telemetry import read_telemetry
    from suite.threads import fixed_threads
    from suite.tuning import resolve_settings
    store = store or RunStore()
    spec = RunSpec(scenario, "pets", "ci", seed, settings=settings or {})
    if not store.has(spec):
        raise AobenchError(f"--refit: {spec.label()} with {settings or 'the defaults'} is not in the store "
                           f"(aobench run {scenario} pets --profile ci --seed {seed} [--set controller.KEY=VALUE])")
    tel = read_telemetry(store.root / spec.key() / "telemetry.mcap")
    if not np.array_equal(tel["slopes_frame"], np.arange(len(tel["slopes_frame"]))):
        raise AobenchError("--refit: the run's telemetry is decimated (telemetry_every > 1): it needs every frame")
    ran = {e["fields"]["frames_end"]: e["fields"] for e in tel["events"] if e["kind"] == "episode_end"}
    scen = spec.load()
    out = []
    with fixed_threads(spec.threads):
        s = resolve_settings(scen, "pets", dict(spec.settings), spec.device)
        calib = calibrate(scen)
        slopes, commands = torch.as_tensor(tel["slopes"]), torch.as_tensor(tel["command"])
        for end in frames:
            if end not in ran:
                raise AobenchError(f"--refit {end}: not the end of an episode of this run ({', '.join(map(str, ran))})")
            ctrl = get_controller("pets")()
            ctrl.reset(calib, torch.Generator().manual_seed(seed), s)
            start = log_window(ctrl, slopes, commands, end)
            trained, stats = ctrl._train()
            ctrl._install(trained)
            fields, _, _ = _predictions(ctrl, f"pets-{scenario}-seed{seed}-refit{end}", None, plant)
            out.append({"scenario": scenario, "seed": seed, "trained_at": end, "window": [start, end],
                        "heldout_nmse": stats.get("heldout_nmse"), "run_heldout_nmse": ran[end].get("heldout_nmse"),
                        **fields})
    return out


def runaway_yardstick(scenario: str, seed: int, window: int = 100, store: RunStore | None = None,
                      progress: bool = True, save: str | None = None) -> dict:
    """One seed's prediction against its run (``ci`` PETS). The tap is the model the loop ran
    on when it ran away: the one installed at the start of that episode (learning or
    evaluation); for a loop that holds, the one installed at the end of learning."""
    store = store or RunStore()
    spec = RunSpec(scenario, "pets", "ci", seed)
    stored = store.get(spec, progress=progress)
    frames_npz = np.load(store.root / spec.key() / "frames.npz")
    onset = runaway_onset(frames_npz["residual_rms_m"][0], frames_npz["open_loop_rms_m"][0])
    proto = spec.load().protocol
    learn = proto.episodes * proto.episode_frames
    tap = model_frame(onset, learn, proto.episode_frames)
    result, ctrl, commands, frames = replay(spec, tap, progress)
    s = result.summary
    fields, radius, cem = _predictions(ctrl, f"pets-{scenario}-seed{seed}-frame{tap}", save)
    end = onset if onset is not None else frames[-1] + 1
    keep = (frames < end) & np.isfinite(commands).all(1)
    basis = ctrl.calibration.tensor("kl_basis", "cpu", torch.float64).numpy()
    c = commands[keep] @ np.linalg.pinv(basis).T  # (n, K) KL coefficients of the command, m
    growth, ratio = modal_growth(c, window)
    top = np.argsort(ratio)[::-1][:5]
    return {
        "scenario": scenario, "seed": seed, "strehl_h": s["strehl_h"], "unstable_frame": s["unstable_frame"],
        "stored_strehl_h": stored.summary["strehl_h"], "stored_unstable_frame": stored.summary["unstable_frame"],
        "runaway_onset": onset, "tap_frame": tap, **fields,
        "growing": [{"mode": int(k) + 1, "radius": round(float(radius[k]), 3), "cem_radius": round(float(cem[k]), 3),
                     "growth_per_frame": round(float(growth[k]), 4), "amplitude_ratio": round(float(ratio[k]), 2)}
                    for k in top],
    }


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m suite.tools.pets_runaway")
    p.add_argument("--scenario", default="mag9")
    p.add_argument("--seeds", default="0,1,2")
    p.add_argument("--window", type=int, default=100, help="frames before the runaway of the measured growth fit")
    p.add_argument("--json", action="store_true")
    p.add_argument("--save", metavar="DIR", help="also save the tapped controller there (torch.save)")
    p.add_argument("--tap", type=int, metavar="FRAME", help="only the predictions, for the model installed at FRAME")
    p.add_argument("--refit", metavar="F1,F2", help="the models the stored run trained at these frames, "
                   "refitted from its telemetry (no replay), with the predictions")
    p.add_argument("--plant-response", action="store_true",
                   help="with --tap or --refit: also the coupled optimum's loop with the WFS's measured response G "
                        "(suite.tools.wfs_response, around an integrator's residual, with noise)")
    p.add_argument("--set", action="append", default=[], metavar="controller.KEY=VALUE",
                   help="with --tap or --refit: a PETS setting of the run (e.g. controller.explore_std_m=2e-7)")
    args = p.parse_args(argv)
    overrides = {}
    for o in args.set:
        if not o.startswith("controller.") or (args.tap is None and args.refit is None):
            p.error(f"--set {o!r}: only controller.KEY=VALUE settings, with --tap or --refit")
        overrides.update(parse_override(o[len("controller."):]))
    for seed in (int(x) for x in args.seeds.split(",")):
        plant = None
        if args.plant_response and (args.tap is not None or args.refit is not None):
            from .wfs_response import wfs_response
            plant = wfs_response(args.scenario, "ci", seed)["G"]
        if args.refit is not None:
            for r in refit(args.scenario, seed, [int(x) for x in args.refit.split(",")], overrides, plant=plant):
                print(json.dumps(r) if args.json else
                      f"{args.scenario} seed {seed}, the model trained at frame {r['trained_at']} on frames "
                      f"{r['window'][0]}–{r['window'][1]}: held-out NMSE {r['heldout_nmse']} (the run's "
                      f"{r['run_heldout_nmse']}); coupled optimum ρ {r['coupled_radius']}, the law alone "
                      f"{r['coupled_radius_alone']}; unstable modes (ρ ≥ 1) {r['predicted_unstable_modes'] or 'none'}, "
                      f"max ρ {r['max_radius']} (mode {r['max_radius_mode']})"
                      + (f"; with the WFS's measured response ρ {r['coupled_radius_wfs']}" if plant is not None else ""))
            continue
        if args.tap is not None:
            r = model_at(args.scenario, seed, args.tap, save=args.save, plant=plant, settings=overrides)
            print(json.dumps(r) if args.json else
                  f"{args.scenario} seed {seed}, the model of frame {args.tap}: unstable modes (ρ ≥ 1) "
                  f"{r['predicted_unstable_modes'] or 'none'}, max ρ {r['max_radius']} (mode {r['max_radius_mode']}); "
                  f"CEM: {r['cem_unstable_modes'] or 'none'}, max ρ {r['cem_max_radius']} "
                  f"(mode {r['cem_max_radius_mode']}); coupled optimum ρ {r['coupled_radius']}"
                  + (f", with the WFS's measured response {r['coupled_radius_wfs']}" if plant is not None else "")
                  + f", with no plant response (the law's own recursion) {r['coupled_radius_alone']}")
            continue
        r = runaway_yardstick(args.scenario, seed, args.window, save=args.save)
        if args.json:
            print(json.dumps(r))
            continue
        same = (r["stored_strehl_h"], r["stored_unstable_frame"]) == (r["strehl_h"], r["unstable_frame"])
        print(f"{args.scenario} seed {seed}: Strehl {r['strehl_h']}, runaway at {r['unstable_frame']}, from frame "
              f"{r['runaway_onset']} on (residual above the turbulence); the model of frame {r['tap_frame']} on "
              f"(stored run: {r['stored_strehl_h']}, {r['stored_unstable_frame']}: "
              f"{'the same' if same else 'DIFFERENT'}); predicted unstable modes (ρ ≥ 1): "
              f"{r['predicted_unstable_modes'] or 'none'}, max ρ {r['max_radius']} (mode {r['max_radius_mode']}); "
              f"with CEM as it runs: {r['cem_unstable_modes'] or 'none'}, max ρ {r['cem_max_radius']} "
              f"(mode {r['cem_max_radius_mode']}); the optimum with the modes coupled: ρ {r['coupled_radius']}")
        print(f"  {'mode':>4s} {'ρ optimum':>9s} {'ρ CEM':>6s} {'growth/frame':>12s} {'rms ratio':>9s}   (the 5 modes that grew most)")
        for g in r["growing"]:
            print(f"  {g['mode']:4d} {g['radius']:9.3f} {g['cem_radius']:6.3f} {g['growth_per_frame']:12.4f} "
                  f"{g['amplitude_ratio']:9.2f}")


if __name__ == "__main__":
    main()
