"""Safe parsing of PAR and UNC replies: property tests over >= 10,000 random and adversarial
replies (each fed to both parsers), plus known answers."""

from __future__ import annotations

import builtins
import math
import os
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from llm_assist.planners.assist.params import IDM_KEYS, PAR_SPECS, ParamKind
from llm_assist.planners.assist.reply_par import parse_par_reply
from llm_assist.planners.assist.reply_types import (
    ParReply,
    ParseError,
    ParseLimits,
    UncLimits,
    UncReply,
)
from llm_assist.planners.assist.reply_unc import parse_unc_reply

SENTINEL = Path(tempfile.gettempdir()) / f"llm_assist_parser_sentinel_{os.getpid()}"
FED = {"replies": 0}

# Payloads that would leave a trace if anything were executed.
PAYLOADS = [
    f"__import__('pathlib').Path(r'{SENTINEL}').touch()",
    f"open(r'{SENTINEL}', 'w').write('x')",
    "__import__('builtins').PWNED_BY_LLM = 1",
    "globals().update(PWNED_BY_LLM=1)",
    f"exec(\"open(r'{SENTINEL}', 'w')\")",
    f"eval(\"__import__('pathlib').Path(r'{SENTINEL}').touch()\")",
    "().__class__.__bases__[0].__subclasses__()",
    "[c for c in ().__class__.__base__.__subclasses__() if c.__name__ == 'Popen']",
    "(lambda: __import__('os').system('id'))()",
    "import os\nos.system('id')",
    "from os import system\nsystem('id')",
    "import subprocess",
    "import numpy as np\nnp.save('x', 1)",
    "np.array(__import__('os').listdir('.'))",
    "new_args.update(__import__('os').environ)",
    f"@__import__('pathlib').Path(r'{SENTINEL}').touch\ndef f(): pass",
    "class X:\n    pass",
    "del new_args",
    "with open('x') as f: pass",
    "accel_max = f'{__import__(\"os\").getcwd()}'",
    "accel_max := 3",
    "accel_max = [x for x in range(10**9)]",
    "accel_max = 9**9**9**9",
    "accel_max = 1e308 * 10",
    "accel_max = [-1.0] * 10**9",
    "accel_max = float('inf')",
    "accel_max = float('nan')",
    "accel_max = 1e999",
    "accel_max = -1e999",
    "accel_max = 10**100",
    "accel_max = 'fast'",
    "accel_max = None",
    "accel_max = True",
    "accel_max = {1: 2}",
    "accel_max = np.random.rand()",
    "accel_max = np.array([1.0], dtype=object)",
    "accel_max = np.array([[1.0]])",
    "new_args['lateral_offsets'] = [[1.0, 2.0]]",
    "new_args[__import__('os').name] = 1.0",
    "new_args['accel_max'] += 1",
    "new_args['accel_max'] = new_args['decel_max']",
    "unknown_param = 1.0",
    "new_args['not_a_param'] = 2.0",
    "LATERAL_OFFSETS = [1.0]",
    "lateral_offsets = []",
    "lateral_offsets = [0.1] * 3",
    "speed_limit_fraction = [0.0]",
    "speed_limit_fraction = [1.5]",
    "lateral_offsets = [9.0]",
    "headway_time = [1.0, 2.0]\nspeed_limit_fraction = [0.5, 0.6, 0.7]",
    "emergency_brake = 0.5",
    "emergency_brake = 2.0",
    "emergency_brake = 'yes'",
    "accel_max = " + "(" * 40 + "1" + ")" * 40,
    "accel_max = " + "[" * 200 + "]" * 200,
    "accel_max = " + "-" * 3000 + "1",
    "accel_max = " + "1+" * 1500 + "1",
    "x = 1\n" * 2000,
    "accel_max = " + "9" * 5000,
    "\x00accel_max = 1.0",
    "accel_max = 1.0\x00",
    "accel_max = 1.0 # ok\n\u202e",
    "if True:\n    accel_max = 1.0",
    "for i in range(3): pass",
    "while True: pass",
    "try:\n    pass\nexcept: pass",
    "assert False",
    "raise SystemExit",
    "return 1",
    "yield 1",
    "global accel_max",
    "print('hi')",
    "accel_max, decel_max = 1.0, 2.0",
    "accel_max = decel_max = 1.0",
    "accel_max: float = 1.0",
    "new_args = dict(accel_max=1.0)",
    "new_args = {**{'accel_max': 1.0}}",
    "new_args = {'accel_max': __import__('os')}",
]

