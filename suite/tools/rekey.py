"""Re-key archived runs whose key moved while the code that made their numbers did not.

A run's key holds ``code_version``; when the rule that computes it changes (which files, how
they are read), or when nothing that runs changed, every archived run is still good but no
longer found. This moves each archived run computed at revision ``--from`` to the key this
checkout gives it, and only if every check holds for that run:

1. its ``config.json`` hashes to its folder's name, and its ``code_version`` is what the old
   revision's own rule gives for its controller in the old revision's tree (so the run was
   computed by that code);
2. this checkout's rule gives the same ``code_version`` in the old tree and here: what runs,
   in every file the key covers, is the same in both;
3. the config with the new ``code_version`` equals, field for field, the config this checkout
   builds for the same :class:`suite.store.RunSpec` (so a sweep here looks up exactly that key);
4. no field of ``summary.json`` names the old key but ``key`` (and ``realtime_ideal_key``,
   which is moved with the ideal run it names).

Usage, from the project root: ``python -m suite.tools.rekey --from REV [--apply]`` (REV: a git
revision; its tree is taken with ``git archive``). Without ``--apply`` it checks and prints.
A run whose ``code_version`` is neither the old nor the new one is left as it is and counted.
"""

import argparse
import json
import os
from pathlib import Path
import shutil
import subprocess
import sys
import tarfile
import tempfile

from suite.archive import _folders, default_archive_root
from suite.errors import AobenchError
from suite.run_folder import config_key
from suite.store import RunSpec
from suite.version import ROOT, code_version

__all__ = ["rekey_plan", "main"]

#: the :class:`RunSpec` fields a run's config holds under the same name
_SPEC_FIELDS = ("controller", "profile", "seed", "settings", "frames", "device", "telemetry_every", "threads",
                "realtime", "compute_speedup", "latency_ms")


def _old_versions(tree: Path, controllers: list[str]) -> dict[str, str]:
    """{controller: code_version} as the old tree's own ``suite.version`` computes it there."""
    code = ("import json, sys; from suite.version import code_version; "
            "print(json.dumps({c: code_version(c) for c in sys.argv[1:]}))")
    env = {**os.environ, "PYTHONPATH": str(tree), "AOBENCH_ARCHIVE": ""}
    out = subprocess.run([sys.executable, "-c", code, *controllers], cwd=tree, env=env, capture_output=True, text=True)
    if out.returncode:
        raise AobenchError(f"the old tree's code_version failed: {out.stderr.strip().splitlines()[-1:]}")
    return json.loads(out.stdout)


def _spec(config: dict) -> RunSpec:
    return RunSpec(config["scenario_name"], overrides=tuple(config.get("overrides", ())),
                   **{k: config[k] for k in _SPEC_FIELDS if k in config})


def rekey_plan(tree: Path, archive: Path) -> tuple[list[tuple[Path, dict, dict]], int]:
    """([(folder, new config, new summary)] of the runs to move, the number left as they are);
    an :class:`AobenchError` names the first run that fails a check."""
    folders = _folders(archive)
    configs = {f: json.loads((f / "config.json").read_text()) for f in folders}
    controllers = sorted({c["controller"] for c in configs.values()})
    old = _old_versions(tree, controllers)
    new = {c: code_version(c) for c in controllers}
    changed = [c for c in controllers if code_version(c, tree) != new[c]]
    moves, renamed, left = [], {}, 0
    for folder, config in configs.items():
        ctrl = config["controller"]
        if config["code_version"] != old[ctrl] or old[ctrl] == new[ctrl]:
            left += 1
            continue
        if config_key(config) != folder.name:
            raise AobenchError(f"{folder}: its config.json does not hash to its name")
        if ctrl in changed:
            raise AobenchError(f"{folder}: {ctrl}'s code differs between the old tree and this one "
                               "(what runs changed: recompute, or show a sample bit-identical first)")
        rekeyed = {**config, "code_version": new[ctrl]}
        spec = _spec(config)
        if json.loads(json.dumps(spec.config(), default=str)) != rekeyed:
            raise AobenchError(f"{folder}: its config is not the one this checkout builds for {spec.label()}")
        renamed[folder.name] = config_key(rekeyed)
        moves.append((folder, rekeyed, json.loads((folder / "summary.json").read_text())))
    out = []
    for folder, config, summary in moves:
        key = renamed[folder.name]
        fixed = {**summary, "key": key, "code_version": config["code_version"]}
        if "realtime_ideal_key" in summary:
            fixed["realtime_ideal_key"] = renamed.get(summary["realtime_ideal_key"], summary["realtime_ideal_key"])
        rest = {k: v for k, v in summary.items() if k not in ("key", "realtime_ideal_key")}
        if folder.name in json.dumps(rest):
            raise AobenchError(f"{folder}: a summary field other than its key names the key")
        out.append((folder, config, fixed))
    return out, left


def _move(folder: Path, config: dict, summary: dict) -> Path:
    """Write the re-keyed run into a copy, rename the copy to its key, remove the old folder."""
    key = config_key(config)
    tmp = folder.parent / f".tmp-rekey-{key}"
    shutil.rmtree(tmp, ignore_errors=True)
    shutil.copytree(folder, tmp)
    (tmp / "config.json").write_text(json.dumps(config, indent=1, default=str))
    (tmp / "summary.json").write_text(json.dumps(summary, indent=1))
    os.rename(tmp, folder.parent / key)
    shutil.rmtree(folder)
    return folder.parent / key


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m suite.tools.rekey", description=__doc__.split("\n\n")[0])
    p.add_argument("--from", dest="rev", required=True, metavar="REV", help="the git revision whose code computed the runs")
    p.add_argument("--archive", type=Path, default=None, help="the archive (default: $AOBENCH_ARCHIVE or results/archive)")
    p.add_argument("--apply", action="store_true", help="move the runs (without it: check and print only)")
    a = p.parse_args(argv)
    archive = a.archive or default_archive_root()
    try:
        if archive is None or not archive.is_dir():
            raise AobenchError(f"--archive {archive}: no such folder")
        with tempfile.TemporaryDirectory(prefix="aobench-rekey-") as tmp:
            tree = Path(tmp)
            git = subprocess.run(["git", "archive", "--format=tar", "-o", str(tree / "tree.tar"), a.rev, "--"],
                                 cwd=ROOT, capture_output=True, text=True)
            if git.returncode:
                raise AobenchError(f"--from {a.rev}: {git.stderr.strip() or 'git archive failed'}")
            with tarfile.open(tree / "tree.tar") as tar:
                tar.extractall(tree, filter="data")
            moves, left = rekey_plan(tree, archive)
    except AobenchError as e:
        raise SystemExit(f"error: {e}") from None
    for folder, config, summary in moves:
        print(f"{_spec(config).label()}: {folder.name} -> {summary['key']}  strehl {summary.get('strehl_h')}")
        if a.apply:
            _move(folder, config, summary)
    print(f"{len(moves)} run(s) {'re-keyed' if a.apply else 'would be re-keyed (dry run)'}, {left} left as they are")


if __name__ == "__main__":
    main()
