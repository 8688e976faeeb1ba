"""drivable_area_compliance: 0 when any ego corner is 0.3 m or more outside the drivable area, at any step.

As nuPlan: a corner inside a lane (or the drivable area) is fine; a corner outside is "far" when it lies at
least `max_violation` from the drivable area and from the lane of the ego centre."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import shapely

from ..map import MapData
from ..vehicle import PACIFICA, VehicleParameters
from .geometry import ego_corners

MAX_VIOLATION_M = 0.3


@dataclass
class DrivableResult:
    """score 1/0; max_outside_m: largest corner distance outside; outside (S, 4): corner distance (m, 0 inside)."""

    score: float
    max_outside_m: float
    first_violation: int | None
    outside: np.ndarray = field(repr=False)


def corner_outside_distances(map_data: MapData, corners: np.ndarray,
                             driven_lane: np.ndarray | None = None) -> np.ndarray:
    """Distance `(S, 4)` of each corner `(S, 4, 2)` outside the drivable surface (0 inside), counting the
    lane of the ego centre `driven_lane (S,)` as drivable (nuPlan's check against the centre's lane)."""
    s = corners.shape[0]
    pts = shapely.points(corners.reshape(-1, 2))
    geom = map_data.drivable_geometry
    d = np.asarray(shapely.distance(geom, pts), dtype=np.float64)
    if map_data.drivable_area and np.any(d > 0):
        # Explicit drivable polygons may not cover every lane: the lanes count as drivable too.
        lanes = shapely.union_all([lane.polygon for lane in map_data.lanes.values()]) if map_data.lanes else None
        if lanes is not None:
            d = np.minimum(d, np.asarray(shapely.distance(lanes, pts), dtype=np.float64))
    d = d.reshape(s, 4)
    if driven_lane is not None:
        for k in np.nonzero(np.any(d > 0, axis=1) & (np.asarray(driven_lane) >= 0))[0]:
            poly = map_data.lanes[int(driven_lane[k])].polygon
            d[k] = np.minimum(d[k], shapely.distance(poly, shapely.points(corners[k])))
    return d


def drivable_from_states(map_data: MapData, ego_states: np.ndarray, vehicle: VehicleParameters = PACIFICA,
                         driven_lane: np.ndarray | None = None,
                         max_violation: float = MAX_VIOLATION_M) -> DrivableResult:
    """drivable_area_compliance of ego states `(S, 11)`."""
    d = corner_outside_distances(map_data, ego_corners(ego_states, vehicle), driven_lane)
    far = np.any(d >= max_violation, axis=1)
    first = int(np.argmax(far)) if np.any(far) else None
    return DrivableResult(float(first is None), float(d.max()) if d.size else 0.0, first, d)


def drivable_area_compliance(history, scenario, context=None) -> DrivableResult:
    """drivable_area_compliance of a SimulationHistory."""
    lanes = context.driven_lane if context is not None else None
    return drivable_from_states(scenario.map, history.ego_states, scenario.vehicle, lanes)
