"""The corridor kernel's exact decisions against shapely (``kernels/corridor.py``).

``quad_line_decision`` may call a box a certain hit or a certain miss of the square-cap
buffer of a line only where shapely agrees; boxes are drawn near the buffer's edge (inside,
just outside, on the growth band, around the caps) on smooth, bent, zigzag and short lines
with repeated vertices. The candidate lists of the compiled path must equal the numpy path's
(which tests every open box with shapely) on the same near-edge boxes.
"""

from __future__ import annotations

import numpy as np
import shapely

from llm_assist.core.geometry import box_corners
from llm_assist.core.jit import numpy_reference
from llm_assist.planners.pdm import FAITHFUL
from llm_assist.planners.pdm.kernels.corridor import (
    HIT,
    MISS,
    OPEN,
    line_tables,
    quad_line_decision,
)
from tests.planners.pdm.leads_check import compare_candidates

HALF_W = 1.1485


def _lines(rng: np.random.Generator) -> list[np.ndarray]:
    out = []
    for kind in range(8):
        n = int(rng.integers(2, 120)) if kind else 2
        step = rng.uniform(0.3, 2.0)
        sigma = (0.0, 0.01, 0.05, 0.3, 0.8, 0.02, 0.1, 0.0)[kind]
        h = np.cumsum(rng.normal(0.0, sigma, n))
        xy = np.column_stack([np.cumsum(np.cos(h)), np.cumsum(np.sin(h))]) * step
        if kind == 5:  # zigzag of about the GEOS simplification tolerance
            xy[1::2, 1] += 0.011
        if kind in (6, 7) and n > 3:  # repeated vertices, at the ends too
            idx = np.sort(np.concatenate([np.arange(n), [0, n // 2, n - 1]]))
            xy = xy[idx]
        out.append(xy)
    return out


def _near_boxes(rng: np.random.Generator, xy: np.ndarray, k: int) -> np.ndarray:
    """Box corners ``(k, 4, 2)`` whose nearest point is drawn around the buffer's edge."""
    line = shapely.LineString(xy)
    s = rng.uniform(-3.0, line.length + 3.0, k)
    base = shapely.get_coordinates(line.interpolate(np.clip(s, 0.0, line.length)))
    ang = rng.uniform(-np.pi, np.pi, k)
    length, width = rng.uniform(0.3, 6.0, k), rng.uniform(0.3, 2.6, k)
    # Centre offsets put an edge near hw, 0.998 hw, 1.02 hw or the cap corners.
    edge = rng.choice([0.9, 0.998, 1.0, 1.01, 1.02, 1.03, 1.3, np.sqrt(2.0)], k) * HALF_W
    reach = edge + rng.uniform(0.4, 1.0, k) * np.hypot(length, width) / 2
    reach *= rng.uniform(0.95, 1.05, k)
    poses = np.column_stack([base[:, 0] + reach * np.cos(ang), base[:, 1] + reach * np.sin(ang),
                             rng.uniform(-np.pi, np.pi, k)])
    return box_corners(poses, length, width)


def test_exact_decisions_agree_with_shapely() -> None:
    rng = np.random.default_rng(14)
    counts = {HIT: 0, MISS: 0, OPEN: 0}
    near = 0
    for _ in range(6):
        for xy in _lines(rng):
            corridor = shapely.LineString(xy).buffer(HALF_W, cap_style="square")
            boxes = _near_boxes(rng, xy, 400)
            truth = shapely.intersects(corridor, shapely.polygons(boxes))
            line = np.ascontiguousarray(xy)
            seg_lo, seg_hi, ends, ends_ok, bounds = line_tables(line, HALF_W)
            # The bounds hold the polygon.
            lo_x, lo_y, hi_x, hi_y = corridor.bounds
            assert bounds[0] <= lo_x and bounds[1] <= lo_y
            assert bounds[2] >= hi_x and bounds[3] >= hi_y
            for q, hit in zip(boxes, truth, strict=True):
                d = quad_line_decision(np.ascontiguousarray(q), line, seg_lo, seg_hi, HALF_W,
                                       ends, ends_ok)
                counts[d] += 1
                assert d == OPEN or (d == HIT) == hit
            gap = shapely.distance(shapely.LineString(xy), shapely.polygons(boxes)) / HALF_W
            near += np.count_nonzero((gap > 0.99) & (gap < 1.05))
    # Most near-edge boxes are decided without shapely.
    assert counts[OPEN] < 0.2 * sum(counts.values())
    assert counts[HIT] > 1000 and counts[MISS] > 1000
    assert near > 300  # boxes in the band where the decision turns
    print(counts, near)


def test_compiled_candidates_equal_numpy_near_the_edges() -> None:
    from llm_assist.planners.pdm.corridor_leads import CorridorLeads
    from llm_assist.planners.pdm.observation import Forecast
    from llm_assist.planners.pdm.paths import PDMPath

    rng = np.random.default_rng(15)
    h = np.cumsum(rng.normal(0, 0.04, 150))
    center = PDMPath(np.column_stack([np.cumsum(np.cos(h)), np.cumsum(np.sin(h)), h]))
    paths = (center, center.offset(1.0), center.offset(-1.0))
    corners = _near_boxes(rng, center.poses[:90, :2], 400)
    k = len(corners)
    centers = corners.mean(1)
    head = np.arctan2(corners[:, 0, 1] - corners[:, 1, 1], corners[:, 0, 0] - corners[:, 1, 0])
    length = np.hypot(*(corners[:, 0] - corners[:, 1]).T)
    width = np.hypot(*(corners[:, 0] - corners[:, 3]).T)
    speed = rng.uniform(0, 3, k) * (rng.random(k) < 0.3)
    dxy = np.column_stack([np.cos(head), np.sin(head)]) * speed[:, None]
    reds = np.array([shapely.box(*center.poses[40, :2] - 1.0, *center.poses[40, :2] + 1.0),
                     shapely.box(*center.poses[60, :2] + 20.0, *center.poses[60, :2] + 22.0),
                     shapely.box(*center.poses[70, :2] - 0.5, *center.poses[70, :2] + 0.5)],
                    object)
    fc = Forecast(tuple(f"o{i}" for i in range(k)), np.zeros(k, np.int8), speed > 0, corners,
                  centers, head, np.hypot(length, width) / 2, length / 2, width / 2,
                  np.cos(head), np.sin(head), speed, dxy, ("r0", "r1", "r2"), reds, 0.1, 2)
    start = np.array([float(p.project(np.array([3.0, 0.0]))) for p in paths])

    def leads() -> CorridorLeads:
        return CorridorLeads(paths, start, fc, {"o3"}, 8.0, HALF_W, FAITHFUL.sampling,
                             FAITHFUL.idm, FAITHFUL.quirks)

    found, red_found = compare_candidates(leads, len(paths))
    assert found > 1000 and red_found > 0
    # The rollout's tables hold the numpy path's rows.
    ref = leads()
    rate = FAITHFUL.idm.leading_agent_update_rate
    steps = [t for t in range(1, FAITHFUL.sampling.trajectory_num_poses + 1) if t % rate == 0]
    box, red, prog = leads().tables(range(len(paths)), steps)
    for s, t in enumerate(steps):
        for p in range(len(paths)):
            with numpy_reference():
                c = ref.candidates(p, t)
            n = len(c.progress)
            np.testing.assert_array_equal(box[s, p, :n], c.box_idx)
            np.testing.assert_array_equal(red[s, p, :n], c.red_idx)
            np.testing.assert_array_equal(prog[s, p, :n], c.progress)
            assert (box[s, p, n:] == -1).all() and (red[s, p, n:] == -1).all()
            assert (prog[s, p, n:] == -np.inf).all()
