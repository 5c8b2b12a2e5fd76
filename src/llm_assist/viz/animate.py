"""Animated replay of a simulation run: map, traffic lights, other road users, the ego box, its
planned trajectory, its driven and the expert's path, and the time.

GIFs are written with matplotlib's pillow writer (always available); MP4 needs ``ffmpeg`` on the
``PATH`` and fails with a clear ``AnimationError`` otherwise. The static layers come from
``viz.draw``; only the moving parts are redrawn per frame.
"""

from __future__ import annotations

import shutil
from pathlib import Path as FsPath
from typing import Any

import numpy as np
import numpy.typing as npt

from llm_assist.core.geometry import box_corners
from llm_assist.core.indices import AgentIndex, EgoIndex, ObjectType, TrafficLightStatus
from llm_assist.sim.history import SimulationHistory
from llm_assist.viz.draw import (
    COLORS,
    SMALL_OBJECT_M,
    add_scale_bar,
    draw_map,
    draw_path,
    object_legend_handles,
)
from llm_assist.world.scenario import Scenario

FloatArray = npt.NDArray[np.float64]

FORMATS = (".gif", ".mp4")

_TYPE_COLOR = {
    ObjectType.VEHICLE: COLORS["vehicle"],
    ObjectType.PEDESTRIAN: COLORS["pedestrian"],
    ObjectType.BICYCLE: COLORS["bicycle"],
}
_LIGHT_COLOR = {
    TrafficLightStatus.RED: COLORS["red"],
    TrafficLightStatus.YELLOW: COLORS["yellow"],
    TrafficLightStatus.GREEN: COLORS["green"],
}


class AnimationError(RuntimeError):
    """The animation cannot be written (unknown format, missing ffmpeg, empty history)."""


def history_bounds(history: SimulationHistory, scenario: Scenario, margin_m: float = 25.0,
                   min_size_m: float = 60.0) -> tuple[float, float, float, float]:
    """A fixed view around the ego's driven path and the expert's path."""
    xy = np.vstack([history.ego_states[:, :2], scenario.expert_iterations[:, :2]])
    lo, hi = xy.min(0) - margin_m, xy.max(0) + margin_m
    centre = 0.5 * (lo + hi)
    size = np.maximum(hi - lo, min_size_m)
    return (float(centre[0] - size[0] / 2), float(centre[1] - size[1] / 2),
            float(centre[0] + size[0] / 2), float(centre[1] + size[1] / 2))


def _writer(path: FsPath, fps: int) -> Any:
    from matplotlib import animation

    suffix = path.suffix.lower()
    if suffix == ".gif":
        return animation.PillowWriter(fps=fps)
    if suffix == ".mp4":
        if shutil.which("ffmpeg") is None:
            raise AnimationError("writing .mp4 needs ffmpeg on the PATH (not found); "
                                 "install ffmpeg or write a .gif instead")
        return animation.FFMpegWriter(fps=fps)
    raise AnimationError(f"unsupported animation format {path.suffix!r}; use one of "
                         f"{', '.join(FORMATS)}")


