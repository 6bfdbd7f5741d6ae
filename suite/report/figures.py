"""The paper's figures (SPEC §5) from stored runs; each draws whichever controllers have runs.

fig2 learning curves at mag 0/9/10; fig3 one actuator's command; fig4 Strehl vs
magnitude; fig5 contrast maps and profiles at mag 0/9/10; fig6 learning curves under
MR; fig7 contrast under MR. Curves and maps use seed 0; fig4 averages all seeds.
"""

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..contrast import azimuthal_profile, separation_map  # noqa: E402
from .plan import MAGNITUDES, MISREGISTERED  # noqa: E402
from .statistics import mean_interval  # noqa: E402
from .tables import first_loop, integrator_episode_reward  # noqa: E402

__all__ = ["draw", "FIGURE_FILES"]

FIGURE_FILES = {"fig2": "fig2_learning_curves.png", "fig3": "fig3_actuator_time_series.png",
                "fig4": "fig4_strehl_vs_magnitude.png", "fig5": "fig5_contrast_magnitudes.png",
                "fig6": "fig6_learning_curves_mr.png", "fig7": "fig7_contrast_mr.png"}
COLORS = {"integrator": "tab:blue", "lqg": "tab:green", "eof": "tab:purple", "pets": "tab:red",
          "po4ao": "tab:orange", "theoretical": "black"}
DRAWN = tuple(COLORS)  # every figure draws whichever of these has runs
LEARNERS = ("lqg", "eof", "pets", "po4ao")
REWARD_UNIT = 1e12  # m² → µm²


def _learning_panel(ax_s, ax_r, runs, scen, title, baselines):
    """Per-episode Strehl (ax_s) and total reward (ax_r) of the learners, with the
    integrators' means as horizontal lines: baselines = [(label, scenario, style)]."""
    lows = []
    for label, base_scen, style in baselines:
        rs = runs.get((base_scen, "integrator"), [])
        if not rs:
            continue
        s = np.mean([first_loop(r.summary["strehl_h"]) for r in rs])
        ax_s.axhline(s, color=COLORS["integrator"], ls=style, lw=1.2, label=label)
        rew = integrator_episode_reward(rs)
        if rew is not None:
            ax_r.axhline(rew * REWARD_UNIT, color=COLORS["integrator"], ls=style, lw=1.2, label=label)
            lows.append(rew * REWARD_UNIT)
    for ctrl in LEARNERS:
        rs = runs.get((scen, ctrl), [])
        if not rs or not rs[0].summary.get("learning_curve"):
            continue
        curve = rs[0].summary["learning_curve"]
        x = [e["frames_end"] for e in curve]
        switch = rs[0].summary.get("switch_frame")
        if switch is not None and switch >= x[-1]:
            # identified on the whole budget: the curve is the integrator's; mark the evaluation Strehl
            ax_s.plot([x[-1]], [first_loop(rs[0].summary["strehl_h"])], "*", ms=11, color=COLORS[ctrl],
                      label=f"{ctrl} after the switch (evaluation)")
            continue
        ax_s.plot(x, [first_loop(e["strehl_h"]) for e in curve], "o-", color=COLORS[ctrl], ms=3, label=ctrl)
        ax_r.plot(x, [first_loop(e["reward"]) * REWARD_UNIT for e in curve], "o-", color=COLORS[ctrl], ms=3, label=ctrl)
    ax_s.set_title(title)
    ax_s.set_ylabel("episode H-band Strehl")
    ax_s.set_ylim(0, 1)
    ax_r.set_ylabel("episode total reward (µm²)")
    ax_r.set_xlabel("frames of learning (end of episode)")
    if lows:  # a diverging learner would squash the axis: keep 4× the integrator's level in view
        ax_r.set_ylim(4 * min(lows), 0)
    ax_s.legend(fontsize=7)


def _fig_learning(runs, scenarios, titles, baselines_for):
    fig, axes = plt.subplots(2, len(scenarios), figsize=(4.4 * len(scenarios), 6.8), squeeze=False, sharex=True,
                             layout="constrained")
    for j, scen in enumerate(scenarios):
        _learning_panel(axes[0, j], axes[1, j], runs, scen, titles[j], baselines_for(scen))
    return fig


def fig2(runs, profile):
    fig = _fig_learning(runs, list(MAGNITUDES), [f"guide star mag {m}" for m in MAGNITUDES.values()],
                        lambda scen: [("tuned integrator", scen, "--")])
    fig.suptitle(f"Learning curves vs the tuned integrator ({profile} profile, seed 0)")
    return fig


def fig6(runs, profile):
    fig = _fig_learning(runs, list(MISREGISTERED), [f"mag 0, {p} % misregistration" for p in MISREGISTERED.values()],
                        lambda scen: [("integrator with MR", scen, "--"), ("integrator without MR", "mag0", ":")])
    fig.suptitle(f"Learning curves under misregistration ({profile} profile, seed 0)")
    return fig


def fig3(runs, profile, frames=200):
    fig, ax = plt.subplots(figsize=(9, 3.8))
    act = None
    for ctrl in DRAWN:
        rs = runs.get(("mag0", ctrl), [])
        if not rs:
            continue
        r = rs[0]
        start = r.summary["learning_frames"] + r.summary["transient_frames"]
        cmd = r.frames["command"][start:start + frames, 0, 0] * 1e6
        rate = r.config["scenario"]["plant"]["frame_rate_hz"]
        ax.plot(np.arange(len(cmd)) / rate * 1e3, cmd, color=COLORS[ctrl], lw=1.5 if ctrl == "pets" else 1,
                ls="--" if ctrl == "theoretical" else "-", label=ctrl)
        act = r.summary.get("recorded_actuator")
    ax.set_xlabel("time in the evaluation window (ms)")
    ax.set_ylabel("DM command (µm)")
    ax.set_title(f"Command of the actuator nearest the pupil centre (#{act}), mag 0, {profile} profile")
    ax.legend(fontsize=8, ncol=5)
    return fig


