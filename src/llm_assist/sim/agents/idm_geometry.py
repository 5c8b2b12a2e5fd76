"""Polygon side of the reactive IDM agents: footprints and corridors (rectangles where the
path is straight, GEOS buffers where it bends) and the lead search over them."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
import shapely

from llm_assist.core.geometry import box_corners
from llm_assist.sim.agents.idm_path import AgentPath
from llm_assist.sim.agents.idm_store import (
    BUFFER_SLACK,
    SMALL_BATCH,
    Occupancy,
    PathStore,
    box_bounds,
    box_gap,
    clip,
    cols,
    lines,
    max_abs_cos_sin,
    rectangles,
)

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]
ObjArray = npt.NDArray[np.object_]


class LeadSearch:
    """The nearest corridor-intersecting entry of each agent, over successive groups of
    candidate pairs. Candidates are evaluated in rounds, smallest box-distance bound first; a
    candidate whose bound exceeds the agent's best distance can neither win nor tie."""

    def __init__(self, corridors: ObjArray, own0: ObjArray, own1: ObjArray, own_box: FloatArray
                 ) -> None:
        n = len(corridors)
        self.corridors, self.own0, self.own1, self.own_box = corridors, own0, own1, own_box
        self.best_d = np.full(n, np.inf)
        self.best_key = np.full(n, np.inf)  # occupancy order of the best entry (ties)
        self.lead_id: list[str | None] = [None] * n
        self.lead_moving = np.zeros(n, dtype=bool)
        self.lead_speed = np.zeros(n)
        self.lead_heading = np.zeros(n)

    def run(self, owner: IntArray, part0: ObjArray, part1: ObjArray, box: FloatArray,
            key: FloatArray, ids: list[str], moving: BoolArray, speed: FloatArray,
            heading: FloatArray) -> None:
        """Consider candidate pairs (``owner``: agent index of each)."""
        if not len(owner):
            return
        bound = box_gap(self.own_box[owner], box)
        order = np.lexsort((key, bound, owner))  # per agent, smallest bound first
        pending = np.ones(len(owner), dtype=bool)
        while True:
            live = pending & (bound <= self.best_d[owner])
            if not live.any():
                return
            # This round: per agent, its live pairs with the smallest bound (ties together).
            cand = order[live[order]]
            first = np.ones(len(cand), dtype=bool)
            first[1:] = owner[cand[1:]] != owner[cand[:-1]]
            group_start = np.maximum.accumulate(np.where(first, np.arange(len(cand)), 0))
            pick = cand[bound[cand] <= bound[cand][group_start]]
            pending[pick] = False
            corridor = self.corridors[owner[pick]]
            hit = shapely.intersects(part0[pick], corridor) | shapely.intersects(part1[pick], corridor)
            pick = pick[hit]
            if not len(pick):
                continue
            o0, o1 = self.own0[owner[pick]], self.own1[owner[pick]]
            d = np.nanmin(np.stack([shapely.distance(o0, part0[pick]),
                                    shapely.distance(o0, part1[pick]),
                                    shapely.distance(o1, part0[pick]),
                                    shapely.distance(o1, part1[pick])]), axis=0)
            for q, dq in zip(pick.tolist(), d.tolist(), strict=True):
                a = int(owner[q])
                if dq < self.best_d[a] or (dq == self.best_d[a] and key[q] < self.best_key[a]):
                    self.best_d[a], self.best_key[a] = dq, key[q]
                    self.lead_id[a] = ids[q]
                    self.lead_moving[a], self.lead_speed[a] = moving[q], speed[q]
                    self.lead_heading[a] = heading[q]




