"""Safe parsers of LLM replies: PAR parameter blocks and UNC waypoints.

Nothing here executes model output. A PAR reply's python code block is parsed with
``ast.parse`` and walked with an allow-list: only assignments of *literal* values to known
parameter names are accepted (``new_args["name"] = ...``, ``name = ...``, or a whole
``new_args = {...}`` dict), with ``np.array([...])`` read as a wrapper of a literal list. No
value is ever produced by ``eval``/``exec``/``ast.literal_eval``; the walker builds Python
floats itself. Before ``ast.parse`` the text is capped in length and bracket depth, because the
CPython parser can exhaust the C stack or memory on small nested inputs.

Both parsers are total functions: for *any* input they return a typed result or a
:class:`ParseError` and never raise (a last-resort guard turns an unexpected exception into
``ParseError("internal", ...)``, which the tests assert never happens).
"""

from __future__ import annotations

import ast
import json
import math
import re
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, Literal

import numpy as np

from llm_assist.planners.assist.params import (
    IDM_KEYS,
    PAR_SPECS,
    ParamKind,
    ParamSpec,
    ParValue,
)

__all__ = [
    "ParReply",
    "ParseError",
    "ParseLimits",
    "UncLimits",
    "UncReply",
    "extract_reasoning",
    "parse_par_reply",
    "parse_unc_reply",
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


class _Reject(Exception):
    """Internal control flow: carries a ParseError out of the AST walk."""

    def __init__(self, code: ErrorCode, message: str) -> None:
        super().__init__(message)
        self.error = ParseError(code, message)


_DEFAULT_LIMITS = ParseLimits()

# --------------------------------------------------------------------------- text extraction

_LANG_RE = re.compile(r"[ \t]*([A-Za-z0-9_+.-]*)")
_REASON_RE = re.compile(r"reasoning\**\s*:\**\s*(.+)", re.I)
_ASSIGN_LINE_RE = re.compile(
    r"^[ \t]*(?:new_args[ \t]*\[[ \t]*['\"]([A-Za-z_]\w*)['\"][ \t]*\]|([A-Za-z_]\w*))[ \t]*=(?!=)"
)
_PY_LANGS = frozenset({"", "python", "py", "python3", "py3"})
_MAX_REASON_CHARS = 500
_MAX_INT_DIGITS = 10  # as in the PAR walker: an integer literal above 10**9 is absurd here


_Fence = tuple[str, int, int, int, int, bool]
"""A fenced block: (language tag, block start, body start, body end, block end, unterminated).
Plain tuples: a hostile reply may hold thousands of fences."""


def _fences(text: str) -> list[_Fence]:
    """Every ```lang ... ``` block, in order; the last may run unterminated to the end.

    A hand-written scan rather than a regex: each character is looked at a bounded number of
    times, so a hostile reply (a fence followed by 20k spaces, thousands of backticks) costs
    linear time. An opening fence needs a newline after its header and no backtick in it.
    """
    out: list[_Fence] = []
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


def _outside_fences(text: str, fences: list[_Fence]) -> str:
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
    found = _REASON_RE.findall(text[:_DEFAULT_LIMITS.max_reply_chars])
    if not found:
        return ""
    line: str = found[-1].strip().strip("*").strip()
    return line[:_MAX_REASON_CHARS]


_BRACKET_STEP = np.zeros(128, np.int64)  # ASCII code -> +1 opener, -1 closer, 0 otherwise
_BRACKET_STEP[[ord(c) for c in "([{"]] = 1
_BRACKET_STEP[[ord(c) for c in ")]}"]] = -1


def _bracket_depths(text: str) -> np.ndarray:
    """(n,) int64: bracket nesting after each character (openers +1, closers -1, unclamped).

    Vectorised so that hostile replies of thousands of brackets cost C time, not a Python loop.
    """
    codes = np.frombuffer(text.encode("utf-32-le", "surrogatepass"), np.uint32)
    return np.cumsum(_BRACKET_STEP[np.minimum(codes, 127)])


def _max_depth(text: str) -> int:
    """Deepest bracket nesting; a stray closer at depth 0 is ignored (the walk is clamped at 0)."""
    if not text:
        return 0
    depth = _bracket_depths(text)
    clamped = depth - np.minimum(np.minimum.accumulate(depth), 0)  # reflected at 0
    return int(clamped.max())


def _check_size(text: str, limits: ParseLimits, what: str) -> None:
    if len(text) > limits.max_code_chars:
        raise _Reject("too_long", f"{what} has {len(text)} characters, the limit is "
                                  f"{limits.max_code_chars}")
    depth = _max_depth(text)
    if depth > limits.max_depth:
        raise _Reject("too_deep", f"{what} nests brackets {depth} deep, the limit is "
                                  f"{limits.max_depth}")


def _safe_ast_parse(source: str, mode: Literal["exec", "eval"], unterminated: bool) -> ast.AST:
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # SyntaxWarnings of odd literals are not our output
            return ast.parse(source, mode=mode)
    except (SyntaxError, ValueError, MemoryError, RecursionError, OverflowError) as exc:
        if unterminated:
            raise _Reject("truncated", "the code block is not closed and does not parse "
                                       "(reply cut off?)") from None
        detail = exc.msg if isinstance(exc, SyntaxError) else type(exc).__name__
        raise _Reject("syntax", f"the code block is not valid Python: {detail}") from None


# --------------------------------------------------------------------------- literal walker

_NP_NAMES = frozenset({"np", "numpy"})
_ARRAY_FUNCS = frozenset({"array", "asarray", "asanyarray"})
_DTYPE_NAMES = frozenset({"float", "float64", "float32", "float_", "double"})

_Lit = float | int | bool | tuple[Any, ...]


def _is_array_call(node: ast.Call) -> bool:
    f = node.func
    if isinstance(f, ast.Attribute):
        return isinstance(f.value, ast.Name) and f.value.id in _NP_NAMES and f.attr in _ARRAY_FUNCS
    return isinstance(f, ast.Name) and f.id in _ARRAY_FUNCS


def _is_dtype(node: ast.expr) -> bool:
    if isinstance(node, ast.Name):
        return node.id in _DTYPE_NAMES
    if isinstance(node, ast.Attribute):
        return (isinstance(node.value, ast.Name) and node.value.id in _NP_NAMES
                and node.attr in _DTYPE_NAMES)
    return isinstance(node, ast.Constant) and node.value in ("float", "float64", "float32")


def _number(node: ast.expr) -> float | int | bool:
    """A numeric constant, optionally signed. Bools pass through (checked by the caller)."""
    sign = 1
    while isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub | ast.UAdd):
        if isinstance(node.op, ast.USub):
            sign = -sign
        node = node.operand
        if isinstance(node, ast.Constant) and isinstance(node.value, bool):
            raise _Reject("bad_value", "a sign in front of True/False is not a number")
    if isinstance(node, ast.Constant):
        v = node.value
        if isinstance(v, bool):
            return v
        if isinstance(v, int | float):
            if isinstance(v, int) and abs(v) > 10**9:
                raise _Reject("out_of_range", "an integer literal is absurdly large")
            return sign * v
        raise _Reject("bad_value", f"a {type(v).__name__} literal is not a number")
    raise _Reject("disallowed", f"only literal numbers are allowed, not {type(node).__name__}")