def fig4(runs, profile):
    fig, ax = plt.subplots(figsize=(6, 4.2))
    mags = list(MAGNITUDES.values())
    for ctrl in DRAWN:
        pts = []
        for scen, mag in MAGNITUDES.items():
            rs = runs.get((scen, ctrl), [])
            if rs:
                st = mean_interval([first_loop(r.summary["strehl_h"]) for r in rs])
                lo, hi = (st["mean"], st["mean"]) if st["lo"] is None else (st["lo"], st["hi"])  # one seed: a point
                pts.append((mag, st["mean"], st["mean"] - lo, hi - st["mean"]))
            else:  # NaN breaks the line: no segment drawn across a magnitude without runs
                pts.append((mag, np.nan, 0.0, 0.0))
        if any(np.isfinite(p[1]) for p in pts):
            m, s, el, eh = map(np.array, zip(*pts))
            ax.errorbar(m, s, yerr=[el, eh], color=COLORS[ctrl], marker="o", capsize=3,
                        ls="--" if ctrl == "theoretical" else "-", label=ctrl + (" (limit)" if ctrl == "theoretical" else ""))
    ax.set_xticks(mags)
    ax.set_xlabel("guide-star magnitude")
    ax.set_ylabel("H-band Strehl (Maréchal)")
    ax.set_ylim(0, 1)
    ax.set_title(f"Strehl vs guide-star magnitude ({profile}; mean, 95 % interval over seeds)")
    ax.legend(fontsize=8)
    return fig


def _fig_contrast(runs, scenarios, titles, profile, suptitle):
    ctrls = [c for c in DRAWN
             if any(runs.get((s, c)) and runs[(s, c)][0].contrast is not None for s in scenarios)]
    fig, axes = plt.subplots(len(scenarios), len(ctrls) + 1, figsize=(2.6 * (len(ctrls) + 1) + 2, 2.7 * len(scenarios)),
                             squeeze=False, layout="constrained")
    im = None
    for i, scen in enumerate(scenarios):
        prof_ax, radius = axes[i, -1], None
        for j, ctrl in enumerate(ctrls):
            ax = axes[i, j]
            rs = runs.get((scen, ctrl), [])
            if not rs or rs[0].contrast is None:
                ax.axis("off")
                continue
            cmap = rs[0].contrast[0]
            r = separation_map(cmap.shape[-1])
            half = cmap.shape[-1] // 2 / 2.0
            radius = rs[0].summary["control_radius_lambda_d"]
            im = ax.imshow(np.log10(np.maximum(cmap, 1e-8)).T, origin="lower", cmap="inferno", vmin=-6, vmax=-1,
                           extent=(-half, half, -half, half))
            ax.add_patch(plt.Circle((0, 0), radius, fill=False, color="cyan", lw=0.7, ls="--"))
            ax.set_title(f"{ctrl}", fontsize=9)
            if j == 0:
                ax.set_ylabel(f"{titles[i]}\ny (λ/D)", fontsize=9)
            if i == len(scenarios) - 1:
                ax.set_xlabel("x (λ/D)", fontsize=9)
            c, p = azimuthal_profile(cmap, r, r_max=half)
            prof_ax.semilogy(c[1:], p[1:], color=COLORS[ctrl], ls="--" if ctrl == "theoretical" else "-", lw=1,
                             label=ctrl)  # the first bin is the coronagraph's dark core
        if radius is not None:
            prof_ax.axvline(radius, color="grey", ls=":", lw=1, label="control radius")
            prof_ax.set_ylim(1e-7, 2)
        prof_ax.set_xlabel("separation (λ/D)", fontsize=9)
        prof_ax.set_ylabel("raw contrast (azimuthal mean)", fontsize=9)
        prof_ax.legend(fontsize=6)
    if im is not None:
        fig.colorbar(im, ax=axes[:, -2], shrink=0.8, label="log10 raw contrast")
    fig.suptitle(suptitle)
    return fig


def fig5(runs, profile):
    return _fig_contrast(runs, list(MAGNITUDES), [f"mag {m}" for m in MAGNITUDES.values()], profile,
                         f"Raw coronagraphic contrast at three noise levels ({profile} profile, seed 0; "
                         "dashed circle: DM control radius)")


def fig7(runs, profile):
    scen = ["mag0", *MISREGISTERED]
    return _fig_contrast(runs, scen, ["no MR", *[f"MR {p} %" for p in MISREGISTERED.values()]], profile,
                         f"Raw coronagraphic contrast under misregistration ({profile} profile, seed 0)")


_DRAW = {"fig2": fig2, "fig3": fig3, "fig4": fig4, "fig5": fig5, "fig6": fig6, "fig7": fig7}


def draw(figure: str, runs: dict, profile: str, out_dir) -> Path:
    """Draw ``figure`` from {(scenario, controller): [StoredRun]} into ``out_dir``; the PNG's path."""
    fig = _DRAW[figure](runs, profile)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / FIGURE_FILES[figure]
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path
