import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st

from shield import ConfigError, Level, LightState, Maneuver, config_from_dict, load_config
from shield.check import PreparedScene, check_trajectory
from shield.geometry import box_corners, box_distance
from shield.rules import (
    collision_rule,
    drivable_area_rule,
    kinematics_rule,
    lane_boundary_rule,
    prepare_boundaries,
    speed_limit_rule,
    traffic_light_rule,
)
from shield.types import LaneBoundary
from tests.builders import H, red_light, road_map, straight

box = st.tuples(st.floats(-20, 20), st.floats(-20, 20), st.floats(-np.pi, np.pi), st.floats(0.1, 8),
                st.floats(0.1, 4))


@settings(max_examples=300, deadline=None)
@given(box, box)
def test_box_distance_matches_shapely(a, b):
    ca, cb = np.array(a[:3]), np.array(b[:3])
    d = box_distance(ca[None], a[3], a[4], cb[None], b[3], b[4])[0]
    pa = shapely.Polygon(box_corners(ca, a[3], a[4]))
    pb = shapely.Polygon(box_corners(cb, b[3], b[4]))
    assert abs(d - pa.distance(pb)) < 1e-9


def _collide(gap, lat=0.0):
    """Ego box 5 x 2 m at the origin (sizes exactly representable so the boundary is exact); an agent 4 x 2 m
    ahead with a gap `gap` between the bumpers (or beside, centre at `lat`)."""
    times = np.array([0.5])
    ego_c = np.array([[0.0, 0.0, 0.0]])
    x = 2.5 + gap + 2.0 if lat == 0 else 0.0
    ag = np.array([[[x, lat, 0.0]]])
    return collision_rule(times, ego_c, 5.0, 2.0, np.array([3]), np.array([[4.0, 2.0]]), ag,
                          np.ones((1, 1), bool), 3.0, 1.5)


@pytest.mark.parametrize("gap,level", [(3.0, Level.NONE), (2.999, Level.HAZARD), (1.5, Level.HAZARD),
                                       (1.499, Level.CRITICAL), (0.0, Level.COLLISION), (-1.0, Level.COLLISION)])
def test_collision_thresholds_exact(gap, level):
    r = _collide(gap)
    assert r.level[0] == level
    assert r.min_distance[0] == pytest.approx(max(gap, 0.0), abs=1e-12)
    assert r.side[0] == 0  # front


def test_collision_side_left_and_report_fields():
    r = _collide(None, lat=1.0 + 1.0 + 1.0)  # 1.0 m to the left
    assert r.level[0] == Level.CRITICAL and r.side[0] == 2
    v = r.violations[0]
    assert (v.rule, v.agent_id, v.threshold, v.detail) == ("collision", 3, 1.5, "left")


def _tl(states, v=10.0, line_x=60.0, times=None):
    t, p = straight(v)
    speeds = np.full(t.size, v)
    return traffic_light_rule(np.zeros(3), t, p, speeds, v, 4.049, 1.15, np.array([[[line_x, -2], [line_x, 2]]]),
                              np.asarray(states)[None], H, np.array([True]), 3.0, 0.5)


def test_red_light_crossing_flagged_green_not():
    assert [v.detail.split()[0] for v in _tl(np.full(80, LightState.RED))] == ["red_light"]
    assert _tl(np.full(80, LightState.GREEN)) == []


def test_light_turning_red_mid_horizon():
    # front bumper reaches x=60 at t = (60-4.049)/10 = 5.6 s
    st = np.where(H < 4.0, LightState.GREEN, LightState.RED)
    v = _tl(st)
    assert len(v) == 1 and v[0].level == Level.CRITICAL and v[0].time == pytest.approx(5.595, abs=1e-3)
    st_late = np.where(H < 6.0, LightState.GREEN, LightState.RED)   # red only after we passed
    assert _tl(st_late) == []


