"""CommonRoad planning problems and the synthetic expert of an imported scenario.

A CommonRoad file has no logged ego: its planning problems give a start state and a goal. The
importer turns each into a scenario whose expert drives the lanelet path from the start to the
goal with IDM behind the logged objects (:func:`_expert`); :mod:`.commonroad` does the rest.
"""

from __future__ import annotations

import heapq
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
import shapely

from llm_assist.core.geometry import wrap_angle
from llm_assist.core.idm import idm_free_road_term, idm_interaction_term
from llm_assist.core.indices import AgentIndex
from llm_assist.core.path import Path
from llm_assist.core.units import DT_S
from llm_assist.core.vehicle import VehicleParameters
from llm_assist.scenarios.importers.kinematics import ego_states_from_poses
from llm_assist.scenarios.importers.lanesource import SourceLane
from llm_assist.world.scenario import Tracks

FloatArray = npt.NDArray[np.float64]


def _value(v: Any, default: float = 0.0) -> float:
    """A state value: exact, the middle of an Interval, or the default."""
    if v is None:
        return default
    if hasattr(v, "start") and hasattr(v, "end"):
        return 0.5 * (float(v.start) + float(v.end))
    try:
        return float(v)
    except (TypeError, ValueError):
        return default


def _position(v: Any) -> FloatArray | None:
    """An exact position, or the centre of an uncertain (shape) position."""
    geom = getattr(v, "shapely_object", None)
    if geom is not None:
        return None if geom.is_empty else np.array([geom.centroid.x, geom.centroid.y])
    try:
        pos = np.asarray(v, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        return None
    return pos[:2] if pos.size >= 2 and np.all(np.isfinite(pos[:2])) else None


@dataclass(frozen=True, slots=True)
class _Problem:
    key: str
    x: float
    y: float
    heading: float
    speed: float
    goal_lanelets: tuple[int, ...]
    goal_xy: tuple[float, float] | None
    goal_heading: float | None
    goal_time_s: float | None
    real: bool


def _goal_region(state: Any) -> tuple[tuple[float, float] | None, float | None]:
    pos = getattr(state, "position", None)
    geom = getattr(pos, "shapely_object", None)
    if geom is None and pos is not None and hasattr(pos, "shapes"):
        parts = [getattr(s, "shapely_object", None) for s in pos.shapes]
        geom = shapely.union_all([g for g in parts if g is not None]) if parts else None
    xy = None if geom is None or geom.is_empty else (float(geom.centroid.x),
                                                    float(geom.centroid.y))
    ori = getattr(state, "orientation", None)
    heading = None
    if ori is not None:
        lo, hi = getattr(ori, "start", ori), getattr(ori, "end", ori)
        heading = float(0.5 * (float(lo) + float(hi)))
    return xy, heading


def _problems(problems: Any, scenario: Any, lanes: Sequence[SourceLane], history_s: float
              ) -> list[_Problem]:
    out = []
    dt_src = float(scenario.dt)
    for pid, pp in sorted(getattr(problems, "planning_problem_dict", {}).items()):
        st = pp.initial_state
        pos = _position(st.position)
        if pos is None:
            raise ValueError(f"planning problem {pid}: no initial position")
        goal_lanes: list[int] = []
        by_index = getattr(pp.goal, "lanelets_of_goal_position", None) or {}
        for ids in by_index.values():
            goal_lanes += [int(i) for i in ids]
        goal_xy, goal_h, goal_t = None, None, None
        if pp.goal.state_list:
            gs = pp.goal.state_list[0]
            goal_xy, goal_h = _goal_region(gs)
            ts = getattr(gs, "time_step", None)
            end = getattr(ts, "end", ts)
            goal_t = float(end) * dt_src if end is not None else None
        out.append(_Problem(str(pid), float(pos[0]), float(pos[1]),
                            _value(getattr(st, "orientation", 0.0)),
                            max(0.0, _value(getattr(st, "velocity", 0.0))),
                            tuple(goal_lanes), goal_xy, goal_h, goal_t, True))
    if not out:  # no planning problem: one ego at the start of the longest vehicle lanelet
        vehicle = [ln for ln in lanes if ln.kind == "vehicle"] or list(lanes)
        longest = max(vehicle, key=lambda ln: Path(ln.centerline).length)
        path = Path(longest.centerline)
        speed = min(10.0, longest.speed_limit_mps or 10.0)
        # Start far enough in for the extrapolated history to stay on the lanelet.
        x, y, h = path.interpolate(min(speed * history_s + 1.0, 0.5 * path.length))
        out.append(_Problem("auto", float(x), float(y), float(h), speed, (), None, None, None,
                            False))
    return out


def _lanelet_path(lanes: Mapping[str, SourceLane], start: str, goals: set[str],
                  min_length_m: float) -> list[str]:
    """Shortest successor path to a goal lanelet (Dijkstra on length), then the straightest
    successors until ``min_length_m``."""
    lengths = {k: Path(v.centerline).length for k, v in lanes.items()}
    path = [start]
    if goals and start not in goals:
        best: dict[str, float] = {start: 0.0}
        prev: dict[str, str] = {}
        heap = [(0.0, start)]
        found = None
        while heap:
            d, node = heapq.heappop(heap)
            if node in goals:
                found = node
                break
            if d > best.get(node, np.inf):
                continue
            for nxt in lanes[node].successors:
                nd = d + lengths[node]
                if nd < best.get(nxt, np.inf):
                    best[nxt], prev[nxt] = nd, node
                    heapq.heappush(heap, (nd, nxt))
        if found is not None:
            path = [found]
            while path[-1] != start:
                path.append(prev[path[-1]])
            path.reverse()
    total = sum(lengths[k] for k in path)
    while total < min_length_m and lanes[path[-1]].successors:
        end_h = _end_heading(lanes[path[-1]].centerline)
        options = [s for s in lanes[path[-1]].successors if s not in path]
        if not options:
            break
        nxt = min(options, key=lambda s: abs(float(wrap_angle(
            _end_heading(lanes[s].centerline, start=True) - end_h))))
        path.append(nxt)
        total += lengths[nxt]
    return path


def _end_heading(xy: FloatArray, *, start: bool = False) -> float:
    p = np.asarray(xy, dtype=np.float64)
    d = p[1] - p[0] if start else p[-1] - p[-2]
    return float(np.arctan2(d[1], d[0]))


def _start_lanelet(lanes: Mapping[str, SourceLane], x: float, y: float, heading: float) -> str:
    best, best_cost = None, np.inf
    for k, lane in lanes.items():
        path = Path(lane.centerline)
        s = float(path.project(np.array([x, y])))
        px, py, ph = path.interpolate(s)
        cost = float(np.hypot(px - x, py - y)) + 5.0 * abs(float(wrap_angle(ph - heading)))
        if cost < best_cost:
            best, best_cost = k, cost
    assert best is not None
    return best


def _idm_progress(path: Path, s0: float, speed: float, t_grid: FloatArray, tracks: Tracks,
                  vehicle: VehicleParameters) -> FloatArray:
    """Arc length of the synthetic expert's centre over ``t_grid``: constant speed before
    iteration 0, then IDM (a 1.5, b 2.0 m/s^2, T 1.5 s, s0 2 m, desired speed = the initial
    speed) behind the logged objects whose centres lie on the path ahead."""
    out = s0 + speed * t_grid
    start = int(np.searchsorted(t_grid, 0.0))
    if tracks.num_tracks == 0 or start >= len(t_grid):
        return out
    st = tracks.states
    fr = path.frenet(st[:, :, :2])  # (T, N, 2)
    half_l = st[:, :, AgentIndex.LENGTH] / 2.0
    on_path = tracks.valid & (np.abs(fr[..., 1]) < 1.75 + st[:, :, AgentIndex.WIDTH] / 2.0)
    on_path &= (fr[..., 0] > 0.0) & (fr[..., 0] < path.length)
    lead_speed = np.hypot(st[:, :, AgentIndex.VELOCITY_X], st[:, :, AgentIndex.VELOCITY_Y])
    desired = max(speed, 1.0)
    s_e, v = float(out[start]), speed
    first_gap = fr[start, :, 0] - half_l[start] - s_e - vehicle.half_length_m
    ignore = on_path[start] & (first_gap < 0.0)  # overlapping at the start: not a leader
    for k in range(start, len(t_grid)):
        out[k] = s_e
        gap = fr[k, :, 0] - half_l[k] - s_e - vehicle.half_length_m
        ahead = on_path[k] & ~ignore & (gap > -0.5)
        acc = 1.5 * (1.0 - float(idm_free_road_term(v, desired, 4.0)))
        if ahead.any():
            j = int(np.flatnonzero(ahead)[np.argmin(gap[ahead])])
            acc -= 1.5 * float(idm_interaction_term(v, float(lead_speed[k, j]), float(gap[j]),
                                                    2.0, 1.5, 1.5, 2.0, "total", 0.1))
        acc = max(acc, -8.0)
        v_next = max(0.0, v + acc * DT_S)
        s_e += 0.5 * (v + v_next) * DT_S
        v = v_next
    return out


def _expert(problem: _Problem, lanes: Mapping[str, SourceLane], t_grid: FloatArray,
            vehicle: VehicleParameters, tracks: Tracks) -> FloatArray:
    goals = {str(g) for g in problem.goal_lanelets if str(g) in lanes}
    if not goals and problem.goal_xy is not None:
        gx, gy = problem.goal_xy
        goals = {_start_lanelet(lanes, gx, gy, problem.goal_heading or 0.0)}
    start = _start_lanelet(lanes, problem.x, problem.y, problem.heading)
    need = problem.speed * float(t_grid[-1]) + 20.0
    chain = _lanelet_path(lanes, start, goals, need)
    path = Path(np.vstack([np.asarray(lanes[k].centerline, np.float64)[:, :2] for k in chain]))
    s0 = float(path.project(np.array([problem.x, problem.y])))
    s = _idm_progress(path, s0, problem.speed, t_grid, tracks, vehicle)
    poses = path.interpolate(np.clip(s, 0.0, path.length))
    for mask, ref_s in ((s < 0.0, 0.0), (s > path.length, path.length)):
        if mask.any():  # beyond the path: straight along its end heading
            x, y, h = path.interpolate(ref_s)
            extra = s[mask] - ref_s
            poses[mask] = np.column_stack([x + extra * np.cos(h), y + extra * np.sin(h),
                                           np.full(mask.sum(), h)])
    # The planning problem starts at its own pose: blend the lateral offset out over 3 s.
    offset = np.array([problem.x, problem.y]) - path.interpolate(s0)[:2]
    fade = np.clip(1.0 - t_grid / 3.0, 0.0, 1.0)[:, None]
    poses[:, :2] += offset * fade
    return ego_states_from_poses(t_grid, poses[:, :2], poses[:, 2], vehicle, at_center=True)
