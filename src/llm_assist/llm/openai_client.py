"""OpenAI-compatible HTTP backend (OpenAI, vLLM, llama.cpp server, Ollama, LM Studio).

Built on the official ``openai`` SDK, imported lazily so ``import llm_assist.llm`` stays light.
The SDK's own retries are disabled; this module retries 429 / 5xx / timeouts / dropped
connections itself with jittered exponential backoff and maps every failure to a typed
:class:`LLMError`. ``SamplingParams.timeout_s`` bounds the *whole* request, retries and backoff
included: an HTTP read timeout alone restarts with every byte, so a server that drips one byte
at a time would hold a caller indefinitely. Each attempt runs on a helper thread that the caller
waits for until the deadline; a late attempt's connections are closed, which ends it. The API key is read from the environment variable named in the settings and
handed to the SDK; this object never keeps it.
"""

from __future__ import annotations

import json
import logging
import random
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal, TypeAlias

from llm_assist.llm.client import (
    BaseLLMClient,
    RawCompletion,
    TruncationPolicy,
    normalise_finish_reason,
)
from llm_assist.llm.errors import (
    LLMBackendUnavailableError,
    LLMBadRequestError,
    LLMConfigError,
    LLMConnectionError,
    LLMConstraintUnsupportedError,
    LLMError,
    LLMRateLimitError,
    LLMServerError,
    LLMTimeoutError,
)
from llm_assist.llm.redact import install_redacting_filter, read_api_key, redact
from llm_assist.llm.types import LLMRequest, OutputConstraint, SamplingParams

if TYPE_CHECKING:
    import openai

__all__ = ["SERVER_KINDS", "NMode", "OpenAIClient", "RetryPolicy", "ServerKind"]

_log = logging.getLogger(__name__)

#: How structured output is requested:
#: ``openai`` strict ``json_schema`` (no GBNF); ``llamacpp`` ``grammar`` in the body and
#: ``response_format={"type": "json_object", "schema": ...}`` (both llama.cpp's server and
#: llama-cpp-python's accept these); ``vllm`` ``structured_outputs`` (vLLM >= 0.12);
#: ``vllm-legacy`` ``guided_json`` / ``guided_grammar``; ``ollama``, ``lmstudio`` and
#: ``generic`` the OpenAI ``json_schema`` form (no GBNF).
ServerKind: TypeAlias = Literal["openai", "llamacpp", "vllm", "vllm-legacy", "ollama",
                                "lmstudio", "generic"]
SERVER_KINDS: tuple[ServerKind, ...] = ("openai", "llamacpp", "vllm", "vllm-legacy", "ollama",
                                        "lmstudio", "generic")
#: ``auto``: ask for ``n`` in one request and top up sequentially if the server returns fewer
#: choices or rejects ``n > 1`` (then remember that); ``native``: never fall back;
#: ``sequential``: always ``n`` requests of one choice.
NMode: TypeAlias = Literal["auto", "native", "sequential"]
# Servers that accept GBNF.
_GBNF_KINDS = frozenset({"llamacpp", "vllm", "vllm-legacy"})
# Placeholder for local servers that ignore auth; the SDK refuses an empty key.
_NO_KEY = "no-key"


@dataclass(frozen=True, slots=True)
class RetryPolicy:
    """Jittered exponential backoff for retryable faults.

    The wait before retry ``k`` (0-based) is ``min(max_s, base_s * 2**k)`` scaled by a uniform
    factor in ``[0.5, 1]`` ("equal jitter", so concurrent workers spread out), and at least a
    429's ``Retry-After`` (capped at ``max_s``).

    Attributes:
        max_retries: Retries after the first attempt (0 disables retrying).
        base_s: First backoff [s].
        max_s: Backoff cap [s].
    """

    max_retries: int = 3
    base_s: float = 0.5
    max_s: float = 8.0

    def __post_init__(self) -> None:
        if self.max_retries < 0 or self.base_s < 0 or self.max_s < self.base_s:
            raise LLMConfigError(f"invalid retry policy {self}")

    def delay_s(self, attempt: int, rng: random.Random, retry_after_s: float | None = None) -> float:
        """The wait before retry ``attempt`` [s]."""
        delay = min(self.max_s, self.base_s * 2.0**attempt) * rng.uniform(0.5, 1.0)
        if retry_after_s is not None:
            delay = max(delay, min(retry_after_s, self.max_s))
        return delay


