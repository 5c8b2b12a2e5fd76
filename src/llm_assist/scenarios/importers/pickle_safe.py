"""A restricted unpickler for third-party pickles (ScenarioNet scenario descriptions).

``pickle.load`` on a file one did not create can run arbitrary code: a pickle names callables
(``os.system``, ``builtins.eval``, ...) that the loader imports and calls. This unpickler only
resolves the handful of globals that plain data needs: builtin containers and scalars, and
numpy arrays, dtypes and scalars (under both the numpy 1 ``numpy.core`` and the numpy 2
``numpy._core`` module names). Anything else raises ``UnsafePickleError`` before it is imported.
"""

from __future__ import annotations

import builtins
import codecs
import gzip
import io
import pickle
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

import numpy as np

_BUILTINS = frozenset(
    {"set", "frozenset", "bytearray", "complex", "int", "float", "str", "bytes", "bool", "list",
     "dict", "tuple", "slice", "range"}
)
# Module names under which numpy's pickle helpers are referenced; numpy 2 renamed
# numpy.core to numpy._core (the old name still appears in files written with numpy 1).
_NUMPY_CORE_MODULES = frozenset(
    {"numpy.core.multiarray", "numpy._core.multiarray", "numpy.core.numeric", "numpy._core.numeric"}
)
_NUMPY_CORE_NAMES = frozenset({"_reconstruct", "scalar", "_frombuffer"})
_NUMPY_NAMES = frozenset({"ndarray", "dtype"})
_SAFE_TEXT_CODECS = frozenset({"latin1", "latin-1", "iso-8859-1", "ascii", "utf-8", "utf8"})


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


def _numpy_core_attr(name: str) -> Callable[..., Any]:
    """numpy's own pickle helper ``name`` without importing the deprecated ``numpy.core``."""
    core = getattr(np, "_core", None)
    if core is None:  # numpy 1.x
        core = np.core
    module = core.numeric if name == "_frombuffer" else core.multiarray
    fn: Callable[..., Any] = getattr(module, name)
    return fn


def _text_encode(obj: str, encoding: str = "utf-8", errors: str = "strict") -> bytes:
    """``_codecs.encode`` restricted to text codecs (protocol-2 pickles store bytes this way)."""
    if not isinstance(obj, str) or encoding.lower() not in _SAFE_TEXT_CODECS:
        raise UnsafePickleError("_codecs", f"encode(..., {encoding!r})")
    return codecs.encode(obj, encoding, errors)


class RestrictedUnpickler(pickle.Unpickler):
    """``pickle.Unpickler`` that admits only plain data (builtins and numpy arrays)."""

    def __init__(self, file: IO[bytes], *, source: str = "<pickle>") -> None:
        super().__init__(file)
        self._source = source

    def find_class(self, module: str, name: str) -> Any:
        """Resolve an allow-listed global or raise ``UnsafePickleError``."""
        if module in ("builtins", "__builtin__") and name in _BUILTINS:
            return getattr(builtins, name)
        if module == "numpy" and name in _NUMPY_NAMES:
            return getattr(np, name)
        if module in _NUMPY_CORE_MODULES and name in _NUMPY_CORE_NAMES:
            return _numpy_core_attr(name)
        if module == "_codecs" and name == "encode":
            return _text_encode
        raise UnsafePickleError(module, name, self._source)

    def persistent_load(self, pid: Any) -> Any:
        """Persistent ids reference external objects: never allowed."""
        raise UnsafePickleError("<persistent>", repr(pid)[:40], self._source)


def safe_loads(data: bytes, *, source: str = "<bytes>") -> Any:
    """Unpickle ``data`` with the restricted unpickler."""
    return RestrictedUnpickler(io.BytesIO(data), source=source).load()


def safe_load_file(path: str | Path) -> Any:
    """Unpickle a ``.pkl`` or gzip-compressed ``.pkl.gz`` file with the restricted unpickler.

    Raises:
        UnsafePickleError: the pickle references a global outside the allow-list.
        pickle.UnpicklingError, EOFError, OSError: truncated or corrupt files.
    """
    path = Path(path)
    with path.open("rb") as raw:
        if raw.read(2) == b"\x1f\x8b":
            raw.seek(0)
            with gzip.GzipFile(fileobj=raw, mode="rb") as fh:
                return RestrictedUnpickler(fh, source=str(path)).load()  # type: ignore[arg-type]
        raw.seek(0)
        return RestrictedUnpickler(raw, source=str(path)).load()
