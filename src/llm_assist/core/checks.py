"""One range validator for config fields: finite real numbers inside a stated interval.

Configs check their fields in ``__post_init__`` with :func:`check_range` (or the shorthands
:func:`check_positive` / :func:`check_non_negative`), so every bound is checked the same way:
a bool, a non-number, NaN and +-inf are always rejected (a bound like ``v > 0`` alone would let
``inf`` through), and the message names the owner, the field, the rule and the value.
"""

from __future__ import annotations

import math
from typing import Any

__all__ = ["check_non_negative", "check_positive", "check_range"]


def check_range(owner: str, name: str, value: Any, *, lo: float | None = None,
                hi: float | None = None, lo_open: bool = False, hi_open: bool = False) -> None:
    """Require ``value`` to be a finite real number in the interval.

    Args:
        owner: Name of the config class (for the message).
        name: Field name.
        value: The value.
        lo, hi: Bounds (None: unbounded on that side).
        lo_open, hi_open: Exclude the bound itself.

    Raises:
        ValueError: ``"<owner>.<name> must be finite and in [lo, hi), got <value>"``.
    """
    ok = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
    if ok and lo is not None:
        ok = value > lo if lo_open else value >= lo
    if ok and hi is not None:
        ok = value < hi if hi_open else value <= hi
    if not ok:
        raise ValueError(f"{owner}.{name} must be {_rule(lo, hi, lo_open, hi_open)}, "
                         f"got {value!r}")


def _rule(lo: float | None, hi: float | None, lo_open: bool, hi_open: bool) -> str:
    if lo is not None and hi is not None:
        return f"finite and in {'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"
    if lo is not None:
        return f"finite and {'>' if lo_open else '>='} {lo:g}"
    if hi is not None:
        return f"finite and {'<' if hi_open else '<='} {hi:g}"
    return "a finite number"


def check_positive(owner: object, *names: str) -> None:
    """:func:`check_range` ``> 0`` for the named fields of a config object."""
    for n in names:
        check_range(type(owner).__name__, n, getattr(owner, n), lo=0.0, lo_open=True)


def check_non_negative(owner: object, *names: str) -> None:
    """:func:`check_range` ``>= 0`` for the named fields of a config object."""
    for n in names:
        check_range(type(owner).__name__, n, getattr(owner, n), lo=0.0)
