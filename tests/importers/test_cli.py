"""``scenarios import``: one error line per bad file, a summary, files that reload."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
import typer
from typer.testing import CliRunner

from llm_assist.cli.importers import register_import
from llm_assist.world.files import load_folder
from tests.importers import nuplan_fixtures as fx
from tests.support.paths import shared_data_dir


def _app() -> typer.Typer:
    root = typer.Typer()
    scenarios = typer.Typer()
    register_import(scenarios)
    root.add_typer(scenarios, name="scenarios")
    return root


def test_import_commonroad_folder_with_a_bad_file(tmp_path: Path) -> None:
    pytest.importorskip("commonroad", reason="commonroad-io (the 'commonroad' extra) not installed")
    src = tmp_path / "in"
    src.mkdir()
    for name in ("ZAM_Tutorial-1_1_T-1.xml.gz", "FRA_Anglet-1_1_T-1.xml.gz"):
        shutil.copy(shared_data_dir("commonroad") / name, src / name)
    (src / "broken.xml").write_text("<commonRoad><lanelet id='1'>")
    out = tmp_path / "out"
    res = CliRunner().invoke(_app(), ["scenarios", "import", "--from", "commonroad", str(src),
                                      "--out", str(out), "--duration", "3"])
    assert res.exit_code == 1, res.output
    assert res.output.count("error:") == 1 and "broken.xml" in res.output
    assert "imported 2 scenarios from 3 commonroad file(s)" in res.output
    report = load_folder(out)
    assert len(report.scenarios) == 2 and not report.errors


def test_import_nuplan_with_token_list(tmp_path: Path) -> None:
    f = fx.write_fixture(tmp_path / "nuplan")
    tokens = tmp_path / "val14.yaml"
    tokens.write_text(f"scenario_tokens:\n  - '{f.tagged_token}'\n")
    out = tmp_path / "out"
    res = CliRunner().invoke(_app(), ["scenarios", "import", "--from", "nuplan", str(f.db),
                                      "--maps", str(f.maps_root), "--tokens", str(tokens),
                                      "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "imported 1 scenarios" in res.output
    assert (out / f"{f.tagged_token}.scn.npz").is_file()
    missing = CliRunner().invoke(_app(), ["scenarios", "import", "--from", "nuplan", str(f.db),
                                          "--out", str(out)])
    assert missing.exit_code == 2 and "--maps" in missing.output


def test_import_scenarionet_file_and_bad_path(tmp_path: Path) -> None:
    path = shared_data_dir("scenarionet") / "waymo_c403d5992cab9e0.pkl.gz"
    out = tmp_path / "out"
    res = CliRunner().invoke(_app(), ["scenarios", "import", "--from", "scenarionet", str(path),
                                      "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert (out / "c403d5992cab9e0.scn.npz").is_file()
    assert "expert corners on the drivable area 100.0%" in res.output
    bad = CliRunner().invoke(_app(), ["scenarios", "import", "--from", "scenarionet",
                                      str(tmp_path / "nope"), "--out", str(out)])
    assert bad.exit_code == 2 and "no such file" in bad.output
    empty = tmp_path / "empty"
    empty.mkdir()
    none = CliRunner().invoke(_app(), ["scenarios", "import", "--from", "scenarionet",
                                       str(empty), "--out", str(out)])
    assert none.exit_code == 2 and "no scenarionet files" in none.output


def test_import_scenarionet_split(tmp_path: Path) -> None:
    """A 20 s log becomes two 15 s scenarios with --split (one without)."""
    path = shared_data_dir("scenarionet") / "nuscenes_scene-0553.pkl.gz"
    out = tmp_path / "out"
    res = CliRunner().invoke(_app(), ["scenarios", "import", "--from", "scenarionet", str(path),
                                      "--out", str(out), "--split"])
    assert res.exit_code == 0, res.output
    assert "imported 2 scenarios" in res.output and res.output.count("150 iterations") == 2
    assert sorted(p.name for p in out.iterdir()) == ["scene-0553-w0.scn.npz",
                                                    "scene-0553-w1.scn.npz"]
    both = CliRunner().invoke(_app(), ["scenarios", "import", "--from", "scenarionet", str(path),
                                       "--out", str(out), "--split", "--stride", "5"])
    assert both.exit_code == 2 and "exclusive" in both.output
