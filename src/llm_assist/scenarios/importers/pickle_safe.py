"""A restricted, size-capped unpickler for third-party pickles (ScenarioNet scenario descriptions).

``pickle.load`` on a file one did not create can run arbitrary code: a pickle names callables
(``os.system``, ``builtins.eval``, ...) that the loader imports and calls. This unpickler only
resolves the handful of globals that plain data needs: builtin containers and scalars,
``collections.defaultdict`` with a plain default factory, and numpy arrays, dtypes and scalars
(under both the numpy 1 ``numpy.core`` and the numpy 2 ``numpy._core`` module names). Anything
else raises ``UnsafePickleError`` before it is imported.

Allowed is not enough: ``bytearray(1500000000)`` is a 36-byte pickle. So every load is bounded
(``PickleLimits``) before anything is allocated:

* the (decompressed) stream is read in chunks and refused beyond ``max_stream_bytes``;
* a pass over the opcodes (``pickletools.genops``, which reads nothing it is not given) refuses
  declared lengths beyond the data that is there (the C unpickler allocates a declared length
  before reading it) and more than ``max_opcodes`` opcodes (containers grow one opcode per item);
* each allowed callable is wrapped: its arguments are scalars or bounded containers, and what it
  would allocate is charged to a per-call (``max_call_bytes``) and a per-load
  (``max_total_call_bytes``) budget, refused with ``PickleSizeError`` before the call.
"""

from __future__ import annotations

import _compat_pickle
import builtins
import codecs
import collections
import gzip
import io
import math
import pickle
import pickletools
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np

# Module names under which numpy's pickle helpers are referenced; numpy 2 renamed
# numpy.core to numpy._core (the old name still appears in files written with numpy 1).
_NUMPY_CORE_MODULES = frozenset(
    {"numpy.core.multiarray", "numpy._core.multiarray", "numpy.core.numeric", "numpy._core.numeric"}
)
_NUMPY_CORE_NAMES = frozenset({"_reconstruct", "scalar", "_frombuffer"})
_SAFE_TEXT_CODECS = frozenset({"latin1", "latin-1", "iso-8859-1", "ascii", "utf-8", "utf8"})
_ITEM_BYTES = 64
"""Bytes charged per element a container constructor creates (pointer, object, hash slot)."""
_CHUNK = 1 << 20


@dataclass(frozen=True, slots=True)
class PickleLimits:
    """What one load may consume; exceeding any raises ``PickleSizeError``.

    Attributes:
        max_stream_bytes: Pickle stream length after decompression (the real ScenarioNet
            samples are 1-4 MB).
        max_opcodes: Opcodes in the stream (the samples: about 150 000).
        max_call_bytes: What one call of an allowed callable may allocate.
        max_total_call_bytes: What all calls of one load may allocate together.
    """

    max_stream_bytes: int = 64 << 20
    max_opcodes: int = 4_000_000
    max_call_bytes: int = 32 << 20
    max_total_call_bytes: int = 64 << 20

    def __post_init__(self) -> None:
        for name in ("max_stream_bytes", "max_opcodes", "max_call_bytes", "max_total_call_bytes"):
            if getattr(self, name) <= 0:
                raise ValueError(f"PickleLimits.{name} must be > 0")


DEFAULT_LIMITS = PickleLimits()


class UnsafePickleError(pickle.UnpicklingError):
    """A pickle referenced a global outside the allow-list (it was not imported)."""

    def __init__(self, module: str, name: str, source: str = "<pickle>") -> None:
        super().__init__(
            f"{source}: refusing to load global {module}.{name}: only builtin containers, "
            "numbers, strings and numpy arrays/dtypes are allowed in data pickles"
        )
        self.module = module
        self.name = name
        self.source = source


