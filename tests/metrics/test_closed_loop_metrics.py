"""Hand-built histories, one metric at a time."""

from __future__ import annotations

import numpy as np
import pytest

from align2act.map import MapData
from align2act.metrics.collisions import no_ego_at_fault_collisions
from align2act.metrics.comfort import ego_is_comfortable, phase_unwrap
from align2act.metrics.direction import driving_direction_compliance
from align2act.metrics.drivable import drivable_area_compliance
from align2act.metrics.geometry import convex_overlap
from align2act.metrics.lanes import ego_lane_context
from align2act.metrics.progress import ego_progress_along_expert_route, progress_ratio
from align2act.metrics.speed_limit import speed_limit_compliance, speed_limit_score
from align2act.metrics.ttc import time_to_collision_within_bound
from align2act.types import AgentType
from align2act.vehicle import PACIFICA
from tests.builders import DT, history, poses_along_x, scenario, single_agent, straight_map

S = 51  # 5 s of simulation
FRONT = PACIFICA.front_length  # rear axle to front bumper


def _drive(speed=10.0, n=S, x0=0.0, y=0.0):
    return poses_along_x(x0 + speed * DT * np.arange(n), y)


def _scn(map_data=None, speed=10.0):
    return scenario(map_data or straight_map(), _drive(speed, n=S + 120, x0=-20 * speed * DT), S)


def test_sat_overlap_matches_simple_cases():
    sq = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], float)
    assert convex_overlap(sq, sq + [1.9, 0]) and convex_overlap(sq, sq + [2.0, 0])  # touching counts
    assert not convex_overlap(sq, sq + [2.01, 0])
    rot = np.array([[0, 1.42], [-1.42, 0], [0, -1.42], [1.42, 0]])  # diamond, corner 1.42 from centre
    assert not convex_overlap(sq, rot + [2.43, 0]) and convex_overlap(sq, rot + [2.41, 0])
    assert convex_overlap(np.array([[0.0, -3], [0.0, 3]]), sq)
    assert not convex_overlap(np.array([[1.5, -3], [1.5, 3]]), sq)


# --- collisions -------------------------------------------------------------------------------------------

def test_collision_with_stopped_car_ahead_is_at_fault():
    scn = _scn()
    ego = _drive()
    car_x = ego[30, 0] + FRONT + 2.25 - 0.05  # the ego's bumper reaches the car's rear at step 30
    h = history(scn, ego, agents=single_agent(np.tile([car_x, 0.0, 0.0, 0.0, 0.0], (S, 1))))
    r = no_ego_at_fault_collisions(h, scn)
    assert r.score == 0.0 and len(r.events) == 1  # the overlap lasts many steps, it counts once
    e = r.events[0]
    assert (e.iteration, e.collision_type, e.at_fault, e.agent_id) == (30, "stopped_track_collision", True, 7)
    assert np.isclose(e.ego_delta_v, 0.5 * 10.0, atol=0.2)


def _side_swipe(ego_y):
    """An agent overtaking on the left and cutting into the ego's side at step 20."""
    ego = _drive(y=ego_y)
    t = np.arange(S) * DT
    agent_y = np.where(t < 2.0, 3.6, 3.6 - (t - 2.0) * 1.5) + ego_y
    states = np.column_stack([ego[:, 0] + 1.4, agent_y, np.zeros(S), np.full(S, 10.0), np.zeros(S)])
    return ego, single_agent(states)


def test_lateral_collision_in_own_lane_is_not_at_fault():
    scn = _scn()
    ego, agent = _side_swipe(0.0)
    r = no_ego_at_fault_collisions(history(scn, ego, agents=agent), scn)
    assert [e.collision_type for e in r.events] == ["active_lateral_collision"]
    assert r.score == 1.0 and not r.events[0].at_fault


def test_lateral_collision_between_lanes_is_at_fault():
    scn = _scn()
    ego, agent = _side_swipe(1.75)  # straddling the line between lanes 1 and 2
    h = history(scn, ego, agents=agent)
    assert not ego_lane_context(scn.map, h.ego_states, PACIFICA).in_lane.any()
    r = no_ego_at_fault_collisions(h, scn)
    assert [e.collision_type for e in r.events] == ["active_lateral_collision"] and r.score == 0.0


def test_rear_end_by_a_faster_car_is_not_at_fault():
    scn = _scn()
    ego = _drive()
    states = np.column_stack([ego[:, 0] - 8.0 + 0.3 * np.arange(S), np.zeros(S), np.zeros(S),
                              np.full(S, 13.0), np.zeros(S)])
    r = no_ego_at_fault_collisions(history(scn, ego, agents=single_agent(states)), scn)
    assert [e.collision_type for e in r.events] == ["active_rear_collision"] and r.score == 1.0


