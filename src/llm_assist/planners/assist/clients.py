"""LLM clients shared by the planners of one process: a local model is loaded once, not per
scenario.

A :class:`ClientPool` builds one client per :class:`~llm_assist.llm.config.LLMConfig` on first
use. Planners take a pool explicitly (``clients=``); the default is :data:`SHARED_CLIENTS`, the
process's pool, which worker processes and tests can empty with :func:`clear_client_cache`.
"""

from __future__ import annotations

import threading

from llm_assist.llm.client import LLMClient
from llm_assist.llm.config import LLMConfig, make_client

__all__ = ["SHARED_CLIENTS", "ClientPool", "clear_client_cache"]


class ClientPool:
    """One client per config, built on first request (thread-safe)."""

    def __init__(self) -> None:
        self._clients: dict[LLMConfig, LLMClient] = {}
        self._lock = threading.Lock()

    def get(self, config: LLMConfig) -> LLMClient:
        """The pool's client for ``config`` (built now if it is the first request).

        Raises:
            Exception: Whatever building the client raises (a missing backend, a bad model path).
        """
        with self._lock:
            client = self._clients.get(config)
            if client is None:
                client = make_client(config)
                self._clients[config] = client
            return client

    def clear(self) -> None:
        """Forget every client (closing those that can be closed)."""
        with self._lock:
            for c in self._clients.values():
                close = getattr(c, "close", None)
                if callable(close):
                    close()
            self._clients.clear()

    def __len__(self) -> int:
        return len(self._clients)


SHARED_CLIENTS = ClientPool()
"""The process's pool (the planners' default)."""


def clear_client_cache() -> None:
    """Forget the shared clients built from configs (closing those that can be closed)."""
    SHARED_CLIENTS.clear()
