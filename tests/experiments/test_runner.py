"""The runners: crash isolation, timeouts, resuming after SIGKILL, local pool vs Ray."""

from __future__ import annotations

from pathlib import Path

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
        PlannerSpec("fake", label="Raise", params={"raise_on": "tiny-008"}),
    )
    cfg = fake_config(tiny_folder, planners=planners, timeout_s=3.0, limit=8)
    summary = run_experiment(cfg, tmp_path / "res", workers=2, progress=False, task_fn=fake_task)
    assert (summary.total, summary.crashed, summary.timeouts, summary.errors) == (24, 1, 1, 1)
    rows = ResultsStore.open_existing(tmp_path / "res").rows()
    bad = {(r.planner, r.scenario_token): r for r in rows if r.status != "ok"}
    assert set(bad) == {("Abort", "tiny-002"), ("Hang", "tiny-005"), ("Raise", "tiny-008")}
    assert bad[("Abort", "tiny-002")].status == "crashed"
    assert "SIGABRT" in (bad[("Abort", "tiny-002")].error or "")
    assert bad[("Hang", "tiny-005")].status == "timeout"
    assert bad[("Raise", "tiny-008")].status == "error"
    assert "boom" in (bad[("Raise", "tiny-008")].error or "")
    assert sum(r.status == "ok" for r in rows) == 21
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
