"""Scenario types on a road without junctions: leads, speeds, curves, lane changes, bays, crosswalks."""

from __future__ import annotations

import numpy as np

from ..agents import vehicle_on_path, walker
from ..expert import Driver
from ..generator import DT, Draft
from ..paths import ArcPath
from ..roads import offset_path, rectangle
from .common import T_ALL, kerb_life, lane_path, make_road, oncoming_traffic, side_lane_traffic, vehicle_kind

EGO_S0 = 40.0
RAMP = 90.0


def _road(d: Draft, limit: float, forward: int, backward: int, ego_lane: int | None = None, curve=None,
          extra: float = 150.0, shoulder: float = 2.5, ramp: float = 30.0):
    length = EGO_S0 + limit * T_ALL + extra
    road = make_road(d, forward, backward, limit, length, curve=curve, shoulder=shoulder, ramp=ramp)
    ego_lane = d.rng.integers(forward) if ego_lane is None else ego_lane
    lane = road.forward[int(ego_lane)]
    d.route_lanes = [lane]
    d.ego_s0 = EGO_S0
    return road, lane, int(ego_lane), length


def _background(d: Draft, road, limit, length, parked: int = 2, pedestrians: int = 3, cyclists: int = 0,
                oncoming: int = 3, keep_clear=()):
    if road.backward:
        oncoming_traffic(d, road, limit, oncoming, (EGO_S0, length - 20))
    if cyclists:
        parked = 0
    kerb_life(d, road, (10.0, min(length - 10, EGO_S0 + 200)), parked_cars=parked, pedestrians=pedestrians,
              cyclists=cyclists, keep_clear=keep_clear)


def _lead(d: Draft, lane: int, gap: float, v0: float, schedule=None, kind: str | None = None, **kw):
    p = lane_path(d, lane)
    kind = kind or vehicle_kind(d.rng, 0.1)
    return d.add(vehicle_on_path(d.rng, p, d.n, DT, EGO_S0 + gap, v0, schedule, kind=kind, role="lead", **kw))


def stopping_with_lead(d: Draft) -> None:
    rng = d.rng
    limit = float(rng.uniform(11.0, 16.0))
    road, lane, ei, length = _road(d, limit, int(rng.integers(1, 3)), int(rng.integers(1, 3)))
    d.ego_v0 = float(rng.uniform(0.75, 0.9) * limit)
    gap = d.ego_v0 * rng.uniform(1.8, 2.6) + 10.0
    t_brake = float(rng.uniform(2.5, 5.0))
    _lead(d, lane, gap, d.ego_v0, [(t_brake, 0.0)], decel=float(rng.uniform(2.0, 2.8)))
    d.rest_windows.append((int(rng.integers(145, 160)), d.n - 1))  # at rest behind it inside the 15 s
    for other in road.forward:
        if other != lane and rng.uniform() < 0.7:
            side_lane_traffic(d, other, d.ego_v0 * rng.uniform(0.6, 0.9), [EGO_S0 + rng.uniform(-30, 60)])
    _background(d, road, limit, length)
    d.metadata["situation"] = "the lead vehicle brakes to a stop ahead of the ego"


def following_lane_with_lead(d: Draft) -> None:
    rng = d.rng
    limit = float(rng.uniform(11.0, 20.0))
    road, lane, ei, length = _road(d, limit, int(rng.integers(1, 3)), int(rng.integers(0, 3)))
    v_lead = float(rng.uniform(0.65, 0.85) * limit)
    d.ego_v0 = v_lead
    gap = v_lead * rng.uniform(1.6, 2.4) + 6.0
    sched = [(float(rng.uniform(4, 8)), v_lead * rng.uniform(0.8, 1.0)), (float(rng.uniform(10, 14)), v_lead)]
    _lead(d, lane, gap, v_lead, sched)
    _background(d, road, limit, length)
    d.metadata["situation"] = "the ego follows a moving lead vehicle in its lane"