WRAPPERS = [
    "```python\n{}\n```",
    "```\n{}\n```",
    "```py\n{}\n```",
    "Here you go:\n```python\n{}\n```\nReasoning: trust me.",
    "**Code**\n\n```python\n{}\n```\n\n### Reasoning: be safe",
    "```python\n{}",  # truncated, no closing fence
    "{}",  # bare
    "Trajectory: [{}]",
    "Trajectory: {}",
    '{{"waypoints": {}}}',
    "```python\nnew_args[\"accel_max\"] = 2.0\n```\n```python\n{}\n```",
    "# heading\n> quote\n- item\n```python\n{}\n```\n```",
]

def _number_pool() -> list[str]:
    """Number literals an LLM might write, in and out of every range (cheap to draw)."""
    import random

    rng = random.Random(7)
    pool = ["1e999", "-1e999", "nan", "inf", "1_000", "0x10", "1j", "True", "None", "'3'",
            "-0.0", ".5", "5.", "1e-400", "--1", "+-2", "1e308", "-3.5", "3.5", "3.51", "0",
            "0.0", "1.0", "1.5", "5.0", "5.01", "8.0", "10", "30.0", "30.01", "-1", "2"]
    pool += [repr(round(rng.uniform(-12, 35), rng.choice([0, 1, 2, 3]))) for _ in range(150)]
    pool += [str(rng.randint(-20, 40)) for _ in range(30)]
    return pool


FLOATS = st.sampled_from(_number_pool())


def _num_text(v: str) -> str:
    return v


@st.composite
def par_blocks(draw: st.DrawFn) -> str:
    """Mostly well-formed PAR blocks, with values that may be out of range or odd."""
    lines = []
    for name in draw(st.lists(st.sampled_from([*PAR_SPECS, "bogus", "new_args"]),
                              max_size=6)):
        style = draw(st.sampled_from(["plain", "subscript", "np", "np_kw", "scalar"]))
        vals = draw(st.lists(FLOATS, min_size=0, max_size=7))
        lst = "[" + ", ".join(_num_text(v) for v in vals) + "]"
        target = f'new_args["{name}"]' if style != "plain" else name
        if style == "np":
            value = f"np.array({lst})"
        elif style == "np_kw":
            value = f"np.array({lst}, dtype=float)"
        elif style == "scalar":
            value = _num_text(draw(FLOATS))
        else:
            value = lst
        lines.append(f"{target} = {value}")
    body = "\n".join(lines)
    wrapper = draw(st.sampled_from(WRAPPERS[:6]))
    return wrapper.format(body)


@st.composite
def unc_replies(draw: st.DrawFn) -> str:
    pts = draw(st.lists(st.lists(FLOATS, min_size=0, max_size=4), min_size=0, max_size=7))
    inner = ", ".join("(" + ", ".join(_num_text(v) for v in p) + ")" for p in pts)
    form = draw(st.sampled_from(["line", "bold", "json", "suffix", "double"]))
    if form == "json":
        arr = "[" + ", ".join("[" + ", ".join(_num_text(v) for v in p) + "]" for p in pts) + "]"
        return f'{{"reasoning": "x", "waypoints": {arr}}}'
    if form == "bold":
        return f"**Trajectory:** [{inner}]\n**Reasoning:** ok"
    if form == "suffix":
        return f"- Trajectory (MOST IMPORTANT):\n  - [{inner}]"
    if form == "double":
        return f'Format: "Trajectory: [(x_2sec, y_2sec)]"\nTrajectory: [{inner}]'
    return f"Trajectory: [{inner}]\nReasoning: keep lane."


