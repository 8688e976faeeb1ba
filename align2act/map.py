"""The map of a scenario: lane graph, stop lines, crosswalks, drivable area (global frame)."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import shapely

from .core.jit import jit
from .core.polyline import polyline_arclength, polyline_headings  # noqa: F401 (re-exported for the map's users)
from .types import BoundaryType
from .validation import as_array, check_positive


@dataclass
class Lane:
    """One lane or lane connector. Polylines are `(P, 2)` in the global frame, ordered along travel."""

    id: int
    centerline: np.ndarray
    left_boundary: np.ndarray
    right_boundary: np.ndarray
    speed_limit: float = float("nan")  # m/s; nan = unknown
    predecessors: tuple[int, ...] = ()
    successors: tuple[int, ...] = ()
    left_neighbor: int | None = None
    right_neighbor: int | None = None
    left_boundary_type: BoundaryType = BoundaryType.DASHED
    right_boundary_type: BoundaryType = BoundaryType.DASHED
    is_intersection: bool = False  # a connector inside an intersection
    turn: str = "straight"  # straight | left | right | u_turn

    def __post_init__(self) -> None:
        where = f"lane {self.id}"
        self.id = int(self.id)
        self.centerline = as_array(f"{where}.centerline", self.centerline, (None, 2))
        self.left_boundary = as_array(f"{where}.left_boundary", self.left_boundary, (None, 2))
        self.right_boundary = as_array(f"{where}.right_boundary", self.right_boundary, (None, 2))
        if len(self.centerline) < 2:
            raise ValueError(f"{where}.centerline: needs at least 2 points, got {len(self.centerline)}")
        self.speed_limit = float(self.speed_limit)
        if not np.isnan(self.speed_limit) and not self.speed_limit > 0:
            raise ValueError(f"{where}.speed_limit: must be > 0 m/s or nan, got {self.speed_limit!r}")
        self.predecessors = tuple(int(i) for i in self.predecessors)
        self.successors = tuple(int(i) for i in self.successors)
        self.left_boundary_type = BoundaryType(self.left_boundary_type)
        self.right_boundary_type = BoundaryType(self.right_boundary_type)
        if self.turn not in ("straight", "left", "right", "u_turn"):
            raise ValueError(f"{where}.turn: unknown turn {self.turn!r}")

    @cached_property
    def length(self) -> float:
        return float(polyline_arclength(self.centerline)[-1])

    @cached_property
    def polygon(self) -> shapely.Polygon:
        """Lane surface between its boundaries."""
        ring = np.concatenate([self.left_boundary, self.right_boundary[::-1]])
        poly = shapely.Polygon(ring)
        return poly if poly.is_valid else shapely.make_valid(poly).buffer(0)


@dataclass
class StopLine:
    """A stop line `(2, 2)` [start, end] that controls the lanes in `lane_ids` (the lanes it stops)."""

    id: int
    line: np.ndarray
    lane_ids: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        self.id = int(self.id)
        self.line = as_array(f"stop_line {self.id}.line", self.line, (2, 2))
        self.lane_ids = tuple(int(i) for i in self.lane_ids)


@dataclass
class MapArea:
    """A typed polygon `(P, 2)`: crosswalk, pickup_dropoff, carpark, intersection, walkway."""

    id: int
    kind: str
    polygon: np.ndarray

    def __post_init__(self) -> None:
        self.id = int(self.id)
        self.polygon = as_array(f"area {self.id} ({self.kind}).polygon", self.polygon, (None, 2))
        if len(self.polygon) < 3:
            raise ValueError(f"area {self.id} ({self.kind}).polygon: needs at least 3 points, got {len(self.polygon)}")


@dataclass
class MapData:
    """Everything static about a scenario's world."""

    lanes: dict[int, Lane]
    stop_lines: list[StopLine] = field(default_factory=list)
    areas: list[MapArea] = field(default_factory=list)
    drivable_area: list[np.ndarray] = field(default_factory=list)  # polygons (P, 2); empty = union of lanes
    default_speed_limit: float = 13.41  # m/s (30 mph), used where a lane has none

    def __post_init__(self) -> None:
        if not isinstance(self.lanes, dict):
            self.lanes = {lane.id: lane for lane in self.lanes}
        for key, lane in self.lanes.items():
            if key != lane.id:
                raise ValueError(f"map.lanes: key {key} holds lane with id {lane.id}")
        lane_ids = set(self.lanes)
        for lane in self.lanes.values():
            for ref in (*lane.predecessors, *lane.successors, lane.left_neighbor, lane.right_neighbor):
                if ref is not None and ref not in lane_ids:
                    raise ValueError(f"lane {lane.id}: refers to unknown lane id {ref}")
        for sl in self.stop_lines:
            for ref in sl.lane_ids:
                if ref not in lane_ids:
                    raise ValueError(f"stop_line {sl.id}.lane_ids: unknown lane id {ref}")
        self.drivable_area = [as_array(f"map.drivable_area[{i}]", p, (None, 2))
                              for i, p in enumerate(self.drivable_area)]
        check_positive("map.default_speed_limit", np.array([self.default_speed_limit]))

    def speed_limit(self, lane_id: int) -> float:
        limit = self.lanes[lane_id].speed_limit
        return self.default_speed_limit if np.isnan(limit) else limit

    @property
    def crosswalks(self) -> list[MapArea]:
        return [a for a in self.areas if a.kind == "crosswalk"]

    @cached_property
    def drivable_geometry(self) -> shapely.Geometry:
        """Union of the drivable polygons (or of the lane surfaces when none are given)."""
        if self.drivable_area:
            polys = [shapely.Polygon(p).buffer(0) for p in self.drivable_area]
        else:
            polys = [lane.polygon for lane in self.lanes.values()]
        geom = shapely.union_all(polys)
        shapely.prepare(geom)
        return geom

    @cached_property
    def lane_ids_array(self) -> np.ndarray:
        return np.array(sorted(self.lanes), dtype=np.int64)

    @cached_property
    def _lane_tree(self) -> tuple[shapely.STRtree, list[int]]:
        ids = [int(i) for i in self.lane_ids_array]
        return shapely.STRtree([self.lanes[i].polygon for i in ids]), ids

    @cached_property
    def _lane_polygons(self) -> np.ndarray:
        """The lane surfaces in `_lane_tree` order, prepared for repeated point queries."""
        polys = np.array(self._lane_tree[0].geometries)
        shapely.prepare(polys)
        return polys

    def lanes_containing(self, point: np.ndarray) -> list[int]:
        """Ids of the lanes whose surface contains the point `(2,)` (touching counts), in the tree's order.
        The surfaces' boxes first (the tree's candidates: one compiled scan of a few boxes costs less than a
        point object and a tree query), then each prepared surface (a predicate query of the tree prepares
        the query point instead, ~3x slower for one point)."""
        boxes, rank = self._lane_boxes
        x, y = float(point[0]), float(point[1])
        hits = np.empty(rank.size, np.int64)
        hits = hits[:_boxes_containing(boxes, x, y, hits)]
        if hits.size > 1:
            hits = hits[np.argsort(rank[hits])]
        if hits.size:
            hits = hits[shapely.intersects_xy(self._lane_polygons[hits], x, y)]
        ids = self._lane_tree[1]
        return [ids[i] for i in hits]

    @cached_property
    def _lane_boxes(self) -> tuple[np.ndarray, np.ndarray]:
        """The lane surfaces' bounding boxes (L, 4) in `_lane_tree` order, and each one's rank in the order the
        tree's queries return their hits (its leaves' order, depth first: a query of the whole map's box
        lists every leaf in it)."""
        polys = self._lane_polygons
        rank = np.empty(len(polys), np.int64)
        if len(polys):
            rank[self._lane_tree[0].query(shapely.box(*shapely.total_bounds(polys)))] = np.arange(len(polys))
        return np.ascontiguousarray(shapely.bounds(polys).reshape(-1, 4)), rank

    def nearest_lane(self, pose: np.ndarray, heading_weight: float = 2.0) -> int:
        """The lane closest to a pose `(3,)`: lateral distance plus a heading-misalignment penalty (m/rad).
        Per lane, its centerline vertex nearest the pose (the first of equals) and that vertex's heading; ties
        between lanes go to the first in `lanes` order; -1 when no cost is finite (an empty map, a NaN pose)."""
        pts, headings, starts, ids = self._centerline_vertices
        if not ids:
            return -1
        d = np.linalg.norm(pts - pose[:2], axis=1)
        dmin = np.minimum.reduceat(d, starts)                     # (L,) each lane's nearest distance
        hits = np.flatnonzero(d == np.repeat(dmin, np.diff(np.append(starts, d.size))))
        first = hits[np.minimum(np.searchsorted(hits, starts), max(hits.size - 1, 0))] if hits.size else starts
        heading = headings[first]
        diff = np.abs(np.arctan2(np.sin(pose[2] - heading), np.cos(pose[2] - heading)))
        cost = dmin + heading_weight * diff
        cost = np.where(cost < np.inf, cost, np.inf)              # NaN (a NaN pose) never wins
        best = int(np.argmin(cost))
        return ids[best] if cost[best] < np.inf else -1

    @cached_property
    def _centerline_vertices(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[int]]:
        """Every lane's centerline vertices (M, 2) and their headings (M,) end to end in `lanes` order, each
        lane's first row (L,), and the lane ids: nearest_lane's one pass over the whole map."""
        lanes = list(self.lanes.values())
        if not lanes:
            return np.zeros((0, 2)), np.zeros(0), np.zeros(0, np.int64), []
        sizes = [lane.centerline.shape[0] for lane in lanes]
        starts = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
        return (np.concatenate([lane.centerline for lane in lanes]),
                np.concatenate([polyline_headings(lane.centerline) for lane in lanes]), starts,
                [lane.id for lane in lanes])


