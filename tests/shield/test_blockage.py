"""A lane blocked by something that will not move (shield.blockage), and the rule proposals that pass it."""

import dataclasses

import numpy as np
import pytest

import shield
from shield import Maneuver, PreparedScene, ShieldConfig
from shield.blockage import find_blockage
from shield.rules.collision import ParallelTraffic, collision_rule
from shield.types import AgentType, Level
from tests.builders import ego_spec, moving_agents, road_map

PASS = dataclasses.replace(ShieldConfig(), proposals=dataclasses.replace(ShieldConfig().proposals,
                                                                          pass_blocked=True))


def prep(rows, x=0.0, v=10.0, offsets=(3.5,)):
    m = dataclasses.replace(road_map(), lane_change_offsets=offsets)
    return PreparedScene(ego_spec(x, v), moving_agents(rows), None, m)


CAR = (4.6, 1.9)
VEH, PED, STATIC = int(AgentType.VEHICLE), int(AgentType.PEDESTRIAN), int(AgentType.STATIC_OBJECT)


def test_a_skewed_stationary_car_in_the_lane_is_a_blockage():
    b = find_blockage(prep([(40.0, -0.8, 1.3, 0.0, VEH, CAR)]), PASS)
    assert b is not None and b.agent_ids == (1,)
    # its near edge along the route: 40 m less its half extent along the lane (skewed: mostly its width)
    ext = 0.5 * (CAR[0] * abs(np.cos(1.3)) + CAR[1] * abs(np.sin(1.3)))
    assert b.s_near == pytest.approx(40.0 - ext, abs=1e-6) and b.s_far == pytest.approx(40.0 + ext, abs=1e-6)


@pytest.mark.parametrize("row, why", [
    ((40.0, 0.0, 0.0, 0.0, VEH, CAR), "an aligned, centred stopped car is a queue, not a blockage"),
    ((40.0, -0.8, 1.3, 0.5, VEH, CAR), "it moves (0.5 m/s: 4 m over the prediction)"),
    ((40.0, 0.0, 1.3, 0.0, PED, (0.6, 0.6)), "pedestrians move on: the ego waits for them"),
    ((40.0, -4.5, 1.3, 0.0, VEH, CAR), "beside the corridor, not in it"),
    ((75.0, -0.8, 1.3, 0.0, VEH, CAR), "beyond the lookahead (60 m)"),
    ((-8.0, -0.8, 1.3, 0.0, VEH, CAR), "behind the ego's rear bumper by more than the clearance"),
])
def test_what_is_not_a_blockage(row, why):
    assert find_blockage(prep([row]), PASS) is None, why


def test_static_objects_block_and_what_stands_along_the_stretch_is_passable():
    # a cone in the lane, a car stalled off-centre 12 m on, and a parked car beside them (out of the corridor)
    rows = [(30.0, 0.2, 0.0, 0.0, STATIC, (0.5, 0.5)), (42.0, -1.0, 0.0, 0.0, VEH, CAR),
            (44.0, -4.8, 0.0, 0.0, VEH, CAR), (90.0, -4.8, 0.0, 0.0, VEH, CAR)]
    b = find_blockage(prep(rows), PASS)
    assert b.agent_ids == (1, 2)
    assert set(b.passable_ids) == {1, 2, 3}  # the far one (90 m) is not along the blocked stretch


def test_the_blockage_is_only_looked_for_when_passing_is_on_and_a_lane_is_there():
    rows = [(40.0, -0.8, 1.3, 0.0, VEH, CAR)]
    assert prep(rows).blockage(PASS) is not None
    assert prep(rows).blockage(ShieldConfig()) is None              # the `rules` planner's setting
    assert prep(rows, offsets=()).blockage(PASS) is None            # no parallel lane to pass in


