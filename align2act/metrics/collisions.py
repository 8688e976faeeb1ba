"""no_ego_at_fault_collisions with nuPlan's collision types.

A collision is the first step at which the ego footprint intersects a track's box; each track counts once
and is ignored afterwards. Its type, in nuPlan's order of checks:
stopped ego (ego speed <= 0.05 m/s) · stopped track (a static object, or speed <= 0.05 m/s) ·
active rear (the track's centre more than 150° off the ego heading, seen from the rear axle) ·
active front (the ego's front bumper segment touches the track's box) · else active lateral.
At fault: active front and stopped track always; active lateral only when the ego is not within its lane
(its corners not in one common or connected lane). Score: the product of max(0, 1 − n / (allowed + 1)) for
VRUs (pedestrian, bicycle; 0 allowed), vehicles (0) and objects (1), so one VRU/vehicle collision → 0 and
one object collision → 0.5.
The verdict is a function of the ego and track states at the contact step only (never of the agent mode):
"stopped track" reads the track's recorded velocity, as nuPlan's is_track_stopped does, so a simulator must
record the velocity it moves each track with.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from enum import IntEnum

import numpy as np

from ..core.types import STOPPED_SPEED
from ..types import AgentIndex, AgentType, EgoIndex
from ..vehicle import PACIFICA, VehicleParameters
from .geometry import (
    agent_corners,
    agent_speeds,
    convex_overlap,
    ego_centers,
    ego_corners,
    ego_speeds,
    rect_overlap,
    relative_angle,
)

REAR_ANGLE_DEG = 150.0


class CollisionType(IntEnum):
    STOPPED_EGO_COLLISION = 0
    STOPPED_TRACK_COLLISION = 1
    ACTIVE_FRONT_COLLISION = 2
    ACTIVE_REAR_COLLISION = 3
    ACTIVE_LATERAL_COLLISION = 4


COLLISION_CLASSES = ("vrus", "vehicles", "objects")
ALLOWED_COLLISIONS = {"vrus": 0, "vehicles": 0, "objects": 1}


def collision_class(agent_type: int) -> str:
    """nuPlan's grouping of track types for the score."""
    t = AgentType(int(agent_type))
    if t in (AgentType.PEDESTRIAN, AgentType.BICYCLE):
        return "vrus"
    return "vehicles" if t == AgentType.VEHICLE else "objects"


@dataclass
class CollisionEvent:
    """One new collision: the step, the track and how nuPlan classifies it."""

    iteration: int
    time_s: float
    agent_id: int
    agent_type: str
    collision_type: str
    ego_delta_v: float  # m/s, the collision's intensity for the ego (nuPlan's ego_delta_v_collision)
    at_fault: bool

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class CollisionResult:
    """score in {0, 0.5, 1 (and products)}; events: every collision; at_fault_counts by class."""

    score: float
    events: list[CollisionEvent] = field(default_factory=list)
    at_fault_counts: dict[str, int] = field(default_factory=dict)

    @property
    def at_fault_iterations(self) -> list[int]:
        return sorted({e.iteration for e in self.events if e.at_fault})

    @property
    def num_at_fault(self) -> int:
        return sum(self.at_fault_counts.values())


def ego_delta_v(ego_speed: np.ndarray, ego_heading: np.ndarray, agent_speed: np.ndarray,
                agent_heading: np.ndarray, ego_mass: float = 2000.0, agent_mass: float = 2000.0) -> np.ndarray:
    """Loss of ego velocity in a collision: m_a / (m_e + m_a) · |v_e − v_a| by the law of cosines."""
    ratio = agent_mass / (agent_mass + ego_mass)
    sq = ego_speed**2 + agent_speed**2 - 2.0 * ego_speed * agent_speed * np.cos(ego_heading - agent_heading)
    return ratio * np.sqrt(np.maximum(sq, 0.0))


