"""The restricted unpickler admits plain data and numpy arrays, and refuses everything else."""

from __future__ import annotations

import gzip
import os
import pickle
import pickletools

import numpy as np
import pytest

from llm_assist.scenarios.importers.pickle_safe import (
    UnsafePickleError,
    safe_load_file,
    safe_loads,
)


class _Evil:
    """Unpickling this would run ``os.system("echo pwned")`` under plain ``pickle.loads``."""

    def __reduce__(self) -> tuple[object, tuple[str]]:
        return (os.system, ("echo pwned",))


def test_plain_data_and_numpy_round_trip() -> None:
    data = {"a": [1, 2.5, "x", None, True], "b": (b"raw", {3, 4}, frozenset({5})),
            "arr": np.arange(6, dtype=np.float32).reshape(2, 3), "scalar": np.float64(1.5),
            "obj": np.array(["s", 1], dtype=object), "c": complex(1, 2)}
    for protocol in (2, 4, 5):
        out = safe_loads(pickle.dumps(data, protocol=protocol))
        assert out["a"] == data["a"] and out["b"] == data["b"] and out["c"] == data["c"]
        np.testing.assert_array_equal(out["arr"], data["arr"])
        assert out["arr"].dtype == np.float32
        assert out["scalar"] == 1.5
        assert list(out["obj"]) == ["s", 1]


def test_rejects_os_system_without_running_it(tmp_path) -> None:
    payload = pickle.dumps(_Evil(), protocol=2)
    assert b"system" in payload  # the pickle really names os.system (posix.system)
    ops = {op.name for op, _, _ in pickletools.genops(payload)}
    assert "REDUCE" in ops
    with pytest.raises(UnsafePickleError) as err:
        safe_loads(payload, source="evil.pkl")
    assert "system" in str(err.value) and "evil.pkl" in str(err.value)
    path = tmp_path / "evil.pkl.gz"
    path.write_bytes(gzip.compress(payload))
    with pytest.raises(UnsafePickleError):
        safe_load_file(path)


@pytest.mark.parametrize("module,name", [("builtins", "eval"), ("builtins", "getattr"),
                                         ("subprocess", "Popen"), ("numpy", "load"),
                                         ("numpy.core.multiarray", "frombuffer"),
                                         ("collections", "OrderedDict")])
def test_rejects_other_globals(module: str, name: str) -> None:
    payload = f"c{module}\n{name}\n(tR.".encode()
    with pytest.raises(UnsafePickleError):
        safe_loads(payload)


def test_codecs_encode_only_for_text_codecs() -> None:
    ok = b"\x80\x02c_codecs\nencode\nX\x02\x00\x00\x00abX\x06\x00\x00\x00latin1\x86R."
    assert safe_loads(ok) == b"ab"
    bad = b"\x80\x02c_codecs\nencode\nX\x02\x00\x00\x00abX\x04\x00\x00\x00zlib\x86R."
    with pytest.raises(UnsafePickleError):
        safe_loads(bad)


def test_reads_plain_and_gzipped_files(tmp_path) -> None:
    data = {"x": np.ones(3)}
    (tmp_path / "a.pkl").write_bytes(pickle.dumps(data))
    (tmp_path / "b.pkl.gz").write_bytes(gzip.compress(pickle.dumps(data)))
    for name in ("a.pkl", "b.pkl.gz"):
        np.testing.assert_array_equal(safe_load_file(tmp_path / name)["x"], np.ones(3))
