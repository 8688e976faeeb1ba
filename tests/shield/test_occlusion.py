"""Occluders (shield.rules.occlusion): a long vehicle standing beside the path is passed slowly."""

import dataclasses

import numpy as np
import pytest

import shield
from shield import PreparedScene, ShieldConfig
from shield.rules.occlusion import PAST_M, find_occluders, occlusion_rule
from shield.types import AgentType, Level
from tests.builders import ego_spec, moving_agents, road_map

CAUTIOUS = dataclasses.replace(ShieldConfig(), proposals=dataclasses.replace(ShieldConfig().proposals,
                                                                              occluder_caution=True))
CAR, VAN = (4.6, 1.9), (6.0, 2.1)
VEH = int(AgentType.VEHICLE)


def prep(rows, v=10.0):
    return PreparedScene(ego_spec(0.0, v), moving_agents(rows), None, road_map())


def test_a_van_parked_beside_the_lane_is_an_occluder_and_caps_the_speed_at_its_front():
    caps = find_occluders(prep([(50.0, -3.0, 0.0, 0.0, VEH, VAN)]), CAUTIOUS)
    assert caps is not None and caps.agent_ids == (1,)
    assert caps.front_s[0] == pytest.approx(53.0)
    pc = CAUTIOUS.proposals
    # the front bumper at the van's front end: occluder_speed; before it, what slows to that at the caution decel
    at_front = 53.0 - caps.front_offset
    assert caps.cap(np.array([at_front]))[0] == pytest.approx(pc.occluder_speed)
    assert caps.cap(np.array([at_front - 20.0]))[0] == pytest.approx(np.sqrt(pc.occluder_speed ** 2 +
                                                                              2 * pc.vru_caution_decel * 20.0))
    assert np.isinf(caps.cap(np.array([53.0 + PAST_M + 0.1]))[0])  # passed: no cap


@pytest.mark.parametrize("row, why", [
    ((50.0, -3.0, 0.0, 0.0, VEH, CAR), "a car (shorter than occluder_min_length) is not an occluder"),
    ((50.0, -3.0, 0.0, 2.0, VEH, VAN), "a moving van is traffic, not a parked occluder"),
    ((50.0, 0.0, 0.0, 0.0, VEH, VAN), "in the corridor it is a lead, not an occluder beside it"),
    ((50.0, -7.5, 0.0, 0.0, VEH, VAN), "far from the corridor"),
    ((-10.0, -3.0, 0.0, 0.0, VEH, VAN), "behind the ego"),
])
def test_what_is_not_an_occluder(row, why):
    assert find_occluders(prep([row]), CAUTIOUS) is None, why


def test_only_a_cautious_config_looks_for_occluders():
    rows = [(50.0, -3.0, 0.0, 0.0, VEH, VAN)]
    assert prep(rows).occluders(ShieldConfig()) is None and prep(rows).occluders(CAUTIOUS) is not None


def test_the_rule_flags_passing_the_front_end_too_fast():
    caps = find_occluders(prep([(50.0, -3.0, 0.0, 0.0, VEH, VAN)]), CAUTIOUS)
    t = 0.5 * np.arange(1, 17)
    s = 10.0 * t
    fast = occlusion_rule(t, np.full(16, 10.0), s, caps)
    assert len(fast) == 1 and fast[0].level == Level.CRITICAL and fast[0].agent_id == 1
    slow_s = np.minimum(10.0 * t, 4.0 * t + 10.0)
    slow_v = np.gradient(slow_s, t)
    assert occlusion_rule(t, np.minimum(slow_v, caps.cap(slow_s)), slow_s, caps) == []


def test_rule_proposals_and_the_shield_slow_down_past_a_van():
    p = prep([(50.0, -3.0, 0.0, 0.0, VEH, VAN)], v=12.0)
    cautious = shield.plan_with_rules(p.ego, None, None, None, CAUTIOUS, prep=p)
    s = cautious.candidates.route_s[0] * 0 + cautious.poses[:, 0]  # the route is the x axis
    near_front = np.abs(s + p.ego.front_offset - 53.0) < 1.0
    assert near_front.any() and cautious.speeds[near_front].max() <= CAUTIOUS.proposals.occluder_speed + 0.5
    fresh = prep([(50.0, -3.0, 0.0, 0.0, VEH, VAN)], v=12.0)
    plain = shield.plan_with_rules(fresh.ego, None, None, None, ShieldConfig(), prep=fresh)
    assert plain.speeds.min() > 8.0  # the `rules` baseline does not slow for it
    # the shield corrects a proposal that drives past at 12 m/s
    times = 0.1 * np.arange(1, 81)
    poses = np.column_stack([12.0 * times, np.zeros(80), np.zeros(80)])
    result = shield.Shield(CAUTIOUS).check_and_correct(p.ego, shield.CandidateTrajectory(times, poses),
                                                       moving_agents([(50.0, -3.0, 0.0, 0.0, VEH, VAN)]), None,
                                                       road_map())
    assert result.changed and "occlusion" in result.chain_step


@pytest.mark.parametrize("x", [15.0, 20.0, 25.0])
def test_no_cautious_rule_candidate_is_over_the_cap_where_it_ends(x):
    """The rollout reads the cap ahead of the ego (the IDM lags), but not past where the cap ends: every
    candidate passes the occlusion rule, also as it leaves the van behind."""
    p = prep([(x, -3.0, 0.0, 0.0, VEH, VAN)], v=6.0)     # slow enough to keep under the cap from the start
    cand = shield.generate_rule_proposals(p, CAUTIOUS)
    caps = find_occluders(p, CAUTIOUS)
    assert (cand.route_s[:, -1] > caps.front_s[0] + PAST_M).any()      # some candidates get past the window
    for k in range(cand.poses.shape[0]):
        assert occlusion_rule(cand.times, cand.speeds[k], cand.route_s[k], caps) == [], k
