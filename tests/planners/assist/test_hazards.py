"""The hazard checks (a bend too sharp for the planned speed, a pedestrian at the roadside) and
the triggers built on them, closed loop with the scripted solver on the hard types."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from llm_assist.core.path import Path
from llm_assist.metrics.evaluate import evaluate_history
from llm_assist.planners.assist.config import PRESETS
from llm_assist.planners.assist.factory import make_par
from llm_assist.planners.assist.hazards import (
    arrival_excess,
    bend_excess,
    curvature_ahead,
    plan_profile,
)
from llm_assist.planners.assist.pdm_backend import PDMClosedBackend
from llm_assist.planners.assist.trigger import HAZARDS, Trigger, TriggerConfig
from llm_assist.planners.pdm import PDMClosedPlanner
from llm_assist.scenarios.builtin.suite import generate_scenario
from llm_assist.sim.planner import Planner, PlannerInitialization, PlannerInput, Trajectory
from llm_assist.sim.simulator import run_simulation
from llm_assist.world.scenario import Scenario


def _straight_then_arc(radius: float, straight_m: float = 60.0) -> Path:
    line = np.column_stack([np.arange(0.0, straight_m, 0.5), np.zeros(int(straight_m / 0.5))])
    phi = np.arange(0.0, math.pi / 2, 0.5 / radius)
    arc = np.column_stack([straight_m + radius * np.sin(phi), radius * (1 - np.cos(phi))])
    return Path(np.vstack([line, arc]))


def _constant_speed_plan(speed: float, seconds: float = 8.0) -> Trajectory:
    t = np.arange(0.0, seconds + 1e-9, 0.1)
    poses = np.column_stack([speed * t, np.zeros_like(t), np.zeros_like(t)])
    return Trajectory.from_poses(0, poses, dt_us=100_000)


def test_curvature_ahead_sees_bends_not_kinks() -> None:
    d, kappa = curvature_ahead(_straight_then_arc(15.0), 0.0, 80.0)
    assert kappa[d < 50.0].max() < 1e-9
    assert kappa[(d > 66.0) & (d < 80.0)] == pytest.approx(1 / 15.0, rel=0.02)
    kink = Path(np.array([[0.0, 0.0], [30.0, 0.0], [60.0, 30.0 * math.tan(math.radians(8))]]))
    _, k = curvature_ahead(kink, 0.0, 60.0)
    assert k.max() < 1 / 40.0  # an 8-degree joint between two centre lines is not a bend
    # Two westbound centre lines joined, one headed +pi, the next -pi: still straight.
    west = np.column_stack([-np.arange(0.0, 40.0, 0.5), np.zeros(80)])
    heading = np.where(np.arange(80) < 40, math.pi, -math.pi)
    _, k = curvature_ahead(Path(west, heading), 0.0, 38.0)
    assert k.max() < 1e-9


def test_arrival_excess_within_and_beyond_the_horizon() -> None:
    s, v = plan_profile(_constant_speed_plan(10.0))
    assert v == pytest.approx(np.full(len(v), 10.0))
    assert arrival_excess(s, v, 50.0, 4.0, 2.0) == pytest.approx(6.0)
    # Beyond the 80 m horizon: 10 m/s braked at 2 m/s^2 over 16 m leaves 6 m/s.
    assert arrival_excess(s, v, 96.0, 4.0, 2.0) == pytest.approx(2.0)
    assert arrival_excess(s, v, 200.0, 4.0, 2.0) == pytest.approx(-4.0)


def test_bend_excess_is_the_plan_speed_over_the_comfortable_bend_speed() -> None:
    path = _straight_then_arc(15.0)
    s, v = plan_profile(_constant_speed_plan(15.0))
    excess, radius = bend_excess(path, 0.0, s, v, lat_accel_mps2=2.0, sharp_radius_m=40.0,
                                 lookahead_m=80.0, decel_mps2=2.0)
    assert radius == pytest.approx(15.0, rel=0.03)
    assert excess == pytest.approx(15.0 - math.sqrt(2.0 * 15.0), abs=0.2)
    s, v = plan_profile(_constant_speed_plan(5.0))
    slow, _ = bend_excess(path, 0.0, s, v, lat_accel_mps2=2.0, sharp_radius_m=40.0,
                          lookahead_m=80.0, decel_mps2=2.0)
    assert slow < 0.0
    wide, none = bend_excess(_straight_then_arc(60.0), 0.0, s, v, lat_accel_mps2=2.0,
                             sharp_radius_m=40.0, lookahead_m=80.0, decel_mps2=2.0)
    assert none is None and wide == -math.inf


def test_hazard_thresholds_are_validated() -> None:
    with pytest.raises(ValueError, match="roadside_pass_mps"):
        TriggerConfig(roadside_pass_mps=0.0)
    with pytest.raises(ValueError, match="hazard_decel_mps2"):
        TriggerConfig(hazard_decel_mps2=-1.0)
    with pytest.raises(ValueError, match="bend_margin_mps"):
        TriggerConfig(bend_margin_mps=math.nan)


@pytest.mark.parametrize(("stype", "hazard"), [("hard_sharp_turn_too_fast", "bend"),
                                               ("hard_pedestrian_stepping_out", "roadside")])
def test_par_with_the_solver_beats_pdm_on_hazards_it_cannot_see(stype: str, hazard: str) -> None:
    """PDM-Closed scores 1.0 until the bend or the pedestrian is too close to avoid; the hazard
    trigger fires before any score trigger, and the solver's slower plan is kept."""
    sc = generate_scenario(stype, 0, seed=0)
    pdm = run_simulation(sc, PDMClosedPlanner(), mode="nonreactive")
    par = make_par(llm="solver")
    res = run_simulation(sc, par, mode="nonreactive")
    assert pdm.ok and res.ok
    pdm_score = evaluate_history(pdm.history, sc).score
    par_score = evaluate_history(res.history, sc).score
    assert pdm_score < 0.8 and par_score >= pdm_score + 0.2, (pdm_score, par_score)
    fired = [[t["name"] for t in r["trigger"]] for r in res.history.planner_reports]
    first = next(names for names in fired if names)
    assert hazard in first and set(first) <= HAZARDS | {"low_progress"}, first
    assert par.summary()["chosen_llm"] >= 1


