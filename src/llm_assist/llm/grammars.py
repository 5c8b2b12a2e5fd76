"""GBNF grammars (and a matching JSON schema) for the planners' replies.

Small local models ramble: with an unbounded list a 135M model emits dozens of numbers. So every
list here has a maximum length and every number a fixed digit budget, and each builder returns an
:class:`OutputConstraint` that knows the longest string it accepts (``max_output_bytes``). Free
text is printable ASCII, so bytes equal characters and ``max_tokens >= max_output_bytes`` rules
out truncation. Decoded values must still be validated and clamped by the caller; LLM output is
data and is never executed.
"""

from __future__ import annotations

from typing import Any

from llm_assist.llm.errors import LLMConfigError
from llm_assist.llm.types import OutputConstraint

__all__ = [
    "PAR_LIST_KEYS",
    "PAR_SCALAR_KEYS",
    "choice_grammar",
    "gbnf_literal",
    "par_reply_grammar",
    "unc_waypoints_grammar",
    "unc_waypoints_json_schema",
]

#: List-valued PAR parameters, in grammar order.
PAR_LIST_KEYS = ("lateral_offsets", "speed_limit_fraction")
#: Scalar PAR parameters, in grammar order (``emergency_brake`` is a bool and comes last).
PAR_SCALAR_KEYS = ("fallback_target_velocity", "min_gap_to_lead_agent", "headway_time",
                   "accel_max", "decel_max")

# Printable ASCII without the backtick (so free text cannot open or close a code fence).
_FREE_TEXT_CLASS = r"[ -_a-~\n]"
# Printable ASCII without '"' and '\' (so a JSON string needs no escapes).
_JSON_TEXT_CLASS = r"[ !#-\[\]-~]"


def gbnf_literal(text: str) -> str:
    """Quote ``text`` as a GBNF string literal."""
    escaped = (text.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n")
               .replace("\r", "\\r").replace("\t", "\\t"))
    return f'"{escaped}"'


def _check_range(name: str, value: int, lo: int, hi: int) -> None:
    if not lo <= value <= hi:
        raise LLMConfigError(f"{name} must be in [{lo}, {hi}], got {value}")


def _unsigned_rule(int_digits: int, frac_digits: int) -> str:
    # 1..int_digits integer digits, a point, 1..frac_digits decimals: "0.5", "12.25".
    return f'[0-9]{{1,{int_digits}}} "." [0-9]{{1,{frac_digits}}}'


def par_reply_grammar(max_reason_chars: int = 1500, max_list_len: int = 5, int_digits: int = 2,
                      frac_digits: int = 2) -> OutputConstraint:
    """The PAR reply: free reasoning, then a rigid ```` ```python ```` block of assignments.

    The block assigns, in this order, ``lateral_offsets`` (1..``max_list_len`` signed numbers),
    ``speed_limit_fraction`` (1..``max_list_len`` fractions in [0, 1]), the scalars in
    :data:`PAR_SCALAR_KEYS` (unsigned) and ``emergency_brake`` (``True``/``False``). It is valid
    Python, so the same safe AST validator handles constrained and unconstrained replies.

    Args:
        max_reason_chars: Upper bound on the reasoning text before the block (0 disables it).
        max_list_len: Upper bound on each list's length.
        int_digits: Integer digits allowed per number.
        frac_digits: Decimal digits allowed per number.

    Returns:
        A GBNF constraint named ``par_reply``.
    """
    _check_range("max_reason_chars", max_reason_chars, 0, 4000)
    _check_range("max_list_len", max_list_len, 1, 16)
    _check_range("int_digits", int_digits, 1, 4)
    _check_range("frac_digits", frac_digits, 1, 4)
    more = max_list_len - 1
    lat_key, spd_key = PAR_LIST_KEYS
    lines = [
        'root ::= reason "```python\\n" body "```"',
        f"reason ::= {_FREE_TEXT_CLASS}{{0,{max_reason_chars}}}" if max_reason_chars else
        'reason ::= ""',
        "body ::= lst1 lst2 " + " ".join(f"s{i}" for i in range(len(PAR_SCALAR_KEYS))) + " eb",
        f'lst1 ::= {gbnf_literal(lat_key + " = [")} snum ("," " "? snum){{0,{more}}} "]\\n"',
        f'lst2 ::= {gbnf_literal(spd_key + " = [")} frac ("," " "? frac){{0,{more}}} "]\\n"',
        *(f'{"s" + str(i)} ::= {gbnf_literal(key + " = ")} unum "\\n"'
          for i, key in enumerate(PAR_SCALAR_KEYS)),
        'eb ::= "emergency_brake = " ("True" | "False") "\\n"',
        'snum ::= "-"? unum',
        f"unum ::= {_unsigned_rule(int_digits, frac_digits)}",
        f'frac ::= "0." [0-9]{{1,{frac_digits}}} | "1.0"',
    ]
    unum_len = int_digits + 1 + frac_digits
    frac_len = 2 + frac_digits
    max_bytes = (
        max_reason_chars + len("```python\n") + len("```")
        + len(f"{lat_key} = []\n") + max_list_len * (1 + unum_len) + more * 2
        + len(f"{spd_key} = []\n") + max_list_len * frac_len + more * 2
        + sum(len(f"{key} = \n") + unum_len for key in PAR_SCALAR_KEYS)
        + len("emergency_brake = False\n")
    )
    return OutputConstraint.gbnf("\n".join(lines) + "\n", name="par_reply",
                                 max_output_bytes=max_bytes)


