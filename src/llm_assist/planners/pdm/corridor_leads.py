"""Lead candidates of PDM-Closed's proposals: what lies in each path's driving corridor.

The corridor of a path is its stretch ahead of the ego for 8 s at the highest target speed,
buffered by half the ego width with square caps (reference ``proposal/pdm_generator.py``,
leading-agent search). At each lead-search step the objects whose boxes meet it, and the red
lights inside it, are the candidates; :class:`~llm_assist.planners.pdm.proposals.
ProposalGenerator` picks the nearest one ahead of each proposal. Candidates are cached per
(path, step) and computed for all lead-search steps of a horizon in one batch.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import numpy.typing as npt
import shapely

from llm_assist.core.jit import compiled_enabled
from llm_assist.planners.pdm.config import IDMConfig, PDMQuirks, SamplingConfig
from llm_assist.planners.pdm.kernels.corridor import corridor_hits, pack_candidates
from llm_assist.planners.pdm.observation import Forecast
from llm_assist.planners.pdm.paths import PDMPath

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]

__all__ = ["CorridorLeads", "PathLeads", "StepLeads"]


@dataclass(eq=False)
class PathLeads:
    """Lead candidates of one path at one step (boxes first, then red lights)."""

    box_idx: IntArray  # (C,) index into the forecast boxes, -1 for red lights
    red_idx: IntArray  # (C,) index into the red lights, -1 for boxes (may be empty: no lights)
    progress: FloatArray  # (C,) projection of the candidate's centroid on the path
    _lists: tuple[list[float], list[int]] | None = None

    def lists(self) -> tuple[list[float], list[int]]:
        """``(progress, box_idx)`` as Python lists (cached)."""
        if self._lists is None:
            self._lists = (self.progress.tolist(), self.box_idx.tolist())
        return self._lists


@dataclass(eq=False)
class StepLeads:
    """Candidates of several paths at one step, padded to a common width ``C``."""

    box_idx: IntArray  # (P, C), -1 for red lights and padding
    red_idx: IntArray  # (P, C), -1 for boxes and padding
    progress: FloatArray  # (P, C), -inf for padding (never ahead)


class CorridorLeads:
    """Corridors of the paths of one planning step and their lead candidates (cached)."""

    def __init__(
        self,
        paths: tuple[PDMPath, ...],
        start_progress: FloatArray,
        forecast: Forecast,
        ignored: set[str] | frozenset[str],
        max_target_mps: float,
        half_width_m: float,
        sampling: SamplingConfig,
        idm_cfg: IDMConfig,
        quirks: PDMQuirks,
    ) -> None:
        """Set up the step.

        Args:
            paths: Lateral paths, the centerline first.
            start_progress: ``(P,)`` the ego's projection onto each path [m].
            forecast: Objects and red lights.
            ignored: Tokens that cannot be leads (collided ids).
            max_target_mps: Highest free-road speed of the proposals (the corridor's reach).
            half_width_m: Half the ego width (the corridor's buffer).
            sampling: Time grid.
            idm_cfg: IDM constants (the lead-search rate).
            quirks: Reference quirks.
        """
        self.paths = paths
        self.forecast = forecast
        self.sampling = sampling
        self.idm_cfg = idm_cfg
        self.quirks = quirks
        self._x0 = start_progress
        self._max_target = max_target_mps
        self._half_width = half_width_m
        self._box_ok = np.fromiter((t not in ignored for t in forecast.tokens), bool,
                                   forecast.num_boxes)
        self._red_ok = np.fromiter((t not in ignored for t in forecast.red_light_tokens), bool,
                                   len(forecast.red_light_tokens))
        self._corridors: dict[int, tuple[shapely.Polygon, float, float]] = {}
        self._candidates: dict[tuple[int, int], PathLeads] = {}
        self._step_cache: dict[tuple[int, tuple[int, ...]], StepLeads] = {}
        self._lines: dict[int, tuple[FloatArray, FloatArray, float, float]] = {}
        self._reds: dict[int, tuple[IntArray, FloatArray]] = {}

    @cached_property
    def sample_times(self) -> FloatArray:
        """``(T + 1,)`` forecast time [s] of every step of the output horizon."""
        return self.forecast.sample_time_s(np.arange(self.sampling.trajectory_num_poses + 1))

    def corridor(self, p: int) -> tuple[shapely.Polygon, float, float]:
        """Path ``p``'s driving corridor and the progress range of its line's vertices."""
        if p not in self._corridors:
            path = self.paths[p]
            x0 = float(self._x0[p])
            reach = self._max_target * self.sampling.trajectory_num_poses * self.sampling.dt_s
            line = path.substring(x0, x0 + reach)
            corridor = line.buffer(self._half_width, cap_style="square")
            shapely.prepare(corridor)
            a, b = np.clip([x0, x0 + reach], 0.0, path.length)
            inside = path.progress[(path.progress >= a) & (path.progress <= b)]
            s_lo, s_hi = (float(inside[0]), float(inside[-1])) if len(inside) > 1 else (0.0, -1.0)
            self._corridors[p] = (corridor, s_lo, s_hi)
        return self._corridors[p]

    def candidates(self, p: int, t: int) -> PathLeads:
        """Objects in path ``p``'s corridor at step ``t``, with their projected progress.

        Candidates of all lead-search steps of a horizon are computed in one batch.
        """
        key = (p, t)
        if key not in self._candidates:
            props = self.sampling.proposal_num_poses
            rate = self.idm_cfg.leading_agent_update_rate
            first = not self.quirks.first_step_lead_zero
            if t <= props:
                times = [s for s in range(1, props + 1) if s % rate == 0 or (s == 1 and first)]
            else:
                times = [s for s in range(props + 1, self.sampling.trajectory_num_poses + 1)
                         if s % rate == 0]
            self._compute(p, [s for s in times if (p, s) not in self._candidates])
        return self._candidates[key]

    def step_candidates(self, t: int, paths: tuple[int, ...]) -> StepLeads:
        """Candidates of ``paths`` at step ``t``, padded to a common width (cached)."""
        key = (t, paths)
        if key in self._step_cache:
            return self._step_cache[key]
        per = [self.candidates(p, t) for p in paths]
        width = max((len(c.progress) for c in per), default=0)
        box = np.full((len(per), width), -1, np.intp)
        red = np.full((len(per), width), -1, np.intp)
        prog = np.full((len(per), width), -np.inf)
        for i, c in enumerate(per):
            k = len(c.progress)
            box[i, :k], prog[i, :k] = c.box_idx, c.progress
            if len(c.red_idx):
                red[i, :k] = c.red_idx
        out = StepLeads(box, red, prog)
        self._step_cache[key] = out
        return out

    def tables(self, paths: Sequence[int], times: Sequence[int]
               ) -> tuple[IntArray, IntArray, FloatArray]:
        """Candidates of ``paths`` at ``times`` as ``(S, P, C)`` tables for the rollout kernel.

        Box index (-1 for red lights and padding), red-light index (-1 for boxes and padding)
        and progress (-inf for padding); row ``(s, p)`` holds :meth:`candidates` ``(paths[p],
        times[s])`` (not cached: each horizon asks once).
        """
        tt = np.asarray(times, np.intp)
        per = [(*self._box_hits(p, tt), *self._red_hits(p)) for p in paths]
        bounds = np.stack([b for _, _, b, _, _ in per])
        reds = np.array([len(r) for *_, r, _ in per], np.intp)
        width = int(np.max(np.max(np.diff(bounds, axis=1), axis=1, initial=0) + reds))
        red_start = np.concatenate([[0], np.cumsum(reds)]).astype(np.intp)
        return pack_candidates(np.concatenate([i for i, *_ in per]),
                               np.concatenate([g for _, g, *_ in per]), bounds,
                               np.concatenate([r for *_, r, _ in per]),
                               np.concatenate([g for *_, g in per]), red_start, width)

    def _compute(self, p: int, times: Sequence[int]) -> None:
        """Corridor hits of path ``p`` at the given steps (see :meth:`_box_hits`)."""
        tt = np.asarray(times, np.intp)
        box_ids, box_prog, bounds = self._box_hits(p, tt)
        red, red_prog = self._red_hits(p)
        red_box = np.full(len(red), -1, np.intp)
        no_box = np.zeros(0, np.intp)
        for row, step in enumerate(tt.tolist()):
            lo, hi = bounds[row], bounds[row + 1]
            if len(red):
                leads = PathLeads(np.concatenate([box_ids[lo:hi], red_box]),
                                  np.concatenate([np.full(hi - lo, -1, np.intp), red]),
                                  np.concatenate([box_prog[lo:hi], red_prog]))
            else:
                leads = PathLeads(box_ids[lo:hi], no_box, box_prog[lo:hi])
            self._candidates[(p, step)] = leads

    def _red_hits(self, p: int) -> tuple[IntArray, FloatArray]:
        """Red lights in path ``p``'s corridor and their progress (static: one test per path)."""
        if p not in self._reds:
            fc = self.forecast
            path = self.paths[p]
            red = np.flatnonzero(self._red_ok)
            if len(red):
                red = red[shapely.intersects(self.corridor(p)[0], fc.red_light_polygons[red])]
            red_prog = (path.project(shapely.get_coordinates(
                shapely.centroid(fc.red_light_polygons[red]))) if len(red) else np.zeros(0))
            self._reds[p] = (red, red_prog)
        return self._reds[p]

    def _box_hits(self, p: int, tt: IntArray) -> tuple[IntArray, FloatArray, IntArray]:
        """Boxes meeting path ``p``'s corridor at steps ``tt``: ids and progress in step-major
        order, and each step's slice bounds ``(T + 1,)``.

        A box certainly intersects the corridor when its centre lies well inside it and
        certainly misses it when its bounding circle is farther than the corridor's reach; the
        numpy path tests the boxes in between with shapely against the corridor polygon, the
        compiled path first decides what it can from the box's distance to the corridor line.
        """
        path = self.paths[p]
        if compiled_enabled() and len(path.progress) > 1:
            return self._hits_compiled(p, tt)
        corridor, s_lo, s_hi = self.corridor(p)
        return self._hits(path, corridor, s_lo, s_hi, tt)

    def _hits(self, path: PDMPath, corridor: shapely.Polygon, s_lo: float, s_hi: float,
              tt: IntArray) -> tuple[IntArray, FloatArray, IntArray]:
        """Boxes meeting the corridor at steps ``tt``: ids and progress in step-major order, and
        each step's slice bounds ``(T + 1,)`` (the numpy reference of :meth:`_hits_compiled`)."""
        fc = self.forecast
        cminx, cminy, cmaxx, cmaxy = corridor.bounds
        half_w = self._half_width
        boxes = np.flatnonzero(self._box_ok)
        t_s = fc.sample_time_s(tt)
        if len(boxes) and len(tt):
            # Prefilter by the bounding box swept over the horizon.
            lo = fc.corners[boxes].min(1)
            hi = fc.corners[boxes].max(1)
            sweep = fc.dxy[boxes] * t_s.max()
            lo += np.minimum(sweep, 0.0)
            hi += np.maximum(sweep, 0.0)
            swept = ((lo[:, 0] <= cmaxx) & (hi[:, 0] >= cminx)
                     & (lo[:, 1] <= cmaxy) & (hi[:, 1] >= cminy))
            boxes = boxes[swept]
        hits = np.zeros((len(tt), len(boxes)), bool)
        prog = np.zeros((len(tt), len(boxes)))
        if len(boxes) and len(tt):
            centers = fc.centers[boxes][None] + t_s[:, None, None] * fc.dxy[boxes][None]
            prog, dist = path.project_with_distance(centers)
            radius = fc.radii[boxes][None, :]
            # The corridor polygon contains every point within cos(pi/64) * half width of its
            # line (GEOS approximates round joins by 16 chords a quadrant) and lies within
            # sqrt(2) * half width of it (square caps).
            sure_in = (dist < 0.998 * half_w) & (prog > s_lo) & (prog < s_hi)
            sure_out = dist > np.sqrt(2.0) * half_w + radius + 1e-6
            hits = sure_in
            unsure = np.nonzero(~sure_in & ~sure_out)
            if len(unsure[0]):
                ti, bi = unsure
                corners = fc.corners[boxes[bi]] + t_s[ti][:, None, None] * fc.dxy[boxes[bi]][
                    :, None, :]
                hits = hits.copy()
                hits[ti, bi] = shapely.intersects(corridor, shapely.polygons(corners))
        tt_hit, bb_hit = np.nonzero(hits)
        bounds = np.searchsorted(tt_hit, np.arange(len(tt) + 1))
        return boxes[bb_hit], prog[tt_hit, bb_hit], bounds

    def _line(self, p: int) -> tuple[FloatArray, FloatArray, float, float]:
        """Path ``p``'s corridor line as GEOS buffers it (``(L, 2)``; empty where the corridor
        is built from shapely's substring, whose polygon bounds come second, else zeros) and
        the progress range of the line's vertices (the same as :meth:`corridor`'s)."""
        if p not in self._lines:
            path = self.paths[p]
            x0 = float(self._x0[p])
            reach = self._max_target * self.sampling.trajectory_num_poses * self.sampling.dt_s
            a = min(max(x0, 0.0), path.length)
            b = min(max(x0 + reach, 0.0), path.length)
            i0 = int(np.searchsorted(path.progress, a, "left"))
            i1 = int(np.searchsorted(path.progress, b, "right"))
            if i1 - i0 > 1:  # path.substring's vertices: progress in [a, b]
                self._lines[p] = (np.ascontiguousarray(path.poses[i0:i1, :2]), np.zeros(4),
                                  float(path.progress[i0]), float(path.progress[i1 - 1]))
            else:
                corridor, s_lo, s_hi = self.corridor(p)
                self._lines[p] = (np.zeros((0, 2)), np.asarray(corridor.bounds, np.float64),
                                  s_lo, s_hi)
        return self._lines[p]

    def _hits_compiled(self, p: int, tt: IntArray) -> tuple[IntArray, FloatArray, IntArray]:
        """:meth:`_hits` with the pair loop compiled; the boxes the kernel leaves open go to
        shapely (the corridor polygon is built only for them)."""
        fc = self.forecast
        line, bounds, s_lo, s_hi = self._line(p)
        rows, ids, prog, unsure, corners = corridor_hits(
            np.flatnonzero(self._box_ok), fc.corners, fc.centers, fc.dxy, fc.radii,
            self.sample_times[tt], bounds, self._half_width, s_lo, s_hi, line,
            *self.paths[p].grid_tables())
        if len(corners):
            keep = ~unsure
            keep[unsure] = shapely.intersects(self.corridor(p)[0], shapely.polygons(corners))
            rows, ids, prog = rows[keep], ids[keep], prog[keep]
        return ids, prog, np.searchsorted(rows, np.arange(len(tt) + 1))