def _literal(node: ast.expr, limits: ParseLimits, *, nested_ok: bool = False) -> _Lit:
    """A number, or a flat list/tuple of numbers (two levels when ``nested_ok``)."""
    if isinstance(node, ast.Call):
        if not _is_array_call(node):
            raise _Reject("disallowed", "function calls are not allowed (only np.array([...]))")
        if len(node.args) != 1 or any(k.arg != "dtype" or not _is_dtype(k.value)
                                      for k in node.keywords):
            raise _Reject("disallowed", "np.array takes exactly one literal list (and dtype=float)")
        return _literal(node.args[0], limits, nested_ok=nested_ok)
    if isinstance(node, ast.List | ast.Tuple):
        if len(node.elts) > limits.max_list_items:
            raise _Reject("bad_length", f"a list has {len(node.elts)} items, the limit is "
                                        f"{limits.max_list_items}")
        items: list[Any] = []
        for e in node.elts:
            if isinstance(e, ast.List | ast.Tuple) or (isinstance(e, ast.Call)
                                                        and _is_array_call(e)):
                if not nested_ok:
                    raise _Reject("bad_value", "nested lists are not allowed here")
                items.append(_literal(e, limits, nested_ok=False))
            else:
                items.append(_number(e))
        return tuple(items)
    return _number(node)


