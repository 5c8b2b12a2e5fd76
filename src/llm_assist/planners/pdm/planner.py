"""``PDMClosedPlanner``: the PDM-Closed pipeline as a composition of its stages (reference ``pdm_closed_planner.py: compute_planner_trajectory``).

Per step: route correction (first iteration) -> drivable-area map -> observation and forecast ->
starting lane -> centerline and proposal paths -> IDM proposals -> LQR + bicycle simulation ->
scoring -> emergency brake -> output (best proposal extended to 8 s, or the brake trajectory).

Parameters (:class:`~llm_assist.planners.pdm.params.PDMParams`) can be changed on any step with
:meth:`PDMClosedPlanner.set_params`; proposals are rebuilt from the current centerline when the
lateral offsets change. :meth:`PDMClosedPlanner.evaluate` runs the same pipeline for another
parameter set at the current step without advancing the planner (what LLM-Assist queries), and
every step leaves a :class:`PDMStepResult` with each proposal's parameters, total score and
sub-scores, the best index and the emergency-brake decision.
"""

from __future__ import annotations

import gc
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from llm_assist.core.indices import EgoIndex
from llm_assist.core.jsonio import json_number
from llm_assist.planners.pdm.boxes import box_corners_from_rear_axle
from llm_assist.planners.pdm.brake import BrakeDecision, brake_trajectory, check_emergency_brake
from llm_assist.planners.pdm.config import FAITHFUL, PDMClosedConfig
from llm_assist.planners.pdm.drivable import DrivableAreaMap, build_drivable_area_map
from llm_assist.planners.pdm.idm import IDMPolicySet
from llm_assist.planners.pdm.observation import Forecast, build_forecast, overlapping_tokens
from llm_assist.planners.pdm.params import IDM_PARAM_NAMES, PDMParams
from llm_assist.planners.pdm.paths import PDMPath
from llm_assist.planners.pdm.proposals import ProposalGenerator, ProposalSet
from llm_assist.planners.pdm.route import Route, RouteError, correct_route, discrete_centerline
from llm_assist.planners.pdm.route import starting_lane as find_starting_lane
from llm_assist.planners.pdm.scorer import Scores, score
from llm_assist.planners.pdm.simulation import simulate_proposals
from llm_assist.planners.pdm.sweep import SweepSpec
from llm_assist.sim.planner import Planner, PlannerInitialization, PlannerInput, Trajectory
from llm_assist.world.map import Lane, Map
from llm_assist.world.scenario import Scenario

FloatArray = npt.NDArray[np.float64]

__all__ = ["PDMClosedPlanner", "PDMStepResult", "ProposalTable"]


@dataclass(frozen=True, eq=False)
class ProposalTable:
    """The parameters of every proposal of a step (``(N,)`` arrays).

    Attributes:
        lateral_idx: Path index (0 = centerline).
        longitudinal_idx: Policy index.
        lateral_offset_m: Offset of the proposal's path [m], + = left.
        fallback_target_velocity: [m/s].
        speed_limit_fraction: Fraction of the lane's limit.
        min_gap_to_lead_agent: [m].
        headway_time: [s].
        accel_max: [m/s^2].
        decel_max: [m/s^2].
        target_velocity: Free-road speed the IDM aimed at this step [m/s].
    """

    lateral_idx: npt.NDArray[np.intp]
    longitudinal_idx: npt.NDArray[np.intp]
    lateral_offset_m: FloatArray
    fallback_target_velocity: FloatArray
    speed_limit_fraction: FloatArray
    min_gap_to_lead_agent: FloatArray
    headway_time: FloatArray
    accel_max: FloatArray
    decel_max: FloatArray
    target_velocity: FloatArray

    def __len__(self) -> int:
        return len(self.lateral_idx)

    @staticmethod
    def of(proposals: ProposalSet, target_velocity: FloatArray) -> ProposalTable:
        """The table of a proposal set."""
        li = proposals.longitudinal_idx
        cols = {n: proposals.policies.column(n)[li] for n in IDM_PARAM_NAMES}
        return ProposalTable(
            lateral_idx=proposals.lateral_idx, longitudinal_idx=li,
            lateral_offset_m=proposals.offsets_m[proposals.lateral_idx],
            target_velocity=np.asarray(target_velocity, np.float64), **cols)