def _import_openai() -> Any:
    try:
        import openai
    except ImportError as exc:
        raise LLMBackendUnavailableError(
            "the OpenAI-compatible backend needs the 'openai' package: "
            "pip install 'llm-assist[openai]'"
        ) from exc
    return openai


class OpenAIClient(BaseLLMClient):
    """Chat completions over an OpenAI-compatible HTTP API.

    Args:
        model: Model name sent to the server (also the ``model_id``).
        base_url: API root, e.g. ``http://127.0.0.1:8000/v1``; ``None`` for api.openai.com.
        api_key_env: Name of the environment variable holding the key; ``None`` for none.
        server_kind: Server dialect for structured output, see :data:`ServerKind`.
        require_key: Fail at construction when the variable is unset (True for OpenAI).
        retry: Backoff policy for 429 / 5xx / timeouts / connection faults.
        n_mode: How ``n > 1`` is served, see :data:`NMode`.
        on_truncated: Truncation policy (see :class:`BaseLLMClient`).
        sleep: Injected for tests; called with each backoff delay.
        rng: Jitter source (seeded for reproducible backoff in tests).
    """

    def __init__(self, model: str, base_url: str | None = None,
                 api_key_env: str | None = "OPENAI_API_KEY", server_kind: ServerKind = "openai",
                 require_key: bool | None = None, retry: RetryPolicy | None = None,
                 n_mode: NMode = "auto", on_truncated: TruncationPolicy = "raise",
                 sleep: Callable[[float], None] = time.sleep,
                 rng: random.Random | None = None) -> None:
        super().__init__(model, on_truncated)
        if server_kind not in SERVER_KINDS:
            raise LLMConfigError(f"server_kind must be one of {SERVER_KINDS}, got {server_kind!r}")
        if n_mode not in ("auto", "native", "sequential"):
            raise LLMConfigError(f"n_mode must be auto/native/sequential, got {n_mode!r}")
        openai_mod = _import_openai()
        self.base_url = base_url
        self.api_key_env = api_key_env
        self.server_kind: ServerKind = server_kind
        self.retry = retry or RetryPolicy()
        self.n_mode: NMode = n_mode
        self._sleep = sleep
        self._rng = rng or random.Random()
        self._native_n_ok = n_mode != "sequential"
        need_key = server_kind == "openai" if require_key is None else require_key
        key = read_api_key(api_key_env)
        if key is None and need_key:
            raise LLMConfigError(
                f"no API key: set the environment variable {api_key_env!r} "
                f"(server_kind={server_kind!r})"
            )
        install_redacting_filter()
        # The key lives only inside the SDK client; retries are ours, so the SDK's are off.
        self._sdk: openai.OpenAI = openai_mod.OpenAI(
            api_key=key or _NO_KEY, base_url=base_url, max_retries=0, timeout=60.0
        )
        self._openai = openai_mod
        self._sdk_lock = threading.Lock()

    # -- request building ---------------------------------------------------------------------

    def _constraint_kwargs(self, constraint: OutputConstraint | None) -> dict[str, Any]:
        if constraint is None:
            return {}
        kind = self.server_kind
        if constraint.kind == "gbnf":
            if kind not in _GBNF_KINDS:
                raise LLMConstraintUnsupportedError(
                    f"server_kind {kind!r} cannot enforce a GBNF grammar; use a JSON schema"
                )
            if kind == "llamacpp":
                return {"extra_body": {"grammar": constraint.spec}}
            if kind == "vllm":
                return {"extra_body": {"structured_outputs": {"grammar": constraint.spec}}}
            return {"extra_body": {"guided_grammar": constraint.spec}}
        schema = constraint.schema
        if kind == "llamacpp":
            return {"response_format": {"type": "json_object", "schema": schema}}
        if kind == "vllm":
            return {"extra_body": {"structured_outputs": {"json": schema}}}
        if kind == "vllm-legacy":
            return {"extra_body": {"guided_json": schema}}
        return {"response_format": {
            "type": "json_schema",
            "json_schema": {"name": constraint.name, "schema": schema, "strict": True},
        }}

    def _request_kwargs(self, request: LLMRequest, n: int, seed: int | None) -> dict[str, Any]:
        p: SamplingParams = request.params
        kwargs: dict[str, Any] = {
            "model": self.model_id,
            "messages": [m.to_dict() for m in request.messages],
            "temperature": p.temperature,
            "top_p": p.top_p,
            "timeout": p.timeout_s,
        }
        # OpenAI deprecated max_tokens (reasoning models reject it); other servers may only
        # know the old name.
        kwargs["max_completion_tokens" if self.server_kind == "openai" else "max_tokens"] = (
            p.max_tokens
        )
        if n > 1:
            kwargs["n"] = n
        if seed is not None:
            kwargs["seed"] = seed
        if p.stop:
            kwargs["stop"] = list(p.stop)
        kwargs.update(self._constraint_kwargs(request.constraint))
        return kwargs

    # -- calling ------------------------------------------------------------------------------

    def _complete(self, request: LLMRequest) -> list[RawCompletion]:
        self._constraint_kwargs(request.constraint)  # an unsupported constraint fails before I/O
        n, seed = request.n, request.params.seed
        deadline = time.monotonic() + request.params.timeout_s
        out: list[RawCompletion] = []
        if n > 1 and self._native_n_ok:
            try:
                out = self._call_with_retries(request, n, seed, deadline)
            except LLMBadRequestError:
                if self.n_mode == "native":
                    raise
                # Blame n > 1 only if a single-choice request succeeds; any other cause of the
                # 400 raises again right here.
                out = self._call_with_retries(request, 1, seed, deadline)
                _log.info("server rejected n=%d; falling back to sequential requests", n)
                self._native_n_ok = False
            else:
                if len(out) < n and self.n_mode == "auto":
                    _log.info("server returned %d of %d choices; topping up sequentially",
                              len(out), n)
                    self._native_n_ok = False
        while len(out) < n:
            i = len(out)
            # Distinct seeds, otherwise a seeded server returns n identical samples.
            out.extend(self._call_with_retries(request, 1, None if seed is None else seed + i,
                                               deadline))
        return out[:n]

    def _call_with_retries(self, request: LLMRequest, n: int, seed: int | None,
                           deadline: float) -> list[RawCompletion]:
        kwargs = self._request_kwargs(request, n, seed)
        attempt = 0
        last: LLMError | None = None
        while True:
            try:
                return self._call_once(kwargs, deadline)
            except LLMError as exc:
                if isinstance(exc, LLMTimeoutError) and last is not None \
                        and time.monotonic() >= deadline:
                    # The deadline cut a retry short: the error that made us retry is the news.
                    raise last from exc
                if not exc.retryable or attempt >= self.retry.max_retries:
                    raise
                last = exc
                retry_after = exc.retry_after_s if isinstance(exc, LLMRateLimitError) else None
                delay = self.retry.delay_s(attempt, self._rng, retry_after)
                if time.monotonic() + delay >= deadline:
                    raise  # no time left for another attempt within the request's timeout
                _log.warning("llm %s (attempt %d/%d); retrying in %.2fs", type(exc).__name__,
                             attempt + 1, self.retry.max_retries + 1, delay)
                self._sleep(delay)
                attempt += 1

    def _call_once(self, kwargs: dict[str, Any], deadline: float) -> list[RawCompletion]:
        """One attempt, abandoned (its connections closed) when ``deadline`` passes."""
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            raise LLMTimeoutError(f"request timed out after {kwargs['timeout']}s")
        sdk = self._sdk
        box: dict[str, Any] = {}

        def attempt() -> None:
            try:
                box["out"] = self._attempt(sdk, {**kwargs, "timeout": remaining})
            except BaseException as exc:  # handed to the caller's thread
                box["exc"] = exc

        worker = threading.Thread(target=attempt, name="openai-request", daemon=True)
        worker.start()
        worker.join(remaining)
        if worker.is_alive():
            self._reset_sdk(sdk)
            raise LLMTimeoutError(f"request timed out after {kwargs['timeout']}s "
                                  "(whole-request deadline)")
        if "exc" in box:
            raise box["exc"]
        out: list[RawCompletion] = box["out"]
        return out

    def _reset_sdk(self, stale: openai.OpenAI) -> None:
        """Close a client whose request overran (ending it) and continue on a fresh pool."""
        with self._sdk_lock:
            if self._sdk is stale:
                self._sdk = stale.copy(http_client=self._openai.DefaultHttpxClient())
        try:
            stale.close()
        except Exception:  # closing a pool in use may complain; the attempt ends either way
            _log.debug("closing an overrun HTTP client failed", exc_info=True)

    def _attempt(self, sdk: openai.OpenAI, kwargs: dict[str, Any]) -> list[RawCompletion]:
        oa = self._openai
        try:
            resp = sdk.chat.completions.create(**kwargs)
        except oa.APITimeoutError as exc:  # subclass of APIConnectionError: test it first
            raise LLMTimeoutError(f"request timed out after {kwargs['timeout']}s") from exc
        except oa.APIConnectionError as exc:
            raise LLMConnectionError(redact(f"cannot reach {self.base_url}: {exc}")) from exc
        except oa.RateLimitError as exc:
            raise LLMRateLimitError(redact(f"rate limited: {exc}"),
                                    _retry_after_s(exc.response)) from exc
        except oa.APIStatusError as exc:
            status = int(exc.status_code)
            msg = redact(f"HTTP {status} from {self.base_url}: {exc}")
            if status >= 500:
                raise LLMServerError(msg, status) from exc
            raise LLMBadRequestError(msg, status) from exc
        except oa.OpenAIError as exc:  # e.g. a body the SDK cannot validate
            raise LLMServerError(redact(f"bad response: {exc}")) from exc
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:  # a 200 with a garbage body
            raise LLMServerError(f"response body is not JSON: {exc}") from None
        return _parse_choices(resp)

    def close(self) -> None:
        """Close the HTTP connection pool."""
        self._sdk.close()

    def __repr__(self) -> str:
        return (f"OpenAIClient(model={self.model_id!r}, base_url={self.base_url!r}, "
                f"server_kind={self.server_kind!r}, api_key_env={self.api_key_env!r})")


def _retry_after_s(response: Any) -> float | None:
    try:
        value = response.headers.get("retry-after")
        return None if value is None else max(0.0, float(value))
    except (AttributeError, TypeError, ValueError):
        return None


def _parse_choices(resp: Any) -> list[RawCompletion]:
    """Pull text, finish reason and usage out of a ChatCompletion, or raise LLMServerError."""
    try:
        choices = list(resp.choices)
        usage = resp.usage
        prompt_tokens = int(usage.prompt_tokens) if usage is not None else 0
        total_completion = int(usage.completion_tokens) if usage is not None else 0
        model = str(resp.model) if getattr(resp, "model", None) else None
        out: list[RawCompletion] = []
        for choice in sorted(choices, key=lambda c: int(c.index or 0)):
            text = choice.message.content or ""
            # Usage is per request; split it evenly so per-completion sums stay right.
            out.append(RawCompletion(text, normalise_finish_reason(choice.finish_reason),
                                     prompt_tokens, total_completion // max(1, len(choices)),
                                     model))
    except (AttributeError, TypeError, ValueError) as exc:
        raise LLMServerError(f"malformed chat-completion response: {exc}") from exc
    if not out:
        raise LLMServerError("response has no choices")
    return out
