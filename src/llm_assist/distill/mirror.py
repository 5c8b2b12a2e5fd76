"""Mirror augmentation: a labelled query seen with left and right exchanged.

The compact scene (planners/assist/compact.py) describes a scene in the ego frame, so its
mirror image is a text edit: every lateral number changes sign, the left and right lanes trade
places, a left turn becomes a right turn. PDM's proposals are symmetric (default offsets
``[-1, 0, 1]``), so the mirror scene's closed-loop label is the mirror of the label: an offset
item becomes the item with the negated offsets, every other item stays. A small model trained
on few blocked lanes learns "which side" from both images of each, instead of the side the
dataset happened to hold more often.

The mirror is strict: a prompt with a line it does not know (or a u-turn, which has no mirror
in right-hand traffic) gives ``None`` and the row is not mirrored.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping
from typing import Any

from llm_assist.distill.menu import MENU, MenuItem, menu_item, reply_for

__all__ = ["MIRROR_SUFFIX", "mirror_item", "mirror_prompt", "mirror_row", "mirrored_rows"]

MIRROR_SUFFIX = "~mirror"
"""Appended to a mirrored row's id (its scenario group, the part before ``#``, stays)."""

_LANE = re.compile(r"^- (ego|left|right) lane: (.*)$")
_CENTRE = re.compile(r"^centre ([+-])([0-9.]+) m")
_EGO = re.compile(r"^(Ego: .*, )([+-])([0-9.]+)( m from lane centre\. Offsets: \+ = left\.)$")
_Y = re.compile(r"\by (-?)([0-9.]+) m\b")
_FIXED = ("Light: ", "PDM: ")  # no lateral fact on these lines


def _flip(sign: str) -> str:
    return "-" if sign in ("", "+") else "+"


def _neg_y(match: re.Match[str]) -> str:
    return f"y {'' if match.group(1) else '-'}{match.group(2)} m"


def _side_free(values: Mapping[str, Any], sign: float) -> dict[str, Any]:
    """``values`` with the lateral offsets times ``sign``, as a set (order does not matter to
    PDM: it tries every offset)."""
    out = dict(values)
    if "lateral_offsets" in out:
        out["lateral_offsets"] = tuple(sorted(sign * v for v in out["lateral_offsets"]))
    return out


def mirror_item(item: MenuItem) -> MenuItem:
    """The menu item whose edit is ``item``'s mirrored (itself where the edit has no side).

    Raises:
        KeyError: The menu has no item with the mirrored offsets.
    """
    want = _side_free(item.values, -1.0)
    for other in MENU:
        if _side_free(other.values, 1.0) == want:
            return other
    raise KeyError(f"menu item {item.name!r} has no mirror in the menu")


def mirror_prompt(text: str) -> str | None:
    """The compact scene ``text`` with left and right exchanged; None if a line has no mirror."""
    lines = text.split("\n")
    out: list[str] = []
    lanes: dict[str, str] = {}
    lane_at: int | None = None
    for line in lines:
        if (m := _EGO.match(line)) is not None:
            out.append(f"{m.group(1)}{_flip(m.group(2))}{m.group(3)}{m.group(4)}")
        elif (m := _LANE.match(line)) is not None:
            body = m.group(2)
            if (c := _CENTRE.match(body)) is not None:
                body = f"centre {_flip(c.group(1))}{c.group(2)} m{body[c.end():]}"
            elif body != "none.":
                return None
            side = {"left": "right", "right": "left"}.get(m.group(1), m.group(1))
            lanes[side] = f"- {side} lane: {body}"
            if lane_at is None:
                lane_at = len(out)
        elif line.startswith("Route: "):
            if "u-turn" in line:
                return None
            out.append(re.sub(r"\b(left|right) turn\b",
                              lambda t: ("right" if t.group(1) == "left" else "left") + " turn",
                              line))
        elif line.startswith(("Near: ", "Roadside: ")):
            out.append(_Y.sub(_neg_y, line))
        elif line.startswith(_FIXED):
            out.append(line)
        else:
            return None
    if set(lanes) != {"ego", "left", "right"} or lane_at is None:
        return None
    # The scene text lists the lanes ego, left, right: keep that order in the mirror.
    out[lane_at:lane_at] = [lanes["ego"], lanes["left"], lanes["right"]]
    return "\n".join(out)


def mirror_row(row: Mapping[str, Any]) -> dict[str, Any] | None:
    """A dataset row's mirror image (prompt, label, reply, candidates), None if it has none."""
    system, user = row["messages"]
    prompt = mirror_prompt(user["content"])
    if prompt is None:
        return None
    try:
        item = mirror_item(menu_item(str(row["label"])))
    except KeyError:
        return None
    cands = {}
    for name, score in (row.get("candidates") or {}).items():
        try:
            cands[mirror_item(menu_item(name)).name] = score
        except KeyError:
            return None
    return {**row, "id": f"{row['id']}{MIRROR_SUFFIX}",
            "messages": [dict(system), {**user, "content": prompt}],
            "reply": reply_for(item, prompt), "label": item.name, "candidates": cands,
            "provenance": {**(row.get("provenance") or {}), "mirrored": True}}


def mirrored_rows(rows: Iterable[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """The mirror images of ``rows`` that have one (in order)."""
    return [m for r in rows if (m := mirror_row(r)) is not None]
