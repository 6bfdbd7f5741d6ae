"""``python -m suite.tools.error_budget CONTROLLER … [--scenario S] [--profile P] [--seed N] [--plot F]``:
where a stored run's residual is, and what its WFS made of it.

The replay: a stored run's telemetry holds the command v_t of every frame; the same commands
in a fresh plant with the run's seed give back the loop's residual OPD r_t (the atmosphere's
random stream depends on neither the commands nor the noise; the replay is checked against
the run's stored residual rms). Over the evaluation frames, r_t (piston removed, m) splits
orthogonally into

- the fitting error: what no DM command reaches (least squares on the plant's influence
  functions), the same for every controller on a seed;
- the DM's shapes outside the controlled KL modes;
- the controlled KL modes, coefficients a_t (least squares on the modes' surfaces, taken
  on those surfaces orthonormalised in KL order, so m of pupil rms; without
  misregistration they are the KL coefficients themselves).

What the controller was shown, the KL coefficients â_t = B⁺C·w_t of its residual voltages
(w_t the logged slopes), splits as â = g·(a + e) + n:

- e_t = B⁺C·w⁰_t − a_t, the WFS's error without noise (w⁰ the noise-free slopes of r_t):
  aliasing of the fitting error and of the uncontrolled shapes, the SH's non-linearity,
  and under misregistration the calibration's wrong model of the DM (C·D ≠ 1);
- g, the noisy WFS's gain on its noise-free view (least squares of â on â⁰ = a + e, per
  group of modes): a thresholded centre of gravity responds less in noise (wfs_response);
- n_t, the rest: the noise, uncorrelated with â⁰ by construction.

So ‖â‖² = g²·(‖a‖² + ‖e‖² + 2⟨a, e⟩) + ‖n‖². A loop that nulls what its WFS reports drives
a against e, ⟨a, e⟩ < 0: a smaller view bought with a larger true error. The reward
−‖C·w‖² = −‖B·â‖² weighs mode k by its voltages' ‖B_k‖² per m² of pupil rms (``weight``,
relative to the modes' mean), the Strehl by its pupil rms: a loop can trade one for the
other. Printed per controller and per group of KL modes, in nm of pupil rms (the cross
term 2⟨a, e⟩ in nm², signed); ``--plot`` draws the per-mode variances. Runs are read from
the store, never computed (``aobench sweep`` makes them).
"""

import argparse
import json

import numpy as np
import torch

from controllers.base import get_controller
from suite.calibration import calibrate
from suite.errors import AobenchError
from suite.plant import Plant
from suite.threads import fixed_threads

__all__ = ["ModalSplit", "replay_residuals", "view_split", "error_budget", "mode_groups", "GROUPS"]

#: KL mode numbers from 1, inclusive; None: the last controlled mode (groups past it are dropped)
GROUPS = ((1, 2), (3, 9), (10, 30), (31, 100), (101, 250), (251, None))


def mode_groups(n_modes: int) -> list[tuple[int, int]]:
    """GROUPS of a basis of ``n_modes`` KL modes: (first, last) from 1, inclusive."""
    out = []
    for first, last in GROUPS:
        if first > n_modes:
            break
        out.append((first, n_modes if last is None else min(last, n_modes)))
    if out[-1][1] < n_modes:
        out[-1] = (out[-1][0], n_modes)
    return out


