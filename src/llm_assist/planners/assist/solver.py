"""A scripted "solver" LLM for tests and demos: it reads the compact scene and answers what a
competent driver would set, so the PAR loop can be tested end to end when the LLM is right.

It is a fixed rule set over the compact scene's text (:mod:`compact`), not a model:

* the ego lane is BLOCKED and a neighbour lane is free: lateral offsets toward that lane's
  centre (half, three quarters and all of the way);
* a sharp bend ahead: speed fractions at and below the comfortable speed over the limit;
* a pedestrian close to the ego's path ahead (or at the roadside): slow speed fractions;
* otherwise: no change (an empty block).

Select it with ``llm="solver"`` in the planner factories (``simulate --llm solver``, the
demo's ``--llm solver``). It answers UNC requests with the scripted default waypoints.
"""

from __future__ import annotations

import re

from llm_assist.llm.config import default_scripted_reply
from llm_assist.llm.scripted import ScriptedClient
from llm_assist.llm.types import LLMRequest

__all__ = ["SOLVER_MODEL_ID", "solver_client", "solver_reply"]

SOLVER_MODEL_ID = "scripted-solver"

_LANE = re.compile(r"^- (left|right) lane: centre ([+-][0-9.]+) m(?P<rest>.*)$", re.M)
_BLOCKED = re.compile(r"^- ego lane:.*BLOCKED", re.M)
_LIMIT = re.compile(r"limit ([0-9.]+) m/s")
_BEND = re.compile(r"comfortable below ([0-9.]+) m/s")
_PED = re.compile(r"pedestrian at x ([-0-9.]+) y ([-0-9.]+) m")
_ROADSIDE = re.compile(r"^Roadside: (?:pedestrian|cyclist) ([0-9.]+) m ahead", re.M)


def _fmt(values: list[float]) -> str:
    return "[" + ", ".join(f"{v:.2f}" for v in values) + "]"


def _free_lane(text: str) -> float | None:
    """Centre offset of a free neighbour lane (the left one first), if any."""
    for m in _LANE.finditer(text):
        rest = m.group("rest")
        if "leaves the route" in rest or "BLOCKED" in rest:
            continue
        clear_ahead = "behind" not in rest and _far_ahead(rest)
        if rest.strip().endswith("free.") or clear_ahead:
            return float(m.group(2))
    return None


def _far_ahead(rest: str) -> bool:
    m = re.search(r"([0-9.]+) m ahead", rest)
    return m is not None and float(m.group(1)) > 25.0


def solver_reply(request: LLMRequest) -> str:
    """The reply to one request (PAR: a ``new_args`` block, then one sentence)."""
    if request.constraint is not None and request.constraint.name.startswith("unc"):
        return default_scripted_reply(request)
    text = request.last_user_message
    lines: list[str] = []
    why = "nothing needs to change"
    limit_m = _LIMIT.search(text)
    limit = float(limit_m.group(1)) if limit_m else None
    if _BLOCKED.search(text):
        centre = _free_lane(text)
        if centre is not None:
            offs = [max(-3.5, min(3.5, f * centre)) for f in (0.5, 0.75, 1.0)]
            lines.append(f'new_args["lateral_offsets"] = {_fmt(offs)}')
            why = "the ego lane is blocked and the neighbour lane is free"
    bend = _BEND.search(text)
    if bend and limit:
        top = max(0.05, min(1.0, float(bend.group(1)) / limit))
        lines.append(f'new_args["speed_limit_fraction"] = {_fmt([0.6 * top, 0.8 * top, top])}')
        why = "a sharp bend is ahead"
    elif _ROADSIDE.search(text) or any(0.0 < float(x) < 45.0 and abs(float(y)) < 8.0
                                       for x, y in _PED.findall(text)):
        lines.append('new_args["speed_limit_fraction"] = [0.20, 0.30, 0.40]')
        why = "a pedestrian is close to the road ahead"
    body = "".join(line + "\n" for line in lines)
    return f"```python\n{body}```\nReasoning: {why}."


def solver_client() -> ScriptedClient:
    """A scripted client answering with :func:`solver_reply`."""
    return ScriptedClient(default=solver_reply, model_id=SOLVER_MODEL_ID)
