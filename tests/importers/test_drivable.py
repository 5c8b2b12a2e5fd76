"""The drivable area as the source defines it, checked against every logged expert."""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from llm_assist.metrics.evaluate import evaluate_history
from llm_assist.scenarios.importers.drivable import boundary_area, closing_gaps
from llm_assist.scenarios.importers.scenarionet import ScenarioNetConfig, import_scenarionet_file
from llm_assist.scenarios.importers.windows import WindowConfig
from tests.importers.replay import imported, log_replay_history
from tests.support.paths import shared_data_dir


def _ring(x0: float, y0: float, x1: float, y1: float) -> np.ndarray:
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]], dtype=np.float64)


def test_boundary_rings_are_even_odd_and_must_overlap_lanes() -> None:
    lanes = [shapely.box(0, 0, 100, 4)]
    outer, island, far = _ring(-5, -5, 105, 10), _ring(40, 5, 60, 8), _ring(300, 300, 310, 310)
    open_line = np.array([[0.0, -3.0], [50.0, -3.0], [100.0, -2.0]])
    (area,) = boundary_area([outer, island, far, open_line], lanes)
    assert area.area == pytest.approx(110 * 15 - 20 * 3)
    assert not area.contains(shapely.Point(50, 6.5))  # the island is a hole
    assert area.contains(shapely.Point(50, -4))  # the shoulder outside the lane is drivable


def test_closing_fills_joints_and_inner_corners_only() -> None:
    # Two lanes end to end with a 0.4 m joint gap, and a lane turning off at a right angle.
    a, b = shapely.box(0, 0, 50, 4), shapely.box(50.4, 0, 100, 4)
    c = shapely.box(100, -50, 104, 4.2)
    road = shapely.union_all([a, b, c])
    gaps = closing_gaps(road, 0.75)
    added = shapely.union_all(gaps)
    assert added.contains(shapely.Point(50.2, 2.0))  # the joint
    assert 1.5 < added.area < 3.0  # the 0.4 x 4 m joint plus slivers, nothing else
    assert added.distance(shapely.Point(50.2, 2.0)) == 0
    assert not added.intersects(shapely.box(0, 5, 100, 50))  # no new road off the lanes
    assert closing_gaps(road, 0.0) == []


@pytest.mark.parametrize("name", [
    "waymo_2a1e44d405a6833f", "waymo_c403d5992cab9e0", "nuscenes_scene-0061",
    "nuscenes_scene-0103", "nuscenes_scene-0553", "nuscenes_scene-0655"])
def test_log_replay_scores_as_in_nuplan_on_every_real_log(name: str) -> None:
    """Log replay non-reactive >= 95 with drivable_area_compliance = 1, and every expert corner
    inside the drivable area (the fraction the importer records), in the default window and in
    the further ``split`` windows of the 20 s logs."""
    path = shared_data_dir("scenarionet") / f"{name}.pkl.gz"
    split = import_scenarionet_file(path, ScenarioNetConfig(window=WindowConfig(split=True)))
    for s in [*imported(path)[0], *split[1:]]:
        fraction = s.metadata["expert_corners_in_drivable_area"]
        print(f"{name} {s.token}: expert corners on the drivable area {fraction:.4f}")
        assert fraction == 1.0
        ev = evaluate_history(log_replay_history(s), s)
        assert ev.metric_score("drivable_area_compliance") == 1.0
        assert ev.score * 100 >= 95, {k: v.score for k, v in ev.metrics.items()}


@pytest.mark.parametrize("name,size", [("nuscenes_scene-0061", (4.08, 1.73)),
                                       ("waymo_c403d5992cab9e0", (5.29, 2.33))])
def test_ego_is_the_logged_vehicle(name: str, size: tuple[float, float]) -> None:
    """The logged box (nuScenes' Renault Zoe, not the Pacifica), length and width the right
    way round although ScenarioNet's nuScenes export swaps them."""
    s = imported(shared_data_dir("scenarionet") / f"{name}.pkl.gz")[0][0]
    assert (round(s.vehicle.length_m, 2), round(s.vehicle.width_m, 2)) == size


def test_kerb_fill_reaches_the_kerb_where_there_is_one() -> None:
    from llm_assist.scenarios.importers.drivable import kerb_fill

    lane = shapely.box(0, 0, 100, 4)
    kerb = np.array([[20.0, -1.5], [60.0, -1.5]])  # 1.5 m below the lane, x in [20, 60]
    far_kerb = np.array([[0.0, 8.0], [100.0, 8.0]])  # 4 m above: beyond max_edge_gap_m
    added = shapely.union_all(kerb_fill(lane, [kerb, far_kerb]))
    assert added.contains(shapely.Point(40, -0.75))  # between the lane and the kerb
    assert not added.intersects(shapely.box(0, 4.1, 100, 10))  # nothing towards the far kerb
    assert not added.intersects(shapely.box(0, -3, 18, 0))  # nor where no kerb is
    assert added.area == pytest.approx(40 * 1.5, rel=0.1)
    assert added.bounds[1] >= -1.5 - 1e-6  # it stops at the kerb
