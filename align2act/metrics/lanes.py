"""Where the ego is on the map at each step: the lanes of its centre and corners (nuPlan's route extraction).

nuPlan derives three things from the map that several metrics share, computed here once:
- the *driven lane* of the ego centre at every step (nuPlan's `get_route`): direction, speed limit;
- whether all four footprint corners lie in one common or connected lane (nuPlan's
  `timestamps_in_common_or_connected_route_objs`): "within its lane" for at-fault collisions and TTC;
- whether the rear axle is in an intersection (TTC's choice of agents).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely

from ..map import MapData, polyline_headings
from ..vehicle import VehicleParameters
from .geometry import ego_centers, ego_corners


class LaneLookup:
    """Point-in-lane queries for many points at once (an STRtree over the lane surfaces)."""

    def __init__(self, map_data: MapData):
        self.map = map_data
        self.ids = [int(i) for i in sorted(map_data.lanes)]
        self.polygons = [map_data.lanes[i].polygon for i in self.ids]
        self.tree = shapely.STRtree(self.polygons) if self.ids else None
        self.is_connector = {i: bool(map_data.lanes[i].is_intersection) for i in self.ids}

    def containing(self, points: np.ndarray) -> list[list[int]]:
        """Lane ids containing each point `(P, 2)`, nuPlan-style: ordinary lanes first — if one contains the
        point only those are returned — else every lane connector (intersection lane) that contains it."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        out: list[list[int]] = [[] for _ in range(len(points))]
        if self.tree is None or len(points) == 0:
            return out
        hits = self.tree.query(shapely.points(points), predicate="intersects")
        for p, t in zip(hits[0], hits[1]):
            out[int(p)].append(self.ids[int(t)])
        for p, lanes in enumerate(out):
            if len(lanes) > 1:
                plain = sorted(i for i in lanes if not self.is_connector[i])
                out[p] = plain if plain else sorted(lanes)
        return out


def _successors(map_data: MapData, ids) -> set[int]:
    return {s for i in ids for s in map_data.lanes[i].successors}


def _predecessors(map_data: MapData, ids) -> set[int]:
    return {p for i in ids for p in map_data.lanes[i].predecessors}


def corners_in_common_or_connected_lane(map_data: MapData, corner_lanes: list[list[int]]) -> bool:
    """nuPlan's `extract_common_or_connecting_route_objs` being non-empty, for corners FL, RL, RR, FR.

    True when all four corners share a lane, or when the rear corners are in one lane (or one and its
    successor) and each front corner is in the lane (or a successor) of the opposite rear corner."""
    if any(len(c) == 0 for c in corner_lanes):
        return False
    fl, rl, rr, fr = (set(c) for c in corner_lanes)
    if fl & rl & rr & fr:
        return True
    rr_or_out = rr | _successors(map_data, rr)
    rl_or_out = rl | _successors(map_data, rl)
    rear_connected = (rl & rr_or_out) | (rr & rl_or_out)
    if not rear_connected:
        return False
    fl_or_in = fl | _predecessors(map_data, fl)
    fr_or_in = fr | _predecessors(map_data, fr)
    return bool((fl_or_in & rr_or_out) & (fr_or_in & rl_or_out))


def _best_aligned(map_data: MapData, candidates: list[int], pose: np.ndarray) -> int:
    """Among lanes containing a pose, the one whose centerline heading nearest the point best matches."""
    if len(candidates) == 1:
        return candidates[0]
    best, best_cost = candidates[0], np.inf
    for lane_id in candidates:
        line = map_data.lanes[lane_id].centerline
        j = int(np.argmin(np.linalg.norm(line - pose[:2], axis=1)))
        dh = pose[2] - polyline_headings(line)[j]
        diff = abs(np.arctan2(np.sin(dh), np.cos(dh)))
        if diff < best_cost:
            best, best_cost = lane_id, diff
    return best


def driven_lanes(map_data: MapData, poses: np.ndarray, lookup: LaneLookup | None = None) -> np.ndarray:
    """The lane `(S,)` of each centre pose `(S, 3)`, -1 where none (nuPlan's `get_route`): keep the previous
    lane while it contains the pose, else take its successor that does, else search the map (best heading)."""
    lookup = lookup or LaneLookup(map_data)
    found = lookup.containing(poses[:, :2])
    out = np.full(len(poses), -1, dtype=np.int64)
    prev = -1
    for k, candidates in enumerate(found):
        lane = -1
        if prev >= 0:
            if prev in candidates:
                lane = prev
            else:
                nxt = [s for s in map_data.lanes[prev].successors if s in candidates]
                if nxt:
                    lane = _best_aligned(map_data, nxt, poses[k])
        if lane < 0 and candidates:
            lane = _best_aligned(map_data, candidates, poses[k])
        out[k] = lane
        prev = lane
    return out


@dataclass
class EgoLaneContext:
    """Map facts about the ego at every step.

    driven_lane: (S,) lane id of the box centre, -1 outside every lane;
    corner_lanes: per step, the lane ids of the corners FL, RL, RR, FR;
    in_lane: (S,) all corners in one common or connected lane (not "between lanes");
    in_intersection: (S,) the rear axle is inside an intersection.
    """

    driven_lane: np.ndarray
    corner_lanes: list[list[list[int]]]
    in_lane: np.ndarray
    in_intersection: np.ndarray


def ego_lane_context(map_data: MapData, ego_states: np.ndarray, vehicle: VehicleParameters) -> EgoLaneContext:
    """Compute the EgoLaneContext of ego states `(S, 11)` (rear axle)."""
    lookup = LaneLookup(map_data)
    s = len(ego_states)
    centers = ego_centers(ego_states, vehicle)
    corners = ego_corners(ego_states, vehicle)
    flat = lookup.containing(corners.reshape(-1, 2))
    corner_lanes = [flat[4 * k: 4 * k + 4] for k in range(s)]
    in_lane = np.array([corners_in_common_or_connected_lane(map_data, c) for c in corner_lanes], dtype=bool)
    return EgoLaneContext(
        driven_lane=driven_lanes(map_data, centers, lookup),
        corner_lanes=corner_lanes,
        in_lane=in_lane.reshape(s),
        in_intersection=in_intersection(map_data, ego_states[:, :2], lookup),
    )


def in_intersection(map_data: MapData, points: np.ndarray, lookup: LaneLookup | None = None) -> np.ndarray:
    """Whether each point `(S, 2)` lies in an intersection: inside an area of kind "intersection", or — on
    maps without such areas — inside a lane connector (a lane with `is_intersection`)."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    areas = [a.polygon for a in map_data.areas if a.kind == "intersection"]
    if areas:
        geom = shapely.union_all([shapely.Polygon(p).buffer(0) for p in areas])
        return np.asarray(shapely.intersects(geom, shapely.points(points)), dtype=bool)
    lookup = lookup or LaneLookup(map_data)
    if lookup.tree is None:
        return np.zeros(len(points), dtype=bool)
    hits = lookup.tree.query(shapely.points(points), predicate="intersects")
    out = np.zeros(len(points), dtype=bool)
    for p, t in zip(hits[0], hits[1]):
        if lookup.is_connector[lookup.ids[int(t)]]:
            out[int(p)] = True
    return out
