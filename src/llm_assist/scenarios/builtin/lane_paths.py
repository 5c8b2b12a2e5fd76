"""Paths along lane sequences of a map made in code: concatenated baselines and their speed
limits, lane-change blends and walks through the lane graph."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from llm_assist.core.path import Path
from llm_assist.scenarios.builtin import shapes
from llm_assist.scenarios.builtin.map_builder import MapBuilder
from llm_assist.world.map import Map

FloatArray = npt.NDArray[np.float64]


def lane_sequence_path(m: Map, lane_ids: Sequence[str]) -> Path:
    """The concatenated baselines of consecutive lanes / connectors."""
    return Path(np.vstack([m.lanes[i].baseline.xy for i in lane_ids]))


def lane_speed_limits(m: Map, lane_ids: Sequence[str], path: Path, default_mps: float) -> FloatArray:
    """Speed limit at each vertex of a path built from ``lane_ids`` (``default`` where None)."""
    starts = np.concatenate([[0.0], np.cumsum([m.lanes[i].baseline.length for i in lane_ids])])
    limits = np.array([m.lanes[i].speed_limit_mps or default_mps for i in lane_ids])
    k = np.clip(np.searchsorted(starts, path.s, side="right") - 1, 0, len(lane_ids) - 1)
    return limits[k]


def blend_paths(p: Path, q: Path, s0_m: float, s1_m: float, step_m: float = 0.25) -> Path:
    """A path that follows ``p``, moves smoothly onto ``q`` between arc lengths ``s0_m`` and
    ``s1_m`` of ``p`` (quintic smoothstep of the lateral blend), then follows ``q`` to its end."""
    s = np.arange(0.0, p.length, step_m)
    xy = p.interpolate(s)[:, :2]
    qs = q.project(xy)
    qp = q.interpolate(qs)[:, :2]
    w = shapes.smoothstep((s - s0_m) / max(s1_m - s0_m, 1e-3))
    blended = (1 - w)[:, None] * xy + w[:, None] * qp
    keep = s <= s1_m
    q1 = float(qs[keep][-1]) if keep.any() else 0.0
    tail = q.interpolate(np.arange(q1 + step_m, q.length, step_m))[:, :2]
    return Path(np.vstack([blended[keep], tail]))


def follow(b: MapBuilder | Map, start_lane: str, choose: Sequence[str] = (), max_len: int = 40) -> list[str]:
    """Walk the lane graph from ``start_lane``: at each branch take the first successor that
    is in ``choose`` (by lane or roadblock id), else the straightest one; stop at a dead end."""
    seq = [start_lane]
    for _ in range(max_len):
        succ = _successors(b, seq[-1])
        if not succ:
            break
        pick = [s for s in succ if s in choose or _rb(b, s) in choose]
        if pick:
            seq.append(pick[0])
            continue
        straight = [s for s in succ if _turn(b, s) in ("STRAIGHT", "UNKNOWN")]
        seq.append(straight[0] if straight else succ[0])
    return seq


def _successors(b: MapBuilder | Map, lane_id: str) -> list[str]:
    if isinstance(b, MapBuilder):
        return b.successors(lane_id)
    return list(b.lanes[lane_id].outgoing)


def _rb(b: MapBuilder | Map, lane_id: str) -> str:
    return b.lanes[lane_id].roadblock_id


def _turn(b: MapBuilder | Map, lane_id: str) -> str:
    return b.lanes[lane_id].turn_type
