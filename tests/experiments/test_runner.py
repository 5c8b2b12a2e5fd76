"""The runners: crash isolation, timeouts, resuming after SIGKILL, local pool vs Ray."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from llm_assist.experiments.config import PlannerSpec
from llm_assist.experiments.runner import LocalPool, plan_tasks, run_experiment
from llm_assist.experiments.store import ResultsStore
from tests.experiments.conftest import fake_config
from tests.experiments.fakes import fake_task

ROOT = Path(__file__).resolve().parents[2]


def _metrics(rows: list[dict]) -> dict[str, tuple]:
    keys = ("status", "score", "no_ego_at_fault_collisions", "ego_progress_along_expert_route",
            "min_predicted_score")
    return {r["task_id"]: tuple(r[k] for k in keys) for r in rows}


def test_local_pool_runs_every_task_once(tiny_folder: Path, tmp_path: Path) -> None:
    cfg = fake_config(tiny_folder, seeds=(0, 1))
    summary = run_experiment(cfg, tmp_path / "res", workers=2, progress=False,
                             task_fn=fake_task)
    # Base is deterministic (once per scenario), Cand runs per seed: 12 + 24.
    assert (summary.total, summary.ran, summary.ok) == (36, 36, 36)
    store = ResultsStore.open_existing(tmp_path / "res")
    rows = store.read_table().to_pylist()
    assert len({r["task_id"] for r in rows}) == 36
    # Same numbers as running the task function directly (workers change nothing).
    direct = {t.task_id: fake_task(t) for t in plan_tasks(cfg, store)}
    for r in rows:
        assert r["score"] == direct[r["task_id"]].score
    again = run_experiment(cfg, tmp_path / "res", workers=2, progress=False, task_fn=fake_task)
    assert (again.ran, again.skipped) == (0, 36)


def test_a_worker_that_aborts_or_hangs_loses_only_its_task(tiny_folder: Path,
                                                           tmp_path: Path) -> None:
    planners = (
        PlannerSpec("fake", label="Abort", params={"abort_on": "tiny-002", "sleep_s": 0.05}),
        PlannerSpec("fake", label="Hang", params={"hang_on": "tiny-005"}),
        PlannerSpec("fake", label="Raise", params={"raise_on": "tiny-007"}),
    )
    cfg = fake_config(tiny_folder, planners=planners, timeout_s=3.0)
    t0 = time.monotonic()
    summary = run_experiment(cfg, tmp_path / "res", workers=2, progress=False, task_fn=fake_task)
    assert time.monotonic() - t0 < 60
    assert (summary.total, summary.crashed, summary.timeouts, summary.errors) == (36, 1, 1, 1)
    rows = ResultsStore.open_existing(tmp_path / "res").rows()
    bad = {(r.planner, r.scenario_token): r for r in rows if r.status != "ok"}
    assert set(bad) == {("Abort", "tiny-002"), ("Hang", "tiny-005"), ("Raise", "tiny-007")}
    assert bad[("Abort", "tiny-002")].status == "crashed"
    assert "SIGABRT" in (bad[("Abort", "tiny-002")].error or "")
    assert bad[("Hang", "tiny-005")].status == "timeout"
    assert bad[("Raise", "tiny-007")].status == "error"
    assert "boom" in (bad[("Raise", "tiny-007")].error or "")
    assert sum(r.status == "ok" for r in rows) == 33
    # Failed tasks are results; --retry-failed runs exactly those again.
    retry = run_experiment(cfg, tmp_path / "res", workers=2, progress=False, task_fn=fake_task,
                           retry_failed=True)
    assert retry.ran == 3


def test_pool_replaces_a_crashed_worker(tiny_folder: Path, tmp_path: Path) -> None:
    cfg = fake_config(tiny_folder, planners=(
        PlannerSpec("fake", label="A", params={"abort_on": "tiny-000"}),))
    store = ResultsStore.create_or_open(tmp_path / "res", cfg)
    tasks = plan_tasks(cfg, store)
    rows = list(LocalPool(1, fake_task).run(tasks))
    assert [r.status for r in rows].count("crashed") == 1
    assert len(rows) == len(tasks) and {r.task_id for r in rows} == {t.task_id for t in tasks}


_DRIVER = """
import json, sys
from llm_assist.experiments.config import config_from_dict
from llm_assist.experiments.runner import run_experiment
from tests.experiments.fakes import fake_task
cfg = config_from_dict(json.load(open(sys.argv[1])))
run_experiment(cfg, sys.argv[2], workers=2, progress=False, task_fn=fake_task)
"""


@pytest.mark.slow
def test_resume_after_sigkill_runs_only_the_missing_tasks(tiny_folder: Path,
                                                          tmp_path: Path) -> None:
    cfg = fake_config(tiny_folder, name="resume", seeds=(0, 1, 2),
                      planners=(PlannerSpec("fake", label="Slow", params={"sleep_s": 0.15}),))
    cfg_file = tmp_path / "cfg.json"
    cfg_file.write_text(json.dumps(cfg.to_dict()))
    out = tmp_path / "res"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT / "src"), str(ROOT)])}
    proc = subprocess.Popen([sys.executable, "-c", _DRIVER, str(cfg_file), str(out)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        parts = list((out / "parts").glob("*.parquet")) if (out / "parts").is_dir() else []
        if len(parts) >= 8 or proc.poll() is not None:
            break
        time.sleep(0.05)
    assert proc.poll() is None, proc.communicate()[0].decode()[-2000:]
    proc.send_signal(signal.SIGKILL)  # no chance to clean up or compact
    proc.wait(timeout=30)

    store = ResultsStore.open_existing(out)
    before = store.done_ids()
    total = {t.task_id for t in plan_tasks(cfg, store)}
    assert 8 <= len(before) < len(total)
    time.sleep(1.0)  # the orphaned workers notice their parent is gone and exit

    summary = run_experiment(cfg, out, workers=2, progress=False, task_fn=fake_task)
    assert summary.skipped == len(before)
    assert summary.ran == len(total) - len(before)
    events = store.events()
    last_start = max(i for i, e in enumerate(events) if e["event"] == "run_start")
    rerun = [e["task_id"] for e in events[last_start:] if e["event"] == "task_done"]
    assert set(rerun) == total - before and len(rerun) == len(set(rerun))
    ids = store.read_table().column("task_id").to_pylist()
    assert sorted(ids) == sorted(total)  # no duplicates, no lost rows
    import pyarrow.parquet as pq

    compacted = pq.read_table(out / "results.parquet").column("task_id").to_pylist()
    assert sorted(compacted) == sorted(total)


@pytest.mark.slow
def test_ray_gives_the_same_rows_as_the_local_pool(tiny_folder: Path, tmp_path: Path) -> None:
    ray = pytest.importorskip("ray")
    cfg = fake_config(tiny_folder, seeds=(0, 1), planners=(
        PlannerSpec("fake", label="A", params={"quality": 0.7}),
        PlannerSpec("fake", label="B", params={"quality": 0.9, "hang_on": "tiny-004"}),
    ), timeout_s=6.0)
    local = run_experiment(cfg, tmp_path / "local", workers=2, progress=False,
                           task_fn=fake_task)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        remote = run_experiment(cfg, tmp_path / "ray", backend="ray", progress=False,
                                task_fn=fake_task)
    finally:
        ray.shutdown()
    assert (local.ok, local.timeouts) == (remote.ok, remote.timeouts) == (46, 2)
    a = _metrics(ResultsStore.open_existing(tmp_path / "local").read_table().to_pylist())
    b = _metrics(ResultsStore.open_existing(tmp_path / "ray").read_table().to_pylist())
    assert a == b
