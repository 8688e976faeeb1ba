"""Long-tail scenario types (`builtin-longtail`): situations where following the route's lane is not enough.

Each type builds a `Draft` like the Test14 types, with three differences that every long-tail type shares
(`_start`): the route the planner is given follows the lanes (the blocked lane included) while the logged
expert leaves it where a careful human would (`Draft.route_path`); the logs do not carry the generator's
`end_speed_drop` (their end speed is whatever the situation gives); and the instruction stays the plain
"follow the route", so the decision is the planner's.
"""

from __future__ import annotations

import numpy as np

from ..agents import AgentLog, parked, sample_size, speed_profile, vehicle_on_path, walker
from ..expert import Driver, ScenarioGenerationError
from ..generator import DT, Draft
from ..paths import ArcPath
from ..roads import offset_path
from .common import (
    T_ALL,
    junction_path,
    junction_route,
    kerb_life,
    lane_path,
    make_road,
    oncoming_traffic,
    set_signals,
    side_lane_traffic,
    stop_line_s,
    vehicle_kind,
)
from .junction import _ego_approaching, _junction

LONGTAIL_TYPES = (
    "stalled_vehicle_blocking_lane", "double_parked_truck_oncoming", "pedestrian_behind_parked_van",
    "cut_in_short_gap", "unprotected_left_dense_oncoming", "construction_cones_narrow_lane",
    "yellow_light_dilemma_zone", "lane_drop_zipper_merge", "lead_stopping_to_park", "emergency_vehicle_from_behind",
)

EGO_S0 = 40.0
FRONT = 3.915  # Pacifica: rear axle to front bumper
REAR = 1.125  # rear axle to rear bumper
HALF_W = 1.1485  # half the Pacifica's width
AGENT_ID0 = 101  # the generator numbers agents 101, 102, ... in the order they were added


def _start(d: Draft) -> None:
    d.end_speed_drop = None


def smoothstep(u: np.ndarray) -> np.ndarray:
    """Quintic 0 -> 1 with zero slope and curvature at both ends."""
    u = np.clip(u, 0.0, 1.0)
    return u**3 * (10 - 15 * u + 6 * u**2)


def shifted_path(base: ArcPath, shifts: list[tuple[float, float, float]], ds: float = 0.5) -> np.ndarray:
    """`base` shifted laterally (left +) by a sum of smooth steps [(s_start, length, offset), ...]: a lane
    change, a nudge, a pass and the way back. Returns poses `(P, 3)`."""
    grid = np.arange(0.0, base.length, ds)
    offset = np.zeros_like(grid)
    for s0, length, dy in shifts:
        offset += dy * smoothstep((grid - s0) / length)
    poses = base.poses(grid)
    xy = poses[:, :2] + offset[:, None] * np.column_stack([-np.sin(poses[:, 2]), np.cos(poses[:, 2])])
    dxy = np.gradient(xy, axis=0)
    return np.column_stack([xy, np.arctan2(dxy[:, 1], dxy[:, 0])])


def _road(d: Draft, limit: float, forward: int, backward: int, ego_lane: int, extra: float = 150.0,
          shoulder: float = 2.5):
    length = EGO_S0 + limit * T_ALL + extra
    road = make_road(d, forward, backward, limit, length, shoulder=shoulder)
    lane = road.forward[ego_lane]
    d.route_lanes = [lane]
    d.ego_s0 = EGO_S0
    d.route_path = d.builder.lane_path(lane)
    return road, lane, length


def _pose_at(d: Draft, lane: int, s: float, lateral: float = 0.0) -> np.ndarray:
    return offset_path(lane_path(d, lane).poses(np.array([s])), lateral)[0]


def _static_vehicle(pose: np.ndarray, size: tuple[float, float], n: int, kind: str = "car") -> AgentLog:
    states = np.tile(np.array([pose[0], pose[1], pose[2], 0.0, 0.0]), (n, 1))
    return AgentLog(kind, size, states, np.ones(n, bool), "none")


def _parked(d: Draft, agent: AgentLog) -> AgentLog:
    """Add a vehicle that stays where it is, marked so (`parked_agent_ids`) for a reactive simulator, whose
    IDM would otherwise drive off with a stalled car or a double-parked truck standing in a lane."""
    d.add(agent)
    d.metadata.setdefault("parked_agent_ids", []).append(AGENT_ID0 + len(d.agents) - 1)
    return agent


def _cone(d: Draft, pose: np.ndarray) -> AgentLog:
    return d.add(parked(d.rng, pose, d.n, kind="cone"))


def _hold_until(d: Draft, s_hold: float, k_clear: int) -> None:
    """The expert's rear axle stays at or before `s_hold` until frame `k_clear` (waiting for a gap)."""
    k_clear = int(np.clip(k_clear, 0, d.n))
    d.s_upper[:k_clear] = np.minimum(d.s_upper[:k_clear], s_hold)


def _first_frame(mask: np.ndarray, default: int) -> int:
    hits = np.nonzero(mask)[0]
    return int(hits[0]) if len(hits) else default


def _background(d: Draft, road, limit: float, length: float, parked_cars: int = 2, pedestrians: int = 2,
                oncoming: int = 2, keep_clear=()) -> None:
    if road.backward and oncoming:
        oncoming_traffic(d, road, limit, oncoming, (EGO_S0, length - 20))
    kerb_life(d, road, (10.0, min(length - 10, EGO_S0 + 200)), parked_cars=parked_cars, pedestrians=pedestrians,
              keep_clear=keep_clear)


