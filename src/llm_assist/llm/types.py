"""Frozen records exchanged with LLM backends.

Everything here is immutable and JSON-serialisable through ``to_dict`` so that requests can be
content-addressed by the record/replay cache and logged without custom encoders.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal, TypeAlias

from llm_assist.core.jsonio import canonical_json as _canonical_json
from llm_assist.llm.errors import LLMConfigError

__all__ = [
    "ChatMessage",
    "Completion",
    "ConstraintKind",
    "FinishReason",
    "LLMRequest",
    "LLMResponse",
    "OutputConstraint",
    "Role",
    "SamplingParams",
    "canonical_json",
]

Role: TypeAlias = Literal["system", "user", "assistant"]
#: ``"stop"``: natural end or stop sequence; ``"length"``: hit ``max_tokens``.
FinishReason: TypeAlias = Literal["stop", "length", "content_filter", "other"]
ConstraintKind: TypeAlias = Literal["json_schema", "gbnf"]

_ROLES: frozenset[str] = frozenset({"system", "user", "assistant"})


def canonical_json(value: Any) -> str:
    """Serialise ``value`` deterministically (sorted keys, no whitespace, UTF-8 kept)."""
    return _canonical_json(value, ensure_ascii=False)


@dataclass(frozen=True, slots=True)
class ChatMessage:
    """One chat turn.

    Attributes:
        role: ``"system"``, ``"user"`` or ``"assistant"``.
        content: The message text.
    """

    role: Role
    content: str

    def __post_init__(self) -> None:
        if self.role not in _ROLES:
            raise LLMConfigError(f"unknown chat role {self.role!r}")
        if not isinstance(self.content, str):
            raise LLMConfigError("chat message content must be a str")

    @classmethod
    def system(cls, content: str) -> ChatMessage:
        """A system message."""
        return cls("system", content)

    @classmethod
    def user(cls, content: str) -> ChatMessage:
        """A user message."""
        return cls("user", content)

    @classmethod
    def assistant(cls, content: str) -> ChatMessage:
        """An assistant message."""
        return cls("assistant", content)

    def to_dict(self) -> dict[str, str]:
        """The OpenAI wire form ``{"role": ..., "content": ...}``."""
        return {"role": self.role, "content": self.content}


@dataclass(frozen=True, slots=True)
class SamplingParams:
    """Decoding parameters of one request.

    Attributes:
        temperature: Softmax temperature; 0 means greedy.
        top_p: Nucleus-sampling mass in (0, 1].
        seed: Sampling seed, or ``None`` for backend-chosen randomness. Completion ``i`` of a
            request that a backend serves sequentially uses ``seed + i``.
        max_tokens: Upper bound on generated tokens per completion.
        stop: Stop sequences (not included in the reply).
        timeout_s: Wall-clock limit per HTTP attempt / in-process generation [s]. Not part of
            the cache key.
    """

    temperature: float = 0.0
    top_p: float = 1.0
    seed: int | None = 0
    max_tokens: int = 256
    stop: tuple[str, ...] = ()
    timeout_s: float = 60.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.temperature) and 0.0 <= self.temperature <= 5.0):
            raise LLMConfigError(f"temperature must be in [0, 5], got {self.temperature}")
        if not (math.isfinite(self.top_p) and 0.0 < self.top_p <= 1.0):
            raise LLMConfigError(f"top_p must be in (0, 1], got {self.top_p}")
        if self.max_tokens < 1:
            raise LLMConfigError(f"max_tokens must be >= 1, got {self.max_tokens}")
        if not (math.isfinite(self.timeout_s) and self.timeout_s > 0.0):
            raise LLMConfigError(f"timeout_s must be > 0, got {self.timeout_s}")
        if isinstance(self.stop, str) or not all(isinstance(s, str) and s for s in self.stop):
            raise LLMConfigError("stop must be a tuple of non-empty strings")

    def to_key_dict(self) -> dict[str, Any]:
        """The fields that change the reply (everything but the timeout)."""
        return {
            "temperature": self.temperature,
            "top_p": self.top_p,
            "seed": self.seed,
            "max_tokens": self.max_tokens,
            "stop": list(self.stop),
        }


@dataclass(frozen=True, slots=True)
class OutputConstraint:
    """A constraint on the reply: a JSON schema or a GBNF grammar.

    Build with :meth:`json_schema` or :meth:`gbnf` rather than directly.

    Attributes:
        kind: ``"json_schema"`` or ``"gbnf"``.
        spec: The grammar text, or the schema as canonical JSON (kept as text so the record is
            hashable and immutable).
        name: A short identifier (OpenAI requires a schema name).
        max_output_bytes: An upper bound on the UTF-8 length of any string the constraint
            accepts, when the builder knows one. Setting ``max_tokens`` to at least this value
            rules out truncation, because every token emits at least one byte.
    """

    kind: ConstraintKind
    spec: str
    name: str = "output"
    max_output_bytes: int | None = None

    def __post_init__(self) -> None:
        if self.kind not in ("json_schema", "gbnf"):
            raise LLMConfigError(f"unknown constraint kind {self.kind!r}")
        if not self.spec.strip():
            raise LLMConfigError("empty constraint spec")
        if not self.name.replace("_", "").replace("-", "").isalnum():
            raise LLMConfigError(f"constraint name must be [A-Za-z0-9_-]+, got {self.name!r}")

    @classmethod
    def json_schema(cls, schema: Mapping[str, Any], name: str = "output",
                    max_output_bytes: int | None = None) -> OutputConstraint:
        """A JSON-schema constraint."""
        return cls("json_schema", canonical_json(dict(schema)), name, max_output_bytes)

    @classmethod
    def gbnf(cls, grammar: str, name: str = "output",
             max_output_bytes: int | None = None) -> OutputConstraint:
        """A GBNF (llama.cpp grammar) constraint whose start rule is ``root``."""
        return cls("gbnf", grammar, name, max_output_bytes)

    @property
    def schema(self) -> dict[str, Any]:
        """The JSON schema as a dict (only for ``kind == "json_schema"``)."""
        if self.kind != "json_schema":
            raise LLMConfigError("not a JSON-schema constraint")
        parsed: dict[str, Any] = json.loads(self.spec)
        return parsed

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready form (used in cache keys)."""
        return {"kind": self.kind, "spec": self.spec, "name": self.name}