@pytest.mark.parametrize("agent_type,score", [(AgentType.STATIC_OBJECT, 0.5), (AgentType.PEDESTRIAN, 0.0),
                                              (AgentType.VEHICLE, 0.0)])
def test_collision_score_by_track_class(agent_type, score):
    scn = _scn()
    ego = _drive()
    x = ego[25, 0] + FRONT + 0.2
    r = no_ego_at_fault_collisions(
        history(scn, ego, agents=single_agent(np.tile([x, 0, 0, 0, 0], (S, 1)), agent_type, (0.5, 0.5))), scn)
    assert r.score == score


def test_stopped_ego_hit_is_not_at_fault():
    scn = _scn()
    ego = poses_along_x(np.zeros(S))
    states = np.column_stack([-8.0 + 0.5 * np.arange(S), np.zeros(S), np.zeros(S), np.full(S, 5.0), np.zeros(S)])
    r = no_ego_at_fault_collisions(history(scn, ego, agents=single_agent(states)), scn)
    assert r.events[0].collision_type == "stopped_ego_collision" and r.score == 1.0


# --- TTC --------------------------------------------------------------------------------------------------

def test_ttc_closing_on_a_stopped_car():
    scn = _scn()
    ego = _drive()
    gap = 15.0  # bumper to the car's rear at step 0: TTC = 1.5 s, then shrinking by 0.1 s per step
    car_x = ego[0, 0] + FRONT + gap + 2.25
    h = history(scn, ego[:8], agents=single_agent(np.tile([car_x, 0, 0, 0, 0], (8, 1))))
    r = time_to_collision_within_bound(h, scn)
    np.testing.assert_allclose(r.ttc[:6], [1.5, 1.4, 1.3, 1.2, 1.1, 1.0], atol=1e-9)
    assert r.score == 0.0 and np.isclose(r.min_ttc, 0.8)  # 0.9 and 0.8 are not above 0.95
    parked = single_agent(np.tile([car_x, 0, 0, 0, 0], (5, 1)))
    r = time_to_collision_within_bound(history(scn, ego[:5], agents=parked), scn)
    assert r.score == 1.0 and np.isclose(r.min_ttc, 1.1)


def test_ttc_ignores_agents_behind_and_beside_when_in_lane():
    scn = _scn()
    ego = _drive(n=5)
    beside = np.tile([ego[0, 0] + 1.4, 3.5, -0.3, 0, 0], (5, 1))  # next lane, angled into ours
    beside[:, 3] = 0.0
    moving = beside.copy()
    moving[:, 3:5] = [9.6, -3.0]
    r = time_to_collision_within_bound(history(scn, ego, agents=single_agent(moving)), scn)
    assert np.all(np.isinf(r.ttc)) and r.score == 1.0


# --- drivable area -------------------------------------------------------------------------------------------

@pytest.mark.parametrize("outside,score", [(0.29, 1.0), (0.31, 0.0)])
def test_drivable_area_tolerance(outside, score):
    m = straight_map(two_lanes=False)  # lane 1 spans y in [-1.75, 1.75]
    y = 1.75 + outside - PACIFICA.width / 2  # left corners `outside` m beyond the lane edge
    scn = _scn(m)
    r = drivable_area_compliance(history(scn, _drive(y=y)), scn)
    assert r.score == score and np.isclose(r.max_outside_m, outside, atol=1e-6)


def test_drivable_area_explicit_polygon_and_lanes_both_count():
    lane_only = straight_map(two_lanes=False)
    wide = MapData(lanes=lane_only.lanes, drivable_area=[np.array([[-100, 0.0], [400, 0.0], [400, 6], [-100, 6]])])
    scn = _scn(wide)
    assert drivable_area_compliance(history(scn, _drive(y=3.0)), scn).score == 1.0
    assert drivable_area_compliance(history(scn, _drive(y=-0.5)), scn).score == 1.0  # in the lane only
    assert drivable_area_compliance(history(scn, _drive(y=6.0)), scn).score == 0.0


# --- driving direction ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("backward_m,score", [(1.5, 1.0), (3.0, 0.5), (7.0, 0.0)])
def test_reversing_within_one_second(backward_m, score):
    scn = _scn()
    xs = np.concatenate([np.full(10, 5.0), 5.0 - backward_m * np.arange(1, 11) / 10, np.full(10, 5.0 - backward_m)])
    ego = poses_along_x(xs)
    r = driving_direction_compliance(history(scn, ego), scn)
    assert r.score == score and np.isclose(r.max_backward_m, backward_m)


def test_slow_steady_reversing_is_tolerated():
    scn = _scn()
    xs = 10.0 - 0.1 * np.arange(S)  # 1 m/s backwards for 5 s
    r = driving_direction_compliance(history(scn, poses_along_x(xs)), scn)
    # nuPlan's window sums the steps k-10..k inclusive: 11 increments of 0.1 m.
    assert r.score == 1.0 and np.isclose(r.max_backward_m, 1.1)


