"""The calibrated suites: ``easy`` unchanged, ``val14`` and ``interplan`` experts safe, behaviours
real, extra metrics that can fail."""

from __future__ import annotations

import itertools
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from llm_assist.core.indices import AgentIndex, EgoIndex, ObjectType
from llm_assist.metrics.interplan import interplan_metrics
from llm_assist.scenarios import (
    INTERPLAN_TYPES,
    SCENARIO_TYPES,
    SUITES,
    generate_scenario,
    scenario_token,
    suite_plan,
    suite_types,
)
from llm_assist.scenarios.builtin import situations
from llm_assist.scenarios.builtin.calibrated import behaviours as bh
from llm_assist.scenarios.builtin.calibrated.val14 import MIX
from llm_assist.world.files import scenario_to_bytes
from tests.scenarios import checks

SEED = 11


@pytest.fixture(scope="module")
def val14() -> list:
    """One calibrated scenario of every Val14 type."""
    return [generate_scenario(t, 0, SEED, "val14") for t in SCENARIO_TYPES]


@pytest.fixture(scope="module")
def interplan() -> list:
    """One scenario of every interPlan family."""
    return [generate_scenario(t, 0, SEED, "interplan") for t in INTERPLAN_TYPES]


def _changed(scenario_type: str, behaviour: Callable[[Any, np.random.Generator], Any],
             seeds: int) -> list[tuple[Any, Any]]:
    """``(spec, after)`` for each of ``seeds`` easy specs of the type that ``behaviour``
    changed (``after is spec`` where it does not apply)."""
    from llm_assist.scenarios.builtin import types as easy

    pairs: list[tuple[Any, Any]] = []
    for k in range(seeds):
        rng = np.random.default_rng(k)
        spec = easy.GENERATORS[scenario_type](rng)
        after = behaviour(spec, rng)
        if after is not spec:
            pairs.append((spec, after))
    return pairs


def test_suites_and_tokens() -> None:
    assert SUITES == ("easy", "val14", "interplan")
    assert set(suite_types("val14")) == set(SCENARIO_TYPES) == set(MIX)
    assert len(INTERPLAN_TYPES) >= 5
    assert scenario_token("changing_lane", 3, 4) == "changing_lane-3-004"
    assert scenario_token("changing_lane", 3, 4, "val14") == "val14-changing_lane-3-004"
    assert len(suite_plan(2, suite="interplan")) == 2 * len(INTERPLAN_TYPES)
    with pytest.raises(ValueError, match="unknown built-in suite"):
        generate_scenario("changing_lane", 0, 0, "nuplan")
    with pytest.raises(ValueError, match="in suite 'val14'"):
        suite_plan(1, types=["hard_cones_intruding_lane"], suite="val14")


def test_easy_is_the_default_and_unchanged() -> None:
    a = generate_scenario("following_lane_with_lead", 1, 5)
    b = generate_scenario("following_lane_with_lead", 1, 5, "easy")
    assert scenario_to_bytes(a) == scenario_to_bytes(b)
    assert "suite" not in a.metadata and a.metadata["generator"] == "builtin-1"
    c = generate_scenario("following_lane_with_lead", 1, 5, "val14")
    assert c.metadata["suite"] == "val14" and c.token.startswith("val14-")
    assert scenario_to_bytes(c) != scenario_to_bytes(a)


def test_calibrated_is_deterministic() -> None:
    a = generate_scenario("near_multiple_vehicles", 2, SEED, "val14")
    b = generate_scenario("near_multiple_vehicles", 2, SEED, "val14")
    assert scenario_to_bytes(a) == scenario_to_bytes(b)


def test_val14_experts_are_safe_and_on_the_road(val14: list) -> None:
    for s in val14:
        assert not checks.collisions(s), (s.token, checks.collisions(s)[:3])
        assert checks.min_clearance(s) > 0.2, s.token
        assert checks.max_off_drivable(s) < 0.1, s.token
        assert situations.PREDICATES[s.scenario_type](s), s.token
        e = s.expert_iterations
        assert e[:, EgoIndex.ACCELERATION_X].min() > -4.05, s.token
        assert not checks.red_light_violations(s), s.token


