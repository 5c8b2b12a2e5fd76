"""Maps made in code follow nuPlan's lane-graph semantics."""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from llm_assist.scenarios.builtin import map_builder, maps, shapes
from llm_assist.world.map import Layer, Map
from llm_assist.world.serialize import map_from_dict, map_to_dict


def _road_map() -> tuple[Map, maps.RoadInfo]:
    b = map_builder.MapBuilder("t-road")
    road = maps.add_road(b, "r", maps.straight_ref(300.0), fwd_lanes=[2, 2, 1], bwd_lanes=1,
                         lane_width_m=3.5, speed_limit_mps=13.4, cuts_m=[100.0, 200.0],
                         drop_shoulder_m=0.0)
    maps.add_crosswalk(b, "cw", road, 60.0)
    return b.build(), road


def _ix_map(lanes: int = 2, signalised: bool = True) -> tuple[Map, maps.IntersectionInfo]:
    b = map_builder.MapBuilder("t-ix")
    ix = maps.add_intersection(b, "x", lanes_in=lanes, lanes_out=lanes, lane_width_m=3.5,
                               arm_length_m={a: 80.0 for a in maps.ARMS}, speed_limit_mps=11.0,
                               signalised=signalised)
    return b.build(), ix


def _check_graph(m: Map) -> None:
    for lane in m.lanes.values():
        if lane.is_connector:
            # A connector joins exactly one lane to one lane, end to start.
            assert len(lane.incoming) == 1 and len(lane.outgoing) == 1
            a, b = m.lanes[lane.incoming[0]], m.lanes[lane.outgoing[0]]
            assert not a.is_connector and not b.is_connector
            np.testing.assert_allclose(lane.baseline.xy[0], a.baseline.xy[-1], atol=1e-3)
            np.testing.assert_allclose(lane.baseline.xy[-1], b.baseline.xy[0], atol=1e-3)
            assert m.roadblocks[lane.roadblock_id].is_connector
            # Its polygon is the baseline widened by +-1.75 m.
            width = lane.polygon.area / lane.baseline.length
            assert width == pytest.approx(2 * map_builder.CONNECTOR_HALF_WIDTH_M, rel=0.08)
        else:
            # Lanes meet other lanes only through connectors.
            assert all(m.lanes[o].is_connector for o in (*lane.incoming, *lane.outgoing))
            assert not m.roadblocks[lane.roadblock_id].is_connector
        assert lane.polygon.is_valid and lane.baseline.length > 0
        assert lane.polygon.buffer(0.01).contains(shapely.Point(*lane.baseline.interpolate(
            0.5 * lane.baseline.length)[:2]))
    # Roadblock edges mirror the lane edges.
    for rb in m.roadblocks.values():
        lane_targets = {m.lanes[o].roadblock_id for i in rb.lane_ids for o in m.lanes[i].outgoing}
        assert set(rb.outgoing) == lane_targets, rb.id
        for o in rb.outgoing:
            assert rb.id in m.roadblocks[o].incoming


def test_road_graph_segments_and_lane_drop() -> None:
    m, road = _road_map()
    _check_graph(m)
    assert [len(seg) for seg in road.fwd] == [2, 2, 1]
    # The dropped lane narrows and merges into the continuing lane.
    dropped = m.lanes[road.fwd[1][1]]
    w_start = np.hypot(*(dropped.left_boundary.xy[0] - dropped.right_boundary.xy[0]))
    w_end = np.hypot(*(dropped.left_boundary.xy[-1] - dropped.right_boundary.xy[-1]))
    assert w_start == pytest.approx(3.5, abs=1e-3) and w_end == pytest.approx(1.2, abs=1e-3)
    assert m.lanes[m.lanes[dropped.outgoing[0]].outgoing[0]].id == road.fwd[2][0]
    # Lanes are indexed left to right.
    assert [m.lanes[i].index for i in road.fwd[0]] == [0, 1]
    assert m.lanes[road.fwd[0][0]].speed_limit_mps == pytest.approx(13.4)


