"""History files (``*.hist.npz``): round trip, determinism, embedded scenario, bad files."""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np
import pytest

from llm_assist.planners.baselines import ConstantVelocityPlanner, LogReplayPlanner
from llm_assist.sim.history import (
    HistoryFileError,
    SimulationHistory,
    history_to_bytes,
    load_history,
    load_history_scenario,
    save_history,
)
from llm_assist.sim.observers import HistoryWriter
from llm_assist.sim.simulator import Simulator, run_simulation
from llm_assist.world.files import scenario_equal
from tests.sim.scenes import road_scenario


def assert_same(a: SimulationHistory, b: SimulationHistory) -> None:
    for name in ("scenario_token", "scenario_type", "planner_name", "mode", "error"):
        assert getattr(a, name) == getattr(b, name)
    np.testing.assert_array_equal(a.time_us, b.time_us)
    np.testing.assert_array_equal(a.ego_states, b.ego_states)
    assert a.tracks.tokens == b.tracks.tokens
    np.testing.assert_array_equal(a.tracks.types, b.tracks.types)
    np.testing.assert_array_equal(a.tracks.valid, b.tracks.valid)
    np.testing.assert_array_equal(np.where(a.tracks.valid[..., None], a.tracks.states, 0),
                                  b.tracks.states)
    assert a.traffic_lights.connector_ids == b.traffic_lights.connector_ids
    np.testing.assert_array_equal(a.traffic_lights.status, b.traffic_lights.status)
    assert len(a.trajectories) == len(b.trajectories)
    for x, y in zip(a.trajectories, b.trajectories, strict=True):
        np.testing.assert_array_equal(x, y)
    for x, y in zip(a.trajectory_time_us, b.trajectory_time_us, strict=True):
        np.testing.assert_array_equal(x, y)
    np.testing.assert_array_equal(a.planner_runtime_s, b.planner_runtime_s)
    assert [dict(r) for r in a.planner_reports] == [dict(r) for r in b.planner_reports]


def test_round_trip_and_embedded_scenario(tmp_path: Path) -> None:
    scenario = road_scenario(ego_speed=5.0, vehicles=[("car", 20.0, 0.0, 10.0)], num_iterations=30)
    history = run_simulation(scenario, LogReplayPlanner(), mode="reactive").history
    path = save_history(history, tmp_path / "run.hist.npz", scenario=scenario)
    assert_same(history, load_history(path))
    embedded = load_history_scenario(path)
    assert embedded is not None and scenario_equal(embedded, scenario)
    plain = save_history(history, tmp_path / "plain.hist.npz")
    assert load_history_scenario(plain) is None
    # numpy can open it directly.
    with np.load(path) as z:
        assert z["ego_states"].shape == (29, 11)


def test_files_are_deterministic() -> None:
    scenario = road_scenario(ego_speed=5.0, num_iterations=20)
    history = run_simulation(scenario, ConstantVelocityPlanner()).history
    assert history_to_bytes(history) == history_to_bytes(history)


def test_failed_run_and_reports_survive(tmp_path: Path) -> None:
    scenario = road_scenario(num_iterations=10)
    history = run_simulation(scenario, ConstantVelocityPlanner()).history
    from dataclasses import replace

    odd = replace(history, error="iteration 3: boom",
                  planner_reports=tuple({"x": float("nan"), "k": i} for i in range(9)))
    loaded = load_history(save_history(odd, tmp_path))
    assert loaded.error == "iteration 3: boom"
    assert loaded.planner_reports[0] == {"x": "nan", "k": 0}


def test_history_writer_observer(tmp_path: Path) -> None:
    scenario = road_scenario(num_iterations=10, token="a/b c")
    writer = HistoryWriter(tmp_path)
    Simulator(scenario, ConstantVelocityPlanner(), observers=[writer]).run()
    assert [p.name for p in writer.written] == ["a_b_c.hist.npz"]
    assert load_history(writer.written[0]).scenario_token == "a/b c"


def test_bad_files_raise_clear_errors(tmp_path: Path) -> None:
    missing = tmp_path / "missing.hist.npz"
    with pytest.raises(HistoryFileError, match=r"missing\.hist\.npz"):
        load_history(missing)
    junk = tmp_path / "junk.hist.npz"
    junk.write_bytes(b"not a zip")
    with pytest.raises(HistoryFileError, match="not a readable history archive"):
        load_history(junk)
    scenario = road_scenario(num_iterations=10)
    good = save_history(run_simulation(scenario, ConstantVelocityPlanner()).history,
                        tmp_path / "good.hist.npz")
    # Drop one member: the error names it.
    broken = tmp_path / "broken.hist.npz"
    with zipfile.ZipFile(good) as zin, zipfile.ZipFile(broken, "w") as zout:
        for item in zin.infolist():
            if item.filename != "ego_states.npy":
                zout.writestr(item, zin.read(item.filename))
    with pytest.raises(HistoryFileError, match="ego_states: missing array"):
        load_history(broken)
    # Truncated archive.
    truncated = tmp_path / "truncated.hist.npz"
    truncated.write_bytes(good.read_bytes()[:200])
    with pytest.raises(HistoryFileError):
        load_history(truncated)