# --- speed limit ----------------------------------------------------------------------------------------------

def test_speed_limit_overspeed_arithmetic():
    scn = _scn(straight_map(speed_limit=10.0))
    ego = _drive(speed=12.0)
    h = history(scn, ego)
    r = speed_limit_compliance(h, scn)
    # 2 m/s over for the whole run: 1 - (S * 2 * 0.1) / (2.23 * 5.0)
    assert np.isclose(r.score, max(0.0, 1 - S * 2.0 * DT / (2.23 * (S - 1) * DT)))
    assert np.isclose(r.max_overspeed, 2.0)
    ego = _drive(speed=10.5)
    assert np.isclose(speed_limit_compliance(history(scn, ego), scn).score, 1 - S * 0.5 * DT / (2.23 * 5.0))
    assert speed_limit_compliance(history(scn, _drive(speed=9.9)), scn).score == 1.0


def test_speed_limit_score_function():
    t = np.arange(11) * 0.1
    over = np.zeros(11)
    over[3:5] = 2.23
    assert np.isclose(speed_limit_score(over, t), 1 - 2 * 2.23 * 0.1 / (2.23 * 1.0))
    assert speed_limit_score(np.full(11, 100.0), t) == 0.0


# --- progress -------------------------------------------------------------------------------------------------

def test_progress_ratio_rules():
    assert progress_ratio(25.0, 50.0) == 0.5
    assert progress_ratio(60.0, 50.0) == 1.0
    assert progress_ratio(1.0, 1.5) == 1.0  # both below 2 m: max(., 2) / max(., 2)
    assert progress_ratio(-1.9, 50.0) == 2.0 / 50.0
    assert progress_ratio(-2.1, 50.0) == 0.0


def test_progress_against_the_expert():
    scn = _scn()  # the expert drives 10 m/s: 50 m over the 5 s
    r = ego_progress_along_expert_route(history(scn, _drive(speed=5.0)), scn)
    assert np.isclose(r.expert_progress_m, 50.0) and np.isclose(r.ego_progress_m, 25.0)
    assert np.isclose(r.score, 0.5) and r.making_progress == 1.0
    r = ego_progress_along_expert_route(history(scn, _drive(speed=1.0)), scn)
    assert np.isclose(r.score, 0.1) and r.making_progress == 0.0
    # In the neighbouring lane the progress still counts (same roadblock).
    r = ego_progress_along_expert_route(history(scn, _drive(speed=10.0, y=3.5)), scn)
    assert np.isclose(r.score, 1.0)


# --- comfort --------------------------------------------------------------------------------------------------

def test_comfort_smooth_drive_and_hard_braking():
    scn = _scn()
    assert ego_is_comfortable(history(scn, _drive()), scn).score == 1.0
    t = np.arange(S) * DT
    x = 15.0 * t - 0.5 * 6.0 * t**2  # -6 m/s^2 from 15 m/s (stops at 2.5 s; still fine as a signal)
    r = ego_is_comfortable(history(scn, poses_along_x(x)), scn)
    assert r.score == 0.0 and not r.within["lon_acceleration"]
    assert np.isclose(r.statistics["lon_acceleration"]["min"], -6.0, atol=0.3)


def test_phase_unwrap_across_pi():
    h = np.array([3.1, -3.1, -3.0, 3.1])
    np.testing.assert_allclose(np.diff(phase_unwrap(h)), [2 * np.pi - 6.2, 0.1, -0.1 - (2 * np.pi - 6.2)], atol=1e-12)
    scn = _scn()
    heading = np.pi - 0.05 + 0.01 * np.arange(S)  # slowly turning left through +-pi
    ego = np.column_stack([np.zeros(S), np.zeros(S), np.pi - np.mod(np.pi - heading, 2 * np.pi)])
    r = ego_is_comfortable(history(scn, ego), scn)
    assert np.allclose(r.signals["yaw_rate"], 0.1, atol=1e-6) and r.within["yaw_rate"]


def test_closed_form_rectangle_overlap_agrees_with_sat_on_corners():
    from align2act.frames import box_corners
    from align2act.metrics.geometry import rect_overlap

    rng = np.random.default_rng(3)
    pa, pb = rng.uniform(-4, 4, (2, 4000, 3))
    la, wa, lb, wb = rng.uniform(0.3, 5.0, (4, 4000))
    fast = rect_overlap(pa, la, wa, pb, lb, wb)
    assert 0.1 < fast.mean() < 0.9
    np.testing.assert_array_equal(fast, convex_overlap(box_corners(pa, la, wa), box_corners(pb, lb, wb)))
