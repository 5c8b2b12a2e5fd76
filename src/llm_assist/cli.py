"""The ``llm-assist`` command line (typer).

Each package contributes its commands through ``<package>.cli.register(app)``; this module only
mounts them, so importing the CLI stays cheap and one broken optional backend cannot take the
whole CLI down.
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
)

_COMMAND_MODULES = (
    "llm_assist.scenarios.cli",
    "llm_assist.sim.cli",
    "llm_assist.metrics.cli",
    "llm_assist.llm.cli",
    "llm_assist.planners.assist.cli",
    "llm_assist.experiments.cli",
    "llm_assist.viz.cli",
    "llm_assist.demo",
)


def _mount(root: typer.Typer) -> None:
    for name in _COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name == name:  # that package has no commands (yet)
                continue
            raise
        register = getattr(module, "register", None)
        if register is not None:
            register(root)
        elif isinstance(getattr(module, "app", None), typer.Typer):
            root.add_typer(module.app, name=name.split(".")[-2])


_mount(app)


def main() -> None:
    """Console-script entry point."""
    app()


if __name__ == "__main__":
    main()
