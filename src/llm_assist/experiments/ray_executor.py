"""The Ray executor (``--backend ray``): one Ray task per scenario; ``ray`` is imported only here.

Runs on a local cluster or an existing one (``--address``). Timeouts cancel the Ray task
(``force=True`` kills its worker), crashed workers become ``crashed`` rows. The LLM cache is
shared through its SQLite path, so every node must see that file (a shared file system).
"""

from __future__ import annotations

import contextlib
import os
import pickle
import sys
import time
from collections import deque
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from typing import Any

from llm_assist.experiments.config import ConfigError
from llm_assist.experiments.execute import error_row, run_scenario_task
from llm_assist.experiments.local_pool import (
    _READY,
    _SINGLE_THREAD_ENV,
    TaskFn,
    _child_env,
)
from llm_assist.experiments.rows import ScenarioRow, Status
from llm_assist.experiments.tasks import Task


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


def init_local_ray(ray: Any, num_cpus: int | None) -> None:
    """Start a local Ray cluster on loopback with :data:`RAY_SYSTEM_CONFIG`."""
    ray.init(num_cpus=num_cpus, include_dashboard=False, log_to_driver=False,
             _node_ip_address="127.0.0.1", _system_config=dict(RAY_SYSTEM_CONFIG))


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
                    init_local_ray(ray, self.workers)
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
