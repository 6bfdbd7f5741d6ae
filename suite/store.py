"""The run store: every run computed once, kept whole, found again through an SQLite index.

A run's key is a hash of (resolved scenario with profile, controller and its settings,
seed, frames, device, telemetry decimation, code version). Its folder ``<root>/<key>/``:

``config.json``     the resolved scenario, controller, settings overrides, seed, code version
``summary.json``    the run's summary (what ``aobench run --json`` prints)
``frames.npz``      per-frame columns: residual_rms_m, open_loop_rms_m, reward (B, T) ;
                    latency_s (T,) ; command (T, B, 1): the DM command a_t held during frame t
                    (= the controller's v_{t−2}) of the actuator nearest the pupil centre
``learning.json``   per-episode learning curve (Strehl, reward, training stats)
``contrast.npy``    long-exposure raw contrast map (B, M, M), 2 px per λ/D (when on)
``telemetry.mcap``  MCAP telemetry (suite/telemetry.py; when on)

A run is written into ``.tmp-<host>-<pid>-<key>/`` and renamed into place, so a process
killed at any moment leaves a complete run or none; a dead writer's temp folder is
removed the next time the store is opened. A run stopped with Ctrl-C stores nothing but
keeps its telemetry so far, ``.interrupted/<key>.mcap`` (the last one per run; read it
with ``aobench telemetry``). ``index.sqlite`` lists the runs and is
re-synchronised with the folders on open.
"""

from dataclasses import asdict, dataclass, field, replace
import contextlib
import fcntl
import functools
import json
import math
import os
from pathlib import Path
import shutil
import socket
import sqlite3
import sys
import time

import numpy as np

from .errors import AobenchError
from .run_folder import check_folder, config_key, damage
from .version import code_version, controller_source

__all__ = ["RunInterrupted", "RunSpec", "RunStore", "StoredRun", "default_store_root", "measured_latency_ms", "realtime_label",
           "parse_row_name", "realtime_frames", "row_name"]

RUN_FORMAT = 1
_HOST = socket.gethostname().replace("-", "_")


def default_store_root() -> Path:
    """``$AOBENCH_STORE`` or ``results/store`` in the working directory."""
    return Path(os.environ.get("AOBENCH_STORE", "results/store"))


