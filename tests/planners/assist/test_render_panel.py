from __future__ import annotations

from pathlib import Path

from PIL import Image

from llm_assist.planners.assist.reasoning_log import reasoning_panel
from llm_assist.planners.registry import make_planner
from llm_assist.sim.simulator import run_simulation
from llm_assist.viz.animate import animate_history
from tests.support.tiny import simple_scenario


def test_render_shows_llm_reasoning_beside_the_scene(tmp_path: Path) -> None:
    scenario = simple_scenario(num_iterations=12)
    planner = make_planner("llm_assist_par", llm="scripted",
                           config={"max_queries": 1, "trigger": {"always": True}})
    result = run_simulation(scenario, planner, mode="nonreactive")
    assert result.ok
    panel = reasoning_panel(result.history)
    assert sum(1 for text in panel if text) == result.history.num_samples
    plain = animate_history(result.history, scenario, tmp_path / "plain.gif", step=4)
    # The reasoning panel widens the figure beside the scene.
    with Image.open(plain) as im:
        width_with_panel = im.size[0]
    pdm = run_simulation(scenario, make_planner("pdm_closed"), mode="nonreactive")
    with Image.open(animate_history(pdm.history, scenario, tmp_path / "pdm.gif", step=4)) as im:
        assert width_with_panel > im.size[0]