def test_val14_experts_drive_like_people(val14: list) -> None:
    """Desired speeds drawn from ``EXPERT_SPEED`` (slow types: below 0.98), and free-flowing
    experts actually drive at or above the limit."""
    for s in val14:
        f = s.metadata["expert_speed_factor"]
        assert f <= 0.98 or bh.EXPERT_SPEED.lo <= f <= bh.EXPERT_SPEED.hi, (s.token, f)
    fast = [s for s in val14 if s.scenario_type == "high_magnitude_speed"]
    v = fast[0].expert_iterations[:, EgoIndex.VELOCITY_X]
    limit = situations.speed_limit_at_ego(fast[0])[fast[0].num_history:]
    assert np.nanmax(v / limit) > 0.97


def test_interplan_experts_are_safe_and_pass_their_metric(interplan: list) -> None:
    for s in interplan:
        assert not checks.collisions(s), (s.token, checks.collisions(s)[:3])
        assert checks.max_off_drivable(s) < 0.1, s.token
        spec = s.metadata["interplan"]
        got = interplan_metrics(s, s.ego_states[s.num_history:])
        if "metric" in spec:
            name = spec["metric"]
            assert got == {name: 1.0}, (s.token, got)
            # An ego that never moves fails it, and so does a colliding one.
            stand = interplan_metrics(s, s.ego_states[s.num_history:s.num_history + 1])
            assert stand == {name: 0.0}
            assert interplan_metrics(s, s.ego_states, collision_free=False) == {name: 0.0}
        else:
            assert got == {} and spec["variant"] in ("conservative", "assertive", "mixed")


def test_cut_in_ends_in_front_of_the_expert() -> None:
    pairs = _changed("high_magnitude_speed", bh.cut_in, 6)
    for spec, after in pairs:
        veh = after.vehicles[-1]
        assert veh.token.startswith("cutin_") and veh.essential
        ego_lanes = set(spec.ego.lanes)
        assert set(veh.lanes) & ego_lanes and not set(veh.lanes) <= ego_lanes
        # Its path ends on the expert's path.
        end = veh.path.xy[-1]
        s_on = spec.ego.path.project(end)
        assert np.hypot(*(spec.ego.path.interpolate(s_on)[:2] - end)) < 0.5
    assert len(pairs) >= 3


def test_parallel_lanes_needs_a_neighbour() -> None:
    from llm_assist.scenarios.builtin import maps
    from llm_assist.scenarios.builtin.map_builder import MapBuilder

    b = MapBuilder("t")
    road = maps.add_road(b, "r", maps.straight_ref(200.0), fwd_lanes=[2], bwd_lanes=1,
                         lane_width_m=3.5, speed_limit_mps=13.0)
    m = b.build()
    left, right = road.fwd[0][0], road.fwd[0][1]
    assert bh.parallel_lanes(m, [right], -1) == [left]
    assert bh.parallel_lanes(m, [left], -1) is None


def test_docs_list_the_behaviour_mix() -> None:
    """docs/scenarios.md carries the probabilities of ``val14.MIX`` as they are in the code."""
    from pathlib import Path

    from llm_assist.scenarios.builtin.calibrated.val14 import OPTIONAL, OPTIONAL_4

    doc = (Path(__file__).resolve().parents[2] / "docs" / "scenarios.md").read_text()
    names = list(OPTIONAL) + list(OPTIONAL_4)
    assert "| type | " + " | ".join(names) + " |" in doc
    for t, mix in MIX.items():
        row = f"| `{t}` | " + " | ".join(f"{mix[n]:.1f}" if n in mix else "–" for n in names)
        assert row + " |" in doc, row
    for name in INTERPLAN_TYPES:
        assert f"| `{name}` |" in doc, name


def test_cli_lists_and_shows_other_suites() -> None:
    from typer.testing import CliRunner

    from llm_assist.cli import app

    res = CliRunner().invoke(app, ["scenarios", "list", "--suite", "interplan", "--per-type", "2"])
    assert res.exit_code == 0, res.output
    assert "construction_zone" in res.output and f"{2 * len(INTERPLAN_TYPES)} scenarios" in res.output
    res = CliRunner().invoke(app, ["scenarios", "show", "val14-changing_lane-3-001"])
    assert res.exit_code == 0, res.output
    assert "val14-changing_lane-3-001" in res.output
    bad = CliRunner().invoke(app, ["scenarios", "list", "--suite", "nuplan"])
    assert bad.exit_code == 2 and "unknown built-in suite" in bad.output


