"""The ``LLMClient`` interface and a base class that validates, times and checks every call."""

from __future__ import annotations

import abc
import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal, Protocol, TypeAlias, runtime_checkable

from llm_assist.llm.errors import LLMEmptyReplyError, LLMServerError, LLMTruncatedError
from llm_assist.llm.redact import redact
from llm_assist.llm.types import (
    ChatMessage,
    Completion,
    FinishReason,
    LLMRequest,
    LLMResponse,
    OutputConstraint,
    SamplingParams,
)

__all__ = ["BaseLLMClient", "LLMClient", "RawCompletion", "TruncationPolicy"]

_log = logging.getLogger(__name__)

#: ``"raise"``: a completion with finish reason ``"length"`` raises :class:`LLMTruncatedError`
#: (which carries every completion); ``"flag"``: it is returned, marked ``truncated``.
TruncationPolicy: TypeAlias = Literal["raise", "flag"]


@runtime_checkable
class LLMClient(Protocol):
    """What planners depend on: chat messages in, ``n`` completions out."""

    @property
    def model_id(self) -> str:
        """The model identifier used in cache keys and reports."""
        ...

    def complete(self, messages: Sequence[ChatMessage], params: SamplingParams | None = None,
                 constraint: OutputConstraint | None = None, n: int = 1) -> list[Completion]:
        """Sample ``n`` completions of the chat.

        Args:
            messages: The chat, oldest first.
            params: Sampling parameters (defaults: greedy, seed 0, 256 tokens).
            constraint: Optional JSON schema or GBNF grammar the reply must follow.
            n: Number of completions.

        Returns:
            Exactly ``n`` completions.

        Raises:
            LLMError: A typed subclass for every failure; never hangs past the timeout.
        """
        ...


@dataclass(frozen=True, slots=True)
class RawCompletion:
    """What a backend returns before the base class stamps latency and model id.

    Attributes:
        text: Reply text.
        finish_reason: Normalised finish reason.
        prompt_tokens: Prompt tokens (0 if unknown).
        completion_tokens: Generated tokens (0 if unknown).
        model_id: Model name reported by the backend, or ``None`` to use the client's.
    """

    text: str
    finish_reason: FinishReason
    prompt_tokens: int = 0
    completion_tokens: int = 0
    model_id: str | None = None


def normalise_finish_reason(reason: object) -> FinishReason:
    """Map a backend's finish reason onto :data:`FinishReason`."""
    if reason in ("stop", "eos", "stop_sequence", "end_turn", None):
        # A missing reason with a complete body is how some servers report a natural stop.
        return "stop"
    if reason in ("length", "max_tokens"):
        return "length"
    if reason == "content_filter":
        return "content_filter"
    return "other"


class BaseLLMClient(abc.ABC):
    """Template-method base: :meth:`complete` is final, backends implement :meth:`_complete`.

    The base validates the request, measures the wall time, stamps the model id, enforces the
    truncation policy and rejects empty replies, so every backend fails the same way.

    Args:
        model_id: Identifier used in cache keys and reports.
        on_truncated: :data:`TruncationPolicy`.
    """

    def __init__(self, model_id: str, on_truncated: TruncationPolicy = "raise") -> None:
        if on_truncated not in ("raise", "flag"):
            raise ValueError(f"on_truncated must be 'raise' or 'flag', got {on_truncated!r}")
        self._model_id = model_id
        self._on_truncated: TruncationPolicy = on_truncated

    @property
    def model_id(self) -> str:
        """The model identifier used in cache keys and reports."""
        return self._model_id

    def complete(self, messages: Sequence[ChatMessage], params: SamplingParams | None = None,
                 constraint: OutputConstraint | None = None, n: int = 1) -> list[Completion]:
        """See :meth:`LLMClient.complete`."""
        return list(self.respond(LLMRequest.build(messages, params, constraint, n)).completions)

    def respond(self, request: LLMRequest) -> LLMResponse:
        """Answer a prepared request; like :meth:`complete` but returns an :class:`LLMResponse`."""
        t0 = time.perf_counter()
        raw = self._complete(request)
        latency_s = time.perf_counter() - t0
        if len(raw) != request.n:
            raise LLMServerError(f"backend returned {len(raw)} completions, expected {request.n}")
        completions = tuple(
            Completion(
                text=redact(r.text),  # a server may echo a key: no reply text keeps one
                finish_reason=r.finish_reason,
                latency_s=latency_s,
                prompt_tokens=r.prompt_tokens,
                completion_tokens=r.completion_tokens,
                model_id=r.model_id or self._model_id,
            )
            for r in raw
        )
        _log.debug(
            "llm call model=%s n=%d latency=%.3fs prompt_tokens=%d completion_tokens=%s",
            self._model_id, request.n, latency_s, completions[0].prompt_tokens,
            [c.completion_tokens for c in completions],
        )
        self._check(completions)
        return LLMResponse(request, completions)

    def _check(self, completions: tuple[Completion, ...]) -> None:
        truncated = [i for i, c in enumerate(completions) if c.truncated]
        if truncated and self._on_truncated == "raise":
            raise LLMTruncatedError(
                f"completion(s) {truncated} hit max_tokens (finish_reason='length')", completions
            )
        empty = [i for i, c in enumerate(completions) if not c.truncated and not c.text.strip()]
        if empty:
            raise LLMEmptyReplyError(f"completion(s) {empty} are empty", completions)

    @abc.abstractmethod
    def _complete(self, request: LLMRequest) -> list[RawCompletion]:
        """Produce ``request.n`` raw completions or raise a typed :class:`LLMError`."""

    def close(self) -> None:  # noqa: B027 - optional hook, most backends hold nothing
        """Release resources (connections, model memory). Idempotent."""

    def __enter__(self) -> BaseLLMClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"{type(self).__name__}(model_id={self._model_id!r})"
