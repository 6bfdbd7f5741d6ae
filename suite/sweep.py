"""Sweeps: scenarios × controllers × seeds through the run store, locally or on Dask.

Stored runs are skipped, so a killed sweep restarted does only what is missing. The
tuned values the runs need are computed once each, each before the runs that need it (so
parallel runs do not tune the same gain twice), and a run starts as soon as its own
tunings are done, ahead of the tunings still waiting: a long sweep stores its first runs
after its first tunings, not after all of them. A failed run is reported and does not stop the others; on the
local backend each run has its own worker process, so a worker killed (for memory, say)
costs only its run, and the workers die with the sweep's process.

Backends: ``local`` (a process pool on this machine, default all cores) and ``dask``
(``distributed``: an existing scheduler at ``address``, or a local cluster). Runs on a
CUDA device ask Dask for one ``GPU`` resource (start workers with ``--resources GPU=1``).
"""

from dataclasses import dataclass, field
import os
import sys

from tqdm.auto import tqdm

from .config import SEED_LIMIT
from .errors import AobenchError
from .store import RunSpec, RunStore, parse_row_name

__all__ = ["SweepReport", "WorkerDied", "WorkerFailed", "parse_seeds", "expand", "sweep", "BACKENDS"]

BACKENDS = ("local", "dask")


def parse_seeds(text: str) -> list[int]:
    """``'0-4'`` → [0, 1, 2, 3, 4]; ``'0,3,7'``; ``'2'``."""
    out = []
    try:
        for part in str(text).split(","):
            lo, sep, hi = part.strip().partition("-")
            out.extend(range(int(lo), int(hi) + 1) if sep else [int(lo)])
    except ValueError:
        raise AobenchError(f"--seeds {text!r}: expected a range like 0-4 or a list like 0,3,7") from None
    if not out:
        raise AobenchError(f"--seeds {text!r}: no seeds")
    if not all(0 <= s < SEED_LIMIT for s in out):
        raise AobenchError(f"--seeds {text!r}: seeds must be in [0, 2^63)")
    return sorted(set(out))


def expand(scenarios, controllers, seeds, profile="ci", **spec_fields) -> list[RunSpec]:
    """The sweep's runs, scenario × controller × seed. A controller is a name or a table row's
    ``name[key=value,...]`` (``pets[model=linear]``, on top of ``settings``); names and settings
    are checked here so a typo fails before anything runs."""
    from controllers.base import get_controller
    from scenarios import load_scenario
    from .settings import controller_settings
    common = spec_fields.pop("settings", None)
    rows = [parse_row_name(c, common) for c in controllers]
    for s in scenarios:
        scenario = load_scenario(s, profile, list(spec_fields.get("overrides", ())))
        for name, settings in rows:
            controller_settings(get_controller(name), scenario.controllers.get(name, {}), settings)
    return [RunSpec(s, name, profile, seed, settings=settings, **spec_fields) for s in scenarios
            for name, settings in rows for seed in seeds]


def _run_tunings(sp: RunSpec) -> list[tuple]:
    """The (scenario, profile, overrides, controller to tune, device) that one run asks for."""
    from controllers.base import get_controller
    from .settings import controller_settings, tuned_placeholders
    cls = get_controller(sp.controller)
    try:
        settings = controller_settings(cls, sp.load().controllers.get(cls.name, {}), sp.settings)
    except AobenchError:
        return []  # the run fails on its own and is reported with the others
    return [(sp.scenario, sp.profile, sp.overrides, name, sp.device)
            for name in dict.fromkeys(tuned_placeholders(cls, settings).values())]


def _cost_rank(spec: RunSpec) -> int:
    """0 for PETS (minutes a run), 1 for the other learners, 2 for the rest."""
    from controllers.base import get_controller
    return 0 if spec.controller == "pets" else (1 if get_controller(spec.controller).learns else 2)


