"""The PAR parameter dictionary: names, kinds, ranges and defaults (the paper's ``new_args``).

One table serves the reply parser (what a value may be), the prompts (which names and defaults
to show), the search-assist control (which ranges to sample) and the scene text (the columns of
the predicted-score table). Ranges are validation bounds, not reference values: the paper only
states "between 0 and 1" for the speed fractions, so the others follow the PDM spec's
suggestions widened to contain the paper's listed defaults (``accel_max = 5``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from enum import StrEnum
from types import MappingProxyType

__all__ = [
    "IDM_KEYS",
    "PAPER_DEFAULTS",
    "PAR_KEYS",
    "PAR_SPECS",
    "ParValue",
    "ParamKind",
    "ParamSpec",
    "format_value",
]

ParValue = float | tuple[float, ...] | bool
"""A validated parameter value: a float, a tuple of floats, or a bool (``emergency_brake``)."""


class ParamKind(StrEnum):
    """How a parameter's value is shaped."""

    LIST = "list"  # always a list (lateral offsets, speed fractions)
    SCALAR = "scalar"  # a float, or a list zipped with the speed fractions (IDM keys)
    FLAG = "flag"  # a bool (``emergency_brake``; 0.0 / 1.0 in the paper's prompt)


@dataclass(frozen=True, slots=True)
class ParamSpec:
    """One parameter of the PAR dictionary.

    Attributes:
        name: Key in ``new_args``.
        kind: Value shape.
        lo: Lower bound of every number (ignored for flags).
        hi: Upper bound of every number.
        lo_inclusive: Whether ``lo`` itself is allowed.
        max_len: Longest list accepted.
        unit: SI unit of the numbers (for prompts and docs).
        description: One line for humans.
    """

    name: str
    kind: ParamKind
    lo: float = 0.0
    hi: float = 1.0
    lo_inclusive: bool = True
    max_len: int = 1
    unit: str = ""
    description: str = ""

    def in_range(self, value: float) -> bool:
        """Whether one number is finite and inside the bounds."""
        if not math.isfinite(value):
            return False
        low_ok = value >= self.lo if self.lo_inclusive else value > self.lo
        return low_ok and value <= self.hi

    @property
    def range_text(self) -> str:
        """The bounds as an interval, e.g. ``(0, 5]``."""
        left = "[" if self.lo_inclusive else "("
        return f"{left}{_num(self.lo)}, {_num(self.hi)}]"


def _num(x: float) -> str:
    return str(int(x)) if float(x).is_integer() else repr(float(x))


PAR_SPECS: Mapping[str, ParamSpec] = MappingProxyType({
    s.name: s
    for s in (
        ParamSpec("lateral_offsets", ParamKind.LIST, -3.5, 3.5, True, 7, "m",
                  "offset from the lane centreline, + = left"),
        ParamSpec("fallback_target_velocity", ParamKind.SCALAR, 0.0, 30.0, False, 10, "m/s",
                  "desired speed where the lane has no speed limit"),
        ParamSpec("speed_limit_fraction", ParamKind.LIST, 0.0, 1.0, False, 10, "",
                  "fraction of the speed limit desired in free traffic"),
        ParamSpec("min_gap_to_lead_agent", ParamKind.SCALAR, 0.0, 10.0, False, 10, "m",
                  "IDM minimum gap to the lead agent"),
        ParamSpec("headway_time", ParamKind.SCALAR, 0.0, 5.0, True, 10, "s",
                  "IDM desired time headway"),
        ParamSpec("accel_max", ParamKind.SCALAR, 0.0, 5.0, False, 10, "m/s^2",
                  "IDM maximum acceleration"),
        ParamSpec("decel_max", ParamKind.SCALAR, 0.0, 8.0, False, 10, "m/s^2",
                  "IDM maximum deceleration (positive)"),
        ParamSpec("emergency_brake", ParamKind.FLAG, 0.0, 1.0, True, 1, "",
                  "whether the emergency brake may fire (1.0) or not (0.0)"),
    )
})

PAR_KEYS: tuple[str, ...] = tuple(PAR_SPECS)
"""Parameter names in the order of the paper's ``new_args`` dictionary and score table."""

IDM_KEYS: tuple[str, ...] = tuple(k for k, s in PAR_SPECS.items() if s.kind == ParamKind.SCALAR)
"""Keys that may be lists zipped with ``speed_limit_fraction`` (PDM's policy parameters)."""

PAPER_DEFAULTS: Mapping[str, ParValue] = MappingProxyType({
    "lateral_offsets": (-1.0, 0.0, 1.0),
    "fallback_target_velocity": 15.0,
    "speed_limit_fraction": (0.2, 0.4, 0.6, 0.8, 1.0),
    "min_gap_to_lead_agent": 1.0,
    "headway_time": 1.5,
    "accel_max": 5.0,
    "decel_max": 3.0,
    "emergency_brake": False,
})
"""The ``new_args`` dictionary exactly as the paper's PAR prompt lists it (note ``accel_max = 5``
and ``emergency_brake = 0.0``, which differ from the PDM-Closed YAML: 1.5 and always on)."""


def format_value(value: ParValue, decimals: int = 2) -> str:
    """Python-literal text of a value, rounded (``[-1.0, 0.0, 1.0]``, ``15.0``, ``1.0`` for True).

    Flags print as ``1.0`` / ``0.0`` as in the paper's prompt.
    """
    if isinstance(value, bool):
        return "1.0" if value else "0.0"
    if isinstance(value, tuple):
        return "[" + ", ".join(_rounded(v, decimals) for v in value) + "]"
    return _rounded(value, decimals)


def _rounded(x: float, decimals: int) -> str:
    r = round(float(x), decimals)
    return repr(r + 0.0)  # + 0.0 turns -0.0 into 0.0