def animate_history(
    history: SimulationHistory,
    scenario: Scenario,
    path: str | FsPath,
    *,
    fps: int = 10,
    step: int = 1,
    dpi: int = 100,
    follow_m: float | None = None,
    labels: bool = False,
) -> FsPath:
    """Write an animation of a run.

    Args:
        history: The run.
        scenario: The scenario it ran on (map, expert, vehicle).
        path: Output file, ``.gif`` or ``.mp4``.
        fps: Frames per second (10 = real time at step 1).
        step: Draw every ``step``-th sample.
        dpi: Resolution.
        follow_m: If given, a view of this half-size that follows the ego; else a fixed view.
        labels: Write object tokens next to their boxes.

    Returns:
        The written path.

    Raises:
        AnimationError: unsupported format, missing ffmpeg for MP4, or an empty history.
    """
    out = FsPath(path)
    if history.num_samples == 0:
        raise AnimationError(f"history of {history.scenario_token!r} has no samples to animate")
    if fps < 1 or step < 1:
        raise AnimationError("fps and step must be >= 1")
    writer = _writer(out, fps)  # fail early, before drawing
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt
    from matplotlib import animation
    from matplotlib.collections import LineCollection, PolyCollection
    from matplotlib.patches import Polygon as MplPolygon

    vehicle = scenario.vehicle
    view = history_bounds(history, scenario)
    aspect = (view[2] - view[0]) / max(view[3] - view[1], 1e-6)
    if follow_m is not None:
        aspect = 1.0
    width_in = 8.0
    height_in = float(np.clip(width_in / aspect, 3.5, 8.0))
    fig, ax = plt.subplots(figsize=(width_in, height_in))
    fig.subplots_adjust(left=0.02, right=0.98, bottom=0.02, top=0.92)
    draw_map(ax, scenario.map, None if follow_m is not None else view,
             route_roadblock_ids=scenario.route_roadblock_ids)
    draw_path(ax, scenario.expert_iterations[:, :2], label="expert", alpha=0.5, linestyle="--")
    ax.set_xticks([])
    ax.set_yticks([])

    # Traffic-light connectors, recoloured per frame.
    tl_ids = [c for c in history.traffic_lights.connector_ids if c in scenario.map.lanes]
    tl_lines = LineCollection([scenario.map.lanes[c].baseline.xy for c in tl_ids],
                              linewidths=2.0, alpha=0.85, zorder=4)
    ax.add_collection(tl_lines)
    objects = PolyCollection([], edgecolors="#333333", linewidths=0.5, zorder=6)
    ax.add_collection(objects)
    markers = ax.scatter(np.zeros(0), np.zeros(0), s=16, marker="^", edgecolors="#333333",
                         linewidths=0.5, zorder=6.4)  # small objects (cones) stay visible
    ego_patch = MplPolygon(np.zeros((4, 2)), closed=True, facecolor=COLORS["ego"],
                           edgecolor="#0b2a5c", linewidth=0.8, zorder=8)
    ax.add_patch(ego_patch)
    (driven,) = ax.plot([], [], color=COLORS["ego"], linewidth=1.4, zorder=7, label="driven")
    (planned,) = ax.plot([], [], color="#c2185b", linewidth=1.2, zorder=7.5, label="planned")
    texts: list[Any] = []
    # LLM-Assist runs: the LLM's reasoning beside the scene at the steps where it was called.
    from llm_assist.planners.assist.reasoning_log import reasoning_panel

    panel = reasoning_panel(history)
    reason_txt = None
    if any(panel):
        fig.set_size_inches(width_in + 4.0, height_in)
        fig.subplots_adjust(right=0.64)
        side = fig.add_axes((0.66, 0.04, 0.33, 0.88))
        side.axis("off")
        side.set_title("LLM reasoning", fontsize=8, loc="left")
        reason_txt = side.text(0.0, 1.0, "", va="top", ha="left", family="monospace",
                               fontsize=6, wrap=True, transform=side.transAxes)
    title = ax.set_title("", fontsize=9, loc="left")
    seen = np.concatenate([history.observation(i).types
                           for i in range(0, history.num_samples, step)])
    handles, _ = ax.get_legend_handles_labels()
    ax.legend(handles=handles + object_legend_handles(seen), loc="upper right", fontsize=7,
              framealpha=0.8)
    add_scale_bar(ax, 2.0 * follow_m if follow_m is not None else view[2] - view[0])
    h = history
    t0 = int(h.time_us[0])
    frames = list(range(0, h.num_samples, step))
    tl_status = h.traffic_lights.status
    tl_cols = [h.traffic_lights.connector_ids.index(c) for c in tl_ids]

    def draw(i: int) -> list[Any]:
        ego = h.ego_states[i]
        centre = vehicle.rear_axle_to_center(ego[:3])
        ego_patch.set_xy(box_corners(centre, vehicle.length_m, vehicle.width_m))
        driven.set_data(h.ego_states[: i + 1, 0], h.ego_states[: i + 1, 1])
        traj = h.trajectories[i]
        planned.set_data(traj[:, EgoIndex.X], traj[:, EgoIndex.Y])
        obs = h.observation(i)
        st = obs.states
        if len(obs):
            corners = box_corners(st[:, :3], st[:, AgentIndex.LENGTH], st[:, AgentIndex.WIDTH])
            colors = [_TYPE_COLOR.get(ObjectType(int(t)), COLORS["static"]) for t in obs.types]
            objects.set_verts(list(corners))
            objects.set_facecolor(colors)
            small = np.maximum(st[:, AgentIndex.LENGTH], st[:, AgentIndex.WIDTH]) < SMALL_OBJECT_M
            markers.set_offsets(st[small, :2])
            markers.set_facecolor([c for c, k in zip(colors, small, strict=True) if k])
        else:
            objects.set_verts([])
            markers.set_offsets(np.zeros((0, 2)))
        for tx in texts:
            tx.remove()
        texts.clear()
        if labels:
            for tok, (x, y) in zip(obs.tokens, st[:, :2], strict=True):
                texts.append(ax.text(x, y, tok, fontsize=4, zorder=9))
        if tl_ids:
            row = tl_status[i, tl_cols]
            tl_lines.set_color([_LIGHT_COLOR.get(TrafficLightStatus(int(v)), "#00000000")
                                 for v in row])
        if follow_m is not None:
            ax.set_xlim(centre[0] - follow_m, centre[0] + follow_m)
            ax.set_ylim(centre[1] - follow_m, centre[1] + follow_m)
        speed = float(np.hypot(ego[EgoIndex.VELOCITY_X], ego[EgoIndex.VELOCITY_Y]))
        err = f"  |  stopped: {h.error}" if h.error and i == h.num_samples - 1 else ""
        title.set_text(f"{h.scenario_token}  ·  {h.planner_name} ({h.mode})  ·  "
                       f"t = {(int(h.time_us[i]) - t0) / 1e6:5.1f} s  ·  {speed:4.1f} m/s{err}")
        if reason_txt is not None:
            reason_txt.set_text(panel[i] if i < len(panel) and panel[i] else "")
        return [ego_patch, driven, planned, objects, markers, tl_lines, title, *texts]

    anim = animation.FuncAnimation(fig, draw, frames=frames, blit=False)
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        anim.save(str(out), writer=writer, dpi=dpi)
    finally:
        plt.close(fig)
    return out
