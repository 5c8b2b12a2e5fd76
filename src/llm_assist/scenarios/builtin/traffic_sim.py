"""Traffic that moves like traffic: a vectorised longitudinal simulation along lane paths.

Every vehicle (the expert ego included, as row 0 when present) follows a fixed path -- lane
baselines through connectors, lane changes blended in laterally -- and its speed comes from the
Intelligent Driver Model (Treiber et al. 2000), evaluated for all vehicles at once each 0.1 s
step. What a vehicle reacts to:

* the nearest object in its corridor ahead (any vehicle, pedestrian or static object whose box
  centre lies within the two half widths of its path), found for all pairs at once
  (``traffic_corridor``);
* red lights (and yellow, when it can still stop comfortably) at the start of signalised
  connectors on its path, stop signs (stop, dwell, then go), scripted holds (stand still until
  a time) (``traffic_stops``);
* crossing and merging conflicts with other vehicles (priority by class, commitment and
  arrival time, with hysteresis) and pedestrians on its path (they always have right of way)
  (``traffic_conflicts``).

Pedestrians and static objects (parked cars, cones) follow precomputed trajectories
(``traffic.FixedObject``); they do not react.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from llm_assist.core.geometry import wrap_angle
from llm_assist.core.idm import idm_interaction_term
from llm_assist.core.indices import AgentIndex
from llm_assist.core.units import DT_S
from llm_assist.scenarios.builtin.traffic import FixedObject, Vehicle
from llm_assist.scenarios.builtin.traffic_conflicts import (
    VehicleConflicts,
    find_conflicts,
    find_pedestrian_conflicts,
    resolve_conflicts,
    resolve_pedestrian_conflicts,
)
from llm_assist.scenarios.builtin.traffic_corridor import (
    LOOKAHEAD_M,
    WINDOW_STEP_M,
    Obstacles,
    PackedPaths,
    corridor_leaders,
    pack_paths,
)
from llm_assist.scenarios.builtin.traffic_stops import OwnStops
from llm_assist.world.map import Map

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
IntArray = npt.NDArray[np.int64]
Leaders = tuple[IntArray, FloatArray, FloatArray]
"""``(vehicle, bumper gap, leader speed)`` for each object a vehicle follows."""


@dataclass(frozen=True)
class SimResult:
    """Outcome of a simulation over ``T`` samples.

    Attributes:
        s: ``(T, D)`` arc length of each vehicle along its path (rear axle for the ego).
        v: ``(T, D)`` speed.
        a: ``(T, D)`` acceleration applied after each sample (0 at the end).
        alive: ``(T, D)`` the vehicle is on the map.
        states: ``(T, D, 7)`` box states (``AgentIndex``).
    """

    s: FloatArray
    v: FloatArray
    a: FloatArray
    alive: BoolArray
    states: FloatArray


@dataclass(frozen=True)
class _Fleet:
    """The vehicles' constants, one entry per vehicle."""

    length: FloatArray
    width: FloatArray
    off: FloatArray  # path point to box centre (the ego's rear axle), 0 for the others
    acc_max: FloatArray
    dec: FloatArray
    brake: FloatArray
    headway: FloatArray
    s0_gap: FloatArray
    delta: FloatArray
    yellow: FloatArray
    jerk: FloatArray
    lat_margin: FloatArray
    spawn_t: FloatArray
    ignore_conf: BoolArray
    prio_class: IntArray

    @staticmethod
    def of(vehicles: Sequence[Vehicle]) -> _Fleet:
        return _Fleet(
            length=np.array([veh.length_m for veh in vehicles]),
            width=np.array([veh.width_m for veh in vehicles]),
            off=np.array([veh.center_offset_m for veh in vehicles]),
            acc_max=np.array([veh.driver.accel_mps2 for veh in vehicles]),
            dec=np.array([veh.driver.decel_mps2 for veh in vehicles]),
            brake=np.array([veh.driver.max_brake_mps2 for veh in vehicles]),
            headway=np.array([veh.driver.headway_s for veh in vehicles]),
            s0_gap=np.array([veh.driver.min_gap_m for veh in vehicles]),
            delta=np.array([veh.driver.delta for veh in vehicles]),
            yellow=np.array([veh.driver.yellow_decel_mps2 for veh in vehicles]),
            jerk=np.array([veh.driver.jerk_mps3 or np.inf for veh in vehicles]),
            lat_margin=np.array([veh.driver.lateral_margin_m for veh in vehicles]),
            spawn_t=np.array([veh.spawn_s for veh in vehicles]),
            ignore_conf=np.array([veh.ignore_conflicts for veh in vehicles]),
            prio_class=np.array([veh.priority for veh in vehicles]),
        )