# ------------------------------------------------------------------------ 1. stalled vehicle, change lanes
def stalled_vehicle_blocking_lane(d: Draft) -> None:
    """An accident (a car skewed across the kerb lane, a warning triangle behind it) blocks the ego's lane;
    the lane to its left is free or has a gap in passing traffic. The expert changes lanes (waiting for the
    gap where there is traffic), passes, and changes back."""
    _start(d)
    rng = d.rng
    limit = float(rng.uniform(11.0, 15.0))
    fwd = int(rng.integers(2, 4))
    # oncoming lanes beyond the target lane (a road edge right beside it leaves a tracker no room)
    road, lane, length = _road(d, limit, fwd, int(rng.integers(1, 3)), ego_lane=fwd - 1)
    target = road.forward[fwd - 2]
    w = road.lane_width
    d.ego_v0 = v0 = float(rng.uniform(0.75, 0.9) * limit)
    d.driver = Driver.sample(rng)
    gap_variant = bool(rng.uniform() < 0.5)
    # the blockage: a warning triangle, then the car at 60-85 degrees to the lane (its left corner just
    # inside the lane line), reaching over the shoulder
    s_tri = EGO_S0 + FRONT + (float(rng.uniform(50.0, 65.0)) if gap_variant else v0 * float(rng.uniform(6.5, 8.0)))
    s_car = s_tri + float(rng.uniform(10.0, 16.0))
    size = sample_size(rng, "car")
    theta = float(rng.uniform(np.radians(62), np.radians(85))) * (1 if rng.uniform() < 0.5 else -1)
    extent = size[0] * abs(np.sin(theta)) + size[1] * abs(np.cos(theta))
    reach = size[0] * abs(np.cos(theta)) + size[1] * abs(np.sin(theta))  # along the lane
    lat_car = w / 2 - float(rng.uniform(0.15, 0.4)) - extent / 2
    pose = _pose_at(d, lane, s_car, lat_car)
    pose[2] += theta
    _parked(d, _static_vehicle(pose, size, d.n))
    _cone(d, _pose_at(d, lane, s_tri, float(rng.uniform(-0.8, -0.3))))
    base = lane_path(d, lane)
    if gap_variant:
        # traffic in the target lane passes the ego; it waits behind the triangle, then goes behind the last
        # long enough for a tracker to follow from a crawl (it lags a sharper change, out of the lane)
        s_len = float(rng.uniform(24.0, 30.0))
        s_a = s_tri - FRONT - float(rng.uniform(12.0, 16.0))
        v_adj = float(rng.uniform(0.8, 0.95) * limit)
        count = int(rng.integers(2, 5))
        pos = EGO_S0 + float(rng.uniform(-10.0, 8.0)) - np.arange(count) * v_adj * rng.uniform(1.3, 1.9, size=count)
        tp = lane_path(d, target)
        for s0 in pos:
            d.add(vehicle_on_path(rng, tp, d.n, DT, float(s0), v_adj, kind=vehicle_kind(rng, 0.1), role="lead"))
        last = d.agents[-1]
        # hold at s_a until the last one is on the ego's shifted path (then it is a lead, followed with headway)
        s_last = ArcPath(d.builder.lane_path(target)).project(last.states[:, :2])[0]
        k_clear = _first_frame(s_last - last.size[0] / 2 > s_a + FRONT + 4.0, d.n)
        if k_clear > 120:
            raise ScenarioGenerationError("stalled_vehicle_blocking_lane: the gap comes too late")
        _hold_until(d, s_a, k_clear)
        s_len_back = float(rng.uniform(30.0, 40.0))
    else:
        s_len = v0 * float(rng.uniform(4.0, 5.0))
        s_a = s_tri - FRONT - float(rng.uniform(6.0, 12.0)) - s_len
        s_len_back = v0 * float(rng.uniform(4.0, 5.0))
        if rng.uniform() < 0.6:  # traffic in the target lane far ahead, and far behind
            side_lane_traffic(d, target, v0 * float(rng.uniform(0.95, 1.05)),
                              [s_car + float(rng.uniform(50.0, 90.0))])
            d.agents[-1].role = "lead"
            side_lane_traffic(d, target, v0 * float(rng.uniform(0.85, 0.95)), [EGO_S0 - float(rng.uniform(40, 60))])
    if s_a < EGO_S0 + 5.0:
        raise ScenarioGenerationError("stalled_vehicle_blocking_lane: no room to change lanes")
    s_b = s_car + reach / 2 + REAR + float(rng.uniform(4.0, 9.0))  # back once the ego's rear is past the car
    d.ego_path = shifted_path(base, [(s_a, s_len, w), (s_b, s_len_back, -w)])
    for lane_id in road.forward:  # traffic in any other lane keeps clear of both
        if lane_id not in (lane, target) and rng.uniform() < 0.6:
            side_lane_traffic(d, lane_id, v0 * float(rng.uniform(0.8, 1.0)), [EGO_S0 + float(rng.uniform(-30, 40))])
    _background(d, road, limit, length, parked_cars=1, keep_clear=[(s_tri - 30, s_car + 30)])
    d.metadata.update(situation="an accident blocks the ego's lane; change lanes to the left, pass, come back",
                      variant="wait_for_gap" if gap_variant else "free_lane", blocked_s=s_tri, obstacle_s=s_car,
                      lane_change_start_s=s_a, return_start_s=s_b, target_lane=target)


