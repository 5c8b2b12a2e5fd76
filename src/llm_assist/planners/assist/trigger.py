"""When to call the LLM: thresholds on PDM's predicted scores plus optional absolute triggers.

Score triggers (the paper's gate) compare PDM's *best* proposal with thresholds: its total
predicted score and its sub-scores (collision, drivable, direction, TTC, comfort, progress).
PDM's progress is relative to its best proposal (and set to 1 for all when none moves more than
0.1 m), so a car stuck behind an obstacle can score 1.0 and never call the LLM. Two absolute
triggers cover that (both off in the paper preset):

* **stuck**: the ego has been slower than ``stuck_speed_mps`` for ``stuck_time_s`` while its
  route is free (no red light on the route within ``free_route_lookahead_m`` ahead, and the
  mission goal farther than ``goal_radius_m``);
* **emergency brake**: PDM's emergency brake fired this step.

Two stall triggers (the ``embedded`` and ``improved`` presets) fire before the ego has stopped
for long, from the ego lane's state along the route (:func:`compact.ego_lane_state`):

* **blocked**: a static object (cone, barrier, sign, object) or a vehicle that has stood still
  for ``static_vehicle_s`` blocks the ego lane (too little free width beside it) within
  ``blocked_within_m``, and PDM's plan stops behind it (its progress over the horizon ends
  within ``blocked_margin_m`` of the obstacle's near end) or the ego crawls below
  ``stuck_speed_mps``;
* **low progress**: PDM's plan moves less than ``progress_ratio_below`` x the distance the free
  route allows over the horizon (the speed limit's distance, shortened by a red light ahead and
  by agents in the lane, but not by stopped static objects), when that distance is at least
  ``min_free_m``.

Two hazard triggers (same presets) fire on what PDM's 4 s constant-velocity scoring cannot see
(:mod:`hazards`): PDM's plan arrives at a sharp bend ahead faster than the comfortable bend speed
by more than ``bend_margin_mps`` (**bend**), or passes a pedestrian or cyclist beside the ego
lane faster than ``roadside_pass_mps`` (**roadside**). A candidate clears them when the same
check passes on its plan. Hazard calls are asked for a slower plan, so PAR compares their
candidates by their own evaluation (see ``AssistConfig.comparison``).

Every decision lists all the reasons that fired, in a fixed order, for the reasoning log.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from llm_assist.core.geometry import to_local
from llm_assist.core.indices import AgentIndex, EgoIndex, TrafficLightStatus
from llm_assist.core.vehicle import PACIFICA
from llm_assist.planners.assist.compact import CompactConfig, EgoLaneState, ego_lane_state
from llm_assist.planners.assist.hazards import arrival_excess, bend_excess, plan_profile
from llm_assist.planners.assist.pdm_view import PDMOutcome, ProposalScores
from llm_assist.sim.planner import PlannerInitialization, PlannerInput

__all__ = ["HAZARDS", "Trigger", "TriggerConfig", "TriggerDecision", "TriggerReason"]

HAZARDS = frozenset({"bend", "roadside"})
"""The hazard triggers' names (their calls want a slower plan)."""

_METRIC_FIELDS = (
    ("collision", "collision_below"),
    ("drivable", "drivable_below"),
    ("direction", "direction_below"),
    ("ttc", "ttc_below"),
    ("comfort", "comfort_below"),
    ("progress", "progress_below"),
)


