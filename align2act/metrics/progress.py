"""ego_progress_along_expert_route and ego_is_making_progress.

nuPlan measures the progress of the ego centre and of the expert centre along the baselines of the
roadblocks the expert drove, step by step, and bridges steps where the pose is in none of them. Here the
expert's route is the scenario's route centerline, its "roadblocks" the route lanes and their left/right
neighbours: per step, the centre is projected onto the centerline (extended beyond its ends, and kept near
the previous projection so a route passing near itself cannot jump); steps outside the route's lanes add
nothing and the next step on the route picks up from the last one on it.
ratio = min(1, max(ego, 2) / max(expert, 2)), and 0 when the ego's progress is below −2 m;
without a logged expert (CommonRoad) the expert's progress is replaced by the route distance from the
ego's start to where the route first enters the goal region (its polygons; where the route never enters it,
the route point nearest to it; with no polygon, the goal pose's projection);
making progress: ratio >= 0.2.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely

from ..core.polyline import polyline_arclength, project_to_segments
from ..map import MapData
from ..scene import Route
from ..vehicle import PACIFICA, VehicleParameters
from .geometry import ego_centers
from .lanes import LaneLookup

SCORE_PROGRESS_THRESHOLD_M = 2.0
MIN_PROGRESS_RATIO = 0.2
_MAX_JUMP_M = 30.0  # far more than 0.1 s of driving: a farther projection is another part of the route


@dataclass
class ProgressResult:
    """score = ratio in [0, 1]; ego / expert progress (m); making_progress 1/0."""

    score: float
    ego_progress_m: float
    expert_progress_m: float
    making_progress: float


def _project_sequence(points: np.ndarray, line: np.ndarray) -> np.ndarray:
    """Arc length `(S,)` of each point, extending the end segments, preferring projections near the last."""
    s_all, dist = project_to_segments(points, line, ends="lines")
    out = np.empty(len(points))
    prev = None
    for k in range(len(points)):
        d = dist[k]
        if prev is not None:
            near = np.abs(s_all[k] - prev) <= _MAX_JUMP_M
            if np.any(near):
                d = np.where(near, d, np.inf)
        i = int(np.argmin(d))
        out[k] = prev = s_all[k, i]
    return out


def route_lane_set(map_data: MapData, route: Route) -> set[int]:
    """Route lanes and, transitively, their left/right neighbours (the roadblocks of the route)."""
    todo = [i for i in route.lane_ids if i in map_data.lanes]
    seen: set[int] = set()
    while todo:
        i = todo.pop()
        if i in seen:
            continue
        seen.add(i)
        lane = map_data.lanes[i]
        todo += [j for j in (lane.left_neighbor, lane.right_neighbor) if j is not None and j not in seen]
    return seen


def progress_along_route(centers: np.ndarray, route: Route, on_route: np.ndarray | None = None) -> float:
    """Total progress (m) of centre positions `(S, 2)` along the route, bridging steps not `on_route (S,)`."""
    if len(centers) < 2:
        return 0.0
    s = _project_sequence(np.asarray(centers, dtype=np.float64)[:, :2], route.centerline[:, :2])
    on = np.ones(len(s), bool) if on_route is None else np.asarray(on_route, bool).copy()
    on[0] = True  # nuPlan starts from the first pose's projection
    return float(s[np.nonzero(on)[0][-1]] - s[0])


def progress_ratio(ego_progress: float, expert_progress: float,
                   threshold: float = SCORE_PROGRESS_THRESHOLD_M) -> float:
    if ego_progress < -threshold:
        return 0.0
    return min(1.0, max(ego_progress, threshold) / max(expert_progress, threshold))


def _on_route(map_data: MapData, route: Route, centers: np.ndarray, lookup: LaneLookup) -> np.ndarray | None:
    lanes = route_lane_set(map_data, route)
    if not lanes:
        return None
    return np.array([bool(set(c) & lanes) for c in lookup.containing(centers[:, :2])], dtype=bool)


GOAL_SAMPLE_M = 0.25  # spacing of the route samples tested against the goal region


def goal_entry_s(route: Route, polygons: list) -> float | None:
    """Arc length (m) along the route centerline where it first enters the goal region `polygons`
    (each `(P, 2)`), or the route point nearest to the region when it never enters; None without polygons."""
    rings = [np.asarray(p, dtype=np.float64).reshape(-1, 2) for p in polygons or []]
    rings = [r for r in rings if len(r) >= 3 and np.all(np.isfinite(r))]
    if not rings:
        return None
    region = shapely.union_all([shapely.Polygon(r).buffer(0) for r in rings])
    line = route.centerline[:, :2]
    s = polyline_arclength(line)
    q = np.arange(0.0, s[-1] + GOAL_SAMPLE_M, GOAL_SAMPLE_M)
    pts = np.column_stack([np.interp(q, s, line[:, 0]), np.interp(q, s, line[:, 1])])
    inside = shapely.contains_xy(region, pts[:, 0], pts[:, 1])
    if np.any(inside):
        return float(q[int(np.argmax(inside))])
    return float(q[int(np.argmin(shapely.distance(region, shapely.points(pts))))])


def progress_from_states(map_data: MapData, route: Route, ego_states: np.ndarray, expert_states: np.ndarray,
                         vehicle: VehicleParameters = PACIFICA, expert_valid: np.ndarray | None = None,
                         min_ratio: float = MIN_PROGRESS_RATIO, goal_polygons: list | None = None) -> ProgressResult:
    """Progress of ego states `(S, 11)` against the expert `(T, 11)` (its valid rows) along the route;
    without an expert, against the route distance to the goal region `goal_polygons` (see the module doc)."""
    lookup = LaneLookup(map_data)
    ego_c = ego_centers(ego_states, vehicle)
    if expert_valid is not None:
        expert_states = expert_states[np.asarray(expert_valid, bool)]
    if len(expert_states) < 2:
        # No expert to compare with (CommonRoad: a planning problem, no logged ego). With a goal, the
        # reference progress is the route distance from the start to where the route enters the goal
        # region: reaching the region scores 1 (its centroid may lie far inside it, or beside the route).
        # With neither (nuPlan: no expert route) the ego gets the score.
        ego_p = progress_along_route(ego_c, route, _on_route(map_data, route, ego_c, lookup))
        entry = goal_entry_s(route, goal_polygons)
        if entry is None and route.goal is None:
            return ProgressResult(1.0, ego_p, 0.0, 1.0)
        if entry is None:
            entry = route.project(route.goal[:2])[0]
        goal_p = entry - route.project(ego_c[0, :2])[0]
        ratio = progress_ratio(ego_p, goal_p)
        return ProgressResult(ratio, ego_p, goal_p, float(ratio >= min_ratio))
    exp_c = ego_centers(expert_states, vehicle)
    ego_on = _on_route(map_data, route, ego_c, lookup)
    exp_on = _on_route(map_data, route, exp_c, lookup)
    if exp_on is not None and not np.any(exp_on):
        ego_on = exp_on = None  # the route's lanes do not cover the expert: use the centerline alone
    ego_p = progress_along_route(ego_c, route, ego_on)
    exp_p = progress_along_route(exp_c, route, exp_on)
    ratio = progress_ratio(ego_p, exp_p)
    return ProgressResult(ratio, ego_p, exp_p, float(ratio >= min_ratio))


def ego_progress_along_expert_route(history, scenario) -> ProgressResult:
    """Progress metrics of a SimulationHistory against its scenario's expert over the simulated frames."""
    lo, hi = scenario.start_index, scenario.start_index + len(history.times)
    goal = scenario.metadata.get("goal") if isinstance(scenario.metadata, dict) else None
    polygons = goal.get("polygons") if isinstance(goal, dict) else None
    return progress_from_states(scenario.map, scenario.route, history.ego_states, scenario.ego_states[lo:hi],
                                scenario.vehicle, scenario.ego_valid[lo:hi], goal_polygons=polygons)
