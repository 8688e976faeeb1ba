"""The maneuver the route asks for at the ego's position, as a typed value beside the scene.

Computed once per scene (`Scene.route_maneuver`); the prompt renders it to words (`llm.prompt`) and the
pipeline announces it to the shield with a rule proposal, so neither reads the other's output.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shield.types import Maneuver

from .core.cache import IdentityCache
from .frames import wrap_angle
from .map import MapData, polyline_headings

# How far ahead a turn on the route makes the route's maneuver a turn (what the planner announces); the
# prompt words `next_turn` within its own PromptConfig.turn_lookahead_m.
TURN_LOOKAHEAD_M = 300.0


@dataclass(frozen=True)
class NextTurn:
    """The first turning lane on the route that the ego has not yet left."""

    maneuver: Maneuver  # TURN_LEFT | TURN_RIGHT (a u-turn by the sign of its heading change)
    distance_m: float  # along the route from the ego to the lane's start; 0 once on it
    u_turn: bool = False


@dataclass(frozen=True)
class RouteManeuver:
    """`maneuver`: FOLLOW_LANE, CHANGE_LANE_LEFT/RIGHT, or TURN_LEFT/RIGHT when `next_turn` lies within
    TURN_LOOKAHEAD_M. `next_turn` is kept whatever its distance (None when the route turns no more)."""

    maneuver: Maneuver = Maneuver.FOLLOW_LANE
    next_turn: NextTurn | None = None

    @property
    def is_lane_change(self) -> bool:
        return self.maneuver in (Maneuver.CHANGE_LANE_LEFT, Maneuver.CHANGE_LANE_RIGHT)


def ego_lane(route, map_data: MapData, pose: np.ndarray) -> int | None:
    """The lane the ego is in: a route lane containing it, else the nearest lane (None on an empty map)."""
    containing = map_data.lanes_containing(pose[:2])
    on_route = [i for i in containing if i in route.lane_ids]
    if on_route:
        return on_route[0]
    return map_data.nearest_lane(pose) if map_data.lanes else None


def _lane_change(route, map_data: MapData, lane_id: int | None) -> Maneuver:
    if lane_id is None:
        return Maneuver.FOLLOW_LANE
    if lane_id not in route.lane_ids:  # off the route beside one of its lanes
        lane = map_data.lanes[lane_id]
        if lane.left_neighbor in route.lane_ids:
            return Maneuver.CHANGE_LANE_LEFT
        if lane.right_neighbor in route.lane_ids:
            return Maneuver.CHANGE_LANE_RIGHT
        return Maneuver.FOLLOW_LANE
    # consecutive route lanes that are neighbours encode a lane change ahead
    k = route.lane_ids.index(lane_id)
    for a, b in zip(route.lane_ids[k:], route.lane_ids[k + 1:]):
        la = map_data.lanes.get(a)
        if la is not None and b == la.left_neighbor:
            return Maneuver.CHANGE_LANE_LEFT
        if la is not None and b == la.right_neighbor:
            return Maneuver.CHANGE_LANE_RIGHT
    return Maneuver.FOLLOW_LANE


def next_turn(route, map_data: MapData, s_ego: float) -> NextTurn | None:
    for s_start, s_end, left, u_turn in _turning_lanes(route, map_data):
        if s_end < s_ego:
            continue
        return NextTurn(Maneuver.TURN_LEFT if left else Maneuver.TURN_RIGHT, max(0.0, s_start - s_ego), u_turn)
    return None


_TURNS = IdentityCache(64)


def _turning_lanes(route, map_data: MapData) -> list[tuple[float, float, bool, bool]]:
    """The route's turning lanes in route order: (route arc length of the lane's start and end, turns left,
    u-turn). They depend on the route and map only, so they are found once per pair, not at every step."""
    return _TURNS.get((route, map_data), lambda: _find_turning_lanes(route, map_data))


def _find_turning_lanes(route, map_data: MapData) -> list[tuple[float, float, bool, bool]]:
    out = []
    for lid in route.lane_ids:
        lane = map_data.lanes.get(lid)
        if lane is None or lane.turn not in ("left", "right", "u_turn"):
            continue
        s_start, _ = route.project(lane.centerline[0])
        s_end, _ = route.project(lane.centerline[-1])
        if lane.turn == "u_turn":
            h = polyline_headings(lane.centerline)
            left = float(np.sum(wrap_angle(np.diff(h)))) > 0.0
        else:
            left = lane.turn == "left"
        out.append((float(s_start), float(s_end), left, lane.turn == "u_turn"))
    return out


def route_maneuver(route, map_data: MapData, pose: np.ndarray) -> RouteManeuver:
    """What the route asks of the ego at `pose (3,)`: a lane change first (the ego is beside its route, or
    the route moves to a neighbouring lane ahead), else a turn within TURN_LOOKAHEAD_M, else follow lane."""
    s_ego, _ = route.project(pose[:2])
    turn = next_turn(route, map_data, s_ego)
    change = _lane_change(route, map_data, ego_lane(route, map_data, pose))
    if change is not Maneuver.FOLLOW_LANE:
        return RouteManeuver(change, turn)
    if turn is not None and turn.distance_m <= TURN_LOOKAHEAD_M:
        return RouteManeuver(turn.maneuver, turn)
    return RouteManeuver(Maneuver.FOLLOW_LANE, turn)