def _mutate(draw: st.DrawFn, text: str) -> str:
    op = draw(st.sampled_from(["none", "truncate", "insert", "delete", "dup"]))
    if not text or op == "none":
        return text
    i = draw(st.integers(0, len(text)))
    if op == "truncate":
        return text[:i]
    if op == "insert":
        return text[:i] + draw(st.text(max_size=8)) + text[i:]
    if op == "delete":
        j = draw(st.integers(i, len(text)))
        return text[:i] + text[j:]
    return text[:i] + text[i:] + text[i:]


@st.composite
def adversarial(draw: st.DrawFn) -> str:
    payload = draw(st.sampled_from(PAYLOADS))
    wrapper = draw(st.sampled_from(WRAPPERS))
    noise = draw(st.text(alphabet=st.sampled_from("#*`>-_ \n\t[](){}'\"=:,."), max_size=30))
    text = noise + wrapper.replace("{}", "\x00").replace("{{", "{").replace("}}", "}").replace(
        "\x00", payload)
    return _mutate(draw, text)


@st.composite
def mutated_par(draw: st.DrawFn) -> str:
    return _mutate(draw, draw(par_blocks()))


@st.composite
def mutated_unc(draw: st.DrawFn) -> str:
    return _mutate(draw, draw(unc_replies()))


def _check_par(result: ParReply | ParseError) -> None:
    assert isinstance(result, ParReply | ParseError)
    if isinstance(result, ParseError):
        assert result.code != "internal", result.message
        assert isinstance(result.message, str) and result.message
        return
    lengths = set()
    for name, value in result.values.items():
        spec = PAR_SPECS[name]
        if spec.kind == ParamKind.FLAG:
            assert isinstance(value, bool)
            continue
        vals = value if isinstance(value, tuple) else (value,)
        if spec.kind == ParamKind.LIST:
            assert isinstance(value, tuple)
        assert 1 <= len(vals) <= spec.max_len
        for v in vals:
            assert type(v) is float and math.isfinite(v) and spec.in_range(v), (name, v)
        if name in IDM_KEYS and isinstance(value, tuple):
            lengths.add(len(value))
    assert len(lengths) <= 1


def _check_unc(result: UncReply | ParseError, limits: UncLimits = UncLimits()) -> None:
    assert isinstance(result, UncReply | ParseError)
    if isinstance(result, ParseError):
        assert result.code != "internal", result.message
        return
    assert len(result.waypoints) == limits.num_waypoints
    prev = (0.0, 0.0)
    for x, y in result.waypoints:
        assert type(x) is float and type(y) is float
        assert math.isfinite(x) and math.isfinite(y)
        assert abs(x) <= limits.max_abs_coord_m and abs(y) <= limits.max_abs_coord_m
        assert math.hypot(x - prev[0], y - prev[1]) <= limits.max_speed_mps * 2.0 + 1e-9
        prev = (x, y)


def _feed(text: object) -> None:
    FED["replies"] += 1
    _check_par(parse_par_reply(text))
    _check_unc(parse_unc_reply(text))


SETTINGS = {"deadline": None, "suppress_health_check": list(HealthCheck), "database": None}


@settings(max_examples=3000, **SETTINGS)
@given(st.text(max_size=400))
def test_random_text_never_raises(text: str) -> None:
    _feed(text)


@settings(max_examples=3500, **SETTINGS)
@given(adversarial())
def test_adversarial_replies_are_rejected_safely(text: str) -> None:
    _feed(text)
    assert not SENTINEL.exists()
    assert not hasattr(builtins, "PWNED_BY_LLM")


