"""Compiled kernels: numba's decorator with the project's settings, and the numpy-reference flag.

Hot loops (PDM's IDM rollout and tracker, the scorer's checks, the reactive agents) run as numba
kernels; their numpy implementations stay as the reference they are tested against. Set
``LLM_ASSIST_NUMPY_REFERENCE=1`` (or use :func:`numpy_reference`) to run the numpy path.

Kernels are compiled without ``fastmath`` (IEEE semantics, the numpy path's operation order) and
with numpy's error model (division by zero gives inf/nan, as in numpy). Compiled machine code is
cached on disk outside the repository, by default in ``$XDG_CACHE_HOME/llm-assist/numba``
(``~/.cache/llm-assist/numba``) unless ``NUMBA_CACHE_DIR`` is set, so the first-call compile is
paid once per machine: later processes, pool and Ray workers load the cache.

numba checks only the source file of the kernel it loads, not the kernels it calls from other
modules, so a changed helper would be served stale. The cache therefore lives in a subfolder
named after a hash of every kernel source file (modules under a ``kernels`` folder or named
``*_kernel*.py``): changing any of them starts a fresh cache.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, TypeVar

__all__ = [
    "NUMPY_REFERENCE_ENV",
    "cache_dir",
    "compile_misses",
    "compiled_enabled",
    "njit",
    "numpy_reference",
]

NUMPY_REFERENCE_ENV = "LLM_ASSIST_NUMPY_REFERENCE"
"""Environment variable: ``1`` runs the numpy reference instead of the compiled kernels."""


def _kernel_sources_key() -> str:
    """Hash of the package's kernel source files (paths and contents)."""
    root = Path(__file__).resolve().parents[1]
    digest = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        if path.parent.name == "kernels" or "_kernel" in path.stem:
            digest.update(path.relative_to(root).as_posix().encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def cache_dir() -> Path:
    """Where compiled kernels are cached: ``NUMBA_CACHE_DIR`` (else the user cache folder), in a
    subfolder per version of the kernel sources."""
    env = os.environ.get("NUMBA_CACHE_DIR")
    if env:
        base = Path(env)
    else:
        home = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
        base = Path(home) / "llm-assist" / "numba"
    return base / f"src-{_kernel_sources_key()}"


import numba  # noqa: E402

# Read when a cached kernel is declared (not only at numba's import): set before any is.
numba.config.CACHE_DIR = str(cache_dir())  # type: ignore[attr-defined]

F = TypeVar("F", bound=Callable[..., Any])

_state = {"numpy": os.environ.get(NUMPY_REFERENCE_ENV, "").strip().lower() in
          ("1", "true", "yes", "on")}


_KERNELS: list[Any] = []


def njit(func: F) -> F:
    """``numba.njit`` with on-disk caching, IEEE maths (no fastmath) and numpy's error model."""
    out = numba.njit(cache=True, nogil=True, fastmath=False, error_model="numpy")(func)
    _KERNELS.append(out)
    return out  # type: ignore[return-value]


def compile_misses() -> list[str]:
    """Kernels this process compiled instead of loading them from the cache (``module.name``)."""
    return [f"{k.py_func.__module__}.{k.py_func.__name__}" for k in _KERNELS
            if sum(k.stats.cache_misses.values())]


def compiled_enabled() -> bool:
    """True unless the numpy reference was asked for (env var or :func:`numpy_reference`)."""
    return not _state["numpy"]


@contextmanager
def numpy_reference(enabled: bool = True) -> Iterator[None]:
    """Run the numpy reference path inside the block (tests compare both paths with it)."""
    before = _state["numpy"]
    _state["numpy"] = enabled
    try:
        yield
    finally:
        _state["numpy"] = before