@dataclass(frozen=True)
class _Reactions:
    """What the vehicles react to in one step: the strongest IDM interaction term and the
    deceleration that kinematically suffices for the worst obstacle, per vehicle."""

    interaction: FloatArray
    need: FloatArray

    def add(self, i: IntArray, term: FloatArray, decel: FloatArray) -> None:
        np.maximum.at(self.interaction, i, term)
        np.maximum.at(self.need, i, decel)


def simulate(
    vehicles: Sequence[Vehicle],
    fixed: Sequence[FixedObject],
    light_ids: Sequence[str],
    light_status: npt.NDArray[np.int8],
    num_samples: int,
    dt_s: float = DT_S,
    lane_map: Map | None = None,
) -> SimResult:
    """Simulate every vehicle over ``num_samples`` samples.

    Args:
        vehicles: The driven vehicles (D >= 1).
        fixed: Objects on precomputed trajectories, ``(T, 7)`` states each.
        light_ids: Connector ids of ``light_status``'s columns.
        light_status: ``(T, M)`` ``TrafficLightStatus`` codes.
        num_samples: T.
        dt_s: Step.
        lane_map: The map the vehicles' ``lanes`` refer to (for crossing and merge conflicts).
    """
    t_n = num_samples
    d_n = len(vehicles)
    packed = pack_paths(vehicles)
    fleet = _Fleet.of(vehicles)
    scale = _speed_scale(vehicles, t_n, dt_s)
    obstacles = Obstacles.of(fleet.length, fleet.width, fixed, t_n)
    own_stops = OwnStops.of(vehicles, light_ids)
    conf = find_conflicts(vehicles, lane_map) if d_n > 1 else VehicleConflicts.empty()
    ped = find_pedestrian_conflicts(vehicles, fixed, t_n)

    s = np.array([veh.s_m for veh in vehicles], dtype=np.float64)
    v = np.array([veh.v_mps for veh in vehicles], dtype=np.float64)
    a_prev = np.zeros(d_n)
    spawned = fleet.spawn_t <= 0.0
    finished = np.zeros(d_n, bool)
    out_s = np.zeros((t_n, d_n))
    out_v = np.zeros((t_n, d_n))
    out_a = np.zeros((t_n, d_n))
    out_alive = np.zeros((t_n, d_n), bool)
    out_states = np.zeros((t_n, d_n, len(AgentIndex)))
    win = np.arange(0.0, LOOKAHEAD_M, WINDOW_STEP_M)
    lead: Leaders | None = None
    v_prev = v

    for t in range(t_n):
        time_s = t * dt_s
        xy, hdg = packed.pose(s)
        alive = _spawn(spawned, finished, fleet, time_s, xy)
        centre = xy + fleet.off[:, None] * np.column_stack([np.cos(hdg), np.sin(hdg)])
        out_s[t], out_v[t], out_alive[t] = s, v, alive
        _box_states(out_states[t], centre, hdg, v, fleet)
        if t == t_n - 1:
            break

        s_c = s + fleet.off  # centre arc length along the (rear-axle) path
        front = s_c + fleet.length / 2
        react = _Reactions(np.zeros(d_n), np.zeros(d_n))
        # Leaders in the corridor: searched on even steps; on odd steps the gaps are advanced
        # by the relative motion.
        if t % 2 == 0 or lead is None:
            obstacles.update(t, centre, hdg, v, alive)
            lead = corridor_leaders(packed, centre, hdg, s_c, fleet.width, fleet.length,
                                    fleet.lat_margin, alive, obstacles, win)
        else:
            li, lg, lv = lead
            lead = (li, lg + (lv - v_prev[li]) * dt_s, lv)
        _follow_leaders(react, fleet, v, lead)
        # Virtual stops: the vehicle's own, then who yields at conflicts.
        stop_at = own_stops.stop_at(light_status, t, time_s, front, v, fleet.yellow)
        own_stop = stop_at.copy()  # stops that make a vehicle "not arriving" at a conflict
        if len(conf.a):
            merges = resolve_conflicts(conf, s_c, fleet.length, v, alive, own_stop,
                                       fleet.ignore_conf, fleet.prio_class, stop_at)
            _follow_merges(react, fleet, v, merges)
        resolve_pedestrian_conflicts(ped, t, s_c, front, fleet.length, v, stop_at)
        _approach_stops(react, fleet, v, alive, front, stop_at)

        a = _acceleration(fleet, packed, scale[t], s_c, v, a_prev, react, dt_s)
        a, ds, v_new = _integrate(a, v, alive, dt_s)
        out_a[t] = a
        s = s + ds
        v_prev = v
        v = v_new
        a_prev = np.where(alive, a, 0.0)
        finished |= spawned & (s + fleet.off + fleet.length / 2 >= packed.length + 0.0) \
            & (fleet.off == 0.0)
    return SimResult(out_s, out_v, out_a, out_alive, out_states)