class ModalSplit:
    """The split of residual OPDs and slopes of one plant (float64 matrices).

    ``plant`` gives the true DM (with its misregistration) and the WFS; ``calib`` the KL
    voltages B (n_act, K) and the reconstructor C (n_act, n_slopes) the controllers use.
    """

    def __init__(self, plant: Plant, calib):
        self.plant = plant
        self.inside = plant.mask.flatten()
        eye = torch.eye(plant.n_actuators, dtype=plant.dtype, device=plant.device)
        f = torch.cat([plant.dm.surface(eye[i:i + 64]).flatten(1)[:, self.inside]
                       for i in range(0, plant.n_actuators, 64)]).double().T.cpu()  # (n_pix, n_act)
        f = f - f.mean(0)  # piston removed: the rms the Strehl sees
        u, s, _ = torch.linalg.svd(f, full_matrices=False)
        self.dm_basis = u[:, s > 1e-9 * s[0]]  # orthonormal (n_pix, r): every DM shape
        self.kl = torch.as_tensor(calib.kl_basis, dtype=torch.float64)  # B (n_act, K)
        self.n_pix = float(self.inside.sum())
        # the modes' surfaces on this DM, F·B/√n_pix = Q·R (Gram–Schmidt in KL order, diag R > 0):
        # coefficients in Q are m of pupil rms exactly; without misregistration R = 1
        q, r = torch.linalg.qr(f @ self.kl / self.n_pix ** 0.5)
        sign = torch.sign(torch.diagonal(r))
        self.modes, self.to_pupil = q * sign, r * sign[:, None]  # (n_pix, K), (K, K)
        self.kl_pinv = torch.linalg.pinv(self.kl)  # (K, n_act)
        self.view = self.kl_pinv @ torch.as_tensor(calib.reconstructor, dtype=torch.float64)  # B⁺C (K, n_slopes)

    def split(self, residual: torch.Tensor, slopes: torch.Tensor) -> dict[str, np.ndarray]:
        """Per frame of ``residual`` (N, n, n) m and its logged ``slopes`` (N, n_slopes) px:
        variances (N,) m² of the residual, the fitting error and the uncontrolled DM shapes;
        the coefficients (N, K) m of the truth a, the view â and the noise-free view â⁰ on the
        modes' surfaces orthonormalised in KL order (B⁺C·w carried by R: m of pupil rms on
        this DM, the KL coefficients themselves without misregistration); the view's KL
        coefficients B⁺C·w (N, K) m; and the reward −‖C·w‖² (N,) m²."""
        noiseless = self.plant.wfs.measure(residual, noise=False).double().cpu()
        r = residual.flatten(1)[:, self.inside].double().cpu()
        r = r - r.mean(1, keepdim=True)
        dm = r @ self.dm_basis  # (N, r) coordinates of the DM-reachable part
        a = r @ self.modes / self.n_pix ** 0.5  # least squares on the modes' surfaces
        seen_kl = slopes.double().cpu() @ self.view.T  # B⁺C·w, KL coefficients
        seen = seen_kl @ self.to_pupil.T
        total = r.pow(2).sum(1) / self.n_pix
        reach = dm.pow(2).sum(1) / self.n_pix
        voltage = seen_kl @ self.kl.T  # C·w (N, n_act): C = B(DB)⁺, so B·B⁺C·w = C·w
        return {"residual": total.numpy(), "fitting": (total - reach).clamp(min=0).numpy(),
                "uncontrolled": (reach - a.pow(2).sum(1)).clamp(min=0).numpy(),
                "true": a.numpy(), "seen": seen.numpy(), "seen_kl": seen_kl.numpy(), "clean": (noiseless @ self.view.T @ self.to_pupil.T).numpy(),
                "reward": -voltage.pow(2).sum(1).numpy()}


def view_split(true: np.ndarray, seen: np.ndarray, clean: np.ndarray) -> dict[str, float]:
    """Of KL coefficients (N, k) m: the rms (m) of the truth a, the view â and the WFS's error
    e = â⁰ − a; the gain g = ⟨â, â⁰⟩ / ‖â⁰‖² and the noise n = â − g·â⁰ (rms, m); 2⟨a, e⟩ (m²)."""
    e = clean - true
    g = float((seen * clean).sum() / (clean * clean).sum())
    rms = lambda c: float(np.sqrt(np.square(c).sum(1).mean()))
    return {"true": rms(true), "seen": rms(seen), "wfs_error": rms(e), "gain": g, "noise": rms(seen - g * clean),
            "cross": 2 * float((true * e).sum(1).mean())}


def replay_residuals(plant: Plant, commands: np.ndarray, start: int, zero_delay: bool = False, chunk: int = 128):
    """Yield (first frame, residual OPDs (N, n, n) m) of frames ``start``… of a loop that
    applied ``commands`` (T, 1, n_act) m, in the order the runner does (suite/runner.py)."""
    apply = plant.apply_now if zero_delay else plant.apply
    kept, first = [], start
    for t in range(commands.shape[0]):
        apply(torch.as_tensor(commands[t], device=plant.device, dtype=plant.dtype))
        if t >= start:
            kept.append(plant.residual_opd()[0])
            if len(kept) == chunk:
                yield first, torch.stack(kept)
                kept, first = [], t + 1
        plant.step()
    if kept:
        yield first, torch.stack(kept)


