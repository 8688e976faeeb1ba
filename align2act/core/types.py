"""Enum indices shared by every stage (PDM-style: named columns of batched numpy arrays)."""

from __future__ import annotations

from enum import IntEnum


class EgoIndex(IntEnum):
    """Columns of an ego state array `(..., 11)`. Velocities and accelerations are in the ego body
    frame at the rear axle (x forward, y left), as nuPlan's EgoState reports them."""

    X = 0
    Y = 1
    HEADING = 2
    VELOCITY_X = 3
    VELOCITY_Y = 4
    ACCELERATION_X = 5
    ACCELERATION_Y = 6
    STEERING_ANGLE = 7
    STEERING_RATE = 8
    ANGULAR_VELOCITY = 9
    ANGULAR_ACCELERATION = 10


EGO_STATE_DIM = len(EgoIndex)

STOPPED_SPEED = 5e-2  # m/s at or below which a track counts as stopped (nuPlan's threshold: noise)


class AgentIndex(IntEnum):
    """Columns of an agent state array `(..., 5)`: box centre pose and global-frame velocity."""

    X = 0
    Y = 1
    HEADING = 2
    VELOCITY_X = 3
    VELOCITY_Y = 4


AGENT_STATE_DIM = len(AgentIndex)


class AgentType(IntEnum):
    VEHICLE = 0
    PEDESTRIAN = 1
    BICYCLE = 2
    STATIC_OBJECT = 3

    @classmethod
    def parse(cls, value: int | str | AgentType, where: str = "agent type") -> AgentType:
        """Accept an enum, its integer value or its (case-insensitive) name; else a clear ValueError."""
        if isinstance(value, AgentType):
            return value
        if isinstance(value, str):
            text = value.strip()
            if text.lstrip("-").isdigit():
                value = int(text)
            else:
                try:
                    return cls[text.upper()]
                except KeyError:
                    value = str(value)
        if not isinstance(value, str):
            try:
                return cls(int(value))
            except (ValueError, TypeError):
                pass
        names = ", ".join(m.name.lower() for m in cls)
        raise ValueError(f"{where}: unknown agent type {value!r} (known: {names})")


class LightState(IntEnum):
    GREEN = 0
    YELLOW = 1
    RED = 2
    UNKNOWN = 3


class BoundaryType(IntEnum):
    """How a lane boundary may be crossed."""

    VIRTUAL = 0  # no marking (inside intersections)
    DASHED = 1  # lane change allowed
    SOLID = 2  # lane change not allowed, still paved
    ROAD_EDGE = 3  # end of the drivable surface
