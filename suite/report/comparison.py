"""``aobench compare``: controllers (or stored runs) side by side on the same scenarios.

Per scenario and controller: seeds n, mean H-band Strehl, residual rms (nm), the four
contrast bands and the median act() latency (p50, ms); then each controller against the
first (the baseline) as the paired difference of Strehl over the seeds both have
(:func:`suite.report.statistics.paired_difference`).
"""

import numpy as np

from ..contrast import CONTRAST_BANDS
from ..errors import AobenchError
from .statistics import paired_difference, verdict
from .tables import first_loop

__all__ = ["compare_controllers", "compare_runs", "format_comparison"]


def _row(scenario: str, label: str, runs) -> dict:
    s = [r.summary for r in runs]
    row = {"scenario": scenario, "controller": label, "n": len(s),
           "strehl_h": float(np.mean([first_loop(x["strehl_h"]) for x in s])),
           "residual_rms_nm": float(np.mean([first_loop(x["residual_rms_nm"]) for x in s])),
           "latency_ms_p50": float(np.median([x["latency_ms_p50"] for x in s]))}
    for band in CONTRAST_BANDS:
        if all(f"contrast_{band}" in x for x in s):
            row[f"contrast_{band}"] = float(np.mean([first_loop(x[f"contrast_{band}"]) for x in s]))
    return row


def _differences(scenario: str, baseline: str, by_seed: dict) -> list[dict]:
    """Every other controller against ``baseline`` on their common seeds."""
    out = []
    base = by_seed[baseline]
    for label, runs in by_seed.items():
        if label == baseline:
            continue
        seeds = sorted(set(base) & set(runs))
        d = paired_difference([first_loop(runs[k].summary["strehl_h"]) for k in seeds],
                              [first_loop(base[k].summary["strehl_h"]) for k in seeds])
        out.append({"scenario": scenario, "controller": label, "baseline": baseline, "seeds": seeds,
                    **{f"delta_strehl_{k}": v for k, v in d.items() if k in ("mean", "lo", "hi")},
                    "n": d["n"], "few_seeds": d["few_seeds"], "method": d["method"], "verdict": verdict(d)})
    return out


def compare_controllers(controllers, scenarios, seeds, profile: str, store, jobs=None, progress=True,
                        stored_only: bool = False) -> dict:
    """Run what is missing (through the store), then {"rows": [...], "differences": [...],
    "stand_ins": [...], "not_run": [...]}. A controller is a name or a table row's
    ``name[key=value,...]`` (``pets[model=linear]``); a run stored only at another thread
    count is read instead of computed (:func:`suite.report.plan.stand_in`) and listed.
    ``stored_only``: nothing runs; the runs not stored are listed in ``not_run`` and the
    differences pair the seeds both sides have."""
    from ..store import row_name
    from ..sweep import expand
    from .plan import NOT_RUN_YET, ensure, not_run_rows, stand_in, stand_in_rows
    if len(controllers) < 2:
        raise AobenchError("compare: give two or more controllers (the first is the baseline)")
    specs = expand(scenarios, controllers, seeds, profile)  # names and settings checked before anything runs
    controllers = list(dict.fromkeys(row_name(sp) for sp in specs))  # the names ensure() groups by
    specs = [stand_in(sp, store) for sp in specs]
    left = [(sp, NOT_RUN_YET) for sp in specs if stored_only and not store.has(sp)]
    specs = [sp for sp in specs if not stored_only or store.has(sp)]
    runs = ensure(specs, store, jobs, progress)
    if missing := len(specs) - sum(len(v) for v in runs.values()):
        raise AobenchError(f"compare: {missing} of {len(specs)} runs failed (listed above); nothing compared")
    rows, diffs = [], []
    for s in scenarios:
        by_seed = {c: {r.summary["seed"]: r for r in runs.get((s, c), [])} for c in controllers}
        rows += [_row(s, c, list(by_seed[c].values())) for c in controllers if by_seed[c]]
        if by_seed[controllers[0]]:
            diffs += _differences(s, controllers[0], {c: v for c, v in by_seed.items() if v})
    return {"rows": rows, "differences": diffs, "stand_ins": stand_in_rows(specs), "not_run": not_run_rows(left)}


def compare_runs(keys, store) -> dict:
    """Stored runs by key, side by side; the first is the baseline of the differences (one
    seed each: a difference, no interval), on the same scenario and profile only."""
    if len(keys) < 2:
        raise AobenchError("compare --runs: give two or more run keys (aobench runs lists them)")
    runs = [store.load(k) for k in keys]
    first = runs[0].summary
    for r in runs[1:]:
        if (r.summary["scenario"], r.summary["profile"]) != (first["scenario"], first["profile"]):
            raise AobenchError(f"compare --runs: run {r.summary['key']} is {r.summary['scenario']}/"
                               f"{r.summary['profile']}, the first is {first['scenario']}/{first['profile']}: "
                               "compare runs of one scenario and profile")
    labels = [f"{r.summary['controller']}:{r.summary['key'][:8]}" for r in runs]
    rows = [_row(r.summary["scenario"], label, [r]) for label, r in zip(labels, runs)]
    diffs = _differences(first["scenario"], labels[0], {label: {0: r} for label, r in zip(labels, runs)})
    return {"rows": rows, "differences": diffs}


def format_comparison(result: dict) -> str:
    bands = [b for b in CONTRAST_BANDS if all(f"contrast_{b}" in r for r in result["rows"])]
    head = (f"{'scenario':10s} {'controller':20s} {'n':>3s} {'Strehl H':>9s} {'rms nm':>8s} {'p50 ms':>8s}"
            + "".join(f" {'C ' + b.replace('_', '-') + ' λ/D':>12s}" for b in bands))
    lines = [head, "-" * len(head)]
    for r in result["rows"]:
        lines.append(f"{r['scenario']:10s} {r['controller']:20s} {r['n']:3d} {r['strehl_h']:9.4f} "
                     f"{r['residual_rms_nm']:8.1f} {r['latency_ms_p50']:8.3f}"
                     + "".join(f" {r[f'contrast_{b}']:12.3g}" for b in bands))
    if result["differences"]:
        lines += ["", "Strehl difference against the baseline, paired over seeds (95 % bootstrap interval):"]
        for d in result["differences"]:
            interval = ("" if d["delta_strehl_lo"] is None
                        else f" [{d['delta_strehl_lo']:+.4f}, {d['delta_strehl_hi']:+.4f}] {d['method']}")
            note = " < 5: a rough interval" if d["few_seeds"] and d["n"] >= 2 else ""
            lines.append(f"{d['scenario']:10s} {d['controller']} − {d['baseline']}: {d['delta_strehl_mean']:+.4f}"
                         f"{interval} (n = {d['n']}{note}): {d['verdict']}")
    for r in result.get("stand_ins", []):
        lines.append(f"({r['scenario']} {r['controller']} seed {r['seed']}: the stored {r['threads']}-thread run)")
    for r in result.get("not_run", []):
        lines.append(f"({r['scenario']} {r['controller']} seed{'s' if r['runs'] > 1 else ''} {r['seeds']}: {r['reason']})")
    return "\n".join(lines)
