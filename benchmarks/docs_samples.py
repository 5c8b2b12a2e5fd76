"""Regenerate the sample output shown in docs/experiments.md, so the docs cannot drift.

    PYTHONPATH=src .venv/bin/python benchmarks/docs_samples.py [--write-doc docs/experiments.md]

Runs the README tour's small benchmark (``benchmark --config smoke --limit 1 --seeds 0``, the
scripted LLM: deterministic) in a temporary folder and prints its table; ``--write-doc``
replaces the block between ``<!-- sample:smoke:begin -->`` and ``<!-- sample:smoke:end -->``.
``tests/tour/test_readme_tour.py`` runs the same command and fails when the block differs.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

from docblock import write_block

SMOKE_ARGS = ["benchmark", "--config", "smoke", "--limit", "1", "--seeds", "0", "--workers",
              "1", "--no-progress"]
BEGIN, END = "<!-- sample:smoke:begin -->", "<!-- sample:smoke:end -->"


def table_lines(output: str) -> list[str]:
    """The Markdown table a piped ``benchmark`` prints (its title and ``|`` rows)."""
    return [ln for ln in output.splitlines() if ln.startswith("|") or ln.startswith("**")]


def main() -> int:
    from typer.testing import CliRunner

    from llm_assist.cli import app

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--write-doc", type=Path, default=None)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        res = CliRunner().invoke(app, [*SMOKE_ARGS, "--out", str(Path(tmp) / "smoke")])
    if res.exit_code != 0:
        print(res.output, file=sys.stderr)
        return 1
    lines = table_lines(res.output)
    text = "\n".join(lines[:1] + [""] + lines[1:]) + "\n"
    print(text)
    if args.write_doc is not None and not write_block(args.write_doc, "sample:smoke",
                                                      f"```\n{text}```\n"):
        print(f"error: {args.write_doc} has no {BEGIN} ... {END} block", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
