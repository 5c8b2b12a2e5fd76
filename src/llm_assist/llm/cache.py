"""Record/replay cache of LLM responses in SQLite, content-addressed by the request.

The key is the sha256 of the canonical JSON of (model id, messages, sampling parameters including
the seed, constraint, n); the timeout is excluded because it does not change the reply. Modes:

* ``"record"``: serve hits from the cache, call the backend on a miss and store the reply.
* ``"replay"``: serve hits; a miss raises :class:`CacheMissError` (no backend is needed at all,
  so published runs reproduce without a key or a model).
* ``"off"``: always call the backend; the cache is neither read nor written.

Many worker processes may share one file: the database runs in WAL mode with a busy timeout,
rows are written with ``INSERT OR IGNORE`` (the first writer of a key wins, and identical keys
hold interchangeable replies), and each process (and thread) opens its own connection, so a
connection is never shared across ``fork``.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import sqlite3
import threading
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any, Literal, TypeAlias

from llm_assist.llm.client import LLMClient
from llm_assist.llm.errors import CacheMissError, LLMConfigError
from llm_assist.llm.types import (
    ChatMessage,
    Completion,
    LLMRequest,
    LLMResponse,
    OutputConstraint,
    SamplingParams,
    canonical_json,
)

__all__ = ["CACHE_MODES", "CacheMode", "CachingClient", "ResponseCache", "request_key"]

_log = logging.getLogger(__name__)

CacheMode: TypeAlias = Literal["record", "replay", "off"]
CACHE_MODES: tuple[CacheMode, ...] = ("record", "replay", "off")
# Bumped whenever the key layout changes, so old files miss instead of answering wrongly.
_KEY_VERSION = 1

_SCHEMA = """
CREATE TABLE IF NOT EXISTS responses (
    key TEXT PRIMARY KEY,
    model_id TEXT NOT NULL,
    request TEXT NOT NULL,
    completions TEXT NOT NULL,
    created_unix REAL NOT NULL
)
"""


def request_key(request: LLMRequest, model_id: str) -> str:
    """The content address (sha256 hex) of ``request`` sent to ``model_id``."""
    payload = {"v": _KEY_VERSION, **request.to_key_dict(model_id)}
    return hashlib.sha256(canonical_json(payload).encode("utf-8")).hexdigest()


class ResponseCache:
    """A SQLite table ``key -> completions`` that is safe for concurrent writer processes.

    Args:
        path: Database file (created with its parent directories).
        busy_timeout_s: How long a writer waits for a lock before failing [s].
    """

    def __init__(self, path: str | os.PathLike[str], busy_timeout_s: float = 30.0) -> None:
        self.path = Path(path)
        self.busy_timeout_s = busy_timeout_s
        self._local = threading.local()
        self._all: list[tuple[int, sqlite3.Connection]] = []
        self._lock = threading.Lock()
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._conn()  # fail early on an unusable path

    def _conn(self) -> sqlite3.Connection:
        pid = os.getpid()
        cached: tuple[int, sqlite3.Connection] | None = getattr(self._local, "conn", None)
        if cached is not None and cached[0] == pid:
            return cached[1]
        # A new process (fork) or thread: never reuse a connection opened elsewhere.
        conn = sqlite3.connect(self.path, timeout=self.busy_timeout_s, isolation_level=None,
                               check_same_thread=False)
        conn.execute(f"PRAGMA busy_timeout={int(self.busy_timeout_s * 1000)}")
        self._set_wal(conn)
        conn.execute("PRAGMA synchronous=NORMAL")
        conn.execute(_SCHEMA)
        self._local.conn = (pid, conn)
        with self._lock:
            self._all.append((pid, conn))
        return conn

    def _set_wal(self, conn: sqlite3.Connection) -> None:
        # Switching the journal mode needs a brief exclusive lock, which the busy handler does
        # not always cover when several processes open a fresh file at once: retry, bounded.
        deadline = time.monotonic() + self.busy_timeout_s
        while True:
            try:
                conn.execute("PRAGMA journal_mode=WAL")
                return
            except sqlite3.OperationalError as exc:
                if "locked" not in str(exc) or time.monotonic() > deadline:
                    raise
                time.sleep(0.01)

    def get(self, key: str) -> list[Completion] | None:
        """The recorded completions for ``key`` (marked ``cached``), or ``None``."""
        row = self._conn().execute(
            "SELECT completions FROM responses WHERE key = ?", (key,)
        ).fetchone()
        if row is None:
            return None
        return [Completion.from_dict(d, cached=True) for d in json.loads(row[0])]

    def put(self, key: str, model_id: str, request: dict[str, Any],
            completions: Sequence[Completion]) -> bool:
        """Store ``completions`` under ``key`` unless present. Returns whether it inserted."""
        cur = self._conn().execute(
            "INSERT OR IGNORE INTO responses (key, model_id, request, completions, created_unix)"
            " VALUES (?, ?, ?, ?, ?)",
            (key, model_id, canonical_json(request),
             canonical_json([c.to_dict() for c in completions]), time.time()),
        )
        return cur.rowcount == 1

    def __contains__(self, key: object) -> bool:
        if not isinstance(key, str):
            return False
        return self._conn().execute(
            "SELECT 1 FROM responses WHERE key = ?", (key,)
        ).fetchone() is not None

    def __len__(self) -> int:
        return int(self._conn().execute("SELECT COUNT(*) FROM responses").fetchone()[0])

    def keys(self) -> Iterator[str]:
        """All stored keys, in key order."""
        for (key,) in self._conn().execute("SELECT key FROM responses ORDER BY key"):
            yield str(key)

    def close(self) -> None:
        """Close this process's connections (the object stays usable; it reconnects)."""
        pid = os.getpid()
        with self._lock:
            mine = [c for p, c in self._all if p == pid]
            self._all = [(p, c) for p, c in self._all if p != pid]
        for conn in mine:
            conn.close()
        self._local = threading.local()

    def __getstate__(self) -> dict[str, Any]:
        # Connections never travel to another process.
        return {"path": self.path, "busy_timeout_s": self.busy_timeout_s}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(state["path"], state["busy_timeout_s"])  # type: ignore[misc]

    def __repr__(self) -> str:
        return f"ResponseCache({str(self.path)!r})"


