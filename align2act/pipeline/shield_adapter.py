"""Scene -> the shield's array inputs. The shield works in the global frame here: the map's prepared
geometry is built once per scenario instead of being transformed into the ego frame at every step."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely

import shield

from ..core.cache import IdentityCache
from ..core.polyline import project_to_polyline
from ..map import MapData, polyline_arclength
from ..scene import Route, Scene, predict
from ..types import BoundaryType, LightState

ROUTE_SPACING_M = 1.0  # the shield reads limits at the nearest centerline vertex
ROUTE_BEHIND_M = 20.0
ROUTE_AHEAD_M = 250.0
LANE_OFFSET_RANGE_M = (2.0, 5.5)  # a parallel lane's centreline this far from the route's is a lane to change to


@dataclass
class ShieldInputs:
    ego: shield.EgoSpec
    agents: shield.AgentPredictions
    lights: shield.TrafficLights
    map: shield.Map


@dataclass
class _StaticMap:
    """Per-scenario arrays: the route resampled at 1 m with its limits, lane boundaries, drivable area."""

    route_points: np.ndarray  # (P, 2)
    route_s: np.ndarray  # (P,)
    route_limits: np.ndarray  # (P,)
    boundaries: list
    boundary_centers: np.ndarray  # (B, 2) midpoint of each boundary, for cropping
    boundary_radius: np.ndarray  # (B,)
    drivable: shapely.Geometry
    neighbour_offsets: np.ndarray | None = None  # (P, 2) m to the left / right parallel lane's centreline, nan: none
    lane_edges: np.ndarray | None = None  # (P, 2) m to the route lane's left / right boundary, nan: none
    map_data: MapData | None = None  # the objects this entry was built from: keeps their ids from being reused
    route: Route | None = None
    crops: dict | None = None  # kept-boundary index tuple -> the list passed to the shield (one object per crop)


_STATIC = IdentityCache(64)


def _route_limits(map_data: MapData, route: Route, points: np.ndarray) -> np.ndarray:
    """Speed limit at each route point: the route lane whose centerline passes nearest."""
    lanes = [map_data.lanes[i] for i in route.lane_ids] or list(map_data.lanes.values())
    dist = np.full(len(points), np.inf)
    limits = np.full(len(points), map_data.default_speed_limit)
    for lane in lanes:
        d = shapely.distance(shapely.LineString(lane.centerline), shapely.points(points))
        better = d < dist
        dist[better] = d[better]
        limits[better] = map_data.speed_limit(lane.id)
    return limits


def _neighbour_offsets(map_data: MapData, route: Route, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two (P, 2) arrays: at each route point, the signed lateral offset (left +) of the centreline of the route
    lane's left and right neighbour (parallel lanes in the same direction), nan where there is none or it is
    not beside; and of the route lane's own left and right boundary (nan where it has none)."""
    out = np.full((len(points), 2), np.nan)
    edges = np.full((len(points), 2), np.nan)
    dist = np.full(len(points), np.inf)
    for lane_id in route.lane_ids:
        lane = map_data.lanes.get(lane_id)
        if lane is None:
            continue
        d = shapely.distance(shapely.LineString(lane.centerline), shapely.points(points))
        rows = np.nonzero(d < dist)[0]
        dist[rows] = d[rows]
        out[rows] = np.nan
        for col, line in enumerate((lane.left_boundary, lane.right_boundary)):
            edges[rows, col] = np.nan
            if len(line) >= 2 and rows.size:
                _, lat, _ = project_to_polyline(points[rows], line, ends="clamp", lateral="foot")
                edges[rows, col] = -lat
        for col, nb in enumerate((lane.left_neighbor, lane.right_neighbor)):
            other = map_data.lanes.get(nb) if nb is not None else None
            if other is None or rows.size == 0:
                continue
            s_nb, lat, _ = project_to_polyline(points[rows], other.centerline, ends="clamp", lateral="foot")
            off = -lat  # the route point's offset from the neighbour, seen from the route: the other way
            lo, hi = LANE_OFFSET_RANGE_M
            beside = (np.abs(off) >= lo) & (np.abs(off) <= hi) & (np.sign(off) == (1 if col == 0 else -1)) & \
                (s_nb > 0) & (s_nb < polyline_arclength(other.centerline)[-1])
            out[rows, col] = np.where(beside, off, np.nan)
    return out, edges


def _static(map_data: MapData, route: Route) -> _StaticMap:
    """The scene's static part in the shield's form, once per (map, route) pair."""
    return _STATIC.get((map_data, route), lambda: _build_static(map_data, route))


