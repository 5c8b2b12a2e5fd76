"""``llm-assist llm ...``: a typer sub-app the main CLI mounts with ``add_typer(app, name="llm")``."""

from __future__ import annotations

import typer

from llm_assist.core.jsonio import dumps, to_json_data
from llm_assist.llm.config import PRESETS, LLMConfig, make_client
from llm_assist.llm.errors import LLMError
from llm_assist.llm.grammars import par_reply_grammar, unc_waypoints_grammar
from llm_assist.llm.types import ChatMessage, OutputConstraint, SamplingParams

__all__ = ["app"]

app = typer.Typer(help="LLM backends: check connectivity and latency.", no_args_is_help=True)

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


def register(root: typer.Typer) -> None:
    """Add the ``llm`` command group to the root CLI."""
    root.add_typer(app, name="llm")
