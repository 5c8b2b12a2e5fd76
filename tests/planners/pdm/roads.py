"""Small synthetic worlds for the PDM-Closed tests and benchmark (no shared data needed).

``straight_road`` builds an eastbound multi-lane road split into roadblock ``rb_a``, a roadblock
connector ``rbc`` (optionally signalised) and roadblock ``rb_b``, plus one westbound lane; the
ego drives east along lane ``a0`` (index 0 = leftmost eastbound lane, centred at y = -1.75).
``planner_input`` wraps an ego state and objects into a ``PlannerInput``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import shapely

from llm_assist.core.indices import AgentIndex, EgoIndex, ObjectType, TrafficLightStatus
from llm_assist.core.path import Path
from llm_assist.sim.planner import PlannerInitialization, PlannerInput
from llm_assist.world.map import Area, Lane, Layer, Map, Roadblock
from llm_assist.world.scenario import Observation

LANE_WIDTH_M = 3.5


@dataclass(frozen=True)
class Road:
    """A built road: the map, the eastbound route and lane ids per roadblock."""

    map: Map
    route: tuple[str, ...]
    lanes_a: tuple[str, ...]
    lanes_c: tuple[str, ...]
    lanes_b: tuple[str, ...]

    def initialization(self) -> PlannerInitialization:
        """Planner initialisation for the eastbound route."""
        x_end = self.map.lanes[self.lanes_b[0]].baseline.xy[-1]
        return PlannerInitialization(self.map, self.route, np.array([x_end[0], x_end[1], 0.0]))


def _strip(x0: float, x1: float, yc: float, *, east: bool) -> tuple[np.ndarray, ...]:
    n = max(round(abs(x1 - x0)), 1)
    xs = np.linspace(x0, x1, n + 1) if east else np.linspace(x1, x0, n + 1)
    base = np.column_stack([xs, np.full_like(xs, yc)])
    side = LANE_WIDTH_M / 2 * (1.0 if east else -1.0)
    left = base + [0.0, side]
    right = base - [0.0, side]
    poly = shapely.box(min(x0, x1), yc - LANE_WIDTH_M / 2, max(x0, x1), yc + LANE_WIDTH_M / 2)
    return base, left, right, poly


def straight_road(
    length_a_m: float = 200.0,
    length_c_m: float = 10.0,
    length_b_m: float = 200.0,
    lanes_east: int = 2,
    speed_limit_mps: float | None = 15.0,
    signalised: bool = False,
) -> Road:
    """Build the road (see module docstring)."""
    xa, xc, xb = length_a_m, length_a_m + length_c_m, length_a_m + length_c_m + length_b_m
    lanes: list[Lane] = []
    a_ids = tuple(f"a{i}" for i in range(lanes_east))
    c_ids = tuple(f"c{i}" for i in range(lanes_east))
    b_ids = tuple(f"b{i}" for i in range(lanes_east))
    areas: list[Area] = []
    for i in range(lanes_east):
        yc = -(i + 0.5) * LANE_WIDTH_M
        for lid, (x0, x1), inc, out, conn in (
            (a_ids[i], (0.0, xa), (), (c_ids[i],), False),
            (c_ids[i], (xa, xc), (a_ids[i],), (b_ids[i],), True),
            (b_ids[i], (xc, xb), (c_ids[i],), (), False),
        ):
            base, left, right, poly = _strip(x0, x1, yc, east=True)
            stop = ()
            if conn and signalised:
                sl = f"sl{i}"
                stop = (sl,)
                areas.append(Area(sl, Layer.STOP_LINE, shapely.box(xa, yc - 1.7, xa + 0.5,
                                                                   yc + 1.7), "TRAFFIC_LIGHT"))
            lanes.append(Lane(lid, "rbc" if conn else ("rb_a" if lid in a_ids else "rb_b"), poly,
                              Path(base), Path(left), Path(right),
                              None if conn else speed_limit_mps, inc, out, i, conn, stop,
                              "STRAIGHT" if conn else "UNKNOWN"))
    base, left, right, poly = _strip(0.0, xb, 0.5 * LANE_WIDTH_M, east=False)
    lanes.append(Lane("w0", "rb_w", poly, Path(base), Path(left), Path(right), speed_limit_mps))
    y_lo = -lanes_east * LANE_WIDTH_M
    rbs = [
        Roadblock("rb_a", shapely.box(0.0, y_lo, xa, 0.0), a_ids, (), ("rbc",)),
        Roadblock("rbc", shapely.box(xa, y_lo, xc, 0.0), c_ids, ("rb_a",), ("rb_b",), True),
        Roadblock("rb_b", shapely.box(xc, y_lo, xb, 0.0), b_ids, ("rbc",), ()),
        Roadblock("rb_w", shapely.box(0.0, 0.0, xb, LANE_WIDTH_M), ("w0",)),
    ]
    areas.append(Area("road", Layer.ROAD_SEGMENT, shapely.box(0.0, y_lo, xb, LANE_WIDTH_M)))
    m = Map.build("straight", lanes, rbs, areas)
    return Road(m, ("rb_a", "rbc", "rb_b"), a_ids, c_ids, b_ids)


def ego_state(x: float, y: float = -1.75, heading: float = 0.0, speed: float = 10.0,
              accel: float = 0.0) -> np.ndarray:
    """A rear-axle ego state (``EgoIndex``) driving straight."""
    s = np.zeros(len(EgoIndex))
    s[EgoIndex.X], s[EgoIndex.Y], s[EgoIndex.HEADING] = x, y, heading
    s[EgoIndex.VELOCITY_X], s[EgoIndex.ACCELERATION_X] = speed, accel
    return s


def observation(objects: Sequence[tuple[str, ObjectType, Sequence[float]]]) -> Observation:
    """Objects as ``(token, type, [x, y, heading, length, width, vx, vy])``."""
    if not objects:
        return Observation.empty()
    return Observation(
        tuple(o[0] for o in objects),
        np.array([int(o[1]) for o in objects], np.int8),
        np.array([list(o[2]) for o in objects], np.float64).reshape(-1, len(AgentIndex)),
    )


def planner_input(
    ego: np.ndarray,
    objects: Observation | None = None,
    lights: Mapping[str, TrafficLightStatus] | None = None,
    *,
    iteration: int = 0,
    t0_us: int = 1_000_000_000,
) -> PlannerInput:
    """A one-sample planner input."""
    return PlannerInput(iteration, np.array([t0_us + iteration * 100_000], np.int64),
                        ego[None, :].copy(), (objects or Observation.empty(),), dict(lights or {}))


def traffic(n_vehicles: int, ego_x: float, seed: int = 0, n_cones: int = 0
            ) -> Observation:
    """``n_vehicles`` cars around the ego on both directions plus parked cones at the kerb."""
    rng = np.random.default_rng(seed)
    objs: list[tuple[str, ObjectType, Sequence[float]]] = []
    for i in range(n_vehicles):
        lane = int(rng.integers(0, 3))
        x = ego_x + float(rng.uniform(-45.0, 45.0))
        if lane == 2:  # oncoming
            y, h, v = 0.5 * LANE_WIDTH_M, np.pi, float(rng.uniform(5.0, 12.0))
            objs.append((f"veh{i}", ObjectType.VEHICLE, [x, y, h, 4.6, 1.9, -v, 0.0]))
        else:
            y, v = -(lane + 0.5) * LANE_WIDTH_M, float(rng.uniform(0.0, 12.0))
            objs.append((f"veh{i}", ObjectType.VEHICLE, [x, y, 0.0, 4.6, 1.9, v, 0.0]))
    for i in range(n_cones):
        x = ego_x + float(rng.uniform(-40.0, 40.0))
        objs.append((f"cone{i}", ObjectType.TRAFFIC_CONE, [x, -7.2, 0.0, 0.5, 0.5, 0.0, 0.0]))
    return observation(objs)