def test_drivable_area_covers_every_lane() -> None:
    for m in (_road_map()[0], _ix_map()[0], _ix_map(1, False)[0]):
        area = shapely.union_all([a.polygon for a in m.layer_objects(Layer.DRIVABLE_AREA).values()])
        for lane in m.lanes.values():
            if lane.is_connector:
                continue
            outside = lane.polygon.difference(area.buffer(0.01)).area
            assert outside < 0.05, lane.id
        # Baselines of connectors lie on the drivable area too (turns stay inside the box).
        pts = np.vstack([lane.baseline.xy for lane in m.lanes.values() if lane.is_connector])
        assert m.distance_to_drivable_area(pts).max() < 0.05


def test_intersection_connectors_turns_and_lights() -> None:
    m, ix = _ix_map()
    _check_graph(m)
    for arm_in in maps.ARMS:
        kinds = {maps.turn_type(arm_in, o) for o in maps.ARMS if o != arm_in}
        assert kinds == {"STRAIGHT", "LEFT", "RIGHT"}
        for arm_out in maps.ARMS:
            if arm_out == arm_in:
                continue
            for c in ix.connectors[(arm_in, arm_out)]:
                lane = m.lanes[c]
                assert lane.turn_type == maps.turn_type(arm_in, arm_out)
                assert lane.stop_line_ids == (ix.arms[arm_in].stop_line_id,)
                dh = np.unwrap(lane.baseline.heading)
                turn = dh[-1] - dh[0]
                expected = {"STRAIGHT": 0.0, "LEFT": np.pi / 2, "RIGHT": -np.pi / 2}[lane.turn_type]
                assert turn == pytest.approx(expected, abs=0.1)
                rbc = m.roadblocks[lane.roadblock_id]
                assert rbc.intersection_id == ix.id
    assert len(m.traffic_light_connectors) == sum(len(v) for v in ix.connectors.values())
    assert {a.kind for a in m.areas[Layer.STOP_LINE].values()} == {"TRAFFIC_LIGHT"}
    assert len(m.areas[Layer.CROSSWALK]) == 4
    # Unsignalised: stop signs on the minor arms, no light-controlled connector.
    m2, ix2 = _ix_map(1, signalised=False)
    assert not m2.traffic_light_connectors
    kinds = {a.id: a.kind for a in m2.areas[Layer.STOP_LINE].values()}
    for arm, info in ix2.arms.items():
        assert kinds[info.stop_line_id] == ("YIELD" if arm in ix2.major_arms else "STOP_SIGN")


def test_map_round_trips_through_the_file_dict() -> None:
    m, _ = _ix_map()
    back = map_from_dict(map_to_dict(m))
    assert map_to_dict(back) == map_to_dict(m)


def test_curve_helpers() -> None:
    xy = shapes.from_curvature((0.0, 0.0, 0.0), [10.0, 50.0], [0.0, 0.0, 0.02], 0.5)
    s = shapes.arc_length(xy)
    assert s[-1] == pytest.approx(60.0, abs=1e-6)
    # Heading at the end = integral of the curvature ramp = 0.5 * 0.02 * 50.
    d = xy[-1] - xy[-2]
    assert np.arctan2(d[1], d[0]) == pytest.approx(0.5, abs=0.01)
    arc = shapes.bezier_connector(np.array([0.0, -10.0]), np.pi / 2, np.array([-10.0, 0.0]),
                                  np.pi, 0.25)
    r = np.hypot(arc[:, 0] + 10.0, arc[:, 1] + 10.0)
    assert np.abs(r - 10.0).max() < 0.03  # a quarter circle to within 3 cm
    off = shapes.offset(shapes.line((0, 0), (10, 0)), 2.0)
    np.testing.assert_allclose(off[:, 1], 2.0)
    assert shapes.smoothstep(0.5) == pytest.approx(0.5)
    assert shapes.smoothstep(-1.0) == 0.0 and shapes.smoothstep(2.0) == 1.0


def test_builder_rejects_duplicates() -> None:
    b = map_builder.MapBuilder("dup")
    base = shapes.line((0, 0), (10, 0))
    b.add_roadblock("rb", [base], [(1.75, 1.75)], 10.0)
    with pytest.raises(ValueError, match="duplicate roadblock"):
        b.add_roadblock("rb", [base], [(1.75, 1.75)], 10.0)
    b.add_area(Layer.CROSSWALK, "c", shapely.box(0, 0, 1, 1))
    with pytest.raises(ValueError, match="duplicate"):
        b.add_area(Layer.CROSSWALK, "c", shapely.box(0, 0, 1, 1))
