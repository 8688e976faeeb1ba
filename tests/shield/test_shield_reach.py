"""A proposal the car cannot reach from its current state is never returned, whatever the agents (issue 15 #2)."""

import dataclasses

import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from shield import AgentPredictions, CandidateTrajectory, EgoSpec, InterventionLevel, Shield, ShieldConfig
from shield.config import CorrectionSwitches, RuleSwitches
from shield.rules.kinematics import reach_violation
from tests.builders import H, road_map, straight


def _reach(cfg, ego, times, poses):
    return reach_violation(np.asarray(ego.pose, float), ego.speed, ego.acceleration, float(times[0]), poses[0],
                           cfg.accel_min, cfg.accel_max, cfg.max_curvature, cfg.yaw_rate_max, cfg.reach_tolerance,
                           cfg.reach_heading_tolerance)


def _crowd(exclude_x=(-6.0, 9.0)):
    """Parked cars on a grid all around the ego (three lanes, -20 .. 60 m), none overlapping it."""
    xy = [(x, y) for x in np.arange(-20.0, 61.0, 6.0) for y in (-3.5, 0.0, 3.5)
          if not (y == 0.0 and exclude_x[0] < x < exclude_x[1])]
    n = len(xy)
    boxes = np.zeros((n, H.size, 3))
    boxes[:, :, :2] = np.asarray(xy)[:, None, :]
    return AgentPredictions(np.arange(n), np.zeros(n, int), np.tile([4.5, 2.0], (n, 1)), boxes, H)


def test_far_away_proposal_among_many_agents_is_replaced():
    cfg = ShieldConfig()
    ego = EgoSpec(np.zeros(3), 10.0, 0.0)
    t, p = straight(10.0)
    far = p + np.array([1.0e6, 0.0, 0.0])                      # the first pose 1,000 km ahead
    agents = _crowd()
    r = Shield(cfg).check_and_correct(ego, CandidateTrajectory(t, far), agents, None, road_map())
    assert any(v.detail == "first_pose_longitudinal" for v in r.violations_before)
    # every reachable option collides or comes critically close here: before the fix the shield kept the
    # (collision-free, because 1,000 km away) input as "the least severe"; now the least severe of the
    # corrections that start from the current state (pulled back to the route and re-timed, here)
    assert r.level != InterventionLevel.NONE and r.violations_after
    assert _reach(cfg, ego, r.times, r.poses) == []
    assert not any(v.detail.startswith("first_pose") for v in r.violations_after)
    assert np.abs(r.poses[:, :2]).max() < 200.0 and np.isfinite(r.poses).all()


def test_unreachable_proposal_is_never_returned_with_the_kinematics_rule_off():
    # switching the rule's findings off does not make a 1,000 km jump drivable (no map: no other rule sees it)
    cfg = ShieldConfig(rules=RuleSwitches(kinematics=False))
    ego = EgoSpec(np.zeros(3), 10.0, 0.0)
    t, p = straight(10.0)
    r = Shield(cfg).check_and_correct(ego, CandidateTrajectory(t, p + [0.0, 1.0e6, 0.0]), None, None, None)
    assert r.level != InterventionLevel.NONE and _reach(cfg, ego, r.times, r.poses) == []


def test_unreachable_proposal_with_every_correction_off_gets_the_last_resort_stop():
    cfg = ShieldConfig(corrections=CorrectionSwitches(retime=False, pull_back=False, replace=False,
                                                      emergency=False))
    ego = EgoSpec(np.zeros(3), 10.0, 0.0)
    t, p = straight(10.0)
    r = Shield(cfg).check_and_correct(ego, CandidateTrajectory(t, p + [-5.0e5, 0.0, 0.0]), _crowd(), None, road_map())
    assert r.level == InterventionLevel.EMERGENCY and _reach(cfg, ego, r.times, r.poses) == []


_agent = st.tuples(st.floats(-20, 80), st.floats(-6, 6), st.floats(-8, 8), st.floats(-0.5, 0.5),
                   st.sampled_from([0.0, np.pi / 2, np.pi]))


@settings(deadline=None)
@given(v=st.floats(0.0, 20.0), a0=st.floats(-3.0, 2.0), y0=st.floats(-1.0, 1.0), yaw0=st.floats(-0.2, 0.2),
       jump=st.tuples(st.floats(-2e6, 2e6), st.floats(-2e6, 2e6), st.floats(-np.pi, np.pi)),
       scale=st.sampled_from([1e-6, 1e-5, 1e-3, 1.0]), agents=st.lists(_agent, max_size=25),
       dense=st.booleans(), with_map=st.booleans(), kin_rule=st.booleans(), n=st.sampled_from([16, 80]))
def test_any_unreachable_proposal_is_replaced_by_a_reachable_one(v, a0, y0, yaw0, jump, scale, agents, dense,
                                                                  with_map, kin_rule, n):
    cfg = ShieldConfig()
    if not kin_rule:
        cfg = dataclasses.replace(cfg, rules=RuleSwitches(kinematics=False))
    ego = EgoSpec(np.array([0.0, y0, yaw0]), v, a0)
    t, p = straight(v, n=n, dt=8.0 / n, y=y0)
    poses = p + scale * np.asarray(jump)                        # from a few metres to thousands of km off
    assume(_reach(cfg, ego, t, poses))
    k = len(agents)
    boxes = np.zeros((k, H.size, 3))
    for i, (x, y, vx, vy, h) in enumerate(agents):
        boxes[i, :, 0], boxes[i, :, 1], boxes[i, :, 2] = x + vx * H, y + vy * H, h
    ag = AgentPredictions(np.arange(k), np.zeros(k, int), np.tile([4.5, 2.0], (k, 1)), boxes, H)
    if dense:
        crowd = _crowd()
        ag = AgentPredictions(np.concatenate([ag.ids, 100 + crowd.ids]), np.concatenate([ag.types, crowd.types]),
                    np.concatenate([ag.sizes, crowd.sizes]), np.concatenate([ag.boxes, crowd.boxes]), H)
    r = Shield(cfg).check_and_correct(ego, CandidateTrajectory(t, poses), ag, None, road_map() if with_map else None)
    assert r.level != InterventionLevel.NONE
    assert np.isfinite(r.poses).all() and r.poses.shape == (r.times.size, 3)
    assert _reach(cfg, ego, r.times, r.poses) == [], (r.level, r.reason, r.poses[0])
