"""``aobench report results``: the one writer of the result numbers a reader sees.

It reads the committed tables (``results/tables/<profile>/*.csv``) and the archived demo runs
(``results/archive/ci/``) and writes ``docs/RESULTS.md`` whole, and the regions of
``README.md`` between ``<!-- aobench:NAME -->`` and ``<!-- /aobench:NAME -->`` (``results``:
each scenario and controller at ``ci`` and ``paper``; ``demo``: what ``make demo`` prints for
the archived runs). Nothing else on those pages is a measured number, and
``tests/test_results_page.py`` fails when a committed page differs from what this writes.
A row made by older code than today's (``suite/report/check.py``) is marked stale.
"""

import json
from pathlib import Path
import re

from ..errors import AobenchError
from .check import row_status
from .tables import CLASSICAL, markdown_table, read_table

__all__ = ["PROFILES", "DEMO", "format_demo_table", "results_page", "readme_regions", "render_readme", "write_results"]

PROFILES = ("ci", "quick", "paper")
#: the demo's runs: every registered controller on this scenario, profile and seed (``make demo``)
DEMO = ("mag0", "ci", 0)
COMMAND = "aobench report results"
_REGION = re.compile(r"(<!-- aobench:(\w+) -->\n)(.*?)(<!-- /aobench:\2 -->)", re.S)


def format_demo_table(rows: list[dict]) -> str:
    """The demo's table: a row per controller, its H-band Strehl, residual rms, step times, stability."""
    head = f"{'controller':14s} {'Strehl H':>9s} {'rms nm':>8s} {'p50 ms':>8s} {'p99 ms':>8s}  stable"
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(f"{r['controller']:14s} {r['strehl_h']:9.4f} {r['residual_rms_nm']:8.1f} "
                     f"{r['latency_ms_p50']:8.3f} {r['latency_ms_p99']:8.3f}  {r['stable']}")
    return "\n".join(lines)


def _read(folder: Path, name: str) -> list[dict]:
    p = folder / f"{name}.csv"
    return read_table(p) if p.is_file() and p.stat().st_size else []


def _made_by(folder: Path, page: str) -> str | None:
    """The command a tables folder's ``summary.md`` (or ``realtime.md``) says made it."""
    p = folder / page
    m = re.search(r"Made by `([^`]+)`", p.read_text()) if p.is_file() else None
    return m.group(1) if m else None


def _interval(mean, lo, hi, signed=False) -> str:
    fmt = (lambda v: f"{v:+.4f}") if signed else (lambda v: f"{v:.4f}")  # noqa: E731
    return fmt(mean) + ("" if lo is None else f" [{fmt(lo)}, {fmt(hi)}]")


def _difference(rows: list[dict], scen: str, ctrl: str, against: str) -> str:
    row = next((r for r in rows if r["scenario"] == scen and r["controller"] == ctrl and r["against"] == against), None)
    if row is None:
        return "—"
    text = _interval(row["delta_strehl"], row["delta_lo"], row["delta_hi"], signed=True)
    return text if against == "integrator" else f"{text} ({row['baseline']})"


def _order(row: dict) -> tuple:
    """The paper's scenario order, then the integrator first and the theoretical limit last."""
    scen, ctrl = row["scenario"], str(row["controller"])
    mr = int(scen.split("-mr")[1]) if "-mr" in scen else 0
    mag = int(re.match(r"mag(\d+)", scen).group(1)) if re.match(r"mag\d+", scen) else 99
    return (mr, mag, scen, ctrl != "integrator", ctrl not in CLASSICAL, ctrl == "theoretical", ctrl)


