"""Cost bounds of the reply parsers on hostile input: linear, at most 50 ms per reply.

Replies are built from fragments that used to make the parsers backtrack or rescan (a fence
followed by spaces, thousands of ``Trajectory: [`` labels, deep brackets, huge integers), repeated
or mixed up to the 20k-character cap. The bound is on CPU time (``time.process_time``), so a
loaded machine does not make it flaky; the whole file runs in seconds.
"""

from __future__ import annotations

import gc
import random
import time

import pytest

from llm_assist.planners.assist.reply_par import parse_par_reply
from llm_assist.planners.assist.reply_types import ParseError, ParseLimits
from llm_assist.planners.assist.reply_unc import parse_unc_reply

BOUND_S = 0.050
REPLIES_PER_PARSER = 10_000
MAX_CHARS = ParseLimits().max_reply_chars

FRAGMENTS = [
    "```", "```python\n", "```py", "``` ", "`", " ", "\t", "\n", "\n\n", "Trajectory: [",
    "Trajectory (MOST IMPORTANT): [", "trajectory:", "[", "]", "(", ")", "{", "}", "[(", ")]",
    '{"waypoints": [', '"waypoints"', "Reasoning:", "**Reasoning**: ", "reasoning", "*", "#",
    "new_args[", "new_args['accel_max'] = ", "accel_max = ", "emergency_brake = 0.5\n",
    "lateral_offsets = [", "np.array([", "9" * 50, "-", "1e999", "0.5, ", "1,", ",", ":", "=",
    "'", '"', "\\", "\x00", "\u202e", "é", "(1.0, 2.0), ", "Trajectory: [(2, 0), (4, 0), (6, 0), (8, 0)]",
    "```python\naccel_max = 1.0\n```\n",
]


def _hostile(rng: random.Random) -> str:
    """One reply: a pattern of a few fragments, repeated up to a length (often the cap)."""
    length = rng.choice([rng.randint(0, 400), rng.randint(400, 5000), MAX_CHARS])
    picks = rng.sample(FRAGMENTS, rng.randint(1, 3))
    unit = "".join(rng.choice(picks) for _ in range(rng.choice([1, 2, 5, 40])))
    return (unit * (length // len(unit) + 1))[:length]


KNOWN_WORST = [
    "```" + " " * (MAX_CHARS - 3),
    ("Trajectory: [" * 1600)[:MAX_CHARS],
    ("```\n" * 5000)[:MAX_CHARS],
    "`" * MAX_CHARS,
    ("Trajectory: [" * 700 + "]" * 700)[:MAX_CHARS],
    ("``` " * 5000)[:MAX_CHARS],
    "```python" + "\t" * (MAX_CHARS - 10) + "\n",
    ("Reasoning" + " " * 30) * (MAX_CHARS // 39),
]


def _timed(parse: object, text: str) -> tuple[float, object]:
    """CPU seconds of one call (the least of three when over the bound) and its result.

    The garbage collector is paused while timing: a full collection of the test process's heap
    is not the parser's cost, and re-timing removes one-off page faults.
    """
    assert callable(parse)
    best = float("inf")
    for _ in range(3):
        gc.disable()
        try:
            t0 = time.process_time()
            result = parse(text)
            best = min(best, time.process_time() - t0)
        finally:
            gc.enable()
        if best <= BOUND_S:
            break
    return best, result


@pytest.mark.parametrize("parse", [parse_par_reply, parse_unc_reply],
                         ids=["par", "unc"])
def test_known_worst_cases_are_fast(parse: object) -> None:
    for text in KNOWN_WORST:
        elapsed, result = _timed(parse, text)
        assert elapsed <= BOUND_S, (text[:40], elapsed)
        assert not (isinstance(result, ParseError) and result.code == "internal")


@pytest.mark.parametrize("parse", [parse_par_reply, parse_unc_reply],
                         ids=["par", "unc"])
def test_ten_thousand_hostile_replies_each_within_bound(parse: object) -> None:
    rng = random.Random(18)
    worst = (0.0, "")
    for _ in range(REPLIES_PER_PARSER):
        text = _hostile(rng)
        elapsed, result = _timed(parse, text)
        if elapsed > worst[0]:
            worst = (elapsed, text)
        assert not (isinstance(result, ParseError) and result.code == "internal"), text[:80]
    assert worst[0] <= BOUND_S, (worst[0], worst[1][:80], len(worst[1]))


def test_over_long_reply_is_rejected_before_parsing() -> None:
    text = "```python\naccel_max = 1.0\n```" + " " * MAX_CHARS
    for parse in (parse_par_reply, parse_unc_reply):
        elapsed, result = _timed(parse, text)
        assert isinstance(result, ParseError) and result.code == "too_long"
        assert elapsed <= BOUND_S


def test_huge_integers_are_out_of_range() -> None:
    big = "9" * 400
    json_reply = '{"waypoints": [[' + big + ", 1], [4, 0], [6, 0], [8, 0]]}"
    line_reply = f"Trajectory: [({big}, 1), (4, 0), (6, 0), (8, 0)]"
    par_reply = f"```python\naccel_max = {big}\n```"
    for result in (parse_unc_reply(json_reply), parse_unc_reply(line_reply),
                   parse_par_reply(par_reply)):
        assert isinstance(result, ParseError) and result.code == "out_of_range", result


@pytest.mark.parametrize("value", ["0.5", "0.999", "2", "-1", "1e-9"])
def test_emergency_brake_takes_only_bool_or_zero_one(value: str) -> None:
    result = parse_par_reply(f"```python\nemergency_brake = {value}\n```")
    assert isinstance(result, ParseError) and result.code == "out_of_range", result


@pytest.mark.parametrize(("value", "expected"),
                         [("True", True), ("False", False), ("1", True), ("0.0", False),
                          ("1.0", True), ("[1.0]", True)])
def test_emergency_brake_accepted_forms(value: str, expected: bool) -> None:
    result = parse_par_reply(f"```python\nemergency_brake = {value}\n```")
    assert not isinstance(result, ParseError), result
    assert result.values["emergency_brake"] is expected