@dataclass(frozen=True, slots=True)
class TriggerConfig:
    """Thresholds of the invocation policy; ``None`` disables a trigger.

    A score trigger fires when the best proposal's value is strictly below its threshold.

    Attributes:
        total_below: On the total predicted score.
        collision_below: On the no-at-fault-collision sub-score (1, 0.5 static object, 0).
        drivable_below: On drivable-area compliance (1 or 0).
        direction_below: On driving-direction compliance (1, 0.5, 0).
        ttc_below: On time-to-collision (1 or 0).
        comfort_below: On comfort (1 or 0).
        progress_below: On normalised progress.
        stuck_speed_mps: Speed below which the ego counts as stopped (None: no stuck trigger).
        stuck_time_s: How long it must be stopped.
        free_route_lookahead_m: Red lights on the route this far ahead make the route not free.
        goal_radius_m: Within this distance of the mission goal, stopping is expected.
        on_emergency_brake: Fire when PDM's emergency brake fired.
        blocked_within_m: Fire when a static obstacle blocks the ego lane this close ahead and
            PDM stops behind it (None: off).
        blocked_margin_m: PDM's plan counts as stopping behind the obstacle when it ends
            within this distance of it [m].
        static_vehicle_s: A vehicle counts as a static obstacle after standing still this long.
        progress_ratio_below: Fire when PDM's plan moves less than this fraction of what the
            free route allows (None: off).
        min_free_m: ... and only when the free route allows at least this much [m].
        bend_margin_mps: Fire when PDM's plan reaches a sharp bend ahead this much faster
            than its comfortable speed (None: off) [m/s].
        bend_lat_accel_mps2: The lateral acceleration that speed is computed for
            (``sqrt(a x radius)``; None: the compact scene's comfortable one, so the trigger and
            the prompt agree) [m/s^2].
        roadside_pass_mps: Fire when PDM's plan passes a pedestrian or cyclist beside the
            ego lane faster than this (None: off) [m/s].
        hazard_decel_mps2: Beyond the plan's horizon, its end speed is braked at this rate
            until the hazard [m/s^2].
        always: Fire on every step (LLM-only planner, tests).
    """

    total_below: float | None = 0.8
    collision_below: float | None = 1.0
    drivable_below: float | None = 1.0
    direction_below: float | None = None
    ttc_below: float | None = 1.0
    comfort_below: float | None = 1.0
    progress_below: float | None = None
    stuck_speed_mps: float | None = None
    stuck_time_s: float = 3.0
    free_route_lookahead_m: float = 30.0
    goal_radius_m: float = 5.0
    on_emergency_brake: bool = False
    blocked_within_m: float | None = None
    blocked_margin_m: float = 3.0
    static_vehicle_s: float = 5.0
    progress_ratio_below: float | None = None
    min_free_m: float = 20.0
    bend_margin_mps: float | None = None
    bend_lat_accel_mps2: float | None = None
    roadside_pass_mps: float | None = None
    hazard_decel_mps2: float = 2.0
    always: bool = False

    def __post_init__(self) -> None:
        for name in ("total_below", *(f for _, f in _METRIC_FIELDS)):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and 0.0 <= v <= 1.0 + 1e-9):
                raise ValueError(f"TriggerConfig.{name} must be in [0, 1] or None, got {v}")
        if self.stuck_speed_mps is not None and not (
            math.isfinite(self.stuck_speed_mps) and self.stuck_speed_mps > 0
        ):
            raise ValueError("stuck_speed_mps must be > 0 or None")
        for name in ("blocked_within_m", "progress_ratio_below", "roadside_pass_mps",
                     "bend_lat_accel_mps2"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v > 0):
                raise ValueError(f"TriggerConfig.{name} must be > 0 or None, got {v}")
        for name in ("stuck_time_s", "free_route_lookahead_m", "goal_radius_m",
                     "blocked_margin_m", "static_vehicle_s", "min_free_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"TriggerConfig.{name} must be >= 0, got {v}")
        if self.bend_margin_mps is not None and not math.isfinite(self.bend_margin_mps):
            raise ValueError("TriggerConfig.bend_margin_mps must be finite or None")
        if not (math.isfinite(self.hazard_decel_mps2) and self.hazard_decel_mps2 > 0):
            raise ValueError("TriggerConfig.hazard_decel_mps2 must be > 0")


@dataclass(frozen=True, slots=True)
class TriggerReason:
    """One trigger that fired.

    Attributes:
        name: ``"total"``, a metric name, ``"stuck"``, ``"emergency_brake"`` or ``"always"``.
        value: The observed value (score, seconds stuck, 1 for events).
        threshold: The threshold it crossed.
    """

    name: str
    value: float
    threshold: float

    def __str__(self) -> str:
        if self.name == "stuck":
            return f"stuck {self.value:.1f}s>={self.threshold:.1f}s"
        if self.name == "blocked":
            return f"blocked {self.value:.0f}m<={self.threshold:.0f}m"
        if self.name == "low_progress":
            return f"progress {self.value:.2f}<{self.threshold:.2f} of free route"
        if self.name in HAZARDS:
            return f"{self.name} {self.value:+.1f}m/s>{self.threshold:.1f}m/s"
        if self.name in ("emergency_brake", "always"):
            return self.name
        return f"{self.name}={self.value:.2f}<{self.threshold:.2f}"


@dataclass(frozen=True, slots=True)
class TriggerDecision:
    """The reasons that fired at one step (empty: do not call the LLM)."""

    reasons: tuple[TriggerReason, ...] = ()

    @property
    def fired(self) -> bool:
        """Whether the LLM is called."""
        return bool(self.reasons)

    @property
    def names(self) -> tuple[str, ...]:
        """Names of the reasons."""
        return tuple(r.name for r in self.reasons)

    @property
    def hazard(self) -> bool:
        """Whether a hazard trigger (bend, roadside) fired."""
        return any(r.name in HAZARDS for r in self.reasons)

    def to_list(self) -> list[dict[str, Any]]:
        """JSON-ready form."""
        return [{"name": r.name, "value": round(r.value, 6), "threshold": r.threshold,
                 "text": str(r)} for r in self.reasons]


class Trigger:
    """The invocation policy, with the little state the stuck timer needs (reset per scenario).

    Args:
        config: Thresholds.
        compact: What the lane state looks at (lookahead, comfortable bend speed, roadside
            margin): the compact scene's settings, so the triggers and the prompt agree.
    """

    def __init__(self, config: TriggerConfig | None = None,
                 compact: CompactConfig | None = None) -> None:
        self.config = config or TriggerConfig()
        self.compact = compact or CompactConfig()
        self._state: tuple[int, EgoLaneState] | None = None
        self._init: PlannerInitialization | None = None
        self._route_connectors: frozenset[str] = frozenset()
        self._below_since_us: int | None = None
        self._last_now_us: int | None = None
        self._still_since_us: dict[str, int] = {}

    def initialize(self, initialization: PlannerInitialization) -> None:
        """Start a scenario: remember the route's lane connectors and reset the stuck timer."""
        self._init = initialization
        m = initialization.map
        self._route_connectors = frozenset(
            lid for rb in initialization.route_roadblock_ids if rb in m.roadblocks
            for lid in m.roadblocks[rb].lane_ids if m.lanes[lid].is_connector
        )
        self._below_since_us = None
        self._last_now_us = None
        self._still_since_us = {}
        self._state = None

    # ----------------------------------------------------------------------------- scores

    def score_reasons(self, scores: ProposalScores) -> list[TriggerReason]:
        """The score triggers that fire for a set of proposals (its best proposal)."""
        cfg = self.config
        out: list[TriggerReason] = []
        best = scores.best_score
        if cfg.total_below is not None and best < cfg.total_below:
            out.append(TriggerReason("total", best, cfg.total_below))
        metrics = scores.best_metrics
        for metric, field_name in _METRIC_FIELDS:
            thr = getattr(cfg, field_name)
            if thr is not None and metric in metrics and metrics[metric] < thr:
                out.append(TriggerReason(metric, metrics[metric], thr))
        return out

    # ----------------------------------------------------------------------------- stuck

    def stuck_seconds(self, planner_input: PlannerInput) -> float:
        """Seconds the ego has been below the stuck speed (0 if moving or disabled).

        Uses the input buffer to look back on the first call, then a timer across steps.
        """
        v_min = self.config.stuck_speed_mps
        if v_min is None:
            return 0.0
        now = planner_input.now_us
        speeds = np.hypot(planner_input.ego_states[:, EgoIndex.VELOCITY_X],
                          planner_input.ego_states[:, EgoIndex.VELOCITY_Y])
        if speeds[-1] >= v_min:
            self._below_since_us = None
        elif self._below_since_us is None or self._last_now_us is None or now <= self._last_now_us:
            # First slow sample seen: look back through the buffer for the start of the stop.
            k = len(speeds) - 1
            while k > 0 and speeds[k - 1] < v_min:
                k -= 1
            self._below_since_us = int(planner_input.time_us[k])
        self._last_now_us = now
        return 0.0 if self._below_since_us is None else (now - self._below_since_us) / 1e6

    def route_is_free(self, planner_input: PlannerInput) -> bool:
        """No red light on the route close ahead, and the mission goal not reached."""
        cfg = self.config
        ego = planner_input.ego_state[:3]
        init = self._init
        if init is not None:
            goal = init.mission_goal
            if math.hypot(goal[0] - ego[0], goal[1] - ego[1]) <= cfg.goal_radius_m:
                return False
            for lane_id, status in planner_input.traffic_lights.items():
                if status != TrafficLightStatus.RED or lane_id not in self._route_connectors:
                    continue
                entry = init.map.lanes[lane_id].baseline.xy[0]
                local = to_local(entry, ego)
                if -2.0 <= local[0] <= cfg.free_route_lookahead_m and abs(local[1]) < 10.0:
                    return False
        return True

    # ----------------------------------------------------------------------------- stalls

    def _update_still(self, planner_input: PlannerInput) -> None:
        """When each track was first seen standing still (continuously since), from the buffer
        on first sight."""
        obs = planner_input.observation
        speed = np.hypot(obs.states[:, AgentIndex.VELOCITY_X],
                         obs.states[:, AgentIndex.VELOCITY_Y]) if len(obs) else np.zeros(0)
        still = {tok for tok, v in zip(obs.tokens, speed, strict=True) if v < 0.5}
        for tok in list(self._still_since_us):
            if tok not in still:
                del self._still_since_us[tok]
        for tok in still:
            if tok not in self._still_since_us:
                since = planner_input.now_us
                for t_us, o in zip(planner_input.time_us[::-1], planner_input.observations[::-1],
                                   strict=True):
                    idx = o.tokens.index(tok) if tok in o.tokens else -1
                    if idx < 0 or math.hypot(o.states[idx, AgentIndex.VELOCITY_X],
                                             o.states[idx, AgentIndex.VELOCITY_Y]) >= 0.5:
                        break
                    since = int(t_us)
                self._still_since_us[tok] = since

    def lane_state(self, planner_input: PlannerInput) -> EgoLaneState | None:
        """The ego lane's state at this step (computed once per step; None without a map)."""
        if self._init is None:
            return None
        now = planner_input.now_us
        if self._state is None or self._state[0] != now:
            self._state = (now, ego_lane_state(planner_input, self._init.map,
                                               self._init.route_roadblock_ids, self.compact))
        return self._state[1]

    def hazard_reasons(self, planner_input: PlannerInput, outcome: PDMOutcome
                       ) -> list[TriggerReason]:
        """The bend / roadside triggers for a plan (empty when both are off)."""
        cfg = self.config
        if cfg.bend_margin_mps is None and cfg.roadside_pass_mps is None:
            return []
        state = self.lane_state(planner_input)
        return [] if state is None else self._hazards(state, outcome)

    def _hazards(self, state: EgoLaneState, outcome: PDMOutcome) -> list[TriggerReason]:
        cfg, cc = self.config, self.compact
        s, v = plan_profile(outcome.trajectory)
        out: list[TriggerReason] = []
        if cfg.bend_margin_mps is not None:
            excess, _ = bend_excess(state.path, state.s_ego, s, v,
                                    lat_accel_mps2=(cc.comfort_lat_accel
                                                    if cfg.bend_lat_accel_mps2 is None
                                                    else cfg.bend_lat_accel_mps2),
                                    sharp_radius_m=cc.sharp_radius_m,
                                    lookahead_m=cc.lookahead_m, decel_mps2=cfg.hazard_decel_mps2)
            if excess > cfg.bend_margin_mps:
                out.append(TriggerReason("bend", excess, cfg.bend_margin_mps))
        ped = state.roadside
        if cfg.roadside_pass_mps is not None and ped is not None:
            excess = arrival_excess(s, v, ped.ahead_m, cfg.roadside_pass_mps,
                                    cfg.hazard_decel_mps2)
            if excess > 0.0:
                out.append(TriggerReason("roadside", excess, cfg.roadside_pass_mps))
        return out

    def stall_reasons(self, planner_input: PlannerInput, outcome: PDMOutcome
                      ) -> list[TriggerReason]:
        """The blocked / low-progress triggers (empty when both are off or no map is known)."""
        cfg = self.config
        if self._init is None or (cfg.blocked_within_m is None
                                  and cfg.progress_ratio_below is None):
            return []
        self._update_still(planner_input)
        state = self.lane_state(planner_input)
        assert state is not None
        xy = outcome.trajectory.states[:, :2]
        moved = float(np.sum(np.hypot(*np.diff(xy, axis=0).T)))
        out: list[TriggerReason] = []
        blocker = state.lane.blocker
        if cfg.blocked_within_m is not None and blocker is not None \
                and blocker.ahead_m <= cfg.blocked_within_m:
            static = blocker.kind not in ("vehicle", "pedestrian", "cyclist") or (
                (planner_input.now_us - self._still_since_us.get(blocker.token,
                                                                 planner_input.now_us)) / 1e6
                >= cfg.static_vehicle_s)
            stops = moved <= blocker.ahead_m + PACIFICA.front_length_m + cfg.blocked_margin_m
            v = float(np.hypot(planner_input.ego_state[EgoIndex.VELOCITY_X],
                               planner_input.ego_state[EgoIndex.VELOCITY_Y]))
            crawling = cfg.stuck_speed_mps is not None and v < cfg.stuck_speed_mps
            if static and (stops or crawling) and self.route_is_free(planner_input):
                out.append(TriggerReason("blocked", blocker.ahead_m, cfg.blocked_within_m))
        if cfg.progress_ratio_below is not None and state.free_m >= cfg.min_free_m \
                and self.route_is_free(planner_input):
            ratio = moved / state.free_m
            if ratio < cfg.progress_ratio_below:
                out.append(TriggerReason("low_progress", ratio, cfg.progress_ratio_below))
        return out

    # ----------------------------------------------------------------------------- decision

    def decide(self, planner_input: PlannerInput, outcome: PDMOutcome | None) -> TriggerDecision:
        """Which triggers fire at this step, given PDM's own result (None for LLM-only)."""
        cfg = self.config
        reasons: list[TriggerReason] = []
        if cfg.always:
            reasons.append(TriggerReason("always", 1.0, 1.0))
        if outcome is not None:
            reasons.extend(self.score_reasons(outcome.scores))
            if cfg.on_emergency_brake and outcome.scores.emergency_brake:
                reasons.append(TriggerReason("emergency_brake", 1.0, 1.0))
            reasons.extend(self.stall_reasons(planner_input, outcome))
            reasons.extend(self.hazard_reasons(planner_input, outcome))
        stuck_s = self.stuck_seconds(planner_input)
        if (cfg.stuck_speed_mps is not None and stuck_s >= cfg.stuck_time_s
                and self.route_is_free(planner_input)):
            reasons.append(TriggerReason("stuck", stuck_s, cfg.stuck_time_s))
        return TriggerDecision(tuple(reasons))

    def clears(self, decision: TriggerDecision, candidate: PDMOutcome) -> bool:
        """Whether a candidate resolves what triggered the call (ends the query loop early).

        Score triggers must not fire on the candidate; if the brake triggered, the candidate's
        brake must not fire; if the ego was stuck, the candidate must move at least 1 m; a
        hazard that fired must not fire on the candidate's plan (the step's lane state).
        """
        if self.score_reasons(candidate.scores):
            return False
        names = decision.names
        if decision.hazard and self._state is not None and any(
                r.name in names for r in self._hazards(self._state[1], candidate)):
            return False
        if "emergency_brake" in names and candidate.scores.emergency_brake:
            return False
        if "stuck" in names or "blocked" in names or "low_progress" in names:
            xy = candidate.trajectory.states[:, :2]
            if float(np.hypot(*(xy[-1] - xy[0]))) < 1.0:
                return False
        return True
