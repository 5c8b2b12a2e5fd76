"""The rich console every command prints through.

On a terminal it is rich's own. Piped or logged output (not a terminal) gets an unbounded width,
so tables keep whole headers and numbers instead of being cut to 80 columns ("Scen…", "100.…");
rich sizes a table to its content, so nothing is padded.
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Callable, Iterator

from rich.console import Console

__all__ = ["NON_TTY_WIDTH", "console", "item_progress"]

NON_TTY_WIDTH = 10_000
"""Columns of a console whose stream is not a terminal (wide enough for any table)."""


def console(*, stderr: bool = False) -> Console:
    """A console on stdout (or stderr) sized for where it writes."""
    stream = sys.stderr if stderr else sys.stdout
    isatty = getattr(stream, "isatty", None)
    tty = bool(isatty()) if callable(isatty) else False
    return Console(stderr=stderr, width=None if tty else NON_TTY_WIDTH)


@contextlib.contextmanager
def item_progress(total: int, description: str) -> Iterator[Callable[[str], None]]:
    """Progress of ``total`` items of long work; yields ``done(label)`` to call per item.

    A rich bar with elapsed time on a terminal; one line per item (``description i/n label``)
    when the output is piped or logged, so a log shows the work moving too.
    """
    out = console()
    if out.is_terminal:
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                      TimeElapsedColumn(), TimeRemainingColumn(), console=out) as bar:
            task = bar.add_task(description, total=total)
            yield lambda _label: bar.advance(task)
        return
    count = 0

    def done(label: str) -> None:
        nonlocal count
        count += 1
        out.print(f"{description} {count}/{total} {label}", markup=False, highlight=False)

    yield done
