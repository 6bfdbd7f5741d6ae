"""The ``aobench`` command: scenarios, calibrate, run, runs, sweep, report, compare, telemetry, tune, controllers, demo."""

import argparse
import json
import math
import os
import re
import sys

from suite.errors import AobenchError, UnknownNameError

__all__ = ["main"]


def _finite(obj):
    """``obj`` with every non-finite number as None: JSON has no NaN or Infinity (a diverged
    run's number is null, and its ``stable`` false)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    return obj


def _print(obj, as_json: bool, table=None):
    if as_json:
        print(json.dumps(_finite(obj), indent=1, allow_nan=False))
    else:
        print(table(obj) if table else "\n".join(f"{k:24s} {v}" for k, v in obj.items()))


def cmd_scenarios(a):
    from scenarios import list_scenarios, load_scenario
    rows = []
    for name in list_scenarios():
        try:
            s = load_scenario(name, a.profile)
        except AobenchError as e:  # a broken file breaks only itself
            print(f"aobench: warning: scenario {name!r} is skipped: {e}", file=sys.stderr)
            continue
        p = s.plant
        rows.append({"name": name, "profile": a.profile, "magnitude": p.wfs.magnitude,
                     "misregistration": p.misregistration.shift, "n_subapertures": p.telescope.n_subapertures,
                     "frames": s.protocol.frames, "description": s.description})
    _print(rows, a.json, lambda rs: "\n".join(
        f"{r['name']:10s} mag {r['magnitude']:4.1f}  MR {100 * r['misregistration']:4.1f} %  "
        f"{r['n_subapertures']}×{r['n_subapertures']} SH  {r['frames']} frames  {r['description']}" for r in rs))


def cmd_calibrate(a):
    from scenarios import load_scenario
    from suite.calibration import calibrate
    s = load_scenario(a.scenario, a.profile, a.set)
    _print({"scenario": s.name, "profile": s.profile, **calibrate(s, use_cache=not a.no_cache).summary()}, a.json)


def _split_set(items):
    """``--set`` items → (scenario overrides, controller settings)."""
    from scenarios import parse_override
    settings = {}
    for o in items:
        if o.startswith("controller."):
            settings.update(parse_override(o[len("controller."):]))
    return tuple(o for o in items if not o.startswith("controller.")), settings


def _scenario_file(a):
    """``run [SCENARIO] CONTROLLER [--scenario-file PATH]`` → (scenario name, controller, path or None)."""
    if a.scenario_file is None:
        if a.controller is None:
            raise AobenchError("run: give a scenario and a controller (aobench run mag0 integrator), "
                               "or --scenario-file PATH and a controller")
        return a.scenario, a.controller, None
    if a.controller is not None:
        raise AobenchError(f"run: --scenario-file names the scenario; give only the controller, not {a.scenario!r} "
                           f"and {a.controller!r}")
    from pathlib import Path
    path = Path(a.scenario_file)
    if not path.is_file():
        raise AobenchError(f"--scenario-file {path}: no such file")
    return path.stem, a.scenario, str(path.resolve())


def cmd_run(a):
    from scenarios import load_scenario
    from suite.store import RunSpec, RunStore, parse_row_name
    a.scenario, a.controller, path = _scenario_file(a)
    overrides, settings = _split_set(a.set)
    a.controller, settings = parse_row_name(a.controller, settings)  # `pets[model=linear]`, a table row's name
    seed = a.seed if a.seed is not None else load_scenario(a.scenario, a.profile, list(overrides), path=path).protocol.seed
    spec = RunSpec(a.scenario, a.controller, a.profile, seed=seed,
                   overrides=overrides, settings=settings, frames=a.frames, device=a.device,
                   telemetry_every=a.telemetry_every, threads=a.threads, scenario_file=path, **_realtime(a))
    if a.no_store:
        if spec.realtime != "off":
            raise AobenchError("--realtime runs go through the store (a measured latency is the stored ideal "
                               "run's): leave out --no-store")
        from suite.runner import run
        from suite.threads import fixed_threads
        from suite.tuning import resolve_settings
        spec.config()  # checks the spec, its settings and its length before calibration and tuning
        scenario = spec.load()
        with fixed_threads(a.threads):
            settings = resolve_settings(scenario, a.controller, settings, a.device)
            _print(run(scenario, a.controller, seed=a.seed, frames=a.frames, device=a.device, progress=not a.json,
                       settings=settings).summary, a.json)
        return
    stored = RunStore(a.store).get(spec, force=a.force, progress=not a.json)
    _print({**stored.summary, "reused": stored.reused, "run_folder": str(stored.path)}, a.json)


def _realtime(a) -> dict:
    """--realtime/--speedup/--latency-ms → RunSpec fields."""
    return {"realtime": a.realtime, "compute_speedup": a.speedup, "latency_ms": a.latency_ms}


def _add_realtime(sp) -> None:
    from suite.realtime import REALTIME_MODES
    sp.add_argument("--realtime", default="off", choices=REALTIME_MODES,
                    help="off: compute takes no time (default); measured: a step costs the ideal run's p99 act() "
                         "time; fixed: --latency-ms. A step of L s adds ceil(L/dt) - 1 frames of delay")
    sp.add_argument("--speedup", type=float, default=1.0, metavar="X",
                    help="real-time mode: the controller's computer is X times faster (default 1)")
    sp.add_argument("--latency-ms", type=float, default=None, metavar="L", help="--realtime fixed: a step's time, ms")


def cmd_runs(a):
    from suite.store import RunStore
    store = RunStore(a.store)
    rows = store.query(a.scenario_filter, a.controller_filter, a.profile_filter)
    if damaged := store.damaged():
        print(f"aobench: warning: {len(damaged)} folder(s) in {store.root} are not complete runs and are skipped: "
              + "; ".join(f"{name} ({why})" for name, why in sorted(damaged.items())), file=sys.stderr)
    width = min(40, max([12, *(len(r["row"]) for r in rows)]))  # the row name: controller[settings it overrides]
    _print(rows, a.json, lambda rs: "\n".join(
        [f"{'key':16s} {'scenario':10s} {'profile':7s} {'controller':{width}s} {'seed':>4s} {'Strehl':>7s} "
         f"{'rms nm':>7s} {'stable':>6s} {'p50 ms':>7s} {'threads':>7s}  real time"]
        + [f"{r['key']:16s} {r['scenario']:10s} {r['profile']:7s} {r['row']:{width}s} {r['seed']:4d} "
           f"{r['strehl_h']:7.4f} {r['residual_rms_nm']:7.1f} {str(r['stable']):>6s} {r['latency_ms_p50']:7.3f}"
           f" {str(r['threads'] or '?'):>7s}  {r['realtime']}" for r in rs] + [f"{len(rs)} runs"]))


def cmd_archive(a):
    from pathlib import Path
    from suite.archive import archive_runs, default_archive_root
    from suite.store import RunStore
    root = Path(a.archive) if a.archive is not None else default_archive_root()
    if root is None or str(root) in ("", "."):
        raise AobenchError("--archive: give a folder (the archive is off: $AOBENCH_ARCHIVE is empty)")
    added, kept = archive_runs(RunStore(a.store, archive=None), root, a.profile_filter, a.scenario_filter,
                               a.controller_filter)
    _print({"archive": str(root), "added": added, "already_there": kept}, a.json,
           lambda d: f"archived {added} run(s) into {root}/ ({kept} already there); commit them to keep them")


def cmd_sweep(a):
    from suite.sweep import expand, parse_seeds, sweep
    overrides, settings = _split_set(a.set)
    specs = expand(_names(a.scenarios, "--scenarios"), _names(a.controllers, "--controllers"), parse_seeds(a.seeds),
                   a.profile, overrides=overrides, settings=settings, frames=a.frames, device=a.device,
                   telemetry_every=a.telemetry_every, threads=a.threads, **_realtime(a))
    rep = sweep(specs, a.store, jobs=a.jobs, backend=a.backend, address=a.address, force=a.force,
                progress=not a.json)
    out = {"runs": len(specs), "computed": len(rep.done), "reused": len(rep.reused), "failed": rep.failed}
    _print(out, a.json)
    if rep.failed:
        raise AobenchError(f"{len(rep.failed)} of {len(specs)} runs failed (listed above)")


def _names(items, option=None):
    """Names given space or comma separated (a comma inside ``[...]`` separates a row name's
    settings, ``pets[a=1,b=2]``); ``option`` names the flag if none is given."""
    names = [n for item in items for n in re.split(r",(?![^\[]*\])", item) if n.strip()]
    if option and not names:
        raise AobenchError(f"{option}: no names given")
    return names


def cmd_report(a):
    from suite import report
    from suite.run_folder import check_folder
    from suite.store import RunStore
    from_runs = a.what in ("tables", "figures", "realtime", "fig8", *report.FIGURES)  # drawn or tabled from runs
    if a.stored_only and not from_runs:
        raise AobenchError(f"--stored-only applies to tables, figures, realtime and fig8, not to {a.what}")
    if a.keep_stale and not (a.what in ("tables", "realtime") and a.stored_only):
        raise AobenchError("--keep-stale applies to tables and realtime with --stored-only only")
    if (a.controllers or a.skip) and a.what != "regress-runs":
        raise AobenchError(f"--controllers and --skip apply to regress-runs only, not to {a.what}")
    if from_runs:  # the output folder checked before hours of runs, not after
        kind = "tables" if a.what in ("tables", "realtime") else "figures"
        a.out = str(check_folder(a.out or f"results/{kind}/{a.profile}", "--out", f"the {kind} are written there"))
    elif a.what == "update-reference":
        check_folder(a.reference or f"results/reference/{a.profile}", "--reference", "the references are written there")
    if a.what == "check":  # reads the committed tables only: no store
        if a.out:
            raise AobenchError("report check reads results/tables/ and writes nothing: --out does not apply")
        from suite.report.check import format_stale, stale_rows
        print(format_stale(stale_rows()))
        return 0
    if a.what == "results":  # the committed tables and archive → docs/RESULTS.md and the README's regions
        if a.out:
            raise AobenchError("report results writes docs/RESULTS.md and README.md's regions: --out does not apply")
        from suite.report.results import write_results
        for path, changed in write_results().items():
            print(f"{'wrote' if changed else 'unchanged'} {path}")
        return 0
    store = RunStore(a.store)
    if a.what == "tables":
        command = (f"aobench report tables --profile {a.profile} --stored-only"
                   + " --keep-stale" * a.keep_stale if a.stored_only else f"make tables PROFILE={a.profile}")
        t = report.make_tables(a.profile, a.out, store, a.jobs, command=command, stored_only=a.stored_only,
                               keep_stale=a.keep_stale)
        from suite.report.tables import markdown_table
        print(markdown_table(t["strehl"]) + "\n\n" + markdown_table(t["claims"]))
        if t["not_run"]:
            print("\nnot in the tables:\n" + markdown_table(t["not_run"]))
        if t.get("stand_in"):
            print("\nread at another thread count (stand_in.csv):\n" + markdown_table(t["stand_in"]))
        print(f"wrote {a.out}/")
    elif a.what in ("realtime", "fig8"):
        from suite.report.realtime import draw_fig8, make_realtime_table, not_run_lines
        if a.what == "fig8":
            path, missing = draw_fig8(a.profile, a.out, store, a.jobs, stored_only=a.stored_only)
        else:
            from suite.report.tables import markdown_table
            rows, missing = make_realtime_table(a.profile, a.out, store, a.jobs, stored_only=a.stored_only,
                                                keep_stale=a.keep_stale)
            print(markdown_table(rows))
            path = f"{a.out}/realtime.csv"
        if missing:
            print("\nleft out:\n" + "\n".join(not_run_lines(missing)))
        print(f"wrote {path}")
    elif a.what == "profiles":
        if a.out:
            raise AobenchError("report profiles reads results/tables/{ci,paper}/ and writes nothing: --out does not apply")
        from suite.report.profiles import profiles_table
        from suite.report.tables import markdown_table
        print(markdown_table(profiles_table()))  # results/tables/{ci,paper}/
    elif a.what in ("figures", *report.FIGURES):
        figs = list(report.FIGURES) if a.what == "figures" else [a.what]
        for p in report.make_figures(figs, a.profile, a.out, store, a.jobs, stored_only=a.stored_only):
            print(f"wrote {p}")
    elif a.what == "regress":
        passed, diff, moved = report.regress(a.profile, a.reference, store, a.jobs)
        print(diff)
        if moved:  # again at the end, where a CI log's tail shows it
            print(f"\nmoved past the tolerance:\n{moved}")
        print(f"regress ({a.profile}): " + ("PASSED" if passed else "FAILED: a metric moved past its tolerance"))
        return 0 if passed else 1
    elif a.what == "regress-runs":
        failed = report.regress_runs(a.profile, _names(a.controllers or []), _names(a.skip or []), store, a.jobs)
        if failed:
            raise AobenchError(f"regress-runs ({a.profile}): {failed} run(s) failed (listed above)")
        print(f"regress-runs ({a.profile}): every run is in the store")
    else:  # update-reference
        print(f"wrote the references in {report.update_reference(a.profile, a.reference, store, a.jobs)}/")
    return 0


def cmd_compare(a):
    from suite.report.comparison import compare_controllers, compare_runs, format_comparison
    from suite.store import RunStore
    from suite.sweep import parse_seeds
    store = RunStore(a.store)
    if a.runs:
        if a.controllers:
            raise AobenchError("compare: give controllers or --runs KEY ..., not both")
        result = compare_runs(_names(a.runs), store)
    else:
        result = compare_controllers(_names(a.controllers, "compare: controllers"), _names(a.scenarios),
                                     parse_seeds(a.seeds), a.profile, store, a.jobs, progress=not a.json,
                                     stored_only=a.stored_only)
    _print(result, a.json, format_comparison)


def cmd_telemetry(a):
    from suite.telemetry import telemetry_summary
    _print(telemetry_summary(a.file), a.json)


def cmd_tune(a):
    from scenarios import load_scenario
    from suite.tuning import tune, tuned_value
    s = load_scenario(a.scenario, a.profile, a.set)
    r = (tune if a.force else tuned_value)(s, a.controller, device=a.device, progress=not a.json)
    _print({"scenario": s.name, "profile": s.profile, "controller": a.controller, **r}, a.json)


def cmd_controllers(a):
    from controllers.base import _SOURCES, registry
    from suite.settings import defaults
    reg = registry()
    rows = [{"name": n, "source": _SOURCES.get(n, c.__module__), "privileged": c.privileged,
             "learns": c.learns, "defaults": defaults(c)} for n, c in sorted(reg.items())]
    _print(rows, a.json, lambda rs: "\n".join(
        f"{r['name']:12s} {r['source']:28s} {'privileged ' if r['privileged'] else ''}{r['defaults']}" for r in rs))


def cmd_demo(a):
    from suite.run_folder import check_folder
    from suite.tools.demo import demo
    check_folder(a.out, "--out", "the demo's table and figure are written there")
    demo(a.scenario, a.profile, a.out, seed=a.seed, device=a.device)


def build_parser() -> argparse.ArgumentParser:
    from scenarios import DEFAULT_PROFILE, DEFAULT_SCENARIO
    import suite
    p = argparse.ArgumentParser(prog="aobench", description="Adaptive-optics control benchmark suite")
    p.add_argument("--version", action="version", version=f"aobench {suite.__version__}")
    sub = p.add_subparsers(dest="command", required=True)

    def common(sp, scenario=True):
        if scenario:
            sp.add_argument("scenario", help="scenario name (aobench scenarios)")
        sp.add_argument("--profile", default=DEFAULT_PROFILE, help="ci | quick | paper (default ci)")
        sp.add_argument("--json", action="store_true", help="print JSON")

    sp = sub.add_parser("scenarios", help="list the scenario registry")
    common(sp, scenario=False)
    sp.set_defaults(func=cmd_scenarios)

    sp = sub.add_parser("calibrate", help="calibrate a scenario (cached)")
    common(sp)
    sp.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    sp.add_argument("--no-cache", action="store_true", help="recompute, ignore the disk cache")
    sp.set_defaults(func=cmd_calibrate)

    for name, func, hlp in (("run", cmd_run, "run a controller on a scenario"),
                            ("tune", cmd_tune, "grid-search a controller's gain (cached)")):
        sp = sub.add_parser(name, help=hlp)
        common(sp)
        if name == "run":
            sp.add_argument("controller", nargs="?", default=None, help="controller name (aobench controllers)")
            sp.add_argument("--scenario-file", default=None, metavar="PATH",
                            help="a scenario TOML outside the registry: aobench run --scenario-file my.toml integrator")
        else:
            sp.add_argument("controller", help="controller name (aobench controllers)")
        sp.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a scenario key (plant.wfs.magnitude=9) or a controller "
                             "setting (controller.gain=0.4)")
        sp.add_argument("--device", default="cpu", help="cpu | cuda")
        if name == "run":
            sp.add_argument("--seed", type=int, default=None)
            sp.add_argument("--frames", type=int, default=None, help="evaluation frames")
            sp.add_argument("--force", action="store_true", help="recompute even if the run is stored")
            sp.add_argument("--no-store", action="store_true", help="run without reading or writing the store")
            sp.add_argument("--store", default=None, help="run store folder (default $AOBENCH_STORE or results/store)")
            sp.add_argument("--telemetry-every", type=int, default=1, metavar="N",
                            help="MCAP arrays every N-th frame (0: no telemetry; default 1)")
            sp.add_argument("--threads", type=int, default=1, metavar="N",
                            help="torch threads of the run, part of its key (default 1)")
            _add_realtime(sp)
        else:
            sp.add_argument("--force", action="store_true", help="re-tune, ignore the cache")
        sp.set_defaults(func=func)

    sp = sub.add_parser("runs", help="list the stored runs")
    sp.add_argument("--scenario", dest="scenario_filter", default=None)
    sp.add_argument("--controller", dest="controller_filter", default=None)
    sp.add_argument("--profile", dest="profile_filter", default=None)
    sp.add_argument("--store", default=None, help="run store folder (default $AOBENCH_STORE or results/store)")
    sp.add_argument("--json", action="store_true")
    sp.set_defaults(func=cmd_runs)

    sp = sub.add_parser("archive", help="copy stored runs into the tracked archive (results/archive)")
    sp.add_argument("--scenario", dest="scenario_filter", default=None)
    sp.add_argument("--controller", dest="controller_filter", default=None)
    sp.add_argument("--profile", dest="profile_filter", default=None)
    sp.add_argument("--store", default=None, help="run store folder (default $AOBENCH_STORE or results/store)")
    sp.add_argument("--archive", default=None, help="archive folder (default $AOBENCH_ARCHIVE or results/archive)")
    sp.add_argument("--json", action="store_true")
    sp.set_defaults(func=cmd_archive)

    sp = sub.add_parser("sweep", help="run scenarios × controllers × seeds into the store (parallel)")
    sp.add_argument("--scenarios", nargs="+", required=True, help="scenario names (space or comma separated)")
    sp.add_argument("--controllers", nargs="+", required=True, help="controller names")
    sp.add_argument("--seeds", default="0", help="0-4 or 0,3,7 (default 0)")
    sp.add_argument("--profile", default=DEFAULT_PROFILE, help="ci | quick | paper (default ci)")
    sp.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    sp.add_argument("--frames", type=int, default=None, help="evaluation frames")
    sp.add_argument("--device", default="cpu", help="cpu | cuda")
    sp.add_argument("--jobs", type=int, default=None, help="parallel runs (default: all cores)")
    sp.add_argument("--backend", default="local", help="local | dask (default local)")
    sp.add_argument("--address", default=None, help="Dask scheduler address, e.g. tcp://host:8786")
    sp.add_argument("--force", action="store_true", help="recompute stored runs")
    sp.add_argument("--store", default=None, help="run store folder (default $AOBENCH_STORE or results/store)")
    sp.add_argument("--telemetry-every", type=int, default=1, metavar="N")
    sp.add_argument("--threads", type=int, default=1, metavar="N", help="torch threads of each run (default 1)")
    _add_realtime(sp)
    sp.add_argument("--json", action="store_true")
    sp.set_defaults(func=cmd_sweep)

    from suite.report import PRODUCTS
    sp = sub.add_parser("report", help="figures, result tables, regression against the references")
    sp.add_argument("what", choices=PRODUCTS, metavar="WHAT", help=" | ".join(PRODUCTS))
    sp.add_argument("--profile", default=DEFAULT_PROFILE, help="ci | quick | paper (default ci)")
    sp.add_argument("--out", default=None, help="output folder (default results/{figures,tables}/PROFILE)")
    sp.add_argument("--reference", default=None, help="reference folder (default results/reference/PROFILE)")
    sp.add_argument("--store", default=None, help="run store folder (default $AOBENCH_STORE or results/store)")
    sp.add_argument("--jobs", type=int, default=None, help="parallel runs for what is missing (default: all cores)")
    sp.add_argument("--controllers", nargs="+", default=None,
                    help="regress-runs: only these controllers' runs (space or comma separated)")
    sp.add_argument("--skip", nargs="+", default=None, metavar="CONTROLLER",
                    help="regress-runs: leave these controllers' runs out")
    sp.add_argument("--stored-only", action="store_true",
                    help="tables, figures: from the stored runs only, nothing runs; the rest listed as not run yet")
    sp.add_argument("--keep-stale", action="store_true",
                    help="tables, realtime with --stored-only: a row whose runs are not stored keeps the written row, "
                         "made by the older code it names (report check lists it)")
    sp.set_defaults(func=cmd_report)

    sp = sub.add_parser("compare", help="controllers (or stored runs) side by side, with paired differences")
    sp.add_argument("controllers", nargs="*", help="two or more controllers; the first is the baseline")
    sp.add_argument("--scenarios", nargs="+", default=[DEFAULT_SCENARIO], help="scenario names (default mag0)")
    sp.add_argument("--seeds", default="0-2", help="0-4 or 0,3,7 (default 0-2)")
    sp.add_argument("--profile", default=DEFAULT_PROFILE, help="ci | quick | paper (default ci)")
    sp.add_argument("--runs", nargs="+", default=None, metavar="KEY", help="compare stored runs by key instead")
    sp.add_argument("--store", default=None, help="run store folder (default $AOBENCH_STORE or results/store)")
    sp.add_argument("--jobs", type=int, default=None, help="parallel runs for what is missing (default: all cores)")
    sp.add_argument("--stored-only", action="store_true",
                    help="from the stored runs only, nothing runs; the rest listed as not run yet")
    sp.add_argument("--json", action="store_true")
    sp.set_defaults(func=cmd_compare)

    sp = sub.add_parser("telemetry", help="summarise a run's MCAP telemetry file")
    sp.add_argument("file", help="telemetry.mcap (in a run folder: aobench runs)")
    sp.add_argument("--json", action="store_true")
    sp.set_defaults(func=cmd_telemetry)

    sp = sub.add_parser("controllers", help="list registered controllers")
    sp.add_argument("--json", action="store_true")
    sp.set_defaults(func=cmd_controllers)

    sp = sub.add_parser("demo", help="compare every controller on a scenario: table + figure")
    sp.add_argument("scenario", nargs="?", default=DEFAULT_SCENARIO)
    sp.add_argument("--profile", default=DEFAULT_PROFILE)
    sp.add_argument("--seed", type=int, default=0)
    sp.add_argument("--device", default="cpu")
    sp.add_argument("--out", default="results/demo", help="folder for the table and figure")
    sp.set_defaults(func=cmd_demo)
    return p


def _check_profile(args) -> None:
    """One error line for an unknown ``--profile`` (or ``runs --profile``), before a command
    looks anything up by it."""
    from scenarios import list_profiles
    for dest in ("profile", "profile_filter"):
        name = getattr(args, dest, None)
        if name is not None and name not in list_profiles():
            raise UnknownNameError("profile", name, list_profiles())


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        _check_profile(args)
        rc = args.func(args)
    except AobenchError as e:
        print(f"aobench: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as e:
        kept = getattr(e, "kept", None)  # store.RunInterrupted: the run's telemetry so far
        print("aobench: interrupted" + (f"; the run's telemetry so far: aobench telemetry {kept}" if kept else ""),
              file=sys.stderr)
        return 130
    except BrokenPipeError:  # `aobench … | head`: the reader left; say nothing more
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    return rc or 0


if __name__ == "__main__":
    sys.exit(main())
