"""Run an experiment: resolve its tasks, skip the finished ones, execute the rest, store rows.

Two executors run tasks one scenario at a time and yield rows as they finish:

* :class:`LocalPool` (default): long-lived worker processes (``spawn``), one task each at a
  time. The parent watches every worker: a task over its timeout has its worker killed and
  becomes a ``timeout`` row; a worker that dies (segfault, ``os.abort``, OOM kill) loses only
  its task, which becomes a ``crashed`` row; a fresh worker takes its place.
* :class:`RayExecutor` (``--backend ray``): one Ray task per scenario on a local cluster or an
  existing one (``--address``); ``ray`` is imported only here. Timeouts cancel the Ray task
  (``force=True`` kills its worker), crashed workers become ``crashed`` rows. The LLM cache is
  shared through its SQLite path, so every node must see that file (a shared file system).

Both call the same :func:`~llm_assist.experiments.execute.run_scenario_task`, so the metrics
are identical for the same seeds and cache.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import multiprocessing.connection as mpc
import os
import pickle
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from llm_assist.experiments.config import ConfigError, ExperimentConfig
from llm_assist.experiments.execute import error_row, run_scenario_task
from llm_assist.experiments.rows import ScenarioRow, Status
from llm_assist.experiments.store import ResultsStore
from llm_assist.experiments.tasks import (
    Task,
    expand_tasks,
    resolve_scenario_set,
    uses_llm,
)
from llm_assist.experiments.validate import validate_experiment

__all__ = [
    "LocalPool",
    "RayExecutor",
    "RunSummary",
    "TaskFn",
    "plan_tasks",
    "run_experiment",
]

TaskFn = Callable[[Task], ScenarioRow]

_COMPACT_EVERY_ROWS = 200
_COMPACT_EVERY_S = 120.0
_SINGLE_THREAD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
                      "MKL_NUM_THREADS": "1", "NUMEXPR_NUM_THREADS": "1"}


@dataclass(frozen=True, slots=True)
class RunSummary:
    """What one invocation did.

    Attributes:
        total: Tasks in the experiment.
        skipped: Tasks already in the store (not run again).
        ran: Tasks run now.
        ok: Rows with status ``ok`` among those.
        errors: Rows with status ``error``.
        timeouts: Rows with status ``timeout``.
        crashed: Rows with status ``crashed``.
        wall_time_s: Wall time of this invocation [s].
        out: The results folder.
    """

    total: int
    skipped: int
    ran: int
    ok: int
    errors: int
    timeouts: int
    crashed: int
    wall_time_s: float
    out: str


# ------------------------------------------------------------------------------------ planning
def llm_configs(config: ExperimentConfig, store: ResultsStore, workers: int) -> dict[str | None, Any]:
    """The ``LLMConfig`` per planner ``llm`` preset (``None``: the experiment's), cache included.

    Raises:
        ConfigError: Unknown preset or settings, or a required API key that is not set.
    """
    from llm_assist.llm import LLMConfig, LLMConfigError

    cache_path = config.llm.cache_path or str(store.default_cache_path)
    presets: set[str | None] = {p.llm for p in config.planners if uses_llm(p)}
    out: dict[str | None, Any] = {}
    for preset in presets:
        overrides = dict(config.llm.overrides) if preset is None else {}
        name = preset or config.llm.preset
        try:
            cfg = LLMConfig.preset(name, **overrides, cache_mode=config.llm.cache_mode,
                                   cache_path=None if config.llm.cache_mode == "off"
                                   else cache_path)
        except LLMConfigError as exc:
            raise ConfigError(f"llm: {exc}") from None
        if cfg.backend == "llamacpp" and cfg.n_threads is None:
            # Workers share the cores; llama.cpp's threads would otherwise oversubscribe them.
            cfg = cfg.replace(n_threads=max(1, (os.cpu_count() or 1) // max(1, workers)))
        if cfg.require_key and cfg.cache_mode != "replay" and cfg.api_key_env and not os.environ.get(
            cfg.api_key_env
        ):
            raise ConfigError(f"llm preset {name!r} needs the environment variable "
                              f"{cfg.api_key_env} (or llm.cache_mode = 'replay' with a recorded cache)")
        out[preset] = cfg
    return out


def plan_tasks(config: ExperimentConfig, store: ResultsStore, *, workers: int | None = None,
               cache_dir: str | Path | None = None) -> list[Task]:
    """Every task of the experiment, with paths into the store.

    Raises:
        ConfigError: Bad scenario sets or LLM settings.
    """
    refs = []
    for spec in config.scenarios:
        refs += resolve_scenario_set(spec, cache_dir)
    llm = llm_configs(config, store, workers or config.num_workers)
    return expand_tasks(config, refs, llm_configs=llm, history_dir=store.histories_dir,
                        log_dir=store.logs_dir)


# ------------------------------------------------------------------------------------ local pool
def _watch_parent(parent_pid: int) -> None:
    """Exit when the parent dies (a SIGKILLed runner must not leave workers running)."""
    while True:
        time.sleep(0.5)
        if os.getppid() != parent_pid:
            os._exit(3)


_WARM_MODULES = ("llm_assist.sim.simulator", "llm_assist.metrics", "llm_assist.planners")
"""Imported by each worker before it reports ready, so no task's timeout pays for them."""

_READY = "ready"


def _worker_main(conn: mpc.Connection, task_fn: TaskFn, parent_pid: int) -> None:
    """A pool worker: say ready, then receive a task and send its row, until told to stop."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C
    threading.Thread(target=_watch_parent, args=(parent_pid,), daemon=True).start()
    import importlib

    for name in _WARM_MODULES:
        with contextlib.suppress(Exception):
            importlib.import_module(name)
    try:
        conn.send(_READY)
    except (BrokenPipeError, OSError):
        return
    while True:
        try:
            task = conn.recv()
        except (EOFError, OSError):
            return
        if task is None:
            return
        try:
            row = task_fn(task)
        except Exception as exc:  # a task function that raises loses only its own task
            row = error_row(task, "error", f"task raised {type(exc).__name__}: {exc}")
        try:
            conn.send(row)
        except (BrokenPipeError, OSError):
            return


@contextlib.contextmanager
def _child_env(env: dict[str, str]) -> Iterator[None]:
    """Set environment variables for processes started inside (unless the user set them)."""
    added = {k: v for k, v in env.items() if k not in os.environ}
    os.environ.update(added)
    try:
        yield
    finally:
        for k in added:
            os.environ.pop(k, None)


def _exit_reason(exitcode: int | None) -> str:
    if exitcode is None:
        return "worker process vanished"
    if exitcode < 0:
        try:
            name = signal.Signals(-exitcode).name
        except ValueError:
            name = f"signal {-exitcode}"
        return f"worker process died ({name})"
    return f"worker process exited with code {exitcode}"


@dataclass
class _Worker:
    proc: Any
    conn: mpc.Connection
    ready: bool = False
    spawned: float = field(default_factory=time.monotonic)
    task: Task | None = None
    started: float = 0.0
    started_unix: float = 0.0
    deadline: float = float("inf")


@dataclass
class LocalPool:
    """Worker processes on this machine.

    A worker takes tasks only once it has started up and said so, so a task's timeout counts
    its own run time only (not the seconds a fresh interpreter needs to import numpy).

    Attributes:
        workers: Number of worker processes.
        task_fn: The function a worker runs per task (module level, so it pickles).
        startup_timeout_s: How long a new worker may take to become ready [s].
    """

    workers: int
    task_fn: TaskFn = run_scenario_task
    startup_timeout_s: float = 300.0
    _ctx: Any = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if self.workers < 1:
            raise ValueError("workers must be >= 1")
        self._ctx = mp.get_context("spawn")

    def _spawn(self) -> _Worker:
        parent, child = self._ctx.Pipe(duplex=True)
        with _child_env(_SINGLE_THREAD_ENV):
            proc = self._ctx.Process(target=_worker_main, args=(child, self.task_fn, os.getpid()),
                                     daemon=False, name="llm-assist-worker")
            proc.start()
        child.close()
        return _Worker(proc, parent)

    @staticmethod
    def _stop(w: _Worker, *, kill: bool) -> None:
        if kill:
            with contextlib.suppress(Exception):
                w.proc.kill()
        else:
            with contextlib.suppress(Exception):
                w.conn.send(None)
        w.proc.join(timeout=5)
        if w.proc.is_alive():
            w.proc.kill()
            w.proc.join(timeout=5)
        with contextlib.suppress(Exception):
            w.conn.close()

    def run(self, tasks: Iterable[Task]) -> Iterator[ScenarioRow]:
        """Run tasks, yielding each row as it finishes (in completion order).

        Raises:
            RuntimeError: Workers die before they ever become ready (a broken installation).
        """
        queue = deque(tasks)
        pool = [self._spawn() for _ in range(min(self.workers, len(queue)))]
        failed_starts = 0
        try:
            while queue or any(w.task is not None for w in pool):
                for w in pool:
                    if w.ready and w.task is None and queue:
                        task = queue.popleft()
                        w.task, w.started, w.started_unix = task, time.monotonic(), time.time()
                        w.deadline = w.started + task.timeout_s
                        with contextlib.suppress(BrokenPipeError, OSError):
                            w.conn.send(task)  # a dead idle worker shows up as a crash below
                live = [w for w in pool if w.task is not None or not w.ready]
                if not live:
                    continue
                now = time.monotonic()
                next_deadline = min(w.deadline if w.ready else w.spawned + self.startup_timeout_s
                                    for w in live)
                handles: list[Any] = [w.conn for w in live] + [w.proc.sentinel for w in live]
                ready = set(mpc.wait(handles, timeout=max(0.0, min(next_deadline - now, 1.0))))
                for i, w in enumerate(pool):
                    if not w.ready:
                        if w.conn in ready or w.proc.sentinel in ready:
                            w.ready = self._read_ready(w)
                        if w.ready:
                            failed_starts = 0
                        elif not w.proc.is_alive() or (
                                time.monotonic() - w.spawned > self.startup_timeout_s):
                            failed_starts += 1
                            if failed_starts > 3:
                                raise RuntimeError("worker processes die during start-up "
                                                   f"({_exit_reason(w.proc.exitcode)})")
                            self._stop(w, kill=True)
                            pool[i] = self._spawn()
                        continue
                    if w.task is None:
                        continue
                    row = None
                    if w.conn in ready or w.proc.sentinel in ready:
                        row = self._collect(w)
                    elif time.monotonic() >= w.deadline:
                        row = error_row(w.task, "timeout",
                                        f"timed out after {w.task.timeout_s:g} s (worker killed)",
                                        started_unix=w.started_unix,
                                        wall_time_s=time.monotonic() - w.started,
                                        pid=w.proc.pid or 0)
                        self._stop(w, kill=True)
                    if row is None:
                        continue
                    if row.status in ("timeout", "crashed"):
                        pool[i] = self._spawn()  # the old process is gone
                    else:
                        w.task = None
                    yield row
        finally:
            for w in pool:
                self._stop(w, kill=w.task is not None or not w.ready)

    @staticmethod
    def _read_ready(w: _Worker) -> bool:
        try:
            return bool(w.conn.poll() and w.conn.recv() == _READY)
        except (EOFError, OSError, pickle.UnpicklingError):
            return False

    def _collect(self, w: _Worker) -> ScenarioRow | None:
        """The row of a worker that signalled; a crash row if it died."""
        assert w.task is not None
        task = w.task
        try:
            if w.conn.poll():
                row = w.conn.recv()
                if isinstance(row, ScenarioRow):
                    return row
                return error_row(task, "error", f"worker returned {type(row).__name__}",
                                 started_unix=w.started_unix)
        except (EOFError, OSError, pickle.UnpicklingError):
            pass
        if w.proc.is_alive():
            w.proc.join(timeout=0.5)
            if w.proc.is_alive():
                return None  # a spurious wake-up
        w.proc.join(timeout=5)
        row = error_row(task, "crashed", f"{_exit_reason(w.proc.exitcode)} while running "
                        f"{task.describe()}", started_unix=w.started_unix,
                        wall_time_s=time.monotonic() - w.started, pid=w.proc.pid or 0)
        self._stop(w, kill=True)
        return row


# ------------------------------------------------------------------------------------ ray
def _ray_entry(payload: bytes, sys_path: list[str]) -> Iterator[Any]:
    """The Ray task (a streaming generator): say started, then run one task and yield its row.

    Making the driver's import path visible first lets tests and user planners given by import
    path run on a local cluster.
    """
    for p in reversed(sys_path):
        if p and p not in sys.path and os.path.isdir(p):
            sys.path.insert(0, p)
    task_fn, task = pickle.loads(payload)
    yield _READY
    try:
        row = task_fn(task)
    except Exception as exc:
        row = error_row(task, "error", f"task raised {type(exc).__name__}: {exc}")
    yield pickle.dumps(row)


#: Settings for a local Ray cluster started here (loopback only). A Ray worker process spends
#: seconds of CPU importing Ray; on two busy cores it can miss the raylet's default 60 s
#: registration window, after which the raylet gives up on the worker ("have not registered
#: within the timeout") and the tasks never start.
RAY_SYSTEM_CONFIG: dict[str, int] = {"worker_register_timeout_seconds": 600}


@dataclass
class _RayFlight:
    task: Task
    submitted: float
    started: float | None = None
    started_unix: float = 0.0


@dataclass
class RayExecutor:
    """One Ray task per scenario.

    Each Ray task first reports that it started, so its timeout counts its own run time only
    (not a worker process starting up after another was killed).

    Attributes:
        workers: Tasks in flight at once (``None``: the cluster's CPU count).
        address: Existing cluster (``None``: reuse an initialised Ray, else start a local one).
        task_fn: The function run per task.
        startup_timeout_s: How long a task may wait to start [s].
    """

    workers: int | None = None
    address: str | None = None
    task_fn: TaskFn = run_scenario_task
    startup_timeout_s: float = 600.0

    def run(self, tasks: Iterable[Task]) -> Iterator[ScenarioRow]:
        """Run tasks on Ray, yielding rows as they finish."""
        try:
            import ray
        except ModuleNotFoundError:
            raise ConfigError("the ray backend needs ray: pip install 'llm-assist[ray]'") from None
        started_here = False
        if not ray.is_initialized():
            with _child_env(_SINGLE_THREAD_ENV):
                if self.address:
                    ray.init(address=self.address, include_dashboard=False,
                             log_to_driver=False)
                else:
                    ray.init(num_cpus=self.workers, include_dashboard=False,
                             log_to_driver=False, _node_ip_address="127.0.0.1",
                             _system_config=dict(RAY_SYSTEM_CONFIG))
            started_here = True
        try:
            yield from self._run(ray, deque(tasks))
        finally:
            if started_here:
                ray.shutdown()

    def _run(self, ray: Any, queue: deque[Task]) -> Iterator[ScenarioRow]:
        capacity = self.workers or max(1, int(ray.cluster_resources().get("CPU", 1)))
        remote = ray.remote(num_cpus=1, max_retries=0, num_returns="streaming")(_ray_entry)
        sys_path = [p for p in sys.path if p]
        flight: dict[Any, _RayFlight] = {}
        try:
            while queue or flight:
                while queue and len(flight) < capacity:
                    task = queue.popleft()
                    gen = remote.remote(pickle.dumps((self.task_fn, task)), sys_path)
                    flight[gen] = _RayFlight(task, time.monotonic())
                now = time.monotonic()
                next_deadline = min(f.started + f.task.timeout_s if f.started is not None
                                    else f.submitted + self.startup_timeout_s
                                    for f in flight.values())
                ready, _ = ray.wait(list(flight), num_returns=1,
                                    timeout=max(0.0, min(next_deadline - now, 1.0)))
                for gen in ready:
                    row = self._advance(ray, gen, flight[gen])
                    if row is not None:
                        del flight[gen]
                        yield row
                now = time.monotonic()
                for gen, f in list(flight.items()):
                    if f.started is not None and now - f.started >= f.task.timeout_s:
                        row = error_row(f.task, "timeout", f"timed out after "
                                        f"{f.task.timeout_s:g} s (Ray task cancelled)",
                                        started_unix=f.started_unix, wall_time_s=now - f.started)
                    elif f.started is None and now - f.submitted >= self.startup_timeout_s:
                        row = error_row(f.task, "error", "the Ray task did not start within "
                                        f"{self.startup_timeout_s:g} s")
                    else:
                        continue
                    ray.cancel(gen, force=True)
                    del flight[gen]
                    yield row
        finally:
            for gen in flight:
                with contextlib.suppress(Exception):
                    ray.cancel(gen, force=True)

    @staticmethod
    def _advance(ray: Any, gen: Any, f: _RayFlight) -> ScenarioRow | None:
        """Consume the generator's next item: the start signal (``None``) or the final row."""
        wall = time.monotonic() - (f.started if f.started is not None else f.submitted)
        try:
            ref = next(gen)
            item = ray.get(ref)
        except StopIteration:
            return error_row(f.task, "error", "the Ray task ended without a row",
                             started_unix=f.started_unix, wall_time_s=wall)
        except (ray.exceptions.WorkerCrashedError, ray.exceptions.NodeDiedError,
                ray.exceptions.LocalRayletDiedError) as exc:
            return error_row(f.task, "crashed", f"Ray worker died while running "
                             f"{f.task.describe()}: {type(exc).__name__}",
                             started_unix=f.started_unix, wall_time_s=wall)
        except ray.exceptions.RayError as exc:
            text = str(exc)
            status: Status = "crashed" if "died" in text or "crash" in text.lower() else "error"
            return error_row(f.task, status, f"Ray task failed: {text}",
                             started_unix=f.started_unix, wall_time_s=wall)
        if item == _READY:
            f.started, f.started_unix = time.monotonic(), time.time()
            return None
        row = pickle.loads(item)
        if not isinstance(row, ScenarioRow):
            return error_row(f.task, "error", f"Ray task returned {type(row).__name__}",
                             started_unix=f.started_unix, wall_time_s=wall)
        return row


# ------------------------------------------------------------------------------------ driver
class _Progress:
    """A rich progress bar with ETA and a running count of failed tasks."""

    def __init__(self, total: int, enabled: bool, name: str) -> None:
        self.enabled = enabled and total > 0
        self.failed = 0
        self._bar: Any = None
        if self.enabled:
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                SpinnerColumn,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )

            self._bar = Progress(SpinnerColumn(), TextColumn("[bold]{task.description}"),
                                 BarColumn(), MofNCompleteColumn(),
                                 TextColumn("[red]{task.fields[failed]} failed"),
                                 TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn(),
                                 transient=False)
            self._bar.start()
            self._id = self._bar.add_task(name, total=total, failed=0)

    def advance(self, row: ScenarioRow) -> None:
        if row.status != "ok":
            self.failed += 1
        if self._bar is not None:
            self._bar.update(self._id, advance=1, failed=self.failed)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.stop()


def run_experiment(config: ExperimentConfig, out: str | Path, *, backend: str | None = None,
                   workers: int | None = None, address: str | None = None,
                   progress: bool = True, retry_failed: bool = False,
                   task_fn: TaskFn = run_scenario_task, cache_dir: str | Path | None = None,
                   on_row: Callable[[ScenarioRow], None] | None = None) -> RunSummary:
    """Run (or resume) an experiment into a results folder.

    Args:
        config: The experiment.
        out: Results folder (created; an existing one must hold the same experiment).
        backend: ``local`` or ``ray`` (default: the config's).
        workers: Parallel workers (default: the config's, else the CPU count).
        address: Ray cluster address (default: the config's).
        progress: Show a progress bar.
        retry_failed: Run failed tasks (error, timeout, crashed) again.
        task_fn: The per-task function (tests substitute their own).
        cache_dir: Where built-in scenario suites are cached (default: the suite's cache).
        on_row: Called with every new row after it is stored.

    Raises:
        ConfigError: Invalid scenario sets, planners or LLM settings.
        StoreError: The folder is in use or belongs to another experiment.
    """
    t0 = time.monotonic()
    overrides: dict[str, Any] = {}
    if backend is not None:
        overrides["backend"] = backend
    if workers is not None:
        overrides["workers"] = workers
    if address is not None:
        overrides["ray_address"] = address
        overrides.setdefault("backend", "ray")
    if overrides:
        config = config.replace(**overrides)
    # Everything checkable is checked before the results folder exists or a suite is built.
    validate_experiment(config, llm_configs(config, ResultsStore(out), config.num_workers),
                        planners=task_fn is run_scenario_task)
    store = ResultsStore.create_or_open(out, config)
    with store.locked():
        store.compact()  # absorb the rows of an interrupted run
        tasks = plan_tasks(config, store, workers=config.num_workers, cache_dir=cache_dir)
        done = store.done_ids(include_errors=not retry_failed)
        todo = [t for t in tasks if t.task_id not in done]
        store.log_event("run_start", backend=config.backend, workers=config.num_workers,
                        total=len(tasks), todo=len(todo), pid=os.getpid())
        executor: LocalPool | RayExecutor
        if config.backend == "ray":
            executor = RayExecutor(config.workers, config.ray_address, task_fn)
        else:
            executor = LocalPool(min(config.num_workers, max(1, len(todo))), task_fn)
        counts = {"ok": 0, "error": 0, "timeout": 0, "crashed": 0}
        bar = _Progress(len(todo), progress, config.name)
        since_compact, last_compact = 0, time.monotonic()
        try:
            for row in executor.run(todo) if todo else iter(()):
                store.write_row(row)
                store.log_event("task_done", task_id=row.task_id, status=row.status,
                                planner=row.planner, mode=row.mode,
                                scenario=row.scenario_token, seed=row.seed,
                                wall_time_s=round(row.wall_time_s, 3))
                counts[row.status] = counts.get(row.status, 0) + 1
                bar.advance(row)
                if on_row is not None:
                    on_row(row)
                since_compact += 1
                if (since_compact >= _COMPACT_EVERY_ROWS
                        or time.monotonic() - last_compact > _COMPACT_EVERY_S):
                    store.compact()
                    since_compact, last_compact = 0, time.monotonic()
        finally:
            bar.close()
            store.compact()
        summary = RunSummary(total=len(tasks), skipped=len(tasks) - len(todo), ran=len(todo),
                             ok=counts["ok"], errors=counts["error"],
                             timeouts=counts["timeout"], crashed=counts["crashed"],
                             wall_time_s=time.monotonic() - t0, out=str(store.root))
        store.log_event("run_end", **{k: v for k, v in
                                      _summary_dict(summary).items() if k != "out"})
        return summary


def _summary_dict(s: RunSummary) -> dict[str, Any]:
    return {f: getattr(s, f) for f in RunSummary.__slots__}
