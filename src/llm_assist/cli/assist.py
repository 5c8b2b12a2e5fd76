"""``llm-assist assist ...``: inspect prompts, check replies, export reasoning logs.

* ``assist prompt par|unc``: print a system prompt (with the defaults that would be applied);
* ``assist parse par|unc FILE|-``: run the safe parser on a reply and print the result;
* ``assist reasoning HISTORY... [--out DIR]``: print (or write as JSONL) the LLM calls that a
  simulation history recorded.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

from llm_assist.core.jsonio import dumps, safe_file_name, to_json_data

__all__ = ["register"]

app = typer.Typer(name="assist", help="LLM-Assist planners: prompts, reply parsing, reasoning.",
                  no_args_is_help=True, add_completion=False)


def _variant(value: str) -> str:
    v = value.strip().lower()
    if v not in ("par", "unc"):
        raise typer.BadParameter("choose 'par' or 'unc'")
    return v


@app.command("prompt")
def prompt_cmd(
    variant: Annotated[str, typer.Argument(help="par or unc")],
    base_args: Annotated[str, typer.Option(help="pdm (PDM's defaults) or paper")] = "pdm",
    frame: Annotated[str, typer.Option(help="translated or ego_aligned")] = "translated",
    no_brake: Annotated[bool, typer.Option(help="PAR without LLM brake control")] = False,
    prompt_file: Annotated[Path | None, typer.Option(help="a user prompt file")] = None,
) -> None:
    """Print a rendered system prompt."""
    from llm_assist.planners.assist.params import PAPER_DEFAULTS
    from llm_assist.planners.assist.prompts import (
        PromptError,
        par_system_prompt,
        unc_system_prompt,
    )

    v = _variant(variant)
    try:
        if v == "unc":
            sp = unc_system_prompt(frame=frame, template=str(prompt_file) if prompt_file
                                   else "unc")
        else:
            if base_args == "paper":
                defaults = dict(PAPER_DEFAULTS)
            elif base_args == "pdm":
                from llm_assist.planners.assist.pdm_backend import params_to_args
                from llm_assist.planners.pdm import PDMParams

                defaults = params_to_args(PDMParams())
            else:
                raise typer.BadParameter("base-args must be 'pdm' or 'paper'")
            sp = par_system_prompt(defaults, frame=frame, include_brake=not no_brake,
                                   template=str(prompt_file) if prompt_file else "par")
    except PromptError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    typer.echo(sp.text)


@app.command("parse")
def parse_cmd(
    variant: Annotated[str, typer.Argument(help="par or unc")],
    reply: Annotated[str, typer.Argument(help="a file with the reply, or - for stdin")],
) -> None:
    """Parse a reply with the safe parser; exit code 1 if it is rejected."""
    from llm_assist.planners.assist.reply_par import parse_par_reply
    from llm_assist.planners.assist.reply_unc import parse_unc_reply

    v = _variant(variant)
    if reply == "-":
        text = sys.stdin.read()
    else:
        try:
            text = Path(reply).read_text(encoding="utf-8", errors="replace")
        except OSError as exc:
            typer.echo(f"error: cannot read {reply}: {exc}", err=True)
            raise typer.Exit(2) from None
    res = parse_par_reply(text) if v == "par" else parse_unc_reply(text)
    typer.echo(dumps(to_json_data(res.to_dict()), indent=2))
    if not res.ok:
        raise typer.Exit(1)


@app.command("reasoning")
def reasoning_cmd(
    histories: Annotated[list[Path], typer.Argument(help="simulation history files")],
    out: Annotated[Path | None, typer.Option(help="write <scenario>.jsonl files here")] = None,
) -> None:
    """Print the LLM calls recorded in histories, or write them as JSONL."""
    from llm_assist.planners.assist.reasoning_log import (
        reasoning_by_step,
        records_from_reports,
        write_jsonl,
    )
    from llm_assist.sim.history import load_history

    for path in histories:
        try:
            history = load_history(path)
        except Exception as exc:  # a bad file is reported, the rest continue
            typer.echo(f"error: {path}: {exc}", err=True)
            continue
        records = records_from_reports(history.planner_reports)
        if out is not None:
            target = write_jsonl(records, out / f"{safe_file_name(history.scenario_token)}.jsonl")
            typer.echo(f"{path}: {len(records)} LLM calls -> {target}")
            continue
        typer.echo(f"# {path} ({history.planner_name}, {len(records)} LLM calls)")
        for step, text in reasoning_by_step(history, max_chars=2000).items():
            typer.echo(f"[sample {step}] {text}")


def register(root: typer.Typer) -> None:
    """Mount the ``assist`` commands on the root CLI."""
    root.add_typer(app, name="assist")