@dataclass(frozen=True, slots=True)
class Completion:
    """One sampled reply.

    Attributes:
        text: The reply text.
        finish_reason: Why decoding stopped (``"length"`` means truncated at ``max_tokens``).
        latency_s: Wall time of the ``complete()`` call that produced it [s]; all completions
            of one call share it. For a cache hit, the latency originally recorded.
        prompt_tokens: Tokens in the prompt, as the backend counted them (0 if unknown).
        completion_tokens: Tokens generated for this completion (0 if unknown).
        model_id: The model that produced it, as the backend names it.
        cached: Whether it was served from the record/replay cache.
    """

    text: str
    finish_reason: FinishReason
    latency_s: float
    prompt_tokens: int
    completion_tokens: int
    model_id: str
    cached: bool = False

    @property
    def truncated(self) -> bool:
        """Whether decoding hit ``max_tokens``."""
        return self.finish_reason == "length"

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready form."""
        return {
            "text": self.text,
            "finish_reason": self.finish_reason,
            "latency_s": self.latency_s,
            "prompt_tokens": self.prompt_tokens,
            "completion_tokens": self.completion_tokens,
            "model_id": self.model_id,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], cached: bool = False) -> Completion:
        """Inverse of :meth:`to_dict`."""
        return cls(
            text=str(data["text"]),
            finish_reason=data["finish_reason"],
            latency_s=float(data["latency_s"]),
            prompt_tokens=int(data["prompt_tokens"]),
            completion_tokens=int(data["completion_tokens"]),
            model_id=str(data["model_id"]),
            cached=cached,
        )


@dataclass(frozen=True, slots=True)
class LLMRequest:
    """Everything that determines a reply, as one hashable record.

    Attributes:
        messages: The chat, oldest first.
        params: Sampling parameters.
        constraint: Optional output constraint.
        n: Number of completions wanted.
    """

    messages: tuple[ChatMessage, ...]
    params: SamplingParams = field(default_factory=SamplingParams)
    constraint: OutputConstraint | None = None
    n: int = 1

    def __post_init__(self) -> None:
        if not self.messages:
            raise LLMConfigError("a request needs at least one message")
        if self.n < 1:
            raise LLMConfigError(f"n must be >= 1, got {self.n}")

    @classmethod
    def build(cls, messages: Sequence[ChatMessage], params: SamplingParams | None = None,
              constraint: OutputConstraint | None = None, n: int = 1) -> LLMRequest:
        """Build from any message sequence, defaulting the parameters."""
        return cls(tuple(messages), params or SamplingParams(), constraint, n)

    @property
    def last_user_message(self) -> str:
        """Content of the latest user message (``""`` if there is none)."""
        for msg in reversed(self.messages):
            if msg.role == "user":
                return msg.content
        return ""

    def to_key_dict(self, model_id: str) -> dict[str, Any]:
        """The canonical content that the cache hashes."""
        return {
            "model_id": model_id,
            "messages": [m.to_dict() for m in self.messages],
            "params": self.params.to_key_dict(),
            "constraint": None if self.constraint is None else self.constraint.to_dict(),
            "n": self.n,
        }


@dataclass(frozen=True, slots=True)
class LLMResponse:
    """The completions of one request, with where they came from.

    Attributes:
        request: The request that was answered.
        completions: Exactly ``request.n`` completions.
        from_cache: Whether the cache served them.
        cache_key: The request's content address, when a cache was involved.
    """

    request: LLMRequest
    completions: tuple[Completion, ...]
    from_cache: bool = False
    cache_key: str | None = None

    @property
    def texts(self) -> list[str]:
        """The reply texts, in order."""
        return [c.text for c in self.completions]
