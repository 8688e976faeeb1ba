"""ego_progress_along_expert_route with nuPlan's semantics on hand-built maps: progress counts only inside the
roadblocks the expert drove, measured along their baselines (expected values worked out by hand).

The map: a two-lane approach (lanes 1 and 2, one roadblock) from x = 0 to 50; at x = 50 a right-turn
connector 10 (radius 20, to lane 4 heading -y) and a straight connector 11 (to lane 3, x 70 .. 120).
Lanes are 3.5 m wide; the straight connector's surface is the rectangle x 50 .. 70, |y| < 1.75.
"""

from __future__ import annotations

import numpy as np
import pytest

from align2act.map import Lane, MapData, lane_roadblocks
from align2act.metrics.progress import (
    ego_progress_along_expert_route,
    expert_route,
    progress_against_expert,
    progress_per_step,
    route_blocks,
    simplify_route,
)
from tests.builders import HALF_W, history, scenario, straight_lane, turn_lane


def crossing() -> MapData:
    right = turn_lane(10, (50.0, 0.0), 20.0, np.pi / 2, "right")
    right.is_intersection, right.predecessors, right.successors = True, (1,), (4,)
    c4 = np.column_stack([np.full(11, 70.0), np.linspace(-20.0, -70.0, 11)])  # heading -y: left is +x
    lanes = [
        straight_lane(1, 0.0, 50.0, successors=(10, 11), left_neighbor=2),
        straight_lane(2, 0.0, 50.0, y=3.5, right_neighbor=1),
        right,
        straight_lane(11, 50.0, 70.0, predecessors=(1,), successors=(3,), is_intersection=True),
        straight_lane(3, 70.0, 120.0, predecessors=(11,)),
        Lane(4, c4, c4 + [HALF_W, 0.0], c4 - [HALF_W, 0.0], predecessors=(10,)),
    ]
    return MapData({lane.id: lane for lane in lanes})


def along_x(x0: float, x1: float, y: float = 0.0, step: float = 1.0) -> np.ndarray:
    xs = np.arange(x0, x1 + 1e-9, step)
    return np.column_stack([xs, np.full_like(xs, y)])


EXPERT = along_x(10.5, 100.5)  # straight through connector 11: 90 m


def test_roadblocks_of_the_crossing():
    rb = lane_roadblocks(crossing())
    assert rb == {1: "rb1", 2: "rb1", 3: "rb3", 4: "rb4", 10: "rbc10", 11: "rbc11"}


def test_expert_route_keeps_the_connector_it_ends_up_in():
    # Both connectors contain the expert just past x = 50; nuPlan keeps only the one it drives on to.
    m = crossing()
    route = expert_route(m, EXPERT)
    assert route == [[1]] * 40 + [[11]] * 20 + [[3]] * 31
    assert simplify_route(route) == [[1], [11], [3]]
    blocks = route_blocks(m, simplify_route(route))
    assert [(b.roadblock, b.lane_id) for b in blocks] == [("rb1", 1), ("rbc11", 11), ("rb3", 3)]


def test_following_the_expert_scores_one():
    r = progress_against_expert(crossing(), EXPERT, EXPERT)
    assert r.expert_progress_m == pytest.approx(90.0, abs=1e-9)
    assert r.ego_progress_m == pytest.approx(90.0, abs=1e-9)
    assert r.score == 1.0 and r.making_progress == 1.0


def test_neighbour_lane_of_the_same_roadblock_is_credited_along_the_expert_baseline():
    m = crossing()
    in_lane_2 = progress_against_expert(m, along_x(10.5, 49.5, y=3.5), EXPERT)
    in_lane_1 = progress_against_expert(m, along_x(10.5, 49.5), EXPERT)
    assert in_lane_2.ego_progress_m == pytest.approx(39.0, abs=1e-9)
    assert in_lane_1.ego_progress_m == pytest.approx(39.0, abs=1e-9)
    assert in_lane_2.score == pytest.approx(39.0 / 90.0)


