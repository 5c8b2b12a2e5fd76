"""Scene to text: the LLM's view of the world, in the format of the paper's prompt listings.

**Frame.** The ego's rear axle at the current time t is the origin (0, 0). With the default
``frame="translated"`` the axes stay parallel to the map's, as in the paper's example (the
ego's heading at t is its map heading, e.g. -0.68). ``frame="ego_aligned"`` also rotates so the
ego faces +x (heading 0 at t). Headings are in radians in (-pi, pi], 0 along +x, pi/2 along +y,
exactly as the prompts state. Positions are metres, speeds m/s (magnitude of the velocity).
The same frame is used to read UNC waypoints back (:meth:`SceneFrame.to_global`).

**Time points.** Each entity is described at t-2 s, t-1 s and t, taken from the planner input's
buffer (22 samples at 0.1 s: the samples closest to those times; before 2 s of history exist,
the oldest sample). A time point where an entity was not observed reads ``None``.

**Entities.** The ego, then every tracked object whose box centre is within ``radius_m``
(50 m) of the ego at t, nearest first: vehicles, pedestrians, cyclists and static objects
(cones, barriers, construction signs, generic objects). Objects are named by type and a small
integer that stays the same for a track during a scenario; raw track tokens and map ids are
never copied verbatim into the prompt unless they are short and plain (``[A-Za-z0-9_.-]``),
because text from data files must not become an injection channel.

**Lane.** At each time point, the lane or lane connector containing the entity's position
(ties broken by heading), ``None`` when it is off every lane; the ego falls back to the nearest
lane. ``lane_history=False`` prints only the lane at t, as the paper's example does.

**Rounding.** Every number is rounded to ``decimals`` (2) and printed as Python prints floats
(``-6.6``, ``0.0``; never ``-0.0``).
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import numpy.typing as npt

from llm_assist.core.geometry import to_global, to_local, wrap_angle, wrap_angle_scalar
from llm_assist.core.indices import AgentIndex, EgoIndex, ObjectType, TrafficLightStatus
from llm_assist.planners.assist.params import PAR_KEYS, ParValue, format_value
from llm_assist.sim.planner import PlannerInput
from llm_assist.world.map import Layer, Map

__all__ = [
    "EntityNamer",
    "EntityState",
    "ProposalRow",
    "SceneDescription",
    "SceneFrame",
    "SceneTextConfig",
    "TrafficLightState",
    "describe_scene",
    "format_number",
    "format_scene",
    "format_score_table",
    "safe_id",
]

FloatArray = npt.NDArray[np.float64]
Frame = Literal["translated", "ego_aligned"]

_TYPE_LABELS: Mapping[ObjectType, tuple[str, str]] = {
    ObjectType.VEHICLE: ("Vehicle", "vehicle"),
    ObjectType.PEDESTRIAN: ("Pedestrian", "pedestrian"),
    ObjectType.BICYCLE: ("Cyclist", "cyclist"),
    ObjectType.TRAFFIC_CONE: ("Traffic cone", "static"),
    ObjectType.BARRIER: ("Barrier", "static"),
    ObjectType.CZONE_SIGN: ("Construction sign", "static"),
    ObjectType.GENERIC_OBJECT: ("Object", "static"),
}
_SAFE_ID_RE = re.compile(r"[A-Za-z0-9_.-]{1,24}")


@dataclass(frozen=True, slots=True)
class SceneTextConfig:
    """How the scene is described.

    Attributes:
        radius_m: Entities farther than this from the ego at t are left out (paper: 50 m).
        time_offsets_s: Seconds before now of the time points, oldest first (t-2, t-1, t).
        frame: ``"translated"`` (paper) or ``"ego_aligned"``.
        decimals: Rounding of every number.
        max_entities: Keep only the nearest this many other entities (``None``: all). Small
            local models need it to fit their context window.
        include_static: Describe static objects.
        include_traffic_lights: List traffic-light states on the route.
        include_size: Add each object's length x width (not in the paper's format).
        lane_history: Print the lane at every time point (False: only at t, like the paper's
            example ``Lane: 18553``).
    """

    radius_m: float = 50.0
    time_offsets_s: tuple[float, ...] = (2.0, 1.0, 0.0)
    frame: Frame = "translated"
    decimals: int = 2
    max_entities: int | None = None
    include_static: bool = True
    include_traffic_lights: bool = True
    include_size: bool = False
    lane_history: bool = True

    def __post_init__(self) -> None:
        if not (math.isfinite(self.radius_m) and self.radius_m > 0):
            raise ValueError(f"radius_m must be > 0, got {self.radius_m}")
        offs = self.time_offsets_s
        if not offs or any(not math.isfinite(o) or o < 0 for o in offs) or list(offs) != sorted(
            offs, reverse=True
        ):
            raise ValueError("time_offsets_s must be non-negative and decreasing (oldest first)")
        if self.frame not in ("translated", "ego_aligned"):
            raise ValueError(f"frame must be 'translated' or 'ego_aligned', got {self.frame!r}")
        if not 0 <= self.decimals <= 6:
            raise ValueError("decimals must be in [0, 6]")
        if self.max_entities is not None and self.max_entities < 0:
            raise ValueError("max_entities must be >= 0 or None")


@dataclass(frozen=True, slots=True)
class SceneFrame:
    """The prompt's coordinate frame.

    Attributes:
        origin: Global rear-axle pose of the ego at t ``(x, y, heading)``.
        frame: ``"translated"`` or ``"ego_aligned"``.
    """

    origin: tuple[float, float, float]
    frame: Frame = "translated"

    @property
    def _rotation(self) -> float:
        return self.origin[2] if self.frame == "ego_aligned" else 0.0

    def to_scene(self, points: npt.ArrayLike) -> FloatArray:
        """Global points ``(..., 2)`` into the scene frame."""
        return to_local(points, (self.origin[0], self.origin[1], self._rotation))

    def to_global(self, points: npt.ArrayLike) -> FloatArray:
        """Scene-frame points ``(..., 2)`` back to global."""
        return to_global(points, (self.origin[0], self.origin[1], self._rotation))

    def heading_to_scene(self, heading: npt.ArrayLike) -> FloatArray:
        """Global headings into the scene frame, wrapped to (-pi, pi]."""
        return wrap_angle(np.asarray(heading, dtype=np.float64) - self._rotation)

    def heading_to_global(self, heading: npt.ArrayLike) -> FloatArray:
        """Scene-frame headings back to global, wrapped."""
        return wrap_angle(np.asarray(heading, dtype=np.float64) + self._rotation)


@dataclass(frozen=True, slots=True)
class EntityState:
    """One entity at the time points (scene frame, unrounded).

    Attributes:
        label: Display name (``"Ego Vehicle"``, ``"Vehicle 3"``).
        kind: ``"ego"``, ``"vehicle"``, ``"pedestrian"``, ``"cyclist"`` or ``"static"``.
        positions: ``(x, y)`` [m] per time point, ``None`` where not observed.
        headings: Heading [rad] per time point.
        speeds: Speed [m/s] per time point.
        lanes: Lane id per time point (``None`` off every lane or unobserved).
        distance_m: Distance to the ego at t.
        size: ``(length, width)`` [m], for objects.
    """

    label: str
    kind: str
    positions: tuple[tuple[float, float] | None, ...]
    headings: tuple[float | None, ...]
    speeds: tuple[float | None, ...]
    lanes: tuple[str | None, ...]
    distance_m: float = 0.0
    size: tuple[float, float] | None = None

    @property
    def lane(self) -> str | None:
        """The lane at t."""
        return self.lanes[-1] if self.lanes else None


@dataclass(frozen=True, slots=True)
class TrafficLightState:
    """A traffic light on the route.

    Attributes:
        lane: The lane connector it controls.
        status: ``"GREEN"``, ``"YELLOW"``, ``"RED"`` or ``"UNKNOWN"``.
        position: Entry point of the connector, scene frame [m].
        distance_m: Its distance to the ego.
    """

    lane: str
    status: str
    position: tuple[float, float]
    distance_m: float


@dataclass(frozen=True, slots=True)
class ProposalRow:
    """One PDM proposal for the predicted-score table.

    Attributes:
        score: PDM's total predicted score in [0, 1].
        params: The proposal's parameter values by :data:`PAR_KEYS` name (one number each;
            ``emergency_brake`` a bool).
    """

    score: float
    params: Mapping[str, ParValue]


@dataclass(frozen=True, slots=True)
class SceneDescription:
    """Everything the scene text says, before formatting.

    Attributes:
        iteration: Simulation step.
        time_s: Seconds since the first iteration.
        frame: The coordinate frame.
        entities: The ego first, then other entities nearest first.
        traffic_lights: Lights on the route within the radius, nearest first.
        time_offsets_s: The time points (seconds before now).
    """

    iteration: int
    time_s: float
    frame: SceneFrame
    entities: tuple[EntityState, ...]
    traffic_lights: tuple[TrafficLightState, ...] = ()
    time_offsets_s: tuple[float, ...] = (2.0, 1.0, 0.0)

    @property
    def ego(self) -> EntityState:
        """The ego entry."""
        return self.entities[0]


@dataclass
class EntityNamer:
    """Stable small-integer names for track tokens within one scenario (reset per scenario)."""

    ids: dict[str, int] = field(default_factory=dict)

    def name(self, token: str) -> int:
        """The id of a token, assigning the next free one on first sight."""
        if token not in self.ids:
            self.ids[token] = len(self.ids) + 1
        return self.ids[token]

    def reset(self) -> None:
        """Forget every token."""
        self.ids.clear()


def safe_id(identifier: str) -> str:
    """A map id as it may appear in a prompt: kept if short and plain, else a stable hash."""
    if _SAFE_ID_RE.fullmatch(identifier):
        return identifier
    import hashlib

    return "id_" + hashlib.sha256(identifier.encode("utf-8", "replace")).hexdigest()[:8]


# ------------------------------------------------------------------------------ description


def _time_indices(time_us: npt.NDArray[np.int64], offsets_s: Sequence[float]) -> list[int]:
    """Buffer index closest to ``now - offset`` for each offset."""
    t = np.asarray(time_us, dtype=np.int64)
    targets = t[-1] - np.round(np.asarray(offsets_s) * 1e6).astype(np.int64)
    return [int(np.argmin(np.abs(t - tgt))) for tgt in targets]


def _lanes_at(m: Map, xy: FloatArray, heading: FloatArray) -> list[str | None]:
    """Lane (or connector) containing each point ``(M, 2)``; ties by heading; None if none."""
    if len(xy) == 0:
        return []
    hits = m.objects_at_points(Layer.LANE, xy)
    hits_c = m.objects_at_points(Layer.LANE_CONNECTOR, xy)
    out: list[str | None] = []
    for k, cands in enumerate(a + b for a, b in zip(hits, hits_c, strict=True)):
        if not cands:
            out.append(None)
        elif len(cands) == 1:
            out.append(cands[0])
        else:
            errs = []
            for lane_id in cands:
                base = m.lanes[lane_id].baseline
                h = base.interpolate(base.project(xy[k]))[2]
                errs.append(abs(wrap_angle_scalar(h - heading[k])))
            out.append(cands[int(np.argmin(errs))])
    return out


def describe_scene(
    planner_input: PlannerInput,
    map_: Map,
    route_roadblock_ids: Sequence[str] = (),
    config: SceneTextConfig | None = None,
    namer: EntityNamer | None = None,
    *,
    start_time_us: int | None = None,
) -> SceneDescription:
    """Build the scene description of the current step.

    Args:
        planner_input: The planner's input buffer (oldest first).
        map_: The map (for lane ids and traffic-light positions).
        route_roadblock_ids: The mission route (for the traffic lights on it).
        config: Description options.
        namer: Stable entity ids across steps (a fresh one if None).
        start_time_us: Time of iteration 0, for the header (default: derived from the step).

    Returns:
        The description (unrounded, scene frame).
    """
    cfg = config or SceneTextConfig()
    namer = namer if namer is not None else EntityNamer()
    ego_now = planner_input.ego_state
    frame = SceneFrame((float(ego_now[EgoIndex.X]), float(ego_now[EgoIndex.Y]),
                        float(ego_now[EgoIndex.HEADING])), cfg.frame)
    idx = _time_indices(planner_input.time_us, cfg.time_offsets_s)

    # Ego: rear-axle poses; speed is the magnitude of the body-frame velocity.
    ego_rows = planner_input.ego_states[idx]
    ego_xy = frame.to_scene(ego_rows[:, [EgoIndex.X, EgoIndex.Y]])
    ego_h = frame.heading_to_scene(ego_rows[:, EgoIndex.HEADING])
    ego_v = np.hypot(ego_rows[:, EgoIndex.VELOCITY_X], ego_rows[:, EgoIndex.VELOCITY_Y])

    # Other entities present now, within the radius.
    obs_now = planner_input.observation
    st = obs_now.states
    d = np.hypot(st[:, AgentIndex.X] - frame.origin[0], st[:, AgentIndex.Y] - frame.origin[1])
    keep = d <= cfg.radius_m
    if not cfg.include_static:
        keep &= np.isin(obs_now.types, [int(t) for t in ObjectType if t.is_agent])
    order = [int(i) for i in np.flatnonzero(keep)[np.argsort(d[keep], kind="stable")]]
    if cfg.max_entities is not None:
        order = order[: cfg.max_entities]

    # Per time point, where each kept token was.
    per_time: list[dict[str, FloatArray]] = []
    for i in idx:
        obs = planner_input.observations[i]
        per_time.append({tok: obs.states[j] for j, tok in enumerate(obs.tokens)})

    # Global poses of every described entity at every time point (NaN where unobserved), then
    # one batched lane lookup for all of them.
    n_t = len(idx)
    poses = np.full((1 + len(order), n_t, 3), np.nan)
    poses[0] = ego_rows[:, [EgoIndex.X, EgoIndex.Y, EgoIndex.HEADING]]
    cols = [AgentIndex.X, AgentIndex.Y, AgentIndex.HEADING]
    for k, j in enumerate(order):
        tok = obs_now.tokens[j]
        for t, table in enumerate(per_time):
            row = table.get(tok)
            if row is not None:
                poses[k + 1, t] = row[cols]
    seen = ~np.isnan(poses[..., 0])
    flat = poses[seen]
    lane_ids = np.full(seen.shape, None, dtype=object)
    lane_ids[seen] = np.array(_lanes_at(map_, flat[:, :2], flat[:, 2]), dtype=object)
    if map_.lanes:
        for t in range(n_t):  # the ego is always somewhere: fall back to the nearest lane
            if lane_ids[0, t] is None:
                x, y, h = poses[0, t]
                lane_ids[0, t] = map_.nearest_lane(float(x), float(y), float(h))

    def _lanes(e: int) -> tuple[str | None, ...]:
        return tuple(None if v is None else safe_id(str(v)) for v in lane_ids[e])

    entities = [EntityState(
        "Ego Vehicle", "ego",
        tuple((float(x), float(y)) for x, y in ego_xy),
        tuple(float(h) for h in ego_h), tuple(float(v) for v in ego_v),
        _lanes(0), 0.0,
    )]
    for k, j in enumerate(order):
        tok = obs_now.tokens[j]
        otype = ObjectType(int(obs_now.types[j]))
        label, kind = _TYPE_LABELS[otype]
        positions: list[tuple[float, float] | None] = []
        headings: list[float | None] = []
        speeds: list[float | None] = []
        for table in per_time:
            s = table.get(tok)
            if s is None:
                positions.append(None)
                headings.append(None)
                speeds.append(None)
                continue
            p = frame.to_scene(s[[AgentIndex.X, AgentIndex.Y]])
            positions.append((float(p[0]), float(p[1])))
            headings.append(float(frame.heading_to_scene(s[AgentIndex.HEADING])))
            speeds.append(0.0 if kind == "static" else
                          float(math.hypot(s[AgentIndex.VELOCITY_X], s[AgentIndex.VELOCITY_Y])))
        entities.append(EntityState(
            f"{label} {namer.name(tok)}", kind, tuple(positions), tuple(headings), tuple(speeds),
            _lanes(k + 1), float(d[j]),
            (float(st[j, AgentIndex.LENGTH]), float(st[j, AgentIndex.WIDTH])),
        ))

    lights = _route_lights(planner_input, map_, route_roadblock_ids, frame, cfg) \
        if cfg.include_traffic_lights else ()
    t0 = start_time_us if start_time_us is not None else \
        planner_input.now_us - planner_input.iteration * 100_000
    return SceneDescription(planner_input.iteration, (planner_input.now_us - t0) / 1e6, frame,
                            tuple(entities), lights, cfg.time_offsets_s)


def _route_lights(planner_input: PlannerInput, map_: Map, route: Sequence[str],
                  frame: SceneFrame, cfg: SceneTextConfig) -> tuple[TrafficLightState, ...]:
    route_lanes = {lid for rb in route if rb in map_.roadblocks
                   for lid in map_.roadblocks[rb].lane_ids}
    out: list[TrafficLightState] = []
    for lane_id, status in planner_input.traffic_lights.items():
        if lane_id not in route_lanes or lane_id not in map_.lanes:
            continue
        entry = map_.lanes[lane_id].baseline.xy[0]
        dist = float(math.hypot(entry[0] - frame.origin[0], entry[1] - frame.origin[1]))
        if dist > cfg.radius_m:
            continue
        p = frame.to_scene(entry)
        out.append(TrafficLightState(safe_id(lane_id), TrafficLightStatus(int(status)).name,
                                     (float(p[0]), float(p[1])), dist))
    out.sort(key=lambda s: s.distance_m)
    return tuple(out)


# ------------------------------------------------------------------------------- formatting


def format_number(x: float | None, decimals: int = 2) -> str:
    """A rounded number as Python prints it (``-6.6``, ``0.0``), or ``None``."""
    if x is None:
        return "None"
    return repr(round(float(x), decimals) + 0.0)


def _point(p: tuple[float, float] | None, decimals: int) -> str:
    if p is None:
        return "None"
    return f"[{format_number(p[0], decimals)}, {format_number(p[1], decimals)}]"


def _tuple(values: Sequence[float | None], decimals: int) -> str:
    return "(" + ", ".join(format_number(v, decimals) for v in values) + ")"


def format_score_table(rows: Sequence[ProposalRow], decimals: int = 2) -> str:
    """The paper's predicted-score table: a header line, then one line per proposal."""
    lines = ["- predicted_score, " + ", ".join(PAR_KEYS)]
    for row in rows:
        vals = [format_number(row.score, decimals)]
        for key in PAR_KEYS:
            v = row.params.get(key)
            vals.append("None" if v is None else format_value(v, decimals))
        lines.append("\t- " + ", ".join(vals))
    return "\n".join(lines)


