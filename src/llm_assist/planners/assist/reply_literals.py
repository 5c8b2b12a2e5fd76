"""The allow-listed literal walker: numbers and literal lists read from an ``ast`` node.

No value is ever produced by ``eval``/``exec``/``ast.literal_eval``: the walker accepts signed
numeric constants, flat (or, for waypoints, two-level) lists and tuples of them, and
``np.array([...])`` as a wrapper of a literal list, and builds the Python numbers itself.
"""

from __future__ import annotations

import ast
import math
from typing import Any

from llm_assist.planners.assist.reply_types import ParseLimits, Reject

__all__ = ["Lit", "as_float", "literal"]

_NP_NAMES = frozenset({"np", "numpy"})
_ARRAY_FUNCS = frozenset({"array", "asarray", "asanyarray"})
_DTYPE_NAMES = frozenset({"float", "float64", "float32", "float_", "double"})

Lit = float | int | bool | tuple[Any, ...]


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
            raise Reject("bad_value", "a sign in front of True/False is not a number")
    if isinstance(node, ast.Constant):
        v = node.value
        if isinstance(v, bool):
            return v
        if isinstance(v, int | float):
            if isinstance(v, int) and abs(v) > 10**9:
                raise Reject("out_of_range", "an integer literal is absurdly large")
            return sign * v
        raise Reject("bad_value", f"a {type(v).__name__} literal is not a number")
    raise Reject("disallowed", f"only literal numbers are allowed, not {type(node).__name__}")


def literal(node: ast.expr, limits: ParseLimits, *, nested_ok: bool = False) -> Lit:
    """A number, or a flat list/tuple of numbers (two levels when ``nested_ok``)."""
    if isinstance(node, ast.Call):
        if not _is_array_call(node):
            raise Reject("disallowed", "function calls are not allowed (only np.array([...]))")
        if len(node.args) != 1 or any(k.arg != "dtype" or not _is_dtype(k.value)
                                      for k in node.keywords):
            raise Reject("disallowed", "np.array takes exactly one literal list (and dtype=float)")
        return literal(node.args[0], limits, nested_ok=nested_ok)
    if isinstance(node, ast.List | ast.Tuple):
        if len(node.elts) > limits.max_list_items:
            raise Reject("bad_length", f"a list has {len(node.elts)} items, the limit is "
                                       f"{limits.max_list_items}")
        items: list[Any] = []
        for e in node.elts:
            if isinstance(e, ast.List | ast.Tuple) or (isinstance(e, ast.Call)
                                                        and _is_array_call(e)):
                if not nested_ok:
                    raise Reject("bad_value", "nested lists are not allowed here")
                items.append(literal(e, limits, nested_ok=False))
            else:
                items.append(_number(e))
        return tuple(items)
    return _number(node)



def as_float(name: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise Reject("bad_value", f"{name}: expected a number, got {v!r}")
    try:
        x = float(v)
    except OverflowError:  # an integer too large for a float (a 400-digit JSON number)
        raise Reject("out_of_range", f"{name}: an integer with {len(str(abs(v)))} digits is "
                                     "out of range") from None
    if not math.isfinite(x):
        raise Reject("not_finite", f"{name}: {x} is not a finite number")
    return x
