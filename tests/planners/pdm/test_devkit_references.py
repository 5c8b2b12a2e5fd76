"""Faithful mode against the reference PDM-Closed outputs (devkit references, 8 scenes x 4 steps).

The references were computed with a fresh planner per step (README §2), so every step is the
planner's first iteration: route correction, centerline and paths are built from that step.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from llm_assist.planners.pdm import FAITHFUL, PDMClosedPlanner
from llm_assist.sim.planner import PlannerInitialization, PlannerInput
from tests.support.devkit_scenes import DevkitScene, load_expected, load_scene
from tests.support.paths import shared_data_dir

SCENES = ("pdm_cone_partial", "pdm_emergency_brake", "pdm_pedestrian_crossing", "pdm_red_light",
          "pdm_right_turn", "pdm_speed_limit", "pdm_stopped_car", "pdm_straight_multilane")

_cache: dict[str, tuple[DevkitScene, dict[str, Any]]] = {}


def _scene(name: str) -> tuple[DevkitScene, dict[str, Any]]:
    if name not in _cache:
        root = shared_data_dir("devkit_references")
        _cache[name] = (load_scene(root / "scenes" / f"{name}.json.gz"),
                        load_expected(root / "expected" / f"{name}.json"))
    return _cache[name]


def _input(scene: DevkitScene, k: int) -> PlannerInput:
    h = scene.history
    lo = max(0, k - 21)
    return PlannerInput(k, h.time_us[lo:k + 1], h.ego_states[lo:k + 1],
                        tuple(h.observation(i) for i in range(lo, k + 1)),
                        h.traffic_lights.at(k))


def _same_time(a: float, b: float) -> bool:
    return (math.isinf(a) and math.isinf(b)) or abs(a - b) < 1e-9


@pytest.mark.parametrize("name", SCENES)
def test_faithful_mode_reproduces_reference_steps(name: str) -> None:
    scene, expected = _scene(name)
    for step in expected["pdm_closed"]["steps"]:
        k = step["step"]
        planner = PDMClosedPlanner(FAITHFUL)
        sc = scene.scenario
        planner.initialize(PlannerInitialization(sc.map, sc.route_roadblock_ids, sc.mission_goal))
        traj = planner.compute_trajectory(_input(scene, k))
        result = planner.last_result
        assert result is not None
        where = f"{name} step {k}"
        assert result.best_index == step["best_proposal"], where
        assert result.emergency_brake == step["emergency_brake"], where
        assert list(result.route_roadblock_ids) == step["route_roadblock_ids_corrected"], where
        ref = np.array(step["trajectory"], np.float64)
        np.testing.assert_array_equal(traj.time_us, ref[:, 0].astype(np.int64), err_msg=where)
        np.testing.assert_allclose(traj.states[:, :2], ref[:, 1:3], atol=1e-3, rtol=0, err_msg=where)
        dh = np.angle(np.exp(1j * (traj.states[:, 2] - ref[:, 3])))
        assert np.abs(dh).max() <= 1e-4, where
        centerline = np.array(step["centerline_xyh"])
        assert centerline.shape == result.centerline.shape, where
        np.testing.assert_allclose(result.centerline, centerline, atol=1e-6, rtol=0, err_msg=where)
        records = result.proposal_records()
        assert len(records) == len(step["proposals"]) == 15
        for got, exp in zip(records, step["proposals"], strict=True):
            w = f"{where} proposal {exp['index']}"
            assert (got["lateral_idx"], got["longitudinal_idx"]) == (exp["lateral_idx"],
                                                                      exp["longitudinal_idx"]), w
            assert got["target_velocity"] == pytest.approx(exp["target_velocity"], abs=1e-9), w
            assert got["score"] == pytest.approx(exp["score"], abs=1e-6), w
            for key in ("no_collision", "drivable_area", "driving_direction"):
                assert got[key] == exp["multiplicative"][key], f"{w} {key}"
            assert got["ttc"] == exp["weighted"]["ttc"], w
            assert got["comfortable"] == exp["weighted"]["comfortable"], w
            assert got["progress"] == pytest.approx(exp["weighted"]["progress"], abs=1e-6), w
            assert got["progress_raw_m"] == pytest.approx(exp["progress_raw_m"], abs=1e-3), w
            assert _same_time(float(got["time_to_at_fault_collision_s"]),
                              float(exp["time_to_at_fault_collision_s"])), w
            assert _same_time(float(got["time_to_ttc_infraction_s"]),
                              float(exp["time_to_ttc_infraction_s"])), w


def test_fixed_preset_runs_on_reference_scenes() -> None:
    """The fixed preset plans every reference step (no crash, a valid 8 s trajectory)."""
    from llm_assist.planners.pdm import FIXED

    for name in SCENES:
        scene, expected = _scene(name)
        sc = scene.scenario
        planner = PDMClosedPlanner(FIXED)
        planner.initialize(PlannerInitialization(sc.map, sc.route_roadblock_ids, sc.mission_goal))
        for step in expected["pdm_closed"]["steps"]:
            traj = planner.compute_trajectory(_input(scene, step["step"]))
            assert len(traj.time_us) == 81 and np.all(np.isfinite(traj.states))
