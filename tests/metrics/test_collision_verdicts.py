"""At-fault verdicts for pedestrians, and their independence from the agent mode.

nuPlan classifies a collision from the ego state and the track state at the first overlapping step only
(ego speed, track speed, where the track's centre is, whether the front bumper touches, whether the ego is
within its lane). Nothing else — the agent mode, the plans, the other tracks — may change a verdict.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from align2act.metrics.collisions import no_ego_at_fault_collisions
from align2act.metrics.engine import evaluate
from align2act.metrics.lanes import ego_lane_context
from align2act.types import AgentType
from align2act.vehicle import PACIFICA
from tests.builders import DT, history, poses_along_x, scenario, straight_map

S = 51
SPEED = 5.0
FRONT = PACIFICA.front_length  # rear axle to front bumper
HALF_W = PACIFICA.width / 2.0
PED_SIZE = (0.7, 0.8)  # length along its heading (+y, walking), width along x
WALK = 1.2  # m/s


def _drive(speed=SPEED, y=0.0, n=S):
    return poses_along_x(speed * DT * np.arange(n), y)


def _scn():
    return scenario(straight_map(), poses_along_x(SPEED * DT * (np.arange(S + 120) - 20)), S)


def _walker(x: float, y_at_30: float, speed: float = WALK, agent_type=AgentType.PEDESTRIAN,
            agent_id: int = 101) -> dict:
    """One track crossing the road (+y) at `x`, its centre at `y_at_30` at step 30, velocity (0, speed)."""
    t = DT * np.arange(S)
    y = y_at_30 + speed * (t - 3.0)
    states = np.column_stack([np.full(S, x), y, np.full(S, np.pi / 2), np.zeros(S), np.full(S, speed)])
    return dict(ids=np.array([agent_id]), types=np.array([int(agent_type)]), sizes=np.array([PED_SIZE]),
                states=states[:, None, :], valid=np.ones((S, 1), bool))


def _front_hit(speed=WALK, agent_type=AgentType.PEDESTRIAN):
    """The ego's front bumper reaches a track that is already in its path at step 30 (0.05 m overlap)."""
    ego = _drive()
    x = ego[30, 0] + FRONT + PED_SIZE[1] / 2 - 0.05
    return ego, _walker(x, -0.6, speed, agent_type)


def _side_hit(ego_y=0.0, speed=WALK):
    """A pedestrian walks into the ego's right side at step 30, 2 m behind the front bumper."""
    ego = _drive(y=ego_y)
    x = ego[30, 0] + FRONT - 2.0
    return ego, _walker(x, ego_y - HALF_W - PED_SIZE[0] / 2 + 0.05, speed)


def _events(r):
    return [(e.iteration, e.agent_id, e.agent_type, e.collision_type, e.at_fault) for e in r.events]


@pytest.mark.parametrize("agent_type", [AgentType.PEDESTRIAN, AgentType.BICYCLE], ids=["pedestrian", "bicycle"])
def test_vru_hit_by_the_front_bumper_while_moving_is_at_fault(agent_type):
    scn = _scn()
    ego, track = _front_hit(agent_type=agent_type)
    r = no_ego_at_fault_collisions(history(scn, ego, agents=track), scn)
    assert _events(r) == [(30, 101, agent_type.name.lower(), "active_front_collision", True)]
    assert r.at_fault_counts["vrus"] == 1 and r.score == 0.0  # no VRU collision is allowed


@pytest.mark.parametrize("speed,ctype", [(0.05, "stopped_track_collision"), (0.06, "active_front_collision")])
def test_pedestrian_speed_threshold_both_at_fault(speed, ctype):
    scn = _scn()
    ego, track = _front_hit(speed=speed)
    track["states"][:, 0, 1] = -0.6  # stands in the ego's path; only the velocity column differs
    r = no_ego_at_fault_collisions(history(scn, ego, agents=track), scn)
    assert _events(r) == [(30, 101, "pedestrian", ctype, True)] and r.score == 0.0


def test_pedestrian_walking_into_the_side_follows_the_lane_rule():
    scn = _scn()
    ego, track = _side_hit(0.0)
    r = no_ego_at_fault_collisions(history(scn, ego, agents=track), scn)
    assert _events(r) == [(30, 101, "pedestrian", "active_lateral_collision", False)] and r.score == 1.0
    ego, track = _side_hit(1.75)  # straddling the line between lanes 1 and 2
    h = history(scn, ego, agents=track)
    assert not ego_lane_context(scn.map, h.ego_states, PACIFICA).in_lane[30]
    r = no_ego_at_fault_collisions(h, scn)
    assert _events(r) == [(30, 101, "pedestrian", "active_lateral_collision", True)] and r.score == 0.0