def _threads(jobs: int) -> int:
    return max(1, (os.cpu_count() or 1) // max(1, jobs))


def tune_task(scenario, profile, overrides, controller, device) -> str:
    """One tuning in a worker (``suite.tuning`` fixes its threads)."""
    from scenarios import load_scenario
    from .tuning import tuned_value
    tuned_value(load_scenario(scenario, profile, list(overrides)), controller, device=device, progress=False)
    return f"{scenario}/{profile}/{controller}"


def run_task(spec: RunSpec, store_root: str, force: bool = False) -> dict:
    """One run in a worker (with the spec's threads); returns its index row."""
    store = RunStore(store_root)
    stored = store.get(spec, force=force, progress=False)
    s = stored.summary
    return {"key": stored.key, "label": spec.label(), "strehl_h": s["strehl_h"], "stable": s["stable"]}


@dataclass
class SweepReport:
    done: list = field(default_factory=list)  # index rows of the runs computed now
    reused: list = field(default_factory=list)  # labels of runs already stored
    failed: list = field(default_factory=list)  # (label, error message)


_BLAS_THREADS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")


class WorkerFailed(AobenchError):
    """A task raised in its worker; the message is the worker's ``Type: message``."""


class WorkerDied(AobenchError):
    """A local worker process ended without a result (killed, e.g. for memory)."""


def _die_with_parent() -> None:
    """Linux: this process gets SIGKILL when the sweep's process dies (prctl PR_SET_PDEATHSIG)."""
    try:
        import ctypes
        import signal
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)
    except (OSError, AttributeError):
        pass
    if os.getppid() == 1:  # the parent died before the prctl
        os._exit(1)


def _work(conn, fn, args):
    """A worker process: one task, its result or its error message sent back on ``conn``."""
    _die_with_parent()
    import signal
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the sweep's to handle: it ends the workers
    try:
        conn.send((True, fn(*args)))
    except BaseException as e:  # noqa: BLE001  (reported to the sweep, one line)
        conn.send((False, f"{type(e).__name__}: {e}"))
    conn.close()


class _LocalPool:
    """One spawned process per task, at most ``jobs`` at a time, with ``threads`` BLAS threads
    each (as Dask's nanny does), so a run gives the same numbers on either backend. A worker
    that dies costs only its own task; killing the sweep's process kills its workers; Ctrl-C
    (KeyboardInterrupt in :meth:`as_completed`) starts no further task."""

    def __init__(self, jobs, threads):
        import multiprocessing
        self.ctx = multiprocessing.get_context("spawn")
        self.jobs, self.queue, self.running = jobs, [], {}
        self._saved = {k: os.environ.get(k) for k in _BLAS_THREADS}
        os.environ.update({k: str(threads) for k in _BLAS_THREADS})  # the spawned workers inherit it

    def submit(self, fn, *args, gpu=False, first=False):
        """Queue a task; ``first`` ahead of those queued without it."""
        from concurrent.futures import Future
        fut = Future()
        at = sum(1 for q in self.queue if q[3]) if first else len(self.queue)
        self.queue.insert(at, (fut, fn, args, first))
        return fut

    def first_done(self, futures):
        """One of ``futures`` once it is done (running the queue meanwhile)."""
        return next(self.as_completed(futures))

    def _start(self):
        while self.queue and len(self.running) < self.jobs:
            fut, fn, args, _ = self.queue.pop(0)
            mine, theirs = self.ctx.Pipe(duplex=False)
            proc = self.ctx.Process(target=_work, args=(theirs, fn, args), daemon=True)
            proc.start()
            theirs.close()
            self.running[mine] = (fut, proc)

    def as_completed(self, futures):
        from multiprocessing.connection import wait
        wanted = set(futures)
        while any(not f.done() for f in wanted):
            self._start()
            for conn in wait(list(self.running)):
                fut, proc = self.running.pop(conn)
                try:
                    ok, value = conn.recv()
                except (EOFError, OSError):  # no answer: the process ended without one
                    ok, value = False, None
                conn.close()
                proc.join()
                if ok:
                    fut.set_result(value)
                elif value is None:
                    fut.set_exception(WorkerDied(f"the worker died (exit code {proc.exitcode}; killed, e.g. for memory?)"))
                else:
                    fut.set_exception(WorkerFailed(value))
                if fut in wanted:
                    yield fut

    def close(self):
        self.queue.clear()
        for conn, (fut, proc) in self.running.items():
            proc.kill()
            proc.join()
            conn.close()
        self.running.clear()
        for k, v in self._saved.items():
            os.environ.pop(k) if v is None else os.environ.__setitem__(k, v)


