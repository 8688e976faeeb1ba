"""Side-by-side parallel traffic: a close car in the next lane (or parked beside the path) is advisory; cut-ins,
VRUs, static objects and front/rear findings stay blocking (parked cars too with parallel_min_speed > 0)."""

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from shield import (
    AgentPredictions,
    AgentType,
    CandidateTrajectory,
    EgoSpec,
    InterventionLevel,
    Level,
    Shield,
    ShieldConfig,
)
from shield.check import PreparedScene, check_trajectory, is_advisory
from shield.rules import ParallelTraffic, collision_rule
from tests.builders import H, one_agent, road_map, straight

EGO_HALF_W = 0.5 * 2.297
C = 1.461  # rear axle -> box centre


def _beside(gap=1.4, vx=10.0, width=2.0, typ=AgentType.VEHICLE, size=None, heading=0.0, dx=0.0):
    """An agent whose box is `gap` m left of the ego's footprint, level with it (ego at 10 m/s)."""
    size = (4.5, width) if size is None else size
    return one_agent(C + dx, EGO_HALF_W + 0.5 * size[1] + gap, vx=vx, size=size, typ=typ, heading=heading)


def _collision(r):
    return [v for v in r.violations if v.rule == "collision"]


def test_parallel_car_next_lane_is_advisory_and_proposal_unchanged(ego, cfg):
    t, p = straight(10.0)
    r = Shield(cfg).check_and_correct(ego, CandidateTrajectory(t, p), _beside(1.4), None, road_map())
    assert r.level == InterventionLevel.NONE and np.array_equal(r.poses, p)
    (v,) = [x for x in r.violations_before if x.rule == "collision"]
    assert v.level == Level.CRITICAL and v.detail == "left" and abs(v.value - 1.4) < 1e-6
    assert v.advisory and is_advisory(v)
    assert "agent 7" in r.chain_step and "advisory" in r.chain_step      # the chain still names it


def test_parallel_car_on_the_right_and_switch_off(ego, cfg):
    t, p = straight(10.0)
    right = one_agent(C, -(EGO_HALF_W + 1.0 + 1.4), vx=10.0)
    r = check_trajectory(PreparedScene(ego, right, None, road_map()), t, p, 0, cfg)
    assert [(v.detail, v.advisory) for v in _collision(r)] == [("right", True)] and r.passes
    off = ShieldConfig(parallel_advisory=False)
    r = Shield(off).check_and_correct(ego, CandidateTrajectory(t, p), _beside(1.4), None, road_map())
    assert r.interventions and r.reason != "passes"           # the correction ladder ran
    assert not any(v.advisory for v in r.violations_before)


def test_cut_in_is_corrected(ego, cfg):
    t, p = straight(10.0)
    ag = _beside(1.4, dx=3.0)
    ag.boxes[0, :, 1] -= np.minimum(1.2 * H, 3.6)            # drifts into the ego's lane at 1.2 m/s
    ag.boxes[0, :, 2] = -0.1
    r = Shield(cfg).check_and_correct(ego, CandidateTrajectory(t, p), ag, None, road_map())
    before = [v for v in r.violations_before if v.rule == "collision"]
    assert before and not any(v.advisory for v in before)
    assert r.level != InterventionLevel.NONE


def test_gap_closing_below_floor_without_overlap_stays_blocking(ego, cfg):
    t, p = straight(10.0)
    ag = _beside(1.4)
    ag.boxes[0, :, 1] -= np.minimum(0.5 * H, 1.0)            # closes from 1.4 m to 0.4 m, never touches
    r = check_trajectory(PreparedScene(ego, ag, None, road_map()), t, p, 0, cfg)
    (v,) = _collision(r)
    assert v.level == Level.CRITICAL and v.detail == "left" and not is_advisory(v) and not r.passes


@pytest.mark.parametrize("agent", [
    pytest.param({"typ": AgentType.PEDESTRIAN, "size": (0.6, 0.6), "vx": 0.0}, id="standing pedestrian"),
    pytest.param({"typ": AgentType.PEDESTRIAN, "size": (0.6, 0.6), "vx": 1.4}, id="walking pedestrian"),
    pytest.param({"typ": AgentType.BICYCLE, "size": (1.8, 0.7), "vx": 10.0}, id="cyclist alongside"),
    pytest.param({"typ": AgentType.STATIC_OBJECT, "size": (1.0, 1.0), "vx": 0.0}, id="static object"),
    pytest.param({"heading": 0.35}, id="car angled in"),
])
def test_non_parallel_traffic_beside_the_path_stays_blocking(ego, cfg, agent):
    x_at = 20.0 if agent.get("vx", 10.0) < 5 else 0.0     # slow agents sit beside the path the ego passes
    ag = _beside(1.4, dx=x_at, **agent)
    if agent.get("vx") == -10.0:
        ag.boxes[0, :, 0] = C + 40.0 - 10.0 * H            # meets the ego at t = 2 s
    t, p = straight(10.0)
    r = check_trajectory(PreparedScene(ego, ag, None, road_map()), t, p, 0, cfg)
    crit = [v for v in _collision(r) if v.level == Level.CRITICAL]
    assert crit and not any(is_advisory(v) for v in crit) and not r.passes
    res = Shield(cfg).check_and_correct(ego, CandidateTrajectory(t, p), ag, None, road_map())
    assert res.interventions and res.reason != "passes"       # the correction ladder ran


