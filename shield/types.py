"""Input and output contracts of the shield: small dataclasses over numpy arrays.

Every array is float64 (bool/int where stated) in ONE planar frame chosen by the caller; the pipeline passes
the ego frame (origin at the rear axle, x forward, y left, heading counter-clockwise from +x).
Constructors do not validate (the shield must never raise on garbage); use `shield.validate` for that.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Union

import numpy as np

from align2act.core.types import AgentType, LightState  # noqa: F401 (the project's one definition, re-exported)
from align2act.core.vehicle import PACIFICA

# --------------------------------------------------------------------------------------------- enums


class Level(IntEnum):
    """Severity. Collision rule: NONE (>= hazard m), HAZARD (< 3 m), CRITICAL (< 1.5 m), COLLISION (overlap).
    Other rules use HAZARD for soft breaches (speed, comfort bounds, unannounced lane change) and CRITICAL for
    hard gates (red light, outside drivable area, unusable trajectory)."""

    NONE = 0
    HAZARD = 1
    CRITICAL = 2
    COLLISION = 3


class Maneuver(IntEnum):
    FOLLOW_LANE = 0
    CHANGE_LANE_LEFT = 1
    CHANGE_LANE_RIGHT = 2
    TURN_LEFT = 3
    TURN_RIGHT = 4
    STOP = 5
    START = 6

    @classmethod
    def parse(cls, value: Maneuver | str | int | None) -> Maneuver:
        """Accept the enum, its int, or a name such as 'change_lane_left'; unknown -> FOLLOW_LANE."""
        if isinstance(value, Maneuver):
            return value
        if isinstance(value, str):
            return cls.__members__.get(value.strip().upper(), cls.FOLLOW_LANE)
        try:
            return cls(int(value))  # type: ignore[arg-type]
        except (TypeError, ValueError):
            return cls.FOLLOW_LANE


class InterventionLevel(IntEnum):
    NONE = 0
    RETIME = 1
    PULL_BACK = 2
    REPLACE = 3
    EMERGENCY = 4


class Side(IntEnum):
    FRONT = 0
    REAR = 1
    LEFT = 2
    RIGHT = 3


# ------------------------------------------------------------------------------------------- inputs

@dataclass
class EgoSpec:
    """Ego state now (t = 0). pose: (3,) rear axle [x, y, heading]; speed m/s (signed, + forward);
    acceleration m/s^2 (longitudinal). The footprint box centre is rear_axle_to_center ahead of the rear axle."""

    pose: np.ndarray
    speed: float
    acceleration: float = 0.0
    length: float = PACIFICA.length
    width: float = PACIFICA.width
    wheelbase: float = PACIFICA.wheelbase
    rear_axle_to_center: float = PACIFICA.rear_axle_to_center

    @property
    def front_offset(self) -> float:
        """Distance rear axle -> front bumper along heading."""
        return self.rear_axle_to_center + 0.5 * self.length


@dataclass
class CandidateTrajectory:
    """times: (T,) s after now, strictly increasing; poses: (T, 3) rear axle [x, y, heading];
    maneuver: the announced preliminary plan (enum, int or name)."""

    times: np.ndarray
    poses: np.ndarray
    maneuver: Maneuver | str | int = Maneuver.FOLLOW_LANE


@dataclass
class AgentPredictions:
    """ids: (N,) int; types: (N,) AgentType ints; sizes: (N, 2) [length, width];
    boxes: (N, H, 3) predicted box centres [x, y, heading] at times (H,) (0.1 s grid);
    valid: (N, H) bool (missing prediction samples are ignored)."""

    ids: np.ndarray
    types: np.ndarray
    sizes: np.ndarray
    boxes: np.ndarray
    times: np.ndarray
    valid: np.ndarray | None = None

    @classmethod
    def empty(cls, times: np.ndarray | None = None) -> AgentPredictions:
        t = np.arange(1, 81) * 0.1 if times is None else np.asarray(times, float)
        return cls(np.zeros(0, int), np.zeros(0, int), np.zeros((0, 2)), np.zeros((0, t.size, 3)), t,
                   np.zeros((0, t.size), bool))

    def __len__(self) -> int:
        return int(np.asarray(self.ids).shape[0])


@dataclass
class TrafficLights:
    """stop_lines: (M, 2, 2) segments [[x0, y0], [x1, y1]]; states: (M, H) LightState ints at times (H,);
    on_route: (M,) bool — only lights on the ego's route are enforced."""

    stop_lines: np.ndarray
    states: np.ndarray
    times: np.ndarray
    on_route: np.ndarray | None = None

    @classmethod
    def empty(cls) -> TrafficLights:
        t = np.arange(1, 81) * 0.1
        return cls(np.zeros((0, 2, 2)), np.zeros((0, t.size), int), t, np.zeros(0, bool))

    def __len__(self) -> int:
        return int(np.asarray(self.stop_lines).shape[0])