def _profile_section(folder: Path, profile: str) -> list[str]:
    strehl = sorted(_read(folder, "strehl"), key=_order)
    diffs, latency = _read(folder, "differences"), {r["controller"]: r for r in _read(folder, "latency")}
    realtime = {(r["scenario"], r["controller"]): r for r in _read(folder, "realtime")}
    stale = {(r["scenario"], r["controller"]): why for r in strehl if (why := row_status(r))}
    out = [f"## `{profile}` profile", ""]
    if stale:
        reasons = sorted(set(stale.values()))
        out += [f"**{len(stale)} of {len(strehl)} rows are stale** (made by older code than today's: "
                f"{'; '.join(reasons)}); `aobench report check` lists them.", ""]
    rows = []
    for r in strehl:
        key = (r["scenario"], r["controller"])
        lat, rt = latency.get(r["controller"]), realtime.get(key)
        rows.append({
            "scenario": r["scenario"], "controller": r["controller"], "seeds": r["seeds"],
            "H-band Strehl [95 % interval]": _interval(r["strehl_mean"], r["strehl_lo"], r["strehl_hi"]),
            "− integrator": _difference(diffs, *key, "integrator"),
            "− best classical": _difference(diffs, *key, "best classical"),
            "step p50 / p99, ms": "—" if lat is None else f"{lat['latency_ms_p50']:.3g} / {lat['latency_ms_p99']:.3g}",
            "Strehl at real speed": "—" if rt is None or rt["strehl_realtime"] is None
            else f"{rt['strehl_realtime']:.4f}" + (" (stale)" if row_status(rt) else ""),
            "code": "stale" if key in stale else r.get("code_version")})
    intervals = sorted({str(r["interval"]) for r in strehl})
    out += [markdown_table(rows), "",
            f"Intervals: 95 % bootstrap over seeds ({', '.join(intervals)}); a difference is paired over the seeds "
            "both rows have. Step times: median over the profile's runs of each run's p50 / p99 `act()` time on "
            "the host that computed it.", ""]
    made = [f"`{c}`" for c in dict.fromkeys(filter(None, (_made_by(folder, "summary.md"),
                                                           _made_by(folder, "realtime.md"))))]
    out += [f"Tables: `results/tables/{profile}/`, made by {' and '.join(made) or 'an unrecorded command'}.", ""]
    out += _host_section(folder, profile)
    claims = _read(folder, "claims")
    if claims:
        out += [f"### The paper's claims and the suite's, at `{profile}`", "",
                markdown_table([{"claim": c["claim"], "status": c["status"], "measured": c["detail"]}
                                for c in claims]), ""]
    return out


def _true(value) -> bool:
    """A boolean cell of a written table (``True`` / ``False``, read back as text)."""
    return str(value) == "True"


def _host_section(folder: Path, profile: str) -> list[str]:
    """The same keys on two instruction sets (``isa_spread.csv``, ``python -m suite.tools.isa_spread``)
    beside the seed-to-seed spread of the same rows."""
    rows = _read(folder, "isa_spread")
    if not rows:
        return []
    strehl = {(r["scenario"], r["controller"]): r for r in _read(folder, "strehl")}
    table = []
    for r in sorted(rows, key=_order):
        s = strehl.get((r["scenario"], r["controller"]))
        seeds = "—" if s is None or s["strehl_lo"] is None else f"{s['strehl_hi'] - s['strehl_lo']:.4f} ({s['seeds']} seeds)"
        table.append({"scenario": r["scenario"], "controller": r["controller"], "seed": r["seed"],
                      f"Strehl, torch {r['torch_isa_a']}": f"{r['strehl_a']:.6f}",
                      f"Strehl, torch {r['torch_isa_b']}": f"{r['strehl_b']:.6f}",
                      "difference": f"{r['delta']:+.1e}",
                      "per-frame residual": "same bits" if _true(r.get("residual_bits_equal"))
                      else f"differs, up to {r.get('residual_max_relative')} relative",
                      "stable on both": str(_true(r["stable_a"]) and _true(r["stable_b"])),
                      "seed interval width": seeds, "code": "stale" if row_status(r) else r["code_version"]})
    both = [r for r in rows if _true(r["stable_a"]) and _true(r["stable_b"])]
    flips = [r for r in rows if _true(r["stable_a"]) != _true(r["stable_b"])]
    largest = max((abs(r["delta"]) for r in both), default=0.0)
    out = [f"### One key on two instruction sets, `{profile}`", "",
           "Each run computed twice on one host: torch at the machine's widest ISA, and in a child process "
           "with `ATEN_CPU_CAPABILITY`, `ONEDNN_MAX_CPU_ISA` and `MKL_ENABLE_INSTRUCTIONS` holding torch's "
           "kernels, convolutions and BLAS to another, with its own calibration and tuning "
           "(`python -m suite.tools.isa_spread`; the PETS kernel gives the same bits at every width). "
           f"Among the runs stable on both, the largest Strehl difference is {largest:.1e} "
           "(`make regress` widens each controller's reference interval by its own); the column "
           "before the code is the width of the row's 95 % interval over seeds, for scale.", "",
           markdown_table(table), ""]
    for r in flips:
        lost = r["torch_isa_a"] if not _true(r["stable_a"]) else r["torch_isa_b"]
        out += [f"**{r['controller']} at {r['scenario']}, seed {r['seed']}, is stable on one instruction set and "
                f"runs away on the other ({lost})**: the same key, the same code; rounding alone moves this "
                "loop across its stability margin, so its row's mean and the claims that read it hold on "
                "some hosts and not on others.", ""]
    return out