def test_turning_where_the_expert_went_straight_earns_only_the_shared_connector_surface():
    # The ego turns right on connector 10: it is credited along connector 11's baseline while its centre is
    # inside connector 11's rectangle (y > -1.75: arc angle < acos(0.9125) = 0.421 rad, the last sample
    # at 0.40 rad), then nothing in connector 10 or lane 4, which the expert never drove.
    phi = 0.05 * np.arange(1, 32)
    arc = np.column_stack([50.0 + 20.0 * np.sin(phi), -20.0 + 20.0 * np.cos(phi)])
    down = np.column_stack([np.full(20, 70.0), -20.0 - np.arange(1.0, 21.0)])
    ego = np.concatenate([along_x(10.5, 49.5), arc, down])
    r = progress_against_expert(crossing(), ego, EXPERT)
    expected = 50.0 + 20.0 * np.sin(0.40) - 10.5
    assert r.ego_progress_m == pytest.approx(expected, abs=1e-9)
    assert r.score == pytest.approx(expected / 90.0)


def test_no_credit_past_where_the_expert_stopped_driving():
    # The expert ends inside connector 11 (x = 65.5): its route is rb1 -> rbc11. The faster ego swerves out
    # of every lane at x 61.5 .. 72.5 (y = 2.5) and comes back in lane 3, which the expert never reached:
    # it is credited up to x = 60.5 only (50 m) against the expert's 55 m.
    expert = along_x(10.5, 65.5)
    ego = np.concatenate([along_x(10.5, 60.5), along_x(61.5, 72.5, y=2.5), along_x(73.5, 100.5)])
    r = progress_against_expert(crossing(), ego, expert)
    assert r.expert_progress_m == pytest.approx(55.0, abs=1e-9)
    assert r.ego_progress_m == pytest.approx(50.0, abs=1e-9)
    assert r.score == pytest.approx(50.0 / 55.0)


def test_steps_outside_the_blocks_are_bridged_and_skipped_blocks_counted():
    m = crossing()
    blocks = route_blocks(m, simplify_route(expert_route(m, EXPERT)))
    # Out of every lane at (40, 6): that step adds 0, the next step in rb1 adds the whole 18 m.
    steps = progress_per_step(blocks, np.array([[30.0, 0.0], [40.0, 6.0], [48.0, 0.0]]))
    np.testing.assert_allclose(steps, [0.0, 0.0, 18.0], atol=1e-9)
    # From rb1 straight into rb3, skipping connector 11: the rest of lane 1 (4.5 m), all of connector 11
    # (20 m) and 5.5 m of lane 3.
    steps = progress_per_step(blocks, np.array([[45.5, 0.0], [75.5, 0.0]]))
    np.testing.assert_allclose(steps, [0.0, 30.0], atol=1e-9)


def test_driving_backwards_and_standing_still():
    m = crossing()
    back = progress_against_expert(m, along_x(10.5, 40.5)[::-1], EXPERT)
    assert back.ego_progress_m == pytest.approx(-30.0, abs=1e-9)
    assert back.score == 0.0 and back.making_progress == 0.0
    standing = progress_against_expert(m, along_x(10.5, 10.5).repeat(5, axis=0), along_x(20.0, 21.0))
    assert standing.score == 1.0  # both below 2 m


def test_expert_in_no_lane_gives_the_score():
    off_map = along_x(10.5, 40.5, y=30.0)
    r = progress_against_expert(crossing(), along_x(10.5, 12.5), off_map)
    assert (r.score, r.expert_progress_m, r.making_progress) == (1.0, 0.0, 1.0)


def test_metric_on_a_history_uses_the_box_centres():
    # Rear-axle states: the centres are 1.461 m ahead (Pacifica), still inside lane 1.
    m = crossing()
    expert_rear = np.column_stack([np.arange(5.0, 45.0, 0.5), np.zeros(80), np.zeros(80)])
    scn = scenario(m, expert_rear, num_iterations=60, start_index=20)
    ego = expert_rear[20:80].copy()
    ego[:, 0] = 15.0 + 0.25 * np.arange(60)  # half the expert's speed
    r = ego_progress_along_expert_route(history(scn, ego), scn)
    assert r.expert_progress_m == pytest.approx(59 * 0.5, abs=1e-9)
    assert r.ego_progress_m == pytest.approx(59 * 0.25, abs=1e-9)
    assert r.score == pytest.approx(0.5)

