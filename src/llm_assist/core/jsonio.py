"""The one place that turns Python values into JSON text and JSON files.

Rules (each has exactly one function here; nothing else in the package calls ``json.dumps``):

* **Data files** (histories, metric results, logs, summaries): numbers stay numbers, non-finite
  floats become the strings ``"nan"`` / ``"inf"`` / ``"-inf"`` (:func:`json_number`,
  :func:`to_json_data`), so every file is strict JSON and a reader can tell "infinite" from
  "missing". Two older stores keep ``null`` for non-finite numbers and ask for it explicitly
  (``nonfinite="null"``): LLM call records (reasoning logs and the reports embedded in
  histories) — their bytes are part of stored histories.
* **Typed table cells** (Parquet / CSV columns): a non-finite number is a missing value,
  :func:`finite_or_none`; a string would break the column's type.
* **Configs** are inputs: :func:`strict_json_data` rejects anything JSON cannot hold exactly.
* **Canonical bytes** for hashes and fingerprints: :func:`canonical_json` (sorted keys, compact).
* Every text is written with ``allow_nan=False``; files are written atomically
  (:func:`write_json`, :func:`write_jsonl`) or appended a whole line per write
  (:func:`append_jsonl`), and file names derived from tokens go through :func:`safe_file_name`.
"""

from __future__ import annotations

import json
import math
import os
import re
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, Literal

import numpy as np

NonFinite = Literal["string", "null"]

__all__ = [
    "NonFinite",
    "append_jsonl",
    "canonical_json",
    "dumps",
    "finite_or_none",
    "json_number",
    "read_jsonl",
    "safe_file_name",
    "strict_json_data",
    "to_json_data",
    "write_json",
    "write_jsonl",
]


def _nonfinite(value: float, nonfinite: NonFinite) -> str | None:
    if nonfinite == "null":
        return None
    return "nan" if value != value else ("inf" if value > 0 else "-inf")


def json_number(value: Any) -> bool | int | float | str:
    """A number for a data file: bools and ints as they are, floats finite or as a string."""
    if isinstance(value, bool | int):
        return value
    v = float(value)
    return v if math.isfinite(v) else ("nan" if v != v else ("inf" if v > 0 else "-inf"))


def finite_or_none(value: Any) -> float | None:
    """A typed table cell: the float, or None for a missing or non-finite value."""
    if value is None:
        return None
    v = float(value)
    return v if math.isfinite(v) else None


def to_json_data(value: Any, *, nonfinite: NonFinite = "string") -> Any:
    """Plain JSON values for a data file.

    Mappings become dicts with string keys, tuples and arrays lists, numpy scalars Python
    numbers, non-finite floats strings (or None with ``nonfinite="null"``) and anything else
    its ``str``.
    """
    if isinstance(value, float):  # also numpy float64
        v = float(value)
        return v if math.isfinite(v) else _nonfinite(v, nonfinite)
    if isinstance(value, Mapping):
        return {str(k): to_json_data(v, nonfinite=nonfinite) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [to_json_data(v, nonfinite=nonfinite) for v in value]
    if isinstance(value, np.ndarray):
        return to_json_data(value.tolist(), nonfinite=nonfinite)
    if isinstance(value, np.generic):
        return to_json_data(value.item(), nonfinite=nonfinite)
    if value is None or isinstance(value, bool | int | str):
        return value
    return str(value)


def strict_json_data(value: Any, where: str = "value") -> Any:
    """A deep copy of a config value with tuples as lists.

    Raises:
        ValueError: naming the path (``where``) of a non-finite number, a non-string key or a
            value JSON cannot hold.
    """
    if value is None or isinstance(value, bool | str):
        return value
    if isinstance(value, int):
        return int(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"{where}: non-finite number {value!r}")
        return float(value)
    if isinstance(value, Mapping):
        out = {}
        for k, v in value.items():
            if not isinstance(k, str):
                raise ValueError(f"{where}: keys must be strings, got {k!r}")
            out[k] = strict_json_data(v, f"{where}.{k}")
        return out
    if isinstance(value, list | tuple):
        return [strict_json_data(v, f"{where}[{i}]") for i, v in enumerate(value)]
    raise ValueError(f"{where}: {type(value).__name__} is not a JSON value")


def dumps(value: Any, *, indent: int | None = None, sort_keys: bool = False,
          compact: bool = False, ensure_ascii: bool = True) -> str:
    """Strict JSON text of plain JSON values (``NaN`` raises instead of being written)."""
    separators = (",", ":") if compact else None
    return json.dumps(value, indent=indent, sort_keys=sort_keys, separators=separators,
                      ensure_ascii=ensure_ascii, allow_nan=False)


def canonical_json(value: Any, *, ensure_ascii: bool = True) -> str:
    """Sorted-key compact JSON: the basis of fingerprints, task ids and cache keys.

    ``ensure_ascii`` is part of the bytes: the experiment fingerprints and task ids use the
    default (``\\uXXXX`` escapes), the LLM cache keys ``False`` (UTF-8); stored results and
    caches are keyed by these hashes, so each caller keeps its choice.
    """
    return dumps(value, sort_keys=True, compact=True, ensure_ascii=ensure_ascii)


def _write_atomic_text(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def write_json(path: str | Path, value: Any, *, indent: int | None = 1,
               sort_keys: bool = False) -> Path:
    """Write one JSON document atomically (parent folders created, trailing newline)."""
    return _write_atomic_text(Path(path), dumps(value, indent=indent, sort_keys=sort_keys) + "\n")


def write_jsonl(path: str | Path, records: Iterable[Any]) -> Path:
    """Write JSON lines atomically (parent folders created): readers see all lines or none."""
    text = "".join(dumps(r) + "\n" for r in records)
    return _write_atomic_text(Path(path), text)


def append_jsonl(path: str | Path, record: Any) -> None:
    """Append one JSON line with a single ``O_APPEND`` write, so concurrent lines never mix."""
    line = (dumps(record) + "\n").encode("utf-8")
    fd = os.open(Path(path), os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    try:
        os.write(fd, line)
    finally:
        os.close(fd)


def read_jsonl(path: str | Path, *, strict: bool = False) -> list[Any]:
    """The records of a JSON-lines file (empty if it does not exist).

    A torn last line (a writer killed mid-line) is always skipped; other undecodable lines
    are skipped too, or with ``strict`` raise ``ValueError`` naming the line.
    """
    path = Path(path)
    if not path.exists():
        return []
    text = path.read_text(encoding="utf-8")
    lines = text.split("\n")
    out = []
    for n, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            out.append(json.loads(line))
        except ValueError as exc:
            torn = n == len(lines)  # no newline after it
            if strict and not torn:
                raise ValueError(f"{path}: line {n} is not JSON: {exc}") from None
    return out


_UNSAFE = re.compile(r"[^A-Za-z0-9._-]+")


def safe_file_name(token: str, default: str = "scenario") -> str:
    """A file-name-safe stem for a token: runs of other characters become ``_``."""
    return _UNSAFE.sub("_", token).strip("._") or default