class PickleSizeError(pickle.UnpicklingError):
    """A pickle would allocate more than ``PickleLimits`` allows (refused before allocating).

    Attributes:
        limit: The ``PickleLimits`` field that was exceeded.
        requested: What the pickle asked for (bytes, or opcodes for ``max_opcodes``).
        allowed: The limit's value.
        what: What asked for it (a call, the stream).
        source: The file (or ``<bytes>``).
    """

    def __init__(self, limit: str, requested: int, allowed: int, what: str,
                 source: str = "<pickle>") -> None:
        super().__init__(f"{source}: {what} needs {requested}, over PickleLimits.{limit} = "
                         f"{allowed}")
        self.limit = limit
        self.requested = requested
        self.allowed = allowed
        self.what = what
        self.source = source


def _numpy_core_attr(name: str) -> Callable[..., Any]:
    """numpy's own pickle helper ``name`` without importing the deprecated ``numpy.core``."""
    core = getattr(np, "_core", None)
    if core is None:  # numpy 1.x
        core = np.core
    module = core.numeric if name == "_frombuffer" else core.multiarray
    fn: Callable[..., Any] = getattr(module, name)
    return fn


class _Budget:
    """Per-load allocation budget of the allowed callables."""

    def __init__(self, limits: PickleLimits, source: str) -> None:
        self.limits = limits
        self.source = source
        self.spent = 0

    def charge(self, nbytes: int, what: str) -> None:
        lim = self.limits
        if nbytes > lim.max_call_bytes:
            raise PickleSizeError("max_call_bytes", nbytes, lim.max_call_bytes, what, self.source)
        if self.spent + nbytes > lim.max_total_call_bytes:
            raise PickleSizeError("max_total_call_bytes", self.spent + nbytes,
                                  lim.max_total_call_bytes, what, self.source)
        self.spent += nbytes


_SCALARS = (str, bytes, bytearray, int, float, complex, bool, type(None), np.number, np.bool_)


def _elements(arg: Any) -> int:
    """How many elements a constructor would create from ``arg`` (a bounded container)."""
    if isinstance(arg, range):
        return len(arg)  # OverflowError for astronomically long ranges
    if isinstance(arg, str | bytes | bytearray | list | tuple | dict | set | frozenset |
                  np.ndarray):
        return len(arg)
    raise TypeError(f"unsupported argument type {type(arg).__name__}")


class _Checked:
    """An allowed callable whose arguments are checked and allocation charged before the call."""

    def __init__(self, name: str, fn: Callable[..., Any], budget: _Budget) -> None:
        self.name, self.fn, self.budget = name, fn, budget

    def __call__(self, *args: Any) -> Any:
        self._check(args)
        return self.fn(*_plain(args))

    def _check(self, args: tuple[Any, ...]) -> None:
        what = f"{self.name}{_brief(args)}"
        if self.name in ("bytes", "bytearray"):
            if args and isinstance(args[0], int | np.integer) and not isinstance(args[0], bool):
                self.budget.charge(max(0, int(args[0])), what)
            elif args:
                self.budget.charge(_elements(args[0]), what)
        elif self.name in ("list", "tuple", "set", "frozenset", "dict"):
            if args:
                self.budget.charge(_elements(args[0]) * _ITEM_BYTES, what)
        elif self.name in ("str", "int", "float", "complex", "bool"):
            for a in args:
                if not isinstance(a, _SCALARS):
                    raise TypeError(f"{self.name}() of a {type(a).__name__} is not plain data")
                if isinstance(a, str | bytes | bytearray):
                    self.budget.charge(len(a), what)


def _plain(args: tuple[Any, ...]) -> tuple[Any, ...]:
    """Arguments with wrapped callables replaced by what they wrap (numpy needs the class)."""
    return tuple(a.fn if isinstance(a, _Checked) else a for a in args)


def _brief(args: tuple[Any, ...]) -> str:
    text = ", ".join(repr(a) if isinstance(a, int | float | range) else type(a).__name__
                     for a in args)
    return f"({text[:60]})"