def test_rule_proposals_pass_a_blocked_lane_in_the_parallel_lane():
    p = prep([(40.0, -0.8, 1.3, 0.0, VEH, CAR)])
    passing = shield.plan_with_rules(p.ego, None, None, None, PASS, prep=p)
    assert passing.lateral_offset == pytest.approx(3.5)
    assert passing.lane_change == Maneuver.CHANGE_LANE_LEFT
    assert passing.poses[:, 0].max() > 60.0  # it drives on past the car
    fresh = prep([(40.0, -0.8, 1.3, 0.0, VEH, CAR)])
    centre = shield.plan_with_rules(fresh.ego, None, None, None, ShieldConfig(), prep=fresh)
    assert centre.lateral_offset in (-1.0, 0.0, 1.0) and centre.lane_change is None
    assert centre.poses[:, 0].max() < 40.0  # the centre-line baseline stops behind it


def test_no_pass_into_a_lane_with_a_car_alongside():
    # a car in the parallel lane beside the ego at the same speed: every pass would hit it
    rows = [(40.0, -0.8, 1.3, 0.0, VEH, CAR), (2.0, 3.5, 0.0, 10.0, VEH, CAR)]
    p = prep(rows)
    plan = shield.plan_with_rules(p.ego, None, None, None, PASS, prep=p)
    assert plan.lane_change is None and plan.poses[:, 0].max() < 40.0


def test_the_way_back_is_a_lane_change_right():
    # the ego in the parallel lane, past the car: the proposals return to the route's lane, announced
    p = PreparedScene(ego_spec(60.0, 10.0, y=3.5), moving_agents([(40.0, -0.8, 1.3, 0.0, VEH, CAR)]),
                      None, dataclasses.replace(road_map(), lane_change_offsets=(3.5,)))
    plan = shield.plan_with_rules(p.ego, None, None, None, PASS, prep=p)
    assert plan.lateral_offset in (-1.0, 0.0, 1.0) and plan.lane_change == Maneuver.CHANGE_LANE_RIGHT


def test_a_passable_blocker_beside_the_path_is_advisory_at_any_heading():
    # the ego passes a skewed stalled car 1 m away (critical distance 1.5 m), the car standing still
    times = 0.1 * np.arange(1, 41)
    centres = np.column_stack([10.0 * times, np.full(40, 3.5), np.zeros(40)])
    car = np.tile([20.0, -0.5, 1.3], (40, 1))[None]  # its left corner at y = 1.97: 0.58 m from the ego
    kw = dict(agent_types=np.array([VEH]), parallel=ParallelTraffic())
    off = collision_rule(times, centres, 4.6, 1.9, np.array([5]), np.array([CAR], float), car,
                         np.ones((1, 40), bool), **kw)
    assert off.level[0] == Level.CRITICAL and not off.violations[0].advisory  # not passable: blocking
    on = collision_rule(times, centres, 4.6, 1.9, np.array([5]), np.array([CAR], float), car,
                        np.ones((1, 40), bool), passable=np.array([True]), **kw)
    assert on.level[0] == Level.CRITICAL and on.violations[0].advisory


def test_a_passable_blocker_ahead_of_the_front_is_advisory_when_kept_clear():
    # swerving out round a blocker's corner: the closest point is ahead of the ego's front, 0.8 m away
    times = 0.1 * np.arange(1, 11)
    centres = np.column_stack([np.linspace(0.0, 1.0, 10), np.zeros(10), np.zeros(10)])
    box = np.tile([1.0 + 2.3 + 0.8 + 2.3, 0.0, 0.0], (10, 1))[None]  # 0.8 m beyond the ego's front
    args = (times, centres, 4.6, 1.9, np.array([5]), np.array([CAR], float), box, np.ones((1, 10), bool))
    kw = dict(agent_types=np.array([VEH]), parallel=ParallelTraffic())
    plain = collision_rule(*args, **kw)
    assert plain.violations[0].level == Level.CRITICAL and plain.violations[0].detail == "front"
    assert not plain.violations[0].advisory
    assert collision_rule(*args, passable=np.array([True]), **kw).violations[0].advisory


# -- one lane each way: passing inside the ego's own lane, over the centre line with part of the car -----------

TRUCK = (10.0, 2.5)
EDGES = (1.75, -1.75)  # road_map: the ego lane's edges; the oncoming lane beyond +1.75


def truck_row(x=40.0, intrusion=1.4):
    """A truck standing on the kerb side, `intrusion` m into the ego's lane from its right edge."""
    return (x, -1.75 + intrusion - TRUCK[1] / 2, 0.0, 0.0, VEH, TRUCK)


