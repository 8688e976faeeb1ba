"""Three hand-built scenarios with fixed parameters (no randomness in what matters), for the tests.

- `straight_lead_car`: a straight 2-lane road (one lane each way); a lead car 35 m ahead at 10 m/s
  brakes to a stop at t = 4 s; the ego, at 10 m/s, stops behind it.
- `red_light_intersection`: a signalised 4-way intersection; the ego approaches at 10 m/s, its light stays
  red, it stops at the stop line while cross traffic flows.
- `pedestrian_crossing`: a pedestrian walks over a crosswalk 50 m ahead; the ego stops, waits, goes on.
- `cyclist_crossing`: a signalised junction, the ego's light green; a cyclist crosses the junction from the
  right through the ego's path, timed to be in it when the ego would arrive at its speed; the ego yields.
"""

from __future__ import annotations

import numpy as np

from ..scenario import Scenario
from .agents import vehicle_on_path, walker
from .expert import Driver
from .generator import DT, Draft, finalize
from .kinds.common import cross_flow, junction_path, junction_route, lane_path, make_road, set_signals, stop_line_s
from .paths import ArcPath
from .roads import offset_path

DRIVER = Driver(desired_factor=0.95, accel_max=1.5, decel_max=2.8, jerk_max=2.0, headway=1.6, min_gap=3.0,
                stop_margin=1.5, w_accel=2.0, w_jerk=4.0, wobble_amp=0.0)


def _draft(name: str) -> Draft:
    return Draft(rng=np.random.default_rng(7), scenario_type=name, driver=DRIVER)


def straight_lead_car() -> Scenario:
    d = _draft("straight_lead_car")
    road = make_road(d, 1, 1, 13.41, 500.0, shoulder=0.0)
    lane = road.forward[0]
    d.route_lanes, d.ego_s0, d.ego_v0 = [lane], 40.0, 10.0
    d.add(vehicle_on_path(d.rng, lane_path(d, lane), d.n, DT, 40.0 + 35.0, 10.0, [(4.0, 0.0)], kind="car",
                          role="lead", size=(4.7, 1.9), decel=2.0))
    d.rest_windows.append((140, d.n - 1))  # at rest behind the stopped lead well inside the 15 s
    d.metadata["situation"] = "the lead car brakes to a stop ahead of the ego"
    return finalize(d, "handbuilt-straight_lead_car")


def red_light_intersection() -> Scenario:
    d = _draft("red_light_intersection")
    inter = d.builder.add_intersection(lanes_in=1, lanes_out=1, arm_length=250.0, speed_limit=13.41)
    route = junction_route(inter, "S", "N", 0)
    s_line = stop_line_s(d, route)
    d.route_lanes, d.ego_s0, d.ego_v0 = route, s_line - 3.915 - 60.0, 10.0
    set_signals(d, inter, {"EW": [(-100.0, 1e3)], "NS": []})
    cross_flow(d, inter, ("E", "W"), 1e3, 10.0, 3)
    d.rest_windows.append((140, d.n - 1))  # at rest at the line well inside the 15 s
    d.instruction = "go straight through the intersection"
    d.metadata["situation"] = "the ego's light is red; it stops at the stop line"
    return finalize(d, "handbuilt-red_light_intersection")


def pedestrian_crossing() -> Scenario:
    d = _draft("pedestrian_crossing")
    road = make_road(d, 1, 1, 11.0, 500.0, shoulder=0.0)
    lane = road.forward[0]
    d.route_lanes, d.ego_s0, d.ego_v0 = [lane], 40.0, 9.0
    s_cw = 40.0 + 3.915 + 50.0
    ref = ArcPath(road.reference, resample=1.0)
    c = ref.poses(np.array([s_cw]))[0]
    d.builder.add_crosswalk(offset_path(c[None], 0.0)[0, :2], c[2] + np.pi / 2, 2 * road.lane_width + 4.0, 4.0)
    start = offset_path(c[None], -(road.lane_width + 1.2))[0, :2]
    end = offset_path(c[None], road.lane_width + 1.2)[0, :2]
    d.add(walker(d.rng, start, end, d.n, DT, 4.0, 1.0, role="yield"))
    d.yield_hold_s, d.yield_margin, d.yield_post_s = s_cw - 2.0, 3.0, 1.0
    d.metadata.update(situation="a pedestrian crosses the crosswalk in front of the ego", crosswalk_s=s_cw)
    return finalize(d, "handbuilt-pedestrian_crossing")


def cyclist_crossing() -> Scenario:
    d = _draft("cyclist_crossing")
    inter = d.builder.add_intersection(lanes_in=1, lanes_out=1, arm_length=250.0, speed_limit=13.41)
    route = junction_route(inter, "S", "N", 0)
    s_line = stop_line_s(d, route)
    d.route_lanes, d.ego_s0, d.ego_v0 = route, s_line - 3.915 - 25.0, 9.0
    set_signals(d, inter, {"NS": [(-100.0, 1e3)], "EW": []})
    # the crossing point: the middle of the junction on the ego's route
    s_mid = s_line + 0.5 * ArcPath(d.builder.lane_path(route[1]), resample=None).length
    c = junction_path(d, route).poses(np.array([s_mid]))[0]
    start, end = offset_path(c[None], -14.0)[0, :2], offset_path(c[None], 14.0)[0, :2]
    speed = 4.5
    # at 9 m/s the ego's front reaches the crossing point at t_arrive; the cyclist reaches it then too
    t_arrive = (s_mid - d.ego_s0 - 3.915) / d.ego_v0
    d.add(walker(d.rng, start, end, d.n, DT, t_arrive - 14.0 / speed, speed, kind="bicycle", role="yield"))
    d.yield_hold_s, d.yield_post_s = s_line, 1.0
    d.instruction = "go straight through the intersection"
    d.metadata["situation"] = "a cyclist crosses the junction through the ego's path; the ego's light is green"
    return finalize(d, "handbuilt-cyclist_crossing")


HANDBUILT = {"straight_lead_car": straight_lead_car, "red_light_intersection": red_light_intersection,
             "pedestrian_crossing": pedestrian_crossing, "cyclist_crossing": cyclist_crossing}
