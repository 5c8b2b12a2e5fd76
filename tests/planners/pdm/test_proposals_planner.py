"""Proposal generation (spec §4) and the planner interface (steps, parameters, evaluate)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from llm_assist.core.indices import EgoIndex, ObjectType, TrafficLightStatus
from llm_assist.planners.pdm import FAITHFUL, FIXED, PDMClosedPlanner, PDMParams
from llm_assist.planners.pdm.factory import make_pdm_closed
from llm_assist.planners.pdm.sweep import PAPER_SWEEP, SweepSpec, evaluate_sweep, resolve_sweep
from tests.planners.pdm.roads import ego_state, observation, planner_input, straight_road, traffic

ROAD = straight_road()


def _planner(cfg=FAITHFUL, **kw) -> PDMClosedPlanner:
    p = PDMClosedPlanner(cfg, **kw)
    p.initialize(ROAD.initialization())
    return p


def test_fifteen_proposals_in_reference_order() -> None:
    pl = _planner()
    pl.compute_trajectory(planner_input(ego_state(50.0), observation([])))
    r = pl.last_result
    assert r is not None and len(r.proposals) == 15
    np.testing.assert_array_equal(r.proposals.lateral_idx, np.repeat([0, 1, 2], 5))
    np.testing.assert_array_equal(r.proposals.lateral_offset_m, np.repeat([0.0, -1.0, 1.0], 5))
    np.testing.assert_allclose(r.proposals.target_velocity, np.tile([3, 6, 9, 12, 15], 3))
    assert r.simulated.shape == (15, 41, 11) and r.reference_poses.shape == (15, 41, 3)
    # Pose 0 of an offset proposal is the ego projected onto that path (1 m aside).
    np.testing.assert_allclose(r.reference_poses[5, 0, :2], [50.0, -2.75], atol=1e-9)
    assert r.best_index == 4 and r.best_score == pytest.approx(1.0)


def test_first_step_lead_quirk_brakes_every_proposal() -> None:
    def first_speed(cfg) -> float:
        pl = _planner(cfg)
        pl.compute_trajectory(planner_input(ego_state(50.0, speed=10.0), observation([])))
        r = pl.last_result
        assert r is not None
        return float(r.idm_velocity[1])

    assert first_speed(FAITHFUL) == pytest.approx(10.0 - 0.3)  # -decel_max for 0.1 s
    assert first_speed(FAITHFUL.with_quirks(first_step_lead_zero=False)) > 10.0 - 0.3


def test_trajectory_and_velocities() -> None:
    pl = _planner()
    inp = planner_input(ego_state(50.0), observation([]))
    traj = pl.compute_trajectory(inp)
    assert traj.states.shape == (81, 11) and traj.duration_s == pytest.approx(8.0)
    assert traj.time_us[0] == inp.now_us and np.all(np.diff(traj.time_us) == 100_000)
    assert traj.states[1, EgoIndex.VELOCITY_X] > 0  # IDM speeds filled in
    zero = _planner(FAITHFUL.with_quirks(zero_output_velocities=True)).compute_trajectory(inp)
    np.testing.assert_allclose(zero.states[:, :3], traj.states[:, :3])
    assert np.all(zero.states[:, 3:] == 0)


def test_lead_vehicle_slows_the_proposals() -> None:
    lead = observation([("lead", ObjectType.VEHICLE, [70.0, -1.75, 0.0, 4.6, 1.9, 0.0, 0.0])])
    pl = _planner()
    pl.compute_trajectory(planner_input(ego_state(50.0), lead))
    r = pl.last_result
    assert r is not None
    free = _planner()
    free.compute_trajectory(planner_input(ego_state(50.0), observation([])))
    assert free.last_result is not None
    assert r.scores.progress_raw_m[4] < free.last_result.scores.progress_raw_m[4] - 5.0
    assert r.simulated[4, -1, EgoIndex.VELOCITY_X] < 3.0


def test_buffer_leak_flag_changes_only_leads_of_later_proposals() -> None:
    objs = traffic(30, 60.0, seed=3)
    inp = planner_input(ego_state(60.0), objs)
    a = _planner().evaluate(inp)
    b = _planner(FAITHFUL.with_quirks(lead_buffer_leak=False)).evaluate(inp)
    np.testing.assert_allclose(a.simulated[:, 0], b.simulated[:, 0])
    assert a.scores.total.shape == b.scores.total.shape


def test_scalar_extension_equals_vectorised_stepping(monkeypatch: pytest.MonkeyPatch) -> None:
    from llm_assist.planners.pdm import planner as planner_module
    from llm_assist.planners.pdm import proposals as proposals_module

    captured = {}
    original = planner_module.ProposalGenerator

    class Spy(original):  # type: ignore[misc, valid-type]
        def __init__(self, *args, **kwargs) -> None:
            captured["args"] = args
            super().__init__(*args, **kwargs)

    planner_module.ProposalGenerator = Spy
    try:
        inp = planner_input(ego_state(60.0), traffic(40, 60.0, seed=7))
        _planner().evaluate(inp)
    finally:
        planner_module.ProposalGenerator = original
    monkeypatch.setattr(proposals_module, "SCALAR_LEAD_ROWS", 0)  # numpy lead search for g2
    for best in (0, 4, 12):
        g1 = original(*captured["args"])
        g1.rollout()
        poses, speed = g1.extend(best)
        g2 = original(*captured["args"])
        g2.rollout()
        p = int(g2._lat[best])
        for t in range(41, 81):
            g2._step(t, slice(best, best + 1), (p,), np.zeros(1, np.intp))
        np.testing.assert_allclose(speed, g2._v[:, best], atol=1e-9)
        np.testing.assert_allclose(poses, g2.proposals.paths[p].interpolate(g2._x[:, best]),
                                   atol=1e-9)


def test_set_params_rebuilds_proposals_and_evaluate_does_not_advance() -> None:
    pl = _planner()
    inp = planner_input(ego_state(50.0), observation([]))
    pl.compute_trajectory(inp)
    assert pl.iteration == 1
    alt = pl.evaluate(inp, {"lateral_offsets": [-2.0, 0.0, 2.0, 3.0],
                            "speed_limit_fraction": [0.5, 1.0]})
    assert pl.iteration == 1 and len(alt.proposals) == 8
    np.testing.assert_allclose(np.unique(alt.proposals.lateral_offset_m), [-2.0, 0.0, 2.0, 3.0])
    assert alt.params is not None and alt.params.num_proposals == 8
    assert pl.params == PDMParams()  # evaluate does not change the parameters
    pl.set_params({"accel_max": 2.5})
    assert pl.params.accel_max == 2.5
    with pytest.raises(ValueError, match="decel_max"):
        pl.set_params({"decel_max": -1})
    assert pl.params.accel_max == 2.5  # an invalid update keeps the current set
    pl.set_params(PDMParams(lateral_offsets=[1.5]))
    pl.compute_trajectory(planner_input(ego_state(51.0), observation([]), iteration=1))
    assert pl.last_result is not None and len(pl.last_result.proposals) == 10


def test_report_is_json_safe_and_complete() -> None:
    pl = _planner()
    pl.compute_trajectory(planner_input(ego_state(50.0), observation([])))
    rep = json.loads(json.dumps(pl.report(), allow_nan=False))
    assert rep["best_proposal"] == 4 and rep["emergency_brake"] is False
    assert len(rep["proposals"]) == 15
    keys = {"score", "no_collision", "drivable_area", "driving_direction", "progress", "ttc",
            "comfortable", "lateral_offset", "speed_limit_fraction", "accel_max"}
    assert keys <= set(rep["proposals"][0])
    assert rep["proposals"][0]["time_to_at_fault_collision_s"] == "inf"


def test_emergency_brake_fires_and_can_be_disabled() -> None:
    obs = observation([("car", ObjectType.VEHICLE, [56.9, -1.75, 0.0, 4.6, 1.9, 0.0, 0.0])])
    inp = planner_input(ego_state(50.0, speed=4.0), obs)
    r = _planner().evaluate(inp)
    assert r.emergency_brake and "collision" in r.brake.reason
    assert np.all(r.idm_velocity == 0)
    off = _planner().evaluate(inp, {"emergency_brake": False})
    assert not off.emergency_brake and "disabled" in off.brake.reason


def test_red_light_becomes_a_lead() -> None:
    road = straight_road(signalised=True)
    pl = PDMClosedPlanner()
    pl.initialize(road.initialization())
    red = {"c0": TrafficLightStatus.RED, "c1": TrafficLightStatus.RED}
    r = pl.evaluate(planner_input(ego_state(175.0), observation([]), red))
    green = pl.evaluate(planner_input(ego_state(175.0), observation([]),
                                      {"c0": TrafficLightStatus.GREEN}))
    assert r.scores.progress_raw_m.max() < green.scores.progress_raw_m.max() - 10.0


def test_planner_errors() -> None:
    with pytest.raises(RuntimeError, match="initialize"):
        PDMClosedPlanner().evaluate(planner_input(ego_state(50.0)))
    pl = _planner()
    bad = ego_state(50.0)
    bad[0] = np.nan
    with pytest.raises(ValueError, match="finite"):
        pl.evaluate(planner_input(bad))
    with pytest.raises(TypeError):
        PDMClosedPlanner(config="faithful")  # type: ignore[arg-type]


def test_fixed_preset_and_factory() -> None:
    pl = make_pdm_closed("fixed", params={"accel_max": 2}, quirks={"lead_buffer_leak": True})
    assert pl.config.name == "fixed" and pl.config.quirks.lead_buffer_leak
    assert pl.params.accel_max == 2.0
    pl.initialize(ROAD.initialization())
    for k in range(3):  # paths are rebuilt every step in the fixed preset
        pl.compute_trajectory(planner_input(ego_state(50.0 + k), traffic(10, 50.0), iteration=k))
    assert pl.iteration == 3
    with pytest.raises(ValueError, match="preset"):
        make_pdm_closed("fast")
    from llm_assist.planners.registry import make_planner

    assert isinstance(make_planner("pdm_closed", preset="fixed"), PDMClosedPlanner)
    assert FIXED.quirks.persistent_ignore_lists is False


def test_sweep_spec_counts_and_order() -> None:
    assert PAPER_SWEEP.num_policies == 1215 and PAPER_SWEEP.num_proposals == 8505
    pol = SweepSpec(speed_limit_fraction=(0.5, 1.0), accel_max=(1.0, 2.0)).policies()
    np.testing.assert_array_equal(pol.speed_limit_fraction, [0.5, 0.5, 1.0, 1.0])
    np.testing.assert_array_equal(pol.accel_max, [1.0, 2.0, 1.0, 2.0])
    assert resolve_sweep("paper_8505") is PAPER_SWEEP
    assert resolve_sweep({"accel_max": [1.0, 2.0]}).num_proposals == 30
    with pytest.raises(ValueError, match="unknown sweep"):
        resolve_sweep("huge")
    with pytest.raises(ValueError, match="accel_max"):
        SweepSpec(accel_max=(-1.0,))


def test_small_sweep_is_scored_in_one_batch() -> None:
    pl = _planner()
    inp = planner_input(ego_state(60.0), traffic(20, 60.0, seed=2))
    spec = SweepSpec(lateral_offsets=(-1.0, 1.0), headway_time=(1.0, 2.0),
                     decel_max=(2.0, 4.0))
    r = evaluate_sweep(pl, inp, spec)
    assert len(r.scores.total) == 3 * 5 * 2 * 2 and r.params is None
    assert pl.iteration == 0
    default = evaluate_sweep(pl, inp, SweepSpec())
    np.testing.assert_allclose(default.scores.total, pl.evaluate(inp).scores.total)


@pytest.mark.slow
def test_paper_sweep_8505_proposals() -> None:
    pl = _planner()
    r = evaluate_sweep(pl, planner_input(ego_state(60.0), traffic(50, 60.0, seed=1)))
    assert len(r.scores.total) == 8505 and 0 <= r.best_index < 8505
    assert np.all(np.isfinite(r.trajectory.states))


@pytest.mark.parametrize("leak", [True, False])
def test_scalar_and_vectorised_lead_search_agree(leak: bool, monkeypatch: pytest.MonkeyPatch
                                                 ) -> None:
    from llm_assist.planners.pdm import proposals as proposals_module

    cfg = FAITHFUL.with_quirks(lead_buffer_leak=leak)
    road = straight_road(signalised=True)
    objs = traffic(40, 170.0, seed=11, n_cones=5)
    inp = planner_input(ego_state(170.0), objs, {"c0": TrafficLightStatus.RED})

    def run() -> np.ndarray:
        pl = PDMClosedPlanner(cfg)
        pl.initialize(road.initialization())
        r = pl.evaluate(inp)
        return np.concatenate([r.simulated.ravel(), r.scores.total])

    monkeypatch.setattr(proposals_module, "SCALAR_LEAD_ROWS", 64)
    scalar = run()
    monkeypatch.setattr(proposals_module, "SCALAR_LEAD_ROWS", 0)
    vector = run()
    np.testing.assert_allclose(scalar, vector, atol=1e-8)
