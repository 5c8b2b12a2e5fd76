"""Test helpers: planner inputs from scenarios, a scriptable PDM stand-in, odd LLM clients."""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from llm_assist.core.indices import EgoIndex, TrafficLightStatus
from llm_assist.llm.client import BaseLLMClient, RawCompletion
from llm_assist.llm.errors import LLMConstraintUnsupportedError, LLMError
from llm_assist.llm.types import LLMRequest
from llm_assist.planners.assist.params import ParValue
from llm_assist.planners.assist.pdm_view import (
    METRIC_NAMES,
    PDMOutcome,
    ProposalScores,
    TrajectoryScore,
)
from llm_assist.sim.planner import (
    BUFFER_SIZE,
    PlannerInitialization,
    PlannerInput,
    Trajectory,
)
from llm_assist.world.scenario import Scenario

PDM_DEFAULT_ARGS: dict[str, ParValue] = {
    "lateral_offsets": (-1.0, 0.0, 1.0),
    "fallback_target_velocity": 15.0,
    "speed_limit_fraction": (0.2, 0.4, 0.6, 0.8, 1.0),
    "min_gap_to_lead_agent": 1.0,
    "headway_time": 1.5,
    "accel_max": 1.5,
    "decel_max": 3.0,
    "emergency_brake": True,
}


def initialization(scenario: Scenario) -> PlannerInitialization:
    return PlannerInitialization(scenario.map, scenario.route_roadblock_ids,
                                 scenario.mission_goal)


def planner_input(scenario: Scenario, iteration: int,
                  ego_states: np.ndarray | None = None) -> PlannerInput:
    """The input buffer at ``iteration`` from the logged scenario (expert ego unless given)."""
    now = scenario.index(iteration)
    start = max(0, now - BUFFER_SIZE + 1)
    idx = np.arange(start, now + 1)
    ego = scenario.ego_states[idx] if ego_states is None else ego_states
    lights = {cid: TrafficLightStatus(int(s)) for cid, s in
              zip(scenario.traffic_lights.connector_ids, scenario.traffic_lights.status[now],
                  strict=True) if s != TrafficLightStatus.UNKNOWN}
    return PlannerInput(iteration, scenario.time_us[idx], ego,
                        tuple(scenario.tracks.observation(int(i)) for i in idx), lights)


def straight_trajectory(planner_input: PlannerInput, speed: float, lateral: float = 0.0,
                        horizon_s: float = 8.0) -> Trajectory:
    ego = planner_input.ego_state
    n = round(horizon_s / 0.1) + 1
    t = 0.1 * np.arange(n)
    h = float(ego[EgoIndex.HEADING])
    states = np.zeros((n, len(EgoIndex)))
    states[:, 0] = ego[0] + speed * t * np.cos(h) - lateral * np.sin(h) * np.minimum(t, 1)
    states[:, 1] = ego[1] + speed * t * np.sin(h) + lateral * np.cos(h) * np.minimum(t, 1)
    states[:, 2] = h
    states[:, EgoIndex.VELOCITY_X] = speed
    return Trajectory(planner_input.now_us + 100_000 * np.arange(n, dtype=np.int64), states)


ScoreFn = Callable[[Mapping[str, ParValue], PlannerInput], float]


