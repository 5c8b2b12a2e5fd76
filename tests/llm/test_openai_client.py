"""OpenAI-compatible client against a real local HTTP server that misbehaves on command."""

from __future__ import annotations

import json
import random
import time

import pytest

from llm_assist.llm import (
    ChatMessage,
    LLMBadRequestError,
    LLMConfigError,
    LLMConnectionError,
    LLMConstraintUnsupportedError,
    LLMEmptyReplyError,
    LLMRateLimitError,
    LLMServerError,
    LLMTimeoutError,
    LLMTruncatedError,
    OpenAIClient,
    OutputConstraint,
    RetryPolicy,
    SamplingParams,
    par_reply_grammar,
    unc_waypoints_json_schema,
)
from tests.llm.conftest import free_port, needs_openai
from tests.llm.fake_openai import Behaviour, FakeOpenAIServer

pytestmark = needs_openai

MSGS = [ChatMessage.system("You are terse."), ChatMessage.user("Say hello.")]
FAST = RetryPolicy(max_retries=2, base_s=0.01, max_s=0.05)


def make(server: FakeOpenAIServer | None = None, *, url: str | None = None,
         retry: RetryPolicy = FAST, **kw: object) -> OpenAIClient:
    base = url if url is not None else server.url  # type: ignore[union-attr]
    kw.setdefault("server_kind", "generic")
    return OpenAIClient("test-model", base_url=base, api_key_env=None, retry=retry,
                        rng=random.Random(0), **kw)  # type: ignore[arg-type]


def test_plain_request_fields_and_reply(fake_server: FakeOpenAIServer) -> None:
    client = make(fake_server)
    params = SamplingParams(temperature=0.7, top_p=0.9, seed=5, max_tokens=33, stop=("END",))
    (c,) = client.complete(MSGS, params)
    assert (c.text, c.finish_reason, c.prompt_tokens, c.completion_tokens) == ("hello", "stop",
                                                                               12, 3)
    assert c.model_id == "test-model" and c.latency_s > 0 and not c.cached
    body = fake_server.requests[0].body
    assert fake_server.requests[0].path == "/v1/chat/completions"
    assert body["messages"] == [m.to_dict() for m in MSGS]
    assert body["temperature"] == 0.7 and body["top_p"] == 0.9 and body["seed"] == 5
    assert body["max_tokens"] == 33 and body["stop"] == ["END"] and "n" not in body


