"""The restricted unpickler admits plain data and numpy arrays, and refuses everything else."""

from __future__ import annotations

import collections
import gzip
import os
import pickle
import pickletools
import struct
import tracemalloc

import numpy as np
import pytest

from llm_assist.scenarios.importers.pickle_safe import (
    PickleLimits,
    PickleSizeError,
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


# ------------------------------------------------------------------------ defaultdict factories
@pytest.mark.parametrize("factory", [list, dict, int, float, str, set, tuple, None])
def test_defaultdict_with_plain_factories(factory) -> None:
    data = {"features": collections.defaultdict(factory, {"a": [1, 2]})}
    for protocol in (2, 4, 5):
        out = safe_loads(pickle.dumps(data, protocol=protocol))["features"]
        assert isinstance(out, collections.defaultdict) and out == {"a": [1, 2]}
        assert out.default_factory is factory  # the builtin itself, not a wrapper


@pytest.mark.parametrize("factory", [
    b"cbuiltins\nbytearray\n",  # allowed as data, not as a factory
    b"cnumpy\ndtype\n",
    b"cbuiltins\nrange\n",
])
def test_defaultdict_with_other_factories_is_refused(factory: bytes) -> None:
    payload = b"ccollections\ndefaultdict\n" + factory + b"\x85R."
    with pytest.raises(UnsafePickleError) as err:
        safe_loads(payload, source="dd.pkl")
    assert "defaultdict" in str(err.value) and "dd.pkl" in str(err.value)


# --------------------------------------------------------------------------------- size caps
def _i4(n: int) -> bytes:
    return b"J" + struct.pack("<i", n)


def _call(name: bytes, *args: bytes) -> bytes:
    """``name(*args)`` as protocol-2 opcodes (``args`` are already opcodes)."""
    tup = {0: b")", 1: b"\x85", 2: b"\x86", 3: b"\x87"}[len(args)]
    return b"cbuiltins\n" + name + b"\n" + b"".join(args) + tup + b"R"


_BOMBS = {
    # 36 bytes, 1.5 GB under plain pickle.loads.
    "bytearray(1.5e9)": _call(b"bytearray", _i4(1_500_000_000)) + b".",
    "bytes(1.5e9)": _call(b"bytes", _i4(1_500_000_000)) + b".",
    "list(range(1e9))": _call(b"list", _call(b"range", _i4(1_000_000_000))) + b".",
    "set(range(1e9))": _call(b"set", _call(b"range", _i4(1_000_000_000))) + b".",
    "tuple(range(2**30 ...))": _call(b"tuple", _call(b"range", _i4(-2**31), _i4(2**31 - 1)))
    + b".",
    # Each call under the per-call cap, together far over the per-load budget (memoised global).
    "100 x bytearray(30 MB)": b"cbuiltins\nbytearray\nq\x00(" + (b"h\x00" + _i4(30_000_000)
                                                                  + b"\x85R") * 100 + b"l.",
    # A declared length the C unpickler would allocate before finding the data missing.
    "BINBYTES8 1.5e9 (truncated)": b"\x80\x04\x8e" + struct.pack("<Q", 1_500_000_000) + b"abc.",
    "BYTEARRAY8 1.5e9 (truncated)": b"\x80\x05\x96" + struct.pack("<Q", 1_500_000_000) + b"a.",
    # numpy allocates by shape.
    "ndarray((1e10,))": b"cnumpy\nndarray\n" + b"\x8a\x05\x00\xe4\x0bT\x02\x85\x85R.",
    "_reconstruct((1e10,))": b"cnumpy.core.multiarray\n_reconstruct\ncnumpy\nndarray\n"
    + b"\x8a\x05\x00\xe4\x0bT\x02\x85Cb\x87R.",
    "str(list)": _call(b"str", b"]") + b".",
}


def _peak_mb(fn) -> tuple[float, Exception | None]:
    """Peak traced allocation [MB] while ``fn`` runs (numpy's allocations are traced too)."""
    tracemalloc.start()
    err: Exception | None = None
    try:
        fn()
    except Exception as exc:
        err = exc
    peak = tracemalloc.get_traced_memory()[1] / 1e6
    tracemalloc.stop()
    return peak, err


@pytest.mark.parametrize("name", list(_BOMBS))
def test_pickle_bombs_are_refused_within_bounded_memory(name: str) -> None:
    payload = _BOMBS[name]
    assert len(payload) < 1100
    peak, err = _peak_mb(lambda: safe_loads(payload, source="bomb.pkl"))
    assert isinstance(err, PickleSizeError | pickle.UnpicklingError | TypeError), repr(err)
    assert "bomb.pkl" in str(err) or isinstance(err, TypeError)
    assert peak <= 100, f"{name}: {peak:.0f} MB"


def test_named_limits_in_the_error() -> None:
    with pytest.raises(PickleSizeError) as err:
        safe_loads(_BOMBS["bytearray(1.5e9)"])
    assert err.value.limit == "max_call_bytes" and err.value.requested == 1_500_000_000
    with pytest.raises(PickleSizeError) as err:
        safe_loads(_BOMBS["100 x bytearray(30 MB)"])
    assert err.value.limit == "max_total_call_bytes"
    with pytest.raises(PickleSizeError) as err:
        safe_loads(b"(" + b"N" * 2000 + b"l.", limits=PickleLimits(max_opcodes=1000))
    assert err.value.limit == "max_opcodes"


def test_gzip_bomb_is_refused_while_decompressing(tmp_path) -> None:
    """200 MB of pickled zeros in a 200 kB file: refused at the stream cap, not after."""
    path = tmp_path / "bomb.pkl.gz"
    with gzip.open(path, "wb", compresslevel=1) as fh:
        fh.write(b"\x80\x04\x8e" + struct.pack("<Q", 200_000_000))
        for _ in range(200):
            fh.write(bytes(1_000_000))
        fh.write(b".")
    assert path.stat().st_size < 2_000_000
    peak, err = _peak_mb(lambda: safe_load_file(path))
    assert isinstance(err, PickleSizeError) and err.limit == "max_stream_bytes", repr(err)
    assert peak <= 100, f"{peak:.0f} MB"


def test_limits_leave_real_sized_data_alone() -> None:
    data = {"a": np.zeros((1000, 1000)), "b": list(range(100_000)), "c": bytearray(10)}
    out = safe_loads(pickle.dumps(data, protocol=4))
    assert out["a"].shape == (1000, 1000) and out["b"][-1] == 99_999 and out["c"] == bytearray(10)