@dataclass(frozen=True)
class RunSpec:
    """One run: scenario (+ ``--set`` overrides), controller (+ setting overrides), seed.

    ``frames`` overrides the evaluation length; ``telemetry_every`` decimates the MCAP
    array channels (0 switches telemetry off). ``scenario_file``: a scenario TOML outside
    the registry (its name is ``scenario``, the file's stem); the key holds the resolved
    scenario, not the path, so a copy of the file elsewhere is the same run. ``realtime``
    (``suite.realtime``): "off" (ideal), "measured" (the step time is the p99 act() time of
    the same run in ideal mode, which the store computes or reuses and whose key the
    summary names) or "fixed" (``latency_ms``); both divided by ``compute_speedup``, and both
    take their background work's times (refits, training) from that ideal run. ``threads``: the torch threads the run
    computes with, part of the key, because float sums in another order give other
    numbers: one key, one set of numbers, whoever computes it.
    """

    scenario: str
    controller: str
    profile: str = "ci"
    seed: int = 0
    overrides: tuple[str, ...] = ()
    settings: dict = field(default_factory=dict)
    frames: int | None = None
    device: str = "cpu"
    telemetry_every: int = 1
    threads: int = 1
    scenario_file: str | None = None
    realtime: str = "off"
    compute_speedup: float = 1.0
    latency_ms: float | None = None

    def load(self):
        from scenarios import load_scenario
        return load_scenario(self.scenario, self.profile, list(self.overrides), path=self.scenario_file)

    def config(self) -> dict:
        """Everything the key hashes, JSON-ready; every field checked first (a bad spec is a
        one-line error before the store is touched)."""
        from controllers.base import get_controller
        from .config import SEED_LIMIT, to_dict
        from .runner import check_length, resolve_device
        from .settings import controller_settings
        cls = get_controller(self.controller)
        if self.telemetry_every < 0:
            raise AobenchError(f"telemetry every = {self.telemetry_every}: must be ≥ 0 (0 = off)")
        if not 0 <= self.seed < SEED_LIMIT:
            raise AobenchError(f"--seed {self.seed}: must be in [0, 2^63)")
        if self.frames is not None and self.frames <= 0:
            raise AobenchError(f"--frames {self.frames}: must be > 0")
        if not 1 <= self.threads <= 1024:
            raise AobenchError(f"--threads {self.threads}: must be ≥ 1")
        self.check_realtime()
        resolve_device(self.device, available=False)  # a CUDA run's key is known on any machine
        scenario = self.load()
        controller_settings(cls, scenario.controllers.get(cls.name, {}), dict(self.settings))
        check_length(scenario, self.controller, self.frames)
        return {"format": RUN_FORMAT, "code_version": code_version(self.controller), "controller_source": controller_source(cls),
                "scenario": to_dict(scenario), **{k: v for k, v in asdict(self).items() if k not in ("scenario", "scenario_file")},
                "scenario_name": self.scenario}

    def check_realtime(self) -> None:
        from .realtime import REALTIME_MODES
        if self.realtime not in REALTIME_MODES:
            raise AobenchError(f"--realtime {self.realtime!r}: valid choices: {', '.join(REALTIME_MODES)}")
        if not (self.compute_speedup > 0 and math.isfinite(self.compute_speedup)):
            raise AobenchError(f"--speedup {self.compute_speedup}: must be a finite number > 0")
        if self.realtime == "fixed" and not (self.latency_ms is not None and 0 <= self.latency_ms < math.inf):
            raise AobenchError("--realtime fixed needs --latency-ms L (a step's compute time, ms, ≥ 0)")
        if self.realtime != "fixed" and self.latency_ms is not None:
            raise AobenchError(f"--latency-ms applies to --realtime fixed only (this run: {self.realtime})")
        if self.realtime == "off" and self.compute_speedup != 1.0:
            raise AobenchError("--speedup applies to --realtime measured or fixed only")

    def ideal(self) -> "RunSpec":
        """The same run in ideal mode (compute takes no time)."""
        return replace(self, realtime="off", compute_speedup=1.0, latency_ms=None)

    def key(self) -> str:
        return config_key(self.config())

    def label(self) -> str:
        return f"{self.scenario}/{self.profile}/{self.controller}/seed {self.seed}"


def row_name(spec: RunSpec) -> str:
    """The table row a run belongs to: its controller, with the settings it overrides as
    ``name[key=value,...]`` (``pets[model=linear]``), so a variant never averages with the default."""
    if not spec.settings:
        return spec.controller
    toml = lambda v: str(v).lower() if isinstance(v, bool) else str(v)  # noqa: E731  (True → true: parse_row_name reads it back)
    return f"{spec.controller}[{','.join(f'{k}={toml(v)}' for k, v in sorted(spec.settings.items()))}]"


def realtime_label(mode: str, compute_speedup: float = 1.0, latency_ms: float | None = None) -> str:
    """A run's real-time mode in words: ``off``, ``measured ×X`` or ``fixed L ms``."""
    if mode == "measured":
        return f"measured ×{compute_speedup:g}"
    return f"fixed {latency_ms:g} ms" if mode == "fixed" else mode


def parse_row_name(text: str, base: dict | None = None) -> tuple[str, dict]:
    """:func:`row_name`'s inverse: ``"pets[model=linear]"`` → ``("pets", {"model": "linear"})``
    (values in TOML syntax, bare words strings); a plain name has no settings. ``base`` (the
    ``--set controller.*`` settings) comes under the name's; one setting given both ways
    with two values is an error."""
    from scenarios import parse_override
    name, bracket, rest = text.partition("[")
    settings = {}
    if bracket:
        if not rest.endswith("]") or not rest[:-1].strip():
            raise AobenchError(f"{text!r}: expected CONTROLLER[KEY=VALUE,...], e.g. pets[model=linear]")
        for item in rest[:-1].split(","):
            settings.update(parse_override(item))
    base = dict(base or {})
    for k, v in settings.items():
        if k in base and base[k] != v:
            raise AobenchError(f"{text!r} and --set controller.{k}={base[k]!r} give {k} two values")
    return name, {**base, **settings}


