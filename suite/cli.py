"""The ``aobench`` command: scenarios, calibrate, run, tune, controllers, demo."""

import argparse
import json
import sys

__all__ = ["main"]


def _print(obj, as_json: bool, table=None):
    if as_json:
        print(json.dumps(obj, indent=1))
    else:
        print(table(obj) if table else "\n".join(f"{k:24s} {v}" for k, v in obj.items()))


def cmd_scenarios(a):
    from scenarios import list_scenarios, load_scenario
    rows = []
    for name in list_scenarios():
        s = load_scenario(name, a.profile)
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


def cmd_run(a):
    from scenarios import load_scenario
    from suite.runner import run
    s = load_scenario(a.scenario, a.profile, [o for o in a.set if not o.startswith("controller.")])
    settings = {}
    for o in a.set:
        if o.startswith("controller."):
            from scenarios import parse_override
            settings.update(parse_override(o[len("controller."):]))
    r = run(s, a.controller, seed=a.seed, frames=a.frames, settings=settings, device=a.device,
            progress=not a.json)
    _print(r.summary, a.json)


def cmd_tune(a):
    from scenarios import load_scenario
    from suite.tuning import tune, tuned_value
    s = load_scenario(a.scenario, a.profile, a.set)
    r = (tune if a.force else tuned_value)(s, a.controller, device=a.device, progress=not a.json)
    _print({"scenario": s.name, "profile": s.profile, "controller": a.controller, **r}, a.json)


def cmd_controllers(a):
    from controllers.base import _SOURCES, registry
    reg = registry()
    rows = [{"name": n, "source": _SOURCES.get(n, c.__module__), "privileged": c.privileged,
             "learns": c.learns, "defaults": c.defaults} for n, c in sorted(reg.items())]
    _print(rows, a.json, lambda rs: "\n".join(
        f"{r['name']:12s} {r['source']:28s} {'privileged ' if r['privileged'] else ''}{r['defaults']}" for r in rs))


def cmd_demo(a):
    from suite.demo import demo
    demo(a.scenario, a.profile, a.out, seed=a.seed, device=a.device)


def build_parser() -> argparse.ArgumentParser:
    from scenarios import DEFAULT_PROFILE, DEFAULT_SCENARIO
    p = argparse.ArgumentParser(prog="aobench", description="Adaptive-optics control benchmark suite")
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
        sp.add_argument("controller", help="controller name (aobench controllers)")
        sp.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a scenario key (plant.wfs.magnitude=9) or a controller "
                             "setting (controller.gain=0.4)")
        sp.add_argument("--device", default="cpu", help="cpu | cuda")
        if name == "run":
            sp.add_argument("--seed", type=int, default=None)
            sp.add_argument("--frames", type=int, default=None, help="evaluation frames")
        else:
            sp.add_argument("--force", action="store_true", help="re-tune, ignore the cache")
        sp.set_defaults(func=func)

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


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    from suite.errors import AobenchError
    try:
        args.func(args)
    except AobenchError as e:
        print(f"aobench: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("aobench: interrupted", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