@dataclass(frozen=True, eq=False)
class PDMStepContext:
    """The frozen scene of one PDM step: what its proposals were simulated from and scored on.

    Attributes:
        ego_state: ``(11,)`` ego state of the step (``EgoIndex``, rear axle).
        forecast: Observed objects and their constant-velocity forecast.
        ignored: Tokens the collision and TTC checks skip (collided ids).
        drivable: Drivable-area map around the ego.
        route_lane_ids: On-route lanes and connectors.
        centerline: The centerline progress is measured on.
        scene_map: The scenario map.
    """

    ego_state: FloatArray
    forecast: Forecast
    ignored: frozenset[str]
    drivable: DrivableAreaMap
    route_lane_ids: frozenset[str]
    centerline: PDMPath
    scene_map: Map


@dataclass(frozen=True, eq=False)
class PDMStepResult:
    """Everything PDM-Closed decided at one step.

    Attributes:
        trajectory: The output trajectory (81 states at 0.1 s, rear axle).
        params: The parameter record used (None for a parameter sweep).
        proposals: Per-proposal parameters.
        scores: Per-proposal total score and sub-scores.
        best_index: ``argmax`` of the scores (ties to the lowest index).
        brake: The emergency-brake decision (``brake.triggered``: the output is the brake).
        simulated: ``(N, 41, 11)`` simulated proposal states.
        reference_poses: ``(N, 41, 3)`` IDM reference poses of the proposals.
        idm_velocity: ``(81,)`` IDM speeds of the output (zeros for a brake trajectory).
        route_roadblock_ids: The (corrected) route.
        centerline: ``(K, 3)`` raw centerline poses.
        starting_lane_id: The lane the centerline starts on.
        speed_limit_mps: The starting lane's limit (None if unknown).
        iteration: The planner's own iteration counter at this step.
        timings_s: Wall time per stage [s] (``route``, ``observation``, ``paths``,
            ``proposals``, ``simulation``, ``scoring``, ``output``).
        context: The step's frozen scene (for scoring more trajectories against it with
            :meth:`PDMClosedPlanner.score_references`).
    """

    trajectory: Trajectory
    params: PDMParams | None
    proposals: ProposalTable
    scores: Scores
    best_index: int
    brake: BrakeDecision
    simulated: FloatArray
    reference_poses: FloatArray
    idm_velocity: FloatArray
    route_roadblock_ids: tuple[str, ...]
    centerline: FloatArray
    starting_lane_id: str
    speed_limit_mps: float | None
    iteration: int
    timings_s: Mapping[str, float]
    context: PDMStepContext | None = None

    @property
    def emergency_brake(self) -> bool:
        """Whether the emergency brake produced the output."""
        return self.brake.triggered

    @property
    def best_score(self) -> float:
        """Score of the best proposal."""
        return float(self.scores.total[self.best_index])

    def proposal_records(self) -> list[dict[str, Any]]:
        """One JSON-safe dict per proposal: parameters, score and every sub-score."""
        p, s = self.proposals, self.scores
        def floats(a: Any) -> list[float]:
            out: list[float] = np.asarray(a, np.float64).tolist()
            return out

        columns: dict[str, list[Any]] = {
            "lateral_idx": p.lateral_idx.tolist(),
            "longitudinal_idx": p.longitudinal_idx.tolist(),
            "lateral_offset": floats(p.lateral_offset_m),
            **{n: floats(getattr(p, n)) for n in IDM_PARAM_NAMES},
            "target_velocity": floats(p.target_velocity),
            "score": floats(s.total),
            "no_collision": floats(s.no_collision),
            "drivable_area": floats(s.drivable_area),
            "driving_direction": floats(s.driving_direction),
            "progress": floats(s.progress),
            "progress_raw_m": floats(s.progress_raw_m),
            "ttc": floats(s.ttc),
            "comfortable": floats(s.comfort),
            "time_to_at_fault_collision_s": [json_number(v) for v in floats(s.collision_time_s)],
            "time_to_ttc_infraction_s": [json_number(v) for v in floats(s.ttc_time_s)],
        }
        names = ("index", *columns)
        return [dict(zip(names, row, strict=True))
                for row in zip(range(len(p)), *columns.values(), strict=True)]

    def to_dict(self, *, include_proposals: bool = True) -> dict[str, Any]:
        """JSON-safe summary (the planner report)."""
        out: dict[str, Any] = {
            "iteration": self.iteration,
            "best_proposal": self.best_index,
            "best_score": self.best_score,
            "emergency_brake": self.brake.triggered,
            "emergency_brake_reason": self.brake.reason,
            "time_to_infraction_s": json_number(float(self.brake.time_to_infraction_s)),
            "num_proposals": len(self.proposals),
            "params": None if self.params is None else self.params.to_dict(),
            "starting_lane_id": self.starting_lane_id,
            "speed_limit_mps": self.speed_limit_mps,
            "route_roadblock_ids": list(self.route_roadblock_ids),
        }
        if include_proposals:
            out["proposals"] = self.proposal_records()
        return out


