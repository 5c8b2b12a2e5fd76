"""The ``llm-assist`` command line (typer); sub-commands live next to their packages."""

from __future__ import annotations

import typer

app = typer.Typer(
    name="llm-assist",
    help="LLM-Assist planning and nuPlan-style closed-loop evaluation.",
    no_args_is_help=True,
    add_completion=False,
)


def main() -> None:
    """Console-script entry point."""
    app()


if __name__ == "__main__":
    main()