def test_all_way_stop_makes_major_drivers_stop() -> None:
    """At a stop-sign junction the major-road drivers that can still stop get a stop sign and
    lose their right of way; signalised junctions are left alone."""
    from llm_assist.scenarios.builtin import types as easy

    done = signalised = 0
    for k in range(12):
        rng = np.random.default_rng(k)
        spec = easy.GENERATORS["starting_left_turn"](rng)
        after = bh.all_way_stop(spec, rng)
        if spec.light_ids:
            assert after is spec
            signalised += 1
            continue
        if after is spec:
            continue
        changed = [(a, b) for a, b in zip(spec.vehicles, after.vehicles, strict=True) if a != b]
        assert len(changed) == after.details["all_way_stop"] > 0
        for old, new in changed:
            assert old.priority == 1 and not old.stop_signs
            assert new.priority == 0 and len(new.stop_signs) == 1
            line, dwell = new.stop_signs[0]
            assert bh.STOP_DWELL.lo <= dwell <= bh.STOP_DWELL.hi
            room = line - new.s_m - new.length_m / 2
            assert room >= new.v_mps**2 / (2 * bh.STOP_DECEL_MPS2) + 1.0
        done += 1
    assert done >= 2 and signalised >= 2


def test_human_traffic_pulls_away_harder_than_reactive_agents() -> None:
    from llm_assist.scenarios.builtin import types as easy

    rng = np.random.default_rng(3)
    spec = easy.GENERATORS["stationary_in_traffic"](rng)
    after = bh.human_traffic(spec, rng)
    accel = [v.driver.accel_mps2 for v in after.vehicles]
    assert min(accel) >= bh.TRAFFIC_ACCEL.lo
    assert all(b.driver.accel_mps2 >= a.driver.accel_mps2
               for a, b in zip(spec.vehicles, after.vehicles, strict=True))


def test_interplan_stopped_vehicle_stays_put_under_reactive_agents() -> None:
    """The warning triangle keeps the stopped vehicle where it is when it becomes a reactive
    IDM agent (without it the agent drives off and the family is easy in CLS-R)."""
    from llm_assist.sim.agents.idm import IDMAgents

    s = generate_scenario("stopped_vehicle", 0, SEED, "interplan")
    tri = s.tracks.tokens.index("triangle_000")
    blocker = next(t for t in s.tracks.tokens if t.startswith("parked_"))
    agents = IDMAgents()
    agents.reset(s)
    assert blocker in agents.spawned
    start = agents.observation().states[agents.observation().tokens.index(blocker)].copy()
    ego = s.expert_iterations
    for i in range(40):
        agents.update(i, i + 1, ego[i])
    obs = agents.observation()
    now = obs.states[obs.tokens.index(blocker)]
    assert np.hypot(*(now[:2] - start[:2])) < 0.05
    assert s.tracks.types[tri] == ObjectType.TRAFFIC_CONE


VAL14_3_SHA256 = {
    ("stopping_with_lead", 0, 11): "e70b4c803325472dc7bfb4caa0fbf20f8366ef54b650badf0251857ab11eac93",
    ("near_multiple_vehicles", 1, 11): "9acc78e4ea7208f170cef71d0a4abdcd8e014eca5ad00132401d174e2cb67407",
    ("starting_left_turn", 0, 7): "e86fe4b785be8f0d1856d8aa5df3079541bfce69cf7395d9f36bd3333c5cf0b6",
}
"""Hashes of scenario files as ``val14-3`` wrote them (recorded before ``val14-4`` existed)."""


def test_val14_3_stays_reproducible() -> None:
    """``version="val14-3"`` gives byte-identical files to what that version wrote; the
    current version is the default and unknown versions are refused."""
    import hashlib

    from llm_assist.scenarios.builtin.suite import REPRODUCIBLE_VERSIONS, SUITE_VERSIONS

    assert REPRODUCIBLE_VERSIONS["val14"][-1] == SUITE_VERSIONS["val14"] == "val14-4"
    for (t, i, seed), digest in VAL14_3_SHA256.items():
        s = generate_scenario(t, i, seed, "val14", version="val14-3")
        assert hashlib.sha256(scenario_to_bytes(s)).hexdigest() == digest, (t, i, seed)
    assert generate_scenario("stopping_with_lead", 0, 11, "val14").metadata["generator"] == "val14-4"
    with pytest.raises(ValueError, match="cannot reproduce version"):
        generate_scenario("stopping_with_lead", 0, 11, "val14", version="val14-2")


