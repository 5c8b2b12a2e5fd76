from __future__ import annotations

import numpy as np
import pytest
import shapely

from llm_assist.core.path import Path
from llm_assist.world.map import Lane, Layer, Map, Roadblock
from tests.support.tiny import straight_road_map


def test_layers_split_lanes_and_connectors() -> None:
    m = straight_road_map()
    assert set(m.layer_objects(Layer.LANE)) == {"a0", "a1", "b0"}
    assert set(m.layer_objects(Layer.LANE_CONNECTOR)) == {"c0"}
    assert set(m.layer_objects(Layer.ROADBLOCK_CONNECTOR)) == {"rbc_ab"}
    assert set(m.layer_objects(Layer.DRIVABLE_AREA)) == {"rs_a", "rs_b", "ix0"}
    assert m.traffic_light_connectors == ("c0",)


def test_patch_query_is_a_square_not_a_circle() -> None:
    m = straight_road_map()
    # The corner (104, 4) of the patch around (100, 0) with r=4 reaches nothing above y=1.75,
    # but a patch intersects rb_b's corner at (105, 1.75) only if r >= 5.
    assert m.objects_in_patch(Layer.ROADBLOCK, 100, 0, 4.0) == ["rb_a"]
    assert m.objects_in_patch(Layer.ROADBLOCK, 100, 0, 5.0) == ["rb_a", "rb_b"]
    assert m.objects_in_patch(Layer.LANE_CONNECTOR, 102, 0, 1.0) == ["c0"]


def test_points_strict_interior() -> None:
    m = straight_road_map()
    hits = m.objects_at_points(Layer.LANE, [[50, 0], [50, -1.75], [50, -3.5], [50, 10]])
    assert hits == [["a0"], [], ["a1"], []]  # the shared edge at y=-1.75 is in neither lane
    np.testing.assert_array_equal(
        m.points_in_layer(Layer.DRIVABLE_AREA, [[50, 0], [102, 0], [150, 5]]), [True, True, False]
    )


def test_distance_to_drivable_area_vectorised() -> None:
    m = straight_road_map()
    d = m.distance_to_drivable_area(np.array([[50, 0], [50, 3.75], [50, -8.25]]))
    np.testing.assert_allclose(d, [0.0, 2.0, 3.0])


def test_nearest_lane_and_roadblock() -> None:
    m = straight_road_map()
    assert m.nearest_lane(50, 0.5) == "a0"
    assert m.nearest_lane(50, 7.0) == "a0"
    assert m.nearest_roadblock(150, 3) == "rb_b"
    lane_id, dist = m.nearest(Layer.LANE, 50, -10)
    assert lane_id == "a1" and dist == pytest.approx(10 - 5.25)


def test_broken_references_are_rejected() -> None:
    base = Path([[0, 0], [10, 0]])
    lane = Lane("x", "missing_rb", shapely.box(0, -1, 10, 1), base, base, base, None,
                outgoing=("nope",))
    with pytest.raises(ValueError, match="unknown lane 'nope'"):
        Map.build("bad", [lane], [Roadblock("rb", shapely.box(0, -1, 10, 1), ("x",))])
