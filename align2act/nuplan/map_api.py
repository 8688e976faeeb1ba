"""Our MapData as a nuPlan `AbstractMap` (vector layers): what nuPlan's planners, observations and metrics
read of a map, for our scenarios inside nuplan-devkit.

Layers: LANE (our lanes outside intersections), LANE_CONNECTOR (ours inside one), ROADBLOCK /
ROADBLOCK_CONNECTOR (derived, see below), STOP_LINE (each of our stop lines as a 0.5 m strip, which the
importer reads back as the same segment; nuPlan attaches it to the connectors that start at it),
CROSSWALK / INTERSECTION / WALKWAYS / CARPARK_AREA / PUDO (our areas), DRIVABLE_AREA (our drivable
polygons, else the lane surfaces). Ids are strings of our ids.

Roadblocks: lanes linked as left / right neighbours form one roadblock ("rb<smallest lane id>"); connectors
with the same incoming and outgoing roadblocks form one roadblock connector ("rbc<smallest id>"). Our maps
have no raster layers: the raster calls raise NotImplementedError, as nuPlan's own maps do for a missing layer.
"""

from __future__ import annotations

from functools import cached_property
from typing import Any

import numpy as np
import shapely
from nuplan.common.actor_state.state_representation import Point2D, StateSE2
from nuplan.common.maps import abstract_map_objects as amo
from nuplan.common.maps.abstract_map import AbstractMap
from nuplan.common.maps.maps_datatypes import (
    IntersectionType,
    LaneConnectorType,
    SemanticMapLayer,
    StopLineType,
)

from ..core.polyline import polyline_arclength, polyline_headings
from ..map import Lane, MapData, lane_roadblocks

AREA_LAYERS = {"crosswalk": SemanticMapLayer.CROSSWALK, "intersection": SemanticMapLayer.INTERSECTION,
               "walkway": SemanticMapLayer.WALKWAYS, "carpark": SemanticMapLayer.CARPARK_AREA,
               "pickup_dropoff": SemanticMapLayer.PUDO}
TURNS = {"straight": LaneConnectorType.STRAIGHT, "left": LaneConnectorType.LEFT, "right": LaneConnectorType.RIGHT,
         "u_turn": LaneConnectorType.UTURN}
STOP_LINE_HALF_WIDTH = 0.25


class Polyline(amo.PolylineMapObject):
    """A polyline `(P, 2)` with nuPlan's path queries (headings from the segments)."""

    def __init__(self, path_id: str, points: np.ndarray):
        super().__init__(path_id)
        self._xy = np.asarray(points, dtype=np.float64)
        self._s = polyline_arclength(self._xy)
        self._h = polyline_headings(self._xy)

    @cached_property
    def linestring(self) -> shapely.LineString:
        return shapely.LineString(self._xy)

    @property
    def length(self) -> float:
        return float(self._s[-1])

    @cached_property
    def discrete_path(self) -> list[StateSE2]:
        return [StateSE2(float(x), float(y), float(h)) for (x, y), h in zip(self._xy, self._h)]

    def get_nearest_arc_length_from_position(self, point: Point2D) -> float:
        return float(self.linestring.project(shapely.Point(point.x, point.y)))

    def get_nearest_pose_from_position(self, point: Point2D) -> StateSE2:
        s = self.get_nearest_arc_length_from_position(point)
        p = self.linestring.interpolate(s)
        k = int(np.clip(np.searchsorted(self._s, s, side="right") - 1, 0, len(self._xy) - 2))
        h = float(np.arctan2(*(self._xy[k + 1] - self._xy[k])[::-1]))
        return StateSE2(float(p.x), float(p.y), h)

    def get_curvature_at_arc_length(self, arc_length: float) -> float:
        h = np.unwrap(self._h)
        ds = np.gradient(self._s)
        kappa = np.gradient(h) / np.where(ds > 1e-9, ds, 1e-9)
        return float(np.interp(arc_length, self._s, kappa))


class _Polygon(amo.PolygonMapObject):
    def __init__(self, obj_id: str, polygon: shapely.Geometry):
        super().__init__(obj_id)
        self._polygon = polygon

    @property
    def polygon(self) -> shapely.Polygon:
        return self._polygon


class MapArea(_Polygon):
    """A crosswalk, walkway, carpark, pick-up / drop-off area or drivable-area polygon."""


