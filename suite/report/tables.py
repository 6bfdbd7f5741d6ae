"""Result tables (CSV + Markdown) from stored runs, and the paper's claims checked on them.

strehl.csv    scenario, controller, seeds, H-band Strehl mean and 95 % BCa bootstrap interval
              over seeds (none for one seed; ``interval`` says "rough" below 5 seeds), fraction
              of stable runs, mean evaluation reward −‖C·w‖² per frame (µm²), the code version
              and the keys of the runs behind the row

Every row of every table names the ``code_version`` of its runs (two, space-separated, if it
mixes runs of two codes): ``aobench report check`` lists the rows whose code has changed since.
paired.csv    each claim's pair (a controller against its baseline): the Strehl difference
              paired over the seeds both have, its interval and verdict (suite/report/statistics.py)
differences.csv  every row against the integrator and against the best classical controller
              of its scenario (:data:`CLASSICAL`, by mean Strehl; itself left out), paired as above
learning.csv  learners: frames to pass the tuned integrator's mean episode reward, frames
              to converge (first episode after which every episode's reward stays within
              10 % of the last episode's, confirmed by at least one later episode),
              final-episode Strehl
latency.csv   controller, device: median over runs of the per-run p50 / p99 (ms)
contrast.csv  scenario, controller: mean raw contrast in the separation bands (λ/D at
              paper size, scaled by the control radius N_subap/2 for other sizes)
not_run.csv   the planned runs that are not in the tables: scenario, controller, seeds, reason
              ("needs a GPU", or "not run yet" for tables made with ``--stored-only``)
"""

import csv
import io
from pathlib import Path

import numpy as np

from ..contrast import CONTRAST_BANDS
from .statistics import mean_interval, paired_difference, verdict

__all__ = ["CLASSICAL", "ROW_KEYS", "best_classical", "code_versions", "keep_stale_rows", "with_written_rows", "build_tables", "write_tables", "read_table", "csv_text", "markdown_table", "check_claims",
           "integrator_episode_reward", "frames_to_pass", "frames_to_converge", "CLAIM_PAIRS"]

TABLES = ("strehl", "paired", "differences", "learning", "latency", "contrast")
#: the controllers a learned or predictive one is measured against: the best of them per scenario
CLASSICAL = ("integrator", "lqg", "eof")

#: (scenario, controller, baseline scenario, baseline) of every "X beats Y" claim
CLAIM_PAIRS = (*((s, "pets", s, "integrator") for s in ("mag0", "mag9", "mag10")),
               ("mag0-mr28", "pets", "mag0", "integrator"),
               *((s, c, s, "integrator") for c in ("lqg", "eof", "po4ao") for s in ("mag0", "mag10", "mag0-mr28")))


def code_versions(runs) -> str:
    """The ``code_version`` of the runs behind a row, space-separated if they differ."""
    return " ".join(sorted({r.config["code_version"] for r in runs}))


def _interval_label(stat: dict) -> str:
    return "none (one seed)" if stat["lo"] is None else ("rough (n < 5)" if stat["few_seeds"] else stat["method"])


def _pair_row(runs: dict, scen: str, ctrl: str, base_scen: str, base: str) -> dict | None:
    """``ctrl`` at ``scen`` against ``base`` at ``base_scen``: the Strehl difference paired over
    the seeds both have; None where they share none."""
    a = {r.summary["seed"]: first_loop(r.summary["strehl_h"]) for r in runs.get((scen, ctrl), [])}
    b = {r.summary["seed"]: first_loop(r.summary["strehl_h"]) for r in runs.get((base_scen, base), [])}
    seeds = sorted(set(a) & set(b))
    if not seeds:
        return None
    d = paired_difference([a[k] for k in seeds], [b[k] for k in seeds])
    return {"scenario": scen, "controller": ctrl, "baseline": f"{base}@{base_scen}", "seeds": d["n"],
            "delta_strehl": round(d["mean"], 4),
            "delta_lo": None if d["lo"] is None else round(d["lo"], 4),
            "delta_hi": None if d["hi"] is None else round(d["hi"], 4),
            "interval": _interval_label(d), "verdict": verdict(d)}


