"""Safe parser of PAR replies: a python block of parameter assignments, validated.

Nothing here executes model output. The reply's python code block is parsed with
``ast.parse`` and walked with an allow-list: only assignments of *literal* values to known
parameter names are accepted (``new_args["name"] = ...``, ``name = ...``, or a whole
``new_args = {...}`` dict), with ``np.array([...])`` read as a wrapper of a literal list
(:mod:`~llm_assist.planners.assist.reply_literals`); each value is then checked against its
:class:`~llm_assist.planners.assist.params.ParamSpec`.

:func:`parse_par_reply` is a total function: for *any* input it returns a :class:`ParReply` or a
:class:`ParseError` and never raises (a last-resort guard turns an unexpected exception into
``ParseError("internal", ...)``, which the tests assert never happens).
"""

from __future__ import annotations

import ast
import re
from collections.abc import Mapping
from types import MappingProxyType

from llm_assist.planners.assist.params import (
    IDM_KEYS,
    PAR_SPECS,
    ParamKind,
    ParamSpec,
    ParValue,
)
from llm_assist.planners.assist.reply_literals import Lit, as_float, literal
from llm_assist.planners.assist.reply_scan import (
    MAX_REASON_CHARS,
    Fence,
    check_size,
    extract_reasoning,
    find_fences,
    outside_fences,
    safe_ast_parse,
)
from llm_assist.planners.assist.reply_types import (
    DEFAULT_LIMITS,
    ParReply,
    ParseError,
    ParseLimits,
    Reject,
)

__all__ = ["parse_par_reply"]

_ASSIGN_LINE_RE = re.compile(
    r"^[ \t]*(?:new_args[ \t]*\[[ \t]*['\"]([A-Za-z_]\w*)['\"][ \t]*\]|([A-Za-z_]\w*))[ \t]*=(?!=)"
)
_PY_LANGS = frozenset({"", "python", "py", "python3", "py3"})


def _validate(spec: ParamSpec, raw: Lit) -> ParValue:
    name = spec.name
    if spec.kind == ParamKind.FLAG:
        if isinstance(raw, tuple):
            if len(raw) != 1:
                raise Reject("bad_length", f"{name}: expected one value, got {len(raw)}")
            raw = raw[0]
        if isinstance(raw, bool):
            return raw
        x = as_float(name, raw)
        if x not in (0.0, 1.0):
            raise Reject("out_of_range", f"{name}: {x} is not a flag (use True/False, 0 or 1)")
        return x == 1.0
    values = raw if isinstance(raw, tuple) else (raw,)
    floats = tuple(as_float(name, v) for v in values)
    if not floats:
        raise Reject("bad_length", f"{name}: an empty list is not allowed")
    if len(floats) > spec.max_len:
        raise Reject("bad_length", f"{name}: at most {spec.max_len} values, got {len(floats)}")
    bad = [x for x in floats if not spec.in_range(x)]
    if bad:
        raise Reject("out_of_range", f"{name}: {bad[0]} is outside {spec.range_text}"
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
                raise Reject("disallowed", "chained assignments are not allowed")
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
                raise Reject("disallowed", "only `name = value` and `new_args[\"name\"] = value`"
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
            raise Reject("disallowed", f"{type(stmt).__name__} statements are not allowed; "
                                       "write only parameter assignments")
    return out


def _dict_items(node: ast.expr) -> list[tuple[str, ast.expr]]:
    if not isinstance(node, ast.Dict):
        raise Reject("disallowed", "new_args must be assigned a literal dict")
    items: list[tuple[str, ast.expr]] = []
    for k, v in zip(node.keys, node.values, strict=True):
        if not (isinstance(k, ast.Constant) and isinstance(k.value, str)):
            raise Reject("disallowed", "new_args keys must be literal strings")
        items.append((k.value, v))
    return items


def _find_par_block(text: str, fences: list[Fence]) -> tuple[str, bool, bool] | None:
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


def parse_par_reply(text: object, limits: ParseLimits = DEFAULT_LIMITS,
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
    except Reject as rej:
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
    fences = find_fences(text)
    found = _find_par_block(text, fences)
    if found is None:
        return ParseError("no_code_block", "no ```python code block with parameter assignments "
                                           "was found")
    code, fenced, unterminated = found
    check_size(code, limits, "the code block")
    tree = safe_ast_parse(code, "exec", unterminated)
    assert isinstance(tree, ast.Module)
    values: dict[str, ParValue] = {}
    for name, node in _assignments(tree, limits):
        spec = specs.get(name)
        if spec is None:
            allowed = ", ".join(specs)
            raise Reject("unknown_name", f"unknown parameter {name[:40]!r}; allowed: {allowed}")
        values[name] = _validate(spec, literal(node, limits))
    _check_policy_lengths(values)
    reasoning = extract_reasoning(text)
    if not reasoning:
        outside = outside_fences(text, fences).strip() if fenced else ""
        reasoning = " ".join(outside.split())[:MAX_REASON_CHARS]
    return ParReply(MappingProxyType(values), reasoning, code, fenced)


def _check_policy_lengths(values: Mapping[str, ParValue]) -> None:
    """IDM keys given as lists are zipped with the speed fractions: their lengths must agree."""
    lengths = {k: len(v) for k, v in values.items() if k in IDM_KEYS and isinstance(v, tuple)}
    fractions = values.get("speed_limit_fraction")
    if lengths and isinstance(fractions, tuple):
        lengths["speed_limit_fraction"] = len(fractions)
    if len(set(lengths.values())) > 1:
        detail = ", ".join(f"{k}: {n}" for k, n in lengths.items())
        raise Reject("bad_length", f"lists of policy parameters must have equal lengths ({detail})")