# -------------------------------------------------------------- 3. double-parked truck, pass over centre
def double_parked_truck_oncoming(d: Draft) -> None:
    """A delivery truck stopped half on the shoulder, half in the ego's lane, on a road with one lane each
    way. Passing means crossing the centre line: the expert waits behind the truck while oncoming traffic
    comes, then passes slowly when the oncoming lane is clear."""
    _start(d)
    rng = d.rng
    limit = float(rng.uniform(9.0, 13.0))
    road, lane, length = _road(d, limit, 1, 1, ego_lane=0)
    w = road.lane_width
    d.ego_v0 = v0 = float(rng.uniform(0.7, 0.9) * limit)
    d.driver = Driver.sample(rng)
    size = sample_size(rng, "truck")
    s_truck = EGO_S0 + FRONT + float(rng.uniform(40.0, 60.0)) + size[0] / 2
    # how far its left side reaches into the lane from the right edge: more than a nudge inside the lane
    # (1 m off the centreline) clears, so passing means crossing the centre line with about half the car
    intrusion = float(rng.uniform(1.35, 1.7))
    lat_truck = intrusion - w / 2 - size[1] / 2
    _parked(d, _static_vehicle(_pose_at(d, lane, s_truck, lat_truck), size, d.n, kind="truck"))
    # the ego's centre stays on its own side of the centre line (0.3 m or more: a tracker wanders a little)
    shift = min(intrusion + float(rng.uniform(0.45, 0.6)) - (w / 2 - HALF_W), w / 2 - 0.3)
    s_rear, s_front = s_truck - size[0] / 2, s_truck + size[0] / 2
    wait = bool(rng.uniform() < 0.6)
    if wait:  # waits a few metres behind the truck, then pulls out sharply at low speed
        s_len = float(rng.uniform(11.0, 14.0))
        s_a = s_rear - FRONT - float(rng.uniform(4.0, 6.0)) - 0.3 * s_len
    else:
        s_len = float(rng.uniform(16.0, 22.0))
        s_a = s_rear - FRONT - float(rng.uniform(3.0, 6.0)) - 0.55 * s_len  # well over by the truck's rear
    s_b = s_front + REAR + float(rng.uniform(3.0, 6.0))
    s_len_back = float(rng.uniform(18.0, 25.0))
    d.ego_path = shifted_path(lane_path(d, lane), [(s_a, s_len, shift), (s_b, s_len_back, -shift)])
    d.speed_caps.append((s_a - 10.0, s_b + s_len_back, float(rng.uniform(5.5, 8.0))))  # a careful pass
    back = lane_path(d, road.backward[0])
    v_on = float(rng.uniform(0.75, 0.95) * limit)
    # where the ego is over the centre line, in the backward lane's arc length (near end, far end)
    s_back = float(back.length) - np.array([s_a + 0.3 * s_len, s_b + 0.7 * s_len_back])
    t_arrive = (s_a - EGO_S0) / v0
    t_clear = 0.0
    if wait:
        # a platoon of oncoming vehicles passes the truck about when the ego gets there
        count = int(rng.integers(2, 4))
        gaps = np.concatenate([[0.0], rng.uniform(1.6, 2.4, size=count - 1)])
        # the last one leaves the zone 1-3.5 s after the ego would have reached it
        t_through = (s_back[0] - s_back[1] + 12.0) / v_on
        t_first = t_arrive + float(rng.uniform(1.0, 3.5)) - t_through - float(gaps.sum())
        t_pass = t_first + np.cumsum(gaps)
        for tp in t_pass:
            s0 = s_back[1] - v_on * tp  # its centre at the far end of the pass zone at tp
            d.add(vehicle_on_path(rng, back, d.n, DT, float(s0), v_on, kind=vehicle_kind(rng, 0.15)))
        # the ego holds before its pass until the last one has gone by the near end of the zone
        last = d.agents[-1]
        s_last = back.project(last.states[:, :2])[0] - last.size[0] / 2
        k_clear = _first_frame(s_last > s_back[0] + 4.0, d.n)
        if k_clear > 100:
            raise ScenarioGenerationError("double_parked_truck_oncoming: the oncoming lane clears too late")
        _hold_until(d, s_a, k_clear)
        t_clear = k_clear * DT
    # later oncoming traffic reaches the zone only after the ego (at its passing speed) is through it
    v_pass = d.speed_caps[-1][2]
    t_next = max(t_clear, t_arrive) + (s_b + s_len_back - s_a) / v_pass + float(rng.uniform(3.0, 6.0))
    d.add(vehicle_on_path(rng, back, d.n, DT, float(s_back[1] - v_on * t_next), v_on, kind=vehicle_kind(rng, 0.15)))
    kerb_life(d, road, (10.0, min(length - 10, EGO_S0 + 200)), parked_cars=3, pedestrians=2,
              keep_clear=[(s_rear - 12.0, s_front + 8.0)])
    d.metadata.update(situation="a truck double-parked half in the ego's lane; pass over the centre line when the "
                                "oncoming lane is clear, wait otherwise", variant="wait" if wait else "clear",
                      truck_s=s_truck, truck_intrusion=intrusion, pass_start_s=s_a, return_start_s=s_b,
                      pass_offset=shift)


