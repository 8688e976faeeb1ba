"""Small synthetic scenarios for the LLM tests (no scenario library needed)."""

from __future__ import annotations

import numpy as np

from align2act.map import Lane, MapData, StopLine
from align2act.scenario import AgentTracks, LightTimeline, Scenario
from align2act.scene import Route, ego_state_array_from_poses
from align2act.types import AgentType, BoundaryType, LightState


def _lane(lane_id, y, left=None, right=None, **kw):
    x = np.linspace(-100, 400, 51)
    c = np.column_stack([x, np.full_like(x, y)])
    return Lane(lane_id, c, c + [0, 1.75], c - [0, 1.75], speed_limit=13.4, left_neighbor=left,
                right_neighbor=right, left_boundary_type=BoundaryType.DASHED,
                right_boundary_type=BoundaryType.ROAD_EDGE if y == 0 else BoundaryType.DASHED, **kw)


def make_scenario(kind: str = "stop_red", frames: int = 200, seed: int = 0) -> Scenario:
    """kind: 'stop_red' (expert brakes for a red light with a lead car), 'cruise' (free road),
    'lane_change' (expert moves to the left lane)."""
    rng = np.random.default_rng(seed)
    lanes = {1: _lane(1, 0.0, left=2), 2: _lane(2, 3.5, right=1)}
    stop = StopLine(10, np.array([[80.0, -1.75], [80.0, 1.75]]), (1,))
    mp = MapData(lanes, [stop])
    t = np.arange(frames) * 0.1
    v0 = 8.0 + rng.uniform(-0.5, 0.5)
    if kind == "stop_red":
        # brake so that the front bumper stops ~2 m before the line
        x_stop = 80.0 - 4.049 - 2.0
        x0 = 10.0
        decel = v0**2 / (2 * (x_stop - x0 - v0 * 2.0))
        x, v = np.empty(frames), np.empty(frames)
        xi, vi = x0 - v0 * 2.0, v0
        for i in range(frames):
            x[i], v[i] = xi, vi
            a = -decel if t[i] > 4.0 else 0.0
            vi = max(0.0, vi + a * 0.1)
            xi += vi * 0.1
        y = np.zeros(frames)
        lights = np.full((frames, 1), LightState.RED)
    elif kind == "lane_change":
        x = v0 * t
        y = 3.5 / (1 + np.exp(-(t - 6.0) * 1.5))
        lights = np.full((frames, 1), LightState.GREEN)
    else:
        x = v0 * t + 0.3 * t**2 / 2
        y = np.zeros(frames)
        lights = np.full((frames, 1), LightState.GREEN)
    h = np.arctan2(np.gradient(y), np.gradient(x))
    ego = ego_state_array_from_poses(np.column_stack([x, y, h]), 0.1)
    # agents: a lead car in lane 1, a car in lane 2, a parked object
    n = 3
    states = np.zeros((frames, n, 5))
    lead_v = 5.0
    states[:, 0, 0] = x[0] + 22.0 + lead_v * t
    states[:, 0, 3] = lead_v
    if kind == "stop_red":
        states[:, 0, 0] = np.minimum(states[:, 0, 0], 80 - 3.0)
        states[:, 0, 3] = np.where(states[:, 0, 0] < 77, lead_v, 0.0)
    states[:, 1, :2] = np.column_stack([x[0] - 10 + 9.0 * t, np.full(frames, 3.5)])
    states[:, 1, 3] = 9.0
    states[:, 2, :2] = [60.0, -4.0]
    tracks = AgentTracks(np.array([101, 102, 103]), [AgentType.VEHICLE, AgentType.VEHICLE, AgentType.STATIC_OBJECT],
                         np.array([[4.8, 2.0], [4.5, 1.9], [1.0, 1.0]]), states, np.ones((frames, n), bool))
    route_lanes = (2,) if kind == "lane_change" else (1,)
    route = Route(route_lanes, lanes[route_lanes[0]].centerline)
    return Scenario(f"synthetic-{kind}-{seed}", {"stop_red": "stopping_with_lead", "cruise": "high_magnitude_speed",
                                                "lane_change": "changing_lane"}[kind],
                    mp, t, ego, tracks, LightTimeline(np.array([1]), lights), route, start_index=20,
                    num_iterations=100)


