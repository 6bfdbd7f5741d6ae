"""The real-time report: each controller at its measured speed, and fig. 8.

``realtime.csv`` (``aobench report realtime``), per scenario of :data:`SCENARIOS` and
controller: the ideal-mode Strehl, the real-time Strehl (``--realtime measured``: a step
costs the ideal run's p99 act() time), the extra delay k it got, and ``latency_budget_ms``:
the largest step time L of the grid L = (k + 1)·Δt, k in :data:`BUDGET_FRAMES`, whose
Strehl stays within :data:`BUDGET_TOLERANCE` of the ideal one (fixed-latency runs, seed 0;
Δt where even one extra frame loses more: a step within one frame costs nothing; none
where the ideal run itself is unstable). ``fig8``: Strehl against the compute
speed-up (:data:`SPEEDUPS`, then ideal) on ``mag0``, seed 0, with the 2 ms frame budget
marked as the speed-up at which each controller's step fits in one frame.

A real-time run whose step and background work (refits, training) each fit in one frame
(k = 0, every k_b = 0) is its ideal run exactly (the loop is the same, array for array:
``tests/test_realtime.py``), so where the ideal run's times give that the report takes the
ideal run instead of computing a copy. ``realtime_background_frames``: the k_b of each
label of background work, label:k_b.
"""

import sys
from pathlib import Path

import numpy as np

from ..store import RunSpec, RunStore, realtime_frames, realtime_label
from ..sweep import sweep
from .plan import CONTROLLERS, seeds_for
from .tables import code_versions, csv_text, first_loop, markdown_table, with_written_rows

__all__ = ["SCENARIOS", "SPEEDUPS", "BUDGET_FRAMES", "BUDGET_TOLERANCE", "realtime_specs", "fig8_specs",
           "make_realtime_table", "draw_fig8", "not_run_lines"]

SCENARIOS = ("mag0", "mag10")
SPEEDUPS = (1.0, 10.0, 100.0, 1000.0)
BUDGET_FRAMES = (1, 2, 4, 8)  # extra frames of the latency-budget grid
BUDGET_TOLERANCE = 0.01  # Strehl
#: the no-delay, no-noise bound is not a real-time controller: it stays ideal (its row shows both the same)
REALTIME_CONTROLLERS = tuple(c for c in CONTROLLERS if c != "theoretical")


def _frame_ms(profile: str) -> float:
    from scenarios import load_scenario
    return 1e3 / load_scenario("mag0", profile).plant.frame_rate_hz


def realtime_specs(profile: str) -> dict[str, list[RunSpec]]:
    """{"ideal", "measured", "budget"}: the runs of the table."""
    out = {"ideal": [], "measured": [], "budget": []}
    dt = _frame_ms(profile)
    for s in SCENARIOS:
        for c in REALTIME_CONTROLLERS:
            # PETS: seed 0 only; at its measured speed (k ≈ 80–160 frames) every run runs away
            for seed in seeds_for(c, profile)[:1] if c == "pets" else seeds_for(c, profile):
                ideal = RunSpec(s, c, profile, seed)
                out["ideal"].append(ideal)
                out["measured"].append(RunSpec(s, c, profile, seed, realtime="measured"))
            out["budget"] += [RunSpec(s, c, profile, 0, realtime="fixed", latency_ms=round((k + 1) * dt, 6))
                              for k in BUDGET_FRAMES]
    return out


def fig8_specs(profile: str) -> list[RunSpec]:
    return [RunSpec("mag0", c, profile, 0, **({"realtime": "measured", "compute_speedup": x} if x else {}))
            for c in CONTROLLERS for x in (*SPEEDUPS, None) if c in REALTIME_CONTROLLERS or x is None]


def _runs(specs, store: RunStore, jobs, progress, stored_only: bool, missing: list) -> dict[str, object]:
    """Compute what is missing (nothing with ``stored_only``: what is not stored is appended to
    ``missing``); {key: StoredRun} of the runs that exist."""
    if stored_only:
        missing += [sp for sp in specs if not store.has(sp)]
    else:
        report = sweep(specs, store.root, jobs=jobs, progress=progress)
        for label, msg in report.failed:
            print(f"aobench: run failed, left out of the report: {label}: {msg}", file=sys.stderr)
    return {sp.key(): store.load(sp.key()) for sp in specs if store.has(sp)}