def _stored(spec, store):
    if not store.has(spec):
        raise AobenchError(f"no stored run of {spec.controller} on {spec.scenario} ({spec.profile}, seed {spec.seed}) "
                           f"in {store.root}: make it first (aobench sweep --profile {spec.profile} --scenarios {spec.scenario} "
                           f"--controllers {spec.controller} --seeds {spec.seed}"
                           f"{', with the same settings and frames' if spec.settings or spec.frames else ''})")
    run = store.load(spec.key())
    if run.telemetry_path is None:
        raise AobenchError(f"run {run.key} has no telemetry: its commands cannot be replayed (a run restored "
                           "from the archive keeps none; recompute it with `aobench run … --force`)")
    return run


def error_budget(controller: str, scenario: str = "mag0", profile: str = "ci", seed: int = 0,
                 settings: dict | None = None, frames: int | None = None, store=None, per_mode: bool = False) -> dict:
    """The split above of the stored run's evaluation frames (``per_mode``: also the per-mode
    variances, m², under ``per_mode``), with its Strehl, the replay's largest relative error
    on the stored residual rms, and the stored and replayed rewards (µm² a frame). A
    zero-delay controller (``theoretical``) measured its slopes before its command landed,
    so its view and reward are NaN: only its residual splits."""
    from suite.store import RunSpec, RunStore, default_store_root
    from suite.telemetry import read_telemetry
    store = RunStore(default_store_root()) if store is None else store
    spec = RunSpec(scenario, controller, profile, seed, settings=dict(settings or {}), frames=frames)
    run = _stored(spec, store)
    s, summary = spec.load(), run.summary
    log = read_telemetry(run.telemetry_path)
    if not np.array_equal(log["command_frame"], np.arange(len(log["command_frame"]))):
        raise AobenchError(f"run {run.key}: its telemetry keeps every N-th frame, a replay needs every frame")
    commands = log["command"]
    plant = Plant(s.plant, seed=seed)
    cal = calibrate(s)
    modal = ModalSplit(plant, cal)
    start = summary["learning_frames"] + summary["transient_frames"]
    zero_delay = get_controller(controller).zero_delay
    parts, replay_error = [], 0.0
    stored_rms = run.frames["residual_rms_m"][0]
    with fixed_threads(spec.threads):  # the run's float sums, so the replay gives back its residual
        for first, residual in replay_residuals(plant, commands, start, zero_delay):
            n = residual.shape[0]
            rms = plant.rms(residual).double().cpu().numpy()
            replay_error = max(replay_error, float(np.max(np.abs(rms / stored_rms[first:first + n] - 1))))
            slopes = torch.as_tensor(log["slopes"][first:first + n, 0])
            if zero_delay:  # its slopes were measured before its command landed: not of this residual
                slopes = torch.full_like(slopes, float("nan"))
            parts.append(modal.split(residual, slopes))
    p = {k: np.concatenate([x[k] for x in parts]) for k in parts[0]}
    # the command's change per frame, on the same orthonormalised surfaces as a and â
    increment = (commands[start:, 0] - commands[start - 1:-1, 0]).astype(np.float64) @ modal.kl_pinv.numpy().T \
        @ modal.to_pupil.numpy().T
    kl = modal.kl.numpy()
    weight = np.square(kl).sum(0)  # ‖B_k‖²: the reward's weight of mode k per m² of its pupil rms
    nm = lambda var: round(float(np.sqrt(np.mean(var))) * 1e9, 1)

    def view(g):
        v = view_split(p["true"][:, g], p["seen"][:, g], p["clean"][:, g])
        return {"true_nm": round(v["true"] * 1e9, 1), "seen_nm": round(v["seen"] * 1e9, 1),
                "wfs_error_nm": round(v["wfs_error"] * 1e9, 1), "gain": round(v["gain"], 3),
                "noise_nm": round(v["noise"] * 1e9, 1), "cross_nm2": round(v["cross"] * 1e18, 1)}
    modes = []
    for first, last in mode_groups(cal.n_modes):
        g = slice(first - 1, last)
        modes.append({"modes": f"{first}-{last}", **view(g),
                      "increment_nm": round(float(np.sqrt(np.square(increment[:, g]).sum(1).mean())) * 1e9, 1),
                      "weight": round(float(weight[g].mean() / weight.mean()), 3),
                      "reward_share": round(float(np.square(p["seen_kl"][:, g] @ kl[:, g].T).sum(1).mean()
                                                  / -np.mean(p["reward"])), 3)})
    out = {"controller": controller, "scenario": scenario, "profile": profile, "seed": seed, "run": run.key,
           "strehl_h": summary["strehl_h"], "replay_error": float(f"{replay_error:.2g}"),
           "reward_um2": round(float(np.mean(p["reward"])) * 1e12, 3),
           "stored_reward_um2": round(float(np.mean(run.frames["reward"][0, start:])) * 1e12, 3),
           "residual_nm": nm(p["residual"]), "fitting_nm": nm(p["fitting"]), "uncontrolled_nm": nm(p["uncontrolled"]),
           **view(slice(None)), "modes": modes}
    if per_mode:
        out["per_mode"] = {k: np.square(p[k]).mean(0) for k in ("true", "seen")}
        out["per_mode"]["cross"] = 2 * (p["true"] * (p["clean"] - p["true"])).mean(0)
        out["per_mode"]["weight"] = weight
    return out


