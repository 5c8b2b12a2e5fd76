"""Compiled kernels against the numpy reference, measured in the same run (one core).

Run: ``PYTHONPATH=src .venv/bin/python benchmarks/bench_kernels.py [--steps 30] [--sweeps 1]
[--agents 60] [--suite 14] [--jit] [--profile] [--profile-agents]``

Every case runs both paths alternately on the same inputs (the reference through
``llm_assist.core.jit.numpy_reference``) and reports CPU time (``time.process_time``) per step,
median and p95, and the ratio numpy / compiled: on a shared machine the ratio is the figure to
trust, absolute times scale with the load (printed with the ``numpy op`` yardstick, the time of
one 15-element multiply: about 0.3-0.5 us on an idle modern core).

Cases: PDM-Closed with 15 proposals and 1, 10 and 50 other cars on a straight road; the paper's
8505-proposal sweep with 50 cars; the reactive IDM agents' update (``--agents``: simulator
observation model only, logged ego) on the built-in scenes with 10 and 56 vehicles; ``--suite N``: PDM-Closed closed loop (non-reactive) on the
first N Val14 types of the built-in suite, one scenario each, full length. ``--jit`` measures
the first-call cost in fresh processes: with an empty kernel cache (compilation) and with the
cache just written (loading). ``--profile`` prints cProfile's top functions of the compiled path
(``--profile-agents``: of the compiled reactive-agent update on the 56-vehicle scene).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one core

import argparse  # noqa: E402
import cProfile  # noqa: E402
import io  # noqa: E402
import pstats  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # the test-side road builder

from tests.planners.pdm.roads import (  # noqa: E402
    ego_state,
    observation,
    planner_input,
    straight_road,
    traffic,
)

from llm_assist.core.indices import AgentIndex  # noqa: E402
from llm_assist.core.jit import numpy_reference  # noqa: E402
from llm_assist.planners.pdm import FAITHFUL, PDMClosedPlanner  # noqa: E402
from llm_assist.planners.pdm.sweep import PAPER_SWEEP, evaluate_sweep  # noqa: E402
from llm_assist.world.scenario import Observation  # noqa: E402


def numpy_op_us() -> float:
    """CPU time of one 15-element multiply [us] (the machine's current numpy speed)."""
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


def _planners() -> list[PDMClosedPlanner]:
    road = straight_road(length_a_m=600.0, length_b_m=600.0)
    out = []
    for _ in range(2):
        p = PDMClosedPlanner(FAITHFUL)
        p.initialize(road.initialization())
        out.append(p)
    return out


def _timed(fn: Callable[[], object]) -> tuple[float, float]:
    w, c = time.perf_counter(), time.process_time()
    fn()
    return (time.perf_counter() - w) * 1e3, (time.process_time() - c) * 1e3


def bench_steps(obs: Observation, steps: int) -> dict[str, np.ndarray]:
    """CPU and wall [ms] of consecutive planning steps, both paths alternately per step."""
    fast, ref = _planners()
    ego_x = 60.0
    out: dict[str, list[float]] = {"cpu": [], "wall": [], "cpu_np": [], "wall_np": []}
    for k in range(steps + 1):
        inp = planner_input(ego_state(ego_x), obs, iteration=k)
        w, c = _timed(lambda inp=inp: fast.compute_trajectory(inp))  # type: ignore[misc]
        with numpy_reference():
            w_np, c_np = _timed(lambda inp=inp: ref.compute_trajectory(inp))  # type: ignore[misc]
        if k:  # the first step builds the centerline, paths and caches
            out["cpu"].append(c)
            out["wall"].append(w)
            out["cpu_np"].append(c_np)
            out["wall_np"].append(w_np)
        ego_x += 1.0
        obs = _advance(obs, 0.1)
    return {k: np.array(v) for k, v in out.items()}


def bench_sweep(obs: Observation, repeats: int) -> dict[str, np.ndarray]:
    """CPU and wall [ms] of scoring the 8505-proposal sweep at one step, both paths."""
    planner, _ = _planners()
    inp = planner_input(ego_state(60.0), obs)
    planner.compute_trajectory(inp)
    out: dict[str, list[float]] = {"cpu": [], "wall": [], "cpu_np": [], "wall_np": []}
    for _ in range(repeats):
        w, c = _timed(lambda: evaluate_sweep(planner, inp, PAPER_SWEEP))
        with numpy_reference():
            w_np, c_np = _timed(lambda: evaluate_sweep(planner, inp, PAPER_SWEEP))
        out["cpu"].append(c)
        out["wall"].append(w)
        out["cpu_np"].append(c_np)
        out["wall_np"].append(w_np)
    return {k: np.array(v) for k, v in out.items()}


AGENT_SCENES = (("starting_straight_traffic_light_intersection_traversal", 10),
                ("near_multiple_vehicles", 56))
"""Built-in Val14 scenes (seed 100, index 0) for the reactive-agent rows, with their vehicles."""


def _update(agents: Any, i: int, ego: np.ndarray) -> None:
    agents.update(i, i + 1, ego)
    agents.observation()


def bench_agents(scenario_type: str, steps: int) -> dict[str, np.ndarray]:
    """CPU and wall [ms] of consecutive reactive-agent updates (``IDMAgents.update`` and the
    observation), both paths alternately per step, the ego driving its log."""
    from llm_assist.scenarios.builtin.suite import generate_scenario
    from llm_assist.sim.agents.idm import IDMAgents

    s = generate_scenario(scenario_type, 0, seed=100)
    fast, ref = IDMAgents(), IDMAgents()
    fast.reset(s)
    ref.reset(s)
    out: dict[str, list[float]] = {"cpu": [], "wall": [], "cpu_np": [], "wall_np": []}
    for i in range(min(steps, s.num_iterations - 2)):
        ego = s.ego_states[s.index(i)]

        w, c = _timed(lambda i=i, ego=ego: _update(fast, i, ego))  # type: ignore[misc]
        with numpy_reference():
            w_np, c_np = _timed(lambda i=i, ego=ego: _update(ref, i, ego))  # type: ignore[misc]
        if i:  # the first update may load the kernels
            out["cpu"].append(c)
            out["wall"].append(w)
            out["cpu_np"].append(c_np)
            out["wall_np"].append(w_np)
    if not np.array_equal(fast.observation().states, ref.observation().states):
        raise SystemExit(f"{scenario_type}: compiled and numpy agents differ")
    return {k: np.array(v) for k, v in out.items()}


def profile_agents(scenario_type: str, steps: int) -> str:
    """cProfile's top functions of ``steps`` compiled reactive-agent updates (after a warm-up)."""
    from llm_assist.scenarios.builtin.suite import generate_scenario
    from llm_assist.sim.agents.idm import IDMAgents

    s = generate_scenario(scenario_type, 0, seed=100)
    agents = IDMAgents()
    agents.reset(s)
    for i in range(3):
        _update(agents, i, s.ego_states[s.index(i)])
    prof = cProfile.Profile()
    prof.enable()
    for i in range(3, min(3 + steps, s.num_iterations - 2)):
        _update(agents, i, s.ego_states[s.index(i)])
    prof.disable()
    text = io.StringIO()
    pstats.Stats(prof, stream=text).sort_stats("tottime").print_stats(15)
    return text.getvalue().replace(str(ROOT) + "/", "")


def bench_suite(n_types: int) -> dict[str, float]:
    """Total CPU [s] of closed-loop PDM-Closed runs (non-reactive) on built-in scenarios."""
    from llm_assist.scenarios.builtin.suite import SCENARIO_TYPES, generate_scenario
    from llm_assist.sim.simulator import run_simulation

    totals = {"cpu": 0.0, "cpu_np": 0.0, "steps": 0.0}
    for scenario_type in SCENARIO_TYPES[:n_types]:
        s = generate_scenario(scenario_type, 0, seed=100)
        c = time.process_time()
        fast = run_simulation(s, PDMClosedPlanner(FAITHFUL), mode="nonreactive")
        totals["cpu"] += time.process_time() - c
        with numpy_reference():
            c = time.process_time()
            ref = run_simulation(s, PDMClosedPlanner(FAITHFUL), mode="nonreactive")
            totals["cpu_np"] += time.process_time() - c
        if not np.allclose(fast.history.ego_states, ref.history.ego_states, rtol=0, atol=1e-9):
            raise SystemExit(f"{scenario_type}: compiled and numpy trajectories differ")
        totals["steps"] += fast.history.num_samples
    return totals


_FIRST_CALL = """
import time
t0 = time.perf_counter(); c0 = time.process_time()
import sys; sys.path.insert(0, {root!r})
from benchmarks.bench_kernels import bench_steps
from tests.planners.pdm.roads import traffic
from llm_assist.core import jit
t1 = time.perf_counter(); c1 = time.process_time()
bench_steps(traffic(50, 60.0, seed=1), 1)
t2 = time.perf_counter(); c2 = time.process_time()
bench_steps(traffic(50, 60.0, seed=1), 1)
t3 = time.perf_counter(); c3 = time.process_time()
print(t1 - t0, c1 - c0, (t2 - t1) - (t3 - t2), (c2 - c1) - (c3 - c2), len(jit.compile_misses()))
"""


def bench_first_call(cache: str) -> tuple[float, float, float, float, int]:
    """Import cost and first-call cost (wall, CPU [s]) in a fresh process with ``cache``."""
    env = {**os.environ, "NUMBA_CACHE_DIR": cache,
           "PYTHONPATH": os.pathsep.join([str(ROOT / "src"), str(ROOT)])}
    done = subprocess.run([sys.executable, "-c", _FIRST_CALL.format(root=str(ROOT))], env=env,
                          capture_output=True, text=True, check=True, timeout=1800)
    a, b, c, d, misses = done.stdout.split()[-5:]
    return float(a), float(b), float(c), float(d), int(misses)


def _row(label: str, r: dict[str, np.ndarray]) -> str:
    med, p95 = np.median(r["cpu"]), np.percentile(r["cpu"], 95)
    med_np, p95_np = np.median(r["cpu_np"]), np.percentile(r["cpu_np"], 95)
    return (f"{label:<30} {med:9.2f} {p95:9.2f} {np.median(r['wall']):9.2f} "
            f"{med_np:9.2f} {p95_np:9.2f} {med_np / med:7.1f}x")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=30, help="planning steps per case")
    parser.add_argument("--sweeps", type=int, default=1, help="repetitions of the 8505 sweep")
    parser.add_argument("--agents", type=int, default=60, help="reactive-agent updates per scene")
    parser.add_argument("--suite", type=int, default=0, help="built-in Val14 types to simulate")
    parser.add_argument("--jit", action="store_true", help="measure the first-call cost")
    parser.add_argument("--profile", action="store_true", help="cProfile the compiled path")
    parser.add_argument("--profile-agents", action="store_true",
                        help="cProfile the compiled reactive-agent update (56 vehicles)")
    args = parser.parse_args()
    print(f"numpy op (15-element multiply): {numpy_op_us():.2f} us CPU; load average "
          f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    if args.jit:
        with tempfile.TemporaryDirectory() as tmp:
            cold = bench_first_call(tmp)
            warm = bench_first_call(tmp)
        for label, (iw, ic, fw, fc, misses) in (("empty cache", cold), ("cache written", warm)):
            print(f"first call, {label:<14}: import {iw:6.2f} s wall {ic:6.2f} s CPU; first "
                  f"planning step {fw:6.2f} s wall {fc:6.2f} s CPU beyond a steady one "
                  f"({misses} kernels compiled)")
    print(f"{'case (CPU ms per step)':<30} {'med':>9} {'p95':>9} {'wall med':>9} "
          f"{'numpy med':>9} {'numpy p95':>9} {'ratio':>8}")
    for n in (1, 10, 50):
        obs = (observation([("car", 0, [90.0, -1.75, 0.0, 4.6, 1.9, 8.0, 0.0])])  # type: ignore[list-item]
               if n == 1 else traffic(n, 60.0, seed=1))
        print(_row(f"15 proposals, {n} agents", bench_steps(obs, args.steps)), flush=True)
    dense = traffic(50, 60.0, seed=1)
    if args.sweeps > 0:
        print(_row("8505 proposals, 50 agents", bench_sweep(dense, args.sweeps)), flush=True)
    if args.agents > 0:
        for scene, n in AGENT_SCENES:
            print(_row(f"reactive agents, {n} vehicles", bench_agents(scene, args.agents)),
                  flush=True)
    if args.suite > 0:
        t = bench_suite(args.suite)
        print(f"suite, {args.suite} scenarios ({int(t['steps'])} steps): compiled {t['cpu']:.1f} s "
              f"CPU, numpy {t['cpu_np']:.1f} s CPU, ratio {t['cpu_np'] / t['cpu']:.1f}x")
    if args.profile_agents:
        print(profile_agents(AGENT_SCENES[-1][0], max(args.agents, 1)))
    if args.profile:
        fast, _ = _planners()
        obs = dense
        for k in range(3):
            fast.compute_trajectory(planner_input(ego_state(60.0 + k), obs, iteration=k))
            obs = _advance(obs, 0.1)
        prof = cProfile.Profile()
        prof.enable()
        for k in range(3, 3 + args.steps):
            fast.compute_trajectory(planner_input(ego_state(60.0 + k), obs, iteration=k))
            obs = _advance(obs, 0.1)
        prof.disable()
        text = io.StringIO()
        pstats.Stats(prof, stream=text).sort_stats("tottime").print_stats(15)
        print(text.getvalue().replace(str(ROOT) + "/", ""))


if __name__ == "__main__":
    main()
