"""PDM-Closed planning time per step (one core).

Run: ``PYTHONPATH=src .venv/bin/python benchmarks/bench_pdm.py [--steps 100] [--sweeps 3]``

Cases (a straight two-lane road with one oncoming lane, the ego at 10 m/s, traffic moving at
constant speed between steps):

* 15 proposals with ~50 agents (target <= 10 ms per step);
* 15 proposals with one other car (the reference takes a median of 49 ms here);
* the paper's 8505-proposal sweep with ~50 agents (target <= 1 s per step).

Wall and CPU (process) time are both reported: on a shared machine the wall time includes
waiting for the CPU. ``numpy op`` is the time of one 15-element multiply, a yardstick of how
fast this machine runs numpy right now (about 0.3-0.5 us on an idle modern core).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one core

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the test-side road builder

from tests.planners.pdm.roads import (  # noqa: E402
    ego_state,
    observation,
    planner_input,
    straight_road,
    traffic,
)

from llm_assist.core.indices import AgentIndex  # noqa: E402
from llm_assist.planners.pdm import FAITHFUL, PDMClosedPlanner  # noqa: E402
from llm_assist.planners.pdm.sweep import PAPER_SWEEP, evaluate_sweep  # noqa: E402
from llm_assist.world.scenario import Observation  # noqa: E402


def _numpy_op_us() -> float:
    a, b = np.random.rand(15), np.random.rand(15)
    t = time.process_time()
    for _ in range(100_000):
        a * b
    return (time.process_time() - t) / 100_000 * 1e6


def _advance(obs: Observation, dt: float) -> Observation:
    states = obs.states.copy()
    states[:, AgentIndex.X] += dt * states[:, AgentIndex.VELOCITY_X]
    states[:, AgentIndex.Y] += dt * states[:, AgentIndex.VELOCITY_Y]
    return Observation(obs.tokens, obs.types, states)


def bench_steps(obs: Observation, steps: int) -> tuple[np.ndarray, np.ndarray, dict[str, float]]:
    """Wall and CPU time [ms] of ``steps`` consecutive planning steps, and mean stage times."""
    road = straight_road(length_a_m=600.0, length_b_m=600.0)
    planner = PDMClosedPlanner(FAITHFUL)
    planner.initialize(road.initialization())
    ego_x = 60.0
    walls, cpus = [], []
    stages: dict[str, list[float]] = {}
    for k in range(steps + 1):
        inp = planner_input(ego_state(ego_x), obs, iteration=k)
        w, c = time.perf_counter(), time.process_time()
        planner.compute_trajectory(inp)
        w, c = time.perf_counter() - w, time.process_time() - c
        if k:  # the first step builds the centerline, paths and caches
            walls.append(w * 1e3)
            cpus.append(c * 1e3)
            last = planner.last_result
            assert last is not None
            for name, v in last.timings_s.items():
                stages.setdefault(name, []).append(v * 1e3)
        ego_x += 1.0
        obs = _advance(obs, 0.1)
    return np.array(walls), np.array(cpus), {k: float(np.median(v)) for k, v in stages.items()}


def bench_sweep(obs: Observation, repeats: int) -> tuple[np.ndarray, np.ndarray]:
    """Wall and CPU time [ms] of scoring the 8505-proposal sweep at one step."""
    planner = PDMClosedPlanner(FAITHFUL)
    planner.initialize(straight_road().initialization())
    inp = planner_input(ego_state(60.0), obs)
    planner.compute_trajectory(inp)
    walls, cpus = [], []
    for _ in range(repeats):
        w, c = time.perf_counter(), time.process_time()
        result = evaluate_sweep(planner, inp, PAPER_SWEEP)
        walls.append((time.perf_counter() - w) * 1e3)
        cpus.append((time.process_time() - c) * 1e3)
        assert len(result.scores.total) == PAPER_SWEEP.num_proposals
    return np.array(walls), np.array(cpus)


def _row(label: str, wall: np.ndarray, cpu: np.ndarray, target: str) -> str:
    return (f"{label:<34} {np.median(wall):9.2f} {np.percentile(wall, 95):9.2f} "
            f"{np.median(cpu):9.2f} {np.percentile(cpu, 95):9.2f}   {target}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=100, help="planning steps per case")
    parser.add_argument("--sweeps", type=int, default=3, help="repetitions of the 8505 sweep")
    args = parser.parse_args()
    dense = traffic(50, 60.0, seed=1)
    one_car = observation([("car", 0, [90.0, -1.75, 0.0, 4.6, 1.9, 8.0, 0.0])])  # type: ignore[list-item]
    print(f"numpy op (15-element multiply): {_numpy_op_us():.2f} us CPU; "
          f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    print(f"{'case':<34} {'wall med':>9} {'wall p95':>9} {'cpu med':>9} {'cpu p95':>9}   "
          "(ms)  target")
    wall, cpu, stages = bench_steps(dense, args.steps)
    print(_row("15 proposals, 50 agents", wall, cpu, "<= 10 ms"))
    wall1, cpu1, _ = bench_steps(one_car, args.steps)
    print(_row("15 proposals, 1 other car", wall1, cpu1, "(reference: 49 ms median)"))
    if args.sweeps > 0:
        ws, cs = bench_sweep(dense, args.sweeps)
        print(_row("8505 proposals (sweep), 50 agents", ws, cs, "<= 1000 ms"))
    print("median stage wall times, 15 proposals / 50 agents (ms): "
          + ", ".join(f"{k} {v:.2f}" for k, v in stages.items()))


if __name__ == "__main__":
    main()
