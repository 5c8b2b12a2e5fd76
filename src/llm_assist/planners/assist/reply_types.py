"""Outcomes and limits of the reply parsers: typed results, size limits, the error taxonomy.

Both parsers (:mod:`~llm_assist.planners.assist.reply_par`,
:mod:`~llm_assist.planners.assist.reply_unc`) return one of these records and never raise;
:class:`Reject` carries a :class:`ParseError` out of their inner checks.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

from llm_assist.planners.assist.params import ParValue

__all__ = [
    "DEFAULT_LIMITS",
    "ErrorCode",
    "ParReply",
    "ParseError",
    "ParseLimits",
    "Reject",
    "UncLimits",
    "UncReply",
]

ErrorCode = Literal[
    "not_text",  # the reply is not a str
    "too_long",  # reply or code block over the size limit
    "too_deep",  # bracket nesting over the depth limit
    "no_code_block",  # nothing that looks like the requested output
    "truncated",  # an unterminated block that does not parse (reply cut off)
    "syntax",  # the block is not valid Python / JSON
    "disallowed",  # a statement or expression outside the allow-list
    "unknown_name",  # an assignment to a name that is not a parameter
    "bad_value",  # wrong type (a string, a bool where a number belongs, nested lists)
    "not_finite",  # inf or nan
    "out_of_range",  # a number outside its bounds
    "bad_length",  # a list too long / empty / lists of different lengths
    "internal",  # an unexpected exception in the parser (a bug; never expected)
]


@dataclass(frozen=True, slots=True)
class ParseError:
    """Why a reply was rejected.

    Attributes:
        code: Machine-readable failure class (the taxonomy logged per query).
        message: One human-readable sentence, also fed back to the LLM.
    """

    code: ErrorCode
    message: str
    ok: Literal[False] = False

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {"ok": False, "code": self.code, "message": self.message}


@dataclass(frozen=True, slots=True)
class ParseLimits:
    """Size limits applied before any parsing.

    Attributes:
        max_reply_chars: Longest reply accepted.
        max_code_chars: Longest code block (or JSON object / waypoint list) handed to a parser.
        max_depth: Deepest bracket nesting handed to a parser.
        max_list_items: Longest literal list accepted anywhere.
    """

    max_reply_chars: int = 20_000
    max_code_chars: int = 4_000
    max_depth: int = 8
    max_list_items: int = 32


@dataclass(frozen=True, slots=True)
class ParReply:
    """A validated PAR reply.

    Attributes:
        values: The parameters the reply sets, validated (floats, tuples of floats, bools).
            Empty when the model proposes no change, which the paper allows.
        reasoning: The "Reasoning:" sentence (or the text outside the block), trimmed.
        code: The code block that was parsed.
        fenced: Whether it came from a fenced block (False: bare assignment lines).
    """

    values: Mapping[str, ParValue]
    reasoning: str = ""
    code: str = ""
    fenced: bool = True
    ok: Literal[True] = True

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {
            "ok": True,
            "values": {k: list(v) if isinstance(v, tuple) else v for k, v in self.values.items()},
            "reasoning": self.reasoning,
            "fenced": self.fenced,
        }


@dataclass(frozen=True, slots=True)
class UncLimits:
    """Bounds on UNC waypoints (scene frame, metres).

    Attributes:
        num_waypoints: Waypoints required (the paper: 4, at t+2, t+4, t+6, t+8 s).
        interval_s: Time between waypoints.
        max_abs_coord_m: Largest |x| or |y| accepted.
        max_speed_mps: Largest implied average speed between consecutive waypoints (the first
            from the ego at the origin).
    """

    num_waypoints: int = 4
    interval_s: float = 2.0
    max_abs_coord_m: float = 300.0
    max_speed_mps: float = 40.0


@dataclass(frozen=True, slots=True)
class UncReply:
    """Validated UNC waypoints.

    Attributes:
        waypoints: ``num_waypoints`` (x, y) pairs in the scene frame [m], at ``interval_s``.
        reasoning: The "Reasoning:" sentence, trimmed.
        format: ``"trajectory_line"`` (the paper's ``Trajectory: [...]``) or ``"json"``.
    """

    waypoints: tuple[tuple[float, float], ...]
    reasoning: str = ""
    format: Literal["trajectory_line", "json"] = "trajectory_line"
    ok: Literal[True] = True

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {"ok": True, "waypoints": [list(w) for w in self.waypoints],
                "reasoning": self.reasoning, "format": self.format}


class Reject(Exception):
    """Internal control flow: carries a ParseError out of the AST walk."""

    def __init__(self, code: ErrorCode, message: str) -> None:
        super().__init__(message)
        self.error = ParseError(code, message)


DEFAULT_LIMITS = ParseLimits()
