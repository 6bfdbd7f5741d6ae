"""The run archive: finished runs kept in git, so a fresh clone holds every long measurement that landed.

The run store (``results/store/``) is not tracked; a run that took an hour is lost with the
checkout that computed it. The store copies each run of a profile in
:data:`ARCHIVED_PROFILES` that a table can plan (:func:`archived_automatically`), and
``aobench archive`` any other complete run, into
``results/archive/<profile>/<key>/`` (tracked): the store's files without the telemetry
(``config.json``, ``summary.json``, ``learning.json``, ``contrast.npy`` and ``frames.npz``,
the last re-saved with ``np.savez_compressed``: the same arrays, bit for bit). Every store
that opens restores the archived runs it lacks (:func:`restore`), so the tables, figures,
``compare`` and sweeps reuse them as stored runs, and a sweep continues where the archive
stops. An archived folder is restored only if it is complete and its ``config.json``
hashes to its name (a hand-edited or truncated entry is skipped with one warning line).

``$AOBENCH_ARCHIVE`` names the archive (default ``results/archive`` in the working
directory); an empty value switches it off (CI's regression recomputes its runs).
"""

import json
import os
from pathlib import Path
import shutil
import sys

import numpy as np

from .errors import AobenchError
from .run_folder import check_folder, config_key, damage

__all__ = ["ARCHIVED_PROFILES", "archive_run", "archive_runs", "archived", "archived_automatically", "default_archive_root",
           "restore"]

#: the profiles whose runs the store archives as they finish, so that a fresh clone's tables
#: and figures read them at once (CI's regression recomputes its `ci` runs all the same)
ARCHIVED_PROFILES = ("ci", "quick", "paper")
#: what an archived run keeps of its store folder (``contrast.npy`` when the run made one)
ARCHIVE_FILES = ("config.json", "summary.json", "learning.json", "contrast.npy", "frames.npz")


def default_archive_root() -> Path | None:
    """``$AOBENCH_ARCHIVE`` or ``results/archive``; None when the variable is set empty (off)."""
    root = os.environ.get("AOBENCH_ARCHIVE", "results/archive")
    return Path(root) if root else None


def archived_automatically(config: dict) -> bool:
    """Whether the store archives the run of ``config`` as it finishes: a run of an
    :data:`ARCHIVED_PROFILES` profile that a table can plan, i.e. the scenario as registered
    (no ``--set`` override, no ``--scenario-file``) for its full length (no ``--frames``).
    Any other complete run goes in with ``aobench archive``."""
    if config.get("profile") not in ARCHIVED_PROFILES or config.get("overrides") or config.get("frames") is not None:
        return False
    from scenarios import load_scenario
    from .config import to_dict
    try:
        registered = to_dict(load_scenario(config["scenario_name"], config["profile"]))
    except (AobenchError, KeyError):
        return False  # a scenario file's own name
    return json.loads(json.dumps(registered, default=str)) == json.loads(json.dumps(config["scenario"], default=str))


def _why_not_restored(path: Path) -> str | None:
    """Why the archived folder ``path`` is not a run to restore (None: it is one)."""
    if why := damage(path):
        return why
    try:
        key = config_key(json.loads((path / "config.json").read_text()))
    except (OSError, ValueError) as e:
        return f"unreadable config.json ({type(e).__name__})"
    return None if key == path.name else f"its config.json hashes to {key}, not to its name"


def _restorable(path: Path) -> bool:
    """Whether the archived folder ``path`` can be restored; if not, one warning line says why."""
    if why := _why_not_restored(path):
        print(f"aobench: warning: the archived run {path} is skipped: {why}", file=sys.stderr)
    return why is None


def _folders(root: Path | None) -> list[Path]:
    """The run folders under ``root`` (``<profile>/<key>/``), in name order."""
    if root is None or not Path(root).is_dir():
        return []
    visible = lambda p: p.is_dir() and not p.name.startswith(".")  # noqa: E731
    return [path for profile in sorted(filter(visible, Path(root).iterdir()))
            for path in sorted(filter(visible, profile.iterdir()))]


def archived(root: Path | None) -> dict[str, Path]:
    """{key: folder} of the complete archived runs under ``root``; a damaged one is named on stderr."""
    return {path.name: path for path in _folders(root) if _restorable(path)}  # a key names one profile


def restore(store, root: Path | None) -> list[str]:
    """Copy into ``store`` (a :class:`suite.store.RunStore`) the archived runs it lacks; their keys."""
    restored = []
    for path in _folders(root):
        if damage(store.root / path.name) is None:
            continue
        if _restorable(path) and store.adopt(path, path.name):
            restored.append(path.name)
    return restored


def archive_run(run, root: Path) -> bool:
    """Copy the stored run ``run`` (a :class:`suite.store.StoredRun`) into the archive ``root``
    (atomically: a temporary folder renamed into place); False if it is there already."""
    dest = Path(root) / run.summary["profile"] / run.key
    if dest.is_dir() and _why_not_restored(dest) is None:
        return False
    check_folder(check_folder(root, "--archive", "the archive writes its runs there") / dest.parent.name,
                 "--archive", "the archive writes its runs there")
    tmp = dest.parent / f".tmp-{os.getpid()}-{run.key}"
    shutil.rmtree(tmp, ignore_errors=True)
    try:
        tmp.mkdir()
        for name in ARCHIVE_FILES[:-1]:
            if (run.path / name).is_file():
                shutil.copy2(run.path / name, tmp / name)
        np.savez_compressed(tmp / "frames.npz", **run.frames)
        shutil.rmtree(dest, ignore_errors=True)  # a damaged copy
        os.rename(tmp, dest)
    except OSError as e:
        if dest.is_dir() and _why_not_restored(dest) is None:
            return False  # another process archived it meanwhile
        raise AobenchError(f"--archive {root}: cannot write {dest} ({e.strerror})") from None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return True


def archive_runs(store, root: Path, profile: str | None = None, scenario: str | None = None,
                 controller: str | None = None) -> tuple[int, int]:
    """Copy the store's complete runs (filtered) into the archive ``root``; (added, already there)."""
    added = [archive_run(store.load(r["key"]), root) for r in store.query(scenario, controller, profile)]
    return sum(added), len(added) - sum(added)
