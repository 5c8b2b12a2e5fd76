"""Latency of real PAR queries with the embedded model (SmolLM2-135M, in-process llama.cpp).

The prompts are the ``embedded`` preset's: the compact PAR system prompt and the compact scene
of real built-in scenes (hard and Val14 types, step 20, seed 100), exactly as the planner sends
them, with the PAR reply grammar. Per scene:

* ``tokens``: prompt tokens (system + scene, the model's chat template);
* ``first``: the first query of a process (the system prompt is evaluated too);
* ``cached``: a query whose system prompt's KV state is restored (only the scene is evaluated);

each with wall and CPU time. ``--sweep`` also measures prompt evaluation speed (tokens/s, one
generated token) for thread counts, batch sizes and the q8_0 / q4_0 conversions against the
wheel's Q4_1 file. On a machine shared with busy processes wall times inflate (llama.cpp's
threads spin and stall when they lose their core); the CPU time and the load are printed.

``--models base,taught,taught+q4_0`` times several model variants in one run (the raw model,
the shipped adapter, converted weights), so their ratios are measured under the same load.

``--planner unc`` times the compact UNC prompt and its waypoint grammar instead.

Run: ``python benchmarks/bench_llm_latency.py [--threads 1] [--planner par|unc]
[--models base] [--sweep] [--markdown]``.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import sys
import time
from collections.abc import Sequence

from llm_assist.llm import ChatMessage, LlamaCppClient, SamplingParams
from llm_assist.planners.assist.compact import describe_compact, format_compact
from llm_assist.planners.assist.config import AssistConfig
from llm_assist.planners.assist.par import LLMAssistPAR
from llm_assist.planners.assist.pdm_backend import PDMClosedBackend
from llm_assist.planners.assist.prompts import par_system_prompt, unc_system_prompt
from llm_assist.planners.assist.unc import LLMAssistUNC
from llm_assist.scenarios.builtin.suite import generate_scenario
from llm_assist.sim.planner import BUFFER_SIZE, PlannerInitialization, PlannerInput

SCENES = ("hard_cones_intruding_lane", "hard_stopped_vehicle_blocking_lane",
          "hard_sharp_turn_too_fast", "following_lane_with_lead", "starting_left_turn")
TARGET_PAR_S = 2.0
TARGET_UNC_S = 3.0


def _input(sc, iteration: int) -> PlannerInput:  # type: ignore[no-untyped-def]
    import numpy as np

    from llm_assist.core.indices import TrafficLightStatus

    now = sc.index(iteration)
    idx = np.arange(max(0, now - BUFFER_SIZE + 1), now + 1)
    lights = {cid: TrafficLightStatus(int(s)) for cid, s in
              zip(sc.traffic_lights.connector_ids, sc.traffic_lights.status[now], strict=True)
              if s != TrafficLightStatus.UNKNOWN}
    return PlannerInput(iteration, sc.time_us[idx], sc.ego_states[idx],
                        tuple(sc.tracks.observation(int(i)) for i in idx), lights)


def real_prompts(seed: int = 100, step: int = 20, planner: str = "par"
                 ) -> list[tuple[str, list[ChatMessage]]]:
    """The embedded preset's PAR (or UNC) messages for each scene in :data:`SCENES`."""
    cfg = AssistConfig.preset("embedded")
    pdm = PDMClosedBackend()
    system = (unc_system_prompt(template="unc_compact") if planner == "unc" else
              par_system_prompt(dict(pdm.default_args), template="par_compact",
                                include_brake=cfg.llm_controls_brake))
    out = []
    for stype in SCENES:
        sc = generate_scenario(stype, 0, seed=seed)
        pdm.initialize(PlannerInitialization(sc.map, sc.route_roadblock_ids, sc.mission_goal), sc)
        pi = _input(sc, step)
        text = format_compact(describe_compact(pi, sc.map, sc.route_roadblock_ids, pdm.plan(pi)))
        out.append((stype, [ChatMessage.system(system.text), ChatMessage.user(text)]))
    return out


def _timed(client: LlamaCppClient, messages: Sequence[ChatMessage], constraint, max_tokens: int
           ) -> tuple[float, float, int, int]:  # type: ignore[no-untyped-def]
    p = SamplingParams(temperature=1.0, max_tokens=max_tokens, seed=0, timeout_s=600.0)
    c0, w0 = time.process_time(), time.perf_counter()
    comp = client.complete(list(messages), p, constraint)[0]
    return time.perf_counter() - w0, time.process_time() - c0, comp.prompt_tokens, \
        comp.completion_tokens


def queries(threads: int, quantize: str | None = None, taught: bool = False,
            planner: str = "par", batch: int = 512) -> list[dict[str, object]]:
    """First and cached latency of every real prompt (one client, as in a simulation).

    ``quantize`` converts the weights (``q4_0`` / ``q8_0``); ``taught`` loads the shipped LoRA
    adapter (the ``embedded`` preset; ``embedded-base`` is the raw model), whose replies are
    shorter than the raw model's.
    """
    from llm_assist.llm.adapters import TAUGHT, resolve_adapter

    kind = LLMAssistUNC if planner == "unc" else LLMAssistPAR  # their own reply grammars
    constraint = kind(None, AssistConfig.preset("embedded"), pdm=PDMClosedBackend()).constraint()
    client = LlamaCppClient(n_threads=threads, n_batch=batch, n_ctx=2048, on_truncated="flag",
                            quantize=quantize,  # type: ignore[arg-type]
                            adapter_path=resolve_adapter(TAUGHT) if taught else None)
    rows = []
    try:
        prompts = real_prompts(planner=planner)
        # The first scene is asked again last, so that its cached query, like every other,
        # shares only the system prompt with the query before it.
        for i, (stype, msgs) in enumerate([*prompts, prompts[0]]):
            if i == 0:
                wall, cpu, ntok, gen = _timed(client, msgs, constraint, 96)
                rows.append({"scene": stype, "kind": "first", "tokens": ntok, "reply": gen,
                             "wall_s": wall, "cpu_s": cpu})
                continue
            wall, cpu, ntok, gen = _timed(client, msgs, constraint, 96)
            rows.append({"scene": stype, "kind": "cached", "tokens": ntok, "reply": gen,
                         "wall_s": wall, "cpu_s": cpu})
    finally:
        client.close()
    return rows


