"""The Ray backend on a local cluster started by the test: same rows as the local pool."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from llm_assist.experiments.config import PlannerSpec
from llm_assist.experiments.runner import run_experiment
from llm_assist.experiments.store import ResultsStore
from tests.experiments.conftest import fake_config
from tests.experiments.fakes import fake_task
from tests.experiments.test_end_to_end import IDM, REPLAY, _config, _metric_view

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def ray_cluster() -> Iterator[Any]:
    """One local Ray cluster (2 CPUs) for the module: starting one takes seconds."""
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


def _view(results: Path) -> dict[str, tuple]:
    rows = ResultsStore.open_existing(results).read_table().to_pylist()
    return {r["task_id"]: (r["status"], r["score"], r["no_ego_at_fault_collisions"],
                           r["min_predicted_score"]) for r in rows}


def test_timeouts_and_crashes_on_ray_match_the_local_pool(ray_cluster: Any, tiny_folder: Path,
                                                          tmp_path: Path) -> None:
    cfg = fake_config(tiny_folder, seeds=(0, 1), planners=(
        PlannerSpec("fake", label="A", params={"quality": 0.7, "abort_on": "tiny-001"}),
        PlannerSpec("fake", label="B", params={"quality": 0.9, "hang_on": "tiny-004"}),
    ), timeout_s=6.0)
    local = run_experiment(cfg, tmp_path / "local", workers=2, progress=False, task_fn=fake_task)
    remote = run_experiment(cfg, tmp_path / "ray", backend="ray", progress=False,
                            task_fn=fake_task)
    assert (local.ok, local.timeouts, local.crashed) == (44, 2, 2)
    assert (remote.ok, remote.timeouts, remote.crashed) == (44, 2, 2)
    assert _view(tmp_path / "local") == _view(tmp_path / "ray")


def test_real_planners_give_identical_metrics_on_ray(ray_cluster: Any, tmp_path: Path) -> None:
    from tests.experiments.conftest import write_tiny_suite

    folder = write_tiny_suite(tmp_path / "suite", 4, num_iterations=30)
    cfg = _config(folder, (PlannerSpec(IDM, label="IDM", seeded=False),
                           PlannerSpec(REPLAY, label="Replay", seeded=False)))
    run_experiment(cfg, tmp_path / "local", workers=2, progress=False)
    run_experiment(cfg, tmp_path / "ray", backend="ray", progress=False)
    a, b = _metric_view(tmp_path / "local"), _metric_view(tmp_path / "ray")
    assert len(a) == 2 * 2 * 4 and a == b  # planners x modes x scenarios
    assert all(v[0] == "ok" for v in a.values())
