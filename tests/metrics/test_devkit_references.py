"""The 39 devkit reference scenes: every score, statistic, time series and internal value.

Tolerances (README of ``devkit_references``): discrete scores, counts, booleans and internals
exact; continuous scores and the scenario score 1e-9; statistics 1e-6 (relative above 1); TTC
series 1e-9; other series 1e-6; collision energies 1e-6.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from llm_assist.metrics import ScenarioEvaluation, Statistic, evaluate_history
from tests.support.devkit_scenes import load_expected, load_scene
from tests.support.paths import PROJECT_ROOT, shared_data_dir

REFERENCE_DIR = PROJECT_ROOT.parent / "shared" / "data" / "devkit_references"
SCENES = sorted(p.name.removesuffix(".json.gz")
                for p in (REFERENCE_DIR / "scenes").glob("*.json.gz")) or ["<missing>"]


def close(got: Any, want: Any, tol: float) -> bool:
    """Numbers equal within ``tol`` (relative above 1); booleans and non-finite values exact."""
    if isinstance(got, bool) or isinstance(want, bool):
        return bool(got) == bool(want)
    g, w = float(got), float(want)
    if not (math.isfinite(g) and math.isfinite(w)):
        return g == w or (math.isnan(g) and math.isnan(w))
    return abs(g - w) <= tol * max(1.0, abs(w))


def _check_statistics(metric: str, got: tuple[Statistic, ...], want: list[dict[str, Any]]) -> None:
    assert [s.name for s in got] == [s["name"] for s in want], metric
    for s, w in zip(got, want, strict=True):
        assert (s.unit, str(s.type)) == (w["unit"], w["type"]), (metric, s.name)
        tol = 1e-9 if s.name == "min_time_to_collision" else 1e-6
        exact = w["type"] in ("COUNT", "BOOLEAN")
        assert close(s.value, w["value"], 0.0 if exact else tol), (metric, s.name, s.value,
                                                                   w["value"])


def _check_series(metric: str, got: np.ndarray, want: dict[str, Any]) -> None:
    values = np.array(want["values"], dtype=np.float64)
    assert got.shape == values.shape, metric
    tol = 1e-9 if metric == "time_to_collision_within_bound" else 1e-6
    bad = [i for i, (g, w) in enumerate(zip(got, values, strict=True)) if not close(g, w, tol)]
    assert not bad, (metric, bad[:5], got[bad[:3]], values[bad[:3]])


def _check_closed_loop(ev: ScenarioEvaluation, ref: dict[str, Any]) -> None:
    assert close(ev.score, ref["scenario_score"], 1e-9), (ev.score, ref["scenario_score"])
    assert list(ev.metrics) == list(ref["metrics"])
    for name, want in ref["metrics"].items():
        res = ev.metrics[name]
        if want["score"] is None:
            assert res.score is None, name
        else:
            assert res.score is not None and close(res.score, want["score"], 1e-9), (
                name, res.score, want["score"])
        assert (res.category, res.score_unit) == (want["category"], want["score_unit"]), name
        _check_statistics(name, res.statistics, want["statistics"])
        if want.get("time_series"):
            assert res.time_series is not None, name
            assert res.time_series.unit == want["time_series"]["unit"], name
            _check_series(name, res.time_series.values, want["time_series"])
        else:
            assert res.time_series is None, name
        extra = want.get("additional") or []
        assert [a.name for a in res.additional] == [a["name"] for a in extra], name
        for a, w in zip(res.additional, extra, strict=True):
            _check_statistics(f"{name}.{a.name}", a.statistics, w["statistics"])
            assert a.time_series is not None
            _check_series(f"{name}.{a.name}", a.time_series.values, w["time_series"])
    parts = ref["score_parts"]
    assert dict(ev.parts.multipliers) == pytest.approx(parts["multipliers"], abs=1e-12)
    assert {k: v[1] for k, v in ev.parts.weighted.items()} == {
        k: v["weight"] for k, v in parts["weighted"].items()}


def _check_internals(ev: ScenarioEvaluation, ref: dict[str, Any]) -> None:
    ours = ev.internals.to_dict()
    assert ours["ego_driven_route"] == ref["ego_driven_route"]
    assert ours["in_common_or_connected_route"] == ref["in_common_or_connected_route"]
    assert len(ours["collisions"]) == len(ref["collisions"])
    for got, want in zip(ours["collisions"], ref["collisions"], strict=True):
        assert {k: v for k, v in got.items() if k != "ego_delta_v"} == {
            k: v for k, v in want.items() if k != "ego_delta_v"}
        assert close(got["ego_delta_v"], want["ego_delta_v"], 1e-6)


@pytest.mark.parametrize("scene", SCENES)
def test_devkit_reference_scene(scene: str) -> None:
    base: Path = shared_data_dir("devkit_references")
    loaded = load_scene(base / "scenes" / f"{scene}.json.gz")
    ref = load_expected(base / "expected" / f"{scene}.json")["closed_loop"]
    assert loaded.history.num_samples == ref["num_history_samples"]
    assert loaded.scenario.num_iterations == ref["num_expert_states"]
    ev = evaluate_history(loaded.history, loaded.scenario)
    _check_closed_loop(ev, ref)
    _check_internals(ev, ref["internals"])