def two_way(rows, edges=EDGES, v=10.0):
    m = dataclasses.replace(road_map(), lane_change_offsets=(), lane_edges=edges)
    return PreparedScene(ego_spec(0.0, v), moving_agents(rows), None, m)


def test_straddle_offsets_keep_the_gap_and_the_centre_in_the_lane():
    from shield.blockage import Blockage, straddle_offsets

    half = 1.15
    b = Blockage((1,), 30.0, 40.0, (1,), lat_left=-0.35, lat_right=-2.85)
    # the footprint 0.6 m left of the truck's edge; the right side has no room (the kerb)
    assert straddle_offsets(b, EDGES, half, 0.3, 0.6, 0.5) == [pytest.approx(-0.35 + 0.6 + half)]
    # deeper: capped 0.3 m inside the lane edge, which still leaves 0.5 m
    deep = dataclasses.replace(b, lat_left=-0.2)
    assert straddle_offsets(deep, EDGES, half, 0.3, 0.6, 0.5) == [pytest.approx(1.45)]
    # deeper still: 0.4 m would be left at the cap, under the 0.5 m the collision rule asks of a blocker passed
    assert straddle_offsets(dataclasses.replace(b, lat_left=-0.1), EDGES, half, 0.3, 0.6, 0.5) == []
    # an ego already further out stays there (up to half the margin from the edge), not back towards the truck
    assert straddle_offsets(b, EDGES, half, 0.3, 0.6, 0.5, lat0=1.55) == [pytest.approx(1.55)]
    assert straddle_offsets(b, EDGES, half, 0.3, 0.6, 0.5, lat0=1.74) == [pytest.approx(1.6)]
    # a blocker on the left is passed on the right
    mirror = Blockage((1,), 30.0, 40.0, (1,), lat_left=2.85, lat_right=0.35)
    assert straddle_offsets(mirror, EDGES, half, 0.3, 0.6, 0.5) == [pytest.approx(0.35 - 0.6 - half)]


def test_a_truck_half_in_the_lane_of_a_two_way_road_is_passed_inside_the_lane():
    p = two_way([truck_row()])
    b = p.blockage(PASS)
    assert b is not None and b.lat_left == pytest.approx(-0.35)
    plan = shield.plan_with_rules(p.ego, None, None, None, PASS, prep=p)
    assert plan.lateral_offset == pytest.approx(-0.35 + 0.6 + 0.5 * p.ego.width)
    assert plan.lane_change is None  # not a lane change: the ego's centre stays in its lane
    assert plan.poses[:, 0].max() > 60.0 and plan.poses[:, 1].max() < EDGES[0] - 0.25
    fresh = two_way([truck_row()])
    centre = shield.plan_with_rules(fresh.ego, None, None, None, ShieldConfig(), prep=fresh)
    assert centre.poses[:, 0].max() < 40.0 - TRUCK[0] / 2  # the `rules` baseline stops behind it


def test_no_straddle_pass_without_room_or_without_the_lane_edges():
    # too deep into the lane to pass with 0.5 m inside it: not a blockage at all, queued behind like a car
    deep = two_way([truck_row(intrusion=1.75)])
    assert deep.blockage(PASS) is None
    assert two_way([truck_row()], edges=None).blockage(PASS) is None  # the lane's edges unknown


def test_the_straddle_waits_for_oncoming_traffic_beside_the_truck():
    # an oncoming car in its lane (+3.5 m) reaches the truck as the ego would: the pass must wait for it
    onc = (75.0, 3.5, np.pi, -10.0, VEH, CAR)
    p = two_way([truck_row(), onc])
    plan = shield.plan_with_rules(p.ego, None, None, None, PASS, prep=p)
    gap = []
    for k, t in enumerate(plan.times):
        car_x = 75.0 - 10.0 * t
        ego_x, ego_y = plan.poses[k, 0], plan.poses[k, 1]
        if abs(car_x - ego_x) < 6.0:  # side by side with the oncoming car
            gap.append((3.5 - CAR[1] / 2) - (ego_y + 0.5 * p.ego.width))
    assert gap and min(gap) >= 0.5  # they do meet (the car passes the ego's whole stretch), never closer