class Intersection(amo.Intersection):
    def __init__(self, obj_id: str, polygon: shapely.Polygon, owner: NuplanMapAdapter):
        super().__init__(obj_id, IntersectionType.DEFAULT)
        self._polygon, self._owner = polygon, owner

    @property
    def polygon(self) -> shapely.Polygon:
        return self._polygon

    @property
    def interior_edges(self) -> list:
        return [rb for rb in self._owner._roadblock_connectors.values() if rb.polygon.intersects(self._polygon)]

    @property
    def incoming_edges(self) -> list:
        """The lanes (outside the intersection) that lead into one of its connectors."""
        out = {}
        for rb in self.interior_edges:
            for conn in rb.interior_edges:
                for e in conn.incoming_edges:
                    if isinstance(e, NuplanLane):
                        out[e.id] = e
        return [out[k] for k in sorted(out)]

    @property
    def is_signaled(self) -> bool:
        return any(c.has_traffic_lights() for rb in self.interior_edges for c in rb.interior_edges)


class StopLine(amo.StopLine):
    def __init__(self, obj_id: str, line: np.ndarray, lane_ids: tuple[int, ...], owner: NuplanMapAdapter):
        super().__init__(obj_id, StopLineType.TRAFFIC_LIGHT)
        self._polygon = shapely.LineString(line).buffer(STOP_LINE_HALF_WIDTH, cap_style="flat")
        self.lane_ids = lane_ids
        self._owner = owner

    @property
    def polygon(self) -> shapely.Polygon:
        return self._polygon

    @property
    def layer_type(self) -> StopLineType:
        return self.stop_line_type

    @property
    def intersection_from(self):
        return None

    @property
    def parent(self):
        for lid in self.lane_ids:
            return self._owner._lane_objects[lid].parent
        return None


class _LaneMixin:
    """The lane-graph edge of one of our lanes (shared by Lane and LaneConnector)."""

    def _setup(self, lane: Lane, owner: NuplanMapAdapter) -> None:
        self._lane, self._owner = lane, owner

    @property
    def polygon(self) -> shapely.Polygon:
        return self._lane.polygon

    @property
    def incoming_edges(self) -> list:
        return [self._owner._lane_objects[i] for i in self._lane.predecessors]

    @property
    def outgoing_edges(self) -> list:
        return [self._owner._lane_objects[i] for i in self._lane.successors]

    @property
    def parallel_edges(self) -> list:
        return [e for e in self.parent.interior_edges if e.id != self.id]

    @cached_property
    def baseline_path(self) -> Polyline:
        return Polyline(f"{self.id}", self._lane.centerline)

    @cached_property
    def left_boundary(self) -> Polyline:
        return Polyline(f"{self.id}l", self._lane.left_boundary)

    @cached_property
    def right_boundary(self) -> Polyline:
        return Polyline(f"{self.id}r", self._lane.right_boundary)

    @property
    def speed_limit_mps(self) -> float | None:
        return None if np.isnan(self._lane.speed_limit) else float(self._lane.speed_limit)

    def get_roadblock_id(self) -> str:
        return self._owner._roadblock_id_of[self._lane.id]

    @property
    def parent(self):
        return self._owner._roadblock_object(self.get_roadblock_id())

    @property
    def stop_lines(self) -> list:
        """nuPlan puts a stop line on the connectors that start at it; ours names the lanes it stops (the
        approach lanes, or the connector itself): a connector gets those of itself and of its predecessors."""
        ids = {self._lane.id, *self._lane.predecessors}
        return [s for s in self._owner._stop_lines.values() if ids & set(s.lane_ids)]

    def has_traffic_lights(self) -> bool:
        return self._lane.id in self._owner.light_lane_ids

    def is_left_of(self, other) -> bool:
        return self._lane.right_neighbor is not None and str(self._lane.right_neighbor) == other.id

    def is_right_of(self, other) -> bool:
        return self._lane.left_neighbor is not None and str(self._lane.left_neighbor) == other.id

    def get_width_left_right(self, point: Point2D, include_outside: bool = False) -> tuple[float, float]:
        p = shapely.Point(point.x, point.y)
        pose = self.baseline_path.get_nearest_pose_from_position(point)
        on = shapely.Point(pose.x, pose.y)
        return (float(self.left_boundary.linestring.distance(on)), float(self.right_boundary.linestring.distance(on))) \
            if include_outside or self.polygon.contains(p) else (float("nan"), float("nan"))

    def oriented_distance(self, point: Point2D) -> float:
        return float(self.polygon.distance(shapely.Point(point.x, point.y)))


class NuplanLane(_LaneMixin, amo.Lane):
    def __init__(self, lane: Lane, owner: NuplanMapAdapter):
        amo.Lane.__init__(self, str(lane.id))
        self._setup(lane, owner)

    @property
    def adjacent_edges(self) -> tuple:
        objs = self._owner._lane_objects
        return tuple(objs.get(i) if i is not None else None for i in (self._lane.left_neighbor,
                                                                       self._lane.right_neighbor))

    def index(self) -> int:
        return 0

    def has_traffic_lights(self) -> bool:
        return False

    @property
    def stop_lines(self) -> list:
        return []


