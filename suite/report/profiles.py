"""Profiles side by side: each scenario × controller's Strehl at ``ci`` and at ``paper``
(the plant's size changes its numbers), read from the written tables.

A cell is "mean (seeds)" from ``strehl.csv``; where ``not_run.csv`` lists runs of that row
too, their reason follows ("the rest not run yet"); a row a profile does not plan is
"not planned".
"""

from functools import lru_cache
from pathlib import Path

from scenarios import load_scenario
from ..errors import AobenchError
from .plan import NOT_RUN_YET
from .tables import read_table

__all__ = ["profiles_table"]


@lru_cache(maxsize=None)
def _scenario_order(name: str) -> tuple:
    """Misregistration, then magnitude: the paper's order (mag0, mag9, mag10, mag0-mr14, …)."""
    try:
        plant = load_scenario(name, "ci").plant
    except AobenchError:  # a row from a table whose scenario file is gone: last, by name
        return (float("inf"), float("inf"), name)
    return (plant.misregistration.shift, plant.wfs.magnitude, name)


def _controller_order(name: str) -> tuple:
    """The integrator (every claim's baseline) first, the privileged theoretical limit last."""
    return (name != "integrator", name == "theoretical", name)


def _read(root: Path, profile: str) -> tuple[dict, dict]:
    folder = root / profile
    if not (folder / "strehl.csv").is_file():
        raise AobenchError(f"no tables in {folder}: make them with `make tables PROFILE={profile}` "
                           f"(or `aobench report tables --profile {profile} --stored-only`)")
    strehl = {(r["scenario"], r["controller"]): r for r in read_table(folder / "strehl.csv")}
    not_run = {}
    if (folder / "not_run.csv").is_file():
        not_run = {(r["scenario"], r["controller"]): "not run yet" if r["reason"] == NOT_RUN_YET else str(r["reason"])
                   for r in read_table(folder / "not_run.csv")}
    return strehl, not_run


def _cell(row: dict | None, reason: str | None) -> str:
    if row is None:
        return reason or "not planned"
    rest = f"; the rest {reason}" if reason else ""
    return f"{row['strehl_mean']:.3f} ({row['seeds']}{rest})"


def profiles_table(profiles=("ci", "paper"), root="results/tables") -> list[dict]:
    """Rows: scenario, controller, then one "``profile`` Strehl (seeds)" column per profile."""
    tables = {p: _read(Path(root), p) for p in profiles}
    keys = {k for strehl, not_run in tables.values() for k in (*strehl, *not_run)}
    rows = []
    for scen, ctrl in sorted(keys, key=lambda k: (_scenario_order(k[0]), _controller_order(k[1]))):
        row = {"scenario": scen, "controller": ctrl}
        for p, (strehl, not_run) in tables.items():
            row[f"`{p}` Strehl (seeds)"] = _cell(strehl.get((scen, ctrl)), not_run.get((scen, ctrl)))
        rows.append(row)
    return rows
