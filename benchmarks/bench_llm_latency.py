"""Latency of one PAR-sized query with the embedded model (SmolLM2-135M, in-process llama.cpp).

A PAR query is a long fixed system prompt (task, parameters, format) plus a per-step scene
description: ~1.5k prompt tokens in all, ~100 reply tokens. Measured on ``--threads`` cores
(default 2, the CI machines):

* ``first``: a fresh system prompt, so the whole prompt is evaluated;
* ``cached``: the same system prompt with a new scene, so only the scene is evaluated;
* ``restored``: as ``cached``, but after another system prompt ran in between, so the kept
  llama.cpp state of the system prompt is restored.

Each is run unconstrained (``max_tokens=100``) and with the PAR grammar (where text the grammar
forces is appended without sampling: ``sampled`` counts the tokens that were sampled). The target is <= 3 s
for a cached query. On a machine shared with other busy processes wall times inflate (llama.cpp's
spinning threads stall when they lose their core), so the script also prints the CPU time of
each call and how much CPU other processes and the hypervisor took during the run.

Run: ``python benchmarks/bench_llm_latency.py [--threads 2] [--repeats 3] [--quantize q4_0]``.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import random
import statistics
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from llm_assist.llm import (
    QUANT_TYPES,
    ChatMessage,
    LlamaCppClient,
    OutputConstraint,
    SamplingParams,
    par_reply_grammar,
)

TARGET_CACHED_S = 3.0
REPLY_TOKENS = 100

_PARAMETERS = (
    ("lateral_offsets", "offsets of the ego car from the lane centreline in metres; negative "
     "values move right, positive values move left; default [-1.0, 0.0, 1.0]"),
    ("speed_limit_fraction", "fractions of the speed limit wanted in free traffic, each between "
     "0 and 1; default [0.2, 0.4, 0.6, 0.8, 1.0]"),
    ("fallback_target_velocity", "desired speed in free traffic when no limit is known, in "
     "metres per second; default 15.0"),
    ("min_gap_to_lead_agent", "minimum distance to the lead vehicle in metres; default 1.0"),
    ("headway_time", "desired time gap to the lead vehicle in seconds; default 1.5"),
    ("accel_max", "maximum acceleration in metres per second squared; default 5.0"),
    ("decel_max", "maximum deceleration in metres per second squared; default 3.0"),
    ("emergency_brake", "True to brake hard when a collision is imminent; default False"),
)


def system_prompt(variant: str, target_tokens: int, client: LlamaCppClient) -> str:
    """A PAR-style system prompt padded with driving guidance to about ``target_tokens``."""
    head = [
        f"# Task overview ({variant})",
        "You are the decision-making agent of a self-driving car in a simulated 2D top-down "
        "world. You choose parameters for a rule-based planner that then plans the trajectory. "
        "Keep the defaults unless a change is needed for safety.",
        "# Parameters",
        *(f"- {name}: {text}." for name, text in _PARAMETERS),
        "# Inputs",
        "Predicted scores of parameter sets (0 to 1, higher is safer), then the ego vehicle and "
        "other agents at t-2, t-1 and t: position (x, y) in metres in the ego frame, heading in "
        "radians, speed in metres per second, and lane id.",
        "# Output",
        "Reason briefly, then give one python code block that assigns every parameter.",
        "# Guidance",
    ]
    tips = [
        "Keep at least six metres to the vehicle in front.",
        "Stay close to the lane centreline unless an obstacle blocks the lane.",
        "Slow down before sharp turns and near crossings with pedestrians.",
        "Prefer the defaults when the predicted scores are already high.",
        "Do not propose manoeuvres that bring the ego car close to other vehicles.",
        "Brake early for stopped traffic and red traffic lights.",
    ]
    lines, i = list(head), 0
    while len(client.tokenize_chat([ChatMessage.system("\n".join(lines))])) < target_tokens:
        lines.append(f"{i + 1}. {tips[i % len(tips)]}")
        i += 1
    return "\n".join(lines)


def scene(seed: int, target_tokens: int, client: LlamaCppClient) -> str:
    """A scene description with random numbers, about ``target_tokens`` long."""
    rng = random.Random(seed)
    lines = ["Predicted scores: " + ", ".join(f"{rng.random():.2f}" for _ in range(6)),
             f"- Ego vehicle: position ([-13.3, 10.3], [-6.6, 5.3], [0.0, 0.0]), heading "
             f"(-0.62, -0.66, -0.68), speed (8.2, 8.7, {rng.uniform(5, 12):.1f}), lane 18553"]
    k = 0
    while len(client.tokenize_chat([ChatMessage.user("\n".join(lines))])) < target_tokens:
        k += 1
        x, y = rng.uniform(-60, 60), rng.uniform(-12, 12)
        lines.append(
            f"- Vehicle {k}: position ([{x:.1f}, {y:.1f}], [{x + 0.8:.1f}, {y:.1f}], "
            f"[{x + 1.6:.1f}, {y:.1f}]), heading ({rng.uniform(-3, 3):.2f}), speed "
            f"({rng.uniform(0, 15):.1f}), lane {rng.randint(18000, 19000)}"
        )
    return "\n".join(lines)


@dataclass(frozen=True, slots=True)
class Run:
    latency_s: float
    prompt_tokens: int
    completion_tokens: int
    evaluated_tokens: int
    sampled_tokens: int
    cpu_s: float


def timed(client: LlamaCppClient, system: str, user: str, params: SamplingParams,
          constraint: OutputConstraint | None) -> Run:
    before = client.prefix_stats["prompt_tokens_evaluated"]
    sampled = client.decode_stats["sampled"]
    cpu = time.process_time()
    (c,) = client.complete([ChatMessage.system(system), ChatMessage.user(user)], params,
                           constraint)
    return Run(c.latency_s, c.prompt_tokens, c.completion_tokens,
               client.prefix_stats["prompt_tokens_evaluated"] - before,
               client.decode_stats["sampled"] - sampled, time.process_time() - cpu)


@dataclass(frozen=True, slots=True)
class CpuSample:
    """Machine-wide CPU accounting (jiffies, from /proc/stat) and this process's CPU time."""

    busy: int
    steal: int
    total: int
    own_s: float
    wall_s: float