def _paired(runs: dict) -> list[dict]:
    """The :data:`CLAIM_PAIRS` rows of the paired table (pairs with runs on both sides)."""
    return [row for pair in CLAIM_PAIRS if (row := _pair_row(runs, *pair)) is not None]


def best_classical(strehl_rows: list[dict], scenario: str, but: str | None = None) -> str | None:
    """The :data:`CLASSICAL` controller with the highest mean Strehl at ``scenario`` (``but`` left out)."""
    rows = [r for r in strehl_rows if r["scenario"] == scenario and r["controller"] in CLASSICAL
            and r["controller"] != but]
    return max(rows, key=lambda r: r["strehl_mean"])["controller"] if rows else None


def _differences(runs: dict, strehl_rows: list[dict]) -> list[dict]:
    """Every (scenario, row) against the integrator and against the best other classical controller."""
    out = []
    for scen, ctrl in sorted(runs):
        for kind, base in (("integrator", "integrator"), ("best classical", best_classical(strehl_rows, scen, ctrl))):
            if base is not None and base != ctrl and (row := _pair_row(runs, scen, ctrl, scen, base)) is not None:
                out.append({**row, "baseline": base, "against": kind})
    return out


def first_loop(v):
    """A per-loop summary value (a list for a batch) of loop 0."""
    return v[0] if isinstance(v, list) else v


def integrator_episode_reward(runs) -> float | None:
    """Mean total reward of the integrator's evaluation episodes (its own runs, all seeds)."""
    vals = []
    for r in runs:
        start = r.summary["learning_frames"] + r.summary["transient_frames"]
        ep = _curve_episode_frames(r.learning_curve)
        vals += [first_loop(e["reward"]) for e in r.learning_curve if e["frames_end"] - ep >= start]
    return float(np.mean(vals)) if vals else None


def _evaluation_reward(run) -> float:
    """Mean per-frame reward (m²) of a run's evaluation window (loop 0)."""
    start = run.summary["learning_frames"] + run.summary["transient_frames"]
    return float(run.frames["reward"][0, start:].mean())


def frames_to_pass(curve: list, target: float) -> int | None:
    """Frames at the end of the first episode whose total reward beats ``target``."""
    for e in curve:
        if first_loop(e["reward"]) > target:
            return e["frames_end"]
    return None


def frames_to_converge(curve: list, plateau_from: int | None = None, tolerance: float = 0.10) -> int | None:
    """Frames at the end of the first episode after which every episode's reward stays within
    the plateau's band; None unless at least one later episode confirms it.

    The plateau is the episodes that start at or after frame ``plateau_from`` (a run's
    evaluation window; the last episode alone if None or fewer than two), its level their mean
    reward r̄, its band ± max(``tolerance``·|r̄|, 2 s), s their sample standard deviation: the
    episode-to-episode scatter of the turbulence, which a converged learner still shows
    (docs/notes/2026-12-19-frames-to-converge.md), so one episode's luck neither makes nor
    breaks convergence."""
    if len(curve) < 2:
        return None
    rewards = np.array([first_loop(e["reward"]) for e in curve])
    starts = np.array([e["frames_end"] for e in curve]) - _curve_episode_frames(curve)
    plateau = rewards[starts >= plateau_from] if plateau_from is not None else rewards[:0]
    level, spread = (plateau.mean(), 2 * plateau.std(ddof=1)) if len(plateau) > 1 else (rewards[-1], 0.0)
    ok = np.abs(rewards - level) <= max(tolerance * abs(level), spread)
    for i in range(len(curve) - 1):
        if ok[i:].all():
            return curve[i]["frames_end"]
    return None