def behind_long_vehicle(d: Draft) -> None:
    rng = d.rng
    limit = float(rng.uniform(11.0, 17.0))
    road, lane, ei, length = _road(d, limit, int(rng.integers(1, 3)), int(rng.integers(1, 3)))
    v_lead = float(rng.uniform(0.55, 0.8) * limit)
    d.ego_v0 = v_lead
    kind = "truck" if rng.uniform() < 0.5 else "bus"
    gap = v_lead * rng.uniform(1.5, 2.2) + 8.0
    _lead(d, lane, gap + 6.0, v_lead, [(float(rng.uniform(5, 10)), v_lead * rng.uniform(0.7, 1.0))], kind=kind)
    _background(d, road, limit, length)
    d.metadata["situation"] = f"the ego drives behind a long vehicle ({kind})"


def high_magnitude_speed(d: Draft) -> None:
    rng = d.rng
    limit = float(rng.uniform(22.0, 30.0))
    road, lane, ei, length = _road(d, limit, 3, 0, ego_lane=int(rng.integers(0, 2)), shoulder=3.0, extra=250.0)
    d.driver = Driver.sample(rng, desired_factor=float(rng.uniform(0.92, 0.99)))
    d.ego_v0 = float(rng.uniform(0.85, 0.95) * limit)
    for other in road.forward:
        if other == lane:
            continue
        v = d.ego_v0 * rng.uniform(0.85, 1.05)
        side_lane_traffic(d, other, v, list(EGO_S0 + np.sort(rng.uniform(-60, 120, size=2)) * [1, 1]), heavy=0.3)
    d.metadata["situation"] = "highway driving near the speed limit"


def low_magnitude_speed(d: Draft) -> None:
    rng = d.rng
    limit = float(rng.uniform(8.0, 11.0))
    road, lane, ei, length = _road(d, limit, int(rng.integers(1, 3)), 1)
    v_lead = float(rng.uniform(1.0, 2.5))
    d.ego_v0 = v_lead
    sched = [(float(rng.uniform(3, 6)), float(rng.uniform(0.6, 1.5))), (float(rng.uniform(9, 12)), v_lead)]
    _lead(d, lane, 4.0 + v_lead * 2.0 + 5.0, v_lead, sched, accel=0.6, decel=1.0)
    _background(d, road, limit, length, oncoming=2)
    d.metadata["situation"] = "the ego creeps in slow traffic"


def near_multiple_vehicles(d: Draft) -> None:
    rng = d.rng
    limit = float(rng.uniform(11.0, 16.0))
    road, lane, ei, length = _road(d, limit, 3, 2, ego_lane=1)
    v = float(rng.uniform(0.45, 0.7) * limit)
    d.ego_v0 = v
    _lead(d, lane, v * rng.uniform(1.4, 2.0) + 6.0, v, [(float(rng.uniform(4, 9)), v * rng.uniform(0.8, 1.1))])
    for other in road.forward:
        if other == lane:
            continue
        pos = EGO_S0 + np.array([-14.0, 0.0, 14.0, 28.0]) + rng.uniform(-3, 3, size=4)
        side_lane_traffic(d, other, v * rng.uniform(0.9, 1.1), list(pos))
    oncoming_traffic(d, road, limit, 5, (EGO_S0 - 20, EGO_S0 + 150))
    kerb_life(d, road, (10.0, EGO_S0 + 150), parked_cars=0, pedestrians=2)
    d.metadata["situation"] = "the ego is surrounded by vehicles in every lane"


