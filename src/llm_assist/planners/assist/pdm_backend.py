"""The adapter from :class:`~llm_assist.planners.pdm.PDMClosedPlanner` to :class:`PDMBackend`.

* :meth:`PDMClosedBackend.plan` is PDM-Closed's own ``compute_planner_trajectory`` (it
  advances the planner exactly as running PDM-Closed alone would);
* :meth:`PDMClosedBackend.evaluate` is ``PDMClosedPlanner.evaluate`` (same step, no advance);
* :meth:`PDMClosedBackend.score_trajectories` scores external trajectories beside the last
  step's proposals: the trajectory's first 4 s become reference poses, which PDM's LQR +
  bicycle simulation tracks as for its own proposals, and the scorer rates all of them
  together (so progress is normalised jointly). PDM-Closed has no public hook for the step's
  forecast and drivable map, so this rebuilds them from the planner's committed state; it reads
  a few private attributes and says so in its error if they change.

Parameter names: PDM's ``lateral_offsets`` are the extra paths besides the centerline; the PAR
view lists every path including ``0.0`` (as the paper's ``new_args``), sorted.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from llm_assist.core.indices import EgoIndex
from llm_assist.planners.assist.params import ParValue
from llm_assist.planners.assist.pdm_view import (
    PDMOutcome,
    ProposalScores,
    TrajectoryScore,
)
from llm_assist.planners.pdm.params import IDM_PARAM_NAMES, PDMParams
from llm_assist.planners.pdm.planner import PDMClosedPlanner, PDMStepResult
from llm_assist.planners.pdm.scorer import Scores
from llm_assist.sim.planner import PlannerInitialization, PlannerInput, Trajectory
from llm_assist.world.scenario import Scenario

__all__ = ["PDMClosedBackend", "params_to_args", "scores_view"]

_METRIC_COLUMNS = (
    ("collision", "no_collision"),
    ("drivable", "drivable_area"),
    ("direction", "driving_direction"),
    ("progress", "progress"),
    ("ttc", "ttc"),
    ("comfort", "comfort"),
)


def params_to_args(params: PDMParams) -> dict[str, ParValue]:
    """PDM's parameter record in the PAR dictionary's names (offsets include the centerline)."""
    out: dict[str, ParValue] = {
        "lateral_offsets": tuple(sorted({0.0, *params.lateral_offsets})),
    }
    for name in IDM_PARAM_NAMES:
        v = getattr(params, name)
        out[name] = tuple(float(x) for x in v) if isinstance(v, tuple) else float(v)
    if isinstance(out["speed_limit_fraction"], float):
        out["speed_limit_fraction"] = (out["speed_limit_fraction"],)
    out["emergency_brake"] = bool(params.emergency_brake)
    return out


def _reference(trajectory: Trajectory, now_us: int, grid_s: np.ndarray) -> np.ndarray:
    """A trajectory's rear-axle poses on PDM's proposal grid ``(len(grid), 3)``."""
    t_rel = (trajectory.time_us - now_us) / 1e6
    if t_rel[0] > 1e-6 or t_rel[-1] < grid_s[-1] - 1e-6:
        raise ValueError("the trajectory must cover the proposal horizon from now")
    poses = trajectory.states[:, [EgoIndex.X, EgoIndex.Y, EgoIndex.HEADING]]
    heading = np.unwrap(poses[:, 2])
    return np.stack([np.interp(grid_s, t_rel, poses[:, 0]), np.interp(grid_s, t_rel, poses[:, 1]),
                     np.interp(grid_s, t_rel, heading)], -1)


def _metrics(scores: Scores) -> dict[str, np.ndarray]:
    return {name: np.asarray(getattr(scores, col), np.float64) for name, col in _METRIC_COLUMNS}


def scores_view(result: PDMStepResult) -> ProposalScores:
    """The neutral score record of a PDM step."""
    p = result.proposals
    brake_flag = bool(result.params.emergency_brake) if result.params is not None else True
    rows: list[Mapping[str, ParValue]] = [
        {
            "lateral_offsets": float(p.lateral_offset_m[i]),
            **{n: float(getattr(p, n)[i]) for n in IDM_PARAM_NAMES},
            "emergency_brake": brake_flag,
        }
        for i in range(len(p))
    ]
    return ProposalScores(
        total=np.asarray(result.scores.total, np.float64),
        metrics=_metrics(result.scores),
        params=tuple(rows),
        best_index=int(result.best_index),
        emergency_brake=bool(result.brake.triggered),
        brake_reason=result.brake.reason if result.brake.triggered else None,
    )


class PDMClosedBackend:
    """PDM-Closed behind the :class:`PDMBackend` protocol.

    Args:
        planner: The planner to drive (default: a faithful ``PDMClosedPlanner()``).
    """

    def __init__(self, planner: PDMClosedPlanner | None = None) -> None:
        self.planner = planner if planner is not None else PDMClosedPlanner()

    @property
    def default_args(self) -> Mapping[str, ParValue]:
        """PDM's configured parameters in PAR names."""
        return params_to_args(self.planner.params)

    def initialize(self, initialization: PlannerInitialization,
                   scenario: Scenario | None = None) -> None:
        """Start a scenario."""
        self.planner.initialize(initialization, scenario)

    def _outcome(self, result: PDMStepResult) -> PDMOutcome:
        args = params_to_args(result.params) if result.params is not None else {}
        return PDMOutcome(result.trajectory, scores_view(result), args, result)

    def plan(self, planner_input: PlannerInput) -> PDMOutcome:
        """PDM-Closed's own step (advances it)."""
        self.planner.compute_planner_trajectory(planner_input)
        result = self.planner.last_result
        assert result is not None
        return self._outcome(result)

    def evaluate(self, planner_input: PlannerInput, args: Mapping[str, ParValue]) -> PDMOutcome:
        """Re-plan the current step with ``args`` (raises ValueError on invalid values)."""
        params = PDMParams.from_mapping(dict(args), base=self.planner.params)
        return self._outcome(self.planner.evaluate(planner_input, params))

    def score_trajectory(self, planner_input: PlannerInput,
                         trajectory: Trajectory) -> TrajectoryScore:
        """Score ``trajectory`` as one more proposal beside the last step's proposals."""
        (out,) = self.score_trajectories(planner_input, [trajectory])
        return out

    def score_trajectories(self, planner_input: PlannerInput,
                           trajectories: Sequence[Trajectory]) -> list[TrajectoryScore]:
        """Score several trajectories together, beside the last step's proposals.

        Each trajectory's first 4 s are tracked by PDM's LQR + bicycle simulation like a
        proposal's reference; the scorer then rates PDM's proposals and all of them in one
        evaluation, so progress is normalised jointly.
        """
        pl = self.planner
        last = pl.last_result
        if last is None:
            raise RuntimeError("score_trajectories needs a planned step first")
        if not trajectories:
            return []
        cfg = pl.config
        grid = cfg.sampling.dt_s * np.arange(cfg.sampling.proposal_num_poses + 1)
        refs = np.stack([_reference(t, planner_input.now_us, grid) for t in trajectories])
        n_pdm = len(last.simulated)
        joint = pl.score_references(last, refs)
        total = np.asarray(joint.total, np.float64)
        metrics = _metrics(joint)
        pdm_best = float(total[:n_pdm].max()) if n_pdm else 0.0
        return [TrajectoryScore(float(total[n_pdm + k]),
                                {name: float(a[n_pdm + k]) for name, a in metrics.items()},
                                pdm_best, total[:n_pdm])
                for k in range(len(trajectories))]

    def report(self) -> dict[str, Any]:
        """PDM's report of the last step (without the per-proposal table)."""
        last = self.planner.last_result
        return {} if last is None else last.to_dict(include_proposals=False)