def _plot(rows: list[dict], path: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 3, figsize=(15, 4), sharex=True)
    for r in rows:
        k = np.arange(1, len(r["per_mode"]["true"]) + 1)
        line, = axes[0].loglog(k, r["per_mode"]["true"] * 1e18, label=f"{r['controller']}: true a")
        axes[0].loglog(k, r["per_mode"]["seen"] * 1e18, ls=":", color=line.get_color(), label=f"{r['controller']}: view â")
        axes[1].semilogx(k, r["per_mode"]["cross"] * 1e18, color=line.get_color(), label=r["controller"])
    axes[0].set(xlabel="KL mode", ylabel="variance (nm²)", title="true residual and the WFS's view")
    axes[1].axhline(0, color="k", lw=0.5)
    axes[1].set(xlabel="KL mode", ylabel="2⟨a, e⟩ (nm²)", title="truth against the WFS's noise-free error")
    w = rows[0]["per_mode"]["weight"]
    axes[2].loglog(np.arange(1, len(w) + 1), w / w.mean(), color="k", label="‖B_k‖² / mean")
    axes[2].set(xlabel="KL mode", ylabel="relative weight", title="the reward −‖C·w‖²'s weight per nm² of a mode")
    for ax in axes:
        ax.legend(fontsize=7)
    r = rows[0]
    fig.suptitle(f"{r['scenario']} ({r['profile']}), seed {r['seed']}: evaluation frames")
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m suite.tools.error_budget", description=__doc__.split("\n\n")[0])
    p.add_argument("controllers", nargs="+", metavar="CONTROLLER")
    p.add_argument("--scenario", default="mag0")
    p.add_argument("--profile", default="ci")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--plot", metavar="FILE.png", help="draw the per-mode variances")
    p.add_argument("--json", action="store_true", help="print the rows as JSON")
    a = p.parse_args(argv)
    try:
        if a.plot:  # a folder that cannot take the figure stops before the replays
            from pathlib import Path
            from suite.run_folder import check_folder
            check_folder(Path(a.plot).parent, "--plot", "the figure is written there")
        rows = [error_budget(c, a.scenario, a.profile, a.seed, per_mode=bool(a.plot)) for c in a.controllers]
    except AobenchError as e:
        raise SystemExit(f"error: {e}") from None
    if a.plot:
        _plot(rows, a.plot)
    if a.json:
        print(json.dumps([{k: v for k, v in r.items() if k != "per_mode"} for r in rows], indent=1))
        return
    print(f"{a.scenario} ({a.profile}), seed {a.seed}, evaluation frames; nm of pupil rms, cross terms in nm²")
    cols = ("strehl_h", "reward_um2", "residual_nm", "fitting_nm", "uncontrolled_nm", "true_nm", "seen_nm",
            "wfs_error_nm", "gain", "noise_nm", "cross_nm2", "replay_error")
    print(f"{'controller':12s} " + " ".join(f"{c.removesuffix('_nm'):>11s}" for c in cols))
    for r in rows:
        print(f"{r['controller']:12s} " + " ".join(f"{r[c]:11.4g}" for c in cols))
    print("per KL group: true a / view â / WFS error e (nm), gain g, noise n (nm), 2⟨a, e⟩ (nm²), "
          "increment (nm), reward weight, reward share")
    for r in rows:
        print(r["controller"])
        for m in r["modes"]:
            print(f"  {m['modes']:>8s}: {m['true_nm']:6.1f} / {m['seen_nm']:6.1f} / {m['wfs_error_nm']:6.1f}  "
                  f"{m['gain']:5.3f}  {m['noise_nm']:6.1f}  {m['cross_nm2']:9.1f}  {m['increment_nm']:6.1f}  "
                  f"{m['weight']:6.3f}  {m['reward_share']:5.3f}")


if __name__ == "__main__":
    main()
