"""Red-light crossings: the front bumper over a stop line, the lane's way, while the lane driven into is red."""

import numpy as np

from align2act.core.types import LightState
from align2act.map import Lane, MapData, StopLine
from align2act.reporting.violations import red_light_violations
from tests.builders import HALF_W, red_light_scenario, straight_lane, turn_lane

RED, GREEN = int(LightState.RED), int(LightState.GREEN)


def _drive(xs, ys=None, heading=0.0):
    st = np.zeros((len(xs), 3))
    st[:, 0] = xs
    st[:, 1] = 0.0 if ys is None else ys
    st[:, 2] = heading
    return st


def test_crossing_on_red_counts_once_and_on_green_not_at_all():
    sc = red_light_scenario()  # stop line at x = 40 controlling connector 2
    ego = _drive(np.arange(100) * 1.0)  # 10 m/s through the line
    front = sc.vehicle.front_length
    got = red_light_violations(sc, ego, np.array([2]), np.full((100, 1), RED))
    assert got == [{"iteration": int(np.ceil(40.0 - front)) - 1, "stop_line": 1, "lane": 2}]
    assert red_light_violations(sc, ego, np.array([2]), np.full((100, 1), GREEN)) == []


def test_light_turning_red_after_the_crossing_is_no_violation():
    sc = red_light_scenario()
    ego = _drive(np.arange(100) * 1.0)
    k = int(np.ceil(40.0 - sc.vehicle.front_length)) - 1
    states = np.full((100, 1), GREEN)
    states[k + 1:] = RED
    assert red_light_violations(sc, ego, np.array([2]), states) == []
    states[k] = RED
    assert len(red_light_violations(sc, ego, np.array([2]), states)) == 1


def test_stopping_before_the_line_and_driving_against_the_lane_are_no_violations():
    sc = red_light_scenario()
    stops = _drive(np.minimum(np.arange(100) * 1.0, 40.0 - sc.vehicle.front_length - 1.0))
    assert red_light_violations(sc, stops, np.array([2]), np.full((100, 1), RED)) == []
    backwards = _drive(90.0 - np.arange(100) * 1.0, heading=np.pi)  # front bumper leads, travelling -x
    assert red_light_violations(sc, backwards, np.array([2]), np.full((100, 1), RED)) == []


def test_the_lane_driven_into_decides_at_a_junction():
    # one stop line in front of two connectors from the same approach: straight (red) and left (green)
    approach = straight_lane(1, -100.0, 0.0)
    straight = straight_lane(2, 0.0, 20.0, is_intersection=True)
    left = turn_lane(3, (0.0, 0.0), 12.0, np.pi / 2, "left")
    sc = red_light_scenario()
    sc.map = MapData({1: approach, 2: straight, 3: Lane(3, left.centerline, left.left_boundary, left.right_boundary,
                                                        is_intersection=True, turn="left")},
                     stop_lines=[StopLine(9, [[0.0, -HALF_W], [0.0, HALF_W]], lane_ids=(2, 3))])
    lanes, states = np.array([2, 3]), np.tile([RED, GREEN], (80, 1))
    go_straight = _drive(-20.0 + np.arange(80) * 0.8)
    assert [v["lane"] for v in red_light_violations(sc, go_straight, lanes, states)] == [2]
    # the rear axle comes up to the line, then follows the left connector (the bumper crosses on the way)
    a = np.linspace(0.0, np.pi / 2, 50)
    arc = np.column_stack([12.0 * np.sin(a), 12.0 * (1 - np.cos(a)), a])
    turn = np.vstack([_drive(-20.0 + np.arange(34) * 0.6), arc])
    assert red_light_violations(sc, turn, lanes, states) == []  # the left connector is green
    assert [v["lane"] for v in red_light_violations(sc, turn, lanes, states[:, ::-1])] == [3]
