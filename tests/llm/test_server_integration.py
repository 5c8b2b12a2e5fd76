"""The OpenAI-compatible client against a real ``python -m llama_cpp.server`` on 127.0.0.1."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from llm_assist.llm import (
    ChatMessage,
    LLMConnectionError,
    LLMError,
    LLMServerError,
    OpenAIClient,
    OutputConstraint,
    RetryPolicy,
    SamplingParams,
    embedded_model_path,
    unc_waypoints_grammar,
)
from tests.llm.conftest import HAVE_OPENAI, TEST_THREADS, free_port, needs_llama

pytestmark = [
    pytest.mark.llm,
    needs_llama,
    pytest.mark.skipif(not HAVE_OPENAI, reason="the 'openai' package is not installed"),
]

ALIAS = "smollm2"
STARTUP_LIMIT_S = 90.0
MSGS = [ChatMessage.system("You are a terse driving assistant."),
        ChatMessage.user("Car ahead brakes. What do you do?")]


@dataclass
class Server:
    proc: subprocess.Popen[bytes]
    url: str
    log: Path

    def log_tail(self) -> str:
        return self.log.read_text(errors="replace")[-2000:]

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=10)


def start_server(log: Path) -> Server:
    """Start llama_cpp.server on a free port and wait (bounded) until it answers."""
    port = free_port()
    cmd = [sys.executable, "-m", "llama_cpp.server", "--model", str(embedded_model_path()),
           "--model_alias", ALIAS, "--host", "127.0.0.1", "--port", str(port),
           "--n_threads", str(TEST_THREADS), "--n_threads_batch", str(TEST_THREADS),
           "--n_ctx", "2048"]
    with log.open("wb") as out:
        proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT)
    server = Server(proc, f"http://127.0.0.1:{port}/v1", log)
    deadline = time.monotonic() + STARTUP_LIMIT_S
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            pytest.fail(f"llama_cpp.server exited with {proc.returncode}:\n{server.log_tail()}")
        try:
            with urllib.request.urlopen(f"{server.url}/models", timeout=2) as resp:
                if resp.status == 200:
                    return server
        except (urllib.error.URLError, ConnectionError, TimeoutError):
            time.sleep(0.2)
    server.stop()
    pytest.fail(f"llama_cpp.server not ready after {STARTUP_LIMIT_S}s:\n{server.log_tail()}")


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    srv = start_server(tmp_path_factory.mktemp("llama_server") / "server.log")
    try:
        yield srv
    finally:
        srv.stop()


def client_for(srv: Server, retries: int = 1) -> OpenAIClient:
    return OpenAIClient(ALIAS, base_url=srv.url, api_key_env=None, server_kind="llamacpp",
                        retry=RetryPolicy(retries, 0.05, 0.2), on_truncated="flag")


def test_plain_completion(server: Server) -> None:
    (c,) = client_for(server).complete(MSGS, SamplingParams(max_tokens=24, timeout_s=60))
    assert c.text.strip() and c.prompt_tokens > 10 and 0 < c.completion_tokens <= 24
    assert c.finish_reason in ("stop", "length")


def test_grammar_constrained_and_n_fallback(server: Server) -> None:
    grammar = unc_waypoints_grammar(n_waypoints=2, max_reason_chars=8)
    params = SamplingParams(temperature=1.0, seed=3, max_tokens=grammar.max_output_bytes,
                            timeout_s=60)
    # llama_cpp.server answers one choice per request: the client tops up sequentially.
    out = client_for(server).complete(MSGS, params, grammar, n=2)
    assert len(out) == 2
    for c in out:
        doc = json.loads(c.text)
        assert len(doc["waypoints"]) == 2 and c.finish_reason == "stop"


def test_json_schema_constrained(server: Server) -> None:
    schema = {"type": "object", "properties": {"brake": {"type": "boolean"}},
              "required": ["brake"]}
    (c,) = client_for(server).complete(MSGS, SamplingParams(max_tokens=24, timeout_s=60),
                                       OutputConstraint.json_schema(schema))
    assert isinstance(json.loads(c.text)["brake"], bool)


def test_server_killed_mid_request_gives_typed_error_promptly(tmp_path: Path) -> None:
    srv = start_server(tmp_path / "server.log")
    try:
        client = client_for(srv, retries=2)
        # A grammar that forces a long reply keeps the server busy for many seconds.
        long_reply = OutputConstraint.gbnf('root ::= [a-z ]{1500}\n', name="long")
        outcome: dict[str, object] = {}

        def call() -> None:
            try:
                client.complete(MSGS, SamplingParams(max_tokens=1500, timeout_s=120), long_reply)
                outcome["result"] = "completed"
            except LLMError as exc:
                outcome["error"] = exc
            outcome["t_end"] = time.monotonic()

        worker = threading.Thread(target=call, daemon=True)
        worker.start()
        time.sleep(2.0)  # the request is in flight, generating
        assert worker.is_alive(), outcome
        t_kill = time.monotonic()
        srv.proc.kill()
        worker.join(timeout=20)
        assert not worker.is_alive(), "client hung after the server died"
        err = outcome.get("error")
        assert isinstance(err, LLMConnectionError | LLMServerError), outcome
        assert float(outcome["t_end"]) - t_kill < 5.0  # type: ignore[arg-type]
    finally:
        srv.stop()
