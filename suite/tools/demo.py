"""The main job: every registered controller on one scenario, a Strehl table and a figure."""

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
from ..sweep import sweep  # noqa: E402

__all__ = ["demo", "format_table"]

COLUMNS = ("controller", "strehl_h", "residual_rms_nm", "latency_ms_p50", "latency_ms_p99", "stable")


def format_table(rows: list[dict]) -> str:
    head = f"{'controller':14s} {'Strehl H':>9s} {'rms nm':>8s} {'p50 ms':>8s} {'p99 ms':>8s}  stable"
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(f"{r['controller']:14s} {r['strehl_h']:9.4f} {r['residual_rms_nm']:8.1f} "
                     f"{r['latency_ms_p50']:8.3f} {r['latency_ms_p99']:8.3f}  {r['stable']}")
    return "\n".join(lines)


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

    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(11, 4), gridspec_kw={"width_ratios": [1, 2]})
    names = list(results)
    ax0.bar(names, [results[n].summary["strehl_h"] for n in names], color="tab:blue")
    ax0.set_ylabel("H-band Strehl (Maréchal)")
    ax0.set_ylim(0, 1)
    ax0.set_title(f"{s.name}, {profile} profile")
    for n, r in results.items():
        start = r.summary["learning_frames"]
        rms = r.frames["residual_rms_m"]
        t = np.arange(rms.shape[1] - start) / s.plant.frame_rate_hz
        ax1.plot(t, strehl_per_frame(rms[0, start:], s.plant.science_wavelength_m), lw=0.8, label=n)
    ax1.axvline(s.protocol.transient_frames / s.plant.frame_rate_hz, color="grey", ls=":", lw=1)
    ax1.set_xlabel("time since the loop closed (s); evaluation starts at the dotted line")
    ax1.set_ylabel("per-frame H-band Strehl")
    ax1.legend()
    fig.tight_layout()
    fig.savefig(out_dir / "strehl.png", dpi=120)
    plt.close(fig)
    print(f"wrote {out_dir / 'table.txt'}, {out_dir / 'summary.json'}, {out_dir / 'strehl.png'}")
    if report.failed:
        raise AobenchError(f"demo: {len(report.failed)} run(s) failed, left out of the table: {why}")
    return rows