def _nbytes(shape: Any, dtype: Any) -> int:
    dims = (shape,) if isinstance(shape, int | np.integer) else tuple(shape)
    count = math.prod(int(d) for d in dims)
    return max(0, count) * np.dtype(dtype).itemsize


_DEFAULT_FACTORIES = {"list": list, "dict": dict, "int": int, "float": float, "str": str,
                      "set": set, "tuple": tuple}


def _text_encode(obj: str, encoding: str = "utf-8", errors: str = "strict") -> bytes:
    """``_codecs.encode`` restricted to text codecs (protocol-2 pickles store bytes this way)."""
    if not isinstance(obj, str) or encoding.lower() not in _SAFE_TEXT_CODECS:
        raise UnsafePickleError("_codecs", f"encode(..., {encoding!r})")
    return codecs.encode(obj, encoding, errors)


class RestrictedUnpickler(pickle.Unpickler):
    """``pickle.Unpickler`` that admits only plain data (builtins and numpy arrays), bounded.

    Use ``safe_loads`` / ``safe_load_file``: they also run the stream and opcode checks that
    must happen before the C unpickler sees the data.
    """

    def __init__(self, file: IO[bytes], *, source: str = "<pickle>",
                 limits: PickleLimits = DEFAULT_LIMITS) -> None:
        super().__init__(file)
        self._source = source
        self._budget = _Budget(limits, source)

    def find_class(self, module: str, name: str) -> Any:
        """Resolve an allow-listed global (wrapped and size-checked) or raise ``UnsafePickleError``."""
        budget = self._budget
        if (module, name) in _compat_pickle.NAME_MAPPING:  # protocol 2: Python 2 names
            module, name = _compat_pickle.NAME_MAPPING[(module, name)]
        if module in ("builtins", "__builtin__") and name in _BUILTIN_NAMES:
            fn = getattr(builtins, name)
            return fn if name in ("slice", "range") else _Checked(name, fn, budget)
        if module == "collections" and name == "defaultdict":
            return self._defaultdict
        if module == "numpy" and name == "dtype":
            return np.dtype
        if module == "numpy" and name == "ndarray":
            return _Checked("ndarray", self._ndarray, budget)
        if module in _NUMPY_CORE_MODULES and name in _NUMPY_CORE_NAMES:
            return getattr(self, f"_np{name}")
        if module == "_codecs" and name == "encode":
            return _text_encode
        raise UnsafePickleError(module, name, self._source)

    def persistent_load(self, pid: Any) -> Any:
        """Persistent ids reference external objects: never allowed."""
        raise UnsafePickleError("<persistent>", repr(pid)[:40], self._source)

    # Checked stand-ins for the allowed callables that allocate by shape or take a callable.
    def _defaultdict(self, factory: Any = None, *rest: Any) -> collections.defaultdict[Any, Any]:
        if rest:
            raise UnsafePickleError("collections", "defaultdict(factory, <more arguments>)",
                                    self._source)
        if factory is None:
            return collections.defaultdict()
        if isinstance(factory, _Checked) and factory.name in _DEFAULT_FACTORIES:
            return collections.defaultdict(_DEFAULT_FACTORIES[factory.name])
        raise UnsafePickleError("collections", f"defaultdict({type(factory).__name__} factory)",
                                self._source)

    def _ndarray(self, shape: Any = (0,), dtype: Any = float, *rest: Any) -> np.ndarray:
        self._budget.charge(_nbytes(shape, dtype), f"numpy.ndarray({shape!r})")
        return np.ndarray(shape, dtype, *rest)

    def _np_reconstruct(self, subtype: Any, shape: Any, dtype: Any) -> np.ndarray:
        if isinstance(subtype, _Checked) and subtype.name == "ndarray":
            subtype = np.ndarray
        if subtype is not np.ndarray:
            raise UnsafePickleError("numpy", f"_reconstruct({type(subtype).__name__})",
                                    self._source)
        self._budget.charge(_nbytes(shape, dtype), f"numpy _reconstruct({shape!r})")
        result: np.ndarray = _numpy_core_attr("_reconstruct")(np.ndarray, shape, dtype)
        return result

    def _npscalar(self, dtype: Any, *args: Any) -> Any:
        self._budget.charge(np.dtype(dtype).itemsize, "numpy scalar")
        return _numpy_core_attr("scalar")(dtype, *args)

    def _np_frombuffer(self, buf: Any, dtype: Any, shape: Any, order: Any) -> np.ndarray:
        # A view of bytes the stream already holds: reshape only, nothing new to charge.
        result: np.ndarray = _numpy_core_attr("_frombuffer")(buf, dtype, shape, order)
        return result


