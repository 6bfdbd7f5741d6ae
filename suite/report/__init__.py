"""Reporting: the paper's figures, the result tables and their regression against references.

``plan`` says which runs each product needs, ``tables`` and ``figures`` draw them from the
run store, ``regress`` compares tables with ``results/reference/<profile>/``;
``regress-runs`` only computes the regression's runs (CI starts PETS's beside the tests);
``realtime`` (the real-time table) and ``fig8`` (Strehl against compute speed-up) are
``suite/report/realtime.py``; ``check`` lists the table rows made by older code
(``suite/report/check.py``); ``results`` writes ``docs/RESULTS.md`` and the README's result
regions from the committed tables (``suite/report/results.py``).
"""

from pathlib import Path

from ..errors import AobenchError
from ..store import RunStore
from .figures import FIGURE_FILES, draw
from .plan import FIGURES, available, ensure, figure_specs, not_run_rows, regress_specs, stand_in_rows, table_specs
from .regress import compare, format_diff
from .tables import TABLES, build_tables, read_table, write_tables

__all__ = ["make_figures", "make_tables", "regress", "regress_runs", "update_reference", "read_tables", "PRODUCTS"]

PRODUCTS = ("tables", "figures", *FIGURES, "fig8", "realtime", "profiles", "results", "check", "regress", "regress-runs",
            "update-reference")


def make_figures(figures, profile: str, out_dir=None, store=None, jobs=None, progress=True,
                 stored_only=False) -> list[Path]:
    """Run what the figures need (only what is missing; nothing with ``stored_only``), then
    draw them from what there is."""
    store = store or RunStore()
    out_dir = Path(out_dir or f"results/figures/{profile}")
    specs = list({sp.key(): sp for f in figures for sp in figure_specs(f, profile)}.values())
    runs = ensure(available(specs, store, stored_only)[0], store, jobs, progress)
    return [draw(f, runs, profile, out_dir) for f in figures]


def make_tables(profile: str, out_dir=None, store=None, jobs=None, progress=True, command="make tables",
                specs=None, stored_only=False, stand_ins=True, keep_stale=False) -> dict:
    """Run what the tables need (``specs``, default :func:`table_specs`; with ``stored_only``
    nothing runs), write ``<out_dir>/*.csv`` and ``summary.md``; the tables, with
    ``not_run``: the runs left out and why, and ``stand_in`` (only when there is one): runs
    read at another thread count (:func:`suite.report.plan.available`). ``keep_stale`` (with
    ``stored_only``): a row whose runs are not stored keeps the row already in ``out_dir``,
    made by the code it names (:func:`suite.report.tables.keep_stale_rows`)."""
    store = store or RunStore()
    keep, left = available(specs if specs is not None else table_specs(profile), store, stored_only,
                           stand_ins=stand_ins)
    tables = {**build_tables(ensure(keep, store, jobs, progress)), "not_run": not_run_rows(left)}
    if keep_stale:
        from .tables import keep_stale_rows
        tables = keep_stale_rows(tables, out_dir or f"results/tables/{profile}")
    if stood_in := stand_in_rows(keep):
        tables["stand_in"] = stood_in
    from .tables import check_claims
    write_tables(tables, out_dir or f"results/tables/{profile}", profile, command)
    return {**tables, "claims": check_claims(tables)}


def read_tables(folder) -> dict:
    folder = Path(folder)
    if not (folder / "strehl.csv").exists():
        raise AobenchError(f"no reference tables in {folder}: make them with `make update-reference`")
    return {name: read_table(folder / f"{name}.csv")
            if (folder / f"{name}.csv").is_file() and (folder / f"{name}.csv").stat().st_size else []
            for name in (*TABLES, "claims")}  # a table the reference predates reads empty


def update_reference(profile: str, reference_dir=None, store=None, jobs=None, progress=True) -> Path:
    """Rewrite the references from the runs of :func:`regress_specs` (after an intended change)."""
    out = Path(reference_dir or f"results/reference/{profile}")
    make_tables(profile, out, store, jobs, progress, command=f"make update-reference PROFILE={profile}",
                specs=regress_specs(profile), stand_ins=False)
    return out


def regress_runs(profile: str, controllers=None, skip=(), store=None, jobs=None, progress=True) -> int:
    """Compute the missing runs of :func:`regress_specs` (of ``controllers`` only, if given;
    none of ``skip``) without comparing; the number of runs that failed. `make regress` then
    reuses them."""
    from controllers.base import get_controller
    for c in [*(controllers or ()), *skip]:
        get_controller(c)  # a typo fails here, before anything runs
    specs = [sp for sp in regress_specs(profile)
             if (not controllers or sp.controller in controllers) and sp.controller not in skip]
    if not specs:
        raise AobenchError(f"the {profile} regression has no runs left with controllers "
                           f"{', '.join(controllers or ['(all)'])} and {', '.join(skip) or 'none'} skipped")
    runs = ensure(specs, store or RunStore(), jobs, progress)
    return len(specs) - sum(len(r) for r in runs.values())


def regress(profile: str, reference_dir=None, store=None, jobs=None, progress=True) -> tuple[bool, str, str]:
    """Re-run what the tables need, compare with the references: (passed, diff table, the
    regressed rows alone: what a log's last lines should show)."""
    reference = read_tables(reference_dir or f"results/reference/{profile}")
    spread = Path(f"results/tables/{profile}/isa_spread.csv")  # the measured cross-host spread sets the tolerances
    reference["isa_spread"] = read_table(spread) if spread.is_file() and spread.stat().st_size else []
    new = make_tables(profile, f"results/tables/{profile}-regress", store, jobs, progress,
                      command=f"make regress PROFILE={profile}", specs=regress_specs(profile), stand_ins=False)
    rows = compare(reference, new)
    moved = [r for r in rows if r["verdict"].startswith("REGRESSED")]
    return not moved, format_diff(rows), format_diff(moved) if moved else ""
