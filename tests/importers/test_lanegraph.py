"""The lane-graph builder, the windowing and the ego kinematics on synthetic input."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import shapely

from llm_assist.core.indices import EgoIndex
from llm_assist.core.vehicle import PACIFICA
from llm_assist.scenarios.importers.kinematics import ego_states_from_poses
from llm_assist.scenarios.importers.lanegraph import build_lane_graph, infer_connectivity
from llm_assist.scenarios.importers.lanesource import LaneGraphConfig, SourceLane
from llm_assist.scenarios.importers.route import route_from_trajectory
from llm_assist.scenarios.importers.windows import WindowConfig, plan_windows
from llm_assist.world.map import Layer


def _line(x0: float, y0: float, x1: float, y1: float, n: int = 41) -> np.ndarray:
    return np.column_stack([np.linspace(x0, x1, n), np.linspace(y0, y1, n)])


def test_crossing_lanes_become_lanes_connectors_and_an_intersection() -> None:
    g = build_lane_graph("x", [SourceLane("A", _line(-50, 0, 50, 0)),
                               SourceLane("B", _line(0, -50, 0, 50))])
    m = g.map
    lanes = sorted(k for k, v in m.lanes.items() if not v.is_connector)
    conns = sorted(k for k, v in m.lanes.items() if v.is_connector)
    assert lanes == ["A#0", "A#2", "B#0", "B#2"] and conns == ["A#1", "B#1"]
    assert m.lanes["A#0"].outgoing == ("A#1",) and m.lanes["A#1"].outgoing == ("A#2",)
    # The connector spans the crossing core plus the margins (core 1 m, margin 1 m).
    a1 = m.lanes["A#1"].baseline
    assert a1.xy[0, 0] == pytest.approx(-2.0, abs=0.05) and a1.xy[-1, 0] == pytest.approx(2.0,
                                                                                       abs=0.05)
    assert len(m.areas[Layer.INTERSECTION]) == 1
    rbc = m.roadblocks[m.lanes["A#1"].roadblock_id]
    assert rbc.is_connector and rbc.intersection_id == "ix-0"
    assert rbc.incoming == ("rb-A#0",) and rbc.outgoing == ("rb-A#2",)
    assert set(g.pieces_of_source["A"]) == {"A#0", "A#1", "A#2"}


def test_parallel_lanes_group_into_one_roadblock_left_first() -> None:
    half = np.full((41, 2), 2.0)  # too wide for 3 m spacing: capped at 1.5 m
    g = build_lane_graph("p", [SourceLane("R", _line(0, 0, 80, 0), half_width_m=half),
                               SourceLane("L", _line(0, 3.0, 80, 3.0), half_width_m=half)])
    m = g.map
    (rb,) = m.roadblocks.values()
    assert rb.lane_ids == ("L", "R") and m.lanes["L"].index == 0 and m.lanes["R"].index == 1
    overlap = m.lanes["L"].polygon.intersection(m.lanes["R"].polygon).area
    assert overlap < 1e-6
    assert m.lanes["R"].polygon.area == pytest.approx(80 * 3.5, rel=0.02)  # 2.0 out + 1.5 in


def test_lane_into_lane_gets_a_joint_connector_and_route_follows() -> None:
    lanes = infer_connectivity([SourceLane("a", _line(0, 0, 40, 0)),
                                SourceLane("b", _line(40, 0, 80, 0)),
                                SourceLane("c", _line(80, 5, 40, 5))])  # opposite, not joined
    assert lanes[0].successors == ("b",) and lanes[2].successors == ()
    m = build_lane_graph("j", lanes).map
    joint = m.lanes["a"].outgoing
    assert len(joint) == 1 and m.lanes[joint[0]].is_connector
    assert m.lanes[joint[0]].baseline.length == pytest.approx(1.0)
    assert m.lanes[joint[0]].outgoing == ("b",)
    assert not any(a.is_connector == b.is_connector for a in m.lanes.values()
                   for b in (m.lanes[o] for o in a.outgoing))
    route = route_from_trajectory(m, _line(5, 0, 75, 0, n=50))
    assert route == ("rb-a", f"rbc-{joint[0]}", "rb-b")
    assert all(b in m.roadblocks[a].outgoing for a, b in itertools.pairwise(route))


def test_connector_chains_merge_into_paths() -> None:
    # a splits into two connector sources that cross another lane before reaching lanes.
    lanes = [SourceLane("a", _line(0, 0, 30, 0)),
             SourceLane("s1", _line(30, 0, 40, 0), is_connector=True),
             SourceLane("s2", _line(40, 0, 50, 0), is_connector=True),
             SourceLane("b", _line(50, 0, 90, 0))]
    m = build_lane_graph("c", infer_connectivity(lanes)).map
    conns = [k for k, v in m.lanes.items() if v.is_connector]
    assert conns == ["s1+s2"]
    c = m.lanes["s1+s2"]
    assert c.incoming == ("a",) and c.outgoing == ("b",)
    assert c.baseline.length == pytest.approx(20.0)
    assert isinstance(c.polygon, shapely.Polygon)


def test_traffic_light_lane_becomes_a_signalised_connector() -> None:
    g = build_lane_graph("t", [SourceLane("a", _line(0, 0, 60, 0), traffic_light_s_m=30.0)])
    (cid,) = g.traffic_light_sources
    assert g.traffic_light_sources[cid] == "a"
    conn = g.map.lanes[cid]
    assert conn.is_connector and conn.stop_line_ids == ("tl-stop-a",)
    assert conn.baseline.xy[0, 0] == pytest.approx(29.0, abs=0.05)


def test_no_usable_lane_is_an_error() -> None:
    with pytest.raises(ValueError, match="no usable lane"):
        build_lane_graph("e", [SourceLane("a", np.zeros((3, 2)))])
    with pytest.raises(ValueError):
        LaneGraphConfig(default_lane_width_m=-1.0)


@pytest.mark.parametrize("n,cfg,expected", [
    (191, WindowConfig(), [(0, 20, 150)]),
    (91, WindowConfig(), [(0, 20, 71)]),
    (30, WindowConfig(), [(0, 10, 20)]),
    (15, WindowConfig(), []),
    (200, WindowConfig(duration_s=5.0, stride_s=5.0), [(0, 20, 50), (50, 20, 50), (100, 20, 50)]),
    (200, WindowConfig(duration_s=5.0, start_s=4.0), [(20, 20, 50)]),
])
def test_windows(n: int, cfg: WindowConfig, expected: list[tuple[int, int, int]]) -> None:
    got = [(w.start, w.num_history, w.num_iterations) for w in plan_windows(n, cfg)]
    assert got == expected[:len(got)] and len(got) == len(expected)


def test_ego_kinematics_on_a_circle() -> None:
    t = np.arange(60) * 0.1
    r, v = 20.0, 8.0
    yaw_rate = v / r
    heading = yaw_rate * t
    rear = np.column_stack([r * np.sin(heading), r * (1 - np.cos(heading))])
    centre = rear + PACIFICA.rear_axle_to_center_m * np.column_stack([np.cos(heading),
                                                                      np.sin(heading)])
    e = ego_states_from_poses(t, centre, heading, PACIFICA)
    np.testing.assert_allclose(e[:, :2], rear, atol=1e-9)
    inner = slice(5, -5)
    np.testing.assert_allclose(e[inner, EgoIndex.VELOCITY_X], v, rtol=1e-3)
    np.testing.assert_allclose(e[inner, EgoIndex.VELOCITY_Y], 0.0, atol=1e-2)
    np.testing.assert_allclose(e[inner, EgoIndex.ANGULAR_VELOCITY], yaw_rate, rtol=1e-6)
    np.testing.assert_allclose(e[inner, EgoIndex.ACCELERATION_Y], v * yaw_rate, rtol=1e-2)
    np.testing.assert_allclose(e[inner, EgoIndex.STEERING_ANGLE],
                               np.arctan(PACIFICA.wheel_base_m / r), rtol=1e-3)
    still = ego_states_from_poses(t, np.zeros((60, 2)), np.zeros(60), PACIFICA)
    assert not still[:, EgoIndex.STEERING_ANGLE].any()