def high_lateral_acceleration(d: Draft) -> None:
    rng = d.rng
    radius = float(rng.uniform(35.0, 60.0))
    alat = float(rng.uniform(3.0, 3.8))
    v_curve = float(np.sqrt(alat * radius))
    limit = float(min(30.0, v_curve * rng.uniform(1.0, 1.1)))
    angle = float(rng.uniform(0.6, 1.0) * np.pi) * (1 if rng.uniform() < 0.5 else -1)
    arc = abs(angle) * radius
    before = EGO_S0 + float(rng.uniform(40.0, 80.0))
    curve = [(before, 0.0), (arc, np.sign(angle) / radius), (400.0, 0.0)]
    # long easements (as highway design does): the tracked ego's heading keeps up on entry and exit
    road, lane, ei, length = _road(d, limit, 2, 1, curve=curve, ramp=RAMP)
    d.driver = Driver.sample(rng, lat_accel_max=alat + 0.25, yaw_rate_max=0.8,
                             desired_factor=float(rng.uniform(0.95, 0.99)))
    d.v_desired = limit
    d.ego_v0 = float(v_curve * rng.uniform(0.9, 1.0))
    _background(d, road, limit, before + arc + 300, parked=0, pedestrians=1, oncoming=0)
    d.metadata["situation"] = f"a curve of radius {radius:.0f} m taken at {alat:.1f} m/s^2"


def changing_lane(d: Draft) -> None:
    rng = d.rng
    limit = float(rng.uniform(11.0, 20.0))
    fwd = int(rng.integers(2, 4))
    road, lane, ei, length = _road(d, limit, fwd, int(rng.integers(0, 2)))
    side = -1 if ei == 0 else (1 if ei == fwd - 1 else int(rng.choice([-1, 1])))  # -1 = to the right
    target = road.forward[ei - side]  # index grows to the right
    v = float(rng.uniform(0.7, 0.85) * limit)
    d.ego_v0 = v
    d.driver = Driver.sample(rng)
    t0, dur = float(rng.uniform(3.0, 6.0)), float(rng.uniform(4.0, 6.0))
    s_start = EGO_S0 + v * t0
    s_len = v * dur
    base = lane_path(d, lane)
    grid = np.arange(0.0, base.length, 0.5)
    u = np.clip((grid - s_start) / s_len, 0, 1)
    blend = u**3 * (10 - 15 * u + 6 * u**2)  # quintic smoothstep: zero slope and curvature at both ends
    shift = side * road.lane_width * blend
    poses = base.poses(grid)
    xy = poses[:, :2] + shift[:, None] * np.column_stack([-np.sin(poses[:, 2]), np.cos(poses[:, 2])])
    dxy = np.gradient(xy, axis=0)
    d.ego_path = np.column_stack([xy, np.arctan2(dxy[:, 1], dxy[:, 0])])
    d.route_lanes = [lane, target]
    # a slower lead in the current lane motivates the change; the target lane has a gap
    _lead(d, lane, v * 2.5 + 25.0, v * rng.uniform(0.6, 0.8))
    side_lane_traffic(d, target, v * rng.uniform(0.95, 1.1), [s_start + s_len + rng.uniform(40, 70)])
    d.agents[-1].role = "lead"
    side_lane_traffic(d, target, v * rng.uniform(0.8, 0.95), [EGO_S0 - rng.uniform(35, 60)])
    _background(d, road, limit, length, parked=0, pedestrians=2)
    d.instruction = f"change lanes to the {'left' if side > 0 else 'right'}, then follow the lane"
    d.metadata.update(situation="a lane change in the log", lane_change_start_s=s_start, lane_change_length=s_len,
                      lane_change_side="left" if side > 0 else "right")


