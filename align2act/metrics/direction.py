"""driving_direction_compliance: how far the ego moved against its lane's direction within any 1 s window.

As nuPlan: per step, the progress of the ego centre along the centerline of the lane it is in (0 where it
is in no lane; 0 for the step it enters a lane and the one after, while the reference is re-initialised);
summed over the last `horizon` seconds (n = horizon / dt steps back, inclusive). With m the largest
backward sum: m < 2 m → 1, m < 6 m → 0.5, else 0."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..core.polyline import project_to_polyline
from ..map import MapData
from ..vehicle import PACIFICA, VehicleParameters
from .geometry import ego_centers

COMPLIANCE_M = 2.0
VIOLATION_M = 6.0
HORIZON_S = 1.0


@dataclass
class DirectionResult:
    """score in {0, 0.5, 1}; max_backward_m: the largest backward progress over a window; window_progress (S,)."""

    score: float
    max_backward_m: float
    window_progress: np.ndarray = field(repr=False)


def lane_progress(map_data: MapData, centers: np.ndarray, driven_lane: np.ndarray) -> np.ndarray:
    """Per-step progress `(S,)` along the driven lane's centerline, with nuPlan's resets on lane entry."""
    s = len(centers)
    arc = np.full(s, np.nan)
    for lane_id in np.unique(driven_lane[driven_lane >= 0]):
        rows = np.nonzero(driven_lane == lane_id)[0]
        arc[rows] = project_to_polyline(centers[rows, :2], map_data.lanes[int(lane_id)].centerline, ends="clamp",
                                        lateral="foot")[0]
    progress = np.zeros(s)
    prev_lane = int(driven_lane[0]) if s and driven_lane[0] >= 0 else None
    prev_arc = None
    for k in range(s):
        lane = int(driven_lane[k])
        if lane < 0:
            continue
        if prev_lane is not None and lane == prev_lane:
            progress[k] = arc[k] - prev_arc if prev_arc is not None else 0.0
            prev_arc = arc[k]
        else:
            prev_arc = None
            prev_lane = lane
    return progress


def window_sums(progress: np.ndarray, n: int) -> np.ndarray:
    """sum(progress[max(0, k - n) : k + 1]) for every k."""
    c = np.concatenate([[0.0], np.cumsum(progress)])
    k = np.arange(len(progress))
    return c[k + 1] - c[np.maximum(0, k - n)]


def direction_score(max_backward: float, compliance: float = COMPLIANCE_M, violation: float = VIOLATION_M) -> float:
    if max_backward < compliance:
        return 1.0
    return 0.5 if max_backward < violation else 0.0


def direction_from_states(map_data: MapData, times: np.ndarray, ego_states: np.ndarray, driven_lane: np.ndarray,
                          vehicle: VehicleParameters = PACIFICA, horizon: float = HORIZON_S) -> DirectionResult:
    """driving_direction_compliance of ego states `(S, 11)` with their driven lanes `(S,)` (lanes.driven_lanes)."""
    if len(times) < 2:
        return DirectionResult(1.0, 0.0, np.zeros(len(times)))
    n = int(np.floor(horizon / float(np.mean(np.diff(times))) + 1e-6))
    progress = lane_progress(map_data, ego_centers(ego_states, vehicle), np.asarray(driven_lane))
    sums = window_sums(progress, n)
    worst = abs(min(float(sums.min()), 0.0))
    return DirectionResult(direction_score(worst), worst, sums)


def driving_direction_compliance(history, scenario, context=None) -> DirectionResult:
    """driving_direction_compliance of a SimulationHistory."""
    from .lanes import driven_lanes

    vehicle = scenario.vehicle
    lanes = context.driven_lane if context is not None else driven_lanes(
        scenario.map, ego_centers(history.ego_states, vehicle))
    return direction_from_states(scenario.map, history.times, history.ego_states, lanes, vehicle)