class _BendProbe(Planner):
    """PDM-Closed driving, counting the steps its plan fires the bend trigger of each config."""

    def __init__(self, configs: dict[str, TriggerConfig]) -> None:
        super().__init__()
        self.pdm = PDMClosedBackend()
        self.triggers = {name: Trigger(cfg) for name, cfg in configs.items()}
        self.fired = dict.fromkeys(configs, 0)

    def initialize(self, initialization: PlannerInitialization,
                   scenario: Scenario | None = None) -> None:
        self.pdm.initialize(initialization, scenario)
        for trig in self.triggers.values():
            trig.initialize(initialization)

    def compute_planner_trajectory(self, planner_input: PlannerInput) -> Trajectory:
        outcome = self.pdm.plan(planner_input)
        for name, trig in self.triggers.items():
            self.fired[name] += any(r.name == "bend" for r in
                                    trig.hazard_reasons(planner_input, outcome))
        return outcome.trajectory


def test_the_bend_trigger_reads_the_tuned_lateral_acceleration_not_the_prompts() -> None:
    """On a training-seed left turn the plan rounds the corner faster than the prompt's
    comfortable speed (2 m/s^2) on many steps, as PDM-Closed scores 1.0 there; the embedded
    preset's bend trigger (6 m/s^2, tuned on training seeds) stays quiet, and a sharp bend at
    15 m/s still fires it."""
    stall = PRESETS["embedded"].trigger
    assert stall.bend_lat_accel_mps2 == 6.0
    comfortable = replace(stall, bend_lat_accel_mps2=None)
    sc = generate_scenario("starting_left_turn", 0, seed=0, suite="val14")
    probe = _BendProbe({"tuned": stall, "comfortable": comfortable})
    assert run_simulation(sc, probe, mode="nonreactive").ok
    assert probe.fired["tuned"] == 0 and probe.fired["comfortable"] >= 5, probe.fired
    sharp = generate_scenario("hard_sharp_turn_too_fast", 0, seed=0)
    probe = _BendProbe({"tuned": stall})
    assert run_simulation(sharp, probe, mode="nonreactive").ok
    assert probe.fired["tuned"] >= 5, probe.fired
    with pytest.raises(ValueError, match="bend_lat_accel_mps2"):
        TriggerConfig(bend_lat_accel_mps2=0.0)
