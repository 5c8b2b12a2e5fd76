"""Bounded faults: the circuit breaker, and a dead server's cost per scenario."""

from __future__ import annotations

import importlib.util
import socket
import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest

from llm_assist.llm.config import LLMConfig
from llm_assist.llm.errors import LLMConnectionError, LLMTimeoutError
from llm_assist.llm.scripted import ScriptedClient
from llm_assist.planners.assist.base import clear_client_cache
from llm_assist.planners.assist.breaker import CircuitBreaker
from llm_assist.planners.assist.config import AssistConfig
from llm_assist.planners.assist.par import LLMAssistPAR
from llm_assist.planners.pdm import PDMClosedPlanner
from llm_assist.sim.simulator import run_simulation
from tests.planners.assist.helpers import RaisingClient
from tests.planners.assist.test_pdm_integration import stopped_lead_scenario

ALWAYS = {"always": True}


def test_breaker_opens_after_k_failures_and_half_opens() -> None:
    b = CircuitBreaker(failures=2, cooldown_steps=3)
    b.tick()
    assert b.allows()
    b.record(True)
    b.tick()
    assert b.allows()
    b.record(True)  # second failure in a row: open for 3 steps
    assert b.state.open and b.state.opened == 1
    b.tick()
    assert not b.allows()
    b.tick()
    assert not b.allows()
    b.tick()
    assert b.allows()  # half-open trial
    b.record(True)  # the trial fails: open again at once
    assert b.state.open and b.state.opened == 2
    for _ in range(3):
        b.tick()
    assert b.allows()
    b.record(False)
    assert not b.state.open and b.state.consecutive_failures == 0
    assert b.state.skipped_steps == 2


def test_breaker_disabled_never_opens() -> None:
    b = CircuitBreaker(failures=0, cooldown_steps=1)
    for _ in range(10):
        b.tick()
        assert b.allows()
        b.record(True)


def test_parser_rejections_do_not_open_the_breaker() -> None:
    """Only backend faults count: a model that answers nonsense is still asked."""
    client = ScriptedClient(default="no code block here")
    scenario = stopped_lead_scenario(12)
    par = LLMAssistPAR(client, AssistConfig().replace(max_queries=1, breaker_failures=2,
                                            trigger=ALWAYS))
    res = run_simulation(scenario, par, mode="nonreactive")
    assert res.ok, res.error
    assert len(client.requests) == res.history.num_samples
    assert par.summary()["breaker_skips"] == 0


def test_breaker_stops_asking_and_logs_once(caplog: pytest.LogCaptureFixture) -> None:
    client = RaisingClient(LLMTimeoutError("slow"))
    scenario = stopped_lead_scenario(30)
    par = LLMAssistPAR(client, AssistConfig().replace(max_queries=4, breaker_failures=3,
                                            breaker_cooldown_steps=10,
                                            trigger=ALWAYS))
    with caplog.at_level("WARNING"):
        res = run_simulation(scenario, par, mode="nonreactive")
    assert res.ok, res.error
    steps = res.history.num_samples
    # 3 failures open it (one per step: a timeout ends the step's loop), then one trial
    # per cooldown of 10 steps.
    assert len(client.requests) == 3 + len(range(3 + 10, steps, 10))
    assert sum("failed in a row" in r.message for r in caplog.records) == 1
    reports = res.history.planner_reports
    assert sum(r.get("llm_skipped") == "circuit breaker open" for r in reports) == \
        steps - len(client.requests)
    reference = run_simulation(scenario, PDMClosedPlanner(), mode="nonreactive").history
    assert np.array_equal(res.history.ego_states, reference.ego_states)


class SilentServer:
    """Accepts TCP connections on 127.0.0.1 and never answers (a hung server)."""

    def __init__(self) -> None:
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(16)
        self.sock.settimeout(0.1)
        self.accepted: list[socket.socket] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.sock.getsockname()[1]}/v1"

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                conn, _ = self.sock.accept()
            except (TimeoutError, OSError):
                continue
            self.accepted.append(conn)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)
        for c in self.accepted:
            c.close()
        self.sock.close()


@pytest.fixture
def silent_server() -> Iterator[SilentServer]:
    server = SilentServer()
    try:
        yield server
    finally:
        server.close()


@pytest.mark.skipif(importlib.util.find_spec("openai") is None, reason="needs the openai extra")
def test_dead_server_costs_at_most_k_timeouts_per_scenario(silent_server: SilentServer) -> None:
    """A hung server and a trigger firing on every step: the scenario takes PDM's time plus
    at most ``breaker_failures x timeout_s`` (plus slack for the machine's load)."""
    k, timeout = 2, 0.4
    scenario = stopped_lead_scenario(30)
    llm = LLMConfig(backend="openai", model="dead", base_url=silent_server.url,
                    max_retries=5, backoff_base_s=0.01, backoff_max_s=0.02)
    par = LLMAssistPAR(llm, AssistConfig().replace(max_queries=4, timeout_s=timeout,
                                                   breaker_failures=k, trigger=ALWAYS))
    try:
        assert par.client is not None  # built once per process (the SDK import), not timed
        t0 = time.perf_counter()
        reference = run_simulation(scenario, PDMClosedPlanner(), mode="nonreactive")
        pdm_wall = time.perf_counter() - t0
        t1 = time.perf_counter()
        res = run_simulation(scenario, par, mode="nonreactive")
        wall = time.perf_counter() - t1
    finally:
        clear_client_cache()
    assert res.ok, res.error
    assert np.array_equal(res.history.ego_states, reference.history.ego_states)
    queries = [q for r in res.history.planner_reports if "llm_call" in r
               for q in r["llm_call"]["queries"]]
    assert len(queries) == k and all("Timeout" in q["backend_error"] for q in queries)
    # Each request ends at its deadline; the slack is thread scheduling on a loaded machine.
    assert all(q["latency_s"] <= timeout + 0.5 for q in queries), queries
    # Wall time is noisy on a loaded machine: PDM's time (x3 for load) + k timeouts.
    assert wall <= 3.0 * pdm_wall + k * timeout + 2.0, (wall, pdm_wall)


def test_connection_refused_is_a_backend_fault() -> None:
    client = RaisingClient(LLMConnectionError("refused"))
    par = LLMAssistPAR(client, AssistConfig().replace(breaker_failures=1, trigger=ALWAYS))
    res = run_simulation(stopped_lead_scenario(12), par, mode="nonreactive")
    assert res.ok
    assert len(client.requests) == 1


def test_scripted_default_par_reply_is_pdms_defaults() -> None:
    """"Keep the default parameters" must be a no-op against PDM-Closed's configuration."""
    from llm_assist.llm.config import default_scripted_reply
    from llm_assist.llm.types import ChatMessage, LLMRequest
    from llm_assist.planners.assist.par import canonical_args
    from llm_assist.planners.assist.pdm_backend import PDMClosedBackend
    from llm_assist.planners.assist.reply_par import parse_par_reply

    reply = default_scripted_reply(LLMRequest((ChatMessage.user("scene"),)))
    parsed = parse_par_reply(reply)
    assert parsed.ok, parsed.message
    defaults = dict(PDMClosedBackend().default_args)
    merged = {**defaults, **parsed.values}
    assert canonical_args(merged) == canonical_args(defaults)