def traversing_pickup_dropoff(d: Draft) -> None:
    rng = d.rng
    limit = float(rng.uniform(8.0, 12.0))
    road, lane, ei, length = _road(d, limit, int(rng.integers(1, 3)), 1, shoulder=0.0)
    lane = road.forward[-1]
    d.route_lanes = [lane]
    d.ego_v0 = float(rng.uniform(0.6, 0.9) * limit)
    ref = ArcPath(road.reference, resample=1.0)
    n_f = len(road.forward)
    s_bay = EGO_S0 + float(rng.uniform(30.0, 70.0))
    bay_len = float(rng.uniform(30.0, 45.0))
    centre = offset_path(ref.poses(np.array([s_bay + bay_len / 2])), -(n_f * road.lane_width + 1.5))[0]
    poly = rectangle(centre[:2], centre[2], bay_len, 3.0)
    d.builder.add_area("pickup_dropoff", poly, drivable=True)
    # cars stopped in the bay, people getting in and out beside them
    for k in range(int(rng.integers(1, 3))):
        s = s_bay + 5.0 + k * 11.0 + float(rng.uniform(0, 3))
        pose = offset_path(ref.poses(np.array([s])), -(n_f * road.lane_width + 1.5))[0]
        from ..agents import parked
        d.add(parked(rng, pose, d.n))
        kerbside = offset_path(ref.poses(np.array([s + rng.uniform(-2, 2)])), -(n_f * road.lane_width + 3.6))[0, :2]
        away = kerbside + rng.uniform(-4, 4, size=2) * [1, 0.3]
        d.add(walker(rng, kerbside, away, d.n, DT, float(rng.uniform(0, 8)), float(rng.uniform(0.8, 1.2))))
    _background(d, road, limit, length, parked=0, pedestrians=2, keep_clear=[(s_bay - 10, s_bay + bay_len + 10)])
    d.metadata.update(situation="the ego drives past a pickup/drop-off bay", bay_s=s_bay, bay_length=bay_len)


def waiting_for_pedestrian_to_cross(d: Draft) -> None:
    rng = d.rng
    limit = float(rng.uniform(9.0, 13.0))
    fwd, bwd = int(rng.integers(1, 3)), int(rng.integers(1, 3))
    road, lane, ei, length = _road(d, limit, fwd, bwd, ego_lane=fwd - 1)
    v0 = float(rng.uniform(0.7, 0.9) * limit)
    d.ego_v0 = v0
    dist = float(rng.uniform(35.0, 55.0))  # from the ego's front to the crosswalk at frame 0
    s_cw = EGO_S0 + 3.9 + dist
    ref = ArcPath(road.reference, resample=1.0)
    c = ref.poses(np.array([s_cw]))[0]
    width = (fwd + bwd) * road.lane_width
    mid = offset_path(c[None], (bwd - fwd) * road.lane_width / 2)[0]
    cw_id = d.builder.add_crosswalk(mid[:2], c[2] + np.pi / 2, width + 4.0, 4.0)
    # the pedestrian starts from the right kerb 3-4.5 s before the ego would reach the crosswalk
    t_arr = dist / v0
    t_start = max(0.5, t_arr - float(rng.uniform(3.0, 4.5)))
    right_kerb = offset_path(c[None], -(fwd * road.lane_width + 1.2))[0, :2]
    left_kerb = offset_path(c[None], bwd * road.lane_width + 1.2)[0, :2]
    along = np.array([np.cos(c[2]), np.sin(c[2])]) * rng.uniform(-1.0, 1.0)
    d.add(walker(rng, right_kerb + along, left_kerb + along, d.n, DT, t_start, float(rng.uniform(1.2, 1.6)),
                 role="yield"))
    if rng.uniform() < 0.5:  # a second one, a little behind
        d.add(walker(rng, right_kerb - along, left_kerb - along, d.n, DT, t_start + float(rng.uniform(0.5, 1.5)),
                     float(rng.uniform(1.2, 1.6)), role="yield"))
    d.yield_margin = float(rng.uniform(2.5, 4.0))
    d.yield_post_s = float(rng.uniform(0.8, 1.8))
    d.yield_hold_s = s_cw - 2.0  # the front bumper waits before the crosswalk's near edge
    kerb_life(d, road, (10.0, s_cw - 15), parked_cars=1, pedestrians=2)
    d.metadata.update(situation="a pedestrian crosses the crosswalk in front of the ego", crosswalk_id=cw_id,
                      crosswalk_s=s_cw)