def _curve_episode_frames(curve: list) -> int:
    return curve[0]["frames_end"] if curve else 1


def build_tables(runs: dict) -> dict[str, list[dict]]:
    """{table name: rows} from {(scenario, controller): [StoredRun]}."""
    strehl, learning, contrast, latency = [], [], [], {}
    for (scen, ctrl), rs in sorted(runs.items()):
        s = np.array([first_loop(r.summary["strehl_h"]) for r in rs])
        st = mean_interval(s)
        strehl.append({"scenario": scen, "controller": ctrl, "seeds": len(rs), "strehl_mean": round(float(s.mean()), 4),
                       "strehl_lo": None if st["lo"] is None else round(st["lo"], 4),
                       "strehl_hi": None if st["hi"] is None else round(st["hi"], 4), "interval": _interval_label(st),
                       "stable_fraction": round(float(np.mean([bool(first_loop(r.summary["stable"])) for r in rs])), 3),
                       "reward_per_frame_um2": round(float(np.mean([_evaluation_reward(r) for r in rs])) * 1e12, 3),
                       "code_version": code_versions(rs), "keys": " ".join(r.key for r in rs)})
        for r in rs:
            latency.setdefault((ctrl, r.summary["device"]), []).append(r)
        if "contrast_2_5" in rs[0].summary:
            contrast.append({"scenario": scen, "controller": ctrl, "seeds": len(rs), **{
                f"contrast_{b}": float(f"{np.mean([first_loop(r.summary[f'contrast_{b}']) for r in rs]):.4g}")
                for b in CONTRAST_BANDS}, "code_version": code_versions(rs)})
        curve_runs = [r for r in rs if r.summary.get("learning_curve")]
        target = integrator_episode_reward(runs.get((scen, "integrator"), []))
        if curve_runs:
            passes = [frames_to_pass(r.summary["learning_curve"], target) if target is not None else None
                      for r in curve_runs]
            # the whole curve (learning and evaluation episodes), the evaluation's as the plateau
            conv = [frames_to_converge(r.learning_curve, r.summary["learning_frames"] + r.summary["transient_frames"])
                    for r in curve_runs]
            learning.append({
                "scenario": scen, "controller": ctrl, "seeds": len(curve_runs),
                "budget_frames": curve_runs[0].summary["learning_frames"],
                "frames_to_pass_integrator": _median_or_none(passes),
                "passed_fraction": round(float(np.mean([p is not None for p in passes])), 3),
                "frames_to_converge": _median_or_none(conv),
                "final_episode_strehl": round(float(np.mean([first_loop(r.summary["learning_curve"][-1]["strehl_h"])
                                                             for r in curve_runs])), 4),
                "code_version": code_versions(curve_runs)})
    lat = [{"controller": c, "device": d, "runs": len(v),
            "latency_ms_p50": round(float(np.median([r.summary["latency_ms_p50"] for r in v])), 4),
            "latency_ms_p99": round(float(np.median([r.summary["latency_ms_p99"] for r in v])), 4),
            "code_version": code_versions(v)} for (c, d), v in sorted(latency.items())]
    return {"strehl": strehl, "paired": _paired(runs), "differences": _differences(runs, strehl), "learning": learning,
            "latency": lat, "contrast": contrast}


def _median_or_none(values):
    """Median over the runs that reached it, or None (written empty) if any did not."""
    if not values or any(v is None for v in values):
        return None
    return int(np.median(values))


#: the columns that name a row of each table (what :func:`keep_stale_rows` matches on)
ROW_KEYS = {"strehl": ("scenario", "controller"), "learning": ("scenario", "controller"),
            "contrast": ("scenario", "controller"), "paired": ("scenario", "controller", "baseline"),
            "differences": ("scenario", "controller", "against"), "latency": ("controller", "device")}