def not_run_lines(missing: list[RunSpec]) -> list[str]:
    """One line per left-out run: scenario, controller, seed and real-time mode."""
    mode = lambda sp: "ideal" if sp.realtime == "off" else realtime_label(sp.realtime, sp.compute_speedup,  # noqa: E731
                                                                          sp.latency_ms)
    return [f"- {sp.scenario} {sp.controller} seed {sp.seed}, {mode(sp)}: not run yet (--stored-only)" for sp in missing]


def _delay(ideal, spec: RunSpec, frame_ms: float) -> int:
    """The most frames a measured real-time run of ``spec`` is late by, its step's k or a
    background k_b (the store's rule); 0: it is its ideal run."""
    _, k, background = realtime_frames(spec, ideal, 1e3 / frame_ms)
    return max([k, *background.values()])


def _needed(specs, have: dict, frame_ms: float) -> list[RunSpec]:
    """The measured specs late by a frame or more (the others are their ideal runs)."""
    out = []
    for sp in specs:
        ideal = have.get(sp.ideal().key())
        if sp.realtime != "measured" or ideal is None or _delay(ideal, sp, frame_ms) > 0:
            out.append(sp)
    return out


def _measured(sp: RunSpec, have: dict, frame_ms: float):
    """A measured spec's run: its own, or its ideal run where k = 0; None if neither exists."""
    ideal = have.get(sp.ideal().key())
    if ideal is not None and _delay(ideal, sp, frame_ms) == 0:
        return ideal
    return have.get(sp.key())


def _strehl(runs) -> float | None:
    return float(np.mean([first_loop(r.summary["strehl_h"]) for r in runs])) if runs else None


def make_realtime_table(profile: str, out_dir=None, store=None, jobs=None, progress=True,
                        stored_only=False, keep_stale=False) -> tuple[list[dict], list[RunSpec]]:
    """Run what is missing (nothing with ``stored_only``), write ``<out_dir>/realtime.{csv,md}``;
    the rows, and the runs left out (``stored_only``: not stored; the md lists them).
    ``keep_stale``: a row without stored runs keeps the row already written, under its code."""
    store = store or RunStore()
    specs = realtime_specs(profile)
    missing = []
    # the ideal runs first: every measured run reads its ideal run's latency
    have = _runs(specs["ideal"], store, jobs, progress, stored_only, missing)
    dt = _frame_ms(profile)
    # a budget needs a stable ideal run to stay close to (PETS diverges at mag10 at ci)
    budget = [sp for sp in specs["budget"] if (ideal := have.get(sp.ideal().key())) is not None
              and bool(first_loop(ideal.summary["stable"]))]
    have.update(_runs(_needed(specs["measured"], have, dt) + budget, store, jobs, progress, stored_only, missing))
    rows = []
    for s in SCENARIOS:
        for c in REALTIME_CONTROLLERS:
            pick = lambda group: [have[sp.key()] for sp in specs[group]  # noqa: E731
                                  if sp.scenario == s and sp.controller == c and sp.key() in have]
            ideal = pick("ideal")
            measured = [r for r in (_measured(sp, have, dt) for sp in specs["measured"]
                                    if sp.scenario == s and sp.controller == c) if r is not None]
            if not ideal or keep_stale and not measured:  # keep_stale: the written row stays until its runs exist
                continue
            ideal0 = first_loop(ideal[0].summary["strehl_h"])  # seed 0, as the budget runs
            grid = [(r.summary["realtime_latency_ms"], first_loop(r.summary["strehl_h"]))
                    for r in sorted(pick("budget"), key=lambda r: r.summary["realtime_latency_ms"])]
            budget = dt  # a step within one frame adds no delay
            for latency, strehl in grid:
                if strehl < ideal0 - BUDGET_TOLERANCE:
                    break
                budget = latency
            rows.append({
                "scenario": s, "controller": c, "seeds": len(ideal), "strehl_ideal": round(_strehl(ideal), 4),
                "strehl_realtime": round(_strehl(measured), 4) if measured else None,
                "latency_ms_p99": round(float(np.median([r.summary["latency_ms_p99"] for r in ideal])), 4),
                "realtime_delay_frames": int(np.median([r.summary.get("realtime_delay_frames", 0) for r in measured]))
                if measured else None,
                "realtime_background_frames": " ".join(
                    f"{label}:{k}" for label, k in measured[0].summary.get("realtime_background_frames", {}).items())
                or None if measured else None,
                "stable_realtime": all(bool(first_loop(r.summary["stable"])) for r in measured) if measured else None,
                "latency_budget_ms": budget if grid else None,
                "strehl_by_latency_ms": " ".join(f"{lat:g}:{s:.4f}" for lat, s in grid) or None,
                "code_version": code_versions([*ideal, *measured, *pick("budget")])})
    out = Path(out_dir or f"results/tables/{profile}")
    out.mkdir(parents=True, exist_ok=True)
    if keep_stale:
        position = {(s, c): i for i, (s, c) in enumerate((s, c) for s in SCENARIOS for c in REALTIME_CONTROLLERS)}
        rows = with_written_rows(rows, out / "realtime.csv", ("scenario", "controller"),
                                 order=lambda r: position.get((r["scenario"], r["controller"]), len(position)))
        kept = {(r["scenario"], r["controller"]) for r in rows}
        missing = [sp for sp in missing if (sp.scenario, sp.controller) not in kept]
    (out / "realtime.csv").write_text(csv_text(rows))
    command = f"aobench report realtime --profile {profile} --stored-only" + " --keep-stale" * keep_stale \
        if stored_only else f"make realtime PROFILE={profile}"
    (out / "realtime.md").write_text("\n".join([
        f"# Real-time mode, `{profile}` profile", "",
        f"Made by `{command}` from the run store. `strehl_realtime`: a step costs the ideal "
        f"run's p99 act() time, ⌈L/Δt⌉ − 1 extra frames (Δt = {dt:g} ms); `latency_budget_ms`: the largest step "
        f"time of the grid (k + 1)·Δt, k = {', '.join(map(str, BUDGET_FRAMES))}, within {BUDGET_TOLERANCE} of the "
        "ideal Strehl (seed 0); `strehl_by_latency_ms`: that grid's runs, L:Strehl.", "", markdown_table(rows), "",
        *(["Left out of the table:", "", *not_run_lines(missing), ""] if missing else [])]))
    return rows, missing


