"""Linear-time scans of a raw reply and the guards run before ``ast.parse``.

Fenced blocks, the "Reasoning:" line and bracket depths are found by scans whose cost is linear
in the reply (hostile replies hold thousands of fences or brackets). The text handed to
``ast.parse`` is capped in length and bracket depth first, because the CPython parser can
exhaust the C stack or memory on small nested inputs.
"""

from __future__ import annotations

import ast
import re
import warnings
from typing import Literal

import numpy as np

from llm_assist.planners.assist.reply_types import DEFAULT_LIMITS, ParseLimits, Reject

__all__ = [
    "MAX_REASON_CHARS",
    "Fence",
    "bracket_depths",
    "check_size",
    "extract_reasoning",
    "find_fences",
    "outside_fences",
    "safe_ast_parse",
]

_LANG_RE = re.compile(r"[ \t]*([A-Za-z0-9_+.-]*)")
_REASON_RE = re.compile(r"reasoning\**\s*:\**\s*(.+)", re.I)
MAX_REASON_CHARS = 500


Fence = tuple[str, int, int, int, int, bool]
"""A fenced block: (language tag, block start, body start, body end, block end, unterminated).
Plain tuples: a hostile reply may hold thousands of fences."""


def find_fences(text: str) -> list[Fence]:
    """Every ```lang ... ``` block, in order; the last may run unterminated to the end.

    A hand-written scan rather than a regex: each character is looked at a bounded number of
    times, so a hostile reply (a fence followed by 20k spaces, thousands of backticks) costs
    linear time. An opening fence needs a newline after its header and no backtick in it.
    """
    out: list[Fence] = []
    pos = 0
    newline = -1  # the next newline at or after the current fence (cached: keeps the scan linear)
    while True:
        i = text.find("```", pos)
        if i < 0:
            return out
        if newline < i + 3:
            newline = text.find("\n", i + 3)
        if newline < 0:
            return out
        if text.find("`", i + 3, newline) >= 0:
            pos = i + 1  # not an opening fence here; a later backtick may start one
            continue
        lang_match = _LANG_RE.match(text, i + 3, newline)
        lang = lang_match.group(1) if lang_match else ""
        close = text.find("```", newline + 1)
        if close < 0:
            out.append((lang, i, newline + 1, len(text), len(text), True))
            return out
        out.append((lang, i, newline + 1, close, close + 3, False))
        pos = close + 3


def outside_fences(text: str, fences: list[Fence]) -> str:
    """The reply with every fenced block replaced by a space."""
    parts: list[str] = []
    pos = 0
    for fence in fences:
        parts.append(text[pos:fence[1]])
        pos = fence[4]
    parts.append(text[pos:])
    return " ".join(parts)


def extract_reasoning(text: str) -> str:
    """The text after the last "Reasoning:" label (one line, at most 500 chars), or ``""``."""
    if not isinstance(text, str):
        return ""
    found = _REASON_RE.findall(text[:DEFAULT_LIMITS.max_reply_chars])
    if not found:
        return ""
    line: str = found[-1].strip().strip("*").strip()
    return line[:MAX_REASON_CHARS]


_BRACKET_STEP = np.zeros(128, np.int64)  # ASCII code -> +1 opener, -1 closer, 0 otherwise
_BRACKET_STEP[[ord(c) for c in "([{"]] = 1
_BRACKET_STEP[[ord(c) for c in ")]}"]] = -1


def bracket_depths(text: str) -> np.ndarray:
    """(n,) int64: bracket nesting after each character (openers +1, closers -1, unclamped).

    Vectorised so that hostile replies of thousands of brackets cost C time, not a Python loop.
    """
    codes = np.frombuffer(text.encode("utf-32-le", "surrogatepass"), np.uint32)
    return np.cumsum(_BRACKET_STEP[np.minimum(codes, 127)])


def _max_depth(text: str) -> int:
    """Deepest bracket nesting; a stray closer at depth 0 is ignored (the walk is clamped at 0)."""
    if not text:
        return 0
    depth = bracket_depths(text)
    clamped = depth - np.minimum(np.minimum.accumulate(depth), 0)  # reflected at 0
    return int(clamped.max())


def check_size(text: str, limits: ParseLimits, what: str) -> None:
    if len(text) > limits.max_code_chars:
        raise Reject("too_long", f"{what} has {len(text)} characters, the limit is "
                                 f"{limits.max_code_chars}")
    depth = _max_depth(text)
    if depth > limits.max_depth:
        raise Reject("too_deep", f"{what} nests brackets {depth} deep, the limit is "
                                 f"{limits.max_depth}")


def safe_ast_parse(source: str, mode: Literal["exec", "eval"], unterminated: bool) -> ast.AST:
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # SyntaxWarnings of odd literals are not our output
            return ast.parse(source, mode=mode)
    except (SyntaxError, ValueError, MemoryError, RecursionError, OverflowError) as exc:
        if unterminated:
            raise Reject("truncated", "the code block is not closed and does not parse "
                                      "(reply cut off?)") from None
        detail = exc.msg if isinstance(exc, SyntaxError) else type(exc).__name__
        raise Reject("syntax", f"the code block is not valid Python: {detail}") from None
