"""The main job: every registered controller on one scenario, a Strehl table and a figure."""

from dataclasses import replace
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from controllers.base import registry  # noqa: E402
from scenarios import load_scenario  # noqa: E402
from ..metrics import strehl_per_frame  # noqa: E402
from ..errors import AobenchError  # noqa: E402
from ..runner import resolve_device  # noqa: E402
from ..store import RunSpec, RunStore  # noqa: E402
from ..report.results import format_demo_table as format_table  # noqa: E402
from ..sweep import sweep  # noqa: E402

__all__ = ["demo", "format_table"]

def _seed_strehls(store, spec: RunSpec, run) -> list[float]:
    """The Strehl of ``spec``'s run and of the same run at the table's other seeds that the
    store already holds (none is computed for the figure)."""
    from ..report.plan import seeds_for
    out = [float(run.summary["strehl_h"])]
    for seed in seeds_for(spec.controller, spec.profile):
        other = replace(spec, seed=seed)
        if seed != spec.seed and store.has(other):
            out.append(float(store.get(other).summary["strehl_h"]))
    return out


def _strehl_bars(ax, strehls: dict[str, list[float]], title: str) -> None:
    """Horizontal bars, best on top: the mean Strehl over the stored seeds with its 95 %
    bootstrap interval (2 seeds or more), on an axis that spans the values (not 0 to 1), the
    integrator drawn as the baseline, each bar labelled with its difference from it."""
    from ..report.statistics import mean_interval
    stats = {n: mean_interval(v) for n, v in strehls.items()}
    names = sorted(stats, key=lambda n: stats[n]["mean"])
    means = np.array([stats[n]["mean"] for n in names])
    lo = np.array([stats[n]["lo"] if stats[n]["lo"] is not None else stats[n]["mean"] for n in names])
    hi = np.array([stats[n]["hi"] if stats[n]["hi"] is not None else stats[n]["mean"] for n in names])
    base = stats.get("integrator", {}).get("mean")
    colours = ["tab:grey" if n == "integrator" else "tab:blue" for n in names]
    y = np.arange(len(names))
    ax.barh(y, means, xerr=[means - lo, hi - means], color=colours, capsize=3, height=0.6)
    ax.set_yticks(y, [f"{n} ({len(strehls[n])} seed{'s' * (len(strehls[n]) > 1)})" for n in names], fontsize=8)
    span = max(hi.max() - lo.min(), 1e-3)
    ax.set_xlim(lo.min() - 0.15 * span, hi.max() + 0.45 * span)
    if base is not None:
        ax.axvline(base, color="black", ls="--", lw=1)
        ax.text(base, len(names) - 0.45, " integrator (baseline)", fontsize=8, va="bottom")
        for yi, n, m, h in zip(y, names, means, hi):
            if n != "integrator":
                ax.text(h + 0.02 * span, yi, f"{m - base:+.4f}", va="center", fontsize=8)
    ax.set_ylim(-0.6, len(names) + 0.2)
    ax.set_xlabel("H-band Strehl (Maréchal), mean and 95 % interval over seeds")
    ax.set_title(title, fontsize=10)


def demo(scenario: str, profile: str, out: str, seed: int = 0, device: str = "cpu", store=None) -> list[dict]:
    """Every registered controller on ``scenario`` through the run store (stored runs are reused)."""
    s = load_scenario(scenario, profile)
    resolve_device(device)  # a bad seed or device is one error line, not one per controller
    specs = [RunSpec(scenario, name, profile, seed, device=device) for name in sorted(registry())]
    for sp in specs:
        sp.config()
    out_dir = Path(out) / f"{scenario}-{profile}"
    out_dir.mkdir(parents=True, exist_ok=True)
    store = store or RunStore()
    report = sweep(specs, store.root)  # the runs the store lacks, one per core
    failed = {label for label, _ in report.failed}
    why = "; ".join(f"{label}: {message}" for label, message in report.failed)
    # a run that failed (PETS at ci without a C++ compiler) leaves its row out, then is the error
    results = {sp.controller: store.get(sp) for sp in specs if sp.label() not in failed}
    if not results:
        raise AobenchError(f"demo: every run failed: {why}")
    rows = [r.summary for r in results.values()]
    table = format_table(rows)
    print(f"{s.name} ({s.description}), profile {profile}, seed {seed}\n{table}")
    (out_dir / "summary.json").write_text(json.dumps(rows, indent=1))
    (out_dir / "table.txt").write_text(table + "\n")

    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(12, 4.2), gridspec_kw={"width_ratios": [1, 1.4]})
    _strehl_bars(ax0, {n: _seed_strehls(store, sp, results[n]) for n, sp in zip(results, (
        sp for sp in specs if sp.controller in results))}, f"{s.name}, {profile} profile")
    floor = 1.0
    for n, r in results.items():
        start = r.summary["learning_frames"]
        rms = r.frames["residual_rms_m"]
        t = np.arange(rms.shape[1] - start) / s.plant.frame_rate_hz
        strehl = strehl_per_frame(rms[0, start:], s.plant.science_wavelength_m)
        ax1.plot(t, strehl, lw=0.8, label=n)
        floor = min(floor, float(np.percentile(strehl[s.protocol.transient_frames:], 0.5)))
    ax1.axvline(s.protocol.transient_frames / s.plant.frame_rate_hz, color="grey", ls=":", lw=1)
    ax1.set_ylim(max(0.0, floor - 0.05), 1.0)  # the evaluation frames fill the axis; the closing transient is cut
    ax1.set_xlabel("time since the loop closed (s); evaluation starts at the dotted line")
    ax1.set_ylabel(f"per-frame H-band Strehl (seed {seed})")
    ax1.legend(fontsize=8, ncol=2)
    fig.tight_layout()
    fig.savefig(out_dir / "strehl.png", dpi=120)
    plt.close(fig)
    print(f"wrote {out_dir / 'table.txt'}, {out_dir / 'summary.json'}, {out_dir / 'strehl.png'}")
    if report.failed:
        raise AobenchError(f"demo: {len(report.failed)} run(s) failed, left out of the table: {why}")
    return rows