def _build_static(map_data: MapData, route: Route) -> _StaticMap:
    c = route.centerline[:, :2]
    s = polyline_arclength(c)
    grid = np.arange(0.0, s[-1] + 1e-9, ROUTE_SPACING_M)
    pts = np.column_stack([np.interp(grid, s, c[:, 0]), np.interp(grid, s, c[:, 1])])
    bounds, centers, radius = [], [], []
    for lane in map_data.lanes.values():
        for line, kind in ((lane.left_boundary, lane.left_boundary_type),
                           (lane.right_boundary, lane.right_boundary_type)):
            if len(line) < 2 or kind == BoundaryType.VIRTUAL:
                continue
            bounds.append(shield.LaneBoundary(line, crossable=kind != BoundaryType.ROAD_EDGE))
            mid = 0.5 * (line.min(axis=0) + line.max(axis=0))
            centers.append(mid)
            radius.append(float(np.max(np.linalg.norm(line - mid, axis=1))))
    neighbours, edges = _neighbour_offsets(map_data, route, pts)
    static = _StaticMap(pts, grid, _route_limits(map_data, route, pts), bounds,
                        np.array(centers).reshape(-1, 2), np.array(radius), map_data.drivable_geometry,
                        neighbours, edges, map_data, route, {})
    return static


def _lights(scene: Scene, horizon_times: np.ndarray) -> shield.TrafficLights:
    """Stop lines whose lanes have a light; the current state is held over the horizon (nothing better is known)."""
    lines, states, on_route = [], [], []
    route_lanes = set(scene.route.lane_ids)
    for sl in scene.map.stop_lines:
        lane_states = [(lane, scene.traffic_lights.state_of(lane)) for lane in sl.lane_ids]
        lane_states = [(lane, st) for lane, st in lane_states if st is not None]
        if not lane_states:
            continue
        routed = [st for lane, st in lane_states if lane in route_lanes]
        relevant = routed or [st for _, st in lane_states]
        # The most restrictive known state of the lanes it controls (UNKNOWN counts as nothing known).
        known = [int(st) for st in relevant if st != LightState.UNKNOWN]
        state = max(known) if known else int(LightState.UNKNOWN)
        lines.append(sl.line)
        states.append(np.full(len(horizon_times), state))
        on_route.append(bool(routed))
    if not lines:
        return shield.TrafficLights.empty()
    return shield.TrafficLights(np.array(lines), np.array(states), horizon_times, np.array(on_route))


def scene_to_shield(scene: Scene, crop_radius_m: float = 120.0) -> ShieldInputs:
    """Build the shield's inputs for a Scene (global frame)."""
    v = scene.vehicle
    pose = scene.ego.pose.copy()
    ego = shield.EgoSpec(pose, scene.ego.speed, scene.ego.acceleration, v.length, v.width, v.wheelbase,
                         v.rear_axle_to_center)
    a = scene.agents
    if len(a) and a.predictions is None:  # the shield needs futures: scene.predict's when none were given
        a = predict(a)
    if len(a) and a.predictions is not None:
        times = np.concatenate([[0.0], a.prediction_times])
        boxes = np.concatenate([a.states[:, None, :3], a.predictions], axis=1)
        valid = np.concatenate([np.ones((len(a), 1), bool), a.prediction_valid], axis=1)
        agents = shield.AgentPredictions(a.ids, a.types, a.sizes, boxes, times, valid)
        horizon = times
    else:
        agents = shield.AgentPredictions.empty()
        horizon = np.arange(0.0, 8.0 + 1e-9, 0.1)
    static = _static(scene.map, scene.route)
    s0, _ = scene.route.project(pose[:2])
    keep = (static.route_s >= s0 - ROUTE_BEHIND_M) & (static.route_s <= s0 + ROUTE_AHEAD_M)
    if keep.sum() < 2:
        keep = np.zeros(len(static.route_s), bool)
        keep[-2:] = True
    route = shield.RouteCenterline(static.route_points[keep], static.route_limits[keep])
    near = np.linalg.norm(static.boundary_centers - pose[:2], axis=1) <= crop_radius_m + static.boundary_radius
    kept = tuple(np.nonzero(near)[0].tolist())
    boundaries = static.crops.get(kept)
    if boundaries is None:  # the same list object while the crop is unchanged: the shield caches its segments
        if len(static.crops) > 64:
            static.crops.clear()
        boundaries = static.crops[kept] = [static.boundaries[i] for i in kept]
    i0 = int(np.clip(np.searchsorted(static.route_s, s0), 0, len(static.route_s) - 1))
    offsets = tuple(float(o) for o in static.neighbour_offsets[i0] if np.isfinite(o))
    left, right = static.lane_edges[i0]
    edges = (float(left), float(right)) if np.isfinite(left) and np.isfinite(right) and left > 0 > right else None
    return ShieldInputs(ego, agents, _lights(scene, horizon),
                        shield.Map(route, boundaries, static.drivable, lane_change_offsets=offsets,
                                   lane_edges=edges))