class FakePDM:
    """A PDM stand-in whose best score is a function of the parameters (and the step).

    The trajectory encodes the parameters (speed = 10 x max speed fraction, lateral = first
    non-zero offset), so tests can see which candidate was chosen. Every call is counted.
    """

    def __init__(self, score_fn: ScoreFn | None = None, brake: bool = False) -> None:
        self.score_fn = score_fn or (lambda args, pi: 1.0)
        self.brake = brake
        self.calls: dict[str, int] = {"plan": 0, "evaluate": 0, "score_trajectory": 0}
        self.initialized = 0

    @property
    def default_args(self) -> Mapping[str, ParValue]:
        return dict(PDM_DEFAULT_ARGS)

    def initialize(self, initialization: PlannerInitialization,
                   scenario: Scenario | None = None) -> None:
        self.initialized += 1

    def _outcome(self, planner_input: PlannerInput, args: Mapping[str, ParValue]) -> PDMOutcome:
        from llm_assist.planners.pdm.params import PDMParams

        PDMParams.from_mapping({k: v for k, v in args.items()})  # raises ValueError like PDM
        score = float(self.score_fn(args, planner_input))
        fr = args["speed_limit_fraction"]
        speed = 10.0 * (max(fr) if isinstance(fr, tuple) else float(fr))
        offs = [o for o in args["lateral_offsets"] if o != 0.0]  # type: ignore[union-attr]
        traj = straight_trajectory(planner_input, speed, offs[0] if offs else 0.0)
        metrics = {m: np.array([1.0 if score >= 0.8 else 0.0 if m == "ttc" else 1.0])
                   for m in METRIC_NAMES}
        scores = ProposalScores(np.array([score]), metrics, (
            {"lateral_offsets": 0.0, "speed_limit_fraction": 1.0, **{
                k: v for k, v in args.items()
                if k not in ("lateral_offsets", "speed_limit_fraction")}},), 0,
            emergency_brake=self.brake)
        return PDMOutcome(traj, scores, dict(args))

    def plan(self, planner_input: PlannerInput) -> PDMOutcome:
        self.calls["plan"] += 1
        return self._outcome(planner_input, PDM_DEFAULT_ARGS)

    def evaluate(self, planner_input: PlannerInput, args: Mapping[str, ParValue]) -> PDMOutcome:
        self.calls["evaluate"] += 1
        return self._outcome(planner_input, args)

    def score_trajectory(self, planner_input: PlannerInput,
                         trajectory: Trajectory) -> TrajectoryScore:
        self.calls["score_trajectory"] += 1
        base = float(self.score_fn(PDM_DEFAULT_ARGS, planner_input))
        # An LLM trajectory that ends left of the ego scores 1, anything else 0.
        end = trajectory.states[-1, :2] - planner_input.ego_state[:2]
        good = end[1] > 1.0
        return TrajectoryScore(1.0 if good else 0.0, dict.fromkeys(METRIC_NAMES, 1.0 if good
                                                                   else 0.0),
                               base, np.array([base]))

    def score_trajectories(self, planner_input: PlannerInput,
                           trajectories: Sequence[Trajectory]) -> list[TrajectoryScore]:
        """Joint scores: by average speed (a crawl scores low once compared with the rest)."""
        speeds = [float(np.hypot(*(t.states[-1, :2] - t.states[0, :2]))) / 8.0
                  for t in trajectories]
        top = max(max(speeds), 1e-9)
        out = []
        for v in speeds:
            s = 0.4 + 0.6 * v / top
            out.append(TrajectoryScore(s, dict.fromkeys(METRIC_NAMES, 1.0), 1.0, np.array([s])))
        return out

    def report(self) -> dict[str, Any]:
        return {"fake": True}


class RaisingClient(BaseLLMClient):
    """Raises the given error on every call (or only with a constraint)."""

    def __init__(self, error: LLMError, only_with_constraint: bool = False,
                 reply: str = "", delay_s: float = 0.0) -> None:
        super().__init__("raising")
        self.error = error
        self.delay_s = delay_s
        self.only_with_constraint = only_with_constraint
        self.reply = reply
        self.requests: list[LLMRequest] = []

    def _complete(self, request: LLMRequest) -> list[RawCompletion]:
        self.requests.append(request)
        if self.only_with_constraint and request.constraint is None:
            return [RawCompletion(self.reply, "stop")] * request.n
        time.sleep(self.delay_s)
        raise self.error


def unsupported_constraint_client(reply: str) -> RaisingClient:
    return RaisingClient(LLMConstraintUnsupportedError("no grammars here"), True, reply)


def replies_of(requests: Sequence[LLMRequest]) -> list[str]:
    return [r.last_user_message for r in requests]
