import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shield import (
    AgentPredictions,
    AgentType,
    CandidateTrajectory,
    EgoSpec,
    InterventionLevel,
    InvalidAgentsError,
    InvalidProposalError,
    Level,
    Shield,
    ShieldConfig,
    plan_with_rules,
    validate_agents,
    validate_proposal,
)
from shield.check import PreparedScene, check_trajectory, is_advisory
from tests.builders import H, one_agent, red_light, road_map, straight


def _front_x(res, ego):
    return res.poses[:, 0] + ego.front_offset * np.cos(res.poses[:, 2])


def test_clean_proposal_returned_unchanged(ego, cfg):
    t, p = straight(10.0)
    r = Shield(cfg).check_and_correct(ego, CandidateTrajectory(t, p, "follow_lane"), None, None, road_map())
    assert r.level == InterventionLevel.NONE and r.poses is p and r.times is t
    assert r.chain_step.startswith("5. Shield: no change")


def test_red_light_retimed_stops_before_line(ego, cfg):
    t, p = straight(10.0)
    r = Shield(cfg).check_and_correct(ego, CandidateTrajectory(t, p), None, red_light(60.0), road_map())
    assert r.level == InterventionLevel.RETIME
    assert _front_x(r, ego).max() < 60.0
    assert not [v for v in r.violations_after if v.level >= Level.CRITICAL]
    assert np.all(np.diff(r.poses[:, 0]) >= -1e-9)              # a deceleration along the path
    assert r.chain_step.startswith("5. Shield: retime") and "red_light" in r.chain_step


def test_lead_vehicle_stopping_no_collision(ego, cfg):
    boxes = np.zeros((1, H.size, 3))
    boxes[0, :, 0] = 30 + np.where(H < 5, 5 * H - 0.5 * H ** 2, 12.5)
    ag = AgentPredictions(np.array([7]), np.array([0]), np.array([[4.5, 2.0]]), boxes, H)
    t, p = straight(10.0)
    r = Shield(cfg).check_and_correct(ego, CandidateTrajectory(t, p), ag, None, road_map())
    assert r.level in (InterventionLevel.RETIME, InterventionLevel.REPLACE)
    assert not [v for v in r.violations_after if v.level >= Level.CRITICAL]


def test_speed_limit_retime(ego, cfg):
    t, p = straight(12.0)
    r = Shield(cfg).check_and_correct(EgoSpec(np.zeros(3), 12.0), CandidateTrajectory(t, p), None, None, road_map(9.0))
    assert r.level == InterventionLevel.RETIME
    assert r.speeds.max() <= 12.0 and r.speeds[-1] <= 9.0 + 0.2


def test_lane_drift_pulled_back(ego, cfg):
    t, p = straight(10.0)
    p = p.copy()
    p[:, 1] = -0.4 * t                                            # drifts right across the boundary
    p[:, 2] = np.arctan2(-0.4, 10.0)
    r = Shield(cfg).check_and_correct(ego, CandidateTrajectory(t, p, "follow_lane"), None, None, road_map())
    assert r.level == InterventionLevel.PULL_BACK
    assert abs(r.poses[-1, 1]) < 0.2


@pytest.mark.parametrize("n", [0, 1000])
def test_garbage_never_raises(ego, cfg, n):
    t = 0.5 * np.arange(1, n + 1)
    r = Shield(cfg).check_and_correct(ego, CandidateTrajectory(t, np.zeros((n, 3))), None, red_light(), road_map())
    assert r.level in (InterventionLevel.REPLACE, InterventionLevel.EMERGENCY)
    assert r.poses.shape == (80, 3) and np.isfinite(r.poses).all()
    assert r.speeds[0] > 5.0                                     # a deceleration, not "stop here now"


def test_nan_and_negative_sizes_never_raise(ego, cfg):
    t, p = straight()
    p = p.copy()
    p[4] = np.nan
    ag = one_agent(30.0, size=(-4.5, 2.0))
    r = Shield(cfg).check_and_correct(ego, CandidateTrajectory(t, p), ag, None, road_map())
    assert r.level >= InterventionLevel.REPLACE and np.isfinite(r.poses).all()
    assert "non_finite" in r.chain_step
    with pytest.raises(InvalidAgentsError, match="sizes"):
        validate_agents(ag)
    with pytest.raises(InvalidProposalError, match="non_finite"):
        validate_proposal(CandidateTrajectory(t, p))


def test_garbage_ego_and_scene(cfg):
    t, p = straight()
    r = Shield(cfg).check_and_correct(EgoSpec(np.array([np.nan, 0, 0]), 10.0), CandidateTrajectory(t, p))
    assert r.level == InterventionLevel.EMERGENCY and np.isfinite(r.poses).all()
    bad = AgentPredictions(np.arange(2), np.zeros(2), np.ones((3, 2)), np.zeros((5, 7)), H)     # shapes all wrong
    r = Shield(cfg).check_and_correct(EgoSpec(np.zeros(3), 10.0), CandidateTrajectory(t, p), bad)
    assert r.level == InterventionLevel.EMERGENCY and "internal error" in r.reason


def test_80_step_proposal_works(ego, cfg):
    t, p = straight(10.0, n=80, dt=0.1)
    r = Shield(cfg).check_and_correct(ego, CandidateTrajectory(t, p), None, red_light(60.0), road_map())
    assert r.level == InterventionLevel.RETIME and r.poses.shape == (80, 3)
    assert _front_x(r, ego).max() < 60.0


