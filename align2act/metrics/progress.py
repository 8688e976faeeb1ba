"""ego_progress_along_expert_route and ego_is_making_progress, with nuPlan's semantics.

nuPlan (`EgoProgressAlongExpertRouteStatistics`, `route_extractor`) measures progress only inside the
roadblocks the EXPERT drove during the scenario:
1. the expert's route: per expert centre pose, the lanes / lane connectors it is in (`get_route`: keep the
   previous ones that still contain it, else the previous one's successors that do, else search the map:
   the first lane containing it, or else every connector; a pose that falls out of a connector into another
   connector or into an intersection keeps the previous connectors within 5 m), thinned from the end where a
   step lists several connectors (`remove_extra_lane_connectors`), consecutive repeats dropped
   (`get_route_simplified`);
2. one (roadblock polygon, baseline) pair per change of roadblock along that route, the baseline being the
   centerline of the first lane of the step (`get_route_baseline_roadblock_linkedlist`); roadblocks are the
   lane groups of `align2act.map.lane_roadblocks` (neighbour lanes share one; connectors between the same
   roadblocks share one), as the nuPlan map adapter has them;
3. per step, a centre inside the current roadblock (strictly) adds its advance along that baseline (the
   projection's arc length, clamped to the baseline); a centre outside it is looked for in the next
   roadblocks of the list: where found, the step adds the rest of the current baseline, the skipped
   roadblocks' baselines between their neighbours' end points, and the advance into the new baseline; where
   not found it adds nothing and the current roadblock stays. A neighbour lane of the same roadblock counts
   (the roadblock's polygon covers it); another connector or a turn the expert did not take does not.
The same computation runs over the expert's own centres; ratio = min(1, max(ego, 2) / max(expert, 2)), 0 when
the ego's progress is below -2 m, and 1 when the expert is in no lane at all (nuPlan: no route, the planner
gets the score). Making progress: ratio >= 0.2.

Without a logged expert (CommonRoad: a planning problem) there is no expert route: the ego's progress is
measured along the scenario's route centerline (projections kept near the previous one, steps outside the
route's lanes and their neighbours bridged), and the reference is the route distance from the ego's start to
where the route first enters the goal region (its polygons; where the route never enters it, the route point
nearest to it; with no polygon, the goal pose's projection).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely

from ..core.polyline import polyline_arclength, project_to_segments
from ..map import MapData, lane_roadblocks
from ..scene import Route
from ..vehicle import PACIFICA, VehicleParameters
from .geometry import ego_centers
from .lanes import LaneLookup

SCORE_PROGRESS_THRESHOLD_M = 2.0
MIN_PROGRESS_RATIO = 0.2
_MAX_JUMP_M = 30.0  # far more than 0.1 s of driving: a farther projection is another part of the route
KEEP_CONNECTOR_M = 5.0  # nuPlan's get_route: a pose this close to the previous connectors stays in them


@dataclass
class ProgressResult:
    """score = ratio in [0, 1]; ego / expert progress (m; both 0 where the expert has no route, as nuPlan
    computes neither then); making_progress 1/0."""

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
    """Total progress (m) of centre positions `(S, 2)` along the route, bridging steps not `on_route (S,)`
    (the measure without a logged expert)."""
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


class _PoseLanes:
    """Which lanes contain each pose `(S, 2)`, in the map's lane order (the nuPlan adapter's layer order).

    inside: strictly (nuPlan's `contains_point`); touching: boundary included (its map search)."""

    def __init__(self, map_data: MapData, points: np.ndarray):
        self.map = map_data
        self.points = points
        ids = list(map_data.lanes)
        self.inside: list[set[int]] = [set() for _ in range(len(points))]
        self.touching: list[list[int]] = [[] for _ in range(len(points))]
        if not ids or len(points) == 0:
            return
        tree = shapely.STRtree([map_data.lanes[i].polygon for i in ids])
        pts = shapely.points(points)
        p, t = tree.query(pts, predicate="within")  # point within the surface = the surface contains it
        for a, b in zip(p, t):
            self.inside[int(a)].add(ids[int(b)])
        p, t = tree.query(pts, predicate="intersects")
        order = np.lexsort((t, p))
        for a, b in zip(p[order], t[order]):
            self.touching[int(a)].append(ids[int(b)])

    def is_connector(self, lane_id: int) -> bool:
        return bool(self.map.lanes[lane_id].is_intersection)

    def search(self, k: int) -> list[int]:
        """nuPlan's `get_current_route_objects`: the first lane touching pose k, else every connector."""
        plain = [i for i in self.touching[k] if not self.is_connector(i)]
        return plain[:1] if plain else [i for i in self.touching[k] if self.is_connector(i)]


def _in_intersection_layer(map_data: MapData, points: np.ndarray) -> np.ndarray:
    """nuPlan's `is_in_layer(INTERSECTION)` on our map: our areas of kind "intersection" (touching counts)."""
    polys = [shapely.Polygon(a.polygon).buffer(0) for a in map_data.areas if a.kind == "intersection"]
    if not polys or len(points) == 0:
        return np.zeros(len(points), dtype=bool)
    pts = shapely.points(points)
    return np.any([shapely.intersects(g, pts) for g in polys], axis=0)


def _remove_extra_lane_connectors(map_data: MapData, route: list[list[int]]) -> list[list[int]]:
    """nuPlan's `remove_extra_lane_connectors`: from the end, a step with several connectors is cut down to
    the later step's objects (when it lists them all) or to the predecessors of the lane driven next."""
    rev = route[::-1]
    for ind, cur in enumerate(route[::-1]):
        if ind == 0 or len(cur) <= 1:
            continue
        later = rev[ind - 1]
        if len(cur) > len(later) and all(o in cur for o in later):
            rev[ind] = later  # also when `later` is empty: nuPlan's all([]) is True
        if later and not map_data.lanes[later[0]].is_intersection:
            keep = [o for o in cur if o in map_data.lanes[later[0]].predecessors]
            if keep:
                rev[ind] = keep
    return rev[::-1]


def expert_route(map_data: MapData, centers: np.ndarray) -> list[list[int]]:
    """nuPlan's `get_route`: the lane / connector ids of each expert centre `(S, 2)` (see the module doc)."""
    pts = np.asarray(centers, dtype=np.float64)[:, :2]
    lanes = _PoseLanes(map_data, pts)
    crossing = _in_intersection_layer(map_data, pts)
    route: list[list[int]] = []
    curr: list[int] = []
    for k in range(len(pts)):
        if curr:
            found = [o for o in curr if o in lanes.inside[k]]
            if not found and len(curr) == 1:
                found = [o for o in map_data.lanes[curr[0]].successors if o in lanes.inside[k]]
            curr = found
        if not curr:
            curr = lanes.search(k)
            if (k > 1 and route[-1] and lanes.is_connector(route[-1][0])
                    and ((curr and lanes.is_connector(curr[0])) or (not curr and crossing[k]))):
                point = shapely.Point(pts[k])
                near = [o for o in route[-1] if map_data.lanes[o].polygon.distance(point) < KEEP_CONNECTOR_M]
                if near:
                    curr = near
        route.append(curr)
    return _remove_extra_lane_connectors(map_data, route)


def simplify_route(route: list[list[int]]) -> list[list[int]]:
    """nuPlan's `get_route_simplified`: the non-empty steps that share no object with the step kept before."""
    steps = [r for r in route if r]
    if not steps:
        return []
    out = [steps[0]]
    for r in steps[1:]:
        if not set(out[-1]) & set(r):
            out.append(r)
    return out


@dataclass
class RouteBlock:
    """One roadblock of the expert's route and the baseline nuPlan measures in it (its first lane's)."""

    roadblock: str
    lane_id: int
    polygon: shapely.Geometry
    baseline: shapely.LineString


def route_blocks(map_data: MapData, simplified: list[list[int]]) -> list[RouteBlock]:
    """nuPlan's `get_route_baseline_roadblock_linkedlist`: one block per change of roadblock."""
    rb_of = lane_roadblocks(map_data)
    out: list[RouteBlock] = []
    polygons: dict[str, shapely.Geometry] = {}
    for step in simplified:
        rb = rb_of[step[0]]
        if out and out[-1].roadblock == rb:
            continue
        if rb not in polygons:  # as the adapter builds it: the union of its lanes, in the grouping's order
            members = [i for i, r in rb_of.items() if r == rb]
            polygons[rb] = shapely.union_all([map_data.lanes[i].polygon for i in members]).buffer(0)
        out.append(RouteBlock(rb, step[0], polygons[rb], shapely.LineString(map_data.lanes[step[0]].centerline)))
    return out


def _locate(line: shapely.LineString, xy) -> float:
    return float(shapely.line_locate_point(line, shapely.Point(xy)))


def progress_per_step(blocks: list[RouteBlock], centers: np.ndarray) -> np.ndarray:
    """nuPlan's `PerFrameProgressAlongRouteComputer`: progress `(S,)` of centres `(S, 2)` along the blocks
    (0 at the first step; see the module doc)."""
    pts = np.asarray(centers, dtype=np.float64)[:, :2]
    out = np.zeros(len(pts))
    if not blocks or len(pts) == 0:
        return out
    points = shapely.points(pts)
    # Every pose against every block at once: strict containment and the arc length along its baseline.
    inside = np.array([shapely.contains_xy(b.polygon, pts[:, 0], pts[:, 1]) for b in blocks]).reshape(len(blocks), -1)
    along = np.array([shapely.line_locate_point(b.baseline, points) for b in blocks]).reshape(len(blocks), -1)
    first = [np.asarray(b.baseline.coords[0]) for b in blocks]
    last = [np.asarray(b.baseline.coords[-1]) for b in blocks]
    cur, prev_s = 0, float(along[0, 0])
    for k in range(1, len(pts)):
        if inside[cur, k]:
            out[k] = along[cur, k] - prev_s
            prev_s = float(along[cur, k])
            continue
        skipped_progress, skipped = 0.0, None
        nxt = cur + 1
        while nxt < len(blocks):
            if inside[nxt, k]:
                in_prev = blocks[cur].baseline.length - prev_s
                in_new = along[nxt, k] - _locate(blocks[nxt].baseline, last[cur])
                out[k] = in_prev + in_new + skipped_progress
                cur, prev_s = nxt, float(along[nxt, k])
                break
            if nxt + 1 >= len(blocks):
                break
            # nxt is skipped: its baseline from the previous block's end to the following block's start
            start = last[skipped] if skipped is not None else last[cur]
            line = blocks[nxt].baseline
            skipped_progress += _locate(line, first[nxt + 1]) - _locate(line, start)
            skipped, nxt = nxt, nxt + 1
    return out


def progress_from_states(map_data: MapData, route: Route, ego_states: np.ndarray, expert_states: np.ndarray,
                         vehicle: VehicleParameters = PACIFICA, expert_valid: np.ndarray | None = None,
                         min_ratio: float = MIN_PROGRESS_RATIO, goal_polygons: list | None = None) -> ProgressResult:
    """Progress of ego states `(S, 11)` against the expert `(T, 11)` (its valid rows) along the route;
    without an expert, against the route distance to the goal region `goal_polygons` (see the module doc)."""
    ego_c = ego_centers(ego_states, vehicle)
    if expert_valid is not None:
        expert_states = expert_states[np.asarray(expert_valid, bool)]
    if len(expert_states) < 2:
        # No expert to compare with (CommonRoad: a planning problem, no logged ego). With a goal, the
        # reference progress is the route distance from the start to where the route enters the goal
        # region: reaching the region scores 1 (its centroid may lie far inside it, or beside the route).
        # With neither (nuPlan: no expert route) the ego gets the score.
        ego_p = progress_along_route(ego_c, route, _on_route(map_data, route, ego_c, LaneLookup(map_data)))
        entry = goal_entry_s(route, goal_polygons)
        if entry is None and route.goal is None:
            return ProgressResult(1.0, ego_p, 0.0, 1.0)
        if entry is None:
            entry = route.project(route.goal[:2])[0]
        goal_p = entry - route.project(ego_c[0, :2])[0]
        ratio = progress_ratio(ego_p, goal_p)
        return ProgressResult(ratio, ego_p, goal_p, float(ratio >= min_ratio))
    exp_c = ego_centers(expert_states, vehicle)
    return progress_against_expert(map_data, ego_c, exp_c, min_ratio)


def progress_against_expert(map_data: MapData, ego_centers_xy: np.ndarray, expert_centers_xy: np.ndarray,
                            min_ratio: float = MIN_PROGRESS_RATIO) -> ProgressResult:
    """nuPlan's metric on centre positions: the ego's `(S, 2)` and the expert's `(T, 2)` (see the module doc)."""
    blocks = route_blocks(map_data, simplify_route(expert_route(map_data, expert_centers_xy)))
    if not blocks:  # the expert is in no lane / connector: nuPlan has no route and gives the score
        return ProgressResult(1.0, 0.0, 0.0, 1.0)
    ego_p = float(np.sum(progress_per_step(blocks, ego_centers_xy)))
    exp_p = float(np.sum(progress_per_step(blocks, expert_centers_xy)))
    ratio = progress_ratio(ego_p, exp_p)
    return ProgressResult(ratio, ego_p, exp_p, float(ratio >= min_ratio))


def ego_progress_along_expert_route(history, scenario, expert_frames: int | None = None) -> ProgressResult:
    """Progress metrics of a SimulationHistory against its scenario's expert over the simulated frames
    (`expert_frames` of them from the start when given: nuPlan's expert spans every iteration, its ego one
    fewer, see engine.nuplan_span)."""
    lo = scenario.start_index
    hi = lo + (len(history.times) if expert_frames is None else int(expert_frames))
    goal = scenario.metadata.get("goal") if isinstance(scenario.metadata, dict) else None
    polygons = goal.get("polygons") if isinstance(goal, dict) else None
    return progress_from_states(scenario.map, scenario.route, history.ego_states, scenario.ego_states[lo:hi],
                                scenario.vehicle, scenario.ego_valid[lo:hi], goal_polygons=polygons)
