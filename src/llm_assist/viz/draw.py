"""Static top-down drawing of maps, objects, the ego and paths with matplotlib (Agg, no GUI).

The functions draw onto a given ``Axes`` so they compose (a planner's proposals, a simulated
run, a metric overlay); ``plot_scenario`` puts them together for one scenario and writes a PNG.
matplotlib is imported lazily, inside the functions, and always with the Agg backend.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path as FsPath
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt
import shapely

from llm_assist.core.geometry import box_corners
from llm_assist.core.indices import AgentIndex, EgoIndex, ObjectType, TrafficLightStatus
from llm_assist.core.vehicle import PACIFICA, VehicleParameters
from llm_assist.world.map import Layer, Map
from llm_assist.world.scenario import Observation, Scenario, Tracks, TrafficLights

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

FloatArray = npt.NDArray[np.float64]

COLORS: dict[str, str] = {
    "drivable": "#d9d9d9",
    "walkway": "#efe6d2",
    "carpark": "#c9d7e8",
    "intersection": "#cfcfcf",
    "lane_edge": "#ffffff",
    "baseline": "#9a9a9a",
    "crosswalk": "#ffffff",
    "stop_line": "#b04040",
    "route": "#7fb3d5",
    "ego": "#1f5fbf",
    "expert": "#1f5fbf",
    "vehicle": "#e08a2c",
    "pedestrian": "#2a9d3a",
    "bicycle": "#8e44ad",
    "static": "#f2b705",
    "red": "#d62728",
    "yellow": "#e6b800",
    "green": "#2ca02c",
}
"""Colours by element (a colour-blind-safe-ish palette on a light background)."""

_TYPE_COLOR = {
    ObjectType.VEHICLE: COLORS["vehicle"],
    ObjectType.PEDESTRIAN: COLORS["pedestrian"],
    ObjectType.BICYCLE: COLORS["bicycle"],
}


_CLASS_NAMES = {
    ObjectType.VEHICLE: "vehicle",
    ObjectType.PEDESTRIAN: "pedestrian",
    ObjectType.BICYCLE: "bicycle",
}
SMALL_OBJECT_M = 1.5  # boxes under this size also get a marker: a 0.5 m cone is a speck
_ACTION_RADIUS_M = 20.0  # objects this close to the driven path are kept in the view


def object_class(object_type: int) -> str:
    """Legend name of an object type (cones, barriers and the like are ``static object``)."""
    try:
        return _CLASS_NAMES.get(ObjectType(int(object_type)), "static object")
    except ValueError:
        return "static object"


def object_legend_handles(types: npt.ArrayLike) -> list[Any]:
    """One legend patch per object class present in ``types`` (an ``ObjectType`` array)."""
    from matplotlib.patches import Patch

    present = {object_class(int(t)) for t in np.asarray(types).ravel()}
    colors = {object_class(int(t)): c for t, c in _TYPE_COLOR.items()}
    return [Patch(facecolor=colors.get(name, COLORS["static"]), edgecolor="#333333",
                  linewidth=0.5, label=name)
            for name in ("vehicle", "pedestrian", "bicycle", "static object") if name in present]


def add_scale_bar(ax: Axes, width_m: float) -> None:
    """A scale bar in the lower right, a round length near a fifth of the view ``width_m``."""
    from mpl_toolkits.axes_grid1.anchored_artists import AnchoredSizeBar

    length = next((x for x in (100.0, 50.0, 20.0, 10.0, 5.0) if x <= width_m / 5), 2.0)
    ax.add_artist(AnchoredSizeBar(ax.transData, length, f"{length:g} m", "lower right",
                                  pad=0.4, sep=3, frameon=True, size_vertical=width_m / 300,
                                  color="#222222", fontproperties={"size": 7}))


def _mpl() -> Any:
    import matplotlib

    if matplotlib.get_backend().lower() != "agg":
        matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _fill(ax: Axes, polys: Sequence[shapely.Polygon], **kw: Any) -> None:
    from matplotlib.collections import PolyCollection

    verts = [np.asarray(p.exterior.coords) for p in polys if not p.is_empty]
    if verts:
        ax.add_collection(PolyCollection(verts, **kw))


def _lines(ax: Axes, lines: Sequence[FloatArray], **kw: Any) -> None:
    from matplotlib.collections import LineCollection

    if lines:
        ax.add_collection(LineCollection([np.asarray(x) for x in lines], **kw))


def _in_bounds(poly: shapely.Geometry, box: shapely.Polygon | None) -> bool:
    return box is None or bool(poly.intersects(box))


def draw_map(
    ax: Axes,
    m: Map,
    bounds: tuple[float, float, float, float] | None = None,
    *,
    route_roadblock_ids: Sequence[str] = (),
    traffic_lights: dict[str, TrafficLightStatus] | None = None,
    baselines: bool = True,
) -> None:
    """Draw the map: drivable area, walkways, car parks, lane edges, baselines, crosswalks,
    stop lines, route roadblocks (highlighted) and traffic-light states (connector baselines).

    Args:
        ax: Target axes.
        m: The map.
        bounds: ``(minx, miny, maxx, maxy)`` to restrict drawing to (and set the view), or None.
        route_roadblock_ids: Roadblocks to highlight.
        traffic_lights: Status per connector id to colour.
        baselines: Draw lane baselines.
    """
    box = shapely.box(*bounds) if bounds is not None else None

    def areas(layer: Layer) -> list[shapely.Polygon]:
        return [a.polygon for a in m.areas.get(layer, {}).values() if _in_bounds(a.polygon, box)]

    _fill(ax, areas(Layer.WALKWAY), facecolor=COLORS["walkway"], edgecolor="none", zorder=0)
    _fill(ax, areas(Layer.ROAD_SEGMENT) + areas(Layer.GENERIC_DRIVABLE_AREA),
          facecolor=COLORS["drivable"], edgecolor="none", zorder=1)
    _fill(ax, areas(Layer.INTERSECTION), facecolor=COLORS["intersection"], edgecolor="none",
          zorder=1)
    _fill(ax, areas(Layer.CARPARK_AREA), facecolor=COLORS["carpark"], edgecolor="#8fa9c8",
          linewidth=0.6, zorder=1.5)
    route = [m.roadblocks[r].polygon for r in route_roadblock_ids if r in m.roadblocks]
    _fill(ax, route, facecolor=COLORS["route"], edgecolor="none", alpha=0.35, zorder=2)
    lanes = [v for v in m.lanes.values() if _in_bounds(v.polygon, box)]
    edges = [b.xy for v in lanes if not v.is_connector for b in (v.left_boundary, v.right_boundary)]
    _lines(ax, edges, colors=COLORS["lane_edge"], linewidths=0.8, zorder=3)
    if baselines:
        _lines(ax, [v.baseline.xy for v in lanes if not v.is_connector],
               colors=COLORS["baseline"], linewidths=0.5, linestyles="dashed", zorder=3)
        _lines(ax, [v.baseline.xy for v in lanes if v.is_connector], colors=COLORS["baseline"],
               linewidths=0.4, linestyles="dotted", zorder=3)
    _fill(ax, areas(Layer.CROSSWALK), facecolor="none", edgecolor=COLORS["crosswalk"],
          hatch="////", linewidth=0.8, zorder=3.5)
    _fill(ax, areas(Layer.STOP_LINE), facecolor=COLORS["stop_line"], edgecolor="none",
          alpha=0.6, zorder=3.5)
    if traffic_lights:
        color = {TrafficLightStatus.RED: COLORS["red"], TrafficLightStatus.YELLOW: COLORS["yellow"],
                 TrafficLightStatus.GREEN: COLORS["green"]}
        for cid, st in traffic_lights.items():
            if cid in m.lanes and st in color:
                xy = m.lanes[cid].baseline.xy
                ax.plot(xy[:, 0], xy[:, 1], color=color[st], linewidth=1.6, alpha=0.8, zorder=4)
    if bounds is not None:
        ax.set_xlim(bounds[0], bounds[2])
        ax.set_ylim(bounds[1], bounds[3])
    else:
        ax.autoscale_view()
    ax.set_aspect("equal")


def draw_objects(ax: Axes, objects: Observation | tuple[Tracks, int], *,
                 labels: bool = False, velocity: bool = True) -> None:
    """Draw tracked objects: boxes coloured by type, a heading tick, optional velocity arrows.

    Args:
        ax: Target axes.
        objects: An ``Observation``, or ``(tracks, time index)``.
        labels: Write each token next to its box.
        velocity: Draw velocity arrows (1 s of travel) for moving agents.
    """
    obs = objects if isinstance(objects, Observation) else objects[0].observation(objects[1])
    if not len(obs):
        return
    st = obs.states
    corners = box_corners(st[:, :3], st[:, AgentIndex.LENGTH], st[:, AgentIndex.WIDTH])
    from matplotlib.collections import PolyCollection

    colors = [_TYPE_COLOR.get(ObjectType(int(t)), COLORS["static"]) for t in obs.types]
    ax.add_collection(PolyCollection(list(corners), facecolors=colors, edgecolors="#333333",
                                     linewidths=0.5, zorder=6))
    front = 0.5 * (corners[:, 0] + corners[:, 3])
    _lines(ax, [np.array([c, f]) for c, f in zip(st[:, :2], front, strict=True)],
           colors="#333333", linewidths=0.5, zorder=6.5)
    small = np.maximum(st[:, AgentIndex.LENGTH], st[:, AgentIndex.WIDTH]) < SMALL_OBJECT_M
    if small.any():  # visible at any zoom: a marker of fixed size on top of the true box
        ax.scatter(st[small, 0], st[small, 1], s=16, marker="^",
                   c=[c for c, k in zip(colors, small, strict=True) if k],
                   edgecolors="#333333", linewidths=0.5, zorder=6.4)
    if velocity:
        v = st[:, [AgentIndex.VELOCITY_X, AgentIndex.VELOCITY_Y]]
        moving = np.hypot(v[:, 0], v[:, 1]) > 0.3
        if moving.any():
            ax.quiver(st[moving, 0], st[moving, 1], v[moving, 0], v[moving, 1], angles="xy",
                      scale_units="xy", scale=1.0, width=0.002, color="#555555", zorder=6.6)
    if labels:
        for tok, (x, y) in zip(obs.tokens, st[:, :2], strict=True):
            ax.text(x, y, tok, fontsize=4, zorder=7)


def draw_ego(ax: Axes, state: FloatArray, vehicle: VehicleParameters = PACIFICA, *,
             color: str = COLORS["ego"], alpha: float = 1.0, label: str | None = "ego") -> None:
    """Draw the ego box from a rear-axle state (``EgoIndex`` row or an (x, y, heading) pose)."""
    pose = np.asarray(state, dtype=np.float64)[:3]
    centre = vehicle.rear_axle_to_center(pose)
    corners = box_corners(centre, vehicle.length_m, vehicle.width_m)
    from matplotlib.patches import Polygon as MplPolygon

    ax.add_patch(MplPolygon(corners, closed=True, facecolor=color, edgecolor="#0b2a5c",
                            linewidth=0.8, alpha=alpha, zorder=8, label=label))
    front = 0.5 * (corners[0] + corners[3])
    ax.plot([centre[0], front[0]], [centre[1], front[1]], color="white", linewidth=0.8, zorder=8.5)


def draw_path(ax: Axes, xy: npt.ArrayLike, *, color: str = COLORS["expert"], label: str | None = None,
              linewidth: float = 1.2, linestyle: str = "-", alpha: float = 0.9) -> None:
    """Draw a polyline ``(N, 2)`` (a path, a trajectory's positions)."""
    p = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    if len(p):
        ax.plot(p[:, 0], p[:, 1], color=color, linewidth=linewidth, linestyle=linestyle,
                alpha=alpha, zorder=7, label=label)


def scenario_bounds(scenario: Scenario, margin_m: float = 25.0, min_size_m: float = 70.0,
                    max_aspect: float = 2.5, extra_xy: npt.ArrayLike | None = None
                    ) -> tuple[float, float, float, float]:
    """A view around the expert's driven path and the points ``extra_xy`` (at least
    ``min_size_m`` on each side, at most ``max_aspect`` times wider than high or vice versa)."""
    xy = scenario.ego_states[:, :2]
    if extra_xy is not None:
        xy = np.vstack([xy, np.asarray(extra_xy, dtype=np.float64).reshape(-1, 2)])
    lo, hi = xy.min(0) - margin_m, xy.max(0) + margin_m
    centre = 0.5 * (lo + hi)
    size = np.maximum(hi - lo, min_size_m)
    size = np.maximum(size, size.max() / max_aspect)
    return (float(centre[0] - size[0] / 2), float(centre[1] - size[1] / 2),
            float(centre[0] + size[0] / 2), float(centre[1] + size[1] / 2))


def plot_scenario(
    scenario: Scenario,
    out_path: str | FsPath | None = None,
    iteration: int = 0,
    *,
    bounds: tuple[float, float, float, float] | None = None,
    labels: bool = False,
    dpi: int = 150,
) -> Figure:
    """Draw one scenario at an iteration: map, route, lights, objects, the ego and its expert
    path (the history part dashed), with a title; write it to ``out_path`` if given.

    Args:
        scenario: The scenario.
        out_path: PNG (or any matplotlib format) to write, or None to only return the figure.
        iteration: Which iteration's objects, lights and ego pose to show.
        bounds: View ``(minx, miny, maxx, maxy)``; default: around the expert path.
        labels: Write object tokens.
        dpi: Resolution of the written file.

    Returns:
        The figure (closed after writing when ``out_path`` is given).
    """
    plt = _mpl()
    k = scenario.index(iteration)
    obs = scenario.tracks.observation(k)
    if bounds is None:  # crop to the action: the driven path and the objects close to it
        path = scenario.ego_states[scenario.num_history:, :2]
        near = [xy for xy in obs.states[:, :2]
                if np.min(np.hypot(*(path - xy).T)) < _ACTION_RADIUS_M] if len(obs) else []
        bounds = scenario_bounds(scenario, margin_m=12.0, min_size_m=40.0, max_aspect=5.0,
                                 extra_xy=np.array(near).reshape(-1, 2))
    view = bounds
    aspect = (view[2] - view[0]) / max(view[3] - view[1], 1e-6)
    width_in = 9.0 if aspect >= 1 else max(9.0 * aspect, 4.5)
    height_in = max(min(width_in / aspect, 9.0), 3.5)
    fig, ax = plt.subplots(figsize=(width_in, height_in + 0.8))
    lights = scenario.traffic_lights.at(k) if isinstance(scenario.traffic_lights, TrafficLights) else {}
    draw_map(ax, scenario.map, view, route_roadblock_ids=scenario.route_roadblock_ids,
             traffic_lights=lights)
    draw_objects(ax, (scenario.tracks, k), labels=labels)
    ego = scenario.ego_states
    draw_path(ax, ego[: scenario.num_history + 1, :2], linestyle="--", alpha=0.6)
    draw_path(ax, ego[scenario.num_history:, :2], label="expert path")
    draw_ego(ax, ego[k])
    goal = scenario.mission_goal
    ax.plot(goal[0], goal[1], marker="*", color=COLORS["ego"], markersize=10, zorder=9,
            label="mission goal")
    v = ego[k, EgoIndex.VELOCITY_X]
    ax.set_title(f"{scenario.scenario_type}\n{scenario.token}  t={iteration * scenario.dt_s:.1f} s"
                 f"  v={v:.1f} m/s", fontsize=9)
    desc = scenario.metadata.get("description")
    if isinstance(desc, str):
        ax.text(0.01, 0.01, desc, transform=ax.transAxes, fontsize=7, va="bottom",
                bbox={"facecolor": "white", "alpha": 0.7, "edgecolor": "none"})
    handles, _ = ax.get_legend_handles_labels()
    ax.legend(handles=handles + object_legend_handles(obs.types), loc="upper left",
              bbox_to_anchor=(1.01, 1.0), fontsize=7, framealpha=0.9)  # beside, not over, the scene
    add_scale_bar(ax, view[2] - view[0])
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.tick_params(labelsize=7)
    if out_path is not None:
        out = FsPath(out_path)
        out.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(out, dpi=dpi, bbox_inches="tight")
        plt.close(fig)
    return fig
