"""Which rows of the committed tables are stale: made by code other than today's.

Every table row names the ``code_version`` of the runs behind it (``suite/report/tables.py``);
a row is current when that is today's ``code_version`` of its controller, and stale when it is
another one or when the table predates the column. Recomputing a stale row may take hours, so
this is a list to read (CI prints it), not a failure; ``docs/RESULTS.md`` marks the same rows.
"""

from pathlib import Path

from ..store import parse_row_name
from .tables import read_table

__all__ = ["CHECKED_TABLES", "row_status", "stale_rows", "format_stale"]

#: the tables whose rows are checked: one row a (scenario, controller)
CHECKED_TABLES = ("strehl", "realtime")
UNRECORDED = "made before the tables recorded their code"


def _today(controller: str) -> str | None:
    """Today's ``code_version`` of ``controller``; None for a name no longer registered."""
    from ..errors import AobenchError
    from ..version import code_version
    try:
        return code_version(controller)
    except AobenchError:
        return None


def row_status(row: dict) -> str | None:
    """Why a table row is stale (None: it is current)."""
    name = parse_row_name(str(row["controller"]))[0]
    today = _today(name)
    recorded = row.get("code_version")
    if today is None:
        return f"{name} is no longer registered"
    if not recorded:
        return UNRECORDED
    if str(recorded).split() != [today]:
        return f"made by code {recorded}, {name}'s code is {today} now"
    return None


def stale_rows(root="results/tables") -> list[dict]:
    """Rows {profile, table, scenario, controller, why} of every stale row under ``root``
    (``<profile>/<table>.csv``; the regression's scratch folders ``*-regress`` left out)."""
    out = []
    for folder in sorted(p for p in Path(root).iterdir() if p.is_dir() and not p.name.endswith("-regress")):
        for table in CHECKED_TABLES:
            path = folder / f"{table}.csv"
            if not path.is_file() or not path.stat().st_size:
                continue
            for row in read_table(path):
                if why := row_status(row):
                    out.append({"profile": folder.name, "table": table, "scenario": row["scenario"],
                                "controller": row["controller"], "why": why})
    return out


def format_stale(rows: list[dict]) -> str:
    """The stale rows, one line each, grouped per profile and table, then a count."""
    if not rows:
        return "report check: every table row is current (made by today's code)"
    lines = [f"{r['profile']}/{r['table']}.csv  {r['scenario']:10s} {r['controller']:22s} {r['why']}" for r in rows]
    return "\n".join([*lines, f"report check: {len(rows)} stale row(s): remake them with `make tables PROFILE=...` "
                      "(`make realtime` for realtime.csv)"])