def with_written_rows(rows: list[dict], path, cols: tuple[str, ...], order=None) -> list[dict]:
    """``rows`` and the rows of the table written at ``path`` that none of them replaces (matched
    on ``cols``), sorted by ``order`` (default: those columns)."""
    path = Path(path)
    if not path.is_file() or not path.stat().st_size:
        return list(rows)
    have = {tuple(r[c] for c in cols) for r in rows}
    old = [r for r in read_table(path) if tuple(r.get(c) for c in cols) not in have]
    return sorted([*rows, *old], key=order or (lambda r: tuple(str(r.get(c)) for c in cols)))


def keep_stale_rows(tables: dict, folder) -> dict:
    """``tables`` with, from the tables in ``folder``, every row whose runs are not there
    (scenario and controller, see :data:`ROW_KEYS`): a row made by older code stays, under
    the ``code_version`` it names (``aobench report check`` lists it), until its runs are
    recomputed; the not-run rows it stands for leave ``not_run`` (a row with some of its seeds
    run keeps the rest listed there)."""
    folder, out = Path(folder), dict(tables)
    for name, cols in ROW_KEYS.items():
        out[name] = with_written_rows(tables.get(name, []), folder / f"{name}.csv", cols)
    fresh = {(r["scenario"], r["controller"]) for r in tables.get("strehl", [])}
    kept = {(r["scenario"], r["controller"]) for r in out.get("strehl", [])} - fresh  # the rows taken as written
    out["not_run"] = [r for r in tables.get("not_run", []) if (r["scenario"], r["controller"]) not in kept]
    return out