def sweep() -> list[dict[str, object]]:
    """Prompt evaluation speed by threads, batch size and quantisation (no KV reuse)."""
    _, msgs = real_prompts()[0]

    def fresh(tag: str) -> list[ChatMessage]:
        # A different first line: no KV prefix is shared with the previous call.
        return [ChatMessage.system(f"Run {tag}.\n" + msgs[0].content), msgs[1]]

    rows = []
    grid = ((None, 1, 512), (None, 2, 512), (None, 1, 64), ("q8_0", 1, 512), ("q4_0", 1, 512))
    for quant, threads, batch in grid:
        client = LlamaCppClient(n_threads=threads, n_batch=batch, n_ctx=2048,
                                cache_system_prompt=False, quantize=quant,  # type: ignore[arg-type]
                                on_truncated="flag")
        try:
            _timed(client, fresh("a"), None, 1)  # warm-up (pages, first kernels)
            wall, cpu, ntok, _ = _timed(client, fresh("b"), None, 1)
        finally:
            client.close()
        rows.append({"quant": quant or "q4_1 (wheel)", "threads": threads, "batch": batch,
                     "tokens": ntok, "wall_s": wall, "cpu_s": cpu, "tok_per_s": ntok / wall,
                     "tok_per_cpu_s": ntok / cpu})
    return rows


def _variant(spec: str) -> tuple[str, str | None, bool]:
    """``base`` / ``taught`` with an optional ``+q4_0`` / ``+q8_0``: (name, quantize, taught)."""
    name = spec.strip()
    model, _, quant = name.partition("+")
    if model not in ("base", "taught") or quant not in ("", "q4_0", "q8_0"):
        raise SystemExit(f"unknown model variant {name!r} (base|taught, optionally +q4_0|+q8_0)")
    return name, quant or None, model == "taught"


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--sweep", action="store_true", help="also measure prefill knobs")
    ap.add_argument("--batch", type=int, default=512, help="llama.cpp n_batch of the queries")
    ap.add_argument("--planner", choices=("par", "unc"), default="par",
                    help="whose prompts and reply grammar to time (UNC target: 3 s)")
    ap.add_argument("--models", default="base",
                    help="comma-separated model variants to time in this run: base, taught "
                         "(the shipped adapter), each optionally +q4_0 or +q8_0, e.g. "
                         "'base,taught,taught+q4_0'")
    ap.add_argument("--markdown", action="store_true", help="print Markdown tables")
    args = ap.parse_args(argv)
    if importlib.util.find_spec("llama_cpp") is None:
        print("llama_cpp is not installed (pip install 'llm-assist[local]'); nothing to measure")
        return 0
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores; "
          f"{args.threads} llama.cpp thread(s)")
    variants = [_variant(v) for v in args.models.split(",") if v.strip()]
    bar = "| " if args.markdown else ""
    print(f"{bar}model | scene | query | prompt tokens | reply tokens | wall s | CPU s")
    if args.markdown:
        print("|---|---|---|---|---|---|---|")
    summary = []
    for name, quant, taught in variants:
        rows = queries(args.threads, quant, taught, args.planner, args.batch)
        for r in rows:
            print(f"{bar}{name} | {r['scene']} | {r['kind']} | {r['tokens']} | {r['reply']} | "
                  f"{r['wall_s']:.2f} | {r['cpu_s']:.2f}" + (" |" if args.markdown else ""))
        cached = [r for r in rows if r["kind"] == "cached"]
        summary.append((name, max(float(r["wall_s"]) for r in cached),  # type: ignore[arg-type]
                        max(float(r["cpu_s"]) for r in cached)))  # type: ignore[arg-type]
    print()
    target = TARGET_UNC_S if args.planner == "unc" else TARGET_PAR_S
    for name, wall, cpu in summary:
        verdict = "meets" if wall <= target else "misses"
        print(f"{name}: slowest cached {args.planner.upper()} query {wall:.2f} s wall, "
              f"{cpu:.2f} s CPU ({verdict} the {target:.0f} s target at this load)")
    if args.sweep:
        print()
        print(f"{bar}weights | threads | n_batch | prompt tokens | wall s | CPU s | tokens/s | "
              "tokens/CPU s")
        if args.markdown:
            print("|---|---|---|---|---|---|---|---|")
        for r in sweep():
            print(f"{bar}{r['quant']} | {r['threads']} | {r['batch']} | {r['tokens']} | "
                  f"{r['wall_s']:.2f} | {r['cpu_s']:.2f} | {r['tok_per_s']:.0f} | "
                  f"{r['tok_per_cpu_s']:.0f}" + (" |" if args.markdown else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