def cpu_sample() -> CpuSample | None:
    """A :class:`CpuSample`, or ``None`` off Linux."""
    try:
        fields = [int(v) for v in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    except (OSError, ValueError):
        return None
    idle = fields[3] + (fields[4] if len(fields) > 4 else 0)
    steal = fields[7] if len(fields) > 7 else 0
    total = sum(fields[:8])
    return CpuSample(total - idle - steal, steal, total, time.process_time(), time.monotonic())


def contention_report(a: CpuSample, b: CpuSample) -> str:
    """How much CPU other processes and the hypervisor took while we measured."""
    hz = os.sysconf("SC_CLK_TCK")
    wall = b.wall_s - a.wall_s
    others = max(0.0, (b.busy - a.busy) / hz - (b.own_s - a.own_s))
    steal = (b.steal - a.steal) / max(1, b.total - a.total)
    return (f"contention during the run: other processes used {others / wall:.2f} cores on "
            f"average, hypervisor steal {100 * steal:.0f}% of CPU time")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument("--threads", type=int, default=2, help="CPU threads (default 2)")
    ap.add_argument("--repeats", type=int, default=3, help="cached/restored repeats")
    ap.add_argument("--system-tokens", type=int, default=1100, help="fixed system prompt size")
    ap.add_argument("--scene-tokens", type=int, default=400, help="per-call scene size")
    ap.add_argument("--model-path", default=None, help="GGUF file (default: embedded SmolLM2)")
    ap.add_argument("--quantize", choices=QUANT_TYPES, default=None,
                    help="run a re-quantised copy (q4_0 is the fastest on CPUs)")
    args = ap.parse_args()
    if importlib.util.find_spec("llama_cpp") is None:
        print("skipped: llama_cpp is not installed (pip install 'llm-assist[local]')")
        return 0

    cpu0 = cpu_sample()
    client = LlamaCppClient(args.model_path, n_ctx=4096, n_threads=args.threads,
                            quantize=args.quantize, on_truncated="flag")
    print(f"model {client.model_id}, {args.threads} threads, load {client.load_time_s:.2f} s")
    grammar = par_reply_grammar(max_reason_chars=60, max_list_len=3)
    assert grammar.max_output_bytes is not None
    modes: list[tuple[str, SamplingParams, OutputConstraint | None]] = [
        ("free", SamplingParams(temperature=0.0, max_tokens=REPLY_TOKENS, timeout_s=900), None),
        ("PAR grammar", SamplingParams(temperature=0.0, max_tokens=grammar.max_output_bytes,
                                       timeout_s=900), grammar),
    ]
    rows: list[tuple[str, str, Run]] = []
    print(f"{'reply':<12} {'case':<9} {'latency_s':>9} {'prompt':>7} {'evaluated':>9} "
          f"{'reply_tok':>9} {'sampled':>7} {'cpu_s':>6}", flush=True)

    def record(name: str, case: str, run: Run) -> None:
        rows.append((name, case, run))
        print(f"{name:<12} {case:<9} {run.latency_s:>9.2f} {run.prompt_tokens:>7} "
              f"{run.evaluated_tokens:>9} {run.completion_tokens:>9} {run.sampled_tokens:>7} "
              f"{run.cpu_s:>6.2f}", flush=True)

    for m, (name, params, constraint) in enumerate(modes):
        main_sys = system_prompt(f"main {m}", args.system_tokens, client)
        other_sys = system_prompt(f"other {m}", args.system_tokens // 2, client)
        record(name, "first", timed(client, main_sys, scene(m, args.scene_tokens, client),
                                    params, constraint))
        for r in range(args.repeats):
            record(name, "cached", timed(client, main_sys,
                                         scene(100 + r, args.scene_tokens, client),
                                         params, constraint))
        for r in range(args.repeats):
            timed(client, other_sys, scene(200 + r, 50, client), params, constraint)
            record(name, "restored", timed(client, main_sys,
                                           scene(300 + r, args.scene_tokens, client),
                                           params, constraint))
    cpu1 = cpu_sample()

    for name, _, _ in modes:
        for case in ("first", "cached", "restored"):
            lat = [r.latency_s for n, c, r in rows if n == name and c == case]
            print(f"summary {name} {case}: median {statistics.median(lat):.2f} s "
                  f"(min {min(lat):.2f}, n={len(lat)})")
    med = statistics.median(r.latency_s for n, c, r in rows if n == "free" and c == "cached")
    verdict = "met" if med <= TARGET_CACHED_S else "NOT met"
    print(f"target: cached PAR-sized query <= {TARGET_CACHED_S:.1f} s -> {verdict} "
          f"(median {med:.2f} s, unconstrained)")
    if cpu0 is not None and cpu1 is not None:
        print(contention_report(cpu0, cpu1))
    client.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
