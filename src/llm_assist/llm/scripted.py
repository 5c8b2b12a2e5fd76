"""A deterministic client for tests and CI: replies chosen by rules, no model involved."""

from __future__ import annotations

import re
import threading
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import cast

from llm_assist.llm.client import BaseLLMClient, RawCompletion, TruncationPolicy
from llm_assist.llm.errors import LLMConfigError
from llm_assist.llm.types import FinishReason, LLMRequest

__all__ = ["Reply", "ReplySource", "Rule", "ScriptedClient", "ScriptedReply"]


@dataclass(frozen=True, slots=True)
class ScriptedReply:
    """A scripted reply with an explicit finish reason (to exercise truncation paths).

    Attributes:
        text: Reply text.
        finish_reason: Finish reason to report.
    """

    text: str
    finish_reason: FinishReason = "stop"


Reply = str | ScriptedReply
#: A fixed reply, or a function of the request (called once per completion).
ReplySource = Reply | Callable[[LLMRequest], Reply]


@dataclass(frozen=True, slots=True)
class Rule:
    """``pattern`` (``re.search`` on the last user message) selects ``reply``.

    Attributes:
        pattern: Regular expression.
        reply: What to answer when it matches.
    """

    pattern: str
    reply: ReplySource


class ScriptedClient(BaseLLMClient):
    """Answers by the first matching rule, else from the ``default`` source.

    ``default`` may be a reply, a callable, or a non-empty list that is cycled through (one item
    per completion, shared across calls). Every request is appended to :attr:`requests`.

    Args:
        rules: Rules, tried in order.
        default: Fallback reply source; ``None`` makes an unmatched request an error.
        model_id: Model id to report.
        on_truncated: Truncation policy (see :class:`BaseLLMClient`).

    Example:
        >>> c = ScriptedClient([Rule(r"brake", "emergency_brake = True")], default="ok")
        >>> c.complete([ChatMessage.user("should I brake?")])[0].text
        'emergency_brake = True'
    """

    def __init__(self, rules: Iterable[Rule] = (),
                 default: ReplySource | Sequence[Reply] | None = None,
                 model_id: str = "scripted", on_truncated: TruncationPolicy = "raise") -> None:
        super().__init__(model_id, on_truncated)
        self._rules = [(re.compile(r.pattern), r.reply) for r in rules]
        self._cycle: list[Reply] | None = None
        self._default: ReplySource | None = None
        if isinstance(default, list | tuple):
            if not default:
                raise LLMConfigError("a cycling default needs at least one reply")
            self._cycle = list(default)
        else:
            # A str is a Sequence too, so the type checker cannot narrow this branch itself.
            self._default = cast(ReplySource | None, default)
        self._next = 0
        self._lock = threading.Lock()
        self.requests: list[LLMRequest] = []

    @classmethod
    def from_mapping(cls, rules: Mapping[str, ReplySource], default: ReplySource | None = None,
                     model_id: str = "scripted") -> ScriptedClient:
        """Build from ``{regex: reply}`` (insertion order is rule order)."""
        return cls([Rule(p, r) for p, r in rules.items()], default, model_id)

    @classmethod
    def cycling(cls, replies: Sequence[Reply], model_id: str = "scripted") -> ScriptedClient:
        """A client that answers ``replies[0], replies[1], ...`` and wraps around."""
        return cls((), list(replies), model_id)

    def _source_for(self, request: LLMRequest) -> ReplySource:
        text = request.last_user_message
        for pattern, reply in self._rules:
            if pattern.search(text):
                return reply
        if self._cycle is not None:
            reply = self._cycle[self._next % len(self._cycle)]
            self._next += 1
            return reply
        if self._default is None:
            raise LLMConfigError(f"no scripted rule matches {text[:80]!r} and no default is set")
        return self._default

    def _complete(self, request: LLMRequest) -> list[RawCompletion]:
        prompt_tokens = sum(len(m.content.split()) for m in request.messages)
        out: list[RawCompletion] = []
        with self._lock:
            self.requests.append(request)
            for _ in range(request.n):
                source = self._source_for(request)
                reply = source(request) if callable(source) else source
                if isinstance(reply, str):
                    reply = ScriptedReply(reply)
                out.append(RawCompletion(reply.text, reply.finish_reason, prompt_tokens,
                                         len(reply.text.split())))
        return out