def test_openai_kind_uses_max_completion_tokens(fake_server: FakeOpenAIServer,
                                                monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("FAKE_OPENAI_KEY", "sk-test-abcdefgh")
    client = OpenAIClient("m", base_url=fake_server.url, api_key_env="FAKE_OPENAI_KEY",
                          server_kind="openai", retry=FAST)
    client.complete(MSGS, SamplingParams(max_tokens=7))
    body = fake_server.requests[0].body
    assert body["max_completion_tokens"] == 7 and "max_tokens" not in body


def test_missing_required_key_is_a_config_error(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("SURELY_UNSET_KEY_VAR", raising=False)
    with pytest.raises(LLMConfigError, match="SURELY_UNSET_KEY_VAR"):
        OpenAIClient("m", api_key_env="SURELY_UNSET_KEY_VAR", server_kind="openai")


def test_timeout_is_typed_and_prompt(fake_server: FakeOpenAIServer) -> None:
    fake_server.default = Behaviour("sleep", delay_s=3.0)
    client = make(fake_server, retry=RetryPolicy(1, 0.01, 0.02))
    t0 = time.monotonic()
    with pytest.raises(LLMTimeoutError):
        client.complete(MSGS, SamplingParams(timeout_s=0.3))
    assert time.monotonic() - t0 < 1.0
    # The timeout bounds the whole request: the first try used it all, so no retry.
    assert len(fake_server.requests) == 1


def test_dripping_server_cannot_outlast_the_timeout(fake_server: FakeOpenAIServer) -> None:
    """A server sending one byte per 0.2 s resets every read timeout; the deadline holds."""
    fake_server.default = Behaviour("drip", delay_s=0.2)
    client = make(fake_server)
    t0 = time.monotonic()
    with pytest.raises(LLMTimeoutError, match="whole-request"):
        client.complete(MSGS, SamplingParams(timeout_s=1.0))
    assert time.monotonic() - t0 < 1.5
    # The client keeps working after abandoning the stalled connection.
    fake_server.default = Behaviour(text="again")
    assert client.complete(MSGS, SamplingParams(timeout_s=2.0))[0].text == "again"


def test_retries_stay_within_the_timeout(fake_server: FakeOpenAIServer) -> None:
    fake_server.default = Behaviour("status", status=503)
    client = make(fake_server, retry=RetryPolicy(max_retries=50, base_s=0.2, max_s=0.2))
    t0 = time.monotonic()
    with pytest.raises(LLMServerError):
        client.complete(MSGS, SamplingParams(timeout_s=0.8))
    assert time.monotonic() - t0 < 1.6  # 0.8 s deadline; 50 retries would take 10 s
    assert 2 <= len(fake_server.requests) < 10


def test_a_retry_cut_by_the_deadline_reports_the_error_that_caused_it(
        fake_server: FakeOpenAIServer) -> None:
    """503, then a stall past the deadline: the caller learns the server failed, not "timeout"."""
    fake_server.push(Behaviour("status", status=503))
    fake_server.default = Behaviour("sleep", delay_s=3.0)
    client = make(fake_server, retry=RetryPolicy(3, 0.01, 0.02))
    with pytest.raises(LLMServerError, match="503") as info:
        client.complete(MSGS, SamplingParams(timeout_s=0.5))
    assert isinstance(info.value.__cause__, LLMTimeoutError)
    assert len(fake_server.requests) == 2


def test_connection_refused_is_typed() -> None:
    client = make(url=f"http://127.0.0.1:{free_port()}/v1")
    t0 = time.monotonic()
    with pytest.raises(LLMConnectionError):
        client.complete(MSGS, SamplingParams(timeout_s=2.0))
    assert time.monotonic() - t0 < 2.0


def test_dropped_connection_is_typed(fake_server: FakeOpenAIServer) -> None:
    fake_server.default = Behaviour("drop")
    with pytest.raises(LLMConnectionError):
        make(fake_server).complete(MSGS, SamplingParams(timeout_s=2.0))


def test_429_then_success_honours_retry_after(fake_server: FakeOpenAIServer) -> None:
    fake_server.push(Behaviour("status", status=429, headers={"Retry-After": "0.04"}),
                     Behaviour("status", status=429))
    delays: list[float] = []
    client = make(fake_server, retry=RetryPolicy(3, 0.01, 0.5),
                  sleep=lambda s: (delays.append(s), time.sleep(s)))
    (c,) = client.complete(MSGS)
    assert c.text == "hello" and len(fake_server.requests) == 3
    assert delays[0] >= 0.04  # Retry-After wins over the shorter backoff
    assert 0.005 <= delays[1] <= 0.02  # base 0.01 * 2**1, jittered into [0.5, 1]x


def test_429_exhausted_is_rate_limit_error(fake_server: FakeOpenAIServer) -> None:
    fake_server.default = Behaviour("status", status=429, headers={"Retry-After": "0"})
    with pytest.raises(LLMRateLimitError) as info:
        make(fake_server).complete(MSGS)
    assert info.value.retry_after_s == 0.0 and len(fake_server.requests) == 3


def test_500_retried_then_success(fake_server: FakeOpenAIServer) -> None:
    fake_server.push(Behaviour("status", status=503))
    (c,) = make(fake_server).complete(MSGS)
    assert c.text == "hello" and len(fake_server.requests) == 2


def test_500_exhausted_is_server_error(fake_server: FakeOpenAIServer) -> None:
    fake_server.default = Behaviour("status", status=500)
    with pytest.raises(LLMServerError) as info:
        make(fake_server).complete(MSGS)
    assert info.value.status_code == 500 and len(fake_server.requests) == 3


def test_4xx_is_not_retried(fake_server: FakeOpenAIServer) -> None:
    fake_server.default = Behaviour("status", status=401)
    with pytest.raises(LLMBadRequestError) as info:
        make(fake_server).complete(MSGS)
    assert info.value.status_code == 401 and len(fake_server.requests) == 1


def test_malformed_body_is_server_error(fake_server: FakeOpenAIServer) -> None:
    fake_server.default = Behaviour("raw", body='{"choices": "nope"}')
    with pytest.raises(LLMServerError):
        make(fake_server).complete(MSGS)
    fake_server.default = Behaviour("raw", body='{"id": "x", "choices": []}')
    with pytest.raises(LLMServerError):
        make(fake_server).complete(MSGS)


@pytest.mark.parametrize("body", ["<html>502 bad gateway</html>", '{"choices": [', "\x00\xff"])
def test_garbage_200_body_is_server_error(fake_server: FakeOpenAIServer, body: str) -> None:
    fake_server.default = Behaviour("raw", body=body)
    with pytest.raises(LLMServerError):
        make(fake_server).complete(MSGS)


def test_truncated_reply_raises_by_default_and_can_be_flagged(
        fake_server: FakeOpenAIServer) -> None:
    fake_server.default = Behaviour(text="lateral_offsets = [1.0", finish_reason="length")
    with pytest.raises(LLMTruncatedError) as info:
        make(fake_server).complete(MSGS)
    assert info.value.completions[0].text == "lateral_offsets = [1.0"  # partial text kept
    (c,) = make(fake_server, on_truncated="flag").complete(MSGS)
    assert c.truncated and c.finish_reason == "length"


def test_empty_reply_is_typed(fake_server: FakeOpenAIServer) -> None:
    fake_server.default = Behaviour(text="  \n")
    with pytest.raises(LLMEmptyReplyError):
        make(fake_server).complete(MSGS)
    fake_server.default = Behaviour("raw", body=json.dumps({
        "id": "x", "object": "chat.completion", "created": 0, "model": "m",
        "choices": [{"index": 0, "message": {"role": "assistant", "content": None},
                     "finish_reason": "stop"}]}))
    with pytest.raises(LLMEmptyReplyError):
        make(fake_server).complete(MSGS)


def test_n_in_one_request(fake_server: FakeOpenAIServer) -> None:
    out = make(fake_server).complete(MSGS, SamplingParams(seed=3), n=3)
    assert [c.text for c in out] == ["hello 0", "hello 1", "hello 2"]
    assert len(fake_server.requests) == 1 and fake_server.requests[0].body["n"] == 3


def test_n_falls_back_when_server_returns_one_choice(fake_server: FakeOpenAIServer) -> None:
    fake_server.default = Behaviour(choices=1)
    client = make(fake_server)
    out = client.complete(MSGS, SamplingParams(seed=10), n=3)
    assert len(out) == 3
    seeds = [r.body.get("seed") for r in fake_server.requests]
    assert seeds == [10, 11, 12]  # native try, then distinct seeds for the top-up
    client.complete(MSGS, SamplingParams(seed=10), n=2)  # remembered: no native try now
    assert all("n" not in r.body for r in fake_server.requests[3:])
    assert len(fake_server.requests) == 5


def test_n_falls_back_when_server_rejects_n(fake_server: FakeOpenAIServer) -> None:
    fake_server.push(Behaviour("status", status=400))
    client = make(fake_server)
    out = client.complete(MSGS, n=2)
    assert len(out) == 2 and len(fake_server.requests) == 3
    assert not client._native_n_ok  # remembered for later calls


def test_unrelated_400_with_n_is_raised(fake_server: FakeOpenAIServer) -> None:
    fake_server.default = Behaviour("status", status=400)
    client = make(fake_server)
    with pytest.raises(LLMBadRequestError):
        client.complete(MSGS, n=2)
    assert len(fake_server.requests) == 2 and client._native_n_ok


@pytest.mark.parametrize(
    ("kind", "expect_key", "expect_value"),
    [
        ("llamacpp", "grammar", "spec"),
        ("vllm", "structured_outputs", {"grammar": "spec"}),
        ("vllm-legacy", "guided_grammar", "spec"),
    ],
)
def test_gbnf_request_shape(fake_server: FakeOpenAIServer, kind: str, expect_key: str,
                            expect_value: object) -> None:
    g = par_reply_grammar(max_reason_chars=10)
    make(fake_server, server_kind=kind).complete(MSGS, constraint=g)
    body = fake_server.requests[0].body
    want = g.spec if expect_value == "spec" else {"grammar": g.spec}
    assert body[expect_key] == want


@pytest.mark.parametrize("kind", ["openai", "ollama", "lmstudio", "generic"])
def test_gbnf_unsupported_fails_before_any_request(fake_server: FakeOpenAIServer,
                                                   kind: str,
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("OPENAI_API_KEY", "sk-test-unused00")
    client = OpenAIClient("m", base_url=fake_server.url, server_kind=kind,  # type: ignore[arg-type]
                          retry=FAST)
    with pytest.raises(LLMConstraintUnsupportedError):
        client.complete(MSGS, constraint=OutputConstraint.gbnf('root ::= "a"'))
    assert fake_server.requests == []


def test_json_schema_request_shapes(fake_server: FakeOpenAIServer) -> None:
    c = unc_waypoints_json_schema()
    for kind in ("generic", "llamacpp", "vllm", "vllm-legacy"):
        make(fake_server, server_kind=kind).complete(MSGS, constraint=c)
    generic, llamacpp, vllm, legacy = (r.body for r in fake_server.requests)
    assert generic["response_format"] == {"type": "json_schema", "json_schema": {
        "name": "unc_waypoints", "schema": c.schema, "strict": True}}
    assert llamacpp["response_format"] == {"type": "json_object", "schema": c.schema}
    assert vllm["structured_outputs"] == {"json": c.schema}
    assert legacy["guided_json"] == c.schema


def test_backoff_is_bounded_and_jittered() -> None:
    policy = RetryPolicy(max_retries=5, base_s=0.5, max_s=4.0)
    rng = random.Random(1)
    for attempt in range(8):
        cap = min(4.0, 0.5 * 2**attempt)
        d = policy.delay_s(attempt, rng)
        assert cap * 0.5 <= d <= cap
    assert policy.delay_s(0, rng, retry_after_s=100.0) == 4.0  # Retry-After capped too