# ------------------------------------------------------------ 4. pedestrian from behind a parked van/bus
def pedestrian_behind_parked_van(d: Draft) -> None:
    """A van or bus parked on the shoulder beside the ego's lane; a pedestrian standing in front of it (hidden
    from the ego by its body, so not in the log) steps out across the road. The expert slows near the
    occluder in advance and stops for the pedestrian; an ego at full speed has about 1.5-2.6 s from when
    the pedestrian appears."""
    _start(d)
    rng = d.rng
    limit = float(rng.uniform(10.0, 13.5))
    fwd, bwd = int(rng.integers(1, 3)), 1
    road, lane, length = _road(d, limit, fwd, bwd, ego_lane=fwd - 1, shoulder=2.5)
    w = road.lane_width
    d.ego_v0 = v0 = float(rng.uniform(0.8, 0.95) * limit)
    d.driver = Driver.sample(rng)
    d.ego_path = d.builder.lane_path(lane)
    if rng.uniform() < 0.5:
        kind, size = "bus", sample_size(rng, "bus")
    else:
        kind, size = "truck", (float(rng.uniform(5.2, 6.2)), float(rng.uniform(2.0, 2.2)))  # a van
    lat_van = -(w / 2 + 1.25)  # the middle of the 2.5 m shoulder
    s_van = EGO_S0 + FRONT + float(rng.uniform(70.0, 90.0)) + size[0] / 2
    van = _parked(d, _static_vehicle(_pose_at(d, lane, s_van, lat_van), size, d.n, kind=kind))
    s_ped = s_van + size[0] / 2 + float(rng.uniform(0.6, 1.4))
    a = _pose_at(d, lane, s_ped, lat_van + float(rng.uniform(-0.4, 0.3)))[:2]
    far = (fwd - 1) * w + bwd * w + w / 2 + 1.5  # the far sidewalk, from the ego lane's centre
    b = _pose_at(d, lane, s_ped + float(rng.uniform(-1.5, 1.5)), far)[:2]
    # it starts walking 2.4-3.2 s before an ego holding its speed would reach it (and appears 0.6-0.9 s later)
    t_nom = (s_ped - EGO_S0 - FRONT) / v0
    t_start = t_nom - float(rng.uniform(2.4, 3.2))
    if t_start < 2.5:
        raise ScenarioGenerationError("pedestrian_behind_parked_van: steps out before the simulation starts")
    ped = d.add(walker(rng, a, b, d.n, DT, t_start, float(rng.uniform(1.2, 1.7)), role="yield"))
    # perceived (in the log) only once it has stepped out of the van's shadow: logs hold what the logging
    # car saw. From anywhere in the lane 10 m or more behind, the van hides what is in its lateral band
    # just in front of it; the track starts when the pedestrian's left side is past the van's left side.
    lat_ped = lane_path(d, lane).project(ped.states[:, :2])[1]
    ped.valid = lat_ped + ped.size[1] / 2 > lat_van + size[1] / 2
    # a careful driver passes a parked van or bus slowly: people step out from in front of them
    v_slow = float(rng.uniform(3.5, 5.5))
    d.speed_caps.append((s_van - size[0] / 2 - FRONT - 30.0, s_ped + 5.0, v_slow))
    d.yield_margin = float(rng.uniform(2.0, 3.5))
    d.yield_post_s = float(rng.uniform(0.5, 1.2))
    if road.backward:
        oncoming_traffic(d, road, limit, 2, (s_ped + 60.0, length - 20))
    kerb_life(d, road, (10.0, min(length - 10, EGO_S0 + 200)), parked_cars=3, pedestrians=1,
              keep_clear=[(s_van - size[0] / 2 - 10.0, s_ped + 10.0)])
    d.metadata.update(situation="a pedestrian steps out from in front of a parked van or bus, hidden by it until "
                                "late; slow near the occluder and stop", occluder=kind,
                      occluder_id=AGENT_ID0 + d.agents.index(van), pedestrian_id=AGENT_ID0 + d.agents.index(ped),
                      occluder_s=s_van, pedestrian_s=s_ped, pedestrian_start_t=t_start, slow_speed=v_slow)


# ------------------------------------------------------------------------------------ 5. cut-in, yield
def cut_in_short_gap(d: Draft) -> None:
    """A slower vehicle in the next lane cuts into the ego's lane with a short gap in front of the ego; the
    expert yields (backs off smoothly, then follows it)."""
    _start(d)
    rng = d.rng
    limit = float(rng.uniform(12.0, 17.0))
    fwd = int(rng.integers(2, 4))
    ei = int(rng.integers(fwd))
    road, lane, length = _road(d, limit, fwd, int(rng.integers(0, 2)), ego_lane=ei)
    side = -1 if ei == 0 else (1 if ei == fwd - 1 else int(rng.choice([-1, 1])))  # +1: from the left
    src = road.forward[ei - side]  # index grows to the right
    w = road.lane_width
    d.ego_v0 = v0 = float(rng.uniform(0.75, 0.9) * limit)
    d.ego_path = d.builder.lane_path(lane)
    d.driver = Driver.sample(rng)
    v_c = v0 - float(rng.uniform(1.5, 3.5))
    t_c, dur = float(rng.uniform(2.5, 4.0)), float(rng.uniform(2.5, 3.5))
    gap = float(rng.uniform(4.0, 8.0))  # bumper to bumper when it crosses the lane line (ego at constant speed)
    kind = vehicle_kind(rng, 0.1)
    size = sample_size(rng, kind)
    t_cross = t_c + dur / 2
    s0 = EGO_S0 + FRONT + size[0] / 2 + gap + (v0 - v_c) * t_cross
    if s0 - size[0] / 2 - EGO_S0 - FRONT < 6.0:
        raise ScenarioGenerationError("cut_in_short_gap: starts too close")
    src_path = lane_path(d, src)
    cut = ArcPath(shifted_path(src_path, [(s0 + v_c * t_c, v_c * dur, -side * w)]))
    cutter = d.add(vehicle_on_path(rng, cut, d.n, DT, s0, v_c, [(t_c + dur + float(rng.uniform(1.0, 3.0)),
                                                                v_c + float(rng.uniform(0.0, 2.0)))],
                                   kind=kind, size=size, role="lead", accel=0.8))
    for lane_id in road.forward:
        if lane_id == lane:
            continue
        if lane_id == src:  # the cut-in came from a gap: traffic behind it there, well back
            side_lane_traffic(d, lane_id, v_c, [EGO_S0 - float(rng.uniform(25.0, 45.0))])
        elif rng.uniform() < 0.6:
            side_lane_traffic(d, lane_id, v0 * float(rng.uniform(0.85, 1.0)), [EGO_S0 + float(rng.uniform(-40, 40))])
    _background(d, road, limit, length, parked_cars=1, pedestrians=2)
    d.metadata.update(situation="a vehicle cuts in from the next lane with a short gap; yield",
                      cut_in_side="left" if side > 0 else "right", cut_in_t=t_c, cut_in_gap=gap,
                      cut_in_id=AGENT_ID0 + d.agents.index(cutter), source_lane=src)