def _speed_scale(vehicles: Sequence[Vehicle], num_samples: int, dt_s: float) -> FloatArray:
    """``(T, D)`` factor on each vehicle's desired speed (its ``speed_scale`` knots)."""
    times = np.arange(num_samples) * dt_s
    scale = np.ones((num_samples, len(vehicles)))
    for i, veh in enumerate(vehicles):
        if veh.speed_scale:
            knots = sorted(veh.speed_scale)
            scale[:, i] = np.interp(times, [k[0] for k in knots], [k[1] for k in knots])
    return scale


def _spawn(spawned: BoolArray, finished: BoolArray, fleet: _Fleet, time_s: float,
           xy: FloatArray) -> BoolArray:
    """The vehicles on the map now: one due to appear does once its entry is clear (``spawned``
    is updated in place)."""
    pending = ~spawned & (fleet.spawn_t <= time_s + 1e-9)
    alive = spawned & ~finished
    if pending.any():
        for k in np.flatnonzero(pending).tolist():
            others = alive.copy()
            others[k] = False
            gap = np.hypot(*(xy[others] - xy[k]).T) if others.any() else np.array([np.inf])
            if gap.min() > fleet.length[k] + 6.0:
                spawned[k] = True
        alive = spawned & ~finished
    return alive


def _box_states(st: FloatArray, centre: FloatArray, hdg: FloatArray, v: FloatArray,
                fleet: _Fleet) -> None:
    """Write the vehicles' ``(D, 7)`` box states of one sample into ``st``."""
    st[:, AgentIndex.X] = centre[:, 0]
    st[:, AgentIndex.Y] = centre[:, 1]
    st[:, AgentIndex.HEADING] = wrap_angle(hdg)
    st[:, AgentIndex.LENGTH] = fleet.length
    st[:, AgentIndex.WIDTH] = fleet.width
    st[:, AgentIndex.VELOCITY_X] = v * np.cos(hdg)
    st[:, AgentIndex.VELOCITY_Y] = v * np.sin(hdg)


def _follow_leaders(react: _Reactions, fleet: _Fleet, v: FloatArray, lead: Leaders) -> None:
    """IDM following of the objects in the corridor."""
    li, lg, lv = lead
    if len(li):
        term = _idm_term(v[li], lv, lg, fleet.s0_gap[li], fleet.headway[li], fleet.acc_max[li],
                         fleet.dec[li])
        react.add(li, term, _kinematic_decel(v[li], lv, lg - fleet.s0_gap[li]))


def _follow_merges(react: _Reactions, fleet: _Fleet, v: FloatArray, merges: Leaders) -> None:
    """IDM following of the virtual leaders that merges create."""
    mv, mgap, mlead = merges
    if len(mv):
        term = _idm_term(v[mv], mlead, np.maximum(mgap, 0.05), fleet.s0_gap[mv],
                         fleet.headway[mv], fleet.acc_max[mv], fleet.dec[mv])
        react.add(mv, term, _kinematic_decel(v[mv], mlead, mgap - fleet.s0_gap[mv]))