class _DaskPool:
    def __init__(self, jobs, address):
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            raise AobenchError("--backend dask needs the 'distributed' package: pip install 'aobench[dask]'") from None
        if address:
            self.cluster, self.client = None, Client(address)
        else:
            import logging
            self.cluster = LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True, dashboard_address=None,
                                        resources=_local_gpu_resources(), silence_logs=logging.ERROR)
            self.client = Client(self.cluster)

    def submit(self, fn, *args, gpu=False, first=False):
        return self.client.submit(fn, *args, pure=False, resources={"GPU": 1} if gpu else None,
                                  priority=1 if first else 0)

    def first_done(self, futures):
        from distributed import wait
        return next(iter(wait(futures, return_when="FIRST_COMPLETED").done))

    def close(self):
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()


def _local_gpu_resources():
    import torch
    return {"GPU": 1} if torch.cuda.is_available() else None


def _run_all(pool, todo: list[RunSpec], store_root: str, force: bool, progress: bool, report: "SweepReport"):
    """The tunings, then each run as soon as the tunings it needs are done (a failed tuning
    counts as done: its runs then fail or tune on their own), submitted ahead of the tunings
    still queued. One progress bar over both."""
    waiting = {i: _run_tunings(sp) for i, sp in enumerate(todo)}  # run → the tunings it needs
    tunings = list(dict.fromkeys(t for need in waiting.values() for t in need))  # in the order runs first need them
    pending = {pool.submit(tune_task, *t, gpu=t[-1].startswith("cuda")): ("tune", t) for t in tunings}
    tuned = set()
    bar = tqdm(total=len(tunings) + len(todo), desc="sweep", unit="task", disable=None if progress else True)

    def release():
        for i in [i for i, need in waiting.items() if tuned.issuperset(need)]:
            del waiting[i]
            sp = todo[i]
            pending[pool.submit(run_task, sp, store_root, force, gpu=sp.device.startswith("cuda"), first=True)] = ("run", sp)

    release()
    while pending:
        fut = pool.first_done(list(pending))
        kind, what = pending.pop(fut)
        label = "tune " + "/".join(what[:2] + what[3:4]) if kind == "tune" else what.label()
        try:
            result = fut.result()
            if kind == "run":
                report.done.append(result)
        except Exception as e:  # one failed task is reported, the others go on
            msg = str(e) if isinstance(e, (WorkerFailed, WorkerDied)) else f"{type(e).__name__}: {e}"
            report.failed.append((label, msg))
            bar.write(f"failed: {label}: {msg}", file=sys.stderr)
        if kind == "tune":
            tuned.add(what)
            release()
        bar.update()
    bar.close()


def sweep(specs: list[RunSpec], store_root=None, jobs: int | None = None, backend: str = "local",
          address: str | None = None, force: bool = False, progress: bool = True) -> SweepReport:
    """Run every spec not yet in the store (all of them with ``force``)."""
    if backend not in BACKENDS:
        raise AobenchError(f"unknown backend {backend!r}; valid choices: {', '.join(BACKENDS)}")
    if address and backend != "dask":
        raise AobenchError("--address needs --backend dask")
    if jobs is not None and jobs < 1:
        raise AobenchError(f"--jobs {jobs}: must be ≥ 1")
    jobs = jobs or os.cpu_count() or 1
    store = RunStore(store_root)
    report = SweepReport()
    todo = []
    for sp in specs:
        try:
            stored = store.has(sp)  # checks the spec too
        except AobenchError as e:  # a bad spec fails alone, reported with the others
            report.failed.append((sp.label(), f"{type(e).__name__}: {e}"))
            continue
        (todo.append(sp) if force or not stored else report.reused.append(sp.label()))
    if not todo:
        return report
    todo.sort(key=_cost_rank)  # longest first, so the short runs fill in around them
    threads = _threads(jobs) if backend == "local" or not address else 1
    pool = _LocalPool(jobs, threads) if backend == "local" else _DaskPool(jobs, address)
    try:
        _run_all(pool, todo, str(store.root), force, progress, report)
    finally:
        pool.close()
    store.sync_index()
    return report