def csv_text(rows: list[dict]) -> str:
    if not rows:
        return ""
    buf = io.StringIO()
    columns = list(dict.fromkeys(c for r in rows for c in r))  # a kept row may predate a column: empty there
    w = csv.DictWriter(buf, fieldnames=columns, lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    return buf.getvalue()


def read_table(path) -> list[dict]:
    """A CSV written by :func:`write_tables`, numbers parsed (empty cells → None)."""
    def parse(v):
        if v == "":
            return None
        try:
            return int(v)
        except ValueError:
            try:
                return float(v)
            except ValueError:
                return v
    with open(path, newline="") as f:
        return [{k: parse(v) for k, v in row.items()} for row in csv.DictReader(f)]


def write_tables(tables: dict, out_dir, profile: str, command: str) -> list[Path]:
    """The CSVs, ``claims.csv`` and ``summary.md`` under ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    claims = check_claims(tables)
    for name, rows in {**tables, "claims": claims}.items():
        p = out / f"{name}.csv"
        p.write_text(csv_text(rows))
        paths.append(p)
    md = [f"# Result tables, `{profile}` profile", "", f"Made by `{command}` from the run store.", ""]
    order = sorted(tables, key=lambda n: (n != "strehl", n != "not_run", n != "stand_in"))  # what is missing right under the Strehl
    for name, rows in {**{n: tables[n] for n in order}, "claims": claims}.items():
        text = "every planned run is in the tables" if name == "not_run" and not rows else markdown_table(rows)
        md += [f"## {name}", "", text, ""]
    p = out / "summary.md"
    p.write_text("\n".join(md))
    return [*paths, p]


def markdown_table(rows: list[dict]) -> str:
    if not rows:
        return "(no runs)"
    cols = list(dict.fromkeys(c for r in rows for c in r))
    fmt = lambda v: "—" if v is None else str(v)  # noqa: E731
    return "\n".join(["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
                     + ["| " + " | ".join(fmt(r.get(c)) for c in cols) + " |" for r in rows])


def _strehl(tables, scen, ctrl):
    for r in tables["strehl"]:
        if r["scenario"] == scen and r["controller"] == ctrl:
            return r["strehl_mean"]
    return None


def _no_runs(tables, pairs) -> str:
    """Which of the (scenario, controller) pairs has no Strehl row, and why where the not-run
    table says: "pets at mag0: needs a GPU", else "pets at mag0: no runs"."""
    out = []
    for scen, ctrl in dict.fromkeys(pairs):
        if _strehl(tables, scen, ctrl) is None:
            why = sorted({r["reason"] for r in tables.get("not_run", [])
                          if r["scenario"] == scen and r["controller"] == ctrl})
            out.append(f"{ctrl} at {scen}: {', '.join(why) or 'no runs'}")
    return "; ".join(out) or "no paired seeds"


def _learning(tables, scen, ctrl, key):
    for r in tables["learning"]:
        if r["scenario"] == scen and r["controller"] == ctrl:
            return r[key], r["budget_frames"]
    return None, None


#: how close "close to the theoretical limit" is (H-band Strehl)
CLOSE_TO_LIMIT = 0.03


def check_claims(tables: dict) -> list[dict]:
    """The paper's claims (SPEC §5) and the suite's own, each: holds | fails | not measured.
    "X beats the integrator" holds only when the Strehl difference paired over seeds has a
    95 % interval above 0 (one seed: no interval, so it does not hold)."""
    out = []

    def claim(name, ok, detail):
        out.append({"claim": name, "status": "not measured" if ok is None else ("holds" if ok else "fails"),
                    "detail": detail})

    def beats(name, scen, ctrl, base_scen):
        """A "ctrl beats the integrator" claim holds when the paired interval is above 0."""
        row = next((r for r in tables.get("paired", []) if r["scenario"] == scen and r["controller"] == ctrl
                    and r["baseline"] == f"integrator@{base_scen}"), None)
        if row is None:
            return claim(name, None, _no_runs(tables, [(scen, ctrl), (base_scen, "integrator")]))
        interval = "no interval" if row["delta_lo"] is None else f"[{row['delta_lo']}, {row['delta_hi']}]"
        claim(name, row["delta_lo"] is not None and row["delta_lo"] > 0,
              f"{ctrl} {_strehl(tables, scen, ctrl)}, integrator {_strehl(tables, base_scen, 'integrator')}; "
              f"paired difference {row['delta_strehl']} {interval}, n = {row['seeds']} ({row['interval']})")

    for scen in ("mag0", "mag9", "mag10"):
        beats(f"pets beats the integrator at {scen}", scen, "pets", scen)
    p, t = _strehl(tables, "mag0", "pets"), _strehl(tables, "mag0", "theoretical")
    claim("pets is close to the theoretical limit at mag0", None if None in (p, t) else p >= t - CLOSE_TO_LIMIT,
          _no_runs(tables, [("mag0", "pets"), ("mag0", "theoretical")]) if None in (p, t)
          else f"pets {p}, limit {t}, tolerance {CLOSE_TO_LIMIT}")
    f, budget = _learning(tables, "mag0", "pets", "frames_to_pass_integrator")
    claim("pets passes the integrator's reward within about 1600 frames at mag0",
          None if budget is None else (f is not None and f <= 1600), f"frames to pass {f}, budget {budget}")
    f, budget = _learning(tables, "mag0", "pets", "frames_to_converge")
    claim("pets converges by about 4000 frames at mag0",
          None if budget is None else (f is not None and f <= 4000), f"frames to converge {f}, budget {budget}")
    beats("under 28 % MR pets beats the integrator without MR", "mag0-mr28", "pets", "mag0")
    for ctrl in ("lqg", "eof", "po4ao"):
        for scen in ("mag0", "mag10", "mag0-mr28"):
            beats(f"{ctrl} beats the integrator at {scen} (suite)", scen, ctrl, scen)
    best = {}
    for r in tables["strehl"]:
        best.setdefault(r["scenario"], []).append((r["strehl_mean"], r["controller"]))
    for scen, vals in sorted(best.items()):
        top = max(vals)
        claim(f"the theoretical limit is the best at {scen} (suite)",
              None if not any(c == "theoretical" for _, c in vals) else top[1] == "theoretical",
              f"best {top[1]} {top[0]}")
    return out