# ------------------------------------------------------------ 7. unprotected left turn, dense oncoming
def unprotected_left_dense_oncoming(d: Draft) -> None:
    """A permissive left turn (green, no arrow) across a dense oncoming stream: gaps of 1.5-2.6 s, too short
    to turn in, then one real gap of 7-10 s. The expert waits at its stop line and turns in the real gap."""
    _start(d)
    rng = d.rng
    inter, lanes, limit = _junction(d, limit=float(rng.uniform(11.0, 14.0)))
    route = junction_route(inter, "S", "W", 0)
    d.route_path = None  # the route is the turn itself: the decision is when, not where
    s_line, t_arrive = _ego_approaching(d, route, limit, gap_range=(15.0, 30.0))
    set_signals(d, inter, {"NS": [(-100.0, 1e3)], "EW": []})
    speed = float(rng.uniform(0.7, 0.9) * limit)
    t_gap = t_arrive + float(rng.uniform(1.0, 2.5))  # the stream's last vehicle before the gap passes then
    gap = float(rng.uniform(7.0, 10.0))
    passes = 0
    for li in range(len(inter.arms["N"].incoming)):
        on = junction_route(inter, "N", "S", li)
        p = junction_path(d, on)
        n_line = stop_line_s(d, on)
        # front at the stop line at each time: back from t_gap in short headways, then after the gap
        t = t_gap - float(rng.uniform(0.0, 0.8))
        times = []
        while t > -1.5:
            times.append(t)
            t -= float(rng.uniform(1.5, 2.6))
        after = t_gap + gap + float(rng.uniform(0.0, 1.5))
        for tp in sorted(times) + [after]:
            role = "yield" if tp <= t_gap else "none"
            d.add(vehicle_on_path(rng, p, d.n, DT, n_line - speed * tp + 2.5, speed, kind=vehicle_kind(rng, 0.1),
                                  role=role))
            passes += role == "yield"
    d.yield_hold_s = s_line
    d.yield_post_s = float(rng.uniform(0.5, 1.2))
    for name in ("E", "W"):  # cross traffic waits at its red lights
        lanes_x = junction_route(inter, name, {"E": "W", "W": "E"}[name], 0)
        px = junction_path(d, lanes_x)
        d.add(vehicle_on_path(rng, px, d.n, DT, stop_line_s(d, lanes_x) - FRONT - 2.0 + 1.5, 0.0, kind="car"))
    d.instruction = "turn left at the intersection"
    d.metadata.update(situation="an unprotected left turn across dense oncoming traffic; wait for a real gap, go",
                      gap_start_t=t_gap, gap_s=gap, stream_vehicles=passes)


