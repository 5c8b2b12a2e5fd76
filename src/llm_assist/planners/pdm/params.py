"""``PDMParams``: the LLM-facing parameter record of PDM-Closed (parameters: docs/pdm_closed.md, the paper's ``new_args``).

Every value is validated on construction: ints (and numpy numbers) are coerced to float, lists
to tuples, only finite numbers inside the bounds below are accepted, and a bad value raises a
``ValueError`` that names the field. :meth:`PDMParams.from_mapping` builds a record from an
untrusted dict (an LLM reply), keeping the current value of every missing key.

Semantics (as the reference ``BatchIDMPolicy``):

* ``lateral_offsets`` are the *extra* paths parallel to the centerline (+ = left); the centerline
  itself is always path 0, so a ``0.0`` entry (the paper's prompt lists ``[-1, 0, 1]``) and
  duplicates are dropped, keeping the first occurrence.
* The six IDM keys are a float (broadcast to every policy) or a list. Lists are *zipped* into
  policies, not crossed, so all lists must have the same length (a 1-element list counts as a
  float); the number of policies is that length (1 if every key is a float).
* ``fallback_target_velocity`` is used only where the current lane has no speed limit, and then
  as ``fraction x fallback``.

Defaults are the reference configuration the paper's PDM-Closed baseline runs with
(``pdm_closed_planner.yaml``): 15 proposals, emergency brake on. The paper's prompt shows other
defaults (``accel_max = 5``, brake off); :data:`PAPER_PROMPT_DEFAULTS` has those.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = [
    "IDM_PARAM_NAMES",
    "PAPER_PROMPT_DEFAULTS",
    "PARAM_BOUNDS",
    "PDMParams",
    "ParamBounds",
]

FloatArray = npt.NDArray[np.float64]
Number = float | tuple[float, ...]


@dataclass(frozen=True, slots=True)
class ParamBounds:
    """Accepted range of one parameter's numbers.

    Attributes:
        lo: Lower bound.
        hi: Upper bound (inclusive).
        lo_inclusive: Whether ``lo`` itself is allowed.
        max_len: Longest list accepted.
        unit: SI unit.
    """

    lo: float
    hi: float
    lo_inclusive: bool
    max_len: int
    unit: str

    def contains(self, value: float) -> bool:
        """Whether one finite number lies inside."""
        low_ok = value >= self.lo if self.lo_inclusive else value > self.lo
        return low_ok and value <= self.hi

    def text(self) -> str:
        """The interval as text, e.g. ``(0, 30]``."""
        return f"{'[' if self.lo_inclusive else '('}{self.lo:g}, {self.hi:g}]"


PARAM_BOUNDS: Mapping[str, ParamBounds] = {
    "lateral_offsets": ParamBounds(-3.5, 3.5, True, 7, "m"),
    "fallback_target_velocity": ParamBounds(0.0, 30.0, False, 10, "m/s"),
    "speed_limit_fraction": ParamBounds(0.0, 1.5, False, 10, ""),
    "min_gap_to_lead_agent": ParamBounds(0.0, 10.0, False, 10, "m"),
    "headway_time": ParamBounds(0.0, 5.0, True, 10, "s"),
    "accel_max": ParamBounds(0.0, 8.0, False, 10, "m/s^2"),
    "decel_max": ParamBounds(0.0, 10.0, False, 10, "m/s^2"),
}
"""Validation bounds: the spec's suggestions widened to contain the paper's prompt defaults."""

IDM_PARAM_NAMES: tuple[str, ...] = (
    "fallback_target_velocity",
    "speed_limit_fraction",
    "min_gap_to_lead_agent",
    "headway_time",
    "accel_max",
    "decel_max",
)
"""The IDM keys that are zipped into longitudinal policies, in the reference order."""


def _as_number(value: Any, name: str) -> float:
    if isinstance(value, bool | np.bool_) or not isinstance(value, int | float | np.integer
                                                           | np.floating):
        raise ValueError(f"PDMParams.{name}: expected a number, got {type(value).__name__} "
                         f"{value!r}")
    x = float(value)
    if not math.isfinite(x):
        raise ValueError(f"PDMParams.{name}: expected a finite number, got {value!r}")
    return x


def _in_bounds(x: float, name: str) -> float:
    b = PARAM_BOUNDS[name]
    if not b.contains(x):
        raise ValueError(f"PDMParams.{name}: {x:g} is outside {b.text()} {b.unit}".rstrip())
    return x


def _as_list(value: Any, name: str) -> tuple[float, ...]:
    if isinstance(value, np.ndarray):
        if value.ndim > 1:
            raise ValueError(f"PDMParams.{name}: expected a flat list, got shape {value.shape}")
        value = value.tolist()
    if isinstance(value, str | bytes) or not isinstance(value, list | tuple):
        raise ValueError(f"PDMParams.{name}: expected a list of numbers, got "
                         f"{type(value).__name__} {value!r}")
    max_len = PARAM_BOUNDS[name].max_len
    if len(value) > max_len:
        raise ValueError(f"PDMParams.{name}: at most {max_len} values, got {len(value)}")
    return tuple(_in_bounds(_as_number(v, f"{name}[{i}]"), name) for i, v in enumerate(value))


def _idm_value(value: Any, name: str) -> Number:
    """A float, or a non-empty tuple of floats (a 1-element list collapses to a float)."""
    if isinstance(value, list | tuple | np.ndarray):
        items = _as_list(value, name)
        if not items:
            raise ValueError(f"PDMParams.{name}: the list must not be empty")
        return items[0] if len(items) == 1 else items
    return _in_bounds(_as_number(value, name), name)


def _as_flag(value: Any, name: str) -> bool:
    if isinstance(value, bool | np.bool_):
        return bool(value)
    if isinstance(value, int | float | np.integer | np.floating) and float(value) in (0.0, 1.0):
        return bool(value)
    raise ValueError(f"PDMParams.{name}: expected a bool (or 0 / 1), got {value!r}")


@dataclass(frozen=True, slots=True)
class PDMParams:
    """The parameters an LLM may set per step (frozen; validated on construction).

    Attributes:
        lateral_offsets: Extra paths parallel to the centerline [m], + = left (the centerline,
            offset 0, is always path 0 and is not listed).
        fallback_target_velocity: Free-road speed where the lane has no limit [m/s]; target =
            fraction x fallback.
        speed_limit_fraction: Target speed as a fraction of the lane's speed limit.
        min_gap_to_lead_agent: IDM minimum gap ``s0`` [m].
        headway_time: IDM time headway ``T`` [s].
        accel_max: IDM maximum acceleration ``a`` [m/s^2].
        decel_max: IDM maximum deceleration ``b`` [m/s^2] (positive).
        emergency_brake: Whether the emergency brake may replace the best proposal.
    """

    lateral_offsets: tuple[float, ...] = (-1.0, 1.0)
    fallback_target_velocity: Number = 15.0
    speed_limit_fraction: Number = (0.2, 0.4, 0.6, 0.8, 1.0)
    min_gap_to_lead_agent: Number = 1.0
    headway_time: Number = 1.5
    accel_max: Number = 1.5
    decel_max: Number = 3.0
    emergency_brake: bool = True

    def __post_init__(self) -> None:
        offsets = _as_list(self.lateral_offsets, "lateral_offsets")
        kept: list[float] = []
        for off in offsets:
            if off != 0.0 and off not in kept:
                kept.append(off)
        object.__setattr__(self, "lateral_offsets", tuple(kept))
        for name in IDM_PARAM_NAMES:
            object.__setattr__(self, name, _idm_value(getattr(self, name), name))
        object.__setattr__(self, "emergency_brake",
                           _as_flag(self.emergency_brake, "emergency_brake"))
        lengths = {n: len(v) for n in IDM_PARAM_NAMES
                   if isinstance(v := getattr(self, n), tuple)}
        if len(set(lengths.values())) > 1:
            raise ValueError("PDMParams: IDM parameter lists must have equal lengths (they are "
                             f"zipped into policies), got {lengths}")

    # ------------------------------------------------------------------------------ queries
    @property
    def num_policies(self) -> int:
        """Longitudinal policies: the common list length (1 if every IDM key is a float)."""
        for name in IDM_PARAM_NAMES:
            v = getattr(self, name)
            if isinstance(v, tuple):
                return len(v)
        return 1

    @property
    def num_paths(self) -> int:
        """Lateral paths: the centerline plus one per offset."""
        return 1 + len(self.lateral_offsets)

    @property
    def num_proposals(self) -> int:
        """``num_paths x num_policies`` (15 with the defaults)."""
        return self.num_paths * self.num_policies

    @property
    def path_offsets(self) -> tuple[float, ...]:
        """Offsets of all paths, centerline first: ``(0.0, *lateral_offsets)``."""
        return (0.0, *self.lateral_offsets)

    def policy_array(self, name: str) -> FloatArray:
        """One IDM key broadcast to ``(num_policies,)``."""
        if name not in IDM_PARAM_NAMES:
            raise KeyError(f"{name!r} is not an IDM parameter; known: {IDM_PARAM_NAMES}")
        return np.broadcast_to(np.asarray(getattr(self, name), np.float64),
                               (self.num_policies,)).copy()

    def replace(self, **changes: Any) -> PDMParams:
        """A validated copy with some fields changed."""
        return replace(self, **changes)

    # ------------------------------------------------------------------------------ mapping
    @classmethod
    def from_mapping(cls, data: Any, *, base: PDMParams | None = None) -> PDMParams:
        """Build from an untrusted mapping; missing keys keep ``base`` (default: the defaults).

        Raises:
            ValueError: on a non-mapping, an unknown key (named) or an invalid value (named).
        """
        if not isinstance(data, Mapping):
            raise ValueError(f"PDMParams: expected a mapping, got {type(data).__name__}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(str(k) for k in data if k not in known)
        if unknown:
            raise ValueError(f"PDMParams: unknown parameter(s) {unknown}; known: {sorted(known)}")
        start = base if base is not None else cls()
        return replace(start, **{str(k): v for k, v in data.items()})

    def to_dict(self) -> dict[str, Any]:
        """JSON-safe dict (tuples as lists), round-trips through :meth:`from_mapping`."""
        out: dict[str, Any] = {}
        for f in fields(self):
            v = getattr(self, f.name)
            out[f.name] = list(v) if isinstance(v, tuple) else v
        return out


PAPER_PROMPT_DEFAULTS = PDMParams(accel_max=5.0, emergency_brake=False)
"""The defaults printed in the paper's LLM prompt (``accel_max = 5``, brake off)."""
