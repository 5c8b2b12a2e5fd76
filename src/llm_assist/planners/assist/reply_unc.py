"""Safe parser of UNC replies: four waypoints, from a ``Trajectory:`` line or a JSON object.

Nothing here executes model output: a bracketed waypoint list is parsed with ``ast.parse`` and
read by the allow-listed literal walker (:mod:`~llm_assist.planners.assist.reply_literals`); the
JSON form is read by ``json.loads`` with non-finite constants and huge integers rejected.

:func:`parse_unc_reply` is a total function: for *any* input it returns a :class:`UncReply` or a
:class:`ParseError` and never raises (a last-resort guard turns an unexpected exception into
``ParseError("internal", ...)``, which the tests assert never happens).
"""

from __future__ import annotations

import ast
import json
import math
import re
from typing import Any

import numpy as np

from llm_assist.planners.assist.reply_literals import as_float, literal
from llm_assist.planners.assist.reply_scan import (
    MAX_REASON_CHARS,
    bracket_depths,
    check_size,
    extract_reasoning,
    safe_ast_parse,
)
from llm_assist.planners.assist.reply_types import (
    DEFAULT_LIMITS,
    ParseError,
    ParseLimits,
    Reject,
    UncLimits,
    UncReply,
)

__all__ = ["parse_unc_reply"]

_MAX_INT_DIGITS = 10  # as in the literal walker: an integer literal above 10**9 is absurd here

# Case-insensitive by classes: faster than re.I on long replies with no label in them.
_TRAJ_LABEL_RE = re.compile(r"[Tt][Rr][Aa][Jj][Ee][Cc][Tt][Oo][Rr][Yy][^:\n\[]{0,40}:")


_MAX_LABELS_TRIED = 8  # the last few "Trajectory:" labels; bounds the work on a hostile reply


def _bracketed(text: str, start: int, depth: np.ndarray,
               max_chars: int) -> tuple[str, bool] | None:
    """The balanced ``[...]`` beginning at the first '[' at or after ``start``.

    ``depth`` is :func:`bracket_depths` of ``text``; any closer closes the innermost open
    bracket (a mismatch of kinds is the literal parser's to reject). Returns (substring, closed),
    the substring cut at ``max_chars + 1`` characters; ``None`` if no '[' follows within a few
    characters.
    """
    i = text.find("[", start, start + 80)
    if i < 0:
        return None
    window = depth[i:i + max_chars + 1]
    back = np.flatnonzero(window < depth[i])  # depth steps by one: the first drop is the closer
    if back.size == 0:
        return text[i:i + max_chars + 1], False
    return text[i:i + int(back[0]) + 1], True


def _waypoints(raw: Any, limits: UncLimits, what: str) -> tuple[tuple[float, float], ...]:
    if not isinstance(raw, tuple | list):
        raise Reject("bad_value", f"{what} must be a list of (x, y) pairs")
    if len(raw) != limits.num_waypoints:
        raise Reject("bad_length", f"expected {limits.num_waypoints} waypoints, got {len(raw)}")
    out: list[tuple[float, float]] = []
    for k, p in enumerate(raw):
        if not isinstance(p, tuple | list) or len(p) not in (2, 3):
            raise Reject("bad_value", f"waypoint {k + 1} must be (x, y)")
        x, y = as_float("x", p[0]), as_float("y", p[1])
        if abs(x) > limits.max_abs_coord_m or abs(y) > limits.max_abs_coord_m:
            raise Reject("out_of_range", f"waypoint {k + 1} ({x}, {y}) is farther than "
                                         f"{limits.max_abs_coord_m} m")
        out.append((x, y))
    prev = (0.0, 0.0)
    max_step = limits.max_speed_mps * limits.interval_s
    for k, (x, y) in enumerate(out):
        if math.hypot(x - prev[0], y - prev[1]) > max_step:
            raise Reject("out_of_range", f"waypoint {k + 1} implies more than "
                                         f"{limits.max_speed_mps} m/s")
        prev = (x, y)
    return tuple(out)


def _json_reject_constant(name: str) -> float:
    raise Reject("not_finite", f"{name} is not a finite number")


