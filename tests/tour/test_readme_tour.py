"""The README's CLI tour, walked in order in a temporary folder (small sizes).

Every ``llm-assist`` line of the README's tour must have an entry here (a README change that
adds a command fails this test until the tour covers it); each entry runs the same command with
small sizes and checks its exit code, its output files and that piped output keeps whole
tables.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from typer.testing import CliRunner

from llm_assist.cli import app
from llm_assist.experiments.store import ResultsStore

ROOT = Path(__file__).resolve().parents[2]
TWO_TYPES = "stopping_with_lead,starting_left_turn"


def tour_lines() -> list[str]:
    """The ``llm-assist ...`` commands of the README's "CLI tour" block, comments dropped."""
    text = (ROOT / "README.md").read_text()
    block = text.split("## CLI tour", 1)[1].split("```bash", 1)[1].split("```", 1)[0]
    return [line.split("#", 1)[0].strip() for line in block.splitlines()
            if line.strip().startswith("llm-assist")]


# README line prefix -> the small-size arguments run in its place (None: not run here, why).
TOUR: dict[str, list[str] | str] = {
    "llm-assist scenarios list": ["scenarios", "list"],
    "llm-assist scenarios generate --per-type 20 --out scn/":
        ["scenarios", "generate", "--per-type", "1", "--types", TWO_TYPES, "--no-hard",
         "--out", "scn"],
    "llm-assist scenarios show hard_cones_intruding_lane-0-000 --out cones.png":
        ["scenarios", "show", "hard_cones_intruding_lane-0-000", "--out", "cones.png"],
    "llm-assist scenarios import": "needs real logs (tests/importers runs it on fixtures)",
    "llm-assist simulate --planner pdm_closed --scenarios builtin":
        ["simulate", "--planner", "pdm_closed", "--scenarios", "builtin", "--mode",
         "nonreactive", "--limit", "3", "--out", "runs/pdm"],
    "llm-assist evaluate runs/pdm --out runs/pdm/eval": ["evaluate", "runs/pdm", "--out",
                                                         "runs/pdm/eval"],
    "llm-assist scenarios generate --per-type 1 --out scn1/":
        ["scenarios", "generate", "--per-type", "1", "--types", TWO_TYPES, "--no-hard",
         "--out", "scn1"],
    "llm-assist simulate --planner pdm_closed --scenarios scn1/":
        ["simulate", "--planner", "pdm_closed", "--scenarios", "scn1", "--mode", "reactive",
         "--out", "runs/pdm_r"],
    "llm-assist evaluate runs/pdm_r --scenarios scn1/":
        ["evaluate", "runs/pdm_r", "--scenarios", "scn1", "--out", "runs/pdm_r/eval"],
    "llm-assist render runs/pdm/<token>.hist.npz":
        ["render", "<token>", "--out", "replay.gif", "--every", "15", "--dpi", "30"],
    "llm-assist llm check": ["llm", "check", "--backend", "scripted"],
    # A scenario where the trigger never fires: labelled with one simulation.
    "llm-assist llm dataset --out train.jsonl":
        ["llm", "dataset", "--out", "train.jsonl", "--groups", "hard:9-9", "--types",
         "hard_lane_end_early_merge", "--workers", "1"],
    "llm-assist llm finetune": "minutes of training (tests/distill trains a 3-block slice)",
    "llm-assist benchmark --list": ["benchmark", "--list"],
    # The small stand-in for `main` is the docs' sample run (benchmarks/docs_samples.py).
    "llm-assist benchmark --config main --out runs/main":
        ["benchmark", "--config", "smoke", "--limit", "1", "--seeds", "0", "--workers", "1",
         "--no-progress", "--out", "runs/main"],
    "llm-assist report runs/main --out runs/main/report":
        ["report", "runs/main", "--out", "runs/main/report", "--no-animations"],
    "llm-assist demo": "the embedded model (`make demo` runs it)",
}


def _entry(line: str) -> str:
    keys = [k for k in TOUR if line.startswith(k)]
    assert len(keys) == 1, f"README tour line {line!r} has {len(keys)} entries in TOUR"
    return keys[0]


def test_every_readme_tour_line_has_an_entry() -> None:
    lines = tour_lines()
    assert len(lines) >= 10
    assert sorted(_entry(line) for line in lines) == sorted(TOUR)


def _whole_tables(output: str) -> None:
    """Piped output (CliRunner is not a terminal) keeps every header and number whole."""
    assert "…" not in output, output


@pytest.mark.slow
def test_the_readme_cli_tour(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("LLM_ASSIST_CACHE", str(tmp_path / "cache"))
    runner = CliRunner()
    outputs: dict[str, str] = {}
    for line in tour_lines():
        args = TOUR[_entry(line)]
        if isinstance(args, str):
            continue
        if args[0] == "render":
            token = sorted(Path("runs/pdm").glob("*.hist.npz"))[0]
            args = ["render", str(token), *args[2:]]
        res = runner.invoke(app, args)
        assert res.exit_code == 0, f"{line}\n{res.output}"
        _whole_tables(res.output)
        outputs[_entry(line)] = res.output

    assert len(list(Path("scn").glob("*.scn.npz"))) == 2
    assert Path("cones.png").stat().st_size > 10_000
    pdm = sorted(p.name for p in Path("runs/pdm").glob("*.hist.npz"))
    assert len(pdm) == 3 and len({re.sub(r"-0-\d+\.hist\.npz$", "", p) for p in pdm}) == 3
    assert "wall [s]" in outputs["llm-assist simulate --planner pdm_closed --scenarios builtin"]
    assert len(list(Path("runs/pdm_r").glob("*.hist.npz"))) == 2
    assert (Path("runs/pdm_r/eval") / "summary.md").exists()
    evaluated = outputs["llm-assist evaluate runs/pdm_r --scenarios scn1/"]
    assert "Collisions" in evaluated and "Speed Limit" in evaluated and "2 evaluated" in evaluated
    with open("replay.gif", "rb") as gif:
        assert gif.read(6) in (b"GIF87a", b"GIF89a")
    assert len(ResultsStore.open_existing("runs/main").read_table()) > 0
    # docs/experiments.md shows this run's table (benchmarks/docs_samples.py writes it).
    doc = (ROOT / "docs" / "experiments.md").read_text()
    block = doc.split("<!-- sample:smoke:begin -->", 1)[1].split("<!-- sample:smoke:end -->")[0]
    shown = [ln for ln in block.splitlines() if ln.startswith(("|", "**"))]
    printed = outputs["llm-assist benchmark --config main --out runs/main"]
    assert shown == [ln for ln in printed.splitlines() if ln.startswith(("|", "**"))], (
        "docs/experiments.md's sample drifted: run benchmarks/docs_samples.py --write-doc "
        "docs/experiments.md")
    assert Path("runs/main/report/report.html").exists()
    # `evaluate DIR` alone: the histories know their scenario (embedded / built-in token).
    assert "3 evaluated, 0 skipped" in outputs["llm-assist evaluate runs/pdm --out runs/pdm/eval"]
    dataset = outputs["llm-assist llm dataset --out train.jsonl"]
    assert "1 scenarios labelled (0 already done), 0 rows written" in dataset
    assert Path("train.jsonl.scenarios.jsonl").exists()