def unc_waypoints_grammar(n_waypoints: int = 4, max_reason_chars: int = 200, int_digits: int = 3,
                          frac_digits: int = 2) -> OutputConstraint:
    """The UNC reply as one-line JSON: ``{"reasoning": "...", "waypoints": [[x, y], ...]}``.

    Reasoning comes first so the model explains before it commits to numbers. Exactly
    ``n_waypoints`` ``[x, y]`` pairs (ego frame, metres) follow.

    Args:
        n_waypoints: Number of waypoints (the paper uses 4, at t+2, t+4, t+6, t+8 s).
        max_reason_chars: Upper bound on the reasoning string.
        int_digits: Integer digits allowed per coordinate.
        frac_digits: Decimal digits allowed per coordinate.

    Returns:
        A GBNF constraint named ``unc_waypoints``; the output parses with ``json.loads``.
    """
    _check_range("n_waypoints", n_waypoints, 1, 32)
    _check_range("max_reason_chars", max_reason_chars, 0, 4000)
    _check_range("int_digits", int_digits, 1, 4)
    _check_range("frac_digits", frac_digits, 1, 4)
    pts = " ".join(['wp'] + ['", " wp'] * (n_waypoints - 1))
    lines = [
        'root ::= "{\\"reasoning\\": \\"" text "\\", \\"waypoints\\": [" pts "]}"',
        f"text ::= {_JSON_TEXT_CLASS}{{0,{max_reason_chars}}}" if max_reason_chars else
        'text ::= ""',
        f"pts ::= {pts}",
        'wp ::= "[" num ", " num "]"',
        f'num ::= "-"? {_unsigned_rule(int_digits, frac_digits)}',
    ]
    num_len = 1 + int_digits + 1 + frac_digits
    max_bytes = (len('{"reasoning": "", "waypoints": []}') + max_reason_chars
                 + n_waypoints * (len("[, ]") + 2 * num_len) + (n_waypoints - 1) * 2)
    return OutputConstraint.gbnf("\n".join(lines) + "\n", name="unc_waypoints",
                                 max_output_bytes=max_bytes)


def unc_waypoints_json_schema(n_waypoints: int = 4, max_reason_chars: int = 200) -> OutputConstraint:
    """The UNC reply as a strict JSON schema (for servers without GBNF, e.g. OpenAI).

    Same shape as :func:`unc_waypoints_grammar`, but number formats cannot be bounded by a
    schema, so callers must validate and clamp the coordinates.
    """
    _check_range("n_waypoints", n_waypoints, 1, 32)
    schema: dict[str, Any] = {
        "type": "object",
        "properties": {
            "reasoning": {"type": "string", "maxLength": max_reason_chars},
            "waypoints": {
                "type": "array",
                "minItems": n_waypoints,
                "maxItems": n_waypoints,
                "items": {"type": "array", "minItems": 2, "maxItems": 2,
                          "items": {"type": "number"}},
            },
        },
        "required": ["reasoning", "waypoints"],
        "additionalProperties": False,
    }
    return OutputConstraint.json_schema(schema, name="unc_waypoints")


def choice_grammar(options: tuple[str, ...], name: str = "choice") -> OutputConstraint:
    """A grammar that accepts exactly one of ``options`` (e.g. a behaviour label)."""
    if not options or any(not o for o in options):
        raise LLMConfigError("choice_grammar needs non-empty options")
    body = " | ".join(gbnf_literal(o) for o in options)
    return OutputConstraint.gbnf(f"root ::= {body}\n", name=name,
                                 max_output_bytes=max(len(o.encode()) for o in options))
