"""speed_limit_compliance: 1 − Σ overspeed·dt / (2.23 m/s · duration), clipped at 0.

As nuPlan: the limit is that of the lane of the ego centre; in a lane connector (intersection lane) the
largest limit of the lanes it connects. No lane, no violation. Speed is the rear-axle speed."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..map import MapData
from .geometry import ego_speeds

MAX_OVERSPEED_M_S = 2.23


@dataclass
class SpeedLimitResult:
    """score in [0, 1]; max_overspeed (m/s); overspeed (S,) m/s; limits (S,) m/s (nan outside lanes)."""

    score: float
    max_overspeed: float
    overspeed: np.ndarray = field(repr=False)
    limits: np.ndarray = field(repr=False)


def lane_speed_limit(map_data: MapData, lane_id: int) -> float:
    """The limit that applies in a lane: its own, or for a connector the max over its neighbours in the graph."""
    lane = map_data.lanes[lane_id]
    if lane.is_intersection:
        edges = [*lane.predecessors, *lane.successors]
        if edges:
            return max(map_data.speed_limit(i) for i in edges)
    return map_data.speed_limit(lane_id)


def speed_limit_score(overspeed: np.ndarray, times: np.ndarray, max_overspeed: float = MAX_OVERSPEED_M_S) -> float:
    """1 − Σ overspeed · mean dt / (max_overspeed · duration), in [0, 1]; 1 for a zero-length history."""
    if len(times) < 2 or times[-1] - times[0] <= 0 or not np.any(overspeed > 0):
        return 1.0
    dt = float(np.mean(np.diff(times)))
    loss = float(np.sum(overspeed)) * dt / (max(max_overspeed, 1e-3) * float(times[-1] - times[0]))
    return max(0.0, 1.0 - loss)


def speed_limit_from_states(map_data: MapData, times: np.ndarray, ego_states: np.ndarray,
                            driven_lane: np.ndarray, max_overspeed: float = MAX_OVERSPEED_M_S) -> SpeedLimitResult:
    """speed_limit_compliance of ego states `(S, 11)` with driven lanes `(S,)` (-1 = none)."""
    driven_lane = np.asarray(driven_lane)
    cache: dict[int, float] = {}
    limits = np.full(len(driven_lane), np.nan)
    for k, lane in enumerate(driven_lane):
        if lane >= 0:
            if int(lane) not in cache:
                cache[int(lane)] = lane_speed_limit(map_data, int(lane))
            limits[k] = cache[int(lane)]
    over = np.where(np.isnan(limits), 0.0, np.maximum(0.0, ego_speeds(ego_states) - np.nan_to_num(limits)))
    return SpeedLimitResult(speed_limit_score(over, times, max_overspeed), float(over.max()) if len(over) else 0.0,
                            over, limits)


def speed_limit_compliance(history, scenario, context=None) -> SpeedLimitResult:
    """speed_limit_compliance of a SimulationHistory."""
    from .geometry import ego_centers
    from .lanes import driven_lanes

    lanes = context.driven_lane if context is not None else driven_lanes(
        scenario.map, ego_centers(history.ego_states, scenario.vehicle))
    return speed_limit_from_states(scenario.map, history.times, history.ego_states, lanes)