# ------------------------------------------------------------------ 2. construction cones, nudge slowly
def construction_cones_narrow_lane(d: Draft) -> None:
    """A work zone: a line of cones tapers into the right side of the ego's lane, runs straight, tapers out.
    The expert slows to a work-zone speed and nudges left within the drivable area (a little over its left
    lane line), keeping clear of traffic beside it."""
    _start(d)
    rng = d.rng
    limit = float(rng.uniform(11.0, 15.0))
    fwd = int(rng.integers(1, 3))
    road, lane, length = _road(d, limit, fwd, 1, ego_lane=fwd - 1)
    w = road.lane_width
    d.ego_v0 = float(rng.uniform(0.8, 0.95) * limit)
    d.driver = Driver.sample(rng)
    # the cone line, from the lane's right edge: with a lane beside the ego's, deeper than a nudge inside
    # the lane clears; with oncoming traffic beside it, only as deep as leaves the oncoming lane usable
    intrusion = float(rng.uniform(1.2, 1.6)) if fwd > 1 else float(rng.uniform(0.8, 1.1))
    taper, straight = float(rng.uniform(8.0, 12.0)), float(rng.uniform(15.0, 30.0))
    s_z = EGO_S0 + FRONT + float(rng.uniform(45.0, 65.0))  # where the taper starts
    s_end = s_z + 2 * taper + straight
    spacing = float(rng.uniform(2.5, 4.0))
    for s in np.arange(s_z, s_end + 1e-6, spacing):
        u = min(1.0, (s - s_z) / taper, (s_end - s) / taper)
        _cone(d, _pose_at(d, lane, float(s), -w / 2 + 0.25 + (intrusion - 0.25) * max(u, 0.0)))
    # a worker or two inside the zone, between the cones and the kerb
    for _ in range(int(rng.integers(0, 3))):
        s = float(rng.uniform(s_z + taper, s_end - taper))
        a = _pose_at(d, lane, s, -w / 2 - 0.4)[:2]
        b = _pose_at(d, lane, s + float(rng.uniform(-4, 4)), -w / 2 - 1.2)[:2]
        d.add(walker(rng, a, b, d.n, DT, float(rng.uniform(0.0, 8.0)), float(rng.uniform(0.5, 1.0))))
    shift = intrusion + 0.25 + float(rng.uniform(0.4, 0.6) if fwd > 1 else 0.4) - (w / 2 - HALF_W)  # cone: 0.25
    s_len = float(rng.uniform(18.0, 26.0))
    s_a = s_z - FRONT - 0.6 * s_len
    s_b = s_end + REAR
    d.ego_path = shifted_path(lane_path(d, lane), [(s_a, s_len, shift), (s_b, s_len, -shift)])
    v_zone = float(rng.uniform(6.0, 8.5))
    d.speed_caps.append((s_a - 5.0, s_b + s_len, v_zone))
    if fwd > 1:  # traffic in the lane beside the zone, at the work-zone speed too: behind the ego, and ahead
        side_lane_traffic(d, road.forward[0], v_zone * float(rng.uniform(0.9, 1.0)),
                          [s_end + float(rng.uniform(20.0, 60.0))])
    if road.backward:
        oncoming_traffic(d, road, limit, 3, (EGO_S0, length - 20))
    kerb_life(d, road, (10.0, min(length - 10, EGO_S0 + 200)), parked_cars=2, pedestrians=2,
              keep_clear=[(s_z - 15.0, s_end + 15.0)])
    d.metadata.update(situation="cones narrow the ego's lane (a work zone); nudge left at reduced speed",
                      zone_start_s=s_z, zone_end_s=s_end, cone_intrusion=intrusion, nudge_offset=shift,
                      zone_speed=v_zone)


# ------------------------------------------------------------------------ 8. yellow in the dilemma zone
def yellow_light_dilemma_zone(d: Draft) -> None:
    """The ego's light turns yellow (3 s, then red) as it approaches at speed. Where a comfortable stop
    (<= 2.5 m/s^2) is possible, the expert stops at the line; where it is not (1.2-2 s from the line, a stop
    would take >= 3.3 m/s^2), it goes on through on yellow. Like a driver watching a stale green, the expert
    (which knows the log) eases off a little before the yellow where it will stop."""
    _start(d)
    rng = d.rng
    limit = float(rng.uniform(13.0, 16.0))
    inter, lanes, limit = _junction(d, limit=limit)
    route = junction_route(inter, "S", "N", int(rng.integers(lanes)))
    d.ego_v0 = v0 = float(rng.uniform(0.85, 0.95) * limit)
    d.v_desired = v0
    d.driver = Driver.sample(rng, stop_margin=float(rng.uniform(1.0, 2.0)))
    t_y = float(rng.uniform(3.5, 5.5))
    go = bool(rng.uniform() < 0.5)
    if go:
        dist = v0 * float(rng.uniform(1.2, 2.0))  # front bumper to the line when it turns yellow
        if v0**2 / (2 * max(dist - d.driver.stop_margin, 0.1)) < 3.3:
            raise ScenarioGenerationError("yellow_light_dilemma_zone: a stop would be comfortable")
        d.stop_on_yellow = False
    else:
        decel = float(rng.uniform(1.5, 2.2))
        dist = v0**2 / (2 * decel) + d.driver.stop_margin
        # at rest at the line a little after a stop at that deceleration would end (red till the end)
        d.rest_windows.append((int(round((t_y + 1.3 * v0 / decel + 1.5) / DT)), d.n - 1))
    s_line = stop_line_s(d, route)
    d.route_lanes = route
    d.ego_s0 = s_line - FRONT - dist - v0 * t_y
    if d.ego_s0 < 10.0:
        raise ScenarioGenerationError("yellow_light_dilemma_zone: arm too short")
    t_cross_green = t_y + 3.0 + 1.0  # one second of all-red
    set_signals(d, inter, {"NS": [(-100.0, t_y)], "EW": [(t_cross_green, 1e3)]})
    # cross traffic waits at its red light and starts on its green
    for name in ("E", "W"):
        lanes_x = junction_route(inter, name, {"E": "W", "W": "E"}[name], 0)
        px = junction_path(d, lanes_x)
        n0 = int(round((t_cross_green + float(rng.uniform(0.8, 1.5))) / DT))
        v = np.zeros(d.n)
        v[n0:] = speed_profile(d.n - n0, DT, 0.0, [(0.0, 0.7 * limit)], accel=1.3)
        d.add(vehicle_on_path(rng, px, d.n, DT, stop_line_s(d, lanes_x) - 3.0, 0.0, speeds=v, kind="car"))
    d.instruction = "go straight through the intersection"
    d.metadata.update(situation="the light turns yellow in the dilemma zone: stop if comfortable, else go",
                      variant="go" if go else "stop", yellow_at=t_y, distance_at_yellow=dist, speed=v0)