def draw_fig8(profile: str, out_dir=None, store=None, jobs=None, progress=True,
              stored_only=False) -> tuple[Path, list[RunSpec]]:
    """Strehl against compute speed-up on mag0, seed 0; the PNG's path, and the runs left
    out (``stored_only``: not stored, their points not drawn)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from .figures import COLORS
    store = store or RunStore()
    specs = fig8_specs(profile)
    missing = []
    have = _runs([sp for sp in specs if sp.realtime == "off"], store, jobs, progress, stored_only, missing)
    dt = _frame_ms(profile)
    have.update(_runs(_needed([sp for sp in specs if sp.realtime != "off"], have, dt), store, jobs, progress,
                      stored_only, missing))
    xs = [*SPEEDUPS, SPEEDUPS[-1] * 10]  # the last point: ideal
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    for c in CONTROLLERS:
        runs = {sp.compute_speedup if sp.realtime != "off" else None:
                (_measured(sp, have, dt) if sp.realtime != "off" else have.get(sp.key()))
                for sp in specs if sp.controller == c}
        if runs.get(None) is None:
            continue
        if c not in REALTIME_CONTROLLERS:
            ax.axhline(first_loop(runs[None].summary["strehl_h"]), color=COLORS[c], ls=":", label=f"{c} (bound)")
            continue
        ys = [first_loop(runs[x].summary["strehl_h"]) if runs.get(x) else np.nan for x in SPEEDUPS]
        ys.append(first_loop(runs[None].summary["strehl_h"]))
        ax.plot(xs, ys, "o-", color=COLORS[c], label=c)
        fits = runs[None].summary["latency_ms_p99"] / dt  # the speed-up at which a step fits in one frame
        if fits > 1:
            ax.axvline(fits, color=COLORS[c], ls="--", lw=0.8)
            ax.annotate(f"{c}: {dt:g} ms budget", (fits, 0.02), rotation=90, fontsize=7, color=COLORS[c],
                        xycoords=("data", "axes fraction"))
    ax.set_xscale("log")
    ax.set_xticks(xs, [f"{x:g}×" for x in SPEEDUPS] + ["ideal"])
    ax.set(xlabel="compute speed-up over this machine (1 thread)", ylabel="H-band Strehl (mag0, seed 0)",
           title=f"fig. 8: Strehl at the controller's real speed ({profile}, {1e3 / dt:g} Hz)", ylim=(0, 1))
    ax.legend(fontsize=8, loc="lower right")
    out = Path(out_dir or f"results/figures/{profile}")
    out.mkdir(parents=True, exist_ok=True)
    path = out / "fig8_strehl_vs_speedup.png"
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path, missing