_BUILTIN_NAMES = frozenset(
    {"set", "frozenset", "bytearray", "complex", "int", "float", "str", "bytes", "bool", "list",
     "dict", "tuple", "slice", "range"}
)


def check_stream(data: bytes, *, source: str = "<bytes>",
                 limits: PickleLimits = DEFAULT_LIMITS) -> None:
    """Refuse an oversized stream, too many opcodes, or declared lengths beyond the data.

    Raises:
        PickleSizeError: a limit is exceeded.
        pickle.UnpicklingError: an opcode is unknown or its argument is truncated.
    """
    if len(data) > limits.max_stream_bytes:
        raise PickleSizeError("max_stream_bytes", len(data), limits.max_stream_bytes,
                              "the pickle stream", source)
    count = 0
    try:
        for count, _ in enumerate(pickletools.genops(data), start=1):
            if count > limits.max_opcodes:
                raise PickleSizeError("max_opcodes", count, limits.max_opcodes,
                                      "the pickle stream", source)
    except ValueError as exc:
        if isinstance(exc, PickleSizeError):
            raise
        raise pickle.UnpicklingError(f"{source}: malformed pickle ({exc})") from None


def safe_loads(data: bytes, *, source: str = "<bytes>",
               limits: PickleLimits = DEFAULT_LIMITS) -> Any:
    """Unpickle ``data`` with the restricted, size-capped unpickler.

    Raises:
        UnsafePickleError: a global outside the allow-list.
        PickleSizeError: the pickle would exceed ``limits``.
        pickle.UnpicklingError, EOFError, ValueError, TypeError: malformed pickles.
    """
    check_stream(data, source=source, limits=limits)
    return RestrictedUnpickler(io.BytesIO(data), source=source, limits=limits).load()


def _read_capped(fh: IO[bytes], limits: PickleLimits, source: str) -> bytes:
    chunks: list[bytes] = []
    size = 0
    while chunk := fh.read(_CHUNK):
        chunks.append(chunk)
        size += len(chunk)
        if size > limits.max_stream_bytes:
            raise PickleSizeError("max_stream_bytes", size, limits.max_stream_bytes,
                                  "the (decompressed) pickle stream (at least)", source)
    return b"".join(chunks)


def safe_load_file(path: str | Path, *, limits: PickleLimits = DEFAULT_LIMITS) -> Any:
    """Unpickle a ``.pkl`` or gzip-compressed ``.pkl.gz`` file with the restricted unpickler.

    Raises:
        UnsafePickleError: the pickle references a global outside the allow-list.
        PickleSizeError: the pickle (or its decompressed stream) exceeds ``limits``.
        pickle.UnpicklingError, EOFError, OSError: truncated or corrupt files.
    """
    path = Path(path)
    with path.open("rb") as raw:
        gz = raw.read(2) == b"\x1f\x8b"
        raw.seek(0)
        if gz:
            with gzip.GzipFile(fileobj=raw, mode="rb") as fh:
                data = _read_capped(fh, limits, str(path))  # type: ignore[arg-type]
        else:
            data = _read_capped(raw, limits, str(path))
    return safe_loads(data, source=str(path), limits=limits)