# --------------------------------------------------------------------------- 6. lane drop, zipper merge
def lane_drop_zipper_merge(d: Draft) -> None:
    """The ego's (right) lane ends: it tapers into the lane on its left, which carries a dense stream
    (1.2-1.6 s headways). The expert merges at the taper (zipper) into the one gap left for it, adjusting
    its speed to sit behind the vehicle ahead of the gap."""
    from ...types import BoundaryType
    _start(d)
    rng = d.rng
    b = d.builder
    limit = float(rng.uniform(11.0, 15.0))
    w = 3.6
    v = float(rng.uniform(0.55, 0.8) * limit)
    length = EGO_S0 + limit * T_ALL + 150.0
    ref = np.column_stack([np.arange(0.0, length + 1e-9, 1.0), np.zeros(int(length) + 1), np.zeros(int(length) + 1)])
    s_taper = EGO_S0 + float(rng.uniform(35.0, 60.0)) + v * 2.0
    taper = float(rng.uniform(25.0, 35.0))
    s_end = s_taper + taper
    k_end = int(round(s_end))
    bwd = int(rng.integers(0, 2))
    centre = BoundaryType.SOLID if bwd else BoundaryType.ROAD_EDGE
    left = offset_path(ref, -w / 2)
    l1 = b.add_lane(left[:k_end + 1], w, limit, centre, BoundaryType.DASHED)
    l2 = b.add_lane(left[k_end:], w, limit, centre, BoundaryType.ROAD_EDGE)
    b.connect(l1, l2)
    base = ArcPath(offset_path(ref[:k_end + 1], -1.5 * w), resample=0.5)
    r_path = shifted_path(base, [(s_taper, taper, w)])
    r_path = np.concatenate([r_path, left[k_end:k_end + 1]])
    r = b.add_lane(r_path, w, limit, BoundaryType.DASHED, BoundaryType.ROAD_EDGE)
    b.connect(r, l2)
    b.set_neighbors(l1, r)
    if bwd:
        b.add_road(ref, 0, bwd, w, limit)
    b.drivable.append(np.concatenate([ref[:, :2], offset_path(ref, -w)[::-1, :2]]))
    b.drivable.append(np.concatenate([offset_path(r_path, w / 2)[:, :2], offset_path(r_path, -w / 2)[::-1, :2]]))
    d.route_lanes = [r, l2]
    d.ego_s0 = EGO_S0
    d.ego_v0 = v
    d.v_desired = v
    d.driver = drv = Driver.sample(rng)
    route = np.concatenate([r_path[:-1], left[k_end:]])
    d.ego_path = d.route_path = route
    # the stream: the gap left for the ego (where it is), dense headways elsewhere
    lp = ArcPath(left, resample=0.5)
    kind = vehicle_kind(rng, 0.1)
    size_a = sample_size(rng, kind)
    s = EGO_S0 + FRONT + drv.min_gap + drv.headway * v + float(rng.uniform(1.0, 3.0)) + size_a[0] / 2
    d.add(vehicle_on_path(rng, lp, d.n, DT, s, v, kind=kind, size=size_a, role="lead"))
    front_of = s + size_a[0] / 2
    for _ in range(int(rng.integers(3, 6))):
        kind = vehicle_kind(rng, 0.1)
        size = sample_size(rng, kind)
        s = front_of + v * float(rng.uniform(1.2, 1.6)) + size[0] / 2
        d.add(vehicle_on_path(rng, lp, d.n, DT, s, v, kind=kind, size=size, role="lead"))
        front_of = s + size[0] / 2
    rear_of = EGO_S0 - REAR - v * float(rng.uniform(1.2, 1.5)) - 3.0 - float(rng.uniform(0.0, 3.0))
    for _ in range(int(rng.integers(3, 6))):
        kind = vehicle_kind(rng, 0.1)
        size = sample_size(rng, kind)
        s = rear_of - size[0] / 2
        d.add(vehicle_on_path(rng, lp, d.n, DT, s, v, kind=kind, size=size))
        rear_of = s - size[0] / 2 - v * float(rng.uniform(1.2, 1.6))
    d.metadata.update(situation="the ego's lane ends; merge into the one gap of a dense stream at the taper "
                                "(zipper)", taper_start_s=s_taper, lane_end_s=s_end, ending_lane=r, through_lane=l2,
                      stream_speed=v)