@dataclass
class RouteCenterline:
    """centerline: (P, 2) the route's lane centerline in driving order; speed_limits: (P,) m/s at each point
    (non-finite = unknown, not enforced); headings: (P,) optional (computed from the points when None)."""

    centerline: np.ndarray
    speed_limits: np.ndarray
    headings: np.ndarray | None = None


@dataclass
class LaneBoundary:
    """points: (Q, 2) polyline; crossable: True for a lane divider, False for a road edge."""

    points: np.ndarray
    crossable: bool = True


DrivableArea = Union["object", Sequence[np.ndarray]]  # shapely (Multi)Polygon, or a list of (P, 2) rings


@dataclass
class Map:
    """Static context: route (with limits), lane boundaries, drivable area (shapely (Multi)Polygon or a list
    of (P, 2) exterior rings, unioned). Any part may be None: that rule is then skipped and reported."""

    route: RouteCenterline | None = None
    boundaries: Sequence[LaneBoundary] = field(default_factory=list)
    drivable_area: DrivableArea | None = None
    # m from the route centreline (+ left) to the centrelines of the parallel lanes in the same direction
    # beside the ego, where it may change lanes to pass a blocked one (ProposalConfig.pass_blocked)
    lane_change_offsets: tuple[float, ...] = ()
    # m from the route centreline (+ left) to the left and right edges of the ego's lane beside the ego (left > 0 >
    # right), None when unknown: how far the ego may swing out inside its lane to pass a blocker
    lane_edges: tuple[float, float] | None = None


# ------------------------------------------------------------------------------------------ outputs


@dataclass(frozen=True)
class Violation:
    """One broken rule. time: s after now (nan when not tied to a time); agent_id: -1 when not an agent;
    value/threshold: the measured quantity and the bound it broke (units in `detail`);
    advisory: reported but not requiring a correction (set by the rule, e.g. parallel traffic beside the ego;
    `shield.check.is_advisory` adds the advisory kinds that follow from rule/level/detail alone)."""

    rule: str
    level: Level
    time: float
    agent_id: int
    value: float
    threshold: float
    detail: str = ""
    advisory: bool = False

    def __str__(self) -> str:  # compact, for logs and the chain line
        who = f" agent {self.agent_id}" if self.agent_id >= 0 else ""
        return (f"{self.rule}:{self.level.name.lower()}{who} t={self.time:.1f}s "
                f"{self.detail} {self.value:.2f} vs {self.threshold:.2f}"
                + (" advisory" if self.advisory else "")).strip()


@dataclass
class CollisionReport:
    """Per-agent result of the collision rule (arrays over the N agents).
    min_distance: (N,) m (inf when no valid prediction overlaps the proposal times); time: (N,) s of it;
    side: (N,) Side ints; level: (N,) Level ints."""

    agent_ids: np.ndarray
    min_distance: np.ndarray
    time: np.ndarray
    side: np.ndarray
    level: np.ndarray
    violations: list


@dataclass
class ShieldResult:
    times: np.ndarray              # (T,) s
    poses: np.ndarray              # (T, 3) rear axle [x, y, heading]
    speeds: np.ndarray             # (T,) m/s (finite differences of the output poses)
    level: InterventionLevel
    violations_before: list        # list[Violation] of the input proposal
    violations_after: list         # list[Violation] of the output
    interventions: list            # list[str], one per correction tried/applied, in order
    chain_step: str                # "5. Shield: ..."
    reason: str = ""               # why this level (e.g. "invalid input: poses contain NaN")
    # exceptions the shield caught in its own code (a bug, never the input's fault): the last-resort stop (or a
    # nan score) covered for them; callers count these, a test expecting none asserts the list is empty
    errors: list = field(default_factory=list)
    # computes the score on first use: the planner's selection scores what is executed, so scoring the
    # shield's output here as well would be paid at every step for a number nobody reads
    scorer: Callable[[], float] | None = field(default=None, repr=False, compare=False)
    _score: float | None = field(default=None, init=False, repr=False, compare=False)

    @property
    def score(self) -> float:
        """Score of the output (same scorer as the rule proposals); nan when it cannot be computed (the
        reason is then appended to `errors`)."""
        if self._score is None:
            self._score = float("nan")
            if self.scorer is not None:
                try:
                    self._score = float(self.scorer())
                except Exception as exc:  # the score is informative only; the error is still reported
                    self.errors.append(f"score: {type(exc).__name__}: {exc}")
        return self._score

    @property
    def changed(self) -> bool:
        return self.level != InterventionLevel.NONE