def test_parked_car_beside_the_path_is_passed_unless_min_speed_is_set(ego, cfg):
    # a car in a pickup bay 1.4 m off the ego's footprint: passing it is what drivers do (a stop would be for good)
    t, p = straight(10.0)
    ag = _beside(1.4, dx=20.0, vx=0.0)
    r = Shield(cfg).check_and_correct(ego, CandidateTrajectory(t, p), ag, None, road_map())
    (v,) = [x for x in r.violations_before if x.rule == "collision"]
    assert v.level == Level.CRITICAL and v.advisory and r.level == InterventionLevel.NONE
    strict = ShieldConfig(parallel_min_speed=0.5)
    r = check_trajectory(PreparedScene(ego, ag, None, road_map()), t, p, 0, strict)
    assert [x.advisory for x in _collision(r)] == [False] and not r.passes
    ag = _beside(0.3, dx=20.0, vx=0.0)                     # below the gap floor: blocking whatever its speed
    r = check_trajectory(PreparedScene(ego, ag, None, road_map()), t, p, 0, cfg)
    assert not any(x.advisory for x in _collision(r)) and not r.passes


def test_front_critical_in_the_same_lane_stays_blocking(ego, cfg):
    t, p = straight(10.0)
    ag = one_agent(C + 0.5 * 5.176 + 2.25 + 1.4, 0.0, vx=10.0)   # 1.4 m ahead, same speed
    r = check_trajectory(PreparedScene(ego, ag, None, road_map()), t, p, 0, cfg)
    (v,) = _collision(r)
    assert v.level == Level.CRITICAL and v.detail == "front" and not is_advisory(v)


def test_rule_level_heading_tolerance_and_gap_floor():
    times = 0.5 * np.arange(1, 17)
    ego_c = np.stack([C + 10 * times, 0 * times, 0 * times], 1)
    ag = np.zeros((2, 16, 3))
    ag[:, :, 0] = ego_c[:, 0]
    ag[:, :, 1] = EGO_HALF_W + 1.0 + 1.2
    ag[1, :, 2] = 0.15
    args = (times, ego_c, 5.176, 2.297, np.array([1, 2]), np.array([[4.5, 2.0]] * 2), ag, np.ones((2, 16), bool))
    kw = {"agent_types": np.zeros(2, int), "ego_speed": np.full(16, 10.0)}
    loose = collision_rule(*args, parallel=ParallelTraffic(0.2, 0.5, 0.5), **kw).violations
    strict = collision_rule(*args, parallel=ParallelTraffic(0.1, 0.5, 0.5), **kw).violations
    high_floor = collision_rule(*args, parallel=ParallelTraffic(0.2, 1.3, 0.5), **kw).violations
    assert [v.advisory for v in loose] == [True, True]
    assert [v.advisory for v in strict] == [True, False]
    assert [v.advisory for v in high_floor] == [False, False]
    assert not any(v.advisory for v in collision_rule(*args).violations)    # no types given: no advisory


@settings(max_examples=25, deadline=None)
# found by hypothesis: two cars drifting in from the right, a parked one beside; the rule proposal traded the
# input's one collision for two criticals (more critical-or-worse findings than the input)
@example([(0.0, -3.55, 0.0, 0.0, AgentType.VEHICLE), (0.0, -3.55, 6.0, 1.0, AgentType.VEHICLE),
          (-4.0, -3.55, 6.0, 0.75, AgentType.VEHICLE)], 8.0)
@given(st.lists(st.tuples(st.floats(-10, 60), st.sampled_from([-3.55, -3.0, 0.0, 3.0, 3.55]),
                          st.floats(0, 14), st.floats(-1.5, 1.5), st.sampled_from(list(AgentType))),
                min_size=1, max_size=4), st.floats(3.0, 14.0))
def test_correction_never_adds_blocking_criticals_with_side_traffic(agents, v):
    ego = EgoSpec(np.zeros(3), v)
    n = len(agents)
    boxes = np.zeros((n, H.size, 3))
    for i, (x, y, vx, vy, _) in enumerate(agents):
        boxes[i, :, 0] = x + vx * H
        boxes[i, :, 1] = np.clip(y + vy * H, -4.5, 4.5)
        boxes[i, :, 2] = np.arctan2(vy, max(vx, 0.1)) if vx > 0 else 0.0
    types = np.array([a[4] for a in agents], int)
    ag = AgentPredictions(np.arange(n), types, np.tile([4.5, 2.0], (n, 1)), boxes, H)
    t, p = straight(v)
    r = Shield(ShieldConfig()).check_and_correct(ego, CandidateTrajectory(t, p), ag, None, road_map())

    def bad(vs):
        vs = [x for x in vs if not is_advisory(x)]
        return (sum(x.level == Level.COLLISION for x in vs), sum(x.level >= Level.CRITICAL for x in vs))
    before, after = bad(r.violations_before), bad(r.violations_after)
    assert after[0] <= before[0] and after[1] <= before[1]
    if r.reason == "passes":                                  # returned unchanged only with nothing blocking
        assert before == (0, 0) and np.array_equal(r.poses, p)



def test_oncoming_car_keeping_its_lane_is_advisory_but_drifting_in_is_not(ego, cfg):
    t, p = straight(10.0)
    ag = _beside(1.4, heading=np.pi, vx=-10.0)
    ag.boxes[0, :, 0] = C + 40.0 - 10.0 * H            # passes the ego at t = 2 s, 1.4 m to its left
    r = check_trajectory(PreparedScene(ego, ag, None, road_map()), t, p, 0, cfg)
    crit = [v for v in _collision(r) if v.level == Level.CRITICAL]
    assert crit and all(is_advisory(v) for v in crit) and r.passes
    drift = _beside(1.4, heading=np.pi, vx=-10.0)
    drift.boxes[0, :, 0] = C + 40.0 - 10.0 * H
    drift.boxes[0, :, 1] -= np.clip(H - 1.0, 0.0, None) * 1.2   # drifts in: gap 0.2 m when it passes
    r = check_trajectory(PreparedScene(ego, drift, None, road_map()), t, p, 0, cfg)
    assert not r.passes
