"""The one JSON module: its rules, and that nothing else in the package writes JSON itself."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from llm_assist.core import jsonio

SRC = Path(__file__).resolve().parents[2] / "src" / "llm_assist"


def test_data_files_keep_non_finite_numbers_as_strings() -> None:
    value = {"a": math.inf, "b": (1, np.float64(-math.inf)), 3: np.array([math.nan, 2.0]),
             "c": np.int64(4), "d": True, "e": None, "f": Path("x")}
    data = jsonio.to_json_data(value)
    assert data == {"a": "inf", "b": [1, "-inf"], "3": ["nan", 2.0], "c": 4, "d": True,
                    "e": None, "f": "x"}
    assert json.loads(jsonio.dumps(data)) == data
    assert jsonio.to_json_data([math.nan, math.inf], nonfinite="null") == [None, None]
    assert [jsonio.json_number(v) for v in (3, False, 1.5, math.nan)] == [3, False, 1.5, "nan"]


def test_table_cells_and_configs() -> None:
    assert jsonio.finite_or_none(math.inf) is None and jsonio.finite_or_none(None) is None
    assert jsonio.finite_or_none(np.float32(2.0)) == 2.0
    assert jsonio.strict_json_data({"a": (1, 2.0)}) == {"a": [1, 2.0]}
    with pytest.raises(ValueError, match=r"cfg\.a\[1\]: non-finite"):
        jsonio.strict_json_data({"a": [1, math.inf]}, "cfg")
    with pytest.raises(ValueError, match="not a JSON value"):
        jsonio.strict_json_data({"a": {1, 2}})


def test_text_is_strict_and_canonical() -> None:
    with pytest.raises(ValueError):
        jsonio.dumps(math.nan)
    assert jsonio.canonical_json({"b": 1, "a": "é"}) == '{"a":"\\u00e9","b":1}'
    assert jsonio.canonical_json({"b": 1, "a": "é"}, ensure_ascii=False) == '{"a":"é","b":1}'


def test_files(tmp_path: Path) -> None:
    path = jsonio.write_jsonl(tmp_path / "sub" / "a.jsonl", [{"x": 1}, {"y": 2}])
    jsonio.append_jsonl(path, {"z": 3})
    assert [json.loads(line) for line in path.read_text().splitlines()] == [
        {"x": 1}, {"y": 2}, {"z": 3}]
    doc = jsonio.write_json(tmp_path / "b.json", {"k": [1]})
    assert json.loads(doc.read_text()) == {"k": [1]}
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["a.jsonl", "b.json", "sub"]
    assert jsonio.safe_file_name("a b/../c") == "a_b_.._c"
    assert jsonio.safe_file_name("...") == "scenario"


def test_no_json_encoding_outside_the_json_module() -> None:
    pattern = re.compile(r"\bjson\.dumps?\(|\bfrom json import\b[^\n]*\bdumps?\b")
    offenders = [f"{p.relative_to(SRC)}:{n}" for p in sorted(SRC.rglob("*.py"))
                 if p.name != "jsonio.py"
                 for n, line in enumerate(p.read_text().splitlines(), 1) if pattern.search(line)]
    assert not offenders, f"use llm_assist.core.jsonio instead of json.dumps: {offenders}"