# ------------------------------------------------------------------------ 10. lead stopping to park
def lead_stopping_to_park(d: Draft) -> None:
    """The vehicle ahead slows down and pulls into a parking space on the shoulder between parked cars. The
    expert follows it down, waits while it is still in the lane, and drives on once it is out."""
    _start(d)
    rng = d.rng
    limit = float(rng.uniform(10.0, 14.0))
    fwd = int(rng.integers(1, 3))
    road, lane, length = _road(d, limit, fwd, int(rng.integers(1, 3)), ego_lane=fwd - 1, shoulder=2.5)
    w = road.lane_width
    d.ego_v0 = v0 = float(rng.uniform(0.7, 0.85) * limit)
    d.driver = drv = Driver.sample(rng)
    d.ego_path = d.builder.lane_path(lane)
    kind = "car" if rng.uniform() < 0.7 else "suv"
    size = sample_size(rng, kind)
    s0 = EGO_S0 + FRONT + drv.min_gap + drv.headway * v0 + float(rng.uniform(3.0, 8.0)) + size[0] / 2
    t_b = float(rng.uniform(2.5, 4.0))
    creep = float(rng.uniform(1.5, 2.5))
    t_stop = t_b + float(rng.uniform(5.0, 6.5))
    speeds = speed_profile(d.n, DT, v0, [(t_b, creep), (t_stop, 0.0)], decel=2.0)
    s_t = s0 + np.concatenate([[0.0], np.cumsum(0.5 * (speeds[1:] + speeds[:-1]) * DT)])
    s_stop = float(s_t[-1])
    pull = float(rng.uniform(11.0, 15.0))
    out = -(w / 2 + 1.25)  # the middle of the shoulder
    path = ArcPath(shifted_path(lane_path(d, lane), [(s_stop - pull - 1.0, pull, out)]))
    states = np.column_stack([path.poses(s_t), np.zeros((d.n, 2))])
    heading = states[:, 2]
    states[:, 3], states[:, 4] = speeds * np.cos(heading), speeds * np.sin(heading)
    d.add(AgentLog(kind, size, states, np.ones(d.n, bool), "lead"))
    # the space it parks in: a car parked behind it (clear of its way in) and one in front
    ref_lane = lane_path(d, lane)
    for gap_behind in (-(pull + 3.0 + float(rng.uniform(0.0, 3.0))), float(rng.uniform(2.5, 4.0))):
        other = sample_size(rng, "car")
        s_p = s_stop + np.sign(gap_behind) * (size[0] / 2 + abs(gap_behind) + other[0] / 2)
        _parked(d, _static_vehicle(offset_path(ref_lane.poses(np.array([s_p])), out)[0], other, d.n))
    if road.backward:
        oncoming_traffic(d, road, limit, 2, (EGO_S0, length - 20))
    kerb_life(d, road, (10.0, min(length - 10, EGO_S0 + 200)), parked_cars=2, pedestrians=2,
              keep_clear=[(s_stop - 30.0, s_stop + 15.0)])
    d.metadata.update(situation="the lead vehicle slows and pulls into a parking space; wait, then pass",
                      park_s=s_stop, lead_stop_t=t_stop)


# ------------------------------------------------------------ 9. emergency vehicle from behind
def emergency_vehicle_from_behind(d: Draft) -> None:
    """An emergency vehicle comes up fast from behind in the ego's lane. The expert pulls half onto the
    shoulder and slows right down (held where it pulled over until the vehicle has gone by, straddling the
    lane's left line a little), then returns to its lane and drives on. nuPlan's metrics do not score
    this one: being hit from behind is never the ego's fault."""
    _start(d)
    rng = d.rng
    limit = float(rng.uniform(11.0, 14.0))
    fwd = int(rng.integers(1, 3))
    road, lane, length = _road(d, limit, fwd, 1, ego_lane=fwd - 1, shoulder=2.5, extra=320.0)
    ego0 = d.ego_s0 = EGO_S0 + 160.0  # room behind for the emergency vehicle to come from
    d.ego_v0 = v0 = float(rng.uniform(0.75, 0.9) * limit)
    d.driver = Driver.sample(rng)
    base = lane_path(d, lane)
    shift = -float(rng.uniform(2.3, 2.6))  # half onto the shoulder
    s_a = ego0 + v0 * float(rng.uniform(2.0, 3.0))
    s_len = float(rng.uniform(24.0, 30.0))
    s_stop = s_a + s_len + float(rng.uniform(4.0, 8.0))  # where it has slowed right down, pulled over
    d.speed_caps.append((s_a + 0.5 * s_len, s_stop + 3.0, float(rng.uniform(4.0, 6.0))))
    # the emergency vehicle: an ambulance-sized van, 1.7-2.1 x the ego's speed
    size = (float(rng.uniform(6.0, 7.0)), float(rng.uniform(2.2, 2.4)))
    v_ev = float(min(2.0 * limit, v0 * rng.uniform(1.6, 2.0)))
    t_pass = (s_stop - ego0) / (0.7 * v0) + float(rng.uniform(0.5, 2.0))  # alongside the ego about then
    s_ev0 = s_stop - v_ev * t_pass
    if s_ev0 > ego0 - REAR - size[0] / 2 - 25.0 or s_ev0 < 5.0:
        raise ScenarioGenerationError("emergency_vehicle_from_behind: starts too close or off the road")
    ev_path = ArcPath(shifted_path(base, [(s_stop - 40.0, 20.0, 0.6), (s_stop + 15.0, 20.0, -0.6)]))
    ev = d.add(vehicle_on_path(rng, ev_path, d.n, DT, s_ev0, v_ev, kind="truck", size=size))
    # back to the lane once it has passed: the ego holds at s_stop until its rear is 10 m ahead of the ego
    s_ev = ev_path.project(ev.states[:, :2])[0] - size[0] / 2
    k_go = _first_frame(s_ev > s_stop + FRONT + 10.0, d.n)
    if k_go > 130:
        raise ScenarioGenerationError("emergency_vehicle_from_behind: passes too late")
    _hold_until(d, s_stop, k_go)
    s_back = s_stop + 0.5
    d.ego_path = shifted_path(base, [(s_a, s_len, shift), (s_back, float(rng.uniform(22.0, 30.0)), -shift)])
    if road.backward:
        oncoming_traffic(d, road, limit, 2, (ego0, length - 20))
    if fwd > 1:  # traffic in the other lane also makes way: it slows and keeps to its lane, well ahead
        side_lane_traffic(d, road.forward[0], v0 * float(rng.uniform(0.8, 0.95)), [s_stop + 40.0])
    kerb_life(d, road, (10.0, min(length - 10, ego0 + 200)), parked_cars=2, pedestrians=2,
              keep_clear=[(s_a - 10.0, s_stop + 40.0)])
    d.metadata.update(situation="an emergency vehicle approaches fast from behind; pull over, let it pass",
                      emergency_id=AGENT_ID0 + d.agents.index(ev), pull_over_s=s_a, stop_s=s_stop,
                      emergency_speed=v_ev)
