"""The results store: atomic rows, compaction, de-duplication, locking, provenance."""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from llm_assist.experiments.execute import error_row
from llm_assist.experiments.rows import ScenarioRow
from llm_assist.experiments.runner import plan_tasks
from llm_assist.experiments.store import ResultsStore, StoreError
from tests.experiments.conftest import fake_config
from tests.experiments.fakes import fake_task


def _rows(folder: Path, out: Path, n: int) -> tuple[ResultsStore, list[ScenarioRow]]:
    cfg = fake_config(folder)
    store = ResultsStore.create_or_open(out, cfg)
    tasks = plan_tasks(cfg, store)[:n]
    return store, [fake_task(t) for t in tasks]


def test_rows_round_trip_through_parquet(tiny_folder: Path, tmp_path: Path) -> None:
    store, rows = _rows(tiny_folder, tmp_path / "res", 3)
    for r in rows:
        store.write_row(r)
    back = {r.task_id: r for r in store.rows()}
    for r in rows:
        b = back[r.task_id]
        assert b.score == r.score and b.metrics == r.metrics and b.runtime == r.runtime
        assert b.planner_params == r.planner_params and b.seed == r.seed
        assert b.predicted_scores == pytest.approx(r.predicted_scores, abs=1e-6)


def test_compaction_absorbs_parts_and_reads_never_duplicate(tiny_folder: Path,
                                                             tmp_path: Path) -> None:
    store, rows = _rows(tiny_folder, tmp_path / "res", 6)
    for r in rows[:4]:
        store.write_row(r)
    assert store.compact() == 4
    assert not list(store.parts_dir.glob("*.parquet"))
    # A kill after results.parquet was replaced but before the parts were deleted leaves rows
    # in both places; a re-written row (retry) must win over the compacted copy.
    for r in rows[2:6]:
        store.write_row(r)
    retried = dataclasses.replace(rows[2], status="error", error="retried", score=None)
    store.write_row(retried)
    table = store.read_table()
    ids = table.column("task_id").to_pylist()
    assert sorted(ids) == sorted(r.task_id for r in rows) and len(ids) == len(set(ids))
    assert {r.task_id: r for r in store.rows()}[rows[2].task_id].error == "retried"
    store.compact()
    compacted = pq.read_table(store.root / "results.parquet").column("task_id").to_pylist()
    assert sorted(compacted) == sorted(ids)


def test_temporary_files_of_a_killed_writer_are_ignored_and_cleaned(tiny_folder: Path,
                                                                    tmp_path: Path) -> None:
    store, rows = _rows(tiny_folder, tmp_path / "res", 2)
    store.write_row(rows[0])
    dead_pid = 2**22 + 12345  # no such process
    torn = store.parts_dir / f".{rows[1].task_id}.parquet.{dead_pid}.tmp"
    torn.write_bytes(b"PAR1 half a file")
    assert store.done_ids() == {rows[0].task_id}
    store.compact()
    assert not torn.exists()


def test_a_torn_event_line_is_skipped(tiny_folder: Path, tmp_path: Path) -> None:
    store, _ = _rows(tiny_folder, tmp_path / "res", 0)
    store.log_event("run_start", total=3)
    with open(store.root / "events.jsonl", "a") as f:
        f.write('{"t": 1, "event": "task_do')
    assert [e["event"] for e in store.events()] == ["run_start"]


def test_folder_of_another_experiment_is_refused(tiny_folder: Path, tmp_path: Path) -> None:
    out = tmp_path / "res"
    ResultsStore.create_or_open(out, fake_config(tiny_folder))
    with pytest.raises(StoreError, match="different configuration"):
        ResultsStore.create_or_open(out, fake_config(tiny_folder, seeds=(0, 1)))
    # Execution settings are not part of the identity.
    ResultsStore.create_or_open(out, fake_config(tiny_folder).replace(workers=3))
    other = tmp_path / "other"
    other.mkdir()
    (other / "mine.txt").write_text("x")
    with pytest.raises(StoreError, match="not empty"):
        ResultsStore.create_or_open(other, fake_config(tiny_folder))
    with pytest.raises(StoreError, match="not a results folder"):
        ResultsStore.open_existing(other)


def test_one_writer_at_a_time(tiny_folder: Path, tmp_path: Path) -> None:
    store = ResultsStore.create_or_open(tmp_path / "res", fake_config(tiny_folder))
    with store.locked(), pytest.raises(StoreError, match="another run"), \
            ResultsStore(store.root).locked():
        pass
    with store.locked():
        pass  # released


def test_metadata_records_config_and_versions(tiny_folder: Path, tmp_path: Path) -> None:
    cfg = fake_config(tiny_folder)
    store = ResultsStore.create_or_open(tmp_path / "res", cfg)
    meta = json.loads((store.root / "experiment.json").read_text())
    assert meta["fingerprint"] == cfg.fingerprint()
    assert {"python", "numpy", "pyarrow", "llm_assist"} <= set(meta["versions"])
    assert store.config() == cfg


def test_error_rows_keep_the_task_identity(tiny_folder: Path, tmp_path: Path) -> None:
    cfg = fake_config(tiny_folder)
    store = ResultsStore.create_or_open(tmp_path / "res", cfg)
    task = plan_tasks(cfg, store)[0]
    row = error_row(task, "timeout", "timed out after 1 s")
    store.write_row(row)
    back = store.rows()[0]
    assert back.status == "timeout" and back.score is None and back.task_id == task.task_id
    assert back.pid == os.getpid()
    assert store.done_ids(include_errors=False) == set()
