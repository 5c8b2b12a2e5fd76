"""Record validation and the grammar builders' bounds."""

from __future__ import annotations

import ast
import json
import re

import pytest

from llm_assist.llm import (
    ChatMessage,
    LLMConfigError,
    LLMRequest,
    OutputConstraint,
    SamplingParams,
    choice_grammar,
    par_reply_grammar,
    unc_waypoints_grammar,
    unc_waypoints_json_schema,
)
from llm_assist.llm.grammars import PAR_LIST_KEYS, PAR_SCALAR_KEYS


@pytest.mark.parametrize("kwargs", [
    {"temperature": -0.1}, {"temperature": float("nan")}, {"top_p": 0.0}, {"max_tokens": 0},
    {"timeout_s": 0.0}, {"stop": "x"}, {"stop": ("",)},
])
def test_sampling_params_reject_bad_values(kwargs: dict[str, object]) -> None:
    with pytest.raises(LLMConfigError):
        SamplingParams(**kwargs)  # type: ignore[arg-type]


def test_records_validate() -> None:
    with pytest.raises(LLMConfigError):
        ChatMessage("tool", "x")  # type: ignore[arg-type]
    with pytest.raises(LLMConfigError):
        LLMRequest.build([])
    with pytest.raises(LLMConfigError):
        LLMRequest.build([ChatMessage.user("x")], n=0)
    with pytest.raises(LLMConfigError):
        OutputConstraint.gbnf("  ")
    schema = unc_waypoints_json_schema(3)
    assert schema.schema["properties"]["waypoints"]["maxItems"] == 3
    with pytest.raises(LLMConfigError):
        OutputConstraint.gbnf('root ::= "a"').schema  # noqa: B018


def _longest_par(max_reason: int, max_len: int, int_d: int, frac_d: int) -> str:
    num = "-" + "9" * int_d + "." + "9" * frac_d
    frac = "0." + "9" * frac_d
    lines = [f"{PAR_LIST_KEYS[0]} = [" + ", ".join([num] * max_len) + "]",
             f"{PAR_LIST_KEYS[1]} = [" + ", ".join([frac] * max_len) + "]",
             *(f"{k} = {num[1:]}" for k in PAR_SCALAR_KEYS), "emergency_brake = False"]
    return "r" * max_reason + "```python\n" + "\n".join(lines) + "\n```"


@pytest.mark.parametrize("args", [(1500, 5, 2, 2), (0, 1, 1, 1), (40, 3, 3, 4)])
def test_par_grammar_bound_is_exact(args: tuple[int, int, int, int]) -> None:
    g = par_reply_grammar(*args)
    longest = _longest_par(*args)
    assert g.max_output_bytes == len(longest.encode())
    # The longest reply is valid Python made only of literal assignments.
    block = longest.split("```python\n", 1)[1].removesuffix("```")
    for stmt in ast.parse(block).body:
        assert isinstance(stmt, ast.Assign)
        ast.literal_eval(stmt.value)


def test_unc_grammar_bound_is_exact() -> None:
    g = unc_waypoints_grammar(n_waypoints=4, max_reason_chars=50, int_digits=3, frac_digits=2)
    pts = ", ".join(["[-999.99, -999.99]"] * 4)
    longest = '{"reasoning": "' + "x" * 50 + '", "waypoints": [' + pts + "]}"
    assert g.max_output_bytes == len(longest) and json.loads(longest)
    assert "{4}" not in g.spec and g.spec.count('", " wp') == 3


def test_grammars_bound_every_repetition() -> None:
    for g in (par_reply_grammar(), unc_waypoints_grammar(), choice_grammar(("a", "b"))):
        assert "*" not in g.spec and "+" not in g.spec.replace('"+"', "")
        assert all(int(hi) <= 4000 for hi in re.findall(r"\{\d+,(\d+)\}", g.spec))


def test_builder_argument_checks() -> None:
    with pytest.raises(LLMConfigError):
        par_reply_grammar(max_list_len=0)
    with pytest.raises(LLMConfigError):
        unc_waypoints_grammar(n_waypoints=0)
    with pytest.raises(LLMConfigError):
        choice_grammar(())