# --------------------------------------------------------------------------- PAR validation


def _as_float(name: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise _Reject("bad_value", f"{name}: expected a number, got {v!r}")
    try:
        x = float(v)
    except OverflowError:  # an integer too large for a float (a 400-digit JSON number)
        raise _Reject("out_of_range", f"{name}: an integer with {len(str(abs(v)))} digits is "
                                      "out of range") from None
    if not math.isfinite(x):
        raise _Reject("not_finite", f"{name}: {x} is not a finite number")
    return x


def _validate(spec: ParamSpec, raw: _Lit) -> ParValue:
    name = spec.name
    if spec.kind == ParamKind.FLAG:
        if isinstance(raw, tuple):
            if len(raw) != 1:
                raise _Reject("bad_length", f"{name}: expected one value, got {len(raw)}")
            raw = raw[0]
        if isinstance(raw, bool):
            return raw
        x = _as_float(name, raw)
        if x not in (0.0, 1.0):
            raise _Reject("out_of_range", f"{name}: {x} is not a flag (use True/False, 0 or 1)")
        return x == 1.0
    values = raw if isinstance(raw, tuple) else (raw,)
    floats = tuple(_as_float(name, v) for v in values)
    if not floats:
        raise _Reject("bad_length", f"{name}: an empty list is not allowed")
    if len(floats) > spec.max_len:
        raise _Reject("bad_length", f"{name}: at most {spec.max_len} values, got {len(floats)}")
    bad = [x for x in floats if not spec.in_range(x)]
    if bad:
        raise _Reject("out_of_range", f"{name}: {bad[0]} is outside {spec.range_text}"
                                      + (f" {spec.unit}" if spec.unit else ""))
    if spec.kind == ParamKind.LIST:
        return floats
    return floats[0] if len(floats) == 1 else floats


def _assignments(tree: ast.Module, limits: ParseLimits) -> list[tuple[str, ast.expr]]:
    """(name, value node) pairs in order; rejects every statement outside the allow-list."""
    out: list[tuple[str, ast.expr]] = []
    for stmt in tree.body:
        if isinstance(stmt, ast.Assign):
            if len(stmt.targets) != 1:
                raise _Reject("disallowed", "chained assignments are not allowed")
            target = stmt.targets[0]
            if isinstance(target, ast.Name):
                if target.id == "new_args":
                    out.extend(_dict_items(stmt.value))
                else:
                    out.append((target.id, stmt.value))
            elif (isinstance(target, ast.Subscript) and isinstance(target.value, ast.Name)
                  and target.value.id == "new_args" and isinstance(target.slice, ast.Constant)
                  and isinstance(target.slice.value, str)):
                out.append((target.slice.value, stmt.value))
            else:
                raise _Reject("disallowed", "only `name = value` and `new_args[\"name\"] = value`"
                                            " assignments are allowed")
        elif isinstance(stmt, ast.Expr) and isinstance(stmt.value, ast.Call) and (
            isinstance(stmt.value.func, ast.Attribute)
            and isinstance(stmt.value.func.value, ast.Name)
            and stmt.value.func.value.id == "new_args" and stmt.value.func.attr == "update"
            and len(stmt.value.args) == 1 and not stmt.value.keywords
        ):
            out.extend(_dict_items(stmt.value.args[0]))
        elif isinstance(stmt, ast.Expr) and isinstance(stmt.value, ast.Constant) and isinstance(
            stmt.value.value, str
        ):
            continue  # a docstring-like comment
        elif isinstance(stmt, ast.Pass):
            continue
        elif isinstance(stmt, ast.Import) and all(
            a.name == "numpy" and a.asname in (None, "np") for a in stmt.names
        ):
            continue  # `import numpy as np` is inert here: nothing is executed
        else:
            raise _Reject("disallowed", f"{type(stmt).__name__} statements are not allowed; "
                                        "write only parameter assignments")
    return out


def _dict_items(node: ast.expr) -> list[tuple[str, ast.expr]]:
    if not isinstance(node, ast.Dict):
        raise _Reject("disallowed", "new_args must be assigned a literal dict")
    items: list[tuple[str, ast.expr]] = []
    for k, v in zip(node.keys, node.values, strict=True):
        if not (isinstance(k, ast.Constant) and isinstance(k.value, str)):
            raise _Reject("disallowed", "new_args keys must be literal strings")
        items.append((k.value, v))
    return items


def _find_par_block(text: str, fences: list[_Fence]) -> tuple[str, bool, bool] | None:
    """(code, fenced, unterminated) of the last python code block, else bare assignment lines."""
    blocks = [f for f in fences if f[0].lower() in _PY_LANGS]
    if blocks:
        _lang, _start, body_start, body_end, _end, unterminated = blocks[-1]
        return text[body_start:body_end], True, unterminated
    lines = [ln for ln in text.splitlines() if "=" in ln and _ASSIGN_LINE_RE.match(ln)]
    lines = [ln for ln in lines if _line_name(ln) in PAR_SPECS or _line_name(ln) == "new_args"]
    if lines:
        return "\n".join(ln.strip() for ln in lines), False, False
    return None


def _line_name(line: str) -> str:
    m = _ASSIGN_LINE_RE.match(line)
    if m is None:
        return ""
    return m.group(1) or m.group(2) or ""


def parse_par_reply(text: object, limits: ParseLimits = _DEFAULT_LIMITS,
                    specs: Mapping[str, ParamSpec] = PAR_SPECS) -> ParReply | ParseError:
    """Parse and validate a PAR reply (never raises, never executes anything).

    Args:
        text: The raw reply.
        limits: Size limits.
        specs: Allowed parameters and their bounds.

    Returns:
        :class:`ParReply` with the assigned parameters, or :class:`ParseError`.
    """
    try:
        return _parse_par(text, limits, specs)
    except _Reject as rej:
        return rej.error
    except Exception as exc:  # last-resort guard: the parser must be total
        return ParseError("internal", f"parser failure {type(exc).__name__}")


def _parse_par(text: object, limits: ParseLimits,
               specs: Mapping[str, ParamSpec]) -> ParReply | ParseError:
    if not isinstance(text, str):
        return ParseError("not_text", f"the reply is a {type(text).__name__}, not text")
    if len(text) > limits.max_reply_chars:
        return ParseError("too_long", f"the reply has {len(text)} characters, the limit is "
                                      f"{limits.max_reply_chars}")
    fences = _fences(text)
    found = _find_par_block(text, fences)
    if found is None:
        return ParseError("no_code_block", "no ```python code block with parameter assignments "
                                           "was found")
    code, fenced, unterminated = found
    _check_size(code, limits, "the code block")
    tree = _safe_ast_parse(code, "exec", unterminated)
    assert isinstance(tree, ast.Module)
    values: dict[str, ParValue] = {}
    for name, node in _assignments(tree, limits):
        spec = specs.get(name)
        if spec is None:
            allowed = ", ".join(specs)
            raise _Reject("unknown_name", f"unknown parameter {name[:40]!r}; allowed: {allowed}")
        values[name] = _validate(spec, _literal(node, limits))
    _check_policy_lengths(values)
    reasoning = extract_reasoning(text)
    if not reasoning:
        outside = _outside_fences(text, fences).strip() if fenced else ""
        reasoning = " ".join(outside.split())[:_MAX_REASON_CHARS]
    return ParReply(MappingProxyType(values), reasoning, code, fenced)


def _check_policy_lengths(values: Mapping[str, ParValue]) -> None:
    """IDM keys given as lists are zipped with the speed fractions: their lengths must agree."""
    lengths = {k: len(v) for k, v in values.items() if k in IDM_KEYS and isinstance(v, tuple)}
    fractions = values.get("speed_limit_fraction")
    if lengths and isinstance(fractions, tuple):
        lengths["speed_limit_fraction"] = len(fractions)
    if len(set(lengths.values())) > 1:
        detail = ", ".join(f"{k}: {n}" for k, n in lengths.items())
        raise _Reject("bad_length", f"lists of policy parameters must have equal lengths ({detail})")


# --------------------------------------------------------------------------- UNC

# Case-insensitive by classes: faster than re.I on long replies with no label in them.
_TRAJ_LABEL_RE = re.compile(r"[Tt][Rr][Aa][Jj][Ee][Cc][Tt][Oo][Rr][Yy][^:\n\[]{0,40}:")


_MAX_LABELS_TRIED = 8  # the last few "Trajectory:" labels; bounds the work on a hostile reply


def _bracketed(text: str, start: int, depth: np.ndarray,
               max_chars: int) -> tuple[str, bool] | None:
    """The balanced ``[...]`` beginning at the first '[' at or after ``start``.

    ``depth`` is :func:`_bracket_depths` of ``text``; any closer closes the innermost open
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
        raise _Reject("bad_value", f"{what} must be a list of (x, y) pairs")
    if len(raw) != limits.num_waypoints:
        raise _Reject("bad_length", f"expected {limits.num_waypoints} waypoints, got {len(raw)}")
    out: list[tuple[float, float]] = []
    for k, p in enumerate(raw):
        if not isinstance(p, tuple | list) or len(p) not in (2, 3):
            raise _Reject("bad_value", f"waypoint {k + 1} must be (x, y)")
        x, y = _as_float("x", p[0]), _as_float("y", p[1])
        if abs(x) > limits.max_abs_coord_m or abs(y) > limits.max_abs_coord_m:
            raise _Reject("out_of_range", f"waypoint {k + 1} ({x}, {y}) is farther than "
                                          f"{limits.max_abs_coord_m} m")
        out.append((x, y))
    prev = (0.0, 0.0)
    max_step = limits.max_speed_mps * limits.interval_s
    for k, (x, y) in enumerate(out):
        if math.hypot(x - prev[0], y - prev[1]) > max_step:
            raise _Reject("out_of_range", f"waypoint {k + 1} implies more than "
                                          f"{limits.max_speed_mps} m/s")
        prev = (x, y)
    return tuple(out)


def _json_reject_constant(name: str) -> float:
    raise _Reject("not_finite", f"{name} is not a finite number")


def _json_int(digits: str) -> int:
    # Bounded before conversion: a 5000-digit number would otherwise hit Python's int limit.
    if len(digits.lstrip("-")) > _MAX_INT_DIGITS:
        raise _Reject("out_of_range", f"an integer with {len(digits)} digits is out of range")
    return int(digits)


def _parse_unc_json(text: str, limits: UncLimits, plimits: ParseLimits) -> UncReply | None:
    i = text.find("{")
    j = text.rfind("}")
    if i < 0 or j <= i or '"waypoints"' not in text[i:j + 1]:
        return None
    blob = text[i:j + 1]
    _check_size(blob, plimits, "the JSON object")
    try:
        data = json.loads(blob, parse_constant=_json_reject_constant, parse_int=_json_int)
    except _Reject:
        raise
    except (ValueError, RecursionError, MemoryError):
        raise _Reject("syntax", "the JSON object does not parse") from None
    if not isinstance(data, dict) or "waypoints" not in data:
        raise _Reject("bad_value", "the JSON object has no \"waypoints\" list")
    wps = _waypoints(data["waypoints"], limits, "waypoints")
    reason = data.get("reasoning", "")
    reasoning = reason.strip()[:_MAX_REASON_CHARS] if isinstance(reason, str) else ""
    return UncReply(wps, reasoning or extract_reasoning(text), "json")


def parse_unc_reply(text: object, limits: UncLimits | None = None,
                    parse_limits: ParseLimits = _DEFAULT_LIMITS) -> UncReply | ParseError:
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
    except _Reject as rej:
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
    depth = _bracket_depths(text) if labels else np.zeros(0, np.int64)
    for m in reversed(labels):
        found = _bracketed(text, m.end(), depth, plimits.max_code_chars)
        if found is None:
            continue
        blob, closed = found
        try:
            _check_size(blob, plimits, "the waypoint list")
            if not closed:
                raise _Reject("truncated", "the waypoint list is not closed (reply cut off?)")
            tree = _safe_ast_parse(blob, "eval", False)
            assert isinstance(tree, ast.Expression)
            raw = _literal(tree.body, plimits, nested_ok=True)
            wps = _waypoints(raw, limits, "the trajectory")
        except _Reject as rej:
            last_error = last_error or rej.error
            continue
        return UncReply(wps, extract_reasoning(text[m.end():]) or extract_reasoning(text),
                        "trajectory_line")
    try:
        js = _parse_unc_json(text, limits, plimits)
    except _Reject as rej:
        return last_error or rej.error
    if js is not None:
        return js
    return last_error or ParseError(
        "no_code_block", "no 'Trajectory: [(x, y), ...]' line with waypoints was found")
