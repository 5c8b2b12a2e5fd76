"""The default executor: long-lived worker processes (``spawn``), one task each at a time.

The parent watches every worker: a task over its timeout has its worker killed and becomes a
``timeout`` row; a worker that dies (segfault, ``os.abort``, OOM kill) loses only its task,
which becomes a ``crashed`` row; a fresh worker takes its place.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import multiprocessing.connection as mpc
import os
import pickle
import signal
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any

from llm_assist.experiments.execute import error_row, run_scenario_task
from llm_assist.experiments.rows import ScenarioRow
from llm_assist.experiments.tasks import (
    Task,
)

TaskFn = Callable[[Task], ScenarioRow]
"""Runs one task to its row (``run_scenario_task`` unless a test swaps it)."""

_SINGLE_THREAD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
                      "MKL_NUM_THREADS": "1", "NUMEXPR_NUM_THREADS": "1"}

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
