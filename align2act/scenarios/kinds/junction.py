"""Scenario types at signalised 3-/4-way intersections."""

from __future__ import annotations

import numpy as np

from ..agents import speed_profile, vehicle_on_path
from ..generator import DT, Draft
from .common import cross_flow, junction_path, junction_route, set_signals, stop_line_s, vehicle_kind

ARM = 250.0
FRONT = 3.915  # Pacifica rear axle to front bumper


def _junction(d: Draft, arms=("S", "E", "N", "W"), lanes: int | None = None, limit: float | None = None):
    rng = d.rng
    lanes = int(rng.integers(1, 3)) if lanes is None else lanes
    limit = float(rng.uniform(11.0, 15.0)) if limit is None else limit
    inter = d.builder.add_intersection(arms=arms, lanes_in=lanes, lanes_out=lanes, arm_length=ARM, speed_limit=limit)
    return inter, lanes, limit


def _ego_at_line(d: Draft, route: list[int], gap_to_line: float, v0: float = 0.0) -> float:
    """Put the ego `gap_to_line` m (front bumper) before the end of its incoming lane; return the line's s."""
    s_line = stop_line_s(d, route)
    d.route_lanes = route
    d.ego_s0 = s_line - FRONT - gap_to_line
    d.ego_v0 = v0
    return s_line


def _oncoming_after_green(d: Draft, inter, t_green: float, limit: float, count: int = 1) -> None:
    """Straight traffic from the north arm that starts at its stop line when its (common) light turns green."""
    rng = d.rng
    if "N" not in inter.arms:
        return
    lanes = junction_route(inter, "N", "S", int(rng.integers(len(inter.arms["N"].incoming))))
    p = junction_path(d, lanes)
    s_line = stop_line_s(d, lanes)
    for k in range(count):
        start = t_green + 1.0 + 1.5 * k + float(rng.uniform(0, 0.5))
        n0 = int(round(start / DT))
        v = np.zeros(d.n)
        v[n0:] = speed_profile(d.n - n0, DT, 0.0, [(0.0, 0.7 * limit)], accel=1.3)
        d.add(vehicle_on_path(rng, p, d.n, DT, s_line - 3.0 - k * 8.0, 0.0, speeds=v, kind=vehicle_kind(rng, 0.1)))


def _ego_approaching(d: Draft, route: list[int], limit: float, gap_range: tuple[float, float] = (20.0, 40.0)
                     ) -> tuple[float, float]:
    """Put the ego `gap_range` m (front bumper) before its stop line, rolling at 5-8 m/s; return (line s, the
    time it would reach the line at that speed). A rolling start (rather than from rest at the line) is
    what lets a tracked log replay keep up with the log: the deceleration to the line gives the tracker the
    lead it then loses speeding up (nuPlan's LQR tracks speed, never position, with ~0.1 s of lag)."""
    rng = d.rng
    gap = float(rng.uniform(*gap_range))
    v0 = float(min(0.6 * limit, rng.uniform(5.0, 8.0)))
    s_line = _ego_at_line(d, route, gap, v0)
    return s_line, gap / v0


def starting_straight_traffic_light_intersection_traversal(d: Draft) -> None:
    rng = d.rng
    inter, lanes, limit = _junction(d)
    route = junction_route(inter, "S", "N", int(rng.integers(lanes)))
    _, t_arrive = _ego_approaching(d, route, limit)
    # the light turns green about when the ego reaches it: it slows, often stops, then starts across
    t_g = float(np.clip(t_arrive + rng.uniform(-1.0, 3.0), 3.0, 9.0))
    set_signals(d, inter, {"EW": [(-100.0, t_g - 5.0)], "NS": [(t_g, 1e3)]})
    cross_flow(d, inter, ("E", "W"), t_g - 5.0, float(rng.uniform(8.0, 11.0)), 2)
    for ag in d.agents:
        ag.role = "yield"
    _oncoming_after_green(d, inter, t_g, limit, int(rng.integers(1, 3)))
    d.instruction = "go straight through the intersection"
    d.metadata.update(situation="the ego stops (or slows) at a red light, then crosses the intersection on green",
                      green_at=t_g)


def starting_right_turn(d: Draft) -> None:
    rng = d.rng
    arms = ("S", "E", "N", "W") if rng.uniform() < 0.5 else ("S", "E", "W")
    inter, lanes, limit = _junction(d, arms=arms)
    route = junction_route(inter, "S", "E", -1)
    _, t_arrive = _ego_approaching(d, route, limit)
    # green shortly before the ego reaches the line: it slows for the turn and turns without stopping
    # (from a standstill at the line the tracker has no steering authority at the turn's start)
    t_g = float(np.clip(t_arrive - rng.uniform(0.5, 2.0), 2.5, 9.0))
    set_signals(d, inter, {"EW": [(-100.0, t_g - 5.0)], "NS": [(t_g, 1e3)]})
    cross_flow(d, inter, ("E",), t_g - 5.0, float(rng.uniform(8.0, 11.0)), 2)
    for ag in d.agents:
        ag.role = "yield"
    _oncoming_after_green(d, inter, t_g, limit, 1)
    d.instruction = "turn right at the intersection"
    d.metadata.update(situation="the ego starts from the stop line and turns right", green_at=t_g,
                      junction="3-way" if len(arms) == 3 else "4-way")