def test_tight_queue_closes_up_a_standing_queue() -> None:
    """Standing vehicles ahead of the expert end under nuPlan's 1 m IDM jam gap from the one
    in front (the front one stays), and keep that gap as their own jam distance."""
    pairs = _changed("stationary_in_traffic", bh.tight_queue, 8)
    for spec, after in pairs:
        chain = [k for k, _ in bh._ahead_on_path(after)
                 if after.vehicles[k].v_mps < bh.QUEUE_STANDING_MPS]
        front = after.vehicles[chain[0]]
        assert front == spec.vehicles[chain[0]]
        for a, b in itertools.pairwise(chain[:after.details["tight_queue"] + 1]):
            va, vb = after.vehicles[a], after.vehicles[b]
            ca = float(after.ego.path.project(va.path.interpolate(va.s_m)[:2]))
            cb = float(after.ego.path.project(vb.path.interpolate(vb.s_m)[:2]))
            gap = ca - va.length_m / 2 - (cb + vb.length_m / 2)
            assert bh.QUEUE_GAP.lo - 0.05 <= gap <= bh.QUEUE_GAP.hi + 0.05, gap
            assert vb.driver.min_gap_m <= bh.QUEUE_GAP.hi
    assert len(pairs) >= 3


def test_obstruction_reaches_into_the_lane_and_the_expert_clears_it() -> None:
    """The object is a static generic object that a centred ego's footprint would hit; the
    calibrated expert passes it with the nudge clearance."""
    import shapely

    from llm_assist.core.geometry import box_corners

    done = 0
    for k in range(10):
        s = generate_scenario("high_lateral_acceleration", k, 3, "val14")
        if "obstruction" not in s.metadata["behaviours"]:
            continue
        j = s.tracks.tokens.index("obstacle_000")
        assert s.tracks.types[j] == ObjectType.GENERIC_OBJECT
        st = s.tracks.states[:, j]
        assert np.ptp(st[:, :2], axis=0).max() == 0.0
        pen = s.metadata["obstruction"]["penetration_m"]
        assert bh.OBSTRUCTION_PENETRATION.lo <= pen <= bh.OBSTRUCTION_PENETRATION.hi
        assert checks.min_clearance(s) > 0.6
        # An ego box centred on the lane baseline beside it overlaps it by the penetration.
        poses = [la.baseline.interpolate(la.baseline.project(st[0, :2]))
                 for la in s.map.lanes.values() if not la.is_connector]
        aligned = [q for q in poses if np.cos(q[2] - st[0, AgentIndex.HEADING]) > 0.9]
        pose = min(aligned, key=lambda q: float(np.hypot(*(q[:2] - st[0, :2]))))
        ego = shapely.Polygon(box_corners(pose[None], np.array([2.0]),
                                          np.array([s.vehicle.width_m]))[0])
        obj = shapely.Polygon(box_corners(st[:1, :3], st[:1, AgentIndex.LENGTH],
                                          st[:1, AgentIndex.WIDTH])[0])
        assert ego.intersects(obj)
        done += 1
    assert done >= 1


def test_no_turn_on_red_holds_the_whole_lane() -> None:
    """While the expert's connector is red, so is every other connector out of its lane (a
    reactive agent stopped there finds no green route to turn off on); nothing else changes."""
    from llm_assist.core.indices import TrafficLightStatus as TL

    pairs = _changed("stopping_with_lead", bh.no_turn_on_red, 12)
    for spec, after in pairs:
        ids = list(spec.light_ids)
        mine = next(c for c in spec.ego.lanes if c in ids)
        into = next(i for i in spec.ego.lanes if mine in spec.map.lanes[i].outgoing)
        cols = [ids.index(c) for c in spec.map.lanes[into].outgoing if c in ids]
        red = spec.light_status[:, ids.index(mine)] == TL.RED
        assert (after.light_status[np.ix_(red, cols)] == TL.RED).all()
        assert np.array_equal(after.light_status[~red], spec.light_status[~red])
        rest = [j for j in range(len(ids)) if j not in cols]
        assert np.array_equal(after.light_status[:, rest], spec.light_status[:, rest])
    assert len(pairs) >= 2