class NuplanLaneConnector(_LaneMixin, amo.LaneConnector):
    def __init__(self, lane: Lane, owner: NuplanMapAdapter):
        amo.LaneConnector.__init__(self, str(lane.id))
        self._setup(lane, owner)

    @property
    def turn_type(self) -> LaneConnectorType:
        return TURNS[self._lane.turn]


class RoadBlock(amo.RoadBlockGraphEdgeMapObject):
    """A roadblock (or roadblock connector) over a group of our lanes."""

    def __init__(self, obj_id: str, lane_ids: list[int], owner: NuplanMapAdapter):
        super().__init__(obj_id)
        self.lane_ids, self._owner = lane_ids, owner

    @cached_property
    def polygon(self) -> shapely.Polygon:
        return shapely.union_all([self._owner.map.lanes[i].polygon for i in self.lane_ids]).buffer(0)

    def _linked(self, attr: str) -> list:
        ids = {self._owner._roadblock_id_of[j] for i in self.lane_ids for j in getattr(self._owner.map.lanes[i], attr)}
        ids.discard(self.id)
        return [self._owner._roadblock_object(r) for r in sorted(ids)]

    @property
    def incoming_edges(self) -> list:
        return self._linked("predecessors")

    @property
    def outgoing_edges(self) -> list:
        return self._linked("successors")

    @property
    def parallel_edges(self) -> list:
        return []

    @property
    def interior_edges(self) -> list:
        return [self._owner._lane_objects[i] for i in self.lane_ids]

    @property
    def children_stop_lines(self) -> list:
        ids = set(self.lane_ids)
        return [s for s in self._owner._stop_lines.values() if ids & set(s.lane_ids)]