def _approach_stops(react: _Reactions, fleet: _Fleet, v: FloatArray, alive: BoolArray,
                    front: FloatArray, stop_at: FloatArray) -> None:
    """IDM approach to each vehicle's nearest stop, as to a standing leader (0.5 m jam gap,
    half the time headway)."""
    has_stop = np.isfinite(stop_at)
    if has_stop.any():
        i_s = np.flatnonzero(has_stop & alive)
        gap_v = stop_at[i_s] - front[i_s]
        term = _idm_term(v[i_s], np.zeros(len(i_s)), gap_v, np.full(len(i_s), 0.5),
                         fleet.headway[i_s] * 0.5, fleet.acc_max[i_s], fleet.dec[i_s])
        react.add(i_s, term, _kinematic_decel(v[i_s], np.zeros(len(i_s)), gap_v - 0.5))


def _acceleration(fleet: _Fleet, packed: PackedPaths, scale_t: FloatArray, s_c: FloatArray,
                  v: FloatArray, a_prev: FloatArray, react: _Reactions, dt_s: float
                  ) -> FloatArray:
    """The IDM acceleration, bounded by what the obstacles need and jerk-limited."""
    acc_max, brake, jerk = fleet.acc_max, fleet.brake, fleet.jerk
    interaction, need = react.interaction, react.need
    # Desired speed previewed 1 s ahead, so slowing for a bend or a lower limit starts in
    # time; above it, close the excess within about half a second.
    v_des = np.maximum(packed.at(packed.vdes, s_c + v) * scale_t, 0.1)
    free = 1.0 - (np.maximum(v, 0.0) / v_des) ** fleet.delta
    free = np.where(v > v_des, np.minimum(free, -2.0 * (v - v_des) / acc_max), free)
    a_cmd = np.minimum(np.maximum(acc_max * (free - interaction), -brake), acc_max)
    # IDM over-brakes when an obstacle first appears far ahead; never brake much harder
    # than what stops (or matches the leader's speed) in the gap (the ACC model's idea),
    # or than the free-road term alone asks for (slowing for a curve or a lower limit).
    a_free = np.maximum(acc_max * free, -brake)
    bound = np.minimum(-np.minimum(np.maximum(1.5 * need, 1.0), brake), a_free)
    a_cmd = np.maximum(a_cmd, bound)
    # Jerk-limited drivers ease into acceleration; braking may ramp fast when it must.
    up = jerk * dt_s
    down = np.where(interaction > 0.9, 15.0, np.maximum(jerk, 4.0)) * dt_s
    return np.minimum(np.maximum(a_cmd, a_prev - down), a_prev + up)


def _integrate(a: FloatArray, v: FloatArray, alive: BoolArray, dt_s: float
               ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``(acceleration, distance, new speed)`` of one step: never backwards, nothing for
    vehicles off the map."""
    v_new = v + a * dt_s
    stopped = v_new < 0.0
    a = np.where(stopped, -v / dt_s, a)
    v_new = np.maximum(v_new, 0.0)
    ds = 0.5 * (v + v_new) * dt_s
    a = np.where(alive, a, 0.0)
    ds = np.where(alive, ds, 0.0)
    v_new = np.where(alive, v_new, v)
    return a, ds, v_new


def _idm_term(
    v: FloatArray, v_lead: FloatArray, gap: FloatArray, s0: FloatArray, headway: FloatArray,
    a: FloatArray, b: FloatArray,
) -> FloatArray:
    """IDM interaction term ``(s*/s)^2`` (the dynamic part of s* clamped at 0, so a faster
    leader never pulls; the gap floored at 5 cm)."""
    return idm_interaction_term(v, v_lead, gap, s0, headway, a, b, "dynamic", 0.05)


def _kinematic_decel(v: FloatArray, v_lead: FloatArray, gap: FloatArray) -> FloatArray:
    """Constant deceleration that brings ``v`` down to ``v_lead`` within ``gap`` (inf if the
    gap is gone)."""
    dv2 = np.maximum(v**2 - v_lead**2, 0.0)
    return np.where(gap > 0.1, dv2 / (2 * np.maximum(gap, 0.1)), np.inf)
