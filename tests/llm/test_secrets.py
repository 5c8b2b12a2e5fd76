"""API keys come only from the environment and never reach files, logs or error messages."""

from __future__ import annotations

import json
import logging
import secrets
from pathlib import Path

import pytest

from llm_assist.llm import (
    ChatMessage,
    LLMBadRequestError,
    LLMConfig,
    LLMConfigError,
    RedactingFilter,
    SamplingParams,
    make_client,
    redact,
)
from tests.llm.conftest import needs_openai
from tests.llm.fake_openai import Behaviour, FakeOpenAIServer

ENV = "LLM_ASSIST_TEST_API_KEY"


@needs_openai
def test_whole_request_cycle_leaves_no_key_anywhere(
        tmp_path: Path, fake_server: FakeOpenAIServer, monkeypatch: pytest.MonkeyPatch,
        caplog: pytest.LogCaptureFixture) -> None:
    key = "sk-test-" + secrets.token_hex(16)
    monkeypatch.setenv(ENV, key)
    log_file = tmp_path / "run.log"
    handler = logging.FileHandler(log_file)
    handler.setLevel(logging.DEBUG)
    handler.setFormatter(logging.Formatter("%(name)s %(levelname)s %(message)s"))
    root = logging.getLogger()
    root.addHandler(handler)
    caplog.set_level(logging.DEBUG)
    try:
        config = LLMConfig.preset(
            "openai", base_url=fake_server.url, api_key_env=ENV, cache_mode="record",
            cache_path=str(tmp_path / "cache" / "llm.sqlite"), backoff_base_s=0.01,
            backoff_max_s=0.02,
        )
        (tmp_path / "config.json").write_text(config.to_json())
        client = make_client(config)
        (tmp_path / "client.repr").write_text(repr(client))
        # A retried fault, a success that gets cached, then an error whose body echoes the key
        # (as some servers do) and a cache hit.
        fake_server.push(Behaviour("status", status=429, headers={"Retry-After": "0"}))
        first = client.complete([ChatMessage.user("hello")], SamplingParams(seed=1))
        fake_server.push(Behaviour("status", status=401, body=json.dumps(
            {"error": {"message": f"Incorrect API key provided: {key}", "type": "auth"}})))
        with pytest.raises(LLMBadRequestError) as info:
            client.complete([ChatMessage.user("other")], SamplingParams(seed=1))
        logging.getLogger("llm_assist.llm.test").exception("call failed: %s", info.value)
        again = client.complete([ChatMessage.user("hello")], SamplingParams(seed=1))
        assert again[0].cached and again[0].text == first[0].text
        client.close()  # type: ignore[attr-defined]
    finally:
        root.removeHandler(handler)
        handler.close()

    # The key was really used, from the environment...
    assert fake_server.requests[0].headers.get("authorization") == f"Bearer {key}"
    # ...and is nowhere the run wrote: files (db, WAL, logs, config), log records, messages.
    written = [p for p in tmp_path.rglob("*") if p.is_file()]
    assert {p.name for p in written} >= {"llm.sqlite", "run.log", "config.json", "client.repr"}
    assert log_file.stat().st_size > 0
    for path in written:
        assert key.encode() not in path.read_bytes(), path.name
    assert key not in caplog.text
    assert all(key not in r.getMessage() for r in caplog.records)
    assert key not in str(info.value)
    assert "***" in str(info.value)


def test_config_never_holds_a_key() -> None:
    with pytest.raises(LLMConfigError, match="NAME"):
        LLMConfig.preset("openai", api_key_env="sk-test-0123456789abcdef")
    with pytest.raises(LLMConfigError):
        LLMConfig.preset("openai", api_key_env="not a var name")
    assert "api_key" not in {f for f in LLMConfig().to_dict() if f != "api_key_env"}


def test_redact_masks_key_shapes() -> None:
    assert redact("key sk-abcdefgh1234 end") == "key *** end"
    assert redact("Authorization: Bearer abc.def-123") == "Authorization: Bearer ***"
    record = logging.LogRecord("x", logging.INFO, __file__, 1, "token %s", ("sk-zzzzzzzzzz",),
                               None)
    assert RedactingFilter().filter(record) and record.getMessage() == "token ***"