def _json_int(digits: str) -> int:
    # Bounded before conversion: a 5000-digit number would otherwise hit Python's int limit.
    if len(digits.lstrip("-")) > _MAX_INT_DIGITS:
        raise Reject("out_of_range", f"an integer with {len(digits)} digits is out of range")
    return int(digits)


def _parse_unc_json(text: str, limits: UncLimits, plimits: ParseLimits) -> UncReply | None:
    i = text.find("{")
    j = text.rfind("}")
    if i < 0 or j <= i or '"waypoints"' not in text[i:j + 1]:
        return None
    blob = text[i:j + 1]
    check_size(blob, plimits, "the JSON object")
    try:
        data = json.loads(blob, parse_constant=_json_reject_constant, parse_int=_json_int)
    except Reject:
        raise
    except (ValueError, RecursionError, MemoryError):
        raise Reject("syntax", "the JSON object does not parse") from None
    if not isinstance(data, dict) or "waypoints" not in data:
        raise Reject("bad_value", "the JSON object has no \"waypoints\" list")
    wps = _waypoints(data["waypoints"], limits, "waypoints")
    reason = data.get("reasoning", "")
    reasoning = reason.strip()[:MAX_REASON_CHARS] if isinstance(reason, str) else ""
    return UncReply(wps, reasoning or extract_reasoning(text), "json")


def parse_unc_reply(text: object, limits: UncLimits | None = None,
                    parse_limits: ParseLimits = DEFAULT_LIMITS) -> UncReply | ParseError:
    """Parse and validate UNC waypoints (never raises, never executes anything).

    Accepts the paper's ``Trajectory: [(x, y), ...]`` line (labels may carry markdown or a
    suffix such as ``Trajectory (MOST IMPORTANT):``; the last label that parses wins) and the
    JSON form ``{"reasoning": ..., "waypoints": [[x, y], ...]}`` of the grammar-constrained
    backend. A third number per waypoint (a heading) is ignored.

    Args:
        text: The raw reply.
        limits: Waypoint count and bounds.
        parse_limits: Size limits.

    Returns:
        :class:`UncReply` or :class:`ParseError`.
    """
    try:
        return _parse_unc(text, limits or UncLimits(), parse_limits)
    except Reject as rej:
        return rej.error
    except Exception as exc:  # last-resort guard: the parser must be total
        return ParseError("internal", f"parser failure {type(exc).__name__}")


def _parse_unc(text: object, limits: UncLimits, plimits: ParseLimits) -> UncReply | ParseError:
    if not isinstance(text, str):
        return ParseError("not_text", f"the reply is a {type(text).__name__}, not text")
    if len(text) > plimits.max_reply_chars:
        return ParseError("too_long", f"the reply has {len(text)} characters, the limit is "
                                      f"{plimits.max_reply_chars}")
    last_error: ParseError | None = None
    labels = list(_TRAJ_LABEL_RE.finditer(text))[-_MAX_LABELS_TRIED:]
    depth = bracket_depths(text) if labels else np.zeros(0, np.int64)
    for m in reversed(labels):
        found = _bracketed(text, m.end(), depth, plimits.max_code_chars)
        if found is None:
            continue
        blob, closed = found
        try:
            check_size(blob, plimits, "the waypoint list")
            if not closed:
                raise Reject("truncated", "the waypoint list is not closed (reply cut off?)")
            tree = safe_ast_parse(blob, "eval", False)
            assert isinstance(tree, ast.Expression)
            raw = literal(tree.body, plimits, nested_ok=True)
            wps = _waypoints(raw, limits, "the trajectory")
        except Reject as rej:
            last_error = last_error or rej.error
            continue
        return UncReply(wps, extract_reasoning(text[m.end():]) or extract_reasoning(text),
                        "trajectory_line")
    try:
        js = _parse_unc_json(text, limits, plimits)
    except Reject as rej:
        return last_error or rej.error
    if js is not None:
        return js
    return last_error or ParseError(
        "no_code_block", "no 'Trajectory: [(x, y), ...]' line with waypoints was found")