@dataclass(frozen=True, eq=False)
class _Scene:
    """A prepared step: the public context plus what the result records besides it."""

    context: PDMStepContext
    route: Route
    lane: Lane
    centerline_poses: FloatArray


class _StageClock:
    """Wall time per pipeline stage."""

    def __init__(self) -> None:
        self.laps: dict[str, float] = {}
        self._t = time.perf_counter()

    def lap(self, name: str) -> None:
        now = time.perf_counter()
        self.laps[name] = now - self._t
        self._t = now


class PDMClosedPlanner(Planner):
    """PDM-Closed (Dauner et al., CoRL 2023) with an LLM parameter interface.

    Args:
        config: Constants, quirk flags and default parameters (default: ``FAITHFUL``).
        params: Initial parameters (default: ``config.params``).
        sweep: Plan every step with this Cartesian proposal set instead of ``params`` (the
            paper's 8505-proposal ablation); ``params.emergency_brake`` still applies.
    """

    name = "pdm_closed"

    def __init__(self, config: PDMClosedConfig = FAITHFUL, params: PDMParams | None = None,
                 *, sweep: SweepSpec | None = None) -> None:
        super().__init__()
        if not isinstance(config, PDMClosedConfig):
            raise TypeError(f"config must be a PDMClosedConfig, got {type(config).__name__}")
        if sweep is not None and not isinstance(sweep, SweepSpec):
            raise TypeError(f"sweep must be a SweepSpec, got {type(sweep).__name__}")
        self.config = config
        self.sweep = sweep
        self._sweep_policies = None if sweep is None else sweep.policies()
        self._params = self._coerce(params if params is not None else config.params)
        self._map: Map | None = None
        self._route_given: Route | None = None
        self._route: Route | None = None
        self._iteration = 0
        self._collided: set[str] = set()
        self._centerline: tuple[str, FloatArray, PDMPath] | None = None
        self._drivable_cache: dict[tuple[str, ...], DrivableAreaMap] = {}
        self._path_cache: dict[tuple[PDMPath, float], PDMPath] = {}
        self._last: PDMStepResult | None = None

    # ----------------------------------------------------------------------------- lifecycle
    def initialize(self, initialization: PlannerInitialization,
                   scenario: Scenario | None = None) -> None:
        """Load the map and route; resets every per-scenario state."""
        self._map = initialization.map
        self._route_given = Route.load(initialization.map, initialization.route_roadblock_ids)
        self._route = None
        self._iteration = 0
        self._collided = set()
        self._centerline = None
        self._drivable_cache = {}
        self._path_cache = {}
        self._last = None
        gc.collect()

    @property
    def params(self) -> PDMParams:
        """The parameters used by the next step."""
        return self._params

    def set_params(self, params: PDMParams | Mapping[str, Any]) -> None:
        """Use these parameters from the next step on (a mapping updates the current ones).

        Raises:
            ValueError: on invalid values (the field is named); the current set is kept.
        """
        self._params = self._coerce(params)

    def _coerce(self, params: PDMParams | Mapping[str, Any]) -> PDMParams:
        if isinstance(params, PDMParams):
            return params
        return PDMParams.from_mapping(params, base=getattr(self, "_params", self.config.params))

    @property
    def last_result(self) -> PDMStepResult | None:
        """The result of the last committed step."""
        return self._last

    @property
    def iteration(self) -> int:
        """Steps planned so far."""
        return self._iteration

    def report(self) -> dict[str, Any]:
        """JSON-safe details of the last step (the per-proposal table up to 64 proposals)."""
        if self._last is None:
            return {}
        return self._last.to_dict(include_proposals=len(self._last.proposals) <= 64)

    # ----------------------------------------------------------------------------- planning
    def compute_planner_trajectory(self, planner_input: PlannerInput) -> Trajectory:
        """Plan one step with the current parameters (or the sweep) and advance the planner."""
        params = self._params
        if self.sweep is not None and self._sweep_policies is not None:
            result = self._run(planner_input, self.sweep.lateral_offsets, self._sweep_policies,
                               params.emergency_brake, None, commit=True)
        else:
            result = self._run(planner_input, params.path_offsets[1:],
                               self._policies(params), params.emergency_brake, params,
                               commit=True)
        self._last = result
        return result.trajectory

    def _policies(self, params: PDMParams) -> IDMPolicySet:
        """The IDM policies of ``params``, kept while the (frozen) record stays the same."""
        cached: tuple[PDMParams, IDMPolicySet] | None = getattr(self, "_policy_cache", None)
        if cached is None or cached[0] is not params:
            cached = (params, IDMPolicySet.from_params(params))
            self._policy_cache = cached
        return cached[1]

    def evaluate(self, planner_input: PlannerInput,
                 params: PDMParams | Mapping[str, Any] | None = None) -> PDMStepResult:
        """Run the step for another parameter set without advancing the planner.

        Args:
            planner_input: The current input (the same the step was planned with).
            params: A record, a mapping of changes to the current parameters, or None (the
                current parameters).
        """
        p = self._params if params is None else self._coerce(params)
        return self._run(planner_input, p.path_offsets[1:], IDMPolicySet.from_params(p),
                         p.emergency_brake, p, commit=False)

    def evaluate_proposals(
        self,
        planner_input: PlannerInput,
        lateral_offsets: Sequence[float],
        policies: IDMPolicySet,
        *,
        emergency_brake: bool = True,
    ) -> PDMStepResult:
        """Score an arbitrary proposal set (e.g. a sweep) at the current step, without advancing.

        Args:
            planner_input: The current input.
            lateral_offsets: Extra path offsets [m] (the centerline is always path 0).
            policies: Longitudinal policies (crossed with the paths).
            emergency_brake: Whether the brake may replace the best proposal.
        """
        offsets = tuple(dict.fromkeys(float(o) for o in lateral_offsets if float(o) != 0.0))
        return self._run(planner_input, offsets, policies, emergency_brake, None, commit=False)

    def score_references(self, result: PDMStepResult, references: FloatArray) -> Scores:
        """Score more trajectories beside a step's proposals, against that step's scene.

        Each reference is tracked by PDM's LQR + bicycle simulation like a proposal's; the
        scorer then rates the step's proposals and the references in one evaluation (so
        progress is normalised jointly): rows ``[:N]`` are the proposals, ``[N:]`` the
        references.

        Args:
            result: A step of this planner (``result.context`` is its scene).
            references: ``(K, T + 1, >= 3)`` reference poses on the proposal time grid.

        Raises:
            ValueError: ``result`` carries no context.
        """
        ctx = result.context
        if ctx is None:
            raise ValueError("this step result carries no scene context")
        states = np.concatenate([result.simulated, self._track(ctx, references)], axis=0)
        return self._score(ctx, states)

    # ----------------------------------------------------------------------------- pipeline
    def _run(
        self,
        planner_input: PlannerInput,
        offsets: Sequence[float],
        policies: IDMPolicySet,
        emergency_brake: bool,
        params: PDMParams | None,
        *,
        commit: bool,
    ) -> PDMStepResult:
        """One step: prepare the scene, propose and simulate, score, brake or follow."""
        if self._map is None or self._route_given is None:
            raise RuntimeError("PDMClosedPlanner.initialize must be called before planning")
        gc_was_enabled = gc.isenabled()
        gc.disable()  # the reference trick: no collection pauses inside a step
        clock = _StageClock()
        try:
            scene = self._prepare(planner_input, clock, commit=commit)
            ctx = scene.context
            # 5. Proposals, 6. simulation.
            proposals = ProposalSet(
                (ctx.centerline, *(self._offset_path(ctx.centerline, o) for o in offsets)),
                np.array([0.0, *offsets], np.float64), policies)
            clock.lap("paths")
            generator = ProposalGenerator(proposals, ctx.ego_state, ctx.forecast, ctx.ignored,
                                          scene.lane.speed_limit_mps, self.config.vehicle,
                                          self.config.sampling, self.config.idm,
                                          self.config.quirks)
            rollout = generator.rollout()
            clock.lap("proposals")
            reference = rollout.poses[:, : self.config.sampling.proposal_num_poses + 1]
            simulated = self._track(ctx, reference)
            clock.lap("simulation")
            # 7. Scores.
            scores = self._score(ctx, simulated)
            clock.lap("scoring")
            # 8. Emergency brake, else the best proposal extended to the output horizon.
            decision, out_poses, out_speed = self._brake_or_follow(ctx, scores, generator,
                                                                   emergency_brake)
            trajectory = self._trajectory(planner_input.now_us, out_poses, out_speed)
            clock.lap("output")
            result = PDMStepResult(
                trajectory=trajectory,
                params=params,
                proposals=ProposalTable.of(proposals, rollout.target_velocities),
                scores=scores,
                best_index=scores.best_index,
                brake=decision,
                simulated=simulated,
                reference_poses=reference.copy(),
                idm_velocity=out_speed,
                route_roadblock_ids=scene.route.roadblock_ids,
                centerline=scene.centerline_poses,
                starting_lane_id=scene.lane.id,
                speed_limit_mps=scene.lane.speed_limit_mps,
                iteration=self._iteration,
                timings_s=clock.laps,
                context=ctx,
            )
            if commit:
                self._iteration += 1
            return result
        finally:
            if gc_was_enabled:
                gc.enable()

    def _prepare(self, planner_input: PlannerInput, clock: _StageClock, *,
                 commit: bool) -> _Scene:
        """Steps 1-4: route, drivable area, observation, starting lane and centerline.

        With ``commit`` the step's route correction, collided ids and centerline are kept.
        """
        assert self._map is not None and self._route_given is not None
        cfg = self.config
        quirks = cfg.quirks
        vehicle = cfg.vehicle
        scene_map = self._map
        ego = np.array(planner_input.ego_state, np.float64)
        if ego.shape != (len(EgoIndex),) or not np.all(np.isfinite(ego)):
            raise ValueError(f"ego state must be 11 finite numbers, got {ego!r}")
        # 1. Route correction at the first iteration.
        route = self._route
        if route is None:
            corrected = correct_route(scene_map, self._route_given, ego[:3], cfg.route)
            route = Route.load(scene_map, corrected)
            if commit:
                self._route = route
        # 2. Drivable area around the ego centre.
        center, corners = box_corners_from_rear_axle(
            ego[:3], vehicle.rear_axle_to_center_m, vehicle.half_length_m, vehicle.half_width_m)
        drivable = build_drivable_area_map(scene_map, float(center[0]), float(center[1]),
                                           cfg.observation.map_radius_m, self._drivable_cache)
        clock.lap("route")
        # 3. Observation: forecast, red lights, collided ids.
        persistent = quirks.persistent_ignore_lists
        prior = self._collided if persistent else set()
        forecast = build_forecast(planner_input.observation, center, planner_input.traffic_lights,
                                  route.lane_ids, scene_map, prior, cfg.observation, cfg.sampling)
        ignored = frozenset(prior | set(overlapping_tokens(forecast, corners)))
        if commit and persistent:
            self._collided = set(ignored)
        clock.lap("observation")
        # 4. Starting lane and centerline.
        lane = find_starting_lane(scene_map, route, drivable, ego, vehicle)
        if lane is None:
            raise RouteError("the route has no lanes to start from")
        centerline = self._centerline
        if centerline is None or (not quirks.paths_fixed_after_first_iteration
                                  and centerline[0] != lane.id):
            # Rebuilt per step (fixed preset) only when the starting lane changes: the search
            # from the same lane on the same route yields the same centerline.
            poses, _ = discrete_centerline(scene_map, route, lane,
                                           cfg.route.centerline_search_depth)
            centerline = (lane.id, poses, PDMPath(poses))
            if commit:
                self._centerline = centerline
                self._path_cache = {}
        context = PDMStepContext(ego, forecast, ignored, drivable, route.lane_id_set,
                                 centerline[2], scene_map)
        return _Scene(context, route, lane, centerline[1])

    def _track(self, ctx: PDMStepContext, references: FloatArray) -> FloatArray:
        """PDM's LQR + bicycle simulation of ``(K, T + 1, >= 3)`` references from the ego."""
        cfg = self.config
        return simulate_proposals(references, ctx.ego_state, cfg.sampling.dt_s,
                                  cfg.vehicle.wheel_base_m, cfg.tracker, cfg.bicycle,
                                  reference_jerk_band=cfg.quirks.reference_jerk_band)

    def _score(self, ctx: PDMStepContext, states: FloatArray) -> Scores:
        """PDM's scorer on ``(N, T + 1, 11)`` simulated states in the step's scene."""
        cfg = self.config
        return score(states, ctx.forecast, ctx.ignored, ctx.drivable, ctx.route_lane_ids,
                     ctx.centerline, ctx.scene_map, cfg.vehicle, cfg.scorer, cfg.sampling.dt_s,
                     yaw_default_window=cfg.quirks.yaw_default_window,
                     progress_clip_negative=cfg.quirks.progress_clip_negative)

    def _brake_or_follow(self, ctx: PDMStepContext, scores: Scores,
                         generator: ProposalGenerator, enabled: bool,
                         ) -> tuple[BrakeDecision, FloatArray, FloatArray]:
        """The emergency brake's decision and the output poses ``(81, 3)`` and speeds."""
        cfg = self.config
        ego = ctx.ego_state
        best = scores.best_index
        speed = float(np.hypot(ego[EgoIndex.VELOCITY_X], ego[EgoIndex.VELOCITY_Y]))
        decision = check_emergency_brake(float(scores.collision_time_s[best]),
                                         float(scores.ttc_time_s[best]), speed, cfg.brake,
                                         enabled=enabled)
        if decision.triggered:
            poses, out_speed = brake_trajectory(
                ego, cfg.vehicle, cfg.sampling.trajectory_num_poses, cfg.sampling.dt_s,
                cfg.brake, reverse_poses=cfg.quirks.brake_reverse_poses)
        else:
            poses, out_speed = generator.extend(best)
        return decision, poses, out_speed

    def _offset_path(self, centerline: PDMPath, offset_m: float) -> PDMPath:
        key = (centerline, float(offset_m))  # keyed by the object, so never a stale match
        path = self._path_cache.get(key)
        if path is None:
            path = centerline.offset(offset_m)
            if len(self._path_cache) > 64:
                self._path_cache.clear()
            self._path_cache[key] = path
        return path

    def _trajectory(self, t0_us: int, poses: FloatArray, speed: FloatArray) -> Trajectory:
        cfg = self.config
        k = len(poses)
        states = np.zeros((k, len(EgoIndex)))
        states[:, :3] = poses
        if not cfg.quirks.zero_output_velocities:
            states[:, EgoIndex.VELOCITY_X] = speed
            acc = np.diff(speed) / cfg.sampling.dt_s
            states[:, EgoIndex.ACCELERATION_X] = np.append(acc, acc[-1] if len(acc) else 0.0)
        time_us = t0_us + cfg.sampling.dt_us * np.arange(k, dtype=np.int64)
        return Trajectory(time_us, states)
