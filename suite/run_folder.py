"""What a complete run folder is, and the check that a folder can be written: shared by the
run store (``suite/store.py``), the run archive (``suite/archive.py``) and the commands
that write files."""

import hashlib
import json
import os
from pathlib import Path
import re

from .errors import AobenchError

__all__ = ["RUN_FILES", "check_folder", "config_key", "damage"]


def check_folder(root, option: str = "--store", why: str = "the store writes its index and locks there") -> Path:
    """Create the folder that ``option`` names, or say in one line why nothing can be written there."""
    root = Path(root)
    if root.exists() and not root.is_dir():
        raise AobenchError(f"{option} {root}: is a file, not a folder")
    try:
        root.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise AobenchError(f"{option} {root}: cannot create the folder ({e.strerror})") from None
    if not os.access(root, os.W_OK | os.X_OK):
        raise AobenchError(f"{option} {root}: not writable ({why})")
    return root


def config_key(config: dict) -> str:
    """A run's key: the first 16 hex digits of the SHA-256 of its config (``config.json``) as sorted JSON."""
    return hashlib.sha256(json.dumps(config, sort_keys=True, default=str).encode()).hexdigest()[:16]


KEY = re.compile(r"^[0-9a-f]{16}$")
#: the files a complete run folder has (``contrast.npy`` and ``telemetry.mcap`` are optional)
RUN_FILES = ("config.json", "summary.json", "frames.npz", "learning.json")
#: the fields every run's ``summary.json`` has
SUMMARY_KEYS = ("scenario", "profile", "controller", "seed", "device", "strehl_h", "residual_rms_nm", "stable")


def damage(p: Path) -> str | None:
    """Why the folder ``p`` is not a complete run (None: it is one)."""
    if not KEY.match(p.name):
        return "not a run folder (its name is no run key)"
    missing = [f for f in RUN_FILES if not (p / f).is_file()]
    if missing:
        return f"missing {', '.join(missing)}"
    try:
        summary = json.loads((p / "summary.json").read_text())
        json.loads((p / "config.json").read_text())
    except (OSError, ValueError) as e:
        return f"unreadable JSON ({type(e).__name__})"
    if not isinstance(summary, dict) or any(k not in summary for k in SUMMARY_KEYS):
        return "summary.json lacks the run's fields"
    return None
