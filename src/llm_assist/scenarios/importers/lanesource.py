"""What a source gives the lane-graph builder: its lanes (``SourceLane``) and the builder's
thresholds (``LaneGraphConfig``)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt
import shapely

FloatArray = npt.NDArray[np.float64]
LaneKind = Literal["vehicle", "bike"]


@dataclass(frozen=True, slots=True)
class LaneGraphConfig:
    """Thresholds of the lane-graph builder (all lengths in metres).

    Attributes:
        default_lane_width_m: Lane width where the source gives none (nuScenes connectors,
            Waymo lanes without boundaries). Typical urban lanes are 3.5-4 m wide.
        min_half_width_m: Smallest accepted half width from the source; smaller is replaced by
            half the default.
        max_half_width_m: Largest accepted half width (Waymo's "width" is the distance to the
            nearest boundary feature, sometimes a far road edge); larger is replaced likewise.
        conflict_core_radius_m: Half width of the centre-line cores whose overlap marks a conflict.
        conflict_min_area_m2: Core overlaps smaller than this are ignored.
        conflict_margin_m: Conflict stretches are padded by this on both sides.
        min_lane_length_m: Lane pieces shorter than this become connectors, and conflict
            stretches closer than this are merged.
        joint_connector_length_m: Length of the joint connectors carved off a lane's end.
        connect_tolerance_m: Endpoint distance for inferred connectivity.
        connect_heading_tolerance_rad: Heading agreement for inferred connectivity.
        neighbor_min_offset_m: Smallest lateral offset of two grouped lanes' centre lines.
        neighbor_max_offset_m: Largest lateral offset of two grouped lanes' centre lines.
        neighbor_heading_tolerance_rad: Heading agreement of grouped lanes.
        neighbor_min_overlap: Fraction of the shorter lane that must lie alongside the other.
        max_connector_paths: Cap on merged connector paths (beyond it, connector chains are kept
            unmerged rather than enumerated).
    """

    default_lane_width_m: float = 3.75
    min_half_width_m: float = 0.9
    max_half_width_m: float = 2.6
    conflict_core_radius_m: float = 1.0
    conflict_min_area_m2: float = 0.5
    conflict_margin_m: float = 1.0
    min_lane_length_m: float = 3.0
    joint_connector_length_m: float = 1.0
    connect_tolerance_m: float = 0.5
    connect_heading_tolerance_rad: float = 0.6
    neighbor_min_offset_m: float = 1.5
    neighbor_max_offset_m: float = 6.0
    neighbor_heading_tolerance_rad: float = 0.5
    neighbor_min_overlap: float = 0.5
    max_connector_paths: int = 20_000

    def __post_init__(self) -> None:
        for name in (
            "default_lane_width_m", "min_half_width_m", "max_half_width_m", "conflict_core_radius_m",
            "min_lane_length_m", "joint_connector_length_m", "connect_tolerance_m",
        ):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"LaneGraphConfig.{name} must be finite and > 0, got {value}")
        if self.min_half_width_m > self.max_half_width_m:
            raise ValueError("LaneGraphConfig: min_half_width_m > max_half_width_m")
        if not 0 < self.neighbor_min_overlap <= 1:
            raise ValueError("LaneGraphConfig.neighbor_min_overlap must be in (0, 1]")


DEFAULT_LANE_GRAPH = LaneGraphConfig()

@dataclass(frozen=True, slots=True, eq=False)
class SourceLane:
    """One lane as a source dataset gives it.

    Attributes:
        id: Source id (unique).
        centerline: ``(N, 2)`` centre line in the driving direction [m].
        successors: Ids of source lanes this one leads into (empty: unknown or none).
        predecessors: Ids of source lanes leading into this one.
        polygon: Lane surface from the source, if it has one.
        left_boundary: ``(M, 2)`` left edge from the source (CommonRoad), if any.
        right_boundary: ``(M, 2)`` right edge from the source, if any.
        half_width_m: ``(N, 2)`` left and right half widths per centre-line vertex, if known.
        speed_limit_mps: Speed limit, None where unknown (the importer fills defaults).
        is_connector: What the source says the lane is (nuScenes lane connectors, CommonRoad
            intersection lanelets); None lets the builder decide from geometry.
        traffic_light_s_m: Arc length of the stop point of a traffic light controlling the lane.
        kind: ``"vehicle"`` or ``"bike"`` (bike lanes never conflict with or group with vehicle
            lanes).
    """

    id: str
    centerline: FloatArray
    successors: tuple[str, ...] = ()
    predecessors: tuple[str, ...] = ()
    polygon: shapely.Polygon | None = None
    left_boundary: FloatArray | None = None
    right_boundary: FloatArray | None = None
    half_width_m: FloatArray | None = None
    speed_limit_mps: float | None = None
    is_connector: bool | None = None
    traffic_light_s_m: float | None = None
    kind: LaneKind = "vehicle"
