"""Test14-hard-style subsets: the N scenarios a planner scored lowest on in a results folder.

A scenario's score is the planner's mean over the run's rows for it (both challenges and all
seeds unless a mode is given); a row that failed (error, timeout, crash) counts as 0, since a
planner that cannot finish a scenario found it hard. Ties break by token, so the subset is
deterministic. The files are copied from where the run found them, or looked up by token in a
scenario folder when they have moved.
"""

from __future__ import annotations

import shutil
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from llm_assist.core.jsonio import to_json_data, write_json
from llm_assist.experiments.rows import ScenarioRow
from llm_assist.world.files import SUFFIX, scenario_files

__all__ = ["SELECTION_FILE", "Selected", "SelectionError", "hardest", "write_selection"]

SELECTION_FILE = "SELECTION.json"


class SelectionError(ValueError):
    """Nothing to select from (unknown planner, mode without rows, missing files)."""


@dataclass(frozen=True, slots=True)
class Selected:
    """One chosen scenario: its token, type, mean score and the file it came from."""

    token: str
    scenario_type: str
    score: float
    path: str


def hardest(rows: Sequence[ScenarioRow], planner: str, n: int, *, mode: str | None = None
            ) -> list[Selected]:
    """The ``n`` lowest-scoring scenarios of ``planner`` (its label or registry name).

    Raises:
        SelectionError: ``n`` < 1, or no rows of that planner (and mode).
    """
    if n < 1:
        raise SelectionError("--hardest must be at least 1")
    mine = [r for r in rows if planner in (r.planner, r.planner_name)
            and (mode is None or r.mode == mode)]
    if not mine:
        known = sorted({r.planner for r in rows} | {r.planner_name for r in rows})
        where = f" in mode {mode!r}" if mode else ""
        raise SelectionError(f"no rows of planner {planner!r}{where}; the run has: "
                             f"{', '.join(known) or 'no rows at all'}")
    scores: dict[str, list[float]] = defaultdict(list)
    info: dict[str, ScenarioRow] = {}
    for r in mine:
        scores[r.scenario_token].append(float(r.score) if r.ok and r.score is not None else 0.0)
        info.setdefault(r.scenario_token, r)
    ranked = sorted(scores, key=lambda t: (sum(scores[t]) / len(scores[t]), t))
    return [Selected(t, info[t].scenario_type, sum(scores[t]) / len(scores[t]),
                     info[t].scenario_path) for t in ranked[:n]]


def write_selection(chosen: Sequence[Selected], out: str | Path, *,
                    scenarios: str | Path | None = None, planner: str = "",
                    run: str = "") -> list[Path]:
    """Copy the chosen scenario files into ``out`` and list them in ``SELECTION.json``.

    Args:
        chosen: From :func:`hardest`.
        out: Folder to write (created).
        scenarios: A folder to look files up by token where the run's path is gone.
        planner: Recorded in the listing.
        run: Recorded in the listing.

    Raises:
        SelectionError: A file is found neither at the run's path nor in ``scenarios``.
    """
    by_token: dict[str, Path] = {}
    if scenarios is not None:
        by_token = {f.name[: -len(SUFFIX)]: f for f in scenario_files(Path(scenarios))}
    dest = Path(out)
    dest.mkdir(parents=True, exist_ok=True)
    written = []
    missing = []
    for c in chosen:
        src = Path(c.path) if c.path else None
        if src is None or not src.is_file():
            src = by_token.get(c.token)
        if src is None:
            missing.append(c.token)
            continue
        target = dest / f"{c.token}{SUFFIX}"
        shutil.copyfile(src, target)
        written.append(target)
    if missing:
        hint = "" if scenarios is not None else " (give --scenarios FOLDER where they are now)"
        raise SelectionError(f"scenario files not found for {', '.join(missing[:5])}"
                             f"{' ...' if len(missing) > 5 else ''}{hint}")
    listing = {"planner": planner, "run": run, "count": len(chosen),
               "scenarios": [{"token": c.token, "type": c.scenario_type,
                              "score": round(c.score, 6)} for c in chosen]}
    write_json(dest / SELECTION_FILE, to_json_data(listing), indent=2)
    return written
