"""Rows with bitwise-equal inputs computed once (``kernels.DEDUPLICATE``) against every row.

The sweep's proposals often coincide (8505 proposals, ~2,800 distinct references): the lead
searches, the pose fill and the tracking after the velocity fit's product run once per distinct
input and are copied. That is exact only where a row's result does not depend on the other
rows; these tests ask for the same bits as the computation of every row, on built-in scenes,
a red light and both lead-buffer quirks, and check the row independence it relies on.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pytest

from llm_assist.core.indices import TrafficLightStatus
from llm_assist.core.jit import compiled_enabled
from llm_assist.planners.pdm import FAITHFUL, PDMClosedPlanner, kernels
from llm_assist.planners.pdm.config import BicycleConfig, TrackerConfig
from llm_assist.planners.pdm.kernels.scorer import distinct_rows
from llm_assist.planners.pdm.planner import PDMStepResult
from llm_assist.planners.pdm.simulation import (
    _heading_displacements,
    _simulate,
    fit_velocity_profile,
)
from llm_assist.planners.pdm.sweep import SweepSpec, evaluate_sweep
from llm_assist.scenarios.builtin.suite import generate_scenario
from llm_assist.sim.planner import PlannerInput
from llm_assist.sim.simulator import run_simulation
from tests.planners.pdm.roads import ego_state, planner_input, straight_road, traffic
from tests.planners.pdm.test_kernels import _truncate

SPEC = SweepSpec(lateral_offsets=(-1.0, -0.5, 0.5, 1.0),
                 fallback_target_velocity=(10.0, 15.0, 20.0),
                 speed_limit_fraction=(0.2, 0.6, 1.0), min_gap_to_lead_agent=(0.5, 1.0, 2.0),
                 headway_time=(1.0, 1.5, 2.0), accel_max=(1.5,), decel_max=(3.0,))
"""5 paths x 81 policies = 405 proposals; the fallback speeds repeat under a speed limit. An
odd batch: OpenBLAS computes the velocity fit's last row in another kernel (other bits)."""

SCENES = ("starting_straight_traffic_light_intersection_traversal", "near_multiple_vehicles",
          "changing_lane")


def _arrays(r: PDMStepResult) -> dict[str, np.ndarray]:
    out = {"simulated": r.simulated, "reference": r.reference_poses,
           "trajectory": r.trajectory.states, "idm_velocity": r.idm_velocity,
           "best": np.array([r.best_index])}
    out.update({f.name: np.asarray(getattr(r.scores, f.name))
                for f in dataclasses.fields(r.scores)})
    return out


def _assert_same_bits(a: dict[str, np.ndarray], b: dict[str, np.ndarray], what: str) -> None:
    for name in a:
        assert a[name].shape == b[name].shape and a[name].tobytes() == b[name].tobytes(), (
            f"{what}: {name}")


def _both(monkeypatch: pytest.MonkeyPatch, planner: PDMClosedPlanner, inp: PlannerInput,
          spec: SweepSpec) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    once = _arrays(evaluate_sweep(planner, inp, spec))
    monkeypatch.setattr(kernels, "DEDUPLICATE", False)
    every = _arrays(evaluate_sweep(planner, inp, spec))
    monkeypatch.setattr(kernels, "DEDUPLICATE", True)
    return once, every


def _has_repeats(rows: np.ndarray) -> bool:
    n = len(rows)
    return len(distinct_rows(rows)[0]) < n


class _Probe(PDMClosedPlanner):
    """Sweeps at two steps of a closed-loop run, once per row and for every row."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch, **kwargs: Any) -> None:
        super().__init__(FAITHFUL, **kwargs)
        self.monkeypatch = monkeypatch
        self.pairs: list[tuple[dict[str, np.ndarray], dict[str, np.ndarray]]] = []

    def compute_planner_trajectory(self, planner_input: PlannerInput) -> Any:
        if self.iteration in (0, 2):
            self.pairs.append(_both(self.monkeypatch, self, planner_input, SPEC))
        return super().compute_planner_trajectory(planner_input)


@pytest.mark.slow
@pytest.mark.parametrize("scenario_type", SCENES)
def test_deduplicated_sweep_equals_every_row_on_builtin_scenes(
        scenario_type: str, monkeypatch: pytest.MonkeyPatch) -> None:
    assert compiled_enabled() and kernels.DEDUPLICATE
    s = _truncate(generate_scenario(scenario_type, 0, seed=100), 4)
    probe = _Probe(monkeypatch)
    assert run_simulation(s, probe, mode="nonreactive").ok
    assert len(probe.pairs) == 2
    for k, (once, every) in enumerate(probe.pairs):
        assert _has_repeats(every["reference"])  # the copies are exercised
        _assert_same_bits(once, every, f"{scenario_type} sweep {k}")


@pytest.mark.parametrize("leak", [True, False])
def test_deduplicated_sweep_equals_every_row_at_a_red_light(
        leak: bool, monkeypatch: pytest.MonkeyPatch) -> None:
    cfg = FAITHFUL.with_quirks(lead_buffer_leak=leak)
    planner = PDMClosedPlanner(cfg)
    planner.initialize(straight_road(signalised=True).initialization())
    inp = planner_input(ego_state(170.0), traffic(40, 170.0, seed=11, n_cones=5),
                        {"c0": TrafficLightStatus.RED})
    once, every = _both(monkeypatch, planner, inp, SPEC)
    assert _has_repeats(every["reference"])
    _assert_same_bits(once, every, f"red light, leak {leak}")


def test_deduplicated_closed_loop_equals_every_row(monkeypatch: pytest.MonkeyPatch) -> None:
    s = _truncate(generate_scenario("near_multiple_vehicles", 0, seed=100), 8)

    def run() -> list[np.ndarray]:
        h = run_simulation(s, PDMClosedPlanner(FAITHFUL), mode="reactive").history
        return [h.ego_states, *h.trajectories]

    once = run()
    monkeypatch.setattr(kernels, "DEDUPLICATE", False)
    every = run()
    assert len(once) == len(every)
    for a, b in zip(once, every, strict=True):
        assert a.tobytes() == b.tobytes()


def _references(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    heading = np.cumsum(rng.normal(0, 0.02, (n, 41)), axis=1)
    speed = rng.uniform(0, 12, (n, 1))
    xy = np.cumsum(0.1 * speed[..., None] * np.stack([np.cos(heading), np.sin(heading)], -1),
                   axis=1)
    return np.concatenate([xy, heading[..., None]], -1)


def test_tracking_after_the_velocity_fit_is_row_by_row() -> None:
    """What the copies rely on: each row's projections and tracking do not depend on the batch
    (any size, any position), unlike the velocity fit's BLAS product, which stays on the whole
    batch."""
    ref = _references(37, 16)
    x0 = np.zeros(11)
    x0[3] = 6.0
    v_prof = fit_velocity_profile(ref, 0.1, TrackerConfig().jerk_penalty)
    args = (x0, 0.1, 3.089, TrackerConfig(), BicycleConfig())
    p_all = _heading_displacements(ref)
    sim_all = _simulate(ref, v_prof, *args)
    rng = np.random.default_rng(17)
    for size in (1, 2, 3, 5, 8, 17, 36):
        idx = np.sort(rng.choice(len(ref), size, replace=False))
        sub = np.ascontiguousarray(ref[idx])
        assert _heading_displacements(sub).tobytes() == p_all[idx].tobytes()
        assert _simulate(sub, v_prof[idx], *args).tobytes() == sim_all[idx].tobytes()
