"""``llm-assist scenarios import --from scenarionet|nuplan|commonroad PATH --out DIR``.

The owner of the ``scenarios`` sub-app calls ``register_import(scenarios_app)``. Every source
file is imported on its own: a bad file prints one clear error line and the others go on; the
summary lists what was written. Exit status 1 if any file failed, 0 otherwise.
"""

from __future__ import annotations

import re
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path

import typer

from llm_assist.scenarios.importers.errors import ScenarioImportError

_SAFE = re.compile(r"[^A-Za-z0-9._-]+")


class Source(StrEnum):
    """Supported source formats."""

    SCENARIONET = "scenarionet"
    NUPLAN = "nuplan"
    COMMONROAD = "commonroad"


_PATTERNS = {
    Source.SCENARIONET: ("*.pkl", "*.pkl.gz"),
    Source.NUPLAN: ("*.db",),
    Source.COMMONROAD: ("*.xml", "*.xml.gz"),
}


@dataclass
class ImportSummary:
    """What one import run did.

    Attributes:
        written: Scenario files written.
        errors: One message per failed source file or scenario.
        files: Source files seen.
        seconds: Wall time.
    """

    written: list[Path] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)
    files: int = 0
    seconds: float = 0.0


def source_files(source: Source, path: Path) -> list[Path]:
    """The input files: ``path`` itself, or the matching files in the folder ``path``."""
    if path.is_file():
        return [path]
    if not path.is_dir():
        raise ScenarioImportError(str(path), "no such file or folder")
    found = {p for pattern in _PATTERNS[source] for p in path.glob(pattern)}
    return sorted(found)


def _scenarios(source: Source, files: list[Path], *, maps: Path | None, tokens: Path | None,
               types: list[str] | None, duration_s: float, history: int, stride_s: float | None,
               split: bool = False) -> Iterator[tuple[Path, object]]:
    """(file, Scenario or ScenarioImportError) pairs; imports are lazy per source."""
    if source == Source.SCENARIONET:
        from llm_assist.scenarios.importers.scenarionet import (
            ScenarioNetConfig,
            import_scenarionet_file,
        )
        from llm_assist.scenarios.importers.windows import WindowConfig

        cfg = ScenarioNetConfig(window=WindowConfig(duration_s=duration_s, history_samples=history,
                                                    stride_s=stride_s, split=split))
        for f in files:
            try:
                for s in import_scenarionet_file(f, cfg):
                    yield f, s
            except ScenarioImportError as exc:
                yield f, exc
    elif source == Source.COMMONROAD:
        from llm_assist.scenarios.importers.commonroad import (
            CommonRoadConfig,
            import_commonroad_file,
        )

        cr_cfg = CommonRoadConfig(duration_s=duration_s, min_duration_s=min(3.0, duration_s),
                                  history_samples=history)
        for f in files:
            try:
                for s in import_commonroad_file(f, cr_cfg):
                    yield f, s
            except ScenarioImportError as exc:
                yield f, exc
    else:
        from llm_assist.scenarios.importers.nuplan_db import (
            NuPlanConfig,
            import_nuplan,
            read_token_list,
        )

        if maps is None:
            raise ScenarioImportError("--maps", "nuPlan import needs --maps (maps root or .gpkg)")
        token_list = read_token_list(tokens) if tokens is not None else None
        np_cfg = NuPlanConfig(duration_s=duration_s, history_samples=history)
        for f in files:
            for item in import_nuplan([f], maps, types=types, tokens=token_list, config=np_cfg):
                yield f, item


def run_import(source: Source, path: Path, out: Path, *, maps: Path | None = None,
               tokens: Path | None = None, types: list[str] | None = None,
               duration_s: float = 15.0, history: int = 20, stride_s: float | None = None,
               split: bool = False,
               echo: Callable[[str], object] = print) -> ImportSummary:
    """Import every scenario of ``path`` into ``out`` (one ``<token>.scn.npz`` per scenario).

    Raises:
        ScenarioImportError: the input path or the nuPlan options are unusable.
    """
    from llm_assist.world.files import SUFFIX, save_scenario
    from llm_assist.world.scenario import Scenario

    t0 = time.perf_counter()
    summary = ImportSummary()
    files = source_files(source, path)
    summary.files = len(files)
    if not files:
        raise ScenarioImportError(str(path), f"no {source.value} files "
                                             f"({', '.join(_PATTERNS[source])})")
    out.mkdir(parents=True, exist_ok=True)
    for f, item in _scenarios(source, files, maps=maps, tokens=tokens, types=types,
                              duration_s=duration_s, history=history, stride_s=stride_s,
                              split=split):
        if isinstance(item, ScenarioImportError):
            summary.errors.append(str(item))
            echo(f"error: {item}")
            continue
        assert isinstance(item, Scenario)
        target = out / f"{_SAFE.sub('_', item.token)}{SUFFIX}"
        save_scenario(item, target)
        summary.written.append(target)
        on_road = item.metadata.get("expert_corners_in_drivable_area")
        check = "" if on_road is None else f", expert corners on the drivable area {on_road:.1%}"
        echo(f"{f.name}: {item.token} ({item.num_iterations} iterations, "
             f"{item.tracks.num_tracks} objects{check}) -> {target.name}")
    summary.seconds = time.perf_counter() - t0
    return summary


def register_import(scenarios_app: typer.Typer) -> None:
    """Add the ``import`` command to the ``scenarios`` sub-app."""

    @scenarios_app.command("import")
    def import_command(
        path: Path = typer.Argument(..., help="A source file or a folder of them."),
        source: Source = typer.Option(..., "--from", "-f", help="Source format."),
        out: Path = typer.Option(..., "--out", "-o", help="Folder for the *.scn.npz files."),
        maps: Path | None = typer.Option(None, "--maps",
                                         help="nuPlan: maps root (<map>/<version>/map.gpkg) "
                                              "or one .gpkg."),
        tokens: Path | None = typer.Option(None, "--tokens",
                                           help="nuPlan: scenario token list (e.g. Val14 YAML)."),
        types: str | None = typer.Option(None, "--types",
                                         help="nuPlan: comma-separated scenario types."),
        duration: float = typer.Option(15.0, "--duration", min=0.5,
                                       help="Scenario length [s] (shorter logs: what they have)."),
        history: int = typer.Option(20, "--history", min=0, help="History samples (10 Hz)."),
        split: bool = typer.Option(False, "--split",
                                   help="ScenarioNet: cut a log longer than one scenario into "
                                        "several full-length ones (overlapping)."),
        stride: float | None = typer.Option(None, "--stride", min=0.1,
                                            help="ScenarioNet: one window every STRIDE s."),
    ) -> None:
        """Import real driving logs into scenario files."""
        if split and stride is not None:
            typer.echo("error: --split and --stride are exclusive", err=True)
            raise typer.Exit(2)
        try:
            summary = run_import(
                source, path, out, maps=maps, tokens=tokens,
                types=[t.strip() for t in types.split(",") if t.strip()] if types else None,
                duration_s=duration, history=history, stride_s=stride, split=split,
                echo=typer.echo)
        except ScenarioImportError as exc:
            typer.echo(f"error: {exc}", err=True)
            raise typer.Exit(2) from None
        typer.echo(f"imported {len(summary.written)} scenarios from {summary.files} "
                   f"{source.value} file(s) into {out} in {summary.seconds:.1f} s; "
                   f"{len(summary.errors)} error(s)")
        if summary.errors:
            raise typer.Exit(1)
