"""Sweep mode: the Cartesian product of parameter lists, scored in one batch.

The paper's ablation (Table "Ablation of Number of PDMClosed Proposals") uses 8505 proposals per
step: 7 lateral paths (the centerline and 6 offsets) x 3 fallback velocities x 5 speed-limit
fractions x 3 minimum gaps x 3 headways x 3 maximum accelerations x 3 maximum decelerations.
Unlike :class:`~llm_assist.planners.pdm.params.PDMParams`, whose IDM lists are *zipped*, a sweep
*crosses* every IDM list into ``3 * 5 * 3 * 3 * 3 * 3 = 1215`` policies, then every path.
The paper does not list its values; :data:`PAPER_SWEEP` centres each list on the reference
default.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, Any

import numpy as np

from llm_assist.planners.pdm.idm import IDMPolicySet
from llm_assist.planners.pdm.params import IDM_PARAM_NAMES, PARAM_BOUNDS

if TYPE_CHECKING:
    from llm_assist.planners.pdm.planner import PDMClosedPlanner, PDMStepResult
    from llm_assist.sim.planner import PlannerInput

__all__ = ["PAPER_SWEEP", "SWEEPS", "SweepSpec", "evaluate_sweep", "resolve_sweep"]

MAX_SWEEP_PROPOSALS = 100_000
"""Refuse sweeps larger than this (memory grows linearly: ~3 kB per proposal)."""


def _values(value: Any, name: str) -> tuple[float, ...]:
    if isinstance(value, str | bytes) or not isinstance(value, Sequence | np.ndarray):
        raise ValueError(f"SweepSpec.{name}: expected a list of numbers, got {value!r}")
    out: list[float] = []
    for v in value:
        if isinstance(v, bool) or not isinstance(v, int | float | np.integer | np.floating):
            raise ValueError(f"SweepSpec.{name}: expected numbers, got {v!r}")
        x = float(v)
        b = PARAM_BOUNDS[name]
        if not math.isfinite(x) or not b.contains(x):
            raise ValueError(f"SweepSpec.{name}: {x!r} is outside {b.text()}")
        out.append(x)
    if not out and name != "lateral_offsets":
        raise ValueError(f"SweepSpec.{name}: needs at least one value")
    return tuple(out)


@dataclass(frozen=True, slots=True)
class SweepSpec:
    """Lists whose Cartesian product forms the proposals.

    Attributes:
        lateral_offsets: Extra paths [m] (the centerline is always included; 0 and duplicates
            are dropped).
        fallback_target_velocity: [m/s].
        speed_limit_fraction: Fractions of the lane's limit.
        min_gap_to_lead_agent: [m].
        headway_time: [s].
        accel_max: [m/s^2].
        decel_max: [m/s^2].
    """

    lateral_offsets: tuple[float, ...] = (-1.0, 1.0)
    fallback_target_velocity: tuple[float, ...] = (15.0,)
    speed_limit_fraction: tuple[float, ...] = (0.2, 0.4, 0.6, 0.8, 1.0)
    min_gap_to_lead_agent: tuple[float, ...] = (1.0,)
    headway_time: tuple[float, ...] = (1.5,)
    accel_max: tuple[float, ...] = (1.5,)
    decel_max: tuple[float, ...] = (3.0,)

    def __post_init__(self) -> None:
        for f in fields(self):
            vals = _values(getattr(self, f.name), f.name)
            if f.name == "lateral_offsets":
                vals = tuple(dict.fromkeys(v for v in vals if v != 0.0))
            object.__setattr__(self, f.name, vals)
        if self.num_proposals > MAX_SWEEP_PROPOSALS:
            raise ValueError(f"SweepSpec: {self.num_proposals} proposals exceed the limit of "
                             f"{MAX_SWEEP_PROPOSALS}")

    @property
    def num_policies(self) -> int:
        """Crossed IDM policies."""
        return math.prod(len(getattr(self, n)) for n in IDM_PARAM_NAMES)

    @property
    def num_proposals(self) -> int:
        """``(1 + len(lateral_offsets)) * num_policies``."""
        return (1 + len(self.lateral_offsets)) * self.num_policies

    def policies(self) -> IDMPolicySet:
        """The crossed policies, the last key varying fastest (``itertools.product`` order)."""
        grid = np.array(list(itertools.product(*(getattr(self, n) for n in IDM_PARAM_NAMES))),
                        np.float64).reshape(-1, len(IDM_PARAM_NAMES))
        return IDMPolicySet(**{n: grid[:, i] for i, n in enumerate(IDM_PARAM_NAMES)})


PAPER_SWEEP = SweepSpec(
    lateral_offsets=(-1.5, -1.0, -0.5, 0.5, 1.0, 1.5),
    fallback_target_velocity=(10.0, 15.0, 20.0),
    speed_limit_fraction=(0.2, 0.4, 0.6, 0.8, 1.0),
    min_gap_to_lead_agent=(0.5, 1.0, 2.0),
    headway_time=(1.0, 1.5, 2.0),
    accel_max=(1.0, 1.5, 2.0),
    decel_max=(2.0, 3.0, 4.0),
)
"""The paper's 8505-proposal ablation (7 paths x 1215 policies); values are our choice."""


SWEEPS: Mapping[str, SweepSpec] = {"paper_8505": PAPER_SWEEP, "default_15": SweepSpec()}
"""Named sweeps."""


def resolve_sweep(sweep: SweepSpec | str | Mapping[str, Any]) -> SweepSpec:
    """A sweep from a spec, a name in :data:`SWEEPS` or a mapping of :class:`SweepSpec` fields.

    Raises:
        ValueError: on an unknown name or key, or an invalid value.
    """
    if isinstance(sweep, SweepSpec):
        return sweep
    if isinstance(sweep, str):
        if sweep not in SWEEPS:
            raise ValueError(f"unknown sweep {sweep!r}; known: {sorted(SWEEPS)}")
        return SWEEPS[sweep]
    if isinstance(sweep, Mapping):
        names = {f.name for f in fields(SweepSpec)}
        unknown = sorted(set(sweep) - names)
        if unknown:
            raise ValueError(f"unknown sweep key(s) {unknown}; known: {sorted(names)}")
        return SweepSpec(**{k: tuple(v) if isinstance(v, list) else v for k, v in sweep.items()})
    raise ValueError(f"a sweep must be a SweepSpec, a name or a mapping, got {type(sweep).__name__}")


def evaluate_sweep(
    planner: PDMClosedPlanner,
    planner_input: PlannerInput,
    spec: SweepSpec = PAPER_SWEEP,
    *,
    emergency_brake: bool = True,
) -> PDMStepResult:
    """Score the sweep's proposals at the current step, without advancing the planner."""
    return planner.evaluate_proposals(planner_input, spec.lateral_offsets, spec.policies(),
                                      emergency_brake=emergency_brake)