class CachingClient:
    """Wraps an :class:`LLMClient` with a :class:`ResponseCache` in one of :data:`CACHE_MODES`.

    Args:
        inner: The real backend; may be ``None`` in replay mode.
        cache: The cache, or a path to one.
        mode: ``"record"``, ``"replay"`` or ``"off"``.
        model_id: Model id for keys; defaults to ``inner.model_id`` (required without inner).
    """

    def __init__(self, inner: LLMClient | None, cache: ResponseCache | str | os.PathLike[str],
                 mode: CacheMode = "record", model_id: str | None = None) -> None:
        if mode not in CACHE_MODES:
            raise LLMConfigError(f"cache mode must be one of {CACHE_MODES}, got {mode!r}")
        if inner is None and mode != "replay":
            raise LLMConfigError(f"cache mode {mode!r} needs a backend client")
        resolved = model_id if model_id is not None else (inner.model_id if inner else None)
        if resolved is None:
            raise LLMConfigError("replay without a backend needs an explicit model_id")
        self.inner = inner
        self.cache = cache if isinstance(cache, ResponseCache) else ResponseCache(cache)
        self.mode: CacheMode = mode
        self._model_id = resolved

    @property
    def model_id(self) -> str:
        """The model id used in cache keys."""
        return self._model_id

    def key_for(self, request: LLMRequest) -> str:
        """The cache key of ``request``."""
        return request_key(request, self._model_id)

    def complete(self, messages: Sequence[ChatMessage], params: SamplingParams | None = None,
                 constraint: OutputConstraint | None = None, n: int = 1) -> list[Completion]:
        """See :meth:`LLMClient.complete`; additionally raises :class:`CacheMissError`."""
        return list(self.respond(LLMRequest.build(messages, params, constraint, n)).completions)

    def respond(self, request: LLMRequest) -> LLMResponse:
        """Answer ``request`` according to the mode."""
        if self.mode == "off":
            return LLMResponse(request, tuple(self._call_inner(request)))
        key = self.key_for(request)
        hit = self.cache.get(key)
        if hit is not None:
            _log.debug("llm cache hit %s", key)
            return LLMResponse(request, tuple(hit), from_cache=True, cache_key=key)
        if self.mode == "replay":
            raise CacheMissError(key, f"model {self._model_id}, cache {self.cache.path}")
        completions = self._call_inner(request)
        self.cache.put(key, self._model_id, request.to_key_dict(self._model_id), completions)
        _log.debug("llm cache stored %s", key)
        return LLMResponse(request, tuple(completions), from_cache=False, cache_key=key)

    def _call_inner(self, request: LLMRequest) -> list[Completion]:
        assert self.inner is not None  # guaranteed by __init__ for modes other than replay
        return self.inner.complete(request.messages, request.params, request.constraint,
                                   request.n)

    def close(self) -> None:
        """Close the cache and the inner client."""
        self.cache.close()
        close = getattr(self.inner, "close", None)
        if callable(close):
            close()

    def __repr__(self) -> str:
        return f"CachingClient({self.inner!r}, {self.cache!r}, mode={self.mode!r})"
