"""Simulator overhead per step (everything but the planner), non-reactive and reactive; and the
drift of log replay from the expert under the two-stage controller (``--drift``).

Runs the ``idm`` planner on built-in scenarios (one per type by default) and reports, per step,
the CPU time spent outside the planner: controller, observation update (log replay or IDM
agents), input buffer and history bookkeeping. CPU time (``time.process_time``) is used so that
other processes on a shared machine do not inflate the figures; wall-clock figures are printed
too. Target: <= 0.5 ms per step on one core.

    PYTHONPATH=src .venv/bin/python benchmarks/bench_sim.py [--per-type N] [--seed S]
        [--types T1,T2] [--planner NAME] [--repeat R]
    PYTHONPATH=src .venv/bin/python benchmarks/bench_sim.py --drift --per-type 5
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from collections import defaultdict
from typing import Any

import numpy as np

from llm_assist.planners.registry import make_planner
from llm_assist.sim.config import SimMode, preset
from llm_assist.sim.observers import SimObserver, StepRecord
from llm_assist.sim.planner import Planner, PlannerInitialization, PlannerInput, Trajectory
from llm_assist.sim.simulator import Simulator
from llm_assist.world.scenario import Scenario


class CpuTimed(Planner):
    """Wraps a planner and measures the CPU time of each call."""

    def __init__(self, inner: Planner) -> None:
        super().__init__()
        self.inner = inner
        self.name = inner.name  # type: ignore[misc]
        self.requires_scenario = inner.requires_scenario  # type: ignore[misc]
        self.cpu_s: list[float] = []

    def initialize(self, initialization: PlannerInitialization,
                   scenario: Scenario | None = None) -> None:
        self.inner.initialize(initialization, scenario)

    def compute_planner_trajectory(self, planner_input: PlannerInput) -> Trajectory:
        start = time.process_time()
        try:
            return self.inner.compute_planner_trajectory(planner_input)
        finally:
            self.cpu_s.append(time.process_time() - start)


class CpuSteps(SimObserver):
    """CPU time of every step (planner included)."""

    def __init__(self) -> None:
        self.cpu_s: list[float] = []
        self._start = 0.0

    def on_step_start(self, iteration: int) -> None:
        self._start = time.process_time()

    def on_step_end(self, step: StepRecord) -> None:
        self.cpu_s.append(time.process_time() - self._start)


def load_scenarios(per_type: int, seed: int, types: list[str] | None) -> list[Scenario]:
    """Built-in scenarios (types that fail to generate are skipped with a note)."""
    from llm_assist.scenarios.builtin import suite

    chosen = types or list(suite.ALL_TYPES)
    out = []
    for t in chosen:
        for i in range(per_type):
            try:
                out.append(suite.generate_scenario(t, i, seed))
            except Exception as exc:  # a generator still in development
                print(f"  (skipped {t} #{i}: {type(exc).__name__}: {str(exc)[:80]})")
    return out


def machine_note() -> str:
    """A rough speed reference for comparing figures across machines."""
    a = np.random.default_rng(0).random((200, 200))
    start = time.process_time()
    for _ in range(50):
        a @ a
    matmul_ms = (time.process_time() - start) / 50 * 1e3
    start = time.process_time()
    x = 0.0
    for i in range(200_000):
        x += i * 0.5
    loop_ns = (time.process_time() - start) / 200_000 * 1e9
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    return (f"machine: {os.cpu_count()} cpus, load {load:.1f}; 200x200 matmul {matmul_ms:.2f} ms, "
            f"python loop {loop_ns:.0f} ns/iteration")


def run(scenarios: list[Scenario], planner_name: str, mode: SimMode, repeat: int) -> dict[str, Any]:
    per_type: dict[str, list[float]] = defaultdict(list)
    all_cpu: list[float] = []
    all_wall: list[float] = []
    agents: list[int] = []
    for scenario in scenarios:
        for _ in range(repeat):
            planner = CpuTimed(make_planner(planner_name))
            steps = CpuSteps()
            sim = Simulator(scenario, planner, preset(mode), observers=[steps])
            result = sim.run()
            if not result.ok:
                print(f"  {scenario.token}: {result.error}")
                continue
            n = min(len(steps.cpu_s), len(planner.cpu_s))
            # Step 0 includes one-time work (map indices, first allocations): left out.
            cpu = np.array(steps.cpu_s[1:n]) - np.array(planner.cpu_s[1:n])
            wall = sim._timing.summary().overhead_s[1:n]
            per_type[scenario.scenario_type].extend(cpu.tolist())
            all_cpu.extend(cpu.tolist())
            all_wall.extend(wall.tolist())
            agents.append(result.history.tracks.num_tracks)
    return {"per_type": per_type, "cpu": np.array(all_cpu), "wall": np.array(all_wall),
            "tracks": agents}


def drift(scenarios: list[Scenario]) -> None:
    """Position / heading / speed error of log replay (non-reactive) against the expert."""
    pos, head, speed, per_type = [], [], [], defaultdict(list)
    for scenario in scenarios:
        result = Simulator(scenario, make_planner("log_replay"), preset(SimMode.NONREACTIVE)).run()
        h = result.history
        expert = scenario.expert_iterations[: h.num_samples]
        err = np.hypot(*(h.ego_states[:, :2] - expert[:, :2]).T)
        dh = np.abs((h.ego_states[:, 2] - expert[:, 2] + np.pi) % (2 * np.pi) - np.pi)
        dv = np.abs(h.ego_states[:, 3] - expert[:, 3])
        pos.append(err)
        head.append(dh)
        speed.append(dv)
        per_type[scenario.scenario_type].append(float(err.max()))
    p, hd, sp = np.concatenate(pos), np.concatenate(head), np.concatenate(speed)
    worst = np.array([e.max() for e in pos])
    print(f"log replay vs expert over {len(scenarios)} scenarios ({len(p)} samples): position "
          f"error mean {p.mean():.3f} m, median {np.median(p):.3f} m, p95 {np.percentile(p, 95):.3f}"
          f" m, max {p.max():.3f} m; per-scenario max: median {np.median(worst):.3f} m; heading "
          f"error mean {hd.mean():.4f} rad, max {hd.max():.4f} rad; speed error mean "
          f"{sp.mean():.3f} m/s, max {sp.max():.3f} m/s")
    for t, vals in sorted(per_type.items()):
        print(f"  {t:58s} max position error {max(vals):.3f} m")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--per-type", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--types", default="")
    ap.add_argument("--planner", default="idm")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--drift", action="store_true",
                    help="Measure log replay's drift from the expert instead of timing.")
    args = ap.parse_args(argv)
    types = [t for t in args.types.split(",") if t] or None
    print(machine_note())
    scenarios = load_scenarios(args.per_type, args.seed, types)
    if not scenarios:
        print("no scenarios")
        return 1
    if args.drift:
        drift(scenarios)
        return 0
    print(f"{len(scenarios)} scenarios, planner {args.planner!r}, "
          f"tracks per scenario median {statistics.median(s.tracks.num_tracks for s in scenarios)}")
    for mode in (SimMode.NONREACTIVE, SimMode.REACTIVE):
        res = run(scenarios, args.planner, mode, args.repeat)
        cpu, wall = res["cpu"] * 1e3, res["wall"] * 1e3
        print(f"\n{mode.value}: overhead per step, CPU: mean {cpu.mean():.3f} ms, median "
              f"{np.median(cpu):.3f} ms, p90 {np.percentile(cpu, 90):.3f} ms "
              f"({len(cpu)} steps); wall: mean {wall.mean():.3f} ms, median {np.median(wall):.3f} ms")
        for t, vals in sorted(res["per_type"].items()):
            v = np.array(vals) * 1e3
            print(f"  {t:58s} mean {v.mean():7.3f}  median {np.median(v):7.3f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
