"""A real HTTP server on 127.0.0.1 that speaks OpenAI chat completions and misbehaves on command.

Each request pops the next scripted behaviour (or uses the default, a normal reply). Every request
is recorded (path, headers, JSON body) so tests can check exactly what the client sent.
"""

from __future__ import annotations

import json
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any


@dataclass
class Behaviour:
    """What the server does with one request.

    Attributes:
        kind: ``ok`` (a reply), ``status`` (an HTTP error), ``sleep`` (stall, then ok),
            ``raw`` (a 200 with this body), ``drop`` (close the socket without answering),
            ``drip`` (a normal reply sent one byte every ``delay_s``, status line included).
        text: Reply text for ``ok``/``sleep``.
        finish_reason: Finish reason for ``ok``/``sleep``.
        status: HTTP status for ``status``.
        body: Error body (``status``) or raw body (``raw``).
        headers: Extra response headers.
        delay_s: Stall for ``sleep``.
        choices: Force this many choices (default: the request's ``n``).
    """

    kind: str = "ok"
    text: str = "hello"
    finish_reason: str | None = "stop"
    status: int = 200
    body: str = ""
    headers: dict[str, str] = field(default_factory=dict)
    delay_s: float = 0.0
    choices: int | None = None


@dataclass
class Recorded:
    path: str
    headers: dict[str, str]  # names lower-cased
    body: dict[str, Any]


def chat_completion(model: str, texts: list[str], finish_reason: str | None) -> dict[str, Any]:
    """A minimal but complete chat.completion object."""
    return {
        "id": "chatcmpl-test",
        "object": "chat.completion",
        "created": int(time.time()),
        "model": model,
        "choices": [
            {"index": i, "message": {"role": "assistant", "content": t},
             "finish_reason": finish_reason, "logprobs": None}
            for i, t in enumerate(texts)
        ],
        "usage": {"prompt_tokens": 12, "completion_tokens": 3 * len(texts),
                  "total_tokens": 12 + 3 * len(texts)},
    }


class FakeOpenAIServer:
    """Start with :meth:`start`, stop with :meth:`stop`; ``url`` is the ``/v1`` API root."""

    def __init__(self) -> None:
        self.script: deque[Behaviour] = deque()
        self.default = Behaviour()
        self.requests: list[Recorded] = []
        self._lock = threading.Lock()
        server = self

        class Handler(BaseHTTPRequestHandler):
            protocol_version = "HTTP/1.1"

            def log_message(self, format: str, *args: Any) -> None:  # keep test output quiet
                pass

            def do_POST(self) -> None:
                length = int(self.headers.get("Content-Length", "0"))
                raw = self.rfile.read(length)
                try:
                    body = json.loads(raw or b"{}")
                except json.JSONDecodeError:
                    body = {}
                with server._lock:
                    server.requests.append(Recorded(
                        self.path, {k.lower(): v for k, v in self.headers.items()}, body))
                    beh = server.script.popleft() if server.script else server.default
                server._respond(self, beh, body)

        self._httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self._httpd.daemon_threads = True
        self._httpd.block_on_close = False
        self._thread = threading.Thread(target=self._httpd.serve_forever, args=(0.02,), daemon=True)

    @property
    def url(self) -> str:
        host, port = self._httpd.server_address[:2]
        return f"http://{host}:{port}/v1"

    def start(self) -> FakeOpenAIServer:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._httpd.shutdown()
        self._httpd.server_close()

    def push(self, *behaviours: Behaviour) -> None:
        with self._lock:
            self.script.extend(behaviours)

    def _respond(self, h: BaseHTTPRequestHandler, beh: Behaviour, body: dict[str, Any]) -> None:
        if beh.kind == "drop":
            h.close_connection = True
            h.connection.close()
            return
        if beh.kind == "drip":
            doc = json.dumps(chat_completion(str(body.get("model", "fake")), [beh.text],
                                             "stop")).encode()
            wire = (b"HTTP/1.1 200 OK\r\nContent-Type: application/json\r\n"
                    + f"Content-Length: {len(doc)}\r\n\r\n".encode() + doc)
            try:
                for i in range(len(wire)):
                    h.wfile.write(wire[i:i + 1])
                    h.wfile.flush()
                    time.sleep(beh.delay_s)
            except (BrokenPipeError, ConnectionResetError, OSError):
                pass  # the client gave up, as it should
            h.close_connection = True
            return
        if beh.kind == "sleep":
            time.sleep(beh.delay_s)
        if beh.kind == "status":
            payload = beh.body or json.dumps({"error": {"message": f"status {beh.status}",
                                                        "type": "test", "code": None}})
            self._send(h, beh.status, payload.encode(), beh.headers)
            return
        if beh.kind == "raw":
            self._send(h, 200, beh.body.encode(), beh.headers)
            return
        n = beh.choices if beh.choices is not None else int(body.get("n", 1) or 1)
        texts = [beh.text if n == 1 else f"{beh.text} {i}" for i in range(n)]
        doc = chat_completion(str(body.get("model", "fake")), texts, beh.finish_reason)
        self._send(h, 200, json.dumps(doc).encode(), beh.headers)

    @staticmethod
    def _send(h: BaseHTTPRequestHandler, status: int, payload: bytes,
              headers: dict[str, str]) -> None:
        try:
            h.send_response(status)
            h.send_header("Content-Type", "application/json")
            h.send_header("Content-Length", str(len(payload)))
            for k, v in headers.items():
                h.send_header(k, v)
            h.end_headers()
            h.wfile.write(payload)
        except (BrokenPipeError, ConnectionResetError):
            pass  # the client gave up (timeout tests)