def results_page(root="results/tables") -> str:
    """``docs/RESULTS.md``: per profile with tables, every row with its interval, seeds,
    paired differences, step time, real-time Strehl and code; then the claims."""
    root = Path(root)
    out = ["# Results", "",
           f"Written by `{COMMAND}` from the committed tables; every number here comes from them. "
           "Do not edit by hand: a test compares this page with what the command writes.", ""]
    profiles = [p for p in PROFILES if (root / p / "strehl.csv").is_file()]
    if not profiles:
        raise AobenchError(f"no tables under {root}: make them with `make tables PROFILE=ci`")
    for profile in profiles:
        out += _profile_section(root / profile, profile)
    return "\n".join(out).rstrip() + "\n"


def _demo_runs(archive: Path) -> dict[str, tuple[dict, bool]]:
    """{controller: (summary, current)} of the archived demo runs (:data:`DEMO`, default
    settings, ideal mode): today's key where archived, else another run of that spec."""
    from controllers.base import registry
    from ..store import RunSpec
    scen, profile, seed = DEMO
    found = {}
    for path in sorted((archive / profile).glob("*/config.json")) if archive else []:
        cfg = json.loads(path.read_text())
        if (cfg.get("scenario_name"), cfg.get("seed"), cfg.get("settings"), cfg.get("realtime")) == (scen, seed, {}, "off") \
                and not cfg.get("overrides") and cfg.get("frames") is None:
            summary = json.loads((path.parent / "summary.json").read_text())
            found.setdefault(cfg["controller"], []).append((path.parent.name, summary))
    out = {}
    for name in sorted(registry()):
        runs = found.get(name, [])
        if not runs:
            continue
        key = RunSpec(scen, name, profile, seed).key()
        current = [s for k, s in runs if k == key]
        out[name] = (current[0], True) if current else (max(runs, key=lambda r: r[0])[1], False)  # any one, the same on every clone
    return out


def readme_regions(root="results/tables", archive="results/archive") -> dict[str, str]:
    """{region name: its text}: ``results`` (ci and paper side by side) and ``demo``."""
    from .profiles import profiles_table
    from controllers.base import registry
    table = markdown_table(profiles_table(root=root))
    stale = sum(1 for p in ("ci", "paper") for r in _read(Path(root) / p, "strehl") if row_status(r))
    results = (f"{table}\n\nMean H-band Strehl over the seeds in brackets; intervals, paired differences, "
               "step times and the claims are in [docs/RESULTS.md](docs/RESULTS.md)"
               + (f"; {stale} row(s) are stale (made by older code: `aobench report check`)." if stale else ".") + "\n")
    runs = _demo_runs(Path(archive) if archive else None)
    missing = [n for n in sorted(registry()) if n not in runs]
    scen, profile, seed = DEMO
    demo = "```\n" + format_demo_table([s for s, _ in runs.values()]) + "\n```\n"
    notes = [f"{', '.join(n for n, (_, cur) in runs.items() if not cur)}: made by older code (stale)"] \
        if any(not cur for _, cur in runs.values()) else []
    notes += [f"{', '.join(missing)}: not archived yet (`make demo` computes it)"] if missing else []
    demo += f"\n{scen}, `{profile}` profile, seed {seed}, from the archived runs" + \
        (f"; {'; '.join(notes)}" if notes else "") + ".\n"
    return {"results": results, "demo": demo}


def render_readme(text: str, regions: dict[str, str]) -> str:
    """``text`` with every ``<!-- aobench:NAME -->`` region's body replaced by ``regions[NAME]``."""
    names = {m.group(2) for m in _REGION.finditer(text)}
    if missing := sorted(set(regions) - names):
        raise AobenchError(f"README.md has no region {', '.join(missing)} (<!-- aobench:NAME --> … <!-- /aobench:NAME -->)")
    return _REGION.sub(lambda m: m.group(1) + regions.get(m.group(2), m.group(3)) + m.group(4), text)


def write_results(doc="docs/RESULTS.md", readme="README.md", root="results/tables", archive="results/archive",
                  write=True) -> dict[Path, bool]:
    """Write ``doc`` and the README's regions; {page: whether it changed} (``write=False``: only compare)."""
    pages = {Path(doc): results_page(root), Path(readme): render_readme(Path(readme).read_text(),
                                                                        readme_regions(root, archive))}
    changed = {}
    for path, text in pages.items():
        changed[path] = not path.is_file() or path.read_text() != text
        if write and changed[path]:
            path.write_text(text)
    return changed
