"""Named column indices for every array that crosses a module boundary.

Arrays are structure-of-arrays; the last axis is indexed with these enums, never with bare ints.
``len(Enum)`` is the width of the array.
"""

from __future__ import annotations

from enum import IntEnum


class SE2Index(IntEnum):
    """Columns of a pose array ``(..., 3)``: x [m], y [m], heading [rad]."""

    X = 0
    Y = 1
    HEADING = 2


class EgoIndex(IntEnum):
    """Columns of an ego state array ``(..., 11)``; all values refer to the **rear axle**.

    Velocities and accelerations are in the ego body frame (x forward, y left), as nuPlan's
    ``EgoState`` and PDM-Closed's ``StateIndex``.
    """

    X = 0
    Y = 1
    HEADING = 2
    VELOCITY_X = 3  # m/s, longitudinal
    VELOCITY_Y = 4  # m/s, lateral
    ACCELERATION_X = 5  # m/s^2
    ACCELERATION_Y = 6  # m/s^2
    STEERING_ANGLE = 7  # rad, tire angle
    STEERING_RATE = 8  # rad/s
    ANGULAR_VELOCITY = 9  # rad/s (yaw rate)
    ANGULAR_ACCELERATION = 10  # rad/s^2


class AgentIndex(IntEnum):
    """Columns of a tracked-object state array ``(..., 7)``.

    The pose is the box **centre**; velocity is in the **map frame** (as nuPlan's ``lidar_box``).
    """

    X = 0
    Y = 1
    HEADING = 2
    LENGTH = 3  # m
    WIDTH = 4  # m
    VELOCITY_X = 5  # m/s, map frame
    VELOCITY_Y = 6  # m/s, map frame


class BoxCorner(IntEnum):
    """Order of box corners everywhere (nuPlan's): front-left, rear-left, rear-right, front-right."""

    FRONT_LEFT = 0
    REAR_LEFT = 1
    REAR_RIGHT = 2
    FRONT_RIGHT = 3


class ObjectType(IntEnum):
    """Tracked object classes (nuPlan's ``TrackedObjectType`` names, without EGO)."""

    VEHICLE = 0
    PEDESTRIAN = 1
    BICYCLE = 2
    TRAFFIC_CONE = 3
    BARRIER = 4
    CZONE_SIGN = 5
    GENERIC_OBJECT = 6

    @property
    def is_agent(self) -> bool:
        """Dynamic agents (their velocity is used); the rest are static objects."""
        return self in AGENT_TYPES

    @classmethod
    def parse(cls, name: str) -> ObjectType:
        """Parse a type name case-insensitively (``"vehicle"``, ``"TRAFFIC_CONE"``, ...)."""
        key = name.strip().upper()
        aliases = {"CONSTRUCTION_SIGN": "CZONE_SIGN", "CYCLIST": "BICYCLE", "GENERIC": "GENERIC_OBJECT"}
        key = aliases.get(key, key)
        try:
            return cls[key]
        except KeyError:
            raise ValueError(f"unknown object type {name!r}") from None


AGENT_TYPES = frozenset({ObjectType.VEHICLE, ObjectType.PEDESTRIAN, ObjectType.BICYCLE})
STATIC_TYPES = frozenset(set(ObjectType) - AGENT_TYPES)


class TrafficLightStatus(IntEnum):
    """Traffic light states as nuPlan's ``TrafficLightStatusType``."""

    GREEN = 0
    YELLOW = 1
    RED = 2
    UNKNOWN = 3

    @classmethod
    def parse(cls, name: str) -> TrafficLightStatus:
        """Parse a status name case-insensitively."""
        try:
            return cls[name.strip().upper()]
        except KeyError:
            raise ValueError(f"unknown traffic light status {name!r}") from None