def format_scene(desc: SceneDescription, config: SceneTextConfig | None = None,
                 score_rows: Sequence[ProposalRow] | None = None,
                 diagnosis: str | None = None) -> str:
    """The scene text sent to the LLM.

    Args:
        desc: The description of the step.
        config: Formatting options (decimals, sizes).
        score_rows: PDM proposals for the predicted-score table (PAR), or None.
        diagnosis: An optional line on why PDM's best proposal scores low.
    """
    cfg = config or SceneTextConfig()
    dec = cfg.decimals
    points = ", ".join("t" if o == 0 else f"t-{format_number(o, 1).removesuffix('.0')}"
                       for o in desc.time_offsets_s)
    frame_name = ("ego-centred, axes parallel to the map" if desc.frame.frame == "translated"
                  else "ego-centred, ego facing +x")
    lines = [
        f"Step {desc.iteration} (t = {format_number(desc.time_s, 1)} s). Frame: {frame_name}; "
        f"metres, radians, m/s. Time points: {points}.",
    ]
    if score_rows:
        lines.append(format_score_table(score_rows, dec))
    if diagnosis:
        lines.append(f"- PDM diagnosis: {diagnosis}")
    for ent in desc.entities:
        lines.append(f"- {ent.label}")
        lines.append("\t- Position: (" + ", ".join(_point(p, dec) for p in ent.positions) + ")")
        lines.append(f"\t- Heading: {_tuple(ent.headings, dec)}")
        lines.append(f"\t- Speed: {_tuple(ent.speeds, dec)}")
        if cfg.lane_history:
            lines.append("\t- Lane: (" + ", ".join(str(x) for x in ent.lanes) + ")")
        else:
            lines.append(f"\t- Lane: {ent.lane}")
        if cfg.include_size and ent.size is not None:
            lines.append(f"\t- Size: {format_number(ent.size[0], dec)} x "
                         f"{format_number(ent.size[1], dec)}")
    if desc.traffic_lights:
        lines.append("- Traffic Lights (on the route)")
        for tl in desc.traffic_lights:
            lines.append(f"\t- Lane {tl.lane}: {tl.status} at {_point(tl.position, dec)}")
    return "\n".join(lines)
