"""CommonRoad importer on the ten sample scenarios."""

from __future__ import annotations

import builtins
from pathlib import Path

import numpy as np
import pytest

from llm_assist.core.indices import TrafficLightStatus
from llm_assist.scenarios.importers import commonroad as cr
from llm_assist.scenarios.importers.errors import ScenarioImportError
from llm_assist.world.map import Layer
from llm_assist.world.scenario import Scenario
from tests.importers.replay import imported, log_replay_history
from tests.support.paths import shared_data_dir

pytest.importorskip("commonroad", reason="commonroad-io (the 'commonroad' extra) not installed")

NAMES = ["ARG_Carcarana-4_5_T-1", "DEU_A9-3_1_T-1", "DEU_Starnberg-1_1_T-1",
         "FRA_Anglet-1_1_T-1", "USA_Lanker-1_1_T-1", "USA_Peach-4_8_T-1", "USA_US101-3_3_T-1",
         "ZAM_Loading_Bay-1_1_T", "ZAM_Tutorial-1_1_T-1", "ZAM_Tutorial-1_2_T-1"]


def _load(name: str) -> list[Scenario]:
    return imported(shared_data_dir("commonroad") / f"{name}.xml.gz")[0]


@pytest.mark.parametrize("name", NAMES)
def test_every_sample_imports_and_replays_cleanly(name: str) -> None:
    from llm_assist.metrics.evaluate import evaluate_history

    scenarios = _load(name)
    assert len(scenarios) == (12 if name == "ZAM_Loading_Bay-1_1_T" else 1)
    for s in scenarios[:2]:
        assert s.metadata["source"] == "commonroad" and s.num_history == 20
        assert np.all(np.diff(s.time_us) == 100_000)
        assert s.route_roadblock_ids
        x, y = s.initial_ego_state[:2]
        here = (s.map.objects_at_point(Layer.ROADBLOCK, x, y)
                + s.map.objects_at_point(Layer.ROADBLOCK_CONNECTOR, x, y))
        assert set(here) & set(s.route_roadblock_ids), "route starts where the ego is"
        ev = evaluate_history(log_replay_history(s), s)
        assert ev.metric_score("drivable_area_compliance") == 1.0
        assert ev.metric_score("driving_direction_compliance") == 1.0
        assert all(lane.speed_limit_mps for lane in s.map.lanes.values())


def test_signs_lights_obstacles_and_problem() -> None:
    (a9,) = _load("DEU_A9-3_1_T-1")  # MAX_SPEED 27.78 m/s signs, dt 0.2 s resampled
    assert {round(lane.speed_limit_mps, 2) for lane in a9.map.lanes.values()} == {27.78}
    assert a9.tracks.num_tracks == 9 and a9.metadata["source_dt_s"] == pytest.approx(0.2)
    assert a9.num_iterations == 60  # 30 steps of 0.2 s
    (peach,) = _load("USA_Peach-4_8_T-1")
    tl = peach.traffic_lights
    assert tl.connector_ids and all(peach.map.lanes[c].has_traffic_light for c in tl.connector_ids)
    assert set(np.unique(tl.status).tolist()) & {TrafficLightStatus.RED, TrafficLightStatus.GREEN}
    (tut,) = _load("ZAM_Tutorial-1_2_T-1")  # 2 dynamic + 1 static obstacle
    assert tut.tracks.num_tracks == 3
    assert tut.tracks.valid.all(axis=0).sum() == 1  # the static one is there at every step
    assert tut.metadata["planning_problem"] is True
    np.testing.assert_allclose(tut.vehicle.rear_axle_to_center(tut.initial_ego_state[:3])[:2],
                               [15.0, 0.0], atol=1e-6)
    (auto,) = _load("DEU_Starnberg-1_1_T-1")  # no planning problem: an ego is placed
    assert auto.metadata["planning_problem"] is False


def test_expert_slows_behind_traffic() -> None:
    (s,) = _load("USA_US101-3_3_T-1")
    from llm_assist.metrics.evaluate import evaluate_history

    ev = evaluate_history(log_replay_history(s), s)
    assert ev.metric_score("no_ego_at_fault_collisions") == 1.0


def test_bad_files_and_missing_extra(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    bad = tmp_path / "bad.xml"
    bad.write_text("<commonRoad><lanelet id='x'>")
    with pytest.raises(ScenarioImportError, match=r"bad\.xml"):
        cr.import_commonroad_file(bad)
    with pytest.raises(ScenarioImportError, match="cannot read"):
        cr.import_commonroad_file(tmp_path / "missing.xml")
    real_import = builtins.__import__

    def no_commonroad(name: str, *args: object, **kwargs: object) -> object:
        if name.startswith("commonroad"):
            raise ImportError(name)
        return real_import(name, *args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(builtins, "__import__", no_commonroad)
    with pytest.raises(ScenarioImportError, match=r"llm-assist\[commonroad\]"):
        cr.import_commonroad_file(shared_data_dir("commonroad") / "ZAM_Tutorial-1_1_T-1.xml.gz")