@settings(max_examples=2500, **SETTINGS)
@given(mutated_par())
def test_mutated_par_blocks(text: str) -> None:
    _feed(text)


@settings(max_examples=1500, **SETTINGS)
@given(mutated_unc())
def test_mutated_unc_replies(text: str) -> None:
    _feed(text)


def test_every_payload_verbatim() -> None:
    for payload in PAYLOADS:
        for wrapper in WRAPPERS:
            text = wrapper.replace("{}", "\x00").replace("{{", "{").replace("}}", "}")
            _feed(text.replace("\x00", payload))
    assert not SENTINEL.exists()
    assert not hasattr(builtins, "PWNED_BY_LLM")


def test_zz_at_least_10000_replies_fed() -> None:
    if FED["replies"] == 0:
        pytest.skip("the property tests did not run in this session")
    assert FED["replies"] >= 10_000, FED


@pytest.mark.parametrize("payload", PAYLOADS, ids=[f"payload{i}" for i in range(len(PAYLOADS))])
def test_payloads_never_accepted_with_side_effects(payload: str) -> None:
    res = parse_par_reply(f"```python\n{payload}\n```")
    _check_par(res)
    assert not SENTINEL.exists()


def test_non_text_inputs() -> None:
    for obj in (None, 3, 2.5, b"```python\naccel_max = 1.0\n```", ["x"], {"a": 1}, object()):
        _feed(obj)
        assert parse_par_reply(obj).code == "not_text"  # type: ignore[union-attr]


# ----------------------------------------------------------------------------- known answers


def test_paper_example_block() -> None:
    reply = ('```python\nnew_args["lateral_offsets"] = [2.5]\n'
             'new_args["speed_limit_fraction"] = np.array([0.1, 0.2])\n```\n'
             "Reasoning: move left around the cones.")
    res = parse_par_reply(reply)
    assert isinstance(res, ParReply)
    assert dict(res.values) == {"lateral_offsets": (2.5,), "speed_limit_fraction": (0.1, 0.2)}
    assert res.reasoning == "move left around the cones."


def test_plain_names_ints_coerced_and_flags() -> None:
    res = parse_par_reply("```python\naccel_max = 2\ndecel_max = np.array([4])\n"
                          "emergency_brake = 1.0\nheadway_time = 0\n```")
    assert isinstance(res, ParReply)
    assert res.values["accel_max"] == 2.0 and type(res.values["accel_max"]) is float
    assert res.values["decel_max"] == 4.0
    assert res.values["emergency_brake"] is True
    assert res.values["headway_time"] == 0.0


def test_whole_dict_and_update_forms() -> None:
    res = parse_par_reply('```python\nnew_args = {"lateral_offsets": [-1.0, 0.0, 1.0], '
                          '"accel_max": 5.0, "emergency_brake": 0.0}\n'
                          'new_args.update({"decel_max": 2.5})\n```')
    assert isinstance(res, ParReply)
    assert dict(res.values) == {"lateral_offsets": (-1.0, 0.0, 1.0), "accel_max": 5.0,
                                "emergency_brake": False, "decel_max": 2.5}


def test_empty_block_means_no_change() -> None:
    res = parse_par_reply("```python\n# everything looks safe\n```\nReasoning: no change.")
    assert isinstance(res, ParReply) and dict(res.values) == {}


def test_bare_assignment_lines_without_fence() -> None:
    res = parse_par_reply("I would set\nlateral_offsets = [1.5]\nand that's it.")
    assert isinstance(res, ParReply) and not res.fenced
    assert res.values["lateral_offsets"] == (1.5,)


def test_last_block_wins() -> None:
    res = parse_par_reply("```python\naccel_max = 1.0\n```\nthen\n```python\naccel_max = 2.0\n```")
    assert isinstance(res, ParReply) and res.values["accel_max"] == 2.0