def starting_left_turn(d: Draft) -> None:
    rng = d.rng
    inter, lanes, limit = _junction(d)
    route = junction_route(inter, "S", "W", 0)
    s_line, _ = _ego_approaching(d, route, limit)
    # NS green (permissive left): the ego waits at its line for the oncoming straight traffic
    set_signals(d, inter, {"NS": [(-100.0, 1e3)], "EW": []})
    on_lanes = junction_route(inter, "N", "S", int(rng.integers(lanes)))
    p = junction_path(d, on_lanes)
    n_line = stop_line_s(d, on_lanes)
    speed = float(rng.uniform(0.7, 0.9) * limit)
    # 1-2 oncoming vehicles that have crossed by about 7 s, so the turn is completed inside the 15 s
    t_cross = float(rng.uniform(2.0, 3.5))
    for k in range(int(rng.integers(1, 3))):
        s0 = n_line - speed * t_cross + 8.0 - k * speed * float(rng.uniform(1.6, 2.2))
        d.add(vehicle_on_path(rng, p, d.n, DT, s0, speed, kind=vehicle_kind(rng, 0.15), role="yield"))
    d.yield_hold_s = s_line
    d.yield_post_s = float(rng.uniform(0.8, 1.6))
    # cross traffic waits at its red lights
    for name in ("E", "W"):
        lanes_x = junction_route(inter, name, {"E": "W", "W": "E"}[name], 0)
        px = junction_path(d, lanes_x)
        d.add(vehicle_on_path(rng, px, d.n, DT, stop_line_s(d, lanes_x) - FRONT - 2.0 + 1.5, 0.0, kind="car"))
    d.instruction = "turn left at the intersection"
    d.metadata.update(situation="an unprotected left turn with oncoming traffic")


def stationary_in_traffic(d: Draft) -> None:
    rng = d.rng
    inter, lanes, limit = _junction(d)
    t_g = float(rng.uniform(12.0, 19.0))
    li = int(rng.integers(lanes))
    route = junction_route(inter, "S", "N", li)
    s_line = stop_line_s(d, route)
    set_signals(d, inter, {"EW": [(-100.0, t_g - 5.0)], "NS": [(t_g, 1e3)]})
    cross_flow(d, inter, ("E", "W"), t_g - 5.0, float(rng.uniform(8.0, 11.0)), 3)
    for ag in d.agents:
        ag.role = "yield"
    queue_n = int(rng.integers(2, 5))
    for lane_idx in range(lanes):
        q_route = junction_route(inter, "S", "N", lane_idx)
        p = junction_path(d, q_route)
        pos = s_line - 2.0
        n_here = queue_n if lane_idx == li else int(rng.integers(1, 4))
        for k in range(n_here):
            kind = vehicle_kind(rng, 0.12)
            from ..agents import sample_size
            size = sample_size(rng, kind)
            centre = pos - size[0] / 2
            start = t_g + 1.0 + 1.4 * k + float(rng.uniform(0, 0.4))
            n0 = min(d.n, int(round(start / DT)))
            v = np.zeros(d.n)
            if n0 < d.n:
                v[n0:] = speed_profile(d.n - n0, DT, 0.0, [(0.0, 0.65 * limit)], accel=1.2)
            ag = d.add(vehicle_on_path(rng, p, d.n, DT, centre, 0.0, speeds=v, kind=kind, size=size,
                                       role="lead" if lane_idx == li else "none"))
            if lane_idx == li:
                lead_start = n0
            pos = centre - size[0] / 2 - float(rng.uniform(2.0, 3.5))
        if lane_idx == li:
            ego_front_gap = float(rng.uniform(3.0, 4.5))
            d.route_lanes = route
            d.ego_v0 = 0.0 if rng.uniform() < 0.6 else float(rng.uniform(2.0, 4.0))
            d.ego_s0 = pos + 3.0 - ego_front_gap - FRONT - (d.ego_v0 * 4.0)
    d.rest_windows.append((60, min(d.n - 1, lead_start + 5)))  # at rest in the queue until it moves
    d.instruction = "wait in the queue, then go straight through the intersection"
    d.metadata.update(situation="the ego waits in a queue at a red light", green_at=t_g, queue_length=queue_n)