def lane_roadblocks(map_data: MapData) -> dict[int, str]:
    """Our lane id -> its roadblock id, nuPlan's lane groups derived from our lane graph.

    Lanes outside intersections linked as left / right neighbours form one roadblock ("rb<smallest lane id>");
    connectors (lanes with `is_intersection`) with the same incoming and outgoing roadblocks form one roadblock
    connector ("rbc<smallest id>"). The nuPlan map adapter and the progress metric share this grouping."""
    lanes = map_data.lanes
    out: dict[int, str] = {}
    seen: set[int] = set()
    for i in sorted(lanes):
        if i in seen or lanes[i].is_intersection:
            continue
        group, todo = [], [i]
        while todo:
            j = todo.pop()
            if j in seen or j not in lanes or lanes[j].is_intersection:
                continue
            seen.add(j)
            group.append(j)
            todo += [n for n in (lanes[j].left_neighbor, lanes[j].right_neighbor) if n is not None]
        for j in group:
            out[j] = f"rb{min(group)}"
    connectors: dict[tuple, list[int]] = {}
    for i in sorted(lanes):
        if lanes[i].is_intersection:
            key = (tuple(sorted({out.get(p, f"c{p}") for p in lanes[i].predecessors})),
                   tuple(sorted({out.get(s, f"c{s}") for s in lanes[i].successors})))
            connectors.setdefault(key, []).append(i)
    for group in connectors.values():
        for j in group:
            out[j] = f"rbc{min(group)}"
    return out


@jit
def _boxes_containing(boxes, x, y, out):
    """Indices of the boxes (L, 4: x min, y min, x max, y max) that contain (x, y), touching counts (the
    tree's envelope test), into out in ascending order; their count (a compiled loop; also its reference)."""
    n = 0
    for i in range(boxes.shape[0]):
        if boxes[i, 0] <= x <= boxes[i, 2] and boxes[i, 1] <= y <= boxes[i, 3]:
            out[n] = i
            n += 1
    return n