def find_collisions(times: np.ndarray, ego_states: np.ndarray, agent_ids: np.ndarray, agent_types: np.ndarray,
                    agent_sizes: np.ndarray, agent_states: np.ndarray, agent_valid: np.ndarray,
                    ego_in_lane: np.ndarray, vehicle: VehicleParameters = PACIFICA) -> CollisionResult:
    """Collisions over a history.

    times (S,) s; ego_states (S, 11) rear axle; agent_ids (N,), agent_types (N,) AgentType, agent_sizes (N, 2)
    [length, width]; agent_states (S, N, 5) box centre + global velocity; agent_valid (S, N);
    ego_in_lane (S,) bool: all ego corners in one common or connected lane (see lanes.py).
    """
    s, n = agent_valid.shape
    if ego_states.shape[0] != s or agent_states.shape[:2] != (s, n):
        raise ValueError(f"collisions: ego_states {ego_states.shape}, agent_states {agent_states.shape} and "
                         f"agent_valid {agent_valid.shape} disagree on steps/agents")
    if len(ego_in_lane) != s:
        raise ValueError(f"collisions: ego_in_lane has {len(ego_in_lane)} steps, history has {s}")
    counts = {c: 0 for c in COLLISION_CLASSES}
    if n == 0:
        return CollisionResult(1.0, [], counts)
    ego_box = ego_corners(ego_states, vehicle)  # (S, 4, 2)
    poses = np.where(agent_valid[..., None], agent_states[..., :3], 0.0)
    hit = rect_overlap(ego_centers(ego_states, vehicle)[:, None], vehicle.length, vehicle.width, poses,
                       agent_sizes[:, 0], agent_sizes[:, 1]) & agent_valid  # (S, N)
    # Only the first overlapping step of each track is a collision.
    first = np.where(hit.any(axis=0), np.argmax(hit, axis=0), -1)
    e_speed = ego_speeds(ego_states)
    events: list[CollisionEvent] = []
    for j in np.argsort(np.where(first >= 0, first, s), kind="stable"):
        k = int(first[j])
        if k < 0:
            continue
        state = agent_states[k, j]
        is_object = AgentType(int(agent_types[j])) == AgentType.STATIC_OBJECT
        a_speed = 0.0 if is_object else float(agent_speeds(state))
        if e_speed[k] <= STOPPED_SPEED:
            ctype = CollisionType.STOPPED_EGO_COLLISION
        elif is_object or a_speed <= STOPPED_SPEED:
            ctype = CollisionType.STOPPED_TRACK_COLLISION
        elif relative_angle(ego_states[k, :3], state[:2]) > np.deg2rad(REAR_ANGLE_DEG):
            ctype = CollisionType.ACTIVE_REAR_COLLISION
        elif convex_overlap(ego_box[k][[0, 3]], agent_corners(state, agent_sizes[j])):  # front bumper: FL -> FR
            ctype = CollisionType.ACTIVE_FRONT_COLLISION
        else:
            ctype = CollisionType.ACTIVE_LATERAL_COLLISION
        at_fault = ctype in (CollisionType.ACTIVE_FRONT_COLLISION, CollisionType.STOPPED_TRACK_COLLISION) or (
            ctype == CollisionType.ACTIVE_LATERAL_COLLISION and not bool(ego_in_lane[k]))
        dv = float(ego_delta_v(e_speed[k], ego_states[k, EgoIndex.HEADING], a_speed, state[AgentIndex.HEADING]))
        events.append(CollisionEvent(k, float(times[k]), int(agent_ids[j]), AgentType(int(agent_types[j])).name.lower(),
                                     ctype.name.lower(), dv, bool(at_fault)))
        if at_fault:
            counts[collision_class(agent_types[j])] += 1
    return CollisionResult(collision_score(counts), events, counts)


def collision_score(at_fault_counts: dict[str, int]) -> float:
    """Product over classes of max(0, 1 − n / (allowed + 1))."""
    score = 1.0
    for cls, allowed in ALLOWED_COLLISIONS.items():
        score *= max(0.0, 1.0 - at_fault_counts.get(cls, 0) / (allowed + 1))
    return score


def no_ego_at_fault_collisions(history, scenario, context=None) -> CollisionResult:
    """no_ego_at_fault_collisions of a SimulationHistory; `context` (lanes.EgoLaneContext) is computed when absent."""
    from .lanes import ego_lane_context

    context = context or ego_lane_context(scenario.map, history.ego_states, scenario.vehicle)
    return find_collisions(history.times, history.ego_states, history.agent_ids, history.agent_types,
                           history.agent_sizes, history.agent_states, history.agent_valid, context.in_lane,
                           scenario.vehicle)
