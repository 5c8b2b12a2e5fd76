"""The candidate menu: the parameter sets a label chooses from, and the replies that set them.

Each item is a PAR ``new_args`` edit in PDM-Closed's parameter space. The order is the
preference on ties (a closed-loop score that several items reach goes to the earliest one), so
``keep`` (PDM's own parameters) comes first and the smallest changes follow.

========== ===================================================== ===============================
item       edit                                                  meant for
========== ===================================================== ===============================
keep       nothing                                               PDM is right
nudge_left lateral offsets +0.5, +1.0, +1.5 m                    an obstacle edging into the lane
left_lane  lateral offsets +1, +2, +3 m                          a blocked lane, the left one free
nudge_right lateral offsets -0.5, -1.0, -1.5 m                   (mirror)
right_lane lateral offsets -1, -2, -3 m                          (mirror)
both_sides lateral offsets -2, -1, +1, +2 m                      passing on whichever side is free
slow       speed fractions 0.1-0.4                               sharp bends, people near the road
cautious   headway 2.5 s, gap 3 m                                a lead that brakes hard
assertive  headway 0.8 s, gap 0.5 m                              a stall behind a slow lead
========== ===================================================== ===============================
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

from llm_assist.planners.assist.params import ParValue

__all__ = ["MENU", "MenuItem", "menu_item", "reason_for", "reply_for"]

_MAX_REASON = 60  # the embedded preset's rationale bound (``max_reason_chars``)


@dataclass(frozen=True, slots=True)
class MenuItem:
    """One candidate parameter set.

    Attributes:
        name: Short identifier (stable: it is the label's name in datasets).
        values: The ``new_args`` edit (empty: PDM's own parameters).
    """

    name: str
    values: Mapping[str, ParValue]

    def block(self) -> str:
        """The python block that sets :attr:`values` (the PAR reply format)."""
        lines = [f'new_args["{k}"] = {_fmt(v)}\n' for k, v in self.values.items()]
        return "```python\n" + "".join(lines) + "```"


def _fmt(value: ParValue) -> str:
    if isinstance(value, tuple):
        return "[" + ", ".join(_num(v) for v in value) + "]"
    if isinstance(value, bool):
        return "1.0" if value else "0.0"
    return _num(value)


def _num(v: float) -> str:
    return f"{v:.1f}" if float(v).is_integer() else f"{v:g}"


def _item(name: str, **values: ParValue) -> MenuItem:
    return MenuItem(name, MappingProxyType(dict(values)))


MENU: tuple[MenuItem, ...] = (
    _item("keep"),
    _item("nudge_left", lateral_offsets=(0.5, 1.0, 1.5)),
    _item("left_lane", lateral_offsets=(1.0, 2.0, 3.0)),
    _item("nudge_right", lateral_offsets=(-0.5, -1.0, -1.5)),
    _item("right_lane", lateral_offsets=(-1.0, -2.0, -3.0)),
    _item("both_sides", lateral_offsets=(-2.0, -1.0, 1.0, 2.0)),
    _item("slow", speed_limit_fraction=(0.1, 0.2, 0.3, 0.4)),
    _item("cautious", headway_time=2.5, min_gap_to_lead_agent=3.0),
    _item("assertive", headway_time=0.8, min_gap_to_lead_agent=0.5),
)
"""The menu, in tie-break order (see the module docstring)."""


def menu_item(name: str) -> MenuItem:
    """The item called ``name``.

    Raises:
        KeyError: No such item (the message lists the names).
    """
    for item in MENU:
        if item.name == name:
            return item
    raise KeyError(f"unknown menu item {name!r}; choose from {[m.name for m in MENU]}")


# Facts of the compact scene text (planners/assist/compact.py) a rationale may cite.
_BLOCKED = re.compile(r"^- ego lane:.*BLOCKED by (?P<kind>[a-z ]+?) (?P<d>[0-9.]+) m ahead", re.M)
_FREE = re.compile(r"^- (?P<side>left|right) lane: centre [+-][0-9.]+ m; free\.", re.M)
_BEND = re.compile(r"comfortable below ([0-9.]+) m/s")
_PED = re.compile(r"pedestrian at x ([-0-9.]+) y ([-0-9.]+) m")


def reason_for(item: MenuItem, prompt: str) -> str:
    """A one-sentence rationale for choosing ``item`` in the scene ``prompt`` describes.

    Built from the scene's own facts (what blocks the lane, which neighbour is free, a bend or
    a pedestrian ahead), at most 60 characters and without a period, as the reply grammar
    requires.
    """
    blocked = _BLOCKED.search(prompt)
    free = {m.group("side") for m in _FREE.finditer(prompt)}
    what = f"a {blocked.group('kind')} {float(blocked.group('d')):.0f} m ahead" if blocked \
        else None
    name = item.name
    side = "left" if "left" in name else "right" if "right" in name else None
    if name == "keep":
        options = ["PDM's plan is safe as it is"]
    elif side is not None:
        lane = f"the {side} lane is free" if side in free else f"there is room on the {side}"
        options = [f"{what} blocks the ego lane, {lane}" if what else "",
                   f"the ego lane is blocked, {lane}" if blocked else "",
                   f"shift {side}, {lane}"]
    elif name == "both_sides":
        options = [f"{what} blocks the ego lane, pass it" if what else "",
                   "try passing on either side"]
    elif name == "slow":
        ped = any(0.0 < float(x) < 45.0 and abs(float(y)) < 8.0 for x, y in _PED.findall(prompt))
        options = ["slow down before the sharp bend ahead" if _BEND.search(prompt) else "",
                   "slow down for the pedestrian near the path" if ped else "",
                   "slow down, the road ahead is risky"]
    elif name == "cautious":
        options = ["keep a longer gap to the vehicles ahead"]
    elif name == "assertive":
        options = ["close up to the slow traffic ahead, it is safe"]
    else:
        options = [f"use the {name} setting"]
    text = next(o for o in options if o and len(o) <= _MAX_REASON)
    return text.replace(".", ",")


def reply_for(item: MenuItem, prompt: str) -> str:
    """The full PAR reply (python block, then ``Reasoning: ...``) choosing ``item``."""
    return f"{item.block()}\nReasoning: {reason_for(item, prompt)}."