def test_yellow_stop_if_doable_else_proceed():
    far = np.full(80, LightState.YELLOW)
    assert _tl(far)[0].detail.startswith("yellow_light_stoppable")       # 56 m at 10 m/s: 0.9 m/s2 needed
    near = _tl(far, v=15.0, line_x=14.0)                                 # 10 m at 15 m/s: 11 m/s2 needed
    assert near == []


def test_speed_limit_over_and_accelerating_at_limit():
    t = 0.5 * np.arange(1, 17)
    lim = np.full(16, 10.0)
    v = speed_limit_rule(t, np.full(16, 10.5), np.zeros(16), lim)
    assert [x.detail for x in v] == ["overspeed"] and v[0].value == 10.5
    v = speed_limit_rule(t, np.full(16, 10.0), np.full(16, 0.5), lim)       # at the limit, accelerating
    assert [x.detail for x in v] == ["accel_at_limit"]
    assert speed_limit_rule(t, np.full(16, 9.0), np.full(16, 0.5), lim) == []   # below: may accelerate
    assert speed_limit_rule(t, np.full(16, 10.0), np.zeros(16), lim) == []      # at the limit, cruising
    assert speed_limit_rule(t, np.full(16, 10.4), np.zeros(16), lim, tolerance=0.5) == []


@pytest.mark.parametrize("outside,flag", [(0.29, False), (0.31, True)])
def test_drivable_area_corner_tolerance(outside, flag):
    area = shapely.box(-100, -5.0, 100, 5.0)
    c = box_corners(np.array([[0.0, 5.0 + outside - 2.297 / 2, 0.0]]), 5.176, 2.297)
    v = drivable_area_rule(np.array([0.5]), c, area, 0.3)
    assert bool(v) == flag
    if flag:
        assert v[0].value == pytest.approx(0.31) and v[0].level == Level.CRITICAL


def test_unannounced_lane_change_and_road_edge():
    segs = prepare_boundaries([LaneBoundary(np.array([[-10, 1.75], [100, 1.75]]), True),
                               LaneBoundary(np.array([[-10, 5.25], [100, 5.25]]), False)])
    t = 0.5 * np.arange(1, 17)
    c = np.column_stack([np.concatenate([[0], 10 * t]), np.linspace(0, 3.5, 17), np.zeros(17)])
    v = lane_boundary_rule(t, c, *segs, Maneuver.FOLLOW_LANE)
    assert [x.detail for x in v] == ["unannounced_crossing_left"]
    assert lane_boundary_rule(t, c, *segs, Maneuver.CHANGE_LANE_LEFT) == []
    assert lane_boundary_rule(t, c, *segs, Maneuver.CHANGE_LANE_RIGHT)[0].detail == "unannounced_crossing_left"
    c2 = c.copy()
    c2[:, 1] = np.linspace(0, 7.0, 17)
    assert "road_edge_left" in [x.detail for x in lane_boundary_rule(t, c2, *segs, Maneuver.CHANGE_LANE_LEFT)]



def test_a_divider_the_route_itself_crosses_is_no_finding_but_a_road_edge_stays_one():
    """A merge: the route's centreline runs from y = 0 over a painted divider at y = 1.75 into the lane beside.
    Following it is announced by the route; the same path over a divider the route does not cross is not,
    and a road edge is critical whatever the route does."""
    divider = LaneBoundary(np.array([[-10, 1.75], [100, 1.75]]), True)
    other = LaneBoundary(np.array([[-10, -1.75], [100, -1.75]]), True)
    edge = LaneBoundary(np.array([[-10, 1.75], [100, 1.75]]), False)
    t = 0.5 * np.arange(1, 17)
    c = np.column_stack([np.concatenate([[0], 10 * t]), np.linspace(0, 3.5, 17), np.zeros(17)])
    route = np.column_stack([np.linspace(-10, 100, 45), np.clip(np.linspace(-10, 100, 45) * 0.05, 0, 3.5)])
    mirrored = c * [1, -1, 1]
    assert lane_boundary_rule(t, c, *prepare_boundaries([divider]), Maneuver.FOLLOW_LANE, route) == []
    assert [x.detail for x in lane_boundary_rule(t, c, *prepare_boundaries([divider]), Maneuver.FOLLOW_LANE)] == \
        ["unannounced_crossing_left"]
    assert [x.detail for x in lane_boundary_rule(t, mirrored, *prepare_boundaries([divider, other]),
                                                 Maneuver.FOLLOW_LANE, route)] == ["unannounced_crossing_right"]
    assert [x.detail for x in lane_boundary_rule(t, c, *prepare_boundaries([edge]), Maneuver.FOLLOW_LANE, route)] == \
        ["road_edge_left"]

