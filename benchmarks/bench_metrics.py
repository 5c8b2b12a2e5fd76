"""Benchmark: nuPlan closed-loop metrics on one 150-iteration scenario with 50 agents.

Run: ``PYTHONPATH=src .venv/bin/python benchmarks/bench_metrics.py``. Prints the time of one
``evaluate_history`` call (cold: first call on a fresh map, with its spatial indices; warm: the
map's indices cached, as when many runs of one scenario are scored) and a per-metric breakdown.
"""

from __future__ import annotations

import statistics
import time

import numpy as np
import shapely

from llm_assist.core.indices import AgentIndex, EgoIndex, ObjectType
from llm_assist.core.path import Path
from llm_assist.metrics import CLOSED_LOOP_METRICS, EvaluationContext, evaluate_history
from llm_assist.sim.history import SimulationHistory
from llm_assist.world.map import Area, Lane, Layer, Map, Roadblock
from llm_assist.world.scenario import Scenario, Tracks, TrafficLights, uniform_time_axis

N_ITER = 150
N_AGENTS = 50
HALF = 1.75


def _lane(lid: str, rb: str, x0: float, x1: float, y: float, *, conn: bool = False,
          inc: tuple[str, ...] = (), out: tuple[str, ...] = ()) -> Lane:
    xs = np.arange(x0, x1 + 0.5, 1.0) if x1 > x0 else np.arange(x0, x1 - 0.5, -1.0)
    base = Path(np.column_stack([xs, np.full(len(xs), y)]))
    lo, hi = sorted((x0, x1))
    return Lane(lid, rb, shapely.box(lo, y - HALF, hi, y + HALF), base, base.offset(HALF),
                base.offset(-HALF), None if conn else 13.4, inc, out, 0, conn)


def build_map() -> Map:
    """Two eastbound lanes through two roadblocks joined by connectors; one westbound lane."""
    lanes = [
        _lane("e0", "rb1", 0, 150, 0.0, out=("c0",)), _lane("e1", "rb1", 0, 150, -3.5, out=("c1",)),
        _lane("c0", "rbc1", 150, 160, 0.0, conn=True, inc=("e0",), out=("f0",)),
        _lane("c1", "rbc1", 150, 160, -3.5, conn=True, inc=("e1",), out=("f1",)),
        _lane("f0", "rb2", 160, 400, 0.0, inc=("c0",)), _lane("f1", "rb2", 160, 400, -3.5, inc=("c1",)),
        _lane("w0", "rbw", 400, 0, 3.5),
    ]
    rbs = [Roadblock("rb1", shapely.box(0, -5.25, 150, 1.75), ("e0", "e1"), outgoing=("rbc1",)),
           Roadblock("rbc1", shapely.box(150, -5.25, 160, 1.75), ("c0", "c1"), ("rb1",), ("rb2",),
                     is_connector=True),
           Roadblock("rb2", shapely.box(160, -5.25, 400, 1.75), ("f0", "f1"), incoming=("rbc1",)),
           Roadblock("rbw", shapely.box(0, 1.75, 400, 5.25), ("w0",))]
    areas = [Area("rs", Layer.ROAD_SEGMENT, shapely.box(0, -5.25, 400, 5.25)),
             Area("walk", Layer.WALKWAY, shapely.box(0, -8.25, 400, -5.25))]
    return Map.build("bench", lanes, rbs, areas)