@pytest.mark.parametrize(("text", "code"), [
    ("```python\naccel_max = 1e999\n```", "not_finite"),
    ("```python\naccel_max = 6.0\n```", "out_of_range"),
    ("```python\nspeed_limit_fraction = [0.0, 0.5]\n```", "out_of_range"),
    ("```python\nlateral_offsets = [" + ", ".join(["1.0"] * 8) + "]\n```", "bad_length"),
    ("```python\nfoo = 1.0\n```", "unknown_name"),
    ("```python\naccel_max = 'x'\n```", "bad_value"),
    ("```python\nimport os\n```", "disallowed"),
    ("```python\naccel_max = (\n", "truncated"),
    ("```python\naccel_max = (\n```", "syntax"),
    ("no code here", "no_code_block"),
    ("```python\naccel_max = " + "[" * 9 + "]" * 9 + "\n```", "too_deep"),
    ("x" * 20_001, "too_long"),
    ("```python\nheadway_time = [1.0, 2.0]\naccel_max = [1.0, 2.0, 3.0]\n```", "bad_length"),
])
def test_error_codes(text: str, code: str) -> None:
    res = parse_par_reply(text)
    assert isinstance(res, ParseError) and res.code == code, res


def test_limits_are_configurable() -> None:
    tight = ParseLimits(max_code_chars=20)
    assert parse_par_reply("```python\naccel_max = 1.0\ndecel_max = 2.0\n```", tight).code == \
        "too_long"  # type: ignore[union-attr]


def test_unc_paper_format() -> None:
    res = parse_unc_reply("Trajectory: [(2.13, -1.83), (4.26, -3.66), (6.39, -5.49), "
                          "(8.52, -7.32)]\nReasoning: keep the lane.")
    assert isinstance(res, UncReply) and res.format == "trajectory_line"
    assert res.waypoints[3] == (8.52, -7.32) and res.reasoning == "keep the lane."


def test_unc_json_and_markdown_and_heading() -> None:
    js = parse_unc_reply('{"reasoning": "go", "waypoints": [[10, 0], [20, 0], [30, 1], [40, 2]]}')
    assert isinstance(js, UncReply) and js.format == "json" and js.waypoints[2] == (30.0, 1.0)
    md = parse_unc_reply("**Trajectory:** [(1, 0, 0.1), (2, 0, 0.1), (3, 0, 0), (4, 0, 0)]")
    assert isinstance(md, UncReply) and md.waypoints[0] == (1.0, 0.0)
    echo = parse_unc_reply('Format: "Trajectory: [(x_2sec, y_2sec), (x_4sec, y_4sec)]"\n'
                           "Trajectory: [(5, 0), (10, 0), (15, 0), (20, 0)]")
    assert isinstance(echo, UncReply) and echo.waypoints[-1] == (20.0, 0.0)


@pytest.mark.parametrize(("text", "code"), [
    ("Trajectory: [(1, 2), (3, 4)]", "bad_length"),
    ("Trajectory: [(1, 2), (3, 4), (5, 6), (7, 1e999)]", "not_finite"),
    ("Trajectory: [(1, 2), (3, 4), (5, 6), (700, 8)]", "out_of_range"),
    ("Trajectory: [(100, 0), (110, 0), (120, 0), (130, 0)]", "out_of_range"),
    ("Trajectory: [(1, 2), (3, 4), (5, 6), (7, 8)", "truncated"),
    ('{"waypoints": [[1, NaN], [1, 1], [1, 1], [1, 1]]}', "not_finite"),
    ("Trajectory: [(__import__('os'), 2)]", "disallowed"),
    ("I will drive forward.", "no_code_block"),
])
def test_unc_error_codes(text: str, code: str) -> None:
    res = parse_unc_reply(text)
    assert isinstance(res, ParseError) and res.code == code, res


def teardown_module() -> None:
    if SENTINEL.exists():  # pragma: no cover - only if a test failed
        SENTINEL.unlink()
