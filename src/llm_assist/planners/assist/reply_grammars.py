"""GBNF grammars of replies in the paper's own output formats (for grammar-capable backends).

``llm_assist.llm.grammars`` offers a reasoning-first PAR grammar that always sets every
parameter, and a JSON UNC grammar. These two follow the prompt listings instead, so the prompt
and the constraint never disagree:

* PAR: a python block of 0..8 ``new_args["name"] = value`` lines (only the changed
  parameters, as the prompt asks), then ``Reasoning: ...``;
* UNC: ``Trajectory: [(x, y), (x, y), (x, y), (x, y)]``, then ``Reasoning: ...``.

Numbers have bounded digits and the rationale ends at its first period, so even a 135M model
cannot ramble; values are still validated by
:mod:`~llm_assist.planners.assist.reply_par` / :mod:`~llm_assist.planners.assist.reply_unc`
after decoding.
"""

from __future__ import annotations

import math

from llm_assist.llm.grammars import gbnf_literal
from llm_assist.llm.types import OutputConstraint
from llm_assist.planners.assist.params import PAR_KEYS, PAR_SPECS, ParamKind

__all__ = ["par_paper_grammar", "unc_paper_grammar"]

# Printable ASCII without the backtick, and without the period (which ends the sentence).
# The rationale's leading space is one of these, not part of the forced "Reasoning:": forced
# text is fed as its own tokens, and a lone space token (where the model's own tokens carry the
# space, " The") put the taught model off its reasons ("Reasoning: 9.").
_SENTENCE = r"[ -\-/-_a-~]"


def _bounded_number(hi: float) -> str:
    """GBNF for a decimal with 1-2 decimals whose integer part is below ``floor(hi)``, or
    exactly ``<floor(hi)>.0`` (so at most ``hi``; 0..99).

    The validator still checks the exact range (open lower bounds, e.g. ``accel_max = 0.0``).
    """
    top = math.floor(hi)
    if not 1 <= top <= 99:
        raise ValueError(f"bounded numbers need 1 <= floor(hi) <= 99, got {hi}")
    dec = '"." [0-9] [0-9]?'
    last = top - 1  # the largest integer part before the literal top value
    alts = [f"[0-{min(last, 9)}]"]
    tens, units = divmod(last, 10)
    if tens >= 2:
        alts.append(f"[1-{tens - 1}] [0-9]")
    if tens >= 1:
        alts.append(f'"{tens}" [0-{units}]')
    return f'({" | ".join(alts)}) {dec} | "{top}.0"'


def par_paper_grammar(max_reason_chars: int = 200, max_list_len: int = 5,
                      include_brake: bool = True) -> OutputConstraint:
    """The PAR reply as the paper's prompt shows it: a python block, then the rationale.

    Each parameter's numbers are limited to its range's digits (see :func:`_bounded_number`),
    and the one-sentence rationale ends at its first period.

    Args:
        max_reason_chars: Longest rationale.
        max_list_len: Longest list of offsets or speed fractions.
        include_brake: Whether ``emergency_brake`` may be set.
    """
    if not 1 <= max_list_len <= 10 or not 0 <= max_reason_chars <= 2000:
        raise ValueError("need 1 <= max_list_len <= 10 and 0 <= max_reason_chars <= 2000")
    keys = [k for k in PAR_KEYS if include_brake or k != "emergency_brake"]
    more = max_list_len - 1
    rules: list[str] = []
    longest = 0
    for i, key in enumerate(keys):
        spec = PAR_SPECS[key]
        head = f'new_args["{key}"] = '
        if key == "lateral_offsets":
            body = f'"[" lat (", " lat){{0,{more}}} "]"'
            rules.append(f"lat ::= \"-\"? ({_bounded_number(spec.hi)})")
            longest = max(longest, len(head) + 2 + max_list_len * 7)
        elif key == "speed_limit_fraction":
            body = f'"[" frac (", " frac){{0,{more}}} "]"'
            longest = max(longest, len(head) + 2 + max_list_len * 6)
        elif spec.kind == ParamKind.FLAG:
            body = '("0.0" | "1.0")'
        else:
            body = f"n{i}"
            rules.append(f"n{i} ::= {_bounded_number(spec.hi)}")
        longest = max(longest, len(head) + 6)
        rules.append(f"p{i} ::= {gbnf_literal(head)} {body} \"\\n\"")
    stmt = " | ".join(f"p{i}" for i in range(len(keys)))
    lines = [
        f'root ::= "```python\\n" stmt{{0,{len(keys)}}} "```\\nReasoning:" reason',
        f"stmt ::= {stmt}",
        *rules,
        f'reason ::= {_SENTENCE}{{2,{max(1, max_reason_chars) + 1}}} "."',
        # Fractions in (0, 1]: 0.0 would make IDM's target speed zero.
        'frac ::= "0." ([1-9] [0-9]? | "0" [1-9]) | "1.0"',
    ]
    max_bytes = 10 + len(keys) * (longest + 1) + 16 + max(1, max_reason_chars)
    return OutputConstraint.gbnf("\n".join(lines) + "\n", name="par_paper",
                                 max_output_bytes=max_bytes)


def unc_paper_grammar(num_waypoints: int = 4, max_reason_chars: int = 200) -> OutputConstraint:
    """The UNC reply as the paper's prompt shows it: the trajectory line, then the rationale."""
    if not 1 <= num_waypoints <= 16 or not 0 <= max_reason_chars <= 2000:
        raise ValueError("need 1 <= num_waypoints <= 16 and 0 <= max_reason_chars <= 2000")
    pts = " \", \" ".join(["wp"] * num_waypoints)
    lines = [
        f'root ::= "Trajectory: [" {pts} "]\\nReasoning:" reason',
        'wp ::= "(" num ", " num ")"',
        'num ::= "-"? [0-9] [0-9]? [0-9]? "." [0-9] [0-9]?',
        f'reason ::= {_SENTENCE}{{2,{max(1, max_reason_chars) + 1}}} "."',
    ]
    max_bytes = 14 + num_waypoints * 20 + 14 + max(1, max_reason_chars)
    return OutputConstraint.gbnf("\n".join(lines) + "\n", name="unc_paper",
                                 max_output_bytes=max_bytes)