def test_rules_planner_yields_to_pedestrian_and_stops_at_red(ego, cfg):
    boxes = np.zeros((1, H.size, 3))
    boxes[0, :, 0] = 35.0
    boxes[0, :, 1] = -6.0 + 1.2 * H                               # crossing right to left, 1.2 m/s
    boxes[0, :, 2] = np.pi / 2
    ped = AgentPredictions(np.array([9]), np.array([AgentType.PEDESTRIAN]), np.array([[0.6, 0.6]]), boxes, H)
    plan = plan_with_rules(ego, road_map(), ped, None, cfg)
    prep = PreparedScene(ego, ped, None, road_map())
    r = check_trajectory(prep, plan.times, plan.poses, 0, cfg)
    assert not [v for v in r.violations if v.level >= Level.CRITICAL] and plan.score > 0
    plan = plan_with_rules(ego, road_map(), None, red_light(60.0), cfg)
    assert (plan.poses[:, 0] + ego.front_offset).max() < 60.0 and plan.score > 0


ag_strategy = st.lists(st.tuples(st.floats(-10, 90), st.sampled_from([-3.5, -1.0, 0.0, 1.0, 3.5]),
                                 st.floats(-8, 8)), min_size=0, max_size=5)


@settings(max_examples=25, deadline=None)
@given(ag_strategy, st.floats(2.0, 15.0), st.booleans())
def test_correction_never_worse(agents, v, light):
    ego = EgoSpec(np.zeros(3), v)
    n = len(agents)
    boxes = np.zeros((n, H.size, 3))
    for i, (x, y, vx) in enumerate(agents):
        boxes[i, :, 0] = x + vx * H
        boxes[i, :, 1] = y
    ag = AgentPredictions(np.arange(n), np.zeros(n, int), np.tile([4.5, 2.0], (n, 1)), boxes, H)
    t, p = straight(v)
    r = Shield(ShieldConfig()).check_and_correct(ego, CandidateTrajectory(t, p), ag, red_light(50.0) if light else None,
                                                 road_map())

    # rear-side collision findings are advisory (an agent closing in from behind is not the ego's fault in
    # nuPlan): slowing for a light or the limit may bring a follower closer, and that is allowed
    def bad(vs):
        vs = [x for x in vs if not is_advisory(x)]
        return (sum(x.level == Level.COLLISION for x in vs), sum(x.level >= Level.CRITICAL for x in vs))
    before, after = bad(r.violations_before), bad(r.violations_after)
    assert after[0] <= before[0] and after[1] <= before[1]
    assert np.isfinite(r.poses).all()


@settings(max_examples=25, deadline=None)
@given(st.floats(1.0, 12.0), st.floats(-0.3, 0.3), st.floats(-0.02, 0.02))
def test_passing_proposal_is_unchanged(v, y0, yaw):
    ego = EgoSpec(np.array([0.0, y0, 0.0]), v)
    t = 0.5 * np.arange(1, 17)
    p = np.stack([v * t, y0 + 0 * t, yaw * np.minimum(t, 1.0)], axis=1)
    prep = PreparedScene(ego, None, None, road_map(13.0))
    passes = check_trajectory(prep, t, p, 0, ShieldConfig()).passes
    r = Shield(ShieldConfig()).check_and_correct(ego, CandidateTrajectory(t, p), None, None, road_map(13.0))
    if passes:
        assert r.level == InterventionLevel.NONE and np.array_equal(r.poses, p)
    else:
        assert r.level != InterventionLevel.NONE


def test_inconsistent_agent_shapes_name_the_field():
    ego = EgoSpec(np.zeros(3), 10.0)
    bad = AgentPredictions(np.arange(2), np.zeros(2), np.ones((2, 2)), np.zeros((2, 5, 3)), H)   # 5 boxes vs 80 times
    with pytest.raises(ValueError, match=r"AgentPredictions.boxes: shape \(2, 5, 3\), expected \(2, 80, 3\)"):
        PreparedScene(ego, bad, None, None)
    bad = AgentPredictions(np.arange(2), np.zeros(3), np.ones((2, 2)), np.zeros((2, 80, 3)), H)
    with pytest.raises(ValueError, match="AgentPredictions.types"):
        PreparedScene(ego, bad, None, None)


def test_emergency_stop_only_for_safety_findings(ego):
    # with only the stop left on the ladder: a soft finding (over the limit) keeps the least severe option,
    # a critical one (a red light ahead) stops
    from shield.config import CorrectionSwitches, ShieldConfig
    only_stop = ShieldConfig(corrections=CorrectionSwitches(retime=False, pull_back=False, replace=False))
    t, p = straight(15.0)                                  # 15 m/s on a 13 m/s road, no agents
    r = Shield(only_stop).check_and_correct(EgoSpec(np.zeros(3), 15.0), CandidateTrajectory(t, p), None, None,
                                            road_map())
    assert any(v.rule == "speed_limit" for v in r.violations_before)
    assert r.level == InterventionLevel.NONE and np.array_equal(r.poses, p) and "least severe" in r.reason
    t, p = straight(10.0)
    r = Shield(only_stop).check_and_correct(ego, CandidateTrajectory(t, p), None, red_light(60.0), road_map())
    assert any(v.rule == "traffic_light" and v.level == Level.CRITICAL for v in r.violations_before)
    assert r.level == InterventionLevel.EMERGENCY
