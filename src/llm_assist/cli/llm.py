"""``llm-assist llm ...``: a typer sub-app the main CLI mounts with ``add_typer(app, name="llm")``."""

from __future__ import annotations

import typer

from llm_assist.core.jsonio import dumps, to_json_data
from llm_assist.llm.config import PRESETS, LLMConfig, make_client
from llm_assist.llm.errors import LLMError
from llm_assist.llm.grammars import par_reply_grammar, unc_waypoints_grammar
from llm_assist.llm.types import ChatMessage, OutputConstraint, SamplingParams

__all__ = ["app"]

app = typer.Typer(help="LLM backends: check connectivity and latency; teach the embedded model.",
                  no_args_is_help=True)

_DEFAULT_PROMPT = "In one short sentence: what should a car do at a red traffic light?"


@app.callback()
def _group() -> None:
    """LLM backend utilities."""  # a callback keeps `llm` a group even with one command


def _constraint(name: str) -> OutputConstraint | None:
    if name == "none":
        return None
    if name == "par":
        return par_reply_grammar(max_reason_chars=120, max_list_len=3)
    if name == "unc":
        return unc_waypoints_grammar(max_reason_chars=80)
    raise typer.BadParameter("use none, par or unc", param_hint="--grammar")


@app.command()
def check(
    backend: str = typer.Option("embedded", "--backend", "-b",
                                help=f"Preset: {', '.join(sorted(PRESETS))}."),
    model: str | None = typer.Option(None, "--model", help="Model name (or GGUF id)."),
    base_url: str | None = typer.Option(None, "--base-url", help="API root, e.g. .../v1."),
    model_path: str | None = typer.Option(None, "--model-path", help="Local GGUF file."),
    threads: int | None = typer.Option(None, "--threads", min=1,
                                       help="CPU threads of an in-process model."),
    api_key_env: str | None = typer.Option(None, "--api-key-env",
                                           help="Name of the env var holding the API key."),
    prompt: str = typer.Option(_DEFAULT_PROMPT, "--prompt", help="User message to send."),
    grammar: str = typer.Option("none", "--grammar", help="Constrain the reply: none, par, unc."),
    max_tokens: int = typer.Option(64, "--max-tokens", min=1),
    temperature: float = typer.Option(0.0, "--temperature", min=0.0),
    timeout_s: float = typer.Option(60.0, "--timeout", min=0.1, help="Seconds per attempt."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """Send one test prompt and print the reply, latency and token counts."""
    # A check should show a reply cut at --max-tokens, not fail on it.
    overrides: dict[str, object] = {"on_truncated": "flag"}
    if model is not None:
        overrides["model"] = model
    if base_url is not None:
        overrides["base_url"] = base_url
    if model_path is not None:
        overrides["model_path"] = model_path
    if api_key_env is not None:
        overrides["api_key_env"] = api_key_env
    if threads is not None:
        overrides["n_threads"] = threads
    constraint = _constraint(grammar)
    if constraint is not None and constraint.max_output_bytes is not None:
        max_tokens = max(max_tokens, constraint.max_output_bytes)
    try:
        config = LLMConfig.preset(backend, **overrides)
        client = make_client(config)
        params = SamplingParams(temperature=temperature, max_tokens=max_tokens,
                                timeout_s=timeout_s)
        messages = [ChatMessage.system("You are a concise driving assistant."),
                    ChatMessage.user(prompt)]
        (reply,) = client.complete(messages, params, constraint)
    except LLMError as exc:
        typer.echo(f"error: {type(exc).__name__}: {exc}", err=True)
        raise typer.Exit(1) from exc
    if as_json:
        typer.echo(dumps(to_json_data({"backend": backend, **reply.to_dict()})))
        return
    typer.echo(f"backend:   {backend} ({reply.model_id})")
    typer.echo(f"latency:   {reply.latency_s:.3f} s")
    typer.echo(f"tokens:    prompt {reply.prompt_tokens}, completion {reply.completion_tokens}")
    typer.echo(f"finish:    {reply.finish_reason}")
    typer.echo(f"reply:\n{reply.text}")


@app.command()
def dataset(
    out: str = typer.Option(..., "--out", "-o", help="Dataset JSONL (appended; resumes)."),
    groups: str = typer.Option("hard:0-19,val14:0-4", "--groups",
                               help="GROUP:SEEDS,... with GROUP hard, val14 or interplan and "
                                    "SEEDS a training range below 100."),
    per_type: int = typer.Option(1, "--per-type", min=1, help="Scenarios per type and seed."),
    types: str = typer.Option("", "--types", help="Comma-separated subset of the groups' types."),
    modes: str = typer.Option("nonreactive", "--modes", help="nonreactive, reactive or both."),
    workers: int = typer.Option(2, "--workers", "-j", min=1, help="Parallel processes."),
    min_gain: float = typer.Option(0.0, "--min-gain", min=0.0, max=1.0,
                                   help="Label a change only if it beats PDM's own parameters "
                                        "by more than this (scenario score)."),
    ties: str = typer.Option("keep", "--ties",
                             help="Where PDM's own parameters tie the best: keep (label them) "
                                  "or used (the tied change PDM's scorer drove most)."),
    openai_out: str | None = typer.Option(None, "--openai",
                                          help="Also write OpenAI chat fine-tuning JSONL."),
) -> None:
    """Label PAR queries closed loop with PDM's parameter menu (the distillation dataset)."""
    from llm_assist.distill import dataset as ds
    from llm_assist.distill.label import TIE_RULES

    if ties not in TIE_RULES:
        raise typer.BadParameter(f"use one of {list(TIE_RULES)}", param_hint="--ties")
    known = ds.type_groups()
    jobs = []
    wanted = {t.strip() for t in types.split(",") if t.strip()}
    try:
        for part in groups.split(","):
            name, _, seeds = part.strip().partition(":")
            if name not in known or not seeds:
                raise typer.BadParameter(f"{part!r}: use GROUP:FIRST-LAST with GROUP one of "
                                         f"{sorted(known)}", param_hint="--groups")
            suite, group_types = known[name]
            mode_list = ["nonreactive", "reactive"] if modes == "both" else [modes]
            if not set(mode_list) <= {"nonreactive", "reactive"}:
                raise typer.BadParameter("use nonreactive, reactive or both",
                                         param_hint="--modes")
            chosen = [t for t in group_types if not wanted or t in wanted]
            try:
                seed_list = ds.seed_range(seeds)
            except ValueError:
                raise typer.BadParameter("use FIRST-LAST, e.g. 0-19",
                                         param_hint="--groups") from None
            jobs += ds.label_jobs([(suite, chosen)], seed_list, per_type, mode_list)
    except ds.DatasetError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from exc
    if not jobs:
        typer.echo(f"error: no scenario type matches --types {types!r}", err=True)
        raise typer.Exit(2)

    def progress(label: object, n: int, total: int) -> None:
        from llm_assist.distill.label import ScenarioLabel

        assert isinstance(label, ScenarioLabel)
        scores = " ".join(f"{c.name}={c.score:.2f}" for c in label.candidates)
        typer.echo(f"[{n}/{total}] {label.job.key}: {label.best} ({len(label.prompts)} "
                   f"queries) {scores}")

    counts = ds.build_dataset(out, jobs, workers=workers, progress=progress, min_gain=min_gain,
                              ties=ties)
    typer.echo(f"{counts['scenarios']} scenarios labelled ({counts['skipped']} already done), "
               f"{counts['rows']} rows written to {out}")
    if openai_out:
        ds.to_openai(ds.load_rows(out), openai_out)
        typer.echo(f"OpenAI fine-tuning format: {openai_out}")


@app.command()
def finetune(
    data: str = typer.Option(..., "--data", help="Dataset JSONL from `llm dataset`."),
    out: str = typer.Option(..., "--out", "-o", help="Adapter file to write (.gguf)."),
    epochs: int = typer.Option(4, "--epochs", min=1, max=100),
    rank: int = typer.Option(8, "--rank", min=1, max=64),
    adapt_blocks: int = typer.Option(4, "--adapt-blocks", min=1, max=64,
                                     help="How many of the last blocks get LoRA."),
    lr: float = typer.Option(1e-3, "--lr", min=1e-6, max=0.5),
    seed: int = typer.Option(0, "--seed"),
    threads: int | None = typer.Option(None, "--threads", min=1,
                                       help="llama.cpp threads of the validation run."),
    drop_ties: bool = typer.Option(False, "--drop-ties/--keep-ties",
                                   help="Leave out scenarios where every menu item scored the "
                                        "same below 1 (labelled keep by the tie rule)."),
    mirror: bool = typer.Option(False, "--mirror/--no-mirror",
                                help="Also train on every row's mirror image (left and right "
                                     "exchanged, the label mirrored)."),
    block_weight: float = typer.Option(1.0, "--block-weight", min=1.0, max=100.0,
                                       help="Loss weight of the python block's tokens against "
                                            "the rationale's."),
) -> None:
    """LoRA-train the embedded model on a dataset (CPU, extra `train`) and export GGUF."""
    try:
        from llm_assist.distill.dataset import DatasetError
        from llm_assist.distill.finetune import finetune as run
        from llm_assist.distill.train import TrainConfig
    except ImportError as exc:  # pragma: no cover - depends on the install
        typer.echo(f"error: {exc}; install the `train` extra", err=True)
        raise typer.Exit(1) from exc
    try:
        cfg = TrainConfig(rank=rank, epochs=epochs, adapt_blocks=adapt_blocks, lr=lr, seed=seed,
                          drop_ties=drop_ties, mirror=mirror,
                          block_weight=block_weight)
        report = run(data, out, cfg, n_threads=threads, log=typer.echo)
    except (DatasetError, ValueError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from exc
    val = report.manifest_data["validation"]
    typer.echo(f"adapter: {report.adapter}\nmanifest: {report.manifest}\n"
               f"loss curve: {report.loss_png}")
    for name in ("base", "taught"):
        v = val.get(name) or {}
        if v:
            typer.echo(f"{name:6s}: parsed {v['parsed']:.0%}, non-empty {v['non_empty']:.0%}, "
                       f"label match {v['label_match']:.0%} on {v['rows']} validation prompts")


def register(root: typer.Typer) -> None:
    """Add the ``llm`` command group to the root CLI."""
    root.add_typer(app, name="llm")
