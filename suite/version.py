"""``code_version``: the hash of the sources that make a run's numbers.

A run's key and a tuning's key include it, so editing the plant, the calibration, the
loop, a metric, the settings machinery or a controller makes every stored run and tuning
stale; tools, the store, the CLI and the reports are left out (they do not change
numbers). Scenario and profile files are not hashed here: a run's key holds the resolved
scenario itself, so a new or edited TOML changes only the runs it describes.
"""

import functools
import hashlib
from importlib import metadata
import inspect
from pathlib import Path

__all__ = ["RUN_SOURCES", "code_version", "controller_source"]

ROOT = Path(__file__).resolve().parent.parent

#: the files and folders (relative to the project root) whose code makes a run's numbers
RUN_SOURCES = ("suite/optics", "suite/calibration", "suite/config.py", "suite/settings.py", "suite/plant.py",
               "suite/runner.py", "suite/metrics.py", "suite/contrast.py", "suite/tuning.py", "suite/threads.py", "suite/realtime.py",
               "controllers", "scenarios/__init__.py")
_SUFFIXES = (".py", ".cpp")  # the PETS kernel's C++ source is part of its numbers


def _files(root: Path = ROOT) -> list[Path]:
    out = []
    for rel in RUN_SOURCES:
        p = root / rel
        out += [p] if p.is_file() else sorted(q for q in p.rglob("*") if q.suffix in _SUFFIXES
                                              and "__pycache__" not in q.parts)
    return out


@functools.cache
def code_version() -> str:
    """First 12 hex digits of the SHA-256 of every file of :data:`RUN_SOURCES` (path and bytes)."""
    h = hashlib.sha256()
    for p in _files():
        h.update(str(p.relative_to(ROOT)).encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:12]


def controller_source(cls) -> str:
    """``"in-tree"`` for a controller that :func:`code_version` covers (``controllers/``);
    for a plugin, wherever it is installed (editable, inside this folder, site-packages), a
    hash of its distribution's name and version and its module's source."""
    mod = inspect.getmodule(cls)
    if mod is None or Path(inspect.getfile(mod)).resolve().is_relative_to(ROOT / "controllers"):
        return "in-tree"
    top = mod.__name__.partition(".")[0]
    dists = sorted(f"{d}=={metadata.version(d)}" for d in metadata.packages_distributions().get(top, []))
    h = hashlib.sha256(" ".join(dists).encode() + b"\0" + inspect.getsource(mod).encode())
    return h.hexdigest()[:12]