class NuplanMapAdapter(AbstractMap):
    """Our MapData as a nuPlan AbstractMap. `light_lane_ids`: the lanes whose connector has a traffic light
    (our scenario's light timeline columns)."""

    def __init__(self, map_data: MapData, name: str = "align2act", light_lane_ids: Any = ()):
        self.map = map_data
        self._name = name
        self.light_lane_ids = {int(i) for i in light_lane_ids if int(i) in map_data.lanes
                               and map_data.lanes[int(i)].is_intersection}
        self._roadblock_id_of = lane_roadblocks(map_data)
        self._lane_objects = {i: (NuplanLaneConnector(ln, self) if ln.is_intersection else NuplanLane(ln, self))
                              for i, ln in map_data.lanes.items()}
        groups: dict[str, list[int]] = {}
        for i, rb in self._roadblock_id_of.items():
            groups.setdefault(rb, []).append(i)
        self._roadblocks = {rb: RoadBlock(rb, ids, self) for rb, ids in groups.items() if rb.startswith("rb") and
                            not rb.startswith("rbc")}
        self._roadblock_connectors = {rb: RoadBlock(rb, ids, self) for rb, ids in groups.items()
                                      if rb.startswith("rbc")}
        self._stop_lines = {str(s.id): StopLine(str(s.id), s.line, s.lane_ids, self) for s in map_data.stop_lines}
        areas: dict[SemanticMapLayer, dict[str, Any]] = {layer: {} for layer in AREA_LAYERS.values()}
        for a in map_data.areas:
            layer = AREA_LAYERS.get(a.kind)
            if layer is None:
                continue
            poly = shapely.Polygon(a.polygon).buffer(0)
            obj = Intersection(str(a.id), poly, self) if layer == SemanticMapLayer.INTERSECTION \
                else MapArea(str(a.id), poly)
            areas[layer][str(a.id)] = obj
        drivable = [shapely.Polygon(p).buffer(0) for p in map_data.drivable_area] or \
            [g for g in getattr(map_data.drivable_geometry, "geoms", [map_data.drivable_geometry])]
        areas[SemanticMapLayer.DRIVABLE_AREA] = {str(k + 1): MapArea(str(k + 1), g) for k, g in enumerate(drivable)}
        self._layers: dict[SemanticMapLayer, dict[str, Any]] = {
            SemanticMapLayer.LANE: {str(i): o for i, o in self._lane_objects.items() if isinstance(o, NuplanLane)},
            SemanticMapLayer.LANE_CONNECTOR: {str(i): o for i, o in self._lane_objects.items()
                                              if isinstance(o, NuplanLaneConnector)},
            SemanticMapLayer.ROADBLOCK: self._roadblocks,
            SemanticMapLayer.ROADBLOCK_CONNECTOR: self._roadblock_connectors,
            SemanticMapLayer.STOP_LINE: self._stop_lines, **areas}
        self._trees: dict[SemanticMapLayer, tuple] = {}

    # -- lookups -----------------------------------------------------------------------------------

    def roadblock_ids(self, lane_ids: Any) -> list[str]:
        """The roadblock ids (in order, without repeats) of a chain of our lane ids (a route)."""
        out: list[str] = []
        for i in lane_ids:
            rb = self._roadblock_id_of.get(int(i))
            if rb is not None and (not out or out[-1] != rb) and rb not in out:
                out.append(rb)
        return out

    def _roadblock_object(self, rb: str) -> RoadBlock:
        return self._roadblock_connectors[rb] if rb.startswith("rbc") else self._roadblocks[rb]

    def _tree(self, layer: SemanticMapLayer) -> tuple[shapely.STRtree | None, list[Any]]:
        if layer not in self._trees:
            objs = list(self._layer(layer).values())
            self._trees[layer] = (shapely.STRtree([o.polygon for o in objs]) if objs else None, objs)
        return self._trees[layer]

    def _layer(self, layer: SemanticMapLayer) -> dict[str, Any]:
        if layer not in self._layers:
            raise ValueError(f"map {self._name}: layer {getattr(layer, 'name', layer)} is not available "
                             f"(available: {', '.join(k.name for k in self._layers)})")
        return self._layers[layer]

    # -- AbstractMap -------------------------------------------------------------------------------

    @property
    def map_name(self) -> str:
        return self._name

    def get_available_map_objects(self) -> list[SemanticMapLayer]:
        return list(self._layers)

    def get_available_raster_layers(self) -> list[SemanticMapLayer]:
        return []

    def get_raster_map_layer(self, layer: SemanticMapLayer):
        raise NotImplementedError(f"map {self._name}: no raster layers")

    def get_raster_map(self, layers):
        raise NotImplementedError(f"map {self._name}: no raster layers")

    def get_all_map_objects(self, point: Point2D, layer: SemanticMapLayer) -> list:
        tree, objs = self._tree(layer)
        if tree is None:
            return []
        return [objs[i] for i in sorted(tree.query(shapely.Point(point.x, point.y), predicate="intersects"))]

    def get_one_map_object(self, point: Point2D, layer: SemanticMapLayer):
        found = self.get_all_map_objects(point, layer)
        return found[0] if found else None

    def is_in_layer(self, point: Point2D, layer: SemanticMapLayer) -> bool:
        return bool(self.get_all_map_objects(point, layer))

    def get_proximal_map_objects(self, point: Point2D, radius: float, layers: list[SemanticMapLayer]) -> dict:
        region = shapely.Point(point.x, point.y).buffer(radius)
        out = {}
        for layer in layers:
            tree, objs = self._tree(layer)
            out[layer] = [] if tree is None else [objs[i] for i in sorted(tree.query(region, predicate="intersects"))]
        return out

    def get_map_object(self, object_id: str, layer: SemanticMapLayer):
        return self._layer(layer).get(str(object_id))

    # nuPlan's NuPlanMap has these private lookups and tuplan_garage's PDM planners call them (its roadblock
    # breadth-first search, when the route has gaps or the ego starts off it): the object, or None.
    def _get_roadblock(self, roadblock_id: str) -> RoadBlock | None:
        return self._roadblocks.get(str(roadblock_id))

    def _get_roadblock_connector(self, roadblock_connector_id: str) -> RoadBlock | None:
        return self._roadblock_connectors.get(str(roadblock_connector_id))

    def get_distance_to_nearest_map_object(self, point: Point2D, layer: SemanticMapLayer) -> tuple[str | None, float]:
        tree, objs = self._tree(layer)
        if tree is None:
            return None, float("inf")
        p = shapely.Point(point.x, point.y)
        i = int(tree.nearest(p))
        return objs[i].id, float(objs[i].polygon.distance(p))

    def get_distance_to_nearest_raster_layer(self, point: Point2D, layer: SemanticMapLayer) -> float:
        raise NotImplementedError(f"map {self._name}: no raster layers")

    def get_distances_matrix_to_nearest_map_object(self, points: list[Point2D], layer: SemanticMapLayer):
        tree, objs = self._tree(layer)
        if tree is None:
            return None
        geoms = [o.polygon for o in objs]
        return np.array([min(g.distance(shapely.Point(p.x, p.y)) for g in geoms) for p in points])

    def initialize_all_layers(self) -> None:
        for layer in self._layers:
            self._tree(layer)