def build_run(seed: int = 0) -> tuple[SimulationHistory, Scenario]:
    """Ego at 10 m/s changing from e1 to e0 between 4 s and 8 s; 30 vehicles, 10 pedestrians,
    10 cones; the expert is the run itself (log replay)."""
    rng = np.random.default_rng(seed)
    t = 0.1 * np.arange(N_ITER)
    ego = np.zeros((N_ITER, len(EgoIndex)))
    ego[:, EgoIndex.X] = 5.0 + 10.0 * t
    blend = np.clip((t - 4.0) / 4.0, 0.0, 1.0)
    lateral = -3.5 + 3.5 * (3 * blend**2 - 2 * blend**3)
    ego[:, EgoIndex.Y] = lateral
    ego[:, EgoIndex.HEADING] = np.arctan2(np.gradient(lateral, t), 10.0)
    ego[:, EgoIndex.VELOCITY_X] = 10.0
    ego[:, EgoIndex.ANGULAR_VELOCITY] = np.gradient(ego[:, EgoIndex.HEADING], t)
    states = np.zeros((N_ITER, N_AGENTS, len(AgentIndex)))
    types = np.zeros(N_AGENTS, np.int8)
    for j in range(N_AGENTS):
        if j < 30:  # vehicles in the three lanes
            lane_y = [0.0, -3.5, 3.5][j % 3]
            v = rng.uniform(5.0, 12.0) * (-1 if lane_y > 0 else 1)
            x0 = rng.uniform(0.0, 380.0)
            states[:, j, AgentIndex.X] = x0 + v * t
            states[:, j, AgentIndex.Y] = lane_y
            states[:, j, AgentIndex.HEADING] = 0.0 if v > 0 else np.pi
            states[:, j, AgentIndex.LENGTH], states[:, j, AgentIndex.WIDTH] = 4.6, 1.9
            states[:, j, AgentIndex.VELOCITY_X] = v
            types[j] = ObjectType.VEHICLE
        elif j < 40:  # pedestrians on the walkway
            states[:, j, AgentIndex.X] = rng.uniform(0, 400) + 1.2 * t
            states[:, j, AgentIndex.Y] = -6.5
            states[:, j, AgentIndex.LENGTH], states[:, j, AgentIndex.WIDTH] = 0.6, 0.6
            states[:, j, AgentIndex.VELOCITY_X] = 1.2
            types[j] = ObjectType.PEDESTRIAN
        else:  # cones along the road edge
            states[:, j, AgentIndex.X] = rng.uniform(0, 400)
            states[:, j, AgentIndex.Y] = -5.6
            states[:, j, AgentIndex.LENGTH], states[:, j, AgentIndex.WIDTH] = 0.5, 0.5
            types[j] = ObjectType.TRAFFIC_CONE
    tokens = tuple(f"agent_{j}" for j in range(N_AGENTS))
    time_us = uniform_time_axis(N_ITER, 1_000_000)
    tracks = Tracks(tokens, types, states, np.ones((N_ITER, N_AGENTS), bool))
    scenario = Scenario(token="bench", scenario_type="bench", log_name="bench", map=build_map(),
                        route_roadblock_ids=("rb1", "rbc1", "rb2"), mission_goal=ego[-1, :3].copy(),
                        time_us=time_us, ego_states=ego, tracks=tracks,
                        traffic_lights=TrafficLights.empty(N_ITER), num_history=0)
    h = N_ITER - 1
    hist_tracks = Tracks(tokens, types, states[:h].copy(), np.ones((h, N_AGENTS), bool))
    history = SimulationHistory(
        scenario_token="bench", scenario_type="bench", planner_name="log_replay", mode="nonreactive",
        time_us=time_us[:h], ego_states=ego[:h].copy(), tracks=hist_tracks,
        traffic_lights=TrafficLights.empty(h),
        trajectories=tuple(np.zeros((0, len(EgoIndex))) for _ in range(h)),
        trajectory_time_us=tuple(np.zeros(0, np.int64) for _ in range(h)),
        planner_runtime_s=np.zeros(h))
    return history, scenario


def main() -> None:
    history, scenario = build_run()
    t0 = time.perf_counter()
    ev = evaluate_history(history, scenario)
    cold_ms = (time.perf_counter() - t0) * 1e3
    warm = []
    for _ in range(20):
        t0 = time.perf_counter()
        evaluate_history(history, scenario)
        warm.append((time.perf_counter() - t0) * 1e3)
    print(f"scenario: {history.num_samples} history samples, {N_AGENTS} agents; "
          f"score {ev.score:.4f}")
    print(f"evaluate_history cold (fresh map indices): {cold_ms:.1f} ms")
    print(f"evaluate_history warm: median {statistics.median(warm):.1f} ms, "
          f"min {min(warm):.1f} ms over {len(warm)} runs")
    # Per-metric breakdown (each metric after its dependencies; shared intermediates once).
    ctx = EvaluationContext(history, scenario)
    parts = {}
    for name in ("ego_driven_route", "corners_route", "collisions"):
        t0 = time.perf_counter()
        getattr(ctx, name)
        parts[name] = (time.perf_counter() - t0) * 1e3
    for name in CLOSED_LOOP_METRICS:
        t0 = time.perf_counter()
        ctx.result(name)
        parts[name] = (time.perf_counter() - t0) * 1e3
    for name, ms in parts.items():
        print(f"  {name:36s} {ms:7.2f} ms")


if __name__ == "__main__":
    main()