@pytest.mark.parametrize("mutate,detail", [
    (lambda t, p: (t, np.where(np.arange(16)[:, None] == 3, np.nan, p)), "non_finite"),
    (lambda t, p: (t[:5], p[:5]), "pose_count"),
    (lambda t, p: (t, p.reshape(-1)[:32]), "poses_shape"),
    (lambda t, p: (np.where(np.arange(16) == 15, np.inf, t), p), "non_finite"),
    (lambda t, p: (np.where(np.arange(16) == 7, t[6], t), p), "times_not_increasing"),
    (lambda t, p: (t - t[0], p), "times_not_increasing"),
    (lambda t, p: (t * 1.1, p), "horizon_too_long"),
])
def test_kinematics_structure(mutate, detail, cfg):
    t, p = straight()
    t2, p2 = mutate(t, p)
    v, m = kinematics_rule(np.zeros(3), 10.0, 0.0, t2, p2, cfg)
    assert m is None and v[0].detail.startswith(detail) and v[0].level == Level.CRITICAL


def test_order_fault_is_the_numpy_checks_it_replaces():
    """structure_violations' compiled value check gives what np.isfinite and the times' step signs give (1 for
    a value not finite first, 2 for times not starting after 0 and increasing), compiled and as Python."""
    from shield.rules.kinematics import _order_fault

    rng = np.random.default_rng(3)
    seen = set()
    for _ in range(300):
        t = np.cumsum(rng.uniform(-0.05, 0.5, 16)) + rng.uniform(-0.1, 0.2)
        p = rng.normal(0, 10, (16, 3))
        if rng.random() < 0.3:
            (t if rng.random() < 0.5 else p.reshape(-1))[rng.integers(0, 16)] = rng.choice([np.nan, np.inf, -np.inf])
        want = 1 if not (np.isfinite(p).all() and np.isfinite(t).all()) else \
            2 if t[0] <= 0 or (np.diff(t) <= 0).any() else 0
        seen.add(want)
        assert _order_fault(t, p) == want and _order_fault.py_func(t, p) == want
        view = np.concatenate([p, np.zeros((16, 2))], axis=1)[:, :3]       # a strided view, as callers pass
        assert _order_fault(t, view) == want
    assert seen == {0, 1, 2}


def test_kinematics_reach_and_bounds(cfg):
    t, p = straight(10.0)
    assert kinematics_rule(np.zeros(3), 10.0, 0.0, t, p, cfg)[0] == []
    far = p.copy()
    far[:, 0] += 5.0                                   # first pose 5 m further than reachable
    assert "first_pose_longitudinal" in [v.detail for v in kinematics_rule(np.zeros(3), 10.0, 0.0, t, far, cfg)[0]]
    side = p.copy()
    side[:, 1] += 3.0
    assert "first_pose_lateral" in [v.detail for v in kinematics_rule(np.zeros(3), 10.0, 0.0, t, side, cfg)[0]]
    hard = np.stack([10 * t - 3.0 * t ** 2, 0 * t, 0 * t], 1)   # -6 m/s2 braking ... then reversing
    d = [v.detail for v in kinematics_rule(np.zeros(3), 10.0, 0.0, t, hard, cfg)[0]]
    assert "decel" in d and "reversing" in d
    yaw = p.copy()
    yaw[:, 2] = 1.2 * t                                 # 1.2 rad/s
    assert "yaw_rate" in [v.detail for v in kinematics_rule(np.zeros(3), 10.0, 0.0, t, yaw, cfg)[0]]