def test_track_velocity_not_its_path_decides_stopped_track():
    """Same positions, velocity column zeroed at contact: nuPlan's is_track_stopped reads the track's
    velocity, so the side hit becomes an at-fault stopped-track collision. A simulator must record the
    velocity it moves the tracks with, or verdicts differ between runs with identical paths."""
    scn = _scn()
    ego, track = _side_hit(0.0)
    track["states"][30, 0, 3:5] = 0.0
    r = no_ego_at_fault_collisions(history(scn, ego, agents=track), scn)
    assert _events(r) == [(30, 101, "pedestrian", "stopped_track_collision", True)]


def test_stopped_ego_hit_by_a_pedestrian_is_not_at_fault():
    scn = _scn()
    ego = poses_along_x(np.zeros(S))
    track = _walker(FRONT + PED_SIZE[1] / 2 - 0.05, -HALF_W - PED_SIZE[0] / 2 + 0.05)
    r = no_ego_at_fault_collisions(history(scn, ego, agents=track), scn)
    assert _events(r) == [(30, 101, "pedestrian", "stopped_ego_collision", False)] and r.score == 1.0


def _variants(h):
    """The same ego and track states dressed as other runs: another mode label, no plans, failures,
    extra never-valid tracks (reactive mode drops late vehicles) and the columns in another order."""
    n = len(h.agent_ids)
    ghost = np.full((len(h.times), 1, 5), np.nan)
    order = np.r_[n, np.arange(n)[::-1]]  # the ghost first, then the real tracks reversed
    stacked = dict(agent_ids=np.r_[h.agent_ids, 999], agent_types=np.r_[h.agent_types, int(AgentType.VEHICLE)],
                   agent_sizes=np.r_[h.agent_sizes, [[4.5, 2.0]]],
                   agent_states=np.concatenate([h.agent_states, ghost], axis=1),
                   agent_valid=np.concatenate([h.agent_valid, np.zeros((len(h.times), 1), bool)], axis=1))
    permuted = {k: (v[:, order] if k in ("agent_states", "agent_valid") else v[order]) for k, v in stacked.items()}
    other = "reactive" if h.mode == "nonreactive" else "nonreactive"
    return [dataclasses.replace(h, mode=other), dataclasses.replace(h, plans=[], failures=[], planner_name="x"),
            dataclasses.replace(h, mode=other, **permuted)]


def _verdict(m):
    events = [(c["iteration"], c["agent_id"], c["collision_type"], c["at_fault"]) for c in m.values["collisions"]]
    return m.terms, events


def test_synthetic_verdicts_ignore_mode_plans_and_other_tracks():
    scn = _scn()
    for ego, track in (_front_hit(), _side_hit(0.0), _side_hit(1.75)):
        h = history(scn, ego, agents=track)
        expected = _verdict(evaluate(h, scn))
        assert all(_verdict(evaluate(v, scn)) == expected for v in _variants(h))


@pytest.mark.slow
def test_pedestrian_crossing_constant_speed_same_verdict_in_both_modes():
    """The simulator author's report: identical ego and pedestrian paths in handbuilt/pedestrian_crossing
    must get one verdict. Driving straight through at the initial speed hits the pedestrian with the
    front bumper (at fault, VRU) in both modes."""
    from align2act.scenarios.registry import get_scenario
    from align2act.sim.planners import ConstantVelocityPlanner
    from align2act.sim.simulator import simulate

    scn = get_scenario("handbuilt/pedestrian_crossing")
    runs = {mode: simulate(scn, ConstantVelocityPlanner(), mode=mode) for mode in ("nonreactive", "reactive")}
    a, b = runs["nonreactive"], runs["reactive"]
    np.testing.assert_array_equal(a.ego_states, b.ego_states)
    np.testing.assert_array_equal(a.agent_valid, b.agent_valid)
    np.testing.assert_array_equal(np.where(a.agent_valid[..., None], a.agent_states, 0.0),
                                  np.where(b.agent_valid[..., None], b.agent_states, 0.0))
    ma, mb = evaluate(a, scn), evaluate(b, scn)
    assert _verdict(ma) == _verdict(mb) and ma.cls == mb.cls == 0.0
    (event,) = ma.values["collisions"]
    assert (event["agent_type"], event["collision_type"], event["at_fault"]) == (
        "pedestrian", "active_front_collision", True)
    assert ma.values["at_fault_collisions"]["vrus"] == 1
    assert all(_verdict(evaluate(v, scn)) == _verdict(ma) for v in _variants(a))