class AgentShapes:
    """Footprint and corridor polygons of the agents (shares the agents' arrays and paths)."""

    def __init__(self, length: FloatArray, width: FloatArray, store: PathStore,
                 paths: list[AgentPath]) -> None:
        self.length, self.width, self.store, self.paths = length, width, store, paths

    # -------------------------------------------------------------------------- broad phase
    def near_entries(self, act: IntArray, progress: FloatArray, velocity: FloatArray,
                     start_all: FloatArray, end_all: FloatArray, old_bbox: FloatArray,
                     bounded: FloatArray, fixed: FloatArray, tspan: float, accel_max: float,
                     headway: float) -> tuple[BoolArray, FloatArray]:
        """``(agents, entries)``: may the entry (agents, then the ego, then the open-loop
        objects, whose boxes are ``fixed``) touch the agent's corridor? Conservative: False means
        it cannot. Also returns the boxes ``(agents, 4)`` covering each agent's entry before and
        after this update."""
        pad = self.store
        lk, wk, vk = self.length[act], self.width[act], velocity[act]
        half_w = wk / 2.0 * BUFFER_SLACK + 1e-6
        start, end = start_all[act], end_all[act]
        # Three path pieces per agent, bounded together: its corridor (from its bounded progress
        # to the end), the longest footprint it can have after this update, and the stretch its
        # box centre can move along.
        n_act = len(act)
        p = progress[act]
        v_max = vk + accel_max * tspan
        c_lo, c_hi = bounded[act], clip(p + vk * tspan, start, end)
        lo = np.concatenate([c_lo, clip(p - lk / 2.0, start, end), c_lo])
        hi = np.concatenate([np.full(n_act, np.inf),
                             clip(p + vk * tspan + lk / 2.0 + headway * v_max, start, end),
                             c_hi])
        rows3 = np.concatenate([act, act, act])
        piece = pad.bounds(rows3, lo, hi, headings=True)
        piece[: 2 * n_act, :2] -= np.concatenate([half_w, half_w])[:, None]
        piece[: 2 * n_act, 2:4] += np.concatenate([half_w, half_w])[:, None]
        corridor, new = piece[:n_act, :4], piece[n_act : 2 * n_act, :4]
        centres = piece[2 * n_act :, :4]
        h_lo, h_hi = piece[2 * n_act :, 4], piece[2 * n_act :, 5]
        cmax, smax = max_abs_cos_sin(h_lo, h_hi)
        ex = lk / 2.0 * cmax + wk / 2.0 * smax + 1e-6
        ey = lk / 2.0 * smax + wk / 2.0 * cmax + 1e-6
        old = old_bbox[act]
        cover = cols(
            np.minimum.reduce([old[:, 0], new[:, 0], centres[:, 0] - ex]),
            np.minimum.reduce([old[:, 1], new[:, 1], centres[:, 1] - ey]),
            np.maximum.reduce([old[:, 2], new[:, 2], centres[:, 2] + ex]),
            np.maximum.reduce([old[:, 3], new[:, 3], centres[:, 3] + ey]),
        )
        entries = np.vstack([cover, fixed])
        near = ((entries[None, :, 2] >= corridor[:, None, 0])
                & (entries[None, :, 0] <= corridor[:, None, 2])
                & (entries[None, :, 3] >= corridor[:, None, 1])
                & (entries[None, :, 1] <= corridor[:, None, 3]))
        near[np.arange(len(act)), np.arange(len(act))] = False
        return near, cover

    # ---------------------------------------------------------------------------- geometry
    def materialise(self, occ: Occupancy, agents: IntArray) -> None:
        """Build the polygons of the footprints of ``agents`` in ``occ`` that have none yet."""
        todo = agents[occ.part0[agents] == None]  # noqa: E711 (element-wise on an object array)
        if not len(todo):
            return
        w = self.width[todo] / 2.0
        if len(todo) <= SMALL_BATCH:  # a few: plain Python beats array set-up
            self._materialise_few(occ, todo)
            return
        corners = box_corners(occ.pose[todo], self.length[todo], w * 2.0)
        pieces = np.empty(len(todo), dtype=object)
        current = occ.version[todo] == self.store.version[todo]  # made on the current path
        rect = np.zeros(len(todo), dtype=bool)
        quads = np.zeros((len(todo), 4, 2))
        if current.any():
            sel = np.flatnonzero(current)
            rows = todo[sel]
            ok, q = self.trim_rectangles(rows, occ.start[rows], occ.end[rows], w[sel])
            rect[sel[ok]] = True
            quads[sel[ok]] = q[ok]
        polys = np.asarray(shapely.polygons(np.concatenate([corners, quads[rect]])))
        boxes, rects = polys[: len(todo)], polys[len(todo):]
        pieces[rect] = rects
        curved = np.flatnonzero(~rect)
        if len(curved):
            xy = []
            for i in curved.tolist():
                path = occ.paths[int(todo[i])]
                assert path is not None
                _, piece_xy = path.trim_piece(float(occ.start[todo[i]]), float(occ.end[todo[i]]),
                                              float(w[i]))
                xy.append(piece_xy)
            pieces[curved] = shapely.buffer(lines(xy), w[curved], cap_style="flat")
        occ.part0[todo] = pieces
        occ.part1[todo] = boxes

    def _materialise_few(self, occ: Occupancy, todo: IntArray) -> None:
        """``_materialise`` for a few footprints, one at a time (same geometry)."""
        quads: list[FloatArray] = []
        curved: list[FloatArray] = []
        curved_w: list[float] = []
        plan: list[tuple[int, int]] = []  # (box index, piece index; < 0: curved)
        for k in todo.tolist():
            path = occ.paths[k]
            assert path is not None
            w = float(self.width[k]) / 2.0
            rect, xy = path.trim_piece(float(occ.start[k]), float(occ.end[k]), w)
            box_i = len(quads)
            x, y, h = occ.pose[k].tolist()
            c, sn = math.cos(h), math.sin(h)
            half_l = float(self.length[k]) / 2.0
            lx, ly, wx, wy = half_l * c, half_l * sn, -w * sn, w * c
            quads.append(np.array([[x + lx + wx, y + ly + wy], [x - lx + wx, y - ly + wy],
                                   [x - lx - wx, y - ly - wy], [x + lx - wx, y + ly - wy]]))
            if rect is not None:
                plan.append((box_i, len(quads)))
                quads.append(rect)
            else:
                plan.append((box_i, -1 - len(curved)))
                curved.append(xy)
                curved_w.append(w)
        polys = shapely.polygons(np.stack(quads))
        buffers = (shapely.buffer(lines(curved), np.array(curved_w), cap_style="flat")
                   if curved else [])
        for k, (box_i, piece_i) in zip(todo.tolist(), plan, strict=True):
            occ.part1[k] = polys[box_i]
            occ.part0[k] = polys[piece_i] if piece_i >= 0 else buffers[-1 - piece_i]

    def trim_rectangles(self, rows: IntArray, start: FloatArray, end: FloatArray,
                         radius: FloatArray) -> tuple[BoolArray, FloatArray]:
        """``trim_path`` pieces of the current paths as rectangles where they are straight:
        (straight mask, corners ``(n, 4, 2)``)."""
        pad = self.store
        front = pad.count(rows, start)
        n = pad.n_vertices[rows]
        tail = pad.count(rows, end, strict=True) - 1
        last_two, first_two = front >= n, tail < 0
        a = pad.poses(rows, start)[:, :2]
        b = pad.poses(rows, end)[:, :2]
        first = np.maximum(front - 1, 0)
        last = np.minimum(np.maximum(tail, front - 1), n - 2)
        a = np.where(last_two[:, None], pad.vertex(rows, n - 2),
                     np.where(first_two[:, None], pad.vertex(rows, np.zeros_like(n)), a))
        b = np.where(last_two[:, None], pad.vertex(rows, n - 1),
                     np.where(first_two[:, None], pad.vertex(rows, np.ones_like(n)), b))
        first = np.where(last_two, n - 2, np.where(first_two, 0, first))
        last = np.where(last_two, n - 2, np.where(first_two, 0, last))
        straight = ((pad.runs(rows, first) == pad.runs(rows, last))
                    & (np.hypot(b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]) > 0))
        return straight, rectangles(a, b, radius)

    def corridors(self, agents: IntArray, bounded: FloatArray) -> ObjArray:
        """Corridor polygons (flat-capped buffers of the paths ahead) of ``agents``."""
        pad = self.store
        front = pad.count(agents, bounded)
        n = pad.n_vertices[agents]
        w = self.width[agents] / 2.0
        at_end = front >= n
        a = np.where(at_end[:, None], pad.vertex(agents, n - 2),
                     pad.poses(agents, bounded)[:, :2])
        b = pad.vertex(agents, n - 1)
        first = np.where(at_end, n - 2, front - 1)
        straight = ((pad.runs(agents, first) == pad.runs(agents, n - 2))
                    & (np.hypot(b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]) > 0))
        out = np.empty(len(agents), dtype=object)
        if straight.any():
            out[straight] = shapely.polygons(rectangles(a[straight], b[straight], w[straight]))
        curved = np.flatnonzero(~straight)
        if len(curved):
            xy = [self.paths[int(agents[i])].to_go_piece(float(bounded[i]), float(w[i]))[1]
                  for i in curved.tolist()]
            out[curved] = shapely.buffer(lines(xy), w[curved], cap_style="flat")
        return out

    def footprint_bounds(self, occ: Occupancy, agents: IntArray, pose: FloatArray) -> None:
        """Bounding boxes of the footprints made in this update: the path piece (with bracketing
        vertices) buffered, and the box."""
        half_w = self.width[agents] / 2.0 * BUFFER_SLACK + 1e-6
        piece = self.store.bounds(agents, occ.start[agents], occ.end[agents])
        box = box_bounds(pose[agents], self.length[agents], self.width[agents])
        occ.bbox[agents] = cols(
            np.minimum(piece[:, 0] - half_w, box[:, 0]), np.minimum(piece[:, 1] - half_w, box[:, 1]),
            np.maximum(piece[:, 2] + half_w, box[:, 2]), np.maximum(piece[:, 3] + half_w, box[:, 3]),
        )

    # ------------------------------------------------------------------------------ updates
