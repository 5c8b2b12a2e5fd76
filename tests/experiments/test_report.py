"""The report: Markdown and a self-contained HTML page that a headless browser renders."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

from llm_assist.experiments.config import PlannerSpec, TableSpec
from llm_assist.experiments.report import pick_comparison, scenario_deltas, write_report
from llm_assist.experiments.runner import run_experiment
from llm_assist.experiments.store import ResultsStore
from tests.experiments.conftest import fake_config
from tests.experiments.fakes import fake_task

CHROMIUM = next((p for p in ("/usr/bin/chromium", "/usr/bin/chromium-browser",
                             shutil.which("chromium") or "") if p and Path(p).exists()), None)


@pytest.fixture(scope="module")
def results(tiny_folder: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    cfg = fake_config(tiny_folder, name="report-test", seeds=(0, 1), modes=(
        "nonreactive", "reactive"), planners=(
        PlannerSpec("pdm_closed", label="PDM-Closed", params={"quality": 0.7}),
        PlannerSpec("llm_assist_par", label="PAR", params={"quality": 0.8}),
        PlannerSpec("llm_assist_unc", label="UNC", params={"quality": 0.6,
                                                           "raise_on": "tiny-003"}),
    ))
    cfg = cfg.replace(table=TableSpec("Fake table", "Method", baseline="PDM-Closed"))
    out = tmp_path_factory.mktemp("report_results")
    run_experiment(cfg, out, workers=2, progress=False, task_fn=fake_task)
    return out


def test_report_has_every_section(results: Path, tmp_path: Path) -> None:
    files = write_report(results, tmp_path / "rep", animations=False, n_boot=200)
    md = files.markdown.read_text()
    for needle in ("# report-test", "| Challenge | Method | Score [95% CI] |", "Runtime accounting",
                   "Score per scenario type", "Fig. 2", "Proposed invocation thresholds",
                   "most helped", "Failed runs", "task raised RuntimeError: boom"):
        assert needle in md, needle
    assert "![ROC" in md and (tmp_path / "rep" / "roc_reactive.png").exists()
    page = files.html.read_text()
    # Self-contained: images inline, no external references of any kind.
    assert "data:image/png;base64," in page
    assert not re.search(r"""(src|href)=['"](https?:|//|file:)""", page)
    assert "<link" not in page and "<script" not in page


def test_comparison_defaults_and_deltas(results: Path) -> None:
    store = ResultsStore.open_existing(results)
    recs = store.read_table().to_pylist()
    cmp = pick_comparison(store.config(), recs)
    assert cmp is not None and (cmp.candidate, cmp.baseline) == ("PAR", "PDM-Closed")
    deltas = scenario_deltas(recs, cmp)
    assert len(deltas) == 2 * 12
    assert [d["delta"] for d in deltas] == sorted((d["delta"] for d in deltas), reverse=True)
    assert pick_comparison(store.config(), recs, candidate="UNC").candidate == "UNC"  # type: ignore[union-attr]


@pytest.mark.slow
@pytest.mark.skipif(CHROMIUM is None, reason="needs Chromium (apt-get install -y chromium)")
def test_report_opens_in_headless_chromium(results: Path, tmp_path: Path) -> None:
    files = write_report(results, tmp_path / "rep", animations=False, n_boot=100)
    profile = tmp_path / "profile"
    flags = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
             "--disable-component-update", "--disable-sync", "--no-first-run",
             f"--user-data-dir={profile}"]
    url = files.html.resolve().as_uri()
    dom = subprocess.run([str(CHROMIUM), *flags, "--dump-dom", url], capture_output=True,
                         text=True, timeout=120).stdout
    assert "<table class=\"results\">" in dom
    assert "Closed-Loop Reactive" in dom and "PDM-Closed" in dom
    shot = tmp_path / "shot.png"
    subprocess.run([str(CHROMIUM), *flags, f"--screenshot={shot}", "--window-size=1200,1400",
                    url], capture_output=True, timeout=120)
    from PIL import Image

    img = Image.open(shot).convert("L")
    colours = img.getcolors(maxcolors=1 << 16) or []
    assert len(colours) > 20  # text, table rules and charts, not a blank page
    hist = img.histogram()
    assert max(hist) / sum(hist) < 0.97


@pytest.mark.slow
@pytest.mark.parametrize("save_histories", [True, False])
def test_case_animations_from_saved_or_resimulated_histories(tmp_path: Path,
                                                             save_histories: bool) -> None:
    pytest.importorskip("llm_assist.viz.animate")
    from llm_assist.experiments.config import ExperimentConfig, LLMSpec, ScenarioSetSpec
    from llm_assist.experiments.report import _animate_pair
    from tests.experiments.conftest import write_tiny_suite

    folder = write_tiny_suite(tmp_path / "suite", 1, num_iterations=10)
    cfg = ExperimentConfig(
        "anim", planners=(PlannerSpec("idm", label="IDM"), PlannerSpec("log_replay")),
        modes=("nonreactive",), scenarios=(ScenarioSetSpec(kind="folder", path=str(folder)),),
        llm=LLMSpec(preset="scripted", cache_mode="off"), save_histories=save_histories)
    run_experiment(cfg, tmp_path / "res", workers=1, progress=False)
    store = ResultsStore.open_existing(tmp_path / "res")
    rows = store.read_table().to_pylist()
    assert (store.history_path(rows[0]["task_id"]) is not None) == save_histories
    gifs = _animate_pair(cfg, store, rows, tmp_path / "out", "case")
    assert len(gifs) == 2 and all(g.read_bytes()[:6] in (b"GIF89a", b"GIF87a") for g in gifs)
