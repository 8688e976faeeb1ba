"""Tiny scenarios built in code for the simulator tests (no scenario library needed)."""

from __future__ import annotations

import numpy as np

from align2act.map import Lane, MapData, StopLine
from align2act.scenario import AgentTracks, LightTimeline, Scenario
from align2act.scene import Route, ego_state_array_from_poses
from align2act.types import AgentType, LightState

DT = 0.1
START = 20
HALF_W = 1.75


def straight_lane(lane_id: int, x0: float, x1: float, y: float = 0.0, speed_limit: float = 15.0, **kw) -> Lane:
    x = np.linspace(x0, x1, max(2, int((x1 - x0) / 5.0) + 1))
    c = np.column_stack([x, np.full_like(x, y)])
    return Lane(lane_id, c, c + [0, HALF_W], c - [0, HALF_W], speed_limit=speed_limit, **kw)


def arc_lane(lane_id: int, radius: float, angle: float, speed_limit: float = 15.0) -> Lane:
    """A left-turning arc from the origin heading +x."""
    a = np.linspace(0.0, angle, 60)
    c = np.column_stack([radius * np.sin(a), radius * (1 - np.cos(a))])
    n = np.column_stack([-np.sin(a), np.cos(a)])
    return Lane(lane_id, c, c + HALF_W * n, c - HALF_W * n, speed_limit=speed_limit, turn="left")


def ego_log_from_speeds(x0: float, speeds: np.ndarray, y: float = 0.0) -> np.ndarray:
    """Expert states (T, 11) driving along +x with the given per-frame speeds."""
    x = x0 + np.concatenate([[0.0], np.cumsum(speeds[:-1] * DT)])
    poses = np.column_stack([x, np.full_like(x, y), np.zeros_like(x)])
    return ego_state_array_from_poses(poses, DT)


def make_scenario(lanes: list[Lane], ego_states: np.ndarray, route_ids: tuple[int, ...],
                  agents: list[dict] | None = None, stop_lines: list[StopLine] | None = None,
                  lights: dict[int, np.ndarray] | None = None, num_iterations: int = 100,
                  token: str = "test") -> Scenario:
    """agents: dicts with `type`, `size` (2,), `states` (T, 5), optional `valid` (T,)."""
    t = len(ego_states)
    map_ = MapData({l.id: l for l in lanes}, stop_lines=stop_lines or [])
    agents = agents or []
    ids = np.arange(1, len(agents) + 1)
    if agents:
        states = np.stack([a["states"] for a in agents], axis=1)
        valid = np.stack([a.get("valid", np.ones(t, bool)) for a in agents], axis=1)
        tracks = AgentTracks(ids, [a.get("type", AgentType.VEHICLE) for a in agents],
                             np.array([a.get("size", (4.6, 1.9)) for a in agents], float), states, valid)
    else:
        tracks = AgentTracks.empty(t)
    lights = lights or {}
    timeline = LightTimeline(np.array(list(lights), np.int64),
                             np.stack([lights[k] for k in lights], axis=1) if lights else np.zeros((t, 0), np.int64))
    centre = np.concatenate([map_.lanes[i].centerline if k == 0 else map_.lanes[i].centerline[1:]
                             for k, i in enumerate(route_ids)])
    route = Route(route_ids, centre)
    return Scenario(token, "test", map_, DT * np.arange(t), ego_states, tracks, timeline, route,
                    START, num_iterations)


def constant_track(x0: float, v: float, t: int, y: float = 0.0, heading: float = 0.0) -> np.ndarray:
    k = np.arange(t) * DT
    return np.column_stack([x0 + v * np.cos(heading) * k, y + v * np.sin(heading) * k, np.full(t, heading),
                            np.full(t, v * np.cos(heading)), np.full(t, v * np.sin(heading))])


def straight_lead_scenario(ego_speed: float = 10.0, lead_gap: float = 30.0, lead_speed: float = 0.0,
                           num_iterations: int = 150) -> Scenario:
    """One straight lane; the ego at x = 0 (at the start frame) and a lead car `lead_gap` m ahead."""
    t = START + num_iterations + 90
    speeds = np.full(t, ego_speed)
    ego = ego_log_from_speeds(-ego_speed * START * DT, speeds)
    lead = constant_track(lead_gap - lead_speed * START * DT, lead_speed, t)
    return make_scenario([straight_lane(1, -100.0, 600.0)], ego, (1,),
                         agents=[{"states": lead}], num_iterations=num_iterations, token="straight_lead")


def red_light_scenario(ego_speed: float = 10.0, stop_x: float = 40.0, num_iterations: int = 150) -> Scenario:
    """Approach lane to x = stop_x, a light-controlled connector, an exit lane; the light stays red.
    The expert brakes to stand 2 m before the stop line."""
    t = START + num_iterations + 90
    # Expert: constant speed, then a constant deceleration to stop at stop_x - 2 (front bumper ~ +3.9 m).
    stop_at = stop_x - 2.0 - 3.9
    speeds = np.zeros(t)
    x, v = -ego_speed * START * DT, ego_speed
    decel = ego_speed**2 / (2 * 30.0)
    for k in range(t):
        speeds[k] = v
        if stop_at - x <= v * v / (2 * decel) + 0.5:
            v = max(v - decel * DT, 0.0)
        x += v * DT
    ego = ego_log_from_speeds(-ego_speed * START * DT, speeds)
    lanes = [straight_lane(1, -100.0, stop_x), straight_lane(2, stop_x, stop_x + 20.0, is_intersection=True),
             straight_lane(3, stop_x + 20.0, 400.0)]
    lanes = [Lane(l.id, l.centerline, l.left_boundary, l.right_boundary, l.speed_limit,
                  predecessors=(() if l.id == 1 else (l.id - 1,)), successors=(() if l.id == 3 else (l.id + 1,)),
                  is_intersection=l.is_intersection) for l in lanes]
    sl = StopLine(1, [[stop_x, -HALF_W], [stop_x, HALF_W]], lane_ids=(2,))
    lights = {2: np.full(t, int(LightState.RED))}
    return make_scenario(lanes, ego, (1, 2, 3), stop_lines=[sl], lights=lights, num_iterations=num_iterations,
                         token="red_light")