def test_config_defaults_and_unknown_keys():
    c = load_config()
    assert (c.hazard_distance, c.critical_distance, c.drivable_tolerance, c.yaw_rate_max) == (3.0, 1.5, 0.3, 0.9)
    with pytest.raises(ConfigError, match="hazrd_distance"):
        config_from_dict({"hazrd_distance": 3})
    with pytest.raises(ConfigError, match="rules.colision"):
        load_config(overrides={"rules": {"colision": False}})
    assert load_config(overrides={"rules": {"collision": False}}).rules.collision is False


def test_check_trajectory_all_rules_on_scene(ego, cfg):
    t, p = straight(10.0)
    prep = PreparedScene(ego, None, red_light(), road_map())
    r = check_trajectory(prep, t, p, "follow_lane", cfg)
    assert [v.rule for v in r.violations] == ["traffic_light"] and not r.passes
    prep = PreparedScene(ego, None, None, road_map(limit=9.0))
    r = check_trajectory(prep, t, p, "follow_lane", cfg)
    assert {v.detail for v in r.violations} == {"overspeed"}


def _bounds_by_arrays(times, motion, cfg):
    """bounds_violations' definition as (7, T) array passes: magnitude per bound, non-finite as -inf, one
    finding per bound above it at its first worst sample."""
    from shield.rules.kinematics import _BOUNDS

    k = 1.0 + cfg.kinematic_bound_slack
    vals = np.stack([motion.speed, motion.speed, motion.accel, motion.accel, motion.jerk, motion.curvature,
                     motion.yaw_rate])
    sign = np.array([0.0, -1.0, 1.0, -1.0, 0.0, 0.0, 0.0])
    bound = np.array([cfg.speed_max * k, cfg.max_reverse_speed, cfg.accel_max * k, -cfg.accel_min * k,
                      cfg.jerk_max * k, cfg.max_curvature * k, cfg.yaw_rate_max * k])
    mag = np.where(sign[:, None] == 0.0, np.abs(vals), sign[:, None] * vals)
    mag = np.where(np.isfinite(mag), mag, -np.inf)
    worst = mag.max(axis=1)
    return [(_BOUNDS[r], float(times[int(np.argmax(mag[r]))]), float(vals[r, int(np.argmax(mag[r]))]), float(bound[r]))
            for r in np.nonzero(worst > bound)[0]]


def test_bounds_violations_equal_their_array_definition():
    """The compiled worst-sample pass finds the same bound, time, value and threshold as the (7, T) array
    form, with NaN curvatures, ties and signs of every kind."""
    from shield import ShieldConfig
    from shield.motion import Motion
    from shield.rules.kinematics import _worst_samples, bounds_violations

    cfg = ShieldConfig()
    rng = np.random.default_rng(5)
    times = 0.5 * np.arange(1, 17)
    for trial in range(300):
        scale = rng.uniform(0.1, 40.0)
        arrays = [rng.normal(0.0, scale, 16) for _ in range(6)]
        arrays[5][rng.random(16) < 0.3] = np.nan                     # curvature: NaN where steps are short
        if trial % 7 == 0:
            arrays[0][3] = arrays[0][9] = -arrays[0].min() + 100.0   # a tie: the first worst is reported
        m = Motion(*arrays)
        got = [(v.detail, v.time, v.value, v.threshold) for v in bounds_violations(times, m, cfg)]
        assert got == _bounds_by_arrays(times, m, cfg)
    worst, at = np.empty(7), np.empty(7, np.int64)
    m = Motion(*[rng.normal(0.0, 5.0, 16) for _ in range(6)])
    _worst_samples.py_func(m.speed, m.accel, m.jerk, m.curvature, m.yaw_rate, worst, at)
    w2, a2 = np.empty(7), np.empty(7, np.int64)
    _worst_samples(m.speed, m.accel, m.jerk, m.curvature, m.yaw_rate, w2, a2)
    np.testing.assert_array_equal(worst, w2)
    np.testing.assert_array_equal(at, a2)