def measured_latency_ms(ideal: "StoredRun") -> float:
    """The step time L (ms) a ``--realtime measured`` run takes from its ideal run: the p99 act() time."""
    return float(ideal.summary["latency_ms_p99"])


def realtime_frames(spec: "RunSpec", ideal: "StoredRun", frame_rate_hz: float) -> tuple[float, int, dict[str, int]]:
    """(L ms, k, k_b per label of background work) of a real-time run of ``spec`` from its
    ideal run: L is ``spec.latency_ms`` (fixed) or the ideal run's p99 step (measured); the
    background work's times are the ideal run's; both divided by ``spec.compute_speedup``."""
    from .realtime import background_delays, delay_frames
    latency_ms = float(spec.latency_ms) if spec.realtime == "fixed" else measured_latency_ms(ideal)
    x = spec.compute_speedup
    return (latency_ms, delay_frames(latency_ms / 1e3, frame_rate_hz, x),
            background_delays(ideal.summary.get("background_ms", {}), frame_rate_hz, x))


@dataclass
class StoredRun:
    """A finished run read back from its folder (arrays loaded on demand)."""

    key: str
    path: Path
    summary: dict
    config: dict
    reused: bool = False  # read from the store, not computed by the call that returned it

    @functools.cached_property
    def frames(self) -> dict:
        with np.load(self.path / "frames.npz") as z:
            return {k: z[k] for k in z.files}

    @property
    def learning_curve(self) -> list:
        p = self.path / "learning.json"
        return json.loads(p.read_text()) if p.exists() else []

    @property
    def contrast(self) -> np.ndarray | None:
        p = self.path / "contrast.npy"
        return np.load(p) if p.exists() else None

    @property
    def telemetry_path(self) -> Path | None:
        p = self.path / "telemetry.mcap"
        return p if p.exists() else None


_COLUMNS = ("key TEXT PRIMARY KEY, scenario TEXT, profile TEXT, controller TEXT, seed INTEGER, "
            "device TEXT, strehl_h REAL, residual_rms_nm REAL, stable INTEGER, latency_ms_p50 REAL, "
            "latency_ms_p99 REAL, code_version TEXT, settings TEXT, created REAL")


def _central_actuator(calib) -> int:
    n = calib.n_side
    r, c = np.divmod(calib.actuator_index, n)
    return int(np.argmin((r - (n - 1) / 2) ** 2 + (c - (n - 1) / 2) ** 2 + 1e-3 * c))


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class RunInterrupted(KeyboardInterrupt):
    """Ctrl-C during a run: nothing is stored; ``kept`` is where its telemetry so far went
    (None: it wrote none)."""

    def __init__(self, kept: Path | None):
        super().__init__(kept)
        self.kept = kept


