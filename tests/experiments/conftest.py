"""Fixtures: a folder of tiny scenario files and configs that point at it."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from llm_assist.experiments.config import ExperimentConfig, LLMSpec, PlannerSpec, ScenarioSetSpec
from llm_assist.world.files import save_scenario
from tests.support.tiny import simple_scenario

TYPES = ("following_lane_with_lead", "stopping_with_lead", "starting_straight_traffic_light")


def write_tiny_suite(folder: Path, n: int, *, num_iterations: int = 40) -> Path:
    """``n`` tiny scenarios (three types in turn) as scenario files in ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    base = simple_scenario(num_iterations=num_iterations)
    for i in range(n):
        s = dataclasses.replace(base, token=f"tiny-{i:03d}", scenario_type=TYPES[i % len(TYPES)])
        save_scenario(s, folder)
    return folder


@pytest.fixture(scope="session")
def tiny_folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Twelve tiny scenario files."""
    return write_tiny_suite(tmp_path_factory.mktemp("tiny_suite"), 12)


def fake_config(folder: Path, *, name: str = "fake", planners: tuple[PlannerSpec, ...] | None = None,
                seeds: tuple[int, ...] = (0,), timeout_s: float = 60.0,
                modes: tuple[str, ...] = ("nonreactive",), limit: int | None = None
                ) -> ExperimentConfig:
    """A config over the tiny folder, for the fake task functions."""
    planners = planners or (
        PlannerSpec("fake_base", label="Base", params={"quality": 0.7}, seeded=False),
        PlannerSpec("fake_llm", label="Cand", params={"quality": 0.75}, seeded=True),
    )
    return ExperimentConfig(
        name=name, planners=planners, modes=modes,  # type: ignore[arg-type]
        scenarios=(ScenarioSetSpec(kind="folder", path=str(folder), limit=limit),), seeds=seeds,
        timeout_s=timeout_s, llm=LLMSpec(preset="scripted", cache_mode="off"),
    )
