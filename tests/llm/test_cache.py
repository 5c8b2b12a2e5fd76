"""Record/replay cache: hits skip the backend, misses are errors in replay, many writers."""

from __future__ import annotations

import multiprocessing as mp
import pickle
import sqlite3
from pathlib import Path

import pytest

from llm_assist.llm import (
    CacheMissError,
    CachingClient,
    ChatMessage,
    LLMConfigError,
    LLMRequest,
    OutputConstraint,
    ResponseCache,
    SamplingParams,
    ScriptedClient,
    request_key,
)

MSGS = [ChatMessage.system("sys"), ChatMessage.user("hello")]


def counting_client() -> ScriptedClient:
    return ScriptedClient(default=lambda req: f"reply to {req.last_user_message}",
                          model_id="m1")


def test_record_then_replay_without_backend_calls(tmp_path: Path) -> None:
    inner = counting_client()
    db = tmp_path / "c.sqlite"
    rec = CachingClient(inner, db, "record")
    first = rec.complete(MSGS, SamplingParams(seed=1), n=2)
    assert len(inner.requests) == 1 and not any(c.cached for c in first)
    again = rec.complete(MSGS, SamplingParams(seed=1), n=2)  # record mode serves hits too
    assert len(inner.requests) == 1 and all(c.cached for c in again)
    assert [c.text for c in again] == [c.text for c in first]

    replay = CachingClient(None, db, "replay", model_id="m1")  # no backend at all
    out = replay.complete(MSGS, SamplingParams(seed=1), n=2)
    assert [c.text for c in out] == [c.text for c in first]
    assert [c.latency_s for c in out] == [c.latency_s for c in first]  # recorded latency
    resp = replay.respond(LLMRequest.build(MSGS, SamplingParams(seed=1), n=2))
    assert resp.from_cache and resp.cache_key == request_key(resp.request, "m1")


def test_replay_miss_names_the_key(tmp_path: Path) -> None:
    replay = CachingClient(None, tmp_path / "c.sqlite", "replay", model_id="m1")
    with pytest.raises(CacheMissError) as info:
        replay.complete(MSGS, SamplingParams(seed=2))
    want = request_key(LLMRequest.build(MSGS, SamplingParams(seed=2)), "m1")
    assert info.value.key == want and want in str(info.value)


def test_off_mode_neither_reads_nor_writes(tmp_path: Path) -> None:
    inner = counting_client()
    db = tmp_path / "c.sqlite"
    CachingClient(inner, db, "record").complete(MSGS)
    off = CachingClient(inner, db, "off")
    off.complete(MSGS)
    off.complete([ChatMessage.user("new")])
    assert len(inner.requests) == 3 and len(ResponseCache(db)) == 1


def test_key_covers_what_changes_the_reply() -> None:
    base = LLMRequest.build(MSGS, SamplingParams(seed=1))
    key = request_key(base, "m")
    variants = [
        LLMRequest.build(MSGS, SamplingParams(seed=2)),
        LLMRequest.build(MSGS, SamplingParams(seed=1, temperature=0.5)),
        LLMRequest.build(MSGS, SamplingParams(seed=1, max_tokens=9)),
        LLMRequest.build(MSGS, SamplingParams(seed=1), OutputConstraint.gbnf('root ::= "a"')),
        LLMRequest.build(MSGS, SamplingParams(seed=1), n=2),
        LLMRequest.build([ChatMessage.user("hello")], SamplingParams(seed=1)),
    ]
    assert all(request_key(v, "m") != key for v in variants)
    assert request_key(base, "other-model") != key
    # The timeout does not change the reply, so it does not change the key.
    assert request_key(LLMRequest.build(MSGS, SamplingParams(seed=1, timeout_s=1.0)), "m") == key


def test_failed_calls_are_not_recorded(tmp_path: Path) -> None:
    inner = ScriptedClient(default="", model_id="m1")  # empty reply -> LLMEmptyReplyError
    rec = CachingClient(inner, tmp_path / "c.sqlite", "record")
    with pytest.raises(Exception, match="empty"):
        rec.complete(MSGS)
    assert len(rec.cache) == 0


def test_mode_validation(tmp_path: Path) -> None:
    with pytest.raises(LLMConfigError):
        CachingClient(None, tmp_path / "c.sqlite", "record")
    with pytest.raises(LLMConfigError):
        CachingClient(counting_client(), tmp_path / "c.sqlite", "sometimes")  # type: ignore[arg-type]


def test_cache_pickles_without_its_connection(tmp_path: Path) -> None:
    cache = ResponseCache(tmp_path / "c.sqlite")
    clone = pickle.loads(pickle.dumps(cache))
    assert clone.path == cache.path and len(clone) == 0


N_PROCS, N_WRITES, N_SHARED = 4, 25, 5


def _writer(cache: ResponseCache, proc: int) -> None:
    # Inherits the parent's (already connected) cache object through fork: it must reconnect.
    client = CachingClient(ScriptedClient(default=lambda r: r.last_user_message, model_id="m"),
                           cache, "record")
    for i in range(N_WRITES):
        # The first few prompts are the same in every process, to race on identical keys.
        prompt = f"shared {i}" if i < N_SHARED else f"proc {proc} msg {i}"
        (c,) = client.complete([ChatMessage.user(prompt)], SamplingParams(seed=0))
        assert c.text == prompt


def test_concurrent_writer_processes(tmp_path: Path) -> None:
    db = tmp_path / "shared.sqlite"
    cache = ResponseCache(db)
    assert len(cache) == 0  # the parent holds an open connection across the fork
    ctx = mp.get_context("fork")
    procs = [ctx.Process(target=_writer, args=(cache, p)) for p in range(N_PROCS)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(timeout=60)
    assert [p.exitcode for p in procs] == [0] * N_PROCS
    expected = N_SHARED + N_PROCS * (N_WRITES - N_SHARED)
    assert len(cache) == expected
    replay = CachingClient(None, cache, "replay", model_id="m")
    for i in range(N_SHARED):
        assert replay.complete([ChatMessage.user(f"shared {i}")])[0].text == f"shared {i}"
    for proc in range(N_PROCS):
        prompt = f"proc {proc} msg {N_WRITES - 1}"
        assert replay.complete([ChatMessage.user(prompt)])[0].text == prompt
    with sqlite3.connect(db) as conn:
        assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
        assert conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