class RunStore:
    """Runs on disk under ``root`` (default :func:`default_store_root`), with an SQLite index.

    A folder that is not a complete run (a stray folder, a half-written or damaged run) is
    skipped: it is listed by :meth:`damaged`, never indexed, never served; asking for its
    run computes it again. ``index.sqlite`` is derived data: a corrupt one is rebuilt from
    the folders with a warning. Two processes asking for the same run compute it once: the
    second waits on the run's lock (``.locks/<key>.lock``, ``fcntl``) and reuses it. The
    runs of ``archive`` (:mod:`suite.archive`; "default": ``$AOBENCH_ARCHIVE`` or
    ``results/archive``, None: none) that the store lacks are copied in when it opens
    (their keys: ``restored``), and each new run of an archived profile is copied there.
    """

    def __init__(self, root=None, archive="default"):
        from .archive import default_archive_root, restore
        if root is not None and str(root) == "" or root is None and os.environ.get("AOBENCH_STORE") == "":
            raise AobenchError("--store '': give a folder")
        self.root = Path(root) if root is not None else default_store_root()
        check_folder(self.root)
        self._clean_dead_temporaries()
        self.archive = default_archive_root() if archive == "default" else archive
        self.restored = restore(self, self.archive)
        if self.restored:
            print(f"aobench: restored {len(self.restored)} run(s) from the archive {self.archive} into the store "
                  f"{self.root}", file=sys.stderr)
        self.sync_index()

    # -- index -------------------------------------------------------------------------
    def _db(self) -> sqlite3.Connection:
        path = self.root / "index.sqlite"
        try:
            con = sqlite3.connect(path, timeout=60)
            con.execute(f"CREATE TABLE IF NOT EXISTS runs ({_COLUMNS})")
            con.execute("SELECT count(*) FROM runs").fetchone()
            return con
        except sqlite3.DatabaseError as e:
            print(f"aobench: warning: the run index {path} is unreadable ({e}); rebuilding it from the run folders",
                  file=sys.stderr)
            path.unlink(missing_ok=True)
            con = sqlite3.connect(path, timeout=60)
            con.execute(f"CREATE TABLE IF NOT EXISTS runs ({_COLUMNS})")
            return con

    def _index_row(self, key: str, summary: dict, created: float) -> tuple:
        first = lambda v: v[0] if isinstance(v, list) else v  # noqa: E731
        return (key, summary["scenario"], summary["profile"], summary["controller"], summary["seed"],
                summary["device"], first(summary["strehl_h"]), first(summary["residual_rms_nm"]),
                int(bool(first(summary["stable"]))), summary.get("latency_ms_p50"), summary.get("latency_ms_p99"),
                summary.get("code_version"), json.dumps(summary.get("settings", {})), created)

    def _folders(self) -> list[Path]:
        return [p for p in self.root.iterdir() if p.is_dir() and not p.name.startswith(".")]

    def damaged(self) -> dict[str, str]:
        """{folder name: why} of the folders that are not complete runs."""
        return {p.name: why for p in self._folders() if (why := damage(p))}

    def sync_index(self) -> None:
        """Make the index list exactly the complete run folders."""
        complete = {p.name for p in self._folders() if damage(p) is None}
        con = self._db()
        with con:
            indexed = {k for (k,) in con.execute("SELECT key FROM runs")}
            for key in indexed - complete:
                con.execute("DELETE FROM runs WHERE key = ?", (key,))
            for key in complete - indexed:
                p = self.root / key
                con.execute(f"INSERT OR REPLACE INTO runs VALUES ({','.join('?' * 14)})",
                            self._index_row(key, json.loads((p / "summary.json").read_text()),
                                            (p / "summary.json").stat().st_mtime))
        con.close()

    def query(self, scenario=None, controller=None, profile=None) -> list[dict]:
        """Index rows (dicts), filtered, oldest first."""
        where, args = [], []
        for col, val in (("scenario", scenario), ("controller", controller), ("profile", profile)):
            if val is not None:
                where.append(f"{col} = ?")
                args.append(val)
        sql = "SELECT * FROM runs" + (" WHERE " + " AND ".join(where) if where else "") + " ORDER BY created"
        con = self._db()
        con.row_factory = sqlite3.Row
        rows = [dict(r) for r in con.execute(sql, args)]
        con.close()
        for r in rows:
            r["stable"] = bool(r["stable"])
            r["settings"] = json.loads(r["settings"])
            r["row"], r["realtime"], r["threads"] = self._row(r)
        return rows

    def _row(self, r: dict) -> tuple[str, str, int | None]:
        """(table row name, real-time mode, torch threads) of an index row, from its
        ``config.json``: the settings the spec overrides (``pets[model=linear]``), and
        ``off``, ``measured ×X`` or ``fixed L ms``."""
        try:
            cfg = json.loads((self.root / r["key"] / "config.json").read_text())
        except (OSError, ValueError):
            return r["controller"], "?", None
        name = row_name(RunSpec(r["scenario"], r["controller"], settings=cfg.get("settings") or {}))
        return name, realtime_label(cfg.get("realtime", "off"), cfg.get("compute_speedup", 1.0),
                                    cfg.get("latency_ms")), cfg.get("threads")

    # -- runs ----------------------------------------------------------------------------
    @contextlib.contextmanager
    def _lock(self, key: str, exclusive: bool):
        """The run's lock: shared to read it, exclusive to compute or replace it."""
        locks = self.root / ".locks"
        locks.mkdir(exist_ok=True)
        with open(locks / f"{key}.lock", "a") as f:
            fcntl.flock(f, fcntl.LOCK_EX if exclusive else fcntl.LOCK_SH)
            try:
                yield
            finally:
                fcntl.flock(f, fcntl.LOCK_UN)

    def stored_threads(self, spec: RunSpec) -> list[int]:
        """The other torch thread counts at which the store holds ``spec``'s complete run,
        fewest first (a 2-thread paper-size PETS run, where the tables ask for 1 thread)."""
        counts = {r["threads"] for r in self.query(spec.scenario, spec.controller, spec.profile)}
        return [t for t in sorted(c for c in counts if isinstance(c, int) and c != spec.threads)
                if self.has(replace(spec, threads=t))]

    def has(self, spec: RunSpec) -> bool:
        """Whether the store holds the complete run of ``spec``."""
        p = self.root / spec.key()
        return p.is_dir() and damage(p) is None

    def load(self, key: str) -> StoredRun:
        """The complete run ``key``, read whole under its shared lock (a run being replaced
        is read before or after, never half)."""
        with self._lock(key, exclusive=False):
            return self._read(key)

    def _read(self, key: str) -> StoredRun:
        p = self.root / key
        if not p.is_dir():
            raise AobenchError(f"no run {key} in the store {self.root}")
        if why := damage(p):
            raise AobenchError(f"run {key} in the store {self.root} is damaged: {why}")
        run = StoredRun(key, p, json.loads((p / "summary.json").read_text()),
                        json.loads((p / "config.json").read_text()))
        _ = run.frames  # read now, under the lock
        return run

    def get(self, spec: RunSpec, force: bool = False, progress: bool = True) -> StoredRun:
        """The stored run for ``spec``; computed (and stored) if missing, damaged or ``force``.
        While one process computes a run, another asking for it waits and reuses it."""
        key = spec.key()
        if not force and self.has(spec):
            run = self._reused(self.load(key))
            self._archive(run)
            return run
        from .runner import resolve_device
        resolve_device(spec.device)  # a CUDA run not stored needs a CUDA device here
        with self._lock(key, exclusive=True):
            if not force and self.has(spec):  # computed by another process while this one waited
                return self._reused(self._read(key))
            tmp = self.root / f".tmp-{_HOST}-{os.getpid()}-{key}"
            shutil.rmtree(tmp, ignore_errors=True)
            tmp.mkdir()
            try:
                self._compute(spec, key, tmp, progress)
                self._publish(tmp, key)
            except KeyboardInterrupt:
                raise RunInterrupted(self._keep_telemetry(tmp, key)) from None
            finally:
                shutil.rmtree(tmp, ignore_errors=True)
            run = self._read(key)
        self._archive(run)
        return run

    def _archive(self, run: StoredRun) -> None:
        """A run a table can plan, of an archived profile → the archive, if not there (a failure is a warning: the run is stored)."""
        from .archive import archive_run, archived_automatically
        if self.archive is None or not archived_automatically(run.config):
            return
        try:
            archive_run(run, self.archive)
        except AobenchError as e:
            print(f"aobench: warning: run {run.key} is stored but not archived: {e}", file=sys.stderr)

    def adopt(self, source: Path, key: str) -> bool:
        """Copy the complete run folder ``source`` in as run ``key`` if the store lacks it
        (atomically, under the run's lock, as a computed run is published); whether it did."""
        with self._lock(key, exclusive=True):
            if (self.root / key).is_dir() and damage(self.root / key) is None:
                return False
            tmp = self.root / f".tmp-{_HOST}-{os.getpid()}-{key}"
            shutil.rmtree(tmp, ignore_errors=True)
            try:
                shutil.copytree(source, tmp)
                self._publish(tmp, key)
            finally:
                shutil.rmtree(tmp, ignore_errors=True)
        return True

    @staticmethod
    def _reused(run: StoredRun) -> StoredRun:
        run.reused = True
        return run

    def _keep_telemetry(self, tmp: Path, key: str) -> Path | None:
        """An interrupted run's telemetry (closed by ``_compute``) → ``.interrupted/<key>.mcap``."""
        src = tmp / "telemetry.mcap"
        if not src.is_file():
            return None
        dest = self.root / ".interrupted" / f"{key}.mcap"
        dest.parent.mkdir(exist_ok=True)
        os.replace(src, dest)
        return dest

    def _compute(self, spec: RunSpec, key: str, tmp: Path, progress: bool) -> None:
        from .calibration import calibrate
        from .host import host_facts
        from .runner import run
        from .telemetry import TelemetryWriter
        from .threads import fixed_threads
        from .tuning import resolve_settings
        config = spec.config()  # checks the spec, its settings and its length before calibration and tuning
        scenario = spec.load()
        actuator = _central_actuator(calibrate(scenario))
        tele = None
        if spec.telemetry_every:
            tele = TelemetryWriter(tmp / "telemetry.mcap", scenario.plant.frame_rate_hz, spec.telemetry_every,
                                   metadata={"scenario": spec.scenario, "profile": spec.profile,
                                             "controller": spec.controller, "seed": spec.seed, "key": key,
                                             "every": spec.telemetry_every})
        delay, background, timing = self._realtime_delay(spec, scenario, progress)
        try:
            with fixed_threads(spec.threads):
                settings = resolve_settings(scenario, spec.controller, dict(spec.settings), spec.device)
                r = run(scenario, spec.controller, seed=spec.seed, frames=spec.frames, settings=settings,
                        device=spec.device, progress=progress, record_actuators=(actuator,), telemetry=tele,
                        realtime_delay_frames=delay, background_frames=background)
        finally:
            if tele is not None:
                tele.close()
        summary = {**r.summary, **timing, "key": key, "code_version": config["code_version"],
                   "recorded_actuator": actuator, "host": host_facts(spec.threads)}
        np.savez(tmp / "frames.npz", residual_rms_m=r.residual_rms_m, open_loop_rms_m=r.open_loop_rms_m,
                 reward=r.reward, latency_s=r.latency_s, command=r.commands.astype(np.float32),
                 recorded_actuator=np.array([actuator]))
        (tmp / "learning.json").write_text(json.dumps(r.episodes, indent=1))
        if r.contrast is not None:
            np.save(tmp / "contrast.npy", r.contrast.astype(np.float32))
        (tmp / "config.json").write_text(json.dumps(config, indent=1, default=str))
        (tmp / "summary.json").write_text(json.dumps(summary, indent=1))  # written last

    def _realtime_delay(self, spec: RunSpec, scenario, progress: bool) -> tuple[int | None, dict | None, dict]:
        """(k, k_b per label of background work, summary fields) of a real-time run; (None,
        None, {}) in ideal mode. "measured" takes the step time, both modes the background
        work's times, from the ideal run (computed here if the store lacks it)."""
        if spec.realtime == "off":
            return None, None, {}
        ideal = self.get(spec.ideal(), progress=progress)
        latency_ms, k, background = realtime_frames(spec, ideal, scenario.plant.frame_rate_hz)
        return k, background, {"realtime": spec.realtime, "compute_speedup": spec.compute_speedup,
                               "realtime_ideal_key": ideal.key, "realtime_latency_ms": latency_ms}

    def _publish(self, tmp: Path, key: str) -> None:
        """Put the run in place (under the run's exclusive lock, so no reader sees the swap)."""
        final = self.root / key
        if final.exists():  # --force or a damaged run: move the old one aside, then the new one in
            trash = self.root / f".old-{_HOST}-{os.getpid()}-{key}"
            os.rename(final, trash)
            os.rename(tmp, final)
            shutil.rmtree(trash, ignore_errors=True)
        else:
            os.rename(tmp, final)
        with self._db() as con:
            con.execute(f"INSERT OR REPLACE INTO runs VALUES ({','.join('?' * 14)})",
                        self._index_row(key, json.loads((final / "summary.json").read_text()), time.time()))
        con.close()

    def _clean_dead_temporaries(self) -> None:
        for p in self.root.glob(".*-*-*-*"):
            parts = p.name.split("-")
            if len(parts) == 4 and parts[1] == _HOST and parts[2].isdigit() and not _pid_alive(int(parts[2])):
                shutil.rmtree(p, ignore_errors=True)
