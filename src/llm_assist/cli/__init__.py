"""The ``llm-assist`` command line (typer).

The CLI is the top layer: every typer command lives in this package (one module per topic, each
with a ``register(app)``), and the layers below never import it. Command modules import their
heavy dependencies inside the commands, so importing the CLI stays cheap and one broken optional
backend cannot take the whole CLI down.
"""

from __future__ import annotations

import importlib

import typer

app = typer.Typer(
    name="llm-assist",
    help="LLM-Assist planning and nuPlan-style closed-loop evaluation.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_show_locals=False,
    # Help texts are plain text: "[m]", "[s]" are units, not rich markup to be swallowed.
    rich_markup_mode=None,
)

_COMMAND_MODULES = (
    "llm_assist.cli.scenarios",
    "llm_assist.cli.sim",
    "llm_assist.cli.metrics",
    "llm_assist.cli.llm",
    "llm_assist.cli.assist",
    "llm_assist.cli.experiments",
    "llm_assist.cli.demo",
)
"""The command modules, in the order their commands appear in ``--help``."""


def _mount(root: typer.Typer) -> None:
    for name in _COMMAND_MODULES:
        importlib.import_module(name).register(root)


_mount(app)


def main() -> None:
    """Console-script entry point."""
    app()
