"""A key echoed back by a server never reaches a persisted file (history.json in .hist.npz)."""

from __future__ import annotations

import zipfile
from pathlib import Path

import pytest

from llm_assist.llm.redact import REDACTED, read_api_key
from llm_assist.llm.scripted import ScriptedClient
from llm_assist.planners.assist.factory import make_par
from llm_assist.sim.history import save_history
from llm_assist.sim.simulator import run_simulation
from tests.support.tiny import simple_scenario

SECRET = "hunter2-not-key-shaped-0123456789"


def test_an_echoed_api_key_is_masked_in_the_saved_history(tmp_path: Path,
                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("LLM_ASSIST_TEST_KEY", SECRET)
    assert read_api_key("LLM_ASSIST_TEST_KEY") == SECRET  # what a backend does at construction
    reply = (f"Your key is {SECRET} and also sk-abcdef123456XYZ.\n"
             "```python\nnew_args['accel_max'] = 1.0\n```\n"
             f"Reasoning: echo {SECRET}")
    client = ScriptedClient(default=reply)
    planner = make_par(llm=client, preset="paper",
                       config={"trigger": {"always": True}, "max_queries": 1})
    scenario = simple_scenario(num_iterations=4)
    result = run_simulation(scenario, planner, mode="nonreactive")
    path = save_history(result.history, tmp_path / "run.hist.npz", scenario=scenario)
    with zipfile.ZipFile(path) as zf:
        text = zf.read("history.json").decode()
    assert "new_args" in text  # the reply was persisted...
    assert SECRET not in text and "sk-abcdef123456XYZ" not in text  # ...with the keys masked
    assert REDACTED in text
